//! `wac experiment`: the paper's comparison, on several seeds, with ablations, measured here.
//!
//! An experiment is a configuration (the defaults, a `FILE.toml` overlay and `--set`s) whose
//! `[experiment]` section plans the runs: every algorithm of `experiment.algos` and every
//! `[[experiment.ablation]]` on every seed. Each run is an independent child process of the
//! same binary,
//!
//! ```text
//! wac train --out DIR/runs/<group>-s<seed> --config DIR/experiment.toml --algo A --seed S
//!           --steps N -q --no-report --set train.label=<ablation or ""> [--set <ablation's>...]
//! ```
//!
//! started `jobs` at a time. A progress line is printed as each run ends. A run that fails is
//! reported (its stderr is kept in `DIR/logs/`) and the others go on. On SIGINT or SIGTERM no
//! further run is started, the interrupt is forwarded to the running children (they write a
//! checkpoint and stop), and a partial summary of the complete runs is written;
//! `wac experiment --resume DIR` continues: complete runs are kept, interrupted ones resumed
//! from their checkpoints, the rest started. Then every final policy is evaluated and the
//! summary computed ([`summary`]) and written (`render`). `wac experiment --merge DIR...` builds the same summary from
//! run folders made anywhere (for example one cluster job per run).
//!
//! The experiment folder:
//!
//! ```text
//! DIR/experiment.toml   the resolved configuration every run was given
//! DIR/commands.txt      the command line of every run
//! DIR/runs/<run>/       the run folders of `wac train`
//! DIR/logs/<run>.stdout, DIR/logs/<run>.stderr
//! DIR/summary.md, DIR/summary.json, DIR/figures/*.svg
//! ```

pub mod curves;
pub mod quality;
mod render;
pub mod stats;
pub mod summary;

use std::collections::VecDeque;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::config::{Algo, Config, ConfigBuilder};
use crate::error::{Error, Result};
use crate::eval::EvalOptions;
use crate::fsio;
use crate::run_folder::{RunFolder, fresh_dir, utc_stamp};
use crate::signals;
use summary::{BuildOptions, RunInput};
pub use summary::{ExperimentSummary, RunStatus};

/// How `wac experiment` was asked to run (the rest is in the configuration).
#[derive(Clone, Debug)]
pub struct ExperimentOptions {
    /// The `wac` binary every run is started with.
    pub exe: PathBuf,
    /// Runs at a time (`None`: `experiment.jobs`; 0: the available cores).
    pub jobs: Option<usize>,
    /// Threads of each run (`wac train --threads`; `None`: the available cores divided by the
    /// runs at a time, at least 1, so the runs together use every core once).
    pub threads: Option<usize>,
    /// The experiment (or merged summary) folder (`None`: `experiment.out`, else
    /// `<root>/<name>-<time>/`).
    pub out: Option<PathBuf>,
    /// The name when `experiment.name` is empty (the file's stem).
    pub default_name: String,
    /// Where default folders go (`experiments`).
    pub root: PathBuf,
    /// No progress lines.
    pub quiet: bool,
}

/// What an experiment (or a merge) produced.
#[derive(Clone, Debug)]
pub struct ExperimentOutcome {
    /// The folder written.
    pub dir: PathBuf,
    /// The summary.
    pub summary: ExperimentSummary,
    /// Stopped by SIGINT/SIGTERM.
    pub interrupted: bool,
    /// Runs whose process failed.
    pub failed: usize,
}

/// One planned run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSpec {
    /// Its folder name under `runs/`: `<group>-s<seed>`.
    pub name: String,
    /// Its group: the algorithm, or the ablation's name.
    pub group: String,
    /// Algorithm.
    pub algo: Algo,
    /// `train.label`: the ablation's name, or empty.
    pub label: String,
    /// Master seed.
    pub seed: u64,
    /// The ablation's overrides.
    pub set: Vec<String>,
}

/// The runs of an experiment: algorithms, then ablations, each on every seed. Checks that
/// every ablation's overrides make a valid configuration, and that the evaluation is valid,
/// before anything runs.
pub fn plan(config: &Config) -> Result<Vec<RunSpec>> {
    let e = &config.experiment;
    EvalOptions::from_config(config).check(config)?;
    let seeds = e.seed_values();
    let mut groups: Vec<(String, Algo, String, Vec<String>)> = e
        .algos
        .iter()
        .map(|a| (a.name().to_string(), *a, String::new(), Vec::new()))
        .collect();
    let text = config.to_toml()?;
    for a in &e.ablation {
        let within = |err: Error| match err {
            Error::Config(m) => Error::Config(format!("experiment.ablation `{}`: {m}", a.name)),
            other => other,
        };
        let mut b = ConfigBuilder::new();
        b.overlay_str(&text, "the experiment's configuration")?;
        b.set(&format!("train.algo={}", a.algo))?;
        for s in &a.set {
            b.set(s).map_err(within)?;
        }
        b.build().map_err(within)?;
        groups.push((a.name.clone(), a.algo, a.name.clone(), a.set.clone()));
    }
    let mut out = Vec::new();
    for (group, algo, label, set) in groups {
        for &seed in &seeds {
            out.push(RunSpec {
                name: format!("{group}-s{seed}"),
                group: group.clone(),
                algo,
                label: label.clone(),
                seed,
                set: set.clone(),
            });
        }
    }
    Ok(out)
}

/// Steps of every run.
fn run_steps(config: &Config) -> u64 {
    match config.experiment.steps {
        0 => config.train.steps,
        n => n,
    }
}

/// The name of the experiment.
fn name_of(config: &Config, opts: &ExperimentOptions) -> String {
    if config.experiment.name.is_empty() {
        opts.default_name.clone()
    } else {
        config.experiment.name.clone()
    }
}

/// The folder to write: `--out`, else `experiment.out`, else `<root>/<name>-<time>`.
fn out_dir(config: &Config, opts: &ExperimentOptions, name: &str) -> PathBuf {
    match (&opts.out, config.experiment.out.as_str()) {
        (Some(d), _) => d.clone(),
        (None, "") => fresh_dir(&opts.root, &format!("{name}-{}", utc_stamp())),
        (None, d) => PathBuf::from(d),
    }
}

/// Start a new experiment.
pub fn run(config: &Config, opts: &ExperimentOptions) -> Result<ExperimentOutcome> {
    let specs = plan(config)?;
    let name = name_of(config, opts);
    let dir = out_dir(config, opts, &name);
    if dir.join("experiment.toml").exists() {
        return Err(Error::Input(format!(
            "{}: already holds an experiment; continue it with `wac experiment --resume {}` or choose another --out",
            dir.display(),
            dir.display()
        )));
    }
    crate::fsio::ensure_dir(&dir)?;
    fsio::write_atomic_str(&dir.join("experiment.toml"), &config.to_toml()?)?;
    execute(config, &specs, &dir, &name, opts, false)
}

/// Continue the experiment in `dir` with its own `experiment.toml`: complete runs are kept,
/// interrupted ones resumed from their latest checkpoint, missing ones started.
pub fn resume(dir: &Path, opts: &ExperimentOptions) -> Result<ExperimentOutcome> {
    let mut b = ConfigBuilder::new();
    b.overlay_file(&dir.join("experiment.toml"))?;
    let config = b.build()?;
    let specs = plan(&config)?;
    let name = name_of(&config, opts);
    execute(&config, &specs, dir, &name, opts, true)
}

/// The arguments of `wac train` for one run.
fn train_args(dir: &Path, spec: &RunSpec, steps: u64, resume: bool) -> Vec<String> {
    let run_dir = dir.join("runs").join(&spec.name);
    let path = |p: &Path| p.display().to_string();
    if resume {
        return vec![
            "train".into(),
            "--resume".into(),
            path(&run_dir),
            "--steps".into(),
            steps.to_string(),
            "-q".into(),
            "--no-report".into(),
        ];
    }
    let mut a: Vec<String> = vec![
        "train".into(),
        "--out".into(),
        path(&run_dir),
        "--config".into(),
        path(&dir.join("experiment.toml")),
        "--algo".into(),
        spec.algo.name().into(),
        "--seed".into(),
        spec.seed.to_string(),
        "--steps".into(),
        steps.to_string(),
        "-q".into(),
        "--no-report".into(),
        "--set".into(),
        format!("train.label=\"{}\"", spec.label),
    ];
    for s in &spec.set {
        a.push("--set".into());
        a.push(s.clone());
    }
    a
}

/// How far a run folder got: complete, resumable, or not begun.
enum State {
    Complete,
    Resumable,
    Fresh,
}

fn state_of(run_dir: &Path) -> State {
    let run = RunFolder::at(run_dir);
    if run.read_summary().is_ok_and(|s| s.complete()) {
        State::Complete
    } else if run.resumable() {
        State::Resumable
    } else {
        State::Fresh
    }
}

/// Ask a child to stop as Ctrl-C would (it checkpoints and exits).
fn interrupt(child: &Child) {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(child.id()) else {
            return;
        };
        // SAFETY: kill(2) with a pid we started and have not reaped; it only sends a signal.
        unsafe {
            libc::kill(pid, libc::SIGINT);
        }
    }
    #[cfg(not(unix))]
    {
        // Elsewhere the console delivers Ctrl-C to every process attached to it.
        let _ = child;
    }
}

/// The last non-empty line of a file, for a one-line report.
fn last_line(path: &Path) -> String {
    std::fs::read_to_string(path)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find(|l| !l.trim().is_empty())
                .map(String::from)
        })
        .unwrap_or_default()
}

/// One line about a finished run, from its `summary.json` (or why it cannot be read).
fn finished_line(run_dir: &Path) -> String {
    let s = match RunFolder::at(run_dir).read_summary() {
        Ok(s) => s,
        Err(e) => return format!("but its summary cannot be read: {e}"),
    };
    let fs = match s.first_success {
        Some(f) => format!("hover success first at step {}", f.step),
        None => "no hover success".into(),
    };
    format!(
        "{} steps, {} episodes ({} crashed), {fs}",
        s.steps, s.episodes, s.crashes
    )
}

struct Running {
    spec: RunSpec,
    child: Child,
    started: Instant,
}

/// Run the planned runs, then summarise.
fn execute(
    config: &Config,
    specs: &[RunSpec],
    dir: &Path,
    name: &str,
    opts: &ExperimentOptions,
    resume: bool,
) -> Result<ExperimentOutcome> {
    signals::install();
    let steps = run_steps(config);
    let jobs = match opts.jobs.unwrap_or(config.experiment.jobs) {
        0 => std::thread::available_parallelism().map_or(1, usize::from),
        n => n,
    };
    // Cores are shared out: each of the `jobs` runs gets cores / jobs threads (at least 1).
    let threads = opts
        .threads
        .unwrap_or_else(|| (crate::nn::pool::available() / jobs.max(1)).max(1));
    let threads_args = ["--threads".to_string(), threads.to_string()];
    let logs = dir.join("logs");
    crate::fsio::ensure_dir(&dir.join("runs"))?;
    crate::fsio::ensure_dir(&logs)?;
    let exe = opts.exe.display().to_string();
    let mut commands = String::new();
    for s in specs {
        commands.push_str(&exe);
        for a in train_args(dir, s, steps, false).iter().chain(&threads_args) {
            commands.push(' ');
            commands.push_str(a);
        }
        commands.push('\n');
    }
    fsio::write_atomic_str(&dir.join("commands.txt"), &commands)?;

    let say = |line: &str| {
        if !opts.quiet {
            println!("{line}");
        }
    };
    let mut queue: VecDeque<(RunSpec, bool)> = VecDeque::new();
    let mut kept = 0;
    for s in specs {
        let run_dir = dir.join("runs").join(&s.name);
        match (resume, state_of(&run_dir)) {
            (true, State::Complete) => kept += 1,
            (true, State::Resumable) => queue.push_back((s.clone(), true)),
            _ => queue.push_back((s.clone(), false)),
        }
    }
    let total = queue.len();
    say(&format!(
        "experiment {}: {} runs of {steps} steps ({} already complete), {jobs} at a time, \
         {threads} thread(s) each",
        dir.display(),
        total,
        kept
    ));
    let mut running: Vec<Running> = Vec::new();
    let mut failures: Vec<(String, String)> = Vec::new();
    let mut done = 0;
    let mut forwarded = false;
    loop {
        let stop = signals::stop_requested();
        if stop && !forwarded {
            forwarded = true;
            say(&format!(
                "interrupted: starting no further run; asking {} running to checkpoint and stop",
                running.len()
            ));
            for r in &running {
                interrupt(&r.child);
            }
        }
        while !stop && running.len() < jobs {
            let Some((spec, again)) = queue.pop_front() else {
                break;
            };
            let spawned = (|| -> Result<Child> {
                let out = logs.join(format!("{}.stdout", spec.name));
                let err = logs.join(format!("{}.stderr", spec.name));
                let fo = File::create(&out).map_err(|e| Error::io(&out, e))?;
                let fe = File::create(&err).map_err(|e| Error::io(&err, e))?;
                Command::new(&opts.exe)
                    .args(train_args(dir, &spec, steps, again))
                    .args(&threads_args)
                    .stdin(Stdio::null())
                    .stdout(fo)
                    .stderr(fe)
                    .spawn()
                    .map_err(|e| Error::io(&opts.exe, e))
            })();
            match spawned {
                Ok(child) => {
                    say(&format!(
                        "started {}{}",
                        spec.name,
                        if again { " (resumed)" } else { "" }
                    ));
                    running.push(Running {
                        spec,
                        child,
                        started: Instant::now(),
                    });
                }
                Err(e) => {
                    // Not started: reported like a failed run; the others go on.
                    done += 1;
                    let why = format!("could not start: {e}");
                    say(&format!("[{done}/{total}] {} FAILED, {why}", spec.name));
                    failures.push((spec.name.clone(), why));
                }
            }
        }
        let mut i = 0;
        while i < running.len() {
            let status = match running[i].child.try_wait() {
                Ok(None) => {
                    i += 1;
                    continue;
                }
                Ok(Some(status)) => Ok(status),
                Err(e) => Err(e),
            };
            let r = running.swap_remove(i);
            let status = match status {
                Ok(s) => s,
                Err(e) => {
                    done += 1;
                    let why = format!("lost track of the process: {e}");
                    say(&format!("[{done}/{total}] {} FAILED, {why}", r.spec.name));
                    failures.push((r.spec.name.clone(), why));
                    continue;
                }
            };
            done += 1;
            let secs = r.started.elapsed().as_secs_f64();
            let run_dir = dir.join("runs").join(&r.spec.name);
            let err = logs.join(format!("{}.stderr", r.spec.name));
            match status.code() {
                Some(0) => say(&format!(
                    "[{done}/{total}] {} finished in {secs:.1} s: {}",
                    r.spec.name,
                    finished_line(&run_dir)
                )),
                Some(130) => say(&format!(
                    "[{done}/{total}] {} interrupted after {secs:.1} s (checkpoint saved)",
                    r.spec.name
                )),
                code => {
                    let how = code.map_or("killed by a signal".to_string(), |c| {
                        format!("exit status {c}")
                    });
                    let why = format!("{how}: {} (stderr: {})", last_line(&err), err.display());
                    say(&format!("[{done}/{total}] {} FAILED, {why}", r.spec.name));
                    failures.push((r.spec.name.clone(), why));
                }
            }
        }
        if running.is_empty() && (queue.is_empty() || stop) {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let interrupted = signals::stop_requested();
    let inputs: Vec<RunInput> = specs
        .iter()
        .map(|s| RunInput {
            dir: dir.join("runs").join(&s.name),
            planned: Some((s.group.clone(), s.algo, s.seed)),
            failure: failures
                .iter()
                .find(|(n, _)| *n == s.name)
                .map(|(_, w)| w.clone()),
        })
        .collect();
    let (mut runs, _) = summary::load_all(&inputs);
    let partial = runs
        .iter()
        .any(|r| matches!(r.status(), RunStatus::Incomplete | RunStatus::NotStarted));
    let s = summary::build(
        config,
        &mut runs,
        &BuildOptions {
            name,
            evaluate: !interrupted,
            partial,
            quiet: opts.quiet,
        },
    )?;
    render::write(dir, &s, &runs)?;
    for w in &s.warnings {
        if !opts.quiet {
            eprintln!("warning: {w}");
        }
    }
    if config.experiment.quality.enabled && !interrupted {
        let dirs: Vec<PathBuf> = specs
            .iter()
            .map(|s| dir.join("runs").join(&s.name))
            .collect();
        quality::write(config, &dirs, dir, opts.quiet)?;
    }
    if interrupted {
        say(&format!(
            "partial summary written; continue with `wac experiment --resume {}`",
            dir.display()
        ));
    }
    Ok(ExperimentOutcome {
        dir: dir.to_path_buf(),
        summary: s,
        interrupted,
        failed: failures.len(),
    })
}

/// The run folders behind `dirs`: each a run folder, an experiment folder (its `runs/`), or a
/// folder of run folders.
pub fn find_runs(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = Vec::new();
    let mut seen: Vec<PathBuf> = Vec::new();
    let mut push = |p: PathBuf, out: &mut Vec<PathBuf>| {
        let c = p.canonicalize().unwrap_or_else(|_| p.clone());
        if !seen.contains(&c) {
            seen.push(c);
            out.push(p);
        }
    };
    for d in dirs {
        if RunFolder::is_run_folder(d) {
            push(d.clone(), &mut out);
            continue;
        }
        let base = if d.join("runs").is_dir() {
            d.join("runs")
        } else {
            d.clone()
        };
        let entries = std::fs::read_dir(&base).map_err(|e| Error::io(&base, e))?;
        let mut subs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| RunFolder::is_run_folder(p))
            .collect();
        if subs.is_empty() {
            return Err(Error::Input(format!(
                "{}: not a run folder (no config.toml and episodes.csv) and holds none",
                d.display()
            )));
        }
        subs.sort();
        for s in subs {
            push(s, &mut out);
        }
    }
    Ok(out)
}

/// Build the summary of run folders made anywhere. `config` gives the evaluation, the
/// bootstrap and the group order; without it, the first run folder's `config.toml` does.
pub fn merge(
    config: Option<&Config>,
    dirs: &[PathBuf],
    opts: &ExperimentOptions,
) -> Result<ExperimentOutcome> {
    let found = find_runs(dirs)?;
    let inputs: Vec<RunInput> = found
        .iter()
        .map(|d| RunInput {
            dir: d.clone(),
            planned: None,
            failure: None,
        })
        .collect();
    let (mut runs, first) = summary::load_all(&inputs);
    let config = match (config, first) {
        (Some(c), _) => c.clone(),
        (None, Some(c)) => c,
        (None, None) => {
            return Err(Error::Input(
                "no run folder with a readable config.toml to take the evaluation from".into(),
            ));
        }
    };
    let name = name_of(&config, opts);
    let dir = match &opts.out {
        Some(d) => d.clone(),
        None => fresh_dir(&opts.root, &format!("{name}-{}", utc_stamp())),
    };
    crate::fsio::ensure_dir(&dir)?;
    fsio::write_atomic_str(&dir.join("merge.toml"), &config.to_toml()?)?;
    let list: String = found.iter().map(|d| format!("{}\n", d.display())).collect();
    fsio::write_atomic_str(&dir.join("runs.txt"), &list)?;
    if !opts.quiet {
        println!("merging {} run folders into {}", found.len(), dir.display());
    }
    let s = summary::build(
        &config,
        &mut runs,
        &BuildOptions {
            name: &name,
            evaluate: true,
            partial: false,
            quiet: opts.quiet,
        },
    )?;
    render::write(&dir, &s, &runs)?;
    for w in &s.warnings {
        if !opts.quiet {
            eprintln!("warning: {w}");
        }
    }
    if config.experiment.quality.enabled {
        quality::write(&config, &found, &dir, opts.quiet)?;
    }
    Ok(ExperimentOutcome {
        dir,
        summary: s,
        interrupted: false,
        failed: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_plan_is_algorithms_then_ablations_on_every_seed() {
        let c = Config::embedded();
        let p = plan(&c).unwrap();
        assert_eq!(p.len(), (3 + 3) * 5);
        assert_eq!(p[0].name, "qac-s0");
        assert_eq!(p[14].name, "wac-s4");
        let fixed = p.iter().find(|s| s.name == "wac-fixed-gains-s2").unwrap();
        assert_eq!(
            (fixed.algo, fixed.label.as_str(), fixed.set.clone()),
            (
                Algo::Wac,
                "wac-fixed-gains",
                vec!["wac.gain_net=false".to_string()]
            )
        );
        let a = train_args(Path::new("/e"), fixed, 1000, false);
        let joined = a.join(" ");
        assert!(
            joined.starts_with(
                "train --out /e/runs/wac-fixed-gains-s2 --config /e/experiment.toml --algo wac --seed 2 --steps 1000 -q --no-report"
            ),
            "{joined}"
        );
        assert!(joined.ends_with("--set train.label=\"wac-fixed-gains\" --set wac.gain_net=false"));
        let r = train_args(Path::new("/e"), fixed, 1000, true).join(" ");
        assert_eq!(
            r,
            "train --resume /e/runs/wac-fixed-gains-s2 --steps 1000 -q --no-report"
        );
    }

    #[test]
    fn a_bad_ablation_is_an_error_before_anything_runs() {
        let mut b = ConfigBuilder::new();
        b.overlay_str(
            "[[experiment.ablation]]\nname = \"odd\"\nalgo = \"wac\"\nset = [\"wac.lambda0=7.0\"]\n",
            "x.toml",
        )
        .unwrap();
        let c = b.build().unwrap();
        let e = plan(&c).unwrap_err().to_string();
        assert!(
            e.contains("experiment.ablation `odd`") && e.contains("wac.lambda0"),
            "{e}"
        );
    }

    #[test]
    fn seeds_come_from_the_count_or_the_list() {
        let mut b = ConfigBuilder::new();
        b.set("experiment.seeds=2").unwrap();
        b.set("experiment.ablation=[]").unwrap();
        b.set("experiment.algos=[\"ddpg\"]").unwrap();
        let p = plan(&b.build().unwrap()).unwrap();
        assert_eq!(
            p.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
            ["ddpg-s0", "ddpg-s1"]
        );
        b.set("experiment.seed_list=[7, 3]").unwrap();
        let p = plan(&b.build().unwrap()).unwrap();
        assert_eq!(p.iter().map(|s| s.seed).collect::<Vec<_>>(), [7, 3]);
    }
}
