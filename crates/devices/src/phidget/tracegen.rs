//! Builds traces from IMU samples: what a device with the given firmware would have sent
//! for that motion, including the open/configure handshake the driver is expected to send.
//! Used for the long traces in `tests/traces/` and for tests.

use maploc_geom::{ImuSample, MonoTime};

use super::convert::from_body;
use super::driver::PhidgetConfig;
use super::encode::{encode_float, encode_int16, hybrid_paths};
use super::protocol::{Command, FirmwareVersion, Layout};
use super::trace::{Trace, TraceEvent};
use super::transport::HidDeviceInfo;

/// One attach of a simulated device.
#[derive(Clone, Debug)]
pub struct SimDevice {
    pub info: HidDeviceInfo,
    /// The device counter at the first sample, ms.
    pub counter_start_ms: u32,
    /// USB + scheduling latency added to each report's host time.
    pub latency_ns: i64,
    /// The 1044_0 magnetometer updates every other sample; drop mag on odd samples.
    pub mag_every_other: bool,
}

/// Appends an attach at `attach_t`, the configuration writes the driver sends for `cfg`,
/// then one IN report per sample (host time = sample time + latency). Samples are body-frame
/// values; `cfg.mounting` maps them back to raw axes. Fails on unsupported firmware.
pub fn append_session(
    trace: &mut Trace,
    attach_t: MonoTime,
    dev: &SimDevice,
    cfg: &PhidgetConfig,
    samples: &[ImuSample],
) -> Result<(), String> {
    let fw = FirmwareVersion::from_bcd_device(dev.info.release);
    let layout = fw.layout().map_err(|e| e.to_string())?;
    let r = cfg.validate()?;
    trace.push(attach_t, TraceEvent::Attach(dev.info.clone()));
    if fw.supports_precision_mode() {
        let c = Command::SetPrecision(cfg.precision).encode(dev.info.out_len);
        trace.push(attach_t, TraceEvent::Out(c));
    }
    if cfg.zero_gyro {
        trace.push(
            attach_t,
            TraceEvent::Out(Command::ZeroGyro.encode(dev.info.out_len)),
        );
    }
    let Some(first) = samples.first() else {
        return Ok(());
    };
    for (k, s) in samples.iter().enumerate() {
        let mut raw = hybrid_paths(from_body(s, &r));
        if dev.mag_every_other && k % 2 == 1 {
            raw.mag_gauss = None;
        }
        let ms = ((s.t - first.t) as f64 * 1e-6).round() as i64;
        let counter = (i64::from(dev.counter_start_ms) + ms) as u32;
        let bytes = match layout {
            Layout::Int16Be => encode_int16(counter as u16, &[raw], dev.info.in_len),
            Layout::Float32Le => encode_float(counter, &raw, dev.info.in_len),
        };
        trace.push(s.t + dev.latency_ns, TraceEvent::In(bytes));
    }
    Ok(())
}
