//! The registration result and its diagnostics.

use maploc_geom::{Covariance6, Pose, Vector6};
use nalgebra::Matrix6;
use serde::{Deserialize, Serialize};

/// Why the iteration stopped.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Converged: the last update was below the transformation (and rotation) epsilon.
    TransformationEpsilon,
    /// Converged: the mean squared correspondence distance stopped changing (relative or
    /// absolute epsilon).
    FitnessEpsilon,
    /// Ran out of iterations without meeting a convergence criterion. (PCL reports this as
    /// converged; we do not.)
    MaxIterations,
    /// Fewer correspondences than `min_correspondences` inside the gate; the transform is the
    /// last good estimate (the initial guess if it happened at once).
    TooFewCorrespondences,
    /// The correction left the `max_correction` bounds, or the update was not finite; the
    /// transform is the last estimate inside the bounds.
    Diverged,
    /// A convergence criterion was met, but the final pose explains too little of the frame:
    /// fewer than `min_inlier_ratio` of the finite source points have a map point inside the
    /// final gate. A neighbouring local minimum (a shelf board 0.42 m off, a wall pair seen
    /// from the wrong side) settles as quietly as the true pose, but leaves the parts of the
    /// frame that do not fit outside the gate. With the rescue on, also a converged run far
    /// from its start that kept less than `Rescue::confirm_below` and that no restart bettered.
    /// The transform is the settled estimate.
    PoorFit,
}

impl StopReason {
    /// True for the two convergence criteria.
    pub fn is_converged(self) -> bool {
        matches!(
            self,
            StopReason::TransformationEpsilon | StopReason::FitnessEpsilon
        )
    }

    pub fn as_str(self) -> &'static str {
        match self {
            StopReason::TransformationEpsilon => "transformation_epsilon",
            StopReason::FitnessEpsilon => "fitness_epsilon",
            StopReason::MaxIterations => "max_iterations",
            StopReason::TooFewCorrespondences => "too_few_correspondences",
            StopReason::Diverged => "diverged",
            StopReason::PoorFit => "poor_fit",
        }
    }
}

/// Eigen-analysis of the information matrix: how well the geometry pins each direction of
/// the right perturbation `[rotation (rad); translation (m)]` in the source (IMU) axes.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Degeneracy {
    /// Smallest eigenvalue of the information (units of the mixed rad/m 6-vector).
    pub min_eigenvalue: f64,
    /// Largest / smallest eigenvalue (a large finite number when the smallest is ~0).
    pub condition_number: f64,
    /// Unit eigenvector of the smallest eigenvalue, rotation then translation, sign chosen so
    /// its largest component is positive.
    pub weakest_direction: Vector6,
    /// `condition_number > degeneracy_condition_max`.
    pub degenerate: bool,
}

/// Result of one registration. `transform` is `t_map_source` (with an IMU-axes source,
/// `t_map_imu`); `information` and `covariance` are of the right perturbation
/// `transform * exp([phi; rho])`, rotation (rad) then translation (m), in the source's axes.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RegistrationResult {
    pub transform: Pose,
    /// Iterations run (updates applied, or attempted in the iteration that stopped), in the
    /// run that gave this result.
    pub iterations: u32,
    /// Runs made: 1, plus the restarts after a doubtful fit ([`crate::Rescue`]).
    pub starts: u32,
    pub stop: StopReason,
    /// PCL-style fitness: mean squared distance (m^2) of the finite source points to their
    /// nearest map point, over those within the final correspondence gate (PCL's
    /// `getFitnessScore(max_range)` with `max_range` = the gate). `f64::MAX` if none.
    pub fitness: f64,
    /// Source points (all finite ones, final pose) with a map point inside the final gate.
    pub correspondences: usize,
    /// `correspondences / finite source points`.
    pub inlier_ratio: f64,
    /// RMS of the point-to-plane residual over those correspondences, m.
    pub inlier_rmse: f64,
    /// `J^T J` of the point-to-plane residuals of the final correspondences.
    pub information: Matrix6<f64>,
    /// `inflation * sigma^2 * (J^T J)^-1 + floor`, see [`crate::CovarianceParams`].
    pub covariance: Covariance6,
    pub degeneracy: Degeneracy,
}
