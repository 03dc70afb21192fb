//! maploc-rt: the live daemon's threads over the localizer of `replay` — IMU and cloud loops
//! on pinned cores, a latest-wins frame hand-off, the MAVLink link thread — and real-time
//! sources made from recordings and the simulator, so the whole daemon runs without hardware.
//!
//! [`daemon`] starts the threads (their loops are in `loops`), [`counters`] what they count, [`slot`] the frame hand-off, [`affinity`]
//! the pinning and SCHED_FIFO (`[run]`), [`paced`] the real-time sources, [`paced_trace`] a Phidget trace as one,
//! [`faults`] scripted unplugs and stalls for them, [`service`] the systemd notify protocol and
//! watchdog ([`notify`], [`watchdog`]).

pub mod affinity;
pub mod counters;
pub mod daemon;
pub mod faults;
pub mod latency;
mod loops;
pub mod notify;
pub mod paced;
pub mod paced_trace;
pub mod record;
pub mod resume;
pub mod service;
pub mod slot;
pub mod watchdog;

pub use affinity::RunParams;
pub use counters::Counters;
pub use daemon::{run, DaemonParams, Ended, Parts, Placement};
pub use faults::{Fault, FaultDevice, Faulty};
pub use paced::{depth_frames_of, fit_intrinsics, Paced, PacedDepth, PacedImu, Pacer};
pub use slot::LatestSlot;
