//! End-to-end tests of the whole system. One module per area; add a `mod` line per file.

mod binary;
mod pcl_oracle;
mod map_prepare;
mod eval_cli;
mod simulate_cli;
mod register_cli;
mod devices_cli;
