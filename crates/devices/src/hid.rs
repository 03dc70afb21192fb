//! Real USB I/O (feature `hid`): the PhidgetSpatial over hidapi's hidraw backend, and rusb
//! enumeration/hotplug details for `maploc devices`.
//!
//! hidraw keeps the kernel's usbhid bound (no driver detach); rusb is used only through its
//! own `Context` (its `GlobalContext` free functions panic where libusb cannot initialize)
//! and never claims an interface.

use std::fmt::Write as _;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hidapi::{HidApi, HidDevice};
use maploc_geom::MonoTime;
use rusb::UsbContext;

use crate::clock::host_now;
use crate::phidget::protocol::{
    parse_report_lengths, FirmwareVersion, Layout, PHIDGETS_VID, SPATIAL_PID,
};
use crate::phidget::transport::{HidDeviceInfo, HidTransport, ReadOutcome, TransportError};
use crate::usb::{DeviceKind, XTION_VID};

const FIX: &str = "install systemd/70-maploc-phidgetspatial.rules and join group plugdev \
                   (`maploc devices` prints the exact commands)";

/// The PhidgetSpatial through `/dev/hidrawN`.
pub struct HidrawTransport {
    serial: Option<String>,
    api: Option<HidApi>,
    dev: Option<HidDevice>,
    out_buf: Vec<u8>,
}

impl HidrawTransport {
    /// `serial`: open only that unit; the first 06c2:0033 otherwise.
    pub fn new(serial: Option<String>) -> Self {
        HidrawTransport {
            serial,
            api: None,
            dev: None,
            out_buf: Vec::with_capacity(64),
        }
    }
}

fn wanted(serial: &Option<String>) -> String {
    match serial {
        Some(s) => format!("PhidgetSpatial {PHIDGETS_VID:04x}:{SPATIAL_PID:04x} serial {s}"),
        None => format!("PhidgetSpatial {PHIDGETS_VID:04x}:{SPATIAL_PID:04x}"),
    }
}

impl HidTransport for HidrawTransport {
    fn open(&mut self) -> Result<HidDeviceInfo, TransportError> {
        self.dev = None;
        let api = match self.api.as_mut() {
            Some(api) => {
                api.refresh_devices()
                    .map_err(|e| TransportError::Io(format!("hidapi refresh: {e}")))?;
                api
            }
            None => self.api.insert(
                HidApi::new().map_err(|e| TransportError::Io(format!("hidapi init: {e}")))?,
            ),
        };
        let found = api
            .device_list()
            .filter(|d| d.vendor_id() == PHIDGETS_VID && d.product_id() == SPATIAL_PID)
            .find(|d| self.serial.is_none() || d.serial_number() == self.serial.as_deref())
            .map(|d| {
                (
                    d.path().to_owned(),
                    d.release_number(),
                    d.serial_number().map(str::to_string),
                )
            });
        let Some((path, release, serial)) = found else {
            return Err(TransportError::NotFound(format!(
                "no {} found by hidapi: plug it in; `maploc devices` shows whether it is visible and \
                 whether this user may open its /dev/hidraw node",
                wanted(&self.serial)
            )));
        };
        let path_text = path.to_string_lossy().into_owned();
        let dev = api.open_path(&path).map_err(|e| {
            let m = e.to_string();
            if m.contains("ermission") {
                TransportError::Permission(format!("cannot open {path_text}: {m}; {FIX}"))
            } else {
                TransportError::Io(format!("cannot open {path_text}: {m}"))
            }
        })?;
        let layout = FirmwareVersion::from_bcd_device(release).layout().ok();
        let mut desc = [0u8; 4096];
        let lengths = dev
            .get_report_descriptor(&mut desc)
            .map_err(|e| e.to_string())
            .and_then(|n| {
                parse_report_lengths(&desc[..n.min(desc.len())]).map_err(|e| e.to_string())
            });
        let (in_len, out_len) = match lengths {
            Ok(l) if l.has_report_id => {
                return Err(TransportError::Io(format!(
                    "{path_text}: the report descriptor numbers its reports (Report ID item); \
                     the documented protocol uses unnumbered reports, refusing to guess"
                )))
            }
            Ok(l) => (l.input, l.output),
            Err(e) => {
                // Sizes the layouts imply (phidgetspatial-usb.md UNVERIFIED #1).
                let fallback = match layout {
                    Some(Layout::Float32Le) => (57, 25),
                    _ => (40, 8),
                };
                tracing::warn!(
                    "{path_text}: cannot read the HID report descriptor ({e}); assuming IN {} / OUT {} bytes",
                    fallback.0,
                    fallback.1
                );
                fallback
            }
        };
        self.dev = Some(dev);
        Ok(HidDeviceInfo {
            release,
            serial,
            in_len,
            out_len,
            path: path_text,
        })
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<ReadOutcome, TransportError> {
        let dev = self
            .dev
            .as_ref()
            .ok_or_else(|| TransportError::Disconnected("not open".into()))?;
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        match dev.read_timeout(buf, ms) {
            Ok(0) => Ok(ReadOutcome::Timeout),
            Ok(len) => Ok(ReadOutcome::Report { len, t: host_now() }),
            Err(e) => {
                self.dev = None;
                Err(TransportError::Disconnected(format!("hidraw read: {e}")))
            }
        }
    }

    fn write(&mut self, report: &[u8]) -> Result<(), TransportError> {
        let dev = self
            .dev
            .as_ref()
            .ok_or_else(|| TransportError::Disconnected("not open".into()))?;
        // Unnumbered reports: hidapi wants a leading 0x00 report id.
        self.out_buf.clear();
        self.out_buf.push(0);
        self.out_buf.extend_from_slice(report);
        match dev.write(&self.out_buf) {
            Ok(n) if n >= self.out_buf.len() - 1 => Ok(()),
            Ok(n) => Err(TransportError::Io(format!(
                "short HID write: {n} of {} bytes",
                self.out_buf.len()
            ))),
            Err(e) => {
                self.dev = None;
                Err(TransportError::Disconnected(format!("hidraw write: {e}")))
            }
        }
    }

    fn close(&mut self) {
        self.dev = None;
    }

    fn now(&self) -> MonoTime {
        host_now()
    }
}

/// What libusb sees of one unit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LibusbUnit {
    pub kind: DeviceKind,
    pub vid: u16,
    pub pid: u16,
    pub bus: u8,
    pub address: u8,
    pub port_path: String,
    pub speed: String,
    pub device_version: String,
}

/// libusb's view: version, hotplug support and the matching units.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LibusbReport {
    pub version: String,
    pub hotplug: Result<(), String>,
    pub units: Vec<LibusbUnit>,
}

struct Collect(Arc<Mutex<Vec<String>>>);

impl<T: UsbContext> rusb::Hotplug<T> for Collect {
    fn device_arrived(&mut self, device: rusb::Device<T>) {
        push_event(&self.0, "arrived", &device);
    }
    fn device_left(&mut self, device: rusb::Device<T>) {
        push_event(&self.0, "left", &device);
    }
}

fn push_event<T: UsbContext>(log: &Mutex<Vec<String>>, what: &str, d: &rusb::Device<T>) {
    let ids = d
        .device_descriptor()
        .map(|x| format!("{:04x}:{:04x}", x.vendor_id(), x.product_id()))
        .unwrap_or_else(|_| "????:????".into());
    if let Ok(mut l) = log.lock() {
        l.push(format!(
            "{what}: {ids} at bus {:03} address {:03}",
            d.bus_number(),
            d.address()
        ));
    }
}

fn register(
    ctx: &rusb::Context,
    vid: u16,
    enumerate: bool,
    log: &Arc<Mutex<Vec<String>>>,
) -> rusb::Result<rusb::Registration<rusb::Context>> {
    let mut b = rusb::HotplugBuilder::new();
    b.vendor_id(vid).enumerate(enumerate);
    b.register(ctx, Box::new(Collect(log.clone())))
}

/// Enumerates through libusb. `Err` means libusb cannot run here (treated as "no USB").
pub fn libusb_report() -> Result<LibusbReport, String> {
    let v = rusb::version();
    let version = format!("{}.{}.{}", v.major(), v.minor(), v.micro());
    let ctx =
        rusb::Context::new().map_err(|e| format!("libusb {version} cannot initialize: {e}"))?;
    let log = Arc::new(Mutex::new(Vec::new()));
    let hotplug = register(&ctx, XTION_VID, false, &log)
        .map(drop)
        .map_err(|e| e.to_string());
    let devices = ctx
        .devices()
        .map_err(|e| format!("libusb device list: {e}"))?;
    let mut units = Vec::new();
    for d in devices.iter() {
        let Ok(desc) = d.device_descriptor() else {
            continue;
        };
        let Some(kind) = DeviceKind::classify(desc.vendor_id(), desc.product_id()) else {
            continue;
        };
        let ver = desc.device_version();
        units.push(LibusbUnit {
            kind,
            vid: desc.vendor_id(),
            pid: desc.product_id(),
            bus: d.bus_number(),
            address: d.address(),
            port_path: d
                .port_numbers()
                .map(|p| p.iter().map(u8::to_string).collect::<Vec<_>>().join("."))
                .unwrap_or_default(),
            speed: format!("{:?}", d.speed()),
            device_version: format!("{}.{}{}", ver.major(), ver.minor(), ver.sub_minor()),
        });
    }
    Ok(LibusbReport {
        version,
        hotplug,
        units,
    })
}

impl LibusbReport {
    pub fn render(&self) -> String {
        let mut s = String::new();
        let hp = match &self.hotplug {
            Ok(()) => "available".to_string(),
            Err(e) => format!("not available ({e})"),
        };
        let _ = writeln!(
            s,
            "libusb {}: hotplug {hp}; {} matching unit(s)",
            self.version,
            self.units.len()
        );
        for u in &self.units {
            let _ = writeln!(
                s,
                "  {} {:04x}:{:04x} bus {:03} address {:03} port {} speed {} bcdDevice {}",
                u.kind.label(),
                u.vid,
                u.pid,
                u.bus,
                u.address,
                u.port_path,
                u.speed,
                u.device_version
            );
        }
        s
    }
}

/// Prints arrivals and departures of Xtion / Phidget units (by vendor) for `dur`.
pub fn watch_hotplug(dur: Duration, mut on_event: impl FnMut(&str)) -> Result<(), String> {
    let ctx = rusb::Context::new().map_err(|e| format!("libusb cannot initialize: {e}"))?;
    let log = Arc::new(Mutex::new(Vec::new()));
    let _regs = [XTION_VID, PHIDGETS_VID]
        .iter()
        .map(|v| register(&ctx, *v, true, &log))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("libusb hotplug: {e}"))?;
    let end = Instant::now() + dur;
    while Instant::now() < end {
        ctx.handle_events(Some(Duration::from_millis(200)))
            .map_err(|e| format!("libusb events: {e}"))?;
        let events = log
            .lock()
            .map(|mut l| std::mem::take(&mut *l))
            .unwrap_or_default();
        for e in &events {
            on_event(e);
        }
    }
    Ok(())
}

/// hidapi's view (whether the hidraw backend sees the Phidget, and its path).
pub fn hidapi_paths() -> Result<Vec<String>, String> {
    let api = HidApi::new().map_err(|e| format!("hidapi init: {e}"))?;
    Ok(api
        .device_list()
        .filter(|d| d.vendor_id() == PHIDGETS_VID && d.product_id() == SPATIAL_PID)
        .map(|d| d.path().to_string_lossy().into_owned())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_phidget_here_is_a_clear_not_found() {
        let mut t = HidrawTransport::new(None);
        match t.open() {
            Err(TransportError::NotFound(m)) => {
                assert!(
                    m.contains("06c2:0033") && m.contains("maploc devices"),
                    "{m}"
                )
            }
            // A machine with the board plugged in (hardware tests) opens it instead.
            Ok(info) => assert!(info.in_len > 0),
            Err(e) => panic!("unexpected: {e}"),
        }
        let mut buf = [0u8; 8];
        if t.dev.is_none() {
            assert!(matches!(
                t.read(&mut buf, Duration::ZERO),
                Err(TransportError::Disconnected(_))
            ));
        }
    }

    #[test]
    fn libusb_runs_without_panicking_and_hotplug_registers() {
        // In a container without USB this is Ok with no units (or Err: "no USB here").
        match libusb_report() {
            Ok(r) => assert!(r.render().starts_with("libusb 1.")),
            Err(e) => assert!(e.contains("libusb"), "{e}"),
        }
    }
}
