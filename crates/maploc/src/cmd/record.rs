//! `maploc record OUT_DIR`: captures a sequence in the thesis layout
//! (`OUT_DIR/sequence_<n>/`) from the devices, the simulator or a recorded sequence, through
//! the recorder of `maploc_rt::record` (a writer thread the sensor threads never wait for;
//! synced each 0.5 s, counted each second: a kill or a power cut loses at most the last
//! second). `replay OUT_DIR -s N` reads it back.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};

use maploc_devices::{DepthSource, ImuSource};
use maploc_formats::sequence::CloudFormat;
use maploc_formats::storage::{ByteBudget, RealStorage, Storage};
use maploc_geom::{ImuRecord, Pose, Sequence};
use maploc_rt::record::{self, RecordParams, RecordSummary};
use maploc_rt::{depth_frames_of, PacedDepth, PacedImu, Pacer};

use crate::cmd::simulate::{SimulateArgs, TrajectoryArg};
use crate::config::Config;

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum DepthFormatArg {
    /// binary_compressed PCD clouds (PCL reads them), projected with `[camera] depth_range`.
    Pcd,
    /// The raw 16-bit depth images (`cloud_<k>.png` + `depth_camera.txt`).
    Png,
}

impl From<DepthFormatArg> for CloudFormat {
    fn from(f: DepthFormatArg) -> Self {
        match f {
            DepthFormatArg::Pcd => CloudFormat::Pcd,
            DepthFormatArg::Png => CloudFormat::Png,
        }
    }
}

#[derive(Args, Debug)]
pub struct RecordArgs {
    /// The map folder: the sequence goes to OUT_DIR/sequence_<N>/ (created; an existing
    /// sequence N is refused).
    pub out_dir: PathBuf,
    /// Where data comes from: `devices` (the Xtion and the PhidgetSpatial), `sim` (the
    /// simulator, rendered ahead; its map goes to OUT_DIR/map.pcd when there is none) or
    /// `sequence:DIR[:N]` (a recording, paced by its stamps).
    #[arg(long, default_value = "devices")]
    pub source: String,
    /// The sequence number N.
    #[arg(long, default_value_t = 1)]
    pub sequence: u32,
    /// Stop after this many seconds (default: at SIGINT / SIGTERM or the source's end).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seconds of IMU at the start kept as the rest recording (imu_calibration.txt; keep the
    /// rig still; a warning when it moved). 0: none.
    #[arg(long, default_value_t = 2.0)]
    pub rest: f64,
    /// The start pose `t_map_imu` (an origin.txt) to write as the sequence's origin.txt.
    #[arg(long)]
    pub origin: Option<PathBuf>,
    /// Also write the raw PhidgetSpatial HID reports (phidget_trace.txt, the trace format of
    /// maploc_devices::phidget::trace). With `sim` or `sequence:` there are no HID reports:
    /// the trace is what a PhidgetSpatial 1044 would have sent for the recorded samples.
    #[arg(long)]
    pub traces: bool,
    /// How frames are stored: `png` keeps up with 640x480 at 30 Hz on a 2-core machine, `pcd`
    /// (PCL-readable, 5x the bytes and 9x the CPU) does not (README, "Recording").
    #[arg(long, value_enum, default_value = "png")]
    pub depth_format: DepthFormatArg,
    /// Configuration file (`[camera] depth_range`, `[devices]`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Playback speed of a `sequence:` or `sim` source.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// `sim` source: the flight.
    #[arg(long, value_enum, default_value = "figure8")]
    pub sim_trajectory: TrajectoryArg,
    /// `sim` source: length of the flight, seconds (after the rest segment).
    #[arg(long, default_value_t = 10.0)]
    pub sim_duration: f64,
    #[arg(long, default_value_t = 1)]
    pub sim_seed: u64,
    /// `sim` source: depth resolution.
    #[arg(long, value_name = "WxH", default_value = "640x480")]
    pub sim_resolution: String,
    /// `sim` source: depth frame rate, Hz.
    #[arg(long, default_value_t = 30.0)]
    pub sim_rate: f64,
    /// `sim` source: spacing of the map's points, metres.
    #[arg(long, default_value_t = 0.02)]
    pub sim_map_spacing: f64,
    /// Testing: the disk is full after this many bytes (the recording must stop cleanly).
    #[arg(long, hide = true)]
    pub storage_byte_budget: Option<u64>,
}

/// Set by SIGINT / SIGTERM and by the end of the IMU source.
static STOP: AtomicBool = AtomicBool::new(false);

/// The recording's storage: the file system, behind a byte budget when testing one.
pub fn storage(byte_budget: Option<u64>) -> Arc<dyn Storage> {
    match byte_budget {
        Some(b) => Arc::new(ByteBudget::new(RealStorage, b)),
        None => Arc::new(RealStorage),
    }
}

/// A rest recording stamped on the same clock as the samples after it: moved, when its
/// stamps overlap them, to end one IMU period before the first (the simulator stamps its rest
/// recording from 0, as the flight).
pub fn rest_before(rest: &[ImuRecord], imu: &[ImuRecord]) -> Vec<ImuRecord> {
    let (Some(last), Some(first)) = (rest.last(), imu.first()) else {
        return rest.to_vec();
    };
    let period = match imu {
        [a, b, ..] => b.sample.t - a.sample.t,
        _ => 4_000_000,
    };
    let shift = (first.sample.t - last.sample.t) - period;
    if shift >= 0 {
        return rest.to_vec();
    }
    rest.iter()
        .map(|r| {
            let mut r = *r;
            r.sample.t = r.sample.t + shift;
            r
        })
        .collect()
}

fn sim_sequence(args: &RecordArgs) -> anyhow::Result<(Sequence, maploc_geom::PointCloud)> {
    // `simulate`'s own defaults for everything not asked here (its flags keep growing).
    #[derive(clap::Parser)]
    struct Sim {
        #[command(flatten)]
        args: SimulateArgs,
    }
    let argv = [
        "simulate".to_owned(),
        // Nothing is written there: the flight stays in memory.
        "unused".to_owned(),
        format!(
            "--trajectory={}",
            args.sim_trajectory
                .to_possible_value()
                .map_or("figure8".into(), |v| v.get_name().to_owned())
        ),
        format!("--seed={}", args.sim_seed),
        format!("--duration={}", args.sim_duration),
        format!("--resolution={}", args.sim_resolution),
        format!("--map-spacing={}", args.sim_map_spacing),
        format!("--rate={}", args.sim_rate),
    ];
    let sim_args = <Sim as clap::Parser>::try_parse_from(argv)
        .context("the simulator's settings")?
        .args;
    let mut sc = crate::cmd::simulate::config(&sim_args)?;
    // The simulated rig rests exactly as long as the rest segment asks.
    sc.imu.calibration_s = args.rest.max(0.0);
    eprintln!(
        "record: rendering the simulated flight ahead ({} s)",
        sc.duration_s
    );
    let sim = maploc_sim::simulate(&sc).context("simulating the flight")?;
    Ok((sim.sequence, sim.map))
}

pub fn run(args: RecordArgs) -> anyhow::Result<()> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if !(args.speed.is_finite() && args.speed > 0.0) {
        bail!("--speed {}: must be positive", args.speed);
    }
    if !(args.rest.is_finite() && args.rest >= 0.0) {
        bail!("--rest {}: must be a number of seconds >= 0", args.rest);
    }
    let origin = match &args.origin {
        Some(p) => Some(
            maploc_formats::sequence::read_origin(p)
                .with_context(|| format!("reading the origin {}", p.display()))?,
        ),
        None => None,
    };
    if args.source == "devices" {
        return devices::run(&args, &cfg, origin);
    }
    let (seq, name) = if args.source == "sim" {
        let (seq, map) = sim_sequence(&args)?;
        let map_path = maploc_formats::sequence::map_path(&args.out_dir);
        if !map_path.exists() {
            maploc_formats::sequence::write_map(
                &args.out_dir,
                &map,
                maploc_formats::pcd::Encoding::BinaryCompressed,
            )
            .context("writing the simulated map")?;
        }
        (seq, "simulator".to_owned())
    } else if let Some(spec) = args.source.strip_prefix("sequence:") {
        let (dir, n) = match spec.rsplit_once(':') {
            Some((d, n)) if n.parse::<u32>().is_ok() => (PathBuf::from(d), n.parse()?),
            _ => (PathBuf::from(spec), 1),
        };
        let seq = maploc_formats::sequence::read_sequence(&dir, n)
            .with_context(|| format!("reading sequence {n} of {}", dir.display()))?;
        (seq, format!("sequence {n} of {}", dir.display()))
    } else {
        bail!(
            "--source {}: expected devices, sim or sequence:DIR[:N]",
            args.source
        )
    };
    // The source's own rest recording comes first, so that --rest finds the rig at rest.
    let mut imu = rest_before(&seq.calibration, &seq.imu);
    imu.extend_from_slice(&seq.imu);
    if imu.is_empty() {
        bail!("{name}: no IMU samples");
    }
    let depth = depth_frames_of(&seq).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    let frame_size = depth.first().map_or((640, 480), |f| (f.width, f.height));
    let params = RecordParams {
        map_dir: args.out_dir.clone(),
        sequence: args.sequence,
        format: args.depth_format.into(),
        range: cfg.camera.depth_range,
        rest_s: args.rest,
        origin: Some(origin.unwrap_or(seq.origin)),
        frame_size,
        given_rest: Vec::new(),
        // No HID reports here: the trace is made from the recorded samples at the end.
        traces: false,
    };
    let recorder = start_recorder(&args, params)?;
    let t0 = imu[0].sample.t;
    let pacer = Pacer::starting_in(Duration::from_millis(100), t0, args.speed);
    let imu_source = PacedImu::new(&name, imu.iter().map(|r| r.sample).collect(), pacer);
    let depth_source = PacedDepth::new(&name, depth, pacer);
    let summary = record_from(&args, recorder, imu_source, depth_source, frame_size)?;
    if args.traces {
        let path = summary
            .dir
            .join(maploc_formats::sequence::files::PHIDGET_TRACE);
        synthetic_trace(&summary.dir, &path)?;
        println!(
            "record: --traces with --source {}: no HID reports exist; {} holds what a \
             PhidgetSpatial 1044_1 (firmware 0x0505) would have sent for the recorded samples",
            args.source,
            path.display()
        );
    }
    Ok(())
}

/// What a PhidgetSpatial 1044_1 would have sent for the recorded IMU lines (times on the
/// sequence clock), in the trace format: the trace path is exercised without hardware.
fn synthetic_trace(seq_dir: &std::path::Path, path: &std::path::Path) -> anyhow::Result<()> {
    use maploc_devices::phidget::tracegen::{append_session, SimDevice};
    use maploc_devices::phidget::{HidDeviceInfo, PhidgetConfig, Trace};
    let imus = seq_dir.join(maploc_formats::sequence::files::IMUS);
    let (records, _) = maploc_formats::sequence::read_imu_file_with_warnings(&imus)
        .with_context(|| format!("reading back {}", imus.display()))?;
    let samples: Vec<_> = records.iter().map(|r| r.sample).collect();
    let mut trace = Trace {
        name: path.display().to_string(),
        lines: Vec::new(),
    };
    let dev = SimDevice {
        info: HidDeviceInfo {
            release: 0x0505,
            serial: None,
            in_len: 57,
            out_len: 25,
            path: "synthetic".into(),
        },
        counter_start_ms: 0,
        latency_ns: 0,
        mag_every_other: false,
    };
    let attach = samples.first().map_or(maploc_geom::MonoTime::ZERO, |s| s.t);
    // No gyro zeroing: the driver would discard the 2 s after it.
    let cfg = PhidgetConfig {
        zero_gyro: false,
        ..PhidgetConfig::default()
    };
    append_session(&mut trace, attach, &dev, &cfg, &samples).map_err(anyhow::Error::msg)?;
    let text = format!(
        "# maploc record --traces: synthetic, what a PhidgetSpatial 1044_1 would have sent for \
         imus_data.txt (no HID device was recorded),\n# to the driver configured with \
         zero_gyro = false and the default mounting; times on the sequence clock\n{}",
        trace.to_text()
    );
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

fn start_recorder(args: &RecordArgs, params: RecordParams) -> anyhow::Result<record::Recorder> {
    let dir = maploc_formats::sequence::sequence_dir(&params.map_dir, params.sequence);
    let rest_s = params.rest_s;
    let recorder = record::start(params, storage(args.storage_byte_budget), |line| {
        eprintln!("record: {line}")
    })
    .context("starting the recording")?;
    println!(
        "record: recording to {} ({})",
        dir.display(),
        if rest_s > 0.0 {
            format!("the first {rest_s} s are the rest recording: keep the rig still")
        } else {
            "no rest recording".to_owned()
        }
    );
    Ok(recorder)
}

/// Runs the recorder on two sources until SIGINT / SIGTERM, `--duration` or the IMU's end.
fn record_from<I: ImuSource, D: DepthSource>(
    args: &RecordArgs,
    recorder: record::Recorder,
    imu_source: I,
    depth_source: D,
    frame_size: (u32, u32),
) -> anyhow::Result<RecordSummary> {
    ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst))
        .context("installing the SIGINT / SIGTERM handler")?;
    let started = Instant::now();
    let counters = recorder.counters.clone();
    let (imu_n, frame_n) = (AtomicU64::new(0), AtomicU64::new(0));
    let deadline = args
        .duration
        .map(|d| Instant::now() + Duration::from_secs_f64(d.max(0.0)));
    let summary = std::thread::scope(|s| {
        let stop = &STOP;
        let (imu_tap, frame_tap) = (recorder.imu, recorder.frames);
        let (imu_n, frame_n) = (&imu_n, &frame_n);
        s.spawn(move || {
            let madgwick = maploc_imu::Madgwick::new(maploc_imu::MadgwickParams::default());
            record::imu_record_loop(imu_source, madgwick, imu_tap, stop, imu_n)
        });
        s.spawn(move || {
            record::depth_record_loop(depth_source, frame_tap, frame_size, stop, frame_n)
        });
        let mut last_line = Instant::now();
        while !STOP.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(50));
            if deadline.is_some_and(|d| Instant::now() >= d) {
                STOP.store(true, Ordering::SeqCst);
            }
            if last_line.elapsed() >= Duration::from_secs(5) {
                last_line = Instant::now();
                eprintln!(
                    "record: {} IMU samples, {} frames read; {} and {} on disk; dropped {} \
                     frames",
                    imu_n.load(Ordering::Relaxed),
                    frame_n.load(Ordering::Relaxed),
                    counters.imu_synced.load(Ordering::Relaxed),
                    counters.frames_synced.load(Ordering::Relaxed),
                    counters.frames_dropped.load(Ordering::Relaxed)
                );
            }
        }
        // The sensor threads end and drop their taps: the writer finishes.
        record::wait(recorder.writer)
    });
    print_summary(&summary, started.elapsed());
    Ok(summary)
}

fn print_summary(s: &RecordSummary, took: Duration) {
    for w in &s.warnings {
        eprintln!("record: warning: {w}");
    }
    println!(
        "record summary: {} in {:.1} s",
        s.line(),
        took.as_secs_f64()
    );
}

/// `--source devices`: the Xtion and the PhidgetSpatial.
mod devices {
    use super::*;

    #[cfg(not(all(feature = "openni2", feature = "hid")))]
    pub fn run(_args: &RecordArgs, _cfg: &Config, _origin: Option<Pose>) -> anyhow::Result<()> {
        bail!(
            "--source devices: this maploc was built without the device features; build it \
             with `cargo build --release -p maploc --features openni2,hid`, or record the \
             simulator (--source sim) or a recording (--source sequence:DIR[:N])"
        )
    }

    #[cfg(all(feature = "openni2", feature = "hid"))]
    pub fn run(args: &RecordArgs, cfg: &Config, origin: Option<Pose>) -> anyhow::Result<()> {
        use maploc_devices::hid::HidrawTransport;
        use maploc_devices::phidget::{PhidgetImu, TeeTransport};
        use maploc_devices::reconnect::{Backoff, Reconnecting, ThreadSleeper};
        use maploc_devices::xtion::XtionSource;

        let mode = &cfg.devices.xtion.mode;
        let frame_size = (mode.width, mode.height);
        let params = RecordParams {
            map_dir: args.out_dir.clone(),
            sequence: args.sequence,
            format: args.depth_format.into(),
            range: cfg.camera.depth_range,
            rest_s: args.rest,
            origin,
            frame_size,
            given_rest: Vec::new(),
            traces: args.traces,
        };
        if origin.is_none() {
            eprintln!(
                "record: warning: no --origin: replay needs the start pose, add origin.txt (3x4 \
                 [R | t], t_map_imu) to the sequence by hand as the thesis did"
            );
        }
        // First, so that the trace holds the open and configuration handshake too.
        let mut recorder = start_recorder(args, params)?;
        let mut trace = recorder.trace.take();
        let hid = TeeTransport::new(
            HidrawTransport::new(cfg.devices.phidget.serial.clone()),
            move |t, e| {
                if let Some(tap) = trace.as_mut() {
                    tap.offer(t, e);
                }
            },
        );
        let imu = PhidgetImu::open(hid, cfg.devices.phidget.clone())
            .context("opening the PhidgetSpatial (`maploc devices` says what is plugged in)")?;
        let depth = XtionSource::open(cfg.devices.xtion.clone())
            .context("opening the Xtion (`maploc devices` says what is plugged in)")?;
        let backoff = Backoff {
            initial: Duration::from_millis(100),
            max: Duration::from_millis(500),
            factor: 2.0,
        };
        let mut imu = imu;
        // A re-open mid-recording must not zero the gyro: the rig may be moving.
        imu.set_zero_gyro(false);
        record_from(
            args,
            recorder,
            Reconnecting::new(imu, backoff, ThreadSleeper, 25),
            Reconnecting::new(depth, backoff, ThreadSleeper, 10),
            frame_size,
        )
        .map(|_| ())
    }
}

/// `run --record OUT_DIR`: the recorder for the daemon's threads, into the first free
/// `OUT_DIR/sequence_<n>/` (a restarted service starts a new sequence instead of failing).
/// The rest recording is the one the localizer started from (host clock).
pub fn start_for_run(
    out_dir: &std::path::Path,
    format: DepthFormatArg,
    byte_budget: Option<u64>,
    cfg: &Config,
    origin: Pose,
    rest: Vec<ImuRecord>,
    frame_size: (u32, u32),
) -> anyhow::Result<record::Recorder> {
    let sequence = (1..)
        .find(|n| {
            !maploc_formats::sequence::sequence_dir(out_dir, *n)
                .join(maploc_formats::sequence::files::CLOUDS)
                .exists()
        })
        .unwrap_or(1);
    let params = RecordParams {
        map_dir: out_dir.to_owned(),
        sequence,
        format: format.into(),
        range: cfg.camera.depth_range,
        rest_s: 0.0,
        origin: Some(origin),
        frame_size,
        given_rest: rest,
        traces: false,
    };
    let dir = maploc_formats::sequence::sequence_dir(out_dir, sequence);
    let recorder = record::start(params, storage(byte_budget), |line| {
        eprintln!("run: record: {line}")
    })
    .with_context(|| format!("starting the recording in {}", dir.display()))?;
    println!("run: recording to {}", dir.display());
    Ok(recorder)
}

/// The source's rest recording on the host clock of a paced source.
pub fn rest_on_host(rest: &[ImuRecord], imu: &[ImuRecord], pacer: &Pacer) -> Vec<ImuRecord> {
    rest_before(rest, imu)
        .into_iter()
        .map(|mut r| {
            r.sample.t = pacer.stamp(r.sample.t);
            r
        })
        .collect()
}
