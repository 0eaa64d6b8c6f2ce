//! `wsc bench env`: env steps per second against the same MJCF in the official Python `mujoco`.

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use wsc_envs::{scene, Env, Family, Task};

use super::baseline::{python_interpreter, run_baseline, tempfile_dir, BaselineArgs};
use wsc_models::metrics::median;

#[derive(Debug, clap::Args)]
pub struct EnvArgs {
    /// Tasks to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "push1,push3,pickup,door")]
    env: Vec<String>,
    /// Timed control steps per task and implementation (after 20 warm-up steps).
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    #[command(flatten)]
    baseline: BaselineArgs,
    /// Alternate Rust and Python runs this many times and report the medians (the machine is noisy).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
}

const WARMUP_STEPS: usize = 20;

const BASELINE_SCRIPT: &str = include_str!("../../../../bench/env_step.py");

pub fn run(args: EnvArgs) -> anyhow::Result<ExitCode> {
    if args.steps == 0 || args.steps > 10_000_000 {
        bail!("--steps {} is out of range: 1 to 10000000", args.steps);
    }
    let tasks = args
        .env
        .iter()
        .map(|n| Task::by_name(n))
        .collect::<Result<Vec<_>, _>>()?;
    let python = if args.baseline.skip {
        None
    } else {
        Some(python_interpreter(args.baseline.python.clone())?)
    };
    let scratch = tempfile_dir()?;
    let script = scratch.join("env_step.py");
    std::fs::write(&script, BASELINE_SCRIPT)
        .with_context(|| format!("writing {}", script.display()))?;

    if args.rounds == 0 || args.rounds > 100 {
        bail!("--rounds {} is out of range: 1 to 100", args.rounds);
    }
    println!(
        "{} timed steps per run after {WARMUP_STEPS} warm-up steps, median of {} alternating rounds; LP_NUM_THREADS={}",
        args.steps,
        args.rounds,
        std::env::var("LP_NUM_THREADS").unwrap_or_else(|_| "(unset)".into())
    );
    println!(
        "{:<8} {:>8} {:>14} {:>14} {:>10}",
        "task", "steps", "rust ms/step", "python ms/step", "speed-up"
    );
    for task in tasks {
        let actions = actions(task, args.steps);
        let baseline_args = match &python {
            Some(_) => env_baseline_args(&scratch, task, &actions, args.steps)?,
            None => Vec::new(),
        };
        let mut rust = Vec::new();
        let mut baseline = Vec::new();
        for _ in 0..args.rounds {
            rust.push(rust_ms_per_step(task, &actions)?);
            if let Some(py) = &python {
                baseline.push(run_baseline(py, &script, &baseline_args, "ms_per_step")?);
            }
        }
        let rust_ms = median(&mut rust);
        let python_ms = (!baseline.is_empty()).then(|| median(&mut baseline));
        match python_ms {
            Some(p) => println!(
                "{:<8} {:>8} {:>14.3} {:>14.3} {:>9.2}x",
                task.name,
                args.steps,
                rust_ms,
                p,
                p / rust_ms
            ),
            None => println!(
                "{:<8} {:>8} {:>14.3} {:>14} {:>10}",
                task.name, args.steps, rust_ms, "-", "-"
            ),
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(ExitCode::SUCCESS)
}

/// Uniform actions in [-1, 1], the same sequence for both implementations.
fn actions(task: &Task, steps: usize) -> Vec<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    (0..(WARMUP_STEPS + steps) * task.action_dim())
        .map(|_| rng.gen_range(-1.0..=1.0))
        .collect()
}

fn rust_ms_per_step(task: &'static Task, actions: &[f32]) -> anyhow::Result<f64> {
    let mut env = Env::new(task)?;
    env.reset(0)?;
    let mut chunks = actions.chunks_exact(task.action_dim());
    for action in chunks.by_ref().take(WARMUP_STEPS) {
        std::hint::black_box(env.step(action)?);
    }
    let start = Instant::now();
    let mut steps = 0;
    for action in chunks {
        std::hint::black_box(env.step(action)?);
        steps += 1;
    }
    Ok(start.elapsed().as_secs_f64() * 1000.0 / steps as f64)
}

/// Writes the MJCF, the start state (the Rust env's after `reset(0)`) and the action sequence for the
/// Python baseline once per task, and returns the script arguments that point at them.
fn env_baseline_args(
    scratch: &Path,
    task: &'static Task,
    actions: &[f32],
    steps: usize,
) -> anyhow::Result<Vec<String>> {
    let path = scratch.join(format!("{}.actions.f32", task.name));
    std::fs::write(
        &path,
        actions
            .iter()
            .flat_map(|a| a.to_le_bytes())
            .collect::<Vec<u8>>(),
    )
    .with_context(|| format!("writing {}", path.display()))?;
    let mut args = scene_baseline_args(scratch, task)?;
    args.extend([
        "--steps".to_string(),
        steps.to_string(),
        "--actions".into(),
        path.to_string_lossy().into_owned(),
        "--warmup".into(),
        WARMUP_STEPS.to_string(),
    ]);
    Ok(args)
}

/// Writes `task`'s MJCF and start state (the Rust env's after `reset(0)`) into `scratch`, and returns
/// the arguments with which a baseline script steps the same scene as the Rust env does: the files,
/// the substeps, the action scale, the mocap axis of each action entry and the hand's box.
pub(super) fn scene_baseline_args(
    scratch: &Path,
    task: &'static Task,
) -> anyhow::Result<Vec<String>> {
    let write = |name: String, bytes: Vec<u8>| -> anyhow::Result<String> {
        let path = scratch.join(name);
        std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
        Ok(path.to_string_lossy().into_owned())
    };
    let xml = write(format!("{}.xml", task.name), scene::mjcf(task).into_bytes())?;
    let mut env = Env::new(task)?;
    env.reset(0)?;
    let state = serde_json::to_vec(&env.physics_state()).context("encoding the start state")?;
    let state = write(format!("{}.state.json", task.name), state)?;
    let (bx, by, bz) = scene::hand_box(task);
    let axes = match task.family {
        Family::Push { .. } => "xy",
        Family::Pickup => "yzg",
        Family::Door => "xyz",
    };
    let mut args: Vec<String> = [
        "--xml",
        &xml,
        "--state",
        &state,
        "--substeps",
        &task.substeps().to_string(),
        "--scale",
        &wsc_envs::env::ACTION_SCALE.to_string(),
        "--action-axes",
        axes,
        "--box",
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    args.extend([bx[0], bx[1], by[0], by[1], bz[0], bz[1]].map(|v| v.to_string()));
    Ok(args)
}
