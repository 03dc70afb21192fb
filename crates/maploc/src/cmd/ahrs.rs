//! `maploc ahrs IN OUT`: re-run our Madgwick filter over a recorded IMU file and write a thesis
//! `imus_data.txt` with the orientation column recomputed (to re-filter a recording with other
//! gains).
//!
//! IN is a thesis IMU file (12 columns, or 15 with our magnetometer columns) or a BROAD CSV
//! (recognised by its header). The input's own orientation column is ignored. Samples before
//! the filter initialises (it waits for a usable accelerometer, and a finite magnetometer unless
//! `--no-mag`) are left out of OUT, as the ROS node publishes nothing for them.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use maploc_formats::broad_csv::{is_broad_header, read_broad_csv};
use maploc_formats::sequence::{read_imu_file_with_warnings, write_imu_file};
use maploc_geom::{ImuRecord, ImuSample};
use maploc_imu::{Madgwick, MadgwickParams};

#[derive(Args, Debug)]
pub struct AhrsArgs {
    /// Input: a thesis imus_data.txt / imu_calibration.txt (with or without the mag columns)
    /// or a BROAD CSV.
    pub input: PathBuf,
    /// Output: a thesis imus_data.txt with the orientation recomputed.
    pub output: PathBuf,
    /// Madgwick gain beta (ROS `gain`).
    #[arg(long, default_value_t = MadgwickParams::default().beta)]
    pub beta: f64,
    /// Gyro drift bias gain zeta, rad/s (0 = off).
    #[arg(long, default_value_t = MadgwickParams::default().zeta)]
    pub zeta: f64,
    /// Ignore the magnetometer (IMU-only update; heading then drifts from an arbitrary start).
    #[arg(long)]
    pub no_mag: bool,
}

/// The kinds of input `ahrs` understands.
#[derive(Debug, PartialEq)]
enum InputKind {
    Thesis,
    Broad,
}

fn detect(path: &Path) -> anyhow::Result<InputKind> {
    let file = std::fs::File::open(path)
        .with_context(|| format!("cannot open the IMU file {}", path.display()))?;
    for line in std::io::BufReader::new(file).lines() {
        let line = line.with_context(|| format!("cannot read {}", path.display()))?;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        return Ok(if is_broad_header(line) {
            InputKind::Broad
        } else {
            InputKind::Thesis
        });
    }
    bail!("{}: the file is empty: no IMU samples", path.display())
}

fn read_samples(path: &Path) -> anyhow::Result<(InputKind, Vec<ImuSample>)> {
    let kind = detect(path)?;
    let samples = match kind {
        InputKind::Broad => read_broad_csv(path)?.samples,
        InputKind::Thesis => {
            let (records, warnings) = read_imu_file_with_warnings(path)?;
            for w in warnings {
                eprintln!("warning: {w}");
            }
            records.into_iter().map(|r| r.sample).collect()
        }
    };
    Ok((kind, samples))
}

pub fn run(args: AhrsArgs) -> anyhow::Result<()> {
    if !(args.beta.is_finite() && args.beta >= 0.0) {
        bail!(
            "--beta {} must be a finite number >= 0 (ROS default 0.1)",
            args.beta
        );
    }
    if !args.zeta.is_finite() {
        bail!(
            "--zeta {} must be a finite number (0 disables bias estimation)",
            args.zeta
        );
    }
    let params = MadgwickParams {
        beta: args.beta,
        zeta: args.zeta,
        use_mag: !args.no_mag,
    };
    let (kind, samples) =
        read_samples(&args.input).with_context(|| format!("reading {}", args.input.display()))?;
    let mut filter = Madgwick::new(params);
    let mut out: Vec<ImuRecord> = Vec::with_capacity(samples.len());
    let mut skipped = 0usize;
    for s in &samples {
        let orientation = filter.update(s);
        if filter.is_initialized() {
            out.push(ImuRecord {
                sample: *s,
                orientation,
            });
        } else {
            skipped += 1;
        }
    }
    if out.is_empty() {
        bail!(
            "{}: the filter never initialised over {} samples: it needs a non-zero accelerometer{} \
             (try --no-mag if the file has no magnetometer)",
            args.input.display(),
            samples.len(),
            if params.use_mag { " and a finite magnetometer not parallel to gravity" } else { "" }
        );
    }
    write_imu_file(&args.output, &out)
        .with_context(|| format!("writing {}", args.output.display()))?;
    let with_mag = samples.iter().filter(|s| s.mag.is_some()).count();
    println!(
        "{} ({:?}): {} samples, {} with magnetometer; beta {}, zeta {}, mag {}",
        args.input.display(),
        kind,
        samples.len(),
        with_mag,
        params.beta,
        params.zeta,
        if params.use_mag { "used" } else { "ignored" }
    );
    if skipped > 0 {
        println!("{skipped} samples before the filter initialised are not written");
    }
    let (roll, pitch, yaw) = filter.orientation().euler_angles();
    println!(
        "wrote {} records to {}; final attitude roll {:.2} pitch {:.2} yaw {:.2} deg (FIX = ENU)",
        out.len(),
        args.output.display(),
        roll.to_degrees(),
        pitch.to_degrees(),
        yaw.to_degrees()
    );
    Ok(())
}
