//! `wsc bench weights`: how long a policy broadcast takes to reach an actor and be installed, measured
//! actor-side, against the bare zenoh transfer of a message of the same size.
//!
//! Topology as in a run: a `wsc router` child process on loopback, a learner-side client session that
//! encodes the policy exactly as `wsc-learner` does (`Sac::policy_weights` + the wire encoding) and
//! publishes it, and an actor-side client session that receives it, decodes it and loads it into a
//! policy of the same shape as `wsc-actor` does. Both sessions live in this process so one clock times
//! both ends. Rounds are ping-pong (the next publish waits for the previous install), so the figure is
//! latency, not queueing.

use std::process::{Child, Command, ExitCode, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use tch::{nn, Device};
use wsc_config::sac::SacConfig;
use wsc_models::sac::{Policy, Sac};
use wsc_models::weights;
use wsc_node::network::{Mode, NetworkArgs};
use wsc_proto::messages::Weights;
use wsc_proto::WireMessage;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

const KEY: &str = "wsc/bench-weights/weights";
const RAW_KEY: &str = "wsc/bench-weights/raw";
const WARMUP: usize = 5;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Timed broadcasts per policy size (after 5 warm-up rounds).
    #[arg(long, default_value_t = 100)]
    rounds: usize,
    /// Policy input sizes to measure: 258 is WSC on push1 (256 VAE latents + |I| = 2), 512 is RIG
    /// (256 + 256).
    #[arg(long, value_delimiter = ',', default_value = "258,512")]
    inputs: Vec<i64>,
}

/// Kills the router child when the benchmark ends, however it ends.
struct RouterChild(Child);

impl Drop for RouterChild {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_router() -> anyhow::Result<(RouterChild, String)> {
    let (port, endpoint) = super::loopback::loopback_endpoint()?;
    let exe = std::env::current_exe().context("locating the wsc binary")?;
    let child = Command::new(exe)
        .args(["router", "--insecure", "--listen", &endpoint])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("starting `wsc router`")?;
    let router = RouterChild(child);
    super::loopback::wait_for_router(port)?;
    Ok((router, endpoint))
}

/// Median and 95th percentile in milliseconds.
fn quantiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.95))
}

struct Round {
    encode: f64,
    transit: f64,
    install: f64,
    total: f64,
}

/// What the actor side reports per message: when it arrived and when it was installed.
type Arrival = anyhow::Result<(Instant, Instant)>;

fn measure(
    learner: &zenoh::Session,
    actor: &zenoh::Session,
    inputs: i64,
    rounds: usize,
) -> anyhow::Result<(Vec<Round>, Vec<f64>, usize)> {
    let sac = Sac::new(inputs, 2, SacConfig::default(), 0)?;
    let actor_vs = nn::VarStore::new(Device::Cpu);
    let _policy = Policy::new(
        &actor_vs.root(),
        inputs,
        2,
        &SacConfig::default(),
        sac.precision(),
    );
    let size = sac.policy_weights(0)?.encode().len();

    // The actor side: decode and install every message, reporting the instants.
    let (tx, rx) = mpsc::channel::<Arrival>();
    let subscriber = actor
        .declare_subscriber(KEY)
        .callback(move |sample| {
            let arrived = Instant::now();
            let result = Weights::decode(&sample.payload().to_bytes())
                .map_err(anyhow::Error::from)
                .and_then(|w| weights::load_wire(&actor_vs, &w).map_err(anyhow::Error::from))
                .map(|()| (arrived, Instant::now()));
            let _ = tx.send(result);
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing: {e}"))?;
    let (raw_tx, raw_rx) = mpsc::channel::<Instant>();
    let raw_subscriber = actor
        .declare_subscriber(RAW_KEY)
        .callback(move |sample| {
            // Touch the bytes as a decoder would, without decoding.
            let _ = sample.payload().to_bytes().len();
            let _ = raw_tx.send(Instant::now());
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing: {e}"))?;
    let publisher = learner
        .declare_publisher(KEY)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the publisher: {e}"))?;
    let raw_publisher = learner
        .declare_publisher(RAW_KEY)
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the publisher: {e}"))?;
    // Declarations propagate through the router asynchronously.
    std::thread::sleep(Duration::from_millis(500));
    let timeout = Duration::from_secs(10);

    let mut out = Vec::with_capacity(rounds);
    for i in 0..WARMUP + rounds {
        let start = Instant::now();
        let bytes = sac.policy_weights(i as u64)?.encode();
        let encoded = Instant::now();
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing: {e}"))?;
        let (arrived, installed) = rx
            .recv_timeout(timeout)
            .context("no weights arrived within 10 s")??;
        if i >= WARMUP {
            let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
            out.push(Round {
                encode: ms(start, encoded),
                transit: ms(encoded, arrived),
                install: ms(arrived, installed),
                total: ms(start, installed),
            });
        }
    }
    let payload = vec![0x5au8; size];
    let mut raw = Vec::with_capacity(rounds);
    for i in 0..WARMUP + rounds {
        let message = payload.clone();
        let start = Instant::now();
        raw_publisher
            .put(message)
            .wait()
            .map_err(|e| anyhow::anyhow!("publishing: {e}"))?;
        let arrived = raw_rx
            .recv_timeout(timeout)
            .context("no raw message arrived within 10 s")?;
        if i >= WARMUP {
            raw.push((arrived - start).as_secs_f64() * 1e3);
        }
    }
    drop((subscriber, raw_subscriber));
    Ok((out, raw, size))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.rounds == 0 || args.inputs.is_empty() || args.inputs.iter().any(|&n| n < 1) {
        bail!("--rounds must be at least 1 and --inputs positive sizes");
    }
    // An actor infers on one thread; the installs here copy tensors on one too.
    tch::set_num_threads(1);
    let (_router, endpoint) = start_router()?;
    let learner = NetworkArgs::insecure_client_of(&endpoint).open(Mode::Client)?;
    let actor = NetworkArgs::insecure_client_of(&endpoint).open(Mode::Client)?;
    println!(
        "policy broadcast, learner -> wsc router -> actor on loopback, {} timed rounds per size \
         (ping-pong), milliseconds: median / p95",
        args.rounds
    );
    println!(
        "{:>6} {:>9} {:>15} {:>15} {:>15} {:>15} {:>17} {:>7}",
        "inputs",
        "bytes",
        "encode",
        "transit",
        "decode+install",
        "total",
        "raw zenoh (same)",
        "ratio"
    );
    for &inputs in &args.inputs {
        let (rounds, raw, size) = measure(&learner, &actor, inputs, args.rounds)?;
        let q = |f: fn(&Round) -> f64| quantiles(rounds.iter().map(f).collect());
        let cell = |(m, p): (f64, f64)| format!("{m:.3} / {p:.3}");
        let (total, _) = q(|r| r.total);
        let (raw_median, raw_p95) = quantiles(raw);
        println!(
            "{inputs:>6} {size:>9} {:>15} {:>15} {:>15} {:>15} {:>17} {:>7.2}",
            cell(q(|r| r.encode)),
            cell(q(|r| r.transit)),
            cell(q(|r| r.install)),
            cell(q(|r| r.total)),
            cell((raw_median, raw_p95)),
            total / raw_median
        );
    }
    println!(
        "ratio: total median / raw zenoh median (a message of the same size published and received, \
         no encode, decode or install)"
    );
    wsc_node::network::close(learner);
    wsc_node::network::close(actor);
    Ok(ExitCode::SUCCESS)
}
