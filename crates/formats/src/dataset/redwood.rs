//! Open3D's Redwood layout: `depth/NNNNN.png` (mm, 0 = none), `trajectory.log` (per frame a
//! line `i j k` then its 4x4 camera-to-world matrix on 4 lines; frame `i` is
//! `depth/<i:05>.png`), `camera_primesense.json` (`width`, `height`, column-major 3x3
//! `intrinsic_matrix`); 30 Hz.

use std::path::Path;

use maploc_geom::{Intrinsics, MonoTime};

use super::text::{lines, numbers, pose_from_rows};
use super::{Dataset, DatasetError, DatasetFrame, Layout};

const FPS: f64 = 30.0;

fn read_intrinsics(path: &Path) -> Result<Intrinsics, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })?;
    let bad = |what: String| DatasetError::File {
        path: path.to_owned(),
        what,
    };
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let m: Vec<f64> = json["intrinsic_matrix"]
        .as_array()
        .map(|a| a.iter().filter_map(|v| v.as_f64()).collect())
        .unwrap_or_default();
    if m.len() != 9 || m[0] <= 0.0 || m[4] <= 0.0 {
        return Err(bad(format!(
            "`intrinsic_matrix` must be 9 numbers, column-major [fx, 0, 0, 0, fy, 0, cx, cy, 1], \
             found {m:?}"
        )));
    }
    Ok(Intrinsics {
        fx: m[0],
        fy: m[4],
        cx: m[6],
        cy: m[7],
    })
}

pub(super) fn open(dir: &Path) -> Result<Dataset, DatasetError> {
    let intrinsics = read_intrinsics(&dir.join("camera_primesense.json"))?;
    let log = dir.join("trajectory.log");
    let all = lines(&log)?;
    if all.len() % 5 != 0 {
        return Err(DatasetError::Line {
            path: log,
            line: all.last().map_or(1, |l| l.0),
            what: format!(
                "{} lines: each frame is a line `i j k` and 4 matrix rows, so the count must \
                 be a multiple of 5",
                all.len()
            ),
        });
    }
    let mut frames = Vec::with_capacity(all.len() / 5);
    for block in all.chunks(5) {
        let (line, head) = &block[0];
        let ids = numbers(&log, *line, head)?;
        let id = match ids.first() {
            Some(&i) if ids.len() == 3 && i >= 0.0 && i.fract() == 0.0 => i as u64,
            _ => {
                return Err(DatasetError::Line {
                    path: log,
                    line: *line,
                    what: format!("`{head}`: expected a frame header `i j k` (integers)"),
                })
            }
        };
        let mut m = Vec::with_capacity(16);
        for (l, row) in &block[1..] {
            let r = numbers(&log, *l, row)?;
            if r.len() != 4 {
                return Err(DatasetError::Line {
                    path: log,
                    line: *l,
                    what: format!("`{row}`: a matrix row is 4 numbers"),
                });
            }
            m.extend(r);
        }
        let t_world_cam = pose_from_rows(&m, &log, block[4].0)?;
        let depth = dir.join("depth").join(format!("{id:05}.png"));
        if !depth.is_file() {
            return Err(DatasetError::Line {
                path: log,
                line: *line,
                what: format!("frame {id}: depth image {} does not exist", depth.display()),
            });
        }
        frames.push(DatasetFrame {
            id,
            t: MonoTime::from_secs_f64(id as f64 / FPS),
            depth,
            t_world_cam,
        });
    }
    Ok(Dataset {
        layout: Layout::Redwood,
        dir: dir.to_owned(),
        frames,
        intrinsics,
        depth_unit_m: 0.001,
        invalid: None,
        gravity_world: None,
        accelerometer: Vec::new(),
    })
}
