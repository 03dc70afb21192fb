//! `maploc eval`, run as a user would, on the hand-checkable pair in `tests/fixtures/eval/`
//! (`small_gt.txt`: a 1 m square; `small_est.txt`: 2 ms late, 0.1 m too high, yawed 10 deg at
//! t = 2 s). Expected figures, by hand:
//! - ATE position 100 mm everywhere (0 after --align); rotation errors 0, 0, 10, 0 deg
//!   (rmse 5, mean 2.5);
//! - RPE over 1 s and over 1 m: the same 3 pairs; translation errors 0, 0, 2 sin(5 deg) =
//!   174.3115 mm (rmse 100.6388 mm), rotation errors 0, 10, 10 deg (rmse 8.1650).

use std::process::Output;

use maploc_e2e::{fixture, stderr_failed, stdout_ok};

fn maploc(args: &[&str]) -> Output {
    maploc_e2e::maploc(&[&["eval"], args].concat())
}

fn small() -> (String, String) {
    let p = |n: &str| fixture(&format!("eval/{n}")).to_str().unwrap().to_owned();
    (p("small_gt.txt"), p("small_est.txt"))
}

/// The numbers of the table row starting with `name` (rmse mean median std min max).
fn row(text: &str, name: &str) -> Vec<f64> {
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(name))
        .unwrap_or_else(|| panic!("no row {name} in\n{text}"));
    line[line.find(name).unwrap() + name.len()..]
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect()
}

fn close(got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() <= 1e-4, "{got:?} vs {want:?}");
    }
}

#[test]
fn table_has_the_hand_computed_figures() {
    let (gt, est) = small();
    let text = stdout_ok(&maploc(&["--gt", &gt, "--est", &est]));
    assert!(
        text.contains("matched 4 of 4 estimate / 4 ground-truth poses"),
        "{text}"
    );
    assert!(text.contains("alignment: none"), "{text}");
    close(
        &row(&text, "ATE position"),
        &[100.0, 100.0, 100.0, 0.0, 100.0, 100.0],
    );
    close(
        &row(&text, "ATE rotation"),
        &[5.0, 2.5, 0.0, 4.3301, 0.0, 10.0],
    );
    for tag in ["RPE/1 s", "RPE/1 m"] {
        close(
            &row(&text, &format!("{tag} translation")),
            &[100.6388, 58.1038, 0.0, 82.1712, 0.0, 174.3115],
        );
        close(
            &row(&text, &format!("{tag} rotation")),
            &[8.1650, 6.6667, 10.0, 4.7140, 0.0, 10.0],
        );
    }
    assert_eq!(text.matches("3 pairs").count(), 2, "{text}");
}

#[test]
fn align_removes_the_offset_and_json_carries_the_report() {
    let (gt, est) = small();
    let text = stdout_ok(&maploc(&["--gt", &gt, "--est", &est, "--align"]));
    assert!(text.contains("alignment: SE(3)"), "{text}");
    let ate = row(&text, "ATE position");
    assert!(ate.iter().all(|v| v.abs() < 1e-4), "{text}");
    close(
        &row(&text, "ATE rotation"),
        &[5.0, 2.5, 0.0, 4.3301, 0.0, 10.0],
    );

    let json = stdout_ok(&maploc(&[
        "--gt",
        &gt,
        "--est",
        &est,
        "--json",
        "--delta-d",
        "0",
    ]));
    for key in [
        "\"gt\":",
        "\"ate\":",
        "\"translation_m\":",
        "\"rotation_deg\":",
        "\"rpe_time\":",
        "\"matched\": 4",
        "\"pairs\": 3",
        "\"align\": \"none\"",
        "\"rpe_distance\": null",
    ] {
        assert!(json.contains(key), "missing {key} in {json}");
    }
    assert!(json.trim_start().starts_with('{') && json.trim_end().ends_with('}'));
}

#[test]
fn plot_is_an_svg_with_both_panels() {
    let (gt, est) = small();
    let dir = tempfile::tempdir().unwrap();
    let svg_path = dir.path().join("eval.svg");
    stdout_ok(&maploc(&[
        "--gt",
        &gt,
        "--est",
        &est,
        "--plot",
        svg_path.to_str().unwrap(),
    ]));
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..100.min(svg.len())]);
    assert!(svg.contains("Top view (MAP x-y)") && svg.contains("Position error per axis"));
}

#[test]
fn bad_inputs_are_named() {
    let (gt, est) = small();
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("absent.txt");
    let err = stderr_failed(&maploc(&["--gt", &gt, "--est", missing.to_str().unwrap()]));
    assert!(
        err.contains("cannot read the estimate (--est)") && err.contains("absent.txt"),
        "{err}"
    );

    let bad = dir.path().join("bad.txt");
    std::fs::write(&bad, "0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n").unwrap();
    let err = stderr_failed(&maploc(&["--gt", bad.to_str().unwrap(), "--est", &est]));
    assert!(err.contains("bad.txt:2: expected 8 columns"), "{err}");

    let err = stderr_failed(&maploc(&[
        "--gt",
        &gt,
        "--est",
        &est,
        "--max-diff",
        "0.001",
    ]));
    assert!(
        err.contains("no estimate stamp lies within 0.001 s"),
        "{err}"
    );

    let nowhere = dir.path().join("no_such_dir").join("eval.svg");
    let err = stderr_failed(&maploc(&[
        "--gt",
        &gt,
        "--est",
        &est,
        "--plot",
        nowhere.to_str().unwrap(),
    ]));
    assert!(
        err.contains("cannot write the plot to") && err.contains("no_such_dir"),
        "{err}"
    );

    let err = stderr_failed(&maploc(&[
        "--gt",
        &gt,
        "--est",
        &est,
        "--plot",
        dir.path().join("p.svg").to_str().unwrap(),
        "--map",
        missing.to_str().unwrap(),
    ]));
    assert!(
        err.contains("cannot read the map for the plot") && err.contains("absent.txt"),
        "{err}"
    );

    let err = stderr_failed(&maploc(&["--gt", &gt, "--est", &est, "--delta-t=-1"]));
    assert!(err.contains("--delta-t must be a non-negative"), "{err}");
}
