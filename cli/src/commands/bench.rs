//! `wsc bench ...`: each benchmark prints its own figure next to a named baseline measured in the same
//! invocation, and the ratio, because these machines are too noisy to compare numbers across runs.

use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Instant;

use anyhow::{bail, Context};
use rand::{Rng, SeedableRng};
use wsc_envs::{scene, Env, Family, Task};

#[derive(Debug, clap::Subcommand)]
pub enum Bench {
    /// Env steps per second (physics substeps + 48x48 render + factor read-out), against the same MJCF
    /// stepped and rendered by the official Python `mujoco` package.
    Env(EnvArgs),
    /// Milliseconds per rank-pairing iteration (D+E step on 64 real and 64 fake pairs, then G step),
    /// against the same networks, batch and optimiser in PyTorch.
    Disentangle(DisentangleArgs),
    /// Milliseconds per beta-VAE training step (batch 128, 256 latents), against the same network in PyTorch.
    Vae(VaeArgs),
    /// The replay server's insert and sample + relabel paths, in-process, at capacity.
    Replay(super::bench_replay::Args),
    /// Milliseconds per SAC update (batch fetch included), against the same update in PyTorch.
    Sac(super::bench_sac::Args),
    /// Policy broadcast latency actor-side (encode, publish through a router, decode, install),
    /// against the bare zenoh transfer of a message of the same size.
    Weights(super::bench_weights::Args),
    /// Env steps/s and updates/s of the whole loop (router, replay, learner, N actors) for each
    /// actor count.
    E2e(super::bench_e2e::Args),
}

#[derive(Debug, clap::Args)]
pub struct VaeArgs {
    /// Timed steps per implementation (after 5 warm-up steps).
    #[arg(long, default_value_t = 50)]
    iters: usize,
    /// Torch intra-op threads for both implementations [default: all cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Python interpreter with torch [default: $WSC_PYTHON, else the venv deploy/setup made].
    #[arg(long)]
    python: Option<PathBuf>,
    /// Skip the PyTorch baseline.
    #[arg(long)]
    no_baseline: bool,
}

#[derive(Debug, clap::Args)]
pub struct DisentangleArgs {
    /// Timed iterations per implementation (after 5 warm-up iterations).
    #[arg(long, default_value_t = 30)]
    iters: usize,
    /// Factors K (all labelled), as in push1.
    #[arg(long, default_value_t = 4)]
    factors: usize,
    /// Torch intra-op threads for both implementations [default: all cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Python interpreter with torch [default: $WSC_PYTHON, else the venv deploy/setup made].
    #[arg(long)]
    python: Option<PathBuf>,
    /// Skip the PyTorch baseline.
    #[arg(long)]
    no_baseline: bool,
    /// Also time wsc with bf16 convolutions and products.
    #[arg(long)]
    bf16: bool,
    /// Rounds alternating the implementations; the table has the medians.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
}

#[derive(Debug, clap::Args)]
pub struct EnvArgs {
    /// Tasks to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "push1,push3,pickup,door")]
    env: Vec<String>,
    /// Timed control steps per task and implementation (after 20 warm-up steps).
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Python interpreter with the `mujoco` package [default: $WSC_PYTHON, else the venv deploy/setup made].
    #[arg(long)]
    python: Option<PathBuf>,
    /// Skip the Python baseline (prints the Rust figure only).
    #[arg(long)]
    no_baseline: bool,
    /// Alternate Rust and Python runs this many times and report the medians (the machine is noisy).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
}

const WARMUP_STEPS: usize = 20;
const BASELINE_SCRIPT: &str = include_str!("../../../bench/env_step.py");
const DISENTANGLE_SCRIPT: &str = include_str!("../../../bench/disentangle_step.py");
const DISENTANGLE_WARMUP: usize = 5;
const VAE_SCRIPT: &str = include_str!("../../../bench/vae_step.py");

/// Runs a PyTorch baseline script (embedded in the binary) and returns its `ms_per_iter`.
/// A free loopback port and its zenoh endpoint, for a router a benchmark starts.
pub(super) fn loopback_endpoint() -> anyhow::Result<(u16, String)> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    Ok((port, format!("tcp/127.0.0.1:{port}")))
}

/// Waits up to 20 s for a router to listen on the loopback `port`.
pub(super) fn wait_for_router(port: u16) -> anyhow::Result<()> {
    let deadline = Instant::now() + std::time::Duration::from_secs(20);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if Instant::now() > deadline {
            bail!("the router did not listen on tcp/127.0.0.1:{port} within 20 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    Ok(())
}

pub(super) fn torch_baseline(
    python: Option<PathBuf>,
    file: &str,
    script_text: &str,
    args: &[String],
) -> anyhow::Result<f64> {
    let python = python_interpreter(python)?;
    let scratch = tempfile_dir()?;
    let script = scratch.join(file);
    let result = std::fs::write(&script, script_text)
        .with_context(|| format!("writing {}", script.display()))
        .and_then(|()| run_baseline(&python, &script, args, "ms_per_iter"));
    let _ = std::fs::remove_dir_all(&scratch);
    result
}

/// Runs a baseline script and reads `key` from the JSON line it prints last.
fn run_baseline(python: &Path, script: &Path, args: &[String], key: &str) -> anyhow::Result<f64> {
    let output = Command::new(python)
        .arg(script)
        .args(args)
        .env("MUJOCO_GL", "egl")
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
    let report: serde_json::Value = serde_json::from_str(line)
        .with_context(|| format!("reading the baseline's report {line:?}"))?;
    report[key]
        .as_f64()
        .with_context(|| format!("the baseline's report has no {key}"))
}

fn vae(args: VaeArgs) -> anyhow::Result<ExitCode> {
    use tch::{nn, Device, Kind, Tensor};
    if args.iters == 0 {
        bail!("--iters must be at least 1");
    }
    let threads = super::set_torch_threads(args.threads);
    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let model = wsc_models::vae::Vae::new(vs.root(), 256);
    let mut adam = wsc_models::adam::Adam::new(&vs, 1e-3, 0.9, 0.999);
    let x = Tensor::rand([128, 3, 48, 48], (Kind::Float, Device::Cpu));
    let mut step = || adam.backward_step(&model.loss(&x, 20.0).0);
    for _ in 0..DISENTANGLE_WARMUP {
        step();
    }
    let start = Instant::now();
    for _ in 0..args.iters {
        step();
    }
    let rust_ms = start.elapsed().as_secs_f64() * 1000.0 / args.iters as f64;
    println!(
        "beta-VAE training step, batch 128, 256 latents, {threads} threads, {} timed steps",
        args.iters
    );
    println!("{:<28} {:>10}", "implementation", "ms/step");
    println!("{:<28} {:>10.2}", "wsc (tch, fp32)", rust_ms);
    if !args.no_baseline {
        let script_args = [
            "--iters".to_string(),
            args.iters.to_string(),
            "--threads".into(),
            threads.to_string(),
        ];
        let python_ms = torch_baseline(args.python, "vae_step.py", VAE_SCRIPT, &script_args)?;
        println!("{:<28} {:>10.2}", "PyTorch from Python, fp32", python_ms);
        println!("speed-up (PyTorch / wsc): {:.2}x", python_ms / rust_ms);
    }
    Ok(ExitCode::SUCCESS)
}

fn disentangle(args: DisentangleArgs) -> anyhow::Result<ExitCode> {
    use tch::{Device, Kind, Tensor};
    use wsc_models::compute::Precision;
    use wsc_models::rank_pairing::{RankPairing, RankPairingConfig};
    if args.iters == 0 || args.factors == 0 || args.rounds == 0 {
        bail!("--iters, --factors and --rounds must be at least 1");
    }
    let threads = super::set_torch_threads(args.threads);
    tch::manual_seed(0);
    let k = args.factors;
    let labelled: Vec<usize> = (0..k).collect();
    let time = |precision: Precision| {
        let config = RankPairingConfig {
            precision,
            ..RankPairingConfig::default()
        };
        let mut model = RankPairing::new(k, &labelled, config, Device::Cpu);
        let batch = model.config().batch;
        let x1 = Tensor::rand([batch, 3, 48, 48], (Kind::Float, Device::Cpu));
        let x2 = Tensor::rand([batch, 3, 48, 48], (Kind::Float, Device::Cpu));
        let y = Tensor::rand([batch, k as i64], (Kind::Float, Device::Cpu)).round();
        for _ in 0..DISENTANGLE_WARMUP {
            model.train_step(&x1, &x2, &y);
        }
        let start = Instant::now();
        for _ in 0..args.iters {
            std::hint::black_box(model.train_step(&x1, &x2, &y));
        }
        start.elapsed().as_secs_f64() * 1000.0 / args.iters as f64
    };
    println!(
        "rank-pairing iteration, batch 64 pairs, K = {k}, {threads} threads, {} timed iterations",
        args.iters
    );
    let mut precisions = vec![Precision::F32];
    if args.bf16 {
        precisions.push(
            wsc_models::cpu::PrecisionChoice::Bf16
                .resolve(wsc_models::cpu::Bf16Work::Convolutions, "--bf16")?,
        );
    }
    let script_args = [
        "--iters".to_string(),
        args.iters.to_string(),
        "--warmup".into(),
        DISENTANGLE_WARMUP.to_string(),
        "--factors".into(),
        k.to_string(),
        "--threads".into(),
        threads.to_string(),
    ];
    // Rounds alternate the implementations, so a slow minute of this shared machine hits all of them.
    let mut wsc_ms: Vec<Vec<f64>> = vec![Vec::new(); precisions.len()];
    let mut torch_ms = Vec::new();
    for round in 0..args.rounds {
        for (times, &precision) in wsc_ms.iter_mut().zip(&precisions) {
            times.push(time(precision));
        }
        if !args.no_baseline {
            torch_ms.push(torch_baseline(
                args.python.clone(),
                "disentangle_step.py",
                DISENTANGLE_SCRIPT,
                &script_args,
            )?);
        }
        if args.rounds > 1 {
            eprintln!("round {} of {} done", round + 1, args.rounds);
        }
    }
    println!(
        "{:<28} {:>10}  (medians over {} rounds)",
        "implementation", "ms/iter", args.rounds
    );
    let rows: Vec<(&str, f64)> = precisions
        .iter()
        .zip(wsc_ms)
        .map(|(precision, mut times)| {
            let name = match precision {
                Precision::F32 => "wsc (tch, fp32)",
                Precision::Bf16 => "wsc (tch, bf16 products)",
            };
            (name, median(&mut times))
        })
        .collect();
    for (name, ms) in &rows {
        println!("{name:<28} {ms:>10.1}");
    }
    println!(
        "{:<28} {:>10.3}",
        "drawing a batch of pairs",
        batch_draw_ms(k, args.iters)
    );
    if !torch_ms.is_empty() {
        let python_ms = median(&mut torch_ms);
        println!("{:<28} {:>10.1}", "PyTorch from Python, fp32", python_ms);
        for (name, ms) in &rows {
            println!("time ratio ({name} / PyTorch): {:.2}", ms / python_ms);
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// What `wsc disentangle` does before each iteration (draw 64 of 4,096 pairs of 256 images, gather them
/// and their labels): the most that overlapping the data pipeline with compute could save.
fn batch_draw_ms(k: usize, iters: usize) -> f64 {
    use wsc_models::disentangle::{LabelledPairs, RankLabels};
    use wsc_models::rank_pairing::{images_to_tensor, RankPairingConfig};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (m, n) = (256, 4096);
    let images: Vec<u8> = (0..m * 48 * 48 * 3).map(|_| rng.gen()).collect();
    let pairs: Vec<[usize; 2]> = (0..n)
        .map(|_| [rng.gen_range(0..m), rng.gen_range(0..m)])
        .collect();
    let labels: Vec<u8> = (0..n * k).map(|_| rng.gen_range(0..2)).collect();
    let labelled = vec![true; k];
    let rank_labels = RankLabels {
        pairs: &pairs,
        labels: &labels,
        labelled: &labelled,
    };
    let drawn = LabelledPairs::new(&images_to_tensor(&images, tch::Device::Cpu), &rank_labels);
    let batch = RankPairingConfig::default().batch;
    let start = Instant::now();
    for _ in 0..iters {
        let _ = std::hint::black_box(drawn.draw(&mut rng, batch));
    }
    start.elapsed().as_secs_f64() * 1000.0 / iters as f64
}

pub fn run(bench: Bench) -> anyhow::Result<ExitCode> {
    // Machines of one kind differ in CPU, so every figure is printed with the one it came from.
    println!("{}", wsc_models::cpu::summary());
    match bench {
        Bench::Env(args) => env(args),
        Bench::Disentangle(args) => disentangle(args),
        Bench::Vae(args) => vae(args),
        Bench::Replay(args) => super::bench_replay::run(args),
        Bench::Sac(args) => super::bench_sac::run(args),
        Bench::Weights(args) => super::bench_weights::run(args),
        Bench::E2e(args) => super::bench_e2e::run(args),
    }
}

fn env(args: EnvArgs) -> anyhow::Result<ExitCode> {
    if args.steps == 0 || args.steps > 10_000_000 {
        bail!("--steps {} is out of range: 1 to 10000000", args.steps);
    }
    let tasks = args
        .env
        .iter()
        .map(|n| Task::by_name(n))
        .collect::<Result<Vec<_>, _>>()?;
    let python = if args.no_baseline {
        None
    } else {
        Some(python_interpreter(args.python.clone())?)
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

/// The middle value (the upper one of an even count): the figure every benchmark here reports.
pub(super) fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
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
    let actions = write(
        format!("{}.actions.f32", task.name),
        actions.iter().flat_map(|a| a.to_le_bytes()).collect(),
    )?;
    let (bx, by, bz) = scene::hand_box(task);
    let axes = match task.family {
        Family::Push { .. } => "xy",
        Family::Pickup => "yzg",
        Family::Door => "xyz",
    };
    let mut args: Vec<String> = [
        "--xml",
        &xml,
        "--steps",
        &steps.to_string(),
        "--actions",
        &actions,
        "--state",
        &state,
        "--warmup",
        &WARMUP_STEPS.to_string(),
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

fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("wsc-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
