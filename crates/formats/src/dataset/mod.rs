//! Public RGB-D datasets read as posed depth frames, for `maploc import` and `maploc map build`.
//! Four layouts, each in its own module:
//!
//! | layout | files | depth | poses |
//! |---|---|---|---|
//! | [`Layout::SevenScenes`] (Microsoft's 7-Scenes, one `seq-NN/` folder) | `frame-NNNNNN.depth.png`, `.pose.txt` | mm, 65535 = none; fx = fy = 585, cx = 320, cy = 240 | 4x4 camera-to-world; 30 Hz |
//! | [`Layout::Split`] (3DMatch style) | `depth/frame-NNNNNN.depth.png`, `pose/frame-NNNNNN.pose.txt`, `camera-intrinsics.txt`, optional `gravity-direction.txt` | mm, 0 = none | 4x4 camera-to-world; frame / 30 s |
//! | [`Layout::Tum`] (TUM RGB-D) | `depth.txt`, `depth/<t>.png`, `groundtruth.txt`, optional `accelerometer.txt` | 1/5000 m, 0 = none; fx = fy = 525, cx = 319.5, cy = 239.5 | TUM lines, interpolated at each depth stamp |
//! | [`Layout::Redwood`] (Open3D) | `depth/NNNNN.png`, `trajectory.log`, `camera_primesense.json` | mm, 0 = none | log format, camera-to-world; 30 Hz |
//!
//! Frames keep the dataset's own numbering ([`DatasetFrame::id`]) so a range means the same
//! frames as the dataset's file names. Poses are `T_world_cam` with CAM the optical frame.

mod error;
mod redwood;
mod seven_scenes;
mod split;
mod text;
mod tum_rgbd;

#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use maploc_geom::{Intrinsics, MonoTime, Pose};
use nalgebra::Vector3;

use crate::depth_png::{read_depth_png_into, DepthImage};

pub use error::DatasetError;

/// The dataset layouts [`open`] reads.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Layout {
    SevenScenes,
    Split,
    Tum,
    Redwood,
}

impl Layout {
    pub const ALL: [Layout; 4] = [
        Layout::SevenScenes,
        Layout::Split,
        Layout::Tum,
        Layout::Redwood,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Layout::SevenScenes => "7scenes",
            Layout::Split => "split",
            Layout::Tum => "tum",
            Layout::Redwood => "redwood",
        }
    }

    /// The file whose presence identifies the layout in a folder.
    fn marker(self) -> &'static str {
        match self {
            Layout::SevenScenes => "frame-000000.pose.txt",
            Layout::Split => "camera-intrinsics.txt",
            Layout::Tum => "depth.txt",
            Layout::Redwood => "trajectory.log",
        }
    }

    /// The layout of `dir`, from its marker file; an error lists the markers when none or more
    /// than one is present.
    pub fn detect(dir: &Path) -> Result<Layout, DatasetError> {
        let found: Vec<Layout> = Layout::ALL
            .into_iter()
            .filter(|l| dir.join(l.marker()).exists())
            .collect();
        match found.as_slice() {
            [one] => Ok(*one),
            _ => Err(DatasetError::Layout {
                dir: dir.to_owned(),
                found: found.iter().map(|l| l.name()).collect(),
            }),
        }
    }
}

/// One posed depth frame.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetFrame {
    /// The dataset's frame number (TUM: the position in `depth.txt`, from 0).
    pub id: u64,
    /// Capture time on the dataset's clock.
    pub t: MonoTime,
    pub depth: PathBuf,
    /// `T_world_cam`, CAM optical.
    pub t_world_cam: Pose,
}

/// A dataset's posed frames and what is needed to turn its depth images into clouds.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub layout: Layout,
    pub dir: PathBuf,
    pub frames: Vec<DatasetFrame>,
    pub intrinsics: Intrinsics,
    /// Metres per raw unit.
    pub depth_unit_m: f32,
    /// A raw value besides 0 that means "no depth" (7-Scenes: 65535).
    pub invalid: Option<u16>,
    /// Gravity direction in WORLD (unit, pointing down), when the dataset states it.
    pub gravity_world: Option<(Vector3<f64>, String)>,
    /// Accelerometer samples, CAM axes, m/s^2 (TUM's Kinect accelerometer).
    pub accelerometer: Vec<(MonoTime, Vector3<f64>)>,
}

/// Reads the dataset in `dir` (its index and poses; depth images stay on disk).
pub fn open(dir: &Path, layout: Layout) -> Result<Dataset, DatasetError> {
    if !dir.is_dir() {
        return Err(DatasetError::Missing {
            path: dir.to_owned(),
            what: "the dataset folder",
        });
    }
    let dataset = match layout {
        Layout::SevenScenes => seven_scenes::open(dir)?,
        Layout::Split => split::open(dir)?,
        Layout::Tum => tum_rgbd::open(dir)?,
        Layout::Redwood => redwood::open(dir)?,
    };
    if dataset.frames.is_empty() {
        return Err(DatasetError::Empty {
            dir: dir.to_owned(),
            layout: layout.name(),
        });
    }
    Ok(dataset)
}

impl Dataset {
    /// Keeps the frames with `first <= id <= last` and every `step`-th of those.
    pub fn select(&mut self, first: Option<u64>, last: Option<u64>, step: usize) {
        let (lo, hi) = (first.unwrap_or(0), last.unwrap_or(u64::MAX));
        let step = step.max(1);
        self.frames = std::mem::take(&mut self.frames)
            .into_iter()
            .filter(|f| (lo..=hi).contains(&f.id))
            .step_by(step)
            .collect();
    }

    /// Reads frame `i`'s depth image into `image` with "no depth" as 0 (the layout's other
    /// invalid value replaced), reusing its buffer.
    pub fn read_depth(&self, i: usize, image: &mut DepthImage) -> Result<(), DatasetError> {
        let frame = &self.frames[i];
        read_depth_png_into(&frame.depth, image).map_err(|source| DatasetError::Depth {
            frame: frame.id,
            source,
        })?;
        if let Some(bad) = self.invalid {
            for v in image.data.iter_mut().filter(|v| **v == bad) {
                *v = 0;
            }
        }
        Ok(())
    }
}
