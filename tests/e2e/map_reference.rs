//! `maploc map reference`: each frame registered to the map from its given pose.

use maploc_e2e::{maploc, stderr_failed, stdout_ok};

use crate::run_daemon::simulate;

#[test]
fn the_reference_of_a_simulated_flight_is_its_truth_and_a_missing_ground_truth_is_named() {
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "1"]);
    let d = dir.path().to_str().unwrap();
    let reference = dir.path().join("reference.txt");
    let out = stdout_ok(&maploc(&[
        "map",
        "reference",
        d,
        "--out",
        reference.to_str().unwrap(),
    ]));
    assert!(out.contains("registered 31 of 31 frames"), "{out}");
    // The simulator's map is where its truth says: registration moves the given poses by
    // no more than single frames' own ICP error (a few mm at 320x240).
    let truth = dir.path().join("sequence_1/groundtruth.txt");
    let eval = stdout_ok(&maploc(&[
        "eval",
        "--gt",
        truth.to_str().unwrap(),
        "--est",
        reference.to_str().unwrap(),
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_str(&eval).expect("eval --json");
    let rmse = v["ate"]["translation_m"]["rmse"]
        .as_f64()
        .expect("ATE rmse");
    assert!(rmse < 0.01, "reference {rmse} m from the truth: {eval}");

    std::fs::remove_file(&truth).unwrap();
    let err = stderr_failed(&maploc(&[
        "map",
        "reference",
        d,
        "--out",
        reference.to_str().unwrap(),
    ]));
    assert!(err.contains("no groundtruth.txt"), "{err}");
}
