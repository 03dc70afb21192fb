//! `maploc register`, run as a user would, on the Stanford bunny pair: the PCL-compatible
//! point-to-point must print PCL 1.13's own result (tests/fixtures/pcl_icp_bunny/).

use std::process::Output;

use maploc_e2e::{fixture, stdout_ok};

fn maploc(args: &[&str]) -> Output {
    maploc_e2e::maploc(&[&["register"], args].concat())
}

fn path(rel: &str) -> String {
    fixture(rel).to_str().unwrap().to_owned()
}

/// The 4x4 printed after `T_target_source:`.
fn printed_matrix(text: &str) -> Vec<f64> {
    let mut lines = text
        .lines()
        .skip_while(|l| !l.starts_with("T_target_source:"))
        .skip(1);
    (0..4)
        .flat_map(|_| {
            lines
                .next()
                .expect("4 rows")
                .split_whitespace()
                .map(|x| x.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        })
        .collect()
}

fn pcl_matrix() -> Vec<f64> {
    std::fs::read_to_string(fixture("pcl_icp_bunny/pcl_icp_bun0_to_bun4_iter50.txt"))
        .unwrap()
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect()
}

#[test]
fn p2p_prints_pcl_result_and_diagnostics() {
    let (src, tgt) = (path("pcl_bunny/bun0.pcd"), path("pcl_bunny/bun4.pcd"));
    let text = stdout_ok(&maploc(&[
        "--source",
        &src,
        "--target",
        &tgt,
        "--method",
        "p2p",
        "--max-iter",
        "50",
        "--max-corr",
        "0.05",
    ]));
    let m = printed_matrix(&text);
    for (a, b) in m.iter().zip(pcl_matrix()) {
        assert!((a - b).abs() < 2e-5, "{m:?}\n{text}");
    }
    for needle in [
        "stop: fitness_epsilon",
        "(converged)",
        "inlier ratio 1.000",
        "degeneracy: min eigenvalue",
        "times (ms)",
    ] {
        assert!(text.contains(needle), "missing {needle:?} in\n{text}");
    }

    let json = stdout_ok(&maploc(&[
        "--source",
        &src,
        "--target",
        &tgt,
        "--method",
        "p2p",
        "--max-iter",
        "50",
        "--max-corr",
        "0.05",
        "--json",
    ]));
    for key in [
        "\"transform\"",
        "\"iterations\": 18",
        "\"stop\": \"fitness_epsilon\"",
        "\"converged\": true",
        "\"fitness\"",
        "\"inlier_ratio\"",
        "\"covariance\"",
        "\"times_ms\"",
        "\"align\"",
    ] {
        assert!(json.contains(key), "missing {key} in\n{json}");
    }
}

#[test]
fn init_file_and_point_to_plane() {
    let dir = tempfile::tempdir().unwrap();
    let init = dir.path().join("init.txt");
    // Start from PCL's answer (as 3x4): point-to-point stays there.
    let m = pcl_matrix();
    let rows: Vec<String> = m[..12]
        .chunks(4)
        .map(|r| {
            r.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect();
    std::fs::write(&init, rows.join("\n")).unwrap();
    let (src, tgt) = (path("pcl_bunny/bun0.pcd"), path("pcl_bunny/bun4.pcd"));
    let text = stdout_ok(&maploc(&[
        "--source",
        &src,
        "--target",
        &tgt,
        "--init",
        init.to_str().unwrap(),
        "--method",
        "p2p",
        "--max-corr",
        "0.05",
    ]));
    let out = printed_matrix(&text);
    for (a, b) in out.iter().zip(&m) {
        assert!((a - b).abs() < 1e-3, "{out:?}");
    }
    // Point-to-plane from identity converges and rotates towards the stated 34.4 deg truth.
    let text = stdout_ok(&maploc(&[
        "--source", &src, "--target", &tgt, "--voxel", "0.005",
    ]));
    assert!(text.contains("(converged)"), "{text}");
    let r = printed_matrix(&text);
    let angle = ((r[0] + r[5] + r[10] - 1.0) / 2.0).acos().to_degrees();
    assert!((28.0..36.0).contains(&angle), "{angle} deg\n{text}");
}

#[test]
fn bad_inputs_name_the_file() {
    let tgt = path("pcl_bunny/bun4.pcd");
    let out = maploc(&["--source", "/nonexistent/frame.pcd", "--target", &tgt]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("source cloud /nonexistent/frame.pcd"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let init = dir.path().join("bad_init.txt");
    std::fs::write(&init, "1 0 0 0\n0 1 0\n").unwrap();
    let out = maploc(&[
        "--source",
        &path("pcl_bunny/bun0.pcd"),
        "--target",
        &tgt,
        "--init",
        init.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad_init.txt") && err.contains("found 7 numbers"),
        "{err}"
    );
}
