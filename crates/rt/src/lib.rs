//! maploc-rt: the live daemon's threads over the localizer of `replay` — IMU and cloud loops
//! on pinned cores, a latest-wins frame hand-off, the MAVLink link thread — and real-time
//! sources made from recordings and the simulator, so the whole daemon runs without hardware.
//!
//! [`daemon`] holds the threads and their loops, [`slot`] the frame hand-off, [`affinity`]
//! the pinning and SCHED_FIFO (`[run]`), [`paced`] the real-time sources.

pub mod affinity;
pub mod daemon;
pub mod latency;
pub mod paced;
pub mod slot;

pub use affinity::RunParams;
pub use daemon::{run, Counters, DaemonParams, Ended, Parts, Placement};
pub use paced::{depth_frames_of, fit_intrinsics, PacedDepth, PacedImu, Pacer};
pub use slot::LatestSlot;
