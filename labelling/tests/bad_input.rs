//! What a user can get wrong, and what a hostile or stale page can send: each is a clear error or a
//! refused request, and no stored answer is lost.

use std::path::{Path, PathBuf};

use image::{GrayImage, Luma, Rgb, RgbImage};
use serde_json::{json, Value};
use wsc_labelling::import::{self, Fit, ImportConfig};
use wsc_labelling::journal::{self, Journal};
use wsc_labelling::label_set::LabelSet;
use wsc_labelling::server::{LabelServer, ServerConfig, Serving, TOKEN_HEADER};
use wsc_labelling::LabellingError;

fn config(images: &Path, out: &Path) -> ImportConfig {
    ImportConfig {
        images: images.to_path_buf(),
        out: out.to_path_buf(),
        factors: import::parse_factors("x:the square further right").unwrap(),
        interest: vec![],
        fit: Fit::Crop,
        convert_to_rgb: false,
    }
}

/// A folder of `n` distinct RGB images.
fn folder(dir: &Path, n: u8) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    for i in 0..n {
        RgbImage::from_pixel(64, 64, Rgb([i * 20, 100, 200]))
            .save(dir.join(format!("{i}.png")))
            .unwrap();
    }
    dir.to_path_buf()
}

fn imported(root: &Path, name: &str, n: u8) -> PathBuf {
    let out = root.join(name);
    import::import(
        &config(&folder(&root.join(format!("{name}-images")), n), &out),
        |_, _| {},
    )
    .unwrap();
    out
}

#[test]
fn a_folder_without_images_or_with_mixed_channels_is_refused_and_nothing_is_written() {
    let root = tempfile::tempdir().unwrap();
    let empty = root.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    std::fs::write(empty.join("readme.txt"), "no images here").unwrap();
    let out = root.path().join("out");
    let err = import::import(&config(&empty, &out), |_, _| {}).unwrap_err();
    assert!(
        err.to_string().contains("holds no PNG or JPEG images"),
        "{err}"
    );
    assert!(!out.join("train.npz").exists());

    let mixed = root.path().join("mixed");
    std::fs::create_dir_all(&mixed).unwrap();
    RgbImage::from_pixel(10, 10, Rgb([1, 2, 3]))
        .save(mixed.join("a.png"))
        .unwrap();
    GrayImage::from_pixel(10, 10, Luma([9]))
        .save(mixed.join("b.png"))
        .unwrap();
    std::fs::write(mixed.join("c.jpg"), b"\xff\xd8 truncated jpeg").unwrap();
    let err = import::import(&config(&mixed, &out), |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("mix channel counts") && err.contains("a.png") && err.contains("b.png"),
        "{err}"
    );
    assert!(!out.join("train.npz").exists(), "nothing half-written");
    let converted = import::import(
        &ImportConfig {
            convert_to_rgb: true,
            ..config(&mixed, &out)
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(converted.images, 2);
    assert_eq!(converted.skipped.len(), 1);
    assert_eq!(converted.skipped[0].file, "c.jpg");
    let set = LabelSet::read(&converted.dataset).unwrap();
    assert_eq!(&set.image(1)[..3], &[9, 9, 9], "grey repeated into RGB");
    // A second import into the same folder would lose its labels.
    let err = import::import(&config(&mixed, &out), |_, _| {}).unwrap_err();
    assert!(err.to_string().contains("already exists"), "{err}");
}

#[test]
fn crop_keeps_the_centre_and_pad_keeps_everything() {
    // 96 x 48: left third red, middle third green, right third blue.
    let wide = RgbImage::from_fn(96, 48, |x, _| match x / 32 {
        0 => Rgb([255, 0, 0]),
        1 => Rgb([0, 255, 0]),
        _ => Rgb([0, 0, 255]),
    });
    let image = image::DynamicImage::ImageRgb8(wide);
    let crop = import::to_dataset_image(&image, Fit::Crop);
    assert_eq!(crop.dimensions(), (48, 48));
    // The centre square spans x = 24..72: red, green and blue at its left edge, middle and right edge.
    assert_eq!(crop.get_pixel(0, 24)[0], 255);
    assert_eq!(crop.get_pixel(24, 24)[1], 255);
    assert_eq!(crop.get_pixel(47, 24)[2], 255);
    let pad = import::to_dataset_image(&image, Fit::Pad);
    // Padded to 96 x 96 and halved: 12 black rows above and below, all three colours kept.
    assert_eq!(*pad.get_pixel(24, 2), Rgb([0, 0, 0]));
    assert_eq!(*pad.get_pixel(24, 45), Rgb([0, 0, 0]));
    assert_eq!(pad.get_pixel(2, 24)[0], 255);
    assert_eq!(pad.get_pixel(45, 24)[2], 255);
}

#[test]
fn a_journal_from_another_dataset_is_refused_and_left_as_it_is() {
    let root = tempfile::tempdir().unwrap();
    let a = imported(root.path(), "a", 4);
    let b = imported(root.path(), "b", 5);
    let set_a = LabelSet::read(&a.join("train.npz")).unwrap();
    let names = vec!["x".to_string()];
    drop(Journal::open(&a.join(journal::FILE_NAME), &set_a.id(), &names).unwrap());
    std::fs::copy(a.join(journal::FILE_NAME), b.join(journal::FILE_NAME)).unwrap();
    let before = std::fs::read(b.join(journal::FILE_NAME)).unwrap();
    let err = LabelServer::open(&ServerConfig {
        data: b.clone(),
        listen: "127.0.0.1:0".parse().unwrap(),
        target: 10,
        share_every: 10,
        token: None,
    })
    .err()
    .expect("refused");
    assert!(matches!(err, LabellingError::Journal { .. }), "{err}");
    assert!(err.to_string().contains("belongs to dataset"), "{err}");
    let err = wsc_labelling::export::export(&b).unwrap_err();
    assert!(err.to_string().contains("belongs to dataset"), "{err}");
    assert_eq!(std::fs::read(b.join(journal::FILE_NAME)).unwrap(), before);
}

#[test]
fn a_torn_last_record_is_dropped_and_damage_elsewhere_is_an_error() {
    let root = tempfile::tempdir().unwrap();
    let path = root.path().join(journal::FILE_NAME);
    let names = vec!["x".to_string()];
    // A crash right after creating the file leaves it empty: it becomes a fresh journal.
    std::fs::write(&path, b"").unwrap();
    drop(Journal::open(&path, "d1", &names).unwrap());
    let whole = std::fs::read(&path).unwrap();
    assert!(whole.starts_with(b"{\"kind\":\"header\""));
    let mut torn = whole.clone();
    torn.extend_from_slice(br#"{"kind":"answer","id":0,"labeller":"ann","pai"#);
    std::fs::write(&path, &torn).unwrap();
    let journal = Journal::open(&path, "d1", &names).unwrap();
    assert_eq!(journal.standing().count(), 0);
    drop(journal);
    assert_eq!(
        std::fs::read(&path).unwrap(),
        whole,
        "trimmed to the last whole record"
    );

    let mut damaged = whole.clone();
    damaged.extend_from_slice(b"garbage\n");
    damaged.extend_from_slice(&whole[whole.iter().position(|&b| b == b'\n').unwrap() + 1..]);
    damaged.extend_from_slice(br#"{"kind":"undo","id":0,"labeller":"ann","at_ms":0}"#);
    damaged.push(b'\n');
    std::fs::write(&path, &damaged).unwrap();
    let err = Journal::open(&path, "d1", &names).unwrap_err();
    assert!(err.to_string().contains("line 2"), "{err}");
    assert_eq!(std::fs::read(&path).unwrap(), damaged, "left as it is");
}

fn call(r: &Serving, method: &str, path: &str, token: Option<&str>, body: &str) -> (u16, Value) {
    let mut request = ureq::request(method, &format!("{}{path}", r.base));
    if let Some(t) = token {
        request = request.set(TOKEN_HEADER, t);
    }
    let reply = if method == "GET" {
        request.call()
    } else {
        request
            .set("Content-Type", "application/json")
            .send_string(body)
    };
    let reply = match reply {
        Ok(r) => r,
        Err(ureq::Error::Status(_, r)) => r,
        Err(e) => panic!("{e}"),
    };
    let status = reply.status();
    (status, reply.into_json().unwrap_or(Value::Null))
}

#[test]
fn answers_the_server_did_not_ask_for_are_refused_and_store_nothing() {
    let root = tempfile::tempdir().unwrap();
    let data = imported(root.path(), "d", 6);
    let server = LabelServer::open(&ServerConfig {
        data: data.clone(),
        listen: "127.0.0.1:0".parse().unwrap(),
        target: 10,
        share_every: 10,
        token: Some("s3cret".into()),
    })
    .unwrap();
    let running = server.spawn();
    let token = Some(running.token.as_str());
    let journal_len = || {
        std::fs::read_to_string(data.join(journal::FILE_NAME))
            .unwrap()
            .lines()
            .count()
    };

    let (status, _) = call(&running, "GET", "/api/state?labeller=ann", None, "");
    assert_eq!(status, 403, "no token");
    let (status, _) = call(
        &running,
        "GET",
        "/api/state?labeller=ann",
        Some("wrong!"),
        "",
    );
    assert_eq!(status, 403, "wrong token");
    let (status, _) = call(&running, "GET", "/?token=nope", None, "");
    assert_eq!(status, 403, "the page itself needs the token");
    let (status, state) = call(&running, "GET", "/api/state?labeller=ann", token, "");
    assert_eq!(status, 200);
    let asked = state["question"]["id"].as_u64().unwrap();

    let answer =
        |who: &str, id: u64| json!({"labeller": who, "question": id, "answer": "left"}).to_string();
    for (body, expected) in [
        (answer("ann", asked + 7), 409),
        (answer("bob", asked), 409),
        (answer("<script>", asked), 400),
        ("{not json".to_string(), 400),
        (
            json!({"labeller": "ann", "question": asked, "answer": "maybe"}).to_string(),
            400,
        ),
        ("x".repeat(10_000), 413),
    ] {
        let (status, reply) = call(&running, "POST", "/api/answer", token, &body);
        assert_eq!(status, expected, "{body:.60} -> {reply}");
        assert!(reply["error"].is_string(), "a refusal says why: {reply}");
    }
    let (status, _) = call(&running, "POST", "/api/answer", None, &answer("ann", asked));
    assert_eq!(status, 403);
    assert_eq!(journal_len(), 1, "only the header: nothing was stored");
    let (status, _) = call(
        &running,
        "POST",
        "/api/undo",
        token,
        r#"{"labeller":"ann"}"#,
    );
    assert_eq!(status, 409, "nothing to undo");

    let (status, state) = call(
        &running,
        "POST",
        "/api/answer",
        token,
        &answer("ann", asked),
    );
    assert_eq!(status, 200);
    assert_eq!(state["answered_by_you"], 1);
    assert_eq!(journal_len(), 2);
    // The same answer again is for a question no longer waiting.
    let (status, _) = call(
        &running,
        "POST",
        "/api/answer",
        token,
        &answer("ann", asked),
    );
    assert_eq!(status, 409);
    assert_eq!(journal_len(), 2);
    let (status, _) = call(&running, "GET", "/images/6.png?token=s3cret", None, "");
    assert_eq!(status, 404, "there are images 0 to 5");
}
