//! The correspondence search: which map point a moved source point pairs with.
//!
//! The nearest map point comes from the k-d tree (exact) or the map's dense nearest-point
//! grid refined by a descent on its neighbour graph ([`MapIndex::nearest_fast`]). For the
//! point-to-plane factor and the diagnostics, a map face turned away from the sensor is
//! replaced by the nearest point of the face it sees ([`MapIndex::visible`]), and in the
//! sampled iterations a pair also needs compatible normals. At full resolution, once the
//! steps are small, each point's descent starts from its previous map point ([`WarmLinks`]).

use maploc_geom::Vector6;
use nalgebra::Vector3;

use super::factor::Factor;
use super::rigid::{f32s, v3, Rt};
use crate::map_index::MapIndex;
#[cfg(doc)]
use crate::params::IcpParams;
use crate::params::Search;

/// The nearest map point of a moved source point (`None`: outside the grid).
#[inline]
pub(super) fn nearest(map: &MapIndex, search: Search, q: &[f32; 3]) -> Option<usize> {
    match search {
        Search::KdTree => Some(map.nearest_exact(q).0),
        Search::VoxelLookup => map.nearest_fast(q).map(|(i, _)| i),
    }
}

/// The search from one pose of the estimate.
pub(super) struct Matcher<'a> {
    pub map: &'a MapIndex,
    pub search: Search,
    pub rt: Rt,
    /// The sensor's position in MAP under `rt`: back-facing map points are not matched.
    sensor: [f64; 3],
    /// Whether back faces are culled ([`IcpParams::cull_back_faces_at_final_gate`]).
    cull: bool,
}

impl<'a> Matcher<'a> {
    /// `sensor_in_source`: the cloud's viewpoint; `cull`: replace back-facing map points by
    /// the face the sensor sees.
    pub fn new(
        map: &'a MapIndex,
        search: Search,
        rt: Rt,
        sensor_in_source: &[f32; 3],
        cull: bool,
    ) -> Self {
        Matcher {
            map,
            search,
            rt,
            sensor: rt.apply(sensor_in_source).into(),
            cull,
        }
    }

    /// The visible map point standing for map point `j` seen from the sensor (`j` itself
    /// when not culling).
    #[inline]
    pub fn visible(&self, j: usize, q: &[f32; 3]) -> Option<usize> {
        if self.cull {
            self.map.visible(j, q, &self.sensor)
        } else {
            Some(j)
        }
    }

    /// The pair of a sampled source point `s` for `factor`: the moved point and its map point.
    /// Point-to-plane pairs are visible and, given the source normal, within `min_normal_cos`
    /// of the map normal; the coarse point-to-point residual takes the nearest point as it is.
    #[inline]
    pub fn pair(
        &self,
        s: &[f32; 3],
        factor: Factor,
        source_normal: Option<[f32; 3]>,
        min_normal_cos: f64,
    ) -> Option<(Vector3<f64>, usize)> {
        let q = self.rt.apply(s);
        let qf = f32s(&q);
        let j = nearest(self.map, self.search, &qf)?;
        if factor == Factor::PointToPoint {
            return Some((q, j));
        }
        let j = self.visible(j, &qf)?;
        if let Some(ns) = source_normal {
            let m = v3(&self.map.normals[j]);
            let c = (self.rt.r * v3(&ns)).dot(&m);
            // An unoriented map normal has no side: either sign agrees.
            let c = if self.map.oriented[j] { c } else { c.abs() };
            if c < min_normal_cos {
                return None;
            }
        }
        Some((q, j))
    }
}

/// No correspondence in [`WarmLinks`].
const NO_LINK: u32 = u32::MAX;

/// Largest step (rad, m) after which the next iteration may start each point's
/// correspondence search from its previous map point: 0.1 deg moves a point at 3 m by 5 mm.
const WARM_MAX_ROTATION: f64 = 0.1 * std::f64::consts::PI / 180.0;
const WARM_MAX_TRANSLATION: f64 = 0.005;

/// The map point matched by each finite source point in the previous full-resolution
/// iteration: once the steps are small, consecutive poses differ by millimetres, and the
/// graph descent from there takes a step or two instead of the 8 grid cells. After a large
/// step the cold lookup is needed: the graph does not connect separate surfaces.
pub(super) struct WarmLinks {
    links: Vec<u32>,
    /// A full-resolution iteration of this run filled `links`.
    filled: bool,
    /// The last step was small enough to start from them.
    small_step: bool,
    /// `links` hold the final pose's matches up to a small last step (this run's last
    /// iteration was at full resolution and moved little): the diagnostics start from them.
    fresh: bool,
}

impl WarmLinks {
    pub fn with_capacity(points: usize) -> Self {
        WarmLinks {
            links: Vec::with_capacity(points),
            filled: false,
            small_step: false,
            fresh: false,
        }
    }

    /// A new run: nothing to start from.
    pub fn start_run(&mut self) {
        self.filled = false;
        self.small_step = false;
        self.fresh = false;
    }

    /// Drops the freshness before an iteration moves the estimate.
    pub fn begin_iteration(&mut self) {
        self.fresh = false;
    }

    /// Whether this full-resolution pass starts from the links; if not, they are refilled.
    pub fn begin_pass(&mut self, search: Search) -> bool {
        let warm = self.filled && self.small_step && search == Search::VoxelLookup;
        if !warm {
            self.links.clear();
        }
        warm
    }

    /// The nearest map point of finite source point `k`, moved to `q`: from its link when
    /// `warm`, else the cold search.
    #[inline]
    pub fn nearest(
        &self,
        k: usize,
        warm: bool,
        map: &MapIndex,
        search: Search,
        q: &[f32; 3],
    ) -> Option<usize> {
        match warm.then(|| self.links.get(k).copied()).flatten() {
            Some(l) if l != NO_LINK => Some(map.descend(l, q, |_| true).0),
            _ => nearest(map, search, q),
        }
    }

    /// Stores the map point of finite source point `k` (in order) for the next pass.
    #[inline]
    pub fn record(&mut self, k: usize, warm: bool, j: Option<usize>) {
        let l = j.map_or(NO_LINK, |j| j as u32);
        if warm {
            self.links[k] = l;
        } else {
            self.links.push(l);
        }
    }

    pub fn end_pass(&mut self) {
        self.filled = true;
    }

    /// After the step `delta` (rotation first); `filled_by_grid`: this iteration's pass
    /// filled the links with the grid's search.
    pub fn after_step(&mut self, delta: &Vector6, filled_by_grid: bool) {
        self.small_step = Vector3::new(delta[0], delta[1], delta[2]).norm() < WARM_MAX_ROTATION
            && Vector3::new(delta[3], delta[4], delta[5]).norm() < WARM_MAX_TRANSLATION;
        self.fresh = filled_by_grid && self.small_step;
    }

    /// Whether the diagnostics over `finite` points may start from the links.
    pub fn fresh_for(&self, finite: usize) -> bool {
        self.fresh && self.links.len() == finite
    }
}
