//! maploc-cloud: point cloud filters with PCL 1.13 semantics, an image-space edge filter for
//! organized frames, and depth projection into the CAM optical frame. Pure: no I/O, threads or
//! clocks. The point types are `maploc_geom::cloud` (f32 XYZ, organized or not, NaN = no data).

pub mod filters;
pub mod projection;

pub use filters::{FilterChain, FilterChainParams, FilterReport};
pub use projection::{project_depth, transform_cloud, transform_into, DepthRange};
