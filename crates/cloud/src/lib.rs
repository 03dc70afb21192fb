//! maploc-cloud: see Cargo.toml description.
