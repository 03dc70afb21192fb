//! maploc-eval: see Cargo.toml description.
