//! `wsc bench replay`: the replay server's hot paths in-process, on a store filled to capacity with
//! push1-shaped episodes (50 steps, 48x48 frames, 256-d VAE latents): inserting an episode (with
//! eviction), and sampling + relabelling a batch, with and without images, plus encoding the reply.

use std::process::ExitCode;
use std::time::Instant;

use anyhow::bail;
use wsc_config::replay::{LimiterConfig, ReplayConfig};
use wsc_envs::Task;
use wsc_proto::messages::{ActorId, Episode, SampleKind, SampleRequest, IMAGE_BYTES};
use wsc_proto::WireMessage;
use wsc_replay::replay::{Insert, Replay};

use wsc_models::metrics::median;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Transitions stored (the paper's replay: 1e5).
    #[arg(long, default_value_t = 100_000)]
    capacity: u64,
    /// Batch size sampled.
    #[arg(long, default_value_t = 1024)]
    batch: u32,
    /// Timed repetitions of each measurement.
    #[arg(long, default_value_t = 200)]
    reps: usize,
}

fn episode(index: u64, latents: usize) -> Episode {
    let steps = 50usize;
    let states = steps + 1;
    Episode {
        actor: ActorId {
            id: "bench".into(),
            epoch: 0,
        },
        episode_index: index,
        seed: index,
        task: "push1".into(),
        policy_version: index,
        vae_version: 0,
        steps: steps as u32,
        action_dim: 2,
        goal_dim: 2,
        factor_dim: 4,
        latent_dim: latents as u32,
        frames: (0..states * IMAGE_BYTES).map(|i| (i % 251) as u8).collect(),
        actions: vec![0.1; steps * 2],
        goal: vec![0.3, 0.7],
        achieved: (0..states * 2).map(|i| (i % 7) as f32 / 7.0).collect(),
        factors: vec![0.0; states * 4],
        observation_latents: (0..states * latents).map(|i| (i % 13) as f32).collect(),
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.batch == 0 || args.batch > SampleRequest::MAX_BATCH || args.reps == 0 {
        bail!(
            "--batch must be 1..={} and --reps positive",
            SampleRequest::MAX_BATCH
        );
    }
    let task = Task::by_name("push1")?;
    let config = ReplayConfig {
        capacity: args.capacity,
        limiter: LimiterConfig {
            // A ratio so generous that the limiter never refuses during the benchmark.
            samples_per_insert: 1e6,
            min_size: 1,
            tolerance_steps: 1e9,
            max_batch: args.batch,
        },
        ..Default::default()
    };
    let mut replay = Replay::new(task, wsc_node::method::Method::Wsc, config)?;
    let template = episode(0, 256);
    let fill = (args.capacity / 50) as usize + 1;
    let started = Instant::now();
    for i in 0..fill {
        let mut e = template.clone();
        e.episode_index = i as u64;
        if !matches!(replay.insert(e), Insert::Stored { .. }) {
            bail!("the benchmark episode was refused");
        }
    }
    eprintln!(
        "filled {} transitions in {:.1} s",
        replay.stored_transitions(),
        started.elapsed().as_secs_f64()
    );
    // Inserts at capacity (each evicts the oldest episode); the clone is outside the timed part.
    let mut insert = Vec::new();
    for i in 0..args.reps {
        let mut e = template.clone();
        e.episode_index = (fill + i) as u64;
        let t = Instant::now();
        let _ = replay.insert(e);
        insert.push(t.elapsed().as_secs_f64());
    }
    let mut results = Vec::new();
    for with_images in [false, true] {
        let request = SampleRequest {
            batch_size: args.batch,
            kind: SampleKind::Wsc,
            with_images,
        };
        let (mut sample, mut encode) = (Vec::new(), Vec::new());
        for _ in 0..args.reps {
            let t = Instant::now();
            let reply = replay.sample(&request);
            sample.push(t.elapsed().as_secs_f64());
            let t = Instant::now();
            let bytes = reply.encode();
            encode.push(t.elapsed().as_secs_f64());
            std::hint::black_box(bytes);
        }
        results.push((
            with_images,
            median(&mut sample) * 1e3,
            median(&mut encode) * 1e3,
        ));
    }
    let insert_ms = median(&mut insert) * 1e3;
    println!(
        "replay at {} transitions, push1 episodes (50 steps, 256-d latents), median of {} reps",
        replay.stored_transitions(),
        args.reps
    );
    println!(
        "  insert one episode (50 transitions, evicting one): {insert_ms:.3} ms = {:.0} transitions/s",
        50.0 / (insert_ms / 1e3)
    );
    for (with_images, sample, encode) in results {
        println!(
            "  sample + relabel {} transitions{}: {sample:.3} ms; encoding the reply: {encode:.3} ms",
            args.batch,
            if with_images { " with images" } else { " (latents only, what the learner asks for)" }
        );
    }
    Ok(ExitCode::SUCCESS)
}
