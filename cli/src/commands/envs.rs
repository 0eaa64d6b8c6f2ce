//! `wsc envs`: what each task offers.

use std::process::ExitCode;

use anyhow::Context;
use wsc_envs::{Task, TASKS};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Print machine-readable JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Print the MJCF scene of this task instead (for inspection or other simulators).
    #[arg(long, value_name = "TASK")]
    mjcf: Option<String>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(name) = args.mjcf {
        let task = Task::by_name(&name)?;
        print!("{}", wsc_envs::scene::mjcf(task));
        return Ok(ExitCode::SUCCESS);
    }
    if args.json {
        let tasks: Vec<_> = TASKS
            .iter()
            .map(|t| {
                serde_json::json!({
                    "name": t.name,
                    "factors": t.factors(),
                    "interest": t.interest(),
                    "horizon": t.horizon(),
                    "action_dim": t.action_dim(),
                    "control_dt": t.timestep() * t.substeps() as f64,
                    "default_images": t.default_images(),
                    "paper_images": t.paper_images(),
                    "goal_fraction": t.goal_fraction(),
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&tasks).context("encoding the task list")?
        );
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:<20} {:>2} {:>4} {:>5}  factors (* = labelled by default, [..] = of interest I)",
        "task", "K", "|A|", "H"
    );
    for t in &TASKS {
        let interest = t.interest();
        let factors: Vec<String> = t
            .factors()
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let unit = f.kind.unit();
                let star = if f.labelled { "*" } else { "" };
                let text = format!("{}{star} {}..{}{unit}", f.name, f.low, f.high);
                if interest.contains(&i) {
                    format!("[{text}]")
                } else {
                    text
                }
            })
            .collect();
        println!(
            "{:<20} {:>2} {:>4} {:>5}  {}",
            t.name,
            factors.len(),
            t.action_dim(),
            t.horizon(),
            factors.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}
