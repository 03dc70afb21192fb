//! From registration diagnostics to a pose measurement with an honest covariance.
//!
//! The registration's information matrix `J^T J / s^2` (right perturbation, rotation then
//! translation) is eigen-decomposed after scaling rotation by a lever arm so both blocks are
//! in m^-2. A direction is degenerate when it is weak relative to the strongest one
//! (`max eigenvalue / eigenvalue > degenerate_condition`: the scene lacks structure along it)
//! and its inflated variance `inflation / eigenvalue` exceeds `degenerate_sigma_m^2` (a
//! direction pinned to millimetres is never degenerate). Degenerate directions get a huge
//! variance so the fix does not act along them (and the state reports DEGRADED).
//! The others get `inflation / eigenvalue`, and a floor is added to every direction.

use nalgebra::{Matrix6, SymmetricEigen};

use maploc_geom::Covariance6;

use crate::params::MeasurementParams;
use crate::registrar::Registration;
use crate::types::Measurement;

pub fn measurement(r: &Registration, p: &MeasurementParams) -> Measurement {
    let lever = p.degeneracy_lever_m.max(1e-3);
    // D maps scaled coordinates (rotation * lever, translation) back: x = D y.
    let mut d = Matrix6::identity();
    for i in 0..3 {
        d[(i, i)] = 1.0 / lever;
    }
    let info_scaled = d * r.information * d;
    let usable = info_scaled.iter().all(|v| v.is_finite()) && info_scaled.norm() > 0.0;
    let mut cov = Covariance6::zeros();
    let mut degenerate = 0u8;
    let mut weakest = [0.0; 6];
    if usable {
        let eig = SymmetricEigen::new((info_scaled + info_scaled.transpose()) * 0.5);
        let limit = p.degenerate_sigma_m.powi(2);
        let lmax = eig.eigenvalues.max();
        let (mut imin, mut vmin) = (0, f64::INFINITY);
        for i in 0..6 {
            let l = eig.eigenvalues[i];
            let v = eig.eigenvectors.column(i);
            if l < vmin {
                vmin = l;
                imin = i;
            }
            // Covariance in scaled coords is sum v v^T / l; back to original: D v v^T D.
            let weak = l * p.degenerate_condition < lmax && p.covariance_inflation / l > limit;
            let var = if l <= 0.0 || weak {
                degenerate += 1;
                p.degenerate_variance
            } else {
                p.covariance_inflation / l
            };
            let dv = d * v;
            cov += dv * dv.transpose() * var;
        }
        let w = d * eig.eigenvectors.column(imin);
        let w = w / w.norm().max(1e-300);
        weakest.copy_from_slice(w.as_slice());
    } else {
        cov = r.covariance * p.covariance_inflation;
    }
    for i in 0..3 {
        cov[(i, i)] += p.floor_sigma_rotation.powi(2);
        cov[(i + 3, i + 3)] += p.floor_sigma_translation.powi(2);
    }
    Measurement {
        t_map_imu: r.transform,
        covariance: (cov + cov.transpose()) * 0.5,
        degenerate_dims: degenerate,
        weakest_direction: weakest,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::Pose;

    fn reg(info: Matrix6<f64>) -> Registration {
        Registration {
            transform: Pose::identity(),
            iterations: 5,
            converged: true,
            fitness: 1e-4,
            correspondences: 1000,
            inlier_ratio: 0.9,
            inlier_rmse: 0.01,
            information: info,
            covariance: Matrix6::zeros(),
        }
    }

    #[test]
    fn well_conditioned_information_gives_inflated_inverse_plus_floor() {
        let p = MeasurementParams::default();
        let m = measurement(&reg(Matrix6::identity() * 1e6), &p);
        assert_eq!(m.degenerate_dims, 0);
        let want_t = p.covariance_inflation / 1e6 + p.floor_sigma_translation.powi(2);
        assert!((m.covariance[(4, 4)] - want_t).abs() < 1e-12);
        let want_r = p.covariance_inflation / 1e6 + p.floor_sigma_rotation.powi(2);
        assert!((m.covariance[(0, 0)] - want_r).abs() < 1e-12);
    }

    #[test]
    fn corridor_axis_is_degenerate_and_reported_as_weakest() {
        let p = MeasurementParams::default();
        let mut info = Matrix6::identity() * 1e6;
        info[(3, 3)] = 1.0; // translation along IMU x barely constrained
        let m = measurement(&reg(info), &p);
        assert_eq!(m.degenerate_dims, 1);
        assert!(m.weakest_direction[3].abs() > 0.999);
        assert!(m.covariance[(3, 3)] >= p.degenerate_variance);
        assert!(m.covariance[(4, 4)] < 1e-3);
    }

    #[test]
    fn degeneracy_needs_a_relatively_weak_and_absolutely_loose_direction() {
        let p = MeasurementParams::default();
        // A room wall seen at an angle: 10x weaker than the rest but pinned to millimetres.
        let mut info = Matrix6::identity() * 1e7;
        info[(5, 5)] = 1e6;
        assert_eq!(measurement(&reg(info), &p).degenerate_dims, 0);
        // Uniformly imprecise (5 cm everywhere) is not degenerate: the covariance says it.
        let m = measurement(&reg(Matrix6::identity() * 1e4), &p);
        assert_eq!(m.degenerate_dims, 0);
        assert!(
            (m.covariance[(5, 5)]
                - (p.covariance_inflation / 1e4 + p.floor_sigma_translation.powi(2)))
            .abs()
                < 1e-12
        );
        // Ratio 5e3 but sigma sqrt(3 / 2e6) = 1.2 mm: pinned, not degenerate.
        let mut info = Matrix6::identity() * 1e10;
        info[(4, 4)] = 2.0e6;
        assert_eq!(measurement(&reg(info), &p).degenerate_dims, 0);
        // Ratio 1e4 and sigma sqrt(3 / 1e5) = 5.5 mm: degenerate.
        let mut info2 = Matrix6::identity() * 1e9;
        info2[(4, 4)] = 1.0e5;
        assert_eq!(measurement(&reg(info2), &p).degenerate_dims, 1);
    }
}
