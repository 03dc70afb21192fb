//! `maploc map ...`: prior-map tools.

use clap::Subcommand;

#[derive(Subcommand, Debug)]
pub enum MapCommand {}

pub fn run(cmd: MapCommand) -> anyhow::Result<()> {
    match cmd {}
}
