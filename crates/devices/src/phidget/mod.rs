//! The PhidgetSpatial 3/3/3 (1042, 1044_0, 1044_1; USB 06c2:0033) driver.
//!
//! Layers, bottom up: [`protocol`] (ids, firmware generations, commands, report lengths),
//! [`decode`] (pure, total: bytes -> raw samples), [`encode`] (its inverse, for traces),
//! [`convert`] (raw axes -> ROS `imu/data_raw` SI -> body frame), [`transport`] (the HID seam),
//! [`trace`] (the text trace format, replay and recording), [`driver`] (open/configure,
//! clock unwrapping, loss counting, decimation; an [`crate::ImuSource`]).

pub mod convert;
pub mod decode;
pub mod driver;
pub mod encode;
pub mod protocol;
pub mod trace;
pub mod tracegen;
pub mod transport;

pub use convert::ImuMounting;
pub use driver::{PhidgetConfig, PhidgetImu, PhidgetStats, Session};
pub use protocol::{FirmwareVersion, Layout, PrecisionMode, PHIDGETS_VID, SPATIAL_PID};
pub use trace::{TeeTransport, Trace, TraceEvent, TraceEventRef, TraceTransport};
pub use transport::{HidDeviceInfo, HidTransport, ReadOutcome, TransportError};

#[cfg(test)]
mod tests;
