//! maploc-imu: our own Madgwick AHRS (ROS `imu_filter_madgwick` semantics, ENU) and the IMU
//! calibration math of the thesis. Pure: no I/O, threads or clocks.

pub mod calibration;
pub mod madgwick;

pub use calibration::{
    rest_calibration, six_position_offsets, CalibrationError, ImuCalibration, MovingAverage,
    RestCalibration, SixPosition,
};
pub use madgwick::{Madgwick, MadgwickParams};
