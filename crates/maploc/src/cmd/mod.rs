//! One module per subcommand.

pub mod map;
pub mod simulate;
pub mod replay;
pub mod demo;
pub mod bench;
