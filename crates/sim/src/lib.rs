//! maploc-sim: see Cargo.toml description.
