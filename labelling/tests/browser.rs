//! The labelling page in a real browser: headless Chromium, driven through chromedriver by a simulated
//! person who reads the true factors of a rendered MuJoCo dataset and answers by keyboard (with
//! mistakes, Same, Can't tell and undo); two people, a restart of the server, and an export whose
//! labels must be exactly what was answered.

use std::collections::HashMap;
use std::path::Path;

use wsc_envs::dataset::{self, DatasetConfig};
use wsc_envs::sampling::{HandPlacement, PuckSpacing};
use wsc_envs::Task;
use wsc_labelling::import::{self, Fit, ImportConfig};
use wsc_labelling::label_set::{LabelSet, IMAGE_BYTES};
use wsc_labelling::server::{LabelServer, ServerConfig, Serving};
use wsc_labelling::simulated_person::{write_pngs, Behaviour, Given, SimulatedPerson};
use wsc_labelling::webdriver::Browser;
use wsc_labelling::Answer;

const FACTORS: &str = "hand_x:the hand further right,hand_y:the hand further up,\
                       obj_x:the puck further right,obj_y:the puck further up";

fn serve(data: &Path, share_every: u64) -> Serving {
    LabelServer::open(&ServerConfig {
        data: data.to_path_buf(),
        listen: "127.0.0.1:0".parse().unwrap(),
        target: 60,
        share_every,
        token: None,
    })
    .expect("server starts")
    .spawn()
}

#[test]
fn a_simulated_person_labels_through_the_page_and_the_export_is_what_they_answered() {
    let work = tempfile::tempdir().unwrap();
    // A rendered push1 dataset: its images become the user's files, its factors the person's eyes.
    let sim = work.path().join("sim");
    let config = DatasetConfig {
        task: Task::by_name("push1").unwrap(),
        images: 16,
        pairs: 1,
        noise: 0.0,
        seed: 3,
        hand: HandPlacement::ClearOfPucks,
        train_pucks: PuckSpacing::Apart,
    };
    dataset::generate(&config, &sim, |_, _, _| {}).unwrap();
    let rendered = dataset::load(&sim.join("train.npz")).unwrap();
    let pngs = work.path().join("pngs");
    let names = write_pngs(&rendered.images, &pngs).unwrap();
    std::fs::write(pngs.join("broken.png"), b"not a png").unwrap();
    std::fs::write(pngs.join("notes.txt"), b"a note").unwrap();
    let factors = rendered.factors.as_deref().unwrap();
    let k = rendered.factor_count();
    let truth: HashMap<String, Vec<f32>> = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), factors[i * k..(i + 1) * k].to_vec()))
        .collect();

    let data = work.path().join("mine");
    let summary = import::import(
        &ImportConfig {
            images: pngs.clone(),
            out: data.clone(),
            factors: import::parse_factors(FACTORS).unwrap(),
            interest: vec![2, 3],
            fit: Fit::Crop,
            convert_to_rgb: false,
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(summary.images, 16);
    let mut skipped: Vec<&str> = summary.skipped.iter().map(|s| s.file.as_str()).collect();
    skipped.sort();
    assert_eq!(skipped, ["broken.png", "notes.txt"]);
    let imported = LabelSet::read(&summary.dataset).unwrap();
    assert_eq!(
        imported.images, rendered.images,
        "48 x 48 files import unchanged"
    );
    assert_eq!(imported.source_files, names);

    let person = |name: &str, seed: u64| SimulatedPerson {
        name: name.into(),
        truth: truth.clone(),
        behaviour: Behaviour {
            error: 0.1,
            unsure: 0.15,
            undo: 0.1,
            seed,
        },
    };
    let browser = Browser::start(1000, 900).expect("headless chromium starts");
    let running = serve(&data, 3);
    let ann = person("ann", 1).label(&browser, &running.url, 30).unwrap();
    // The page as a person sees it, for the README when asked for.
    let shot = work.path().join("page.png");
    browser.screenshot(&shot).unwrap();
    assert!(std::fs::read(&shot).unwrap().starts_with(b"\x89PNG"));
    if let Some(path) = std::env::var_os("WSC_LABEL_SCREENSHOT") {
        std::fs::copy(&shot, path).unwrap();
    }
    // A crash of the server loses nothing: a new server on the same journal, and Bob joins. The
    // shared pairs (every third) reach him too, so the page reports agreement.
    assert!(running.stop());
    let running = serve(&data, 3);
    let bob_url = format!("{}&labeller=bob", running.url);
    let bob = person("bob", 2).label(&browser, &bob_url, 30).unwrap();
    let agreement: serde_json::Value = browser
        .execute(
            "return document.getElementById('agreement-text').textContent;",
            serde_json::json!([]),
        )
        .unwrap();
    assert!(
        agreement.as_str().unwrap().contains("yours")
            && !agreement.as_str().unwrap().contains("yours none"),
        "Bob shares pairs with Ann: {agreement}"
    );
    assert!(running.stop());

    let exported = wsc_labelling::export::export(&data).unwrap();
    let set = LabelSet::read(&data.join("train.npz")).unwrap();
    assert_eq!(set.images.len(), 16 * IMAGE_BYTES);
    let check = |who: &str, given: &[Given]| {
        for g in given {
            let row = set
                .rows
                .iter()
                .find(|r| r.labeller == who && r.pair == g.pair);
            match row {
                Some(row) => assert_eq!(row.answers[g.factor], Some(g.answer), "{who} {g:?}"),
                // Only rows with no ordered answer at all are left out of the export.
                None => assert!(given
                    .iter()
                    .filter(|h| h.pair == g.pair)
                    .all(|h| h.answer.rank_label().is_none())),
            }
        }
        let in_rows: usize = set
            .rows
            .iter()
            .filter(|r| r.labeller == who)
            .map(|r| r.answers.iter().flatten().count())
            .sum();
        let ordered_pairs: Vec<[usize; 2]> = given
            .iter()
            .filter(|g| g.answer.rank_label().is_some())
            .map(|g| g.pair)
            .collect();
        let expected = given
            .iter()
            .filter(|g| ordered_pairs.contains(&g.pair))
            .count();
        assert_eq!(
            in_rows, expected,
            "{who}: every answer of an exported row is there"
        );
    };
    check("ann", &ann);
    check("bob", &bob);
    assert_eq!(exported.labellers, 2);
    assert!(
        ann.iter().any(|g| g.answer.rank_label().is_none()),
        "Same or Can't tell was exercised"
    );

    // What `wsc disentangle` reads: labels y = 1[f(left) < f(right)] where known, the rest masked.
    let d = dataset::load(&data.join("train.npz")).unwrap();
    assert_eq!(d.factors, None);
    let mask = d.label_mask.as_deref().unwrap();
    for (i, row) in set.rows.iter().enumerate() {
        assert_eq!(d.pairs[i], row.pair);
        for (f, a) in row.answers.iter().enumerate() {
            let label = a.and_then(Answer::rank_label);
            assert_eq!(mask[i * k + f], label.is_some());
            if let Some(y) = label {
                assert_eq!(d.labels[i * k + f], y);
            }
        }
    }
}
