//! maploc-imu: see Cargo.toml description.
