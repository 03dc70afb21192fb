//! `maploc replay`: the thesis' processor. Runs a recorded sequence against a map through the
//! same localizer the daemon runs, in timestamp order, and writes the causal estimate.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;

use maploc_formats::sequence::SequenceIndex;
use maploc_fusion::driver::{self, DriverParams, FrameSource, Progress, RunResult};
use maploc_fusion::real_engines::{build_localizer, build_localizer_on, EngineParams};
use maploc_fusion::{LocalizerParams, Mode};
use maploc_geom::{CloudFrame, MonoTime, Point, PointCloud, Sequence, StampedPose};

use crate::config::Config;

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// Map directory: map.pcd and sequence_<n>/ (the thesis layout).
    pub map_dir: PathBuf,
    /// Sequence number (the thesis' -s).
    #[arg(short = 's', long = "sequence", default_value_t = 1)]
    pub sequence: u32,
    /// Thesis-mode moving-average size (the thesis' -f, 1..=50).
    #[arg(short = 'f', long = "filter-size")]
    pub filter_size: Option<usize>,
    /// Estimator: thesis or eskf (default from the config, eskf).
    #[arg(long)]
    pub mode: Option<Mode>,
    /// Configuration file (default: built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Output directory (default: the map directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// IMU calibration file written by `maploc calibrate`: its six-position accelerometer bias
    /// becomes thesis mode's offsets and the ESKF's initial accelerometer bias (the gyro bias
    /// comes from the sequence's own rest recording).
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Emulated processing latency of each frame's fix, milliseconds.
    #[arg(long = "latency-ms", default_value_t = 0.0)]
    pub latency_ms: f64,
}

/// Localizer parameters from the configuration: `[localizer]` plus the rig from `[camera]`.
pub fn localizer_params(cfg: &Config, mode: Option<Mode>) -> LocalizerParams {
    let mut p = cfg.localizer;
    if let Some(m) = mode {
        p.mode = m;
    }
    p.rig = cfg.camera.rig();
    p
}

/// A recorded sequence's clouds read from disk one at a time, into one reused buffer: a long
/// recording (3.7 MB per VGA cloud) need not fit in memory.
pub struct DiskFrames {
    index: SequenceIndex,
    frame: CloudFrame,
}

impl DiskFrames {
    /// Opens `<map_dir>/sequence_<n>/`: the returned sequence has the IMU stream, origin, rest
    /// recording and ground truth, and no clouds (they stay with the frame source).
    pub fn open(map_dir: &Path, n: u32) -> anyhow::Result<(Sequence, DiskFrames)> {
        let mut index = SequenceIndex::open(map_dir, n)
            .with_context(|| format!("reading sequence {n} of {}", map_dir.display()))?;
        for w in index.warnings.drain(..) {
            tracing::warn!("{w}");
        }
        let seq = Sequence {
            frames: Vec::new(),
            imu: std::mem::take(&mut index.imu),
            origin: index.origin,
            calibration: std::mem::take(&mut index.calibration),
            ground_truth: std::mem::take(&mut index.ground_truth),
        };
        let frame = CloudFrame {
            t: Default::default(),
            cloud: PointCloud::new(),
        };
        Ok((seq, DiskFrames { index, frame }))
    }
}

impl FrameSource for DiskFrames {
    type Error = String;
    fn len(&self) -> usize {
        self.index.frames.len()
    }
    fn stamp(&self, i: usize) -> maploc_geom::MonoTime {
        self.index.frames[i].t
    }
    fn load(&mut self, i: usize) -> Result<&CloudFrame, String> {
        self.frame.t = self
            .index
            .load_frame(i, &mut self.frame.cloud)
            .map_err(|e| e.to_string())?;
        Ok(&self.frame)
    }
}

/// The one processing path of `replay` and `demo`: localizer with the real engines, driven
/// over the IMU stream of `seq` and `frames`, with wall-clock stage timings and a progress
/// display.
pub fn process(
    seq: &Sequence,
    frames: &mut impl FrameSource<Error: std::fmt::Display>,
    (map, map_file): (&PointCloud, Option<&Path>),
    params: &LocalizerParams,
    engines: &EngineParams,
    latency_s: f64,
    label: &str,
) -> anyhow::Result<RunResult> {
    if seq.imu.is_empty() {
        bail!("the sequence has no IMU samples: nothing to localize");
    }
    // A map read from a file may have its index stored beside it.
    let mut loc = match map_file {
        Some(file) => {
            let index = crate::map_store::index_map(Some(file), map, &engines.map_index, label)?;
            build_localizer_on(params, engines, index, seq)?
        }
        None => build_localizer(params, engines, map, seq)?,
    };
    let t0 = Instant::now();
    let mut clock = || t0.elapsed().as_nanos() as u64;
    let bar = std::io::stderr().is_terminal().then(|| {
        let b = indicatif::ProgressBar::new(seq.imu.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {percent:>3}% {msg} eta {eta}",
            )
            .expect("static template")
            .progress_chars("=> "),
        );
        b.set_prefix(label.to_string());
        b
    });
    let mut last_pct = usize::MAX;
    let start = Instant::now();
    let mut progress = |p: &Progress| {
        let pct = p.imu_done * 100 / p.imu_total.max(1);
        match &bar {
            Some(b) => {
                b.set_position(p.imu_done as u64);
                b.set_message(format!("t={:.1}s {}", p.sequence_time_s, p.state.as_str()));
            }
            None if pct / 10 != last_pct / 10 => {
                // The thesis' progress line: percent, simulated time, processing time, remaining.
                let el = start.elapsed().as_secs_f64();
                let rem = if pct > 0 {
                    el * (100 - pct) as f64 / pct as f64
                } else {
                    0.0
                };
                eprintln!(
                    "{label}: {pct:3}%  sequence {:7.2} s  processing {el:7.2} s  remaining {rem:6.1} s  {}",
                    p.sequence_time_s,
                    p.state.as_str()
                );
                last_pct = pct;
            }
            None => {}
        }
    };
    let r = driver::run_frames(
        &mut loc,
        &seq.imu,
        frames,
        &DriverParams {
            latency_s,
            single_worker: false,
        },
        &mut clock,
        &mut progress,
    );
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let r = r.map_err(|e| anyhow::anyhow!("{e}"))?;
    for f in r.frames.iter().filter(|f| !f.verdict.is_accepted()) {
        tracing::info!(
            "{label}: frame {} (t = {:.3} s) {} (inlier ratio {:?}, RMSE {:?} m, NIS {:?})",
            f.index,
            f.t_capture_s,
            f.verdict,
            f.inlier_ratio,
            f.inlier_rmse,
            f.nis
        );
    }
    Ok(r)
}

/// The written estimate: `t_map_imu` at IMU rate.
pub fn trajectory(r: &RunResult) -> Vec<StampedPose> {
    r.estimates
        .iter()
        .map(|e| StampedPose {
            t: e.t,
            pose: e.t_map_imu,
        })
        .collect()
}

/// Each frame's estimate at its capture time once its correction was applied, TUM: what
/// the localizer concluded about the frame, beside the live output between frames.
pub fn filtered_poses(r: &RunResult) -> Vec<StampedPose> {
    r.frames
        .iter()
        .map(|f| StampedPose {
            t: MonoTime::from_secs_f64(f.t_capture_s),
            pose: driver::pose_from_tum(&f.filtered_t_map_imu),
        })
        .collect()
}

fn ms(t: &maploc_fusion::driver::Timing) -> String {
    format!(
        "avg {:8.3} ms  max {:8.3} ms  min {:8.3} ms  (n={})",
        t.mean_ns() * 1e-6,
        t.max_ns as f64 * 1e-6,
        t.min_ns as f64 * 1e-6,
        t.count
    )
}

/// The end-of-run summary (the thesis printed avg/max/min per IMU sample and per cloud).
pub fn print_summary(r: &RunResult) {
    let t = &r.timings;
    println!(
        "IMU step (us)   avg {:.2} us  max {:.2} us  min {:.2} us",
        t.imu_step.mean_ns() * 1e-3,
        t.imu_step.max_ns as f64 * 1e-3,
        t.imu_step.min_ns as f64 * 1e-3
    );
    println!("frame prepare   {}", ms(&t.frame_prepare));
    println!("frame register  {}", ms(&t.frame_register));
    println!("frame total     {}", ms(&t.frame_total));
    println!(
        "frames: {} total, {} accepted, {} rejected, {} dropped; reacquired {}; rejections {:?}",
        r.frames_total,
        r.frames_accepted(),
        r.frames_rejected(),
        r.frames_dropped,
        r.stats.reacquired,
        r.stats.rejected_by_reason
    );
    println!(
        "time in state: TRACKING {:.2} s, DEGRADED {:.2} s, LOST {:.2} s",
        r.seconds_tracking, r.seconds_degraded, r.seconds_lost
    );
    if let Some(s) = &r.final_state {
        let [ax, ay, az] = s.accel_bias;
        let [gx, gy, gz] = s.gyro_bias.map(f64::to_degrees);
        let [mx, my, mz] = s.gravity_map;
        println!(
            "ESKF at the end: accel bias [{ax:.4}, {ay:.4}, {az:.4}] m/s^2, gyro bias \
             [{gx:.4}, {gy:.4}, {gz:.4}] deg/s (IMU axes), gravity in MAP [{mx:.4}, {my:.4}, {mz:.4}] m/s^2"
        );
    }
}

/// ATE (m, no alignment) and rotation RMSE (deg) against ground truth.
pub fn evaluate(gt: &[StampedPose], est: &[StampedPose]) -> anyhow::Result<maploc_eval::AteReport> {
    maploc_eval::ate(gt, est, &maploc_eval::AteOptions::default())
        .context("evaluating against ground truth")
}

/// Writes trajectory.txt, filtered.txt, summary.json, sequence_<n>result.pcd and plot.svg
/// into `dir`.
pub fn write_outputs(
    dir: &Path,
    n: u32,
    map: &PointCloud,
    r: &RunResult,
    gt: &[StampedPose],
    extra: serde_json::Value,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let traj = trajectory(r);
    let tpath = dir.join("trajectory.txt");
    maploc_formats::tum::write_tum(&tpath, &traj)
        .with_context(|| format!("cannot write {}", tpath.display()))?;
    let fpath = dir.join("filtered.txt");
    maploc_formats::tum::write_tum(&fpath, &filtered_poses(r))
        .with_context(|| format!("cannot write {}", fpath.display()))?;
    let spath = dir.join("summary.json");
    let mut summary = serde_json::to_value(r).context("serializing the summary")?;
    summary["extra"] = extra;
    std::fs::write(&spath, serde_json::to_string_pretty(&summary)?)
        .with_context(|| format!("cannot write {}", spath.display()))?;
    // The thesis' result: the map with the trajectory points drawn in (every 10th estimate).
    let mut drawn = map.clone();
    drawn.points.extend(traj.iter().step_by(10).map(|s| {
        let p = s.pose.translation.vector;
        Point::new(p.x as f32, p.y as f32, p.z as f32)
    }));
    drawn.set_unorganized();
    let ppath = dir.join(format!("sequence_{n}result.pcd"));
    maploc_formats::pcd::write_pcd(&ppath, &drawn, maploc_formats::pcd::Encoding::Binary)
        .with_context(|| format!("cannot write {}", ppath.display()))?;
    write_plot(&dir.join("plot.svg"), map, r, &traj, gt)
}

/// Top view (map, estimate, ground truth when present), the error panels against ground
/// truth, then per-frame fitness (mm RMS inliers) and processing time.
fn write_plot(
    path: &Path,
    map: &PointCloud,
    r: &RunResult,
    traj: &[StampedPose],
    gt: &[StampedPose],
) -> anyhow::Result<()> {
    use maploc_eval::plot::{Panel, Series, TimeSeriesPanel, TopView};
    use plotters::style::RGBColor;
    let stride = (map.points.len() / 20_000).max(1);
    let pts: Vec<Point> = map.points.iter().step_by(stride).copied().collect();
    let mut panels = if gt.is_empty() {
        let xy = traj
            .iter()
            .map(|s| (s.pose.translation.x, s.pose.translation.y))
            .collect();
        vec![Panel::TopView(TopView {
            title: "Top view (MAP x-y)".into(),
            trajectories: vec![Series::line("estimate", RGBColor(200, 30, 30), xy)],
            map_points: &pts,
            max_map_points: 20_000,
        })]
    } else {
        let res = maploc_eval::ate_residuals(gt, traj, &maploc_eval::AteOptions::default())
            .context("evaluating against ground truth")?;
        maploc_eval::plot::eval_figure(gt, &res, &pts)
    };
    let rmse = r
        .frames
        .iter()
        .map(|f| (f.t_capture_s, f.inlier_rmse.map_or(f64::NAN, |v| v * 1e3)))
        .collect();
    let ms = r
        .frames
        .iter()
        .map(|f| (f.t_capture_s, f.processing_ms))
        .collect();
    panels.push(Panel::TimeSeries(TimeSeriesPanel {
        title: "Per frame: registration inlier RMSE".into(),
        y_label: "mm".into(),
        series: vec![Series::dots("inlier RMSE", RGBColor(30, 90, 200), rmse)],
    }));
    panels.push(Panel::TimeSeries(TimeSeriesPanel {
        title: "Per frame: processing time (filters + registration)".into(),
        y_label: "ms".into(),
        series: vec![Series::dots("time", RGBColor(30, 150, 60), ms)],
    }));
    let mut svg = String::new();
    maploc_eval::plot::write_svg(&mut svg, &panels, maploc_eval::plot::FigureSize::default())
        .context("drawing the plot")?;
    std::fs::write(path, svg).with_context(|| format!("cannot write {}", path.display()))
}

/// The map of a map folder as the localizer uses it: a prepared map as it is, a raw one
/// through the `[map]` chain.
pub fn load_map(map_path: &Path, cfg: &Config) -> anyhow::Result<PointCloud> {
    let raw = maploc_formats::pcd::read_pcd(map_path)
        .with_context(|| format!("reading the map {}", map_path.display()))?;
    Ok(
        if crate::config::map::prepared_sidecar(map_path)?.is_some() {
            raw
        } else {
            let mut out = PointCloud::new();
            maploc_cloud::FilterChain::new(cfg.map.chain.clone()).apply(&raw, &mut out);
            out
        },
    )
}

pub fn run(args: ReplayArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let mut params = localizer_params(&cfg, args.mode);
    if let Some(f) = args.filter_size {
        params.thesis.filter_size = f;
    }
    if let Some(path) = &args.calibration {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the IMU calibration {}", path.display()))?;
        let cal =
            maploc_imu::calibration::ImuCalibration::from_toml(&text, &path.display().to_string())?;
        if let Some(six) = &cal.six_position {
            let b: [f64; 3] = six.accel_bias.into();
            params.thesis.six_position_offsets = Some(b);
            params.eskf.initial_accel_bias = Some(b);
        }
    }
    params.validate().context("invalid localizer settings")?;
    let (seq, mut frames) = DiskFrames::open(&args.map_dir, args.sequence)?;
    let map_path = args.map_dir.join("map.pcd");
    let map = load_map(&map_path, &cfg)?;
    let engines = EngineParams {
        frame: cfg.frame.chain.clone(),
        ..EngineParams::default()
    };
    let r = process(
        &seq,
        &mut frames,
        (&map, Some(&map_path)),
        &params,
        &engines,
        args.latency_ms * 1e-3,
        "replay",
    )?;
    print_summary(&r);
    let gt = &seq.ground_truth;
    if !gt.is_empty() {
        let a = evaluate(gt, &trajectory(&r))?;
        println!(
            "ATE {:.2} cm (RMSE, no alignment), rotation RMSE {:.3} deg, {} matched poses",
            a.translation_m.rmse * 100.0,
            a.rotation_deg.rmse,
            a.matched
        );
    }
    let out = args.out.unwrap_or_else(|| args.map_dir.clone());
    write_outputs(
        &out,
        args.sequence,
        &map,
        &r,
        gt,
        serde_json::json!({ "mode": params.mode }),
    )?;
    println!("wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(dir: &Path) -> ReplayArgs {
        ReplayArgs {
            map_dir: dir.to_path_buf(),
            sequence: 3,
            filter_size: None,
            mode: None,
            config: None,
            out: None,
            calibration: None,
            latency_ms: 0.0,
        }
    }

    #[test]
    fn clouds_streamed_from_disk_match_the_in_memory_run_and_a_bad_cloud_is_named() {
        let cfg = maploc_sim::SimConfig::small(maploc_sim::TrajectoryKind::Figure8, 1.0);
        let sim = maploc_sim::simulate(&cfg).unwrap();
        let dir = tempfile::tempdir().unwrap();
        maploc_formats::sequence::write_sequence(dir.path(), 1, &sim.sequence).unwrap();
        let params = LocalizerParams {
            rig: cfg.rig(),
            ..Default::default()
        };
        let engines = EngineParams::default();
        let (seq, mut frames) = DiskFrames::open(dir.path(), 1).unwrap();
        assert!(seq.frames.is_empty());
        assert_eq!(frames.len(), sim.sequence.frames.len());
        let streamed = process(
            &seq,
            &mut frames,
            (&sim.map, None),
            &params,
            &engines,
            0.0,
            "t",
        )
        .unwrap();
        let loaded = maploc_formats::sequence::read_sequence(dir.path(), 1).unwrap();
        let in_memory = process(
            &loaded,
            &mut loaded.frames.as_slice(),
            (&sim.map, None),
            &params,
            &engines,
            0.0,
            "t",
        )
        .unwrap();
        assert_eq!(streamed.estimates, in_memory.estimates);
        assert_eq!(streamed.frames_accepted(), sim.sequence.frames.len());

        let bad = frames.index.frames[5].path.clone();
        std::fs::write(&bad, "not a point cloud").unwrap();
        let (seq, mut frames) = DiskFrames::open(dir.path(), 1).unwrap();
        let e = format!(
            "{:#}",
            process(
                &seq,
                &mut frames,
                (&sim.map, None),
                &params,
                &engines,
                0.0,
                "t"
            )
            .unwrap_err()
        );
        assert!(e.contains(&bad.display().to_string()), "{e}");
    }

    #[test]
    fn a_missing_sequence_names_the_directory_and_number() {
        let dir = tempfile::tempdir().unwrap();
        let e = format!("{:#}", run(args(dir.path())).unwrap_err());
        assert!(
            e.contains("sequence 3") && e.contains(&dir.path().display().to_string()),
            "{e}"
        );
    }

    #[test]
    fn a_bad_filter_size_names_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = args(dir.path());
        a.filter_size = Some(99);
        let e = format!("{:#}", run(a).unwrap_err());
        assert!(e.contains("localizer.thesis.filter_size = 99"), "{e}");
    }

    #[test]
    fn a_missing_calibration_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = args(dir.path());
        a.calibration = Some(dir.path().join("nope.toml"));
        let e = format!("{:#}", run(a).unwrap_err());
        assert!(
            e.contains("IMU calibration") && e.contains("nope.toml"),
            "{e}"
        );
    }

    #[test]
    fn an_empty_sequence_is_refused_with_the_reason() {
        let e = process(
            &Sequence::default(),
            &mut [].as_slice(),
            (&PointCloud::new(), None),
            &LocalizerParams::default(),
            &EngineParams::default(),
            0.0,
            "t",
        )
        .unwrap_err();
        assert!(e.to_string().contains("no IMU samples"), "{e}");
    }
}
