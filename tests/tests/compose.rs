//! `deploy/compose up` as a user runs it, for every method (SkewFit+pred's factor head included), at a tiny budget: phase 1 (dataset,
//! disentangled encoder, the method's own VAE), the secured phase 2 with the VAE trained online, and
//! the evaluation, with runs and the phase-1 cache in a temporary folder (`WSC_RUNS`).

use std::path::Path;
use std::process::Command;

/// Small enough to finish in well under a minute per method: a 100-step warm-up, epochs of 100 env
/// steps and VAE batches of 16 (with a phase-1 VAE of five batches and a 2 x 2 interpretability
/// sweep, set by the flags below).
const CONFIG: &str = r#"
[sac]
hidden = [32, 32]

[replay]
capacity = 5000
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

[actor]
eval_every = 2
stats_every_s = 0.5

[vae]
epoch_env_steps = 100
batch_size = 16
# As the reference's sequential loop: the actors wait for each round, so the 300-step run sees one.
max_behind_batches = 0

[skewfit]
# Weighted from the first epoch on, with goals from the replay (Pickup's and Door's), so the tiny run
# scores a pool and draws from it.
skew_start_epoch = 0
density_pool = 100
goals = "replay"
"#;

fn compose_up(runs: &Path, config: &Path, method: &str) -> String {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let port = wsc_tests::free_port().to_string();
    let run = format!("ci-{method}");
    let output = Command::new(repo.join("deploy/compose"))
        .args(["up", "--run", &run, "--method", method, "--budget", "300"])
        .args(["--actors", "1", "--goals", "2", "--port", &port])
        .args([
            "--label-pairs",
            "256",
            "--disentangle-iters",
            "2",
            "--vae-epochs",
            "1",
            "--vae-batches",
            "5",
        ])
        .args(["--interpret-grid", "2"])
        .arg("--config")
        .arg(config)
        .env("WSC_RUNS", runs)
        .output()
        .expect("running deploy/compose");
    // Compose's own lines go to stderr, its commands' summaries (such as the dataset's) to stdout.
    let log = String::from_utf8_lossy(&output.stderr).into_owned()
        + &String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "compose up --method {method}:\n{log}"
    );
    log
}

#[test]
fn every_method_runs_from_compose_up_with_the_vae_trained_online() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("tiny.toml");
    std::fs::write(&config, CONFIG).unwrap();
    let runs = dir.path().join("runs");
    for method in ["wsc", "her", "rig", "skewfit", "skewfit-pred", "skewfit-dr"] {
        let log = compose_up(&runs, &config, method);
        if method == "wsc" {
            // The first run makes the shared phase 1, with the labelled pairs asked for.
            assert!(log.contains("256 pairs each"), "{log}");
        }
        let run = runs.join(format!("ci-{method}"));
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("eval.json")).unwrap())
                .unwrap_or_else(|e| panic!("{method}: eval.json: {e}\n{log}"));
        assert_eq!(report["method"], method, "{report}");
        assert!(
            report["trained"]["final_distance_mean"]
                .as_f64()
                .is_some_and(|d| d.is_finite() && d >= 0.0),
            "{report}"
        );
        // The policy was evaluated with the VAE the replay trained and served last.
        let info: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("run.json")).unwrap()).unwrap();
        let vae = Path::new(info["vae"].as_str().unwrap());
        assert_eq!(vae, run.join("replay/online-vae"), "{info}");
        assert!(vae.join("model.json").is_file());
        let replay_log = std::fs::read_to_string(run.join("logs/replay.log")).unwrap();
        assert!(
            replay_log.contains("serving a new observation VAE version"),
            "{method}: no VAE version served:\n{replay_log}"
        );
        if method == "skewfit-pred" {
            // The VAE went on learning the labelled factors online, and eval's VAE has the head.
            assert!(
                replay_log.contains("factor_mse="),
                "no factor-head error in the rounds:\n{replay_log}"
            );
            let model: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(vae.join("model.json")).unwrap())
                    .unwrap();
            let factors = &model["config"]["prediction"]["factors"];
            assert!(factors.as_array().is_some_and(|f| !f.is_empty()), "{model}");
        }
        if method == "skewfit-dr" {
            assert!(
                replay_log.contains("SkewFit+DR: reward") && replay_log.contains("alpha=1"),
                "no disentangled reward:\n{replay_log}"
            );
        }
        if method.starts_with("skewfit") {
            assert!(
                replay_log.contains("Skew-Fit's pool scored"),
                "no skewed pool:\n{replay_log}"
            );
            let actor_log = std::fs::read_to_string(run.join("logs/actor-0.log")).unwrap();
            assert!(
                actor_log.contains("goals the replay draws"),
                "no replay goal reached the actor:\n{actor_log}"
            );
        }
    }
}
