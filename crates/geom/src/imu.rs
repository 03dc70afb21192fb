//! IMU samples, in the body (IMU) frame after the mounting rotation.

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::time::MonoTime;

/// One IMU sample in the body frame (x forward, y left, z up).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    /// Host monotonic time of the sample.
    pub t: MonoTime,
    /// Specific force, m/s^2, as ROS `imu/data_raw`: at rest and level, z reads about +9.81.
    pub accel: Vector3<f64>,
    /// Angular rate, rad/s, right-handed.
    pub gyro: Vector3<f64>,
    /// Magnetic field, gauss; `None` when the sample had no (valid) magnetometer reading.
    pub mag: Option<Vector3<f64>>,
}

/// A sample as a sequence file stores it: with the orientation filter's output.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImuRecord {
    pub sample: ImuSample,
    /// `FIX_R_IMU`: the orientation filter's attitude of the body in its ENU world frame.
    pub orientation: UnitQuaternion<f64>,
}
