//! `wsc bench sac`: one SAC update of the learner, batch fetch included (decoding the replay's reply
//! bytes and building the tensors), against the same networks, batch and optimisers in PyTorch
//! (`bench/sac_update.py`, which builds its batch from numpy arrays each update), in one invocation.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::Device;
use wsc_config::device::DeviceChoice;
use wsc_config::sac::SacConfig;
use wsc_models::compute::Precision;
use wsc_models::sac::Sac;
use wsc_proto::messages::{SampleReply, TransitionBatch};
use wsc_proto::WireMessage;

use super::baseline::{torch_baseline, BaselineArgs};
use wsc_models::metrics::median;

const SCRIPT: &str = include_str!("../../../../bench/sac_update.py");
/// Untimed updates before the timed ones.
pub(super) const WARMUP: usize = 5;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Transitions per update.
    #[arg(long, default_value_t = 1024)]
    batch: u32,
    /// Torch intra-op threads for both implementations [default: OMP_NUM_THREADS when set, else all
    /// cores].
    #[arg(long)]
    threads: Option<i32>,
    /// Timed updates per implementation (after 5 warm-up updates).
    #[arg(long, default_value_t = 50)]
    updates: usize,
    #[command(flatten)]
    baseline: BaselineArgs,
    /// Also time wsc with `precision = "bf16"` (bfloat16 hidden-layer products).
    #[arg(long)]
    bf16: bool,
    /// Alternate the implementations this many times and report medians (the machine is noisy).
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// Where both implementations update: cpu, cuda, or auto (a CUDA GPU when libtorch sees one).
    #[arg(long, default_value_t = DeviceChoice::Cpu)]
    device: DeviceChoice,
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
        vae_version: 0,
        vae_newest: 0,
    })
    .encode()
}

/// An encoded sample reply as the learner decodes it; anything but a batch is an error.
pub(super) fn decode_batch(bytes: &[u8]) -> anyhow::Result<TransitionBatch> {
    match SampleReply::decode(bytes)? {
        SampleReply::Batch(b) => Ok(b),
        _ => bail!("the sample reply is not a batch"),
    }
}

/// Times `updates` updates of wsc's learner in `precision`: ms per update, of which fetching, updating.
fn time_wsc(
    bytes: &[u8],
    device: Device,
    precision: Precision,
    updates: usize,
) -> anyhow::Result<[f64; 3]> {
    let config = SacConfig {
        precision: precision.into(),
        ..SacConfig::default()
    };
    let mut sac = Sac::on(device, 258, 2, config, 0)?;
    // Returns the seconds spent fetching (decode + tensors) and updating.
    let mut update = || -> anyhow::Result<(f64, f64)> {
        let start = Instant::now();
        let tensors = wsc_learner::batch::to_tensors(&decode_batch(bytes)?);
        let fetched = Instant::now();
        sac.update(&tensors)?;
        Ok((
            (fetched - start).as_secs_f64(),
            fetched.elapsed().as_secs_f64(),
        ))
    };
    for _ in 0..WARMUP {
        update()?;
    }
    let (mut fetch, mut step) = (0.0, 0.0);
    for _ in 0..updates {
        let (f, u) = update()?;
        fetch += f;
        step += u;
    }
    let per = |s: f64| s * 1000.0 / updates as f64;
    Ok([per(fetch + step), per(fetch), per(step)])
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.batch == 0 || args.updates == 0 || args.rounds == 0 {
        bail!("--batch, --updates and --rounds must be at least 1");
    }
    let threads = crate::commands::set_torch_threads(args.threads);
    let device = wsc_models::device::resolve(args.device, "--device")?;
    let bytes = reply(args.batch as usize);
    println!(
        "SAC update, batch {}, inputs 256 + 2, (400, 300), {threads} threads, on {}, {} timed updates",
        args.batch,
        wsc_models::device::name(device),
        args.updates
    );
    let script_args = [
        "--iters".to_string(),
        args.updates.to_string(),
        "--warmup".into(),
        WARMUP.to_string(),
        "--batch".into(),
        args.batch.to_string(),
        "--threads".into(),
        threads.to_string(),
        "--device".into(),
        if device.is_cuda() { "cuda" } else { "cpu" }.into(),
    ];
    // Rounds alternate the implementations, so a slow minute of this shared machine hits all of them.
    let mut precisions = vec![Precision::F32];
    if args.bf16 {
        precisions.push(Precision::Bf16);
    }
    let mut wsc: Vec<Vec<[f64; 3]>> = vec![Vec::new(); precisions.len()];
    let mut torch = Vec::new();
    for round in 0..args.rounds {
        for (times, &p) in wsc.iter_mut().zip(&precisions) {
            times.push(time_wsc(&bytes, device, p, args.updates)?);
        }
        if !args.baseline.skip {
            torch.push(torch_baseline(
                args.baseline.python.clone(),
                "sac_update.py",
                SCRIPT,
                &script_args,
            )?);
        }
        eprintln!("round {} of {} done", round + 1, args.rounds);
    }
    println!(
        "{:<38} {:>10}  (medians over {} rounds)",
        "implementation", "ms/update", args.rounds
    );
    let mut rows = Vec::new();
    for (times, p) in wsc.iter().zip(&precisions) {
        let name = match p {
            Precision::F32 => "wsc (tch, decode + tensors + update)",
            Precision::Bf16 => "wsc, precision = \"bf16\"",
        };
        let m = |i: usize| median(&mut times.iter().map(|t| t[i]).collect::<Vec<_>>());
        println!(
            "{name:<38} {:>10.2}  (fetch {:.2} + update {:.2})",
            m(0),
            m(1),
            m(2)
        );
        rows.push((name, m(0)));
    }
    if !torch.is_empty() {
        let python_ms = median(&mut torch);
        println!(
            "{:<38} {:>10.2}",
            "PyTorch from Python (numpy batch), f32", python_ms
        );
        for (name, ms) in rows {
            println!("time ratio ({name} / PyTorch): {:.2}", ms / python_ms);
        }
    }
    Ok(ExitCode::SUCCESS)
}
