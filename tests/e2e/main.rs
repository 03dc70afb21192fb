//! End-to-end tests of the whole system. One module per area; add a `mod` line per file.

mod binary;
mod closed_stdout;
mod devices_cli;
mod eval_cli;
mod hil;
mod import_build;
mod layers;
mod map_prepare;
mod map_reference;
mod pcl_oracle;
mod record_cli;
mod register_cli;
mod replay_clutter;
mod run_daemon;
mod run_faults;
mod sensors_cli;
mod simulate_cli;
