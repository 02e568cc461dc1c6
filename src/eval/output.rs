//! What `wac eval` shows and writes: the side-by-side terminal table, `report.md`,
//! `report.json`, the SVG figures (analogues of the paper's figures 9-12) and the MCAP log.
//!
//! Files are written atomically (a temporary file, then a rename), so a report directory never
//! holds half a file. The MCAP log `eval.mcap` holds every model's first `mcap_episodes`
//! episodes, laid end to end in time (episode i starts at i (T + 1 s), T the episode length),
//! so that in Foxglove the models fly side by side:
//!
//! * `/tf`: `foxglove.FrameTransform` from `world` (on the floor under the start point, z up) to
//!   one frame per model (named like the model);
//! * `/<model>/pose`: `foxglove.PoseInFrame` in `world`;
//! * `/<model>/state`: `wac.VehicleState` (position, velocity, attitude, volts, reward, ...),
//!   for the Plot panel;
//! * `/episodes`: a `wac.EpisodeEvent` at the start and the end of every episode.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::json;

use super::{EvalReport, ModelReport, Trajectory};
use crate::config::Scenario;
use crate::error::{Error, Result};
use crate::mcap_log::{
    self, Attitude, FrameTransform, JsonSchema, LogSummary, McapLog, Pose, PoseInFrame, Quaternion,
    Time, VehicleState,
};
use crate::plot::{self, BarChart, BarSeries, Figure, LineChart, Panel, RefLine, RefPoint, Series};

use crate::fsio::write_atomic;

fn f3(v: f64) -> String {
    plot::fmt_value(v)
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{:.1}%", 100.0 * v)
    } else {
        "-".into()
    }
}

fn recovery_cell(m: &ModelReport) -> String {
    let r = &m.recovery;
    let n = m.episodes.len();
    let mut parts = Vec::new();
    if r.crashed > 0 {
        parts.push(format!("{} crashed", r.crashed));
    }
    if r.recovered > 0 {
        parts.push(format!(
            "{}/{n} in {} s (max {})",
            r.recovered,
            f3(r.mean_s),
            f3(r.max_s)
        ));
    }
    if r.not_recovered > 0 {
        parts.push(format!("{} not recovered", r.not_recovered));
    }
    parts.join(", ")
}

/// The rows of the side-by-side table: a label, then one cell per model.
pub fn table_rows(report: &EvalReport) -> Vec<(String, Vec<String>)> {
    let ms = &report.models;
    let cells = |f: &dyn Fn(&ModelReport) -> String| ms.iter().map(f).collect::<Vec<_>>();
    let dev3 = |d: &super::metrics::Deviation| {
        format!("{} / {} / {}", f3(d.mean_abs), f3(d.rms), f3(d.max_abs))
    };
    let w = &report.hover_rule;
    let window = format!("steps {}-{}", w.settle_steps + 1, report.options.steps);
    let mut rows = vec![
        (
            "crashes".to_string(),
            cells(&|m| format!("{}/{}", m.metrics.crashes, m.metrics.episodes)),
        ),
        (
            format!(
                "hover success (>= {} in band)",
                pct(report.hover_rule.success_fraction)
            ),
            cells(&|m| {
                format!(
                    "{} ({}/{} eps)",
                    if m.metrics.hover_success { "yes" } else { "no" },
                    m.metrics.successful_episodes,
                    m.metrics.episodes
                )
            }),
        ),
        (
            "return, mean +- std".to_string(),
            cells(&|m| {
                format!(
                    "{:.0} +- {:.0}",
                    m.metrics.mean_return, m.metrics.std_return
                )
            }),
        ),
        (
            "episode length (steps)".to_string(),
            cells(&|m| format!("{:.0}", m.metrics.mean_length)),
        ),
        (
            format!("time in +-{} m band ({window})", report.hover_rule.band),
            cells(&|m| pct(m.metrics.time_in_band)),
        ),
        (
            format!(
                "horizontal hold, within {} m ({window})",
                super::metrics::HOLD_RADIUS
            ),
            cells(&|m| pct(m.metrics.horizontal_hold)),
        ),
        (
            "|x| mean / rms / max (m)".to_string(),
            cells(&|m| dev3(&m.metrics.steady.deviation.x)),
        ),
        (
            "|y| mean / rms / max (m)".to_string(),
            cells(&|m| dev3(&m.metrics.steady.deviation.y)),
        ),
        (
            "|z - target| mean / rms / max (m)".to_string(),
            cells(&|m| dev3(&m.metrics.steady.deviation.z)),
        ),
        (
            "max |x| / |y| / |z - target|, all steps (m)".to_string(),
            cells(&|m| {
                let d = &m.metrics.full.deviation;
                format!(
                    "{} / {} / {}",
                    f3(d.x.max_abs),
                    f3(d.y.max_abs),
                    f3(d.z.max_abs)
                )
            }),
        ),
        (
            "horizontal distance, mean (m)".to_string(),
            cells(&|m| f3(m.metrics.steady.mean_horizontal_distance)),
        ),
        (
            "final drift, mean / max (m)".to_string(),
            cells(&|m| {
                format!(
                    "{} / {}",
                    f3(m.metrics.final_drift_mean),
                    f3(m.metrics.final_drift_max)
                )
            }),
        ),
    ];
    for (axis, pick) in [("v_x", 0usize), ("v_y", 1), ("v_z", 2)] {
        rows.push((
            format!("{axis} mean +- std (m/s)"),
            cells(&|m| {
                let v = &m.metrics.steady.velocity;
                let s = [v.x, v.y, v.z][pick];
                format!("{} +- {}", f3(s.mean), f3(s.std))
            }),
        ));
    }
    rows.extend([
        (
            "pitch max / std (deg)".to_string(),
            cells(&|m| {
                let a = m.metrics.steady.pitch;
                format!("{} / {}", f3(a.max_abs_deg), f3(a.std_deg))
            }),
        ),
        (
            "roll max / std (deg)".to_string(),
            cells(&|m| {
                let a = m.metrics.steady.roll;
                format!("{} / {}", f3(a.max_abs_deg), f3(a.std_deg))
            }),
        ),
        (
            format!("effort |U - U_hover| ({})", report.command_unit),
            cells(&|m| f3(m.metrics.steady.effort.mean_abs_hover_offset)),
        ),
        (
            if report.command_unit == "V" {
                "electrical power (W)".to_string()
            } else {
                "induced power (W)".to_string()
            },
            cells(&|m| f3(m.metrics.steady.effort.mean_power)),
        ),
        (
            format!("|dU| per step ({})", report.command_unit),
            cells(&|m| f3(m.metrics.steady.effort.mean_abs_change)),
        ),
    ]);
    let from = report.models.first().map_or(0.0, |m| m.recovery.from_s);
    let what = if from > 0.0 {
        format!("recovery, timed from {} s", f3(from))
    } else {
        "settling after the kick".to_string()
    };
    rows.push((what, cells(&|m| recovery_cell(m))));
    rows
}

fn heading(report: &EvalReport) -> String {
    let o = &report.options;
    format!(
        "scenario {}, {} episodes x {} steps ({} s), seed {}; statistics over steps {}-{} unless marked",
        report.scenario,
        o.episodes,
        o.steps,
        f3(o.steps as f64 * report.dt),
        o.seed,
        report.hover_rule.settle_steps + 1,
        o.steps
    )
}

/// The side-by-side table for the terminal: one column per model.
pub fn table(report: &EvalReport) -> String {
    let rows = table_rows(report);
    let names: Vec<&str> = report.models.iter().map(|m| m.name.as_str()).collect();
    let w0 = rows.iter().map(|r| r.0.chars().count()).max().unwrap_or(6);
    let widths: Vec<usize> = names
        .iter()
        .enumerate()
        .map(|(j, n)| {
            rows.iter()
                .map(|r| r.1.get(j).map_or(0, |c| c.chars().count()))
                .max()
                .unwrap_or(0)
                .max(n.chars().count())
        })
        .collect();
    let mut out = String::new();
    let _ = writeln!(out, "wac eval: {}", heading(report));
    let _ = writeln!(out, "{}", report.scenario_description);
    let _ = write!(out, "{:<w0$}", "");
    for (n, w) in names.iter().zip(&widths) {
        let _ = write!(out, "  {n:>w$}");
    }
    out.push('\n');
    let _ = write!(out, "{}", "-".repeat(w0));
    for w in &widths {
        let _ = write!(out, "  {}", "-".repeat(*w));
    }
    out.push('\n');
    for (label, cells) in &rows {
        let _ = write!(out, "{label:<w0$}");
        for (c, w) in cells.iter().zip(&widths) {
            let _ = write!(out, "  {c:>w$}");
        }
        out.push('\n');
    }
    out
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|")
}

/// The report as Markdown: what was flown, the table, the definitions, per-episode results
/// and the figures.
pub fn markdown(report: &EvalReport, figures: &[String]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# Hover evaluation: {}\n", report.scenario);
    let _ = writeln!(out, "{}.\n", heading(report));
    let _ = writeln!(out, "Scenario: {}.\n", report.scenario_description);
    let rows = table_rows(report);
    out.push_str("| metric |");
    for m in &report.models {
        let _ = write!(out, " {} |", md_cell(&m.name));
    }
    out.push_str("\n| --- |");
    for _ in &report.models {
        out.push_str(" ---: |");
    }
    out.push('\n');
    for (label, cells) in &rows {
        let _ = write!(out, "| {} |", md_cell(label));
        for c in cells {
            let _ = write!(out, " {} |", md_cell(c));
        }
        out.push('\n');
    }
    let r = &report.hover_rule;
    let rec = &report.recovery_rule;
    let _ = writeln!(
        out,
        "\nDefinitions. Every episode starts from the same seeded kick for every model. x and y \
         are measured from the start point, z as height minus the target height ({} m); \
         statistics pool every step of every episode; std is the population deviation. \
         Time in band: fraction of steps {}-{} with |z - target| < {} m (steps a crash cut off \
         count as outside). Hover success: no crash and at least {} of those steps in the band. \
         Effort: |U - U_hover| against the nominal hover command {} {}, and |dU| between \
         consecutive steps. Recovery: time from the end of the disturbance (its start if it \
         persists; the episode start if it is there from the start, which times the settling \
         after the kick) until the vehicle is, for the rest of the episode, inside the band, \
         slower than {} m/s and turning slower than {} rad/s.\n",
        report.target_height,
        r.settle_steps + 1,
        report.options.steps,
        r.band,
        pct(r.success_fraction),
        f3(report.hover_voltage),
        report.command_unit,
        rec.speed,
        rec.rate
    );
    for m in &report.models {
        let _ = writeln!(out, "## {}\n", m.name);
        out.push_str(
            "| episode | seed | return | steps | crashed | in band | final drift (m) | recovery |\n\
             | ---: | ---: | ---: | ---: | --- | ---: | ---: | --- |\n",
        );
        for e in &m.episodes {
            let rec = match e.recovery {
                super::Recovery::Crashed => "crashed".to_string(),
                super::Recovery::NotRecovered => "not recovered".to_string(),
                super::Recovery::Recovered { seconds } => format!("{} s", f3(seconds)),
            };
            let _ = writeln!(
                out,
                "| {} | {} | {:.0} | {} | {} | {} | {} | {} |",
                e.episode,
                e.seed,
                e.total_reward,
                e.steps,
                if e.crashed { "yes" } else { "no" },
                pct(e.time_in_band),
                f3(e.final_drift),
                rec
            );
        }
        out.push('\n');
    }
    if !figures.is_empty() {
        let _ = writeln!(out, "## Figures (episode {})\n", report.figure_episode);
        for f in figures {
            let _ = writeln!(out, "![{f}](figures/{f})\n");
        }
    }
    out
}

/// The trajectory of each model that the figures draw.
fn figure_trajectories(report: &EvalReport) -> Vec<(&str, &Trajectory)> {
    report
        .models
        .iter()
        .filter_map(|m| {
            m.trajectories
                .get(report.figure_episode)
                .map(|t| (m.name.as_str(), t))
        })
        .collect()
}

fn series_of(
    trajs: &[(&str, &Trajectory)],
    f: impl Fn(&super::Sample) -> (f64, f64),
) -> Vec<Series> {
    trajs
        .iter()
        .map(|(name, t)| Series::new(*name, t.samples.iter().map(&f).collect()))
        .collect()
}

fn onset_lines(report: &EvalReport) -> Vec<RefLine> {
    let Some(r) = report.models.first().map(|m| m.recovery) else {
        return Vec::new();
    };
    let name = report.scenario.name();
    let mut lines = Vec::new();
    if r.onset_s > 0.0 {
        lines.push(RefLine::x(r.onset_s, name));
    }
    if r.from_s > r.onset_s + 0.5 * report.dt {
        lines.push(RefLine::x(r.from_s, format!("{name} ends")));
    }
    lines
}

/// The two panels of a hover report's `trajectory.svg`, shared by `wac eval` and the flight
/// report ([`crate::fly::flight_report`]): the top view (x, y; equal aspect; a reference point
/// at the origin) and the side view (x, height; the target height and the band).
pub struct TrajectoryViews<'a> {
    /// Title of the top view.
    pub top_title: &'a str,
    /// Label of the top view's point at (0, 0): what the offsets are measured from.
    pub origin: &'a str,
    /// Target height, m.
    pub target: f64,
    /// Half-width of the height band, m.
    pub band: f64,
    /// Mark the first trajectory's start (x 0, its first height) in the side view.
    pub mark_start: bool,
}

impl TrajectoryViews<'_> {
    /// The top and the side view of `trajs`, one series per (name, trajectory).
    pub fn panels(&self, trajs: &[(&str, &Trajectory)]) -> [Panel; 2] {
        let top = LineChart {
            title: self.top_title.into(),
            x_label: "x (m)".into(),
            y_label: "y (m)".into(),
            series: series_of(trajs, |s| (s.pos[0], s.pos[1])),
            ref_points: vec![RefPoint {
                x: 0.0,
                y: 0.0,
                label: self.origin.into(),
            }],
            equal_aspect: true,
            ..LineChart::default()
        };
        let start = trajs
            .first()
            .filter(|_| self.mark_start)
            .map(|(_, t)| RefPoint {
                x: 0.0,
                y: t.samples.first().map_or(self.target, |s| s.height),
                label: "start".into(),
            });
        let side = LineChart {
            title: "Side view".into(),
            x_label: "x (m)".into(),
            y_label: "height (m)".into(),
            series: series_of(trajs, |s| (s.pos[0], s.height)),
            ref_lines: vec![
                RefLine::y(self.target, "target"),
                RefLine::y(self.target + self.band, "band"),
                RefLine::y(self.target - self.band, "band"),
            ],
            ref_points: start.into_iter().collect(),
            ..LineChart::default()
        };
        [Panel::Line(top), Panel::Line(side)]
    }
}

/// Every figure of the report: (file name, SVG text).
pub fn figures(report: &EvalReport) -> Vec<(String, String)> {
    let trajs = figure_trajectories(report);
    if trajs.is_empty() {
        return Vec::new();
    }
    let ep = report.figure_episode;
    let target = report.target_height;
    let band = report.hover_rule.band;
    let onset = onset_lines(report);
    let time_chart = |title: &str, y_label: &str, series: Vec<Series>, refs: Vec<RefLine>| {
        let mut ref_lines = refs;
        ref_lines.extend(onset.iter().cloned());
        Panel::Line(LineChart {
            title: title.into(),
            x_label: "time (s)".into(),
            y_label: y_label.into(),
            series,
            ref_lines,
            ..LineChart::default()
        })
    };
    let mut out = Vec::new();

    let views = TrajectoryViews {
        top_title: "Top view",
        origin: "start",
        target,
        band,
        mark_start: true,
    };
    out.push((
        "trajectory.svg".to_string(),
        Figure::new(
            format!("Hover trajectory, episode {ep}"),
            2,
            views.panels(&trajs).into(),
        ),
    ));

    let band_lines = || vec![RefLine::y(band, "band"), RefLine::y(-band, "band")];
    out.push((
        "displacement.svg".to_string(),
        Figure::new(
            format!("Displacement per axis, episode {ep}"),
            1,
            vec![
                time_chart("x", "x (m)", series_of(&trajs, |s| (s.t, s.pos[0])), vec![]),
                time_chart("y", "y (m)", series_of(&trajs, |s| (s.t, s.pos[1])), vec![]),
                time_chart(
                    "z - target",
                    "height - target (m)",
                    series_of(&trajs, |s| (s.t, s.height - target)),
                    band_lines(),
                ),
            ],
        ),
    ));
    out.push((
        "velocity.svg".to_string(),
        Figure::new(
            format!("Velocity per axis (world), episode {ep}"),
            1,
            (0..3)
                .map(|k| {
                    let axis = ["x", "y", "z"][k];
                    time_chart(
                        &format!("v_{axis}"),
                        &format!("v_{axis} (m/s)"),
                        series_of(&trajs, |s| (s.t, s.vel[k])),
                        vec![],
                    )
                })
                .collect(),
        ),
    ));
    out.push((
        "attitude.svg".to_string(),
        Figure::new(
            format!("Pitch and roll, episode {ep}"),
            1,
            vec![
                time_chart(
                    "pitch",
                    "pitch (deg)",
                    series_of(&trajs, |s| (s.t, s.pitch.to_degrees())),
                    vec![],
                ),
                time_chart(
                    "roll",
                    "roll (deg)",
                    series_of(&trajs, |s| (s.t, s.roll.to_degrees())),
                    vec![],
                ),
            ],
        ),
    ));
    let w = format!(
        "steps {}-{}, all episodes",
        report.hover_rule.settle_steps + 1,
        report.options.steps
    );
    let bars = |title: String, pick: fn(&super::metrics::Deviation) -> f64| {
        Panel::Bar(BarChart {
            title,
            x_label: "axis".into(),
            y_label: "deviation (m)".into(),
            categories: vec!["x".into(), "y".into(), "z - target".into()],
            series: report
                .models
                .iter()
                .map(|m| {
                    let d = &m.metrics.steady.deviation;
                    BarSeries {
                        name: m.name.clone(),
                        values: vec![pick(&d.x), pick(&d.y), pick(&d.z)],
                        errors: Vec::new(),
                    }
                })
                .collect(),
        })
    };
    out.push((
        "deviation.svg".to_string(),
        Figure::new(
            "Deviation per axis".to_string(),
            2,
            vec![
                bars(format!("Mean |deviation|, {w}"), |d| d.mean_abs),
                bars(format!("RMS deviation, {w}"), |d| d.rms),
            ],
        ),
    ));
    if matches!(report.scenario, Scenario::Gust | Scenario::Impulse) {
        let (_, t) = trajs[0];
        let series = (0..3)
            .map(|k| {
                Series::new(
                    format!("F_{}", ["x", "y", "z"][k]),
                    t.samples.iter().map(|s| (s.t, s.force[k])).collect(),
                )
            })
            .collect();
        out.push((
            "disturbance.svg".to_string(),
            Figure::new(
                format!("External force ({}), episode {ep}", report.scenario),
                1,
                vec![time_chart("force (world)", "force (N)", series, vec![])],
            ),
        ));
    }
    out.into_iter().map(|(n, f)| (n, f.to_svg())).collect()
}

/// `x` rounded to 1e-6 (a micrometre, a microradian): shorter JSON, nothing lost that a
/// plot could show.
fn r6(x: f64) -> f64 {
    if x.is_finite() {
        (x * 1e6).round() / 1e6
    } else {
        x
    }
}

fn r6v(v: [f64; 3]) -> mcap_log::Vector3 {
    v.map(r6).into()
}

/// A marker at the start and the end of each logged episode.
#[derive(Serialize)]
struct EpisodeEvent<'a> {
    timestamp: Time,
    model: &'a str,
    episode: usize,
    seed: u64,
    event: &'a str,
    crashed: bool,
    total_reward: f64,
}

fn episode_event_schema() -> JsonSchema {
    JsonSchema::new(
        "wac.EpisodeEvent",
        json!({
            "title": "wac.EpisodeEvent",
            "description": "The start or the end of an evaluation episode",
            "type": "object",
            "properties": {
                "timestamp": { "type": "object", "properties": {
                    "sec": { "type": "integer" }, "nsec": { "type": "integer" } } },
                "model": { "type": "string" },
                "episode": { "type": "integer" },
                "seed": { "type": "integer" },
                "event": { "type": "string", "enum": ["start", "end"] },
                "crashed": { "type": "boolean" },
                "total_reward": { "type": "number" }
            }
        }),
    )
}

/// Write the MCAP log of a report to `path`: each model's first `report.mcap_episodes`
/// episodes (see the module documentation for the channels).
pub fn write_mcap(path: &Path, report: &EvalReport) -> Result<LogSummary> {
    let mut log = McapLog::create(path)?;
    let tf = log.add_channel("/tf", &mcap_log::frame_transform_schema())?;
    let events = log.add_channel("/episodes", &episode_event_schema())?;
    let episode_ns = ((report.options.steps as f64 * report.dt + 1.0) * 1e9).round() as u64;
    let mut frames: Vec<String> = Vec::new();
    for m in &report.models {
        let mut frame = plot::slug(&m.name);
        let mut k = 2;
        while frames.contains(&frame) {
            frame = format!("{}-{k}", plot::slug(&m.name));
            k += 1;
        }
        frames.push(frame.clone());
        let pose = log.add_channel(&format!("/{frame}/pose"), &mcap_log::pose_in_frame_schema())?;
        let state = log.add_channel(
            &format!("/{frame}/state"),
            &mcap_log::vehicle_state_schema(),
        )?;
        for t in m.trajectories.iter().take(report.mcap_episodes) {
            let t0 = t.episode as u64 * episode_ns;
            let at = |s: &super::Sample| t0 + (s.t * 1e9).round() as u64;
            let mut last_ns = t0;
            for (k, s) in t.samples.iter().enumerate() {
                let ns = at(s);
                last_ns = ns;
                let stamp = Time::from_nanos(ns);
                if k == 0 {
                    log.write_json(
                        events,
                        ns,
                        &EpisodeEvent {
                            timestamp: stamp,
                            model: &m.name,
                            episode: t.episode,
                            seed: t.seed,
                            event: "start",
                            crashed: false,
                            total_reward: 0.0,
                        },
                    )?;
                }
                let q = Quaternion::from_euler(s.roll, s.pitch, s.yaw);
                let q = Quaternion {
                    x: r6(q.x),
                    y: r6(q.y),
                    z: r6(q.z),
                    w: r6(q.w),
                };
                let translation = r6v([s.pos[0], s.pos[1], s.height]);
                log.write_json(
                    tf,
                    ns,
                    &FrameTransform {
                        timestamp: stamp,
                        parent_frame_id: "world".into(),
                        child_frame_id: frame.clone(),
                        translation,
                        rotation: q,
                    },
                )?;
                log.write_json(
                    pose,
                    ns,
                    &PoseInFrame {
                        timestamp: stamp,
                        frame_id: "world".into(),
                        pose: Pose {
                            position: translation,
                            orientation: q,
                        },
                    },
                )?;
                log.write_json(
                    state,
                    ns,
                    &VehicleState {
                        timestamp: stamp,
                        episode: t.episode,
                        step: k,
                        position: r6v(s.pos),
                        height: r6(s.height),
                        height_error: r6(s.height - t.target_height),
                        velocity: r6v(s.vel),
                        rates: r6v(s.rates),
                        attitude: Attitude {
                            roll: r6(s.roll.to_degrees()),
                            pitch: r6(s.pitch.to_degrees()),
                            yaw: r6(s.yaw.to_degrees()),
                        },
                        volts: s.volts.map(r6),
                        force: r6v(s.force),
                        power: r6(s.power),
                        reward: r6(s.reward),
                        terminated: s.terminated,
                    },
                )?;
            }
            log.write_json(
                events,
                last_ns,
                &EpisodeEvent {
                    timestamp: Time::from_nanos(last_ns),
                    model: &m.name,
                    episode: t.episode,
                    seed: t.seed,
                    event: "end",
                    crashed: t.crashed(),
                    total_reward: t.total_reward(),
                },
            )?;
        }
    }
    log.finish()
}

/// What [`write_report`] wrote.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WrittenReport {
    /// Every file written.
    pub files: Vec<PathBuf>,
    /// The MCAP log, if one was written.
    pub mcap: Option<LogSummary>,
}

/// Write `report.md`, `report.json`, `figures/*.svg` and `eval.mcap` into `dir` (created if
/// missing).
pub fn write_report(dir: &Path, report: &EvalReport) -> Result<WrittenReport> {
    crate::fsio::ensure_dir(dir)?;
    let fig_dir = dir.join("figures");
    crate::fsio::ensure_dir(&fig_dir)?;
    let mut written = WrittenReport::default();
    let figs = figures(report);
    let mut names = Vec::new();
    for (name, svg) in &figs {
        let p = fig_dir.join(name);
        write_atomic(&p, svg.as_bytes())?;
        written.files.push(p);
        names.push(name.clone());
    }
    let json = serde_json::to_vec_pretty(report)
        .map_err(|e| Error::Other(format!("cannot serialise the report: {e}")))?;
    let p = dir.join("report.json");
    write_atomic(&p, &json)?;
    written.files.push(p);
    if report.mcap_episodes > 0 {
        let p = dir.join("eval.mcap");
        written.mcap = Some(write_mcap(&p, report)?);
        written.files.push(p);
    }
    let p = dir.join("report.md");
    write_atomic(&p, markdown(report, &names).as_bytes())?;
    written.files.push(p);
    Ok(written)
}
