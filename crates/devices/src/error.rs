//! The typed errors every source returns.

use std::time::Duration;

/// Why a source produced no sample or frame. `device` always names the unit (kind, VID:PID,
/// serial or URI) so a log line alone says which device failed.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SourceError {
    /// Nothing arrived within the caller's timeout; the device may still be there.
    #[error("{device}: no data within {} ms", timeout.as_millis())]
    Timeout { device: String, timeout: Duration },
    /// The device went away (unplugged, or the driver reported a disconnect).
    #[error("{device}: disconnected: {detail}")]
    Disconnected { device: String, detail: String },
    /// Anything else the device or its library reported, with the library's own text.
    #[error("{device}: {message}")]
    Device { device: String, message: String },
    /// A recording or trace has no more data.
    #[error("{device}: end of recording")]
    Ended { device: String },
}

impl SourceError {
    /// Timeouts and disconnects are what the reconnecting wrapper retries on.
    pub fn is_link_loss(&self) -> bool {
        matches!(
            self,
            SourceError::Timeout { .. } | SourceError::Disconnected { .. }
        )
    }

    pub fn device(name: &str, message: impl Into<String>) -> Self {
        SourceError::Device {
            device: name.to_string(),
            message: message.into(),
        }
    }
}
