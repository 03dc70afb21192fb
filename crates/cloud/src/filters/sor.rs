//! Statistical outlier removal with the semantics of PCL 1.13
//! `pcl::StatisticalOutlierRemoval` (`applyFilterIndices`).
//!
//! PCL behaviour matched, step by step:
//! 1. For each point, search its `mean_k + 1` nearest neighbours (the result includes the
//!    query point itself at distance 0, which is skipped) and take the mean of the `mean_k`
//!    Euclidean distances: `d_i = (sum_j sqrt(sqdist_j)) / mean_k`, summed in f64 and stored
//!    as f32.
//! 2. Over all points: `sum = sum d_i`, `sq_sum = sum (d_i * d_i)` with the square taken in
//!    **f32** (PCL multiplies the floats before adding to the double), `mean = sum / n`,
//!    `variance = (sq_sum - sum^2 / n) / (n - 1)` (the sample variance), `stddev = sqrt(variance)`.
//! 3. Threshold `mean + std_mul * stddev`; a point is an outlier iff `d_i > threshold`
//!    (strictly). Inliers keep their input order; the output is unorganized.
//!
//! Where PCL's behaviour is not usable we document what we do instead:
//! - Non-finite input points: PCL gives them distance 0, leaves them out of `n`, and keeps them
//!   in the output as inliers. We drop them (the chain removes NaN first, so this only matters
//!   for direct callers, who never want NaN in an unorganized result).
//! - Fewer than `mean_k + 1` points: PCL 1.13 reads past the neighbour list (undefined
//!   behaviour); later PCL averages the neighbours found. We do the latter.
//! - Fewer than 2 points, or `mean_k == 0`: no statistics exist; every point is kept (PCL's
//!   NaN threshold has the same effect).
//! - A variance that rounds below zero (all distances equal) gives a NaN threshold in PCL, so
//!   nothing is removed; the same happens here since the formula is the same.
//! - PCL searches organized clouds with its OrganizedNeighbor (approximate); we always use an
//!   exact k-d tree, as PCL does for unorganized clouds.

use std::cmp::Ordering;
use std::num::NonZero;

use kiddo::SquaredEuclidean;
use maploc_geom::cloud::Point;
use maploc_geom::PointCloud;

use super::neighbours::FiniteCoords;

/// Statistical outlier removal (`mean_k` neighbours, `std_mul` standard deviations).
#[derive(Clone, Debug)]
pub struct StatisticalOutlierRemoval {
    mean_k: usize,
    std_mul: f64,
    scratch: FiniteCoords,
    distances: Vec<f32>,
}

impl StatisticalOutlierRemoval {
    pub fn new(mean_k: usize, std_mul: f64) -> Self {
        StatisticalOutlierRemoval {
            mean_k,
            std_mul,
            scratch: FiniteCoords::default(),
            distances: Vec::new(),
        }
    }

    pub fn mean_k(&self) -> usize {
        self.mean_k
    }

    pub fn std_mul(&self) -> f64 {
        self.std_mul
    }

    /// Mean neighbour distance of every finite point of the last [`Self::apply`], in order.
    pub fn mean_distances(&self) -> &[f32] {
        &self.distances
    }

    /// Writes the inliers of `input` into `out` (cleared first, capacity kept).
    pub fn apply(&mut self, input: &PointCloud, out: &mut PointCloud) {
        self.scratch.load(input);
        out.points.clear();
        out.viewpoint = input.viewpoint;
        let coords = &self.scratch.coords;
        self.distances.clear();
        let keep_all = |out: &mut PointCloud| {
            out.points
                .extend(coords.iter().map(|c| Point::new(c[0], c[1], c[2])));
            out.set_unorganized();
        };
        let (Some(tree), Some(k1)) = (self.scratch.tree(), NonZero::new(self.mean_k + 1)) else {
            return keep_all(out);
        };
        if coords.len() < 2 || self.mean_k == 0 {
            return keep_all(out);
        }
        for c in coords {
            let nn = tree.nearest_n::<SquaredEuclidean>(c, k1);
            // nn is sorted by distance; the first entry is the query point (or a duplicate of
            // it), at distance 0.
            let sum: f64 = nn.iter().skip(1).map(|n| (n.distance as f64).sqrt()).sum();
            self.distances.push((sum / (nn.len() - 1) as f64) as f32);
        }
        let n = self.distances.len() as f64;
        let (mut sum, mut sq_sum) = (0.0f64, 0.0f64);
        for &d in &self.distances {
            sum += d as f64;
            sq_sum += (d * d) as f64;
        }
        let mean = sum / n;
        let variance = (sq_sum - sum * sum / n) / (n - 1.0);
        let threshold = mean + self.std_mul * variance.sqrt();
        out.points.extend(
            coords
                .iter()
                .zip(&self.distances)
                // PCL removes `d > threshold`; a NaN threshold therefore removes nothing.
                .filter(|(_, &d)| (d as f64).partial_cmp(&threshold) != Some(Ordering::Greater))
                .map(|(c, _)| Point::new(c[0], c[1], c[2])),
        );
        out.set_unorganized();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::NAN_POINT;

    fn line(n: usize, spacing: f32) -> Vec<Point> {
        (0..n)
            .map(|i| Point::new(i as f32 * spacing, 0.0, 0.0))
            .collect()
    }

    #[test]
    fn hand_computed_mean_distances_and_threshold() {
        // Points at x = 0, 1, 2, 3 and 10; mean_k = 1: d = 1, 1, 1, 1, 7.
        // mean = 11/5 = 2.2; sample variance = (53 - 121/5) / 4 = 7.2; stddev = 2.683.
        // std_mul 1: threshold 4.883 -> 10 removed. std_mul 2: threshold 7.567 -> kept.
        let mut pts = line(4, 1.0);
        pts.push(Point::new(10.0, 0.0, 0.0));
        let input = PointCloud::from_points(pts);
        let mut out = PointCloud::new();
        let mut sor = StatisticalOutlierRemoval::new(1, 1.0);
        sor.apply(&input, &mut out);
        assert_eq!(sor.mean_distances(), [1.0, 1.0, 1.0, 1.0, 7.0]);
        assert_eq!(out.points, line(4, 1.0));
        StatisticalOutlierRemoval::new(1, 2.0).apply(&input, &mut out);
        assert_eq!(out.len(), 5);
    }

    #[test]
    fn mean_k_two_averages_two_neighbours_excluding_self() {
        // x = 0, 1, 3: k=2 means (1+3)/2 = 2, (1+2)/2 = 1.5, (2+3)/2 = 2.5.
        let input = PointCloud::from_points(vec![
            Point::new(0.0, 0.0, 0.0),
            Point::new(1.0, 0.0, 0.0),
            Point::new(3.0, 0.0, 0.0),
        ]);
        let mut sor = StatisticalOutlierRemoval::new(2, 0.5);
        let mut out = PointCloud::new();
        sor.apply(&input, &mut out);
        assert_eq!(sor.mean_distances(), [2.0, 1.5, 2.5]);
        // mean 2, sample stddev 0.5: threshold 2.25 removes only the last point.
        assert_eq!(out.len(), 2);
        assert_eq!(out.points[1], Point::new(1.0, 0.0, 0.0));
    }

    #[test]
    fn duplicates_count_as_neighbours_at_zero_distance() {
        // Two coincident points and a third at 1: with k=1 the pair has d = 0, the third d = 1.
        let input = PointCloud::from_points(vec![
            Point::new(0.0, 0.0, 0.0),
            Point::new(0.0, 0.0, 0.0),
            Point::new(1.0, 0.0, 0.0),
        ]);
        let mut sor = StatisticalOutlierRemoval::new(1, 0.1);
        let mut out = PointCloud::new();
        sor.apply(&input, &mut out);
        assert_eq!(sor.mean_distances(), [0.0, 0.0, 1.0]);
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn equal_distances_remove_nothing_and_nan_is_dropped() {
        // Spacing 0.125 is exact in binary: every distance is 0.125, variance exactly 0, so
        // the threshold equals the mean and `d > threshold` removes nothing.
        let mut pts = line(50, 0.125);
        pts.insert(3, NAN_POINT);
        let input = PointCloud::from_points(pts);
        let mut out = PointCloud::new();
        StatisticalOutlierRemoval::new(1, 0.0).apply(&input, &mut out);
        assert_eq!(out.len(), 50);
        assert_eq!(out.count_finite(), 50);
    }

    #[test]
    fn fewer_points_than_k_use_the_neighbours_found() {
        // 3 points, k = 10: each averages its 2 neighbours: x = 0, 1, 2 -> 1.5, 1, 1.5.
        let input = PointCloud::from_points(line(3, 1.0));
        let mut sor = StatisticalOutlierRemoval::new(10, 1.0);
        let mut out = PointCloud::new();
        sor.apply(&input, &mut out);
        assert_eq!(sor.mean_distances(), [1.5, 1.0, 1.5]);
        assert_eq!(out.len(), 3);
        // Degenerate inputs keep everything.
        StatisticalOutlierRemoval::new(10, 1.0)
            .apply(&PointCloud::from_points(line(1, 1.0)), &mut out);
        assert_eq!(out.len(), 1);
        StatisticalOutlierRemoval::new(0, 1.0).apply(&input, &mut out);
        assert_eq!(out.len(), 3);
        StatisticalOutlierRemoval::new(3, 1.0).apply(&PointCloud::new(), &mut out);
        assert!(out.is_empty());
    }

    proptest::proptest! {
        #[test]
        fn mean_distances_agree_with_brute_force(
            pts in proptest::collection::vec((0.0f32..1.0, 0.0f32..1.0, 0.0f32..1.0), 2..80),
            k in 1usize..10,
        ) {
            let input = PointCloud::from_points(
                pts.iter().map(|&(x, y, z)| Point::new(x, y, z)).collect(),
            );
            let mut sor = StatisticalOutlierRemoval::new(k, 1.0);
            let mut out = PointCloud::new();
            sor.apply(&input, &mut out);
            for (i, p) in input.points.iter().enumerate() {
                let mut d: Vec<f32> = input
                    .points
                    .iter()
                    .map(|q| {
                        let e = [p.x - q.x, p.y - q.y, p.z - q.z];
                        e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
                    })
                    .collect();
                d.sort_by(f32::total_cmp);
                let n = k.min(d.len() - 1);
                let mean = d[1..=n].iter().map(|&s| (s as f64).sqrt()).sum::<f64>() / n as f64;
                proptest::prop_assert!((sor.mean_distances()[i] as f64 - mean).abs() < 1e-6);
            }
            proptest::prop_assert!(out.len() <= input.len());
        }
    }

    #[test]
    fn repeated_use_keeps_buffers() {
        let mut pts = line(200, 0.01);
        pts.push(Point::new(5.0, 5.0, 5.0));
        let input = PointCloud::from_points(pts);
        let mut sor = StatisticalOutlierRemoval::new(8, 1.0);
        let mut out = PointCloud::new();
        sor.apply(&input, &mut out);
        assert_eq!(out.len(), 200);
        let caps = (
            out.points.capacity(),
            sor.distances.capacity(),
            sor.scratch.coords.capacity(),
        );
        sor.apply(&input, &mut out);
        assert_eq!(
            caps,
            (
                out.points.capacity(),
                sor.distances.capacity(),
                sor.scratch.coords.capacity()
            )
        );
    }
}
