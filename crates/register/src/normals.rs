//! Surface normals by PCA over each point's neighbours.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Why a neighbourhood gives no usable normal.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum NormalQuality {
    Good,
    /// Fewer neighbours within the radius than needed for a plane fit.
    TooFewNeighbours,
    /// The neighbours lie on a line (second eigenvalue ~0): the plane is not determined.
    Collinear,
    /// Surface variation `l0 / (l0 + l1 + l2)` above the limit: a corner, an edge or noise.
    NotPlanar,
}

/// The smallest-eigenvalue eigenvector of the neighbours' covariance and its quality.
/// `neigh` are the neighbour points (the query point among them).
pub fn pca_normal(
    neigh: &[[f32; 3]],
    min_neighbours: usize,
    max_variation: f64,
) -> ([f32; 3], NormalQuality) {
    if neigh.len() < min_neighbours.max(3) {
        return ([0.0; 3], NormalQuality::TooFewNeighbours);
    }
    let n = neigh.len() as f64;
    let mut mean = Vector3::zeros();
    for p in neigh {
        mean += Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    }
    mean /= n;
    let mut cov = Matrix3::zeros();
    for p in neigh {
        let d = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - mean;
        cov += d * d.transpose();
    }
    cov /= n;
    let ([l0, l1, l2], v) = smallest_eigenvector(&cov);
    let (l0, l1, l2) = (l0.max(0.0), l1.max(0.0), l2.max(0.0));
    let normal = [v[0] as f32, v[1] as f32, v[2] as f32];
    let quality = if !(l2 > 0.0) || l1 < 1e-3 * l2 {
        NormalQuality::Collinear
    } else if l0 / (l0 + l1 + l2) > max_variation {
        NormalQuality::NotPlanar
    } else {
        NormalQuality::Good
    };
    (normal, quality)
}

/// Eigenvalues (ascending) of a symmetric 3x3 matrix and a unit eigenvector of the smallest,
/// in closed form (the trigonometric solution of the characteristic cubic, then the largest
/// cross product of two rows of `A - l0 I`); falls back to the iterative solver when the
/// smallest eigenvalue is (nearly) repeated and the cross products vanish.
pub fn smallest_eigenvector(a: &Matrix3<f64>) -> ([f64; 3], Vector3<f64>) {
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let scale = a.abs().max();
    if !(p > 1e-12 * scale.max(f64::MIN_POSITIVE)) {
        // A multiple of the identity: every direction is an eigenvector.
        return ([q, q, q], Vector3::z());
    }
    let b = (a - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let l2 = q + 2.0 * p * phi.cos();
    let l0 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    let l1 = 3.0 * q - l0 - l2;
    let m = a - Matrix3::identity() * l0;
    let (r0, r1, r2) = (
        m.row(0).transpose(),
        m.row(1).transpose(),
        m.row(2).transpose(),
    );
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = c
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))
        .copied()
        .unwrap_or_default();
    if best.norm_squared() > (1e-10 * scale * scale).powi(2) {
        return ([l0, l1, l2], best.normalize());
    }
    let eig = SymmetricEigen::new(*a);
    let i = (0..3)
        .min_by(|&x, &y| eig.eigenvalues[x].total_cmp(&eig.eigenvalues[y]))
        .unwrap_or(0);
    ([l0, l1, l2], eig.eigenvectors.column(i).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_matches_the_iterative_solver() {
        let mut seed = 0x1234_5678_9abc_def0u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for k in 0..500 {
            let m = Matrix3::from_fn(|_, _| rnd());
            // Covariance-like (PSD), some nearly planar (one tiny direction).
            let flat = if k % 2 == 0 { 1e-4 } else { 1.0 };
            let a = m * Matrix3::from_diagonal(&Vector3::new(1.0, 0.5, flat)) * m.transpose();
            let (l, v) = smallest_eigenvector(&a);
            let eig = SymmetricEigen::new(a);
            let mut e: Vec<f64> = eig.eigenvalues.iter().copied().collect();
            e.sort_by(f64::total_cmp);
            for i in 0..3 {
                assert!((l[i] - e[i]).abs() < 1e-9, "{l:?} vs {e:?}");
            }
            // A v = l0 v.
            assert!(
                (a * v - v * l[0]).norm() < 1e-7,
                "{k}: residual {}",
                (a * v - v * l[0]).norm()
            );
        }
        let (l, v) = smallest_eigenvector(&Matrix3::identity());
        assert_eq!(l, [1.0; 3]);
        assert!((v.norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn tilted_plane_gives_its_normal() {
        // z = 0.5 x: normal ~ (-0.5, 0, 1) / |.|.
        let pts: Vec<[f32; 3]> = (0..25)
            .map(|i| {
                let (x, y) = ((i % 5) as f32 * 0.01, (i / 5) as f32 * 0.01);
                [x, y, 0.5 * x]
            })
            .collect();
        let (n, q) = pca_normal(&pts, 5, 0.1);
        assert_eq!(q, NormalQuality::Good);
        let expect = Vector3::new(-0.5f32, 0.0, 1.0).normalize();
        assert!(Vector3::from(n).dot(&expect).abs() > 0.9999);
    }

    #[test]
    fn degenerate_neighbourhoods_are_flagged() {
        let line: Vec<[f32; 3]> = (0..10).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        assert_eq!(pca_normal(&line, 5, 0.1).1, NormalQuality::Collinear);
        assert_eq!(
            pca_normal(&line[..3], 5, 0.1).1,
            NormalQuality::TooFewNeighbours
        );
        // A cube corner's three faces: strongly non-planar.
        let mut corner = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                let (a, b) = (i as f32 * 0.01, j as f32 * 0.01);
                corner.extend([[a, b, 0.0], [a, 0.0, b], [0.0, a, b]]);
            }
        }
        assert_eq!(pca_normal(&corner, 5, 0.1).1, NormalQuality::NotPlanar);
    }
}
