//! `maploc bench`: per-stage timings (projection, filters, registration, IMU step) on a
//! simulated 640x480 frame against the simulated room map, medians over repetitions.

use std::time::Instant;

use anyhow::Context;
use clap::Args;

use maploc_cloud::{project_depth, DepthRange, FilterChain};
use maploc_fusion::real_engines::{build_localizer, EngineParams};
use maploc_fusion::registrar::Registrar;
use maploc_fusion::{Effort, LocalizerParams};
use maploc_geom::{DepthFrame, Intrinsics, MonoTime, PointCloud};
use maploc_sim::{simulate, SimConfig, TrajectoryKind};

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Repetitions per stage.
    #[arg(long, default_value_t = 30)]
    pub reps: usize,
    /// Where the recording stage writes (and then removes) its frames: put it on the disk
    /// the recordings go to (default: the system's temporary directory).
    #[arg(long)]
    pub record_dir: Option<std::path::PathBuf>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let reps = args.reps.max(1);
    let cfg = SimConfig::default();
    let sim = simulate(&SimConfig {
        duration_s: 1.0,
        ..SimConfig::small(TrajectoryKind::Figure8, 1.0)
    })
    .context("simulating the benchmark scene")?;
    let full = simulate(&SimConfig {
        duration_s: 0.5,
        trajectory: TrajectoryKind::Hover,
        ..cfg.clone()
    })
    .context("simulating a 640x480 frame")?;
    let frame = &full.sequence.frames[full.sequence.frames.len() / 2];
    // A depth image from the frame's organized cloud (z in mm), for the projection stage.
    let k = cfg.camera.intrinsics();
    let depth = DepthFrame {
        t: MonoTime::ZERO,
        width: frame.cloud.width,
        height: frame.cloud.height,
        data: frame
            .cloud
            .points
            .iter()
            .map(|p| {
                if p.z.is_finite() {
                    (p.z * 1000.0).round() as u16
                } else {
                    0
                }
            })
            .collect(),
        scale_m: 0.001,
        intrinsics: Intrinsics { ..k },
    };
    let mut projected = PointCloud::new();
    let range = DepthRange::default();
    let t_proj: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            project_depth(&depth, &range, &mut projected);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let params = LocalizerParams::default();
    let mut loc = build_localizer(&params, &EngineParams::default(), &full.map, &full.sequence)?;
    let mut filtered = PointCloud::new();
    let mut chain = FilterChain::new(EngineParams::default().frame);
    let t_filt: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            chain.apply(&frame.cloud, &mut filtered);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let i = full.sequence.frames.len() / 2;
    let truth_t = full.frame_render_times[i];
    let truth = full
        .sequence
        .ground_truth
        .iter()
        .min_by_key(|g| (g.t - truth_t).abs())
        .map(|g| g.pose)
        .context("no ground truth")?;
    loc.cloud.prepare(frame);
    let source = loc.cloud.source().clone();
    let guess = truth
        * maploc_geom::pose::exp(&maploc_geom::Vector6::new(
            0.01, -0.01, 0.02, 0.03, -0.02, 0.02,
        ));
    let t_reg: Vec<f64> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            let _ = loc
                .cloud
                .registrar_mut()
                .align(&source, &guess, Effort::Full);
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    let imu = &sim.sequence.imu;
    let mut imu_loc = build_localizer(&params, &EngineParams::default(), &sim.map, &sim.sequence)?;
    let t = Instant::now();
    for r in imu {
        imu_loc.on_imu(r);
    }
    let imu_us = t.elapsed().as_secs_f64() * 1e6 / imu.len().max(1) as f64;
    let record_dir = args.record_dir.clone().unwrap_or_else(std::env::temp_dir);
    let record_dir = record_dir.join(format!("maploc-bench-{}", std::process::id()));
    // Two syncs' worth of frames at least.
    let record_frames = reps.max(30);
    let recording = [
        maploc_formats::sequence::CloudFormat::Pcd,
        maploc_formats::sequence::CloudFormat::Png,
    ]
    .map(|fmt| crate::cmd::bench_record::measure(&record_dir, &depth, range, fmt, record_frames));
    let _ = std::fs::remove_dir(&record_dir);
    let recording = recording.into_iter().collect::<anyhow::Result<Vec<_>>>()?;
    let (p, f, r) = (median(t_proj), median(t_filt), median(t_reg));
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "frame": format!("{}x{}", frame.cloud.width, frame.cloud.height),
                "map_points": full.map.len(),
                "projection_ms": p, "filters_ms": f, "registration_ms": r,
                "frame_total_ms": p + f + r, "imu_step_us": imu_us,
                "filtered_points": filtered.len(),
                "recording": recording.iter().map(|c| serde_json::json!({
                    "format": c.format.extension(),
                    "bytes_per_frame": c.bytes_per_frame,
                    "mb_per_s_at_30hz": c.mb_per_s_at_30hz(),
                    "cpu_ms_per_frame": c.cpu_ms,
                    "wall_ms_per_frame": c.wall_ms,
                })).collect::<Vec<_>>(),
            })
        );
    } else {
        println!(
            "frame {}x{}, map {} points, {} filtered points; medians of {reps}",
            frame.cloud.width,
            frame.cloud.height,
            full.map.len(),
            filtered.len()
        );
        println!("projection    {p:8.3} ms");
        println!("filters       {f:8.3} ms");
        println!("registration  {r:8.3} ms");
        println!(
            "frame total   {:8.3} ms (budget 10 ms, target 5 ms; thesis 546 ms)",
            p + f + r
        );
        println!("IMU step      {imu_us:8.3} us (budget 5 us)");
        for c in &recording {
            println!(
                "record {}    {:8.3} ms CPU, {:.3} ms wall per frame (30 Hz needs < 33.3), \
                 {:.0} kB per frame = {:.1} MB/s at 30 Hz; {record_frames} frames in {}",
                c.format.extension(),
                c.cpu_ms,
                c.wall_ms,
                c.bytes_per_frame / 1e3,
                c.mb_per_s_at_30hz(),
                record_dir.display()
            );
        }
    }
    Ok(())
}
