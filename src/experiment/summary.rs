//! The experiment's summary: run folders in, every statistic out ([`ExperimentSummary`], written
//! as `summary.json`; `summary.md` and the figures are rendered from it by the `render` module).
//!
//! Each run folder is read through its own files only, by [`crate::run_folder`] (`config.toml`
//! for the algorithm, seed and `train.label`; `summary.json` for the counters and timings;
//! `episodes.csv` and `timing.csv` through [`crate::report::load_run`] for the curves). The
//! experiment's own `summary.json` ([`RunRecord`] per run) is another file: it copies the
//! counters it needs from the run's [`crate::run_folder::Summary`]. So a summary can be built
//! from run folders made anywhere. Runs are grouped by `train.label`, or by algorithm when the
//! label is empty. A run that did not finish its planned steps (interrupted, failed, or still
//! running) is listed but left out of the statistics.
//!
//! Every complete run's final policy (`checkpoints/latest`) and best checkpoint
//! (`checkpoints/best`) fly the same evaluation episodes ([`crate::eval::evaluate_models`] with
//! [`EvalOptions::from_config`] of the summary's configuration), with the nominal PID as a
//! reference row.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::stats::{self, Bootstrap, Spread};
use crate::config::{Algo, Config};
use crate::error::{Error, Result};
use crate::eval::{self, EvalOptions, HoverMetrics};
use crate::plot;
use crate::policy::{PidPolicy, Policy};
use crate::report;
use crate::run_folder::RunFolder;
use crate::run_folder::checkpoint::{self, FirstSuccess, Score};

/// The summary's format name.
pub const FORMAT: &str = "wac-experiment-summary";
/// The summary's format version.
pub const VERSION: u32 = 1;

/// The paper's episode ratios: (numerator, denominator, value).
pub const PAPER_RATIOS: [(&str, &str, f64); 2] = [("wac", "ddpg", 0.80), ("wac", "qac", 0.45)];

/// What the experiment knows about a run before reading its folder.
#[derive(Clone, Debug)]
pub struct RunInput {
    /// The run folder.
    pub dir: PathBuf,
    /// Group, algorithm and seed as planned (used if the folder cannot be read).
    pub planned: Option<(String, Algo, u64)>,
    /// The experiment saw this run fail: how.
    pub failure: Option<String>,
}

/// What became of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunStatus {
    /// Finished its planned steps (or stopped early on `train.stop_after_successes`).
    Complete,
    /// Stopped before its planned steps (interrupted, or still running); resumable.
    Incomplete,
    /// Its process failed.
    Failed,
    /// Its folder lacks a file the summary needs, or one is malformed.
    Unreadable,
    /// Planned, but never started (the experiment was interrupted first).
    NotStarted,
    /// A second complete run of the same group and seed (the first one counts).
    Duplicate,
}

impl RunStatus {
    /// The status as written in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            RunStatus::Complete => "complete",
            RunStatus::Incomplete => "incomplete",
            RunStatus::Failed => "failed",
            RunStatus::Unreadable => "unreadable",
            RunStatus::NotStarted => "not-started",
            RunStatus::Duplicate => "duplicate",
        }
    }
}

/// The hover metrics of one policy over the evaluation episodes (steady window: the steps
/// after `eval.settle_steps`). Distances in m, angles in degrees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HoverRow {
    /// Mean |x|, m.
    pub mean_abs_x: f64,
    /// Mean |y|, m.
    pub mean_abs_y: f64,
    /// Mean |z - target|, m.
    pub mean_abs_z: f64,
    /// RMS of x, m.
    pub rms_x: f64,
    /// RMS of y, m.
    pub rms_y: f64,
    /// RMS of z - target, m.
    pub rms_z: f64,
    /// Largest |x|, m.
    pub max_abs_x: f64,
    /// Largest |y|, m.
    pub max_abs_y: f64,
    /// Largest |z - target|, m.
    pub max_abs_z: f64,
    /// Largest |pitch|, degrees.
    pub pitch_max_deg: f64,
    /// Standard deviation of pitch, degrees.
    pub pitch_std_deg: f64,
    /// Largest |roll|, degrees.
    pub roll_max_deg: f64,
    /// Standard deviation of roll, degrees.
    pub roll_std_deg: f64,
    /// Mean horizontal distance from the start point, m.
    pub horizontal_distance: f64,
    /// Fraction of steady-window steps in the height band.
    pub time_in_band: f64,
    /// Mean episode return.
    pub mean_return: f64,
    /// Crashed evaluation episodes.
    pub crashes: usize,
    /// Evaluation episodes.
    pub episodes: usize,
    /// Hover success (no crash and enough time in band).
    pub hover_success: bool,
}

impl HoverRow {
    /// From the evaluation's metrics.
    pub fn new(m: &HoverMetrics) -> Self {
        let d = &m.steady.deviation;
        HoverRow {
            mean_abs_x: d.x.mean_abs,
            mean_abs_y: d.y.mean_abs,
            mean_abs_z: d.z.mean_abs,
            rms_x: d.x.rms,
            rms_y: d.y.rms,
            rms_z: d.z.rms,
            max_abs_x: d.x.max_abs,
            max_abs_y: d.y.max_abs,
            max_abs_z: d.z.max_abs,
            pitch_max_deg: m.steady.pitch.max_abs_deg,
            pitch_std_deg: m.steady.pitch.std_deg,
            roll_max_deg: m.steady.roll.max_abs_deg,
            roll_std_deg: m.steady.roll.std_deg,
            horizontal_distance: m.steady.mean_horizontal_distance,
            time_in_band: m.time_in_band,
            mean_return: m.mean_return,
            crashes: m.crashes,
            episodes: m.episodes,
            hover_success: m.hover_success,
        }
    }
}

/// A hover metric: (key, column head, value).
pub type HoverField = (&'static str, &'static str, fn(&HoverRow) -> f64);

/// The hover metrics summarised across seeds: (key, column head, value).
pub const HOVER_FIELDS: [HoverField; 17] = [
    ("mean_abs_x", "mean abs x (m)", |h| h.mean_abs_x),
    ("mean_abs_y", "mean abs y (m)", |h| h.mean_abs_y),
    ("mean_abs_z", "mean abs z-target (m)", |h| h.mean_abs_z),
    ("rms_x", "RMS x (m)", |h| h.rms_x),
    ("rms_y", "RMS y (m)", |h| h.rms_y),
    ("rms_z", "RMS z-target (m)", |h| h.rms_z),
    ("max_abs_x", "max abs x (m)", |h| h.max_abs_x),
    ("max_abs_y", "max abs y (m)", |h| h.max_abs_y),
    ("max_abs_z", "max abs z-target (m)", |h| h.max_abs_z),
    ("pitch_max_deg", "pitch max (deg)", |h| h.pitch_max_deg),
    ("pitch_std_deg", "pitch std (deg)", |h| h.pitch_std_deg),
    ("roll_max_deg", "roll max (deg)", |h| h.roll_max_deg),
    ("roll_std_deg", "roll std (deg)", |h| h.roll_std_deg),
    ("horizontal_distance", "horizontal distance (m)", |h| {
        h.horizontal_distance
    }),
    ("time_in_band", "time in band", |h| h.time_in_band),
    ("mean_return", "return", |h| h.mean_return),
    ("crashes", "crashed episodes", |h| h.crashes as f64),
];

/// One run in the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// The folder's name.
    pub name: String,
    /// The folder.
    pub dir: PathBuf,
    /// Its group: `train.label`, or the algorithm.
    pub group: String,
    /// Algorithm.
    pub algo: Algo,
    /// `train.label`.
    pub label: String,
    /// Master seed.
    pub seed: u64,
    /// What became of it.
    pub status: RunStatus,
    /// Why it is not complete, or a remark.
    pub note: String,
    /// Environment steps taken.
    pub steps: u64,
    /// Environment steps planned.
    pub steps_planned: u64,
    /// Training episodes.
    pub episodes: u64,
    /// Training episodes that crashed.
    pub crashes: u64,
    /// Gradient updates.
    pub updates: u64,
    /// Training wall time, s.
    pub wall_seconds: f64,
    /// When hover success first held in the training evaluations.
    pub first_success: Option<FirstSuccess>,
    /// Training evaluations, and those meeting hover success.
    pub evaluations: u64,
    /// Training evaluations meeting hover success.
    pub successful_evaluations: u64,
    /// The best training evaluation (the `checkpoints/best` checkpoint).
    pub best: Option<Score>,
    /// Wall time per 10,000 steps, s: mean of `timing.csv` rows, else from the totals.
    pub time_per_10k_s: f64,
    /// Where `time_per_10k_s` comes from: `timing.csv` or `summary.json`.
    pub time_per_10k_source: String,
    /// Mean time of one optimisation step, us (`None` without updates).
    pub update_mean_us: Option<f64>,
    /// 99th percentile of the optimisation step, us: the median over the `timing.csv`
    /// windows of each window's p99 (`None` without timing rows).
    pub update_p99_us: Option<f64>,
    /// Mean time of one decision, us.
    pub decision_mean_us: Option<f64>,
    /// The final policy (`checkpoints/latest`) on the evaluation episodes.
    pub final_eval: Option<HoverRow>,
    /// The best checkpoint on the evaluation episodes.
    pub best_eval: Option<HoverRow>,
}

/// How many of how many.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Count {
    /// How many.
    pub k: usize,
    /// Of how many.
    pub n: usize,
}

/// First hover success across seeds. Seeds that never reached it are counted, not averaged.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FirstSuccessStats {
    /// Seeds that reached it, of the complete seeds.
    pub reached: Count,
    /// Those seeds.
    pub seeds_reached: Vec<u64>,
    /// Global step of the first success, over the seeds that reached it.
    pub steps: Option<Spread>,
    /// Wall time of the first success, s, over the seeds that reached it.
    pub wall_seconds: Option<Spread>,
    /// Training episodes by then, over the seeds that reached it.
    pub episodes: Option<Spread>,
    /// Mean step with every seed that did not reach it counted at its last step: a lower
    /// bound of the mean step to success.
    pub steps_lower_bound: Option<f64>,
}

/// One group of runs (an algorithm, or an ablation) across its seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupSummary {
    /// Name: the algorithm, or the ablation.
    pub name: String,
    /// Algorithm.
    pub algo: Algo,
    /// `train.label` of its runs (empty for a plain algorithm).
    pub label: String,
    /// The ablation's overrides, if known.
    pub overrides: Vec<String>,
    /// Seeds of the complete runs (the statistics are over these).
    pub seeds: Vec<u64>,
    /// Runs left out (not complete).
    pub excluded: Vec<String>,
    /// Training: episodes, crashes, wall_seconds, time_per_10k_s, update_mean_us,
    /// update_p99_us, decision_mean_us.
    pub training: BTreeMap<String, Spread>,
    /// First hover success.
    pub first_success: FirstSuccessStats,
    /// The final policies' hover metrics ([`HOVER_FIELDS`]).
    pub final_policy: BTreeMap<String, Spread>,
    /// Final policies meeting hover success.
    pub final_hover_success: Count,
    /// The best checkpoints' hover metrics.
    pub best_policy: BTreeMap<String, Spread>,
    /// Best checkpoints meeting hover success.
    pub best_hover_success: Count,
}

/// A ratio of mean episode counts, beside the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ratio {
    /// Numerator group.
    pub numerator: String,
    /// Denominator group.
    pub denominator: String,
    /// mean(numerator episodes) / mean(denominator episodes).
    pub value: f64,
    /// 95% bootstrap interval (seeds of both groups resampled independently).
    pub ci: Option<[f64; 2]>,
    /// The paper's value, if it states one.
    pub paper: Option<f64>,
}

/// One of the paper's claims, checked mechanically against the summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Claim {
    /// The claim.
    pub claim: String,
    /// What we measured.
    pub ours: String,
    /// Whether it holds on the means (`None`: not measured here).
    pub holds: Option<bool>,
}

/// The evaluation every policy flew.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalSetup {
    /// Episodes per policy.
    pub episodes: usize,
    /// Control steps per episode.
    pub steps: usize,
    /// Master seed of the episodes.
    pub seed: u64,
    /// Scenario.
    pub scenario: String,
    /// Steps left out of the steady window.
    pub settle_steps: usize,
    /// Hover success: least fraction of steady-window steps in the band.
    pub success_fraction: f64,
    /// Half-width of the height band, m.
    pub band: f64,
}

/// `summary.json` of an experiment.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExperimentSummary {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// The experiment's name.
    pub name: String,
    /// Some planned runs are not complete (interrupted): the statistics cover the rest.
    pub partial: bool,
    /// The final policies were evaluated (not after an interruption).
    pub evaluated: bool,
    /// The evaluation.
    pub eval: EvalSetup,
    /// The bootstrap.
    pub bootstrap: Bootstrap,
    /// The groups, in the configuration's order.
    pub groups: Vec<GroupSummary>,
    /// The nominal PID on the same episodes.
    pub pid: Option<HoverRow>,
    /// Episode ratios.
    pub ratios: Vec<Ratio>,
    /// The paper's claims against ours.
    pub claims: Vec<Claim>,
    /// Every run.
    pub runs: Vec<RunRecord>,
    /// Things the reader should know (mixed configurations, unreadable runs, ...).
    pub warnings: Vec<String>,
}

/// A run folder, read.
pub(super) struct Loaded {
    /// What the summary says about it.
    pub(super) record: RunRecord,
    /// Its configuration, flattened (`section.key` -> value).
    pub(super) flat: BTreeMap<String, String>,
    /// Its curves (`episodes.csv`, `evals.csv`, `timing.csv`).
    pub(super) run: Option<report::Run>,
}

/// Flatten a TOML value into `section.key -> value text`.
fn flatten(v: &toml::Value, prefix: &str, out: &mut BTreeMap<String, String>) {
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(x, &p, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

fn flat_config(c: &Config) -> BTreeMap<String, String> {
    let mut out = BTreeMap::new();
    if let Ok(v) = toml::Value::try_from(c) {
        flatten(&v, "", &mut out);
    }
    out
}

/// Read one run folder (never fails: what cannot be read makes the run unreadable).
fn load(input: &RunInput) -> (Loaded, Option<Config>) {
    let dir = &input.dir;
    let folder = RunFolder::at(dir);
    let (pg, pa, ps) = input
        .planned
        .clone()
        .unwrap_or_else(|| (folder.name(), Algo::Wac, 0));
    let mut record = RunRecord {
        name: folder.name(),
        dir: dir.clone(),
        group: pg,
        algo: pa,
        label: String::new(),
        seed: ps,
        status: RunStatus::Unreadable,
        note: String::new(),
        steps: 0,
        steps_planned: 0,
        episodes: 0,
        crashes: 0,
        updates: 0,
        wall_seconds: 0.0,
        first_success: None,
        evaluations: 0,
        successful_evaluations: 0,
        best: None,
        time_per_10k_s: f64::NAN,
        time_per_10k_source: String::new(),
        update_mean_us: None,
        update_p99_us: None,
        decision_mean_us: None,
        final_eval: None,
        best_eval: None,
    };
    if input.planned.is_some() && input.failure.is_none() && !dir.exists() {
        record.status = RunStatus::NotStarted;
        record.note = "not started".into();
        return (
            Loaded {
                record,
                flat: BTreeMap::new(),
                run: None,
            },
            None,
        );
    }
    let config = folder.read_config();
    let file = folder.read_summary();
    let run = report::load_run(dir);
    let mut flat = BTreeMap::new();
    let mut cfg = None;
    if let Ok(c) = &config {
        record.algo = c.train.algo;
        record.label = c.train.label.clone();
        record.seed = c.train.seed;
        record.group = if c.train.label.is_empty() {
            c.train.algo.name().to_string()
        } else {
            c.train.label.clone()
        };
        flat = flat_config(c);
        cfg = Some(c.clone());
    }
    if let Ok(f) = &file {
        record.seed = f.seed;
        record.steps = f.steps;
        record.steps_planned = f.steps_planned;
        record.episodes = f.episodes;
        record.crashes = f.crashes;
        record.updates = f.updates;
        record.wall_seconds = f.wall_seconds;
        record.first_success = f.first_success;
        record.evaluations = f.evaluations;
        record.successful_evaluations = f.successful_evaluations;
        record.best = f.best;
        record.update_mean_us = (f.updates > 0).then_some(f.update_mean_us);
        record.decision_mean_us = (f.steps > 0).then_some(f.decision_mean_us);
    }
    if let Ok(r) = &run {
        if r.timing.is_empty() {
            record.time_per_10k_s = record.wall_seconds * 1e4 / record.steps.max(1) as f64;
            record.time_per_10k_source = "summary.json".into();
        } else {
            let w: Vec<f64> = r.timing.iter().map(|t| t.wall_seconds_per_10k).collect();
            record.time_per_10k_s = stats::mean(&w);
            record.time_per_10k_source = "timing.csv".into();
            if record.updates > 0 {
                let p: Vec<f64> = r.timing.iter().map(|t| t.update_p99_us).collect();
                record.update_p99_us = Some(stats::median(&p));
            }
        }
    }
    let problem = [
        config.as_ref().err().map(ToString::to_string),
        file.as_ref().err().map(ToString::to_string),
        run.as_ref().err().map(ToString::to_string),
    ]
    .into_iter()
    .flatten()
    .next();
    record.status = match (&input.failure, problem, &file) {
        (Some(why), _, _) => {
            record.note = why.clone();
            RunStatus::Failed
        }
        (None, Some(p), _) => {
            record.note = p;
            RunStatus::Unreadable
        }
        (None, None, Ok(f)) if f.steps >= f.steps_planned || f.stopped_early => RunStatus::Complete,
        (None, None, Ok(f)) => {
            record.note = if f.interrupted {
                format!("interrupted at step {} of {}", f.steps, f.steps_planned)
            } else {
                format!(
                    "stopped at step {} of {} (still running, or failed)",
                    f.steps, f.steps_planned
                )
            };
            RunStatus::Incomplete
        }
        (None, None, Err(_)) => RunStatus::Unreadable,
    };
    (
        Loaded {
            record,
            flat,
            run: run.ok(),
        },
        cfg,
    )
}

/// Read the run folders, in the order given.
pub(crate) fn load_all(inputs: &[RunInput]) -> (Vec<LoadedRun>, Option<Config>) {
    let mut first = None;
    let runs = inputs
        .iter()
        .map(|i| {
            let (l, c) = load(i);
            if first.is_none() {
                first = c;
            }
            LoadedRun(l)
        })
        .collect();
    (runs, first)
}

/// A run folder read by [`load_all`].
pub(crate) struct LoadedRun(pub(super) Loaded);

impl LoadedRun {
    /// What became of the run.
    pub(crate) fn status(&self) -> RunStatus {
        self.0.record.status
    }
}

/// Fly a checkpoint on the evaluation episodes.
fn fly(config: &Config, opts: &EvalOptions, model: &Path) -> Result<HoverRow> {
    let mut models = vec![checkpoint::load_policy(model)?];
    let r = eval::evaluate_models(config, &mut models, opts)?;
    r.models
        .first()
        .map(|m| HoverRow::new(&m.metrics))
        .ok_or_else(|| Error::Other("the evaluation returned no model".into()))
}

/// The order of the groups: the configuration's algorithms, then its ablations, then plain
/// algorithms in the order QAC, DDPG, WAC, TD3, then other labels alphabetically.
fn group_order(config: &Config, names: &[String]) -> Vec<String> {
    let e = &config.experiment;
    let mut order: Vec<String> = e.algos.iter().map(|a| a.name().to_string()).collect();
    order.extend(e.ablation.iter().map(|a| a.name.clone()));
    order.extend(["qac", "ddpg", "wac", "td3"].map(String::from));
    let mut rest: Vec<String> = names
        .iter()
        .filter(|n| !order.contains(n))
        .cloned()
        .collect();
    rest.sort();
    rest.dedup();
    order.extend(rest);
    let mut out = Vec::new();
    for n in order {
        if names.contains(&n) && !out.contains(&n) {
            out.push(n);
        }
    }
    out
}

/// Keys whose values differ between runs of one group (seed and bookkeeping aside).
fn differing_keys(runs: &[&Loaded]) -> Vec<String> {
    let ignore = |k: &str| {
        k == "train.seed" || k == "train.progress_seconds" || k.starts_with("experiment.")
    };
    let Some(first) = runs.first() else {
        return Vec::new();
    };
    let mut keys: Vec<String> = Vec::new();
    for r in &runs[1..] {
        for (k, v) in &r.flat {
            if !ignore(k) && first.flat.get(k) != Some(v) && !keys.contains(k) {
                keys.push(k.clone());
            }
        }
    }
    keys
}

/// Options of [`build`].
pub(crate) struct BuildOptions<'a> {
    /// The experiment's name.
    pub name: &'a str,
    /// Evaluate the final policies (false after an interruption).
    pub evaluate: bool,
    /// Some planned runs are not complete.
    pub partial: bool,
    /// No progress lines.
    pub quiet: bool,
}

/// Evaluate the complete runs and compute every statistic.
pub(crate) fn build(
    config: &Config,
    runs: &mut [LoadedRun],
    o: &BuildOptions<'_>,
) -> Result<ExperimentSummary> {
    let e = &config.experiment;
    let boot = Bootstrap {
        resamples: e.bootstrap_resamples,
        seed: e.bootstrap_seed,
    };
    let opts = EvalOptions::from_config(config);
    opts.check(config)?;
    let mut warnings = Vec::new();

    // Duplicates (group, seed): the first one counts.
    let mut seen: Vec<(String, u64)> = Vec::new();
    for LoadedRun(r) in runs.iter_mut() {
        let key = (r.record.group.clone(), r.record.seed);
        if r.record.status == RunStatus::Complete {
            if seen.contains(&key) {
                r.record.status = RunStatus::Duplicate;
                r.record.note = format!("a second run of {} seed {}: left out", key.0, key.1);
            } else {
                seen.push(key);
            }
        }
    }

    let mut pid = None;
    if o.evaluate {
        let n = runs
            .iter()
            .filter(|r| r.0.record.status == RunStatus::Complete)
            .count();
        if !o.quiet {
            println!(
                "evaluating {n} final policies and their best checkpoints on {} episodes of {} steps (seed {})",
                opts.episodes, opts.steps, opts.seed
            );
        }
        for LoadedRun(r) in runs.iter_mut() {
            if r.record.status != RunStatus::Complete {
                continue;
            }
            let run = RunFolder::at(&r.record.dir);
            match fly(config, &opts, &run.latest()) {
                Ok(h) => r.record.final_eval = Some(h),
                Err(err) => warnings.push(format!("{}: final policy: {err}", r.record.name)),
            }
            if run.best().exists() {
                match fly(config, &opts, &run.best()) {
                    Ok(h) => r.record.best_eval = Some(h),
                    Err(err) => warnings.push(format!("{}: best checkpoint: {err}", r.record.name)),
                }
            }
        }
        if e.pid_reference {
            let mut models: Vec<Box<dyn Policy>> = vec![Box::new(PidPolicy::nominal(config))];
            let rep = eval::evaluate_models(config, &mut models, &opts)?;
            pid = rep.models.first().map(|m| HoverRow::new(&m.metrics));
        }
    }

    // Runs whose vehicle or task differ from the one the evaluation flies.
    let eval_flat = flat_config(config);
    for LoadedRun(r) in runs.iter() {
        let bad: Vec<&String> = r
            .flat
            .iter()
            .filter(|(k, v)| {
                // The action map travels with the checkpoint; the rest is flown as configured.
                (k.starts_with("airframe.") || k.starts_with("task."))
                    && k.as_str() != "task.action_map"
                    && eval_flat.get(*k) != Some(v)
            })
            .map(|(k, _)| k)
            .collect();
        if !bad.is_empty() {
            warnings.push(format!(
                "{}: trained with another vehicle or task than the evaluation flies ({})",
                r.record.name,
                bad.iter()
                    .take(4)
                    .map(|k| k.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
    }

    let names: Vec<String> = runs.iter().map(|r| r.0.record.group.clone()).collect();
    let mut groups = Vec::new();
    for name in group_order(config, &names) {
        let mut members: Vec<&Loaded> = runs
            .iter()
            .map(|r| &r.0)
            .filter(|r| r.record.group == name)
            .collect();
        members.sort_by_key(|r| r.record.seed);
        let complete: Vec<&Loaded> = members
            .iter()
            .copied()
            .filter(|r| r.record.status == RunStatus::Complete)
            .collect();
        let diff = differing_keys(&complete);
        if !diff.is_empty() {
            warnings.push(format!(
                "group {name}: its runs differ in {}",
                diff.iter().take(6).cloned().collect::<Vec<_>>().join(", ")
            ));
        }
        groups.push(group_summary(config, &boot, &name, &members, &complete));
    }

    let ratios = ratios(&boot, &groups, runs);
    let claims = claims(&groups, &ratios);
    let mut records: Vec<RunRecord> = Vec::new();
    for g in &groups {
        let mut rs: Vec<RunRecord> = runs
            .iter()
            .filter(|r| r.0.record.group == g.name)
            .map(|r| r.0.record.clone())
            .collect();
        rs.sort_by_key(|r| r.seed);
        records.extend(rs);
    }
    for r in &records {
        if r.status != RunStatus::Complete {
            warnings.push(format!("{} ({}): {}", r.name, r.status.name(), r.note));
        }
    }
    Ok(ExperimentSummary {
        format: FORMAT.into(),
        version: VERSION,
        name: o.name.to_string(),
        partial: o.partial,
        evaluated: o.evaluate,
        eval: EvalSetup {
            episodes: opts.episodes,
            steps: opts.steps,
            seed: opts.seed,
            scenario: opts.scenario.name().into(),
            settle_steps: config.eval.settle_steps,
            success_fraction: config.eval.success_fraction,
            band: config.task.band,
        },
        bootstrap: boot,
        groups,
        pid,
        ratios,
        claims,
        runs: records,
        warnings,
    })
}

type RunField = (&'static str, fn(&RunRecord) -> Option<f64>);

/// The training quantities summarised across seeds.
const TRAINING_FIELDS: [RunField; 7] = [
    ("episodes", |r| Some(r.episodes as f64)),
    ("crashes", |r| Some(r.crashes as f64)),
    ("wall_seconds", |r| Some(r.wall_seconds)),
    ("time_per_10k_s", |r| Some(r.time_per_10k_s)),
    ("update_mean_us", |r| r.update_mean_us),
    ("update_p99_us", |r| r.update_p99_us),
    ("decision_mean_us", |r| r.decision_mean_us),
];

fn group_summary(
    config: &Config,
    boot: &Bootstrap,
    name: &str,
    members: &[&Loaded],
    complete: &[&Loaded],
) -> GroupSummary {
    let recs: Vec<&RunRecord> = complete.iter().map(|r| &r.record).collect();
    let first = members.first().map(|r| &r.record);
    let mut training = BTreeMap::new();
    for (key, f) in TRAINING_FIELDS {
        let xs: Vec<f64> = recs
            .iter()
            .filter_map(|r| f(r))
            .filter(|x| x.is_finite())
            .collect();
        if let Some(s) = boot.spread(&xs, &format!("{name}/{key}")) {
            training.insert(key.to_string(), s);
        }
    }
    let reached: Vec<&&RunRecord> = recs.iter().filter(|r| r.first_success.is_some()).collect();
    let fs = |f: fn(&FirstSuccess) -> f64, key: &str| {
        let xs: Vec<f64> = reached
            .iter()
            .filter_map(|r| r.first_success.as_ref().map(f))
            .collect();
        boot.spread(&xs, &format!("{name}/first_success/{key}"))
    };
    let bound: Vec<f64> = recs
        .iter()
        .map(|r| r.first_success.map_or(r.steps, |f| f.step) as f64)
        .collect();
    let first_success = FirstSuccessStats {
        reached: Count {
            k: reached.len(),
            n: recs.len(),
        },
        seeds_reached: reached.iter().map(|r| r.seed).collect(),
        steps: fs(|f| f.step as f64, "steps"),
        wall_seconds: fs(|f| f.wall_seconds, "wall_seconds"),
        episodes: fs(|f| f.episodes as f64, "episodes"),
        steps_lower_bound: (!bound.is_empty()).then(|| stats::mean(&bound)),
    };
    let hover = |pick: fn(&RunRecord) -> Option<&HoverRow>, what: &str| {
        let rows: Vec<&HoverRow> = recs.iter().filter_map(|r| pick(r)).collect();
        let mut m = BTreeMap::new();
        for (key, _, f) in HOVER_FIELDS {
            let xs: Vec<f64> = rows.iter().map(|h| f(h)).collect();
            if let Some(s) = boot.spread(&xs, &format!("{name}/{what}/{key}")) {
                m.insert(key.to_string(), s);
            }
        }
        let count = Count {
            k: rows.iter().filter(|h| h.hover_success).count(),
            n: rows.len(),
        };
        (m, count)
    };
    let (final_policy, final_hover_success) = hover(|r| r.final_eval.as_ref(), "final");
    let (best_policy, best_hover_success) = hover(|r| r.best_eval.as_ref(), "best");
    let overrides = config
        .experiment
        .ablation
        .iter()
        .find(|a| a.name == name)
        .map(|a| a.set.clone())
        .unwrap_or_default();
    GroupSummary {
        name: name.to_string(),
        algo: first.map_or(Algo::Wac, |r| r.algo),
        label: first.map(|r| r.label.clone()).unwrap_or_default(),
        overrides,
        seeds: recs.iter().map(|r| r.seed).collect(),
        excluded: members
            .iter()
            .filter(|r| r.record.status != RunStatus::Complete)
            .map(|r| r.record.name.clone())
            .collect(),
        training,
        first_success,
        final_policy,
        final_hover_success,
        best_policy,
        best_hover_success,
    }
}

/// Episodes of the complete runs of a group.
fn episodes_of(runs: &[LoadedRun], group: &str) -> Vec<f64> {
    runs.iter()
        .map(|r| &r.0.record)
        .filter(|r| r.group == group && r.status == RunStatus::Complete)
        .map(|r| r.episodes as f64)
        .collect()
}

fn ratios(boot: &Bootstrap, groups: &[GroupSummary], runs: &[LoadedRun]) -> Vec<Ratio> {
    let mut out = Vec::new();
    for den in ["ddpg", "qac"] {
        let d = episodes_of(runs, den);
        if d.is_empty() {
            continue;
        }
        for g in groups {
            // Ratios to the baselines: every group but the denominator itself and QAC.
            if g.name == den || g.name == "qac" {
                continue;
            }
            let n = episodes_of(runs, &g.name);
            if n.is_empty() {
                continue;
            }
            let paper = PAPER_RATIOS
                .iter()
                .find(|(a, b, _)| *a == g.name && *b == den)
                .map(|(_, _, v)| *v)
                .or_else(|| (g.name == "ddpg" && den == "qac").then_some(0.45 / 0.80));
            out.push(Ratio {
                numerator: g.name.clone(),
                denominator: den.into(),
                value: stats::mean(&n) / stats::mean(&d),
                ci: boot.ratio_ci(&n, &d, &format!("ratio/{}/{den}", g.name)),
                paper,
            });
        }
    }
    out
}

fn group<'a>(groups: &'a [GroupSummary], name: &str) -> Option<&'a GroupSummary> {
    groups.iter().find(|g| g.name == name)
}

pub(super) fn mean_of(m: &BTreeMap<String, Spread>, key: &str) -> Option<f64> {
    m.get(key).map(|s| s.mean)
}

/// "WAC < DDPG < QAC" on the means of `get`, if all three have one.
fn ordered(
    groups: &[GroupSummary],
    get: impl Fn(&GroupSummary) -> Option<f64>,
) -> (String, Option<bool>) {
    let v: Vec<Option<f64>> = ["wac", "ddpg", "qac"]
        .iter()
        .map(|n| group(groups, n).and_then(&get))
        .collect();
    match (v[0], v[1], v[2]) {
        (Some(w), Some(d), Some(q)) => (
            format!(
                "wac {}, ddpg {}, qac {}",
                plot::fmt_value(w),
                plot::fmt_value(d),
                plot::fmt_value(q)
            ),
            Some(w < d && d < q),
        ),
        _ => ("not measured (needs qac, ddpg and wac)".into(), None),
    }
}

fn claims(groups: &[GroupSummary], ratios: &[Ratio]) -> Vec<Claim> {
    let mut out = Vec::new();
    for (a, b, paper) in PAPER_RATIOS {
        let r = ratios
            .iter()
            .find(|r| r.numerator == a && r.denominator == b);
        let (ours, holds) = match r {
            Some(r) => (
                format!("{:.2} {}", r.value, fmt_ci(r.ci)),
                r.ci.map(|[lo, hi]| lo <= paper && paper <= hi),
            ),
            None => ("not measured".into(), None),
        };
        out.push(Claim {
            claim: format!(
                "{a} episodes / {b} episodes = {paper:.2} (holds: the paper's value is inside our 95% CI)"
            ),
            ours,
            holds,
        });
    }
    let (ours, holds) = ordered(groups, |g| mean_of(&g.training, "episodes"));
    out.push(Claim {
        claim: "fewest training episodes: wac < ddpg < qac".into(),
        ours,
        holds,
    });
    let (ours, holds) = ordered(groups, |g| mean_of(&g.training, "crashes"));
    out.push(Claim {
        claim: "fewest training crashes: wac < ddpg < qac".into(),
        ours,
        holds,
    });
    let three: Vec<&GroupSummary> = ["wac", "ddpg", "qac"]
        .iter()
        .filter_map(|n| group(groups, n))
        .collect();
    if three.len() == 3 && three.iter().all(|g| g.final_policy.contains_key("crashes")) {
        let total: f64 = three
            .iter()
            .filter_map(|g| g.final_policy.get("crashes"))
            .map(|s| s.mean * s.n as f64)
            .sum();
        out.push(Claim {
            claim: "no final policy crashes in the evaluation hover".into(),
            ours: format!("{total:.0} crashed evaluation episodes over every seed of the three"),
            holds: Some(total == 0.0),
        });
    } else {
        out.push(Claim {
            claim: "no final policy crashes in the evaluation hover".into(),
            ours: "not measured".into(),
            holds: None,
        });
    }
    let qac = group(groups, "qac").filter(|g| g.final_policy.contains_key("max_abs_x"));
    out.push(match qac {
        Some(g) => {
            let (x, y) = (
                mean_of(&g.final_policy, "max_abs_x").unwrap_or(f64::NAN),
                mean_of(&g.final_policy, "max_abs_y").unwrap_or(f64::NAN),
            );
            Claim {
                claim: "qac drifts: max |x| > 4 m and max |y| > 10 m".into(),
                ours: format!(
                    "mean over seeds: max |x| {} m, max |y| {} m",
                    plot::fmt_value(x),
                    plot::fmt_value(y)
                ),
                holds: Some(x > 4.0 && y > 10.0),
            }
        }
        None => Claim {
            claim: "qac drifts: max |x| > 4 m and max |y| > 10 m".into(),
            ours: "not measured".into(),
            holds: None,
        },
    });
    for (axis, key) in [
        ("x", "mean_abs_x"),
        ("y", "mean_abs_y"),
        ("z - target", "mean_abs_z"),
    ] {
        let (ours, holds) = ordered(groups, |g| mean_of(&g.final_policy, key));
        out.push(Claim {
            claim: format!("mean |{axis}| of the final policies: wac < ddpg < qac (fig. 11)"),
            ours,
            holds,
        });
    }
    for (what, key) in [("pitch", "pitch_max_deg"), ("roll", "roll_max_deg")] {
        let v: Vec<Option<f64>> = ["wac", "ddpg", "qac"]
            .iter()
            .map(|n| group(groups, n).and_then(|g| mean_of(&g.final_policy, key)))
            .collect();
        let (ours, holds) = match (v[0], v[1], v[2]) {
            (Some(w), Some(d), Some(q)) => (
                format!(
                    "max |{what}|: wac {}, ddpg {}, qac {} deg",
                    plot::fmt_value(w),
                    plot::fmt_value(d),
                    plot::fmt_value(q)
                ),
                Some(w < d && w < q),
            ),
            _ => ("not measured".into(), None),
        };
        out.push(Claim {
            claim: format!("smallest {what} amplitude: wac"),
            ours,
            holds,
        });
    }
    let (ours, holds) = ordered(groups, |g| mean_of(&g.training, "time_per_10k_s"));
    out.push(Claim {
        claim: "training time per 10,000 steps: qac < ddpg < wac".into(),
        ours,
        // The order is the reverse of `ordered`'s.
        holds: holds.map(|_| {
            let t = |n| group(groups, n).and_then(|g| mean_of(&g.training, "time_per_10k_s"));
            matches!((t("qac"), t("ddpg"), t("wac")), (Some(q), Some(d), Some(w)) if q < d && d < w)
        }),
    });
    for (what, key) in [
        ("one optimisation step (mean)", "update_mean_us"),
        ("one decision (mean)", "decision_mean_us"),
    ] {
        let v: Vec<(String, f64)> = three
            .iter()
            .filter_map(|g| mean_of(&g.training, key).map(|x| (g.name.clone(), x)))
            .collect();
        out.push(Claim {
            claim: format!("{what} below 1 ms for all three"),
            ours: if v.is_empty() {
                "not measured".into()
            } else {
                v.iter()
                    .map(|(n, x)| format!("{n} {} us", plot::fmt_value(*x)))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
            holds: (v.len() == 3).then(|| v.iter().all(|(_, x)| *x < 1000.0)),
        });
    }
    out
}

/// `[lo, hi]` of an interval, or `[-]`.
pub(super) fn fmt_ci(ci: Option<[f64; 2]>) -> String {
    match ci {
        Some([lo, hi]) => format!("[{}, {}]", plot::fmt_value(lo), plot::fmt_value(hi)),
        None => "[-]".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigBuilder;
    use crate::experiment::render::{figures, markdown};
    use std::fmt::Write as _;

    /// A run folder by hand: 10 episodes of 2,000 steps (every other one crashes), timing rows
    /// every 10,000 steps, no checkpoints.
    fn fake_run(dir: &Path, algo: &str, seed: u64, planned: u64, timing: &[(u64, f64, f64)]) {
        std::fs::create_dir_all(dir).unwrap();
        let mut b = ConfigBuilder::new();
        b.set(&format!("train.algo={algo}")).unwrap();
        b.set(&format!("train.seed={seed}")).unwrap();
        std::fs::write(
            dir.join("config.toml"),
            b.build().unwrap().to_toml().unwrap(),
        )
        .unwrap();
        let mut ep = String::from(
            "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds\n",
        );
        for i in 1..=10u64 {
            let crash = u8::from(i % 2 == 1);
            let _ = writeln!(ep, "{i},{},-5,2000,{crash},{},0,{}", 2000 * i, 1 - crash, i);
        }
        std::fs::write(dir.join("episodes.csv"), ep).unwrap();
        std::fs::write(
            dir.join("evals.csv"),
            "global_step,return_mean,return_std,crashes,time_in_band,horizontal_drift\n\
             10000,1,0,0,1.0,0.1\n20000,1,0,0,1.0,0.1\n",
        )
        .unwrap();
        let mut t = String::from("steps,wall_seconds_per_10k,update_mean_us,update_p99_us\n");
        for (s, w, p99) in timing {
            let _ = writeln!(t, "{s},{w},100,{p99}");
        }
        std::fs::write(dir.join("timing.csv"), t).unwrap();
        let steps = 20_000;
        let v = serde_json::json!({
            "algo": algo, "seed": seed, "steps": steps, "steps_planned": planned,
            "episodes": 10, "crashes": 5, "updates": 19_000, "wall_seconds": 10.0,
            "update_mean_us": 100.0, "decision_mean_us": 5.0,
            "first_success": {"step": 10000, "wall_seconds": 5.0, "episodes": 5},
            "evaluations": 2, "successful_evaluations": 2, "best": null,
            "interrupted": steps < planned, "stopped_early": false
        });
        std::fs::write(dir.join("summary.json"), v.to_string()).unwrap();
    }

    #[test]
    fn timing_rows_incomplete_runs_and_duplicates() {
        let tmp = tempfile::tempdir().unwrap();
        let d = tmp.path();
        let t0 = [(10_000, 4.0, 300.0), (20_000, 6.0, 500.0)];
        let t1 = [(10_000, 6.0, 200.0), (20_000, 8.0, 900.0)];
        fake_run(&d.join("ddpg-s0"), "ddpg", 0, 20_000, &t0);
        fake_run(&d.join("ddpg-s1"), "ddpg", 1, 20_000, &t1);
        fake_run(&d.join("copy-of-ddpg-s1"), "ddpg", 1, 20_000, &t1);
        fake_run(&d.join("wac-s0"), "wac", 0, 30_000, &t0);
        let inputs: Vec<RunInput> = ["ddpg-s0", "ddpg-s1", "copy-of-ddpg-s1", "wac-s0"]
            .iter()
            .map(|n| RunInput {
                dir: d.join(n),
                planned: None,
                failure: None,
            })
            .collect();
        let (mut runs, first) = load_all(&inputs);
        let config = first.unwrap();
        let o = BuildOptions {
            name: "t",
            evaluate: false,
            partial: true,
            quiet: true,
        };
        let s = build(&config, &mut runs, &o).unwrap();
        let names: Vec<&str> = s.groups.iter().map(|g| g.name.as_str()).collect();
        assert_eq!(names, ["ddpg", "wac"]);
        let ddpg = &s.groups[0];
        assert_eq!(ddpg.seeds, [0, 1]);
        // Per run: the mean of its windows (5 and 7 s), the median of its p99s (400, 550 us).
        let t = &ddpg.training["time_per_10k_s"];
        assert_eq!((t.mean, t.min, t.max), (6.0, 5.0, 7.0));
        let p = &ddpg.training["update_p99_us"];
        assert_eq!((p.min, p.max), (400.0, 550.0));
        assert_eq!(ddpg.first_success.reached, Count { k: 2, n: 2 });
        let wac = &s.groups[1];
        assert!(wac.seeds.is_empty() && wac.training.is_empty());
        assert_eq!(wac.excluded, ["wac-s0"]);
        assert_eq!(wac.first_success.reached, Count { k: 0, n: 0 });
        let status = |n: &str| s.runs.iter().find(|r| r.name == n).unwrap().status;
        assert_eq!(status("wac-s0"), RunStatus::Incomplete);
        assert_eq!(status("copy-of-ddpg-s1"), RunStatus::Duplicate);
        assert!(
            s.warnings
                .iter()
                .any(|w| w.contains("a second run of ddpg seed 1"))
        );
        assert!(
            s.warnings
                .iter()
                .any(|w| w.contains("interrupted at step 20000 of 30000"))
        );
        // No evaluation: no fig. 11; the timing windows are drawn, aligned by step.
        let figs = figures(&s, &runs);
        let files: Vec<&str> = figs.iter().map(|f| f.0.as_str()).collect();
        assert!(!files.contains(&"fig11_deviation.svg"), "{files:?}");
        let f14 = &figs
            .iter()
            .find(|f| f.0 == "fig14_time_per_10k.svg")
            .unwrap()
            .2;
        assert!(f14.contains("Wall time of each 10,000 steps"));
        assert_eq!(crate::plot::tests::series_names(f14)[1], ["ddpg"]);
        let md = markdown(&s, &[]);
        assert!(
            md.starts_with("# Experiment `t`") && md.contains("**Partial:**"),
            "{md}"
        );
    }

    #[test]
    fn group_order_follows_the_configuration() {
        let c = Config::embedded();
        let names: Vec<String> = ["zeta", "wac", "wac-fixed-gains", "qac", "alpha", "ddpg"]
            .map(String::from)
            .to_vec();
        assert_eq!(
            group_order(&c, &names),
            ["qac", "ddpg", "wac", "wac-fixed-gains", "alpha", "zeta"]
        );
        // TD3, not in the default list, comes after the default algorithms, before labels.
        let mut names = names;
        names.push("td3".into());
        assert_eq!(
            group_order(&c, &names),
            [
                "qac",
                "ddpg",
                "wac",
                "wac-fixed-gains",
                "td3",
                "alpha",
                "zeta"
            ]
        );
    }

    #[test]
    fn flattened_configs_differ_where_they_should() {
        let a = Config::embedded();
        let mut b = a.clone();
        b.train.seed = 9;
        b.wac.gain_net = false;
        let (fa, fb) = (flat_config(&a), flat_config(&b));
        assert_eq!(fa.get("wac.gain_net").map(String::as_str), Some("true"));
        let la = Loaded {
            record: load(&RunInput {
                dir: PathBuf::from("/nonexistent"),
                planned: None,
                failure: None,
            })
            .0
            .record,
            flat: fa,
            run: None,
        };
        let lb = Loaded {
            record: la.record.clone(),
            flat: fb,
            run: None,
        };
        assert_eq!(differing_keys(&[&la, &lb]), ["wac.gain_net"]);
        assert_eq!(la.record.status, RunStatus::Unreadable);
    }
}
