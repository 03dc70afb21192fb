//! The localizer's full matrix: every case of `sim_e2e.rs` (which runs one seed per case in
//! CI) over several seeds, printed as one table per case with a median and a worst row.
//!
//! ```text
//! cargo test --release -p maploc-fusion --test matrix -- --ignored --nocapture
//! ```
//!
//! - `MAPLOC_MATRIX_SEEDS=N` (default 5): seeds 1..=N; seed `s` is the simulator seed of every
//!   case in row `s`.
//! - `MAPLOC_MATRIX_CASES=2,7` (default all): only those cases, numbered as printed.
//! - `MAPLOC_MATRIX_THREADS=N` (default: the machine's cores): runs in parallel; the figures
//!   do not depend on it (every run is deterministic and independent).
//!
//! A measurement, not a gate: the only assertions are sanity checks. A run that errors or
//! panics fails the command, naming its case and seed, after the tables of the others.
//! Conditions are those of `sim_e2e.rs`: tilted map, origin perturbed by 5 cm / 3 deg, ESKF
//! noise densities half the simulated ones, 160x120 depth, same sequence lengths.
//!
//! Cases 13-22 add what real data has (issue #15: misregistered, cluttered, ghosted maps,
//! IMU bias walk, scale and misalignment, extrinsic and camera-delay errors), the localizer
//! configured as a user would (the stated rig, the nominal IMU model), scored against the
//! map-consistent truth. Their `Done-when` column is #15's criterion for that flight (printed,
//! not asserted: failing cases are expected until the gates learn imperfect data), and the
//! closing summary lists every case's verdict, case 11's latency ratios included.

use std::fmt::Write as _;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

mod simrun;
use simrun::imperfect::{self, Imperfection};
use simrun::{
    config, errors, errors_vs, eskf, mean_nees, mean_nees_vs, per_sample_errors, run, sim,
    trace_frames,
};

use maploc_fusion::driver::{FrameLog, RunResult};
use maploc_fusion::{LocalizerParams, Mode, TrackingState, Verdict};
use maploc_geom::pose::{pose_distance, right_difference};
use maploc_sim::{SceneKind, SimOutput, TrajectoryKind};
use nalgebra::Vector6;

// ---------------------------------------------------------------------------------------
// Runs: the shared helpers are in simrun/
// ---------------------------------------------------------------------------------------

/// Rejections per reason, for the note column ("" when none).
fn rejections(r: &RunResult) -> String {
    r.stats
        .rejected_by_reason
        .iter()
        .map(|(k, n)| format!("{k}={n}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Length of the true path, metres (shows that the flights differ).
fn path_length(sim: &SimOutput) -> f64 {
    sim.sequence
        .ground_truth
        .windows(2)
        .map(|w| (w[1].pose.translation.vector - w[0].pose.translation.vector).norm())
        .sum()
}

fn lost_frames(frames: &[FrameLog]) -> usize {
    frames
        .iter()
        .filter(|f| f.state == TrackingState::Lost)
        .count()
}

// ---------------------------------------------------------------------------------------
// Cases: each returns one row of figures for one seed
// ---------------------------------------------------------------------------------------

/// One seed's figures of a case, in the case's column order, and a free-text note.
struct Row {
    values: Vec<f64>,
    note: String,
}

const FLIGHT_COLS: &[Col] = &[
    Col::new("path m", Worse::Low, 2),
    Col::new("1st fix s", Worse::High, 3),
    Col::new("ATE cm", Worse::High, 2),
    Col::new("rot deg", Worse::High, 3),
    Col::new("ATE>0.5s", Worse::High, 2),
    Col::new("rot>0.5s", Worse::High, 3),
    Col::new("LOST fr", Worse::High, 0),
    Col::new("frames", Worse::Low, 0),
    Col::new("processed", Worse::Low, 0),
    Col::new("accepted", Worse::Low, 0),
    Col::new("rejected", Worse::High, 0),
    Col::new("NEES", Worse::FarFrom(3.0), 2),
    Col::new("n_eff", Worse::Low, 1),
    Col::new("band +-", Worse::High, 2),
    Col::new("band pos", Worse::FarFrom(0.0), 2),
    Col::new("thesis ATE", Worse::High, 2),
    Col::new("thesis rot", Worse::High, 3),
    Col::new("thesis>0.5s", Worse::High, 2),
];

/// Start of the steady-state figures, seconds. The whole-flight ATE and rotation RMSE (what
/// sim_e2e.rs asserts on) include the samples before the first accepted fix ("1st fix s") at
/// the perturbed origin's 5 cm / 3 deg: 33 ms of that in 4 s is ~0.45 cm / ~0.27 deg alone.
const STEADY_S: f64 = 0.5;

/// A flight of `secs` seconds: the ESKF and thesis mode on the same simulated sequence.
fn flight(kind: TrajectoryKind, secs: f64, seed: u64) -> Row {
    let what = format!("flight {kind:?}");
    let cfg = config(kind, secs, seed);
    let sim = sim(&cfg, &what);
    let p = eskf(&cfg);
    let r = run(&sim, &p, 0.0, &what);
    let (ate, rot) = errors(&r, &sim, 0.0);
    let (ate_s, rot_s) = errors(&r, &sim, STEADY_S);
    let (nees, n_eff) = mean_nees(&r, &sim, 1.0);
    // 95 % band of the mean of n_eff independent chi2(3) draws: 3 +- 1.96 sqrt(6 / n_eff).
    let half = 1.96 * (6.0 / n_eff).sqrt();
    let thesis_p = LocalizerParams {
        mode: Mode::Thesis,
        ..p
    };
    let t = run(&sim, &thesis_p, 0.0, &format!("{what} (thesis mode)"));
    let (t_ate, t_rot) = errors(&t, &sim, 0.0);
    let t_ate_s = errors(&t, &sim, STEADY_S).0;
    let mut note = rejections(&r);
    if r.lost_samples() > 0 {
        let _ = write!(note, " LOST {:.2} s", r.seconds_lost);
    }
    if r.frames_dropped > 0 {
        let _ = write!(note, " dropped={}", r.frames_dropped);
    }
    let _ = write!(
        note,
        " | thesis: accepted {}/{}, LOST fr {}",
        t.frames_accepted(),
        t.frames_total,
        lost_frames(&t.frames)
    );
    Row {
        values: vec![
            path_length(&sim),
            r.frames
                .iter()
                .find(|f| f.verdict.is_accepted())
                .map_or(f64::INFINITY, |f| f.t_applied_s),
            ate * 100.0,
            rot,
            ate_s * 100.0,
            rot_s,
            lost_frames(&r.frames) as f64,
            r.frames_total as f64,
            r.frames.len() as f64,
            r.frames_accepted() as f64,
            r.frames_rejected() as f64,
            nees,
            n_eff,
            half,
            (nees - 3.0) / half,
            t_ate * 100.0,
            t_rot,
            t_ate_s * 100.0,
        ],
        note: note.trim().to_string(),
    }
}

const DELAY_COLS: &[Col] = &[
    Col::new("0 ms cm", Worse::High, 2),
    Col::new("100 ms cm", Worse::High, 2),
    Col::new("300 ms cm", Worse::High, 2),
    Col::new("100/0", Worse::High, 2),
    Col::new("300/0", Worse::High, 2),
    Col::new("naive 100", Worse::Low, 2),
    Col::new("naive 300", Worse::Low, 2),
    Col::new("naive/comp 100", Worse::Low, 1),
];

/// Emulated processing latency 0 / 100 / 300 ms, and the late fix applied as if current
/// (delay compensation off) at 100 and 300 ms: the CI's 3 s flight, ATE from 0.5 s on.
fn delayed_fixes(seed: u64) -> Row {
    delayed(seed, 3.0, 0.5, false)
}

/// The same on an 8 s flight from 2 s on, once the filter has separated the accelerometer
/// bias from the map's tilt (that takes the flight's first turns).
fn delayed_fixes_converged(seed: u64) -> Row {
    delayed(seed, 8.0, 2.0, false)
}

/// As [`delayed_fixes_converged`] with the calibration known: the origin exact, an IMU
/// without turn-on biases or bias walk, and the filter told so. What is left of the latency
/// cost comes from the velocity the fixes' and the IMU's noise leave (the optimal filter's
/// share of it: `optimal_latency_ratio` in localizer_doubles.rs).
fn delayed_fixes_calibration_known(seed: u64) -> Row {
    delayed(seed, 8.0, 2.0, true)
}

fn delayed(seed: u64, secs: f64, from_s: f64, calibration_known: bool) -> Row {
    let what = "delayed fixes";
    let mut cfg = config(TrajectoryKind::Figure8, secs, seed);
    if calibration_known {
        cfg.origin_error = None;
        let n = &mut cfg.imu.noise;
        n.accel_turn_on_bias_mps2 = 0.0;
        n.gyro_turn_on_bias_radps = 0.0;
        n.accel_bias_walk = 0.0;
        n.gyro_bias_walk = 0.0;
    }
    let sim = sim(&cfg, what);
    let mut p = eskf(&cfg);
    if calibration_known {
        let e = &mut p.eskf;
        e.gravity_magnitude = cfg.imu.gravity_mps2;
        e.initial_sigma_rotation = 0.01f64.to_radians();
        e.initial_sigma_accel_bias = 1e-5;
        e.initial_sigma_gyro_bias = 1e-7;
        e.accel_bias_random_walk = 1e-7;
        e.gyro_bias_random_walk = 1e-9;
    }
    let naive = LocalizerParams {
        eskf: maploc_fusion::params::EskfParams {
            delay_compensation: false,
            ..p.eskf
        },
        ..p
    };
    let mut note = String::new();
    let mut ate = |params: &LocalizerParams, latency: f64, label: &str| {
        let r = run(&sim, params, latency, &format!("{what} {label}"));
        if r.lost_samples() > 0 {
            let _ = write!(note, " {label}: LOST {:.2} s", r.seconds_lost);
        }
        errors(&r, &sim, from_s).0
    };
    let a0 = ate(&p, 0.0, "0 ms");
    let a100 = ate(&p, 0.1, "100 ms");
    let a300 = ate(&p, 0.3, "300 ms");
    let n100 = ate(&naive, 0.1, "naive 100 ms");
    let n300 = ate(&naive, 0.3, "naive 300 ms");
    Row {
        values: vec![
            a0 * 100.0,
            a100 * 100.0,
            a300 * 100.0,
            a100 / a0,
            a300 / a0,
            n100 * 100.0,
            n300 * 100.0,
            n100 / a100,
        ],
        note: note.trim().to_string(),
    }
}

const KIDNAP_COLS: &[Col] = &[
    Col::new("jump m", Worse::Low, 2),
    Col::new("jump deg", Worse::Low, 1),
    Col::new("to LOST s", Worse::High, 2),
    Col::new("to TRACKING s", Worse::High, 2),
    Col::new("ATE after cm", Worse::High, 2),
];

/// A kidnap at 1.5 s: time from the jump to the first LOST estimate and to TRACKING again,
/// then the ATE from 0.5 s after re-acquisition on ("never" = infinite).
fn kidnap(seed: u64) -> Row {
    let what = "kidnap";
    let cfg = simrun::kidnap_config(seed);
    let sim = sim(&cfg, what);
    let k = sim
        .kidnap
        .as_ref()
        .unwrap_or_else(|| panic!("{what}, seed {seed}: no jump injected"));
    let r = run(&sim, &eskf(&cfg), 0.0, what);
    let (lost, back) = r.lost_then_tracking(k.t);
    let since = |t: Option<maploc_geom::MonoTime>| t.map_or(f64::INFINITY, |t| t.secs_since(k.t));
    let ate_after = back.map_or(f64::INFINITY, |b| errors(&r, &sim, b.as_secs_f64() + 0.5).0);
    Row {
        values: vec![
            k.translation_m,
            k.rotation_rad.to_degrees(),
            since(lost),
            since(back),
            ate_after * 100.0,
        ],
        note: rejections(&r),
    }
}

const ORIGIN_COLS: &[Col] = &[
    Col::new("start cm", Worse::Low, 1),
    Col::new("start deg", Worse::Low, 1),
    Col::new("converged s", Worse::High, 2),
    Col::new("ATE>1s cm", Worse::High, 2),
    Col::new("rot>1s deg", Worse::High, 3),
    Col::new("final cm", Worse::High, 2),
    Col::new("LOST %", Worse::High, 1),
    Col::new("accepted", Worse::Low, 0),
];

/// Position and rotation error under which an estimate counts as converged.
const CONVERGED_M: f64 = 0.02;
const CONVERGED_DEG: f64 = 1.0;

/// A 30 cm / 20 deg wrong origin: the time from which every estimate stays within 2 cm and
/// 1 deg of the truth ("never" when the last one is not), and the errors after 1 s.
fn wrong_origin(seed: u64) -> Row {
    let what = "wrong origin";
    let (cfg, p) = simrun::wrong_origin_case(seed);
    let sim = sim(&cfg, what);
    let r = run(&sim, &p, 0.0, what);
    trace_frames(&r, &sim.sequence.ground_truth, what);
    let errs = per_sample_errors(&r, &sim);
    let t0 = errs.first().map_or(0.0, |e| e.0);
    let converged = errs
        .iter()
        .rposition(|&(_, dp, dr)| dp >= CONVERGED_M || dr.to_degrees() >= CONVERGED_DEG)
        .map_or(Some(t0), |i| errs.get(i + 1).map(|e| e.0))
        .map_or(f64::INFINITY, |t| t - t0);
    let (start_m, start_rad) = pose_distance(&sim.sequence.origin, &sim.true_origin);
    let (ate, rot) = errors(&r, &sim, 1.0);
    let final_m = errs.last().map_or(f64::NAN, |e| e.1);
    Row {
        values: vec![
            start_m * 100.0,
            start_rad.to_degrees(),
            converged,
            ate * 100.0,
            rot,
            final_m * 100.0,
            100.0 * r.lost_samples() as f64 / r.estimates.len() as f64,
            r.frames_accepted() as f64,
        ],
        note: rejections(&r),
    }
}

const CORRIDOR_COLS: &[Col] = &[
    Col::new("partial %", Worse::Low, 1),
    Col::new("DEGRADED %", Worse::Low, 1),
    Col::new("TRACKING %", Worse::High, 1),
    Col::new("LOST %", Worse::High, 1),
    Col::new("weak trans", Worse::Low, 3),
    Col::new("max |e_w| cm", Worse::High, 2),
    Col::new("max |e_w|/sig", Worse::High, 2),
    Col::new("% > 3 sig", Worse::High, 2),
];

/// A hover in the corridor (level map): share of frames fused as partial and of estimates
/// after 0.5 s per state; the weak direction of the first partial fix (its translation share
/// of the unit 6-vector), and the estimate's error along it, in cm and in its reported sigma.
fn corridor(seed: u64) -> Row {
    let what = "corridor";
    let mut cfg = config(TrajectoryKind::Hover, 2.0, seed);
    cfg.scene = SceneKind::Corridor;
    cfg.map_tilt = None;
    let sim = sim(&cfg, what);
    let r = run(&sim, &eskf(&cfg), 0.0, what);
    let partial = r
        .frames
        .iter()
        .filter(|f| matches!(f.verdict, Verdict::AcceptedPartial { .. }))
        .count();
    let weak = r
        .frames
        .iter()
        .filter(|f| matches!(f.verdict, Verdict::AcceptedPartial { .. }))
        .chain(&r.frames)
        .find_map(|f| f.weakest_direction)
        .map(|w| Vector6::from_column_slice(&w));
    let tail = simrun::after(&r, &sim, 0.5);
    let share = |s: TrackingState| {
        100.0 * tail.iter().filter(|(e, _)| e.state == s).count() as f64 / tail.len() as f64
    };
    let (mut max_e, mut max_z, mut outside) = (0.0f64, 0.0f64, 0usize);
    if let Some(w) = weak {
        for (e, g) in &tail {
            let along = w.dot(&right_difference(&e.t_map_imu, &g.pose)).abs();
            let sigma = (w.transpose() * e.covariance * w)[(0, 0)].max(0.0).sqrt();
            max_e = max_e.max(along);
            max_z = max_z.max(along / sigma);
            outside += (along > 3.0 * sigma) as usize;
        }
    }
    let nan_without = |x: f64| if weak.is_some() { x } else { f64::NAN };
    Row {
        values: vec![
            100.0 * partial as f64 / r.frames.len().max(1) as f64,
            share(TrackingState::Degraded),
            share(TrackingState::Tracking),
            share(TrackingState::Lost),
            nan_without(weak.map_or(0.0, |w| w.rows(3, 3).norm_squared())),
            nan_without(max_e * 100.0),
            nan_without(max_z),
            nan_without(100.0 * outside as f64 / tail.len().max(1) as f64),
        ],
        note: if weak.is_none() {
            "no frame reported a weak direction".to_string()
        } else {
            rejections(&r)
        },
    }
}

const RIG_COLS: &[Col] = &[
    Col::new("default cm", Worse::High, 2),
    Col::new("right cm", Worse::High, 2),
    Col::new("wrong cm", Worse::Low, 2),
    Col::new("right/default", Worse::High, 2),
    Col::new("wrong/right", Worse::Low, 1),
];

/// The default rig, and another (extrinsic moved by ~7 cm / ~5 deg, camera stamps 20 ms
/// off) configured right and configured as the default rig. ATE from 0.5 s on.
fn other_rig(seed: u64) -> Row {
    let what = "other rig";
    let base_cfg = config(TrajectoryKind::Figure8, 2.5, seed);
    let base = sim(&base_cfg, what);
    let (a_base, _) = errors(
        &run(&base, &eskf(&base_cfg), 0.0, "other rig: default"),
        &base,
        0.5,
    );
    let cfg = simrun::other_rig(&base_cfg);
    let other = sim(&cfg, what);
    let (a_right, _) = errors(
        &run(&other, &eskf(&cfg), 0.0, "other rig: configured"),
        &other,
        0.5,
    );
    let (a_wrong, _) = errors(
        &run(&other, &eskf(&base_cfg), 0.0, "other rig: as default"),
        &other,
        0.5,
    );
    Row {
        values: vec![
            a_base * 100.0,
            a_right * 100.0,
            a_wrong * 100.0,
            a_right / a_base,
            a_wrong / a_right,
        ],
        note: String::new(),
    }
}

const FLYING_COLS: &[Col] = &[
    Col::new("labelled", Worse::Low, 0),
    Col::new("removed %", Worse::Low, 1),
    Col::new("surface kept %", Worse::Low, 2),
];

/// The default `[frame]` edge filter on 1 s of the room at 320x240 against the simulator's
/// labelled flying pixels.
fn flying_pixels(seed: u64) -> Row {
    let simrun::FlyingPixels {
        flying,
        flying_kept,
        surface,
        surface_kept,
    } = simrun::flying_pixels(seed, "flying pixels");
    let pct = |k: usize, n: usize| {
        if n == 0 {
            f64::NAN
        } else {
            100.0 * k as f64 / n as f64
        }
    };
    Row {
        values: vec![
            flying as f64,
            pct(flying - flying_kept, flying),
            pct(surface_kept, surface),
        ],
        note: String::new(),
    }
}

// ---------------------------------------------------------------------------------------
// Imperfect data (issue #15): scored against the map-consistent truth, with a Done-when column
// ---------------------------------------------------------------------------------------

const IMPERFECT_COLS: &[Col] = &[
    Col::new("ATE cm", Worse::High, 2),
    Col::new("ATE>0.5s", Worse::High, 2),
    Col::new("rot>0.5s", Worse::High, 3),
    Col::new("vs true>0.5s", Worse::High, 2),
    Col::new("LOST s", Worse::High, 2),
    Col::new("DEGR>0.5s %", Worse::High, 1),
    Col::new("frames", Worse::Low, 0),
    Col::new("accepted", Worse::Low, 0),
    Col::new("rejected", Worse::High, 0),
    Col::new("NEES", Worse::FarFrom(3.0), 2),
    Col::new("clutter %", Worse::High, 1),
    Col::new("max clutter %", Worse::High, 1),
    Col::new("bound cm", Worse::Low, 2),
    Col::new("Done-when", Worse::Pass, 0),
];

/// Mean and largest share (%) of a frame's valid points that lie on clutter.
fn clutter_shares(sim: &SimOutput) -> (f64, f64) {
    let shares: Vec<f64> = sim
        .sequence
        .frames
        .iter()
        .zip(&sim.clutter_pixels)
        .map(|(f, c)| 100.0 * c.len() as f64 / f.cloud.count_finite().max(1) as f64)
        .collect();
    let mean = shares.iter().sum::<f64>() / shares.len().max(1) as f64;
    (mean, shares.iter().copied().fold(0.0, f64::max))
}

/// #15's DEGRADED allowance after 0.5 s, percent of the time.
const DEGRADED_MAX_PCT: f64 = 2.0;
/// #15's ATE bound (from 0.5 s), and the margin over the injected error for rig errors, m.
const ATE_MAX_M: f64 = 0.01;
const INJECTED_MARGIN_M: f64 = 0.005;

/// `x <= bound`, false for NaN (a missing figure fails).
fn within(x: f64, bound: f64) -> bool {
    x <= bound
}

fn pass_cell(failures: &[String]) -> f64 {
    if failures.is_empty() {
        1.0
    } else {
        0.0
    }
}

/// A 4 s figure-eight with one imperfection (or all): the ESKF configured as a user would,
/// its figures against the map-consistent truth, and #15's criterion: no LOST, DEGRADED at
/// most 2 % after 0.5 s, ATE from 0.5 s at most 1 cm (rig errors: the injected error +
/// 0.5 cm).
fn imperfect_flight(which: Imperfection, seed: u64) -> Row {
    let what = format!("imperfect {which:?}");
    let cfg = imperfect::imperfect_config(which, TrajectoryKind::Figure8, 4.0, seed);
    let sim = sim(&cfg, &what);
    let r = run(&sim, &imperfect::eskf_as_configured(&cfg), 0.0, &what);
    let truth = &sim.map_consistent_truth;
    trace_frames(&r, truth, &what);
    let (ate, _) = errors_vs(&r, truth, 0.0);
    let (ate_s, rot_s) = errors_vs(&r, truth, STEADY_S);
    let (true_s, _) = errors(&r, &sim, STEADY_S);
    let degraded = imperfect::state_share(&r, STEADY_S, TrackingState::Degraded);
    let (nees, _) = mean_nees_vs(&r, truth, 1.0);
    let (clutter, clutter_max) = clutter_shares(&sim);
    let bound = if which.bound_is_injected() {
        imperfect::injected_error_m(&sim, STEADY_S) + INJECTED_MARGIN_M
    } else {
        ATE_MAX_M
    };
    let mut failed = Vec::new();
    if r.lost_samples() > 0 {
        failed.push(format!("LOST {:.2} s", r.seconds_lost));
    }
    if degraded > DEGRADED_MAX_PCT {
        failed.push(format!("DEGRADED {degraded:.1} %"));
    }
    if !within(ate_s, bound) {
        failed.push(format!(
            "ATE {:.2} > {:.2} cm",
            ate_s * 100.0,
            bound * 100.0
        ));
    }
    let mut note = failed.join(", ");
    let rej = rejections(&r);
    if !rej.is_empty() {
        let _ = write!(note, "{}{rej}", if note.is_empty() { "" } else { " | " });
    }
    Row {
        values: vec![
            ate * 100.0,
            ate_s * 100.0,
            rot_s,
            true_s * 100.0,
            r.seconds_lost,
            degraded,
            r.frames_total as f64,
            r.frames_accepted() as f64,
            r.frames_rejected() as f64,
            nees,
            clutter,
            clutter_max,
            bound * 100.0,
            pass_cell(&failed),
        ],
        note,
    }
}

const WRONG_START_COLS: &[Col] = &[
    Col::new("start cm", Worse::Low, 1),
    Col::new("start deg", Worse::Low, 1),
    Col::new("worst fix cm", Worse::High, 2),
    Col::new("accepted", Worse::Low, 0),
    Col::new("TRACKING s", Worse::High, 2),
    Col::new("ATE after cm", Worse::High, 2),
    Col::new("LOST s", Worse::High, 2),
    Col::new("Done-when", Worse::Pass, 0),
];

/// #15's wrong start: origin 30 cm / 20 deg off the map-consistent start on a ghosted,
/// misregistered map, the default initial sigmas. "worst fix" is the error of the state
/// just after each accepted fix (the log has no fix pose); "TRACKING s" the time from which
/// the state is TRACKING and never LOST again; ATE from then on. Criterion: worst fix
/// <= 5 cm, TRACKING within 1 s, ATE after <= 1 cm.
fn wrong_start_imperfect(seed: u64) -> Row {
    let what = "wrong start, imperfect map";
    let cfg = imperfect::wrong_start_imperfect(seed);
    let sim = sim(&cfg, what);
    let r = run(&sim, &imperfect::eskf_as_configured(&cfg), 0.0, what);
    let truth = &sim.map_consistent_truth;
    trace_frames(&r, truth, what);
    let (start_m, start_rad) = pose_distance(&sim.sequence.origin, &truth[0].pose);
    let worst = imperfect::worst_after_accepted_fix(&r, truth);
    let tracking = imperfect::time_to_tracking(&r);
    let t0 = r.estimates.first().map_or(0.0, |e| e.t.as_secs_f64());
    let ate_after = if tracking.is_finite() {
        errors_vs(&r, truth, t0 + tracking).0
    } else {
        f64::INFINITY
    };
    let mut failed = Vec::new();
    if !within(worst, 0.05) {
        failed.push(format!("a fix {:.1} cm off", worst * 100.0));
    }
    if !within(tracking, 1.0) {
        failed.push(format!("TRACKING at {tracking:.2} s"));
    }
    if !within(ate_after, ATE_MAX_M) {
        failed.push(format!("ATE after {:.2} cm", ate_after * 100.0));
    }
    let mut note = failed.join(", ");
    let rej = rejections(&r);
    if !rej.is_empty() {
        let _ = write!(note, "{}{rej}", if note.is_empty() { "" } else { " | " });
    }
    Row {
        values: vec![
            start_m * 100.0,
            start_rad.to_degrees(),
            worst * 100.0,
            r.frames_accepted() as f64,
            tracking,
            ate_after * 100.0,
            r.seconds_lost,
            pass_cell(&failed),
        ],
        note,
    }
}

const KIDNAP_IMPERFECT_COLS: &[Col] = &[
    Col::new("jump m", Worse::Low, 2),
    Col::new("jump deg", Worse::Low, 1),
    Col::new("to LOST s", Worse::High, 2),
    Col::new("to TRACKING s", Worse::High, 2),
    Col::new("ATE after cm", Worse::High, 2),
    Col::new("Done-when", Worse::Pass, 0),
];

/// Case 6's kidnap on a ghosted, misregistered, cluttered map, against the map-consistent
/// truth. Criterion: TRACKING again within 1 s of the jump, at the right pose (ATE from 0.5 s
/// after it within 1 cm).
fn kidnap_imperfect(seed: u64) -> Row {
    let what = "kidnap, imperfect map";
    let cfg = imperfect::kidnap_imperfect(seed);
    let sim = sim(&cfg, what);
    let k = sim
        .kidnap
        .as_ref()
        .unwrap_or_else(|| panic!("{what}, seed {seed}: no jump injected"));
    let r = run(&sim, &imperfect::eskf_as_configured(&cfg), 0.0, what);
    let (lost, back) = r.lost_then_tracking(k.t);
    let since = |t: Option<maploc_geom::MonoTime>| t.map_or(f64::INFINITY, |t| t.secs_since(k.t));
    let truth = &sim.map_consistent_truth;
    trace_frames(&r, truth, what);
    let ate_after = back.map_or(f64::INFINITY, |b| {
        errors_vs(&r, truth, b.as_secs_f64() + 0.5).0
    });
    let back_s = since(back);
    // Re-acquired means at the right pose: TRACKING somewhere else is a wrong reset.
    let mut failed = Vec::new();
    if back_s > 1.0 {
        failed.push(format!("TRACKING again after {back_s:.2} s"));
    }
    if back_s.is_finite() && !within(ate_after, ATE_MAX_M) {
        failed.push(format!("ATE after {:.2} cm", ate_after * 100.0));
    }
    let mut note = failed.join(", ");
    let rej = rejections(&r);
    if !rej.is_empty() {
        let _ = write!(note, "{}{rej}", if note.is_empty() { "" } else { " | " });
    }
    Row {
        values: vec![
            k.translation_m,
            k.rotation_rad.to_degrees(),
            since(lost),
            back_s,
            ate_after * 100.0,
            pass_cell(&failed),
        ],
        note,
    }
}

/// #15's delayed-fix line on case 11: median over seeds of ATE at 100 / 300 ms over zero
/// latency at most 1.3x / 2.1x.
fn delayed_done_when(rows: &[&Row]) -> String {
    let ratio = |i: usize| median(&rows.iter().map(|r| r.values[i]).collect::<Vec<_>>());
    let (r100, r300) = (ratio(3), ratio(4));
    let ok = r100 <= 1.3 && r300 <= 2.1;
    format!(
        "{}: median 100/0 = {r100:.2} (<= 1.3), 300/0 = {r300:.2} (<= 2.1)",
        if ok { "PASS" } else { "FAIL" }
    )
}

/// A case with a Done-when column: PASS when every seed passes, else the failing seeds.
fn pass_column_done_when(cols: &[Col], rows: &[(u64, Option<&Row>)]) -> String {
    let Some(i) = cols.iter().position(|c| c.worse == Worse::Pass) else {
        return String::new();
    };
    let failing: Vec<String> = rows
        .iter()
        .filter(|(_, r)| r.is_none_or(|r| r.values[i] < 0.5))
        .map(|(seed, r)| match r {
            Some(r) => format!("seed {seed} ({})", r.note.split(" | ").next().unwrap_or("")),
            None => format!("seed {seed} (run failed)"),
        })
        .collect();
    if failing.is_empty() {
        format!("PASS ({} seeds)", rows.len())
    } else {
        format!(
            "FAIL {}/{} seeds: {}",
            failing.len(),
            rows.len(),
            failing.join("; ")
        )
    }
}

// ---------------------------------------------------------------------------------------
// Tables
// ---------------------------------------------------------------------------------------

/// Which way a column gets worse, for the "worst" row.
#[derive(Copy, Clone, Debug, PartialEq)]
enum Worse {
    High,
    Low,
    /// Farther from this value (either side).
    FarFrom(f64),
    /// A verdict: 1 = PASS, 0 = FAIL; the worst row is FAIL when any seed fails.
    Pass,
}

struct Col {
    name: &'static str,
    worse: Worse,
    decimals: usize,
}

impl Col {
    const fn new(name: &'static str, worse: Worse, decimals: usize) -> Self {
        Col {
            name,
            worse,
            decimals,
        }
    }
}

/// Median of the values (NaN sorts last, so one NaN among many does not hide the rest).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// The worst value by `worse`; NaN (no figure) counts as worst of all.
fn worst(v: &[f64], worse: Worse) -> f64 {
    let badness = |x: f64| match worse {
        Worse::High => x,
        Worse::Low => -x,
        Worse::FarFrom(c) => (x - c).abs(),
        Worse::Pass => -x,
    };
    v.iter()
        .copied()
        .max_by(|a, b| match (a.is_nan(), b.is_nan()) {
            (true, _) => std::cmp::Ordering::Greater,
            (_, true) => std::cmp::Ordering::Less,
            _ => badness(*a).total_cmp(&badness(*b)),
        })
        .unwrap_or(f64::NAN)
}

fn verdict_cell(x: f64) -> &'static str {
    if x.is_nan() {
        "-"
    } else if x >= 0.5 {
        "PASS"
    } else {
        "FAIL"
    }
}

fn cell(x: f64, decimals: usize) -> String {
    if x.is_nan() {
        "-".to_string()
    } else if x.is_infinite() {
        "never".to_string()
    } else {
        format!("{x:.decimals$}")
    }
}

/// `: name=value ...` of one row, for the progress lines.
fn row_line(cols: &[Col], row: &Row) -> String {
    let mut s = String::from(":");
    for (c, x) in cols.iter().zip(&row.values) {
        let v = match c.worse {
            Worse::Pass => verdict_cell(*x).to_string(),
            _ => cell(*x, c.decimals),
        };
        let _ = write!(s, " {}={v}", c.name.replace(' ', "_"));
    }
    if !row.note.is_empty() {
        let _ = write!(s, " | {}", row.note);
    }
    s
}

/// One case's table: a row per seed (with its note), then median and worst.
fn table(title: &str, cols: &[Col], rows: &[(u64, Option<&Row>)]) -> String {
    let widths: Vec<usize> = cols.iter().map(|c| c.name.len().max(6)).collect();
    let mut s = format!("\n== {title}\n{:>6}", "seed");
    for (c, w) in cols.iter().zip(&widths) {
        let _ = write!(s, "  {:>w$}", c.name);
    }
    s.push('\n');
    let line = |s: &mut String, label: &str, values: &[f64], note: &str| {
        let _ = write!(s, "{label:>6}");
        for ((c, w), x) in cols.iter().zip(&widths).zip(values) {
            let text = match c.worse {
                Worse::Pass => verdict_cell(*x).to_string(),
                _ => cell(*x, c.decimals),
            };
            let _ = write!(s, "  {text:>w$}");
        }
        if !note.is_empty() {
            let _ = write!(s, "  {note}");
        }
        s.push('\n');
    };
    let mut done = Vec::new();
    for (seed, row) in rows {
        match row {
            Some(r) => {
                line(&mut s, &seed.to_string(), &r.values, &r.note);
                done.push(*r);
            }
            None => {
                let _ = writeln!(s, "{seed:>6}  FAILED (see below)");
            }
        }
    }
    let column = |i: usize| done.iter().map(|r| r.values[i]).collect::<Vec<_>>();
    // A median verdict means nothing: "-".
    let med: Vec<f64> = cols
        .iter()
        .enumerate()
        .map(|(i, c)| match c.worse {
            Worse::Pass => f64::NAN,
            _ => median(&column(i)),
        })
        .collect();
    let bad: Vec<f64> = cols
        .iter()
        .enumerate()
        .map(|(i, c)| worst(&column(i), c.worse))
        .collect();
    line(&mut s, "median", &med, "");
    line(&mut s, "worst", &bad, "");
    s
}

/// How a case's rows read against #15's Done-when, for the closing summary.
type DoneWhen = fn(&[Col], &[(u64, Option<&Row>)]) -> String;

struct Case {
    title: String,
    cols: &'static [Col],
    run: Box<dyn Fn(u64) -> Row + Sync>,
    done_when: Option<DoneWhen>,
}

fn cases() -> Vec<Case> {
    let mut v = Vec::new();
    // Every trajectory kind; Figure8 and Aggressive at the CI lengths, the others as Figure8.
    for (kind, secs) in [
        (TrajectoryKind::Thesis, 4.0),
        (TrajectoryKind::Hover, 4.0),
        (TrajectoryKind::Figure8, 4.0),
        (TrajectoryKind::Aggressive, 3.0),
    ] {
        v.push(Case {
            done_when: None,
            title: format!(
                "Flight {kind:?}, {secs} s, tilted map: true path length, time of the first \
                 accepted fix, ESKF ATE (cm) / rotation RMSE (deg) over the whole flight and \
                 from 0.5 s on, LOST frames, frame counts, mean position NEES (from 1 s; band \
                 pos in [-1, 1] = inside the 95 % chi-square band), thesis mode's ATE (cm) / \
                 rotation (deg) on the same flight, and its ATE from 0.5 s"
            ),
            cols: FLIGHT_COLS,
            run: Box::new(move |seed| flight(kind, secs, seed)),
        });
    }
    let fixed = |title: &str, cols: &'static [Col], run: fn(u64) -> Row| Case {
        title: title.to_string(),
        cols,
        run: Box::new(run),
        done_when: None,
    };
    v.push(fixed(
        "Delayed fixes, Figure8 3 s: ATE (cm, from 0.5 s) at 0 / 100 / 300 ms latency, ratio to \
         0 ms; 'naive' = the late fix applied as if current",
        DELAY_COLS,
        delayed_fixes,
    ));
    v.push(fixed(
        "Kidnap at 1.5 s, Figure8 3.2 s: jump size, seconds from the jump to LOST and to \
         TRACKING again, ATE from 0.5 s after re-acquisition",
        KIDNAP_COLS,
        kidnap,
    ));
    v.push(fixed(
        "Wrong origin 30 cm / 20 deg, Figure8 2 s: seconds until the error stays under 2 cm / \
         1 deg, ATE / rotation RMSE after 1 s, final error, share of time LOST, fixes accepted \
         (of 61)",
        ORIGIN_COLS,
        wrong_origin,
    ));
    v.push(fixed(
        "Corridor hover 2 s (level map): partial fixes, share of time (after 0.5 s) per state, \
         the weak direction's translation share, error along it",
        CORRIDOR_COLS,
        corridor,
    ));
    v.push(fixed(
        "Other rig (extrinsic off by ~7 cm / ~5 deg, 20 ms camera offset), Figure8 2.5 s: ATE \
         (cm, from 0.5 s) of the default rig, the other configured right, and configured as \
         the default",
        RIG_COLS,
        other_rig,
    ));
    v.push(fixed(
        "Flying pixels, default [frame] edge filter, Figure8 1 s at 320x240",
        FLYING_COLS,
        flying_pixels,
    ));
    v.push(Case {
        done_when: Some(|_, rows| {
            let done: Vec<&Row> = rows.iter().filter_map(|(_, r)| *r).collect();
            delayed_done_when(&done)
        }),
        ..fixed(
            "Delayed fixes after convergence, Figure8 8 s: as case 5, ATE (cm) from 2 s",
            DELAY_COLS,
            delayed_fixes_converged,
        )
    });
    v.push(fixed(
        "Delayed fixes with the calibration known (origin exact, no IMU biases, the filter \
         told so), Figure8 8 s: as case 11, the cost left without a calibration to learn",
        DELAY_COLS,
        delayed_fixes_calibration_known,
    ));
    // Issue #15: what real data has.
    for which in Imperfection::EACH {
        v.push(Case {
            title: format!(
                "Imperfect data: {}, Figure8 4 s, the ESKF configured as stated (rig, nominal \
                 IMU model), against the map-consistent truth: ATE (cm) whole / from 0.5 s, \
                 rotation (deg) from 0.5 s, ATE from 0.5 s against the true poses, LOST time, \
                 DEGRADED share after 0.5 s, frames, mean NEES (from 1 s), share of the frame \
                 points on clutter (mean, largest), #15's ATE bound and verdict (no LOST, DEGRADED <= 2 %, ATE from 0.5 s <= bound)",
                which.label()
            ),
            cols: IMPERFECT_COLS,
            run: Box::new(move |seed| imperfect_flight(which, seed)),
            done_when: Some(pass_column_done_when),
        });
    }
    v.push(Case {
        done_when: Some(pass_column_done_when),
        ..fixed(
            "Wrong start 30 cm / 20 deg on a ghosted, misregistered map, default initial \
             sigmas, Figure8 3 s, against the map-consistent truth: worst state error just \
             after an accepted fix, time to TRACKING for good, ATE after it (verdict: fix <= \
             5 cm, TRACKING <= 1 s, ATE <= 1 cm)",
            WRONG_START_COLS,
            wrong_start_imperfect,
        )
    });
    v.push(Case {
        done_when: Some(pass_column_done_when),
        ..fixed(
            "Kidnap at 1.5 s on a ghosted, misregistered, cluttered map, Figure8 3.2 s: as \
             case 6, against the map-consistent truth (verdict: TRACKING again within 1 s, \
             ATE from 0.5 s after it <= 1 cm)",
            KIDNAP_IMPERFECT_COLS,
            kidnap_imperfect,
        )
    });
    v
}

fn env_count(name: &str, default: usize) -> usize {
    match std::env::var(name) {
        Err(_) => default,
        Ok(s) => match s.trim().parse::<usize>() {
            Ok(n) if n > 0 => n,
            _ => panic!("{name}={s:?}: expected a positive integer"),
        },
    }
}

/// `MAPLOC_MATRIX_CASES=2,7`: only those cases (numbered as printed); default all.
fn selected_cases(n: usize) -> Vec<usize> {
    let Ok(s) = std::env::var("MAPLOC_MATRIX_CASES") else {
        return (0..n).collect();
    };
    s.split(',')
        .map(|c| match c.trim().parse::<usize>() {
            Ok(k) if (1..=n).contains(&k) => k - 1,
            _ => panic!("MAPLOC_MATRIX_CASES={s:?}: {c:?} is not a case number in 1..={n}"),
        })
        .collect()
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "(non-string panic)".to_string())
}

#[test]
#[ignore = "the full matrix: minutes in release; run with --ignored --nocapture"]
fn full_matrix() {
    let seeds = env_count("MAPLOC_MATRIX_SEEDS", 5) as u64;
    let threads = env_count(
        "MAPLOC_MATRIX_THREADS",
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    );
    let cases = cases();
    let selected = selected_cases(cases.len());
    let jobs: Vec<(usize, u64)> = selected
        .iter()
        .flat_map(|&c| (1..=seeds).map(move |s| (c, s)))
        .collect();
    let results: Mutex<Vec<Option<Result<Row, String>>>> =
        Mutex::new((0..jobs.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let start = Instant::now();
    eprintln!(
        "full matrix: {} cases x {seeds} seeds on {threads} threads",
        selected.len()
    );
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(c, seed)) = jobs.get(j) else { break };
                let t0 = Instant::now();
                let out = catch_unwind(AssertUnwindSafe(|| (cases[c].run)(seed)))
                    .map_err(|p| panic_text(p.as_ref()));
                // The row as well, so that a run cut short still leaves its figures.
                eprintln!(
                    "  [{}/{}] case {} seed {seed}: {} in {:.1} s{}",
                    j + 1,
                    jobs.len(),
                    c + 1,
                    if out.is_ok() { "done" } else { "FAILED" },
                    t0.elapsed().as_secs_f64(),
                    out.as_ref()
                        .map_or(String::new(), |r| row_line(cases[c].cols, r))
                );
                results.lock().expect("no worker panics holding the lock")[j] = Some(out);
            });
        }
    });
    let results = results.into_inner().expect("workers joined");
    let mut report = String::new();
    let mut summary = String::new();
    let mut failures = Vec::new();
    for &c in &selected {
        let case = &cases[c];
        let rows: Vec<(u64, Option<&Row>)> = jobs
            .iter()
            .zip(&results)
            .filter(|((jc, _), _)| *jc == c)
            .map(|((_, seed), r)| match r {
                Some(Ok(row)) => {
                    assert_eq!(row.values.len(), case.cols.len(), "{}", case.title);
                    (*seed, Some(row))
                }
                Some(Err(e)) => {
                    failures.push(format!("case {} ({}) seed {seed}: {e}", c + 1, case.title));
                    (*seed, None)
                }
                None => unreachable!("every job ran"),
            })
            .collect();
        report.push_str(&table(
            &format!("{}. {}", c + 1, case.title),
            case.cols,
            &rows,
        ));
        if let Some(done_when) = case.done_when {
            let _ = writeln!(
                summary,
                "  case {:>2}: {}",
                c + 1,
                done_when(case.cols, &rows)
            );
        }
    }
    println!("{report}");
    if !summary.is_empty() {
        println!("\n== Issue #15 Done-when, per case (printed, not asserted)\n{summary}");
    }
    println!(
        "full matrix: {} runs in {:.1} s wall on {threads} threads",
        jobs.len(),
        start.elapsed().as_secs_f64()
    );
    assert!(
        failures.is_empty(),
        "{} run(s) failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn summary_rows_of_known_values() {
    let v = [3.0, 1.0, f64::INFINITY, 2.0];
    assert_eq!(median(&v), 2.5);
    assert_eq!(median(&[4.0, 1.0, 2.0]), 2.0);
    assert_eq!(worst(&v, Worse::High), f64::INFINITY);
    assert_eq!(worst(&v, Worse::Low), 1.0);
    assert_eq!(worst(&[2.5, 3.2, 4.0, 1.0], Worse::FarFrom(3.0)), 1.0);
    assert!(worst(&[1.0, f64::NAN], Worse::Low).is_nan());
    assert_eq!(cell(f64::INFINITY, 2), "never");
    assert_eq!(cell(f64::NAN, 2), "-");
    assert_eq!(cell(1.2345, 2), "1.23");
}

#[test]
fn summary_table_has_a_row_per_seed_then_median_and_worst() {
    const COLS: &[Col] = &[
        Col::new("ATE cm", Worse::High, 1),
        Col::new("kept %", Worse::Low, 0),
    ];
    let a = Row {
        values: vec![1.0, 99.0],
        note: "x".into(),
    };
    let b = Row {
        values: vec![3.0, 91.0],
        note: String::new(),
    };
    let t = table("t", COLS, &[(1, Some(&a)), (2, None), (3, Some(&b))]);
    let lines: Vec<&str> = t.lines().collect();
    assert_eq!(lines[1], "== t");
    assert_eq!(lines[2], "  seed  ATE cm  kept %");
    assert_eq!(lines[3], "     1     1.0      99  x");
    assert_eq!(lines[4], "     2  FAILED (see below)");
    assert_eq!(lines[5], "     3     3.0      91");
    assert_eq!(lines[6], "median     2.0      95");
    assert_eq!(lines[7], " worst     3.0      91");
}
