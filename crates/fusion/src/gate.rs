//! Chi-square quantiles and the registration quality gates.

use crate::params::GateParams;
use crate::registrar::Registration;
use crate::types::RejectReason;

/// Chi-square quantile for `dof` in 1..=6 at probability 0.95, 0.99 or 0.999 (table values).
pub fn chi2_quantile(dof: usize, p: f64) -> Option<f64> {
    const P95: [f64; 6] = [3.841, 5.991, 7.815, 9.488, 11.070, 12.592];
    const P99: [f64; 6] = [6.635, 9.210, 11.345, 13.277, 15.086, 16.812];
    const P999: [f64; 6] = [10.828, 13.816, 16.266, 18.467, 20.515, 22.458];
    if !(1..=6).contains(&dof) {
        return None;
    }
    let table = if (p - 0.95).abs() < 1e-9 {
        &P95
    } else if (p - 0.99).abs() < 1e-9 {
        &P99
    } else if (p - 0.999).abs() < 1e-9 {
        &P999
    } else {
        return None;
    };
    Some(table[dof - 1])
}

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
    fn quantiles_are_table_values_and_unknown_ones_are_none() {
        assert_eq!(chi2_quantile(6, 0.999), Some(22.458));
        assert_eq!(chi2_quantile(3, 0.95), Some(7.815));
        assert_eq!(chi2_quantile(0, 0.95), None);
        assert_eq!(chi2_quantile(3, 0.9), None);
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
