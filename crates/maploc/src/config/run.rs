//! `[run]`: where the daemon's IMU and cloud threads run (embeds `maploc_rt::RunParams`).

pub use maploc_rt::RunParams as RunConfig;
