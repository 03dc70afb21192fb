//! `maploc map prepare` on a real map (the fast_gicp LiDAR scan): the per-step table, the
//! output and its sidecar, the warning for a chain that removes most of the map, and errors
//! that name the file.

use std::path::Path;
use std::process::Output;

use maploc_formats::pcd::read_pcd;

fn maploc(args: &[&str]) -> Output {
    maploc_e2e::maploc(&[&["map", "prepare"], args].concat())
}

fn raw_map() -> String {
    format!(
        "{}/fixtures/lidar_pair/251370668.pcd",
        env!("CARGO_MANIFEST_DIR")
    )
}

/// The `in out` counts of a step's table row.
fn row(stdout: &str, step: &str) -> (usize, usize) {
    let line = stdout
        .lines()
        .find(|l| l.split_whitespace().next() == Some(step))
        .unwrap_or_else(|| panic!("no {step} row in\n{stdout}"));
    let nums: Vec<usize> = line
        .split_whitespace()
        .filter_map(|t| t.parse().ok())
        .collect();
    // in, out, removed (the parameters column may hold numbers too: take the last three).
    let [i, o, r] = nums[nums.len() - 3..] else {
        panic!("{line}")
    };
    assert_eq!(i - o, r, "{line}");
    (i, o)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn prepares_a_real_map_with_table_output_and_sidecar() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("map.pcd");
    let o = maploc(&[
        &raw_map(),
        out.to_str().unwrap(),
        "--encoding",
        "binary_compressed",
    ]);
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{stdout}\n{}", text(&o.stderr));
    // 69,088 points, none NaN (README); the default chain: voxel 0.05 then SOR 50 / 3.
    assert_eq!(row(&stdout, "nan"), (69_088, 69_088));
    let (vin, vout) = row(&stdout, "voxel");
    let (sin, sout) = row(&stdout, "sor");
    assert_eq!((vin, sin), (69_088, vout));
    assert!(vout < vin && sout < sin && sout > sin * 9 / 10, "{stdout}");
    assert_eq!(row(&stdout, "total"), (69_088, sout));
    assert!(!text(&o.stderr).contains("warning"), "{}", text(&o.stderr));

    let map = read_pcd(&out).unwrap();
    assert_eq!(map.len(), sout);
    assert_eq!(map.count_finite(), sout);
    let sidecar = std::fs::read_to_string(dir.path().join("map.pcd.prepared.toml")).unwrap();
    for expected in [
        format!("points = {sout}"),
        "input_points = 69088".into(),
        "encoding = \"binary_compressed\"".into(),
        format!("map_bytes = {}", std::fs::metadata(&out).unwrap().len()),
        "[chain.sor]".into(),
        "mean_k = 50".into(),
    ] {
        assert!(
            sidecar.contains(&expected),
            "{expected:?} not in\n{sidecar}"
        );
    }
    assert!(!sidecar.contains("[chain.ror]"), "{sidecar}");
}

#[test]
fn flags_override_the_chain_and_a_destructive_step_warns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("thesis.pcd");
    // The thesis chain: voxel 0.1, SOR 50 / 3, ROR 0.06 / 4 — ROR wipes out the map.
    let o = maploc(&[
        &raw_map(),
        out.to_str().unwrap(),
        "--voxel",
        "0.1",
        "--ror",
        "0.06,4",
        "--encoding",
        "ascii",
    ]);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    let (rin, rout) = row(&stdout, "ror");
    assert!(rout * 2 < rin, "{stdout}");
    assert!(stderr.contains("warning: ror removed"), "{stderr}");
    assert!(stderr.contains("--ror 0.2,4"), "{stderr}");
    if rout > 0 {
        assert!(o.status.success(), "{stderr}");
        assert_eq!(read_pcd(&out).unwrap().len(), rout);
    } else {
        assert!(
            !o.status.success() && stderr.contains("removed every point"),
            "{stderr}"
        );
    }

    // `off` drops a configured step: voxel only.
    let o = maploc(&[&raw_map(), out.to_str().unwrap(), "--sor", "off"]);
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        !stdout.lines().any(|l| l.trim_start().starts_with("sor")),
        "{stdout}"
    );
    assert_eq!(read_pcd(&out).unwrap().len(), row(&stdout, "voxel").1);
}

#[test]
fn config_file_sets_the_chain() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("maploc.toml");
    std::fs::write(&cfg, "[map]\nvoxel_leaf_m = 0.2\n").unwrap();
    let out = dir.path().join("coarse.pcd");
    let o = maploc(&[
        &raw_map(),
        out.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let stdout = text(&o.stdout);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        stdout.contains("leaf 0.2 m") && !stdout.contains("\n  sor"),
        "{stdout}"
    );

    std::fs::write(&cfg, "[map]\nvoxel_leaf = 0.2\n").unwrap();
    let o = maploc(&[
        &raw_map(),
        out.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    let stderr = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("maploc.toml:2:1") && stderr.contains("`voxel_leaf`"),
        "{stderr}"
    );
}

#[test]
fn bad_input_fails_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.pcd");
    let missing = dir.path().join("no_such_map.pcd");
    let o = maploc(&[missing.to_str().unwrap(), out.to_str().unwrap()]);
    let stderr = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("no_such_map.pcd") && stderr.contains("cannot open"),
        "{stderr}"
    );

    let bad = dir.path().join("garbled.pcd");
    std::fs::write(
        &bad,
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n1 2 3\n4 five 6\n",
    )
    .unwrap();
    let o = maploc(&[bad.to_str().unwrap(), out.to_str().unwrap()]);
    let stderr = text(&o.stderr);
    assert!(!o.status.success());
    assert!(
        stderr.contains("garbled.pcd: line 11, column 3"),
        "{stderr}"
    );
    assert!(!Path::new(&out).exists() && !dir.path().join("out.pcd.prepared.toml").exists());
}

#[test]
fn the_index_kept_beside_a_prepared_map_is_loaded_and_a_damaged_one_rebuilt_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let run = |args: &[&str]| maploc_e2e::maploc(args);
    let o = run(&["simulate", d, "--duration", "1", "--resolution", "160x120"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let map = dir.path().join("map.pcd");
    let m = map.to_str().unwrap();
    let o = maploc(&[m, m, "--voxel", "off", "--sor", "off"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let index = dir.path().join("map.pcd.index");
    assert!(
        text(&o.stdout).contains(&format!("wrote {}", index.display())),
        "{}",
        text(&o.stdout)
    );
    let replay = || run(&["replay", d, "-s", "1"]);
    let o = replay();
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert!(o.status.success(), "{stderr}");
    assert!(stderr.contains("index loaded from"), "{stderr}");
    assert!(!stderr.contains("warning"), "{stderr}");
    let ate = |s: &str| s.lines().find(|l| l.starts_with("ATE")).map(str::to_owned);
    let loaded_ate = ate(&stdout).expect("an ATE line");
    // One byte flipped: not trusted, indexed again with one warning, the same result.
    let mut bytes = std::fs::read(&index).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(&index, &bytes).unwrap();
    let o = replay();
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert!(o.status.success(), "{stderr}");
    assert_eq!(stderr.matches("warning").count(), 1, "{stderr}");
    assert!(
        stderr.contains("map.pcd.index is damaged") && stderr.contains("indexed in"),
        "{stderr}"
    );
    assert_eq!(
        ate(&stdout),
        Some(loaded_ate),
        "the same localization either way"
    );
    // `map index` writes a fresh one.
    let o = run(&["map", "index", m]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&replay().stderr).contains("index loaded from"));
}
