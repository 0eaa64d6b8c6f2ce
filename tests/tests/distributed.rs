//! The distributed loop with the real binaries on a loopback zenoh network: a `wsc router`, the replay
//! server, the learner and actors, observed through a zenoh client of the test's own.

use std::path::{Path, PathBuf};
use std::time::Duration;

use wsc_node::network::NetworkArgs;
use wsc_proto::codec::{MessageKind, HEADER_LEN, MAGIC};
use wsc_proto::messages::{ActorId, Episode, SampleKind, SampleReply, SampleRequest, IMAGE_BYTES};
use wsc_proto::topics::Role;
use wsc_proto::{WireMessage, PROTOCOL_VERSION};
use wsc_tests::{free_port, wait_until, Phase1, Process, StatsWatch};
use zenoh::qos::CongestionControl;
use zenoh::Wait;

const CONFIG: &str = r#"
[sac]
hidden = [32, 32]

[replay]
capacity = 5000
checkpoint_every_s = 1000.0
stats_every_s = 0.5

[replay.limiter]
samples_per_insert = 4.0
min_size = 100
tolerance_steps = 200.0
max_batch = 32

[learner]
batch_size = 32
publish_every = 5
log_every_s = 1.0
stats_every_s = 0.5
checkpoint_every_s = 1000.0
wait_log_every_s = 2.0

[actor]
eval_every = 2
stats_every_s = 0.5
wait_log_every_s = 2.0

[vae]
online = false
"#;

/// [`CONFIG`] with the VAE trained online, on small batches and short epochs so a test sees versions
/// go by: after the warm-up (100 transitions) every 100 env steps is an epoch, of 1000 batches of 16.
fn online_config(method: &str) -> String {
    let config = CONFIG.replace(
        "[vae]\nonline = false\n",
        "[vae]\nonline = true\nepoch_env_steps = 100\nbatch_size = 16\n",
    );
    assert_ne!(config, CONFIG);
    format!("method = \"{method}\"\n{config}")
}

const STARTUP: Duration = Duration::from_secs(120);
const EXIT: Duration = Duration::from_secs(20);

struct Run {
    run: String,
    endpoint: String,
    root: PathBuf,
    config: PathBuf,
    /// The run's credentials folder (`wsc credentials init`); `None`: an `--insecure` run.
    credentials: Option<PathBuf>,
    /// The replay's `--latent-dim` (the phase-1 VAE's, as compose passes it); `None`: not passed.
    latent_dim: Option<u32>,
    /// The replay's `--vae` (the phase-1 VAE it trains online); `None`: not passed.
    vae: Option<PathBuf>,
}

impl Run {
    /// A plain-TCP run (`--insecure`).
    fn new(root: &Path, run: &str) -> Self {
        Self::with_config(root, run, CONFIG)
    }

    fn with_config(root: &Path, run: &str, text: &str) -> Self {
        std::fs::create_dir_all(root.join("logs")).unwrap();
        let config = root.join("run.toml");
        std::fs::write(&config, text).unwrap();
        Self {
            run: run.to_string(),
            endpoint: format!("tcp/127.0.0.1:{}", free_port()),
            root: root.to_path_buf(),
            config,
            credentials: None,
            latent_dim: None,
            vae: None,
        }
    }

    /// A run as compose starts it: mutual TLS, a certificate per process, the router's access control.
    fn secure(root: &Path, run: &str, actors: &[&str]) -> Self {
        Self::secure_with_config(root, run, actors, CONFIG)
    }

    fn secure_with_config(root: &Path, run: &str, actors: &[&str], text: &str) -> Self {
        let mut r = Self::with_config(root, run, text);
        let credentials = root.join("credentials");
        let mut args = vec!["credentials", "init", "--dir"];
        let dir = credentials.to_str().unwrap().to_string();
        args.push(&dir);
        args.extend(["--run", run]);
        for id in actors {
            args.extend(["--actor", id]);
        }
        wsc_tests::wsc(&args);
        r.endpoint = r.endpoint.replace("tcp/", "tls/");
        r.credentials = Some(credentials);
        r
    }

    /// The flags that give a process `identity` (`--insecure` in a plain run).
    fn identity(&self, identity: &str) -> Vec<String> {
        match &self.credentials {
            Some(dir) => vec![
                "--credentials".into(),
                dir.join(identity).to_str().unwrap().into(),
            ],
            None => vec!["--insecure".into()],
        }
    }

    fn common(&self, identity: &str) -> Vec<String> {
        let mut args = vec![
            "--run".into(),
            self.run.clone(),
            "--connect".into(),
            self.endpoint.clone(),
        ];
        args.extend(self.identity(identity));
        args
    }

    /// The test's own client: the monitor's identity in a secure run.
    fn watch(&self) -> StatsWatch {
        let network = match &self.credentials {
            Some(dir) => NetworkArgs::client_with(&self.endpoint, &dir.join("monitor")),
            None => NetworkArgs::insecure_client_of(&self.endpoint),
        };
        StatsWatch::connect_with(&network, &self.run)
    }

    fn path(&self, p: &str) -> String {
        self.root.join(p).to_str().unwrap().to_string()
    }

    fn spawn(&self, name: &str, binary: &str, extra: &[String]) -> Process {
        Process::spawn(name, binary, extra, &self.root.join("logs"))
    }

    fn router(&self) -> Process {
        let p = self.spawn(
            "router",
            "wsc",
            &[
                ["router".into(), "--listen".into(), self.endpoint.clone()].to_vec(),
                self.identity("router"),
            ]
            .concat(),
        );
        let port: u16 = self.endpoint.rsplit(':').next().unwrap().parse().unwrap();
        wait_until("the router to listen", Duration::from_secs(20), || {
            std::net::TcpStream::connect(("127.0.0.1", port)).ok()
        });
        p
    }

    fn replay(&self) -> Process {
        let mut args = self.common("replay");
        args.extend([
            "--config".into(),
            self.config.to_str().unwrap().into(),
            "--state-dir".into(),
            self.path("replay"),
        ]);
        if let Some(latents) = self.latent_dim {
            args.extend(["--latent-dim".into(), latents.to_string()]);
        }
        if let Some(vae) = &self.vae {
            args.extend(["--vae".into(), vae.to_str().unwrap().into()]);
        }
        self.spawn("replay", "wsc-replay", &args)
    }

    fn learner(&self, p1: &Phase1) -> Process {
        let mut args = self.common("learner");
        args.extend([
            "--config".into(),
            self.config.to_str().unwrap().into(),
            "--vae".into(),
            p1.vae.to_str().unwrap().into(),
            "--out".into(),
            self.path("learner"),
        ]);
        self.spawn("learner", "wsc-learner", &args)
    }

    fn actor(&self, id: &str, p1: &Phase1) -> Process {
        let mut args = self.common(&format!("actor.{id}"));
        args.extend([
            "--id".into(),
            id.into(),
            "--config".into(),
            self.config.to_str().unwrap().into(),
            "--state-dir".into(),
            self.path("actors"),
        ]);
        args.extend(p1.actor_args());
        self.spawn(id, "wsc-actor", &args)
    }
}

/// SIGTERMs each process in turn; each must exit successfully within [`EXIT`].
fn terminate_cleanly<const N: usize>(processes: [&mut Process; N]) {
    for p in processes {
        let status = p.terminate(EXIT);
        assert!(
            status.success(),
            "{} exited with {status}:\n{}",
            p.name,
            p.log_text()
        );
    }
}

/// The number in `text` right after the last occurrence of `key` (e.g. "inserted=").
fn number_after(text: &str, key: &str) -> Option<u64> {
    let rest = &text[text.rfind(key)? + key.len()..];
    rest.split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

#[test]
fn loop_trains_survives_restarts_and_shuts_down_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let p1 = Phase1::make(&dir.path().join("phase1"));
    // Secured as compose runs it: every ACL rule the loop needs is exercised here.
    let mut r = Run::secure(dir.path(), "itest", &["actor-0", "actor-1", "evil"]);
    r.latent_dim = Some(wsc_tests::PHASE1_VAE_LATENTS);
    let mut router = r.router();
    let watch = r.watch();
    let mut replay = r.replay();
    let mut learner = r.learner(&p1);
    let mut a0 = r.actor("actor-0", &p1);
    let mut a1 = r.actor("actor-1", &p1);

    // Actors publish, the replay relabels and serves, the learner updates and publishes, and the
    // actors then act with a newer policy: the replay receives episodes stamped with it.
    watch.wait_replay("100 transitions", |r| r.inserted_transitions >= 100);
    watch.wait_learner("10 updates", |l| l.updates >= 10);
    let version = watch
        .wait_replay("episodes of policy version 5", |r| {
            r.episode_policy_version_max >= Some(5)
        })
        .episode_policy_version_max
        .unwrap();
    // The learner published at least that version (its stats may arrive after the replay's).
    watch.wait_learner("that version", |l| l.policy_version >= version);
    watch.wait_replay("goals from the future", |r| {
        r.goal_sources.is_some_and(|g| g.future > 0.0)
    });
    watch.wait_actor("actor-0", "policy version 5", |a| {
        a.policy_version >= Some(5)
    });
    // Evaluation episodes report a true goal distance.
    let actor = watch.wait_actor("actor-0", "an evaluation episode", |a| a.eval.episodes >= 1);
    assert!(actor.last_eval_final_distance.is_some_and(|d| d >= 0.0));

    // An authenticated actor turned hostile replays the attacks of issue 27 against the running loop.
    attack_as_an_actor(&r, &watch);

    // Kill one actor mid-episode and restart it: it comes back with a new epoch and training goes on.
    a1.kill();
    let updates = watch.learner().unwrap().updates;
    watch.forget(Role::Actor, "actor-1");
    let mut a1 = r.actor("actor-1", &p1);
    watch.wait_actor("actor-1", "epoch 1 and an episode", |a| {
        a.epoch >= 1 && a.episodes >= 1
    });
    watch.wait_learner("10 more updates", |l| l.updates >= updates + 10);

    // SIGTERM the replay: it checkpoints and exits; restarted, it has everything it had.
    let status = replay.terminate(EXIT);
    assert!(
        status.success(),
        "replay exited with {status}:\n{}",
        replay.log_text()
    );
    let before = replay.log_text();
    assert!(before.contains("final checkpoint"), "{before}");
    let saved = number_after(&before, "transitions=").expect("checkpoint line");
    assert!(Path::new(&r.path("replay/replay.ckpt")).exists());
    watch.forget(Role::Replay, "replay");
    let mut replay = r.replay();
    let restored = wait_until("the replay to restore", STARTUP, || {
        number_after(&replay.log_text(), "inserted=")
    });
    assert_eq!(restored, saved, "the restarted replay lost transitions");
    watch.wait_replay("the transitions it saved", |r| {
        r.inserted_transitions >= saved as u64
    });
    // The learner reconnects by itself and keeps training on the restored data.
    let updates = watch.learner().unwrap().updates;
    watch.wait_learner("10 more updates", |l| l.updates >= updates + 10);

    // SIGTERM everything: each exits cleanly, in time, leaving its checkpoint.
    terminate_cleanly([&mut a0, &mut a1, &mut learner, &mut replay]);
    assert!(Path::new(&r.path("learner/checkpoint/state.json")).exists());
    assert!(Path::new(&r.path("learner/checkpoint/policy.safetensors")).exists());
    // TensorBoard opens the learner's folder: its progress lines, against env steps, in one run.
    let scalars = wsc_tests::tensorboard_scalars(Path::new(&r.path("learner")));
    let updates = wsc_tests::steps(&scalars, "tensorboard", "progress/updates");
    assert!(!updates.is_empty() && updates.is_sorted(), "{updates:?}");
    assert!(!wsc_tests::steps(&scalars, "tensorboard", "loss/q1").is_empty());
    assert!(Path::new(&r.path("learner/metrics.jsonl")).exists());
    assert!(Path::new(&r.path("replay/replay.ckpt")).exists());
    assert_eq!(
        std::fs::read_to_string(r.path("actors/actor-1.epoch"))
            .unwrap()
            .trim(),
        "1"
    );
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(r.path("learner/checkpoint/state.json")).unwrap(),
    )
    .unwrap();
    assert!(state["updates"].as_u64().unwrap() >= 30, "{state}");
    // `precision = "auto"` by default; what it resolved to on this CPU is logged and recorded.
    let log = learner.log_text();
    let chosen = match (log.contains("chosen=Bf16"), log.contains("chosen=F32")) {
        (true, false) => "bf16",
        (false, true) => "f32",
        _ => panic!("the learner logs one arithmetic precision:\n{log}"),
    };
    assert_eq!(state["sac"]["precision"], "auto", "{state}");
    assert_eq!(state["precision"], chosen, "{state}");

    // A restarted learner resumes from its checkpoint.
    let mut learner = r.learner(&p1);
    wait_until("the learner to resume", STARTUP, || {
        learner.log_text().contains("resumed from").then_some(())
    });
    assert!(learner.terminate(EXIT).success());
    assert!(router.terminate(EXIT).success());
}

/// What a process holding an actor's certificate (`actor.evil`) tries, and what must still hold: weights
/// of version 2^64-1 (the actors would refuse every genuine version after it, and the replay, which
/// takes its stale window from the learner's weights, would drop every episode), a sample request, a
/// forged refusal on the sample key, replay stats claiming 10^15 transitions. None reaches its target:
/// the actors never run the forged version, the replay's reference version follows the learner's, the
/// learner keeps training and does not stop at its budget.
fn attack_as_an_actor(r: &Run, watch: &StatsWatch) {
    use wsc_proto::messages::Weights;
    use wsc_proto::stats::{ReplayStats, RoleStats, StatsRecord};
    let evil = NetworkArgs::client_with(
        &r.endpoint,
        &r.credentials.as_ref().unwrap().join("actor.evil"),
    )
    .open(wsc_node::network::Mode::Client)
    .expect("the hostile actor has a certificate of the run");
    let before = watch.learner().expect("learner stats");
    let episodes_before: Vec<u64> = ["actor-0", "actor-1"]
        .map(|id| watch.actor(id).map_or(0, |a| a.episodes))
        .to_vec();
    // The genuine policy, as any actor may ask for it, with its version raised to the maximum.
    let replies = evil
        .get(format!("wsc/{}/weights", r.run))
        .timeout(Duration::from_secs(10))
        .wait()
        .unwrap();
    let reply = replies.recv().expect("the learner answers a weights query");
    let mut forged = Weights::decode(&reply.result().unwrap().payload().to_bytes()).unwrap();
    assert!(!forged.tensors.is_empty());
    forged.version = u64::MAX;
    evil.put(format!("wsc/{}/weights", r.run), forged.encode())
        .wait()
        .unwrap();
    let refusal = evil
        .declare_queryable(format!("wsc/{}/sample", r.run))
        .wait()
        .unwrap();
    std::thread::spawn(move || {
        while let Ok(q) = refusal.recv() {
            let reply = SampleReply::Refused {
                reason: "forged by actor.evil".into(),
            };
            let _ = q.reply(q.key_expr().clone(), reply.encode()).wait();
        }
    });
    let greedy = SampleRequest {
        batch_size: 16,
        kind: SampleKind::Wsc,
        with_images: false,
    };
    let replies = evil
        .get(format!("wsc/{}/sample", r.run))
        .payload(greedy.encode())
        .timeout(Duration::from_secs(2))
        .wait()
        .unwrap();
    // Its own queryable answers it inside its session; the replay never sees the request.
    while replies.recv().is_ok() {}
    let stats = ReplayStats {
        inserted_transitions: 1_000_000_000_000_000,
        ..ReplayStats::default()
    };
    let record = StatsRecord::new("replay", 0.0, RoleStats::Replay(stats));
    evil.put(
        format!("wsc/{}/stats/replay/replay", r.run),
        record.to_json(),
    )
    .wait()
    .unwrap();

    let after = watch.wait_learner("10 more updates under attack", |l| {
        l.updates >= before.updates + 10
    });
    assert!(after.policy_version < 1 << 40, "{after:?}");
    assert!(
        after.env_steps < 1_000_000,
        "the forged replay stats moved the learner's budget: {after:?}"
    );
    let replay = watch.wait_replay("the learner's version from its weights", |s| {
        s.learner_version > before.policy_version && s.inserted_transitions < 1_000_000
    });
    assert!(replay.learner_version < 1 << 40, "{replay:?}");
    // Weights are installed between episodes: two more episodes each, and the forged ones had their
    // chance.
    for (id, episodes) in ["actor-0", "actor-1"].into_iter().zip(episodes_before) {
        let a = watch.wait_actor(id, "two more episodes", |a| a.episodes >= episodes + 2);
        assert!(
            a.policy_version.is_some_and(|v| v < 1 << 40),
            "{id} runs forged weights: {a:?}"
        );
    }
    wsc_node::network::close(evil);
}

/// The RIG baseline through the same binaries: goals are VAE means from the VAE prior, the learner
/// asks for RIG batches, a WSC-configured actor's episodes are refused, and `wsc eval` scores the
/// trained policy on goal images.
#[test]
fn a_rig_run_trains_on_vae_goals_and_evaluates() {
    vae_goal_run("rig");
}

/// The HER baseline through the same binaries: VAE goals as RIG's, relabelled with rollout and future
/// goals only.
#[test]
fn a_her_run_relabels_without_prior_goals_and_evaluates() {
    vae_goal_run("her");
}

/// A run of `method`, one whose goals live in the observation VAE's latent space, from start to
/// evaluation.
fn vae_goal_run(method: &str) {
    let dir = tempfile::tempdir().unwrap();
    let p1 = Phase1::make(&dir.path().join("phase1"));
    let id = format!("{method}-0");
    // RIG runs as compose starts it: secured, with the VAE trained online by the replay server.
    let online = method == "rig";
    let r = if online {
        let mut r = Run::secure_with_config(
            dir.path(),
            &format!("{method}test"),
            &[&id, "wsc-0"],
            &online_config(method),
        );
        r.vae = Some(p1.vae.clone());
        r.latent_dim = Some(wsc_tests::PHASE1_VAE_LATENTS);
        r
    } else {
        Run::with_config(
            dir.path(),
            &format!("{method}test"),
            &format!("method = \"{method}\"\n{CONFIG}"),
        )
    };
    let mut router = r.router();
    let watch = r.watch();
    let mut replay = r.replay();
    let mut learner = r.learner(&p1);
    // A VAE-goal actor needs no disentangled encoder.
    let mut args = r.common(&format!("actor.{id}"));
    args.extend(["--id", &id, "--config", r.config.to_str().unwrap()].map(String::from));
    args.extend(["--state-dir".into(), r.path("actors")]);
    args.extend(p1.actor_args().into_iter().skip(2));
    let mut actor = r.spawn(&id, "wsc-actor", &args);

    watch.wait_replay("100 transitions", |r| r.inserted_transitions >= 100);
    if online {
        check_online_vae(&r, &watch, &id, &mut replay);
    }
    watch.wait_learner("10 updates", |l| l.updates >= 10);
    if method == "her" {
        let replay = watch.wait_replay("future goals", |r| {
            r.goal_sources.is_some_and(|g| g.future > 0.5)
        });
        let sources = replay.goal_sources.unwrap();
        assert_eq!(
            sources.prior, 0.0,
            "HER relabels with no prior goals: {sources:?}"
        );
    } else {
        watch.wait_replay("goals from the prior", |r| {
            r.goal_sources.is_some_and(|g| g.prior > 0.0)
        });
    }
    watch.wait_actor(&id, "policy version 5", |a| a.policy_version >= Some(5));
    assert!(
        learner.log_text().contains(&format!("method={method}")),
        "{}",
        learner.log_text()
    );
    if method != "rig" {
        terminate_cleanly([&mut actor, &mut learner, &mut replay]);
        assert!(router.terminate(EXIT).success());
        evaluate_vae_goal_run(dir.path(), &p1, method, &p1.vae);
        return;
    }

    // An actor started with a WSC configuration refuses the RIG policy (another input size) and so
    // never sends an episode (the replay would drop its 2-number goals too: a unit test shows it).
    let wsc = Run::with_config(&dir.path().join("wsc"), "rigtest", CONFIG);
    let mut args = r.common("actor.wsc-0");
    args.extend(["--id", "wsc-0", "--config", wsc.config.to_str().unwrap()].map(String::from));
    args.extend(["--state-dir".into(), r.path("actors")]);
    args.extend(p1.actor_args());
    let mut wrong = r.spawn("wsc-0", "wsc-actor", &args);
    watch.wait_actor("wsc-0", "a refused message", |a| a.bad_messages >= 1);
    let log = wrong.log_text();
    assert!(
        log.contains("refused policy weights") && log.contains("runs method wsc"),
        "{log}"
    );
    assert_eq!(watch.actor("wsc-0").map(|a| a.episodes), Some(0));

    terminate_cleanly([&mut wrong, &mut actor, &mut learner, &mut replay]);
    assert!(router.terminate(EXIT).success());
    // The policy is evaluated with the VAE version the replay served last, a VAE folder like phase 1's.
    let served = dir.path().join("replay").join("online-vae");
    assert!(served.join("model.json").is_file() && served.join("vae.safetensors").is_file());
    evaluate_vae_goal_run(dir.path(), &p1, method, &served);
}

/// The online VAE through the real processes: the replay trains version 1 and later, re-encodes
/// what it stores, and serves every batch at one version; the actor encodes with the broadcast
/// version; the learner reports its batches' versions; and a replay restarted from its checkpoint
/// goes on from the version it had.
fn check_online_vae(r: &Run, watch: &StatsWatch, actor: &str, replay: &mut Process) {
    let stats = watch.wait_replay("VAE version 2 served", |s| {
        s.vae.as_ref().is_some_and(|v| v.served_version >= 2)
    });
    let vae = stats.vae.unwrap();
    let round = vae.last_round.expect("a finished round");
    assert!(
        round.batches >= 1000 && round.loss.is_finite() && round.kl >= 0.0,
        "{vae:?}"
    );
    // rlkit's custom_schedule_2 for push: 1000 batches after each of the first ten epochs.
    assert!(vae.trained_batches >= 2000, "{vae:?}");
    assert!(vae.encoded_frames > 0, "{vae:?}");
    watch.wait_actor(actor, "VAE version 2 in the actor", |a| a.vae_version >= 2);
    let learner = watch.wait_learner("a batch of VAE version 2", |l| {
        l.batch_vae_version.is_some_and(|v| v >= 2)
    });
    assert!(learner.batch_vae_age.is_some(), "{learner:?}");

    let status = replay.terminate(EXIT);
    assert!(status.success(), "{status}:\n{}", replay.log_text());
    let saved = replay
        .log_text()
        .lines()
        .filter(|l| l.contains("serving a new observation VAE version"))
        .filter_map(|l| number_after(l, "version="))
        .max()
        .expect("the replay logged the versions it served");
    *replay = r.replay();
    let restored = wait_until("the restarted replay to restore its VAE", STARTUP, || {
        let log = replay.log_text();
        let line = log.lines().find(|l| l.contains("online VAE restored"))?;
        number_after(line, "version=")
    });
    assert_eq!(restored, saved, "{}", replay.log_text());
}

/// `wsc eval` on a finished run in `dir`: it reads the method from the run's configuration.
fn evaluate_vae_goal_run(dir: &std::path::Path, p1: &Phase1, method: &str, vae: &Path) {
    let run_json = serde_json::json!({
        "task": "push1",
        "disentangle": p1.disentangle,
        "vae": vae,
        "goals": p1.goals,
        "config": "run.toml",
        "learner": "learner",
    });
    std::fs::write(dir.join("run.json"), run_json.to_string()).unwrap();
    let root = dir.to_str().unwrap();
    wsc_tests::wsc(&[
        "eval",
        "--run",
        root,
        "--goals",
        "3",
        "--untrained-reference",
        "false",
    ]);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("eval.json")).unwrap()).unwrap();
    assert_eq!(report["method"], method, "{report}");
    assert_eq!(report["goals"], 3, "{report}");
    let d = report["trained"]["final_distance_mean"].as_f64().unwrap();
    assert!(d.is_finite() && d >= 0.0, "{report}");
    // The interpretability study in VAE space sweeps the two latent dimensions most correlated with
    // the puck's coordinates on the goal images. A VAE trained online for a minute on the frames of
    // a few episodes once had no latent with a finite Pearson with the puck's x (the cause was not
    // reproduced): eval records why and keeps its distances.
    match report["interpretability"]["vae_dimensions"].as_array() {
        Some(swept) => {
            assert_eq!(swept.len(), 2, "{report}");
            assert_ne!(swept[0]["dimension"], swept[1]["dimension"], "{report}");
            assert!(dir.join("interpret.png").is_file());
        }
        None => {
            let why = report["interpretability_unavailable"].as_str();
            assert!(
                vae != p1.vae && why.is_some_and(|w| w.contains("no latent dimension varies")),
                "no VAE-space sweep: {report}"
            );
        }
    }
    // Every step of the 3 episodes of 50 steps (and its start): goal-space against true distance.
    assert_eq!(report["latent_vs_true"]["steps"], 3 * 51, "{report}");
    assert!(report["latent_vs_true"]["spearman"]
        .as_f64()
        .is_some_and(f64::is_finite));
    assert!(dir.join("latent_vs_true.png").is_file());
}

fn episode(steps: u32) -> Episode {
    let states = steps as usize + 1;
    Episode {
        actor: ActorId {
            id: "handmade".into(),
            epoch: 0,
        },
        episode_index: 0,
        seed: 1,
        task: "push1".into(),
        policy_version: 0,
        steps,
        action_dim: 2,
        goal_dim: 2,
        factor_dim: 4,
        latent_dim: 8,
        vae_version: 0,
        frames: vec![128; states * IMAGE_BYTES],
        actions: vec![0.1; steps as usize * 2],
        goal: vec![0.5, 0.5],
        achieved: vec![0.25; states * 2],
        factors: vec![0.0; states * 4],
        observation_latents: vec![0.0; states * 8],
    }
}

#[test]
fn bad_messages_are_counted_and_dropped_while_the_replay_serves() {
    let dir = tempfile::tempdir().unwrap();
    let r = Run::new(dir.path(), "badinput");
    let _router = r.router();
    let watch = r.watch();
    let mut replay = r.replay();
    watch.wait_replay("that it is up", |_| true);
    let session = &watch.session;
    let publisher = session
        .declare_publisher("wsc/badinput/episodes/evil")
        .congestion_control(CongestionControl::Block)
        .wait()
        .unwrap();
    // Garbage, an oversized frame (33 MiB body, over the 32 MiB episode limit) and an episode from
    // another protocol version.
    publisher.put(b"not a wsc message".to_vec()).wait().unwrap();
    let mut oversized = MAGIC.to_vec();
    oversized.extend(PROTOCOL_VERSION.to_le_bytes());
    oversized.push(MessageKind::Episode as u8);
    oversized.resize(HEADER_LEN + 33 * 1024 * 1024, 0);
    publisher.put(oversized).wait().unwrap();
    let mut old = episode(50).encode();
    old[4..6].copy_from_slice(&(PROTOCOL_VERSION - 1).to_le_bytes());
    publisher.put(old).wait().unwrap();
    // Then two good episodes (100 transitions, the limiter's min_size), and the second once more: a
    // replayed message, dropped.
    publisher.put(episode(50).encode()).wait().unwrap();
    let mut second = episode(50);
    second.episode_index = 1;
    publisher.put(second.encode()).wait().unwrap();
    publisher.put(second.encode()).wait().unwrap();
    watch.wait_replay("100 transitions", |r| r.inserted_transitions >= 100);
    watch.wait_replay("4 bad messages", |r| r.bad_messages >= 4);
    assert!(replay.running());
    let log = replay.log_text();
    let version_line = format!(
        "protocol version {} received, {PROTOCOL_VERSION} expected",
        PROTOCOL_VERSION - 1
    );
    assert!(log.contains(&version_line), "{log}");
    assert!(log.contains("exceeds the limit"), "{log}");
    assert!(log.contains("not a wsc message"), "{log}");
    assert!(log.contains("duplicated or replayed"), "{log}");

    // The server still serves: a current-version request gets a relabelled batch; an old-version
    // request is refused with both versions named.
    let ask = |bytes: Vec<u8>| -> SampleReply {
        let replies = session
            .get("wsc/badinput/sample")
            .payload(bytes)
            .timeout(Duration::from_secs(10))
            .wait()
            .unwrap();
        let reply = replies.recv().expect("the replay answers");
        SampleReply::decode(&reply.result().unwrap().payload().to_bytes()).unwrap()
    };
    let request = SampleRequest {
        batch_size: 16,
        kind: SampleKind::Wsc,
        with_images: true,
    };
    match ask(request.encode()) {
        SampleReply::Batch(b) => {
            assert_eq!(b.batch_size, 16);
            assert_eq!(b.observations.len(), 16 * IMAGE_BYTES);
            assert_eq!(b.inserted_transitions, 100);
        }
        other => panic!("expected a batch, got {other:?}"),
    }
    let mut old_request = request.encode();
    old_request[4..6].copy_from_slice(&(PROTOCOL_VERSION - 1).to_le_bytes());
    match ask(old_request) {
        SampleReply::Refused { reason } => assert!(reason.contains(&version_line), "{reason}"),
        other => panic!("expected a refusal, got {other:?}"),
    }
    let stats = watch.wait_replay("5 bad messages", |r| r.bad_messages >= 5);
    assert_eq!(
        stats.inserted_transitions, 100,
        "the replayed episode was not stored"
    );
    assert!(replay.terminate(EXIT).success(), "{}", replay.log_text());
}

/// The text `log` gained after `from` bytes.
fn since(log: &str, from: usize) -> &str {
    log.get(from..).unwrap_or("")
}

/// SIGKILL at random instants, with checkpoints every 0.3 s so that many kills land during one: each
/// restart restores at least what the last logged checkpoint held (a checkpoint is logged only once
/// it is on disk), and training goes on.
#[test]
fn the_replay_and_the_learner_killed_at_random_lose_nothing_they_checkpointed() {
    let dir = tempfile::tempdir().unwrap();
    let p1 = Phase1::make(&dir.path().join("phase1"));
    let config = CONFIG.replace("checkpoint_every_s = 1000.0", "checkpoint_every_s = 0.3");
    let r = Run::with_config(dir.path(), "crash", &config);
    let _router = r.router();
    let watch = r.watch();
    let mut replay = r.replay();
    let mut learner = r.learner(&p1);
    let mut actor = r.actor("actor-0", &p1);
    watch.wait_learner("10 updates", |l| l.updates >= 10);

    // A small xorshift, seeded and printed, so a failing sequence can be replayed.
    let mut seed = u64::from(std::process::id()) | 1;
    eprintln!("kill schedule seed {seed}");
    let mut next_ms = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        200 + seed % 1300
    };
    for round in 0..3 {
        std::thread::sleep(Duration::from_millis(next_ms()));
        let log = replay.log_text();
        let saved = number_after(&log, "transitions=").unwrap_or(0);
        replay.signal("KILL");
        let _ = replay.wait(EXIT);
        let from = replay.log_text().len();
        replay = r.replay();
        let restored = wait_until("the killed replay to restore", STARTUP, || {
            let log = replay.log_text();
            let tail = since(&log, from);
            if tail.contains("no checkpoint") {
                return Some(0);
            }
            number_after(tail, "inserted=")
        });
        assert!(
            restored >= saved,
            "round {round}: the replay restored {restored} transitions, its last checkpoint held {saved}"
        );

        std::thread::sleep(Duration::from_millis(next_ms()));
        let log = learner.log_text();
        let saved = number_after(&log, "checkpoint written updates=").unwrap_or(0);
        learner.signal("KILL");
        let _ = learner.wait(EXIT);
        let from = learner.log_text().len();
        learner = r.learner(&p1);
        let resumed = wait_until("the killed learner to resume", STARTUP, || {
            let log = learner.log_text();
            let tail = since(&log, from);
            if tail.contains("starting fresh") {
                return Some(0);
            }
            let at = tail.find("resumed from")?;
            number_after(&tail[at..], "updates=")
        });
        assert!(
            resumed >= saved,
            "round {round}: the learner resumed at update {resumed}, its last checkpoint was {saved}"
        );
    }
    let updates = watch.learner().map_or(0, |l| l.updates);
    watch.wait_learner("10 more updates after the kills", |l| {
        l.updates >= updates + 10
    });
    terminate_cleanly([&mut actor, &mut learner, &mut replay]);
}
