//! The shared baseline runner: finds the Python that deploy/setup installed, runs a baseline script
//! and reads its figure from the JSON line it prints last.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{bail, Context};

/// The networks and SAC update the PyTorch baselines import (`from torch_nets import ...`), written
/// beside every embedded script.
const TORCH_NETS: (&str, &str) = (
    "torch_nets.py",
    include_str!("../../../../bench/torch_nets.py"),
);

/// The flags every benchmark with a Python baseline takes.
#[derive(Debug, clap::Args)]
pub struct BaselineArgs {
    /// Python interpreter for the baseline [default: $WSC_PYTHON, else the venv deploy/setup made].
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip the baseline (the table then has wsc's figures alone).
    #[arg(long = "no-baseline")]
    pub skip: bool,
}

/// Runs a PyTorch baseline script (embedded in the binary) and returns its `ms_per_iter`.
pub fn torch_baseline(
    python: Option<PathBuf>,
    file: &str,
    script_text: &str,
    args: &[String],
) -> anyhow::Result<f64> {
    figure(
        &embedded_baseline(python, file, script_text, args)?,
        "ms_per_iter",
    )
}

/// Runs a baseline script embedded in the binary and returns the JSON line it printed last.
pub fn embedded_baseline(
    python: Option<PathBuf>,
    file: &str,
    script_text: &str,
    args: &[String],
) -> anyhow::Result<serde_json::Value> {
    let python = python_interpreter(python)?;
    let scratch = tempfile_dir()?;
    let script = scratch.join(file);
    let (nets_file, nets_text) = TORCH_NETS;
    let nets = scratch.join(nets_file);
    let result = std::fs::write(&nets, nets_text)
        .with_context(|| format!("writing {}", nets.display()))
        .and_then(|()| {
            std::fs::write(&script, script_text)
                .with_context(|| format!("writing {}", script.display()))
        })
        .and_then(|()| baseline_report(&python, &script, args));
    let _ = std::fs::remove_dir_all(&scratch);
    result
}

/// Runs a baseline script and reads `key` from the JSON line it prints last.
pub fn run_baseline(
    python: &Path,
    script: &Path,
    args: &[String],
    key: &str,
) -> anyhow::Result<f64> {
    figure(&baseline_report(python, script, args)?, key)
}

/// `key` of a baseline's report, as a number.
pub fn figure(report: &serde_json::Value, key: &str) -> anyhow::Result<f64> {
    report[key]
        .as_f64()
        .with_context(|| format!("the baseline's report has no {key}"))
}

/// Runs a baseline script and returns the JSON line it prints last.
fn baseline_report(
    python: &Path,
    script: &Path,
    args: &[String],
) -> anyhow::Result<serde_json::Value> {
    let mut command = Command::new(python);
    command.arg(script).args(args).env("MUJOCO_GL", "egl");
    wsc_models::openmp::restore_for_child(&mut command);
    let output = command
        .output()
        .with_context(|| format!("running the baseline with {}", python.display()))?;
    if !output.status.success() {
        bail!(
            "the baseline failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    let stdout = String::from_utf8_lossy(&output.stdout);
    let line = stdout.lines().last().unwrap_or_default();
    serde_json::from_str(line).with_context(|| format!("reading the baseline's report {line:?}"))
}

/// `--python`, else `$WSC_PYTHON`, else the venv that deploy/setup creates in the cache.
pub fn python_interpreter(flag: Option<PathBuf>) -> anyhow::Result<PathBuf> {
    if let Some(p) = flag.or_else(|| std::env::var_os("WSC_PYTHON").map(PathBuf::from)) {
        return Ok(p);
    }
    let cache = std::env::var_os("WSC_CACHE")
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("XDG_CACHE_HOME")
                .map(PathBuf::from)
                .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
                .map(|c| c.join("wsc"))
        });
    if let Some(cache) = cache {
        let venv = cache.join("venv-torch2.13.0-mujoco3.17.0/bin/python");
        if venv.exists() {
            return Ok(venv);
        }
    }
    bail!("no Python with the mujoco package found: run deploy/setup, or pass --python / set WSC_PYTHON")
}

pub fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("wsc-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
