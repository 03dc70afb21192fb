//! Depth frames and pinhole intrinsics.

use serde::{Deserialize, Serialize};

use crate::time::MonoTime;

/// Pinhole intrinsics of the depth image, pixels. `u = fx * x / z + cx`, `v = fy * y / z + cy`
/// with CAM optical axes (x right, y down, z forward).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// From a field of view, as OpenNI2 reports it (radians): `fx = W / (2 tan(h/2))`,
    /// `fy = H / (2 tan(v/2))`, principal point at the image centre (OpenNI2's own
    /// converter has no half-pixel offset; see build-and-devices.md section 6).
    pub fn from_fov(width: u32, height: u32, hfov_rad: f64, vfov_rad: f64) -> Self {
        Intrinsics {
            fx: width as f64 / (2.0 * (hfov_rad / 2.0).tan()),
            fy: height as f64 / (2.0 * (vfov_rad / 2.0).tan()),
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        }
    }

    /// The common PS1080 (Xtion) calibration at 640x480: fx = fy ~ 575.8 px.
    pub fn xtion_vga() -> Self {
        Intrinsics::from_fov(640, 480, 1.0145, 0.7898)
    }
}

/// A depth image: `u16` per pixel, 0 = no depth, `scale_m` metres per unit
/// (0.001 for 1 mm, 0.0001 for 100 um, 1/5000 for TUM).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthFrame {
    /// Capture time on the host monotonic clock.
    pub t: MonoTime,
    pub width: u32,
    pub height: u32,
    /// Row-major, `width * height` values.
    pub data: Vec<u16>,
    pub scale_m: f32,
    pub intrinsics: Intrinsics,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xtion_fov_gives_known_focal_length() {
        let k = Intrinsics::xtion_vga();
        assert!((k.fx - 575.8).abs() < 0.5, "fx = {}", k.fx);
        assert!((k.fy - 575.8).abs() < 1.5, "fy = {}", k.fy);
        assert_eq!((k.cx, k.cy), (320.0, 240.0));
    }
}
