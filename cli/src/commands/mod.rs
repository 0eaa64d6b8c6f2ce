//! One module per subcommand.

pub mod bench;
pub mod dataset;
pub mod disentangle;
pub mod encode;
pub mod envs;
pub mod vae;
