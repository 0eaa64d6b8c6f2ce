//! `wsc curves` on run folders laid out as `deploy/compose up` leaves them, with metrics lines written
//! through the learner's own type.

use std::path::Path;
use std::process::{Command, Output};

use wsc_learner::progress::Line;

fn wsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wsc"))
        .args(args)
        .output()
        .expect("wsc runs")
}

/// A run folder of `task` whose evaluation episodes end `distance(i)` from their goals at
/// `1000 * i` env steps, ten episodes per metrics line.
fn run_folder(
    dir: &Path,
    task: &str,
    method: &str,
    before_acting: Option<f64>,
    distance: impl Fn(u64) -> f64,
) {
    std::fs::create_dir_all(dir.join("learner")).unwrap();
    std::fs::write(dir.join("run.toml"), format!("method = \"{method}\"\n")).unwrap();
    let info = serde_json::json!({
        "task": task,
        "disentangle": "unused",
        "vae": "unused",
        "goals": "unused.npz",
        "config": "run.toml",
        "learner": "learner",
    });
    std::fs::write(dir.join("run.json"), info.to_string()).unwrap();
    let lines: Vec<String> = (1..=8)
        .map(|i| {
            let line = Line {
                wall_s: i as f64 * 10.0,
                env_steps: i * 1000,
                updates: i * 1000,
                updates_per_s: 100.0,
                q1_loss: Some(0.1),
                q2_loss: Some(0.1),
                policy_loss: Some(-1.0),
                alpha: Some(0.5),
                mean_q: Some(-2.0),
                eval_episodes: 10,
                eval_final_distance: Some(distance(i)),
                eval_mean_distance: Some(distance(i) + 0.01),
                latent_distance_final: Some(0.3),
            };
            serde_json::to_string(&line).unwrap()
        })
        .collect();
    std::fs::write(dir.join("learner/metrics.jsonl"), lines.join("\n") + "\n").unwrap();
    if let Some(d) = before_acting {
        // As `wsc eval` bins its steps: goal-space distance rising with the true one.
        let bins: Vec<serde_json::Value> = (1..=4)
            .map(|b| {
                serde_json::json!({
                    "true_distance": 0.05 * b as f64,
                    "latent_mean": 0.5 * b as f64,
                    "latent_std": 0.1,
                    "steps": 25,
                })
            })
            .collect();
        let eval = serde_json::json!({
            "task": task,
            "initial_distance_mean": d,
            "latent_vs_true": { "steps": 100, "pearson": d + 0.6, "spearman": 0.9, "bins": bins },
        });
        std::fs::write(dir.join("eval.json"), eval.to_string()).unwrap();
    }
}

/// `wsc curves` over `runs` with `extra` arguments: its stdout and the summary it wrote beside `out`.
fn curves(runs: &[&Path], out: &Path, extra: &[&str]) -> (String, serde_json::Value) {
    let mut args = vec!["curves".to_string()];
    for run in runs {
        args.extend(["--run".to_string(), run.to_str().unwrap().to_string()]);
    }
    args.extend(["--out".to_string(), out.to_str().unwrap().to_string()]);
    args.extend(extra.iter().map(|a| a.to_string()));
    let o = wsc(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    (stdout, summary)
}

/// The summary's line for `method`.
fn method_in(summary: &serde_json::Value, method: &str) -> serde_json::Value {
    let methods = summary["methods"].as_array().unwrap();
    methods
        .iter()
        .find(|x| x["method"] == method)
        .unwrap()
        .clone()
}

#[test]
fn seeds_of_a_method_become_a_mean_with_the_band_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let wsc_curve = |i: u64| 0.2 - 0.01 * i as f64;
    run_folder(&d.join("wsc-0"), "push1", "wsc", Some(0.2), wsc_curve);
    run_folder(&d.join("wsc-1"), "push1", "wsc", Some(0.22), |i| {
        wsc_curve(i) + 0.02
    });
    run_folder(&d.join("rig-0"), "push1", "rig", None, |_| 0.15);
    let runs = [d.join("wsc-0"), d.join("rig-0"), d.join("wsc-1")];
    let runs: Vec<&Path> = runs.iter().map(|p| p.as_path()).collect();
    let out = d.join("figures/push1.png");
    std::fs::create_dir_all(out.parent().unwrap()).unwrap();

    // The defaults: each run smoothed over 5 points, the band from the lowest seed to the highest.
    let (stdout, summary) = curves(&runs, &out, &[]);
    let png = std::fs::read(&out).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let width = u32::from_be_bytes(png[16..20].try_into().unwrap());
    assert!(width >= 600, "{width}");
    assert_eq!(summary["task"], "push1");
    assert_eq!(summary["band"], "range");
    assert_eq!(summary["smooth"], 5);
    assert!((summary["before_acting"].as_f64().unwrap() - 0.21).abs() < 1e-12);
    let of = |m: &str| method_in(&summary, m);
    let wsc = of("wsc");
    assert_eq!(wsc["runs"].as_array().unwrap().len(), 2);
    assert_eq!(wsc["env_steps"].as_f64(), Some(8000.0));
    // The last point's moving mean is over the last three (0.13 and 0.15 on the straight lines), so
    // the mean is 0.14 and the band 0.13 to 0.15.
    let mean = wsc["final_distance_mean"].as_f64().unwrap();
    let band = wsc["final_distance_band"].as_array().unwrap();
    assert!((mean - 0.14).abs() < 1e-9, "{mean}");
    assert!((band[0].as_f64().unwrap() - 0.13).abs() < 1e-9, "{band:?}");
    assert!((band[1].as_f64().unwrap() - 0.15).abs() < 1e-9, "{band:?}");
    // The seeds' Pearsons (0.8 and 0.82 as run_folder writes them) averaged; RIG was not evaluated.
    let pearson = wsc["latent_vs_true_pearson"].as_f64().unwrap();
    assert!((pearson - 0.81).abs() < 1e-9, "{pearson}");
    let rig = of("rig");
    assert_eq!(rig["runs"].as_array().unwrap().len(), 1);
    assert!((rig["final_distance_mean"].as_f64().unwrap() - 0.15).abs() < 1e-12);
    assert!(rig["final_distance_band"].is_null());
    assert!(rig["latent_vs_true_pearson"].is_null());
    let latent = std::fs::read(d.join("figures/push1-latent-vs-true.png")).unwrap();
    assert_eq!(&latent[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        stdout.contains("WSC: 2 run(s)") && stdout.contains("RIG: 1 run(s)"),
        "{stdout}"
    );

    // Unsmoothed with the mean's 95% interval: at 8000 steps the seeds are at 0.12 and 0.14, mean
    // 0.13; their standard deviation is 0.02 / sqrt(2), so the half-width is t(1) * sd / sqrt(2) =
    // 12.706 * 0.01.
    let (_, summary) = curves(&runs, &out, &["--band", "ci95", "--smooth", "1"]);
    assert_eq!(summary["band"], "ci95");
    let wsc = method_in(&summary, "wsc");
    let mean = wsc["final_distance_mean"].as_f64().unwrap();
    let band = wsc["final_distance_band"].as_array().unwrap();
    assert!((mean - 0.13).abs() < 1e-9, "{mean}");
    assert!(
        (band[0].as_f64().unwrap() - (0.13 - 0.12706)).abs() < 1e-9,
        "{band:?}"
    );
    assert!(
        (band[1].as_f64().unwrap() - (0.13 + 0.12706)).abs() < 1e-9,
        "{band:?}"
    );
}

#[test]
fn runs_of_different_tasks_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    run_folder(&d.join("push"), "push1", "wsc", None, |_| 0.1);
    run_folder(&d.join("door"), "door", "wsc", None, |_| 0.1);
    let o = wsc(&[
        "curves",
        "--run",
        d.join("push").to_str().unwrap(),
        "--run",
        d.join("door").to_str().unwrap(),
        "--out",
        d.join("x.png").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("door") && err.contains("push1") && err.contains("one task"),
        "{err}"
    );
    assert!(!d.join("x.png").exists());
    assert!(!d.join("x-latent-vs-true.png").exists());
}
