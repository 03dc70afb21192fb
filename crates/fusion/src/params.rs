//! Localizer parameters (the `[localizer]` config section embeds [`LocalizerParams`]).
//!
//! Units: metres, radians, seconds unless a field name says otherwise. Every struct has a
//! `Default` that is the recommended setting and rejects unknown keys.

use serde::{Deserialize, Serialize};

use maploc_geom::{Rig, STANDARD_GRAVITY};

use crate::error::FusionError;

/// Which estimator runs on the IMU side.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The thesis' dead reckoning with its defects fixed (the baseline).
    Thesis,
    /// Error-state Kalman filter with delayed-fix handling (the product).
    #[default]
    Eskf,
}

impl std::str::FromStr for Mode {
    type Err = FusionError;
    fn from_str(s: &str) -> Result<Self, FusionError> {
        match s {
            "thesis" => Ok(Mode::Thesis),
            "eskf" => Ok(Mode::Eskf),
            other => Err(FusionError::UnknownMode(other.to_string())),
        }
    }
}

/// ESKF noise model and initial uncertainty.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EskfParams {
    /// Accelerometer white noise density, m/s^2/sqrt(Hz).
    pub accel_noise_density: f64,
    /// Gyroscope white noise density, rad/s/sqrt(Hz).
    pub gyro_noise_density: f64,
    /// Accelerometer bias random walk, m/s^3/sqrt(Hz).
    pub accel_bias_random_walk: f64,
    /// Gyroscope bias random walk, rad/s^2/sqrt(Hz).
    pub gyro_bias_random_walk: f64,
    /// What the IMU model lacks, as pose random walks: position (m/sqrt(s)) and rotation
    /// (rad/sqrt(s)). A fix is registered to a map made on another visit (offset by a few cm,
    /// warped, ghosted) and the IMU has scale, misalignment and bias drift the white-noise
    /// model above does not have: integrated motion and map-registered fixes then disagree
    /// by centimetres and half a degree per second (real depth against a fused map, fixes at
    /// 6 Hz: up to 2-4 cm from one frame to the next), and a filter that does not expect it
    /// refuses right fixes as outliers. The most to expect: `model_error` learns the factor
    /// on them, so a clean map and IMU keep a tight filter. The rotation walk is one of MAP
    /// itself (a map warped or turned where the rig is): attitude and gravity in MAP turn
    /// together.
    pub model_error_position: f64,
    pub model_error_rotation: f64,
    /// Initial 1-sigma of the origin pose: rotation (rad) and position (m).
    pub initial_sigma_rotation: f64,
    pub initial_sigma_position: f64,
    /// Initial 1-sigma velocity (m/s) and biases (m/s^2, rad/s). The velocity's is wide: a
    /// rig may already move when the localizer starts (a restart in flight without state, a
    /// recording cut from a flight), and the first two fixes pin it either way; a rig known
    /// to be at rest may set it small.
    pub initial_sigma_velocity: f64,
    pub initial_sigma_accel_bias: f64,
    pub initial_sigma_gyro_bias: f64,
    /// Gravity magnitude used when gravity comes from the rest recording, m/s^2.
    pub gravity_magnitude: f64,
    /// Gravity vector in MAP (m/s^2, pointing down). When unset it is derived from the origin
    /// pose and the accelerometer at rest (MAP is never assumed level).
    pub gravity_map: Option<[f64; 3]>,
    /// Known accelerometer bias (IMU axes, m/s^2), e.g. from a six-position calibration: the
    /// initial bias estimate, and removed from the rest recording before gravity is derived.
    pub initial_accel_bias: Option<[f64; 3]>,
    /// Known gyro bias (IMU axes, rad/s), e.g. persisted by a daemon that restarts in flight:
    /// the initial estimate instead of the mean rate of the rest recording.
    pub initial_gyro_bias: Option<[f64; 3]>,
    /// Correct delayed fixes at their capture time and re-propagate (true), or apply them as if
    /// they were current (false; only for comparison, it is measurably worse).
    pub delay_compensation: bool,
    /// IMU samples of history kept for delayed fixes (fixed capacity: at 250 Hz, 512 = 2 s).
    pub history_len: usize,
}

impl Default for EskfParams {
    fn default() -> Self {
        EskfParams {
            accel_noise_density: 2.0e-3,
            gyro_noise_density: 2.0e-4,
            accel_bias_random_walk: 1.0e-4,
            gyro_bias_random_walk: 1.0e-5,
            model_error_position: 0.02,
            model_error_rotation: 0.5f64.to_radians(),
            initial_sigma_rotation: 5f64.to_radians(),
            initial_sigma_position: 0.10,
            initial_sigma_velocity: 0.5,
            initial_sigma_accel_bias: 0.05,
            initial_sigma_gyro_bias: 2.0e-3,
            gravity_magnitude: STANDARD_GRAVITY,
            gravity_map: None,
            initial_accel_bias: None,
            initial_gyro_bias: None,
            delay_compensation: true,
            history_len: 512,
        }
    }
}

/// Thesis-mode settings (thesis-digest §4.2).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ThesisParams {
    /// Moving-average window over accelerations (the thesis' `-f`, default 20, max 50).
    pub filter_size: usize,
    /// Per-axis six-position offsets in IMU axes, m/s^2 (the thesis measured -0.12, -0.18,
    /// -0.15 but never applied them; here they are applied when given).
    pub six_position_offsets: Option<[f64; 3]>,
}

impl Default for ThesisParams {
    fn default() -> Self {
        ThesisParams {
            filter_size: 20,
            six_position_offsets: None,
        }
    }
}

/// Maximum moving-average window (the thesis' limit).
pub const MAX_FILTER_SIZE: usize = maploc_imu::MovingAverage::MAX_WINDOW;

/// How registration diagnostics become a measurement covariance.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MeasurementParams {
    /// Multiplies the registration covariance (raw (J^T J)^-1 * s^2 is too confident:
    /// residuals are correlated and the map itself is noisy). With the floors below, the
    /// default is calibrated on the simulator's full matrix (four trajectories x five seeds,
    /// noise densities 2x too small): position NEES inside its 95 % band on 16 of the 20
    /// flights; two figure-eights are just under-confident, a hover and an aggressive
    /// flight over-confident.
    pub covariance_inflation: f64,
    /// Floor 1-sigma added to every fix: rotation (rad) and translation (m).
    pub floor_sigma_rotation: f64,
    pub floor_sigma_translation: f64,
    /// Floor 1-sigma of a fix's tilt (rotation about the horizontal axes), rad, on a map
    /// whose fixes disagree with the IMU as much as `eskf.model_error_*` allow; the rotation
    /// floor above is then the one about gravity. Scaled with the model-error factor learnt
    /// from the innovations (see `measurement::tilt_floor` and `model_error`).
    pub floor_sigma_tilt: f64,
    /// A direction is degenerate when the geometry is weak along it relative to its
    /// strongest direction (information ratio above `degenerate_condition`, rotation scaled
    /// by `degeneracy_lever_m` into metres) AND its 1-sigma after inflation exceeds
    /// `degenerate_sigma_m` (3 mm: twice the translation floor). Relative, because the absolute information also scales with
    /// the point count and the range: on the simulator the furnished room's worst frames
    /// reach a ratio of ~2e3 while a corridor's axis sits at ~8e3, yet their weakest absolute
    /// eigenvalues overlap. The absolute floor keeps a direction pinned to a few mm TRACKING.
    pub degenerate_condition: f64,
    pub degenerate_sigma_m: f64,
    /// Lever arm, metres, that makes rotation and translation information comparable.
    pub degeneracy_lever_m: f64,
    /// Variance given to degenerate directions so the fix does not act along them.
    pub degenerate_variance: f64,
    /// Covariance matching: scale every fix covariance by a factor learnt from the innovations
    /// (mean NIS per degree of freedom over about `adaptive_window` fixes -> 1), so the
    /// reported covariance stays honest when the registration's own estimate is off. Off by
    /// default: on the simulator the fix errors are correlated from frame to frame (the same
    /// map and geometry), the innovations stay small while the errors do not, and matching
    /// the innovations then makes the covariance over-confident (position NEES 9 vs 3).
    pub adaptive: bool,
    pub adaptive_window: f64,
    /// Bounds of the learnt factor.
    pub adaptive_min: f64,
    pub adaptive_max: f64,
}

impl Default for MeasurementParams {
    fn default() -> Self {
        MeasurementParams {
            covariance_inflation: 3.0,
            floor_sigma_rotation: 0.175f64.to_radians(),
            floor_sigma_translation: 0.0015,
            floor_sigma_tilt: 3f64.to_radians(),
            degenerate_condition: 4.0e3,
            degenerate_sigma_m: 0.003,
            degeneracy_lever_m: 1.0,
            degenerate_variance: 1.0e4,
            adaptive: false,
            adaptive_window: 30.0,
            adaptive_min: 0.1,
            adaptive_max: 10.0,
        }
    }
}

/// Gates a fix must pass, and the state-machine thresholds.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GateParams {
    /// Minimum filtered points in the frame.
    pub min_points: usize,
    /// Minimum correspondences and fraction of source points that found a map point.
    pub min_correspondences: usize,
    pub min_inlier_ratio: f64,
    /// Maximum inlier RMSE, metres.
    pub max_inlier_rmse: f64,
    /// Chi-square probability of the innovation gate: 0.95, 0.99 or 0.999.
    pub innovation_probability: f64,
    /// Consecutive rejected fixes after which the state is LOST.
    pub lost_after_rejections: u32,
    /// Re-anchor after this many consecutive well-constrained fixes the innovation gate
    /// refused that agree with each other (see `reanchor`); 0 never re-anchors. Below
    /// `lost_after_rejections`, or the state is LOST first.
    pub reanchor_after: u32,
    /// Seconds without an accepted fix after which the state is DEGRADED / LOST.
    pub degraded_after_s: f64,
    pub lost_after_s: f64,
    /// Position 1-sigma (m) above which the state is LOST whatever else holds.
    pub lost_sigma_position: f64,
}

impl Default for GateParams {
    fn default() -> Self {
        GateParams {
            min_points: 100,
            min_correspondences: 100,
            min_inlier_ratio: 0.5,
            max_inlier_rmse: 0.05,
            innovation_probability: 0.999,
            lost_after_rejections: 5,
            reanchor_after: 3,
            degraded_after_s: 0.3,
            lost_after_s: 1.0,
            lost_sigma_position: 0.5,
        }
    }
}

/// Multi-start re-acquisition (LOST, or at start under a large initial covariance).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReacquireParams {
    pub enabled: bool,
    /// Acquire instead of track while the predicted position / rotation 1-sigma exceeds these.
    pub trigger_sigma_position: f64,
    pub trigger_sigma_rotation: f64,
    /// Yaw offsets (about gravity) tried: +-steps * step, radians (clipped to +-180 deg).
    pub yaw_step: f64,
    pub yaw_steps: u32,
    /// Translation offsets tried in the plane normal to gravity: +-steps * step, metres.
    pub translation_step: f64,
    pub translation_steps: u32,
    /// Starts tried per frame; the grid (nearest offsets first) is walked over successive
    /// frames while acquiring, so a wide search fits the frame budget.
    pub max_starts_per_frame: usize,
    /// Source points used by the coarse stage, and how many coarse winners are refined.
    pub coarse_points: usize,
    pub refine_best: usize,
    /// Absolute floors for an acquired fix (the tracking gate's by default). Acquisition
    /// decides relatively: the best hypothesis against the runner-up (`max_ambiguity`), then
    /// the next frame must land where the IMU's motion since says. A right pose keeps 99 %
    /// of a frame on a simulated room but 45-90 % on real depth against a map made from
    /// other frames, so no absolute bound separates right from wrong on both.
    pub min_inlier_ratio: f64,
    pub max_inlier_rmse: f64,
    /// Largest ratio of outlier fractions, best / runner-up, for the best to count as
    /// clearly better (1 - inlier ratio: 0.7 means the best has at most 70 % of the
    /// runner-up's unmatched points).
    pub max_ambiguity: f64,
    /// Hypotheses closer than this (translation + rotation at 1 m, metres) are the same one.
    pub distinct_m: f64,
}

impl Default for ReacquireParams {
    fn default() -> Self {
        let tracking = GateParams::default();
        ReacquireParams {
            enabled: true,
            trigger_sigma_position: 0.2,
            trigger_sigma_rotation: 10f64.to_radians(),
            yaw_step: 30f64.to_radians(),
            yaw_steps: 6,
            translation_step: 0.3,
            translation_steps: 6,
            max_starts_per_frame: 100,
            coarse_points: 400,
            refine_best: 3,
            min_inlier_ratio: tracking.min_inlier_ratio,
            max_inlier_rmse: tracking.max_inlier_rmse,
            max_ambiguity: 0.7,
            distinct_m: 0.1,
        }
    }
}

/// Everything the localizer needs besides the map and the registration engine.
#[derive(Copy, Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocalizerParams {
    pub mode: Mode,
    /// The camera extrinsic and time offset: `[camera]` of the configuration (one home for
    /// them), set by whoever builds the parameters; not a `[localizer]` key.
    #[serde(skip)]
    pub rig: Rig,
    pub eskf: EskfParams,
    pub thesis: ThesisParams,
    pub measurement: MeasurementParams,
    pub gate: GateParams,
    pub reacquire: ReacquireParams,
}

impl LocalizerParams {
    /// Checks ranges; the message names the key.
    pub fn validate(&self) -> Result<(), FusionError> {
        self.rig.t_imu_cam.pose().map_err(FusionError::Extrinsic)?;
        let t = &self.thesis;
        if t.filter_size == 0 || t.filter_size > MAX_FILTER_SIZE {
            return Err(FusionError::FilterSize(t.filter_size));
        }
        let e = &self.eskf;
        for (name, v) in [
            ("accel_noise_density", e.accel_noise_density),
            ("gyro_noise_density", e.gyro_noise_density),
            ("accel_bias_random_walk", e.accel_bias_random_walk),
            ("gyro_bias_random_walk", e.gyro_bias_random_walk),
            ("initial_sigma_rotation", e.initial_sigma_rotation),
            ("initial_sigma_position", e.initial_sigma_position),
            ("initial_sigma_velocity", e.initial_sigma_velocity),
            ("initial_sigma_accel_bias", e.initial_sigma_accel_bias),
            ("initial_sigma_gyro_bias", e.initial_sigma_gyro_bias),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FusionError::NotPositive { name, value: v });
            }
        }
        for (name, v) in [
            ("model_error_position", e.model_error_position),
            ("model_error_rotation", e.model_error_rotation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(FusionError::Negative { name, value: v });
            }
        }
        if e.history_len < 8 {
            return Err(FusionError::HistoryTooShort(e.history_len));
        }
        let g = &self.gate;
        if g.reanchor_after == 1
            || (g.reanchor_after > 0 && g.reanchor_after >= g.lost_after_rejections)
            || g.reanchor_after as usize > crate::reanchor::MAX_RUN
        {
            return Err(FusionError::ReanchorAfter {
                reanchor_after: g.reanchor_after,
                lost_after_rejections: g.lost_after_rejections,
            });
        }
        if crate::chi2::chi2_quantile(6, self.gate.innovation_probability).is_none() {
            return Err(FusionError::InnovationProbability(
                self.gate.innovation_probability,
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate() {
        let p = LocalizerParams::default();
        assert_eq!(p.validate(), Ok(()));
        assert_eq!(p.mode, Mode::Eskf);
    }

    #[test]
    fn errors_name_the_key() {
        let mut p = LocalizerParams::default();
        p.thesis.filter_size = 51;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("localizer.thesis.filter_size = 51"));
        let mut p = LocalizerParams::default();
        p.eskf.gyro_noise_density = 0.0;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("localizer.eskf.gyro_noise_density"));
        let mut p = LocalizerParams::default();
        p.gate.innovation_probability = 0.9;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("localizer.gate.innovation_probability"));
        let mut p = LocalizerParams::default();
        p.gate.reanchor_after = 5;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("localizer.gate.reanchor_after = 5"));
        p.gate.reanchor_after = 0;
        assert_eq!(p.validate(), Ok(()));
        p.eskf.model_error_position = -1.0;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("localizer.eskf.model_error_position = -1 must be zero or positive"));
        let mut p = LocalizerParams::default();
        p.rig.t_imu_cam.rotation[0][0] = 2.0;
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("camera.t_imu_cam: rotation"));
        assert!("kalman"
            .parse::<Mode>()
            .unwrap_err()
            .to_string()
            .contains("'kalman'"));
        assert_eq!("thesis".parse::<Mode>(), Ok(Mode::Thesis));
    }
}
