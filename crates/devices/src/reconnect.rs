//! Keeps a source alive across unplugs: on `Disconnected` (or a run of `Timeout`s) it
//! re-opens with exponential backoff, and logs every state change as a [`LinkEvent`].
//!
//! Each call does at most one re-open attempt, so the caller's loop keeps control (and
//! can shut down) while a device is away. The backoff sleep is injected ([`Sleeper`]).

use std::time::Duration;

use maploc_geom::{DepthFrame, ImuSample};

use crate::error::SourceError;
use crate::source::{DepthSource, ImuSource, Reopen};

/// Exponential backoff: `initial * factor^attempt`, capped at `max`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Backoff {
    pub initial: Duration,
    pub max: Duration,
    pub factor: f64,
}

impl Default for Backoff {
    fn default() -> Self {
        Backoff {
            initial: Duration::from_millis(100),
            max: Duration::from_secs(5),
            factor: 2.0,
        }
    }
}

impl Backoff {
    /// The delay before re-open attempt `attempt` (0-based).
    pub fn delay(&self, attempt: u32) -> Duration {
        let f = self.factor.max(1.0).powi(attempt.min(64) as i32);
        let secs = (self.initial.as_secs_f64() * f).min(self.max.as_secs_f64());
        Duration::from_secs_f64(secs)
    }
}

/// How the reconnecting wrapper waits between attempts.
pub trait Sleeper: Send {
    fn sleep(&mut self, d: Duration);
}

/// Really sleeps (the daemon).
#[derive(Copy, Clone, Debug, Default)]
pub struct ThreadSleeper;

impl Sleeper for ThreadSleeper {
    fn sleep(&mut self, d: Duration) {
        std::thread::sleep(d);
    }
}

/// Records the requested delays without sleeping (tests, replay).
#[derive(Clone, Debug, Default)]
pub struct RecordingSleeper {
    pub slept: Vec<Duration>,
}

impl Sleeper for RecordingSleeper {
    fn sleep(&mut self, d: Duration) {
        self.slept.push(d);
    }
}

/// A change of the link state.
#[derive(Clone, Debug, PartialEq)]
pub enum LinkEvent {
    /// The source stopped delivering; `error` says why.
    Lost { error: SourceError },
    /// About to re-open (attempt counts from 1) after waiting `delay`.
    Retrying { attempt: u32, delay: Duration },
    /// That attempt failed.
    RetryFailed { attempt: u32, error: SourceError },
    /// Open again after `attempts` attempts.
    Recovered { attempts: u32 },
}

/// A reconnecting [`ImuSource`] / [`DepthSource`].
pub struct Reconnecting<S, Z = ThreadSleeper> {
    inner: S,
    /// The inner source's name for the log lines, copied at the first read so that later
    /// reads allocate nothing.
    name: String,
    backoff: Backoff,
    sleeper: Z,
    /// Consecutive timeouts that count as a loss (a device that stops streaming).
    max_timeouts: u32,
    timeouts: u32,
    down: bool,
    attempt: u32,
    events: Vec<LinkEvent>,
}

impl<S: Reopen, Z: Sleeper> Reconnecting<S, Z> {
    pub fn new(inner: S, backoff: Backoff, sleeper: Z, max_timeouts: u32) -> Self {
        Reconnecting {
            name: String::new(),
            inner,
            backoff,
            sleeper,
            max_timeouts: max_timeouts.max(1),
            timeouts: 0,
            down: false,
            attempt: 0,
            events: Vec::new(),
        }
    }

    pub fn inner(&self) -> &S {
        &self.inner
    }

    pub fn sleeper(&self) -> &Z {
        &self.sleeper
    }

    pub fn is_up(&self) -> bool {
        !self.down
    }

    /// State changes since the last call, oldest first.
    pub fn take_events(&mut self) -> Vec<LinkEvent> {
        std::mem::take(&mut self.events)
    }

    fn event(&mut self, e: LinkEvent) {
        let name = &self.name;
        match &e {
            LinkEvent::Lost { error } => tracing::warn!("{name}: link lost: {error}"),
            LinkEvent::Retrying { attempt, delay } => {
                tracing::info!(
                    "{name}: re-open attempt {attempt} in {} ms",
                    delay.as_millis()
                )
            }
            LinkEvent::RetryFailed { attempt, error } => {
                tracing::info!("{name}: re-open attempt {attempt} failed: {error}")
            }
            LinkEvent::Recovered { attempts } => {
                tracing::warn!("{name}: recovered after {attempts} attempt(s)")
            }
        }
        self.events.push(e);
    }

    /// One re-open attempt when down. `Err` = still down.
    fn ensure_up(&mut self) -> Result<(), SourceError> {
        if !self.down {
            return Ok(());
        }
        let delay = self.backoff.delay(self.attempt);
        self.attempt += 1;
        let attempt = self.attempt;
        self.event(LinkEvent::Retrying { attempt, delay });
        self.sleeper.sleep(delay);
        match self.inner.reopen() {
            Ok(()) => {
                self.down = false;
                self.timeouts = 0;
                self.attempt = 0;
                self.event(LinkEvent::Recovered { attempts: attempt });
                Ok(())
            }
            Err(SourceError::Ended { device }) => Err(SourceError::Ended { device }),
            Err(error) => {
                self.event(LinkEvent::RetryFailed {
                    attempt,
                    error: error.clone(),
                });
                Err(match error {
                    e @ SourceError::Disconnected { .. } => e,
                    other => SourceError::Disconnected {
                        device: self.name.clone(),
                        detail: other.to_string(),
                    },
                })
            }
        }
    }

    /// Book-keeping after a read.
    fn after<T>(&mut self, r: Result<T, SourceError>) -> Result<T, SourceError> {
        let Err(e) = &r else {
            self.timeouts = 0;
            return r;
        };
        let lost = match e {
            SourceError::Timeout { .. } => {
                self.timeouts += 1;
                self.timeouts >= self.max_timeouts
            }
            SourceError::Disconnected { .. } => true,
            _ => false,
        };
        if lost {
            self.down = true;
            let error = e.clone();
            self.event(LinkEvent::Lost { error });
        }
        r
    }
}

impl<S: ImuSource + Reopen, Z: Sleeper> ImuSource for Reconnecting<S, Z> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn next_sample(&mut self, timeout: Duration) -> Result<ImuSample, SourceError> {
        if self.name.is_empty() {
            self.name = self.inner.name().to_owned();
        }
        self.ensure_up()?;
        let r = self.inner.next_sample(timeout);
        self.after(r)
    }
}

impl<S: DepthSource + Reopen, Z: Sleeper> DepthSource for Reconnecting<S, Z> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn next_frame(&mut self, timeout: Duration, frame: &mut DepthFrame) -> Result<(), SourceError> {
        if self.name.is_empty() {
            self.name = self.inner.name().to_owned();
        }
        self.ensure_up()?;
        let r = self.inner.next_frame(timeout, frame);
        self.after(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::MonoTime;
    use nalgebra::Vector3;

    #[test]
    fn backoff_grows_and_caps() {
        let b = Backoff::default();
        let ms: Vec<u128> = (0..8).map(|a| b.delay(a).as_millis()).collect();
        assert_eq!(ms, [100, 200, 400, 800, 1600, 3200, 5000, 5000]);
    }

    /// A source scripted per call: Ok, Timeout, Disconnected; re-opens fail `fail_reopens` times.
    struct Scripted {
        script: Vec<Option<SourceError>>,
        fail_reopens: u32,
        reopens: u32,
    }

    impl ImuSource for Scripted {
        fn name(&self) -> &str {
            "scripted"
        }
        fn next_sample(&mut self, _: Duration) -> Result<ImuSample, SourceError> {
            if self.script.is_empty() {
                return Err(SourceError::Ended {
                    device: "scripted".into(),
                });
            }
            match self.script.remove(0) {
                None => Ok(ImuSample {
                    t: MonoTime(0),
                    accel: Vector3::zeros(),
                    gyro: Vector3::zeros(),
                    mag: None,
                }),
                Some(e) => Err(e),
            }
        }
    }

    impl Reopen for Scripted {
        fn reopen(&mut self) -> Result<(), SourceError> {
            self.reopens += 1;
            if self.reopens <= self.fail_reopens {
                Err(SourceError::Disconnected {
                    device: "scripted".into(),
                    detail: "not back yet".into(),
                })
            } else {
                Ok(())
            }
        }
    }

    #[test]
    fn disconnect_retries_with_backoff_and_reports_every_change() {
        let gone = SourceError::Disconnected {
            device: "scripted".into(),
            detail: "unplugged".into(),
        };
        let t = |ms| SourceError::Timeout {
            device: "scripted".into(),
            timeout: Duration::from_millis(ms),
        };
        let src = Scripted {
            script: vec![
                None,
                Some(gone.clone()),
                None,
                Some(t(10)),
                Some(t(10)),
                None,
            ],
            fail_reopens: 2,
            reopens: 0,
        };
        let mut r = Reconnecting::new(src, Backoff::default(), RecordingSleeper::default(), 3);
        let d = Duration::from_millis(10);
        assert!(r.next_sample(d).is_ok());
        assert_eq!(r.next_sample(d), Err(gone.clone()));
        assert!(!r.is_up());
        // Two failed attempts, then it comes back and the script continues.
        assert!(matches!(
            r.next_sample(d),
            Err(SourceError::Disconnected { .. })
        ));
        assert!(matches!(
            r.next_sample(d),
            Err(SourceError::Disconnected { .. })
        ));
        assert!(r.next_sample(d).is_ok());
        // Two timeouts are below max_timeouts = 3: reported, but not a loss.
        assert!(matches!(r.next_sample(d), Err(SourceError::Timeout { .. })));
        assert!(matches!(r.next_sample(d), Err(SourceError::Timeout { .. })));
        assert!(r.next_sample(d).is_ok());
        assert!(matches!(r.next_sample(d), Err(SourceError::Ended { .. })));
        let ev = r.take_events();
        assert_eq!(ev.len(), 7, "{ev:?}");
        assert_eq!(ev[0], LinkEvent::Lost { error: gone });
        assert!(matches!(ev[1], LinkEvent::Retrying { attempt: 1, .. }));
        assert!(matches!(ev[2], LinkEvent::RetryFailed { attempt: 1, .. }));
        assert!(matches!(ev[3], LinkEvent::Retrying { attempt: 2, .. }));
        assert!(matches!(ev[5], LinkEvent::Retrying { attempt: 3, .. }));
        assert_eq!(ev[6], LinkEvent::Recovered { attempts: 3 });
        let slept: Vec<u128> = r.sleeper().slept.iter().map(|d| d.as_millis()).collect();
        assert_eq!(slept, [100, 200, 400]);
    }

    #[test]
    fn a_run_of_timeouts_counts_as_a_loss() {
        let t = SourceError::Timeout {
            device: "scripted".into(),
            timeout: Duration::from_millis(5),
        };
        let src = Scripted {
            script: vec![Some(t.clone()), Some(t.clone()), None],
            fail_reopens: 0,
            reopens: 0,
        };
        let mut r = Reconnecting::new(src, Backoff::default(), RecordingSleeper::default(), 2);
        let d = Duration::from_millis(5);
        assert!(r.next_sample(d).is_err());
        assert!(r.is_up());
        assert!(r.next_sample(d).is_err());
        assert!(!r.is_up());
        assert!(r.next_sample(d).is_ok());
        assert_eq!(r.inner().reopens, 1);
        let ev = r.take_events();
        assert_eq!(ev[0], LinkEvent::Lost { error: t });
        assert_eq!(ev.last(), Some(&LinkEvent::Recovered { attempts: 1 }));
    }
}
