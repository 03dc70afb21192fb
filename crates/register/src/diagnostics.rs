//! Information, covariance and degeneracy of a final alignment.
//!
//! The residual model is point-to-plane for both methods: `r = n . (T p - m)` with the map
//! normal `n` at the map point `m`. Perturbing on the right,
//! `T exp([phi; rho]) p ~ R (p + phi x p + rho) + t`, so with `k = R^T n` (the normal in source axes)
//! `dr/dphi = (p x k)^T` and `dr/drho = k^T`: the Jacobian row is `[p x k, k]`, **rotation
//! then translation**, the order of design.md (kiss-icp puts translation first; we do not).

use maploc_geom::Vector6;
use nalgebra::{Matrix6, SymmetricEigen, Vector3};

use crate::params::CovarianceParams;
use crate::result::Degeneracy;

/// The Jacobian row of one point-to-plane residual: source point `p` (source axes) and the
/// map normal already rotated into source axes, `k = R^T n`.
#[inline]
pub fn plane_jacobian(p: &Vector3<f64>, k: &Vector3<f64>) -> Vector6 {
    let c = p.cross(k);
    Vector6::new(c.x, c.y, c.z, k.x, k.y, k.z)
}

/// Covariance and degeneracy from the information `h = J^T J` and the residual variance.
pub fn covariance_and_degeneracy(
    h: &Matrix6<f64>,
    residual_variance: f64,
    params: &CovarianceParams,
    condition_max: f64,
) -> (Matrix6<f64>, Degeneracy) {
    let eig = SymmetricEigen::new(*h);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
    let (imin, lmin) = eig
        .eigenvalues
        .iter()
        .copied()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, 0.0));
    // Clamp so an unconstrained direction gets a huge but finite variance.
    let floor_eig = (lmax * 1e-12).max(1e-12);
    let mut cov = Matrix6::zeros();
    for i in 0..6 {
        let v = eig.eigenvectors.column(i);
        cov += v * v.transpose() / eig.eigenvalues[i].max(floor_eig);
    }
    cov *= params.inflation * residual_variance;
    for a in 0..3 {
        cov[(a, a)] += params.floor_rotation_rad.powi(2);
        cov[(a + 3, a + 3)] += params.floor_translation_m.powi(2);
    }
    let mut weakest: Vector6 = eig.eigenvectors.column(imin).into_owned();
    let (big, _) = weakest
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .unwrap_or((0, &0.0));
    if weakest[big] < 0.0 {
        weakest = -weakest;
    }
    let condition_number = if lmax <= 0.0 {
        f64::MAX
    } else {
        (lmax / lmin.max(lmax * 1e-300)).min(f64::MAX)
    };
    let degeneracy = Degeneracy {
        min_eigenvalue: lmin,
        condition_number,
        weakest_direction: weakest,
        degenerate: !(condition_number <= condition_max),
    };
    (cov, degeneracy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::pose;

    #[test]
    fn jacobian_matches_finite_differences() {
        // r(delta) = n . (T exp(delta) p - m)
        let t = pose::exp(&Vector6::new(0.1, -0.3, 0.2, 0.5, 0.1, -0.2));
        let p = Vector3::new(0.4, -1.2, 2.5);
        let n = Vector3::new(0.3, 0.4, 0.866).normalize();
        let m = Vector3::new(0.2, 0.1, 0.3);
        let r =
            |d: &Vector6| n.dot(&((pose::perturb(&t, d) * nalgebra::Point3::from(p)).coords - m));
        let k = t.rotation.inverse() * n;
        let j = plane_jacobian(&p, &k);
        for i in 0..6 {
            let mut d = Vector6::zeros();
            d[i] = 1e-6;
            let num = (r(&d) - r(&(-d))) / 2e-6;
            assert!(
                (num - j[i]).abs() < 1e-6,
                "component {i}: {num} vs {}",
                j[i]
            );
        }
    }

    #[test]
    fn null_direction_is_reported_and_gets_a_large_finite_variance() {
        // Information of three walls' normals seen from points spread on them, but nothing
        // constrains translation along x.
        let mut h = Matrix6::zeros();
        for i in 0..50 {
            let t = i as f64 * 0.1;
            for (p, n) in [
                (
                    Vector3::new(t, 1.0, 0.3 * t.sin()),
                    Vector3::new(0.0, 1.0, 0.0),
                ),
                (Vector3::new(t, -1.0, 0.5), Vector3::new(0.0, 1.0, 0.0)),
                (
                    Vector3::new(t, 0.4 * t.cos(), -1.0),
                    Vector3::new(0.0, 0.0, 1.0),
                ),
                (Vector3::new(t, 0.2, 1.0), Vector3::new(0.0, 0.0, 1.0)),
            ] {
                let j = plane_jacobian(&p, &n);
                h += j * j.transpose();
            }
        }
        let (cov, deg) = covariance_and_degeneracy(&h, 1e-6, &CovarianceParams::default(), 1e3);
        assert!(deg.degenerate);
        assert!(
            deg.weakest_direction[3] > 0.99,
            "{:?}",
            deg.weakest_direction
        );
        assert!(cov.iter().all(|x| x.is_finite()));
        assert!(cov[(3, 3)] > 1e3 * cov[(4, 4)]);
    }
}
