//! The prior map, indexed once at startup: points, PCA normals, a k-d tree and the dense
//! nearest-point grid.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use maploc_geom::cloud::is_finite;
use maploc_geom::PointCloud;
use serde::{Deserialize, Serialize};
use std::num::NonZeroUsize;

use crate::error::RegisterError;
use crate::grid::{GridParams, NearestGrid};
use crate::normals::{pca_normal, NormalQuality};

/// How the map is indexed.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapIndexParams {
    /// Neighbours (k nearest, the point included) for each normal.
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
        let points: Vec<[f32; 3]> = map
            .points
            .iter()
            .filter(|p| is_finite(p))
            .map(|p| [p.x, p.y, p.z])
            .collect();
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

        let k = NonZeroUsize::new(params.normal_neighbours.min(points.len()))
            .unwrap_or(NonZeroUsize::MIN);
        let r2 = params.normal_radius_m * params.normal_radius_m;
        let mut neigh = Vec::with_capacity(k.get());
        let mut normals = Vec::with_capacity(points.len());
        let mut normal_ok = Vec::with_capacity(points.len());
        let mut stats = NormalStats::default();
        let mut graph = Vec::with_capacity(points.len());
        let k = NonZeroUsize::new(k.get().max(GRAPH_K + 1).min(points.len())).unwrap_or(k);
        for (i, p) in points.iter().enumerate() {
            neigh.clear();
            let mut links = [i as u32; GRAPH_K];
            let mut nl = 0;
            for (rank, nn) in tree
                .nearest_n::<SquaredEuclidean>(p, k)
                .into_iter()
                .enumerate()
            {
                if rank < params.normal_neighbours && nn.distance <= r2 {
                    neigh.push(points[nn.item as usize]);
                }
                if nn.item as usize != i && nl < GRAPH_K {
                    links[nl] = nn.item as u32;
                    nl += 1;
                }
            }
            graph.push(links);
            let (n, q) = pca_normal(
                &neigh,
                params.min_normal_neighbours,
                params.max_surface_variation,
            );
            match q {
                NormalQuality::Good => stats.good += 1,
                NormalQuality::TooFewNeighbours => stats.too_few_neighbours += 1,
                NormalQuality::Collinear => stats.collinear += 1,
                NormalQuality::NotPlanar => stats.not_planar += 1,
            }
            normals.push(n);
            normal_ok.push(q == NormalQuality::Good);
        }
        // Every point is a site, as in the k-d tree: a source point whose nearest map point
        // has no usable normal (an edge, a corner) is dropped by point-to-plane rather than
        // matched to the nearest planar point, which may lie on the perpendicular face.
        let grid = params
            .grid
            .and_then(|g| NearestGrid::build(&points, |_| true, &g));
        Ok(MapIndex {
            dropped_non_finite: map.len() - points.len(),
            points,
            normals,
            normal_ok,
            tree,
            grid,
            graph,
            stats,
        })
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

    /// Unit normal of map point `i` (sign arbitrary) and whether it is usable.
    pub fn normal(&self, i: usize) -> ([f32; 3], bool) {
        (self.normals[i], self.normal_ok[i])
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
        let (mut j, mut d2) = self.grid.as_ref()?.nearest_of_8(q, &self.points)?;
        // Bounded: each step strictly decreases the distance; 16 steps cover ~16 map spacings.
        for _ in 0..16 {
            let mut moved = false;
            for &n in &self.graph[j as usize] {
                let p = self.points[n as usize];
                let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                if d < d2 {
                    d2 = d;
                    j = n;
                    moved = true;
                }
            }
            if !moved {
                break;
            }
        }
        Some((j as usize, d2))
    }

    /// Exact nearest map point: (index, squared distance).
    #[inline]
    pub fn nearest_exact(&self, q: &[f32; 3]) -> (usize, f32) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(q);
        (nn.item as usize, nn.distance)
    }
}
