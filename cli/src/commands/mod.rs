//! One module per subcommand.

pub mod bench;
pub mod credentials;
pub mod curves;
pub mod dataset;
pub mod disentangle;
pub mod encode;
pub mod envs;
pub mod eval;
pub mod import;
pub mod interpret;
pub mod label;
pub mod latent_vs_true;
pub mod monitor;
pub mod router;
pub mod vae;

/// How often a long command logs how far it is (where no terminal shows a progress bar).
pub const PROGRESS_LOG_EVERY: std::time::Duration = std::time::Duration::from_secs(30);

/// Sets torch's intra-op threads to `threads`, or when not given to the team libtorch would start with
/// (`OMP_NUM_THREADS` when set, else every CPU this process may use), and returns the count.
pub fn set_torch_threads(threads: Option<i32>) -> i32 {
    let threads = threads.unwrap_or_else(wsc_models::openmp::default_intra_op_threads);
    tch::set_num_threads(threads);
    threads
}
