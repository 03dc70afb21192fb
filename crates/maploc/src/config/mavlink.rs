//! `[mavlink]`: the pose to the flight controller (embeds `maploc_link::LinkParams`).

pub use maploc_link::LinkParams as MavlinkConfig;
