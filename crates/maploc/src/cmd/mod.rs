//! One module per subcommand.

pub mod map;
pub mod simulate;
pub mod ahrs;
pub mod calibrate;
pub mod replay;
pub mod demo;
pub mod bench;
pub mod devices;
pub mod register;
