//! `depth_camera.txt`: what turns the sequence's `clouds/cloud_<k>.png` depth images into the
//! organized CAM clouds a `.pcd` frame holds. One `key: value` per line, `#` comments, any order:
//!
//! ```text
//! # maploc depth camera
//! width: 640            image size, pixels (every PNG must have it)
//! height: 480
//! fx: 585               pinhole intrinsics, pixels: u = fx x / z + cx, v = fy y / z + cy
//! fy: 585
//! cx: 320
//! cy: 240
//! depth_unit_m: 0.001   metres per raw unit (optional, default 0.001: millimetres)
//! depth_min_m: 0.8      valid depth, metres, inclusive (optional: default every
//! depth_max_m: 3.5      non-zero value); outside it, and raw 0, a pixel is a NaN point
//! ```
//!
//! A pixel `(u, v)` with raw value `r` inside the range becomes `z = r * depth_unit_m`,
//! `x = (u - cx) z / fx`, `y = (v - cy) z / fy`: `maploc_cloud::project_depth` itself, so a PNG
//! frame reads back bit for bit as the frame a recorder would have projected and written as PCD.

use std::path::Path;

use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_geom::{DepthFrame, Intrinsics, MonoTime, PointCloud};

use super::error::{LineError, SequenceError};
use super::read::read_lines;
use super::write::write_synced;
use crate::depth_png::DepthImage;

/// The depth camera of a PNG-cloud sequence.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct DepthCamera {
    pub width: u32,
    pub height: u32,
    pub intrinsics: Intrinsics,
    /// Metres per raw unit.
    pub depth_unit_m: f32,
    /// Valid depth, metres, inclusive.
    pub depth_min_m: f32,
    pub depth_max_m: f32,
}

const KEYS: [&str; 9] = [
    "width",
    "height",
    "fx",
    "fy",
    "cx",
    "cy",
    "depth_unit_m",
    "depth_min_m",
    "depth_max_m",
];

impl DepthCamera {
    /// Millimetre depth, every non-zero value valid.
    pub fn new(width: u32, height: u32, intrinsics: Intrinsics) -> Self {
        DepthCamera {
            width,
            height,
            intrinsics,
            depth_unit_m: 0.001,
            depth_min_m: 0.0,
            depth_max_m: f32::INFINITY,
        }
    }

    /// Reads `depth_camera.txt`.
    pub fn read(path: impl AsRef<Path>) -> Result<Self, SequenceError> {
        let path = path.as_ref();
        let mut values: [Option<f64>; 9] = [None; 9];
        let mut last_line = 1;
        for (line_no, text, _) in read_lines(path)? {
            last_line = line_no;
            let text = text.split('#').next().unwrap_or("").trim();
            if text.is_empty() {
                continue;
            }
            let bad = |kind| SequenceError::line(path, line_no, kind);
            let (key, value) = text.split_once(':').ok_or_else(|| {
                bad(LineError::CameraLine {
                    text: text.to_owned(),
                })
            })?;
            let key = key.trim();
            let slot = KEYS.iter().position(|k| *k == key).ok_or_else(|| {
                bad(LineError::CameraKey {
                    key: key.to_owned(),
                })
            })?;
            if values[slot].is_some() {
                return Err(bad(LineError::CameraDuplicate { key: KEYS[slot] }));
            }
            let v: f64 = value.trim().parse().map_err(|_| {
                bad(LineError::CameraValue {
                    key: KEYS[slot],
                    text: value.trim().to_owned(),
                })
            })?;
            values[slot] = Some(v);
        }
        let need = |i: usize| {
            values[i].ok_or_else(|| {
                SequenceError::line(path, last_line, LineError::CameraMissing { key: KEYS[i] })
            })
        };
        let size = |i: usize| -> Result<u32, SequenceError> {
            let v = need(i)?;
            if v >= 1.0 && v <= u32::MAX as f64 && v.fract() == 0.0 {
                Ok(v as u32)
            } else {
                Err(SequenceError::line(
                    path,
                    last_line,
                    LineError::CameraRange {
                        key: KEYS[i],
                        value: v,
                        want: "a whole number of pixels >= 1",
                    },
                ))
            }
        };
        let camera = DepthCamera {
            width: size(0)?,
            height: size(1)?,
            intrinsics: Intrinsics {
                fx: need(2)?,
                fy: need(3)?,
                cx: need(4)?,
                cy: need(5)?,
            },
            depth_unit_m: values[6].unwrap_or(0.001) as f32,
            depth_min_m: values[7].unwrap_or(0.0) as f32,
            depth_max_m: values[8].unwrap_or(f64::INFINITY) as f32,
        };
        camera.check().map_err(|(key, value, want)| {
            SequenceError::line(path, last_line, LineError::CameraRange { key, value, want })
        })?;
        Ok(camera)
    }

    /// The first value that cannot be used, as (key, value, what it must be).
    fn check(&self) -> Result<(), (&'static str, f64, &'static str)> {
        let k = &self.intrinsics;
        for (key, v) in [("fx", k.fx), ("fy", k.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err((key, v, "a finite focal length > 0 pixels"));
            }
        }
        for (key, v) in [("cx", k.cx), ("cy", k.cy)] {
            if !v.is_finite() {
                return Err((key, v, "a finite number of pixels"));
            }
        }
        let unit = self.depth_unit_m as f64;
        if !(unit.is_finite() && unit > 0.0) {
            return Err(("depth_unit_m", unit, "finite metres per unit > 0"));
        }
        let (lo, hi) = (self.depth_min_m as f64, self.depth_max_m as f64);
        if !(lo.is_finite() && lo >= 0.0) {
            return Err(("depth_min_m", lo, "finite metres >= 0"));
        }
        if hi.is_nan() || hi < lo {
            return Err(("depth_max_m", hi, "metres >= depth_min_m"));
        }
        Ok(())
    }

    /// Writes `depth_camera.txt` (shortest exact decimals; an unbounded range is left out).
    pub fn write(&self, path: impl AsRef<Path>) -> Result<(), SequenceError> {
        let path = path.as_ref();
        write_synced(path, &self.to_text(path)?)
    }

    /// The text of `depth_camera.txt`; `path` names the file in the error.
    pub fn to_text(&self, path: &Path) -> Result<String, SequenceError> {
        if let Err((key, value, want)) = self.check() {
            return Err(SequenceError::Unwritable {
                path: path.to_owned(),
                what: format!("{key} = {value}: must be {want}"),
            });
        }
        let k = &self.intrinsics;
        let mut text = format!(
            "# maploc depth camera: intrinsics and depth unit of clouds/cloud_<k>.png\n\
             width: {}\nheight: {}\nfx: {}\nfy: {}\ncx: {}\ncy: {}\ndepth_unit_m: {}\n",
            self.width, self.height, k.fx, k.fy, k.cx, k.cy, self.depth_unit_m
        );
        if self.depth_min_m > 0.0 {
            text.push_str(&format!("depth_min_m: {}\n", self.depth_min_m));
        }
        if self.depth_max_m.is_finite() {
            text.push_str(&format!("depth_max_m: {}\n", self.depth_max_m));
        }
        Ok(text)
    }

    /// The valid depth as the projection takes it.
    pub fn depth_range(&self) -> DepthRange {
        DepthRange {
            min_m: self.depth_min_m,
            max_m: self.depth_max_m,
        }
    }

    /// Projects `image` into `out`, an organized CAM cloud (NaN where there is no valid depth),
    /// with `maploc_cloud`'s projection of a depth frame. The caller has checked that the image
    /// has the camera's size.
    pub fn project_into(&self, image: &mut DepthImage, out: &mut PointCloud) {
        // The frame borrows the image's pixels for the call (no copy) and gives them back.
        let frame = DepthFrame {
            t: MonoTime::ZERO,
            width: image.width,
            height: image.height,
            data: std::mem::take(&mut image.data),
            scale_m: self.depth_unit_m,
            intrinsics: self.intrinsics,
        };
        project_depth(&frame, &self.depth_range(), out);
        image.data = frame.data;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_text(text: &str) -> Result<DepthCamera, String> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("depth_camera.txt");
        std::fs::write(&path, text).unwrap();
        DepthCamera::read(&path).map_err(|e| e.to_string())
    }

    const SEVEN_SCENES: &str = "width: 640\nheight: 480\nfx: 585\nfy: 585\ncx: 320\ncy: 240\n";

    #[test]
    fn defaults_are_millimetres_and_every_nonzero_value() {
        let c = read_text(SEVEN_SCENES).unwrap();
        assert_eq!(
            c,
            DepthCamera::new(
                640,
                480,
                Intrinsics {
                    fx: 585.0,
                    fy: 585.0,
                    cx: 320.0,
                    cy: 240.0
                }
            )
        );
        assert_eq!(c.depth_range().raw_bounds(c.depth_unit_m), (1, u16::MAX));
    }

    #[test]
    fn write_then_read_is_identical() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("depth_camera.txt");
        let mut c = DepthCamera::new(
            160,
            120,
            Intrinsics {
                fx: 143.9,
                fy: 144.1,
                cx: 79.5,
                cy: 59.5,
            },
        );
        c.depth_unit_m = 1.0 / 5000.0;
        c.depth_min_m = 0.8;
        c.depth_max_m = 3.5;
        c.write(&path).unwrap();
        assert_eq!(DepthCamera::read(&path).unwrap(), c);
        // The range in raw TUM units, ends included.
        assert_eq!(c.depth_range().raw_bounds(c.depth_unit_m), (4000, 17500));
    }

    #[test]
    fn bad_files_name_the_line_and_the_key() {
        let cases = [
            (
                format!("{SEVEN_SCENES}colour: 3\n"),
                ":7:",
                "unknown key `colour`",
            ),
            (
                format!("{SEVEN_SCENES}fx: 500\n"),
                ":7:",
                "`fx` is given twice",
            ),
            (
                "width: 640\nheight: abc\n".to_string(),
                ":2:",
                "`height: abc`",
            ),
            ("width 640\n".to_string(), ":1:", "expected `key: value`"),
            (
                "width: 640\nheight: 480\n# no intrinsics\n".to_string(),
                ":3:",
                "`fx` is missing",
            ),
            (
                SEVEN_SCENES.replace("640", "640.5"),
                ":6:",
                "whole number of pixels",
            ),
            (
                SEVEN_SCENES.replace("fx: 585", "fx: -585"),
                ":6:",
                "`fx: -585`",
            ),
            (
                format!("{SEVEN_SCENES}depth_unit_m: 0\n"),
                ":7:",
                "depth_unit_m",
            ),
            (
                format!("{SEVEN_SCENES}depth_min_m: 2\ndepth_max_m: 1\n"),
                ":8:",
                "depth_max_m",
            ),
        ];
        for (text, line, what) in cases {
            let e = read_text(&text).unwrap_err();
            assert!(
                e.contains("depth_camera.txt") && e.contains(line) && e.contains(what),
                "{e}"
            );
        }
        let e = DepthCamera::read("/nonexistent/depth_camera.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/depth_camera.txt"), "{e}");
    }
}
