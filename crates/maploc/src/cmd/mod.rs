//! One module per subcommand.

pub mod ahrs;
pub mod bench;
pub mod calibrate;
pub mod demo;
pub mod devices;
pub mod eval;
pub mod map;
pub mod register;
pub mod replay;
pub mod run;
pub mod simulate;
