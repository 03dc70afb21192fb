//! maploc-register: see Cargo.toml description.
