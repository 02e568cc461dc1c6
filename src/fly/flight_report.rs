//! The hover report of a flight: the paper's 20 s hover at 2 m, judged with the evaluation's
//! own metrics ([`crate::eval::metrics`]) and drawn as the paper's figures 17-19 (trajectory,
//! height, velocities, pitch and roll).
//!
//! A report is built from timed samples of the vehicle and the flight's events:
//!
//! * by `wac sitl`, at the end of a run, from its own ground truth;
//! * by `wac report FLIGHT.mcap`, from a log: the ground truth of a `wac sitl` log
//!   (`/sitl/truth`), or the poses of a `wac fly` log (`/fly/pose`, what the estimator said).
//!
//! The window starts at the first ENGAGE (the first step the simulated flight controller
//! applied an ENGAGED MOTORS, or the ENGAGE transition of `wac fly`), or at the start if
//! there was none, and lasts `sitl.report_duration_s` (20 s) or until the flight ends. Within
//! it the samples become a [`Trajectory`] whose positions are offsets from the hover target
//! (x forward/north, y left, z up) and whose heights are above the ground (sitl) or the
//! estimator's origin (fly). A flight that crashed is cut at the crash and the rest of the
//! window counts as outside the band, as in evaluation. The time in the band and hover success
//! leave out the first `eval.settle_steps` (at most half of the flight), as in evaluation;
//! deviations, velocities and angles are reported over the whole window.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde_json::Value;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::eval::metrics::{
    HoverCriterion, HoverMetrics, Recovery, RecoveryCriterion, hover_metrics, recovery,
};
use crate::eval::output::TrajectoryViews;
use crate::eval::{Sample, Trajectory};
use crate::fsio::{write_atomic_str, write_json};
use crate::plot::{self, Figure, LineChart, Panel, RefLine, Series};

/// Something that happened during the flight.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FlightEvent {
    /// Time from the start of the report window, s (negative: before it).
    pub t: f64,
    /// What happened.
    pub what: String,
    /// A failsafe, kill, landing or crash (listed apart in the report).
    pub alarm: bool,
}

/// A timed flight: samples on the flight's own clock and its events.
#[derive(Clone, Debug, Default)]
pub struct FlightRecord {
    /// Where the data comes from (for the report's title).
    pub source: String,
    /// Samples in time order; `Sample::t` is the flight's clock, s.
    pub samples: Vec<Sample>,
    /// Events on the same clock, s.
    pub events: Vec<(f64, String, bool)>,
    /// When the first ENGAGE took effect, s on the flight's clock.
    pub engaged_at: Option<f64>,
    /// The hover target's height, m.
    pub target_height: f64,
    /// Sample period, s.
    pub dt: f64,
    /// The log ended before its end (a partial file).
    pub truncated: bool,
    /// Messages that could not be read (damaged bytes) and were skipped.
    pub damaged: usize,
    /// The end of an outside push (a gust), s on the flight's clock: recovery is timed from
    /// it.
    pub recovery_from: Option<f64>,
}

/// The hover report of one flight.
#[derive(Clone, Debug, Serialize)]
pub struct FlightReport {
    /// Where the data comes from.
    pub source: String,
    /// The window starts at the first ENGAGE (else at the start of the flight).
    pub from_engage: bool,
    /// Start of the window on the flight's clock, s.
    pub window_start_s: f64,
    /// Length of the window flown, s.
    pub duration_s: f64,
    /// The window that was asked for, s.
    pub planned_s: f64,
    /// The hover target's height, m.
    pub target_height: f64,
    /// Sample period, s.
    pub dt: f64,
    /// The hover-success rule applied.
    pub rule: HoverCriterion,
    /// The metrics over the window (one "episode").
    pub metrics: HoverMetrics,
    /// Every event, times from the window start.
    pub events: Vec<FlightEvent>,
    /// The log was cut short (a partial file).
    pub truncated: bool,
    /// Messages of the log that could not be read and were skipped.
    pub damaged: usize,
    /// Recovery from a gust that ended within the window (the evaluation's rule).
    pub recovery: Option<Recovery>,
    /// The samples of the window (figures; not in `report.json`).
    #[serde(skip)]
    pub trajectory: Trajectory,
}

impl FlightReport {
    /// The report of `flight` over a window of `window_s` seconds (from the first ENGAGE).
    pub fn new(flight: &FlightRecord, window_s: f64, config: &Config) -> FlightReport {
        let dt = if flight.dt > 0.0 {
            flight.dt
        } else {
            config.airframe.control_dt
        };
        let first_t = flight.samples.first().map_or(0.0, |s| s.t);
        let start = flight.engaged_at.unwrap_or(first_t);
        let end = start + window_s + 0.5 * dt;
        let mut samples: Vec<Sample> = Vec::new();
        for s in flight
            .samples
            .iter()
            .filter(|s| s.t >= start - 0.5 * dt && s.t <= end)
        {
            let mut s = *s;
            s.t -= start;
            let crash = s.terminated;
            samples.push(s);
            if crash {
                break;
            }
        }
        let crashed = samples.last().is_some_and(|s| s.terminated);
        let flown = samples.len().saturating_sub(1);
        let window_steps = (window_s / dt).round() as usize;
        let planned = if crashed {
            flown.max(window_steps)
        } else {
            flown
        };
        let mut rule = HoverCriterion::new(config);
        rule.settle_steps = rule.settle_steps.min(planned / 2);
        let trajectory = Trajectory {
            episode: 0,
            seed: 0,
            dt,
            planned_steps: planned,
            target_height: flight.target_height,
            samples,
            fault: None,
        };
        let mut metrics = hover_metrics(
            std::slice::from_ref(&trajectory),
            &rule,
            config.airframe.hover_voltage(),
        );
        // Without an ENGAGE the flight controller flew, not the policy: no hover success.
        metrics.hover_success &= flight.engaged_at.is_some();
        let recovery = flight
            .recovery_from
            .map(|t| ((t - start) / dt).round())
            .filter(|k| *k >= 0.0 && (*k as usize) < trajectory.samples.len())
            .map(|k| recovery(&trajectory, k as usize, &RecoveryCriterion::new(config)));
        let events = flight
            .events
            .iter()
            .map(|(t, what, alarm)| FlightEvent {
                t: t - start,
                what: what.clone(),
                alarm: *alarm,
            })
            .collect();
        FlightReport {
            source: flight.source.clone(),
            from_engage: flight.engaged_at.is_some(),
            window_start_s: start,
            duration_s: trajectory.samples.last().map_or(0.0, |s| s.t.max(0.0)),
            planned_s: window_s,
            target_height: flight.target_height,
            dt,
            rule,
            metrics,
            events,
            truncated: flight.truncated,
            damaged: flight.damaged,
            recovery,
            trajectory,
        }
    }

    /// Events that are failsafes, kills, landings or crashes, within the window.
    pub fn alarms(&self) -> Vec<&FlightEvent> {
        self.events
            .iter()
            .filter(|e| e.alarm && e.t >= 0.0 && e.t <= self.duration_s + self.dt)
            .collect()
    }

    /// Hover success (which needs an ENGAGE), and no alarm within the window.
    pub fn clean_hover(&self) -> bool {
        self.from_engage && self.metrics.hover_success && self.alarms().is_empty()
    }

    /// What the reader must know before trusting the numbers, one line each: no ENGAGE, a
    /// log that is truncated or damaged, a flight shorter than the report window.
    pub fn warnings(&self) -> Vec<String> {
        let f = plot::fmt_value;
        let mut w = Vec::new();
        if !self.from_engage {
            w.push(
                "the policy never flew (no ENGAGE took effect): the numbers are the flight controller's, and there is no hover success"
                    .to_string(),
            );
        }
        if self.truncated {
            w.push(
                "the log is truncated (no MCAP footer, or unreadable from some point on): the report covers only what was read"
                    .to_string(),
            );
        }
        if self.damaged > 0 {
            w.push(format!(
                "{} message(s) of the log are damaged and were skipped",
                self.damaged
            ));
        }
        let crashed = self.metrics.crashes > 0;
        if !crashed && self.duration_s + 0.5 * self.dt < self.planned_s {
            w.push(format!(
                "the flight covers {} s of the {} s report window",
                f(self.duration_s),
                f(self.planned_s)
            ));
        }
        w
    }

    fn rows(&self) -> Vec<(String, String)> {
        let m = &self.metrics;
        // Deviations, velocities and angles over the whole window; the band rule leaves
        // out the settling time.
        let st = &m.full;
        let f = plot::fmt_value;
        let dev = |d: &crate::eval::metrics::Deviation| {
            format!("{} / {} / {}", f(d.mean_abs), f(d.rms), f(d.max_abs))
        };
        let alarms = self.alarms();
        let mut rows = vec![
            (
                "window".to_string(),
                format!(
                    "{} s of {} s from {} ({} samples)",
                    f(self.duration_s),
                    f(self.planned_s),
                    if self.from_engage {
                        format!("ENGAGE at {} s", f(self.window_start_s))
                    } else {
                        "the start (never engaged)".to_string()
                    },
                    self.trajectory.samples.len()
                ),
            ),
            (
                "failsafes, kills, landings".to_string(),
                if alarms.is_empty() {
                    "none".to_string()
                } else {
                    alarms
                        .iter()
                        .map(|e| format!("{} s {}", f(e.t), e.what))
                        .collect::<Vec<_>>()
                        .join("; ")
                },
            ),
            (
                "crashed".to_string(),
                if m.crashes > 0 { "yes" } else { "no" }.to_string(),
            ),
            (
                format!(
                    "time in +-{} m band (after {} s)",
                    self.rule.band,
                    f(self.rule.settle_steps as f64 * self.dt)
                ),
                format!(
                    "{:.1}% (hover success: {})",
                    100.0 * m.time_in_band,
                    if m.hover_success {
                        "yes"
                    } else if !self.from_engage {
                        "no, never engaged"
                    } else {
                        "no"
                    }
                ),
            ),
            (
                format!(
                    "horizontal hold, within {} m (after {} s)",
                    crate::eval::metrics::HOLD_RADIUS,
                    f(self.rule.settle_steps as f64 * self.dt)
                ),
                format!("{:.1}%", 100.0 * m.horizontal_hold),
            ),
            (
                "height - target mean / rms / max |.| (m)".to_string(),
                dev(&st.deviation.z),
            ),
            (
                "x offset mean / rms / max |.| (m)".to_string(),
                dev(&st.deviation.x),
            ),
            (
                "y offset mean / rms / max |.| (m)".to_string(),
                dev(&st.deviation.y),
            ),
            (
                "velocity x / y / z mean +- std (m/s)".to_string(),
                format!(
                    "{} +- {} / {} +- {} / {} +- {}",
                    f(st.velocity.x.mean),
                    f(st.velocity.x.std),
                    f(st.velocity.y.mean),
                    f(st.velocity.y.std),
                    f(st.velocity.z.mean),
                    f(st.velocity.z.std)
                ),
            ),
            (
                "pitch max |.| / std (deg)".to_string(),
                format!("{} / {}", f(st.pitch.max_abs_deg), f(st.pitch.std_deg)),
            ),
            (
                "roll max |.| / std (deg)".to_string(),
                format!("{} / {}", f(st.roll.max_abs_deg), f(st.roll.std_deg)),
            ),
            (
                "final horizontal offset (m)".to_string(),
                f(m.final_drift_mean),
            ),
        ];
        if let Some(r) = &self.recovery {
            let v = match r {
                Recovery::Crashed => "crashed".to_string(),
                Recovery::NotRecovered => "not recovered by the end".to_string(),
                Recovery::Recovered { seconds } => {
                    format!("recovered {} s after it ended", f(*seconds))
                }
            };
            rows.push(("gust".into(), v));
        }
        match (self.truncated, self.damaged) {
            (false, 0) => {}
            (true, 0) => rows.push(("log".into(), "truncated (a partial file)".into())),
            (false, n) => rows.push(("log".into(), format!("{n} damaged message(s) skipped"))),
            (true, n) => rows.push((
                "log".into(),
                format!("truncated (a partial file), {n} damaged message(s) skipped"),
            )),
        }
        rows
    }

    /// The report as terminal text.
    pub fn text(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "hover report ({}), target height {} m",
            self.source,
            plot::fmt_value(self.target_height)
        );
        let rows = self.rows();
        let w = rows.iter().map(|(k, _)| k.len()).max().unwrap_or(0);
        for (k, v) in rows {
            let _ = writeln!(out, "  {k:<w$}  {v}");
        }
        for warning in self.warnings() {
            let _ = writeln!(out, "  warning: {warning}");
        }
        out
    }

    /// The report as Markdown, linking `figures` (file names under `figures/`).
    pub fn markdown(&self, figures: &[String]) -> String {
        let mut out = String::new();
        let _ = writeln!(out, "# Hover report\n");
        let _ = writeln!(
            out,
            "Source: {}. Target height {} m; the hover-success rule: no crash and at least \
             {:.0}% of the steady window within +-{} m of the target height.\n",
            self.source,
            plot::fmt_value(self.target_height),
            100.0 * self.rule.success_fraction,
            self.rule.band
        );
        let _ = writeln!(out, "| | |\n|---|---|");
        for (k, v) in self.rows() {
            let _ = writeln!(out, "| {k} | {v} |");
        }
        if !self.events.is_empty() {
            let _ = writeln!(out, "\n## Events\n\n| t (s) | event |\n|---|---|");
            for e in &self.events {
                let _ = writeln!(out, "| {} | {} |", plot::fmt_value(e.t), e.what);
            }
        }
        if !figures.is_empty() {
            let _ = writeln!(out, "\n## Figures\n");
            for name in figures {
                let _ = writeln!(out, "![{name}](figures/{name})\n");
            }
        }
        out
    }

    /// The figures: (file name, SVG). `trajectory.svg` (top and side view), `height.svg`,
    /// `velocity.svg`, `attitude.svg` (pitch and roll), as the paper's figures 17-19.
    pub fn figures(&self) -> Vec<(String, String)> {
        let s = &self.trajectory.samples;
        if s.is_empty() {
            return Vec::new();
        }
        let target = self.target_height;
        let band = self.rule.band;
        let marks: Vec<RefLine> = self
            .events
            .iter()
            .filter(|e| e.alarm && e.t >= 0.0 && e.t <= self.duration_s + self.dt)
            .map(|e| RefLine::x(e.t, e.what.clone()))
            .collect();
        let series = |name: &str, f: &dyn Fn(&Sample) -> f64| {
            Series::new(name, s.iter().map(|x| (x.t, f(x))).collect())
        };
        let time_chart = |title: &str, y: &str, series: Vec<Series>, mut refs: Vec<RefLine>| {
            refs.extend(marks.iter().cloned());
            Panel::Line(LineChart {
                title: title.into(),
                x_label: "time (s)".into(),
                y_label: y.into(),
                series,
                ref_lines: refs,
                ..LineChart::default()
            })
        };
        let views = TrajectoryViews {
            top_title: "Top view (offset from the target)",
            origin: "target",
            target,
            band,
            mark_start: false,
        };
        let deg = |r: f64| r.to_degrees();
        vec![
            (
                "trajectory.svg".to_string(),
                Figure::new(
                    "Hover trajectory",
                    2,
                    views.panels(&[("vehicle", &self.trajectory)]).into(),
                ),
            ),
            (
                "height.svg".to_string(),
                Figure::new(
                    "Height",
                    1,
                    vec![time_chart(
                        "Height",
                        "height (m)",
                        vec![series("height", &|x| x.height)],
                        vec![
                            RefLine::y(target, "target"),
                            RefLine::y(target + band, "band"),
                            RefLine::y(target - band, "band"),
                        ],
                    )],
                ),
            ),
            (
                "velocity.svg".to_string(),
                Figure::new(
                    "Velocity (x forward, y left, z up)",
                    1,
                    vec![time_chart(
                        "Velocity",
                        "velocity (m/s)",
                        vec![
                            series("v_x", &|x| x.vel[0]),
                            series("v_y", &|x| x.vel[1]),
                            series("v_z", &|x| x.vel[2]),
                        ],
                        vec![],
                    )],
                ),
            ),
            (
                "attitude.svg".to_string(),
                Figure::new(
                    "Pitch and roll",
                    1,
                    vec![time_chart(
                        "Attitude",
                        "angle (deg)",
                        vec![
                            series("pitch", &|x| deg(x.pitch)),
                            series("roll", &|x| deg(x.roll)),
                        ],
                        vec![],
                    )],
                ),
            ),
        ]
        .into_iter()
        .map(|(name, fig)| (name, fig.to_svg()))
        .collect()
    }

    /// Write `report.md`, `report.json` and `figures/*.svg` into `dir` (created if missing).
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let mut files = Vec::new();
        let mut names = Vec::new();
        for (name, svg) in self.figures() {
            let p = dir.join("figures").join(&name);
            write_atomic_str(&p, &svg)?;
            files.push(p);
            names.push(name);
        }
        let p = dir.join("report.json");
        write_json(&p, self)?;
        files.push(p);
        let p = dir.join("report.md");
        write_atomic_str(&p, &self.markdown(&names))?;
        files.push(p);
        Ok(files)
    }
}

// =============================================================================================
// Reading a log
// =============================================================================================

/// The magic that opens and closes an MCAP file.
const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Whether `path` looks like an MCAP file (by its magic bytes, or its extension).
pub fn is_mcap(path: &Path) -> bool {
    use std::io::Read as _;
    if path.is_dir() {
        return false;
    }
    let mut magic = [0u8; 8];
    if let Ok(mut f) = std::fs::File::open(path)
        && f.read_exact(&mut magic).is_ok()
        && &magic == MCAP_MAGIC
    {
        return true;
    }
    // Named .mcap: a flight log, whatever its bytes (the reader says what is wrong with it).
    path.extension().is_some_and(|e| e == "mcap")
}

fn num(v: &Value, key: &str) -> f64 {
    v.get(key).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn vec3(v: &Value, key: &str) -> [f64; 3] {
    let o = v.get(key);
    let g = |k: &str| {
        o.and_then(|o| o.get(k))
            .and_then(Value::as_f64)
            .unwrap_or(f64::NAN)
    };
    [g("x"), g("y"), g("z")]
}

fn text(v: &Value, key: &str) -> String {
    v.get(key).and_then(Value::as_str).unwrap_or("").to_string()
}

fn arr4(v: &Value, key: &str) -> [f64; 4] {
    let mut out = [0.0; 4];
    if let Some(a) = v.get(key).and_then(Value::as_array) {
        for (o, x) in out.iter_mut().zip(a) {
            *o = x.as_f64().unwrap_or(f64::NAN);
        }
    }
    out
}

/// Read the flight of a `wac sitl` log (ground truth) or a `wac fly` log (poses).
pub fn read_mcap(path: &Path, config: &Config) -> Result<FlightRecord> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if !bytes.starts_with(MCAP_MAGIC) {
        return Err(Error::Input(format!(
            "{}: not an MCAP file (it does not start with the MCAP magic)",
            path.display()
        )));
    }
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| Error::Input(format!("{}: not an MCAP file: {e}", path.display())))?;
    let mut msgs: Vec<(String, u64, Value)> = Vec::new();
    // A log closed properly ends with the MCAP magic (after its footer); a killed writer's
    // or a cut copy's does not.
    let mut truncated = !bytes.ends_with(MCAP_MAGIC);
    let mut damaged = 0;
    for m in stream {
        match m {
            Ok(m) => match serde_json::from_slice::<Value>(&m.data) {
                Ok(v) => msgs.push((m.channel.topic.clone(), m.log_time, v)),
                Err(_) => damaged += 1,
            },
            Err(_) => {
                truncated = true;
                break;
            }
        }
    }
    msgs.sort_by_key(|(_, t, _)| *t);
    let has = |topic: &str| msgs.iter().any(|(t, _, _)| t == topic);
    let mut flight = if has("/sitl/truth") {
        sitl_flight(&msgs, truncated, config)
    } else if has("/fly/pose") {
        fly_flight(&msgs, truncated, config)
    } else {
        return Err(Error::Input(format!(
            "{}: neither a wac sitl log (/sitl/truth) nor a wac fly log (/fly/pose)",
            path.display()
        )));
    };
    flight.damaged = damaged;
    Ok(flight)
}

fn sitl_flight(msgs: &[(String, u64, Value)], truncated: bool, config: &Config) -> FlightRecord {
    let info = msgs
        .iter()
        .find(|(t, _, _)| t == "/sitl/info")
        .map(|m| &m.2);
    let dt = info
        .map(|i| num(i, "dt"))
        .filter(|d| d.is_finite() && *d > 0.0)
        .unwrap_or(config.airframe.control_dt);
    let target_height = info
        .map(|i| num(i, "start_height_m"))
        .filter(|h| h.is_finite())
        .unwrap_or(config.sitl.start_height_m);
    let mut f = FlightRecord {
        source: "wac sitl ground truth (log)".into(),
        target_height,
        dt,
        truncated,
        ..FlightRecord::default()
    };
    for (topic, _, v) in msgs {
        match topic.as_str() {
            "/sitl/truth" => {
                let att = v.get("attitude");
                let a = |k: &str| {
                    att.and_then(|a| a.get(k))
                        .and_then(Value::as_f64)
                        .unwrap_or(f64::NAN)
                        .to_radians()
                };
                f.samples.push(Sample {
                    t: num(v, "step") * dt,
                    pos: vec3(v, "position"),
                    height: num(v, "height"),
                    vel: vec3(v, "velocity"),
                    rates: vec3(v, "rates"),
                    pitch: a("pitch"),
                    roll: a("roll"),
                    yaw: a("yaw"),
                    volts: arr4(v, "volts"),
                    power: num(v, "power"),
                    force: vec3(v, "force"),
                    reward: 0.0,
                    terminated: v
                        .get("terminated")
                        .and_then(Value::as_bool)
                        .unwrap_or(false),
                });
            }
            "/sitl/events" => {
                let t = num(v, "t");
                let kind = text(v, "kind");
                if kind == "engaged" && f.engaged_at.is_none() {
                    f.engaged_at = Some(t);
                }
                if text(v, "detail") == "gust ends" {
                    f.recovery_from = Some(t);
                }
                f.events.push((
                    t,
                    text(v, "detail"),
                    v.get("alarm") == Some(&Value::Bool(true)),
                ));
            }
            _ => {}
        }
    }
    f
}

fn fly_flight(msgs: &[(String, u64, Value)], truncated: bool, config: &Config) -> FlightRecord {
    let info = msgs.iter().find(|(t, _, _)| t == "/fly/info").map(|m| &m.2);
    let dt = info
        .map(|i| num(i, "dt"))
        .filter(|d| d.is_finite() && *d > 0.0)
        .unwrap_or(config.airframe.control_dt);
    let t0 = msgs.first().map_or(0, |m| m.1);
    let secs = |ns: u64| ns.saturating_sub(t0) as f64 * 1e-9;
    // The target of the first engagement (world NED), from its ENGAGE transition.
    let engage = msgs.iter().find(|(t, _, v)| {
        t == "/fly/events" && text(v, "kind") == "transition" && text(v, "to") == "ENGAGED"
    });
    let target = engage.map(|(_, _, v)| vec3(v, "target"));
    let mut f = FlightRecord {
        source: "wac fly poses (log)".into(),
        dt,
        truncated,
        engaged_at: engage.map(|(_, ns, _)| secs(*ns)),
        ..FlightRecord::default()
    };
    let first_pose = msgs.iter().find(|(t, _, _)| t == "/fly/pose").map(|m| &m.2);
    let target = target
        .filter(|t| t.iter().all(|c| c.is_finite()))
        .or_else(|| first_pose.map(|p| vec3(p, "position")))
        .unwrap_or([0.0; 3]);
    f.target_height = -target[2];
    let mut volts_by_seq: std::collections::HashMap<u64, [f64; 4]> =
        std::collections::HashMap::new();
    for (topic, _, v) in msgs {
        if topic == "/fly/policy"
            && let Some(seq) = v.get("pose_seq").and_then(Value::as_u64)
        {
            volts_by_seq.insert(seq, arr4(v, "volts"));
        }
    }
    for (topic, ns, v) in msgs {
        match topic.as_str() {
            "/fly/pose" => {
                let p = vec3(v, "position");
                let vel = vec3(v, "velocity");
                let w = vec3(v, "angular_velocity");
                let qv = v.get("q");
                let qc = |k: &str| {
                    qv.and_then(|q| q.get(k))
                        .and_then(Value::as_f64)
                        .unwrap_or(f64::NAN)
                };
                let q = [qc("w"), qc("x"), qc("y"), qc("z")];
                // To the report's frames: offsets from the target, x forward, y left, z up.
                let c = |a: [f64; 3]| [a[0], -a[1], -a[2]];
                let off = c([p[0] - target[0], p[1] - target[1], p[2] - target[2]]);
                let r = crate::frames::quat_to_matrix(&crate::frames::flip_quat(&q));
                let pitch = (-r[(2, 0)]).atan2((r[(2, 1)].powi(2) + r[(2, 2)].powi(2)).sqrt());
                let roll = r[(2, 1)].atan2(r[(2, 2)]);
                let yaw = r[(1, 0)].atan2(r[(0, 0)]);
                let seq = v.get("seq").and_then(Value::as_u64).unwrap_or(0);
                f.samples.push(Sample {
                    t: secs(*ns),
                    pos: off,
                    height: -p[2],
                    vel: c(vel),
                    rates: c(w),
                    pitch,
                    roll,
                    yaw,
                    volts: volts_by_seq.get(&seq).copied().unwrap_or([0.0; 4]),
                    power: 0.0,
                    force: [0.0; 3],
                    reward: 0.0,
                    terminated: false,
                });
            }
            "/fly/events" => {
                let kind = text(v, "kind");
                let to = text(v, "to");
                let alarm = kind == "transition" && (to == "FAILSAFE" || to == "KILLED");
                if kind == "transition" || kind == "command" || kind == "lifecycle" {
                    f.events.push((secs(*ns), text(v, "detail"), alarm));
                }
            }
            _ => {}
        }
    }
    f
}

/// The hover report of a logged flight (`wac report FLIGHT.mcap`), over
/// `sitl.report_duration_s` from the first ENGAGE.
pub fn report_mcap(path: &Path, config: &Config) -> Result<FlightReport> {
    let flight = read_mcap(path, config)?;
    if flight.samples.is_empty() {
        return Err(Error::Input(format!(
            "{}: the log holds no samples of the vehicle",
            path.display()
        )));
    }
    let mut r = FlightReport::new(&flight, config.sitl.report_duration_s, config);
    r.source = format!("{}: {}", path.display(), flight.source);
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight(n: usize, wobble: f64) -> FlightRecord {
        let dt = 0.01;
        let samples = (0..=n)
            .map(|k| {
                let t = k as f64 * dt;
                Sample {
                    t,
                    pos: [0.01 * t, 0.0, 0.0],
                    height: 2.0 + wobble * (t * 3.0).sin(),
                    vel: [0.01, 0.0, 3.0 * wobble * (t * 3.0).cos()],
                    ..Sample::default()
                }
            })
            .collect();
        FlightRecord {
            source: "test".into(),
            samples,
            events: vec![
                (1.0, "engaged".into(), false),
                (3.0, "FAILSAFE".into(), true),
            ],
            engaged_at: Some(1.0),
            target_height: 2.0,
            dt,
            truncated: false,
            damaged: 0,
            recovery_from: Some(2.0),
        }
    }

    #[test]
    fn window_starts_at_engage_and_uses_the_eval_metrics() {
        let c = Config::embedded();
        let r = FlightReport::new(&flight(1000, 0.1), 5.0, &c);
        assert!(r.from_engage);
        assert_eq!(r.trajectory.samples.len(), 501);
        assert!((r.duration_s - 5.0).abs() < 1e-9);
        assert_eq!(r.trajectory.samples[0].t, 0.0);
        assert!(r.metrics.hover_success);
        assert_eq!(r.alarms().len(), 1);
        assert!(!r.clean_hover());
        assert!(matches!(r.recovery, Some(Recovery::Recovered { .. })));
        assert!((r.metrics.steady.deviation.z.max_abs - 0.1).abs() < 1e-3);
        let text = r.text();
        assert!(text.contains("hover success: yes"), "{text}");
        assert!(text.contains("2.00 s FAILSAFE"), "{text}");
        // A flight shorter than the window is reported over what was flown.
        let short = FlightReport::new(&flight(300, 0.0), 20.0, &c);
        assert_eq!(short.trajectory.planned_steps, 200);
        assert_eq!(short.rule.settle_steps, 100);
    }

    #[test]
    fn a_crash_cuts_the_flight_and_fails_the_rule() {
        let c = Config::embedded();
        let mut f = flight(1000, 0.0);
        f.samples[400].terminated = true;
        let r = FlightReport::new(&f, 5.0, &c);
        assert_eq!(r.metrics.crashes, 1);
        assert_eq!(r.trajectory.samples.len(), 301);
        assert_eq!(r.trajectory.planned_steps, 500);
        assert!(!r.metrics.hover_success);
    }

    #[test]
    fn writes_markdown_json_and_four_figures() {
        let dir = tempfile::tempdir().unwrap();
        let r = FlightReport::new(&flight(600, 0.05), 5.0, &Config::embedded());
        let files = r.write(dir.path()).unwrap();
        assert_eq!(files.len(), 6);
        for name in ["trajectory", "height", "velocity", "attitude"] {
            let svg =
                std::fs::read_to_string(dir.path().join(format!("figures/{name}.svg"))).unwrap();
            roxmltree::Document::parse(&svg).unwrap();
        }
        let json: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
                .unwrap();
        assert_eq!(json["metrics"]["hover_success"], Value::Bool(true));
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(md.contains("figures/attitude.svg"));
    }

    #[test]
    fn a_short_flight_or_a_damaged_log_is_a_warning_and_no_engage_no_success() {
        let c = Config::embedded();
        let r = FlightReport::new(&flight(300, 0.0), 5.0, &c);
        let w = r.warnings();
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("the flight covers 2.00 s of the 5.00 s report window"),
            "{w:?}"
        );
        assert!(r.text().contains("warning: the flight covers"));
        let mut f = flight(1000, 0.0);
        f.truncated = true;
        f.damaged = 3;
        let r = FlightReport::new(&f, 5.0, &c);
        let t = r.text();
        assert!(t.contains("warning: the log is truncated"), "{t}");
        assert!(
            t.contains("warning: 3 message(s) of the log are damaged"),
            "{t}"
        );
        // Never engaged: the flight controller held it; that is no hover success.
        let mut f = flight(1000, 0.0);
        f.engaged_at = None;
        let r = FlightReport::new(&f, 5.0, &c);
        assert!(!r.metrics.hover_success && !r.clean_hover());
        assert!(r.text().contains("hover success: no, never engaged"));
    }
}
