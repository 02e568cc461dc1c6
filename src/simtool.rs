//! `wac sim`: the simulator as a command-line tool.
//!
//! Replays a CSV of motor voltages through the hover task, or flies the nominal PID, from an
//! exact start state or a seeded random kick, and writes one CSV row per control step: the
//! step, reward, terminated and truncated flags, the 16 observation values, the world
//! position and velocity, and the four motor commands applied during the step (`cmd0`-`cmd3`,
//! V or throttle, after clipping to the airframe's range; `nan` in row 0). Useful to replay a
//! motor log through the model or to script it. What the CSV cannot say (a stop at the
//! episode limit or a crash before the rows ran out, clipped commands) is returned as
//! [`SimOutcome::notes`] for the terminal.

use std::io::Write;
use std::path::Path;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::pid::{Limits, Pid};
use crate::seeding;
use crate::sim::V3;
use crate::task::{Action, HoverTask, OBS_NAMES, Obs};

/// What drives the motors.
#[derive(Clone, Debug, PartialEq)]
pub enum Driver {
    /// Voltages from a file, one row per step.
    Actions(Vec<Action>),
    /// The nominal cascaded PID.
    Pid,
}

/// One `wac sim` run.
#[derive(Clone, Debug)]
pub struct SimRun {
    /// What drives the motors.
    pub driver: Driver,
    /// Exact start state (world velocity, body rates); `None` draws the kick from `seed`.
    pub init: Option<(V3, V3)>,
    /// Seed of the random start kick.
    pub seed: u64,
    /// Most control steps to run; `None` runs to the end of the episode (or of the actions).
    pub steps: Option<usize>,
}

/// Read a CSV of motor voltages: four numbers per row; an optional header row (a first line
/// with no numbers in it) is skipped; blank lines are ignored. Errors name the line.
pub fn read_actions_csv(path: &Path) -> Result<Vec<Action>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_actions_csv(&text, &path.display().to_string())
}

/// Parse CSV text of motor voltages (see [`read_actions_csv`]); `name` appears in errors.
pub fn parse_actions_csv(text: &str, name: &str) -> Result<Vec<Action>> {
    let mut out = Vec::new();
    let mut seen_first = false;
    for (i, line) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let first = !seen_first;
        seen_first = true;
        if first && fields.iter().all(|f| is_column_name(f)) {
            continue; // a header row
        }
        if fields.len() != 4 {
            let hint = if fields.len() == 1 && line.contains([';', '\t', ' ']) {
                " (columns are separated by commas)"
            } else {
                ""
            };
            return Err(Error::Input(format!(
                "{name}:{line_no}: expected 4 voltages, found {} column{}{hint}: `{}`",
                fields.len(),
                if fields.len() == 1 { "" } else { "s" },
                crate::error::quoted(line)
            )));
        }
        let mut a = [0.0; 4];
        for (k, f) in fields.iter().enumerate() {
            let x: f64 = f.parse().map_err(|_| {
                Error::Input(format!(
                    "{name}:{line_no}: column {}: `{}` is not a number",
                    k + 1,
                    crate::error::quoted(f)
                ))
            })?;
            if !x.is_finite() {
                return Err(Error::Input(format!(
                    "{name}:{line_no}: column {}: `{}` is not a finite voltage",
                    k + 1,
                    crate::error::quoted(f)
                )));
            }
            a[k] = x;
        }
        out.push(a);
    }
    if out.is_empty() {
        return Err(Error::Input(format!(
            "{name}: no rows of voltages (expected 4 comma-separated numbers per row, after an optional header)"
        )));
    }
    Ok(out)
}

/// A header field: a name that starts with a letter or `_` and is not a number (`m0`,
/// `"volts"`; not `5;5;5;5`, not `nan`).
fn is_column_name(f: &str) -> bool {
    let f = f.trim_matches('"');
    f.parse::<f64>().is_err() && f.starts_with(|c: char| c.is_alphabetic() || c == '_')
}

/// The CSV header of `wac sim`'s output.
pub fn header() -> String {
    let mut h = String::from("step,reward,terminated,truncated");
    for n in OBS_NAMES {
        h.push(',');
        h.push_str(n);
    }
    h.push_str(",pos_x,pos_y,pos_z,vel_x,vel_y,vel_z,cmd0,cmd1,cmd2,cmd3");
    h
}

#[allow(clippy::too_many_arguments)]
fn write_row(
    w: &mut dyn Write,
    step: usize,
    reward: f64,
    term: bool,
    trunc: bool,
    obs: &Obs,
    task: &HoverTask,
    cmd: Option<&Action>,
) -> std::io::Result<()> {
    write!(w, "{step},{reward},{},{}", u8::from(term), u8::from(trunc))?;
    for x in obs {
        write!(w, ",{x}")?;
    }
    let s = &task.quad.state;
    write!(
        w,
        ",{},{},{},{},{},{}",
        s.p.x, s.p.y, s.p.z, s.v.x, s.v.y, s.v.z
    )?;
    match cmd {
        Some(u) => writeln!(w, ",{},{},{},{}", u[0], u[1], u[2], u[3]),
        // Row 0 is the state after the reset: no command was applied yet (NaN keeps every
        // column numeric for a CSV reader).
        None => writeln!(w, ",nan,nan,nan,nan"),
    }
}

/// Why a `wac sim` run stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// Every requested step (or row of `--actions`) was flown.
    Done,
    /// The episode's time limit (`task.episode_steps`) came first.
    EpisodeLimit,
    /// The vehicle crashed (or the simulator faulted).
    Crashed,
}

/// What a `wac sim` run did.
#[derive(Clone, Debug, PartialEq)]
pub struct SimOutcome {
    /// Control steps flown.
    pub steps: usize,
    /// Control steps asked for: `--steps`, else the rows of `--actions`, else the episode.
    pub requested: usize,
    /// Why it stopped.
    pub stop: Stop,
    /// Steps whose motor command had a value outside the airframe's range (clipped).
    pub clipped_steps: usize,
    /// The airframe's command range and unit, for the message.
    pub range: (f64, f64, &'static str),
    /// `task.episode_steps`.
    pub episode_steps: usize,
}

impl SimOutcome {
    /// What the user should be told besides the CSV, one line each (nothing for a run that
    /// flew everything it was asked to within range).
    pub fn notes(&self) -> Vec<String> {
        let mut notes = Vec::new();
        let left = self.requested.saturating_sub(self.steps);
        match self.stop {
            Stop::Done => {}
            Stop::EpisodeLimit => notes.push(format!(
                "stopped at the episode limit, step {} of the {} asked for (task.episode_steps = {}; raise it with --set task.episode_steps=N)",
                self.steps, self.requested, self.episode_steps
            )),
            Stop::Crashed => notes.push(format!(
                "the vehicle crashed at step {}{}",
                self.steps,
                if left > 0 {
                    format!("; the other {left} of the {} steps asked for were not flown", self.requested)
                } else {
                    String::new()
                }
            )),
        }
        if self.clipped_steps > 0 {
            let (lo, hi, unit) = self.range;
            notes.push(format!(
                "{} of {} steps had motor commands outside [{lo}, {hi}] {unit}; they were clipped to that range, as the motors do (columns cmd0-cmd3 hold what was applied)",
                self.clipped_steps, self.steps
            ));
        }
        notes
    }
}

/// Run `wac sim` and write the CSV to `out`.
pub fn run(config: &Config, run: &SimRun, out: &mut dyn Write) -> Result<SimOutcome> {
    let io = |e| Error::io("output", e);
    let mut task = HoverTask::new(config);
    let obs = match run.init {
        Some((v, w)) => task.reset_with(v, w),
        None => task.reset(&mut seeding::stream(run.seed, "sim-kick")),
    };
    let limit = match (&run.driver, run.steps) {
        (Driver::Actions(a), Some(n)) => n.min(a.len()),
        (_, Some(n)) => n,
        (Driver::Actions(a), None) => a.len(),
        (Driver::Pid, None) => config.task.episode_steps,
    };
    let (lo, hi) = config.airframe.command_range();
    let mut pid = Pid::new(Limits::new(config));
    let gains = config.pid.gains;
    writeln!(out, "{}", header()).map_err(io)?;
    write_row(out, 0, 0.0, false, false, &obs, &task, None).map_err(io)?;
    let mut obs = obs;
    let mut k = 0;
    let mut stop = Stop::Done;
    let mut clipped_steps = 0;
    while k < limit {
        let volts = match &run.driver {
            Driver::Actions(a) => match a.get(k) {
                Some(u) => *u,
                None => break,
            },
            Driver::Pid => pid.act(&obs, &gains),
        };
        let applied = volts.map(|u| u.clamp(lo, hi));
        if applied != volts {
            clipped_steps += 1;
        }
        let s = task.step(&volts)?;
        k += 1;
        write_row(
            out,
            k,
            s.reward,
            s.terminated,
            s.truncated,
            &s.obs,
            &task,
            Some(&applied),
        )
        .map_err(io)?;
        obs = s.obs;
        if s.done() {
            if k < limit {
                stop = if s.terminated {
                    Stop::Crashed
                } else {
                    Stop::EpisodeLimit
                };
            }
            break;
        }
    }
    out.flush().map_err(io)?;
    Ok(SimOutcome {
        steps: k,
        requested: limit,
        stop,
        clipped_steps,
        range: (lo, hi, config.airframe.command_unit()),
        episode_steps: config.task.episode_steps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_with_header_and_blank_lines() {
        let a = parse_actions_csv("m0,m1,m2,m3\n5,5,5,5\n\n6, 5 ,4,5\n", "x.csv").unwrap();
        assert_eq!(a, vec![[5.0; 4], [6.0, 5.0, 4.0, 5.0]]);
        let a = parse_actions_csv("5,5,5,5\n", "x.csv").unwrap();
        assert_eq!(a.len(), 1);
    }

    #[test]
    fn csv_errors_name_the_line() {
        let e = parse_actions_csv("a,b,c,d\n5,5,5\n", "x.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.csv:2: expected 4 voltages, found 3"), "{e}");
        let e = parse_actions_csv("5,5,5,5\n5,5,oops,5\n", "x.csv")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.csv:2: column 3: `oops` is not a number"),
            "{e}"
        );
        let e = parse_actions_csv("5,5,5,5\n\n5,NaN,5,5\n", "x.csv")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("x.csv:3: column 2: `NaN` is not a finite voltage"),
            "{e}"
        );
        let e = parse_actions_csv("5,5,5,5\n5,5,5,inf\n", "x.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.csv:2"), "{e}");
    }

    #[test]
    fn pid_run_writes_rows_until_the_time_limit() {
        let c = Config::embedded();
        let mut out = Vec::new();
        let run_ = SimRun {
            driver: Driver::Pid,
            init: None,
            seed: 1,
            steps: None,
        };
        let n = run(&c, &run_, &mut out).unwrap();
        assert_eq!((n.steps, n.stop), (1000, Stop::Done));
        assert!(n.notes().is_empty());
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1002);
        assert_eq!(lines[0].split(',').count(), 4 + 16 + 6 + 4);
        assert!(lines[1000].starts_with("999,") && lines[1000].contains(",0,0,"));
        assert!(lines[1001].starts_with("1000,") && lines[1001].contains(",0,1,"));
    }

    fn pid_run(steps: Option<usize>) -> (SimOutcome, String) {
        let c = Config::embedded();
        let mut out = Vec::new();
        let r = SimRun {
            driver: Driver::Pid,
            init: None,
            seed: 1,
            steps,
        };
        let n = run(&c, &r, &mut out).unwrap();
        (n, String::from_utf8(out).unwrap())
    }

    #[test]
    fn sim_says_when_it_stops_at_the_episode_limit() {
        let (n, text) = pid_run(Some(5000));
        assert_eq!(
            (n.steps, n.requested, n.stop),
            (1000, 5000, Stop::EpisodeLimit)
        );
        assert_eq!(text.lines().count(), 1002);
        let notes = n.notes();
        assert_eq!(notes.len(), 1);
        assert!(
            notes[0].contains("stopped at the episode limit, step 1000 of the 5000 asked for")
                && notes[0].contains("task.episode_steps = 1000"),
            "{notes:?}"
        );
        // Fewer steps than the episode: nothing to say.
        assert!(pid_run(Some(10)).0.notes().is_empty());
        // The same for a long --actions file.
        let c = Config::embedded();
        let hover = c.airframe.hover_command();
        let r = SimRun {
            driver: Driver::Actions(vec![[hover; 4]; 3000]),
            init: Some((V3::zeros(), V3::zeros())),
            seed: 0,
            steps: None,
        };
        let n = run(&c, &r, &mut Vec::new()).unwrap();
        assert_eq!(
            (n.steps, n.requested, n.stop),
            (1000, 3000, Stop::EpisodeLimit)
        );
    }

    #[test]
    fn an_actions_file_without_voltage_rows_is_an_error() {
        for (text, want) in [
            ("", "x.csv: no rows of voltages"),
            ("\n\n", "x.csv: no rows of voltages"),
            ("m0,m1,m2,m3\n", "x.csv: no rows of voltages"),
            (
                "5;5;5;5\n",
                "x.csv:1: expected 4 voltages, found 1 column (columns are separated by commas): `5;5;5;5`",
            ),
            ("5 5 5 5\n", "x.csv:1: expected 4 voltages, found 1 column"),
        ] {
            let e = parse_actions_csv(text, "x.csv").unwrap_err().to_string();
            assert!(e.contains(want), "{text:?}: {e}");
        }
        // A header is a row of names: `nan` is a value (refused as not finite), not a name.
        let e = parse_actions_csv("nan,nan,nan,nan\n", "x.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a finite voltage"), "{e}");
    }

    #[test]
    fn clipped_commands_are_counted_and_the_applied_command_is_written() {
        let c = Config::embedded();
        let (lo, hi) = c.airframe.command_range();
        let hover = c.airframe.hover_command();
        let r = SimRun {
            driver: Driver::Actions(vec![
                [hover; 4],
                [-3.0, hover, hover, hover],
                [hover, hover, hover, hi + 5.0],
            ]),
            init: Some((V3::zeros(), V3::zeros())),
            seed: 0,
            steps: None,
        };
        let mut out = Vec::new();
        let n = run(&c, &r, &mut out).unwrap();
        assert_eq!((n.steps, n.clipped_steps, n.stop), (3, 2, Stop::Done));
        let notes = n.notes();
        assert!(
            notes.len() == 1 && notes[0].starts_with("2 of 3 steps had motor commands outside"),
            "{notes:?}"
        );
        let text = String::from_utf8(out).unwrap();
        let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
        let col = |name: &str| rows[0].iter().position(|h| *h == name).unwrap();
        let (c0, c3) = (col("cmd0"), col("cmd3"));
        assert_eq!(rows[1][c0], "nan");
        assert_eq!(rows[2][c0].parse::<f64>().unwrap(), hover);
        assert_eq!(rows[3][c0].parse::<f64>().unwrap(), lo);
        assert_eq!(rows[4][c3].parse::<f64>().unwrap(), hi);
    }
}
