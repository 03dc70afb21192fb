//! A replay through clutter the map lacks (issue #15): objects covering ~15 % of the frames'
//! points. From a prediction good to a centimetre, a registration whose correspondence gate
//! started at the schedule's 1 m paired that clutter with surfaces far away and slid 30 cm /
//! 19 deg into another minimum; the innovation gate refused it, the filter went LOST with a
//! right prediction and re-acquired a wrong pose (this flight: ATE 19.5 cm, 87 of 121 frames
//! refused). Tracking now starts its gate from how far the truth can be (`track_gate`).

#[test]
fn clutter_the_map_lacks_does_not_pull_tracking_off() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let sim = maploc_e2e::maploc(&[
        "simulate",
        d,
        "--clutter",
        "15",
        "--duration",
        "4",
        "--seed",
        "1",
        "--resolution",
        "320x240",
    ]);
    assert!(
        sim.status.success(),
        "{}",
        String::from_utf8_lossy(&sim.stderr)
    );
    let out = maploc_e2e::maploc(&["replay", d, "-s", "1"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["seconds_lost"], 0.0, "never LOST\n{stdout}");
    let ate_cm: f64 = stdout
        .lines()
        .find_map(|l| l.strip_prefix("ATE "))
        .and_then(|l| l.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no ATE line in\n{stdout}"));
    assert!(ate_cm < 2.0, "ATE {ate_cm} cm\n{stdout}");
    let frames = summary["frames"].as_array().unwrap();
    let accepted = frames.iter().filter(|f| f["verdict"] == "accepted").count();
    assert!(
        accepted >= 110,
        "{accepted} of {} frames accepted\n{stdout}",
        frames.len()
    );
    // filtered.txt: a pose per frame, each at its capture time once its fix was applied.
    let filtered = maploc_formats::tum::read_tum(dir.path().join("filtered.txt")).unwrap();
    assert_eq!(filtered.len(), frames.len());
    let gt = dir.path().join("sequence_1/groundtruth.txt");
    let eval = maploc_e2e::maploc(&[
        "eval",
        "--gt",
        gt.to_str().unwrap(),
        "--est",
        dir.path().join("filtered.txt").to_str().unwrap(),
        "--json",
    ]);
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&eval.stdout).unwrap();
    let filtered_ate_cm = report["ate"]["translation_m"]["rmse"].as_f64().unwrap() * 100.0;
    assert!(filtered_ate_cm < 2.0, "filtered ATE {filtered_ate_cm} cm");
}
