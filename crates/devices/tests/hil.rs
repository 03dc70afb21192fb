//! Hardware-in-the-loop tests (feature `hil`): need a PhidgetSpatial and an Xtion plugged in
//! and openable by this user (`maploc devices`). Run:
//!
//! ```sh
//! cargo test -p maploc-devices --features hil --test hil -- --test-threads=1
//! MAPLOC_HIL_INTERACTIVE=1 cargo test -p maploc-devices --features hil --test hil -- --test-threads=1 --nocapture
//! ```
//! The interactive ones (turning the board, unplugging it) only run with
//! `MAPLOC_HIL_INTERACTIVE=1` and print what to do.
#![cfg(feature = "hil")]

use std::time::{Duration, Instant};

use maploc_devices::hid::HidrawTransport;
use maploc_devices::phidget::{PhidgetConfig, PhidgetImu};
use maploc_devices::reconnect::{Backoff, LinkEvent, Reconnecting, ThreadSleeper};
use maploc_devices::xtion::{XtionConfig, XtionSource};
use maploc_devices::{DepthSource, FramePool, ImuSource, SourceError};
use maploc_geom::ImuSample;

fn imu() -> PhidgetImu<HidrawTransport> {
    PhidgetImu::open(HidrawTransport::new(None), PhidgetConfig::default())
        .unwrap_or_else(|e| panic!("{e}\n(run `maploc devices`)"))
}

fn collect(src: &mut impl ImuSource, secs: f64) -> Vec<ImuSample> {
    let start = Instant::now();
    let mut out = Vec::new();
    while start.elapsed().as_secs_f64() < secs {
        match src.next_sample(Duration::from_millis(100)) {
            Ok(s) => out.push(s),
            Err(e) => panic!("{e}"),
        }
    }
    out
}

fn interactive() -> bool {
    std::env::var_os("MAPLOC_HIL_INTERACTIVE").is_some()
}

#[test]
fn imu_at_rest_250_hz_gravity_and_no_loss() {
    println!("keep the board still, flat, chips up");
    let mut imu = imu();
    let s = collect(&mut imu, 5.0);
    let span = s.last().unwrap().t.secs_since(s[0].t);
    let rate = (s.len() - 1) as f64 / span;
    assert!(
        (240.0..=260.0).contains(&rate),
        "rate {rate:.1} Hz over {} samples",
        s.len()
    );
    let n = s.len() as f64;
    let mean = s
        .iter()
        .fold(nalgebra::Vector3::zeros(), |a, x| a + x.accel)
        / n;
    assert!(
        (mean.norm() - 9.81).abs() <= 0.2,
        "|g| = {:.3}",
        mean.norm()
    );
    assert!(
        mean.z > 9.0,
        "flat, chips up: +z about +9.81 (got {mean:?}); check imu.mounting"
    );
    let gyro = s.iter().map(|x| x.gyro.norm()).sum::<f64>() / n;
    assert!(
        gyro < 0.05,
        "mean |gyro| {gyro:.4} rad/s at rest after zeroing"
    );
    let st = imu.stats();
    assert_eq!((st.lost_samples, st.bad_reports), (0, 0), "{st:?}");
    assert!(
        s.iter().filter(|x| x.mag.is_some()).count() as f64 > 0.4 * n,
        "magnetometer present"
    );
}

#[test]
fn gyro_z_is_positive_turning_counter_clockwise_from_above() {
    if !interactive() {
        println!("skipped: set MAPLOC_HIL_INTERACTIVE=1");
        return;
    }
    let mut imu = imu();
    println!("within 5 s: turn the board about a quarter turn COUNTER-CLOCKWISE seen from above");
    let s = collect(&mut imu, 5.0);
    let angle: f64 = s
        .windows(2)
        .map(|w| w[1].gyro.z * w[1].t.secs_since(w[0].t))
        .sum();
    assert!(
        angle > 45f64.to_radians(),
        "integrated yaw {:.1} deg",
        angle.to_degrees()
    );
}

#[test]
fn depth_30_frames_vga_monotonic_and_plausible() {
    let mut cam = XtionSource::open(XtionConfig::default()).unwrap_or_else(|e| panic!("{e}"));
    println!(
        "warnings: {:?}; intrinsics {:?}",
        cam.warnings(),
        cam.intrinsics()
    );
    let mut pool = FramePool::new(2, 640, 480);
    let mut f = pool.take().unwrap();
    let mut last = None;
    for k in 0..30 {
        cam.next_frame(Duration::from_secs(2), &mut f)
            .unwrap_or_else(|e| panic!("frame {k}: {e}"));
        assert_eq!((f.width, f.height), (640, 480));
        if let Some(t) = last {
            assert!(f.t > t, "frame {k} stamp goes backwards");
        }
        last = Some(f.t);
        let valid = f.data.iter().filter(|&&d| d != 0).count() as f64 / f.data.len() as f64;
        assert!(
            (0.2..=1.0).contains(&valid),
            "frame {k}: valid-pixel ratio {valid:.2} (point it at a room)"
        );
    }
    assert!(
        (cam.intrinsics().fx - 575.0).abs() < 60.0,
        "{:?}",
        cam.intrinsics()
    );
}

#[test]
fn imu_unplug_is_reported_and_recovered() {
    if !interactive() {
        println!("skipped: set MAPLOC_HIL_INTERACTIVE=1");
        return;
    }
    let cfg = PhidgetConfig {
        zero_gyro: false,
        ..PhidgetConfig::default()
    };
    let imu = PhidgetImu::open(HidrawTransport::new(None), cfg).unwrap_or_else(|e| panic!("{e}"));
    let mut src = Reconnecting::new(imu, Backoff::default(), ThreadSleeper, 5);
    println!("within 30 s: unplug the PhidgetSpatial, wait 2 s, plug it back in");
    let start = Instant::now();
    let mut recovered_and_streaming = 0;
    let mut saw = Vec::new();
    while start.elapsed() < Duration::from_secs(30) && recovered_and_streaming < 250 {
        match src.next_sample(Duration::from_millis(100)) {
            Ok(_) if saw.iter().any(|e| matches!(e, LinkEvent::Recovered { .. })) => {
                recovered_and_streaming += 1
            }
            Ok(_) => {}
            Err(SourceError::Ended { .. }) => panic!("a live device never ends"),
            Err(_) => {}
        }
        saw.extend(src.take_events());
    }
    assert!(
        saw.iter().any(|e| matches!(e, LinkEvent::Lost { .. })),
        "no loss seen: {saw:?}"
    );
    assert!(
        recovered_and_streaming >= 250,
        "not streaming again: {saw:?}"
    );
    assert_eq!(src.inner().stats().reconnects, 1);
    println!("outage: {} samples", src.inner().stats().outage_samples);
}
