//! maploc-register: ICP registration of a depth frame against the prior map, with
//! diagnostics. Pure: no I/O, threads or clocks.
//!
//! - [`MapIndex`]: the map, indexed once (kiddo k-d tree, PCA normals with degenerate
//!   neighbourhoods flagged, and a dense nearest-point grid for O(1) correspondences).
//! - [`Icp`]: point-to-point with PCL's parameters and semantics
//!   ([`IcpParams::pcl_point_to_point`]) and robust point-to-plane Gauss-Newton (the default);
//!   see [`icp`] for what follows PCL and what deliberately does not.
//! - [`RegistrationResult`]: transform `t_map_source`, stop reason, fitness, inlier ratio and
//!   RMSE, information, covariance and degeneracy of the right perturbation
//!   `T * exp([phi; rho])` (rotation first, then translation, in the source's axes).
//!
//! Units: metres and radians; map and source points are f32 like [`maploc_geom::PointCloud`].

// Negated comparisons such as `!(x > 0.0)` are deliberate throughout: they also reject NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod diagnostics;
pub mod error;
pub mod grid;
pub mod icp;
pub mod kernel;
pub mod map_index;
pub mod normals;
pub mod params;
pub mod result;
pub mod svd;

pub use error::RegisterError;
pub use grid::{GridParams, NearestGrid};
pub use icp::{fitness_score, Icp};
pub use map_index::{MapIndex, MapIndexParams, NormalStats};
pub use params::{
    CovarianceParams, IcpParams, MaxCorrection, Method, RobustKernel, Schedule, Search,
};
pub use result::{Degeneracy, RegistrationResult, StopReason};
