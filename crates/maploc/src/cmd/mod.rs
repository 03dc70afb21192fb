//! One module per subcommand.

pub mod ahrs;
pub mod bench;
pub mod bench_record;
pub mod calibrate;
pub mod dataset;
pub mod demo;
pub mod devices;
pub mod eval;
pub mod import;
pub mod map;
pub mod map_build;
pub mod map_reference;
pub mod record;
pub mod register;
pub mod replay;
pub mod run;
pub mod simulate;
