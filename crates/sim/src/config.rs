//! Simulator configuration: scene, flight, rig, sensor noise and the injected faults.
//!
//! Every struct is serde with `deny_unknown_fields` and a `Default` that reproduces the real
//! rig (Xtion PRO LIVE at 640x480 @ 30 Hz, PhidgetSpatial 1044 at 250 Hz, the design.md
//! extrinsic). Units: metres, seconds, radians unless a field name says otherwise (`_deg`,
//! `_hz`, `_gauss`, ...).

use maploc_geom::{Extrinsic, Intrinsics, Pose, Rig};
use maploc_imu::MadgwickParams;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::SimError;

/// Which world to build.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneKind {
    /// A furnished room (walls, floor, ceiling, tables, boxes, shelves), seeded variations.
    Room,
    /// A long corridor of flat walls: nearly featureless along its axis (the hard case).
    Corridor,
}

/// Which flight to fly.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrajectoryKind {
    /// The thesis test: a straight horizontal motion of ~9 s (hand-carried rig).
    Thesis,
    /// A hover with a few centimetres of drift.
    Hover,
    /// A figure-eight with yaw, moderate speed.
    Figure8,
    /// A fast figure-eight: >= 1.5 m/s, >= 120 deg/s yaw rate, >= 5 m/s^2.
    Aggressive,
}

/// Depth-camera artefacts. `enabled = false` gives exact ray-cast depth (range limits still
/// apply). Noise follows the structured-light disparity model: the disparity
/// `d = focal_baseline / z` gets Gaussian noise of `sigma_coeff * focal_baseline` pixels, which
/// is `sigma_z = sigma_coeff * z^2` in depth, and is quantized in steps of `disparity_step_px`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DepthNoise {
    pub enabled: bool,
    /// `sigma_z / z^2`, 1/m: 1.4e-3 gives 1.4 mm at 1 m and 12.6 mm at 3 m.
    pub sigma_coeff: f64,
    /// VGA focal length times the projector baseline, px * m (575.8 px * 0.075 m).
    pub focal_baseline_px_m: f64,
    /// Disparity quantization step, pixels (PS1080: 1/8 px sub-pixel disparity).
    pub disparity_step_px: f64,
    /// Depth rounding of the driver's output, metres (OpenNI2: 1 mm); 0 = none.
    pub depth_resolution_m: f64,
    /// Incidence angle (from the surface normal) where dropouts start, degrees.
    pub grazing_start_deg: f64,
    /// Incidence angle beyond which every pixel drops out, degrees.
    pub grazing_full_deg: f64,
    /// Probability that any pixel has no depth (speckle), 0..1.
    pub random_dropout: f64,
    /// Depth step between 4-neighbours that counts as an edge, metres.
    pub edge_jump_m: f64,
    /// Probability that a foreground edge pixel becomes a mixed ("flying") pixel, 0..1.
    pub flying_probability: f64,
}

impl Default for DepthNoise {
    fn default() -> Self {
        DepthNoise {
            enabled: true,
            sigma_coeff: 1.4e-3,
            focal_baseline_px_m: 575.8 * 0.075,
            disparity_step_px: 0.125,
            depth_resolution_m: 0.001,
            grazing_start_deg: 70.0,
            grazing_full_deg: 84.0,
            random_dropout: 0.002,
            edge_jump_m: 0.1,
            flying_probability: 0.5,
        }
    }
}

impl DepthNoise {
    /// Exact depth: no noise, quantization, dropouts or flying pixels.
    pub fn off() -> Self {
        DepthNoise {
            enabled: false,
            ..DepthNoise::default()
        }
    }
}

/// The depth camera and its timing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    pub width: u32,
    pub height: u32,
    pub rate_hz: f64,
    /// `None`: the Xtion VGA intrinsics (`Intrinsics::xtion_vga()`) scaled to `width x height`.
    pub intrinsics: Option<Intrinsics>,
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Camera latency relative to the IMU, seconds: a frame rendered at true time `t` is
    /// stamped `t + time_offset_s` (positive = the camera stamps late). A localizer must
    /// subtract it (design.md `camera.time_offset`).
    pub time_offset_s: f64,
    /// True time of the first frame after the IMU's first sample, seconds.
    pub first_frame_s: f64,
    pub noise: DepthNoise,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 640,
            height: 480,
            rate_hz: 30.0,
            intrinsics: None,
            min_range_m: 0.8,
            max_range_m: 3.5,
            time_offset_s: 0.0,
            first_frame_s: 0.0,
            noise: DepthNoise::default(),
        }
    }
}

impl CameraConfig {
    /// The intrinsics in use: the configured ones, or the Xtion's scaled to the resolution.
    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics.unwrap_or_else(|| {
            let k = Intrinsics::xtion_vga();
            let (sx, sy) = (self.width as f64 / 640.0, self.height as f64 / 480.0);
            Intrinsics {
                fx: k.fx * sx,
                fy: k.fy * sy,
                cx: k.cx * sx,
                cy: k.cy * sy,
            }
        })
    }
}

/// IMU errors, per axis, in the body frame. White-noise sigmas are per sample at the IMU rate
/// (the 1044_0 data-sheet figures ROS uses: 280 ug, 0.095 deg/s, 1.1 mG). The turn-on bias is
/// drawn once per run (N(0, sigma) per axis); the bias then random-walks with the given
/// density. Turn-on and random-walk figures are not on the data sheet: they are assumptions of
/// the right order for a MEMS unit (the thesis measured accelerometer offsets of 0.12-0.18
/// m/s^2 in its six-position test). Quantization and saturation are the device's
/// (phidgetspatial-usb.md section 4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuNoise {
    /// Master switch: `false` = exact specific force, rate and field (no bias, noise,
    /// quantization or saturation).
    pub enabled: bool,
    pub accel_white_mps2: f64,
    pub gyro_white_radps: f64,
    pub mag_white_gauss: f64,
    pub accel_turn_on_bias_mps2: f64,
    pub gyro_turn_on_bias_radps: f64,
    /// Accelerometer bias random walk, m/s^2 per sqrt(s).
    pub accel_bias_walk: f64,
    /// Gyro bias random walk, rad/s per sqrt(s).
    pub gyro_bias_walk: f64,
    /// Apply the device's count resolution and range limits.
    pub quantize: bool,
}

impl Default for ImuNoise {
    fn default() -> Self {
        ImuNoise {
            enabled: true,
            accel_white_mps2: 280e-6 * STANDARD_GRAVITY,
            gyro_white_radps: 0.095f64.to_radians(),
            mag_white_gauss: 1.1e-3,
            accel_turn_on_bias_mps2: 0.05,
            gyro_turn_on_bias_radps: 0.2f64.to_radians(),
            accel_bias_walk: 2e-4,
            gyro_bias_walk: 2e-5,
            quantize: true,
        }
    }
}

impl ImuNoise {
    /// Exact measurements.
    pub fn off() -> Self {
        ImuNoise {
            enabled: false,
            ..ImuNoise::default()
        }
    }
}

/// The standard gravity used to express the accelerometer's milli-g figures.
pub use maploc_geom::STANDARD_GRAVITY;

/// The IMU, its local magnetic field and the orientation filter that fills the quaternion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    pub rate_hz: f64,
    /// Local gravity, m/s^2 (world -z).
    pub gravity_mps2: f64,
    /// Total field strength, gauss.
    pub field_gauss: f64,
    /// Inclination (dip) below the horizontal, degrees (positive: field points down, as in
    /// the northern hemisphere).
    pub inclination_deg: f64,
    /// Declination: magnetic north is this far east of true north (world +y), degrees.
    pub declination_deg: f64,
    /// A magnetometer reading on every n-th sample (1044: every 2nd, 125 Hz).
    pub mag_every: u32,
    /// Length of the rest recording before the flight (`imu_calibration.txt`), seconds.
    pub calibration_s: f64,
    pub noise: ImuNoise,
    /// Scale-factor and axis-misalignment errors of accelerometer and gyro (`None`: ideal
    /// axes). Applied even with `noise.enabled = false`: they are their own switch.
    pub axis_errors: Option<ImuAxisErrors>,
    /// The recorder's orientation filter (our Madgwick).
    pub madgwick: MadgwickParams,
}

/// What an uncalibrated MEMS triad has beyond bias and noise: each sensing axis reads
/// `(1 + s_i)` times the true value along an axis tilted from the body axis. Drawn once per
/// run, independently for the accelerometer and the gyro: `|s_i|` uniform in
/// `[scale_min, scale_max]` with a random sign; each axis tilted by exactly
/// `misalignment_deg` in a random direction (non-orthogonal axes, as a real triad). The
/// magnetometer is left ideal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuAxisErrors {
    /// Smallest scale-factor error, a fraction (0.005 = 0.5 %).
    pub scale_min: f64,
    /// Largest scale-factor error, a fraction.
    pub scale_max: f64,
    /// Tilt of each sensing axis from its body axis, degrees.
    pub misalignment_deg: f64,
}

impl Default for ImuAxisErrors {
    fn default() -> Self {
        ImuAxisErrors {
            scale_min: 0.005,
            scale_max: 0.02,
            misalignment_deg: 0.5,
        }
    }
}

impl Default for ImuConfig {
    fn default() -> Self {
        ImuConfig {
            rate_hz: 250.0,
            gravity_mps2: 9.81,
            field_gauss: 0.5,
            inclination_deg: 60.0,
            declination_deg: 0.0,
            mag_every: 2,
            calibration_s: 2.0,
            noise: ImuNoise::default(),
            axis_errors: None,
            madgwick: MadgwickParams::default(),
        }
    }
}

/// "Ghosting" of a map fused from many frames: parts of the surface appear twice, the copy
/// slightly displaced (a drifting SLAM closing on itself).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ghosting {
    /// Number of ghost copies.
    pub copies: u32,
    /// Fraction of the scene's surfaces (by patch) each copy duplicates, 0..1.
    pub fraction: f64,
    /// Translation of each copy, metres (random direction).
    pub offset_m: f64,
    /// Rotation of each copy about its patch, degrees (random axis).
    pub rotation_deg: f64,
}

impl Default for Ghosting {
    fn default() -> Self {
        Ghosting {
            copies: 1,
            fraction: 0.3,
            offset_m: 0.03,
            rotation_deg: 1.0,
        }
    }
}

/// The prior map: a dense sampling of the scene's surfaces, in MAP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Grid spacing of the surface samples, metres.
    pub spacing_m: f64,
    /// If set, the spacing is chosen to give about this many points (overrides `spacing_m`).
    pub target_points: Option<usize>,
    /// Gaussian noise on each map point along all axes, metres (a fused map is not exact).
    pub noise_m: f64,
    pub ghosting: Option<Ghosting>,
    /// The map misregistered against the truth (drift between the mapping visit and this one).
    pub misregistration: Option<Misregistration>,
}

/// A map made on another visit: every map point (ghosts included) displaced by a smooth
/// field over the room, `d(p) = t0 + (R0 - I)(p - c) + sum_k a_k sin(n_k . p + phi_k)`
/// (WORLD, `c` the room's centre): a rigid part (translation `t0`, a small rotation `R0`
/// about the centre) plus a smooth non-rigid warp of a few low-frequency terms. Directions,
/// wave vectors and phases are seeded. The magnitudes are set from the range: `|t0|` is
/// the middle of `[min_m, max_m]`, and the varying part (rotation over the room's half
/// diagonal, plus the warp) is at most half its width, so `min_m <= |d(p)| <= max_m`
/// everywhere in the room.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Misregistration {
    /// Smallest displacement of any point in the room, metres.
    pub min_m: f64,
    /// Largest displacement of any point in the room, metres.
    pub max_m: f64,
    /// Share of the varying part that is the rigid rotation (the rest is the warp), 0..1.
    pub rigid_share: f64,
    /// Wavelength of the warp's terms, metres (longer than the furniture: low frequency).
    pub wavelength_m: f64,
    /// Number of warp terms.
    pub terms: u32,
}

impl Default for Misregistration {
    fn default() -> Self {
        Misregistration {
            min_m: 0.01,
            max_m: 0.04,
            rigid_share: 0.5,
            wavelength_m: 4.0,
            terms: 3,
        }
    }
}

/// Objects in the frames that the map lacks (furniture moved in, people, boxes): boxes
/// standing on the floor, placed where the flight looks and kept clear of it, added until
/// about `fraction` of the frames' points (mean over the flight, measured on coarse
/// renderings; none of them below half of it) fall on them, or `max_objects` are placed.
/// See [`crate::clutter`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Clutter {
    /// Share of the frames' points on clutter to aim for, 0..0.6.
    pub fraction: f64,
    pub max_objects: u32,
    /// Footprint side range, metres.
    pub min_size_m: f64,
    pub max_size_m: f64,
    /// Height range, metres.
    pub min_height_m: f64,
    pub max_height_m: f64,
}

impl Default for Clutter {
    fn default() -> Self {
        Clutter {
            fraction: 0.15,
            max_objects: 40,
            min_size_m: 0.2,
            max_size_m: 0.45,
            min_height_m: 0.4,
            max_height_m: 1.7,
        }
    }
}

/// The extrinsic the configuration states (`SimConfig::t_imu_cam`) is wrong: the true
/// `T_imu_cam` the frames are rendered with is `t_imu_cam * exp(rot, trans)` (CAM axes,
/// on the right), `rotation_deg` and `translation_m` in random (seeded) directions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExtrinsicError {
    pub translation_m: f64,
    pub rotation_deg: f64,
}

impl Default for ExtrinsicError {
    fn default() -> Self {
        ExtrinsicError {
            translation_m: 0.015,
            rotation_deg: 1.0,
        }
    }
}

/// The camera's true stamping delay differs from the configured `camera.time_offset_s`: the
/// frames are stamped `t + time_offset_s + seconds`, while [`SimConfig::rig`] still undoes
/// only `time_offset_s`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimeOffsetError {
    pub seconds: f64,
}

impl Default for TimeOffsetError {
    fn default() -> Self {
        TimeOffsetError { seconds: 0.01 }
    }
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            spacing_m: 0.02,
            target_points: None,
            noise_m: 0.002,
            ghosting: None,
            misregistration: None,
        }
    }
}

/// A MAP frame that is not level: `t_map_world` from roll/pitch/yaw (ZYX, degrees) and a
/// translation, as an RGB-D SLAM map starting at some camera pose would be.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapTilt {
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub yaw_deg: f64,
    pub translation_m: [f64; 3],
}

impl Default for MapTilt {
    fn default() -> Self {
        MapTilt {
            roll_deg: 12.0,
            pitch_deg: -17.0,
            yaw_deg: 35.0,
            translation_m: [-1.2, 0.7, -0.9],
        }
    }
}

impl MapTilt {
    /// `T_map_world`.
    pub fn t_map_world(&self) -> Pose {
        Pose::from_parts(
            Translation3::from(Vector3::from(self.translation_m)),
            UnitQuaternion::from_euler_angles(
                self.roll_deg.to_radians(),
                self.pitch_deg.to_radians(),
                self.yaw_deg.to_radians(),
            ),
        )
    }
}

/// A "kidnap": at `t_s` (seconds of true time) the rig is carried elsewhere. The ground truth
/// jumps by a rotation about the vertical through the flight area's centre followed by a
/// horizontal shift; the IMU sees nothing of it (its accelerometer and gyro keep reading the
/// continuous flight; the magnetometer reads the field in the new, true attitude). The
/// simulator picks the first jump from a fixed candidate list that moves the rig at least
/// `min_translation_m` and `min_rotation_deg` and keeps the rest of the flight clear of the
/// scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Kidnap {
    pub t_s: f64,
    pub min_translation_m: f64,
    pub min_rotation_deg: f64,
}

impl Default for Kidnap {
    fn default() -> Self {
        Kidnap {
            t_s: 5.0,
            min_translation_m: 0.5,
            min_rotation_deg: 30.0,
        }
    }
}

/// A wrong `origin.txt`: the true start pose perturbed on the right by a rotation of
/// `rotation_deg` and a translation of `translation_m` (child axes), random directions.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OriginError {
    pub translation_m: f64,
    pub rotation_deg: f64,
}

impl Default for OriginError {
    fn default() -> Self {
        OriginError {
            translation_m: 0.05,
            rotation_deg: 3.0,
        }
    }
}

/// Everything one simulated sequence depends on. Same config -> byte-identical output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    pub seed: u64,
    pub scene: SceneKind,
    /// Vary the scene's sizes and furniture with the seed (`false`: the nominal scene).
    pub scene_variation: bool,
    pub trajectory: TrajectoryKind,
    /// Length of the sequence (true time), seconds.
    pub duration_s: f64,
    pub camera: CameraConfig,
    pub imu: ImuConfig,
    /// `T_imu_cam`: maps CAM (optical) points into IMU (body) coordinates, as configured;
    /// also the true one unless `extrinsic_error` is set.
    pub t_imu_cam: Pose,
    pub map: MapConfig,
    /// `None`: MAP = WORLD (level).
    pub map_tilt: Option<MapTilt>,
    pub kidnap: Option<Kidnap>,
    pub origin_error: Option<OriginError>,
    /// Objects in the frames that the map lacks.
    pub clutter: Option<Clutter>,
    /// The true extrinsic differs from `t_imu_cam`.
    pub extrinsic_error: Option<ExtrinsicError>,
    /// The true camera delay differs from `camera.time_offset_s`.
    pub time_offset_error: Option<TimeOffsetError>,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            seed: 1,
            scene: SceneKind::Room,
            scene_variation: true,
            trajectory: TrajectoryKind::Figure8,
            duration_s: 10.0,
            camera: CameraConfig::default(),
            imu: ImuConfig::default(),
            t_imu_cam: default_t_imu_cam(),
            map: MapConfig::default(),
            map_tilt: None,
            kidnap: None,
            origin_error: None,
            clutter: None,
            extrinsic_error: None,
            time_offset_error: None,
        }
    }
}

/// The rig's default extrinsic (`maploc_geom::Extrinsic::default()`, design.md's).
pub fn default_t_imu_cam() -> Pose {
    Extrinsic::default()
        .pose()
        .expect("the default extrinsic is a rotation")
}

impl SimConfig {
    /// The rig a localizer configured for this simulation uses: the configured extrinsic and
    /// the time offset that undoes the configured camera delay (both the true ones unless
    /// `extrinsic_error` / `time_offset_error` are set).
    pub fn rig(&self) -> Rig {
        Rig {
            t_imu_cam: Extrinsic::from_pose(&self.t_imu_cam),
            time_offset: -self.camera.time_offset_s,
        }
    }

    /// A small, fast configuration for tests: 160x120 depth, a 2 cm map, noise on.
    pub fn small(trajectory: TrajectoryKind, duration_s: f64) -> Self {
        SimConfig {
            trajectory,
            duration_s,
            camera: CameraConfig {
                width: 160,
                height: 120,
                ..CameraConfig::default()
            },
            ..SimConfig::default()
        }
    }

    /// The camera's true stamping delay, seconds: `camera.time_offset_s` plus any
    /// `time_offset_error`.
    pub fn true_camera_delay_s(&self) -> f64 {
        self.camera.time_offset_s + self.time_offset_error.as_ref().map_or(0.0, |e| e.seconds)
    }

    /// `T_map_world` of this configuration.
    pub fn t_map_world(&self) -> Pose {
        self.map_tilt
            .as_ref()
            .map_or_else(Pose::identity, MapTilt::t_map_world)
    }

    /// Checks every value the simulator relies on; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |field: &'static str, why: String| Err(SimError::Config { field, why });
        let c = &self.camera;
        let i = &self.imu;
        if !(self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 3600.0) {
            return bad(
                "duration_s",
                format!("{} s is not in (0, 3600]", self.duration_s),
            );
        }
        if c.width == 0 || c.height == 0 || c.width > 4096 || c.height > 4096 {
            return bad(
                "camera.width/height",
                format!("{}x{} is not within 1..4096", c.width, c.height),
            );
        }
        if !(c.rate_hz.is_finite() && c.rate_hz > 0.0 && c.rate_hz <= 1000.0) {
            return bad(
                "camera.rate_hz",
                format!("{} is not in (0, 1000]", c.rate_hz),
            );
        }
        let k = c.intrinsics();
        if ![k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) || k.fx <= 0.0 || k.fy <= 0.0 {
            return bad(
                "camera.intrinsics",
                format!("{k:?} needs finite values, fx, fy > 0"),
            );
        }
        if !(c.min_range_m > 0.0 && c.max_range_m > c.min_range_m && c.max_range_m.is_finite()) {
            return bad(
                "camera.min_range_m/max_range_m",
                format!(
                    "{}..{} is not a positive, increasing range",
                    c.min_range_m, c.max_range_m
                ),
            );
        }
        if !c.time_offset_s.is_finite() || c.time_offset_s.abs() > 1.0 {
            return bad(
                "camera.time_offset_s",
                format!("{} is not within +-1 s", c.time_offset_s),
            );
        }
        if !(c.first_frame_s.is_finite() && c.first_frame_s >= 0.0) {
            return bad(
                "camera.first_frame_s",
                format!("{} is not >= 0", c.first_frame_s),
            );
        }
        let n = &c.noise;
        let probs = [n.random_dropout, n.flying_probability];
        if probs.iter().any(|p| !(0.0..=1.0).contains(p)) {
            return bad("camera.noise", "probabilities must be within 0..1".into());
        }
        if !(n.focal_baseline_px_m > 0.0
            && n.sigma_coeff >= 0.0
            && n.disparity_step_px >= 0.0
            && n.depth_resolution_m >= 0.0
            && n.edge_jump_m > 0.0
            && n.grazing_start_deg < n.grazing_full_deg)
        {
            return bad(
                "camera.noise",
                "needs focal_baseline > 0, edge_jump > 0, non-negative sigma/steps and \
                 grazing_start < grazing_full"
                    .into(),
            );
        }
        if !(i.rate_hz.is_finite() && i.rate_hz >= 1.0 && i.rate_hz <= 10_000.0) {
            return bad("imu.rate_hz", format!("{} is not in [1, 10000]", i.rate_hz));
        }
        if i.mag_every == 0 {
            return bad("imu.mag_every", "must be at least 1".into());
        }
        if !(i.calibration_s.is_finite() && i.calibration_s >= 0.0 && i.calibration_s <= 600.0) {
            return bad(
                "imu.calibration_s",
                format!("{} is not in [0, 600]", i.calibration_s),
            );
        }
        let imu_sigmas = [
            i.noise.accel_white_mps2,
            i.noise.gyro_white_radps,
            i.noise.mag_white_gauss,
            i.noise.accel_turn_on_bias_mps2,
            i.noise.gyro_turn_on_bias_radps,
            i.noise.accel_bias_walk,
            i.noise.gyro_bias_walk,
        ];
        if imu_sigmas.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
            return bad("imu.noise", "sigmas must be finite and >= 0".into());
        }
        if !(i.gravity_mps2 > 0.0 && i.field_gauss >= 0.0) {
            return bad("imu.gravity_mps2/field_gauss", "must be positive".into());
        }
        let m = &self.map;
        let spacing_ok = m.spacing_m.is_finite() && m.spacing_m >= 0.002;
        if !spacing_ok && m.target_points.is_none() {
            return bad("map.spacing_m", format!("{} is below 2 mm", m.spacing_m));
        }
        if let Some(n) = m.target_points {
            if !(1000..=20_000_000).contains(&n) {
                return bad(
                    "map.target_points",
                    format!("{n} is not in 1000..=20000000"),
                );
            }
        }
        if let Some(g) = &m.ghosting {
            if !(0.0..=1.0).contains(&g.fraction) || g.copies > 8 {
                return bad(
                    "map.ghosting",
                    "fraction must be within 0..1, copies <= 8".into(),
                );
            }
        }
        if let Some(e) = &i.axis_errors {
            let ok = e.scale_min.is_finite()
                && e.scale_max.is_finite()
                && 0.0 <= e.scale_min
                && e.scale_min <= e.scale_max
                && e.scale_max <= 0.2;
            if !ok {
                return bad(
                    "imu.axis_errors.scale_min/scale_max",
                    format!(
                        "{}..{} is not an increasing range within 0..0.2 (fractions: 0.01 = 1 %)",
                        e.scale_min, e.scale_max
                    ),
                );
            }
            if !(e.misalignment_deg.is_finite() && (0.0..=10.0).contains(&e.misalignment_deg)) {
                return bad(
                    "imu.axis_errors.misalignment_deg",
                    format!("{} is not within 0..10 deg", e.misalignment_deg),
                );
            }
        }
        if let Some(r) = &m.misregistration {
            let ok = r.min_m.is_finite()
                && r.max_m.is_finite()
                && 0.0 <= r.min_m
                && r.min_m <= r.max_m
                && r.max_m <= 0.5;
            if !ok {
                return bad(
                    "map.misregistration.min_m/max_m",
                    format!(
                        "{}..{} m is not an increasing range within 0..0.5 m",
                        r.min_m, r.max_m
                    ),
                );
            }
            if !(0.0..=1.0).contains(&r.rigid_share) {
                return bad(
                    "map.misregistration.rigid_share",
                    format!("{} is not within 0..1", r.rigid_share),
                );
            }
            if !(r.wavelength_m.is_finite() && r.wavelength_m >= 0.5) {
                return bad(
                    "map.misregistration.wavelength_m",
                    format!(
                        "{} m is below 0.5 m (the warp is meant to be smooth)",
                        r.wavelength_m
                    ),
                );
            }
            if !(1..=16).contains(&r.terms) {
                return bad(
                    "map.misregistration.terms",
                    format!("{} is not within 1..=16", r.terms),
                );
            }
        }
        if let Some(cl) = &self.clutter {
            if !(cl.fraction.is_finite() && (0.0..=0.6).contains(&cl.fraction)) {
                return bad(
                    "clutter.fraction",
                    format!("{} is not within 0..0.6", cl.fraction),
                );
            }
            if cl.max_objects > 200 {
                return bad(
                    "clutter.max_objects",
                    format!("{} is above 200", cl.max_objects),
                );
            }
            let sizes = [
                cl.min_size_m,
                cl.max_size_m,
                cl.min_height_m,
                cl.max_height_m,
            ];
            let ok = sizes.iter().all(|v| v.is_finite())
                && 0.05 <= cl.min_size_m
                && cl.min_size_m <= cl.max_size_m
                && cl.max_size_m <= 2.0
                && 0.05 <= cl.min_height_m
                && cl.min_height_m <= cl.max_height_m
                && cl.max_height_m <= 3.0;
            if !ok {
                return bad(
                    "clutter.min/max_size_m/height_m",
                    "needs 0.05 <= min_size_m <= max_size_m <= 2 and \
                     0.05 <= min_height_m <= max_height_m <= 3 (metres)"
                        .into(),
                );
            }
        }
        if let Some(e) = &self.extrinsic_error {
            let ok = e.translation_m.is_finite()
                && (0.0..=0.2).contains(&e.translation_m)
                && e.rotation_deg.is_finite()
                && (0.0..=20.0).contains(&e.rotation_deg);
            if !ok {
                return bad(
                    "extrinsic_error",
                    format!(
                        "{} m / {} deg is not within 0..0.2 m / 0..20 deg",
                        e.translation_m, e.rotation_deg
                    ),
                );
            }
        }
        if let Some(e) = &self.time_offset_error {
            let total = self.true_camera_delay_s();
            if !(e.seconds.is_finite() && e.seconds.abs() <= 0.2 && total.abs() <= 1.0) {
                return bad(
                    "time_offset_error.seconds",
                    format!(
                        "{} s is not within +-0.2 s (with camera.time_offset_s, within +-1 s)",
                        e.seconds
                    ),
                );
            }
        }
        if let Some(kd) = &self.kidnap {
            if !(kd.t_s > 0.0 && kd.t_s < self.duration_s) {
                return bad(
                    "kidnap.t_s",
                    format!(
                        "{} s is not inside the sequence (0, {})",
                        kd.t_s, self.duration_s
                    ),
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_every_bad_value_names_its_field() {
        assert_eq!(SimConfig::default().validate(), Ok(()));
        type Edit = fn(&mut SimConfig);
        let cases: [(&str, Edit); 31] = [
            ("duration_s", |c| c.duration_s = f64::NAN),
            ("camera.width/height", |c| c.camera.height = 5000),
            ("camera.rate_hz", |c| c.camera.rate_hz = 0.0),
            ("camera.intrinsics", |c| {
                c.camera.intrinsics = Some(Intrinsics {
                    fx: -1.0,
                    fy: 1.0,
                    cx: 0.0,
                    cy: 0.0,
                })
            }),
            ("camera.min_range_m/max_range_m", |c| {
                c.camera.max_range_m = 0.5
            }),
            ("camera.time_offset_s", |c| c.camera.time_offset_s = 2.0),
            ("camera.first_frame_s", |c| c.camera.first_frame_s = -0.1),
            ("camera.noise", |c| c.camera.noise.flying_probability = 1.5),
            ("camera.noise", |c| c.camera.noise.grazing_full_deg = 10.0),
            ("imu.rate_hz", |c| c.imu.rate_hz = 0.5),
            ("imu.mag_every", |c| c.imu.mag_every = 0),
            ("imu.calibration_s", |c| c.imu.calibration_s = -1.0),
            ("imu.noise", |c| c.imu.noise.gyro_bias_walk = -1e-5),
            ("imu.gravity_mps2/field_gauss", |c| c.imu.gravity_mps2 = 0.0),
            ("map.spacing_m", |c| c.map.spacing_m = 0.001),
            ("map.target_points", |c| c.map.target_points = Some(10)),
            ("map.ghosting", |c| {
                c.map.ghosting = Some(Ghosting {
                    fraction: 2.0,
                    ..Ghosting::default()
                })
            }),
            ("imu.axis_errors.scale_min/scale_max", |c| {
                c.imu.axis_errors = Some(ImuAxisErrors {
                    scale_min: 0.03,
                    ..ImuAxisErrors::default()
                })
            }),
            ("imu.axis_errors.scale_min/scale_max", |c| {
                c.imu.axis_errors = Some(ImuAxisErrors {
                    scale_min: -0.01,
                    ..ImuAxisErrors::default()
                })
            }),
            ("imu.axis_errors.misalignment_deg", |c| {
                c.imu.axis_errors = Some(ImuAxisErrors {
                    misalignment_deg: f64::NAN,
                    ..ImuAxisErrors::default()
                })
            }),
            ("map.misregistration.min_m/max_m", |c| {
                c.map.misregistration = Some(Misregistration {
                    min_m: 0.05,
                    ..Misregistration::default()
                })
            }),
            ("map.misregistration.rigid_share", |c| {
                c.map.misregistration = Some(Misregistration {
                    rigid_share: 1.5,
                    ..Misregistration::default()
                })
            }),
            ("map.misregistration.wavelength_m", |c| {
                c.map.misregistration = Some(Misregistration {
                    wavelength_m: 0.1,
                    ..Misregistration::default()
                })
            }),
            ("map.misregistration.terms", |c| {
                c.map.misregistration = Some(Misregistration {
                    terms: 0,
                    ..Misregistration::default()
                })
            }),
            ("clutter.fraction", |c| {
                c.clutter = Some(Clutter {
                    fraction: 0.9,
                    ..Clutter::default()
                })
            }),
            ("clutter.max_objects", |c| {
                c.clutter = Some(Clutter {
                    max_objects: 1000,
                    ..Clutter::default()
                })
            }),
            ("clutter.min/max_size_m/height_m", |c| {
                c.clutter = Some(Clutter {
                    min_height_m: 2.5,
                    ..Clutter::default()
                })
            }),
            ("extrinsic_error", |c| {
                c.extrinsic_error = Some(ExtrinsicError {
                    translation_m: -0.01,
                    ..ExtrinsicError::default()
                })
            }),
            ("time_offset_error.seconds", |c| {
                c.time_offset_error = Some(TimeOffsetError { seconds: 0.5 })
            }),
            ("kidnap.t_s", |c| {
                c.kidnap = Some(Kidnap {
                    t_s: 0.0,
                    ..Kidnap::default()
                })
            }),
            ("kidnap.t_s", |c| {
                c.kidnap = Some(Kidnap {
                    t_s: 10.0,
                    ..Kidnap::default()
                })
            }),
        ];
        for (field, edit) in cases {
            let mut c = SimConfig::default();
            edit(&mut c);
            let e = c.validate().unwrap_err();
            assert!(
                matches!(&e, SimError::Config { field: f, .. } if *f == field),
                "expected {field}, got {e}"
            );
            assert!(e.to_string().contains(field), "{e}");
        }
    }

    #[test]
    fn config_round_trips_through_serde_and_rejects_unknown_keys() {
        let mut c = SimConfig {
            map_tilt: Some(MapTilt::default()),
            kidnap: Some(Kidnap::default()),
            clutter: Some(Clutter::default()),
            extrinsic_error: Some(ExtrinsicError::default()),
            time_offset_error: Some(TimeOffsetError::default()),
            ..SimConfig::default()
        };
        c.map.misregistration = Some(Misregistration::default());
        c.imu.axis_errors = Some(ImuAxisErrors::default());
        let json = serde_json::to_string(&c).unwrap();
        let back: SimConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, c);
        let e = serde_json::from_str::<SimConfig>(r#"{"sede": 3}"#).unwrap_err();
        assert!(e.to_string().contains("sede"), "{e}");
    }

    #[test]
    fn default_extrinsic_maps_optical_axes_to_body_axes() {
        let t = default_t_imu_cam();
        // Optical z (forward) -> body x, optical x (right) -> body -y, optical y (down) -> -z.
        let r = t.rotation;
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12);
        assert!((r * Vector3::y() + Vector3::z()).norm() < 1e-12);
        assert_eq!(t.translation.vector, Vector3::new(-0.06, 0.0, 0.0));
    }
}
