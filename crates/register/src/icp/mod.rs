//! The ICP: [`Icp::align`] and the pieces it composes, each in its own file, in the order a
//! call runs them:
//! 1. [`Icp::align`] (here): checks the guess, draws the source sample and its normals, runs
//!    one attempt and hands it to the rescue;
//! 2. an attempt (`Icp::attempt`, here) runs the method's loop, then evaluates the end:
//!    - `point_to_point`: PCL's iteration, with the closed-form update of [`crate::svd`];
//!    - `point_to_plane`: Gauss-Newton iterations, each taking its stage (gate, kernel scale,
//!      factor, resolution) from `schedule`, its pairs from `correspondence`, their rows from
//!      `factor` into `normal_equations`, and solving those for a step;
//!    - both stop by `termination`;
//!    - `evaluate`: the diagnostics of the final pose and the inlier-ratio verdict;
//! 3. `rescue`: restarts of a doubtful run that slid away from its start ([`crate::Rescue`]).
//!
//! # Point-to-point (PCL-compatible)
//! Follows `pcl::IterativeClosestPoint` (PCL 1.13) with `TransformationEstimationSVD` and
//! `DefaultConvergenceCriteria`:
//! - the initial guess is applied first; each iteration pairs every source point with its exact
//!   nearest map point (k-d tree), keeps pairs with squared distance `<= max_correspondence_distance^2`,
//!   stops with too few pairs (PCL: fewer than 3), computes the SVD update from the moved points
//!   and **left**-multiplies it onto the estimate (PCL: `final = delta * final`);
//! - the stopping rules are checked after each update in PCL's order: iterations reached
//!   `max_iterations`; the update's rotation cosine `>= transformation_rotation_epsilon` (or
//!   `1 - transformation_epsilon`) and squared translation `<= transformation_epsilon`; the
//!   absolute (`mse_absolute_epsilon`) then relative (`euclidean_fitness_epsilon`) change of
//!   the mean squared pair distance measured *before* the update; each rule only fires after
//!   `max_iterations_similar_transforms` consecutive similar iterations.
//!
//! Deliberate differences from PCL: running out of iterations is [`crate::StopReason::MaxIterations`],
//! not "converged"; a degenerate SVD (collinear or coincident pairs) is an error instead of an
//! arbitrary rotation; NaN source points are skipped instead of being undefined behaviour; an
//! optional `max_correction` bound reports divergence; arithmetic is f64 (PCL: float for
//! `PointXYZ`); the result carries diagnostics PCL does not compute.
//!
//! # Point-to-plane (default)
//! Gauss-Newton on SE(3) with right perturbation `T <- T exp([phi; rho])` (rotation first, the
//! Jacobian of [`crate::diagnostics::plane_jacobian`]), iteratively reweighted by the robust
//! kernel, with a coarse-to-fine correspondence gate ([`crate::Schedule`]) and the kernel scale
//! tied to the gate. Correspondences come from the map's dense nearest-point grid refined by a
//! descent on the neighbour graph ([`MapIndex::nearest_fast`]) or the k-d tree, and only from
//! map points with a good normal (the grid cell's candidate alone is off by up to a cell
//! along the surface). The source is subsampled to `max_source_points` evenly strided points
//! per iteration. Convergence is declared only at the final gate.
//!
//! Visibility: the source's viewpoint is its sensor; a map point whose normal is oriented
//! ([`MapIndex::is_oriented`]: a face of a thin structure) and turned away from the sensor is
//! never a point-to-plane correspondence, in the iterations or the diagnostics: the nearest
//! point of the structure's visible face replaces it ([`MapIndex::visible`]). Without this a
//! frame a board's thickness off matches the hidden face as well as the visible one. In the
//! sampled (coarse) iterations a pair also needs the source normal and the map normal within
//! `max_normal_angle_deg`. The optional coarse point-to-point residuals
//! (`point_to_point_above_m`) pair with the nearest map point as it is.

mod correspondence;
mod evaluate;
mod factor;
mod normal_equations;
mod point_to_plane;
mod point_to_point;
mod rescue;
mod residual_spread;
mod rigid;
mod schedule;
mod termination;

pub use evaluate::fitness_score;

use maploc_geom::cloud::is_finite;
use maploc_geom::{PointCloud, Pose};

use crate::error::RegisterError;
use crate::map_index::MapIndex;
use crate::params::{IcpParams, Method, Search};
use crate::result::RegistrationResult;
use crate::source_normals::SourceNormals;
use correspondence::WarmLinks;

/// Reusable ICP state: parameters (validated once) and the per-call buffers.
pub struct Icp {
    params: IcpParams,
    sample: Vec<[f32; 3]>,
    /// The correspondence search's memory between full-resolution iterations.
    links: WarmLinks,
    /// Normals of the sample for normal-compatible coarse correspondences.
    source_normals: SourceNormals,
}

/// The sensor's origin in the source's axes (the cloud's viewpoint, e.g. `t_imu_cam`).
fn sensor_of(source: &PointCloud) -> [f32; 3] {
    source.viewpoint.translation.vector.into()
}

/// Source points whose per-point buffers (links, normals) are reserved up front (a VGA frame
/// voxelized at 2-5 cm has 8-30k); a larger frame grows them once.
const FRAME_POINTS_RESERVED: usize = 32_768;

impl Icp {
    /// Validates `params` and reserves the buffers.
    pub fn new(params: IcpParams) -> Result<Icp, RegisterError> {
        params.validate()?;
        Ok(Icp {
            params,
            sample: Vec::with_capacity(if params.max_source_points > 0 {
                params.max_source_points
            } else {
                0
            }),
            links: WarmLinks::with_capacity(
                if params.method == Method::PointToPlane && params.search == Search::VoxelLookup {
                    FRAME_POINTS_RESERVED
                } else {
                    0
                },
            ),
            source_normals: SourceNormals::with_capacity(
                if params.method == Method::PointToPlane {
                    FRAME_POINTS_RESERVED
                } else {
                    0
                },
                params.max_source_points,
            ),
        })
    }

    pub fn params(&self) -> &IcpParams {
        &self.params
    }

    /// Registers `source` (any frame; for the localizer already in IMU axes) against `map`,
    /// starting from `initial` (`t_map_source`, e.g. the predicted `t_map_imu`). NaN source
    /// points are skipped. Allocates nothing once the buffers have reached the frame's size (at
    /// the first call at the latest).
    pub fn align(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        initial: &Pose,
    ) -> Result<RegistrationResult, RegisterError> {
        let q = initial.rotation.coords;
        if !q.iter().all(|x| x.is_finite()) {
            return Err(RegisterError::NonFiniteInitialGuess { what: "rotation" });
        }
        if !initial.translation.vector.iter().all(|x| x.is_finite()) {
            return Err(RegisterError::NonFiniteInitialGuess {
                what: "translation",
            });
        }
        // Renormalise: a guess built from rounded numbers may be slightly off the unit sphere.
        let initial = Pose::from_parts(
            initial.translation,
            nalgebra::UnitQuaternion::new_normalize(initial.rotation.into_inner()),
        );
        if self.params.search == Search::VoxelLookup && map.grid.is_none() {
            return Err(RegisterError::InvalidParameter {
                name: "search",
                value: 0.0,
                why: "voxel_lookup needs a MapIndex built with a grid (MapIndexParams::grid)",
            });
        }
        let finite = self.fill_sample(source);
        if finite == 0 {
            return Err(RegisterError::EmptySource {
                total: source.len(),
            });
        }
        self.source_normals.normals.clear();
        if self.params.method == Method::PointToPlane && self.params.max_normal_angle_deg.is_some()
        {
            self.source_normals.compute(
                source
                    .points
                    .iter()
                    .filter(|p| is_finite(p))
                    .map(|p| p.coords.as_ref()),
                &self.sample,
                &sensor_of(source),
                self.params.source_normal_radius_m as f32,
            );
        }
        let first = self.attempt(map, source, finite, &initial)?;
        // Without the inlier-ratio verdict a partial overlap is expected, and the share of the
        // frame explained says nothing about the fit: no rescue either.
        match self
            .params
            .rescue
            .filter(|_| self.params.min_inlier_ratio > 0.0)
        {
            Some(r) => rescue::rescue(&r, &initial, first, |start| {
                self.attempt(map, source, finite, start)
            }),
            None => Ok(first),
        }
    }

    /// [`Self::align`] from a guess known to be within about `start_gate_m` of the truth (a
    /// tracking prediction's 3-sigma): the coarse-to-fine schedule starts there instead of at
    /// its configured `start_m` (never wider, never below the final gate). A wide first gate
    /// only widens the basin; from a good guess it lets points the map lacks (clutter, people)
    /// pair with surfaces far away and pull the fit into another minimum.
    pub fn align_near(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        initial: &Pose,
        start_gate_m: f64,
    ) -> Result<RegistrationResult, RegisterError> {
        let configured = self.params.schedule;
        if let Some(mut s) = configured {
            if start_gate_m.is_finite() && start_gate_m > 0.0 {
                s.start_m = s.start_m.min(start_gate_m.max(self.params.final_gate()));
                self.params.schedule = Some(s);
            }
        }
        let result = self.align(map, source, initial);
        self.params.schedule = configured;
        result
    }

    /// One run from `initial` and the diagnostics of where it ended.
    fn attempt(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        finite: usize,
        initial: &Pose,
    ) -> Result<RegistrationResult, RegisterError> {
        // A run starts its correspondence search cold.
        self.links.start_run();
        let (transform, iterations, stop) = match self.params.method {
            Method::PointToPoint => self.run_point_to_point(map, initial)?,
            Method::PointToPlane => self.run_point_to_plane(map, source, initial),
        };
        Ok(self.evaluate(map, source, finite, transform, iterations, stop))
    }

    /// Evenly strided finite points, at most `max_source_points` (0 = all). Returns the
    /// number of finite points in `source`.
    fn fill_sample(&mut self, source: &PointCloud) -> usize {
        let finite = source.points.iter().filter(|p| is_finite(p)).count();
        self.sample.clear();
        let max = self.params.max_source_points;
        let stride = if max == 0 || finite <= max {
            1
        } else {
            finite.div_ceil(max)
        };
        for (k, p) in source.points.iter().filter(|p| is_finite(p)).enumerate() {
            if k % stride == 0 {
                self.sample.push([p.x, p.y, p.z]);
            }
        }
        finite
    }
}
