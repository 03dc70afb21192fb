//! maploc-devices: see Cargo.toml description.
