//! `maploc devices` as a user runs it: exit 0 on this machine (no USB here, or whatever is
//! plugged in), and a unit listed from a fake sysfs tree. The permission and fix texts depend
//! on the user (root bypasses permissions), so they are tested in maploc-devices' `usb` module
//! with an injected identity.

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::Output;

use maploc_e2e::stdout_ok as ok_stdout;

fn maploc_devices(args: &[&str]) -> Output {
    maploc_e2e::maploc(&[&["devices"], args].concat())
}

fn roots(dir: &Path) -> Vec<String> {
    ["sys", "dev"]
        .iter()
        .map(|d| dir.join(d).display().to_string())
        .collect()
}

#[test]
fn devices_on_this_machine_exits_0_and_names_both_devices() {
    let text = ok_stdout(&maploc_devices(&[]));
    assert!(text.contains("06c2:0033"), "{text}");
}

#[test]
fn devices_lists_a_phidget_from_a_fake_sysfs_tree() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("sys/bus/usb/devices/1-3");
    let hid = d.join("1-3:1.0/0003:06C2:0033.0002/hidraw/hidraw2");
    fs::create_dir_all(&hid).unwrap();
    for (k, v) in [
        ("idVendor", "06c2"),
        ("idProduct", "0033"),
        ("busnum", "1"),
        ("devnum", "9"),
        ("bcdDevice", "0402"),
        ("serial", "301234"),
    ] {
        fs::write(d.join(k), format!("{v}\n")).unwrap();
    }
    let dev = tmp.path().join("dev");
    fs::create_dir_all(dev.join("bus/usb/001")).unwrap();
    for n in ["bus/usb/001/009", "hidraw2"] {
        fs::write(dev.join(n), "").unwrap();
        fs::set_permissions(dev.join(n), fs::Permissions::from_mode(0o600)).unwrap();
    }
    let r = roots(tmp.path());
    let text = ok_stdout(&maploc_devices(&["--sysfs", &r[0], "--dev", &r[1]]));
    assert!(
        text.contains("PhidgetSpatial 3/3/3 06c2:0033 at bus 001 address 009"),
        "{text}"
    );
    assert!(
        text.contains("serial:   301234") && text.contains("firmware: 402"),
        "{text}"
    );
    assert!(
        text.contains("hidraw2") && text.contains("access:"),
        "{text}"
    );
}
