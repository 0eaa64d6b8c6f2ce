//! A real (tiny) training run: outputs, exact resume, and refusal of runs that go non-finite.

use std::path::Path;

use wsc_models::disentangle::{
    self, DisentangleConfig, DisentangleError, Event, ImagesWithFactors, RankLabels,
};
use wsc_models::rank_pairing::RankPairingConfig;

struct Data {
    images: Vec<u8>,
    factors: Vec<f32>,
    pairs: Vec<[usize; 2]>,
    labels: Vec<u8>,
}

/// 12 images whose brightness of one channel encodes factor 0; factor 1 is noise.
fn data() -> Data {
    let m = 12;
    let mut images = Vec::new();
    let mut factors = Vec::new();
    for i in 0..m {
        let level = (i * 20) as u8;
        images.extend((0..48 * 48).flat_map(|p| [level, (p % 7) as u8 * 10, 30]));
        factors.extend([i as f32, ((i * 7) % 5) as f32]);
    }
    let pairs: Vec<[usize; 2]> = (0..30)
        .map(|i| [i % m, (i * 5 + 1) % m])
        .filter(|p| p[0] != p[1])
        .collect();
    let labels = pairs
        .iter()
        .flat_map(|&[a, b]| {
            [
                u8::from(factors[2 * a] < factors[2 * b]),
                u8::from(factors[2 * a + 1] < factors[2 * b + 1]),
            ]
        })
        .collect();
    Data {
        images,
        factors,
        pairs,
        labels,
    }
}

fn config(iters: u64) -> DisentangleConfig {
    DisentangleConfig {
        iters,
        seed: 4,
        eval_every: 2,
        checkpoint_every: 2,
        factor_names: vec!["a".into(), "b".into()],
        interest: vec![0],
        model: RankPairingConfig {
            batch: 4,
            ..Default::default()
        },
        lr_drops: Default::default(),
    }
}

fn run(
    d: &Data,
    cfg: &DisentangleConfig,
    out: &Path,
    resume: bool,
) -> Result<Vec<Event>, DisentangleError> {
    let set = ImagesWithFactors {
        images: &d.images,
        factors: Some(&d.factors),
    };
    let labels = RankLabels {
        pairs: &d.pairs,
        labels: &d.labels,
        known: None,
        labelled: &[true, false],
    };
    let mut events = Vec::new();
    disentangle::train(cfg, set, labels, set, out, resume, |e| events.push(e))?;
    Ok(events)
}

/// One test function runs the scenarios in order: training runs on other test threads in between were
/// seen to break bit-exact agreement between two runs of this thread (torch's process-wide state), which
/// no single `wsc disentangle` process is exposed to.
#[test]
fn training_runs() {
    training_writes_every_output_and_resumes_exactly();
    a_run_that_goes_nan_stops_and_keeps_the_last_good_checkpoint();
    resuming_without_a_checkpoint_is_a_clear_error();
    a_learning_rate_drop_applies_from_its_iteration();
}

fn training_writes_every_output_and_resumes_exactly() {
    let d = data();
    let straight = tempfile::tempdir().unwrap();
    run(&d, &config(5), straight.path(), false).unwrap();
    for file in [
        "model.json",
        "encoder.safetensors",
        "z_range.json",
        "metrics.json",
        "metrics.jsonl",
        "checkpoint/state.json",
    ] {
        assert!(straight.path().join(file).exists(), "{file}");
    }
    let jsonl = std::fs::read_to_string(straight.path().join("metrics.jsonl")).unwrap();
    assert_eq!(
        jsonl.lines().count(),
        3,
        "evaluations at 2, 4 and the end (5):\n{jsonl}"
    );
    let z: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(straight.path().join("z_range.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(z["dims"][0]["interest"], true);
    assert_eq!(z["dims"][1]["interest"], false);
    assert!(z["dims"][0]["min"].as_f64().unwrap() <= z["dims"][0]["max"].as_f64().unwrap());

    let again = tempfile::tempdir().unwrap();
    run(&d, &config(5), again.path(), false).unwrap();
    assert!(
        std::fs::read(straight.path().join("encoder.safetensors")).unwrap()
            == std::fs::read(again.path().join("encoder.safetensors")).unwrap(),
        "two identical runs must agree"
    );

    // Three iterations, stop, resume to five: the same encoder bit for bit.
    let split = tempfile::tempdir().unwrap();
    run(&d, &config(3), split.path(), false).unwrap();
    let events = run(&d, &config(5), split.path(), true).unwrap();
    let first = events.iter().find_map(|e| match e {
        Event::Iteration { iteration, .. } => Some(*iteration),
        _ => None,
    });
    assert_eq!(
        first,
        Some(4),
        "resumed after the checkpoint at iteration 3"
    );
    let a = std::fs::read(straight.path().join("encoder.safetensors")).unwrap();
    let b = std::fs::read(split.path().join("encoder.safetensors")).unwrap();
    assert!(a == b, "resuming must reproduce the uninterrupted run");
    let (info, _, _) = disentangle::load_encoder(split.path()).unwrap();
    assert_eq!((info.latents, info.iterations), (2, 5));

    // best/ holds the evaluation of the highest mean pair agreement, across the resume too.
    let best_of = |dir: &Path| -> (u64, Vec<u8>) {
        let records: Vec<disentangle::EvalRecord> =
            std::fs::read_to_string(dir.join("metrics.jsonl"))
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
        for r in &records {
            let a = &r.pair_agreement;
            assert!(
                a.len() == 2 && a[1].is_none(),
                "factor b is unlabelled: {a:?}"
            );
            assert!((0.0..=1.0).contains(&a[0].unwrap()), "{a:?}");
        }
        // The first of equal scores is kept: a later one must beat it.
        let best = records.iter().fold(&records[0], |b, r| {
            if r.mean_pair_agreement() > b.mean_pair_agreement() {
                r
            } else {
                b
            }
        });
        let best_dir = dir.join(disentangle::BEST);
        let (info, _, _) = disentangle::load_encoder(&best_dir).unwrap();
        assert_eq!(info.iterations, best.iteration, "{records:?}");
        let metrics: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(best_dir.join("metrics.json")).unwrap())
                .unwrap();
        assert_eq!(
            metrics["pair_agreement"]["a"],
            best.pair_agreement[0].unwrap()
        );
        assert!(best_dir.join("z_range.json").exists());
        (
            best.iteration,
            std::fs::read(best_dir.join("encoder.safetensors")).unwrap(),
        )
    };
    // Split where the uninterrupted run also evaluates, so both runs choose among the same evaluations.
    let split_at_4 = tempfile::tempdir().unwrap();
    run(&d, &config(4), split_at_4.path(), false).unwrap();
    run(&d, &config(5), split_at_4.path(), true).unwrap();
    assert!(
        best_of(straight.path()) == best_of(split_at_4.path()),
        "a resumed run must choose the same best model"
    );
    best_of(split.path());
}

fn a_run_that_goes_nan_stops_and_keeps_the_last_good_checkpoint() {
    let d = data();
    let dir = tempfile::tempdir().unwrap();
    run(&d, &config(2), dir.path(), false).unwrap();
    let good = std::fs::read(dir.path().join("checkpoint/encoder.safetensors")).unwrap();
    let mut broken = config(6);
    broken.model.lr = f64::NAN;
    let err = run(&d, &broken, dir.path(), true).unwrap_err();
    match &err {
        DisentangleError::NonFinite { iteration, .. } => assert!(*iteration <= 4, "{err}"),
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("iteration"), "{err}");
    assert_eq!(
        std::fs::read(dir.path().join("checkpoint/encoder.safetensors")).unwrap(),
        good
    );
}

fn resuming_without_a_checkpoint_is_a_clear_error() {
    let d = data();
    let dir = tempfile::tempdir().unwrap();
    let err = run(&d, &config(2), dir.path(), true)
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("cannot resume") && err.contains("state.json"),
        "{err}"
    );
}

fn a_learning_rate_drop_applies_from_its_iteration() {
    let d = data();
    // The encoder's weights, without the spectral norms' power-iteration vectors (which move in every
    // training forward whatever the learning rate).
    let weights = |dir: &Path| {
        let (_, vs, _) = disentangle::load_encoder(dir).unwrap();
        let mut named: Vec<_> = vs
            .variables()
            .into_iter()
            .filter(|(name, _)| !name.contains("sn_"))
            .collect();
        named.sort_by(|a, b| a.0.cmp(&b.0));
        named.into_iter().map(|(_, t)| t).collect::<Vec<_>>()
    };
    let same = |a: &[tch::Tensor], b: &[tch::Tensor]| a.iter().zip(b).all(|(x, y)| x.equal(y));
    let two = tempfile::tempdir().unwrap();
    run(&d, &config(2), two.path(), false).unwrap();
    let frozen = tempfile::tempdir().unwrap();
    let drop = |after| DisentangleConfig {
        lr_drops: disentangle::LearningRateDrops {
            after: vec![after],
            factor: 0.0,
        },
        ..config(4)
    };
    run(&d, &drop(2), frozen.path(), false).unwrap();
    assert!(
        same(&weights(two.path()), &weights(frozen.path())),
        "a zero rate after iteration 2 keeps the weights of iteration 2"
    );
    let later = tempfile::tempdir().unwrap();
    run(&d, &drop(3), later.path(), false).unwrap();
    assert!(
        !same(&weights(two.path()), &weights(later.path())),
        "iteration 3 still learns when the drop comes after it"
    );
}
