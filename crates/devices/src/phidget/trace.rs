//! Raw HID traffic traces: a text format, one event per line, and a transport that replays
//! it (strictly checking what the driver writes), plus a recorder around any transport.
//!
//! ```text
//! # comment (and blank lines) ignored
//! <t_ns> attach release=0x0402 serial=301234 in=40 out=8
//! <t_ns> out <hex>          the driver wrote this OUT report (payload, no report id)
//! <t_ns> in <hex>           the device sent this IN report
//! <t_ns> detach             the device was unplugged
//! ```
//! `t_ns` is the host monotonic clock in nanoseconds, non-decreasing. `hex` is lowercase or
//! uppercase pairs with no separators. `serial=-` means no serial string. An `attach` starts
//! a session (the driver opens and configures); a later `attach` without `detach` is a
//! re-plug the driver did not see.

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use maploc_geom::MonoTime;

use super::driver::PhidgetConfig;
use super::protocol::{Command, PrecisionMode};
use super::transport::{HidDeviceInfo, HidTransport, ReadOutcome, TransportError};

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum TraceEvent {
    Attach(HidDeviceInfo),
    Out(Vec<u8>),
    In(Vec<u8>),
    Detach,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TraceLine {
    pub t: MonoTime,
    pub event: TraceEvent,
    /// 1-based line in the source text (0 for traces built in code).
    pub line: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Trace {
    /// Names the trace in messages (file path or test name).
    pub name: String,
    pub lines: Vec<TraceLine>,
}

/// Names the file and, for a parse error, the line (0 = the file as a whole).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{name}{}: {message}", if *line > 0 { format!(" line {line}") } else { String::new() })]
pub struct TraceError {
    pub name: String,
    pub line: usize,
    pub message: String,
}

fn parse_hex(s: &str) -> Result<Vec<u8>, String> {
    if !s.len().is_multiple_of(2) {
        return Err(format!("odd number of hex digits ({})", s.len()));
    }
    (0..s.len())
        .step_by(2)
        .map(|i| {
            s.get(i..i + 2)
                .and_then(|p| u8::from_str_radix(p, 16).ok())
                .ok_or_else(|| format!("bad hex at character {}", i + 1))
        })
        .collect()
}

pub fn to_hex(b: &[u8]) -> String {
    let mut s = String::with_capacity(2 * b.len());
    for x in b {
        let _ = write!(s, "{x:02x}");
    }
    s
}

fn parse_attach(fields: &[&str], name: &str) -> Result<HidDeviceInfo, String> {
    let mut info = HidDeviceInfo {
        release: 0,
        serial: None,
        in_len: 0,
        out_len: 0,
        path: name.to_string(),
    };
    let (mut rel, mut inl, mut outl) = (false, false, false);
    for f in fields {
        let (k, v) = f
            .split_once('=')
            .ok_or_else(|| format!("attach field '{f}' is not key=value"))?;
        let num = |v: &str| {
            v.parse::<usize>()
                .map_err(|_| format!("{k}={v} is not a number"))
        };
        match k {
            "release" => {
                let h = v.strip_prefix("0x").unwrap_or(v);
                info.release = u16::from_str_radix(h, 16)
                    .map_err(|_| format!("release={v} is not a 16-bit hex bcdDevice"))?;
                rel = true;
            }
            "serial" => info.serial = (v != "-").then(|| v.to_string()),
            "in" => {
                info.in_len = num(v)?;
                inl = true;
            }
            "out" => {
                info.out_len = num(v)?;
                outl = true;
            }
            _ => {
                return Err(format!(
                    "unknown attach field '{k}' (release, serial, in, out)"
                ))
            }
        }
    }
    if !(rel && inl && outl) {
        return Err("attach needs release=, in= and out=".into());
    }
    Ok(info)
}

impl Trace {
    pub fn parse(text: &str, name: &str) -> Result<Trace, TraceError> {
        let mut lines = Vec::new();
        let mut last_t = i64::MIN;
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let err = |message: String| TraceError {
                name: name.to_string(),
                line,
                message,
            };
            let l = raw.trim();
            if l.is_empty() || l.starts_with('#') {
                continue;
            }
            let fields: Vec<&str> = l.split_whitespace().collect();
            let t: i64 = fields[0]
                .parse()
                .map_err(|_| err(format!("'{}' is not a time in ns", fields[0])))?;
            if t < last_t {
                return Err(err(format!("time {t} goes backwards (previous {last_t})")));
            }
            last_t = t;
            let kind = fields.get(1).copied().unwrap_or("");
            let hex = || -> Result<Vec<u8>, TraceError> {
                match fields.get(2..) {
                    Some([h]) => parse_hex(h).map_err(err),
                    _ => Err(err(format!("'{kind}' needs exactly one hex field"))),
                }
            };
            let event = match kind {
                "in" => TraceEvent::In(hex()?),
                "out" => TraceEvent::Out(hex()?),
                "detach" => TraceEvent::Detach,
                "attach" => TraceEvent::Attach(parse_attach(&fields[2..], name).map_err(err)?),
                other => {
                    return Err(err(format!(
                        "unknown event '{other}' (expected attach, in, out or detach)"
                    )))
                }
            };
            lines.push(TraceLine {
                t: MonoTime(t),
                event,
                line,
            });
        }
        Ok(Trace {
            name: name.to_string(),
            lines,
        })
    }

    pub fn load(path: &Path) -> Result<Trace, TraceError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| TraceError {
            name: name.clone(),
            line: 0,
            message: format!("cannot read: {e}"),
        })?;
        Trace::parse(&text, &name)
    }

    /// `base` as the driver that recorded this trace was configured: the precision mode and
    /// gyro zeroing are read from the OUT reports of its first session (replay checks every
    /// write strictly, so replaying with other settings could only fail). The rest (interval,
    /// mounting) leaves no trace in the handshake and stays as given.
    pub fn recorded_config(&self, base: &PhidgetConfig) -> PhidgetConfig {
        let mut cfg = base.clone();
        let mut session = self
            .lines
            .iter()
            .skip_while(|l| !matches!(l.event, TraceEvent::Attach(_)));
        let Some(TraceEvent::Attach(info)) = session.next().map(|l| &l.event) else {
            return cfg;
        };
        let outs: Vec<&Vec<u8>> = session
            .take_while(|l| matches!(l.event, TraceEvent::Out(_)))
            .filter_map(|l| match &l.event {
                TraceEvent::Out(b) => Some(b),
                _ => None,
            })
            .collect();
        let sent = |c: Command| outs.contains(&&c.encode(info.out_len));
        cfg.zero_gyro = sent(Command::ZeroGyro);
        if let Some(p) = [
            PrecisionMode::Hybrid,
            PrecisionMode::High,
            PrecisionMode::Low,
        ]
        .into_iter()
        .find(|p| sent(Command::SetPrecision(*p)))
        {
            cfg.precision = p;
        }
        cfg
    }

    pub fn push(&mut self, t: MonoTime, event: TraceEvent) {
        self.lines.push(TraceLine { t, event, line: 0 });
    }

    /// The text form (without comments); `parse(to_text())` gives the same events.
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        for l in &self.lines {
            let _ = match &l.event {
                TraceEvent::Attach(i) => writeln!(
                    s,
                    "{} attach release=0x{:04x} serial={} in={} out={}",
                    l.t.0,
                    i.release,
                    i.serial.as_deref().unwrap_or("-"),
                    i.in_len,
                    i.out_len
                ),
                TraceEvent::In(b) => writeln!(s, "{} in {}", l.t.0, to_hex(b)),
                TraceEvent::Out(b) => writeln!(s, "{} out {}", l.t.0, to_hex(b)),
                TraceEvent::Detach => writeln!(s, "{} detach", l.t.0),
            };
        }
        s
    }
}

/// Replays a [`Trace`] as a device. Time is virtual: a read delivers the next `in` if it is
/// due within the timeout, otherwise reports a timeout and advances the clock by it. Writes
/// must match the trace's next `out` exactly, so a trace doubles as a scripted mock of the
/// open/configure handshake.
#[derive(Debug)]
pub struct TraceTransport {
    trace: Trace,
    next: usize,
    now: MonoTime,
    attached: bool,
}

impl TraceTransport {
    pub fn new(trace: Trace) -> Self {
        TraceTransport {
            trace,
            next: 0,
            now: MonoTime::ZERO,
            attached: false,
        }
    }

    fn script_err(&self, idx: usize, message: String) -> TransportError {
        let line = self.trace.lines.get(idx).map_or(0, |l| l.line);
        TransportError::Script {
            name: self.trace.name.clone(),
            line: if line == 0 { idx + 1 } else { line },
            message,
        }
    }

    /// Events not yet consumed.
    pub fn remaining(&self) -> usize {
        self.trace.lines.len() - self.next
    }
}

impl HidTransport for TraceTransport {
    fn open(&mut self) -> Result<HidDeviceInfo, TransportError> {
        // Skip to the next attach (anything before it happened while we were not listening).
        while let Some(l) = self.trace.lines.get(self.next) {
            self.next += 1;
            self.now = self.now.max(l.t);
            if let TraceEvent::Attach(info) = &l.event {
                self.attached = true;
                return Ok(info.clone());
            }
        }
        Err(TransportError::NotFound(format!(
            "no PhidgetSpatial {:04x}:{:04x} attaches in the rest of trace {}",
            super::protocol::PHIDGETS_VID,
            super::protocol::SPATIAL_PID,
            self.trace.name
        )))
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<ReadOutcome, TransportError> {
        if !self.attached {
            return Err(TransportError::Disconnected(format!(
                "{}: read while detached",
                self.trace.name
            )));
        }
        let Some(l) = self.trace.lines.get(self.next) else {
            return Err(TransportError::EndOfTrace(self.trace.name.clone()));
        };
        let deadline = self.now + timeout.as_nanos() as i64;
        if l.t > deadline {
            self.now = deadline;
            return Ok(ReadOutcome::Timeout);
        }
        match &l.event {
            TraceEvent::In(b) => {
                let n = b.len().min(buf.len());
                buf[..n].copy_from_slice(&b[..n]);
                self.now = self.now.max(l.t);
                self.next += 1;
                Ok(ReadOutcome::Report { len: n, t: l.t })
            }
            TraceEvent::Out(b) => Err(self.script_err(
                self.next,
                format!(
                    "the trace expects the driver to write {} before reading on",
                    to_hex(b)
                ),
            )),
            TraceEvent::Detach | TraceEvent::Attach(_) => {
                // An attach while attached: the unplug went unseen; report it the same way.
                if matches!(l.event, TraceEvent::Detach) {
                    self.next += 1;
                }
                self.now = self.now.max(l.t);
                self.attached = false;
                Err(TransportError::Disconnected(format!(
                    "{}: device detached at t = {} ns",
                    self.trace.name, l.t.0
                )))
            }
        }
    }

    fn write(&mut self, report: &[u8]) -> Result<(), TransportError> {
        if !self.attached {
            return Err(TransportError::Disconnected(format!(
                "{}: write while detached",
                self.trace.name
            )));
        }
        match self.trace.lines.get(self.next) {
            Some(TraceLine {
                event: TraceEvent::Out(b),
                t,
                ..
            }) if b == report => {
                self.now = self.now.max(*t);
                self.next += 1;
                Ok(())
            }
            Some(l) => {
                let expected = match &l.event {
                    TraceEvent::Out(b) => format!("out {}", to_hex(b)),
                    TraceEvent::In(_) => "an IN report".into(),
                    TraceEvent::Attach(_) => "an attach".into(),
                    TraceEvent::Detach => "a detach".into(),
                };
                Err(self.script_err(
                    self.next,
                    format!(
                        "driver wrote {} but the trace has {expected}",
                        to_hex(report)
                    ),
                ))
            }
            None => Err(TransportError::EndOfTrace(self.trace.name.clone())),
        }
    }

    fn close(&mut self) {
        self.attached = false;
    }

    fn now(&self) -> MonoTime {
        self.now
    }
}

/// Records the traffic of another transport into a [`Trace`] (how real-device traces are made).
#[derive(Debug)]
pub struct RecordingTransport<T> {
    pub inner: T,
    pub trace: Trace,
}

impl<T: HidTransport> RecordingTransport<T> {
    pub fn new(inner: T, name: &str) -> Self {
        RecordingTransport {
            inner,
            trace: Trace {
                name: name.to_string(),
                lines: Vec::new(),
            },
        }
    }

    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        std::fs::write(path, self.trace.to_text())
    }
}

impl<T: HidTransport> HidTransport for RecordingTransport<T> {
    fn open(&mut self) -> Result<HidDeviceInfo, TransportError> {
        let info = self.inner.open()?;
        let t = self.inner.now();
        self.trace.push(t, TraceEvent::Attach(info.clone()));
        Ok(info)
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<ReadOutcome, TransportError> {
        let r = self.inner.read(buf, timeout);
        match &r {
            Ok(ReadOutcome::Report { len, t }) => {
                self.trace.push(*t, TraceEvent::In(buf[..*len].to_vec()))
            }
            Err(TransportError::Disconnected(_)) => {
                let t = self.inner.now();
                self.trace.push(t, TraceEvent::Detach);
            }
            _ => {}
        }
        r
    }

    fn write(&mut self, report: &[u8]) -> Result<(), TransportError> {
        self.inner.write(report)?;
        let t = self.inner.now();
        self.trace.push(t, TraceEvent::Out(report.to_vec()));
        Ok(())
    }

    fn close(&mut self) {
        self.inner.close();
    }

    fn now(&self) -> MonoTime {
        self.inner.now()
    }
}

/// One event of the traffic, borrowed: what [`TeeTransport`] hands on.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum TraceEventRef<'a> {
    Attach(&'a HidDeviceInfo),
    Out(&'a [u8]),
    In(&'a [u8]),
    Detach,
}

impl TraceEventRef<'_> {
    /// Appends the event's trace line (`<t_ns> ...`, newline included), the format
    /// [`Trace::parse`] reads.
    pub fn write_line(&self, t: MonoTime, out: &mut String) {
        let _ = match self {
            TraceEventRef::Attach(i) => writeln!(
                out,
                "{} attach release=0x{:04x} serial={} in={} out={}",
                t.0,
                i.release,
                i.serial.as_deref().unwrap_or("-"),
                i.in_len,
                i.out_len
            ),
            TraceEventRef::In(b) | TraceEventRef::Out(b) => {
                let kind = if matches!(self, TraceEventRef::In(_)) {
                    "in"
                } else {
                    "out"
                };
                let _ = write!(out, "{} {kind} ", t.0);
                for x in b.iter() {
                    let _ = write!(out, "{x:02x}");
                }
                writeln!(out)
            }
            TraceEventRef::Detach => writeln!(out, "{} detach", t.0),
        };
    }
}

/// Hands the traffic of another transport to `sink` as it happens, without keeping it (a
/// recorder streams it to a file; [`RecordingTransport`] keeps it in memory). Nothing is
/// allocated per report.
pub struct TeeTransport<T, F> {
    pub inner: T,
    sink: F,
}

impl<T: HidTransport, F: FnMut(MonoTime, TraceEventRef<'_>) + Send> TeeTransport<T, F> {
    pub fn new(inner: T, sink: F) -> Self {
        TeeTransport { inner, sink }
    }
}

impl<T: HidTransport, F: FnMut(MonoTime, TraceEventRef<'_>) + Send> HidTransport
    for TeeTransport<T, F>
{
    fn open(&mut self) -> Result<HidDeviceInfo, TransportError> {
        let info = self.inner.open()?;
        (self.sink)(self.inner.now(), TraceEventRef::Attach(&info));
        Ok(info)
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<ReadOutcome, TransportError> {
        let r = self.inner.read(buf, timeout);
        match &r {
            Ok(ReadOutcome::Report { len, t }) => (self.sink)(*t, TraceEventRef::In(&buf[..*len])),
            Err(TransportError::Disconnected(_)) => {
                (self.sink)(self.inner.now(), TraceEventRef::Detach)
            }
            _ => {}
        }
        r
    }

    fn write(&mut self, report: &[u8]) -> Result<(), TransportError> {
        self.inner.write(report)?;
        (self.sink)(self.inner.now(), TraceEventRef::Out(report));
        Ok(())
    }

    fn close(&mut self) {
        self.inner.close();
    }

    fn now(&self) -> MonoTime {
        self.inner.now()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# a handshake\n\
        1000 attach release=0x0402 serial=301234 in=40 out=8\n\
        2000 out 0200000000000000\n\
        \n\
        6000000 in 0100ABCD\n\
        9000000 detach\n";

    #[test]
    fn parse_and_print_round_trip() {
        let t = Trace::parse(TEXT, "hs").unwrap();
        assert_eq!(t.lines.len(), 4);
        assert_eq!(t.lines[2].line, 5);
        assert_eq!(t.lines[2].event, TraceEvent::In(vec![1, 0, 0xab, 0xcd]));
        let again = Trace::parse(&t.to_text(), "hs").unwrap();
        let ev = |t: &Trace| {
            t.lines
                .iter()
                .map(|l| (l.t, l.event.clone()))
                .collect::<Vec<_>>()
        };
        assert_eq!(ev(&t), ev(&again));
    }

    #[test]
    fn parse_errors_name_the_line() {
        let cases = [
            ("5 in 0g", "line 1", "bad hex"),
            ("5 in 012", "line 1", "odd number"),
            ("x in 00", "line 1", "not a time"),
            ("# c\n9 in 00\n5 in 00", "line 3", "backwards"),
            ("5 wiggle", "line 1", "unknown event"),
            ("5 attach release=0x0402 in=40", "line 1", "needs release"),
            ("5 attach colour=red", "line 1", "unknown attach field"),
            ("5 in", "line 1", "exactly one hex"),
        ];
        for (text, line, what) in cases {
            let e = Trace::parse(text, "t.trace").unwrap_err().to_string();
            assert!(
                e.contains("t.trace") && e.contains(line) && e.contains(what),
                "{e}"
            );
        }
    }

    #[test]
    fn replay_checks_writes_and_times_out_on_gaps() {
        let mut tr = TraceTransport::new(Trace::parse(TEXT, "hs").unwrap());
        let info = tr.open().unwrap();
        assert_eq!((info.release, info.in_len, info.out_len), (0x0402, 40, 8));
        let mut buf = [0u8; 40];
        // Reading before the expected write is a script error naming line 3.
        let e = tr.read(&mut buf, Duration::from_millis(1)).unwrap_err();
        assert!(e.to_string().contains("line 3") && e.to_string().contains("0200000000000000"));
        let e = tr.write(&[3, 0, 0, 0, 0, 0, 0, 0]).unwrap_err().to_string();
        assert!(e.contains("driver wrote 0300000000000000"), "{e}");
        tr.write(&[2, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        // The IN report is due 6 ms in: a 1 ms wait times out and advances the clock.
        assert_eq!(
            tr.read(&mut buf, Duration::from_millis(1)),
            Ok(ReadOutcome::Timeout)
        );
        assert_eq!(tr.now(), MonoTime(1_002_000));
        assert_eq!(
            tr.read(&mut buf, Duration::from_millis(10)),
            Ok(ReadOutcome::Report {
                len: 4,
                t: MonoTime(6_000_000)
            })
        );
        assert_eq!(&buf[..4], &[1, 0, 0xab, 0xcd]);
        assert!(matches!(
            tr.read(&mut buf, Duration::from_millis(10)),
            Err(TransportError::Disconnected(_))
        ));
        assert!(matches!(tr.open(), Err(TransportError::NotFound(m)) if m.contains("06c2:0033")));
    }

    #[test]
    fn the_recorded_configuration_is_read_from_the_first_handshake() {
        let base = PhidgetConfig {
            data_interval_ms: 8,
            ..PhidgetConfig::default()
        };
        // TEXT: precision hybrid (02 00), no gyro zeroing.
        let t = Trace::parse(TEXT, "hs").unwrap();
        let c = t.recorded_config(&base);
        assert!(!c.zero_gyro);
        assert_eq!(c.precision, PrecisionMode::Hybrid);
        assert_eq!(
            c.data_interval_ms, 8,
            "what the handshake does not say is kept"
        );
        let high = "1 attach release=0x0402 serial=- in=40 out=8\n\
            2 out 0201000000000000\n\
            3 out 0300000000000000\n\
            9 in 00\n";
        let c = Trace::parse(high, "h")
            .unwrap()
            .recorded_config(&PhidgetConfig {
                zero_gyro: false,
                ..base
            });
        assert!(c.zero_gyro);
        assert_eq!(c.precision, PrecisionMode::High);
    }

    #[test]
    fn an_unreadable_file_is_named_without_a_line() {
        let e = Trace::load(Path::new("/nonexistent/x.trace"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("/nonexistent/x.trace: cannot read"), "{e}");
    }

    #[test]
    fn a_tee_streams_the_lines_a_trace_parses_back_to_the_same_events() {
        let original = Trace::parse(TEXT, "hs").unwrap();
        let mut text = String::new();
        let mut tee = TeeTransport::new(TraceTransport::new(original.clone()), |t, e| {
            TraceEventRef::write_line(&e, t, &mut text)
        });
        tee.open().unwrap();
        tee.write(&[2, 0, 0, 0, 0, 0, 0, 0]).unwrap();
        let mut buf = [0u8; 64];
        assert!(matches!(
            tee.read(&mut buf, Duration::from_secs(10)),
            Ok(ReadOutcome::Report { len: 4, .. })
        ));
        assert!(
            tee.read(&mut buf, Duration::from_secs(10)).is_err(),
            "detach"
        );
        drop(tee);
        let again = Trace::parse(&text, "hs").unwrap();
        let ev = |t: &Trace| t.lines.iter().map(|l| l.event.clone()).collect::<Vec<_>>();
        assert_eq!(ev(&again), ev(&original), "{text}");
    }
}
