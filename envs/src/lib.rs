//! `wsc-envs`: the simulated side of wsc.
//!
//! * [`task`]: the twelve tasks, their factors, labelled sets and indices I.
//! * [`scene`]: the MJCF of each task, written here, and its geometry constants.
//! * [`env`]: [`Env`], a task with its own physics, its own EGL context and a 48x48 camera.
//! * [`sampling`]: factor vectors drawn uniformly and corrected to be physically feasible.
//! * [`dataset`], [`npz`], [`preview`]: weakly-labelled datasets on disk.
//!
//! This crate knows nothing of zenoh or torch.
//!
//! ```no_run
//! use wsc_envs::{Env, Task};
//! let mut env = Env::new(Task::by_name("push1")?)?;
//! let first = env.reset(7)?;
//! let step = env.step(&[1.0, 0.0])?;
//! assert_eq!(step.image.len(), 48 * 48 * 3);
//! # let _ = first;
//! # Ok::<(), wsc_envs::EnvError>(())
//! ```

pub mod dataset;
pub mod env;
pub mod npz;
pub mod preview;
pub mod render_threads;
pub mod sampling;
pub mod scene;

pub use env::{Env, Observation};
/// The task table lives in `wsc-tasks`, which links no MuJoCo, so that the replay and the learner can
/// read it; it is re-exported because every environment is built from one.
pub use wsc_tasks::task::{self, FactorKind, FactorSpec, Family, Task, TASKS};

/// Everything that can go wrong in this crate, with the values that explain it.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(transparent)]
    UnknownTask(#[from] wsc_tasks::task::UnknownTask),
    #[error("action has {got} values, task {task} takes {expected}")]
    ActionLength {
        task: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("action[{index}] is {value}; actions must be finite")]
    NonFiniteAction { index: usize, value: f32 },
    #[error("factor vector has {got} values, task {task} has {expected} factors")]
    FactorLength {
        task: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("factor {name} is {value}; factors must be finite")]
    NonFiniteFactor { name: String, value: f32 },
    #[error("MuJoCo could not compile the {task} scene: {reason}")]
    Model { task: &'static str, reason: String },
    #[error("offscreen rendering failed ({reason}); headless EGL needs Mesa's libEGL (run deploy/setup)")]
    Render { reason: String },
    #[error("no feasible {what} after {attempts} attempts")]
    Infeasible { what: String, attempts: usize },
    #[error("the simulation became unstable ({reason}) in task {task}")]
    Unstable { task: &'static str, reason: String },
    #[error("{0}")]
    Dataset(String),
    #[error(transparent)]
    Plot(#[from] wsc_plots::PlotError),
    #[error("{path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
}

impl EnvError {
    pub(crate) fn io(path: impl Into<std::path::PathBuf>, source: std::io::Error) -> Self {
        EnvError::Io {
            path: path.into(),
            source,
        }
    }
}
