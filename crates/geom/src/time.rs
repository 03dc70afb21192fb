//! One host monotonic clock, in nanoseconds, for every sample.
//!
//! Device timestamps are mapped onto it by the device layer. Offline, a sequence's zero
//! (its first sample of either sensor) is time 0.

use serde::{Deserialize, Serialize};
use std::ops::{Add, Sub};

/// A point on the host monotonic clock, in nanoseconds from an arbitrary zero.
#[derive(
    Copy, Clone, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize,
)]
pub struct MonoTime(pub i64);

impl MonoTime {
    pub const ZERO: MonoTime = MonoTime(0);

    pub const fn from_nanos(ns: i64) -> Self {
        MonoTime(ns)
    }

    pub const fn nanos(self) -> i64 {
        self.0
    }

    /// Rounds to the nearest nanosecond.
    pub fn from_secs_f64(s: f64) -> Self {
        MonoTime((s * 1e9).round() as i64)
    }

    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-9
    }

    /// Milliseconds, as the thesis' sequence files store them (rounded to the nanosecond).
    pub fn from_millis_f64(ms: f64) -> Self {
        MonoTime((ms * 1e6).round() as i64)
    }

    pub fn as_millis_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }

    pub const fn from_micros(us: i64) -> Self {
        MonoTime(us * 1000)
    }

    /// Seconds from `earlier` to `self` (negative when `earlier` is later).
    pub fn secs_since(self, earlier: MonoTime) -> f64 {
        (self.0 - earlier.0) as f64 * 1e-9
    }
}

impl Add<i64> for MonoTime {
    type Output = MonoTime;
    /// Adds nanoseconds.
    fn add(self, ns: i64) -> MonoTime {
        MonoTime(self.0 + ns)
    }
}

impl Sub for MonoTime {
    type Output = i64;
    /// Difference in nanoseconds.
    fn sub(self, other: MonoTime) -> i64 {
        self.0 - other.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn millisecond_round_trip_keeps_microseconds() {
        let t = MonoTime::from_millis_f64(1234.567);
        assert_eq!(t.nanos(), 1_234_567_000);
        assert!((t.as_millis_f64() - 1234.567).abs() < 1e-9);
        assert_eq!(MonoTime::from_secs_f64(1.5) - MonoTime::ZERO, 1_500_000_000);
        assert!((MonoTime(2_000_000_000).secs_since(MonoTime(500_000_000)) - 1.5).abs() < 1e-12);
    }
}
