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
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let (l0, l1, l2) = (
        eig.eigenvalues[order[0]].max(0.0),
        eig.eigenvalues[order[1]].max(0.0),
        eig.eigenvalues[order[2]].max(0.0),
    );
    let v = eig.eigenvectors.column(order[0]);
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

#[cfg(test)]
mod tests {
    use super::*;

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
