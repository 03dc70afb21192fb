//! Registration parameters (serde, so a config section can embed them).
//!
//! The convergence thresholds keep PCL's meaning for both methods, so a user migrating from
//! `pcl::IterativeClosestPoint` can reuse the numbers:
//! - `transformation_epsilon` bounds the **squared** translation of one iteration's update (m^2);
//! - `transformation_rotation_epsilon` bounds the **cosine** of its rotation angle (0 = use
//!   `1 - transformation_epsilon`, as PCL does);
//! - `euclidean_fitness_epsilon` bounds the **relative** change of the mean squared
//!   correspondence distance between iterations (PCL's `DefaultConvergenceCriteria` relative MSE).

use serde::{Deserialize, Serialize};

use crate::error::RegisterError;

/// Which error is minimised.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// PCL's point-to-point ICP with the SVD (Kabsch/Umeyama) update.
    PointToPoint,
    /// Gauss-Newton on SE(3) of the point-to-plane distance to the map's normals.
    PointToPlane,
}

/// How a source point finds its map point.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Search {
    /// Exact nearest neighbour in the k-d tree (kiddo), as PCL.
    KdTree,
    /// The map's precomputed dense grid of nearest map points (the best of the 8 surrounding
    /// cells' candidates), refined by greedy descent on the map's neighbour graph: O(1) per
    /// query and exact on connected surfaces in practice. See [`crate::MapIndex::nearest_fast`].
    VoxelLookup,
}

/// Robust kernel applied to point-to-plane residuals (ignored by point-to-point, which as in
/// PCL weights every correspondence inside the distance limit equally).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobustKernel {
    /// Plain least squares.
    L2,
    /// Quadratic inside the scale, linear outside.
    Huber,
    /// Redescending: weight `(s^2 / (s^2 + r^2))^2`.
    GemanMcClure,
    /// Redescending to zero at the scale: weight `(1 - (r/s)^2)^2` inside, 0 outside.
    Tukey,
}

/// Coarse-to-fine correspondence gate: the first iteration accepts pairs up to `start_m`;
/// once an update has settled (moved less than `settle_ratio` times the gate), the gate is
/// multiplied by `shrink`, until it reaches [`IcpParams::max_correspondence_distance`].
/// Convergence is only declared at the final gate.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Schedule {
    pub start_m: f64,
    pub shrink: f64,
    /// An update "moves" its translation plus 3 m times its rotation (a point 3 m away).
    /// Shrinking before the estimate has settled at a gate drops the correct pairs of a
    /// still-large error and locks in the wrong ones (on the simulator's room, a shelf
    /// board's spacing off). `f64::INFINITY` shrinks after every iteration.
    #[serde(default = "Schedule::default_settle_ratio")]
    pub settle_ratio: f64,
}

impl Schedule {
    fn default_settle_ratio() -> f64 {
        0.15
    }
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule {
            start_m: 1.0,
            shrink: 0.6,
            settle_ratio: Schedule::default_settle_ratio(),
        }
    }
}

/// Restarts from around the initial guess when a run slid away from its start (by half the
/// offsets below or more) and settled doubtfully: in a poor fit, or converged but keeping
/// less than `confirm_below` of the frame in the gate. The 12 starts: the guess moved by
/// `translation_m` along each source axis (both ways), then turned by `rotation_deg` about
/// each (both ways). Kept: among results that settle well (converged, at least
/// `confirm_below`), the smallest residual (a slip a few cm off keeps the frame in the gate
/// but fits its planes worse); failing that, converged before poor fit, then the larger
/// inlier ratio. A converged result that still keeps less than `confirm_below` is reported
/// PoorFit: far from its start, a fit needs the stronger evidence. A doubtful fit after
/// sliding is usually a neighbouring minimum (a shelf board a spacing off after a large
/// rotation error), and a start on the truth's side of it converges and explains more of the
/// frame. Runs that stay near their start (tracking, a map that misses part of the view) never
/// restart.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rescue {
    pub translation_m: f64,
    pub rotation_deg: f64,
    /// Just below the share of an edge-filtered frame that converged true poses keep in the
    /// gate on the simulator's room, above what the converged shelf aliases keep
    /// (`tests/sim_property.rs` checks that a restart never ends explaining less).
    pub confirm_below: f64,
}

impl Default for Rescue {
    fn default() -> Self {
        Rescue {
            translation_m: 0.1,
            rotation_deg: 5.0,
            confirm_below: 0.995,
        }
    }
}

/// How the covariance is derived from the information `J^T J`.
///
/// `covariance = inflation * sigma^2 * (J^T J)^-1 + diag(floor^2)` with `sigma^2` the residual
/// variance of the final inliers. Raw `(J^T J)^-1` ignores correlated errors between neighbouring
/// points and the map's own error, so it is far too confident: inflate it.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CovarianceParams {
    pub inflation: f64,
    /// Standard deviation added (in quadrature) to each rotation axis, rad.
    pub floor_rotation_rad: f64,
    /// Standard deviation added (in quadrature) to each translation axis, m.
    pub floor_translation_m: f64,
}

impl Default for CovarianceParams {
    fn default() -> Self {
        CovarianceParams {
            inflation: 10.0,
            floor_rotation_rad: 0.1f64.to_radians(),
            floor_translation_m: 0.002,
        }
    }
}

/// Bounds on the total correction from the initial guess; beyond them the result is
/// [`crate::StopReason::Diverged`] (PCL has no such check).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaxCorrection {
    pub translation_m: f64,
    pub rotation_rad: f64,
}

/// All ICP parameters. `Default` is the point-to-plane configuration tuned for depth frames
/// against a room-sized map; [`IcpParams::pcl_point_to_point`] reproduces PCL's defaults.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IcpParams {
    pub method: Method,
    pub search: Search,
    /// Iterations at most (PCL `setMaximumIterations`).
    pub max_iterations: u32,
    /// Squared translation of one update below which it counts as converged, m^2
    /// (PCL `setTransformationEpsilon`).
    pub transformation_epsilon: f64,
    /// Cosine of one update's rotation above which it counts as converged; 0 = derive
    /// `1 - transformation_epsilon` (PCL `setTransformationRotationEpsilon`).
    pub transformation_rotation_epsilon: f64,
    /// Relative change of the mean squared correspondence distance below which it counts as
    /// converged (PCL `setEuclideanFitnessEpsilon`; PCL's default -DBL_MAX disables it).
    pub euclidean_fitness_epsilon: f64,
    /// Absolute change of that mean below which it counts as converged (PCL's
    /// `DefaultConvergenceCriteria` absolute MSE, 1e-12, not settable through PCL's ICP).
    pub mse_absolute_epsilon: f64,
    /// How many consecutive "similar" iterations PCL's criteria wait for (PCL default 0).
    pub max_iterations_similar_transforms: u32,
    /// Final correspondence gate, m; `None` = unbounded (PCL's default).
    pub max_correspondence_distance: Option<f64>,
    /// Coarse-to-fine gate; `None` = the final gate from the first iteration (PCL).
    pub schedule: Option<Schedule>,
    /// While the gate is above this, point-to-plane iterations use point-to-point residuals
    /// (wider basin from large initial errors); `None` = plane residuals throughout.
    pub point_to_point_above_m: Option<f64>,
    /// Point-to-plane iterations at the final gate use every finite source point instead of
    /// the sample (accuracy: the sample's noise would otherwise bias the estimate).
    pub full_resolution_at_final_gate: bool,
    /// In the coarse (sampled) point-to-plane iterations, a pair counts only if the source
    /// point's normal (PCA over its source neighbours, turned towards the sensor) and the
    /// map point's normal differ by at most this angle: through a wide gate the nearest map
    /// point is often on another surface. `None` = no check (no source normals computed).
    pub max_normal_angle_deg: Option<f64>,
    /// Neighbourhood radius of the source normals, m (about twice the frame's voxel leaf).
    pub source_normal_radius_m: f64,
    pub kernel: RobustKernel,
    /// Back faces of thin structures (`MapIndex::visible`) are culled while the gate is above
    /// the final one, where a frame slid a board's thickness off would otherwise settle on
    /// the hidden face. At the final gate this says whether they still are. From the map
    /// alone a fused map's doubled surface (ghosting: two layers a few cm apart, both seen
    /// from the same side) looks like a thin board, and culling its "back" layer pins the
    /// frame onto the other one, a layer's spacing off the truth; the final gate starts
    /// near the truth, where the nearest surface is the right one.
    pub cull_back_faces_at_final_gate: bool,
    /// Point-to-plane weight `1 / (1 + (range / d0)^4)` with `d0` this value (m), the source
    /// origin taken as the sensor: depth noise grows as range^2. `None` = equal weights.
    pub range_weight_m: Option<f64>,
    /// Kernel scale = `max(kernel_min_scale_m, kernel_scale_ratio * current gate)`.
    pub kernel_scale_ratio: f64,
    pub kernel_min_scale_m: f64,
    /// At the final gate, the kernel scale comes from the fit itself: this many robust
    /// sigmas (1.4826 x the median |residual|) of the previous iteration's pairs, between
    /// `kernel_min_scale_m` and the gate-tied scale above. A fixed scale that suits one map's
    /// residuals is too wide on a clean map (a ghosted surface's second layer, centimetres
    /// off, still pulls) and too narrow on a noisy one. 0 = the gate-tied scale throughout.
    pub kernel_residual_sigmas: f64,
    /// Source points used per iteration (evenly strided over the finite points); 0 = all
    /// (PCL). The final diagnostics always use every finite point.
    pub max_source_points: usize,
    /// Fewer correspondences than this end the run with `TooFewCorrespondences` (PCL: 3).
    pub min_correspondences: usize,
    /// `None` = never report `Diverged` (PCL).
    pub max_correction: Option<MaxCorrection>,
    /// Convergence verdict: a converged run whose final inlier ratio (finite source points
    /// with a map point inside the final gate) is below this reports
    /// [`crate::StopReason::PoorFit`] instead. 0 = off (PCL). Lower it for maps that do not
    /// cover what the camera sees (moved furniture, a partial map).
    pub min_inlier_ratio: f64,
    /// Restarts after a doubtful fit far from the start ([`Rescue`]); never after a good fit
    /// or near the start, so tracking frames pay nothing. Only with the inlier-ratio verdict
    /// on (`min_inlier_ratio > 0`). `None` = off (PCL).
    pub rescue: Option<Rescue>,
    pub covariance: CovarianceParams,
    /// Information condition number above which the result is flagged degenerate.
    pub degeneracy_condition_max: f64,
    /// Point-to-plane updates skip eigen-directions of `J^T J` weaker than
    /// `largest eigenvalue / update_condition_max` (they stay at the guess).
    pub update_condition_max: f64,
}

impl Default for IcpParams {
    fn default() -> Self {
        IcpParams {
            method: Method::PointToPlane,
            search: Search::VoxelLookup,
            max_iterations: 30,
            // 0.3 mm and ~0.018 deg per update.
            transformation_epsilon: 1e-7,
            transformation_rotation_epsilon: 1.0 - 5e-8,
            euclidean_fitness_epsilon: 1e-5,
            mse_absolute_epsilon: 1e-12,
            max_iterations_similar_transforms: 0,
            max_correspondence_distance: Some(0.1),
            schedule: Some(Schedule::default()),
            point_to_point_above_m: None,
            full_resolution_at_final_gate: true,
            // Rotation errors of up to ~10 deg plus the frame's normal noise at 3 m.
            max_normal_angle_deg: Some(30.0),
            source_normal_radius_m: 0.1,
            kernel: RobustKernel::GemanMcClure,
            cull_back_faces_at_final_gate: false,
            range_weight_m: Some(2.5),
            kernel_scale_ratio: 0.25,
            // About the Xtion's depth step at 1.5 m: below it residuals are quantization.
            kernel_min_scale_m: 0.004,
            kernel_residual_sigmas: 3.0,
            max_source_points: 1500,
            min_correspondences: 30,
            max_correction: Some(MaxCorrection {
                translation_m: 1.0,
                rotation_rad: 30f64.to_radians(),
            }),
            // Between the share of a frame through the default [frame] chain that settled
            // true poses keep inside the final gate on the simulator's room and the share the
            // wrong minima that settle (shelf boards aliased a spacing off) keep; frames with
            // their flying pixels kept can fall below it at the true pose (reported PoorFit).
            // tests/sim_property.rs asserts that no pose more than 5 cm off passes as converged.
            min_inlier_ratio: 0.98,
            rescue: Some(Rescue::default()),
            covariance: CovarianceParams::default(),
            degeneracy_condition_max: 1.0e3,
            update_condition_max: 1.0e4,
        }
    }
}

impl IcpParams {
    /// `pcl::IterativeClosestPoint` with its defaults: point-to-point, exact k-d tree
    /// correspondences from every source point, SVD update, 10 iterations, transformation
    /// epsilon 0, fitness epsilon disabled, unbounded correspondence distance, at least 3
    /// correspondences, no divergence check. Set `max_iterations` etc. as you would in PCL.
    pub fn pcl_point_to_point() -> Self {
        IcpParams {
            method: Method::PointToPoint,
            search: Search::KdTree,
            max_iterations: 10,
            transformation_epsilon: 0.0,
            transformation_rotation_epsilon: 0.0,
            euclidean_fitness_epsilon: f64::MIN,
            mse_absolute_epsilon: 1e-12,
            max_iterations_similar_transforms: 0,
            max_correspondence_distance: None,
            schedule: None,
            point_to_point_above_m: None,
            full_resolution_at_final_gate: false,
            max_normal_angle_deg: None,
            source_normal_radius_m: 0.1,
            kernel: RobustKernel::L2,
            cull_back_faces_at_final_gate: false,
            range_weight_m: None,
            kernel_scale_ratio: 1.0,
            kernel_min_scale_m: 0.0,
            kernel_residual_sigmas: 0.0,
            max_source_points: 0,
            min_correspondences: 3,
            max_correction: None,
            min_inlier_ratio: 0.0,
            rescue: None,
            covariance: CovarianceParams::default(),
            degeneracy_condition_max: 1.0e3,
            update_condition_max: 1.0e4,
        }
    }

    /// The rotation threshold actually used (cosine), as PCL derives it.
    pub fn rotation_cosine_threshold(&self) -> f64 {
        if self.transformation_rotation_epsilon > 0.0 {
            self.transformation_rotation_epsilon
        } else {
            1.0 - self.transformation_epsilon
        }
    }

    /// The final correspondence gate, m (infinite when unbounded).
    pub fn final_gate(&self) -> f64 {
        self.max_correspondence_distance.unwrap_or(f64::INFINITY)
    }

    /// Checks ranges once, so `align` cannot fail for configuration reasons later.
    pub fn validate(&self) -> Result<(), RegisterError> {
        let bad = |name, value, why| Err(RegisterError::InvalidParameter { name, value, why });
        if self.max_iterations == 0 {
            return bad("max_iterations", 0.0, "must be at least 1");
        }
        if let Some(d) = self.max_correspondence_distance {
            if !(d > 0.0) {
                return bad(
                    "max_correspondence_distance",
                    d,
                    "must be > 0 (or unset for unbounded)",
                );
            }
        }
        if let Some(s) = self.schedule {
            if !(s.start_m > 0.0 && s.start_m.is_finite()) {
                return bad(
                    "schedule.start_m",
                    s.start_m,
                    "must be a finite distance > 0",
                );
            }
            if !(s.shrink > 0.0 && s.shrink <= 1.0) {
                return bad("schedule.shrink", s.shrink, "must be in (0, 1]");
            }
            if !(s.settle_ratio > 0.0) {
                return bad(
                    "schedule.settle_ratio",
                    s.settle_ratio,
                    "must be > 0 (infinity = shrink every iteration)",
                );
            }
        }
        for (name, v) in [
            ("transformation_epsilon", self.transformation_epsilon),
            ("mse_absolute_epsilon", self.mse_absolute_epsilon),
            ("kernel_scale_ratio", self.kernel_scale_ratio),
            ("kernel_min_scale_m", self.kernel_min_scale_m),
            ("kernel_residual_sigmas", self.kernel_residual_sigmas),
            ("range_weight_m", self.range_weight_m.unwrap_or(1.0)),
            (
                "covariance.floor_rotation_rad",
                self.covariance.floor_rotation_rad,
            ),
            (
                "covariance.floor_translation_m",
                self.covariance.floor_translation_m,
            ),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(name, v, "must be finite and >= 0");
            }
        }
        if !(self.covariance.inflation > 0.0 && self.covariance.inflation.is_finite()) {
            return bad(
                "covariance.inflation",
                self.covariance.inflation,
                "must be finite and > 0",
            );
        }
        if self.euclidean_fitness_epsilon.is_nan() {
            return bad("euclidean_fitness_epsilon", f64::NAN, "must not be NaN");
        }
        if self.min_correspondences < 3 {
            return bad(
                "min_correspondences",
                self.min_correspondences as f64,
                "must be at least 3 (a rigid transform needs 3 points)",
            );
        }
        if self.method == Method::PointToPlane && self.min_correspondences < 6 {
            return bad(
                "min_correspondences",
                self.min_correspondences as f64,
                "point-to-plane needs at least 6 (one per degree of freedom)",
            );
        }
        if !(0.0..=1.0).contains(&self.min_inlier_ratio) {
            return bad(
                "min_inlier_ratio",
                self.min_inlier_ratio,
                "must be in [0, 1] (0 = no verdict)",
            );
        }
        if let Some(r) = self.rescue {
            if !(r.translation_m > 0.0 && r.translation_m.is_finite()) {
                return bad(
                    "rescue.translation_m",
                    r.translation_m,
                    "must be a finite distance > 0 (or no rescue)",
                );
            }
            if !(r.rotation_deg > 0.0 && r.rotation_deg <= 90.0) {
                return bad(
                    "rescue.rotation_deg",
                    r.rotation_deg,
                    "must be in (0, 90] (or no rescue)",
                );
            }
            if !(0.0..=1.0).contains(&r.confirm_below) {
                return bad(
                    "rescue.confirm_below",
                    r.confirm_below,
                    "must be in [0, 1] (0 = restart poor fits only)",
                );
            }
        }
        if let Some(a) = self.max_normal_angle_deg {
            if !(a > 0.0 && a <= 90.0) {
                return bad("max_normal_angle_deg", a, "must be in (0, 90] (or unset)");
            }
        }
        if !(self.source_normal_radius_m > 0.0 && self.source_normal_radius_m.is_finite()) {
            return bad(
                "source_normal_radius_m",
                self.source_normal_radius_m,
                "must be a finite distance > 0",
            );
        }
        if let Some(m) = self.max_correction {
            if !(m.translation_m > 0.0 && m.rotation_rad > 0.0) {
                return bad(
                    "max_correction",
                    m.translation_m.min(m.rotation_rad),
                    "bounds must be > 0",
                );
            }
        }
        if !(self.update_condition_max > 1.0) {
            return bad(
                "update_condition_max",
                self.update_condition_max,
                "must be > 1",
            );
        }
        if !(self.degeneracy_condition_max > 1.0) {
            return bad(
                "degeneracy_condition_max",
                self.degeneracy_condition_max,
                "must be > 1",
            );
        }
        Ok(())
    }
}
