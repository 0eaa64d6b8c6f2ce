//! `wsc label`: the labelling page; `wsc label export`: its answers into the dataset.

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use wsc_labelling::server::{LabelServer, ServerConfig};

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    #[command(flatten)]
    serve: ServeArgs,
}

#[derive(Debug, clap::Subcommand)]
enum Action {
    /// Write the journal's answers into the dataset's train.npz (pairs, labels, label_mask).
    Export(ExportArgs),
}

#[derive(Debug, clap::Args)]
struct ServeArgs {
    /// Dataset folder made by `wsc import`.
    #[arg(long, required = true)]
    data: Option<PathBuf>,
    /// Port on 127.0.0.1 (0: any free port).
    #[arg(long, default_value_t = 8765)]
    port: u16,
    /// Address to listen on instead of 127.0.0.1, for people on other machines (anyone who can reach
    /// it and has the token can answer).
    #[arg(long)]
    listen: Option<IpAddr>,
    /// Answers wanted, all people together; the page shows progress towards it.
    #[arg(long, default_value_t = 2000)]
    target: u64,
    /// Every this many pairs one is shown to everyone, so that agreement can be measured.
    #[arg(long, default_value_t = 10)]
    share_every: u64,
}

#[derive(Debug, clap::Args)]
struct ExportArgs {
    /// Dataset folder made by `wsc import` and labelled with `wsc label`.
    #[arg(long)]
    data: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(Action::Export(export)) = args.action {
        let s = wsc_labelling::export::export(&export.data)?;
        println!(
            "exported {} rows ({} ordered answers, {} Same or Can't tell, from {} people) into {}; \
             {} rows with no ordered answer left out",
            s.rows,
            s.ordered,
            s.unordered,
            s.labellers,
            s.dataset.display(),
            s.left_out
        );
        println!(
            "train with: wsc disentangle --data {}",
            export.data.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    let serve = args.serve;
    let data = serve.data.expect("clap requires --data");
    let ip = serve.listen.unwrap_or(IpAddr::V4(Ipv4Addr::LOCALHOST));
    if !ip.is_loopback() {
        tracing::warn!(
            "listening on {ip}: anyone who can reach this address and has the token can answer \
             (plain HTTP, not encrypted)"
        );
    }
    let data_dir = data.clone();
    let server = LabelServer::open(&ServerConfig {
        data,
        listen: SocketAddr::new(ip, serve.port),
        target: serve.target,
        share_every: serve.share_every,
        token: None,
    })?;
    println!("labelling page: {}", server.url());
    println!(
        "answers are journalled in {}; stop with Ctrl-C, then: wsc label export --data ...",
        server.journal_path().display()
    );
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))?;
    }
    let journal = server.journal_path().to_path_buf();
    server.run(&stop);
    println!(
        "stopped; every answer is in {}; export with: wsc label export --data {}",
        journal.display(),
        data_dir.display()
    );
    Ok(ExitCode::SUCCESS)
}
