//! The real OpenNI2 FFI path on OpenNI2's built-in `Dummy` device (no hardware).
//!
//! The test re-runs itself in a child process whose `LD_LIBRARY_PATH` points at a private
//! copy of libOpenNI2 with only the Dummy driver beside it: no PS1080/PSLink USB threads, a
//! fast `oniShutdown`, and no dependence on what is plugged in (build-and-devices.md §4).
#![cfg(feature = "openni2")]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use maploc_devices::xtion::{DepthUnits, OniRuntime, VideoMode, XtionConfig, XtionSource};
use maploc_devices::{DepthSource, FramePool, Reopen, SourceError};

const CHILD: &str = "MAPLOC_ONI_PRIVATE_DRIVERS";

/// Where the process loaded libOpenNI2.so.0 from.
fn loaded_openni2() -> PathBuf {
    let maps = std::fs::read_to_string("/proc/self/maps").expect("read /proc/self/maps");
    maps.lines()
        .filter_map(|l| l.split_whitespace().nth(5))
        .find(|p| p.ends_with("libOpenNI2.so.0"))
        .map(PathBuf::from)
        .expect("libOpenNI2.so.0 is mapped (the test links it)")
}

fn dummy_cfg() -> XtionConfig {
    XtionConfig {
        uri: Some("Dummy".into()),
        mode: VideoMode {
            width: 320,
            height: 240,
            fps: 30,
            units: DepthUnits::Mm1,
        },
        intrinsics: None,
    }
}

#[test]
fn dummy_device_through_a_private_driver_folder() {
    if let Some(dir) = std::env::var_os(CHILD) {
        return child_body(Path::new(&dir));
    }
    // Keep the library loaded in the parent (we need its path), but never initialize here.
    let lib = loaded_openni2();
    let tmp = tempfile::tempdir().unwrap();
    std::fs::copy(&lib, tmp.path().join("libOpenNI2.so.0")).unwrap();
    let drivers = tmp.path().join("OpenNI2/Drivers");
    std::fs::create_dir_all(&drivers).unwrap();
    let dummy = lib
        .parent()
        .unwrap()
        .join("OpenNI2/Drivers/libDummyDevice.so.0");
    assert!(dummy.exists(), "{} missing (libopenni2-0)", dummy.display());
    std::os::unix::fs::symlink(&dummy, drivers.join("libDummyDevice.so.0")).unwrap();

    let out = Command::new(std::env::current_exe().unwrap())
        .args([
            "dummy_device_through_a_private_driver_folder",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("LD_LIBRARY_PATH", tmp.path())
        .env(CHILD, tmp.path())
        .output()
        .unwrap();
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.status.success(),
        "child failed ({:?}):\n{text}",
        out.status
    );
    assert!(text.contains("1 passed"), "the child ran the test:\n{text}");
}

fn child_body(dir: &Path) {
    // The trick worked: the private copy is the one mapped.
    assert!(
        loaded_openni2().starts_with(dir),
        "{}",
        loaded_openni2().display()
    );

    // The default mode is not offered: the error names what the Dummy has.
    let e = XtionSource::open(XtionConfig {
        uri: Some("Dummy".into()),
        ..XtionConfig::default()
    })
    .err()
    .expect("640x480 is not a Dummy mode")
    .to_string();
    assert!(
        e.contains("640x480@30 1mm") && e.contains("320x240@30 1mm"),
        "{e}"
    );

    // A missing file URI: OpenNI2's own text, trimmed.
    let e = XtionSource::open(XtionConfig {
        uri: Some("/nonexistent/recording.oni".into()),
        ..dummy_cfg()
    })
    .err()
    .expect("no such device");
    let msg = e.to_string();
    assert!(matches!(e, SourceError::Disconnected { .. }), "{msg}");
    assert!(
        msg.contains("oniDeviceOpen failed: NO_DEVICE (6)") && msg.contains("Couldn't open device"),
        "{msg}"
    );
    assert!(!msg.contains('\t'), "{msg}");

    // Started before its camera: reads say Disconnected until a re-open succeeds.
    let mut late = XtionSource::closed(dummy_cfg()).unwrap();
    let mut f = FramePool::new(1, 320, 240).take().unwrap();
    assert!(matches!(
        late.next_frame(Duration::from_millis(10), &mut f),
        Err(SourceError::Disconnected { .. })
    ));
    late.reopen().expect("Dummy opens");
    late.next_frame(Duration::from_secs(2), &mut f)
        .expect("a frame after the re-open");
    drop(late);

    let mut cam = XtionSource::open(dummy_cfg()).expect("open Dummy");
    assert_eq!(cam.mode(), dummy_cfg().mode);
    assert!(cam.name().contains("Dummy"), "{}", cam.name());
    let w = cam.warnings().join("\n");
    assert!(
        w.contains("field of view") && w.contains("NOT_IMPLEMENTED"),
        "{w}"
    );
    assert!(w.contains("mirroring"), "{w}");
    // No FOV: the common PS1080 intrinsics at 320x240.
    assert!((cam.intrinsics().fx - 287.9).abs() < 0.5);

    // Another user of the runtime comes and goes; OpenNI2 must stay up for `cam`.
    let other = OniRuntime::acquire().expect("second reference");
    drop(other);

    let mut pool = FramePool::new(2, 320, 240);
    let mut f = pool.take().unwrap();
    let buf = f.data.as_ptr();
    let mut last_t = None;
    for k in 0..5 {
        cam.next_frame(Duration::from_secs(2), &mut f)
            .unwrap_or_else(|e| panic!("frame {k}: {e}"));
        assert_eq!((f.width, f.height, f.scale_m), (320, 240, 0.001));
        assert_eq!(f.data.as_ptr(), buf, "the pooled buffer is filled in place");
        // Row 0 is 2000 mm everywhere; a small ~1000 mm disc bounces around; the rest is 0.
        assert!(f.data[..320].iter().all(|&d| d == 2000), "frame {k} row 0");
        let disc = f.data[320..].iter().filter(|&&d| d != 0).count();
        assert!((10..5000).contains(&disc), "frame {k}: {disc} disc pixels");
        assert!(f.data[320..]
            .iter()
            .all(|&d| d == 0 || (900..=1100).contains(&d)));
        if let Some(t) = last_t {
            assert!(f.t > t, "stamps increase");
        }
        last_t = Some(f.t);
    }
    // A zero timeout right after a frame: the next is ~33 ms away, so some call times out.
    let timed_out = (0..10).any(|_| {
        matches!(cam.next_frame(Duration::ZERO, &mut f),
            Err(SourceError::Timeout { ref device, .. }) if device.contains("Dummy"))
    });
    assert!(timed_out);
    pool.give_back(f);
    drop(cam); // stop, 100 ms, destroy, close, unregister, shutdown: must not crash
}
