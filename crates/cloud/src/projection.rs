//! Depth image -> organized point cloud in the CAM optical frame, and rigid transforms of clouds.
//!
//! CAM optical frame: x right, y down, z forward (metres), always. A pixel `(u, v)` (column,
//! row) with depth `z` becomes `x = (u - cx) * z / fx`, `y = (v - cy) * z / fy`. So a pixel
//! right of the principal point has `x > 0` and one below it has `y > 0`.

use maploc_geom::cloud::{Point, NAN_POINT};
use maploc_geom::{DepthFrame, PointCloud};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

/// Valid depth interval, metres, inclusive at both ends (up to a relative 1e-6, so that e.g.
/// 4000 TUM units = 0.8 m is inside although `4000 * (1/5000 as f32)` rounds below 0.8). Depth
/// outside it (and raw value 0, "no depth") becomes a NaN point. The default 0.8-3.5 m is the Xtion PRO LIVE's specified
/// operating range (thesis-digest section 1).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthRange {
    /// Nearest valid depth, metres (default 0.8).
    pub min_m: f32,
    /// Farthest valid depth, metres (default 3.5).
    pub max_m: f32,
}

impl Default for DepthRange {
    fn default() -> Self {
        DepthRange {
            min_m: 0.8,
            max_m: 3.5,
        }
    }
}

impl DepthRange {
    /// The raw depth values `lo..=hi` inside the range for a frame with `scale_m` metres per
    /// unit, never including 0. Empty (`lo > hi`) when nothing is inside.
    pub fn raw_bounds(&self, scale_m: f32) -> (u16, u16) {
        let scale = scale_m as f64;
        if !(scale.is_finite() && scale > 0.0) || self.min_m.is_nan() || self.max_m.is_nan() {
            return (1, 0);
        }
        const REL: f64 = 1e-6;
        let lo = (self.min_m as f64 / scale * (1.0 - REL)).ceil().max(1.0);
        let hi = (self.max_m as f64 / scale * (1.0 + REL)).floor();
        if lo > u16::MAX as f64 || hi < lo {
            return (1, 0);
        }
        (lo as u16, hi.min(u16::MAX as f64) as u16)
    }
}

/// Projects `frame` into `out` as an organized `width x height` cloud in the CAM optical frame.
///
/// Pixels with raw value 0 or a depth outside `range` become [`NAN_POINT`], so `out` keeps the
/// image layout (`out.at(u, v)` is pixel `(u, v)`). `out` is resized to `width * height`; once
/// its capacity is large enough no allocation happens. The viewpoint is set to identity (the
/// sensor is at the CAM origin).
///
/// A frame whose `data.len()` is not `width * height` yields an empty cloud rather than a
/// partial one (the depth source is responsible for well-formed frames; this keeps the hot path
/// free of error plumbing while never reading out of bounds).
pub fn project_depth(frame: &DepthFrame, range: &DepthRange, out: &mut PointCloud) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    out.points.clear();
    out.viewpoint = Isometry3::identity();
    if w.checked_mul(h) != Some(frame.data.len()) || w == 0 {
        out.set_unorganized();
        return;
    }
    let k = &frame.intrinsics;
    // Hoisted factors: per column (u - cx) / fx is an f32 subtract and multiply; per row
    // (v - cy) / fy is computed once. In f32 the result is within 2 ulp of the f64 formula.
    let inv_fx = (1.0 / k.fx) as f32;
    let inv_fy = (1.0 / k.fy) as f32;
    let cx = k.cx as f32;
    let cy = k.cy as f32;
    let scale = frame.scale_m;
    // Range test on the raw integers: exact, and cheaper than on metres.
    let (lo, hi) = range.raw_bounds(scale);
    out.points.reserve(w * h);
    for (v, row) in frame.data.chunks_exact(w).enumerate() {
        let fy_row = (v as f32 - cy) * inv_fy;
        out.points.extend(row.iter().enumerate().map(|(u, &raw)| {
            if raw >= lo && raw <= hi {
                let z = raw as f32 * scale;
                let fx_col = (u as f32 - cx) * inv_fx;
                Point::new(fx_col * z, fy_row * z, z)
            } else {
                NAN_POINT
            }
        }));
    }
    out.width = frame.width;
    out.height = frame.height;
}

/// Applies `t_dst_src` (maps `src` coordinates into `dst`) to every point of `input`, writing
/// into `out` with the same layout (organized or not; NaN points stay NaN). The viewpoint is
/// moved with the points. No allocation once `out` has the capacity.
///
/// Used to move a frame CAM -> IMU with the extrinsic `t_imu_cam`.
pub fn transform_into(t_dst_src: &Isometry3<f32>, input: &PointCloud, out: &mut PointCloud) {
    out.points.clear();
    out.points
        .extend(input.points.iter().map(|p| t_dst_src.transform_point(p)));
    out.width = input.width;
    out.height = input.height;
    out.viewpoint = t_dst_src * input.viewpoint;
}

/// In-place variant of [`transform_into`].
pub fn transform_cloud(t_dst_src: &Isometry3<f32>, cloud: &mut PointCloud) {
    for p in &mut cloud.points {
        *p = t_dst_src.transform_point(p);
    }
    cloud.viewpoint = t_dst_src * cloud.viewpoint;
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::is_finite;
    use maploc_geom::{Intrinsics, MonoTime};
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn frame(w: u32, h: u32, data: Vec<u16>, scale_m: f32) -> DepthFrame {
        DepthFrame {
            t: MonoTime::default(),
            width: w,
            height: h,
            data,
            scale_m,
            intrinsics: Intrinsics {
                fx: 500.0,
                fy: 400.0,
                cx: 2.0,
                cy: 1.0,
            },
        }
    }

    #[test]
    fn hand_computed_pixels_follow_optical_axes() {
        // 5 x 3 image, every pixel 2000 mm.
        let f = frame(5, 3, vec![2000; 15], 0.001);
        let mut out = PointCloud::new();
        project_depth(&f, &DepthRange::default(), &mut out);
        assert_eq!((out.width, out.height, out.len()), (5, 3, 15));
        // Principal point (u=2, v=1): on the optical axis.
        assert_eq!(*out.at(2, 1), Point::new(0.0, 0.0, 2.0));
        // Right of it: x = (4 - 2) * 2 / 500 = 0.008, y = 0.
        let p = out.at(4, 1);
        assert!(
            (p.x - 0.008).abs() < 1e-8 && p.y == 0.0 && p.z == 2.0,
            "{p:?}"
        );
        // Below it: y = (2 - 1) * 2 / 400 = +0.005 (y down).
        let p = out.at(2, 2);
        assert!(p.x == 0.0 && (p.y - 0.005).abs() < 1e-8, "{p:?}");
        // Up-left corner: both negative.
        let p = out.at(0, 0);
        assert!(
            (p.x + 0.008).abs() < 1e-8 && (p.y + 0.005).abs() < 1e-8,
            "{p:?}"
        );
    }

    #[test]
    fn zero_and_out_of_range_depth_become_nan_in_place() {
        // TUM scale: 5000 units per metre. 0 -> none; 3000 = 0.6 m (too near);
        // 4000 = 0.8 m (min, kept); 17500 = 3.5 m (max, kept); 20000 = 4 m (too far).
        let f = frame(5, 1, vec![0, 3000, 4000, 17500, 20000], 1.0 / 5000.0);
        let mut out = PointCloud::new();
        project_depth(&f, &DepthRange::default(), &mut out);
        let finite: Vec<bool> = out.points.iter().map(is_finite).collect();
        assert_eq!(finite, [false, false, true, true, false]);
        assert!(out.points[0].x.is_nan() && out.points[0].z.is_nan());
        assert!((out.points[2].z - 0.8).abs() < 1e-7);
        assert!((out.points[3].z - 3.5).abs() < 1e-6);
        assert_eq!((out.width, out.height), (5, 1));
    }

    #[test]
    fn raw_bounds_are_inclusive_and_degenerate_ranges_are_empty() {
        let r = DepthRange::default();
        assert_eq!(r.raw_bounds(0.001), (800, 3500));
        assert_eq!(r.raw_bounds(1.0 / 5000.0), (4000, 17500));
        assert_eq!(r.raw_bounds(0.0001), (8000, 35000));
        let all = DepthRange {
            min_m: 0.0,
            max_m: 1e9,
        };
        assert_eq!(all.raw_bounds(0.001), (1, u16::MAX));
        for bad in [
            DepthRange {
                min_m: 2.0,
                max_m: 1.0,
            },
            DepthRange {
                min_m: f32::NAN,
                max_m: 1.0,
            },
            DepthRange {
                min_m: 100.0,
                max_m: 200.0,
            },
        ] {
            let (lo, hi) = bad.raw_bounds(0.001);
            assert!(lo > hi, "{bad:?}");
        }
        let (lo, hi) = r.raw_bounds(0.0);
        assert!(lo > hi);
    }

    #[test]
    fn malformed_frame_gives_empty_cloud() {
        let f = frame(5, 3, vec![2000; 14], 0.001);
        let mut out = PointCloud::from_points(vec![Point::origin(); 3]);
        project_depth(&f, &DepthRange::default(), &mut out);
        assert!(out.is_empty() && out.width == 0 && out.height == 1);
    }

    #[test]
    fn second_projection_reuses_the_buffer() {
        let f = frame(64, 48, vec![1500; 64 * 48], 0.001);
        let mut out = PointCloud::new();
        project_depth(&f, &DepthRange::default(), &mut out);
        let (cap, ptr) = (out.points.capacity(), out.points.as_ptr());
        project_depth(&f, &DepthRange::default(), &mut out);
        assert_eq!((out.points.capacity(), out.points.as_ptr()), (cap, ptr));
        assert_eq!(out.len(), 64 * 48);
    }

    #[test]
    fn transform_keeps_layout_nan_and_moves_viewpoint() {
        let iso = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f32::consts::FRAC_PI_2),
        );
        let c = PointCloud::organized(
            2,
            2,
            vec![
                Point::new(1.0, 0.0, 0.0),
                NAN_POINT,
                Point::new(0.0, 1.0, 0.0),
                Point::new(0.0, 0.0, 1.0),
            ],
        )
        .unwrap();
        let mut out = PointCloud::new();
        transform_into(&iso, &c, &mut out);
        assert_eq!((out.width, out.height), (2, 2));
        // Rz(90deg) * (1,0,0) = (0,1,0), then + (1,2,3).
        assert!((out.points[0] - Point::new(1.0, 3.0, 3.0)).norm() < 1e-6);
        assert!(!is_finite(&out.points[1]));
        assert!((out.points[2] - Point::new(0.0, 2.0, 3.0)).norm() < 1e-6);
        assert!((out.viewpoint.translation.vector - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-6);
        let mut inplace = c.clone();
        transform_cloud(&iso, &mut inplace);
        assert_eq!(inplace.points[0], out.points[0]);
        assert_eq!(inplace.points[3], out.points[3]);
    }
}
