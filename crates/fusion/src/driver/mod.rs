//! Offline driver shared by `replay`, `demo` and the end-to-end tests: runs a sequence through
//! a [`Localizer`] in timestamp order on one thread, emulating live behaviour.
//!
//! Live, the correction for a frame captured at `t` reaches the IMU side some time later.
//! Here a configured latency plays that role, deterministically: the correction is applied
//! when the IMU stream reaches `t + latency`. Two models: pipelined (default; the cloud side
//! keeps up with the frame rate and every frame's fix arrives `latency` late), or a single
//! worker whose every frame takes `latency` to process: frames arriving while it is busy wait
//! in a single latest-wins slot and older ones are dropped (the daemon's hand-off). Every
//! estimate is recorded right after its IMU sample, before anything later is known: the
//! written trajectory is causal.
//!
//! The order of events is [`events`]'s, which a threaded runner shares; this module is its
//! single-threaded runner. Time measurement is injected (`clock`), so it stays pure.

pub mod events;
pub mod report;

use std::collections::VecDeque;
use std::convert::Infallible;

use serde::Serialize;

use maploc_geom::{CloudFrame, ImuRecord, MonoTime, Sequence};

use crate::localizer::Localizer;
use crate::registrar::{FrameFilter, Registrar};
use crate::types::{Correction, TrackingState};
pub use events::{next_event, run_events, Event, Halves, Job, Next, Schedule};
pub use report::{pose_from_tum, FinalState, FrameLog, Progress, RunResult, Timing, Timings};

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

/// A sequence's frames by position: stamps known up front, clouds loaded when the driver
/// reaches them, so a recording on disk need not fit in memory.
pub trait FrameSource {
    /// Why a frame could not be loaded (it names the file).
    type Error;
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Stamp of frame `i` (host clock, before `rig.time_offset`).
    fn stamp(&self, i: usize) -> MonoTime;
    /// Frame `i`; an error ends the run.
    fn load(&mut self, i: usize) -> Result<&CloudFrame, Self::Error>;
}

/// Frames already in memory.
impl FrameSource for &[CloudFrame] {
    type Error = Infallible;
    fn len(&self) -> usize {
        <[CloudFrame]>::len(self)
    }
    fn stamp(&self, i: usize) -> MonoTime {
        self[i].t
    }
    fn load(&mut self, i: usize) -> Result<&CloudFrame, Infallible> {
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
    match run_frames(loc, &seq.imu, &mut frames, params, clock, progress) {
        Ok(r) => r,
        Err(never) => match never {},
    }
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
) -> Result<RunResult, S::Error> {
    let capture = (0..frames.len())
        .map(|i| loc.cloud.capture_time_of(frames.stamp(i)))
        .collect();
    let mut schedule = Schedule::new(capture, params);
    let mut inline = Inline {
        out: RunResult::empty(imu.len(), frames.len()),
        loc,
        frames,
        in_flight: VecDeque::with_capacity(64),
        clock,
        progress,
        imu,
        every: (imu.len() / 100).max(1),
    };
    run_events(imu, &mut schedule, &mut inline)?;
    let Inline { mut out, loc, .. } = inline;
    out.frames_dropped = schedule.dropped();
    out.stats = loc.imu.stats().clone();
    out.final_state = loc.imu.nominal().map(|x| FinalState {
        accel_bias: x.ba.into(),
        gyro_bias: x.bg.into(),
        gravity_map: x.g.into(),
    });
    Ok(out)
}

/// Both halves on the caller's thread, timed, logging every frame and state.
struct Inline<'a, F: FrameFilter, R: Registrar, S: FrameSource> {
    loc: &'a mut Localizer<F, R>,
    frames: &'a mut S,
    /// The corrections of the started jobs, oldest first, with their processing time.
    in_flight: VecDeque<(Correction, u64)>,
    clock: &'a mut dyn FnMut() -> u64,
    progress: &'a mut dyn FnMut(&Progress),
    imu: &'a [ImuRecord],
    /// Progress every this many samples.
    every: usize,
    out: RunResult,
}

impl<F: FrameFilter, R: Registrar, S: FrameSource> Halves for Inline<'_, F, R, S> {
    type Error = S::Error;

    fn start(&mut self, job: &Job) -> Result<(), S::Error> {
        let frame = self.frames.load(job.index)?;
        let loc = &mut *self.loc;
        let predicted = loc.imu.estimate_at(job.capture);
        let c0 = (self.clock)();
        let raw = loc.cloud.prepare(frame);
        let c1 = (self.clock)();
        let correction = loc.cloud.register(job.capture, raw, &predicted);
        let c2 = (self.clock)();
        let t = &mut self.out.timings;
        t.frame_prepare.add(c1.saturating_sub(c0));
        t.frame_register.add(c2.saturating_sub(c1));
        self.in_flight
            .push_back((correction, c2.saturating_sub(c0)));
        Ok(())
    }

    fn apply(&mut self, job: &Job) -> Result<(), S::Error> {
        let (correction, processing_ns) = self
            .in_flight
            .pop_front()
            .expect("the schedule applies only started jobs");
        let outcome = self.loc.apply_correction(&correction);
        let filtered = self.loc.imu.estimate_at(correction.t_capture).t_map_imu;
        self.out.frames.push(FrameLog::new(
            job,
            &correction,
            outcome,
            &filtered,
            processing_ns,
        ));
        self.out.timings.frame_total.add(processing_ns);
        Ok(())
    }

    fn sample(&mut self, k: usize, rec: &ImuRecord) -> Result<(), S::Error> {
        let out = &mut self.out;
        let c0 = (self.clock)();
        let e = self.loc.on_imu(rec);
        out.timings.imu_step.add((self.clock)().saturating_sub(c0));
        if let Some(prev) = out.estimates.last() {
            let dt = e.t.secs_since(prev.t).max(0.0);
            match prev.state {
                TrackingState::Tracking => out.seconds_tracking += dt,
                TrackingState::Degraded => out.seconds_degraded += dt,
                TrackingState::Lost => out.seconds_lost += dt,
            }
        }
        out.estimates.push(e);
        let n = self.imu.len();
        if k.is_multiple_of(self.every) || k + 1 == n {
            (self.progress)(&Progress {
                imu_done: k + 1,
                imu_total: n,
                frames_done: out.frames.len(),
                sequence_time_s: rec.sample.t.secs_since(self.imu[0].sample.t),
                state: e.state,
            });
        }
        Ok(())
    }
}
