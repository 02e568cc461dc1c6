//! `wac report RUN_DIR...`: the training figures and a summary table of one or more runs.
//!
//! Reads the run folder files written by `wac train` through [`crate::run_folder`], which owns
//! their columns (found by name, so extra columns and another order are fine):
//!
//! * `episodes.csv`: episode, global_step, return, length, terminated, truncated, mean_lambda,
//!   wall_seconds (one row per training episode; `global_step` and `wall_seconds` at its end);
//! * `evals.csv`: global_step, return_mean, return_std, crashes, time_in_band,
//!   horizontal_drift (one row per periodic evaluation);
//! * `timing.csv` (optional): steps, wall_seconds_per_10k, update_mean_us, update_p99_us;
//! * `summary.json` (optional): `algo` and `seed`, if present, name the run.
//!
//! Figures (analogues of the paper's figures 6-8 and 13-15): return and length per episode
//! (rolling mean +- rolling std), cumulative steps against episodes, cumulative training time,
//! time per 10,000 steps, time of one optimisation step, and the evaluations (return +- std,
//! time in band, horizontal drift). The table gives, per run: episodes, steps, wall time,
//! crashes, the first evaluation meeting hover success (no crash and time in band at least
//! `eval.success_fraction`) with its step and wall time, and the final evaluation.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::error::{Error, Result};
use crate::fsio::write_atomic;
use crate::plot::{self, Figure, LineChart, Panel, RefLine, Series};
use crate::run_folder::summary::{Summary, SummaryName};
use crate::run_folder::{EpisodeRow, EvalRow, RunFolder, TimingRow};

/// A loaded run folder.
#[derive(Clone, Debug, PartialEq)]
pub struct Run {
    /// The folder.
    pub dir: PathBuf,
    /// Its label: `algo-sSEED` from `summary.json`, else the folder name.
    pub label: String,
    /// Training episodes.
    pub episodes: Vec<EpisodeRow>,
    /// Periodic evaluations.
    pub evals: Vec<EvalRow>,
    /// Timing (empty if `timing.csv` is missing).
    pub timing: Vec<TimingRow>,
    /// `summary.json`, when it is there and readable: the step count and wall time `wac
    /// train` printed, and the first success it recorded.
    pub summary: Option<Summary>,
}

/// Load a run folder. `episodes.csv` and `evals.csv` are required, `timing.csv` and
/// `summary.json` optional.
pub fn load_run(dir: &Path) -> Result<Run> {
    if dir.is_file() {
        return Err(Error::Input(format!(
            "{}: a file, neither a run folder nor a flight log (no MCAP magic at its start)",
            dir.display()
        )));
    }
    if !dir.is_dir() {
        return Err(Error::Input(format!("{}: not a run folder", dir.display())));
    }
    let folder = RunFolder::at(dir);
    let episodes = folder.read_episodes()?;
    let evals = folder.read_evals()?;
    let timing = folder.read_timing()?;
    let label = match SummaryName::read(dir)? {
        Some(SummaryName {
            algo: Some(a),
            seed: Some(s),
        }) => format!("{a}-s{s}"),
        Some(SummaryName {
            algo: Some(a),
            seed: None,
        }) => a,
        _ => folder.name(),
    };
    // A summary of another version (or none) leaves the numbers to the CSV files.
    let summary = Summary::read(dir).ok();
    Ok(Run {
        dir: dir.to_path_buf(),
        label,
        episodes,
        evals,
        timing,
        summary,
    })
}

/// Load several run folders; repeated labels get `#2`, `#3`, ...
pub fn load_runs(dirs: &[PathBuf]) -> Result<Vec<Run>> {
    let mut runs: Vec<Run> = Vec::with_capacity(dirs.len());
    for d in dirs {
        let mut r = load_run(d)?;
        let base = r.label.clone();
        let mut k = 2;
        while runs.iter().any(|o| o.label == r.label) {
            r.label = format!("{base}#{k}");
            k += 1;
        }
        runs.push(r);
    }
    Ok(runs)
}

/// The summary of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    /// Run label.
    pub label: String,
    /// Training episodes.
    pub episodes: usize,
    /// Environment steps.
    pub steps: u64,
    /// Wall time, s.
    pub wall_seconds: f64,
    /// Training episodes that crashed.
    pub crashes: usize,
    /// Evaluations.
    pub evaluations: usize,
    /// Evaluations meeting hover success.
    pub successful_evaluations: usize,
    /// Steps at the first evaluation meeting hover success.
    pub first_success_step: Option<u64>,
    /// Wall time at that step, s: as recorded at the evaluation (`evals.csv`,
    /// `summary.json`), else interpolated between episode ends.
    pub first_success_seconds: Option<f64>,
    /// Episodes completed by that step.
    pub first_success_episodes: Option<usize>,
    /// The last evaluation.
    pub final_evaluation: Option<EvalRow>,
}

/// Wall time at environment step `step`, interpolated between episode ends.
pub fn wall_time_at(episodes: &[EpisodeRow], step: u64) -> Option<f64> {
    let after = episodes.iter().position(|e| e.global_step >= step)?;
    let e1 = &episodes[after];
    let (s0, w0) = match after.checked_sub(1) {
        Some(i) => (episodes[i].global_step, episodes[i].wall_seconds),
        None => (0, 0.0),
    };
    if e1.global_step == s0 {
        return Some(e1.wall_seconds);
    }
    let f = (step.saturating_sub(s0)) as f64 / (e1.global_step - s0) as f64;
    Some(w0 + f * (e1.wall_seconds - w0))
}

/// Summarise a run; an evaluation meets hover success with no crash and
/// `time_in_band >= success_fraction`.
pub fn summarize(run: &Run, success_fraction: f64) -> RunSummary {
    let ok = |e: &&EvalRow| e.crashes == 0 && e.time_in_band >= success_fraction;
    let first = run.evals.iter().find(ok);
    let step = first.map(|e| e.global_step);
    // The steps and wall time `wac train` reported (summary.json); the last finished
    // episode's are short of them by the episode in progress at the end.
    let last_episode = run.episodes.last();
    let (steps, wall_seconds) = match &run.summary {
        Some(s) => (s.steps, s.wall_seconds),
        None => (
            last_episode.map_or(0, |e| e.global_step),
            last_episode.map_or(0.0, |e| e.wall_seconds),
        ),
    };
    let recorded_wall = first.and_then(|e| e.wall_seconds).or_else(|| {
        let f = run.summary.as_ref()?.first_success?;
        (Some(f.step) == step).then_some(f.wall_seconds)
    });
    RunSummary {
        label: run.label.clone(),
        episodes: run.episodes.len(),
        steps,
        wall_seconds,
        crashes: run.episodes.iter().filter(|e| e.terminated).count(),
        evaluations: run.evals.len(),
        successful_evaluations: run.evals.iter().filter(ok).count(),
        first_success_step: step,
        first_success_seconds: recorded_wall
            .or_else(|| step.and_then(|s| wall_time_at(&run.episodes, s))),
        first_success_episodes: step
            .map(|s| run.episodes.iter().filter(|e| e.global_step <= s).count()),
        final_evaluation: run.evals.last().copied(),
    }
}

/// The summary table for the terminal: one row per run.
pub fn table(summaries: &[RunSummary]) -> String {
    let head = [
        "run",
        "episodes",
        "steps",
        "wall (s)",
        "crashes",
        "evals ok",
        "first success: step",
        "wall (s)",
        "episodes",
        "final eval: return",
        "crashes",
        "in band",
        "drift (m)",
    ];
    let rows: Vec<Vec<String>> = summaries
        .iter()
        .map(|s| {
            let opt = |v: Option<String>| v.unwrap_or_else(|| "-".to_string());
            let fe = s.final_evaluation;
            vec![
                s.label.clone(),
                s.episodes.to_string(),
                s.steps.to_string(),
                format!("{:.1}", s.wall_seconds),
                s.crashes.to_string(),
                format!("{}/{}", s.successful_evaluations, s.evaluations),
                opt(s.first_success_step.map(|x| x.to_string())),
                opt(s.first_success_seconds.map(|x| format!("{x:.1}"))),
                opt(s.first_success_episodes.map(|x| x.to_string())),
                opt(fe.map(|e| format!("{:.0} +- {:.0}", e.return_mean, e.return_std))),
                opt(fe.map(|e| e.crashes.to_string())),
                opt(fe.map(|e| format!("{:.1}%", 100.0 * e.time_in_band))),
                opt(fe.map(|e| plot::fmt_value(e.horizontal_drift))),
            ]
        })
        .collect();
    let widths: Vec<usize> = (0..head.len())
        .map(|j| {
            rows.iter()
                .map(|r| r[j].chars().count())
                .chain([head[j].len()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let mut out = String::new();
    let line = |out: &mut String, cells: &[&str]| {
        for (j, c) in cells.iter().enumerate() {
            let w = widths[j];
            if j == 0 {
                let _ = write!(out, "{c:<w$}");
            } else {
                let _ = write!(out, "  {c:>w$}");
            }
        }
        out.push('\n');
    };
    line(&mut out, &head);
    let rule: Vec<String> = widths.iter().map(|w| "-".repeat(*w)).collect();
    line(
        &mut out,
        &rule.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    for r in &rows {
        line(&mut out, &r.iter().map(String::as_str).collect::<Vec<_>>());
    }
    out
}

/// Rolling mean and population std over the last `window` values (fewer at the start).
pub fn rolling(values: &[f64], window: usize) -> Vec<(f64, f64)> {
    let w = window.max(1);
    (0..values.len())
        .map(|i| {
            let s = &values[(i + 1).saturating_sub(w)..=i];
            let n = s.len() as f64;
            let m = s.iter().sum::<f64>() / n;
            let var = s.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n;
            (m, var.sqrt())
        })
        .collect()
}

/// Window of the rolling statistics: about a fiftieth of the longest run, at least 1.
fn window(runs: &[Run]) -> usize {
    (runs.iter().map(|r| r.episodes.len()).max().unwrap_or(0) / 50).max(1)
}

fn rolling_series(runs: &[Run], value: impl Fn(&EpisodeRow) -> f64) -> Vec<Series> {
    let w = window(runs);
    runs.iter()
        .map(|r| {
            let v: Vec<f64> = r.episodes.iter().map(&value).collect();
            let st = rolling(&v, w);
            let x = r.episodes.iter().map(|e| e.episode as f64);
            let pts = x.clone().zip(&st).map(|(x, (m, _))| (x, *m)).collect();
            let band = x.zip(&st).map(|(x, (m, s))| (x, m - s, m + s)).collect();
            Series::new(r.label.clone(), pts).with_band(band)
        })
        .collect()
}

fn line(title: &str, x: &str, y: &str, series: Vec<Series>) -> Panel {
    Panel::Line(LineChart {
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        series,
        ..LineChart::default()
    })
}

/// Every training figure: (file name, SVG text). Timing figures only if some run has timing.
pub fn figures(runs: &[Run], success_fraction: f64) -> Vec<(String, String)> {
    let w = window(runs);
    let per = |s: &str| {
        if w > 1 {
            format!("{s} (mean +- std of the last {w} episodes)")
        } else {
            s.to_string()
        }
    };
    let mut out = vec![
        (
            "reward.svg",
            Figure::new(
                "",
                1,
                vec![line(
                    &per("Return per episode"),
                    "episode",
                    "return",
                    rolling_series(runs, |e| e.ret),
                )],
            ),
        ),
        (
            "episode_length.svg",
            Figure::new(
                "",
                1,
                vec![line(
                    &per("Steps per episode"),
                    "episode",
                    "steps",
                    rolling_series(runs, |e| e.length as f64),
                )],
            ),
        ),
        (
            "cumulative_steps.svg",
            Figure::new(
                "",
                1,
                vec![line(
                    "Cumulative steps",
                    "episode",
                    "environment steps",
                    runs.iter()
                        .map(|r| {
                            let pts = r
                                .episodes
                                .iter()
                                .map(|e| (e.episode as f64, e.global_step as f64))
                                .collect();
                            Series::new(r.label.clone(), pts)
                        })
                        .collect(),
                )],
            ),
        ),
        (
            "training_time.svg",
            Figure::new(
                "",
                1,
                vec![line(
                    "Cumulative training time",
                    "environment steps",
                    "wall time (s)",
                    runs.iter()
                        .map(|r| {
                            let pts = r
                                .episodes
                                .iter()
                                .map(|e| (e.global_step as f64, e.wall_seconds))
                                .collect();
                            Series::new(r.label.clone(), pts)
                        })
                        .collect(),
                )],
            ),
        ),
    ];
    let evals = |f: fn(&EvalRow) -> f64| -> Vec<Series> {
        runs.iter()
            .map(|r| {
                Series::new(
                    r.label.clone(),
                    r.evals
                        .iter()
                        .map(|e| (e.global_step as f64, f(e)))
                        .collect(),
                )
            })
            .collect()
    };
    let mut ret = evals(|e| e.return_mean);
    for (s, r) in ret.iter_mut().zip(runs) {
        s.band = r
            .evals
            .iter()
            .map(|e| {
                (
                    e.global_step as f64,
                    e.return_mean - e.return_std,
                    e.return_mean + e.return_std,
                )
            })
            .collect();
    }
    let mut band = LineChart {
        title: "Time in band".into(),
        x_label: "environment steps".into(),
        y_label: "fraction of steps".into(),
        series: evals(|e| e.time_in_band),
        ..LineChart::default()
    };
    band.ref_lines
        .push(RefLine::y(success_fraction, "hover success"));
    out.push((
        "evaluation.svg",
        Figure::new(
            "Periodic evaluation",
            1,
            vec![
                line("Return (mean +- std)", "environment steps", "return", ret),
                Panel::Line(band),
                line(
                    "Crashes",
                    "environment steps",
                    "episodes",
                    evals(|e| e.crashes as f64),
                ),
                line(
                    "Horizontal drift",
                    "environment steps",
                    "drift (m)",
                    evals(|e| e.horizontal_drift),
                ),
            ],
        ),
    ));
    let timed: Vec<&Run> = runs.iter().filter(|r| !r.timing.is_empty()).collect();
    if !timed.is_empty() {
        let series = |f: fn(&TimingRow) -> f64| -> Vec<Series> {
            timed
                .iter()
                .map(|r| {
                    Series::new(
                        r.label.clone(),
                        r.timing.iter().map(|t| (t.steps as f64, f(t))).collect(),
                    )
                })
                .collect()
        };
        out.push((
            "time_per_10k.svg",
            Figure::new(
                "",
                1,
                vec![line(
                    "Wall time per 10,000 steps",
                    "environment steps",
                    "wall time (s)",
                    series(|t| t.wall_seconds_per_10k),
                )],
            ),
        ));
        let mut upd = series(|t| t.update_mean_us);
        for (i, (s, r)) in series(|t| t.update_p99_us)
            .into_iter()
            .zip(&timed)
            .enumerate()
        {
            upd.push(
                Series::new(format!("{} p99", r.label), s.points)
                    .with_color(plot::color(i))
                    .dashed(),
            );
        }
        out.push((
            "update_time.svg",
            Figure::new(
                "",
                1,
                vec![line(
                    "Time of one optimisation step (mean; p99 dashed)",
                    "environment steps",
                    "time (us)",
                    upd,
                )],
            ),
        ));
    }
    out.into_iter()
        .map(|(n, f)| (n.to_string(), f.to_svg()))
        .collect()
}

/// Write `report.md`, `summary.json` and `figures/*.svg` for these runs into `dir`.
pub fn write(dir: &Path, runs: &[Run], success_fraction: f64) -> Result<Vec<PathBuf>> {
    crate::fsio::ensure_dir(dir)?;
    let fig_dir = dir.join("figures");
    crate::fsio::ensure_dir(&fig_dir)?;
    let mut files = Vec::new();
    let figs = figures(runs, success_fraction);
    for (name, svg) in &figs {
        let p = fig_dir.join(name);
        write_atomic(&p, svg.as_bytes())?;
        files.push(p);
    }
    let summaries: Vec<RunSummary> = runs
        .iter()
        .map(|r| summarize(r, success_fraction))
        .collect();
    let json = serde_json::to_vec_pretty(&summaries)
        .map_err(|e| Error::Other(format!("cannot serialise the summary: {e}")))?;
    let p = dir.join("summary.json");
    write_atomic(&p, &json)?;
    files.push(p);
    let mut md = String::from("# Training report\n\n");
    for r in runs {
        let _ = writeln!(md, "- `{}`: {}", r.label, r.dir.display());
    }
    let _ = writeln!(
        md,
        "\nHover success: an evaluation with no crash and at least {:.1}% of its steady-window \
         steps in the band.\n\n```text\n{}```\n",
        100.0 * success_fraction,
        table(&summaries)
    );
    for (name, _) in &figs {
        let _ = writeln!(md, "![{name}](figures/{name})\n");
    }
    let p = dir.join("report.md");
    write_atomic(&p, md.as_bytes())?;
    files.push(p);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_run(dir: &Path, evals: &str) {
        std::fs::create_dir_all(dir).unwrap();
        let mut ep = String::from(
            "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds\n",
        );
        // Ten episodes of 100 steps, 2 s each; the first four crash.
        for i in 0..10 {
            let crash = u8::from(i < 4);
            let _ = writeln!(
                ep,
                "{i},{},{},100,{crash},{},0.5,{}",
                (i + 1) * 100,
                100 * i,
                1 - crash,
                2 * (i + 1)
            );
        }
        std::fs::write(dir.join("episodes.csv"), ep).unwrap();
        std::fs::write(dir.join("evals.csv"), evals).unwrap();
        std::fs::write(
            dir.join("timing.csv"),
            "steps,wall_seconds_per_10k,update_mean_us,update_p99_us\n500,10,300,900\n1000,11,310,950\n",
        )
        .unwrap();
        std::fs::write(dir.join("summary.json"), r#"{"algo": "wac", "seed": 3}"#).unwrap();
    }

    const EVALS: &str = "global_step,return_mean,return_std,crashes,time_in_band,horizontal_drift,extra\n\
        300,100,10,2,0.5,1.0,x\n\
        450,900,20,0,0.97,0.5,x\n\
        600,950,5,0,0.90,0.4,x\n\
        1000,990,5,0,0.99,0.3,x\n";

    #[test]
    fn report_takes_the_step_count_and_first_success_time_from_summary_json() {
        use crate::run_folder::checkpoint::FirstSuccess;
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("r");
        // The success comes at step 1050, after the last finished episode (step 1000), as
        // at the end of a run whose last episode is still in progress.
        write_run(
            &run_dir,
            "global_step,return_mean,return_std,crashes,time_in_band,horizontal_drift\n\
             300,100,10,2,0.5,1.0\n1050,990,5,0,0.99,0.3\n",
        );
        let summary = Summary {
            format: crate::run_folder::summary::FORMAT.into(),
            version: crate::run_folder::summary::VERSION,
            algo: "wac".into(),
            seed: 3,
            steps: 1100,
            steps_planned: 1100,
            episodes: 10,
            crashes: 4,
            updates: 900,
            wall_seconds: 22.5,
            steps_per_second: 0.0,
            update_mean_us: 1.0,
            decision_mean_us: 1.0,
            threads: 1,
            pool_parts_by_caller: 0.0,
            first_success: Some(FirstSuccess {
                step: 1050,
                wall_seconds: 21.25,
                episodes: 10,
            }),
            evaluations: 2,
            successful_evaluations: 1,
            best: None,
            final_eval: None,
            interrupted: false,
            stopped_early: false,
        };
        summary.write(&run_dir).unwrap();
        let s = summarize(&load_run(&run_dir).unwrap(), 0.95);
        assert_eq!((s.steps, s.wall_seconds), (1100, 22.5));
        assert_eq!(s.first_success_step, Some(1050));
        assert_eq!(s.first_success_seconds, Some(21.25));
        // An evaluation's own wall time (evals.csv) is used first.
        std::fs::write(
            run_dir.join("evals.csv"),
            "global_step,return_mean,return_std,crashes,time_in_band,horizontal_drift,final_drift,mean_length,hover_success,wall_seconds\n\
             1050,990,5,0,0.99,0.3,0.1,1000,1,21.0\n",
        )
        .unwrap();
        let s = summarize(&load_run(&run_dir).unwrap(), 0.95);
        assert_eq!(s.first_success_seconds, Some(21.0));
    }

    #[test]
    fn random_bytes_are_neither_a_run_folder_nor_a_flight_log() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("x.bin");
        std::fs::write(&f, [7u8; 100]).unwrap();
        let e = load_run(&f).unwrap_err().to_string();
        assert!(
            e.contains("a file, neither a run folder nor a flight log"),
            "{e}"
        );
    }

    #[test]
    fn summary_of_a_run() {
        let dir = tempfile::tempdir().unwrap();
        let run_dir = dir.path().join("wac-s3-x");
        write_run(&run_dir, EVALS);
        let run = load_run(&run_dir).unwrap();
        assert_eq!(run.label, "wac-s3");
        assert_eq!(
            (run.episodes.len(), run.evals.len(), run.timing.len()),
            (10, 4, 2)
        );
        let s = summarize(&run, 0.95);
        assert_eq!((s.episodes, s.steps, s.crashes), (10, 1000, 4));
        assert_eq!(s.wall_seconds, 20.0);
        assert_eq!((s.successful_evaluations, s.evaluations), (2, 4));
        assert_eq!(s.first_success_step, Some(450));
        // Step 450 is half-way through episode 4 (steps 400-500, 8-10 s).
        assert_eq!(s.first_success_seconds, Some(9.0));
        assert_eq!(s.first_success_episodes, Some(4));
        assert_eq!(s.final_evaluation.map(|e| e.global_step), Some(1000));
        assert_eq!(wall_time_at(&run.episodes, 50), Some(1.0));
        assert_eq!(wall_time_at(&run.episodes, 5000), None);
        let t = table(&[s]);
        assert!(t.lines().nth(2).unwrap().starts_with("wac-s3"), "{t}");

        let out = dir.path().join("rep");
        let runs = load_runs(&[run_dir.clone(), run_dir]).unwrap();
        assert_eq!(runs[1].label, "wac-s3#2");
        let files = write(&out, &runs, 0.95).unwrap();
        assert_eq!(files.len(), 7 + 2);
        for f in &files {
            if f.extension().is_some_and(|e| e == "svg") {
                let svg = std::fs::read_to_string(f).unwrap();
                for panel in crate::plot::tests::series_names(&svg) {
                    assert!(
                        panel.len() >= 2 && panel[..2] == ["wac-s3", "wac-s3#2"],
                        "{f:?}: {panel:?}"
                    );
                }
            }
        }
        let svg = std::fs::read_to_string(out.join("figures/update_time.svg")).unwrap();
        assert_eq!(
            crate::plot::tests::series_names(&svg)[0],
            ["wac-s3", "wac-s3#2", "wac-s3 p99", "wac-s3#2 p99"]
        );
    }

    #[test]
    fn rolling_statistics() {
        let r = rolling(&[1.0, 3.0, 5.0, 7.0], 2);
        assert_eq!(r, vec![(1.0, 0.0), (2.0, 1.0), (4.0, 1.0), (6.0, 1.0)]);
    }

    #[test]
    fn malformed_files_are_errors_that_say_where() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path().join("r");
        write_run(&d, "global_step,return_mean\n1,2\n");
        let e = load_run(&d).unwrap_err().to_string();
        assert!(
            e.contains("evals.csv: missing column `return_std`, `crashes`, `time_in_band`"),
            "{e}"
        );
        write_run(&d, EVALS);
        std::fs::write(
            d.join("episodes.csv"),
            "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds\n\
             0,100,5,100,maybe,0,0,1\n",
        )
        .unwrap();
        let e = load_run(&d).unwrap_err().to_string();
        assert!(
            e.contains("episodes.csv:2: column `terminated`: `maybe`"),
            "{e}"
        );
        std::fs::write(
            d.join("episodes.csv"),
            "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds\n\n\
             0,100,five,100,1,0,0,1\n",
        )
        .unwrap();
        let e = load_run(&d).unwrap_err().to_string();
        assert!(e.contains("episodes.csv:3: column `return`: `five`"), "{e}");
        let e = load_run(&dir.path().join("missing"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a run folder"), "{e}");
    }
}
