//! What the threads count, for the status line, the status file and the summary: relaxed
//! atomics (figures, not synchronisation) and the latency histograms.

use std::sync::atomic::{AtomicI64, AtomicU64, AtomicU8};

use maploc_link::LinkState;

use crate::latency::Histogram;

/// Counters every thread updates and the status line reads (relaxed atomics: figures, not
/// synchronisation).
#[derive(Debug)]
pub struct Counters {
    pub imu_samples: AtomicU64,
    pub imu_timeouts: AtomicU64,
    pub frames_read: AtomicU64,
    /// Displaced in the latest-wins slot, or no free buffer.
    pub frames_dropped: AtomicU64,
    pub frames_processed: AtomicU64,
    pub fixes_accepted: AtomicU64,
    pub fixes_rejected: AtomicU64,
    pub reacquisitions: AtomicU64,
    pub estimates_to_link_dropped: AtomicU64,
    pub odometry_sent: AtomicU64,
    pub heartbeats_sent: AtomicU64,
    pub datagrams_in: AtomicU64,
    pub malformed_in: AtomicU64,
    /// Host time of the last accepted fix, ns (-1: none yet).
    pub last_fix_ns: AtomicI64,
    /// [`LinkState`] as a number (see [`state_code`]).
    pub state: AtomicU8,
    /// Host time of the first ODOMETRY sent, ns (-1: none yet).
    pub first_odometry_ns: AtomicI64,
    /// An IMU sample's host time to its ODOMETRY datagram's send().
    pub imu_to_odometry: Histogram,
    /// A frame's capture time to its correction applied on the IMU thread.
    pub capture_to_correction: Histogram,
}

impl Default for Counters {
    fn default() -> Self {
        let zero = || AtomicU64::new(0);
        Counters {
            imu_samples: zero(),
            imu_timeouts: zero(),
            frames_read: zero(),
            frames_dropped: zero(),
            frames_processed: zero(),
            fixes_accepted: zero(),
            fixes_rejected: zero(),
            reacquisitions: zero(),
            estimates_to_link_dropped: zero(),
            odometry_sent: zero(),
            heartbeats_sent: zero(),
            datagrams_in: zero(),
            malformed_in: zero(),
            last_fix_ns: AtomicI64::new(-1),
            state: AtomicU8::new(0),
            first_odometry_ns: AtomicI64::new(-1),
            imu_to_odometry: Histogram::default(),
            capture_to_correction: Histogram::default(),
        }
    }
}

pub(crate) fn state_code(s: LinkState) -> u8 {
    match s {
        LinkState::BeforeFirstFix => 0,
        LinkState::Tracking => 1,
        LinkState::Degraded => 2,
        LinkState::Lost => 3,
    }
}

/// The state's name for the status line.
pub fn state_name(code: u8) -> &'static str {
    match code {
        0 => "STARTING",
        1 => "TRACKING",
        2 => "DEGRADED",
        _ => "LOST",
    }
}
