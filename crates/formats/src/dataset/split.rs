//! The 3DMatch-style split of a 7-Scenes excerpt: `depth/frame-NNNNNN.depth.png` (mm, 0 = no
//! depth), `pose/frame-NNNNNN.pose.txt` (4x4 camera-to-world), `camera-intrinsics.txt` (3x3),
//! optional `gravity-direction.txt` (a unit vector in WORLD); frame number / 30 = seconds.

use std::path::Path;

use maploc_geom::Intrinsics;
use nalgebra::Vector3;

use super::seven_scenes::posed_frames;
use super::text::all_numbers;
use super::{Dataset, DatasetError, Layout};

pub(super) const INTRINSICS_FILE: &str = "camera-intrinsics.txt";
pub(super) const GRAVITY_FILE: &str = "gravity-direction.txt";

/// A 3x3 intrinsic matrix `[fx 0 cx; 0 fy cy; 0 0 1]`, row by row.
fn read_intrinsics(path: &Path) -> Result<Intrinsics, DatasetError> {
    let nums = all_numbers(path)?;
    let m: Vec<f64> = nums.iter().map(|n| n.1).collect();
    let ok = m.len() == 9
        && m[0] > 0.0
        && m[4] > 0.0
        && [m[1], m[3], m[6], m[7]].iter().all(|v| v.abs() < 1e-9)
        && (m[8] - 1.0).abs() < 1e-9;
    if !ok {
        return Err(DatasetError::File {
            path: path.to_owned(),
            what: format!(
                "expected a 3x3 intrinsic matrix `fx 0 cx / 0 fy cy / 0 0 1` (fx, fy > 0), \
                 found {} numbers {m:?}",
                m.len()
            ),
        });
    }
    Ok(Intrinsics {
        fx: m[0],
        fy: m[4],
        cx: m[2],
        cy: m[5],
    })
}

/// A gravity direction: 3 numbers, normalized.
pub(super) fn read_gravity(path: &Path) -> Result<Vector3<f64>, DatasetError> {
    let m: Vec<f64> = all_numbers(path)?.iter().map(|n| n.1).collect();
    let g = (m.len() == 3).then(|| Vector3::new(m[0], m[1], m[2]));
    match g {
        Some(g) if g.norm() > 1e-6 => Ok(g.normalize()),
        _ => Err(DatasetError::File {
            path: path.to_owned(),
            what: format!("expected a gravity direction, 3 numbers not all 0, found {m:?}"),
        }),
    }
}

pub(super) fn open(dir: &Path) -> Result<Dataset, DatasetError> {
    let intrinsics_path = dir.join(INTRINSICS_FILE);
    let intrinsics = read_intrinsics(&intrinsics_path)?;
    for sub in ["depth", "pose"] {
        if !dir.join(sub).is_dir() {
            return Err(DatasetError::Missing {
                path: dir.join(sub),
                what: "the split layout's folder",
            });
        }
    }
    let gravity_path = dir.join(GRAVITY_FILE);
    let gravity_world = if gravity_path.exists() {
        Some((
            read_gravity(&gravity_path)?,
            gravity_path.display().to_string(),
        ))
    } else {
        None
    };
    Ok(Dataset {
        layout: Layout::Split,
        dir: dir.to_owned(),
        frames: posed_frames(&dir.join("depth"), &dir.join("pose"))?,
        intrinsics,
        depth_unit_m: 0.001,
        invalid: None,
        gravity_world,
        accelerometer: Vec::new(),
    })
}
