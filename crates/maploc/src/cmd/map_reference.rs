//! `maploc map reference`: the map-registered reference of a sequence. Each frame is
//! registered to the map from its ground-truth pose, with the localizer's own frame chain and
//! ICP, and the result written as a TUM trajectory of `t_map_imu`.
//!
//! Why: a map made on another visit (or by another tracker) disagrees with a sequence's given
//! poses by a few centimetres that no localizer can remove, since the map is what it
//! localizes against. Scored against this reference, an estimate's error is its own; scored
//! against the given poses, it includes the map's.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::Args;

use maploc_fusion::driver::FrameSource;
use maploc_fusion::real_engines::{build_localizer, EngineParams};
use maploc_fusion::{PoseEstimate, TrackingState};
use maploc_geom::pose::interpolate_at;
use maploc_geom::{Covariance6, StampedPose};

use super::replay::{load_map, localizer_params, DiskFrames};
use crate::config::Config;

#[derive(Args, Debug)]
pub struct ReferenceArgs {
    /// Map directory: map.pcd and sequence_<n>/ (as for replay).
    pub map_dir: PathBuf,
    /// Sequence number.
    #[arg(short = 's', long = "sequence", default_value_t = 1)]
    pub sequence: u32,
    /// Configuration file (its [frame], [icp] and [camera] are used).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Where to write the reference (TUM, t_map_imu at each registered frame's capture time).
    #[arg(long)]
    pub out: PathBuf,
}

/// How far the registration moved the given poses.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct ReferenceReport {
    pub frames: usize,
    pub registered: usize,
    /// Per registered frame: translation (m) and rotation (deg) from the given pose.
    pub moved: Vec<(f64, f64)>,
}

pub fn run(args: &ReferenceArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let (seq, mut frames) = DiskFrames::open(&args.map_dir, args.sequence)?;
    if seq.ground_truth.is_empty() {
        bail!(
            "sequence {} of {} has no groundtruth.txt: the reference registers each frame from \
             its given pose",
            args.sequence,
            args.map_dir.display()
        );
    }
    let map = load_map(&args.map_dir.join("map.pcd"), &cfg)?;
    let params = localizer_params(&cfg, None);
    let engines = EngineParams {
        frame: cfg.frame.chain.clone(),
        ..EngineParams::default()
    };
    let (_, mut cloud) = build_localizer(&params, &engines, &map, &seq)?.into_halves();
    let mut out = Vec::new();
    let mut report = ReferenceReport {
        frames: frames.len(),
        ..Default::default()
    };
    for i in 0..frames.len() {
        let frame = frames
            .load(i)
            .map_err(|e| anyhow::anyhow!("frame {i}: {e}"))?;
        let t = cloud.capture_time(frame);
        let Some(given) = interpolate_at(&seq.ground_truth, t) else {
            continue;
        };
        // Tracking from the given pose with a tight prior: one registration, no search.
        let predicted = PoseEstimate {
            t,
            t_map_imu: given,
            velocity_map: Default::default(),
            covariance: Covariance6::identity() * 1e-6,
            velocity_covariance_map: None,
            state: TrackingState::Tracking,
            anchored: true,
            quality: 1.0,
        };
        let c = cloud.on_frame(frame, &predicted);
        let Some(r) = c.registration.filter(|r| r.converged) else {
            continue;
        };
        report.registered += 1;
        report.moved.push((
            (r.transform.translation.vector - given.translation.vector).norm(),
            r.transform.rotation.angle_to(&given.rotation).to_degrees(),
        ));
        out.push(StampedPose {
            t,
            pose: r.transform,
        });
    }
    maploc_formats::tum::write_tum(&args.out, &out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    print_report(&report);
    println!("wrote {}", args.out.display());
    Ok(())
}

fn print_report(r: &ReferenceReport) {
    let mut t: Vec<f64> = r.moved.iter().map(|m| m.0 * 100.0).collect();
    let mut a: Vec<f64> = r.moved.iter().map(|m| m.1).collect();
    t.sort_by(f64::total_cmp);
    a.sort_by(f64::total_cmp);
    let q = |v: &[f64], f: f64| {
        v.get(((v.len() as f64 - 1.0) * f).round() as usize)
            .copied()
    };
    println!(
        "registered {} of {} frames from their given poses; moved median {:.2} cm / {:.2} deg, \
         max {:.2} cm / {:.2} deg",
        r.registered,
        r.frames,
        q(&t, 0.5).unwrap_or(f64::NAN),
        q(&a, 0.5).unwrap_or(f64::NAN),
        q(&t, 1.0).unwrap_or(f64::NAN),
        q(&a, 1.0).unwrap_or(f64::NAN),
    );
}
