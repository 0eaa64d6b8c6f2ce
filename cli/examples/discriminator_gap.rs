//! Does the discriminator memorise the training images? For each checkpoint folder given, the
//! discriminator's mean logit and loss on labelled pairs of training images, on labelled pairs of the
//! held-out eval images (which it never saw), and on generated pairs. A discriminator that tells
//! training images from fakes but scores unseen real images like fakes has memorised its data.
//!
//! `cargo run --release -p wsc-cli --example discriminator_gap -- DATA CHECKPOINT_DIR...`

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tch::{Device, Kind, Tensor};
use wsc_models::disentangle::{LabelledPairs, RankLabels};
use wsc_models::rank_pairing::{images_to_tensor, RankPairing, RankPairingConfig};

const BATCH: i64 = 2048;

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let data = PathBuf::from(args.next().expect("DATA folder"));
    tch::set_num_threads(2);
    let train = wsc_envs::dataset::load(&data.join("train.npz"))?;
    let eval = wsc_envs::dataset::load(&data.join("eval.npz"))?;
    let labelled: Vec<usize> = (0..train.labelled.len())
        .filter(|&i| train.labelled[i])
        .collect();
    let sets = [&train, &eval].map(|d| {
        (
            images_to_tensor(&d.images, Device::Cpu),
            RankLabels {
                pairs: &d.pairs,
                labels: &d.labels,
                known: d.label_mask.as_deref(),
                labelled: &d.labelled,
            },
        )
    });
    println!(
        "checkpoint: mean logit, D loss, per-factor rank agreement on train pairs | eval pairs | generated pairs"
    );
    for dir in args {
        let mut model = RankPairing::new(
            train.factor_count(),
            &labelled,
            RankPairingConfig::default(),
            Device::Cpu,
        );
        let dir = PathBuf::from(dir);
        model
            .discriminator_vs
            .load(dir.join("discriminator.safetensors"))?;
        model.generator_vs.load(dir.join("generator.safetensors"))?;
        let mut sampler = ChaCha8Rng::seed_from_u64(1);
        let logit = |x1: &Tensor, x2: &Tensor, y: &Tensor| {
            tch::no_grad(|| model.discriminator.logit(x1, x2, y, false))
        };
        // Flipping label k changes the logit by 2 (2 y_k - 1)(d_k(x1) - d_k(x2)): positive where the
        // discriminator's rank score for factor k orders the pair as the label says.
        let rank_agreement = |x1: &Tensor, x2: &Tensor, y: &Tensor| -> String {
            let base = logit(x1, x2, y);
            (0..y.size()[1])
                .map(|k| {
                    let flipped = y.copy();
                    let _ = flipped.select(1, k).fill_(1.0).g_sub_(&y.select(1, k));
                    let delta = &base - logit(x1, x2, &flipped);
                    let agree = delta.gt(0.0).to_kind(Kind::Float).mean(Kind::Float);
                    format!("{:.3}", agree.double_value(&[]))
                })
                .collect::<Vec<_>>()
                .join("/")
        };
        let score = |x1: &Tensor, x2: &Tensor, y: &Tensor, real: bool| {
            let logit = logit(x1, x2, y);
            let target = if real {
                logit.ones_like()
            } else {
                logit.zeros_like()
            };
            let loss = logit.binary_cross_entropy_with_logits::<Tensor>(
                &target,
                None,
                None,
                tch::Reduction::Mean,
            );
            (
                logit.mean(Kind::Float).double_value(&[]),
                loss.double_value(&[]),
            )
        };
        let mut line = format!("{}:", dir.display());
        for (images, labels) in &sets {
            let (x1, x2, y) = LabelledPairs::new(images, labels).draw(&mut sampler, BATCH);
            let (logit, loss) = score(&x1, &x2, &y, true);
            let ranks = rank_agreement(&x1, &x2, &y);
            line += &format!(" {logit:+.2} {loss:.3} {ranks} |");
        }
        tch::manual_seed(1);
        let (z1, z2, y) = model.fake_pairs(BATCH);
        let (f1, f2) = tch::no_grad(|| {
            (
                model.generator.forward(&z1, true),
                model.generator.forward(&z2, true),
            )
        });
        let (logit, loss) = score(&f1, &f2, &y, false);
        let ranks = rank_agreement(&f1, &f2, &y);
        line += &format!(" {logit:+.2} {loss:.3} {ranks}");
        println!("{line}");
    }
    Ok(())
}
