//! `wsc monitor [--run R] [--once]`: a live table of every process of a run, from the stats topics
//! (JSON) and the liveliness tokens. `--once` prints one snapshot for scripts.

use std::collections::{BTreeMap, BTreeSet};
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use wsc_node::network::NetworkArgs;
use wsc_node::shutdown::Shutdown;
use wsc_proto::stats::StatsRecord;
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

/// `(run, role, id)` of a key `wsc/<run>/stats/<role>/<id>` or `wsc/<run>/alive/<role>/<id>`.
fn parse_key(key: &str) -> Option<(String, String, String)> {
    let parts: Vec<&str> = key.split('/').collect();
    match parts.as_slice() {
        ["wsc", run, "stats" | "alive", role, id] => {
            Some((run.to_string(), role.to_string(), id.to_string()))
        }
        _ => None,
    }
}

type Latest = Arc<Mutex<BTreeMap<(String, String, String), (Instant, StatsRecord)>>>;

fn alive(session: &Session, run: Option<&str>) -> BTreeSet<(String, String, String)> {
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
                if let Some(k) = parse_key(sample.key_expr().as_str()) {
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

/// The table for the records seen and the tokens alive.
fn table(
    latest: &BTreeMap<(String, String, String), (Instant, StatsRecord)>,
    alive: &BTreeSet<(String, String, String)>,
) -> String {
    let learner_version: BTreeMap<&str, f64> = latest
        .iter()
        .filter(|((_, role, _), _)| role == "learner")
        .filter_map(|((run, _, _), (_, r))| Some((run.as_str(), *r.values.get("policy_version")?)))
        .collect();
    let keys: BTreeSet<&(String, String, String)> = latest.keys().chain(alive.iter()).collect();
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
        "bad",
    ];
    let mut rows: Vec<Vec<String>> = vec![header.iter().map(|s| s.to_string()).collect()];
    for key in keys {
        let (run, role, id) = key;
        let record = latest.get(key);
        let get = |k: &str| record.and_then(|(_, r)| r.values.get(k).copied());
        let (rate, version, lag, limiter, loss, alpha, distance) = match role.as_str() {
            "actor" => {
                let version = get("policy_version");
                let lag = match (learner_version.get(run.as_str()), version) {
                    (Some(l), Some(v)) if v >= 0.0 => Some(l - v),
                    _ => None,
                };
                (
                    format!("{} steps", fmt(get("env_steps_per_s"), 1)),
                    fmt(version, 0),
                    fmt(lag, 0),
                    "-".into(),
                    "-".into(),
                    "-".into(),
                    fmt(get("eval_final_distance"), 4),
                )
            }
            "replay" => {
                let limiter = match (get("limiter_insert_blocked"), get("limiter_sample_blocked")) {
                    (Some(i), _) if i > 0.0 => "inserts wait".to_string(),
                    (_, Some(s)) if s > 0.0 => "samples wait".to_string(),
                    (Some(_), Some(_)) => "flowing".to_string(),
                    _ => "-".to_string(),
                };
                (
                    format!(
                        "{} in, {} out",
                        fmt(get("inserts_per_s"), 0),
                        fmt(get("samples_per_s"), 0)
                    ),
                    fmt(get("learner_version"), 0),
                    format!(
                        "{}..{}",
                        fmt(get("policy_lag_min"), 0),
                        fmt(get("policy_lag_max"), 0)
                    ),
                    format!("{limiter} ({} stored)", fmt(get("stored_transitions"), 0)),
                    "-".into(),
                    "-".into(),
                    "-".into(),
                )
            }
            "learner" => (
                format!("{} updates", fmt(get("updates_per_s"), 1)),
                fmt(get("policy_version"), 0),
                "-".into(),
                "-".into(),
                format!(
                    "q {} pi {}",
                    fmt(get("q1_loss"), 4),
                    fmt(get("policy_loss"), 3)
                ),
                fmt(get("alpha"), 4),
                "-".into(),
            ),
            _ => Default::default(),
        };
        rows.push(vec![
            run.clone(),
            role.clone(),
            id.clone(),
            if alive.contains(key) { "yes" } else { "no" }.into(),
            record.map_or("-".into(), |(t, _)| {
                format!("{:.0}", t.elapsed().as_secs_f64())
            }),
            rate,
            version,
            lag,
            limiter,
            loss,
            alpha,
            distance,
            fmt(get("bad_messages"), 0),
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

/// The snapshot for scripts: one JSON object per line.
fn as_json(
    latest: &BTreeMap<(String, String, String), (Instant, StatsRecord)>,
    alive: &BTreeSet<(String, String, String)>,
) -> String {
    let keys: BTreeSet<&(String, String, String)> = latest.keys().chain(alive.iter()).collect();
    let mut out = String::new();
    for key in keys {
        let (run, role, id) = key;
        let record = latest.get(key);
        let line = serde_json::json!({
            "run": run,
            "role": role,
            "id": id,
            "alive": alive.contains(key),
            "age_s": record.map(|(t, _)| t.elapsed().as_secs_f64()),
            "values": record.map(|(_, r)| &r.values),
        });
        out.push_str(&line.to_string());
        out.push('\n');
    }
    out
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(run) = &args.run {
        wsc_proto::topics::Topics::new(run)?;
    }
    let session = args.network.open("client")?;
    let latest: Latest = Arc::new(Mutex::new(BTreeMap::new()));
    let sink = latest.clone();
    let key = format!("wsc/{}/stats/**", args.run.as_deref().unwrap_or("*"));
    let _subscriber = session
        .declare_subscriber(key.clone())
        .callback(move |sample| {
            let Some(k) = parse_key(sample.key_expr().as_str()) else {
                return;
            };
            if let Ok(r) = StatsRecord::from_json(&sample.payload().to_bytes()) {
                if let Ok(mut l) = sink.lock() {
                    l.insert(k, (Instant::now(), r));
                }
            }
        })
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {key}: {e}"))?;
    let shutdown = Shutdown::install()?;
    shutdown.sleep(Duration::from_secs_f64(args.window.max(0.0)));
    loop {
        let alive = alive(&session, args.run.as_deref());
        let snapshot = latest.lock().map(|l| l.clone()).unwrap_or_default();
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
