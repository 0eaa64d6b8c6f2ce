//! `wsc encode`: a dataset's images through a trained encoder, as mean latents in a `.npy`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use wsc_envs::npz::{read_npz, NpyArray, NpyData};
use wsc_models::rank_pairing::{encode_means, images_to_tensor};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output folder of `wsc disentangle` or `wsc vae`.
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
    let info_path = args.model.join("model.json");
    let info: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&info_path)
            .with_context(|| format!("reading {}", info_path.display()))?,
    )
    .with_context(|| format!("parsing {}", info_path.display()))?;
    let kind = info["kind"].as_str().unwrap_or_default().to_string();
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
    let images = images_to_tensor(bytes, tch::Device::Cpu);
    let load_error = || format!("loading the model in {}", args.model.display());
    let (means, latents) = match kind.as_str() {
        "rank_pairing" => {
            let (info, _vs, encoder) =
                wsc_models::disentangle::load_encoder(&args.model).with_context(load_error)?;
            (encode_means(&encoder, &images), info.latents)
        }
        "vae" => {
            let (info, _vs, vae) = wsc_models::vae::load(&args.model).with_context(load_error)?;
            (wsc_models::vae::encode_means(&vae, &images), info.latents)
        }
        other => bail!(
            "{}: unknown model kind {other:?} (expected rank_pairing or vae)",
            info_path.display()
        ),
    };
    let values = Vec::<f32>::try_from(&means.flatten(0, -1)).context("reading the latents")?;
    let array = NpyArray::new(vec![*m, latents], NpyData::F32(values));
    wsc_envs::dataset::write_atomically(&args.out, |w| {
        std::io::Write::write_all(w, &array.to_npy())
    })
    .with_context(|| format!("writing {}", args.out.display()))?;
    println!(
        "wrote {} ({m} x {latents} mean latents, {kind} model)",
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
