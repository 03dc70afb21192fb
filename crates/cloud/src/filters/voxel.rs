//! Voxel-grid downsampling with the semantics of PCL 1.13 `pcl::VoxelGrid` (XYZ only).
//!
//! PCL behaviour matched:
//! - The voxel of a point is `floor(c * inv_leaf)` per axis, computed in **float32** with
//!   `inv_leaf = 1.0f32 / leaf` (PCL stores `inverse_leaf_size_` as `Eigen::Array4f`), so the
//!   grid is anchored at the world origin. Exact (f64) arithmetic puts points that lie just
//!   below a voxel boundary in a different voxel: on millimetre-quantized depth that changes
//!   the voxel count visibly, hence the f32 computation here.
//! - Non-finite points are skipped (PCL does so when `is_dense` is false).
//! - One output point per occupied voxel: the centroid of its points. (PCL sums in f32; we sum
//!   in f64, which differs from PCL by far less than 1e-5 m and is closer to the true mean.)
//! - Output order: PCL numbers voxels `(ix - minx) + (iy - miny) dx + (iz - minz) dx dy` over
//!   the bounding box and sorts by that number, i.e. lexicographically by `(iz, iy, ix)`. We
//!   sort by the same `(iz, iy, ix)` order.
//! - `min_points_per_voxel` (PCL `setMinimumPointsNumberPerVoxel`, default 0): voxels with
//!   fewer points produce no output point.
//! - The output is unorganized and keeps the input's viewpoint.
//!
//! Deliberate difference: PCL refuses to filter when `dx * dy * dz` over the bounding box
//! exceeds `i32::MAX` (it warns and returns the input unchanged, e.g. a 100 m map at 1 cm). We
//! have no such limit: voxels are keyed by their 3 indices, not by a dense box index. Where PCL
//! does filter, counts, centroids and order are the same.
//!
//! Implementation: one pass accumulates each point into its voxel through an open-addressing
//! hash table (consecutive points of an organized frame usually share a voxel, so the last key is
//! cached), then the occupied voxels are sorted. All buffers are kept between calls.

use maploc_geom::cloud::{is_finite, Point};
use maploc_geom::PointCloud;

/// Axis indices within +-2^20 pack into 21 bits each of a `u64` whose order is `(iz, iy, ix)`.
const AXIS_BITS: u32 = 21;
const AXIS_BIAS: i64 = 1 << (AXIS_BITS - 1);
#[cfg(test)]
const AXIS_MASK: u64 = (1 << AXIS_BITS) - 1;
/// Never a packed key: packed keys use 63 bits.
const EMPTY: u64 = u64::MAX;

#[derive(Copy, Clone, Debug)]
struct Accum {
    key: u64,
    sum: [f64; 3],
    count: u32,
}

/// Voxel-grid filter with reusable buffers. See the module documentation for the semantics.
#[derive(Clone, Debug)]
pub struct VoxelGrid {
    leaf: f32,
    inv_leaf: f32,
    min_points_per_voxel: u32,
    /// Hash table slots (packed keys) and the voxel each slot refers to; only the first
    /// `table_len` entries are in use for the current call.
    slots: Vec<u64>,
    slot_voxel: Vec<u32>,
    table_len: usize,
    voxels: Vec<Accum>,
    /// Fallback for indices beyond +-2^20 per axis: `(iz, iy, ix, point index)`.
    wide: Vec<(i64, i64, i64, u32)>,
}

impl VoxelGrid {
    /// A cubic voxel grid with edge `leaf` metres. A leaf that is not a positive finite number
    /// (or whose f32 inverse is not finite) makes [`VoxelGrid::apply`] copy the finite input
    /// points unchanged, as PCL does when it cannot filter; [`super::FilterChainParams::validate`]
    /// rejects such values in configuration.
    pub fn new(leaf: f32) -> Self {
        VoxelGrid {
            leaf,
            inv_leaf: 1.0f32 / leaf,
            min_points_per_voxel: 0,
            slots: Vec::new(),
            slot_voxel: Vec::new(),
            table_len: 0,
            voxels: Vec::new(),
            wide: Vec::new(),
        }
    }

    /// PCL `setMinimumPointsNumberPerVoxel`: voxels with fewer points are dropped (default 0).
    pub fn with_min_points_per_voxel(mut self, n: u32) -> Self {
        self.min_points_per_voxel = n;
        self
    }

    /// Edge length, metres.
    pub fn leaf(&self) -> f32 {
        self.leaf
    }

    fn leaf_is_valid(&self) -> bool {
        self.leaf.is_finite() && self.leaf > 0.0 && self.inv_leaf.is_finite()
    }

    /// PCL's voxel index of one coordinate: `floor(c * (1/leaf))` in f32.
    #[inline]
    fn axis_index(&self, c: f32) -> i64 {
        floor_to_i64(c * self.inv_leaf)
    }

    /// The voxel indices `(ix, iy, iz)` PCL assigns to `p` with this leaf.
    pub fn voxel_of(&self, p: &Point) -> [i64; 3] {
        [
            self.axis_index(p.x),
            self.axis_index(p.y),
            self.axis_index(p.z),
        ]
    }

    /// Sizes the buffers for inputs of up to `points` points, so that no later call allocates
    /// (a live stream must not allocate when a frame first has more voxels than any before).
    /// The table in use stays sized by the stream, so results are unchanged.
    pub fn reserve(&mut self, points: usize) {
        let slots = (points.max(16) * 2).next_power_of_two();
        if self.slots.len() < slots {
            self.slots.resize(slots, EMPTY);
            self.slot_voxel.resize(slots, 0);
        }
        self.voxels.reserve(points);
    }

    /// Downsamples `input` into `out` (cleared first, capacity kept): one centroid per occupied
    /// voxel, in PCL's order.
    pub fn apply(&mut self, input: &PointCloud, out: &mut PointCloud) {
        self.apply_masked(input, None, out);
    }

    /// [`Self::apply`] that also skips the points whose `skip` byte is non-zero (the edge
    /// filter's mask: the chain fuses NaN, edge and voxel steps into this one pass). Returns the
    /// number of points used (finite and not skipped).
    pub(crate) fn apply_masked(
        &mut self,
        input: &PointCloud,
        skip: Option<&[u8]>,
        out: &mut PointCloud,
    ) -> usize {
        out.points.clear();
        out.viewpoint = input.viewpoint;
        let pts = &input.points;
        let used = if !self.leaf_is_valid() {
            out.points.extend(
                pts.iter()
                    .enumerate()
                    .filter(|&(i, p)| is_finite(p) && skip.is_none_or(|s| s[i] == 0))
                    .map(|(_, p)| *p),
            );
            out.set_unorganized();
            return out.len();
        } else {
            let packed = match skip {
                None => self.accumulate_packed(pts, std::iter::repeat(0)),
                Some(s) => self.accumulate_packed(pts, s.iter().copied()),
            };
            match packed {
                Some(used) => used,
                None => self.accumulate_wide(pts, skip),
            }
        };
        // Packed keys sort as (iz, iy, ix): PCL's output order.
        self.voxels.sort_unstable_by_key(|a| a.key);
        let min = self.min_points_per_voxel;
        out.points
            .extend(self.voxels.iter().filter(|a| a.count >= min).map(centroid));
        out.set_unorganized();
        used
    }

    fn reset_table(&mut self, n_points: usize) {
        // Sized from the previous call's voxel count (frames of a stream are alike): the
        // smallest table that held it at <= 50 % load, so a steady stream never regrows; never
        // more slots than about twice the points. Grows when needed.
        let hint = self.voxels.len().max(16).min(n_points.max(16));
        let want = (hint * 2).next_power_of_two();
        self.table_len = want;
        if self.slots.len() < want {
            self.slots.resize(want, EMPTY);
            self.slot_voxel.resize(want, 0);
        }
        self.slots[..want].fill(EMPTY);
        self.voxels.clear();
    }

    /// Fast path: all indices within +-2^20 (e.g. +-10 km at 1 cm). Returns the number of
    /// points used, or `None` (having accumulated garbage that the caller discards) when some
    /// index is out of that range. Runs of consecutive points in one voxel (the common case in
    /// an organized frame) are summed in registers and hit the hash table once.
    fn accumulate_packed(
        &mut self,
        points: &[Point],
        skip: impl Iterator<Item = u8>,
    ) -> Option<usize> {
        self.reset_table(points.len());
        let mut run_key = EMPTY;
        let mut run = [0.0f64; 3];
        let mut run_n = 0u32;
        let mut used = 0;
        for (p, s) in points.iter().zip(skip) {
            if s != 0 {
                continue;
            }
            let key = match self.pack_fast(p) {
                Some(key) => key,
                None if !is_finite(p) => continue,
                None => return None,
            };
            if key != run_key {
                self.flush(run_key, run, run_n);
                (run_key, run, run_n) = (key, [0.0; 3], 0);
            }
            run[0] += p.x as f64;
            run[1] += p.y as f64;
            run[2] += p.z as f64;
            run_n += 1;
            used += 1;
        }
        self.flush(run_key, run, run_n);
        Some(used)
    }

    /// Adds a run of `n` points summing to `sum` to the voxel `key`.
    #[inline]
    fn flush(&mut self, key: u64, sum: [f64; 3], n: u32) {
        if n == 0 {
            return;
        }
        let id = self.find_or_insert(key);
        let a = &mut self.voxels[id];
        a.sum[0] += sum[0];
        a.sum[1] += sum[1];
        a.sum[2] += sum[2];
        a.count += n;
    }

    /// The packed key of `p`, for the hot loop: one range test in the float domain (which also
    /// rejects NaN and infinities), then plain conversions. `None` for points outside the
    /// packed range or not finite; the caller tells the two apart.
    #[inline]
    fn pack_fast(&self, p: &Point) -> Option<u64> {
        const LIM: f32 = AXIS_BIAS as f32;
        let s = [
            p.x * self.inv_leaf,
            p.y * self.inv_leaf,
            p.z * self.inv_leaf,
        ];
        let ok = (s[0] >= -LIM) & (s[0] < LIM) & (s[1] >= -LIM) & (s[1] < LIM);
        if !(ok & (s[2] >= -LIM) & (s[2] < LIM)) {
            return None;
        }
        let biased = |v: f32| {
            // SAFETY: -2^20 <= v < 2^20 (checked above), so v is finite and its truncation
            // fits an i32.
            let t: i32 = unsafe { v.to_int_unchecked() };
            // floor = truncation, minus one for negative non-integers (see floor_to_i64).
            (t - ((t as f32) > v) as i32 + AXIS_BIAS as i32) as u64
        };
        Some(biased(s[2]) << (2 * AXIS_BITS) | biased(s[1]) << AXIS_BITS | biased(s[0]))
    }

    /// Reference packing through [`Self::axis_index`], to test [`Self::pack_fast`] against.
    #[cfg(test)]
    fn pack(&self, p: &Point) -> Option<u64> {
        let biased = |c: f32| {
            let b = self.axis_index(c) + AXIS_BIAS;
            (0..(1i64 << AXIS_BITS)).contains(&b).then_some(b as u64)
        };
        let (x, y, z) = (biased(p.x)?, biased(p.y)?, biased(p.z)?);
        Some(z << (2 * AXIS_BITS) | y << AXIS_BITS | x)
    }

    #[inline]
    fn find_or_insert(&mut self, key: u64) -> usize {
        let mask = self.table_len - 1;
        // Fibonacci hashing of the packed key; linear probing.
        let mut i = (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & mask;
        loop {
            let k = self.slots[i];
            if k == key {
                return self.slot_voxel[i] as usize;
            }
            if k == EMPTY {
                let id = self.voxels.len();
                self.slots[i] = key;
                self.slot_voxel[i] = id as u32;
                self.voxels.push(Accum {
                    key,
                    sum: [0.0; 3],
                    count: 0,
                });
                if 2 * self.voxels.len() > self.table_len {
                    self.grow();
                }
                return id;
            }
            i = (i + 1) & mask;
        }
    }

    /// Doubles the table and re-inserts the voxels found so far (kept at <= 50 % load).
    fn grow(&mut self) {
        let want = self.table_len * 2;
        if self.slots.len() < want {
            self.slots.resize(want, EMPTY);
            self.slot_voxel.resize(want, 0);
        }
        self.table_len = want;
        self.slots[..want].fill(EMPTY);
        let mask = want - 1;
        for (id, a) in self.voxels.iter().enumerate() {
            let mut i = (a.key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 40) as usize & mask;
            while self.slots[i] != EMPTY {
                i = (i + 1) & mask;
            }
            self.slots[i] = a.key;
            self.slot_voxel[i] = id as u32;
        }
    }

    /// General path: sort the points by their full `(iz, iy, ix)` indices and sum each run.
    /// Accumulators get sequence numbers as keys, which preserves the sorted order.
    fn accumulate_wide(&mut self, points: &[Point], skip: Option<&[u8]>) -> usize {
        self.voxels.clear();
        self.wide.clear();
        for (i, p) in points.iter().enumerate() {
            if is_finite(p) && skip.is_none_or(|s| s[i] == 0) {
                let [ix, iy, iz] = self.voxel_of(p);
                self.wide.push((iz, iy, ix, i as u32));
            }
        }
        self.wide.sort_unstable();
        let mut prev = None;
        for &(iz, iy, ix, i) in &self.wide {
            if prev != Some((iz, iy, ix)) {
                prev = Some((iz, iy, ix));
                let key = self.voxels.len() as u64;
                self.voxels.push(Accum {
                    key,
                    sum: [0.0; 3],
                    count: 0,
                });
            }
            let p = &points[i as usize];
            let a = self.voxels.last_mut().expect("pushed above");
            a.sum[0] += p.x as f64;
            a.sum[1] += p.y as f64;
            a.sum[2] += p.z as f64;
            a.count += 1;
        }
        self.wide.len()
    }

    #[cfg(test)]
    fn unpack(key: u64) -> [i64; 3] {
        let axis = |shift: u32| ((key >> shift) & AXIS_MASK) as i64 - AXIS_BIAS;
        [axis(0), axis(AXIS_BITS), axis(2 * AXIS_BITS)]
    }
}

/// `v.floor() as i64` without a libm call (baseline x86-64 has no SSE4.1 `roundss`, and
/// `floorf` per coordinate dominated the voxel grid's time). Truncate, then step down when the
/// truncation went up (negative non-integers). Exact: below 2^24 the truncated value converts
/// back exactly, above it every f32 is an integer. Saturates like `as` for huge values.
#[inline]
fn floor_to_i64(v: f32) -> i64 {
    let t = v as i64;
    t - ((t as f32) > v) as i64
}

fn centroid(a: &Accum) -> Point {
    let n = a.count as f64;
    Point::new(
        (a.sum[0] / n) as f32,
        (a.sum[1] / n) as f32,
        (a.sum[2] / n) as f32,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::NAN_POINT;
    use proptest::prelude::*;

    fn cloud(pts: &[[f32; 3]]) -> PointCloud {
        PointCloud::from_points(pts.iter().map(|p| Point::new(p[0], p[1], p[2])).collect())
    }

    fn close(a: &Point, b: [f32; 3]) -> bool {
        (a - Point::new(b[0], b[1], b[2])).norm() < 1e-6
    }

    #[test]
    fn hand_computed_centroids_in_pcl_order() {
        // Leaf 1 m. Voxels: (0,0,0) gets two points, (1,0,0) one, (0,1,0) one, (-1,0,0) one,
        // and (0,0,1) one. PCL order is by (iz, iy, ix).
        let input = cloud(&[
            [0.2, 0.2, 0.2],
            [1.5, 0.5, 0.5],
            [0.4, 0.6, 0.8],
            [0.5, 1.5, 0.5],
            [-0.5, 0.5, 0.5],
            [0.5, 0.5, 1.5],
        ]);
        let mut vg = VoxelGrid::new(1.0);
        let mut out = PointCloud::new();
        vg.apply(&input, &mut out);
        assert_eq!(out.len(), 5);
        assert!(close(&out.points[0], [-0.5, 0.5, 0.5]));
        assert!(close(&out.points[1], [0.3, 0.4, 0.5]));
        assert!(close(&out.points[2], [1.5, 0.5, 0.5]));
        assert!(close(&out.points[3], [0.5, 1.5, 0.5]));
        assert!(close(&out.points[4], [0.5, 0.5, 1.5]));
        assert_eq!((out.width, out.height), (5, 1));
    }

    #[test]
    fn nan_points_are_skipped() {
        let input = cloud(&[[0.01, 0.01, 0.01], [f32::NAN, 0.0, 0.0], [0.03, 0.03, 0.03]]);
        let mut out = PointCloud::new();
        VoxelGrid::new(0.1).apply(&input, &mut out);
        assert_eq!(out.len(), 1);
        assert!(close(&out.points[0], [0.02, 0.02, 0.02]));
        let mut vg = VoxelGrid::new(0.1);
        vg.apply(&PointCloud::from_points(vec![NAN_POINT; 4]), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn float32_index_differs_from_exact_arithmetic_below_a_boundary() {
        // Depth 1010 mm as projected (1010 * 0.001f32 = 1.00999999046 m) lies just *below* the
        // 1.01 m boundary of the 1 cm grid. In f32, 1.00999999 * 100 rounds to 101.0, so PCL
        // (and we) put it in voxel 101; exact arithmetic gives voxel 100.
        let vg = VoxelGrid::new(0.01);
        assert_eq!(vg.inv_leaf, 100.0);
        let z = 1010.0f32 * 0.001;
        assert!((z as f64) < 1.01);
        assert_eq!(((z as f64) / 0.01).floor(), 100.0);
        assert_eq!(vg.voxel_of(&Point::new(0.0, 0.0, z))[2], 101);
        // One ulp lower, the f32 product is 100.99998: voxel 100.
        let lower = f32::from_bits(z.to_bits() - 1);
        assert_eq!(vg.voxel_of(&Point::new(lower, 0.0, 0.0))[0], 100);
        // So the two points share a voxel in exact arithmetic but not in PCL's.
        let input =
            PointCloud::from_points(vec![Point::new(0.0, 0.0, z), Point::new(0.0, 0.0, lower)]);
        let mut out = PointCloud::new();
        let mut vg = vg;
        vg.apply(&input, &mut out);
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn fast_floor_equals_floor() {
        let mut v = -70000.0f32;
        while v < 70000.0 {
            for x in [
                v,
                f32::from_bits(v.to_bits() + 1),
                f32::from_bits(v.to_bits() - 1),
            ] {
                assert_eq!(floor_to_i64(x), x.floor() as i64, "{x}");
            }
            v += 0.37;
        }
        for x in [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1e-30,
            -1e-30,
            16777217.0,
            -16777216.0,
            3e9,
            -3e9,
            1e30,
        ] {
            assert_eq!(floor_to_i64(x), x.floor() as i64, "{x}");
        }
    }

    #[test]
    fn negative_coordinates_floor_towards_minus_infinity() {
        let vg = VoxelGrid::new(0.5);
        assert_eq!(vg.voxel_of(&Point::new(-0.1, -0.5, -0.6)), [-1, -1, -2]);
    }

    #[test]
    fn min_points_per_voxel_drops_sparse_voxels() {
        let input = cloud(&[[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [5.5, 5.5, 5.5]]);
        let mut vg = VoxelGrid::new(1.0).with_min_points_per_voxel(2);
        let mut out = PointCloud::new();
        vg.apply(&input, &mut out);
        assert_eq!(out.len(), 1);
        assert!(close(&out.points[0], [0.15, 0.15, 0.15]));
    }

    #[test]
    fn invalid_leaf_copies_finite_points() {
        let input = cloud(&[[0.1, 0.1, 0.1], [f32::NAN, 0.0, 0.0], [0.2, 0.2, 0.2]]);
        let mut out = PointCloud::new();
        for leaf in [0.0, -1.0, f32::NAN, 1e-45] {
            VoxelGrid::new(leaf).apply(&input, &mut out);
            assert_eq!(out.len(), 2, "leaf {leaf}");
        }
    }

    #[test]
    fn far_points_take_the_wide_path_with_the_same_answer() {
        // 1e6 m at leaf 0.1 is index 1e7, beyond the packed +-2^20 range.
        let input = cloud(&[
            [1.0e6, 0.0, 0.0],
            [1.0e6, 0.0, 0.0],
            [0.05, 0.05, 0.05],
            [-0.05, 0.05, 0.05],
        ]);
        let mut vg = VoxelGrid::new(0.1);
        let mut out = PointCloud::new();
        vg.apply(&input, &mut out);
        assert_eq!(out.len(), 3);
        assert!(close(&out.points[0], [-0.05, 0.05, 0.05]));
        assert!(close(&out.points[1], [0.05, 0.05, 0.05]));
        assert!(close(&out.points[2], [1.0e6, 0.0, 0.0]));
    }

    #[test]
    fn fast_packing_agrees_with_the_reference() {
        let vg = VoxelGrid::new(0.05);
        let lim = AXIS_BIAS as f32 * 0.05;
        for p in [
            Point::new(0.0, -0.0, 2.3),
            Point::new(-0.025, -1e-9, 1e-9),
            Point::new(lim * 0.999, -lim, 0.0),
            Point::new(-1.234, 5.678, 3.3),
        ] {
            assert_eq!(vg.pack_fast(&p), vg.pack(&p), "{p:?}");
            assert!(vg.pack_fast(&p).is_some());
        }
        for p in [
            Point::new(lim, 0.0, 0.0),
            Point::new(0.0, -lim * 1.001, 0.0),
            Point::new(f32::NAN, 0.0, 0.0),
            Point::new(0.0, 0.0, f32::NEG_INFINITY),
        ] {
            assert_eq!(vg.pack_fast(&p), None, "{p:?}");
        }
    }

    #[test]
    fn packed_keys_round_trip_and_order_as_z_y_x() {
        let vg = VoxelGrid::new(1.0);
        let a = vg.pack(&Point::new(-3.5, 7.2, -1.0)).unwrap();
        assert_eq!(VoxelGrid::unpack(a), [-4, 7, -1]);
        let b = vg.pack(&Point::new(100.0, 100.0, -1.5)).unwrap();
        assert!(b < a, "smaller z sorts first regardless of x and y");
    }

    #[test]
    fn reserving_for_the_largest_input_means_no_growth_and_the_same_output() {
        let pts: Vec<Point> = (0..20_000)
            .map(|i| Point::new((i % 100) as f32, ((i / 100) % 20) as f32, (i / 2000) as f32))
            .collect();
        let small = PointCloud::from_points(pts[..500].to_vec());
        let large = PointCloud::from_points(pts);
        let (mut plain, mut reserved) = (VoxelGrid::new(1.0), VoxelGrid::new(1.0));
        reserved.reserve(large.len());
        let caps = (reserved.slots.capacity(), reserved.voxels.capacity());
        let (mut a, mut b) = (PointCloud::new(), PointCloud::new());
        for input in [&small, &large, &small] {
            plain.apply(input, &mut a);
            reserved.apply(input, &mut b);
            assert_eq!(a.points, b.points);
        }
        assert_eq!(
            caps,
            (reserved.slots.capacity(), reserved.voxels.capacity())
        );
    }

    #[test]
    fn table_growth_and_buffer_reuse() {
        // Many distinct voxels force several table doublings; a second call reuses everything.
        let pts: Vec<Point> = (0..20_000)
            .map(|i| Point::new((i % 100) as f32, ((i / 100) % 20) as f32, (i / 2000) as f32))
            .collect();
        let input = PointCloud::from_points(pts);
        let mut vg = VoxelGrid::new(1.0);
        let mut out = PointCloud::new();
        vg.apply(&input, &mut out);
        assert_eq!(out.len(), 20_000);
        let caps = (
            out.points.capacity(),
            vg.slots.capacity(),
            vg.voxels.capacity(),
        );
        vg.apply(&input, &mut out);
        assert_eq!(out.len(), 20_000);
        assert_eq!(
            caps,
            (
                out.points.capacity(),
                vg.slots.capacity(),
                vg.voxels.capacity()
            )
        );
        // Sorted output: z, then y, then x nondecreasing.
        for w in out.points.windows(2) {
            assert!((w[0].z, w[0].y, w[0].x) < (w[1].z, w[1].y, w[1].x));
        }
    }

    proptest! {
        #[test]
        fn output_is_one_centroid_per_voxel_within_its_voxel(
            pts in prop::collection::vec((-3.0f32..3.0, -3.0f32..3.0, 0.0f32..5.0), 0..300),
            leaf in 0.05f32..1.0,
        ) {
            let input = PointCloud::from_points(
                pts.iter().map(|&(x, y, z)| Point::new(x, y, z)).collect(),
            );
            let mut vg = VoxelGrid::new(leaf);
            let mut out = PointCloud::new();
            vg.apply(&input, &mut out);
            prop_assert!(out.len() <= input.len());
            let mut voxels: Vec<[i64; 3]> = input.points.iter().map(|p| vg.voxel_of(p)).collect();
            voxels.sort_by_key(|v| (v[2], v[1], v[0]));
            voxels.dedup();
            prop_assert_eq!(out.len(), voxels.len());
            for (c, v) in out.points.iter().zip(&voxels) {
                // The centroid is a mean of points of voxel v: inside it up to rounding.
                for (axis, &c) in [c.x, c.y, c.z].iter().enumerate() {
                    let s = c * vg.inv_leaf;
                    prop_assert!(s >= v[axis] as f32 - 1e-3 && s <= (v[axis] + 1) as f32 + 1e-3,
                        "axis {} coord {} voxel {}", axis, c, v[axis]);
                }
                // And equals the mean of exactly those points.
                let members: Vec<&Point> =
                    input.points.iter().filter(|p| vg.voxel_of(p) == *v).collect();
                let n = members.len() as f64;
                let mx = members.iter().map(|p| p.x as f64).sum::<f64>() / n;
                prop_assert!((c.x as f64 - mx).abs() < 1e-6);
            }
        }
    }
}
