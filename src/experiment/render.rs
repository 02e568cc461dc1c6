//! Rendering an experiment's summary: `summary.md` (the tables, the paper's claims, the
//! figures with their captions, every run, every statistic) and `figures/*.svg`, the analogues
//! of the paper's figures 6, 7, 8, 11, 13, 14 and 15, with one curve per group (the mean across
//! seeds and a band of one standard deviation), aligned as [`super::curves`] describes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::curves::{self, AlignedPoint, Interp};
use super::stats::Spread;
use super::summary::{
    Count, ExperimentSummary, GroupSummary, HOVER_FIELDS, HoverField, HoverRow, Loaded, LoadedRun,
    RunStatus, fmt_ci, mean_of,
};
use crate::error::Result;
use crate::fsio;
use crate::plot::{self, BarChart, BarSeries, Figure, LineChart, Panel, RefLine, Series};
use crate::report;
use crate::run_folder::{EpisodeRow, TimingRow};

/// `mean ± std [CI]`, or `-`.
fn cell(s: Option<&Spread>) -> String {
    match s {
        None => "-".into(),
        Some(s) if s.n == 1 => format!("{} (1 seed)", plot::fmt_value(s.mean)),
        Some(s) => format!(
            "{} ± {} {}",
            plot::fmt_value(s.mean),
            plot::fmt_value(s.std.unwrap_or(f64::NAN)),
            fmt_ci(s.ci)
        ),
    }
}

/// A Markdown table; a `|` inside a cell is escaped.
fn table(md: &mut String, head: &[&str], rows: &[Vec<String>]) {
    let line = |cells: Vec<String>| {
        let cells: Vec<String> = cells.iter().map(|c| c.replace('|', "\\|")).collect();
        format!("| {} |\n", cells.join(" | "))
    };
    md.push_str(&line(head.iter().map(|h| h.to_string()).collect()));
    let _ = writeln!(md, "|{}", "---|".repeat(head.len()));
    for r in rows {
        md.push_str(&line(r.clone()));
    }
    md.push('\n');
}

fn count(c: Count) -> String {
    format!("{} of {}", c.k, c.n)
}

/// Render `summary.md`.
pub fn markdown(s: &ExperimentSummary, figures: &[(String, String)]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Experiment `{}`\n", s.name);
    if s.partial {
        md.push_str(
            "**Partial:** some planned runs are not complete; the statistics cover the complete \
             runs only (listed under Runs).",
        );
        if !s.evaluated {
            md.push_str(
                " The final policies were not evaluated. Continue with `wac experiment --resume \
                 DIR`, or build the full summary with `wac experiment --merge`.",
            );
        }
        md.push_str("\n\n");
    }
    let _ = writeln!(
        md,
        "Every cell is the mean ± sample standard deviation across seeds, with the 95% \
         percentile-bootstrap confidence interval of the mean in brackets ({} resamples of the \
         seeds, bootstrap seed {}); min and max are in `summary.json` and under All statistics. \
         The final policies (`checkpoints/latest`) and the best checkpoints flew the same {} \
         evaluation episodes of {} steps (seed {}, scenario {}); hover metrics are over the \
         steady window after step {}; hover success is no crash and at least {:.0}% of those \
         steps within ±{} m of the target height.\n",
        s.bootstrap.resamples,
        s.bootstrap.seed,
        s.eval.episodes,
        s.eval.steps,
        s.eval.seed,
        s.eval.scenario,
        s.eval.settle_steps,
        100.0 * s.eval.success_fraction,
        s.eval.band
    );
    let mut rows = Vec::new();
    for g in &s.groups {
        rows.push(vec![
            format!("`{}`", g.name),
            g.algo.name().into(),
            if g.overrides.is_empty() {
                "-".into()
            } else {
                g.overrides
                    .iter()
                    .map(|o| format!("`{o}`"))
                    .collect::<Vec<_>>()
                    .join(" ")
            },
            format!("{:?}", g.seeds),
            if g.excluded.is_empty() {
                "-".into()
            } else {
                g.excluded.join(", ")
            },
        ]);
    }
    md.push_str("## Groups\n\n");
    table(
        &mut md,
        &["group", "algorithm", "overrides", "seeds", "left out"],
        &rows,
    );

    md.push_str("## Training\n\n");
    let rows: Vec<Vec<String>> = s
        .groups
        .iter()
        .map(|g| {
            let f = &g.first_success;
            vec![
                format!("`{}`", g.name),
                cell(g.training.get("episodes")),
                cell(g.training.get("crashes")),
                count(f.reached),
                cell(f.steps.as_ref()),
                cell(f.wall_seconds.as_ref()),
                f.steps_lower_bound.map_or("-".into(), plot::fmt_value),
                cell(g.training.get("wall_seconds")),
            ]
        })
        .collect();
    table(
        &mut md,
        &[
            "group",
            "episodes",
            "crashes",
            "reached hover success",
            "first success: step",
            "first success: wall (s)",
            "step, not reached = budget (>=)",
            "training wall (s)",
        ],
        &rows,
    );
    md.push_str(
        "First success: the first training evaluation (`train.eval_episodes` episodes every \
         `train.eval_every` steps) meeting hover success. Its step and wall time are over the \
         seeds that reached it only; the next column counts every seed that did not at its last \
         step, a lower bound of the mean.\n\n",
    );

    md.push_str("## Episode ratios\n\n");
    let rows: Vec<Vec<String>> = s
        .ratios
        .iter()
        .map(|r| {
            vec![
                format!("`{}` / `{}`", r.numerator, r.denominator),
                format!("{:.3}", r.value),
                fmt_ci(r.ci),
                match (r.paper, r.numerator.as_str()) {
                    (Some(p), "ddpg") => format!("{p:.2} (implied: 0.45 / 0.80)"),
                    (Some(p), _) => format!("{p:.2}"),
                    (None, _) => "-".into(),
                },
            ]
        })
        .collect();
    table(
        &mut md,
        &["mean episodes", "ours", "95% CI", "paper"],
        &rows,
    );

    let pid_row = |f: fn(&HoverRow) -> f64| s.pid.as_ref().map(|h| plot::fmt_value(f(h)));
    for (title, keys) in [
        (
            "## Final policies: deviation per axis\n\n",
            &[
                "mean_abs_x",
                "mean_abs_y",
                "mean_abs_z",
                "rms_x",
                "rms_y",
                "rms_z",
            ][..],
        ),
        (
            "## Final policies: largest deviation, attitude, outcome\n\n",
            &[
                "max_abs_x",
                "max_abs_y",
                "max_abs_z",
                "pitch_max_deg",
                "pitch_std_deg",
                "roll_max_deg",
                "roll_std_deg",
                "crashes",
                "time_in_band",
            ][..],
        ),
    ] {
        md.push_str(title);
        let fields: Vec<&HoverField> = keys
            .iter()
            .filter_map(|k| HOVER_FIELDS.iter().find(|f| f.0 == *k))
            .collect();
        let mut head = vec!["group"];
        head.extend(fields.iter().map(|f| f.1));
        let last = title.contains("outcome");
        if last {
            head.push("hover success");
        }
        let mut rows: Vec<Vec<String>> = s
            .groups
            .iter()
            .map(|g| {
                let mut r = vec![format!("`{}`", g.name)];
                r.extend(fields.iter().map(|f| cell(g.final_policy.get(f.0))));
                if last {
                    r.push(count(g.final_hover_success));
                }
                r
            })
            .collect();
        if s.pid.is_some() {
            let mut r = vec!["nominal PID (reference)".to_string()];
            r.extend(fields.iter().map(|f| pid_row(f.2).unwrap_or_default()));
            if last {
                r.push(if s.pid.as_ref().is_some_and(|h| h.hover_success) {
                    "yes".into()
                } else {
                    "no".into()
                });
            }
            rows.push(r);
        }
        table(&mut md, &head, &rows);
    }
    md.push_str("## Best checkpoints (chosen by the training evaluations)\n\n");
    let rows: Vec<Vec<String>> = s
        .groups
        .iter()
        .map(|g| {
            vec![
                format!("`{}`", g.name),
                cell(g.best_policy.get("mean_abs_x")),
                cell(g.best_policy.get("mean_abs_y")),
                cell(g.best_policy.get("mean_abs_z")),
                cell(g.best_policy.get("crashes")),
                count(g.best_hover_success),
            ]
        })
        .collect();
    table(
        &mut md,
        &[
            "group",
            "mean abs x (m)",
            "mean abs y (m)",
            "mean abs z-target (m)",
            "crashed episodes",
            "hover success",
        ],
        &rows,
    );

    md.push_str("## Cost\n\n");
    let rows: Vec<Vec<String>> = s
        .groups
        .iter()
        .map(|g| {
            vec![
                format!("`{}`", g.name),
                cell(g.training.get("time_per_10k_s")),
                cell(g.training.get("update_mean_us")),
                cell(g.training.get("update_p99_us")),
                cell(g.training.get("decision_mean_us")),
            ]
        })
        .collect();
    table(
        &mut md,
        &[
            "group",
            "wall time per 10,000 steps (s)",
            "optimisation step, mean (us)",
            "optimisation step, p99 (us)",
            "one decision, mean (us)",
        ],
        &rows,
    );
    md.push_str(
        "Wall time per 10,000 steps is the mean of a run's `timing.csv` rows (evaluations \
         included), or its total wall time per step when it has none (runs shorter than 10,000 \
         steps). The p99 of a run is the median over its 10,000-step windows of each window's \
         99th percentile. Runs sharing the machine slow each other: compare times only between \
         runs made with the same `--jobs` on an otherwise idle machine.\n\n",
    );

    md.push_str("## The paper's claims\n\n");
    let rows: Vec<Vec<String>> = s
        .claims
        .iter()
        .map(|c| {
            vec![
                c.claim.clone(),
                c.ours.clone(),
                match c.holds {
                    Some(true) => "yes".into(),
                    Some(false) => "no".into(),
                    None => "-".into(),
                },
            ]
        })
        .collect();
    table(&mut md, &["claim", "ours", "holds"], &rows);
    md.push_str(
        "Orderings compare means; read them with the intervals above before calling a \
         difference real.\n\n",
    );

    if !figures.is_empty() {
        md.push_str("## Figures\n\n");
        for (file, caption) in figures {
            let _ = writeln!(md, "![{file}](figures/{file})\n\n{caption}\n");
        }
    }

    md.push_str("## Runs\n\n");
    let rows: Vec<Vec<String>> = s
        .runs
        .iter()
        .map(|r| {
            vec![
                format!("`{}`", r.name),
                r.status.name().to_string(),
                format!("{} / {}", r.steps, r.steps_planned),
                r.episodes.to_string(),
                r.crashes.to_string(),
                r.first_success.map_or("-".into(), |f| f.step.to_string()),
                format!("{:.1}", r.wall_seconds),
                r.final_eval.as_ref().map_or("-".into(), |h| {
                    format!(
                        "{} crashed, {}",
                        h.crashes,
                        if h.hover_success {
                            "success"
                        } else {
                            "no success"
                        }
                    )
                }),
                r.note.clone(),
            ]
        })
        .collect();
    table(
        &mut md,
        &[
            "run",
            "status",
            "steps",
            "episodes",
            "crashes",
            "first success",
            "wall (s)",
            "final policy",
            "note",
        ],
        &rows,
    );
    if !s.warnings.is_empty() {
        md.push_str("## Warnings\n\n");
        for w in &s.warnings {
            let _ = writeln!(md, "- {w}");
        }
        md.push('\n');
    }

    md.push_str("## All statistics\n\n");
    let mut rows = Vec::new();
    for g in &s.groups {
        let f = &g.first_success;
        let mut all: Vec<(String, &Spread)> = Vec::new();
        for (k, v) in &g.training {
            all.push((k.clone(), v));
        }
        for (k, v) in [
            ("first_success.steps", &f.steps),
            ("first_success.wall_seconds", &f.wall_seconds),
            ("first_success.episodes", &f.episodes),
        ] {
            if let Some(v) = v {
                all.push((k.into(), v));
            }
        }
        for (k, v) in &g.final_policy {
            all.push((format!("final.{k}"), v));
        }
        for (k, v) in &g.best_policy {
            all.push((format!("best.{k}"), v));
        }
        for (k, v) in all {
            rows.push(vec![
                format!("`{}`", g.name),
                k,
                v.n.to_string(),
                plot::fmt_value(v.mean),
                v.std.map_or("-".into(), plot::fmt_value),
                plot::fmt_value(v.min),
                plot::fmt_value(v.max),
                fmt_ci(v.ci),
            ]);
        }
    }
    table(
        &mut md,
        &[
            "group", "quantity", "n", "mean", "std", "min", "max", "95% CI",
        ],
        &rows,
    );
    md
}

// ---------------------------------------------------------------------------------------------
// Figures
// ---------------------------------------------------------------------------------------------

/// Points and a ±std band of an aligned curve.
fn aligned_series(name: &str, color: &str, pts: &[AlignedPoint]) -> Series {
    Series::new(name, pts.iter().map(|p| (p.x, p.mean)).collect())
        .with_band(
            pts.iter()
                .map(|p| (p.x, p.mean - p.std, p.mean + p.std))
                .collect(),
        )
        .with_color(color)
}

fn line_fig(title: &str, x: &str, y: &str, series: Vec<Series>) -> Figure {
    Figure::new(
        "",
        1,
        vec![Panel::Line(LineChart {
            title: title.into(),
            x_label: x.into(),
            y_label: y.into(),
            series,
            ..LineChart::default()
        })],
    )
}

/// Every figure: (file name, caption, SVG).
pub(crate) fn figures(s: &ExperimentSummary, runs: &[LoadedRun]) -> Vec<(String, String, String)> {
    let members = |g: &GroupSummary| -> Vec<&Loaded> {
        let mut v: Vec<&Loaded> = runs
            .iter()
            .map(|r| &r.0)
            .filter(|r| r.record.group == g.name && r.record.status == RunStatus::Complete)
            .filter(|r| r.run.is_some())
            .collect();
        v.sort_by_key(|r| r.record.seed);
        v
    };
    let longest = runs
        .iter()
        .filter_map(|r| r.0.run.as_ref().map(|x| x.episodes.len()))
        .max()
        .unwrap_or(0);
    let w = (longest / 50).max(1);
    let max_steps = runs
        .iter()
        .filter(|r| r.0.record.status == RunStatus::Complete)
        .map(|r| r.0.record.steps)
        .max()
        .unwrap_or(0) as f64;
    let grid = curves::grid(max_steps, 200);
    let mut out = Vec::new();

    let smoothing = if w > 1 {
        format!("each run smoothed by a rolling mean of its last {w} episodes, then ")
    } else {
        String::new()
    };
    let by_index = |value: fn(&EpisodeRow) -> f64| -> Vec<Series> {
        s.groups
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let per: Vec<Vec<f64>> = members(g)
                    .iter()
                    .filter_map(|r| r.run.as_ref())
                    .map(|r| {
                        let v: Vec<f64> = r.episodes.iter().map(value).collect();
                        report::rolling(&v, w).into_iter().map(|(m, _)| m).collect()
                    })
                    .collect();
                let pts = curves::align_by_index(&per, curves::half(per.len()));
                aligned_series(&g.name, plot::color(i), &pts)
            })
            .collect()
    };
    let idx_caption = |what: &str, paper: &str| {
        format!(
            "Analogue of the paper's {paper}: {what} per training episode, aligned by episode \
             number: {smoothing}the mean across seeds (line) ± one sample standard deviation \
             (band) at each episode number, drawn while at least half of a group's seeds have \
             that episode."
        )
    };
    out.push((
        "fig06_return.svg".to_string(),
        idx_caption("the return", "fig. 6"),
        line_fig(
            "Return per episode",
            "episode",
            "return",
            by_index(|e| e.ret),
        ),
    ));
    out.push((
        "fig07_length.svg".to_string(),
        idx_caption("the steps", "fig. 7"),
        line_fig(
            "Steps per episode",
            "episode",
            "steps",
            by_index(|e| e.length as f64),
        ),
    ));
    let by_step = |points: fn(&Loaded) -> Vec<(f64, f64)>, interp: Interp| -> Vec<Series> {
        s.groups
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let per: Vec<Vec<(f64, f64)>> = members(g).iter().map(|r| points(r)).collect();
                let pts = curves::align_on_grid(&per, &grid, interp, curves::half(per.len()));
                aligned_series(&g.name, plot::color(i), &pts)
            })
            .collect()
    };
    let episodes_by_step = |r: &Loaded| -> Vec<(f64, f64)> {
        let mut v = vec![(0.0, 0.0)];
        if let Some(run) = &r.run {
            v.extend(
                run.episodes
                    .iter()
                    .enumerate()
                    .map(|(i, e)| (e.global_step as f64, (i + 1) as f64)),
            );
        }
        let n = v.len() as f64 - 1.0;
        v.push((r.record.steps as f64, n));
        v
    };
    out.push((
        "fig08_episodes.svg".to_string(),
        "Analogue of the paper's fig. 8 (total steps against episodes), with the axes \
         swapped so seeds can be averaged: training episodes finished by each global step, \
         aligned by global step (each seed read as a step function on 201 evenly spaced \
         steps); mean across seeds ± one sample standard deviation."
            .to_string(),
        line_fig(
            "Episodes finished",
            "environment steps",
            "episodes",
            by_step(episodes_by_step, Interp::Step),
        ),
    ));
    let wall_by_step = |r: &Loaded| -> Vec<(f64, f64)> {
        let mut v = vec![(0.0, 0.0)];
        if let Some(run) = &r.run {
            v.extend(
                run.episodes
                    .iter()
                    .map(|e| (e.global_step as f64, e.wall_seconds)),
            );
        }
        v.push((r.record.steps as f64, r.record.wall_seconds));
        v
    };
    out.push((
        "fig13_training_time.svg".to_string(),
        "Analogue of the paper's fig. 13: cumulative training wall time (evaluations \
         included) against global steps, aligned by global step (each seed interpolated \
         linearly between its episode ends on 201 evenly spaced steps); mean across seeds ± one \
         sample standard deviation."
            .to_string(),
        line_fig(
            "Cumulative training time",
            "environment steps",
            "wall time (s)",
            by_step(wall_by_step, Interp::Linear),
        ),
    ));

    // Fig. 11: deviation per axis of the final policies.
    let mut bar_names: Vec<String> = s.groups.iter().map(|g| g.name.clone()).collect();
    if s.pid.is_some() {
        bar_names.push("nominal PID".into());
    }
    let axis_bars = |keys: [&str; 3], title: &str| -> Panel {
        let mut series: Vec<BarSeries> = s
            .groups
            .iter()
            .map(|g| BarSeries {
                name: g.name.clone(),
                values: keys
                    .iter()
                    .map(|k| mean_of(&g.final_policy, k).unwrap_or(f64::NAN))
                    .collect(),
                errors: keys
                    .iter()
                    .map(|k| g.final_policy.get(*k).and_then(|x| x.std).unwrap_or(0.0))
                    .collect(),
            })
            .collect();
        if let Some(p) = &s.pid {
            let f = |k: &str| {
                HOVER_FIELDS
                    .iter()
                    .find(|f| f.0 == k)
                    .map_or(f64::NAN, |f| f.2(p))
            };
            series.push(BarSeries {
                name: "nominal PID".into(),
                values: keys.iter().map(|k| f(k)).collect(),
                errors: Vec::new(),
            });
        }
        Panel::Bar(BarChart {
            title: title.into(),
            x_label: "axis".into(),
            y_label: "deviation (m)".into(),
            categories: vec!["x".into(), "y".into(), "z - target".into()],
            series,
        })
    };
    if s.evaluated {
        out.push((
            "fig11_deviation.svg".to_string(),
            "Analogue of the paper's fig. 11: deviation per axis of the final policies over the \
             steady window of the evaluation episodes (x, y from the start point, z from the \
             target height); bars are the mean across seeds, whiskers ± one sample standard \
             deviation across seeds; the nominal PID (one deterministic evaluation) for \
             reference. Top: mean |deviation|; bottom: largest |deviation|."
                .to_string(),
            Figure::new(
                "",
                1,
                vec![
                    axis_bars(
                        ["mean_abs_x", "mean_abs_y", "mean_abs_z"],
                        "Mean deviation per axis",
                    ),
                    axis_bars(
                        ["max_abs_x", "max_abs_y", "max_abs_z"],
                        "Largest deviation per axis",
                    ),
                ],
            ),
        ));
    }

    // Fig. 14 and 15: cost.
    let cats: Vec<String> = s.groups.iter().map(|g| g.name.clone()).collect();
    let bars = |name: &str, key: &str| BarSeries {
        name: name.into(),
        values: s
            .groups
            .iter()
            .map(|g| mean_of(&g.training, key).unwrap_or(f64::NAN))
            .collect(),
        errors: s
            .groups
            .iter()
            .map(|g| g.training.get(key).and_then(|x| x.std).unwrap_or(0.0))
            .collect(),
    };
    let timing_series = |value: fn(&TimingRow) -> f64| -> Vec<Series> {
        s.groups
            .iter()
            .enumerate()
            .map(|(i, g)| {
                let per: Vec<Vec<(u64, f64)>> = members(g)
                    .iter()
                    .filter_map(|r| r.run.as_ref())
                    .map(|r| r.timing.iter().map(|t| (t.steps, value(t))).collect())
                    .collect();
                let pts = curves::align_by_key(&per, curves::half(per.len()));
                aligned_series(&g.name, plot::color(i), &pts)
            })
            .filter(|x| !x.points.is_empty())
            .collect()
    };
    let mut p14 = vec![Panel::Bar(BarChart {
        title: "Wall time per 10,000 steps".into(),
        x_label: "group".into(),
        y_label: "wall time (s)".into(),
        categories: cats.clone(),
        series: vec![bars("mean over the run", "time_per_10k_s")],
    })];
    let t14 = timing_series(|t| t.wall_seconds_per_10k);
    if !t14.is_empty() {
        p14.push(Panel::Line(LineChart {
            title: "Wall time of each 10,000 steps".into(),
            x_label: "environment steps".into(),
            y_label: "wall time (s)".into(),
            series: t14,
            ..LineChart::default()
        }));
    }
    out.push((
        "fig14_time_per_10k.svg".to_string(),
        "Analogue of the paper's fig. 14: training wall time per 10,000 environment steps. \
         Bars: the mean across seeds of each run's mean, whiskers ± one sample standard \
         deviation. Line (runs of at least 10,000 steps): each `timing.csv` window, aligned by \
         its global step, mean across seeds ± one standard deviation."
            .to_string(),
        Figure::new("", 1, p14),
    ));
    let mut p15 = vec![
        Panel::Bar(BarChart {
            title: "Time of one optimisation step".into(),
            x_label: "group".into(),
            y_label: "time (us)".into(),
            categories: cats.clone(),
            series: vec![bars("mean", "update_mean_us"), bars("p99", "update_p99_us")],
        }),
        Panel::Bar(BarChart {
            title: "Time of one decision".into(),
            x_label: "group".into(),
            y_label: "time (us)".into(),
            categories: cats,
            series: vec![bars("mean", "decision_mean_us")],
        }),
    ];
    let t15 = timing_series(|t| t.update_mean_us);
    if !t15.is_empty() {
        let mut c = LineChart {
            title: "Mean optimisation step in each 10,000 steps".into(),
            x_label: "environment steps".into(),
            y_label: "time (us)".into(),
            series: t15,
            ..LineChart::default()
        };
        c.ref_lines.push(RefLine::y(1000.0, "1 ms"));
        p15.push(Panel::Line(c));
    }
    out.push((
        "fig15_update_time.svg".to_string(),
        "Analogue of the paper's fig. 15: the time of one optimisation step (one gradient \
         update of critic and actor; mean and p99) and of one decision (acting on one \
         observation, what a loaded model does per control step), mean across seeds ± one \
         sample standard deviation; the line, when runs have `timing.csv` rows, is the mean \
         update time of each 10,000-step window aligned by global step."
            .to_string(),
        Figure::new("", 1, p15),
    ));
    // In the paper's order (the names sort by figure number).
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out.into_iter()
        .map(|(f, c, fig)| (f, c, fig.to_svg()))
        .collect()
}

/// Write `summary.json`, `summary.md` and `figures/` into `dir`; returns the files.
pub(crate) fn write(dir: &Path, s: &ExperimentSummary, runs: &[LoadedRun]) -> Result<Vec<PathBuf>> {
    let figs = figures(s, runs);
    let mut files = Vec::new();
    let fig_dir = dir.join("figures");
    for (name, _, svg) in &figs {
        let p = fig_dir.join(name);
        fsio::write_atomic_str(&p, svg)?;
        files.push(p);
    }
    let p = dir.join("summary.json");
    fsio::write_json(&p, s)?;
    files.push(p);
    let captions: Vec<(String, String)> = figs.into_iter().map(|(f, c, _)| (f, c)).collect();
    let p = dir.join("summary.md");
    fsio::write_atomic_str(&p, &markdown(s, &captions))?;
    files.push(p);
    Ok(files)
}
