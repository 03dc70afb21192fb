//! The live localizer: four threads, one job each, lock-free hand-offs between them.
//!
//! - **IMU** (pinned, SCHED_FIFO when permitted): reads the IMU source, runs our Madgwick
//!   filter on every sample, propagates the [`ImuSide`], applies the corrections that came
//!   back (at their frame's capture time: the delayed-fix path), answers the cloud thread's
//!   prediction requests, and hands every k-th estimate to the link thread without waiting.
//! - **depth**: reads the depth source into [`FramePool`] buffers and offers each frame in a
//!   latest-wins [`LatestSlot`]; a frame still waiting when a newer one arrives is dropped and
//!   counted. It never blocks on the cloud thread and never allocates.
//! - **cloud** (pinned): takes the newest frame, projects it, asks the IMU thread for the
//!   estimate at its capture time, runs the [`CloudSide`] (filter, ICP, gates) and sends the
//!   correction back.
//! - **link**: ODOMETRY from each estimate it is handed, HEARTBEAT at 1 Hz, and the answers
//!   it owes (TIMESYNC, COMMAND_ACK); it never blocks the IMU thread.
//!
//! Every blocking call has a timeout, so a stop request (or a source that went quiet) is seen
//! within about 100 ms. Channels are bounded crossbeam channels (preallocated arrays): no
//! allocation per message.

use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, AtomicU8, Ordering};
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, Sender};
use nalgebra::Vector3;

use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_devices::clock::host_now;
use maploc_devices::{DepthSource, FramePool, ImuSource, SourceError};
use maploc_fusion::cloud_side::CloudSide;
use maploc_fusion::{
    Correction, FrameFilter, ImuSide, PoseEstimate, Registrar, TrackingState, Verdict,
};
use maploc_geom::{CloudFrame, DepthFrame, ImuRecord, MonoTime, PointCloud};
use maploc_imu::Madgwick;
use maploc_link::{
    messages, odometry, EstimateIn, LinkParams, LinkState, OutputFrames, ResetCounter, UdpLink,
};

use crate::affinity::{self, RunParams};
use crate::latency::Histogram;
use crate::slot::LatestSlot;

/// How long any loop waits on one thing before it looks at the stop flag again.
const IMU_WAIT: Duration = Duration::from_millis(20);
const FRAME_WAIT: Duration = Duration::from_millis(100);
const REPLY_WAIT: Duration = Duration::from_millis(200);
/// Depth buffers: one being filled, one waiting in the slot, one being projected, one spare.
const FRAME_BUFFERS: usize = 4;

/// What the daemon needs besides the sources and the localizer halves.
#[derive(Clone, Debug)]
pub struct DaemonParams {
    pub run: RunParams,
    pub link: LinkParams,
    /// `[camera] depth_range`: depth outside it is no point.
    pub depth_range: DepthRange,
    /// The IMU's sample rate, Hz (for the ODOMETRY decimation).
    pub imu_rate_hz: f64,
    /// Variance of one gyro sample, (rad/s)^2: the rates' covariance in ODOMETRY.
    pub gyro_variance: f64,
    /// Frame size the buffers are allocated for (a different one resizes them once).
    pub frame_size: (u32, u32),
}

/// Counters every thread updates and the status line reads (relaxed atomics: figures, not
/// synchronisation).
#[derive(Debug)]
pub struct Counters {
    pub imu_samples: AtomicU64,
    pub imu_timeouts: AtomicU64,
    pub frames_read: AtomicU64,
    /// Displaced in the latest-wins slot, or no free buffer.
    pub frames_dropped: AtomicU64,
    pub frames_processed: AtomicU64,
    pub fixes_accepted: AtomicU64,
    pub fixes_rejected: AtomicU64,
    pub reacquisitions: AtomicU64,
    pub estimates_to_link_dropped: AtomicU64,
    pub odometry_sent: AtomicU64,
    pub heartbeats_sent: AtomicU64,
    pub datagrams_in: AtomicU64,
    pub malformed_in: AtomicU64,
    /// Host time of the last accepted fix, ns (-1: none yet).
    pub last_fix_ns: AtomicI64,
    /// [`LinkState`] as a number (see [`state_code`]).
    pub state: AtomicU8,
    /// Host time of the first ODOMETRY sent, ns (-1: none yet).
    pub first_odometry_ns: AtomicI64,
    /// An IMU sample's host time to its ODOMETRY datagram's send().
    pub imu_to_odometry: Histogram,
    /// A frame's capture time to its correction applied on the IMU thread.
    pub capture_to_correction: Histogram,
}

impl Default for Counters {
    fn default() -> Self {
        let zero = || AtomicU64::new(0);
        Counters {
            imu_samples: zero(),
            imu_timeouts: zero(),
            frames_read: zero(),
            frames_dropped: zero(),
            frames_processed: zero(),
            fixes_accepted: zero(),
            fixes_rejected: zero(),
            reacquisitions: zero(),
            estimates_to_link_dropped: zero(),
            odometry_sent: zero(),
            heartbeats_sent: zero(),
            datagrams_in: zero(),
            malformed_in: zero(),
            last_fix_ns: AtomicI64::new(-1),
            state: AtomicU8::new(0),
            first_odometry_ns: AtomicI64::new(-1),
            imu_to_odometry: Histogram::default(),
            capture_to_correction: Histogram::default(),
        }
    }
}

fn state_code(s: LinkState) -> u8 {
    match s {
        LinkState::BeforeFirstFix => 0,
        LinkState::Tracking => 1,
        LinkState::Degraded => 2,
        LinkState::Lost => 3,
    }
}

/// The state's name for the status line.
pub fn state_name(code: u8) -> &'static str {
    match code {
        0 => "STARTING",
        1 => "TRACKING",
        2 => "DEGRADED",
        _ => "LOST",
    }
}

/// Where the threads ended up, for the summary and the tests.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Placement {
    pub imu_cpus_allowed: Option<String>,
    pub cloud_cpus_allowed: Option<String>,
    pub link_cpus_allowed: Option<String>,
    pub imu_realtime: bool,
    pub warnings: Vec<String>,
}

/// Why the daemon stopped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ended {
    /// A stop was requested (SIGINT / SIGTERM).
    Stopped,
    /// The IMU source has no more data (a recording's end).
    SourceEnded,
}

/// One estimate on its way to the link thread.
#[derive(Copy, Clone, Debug)]
struct ToLink {
    estimate: PoseEstimate,
    angular_rate_imu: Vector3<f64>,
    state: LinkState,
    reset_counter: u8,
}

/// The localizer halves and the engines around them.
pub struct Parts<I, D, F: FrameFilter, R: Registrar> {
    pub imu_source: I,
    pub depth_source: D,
    pub imu_side: ImuSide,
    pub cloud_side: CloudSide<F, R>,
    pub madgwick: Madgwick,
    pub link: UdpLink,
    pub frames: OutputFrames,
}

/// Runs until `stop` is set or the IMU source ends. A panic in any thread sets `stop` (see
/// [`stop_on_panic`]) and is re-raised here once the others have finished.
pub fn run<I, D, F, R>(
    parts: Parts<I, D, F, R>,
    params: &DaemonParams,
    stop: &AtomicBool,
    counters: &Counters,
) -> (Ended, Placement)
where
    I: ImuSource,
    D: DepthSource,
    F: FrameFilter + Send,
    R: Registrar + Send,
{
    let Parts {
        imu_source,
        depth_source,
        imu_side,
        cloud_side,
        madgwick,
        link,
        frames,
    } = parts;
    let (imu_core, cloud_core) = affinity::placement(&params.run, affinity::available_cores());
    let mut placement = Placement::default();
    if imu_core.is_none() {
        placement
            .warnings
            .push("one core: the IMU and cloud threads run unpinned".to_owned());
    }

    let slot = LatestSlot::<DepthFrame>::default();
    let (returned_tx, returned_rx) = bounded::<DepthFrame>(FRAME_BUFFERS);
    let (corr_tx, corr_rx) = bounded::<Correction>(4);
    let (req_tx, req_rx) = bounded::<(u64, MonoTime)>(1);
    let (resp_tx, resp_rx) = bounded::<(u64, PoseEstimate)>(1);
    let (link_tx, link_rx) = bounded::<ToLink>(64);
    let decimation = params.link.decimation(params.imu_rate_hz);

    let ended = std::thread::scope(|s| {
        let imu = std::thread::Builder::new()
            .name("maploc-imu".into())
            .spawn_scoped(s, {
                let p = params.run;
                move || {
                    let place = pin(imu_core, Some(p.imu_fifo_priority));
                    let ended = imu_loop(
                        ImuLoop {
                            source: imu_source,
                            side: imu_side,
                            madgwick,
                            corrections: corr_rx,
                            requests: req_rx,
                            replies: resp_tx,
                            to_link: link_tx,
                            decimation,
                        },
                        stop,
                        counters,
                    );
                    (ended, place)
                }
            })
            .expect("spawn the IMU thread");
        std::thread::Builder::new()
            .name("maploc-depth".into())
            .spawn_scoped(s, {
                let slot = slot.clone();
                let size = params.frame_size;
                move || depth_loop(depth_source, &slot, &returned_rx, size, stop, counters)
            })
            .expect("spawn the depth thread");
        let cloud = std::thread::Builder::new()
            .name("maploc-cloud".into())
            .spawn_scoped(s, {
                let slot = slot.clone();
                let range = params.depth_range;
                let pixels = params.frame_size.0 as usize * params.frame_size.1 as usize;
                move || {
                    let place = pin(cloud_core, None);
                    cloud_loop(
                        cloud_side,
                        CloudIo {
                            slot: &slot,
                            returned: returned_tx,
                            requests: req_tx,
                            replies: resp_rx,
                            corrections: corr_tx,
                        },
                        &range,
                        pixels,
                        stop,
                        counters,
                    );
                    place
                }
            })
            .expect("spawn the cloud thread");
        let link_thread = std::thread::Builder::new()
            .name("maploc-link".into())
            .spawn_scoped(s, {
                let lp = params.link.clone();
                let gyro_variance = params.gyro_variance;
                // On the IMU's core, one FIFO step below it: that core idles between samples
                // (a step takes microseconds), so the link wakes at once and the IMU thread
                // still preempts it. On the busy cloud core it waited for the scheduler (p99
                // IMU -> ODOMETRY 3.9 ms instead of under 1 ms).
                let fifo = params.run.imu_fifo_priority.saturating_sub(1).max(1);
                let fifo = (params.run.imu_fifo_priority > 0).then_some(fifo);
                move || {
                    let place = pin(imu_core, fifo);
                    link_loop(link, &lp, &frames, gyro_variance, &link_rx, counters);
                    place
                }
            })
            .expect("spawn the link thread");

        let (ended, imu_place) = imu.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
        stop.store(true, Ordering::SeqCst);
        let cloud_place = cloud
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p));
        placement.imu_cpus_allowed = imu_place.cpus_allowed;
        placement.imu_realtime = imu_place.realtime;
        placement.warnings.extend(imu_place.warnings);
        placement.cloud_cpus_allowed = cloud_place.cpus_allowed;
        placement.warnings.extend(cloud_place.warnings);
        // The link ends once the IMU thread has dropped its end of the estimates channel.
        let link_place = link_thread
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p));
        placement.link_cpus_allowed = link_place.cpus_allowed;
        placement.warnings.extend(link_place.warnings);
        ended
    });
    (ended, placement)
}

/// Sets `stop` on any panic, so that the other threads end instead of waiting for one that
/// is gone; the panic then ends the process with a non-zero status.
pub fn stop_on_panic(stop: &'static AtomicBool) {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        stop.store(true, Ordering::SeqCst);
        default(info);
    }));
}

struct ThreadPlace {
    cpus_allowed: Option<String>,
    realtime: bool,
    warnings: Vec<String>,
}

fn pin(core: Option<usize>, fifo: Option<u8>) -> ThreadPlace {
    let mut warnings = Vec::new();
    if let Some(c) = core {
        if let Err(e) = affinity::pin_current_thread(c) {
            warnings.push(e);
        }
    }
    let realtime = match fifo {
        Some(p) if p > 0 => match affinity::realtime_current_thread(p) {
            Ok(()) => true,
            Err(e) => {
                warnings.push(e);
                false
            }
        },
        _ => false,
    };
    ThreadPlace {
        cpus_allowed: affinity::current_thread_cpus_allowed(),
        realtime,
        warnings,
    }
}

struct ImuLoop<I> {
    source: I,
    side: ImuSide,
    madgwick: Madgwick,
    corrections: Receiver<Correction>,
    requests: Receiver<(u64, MonoTime)>,
    replies: Sender<(u64, PoseEstimate)>,
    to_link: Sender<ToLink>,
    decimation: u32,
}

fn link_state(had_fix: bool, s: TrackingState) -> LinkState {
    match (had_fix, s) {
        (false, _) => LinkState::BeforeFirstFix,
        (true, TrackingState::Tracking) => LinkState::Tracking,
        (true, TrackingState::Degraded) => LinkState::Degraded,
        (true, TrackingState::Lost) => LinkState::Lost,
    }
}

fn imu_loop<I: ImuSource>(mut l: ImuLoop<I>, stop: &AtomicBool, c: &Counters) -> Ended {
    let mut had_fix = false;
    let mut reset = ResetCounter::default();
    let mut n: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        while let Ok(correction) = l.corrections.try_recv() {
            let outcome = l.side.apply_correction(&correction);
            c.capture_to_correction
                .record(host_now().0 - correction.t_capture.0);
            match outcome.verdict {
                Verdict::Rejected(_) => {
                    c.fixes_rejected.fetch_add(1, Ordering::Relaxed);
                }
                v => {
                    if v == Verdict::Reacquired && had_fix {
                        // The estimate jumped: the autopilot must reset its EV fusion.
                        reset.bump();
                        c.reacquisitions.fetch_add(1, Ordering::Relaxed);
                    }
                    had_fix = true;
                    c.fixes_accepted.fetch_add(1, Ordering::Relaxed);
                    c.last_fix_ns.store(host_now().0, Ordering::Relaxed);
                }
            }
        }
        if let Ok((id, t)) = l.requests.try_recv() {
            let _ = l.replies.try_send((id, l.side.estimate_at(t)));
        }
        let sample = match l.source.next_sample(IMU_WAIT) {
            Ok(s) => s,
            Err(SourceError::Ended { .. }) => {
                stop.store(true, Ordering::SeqCst);
                return Ended::SourceEnded;
            }
            Err(_) => {
                c.imu_timeouts.fetch_add(1, Ordering::Relaxed);
                continue;
            }
        };
        let orientation = l.madgwick.update(&sample);
        let estimate = l.side.on_imu(&ImuRecord {
            sample,
            orientation,
        });
        n += 1;
        c.imu_samples.fetch_add(1, Ordering::Relaxed);
        let state = link_state(had_fix, estimate.state);
        c.state.store(state_code(state), Ordering::Relaxed);
        if n.is_multiple_of(u64::from(l.decimation)) {
            let bias = l.side.nominal().map_or(Vector3::zeros(), |x| x.bg);
            let out = ToLink {
                estimate,
                angular_rate_imu: sample.gyro - bias,
                state,
                reset_counter: reset.0,
            };
            if l.to_link.try_send(out).is_err() {
                c.estimates_to_link_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    Ended::Stopped
}

fn depth_loop<D: DepthSource>(
    mut source: D,
    slot: &LatestSlot<DepthFrame>,
    returned: &Receiver<DepthFrame>,
    (width, height): (u32, u32),
    stop: &AtomicBool,
    c: &Counters,
) {
    let mut pool = FramePool::new(FRAME_BUFFERS, width, height);
    while !stop.load(Ordering::Relaxed) {
        while let Ok(f) = returned.try_recv() {
            pool.give_back(f);
        }
        let mut buffer = match pool.take() {
            Some(b) => b,
            None => match returned.recv_timeout(FRAME_WAIT) {
                Ok(b) => b,
                Err(_) => continue,
            },
        };
        match source.next_frame(FRAME_WAIT, &mut buffer) {
            Ok(()) => {
                c.frames_read.fetch_add(1, Ordering::Relaxed);
                if let Some(old) = slot.offer(buffer) {
                    c.frames_dropped.fetch_add(1, Ordering::Relaxed);
                    pool.give_back(old);
                }
            }
            Err(SourceError::Ended { .. }) => {
                pool.give_back(buffer);
                // The recording's frames are over; the IMU stream decides when the run ends.
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(FRAME_WAIT);
                }
            }
            Err(_) => pool.give_back(buffer),
        }
    }
}

struct CloudIo<'a> {
    slot: &'a LatestSlot<DepthFrame>,
    returned: Sender<DepthFrame>,
    requests: Sender<(u64, MonoTime)>,
    replies: Receiver<(u64, PoseEstimate)>,
    corrections: Sender<Correction>,
}

fn cloud_loop<F: FrameFilter, R: Registrar>(
    mut side: CloudSide<F, R>,
    io: CloudIo<'_>,
    range: &DepthRange,
    pixels: usize,
    stop: &AtomicBool,
    c: &Counters,
) {
    let mut frame = CloudFrame {
        t: MonoTime::ZERO,
        cloud: PointCloud::default(),
    };
    // Sized for the configured frame once: a larger frame later would grow them mid-flight.
    frame.cloud.points.reserve(pixels);
    side.reserve(pixels);
    let mut request_id: u64 = 0;
    while !stop.load(Ordering::Relaxed) {
        let Some(depth) = io.slot.take(FRAME_WAIT) else {
            continue;
        };
        project_depth(&depth, range, &mut frame.cloud);
        frame.t = depth.t;
        let _ = io.returned.try_send(depth);
        let capture = side.capture_time(&frame);
        request_id += 1;
        // A reply to an earlier request that timed out is stale.
        while io.replies.try_recv().is_ok() {}
        if io
            .requests
            .send_timeout((request_id, capture), REPLY_WAIT)
            .is_err()
        {
            continue;
        }
        let predicted = loop {
            match io.replies.recv_timeout(REPLY_WAIT) {
                Ok((id, e)) if id == request_id => break Some(e),
                Ok(_) => continue,
                Err(_) => break None,
            }
        };
        let Some(predicted) = predicted else { continue };
        let correction = side.on_frame(&frame, &predicted);
        c.frames_processed.fetch_add(1, Ordering::Relaxed);
        let _ = io.corrections.send_timeout(correction, REPLY_WAIT);
    }
}

fn link_loop(
    mut link: UdpLink,
    params: &LinkParams,
    frames: &OutputFrames,
    gyro_variance: f64,
    estimates: &Receiver<ToLink>,
    c: &Counters,
) {
    const HEARTBEAT_NS: i64 = 1_000_000_000;
    const ORIGIN_EVERY: u64 = 30;
    let mut last_heartbeat: Option<i64> = None;
    let mut state = LinkState::BeforeFirstFix;
    let while_lost = params.while_lost.into();
    loop {
        match estimates.recv_timeout(Duration::from_millis(20)) {
            Ok(m) => {
                state = m.state;
                let e = EstimateIn {
                    time_usec: (m.estimate.t.0.max(0) / 1_000) as u64,
                    t_map_imu: m.estimate.t_map_imu,
                    velocity_map: m.estimate.velocity_map,
                    angular_rate_imu: m.angular_rate_imu,
                    covariance: m.estimate.covariance,
                    velocity_covariance_map: None,
                    angular_rate_variance: gyro_variance,
                    state: m.state,
                    reset_counter: m.reset_counter,
                };
                if let Some(o) = odometry(&e, frames, while_lost) {
                    link.send(&messages::odometry(&o));
                    let sent = host_now().0;
                    c.imu_to_odometry.record(sent - m.estimate.t.0);
                    if c.odometry_sent.fetch_add(1, Ordering::Relaxed) == 0 {
                        c.first_odometry_ns.store(sent, Ordering::Relaxed);
                    }
                }
            }
            Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
            Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
        }
        let now = host_now().0;
        link.poll(now);
        if last_heartbeat.is_none_or(|t| now - t >= HEARTBEAT_NS) {
            link.send(&messages::heartbeat(state));
            let beats = c.heartbeats_sent.fetch_add(1, Ordering::Relaxed);
            if let Some(origin) = &params.gps_origin {
                if beats.is_multiple_of(ORIGIN_EVERY) {
                    link.send(&messages::gps_global_origin(
                        origin,
                        link.address().system_id,
                        (now.max(0) / 1_000) as u64,
                    ));
                }
            }
            last_heartbeat = Some(now);
        }
        c.datagrams_in
            .store(link.counters.datagrams_in, Ordering::Relaxed);
        c.malformed_in
            .store(link.counters.malformed_in, Ordering::Relaxed);
    }
}
