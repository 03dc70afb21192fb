//! Simulator -> localizer runs shared by the end-to-end tests (sim_e2e.rs) and the full
//! matrix (matrix.rs): the test conditions, a run, and its figures. Failures name the case
//! (`what`) and the seed.
#![allow(dead_code)]

use maploc_fusion::driver::{self, DriverParams, RunResult};
use maploc_fusion::real_engines::{build_localizer, EngineParams};
use maploc_fusion::LocalizerParams;
use maploc_geom::{MonoTime, StampedPose};
use maploc_sim::{simulate, MapTilt, OriginError, SimConfig, SimOutput, TrajectoryKind};

pub mod imperfect;

/// How far off the configured noise densities are from the simulated ones (2x too small).
pub const OFF: f64 = 0.5;

pub fn config(trajectory: TrajectoryKind, secs: f64, seed: u64) -> SimConfig {
    let mut c = SimConfig::small(trajectory, secs);
    c.seed = seed;
    c.map_tilt = Some(MapTilt::default());
    c.origin_error = Some(OriginError::default());
    c
}

pub fn sim(cfg: &SimConfig, what: &str) -> SimOutput {
    simulate(cfg).unwrap_or_else(|e| panic!("{what}, seed {}: simulate: {e}", cfg.seed))
}

/// ESKF parameters for a simulated rig: the rig as configured, noise densities half the
/// simulated ones.
pub fn eskf(cfg: &SimConfig) -> LocalizerParams {
    let mut p = LocalizerParams {
        rig: cfg.rig(),
        ..Default::default()
    };
    let rate = cfg.imu.rate_hz;
    p.eskf.accel_noise_density = OFF * cfg.imu.noise.accel_white_mps2 / rate.sqrt();
    p.eskf.gyro_noise_density = OFF * cfg.imu.noise.gyro_white_radps / rate.sqrt();
    p.eskf.accel_bias_random_walk = OFF * cfg.imu.noise.accel_bias_walk;
    p.eskf.gyro_bias_random_walk = OFF * cfg.imu.noise.gyro_bias_walk;
    p
}

pub fn run(sim: &SimOutput, p: &LocalizerParams, latency_s: f64, what: &str) -> RunResult {
    let seed = sim.config.seed;
    let mut loc = build_localizer(p, &EngineParams::default(), &sim.map, &sim.sequence)
        .unwrap_or_else(|e| panic!("{what}, seed {seed}: build_localizer: {e}"));
    let r = driver::run(
        &mut loc,
        &sim.sequence,
        &DriverParams {
            latency_s,
            single_worker: false,
        },
        &mut || 0,
        &mut |_| {},
    );
    assert_eq!(
        r.estimates.len(),
        sim.sequence.ground_truth.len(),
        "{what}, seed {seed}: one estimate per IMU sample"
    );
    r
}

/// Each estimate after `from_s` with the ground truth at its stamp.
pub fn after<'a>(
    r: &'a RunResult,
    sim: &'a SimOutput,
    from_s: f64,
) -> Vec<(
    &'a maploc_fusion::PoseEstimate,
    &'a maploc_geom::StampedPose,
)> {
    r.estimates
        .iter()
        .zip(&sim.sequence.ground_truth)
        .filter(|(e, _)| e.t.as_secs_f64() > from_s)
        .collect()
}

/// Position (m) and rotation (rad) error of every estimate, with its time (s).
pub fn per_sample_errors(r: &RunResult, sim: &SimOutput) -> Vec<(f64, f64, f64)> {
    per_sample_errors_vs(r, &sim.sequence.ground_truth)
}

/// [`per_sample_errors`] against another truth at the same stamps (e.g. the map-consistent).
pub fn per_sample_errors_vs(r: &RunResult, truth: &[StampedPose]) -> Vec<(f64, f64, f64)> {
    r.estimates
        .iter()
        .zip(truth)
        .map(|(e, g)| {
            assert_eq!(e.t, g.t, "estimate and truth stamps differ");
            (
                e.t.as_secs_f64(),
                (e.t_map_imu.translation.vector - g.pose.translation.vector).norm(),
                e.t_map_imu.rotation.angle_to(&g.pose.rotation),
            )
        })
        .collect()
}

/// ATE (m) and rotation RMSE (deg) of estimates from `from_s` on; infinite when none.
pub fn errors(r: &RunResult, sim: &SimOutput, from_s: f64) -> (f64, f64) {
    errors_vs(r, &sim.sequence.ground_truth, from_s)
}

/// [`errors`] against another truth at the same stamps.
pub fn errors_vs(r: &RunResult, truth: &[StampedPose], from_s: f64) -> (f64, f64) {
    let (mut s, mut q, mut n) = (0.0, 0.0, 0usize);
    for (t, dp, dr) in per_sample_errors_vs(r, truth) {
        if t >= from_s {
            s += dp * dp;
            q += dr * dr;
            n += 1;
        }
    }
    if n == 0 {
        return (f64::INFINITY, f64::INFINITY);
    }
    ((s / n as f64).sqrt(), (q / n as f64).sqrt().to_degrees())
}

/// Mean position NEES over one estimate per 8 IMU samples after `from_s`, and the effective
/// number of independent samples behind that mean.
pub fn mean_nees(r: &RunResult, sim: &SimOutput, from_s: f64) -> (f64, f64) {
    mean_nees_vs(r, &sim.sequence.ground_truth, from_s)
}

/// [`mean_nees`] against another truth at the same stamps.
pub fn mean_nees_vs(r: &RunResult, truth: &[StampedPose], from_s: f64) -> (f64, f64) {
    let mut v = Vec::new();
    for (e, g) in r.estimates.iter().zip(truth).step_by(8) {
        if e.t.as_secs_f64() < from_s {
            continue;
        }
        let d = e.t_map_imu.translation.vector - g.pose.translation.vector;
        let Some(inv) = e.position_covariance_map().try_inverse() else {
            return (f64::NAN, 0.0);
        };
        v.push((d.transpose() * inv * d)[(0, 0)]);
    }
    if v.is_empty() {
        return (f64::NAN, 0.0);
    }
    (
        v.iter().sum::<f64>() / v.len() as f64,
        effective_samples(&v),
    )
}

/// n / (1 + 2 sum rho_k) over the initial positive autocorrelation sequence (Geyer).
pub fn effective_samples(v: &[f64]) -> f64 {
    let n = v.len();
    let m = v.iter().sum::<f64>() / n as f64;
    let c = |k: usize| {
        v.iter()
            .zip(&v[k..])
            .map(|(a, b)| (a - m) * (b - m))
            .sum::<f64>()
            / n as f64
    };
    let c0 = c(0).max(1e-300);
    let mut sum = 0.0;
    for k in 1..n / 2 {
        let rho = c(k) / c0;
        if rho <= 0.0 {
            break;
        }
        sum += rho;
    }
    n as f64 / (1.0 + 2.0 * sum)
}

/// What the default `[frame]` edge filter does to 1 s of the room seen at 320x240 against the
/// simulator's labelled flying pixels.
pub struct FlyingPixels {
    pub flying: usize,
    pub flying_kept: usize,
    pub surface: usize,
    pub surface_kept: usize,
}

pub fn flying_pixels(seed: u64, what: &str) -> FlyingPixels {
    let mut cfg = config(TrajectoryKind::Figure8, 1.0, seed);
    cfg.camera.width = 320;
    cfg.camera.height = 240;
    let sim = sim(&cfg, what);
    let chain = maploc_cloud::FilterChainParams::default();
    let mut edge =
        maploc_cloud::filters::EdgeFilter::new(chain.edge.expect("default has the edge filter"));
    let mut c = FlyingPixels {
        flying: 0,
        flying_kept: 0,
        surface: 0,
        surface_kept: 0,
    };
    let mut out = maploc_geom::PointCloud::new();
    let mut is_flying = Vec::new();
    for (f, labels) in sim.sequence.frames.iter().zip(&sim.flying_pixels) {
        edge.apply(&f.cloud, &mut out);
        assert_eq!(
            out.len(),
            f.cloud.len(),
            "{what}, seed {seed}: the edge filter keeps the organization"
        );
        is_flying.clear();
        is_flying.resize(f.cloud.len(), false);
        for &i in labels {
            is_flying[i as usize] = true;
        }
        for (i, (a, b)) in f.cloud.points.iter().zip(&out.points).enumerate() {
            if !a.x.is_finite() {
                continue;
            }
            let kept = b.x.is_finite() as usize;
            if is_flying[i] {
                c.flying += 1;
                c.flying_kept += kept;
            } else {
                c.surface += 1;
                c.surface_kept += kept;
            }
        }
    }
    c
}

/// The kidnap case: a jump of at least 0.5 m / 30 deg injected at 1.5 s of a 3.2 s
/// figure-eight.
pub fn kidnap_config(seed: u64) -> SimConfig {
    let mut cfg = config(TrajectoryKind::Figure8, 3.2, seed);
    cfg.kidnap = Some(maploc_sim::Kidnap {
        t_s: 1.5,
        ..Default::default()
    });
    cfg
}

/// The other-rig case: `base` with the extrinsic off by about 7 cm / 5 deg and a 20 ms
/// camera time offset.
pub fn other_rig(base: &SimConfig) -> SimConfig {
    let mut cfg = base.clone();
    cfg.t_imu_cam = maploc_geom::Pose::from_parts(
        nalgebra::Translation3::new(0.05, 0.03, -0.04),
        nalgebra::UnitQuaternion::from_euler_angles(0.04, -0.06, 0.05),
    ) * cfg.t_imu_cam;
    cfg.camera.time_offset_s = 0.02;
    cfg
}

/// The wrong-origin case: a 2 s figure-eight whose origin is 30 cm / 20 deg off, and the
/// ESKF started under a matching initial covariance (so it acquires by multi-start).
pub fn wrong_origin_case(seed: u64) -> (SimConfig, LocalizerParams) {
    let mut cfg = config(TrajectoryKind::Figure8, 2.0, seed);
    cfg.origin_error = Some(OriginError {
        translation_m: 0.3,
        rotation_deg: 20.0,
    });
    let mut p = eskf(&cfg);
    p.eskf.initial_sigma_position = 0.3;
    p.eskf.initial_sigma_rotation = 20f64.to_radians();
    (cfg, p)
}

/// A pose the frame log holds in TUM's order.
pub use maploc_fusion::driver::pose_from_tum as pose;

/// Position (m) and rotation (rad) error of `p` against `truth` at time `t_s`.
pub fn error_at(truth: &[StampedPose], p: &maploc_geom::Pose, t_s: f64) -> (f64, f64) {
    let g = maploc_geom::pose::interpolate_at(truth, MonoTime::from_secs_f64(t_s))
        .expect("capture inside the truth");
    (
        (p.translation.vector - g.translation.vector).norm(),
        p.rotation.angle_to(&g.rotation),
    )
}

/// With `MAPLOC_MATRIX_TRACE=1` (any value), each frame of `r` on stderr: state, verdict,
/// fit, and how far the initial guess and the registration were from `truth` at the
/// capture time. For diagnosing one case and seed (`MAPLOC_MATRIX_CASES`, one seed).
pub fn trace_frames(r: &RunResult, truth: &[StampedPose], what: &str) {
    if std::env::var_os("MAPLOC_MATRIX_TRACE").is_none() {
        return;
    }
    let err = |p: &maploc_geom::Pose, t: f64| {
        let (dp, dr) = error_at(truth, p, t);
        (dp * 100.0, dr.to_degrees())
    };
    eprintln!("trace {what}: t state verdict inliers rmse_cm init_cm/deg reg_cm/deg moved_cm");
    for f in &r.frames {
        let (ic, id) = err(&pose(&f.initial_t_map_imu), f.t_capture_s);
        let reg = f
            .registered_t_map_imu
            .map(|v| err(&pose(&v), f.t_capture_s))
            .map_or("-".to_string(), |(c, d)| format!("{c:.2}/{d:.2}"));
        eprintln!(
            "  {:.3} {:?} {} nis={} {:.3} {:.2} {ic:.2}/{id:.2} {reg} {:.2}{}",
            f.t_capture_s,
            f.state,
            f.verdict,
            f.nis.map_or("-".to_string(), |n| format!("{n:.1}")),
            f.inlier_ratio.unwrap_or(f64::NAN),
            f.inlier_rmse.unwrap_or(f64::NAN) * 100.0,
            f.moved_m.unwrap_or(f64::NAN) * 100.0,
            if f.acquisition { " acq" } else { "" }
        );
    }
}
