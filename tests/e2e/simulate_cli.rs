//! `maploc simulate`, run as a user would: a tiny sequence written, read back with the
//! sequence reader, and its argument errors.

use std::process::Output;

fn maploc(args: &[&str]) -> Output {
    maploc_e2e::maploc(&[&["simulate"], args].concat())
}

#[test]
fn simulate_writes_a_readable_sequence_with_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("room");
    let d = out_dir.to_str().unwrap();
    let args = [
        d,
        "--trajectory",
        "figure8",
        "--duration",
        "1.5",
        "--resolution",
        "40x30",
        "--rate",
        "10",
        "--tilted-map",
        "--kidnap",
        "1.0",
        "--origin-error",
        "5,3",
        "--map-spacing",
        "0.1",
        "--time-offset-ms",
        "-5",
    ];
    let out = maploc(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seq =
        maploc_formats::sequence::read_sequence(&out_dir, 1).expect("the sequence reads back");
    assert_eq!(seq.frames.len(), 16);
    assert_eq!(seq.imu.len(), 376);
    assert_eq!(seq.ground_truth.len(), 376);
    assert!(seq
        .frames
        .iter()
        .all(|f| f.cloud.width == 40 && f.cloud.height == 30));
    // The camera stamps 5 ms early, so the first frame is the sequence zero.
    assert_eq!(seq.frames[0].t.nanos(), 0);
    assert_eq!(seq.imu[0].sample.t.nanos(), 5_000_000);
    let map = maploc_formats::pcd::read_pcd(out_dir.join("map.pcd")).unwrap();
    assert!(map.len() > 1000);
    let s = out_dir.join("sequence_1");
    let info = std::fs::read_to_string(s.join("sim_info.json")).unwrap();
    assert!(
        info.contains("\"kidnap\": {") && info.contains("true_origin_3x4"),
        "{info}"
    );
    let biases = std::fs::read_to_string(s.join("true_biases.txt")).unwrap();
    assert_eq!(biases.lines().count(), 377);
    // A second run into the same sequence is refused and names it.
    let again = maploc(&args);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        !again.status.success() && err.contains("sequence_1"),
        "{err}"
    );
}

#[test]
fn simulate_argument_errors_name_the_flag() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let out = maploc(&[d, "--resolution", "640by480"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("--resolution"),
        "{err}"
    );
    let out = maploc(&[d, "--duration", "0"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("duration_s"), "{err}");
    let out = maploc(&[d, "--kidnap", "50", "--duration", "2"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("kidnap.t_s"), "{err}");
}
