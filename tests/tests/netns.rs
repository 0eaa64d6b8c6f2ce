//! Actors on "another machine": the replay, learner and main router run in one network namespace, an
//! edge router and an actor in another, joined only by a veth pair with link-local addresses
//! (169.254.0.0/16), so nothing leaves this machine. Episodes must flow one way and weights the other,
//! through the router-per-machine topology of `deploy/zenoh/`, secured as compose secures it: the main
//! machine's processes hold the run's certificates, the other machine a bundle (`wsc credentials
//! bundle`) whose edge identity its router and actor share, and every link is mutual TLS, the one
//! between the machines included.

use std::process::Command;
use std::time::Duration;

use wsc_proto::stats::{ActorStats, ReplayStats};

use wsc_tests::{free_port, wait_until, workspace_binary, Phase1, Process};

const CONFIG: &str = r#"
[sac]
hidden = [32, 32]
[replay]
stats_every_s = 0.5
[replay.limiter]
samples_per_insert = 4.0
min_size = 100
tolerance_steps = 200.0
max_batch = 32
[learner]
batch_size = 32
publish_every = 5
stats_every_s = 0.5
[actor]
eval_every = 0
stats_every_s = 0.5
"#;

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("running ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// Two namespaces and a veth pair between them; removed on drop.
struct Namespaces {
    main: String,
    edge: String,
}

impl Namespaces {
    fn create(tag: u32) -> Result<(Self, String, String), String> {
        let ns = Self {
            main: format!("wsc-main-{tag}"),
            edge: format!("wsc-edge-{tag}"),
        };
        let (va, vb) = (format!("wscm{tag}"), format!("wsce{tag}"));
        let octet = 1 + tag % 250;
        let (a, b) = (format!("169.254.{octet}.1"), format!("169.254.{octet}.2"));
        ip(&["netns", "add", &ns.main])?;
        ip(&["netns", "add", &ns.edge])?;
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])?;
        ip(&["link", "set", &va, "netns", &ns.main])?;
        ip(&["link", "set", &vb, "netns", &ns.edge])?;
        for (n, dev, addr) in [(&ns.main, &va, &a), (&ns.edge, &vb, &b)] {
            ip(&["-n", n, "addr", "add", &format!("{addr}/30"), "dev", dev])?;
            ip(&["-n", n, "link", "set", dev, "up"])?;
            ip(&["-n", n, "link", "set", "lo", "up"])?;
        }
        Ok((ns, a, b))
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth pair, and with it the other end.
        let _ = ip(&["netns", "del", &self.main]);
        let _ = ip(&["netns", "del", &self.edge]);
    }
}

#[test]
fn actors_in_another_namespace_join_the_run_through_their_router() {
    let tag = std::process::id() % 10_000;
    let (ns, main_addr, _) = match Namespaces::create(tag) {
        Ok(x) => x,
        Err(e) => {
            eprintln!(
                "SKIPPED: cannot create network namespaces here ({e}); needs root and iproute2"
            );
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let p1 = Phase1::make(&dir.path().join("phase1"));
    let config = dir.path().join("run.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let config = config.to_str().unwrap().to_string();
    let logs = dir.path();
    let port = free_port();
    let main_endpoint = format!("tls/{main_addr}:{port}");
    let edge_endpoint = format!("tls/127.0.0.1:{}", free_port());
    let repo = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let path = |p: &str| dir.path().join(p).to_str().unwrap().to_string();

    let credentials = path("credentials");
    let bundle = path("bundle-far");
    wsc_tests::wsc(&[
        "credentials",
        "init",
        "--dir",
        &credentials,
        "--run",
        "netns",
        "--host",
        &main_addr,
    ]);
    wsc_tests::wsc(&[
        "credentials",
        "bundle",
        "--dir",
        &credentials,
        "--machine",
        "far",
        "--out",
        &bundle,
    ]);
    let identity = |dir: &str, name: &str| s(&["--credentials", &format!("{dir}/{name}")]);

    let main = Some(ns.main.as_str());
    let edge = Some(ns.edge.as_str());
    let _router = Process::spawn_in(
        main,
        "router-main",
        "wsc",
        &s(&[
            "router",
            "--zenoh-config",
            &format!("{repo}/deploy/zenoh/router-main.json5"),
            "--listen",
            &main_endpoint,
            "--credentials",
            &format!("{credentials}/router"),
        ]),
        logs,
    );
    let net = |endpoint: &str| s(&["--run", "netns", "--connect", endpoint]);
    let mut replay_args = net(&main_endpoint);
    replay_args.extend(s(&["--config", &config, "--state-dir", &path("replay")]));
    // The VAE trained online, as compose runs it: its versions reach the far actors through their
    // edge router.
    replay_args.extend(s(&["--vae", p1.vae.to_str().unwrap()]));
    replay_args.extend(identity(&credentials, "replay"));
    let _replay = Process::spawn_in(main, "replay", "wsc-replay", &replay_args, logs);
    let mut learner_args = net(&main_endpoint);
    learner_args.extend(s(&[
        "--config",
        &config,
        "--vae",
        p1.vae.to_str().unwrap(),
        "--out",
        &path("learner"),
    ]));
    learner_args.extend(identity(&credentials, "learner"));
    let _learner = Process::spawn_in(main, "learner", "wsc-learner", &learner_args, logs);

    let _edge_router = Process::spawn_in(
        edge,
        "router-edge",
        "wsc",
        &s(&[
            "router",
            "--zenoh-config",
            &format!("{repo}/deploy/zenoh/router-edge.json5"),
            "--listen",
            &edge_endpoint,
            "--connect",
            &main_endpoint,
            "--credentials",
            &format!("{bundle}/edge.far"),
        ]),
        logs,
    );
    let mut actor_args = net(&edge_endpoint);
    actor_args.extend(identity(&bundle, "edge.far"));
    actor_args.extend(s(&[
        "--id",
        "actor-far-0",
        "--config",
        &config,
        "--state-dir",
        &path("actors"),
    ]));
    actor_args.extend(p1.actor_args());
    let actor = Process::spawn_in(edge, "actor-far-0", "wsc-actor", &actor_args, logs);

    // Watch from the main namespace with `wsc monitor --once`: the far actor's episodes reach the
    // replay and the learner's weights reach the far actor.
    let snapshot = || {
        let out = Command::new("ip")
            .args(["netns", "exec", &ns.main])
            .arg(workspace_binary("wsc"))
            .args([
                "monitor",
                "--run",
                "netns",
                "--once",
                "--json",
                "--window",
                "1.5",
                "--credentials",
                &format!("{credentials}/monitor"),
            ])
            .arg("--connect")
            .arg(&main_endpoint)
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    // Read as a script would, and typed by the stats schema.
    fn values<T: serde::de::DeserializeOwned>(text: &str, id: &str) -> Option<T> {
        let line = text
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .find(|v| v["id"] == id)?;
        serde_json::from_value(line["values"].clone()).ok()
    }
    let text = wait_until(
        "episodes from the far actor at the replay and weights at the far actor",
        Duration::from_secs(180),
        || {
            let text = snapshot();
            let actor: ActorStats = values(&text, "actor-far-0")?;
            let replay: ReplayStats = values(&text, "replay")?;
            (actor.policy_version.is_some() && replay.inserted_transitions >= 100).then_some(text)
        },
    );
    assert!(text.contains("actor-far-0"), "{text}");
    assert!(
        actor.log_text().contains("actor starting"),
        "{}",
        actor.log_text()
    );
}
