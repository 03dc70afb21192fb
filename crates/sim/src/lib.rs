//! maploc-sim: synthetic sequences with ground truth — a furnished room or a corridor, a
//! flight, Xtion-like depth frames and PhidgetSpatial-like IMU samples, in memory. Pure: no
//! I/O, threads or clocks; deterministic for a seed (ChaCha8, one stream per purpose, so e.g.
//! a different resolution does not change the scene or the IMU noise).
//!
//! # Frames
//! - **WORLD**: gravity aligned, ENU (x east, y north, z up), the floor at z = 0. Scenes and
//!   flights are built here; gravity is `(0, 0, -g)`; the field points north and down.
//! - **MAP**: the map's frame, `T_map_world` from [`SimConfig::map_tilt`] (identity when
//!   level). The map, ground truth and origin are in MAP.
//! - **IMU** body (x forward, y left, z up) and **CAM** optical (x right, y down, z forward),
//!   related by `t_imu_cam` (default design.md's).
//!
//! # Time
//! True time `tau` starts at the first IMU sample (tau = 0, the flight starts at rest). IMU
//! samples are at `tau = k / rate` and stamped `tau`. Frames are rendered at
//! `tau = first_frame_s + j / rate` and stamped `tau + camera.time_offset_s` (a late camera).
//! All stamps are then shifted so that the earliest sample of either sensor is zero
//! ([`SimOutput::clock_shift`]). Ground truth is at the IMU stamps. The calibration rest
//! recording is a separate recording on its own clock (zero at its first sample), taken in
//! the `imu.calibration_s` just before the flight at the start pose: its bias process
//! continues into the flight.
//!
//! # What real data has (each a switch, off by default)
//! Besides map noise and ghosting: a map misregistered against the truth by a smooth field
//! (`map.misregistration`, [`MisregistrationField`]), objects in the frames the map lacks
//! (`clutter`), IMU scale factors and axis misalignment (`imu.axis_errors`; the bias random
//! walk is `imu.noise`'s), an extrinsic that differs from the configured `t_imu_cam`
//! (`extrinsic_error`) and a camera delay that differs from the configured one
//! (`time_offset_error`). The map-consistent truth ([`SimOutput::map_consistent_truth`]) is
//! what a localizer can at best reach against a misregistered map; `origin.txt` is stated
//! in the map's terms (the map-consistent start).

pub mod clutter;
pub mod config;
pub mod imu;
pub mod jet;
pub mod misregistration;
pub mod pose_imu;
pub mod render;
pub mod scene;
pub mod surface;
pub mod trajectory;

mod simulate;

pub use config::{
    CameraConfig, Clutter, DepthNoise, ExtrinsicError, Ghosting, ImuAxisErrors, ImuConfig,
    ImuNoise, Kidnap, MapConfig, MapTilt, Misregistration, OriginError, SceneKind, SimConfig,
    TimeOffsetError, TrajectoryKind,
};
pub use imu::{AxisMatrices, TrueBias};
pub use misregistration::MisregistrationField;
pub use pose_imu::{imu_from_poses, PoseImu, PoseSpline};
pub use scene::Scene;
pub use simulate::{simulate, simulate_with_progress, KidnapJump, SimOutput};
pub use trajectory::{MotionState, Trajectory};

/// Why a configuration cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("simulator config `{field}`: {why}")]
    Config { field: &'static str, why: String },
    #[error("kidnap at {t_s} s: {why}")]
    Kidnap { t_s: f64, why: String },
}
