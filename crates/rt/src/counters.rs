//! What the threads count, for the status line, the status file and the summary: relaxed
//! atomics (figures, not synchronisation) and the latency histograms.

use std::sync::atomic::{AtomicBool, AtomicI32, AtomicI64, AtomicU64, AtomicU8, Ordering};

use crossbeam_channel::{bounded, Receiver, Sender};

use maploc_geom::MonoTime;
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
    /// Kernel thread ids of the IMU, depth, cloud and link threads (0 until started), for
    /// their CPU time in /proc.
    pub thread_ids: [AtomicI32; 4],
    /// Iterations of each thread's loop, [`THREAD_NAMES`] order: one that stands still is
    /// stuck (the watchdog's input; every wait in a loop has a timeout).
    pub loop_beats: [AtomicU64; 4],
    /// The IMU / camera source reported the device gone, and nothing came since.
    pub imu_away: AtomicBool,
    pub camera_away: AtomicBool,
    /// Stamp of the newest IMU sample, ns (-1: none yet).
    pub last_imu_ns: AtomicI64,
    /// Tracking-state changes, sent by the IMU thread without waiting (a full channel drops
    /// one and `state_changes_dropped` counts it), logged by the status thread.
    pub state_changes: (Sender<StateChange>, Receiver<StateChange>),
    pub state_changes_dropped: AtomicU64,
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
            thread_ids: std::array::from_fn(|_| AtomicI32::new(0)),
            loop_beats: std::array::from_fn(|_| zero()),
            imu_away: AtomicBool::new(false),
            camera_away: AtomicBool::new(false),
            last_imu_ns: AtomicI64::new(-1),
            state_changes: bounded(64),
            state_changes_dropped: zero(),
            imu_to_odometry: Histogram::default(),
            capture_to_correction: Histogram::default(),
        }
    }
}

/// A change of the published state, at the stamp of the IMU sample that made it.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct StateChange {
    pub t: MonoTime,
    /// [`state_code`]s.
    pub from: u8,
    pub to: u8,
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

/// The threads in [`Counters::thread_ids`] order.
pub const THREAD_NAMES: [&str; 4] = ["imu", "depth", "cloud", "link"];

impl Counters {
    /// One more iteration of thread `which`'s loop (see [`THREAD_NAMES`]).
    pub(crate) fn beat(&self, which: usize) {
        self.loop_beats[which].fetch_add(1, Ordering::Relaxed);
    }

    /// The loops' iteration counts now.
    pub fn beats(&self) -> [u64; 4] {
        std::array::from_fn(|i| self.loop_beats[i].load(Ordering::Relaxed))
    }

    /// Records the calling thread as thread `which` (see [`THREAD_NAMES`]).
    pub fn register_thread(&self, which: usize) {
        // SAFETY: gettid has no preconditions.
        let tid = unsafe { libc::gettid() };
        self.thread_ids[which].store(tid, Ordering::Relaxed);
    }
}

/// CPU time (user + system) a thread of this process has used, seconds; `None` once it has
/// ended or before it started.
pub fn thread_cpu_s(tid: i32) -> Option<f64> {
    if tid <= 0 {
        return None;
    }
    let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).ok()?;
    // Fields after the parenthesised name: state is field 3, utime 14, stime 15.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz.max(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_busy_thread_shows_cpu_time() {
        let c = Counters::default();
        std::thread::scope(|s| {
            s.spawn(|| {
                c.register_thread(2);
                let start = std::time::Instant::now();
                let mut x = 0u64;
                while start.elapsed() < std::time::Duration::from_millis(300) {
                    x = x.wrapping_add(std::hint::black_box(1));
                }
                let used = thread_cpu_s(c.thread_ids[2].load(Ordering::Relaxed)).unwrap();
                assert!(used > 0.0, "{used} s after spinning ({x})");
            });
        });
        assert_eq!(thread_cpu_s(0), None);
    }
}
