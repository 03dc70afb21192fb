//! Our numbers equal evo's on the committed pair `tests/fixtures/eval/evo_{gt,est}.txt`.
//!
//! The expected figures were produced once by evo 1.38.1 (`evo_ape tum` / `evo_rpe tum`, the
//! commands are in `tests/fixtures/eval/README.md`), read from the `stats.json` of each
//! `--save_results` archive. evo has no time unit for RPE deltas; on this estimate (one pose
//! every 20 ms) our 1 s delta selects the same pairs as evo's `--delta 50 --delta_unit f`.

use std::path::PathBuf;

use maploc_eval::{
    ate, rpe_distance, rpe_time, AlignMode, AteOptions, RpeOptions, RpeReport, Stats,
};
use maploc_formats::tum::read_tum;
use maploc_geom::StampedPose;

fn fixture(name: &str) -> Vec<StampedPose> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/eval")
        .join(name);
    read_tum(&path).unwrap_or_else(|e| panic!("{e}"))
}

/// evo's stats.json order: rmse, mean, median, std, min, max, sse.
fn assert_matches(what: &str, ours: &Stats, evo: [f64; 7]) {
    let got = [
        ours.rmse,
        ours.mean,
        ours.median,
        ours.std,
        ours.min,
        ours.max,
        ours.sse,
    ];
    let names = ["rmse", "mean", "median", "std", "min", "max", "sse"];
    for ((g, e), n) in got.iter().zip(evo).zip(names) {
        let rel = (g - e).abs() / e.abs();
        assert!(
            rel < 1e-9,
            "{what} {n}: ours {g}, evo {e} (relative {rel:e})"
        );
    }
}

fn load() -> (Vec<StampedPose>, Vec<StampedPose>) {
    (fixture("evo_gt.txt"), fixture("evo_est.txt"))
}

#[test]
fn ate_unaligned_equals_evo_ape() {
    let (gt, est) = load();
    let r = ate(&gt, &est, &AteOptions::default()).unwrap();
    assert_eq!(r.matched, 951);
    // evo_ape tum evo_gt.txt evo_est.txt [-r angle_deg]
    assert_matches(
        "ATE translation",
        &r.translation_m,
        [
            0.06868733521177879,
            0.06569124857564532,
            0.06378080226839426,
            0.02006514089330163,
            0.019695606946727957,
            0.12001748156831146,
            4.4867704675889994,
        ],
    );
    assert_matches(
        "ATE rotation",
        &r.rotation_deg,
        [
            1.1430063546822544,
            1.104635046001913,
            1.0970532375867736,
            0.29367489165464405,
            0.21914245682869815,
            2.1970391330657844,
            1242.4468140286588,
        ],
    );
}

#[test]
fn ate_aligned_equals_evo_ape_align() {
    let (gt, est) = load();
    let se3 = AteOptions {
        align: AlignMode::Se3,
        ..Default::default()
    };
    let r = ate(&gt, &est, &se3).unwrap();
    // evo_ape tum ... --align [-r angle_deg]
    assert_matches(
        "ATE translation (SE3)",
        &r.translation_m,
        [
            0.04103985677064695,
            0.03818930808640288,
            0.03707972533245849,
            0.015028193225967653,
            0.006173581780802016,
            0.08404822474584857,
            1.6017406214112107,
        ],
    );
    let se3_rotation = [
        0.8111191752361921,
        0.7687104696999256,
        0.7673818131639787,
        0.2588407429473968,
        0.1117110499129223,
        1.6722819710019219,
        625.6765149304844,
    ];
    assert_matches("ATE rotation (SE3)", &r.rotation_deg, se3_rotation);

    let sim3 = AteOptions {
        align: AlignMode::Sim3,
        ..Default::default()
    };
    let r = ate(&gt, &est, &sim3).unwrap();
    // evo_ape tum ... --align --correct_scale [-r angle_deg]
    assert_matches(
        "ATE translation (Sim3)",
        &r.translation_m,
        [
            0.0400367198845878,
            0.037102318448888685,
            0.035571601204380465,
            0.01504516217374215,
            0.0038094796673665485,
            0.09005714636778216,
            1.5243949311002176,
        ],
    );
    // Scale does not change orientations: the same rotation errors as SE(3).
    assert_matches("ATE rotation (Sim3)", &r.rotation_deg, se3_rotation);
    let scale = r.alignment.unwrap().scale;
    assert!((scale - 0.9945693703049115).abs() < 1e-9, "scale {scale}");
}

fn check_rpe(what: &str, r: &RpeReport, pairs: usize, trans: [f64; 7], rot: [f64; 7]) {
    assert_eq!(r.pairs, pairs, "{what} pair count");
    assert_matches(&format!("{what} translation"), &r.translation_m, trans);
    assert_matches(&format!("{what} rotation"), &r.rotation_deg, rot);
}

#[test]
fn rpe_over_one_second_equals_evo_rpe_50_frames() {
    let (gt, est) = load();
    let r = rpe_time(&gt, &est, 1.0, &RpeOptions::default()).unwrap();
    // evo_rpe tum ... --delta 50 --delta_unit f [-r angle_deg]
    check_rpe(
        "RPE 1 s",
        &r,
        19,
        [
            0.032457839055401186,
            0.030277901337091954,
            0.030747109275012813,
            0.011694443414188294,
            0.005998737028065013,
            0.054765360215619625,
            0.020016715006780206,
        ],
        [
            0.664597536366799,
            0.6379063245457505,
            0.64492491521806,
            0.1864548375595287,
            0.3249742648894819,
            1.043119288899672,
            8.392107821551555,
        ],
    );
}

#[test]
fn rpe_over_one_metre_equals_evo_rpe_1_m() {
    let (gt, est) = load();
    let r = rpe_distance(&gt, &est, 1.0, &RpeOptions::default()).unwrap();
    // evo_rpe tum ... --delta 1 --delta_unit m [-r angle_deg]
    check_rpe(
        "RPE 1 m",
        &r,
        26,
        [
            0.035472572148281555,
            0.03288389485770472,
            0.031970885247570385,
            0.013302361963292894,
            0.008554223311996957,
            0.05987313406960672,
            0.03271588774519105,
        ],
        [
            0.7897040043989072,
            0.7053548998735756,
            0.7556477293329924,
            0.3551153049194129,
            0.10346708864153807,
            1.5632965741234026,
            16.2144427786554,
        ],
    );
}
