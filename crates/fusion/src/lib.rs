//! maploc-fusion: see Cargo.toml description.
