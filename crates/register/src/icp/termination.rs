//! The stopping rules after an update: the correction bound (divergence), PCL's
//! `DefaultConvergenceCriteria` for point-to-point, and the Gauss-Newton convergence rules
//! (only at the final gate). Too few correspondences stop a run before its update.

use maploc_geom::pose::pose_distance;
use maploc_geom::{Pose, Vector6};
use nalgebra::{Isometry3, Vector3};

use crate::params::{IcpParams, MaxCorrection};
use crate::result::StopReason;

/// `t` lies beyond `max_correction` from `initial` (never without a bound, as PCL).
pub(super) fn beyond_max_correction(
    max_correction: Option<MaxCorrection>,
    initial: &Pose,
    t: &Pose,
) -> bool {
    match max_correction {
        Some(m) => {
            let (dt, dr) = pose_distance(initial, t);
            !(dt <= m.translation_m && dr <= m.rotation_rad)
        }
        None => false,
    }
}

/// PCL's `DefaultConvergenceCriteria`, in its order: iterations reached; the update's
/// rotation and translation small; the absolute then relative change of the MSE measured
/// before the update; each after `max_iterations_similar_transforms` similar iterations.
pub(super) struct PclCriteria {
    max_iterations: u32,
    rot_threshold: f64,
    transformation_epsilon: f64,
    mse_absolute_epsilon: f64,
    euclidean_fitness_epsilon: f64,
    max_similar: u32,
    prev_mse: f64,
    similar: u32,
}

impl PclCriteria {
    pub fn new(p: &IcpParams) -> Self {
        PclCriteria {
            max_iterations: p.max_iterations,
            rot_threshold: p.rotation_cosine_threshold(),
            transformation_epsilon: p.transformation_epsilon,
            mse_absolute_epsilon: p.mse_absolute_epsilon,
            euclidean_fitness_epsilon: p.euclidean_fitness_epsilon,
            max_similar: p.max_iterations_similar_transforms,
            prev_mse: f64::MAX,
            similar: 0,
        }
    }

    /// After update number `it` (`delta`, left-multiplied) from pairs of mean squared
    /// distance `mse`.
    pub fn check(&mut self, it: u32, delta: &Isometry3<f64>, mse: f64) -> Option<StopReason> {
        if it >= self.max_iterations {
            return Some(StopReason::MaxIterations);
        }
        let mut is_similar = false;
        let r = delta.rotation.to_rotation_matrix();
        let cos_angle = 0.5 * (r.matrix().trace() - 1.0);
        let translation_sqr = delta.translation.vector.norm_squared();
        if cos_angle >= self.rot_threshold && translation_sqr <= self.transformation_epsilon {
            if self.similar >= self.max_similar {
                return Some(StopReason::TransformationEpsilon);
            }
            is_similar = true;
        }
        let change = (mse - self.prev_mse).abs();
        if change < self.mse_absolute_epsilon
            || change / self.prev_mse < self.euclidean_fitness_epsilon
        {
            if self.similar >= self.max_similar {
                return Some(StopReason::FitnessEpsilon);
            }
            is_similar = true;
        }
        self.similar = if is_similar { self.similar + 1 } else { 0 };
        self.prev_mse = mse;
        None
    }
}

/// Gauss-Newton convergence, declared only at the final gate: the step's rotation and
/// translation small (PCL's thresholds), or the MSE unchanged from the previous iteration
/// under the same gate. (Running out of iterations is the loop's end.)
pub(super) struct GaussNewtonCriteria {
    rot_threshold: f64,
    transformation_epsilon: f64,
    mse_absolute_epsilon: f64,
    euclidean_fitness_epsilon: f64,
    /// (gate, mse) of the previous iteration.
    prev: Option<(f64, f64)>,
}

impl GaussNewtonCriteria {
    pub fn new(p: &IcpParams) -> Self {
        GaussNewtonCriteria {
            rot_threshold: p.rotation_cosine_threshold(),
            transformation_epsilon: p.transformation_epsilon,
            mse_absolute_epsilon: p.mse_absolute_epsilon,
            euclidean_fitness_epsilon: p.euclidean_fitness_epsilon,
            prev: None,
        }
    }

    /// After the step `delta` (rotation first) of an iteration at `gate` whose pairs had
    /// mean squared residual `mse`.
    pub fn check(
        &mut self,
        gate: f64,
        at_final: bool,
        delta: &Vector6,
        mse: f64,
    ) -> Option<StopReason> {
        if at_final {
            let phi = Vector3::new(delta[0], delta[1], delta[2]);
            let rho = Vector3::new(delta[3], delta[4], delta[5]);
            if phi.norm().cos() >= self.rot_threshold
                && rho.norm_squared() <= self.transformation_epsilon
            {
                return Some(StopReason::TransformationEpsilon);
            }
            // MSEs are only comparable under the same gate and point set.
            if let Some((pg, pm)) = self.prev {
                let change = (mse - pm).abs();
                if pg == gate
                    && (change < self.mse_absolute_epsilon
                        || change / pm < self.euclidean_fitness_epsilon)
                {
                    return Some(StopReason::FitnessEpsilon);
                }
            }
        }
        self.prev = Some((gate, mse));
        None
    }
}
