//! Hardware in the loop (feature `hil`): `maploc run` and `maploc record` on the plugged-in
//! Xtion and PhidgetSpatial, 10 s each, their measured rates, and the recording replayed.
//! CI only builds these. With both devices plugged in and openable (`maploc devices`), the
//! rig still for the first seconds (the rest segment), and a map of the room:
//!
//! ```sh
//! MAPLOC_HIL_MAP=/path/to/map.pcd MAPLOC_HIL_ORIGIN=/path/to/origin.txt \
//!   cargo test -p maploc-e2e --features hil --test e2e -- hil --test-threads=1 --nocapture
//! ```
//! `MAPLOC_HIL_ORIGIN`: the rig's start pose in the map (`origin.txt`: a 4x4 or 3x4 matrix).
#![cfg(feature = "hil")]

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use maploc_e2e::{maploc, maploc_binary, stdout_ok};

fn from_env(name: &str) -> PathBuf {
    let p = std::env::var_os(name)
        .map(PathBuf::from)
        .unwrap_or_else(|| panic!("set {name} (see tests/e2e/hil.rs)"));
    assert!(p.exists(), "{name} = {} does not exist", p.display());
    p
}

/// The first number after `key` in `text`.
fn number_after(text: &str, key: &str) -> f64 {
    let at = text
        .find(key)
        .unwrap_or_else(|| panic!("no '{key}' in:\n{text}"));
    text[at + key.len()..]
        .split(|c: char| !(c.is_ascii_digit() || c == '.'))
        .find(|s| !s.is_empty())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no number after '{key}' in:\n{text}"))
}

#[test]
fn hil_run_streams_at_the_device_rates() {
    let (map, origin) = (from_env("MAPLOC_HIL_MAP"), from_env("MAPLOC_HIL_ORIGIN"));
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let target = format!("udp:{}", socket.local_addr().unwrap());
    let out = Command::new(maploc_binary())
        .args(["run", "--source", "devices", "--mavlink", &target])
        .args([
            "--map",
            map.to_str().unwrap(),
            "--origin",
            origin.to_str().unwrap(),
        ])
        .args(["--rest", "2", "--duration", "10"])
        .output()
        .expect("maploc run starts");
    let stdout = stdout_ok(&out);
    println!("{stdout}");
    // 10 s at 250 Hz and 30 Hz, a little lost to start-up.
    assert!(number_after(&stdout, "imu samples ") >= 2250.0, "IMU rate");
    assert!(
        number_after(&stdout, "depth frames read ") >= 270.0,
        "depth rate"
    );
}

#[test]
fn hil_record_then_replay() {
    let (map, origin) = (from_env("MAPLOC_HIL_MAP"), from_env("MAPLOC_HIL_ORIGIN"));
    let dir = tempfile::tempdir().unwrap();
    let out = maploc(&[
        "record",
        dir.path().to_str().unwrap(),
        "--source",
        "devices",
        "--rest",
        "2",
        "--duration",
        "10",
        "--origin",
        origin.to_str().unwrap(),
    ]);
    println!("{}", stdout_ok(&out));
    let seq = dir.path().join("sequence_1");
    let lines = |f: &str| {
        std::fs::read_to_string(seq.join(f))
            .unwrap_or_else(|e| panic!("{f}: {e}"))
            .lines()
            .count()
    };
    assert!(lines("imus_data.txt") >= 2000, "IMU samples recorded");
    assert!(lines("clouds_data.txt") >= 240, "depth frames recorded");
    std::fs::copy(&map, dir.path().join("map.pcd")).unwrap();
    let replayed = maploc(&["replay", dir.path().to_str().unwrap(), "-s", "1"]);
    println!("{}", stdout_ok(&replayed));
}
