//! Delayed fixes: the ESKF with a history of its past states, so a fix is corrected at its
//! capture time and every later sample re-run on the corrected state.

pub mod history;

use maploc_geom::{ImuSample, MonoTime};

use crate::eskf::{Filter, ImuInput, Model};
use history::{Entry, History};

/// The ESKF, its history and the two states that sit between history entries.
pub struct DelayedEskf {
    model: Model,
    f: Filter,
    hist: History,
    /// The newest sample as the filter uses it (the next interval's start).
    last_sample: Option<ImuInput>,
    /// The state right after the latest correction (it sits between history entries).
    last_corrected: Option<Filter>,
}

impl DelayedEskf {
    pub fn new(model: Model, start: Filter, history_len: usize) -> Self {
        DelayedEskf {
            model,
            f: start,
            hist: History::new(history_len),
            last_sample: None,
            last_corrected: None,
        }
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    pub fn model_mut(&mut self) -> &mut Model {
        &mut self.model
    }

    /// The state at the latest sample or correction.
    pub fn current(&self) -> &Filter {
        &self.f
    }

    /// Propagates over the interval ending at `s` (the mean of its two samples) and records
    /// the step; the first sample only sets the time.
    pub fn on_sample(&mut self, s: &ImuSample) {
        let t = s.t;
        let sample = ImuInput {
            accel: s.accel,
            gyro: s.gyro,
        };
        let input = match self.last_sample {
            Some(prev) => {
                let input = ImuInput::interval(&prev, &sample);
                self.model.propagate_to(&mut self.f, &input, t);
                input
            }
            None => {
                self.f.x.t = t;
                sample
            }
        };
        self.last_sample = Some(sample);
        self.hist.push(Entry {
            input,
            filter: self.f,
        });
    }

    /// State at `t`, and the history entry it was propagated from: the newest entry (or the
    /// last correction) at or before `t`, propagated to `t` with the measurement of the
    /// interval containing `t`. `None` when `t` is older than the history.
    pub fn state_at(&self, t: MonoTime) -> Option<(Filter, usize)> {
        let k = self.hist.index_at_or_before(t)?;
        let mut f = self.hist.get(k).filter;
        if let Some(c) = self.last_corrected {
            if c.x.t > f.x.t && c.x.t <= t {
                f = c;
            }
        }
        if f.x.t < t {
            let input = if k + 1 < self.hist.len() {
                self.hist.get(k + 1).input
            } else {
                self.last_sample?
            };
            self.model.propagate_to(&mut f, &input, t);
        }
        Some((f, k))
    }

    /// Takes `f`, corrected at a time within entry k's interval, and re-runs every later
    /// sample from it.
    pub fn replay_from(&mut self, mut f: Filter, k: usize) {
        self.last_corrected = Some(f);
        for j in k + 1..self.hist.len() {
            let entry = self.hist.get_mut(j);
            if entry.filter.x.t <= f.x.t {
                continue;
            }
            self.model
                .propagate_to(&mut f, &entry.input, entry.filter.x.t);
            entry.filter = f;
        }
        self.f = f;
    }

    /// Takes `f`, corrected as if it were current (no delay compensation).
    pub fn replace_current(&mut self, f: Filter) {
        self.f = f;
    }
}
