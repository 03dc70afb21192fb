//! Host time, and device clocks mapped onto it.
//!
//! Every sample carries one host monotonic clock in nanoseconds ([`MonoTime`]). [`host_now`]
//! measures it from a process-wide epoch (the first call), so all sources in a process share
//! one zero. Devices stamp data with their own clocks (the Xtion in µs, the Phidget with a
//! millisecond counter); [`TimeMapper`] maps those onto the host clock.

use std::sync::OnceLock;
use std::time::Instant;

use maploc_geom::MonoTime;

/// The host monotonic clock, nanoseconds since the first call in this process.
pub fn host_now() -> MonoTime {
    static EPOCH: OnceLock<Instant> = OnceLock::new();
    let epoch = *EPOCH.get_or_init(Instant::now);
    MonoTime(epoch.elapsed().as_nanos() as i64)
}

/// Maps a device clock onto the host clock with a slowly adapting offset.
///
/// A report's host arrival time is `device time + offset + latency`, with latency >= 0 and
/// jittery (USB polling, scheduling). The smallest `host - device` seen is the best estimate
/// of `offset + minimum latency`, so the estimate follows any *decrease* at once; increases
/// (the device clock running slow) are followed slowly, by `drift_gain` of the difference
/// per update, so one late report cannot drag the stamps. A difference beyond
/// `reset_threshold_ns` means the device clock restarted (re-plug): the estimator re-seeds.
/// Output stamps never go backwards. Pure: no clock reads.
#[derive(Clone, Debug)]
pub struct TimeMapper {
    offset: Option<i64>,
    drift_gain: f64,
    reset_threshold_ns: i64,
    last_out: Option<i64>,
    resets: u64,
}

impl Default for TimeMapper {
    fn default() -> Self {
        TimeMapper::new(1e-3, 500_000_000)
    }
}

impl TimeMapper {
    pub fn new(drift_gain: f64, reset_threshold_ns: i64) -> Self {
        TimeMapper {
            offset: None,
            drift_gain,
            reset_threshold_ns,
            last_out: None,
            resets: 0,
        }
    }

    /// Host time of a device reading stamped `device_ns`, which arrived at `host`.
    pub fn map(&mut self, device_ns: i64, host: MonoTime) -> MonoTime {
        let candidate = host.0.saturating_sub(device_ns);
        let offset = match self.offset {
            None => candidate,
            Some(o) if candidate <= o => {
                if o - candidate > self.reset_threshold_ns {
                    self.resets += 1;
                }
                candidate
            }
            Some(o) if candidate - o > self.reset_threshold_ns => {
                self.resets += 1;
                candidate
            }
            Some(o) => o + ((candidate - o) as f64 * self.drift_gain) as i64,
        };
        self.offset = Some(offset);
        let mut out = device_ns.saturating_add(offset);
        if let Some(last) = self.last_out {
            // A big downward re-seed would otherwise move stamps into the past.
            out = out.max(last + 1);
        }
        self.last_out = Some(out);
        MonoTime(out)
    }

    /// Forget the offset (after a re-plug the device clock restarts); keeps monotonicity.
    pub fn reseed(&mut self) {
        self.offset = None;
    }

    /// The current `host - device` estimate, ns.
    pub fn offset_ns(&self) -> Option<i64> {
        self.offset
    }

    /// How many times a clock jump re-seeded the estimate.
    pub fn resets(&self) -> u64 {
        self.resets
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn constant_offset_with_jitter_maps_to_the_minimum_latency() {
        let mut m = TimeMapper::default();
        let offset = 5_000_000_000i64;
        // latencies in µs: the smallest (200 µs) appears at sample 3.
        let lat_us = [900, 1500, 700, 200, 1200, 800, 2500, 300, 600, 1000];
        let mut outs = Vec::new();
        for (k, l) in lat_us.iter().enumerate() {
            let dev = k as i64 * 4_000_000;
            outs.push(m.map(dev, MonoTime(dev + offset + l * 1000)) - MonoTime(dev));
        }
        // From the minimum on, the estimate is offset + 200 µs plus a creep of at most
        // drift_gain * 2.3 ms per step.
        for o in &outs[3..] {
            assert!((o - (offset + 200_000)).abs() < 20_000, "{o}");
        }
        assert_eq!(outs[0], offset + 900_000);
    }

    #[test]
    fn slow_device_clock_is_followed() {
        // Device runs 100 ppm slow: host - device grows 400 ns per 4 ms sample.
        let mut m = TimeMapper::new(0.05, 500_000_000);
        let mut err = 0;
        for k in 0..5000i64 {
            let dev = k * 4_000_000;
            let host = dev + dev / 10_000 + 1_000_000;
            err = m.map(dev, MonoTime(host)).0 - host;
        }
        assert!(err.abs() < 20_000, "residual {err} ns");
    }

    #[test]
    fn clock_restart_reseeds_and_stays_monotonic() {
        let mut m = TimeMapper::default();
        let a = m.map(60_000_000_000, MonoTime(61_000_000_000));
        // Re-plug: device time restarts at 0 a second later.
        let b = m.map(0, MonoTime(62_000_000_000));
        assert_eq!(m.resets(), 1);
        assert_eq!(b, MonoTime(62_000_000_000));
        assert!(b > a);
    }

    proptest! {
        #[test]
        fn output_never_goes_backwards(steps in proptest::collection::vec((0i64..10_000_000, 0i64..5_000_000), 1..200)) {
            let mut m = TimeMapper::default();
            let (mut dev, mut host) = (0i64, 1_000_000i64);
            let mut last = i64::MIN;
            for (dd, lat) in steps {
                dev += dd;
                host += dd;
                let t = m.map(dev, MonoTime(host + lat)).0;
                prop_assert!(t > last);
                last = t;
            }
        }
    }
}
