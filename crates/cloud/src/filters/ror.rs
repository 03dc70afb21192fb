//! Radius outlier removal with the semantics of PCL 1.13 `pcl::RadiusOutlierRemoval`.
//!
//! PCL behaviour matched: a point is kept iff at least `min_neighbors` **other** points lie
//! within `radius` of it. PCL 1.13 (dense input, the case after NaN removal) asks for the
//! `min_pts_radius_ + 1` nearest points, a list that includes the query point itself, and
//! removes the point when fewer were found or when the farthest of them has
//! `radius^2 < sqdist` (so a neighbour exactly at the radius counts). The point itself
//! therefore counts as one of the `min_pts + 1`, i.e. it does not count towards
//! `min_neighbors`. (PCL's non-dense path, `radiusSearch` with `k <= min_pts_radius_`, gives the
//! same rule.) `min_neighbors = 0` keeps every point. Inliers keep their input order.
//!
//! Squared distances are f32 as in PCL (FLANN); the squared radius is the largest f32 not above
//! `radius^2` computed in f64, which makes the f32 comparison identical to PCL's
//! `double < float` one.
//!
//! Not usable PCL behaviour, and what we do: a radius that is not positive and finite makes PCL
//! print an error and return an empty cloud; we also return an empty cloud
//! ([`super::FilterChainParams::validate`] rejects it in configuration). Non-finite input points
//! are dropped.

use std::num::NonZero;

use kiddo::SquaredEuclidean;
use maploc_geom::cloud::Point;
use maploc_geom::PointCloud;

use super::neighbours::FiniteCoords;

/// Radius outlier removal (`radius` metres, `min_neighbors` other points).
#[derive(Clone, Debug)]
pub struct RadiusOutlierRemoval {
    radius: f32,
    min_neighbors: usize,
    scratch: FiniteCoords,
}

impl RadiusOutlierRemoval {
    pub fn new(radius: f32, min_neighbors: usize) -> Self {
        RadiusOutlierRemoval {
            radius,
            min_neighbors,
            scratch: FiniteCoords::default(),
        }
    }

    pub fn radius(&self) -> f32 {
        self.radius
    }

    pub fn min_neighbors(&self) -> usize {
        self.min_neighbors
    }

    /// Writes the points of `input` with enough neighbours into `out` (cleared first).
    pub fn apply(&mut self, input: &PointCloud, out: &mut PointCloud) {
        out.points.clear();
        out.viewpoint = input.viewpoint;
        out.set_unorganized();
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return;
        }
        self.scratch.load(input);
        let coords = &self.scratch.coords;
        let Some(tree) = self.scratch.tree() else {
            return;
        };
        let wanted = self.min_neighbors.saturating_add(1);
        let k = NonZero::new(wanted).expect("min_neighbors + 1 >= 1");
        let r2 = sq_radius_f32(self.radius);
        out.points.extend(
            coords
                .iter()
                .filter(|c| {
                    wanted == 1
                        || tree
                            .nearest_n_within::<SquaredEuclidean>(c, r2, k, false)
                            .len()
                            == wanted
                })
                .map(|c| Point::new(c[0], c[1], c[2])),
        );
        out.set_unorganized();
    }
}

/// Largest f32 that is `<= (radius as f64)^2`.
fn sq_radius_f32(radius: f32) -> f32 {
    let exact = (radius as f64) * (radius as f64);
    let r2 = exact as f32;
    if (r2 as f64) > exact {
        f32::from_bits(r2.to_bits() - 1)
    } else {
        r2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::NAN_POINT;

    fn pts(xs: &[f32]) -> PointCloud {
        PointCloud::from_points(xs.iter().map(|&x| Point::new(x, 0.0, 0.0)).collect())
    }

    #[test]
    fn the_point_itself_does_not_count() {
        // x = 0, 0.5, 0.9, 3: radius 1. Neighbours (others within 1): 2, 2, 2, 0.
        let input = pts(&[0.0, 0.5, 0.9, 3.0]);
        let mut out = PointCloud::new();
        RadiusOutlierRemoval::new(1.0, 2).apply(&input, &mut out);
        assert_eq!(out.points, pts(&[0.0, 0.5, 0.9]).points);
        // Asking for 3 others removes everything: nobody has 3 neighbours besides itself.
        RadiusOutlierRemoval::new(1.0, 3).apply(&input, &mut out);
        assert!(out.is_empty());
        // min 0 keeps even the isolated point.
        RadiusOutlierRemoval::new(1.0, 0).apply(&input, &mut out);
        assert_eq!(out.len(), 4);
        // min 1: the isolated point at 3 goes.
        RadiusOutlierRemoval::new(1.0, 1).apply(&input, &mut out);
        assert_eq!(out.len(), 3);
    }

    #[test]
    fn neighbour_exactly_at_the_radius_counts() {
        // Spacing 0.5 (exact in binary) and radius 0.5: each end has one neighbour at exactly r.
        let input = pts(&[0.0, 0.5]);
        let mut out = PointCloud::new();
        RadiusOutlierRemoval::new(0.5, 1).apply(&input, &mut out);
        assert_eq!(out.len(), 2);
        RadiusOutlierRemoval::new(0.499_999_97, 1).apply(&input, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn thesis_parameters_after_a_coarse_voxel_grid_remove_almost_everything() {
        // Centroids 0.1 m apart (a 0.1 m voxel grid) have no neighbour within 0.06 m.
        let grid: Vec<Point> = (0..1000)
            .map(|i| {
                Point::new(
                    (i % 10) as f32 * 0.1,
                    ((i / 10) % 10) as f32 * 0.1,
                    (i / 100) as f32 * 0.1,
                )
            })
            .collect();
        let mut out = PointCloud::new();
        RadiusOutlierRemoval::new(0.06, 4).apply(&PointCloud::from_points(grid), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn bad_radius_and_nan_input() {
        let input =
            PointCloud::from_points(vec![Point::origin(), NAN_POINT, Point::new(0.01, 0.0, 0.0)]);
        let mut out = PointCloud::new();
        RadiusOutlierRemoval::new(0.1, 1).apply(&input, &mut out);
        assert_eq!(out.len(), 2);
        for r in [0.0, -1.0, f32::NAN, f32::INFINITY] {
            RadiusOutlierRemoval::new(r, 1).apply(&input, &mut out);
            assert!(out.is_empty(), "radius {r}");
        }
    }

    proptest::proptest! {
        #[test]
        fn agrees_with_brute_force_counting(
            pts in proptest::collection::vec((0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0), 1..120),
            radius in 0.05f32..0.4,
            min in 0usize..6,
        ) {
            let input = PointCloud::from_points(
                pts.iter().map(|&(x, y, z)| Point::new(x, y, z)).collect(),
            );
            let mut out = PointCloud::new();
            RadiusOutlierRemoval::new(radius, min).apply(&input, &mut out);
            let r2 = sq_radius_f32(radius);
            let expected: Vec<Point> = input
                .points
                .iter()
                .enumerate()
                .filter(|(i, p)| {
                    let others = input.points.iter().enumerate().filter(|(j, q)| {
                        let d = [p.x - q.x, p.y - q.y, p.z - q.z];
                        j != i && d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r2
                    });
                    others.count() >= min
                })
                .map(|(_, p)| *p)
                .collect();
            proptest::prop_assert_eq!(out.points, expected);
        }
    }

    #[test]
    fn squared_radius_rounds_down() {
        for r in [0.06f32, 0.1, 0.3, 1.0, 0.05] {
            let r2 = sq_radius_f32(r);
            let exact = (r as f64) * (r as f64);
            assert!((r2 as f64) <= exact);
            assert!((f32::from_bits(r2.to_bits() + 1) as f64) > exact);
        }
    }
}
