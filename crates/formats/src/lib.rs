//! maploc-formats: file formats over Read/Write — PCD (PCL's point cloud files), 16-bit depth
//! PNGs, the thesis sequence layout (and its crash-safe recorder over [`storage`]), TUM
//! trajectories, public RGB-D dataset layouts.

pub mod broad_csv;
pub mod dataset;
pub mod depth_png;
pub mod imu_text;
pub mod pcd;
pub mod sequence;
pub mod storage;
pub mod tum;
