//! What can go wrong setting the localizer up or registering a frame. Each message names the
//! setting or the input to fix.

use nalgebra::Vector3;

use maploc_cloud::filters::FilterError;
use maploc_imu::MovingAverage;
use maploc_register::RegisterError;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FusionError {
    #[error("unknown mode '{0}': expected 'thesis' or 'eskf'")]
    UnknownMode(String),
    #[error("camera.t_imu_cam: {0}")]
    Extrinsic(maploc_geom::ExtrinsicError),
    #[error(
        "localizer.thesis.filter_size = {0} must be in 1..={max}",
        max = MovingAverage::MAX_WINDOW
    )]
    FilterSize(usize),
    #[error("localizer.eskf.{name} = {value} must be positive")]
    NotPositive { name: &'static str, value: f64 },
    #[error("localizer.eskf.{name} = {value} must be zero or positive")]
    Negative { name: &'static str, value: f64 },
    #[error(
        "localizer.gate.reanchor_after = {reanchor_after} must be 0 (never) or 2..={max} and \
         below lost_after_rejections = {lost_after_rejections}",
        max = crate::reanchor::MAX_RUN
    )]
    ReanchorAfter {
        reanchor_after: u32,
        lost_after_rejections: u32,
    },
    #[error("localizer.eskf.history_len = {0} must be at least 8")]
    HistoryTooShort(usize),
    #[error("localizer.gate.innovation_probability = {0} must be 0.95, 0.99 or 0.999")]
    InnovationProbability(f64),
    #[error("localizer.eskf.gravity_map = {0:?} is not a gravity vector")]
    GravityMap(Vector3<f64>),
    #[error(
        "no rest recording (imu_calibration.txt) and no IMU samples: cannot find gravity in MAP; \
         set localizer.eskf.gravity_map"
    )]
    NoRestData,
    #[error(
        "rest recording mean specific force {0:.3} m/s^2 is not gravity: is the accelerometer in m/s^2?"
    )]
    RestNotGravity(f64),
    /// The registration engine's message (the seam does not know the engine's error type).
    #[error("{0}")]
    Registration(String),
    #[error("[frame]: {0}")]
    FrameChain(FilterError),
    #[error("map index: {0}")]
    MapIndex(RegisterError),
    #[error("[icp]: {0}")]
    Icp(RegisterError),
}
