//! `wsc-tasks`: the twelve tasks and their scenes' geometry, as plain data. The replay server and the
//! learner need a task's factors, horizon and relabelling fractions but never simulate it, so this crate
//! links no MuJoCo; `wsc-envs` builds the scenes and environments from it.
//!
//! * [`task`]: the table: factors, default labels, indices of interest, horizons, control settings.
//! * [`geometry`]: hand boxes, object and door dimensions, shared by the MJCF, the action clipping
//!   and the feasibility checks of sampling.

pub mod geometry;
pub mod task;

pub use task::{FactorKind, FactorSpec, Family, Task, UnknownTask, TASKS};
