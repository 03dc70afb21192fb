//! A dense grid holding, for every cell, the index of the map point nearest to it.
//!
//! Built once with an exact Euclidean distance transform that also tracks the nearest site
//! (Felzenszwalb and Huttenlocher's separable lower envelope of parabolas, one pass per axis),
//! so a correspondence query is one array read instead of a k-d tree descent.
//!
//! Approximation: every map point is snapped to its cell (the point nearest the cell centre
//! represents it), and a query returns the site nearest to the *centre* of the query's cell.
//! The returned point can therefore differ from the true nearest neighbour by up to about one
//! cell diagonal, mostly along the surface; point-to-plane residuals on locally flat surfaces
//! do not care. Cells farther than the padding from every site hold no point.
//!
//! Memory is bounded: if the padded bounding box needs more than `max_cells`, the cell grows
//! until it fits (4 bytes per cell resident, 8 during the build).

use serde::{Deserialize, Serialize};

/// Grid parameters.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridParams {
    /// Requested cell edge, m (grown if the box would need more than `max_cells`).
    pub cell_m: f32,
    /// Margin around the map's bounding box and largest distance stored, m. Keep it at least
    /// the largest correspondence gate (the schedule's start).
    pub padding_m: f32,
    pub max_cells: usize,
}

impl Default for GridParams {
    fn default() -> Self {
        GridParams {
            cell_m: 0.03,
            padding_m: 1.0,
            max_cells: 16_000_000,
        }
    }
}

pub(crate) const NONE: u32 = u32::MAX;

/// See the module docs.
#[derive(Clone, Debug)]
pub struct NearestGrid {
    pub(crate) origin: [f32; 3],
    pub(crate) cell: f32,
    inv_cell: f32,
    pub(crate) dims: [usize; 3],
    pub(crate) nearest: Vec<u32>,
}

impl NearestGrid {
    /// A grid from what [`crate::map_index::stored`] kept of one (checked there).
    pub(crate) fn from_parts(
        origin: [f32; 3],
        cell: f32,
        dims: [usize; 3],
        nearest: Vec<u32>,
    ) -> Self {
        NearestGrid {
            origin,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            nearest,
        }
    }

    /// Builds the grid over `points[i]` for every `i` with `is_site(i)`. Returns `None` when
    /// there is no site.
    pub fn build(
        points: &[[f32; 3]],
        is_site: impl Fn(usize) -> bool,
        params: &GridParams,
    ) -> Option<Self> {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut any = false;
        for (i, p) in points.iter().enumerate() {
            if !is_site(i) {
                continue;
            }
            any = true;
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        if !any {
            return None;
        }
        let pad = params.padding_m.max(0.0);
        let extent: [f64; 3] = std::array::from_fn(|a| (hi[a] - lo[a] + 2.0 * pad) as f64);
        let mut cell = params.cell_m.max(1e-4) as f64;
        let cells_for = |c: f64| -> [usize; 3] {
            std::array::from_fn(|a| ((extent[a] / c).ceil() as usize).max(1))
        };
        let mut dims = cells_for(cell);
        // Grow the cell until the grid fits the memory bound.
        while dims.iter().product::<usize>() > params.max_cells.max(1) {
            let ratio = dims.iter().product::<usize>() as f64 / params.max_cells.max(1) as f64;
            cell *= ratio.cbrt().max(1.01);
            dims = cells_for(cell);
        }
        let cell = cell as f32;
        let origin = [lo[0] - pad, lo[1] - pad, lo[2] - pad];
        let n = dims[0] * dims[1] * dims[2];
        let mut grid = NearestGrid {
            origin,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            nearest: vec![NONE; n],
        };

        // Squared distance in cell units; the site cells first hold the snapped point's
        // offset from the centre so the best representative wins.
        let mut dist = vec![f32::INFINITY; n];
        for (i, p) in points.iter().enumerate() {
            if !is_site(i) {
                continue;
            }
            let Some(c) = grid.cell_of(p) else { continue };
            let d: f32 = (0..3)
                .map(|a| {
                    let centre = grid.origin[a] + (grid.coord(c, a) as f32 + 0.5) * cell;
                    ((p[a] - centre) * grid.inv_cell).powi(2)
                })
                .sum();
            if d < dist[c] {
                dist[c] = d;
                grid.nearest[c] = i as u32;
            }
        }
        for d in dist.iter_mut() {
            if d.is_finite() {
                *d = 0.0;
            }
        }

        let limit = (pad * grid.inv_cell).powi(2);
        let max_len = dims.iter().copied().max().unwrap_or(1);
        let mut scratch = Scratch::new(max_len);
        let strides = [1, dims[0], dims[0] * dims[1]];
        for axis in 0..3 {
            let (o1, o2) = match axis {
                0 => (1, 2),
                1 => (0, 2),
                _ => (0, 1),
            };
            for b in 0..dims[o2] {
                for a in 0..dims[o1] {
                    let start = a * strides[o1] + b * strides[o2];
                    scratch.transform_line(
                        &mut dist,
                        &mut grid.nearest,
                        start,
                        strides[axis],
                        dims[axis],
                    );
                }
            }
            // A partial distance beyond the padding only grows in later passes and the cell
            // would be dropped anyway: removing it now leaves later lines fewer parabolas
            // (or none: those lines are skipped). Cells within the padding are unchanged.
            if axis < 2 {
                for d in dist.iter_mut() {
                    if !(*d <= limit) {
                        *d = f32::INFINITY;
                    }
                }
            }
        }
        for (d, idx) in dist.iter().zip(grid.nearest.iter_mut()) {
            if !(*d <= limit) {
                *idx = NONE;
            }
        }
        Some(grid)
    }

    fn coord(&self, c: usize, axis: usize) -> usize {
        match axis {
            0 => c % self.dims[0],
            1 => (c / self.dims[0]) % self.dims[1],
            _ => c / (self.dims[0] * self.dims[1]),
        }
    }

    /// Linear index of the cell containing `p`, if inside the grid.
    #[inline]
    fn cell_of(&self, p: &[f32; 3]) -> Option<usize> {
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let f = (p[a] - self.origin[a]) * self.inv_cell;
            // The negated comparison also rejects NaN.
            if !(f >= 0.0 && f < self.dims[a] as f32) {
                return None;
            }
            idx[a] = f as usize;
        }
        Some(idx[0] + self.dims[0] * (idx[1] + self.dims[1] * idx[2]))
    }

    /// Index of the map point nearest to the cell containing `p` (see the module docs), or
    /// `None` outside the grid or farther than the padding from the map.
    #[inline]
    pub fn nearest(&self, p: &[f32; 3]) -> Option<u32> {
        let c = self.cell_of(p)?;
        let i = self.nearest[c];
        (i != NONE).then_some(i)
    }

    /// The nearest of the candidates of the 8 cells whose centres surround `p` (index and
    /// squared distance to `p`). Much closer to the true nearest neighbour than the single
    /// cell's candidate on thin structures (a shelf board's two faces), for 8 reads of
    /// adjacent cells instead of one.
    #[inline]
    pub fn nearest_of_8(&self, p: &[f32; 3], points: &[[f32; 3]]) -> Option<(u32, f32)> {
        let mut base = [0usize; 3];
        let mut hi = [0usize; 3];
        for a in 0..3 {
            let f = (p[a] - self.origin[a]) * self.inv_cell - 0.5;
            if !(f >= -1.0 && f < self.dims[a] as f32) {
                return None;
            }
            // f in [-1, dims): the two cell layers around it, clamped to the grid.
            let lo = f.floor();
            base[a] = lo.max(0.0) as usize;
            hi[a] = ((lo + 1.0) as usize).min(self.dims[a] - 1);
        }
        let mut best: Option<(u32, f32)> = None;
        let mut last = NONE;
        for z in [base[2], hi[2]] {
            for y in [base[1], hi[1]] {
                let row = self.dims[0] * (y + self.dims[1] * z);
                for x in [base[0], hi[0]] {
                    let i = self.nearest[row + x];
                    if i == NONE || i == last {
                        continue;
                    }
                    last = i;
                    let q = points[i as usize];
                    let d2 = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2);
                    if best.is_none_or(|(_, b)| d2 < b) {
                        best = Some((i, d2));
                    }
                }
            }
        }
        best
    }

    /// Cell edge actually used, m.
    pub fn cell(&self) -> f32 {
        self.cell
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Resident size of the lookup table, bytes.
    pub fn memory_bytes(&self) -> usize {
        self.nearest.len() * std::mem::size_of::<u32>()
    }
}

/// Buffers for one 1D pass.
struct Scratch {
    f: Vec<f32>,
    feat: Vec<u32>,
    v: Vec<usize>,
    z: Vec<f64>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Scratch {
            f: vec![0.0; n],
            feat: vec![0; n],
            v: vec![0; n],
            z: vec![0.0; n + 1],
        }
    }

    /// 1D squared distance transform of one grid line (`len` cells from `start`, `stride`
    /// apart), carrying the nearest site along: lower envelope of the parabolas
    /// `(x - q)^2 + f(q)` over the finite `f(q)`.
    fn transform_line(
        &mut self,
        dist: &mut [f32],
        feat: &mut [u32],
        start: usize,
        stride: usize,
        len: usize,
    ) {
        let mut first = None;
        for q in 0..len {
            let i = start + q * stride;
            self.f[q] = dist[i];
            self.feat[q] = feat[i];
            if first.is_none() && self.f[q].is_finite() {
                first = Some(q);
            }
        }
        let Some(first) = first else { return };
        let (f, v, z) = (&self.f, &mut self.v, &mut self.z);
        let key = |q: usize| f[q] as f64 + (q * q) as f64;
        let mut k = 0usize;
        v[0] = first;
        z[0] = f64::NEG_INFINITY;
        z[1] = f64::INFINITY;
        for (q, fq) in f.iter().enumerate().take(len).skip(first + 1) {
            if !fq.is_finite() {
                continue;
            }
            let mut s;
            loop {
                let r = v[k];
                s = (key(q) - key(r)) / (2.0 * (q as f64 - r as f64));
                // z[0] is -inf, so k never underflows.
                if s <= z[k] {
                    k -= 1;
                } else {
                    break;
                }
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
        }
        let mut j = 0usize;
        for q in 0..len {
            while z[j + 1] < q as f64 {
                j += 1;
            }
            let r = v[j];
            let i = start + q * stride;
            let dq = q as f32 - r as f32;
            dist[i] = dq * dq + self.f[r];
            feat[i] = self.feat[r];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(points: &[[f32; 3]], q: &[f32; 3]) -> f32 {
        points
            .iter()
            .map(|p| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>())
            .fold(f32::INFINITY, f32::min)
            .sqrt()
    }

    #[test]
    fn nearest_matches_brute_force_within_a_cell_diagonal() {
        // A scattered deterministic set.
        let points: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                let t = i as f32;
                [
                    (t * 0.37).sin() * 2.0,
                    (t * 0.73).cos() * 1.5,
                    (t * 0.11).sin(),
                ]
            })
            .collect();
        let params = GridParams {
            cell_m: 0.05,
            padding_m: 0.5,
            max_cells: 10_000_000,
        };
        let g = NearestGrid::build(&points, |_| true, &params).unwrap();
        let diag = g.cell() * 3f32.sqrt();
        let mut checked = 0;
        for i in 0..2000 {
            let t = i as f32 * 0.01;
            let q = [
                (t * 1.3).sin() * 2.2,
                (t * 0.7).cos() * 1.7,
                (t * 2.1).sin() * 1.1,
            ];
            let Some(j) = g.nearest(&q) else {
                // Only allowed when truly far from the map.
                assert!(
                    brute(&points, &q) > 0.5 - diag,
                    "missing near the map at {q:?}"
                );
                continue;
            };
            let p = points[j as usize];
            let d = (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>().sqrt();
            assert!(
                d <= brute(&points, &q) + diag,
                "at {q:?}: {d} vs {}",
                brute(&points, &q)
            );
            checked += 1;
        }
        assert!(checked > 1000);
    }

    #[test]
    fn outside_and_nan_queries_find_nothing() {
        let points = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let g = NearestGrid::build(
            &points,
            |_| true,
            &GridParams {
                cell_m: 0.1,
                padding_m: 0.3,
                max_cells: 1_000_000,
            },
        )
        .unwrap();
        assert_eq!(g.nearest(&[0.05, 0.0, 0.0]), Some(0));
        assert_eq!(g.nearest(&[0.97, 0.02, 0.0]), Some(1));
        assert_eq!(g.nearest(&[5.0, 0.0, 0.0]), None);
        assert_eq!(g.nearest(&[f32::NAN, 0.0, 0.0]), None);
        // Inside the box but beyond the padding from both points.
        assert_eq!(g.nearest(&[0.5, 0.29, 0.29]), None);
    }

    #[test]
    fn memory_bound_grows_the_cell() {
        let points = [[0.0f32, 0.0, 0.0], [10.0, 10.0, 10.0]];
        let g = NearestGrid::build(
            &points,
            |_| true,
            &GridParams {
                cell_m: 0.01,
                padding_m: 0.0,
                max_cells: 1000,
            },
        )
        .unwrap();
        assert!(g.dims().iter().product::<usize>() <= 1000);
        assert!(g.cell() > 0.9);
        assert!(NearestGrid::build(&points, |_| false, &GridParams::default()).is_none());
    }
}
