//! maploc-register: ICP registration of a depth frame against the prior map, with
//! diagnostics. Pure: no I/O, threads or clocks.
//!
//! - [`MapIndex`]: the map, indexed once (kiddo k-d tree, PCA normals with degenerate
//!   neighbourhoods flagged, and a dense nearest-point grid for O(1) correspondences).
//! - [`Icp`]: point-to-point with PCL's parameters and semantics
//!   ([`IcpParams::pcl_point_to_point`]) and robust point-to-plane Gauss-Newton (the default);
//!   see [`icp`] for what follows PCL and what deliberately does not, and for the pieces one
//!   registration runs through.
//! - [`RegistrationResult`]: transform `t_map_source`, stop reason, fitness, inlier ratio and
//!   RMSE, information, covariance and degeneracy of the right perturbation
//!   `T * exp([phi; rho])` (rotation first, then translation, in the source's axes).
//!
//! Units: metres and radians; map and source points are f32 like [`maploc_geom::PointCloud`].
//!
//! # How the point-to-plane default stays fast
//! `benches/register.rs` times it on a voxelized VGA frame against a room-sized map (and
//! checks its accuracy there).
//! - **Correspondences in O(1)**: [`NearestGrid`] stores, per cell of the padded map box, the
//!   map point nearest the cell centre (an exact Euclidean distance transform, built once); a
//!   query takes the best of the 8 cells around it and then descends greedily on the map's
//!   nearest-neighbour graph, which makes it the exact nearest neighbour on connected surfaces
//!   in practice (thin shelf boards defeat a grid alone, and the single cell's candidate,
//!   up to a cell off along the surface, biases the optimum). Once the steps are small, each
//!   point's descent starts from its previous map point instead. The k-d tree remains for
//!   point-to-point (PCL semantics) and as [`Search::KdTree`].
//! - **Sampling**: coarse iterations use `max_source_points` evenly strided points; iterations
//!   at the final gate use every point (the sample's noise would bias the result).
//! - **Few iterations**: a coarse-to-fine gate ([`Schedule`]) with the Geman-McClure scale
//!   tied to it, early termination on a small update (`transformation_epsilon`,
//!   `transformation_rotation_epsilon`), a trust region on each step, and a degeneracy-aware
//!   update (directions weaker than `1 / update_condition_max` of the strongest are not moved).
//! - **Weights**: residuals are down-weighted as `1 / (1 + (range / range_weight_m)^4)`, the
//!   variance growth of structured-light depth noise.
//! - **Visibility and normals**: map faces of thin structures (boards, table tops, panels whose
//!   other face is also mapped) get normals oriented to their free side, and a frame point never
//!   matches a face turned away from the sensor (the cloud's viewpoint) but the nearest point of
//!   the face it sees ([`MapIndex::visible`]); in the coarse iterations a pair also needs
//!   compatible normals (`max_normal_angle_deg`; source normals from a hash grid of the frame);
//!   the gate shrinks only once an update has settled.
//!
//! # Restarts
//! Two restart mechanisms, one purpose each, never nested:
//! - **The ICP's rescue** ([`Rescue`], `IcpParams::rescue`, on by default) mends a *trusted
//!   guess that slid into a neighbouring minimum*. Inside one [`Icp::align`]: a run that moved
//!   away from its start (half the restart offsets or more) and settled doubtfully (a poor fit,
//!   or converged keeping less than `confirm_below` of the frame) is restarted from 12 small
//!   offsets around the same guess, and the best well-settled result is kept; an unconfirmed
//!   one is reported [`StopReason::PoorFit`]. Good fits, and runs that stayed near their start
//!   (a map that misses part of the view), pay nothing. The localizer uses it while tracking:
//!   its `Effort::Full` engine (maploc-fusion `IcpRegistrar`) runs the configured `[icp]`
//!   parameters as they are.
//! - **The localizer's acquisition grid** (maploc-fusion `CloudSide::acquire`,
//!   `[localizer.reacquire]`) searches around an *untrusted guess*: lost, or the prediction's
//!   position or rotation sigma above its trigger. Coarse registrations from a grid of yaws
//!   about gravity and translations normal to it around the prediction (nearest offsets first,
//!   walked over successive frames) are ranked, the best few refined, and the result passes
//!   stricter gates. The grid is the restart layer there (its default offsets are coarser than
//!   the rescue's), so its coarse and refine engines run with `rescue: None`
//!   (`IcpRegistrar::new`): nested, the rescue would turn each start into up to 13 runs.
//!
//! Thesis mode has neither: its PCL point-to-point runs without the rescue
//! ([`IcpParams::pcl_point_to_point`]), and acquisition is part of the ESKF mode only.
//!
//! # Known limits
//! Local registration. On the simulator's furnished room (shelves of thin boards, little floor
//! in view), `tests/sim_property.rs` registers 100 fixed edge-filtered noisy VGA frames from up
//! to 10 cm / 5 deg and 100 from up to 20 cm / 10 deg: 97 and 96 reach 5 mm / 0.2 deg, and no
//! wrong pose is reported as converged (the test prints its misses and holds these figures to
//! one case of slack). The misses are noisy frames whose optimum lies about 9 mm off and minima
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
