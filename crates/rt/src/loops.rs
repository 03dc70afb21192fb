//! The four loops, one per thread (see [`crate::daemon`]): each waits on one thing at a time,
//! with a timeout, and looks at the stop flag between waits.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use nalgebra::Vector3;

use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_devices::clock::host_now;
use maploc_devices::{DepthSource, FramePool, ImuSource, SourceError};
use maploc_fusion::cloud_side::CloudSide;
use maploc_fusion::driver::{next_event, Next};
use maploc_fusion::{
    Correction, FrameFilter, ImuSide, PoseEstimate, Registrar, TrackingState, Verdict,
};
use maploc_geom::{CloudFrame, DepthFrame, ImuRecord, MonoTime, PointCloud};
use maploc_imu::Madgwick;
use maploc_link::{
    messages, odometry, EstimateIn, LinkParams, LinkState, OutputFrames, ResetCounter, UdpLink,
};

use crate::counters::{state_code, Counters, StateChange};
use crate::daemon::Ended;
use crate::record::{FrameTap, ImuTap};
use crate::resume::{unix_now_s, PersistedState};
use crate::slot::LatestSlot;

/// How long any loop waits on one thing before it looks at the stop flag again.
pub(crate) const IMU_WAIT: Duration = Duration::from_millis(20);
pub(crate) const FRAME_WAIT: Duration = Duration::from_millis(100);
pub(crate) const REPLY_WAIT: Duration = Duration::from_millis(200);
/// The threads' places in [`Counters::loop_beats`].
const IMU_THREAD: usize = 0;
const DEPTH_THREAD: usize = 1;
const CLOUD_THREAD: usize = 2;
const LINK_THREAD: usize = 3;
/// Depth buffers: one being filled, one waiting in the slot, one being projected, one spare.
pub(crate) const FRAME_BUFFERS: usize = 4;

/// One estimate on its way to the link thread.
#[derive(Copy, Clone, Debug)]
pub(crate) struct ToLink {
    pub(crate) estimate: PoseEstimate,
    pub(crate) angular_rate_imu: Vector3<f64>,
    pub(crate) state: LinkState,
    pub(crate) reset_counter: u8,
}

pub(crate) struct ImuLoop<I> {
    pub(crate) source: I,
    pub(crate) side: ImuSide,
    pub(crate) madgwick: Madgwick,
    pub(crate) corrections: Receiver<Correction>,
    pub(crate) requests: Receiver<(u64, MonoTime)>,
    pub(crate) replies: Sender<(u64, PoseEstimate)>,
    pub(crate) to_link: Sender<ToLink>,
    pub(crate) decimation: u32,
    pub(crate) persist: Option<Sender<PersistedState>>,
    pub(crate) persist_every: u64,
    pub(crate) record: Option<ImuTap>,
}

pub(crate) fn link_state(had_fix: bool, s: TrackingState) -> LinkState {
    match (had_fix, s) {
        (false, _) => LinkState::BeforeFirstFix,
        (true, TrackingState::Tracking) => LinkState::Tracking,
        (true, TrackingState::Degraded) => LinkState::Degraded,
        (true, TrackingState::Lost) => LinkState::Lost,
    }
}

/// What the IMU thread has received and not yet acted on.
struct Pending {
    /// A correction, with the host time it arrived (when it is "due", live).
    correction: Option<(MonoTime, Correction)>,
    /// A prediction request: its id and the frame's capture time.
    request: Option<(u64, MonoTime)>,
}

/// Applies what is due before time `t` in the order of events replay uses
/// (`maploc_fusion::driver::next_event`): a correction once it has arrived before `t` (never
/// ahead of a frame captured earlier that still waits for its prediction), a prediction once
/// `t` has reached the frame's capture time.
fn handle_due(
    l: &mut ImuLoop<impl ImuSource>,
    p: &mut Pending,
    t: MonoTime,
    first_sample: bool,
    fixes: &mut FixBook,
    c: &Counters,
) {
    loop {
        if p.correction.is_none() {
            p.correction = l.corrections.try_recv().ok().map(|x| (host_now(), x));
        }
        if p.request.is_none() {
            p.request = l.requests.try_recv().ok();
        }
        let due = p.correction.as_ref().map(|(arrived, _)| *arrived);
        let capture = p.request.map(|(_, t)| t);
        match next_event(due, capture, t, first_sample) {
            Next::Apply => {
                let (_, correction) = p.correction.take().expect("Apply only when one is due");
                fixes.apply(&mut l.side, &correction, c);
            }
            Next::Start => {
                let (id, capture) = p.request.take().expect("Start only with a request");
                let _ = l.replies.try_send((id, l.side.estimate_at(capture)));
            }
            Next::Sample => return,
        }
    }
}

/// The verdicts so far: whether any fix was accepted, and the reset counter.
#[derive(Default)]
struct FixBook {
    had_fix: bool,
    reset: ResetCounter,
}

impl FixBook {
    fn apply(&mut self, side: &mut ImuSide, correction: &Correction, c: &Counters) {
        let outcome = side.apply_correction(correction);
        c.capture_to_correction
            .record(host_now().0 - correction.t_capture.0);
        match outcome.verdict {
            Verdict::Rejected(_) => {
                c.fixes_rejected.fetch_add(1, Ordering::Relaxed);
            }
            v => {
                if matches!(v, Verdict::Reacquired | Verdict::Reanchored) && self.had_fix {
                    // The estimate jumped: the autopilot must reset its EV fusion.
                    self.reset.bump();
                    c.reacquisitions.fetch_add(1, Ordering::Relaxed);
                }
                self.had_fix = true;
                c.fixes_accepted.fetch_add(1, Ordering::Relaxed);
                c.last_fix_ns.store(host_now().0, Ordering::Relaxed);
            }
        }
    }
}

pub(crate) fn imu_loop<I: ImuSource>(mut l: ImuLoop<I>, stop: &AtomicBool, c: &Counters) -> Ended {
    let mut fixes = FixBook::default();
    let mut pending = Pending {
        correction: None,
        request: None,
    };
    let mut n: u64 = 0;
    let mut published = u8::MAX;
    while !stop.load(Ordering::Relaxed) {
        c.beat(IMU_THREAD);
        let sample = match l.source.next_sample(IMU_WAIT) {
            Ok(s) => s,
            Err(SourceError::Ended { .. }) => {
                stop.store(true, Ordering::SeqCst);
                return Ended::SourceEnded;
            }
            Err(e) => {
                // No sample (the IMU is away): what is due by now still gets done, and no
                // estimate goes out (nothing new to tell).
                if matches!(e, SourceError::Disconnected { .. }) {
                    c.imu_away.store(true, Ordering::Relaxed);
                }
                c.imu_timeouts.fetch_add(1, Ordering::Relaxed);
                handle_due(&mut l, &mut pending, host_now(), n == 0, &mut fixes, c);
                continue;
            }
        };
        c.imu_away.store(false, Ordering::Relaxed);
        c.last_imu_ns.store(sample.t.0, Ordering::Relaxed);
        handle_due(&mut l, &mut pending, sample.t, n == 0, &mut fixes, c);
        let orientation = l.madgwick.update(&sample);
        let record = ImuRecord {
            sample,
            orientation,
        };
        let estimate = l.side.on_imu(&record);
        if let Some(tap) = l.record.as_mut() {
            tap.offer(&record);
        }
        n += 1;
        c.imu_samples.fetch_add(1, Ordering::Relaxed);
        let state = link_state(fixes.had_fix, estimate.state);
        let code = state_code(state);
        if code != published {
            c.state.store(code, Ordering::Relaxed);
            let change = StateChange {
                t: sample.t,
                from: published,
                to: code,
            };
            if c.state_changes.0.try_send(change).is_err() {
                c.state_changes_dropped.fetch_add(1, Ordering::Relaxed);
            }
            published = code;
        }
        if let Some(persist) = l
            .persist
            .as_ref()
            .filter(|_| n.is_multiple_of(l.persist_every))
        {
            if let Some(x) = l.side.nominal() {
                let q = x.q.coords;
                let _ = persist.try_send(PersistedState {
                    unix_time_s: unix_now_s(),
                    host_t_ns: estimate.t.0,
                    position: x.p.into(),
                    orientation_xyzw: [q.x, q.y, q.z, q.w],
                    velocity_map: x.v.into(),
                    accel_bias: x.ba.into(),
                    gyro_bias: x.bg.into(),
                    gravity_map: x.g.into(),
                    tracked: matches!(state, LinkState::Tracking | LinkState::Degraded),
                });
            }
        }
        if n.is_multiple_of(u64::from(l.decimation)) {
            let bias = l.side.nominal().map_or(Vector3::zeros(), |x| x.bg);
            let out = ToLink {
                estimate,
                angular_rate_imu: sample.gyro - bias,
                state,
                reset_counter: fixes.reset.0,
            };
            if l.to_link.try_send(out).is_err() {
                c.estimates_to_link_dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
    Ended::Stopped
}

pub(crate) fn depth_loop<D: DepthSource>(
    mut source: D,
    slot: &LatestSlot<DepthFrame>,
    returned: &Receiver<DepthFrame>,
    mut record: Option<FrameTap>,
    (width, height): (u32, u32),
    stop: &AtomicBool,
    c: &Counters,
) {
    let mut pool = FramePool::new(FRAME_BUFFERS, width, height);
    while !stop.load(Ordering::Relaxed) {
        c.beat(DEPTH_THREAD);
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
                c.camera_away.store(false, Ordering::Relaxed);
                c.frames_read.fetch_add(1, Ordering::Relaxed);
                if let Some(tap) = record.as_mut() {
                    tap.offer(&buffer);
                }
                if let Some(old) = slot.offer(buffer) {
                    c.frames_dropped.fetch_add(1, Ordering::Relaxed);
                    pool.give_back(old);
                }
            }
            Err(SourceError::Ended { .. }) => {
                pool.give_back(buffer);
                // The recording's frames are over; the IMU stream decides when the run ends.
                while !stop.load(Ordering::Relaxed) {
                    c.beat(DEPTH_THREAD);
                    std::thread::sleep(FRAME_WAIT);
                }
            }
            Err(e) => {
                if matches!(e, SourceError::Disconnected { .. }) {
                    c.camera_away.store(true, Ordering::Relaxed);
                }
                pool.give_back(buffer);
            }
        }
    }
}

pub(crate) struct CloudIo<'a> {
    pub(crate) slot: &'a LatestSlot<DepthFrame>,
    pub(crate) returned: Sender<DepthFrame>,
    pub(crate) requests: Sender<(u64, MonoTime)>,
    pub(crate) replies: Receiver<(u64, PoseEstimate)>,
    pub(crate) corrections: Sender<Correction>,
}

pub(crate) fn cloud_loop<F: FrameFilter, R: Registrar>(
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
        c.beat(CLOUD_THREAD);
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

pub(crate) fn link_loop(
    mut link: UdpLink,
    params: &LinkParams,
    frames: &OutputFrames,
    gyro_variance: f64,
    estimates: &Receiver<ToLink>,
    c: &Counters,
) {
    const HEARTBEAT_NS: i64 = 1_000_000_000;
    const ORIGIN_EVERY: u64 = 30;
    // No estimate for this long (the IMU is away): the HEARTBEAT says CRITICAL, as while LOST,
    // since there is no pose to fly on.
    const SILENT_NS: i64 = 250_000_000;
    let mut last_heartbeat: Option<i64> = None;
    let mut last_estimate = host_now().0;
    let mut state = LinkState::BeforeFirstFix;
    let while_lost = params.while_lost.into();
    loop {
        c.beat(LINK_THREAD);
        match estimates.recv_timeout(Duration::from_millis(20)) {
            Ok(m) => {
                state = m.state;
                last_estimate = host_now().0;
                let e = EstimateIn {
                    time_usec: (m.estimate.t.0.max(0) / 1_000) as u64,
                    t_map_imu: m.estimate.t_map_imu,
                    velocity_map: m.estimate.velocity_map,
                    angular_rate_imu: m.angular_rate_imu,
                    covariance: m.estimate.covariance,
                    velocity_covariance_map: m.estimate.velocity_covariance_map,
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
            let silent = now - last_estimate > SILENT_NS && state != LinkState::BeforeFirstFix;
            link.send(&messages::heartbeat(if silent {
                LinkState::Lost
            } else {
                state
            }));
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
