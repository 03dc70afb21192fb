//! Trajectory evaluation: how far an estimated trajectory is from ground truth.
//!
//! Everything here is pure (no files, clocks or threads): trajectories come in as
//! [`StampedPose`](maploc_geom::StampedPose) slices — `t_map_imu`, the IMU body in MAP, on the
//! sequence clock — and reports go out as serde structs. The metrics are evo's
//! (`evo_ape tum`, `evo_rpe tum`), cross-checked against it on committed files
//! (`tests/fixtures/eval/README.md`):
//! - [`associate()`]: nearest-stamp association within a tolerance;
//! - [`ate()`]: absolute position and rotation error in MAP, no alignment by default, optionally
//!   after an SE(3) or Sim(3) Umeyama alignment ([`align_se3`], [`align_sim3`]);
//! - [`rpe_time`] / [`rpe_distance`]: relative pose error over a time or a travelled distance;
//! - [`evaluate`]: all of these for the `maploc eval` report, and [`plot`] for its SVG.
//!
//! Units: metres, seconds, degrees (rotation errors), unless a name says otherwise.

pub mod align;
pub mod associate;
pub mod ate;
pub mod error;
pub mod plot;
pub mod report;
pub mod rpe;
pub mod stats;

pub use align::{align_se3, align_sim3, umeyama, AlignMode, Alignment};
pub use associate::{associate, Match};
pub use ate::{ate, ate_residuals, AteOptions, AteReport, AteResidual, AteResiduals};
pub use error::{EvalError, Which};
pub use report::{evaluate, EvalOptions, EvalReport};
pub use rpe::{rpe_distance, rpe_time, DeltaUnit, PairsFrom, RpeOptions, RpeReport};
pub use stats::Stats;
