//! `maploc import IN OUT`: a public RGB-D dataset (7-Scenes, the 3DMatch-style split, TUM
//! RGB-D, Redwood) as a sequence `OUT/sequence_<n>/` that `maploc replay OUT -s <n>` runs:
//! the depth images as `clouds/cloud_<k>.png` with `depth_camera.txt`, MAP the dataset's world
//! made level, `groundtruth.txt` and `origin.txt` as `t_map_imu` (the dataset's camera poses
//! composed with `[camera.t_imu_cam]`), and an IMU stream synthesized from those poses with
//! its rest recording at the start pose — labelled synthetic in the sequence's README.md.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use maploc_formats::depth_png::DepthImage;
use maploc_formats::sequence::{DepthCamera, SequenceWriter};
use maploc_geom::{ImuRecord, MonoTime, StampedPose};
use maploc_sim::{imu_from_poses, ImuConfig};

use super::dataset::{open_level, DatasetArgs, LevelDataset};
use crate::config::Config;

#[derive(Args, Debug)]
pub struct ImportArgs {
    /// The dataset folder (7-Scenes: one seq-NN/ folder).
    pub input: PathBuf,
    /// Map directory: the sequence is written to OUT/sequence_<n>/.
    pub output: PathBuf,
    #[command(flatten)]
    pub dataset: DatasetArgs,
    /// Sequence number n of OUT/sequence_<n>/.
    #[arg(short = 's', long = "sequence", default_value_t = 1)]
    pub sequence: u32,
    /// Configuration file: [camera.t_imu_cam], [camera.depth_range] and the gravity magnitude
    /// of [localizer.eskf] are used (default: the built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Spline knot spacing, seconds (default: the frames' median spacing, at least 0.1 s):
    /// the synthesized IMU follows the poses smoothed over about one knot.
    #[arg(long = "knot-s")]
    pub knot_s: Option<f64>,
    /// Seed of the synthesized IMU's noise and bias.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// The knot spacing: the frames' median spacing, at least 0.1 s (tracked poses jitter by
/// millimetres from frame to frame; twice differentiated at 30 Hz that is metres per s^2).
fn default_knot_s(poses: &[StampedPose]) -> f64 {
    let mut gaps: Vec<f64> = poses
        .windows(2)
        .map(|w| w[1].t.secs_since(w[0].t))
        .collect();
    gaps.sort_by(f64::total_cmp);
    gaps.get(gaps.len() / 2).copied().unwrap_or(0.1).max(0.1)
}

pub fn run(args: ImportArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let level = open_level(&args.input, &args.dataset)?;
    let t_cam_imu = cfg.camera.t_imu_cam().inverse();
    let d = &level.dataset;
    let poses: Vec<StampedPose> = (0..d.frames.len())
        .map(|i| StampedPose {
            t: d.frames[i].t,
            pose: level.t_map_cam(i) * t_cam_imu,
        })
        .collect();
    let knot_s = args.knot_s.unwrap_or_else(|| default_knot_s(&poses));
    let imu_cfg = ImuConfig {
        gravity_mps2: cfg.localizer.eskf.gravity_magnitude,
        ..ImuConfig::default()
    };
    let imu = imu_from_poses(&poses, &imu_cfg, knot_s, args.seed)
        .map_err(anyhow::Error::msg)
        .context("synthesizing the IMU from the dataset's poses")?;

    let mut image = DepthImage::default();
    d.read_depth(0, &mut image)?;
    let mut camera = DepthCamera::new(image.width, image.height, d.intrinsics);
    camera.depth_unit_m = d.depth_unit_m;
    camera.depth_min_m = cfg.camera.depth_range.min_m;
    camera.depth_max_m = cfg.camera.depth_range.max_m;

    let zero = d.frames[0].t;
    let mut w = SequenceWriter::create(&args.output, args.sequence)?.with_zero(zero);
    w.write_camera(&camera)?;
    let mut next_imu = imu.imu.iter().peekable();
    for (i, frame) in d.frames.iter().enumerate() {
        while let Some(r) = next_imu.next_if(|r| r.sample.t < frame.t) {
            w.append_imu(r)?;
        }
        d.read_depth(i, &mut image)?;
        if (image.width, image.height) != (camera.width, camera.height) {
            bail!(
                "frame {} ({}): {}x{} pixels, the first frame has {}x{}",
                frame.id,
                frame.depth.display(),
                image.width,
                image.height,
                camera.width,
                camera.height
            );
        }
        w.append_depth_frame(frame.t, &image)?;
    }
    for r in next_imu {
        w.append_imu(r)?;
    }
    w.write_origin(&poses[0].pose)?;
    // The rest recording on its own clock from 0, as the simulator and recorder write it.
    let calibration: Vec<ImuRecord> = imu
        .calibration
        .iter()
        .map(|r| {
            let mut r = *r;
            r.sample.t = MonoTime(r.sample.t.nanos() + zero.nanos());
            r
        })
        .collect();
    w.write_calibration(&calibration)?;
    w.write_ground_truth(&poses)?;
    let dir = w.dir().to_path_buf();
    let counts = w.finish()?;
    write_readme(&dir, &args, &level, knot_s, &imu_cfg)?;
    let span = poses[poses.len() - 1].t.secs_since(zero);
    println!(
        "imported {} frames ({} {}..{}) and {} synthesized IMU samples over {span:.2} s into {}",
        counts.frames,
        d.layout.name(),
        d.frames[0].id,
        d.frames[d.frames.len() - 1].id,
        counts.imu,
        dir.display()
    );
    println!(
        "MAP levelled from {} (turned {:.1} deg); IMU synthetic (spline knots {knot_s:.3} s, seed {})",
        level.gravity_source,
        level.r_map_world.angle().to_degrees(),
        args.seed
    );
    Ok(())
}

fn write_readme(
    dir: &Path,
    args: &ImportArgs,
    level: &LevelDataset,
    knot_s: f64,
    imu: &ImuConfig,
) -> anyhow::Result<()> {
    let d = &level.dataset;
    let text = format!(
        "# Imported sequence — the IMU is SYNTHETIC\n\n\
         Made by `maploc import` from the {layout} dataset at `{input}`, frames {first}..{last} \
         ({n} frames, step {step}).\n\n\
         - `clouds/cloud_<k>.png`: the dataset's depth images, unchanged except that its \
         \"no depth\" value is written as 0; `depth_camera.txt` gives their intrinsics and unit.\n\
         - MAP is the dataset's world turned level ({deg:.2} deg) so gravity is along -z; the \
         gravity direction came from {gravity}.\n\
         - `groundtruth.txt` and `origin.txt` are `t_map_imu`: the dataset's camera poses \
         composed with `[camera.t_imu_cam]`. They are the dataset's poses, not a measurement \
         of ours.\n\
         - **`imus_data.txt` and `imu_calibration.txt` are synthetic**: the dataset has no IMU. \
         They are computed from the poses through a C2 cubic B-spline (knots {knot_s:.3} s \
         apart) — its acceleration and body rate — plus the PhidgetSpatial 1044 error model \
         of maploc's simulator (white noise, turn-on bias, bias random walk, quantization; seed \
         {seed}), at {rate} Hz, with a {cal} s rest recording at the start pose. They carry \
         whatever drift the poses have.\n",
        layout = d.layout.name(),
        input = args.input.display(),
        first = d.frames[0].id,
        last = d.frames[d.frames.len() - 1].id,
        n = d.frames.len(),
        step = args.dataset.step,
        deg = level.r_map_world.angle().to_degrees(),
        gravity = level.gravity_source,
        seed = args.seed,
        rate = imu.rate_hz,
        cal = imu.calibration_s,
    );
    let path = dir.join("README.md");
    std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
}
