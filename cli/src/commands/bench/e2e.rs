//! `wsc bench e2e`: the whole distributed loop on this machine, once per actor count, with the
//! settings `deploy/compose up` uses: a `wsc router` process, the replay and the learner as their
//! library services (`serve`, each on a thread of this process, logging to its own file), and N
//! `wsc-actor` processes (the binary next to this one). After the replay's warm-up and a settling time,
//! env steps per second (transitions the replay received) and updates per second (the learner's
//! counter) are read from the services' own stats over a measurement window.
//!
//! The actors stay processes because each sets libtorch's process-wide thread pool to one thread while
//! the learner uses every core; in one process they would share one pool, which no deployment does.
//! This process does no torch work of its own, so the learner's pool here is the learner's alone.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use wsc_config::sac::SacConfig;
use wsc_config::RunConfig;
use wsc_envs::Task;
use wsc_learner::config::LearnerOptions;
use wsc_models::sac::Sac;
use wsc_node::network::{Mode, NetworkArgs};
use wsc_node::query::{ask, Answer};
use wsc_node::shutdown::Shutdown;
use wsc_node::stats::StatsWatcher;
use wsc_proto::messages::{SampleReply, SampleRequest};
use wsc_proto::stats::StatsRecord;
use wsc_proto::topics::{Role, Topics};
use wsc_proto::WireMessage;
use wsc_replay::config::ReplayOptions;
use zenoh::Session;

use super::baseline::{embedded_baseline, figure, tempfile_dir, BaselineArgs};
use super::sac::{decode_batch, WARMUP};
use super::thread_cpu;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Phase-1 outputs: a folder with disentangle/, vae/ and data/eval.npz (what `deploy/compose up`
    /// leaves in runs/phase1/<task>-data2-d<iters>-v<epochs>-b<beta>/).
    #[arg(long, value_name = "DIR")]
    phase1: PathBuf,
    /// Actor counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    actors: Vec<usize>,
    /// Run configuration for every process [default: deploy/configs/quick.toml, the compose default].
    #[arg(long, value_name = "FILE", default_value = "deploy/configs/quick.toml")]
    config: PathBuf,
    #[arg(long = "env", default_value = "push1")]
    task: String,
    /// Seconds to let the loop settle after the learner's first update.
    #[arg(long, default_value_t = 20.0)]
    settle_s: f64,
    /// Measurement window in seconds.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Where each configuration's state and logs go (`<out>/actors-N/`); replaced on each run.
    #[arg(long, value_name = "DIR", default_value = "runs/bench-e2e")]
    out: PathBuf,
    /// Torch threads of the PyTorch loop, comma-separated, one run each; "vs PyTorch loop" is against
    /// the fastest [default: the team torch starts with, what its users run: OMP_NUM_THREADS when set,
    /// else every core].
    #[arg(long, value_delimiter = ',', value_name = "N")]
    peer_threads: Vec<usize>,
    /// Rounds, each wsc's loop at every actor count and the PyTorch loop (first in even rounds), so
    /// that a machine whose speed drifts between minutes moves both sides of a round's ratio; the
    /// summary is the median ratio over the rounds.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// The baseline: the same loop as one PyTorch process (`bench/e2e_loop.py`), timed with the same
    /// warm-up, settling time and window after wsc's rows.
    #[command(flatten)]
    baseline: BaselineArgs,
}

const PEER_SCRIPT: &str = include_str!("../../../../bench/e2e_loop.py");

/// The single-process PyTorch loop's rates.
struct Peer {
    env_steps_per_s: f64,
    updates_per_s: f64,
    threads: f64,
}

/// One round: wsc's loop at each actor count, then the PyTorch loop at each thread count.
struct Round {
    rows: Vec<(usize, Measured)>,
    peers: Vec<Peer>,
}

impl Round {
    /// wsc's env steps/s over this round's fastest PyTorch loop's.
    fn versus(&self, m: &Measured) -> Option<f64> {
        self.peers
            .iter()
            .map(|p| p.env_steps_per_s)
            .max_by(f64::total_cmp)
            .map(|p| m.env_steps_per_s / p)
    }
}

/// "1.23x (1.01x-1.50x)": the median and the range of `ratios`.
fn spread(ratios: &[f64]) -> String {
    if ratios.is_empty() {
        return "-".to_string();
    }
    let mut sorted = ratios.to_vec();
    let median = wsc_models::metrics::median(&mut sorted);
    format!(
        "{median:.2}x ({:.2}x-{:.2}x)",
        sorted[0],
        sorted[sorted.len() - 1]
    )
}

/// Runs `bench/e2e_loop.py` with this run's task, batch, update-to-data ratio, warm-up and relabelling,
/// torch on `threads` threads.
fn run_peer(args: &Args, run: &RunConfig, threads: usize) -> anyhow::Result<Peer> {
    let task = Task::by_name(&args.task)?;
    let scratch = tempfile_dir()?;
    let mut script_args = super::env::scene_baseline_args(&scratch, task)?;
    let limiter = &run.replay.limiter;
    let updates_per_step = limiter.samples_per_insert / f64::from(run.learner.batch_size);
    if updates_per_step.fract() != 0.0 || updates_per_step < 1.0 {
        bail!(
            "the PyTorch loop does whole updates per env step, but samples_per_insert / batch_size is \
             {updates_per_step}"
        );
    }
    let interest: Vec<String> = task.interest().iter().map(usize::to_string).collect();
    let prior = run
        .replay
        .relabel
        .prior_goal_fraction
        .unwrap_or_else(|| task.goal_fraction());
    script_args.extend([
        "--horizon".to_string(),
        task.horizon().to_string(),
        "--factors".into(),
        task.factors().len().to_string(),
        "--interest".into(),
        interest.join(","),
        "--capacity".into(),
        run.replay.capacity.to_string(),
        "--warmup".into(),
        limiter.min_size.to_string(),
        "--updates-per-step".into(),
        (updates_per_step as u64).to_string(),
        "--batch".into(),
        run.learner.batch_size.to_string(),
        "--rollout-fraction".into(),
        run.replay.relabel.rollout_goal_fraction.to_string(),
        "--prior-fraction".into(),
        prior.to_string(),
        "--settle-s".into(),
        args.settle_s.to_string(),
        "--seconds".into(),
        args.seconds.to_string(),
        "--threads".into(),
        threads.to_string(),
    ]);
    eprintln!(
        "the single-process PyTorch loop (bench/e2e_loop.py, {threads} torch threads): warming up, \
         then {:.0} s settling and {:.0} s measuring",
        args.settle_s, args.seconds
    );
    let report = embedded_baseline(
        args.baseline.python.clone(),
        "e2e_loop.py",
        PEER_SCRIPT,
        &script_args,
    )?;
    Ok(Peer {
        env_steps_per_s: figure(&report, "env_steps_per_s")?,
        updates_per_s: figure(&report, "updates_per_s")?,
        threads: figure(&report, "threads")?,
    })
}

/// The processes of one configuration; dropping it stops them (SIGTERM, then SIGKILL after 20 s).
struct Processes(Vec<(String, Child)>);

impl Drop for Processes {
    fn drop(&mut self) {
        // Actors first, the router last, as compose does.
        for (_, child) in self.0.iter_mut().rev() {
            let _ = Command::new("kill")
                .args(["-TERM", &child.id().to_string()])
                .status();
            let deadline = Instant::now() + Duration::from_secs(20);
            while child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Processes {
    /// The router (started first) apart from the others, so that it can be stopped last.
    fn split_router(mut self) -> (Processes, Processes) {
        let others = self.0.split_off(1.min(self.0.len()));
        (Processes(others), Processes(std::mem::take(&mut self.0)))
    }

    fn spawn(
        &mut self,
        name: &str,
        binary: &Path,
        args: &[String],
        logs: &Path,
    ) -> anyhow::Result<()> {
        let log = std::fs::File::create(logs.join(format!("{name}.log")))?;
        let child = Command::new(binary)
            .args(args)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .with_context(|| format!("starting {}", binary.display()))?;
        self.0.push((name.to_string(), child));
        Ok(())
    }

    /// Fails naming the process if any has exited.
    fn check_alive(&mut self, logs: &Path) -> anyhow::Result<()> {
        for (name, child) in &mut self.0 {
            if let Some(status) = child.try_wait()? {
                bail!(
                    "{name} exited with {status}; see {}",
                    logs.join(format!("{name}.log")).display()
                );
            }
        }
        Ok(())
    }
}

/// The services running on threads of this process; dropping it asks them to stop and waits for
/// them (each checkpoints on the way out, as on SIGTERM).
struct Services {
    shutdown: Shutdown,
    threads: Vec<(String, std::thread::JoinHandle<anyhow::Result<()>>)>,
}

impl Services {
    fn new() -> Self {
        Self {
            shutdown: Shutdown::manual(),
            threads: Vec::new(),
        }
    }

    /// Runs `serve` on a thread named `name`, its log lines in `<logs>/<name>.log`.
    fn start(
        &mut self,
        name: &str,
        logs: &Path,
        serve: impl FnOnce(&Shutdown) -> anyhow::Result<()> + Send + 'static,
    ) -> anyhow::Result<()> {
        let log = std::fs::File::create(logs.join(format!("{name}.log")))?;
        let shutdown = self.shutdown.clone();
        let thread = std::thread::Builder::new()
            .name(name.to_string())
            .spawn(move || {
                let subscriber = tracing_subscriber::fmt()
                    .with_env_filter(wsc_node::log_filter())
                    .with_writer(std::sync::Mutex::new(log))
                    .with_ansi(false)
                    .finish();
                tracing::subscriber::with_default(subscriber, || serve(&shutdown))
            })
            .with_context(|| format!("starting the {name} thread"))?;
        self.threads.push((name.to_string(), thread));
        Ok(())
    }

    /// Fails with a service's own error if any has stopped.
    fn check_running(&mut self, logs: &Path) -> anyhow::Result<()> {
        let Some(i) = self.threads.iter().position(|(_, t)| t.is_finished()) else {
            return Ok(());
        };
        let (name, thread) = self.threads.swap_remove(i);
        let log = logs.join(format!("{name}.log"));
        match thread.join() {
            Ok(Ok(())) => bail!("the {name} stopped early; see {}", log.display()),
            Ok(Err(e)) => Err(e.context(format!("the {name} failed; see {}", log.display()))),
            Err(_) => bail!("the {name} panicked; see {}", log.display()),
        }
    }
}

impl Drop for Services {
    fn drop(&mut self) {
        self.shutdown.request();
        // The learner before the replay, as compose stops them.
        for (name, thread) in self.threads.drain(..).rev() {
            match thread.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => eprintln!("{name}: {e:#}"),
                Err(_) => eprintln!("{name} panicked"),
            }
        }
    }
}

/// When `id`'s latest record of `role` was made, and `read` of it.
fn value<S>(
    watcher: &StatsWatcher,
    role: Role,
    id: &str,
    read: impl Fn(&StatsRecord) -> Option<S>,
) -> Option<(f64, S)> {
    let r = watcher.latest(role, id)?;
    Some((r.unix_time, read(&r)?))
}

fn updates(r: &StatsRecord) -> Option<u64> {
    Some(r.learner()?.updates)
}

fn inserted(r: &StatsRecord) -> Option<u64> {
    Some(r.replay()?.inserted_transitions)
}

struct Measured {
    env_steps_per_s: f64,
    updates_per_s: f64,
    env_steps: f64,
    updates: f64,
    /// The learner's CPU per update in the loop (its update thread, the OpenMP workers it started, and
    /// its prefetch thread that decodes the replies), and the same update alone (below).
    learner_cpu_ms: f64,
    standalone: Standalone,
}

impl Measured {
    /// The learner's CPU per update in the loop over the same update's alone (issue 25's bound).
    fn loop_over_alone(&self) -> f64 {
        self.learner_cpu_ms / self.standalone.cpu_ms
    }
}

/// Updates timed after the loop has stopped, on a batch the replay served in the loop.
const STANDALONE_UPDATES: usize = 100;

/// One update alone in this process, with the learner's batch, configuration and torch threads:
/// decoding the reply, building the tensors and the SAC step, as `wsc bench sac` times it.
struct Standalone {
    cpu_ms: f64,
    wall_ms: f64,
    /// The intra-op threads it ran on: the learner's (torch keeps the last count set process-wide).
    threads: i32,
}

/// Times [`STANDALONE_UPDATES`] updates of a fresh learner on `reply` (an encoded batch) on a thread of
/// its own, so that its OpenMP workers are counted by name like the learner's.
fn standalone_update(
    reply: Vec<u8>,
    sac: SacConfig,
    device: wsc_config::device::DeviceChoice,
) -> anyhow::Result<Standalone> {
    let device = wsc_models::device::resolve(device, "device in [learner]")?;
    let thread = std::thread::Builder::new()
        .name("standalone".into())
        .spawn(move || -> anyhow::Result<Standalone> {
            let first = decode_batch(&reply)?;
            let inputs = i64::from(first.latent_dim + first.goal_dim);
            let mut learner = Sac::on(device, inputs, i64::from(first.action_dim), sac, 0)?;
            let mut update = || -> anyhow::Result<()> {
                let batch = decode_batch(&reply)?;
                learner.update(&wsc_learner::batch::to_tensors(&batch))?;
                Ok(())
            };
            for _ in 0..WARMUP {
                update()?;
            }
            let (cpu0, wall0) = (thread_cpu::cpu_time(&["standalone"])?, Instant::now());
            for _ in 0..STANDALONE_UPDATES {
                update()?;
            }
            let cpu = thread_cpu::cpu_time(&["standalone"])? - cpu0;
            let per = |d: Duration| d.as_secs_f64() * 1000.0 / STANDALONE_UPDATES as f64;
            Ok(Standalone {
                cpu_ms: per(cpu),
                wall_ms: per(wall0.elapsed()),
                threads: tch::get_num_threads(),
            })
        })
        .context("starting the standalone update thread")?;
    thread
        .join()
        .map_err(|_| anyhow::anyhow!("the standalone update panicked"))?
}

/// One batch from the replay, as the learner asks for it, still encoded.
fn one_batch(session: &Session, topics: &Topics, run: &RunConfig) -> anyhow::Result<Vec<u8>> {
    let request = SampleRequest {
        batch_size: run.learner.batch_size,
        kind: run.method,
        with_images: false,
    };
    for _ in 0..20 {
        let answer = ask::<SampleReply>(
            session,
            &topics.sample(),
            Some(request.encode()),
            Duration::from_secs(10),
        );
        match answer {
            Answer::Reply(reply @ SampleReply::Batch(_)) => return Ok(reply.encode()),
            Answer::Reply(SampleReply::Refused { reason }) => {
                bail!("the replay refused the benchmark's sample request: {reason}")
            }
            // The limiter may hold samples back for a moment while the actors catch up.
            _ => std::thread::sleep(Duration::from_millis(250)),
        }
    }
    bail!("the replay served no batch for the standalone update in 5 s of asking")
}

fn measure_one(
    args: &Args,
    run_config: &RunConfig,
    actors: usize,
    bin: &Path,
) -> anyhow::Result<Measured> {
    let root = args.out.join(format!("actors-{actors}"));
    let _ = std::fs::remove_dir_all(&root);
    let logs = root.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let (port, endpoint) = super::loopback::loopback_endpoint()?;
    let run = format!("bench-e2e-{actors}");
    let s = |p: &Path| p.display().to_string();
    let p1 = &args.phase1;
    // The loop as its PyTorch peer runs it: with the phase-1 VAE fixed (the online VAE's cost is
    // `wsc bench vae`'s), whatever the run file says.
    let run_config = &RunConfig {
        vae: wsc_config::vae::OnlineVaeConfig {
            online: wsc_config::vae::OnlineChoice::Set(false),
            ..run_config.vae.clone()
        },
        ..run_config.clone()
    };
    let config_path = root.join("run.toml");
    std::fs::write(&config_path, run_config.to_toml())
        .with_context(|| format!("writing {}", config_path.display()))?;
    let common = |extra: &[String]| -> Vec<String> {
        let mut v: Vec<String> = vec![
            "--run".into(),
            run.clone(),
            "--env".into(),
            args.task.clone(),
            "--config".into(),
            s(&config_path),
            "--connect".into(),
            endpoint.clone(),
            "--insecure".into(),
        ];
        v.extend_from_slice(extra);
        v
    };

    let mut procs = Processes(Vec::new());
    procs.spawn(
        "router",
        &bin.join("wsc"),
        &[
            "router".into(),
            "--insecure".into(),
            "--listen".into(),
            endpoint.clone(),
        ],
        &logs,
    )?;
    super::loopback::wait_for_router(port)?;
    let session = NetworkArgs::insecure_client_of(&endpoint).open(Mode::Client)?;
    let topics = Topics::new(&run)?;
    let watcher = StatsWatcher::subscribe(&session, Some(&topics))?;

    let mut services = Services::new();
    let network = NetworkArgs::insecure_client_of(&endpoint);
    let replay = ReplayOptions {
        run: run.clone(),
        task: args.task.clone(),
        state_dir: root.join("replay"),
        id: "replay".into(),
        method: run_config.method,
        latent_dim: Some(wsc_models::vae::read_info(&p1.join("vae"))?.latents as u32),
        replay: run_config.replay.clone(),
        skewfit_dr: run_config.skewfit_dr.clone(),
        online_vae: None,
        network: network.clone(),
    };
    services.start("replay", &logs, move |shutdown| {
        wsc_replay::service::serve(&replay, shutdown)
    })?;
    let learner = LearnerOptions {
        run: run.clone(),
        task: args.task.clone(),
        vae: p1.join("vae"),
        out: root.join("learner"),
        method: run_config.method,
        learner: run_config.learner.clone(),
        sac: run_config.sac.clone(),
        budget: None,
        max_updates: None,
        id: "learner".into(),
        network,
    };
    services.start("learner", &logs, move |shutdown| {
        wsc_learner::service::serve(&learner, shutdown)
    })?;
    for i in 0..actors {
        let id = format!("actor-{i}");
        procs.spawn(
            &id,
            &bin.join("wsc-actor"),
            &common(&[
                "--id".into(),
                id.clone(),
                "--disentangle".into(),
                s(&p1.join("disentangle")),
                "--vae".into(),
                s(&p1.join("vae")),
                "--goals".into(),
                s(&p1.join("data/eval.npz")),
                "--state-dir".into(),
                s(&root.join("actors")),
            ]),
            &logs,
        )?;
    }

    eprintln!(
        "{actors} actor(s): warming up (the replay's min_size), then {:.0} s settling",
        args.settle_s
    );
    let warm_deadline = Instant::now() + Duration::from_secs(900);
    while value(&watcher, Role::Learner, "learner", updates).is_none_or(|(_, u)| u < 1) {
        procs.check_alive(&logs)?;
        services.check_running(&logs)?;
        if Instant::now() > warm_deadline {
            bail!(
                "no learner update within 15 minutes; see {}",
                logs.display()
            );
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    std::thread::sleep(Duration::from_secs_f64(args.settle_s));
    procs.check_alive(&logs)?;
    services.check_running(&logs)?;
    let read = || -> anyhow::Result<((f64, u64), (f64, u64))> {
        Ok((
            value(&watcher, Role::Replay, "replay", inserted).context("no replay stats")?,
            value(&watcher, Role::Learner, "learner", updates).context("no learner stats")?,
        ))
    };
    const LEARNER_THREADS: [&str; 2] = ["learner", "prefetch"];
    let (i0, u0) = read()?;
    let cpu0 = thread_cpu::cpu_time(&LEARNER_THREADS)?;
    eprintln!("{actors} actor(s): measuring for {:.0} s", args.seconds);
    std::thread::sleep(Duration::from_secs_f64(args.seconds));
    procs.check_alive(&logs)?;
    services.check_running(&logs)?;
    let (i1, u1) = read()?;
    let learner_cpu = thread_cpu::cpu_time(&LEARNER_THREADS)? - cpu0;
    let reply = one_batch(&session, &topics, run_config)?;
    let rate = |(t0, v0): (f64, u64), (t1, v1): (f64, u64)| {
        if t1 > t0 {
            v1.saturating_sub(v0) as f64 / (t1 - t0)
        } else {
            f64::NAN
        }
    };
    // Actors first, then the services, the router last, as compose stops them.
    let (actor_procs, router) = procs.split_router();
    drop(actor_procs);
    drop(services);
    drop(router);
    wsc_node::network::close(session);
    eprintln!(
        "{actors} actor(s): timing {STANDALONE_UPDATES} updates alone on a batch from the loop"
    );
    let standalone = standalone_update(reply, run_config.sac.clone(), run_config.learner.device)?;
    let updates_per_s = rate(u0, u1);
    Ok(Measured {
        env_steps_per_s: rate(i0, i1),
        updates_per_s,
        env_steps: i1.1.saturating_sub(i0.1) as f64,
        updates: u1.1.saturating_sub(u0.1) as f64,
        // Updates in the CPU window from the learner's own rate: the stats' clock and this one
        // differ by at most a stats interval.
        learner_cpu_ms: learner_cpu.as_secs_f64() * 1000.0 / (updates_per_s * args.seconds),
        standalone,
    })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    // The learner and the replay run here with sleeping OpenMP workers, as their own binaries do
    // (`wsc_models::openmp`); the PyTorch peer keeps its users' default.
    wsc_models::openmp::warn_if_still_spinning(wsc_models::openmp::wait_passively());
    if args.actors.is_empty() || args.actors.contains(&0) || args.seconds <= 0.0 {
        bail!("--actors needs positive counts and --seconds a positive window");
    }
    for need in [
        "disentangle/z_range.json",
        "vae/model.json",
        "data/eval.npz",
    ] {
        if !args.phase1.join(need).exists() {
            bail!(
                "{} is missing: --phase1 must be a folder with disentangle/, vae/ and data/eval.npz \
                 (deploy/compose up leaves one in runs/phase1/)",
                args.phase1.join(need).display()
            );
        }
    }
    let run_config = RunConfig::load(Some(&args.config))?;
    let exe = std::env::current_exe().context("locating the wsc binary")?;
    let bin = exe.parent().context("the wsc binary has no folder")?;
    if !bin.join("wsc-actor").exists() {
        bail!(
            "{} is missing: build with `cargo build --workspace --bins`",
            bin.join("wsc-actor").display()
        );
    }
    if args.rounds == 0 {
        bail!("--rounds must be at least 1");
    }
    let peer_threads = if args.peer_threads.is_empty() {
        vec![wsc_models::openmp::default_intra_op_threads() as usize]
    } else {
        args.peer_threads.clone()
    };
    let mut rounds = Vec::new();
    for round in 1..=args.rounds {
        if args.rounds > 1 {
            eprintln!("round {round} of {}", args.rounds);
        }
        // Even rounds time the PyTorch loop first, so neither side always runs later in a drift.
        let peers_first = round % 2 == 0;
        let mut peers = Vec::new();
        let time_peers = |peers: &mut Vec<Peer>| -> anyhow::Result<()> {
            if !args.baseline.skip {
                for &t in &peer_threads {
                    peers.push(run_peer(&args, &run_config, t)?);
                }
            }
            Ok(())
        };
        if peers_first {
            time_peers(&mut peers)?;
        }
        let mut rows = Vec::new();
        for &n in &args.actors {
            rows.push((n, measure_one(&args, &run_config, n, bin)?));
        }
        if !peers_first {
            time_peers(&mut peers)?;
        }
        rounds.push(Round { rows, peers });
    }
    println!(
        "end to end: router + replay + learner + N actor processes ({}), {} config {}, {:.0} s window \
         after warm-up and {:.0} s settling, OpenMP wait policy {}",
        args.task,
        bin.file_name().map(|b| b.to_string_lossy()).unwrap_or_default(),
        args.config.display(),
        args.seconds,
        args.settle_s,
        wsc_models::openmp::wait_policy()
    );
    println!(
        "{:>5} {:>6} {:>12} {:>12} {:>10} {:>10} {:>16} {:>14} {:>14} {:>9}",
        "round",
        "actors",
        "env steps/s",
        "updates/s",
        "env steps",
        "updates",
        "vs PyTorch loop",
        "learner CPU ms",
        "alone CPU ms",
        "loop/alone"
    );
    for (i, round) in rounds.iter().enumerate() {
        for (n, m) in &round.rows {
            let versus = round
                .versus(m)
                .map_or("-".to_string(), |r| format!("{r:.2}x"));
            println!(
                "{:>5} {n:>6} {:>12.1} {:>12.1} {:>10.0} {:>10.0} {versus:>16} {:>14.1} {:>14.1} {:>8.2}x",
                i + 1,
                m.env_steps_per_s,
                m.updates_per_s,
                m.env_steps,
                m.updates,
                m.learner_cpu_ms,
                m.standalone.cpu_ms,
                m.loop_over_alone()
            );
        }
    }
    for (i, round) in rounds.iter().enumerate() {
        for p in &round.peers {
            println!(
                "round {}: the same loop as one PyTorch process (bench/e2e_loop.py, {} torch threads): \
                 {:.1} env steps/s, {:.1} updates/s",
                i + 1,
                p.threads,
                p.env_steps_per_s,
                p.updates_per_s
            );
        }
    }
    if args.baseline.skip {
        println!("the PyTorch loop was skipped (--no-baseline)");
    } else {
        println!(
            "\"vs PyTorch loop\" is wsc's env steps/s over the fastest PyTorch loop's of the same round"
        );
    }
    if args.rounds > 1 {
        for &n in &args.actors {
            let measured: Vec<(&Round, &Measured)> = rounds
                .iter()
                .flat_map(|r| {
                    r.rows
                        .iter()
                        .filter(|(k, _)| *k == n)
                        .map(move |(_, m)| (r, m))
                })
                .collect();
            let versus: Vec<f64> = measured.iter().filter_map(|(r, m)| r.versus(m)).collect();
            let loop_alone: Vec<f64> = measured.iter().map(|(_, m)| m.loop_over_alone()).collect();
            println!(
                "{n} actor(s), median over {} rounds: {} against the PyTorch loop, learner CPU in \
                 the loop {:.2}x alone ({})",
                args.rounds,
                spread(&versus),
                wsc_models::metrics::median(&mut loop_alone.clone()),
                loop_alone
                    .iter()
                    .map(|x| format!("{x:.2}x"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
    }
    let standalone: Vec<String> = rounds
        .iter()
        .flat_map(|r| &r.rows)
        .map(|(n, m)| {
            format!(
                "{:.1} ms on {} torch thread(s) with {n} actor(s)",
                m.standalone.wall_ms, m.standalone.threads
            )
        })
        .collect();
    println!(
        "learner CPU ms: CPU per update of the learner's update thread, its OpenMP workers and its \
         prefetch thread in the window; alone: the same update ({STANDALONE_UPDATES} of them, decode \
         included) on a batch the replay served, after the loop stopped, with the same threads \
         (wall-clock {})",
        standalone.join(", ")
    );
    Ok(ExitCode::SUCCESS)
}
