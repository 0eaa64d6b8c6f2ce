//! Labels a rendered dataset's images through the page, as a simulated person in headless Chromium:
//! the images are written as PNG files, imported with `wsc import`'s code, served by `wsc label`'s
//! server, answered by keyboard (each answer wrong with probability --error), and exported. The
//! result is a dataset folder that `wsc disentangle` trains on, with the rendered eval.npz beside it
//! so that its Pearson numbers can be compared with a run on simulator labels.
//!
//! ```text
//! cargo run -p wsc-labelling --example simulated_labelling -- \
//!     --sim runs/label-e2e/sim --out runs/label-e2e/page --pairs 1024 --error 0.05
//! ```

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::Instant;

use wsc_labelling::import::{self, Fit, ImportConfig};
use wsc_labelling::label_set::Factor;
use wsc_labelling::server::{LabelServer, ServerConfig};
use wsc_labelling::simulated_person::{write_pngs, Behaviour, SimulatedPerson};
use wsc_labelling::webdriver::Browser;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut sim = None;
    let mut out = None;
    let (mut pairs, mut error, mut seed) = (1024usize, 0.05f64, 0u64);
    let mut args = std::env::args().skip(1);
    while let Some(flag) = args.next() {
        let mut value = || args.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--sim" => sim = Some(PathBuf::from(value()?)),
            "--out" => out = Some(PathBuf::from(value()?)),
            "--pairs" => pairs = value()?.parse()?,
            "--error" => error = value()?.parse()?,
            "--seed" => seed = value()?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    let (sim, out) = (sim.ok_or("--sim DIR")?, out.ok_or("--out DIR")?);
    let rendered = wsc_envs::dataset::load(&sim.join("train.npz"))?;
    let k = rendered.factor_count();
    let factors = rendered
        .factors
        .as_deref()
        .ok_or("the --sim dataset has no factors")?;

    let pngs = out.with_extension("pngs");
    let names = write_pngs(&rendered.images, &pngs)?;
    let truth: HashMap<String, Vec<f32>> = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), factors[i * k..(i + 1) * k].to_vec()))
        .collect();
    let summary = import::import(
        &ImportConfig {
            images: pngs,
            out: out.clone(),
            factors: rendered
                .factor_names
                .iter()
                .map(|n| Factor {
                    name: n.clone(),
                    question: format!("{n} larger"),
                })
                .collect(),
            interest: rendered.interest.clone(),
            fit: Fit::Crop,
            convert_to_rgb: false,
        },
        |_, _| {},
    )?;
    println!(
        "imported {} images into {}",
        summary.images,
        summary.dataset.display()
    );

    let answers = pairs * k;
    let server = LabelServer::open(&ServerConfig {
        data: out.clone(),
        listen: "127.0.0.1:0".parse()?,
        target: answers as u64,
        // One person: no pair needs to be shown twice.
        share_every: u64::MAX,
        token: None,
    })?;
    let serving = server.spawn();
    let url = serving.url.clone();
    let browser = Browser::start(1000, 900)?;
    let person = SimulatedPerson {
        name: "sim".into(),
        truth,
        behaviour: Behaviour {
            error,
            unsure: 0.0,
            undo: 0.0,
            seed,
        },
    };
    let start = Instant::now();
    let given = person.label(&browser, &url, answers)?;
    let seconds = start.elapsed().as_secs_f64();
    if !serving.stop() {
        return Err("the server thread panicked".into());
    }
    let wrong = given
        .iter()
        .filter(|g| {
            let f = |i: usize| factors[i * k + g.factor];
            g.answer.rank_label() != Some(u8::from(f(g.pair[0]) < f(g.pair[1])))
        })
        .count();
    let exported = wsc_labelling::export::export(&out)?;
    std::fs::copy(sim.join("eval.npz"), out.join("eval.npz"))?;
    println!(
        "answered {} questions through the page in {seconds:.0} s ({:.1} per second); {wrong} wrong \
         ({:.2}%); exported {} rows into {}",
        given.len(),
        given.len() as f64 / seconds,
        100.0 * wrong as f64 / given.len() as f64,
        exported.rows,
        exported.dataset.display()
    );
    Ok(())
}
