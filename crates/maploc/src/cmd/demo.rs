//! `maploc demo`: simulate a furnished room and a figure-eight flight in memory, replay it
//! through the same path as `replay` in both modes, evaluate, and print a short table.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use maploc_fusion::real_engines::EngineParams;
use maploc_fusion::{LocalizerParams, Mode};
use maploc_sim::{simulate, SimConfig, TrajectoryKind};

use super::replay::{evaluate, print_summary, process, trajectory, write_outputs};

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output directory for the trajectories, summaries, result maps and plots.
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    /// Simulated flight duration, seconds (thesis mode, at ~20x the ESKF's cost per frame,
    /// dominates the run time).
    #[arg(long, default_value_t = 6.0)]
    pub duration: f64,
    /// Simulator seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// The thesis' measured frame time (thesis-digest §5, re-measured here).
const THESIS_MS_PER_FRAME: f64 = 546.0;

pub fn run(args: DemoArgs) -> anyhow::Result<()> {
    let mut cfg = SimConfig::small(TrajectoryKind::Figure8, args.duration);
    cfg.seed = args.seed;
    cfg.camera.width = 320;
    cfg.camera.height = 240;
    eprintln!(
        "simulating {:.0} s of a figure-eight in a furnished room ({}x{} depth at {} Hz, IMU at {} Hz)...",
        cfg.duration_s, cfg.camera.width, cfg.camera.height, cfg.camera.rate_hz, cfg.imu.rate_hz
    );
    let sim = simulate(&cfg).context("simulating the demo flight")?;
    let seq = &sim.sequence;
    let mut rows = Vec::new();
    for mode in [Mode::Eskf, Mode::Thesis] {
        let mut params = LocalizerParams {
            mode,
            ..Default::default()
        };
        params.rig = cfg.rig();
        let label = match mode {
            Mode::Eskf => "eskf",
            Mode::Thesis => "thesis",
        };
        let r = process(
            seq,
            &mut seq.frames.as_slice(),
            (&sim.map, None),
            &params,
            &EngineParams::default(),
            0.0,
            label,
        )?;
        println!("--- {label} ---");
        print_summary(&r);
        let a = evaluate(&seq.ground_truth, &trajectory(&r))?;
        let dir = args.out.join(label);
        write_outputs(
            &dir,
            1,
            &sim.map,
            &r,
            &seq.ground_truth,
            serde_json::json!({
                "mode": mode, "ate_m": a.translation_m.rmse, "rotation_rmse_deg": a.rotation_deg.rmse,
            }),
        )?;
        rows.push((label, a, r, dir));
    }
    println!();
    println!(
        "{:<8} {:>9} {:>10} {:>12} {:>7} {:>11} {:>10}",
        "mode", "ATE (cm)", "rot (deg)", "accepted", "LOST s", "ms/frame", "vs thesis"
    );
    for (label, a, r, _) in &rows {
        let ms = r.timings.frame_total.mean_ns() * 1e-6;
        println!(
            "{:<8} {:>9.2} {:>10.3} {:>5} / {:<5} {:>7.2} {:>11.2} {:>9.0}x",
            label,
            a.translation_m.rmse * 100.0,
            a.rotation_deg.rmse,
            r.frames_accepted(),
            r.frames_total,
            r.seconds_lost,
            ms,
            THESIS_MS_PER_FRAME / ms.max(1e-6)
        );
    }
    println!("(thesis pipeline: {THESIS_MS_PER_FRAME} ms per 640x480 frame; the demo frames are 320x240)");
    for (label, _, _, dir) in &rows {
        println!(
            "{label}: {}/{{trajectory.txt, filtered.txt, summary.json, sequence_1result.pcd, plot.svg}}",
            dir.display()
        );
    }
    Ok(())
}
