//! Datasets read back from disk: what `generate` wrote, and damaged files that must be refused by name.

use std::path::Path;

use wsc_envs::dataset::{self, DatasetConfig};
use wsc_envs::npz::{read_npz, write_npz, NpyArray, NpyData};
use wsc_envs::sampling::{HandPlacement, PuckSpacing};
use wsc_envs::Task;

fn generated(dir: &Path) -> std::path::PathBuf {
    let config = DatasetConfig {
        task: Task::by_name("push2").unwrap(),
        images: 10,
        pairs: 40,
        noise: 0.0,
        seed: 1,
        hand: HandPlacement::ClearOfPucks,
        train_pucks: PuckSpacing::Apart,
    };
    dataset::generate(&config, dir, |_, _, _| {}).unwrap().train
}

#[test]
fn a_generated_dataset_loads_with_consistent_labels() {
    let dir = tempfile::tempdir().unwrap();
    let d = dataset::load(&generated(dir.path())).unwrap();
    assert_eq!((d.len(), d.factor_count(), d.pairs.len()), (10, 6, 40));
    assert_eq!(d.interest, vec![2, 3]);
    assert_eq!(d.factor_names[2], "obj1_x");
    assert_eq!(d.label_mask, None, "simulator labels are all known");
    let factors = d
        .factors
        .as_deref()
        .expect("a generated dataset has true factors");
    for (i, [a, b]) in d.pairs.iter().enumerate() {
        for k in 0..6 {
            assert_eq!(
                d.labels[i * 6 + k],
                u8::from(factors[a * 6 + k] < factors[b * 6 + k])
            );
        }
    }
}

#[test]
fn an_independent_hand_is_posed_exactly_and_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let config = DatasetConfig {
        task: Task::by_name("push1").unwrap(),
        images: 24,
        pairs: 40,
        noise: 0.0,
        seed: 2,
        hand: HandPlacement::Independent,
        train_pucks: PuckSpacing::Apart,
    };
    let summary = dataset::generate(&config, dir.path(), |_, _, _| {}).unwrap();
    assert_eq!(summary.max_correction, 0.0, "posed, not settled");
    let arrays = read_npz(std::fs::File::open(&summary.train).unwrap()).unwrap();
    assert_eq!(
        arrays["hand_placement"].data,
        NpyData::Str(vec!["independent".into()])
    );
    assert_eq!(dataset::load(&summary.train).unwrap().len(), 24);
}

#[test]
fn overlapping_pucks_are_in_the_training_set_only() {
    let dir = tempfile::tempdir().unwrap();
    let config = DatasetConfig {
        task: Task::by_name("push3").unwrap(),
        images: 30,
        pairs: 40,
        noise: 0.0,
        seed: 3,
        hand: HandPlacement::Independent,
        train_pucks: PuckSpacing::MayOverlap,
    };
    let summary = dataset::generate(&config, dir.path(), |_, _, _| {}).unwrap();
    assert_eq!(summary.max_correction, 0.0, "posed, not settled");
    let closest_pucks = |path: &Path| {
        let d = dataset::load(path).unwrap();
        (0..d.len())
            .map(|i| {
                let f = &d.factors.as_deref().unwrap()[i * 8..(i + 1) * 8];
                let gap = |a: usize, b: usize| {
                    (f[2 + 2 * a] - f[2 + 2 * b]).hypot(f[3 + 2 * a] - f[3 + 2 * b])
                };
                gap(0, 1).min(gap(0, 2)).min(gap(1, 2))
            })
            .fold(f32::INFINITY, f32::min)
    };
    // Pucks are 8 cm wide: closer than that they interpenetrate.
    assert!(closest_pucks(&summary.train) < 0.05);
    assert!(closest_pucks(&summary.eval) >= 0.08);
    for (path, spacing) in [(&summary.train, "may_overlap"), (&summary.eval, "apart")] {
        let arrays = read_npz(std::fs::File::open(path).unwrap()).unwrap();
        assert_eq!(
            arrays["puck_spacing"].data,
            NpyData::Str(vec![spacing.into()])
        );
    }
}

/// Rewrites `path` with `change` applied to its arrays, then returns the load error.
fn damaged(
    path: &Path,
    change: impl FnOnce(&mut std::collections::BTreeMap<String, NpyArray>),
) -> String {
    let mut arrays = read_npz(std::fs::File::open(path).unwrap()).unwrap();
    change(&mut arrays);
    let list: Vec<(&str, NpyArray)> = arrays
        .iter()
        .map(|(k, v)| (k.as_str(), v.clone()))
        .collect();
    let out = path.with_file_name("damaged.npz");
    write_npz(std::fs::File::create(&out).unwrap(), &list).unwrap();
    dataset::load(&out).unwrap_err().to_string()
}

#[test]
fn damaged_datasets_are_refused_naming_the_array() {
    let dir = tempfile::tempdir().unwrap();
    let path = generated(dir.path());
    let err = damaged(&path, |a| {
        a.remove("pairs");
    });
    assert!(err.contains("array pairs is missing"), "{err}");

    let err = damaged(&path, |a| {
        a.insert(
            "images".into(),
            NpyArray::new(vec![10, 32, 32, 3], NpyData::U8(vec![0; 10 * 32 * 32 * 3])),
        );
    });
    assert!(
        err.contains("array images should be uint8 (M, 48, 48, 3)")
            && err.contains("[10, 32, 32, 3]"),
        "{err}"
    );

    let err = damaged(&path, |a| {
        a.insert(
            "images".into(),
            NpyArray::new(
                vec![10, 48, 48, 3],
                NpyData::F32(vec![0.0; 10 * 48 * 48 * 3]),
            ),
        );
    });
    assert!(
        err.contains("images") && err.contains("found float32"),
        "{err}"
    );

    let err = damaged(&path, |a| {
        a.insert(
            "labels".into(),
            NpyArray::new(vec![40, 5], NpyData::U8(vec![0; 200])),
        );
    });
    assert!(
        err.contains("array labels should be uint8 (40, 6)"),
        "{err}"
    );

    let err = damaged(&path, |a| {
        a.insert(
            "pairs".into(),
            NpyArray::new(vec![1, 2], NpyData::I64(vec![3, 3])),
        );
        a.insert(
            "labels".into(),
            NpyArray::new(vec![1, 6], NpyData::U8(vec![0; 6])),
        );
    });
    assert!(err.contains("pairs row 0"), "{err}");

    let err = damaged(&path, |a| {
        a.insert(
            "interest".into(),
            NpyArray::new(vec![1], NpyData::I64(vec![9])),
        );
    });
    assert!(err.contains("interest"), "{err}");
}

#[test]
fn factors_and_the_label_mask_are_optional_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let path = generated(dir.path());
    let mut arrays = read_npz(std::fs::File::open(&path).unwrap()).unwrap();
    arrays.remove("factors");
    let mut mask = vec![true; 40 * 6];
    mask[7] = false;
    arrays.insert(
        "label_mask".into(),
        NpyArray::new(vec![40, 6], NpyData::Bool(mask.clone())),
    );
    let list: Vec<(&str, NpyArray)> = arrays
        .iter()
        .map(|(k, v)| (k.as_str(), v.clone()))
        .collect();
    let imported = path.with_file_name("imported.npz");
    write_npz(std::fs::File::create(&imported).unwrap(), &list).unwrap();
    let d = dataset::load(&imported).unwrap();
    assert_eq!((d.factors, d.label_mask), (None, Some(mask)));

    let err = damaged(&path, |a| {
        a.insert(
            "label_mask".into(),
            NpyArray::new(vec![40, 5], NpyData::Bool(vec![true; 200])),
        );
    });
    assert!(err.contains("label_mask should be bool (40, 6)"), "{err}");
    let err = damaged(&path, |a| {
        a.insert(
            "factors".into(),
            NpyArray::new(vec![10, 5], NpyData::F32(vec![0.0; 50])),
        );
    });
    assert!(
        err.contains("array factors should be float32 (10, 6)"),
        "{err}"
    );
}
