//! `maploc devices`: which Xtion and PhidgetSpatial units are plugged in, and whether this
//! user may open them (with the exact fix when not). Works in the default build from sysfs;
//! with feature `hid` it adds libusb's and hidapi's view and can watch hotplug events.

use std::path::PathBuf;

use anyhow::Context as _;
use maploc_devices::usb::{render, scan, Groups, ScanRoots, UserIdentity};

#[derive(clap::Args, Debug)]
pub struct DevicesArgs {
    /// sysfs root to scan (a bind-mounted or fake tree; tests use this).
    #[arg(long, default_value = "/sys", value_name = "DIR")]
    pub sysfs: PathBuf,
    /// Device-node root holding bus/usb/BBB/DDD and hidrawN.
    #[arg(long, default_value = "/dev", value_name = "DIR")]
    pub dev: PathBuf,
    /// Group database used to name groups in the fix texts.
    #[arg(long, default_value = "/etc/group", value_name = "FILE")]
    pub group_file: PathBuf,
    /// Watch USB hotplug events of both devices for this many seconds (feature `hid`).
    #[cfg(feature = "hid")]
    #[arg(long, value_name = "SECONDS")]
    pub watch: Option<u64>,
    /// Record the PhidgetSpatial's raw HID traffic (open/configure handshake included, default
    /// settings) into this trace file (tests/traces/README.md format); feature `hid`.
    #[cfg(feature = "hid")]
    #[arg(long, value_name = "FILE")]
    pub record_imu: Option<PathBuf>,
    /// How long to record, seconds.
    #[cfg(feature = "hid")]
    #[arg(long, value_name = "SECONDS", default_value_t = 10)]
    pub record_seconds: u64,
}

/// The report text. Nothing plugged in is not an error.
pub fn report(args: &DevicesArgs) -> anyhow::Result<String> {
    let user = UserIdentity::current()
        .map_err(anyhow::Error::msg)
        .context("finding this process's user and groups")?;
    let roots = ScanRoots {
        sysfs: args.sysfs.clone(),
        dev: args.dev.clone(),
        group_file: args.group_file.clone(),
    };
    let groups = Groups::load(&roots.group_file);
    #[allow(unused_mut)]
    let mut text = render(&scan(&roots, &user), &user, &groups);
    #[cfg(feature = "hid")]
    {
        use std::fmt::Write as _;
        match maploc_devices::hid::libusb_report() {
            Ok(r) => text.push_str(&r.render()),
            Err(e) => {
                let _ = writeln!(text, "libusb: {e}");
            }
        }
        match maploc_devices::hid::hidapi_paths() {
            Ok(p) if p.is_empty() => {
                text.push_str("hidapi (hidraw): no PhidgetSpatial 06c2:0033\n")
            }
            Ok(p) => {
                let _ = writeln!(text, "hidapi (hidraw): PhidgetSpatial at {}", p.join(", "));
            }
            Err(e) => {
                let _ = writeln!(text, "hidapi: {e}");
            }
        }
    }
    Ok(text)
}

pub fn run(args: DevicesArgs) -> anyhow::Result<()> {
    print!("{}", report(&args)?);
    #[cfg(feature = "hid")]
    if let Some(path) = &args.record_imu {
        record_imu(path, args.record_seconds)?;
    }
    #[cfg(feature = "hid")]
    if let Some(secs) = args.watch {
        println!("watching USB hotplug for {secs} s (Ctrl-C to stop)");
        maploc_devices::hid::watch_hotplug(std::time::Duration::from_secs(secs), |e| {
            println!("  {e}")
        })
        .map_err(anyhow::Error::msg)?;
    }
    Ok(())
}

/// Records the board's traffic through the real driver, so the trace replays strictly.
#[cfg(feature = "hid")]
fn record_imu(path: &std::path::Path, seconds: u64) -> anyhow::Result<()> {
    use maploc_devices::hid::HidrawTransport;
    use maploc_devices::phidget::trace::RecordingTransport;
    use maploc_devices::phidget::{PhidgetConfig, PhidgetImu};
    use maploc_devices::{ImuSource, SourceError};
    use std::time::{Duration, Instant};

    let name = path.display().to_string();
    let rec = RecordingTransport::new(HidrawTransport::new(None), &name);
    println!(
        "recording the PhidgetSpatial for {seconds} s into {name}; keep it still for the first 2 s"
    );
    let mut imu = PhidgetImu::open(rec, PhidgetConfig::default())?;
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < Duration::from_secs(seconds) {
        match imu.next_sample(Duration::from_millis(100)) {
            Ok(_) => n += 1,
            Err(SourceError::Timeout { .. }) => {}
            Err(e) => {
                println!("stopped early: {e}");
                break;
            }
        }
    }
    imu.transport()
        .save(path)
        .with_context(|| format!("writing the trace {name}"))?;
    println!("{n} samples; {:?}", imu.stats());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::fs;
    use std::os::unix::fs::PermissionsExt;

    fn args(root: &std::path::Path) -> DevicesArgs {
        DevicesArgs {
            sysfs: root.join("sys"),
            dev: root.join("dev"),
            group_file: root.join("group"),
            #[cfg(feature = "hid")]
            watch: None,
            #[cfg(feature = "hid")]
            record_imu: None,
            #[cfg(feature = "hid")]
            record_seconds: 10,
        }
    }

    #[test]
    fn this_machine_reports_without_error() {
        let text = report(&DevicesArgs {
            sysfs: "/sys".into(),
            dev: "/dev".into(),
            group_file: "/etc/group".into(),
            #[cfg(feature = "hid")]
            watch: None,
            #[cfg(feature = "hid")]
            record_imu: None,
            #[cfg(feature = "hid")]
            record_seconds: 10,
        })
        .unwrap();
        assert!(
            text.contains("06c2:0033") || text.contains("PhidgetSpatial"),
            "{text}"
        );
    }

    #[test]
    fn a_fake_tree_with_nothing_plugged_in_says_so() {
        let tmp = tempfile::tempdir().unwrap();
        fs::create_dir_all(tmp.path().join("sys/bus/usb/devices/usb1")).unwrap();
        fs::write(
            tmp.path().join("sys/bus/usb/devices/usb1/idVendor"),
            "1d6b\n",
        )
        .unwrap();
        fs::write(
            tmp.path().join("sys/bus/usb/devices/usb1/idProduct"),
            "0002\n",
        )
        .unwrap();
        let text = report(&args(tmp.path())).unwrap();
        assert!(
            text.starts_with("No Xtion or PhidgetSpatial is plugged in."),
            "{text}"
        );
    }

    #[test]
    fn a_fake_xtion_is_listed_with_its_access() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path().join("sys/bus/usb/devices/1-1");
        fs::create_dir_all(&d).unwrap();
        for (k, v) in [
            ("idVendor", "1d27"),
            ("idProduct", "0600"),
            ("busnum", "1"),
            ("devnum", "4"),
            ("bcdDevice", "0001"),
            ("serial", "X123"),
        ] {
            fs::write(d.join(k), format!("{v}\n")).unwrap();
        }
        let node = tmp.path().join("dev/bus/usb/001/004");
        fs::create_dir_all(node.parent().unwrap()).unwrap();
        fs::write(&node, "").unwrap();
        fs::set_permissions(&node, fs::Permissions::from_mode(0o666)).unwrap();
        let text = report(&args(tmp.path())).unwrap();
        assert!(
            text.contains("ASUS Xtion (PS1080) 1d27:0600 at bus 001 address 004"),
            "{text}"
        );
        assert!(
            text.contains("serial:   X123") && text.contains("access:   ok"),
            "{text}"
        );
    }
}
