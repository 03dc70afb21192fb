//! Microsoft's 7-Scenes, one sequence folder (`<scene>/seq-NN/`): `frame-NNNNNN.depth.png`
//! (mm, 65535 = no depth) with `frame-NNNNNN.pose.txt` (4x4 camera-to-world), 30 Hz. The
//! intrinsics are the dataset documentation's: fx = fy = 585, cx = 320, cy = 240.

use std::path::Path;

use maploc_geom::{Intrinsics, MonoTime};

use super::text::read_pose_file;
use super::{Dataset, DatasetError, DatasetFrame, Layout};

pub(super) const FPS: f64 = 30.0;

pub(super) const INTRINSICS: Intrinsics = Intrinsics {
    fx: 585.0,
    fy: 585.0,
    cx: 320.0,
    cy: 240.0,
};

/// The `frame-NNNNNN.depth.png` files of `dir` with their numbers, in order, each with the
/// pose file `pose_dir/frame-NNNNNN.pose.txt`.
pub(super) fn posed_frames(dir: &Path, pose_dir: &Path) -> Result<Vec<DatasetFrame>, DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|source| DatasetError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let mut ids = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| DatasetError::Io {
            path: dir.to_owned(),
            source,
        })?;
        let name = entry.file_name();
        let Some(id) = name
            .to_str()
            .and_then(|n| n.strip_prefix("frame-"))
            .and_then(|n| n.strip_suffix(".depth.png"))
            .and_then(|n| n.parse::<u64>().ok())
        else {
            continue;
        };
        ids.push((id, name));
    }
    ids.sort();
    let mut frames = Vec::with_capacity(ids.len());
    for (id, name) in ids {
        let stem = name.to_string_lossy().replace(".depth.png", "");
        let pose = pose_dir.join(format!("{stem}.pose.txt"));
        if !pose.is_file() {
            return Err(DatasetError::Missing {
                path: pose,
                what: "the depth image's pose file",
            });
        }
        frames.push(DatasetFrame {
            id,
            t: MonoTime::from_secs_f64(id as f64 / FPS),
            depth: dir.join(&name),
            t_world_cam: read_pose_file(&pose)?,
        });
    }
    Ok(frames)
}

pub(super) fn open(dir: &Path) -> Result<Dataset, DatasetError> {
    Ok(Dataset {
        layout: Layout::SevenScenes,
        dir: dir.to_owned(),
        frames: posed_frames(dir, dir)?,
        intrinsics: INTRINSICS,
        depth_unit_m: 0.001,
        invalid: Some(u16::MAX),
        gravity_world: None,
        accelerometer: Vec::new(),
    })
}
