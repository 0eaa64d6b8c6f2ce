//! `wsc monitor [--run R] [--once]`: a live table of every process of a run, from the stats topics
//! (JSON) and the liveliness tokens. `--once` prints one snapshot for scripts.

use std::collections::{BTreeMap, BTreeSet};
use std::process::ExitCode;
use std::time::Duration;

use wsc_node::network::{Mode, NetworkArgs};
use wsc_node::shutdown::Shutdown;
use wsc_node::stats::{Seen, StatsWatcher};
use wsc_proto::stats::RoleStats;
use wsc_proto::topics::{ProcessKey, Topics};
use zenoh::{Session, Wait};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run to watch; without it every run on the network is shown.
    #[arg(long)]
    run: Option<String>,
    /// Print one snapshot and exit (after listening for --window seconds).
    #[arg(long)]
    once: bool,
    /// With --once: print the snapshot as JSON (one object per process: run, role, id, alive, values).
    #[arg(long, requires = "once")]
    json: bool,
    /// Seconds to listen before a snapshot (stats arrive every 2 s by default).
    #[arg(long, default_value_t = 3.0)]
    window: f64,
    /// Seconds between refreshes of the live table.
    #[arg(long, default_value_t = 2.0)]
    refresh: f64,
    #[command(flatten)]
    network: NetworkArgs,
}

fn alive(session: &Session, run: Option<&str>) -> BTreeSet<ProcessKey> {
    let key = format!("wsc/{}/alive/**", run.unwrap_or("*"));
    let mut out = BTreeSet::new();
    if let Ok(replies) = session
        .liveliness()
        .get(key)
        .timeout(Duration::from_secs(2))
        .wait()
    {
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                if let Some(k) = ProcessKey::parse(sample.key_expr().as_str(), "alive") {
                    out.insert(k);
                }
            }
        }
    }
    out
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "-".into(),
    }
}

fn int(v: Option<u64>) -> String {
    v.map_or_else(|| "-".into(), |v| v.to_string())
}

/// One row's cells after the process columns.
struct Cells {
    rate: String,
    version: String,
    lag: String,
    limiter: String,
    loss: String,
    alpha: String,
    distance: String,
    /// The observation VAE version in use (trained online by the replay server).
    vae: String,
    bad: String,
}

impl Cells {
    /// A row without a record (a liveliness token only): a dash in every cell.
    fn empty() -> Self {
        let [rate, version, lag, limiter, loss, alpha, distance, vae, bad] =
            ["-"; 9].map(String::from);
        Self {
            rate,
            version,
            lag,
            limiter,
            loss,
            alpha,
            distance,
            vae,
            bad,
        }
    }

    fn of(stats: &RoleStats, learner_version: Option<u64>) -> Self {
        match stats {
            RoleStats::Actor(a) => Cells {
                rate: format!("{} steps", fmt(Some(a.env_steps_per_s), 1)),
                version: int(a.policy_version),
                lag: match (learner_version, a.policy_version) {
                    (Some(l), Some(v)) => l.saturating_sub(v).to_string(),
                    _ => "-".into(),
                },
                distance: fmt(a.last_eval_final_distance, 4),
                vae: a.vae_version.to_string(),
                bad: a.bad_messages.to_string(),
                ..Cells::empty()
            },
            RoleStats::Replay(r) => {
                let limiter = if r.inserts_blocked {
                    "inserts wait"
                } else if r.samples_blocked {
                    "samples wait"
                } else {
                    "flowing"
                };
                Cells {
                    rate: format!(
                        "{} in, {} out",
                        fmt(r.inserts_per_s, 0),
                        fmt(r.samples_per_s, 0)
                    ),
                    version: r.learner_version.to_string(),
                    lag: r
                        .policy_lag
                        .map_or("-".into(), |l| format!("{}..{}", l.min, l.max)),
                    limiter: format!("{limiter} ({} stored)", r.stored_transitions),
                    vae: r.vae.as_deref().map_or("-".into(), |v| {
                        let mut cell =
                            format!("{} ({} batches", v.served_version, v.trained_batches);
                        if v.newest_version > v.served_version {
                            cell += &format!(", {} re-encoding", v.newest_version);
                        }
                        if let Some(round) = v.last_round {
                            cell += &format!(", kl {:.2}", round.kl);
                            if let Some(mse) = round.factor_mse {
                                cell += &format!(", factor mse {mse:.3}");
                            }
                        }
                        // Skew-Fit: 1 is uniform over the scored images.
                        if let Some(skew) = v.skew {
                            cell += &format!(", skew H {:.3}", skew.normalized_entropy);
                        }
                        cell + ")"
                    }),
                    bad: r.bad_messages.to_string(),
                    ..Cells::empty()
                }
            }
            RoleStats::Learner(l) => Cells {
                rate: format!("{} updates", fmt(l.updates_per_s, 1)),
                version: l.policy_version.to_string(),
                loss: format!(
                    "q {} pi {}",
                    fmt(l.losses.map(|x| x.q1), 4),
                    fmt(l.losses.map(|x| x.policy), 3)
                ),
                alpha: fmt(Some(l.alpha), 4),
                vae: match (l.batch_vae_version, l.batch_vae_age) {
                    (Some(v), Some(age)) => format!("{v} (age {age})"),
                    _ => "-".into(),
                },
                bad: l.bad_messages.to_string(),
                ..Cells::empty()
            },
        }
    }
}

/// The table for the records seen and the tokens alive.
fn table(latest: &BTreeMap<ProcessKey, Seen>, alive: &BTreeSet<ProcessKey>) -> String {
    let learner_version: BTreeMap<&str, u64> = latest
        .iter()
        .filter_map(|(k, seen)| Some((k.run.as_str(), seen.record.learner()?.policy_version)))
        .collect();
    let keys: BTreeSet<&ProcessKey> = latest.keys().chain(alive.iter()).collect();
    let header = [
        "run",
        "role",
        "id",
        "alive",
        "age_s",
        "rate/s",
        "version",
        "lag",
        "limiter",
        "loss",
        "alpha",
        "goal_dist",
        "vae",
        "bad",
    ];
    let mut rows: Vec<Vec<String>> = vec![header.iter().map(|s| s.to_string()).collect()];
    for key in keys {
        let seen = latest.get(key);
        let cells = seen.map_or_else(Cells::empty, |s| {
            Cells::of(
                &s.record.stats,
                learner_version.get(key.run.as_str()).copied(),
            )
        });
        rows.push(vec![
            key.run.clone(),
            key.role.to_string(),
            key.id.clone(),
            if alive.contains(key) { "yes" } else { "no" }.into(),
            seen.map_or("-".into(), |s| {
                format!("{:.0}", s.received.elapsed().as_secs_f64())
            }),
            cells.rate,
            cells.version,
            cells.lag,
            cells.limiter,
            cells.loss,
            cells.alpha,
            cells.distance,
            cells.vae,
            cells.bad,
        ]);
    }
    let widths: Vec<usize> = (0..header.len())
        .map(|c| rows.iter().map(|r| r[c].len()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for row in rows {
        let line: Vec<String> = row
            .iter()
            .zip(&widths)
            .map(|(cell, w)| format!("{cell:<w$}"))
            .collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
    }
    out
}

/// The snapshot for scripts: one JSON object per line, `values` being the role's stats record values.
fn as_json(latest: &BTreeMap<ProcessKey, Seen>, alive: &BTreeSet<ProcessKey>) -> String {
    let keys: BTreeSet<&ProcessKey> = latest.keys().chain(alive.iter()).collect();
    let mut out = String::new();
    for key in keys {
        let seen = latest.get(key);
        let values = seen.map(|s| match &s.record.stats {
            RoleStats::Actor(a) => serde_json::to_value(a),
            RoleStats::Replay(r) => serde_json::to_value(r),
            RoleStats::Learner(l) => serde_json::to_value(l),
        });
        let line = serde_json::json!({
            "run": key.run,
            "role": key.role.to_string(),
            "id": key.id,
            "alive": alive.contains(key),
            "age_s": seen.map(|s| s.received.elapsed().as_secs_f64()),
            "values": values.and_then(Result::ok),
        });
        out.push_str(&line.to_string());
        out.push('\n');
    }
    out
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let topics = args.run.as_deref().map(Topics::new).transpose()?;
    let session = args.network.open(Mode::Client)?;
    let key = format!("wsc/{}/stats/**", args.run.as_deref().unwrap_or("*"));
    let watcher = StatsWatcher::subscribe(&session, topics.as_ref())?;
    let shutdown = Shutdown::install()?;
    shutdown.sleep(Duration::from_secs_f64(args.window.max(0.0)));
    loop {
        let alive = alive(&session, args.run.as_deref());
        let snapshot = watcher.snapshot();
        let text = if args.json {
            as_json(&snapshot, &alive)
        } else {
            table(&snapshot, &alive)
        };
        if args.once {
            print!("{text}");
            if snapshot.is_empty() && alive.is_empty() {
                eprintln!("wsc monitor: no stats and no live process seen on {key}");
                return Ok(ExitCode::FAILURE);
            }
            return Ok(ExitCode::SUCCESS);
        }
        // Clear the screen and redraw.
        print!("\x1b[2J\x1b[H{text}");
        if !shutdown.sleep(Duration::from_secs_f64(args.refresh.max(0.2))) {
            return Ok(ExitCode::SUCCESS);
        }
    }
}
