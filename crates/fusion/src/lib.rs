//! maploc-fusion: the localizer. Pure: no clocks, files, sockets or threads (time comes in
//! with the samples, and a run's stage timings through an injected clock).
//!
//! # The two halves
//! - [`localizer::Localizer`] holds both; the daemon splits it ([`Localizer::into_halves`]).
//! - The cloud half, [`cloud_side::CloudSide`], one frame: filter, CAM -> IMU, registration
//!   from the prediction or multi-start acquisition (through the [`registrar`] seams), the
//!   [`gate`] quality gates, the [`measurement`] covariance -> a [`Correction`].
//! - The IMU half, [`imu_side::ImuSide`]: set up from [`init`]; per sample the estimator (the
//!   ESKF of [`eskf`] with its history in [`delayed`], or the dead reckoning of [`thesis`]) and
//!   the [`tracking`] state machine; per correction the innovation gate ([`chi2`]) with the
//!   fix covariance of [`covariance_matching`], the correction at capture time ([`delayed`]),
//!   re-anchoring on a run of refused fixes that agree ([`reanchor`]), and the state machine
//!   again.
//! - [`driver`]: the order of events ([`driver::events`], shared with threaded runners) and the
//!   single-threaded runner that replay, demo and the tests use.
//!
//! Shared by both: [`types`] (what they exchange and publish), [`params`], [`error`].
//!
//! # The edge: the real engines
//! [`real_engines`] binds the seams to `maploc_cloud`'s filter chain and `maploc_register`'s
//! ICP and builds the localizer the binaries run. Nothing else here names an engine.
//!
//! Frames: poses are `t_map_imu`; pose covariances are 6x6 over the right perturbation
//! `T * exp([rot; trans])` (rotation first, translation in IMU axes).

// Shared by both halves.
pub mod error;
pub mod params;
pub mod types;

// The cloud half.
pub mod cloud_side;
pub mod fit_history;
pub mod gate;
pub mod measurement;
pub mod registrar;
pub mod track_gate;

// The IMU half.
pub mod chi2;
pub mod covariance_matching;
pub mod delayed;
pub mod eskf;
pub mod imu_side;
pub mod init;
pub mod model_error;
pub mod reanchor;
pub mod thesis;
pub mod tracking;

// Both halves, and the runner.
pub mod driver;
pub mod localizer;

// The edge: the real engines behind the seams.
pub mod real_engines;

pub use error::FusionError;
pub use imu_side::{FixStats, ImuSide};
pub use init::Init;
pub use localizer::Localizer;
pub use params::{LocalizerParams, Mode};
pub use registrar::{Effort, FrameFilter, Registrar, Registration};
pub use types::{
    Correction, FixOutcome, Measurement, PoseEstimate, RejectReason, TrackingState, Verdict,
};
