//! `[camera]`: the depth camera — pinhole intrinsics, image size, depth scale and valid range,
//! its time offset against the IMU, and the extrinsic `t_imu_cam`.

use anyhow::bail;
use maploc_cloud::projection::DepthRange;
use maploc_geom::{Extrinsic, Intrinsics, Pose, Rig};
use serde::{Deserialize, Serialize};

/// A partial `[camera]` section takes the Xtion's defaults for the keys it leaves out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Depth image width, pixels.
    pub width: u32,
    /// Depth image height, pixels.
    pub height: u32,
    /// Metres per raw depth unit (0.001 = millimetres; TUM files use 0.0002).
    pub depth_scale_m: f32,
    /// Valid depth; anything outside becomes NaN.
    #[serde(default)]
    pub depth_range: DepthRange,
    /// Seconds added to each depth frame's host timestamp to get its capture time on the IMU's
    /// clock (negative: the frame was taken before it was stamped).
    pub time_offset: f64,
    /// The camera's mounting: maps CAM (optical) points into IMU coordinates.
    #[serde(default)]
    pub t_imu_cam: Extrinsic,
}

impl Default for CameraConfig {
    /// An Xtion PRO LIVE at 640x480, intrinsics from its field of view (1.0145 x 0.7898 rad).
    fn default() -> Self {
        let k = Intrinsics::xtion_vga();
        CameraConfig {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: 640,
            height: 480,
            depth_scale_m: 0.001,
            depth_range: DepthRange::default(),
            time_offset: 0.0,
            t_imu_cam: Extrinsic::default(),
        }
    }
}

impl CameraConfig {
    #[allow(dead_code)] // API for the run/replay wiring.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            fx: self.fx,
            fy: self.fy,
            cx: self.cx,
            cy: self.cy,
        }
    }

    /// `t_imu_cam`: maps CAM points into IMU coordinates (after [`CameraConfig::validate`]).
    #[allow(dead_code)] // API for the run wiring; exercised by the tests below.
    pub fn t_imu_cam(&self) -> Pose {
        self.t_imu_cam
            .pose()
            .expect("validated: [camera.t_imu_cam] is a rigid transform")
    }

    /// The rig as the localizer takes it: this section is its only home.
    pub fn rig(&self) -> Rig {
        Rig {
            t_imu_cam: self.t_imu_cam,
            time_offset: self.time_offset,
        }
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        for (key, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("[camera] {key} = {v}: must be a positive number of pixels");
            }
        }
        for (key, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                bail!("[camera] {key} = {v}: must be a finite number of pixels");
            }
        }
        if self.width == 0 || self.height == 0 {
            bail!("[camera] width and height must be at least 1 pixel");
        }
        if !(self.depth_scale_m.is_finite() && self.depth_scale_m > 0.0) {
            bail!(
                "[camera] depth_scale_m = {}: must be a positive number of metres per unit",
                self.depth_scale_m
            );
        }
        let r = &self.depth_range;
        if !(r.min_m.is_finite() && r.max_m.is_finite() && 0.0 <= r.min_m && r.min_m < r.max_m) {
            bail!(
                "[camera.depth_range] min_m = {}, max_m = {}: need 0 <= min_m < max_m, metres",
                r.min_m,
                r.max_m
            );
        }
        if !self.time_offset.is_finite() {
            bail!("[camera] time_offset must be a finite number of seconds");
        }
        self.t_imu_cam
            .pose()
            .map_err(|e| anyhow::anyhow!("[camera.t_imu_cam].{e}"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_mounting_is_the_rigs() {
        // What the axes mean is geom's test (rig.rs); here: [camera] carries exactly that.
        let want = Extrinsic::default().pose().unwrap();
        assert_eq!(CameraConfig::default().t_imu_cam(), want);
        assert_eq!(
            CameraConfig::default().rig().t_imu_cam,
            Extrinsic::default()
        );
    }

    #[test]
    fn invalid_values_name_the_key() {
        type Breaker = fn(&mut CameraConfig);
        let cases: [(Breaker, &str); 9] = [
            (
                |c| c.t_imu_cam.rotation[2] = [0.0, -1.0, 1.0],
                "[camera.t_imu_cam].rotation",
            ), // the thesis text's typo
            (
                |c| c.t_imu_cam.translation_m[0] = f64::NAN,
                "[camera.t_imu_cam].translation_m",
            ),
            (|c| c.depth_range.max_m = 0.5, "[camera.depth_range]"),
            (|c| c.fx = 0.0, "[camera] fx"),
            (|c| c.fy = f64::INFINITY, "[camera] fy"),
            (|c| c.cy = f64::NAN, "[camera] cy"),
            (|c| c.width = 0, "[camera] width"),
            (|c| c.depth_scale_m = -0.001, "[camera] depth_scale_m"),
            (|c| c.time_offset = f64::NAN, "[camera] time_offset"),
        ];
        for (break_it, key) in cases {
            let mut c = CameraConfig::default();
            break_it(&mut c);
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains(key), "{e} lacks {key}");
        }
        assert!(CameraConfig::default().validate().is_ok());
    }
}
