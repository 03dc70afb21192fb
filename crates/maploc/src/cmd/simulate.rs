//! `maploc simulate OUT_DIR`: a synthetic sequence with ground truth, in the thesis layout.
//!
//! Writes `OUT_DIR/map.pcd` (MAP frame), `OUT_DIR/sequence_<n>/` (frames, IMU with our
//! Madgwick's orientation, origin, calibration rest recording, `groundtruth.txt`), and beside
//! them in the sequence directory: `true_biases.txt` (per IMU sample: `t_s bax bay baz bgx bgy
//! bgz`, m/s^2 and rad/s, body frame, the bias each sample contains), `flying_pixels.txt` (per
//! frame: `cloud_<k>.pcd` and the row-major indices of its mixed pixels),
//! `groundtruth_map_consistent.txt` (the truth moved with a misregistered map: what to score
//! against with `maploc eval --gt`) and `sim_info.json` (the configuration, true origin,
//! `t_map_world`, gravity in MAP, the kidnap jump, the true extrinsic and camera delay, the
//! IMU's axis errors).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use maploc_formats::pcd::{write_pcd, Encoding};
use maploc_formats::sequence::{files, sequence_dir, SequenceWriter};
use maploc_geom::pose::to_rows_3x4;
use maploc_sim::{
    simulate_with_progress, Clutter, DepthNoise, ExtrinsicError, Ghosting, ImuAxisErrors, ImuNoise,
    Kidnap, MapTilt, Misregistration, OriginError, SceneKind, SimConfig, SimOutput,
    TimeOffsetError, TrajectoryKind,
};

#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum SceneArg {
    Room,
    Corridor,
}

#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum TrajectoryArg {
    Thesis,
    Hover,
    Figure8,
    Aggressive,
}

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Map directory to create: `map.pcd` and `sequence_<n>/` go here.
    pub out_dir: PathBuf,
    #[arg(long, value_enum, default_value = "room")]
    pub scene: SceneArg,
    #[arg(long, value_enum, default_value = "figure8")]
    pub trajectory: TrajectoryArg,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sequence length, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub duration: f64,
    /// Sequence number n of `sequence_<n>/`.
    #[arg(long, default_value_t = 1)]
    pub sequence: u32,
    /// A MAP frame that is not level (the default tilt: 12 deg roll, -17 deg pitch, 35 deg yaw
    /// and an offset).
    #[arg(long)]
    pub tilted_map: bool,
    /// Kidnap the rig at T seconds (a jump of at least 0.5 m / 30 deg the IMU does not see).
    #[arg(long, value_name = "T")]
    pub kidnap: Option<f64>,
    /// Perturb origin.txt by CM centimetres and DEG degrees (random directions).
    #[arg(long, value_name = "CM,DEG")]
    pub origin_error: Option<String>,
    /// Depth resolution, e.g. 640x480 or 160x120 (intrinsics scale with it).
    #[arg(long, value_name = "WxH", default_value = "640x480")]
    pub resolution: String,
    /// Depth frame rate, Hz.
    #[arg(long, default_value_t = 30.0)]
    pub rate: f64,
    /// Camera stamps late by this many milliseconds relative to the IMU.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub time_offset_ms: f64,
    /// Exact depth: no noise, quantization, dropouts or flying pixels.
    #[arg(long)]
    pub no_depth_noise: bool,
    /// Exact IMU: no bias, noise or quantization.
    #[arg(long)]
    pub no_imu_noise: bool,
    /// Map surface sample spacing, metres.
    #[arg(long, default_value_t = 0.02)]
    pub map_spacing: f64,
    /// Aim for about this many map points instead of a spacing.
    #[arg(long)]
    pub map_points: Option<usize>,
    /// Ghost surfaces in the map as a map fused from many frames would have.
    #[arg(long)]
    pub ghosting: bool,
    /// Misregister the map against the truth by MIN..MAX centimetres, varying smoothly over
    /// the room (a rigid part plus a smooth warp, as between two visits), e.g. 1,4.
    /// `groundtruth_map_consistent.txt` is the truth moved with the map.
    #[arg(long, value_name = "MIN_CM,MAX_CM")]
    pub misregistration: Option<String>,
    /// Objects in the frames the map lacks, covering about PERCENT of the frames' points.
    #[arg(long, value_name = "PERCENT")]
    pub clutter: Option<f64>,
    /// IMU scale-factor errors between MIN and MAX percent per axis (random signs), e.g.
    /// 0.5,2.
    #[arg(long, value_name = "MIN_PCT,MAX_PCT")]
    pub imu_scale_error: Option<String>,
    /// IMU sensing axes tilted by DEG degrees from the body axes (random directions).
    #[arg(long, value_name = "DEG")]
    pub imu_misalignment: Option<f64>,
    /// IMU bias random walk: accelerometer m/s^2/sqrt(s), gyro rad/s/sqrt(s) (default
    /// 2e-4,2e-5).
    #[arg(long, value_name = "ACCEL,GYRO")]
    pub imu_bias_walk: Option<String>,
    /// The true extrinsic differs from the configured (default) one by CM centimetres and
    /// DEG degrees (random directions).
    #[arg(long, value_name = "CM,DEG")]
    pub extrinsic_error: Option<String>,
    /// The camera's true delay is MS milliseconds more than --time-offset-ms says.
    #[arg(long, value_name = "MS", allow_hyphen_values = true)]
    pub time_offset_error_ms: Option<f64>,
    /// Frames as ascii PCD instead of binary_compressed.
    #[arg(long)]
    pub ascii: bool,
    /// Also write the IMU as the HID trace a PhidgetSpatial 1044_1 would have sent (the
    /// format of tests/traces/), for `maploc run --imu-source trace:FILE`.
    #[arg(long, value_name = "FILE")]
    pub phidget_trace: Option<PathBuf>,
}

fn parse_resolution(s: &str) -> anyhow::Result<(u32, u32)> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--resolution {s:?}: expected WxH, e.g. 640x480"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .with_context(|| format!("--resolution {s:?}: {v:?} is not a pixel count"))
    };
    Ok((parse(w)?, parse(h)?))
}

/// `A,B` of two non-negative numbers for `--flag` (`form` e.g. "CM,DEG, e.g. 5,3").
fn parse_pair(flag: &str, s: &str, form: &str) -> anyhow::Result<(f64, f64)> {
    let (a, b) = s
        .split_once(',')
        .with_context(|| format!("--{flag} {s:?}: expected {form}"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .with_context(|| format!("--{flag} {s:?}: {v:?} is not a non-negative number"))
    };
    Ok((parse(a)?, parse(b)?))
}

fn parse_origin_error(s: &str) -> anyhow::Result<OriginError> {
    let (cm, deg) = parse_pair("origin-error", s, "CM,DEG, e.g. 5,3")?;
    Ok(OriginError {
        translation_m: cm / 100.0,
        rotation_deg: deg,
    })
}

/// The imperfections of real data the flags ask for (`--misregistration` ...
/// `--time-offset-error-ms`). Ranges are checked by `SimConfig::validate`.
fn apply_imperfections(args: &SimulateArgs, c: &mut SimConfig) -> anyhow::Result<()> {
    if let Some(s) = &args.misregistration {
        let (lo, hi) = parse_pair("misregistration", s, "MIN_CM,MAX_CM, e.g. 1,4")?;
        c.map.misregistration = Some(Misregistration {
            min_m: lo / 100.0,
            max_m: hi / 100.0,
            ..Misregistration::default()
        });
    }
    if let Some(pct) = args.clutter {
        c.clutter = Some(Clutter {
            fraction: pct / 100.0,
            ..Clutter::default()
        });
    }
    if args.imu_scale_error.is_some() || args.imu_misalignment.is_some() {
        let (lo, hi) = match &args.imu_scale_error {
            Some(s) => parse_pair("imu-scale-error", s, "MIN_PCT,MAX_PCT, e.g. 0.5,2")?,
            None => (0.0, 0.0),
        };
        c.imu.axis_errors = Some(ImuAxisErrors {
            scale_min: lo / 100.0,
            scale_max: hi / 100.0,
            misalignment_deg: args.imu_misalignment.unwrap_or(0.0),
        });
    }
    if let Some(s) = &args.imu_bias_walk {
        let (a, g) = parse_pair("imu-bias-walk", s, "ACCEL,GYRO, e.g. 1e-3,1e-4")?;
        c.imu.noise.accel_bias_walk = a;
        c.imu.noise.gyro_bias_walk = g;
    }
    if let Some(s) = &args.extrinsic_error {
        let (cm, deg) = parse_pair("extrinsic-error", s, "CM,DEG, e.g. 1.5,1")?;
        c.extrinsic_error = Some(ExtrinsicError {
            translation_m: cm / 100.0,
            rotation_deg: deg,
        });
    }
    if let Some(ms) = args.time_offset_error_ms {
        c.time_offset_error = Some(TimeOffsetError { seconds: ms * 1e-3 });
    }
    Ok(())
}

/// The simulator configuration the arguments describe.
pub fn config(args: &SimulateArgs) -> anyhow::Result<SimConfig> {
    let mut c = SimConfig {
        seed: args.seed,
        scene: match args.scene {
            SceneArg::Room => SceneKind::Room,
            SceneArg::Corridor => SceneKind::Corridor,
        },
        trajectory: match args.trajectory {
            TrajectoryArg::Thesis => TrajectoryKind::Thesis,
            TrajectoryArg::Hover => TrajectoryKind::Hover,
            TrajectoryArg::Figure8 => TrajectoryKind::Figure8,
            TrajectoryArg::Aggressive => TrajectoryKind::Aggressive,
        },
        duration_s: args.duration,
        ..SimConfig::default()
    };
    (c.camera.width, c.camera.height) = parse_resolution(&args.resolution)?;
    c.camera.rate_hz = args.rate;
    c.camera.time_offset_s = args.time_offset_ms * 1e-3;
    if args.no_depth_noise {
        c.camera.noise = DepthNoise::off();
    }
    if args.no_imu_noise {
        c.imu.noise = ImuNoise::off();
    }
    c.map.spacing_m = args.map_spacing;
    c.map.target_points = args.map_points;
    if args.ghosting {
        c.map.ghosting = Some(Ghosting::default());
    }
    if args.tilted_map {
        c.map_tilt = Some(MapTilt::default());
    }
    if let Some(t) = args.kidnap {
        c.kidnap = Some(Kidnap {
            t_s: t,
            ..Kidnap::default()
        });
    }
    if let Some(e) = &args.origin_error {
        c.origin_error = Some(parse_origin_error(e)?);
    }
    apply_imperfections(args, &mut c)?;
    c.validate().context("the simulate flags")?;
    Ok(c)
}

fn bar(len: u64, what: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(
        ProgressStyle::with_template(
            "{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    b.set_message(what.to_string());
    b
}

/// Beside `groundtruth.txt`: the truth moved with the (misregistered) map, TUM, `t_map_imu`;
/// equal to `groundtruth.txt` without `--misregistration`.
pub const MAP_CONSISTENT_TRUTH: &str = "groundtruth_map_consistent.txt";

pub fn run(args: SimulateArgs) -> anyhow::Result<()> {
    let cfg = config(&args)?;
    let seq_dir = sequence_dir(&args.out_dir, args.sequence);
    if seq_dir.join(files::PARAMETERS).exists() {
        bail!(
            "{} already holds a sequence: choose another --sequence or OUT_DIR",
            seq_dir.display()
        );
    }
    let render = bar(0, "rendering");
    let out = simulate_with_progress(&cfg, |done, total| {
        render.set_length(total as u64);
        render.set_position(done as u64);
    })
    .context("simulating")?;
    render.finish();
    write_output(&args.out_dir, args.sequence, &out, args.ascii)?;
    if let Some(path) = &args.phidget_trace {
        write_phidget_trace(path, &out.sequence)?;
    }
    eprintln!(
        "wrote {} frames, {} IMU samples, {} map points to {}",
        out.sequence.frames.len(),
        out.sequence.imu.len(),
        out.map.len(),
        args.out_dir.display()
    );
    Ok(())
}

/// The sequence's IMU as a 1044_1 (float reports) would have streamed it: attach, the
/// precision command, no gyro zeroing (the flight starts at once), each report 1 ms after
/// its sample.
fn write_phidget_trace(path: &Path, seq: &maploc_geom::Sequence) -> anyhow::Result<()> {
    use maploc_devices::phidget::tracegen::{append_session, SimDevice};
    use maploc_devices::phidget::{HidDeviceInfo, PhidgetConfig, Trace};
    let name = path.display().to_string();
    let samples: Vec<maploc_geom::ImuSample> = seq.imu.iter().map(|r| r.sample).collect();
    let Some(first) = samples.first() else {
        bail!("no IMU samples to write to {name}");
    };
    let device = SimDevice {
        info: HidDeviceInfo {
            release: 0x0505,
            serial: Some("sim".into()),
            in_len: 57,
            out_len: 25,
            path: name.clone(),
        },
        counter_start_ms: 0,
        latency_ns: 1_000_000,
        mag_every_other: false,
    };
    let cfg = PhidgetConfig {
        zero_gyro: false,
        ..PhidgetConfig::default()
    };
    let mut trace = Trace {
        name: name.clone(),
        lines: Vec::new(),
    };
    append_session(&mut trace, first.t, &device, &cfg, &samples).map_err(anyhow::Error::msg)?;
    let text = format!(
        "# The simulated IMU as a PhidgetSpatial 1044_1 (bcdDevice 0x0505) trace, written by\n\
         # maploc simulate --phidget-trace (maploc_devices::phidget::tracegen).\n{}",
        trace.to_text()
    );
    std::fs::write(path, text).with_context(|| format!("writing the IMU trace {name}"))?;
    eprintln!("wrote {} IMU reports to {name}", samples.len());
    Ok(())
}

/// Writes the map, the sequence and the simulator's extra truth files.
pub fn write_output(out_dir: &Path, n: u32, out: &SimOutput, ascii: bool) -> anyhow::Result<()> {
    std::fs::create_dir_all(out_dir)
        .with_context(|| format!("creating map directory {}", out_dir.display()))?;
    let map_path = out_dir.join(files::MAP);
    write_pcd(&map_path, &out.map, Encoding::BinaryCompressed)
        .with_context(|| format!("writing {}", map_path.display()))?;

    let seq = &out.sequence;
    let encoding = if ascii {
        Encoding::Ascii
    } else {
        Encoding::BinaryCompressed
    };
    let mut w = SequenceWriter::create(out_dir, n)?
        .with_zero(maploc_geom::MonoTime::ZERO)
        .with_encoding(encoding);
    let writing = bar((seq.frames.len() + seq.imu.len()) as u64, "writing");
    w.append_interleaved(seq, || writing.inc(1))?;
    w.write_origin(&seq.origin)?;
    w.write_calibration(&seq.calibration)?;
    w.write_ground_truth(&seq.ground_truth)?;
    let dir = w.dir().to_path_buf();
    // The sequence zero is MonoTime::ZERO: stamps are written as they are.
    let mc_path = dir.join(MAP_CONSISTENT_TRUTH);
    maploc_formats::tum::write_tum(&mc_path, &out.map_consistent_truth)
        .with_context(|| format!("writing {}", mc_path.display()))?;
    w.finish()?;
    writing.finish();

    let mut biases = String::from("# t_s bax bay baz bgx bgy bgz (m/s^2, rad/s, IMU body frame)\n");
    for b in &out.true_biases {
        let (a, g) = (b.accel, b.gyro);
        writeln!(
            biases,
            "{:.6} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}",
            b.t.as_secs_f64(),
            a.x,
            a.y,
            a.z,
            g.x,
            g.y,
            g.z
        )?;
    }
    write_file(&dir.join("true_biases.txt"), &biases)?;

    let mut flying =
        String::from("# cloud_<k>.pcd then the row-major indices of its mixed pixels\n");
    for (k, px) in out.flying_pixels.iter().enumerate() {
        write!(flying, "cloud_{}.pcd", k + 1)?;
        for p in px {
            write!(flying, " {p}")?;
        }
        flying.push('\n');
    }
    write_file(&dir.join("flying_pixels.txt"), &flying)?;

    let info = serde_json::json!({
        "config": out.config,
        "true_origin_3x4": to_rows_3x4(&out.true_origin),
        "origin_3x4": to_rows_3x4(&out.sequence.origin),
        "t_map_world_3x4": to_rows_3x4(&out.t_map_world),
        "gravity_map_mps2": [out.gravity_map.x, out.gravity_map.y, out.gravity_map.z],
        "camera_time_offset_s": out.config.camera.time_offset_s,
        "true_camera_delay_s": out.config.true_camera_delay_s(),
        "configured_t_imu_cam_3x4": to_rows_3x4(&out.config.t_imu_cam),
        "true_t_imu_cam_3x4": to_rows_3x4(&out.true_t_imu_cam),
        "imu_axes": out.imu_axes,
        "clutter_objects": out.scene.clutter.len(),
        "misregistration_rigid_world_3x4": out.misregistration.as_ref().map(|f| to_rows_3x4(&f.rigid())),
        "kidnap": out.kidnap.map(|k| serde_json::json!({
            "t_s": k.t.as_secs_f64(),
            "j_world_3x4": to_rows_3x4(&k.j_world),
            "translation_m": k.translation_m,
            "rotation_deg": k.rotation_rad.to_degrees(),
        })),
    });
    write_file(
        &dir.join("sim_info.json"),
        &serde_json::to_string_pretty(&info)?,
    )?;
    Ok(())
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_arguments_name_the_flag() {
        let e = parse_resolution("640by480").unwrap_err().to_string();
        assert!(e.contains("--resolution") && e.contains("WxH"), "{e}");
        let e = parse_resolution("640xabc").unwrap_err().to_string();
        assert!(e.contains("\"abc\""), "{e}");
        let e = parse_origin_error("5").unwrap_err().to_string();
        assert!(e.contains("--origin-error") && e.contains("CM,DEG"), "{e}");
        let e = parse_origin_error("5,-3").unwrap_err().to_string();
        assert!(e.contains("\"-3\""), "{e}");
        let o = parse_origin_error("5,3").unwrap();
        assert!((o.translation_m - 0.05).abs() < 1e-12 && o.rotation_deg == 3.0);
    }

    fn args_with(edit: impl FnOnce(&mut SimulateArgs)) -> SimulateArgs {
        let mut a = SimulateArgs {
            out_dir: PathBuf::from("unused"),
            scene: SceneArg::Room,
            trajectory: TrajectoryArg::Figure8,
            seed: 1,
            duration: 1.0,
            sequence: 1,
            tilted_map: false,
            kidnap: None,
            origin_error: None,
            resolution: "32x24".into(),
            rate: 10.0,
            time_offset_ms: 0.0,
            no_depth_noise: false,
            no_imu_noise: false,
            map_spacing: 0.2,
            map_points: None,
            ghosting: false,
            misregistration: None,
            clutter: None,
            imu_scale_error: None,
            imu_misalignment: None,
            imu_bias_walk: None,
            extrinsic_error: None,
            time_offset_error_ms: None,
            phidget_trace: None,
            ascii: false,
        };
        edit(&mut a);
        a
    }

    #[test]
    fn imperfection_flags_set_their_switches() {
        let c = config(&args_with(|a| {
            a.misregistration = Some("1,4".into());
            a.clutter = Some(15.0);
            a.imu_scale_error = Some("0.5,2".into());
            a.imu_misalignment = Some(0.5);
            a.imu_bias_walk = Some("1e-3,1e-4".into());
            a.extrinsic_error = Some("1.5,1".into());
            a.time_offset_error_ms = Some(-8.0);
        }))
        .unwrap();
        let m = c.map.misregistration.unwrap();
        assert!((m.min_m - 0.01).abs() < 1e-12 && (m.max_m - 0.04).abs() < 1e-12);
        assert!((c.clutter.unwrap().fraction - 0.15).abs() < 1e-12);
        let ax = c.imu.axis_errors.unwrap();
        assert!((ax.scale_min - 0.005).abs() < 1e-12 && (ax.scale_max - 0.02).abs() < 1e-12);
        assert_eq!(ax.misalignment_deg, 0.5);
        assert_eq!(c.imu.noise.accel_bias_walk, 1e-3);
        assert_eq!(c.imu.noise.gyro_bias_walk, 1e-4);
        let e = c.extrinsic_error.unwrap();
        assert!((e.translation_m - 0.015).abs() < 1e-12 && e.rotation_deg == 1.0);
        assert!((c.time_offset_error.unwrap().seconds + 0.008).abs() < 1e-12);
        // Misalignment alone: no scale error.
        let c = config(&args_with(|a| a.imu_misalignment = Some(0.3))).unwrap();
        assert_eq!(c.imu.axis_errors.unwrap().scale_max, 0.0);
    }

    #[test]
    fn bad_imperfection_flags_name_the_flag_or_field() {
        type Edit = fn(&mut SimulateArgs);
        let cases: [(Edit, &str); 6] = [
            (
                |a| a.misregistration = Some("4".into()),
                "--misregistration",
            ),
            (
                |a| a.misregistration = Some("4,1".into()),
                "map.misregistration.min_m/max_m",
            ),
            (|a| a.clutter = Some(90.0), "clutter.fraction"),
            (
                |a| a.imu_scale_error = Some("x,2".into()),
                "--imu-scale-error",
            ),
            (
                |a| a.imu_bias_walk = Some("1e-3,-1".into()),
                "--imu-bias-walk",
            ),
            (
                |a| a.time_offset_error_ms = Some(500.0),
                "time_offset_error.seconds",
            ),
        ];
        for (edit, needle) in cases {
            let e = config(&args_with(edit)).unwrap_err();
            let text = format!("{e:#}");
            assert!(text.contains(needle), "{needle}: {text}");
        }
    }

    #[test]
    fn writes_a_sequence_the_reader_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let args = SimulateArgs {
            out_dir: dir.path().to_path_buf(),
            scene: SceneArg::Room,
            trajectory: TrajectoryArg::Hover,
            seed: 3,
            duration: 0.5,
            sequence: 1,
            tilted_map: true,
            kidnap: None,
            origin_error: Some("5,3".into()),
            resolution: "32x24".into(),
            rate: 10.0,
            time_offset_ms: 0.0,
            no_depth_noise: false,
            no_imu_noise: false,
            map_spacing: 0.2,
            map_points: None,
            ghosting: false,
            misregistration: Some("1,4".into()),
            clutter: None,
            imu_scale_error: None,
            imu_misalignment: None,
            imu_bias_walk: None,
            extrinsic_error: None,
            time_offset_error_ms: None,
            ascii: false,
            phidget_trace: None,
        };
        let cfg = config(&args).unwrap();
        let out = maploc_sim::simulate(&cfg).unwrap();
        write_output(dir.path(), 1, &out, false).unwrap();
        let back = maploc_formats::sequence::read_sequence(dir.path(), 1).unwrap();
        assert_eq!(back.frames.len(), out.sequence.frames.len());
        assert_eq!(back.imu.len(), out.sequence.imu.len());
        assert_eq!(back.ground_truth.len(), out.sequence.ground_truth.len());
        let (dt, _) = maploc_geom::pose::pose_distance(&back.origin, &out.sequence.origin);
        assert!(dt < 1e-5);
        let seq = dir.path().join("sequence_1");
        let biases = std::fs::read_to_string(seq.join("true_biases.txt")).unwrap();
        assert_eq!(biases.lines().count(), out.true_biases.len() + 1);
        let mc = maploc_formats::tum::read_tum(seq.join(MAP_CONSISTENT_TRUTH)).unwrap();
        assert_eq!(mc.len(), out.map_consistent_truth.len());
        let (dt, _) =
            maploc_geom::pose::pose_distance(&mc[5].pose, &out.map_consistent_truth[5].pose);
        assert!(dt < 1e-5);
        let (dt, _) = maploc_geom::pose::pose_distance(&mc[5].pose, &back.ground_truth[5].pose);
        assert!(
            dt > 0.005,
            "the map-consistent truth moved with the map: {dt}"
        );
        // A second run into the same place is refused, naming the directory.
        let again = SequenceWriter::create(dir.path(), 1)
            .err()
            .unwrap()
            .to_string();
        assert!(again.contains("sequence_1"), "{again}");
    }
}
