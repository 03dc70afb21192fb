//! A recorded or simulated sequence, in memory: what the thesis layout holds on disk
//! (`sequence_<n>/`), with times on the sequence's own clock (zero = first sample of either
//! sensor). The file format lives in `maploc-formats`; the simulator builds these directly.

use crate::cloud::PointCloud;
use crate::imu::ImuRecord;
use crate::pose::{Pose, StampedPose};
use crate::time::MonoTime;

/// One camera frame: an organized cloud in the CAM optical frame, stamped at capture.
#[derive(Clone, Debug, PartialEq)]
pub struct CloudFrame {
    pub t: MonoTime,
    pub cloud: PointCloud,
}

/// A sequence: camera frames, IMU records, the initial pose and the rest recording.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sequence {
    /// Camera frames in time order (`clouds_data.txt` + `clouds/cloud_<k>.pcd`).
    pub frames: Vec<CloudFrame>,
    /// IMU records in time order (`imus_data.txt`).
    pub imu: Vec<ImuRecord>,
    /// `t_map_imu` at the start (`origin.txt`).
    pub origin: Pose,
    /// IMU records at rest before the sequence (`imu_calibration.txt`).
    pub calibration: Vec<ImuRecord>,
    /// Ground truth `t_map_imu` (`groundtruth.txt`, TUM), empty when unknown.
    pub ground_truth: Vec<StampedPose>,
}
