//! One module per subcommand.

pub mod bench;
pub mod dataset;
pub mod envs;
