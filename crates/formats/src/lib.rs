//! maploc-formats: file formats over Read/Write — PCD (PCL's point cloud files), 16-bit depth
//! PNGs, the thesis sequence layout, TUM trajectories.

pub mod broad_csv;
pub mod depth_png;
pub mod imu_text;
pub mod pcd;
pub mod sequence;
pub mod tum;
