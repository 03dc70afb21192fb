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

use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3};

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

/// The extra rotation variance of a fix about the horizontal axes (tilt), in the fix's IMU
/// axes (the right perturbation), for `floor_sigma_tilt` above the rotation floor, scaled by
/// `model_error_scale` (the learnt factor of `model_error`).
///
/// A map made on another visit is level only to a degree or two locally (fused maps warp),
/// while the accelerometer knows true gravity: a filter that takes the map's local tilt as
/// the truth turns it into a horizontal acceleration error (2 deg = 0.34 m/s^2) and its
/// prediction runs away. How much of that a map has is learnt with the rest of the model
/// error: on a map without it the fixes keep their full say in the tilt.
pub fn tilt_floor(
    fix: &maploc_geom::Pose,
    up_map: &Vector3<f64>,
    p: &MeasurementParams,
    model_error_scale: f64,
) -> Covariance6 {
    let up = fix.rotation.inverse() * up_map;
    let up = if up.norm() > 0.0 {
        up.normalize()
    } else {
        Vector3::z()
    };
    let horizontal = Matrix3::identity() - up * up.transpose();
    let extra = (p.floor_sigma_tilt.powi(2) - p.floor_sigma_rotation.powi(2)).max(0.0);
    let mut c = Covariance6::zeros();
    c.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(horizontal * (extra * model_error_scale)));
    c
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
        assert!((m.covariance[(2, 2)] - want_r).abs() < 1e-12);
    }

    #[test]
    fn the_tilt_floor_follows_gravity_in_the_fix_axes() {
        // The IMU rolled 90 deg about x: MAP up is along the IMU's y axis, so rotation about
        // IMU y is yaw and about x and z is tilt.
        let p = MeasurementParams::default();
        let fix = Pose::from_parts(
            Vector3::zeros().into(),
            nalgebra::UnitQuaternion::from_axis_angle(
                &Vector3::x_axis(),
                std::f64::consts::FRAC_PI_2,
            ),
        );
        let m = tilt_floor(&fix, &Vector3::z(), &p, 1.0);
        let tilt = p.floor_sigma_tilt.powi(2) - p.floor_sigma_rotation.powi(2);
        assert!((m[(0, 0)] - tilt).abs() < 1e-12);
        assert!(m[(1, 1)].abs() < 1e-12);
        assert!((m[(2, 2)] - tilt).abs() < 1e-12);
        assert!(m[(0, 1)].abs() < 1e-12 && m[(1, 2)].abs() < 1e-12);
        // Half the model-error factor, half the extra variance; nothing on translation.
        let half = tilt_floor(&fix, &Vector3::z(), &p, 0.5);
        assert!((half[(0, 0)] - 0.5 * tilt).abs() < 1e-12);
        assert!(half.fixed_view::<3, 3>(3, 3).norm() == 0.0);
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
