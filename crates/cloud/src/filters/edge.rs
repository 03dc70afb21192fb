//! Image-space edge / flying-pixel filter for organized clouds.
//!
//! Not a PCL filter: it replaces StatisticalOutlierRemoval on camera frames, where SOR costs tens
//! of milliseconds (thesis-digest section 5) while the outliers it is meant for are, on a
//! structured-light camera, almost all *flying pixels*: pixels at a depth discontinuity whose
//! depth is a mix of foreground and background, floating in the gap between them.
//!
//! Rule, in **inverse depth** `q = 1 / z` (1/m): for each line of three pixels through a valid
//! pixel (its row and its column; with [`Neighbourhood::Eight`] also both diagonals), the pixel
//! is dropped when any two of the three differ in `q` by more than `max_inv_depth_step`:
//! `|q - q_a|`, `|q - q_b|` (a jump to either neighbour) or `|q_a - q_b|` (a step *across* the
//! pixel, between its two opposite neighbours).
//!
//! Why inverse depth: a triangulating sensor measures disparity `d = f b / z` with a noise and a
//! quantization step that are constant in pixels (Xtion: 1/8 px), so depth noise grows as `z^2`
//! while the noise of `q` is the same at every range (about 1.6e-3 1/m for the Xtion, rounding
//! included). One threshold in `q` is one multiple of the noise everywhere; the default 0.02 1/m
//! is a jump of 2 cm at 1 m, 8 cm at 2 m and 18 cm at 3 m. A plane is also affine in `q` over the
//! image, so a slanted surface gives equal steps between neighbours, not growing ones: a plane
//! at perpendicular distance `d` from the camera steps by at most `1 / (f d)` per pixel (`f` the
//! focal length in pixels), and survives the across-pixel test while that is below `k / 2`,
//! i.e. `d > 2 / (f k)`: 0.17 m at VGA (f = 575 px) and 0.35 m at QVGA for the default `k`.
//!
//! Why the step across the pixel: a mixed pixel sits at `z_fg + lambda (z_bg - z_fg)` between
//! its foreground and background neighbours, so with `lambda` near 0.5 each single jump is only
//! half the discontinuity and hides in the threshold, while its two opposite neighbours still
//! differ by the whole step. The test drops a two-pixel band at every discontinuity (the
//! foreground edge pixel, where mixed pixels occur, and the background one), which is what
//! removing mixed pixels costs; smooth surfaces keep everything. On the simulator's Xtion model
//! (room scene, figure-eight, seeds 28 and 7) the default removes 95-96 % of the labelled mixed
//! pixels and keeps 98.4-99.5 % of the surface at 320x240 and 640x480 (the previous rule, a
//! depth jump to a 4-neighbour above 1 cm + 4 % of z, removed 68-78 %).
//!
//! Neighbours without depth (NaN) and neighbours outside the image never count, so the filter
//! does not eat the border of holes.
//!
//! Cost: one pass over the points: depths go into a rolling three-row scratch buffer (in L1
//! cache) and are inverted there (vectorized), each row is tested branch-free over
//! equal-length slices (vectorized) and written out right after its test.

use maploc_geom::cloud::{is_finite, NAN_POINT};
use maploc_geom::{Point, PointCloud};
use serde::{Deserialize, Serialize};

/// Which lines of three pixels through a pixel are tested.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Neighbourhood {
    /// The row and the column (left-centre-right, up-centre-down).
    Four,
    /// The 4 plus both diagonals.
    Eight,
}

/// Parameters of the [`EdgeFilter`].
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdgeFilterParams {
    /// Largest inverse-depth difference, 1/m, between two pixels of one tested line that still
    /// counts as one surface (default 0.02: 2 cm at 1 m, 8 cm at 2 m, 18 cm at 3 m). Tuned on
    /// the simulator's Xtion model: 0.02 removes 95-97 % of the labelled mixed pixels (room,
    /// 320x240 and 640x480, two seeds) and keeps >= 98.4 % of the surface; 0.025 misses the
    /// 0.1 m steps beyond 2 m.
    pub max_inv_depth_step: f32,
    /// Lines tested, `"four"` (row, column) or `"eight"` (and diagonals); default `"four"`.
    pub neighbourhood: Neighbourhood,
}

impl Default for EdgeFilterParams {
    fn default() -> Self {
        EdgeFilterParams {
            max_inv_depth_step: 0.02,
            neighbourhood: Neighbourhood::Four,
        }
    }
}

/// The edge filter, with its scratch buffers.
#[derive(Clone, Debug)]
pub struct EdgeFilter {
    params: EdgeFilterParams,
    /// Three rolling rows of inverse depth with a NaN column on each side (`3 * (w + 2)`),
    /// NaN where the point is not valid.
    q: Vec<f32>,
    /// 1 where the pixel is dropped as an edge.
    drop: Vec<u8>,
}

impl EdgeFilter {
    pub fn new(params: EdgeFilterParams) -> Self {
        EdgeFilter {
            params,
            q: Vec::new(),
            drop: Vec::new(),
        }
    }

    pub fn params(&self) -> &EdgeFilterParams {
        &self.params
    }
    /// Organized in, organized out: edge pixels become NaN, the layout is kept. Returns the
    /// number of pixels dropped as edges (NaN input pixels are not counted). An unorganized
    /// input has no image neighbourhood: it is copied unchanged and 0 is returned.
    pub fn apply(&mut self, input: &PointCloud, out: &mut PointCloud) -> usize {
        out.points.clear();
        out.viewpoint = input.viewpoint;
        out.width = input.width;
        out.height = input.height;
        if !is_image(input) {
            out.points.extend_from_slice(&input.points);
            return 0;
        }
        // Each row is written right after its mask, while its points are still in cache: a
        // block copy, then the (few) edge pixels overwritten.
        self.scan(input, |row, drop| {
            let start = out.points.len();
            out.points.extend_from_slice(row);
            for (p, &d) in out.points[start..].iter_mut().zip(drop) {
                if d != 0 {
                    *p = NAN_POINT;
                }
            }
        })
    }

    /// NaN removal and edge removal in one pass, as the filter chain runs them: writes the
    /// finite, non-edge points of `input` unorganized into `out` and returns
    /// `(non-finite removed, edges removed)`. Unorganized input only gets NaN removal.
    pub fn apply_and_remove_nan(
        &mut self,
        input: &PointCloud,
        out: &mut PointCloud,
    ) -> (usize, usize) {
        out.points.clear();
        out.viewpoint = input.viewpoint;
        let keep = |out: &mut PointCloud, row: &[Point], drop: Option<&[u8]>| {
            let drop = drop
                .map_or(&[][..], |d| d)
                .iter()
                .chain(std::iter::repeat(&0));
            out.points.extend(
                row.iter()
                    .zip(drop)
                    .filter(|(p, &d)| d == 0 && is_finite(p))
                    .map(|(p, _)| *p),
            )
        };
        let edges = if is_image(input) {
            self.scan(input, |row, drop| keep(out, row, Some(drop)))
        } else {
            self.drop.clear();
            self.drop.resize(input.len(), 0);
            keep(out, &input.points, None);
            0
        };
        out.set_unorganized();
        let nan = input.len() - out.len() - edges;
        (nan, edges)
    }

    /// The drop mask of the last [`Self::mark`] (1 = edge), row-major like the cloud.
    pub(crate) fn mask(&self) -> &[u8] {
        &self.drop
    }

    /// Fills the drop mask for an organized `input` (which the caller checked); returns the
    /// number of dropped pixels. Pixels without data are never marked.
    pub(crate) fn mark(&mut self, input: &PointCloud) -> usize {
        self.scan(input, |_, _| ())
    }

    /// The single pass: for each image row, converts the next row's depths into the rolling
    /// buffer, marks the row and hands `(row points, row mask)` to `emit`. Returns the number
    /// of dropped pixels. `input` must be organized with `width * height` points.
    fn scan(&mut self, input: &PointCloud, mut emit: impl FnMut(&[Point], &[u8])) -> usize {
        let (w, h) = (input.width as usize, input.height as usize);
        let pw = w + 2;
        self.q.resize(3 * pw, f32::NAN);
        // Every entry is written by mark_row below.
        self.drop.resize(w * h, 0);
        if w == 0 || h == 0 {
            return 0;
        }
        let k = self.params.max_inv_depth_step;
        let eight = self.params.neighbourhood == Neighbourhood::Eight;
        // Row v lives in slot v % 3; slot 2 starts as the NaN row above the image.
        self.q[2 * pw..].fill(f32::NAN);
        fill_row(&mut self.q[..pw], &input.points[..w]);
        let mut next = input.points.chunks_exact(w).skip(1);
        let mut dropped = 0;
        for ((v, drop_row), row) in self
            .drop
            .chunks_exact_mut(w)
            .enumerate()
            .zip(input.points.chunks_exact(w))
        {
            let (up, cur, down) = ((v + 2) % 3, v % 3, (v + 1) % 3);
            let slot = &mut self.q[down * pw..(down + 1) * pw];
            match next.next() {
                Some(row) => fill_row(slot, row),
                None => slot.fill(f32::NAN),
            }
            let q = &self.q;
            let r = |s: usize| &q[s * pw..(s + 1) * pw];
            let lines = [r(up), r(cur), r(down)];
            dropped += if eight {
                mark_row::<true>(lines, drop_row, k)
            } else {
                mark_row::<false>(lines, drop_row, k)
            };
            emit(row, drop_row);
        }
        dropped
    }
}

/// An organized cloud with one point per pixel: the filter's image neighbourhood exists.
fn is_image(c: &PointCloud) -> bool {
    c.is_organized() && c.len() == c.width as usize * c.height as usize
}

/// Inverse depths of one image row into a padded slot (`w + 2`, NaN at both ends); NaN for a
/// point with any non-finite coordinate or a depth <= 0.
#[inline]
fn fill_row(dst: &mut [f32], src: &[Point]) {
    let w = src.len();
    dst[0] = f32::NAN;
    dst[w + 1] = f32::NAN;
    let row = &mut dst[1..=w];
    for (d, p) in row.iter_mut().zip(src) {
        // NaN as soon as any coordinate is NaN or infinite (inf * 0 and NaN * 0 are NaN):
        // `is_finite` without branches.
        let z = p.z + (p.x * 0.0 + p.y * 0.0 + p.z * 0.0);
        *d = if z > 0.0 { z } else { f32::NAN };
    }
    // A separate loop over the contiguous row, so the divisions vectorize (1/NaN = NaN).
    for d in row {
        *d = 1.0 / *d;
    }
}

/// One image row: `up`, `cur`, `down` are the padded inverse-depth rows above, at and below
/// it (`w + 2` values each). Written over equal-length slices so the compiler can drop bounds
/// checks and vectorize.
#[inline]
fn mark_row<const EIGHT: bool>([up, cur, down]: [&[f32]; 3], drop_row: &mut [u8], k: f32) -> usize {
    let w = drop_row.len();
    let (ul, um, ur) = (&up[..w], &up[1..w + 1], &up[2..w + 2]);
    let (cl, cm, cr) = (&cur[..w], &cur[1..w + 1], &cur[2..w + 2]);
    let (dl, dm, dr) = (&down[..w], &down[1..w + 1], &down[2..w + 2]);
    // u32 lanes: a usize counter would widen every vector lane to 64 bits.
    let mut dropped = 0u32;
    for i in 0..w {
        let q = cm[i];
        // Any NaN makes a difference NaN, which compares false: a missing pixel never counts
        // (a NaN centre is excluded from the across-step by `valid`).
        let step = |a: f32, b: f32| (a - b).abs() > k;
        let line = |a: f32, b: f32| step(q, a) | step(q, b) | step(a, b);
        let mut bad = line(cl[i], cr[i]) | line(um[i], dm[i]);
        if EIGHT {
            bad |= line(ul[i], dr[i]) | line(ur[i], dl[i]);
        }
        let valid = !q.is_nan();
        let bad = (bad & valid) as u8;
        drop_row[i] = bad;
        dropped += bad as u32;
    }
    dropped as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::Point;

    /// An organized cloud from a depth grid (x, y irrelevant to the filter).
    fn depth_cloud(w: u32, z: &[f32]) -> PointCloud {
        let h = z.len() as u32 / w;
        let pts = z
            .iter()
            .enumerate()
            .map(|(i, &z)| {
                if z.is_nan() {
                    NAN_POINT
                } else {
                    Point::new(
                        (i as u32 % w) as f32 * 0.01,
                        (i as u32 / w) as f32 * 0.01,
                        z,
                    )
                }
            })
            .collect();
        PointCloud::organized(w, h, pts).unwrap()
    }

    /// Kept flags of the first `n` points of `out`.
    fn kept(out: &PointCloud, n: usize) -> Vec<bool> {
        out.points[..n].iter().map(is_finite).collect()
    }

    #[test]
    fn flying_pixel_between_foreground_and_background_is_dropped() {
        // Row: foreground at 1 m, one flying pixel at 1.5 m, background at 2 m; inverse depths
        // 1, 1, 0.667, 0.5, 0.5, 0.5. The jumps 1 -> 0.667 and 0.667 -> 0.5 exceed 0.02, so the
        // flying pixel and its two neighbours go; the rest stays.
        // A second row without depth makes the cloud organized without adding neighbours.
        let n = f32::NAN;
        let c = depth_cloud(6, &[1.0, 1.0, 1.5, 2.0, 2.0, 2.0, n, n, n, n, n, n]);
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        assert_eq!(f.apply(&c, &mut out), 3);
        assert_eq!(kept(&out, 6), [true, false, false, false, true, true]);
        assert_eq!((out.width, out.height), (6, 2));
    }

    #[test]
    fn mixed_pixel_halfway_across_a_small_far_step_is_caught_by_the_step_across_it() {
        // At 3 m a 0.2 m step: inverse depths 0.3333 (3.0), 0.3226 (3.1), 0.3125 (3.2). Each
        // jump of the mixed pixel is ~0.0105 < 0.02, but its opposite neighbours differ by
        // 0.0208 > 0.02: only the mixed pixel goes, both true surfaces stay.
        let n = f32::NAN;
        let c = depth_cloud(5, &[3.0, 3.0, 3.1, 3.2, 3.2, n, n, n, n, n]);
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        assert_eq!(f.apply(&c, &mut out), 1);
        assert_eq!(kept(&out, 5), [true, true, false, true, true]);
        // The same step with no mixed pixel (3.0 | 3.2): a jump of 0.0208 at the edge drops
        // the two-pixel band on either side of it.
        let c = depth_cloud(5, &[3.0, 3.0, 3.0, 3.2, 3.2, n, n, n, n, n]);
        assert_eq!(f.apply(&c, &mut out), 2);
        assert_eq!(kept(&out, 5), [true, true, false, false, true]);
        // A coarser threshold sees no edge at all.
        let mut coarse = EdgeFilter::new(EdgeFilterParams {
            max_inv_depth_step: 0.025,
            ..Default::default()
        });
        assert_eq!(coarse.apply(&c, &mut out), 0);
    }

    #[test]
    fn slanted_planes_are_kept_at_any_range_up_to_half_the_threshold_per_pixel() {
        // A plane is affine in inverse depth across the image. A 4x4 patch with q steps of
        // 0.009 1/m per pixel (across-pixel step 0.018 < 0.02) is kept near and far.
        let plane = |q0: f32, dq: f32| -> Vec<f32> {
            (0..16).map(|i| 1.0 / (q0 + dq * (i % 4) as f32)).collect()
        };
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        assert_eq!(f.apply(&depth_cloud(4, &plane(1.0, 0.009)), &mut out), 0);
        assert_eq!(f.apply(&depth_cloud(4, &plane(0.3, 0.009)), &mut out), 0);
        // Steps of 0.011 (across 0.022): the two inner columns, which have both neighbours in
        // the row, are dropped; the outer ones see single steps of 0.011 only.
        assert_eq!(f.apply(&depth_cloud(4, &plane(0.3, 0.011)), &mut out), 8);
        assert_eq!(kept(&out, 4), [true, false, false, true]);
    }

    #[test]
    fn holes_and_image_borders_do_not_count_and_diagonals_only_with_eight() {
        let n = f32::NAN;
        // 3x3: centre at 1 m, the 4-neighbours NaN, a diagonal at 3 m.
        let z = [3.0, n, n, n, 1.0, n, n, n, n];
        let c = depth_cloud(3, &z);
        let mut four = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        assert_eq!(four.apply(&c, &mut out), 0);
        let mut eight = EdgeFilter::new(EdgeFilterParams {
            neighbourhood: Neighbourhood::Eight,
            ..Default::default()
        });
        assert_eq!(eight.apply(&c, &mut out), 2);
        // A pixel without depth between two different depths is not marked (nothing to drop),
        // and does not make its neighbours edges through the step across it.
        let c = depth_cloud(3, &[n, n, n, 1.0, n, 2.0, n, n, n]);
        assert_eq!(eight.apply(&c, &mut out), 0);
    }

    #[test]
    fn partially_invalid_points_count_as_no_data() {
        // 3x3 at 1 m; the centre has a NaN x (no data), a corner an infinite z. Neither is an
        // edge nor makes its neighbours edges.
        let mut c = depth_cloud(3, &[1.0; 9]);
        c.points[4].x = f32::NAN;
        c.points[0].z = f32::INFINITY;
        let mut f = EdgeFilter::new(EdgeFilterParams {
            neighbourhood: Neighbourhood::Eight,
            ..Default::default()
        });
        let mut out = PointCloud::new();
        assert_eq!(f.apply(&c, &mut out), 0);
        assert_eq!(f.apply_and_remove_nan(&c, &mut out), (2, 0));
        // A depth of 0 or below has no inverse depth: compared with nothing and never marked,
        // it is passed on (NaN removal only removes non-finite points).
        c.points[8].z = 0.0;
        c.points[7].z = -1.0;
        assert_eq!(f.apply_and_remove_nan(&c, &mut out), (2, 0));
        assert_eq!(out.len(), 7);
        assert_eq!(
            f.apply(
                &depth_cloud(3, &[1.0, 1.0, 1.0, 1.0, 3.0, 1.0, 1.0, 1.0, 1.0]),
                &mut out
            ),
            9
        );
    }

    #[test]
    fn combined_pass_counts_nan_and_edges_separately() {
        let n = f32::NAN;
        let z = [1.0, 1.0, 1.5, 2.0, 2.0, n, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        // Row 2 is flat at 1 m; the column below the flying pixel (u=2) is 1.0 vs 1.5: jump.
        let c = depth_cloud(6, &z);
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut organized = PointCloud::new();
        let edges = f.apply(&c, &mut organized);
        let mut out = PointCloud::new();
        let (nan, e) = f.apply_and_remove_nan(&c, &mut out);
        assert_eq!((nan, e), (1, edges));
        assert_eq!(out.len(), 12 - 1 - edges);
        assert_eq!(out.height, 1);
        // Unorganized input: only NaN removal.
        let flat = PointCloud::from_points(c.points.clone());
        assert_eq!(f.apply_and_remove_nan(&flat, &mut out), (1, 0));
        assert_eq!(f.apply(&flat, &mut out), 0);
        assert_eq!(out.len(), 12);
    }

    #[test]
    fn buffers_are_reused() {
        let z: Vec<f32> = (0..64 * 48).map(|i| 1.0 + (i % 7) as f32 * 0.2).collect();
        let c = depth_cloud(64, &z);
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        f.apply_and_remove_nan(&c, &mut out);
        let caps = (out.points.capacity(), f.q.capacity(), f.drop.capacity());
        f.apply_and_remove_nan(&c, &mut out);
        assert_eq!(
            caps,
            (out.points.capacity(), f.q.capacity(), f.drop.capacity())
        );
    }
}
