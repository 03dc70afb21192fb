//! The PhidgetSpatial driver over any [`HidTransport`]: open, configure, decode, unwrap the
//! device clock, count losses, decimate, and yield body-frame samples.

use std::time::Duration;

use maploc_geom::{ImuSample, MonoTime};
use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::convert::{to_body, ImuMounting};
use super::decode::{decode, DataReport, Report};
use super::protocol::{
    Command, FirmwareVersion, Layout, PrecisionMode, PHIDGETS_VID, SAMPLE_PERIOD_MS, SPATIAL_PID,
};
use super::transport::{HidDeviceInfo, HidTransport, ReadOutcome, TransportError};
use crate::clock::TimeMapper;
use crate::error::SourceError;
use crate::source::{ImuSource, Reopen};

const PERIOD_NS: i64 = SAMPLE_PERIOD_MS as i64 * 1_000_000;

/// The PhidgetSpatial settings (`[devices.phidget]` in the configuration).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PhidgetConfig {
    /// Open only the unit with this serial number; the first 06c2:0033 unit when absent.
    pub serial: Option<String>,
    /// Output interval, ms: a multiple of 4 from 4 to 1000. The board always streams at
    /// 250 Hz; longer intervals average the samples on the host (as libphidget does).
    pub data_interval_ms: u32,
    /// Sensor selection sent at every open (0x02): hybrid = analog, digital when saturated.
    pub precision: PrecisionMode,
    /// Zero the gyro in firmware (0x03) at every open; the board must be still.
    pub zero_gyro: bool,
    /// How long to wait (discarding data) after the gyro zeroing command.
    pub gyro_zero_wait_ms: u64,
    /// `imu.mounting`: raw device axes -> body frame.
    pub mounting: ImuMounting,
}

impl Default for PhidgetConfig {
    fn default() -> Self {
        PhidgetConfig {
            serial: None,
            data_interval_ms: 4,
            precision: PrecisionMode::Hybrid,
            zero_gyro: true,
            gyro_zero_wait_ms: 2000,
            mounting: ImuMounting::default(),
        }
    }
}

impl PhidgetConfig {
    /// Checks the values; the message names the key and the allowed values.
    pub fn validate(&self) -> Result<Rotation3<f64>, String> {
        let i = self.data_interval_ms;
        if !(4..=1000).contains(&i) || !i.is_multiple_of(SAMPLE_PERIOD_MS) {
            return Err(format!(
                "devices.phidget.data_interval_ms = {i}: must be a multiple of 4 from 4 to 1000 (the board samples every 4 ms)"
            ));
        }
        self.mounting.rotation().map_err(|e| e.to_string())
    }
}

/// Counters a daemon reports (all since construction).
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct PhidgetStats {
    pub reports: u64,
    pub samples: u64,
    /// Samples emitted after decimation.
    pub emitted: u64,
    /// Missing 4 ms samples seen as counter jumps while connected (= lost reports at N = 1).
    pub lost_samples: u64,
    /// Number of counter jumps (each may lose several samples).
    pub gaps: u64,
    /// Samples missed while the device was away, estimated from host time.
    pub outage_samples: u64,
    pub reconnects: u64,
    pub short_reports: u64,
    pub bad_reports: u64,
    pub empty_reports: u64,
    pub gpp_replies: u64,
    pub gpp_failures: u64,
    pub discarded_while_zeroing: u64,
    /// The device counter jumped in a way only a restart explains.
    pub clock_restarts: u64,
}

/// What the driver knows about the open unit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Session {
    pub info: HidDeviceInfo,
    pub firmware: FirmwareVersion,
    pub layout: Layout,
}

/// Unwraps the device's millisecond counter (16 bits on 1044_0, 32 on 1044_1).
#[derive(Clone, Debug, Default)]
pub(crate) struct CounterUnwrap {
    last: Option<(u32, MonoTime)>,
    total_ms: i64,
}

#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub(crate) struct CounterStep {
    pub total_ms: i64,
    pub lost: u64,
    pub restarted: bool,
}

impl CounterUnwrap {
    /// A report with `n` samples and counter `raw` (of `bits` bits) arrived at `host`.
    /// Host time disambiguates whole counter wraps (a gap over 65.5 s on 16 bits).
    pub fn step(&mut self, raw: u32, bits: u32, n: usize, host: MonoTime) -> CounterStep {
        let Some((prev, prev_host)) = self.last else {
            self.last = Some((raw, host));
            self.total_ms = i64::from(raw);
            return CounterStep {
                total_ms: self.total_ms,
                lost: 0,
                restarted: false,
            };
        };
        self.last = Some((raw, host));
        let modulus = 1i64 << bits.min(32);
        let mut d = (i64::from(raw) - i64::from(prev)).rem_euclid(modulus);
        let host_ms = (host - prev_host) as f64 * 1e-6;
        if bits <= 16 {
            let wraps = ((host_ms - d as f64) / modulus as f64).round().max(0.0);
            d += wraps as i64 * modulus;
        }
        if d as f64 > host_ms + 1000.0 {
            // The device claims far more time than passed: its clock restarted.
            self.total_ms += host_ms.round() as i64;
            return CounterStep {
                total_ms: self.total_ms,
                lost: 0,
                restarted: true,
            };
        }
        self.total_ms += d;
        let slots = (d as f64 / f64::from(SAMPLE_PERIOD_MS)).round() as i64;
        CounterStep {
            total_ms: self.total_ms,
            lost: (slots - n as i64).max(0) as u64,
            restarted: false,
        }
    }
}

/// Averages `k` consecutive samples (host-side data interval). `k = 1` passes through.
#[derive(Clone, Debug)]
pub(crate) struct Decimator {
    k: u32,
    n: u32,
    accel: Vector3<f64>,
    gyro: Vector3<f64>,
    mag: Vector3<f64>,
    mag_n: u32,
}

impl Decimator {
    pub fn new(k: u32) -> Self {
        Decimator {
            k: k.max(1),
            n: 0,
            accel: Vector3::zeros(),
            gyro: Vector3::zeros(),
            mag: Vector3::zeros(),
            mag_n: 0,
        }
    }

    pub fn reset(&mut self) {
        *self = Decimator::new(self.k);
    }

    /// The averaged sample, stamped at the last input, once `k` samples are in.
    pub fn push(&mut self, s: &ImuSample) -> Option<ImuSample> {
        if self.k == 1 {
            return Some(*s);
        }
        self.accel += s.accel;
        self.gyro += s.gyro;
        if let Some(m) = s.mag {
            self.mag += m;
            self.mag_n += 1;
        }
        self.n += 1;
        if self.n < self.k {
            return None;
        }
        let k = f64::from(self.k);
        let out = ImuSample {
            t: s.t,
            accel: self.accel / k,
            gyro: self.gyro / k,
            mag: (self.mag_n > 0).then(|| self.mag / f64::from(self.mag_n)),
        };
        self.reset();
        Some(out)
    }
}

/// The PhidgetSpatial as an [`ImuSource`].
pub struct PhidgetImu<T: HidTransport> {
    transport: T,
    cfg: PhidgetConfig,
    r_body_raw: Rotation3<f64>,
    name: String,
    session: Option<Session>,
    buf: Vec<u8>,
    counter: CounterUnwrap,
    mapper: TimeMapper,
    decim: Decimator,
    pending: [Option<ImuSample>; 2],
    last_report_host: Option<MonoTime>,
    outage_from: Option<MonoTime>,
    stats: PhidgetStats,
}

fn device_label(serial: Option<&str>) -> String {
    match serial {
        Some(s) => format!("PhidgetSpatial {PHIDGETS_VID:04x}:{SPATIAL_PID:04x} serial {s}"),
        None => format!("PhidgetSpatial {PHIDGETS_VID:04x}:{SPATIAL_PID:04x}"),
    }
}

fn map_transport(name: &str, e: TransportError) -> SourceError {
    match e {
        TransportError::NotFound(m) | TransportError::Disconnected(m) => {
            SourceError::Disconnected {
                device: name.to_string(),
                detail: m,
            }
        }
        TransportError::EndOfTrace(_) => SourceError::Ended {
            device: name.to_string(),
        },
        other => SourceError::device(name, other.to_string()),
    }
}

impl<T: HidTransport> PhidgetImu<T> {
    /// Whether later opens (re-plugs) zero the gyro in firmware. A daemon turns it off after
    /// the first open: the rig may be flying at a re-plug, and zeroing a moving gyro would
    /// write its rate into the bias (and its still wait would lose 2 s of samples).
    pub fn set_zero_gyro(&mut self, on: bool) {
        self.cfg.zero_gyro = on;
    }

    /// Validates `cfg`, opens the device and sends the configuration.
    pub fn open(transport: T, cfg: PhidgetConfig) -> Result<Self, SourceError> {
        let mut imu = PhidgetImu::closed(transport, cfg)?;
        imu.connect()?;
        Ok(imu)
    }

    /// Validates `cfg` but does not open: the first read reports `Disconnected`, so a
    /// [`crate::reconnect::Reconnecting`] wrapper opens it once the board is plugged in
    /// (a daemon started before its devices).
    pub fn closed(transport: T, cfg: PhidgetConfig) -> Result<Self, SourceError> {
        let name = device_label(cfg.serial.as_deref());
        let r_body_raw = cfg.validate().map_err(|m| SourceError::device(&name, m))?;
        Ok(PhidgetImu {
            transport,
            decim: Decimator::new(cfg.data_interval_ms / SAMPLE_PERIOD_MS),
            cfg,
            r_body_raw,
            name,
            session: None,
            buf: vec![0; 64],
            counter: CounterUnwrap::default(),
            mapper: TimeMapper::default(),
            pending: [None, None],
            last_report_host: None,
            outage_from: None,
            stats: PhidgetStats::default(),
        })
    }

    pub fn stats(&self) -> PhidgetStats {
        self.stats
    }

    pub fn session(&self) -> Option<&Session> {
        self.session.as_ref()
    }

    pub fn transport(&self) -> &T {
        &self.transport
    }

    fn connect(&mut self) -> Result<(), SourceError> {
        let info = self
            .transport
            .open()
            .map_err(|e| map_transport(&self.name, e))?;
        self.name = format!(
            "{} (firmware {})",
            device_label(info.serial.as_deref()),
            FirmwareVersion::from_bcd_device(info.release)
        );
        let firmware = FirmwareVersion::from_bcd_device(info.release);
        let layout = firmware
            .layout()
            .map_err(|e| SourceError::device(&self.name, e.to_string()))?;
        if info.in_len < layout.min_report_len() {
            return Err(SourceError::device(
                &self.name,
                format!(
                    "IN report length {} is shorter than the {} bytes one {layout:?} sample needs",
                    info.in_len,
                    layout.min_report_len()
                ),
            ));
        }
        if self.buf.len() < info.in_len {
            self.buf.resize(info.in_len, 0);
        }
        let out_len = info.out_len;
        self.session = Some(Session {
            info,
            firmware,
            layout,
        });
        // Device state does not survive a re-plug (its clock restarts at 0): start afresh.
        self.counter = CounterUnwrap::default();
        self.mapper.reseed();
        self.decim.reset();
        self.pending = [None, None];
        if firmware.supports_precision_mode() {
            self.send(Command::SetPrecision(self.cfg.precision), out_len)?;
        } else {
            tracing::info!(
                "{}: a 1042 has no precision-mode command; not sent",
                self.name
            );
        }
        if self.cfg.zero_gyro {
            self.send(Command::ZeroGyro, out_len)?;
            self.still_wait(Duration::from_millis(self.cfg.gyro_zero_wait_ms))?;
        }
        tracing::info!("{}: open, {layout:?} reports", self.name);
        Ok(())
    }

    fn send(&mut self, c: Command, out_len: usize) -> Result<(), SourceError> {
        let report = c.encode(out_len);
        self.transport.write(&report).map_err(|e| {
            self.session = None;
            map_transport(&self.name, e)
        })
    }

    /// The firmware zeroes the gyro after 0x03 returns; keep reading (and discarding) for
    /// `wait` on the transport's clock so nothing queues up and no zeroing data leaks out.
    fn still_wait(&mut self, wait: Duration) -> Result<(), SourceError> {
        let until = self.transport.now() + wait.as_nanos() as i64;
        let max_reads = wait.as_millis() as u64 * 2 + 16;
        for _ in 0..max_reads {
            let now = self.transport.now();
            if now >= until {
                break;
            }
            let left = Duration::from_nanos((until - now) as u64).min(Duration::from_millis(100));
            match self.transport.read(&mut self.buf, left) {
                Ok(ReadOutcome::Report { .. }) => self.stats.discarded_while_zeroing += 1,
                Ok(ReadOutcome::Timeout) => {}
                Err(e) => {
                    self.session = None;
                    return Err(map_transport(&self.name, e));
                }
            }
        }
        Ok(())
    }

    fn pop_pending(&mut self) -> Option<ImuSample> {
        let s = self.pending[0].take();
        self.pending.swap(0, 1);
        s
    }

    fn push_pending(&mut self, s: ImuSample) {
        if self.pending[0].is_none() {
            self.pending[0] = Some(s);
        } else {
            self.pending[1] = Some(s);
        }
    }

    fn process(&mut self, len: usize, t: MonoTime) {
        let Some(session) = &self.session else { return };
        let layout = session.layout;
        if len < session.info.in_len {
            // libphidget discards short reads too (bus bandwidth shared by too many devices).
            self.stats.short_reports += 1;
            return;
        }
        self.stats.reports += 1;
        match decode(layout, &self.buf[..len]) {
            Ok(Report::Data(r)) => self.on_data(&r, t),
            Ok(Report::Gpp(g)) => {
                self.stats.gpp_replies += 1;
                if g.failed {
                    self.stats.gpp_failures += 1;
                    tracing::warn!(
                        "{}: device reports GPP packet type {} failed",
                        self.name,
                        g.packet_type
                    );
                }
            }
            Ok(Report::Empty) => self.stats.empty_reports += 1,
            Err(e) => {
                self.stats.bad_reports += 1;
                tracing::warn!("{}: IN report dropped: {e}", self.name);
            }
        }
    }

    fn on_data(&mut self, r: &DataReport, t: MonoTime) {
        let n = r.samples().len();
        let step = self.counter.step(r.counter_ms, r.counter_bits, n, t);
        if step.restarted {
            self.stats.clock_restarts += 1;
            self.mapper.reseed();
        }
        if step.lost > 0 {
            self.stats.lost_samples += step.lost;
            self.stats.gaps += 1;
        }
        if let Some(from) = self.outage_from.take() {
            let slots = ((t - from) as f64 / PERIOD_NS as f64).round() as i64;
            self.stats.outage_samples += (slots - n as i64).max(0) as u64;
        }
        self.last_report_host = Some(t);
        // The counter belongs to the latest sample; earlier ones are one period apart.
        let t_latest = self.mapper.map(step.total_ms * 1_000_000, t);
        for (i, raw) in r.samples().iter().enumerate() {
            let ti = t_latest + -((n - 1 - i) as i64 * PERIOD_NS);
            let s = to_body(raw, &self.r_body_raw, ti);
            self.stats.samples += 1;
            if let Some(out) = self.decim.push(&s) {
                self.stats.emitted += 1;
                self.push_pending(out);
            }
        }
    }
}

impl<T: HidTransport> ImuSource for PhidgetImu<T> {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_sample(&mut self, timeout: Duration) -> Result<ImuSample, SourceError> {
        loop {
            if let Some(s) = self.pop_pending() {
                return Ok(s);
            }
            if self.session.is_none() {
                return Err(SourceError::Disconnected {
                    device: self.name.clone(),
                    detail: "not open (waiting for a re-plug)".into(),
                });
            }
            match self.transport.read(&mut self.buf, timeout) {
                Ok(ReadOutcome::Report { len, t }) => self.process(len, t),
                Ok(ReadOutcome::Timeout) => {
                    return Err(SourceError::Timeout {
                        device: self.name.clone(),
                        timeout,
                    })
                }
                Err(e) => {
                    self.session = None;
                    self.outage_from = self.last_report_host;
                    return Err(map_transport(&self.name, e));
                }
            }
        }
    }
}

impl<T: HidTransport> Reopen for PhidgetImu<T> {
    /// Re-opens after a re-plug and re-sends the whole configuration.
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.transport.close();
        if self.outage_from.is_none() {
            self.outage_from = self.last_report_host;
        }
        self.connect()?;
        self.stats.reconnects += 1;
        Ok(())
    }
}
