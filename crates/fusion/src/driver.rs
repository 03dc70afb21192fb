//! Offline driver shared by `replay`, `demo` and the end-to-end tests: runs a sequence through
//! a [`Localizer`] in timestamp order on one thread, emulating live behaviour.
//!
//! Live, the correction for a frame captured at `t` reaches the IMU side some time later.
//! Here a configured latency plays that role, deterministically: the correction is applied
//! when the IMU stream reaches `t + latency`. Two models: pipelined (default; the cloud side
//! keeps up with the frame rate and every frame's fix arrives `latency` late), or a single
//! worker whose every frame takes `latency` to process: frames arriving while it is busy wait
//! in a single latest-wins slot and older ones are dropped (the daemon's hand-off). Every estimate is recorded right after its
//! IMU sample, before anything later is known: the written trajectory is causal.
//!
//! Time measurement is injected (`clock`), so this module stays pure.

use serde::Serialize;

use maploc_geom::{CloudFrame, ImuRecord, MonoTime, Sequence};

use crate::imu_side::FixStats;
use crate::localizer::Localizer;
use crate::registrar::{FrameFilter, Registrar};
use crate::types::{Correction, PoseEstimate, TrackingState, Verdict};

#[derive(Copy, Clone, Debug, Default, PartialEq, Serialize)]
pub struct DriverParams {
    /// Emulated processing latency of one frame, seconds.
    pub latency_s: f64,
    /// One cloud worker busy for `latency_s` per frame (drops frames) instead of a pipeline.
    pub single_worker: bool,
}

impl DriverParams {
    /// The emulated latency in whole nanoseconds (negative counts as zero).
    pub fn latency_nanos(&self) -> i64 {
        (self.latency_s.max(0.0) * 1e9).round() as i64
    }
}

/// What comes next before the IMU sample at `t`, in the driver's order of events.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Next {
    /// Apply the oldest correction in flight.
    Apply,
    /// Hand the next frame (by capture time) to the cloud side.
    Start,
    /// Nothing is due: feed the sample.
    Sample,
}

/// The driver's order of events, for anyone who must reproduce a replay (a threaded runner,
/// the tests): the oldest correction in flight (due at `due`) is applied before the sample at
/// `t` once it is due before `t`, unless a frame captured before it is still to be handed over
/// (`next_capture`); otherwise that frame is started once `t` has reached its capture time. A
/// correction due exactly at the first sample waits for it: before any IMU sample the filter
/// has no state to correct.
pub fn next_event(
    due: Option<MonoTime>,
    next_capture: Option<MonoTime>,
    t: MonoTime,
    first_sample: bool,
) -> Next {
    let complete_first = due.is_some_and(|r| next_capture.is_none_or(|c| r <= c));
    if complete_first && due.is_some_and(|r| r < t || (r == t && !first_sample)) {
        Next::Apply
    } else if next_capture.is_some_and(|c| c <= t) {
        Next::Start
    } else {
        Next::Sample
    }
}

/// Running min / max / mean of a duration in nanoseconds.
#[derive(Copy, Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timing {
    pub count: u64,
    pub total_ns: u64,
    pub min_ns: u64,
    pub max_ns: u64,
}

impl Timing {
    pub fn add(&mut self, ns: u64) {
        if self.count == 0 || ns < self.min_ns {
            self.min_ns = ns;
        }
        self.max_ns = self.max_ns.max(ns);
        self.total_ns += ns;
        self.count += 1;
    }

    pub fn mean_ns(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total_ns as f64 / self.count as f64
        }
    }
}

/// Per-stage timings.
#[derive(Copy, Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    pub imu_step: Timing,
    /// NaN removal + filter chain + CAM -> IMU.
    pub frame_prepare: Timing,
    /// Registration (all starts) + gates.
    pub frame_register: Timing,
    pub frame_apply: Timing,
    pub frame_total: Timing,
}

/// What happened to one frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameLog {
    pub index: usize,
    /// Capture time (IMU clock), seconds.
    pub t_capture_s: f64,
    /// When the correction was applied, seconds.
    pub t_applied_s: f64,
    /// Serialized as "accepted", "partial", "reacquired" or "rejected:<reason key>".
    pub verdict: Verdict,
    pub state: TrackingState,
    pub nis: Option<f64>,
    pub acquisition: bool,
    pub starts: u32,
    pub points_raw: usize,
    pub points_filtered: usize,
    pub iterations: Option<u32>,
    pub fitness: Option<f64>,
    pub inlier_ratio: Option<f64>,
    pub inlier_rmse: Option<f64>,
    pub degenerate_dims: u8,
    pub weakest_direction: Option<[f64; 6]>,
    /// 1-sigma of the fix along its weakest direction (metres, rotation scaled by 1 m).
    pub weakest_sigma: Option<f64>,
    /// Wall time of prepare + register for this frame, ms.
    pub processing_ms: f64,
}

/// Progress report, every ~1 % of IMU samples.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Progress {
    pub imu_done: usize,
    pub imu_total: usize,
    pub frames_done: usize,
    pub sequence_time_s: f64,
    pub state: TrackingState,
}

/// Result of a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunResult {
    #[serde(skip)]
    pub estimates: Vec<PoseEstimate>,
    pub frames: Vec<FrameLog>,
    pub frames_total: usize,
    /// Frames replaced in the busy slot by a newer one, or left after the last IMU sample.
    pub frames_dropped: usize,
    pub seconds_tracking: f64,
    pub seconds_degraded: f64,
    pub seconds_lost: f64,
    pub stats: FixStats,
    pub timings: Timings,
    /// The ESKF's bias and gravity estimates after the last sample (`None` in thesis mode).
    pub final_state: Option<FinalState>,
}

/// What the ESKF learnt about the IMU by the end of a run: biases to carry into a
/// calibration, and gravity in MAP (the map's tilt).
#[derive(Copy, Clone, Debug, PartialEq, Serialize)]
pub struct FinalState {
    /// Accelerometer bias, IMU axes, m/s^2.
    pub accel_bias: [f64; 3],
    /// Gyro bias, IMU axes, rad/s.
    pub gyro_bias: [f64; 3],
    /// Gravity in MAP, m/s^2.
    pub gravity_map: [f64; 3],
}

impl RunResult {
    /// Nothing run yet, with room for `imu` estimates and `frames` frame logs.
    fn empty(imu: usize, frames: usize) -> Self {
        RunResult {
            estimates: Vec::with_capacity(imu),
            frames: Vec::with_capacity(frames),
            frames_total: frames,
            frames_dropped: 0,
            seconds_tracking: 0.0,
            seconds_degraded: 0.0,
            seconds_lost: 0.0,
            stats: FixStats::default(),
            timings: Timings::default(),
            final_state: None,
        }
    }

    pub fn frames_accepted(&self) -> usize {
        self.frames
            .iter()
            .filter(|f| f.verdict.is_accepted())
            .count()
    }
    pub fn frames_rejected(&self) -> usize {
        self.frames.len() - self.frames_accepted()
    }
    /// Estimate samples in LOST.
    pub fn lost_samples(&self) -> usize {
        self.estimates
            .iter()
            .filter(|e| e.state == TrackingState::Lost)
            .count()
    }

    /// After `from` (e.g. a kidnap): the stamp of the first LOST estimate, and of the first
    /// TRACKING one after it (`None` for what never happened).
    pub fn lost_then_tracking(&self, from: MonoTime) -> (Option<MonoTime>, Option<MonoTime>) {
        let mut after = self.estimates.iter().filter(|e| e.t >= from);
        let lost = after.find(|e| e.state == TrackingState::Lost).map(|e| e.t);
        let back = lost.and_then(|_| {
            after
                .find(|e| e.state == TrackingState::Tracking)
                .map(|e| e.t)
        });
        (lost, back)
    }
}

struct InFlight {
    index: usize,
    ready: MonoTime,
    correction: Correction,
    processing_ns: u64,
}

/// A sequence's frames by position: stamps known up front, clouds loaded when the driver
/// reaches them, so a recording on disk need not fit in memory.
pub trait FrameSource {
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Stamp of frame `i` (host clock, before `rig.camera_time_offset_s`).
    fn stamp(&self, i: usize) -> MonoTime;
    /// Frame `i`; the error (which names the file) ends the run.
    fn load(&mut self, i: usize) -> Result<&CloudFrame, String>;
}

/// Frames already in memory.
impl FrameSource for &[CloudFrame] {
    fn len(&self) -> usize {
        <[CloudFrame]>::len(self)
    }
    fn stamp(&self, i: usize) -> MonoTime {
        self[i].t
    }
    fn load(&mut self, i: usize) -> Result<&CloudFrame, String> {
        Ok(&self[i])
    }
}

/// Runs an in-memory `seq` through `loc` (see [`run_frames`]).
pub fn run<F: FrameFilter, R: Registrar>(
    loc: &mut Localizer<F, R>,
    seq: &Sequence,
    params: &DriverParams,
    clock: &mut dyn FnMut() -> u64,
    progress: &mut dyn FnMut(&Progress),
) -> RunResult {
    let mut frames = seq.frames.as_slice();
    run_frames(loc, &seq.imu, &mut frames, params, clock, progress)
        .expect("frames in memory always load")
}

/// Runs the IMU stream and the frames through `loc` in timestamp order (see the module docs).
/// `clock` returns a monotonic nanosecond reading (use a constant in tests); `progress` is
/// called about 100 times. Fails only when a frame cannot be loaded.
pub fn run_frames<F: FrameFilter, R: Registrar, S: FrameSource>(
    loc: &mut Localizer<F, R>,
    imu: &[ImuRecord],
    frames: &mut S,
    params: &DriverParams,
    clock: &mut dyn FnMut() -> u64,
    progress: &mut dyn FnMut(&Progress),
) -> Result<RunResult, String> {
    let latency = params.latency_nanos();
    let capture: Vec<MonoTime> = (0..frames.len())
        .map(|i| loc.cloud.capture_time_of(frames.stamp(i)))
        .collect();
    let mut order: Vec<usize> = (0..frames.len()).collect();
    order.sort_by_key(|&i| capture[i]);
    let mut out = RunResult::empty(imu.len(), frames.len());
    let mut next = 0usize;
    let mut busy: std::collections::VecDeque<InFlight> =
        std::collections::VecDeque::with_capacity(64);
    let mut slot: Option<usize> = None;
    let every = (imu.len() / 100).max(1);

    for (k, rec) in imu.iter().enumerate() {
        let t = rec.sample.t;
        loop {
            let next_cap = order.get(next).map(|&i| capture[i]);
            let due = busy.front().map(|b| b.ready);
            match next_event(due, next_cap, t, k == 0) {
                Next::Apply => {
                    let f = busy
                        .pop_front()
                        .expect("Apply only with a correction in flight");
                    let outcome = loc.apply_correction(&f.correction);
                    out.frames.push(log(&f, outcome.verdict, outcome.state));
                    out.timings.frame_total.add(f.processing_ns);
                    if let Some(i) = slot.take() {
                        let frame = frames.load(i)?;
                        busy.push_back(start(
                            loc,
                            frame,
                            i,
                            f.ready,
                            latency,
                            clock,
                            &mut out.timings,
                        ));
                    }
                }
                Next::Start => {
                    let i = order[next];
                    next += 1;
                    if params.single_worker && !busy.is_empty() {
                        if slot.replace(i).is_some() {
                            out.frames_dropped += 1;
                        }
                    } else {
                        let frame = frames.load(i)?;
                        busy.push_back(start(
                            loc,
                            frame,
                            i,
                            capture[i],
                            latency,
                            clock,
                            &mut out.timings,
                        ));
                    }
                }
                Next::Sample => break,
            }
        }
        let c0 = clock();
        let e = loc.on_imu(rec);
        out.timings.imu_step.add(clock().saturating_sub(c0));
        if let Some(prev) = out.estimates.last() {
            let dt = e.t.secs_since(prev.t).max(0.0);
            match prev.state {
                TrackingState::Tracking => out.seconds_tracking += dt,
                TrackingState::Degraded => out.seconds_degraded += dt,
                TrackingState::Lost => out.seconds_lost += dt,
            }
        }
        out.estimates.push(e);
        if k % every == 0 || k + 1 == imu.len() {
            progress(&Progress {
                imu_done: k + 1,
                imu_total: imu.len(),
                frames_done: out.frames.len(),
                sequence_time_s: t.secs_since(imu[0].sample.t),
                state: e.state,
            });
        }
    }
    // Frames still in flight or waiting when the IMU stream ended never reached the output.
    out.frames_dropped += busy.len() + slot.is_some() as usize + (order.len() - next);
    out.stats = loc.imu.stats().clone();
    out.final_state = loc.imu.nominal().map(|x| FinalState {
        accel_bias: x.ba.into(),
        gyro_bias: x.bg.into(),
        gravity_map: x.g.into(),
    });
    Ok(out)
}

fn start<F: FrameFilter, R: Registrar>(
    loc: &mut Localizer<F, R>,
    frame: &CloudFrame,
    i: usize,
    at: MonoTime,
    latency: i64,
    clock: &mut dyn FnMut() -> u64,
    timings: &mut Timings,
) -> InFlight {
    let t_cap = loc.cloud.capture_time(frame);
    let predicted = loc.imu.estimate_at(t_cap);
    let c0 = clock();
    let raw = loc.cloud.prepare(frame);
    let c1 = clock();
    let correction = loc.cloud.register(t_cap, raw, &predicted);
    let c2 = clock();
    timings.frame_prepare.add(c1.saturating_sub(c0));
    timings.frame_register.add(c2.saturating_sub(c1));
    InFlight {
        index: i,
        ready: at.max(t_cap) + latency,
        correction,
        processing_ns: c2.saturating_sub(c0),
    }
}

fn log(f: &InFlight, v: Verdict, state: TrackingState) -> FrameLog {
    let c = &f.correction;
    let r = c.registration.as_ref();
    FrameLog {
        index: f.index,
        t_capture_s: c.t_capture.as_secs_f64(),
        t_applied_s: f.ready.as_secs_f64(),
        verdict: v,
        state,
        nis: v.nis(),
        acquisition: c.acquisition,
        starts: c.starts,
        points_raw: c.points_raw,
        points_filtered: c.points_filtered,
        iterations: r.map(|r| r.iterations),
        fitness: r.map(|r| r.fitness),
        inlier_ratio: r.map(|r| r.inlier_ratio),
        inlier_rmse: r.map(|r| r.inlier_rmse),
        degenerate_dims: c.measurement.map(|m| m.degenerate_dims).unwrap_or(0),
        weakest_direction: c.measurement.map(|m| m.weakest_direction),
        weakest_sigma: c.measurement.map(|m| {
            let w = nalgebra::Vector6::from_column_slice(&m.weakest_direction);
            (w.transpose() * m.covariance * w)[(0, 0)].max(0.0).sqrt()
        }),
        processing_ms: f.processing_ns as f64 * 1e-6,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn next_event_applies_due_corrections_first_but_never_before_an_earlier_frame() {
        let ms = MonoTime::from_millis_f64;
        // Due before the sample and before the next capture: apply.
        assert_eq!(
            next_event(Some(ms(5.0)), Some(ms(8.0)), ms(10.0), false),
            Next::Apply
        );
        // A frame captured before the correction is due goes first.
        assert_eq!(
            next_event(Some(ms(9.0)), Some(ms(8.0)), ms(10.0), false),
            Next::Start
        );
        // Due exactly at the sample: applied, except at the very first sample.
        assert_eq!(
            next_event(Some(ms(10.0)), None, ms(10.0), false),
            Next::Apply
        );
        assert_eq!(
            next_event(Some(ms(10.0)), None, ms(10.0), true),
            Next::Sample
        );
        // Not yet due, next frame not yet captured: feed the sample.
        assert_eq!(
            next_event(Some(ms(12.0)), Some(ms(11.0)), ms(10.0), false),
            Next::Sample
        );
        assert_eq!(
            next_event(None, Some(ms(10.0)), ms(10.0), false),
            Next::Start
        );
        assert_eq!(next_event(None, None, ms(10.0), false), Next::Sample);
    }
    use maploc_geom::{Covariance6, Pose};
    use nalgebra::Vector3;

    fn run_with_states(states: &[TrackingState]) -> RunResult {
        let mut r = RunResult::empty(states.len(), 0);
        r.estimates
            .extend(states.iter().enumerate().map(|(i, &state)| PoseEstimate {
                t: MonoTime::from_millis_f64(i as f64),
                t_map_imu: Pose::identity(),
                velocity_map: Vector3::zeros(),
                covariance: Covariance6::identity(),
                state,
                quality: 1.0,
            }));
        r
    }

    #[test]
    fn lost_then_tracking_after_a_time() {
        use TrackingState::*;
        let ms = MonoTime::from_millis_f64;
        // LOST at 1 ms is before `from`; the one counted is at 4 ms, TRACKING again at 6 ms.
        let r = run_with_states(&[Tracking, Lost, Tracking, Tracking, Lost, Degraded, Tracking]);
        assert_eq!(
            r.lost_then_tracking(ms(2.0)),
            (Some(ms(4.0)), Some(ms(6.0)))
        );
        // Never back, and never lost.
        let r = run_with_states(&[Tracking, Lost, Lost]);
        assert_eq!(r.lost_then_tracking(ms(0.0)), (Some(ms(1.0)), None));
        let r = run_with_states(&[Tracking, Degraded, Tracking]);
        assert_eq!(r.lost_then_tracking(ms(0.0)), (None, None));
    }
}
