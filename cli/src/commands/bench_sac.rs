//! `wsc bench sac`: one SAC update of the learner, batch fetch included (decoding the replay's reply
//! bytes and building the tensors), against the same networks, batch and optimisers in PyTorch
//! (`bench/sac_update.py`, which builds its batch from numpy arrays each update), in one invocation.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wsc_models::sac::{Sac, SacConfig};
use wsc_proto::messages::{SampleReply, TransitionBatch};
use wsc_proto::WireMessage;

const SCRIPT: &str = include_str!("../../../bench/sac_update.py");
const WARMUP: usize = 5;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Transitions per update.
    #[arg(long, default_value_t = 1024)]
    batch: u32,
    /// Torch intra-op threads for both implementations [default: all cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Timed updates per implementation (after 5 warm-up updates).
    #[arg(long, default_value_t = 50)]
    updates: usize,
    /// Python interpreter with torch [default: $WSC_PYTHON, else the venv deploy/setup made].
    #[arg(long)]
    python: Option<PathBuf>,
    /// Skip the PyTorch baseline.
    #[arg(long)]
    no_baseline: bool,
}

/// A push1-shaped reply: 256-d latents, 2-d goals and actions.
fn reply(n: usize) -> Vec<u8> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut v = |len: usize, lo: f32, hi: f32| -> Vec<f32> {
        (0..len).map(|_| rng.gen_range(lo..hi)).collect()
    };
    SampleReply::Batch(TransitionBatch {
        batch_size: n as u32,
        action_dim: 2,
        goal_dim: 2,
        latent_dim: 256,
        observations: Vec::new(),
        next_observations: Vec::new(),
        observation_latents: v(n * 256, -2.0, 2.0),
        next_observation_latents: v(n * 256, -2.0, 2.0),
        actions: v(n * 2, -1.0, 1.0),
        goals: v(n * 2, 0.0, 1.0),
        rewards: v(n, -1.0, 0.0),
        oldest_policy_version: 0,
        inserted_transitions: 0,
    })
    .encode()
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.batch == 0 || args.updates == 0 {
        bail!("--batch and --updates must be at least 1");
    }
    let threads = super::set_torch_threads(args.threads);
    let bytes = reply(args.batch as usize);
    let mut sac = Sac::new(258, 2, SacConfig::default(), 0)?;
    let mut update = || -> anyhow::Result<()> {
        let SampleReply::Batch(b) = SampleReply::decode(&bytes)? else {
            bail!("the benchmark reply is a batch");
        };
        sac.update(&wsc_learner::batch::to_tensors(&b))?;
        Ok(())
    };
    for _ in 0..WARMUP {
        update()?;
    }
    let start = Instant::now();
    for _ in 0..args.updates {
        update()?;
    }
    let rust_ms = start.elapsed().as_secs_f64() * 1000.0 / args.updates as f64;
    println!(
        "SAC update, batch {}, inputs 256 + 2, (400, 300), {threads} threads, {} timed updates",
        args.batch, args.updates
    );
    println!("{:<34} {:>10}", "implementation", "ms/update");
    println!(
        "{:<34} {:>10.2}",
        "wsc (tch, decode + tensors + update)", rust_ms
    );
    if !args.no_baseline {
        let script_args = [
            "--iters".to_string(),
            args.updates.to_string(),
            "--warmup".into(),
            WARMUP.to_string(),
            "--batch".into(),
            args.batch.to_string(),
            "--threads".into(),
            threads.to_string(),
        ];
        let python_ms =
            super::bench::torch_baseline(args.python, "sac_update.py", SCRIPT, &script_args)?;
        println!(
            "{:<34} {:>10.2}",
            "PyTorch from Python (numpy batch)", python_ms
        );
        println!("time ratio (wsc / PyTorch): {:.2}", rust_ms / python_ms);
    }
    Ok(ExitCode::SUCCESS)
}
