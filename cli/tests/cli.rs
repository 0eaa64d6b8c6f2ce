//! The `wsc` binary as a user runs it; datasets are checked with NumPy as an independent reader.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

fn wsc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wsc"))
        .args(args)
        .output()
        .expect("wsc runs")
}

/// `wsc` on a CPU without oneDNN bf16 kernels, whatever this one has: oneDNN capped at AVX2 refuses
/// bf16 convolutions exactly as an AVX2-only CPU does (the same libtorch check and message).
fn wsc_on_avx2(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wsc"))
        .args(args)
        .env("ONEDNN_MAX_CPU_ISA", "AVX2")
        .output()
        .expect("wsc runs")
}

/// What `--precision auto` resolves to here, as metrics.jsonl spells it.
fn auto_precision() -> &'static str {
    match wsc_models::cpu::Bf16Support::of_this_cpu() {
        wsc_models::cpu::Bf16Support::Native => "bf16",
        _ => "f32",
    }
}

/// The `precision` of every line of a metrics.jsonl.
fn recorded_precisions(metrics: &Path) -> Vec<String> {
    std::fs::read_to_string(metrics)
        .unwrap()
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["precision"].as_str().unwrap_or("absent").to_owned()
        })
        .collect()
}

/// `wsc dataset` into `out`, asserting success.
fn dataset(env: &str, images: &str, pairs: &str, out: &Path) {
    let o = wsc(&[
        "dataset",
        "--env",
        env,
        "--images",
        images,
        "--pairs",
        pairs,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The interpreter deploy/setup installed (with numpy and mujoco); the generated cargo config exports it.
fn python() -> PathBuf {
    PathBuf::from(
        std::env::var_os("WSC_PYTHON")
            .expect("WSC_PYTHON is set by .cargo/config.toml: run deploy/setup"),
    )
}

fn numpy_check(script: &str, dir: &Path) -> String {
    let out = Command::new(python())
        .arg("-c")
        .arg(script)
        .arg(dir)
        .output()
        .expect("python runs");
    assert!(
        out.status.success(),
        "numpy check failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        stderr(&out)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

const CHECK_FORMAT: &str = r#"
import sys, numpy as np
d = sys.argv[1]
for name in ["train", "eval"]:
    z = np.load(f"{d}/{name}.npz")
    m, k = z["factors"].shape
    assert z["images"].shape == (m, 48, 48, 3) and z["images"].dtype == np.uint8, z["images"].shape
    assert z["factors"].dtype == np.float32
    assert list(z["factor_names"]) == ["hand_x", "hand_y", "obj1_x", "obj1_y", "obj2_x", "obj2_y", "obj3_x", "obj3_y"]
    n = z["pairs"].shape[0]
    assert z["pairs"].shape == (n, 2) and z["pairs"].dtype == np.int64
    assert z["labels"].shape == (n, k) and z["labels"].dtype == np.uint8
    assert z["labelled"].dtype == np.bool_ and z["labelled"].all()
    assert list(z["interest"]) == [2, 3] and z["interest"].dtype == np.int64
    p = z["pairs"]
    assert (p[:, 0] != p[:, 1]).all() and p.min() >= 0 and p.max() < m
    f = z["factors"]
    expected = (f[p[:, 0]] < f[p[:, 1]]).astype(np.uint8)
    assert (z["labels"] == expected).all(), "labels must be 1[f_k(s1) < f_k(s2)]"
    # Raw units, per factor: hand and pucks inside their boxes, in metres.
    assert f[:, 0].min() >= -0.1001 and f[:, 0].max() <= 0.1001 and f[:, 2::2].max() <= 0.151
    # Distinct images for distinct factors.
    assert len({z["images"][i].tobytes() for i in range(m)}) == m
    print(name, m, n, k)
t, e = np.load(f"{d}/train.npz"), np.load(f"{d}/eval.npz")
assert not np.array_equal(t["factors"], e["factors"]), "train and eval sets are independent"
"#;

#[test]
fn dataset_files_match_the_documented_format() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    dataset("push3", "24", "300", &out);
    let report = numpy_check(CHECK_FORMAT, &out);
    assert!(
        report.contains("train 24 300 8") && report.contains("eval 24 300 8"),
        "{report}"
    );
    let png = std::fs::read(out.join("preview.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let leftovers: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(
        leftovers.len(),
        3,
        "only the three finished files remain: {leftovers:?}"
    );
}

#[test]
fn push_hands_are_independent_by_default_and_kept_clear_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let placement = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["dataset", "--env", "push1", "--images", "6", "--pairs", "8"];
        args.extend(extra);
        args.extend(["--out", out.to_str().unwrap()]);
        let o = wsc(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        let script = "import sys, numpy as np; print(np.load(sys.argv[1] + '/train.npz')['hand_placement'][0])";
        numpy_check(script, &out).trim().to_string()
    };
    assert_eq!(placement("default", &[]), "independent");
    assert_eq!(placement("flag", &["--independent-hand"]), "independent");
    assert_eq!(
        placement("clear", &["--hand-clear-of-pucks"]),
        "clear_of_pucks"
    );
    let out = dir.path().join("door");
    let o = wsc(&[
        "dataset",
        "--env",
        "door",
        "--hand-clear-of-pucks",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--hand-clear-of-pucks applies to Push tasks only"),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}

#[test]
fn same_seed_same_files_other_seed_other_images() {
    let dir = tempfile::tempdir().unwrap();
    let make = |name: &str, seed: &str| {
        let out = dir.path().join(name);
        let o = wsc(&[
            "dataset",
            "--env",
            "pickupcolors",
            "--images",
            "12",
            "--pairs",
            "50",
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(out.join("train.npz")).unwrap()
    };
    let (a, b, c) = (make("a", "5"), make("b", "5"), make("c", "6"));
    assert!(
        a == b,
        "the same seed must reproduce the file byte for byte"
    );
    assert!(a != c);
}

#[test]
fn progress_is_logged_when_there_is_no_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p");
    let o = wsc(&[
        "dataset",
        "--env",
        "push1",
        "--images",
        "20",
        "--pairs",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let err = stderr(&o);
    assert!(err.contains("rendered 40 of 40 images"), "{err}");
}

#[test]
fn label_noise_flips_training_labels_only() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("noisy");
    let o = wsc(&[
        "dataset",
        "--env",
        "door",
        "--images",
        "16",
        "--pairs",
        "4000",
        "--noise",
        "0.2",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = numpy_check(
        r#"
import sys, numpy as np
d = sys.argv[1]
for name in ["train", "eval"]:
    z = np.load(f"{d}/{name}.npz")
    f, p, lab, ok = z["factors"], z["pairs"], z["labels"], z["labelled"]
    clean = (f[p[:, 0]] < f[p[:, 1]]).astype(np.uint8)
    assert (lab[:, ~ok] == 0).all(), "unlabelled factors carry no label"
    print(name, round(float((lab[:, ok] != clean[:, ok]).mean()), 3), float(z["label_noise"][0]))
"#,
        &out,
    );
    let rate = |name: &str| -> f64 {
        let line = report.lines().find(|l| l.starts_with(name)).unwrap();
        line.split_whitespace().nth(1).unwrap().parse().unwrap()
    };
    assert!((rate("train") - 0.2).abs() < 0.03, "{report}");
    assert_eq!(rate("eval"), 0.0, "{report}");
}

#[test]
fn unknown_task_lists_the_valid_ones() {
    let o = wsc(&["dataset", "--env", "push9", "--out", "/tmp/never-written"]);
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(
        err.contains("push9") && err.contains("pickuplightscolors") && err.contains("doorlights"),
        "{err}"
    );
    assert!(!Path::new("/tmp/never-written").exists());
}

#[test]
fn absurd_sizes_fail_before_anything_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    for args in [
        ["--images", "0"],
        ["--images", "99999999"],
        ["--pairs", "0"],
        ["--noise", "0.9"],
    ] {
        let mut all = vec!["dataset", "--env", "push1", "--out", out.to_str().unwrap()];
        all.extend(args);
        let o = wsc(&all);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(stderr(&o).contains(args[0]), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} created the output folder");
    }
}

#[test]
fn unwritable_output_folder_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let out = file.join("sub");
    let o = wsc(&[
        "dataset",
        "--env",
        "push1",
        "--images",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("a-file"), "{}", stderr(&o));
}

#[test]
fn interrupted_run_leaves_nothing_that_looks_complete() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("big");
    let mut child = Command::new(env!("CARGO_BIN_EXE_wsc"))
        .args([
            "dataset",
            "--env",
            "push1",
            "--images",
            "40000",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "the run should still have been rendering when killed"
    );
    for name in ["train.npz", "eval.npz", "preview.png"] {
        assert!(
            !out.join(name).exists(),
            "{name} exists after an interrupted run"
        );
    }
}

#[test]
fn envs_lists_every_task_with_its_factors() {
    let o = wsc(&["envs", "--json"]);
    assert!(o.status.success());
    let tasks: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let tasks = tasks.as_array().unwrap();
    assert_eq!(tasks.len(), 12);
    let door = tasks.iter().find(|t| t["name"] == "door").unwrap();
    assert_eq!(door["interest"], serde_json::json!([3]));
    assert_eq!(door["factors"][3]["name"], "door_angle");
    assert_eq!(door["factors"][0]["labelled"], false);
    let table = wsc(&["envs"]);
    let text = String::from_utf8_lossy(&table.stdout);
    assert!(
        text.contains("[obj1_x*") && text.contains("pickupcolors"),
        "{text}"
    );
}

#[test]
fn env_benchmark_runs_against_the_python_baseline() {
    let o = Command::new(env!("CARGO_BIN_EXE_wsc"))
        .args([
            "bench",
            "env",
            "--env",
            "push1,door",
            "--steps",
            "30",
            "--rounds",
            "1",
        ])
        .env("WSC_PYTHON", python())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    for task in ["push1", "door"] {
        let line = text
            .lines()
            .find(|l| l.starts_with(task))
            .unwrap_or_else(|| panic!("{text}"));
        let ratio: f64 = line
            .split_whitespace()
            .last()
            .unwrap()
            .trim_end_matches('x')
            .parse()
            .unwrap();
        assert!(ratio > 0.0, "{line}");
    }
}

#[test]
fn disentangle_then_encode_reproduces_the_recorded_correlations() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let model = dir.path().join("model");
    dataset("push1", "40", "300", &data);
    let o = wsc(&[
        "disentangle",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--iters",
        "4",
        "--eval-every",
        "2",
        "--checkpoint-every",
        "2",
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for file in [
        "encoder.safetensors",
        "z_range.json",
        "metrics.json",
        "metrics.jsonl",
        "correlation.png",
        "traversals.png",
        "model.json",
    ] {
        assert!(model.join(file).exists(), "{file}");
    }
    // traversals.png: 2 rows per factor of 9 images, each 96 px, beside labels and under a title.
    let png = std::fs::read(model.join("traversals.png")).unwrap();
    let size = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
    let (width, height) = (size(16), size(20));
    assert!(width > 9 * 96 && width < 9 * 96 + 400, "{width}");
    assert!(height > 8 * 96 && height < 8 * 96 + 300, "{height}");
    let latents = dir.path().join("eval_latents.npy");
    let o = wsc(&[
        "encode",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.join("eval.npz").to_str().unwrap(),
        "--out",
        latents.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = numpy_check(
        r#"
import sys, json, numpy as np
d = sys.argv[1]
z = np.load(f"{d}/eval_latents.npy")
f = np.load(f"{d}/data/eval.npz")["factors"]
assert z.dtype == np.float32 and z.shape == f.shape, (z.dtype, z.shape, f.shape)
recorded = json.load(open(f"{d}/model/metrics.json"))["pearson_eval"]
names = list(np.load(f"{d}/data/eval.npz")["factor_names"])
for k, name in enumerate(names):
    r = np.corrcoef(z[:, k], f[:, k])[0, 1]
    assert abs(r - recorded[name]) < 1e-4, (name, r, recorded[name])
print("ok", len(names))
"#,
        dir.path(),
    );
    assert!(report.contains("ok 4"), "{report}");

    // Resuming to a larger budget continues from the checkpoint, here in bf16 where the CPU can run
    // it (the fp32 master weights allow a change of arithmetic) and in fp32 elsewhere.
    let bf16 = wsc_models::cpu::bf16_convolutions_or_skip(
        "cli::disentangle_then_encode_reproduces_the_recorded_correlations, its bf16 resume",
    );
    let (flag, logged, recorded) = if bf16 {
        ("--bf16", "precision=Bf16", "bf16")
    } else {
        ("--precision=f32", "precision=F32", "f32")
    };
    let o = wsc(&[
        "disentangle",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--iters",
        "6",
        "--eval-every",
        "2",
        "--threads",
        "1",
        "--resume",
        flag,
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(logged), "{}", stderr(&o));
    // Each line says what arithmetic produced it: auto's choice for this CPU, then the resume's.
    assert_eq!(
        recorded_precisions(&model.join("metrics.jsonl")),
        [auto_precision(), auto_precision(), recorded]
    );
    let lines = std::fs::read_to_string(model.join("metrics.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 3, "{lines}");
    // TensorBoard opens the run folder and finds both sessions' evaluations, per factor.
    let scalars = wsc_tests::tensorboard_scalars(dir.path());
    assert_eq!(
        wsc_tests::steps(&scalars, "model/tensorboard", "loss/encoder"),
        [2, 4, 6]
    );
    assert_eq!(
        wsc_tests::steps(&scalars, "model/tensorboard", "pearson_eval/obj_x"),
        [2, 4, 6]
    );
    // The closing line reports what best/ holds, over both sessions of the run.
    let best: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(model.join("best/metrics.json")).unwrap())
            .unwrap();
    let said = format!("at iteration {} (eval pearson", best["iteration"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.lines()
            .any(|l| l.starts_with("best mean pair agreement") && l.contains(&said)),
        "{out}"
    );
}

/// `wsc disentangle` with DIR as its data and DIR/m as its output.
fn disentangle_in(dir: &Path, extra: &[&str]) -> Output {
    let (data, out) = (dir.to_str().unwrap(), dir.join("m"));
    let mut args = vec![
        "disentangle",
        "--data",
        data,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    wsc(&args)
}

#[test]
fn bf16_without_onednn_kernels_is_one_clear_line_and_auto_falls_back_to_fp32() {
    let dir = tempfile::tempdir().unwrap();
    dataset("push1", "20", "50", dir.path());
    let out = dir.path().join("m");
    // `wsc disentangle` of the tiny dataset as on an AVX2-only CPU, with `precision` flags (or none).
    let disentangle = |precision: &[&str]| {
        let (data, out) = (dir.path().to_str().unwrap(), out.to_str().unwrap());
        let mut args = vec!["disentangle", "--data", data, "--out", out];
        args.extend_from_slice(&["--iters", "2", "--eval-every", "2", "--threads", "1"]);
        args.extend_from_slice(precision);
        wsc_on_avx2(&args)
    };
    for flag in ["--bf16", "--precision=bf16"] {
        let o = disentangle(&[flag]);
        let text = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{text}");
        let errors: Vec<&str> = text.lines().filter(|l| l.contains("error")).collect();
        assert_eq!(errors.len(), 1, "{text}");
        let named = flag.replace('=', " ");
        assert!(errors[0].contains(&format!("drop {named}")), "{text}");
        assert!(errors[0].contains("AVX-512"), "{text}");
        assert!(
            !text.contains("panicked") && !text.contains("frame #"),
            "{text}"
        );
        assert!(!out.exists(), "nothing is written before the check");
    }
    let o = disentangle(&[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("chosen=F32"), "{}", stderr(&o));
    assert_eq!(recorded_precisions(&out.join("metrics.jsonl")), ["f32"]);
}

#[test]
fn explicit_bf16_products_without_native_bf16_warn_that_they_are_emulated() {
    let o = wsc_on_avx2(&[
        "bench",
        "sac",
        "--bf16",
        "--batch",
        "8",
        "--updates",
        "1",
        "--rounds",
        "1",
        "--no-baseline",
        "--threads",
        "1",
    ]);
    let text = stderr(&o);
    assert!(o.status.success(), "{text}");
    assert!(
        text.lines()
            .any(|l| l.contains("WARN") && l.contains("emulated")),
        "{text}"
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.starts_with("CPU: "), "{out}");
}

#[test]
fn disentangle_names_a_damaged_dataset() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("train.npz"), b"not an archive").unwrap();
    let o = disentangle_in(dir.path(), &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("train.npz"), "{}", stderr(&o));
}

#[test]
fn disentangle_refuses_a_learning_rate_that_is_not_positive() {
    let dir = tempfile::tempdir().unwrap();
    // `--lr=-1e-3`: joined, so clap takes the negative number as the value.
    for (flag, value) in [("--dis-lr", "--dis-lr=0"), ("--lr", "--lr=-1e-3")] {
        let o = disentangle_in(dir.path(), &[value]);
        assert!(!o.status.success());
        assert!(stderr(&o).contains(flag), "{}", stderr(&o));
    }
}

#[test]
fn vae_trains_draws_reconstructions_and_encodes() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let model = dir.path().join("vae");
    dataset("pickup", "24", "20", &data);
    let o = wsc(&[
        "vae",
        "--data",
        data.to_str().unwrap(),
        "--out",
        model.to_str().unwrap(),
        "--epochs",
        "2",
        "--batches-per-epoch",
        "3",
        "--latents",
        "16",
        "--likelihood",
        "gaussian",
        "--threads",
        "1",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info = std::fs::read_to_string(model.join("model.json")).unwrap();
    assert!(
        info.contains("\"likelihood\": \"gaussian\"") && info.contains("\"batches_per_epoch\": 3"),
        "{info}"
    );
    assert!(
        stderr(&o).contains("beta=30"),
        "Pickup tasks default to beta 30: {}",
        stderr(&o)
    );
    for file in [
        "vae.safetensors",
        "model.json",
        "losses.jsonl",
        "recon.png",
        "loss.png",
        "factors.json",
    ] {
        assert!(model.join(file).exists(), "{file}");
    }
    let latents = dir.path().join("z.npy");
    let o = wsc(&[
        "encode",
        "--model",
        model.to_str().unwrap(),
        "--data",
        data.join("eval.npz").to_str().unwrap(),
        "--out",
        latents.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // factors.json against NumPy's correlations of the same encodings with the eval factors.
    let report = numpy_check(
        "import sys, json, numpy as np\nd = sys.argv[1]\nz = np.load(d + '/z.npy')\nassert z.shape == (24, 16) and z.dtype == np.float32\nf = np.load(d + '/data/eval.npz')['factors'].astype(np.float64)\nsaved = json.load(open(d + '/vae/factors.json'))\nassert len(saved) == f.shape[1]\nfor k, s in enumerate(saved):\n    r = [np.corrcoef(z[:, j].astype(np.float64), f[:, k])[0, 1] for j in range(16)]\n    r = [x if np.isfinite(x) else 0.0 for x in r]\n    if s['pearson'] is None:\n        assert max(np.abs(r)) == 0.0, (k, r)\n        continue\n    j = int(np.argmax(np.abs(r)))\n    assert abs(abs(s['pearson']) - abs(r[j])) < 1e-4, (k, s, j, r[j])\nprint('ok')",
        dir.path(),
    );
    assert!(report.contains("ok"), "{report}");
    let scalars = wsc_tests::tensorboard_scalars(&model);
    assert_eq!(
        wsc_tests::steps(&scalars, "tensorboard", "loss/train"),
        [1, 2]
    );
}
