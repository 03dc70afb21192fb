//! maploc-formats: file formats over Read/Write — PCD (PCL's point cloud files), the thesis
//! sequence layout, TUM trajectories.

pub mod pcd;
