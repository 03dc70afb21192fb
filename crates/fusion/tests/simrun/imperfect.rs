//! The imperfect-data conditions of issue #15 (what real data has) on top of the matrix's
//! standard ones, the localizer configured as a user would (from the stated rig and the
//! nominal IMU model, not from the simulator's truth), and the Done-when figures scored
//! against the map-consistent truth.

use maploc_fusion::driver::RunResult;
use maploc_fusion::{LocalizerParams, TrackingState};
use maploc_geom::pose::interpolate_at;
use maploc_geom::{MonoTime, StampedPose};
use maploc_sim::{
    Clutter, ExtrinsicError, Ghosting, ImuAxisErrors, ImuNoise, Misregistration, SimConfig,
    SimOutput, TimeOffsetError, TrajectoryKind,
};

use super::{config, eskf};

/// How much stronger the simulated bias random walk is than the configured one.
pub const BIAS_WALK_FACTOR: f64 = 5.0;

/// One imperfection of real data, or all of them.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Imperfection {
    /// The map misregistered by 1-4 cm, varying over the room.
    Misregistered,
    /// About 15 % of the frame points on objects the map lacks.
    Clutter,
    /// Surfaces doubled 3 cm / 1 deg apart on 30 % of the map's faces.
    Ghosted,
    /// The IMU's bias random walk 5x the configured one.
    BiasWalk,
    /// IMU scale factors 0.5-2 % and 0.5 deg axis misalignment.
    AxisErrors,
    /// The true extrinsic 1.5 cm / 1 deg off the configured one.
    Extrinsic,
    /// The camera's true delay 10 ms more than configured.
    TimeOffset,
    /// Every one of the above.
    All,
}

impl Imperfection {
    pub const EACH: [Imperfection; 8] = [
        Imperfection::Misregistered,
        Imperfection::Clutter,
        Imperfection::Ghosted,
        Imperfection::BiasWalk,
        Imperfection::AxisErrors,
        Imperfection::Extrinsic,
        Imperfection::TimeOffset,
        Imperfection::All,
    ];

    pub fn label(self) -> &'static str {
        match self {
            Imperfection::Misregistered => "map misregistered 1-4 cm (smooth field)",
            Imperfection::Clutter => "clutter the map lacks, ~15 % of the frame points",
            Imperfection::Ghosted => "ghosted map (30 % of faces doubled 3 cm / 1 deg off)",
            Imperfection::BiasWalk => "IMU bias random walk 5x the configured",
            Imperfection::AxisErrors => "IMU scale factors 0.5-2 %, axes misaligned 0.5 deg",
            Imperfection::Extrinsic => "extrinsic 1.5 cm / 1 deg off the configured",
            Imperfection::TimeOffset => "camera delay 10 ms more than configured",
            Imperfection::All => "all of the above at once",
        }
    }

    /// Whether the Done-when bound is the injected error + 0.5 cm rather than 1 cm.
    pub fn bound_is_injected(self) -> bool {
        matches!(
            self,
            Imperfection::Extrinsic | Imperfection::TimeOffset | Imperfection::All
        )
    }

    /// Switches this on in `c`.
    pub fn apply(self, c: &mut SimConfig) {
        let each = |i: Imperfection| self == i || self == Imperfection::All;
        if each(Imperfection::Misregistered) {
            c.map.misregistration = Some(Misregistration::default());
        }
        if each(Imperfection::Clutter) {
            c.clutter = Some(Clutter::default());
        }
        if each(Imperfection::Ghosted) {
            c.map.ghosting = Some(Ghosting::default());
        }
        if each(Imperfection::BiasWalk) {
            let d = ImuNoise::default();
            c.imu.noise.accel_bias_walk = BIAS_WALK_FACTOR * d.accel_bias_walk;
            c.imu.noise.gyro_bias_walk = BIAS_WALK_FACTOR * d.gyro_bias_walk;
        }
        if each(Imperfection::AxisErrors) {
            c.imu.axis_errors = Some(ImuAxisErrors::default());
        }
        if each(Imperfection::Extrinsic) {
            c.extrinsic_error = Some(ExtrinsicError::default());
        }
        if each(Imperfection::TimeOffset) {
            c.time_offset_error = Some(TimeOffsetError::default());
        }
    }
}

/// The matrix's standard conditions (tilted map, origin 5 cm / 3 deg off, 160x120) with
/// `which` switched on.
pub fn imperfect_config(
    which: Imperfection,
    trajectory: TrajectoryKind,
    secs: f64,
    seed: u64,
) -> SimConfig {
    let mut c = config(trajectory, secs, seed);
    which.apply(&mut c);
    c
}

/// The ESKF as a user would configure it for this rig: the stated extrinsic and camera delay
/// (`SimConfig::rig` is the configured one) and the nominal IMU noise model (the default
/// bias random walk, whatever the simulated one), at [`super::OFF`] as everywhere.
pub fn eskf_as_configured(cfg: &SimConfig) -> LocalizerParams {
    let mut nominal = cfg.clone();
    let d = ImuNoise::default();
    nominal.imu.noise.accel_bias_walk = d.accel_bias_walk;
    nominal.imu.noise.gyro_bias_walk = d.gyro_bias_walk;
    eskf(&nominal)
}

/// Position error the injected rig errors alone cause, metres: `|trans(X_true X_conf^-1)|`
/// for the extrinsic (the fix's `t_map_imu` is off by it, in body axes), plus the RMS over
/// the truth from `from_s` of how far the IMU moves in the extra camera delay. 0 without
/// either.
pub fn injected_error_m(sim: &SimOutput, from_s: f64) -> f64 {
    let cfg = &sim.config;
    let e = sim.true_t_imu_cam * cfg.t_imu_cam.inverse();
    let extrinsic = e.translation.vector.norm();
    let delay = cfg.time_offset_error.as_ref().map_or(0.0, |e| e.seconds);
    let gt = &sim.sequence.ground_truth;
    let dt = (delay * 1e9).round() as i64;
    let (mut s, mut n) = (0.0, 0usize);
    if dt != 0 {
        for g in gt.iter().filter(|g| g.t.as_secs_f64() >= from_s) {
            let later = MonoTime(g.t.nanos() + dt);
            if let Some(p) = interpolate_at(gt, later) {
                s += (p.translation.vector - g.pose.translation.vector).norm_squared();
                n += 1;
            }
        }
    }
    extrinsic + if n > 0 { (s / n as f64).sqrt() } else { 0.0 }
}

/// Share (%) of the estimates after `from_s` in `state`.
pub fn state_share(r: &RunResult, from_s: f64, state: TrackingState) -> f64 {
    let tail: Vec<_> = r
        .estimates
        .iter()
        .filter(|e| e.t.as_secs_f64() > from_s)
        .collect();
    100.0 * tail.iter().filter(|e| e.state == state).count() as f64 / tail.len().max(1) as f64
}

/// Largest position error (m) against `truth` of an accepted fix's filtered pose (the
/// estimate at its capture time once it was applied): what accepting it did to the state.
pub fn worst_after_accepted_fix(r: &RunResult, truth: &[StampedPose]) -> f64 {
    r.frames
        .iter()
        .filter(|f| f.verdict.is_accepted())
        .map(|f| super::error_at(truth, &super::pose(&f.filtered_t_map_imu), f.t_capture_s).0)
        .fold(0.0, f64::max)
}

/// Seconds from the first estimate to the first TRACKING one after which the state never
/// goes LOST again (infinite when there is none).
pub fn time_to_tracking(r: &RunResult) -> f64 {
    let t0 = r.estimates.first().map_or(0.0, |e| e.t.as_secs_f64());
    let last_lost = r
        .estimates
        .iter()
        .rposition(|e| e.state == TrackingState::Lost);
    let from = last_lost.map_or(0, |i| i + 1);
    r.estimates[from.min(r.estimates.len())..]
        .iter()
        .find(|e| e.state == TrackingState::Tracking)
        .map_or(f64::INFINITY, |e| e.t.as_secs_f64() - t0)
}

/// The wrong-start case of #15's Done-when: origin 30 cm / 20 deg off on a ghosted,
/// misregistered map, a 3 s figure-eight, the ESKF with its default initial sigmas.
pub fn wrong_start_imperfect(seed: u64) -> SimConfig {
    let mut c = config(TrajectoryKind::Figure8, 3.0, seed);
    Imperfection::Ghosted.apply(&mut c);
    Imperfection::Misregistered.apply(&mut c);
    c.origin_error = Some(maploc_sim::OriginError {
        translation_m: 0.3,
        rotation_deg: 20.0,
    });
    c
}

/// The kidnap case (`super::kidnap_config`) on a ghosted, misregistered, cluttered map.
pub fn kidnap_imperfect(seed: u64) -> SimConfig {
    let mut c = super::kidnap_config(seed);
    Imperfection::Ghosted.apply(&mut c);
    Imperfection::Misregistered.apply(&mut c);
    Imperfection::Clutter.apply(&mut c);
    c
}
