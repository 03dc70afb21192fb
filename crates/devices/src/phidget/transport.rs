//! The seam under the Phidget driver: the real hidraw device (feature `hid`), a recorded
//! trace, or a scripted mock all look the same to it.

use std::time::Duration;

use maploc_geom::MonoTime;

/// What the driver learns at open.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HidDeviceInfo {
    /// USB `bcdDevice` (hidapi `release_number`): the firmware version.
    pub release: u16,
    pub serial: Option<String>,
    /// IN / OUT report payload lengths (without a report-ID byte).
    pub in_len: usize,
    pub out_len: usize,
    /// hidraw path or trace name, for messages.
    pub path: String,
}

/// The outcome of one read.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ReadOutcome {
    /// `len` bytes of one IN report arrived at host time `t`.
    Report {
        len: usize,
        t: MonoTime,
    },
    Timeout,
}

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    Permission(String),
    #[error("{0}")]
    Disconnected(String),
    #[error("{0}")]
    Io(String),
    /// A trace or script disagrees with what the driver did.
    #[error("{name} line {line}: {message}")]
    Script {
        name: String,
        line: usize,
        message: String,
    },
    #[error("end of trace {0}")]
    EndOfTrace(String),
}

/// Raw HID I/O, one report at a time. Reports carry no report-ID byte in either direction;
/// the hidraw implementation adds the 0x00 hidapi needs for unnumbered writes.
pub trait HidTransport: Send {
    /// (Re)opens the device. After a re-plug this is called again.
    fn open(&mut self) -> Result<HidDeviceInfo, TransportError>;
    /// Reads one IN report into `buf`, waiting at most `timeout`.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<ReadOutcome, TransportError>;
    /// Writes one OUT report (already padded to the OUT length).
    fn write(&mut self, report: &[u8]) -> Result<(), TransportError>;
    fn close(&mut self);
    /// The transport's notion of host time: the real clock, or a trace's virtual clock. The
    /// driver measures the gyro-zeroing still period on it, so tests never sleep.
    fn now(&self) -> MonoTime;
}
