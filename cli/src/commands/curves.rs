//! `wsc curves --run DIR --run DIR ...`: the learning curves of several runs of one task in one
//! figure. Runs of the same method are seeds of one configuration and become one line, the mean
//! across them, with a band (`wsc_plots::across_seeds`: by default from the lowest seed to the
//! highest, `--band ci95` for the mean's 95% confidence interval); a method with one run is drawn as
//! it is. Each run's curve is first smoothed by a centred moving mean over `--smooth` points (each
//! point pools 10 evaluation episodes). The before-acting distance that `wsc eval` measured is the
//! dashed reference.
//!
//! Writes the figure and, beside it, a JSON summary of each method's curve at the last env step all
//! its runs reached. Where the runs were evaluated, a second figure beside it (`NAME-latent-vs-true.png`)
//! compares how well each method's goal-space distance tracks the true one (the paper's "latent vs
//! true distance" figure), from the bins `wsc eval` recorded.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use serde::Serialize;
use wsc_config::method::Method;
use wsc_config::RunConfig;
use wsc_envs::Task;
use wsc_plots::{
    across_seeds, moving_mean, moving_mean_points, LineFigure, Reference, SeedBand, Series,
};

use super::eval::RunInfo;
use super::latent_vs_true::LatentVsTrue;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run directory written by `deploy/compose up` (holds run.json); give one per run.
    #[arg(long = "run", value_name = "DIR", required = true)]
    runs: Vec<PathBuf>,
    /// The figure (PNG); the summary goes beside it with the extension `.json`.
    #[arg(long, value_name = "FILE.png", default_value = "curves.png")]
    out: PathBuf,
    /// The band around a method's mean over its seeds: the seeds' spread (`range`, lowest to highest),
    /// or the mean's 95% confidence interval (`ci95`, Student's t: wide with few seeds, the paper's
    /// convention with five).
    #[arg(long, value_enum, default_value_t = Band::Range)]
    band: Band,
    /// Points of each run's centred moving mean (1: the pooled points as they are).
    #[arg(long, value_name = "POINTS", default_value_t = 5)]
    smooth: usize,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
enum Band {
    Range,
    Ci95,
}

impl From<Band> for SeedBand {
    fn from(band: Band) -> Self {
        match band {
            Band::Range => SeedBand::Range,
            Band::Ci95 => SeedBand::Ci95,
        }
    }
}

/// A run's evaluation curve from the learner's `metrics.jsonl`: consecutive lines are pooled until
/// they hold at least [`EVAL_POOL`] evaluation episodes (a 10 s line has only a few), and the pool's
/// mean is one point at its last env-step count.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvalCurve {
    /// True goal distance at the last step of the evaluation episodes.
    pub final_step: Vec<(f64, f64)>,
    /// True goal distance averaged over the evaluation episodes' steps.
    pub episode_mean: Vec<(f64, f64)>,
    /// The exploration episodes' final distance in the normalised goal space (every line has it).
    pub latent: Vec<(f64, f64)>,
}

/// Evaluation episodes per point of an [`EvalCurve`].
pub const EVAL_POOL: f64 = 10.0;

impl EvalCurve {
    pub fn read(metrics: &Path) -> anyhow::Result<Self> {
        let mut curve = EvalCurve::default();
        let (mut n, mut final_sum, mut mean_sum) = (0.0, 0.0, 0.0);
        for line in wsc_learner::progress::read(metrics)? {
            let x = line.env_steps as f64;
            if let Some(d) = line.latent_distance_final {
                curve.latent.push((x, d));
            }
            let episodes = line.eval_episodes as f64;
            if let (Some(f), Some(m)) = (line.eval_final_distance, line.eval_mean_distance) {
                n += episodes;
                final_sum += f * episodes;
                mean_sum += m * episodes;
            }
            if n >= EVAL_POOL {
                curve.final_step.push((x, final_sum / n));
                curve.episode_mean.push((x, mean_sum / n));
                (n, final_sum, mean_sum) = (0.0, 0.0, 0.0);
            }
        }
        Ok(curve)
    }
}

/// The y label of a goal-distance axis on `task`.
pub fn distance_label(task: &Task) -> String {
    let unit = task
        .distance_unit()
        .map_or_else(|| "raw factor units".to_string(), str::to_string);
    format!("true goal distance ({unit})")
}

/// The name a paper gives the method.
fn method_label(method: Method) -> &'static str {
    match method {
        Method::Wsc => "WSC",
        Method::Her => "HER",
        Method::Rig => "RIG",
        Method::SkewFit => "SkewFit",
        Method::SkewFitPred => "SkewFit+pred",
        Method::SkewFitDr => "SkewFit+DR",
    }
}

struct RunCurve {
    dir: PathBuf,
    method: Method,
    curve: EvalCurve,
    before_acting: Option<f64>,
    latent_vs_true: Option<LatentVsTrue>,
}

fn read_run(dir: &Path) -> anyhow::Result<(String, RunCurve)> {
    let info = RunInfo::load(dir)?;
    let method = RunConfig::load(info.config.as_deref())?.method;
    let curve = EvalCurve::read(&info.learner.join("metrics.jsonl"))?;
    // `wsc eval` measures the distance before acting on the same goals; without it there is no
    // reference line from this run.
    #[derive(serde::Deserialize)]
    struct Eval {
        initial_distance_mean: f64,
        #[serde(default)]
        latent_vs_true: Option<LatentVsTrue>,
    }
    let eval = match std::fs::read_to_string(dir.join("eval.json")) {
        Ok(text) => Some(
            serde_json::from_str::<Eval>(&text)
                .with_context(|| format!("parsing {}", dir.join("eval.json").display()))?,
        ),
        Err(_) => None,
    };
    let (before_acting, latent_vs_true) = eval.map_or((None, None), |e| {
        (Some(e.initial_distance_mean), e.latent_vs_true)
    });
    Ok((
        info.task,
        RunCurve {
            dir: dir.to_path_buf(),
            method,
            curve,
            before_acting,
            latent_vs_true,
        },
    ))
}

/// Each method's goal-space distance against the true distance, binned by true distance over its
/// runs' evaluation steps. Goal spaces differ in scale between methods, so each line is divided by its
/// largest bin mean: what the figure compares is the shape, whether the goal-space distance rises
/// with the true one, and the legend gives each method's Pearson. `None` when no run has the bins.
fn latent_vs_true_figure(
    task: &Task,
    by_method: &BTreeMap<&'static str, Vec<RunCurve>>,
) -> Option<LineFigure> {
    let mut figure = LineFigure::new(
        format!(
            "{}: goal-space distance against the true distance",
            task.name
        ),
        distance_label(task),
        "goal-space distance / its largest bin mean",
    );
    figure.legend = wsc_plots::LegendCorner::LowerRight;
    for (label, runs) in by_method {
        let measured = evaluated(runs);
        let mut bins: Vec<(f64, f64)> = measured
            .iter()
            .flat_map(|m| m.bins.iter().map(|b| (b.true_distance, b.latent_mean)))
            .filter(|(t, l)| t.is_finite() && l.is_finite())
            .collect();
        let top = bins.iter().map(|b| b.1).fold(f64::NEG_INFINITY, f64::max);
        if bins.is_empty() || top <= 0.0 {
            continue;
        }
        bins.sort_by(|a, b| a.0.total_cmp(&b.0));
        let pearson = mean_pearson(&measured).unwrap_or(f64::NAN);
        let seeds = match measured.len() {
            1 => String::new(),
            n => format!(", mean of {n} runs"),
        };
        figure.series.push(Series::new(
            format!("{label} (Pearson {pearson:.2}{seeds})"),
            bins.into_iter().map(|(t, l)| (t, l / top)).collect(),
        ));
    }
    (!figure.series.is_empty()).then_some(figure)
}

/// The runs' goal-space against true distances, for those `wsc eval` has measured.
fn evaluated(runs: &[RunCurve]) -> Vec<&LatentVsTrue> {
    runs.iter()
        .filter_map(|r| r.latent_vs_true.as_ref())
        .collect()
}

/// The mean Pearson of the evaluated runs' goal-space against true distances; `None` with none.
fn mean_pearson(measured: &[&LatentVsTrue]) -> Option<f64> {
    (!measured.is_empty())
        .then(|| measured.iter().map(|m| m.pearson).sum::<f64>() / measured.len() as f64)
}

/// One method's line in the summary.
#[derive(Debug, Serialize)]
struct MethodSummary {
    method: Method,
    runs: Vec<PathBuf>,
    /// The last env step every run reached, and the mean there of the runs' final-step distance as
    /// drawn (smoothed by `smooth`).
    env_steps: Option<f64>,
    final_distance_mean: Option<f64>,
    /// The figure's band there (absent with one run): the seeds' lowest and highest, or the mean's
    /// 95% confidence interval, as `band` says.
    final_distance_band: Option<[f64; 2]>,
    /// Pearson of the goal-space with the true distance over `wsc eval`'s steps, the mean over the
    /// runs that were evaluated.
    latent_vs_true_pearson: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Summary {
    task: String,
    before_acting: Option<f64>,
    /// `range` or `ci95` (`--band`).
    band: Band,
    /// Points of each run's moving mean (`--smooth`).
    smooth: usize,
    methods: Vec<MethodSummary>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut task_name: Option<String> = None;
    let mut by_method: BTreeMap<&'static str, Vec<RunCurve>> = BTreeMap::new();
    for dir in &args.runs {
        let (name, run) = read_run(dir)?;
        match &task_name {
            Some(t) if *t != name => bail!(
                "{} is a {name} run but {} is {t}: one figure holds one task",
                dir.display(),
                args.runs[0].display()
            ),
            _ => task_name = Some(name),
        }
        if run.curve.final_step.is_empty() {
            tracing::warn!(
                run = %dir.display(),
                "no evaluation point yet (each needs {EVAL_POOL} evaluation episodes)"
            );
        }
        by_method
            .entry(method_label(run.method))
            .or_default()
            .push(run);
    }
    let task_name = task_name.context("no run given")?;
    let task = Task::by_name(&task_name)?;
    let references: Vec<f64> = by_method
        .values()
        .flatten()
        .filter_map(|r| r.before_acting)
        .collect();
    let before_acting =
        (!references.is_empty()).then(|| references.iter().sum::<f64>() / references.len() as f64);

    let band = SeedBand::from(args.band);
    let title = match moving_mean_points(args.smooth) {
        1 => format!("{}: evaluation goal distance", task.name),
        k => format!(
            "{}: evaluation goal distance (moving mean of {k} points)",
            task.name
        ),
    };
    let mut figure = LineFigure::new(title, "environment steps", distance_label(task));
    figure.legend = wsc_plots::LegendCorner::Emptiest;
    let mut summary = Summary {
        task: task_name,
        before_acting,
        band: args.band,
        smooth: args.smooth,
        methods: Vec::new(),
    };
    for (label, runs) in &by_method {
        let curves: Vec<Vec<(f64, f64)>> = runs
            .iter()
            .map(|r| moving_mean(&r.curve.final_step, args.smooth))
            .collect();
        let name = match runs.len() {
            1 => label.to_string(),
            n => format!("{label} ({n} seeds, {})", band.describe()),
        };
        let series = across_seeds(name, &curves, band);
        let last = series.as_ref().and_then(|s| {
            let i = s.points.len().checked_sub(1)?;
            let shade = s.band.as_ref().map(|b| [b[i].lo, b[i].hi]);
            Some((s.points[i], shade))
        });
        if series.is_none() && runs.len() > 1 {
            tracing::warn!(
                method = label,
                "the runs share no range of env steps with evaluation points; not drawn"
            );
        }
        summary.methods.push(MethodSummary {
            method: runs[0].method,
            runs: runs.iter().map(|r| r.dir.clone()).collect(),
            env_steps: last.map(|((x, _), _)| x),
            final_distance_mean: last.map(|((_, y), _)| y),
            final_distance_band: last.and_then(|(_, shade)| shade),
            latent_vs_true_pearson: mean_pearson(&evaluated(runs)),
        });
        figure.series.extend(series);
    }
    if figure.series.is_empty() {
        bail!("no run has an evaluation point yet, so there is nothing to draw");
    }
    if let Some(y) = before_acting {
        figure.references.push(Reference::new("before acting", y));
    }
    wsc_plots::write_line_figure(&figure, &args.out)?;
    let latent_figure = latent_vs_true_figure(task, &by_method)
        .map(|f| -> anyhow::Result<PathBuf> {
            let stem = args.out.file_stem().unwrap_or_default().to_string_lossy();
            let path = args
                .out
                .with_file_name(format!("{stem}-latent-vs-true.png"));
            wsc_plots::write_line_figure(&f, &path)?;
            Ok(path)
        })
        .transpose()?;
    let json = args.out.with_extension("json");
    std::fs::write(&json, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    for m in &summary.methods {
        let at = match (m.final_distance_mean, m.env_steps) {
            (Some(mean), Some(steps)) => {
                let shade = m.final_distance_band.map_or(String::new(), |[lo, hi]| {
                    format!(" ({}: {lo:.4} to {hi:.4})", band.describe())
                });
                format!("final goal distance {mean:.4}{shade} at {steps:.0} env steps")
            }
            _ => "no evaluation point shared by its runs".to_string(),
        };
        let tracks = m.latent_vs_true_pearson.map_or(String::new(), |r| {
            format!("; goal-space against true distance: Pearson {r:.2}")
        });
        println!(
            "{}: {} run(s), {at}{tracks}",
            method_label(m.method),
            m.runs.len()
        );
    }
    println!("wrote {} and {}", args.out.display(), json.display());
    if let Some(path) = latent_figure {
        println!(
            "wrote {} (goal-space against true distance)",
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}
