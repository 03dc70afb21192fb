//! `maploc eval --gt GT.txt --est EST.txt`: trajectory error of an estimate against ground
//! truth, both TUM files (`timestamp tx ty tz qx qy qz qw`, seconds on the sequence clock,
//! `t_map_imu`). Prints a table of ATE (position and rotation, MAP frame, no alignment unless
//! `--align`) and RPE over `--delta-t` seconds and `--delta-d` metres; `--json` prints the same
//! report as JSON; `--plot` writes an SVG (top view and per-axis error over time).
//! The metrics are evo's (`evo_ape tum`, `evo_rpe tum`); see the `maploc_eval` docs.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;
use maploc_eval::plot::{eval_figure, write_svg, FigureSize};
use maploc_eval::{evaluate, AlignMode, EvalOptions, EvalReport, PairsFrom};
use maploc_formats::tum::read_tum;
use serde::Serialize;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Ground-truth trajectory (TUM).
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated trajectory (TUM).
    #[arg(long)]
    pub est: PathBuf,
    /// Write an SVG figure here.
    #[arg(long, value_name = "FILE.svg")]
    pub plot: Option<PathBuf>,
    /// Map (PCD, MAP frame) drawn under the top view of the plot, subsampled.
    #[arg(long, value_name = "MAP.pcd", requires = "plot")]
    pub map: Option<PathBuf>,
    /// Print the report as JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Align the estimate to the ground truth (SE(3) Umeyama, evo `--align`) before the ATE.
    #[arg(long)]
    pub align: bool,
    /// With --align: also correct the scale (Sim(3), evo `--correct_scale`).
    #[arg(long, requires = "align")]
    pub correct_scale: bool,
    /// Largest time difference, seconds, for associating stamps (evo `--t_max_diff`).
    #[arg(long, value_name = "S", default_value_t = 0.01)]
    pub max_diff: f64,
    /// RPE time delta, seconds (0 = skip).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub delta_t: f64,
    /// RPE travelled-distance delta, metres (0 = skip).
    #[arg(long, value_name = "M", default_value_t = 1.0)]
    pub delta_d: f64,
    /// Choose RPE pairs on the ground truth instead of the estimate (evo
    /// `--pairs_from_reference`).
    #[arg(long)]
    pub pairs_from_reference: bool,
}

/// The JSON document `--json` prints.
#[derive(Serialize)]
struct JsonOut<'a> {
    gt: String,
    est: String,
    #[serde(flatten)]
    report: &'a EvalReport,
}

fn optional_delta(name: &str, v: f64) -> anyhow::Result<Option<f64>> {
    if !v.is_finite() || v < 0.0 {
        bail!("--{name} must be a non-negative number of seconds/metres (0 skips it), got {v}");
    }
    Ok((v > 0.0).then_some(v))
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let opts = EvalOptions {
        max_diff_s: args.max_diff,
        align: match (args.align, args.correct_scale) {
            (false, _) => AlignMode::None,
            (true, false) => AlignMode::Se3,
            (true, true) => AlignMode::Sim3,
        },
        delta_t_s: optional_delta("delta-t", args.delta_t)?,
        delta_d_m: optional_delta("delta-d", args.delta_d)?,
        pairs_from: if args.pairs_from_reference {
            PairsFrom::Reference
        } else {
            PairsFrom::Estimate
        },
    };
    let gt = read_tum(&args.gt).context("cannot read the ground truth (--gt)")?;
    let est = read_tum(&args.est).context("cannot read the estimate (--est)")?;
    let (report, residuals) = evaluate(&gt, &est, &opts).with_context(|| {
        format!(
            "cannot evaluate {} against {}",
            args.est.display(),
            args.gt.display()
        )
    })?;

    if let Some(path) = &args.plot {
        let map = match &args.map {
            Some(m) => {
                maploc_formats::pcd::read_pcd(m)
                    .with_context(|| {
                        format!("cannot read the map for the plot (--map {})", m.display())
                    })?
                    .points
            }
            None => Vec::new(),
        };
        let mut svg = String::new();
        write_svg(
            &mut svg,
            &eval_figure(&gt, &residuals, &map),
            FigureSize::default(),
        )
        .context("cannot draw the plot")?;
        std::fs::write(path, svg)
            .with_context(|| format!("cannot write the plot to {}", path.display()))?;
    }

    if args.json {
        let out = JsonOut {
            gt: args.gt.display().to_string(),
            est: args.est.display().to_string(),
            report: &report,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("ground truth: {}", args.gt.display());
        println!("estimate:     {}", args.est.display());
        print!("{report}");
    }
    Ok(())
}
