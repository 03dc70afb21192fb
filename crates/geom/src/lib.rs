//! Boundary types shared by every maploc crate: host time, poses with their perturbation
//! convention, the rig (camera extrinsic, time offset, gravity), IMU samples, depth frames,
//! point clouds and recorded sequences.
//!
//! Frame conventions (design.md, "Frames and conventions"):
//! - **MAP**: the prior map's frame; *not* assumed level.
//! - **IMU** (body): x forward, y left, z up (after the configured mounting rotation).
//! - **CAM** (optical): x right, y down, z forward, always.
//! - **FIX**: the orientation filter's world frame, ENU.
//!
//! Poses are `T_parent_child` (maps child coordinates into the parent) and are named
//! `t_map_imu`, `t_imu_cam`, ... in code. Small pose errors and covariances are 6-vectors,
//! **rotation first, then translation**, applied on the right: `T * exp(delta)` (see [`pose`]).

pub mod cloud;
pub mod depth;
pub mod imu;
pub mod pose;
pub mod rig;
pub mod sequence;
pub mod time;

pub use cloud::{Point, PointCloud};
pub use depth::{DepthFrame, Intrinsics};
pub use imu::{ImuRecord, ImuSample};
pub use pose::{Covariance6, Pose, PoseWithCovariance, StampedPose, Vector6};
pub use rig::{Extrinsic, ExtrinsicError, Rig, STANDARD_GRAVITY};
pub use sequence::{CloudFrame, Sequence};
pub use time::MonoTime;
