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
//!
//! # How the point-to-plane default meets its budget (~8k-point frame, 100k-point map)
//! - **Correspondences in O(1)**: [`NearestGrid`] stores, per 3 cm cell of the padded map box,
//!   the map point nearest the cell centre (an exact Euclidean distance transform, built once);
//!   a query takes the best of the 8 cells around it and then descends greedily on the map's
//!   8-nearest-neighbour graph, which makes it the exact nearest neighbour for >99.9 % of
//!   queries on a real-sized room (thin shelf boards defeat a grid alone; the single cell's
//!   candidate biased the optimum by 5-10 mm on the simulator's room). Once the steps are
//!   small (0.1 deg / 5 mm), each point's descent starts from its previous map point instead.
//!   The k-d tree remains for point-to-point (PCL semantics) and as [`Search::KdTree`].
//! - **Sampling**: coarse iterations use `max_source_points` (1500) evenly strided points;
//!   iterations at the final gate use every point (the sample's noise would bias the result).
//! - **Few iterations**: a coarse-to-fine gate (1 m, x0.6 per iteration, down to 0.1 m) with the
//!   Geman-McClure scale tied to it, early termination on a 0.3 mm / 0.018 deg update, a trust
//!   region on each step, and a degeneracy-aware update (directions weaker than 1e-4 of the
//!   strongest are not moved).
//! - **Weights**: residuals are down-weighted as `1 / (1 + (range / 2.5 m)^4)`, the variance
//!   growth of structured-light depth noise.
//!
//! - **Visibility and normals**: map faces of thin structures (boards, table tops, panels whose
//!   other face is also mapped) get normals oriented to their free side, and a frame point never
//!   matches a face turned away from the sensor (the cloud's viewpoint) but the nearest point of
//!   the face it sees ([`MapIndex::visible`]); in the coarse
//!   iterations a pair also needs compatible normals (30 deg; source normals from a hash grid of
//!   the frame); the gate shrinks only once an update has settled.
//! - **Rescue**: a run that slid away from its start and settled doubtfully (a poor fit, or
//!   converged keeping less than 0.995 of the frame) is restarted from 12 starts around the
//!   guess, 10 cm along and 5 deg about each axis; the best well-settled result is kept, and
//!   an unconfirmed one is reported PoorFit ([`Rescue`]). Good fits, and runs that stayed
//!   near their start (tracking; a map that misses part of the view), pay nothing.
//!
//! # Known limits
//! Local registration: on the simulator's furnished room (shelves of 2 cm boards 0.42 m apart,
//! little floor in view), edge-filtered noisy VGA frames reach 5 mm / 0.2 deg in 97 % of cases
//! from up to 10 cm / 5 deg and 96 % from up to 20 cm / 10 deg (tests/sim_property.rs; 85 %
//! without the rescue), with no wrong pose reported as converged. On 2 x 300 further cases
//! drawn with other seeds: 97 % / 99 % and 95.7 % / 96.7 %, again none converged more than
//! 5 cm off (without the rescue 85 % / 89 % from the full range, and 3 + 3 converged on shelf
//! aliases 11-42 cm off). The misses are noisy frames whose optimum is ~9 mm off and minima
//! that no restart leaves, reported as [`StopReason::PoorFit`] or not converged. Gate the
//! results (inlier ratio, degeneracy, consistency with the prediction) before using them.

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
mod source_normals;
pub mod svd;

pub use error::RegisterError;
pub use grid::{GridParams, NearestGrid};
pub use icp::{fitness_score, Icp};
pub use map_index::{MapIndex, MapIndexParams, NormalStats};
pub use params::{
    CovarianceParams, IcpParams, MaxCorrection, Method, Rescue, RobustKernel, Schedule, Search,
};
pub use result::{Degeneracy, RegistrationResult, StopReason};
