//! Every binary of the architecture exists and documents its flags.

use std::process::Command;

use wsc_tests::workspace_binary;

#[test]
fn service_binaries_document_their_flags() {
    for (name, flags) in [
        (
            "wsc-actor",
            &[
                "--run",
                "--id",
                "--disentangle",
                "--vae",
                "--goals",
                "--exploration-goals",
                "--config",
                "--connect",
                "--credentials",
                "--insecure",
            ][..],
        ),
        (
            "wsc-replay",
            &[
                "--run",
                "--env",
                "--config",
                "--state-dir",
                "--vae",
                "--zenoh-config",
            ][..],
        ),
        (
            "wsc-learner",
            &[
                "--run", "--vae", "--out", "--budget", "--config", "--listen",
            ][..],
        ),
    ] {
        let out = Command::new(workspace_binary(name))
            .arg("--help")
            .output()
            .unwrap();
        assert!(out.status.success(), "{name}");
        let text = String::from_utf8_lossy(&out.stdout);
        for flag in flags {
            assert!(text.contains(flag), "{name} --help lacks {flag}:\n{text}");
        }
    }
}

#[test]
fn configurations_print_with_their_defaults() {
    let out = Command::new(workspace_binary("wsc-replay"))
        .arg("--print-config")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("method = \"wsc\"")
            && text.contains("capacity = 100000")
            && text.contains("[replay.limiter]")
            && text.contains("samples_per_insert"),
        "{text}"
    );
    // The printout is a run configuration the server accepts as it is.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("run.toml");
    std::fs::write(&file, text.replace("capacity = 100000", "capacity = 5000")).unwrap();
    let out = Command::new(workspace_binary("wsc-replay"))
        .arg("--config")
        .arg(&file)
        .arg("--print-config")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("capacity = 5000"));
    let out = Command::new(workspace_binary("wsc-learner"))
        .args(["--vae", "unused", "--out", "unused", "--print-config"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("batch_size = 1024")
            && text.contains("tau = 0.001")
            && text.contains("precision = \"auto\""),
        "{text}"
    );
    let out = Command::new(workspace_binary("wsc-actor"))
        .args(["--id", "a", "--vae", "unused", "--goals", "unused.npz"])
        .arg("--print-config")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("method = \"wsc\"")
            && text.contains("[actor]")
            && text.contains("eval_every")
            && text.contains("[sac]"),
        "{text}"
    );
}

#[test]
fn exploration_goals_never_come_from_the_evaluation_images() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(&config, "[actor]\nimage_goal_fraction = 0.5\n").unwrap();
    let eval = dir.path().join("eval.npz");
    let run = |extra: &[&str]| {
        let out = Command::new(workspace_binary("wsc-actor"))
            .args(["--id", "a", "--vae", "unused", "--insecure", "--config"])
            .arg(&config)
            .arg("--goals")
            .arg(&eval)
            .args(extra)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = run(&[]);
    assert!(
        err.contains("image_goal_fraction = 0.5 needs --exploration-goals"),
        "{err}"
    );
    let err = run(&["--exploration-goals", eval.to_str().unwrap()]);
    assert!(
        err.contains("--exploration-goals and --goals are both"),
        "{err}"
    );
}

#[test]
fn a_limiter_that_could_deadlock_is_refused_at_start() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("run.toml");
    std::fs::write(
        &config,
        "[replay.limiter]\nsamples_per_insert = 1.0\nmin_size = 100\ntolerance_steps = 60.0\nmax_batch = 1024\n",
    )
    .unwrap();
    let out = Command::new(workspace_binary("wsc-replay"))
        .args(["--config", config.to_str().unwrap(), "--state-dir"])
        .arg(dir.path().join("state"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("could both wait for each other forever"),
        "{err}"
    );
}

#[test]
fn wsc_answers_help() {
    let out = Command::new(workspace_binary("wsc"))
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for command in ["envs", "dataset", "router", "eval", "bench"] {
        assert!(text.contains(command), "{text}");
    }
}

#[test]
fn a_closed_output_pipe_ends_wsc_quietly() {
    use std::os::unix::process::ExitStatusExt;
    // The reading end closes before wsc (which loads libtorch first) can print anything.
    let mut child = Command::new(workspace_binary("wsc"))
        .args(["envs", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}: {err}",
        out.status
    );
}

#[test]
fn a_factor_head_is_scored_on_held_out_images_and_refused_by_a_method_without_one() {
    let dir = tempfile::tempdir().unwrap();
    let phase1 = wsc_tests::Phase1::make(dir.path());
    let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let with_head = dir.path().join("vae-skewfit-pred");
    let data = dir.path().join("data");
    wsc_tests::wsc(&[
        "vae",
        "--method",
        "skewfit-pred",
        "--data",
        &s(&data),
        "--out",
        &s(&with_head),
        "--epochs",
        "1",
        "--batches-per-epoch",
        "1",
    ]);
    // The head's error on the held-out eval images, per factor.
    let head: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(with_head.join("head.json")).unwrap())
            .unwrap();
    let factors: Vec<&str> = head
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let (mse, r) = (f["mse"].as_f64().unwrap(), f["pearson"].as_f64().unwrap());
            assert!(
                mse.is_finite() && mse >= 0.0 && (-1.0..=1.0).contains(&r),
                "{head}"
            );
            f["factor"].as_str().unwrap()
        })
        .collect();
    assert_eq!(factors, ["hand_x", "hand_y", "obj_x", "obj_y"], "{head}");
    let refusal = |method: &str, vae: &std::path::Path| {
        let config = dir.path().join(format!("{method}.toml"));
        std::fs::write(&config, format!("method = \"{method}\"\n")).unwrap();
        let out = Command::new(workspace_binary("wsc-replay"))
            .args(["--insecure", "--connect-timeout", "1", "--config"])
            .arg(&config)
            .arg("--vae")
            .arg(vae)
            .arg("--state-dir")
            .arg(dir.path().join(format!("state-{method}")))
            .output()
            .unwrap();
        assert!(!out.status.success(), "{method} started");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let err = refusal("skewfit-pred", &phase1.vae);
    assert!(
        err.contains("method skewfit-pred trains a VAE with a factor head")
            && err.contains("has none"),
        "{err}"
    );
    let err = refusal("skewfit", &with_head);
    assert!(
        err.contains("method skewfit trains a VAE without a factor head")
            && err.contains("predicts hand_x, hand_y, obj_x, obj_y"),
        "{err}"
    );
}
