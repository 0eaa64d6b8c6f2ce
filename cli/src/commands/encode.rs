//! `wsc encode`: a dataset's images through a trained encoder, as mean latents in a `.npy`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use wsc_envs::npz::{read_npz, NpyArray, NpyData};
use wsc_models::rank_pairing::{encode_means, images_to_tensor};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output folder of `wsc disentangle`.
    #[arg(long)]
    model: PathBuf,
    /// An .npz with an `images` array (uint8, M x 48 x 48 x 3).
    #[arg(long)]
    data: PathBuf,
    /// Where to write the (M, K) float32 mean latents.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (info, _vs, encoder) = wsc_models::disentangle::load_encoder(&args.model)
        .with_context(|| format!("loading the model in {}", args.model.display()))?;
    let file = std::fs::File::open(&args.data)
        .with_context(|| format!("opening {}", args.data.display()))?;
    let mut arrays = read_npz(std::io::BufReader::new(file))
        .with_context(|| format!("reading {}", args.data.display()))?;
    let Some(images) = arrays.remove("images") else {
        bail!("{}: array images is missing", args.data.display());
    };
    let (NpyData::U8(bytes), [m, 48, 48, 3]) = (&images.data, images.shape.as_slice()) else {
        bail!(
            "{}: array images should be uint8 (M, 48, 48, 3), found {} {:?}",
            args.data.display(),
            images.dtype_name(),
            images.shape
        );
    };
    let means = encode_means(&encoder, &images_to_tensor(bytes, tch::Device::Cpu));
    let values = Vec::<f32>::try_from(&means.flatten(0, -1)).context("reading the latents")?;
    let array = NpyArray::new(vec![*m, info.latents], NpyData::F32(values));
    wsc_envs::dataset::write_atomically(&args.out, |w| {
        std::io::Write::write_all(w, &array.to_npy())
    })
    .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "wrote {} ({m} x {} mean latents)",
        args.out.display(),
        info.latents
    );
    Ok(ExitCode::SUCCESS)
}
