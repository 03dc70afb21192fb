//! maploc-devices: the device seams and everything behind them.
//!
//! - [`ImuSource`] / [`DepthSource`]: what the rest of the system reads, with typed
//!   [`SourceError`]s (Timeout, Disconnected, Device, Ended).
//! - [`phidget`]: the PhidgetSpatial 3/3/3 driver over a [`phidget::HidTransport`] (the real
//!   hidraw device under feature `hid`, a recorded trace, or a scripted mock), its pure
//!   decoder and encoder, and the text trace format.
//! - `xtion` (feature `openni2`): the ASUS Xtion depth stream through OpenNI2's C API;
//!   its settings ([`xtion_config::XtionConfig`]) are always built.
//! - [`replay`]: sources over recorded sequences and frames; [`reconnect`]: re-open with
//!   backoff; [`clock`]: the host clock and device-time mapping; [`usb`]: the sysfs scan and
//!   permission check behind `maploc devices`.

pub mod clock;
pub mod error;
#[cfg(feature = "hid")]
pub mod hid;
pub mod phidget;
pub mod reconnect;
pub mod replay;
pub mod source;
pub mod usb;
#[cfg(feature = "openni2")]
pub mod xtion;
pub mod xtion_config;

pub use error::SourceError;
pub use source::{DepthSource, FramePool, ImuSource, Reopen};
