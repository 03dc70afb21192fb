//! The registration quality gates a fix passes before it becomes a measurement.

use crate::params::GateParams;
use crate::registrar::Registration;
use crate::types::RejectReason;

/// Registration quality thresholds (tracking or the stricter acquisition ones).
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct QualityGate {
    pub min_correspondences: usize,
    pub min_inlier_ratio: f64,
    pub max_inlier_rmse: f64,
}

impl QualityGate {
    pub fn tracking(g: &GateParams) -> Self {
        QualityGate {
            min_correspondences: g.min_correspondences,
            min_inlier_ratio: g.min_inlier_ratio,
            max_inlier_rmse: g.max_inlier_rmse,
        }
    }

    /// First failing check, in order: convergence, correspondences, inlier ratio, residual.
    pub fn check(&self, r: &Registration) -> Result<(), RejectReason> {
        if !r.converged || !r.transform.translation.vector.iter().all(|v| v.is_finite()) {
            return Err(RejectReason::RegistrationFailed);
        }
        if r.correspondences < self.min_correspondences {
            return Err(RejectReason::TooFewCorrespondences {
                correspondences: r.correspondences,
            });
        }
        if r.inlier_ratio < self.min_inlier_ratio {
            return Err(RejectReason::LowInlierRatio {
                inlier_ratio: r.inlier_ratio,
            });
        }
        if r.inlier_rmse > self.max_inlier_rmse {
            return Err(RejectReason::HighResidual {
                inlier_rmse: r.inlier_rmse,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::Pose;
    use nalgebra::Matrix6;

    fn reg(inlier_ratio: f64, rmse: f64, corr: usize, converged: bool) -> Registration {
        Registration {
            transform: Pose::identity(),
            iterations: 10,
            converged,
            fitness: rmse * rmse,
            correspondences: corr,
            inlier_ratio,
            inlier_rmse: rmse,
            information: Matrix6::identity(),
            covariance: Matrix6::identity(),
        }
    }

    #[test]
    fn quality_gate_reports_the_first_failure() {
        let g = QualityGate::tracking(&GateParams::default());
        assert_eq!(g.check(&reg(0.9, 0.01, 1000, true)), Ok(()));
        assert_eq!(
            g.check(&reg(0.9, 0.01, 1000, false)),
            Err(RejectReason::RegistrationFailed)
        );
        assert_eq!(
            g.check(&reg(0.9, 0.01, 10, true)),
            Err(RejectReason::TooFewCorrespondences {
                correspondences: 10
            })
        );
        assert!(matches!(
            g.check(&reg(0.2, 0.01, 1000, true)),
            Err(RejectReason::LowInlierRatio { .. })
        ));
        assert!(matches!(
            g.check(&reg(0.9, 0.2, 1000, true)),
            Err(RejectReason::HighResidual { .. })
        ));
    }
}
