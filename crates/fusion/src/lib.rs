//! maploc-fusion: the localizer (pure: no clocks, files or threads).
//!
//! - [`imu_side::ImuSide`]: IMU-rate propagation (thesis dead reckoning or ESKF), delayed-fix
//!   correction, gating and the TRACKING / DEGRADED / LOST state machine.
//! - [`cloud_side::CloudSide`]: frame filtering, CAM -> IMU, registration from the prediction
//!   or multi-start acquisition, quality gates.
//! - [`localizer::Localizer`]: both halves as one object; [`driver`] runs a sequence through
//!   it offline the way the daemon would live.
//!
//! Frames: poses are `t_map_imu`; pose covariances are 6x6 over the right perturbation
//! `T * exp([rot; trans])` (rotation first, translation in IMU axes).

pub mod chi2;
pub mod cloud_side;
pub mod covariance_matching;
pub mod delayed;
pub mod driver;
pub mod error;
pub mod eskf;
pub mod gate;
pub mod imu_side;
pub mod init;
pub mod localizer;
pub mod measurement;
pub mod params;
pub mod registrar;
pub mod thesis;
pub mod tracking;
pub mod types;

pub use error::FusionError;
pub use imu_side::{FixStats, ImuSide};
pub use init::Init;
pub use localizer::Localizer;
pub use params::{LocalizerParams, Mode};
pub use registrar::{Effort, FrameFilter, Registrar, Registration};
pub use types::{
    Correction, FixOutcome, Measurement, PoseEstimate, RejectReason, TrackingState, Verdict,
};
pub mod engine;
