//! `wsc eval --run DIR`: the deterministic policy of a run on held-out goal images, scored by the true
//! goal distance in raw units (final step and episode mean), next to two references measured the same
//! way: the distance before any action and an untrained policy. Writes `eval.json` and `curve.png`
//! (evaluation goal distance against env steps from the learner's `metrics.jsonl`), and on Push tasks
//! the interpretability study (`interpret.png`, see [`super::interpret`]). `wsc curves` draws several
//! runs in one figure.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};
use wsc_actor::agent::Agent;
use wsc_actor::rollout::{episode_seed, run_episode, Goal};
use wsc_config::RunConfig;
use wsc_envs::{Env, Task};

use wsc_plots::{LineFigure, Reference, Series};

use super::curves::{distance_label, EvalCurve};
use super::latent_vs_true::LatentVsTrue;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run directory written by `deploy/compose up` (holds run.json).
    #[arg(long)]
    run: PathBuf,
    /// Number of evaluation goals (the first N images of the eval set).
    #[arg(long, default_value_t = 512)]
    goals: usize,
    /// Also evaluate an untrained policy of the same shape as a reference.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    untrained_reference: bool,
    /// Interpretability study (Push): a GRID x GRID sweep of the latent goal over [z_min, z_max] on I.
    #[arg(long, default_value_t = 5)]
    grid: usize,
    /// Start states per grid goal in the interpretability study.
    #[arg(long, default_value_t = 2)]
    interpret_seeds: usize,
    #[arg(long)]
    threads: Option<i32>,
}

/// `run.json`: where a run's parts live (written by `deploy/compose`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunInfo {
    pub task: String,
    pub disentangle: PathBuf,
    pub vae: PathBuf,
    pub goals: PathBuf,
    pub config: Option<PathBuf>,
    pub learner: PathBuf,
}

impl RunInfo {
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let path = dir.join("run.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {} (is this a run directory?)", path.display()))?;
        let mut info: RunInfo =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        // Relative paths are relative to the run directory.
        for p in [
            &mut info.disentangle,
            &mut info.vae,
            &mut info.goals,
            &mut info.learner,
        ] {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        }
        if let Some(c) = info.config.as_mut().filter(|c| c.is_relative()) {
            *c = dir.join(&*c);
        }
        Ok(info)
    }
}

#[derive(Debug, Clone, Copy, Default, Serialize)]
struct Scores {
    final_distance_mean: f64,
    final_distance_std: f64,
    episode_mean_distance: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    task: String,
    method: wsc_node::method::Method,
    goals: usize,
    policy_updates: u64,
    env_steps: u64,
    /// Distance units: metres for Push/Pickup, radians for Door.
    trained: Scores,
    untrained: Option<Scores>,
    initial_distance_mean: f64,
    /// The trained policy's episodes: goal-space distance against the true one, step by step.
    latent_vs_true: Option<LatentVsTrue>,
    interpretability: Option<super::interpret::Interpretability>,
    /// Why a Push task's interpretability study could not run (a VAE with no latent to sweep).
    #[serde(skip_serializing_if = "Option::is_none")]
    interpretability_unavailable: Option<String>,
}

/// What the evaluation episodes measured.
struct Evaluation {
    scores: Scores,
    /// Mean true distance to the goal before acting.
    initial: f64,
    /// (true distance, goal-space distance) at every step of every episode.
    distances: Vec<(f64, f64)>,
}

fn evaluate(
    env: &mut Env,
    agent: &Agent,
    images: &[u8],
    factors: &[f32],
    k: usize,
    n: usize,
    vae_reward_weight: f32,
) -> anyhow::Result<Evaluation> {
    let bytes = wsc_proto::messages::IMAGE_BYTES;
    let (mut finals, mut means, mut initial) = (Vec::new(), Vec::new(), 0.0);
    let mut distances = Vec::new();
    let (g, layout) = (agent.goal_dim(), agent.goal_layout());
    let mut logged = Instant::now();
    for i in 0..n {
        if logged.elapsed() >= super::PROGRESS_LOG_EVERY {
            let so_far = finals.iter().sum::<f64>() / i as f64;
            tracing::info!(
                "{i} of {n} episodes; mean final goal distance so far {so_far:.4}, before acting {:.4}",
                initial / i as f64
            );
            logged = Instant::now();
        }
        let (_, latent) = agent.observe(&images[i * bytes..(i + 1) * bytes]);
        let goal = Goal {
            latent,
            factors: Some(factors[i * k..(i + 1) * k].to_vec()),
        };
        let seed = episode_seed(0, "eval", 0, i as u64);
        let r = run_episode(env, agent, seed, goal, true, || true)?
            .expect("evaluation episodes are never abandoned");
        let f0 = &r.factors[..k];
        initial += f64::from(wsc_envs::env::goal_distance(
            env.task(),
            f0,
            r.goal.factors.as_deref().unwrap_or(f0),
        ));
        if let Some(goal_factors) = r.goal.factors.as_deref() {
            for t in 0..=r.steps {
                // The distance the reward is the negative of.
                let achieved = &r.achieved[t * g..(t + 1) * g];
                let latent = -f64::from(layout.reward(&r.goal.latent, achieved, vae_reward_weight));
                let factors = &r.factors[t * k..(t + 1) * k];
                let truth = wsc_envs::env::goal_distance(env.task(), factors, goal_factors);
                distances.push((f64::from(truth), latent));
            }
        }
        finals.push(f64::from(r.final_goal_distance.unwrap_or(f32::NAN)));
        means.push(f64::from(r.mean_goal_distance.unwrap_or(f32::NAN)));
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let m = mean(&finals);
    let std = (finals.iter().map(|x| (x - m).powi(2)).sum::<f64>() / finals.len() as f64).sqrt();
    Ok(Evaluation {
        scores: Scores {
            final_distance_mean: m,
            final_distance_std: std,
            episode_mean_distance: mean(&means),
        },
        initial: initial / n as f64,
        distances,
    })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    super::set_torch_threads(args.threads);
    let info = RunInfo::load(&args.run)?;
    let task = Task::by_name(&info.task)?;
    let RunConfig {
        sac,
        method,
        skewfit_dr,
        ..
    } = RunConfig::load(info.config.as_deref())?;
    let alpha = skewfit_dr.vae_reward_weight(task.name) as f32;
    let checkpoint = info.learner.join("checkpoint");
    let state = wsc_learner::checkpoint::read_state(&info.learner)?.with_context(|| {
        format!(
            "no learner checkpoint in {} (has the learner run?)",
            checkpoint.display()
        )
    })?;
    let (updates, env_steps) = (state.updates, state.env_steps);
    let goals = wsc_envs::dataset::load(&info.goals)?;
    let k = goals.factor_names.len();
    let goal_factors = goals.factors.as_deref().with_context(|| {
        format!(
            "{} has no true factor values: evaluation goals need them",
            info.goals.display()
        )
    })?;
    let available = goal_factors.len() / k.max(1);
    if args.goals == 0 || args.goals > available {
        bail!(
            "--goals {} but {} holds {available} goal images",
            args.goals,
            info.goals.display()
        );
    }
    let mut env = Env::new(task)?;
    let mut agent = Agent::load(task, method, Some(&info.disentangle), &info.vae, &sac)?;
    let on_the_goals = |env: &mut Env, agent: &Agent| {
        evaluate(
            env,
            agent,
            &goals.images,
            goal_factors,
            k,
            args.goals,
            alpha,
        )
    };
    let untrained = if args.untrained_reference {
        tracing::info!("evaluating an untrained policy on {} goals", args.goals);
        Some(on_the_goals(&mut env, &agent)?.scores)
    } else {
        None
    };
    agent.load_policy_file(
        &checkpoint.join(wsc_learner::checkpoint::POLICY_FILE),
        updates,
    )?;
    tracing::info!(
        updates,
        "evaluating the trained policy on {} goals",
        args.goals
    );
    let evaluation = on_the_goals(&mut env, &agent)?;
    let (trained, initial) = (evaluation.scores, evaluation.initial);
    let latent_vs_true = super::latent_vs_true::summarise(&evaluation.distances);
    if let Some(l) = &latent_vs_true {
        super::latent_vs_true::write_figure(
            l,
            &format!("{} ({method})", task.name),
            &distance_label(task),
            &args.run.join("latent_vs_true.png"),
        )?;
        println!(
            "goal-space against true distance over {} steps: Pearson {:.3}, Spearman {:.3} (latent_vs_true.png)",
            l.steps, l.pearson, l.spearman
        );
    }
    let study = if args.grid >= 2 && args.interpret_seeds >= 1 {
        let goal_images = super::interpret::GoalImages {
            images: &goals.images,
            factors: goal_factors,
        };
        super::interpret::study(
            &mut env,
            &agent,
            args.grid,
            args.interpret_seeds,
            goal_images,
            &args.run,
        )?
    } else {
        super::interpret::Study::NotApplicable
    };
    let (interpretability, interpretability_unavailable) = match study {
        super::interpret::Study::NotApplicable => (None, None),
        super::interpret::Study::Measured(i) => (Some(i), None),
        super::interpret::Study::NothingToSweep(why) => {
            // The distances are still worth recording: a collapsed VAE is a finding, not a failure.
            tracing::warn!("no interpretability study: {why}");
            (None, Some(why))
        }
    };
    if let Some(i) = &interpretability {
        for (what, r) in &i.pearson {
            println!(
                "interpretability: pearson({what}) = {r:.3} over {} episodes",
                i.grid * i.grid * i.seeds
            );
        }
    }
    let report = Report {
        task: task.name.to_string(),
        method,
        goals: args.goals,
        policy_updates: updates,
        env_steps,
        trained,
        untrained,
        initial_distance_mean: initial,
        latent_vs_true,
        interpretability,
        interpretability_unavailable,
    };
    let path = args.run.join("eval.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")?;
    println!(
        "{}: final goal distance {:.4} +- {:.4} (episode mean {:.4}) over {} goals after {} updates / \
         {} env steps; before acting {:.4}{}",
        task.name,
        trained.final_distance_mean,
        trained.final_distance_std,
        trained.episode_mean_distance,
        args.goals,
        updates,
        env_steps,
        initial,
        untrained.map_or(String::new(), |u| format!(
            "; untrained policy {:.4}",
            u.final_distance_mean
        ))
    );
    write_curve(
        &info.learner.join("metrics.jsonl"),
        &args.run.join("curve.png"),
        task,
        initial,
    )?;
    println!(
        "wrote {} and {}",
        path.display(),
        args.run.join("curve.png").display()
    );
    Ok(ExitCode::SUCCESS)
}

/// Goal distance against env steps from the learner's metrics ([`EvalCurve`]), and
/// `curve_latent.png`: the exploration episodes' final distance in the normalised goal space.
fn write_curve(metrics: &Path, out: &Path, task: &Task, before_acting: f64) -> anyhow::Result<()> {
    let curve = EvalCurve::read(metrics)?;
    let mut figure = LineFigure::new(
        format!("{}: evaluation goal distance", task.name),
        "environment steps",
        distance_label(task),
    );
    figure.series = vec![
        Series::new("final step", curve.final_step),
        Series::new("episode mean", curve.episode_mean),
    ];
    figure
        .references
        .push(Reference::new("before acting", before_acting));
    wsc_plots::write_line_figure(&figure, out)?;
    let mut latent_figure = LineFigure::new(
        format!("{}: exploration in the goal space", task.name),
        "environment steps",
        "final distance to the goal (normalised latent units)",
    );
    latent_figure.series = vec![Series::new("exploration episodes", curve.latent)];
    wsc_plots::write_line_figure(&latent_figure, &out.with_file_name("curve_latent.png"))?;
    Ok(())
}
