//! The thesis' sequence layout (thesis-digest §3), read and written exactly:
//!
//! ```text
//! <map_dir>/
//!   map.pcd
//!   sequence_<n>/
//!     clouds/cloud_<k>.pcd        organized frames in CAM, k = 1, 2, ... (ours: binary_compressed)
//!     clouds/cloud_<k>.png        or: the frame's raw 16-bit depth image (about 0.1 MB at VGA
//!                                 where the PCD takes 1-4 MB), projected on reading
//!     depth_camera.txt            the PNG frames' intrinsics and depth unit ([`camera`])
//!     clouds_data.txt             `cloud_<k>.pcd <t_ms>` (or `cloud_<k>.png <t_ms>`) per frame
//!     imus_data.txt               `imu_<k> <t_ms> qx qy qz qw wx wy wz ax ay az [mx my mz]`
//!     parameters.txt              `Cld_instances: <N>` / `Imu_instances: <M>`
//!     origin.txt                  t_map_imu at the start, 3x4 [R | t] row by row
//!     imu_calibration.txt         the rest recording, same lines as imus_data.txt
//!     imu_calibration_params.txt  `Imu_instances: <M>`
//!     groundtruth.txt             ours, optional: TUM `t_s tx ty tz qx qy qz qw`, t_map_imu
//!     phidget_trace.txt           ours, optional (`record --traces`): raw HID reports
//! ```
//!
//! Times are milliseconds on the sequence clock (zero = first sample of either sensor; the
//! thesis wrote integers, we write 3 decimals, i.e. µs) and map to [`maploc_geom::MonoTime`]
//! nanoseconds one to one; `groundtruth.txt` uses seconds on the same clock.
//!
//! Reading accepts the thesis' files (integer ms, 12 IMU columns, 12-number origin, cloud lines
//! without the space, `cloud_3.pcd1234`) and ours (decimal ms, 15 IMU columns with the magnetic
//! field in gauss or `nan`, origin as 12 or 16 numbers). `parameters.txt` counts are honoured:
//! the thesis recorder counts one entry fewer than it wrote (its last may be torn), so only the
//! counted lines are parsed; other disagreements become warnings. Without `parameters.txt` every
//! complete line is used. Every malformed line is a [`SequenceError`] naming file and line.

pub mod camera;
mod error;
mod read;
mod record;
mod write;

#[cfg(test)]
mod depth_tests;
#[cfg(test)]
mod record_tests;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use maploc_geom::PointCloud;

use crate::pcd::{read_pcd, write_pcd, Encoding, PcdError};

pub use camera::DepthCamera;
pub use error::{LineError, SequenceError};
pub use read::{
    parse_cloud_entry, parse_cloud_line, read_calibration, read_imu_file,
    read_imu_file_with_warnings, read_origin, read_sequence, read_sequence_with_warnings,
    CloudFormat, FrameEntry, SequenceIndex,
};
pub use record::{RecordedCounts, SequenceRecorder};
pub use write::{
    write_imu_file, write_imu_records, write_origin, write_sequence, SequenceCounts, SequenceWriter,
};

/// File names of the layout.
pub mod files {
    pub const MAP: &str = "map.pcd";
    pub const CLOUDS_DIR: &str = "clouds";
    pub const CLOUDS: &str = "clouds_data.txt";
    pub const IMUS: &str = "imus_data.txt";
    pub const PARAMETERS: &str = "parameters.txt";
    pub const ORIGIN: &str = "origin.txt";
    pub const CALIBRATION: &str = "imu_calibration.txt";
    pub const CALIBRATION_PARAMS: &str = "imu_calibration_params.txt";
    pub const GROUND_TRUTH: &str = "groundtruth.txt";
    pub const DEPTH_CAMERA: &str = "depth_camera.txt";
    /// Ours, optional: the raw PhidgetSpatial HID traffic (maploc-devices' trace format).
    pub const PHIDGET_TRACE: &str = "phidget_trace.txt";
}

/// `<map_dir>/sequence_<n>`.
pub fn sequence_dir(map_dir: impl AsRef<Path>, n: u32) -> PathBuf {
    map_dir.as_ref().join(format!("sequence_{n}"))
}

/// `<map_dir>/map.pcd`.
pub fn map_path(map_dir: impl AsRef<Path>) -> PathBuf {
    map_dir.as_ref().join(files::MAP)
}

/// Reads `<map_dir>/map.pcd` (MAP frame).
pub fn read_map(map_dir: impl AsRef<Path>) -> Result<PointCloud, PcdError> {
    read_pcd(map_path(map_dir))
}

/// Writes `<map_dir>/map.pcd`, creating the map directory.
pub fn write_map(
    map_dir: impl AsRef<Path>,
    map: &PointCloud,
    encoding: Encoding,
) -> Result<(), SequenceError> {
    let dir = map_dir.as_ref();
    std::fs::create_dir_all(dir).map_err(SequenceError::io(dir))?;
    let path = map_path(dir);
    write_pcd(&path, map, encoding).map_err(|e| SequenceError::Unwritable {
        path,
        what: e.to_string(),
    })
}
