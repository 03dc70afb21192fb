//! A recorded PhidgetSpatial HID trace as a live IMU. The real driver ([`PhidgetImu`]) reads
//! it through [`PacedTrace`], a transport that releases each report when the host clock
//! reaches its time (shifted onto the depth recording's clock, paced by the same [`Pacer`]),
//! so the IMU thread decodes, unwraps the device clock, counts losses and decimates exactly
//! as it does with the board.
//!
//! A trace carries its own host clock, not the depth recording's: [`plan_trace`] decodes it
//! once ahead (virtual time, nothing sleeps), which also rejects a garbled trace before
//! anything starts, and shifts it so that its first decoded sample falls on the recording's
//! first IMU sample.

use std::time::Duration;

use maploc_devices::phidget::{
    HidDeviceInfo, HidTransport, PhidgetConfig, PhidgetImu, PhidgetStats, ReadOutcome, Trace,
    TraceTransport, TransportError,
};
use maploc_devices::{ImuSource, Reopen, SourceError};
use maploc_geom::MonoTime;

use crate::paced::Pacer;

/// What decoding a trace ahead found.
#[derive(Clone, Debug)]
pub struct TracePlan {
    /// The driver settings the trace was recorded with ([`Trace::recorded_config`]).
    pub config: PhidgetConfig,
    /// Added to the trace's times to put them on the recording's clock.
    pub shift_ns: i64,
    /// The trace's first event on the recording's clock: the pacer must start no later, so
    /// the open/configure handshake (and a gyro-zeroing wait) replays in time too.
    pub first_event: MonoTime,
    /// Samples the driver yields, and their rate.
    pub samples: u64,
    pub rate_hz: f64,
    /// The driver's name for the device (serial, firmware) and its counters.
    pub device: String,
    pub stats: PhidgetStats,
}

/// Decodes `trace` through the driver configured as it was recorded (`base` for what the
/// handshake does not say), and aligns its first sample with `first_imu`. Errors name the
/// trace (and its line where one is at fault).
pub fn plan_trace(
    trace: &Trace,
    base: &PhidgetConfig,
    first_imu: MonoTime,
) -> Result<TracePlan, String> {
    let config = trace.recorded_config(base);
    let mut imu = PhidgetImu::open(TraceTransport::new(trace.clone()), config.clone())
        .map_err(|e| e.to_string())?;
    let (mut first, mut last, mut n) = (None, MonoTime::ZERO, 0u64);
    loop {
        match imu.next_sample(Duration::from_millis(100)) {
            Ok(s) => {
                first.get_or_insert(s.t);
                last = s.t;
                n += 1;
            }
            // The virtual clock moved on by the timeout: a gap in the trace.
            Err(SourceError::Timeout { .. }) => {}
            Err(SourceError::Ended { .. }) => break,
            Err(SourceError::Disconnected { .. }) => match imu.reopen() {
                Ok(()) => {}
                Err(_) if imu.transport().remaining() == 0 => break,
                Err(e) => return Err(e.to_string()),
            },
            Err(e) => return Err(e.to_string()),
        }
    }
    let first = first.ok_or_else(|| format!("{}: no IMU samples in the trace", trace.name))?;
    let span_s = (last - first) as f64 * 1e-9;
    let shift_ns = first_imu - first;
    Ok(TracePlan {
        config,
        shift_ns,
        first_event: trace.lines.first().map_or(first, |l| l.t) + shift_ns,
        samples: n,
        rate_hz: if n > 1 && span_s > 0.0 {
            (n - 1) as f64 / span_s
        } else {
            0.0
        },
        device: imu.name().to_owned(),
        stats: imu.stats(),
    })
}

/// What the inner trace gave that is not due yet.
enum Due {
    Report { len: usize, t: MonoTime },
    Error(TransportError, MonoTime),
}

/// A [`TraceTransport`] released in real time: each event is handed over when the host
/// clock reaches its (shifted) time, and stamped on the host clock as [`crate::PacedImu`]
/// stamps samples. Writes are still checked strictly against the trace.
pub struct PacedTrace {
    name: String,
    inner: TraceTransport,
    shift_ns: i64,
    pacer: Pacer,
    /// The report read ahead from the trace, until it is due.
    buf: Vec<u8>,
    due: Option<Due>,
    /// Recording time of the last event handed over.
    last: MonoTime,
}

/// Reads ahead in the trace without a time limit (its clock is virtual).
const AHEAD: Duration = Duration::from_secs(1 << 30);

impl PacedTrace {
    pub fn new(trace: Trace, shift_ns: i64, pacer: Pacer) -> Self {
        PacedTrace {
            name: trace.name.clone(),
            inner: TraceTransport::new(trace),
            shift_ns,
            pacer,
            buf: vec![0; 256],
            due: None,
            last: MonoTime(i64::MIN / 2),
        }
    }

    /// Sleeps until recording time `t` is released; false after `timeout`.
    fn wait(&self, t: MonoTime, timeout: Duration) -> bool {
        self.pacer.wait(t, timeout)
    }
}

impl HidTransport for PacedTrace {
    fn open(&mut self) -> Result<HidDeviceInfo, TransportError> {
        let info = self.inner.open().map_err(|e| match e {
            // No attach left: the recording is over, not a board to wait for.
            TransportError::NotFound(_) => TransportError::EndOfTrace(self.name.clone()),
            other => other,
        })?;
        let t = self.inner.now() + self.shift_ns;
        while !self.wait(t, Duration::from_millis(100)) {}
        self.last = t;
        Ok(info)
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<ReadOutcome, TransportError> {
        if self.due.is_none() {
            self.due = Some(match self.inner.read(&mut self.buf, AHEAD) {
                Ok(ReadOutcome::Report { len, t }) => Due::Report { len, t },
                Ok(ReadOutcome::Timeout) => return Ok(ReadOutcome::Timeout),
                Err(e) => Due::Error(e, self.inner.now()),
            });
        }
        let t = match &self.due {
            Some(Due::Report { t, .. } | Due::Error(_, t)) => *t + self.shift_ns,
            None => return Ok(ReadOutcome::Timeout),
        };
        if !self.wait(t, timeout) {
            return Ok(ReadOutcome::Timeout);
        }
        self.last = t;
        match self.due.take() {
            Some(Due::Report { len, .. }) => {
                let n = len.min(buf.len());
                buf[..n].copy_from_slice(&self.buf[..n]);
                Ok(ReadOutcome::Report {
                    len: n,
                    t: self.pacer.stamp(t),
                })
            }
            Some(Due::Error(e, _)) => Err(e),
            None => Ok(ReadOutcome::Timeout),
        }
    }

    fn write(&mut self, report: &[u8]) -> Result<(), TransportError> {
        self.inner.write(report)
    }

    fn close(&mut self) {
        self.due = None;
        self.inner.close();
    }

    /// Host time on the stamps' scale, never behind the last event handed over (the driver
    /// times its gyro-zeroing wait on this, through reports that may arrive in a burst).
    fn now(&self) -> MonoTime {
        self.pacer.stamp_now().max(self.pacer.stamp(self.last))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_devices::clock::host_now;

    /// Float-layout (1044_1) trace: attach, precision, then reports every 4 ms from 10 ms.
    fn trace(n: usize) -> Trace {
        use maploc_devices::phidget::tracegen::{append_session, SimDevice};
        use maploc_geom::ImuSample;
        use nalgebra::Vector3;
        let samples: Vec<ImuSample> = (0..n)
            .map(|k| ImuSample {
                t: MonoTime(10_000_000 + k as i64 * 4_000_000),
                accel: Vector3::new(0.1, 0.2, 9.8),
                gyro: Vector3::new(0.01, -0.02, k as f64 * 1e-3),
                mag: None,
            })
            .collect();
        let mut t = Trace {
            name: "t.trace".into(),
            lines: Vec::new(),
        };
        let dev = SimDevice {
            info: HidDeviceInfo {
                release: 0x0505,
                serial: Some("7".into()),
                in_len: 57,
                out_len: 25,
                path: "sim".into(),
            },
            counter_start_ms: 100,
            latency_ns: 1_000_000,
            mag_every_other: false,
        };
        let cfg = PhidgetConfig {
            zero_gyro: false,
            ..PhidgetConfig::default()
        };
        append_session(&mut t, MonoTime(10_000_000), &dev, &cfg, &samples).unwrap();
        t
    }

    #[test]
    fn the_plan_decodes_the_trace_and_aligns_its_first_sample() {
        let t = trace(50);
        let plan = plan_trace(&t, &PhidgetConfig::default(), MonoTime(5_000)).unwrap();
        assert!(!plan.config.zero_gyro, "as recorded, not the default");
        assert_eq!(plan.samples, 50);
        assert!((plan.rate_hz - 250.0).abs() < 1e-6, "{}", plan.rate_hz);
        // The first report arrives 1 ms after its sample; the mapper's stamp is that arrival.
        assert_eq!(plan.shift_ns, 5_000 - 11_000_000);
        assert_eq!(plan.first_event, MonoTime(10_000_000 + plan.shift_ns));
    }

    #[test]
    fn a_garbled_or_empty_trace_is_refused_naming_it() {
        let mut t = trace(3);
        // The driver sends the recorded precision command; a trace wanting another fails.
        if let Some(l) = t.lines.get_mut(1) {
            l.event = maploc_devices::phidget::TraceEvent::Out(vec![7; 25]);
            l.line = 2;
        }
        let e = plan_trace(&t, &PhidgetConfig::default(), MonoTime::ZERO).unwrap_err();
        assert!(e.contains("t.trace line 2"), "{e}");
        let mut empty = trace(0);
        empty.name = "e.trace".into();
        let e = plan_trace(&empty, &PhidgetConfig::default(), MonoTime::ZERO).unwrap_err();
        assert!(e.contains("e.trace: no IMU samples"), "{e}");
    }

    #[test]
    fn the_driver_on_a_paced_trace_yields_the_planned_samples_on_the_host_clock() {
        let t = trace(20);
        let plan = plan_trace(&t, &PhidgetConfig::default(), MonoTime(0)).unwrap();
        let pacer = Pacer::starting_in(Duration::ZERO, plan.first_event, 50.0);
        let transport = PacedTrace::new(t, plan.shift_ns, pacer);
        let mut imu = PhidgetImu::open(transport, plan.config).unwrap();
        let mut got = Vec::new();
        loop {
            match imu.next_sample(Duration::from_millis(50)) {
                Ok(s) => got.push(s),
                Err(SourceError::Timeout { .. }) => {}
                Err(SourceError::Ended { .. }) => break,
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(got.len(), 20);
        // Recording time 0 is the first sample; stamps keep the 4 ms spacing at any speed.
        for (k, s) in got.iter().enumerate() {
            assert_eq!(
                s.t,
                pacer.stamp(MonoTime(k as i64 * 4_000_000)),
                "sample {k}"
            );
        }
        assert!(host_now() >= pacer.release(MonoTime(19 * 4_000_000)));
        assert!((got[19].gyro.z - 0.019).abs() < 1e-6);
    }
}
