//! Exact k nearest neighbours of every map point by a cell list, for the map index build.
//!
//! Map points are roughly evenly spaced surface samples, so binning them into cubic cells about
//! as large as the typical k-th neighbour distance and scanning the cells around a point finds
//! its k nearest neighbours with a few dozen distance evaluations, in cache-friendly order and
//! without allocation (a k-d tree query costs a descent and, in kiddo 5, a `Vec` per call).
//!
//! The answer is exact, not approximate: it is accepted only when the k-th distance is within
//! the distance from the query to the boundary of the scanned block of cells (nothing outside
//! the block can then be closer). Otherwise the block is widened once, and if that is still not
//! enough (isolated points, much sparser regions) the query is reported as uncertified and the
//! caller answers it with the k-d tree.

/// Points sorted by cell, with each cell's range.
pub(crate) struct CellKnn {
    origin: [f32; 3],
    cell: f32,
    inv_cell: f32,
    dims: [usize; 3],
    /// `start[c]..start[c + 1]` are cell `c`'s entries of `sorted` / `ids` (x fastest).
    start: Vec<u32>,
    sorted: Vec<[f32; 3]>,
    ids: Vec<u32>,
    /// Absolute slack on the certification margin for f32 rounding of the cell geometry, m.
    slack: f32,
}

/// Largest block half-width (in cells) scanned before giving up: 1 = 3x3x3, 2 = 5x5x5.
const MAX_REACH: usize = 2;

/// Cells allowed per point for the start table (4 bytes each): bounds the temporary memory.
const CELLS_PER_POINT: usize = 8;

impl CellKnn {
    /// Bins `points` into cubes of edge `cell` m (grown when the bounding box would need more
    /// than [`CELLS_PER_POINT`] cells per point). `points` must be finite.
    pub(crate) fn build(points: &[[f32; 3]], cell: f32) -> CellKnn {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        let mut max_abs = 0f32;
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
                max_abs = max_abs.max(p[a].abs());
            }
        }
        if points.is_empty() {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let extent: [f64; 3] = std::array::from_fn(|a| (hi[a] - lo[a]) as f64);
        let max_extent = extent.iter().copied().fold(0.0, f64::max);
        let mut cell = cell as f64;
        if !(cell > 0.0 && cell.is_finite()) {
            // All neighbours coincide (duplicates) or no estimate: any cell is exact.
            cell = (max_extent / (points.len().max(1) as f64).cbrt()).max(1e-3);
        }
        let dims_for = |c: f64| -> [usize; 3] {
            std::array::from_fn(|a| (extent[a] / c).floor() as usize + 1)
        };
        let bound = (CELLS_PER_POINT * points.len()).max(1 << 16);
        let mut dims = dims_for(cell);
        while dims.iter().product::<usize>() > bound {
            let ratio = dims.iter().product::<usize>() as f64 / bound as f64;
            cell *= ratio.cbrt().max(1.01);
            dims = dims_for(cell);
        }
        let cell = cell as f32;
        let mut list = CellKnn {
            origin: lo,
            cell,
            inv_cell: 1.0 / cell,
            dims,
            start: vec![0; dims.iter().product::<usize>() + 1],
            sorted: Vec::with_capacity(points.len()),
            ids: vec![0; points.len()],
            slack: 1e-3 * cell + 8.0 * f32::EPSILON * max_abs,
        };
        // Counting sort by cell.
        let keys: Vec<u32> = points
            .iter()
            .map(|p| list.linear(list.cell_coords(p)) as u32)
            .collect();
        for &k in &keys {
            list.start[k as usize + 1] += 1;
        }
        for c in 1..list.start.len() {
            list.start[c] += list.start[c - 1];
        }
        let mut fill = list.start.clone();
        for (i, &k) in keys.iter().enumerate() {
            let slot = &mut fill[k as usize];
            list.ids[*slot as usize] = i as u32;
            *slot += 1;
        }
        list.sorted
            .extend(list.ids.iter().map(|&i| points[i as usize]));
        list
    }

    /// Cell edge actually used, m.
    #[cfg(test)]
    pub(crate) fn cell(&self) -> f32 {
        self.cell
    }

    #[inline]
    fn cell_coords(&self, p: &[f32; 3]) -> [usize; 3] {
        std::array::from_fn(|a| {
            (((p[a] - self.origin[a]) * self.inv_cell).max(0.0) as usize).min(self.dims[a] - 1)
        })
    }

    #[inline]
    fn linear(&self, c: [usize; 3]) -> usize {
        c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2])
    }

    /// Calls `visit(i, knn)` for every point `i`, in cell order: `knn` is `Some` of the
    /// `min(k, n)` nearest points (the point itself included) as `(squared distance, index)`
    /// ascending, ties by index, or `None` when the cell list could not certify the answer.
    /// `best` is the caller's reusable buffer.
    pub(crate) fn for_each_knn(
        &self,
        k: usize,
        best: &mut Vec<(f32, u32)>,
        mut visit: impl FnMut(usize, Option<&[(f32, u32)]>),
    ) {
        let k = k.min(self.sorted.len());
        for (&id, q) in self.ids.iter().zip(&self.sorted) {
            let c = self.cell_coords(q);
            let mut done = false;
            for reach in 1..=MAX_REACH {
                let margin = self.scan(q, c, reach, k, best);
                if best.len() == k && best.last().is_none_or(|b| b.0 <= margin * margin) {
                    done = true;
                    break;
                }
            }
            visit(id as usize, done.then_some(best.as_slice()));
        }
    }

    /// The k nearest among the cells within `reach` of cell `c` into `best`; returns the
    /// distance from `q` to the block's boundary (infinite on sides at the grid's edge, where
    /// there are no points), less the rounding slack.
    fn scan(
        &self,
        q: &[f32; 3],
        c: [usize; 3],
        reach: usize,
        k: usize,
        best: &mut Vec<(f32, u32)>,
    ) -> f32 {
        best.clear();
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        let mut margin = f32::INFINITY;
        for a in 0..3 {
            lo[a] = c[a].saturating_sub(reach);
            hi[a] = (c[a] + reach).min(self.dims[a] - 1);
            if c[a] >= reach {
                margin = margin.min(q[a] - (self.origin[a] + lo[a] as f32 * self.cell));
            }
            if c[a] + reach < self.dims[a] {
                margin = margin.min(self.origin[a] + (hi[a] + 1) as f32 * self.cell - q[a]);
            }
        }
        // Rows nearest first (0, -1, +1, -2, +2): the k best fill with near points early and
        // most later candidates fail the first comparison.
        let order = |a: usize| {
            (0..=2 * reach).filter_map(move |j| {
                let off = if j % 2 == 0 { j / 2 } else { j.div_ceil(2) };
                let v = if j % 2 == 0 {
                    c[a].checked_add(off)
                } else {
                    c[a].checked_sub(off)
                }?;
                (v >= lo[a] && v <= hi[a]).then_some(v)
            })
        };
        for z in order(2) {
            for y in order(1) {
                let row = self.dims[0] * (y + self.dims[1] * z);
                let from = self.start[row + lo[0]] as usize;
                let to = self.start[row + hi[0] + 1] as usize;
                for (p, &id) in self.sorted[from..to].iter().zip(&self.ids[from..to]) {
                    let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    insert(best, k, (d, id));
                }
            }
        }
        (margin - self.slack).max(0.0)
    }
}

/// Inserts `cand` into the ascending `best` (at most `k` long), ordered by distance then index.
#[inline]
fn insert(best: &mut Vec<(f32, u32)>, k: usize, cand: (f32, u32)) {
    let less = |a: &(f32, u32), b: &(f32, u32)| a.0 < b.0 || (a.0 == b.0 && a.1 < b.1);
    if best.len() == k {
        match best.last() {
            Some(worst) if less(&cand, worst) => {
                best.pop();
            }
            _ => return,
        }
    }
    // Shift by hand: `Vec::insert` calls memmove, too slow for a few elements.
    best.push(cand);
    let mut pos = best.len() - 1;
    while pos > 0 && less(&cand, &best[pos - 1]) {
        best[pos] = best[pos - 1];
        pos -= 1;
    }
    best[pos] = cand;
}

#[cfg(test)]
mod tests {
    use super::*;
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use std::num::NonZeroUsize;

    struct Rng(u64);
    impl Rng {
        fn f(&mut self) -> f32 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn brute_knn(points: &[[f32; 3]], q: &[f32; 3], k: usize) -> Vec<(f32, u32)> {
        let mut all: Vec<(f32, u32)> = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                (d, i as u32)
            })
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(k);
        all
    }

    /// A noisy box surface (like a map) plus a uniform volume sprinkle and a few far outliers,
    /// so all three paths run: 3x3x3, 5x5x5 and uncertified.
    fn cloud(rng: &mut Rng) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for _ in 0..3000 {
            let (u, v) = (rng.f() * 2.0, rng.f() * 1.5);
            let n = (rng.f() - 0.5) * 0.004;
            pts.push(match pts.len() % 3 {
                0 => [u, v, n],
                1 => [u, n, v],
                _ => [n, u * 0.75, v],
            });
        }
        for _ in 0..300 {
            pts.push([rng.f() * 2.0, rng.f() * 1.5, rng.f() * 1.5]);
        }
        pts.extend([[5.0, 5.0, 5.0], [-3.0, 0.5, 0.5], [1.0, 9.0, -2.0]]);
        pts
    }

    #[test]
    fn certified_answers_equal_brute_force_and_kiddo() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let pts = cloud(&mut rng);
        let tree = ImmutableKdTree::new_from_slice(&pts);
        for (k, cell) in [(10, 0.04), (9, 0.02), (2, 0.1), (30, 0.05)] {
            let list = CellKnn::build(&pts, cell);
            let mut best = Vec::new();
            let (mut certified, mut uncertified, mut visited) = (0, 0, vec![false; pts.len()]);
            list.for_each_knn(k, &mut best, |i, knn| {
                assert!(!visited[i], "point {i} visited twice");
                visited[i] = true;
                let Some(knn) = knn else {
                    uncertified += 1;
                    return;
                };
                certified += 1;
                assert_eq!(
                    knn,
                    brute_knn(&pts, &pts[i], k).as_slice(),
                    "k {k}, point {i}"
                );
                let kd = tree.nearest_n::<SquaredEuclidean>(&pts[i], NonZeroUsize::new(k).unwrap());
                let mut a: Vec<u64> = kd.iter().map(|n| n.item).collect();
                let mut b: Vec<u64> = knn.iter().map(|n| n.1 as u64).collect();
                a.sort_unstable();
                b.sort_unstable();
                assert_eq!(a, b, "k {k}, point {i}: kiddo disagrees");
            });
            assert!(visited.iter().all(|&v| v));
            // The isolated outliers can never be certified; the surface mostly is.
            assert!(uncertified >= 3, "k {k}: {uncertified}");
            assert!(certified > pts.len() * 3 / 4, "k {k}: {certified}");
        }
    }

    #[test]
    fn tiny_and_degenerate_clouds() {
        // Fewer points than k, all coincident, and collinear (flat bounding box).
        let coincident = vec![[1.0f32, 2.0, 3.0]; 5];
        let line: Vec<[f32; 3]> = (0..50).map(|i| [i as f32 * 0.01, 0.0, 0.0]).collect();
        for (pts, cell) in [(&coincident, 0.0), (&line, 0.01), (&line, f32::NAN)] {
            let list = CellKnn::build(pts, cell);
            assert!(list.cell() > 0.0);
            let mut best = Vec::new();
            let mut seen = 0;
            list.for_each_knn(10, &mut best, |i, knn| {
                seen += 1;
                if let Some(knn) = knn {
                    assert_eq!(knn, brute_knn(pts, &pts[i], 10).as_slice());
                }
            });
            assert_eq!(seen, pts.len());
        }
    }

    #[test]
    fn insert_keeps_the_k_smallest_in_order() {
        let mut best = Vec::new();
        for (d, i) in [(3.0, 0), (1.0, 1), (2.0, 2), (1.0, 0), (0.5, 9), (4.0, 3)] {
            insert(&mut best, 3, (d, i));
        }
        assert_eq!(best, vec![(0.5, 9), (1.0, 0), (1.0, 1)]);
    }
}
