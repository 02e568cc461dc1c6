//! `wac sim`: the simulator as a command-line tool.
//!
//! Replays a CSV of motor voltages through the hover task, or flies the nominal PID, from an
//! exact start state or a seeded random kick, and writes one CSV row per control step: the
//! step, reward, terminated and truncated flags, the 16 observation values, and the world
//! position and velocity. Useful to replay a motor log through the model or to script it.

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
        if first && fields.iter().all(|f| f.parse::<f64>().is_err()) {
            continue; // a header row
        }
        if fields.len() != 4 {
            return Err(Error::Input(format!(
                "{name}:{line_no}: expected 4 voltages, found {} columns",
                fields.len()
            )));
        }
        let mut a = [0.0; 4];
        for (k, f) in fields.iter().enumerate() {
            let x: f64 = f.parse().map_err(|_| {
                Error::Input(format!(
                    "{name}:{line_no}: column {}: `{f}` is not a number",
                    k + 1
                ))
            })?;
            if !x.is_finite() {
                return Err(Error::Input(format!(
                    "{name}:{line_no}: column {}: `{f}` is not a finite voltage",
                    k + 1
                )));
            }
            a[k] = x;
        }
        out.push(a);
    }
    Ok(out)
}

/// The CSV header of `wac sim`'s output.
pub fn header() -> String {
    let mut h = String::from("step,reward,terminated,truncated");
    for n in OBS_NAMES {
        h.push(',');
        h.push_str(n);
    }
    h.push_str(",pos_x,pos_y,pos_z,vel_x,vel_y,vel_z");
    h
}

fn write_row(
    w: &mut dyn Write,
    step: usize,
    reward: f64,
    term: bool,
    trunc: bool,
    obs: &Obs,
    task: &HoverTask,
) -> std::io::Result<()> {
    write!(w, "{step},{reward},{},{}", u8::from(term), u8::from(trunc))?;
    for x in obs {
        write!(w, ",{x}")?;
    }
    let s = &task.quad.state;
    writeln!(
        w,
        ",{},{},{},{},{},{}",
        s.p.x, s.p.y, s.p.z, s.v.x, s.v.y, s.v.z
    )
}

/// Run `wac sim` and write the CSV to `out`. Returns the number of control steps taken.
pub fn run(config: &Config, run: &SimRun, out: &mut dyn Write) -> Result<usize> {
    let io = |e| Error::io("output", e);
    let mut task = HoverTask::new(config);
    let obs = match run.init {
        Some((v, w)) => task.reset_with(v, w),
        None => task.reset(&mut seeding::stream(run.seed, "sim-kick")),
    };
    let limit = match (&run.driver, run.steps) {
        (_, Some(n)) => n,
        (Driver::Actions(a), None) => a.len(),
        (Driver::Pid, None) => config.task.episode_steps,
    };
    let mut pid = Pid::new(Limits::new(config));
    let gains = config.pid.gains;
    writeln!(out, "{}", header()).map_err(io)?;
    write_row(out, 0, 0.0, false, false, &obs, &task).map_err(io)?;
    let mut obs = obs;
    let mut k = 0;
    while k < limit {
        let volts = match &run.driver {
            Driver::Actions(a) => match a.get(k) {
                Some(u) => *u,
                None => break,
            },
            Driver::Pid => pid.act(&obs, &gains),
        };
        let s = task.step(&volts)?;
        k += 1;
        write_row(out, k, s.reward, s.terminated, s.truncated, &s.obs, &task).map_err(io)?;
        obs = s.obs;
        if s.done() {
            break;
        }
    }
    out.flush().map_err(io)?;
    Ok(k)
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
        assert_eq!(n, 1000);
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 1002);
        assert_eq!(lines[0].split(',').count(), 4 + 16 + 6);
        assert!(lines[1000].starts_with("999,") && lines[1000].contains(",0,0,"));
        assert!(lines[1001].starts_with("1000,") && lines[1001].contains(",0,1,"));
    }
}
