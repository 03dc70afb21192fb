//! maploc-link: the pose to the flight controller over MAVLink 2 (PX4, ArduPilot), as
//! shared/docs/mavlink-output.md and design.md fix it.
//!
//! The mapping is pure and tested by hand: [`frames`] (MAP to LOCAL_FRD / LOCAL_NED, IMU to
//! body FRD), [`odometry`] (pose, velocity, rates and both covariances), [`covariance`] (the
//! 21-float layout), [`status`] (quality, heartbeat state, reset counter), [`messages`] (the
//! `mavlink` crate's structs, every field explicit) and [`incoming`] (what we answer). The
//! socket is beside it in [`udp`].

pub mod covariance;
pub mod frames;
pub mod incoming;
pub mod messages;
pub mod odometry;
pub mod params;
pub mod status;
pub mod udp;

use nalgebra::Vector3;

pub use frames::{OutputFrames, ParentFrame};
pub use incoming::Address;
pub use odometry::{odometry, EstimateIn, OdometryOut, WhileLost};
pub use params::{GpsOrigin, LinkParams};
pub use status::{quality, LinkState, ResetCounter};
pub use udp::{LinkCounters, UdpLink};

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LinkError {
    #[error("gravity in MAP {0:?} has no direction: cannot level the output frame")]
    NoGravity(Vector3<f64>),
    #[error("the configured north {0:?} is along gravity: it has no horizontal direction")]
    NorthAlongGravity(Vector3<f64>),
}
