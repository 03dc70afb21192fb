//! The order of events, one piece for every runner: which comes next before an IMU sample —
//! a correction applied, a frame handed to the cloud side, or the sample itself.
//!
//! [`Schedule`] keeps the book (frames by capture time, the fixes in flight, the single
//! worker's waiting slot) and [`run_events`] walks the IMU stream through it, calling a
//! [`Halves`]: the single-threaded driver calls both halves inline; a threaded runner (the
//! two-thread test, the daemon) hands frames to a cloud worker and waits for its
//! corrections. Given the same schedule, every runner sees the same events in the same order,
//! so a threaded run reproduces a replay exactly.

use std::collections::VecDeque;

use maploc_geom::{ImuRecord, MonoTime};

use super::DriverParams;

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

/// The rule behind [`Schedule`]: the oldest correction in flight (due at `due`) is applied
/// before the sample at `t` once it is due before `t`, unless a frame captured before it is
/// still to be handed over (`next_capture`); otherwise that frame is started once `t` has
/// reached its capture time. A correction due exactly at the first sample waits for it: before
/// any IMU sample the filter has no state to correct.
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

/// One frame's trip through the cloud side.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Job {
    /// The frame's position in the sequence.
    pub index: usize,
    /// Capture time on the IMU clock: the cloud side registers from the estimate at it.
    pub capture: MonoTime,
    /// When its correction reaches the IMU side.
    pub due: MonoTime,
}

/// An event of [`Schedule::next`].
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Event {
    /// Hand the job's frame to the cloud side.
    Start(Job),
    /// Apply the job's correction: the oldest started and not yet applied.
    Apply(Job),
    /// Feed the IMU sample.
    Sample,
}

/// The bookkeeping behind the order of events, for a sequence whose capture times are known
/// (see the [`super`] docs for the latency models).
#[derive(Clone, Debug)]
pub struct Schedule {
    capture: Vec<MonoTime>,
    /// Frame indices by capture time, and the next one to hand over.
    order: Vec<usize>,
    next: usize,
    in_flight: VecDeque<Job>,
    /// Single worker: the frame waiting for it (latest wins), and the job it takes up when
    /// it frees, to be started before anything else.
    single_worker: bool,
    slot: Option<usize>,
    taken_up: Option<Job>,
    latency: i64,
    replaced: usize,
}

impl Schedule {
    /// `capture[i]`: frame i's capture time on the IMU clock.
    pub fn new(capture: Vec<MonoTime>, params: &DriverParams) -> Self {
        let mut order: Vec<usize> = (0..capture.len()).collect();
        order.sort_by_key(|&i| capture[i]);
        Schedule {
            capture,
            order,
            next: 0,
            in_flight: VecDeque::with_capacity(64),
            single_worker: params.single_worker,
            slot: None,
            taken_up: None,
            latency: params.latency_nanos(),
            replaced: 0,
        }
    }

    /// The next event before the IMU sample at `t` (`first_sample`: the stream's first).
    pub fn next(&mut self, t: MonoTime, first_sample: bool) -> Event {
        if let Some(job) = self.taken_up.take() {
            return Event::Start(job);
        }
        loop {
            let next_capture = self.order.get(self.next).map(|&i| self.capture[i]);
            let due = self.in_flight.front().map(|j| j.due);
            match next_event(due, next_capture, t, first_sample) {
                Next::Apply => {
                    let job = self
                        .in_flight
                        .pop_front()
                        .expect("Apply only with a correction in flight");
                    if let Some(i) = self.slot.take() {
                        // The worker frees up when this correction is due and takes the
                        // waiting frame.
                        let taken = self.job(i, job.due);
                        self.in_flight.push_back(taken);
                        self.taken_up = Some(taken);
                    }
                    return Event::Apply(job);
                }
                Next::Start => {
                    let i = self.order[self.next];
                    self.next += 1;
                    if self.single_worker && !self.in_flight.is_empty() {
                        if self.slot.replace(i).is_some() {
                            self.replaced += 1;
                        }
                        continue;
                    }
                    let job = self.job(i, self.capture[i]);
                    self.in_flight.push_back(job);
                    return Event::Start(job);
                }
                Next::Sample => return Event::Sample,
            }
        }
    }

    /// Frame `i` started at `at` (its capture, or later when it waited for the worker).
    fn job(&self, i: usize, at: MonoTime) -> Job {
        let capture = self.capture[i];
        Job {
            index: i,
            capture,
            due: at.max(capture) + self.latency,
        }
    }

    /// Frames whose correction was not applied: replaced in the busy slot by a newer one and,
    /// once the IMU stream has ended, still in flight, waiting or never handed over.
    pub fn dropped(&self) -> usize {
        self.replaced
            + self.in_flight.len()
            + self.slot.is_some() as usize
            + (self.order.len() - self.next)
    }
}

/// What a runner does at each event.
pub trait Halves {
    type Error;
    /// Hand the job's frame to the cloud side, with the estimate at its capture time.
    fn start(&mut self, job: &Job) -> Result<(), Self::Error>;
    /// The job's correction reaches the IMU side.
    fn apply(&mut self, job: &Job) -> Result<(), Self::Error>;
    /// IMU sample `k` of the stream.
    fn sample(&mut self, k: usize, rec: &ImuRecord) -> Result<(), Self::Error>;
}

/// The event loop: the IMU stream through `halves` in the schedule's order. Stops at the
/// first error.
pub fn run_events<H: Halves>(
    imu: &[ImuRecord],
    schedule: &mut Schedule,
    halves: &mut H,
) -> Result<(), H::Error> {
    for (k, rec) in imu.iter().enumerate() {
        loop {
            match schedule.next(rec.sample.t, k == 0) {
                Event::Start(job) => halves.start(&job)?,
                Event::Apply(job) => halves.apply(&job)?,
                Event::Sample => break,
            }
        }
        halves.sample(k, rec)?;
    }
    Ok(())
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

    #[test]
    fn a_single_worker_takes_the_latest_waiting_frame_when_it_frees_up() {
        let ms = MonoTime::from_millis_f64;
        let params = DriverParams {
            latency_s: 0.025,
            single_worker: true,
        };
        // Frames every 10 ms, each taking the worker 25 ms.
        let mut s = Schedule::new((0..4).map(|i| ms(10.0 * i as f64)).collect(), &params);
        let mut events = Vec::new();
        for k in 0..8 {
            let t = ms(1.0 + 10.0 * k as f64);
            loop {
                match s.next(t, k == 0) {
                    Event::Sample => break,
                    e => events.push(e),
                }
            }
        }
        let job = |index, capture, due| Job {
            index,
            capture: ms(capture),
            due: ms(due),
        };
        // Frame 1 waits, frame 2 replaces it; frame 2 starts when frame 0's fix is due.
        assert_eq!(
            events,
            vec![
                Event::Start(job(0, 0.0, 25.0)),
                Event::Apply(job(0, 0.0, 25.0)),
                Event::Start(job(2, 20.0, 50.0)),
                Event::Apply(job(2, 20.0, 50.0)),
                Event::Start(job(3, 30.0, 75.0)),
            ]
        );
        assert_eq!(s.dropped(), 2, "frame 1 replaced, frame 3 still in flight");
    }
}
