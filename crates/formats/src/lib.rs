//! maploc-formats: file formats over Read/Write — PCD (PCL's point cloud files), the thesis
//! sequence layout, TUM trajectories.

pub mod broad_csv;
pub mod imu_text;
pub mod pcd;
pub mod sequence;
pub mod tum;
