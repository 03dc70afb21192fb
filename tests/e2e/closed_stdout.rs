//! Unix manners: a printing subcommand whose reader has gone away (`maploc eval ... | head`)
//! ends silently, with status 0 or by SIGPIPE (141 in a shell), as `ls | head` does.

use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};

use maploc_e2e::{fixture, maploc_binary};

/// Runs `maploc ARGS` with stdout a pipe whose reading end is closed before the child starts,
/// so its first write fails with EPIPE; returns the exit status and stderr.
fn run_with_closed_stdout(args: &[&str]) -> (std::process::ExitStatus, String) {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(maploc_binary())
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .expect("maploc runs");
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn assert_quiet_end(args: &[&str]) {
    let (status, stderr) = run_with_closed_stdout(args);
    assert!(
        status.code() == Some(0) || status.signal() == Some(SIGPIPE),
        "maploc {args:?} with a closed stdout: {status:?}\nstderr: {stderr}"
    );
    assert!(
        !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
        "maploc {args:?} with a closed stdout wrote:\n{stderr}"
    );
}

/// SIGPIPE's number on every Linux architecture.
const SIGPIPE: i32 = 13;

#[test]
fn eval_ends_quietly_when_its_reader_is_gone() {
    let gt = fixture("eval/small_gt.txt");
    let est = fixture("eval/small_est.txt");
    assert_quiet_end(&[
        "eval",
        "--gt",
        gt.to_str().unwrap(),
        "--est",
        est.to_str().unwrap(),
    ]);
}

#[test]
fn register_and_map_prepare_end_quietly_when_their_reader_is_gone() {
    let bun0 = fixture("pcl_bunny/bun0.pcd");
    let bun4 = fixture("pcl_bunny/bun4.pcd");
    assert_quiet_end(&[
        "register",
        "--source",
        bun0.to_str().unwrap(),
        "--target",
        bun4.to_str().unwrap(),
        "--max-iter",
        "5",
    ]);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map.pcd");
    assert_quiet_end(&[
        "map",
        "prepare",
        bun4.to_str().unwrap(),
        out.to_str().unwrap(),
    ]);
}

#[test]
fn help_version_and_devices_end_quietly_when_their_reader_is_gone() {
    assert_quiet_end(&["--help"]);
    assert_quiet_end(&["--version"]);
    assert_quiet_end(&["devices"]);
}
