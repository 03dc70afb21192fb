//! `maploc run`: the live localizer (crates/rt) with the pose to the flight controller over
//! UDP MAVLink. The sources decide where data comes from; the threads and loops are the same
//! for every source.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use clap::Args;

use maploc_devices::reconnect::{Backoff, Reconnecting, ThreadSleeper};
use maploc_devices::{DepthSource, ImuSource};
use maploc_fusion::real_engines::{build_localizer_on, EngineParams};
use maploc_geom::{PointCloud, Sequence};
use maploc_link::{Address, OutputFrames, UdpLink};
use maploc_rt::counters::Counters;
use maploc_rt::service::Service;
use maploc_rt::{
    depth_frames_of, DaemonParams, Fault, FaultDevice, Faulty, PacedDepth, PacedImu, Pacer, Parts,
};

use crate::cmd::replay::localizer_params;
use crate::cmd::simulate::{SceneArg, SimulateArgs, TrajectoryArg};
use crate::config::Config;

mod imu_trace;
mod resume;
mod status;
use resume::{resume_from, resume_state, start_at};
use status::{print_summary, watch};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// Configuration file (default: the built-in defaults, as config.toml documents them).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The prior map: a PCD file, or a folder holding `map.pcd` (default: the sequence's
    /// folder, or the simulated room).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// The start pose `t_map_imu` (an `origin.txt`), instead of the sequence's.
    #[arg(long)]
    pub origin: Option<PathBuf>,
    /// Where data comes from: `sequence:DIR[:N]` (a recording in the thesis layout, paced by
    /// its stamps), `sim` (the simulator, rendered ahead into memory) or `devices` (the Xtion
    /// and the PhidgetSpatial).
    #[arg(long, default_value = "devices")]
    pub source: String,
    /// The IMU from elsewhere than `--source`: `trace:FILE`, a recorded PhidgetSpatial HID
    /// trace (`maploc devices --record-imu`, `maploc simulate --phidget-trace`), decoded by
    /// the driver and paced like the depth; its first sample falls on the recording's first.
    #[arg(long, value_name = "trace:FILE")]
    pub imu_source: Option<String>,
    /// Playback speed of a `sequence:` or `sim` source.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// MAVLink target `udp:HOST:PORT`, overriding `[mavlink] target`.
    #[arg(long)]
    pub mavlink: Option<String>,
    /// Write the status as JSON to FILE, replaced atomically each second.
    #[arg(long)]
    pub status: Option<PathBuf>,
    /// Save the state there each second, and resume from it at start when it is fresh (a
    /// restart in flight: no rest recording, no stale origin). systemd's StateDirectory.
    #[arg(long)]
    pub state_dir: Option<PathBuf>,
    /// `sequence:` or `sim` source: start this many seconds into the recording.
    #[arg(long, default_value_t = 0.0)]
    pub from: f64,
    /// Stop after this many seconds (default: at SIGINT / SIGTERM or the recording's end).
    #[arg(long)]
    pub duration: Option<f64>,
    /// `devices` source: seconds of IMU at rest before the start, for gravity and the gyro
    /// bias (keep the rig still; 0 with `[localizer.eskf] gravity_map` set).
    #[arg(long, default_value_t = 2.0)]
    pub rest: f64,
    /// `sim` source: the flight.
    #[arg(long, value_enum, default_value = "figure8")]
    pub sim_trajectory: TrajectoryArg,
    /// `sim` source: length of the flight, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub sim_duration: f64,
    #[arg(long, default_value_t = 1)]
    pub sim_seed: u64,
    /// `sim` source: depth resolution.
    #[arg(long, value_name = "WxH", default_value = "640x480")]
    pub sim_resolution: String,
    /// `sim` source: a map that is not level (MAP tilted against gravity).
    #[arg(long)]
    pub sim_tilted_map: bool,
    /// `sim` source: kidnap the rig at T seconds.
    #[arg(long, value_name = "T")]
    pub sim_kidnap: Option<f64>,
    /// Record while localizing, into the first free OUT_DIR/sequence_<n>/ (as `maploc record`).
    #[arg(long, value_name = "OUT_DIR")]
    pub record: Option<PathBuf>,
    /// How `--record` stores frames.
    #[arg(long, value_enum, default_value = "png")]
    pub record_depth_format: crate::cmd::record::DepthFormatArg,
    /// Testing: `--record`'s disk is full after this many bytes.
    #[arg(long, hide = true)]
    pub record_byte_budget: Option<u64>,
    /// `sequence:` or `sim` source: a scripted fault, to rehearse one without hardware
    /// (repeatable): `unplug:camera:2:1.5` unplugs the camera 2 s into the recording for
    /// 1.5 s (reads and re-opens fail until then, as with a real unplug); `stall:imu:3:5`
    /// blocks one IMU read for 5 s, past its timeout (a hung driver: the watchdog's case).
    #[arg(long, value_name = "KIND:DEVICE:AT:FOR")]
    pub fault: Vec<String>,
}

/// Re-opening a device that went away: quickly, and at least every 0.5 s while running (the
/// watchdog's limit must be larger than this plus a read's timeout and a re-open).
const REOPEN_BACKOFF: Backoff = Backoff {
    initial: Duration::from_millis(100),
    max: Duration::from_millis(500),
    factor: 2.0,
};
/// Consecutive read timeouts that count as a device gone: 0.5 s of the IMU (20 ms reads),
/// 1 s of the camera (100 ms reads).
const IMU_TIMEOUTS_LOST: u32 = 25;
const CAMERA_TIMEOUTS_LOST: u32 = 10;

/// Set by SIGINT / SIGTERM and by a panic in any thread.
static STOP: AtomicBool = AtomicBool::new(false);

/// A sequence and its map, in memory.
struct Recording {
    seq: Sequence,
    map: PointCloud,
    /// The map's file, where its stored index may be (none for the simulator's own map).
    map_file: Option<PathBuf>,
    name: String,
}

fn parse_target(s: &str) -> anyhow::Result<std::net::SocketAddr> {
    let addr = s
        .strip_prefix("udp:")
        .with_context(|| format!("--mavlink {s}: expected udp:HOST:PORT"))?;
    use std::net::ToSocketAddrs;
    addr.to_socket_addrs()
        .with_context(|| format!("--mavlink {s}: not a host and port"))?
        .next()
        .with_context(|| format!("--mavlink {s}: the host has no address"))
}

/// The map (`[map]` applied unless it is prepared) and its file.
fn load_map(path: &Path, cfg: &Config) -> anyhow::Result<(PointCloud, PathBuf)> {
    let file = if path.is_dir() {
        path.join("map.pcd")
    } else {
        path.to_path_buf()
    };
    let raw = maploc_formats::pcd::read_pcd(&file)
        .with_context(|| format!("reading the map {}", file.display()))?;
    if crate::config::map::prepared_sidecar(&file)?.is_some() {
        return Ok((raw, file));
    }
    let mut out = PointCloud::new();
    maploc_cloud::FilterChain::new(cfg.map.chain.clone()).apply(&raw, &mut out);
    Ok((out, file))
}

fn recording(args: &RunArgs, cfg: &Config) -> anyhow::Result<Recording> {
    if let Some(spec) = args.source.strip_prefix("sequence:") {
        let (dir, n) = match spec.rsplit_once(':') {
            Some((d, n)) if n.parse::<u32>().is_ok() => (PathBuf::from(d), n.parse().unwrap()),
            _ => (PathBuf::from(spec), 1),
        };
        let seq = maploc_formats::sequence::read_sequence(&dir, n)
            .with_context(|| format!("reading sequence {n} of {}", dir.display()))?;
        let (map, map_file) = load_map(args.map.as_deref().unwrap_or(&dir), cfg)?;
        return Ok(Recording {
            seq,
            map,
            map_file: Some(map_file),
            name: format!("sequence {n} of {}", dir.display()),
        });
    }
    if args.source == "sim" {
        let sim_args = SimulateArgs {
            out_dir: PathBuf::new(),
            scene: SceneArg::Room,
            trajectory: args.sim_trajectory,
            seed: args.sim_seed,
            duration: args.sim_duration,
            sequence: 1,
            tilted_map: args.sim_tilted_map,
            kidnap: args.sim_kidnap,
            origin_error: None,
            resolution: args.sim_resolution.clone(),
            rate: 30.0,
            time_offset_ms: 0.0,
            no_depth_noise: false,
            no_imu_noise: false,
            map_spacing: 0.02,
            map_points: None,
            ghosting: false,
            misregistration: None,
            clutter: None,
            imu_scale_error: None,
            imu_misalignment: None,
            imu_bias_walk: None,
            extrinsic_error: None,
            time_offset_error_ms: None,
            ascii: false,
            phidget_trace: None,
        };
        let sc = crate::cmd::simulate::config(&sim_args)?;
        eprintln!(
            "run: rendering the simulated flight ahead ({} s)",
            sc.duration_s
        );
        let sim = maploc_sim::simulate(&sc).context("simulating the flight")?;
        let (map, map_file) = match &args.map {
            Some(p) => {
                let (map, file) = load_map(p, cfg)?;
                (map, Some(file))
            }
            None => (sim.map, None),
        };
        return Ok(Recording {
            seq: sim.sequence,
            map,
            map_file,
            name: "simulator".to_owned(),
        });
    }
    bail!(
        "--source {}: expected sequence:DIR[:N], sim or devices",
        args.source
    )
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(t) = &args.mavlink {
        cfg.mavlink.target = parse_target(t)?;
    }
    if !(args.speed.is_finite() && args.speed > 0.0) {
        bail!("--speed {}: must be positive", args.speed);
    }
    cfg.run
        .validate(&maploc_rt::affinity::allowed_cpus())
        .map_err(anyhow::Error::msg)?;
    let params = localizer_params(&cfg, None);
    params.validate().context("invalid localizer settings")?;
    let faults = args
        .fault
        .iter()
        .map(|f| f.parse::<Fault>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(anyhow::Error::msg)?;
    let imu_trace = imu_trace::requested(&args)?;
    if let Some(f) = faults.iter().find(|f| f.device == FaultDevice::Imu) {
        if imu_trace.is_some() {
            bail!(
                "--fault {f}: the IMU comes from a trace (--imu-source), which replays its own \
                 unplugs; script the camera's only"
            );
        }
    }
    if args.source == "devices" {
        if let Some(f) = faults.first() {
            bail!(
                "--fault {f}: scripted faults are for the sequence: and sim sources; on the \
                 devices, unplug one"
            );
        }
        return devices::run(&args, &cfg, &params, started);
    }

    let mut rec = recording(&args, &cfg)?;
    if let Some(p) = &args.origin {
        rec.seq.origin = maploc_formats::sequence::read_origin(p)
            .with_context(|| format!("reading the origin {}", p.display()))?;
    }
    start_at(&mut rec.seq, args.from)?;
    let mut params = params;
    if let Some(saved) = resume_state(&args, &cfg) {
        resume_from(&saved, &mut params, &mut rec.seq.origin);
        rec.seq.calibration.clear();
    }
    if rec.seq.imu.len() < 2 {
        bail!("{}: fewer than two IMU samples", rec.name);
    }
    let imu = &rec.seq.imu;
    let span = (imu[imu.len() - 1].sample.t.0 - imu[0].sample.t.0) as f64 * 1e-9;
    let mut imu_rate_hz = (imu.len() - 1) as f64 / span;
    let trace = match imu_trace {
        Some((path, trace)) => Some(imu_trace::plan(&path, trace, &cfg, imu[0].sample.t)?),
        None => None,
    };
    if let Some((_, plan)) = &trace {
        imu_rate_hz = plan.rate_hz;
    }
    let depth = depth_frames_of(&rec.seq).map_err(|e| anyhow::anyhow!("{}: {e}", rec.name))?;
    let frame_size = depth.first().map_or((640, 480), |f| (f.width, f.height));
    let map = (&rec.map, rec.map_file.as_deref());
    let mut daemon = Daemon::start(&cfg, &params, &rec.seq, map, imu_rate_hz, frame_size)?;
    let mut t0 = imu[0]
        .sample
        .t
        .min(rec.seq.frames.first().map_or(imu[0].sample.t, |f| f.t));
    if let Some((_, plan)) = &trace {
        t0 = t0.min(plan.first_event);
    }
    let pacer = Pacer::starting_in(Duration::from_millis(200), t0, args.speed);
    daemon.record_rest = crate::cmd::record::rest_on_host(&rec.seq.calibration, imu, &pacer);
    println!(
        "run: clock: recording t = {} ns is host t = {} ns ({}, speed {})",
        t0.0, pacer.start.0, rec.name, args.speed
    );
    let depth_source = PacedDepth::new(&rec.name, depth, pacer);
    for f in &faults {
        println!("run: scripted fault: {f}");
    }
    // Behind the same re-opening wrapper as the devices: a scripted unplug takes their path.
    let depth_source = Reconnecting::new(
        Faulty::new(depth_source, &faults, FaultDevice::Camera),
        REOPEN_BACKOFF,
        ThreadSleeper,
        CAMERA_TIMEOUTS_LOST,
    );
    if let Some((trace, plan)) = trace {
        let imu_source = imu_trace::source(trace, &plan, pacer)?;
        return daemon.serve(&args, &cfg, imu_source, depth_source, started);
    }
    let imu_source = PacedImu::new(&rec.name, imu.iter().map(|r| r.sample).collect(), pacer);
    let imu_source = Reconnecting::new(
        Faulty::new(imu_source, &faults, FaultDevice::Imu),
        REOPEN_BACKOFF,
        ThreadSleeper,
        IMU_TIMEOUTS_LOST,
    );
    daemon.serve(&args, &cfg, imu_source, depth_source, started)
}

/// Everything built before the sources start: the localizer halves, the output frames, the
/// socket.
struct Daemon {
    imu_side: maploc_fusion::ImuSide,
    cloud_side: maploc_fusion::real_engines::RealCloudSide,
    frames: OutputFrames,
    link: UdpLink,
    params: DaemonParams,
    /// For `--record`: the start pose and the rest recording (host clock) it started from.
    record_origin: maploc_geom::Pose,
    record_rest: Vec<maploc_geom::ImuRecord>,
}

impl Daemon {
    /// Indexes the map, sets the localizer up from `seq` (origin, rest recording) and opens
    /// the MAVLink socket; logs the output frame.
    fn start(
        cfg: &Config,
        params: &maploc_fusion::LocalizerParams,
        seq: &Sequence,
        (map, map_file): (&PointCloud, Option<&Path>),
        imu_rate_hz: f64,
        frame_size: (u32, u32),
    ) -> anyhow::Result<Daemon> {
        let engines = EngineParams {
            frame: cfg.frame.chain.clone(),
            ..EngineParams::default()
        };
        let index = crate::map_store::index_map(map_file, map, &engines.map_index, "run")?;
        let localizer = build_localizer_on(params, &engines, index, seq)?;
        let (imu_side, cloud_side) = localizer.into_halves();
        let gravity = imu_side.gravity_map();
        let north = cfg.mavlink.north_map.map(nalgebra::Vector3::from);
        let t_body_imu = cfg
            .mavlink
            .t_body_imu
            .pose()
            .expect("validated with the configuration");
        let frames = OutputFrames::new(&gravity, north.as_ref(), &t_body_imu)?;
        let q = frames.q_map_local();
        println!(
            "run: pose out in {:?}: q_map_local = ({:.9}, {:.9}, {:.9}, {:.9}) (w, x, y, z), MAP {:.2} deg from level",
            frames.parent,
            q.w,
            q.i,
            q.j,
            q.k,
            frames.map_tilt_deg()
        );
        let mut link = UdpLink::open(
            cfg.mavlink.bind,
            cfg.mavlink.target,
            Address {
                system_id: cfg.mavlink.system_id,
                component_id: cfg.mavlink.component_id,
            },
            cfg.mavlink.latch_system_id,
        )
        .with_context(|| format!("opening the MAVLink socket on {}", cfg.mavlink.bind))?;
        if let Some(path) = &cfg.mavlink.signing_key_file {
            let key = maploc_link::params::read_signing_key(path).map_err(anyhow::Error::msg)?;
            link.sign_with(key, cfg.mavlink.signing_link_id);
            println!(
                "run: MAVLink 2 signing on (key from {}, link id {})",
                path.display(),
                cfg.mavlink.signing_link_id
            );
        }
        println!(
            "run: MAVLink 2 to {} from {}",
            cfg.mavlink.target,
            link.local_addr()?
        );
        Ok(Daemon {
            imu_side,
            cloud_side,
            frames,
            link,
            record_origin: seq.origin,
            record_rest: seq.calibration.clone(),
            params: DaemonParams {
                run: cfg.run,
                link: cfg.mavlink.clone(),
                depth_range: cfg.camera.depth_range,
                imu_rate_hz,
                gyro_variance: params.eskf.gyro_noise_density.powi(2) * imu_rate_hz,
                frame_size,
            },
        })
    }

    /// Runs the threads on these sources until SIGINT / SIGTERM, `--duration` or the end of
    /// the IMU stream, then prints the summary.
    fn serve<I: ImuSource, D: DepthSource>(
        self,
        args: &RunArgs,
        cfg: &Config,
        imu_source: I,
        depth_source: D,
        started: Instant,
    ) -> anyhow::Result<()> {
        maploc_rt::daemon::stop_on_panic(&STOP);
        ctrlc::set_handler(|| STOP.store(true, Ordering::SeqCst))
            .context("installing the SIGINT / SIGTERM handler")?;
        let counters = Counters::default();
        let (persist_tx, persist_rx) = crossbeam_channel::bounded(1);
        let state_dir = args.state_dir.as_deref();
        if let Some(dir) = state_dir {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating the state directory {}", dir.display()))?;
        }
        let recorder = match &args.record {
            Some(dir) => Some(crate::cmd::record::start_for_run(
                dir,
                args.record_depth_format,
                args.record_byte_budget,
                cfg,
                self.record_origin,
                self.record_rest,
                self.params.frame_size,
            )?),
            None => None,
        };
        let (record, record_writer) = match recorder {
            Some(r) => (Some((r.imu, r.frames)), Some(r.writer)),
            None => (None, None),
        };
        let parts = Parts {
            imu_source,
            depth_source,
            imu_side: self.imu_side,
            cloud_side: self.cloud_side,
            madgwick: maploc_imu::Madgwick::new(maploc_imu::MadgwickParams::default()),
            link: self.link,
            frames: self.frames,
            persist: state_dir.map(|_| persist_tx),
            record,
        };
        let deadline = args
            .duration
            .map(|d| Instant::now() + Duration::from_secs_f64(d.max(0.0)));
        let daemon_params = self.params;
        let (mut service, notify_error) = Service::from_env(&counters);
        if let Some(e) = notify_error {
            eprintln!("run: warning: {e}: no READY, STATUS or watchdog for the service manager");
        }
        let (ended, placement) = std::thread::scope(|s| {
            let watcher = s.spawn(|| {
                watch(
                    &counters,
                    &cfg.run,
                    args.status.as_deref(),
                    state_dir.map(|d| (d, &persist_rx)),
                    deadline,
                    &mut service,
                );
                service.stopping();
            });
            let out = maploc_rt::run(parts, &daemon_params, &STOP, &counters);
            STOP.store(true, Ordering::SeqCst);
            let _ = watcher.join();
            out
        });
        for w in &placement.warnings {
            tracing::warn!("{w}");
            eprintln!("run: warning: {w}");
        }
        print_summary(&counters, &placement, &ended, started.elapsed());
        if let Some(w) = record_writer {
            // The threads are gone with their taps: the writer finishes its last batch.
            let s = maploc_rt::record::wait(w);
            for w in &s.warnings {
                eprintln!("run: record: warning: {w}");
            }
            println!("run summary: {}", s.line());
        }
        Ok(())
    }
}

/// `--source devices`: the Xtion and the PhidgetSpatial, re-opened when they come back.
mod devices {
    use super::*;

    #[cfg(not(all(feature = "openni2", feature = "hid")))]
    pub fn run(
        _args: &RunArgs,
        _cfg: &Config,
        _params: &maploc_fusion::LocalizerParams,
        _started: Instant,
    ) -> anyhow::Result<()> {
        bail!(
            "--source devices: this maploc was built without the device features; build it \
             with `cargo build --release -p maploc --features openni2,hid` (Debian packages: \
             libopenni2-dev libclang-dev pkg-config libudev-dev libusb-1.0-0-dev), or run on \
             a recording (--source sequence:DIR[:N]) or the simulator (--source sim)"
        )
    }

    #[cfg(all(feature = "openni2", feature = "hid"))]
    pub fn run(
        args: &RunArgs,
        cfg: &Config,
        params: &maploc_fusion::LocalizerParams,
        started: Instant,
    ) -> anyhow::Result<()> {
        use maploc_devices::hid::HidrawTransport;
        use maploc_devices::phidget::PhidgetImu;
        use maploc_devices::xtion::XtionSource;

        let map_path = args
            .map
            .as_deref()
            .context("--source devices needs --map DIR|FILE (the prior map)")?;
        let origin_path = args
            .origin
            .as_deref()
            .context("--source devices needs --origin FILE (the start pose t_map_imu)")?;
        let (map, map_file) = load_map(map_path, cfg)?;
        let mut origin = maploc_formats::sequence::read_origin(origin_path)
            .with_context(|| format!("reading the origin {}", origin_path.display()))?;
        let mut params = *params;
        let mut phidget = cfg.devices.phidget.clone();
        let mut rest_s = args.rest.max(0.0);
        if let Some(saved) = resume_state(args, cfg) {
            // A restart in flight: the rig may be moving, so neither a rest recording nor the
            // firmware's gyro zeroing.
            resume_from(&saved, &mut params, &mut origin);
            phidget.zero_gyro = false;
            rest_s = 0.0;
        }
        let params = &params;
        let mut imu = PhidgetImu::open(HidrawTransport::new(phidget.serial.clone()), phidget)
            .context("opening the PhidgetSpatial (`maploc devices` says what is plugged in)")?;
        let depth = XtionSource::open(cfg.devices.xtion.clone())
            .context("opening the Xtion (`maploc devices` says what is plugged in)")?;
        // The rest recording: gravity in MAP and the gyro bias come from it.
        let mut rest = Vec::new();
        let mut madgwick = maploc_imu::Madgwick::new(maploc_imu::MadgwickParams::default());
        let until = Instant::now() + Duration::from_secs_f64(rest_s);
        if rest_s > 0.0 {
            eprintln!("run: {rest_s} s of IMU at rest: keep the rig still");
        }
        while Instant::now() < until {
            match imu.next_sample(Duration::from_millis(100)) {
                Ok(s) => rest.push(maploc_geom::ImuRecord {
                    orientation: madgwick.update(&s),
                    sample: s,
                }),
                Err(e) if e.is_link_loss() => continue,
                Err(e) => return Err(e).context("reading the rest recording"),
            }
        }
        let seq = Sequence {
            origin,
            calibration: rest,
            ..Sequence::default()
        };
        // Re-opened without the firmware gyro zeroing: the rig may be flying by then.
        imu.set_zero_gyro(false);
        let imu_rate_hz = 1000.0 / f64::from(cfg.devices.phidget.data_interval_ms);
        let mode = &cfg.devices.xtion.mode;
        let daemon = Daemon::start(
            cfg,
            params,
            &seq,
            (&map, Some(&map_file)),
            imu_rate_hz,
            (mode.width, mode.height),
        )?;
        daemon.serve(
            args,
            cfg,
            Reconnecting::new(imu, REOPEN_BACKOFF, ThreadSleeper, IMU_TIMEOUTS_LOST),
            Reconnecting::new(depth, REOPEN_BACKOFF, ThreadSleeper, CAMERA_TIMEOUTS_LOST),
            started,
        )
    }
}
