//! The prior map, indexed once at startup: points, PCA normals, a k-d tree and the dense
//! nearest-point grid.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use maploc_geom::PointCloud;
use serde::{Deserialize, Serialize};
use std::num::NonZeroUsize;

use crate::error::RegisterError;
use crate::grid::{GridParams, NearestGrid};
use crate::normals::{pca_normal, NormalQuality};

mod cell_knn;
mod facing;
pub mod stored;
use cell_knn::CellKnn;

/// How the map is indexed.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapIndexParams {
    /// Neighbours (k nearest, the point included) for each normal. Ties at the k-th
    /// distance (common on lattice-sampled maps) go to the lower map index.
    pub normal_neighbours: usize,
    /// Neighbours farther than this are not used for the normal, m.
    pub normal_radius_m: f32,
    /// At least this many neighbours within the radius for a usable normal.
    pub min_normal_neighbours: usize,
    /// Largest surface variation `l0 / (l0 + l1 + l2)` for a usable normal (1/3 = isotropic).
    pub max_surface_variation: f64,
    /// The dense nearest-point grid for `Search::VoxelLookup`; `None` = k-d tree only.
    pub grid: Option<GridParams>,
}

impl Default for MapIndexParams {
    fn default() -> Self {
        MapIndexParams {
            normal_neighbours: 10,
            normal_radius_m: 0.15,
            min_normal_neighbours: 5,
            max_surface_variation: 0.12,
            grid: Some(GridParams::default()),
        }
    }
}

/// Counts of the normal estimation, for logs and `map prepare` reports.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NormalStats {
    pub good: usize,
    pub too_few_neighbours: usize,
    pub collinear: usize,
    pub not_planar: usize,
}

/// Neighbours per map point in the refinement graph.
pub const GRAPH_K: usize = 8;

/// The map in the MAP frame, f32 metres like the clouds. Non-finite map points are dropped.
pub struct MapIndex {
    pub(crate) points: Vec<[f32; 3]>,
    pub(crate) normals: Vec<[f32; 3]>,
    pub(crate) normal_ok: Vec<bool>,
    /// Normals turned towards free space (thin structures' faces, see [`facing`]): a frame
    /// point may only match such a map point from its front.
    pub(crate) oriented: Vec<bool>,
    /// For an oriented point, a point of the structure's other face: where the search for a
    /// visible match starts when the nearest map point is turned away from the sensor.
    pub(crate) partner: Vec<u32>,
    pub(crate) tree: ImmutableKdTree<f32, 3>,
    pub(crate) grid: Option<NearestGrid>,
    /// Up to [`GRAPH_K`] nearest other map points of each point (padded with the point
    /// itself): the graph the grid's approximate answer is refined on.
    pub(crate) graph: Vec<[u32; GRAPH_K]>,
    stats: NormalStats,
    dropped_non_finite: usize,
}

impl MapIndex {
    /// Indexes `map` (MAP frame). Fails on a map without enough finite points.
    pub fn build(map: &PointCloud, params: &MapIndexParams) -> Result<MapIndex, RegisterError> {
        if params.normal_neighbours < 3 {
            return Err(RegisterError::InvalidParameter {
                name: "normal_neighbours",
                value: params.normal_neighbours as f64,
                why: "a plane fit needs at least 3 neighbours",
            });
        }
        if !(params.normal_radius_m > 0.0) {
            return Err(RegisterError::InvalidParameter {
                name: "normal_radius_m",
                value: params.normal_radius_m as f64,
                why: "must be > 0",
            });
        }
        let points = stored::finite_points(map);
        if points.is_empty() {
            return Err(RegisterError::EmptyMap { total: map.len() });
        }
        let needed = params.min_normal_neighbours.max(3);
        if points.len() < needed {
            return Err(RegisterError::MapTooSmall {
                finite: points.len(),
                needed,
            });
        }
        let tree = ImmutableKdTree::new_from_slice(&points);

        let k = params.normal_neighbours.max(GRAPH_K + 1).min(points.len());
        let r2 = params.normal_radius_m * params.normal_radius_m;
        let mut normals = vec![[0.0f32; 3]; points.len()];
        let mut normal_ok = vec![false; points.len()];
        let mut graph = vec![[0u32; GRAPH_K]; points.len()];
        let mut stats = NormalStats::default();
        // One exact k-NN query per point gives both the normal's neighbourhood and the graph
        // links; the cell list answers almost all of them, the k-d tree the rest.
        let cells = CellKnn::build(&points, knn_cell_size(&points, &tree, k));
        let mut neigh = Vec::with_capacity(params.normal_neighbours);
        let mut best = Vec::with_capacity(k);
        let mut fallback = Vec::new();
        cells.for_each_knn(k, &mut best, |i, knn| {
            let knn = match knn {
                Some(knn) => knn,
                None => {
                    fallback.clear();
                    let kk = NonZeroUsize::new(k).unwrap_or(NonZeroUsize::MIN);
                    fallback.extend(
                        tree.nearest_n::<SquaredEuclidean>(&points[i], kk)
                            .into_iter()
                            .map(|nn| (nn.distance, nn.item as u32)),
                    );
                    &fallback
                }
            };
            neigh.clear();
            let mut links = [i as u32; GRAPH_K];
            let mut nl = 0;
            for (rank, &(d2, j)) in knn.iter().enumerate() {
                if rank < params.normal_neighbours && d2 <= r2 {
                    neigh.push(points[j as usize]);
                }
                if j as usize != i && nl < GRAPH_K {
                    links[nl] = j;
                    nl += 1;
                }
            }
            graph[i] = links;
            let (mut n, mut q) = pca_normal(
                &neigh,
                params.min_normal_neighbours,
                params.max_surface_variation,
            );
            if q == NormalQuality::NotPlanar {
                (n, q) = refit_on_one_face(
                    &points[i],
                    &n,
                    &mut neigh,
                    params.min_normal_neighbours,
                    params.max_surface_variation,
                );
            }
            match q {
                NormalQuality::Good => stats.good += 1,
                NormalQuality::TooFewNeighbours => stats.too_few_neighbours += 1,
                NormalQuality::Collinear => stats.collinear += 1,
                NormalQuality::NotPlanar => stats.not_planar += 1,
            }
            normals[i] = n;
            normal_ok[i] = q == NormalQuality::Good;
        });
        // Every point is a site, as in the k-d tree: a source point whose nearest map point
        // has no usable normal (an edge, a corner) is dropped by point-to-plane rather than
        // matched to the nearest planar point, which may lie on the perpendicular face.
        let grid = params
            .grid
            .and_then(|g| NearestGrid::build(&points, |_| true, &g));
        let mut index = MapIndex {
            dropped_non_finite: map.len() - points.len(),
            points,
            normals,
            normal_ok,
            oriented: Vec::new(),
            partner: Vec::new(),
            tree,
            grid,
            graph,
            stats,
        };
        (index.oriented, index.partner) = facing::orient_thin_faces(&mut index);
        Ok(index)
    }

    /// Finite map points indexed.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn point(&self, i: usize) -> [f32; 3] {
        self.points[i]
    }

    /// Unit normal of map point `i` and whether it is usable. Its sign is arbitrary unless
    /// [`MapIndex::is_oriented`], then it points to the free side.
    pub fn normal(&self, i: usize) -> ([f32; 3], bool) {
        (self.normals[i], self.normal_ok[i])
    }

    /// Whether the normal of map point `i` points to its free side (a face of a thin
    /// structure whose other face is also in the map).
    pub fn is_oriented(&self, i: usize) -> bool {
        self.oriented[i]
    }

    /// Map points whose normal is oriented to their free side.
    pub fn oriented_count(&self) -> usize {
        self.oriented.iter().filter(|&&o| o).count()
    }

    /// Can a sensor at `sensor` (MAP) see map point `i`? False only for an oriented face
    /// turned away from it.
    #[inline]
    pub fn faces(&self, i: usize, sensor: &[f64; 3]) -> bool {
        if !self.oriented[i] {
            return true;
        }
        let (p, n) = (self.points[i], self.normals[i]);
        (0..3)
            .map(|a| n[a] as f64 * (sensor[a] - p[a] as f64))
            .sum::<f64>()
            > 0.0
    }

    pub fn normal_stats(&self) -> NormalStats {
        self.stats
    }

    /// Map points dropped because a coordinate was NaN or infinite.
    pub fn dropped_non_finite(&self) -> usize {
        self.dropped_non_finite
    }

    pub fn grid(&self) -> Option<&NearestGrid> {
        self.grid.as_ref()
    }

    /// Nearest map point by the grid, refined by greedy descent on the neighbour graph (move
    /// to a neighbour while one is closer to `q`): (index, squared distance). Exact on
    /// connected surfaces in practice, approximate in general; `None` without a grid, outside
    /// it, or beyond its padding.
    #[inline]
    pub fn nearest_fast(&self, q: &[f32; 3]) -> Option<(usize, f32)> {
        let (j, _) = self.grid.as_ref()?.nearest_of_8(q, &self.points)?;
        Some(self.descend(j, q, |_| true))
    }

    /// [`Self::nearest_fast`] from the single grid cell's candidate: cheaper, but on a thin
    /// structure it more often starts (and stays) on the wrong face.
    #[inline]
    pub(crate) fn nearest_coarse(&self, q: &[f32; 3]) -> Option<(usize, f32)> {
        let j = self.grid.as_ref()?.nearest(q)?;
        Some(self.descend(j, q, |_| true))
    }

    /// Greedy descent on the neighbour graph from map point `j` towards `q`: move to a
    /// neighbour that `accept`s while one is closer. (index, squared distance.) Bounded:
    /// each step strictly decreases the distance; 16 steps cover ~16 map spacings.
    #[inline]
    pub(crate) fn descend(
        &self,
        mut j: u32,
        q: &[f32; 3],
        accept: impl Fn(usize) -> bool,
    ) -> (usize, f32) {
        let d =
            |p: &[f32; 3]| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
        let mut d2 = d(&self.points[j as usize]);
        for _ in 0..16 {
            let mut moved = false;
            for &n in &self.graph[j as usize] {
                let dn = d(&self.points[n as usize]);
                if dn < d2 && accept(n as usize) {
                    d2 = dn;
                    j = n;
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        (j as usize, d2)
    }

    /// The map point a sensor at `sensor` (MAP) sees nearest to `q`, given `q`'s nearest map
    /// point `j`: `j` itself unless it is an oriented face turned away from the sensor; then
    /// the nearest point of the structure's other face, by a descent from `j`'s partner over
    /// points that face the sensor. `None` if there is none. (Dropping the back-facing match
    /// instead would drop exactly the points that pull a frame slid into a board back out.)
    #[inline]
    pub fn visible(&self, j: usize, q: &[f32; 3], sensor: &[f64; 3]) -> Option<usize> {
        if self.faces(j, sensor) {
            return Some(j);
        }
        let k = self.partner[j];
        if k == facing::NO_PARTNER || !self.faces(k as usize, sensor) {
            return None;
        }
        Some(self.descend(k, q, |n| self.faces(n, sensor)).0)
    }

    /// Exact nearest map point: (index, squared distance).
    #[inline]
    pub fn nearest_exact(&self, q: &[f32; 3]) -> (usize, f32) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(q);
        (nn.item as usize, nn.distance)
    }
}

/// A thin structure sampled about as densely as it is thick (a 2 cm shelf board, a 4 cm table
/// top) puts points of its other face among the nearest neighbours, and the plane fit fails
/// although the first fit's normal is about right. Refits on the neighbours that lie on this
/// point's face (offset along that normal at most 0.3 of their distance); a corner or an edge
/// has too few such neighbours and stays not planar.
fn refit_on_one_face(
    p: &[f32; 3],
    n: &[f32; 3],
    neigh: &mut Vec<[f32; 3]>,
    min_neighbours: usize,
    max_variation: f64,
) -> ([f32; 3], NormalQuality) {
    neigh.retain(|q| {
        let d = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
        let along = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
        along.abs() <= 0.3 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    });
    match pca_normal(neigh, min_neighbours, max_variation) {
        (n, NormalQuality::Good) => (n, NormalQuality::Good),
        (n, _) => (n, NormalQuality::NotPlanar),
    }
}

/// Cell edge for the k-NN cell list: the median k-th neighbour distance of a sample of map
/// points (by the k-d tree), so that the 3x3x3 block around a point usually certifies its k
/// nearest neighbours while scanning few points. Only speed depends on it, never the answer.
fn knn_cell_size(points: &[[f32; 3]], tree: &ImmutableKdTree<f32, 3>, k: usize) -> f32 {
    const SAMPLES: usize = 512;
    let Some(kk) = NonZeroUsize::new(k) else {
        return 0.0;
    };
    let step = (points.len() / SAMPLES).max(1);
    let mut dk: Vec<f32> = points
        .iter()
        .step_by(step)
        .filter_map(|p| {
            let nn = tree.nearest_n::<SquaredEuclidean>(p, kk);
            nn.last().map(|n| n.distance.sqrt())
        })
        .collect();
    if dk.is_empty() {
        return 0.0;
    }
    let mid = dk.len() / 2;
    *dk.select_nth_unstable_by(mid, f32::total_cmp).1 * KNN_CELL_FACTOR
}

/// Cell edge over the median k-th neighbour distance: at 1.4 the 3x3x3 block certifies every
/// point of the 1M-point benchmark map (at 1.0 most need the 5x5x5 block) scanning ~75 points.
const KNN_CELL_FACTOR: f32 = 1.4;

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::Point;

    /// The build as it was before the cell list: one kiddo `nearest_n` per point.
    fn kiddo_reference(
        points: &[[f32; 3]],
        p: &MapIndexParams,
    ) -> (Vec<[f32; 3]>, Vec<bool>, Vec<[u32; GRAPH_K]>) {
        let tree = ImmutableKdTree::new_from_slice(points);
        let k = NonZeroUsize::new(p.normal_neighbours.max(GRAPH_K + 1).min(points.len())).unwrap();
        let r2 = p.normal_radius_m * p.normal_radius_m;
        let (mut normals, mut ok, mut graph) = (Vec::new(), Vec::new(), Vec::new());
        for (i, q) in points.iter().enumerate() {
            let mut neigh = Vec::new();
            let mut links = [i as u32; GRAPH_K];
            let mut nl = 0;
            for (rank, nn) in tree.nearest_n::<SquaredEuclidean>(q, k).iter().enumerate() {
                if rank < p.normal_neighbours && nn.distance <= r2 {
                    neigh.push(points[nn.item as usize]);
                }
                if nn.item as usize != i && nl < GRAPH_K {
                    links[nl] = nn.item as u32;
                    nl += 1;
                }
            }
            let (mut n, mut quality) =
                pca_normal(&neigh, p.min_normal_neighbours, p.max_surface_variation);
            if quality == NormalQuality::NotPlanar {
                (n, quality) = refit_on_one_face(
                    q,
                    &n,
                    &mut neigh,
                    p.min_normal_neighbours,
                    p.max_surface_variation,
                );
            }
            normals.push(n);
            ok.push(quality == NormalQuality::Good);
            graph.push(links);
        }
        (normals, ok, graph)
    }

    #[test]
    fn normals_and_graph_equal_the_kiddo_build() {
        // A noisy room-like surface: a floor, two walls and a box, sampled unevenly, plus a
        // few stray points (they take the k-d tree fallback).
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut pts = Vec::new();
        for i in 0..6000 {
            let (u, v, n) = (rnd() * 1.5, rnd() * 1.2, (rnd() - 0.5) * 0.003);
            pts.push(match i % 4 {
                0 => [u, v, n],
                1 => [u, n, v],
                2 => [n, v, u * 0.8],
                _ => [0.5 + u * 0.2, 0.4 + n, v * 0.3],
            });
        }
        pts.extend([[4.0, 4.0, 4.0], [-2.0, 0.3, 0.2], [0.7, 0.6, 3.0]]);
        let cloud =
            PointCloud::from_points(pts.iter().map(|p| Point::new(p[0], p[1], p[2])).collect());
        for params in [
            MapIndexParams::default(),
            MapIndexParams {
                normal_neighbours: 20,
                normal_radius_m: 0.05,
                grid: None,
                ..MapIndexParams::default()
            },
        ] {
            let idx = MapIndex::build(&cloud, &params).unwrap();
            let (normals, ok, graph) = kiddo_reference(&pts, &params);
            let mut good = 0;
            for i in 0..pts.len() {
                assert_eq!(idx.normal_ok[i], ok[i], "point {i}");
                assert_eq!(idx.graph[i], graph[i], "point {i}");
                if ok[i] {
                    good += 1;
                    let dot: f32 = (0..3).map(|a| idx.normals[i][a] * normals[i][a]).sum();
                    // Same neighbours; only the summation order may differ.
                    assert!(dot.abs() > 1.0 - 1e-6, "point {i}: {dot}");
                }
            }
            assert!(good > pts.len() / 2, "{good}");
            let s = idx.normal_stats();
            assert_eq!(s.good, good);
            assert_eq!(
                s.good + s.too_few_neighbours + s.collinear + s.not_planar,
                pts.len()
            );
        }
    }
}
