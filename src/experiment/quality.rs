//! The policy-quality benchmark (`[experiment.quality]`, EXPERIMENTS.md "Policy quality").
//!
//! For every run of an experiment (or of `--merge`), the policy the run ends with
//! (`checkpoints/latest`) and the one `wac eval RUN` flies (`checkpoints/best`) each fly every
//! scenario of `experiment.quality.scenarios`, `episodes` episodes from the seeds of
//! `eval.seed` (the same episodes for every model), beside the nominal PID. Each policy flies
//! with the configuration it was trained with (task, airframe, observation) and the
//! experiment's `[eval]`. Written: `quality.json` (every row) and `quality.md` (per scenario,
//! per group and model: seeds, crashes, hover success, time in band, horizontal hold, mean
//! and max |deviation| per axis, pitch/roll, effort; then the issue-10 goals of the final
//! policies against the PID).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::{Config, Scenario};
use crate::error::Result;
use crate::eval::metrics::HoverMetrics;
use crate::eval::{self, EvalOptions};
use crate::fsio;
use crate::policy::{PidPolicy, Policy};
use crate::run_folder::{RunFolder, checkpoint};

/// One model on one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct QualityRow {
    /// The run's group (`train.label`, or the algorithm).
    pub group: String,
    /// The run's seed (none for the PID).
    pub seed: Option<u64>,
    /// "latest", "best" or "pid".
    pub model: String,
    /// The scenario.
    pub scenario: Scenario,
    /// The run folder (empty for the PID).
    pub run: String,
    /// Episodes flown.
    pub episodes: usize,
    /// Crashed episodes.
    pub crashes: usize,
    /// Hover success over the episodes.
    pub hover_success: bool,
    /// Fraction of steps 201-1000 in the height band.
    pub time_in_band: f64,
    /// Fraction of steps 201-1000 within 0.5 m of the target horizontally.
    pub horizontal_hold: f64,
    /// Mean |deviation| x, y, z - target over steps 201-1000, m.
    pub mean_abs: [f64; 3],
    /// Largest |deviation| x, y, z - target over steps 201-1000, m.
    pub max_abs: [f64; 3],
    /// Largest |pitch|, |roll| over steps 201-1000, degrees.
    pub tilt_max_deg: [f64; 2],
    /// Mean |U - U_hover| over steps and motors (command units).
    pub effort: f64,
    /// Mean |U_k - U_(k-1)| over steps and motors (command units per step).
    pub chatter: f64,
}

impl QualityRow {
    fn new(group: &str, seed: Option<u64>, model: &str, run: &str, m: &HoverMetrics) -> Self {
        let d = &m.steady.deviation;
        QualityRow {
            group: group.to_string(),
            seed,
            model: model.to_string(),
            scenario: Scenario::Nominal,
            run: run.to_string(),
            episodes: m.episodes,
            crashes: m.crashes,
            hover_success: m.hover_success,
            time_in_band: m.time_in_band,
            horizontal_hold: m.horizontal_hold,
            mean_abs: [d.x.mean_abs, d.y.mean_abs, d.z.mean_abs],
            max_abs: [d.x.max_abs, d.y.max_abs, d.z.max_abs],
            tilt_max_deg: [m.steady.pitch.max_abs_deg, m.steady.roll.max_abs_deg],
            effort: m.steady.effort.mean_abs_hover_offset,
            chatter: m.steady.effort.mean_abs_change,
        }
    }
}

/// A group's model on a scenario, over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct QualityCell {
    /// The group.
    pub group: String,
    /// "latest", "best" or "pid".
    pub model: String,
    /// The scenario.
    pub scenario: Scenario,
    /// Seeds (runs) pooled.
    pub seeds: usize,
    /// Crashed episodes, all seeds.
    pub crashes: usize,
    /// Seeds meeting hover success.
    pub successes: usize,
    /// Mean over seeds of the time in band.
    pub time_in_band: f64,
    /// Mean over seeds of the horizontal hold.
    pub horizontal_hold: f64,
    /// Lowest horizontal hold of a seed.
    pub horizontal_hold_min: f64,
    /// Mean over seeds of the mean |deviation| per axis, m.
    pub mean_abs: [f64; 3],
    /// Largest mean |deviation| of a seed per axis, m.
    pub worst_seed_mean_abs: [f64; 3],
    /// Largest |deviation| of any seed per axis, m.
    pub max_abs: [f64; 3],
    /// Largest |pitch|, |roll| of any seed, degrees.
    pub tilt_max_deg: [f64; 2],
    /// Mean over seeds of the effort.
    pub effort: f64,
    /// Mean over seeds of the chatter.
    pub chatter: f64,
}

fn cell(rows: &[&QualityRow]) -> QualityCell {
    let n = rows.len().max(1) as f64;
    let mean = |f: &dyn Fn(&QualityRow) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / n;
    let max = |f: &dyn Fn(&QualityRow) -> f64| rows.iter().map(|r| f(r)).fold(f64::NAN, f64::max);
    let r0 = rows[0];
    QualityCell {
        group: r0.group.clone(),
        model: r0.model.clone(),
        scenario: r0.scenario,
        seeds: rows.len(),
        crashes: rows.iter().map(|r| r.crashes).sum(),
        successes: rows.iter().filter(|r| r.hover_success).count(),
        time_in_band: mean(&|r| r.time_in_band),
        horizontal_hold: mean(&|r| r.horizontal_hold),
        horizontal_hold_min: rows
            .iter()
            .map(|r| r.horizontal_hold)
            .fold(f64::NAN, f64::min),
        mean_abs: std::array::from_fn(|k| mean(&|r| r.mean_abs[k])),
        worst_seed_mean_abs: std::array::from_fn(|k| max(&|r| r.mean_abs[k])),
        max_abs: std::array::from_fn(|k| max(&|r| r.max_abs[k])),
        tilt_max_deg: std::array::from_fn(|k| max(&|r| r.tilt_max_deg[k])),
        effort: mean(&|r| r.effort),
        chatter: mean(&|r| r.chatter),
    }
}

/// The issue-10 goals of one group's final policies (checkpoints/latest).
#[derive(Clone, Debug, Serialize)]
pub struct Goals {
    /// The group.
    pub group: String,
    /// No crash and hover success on every seed in every scenario.
    pub no_crash_and_success: bool,
    /// Horizontal hold of the worst seed in nominal.
    pub nominal_hold_min: f64,
    /// Largest ratio, over scenarios and axes, of the mean |deviation| (mean over seeds) to the
    /// PID's.
    pub worst_ratio_to_pid: f64,
    /// Where that ratio is (scenario, axis).
    pub worst_ratio_at: String,
    /// Scenario-axis pairs where the policy's mean |deviation| is below the PID's.
    pub better_than_pid: usize,
}

/// What the benchmark wrote.
#[derive(Clone, Debug, Serialize)]
pub struct Quality {
    /// Episodes per model and scenario.
    pub episodes: usize,
    /// Master seed of the episodes.
    pub eval_seed: u64,
    /// Every model on every scenario.
    pub rows: Vec<QualityRow>,
    /// Per group, model and scenario over seeds.
    pub cells: Vec<QualityCell>,
    /// The goals per group.
    pub goals: Vec<Goals>,
}

/// The group of a run: its `train.label`, or its algorithm.
fn group_of(c: &Config) -> String {
    if c.train.label.is_empty() {
        c.train.algo.name().to_string()
    } else {
        c.train.label.clone()
    }
}

/// Fly one model on every scenario.
fn fly_all(
    config: &Config,
    policy: &mut dyn Policy,
    label: (&str, Option<u64>, &str, &str),
) -> Result<Vec<QualityRow>> {
    let q = &config.experiment.quality;
    let mut out = Vec::new();
    for &scenario in &q.scenarios {
        let opts = EvalOptions {
            episodes: q.episodes,
            steps: config.eval.steps,
            seed: config.eval.seed,
            scenario,
        };
        let r = eval::evaluate_policy(config, policy, &opts, label.2)?;
        let mut row = QualityRow::new(label.0, label.1, label.2, label.3, &r.metrics);
        row.scenario = scenario;
        out.push(row);
    }
    Ok(out)
}

/// Run the benchmark on the run folders `runs` (those without checkpoints are skipped) and
/// write `quality.json` and `quality.md` into `dir`.
pub fn write(config: &Config, runs: &[PathBuf], dir: &Path, quiet: bool) -> Result<Quality> {
    let q = &config.experiment.quality;
    let mut rows = fly_all(
        config,
        &mut PidPolicy::nominal(config),
        ("pid", None, "pid", ""),
    )?;
    for run_dir in runs {
        let run = RunFolder::at(run_dir);
        for (model, ckpt) in [("latest", run.latest()), ("best", run.best())] {
            if !checkpoint::model_path(&ckpt).is_file() {
                continue;
            }
            let (mut policy, trained) = checkpoint::load_policy_and_config(&ckpt)?;
            let flight = Config {
                eval: config.eval.clone(),
                experiment: config.experiment.clone(),
                ..trained.clone()
            };
            let group = group_of(&trained);
            let name = run_dir.display().to_string();
            let label = (
                group.as_str(),
                Some(trained.train.seed),
                model,
                name.as_str(),
            );
            rows.extend(fly_all(&flight, policy.as_mut(), label)?);
            if !quiet {
                println!("quality: {} {model}", run_dir.display());
            }
        }
    }
    let mut keys: Vec<(String, String)> = Vec::new();
    for r in &rows {
        let k = (r.group.clone(), r.model.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    let mut cells = Vec::new();
    for (g, m) in &keys {
        for &sc in &q.scenarios {
            let these: Vec<&QualityRow> = rows
                .iter()
                .filter(|r| &r.group == g && &r.model == m && r.scenario == sc)
                .collect();
            if !these.is_empty() {
                cells.push(cell(&these));
            }
        }
    }
    let goals = goals(&cells, &q.scenarios);
    let out = Quality {
        episodes: q.episodes,
        eval_seed: config.eval.seed,
        rows,
        cells,
        goals,
    };
    let json = serde_json::to_string_pretty(&out)
        .map_err(|e| crate::error::Error::Other(format!("quality.json: {e}")))?;
    fsio::write_atomic_str(&dir.join("quality.json"), &json)?;
    fsio::write_atomic_str(&dir.join("quality.md"), &markdown(&out, &q.scenarios))?;
    Ok(out)
}

fn goals(cells: &[QualityCell], scenarios: &[Scenario]) -> Vec<Goals> {
    let find = |g: &str, m: &str, sc: Scenario| {
        cells
            .iter()
            .find(|c| c.group == g && c.model == m && c.scenario == sc)
    };
    let mut groups: Vec<&str> = Vec::new();
    for c in cells.iter().filter(|c| c.model == "latest") {
        if !groups.contains(&c.group.as_str()) {
            groups.push(&c.group);
        }
    }
    groups
        .into_iter()
        .map(|g| {
            let mut ok = true;
            let (mut worst, mut at, mut better) = (0.0f64, String::new(), 0);
            for &sc in scenarios {
                let (Some(c), Some(p)) = (find(g, "latest", sc), find("pid", "pid", sc)) else {
                    ok = false;
                    continue;
                };
                ok &= c.crashes == 0 && c.successes == c.seeds;
                for (k, axis) in ["x", "y", "z"].iter().enumerate() {
                    let ratio = c.mean_abs[k] / p.mean_abs[k];
                    if ratio > worst || ratio.is_nan() {
                        worst = ratio;
                        at = format!("{sc} {axis}");
                    }
                    if ratio < 1.0 {
                        better += 1;
                    }
                }
            }
            Goals {
                group: g.to_string(),
                no_crash_and_success: ok,
                nominal_hold_min: find(g, "latest", Scenario::Nominal)
                    .map_or(f64::NAN, |c| c.horizontal_hold_min),
                worst_ratio_to_pid: worst,
                worst_ratio_at: at,
                better_than_pid: better,
            }
        })
        .collect()
}

fn markdown(q: &Quality, scenarios: &[Scenario]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Policy quality\n\n{} episodes per model and scenario (episode seeds of eval.seed = {}), \
         steps 201-1000. `latest`: the policy the run ends with; `best`: the checkpoint `wac eval RUN` \
         flies. Per group and model: mean over seeds, except crashes (sum), success (seeds), \
         max |dev| and tilt (largest of any seed). hold: time within 0.5 m of the target \
         horizontally (mean over seeds; min seed in brackets).\n",
        q.episodes, q.eval_seed
    );
    for &sc in scenarios {
        let _ = writeln!(s, "## {sc}\n");
        let _ = writeln!(
            s,
            "| group | model | seeds | crashes | success | in band | hold (min) | mean abs x / y / z (m) | worst seed mean abs x / y / z (m) | max abs x / y / z (m) | pitch / roll max (deg) | effort | chatter |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
        for c in q.cells.iter().filter(|c| c.scenario == sc) {
            let t3 = |a: [f64; 3]| format!("{:.3} / {:.3} / {:.3}", a[0], a[1], a[2]);
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {}/{} | {:.1}% | {:.1}% ({:.1}%) | {} | {} | {} | {:.1} / {:.1} | {:.3} | {:.4} |",
                c.group,
                c.model,
                c.seeds,
                c.crashes,
                c.successes,
                c.seeds,
                100.0 * c.time_in_band,
                100.0 * c.horizontal_hold,
                100.0 * c.horizontal_hold_min,
                t3(c.mean_abs),
                t3(c.worst_seed_mean_abs),
                t3(c.max_abs),
                c.tilt_max_deg[0],
                c.tilt_max_deg[1],
                c.effort,
                c.chatter
            );
        }
        s.push('\n');
    }
    let _ = writeln!(
        s,
        "## Goals of the final policies (checkpoints/latest) against the PID\n\n\
         | group | 0 crashes + success everywhere | nominal hold, worst seed (goal >= 95%) | worst mean-abs ratio to PID (goal <= 2) | at | scenario-axes better than PID |\n|---|---|---|---|---|---|"
    );
    for g in &q.goals {
        let _ = writeln!(
            s,
            "| {} | {} | {:.1}% | {:.2} | {} | {} of {} |",
            g.group,
            if g.no_crash_and_success { "yes" } else { "no" },
            100.0 * g.nominal_hold_min,
            g.worst_ratio_to_pid,
            g.worst_ratio_at,
            g.better_than_pid,
            3 * scenarios.len()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(model: &str, sc: Scenario, seed: u64, mean: f64, crashes: usize) -> QualityRow {
        QualityRow {
            group: if model == "pid" { "pid" } else { "g" }.into(),
            seed: Some(seed),
            model: model.into(),
            scenario: sc,
            run: String::new(),
            episodes: 20,
            crashes,
            hover_success: crashes == 0,
            time_in_band: 1.0,
            horizontal_hold: 0.9 + 0.01 * seed as f64,
            mean_abs: [mean, mean, mean],
            max_abs: [2.0 * mean; 3],
            tilt_max_deg: [1.0, 2.0],
            effort: 0.1,
            chatter: 0.01,
        }
    }

    #[test]
    fn cells_pool_seeds_and_goals_compare_with_the_pid() {
        let sc = [Scenario::Nominal, Scenario::Gust];
        let rows = [
            row("pid", Scenario::Nominal, 0, 0.1, 0),
            row("pid", Scenario::Gust, 0, 0.2, 0),
            row("latest", Scenario::Nominal, 1, 0.05, 0),
            row("latest", Scenario::Nominal, 2, 0.15, 0),
            row("latest", Scenario::Gust, 1, 0.5, 1),
            row("latest", Scenario::Gust, 2, 0.3, 0),
        ];
        let c = cell(&[&rows[2], &rows[3]]);
        assert_eq!((c.seeds, c.crashes, c.successes), (2, 0, 2));
        assert!((c.mean_abs[0] - 0.1).abs() < 1e-12);
        assert!((c.worst_seed_mean_abs[1] - 0.15).abs() < 1e-12);
        assert!((c.horizontal_hold_min - 0.91).abs() < 1e-12);
        let cells = vec![
            cell(&[&rows[0]]),
            cell(&[&rows[1]]),
            c,
            cell(&[&rows[4], &rows[5]]),
        ];
        let g = goals(&cells, &sc);
        assert_eq!(g.len(), 1);
        assert!(!g[0].no_crash_and_success, "a crash in the gust");
        assert!((g[0].worst_ratio_to_pid - 2.0).abs() < 1e-12, "0.4 / 0.2");
        assert_eq!(g[0].worst_ratio_at, "gust x");
        assert_eq!(g[0].better_than_pid, 0, "nominal is equal, not better");
        let md = markdown(
            &Quality {
                episodes: 20,
                eval_seed: 0,
                rows: rows.to_vec(),
                cells,
                goals: g,
            },
            &sc,
        );
        assert!(md.contains("## gust") && md.contains("| g | no | 91.0% | 2.00 | gust x |"));
    }
}
