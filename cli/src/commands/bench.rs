//! `wsc bench ...`: placeholder replaced below.
use std::process::ExitCode;

#[derive(Debug, clap::Subcommand)]
pub enum Bench {}

pub fn run(bench: Bench) -> anyhow::Result<ExitCode> {
    match bench {}
}
