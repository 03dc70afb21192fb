//! `maploc calibrate REST [--six-xp F --six-xn F ...] [-o OUT]`: IMU calibration from a rest
//! recording (thesis `imu_calibration.txt`, or a sequence directory holding one) and optionally
//! the six-position test, written as a TOML file the localizer reads
//! ([`maploc_imu::ImuCalibration`]). Prints the biases found.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::Args;
use maploc_formats::sequence::{read_calibration, read_imu_file_with_warnings};
use maploc_geom::{ImuRecord, ImuSample};
use maploc_imu::calibration::{mean_accel, rest_calibration, ImuCalibration};
use nalgebra::Vector3;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// Rest recording: a thesis IMU file (imu_calibration.txt) or a sequence directory (its
    /// imu_calibration.txt, honouring imu_calibration_params.txt).
    pub rest: PathBuf,
    /// Output calibration file (TOML).
    #[arg(short, long, default_value = "imu_calibration.toml")]
    pub out: PathBuf,
    /// Six-position test: recording with body +x pointing up (thesis IMU file).
    #[arg(long, requires_all = ["six_xn", "six_yp", "six_yn", "six_zp", "six_zn"])]
    pub six_xp: Option<PathBuf>,
    /// ... with -x up.
    #[arg(long, requires = "six_xp")]
    pub six_xn: Option<PathBuf>,
    /// ... with +y up.
    #[arg(long, requires = "six_xp")]
    pub six_yp: Option<PathBuf>,
    /// ... with -y up.
    #[arg(long, requires = "six_xp")]
    pub six_yn: Option<PathBuf>,
    /// ... with +z up.
    #[arg(long, requires = "six_xp")]
    pub six_zp: Option<PathBuf>,
    /// ... with -z up.
    #[arg(long, requires = "six_xp")]
    pub six_zn: Option<PathBuf>,
    /// Local gravity, m/s^2, for the six-position scale factors.
    #[arg(long, default_value_t = maploc_geom::STANDARD_GRAVITY)]
    pub gravity: f64,
}

fn read_rest(path: &Path) -> anyhow::Result<(Vec<ImuRecord>, PathBuf)> {
    if path.is_dir() {
        let (records, warnings) = read_calibration(path)
            .with_context(|| format!("reading the rest recording of {}", path.display()))?;
        for w in warnings {
            eprintln!("warning: {w}");
        }
        Ok((records, path.join("imu_calibration.txt")))
    } else {
        let (records, warnings) = read_imu_file_with_warnings(path)
            .with_context(|| format!("reading the rest recording {}", path.display()))?;
        for w in warnings {
            eprintln!("warning: {w}");
        }
        Ok((records, path.to_owned()))
    }
}

fn six_mean(path: &Path, what: &'static str) -> anyhow::Result<Vector3<f64>> {
    let (records, warnings) = read_imu_file_with_warnings(path).with_context(|| {
        format!(
            "reading the six-position recording ({what}) {}",
            path.display()
        )
    })?;
    for w in warnings {
        eprintln!("warning: {w}");
    }
    let samples: Vec<ImuSample> = records.into_iter().map(|r| r.sample).collect();
    mean_accel(&samples, what).with_context(|| path.display().to_string())
}

fn v(x: &Vector3<f64>, digits: usize) -> String {
    format!(
        "({:+.*}, {:+.*}, {:+.*})",
        digits, x.x, digits, x.y, digits, x.z
    )
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    if !(args.gravity.is_finite() && args.gravity > 0.0) {
        bail!(
            "--gravity {} must be a positive number of m/s^2",
            args.gravity
        );
    }
    let (records, rest_path) = read_rest(&args.rest)?;
    let rest = rest_calibration(&records).with_context(|| rest_path.display().to_string())?;
    let mut source = rest_path.display().to_string();

    let six_position = match (
        &args.six_xp,
        &args.six_xn,
        &args.six_yp,
        &args.six_yn,
        &args.six_zp,
        &args.six_zn,
    ) {
        (Some(xp), Some(xn), Some(yp), Some(yn), Some(zp), Some(zn)) => {
            let plus = [
                six_mean(xp, "+x up")?,
                six_mean(yp, "+y up")?,
                six_mean(zp, "+z up")?,
            ];
            let minus = [
                six_mean(xn, "-x up")?,
                six_mean(yn, "-y up")?,
                six_mean(zn, "-z up")?,
            ];
            let six = ImuCalibration::six_position_from_means(&plus, &minus, args.gravity)
                .context("six-position test")?;
            for p in [xp, xn, yp, yn, zp, zn] {
                source.push_str(&format!(", {}", p.display()));
            }
            Some(six)
        }
        (None, None, None, None, None, None) => None,
        // clap's `requires` rules make a partial set impossible.
        _ => bail!("the six-position test needs all six recordings (--six-xp ... --six-zn)"),
    };

    let cal = ImuCalibration {
        source,
        rest,
        six_position,
    };
    let text = cal.to_toml();
    let header = "# IMU calibration written by `maploc calibrate` (m/s^2, rad/s; body = IMU axes, \
                  FIX = the orientation filter's ENU frame).\n";
    std::fs::write(&args.out, format!("{header}{text}"))
        .with_context(|| format!("cannot write the calibration file {}", args.out.display()))?;

    let r = &cal.rest;
    println!(
        "rest recording {}: {} samples over {:.2} s",
        rest_path.display(),
        r.samples,
        r.duration_s
    );
    println!(
        "  gyro bias            {} rad/s = {} deg/s",
        v(&r.gyro_bias, 5),
        v(&r.gyro_bias.map(f64::to_degrees), 3)
    );
    println!(
        "  mean accel (body)    {} m/s^2, |g| = {:.4}",
        v(&r.mean_accel_body, 4),
        r.mean_accel_body.norm()
    );
    println!(
        "  mean accel (FIX)     {} m/s^2 (the thesis' calibration offset)",
        v(&r.mean_specific_force_fix, 4)
    );
    println!("  accel noise std      {} m/s^2", v(&r.accel_std, 5));
    println!("  gyro noise std       {} rad/s", v(&r.gyro_std, 6));
    if let Some(s) = &cal.six_position {
        println!("six-position test:");
        println!(
            "  offsets xp + xn      {} m/s^2 (thesis definition)",
            v(&s.offsets, 4)
        );
        println!("  accel bias           {} m/s^2", v(&s.accel_bias, 4));
        println!("  scale                {}", v(&s.scale, 5));
    }
    println!("wrote {}", args.out.display());
    Ok(())
}
