//! TUM RGB-D: `depth.txt` (`<t_s> depth/<t_s>.png` per line), depth in 1/5000 m (0 = none),
//! `groundtruth.txt` (TUM trajectory of the optical frame, ~100 Hz, interpolated at each depth
//! stamp; a depth frame without a pose within [`MAX_GAP_S`] before and after it is left out),
//! optional `accelerometer.txt` (`<t_s> ax ay az`, the Kinect's, m/s^2 in CAM axes).
//! Intrinsics: the dataset's ROS default fx = fy = 525, cx = 319.5, cy = 239.5.

use std::path::Path;

use maploc_geom::{Intrinsics, MonoTime, Pose, StampedPose};
use nalgebra::Vector3;

use super::text::{lines, numbers};
use super::{Dataset, DatasetError, DatasetFrame, Layout};
use crate::tum::read_tum;

/// Largest gap, seconds, between a depth stamp and the ground-truth poses around it.
pub const MAX_GAP_S: f64 = 0.05;

const INTRINSICS: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

/// `(t_s, rest)` of a `<t_s> <rest>` line.
fn stamped<'a>(path: &Path, line: usize, text: &'a str) -> Result<(f64, &'a str), DatasetError> {
    let (t, rest) = text.split_once(char::is_whitespace).unwrap_or((text, ""));
    let t: f64 = t
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite())
        .ok_or_else(|| DatasetError::Line {
            path: path.to_owned(),
            line,
            what: format!("`{text}`: expected `<timestamp s> ...`"),
        })?;
    Ok((t, rest.trim()))
}

fn interpolate(gt: &[StampedPose], t: MonoTime) -> Option<Pose> {
    let i = gt.partition_point(|p| p.t <= t);
    let a = gt.get(i.checked_sub(1)?)?;
    let b = gt.get(i).unwrap_or(a);
    let max_gap = MonoTime::from_secs_f64(MAX_GAP_S).nanos();
    if t - a.t > max_gap || b.t - t > max_gap {
        return None;
    }
    maploc_geom::pose::interpolate_at(gt, t)
}

pub(super) fn open(dir: &Path) -> Result<Dataset, DatasetError> {
    let gt_path = dir.join("groundtruth.txt");
    if !gt_path.is_file() {
        return Err(DatasetError::Missing {
            path: gt_path,
            what: "the TUM ground truth",
        });
    }
    let gt = read_tum(&gt_path)?;
    let index = dir.join("depth.txt");
    let mut frames = Vec::new();
    for (n, (line, text)) in lines(&index)?.into_iter().enumerate() {
        let (t_s, name) = stamped(&index, line, &text)?;
        if name.is_empty() || name.contains(char::is_whitespace) {
            return Err(DatasetError::Line {
                path: index,
                line,
                what: format!("`{text}`: expected `<timestamp s> depth/<file>.png`"),
            });
        }
        let depth = dir.join(name);
        if !depth.is_file() {
            return Err(DatasetError::Line {
                path: index,
                line,
                what: format!("depth image {} does not exist", depth.display()),
            });
        }
        let t = MonoTime::from_secs_f64(t_s);
        if let Some(t_world_cam) = interpolate(&gt, t) {
            frames.push(DatasetFrame {
                id: n as u64,
                t,
                depth,
                t_world_cam,
            });
        }
    }
    let accel_path = dir.join("accelerometer.txt");
    let mut accelerometer = Vec::new();
    if accel_path.exists() {
        for (line, text) in lines(&accel_path)? {
            let v = numbers(&accel_path, line, &text)?;
            if v.len() != 4 {
                return Err(DatasetError::Line {
                    path: accel_path,
                    line,
                    what: format!("`{text}`: expected `<timestamp s> ax ay az`"),
                });
            }
            accelerometer.push((
                MonoTime::from_secs_f64(v[0]),
                Vector3::new(v[1], v[2], v[3]),
            ));
        }
    }
    Ok(Dataset {
        layout: Layout::Tum,
        dir: dir.to_owned(),
        frames,
        intrinsics: INTRINSICS,
        depth_unit_m: 1.0 / 5000.0,
        invalid: None,
        gravity_world: None,
        accelerometer,
    })
}
