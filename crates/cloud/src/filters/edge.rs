//! Image-space edge / flying-pixel filter for organized clouds.
//!
//! Not a PCL filter: it replaces StatisticalOutlierRemoval on camera frames, where SOR costs tens
//! of milliseconds (thesis-digest section 5) while the outliers it is meant for are, on a
//! structured-light camera, almost all *flying pixels*: pixels at a depth discontinuity whose
//! depth is a mix of foreground and background, floating in the gap between them.
//!
//! Rule: a valid pixel with depth `z` (metres) is dropped when at least `min_jumps` of its
//! valid 4- (or 8-) neighbours differ from it in depth by more than
//! `max_jump_abs_m + max_jump_rel * z`. The threshold grows with `z` because depth noise and
//! quantization of triangulating sensors grow with distance (the Xtion's disparity step is about
//! 2.5 cm at 3 m), and because a surface seen at a grazing angle has depth steps between
//! neighbouring pixels proportional to `z`. Neighbours without depth (NaN) and neighbours outside
//! the image never count as jumps, so the filter does not eat the border of holes.
//!
//! Cost: one pass over the depth values (copied into a contiguous scratch row-major buffer),
//! well under a millisecond at 640x480.

use maploc_geom::cloud::{is_finite, NAN_POINT};
use maploc_geom::PointCloud;
use serde::{Deserialize, Serialize};

/// Which neighbours a pixel is compared with.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Neighbourhood {
    /// Left, right, up, down.
    Four,
    /// The 4 plus the diagonals.
    Eight,
}

/// Parameters of the [`EdgeFilter`].
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdgeFilterParams {
    /// Depth jump allowed to a neighbour at zero range, metres (default 0.01).
    pub max_jump_abs_m: f32,
    /// Additional allowed jump per metre of the pixel's depth, dimensionless (default 0.04:
    /// 5 cm at 1 m, 15 cm at 3.5 m).
    pub max_jump_rel: f32,
    /// Neighbourhood compared, `"four"` or `"eight"` (default `"four"`).
    pub neighbourhood: Neighbourhood,
    /// Number of jumping neighbours that drop the pixel, count >= 1 (default 1).
    pub min_jumps: u8,
}

impl Default for EdgeFilterParams {
    fn default() -> Self {
        EdgeFilterParams {
            max_jump_abs_m: 0.01,
            max_jump_rel: 0.04,
            neighbourhood: Neighbourhood::Four,
            min_jumps: 1,
        }
    }
}

/// The edge filter, with its scratch buffers.
#[derive(Clone, Debug)]
pub struct EdgeFilter {
    params: EdgeFilterParams,
    /// Depth per pixel, NaN where the point is not finite.
    z: Vec<f32>,
    /// 1 where the pixel is dropped as an edge.
    drop: Vec<u8>,
}

impl EdgeFilter {
    pub fn new(params: EdgeFilterParams) -> Self {
        EdgeFilter {
            params,
            z: Vec::new(),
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
        if !input.is_organized() || input.len() != input.width as usize * input.height as usize {
            out.points.extend_from_slice(&input.points);
            out.width = input.width;
            out.height = input.height;
            return 0;
        }
        let dropped = self.mark(input);
        out.points
            .extend(
                input
                    .points
                    .iter()
                    .zip(&self.drop)
                    .map(|(p, &d)| if d != 0 { NAN_POINT } else { *p }),
            );
        out.width = input.width;
        out.height = input.height;
        dropped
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
        let organized =
            input.is_organized() && input.len() == input.width as usize * input.height as usize;
        let edges = if organized {
            self.mark(input)
        } else {
            self.drop.clear();
            self.drop.resize(input.len(), 0);
            0
        };
        out.points.extend(
            input
                .points
                .iter()
                .zip(&self.drop)
                .filter(|(p, &d)| d == 0 && is_finite(p))
                .map(|(p, _)| *p),
        );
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
        let (w, h) = (input.width as usize, input.height as usize);
        // Depths with a one-pixel NaN border, so every pixel has all 8 neighbours and the
        // loops need no border cases (a NaN neighbour never counts).
        let pw = w + 2;
        // Only the interior is rewritten per call: the border is never written, so it stays NaN
        // while the image size does not change.
        if self.z.len() != pw * (h + 2) {
            self.z.clear();
            self.z.resize(pw * (h + 2), f32::NAN);
        }
        for (row, dst) in input
            .points
            .chunks_exact(w)
            .zip(self.z.chunks_exact_mut(pw).skip(1))
        {
            for (d, p) in dst[1..=w].iter_mut().zip(row) {
                // z for a finite point (adding exact zeros), NaN as soon as any coordinate is
                // NaN or infinite (inf * 0 and NaN * 0 are NaN): `is_finite` without branches.
                *d = p.z + (p.x * 0.0 + p.y * 0.0 + p.z * 0.0);
            }
        }
        // Every entry is written by mark_row below.
        self.drop.resize(w * h, 0);
        let p = &self.params;
        let (abs, rel, min_jumps) = (p.max_jump_abs_m, p.max_jump_rel, p.min_jumps.max(1));
        let mut dropped = 0;
        for (v, drop_row) in self.drop.chunks_exact_mut(w).enumerate() {
            let rows = [
                &self.z[v * pw..(v + 1) * pw],
                &self.z[(v + 1) * pw..(v + 2) * pw],
                &self.z[(v + 2) * pw..(v + 3) * pw],
            ];
            dropped += match p.neighbourhood {
                Neighbourhood::Four => mark_row::<false>(rows, drop_row, abs, rel, min_jumps),
                Neighbourhood::Eight => mark_row::<true>(rows, drop_row, abs, rel, min_jumps),
            };
        }
        dropped
    }
}

/// One image row: `rows` are the padded rows above, at and below it (`w + 2` values each).
/// Written over equal-length slices so the compiler can drop bounds checks and vectorize.
#[inline]
fn mark_row<const EIGHT: bool>(
    [up, cur, down]: [&[f32]; 3],
    drop_row: &mut [u8],
    abs: f32,
    rel: f32,
    min_jumps: u8,
) -> usize {
    let w = drop_row.len();
    let (ul, um, ur) = (&up[..w], &up[1..w + 1], &up[2..w + 2]);
    let (cl, cm, cr) = (&cur[..w], &cur[1..w + 1], &cur[2..w + 2]);
    let (dl, dm, dr) = (&down[..w], &down[1..w + 1], &down[2..w + 2]);
    let mut dropped = 0usize;
    for i in 0..w {
        let z = cm[i];
        // A NaN pixel gives a NaN threshold and a NaN neighbour a NaN difference: both compare
        // false, so neither counts, without a branch.
        let t = abs + rel * z;
        let jump = |n: f32| ((z - n).abs() > t) as u8;
        let mut jumps = jump(cl[i]) + jump(cr[i]) + jump(um[i]) + jump(dm[i]);
        if EIGHT {
            jumps += jump(ul[i]) + jump(ur[i]) + jump(dl[i]) + jump(dr[i]);
        }
        let bad = (jumps >= min_jumps) as u8;
        drop_row[i] = bad;
        dropped += bad as usize;
    }
    dropped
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

    #[test]
    fn flying_pixel_between_foreground_and_background_is_dropped() {
        // Row: foreground at 1 m, one flying pixel at 1.5 m, background at 2 m.
        // Thresholds: 1 m -> 0.05, 1.5 m -> 0.07, 2 m -> 0.09. Every pixel next to the flying
        // one jumps, so the flying pixel and its two neighbours go; the rest stays.
        // A second row without depth makes the cloud organized without adding neighbours.
        let n = f32::NAN;
        let c = depth_cloud(6, &[1.0, 1.0, 1.5, 2.0, 2.0, 2.0, n, n, n, n, n, n]);
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        assert_eq!(f.apply(&c, &mut out), 3);
        let kept: Vec<bool> = out.points[..6].iter().map(is_finite).collect();
        assert_eq!(kept, [true, false, false, false, true, true]);
        assert_eq!((out.width, out.height), (6, 2));
        // min_jumps 2: only the flying pixel has two jumping neighbours.
        let mut f = EdgeFilter::new(EdgeFilterParams {
            min_jumps: 2,
            ..Default::default()
        });
        assert_eq!(f.apply(&c, &mut out), 1);
        assert!(!is_finite(&out.points[2]) && is_finite(&out.points[1]));
    }

    #[test]
    fn smooth_slanted_surface_is_kept_and_threshold_grows_with_depth() {
        // A 4x4 patch: depth steps of 0.04 m per pixel at 1 m (< 0.05) are kept.
        let z: Vec<f32> = (0..16).map(|i| 1.0 + 0.04 * (i % 4) as f32).collect();
        let mut f = EdgeFilter::new(EdgeFilterParams::default());
        let mut out = PointCloud::new();
        assert_eq!(f.apply(&depth_cloud(4, &z), &mut out), 0);
        // Steps of 0.1 m are an edge at 1 m (threshold 0.05) but not at 3 m (0.13).
        let near: Vec<f32> = (0..16).map(|i| 1.0 + 0.1 * (i % 4) as f32).collect();
        let far: Vec<f32> = (0..16).map(|i| 3.0 + 0.1 * (i % 4) as f32).collect();
        assert_eq!(f.apply(&depth_cloud(4, &near), &mut out), 16);
        assert_eq!(f.apply(&depth_cloud(4, &far), &mut out), 0);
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
        // Same size again: the NaN border left from the first call is still valid.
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
        let caps = (out.points.capacity(), f.z.capacity(), f.drop.capacity());
        f.apply_and_remove_nan(&c, &mut out);
        assert_eq!(
            caps,
            (out.points.capacity(), f.z.capacity(), f.drop.capacity())
        );
    }
}
