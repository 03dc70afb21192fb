//! The TRACKING / DEGRADED / LOST state machine (the states are documented on
//! [`TrackingState`]):
//! - start: DEGRADED (nothing confirmed the origin yet);
//! - accepted fix in all directions -> TRACKING; accepted in some directions -> DEGRADED;
//! - rejected fix -> DEGRADED, or LOST after `gate.lost_after_rejections` in a row;
//! - no accepted fix for `gate.degraded_after_s` -> DEGRADED, `gate.lost_after_s` -> LOST;
//!   position 1-sigma above `gate.lost_sigma_position` -> LOST;
//! - LOST -> TRACKING only through an accepted fix (while LOST the cloud side only produces
//!   multi-start acquisition fixes, which passed the stricter gates; the ESKF resets its pose
//!   to such a fix instead of blending it with a prediction known to be wrong).

use maploc_geom::MonoTime;

use crate::params::GateParams;
use crate::types::TrackingState;

/// The state and what drives it: the time of the first sample and of the last accepted fix,
/// and the run of rejections since.
#[derive(Clone, Debug)]
pub struct StateMachine {
    gate: GateParams,
    state: TrackingState,
    start: Option<MonoTime>,
    last_accept: Option<MonoTime>,
    consecutive_rejections: u32,
}

impl StateMachine {
    pub fn new(gate: &GateParams) -> Self {
        StateMachine {
            gate: *gate,
            state: TrackingState::Degraded,
            start: None,
            last_accept: None,
            consecutive_rejections: 0,
        }
    }

    pub fn state(&self) -> TrackingState {
        self.state
    }

    /// Capture time of the last accepted fix: a fix captured before it is stale.
    pub fn last_accept(&self) -> Option<MonoTime> {
        self.last_accept
    }

    /// After the IMU sample at `t`: the timers, and the position 1-sigma (ESKF only; asked
    /// only when the state is not already LOST).
    pub fn on_sample(&mut self, t: MonoTime, sigma_position: impl FnOnce() -> Option<f64>) {
        self.start.get_or_insert(t);
        if self.state == TrackingState::Lost {
            return;
        }
        let since = t.secs_since(self.last_accept.or(self.start).unwrap_or(t));
        let g = &self.gate;
        if since > g.lost_after_s {
            self.state = TrackingState::Lost;
        } else if since > g.degraded_after_s && self.state == TrackingState::Tracking {
            self.state = TrackingState::Degraded;
        }
        if sigma_position().is_some_and(|s| s > g.lost_sigma_position) {
            self.state = TrackingState::Lost;
        }
    }

    pub fn on_rejection(&mut self) {
        self.consecutive_rejections += 1;
        if self.consecutive_rejections >= self.gate.lost_after_rejections {
            self.state = TrackingState::Lost;
        } else if self.state == TrackingState::Tracking {
            self.state = TrackingState::Degraded;
        }
    }

    /// An accepted fix captured at `t`; `partial`: it constrained only some directions.
    pub fn on_accept(&mut self, t: MonoTime, partial: bool) {
        self.consecutive_rejections = 0;
        self.last_accept = Some(t);
        self.state = if partial {
            TrackingState::Degraded
        } else {
            TrackingState::Tracking
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silence_degrades_then_loses_and_only_a_fix_brings_tracking_back() {
        let ms = MonoTime::from_millis_f64;
        let mut s = StateMachine::new(&GateParams::default());
        s.on_sample(ms(0.0), || None);
        assert_eq!(s.state(), TrackingState::Degraded);
        s.on_accept(ms(0.0), false);
        s.on_sample(ms(100.0), || None);
        assert_eq!(s.state(), TrackingState::Tracking);
        s.on_sample(ms(400.0), || None);
        assert_eq!(s.state(), TrackingState::Degraded);
        s.on_sample(ms(1100.0), || None);
        assert_eq!(s.state(), TrackingState::Lost);
        s.on_sample(ms(1104.0), || unreachable!("not asked while LOST"));
        s.on_accept(ms(1100.0), false);
        assert_eq!(s.state(), TrackingState::Tracking);
        s.on_sample(ms(1104.0), || Some(0.6));
        assert_eq!(s.state(), TrackingState::Lost);
    }
}
