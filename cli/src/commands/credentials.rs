//! `wsc credentials`: a run's certificate authority and the certificates of its processes
//! (`wsc_node::security`). `deploy/compose up` runs `init`; `bundle` makes what another machine's
//! actors need to join.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;
use wsc_node::security::{Credentials, Identity};
use wsc_proto::topics::{ActorSet, Topics};

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: CredentialsCommand,
}

#[derive(Debug, Subcommand)]
enum CredentialsCommand {
    /// A new CA for a run, and the router, learner, replay and monitor identities (plus --actor ids).
    Init {
        /// The credentials folder to make (owner-only permissions), e.g. runs/NAME/credentials.
        #[arg(long)]
        dir: PathBuf,
        /// The run the credentials belong to (the router's access control covers its keys only).
        #[arg(long)]
        run: String,
        /// Actor ids to issue identities for (repeatable).
        #[arg(long = "actor", value_name = "ID")]
        actors: Vec<String>,
        /// Host names or IP addresses other machines reach the router by (repeatable; localhost and
        /// 127.0.0.1 are always in its certificate).
        #[arg(long = "host", value_name = "NAME")]
        hosts: Vec<String>,
    },
    /// One more identity: actor.ID, edge.PREFIX, monitor, ... (restart the router to admit it).
    Issue {
        #[arg(long)]
        dir: PathBuf,
        /// The identity's name, e.g. actor.actor-7 or edge.gpu-box.
        #[arg(long)]
        identity: String,
        /// For a router identity: host names or addresses it is reached by (repeatable).
        #[arg(long = "host", value_name = "NAME")]
        hosts: Vec<String>,
    },
    /// What another machine needs for its actors to join: an edge identity for actors
    /// actor-PREFIX-0, actor-PREFIX-1, ..., copied without the CA key into a new folder.
    Bundle {
        #[arg(long)]
        dir: PathBuf,
        /// The other machine's prefix (its actors' ids are actor-PREFIX-N).
        #[arg(long)]
        machine: String,
        /// The folder to write (copy it to the other machine).
        #[arg(long)]
        out: PathBuf,
    },
    /// The identities issued in a credentials folder.
    List {
        #[arg(long)]
        dir: PathBuf,
    },
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        CredentialsCommand::Init {
            dir,
            run,
            actors,
            hosts,
        } => {
            Topics::new(&run)?;
            let credentials = Credentials::create(&dir, &run)?;
            let mut identities = vec![
                Identity::Router,
                Identity::Learner,
                Identity::Replay,
                Identity::Monitor,
            ];
            for id in &actors {
                ActorSet::new_one(id)?;
                identities.push(Identity::Actor(id.clone()));
            }
            for identity in &identities {
                credentials.issue(identity, &hosts)?;
            }
            println!(
                "credentials for run {run} in {}: {}",
                dir.display(),
                names(&identities)
            );
        }
        CredentialsCommand::Issue {
            dir,
            identity,
            hosts,
        } => {
            let credentials = Credentials::open(&dir)?;
            let identity = Identity::parse(&identity)?;
            let files = credentials.issue(&identity, &hosts)?;
            println!(
                "issued {identity} in {}; restart the run's router to admit it",
                files.dir.display()
            );
        }
        CredentialsCommand::Bundle { dir, machine, out } => {
            let credentials = Credentials::open(&dir)?;
            ActorSet::new_machine(&machine)?;
            let edge = Identity::Edge(machine.clone());
            if !credentials.identities()?.contains(&edge) {
                credentials.issue(&edge, &[])?;
            }
            credentials.bundle(std::slice::from_ref(&edge), &out)?;
            println!(
                "bundle for machine {machine} (actors {}...) in {}: copy it there and pass it to \
                 `deploy/compose actors --bundle`; restart this run's router to admit {edge}",
                ActorSet::machine_actor_id(&machine, 0),
                out.display()
            );
        }
        CredentialsCommand::List { dir } => {
            let credentials = Credentials::open(&dir)?;
            println!(
                "run {}: {}",
                credentials.run(),
                names(&credentials.identities()?)
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn names(identities: &[Identity]) -> String {
    identities
        .iter()
        .map(|i| i.name())
        .collect::<Vec<_>>()
        .join(", ")
}
