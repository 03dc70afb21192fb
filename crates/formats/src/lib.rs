//! maploc-formats: see Cargo.toml description.
