//! The command line: clap definitions and the one dispatch `match`.
//!
//! Commands are thin: each parses its arguments, builds the validated [`Config`], calls one
//! library function and prints. Doc comments here are the `--help` text.
//!
//! Touches [`crate::config`] and the module behind each subcommand.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::config::{Config, ConfigBuilder, Scenario};
use crate::error::{Error, Result};
use crate::eval;
use crate::policy::{PidPolicy, Policy};
use crate::report;
use crate::sim::V3;
use crate::simtool;

/// Train, evaluate and fly watcher-actor-critic (WAC) hover controllers for quadrotors.
#[derive(Debug, Parser)]
#[command(name = "wac", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a hover policy (WAC, DDPG or QAC) and print its hover report.
    Train(TrainArgs),
    /// Run the quadrotor simulator: replay motor voltages or fly the nominal PID, CSV out.
    Sim(SimArgs),
    /// Fly models on the same seeded hover episodes; a side-by-side table, and with --out a
    /// report (report.md, report.json, SVG figures, an MCAP log for Foxglove).
    Eval(EvalArgs),
    /// Training figures and a summary table of run folders (episodes.csv, evals.csv, ...).
    Report(ReportArgs),
    /// Train every algorithm and ablation on several seeds (child processes, --jobs at a
    /// time), evaluate every final policy on the same episodes, and write summary.md,
    /// summary.json and figures with bootstrap confidence intervals (EXPERIMENTS.md).
    Experiment(ExperimentArgs),
}

/// Configuration layers shared by every command.
#[derive(Debug, Args, Clone, Default)]
pub struct ConfigArgs {
    /// A TOML file overriding the built-in defaults (only the keys it sets change), or the
    /// name of a built-in preset: wac, ddpg, qac, paper.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Override one key, e.g. `--set airframe.mass=0.6` (repeatable; applied last).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl ConfigArgs {
    /// Build and validate the configuration: defaults, then `presets`, then the file, then
    /// the `--set` overrides.
    pub fn build(&self, presets: &[(&str, &str)]) -> Result<Config> {
        let mut b = ConfigBuilder::new();
        for (name, text) in presets {
            b.overlay_str(text, name)?;
        }
        if let Some(path) = &self.config {
            match crate::config::preset(&path.to_string_lossy()) {
                Some(text) if !path.exists() => {
                    b.overlay_str(text, &format!("preset {}", path.display()))?;
                }
                _ => {
                    b.overlay_file(path)?;
                }
            }
        }
        for s in &self.set {
            b.set(s)?;
        }
        b.build()
    }
}

/// The learning algorithm on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AlgoArg {
    /// Watcher-actor-critic: DDPG plus the PID watcher.
    Wac,
    /// Deep deterministic policy gradient.
    Ddpg,
    /// Actor-critic on Q without target networks.
    Qac,
}

/// Arguments of `wac train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Learning algorithm (default: train.algo of the configuration, `wac`).
    #[arg(long, value_enum)]
    pub algo: Option<AlgoArg>,
    /// Master seed (default: train.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Total environment steps (default: train.steps). With --resume, may extend the run.
    #[arg(long)]
    pub steps: Option<u64>,
    /// The run folder (default: runs/<algo>-s<seed>-<time>/).
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in RUN_DIR from its latest checkpoint, with its own configuration.
    #[arg(long, value_name = "RUN_DIR")]
    pub resume: Option<PathBuf>,
    /// No progress output.
    #[arg(long, short)]
    pub quiet: bool,
    /// Do not evaluate the trained policy at the end (the hover report).
    #[arg(long)]
    pub no_report: bool,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// What flies the simulated vehicle in `wac sim`.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum SimController {
    /// The nominal cascaded hover PID.
    Pid,
}

/// Arguments of `wac sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Replay motor voltages from a CSV file (4 per row; a header row is allowed).
    #[arg(
        long,
        value_name = "FILE.csv",
        conflicts_with = "controller",
        required_unless_present = "controller"
    )]
    pub actions: Option<PathBuf>,
    /// Fly a controller instead of replaying voltages.
    #[arg(long, value_enum)]
    pub controller: Option<SimController>,
    /// Start velocity, world frame (z up), m/s: X,Y,Z. Disables the random kick.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub init_velocity: Option<V3>,
    /// Start body rates, rad/s: X,Y,Z. Disables the random kick.
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub init_rates: Option<V3>,
    /// Seed of the random start kick (used unless an initial state is given).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Most control steps to run (default: the whole episode, or every row of --actions).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Write the CSV here instead of standard output.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Arguments of `wac eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Trained models: run folders or checkpoint files.
    #[arg(value_name = "MODEL")]
    pub models: Vec<PathBuf>,
    /// Add the nominal PID as a baseline.
    #[arg(long)]
    pub pid: bool,
    /// Episodes per model (default: eval.episodes).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Control steps per episode (default: eval.steps).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Master seed of the evaluation episodes (default: eval.seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Disturbance: nominal, gust, impulse, payload, weak-motor or sensor-noise
    /// (default: eval.scenario; parameters in [eval.*]).
    #[arg(long, value_parser = |s: &str| s.parse::<Scenario>())]
    pub scenario: Option<Scenario>,
    /// Write report.md, report.json, figures/ and eval.mcap into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Arguments of `wac report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Run folders written by `wac train`.
    #[arg(value_name = "RUN_DIR", required = true)]
    pub runs: Vec<PathBuf>,
    /// Write report.md, summary.json and figures/ into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Arguments of `wac experiment`.
#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// A configuration overlay with an `[experiment]` section (or a preset name).
    #[arg(value_name = "FILE.toml")]
    pub file: Option<PathBuf>,
    /// Runs at a time (default: experiment.jobs; 0: every core).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// The experiment folder (default: experiment.out, else `experiments/<name>-<time>/`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Summarise these run folders (or folders of them) made anywhere, instead of training.
    #[arg(long, value_name = "DIR", num_args = 1.., conflicts_with = "resume")]
    pub merge: Vec<PathBuf>,
    /// Continue the interrupted experiment in DIR with its own experiment.toml.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["file", "set"])]
    pub resume: Option<PathBuf>,
    /// Override one key, e.g. `--set experiment.seeds=3` (repeatable; applied last).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// No progress lines.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Parse `X,Y,Z` into a vector.
pub fn parse_vec3(s: &str) -> std::result::Result<V3, String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "`{s}`: expected three comma-separated numbers X,Y,Z"
        ));
    }
    let mut v = [0.0; 3];
    for (k, p) in parts.iter().enumerate() {
        let x: f64 = p
            .parse()
            .map_err(|_| format!("`{s}`: `{p}` is not a number"))?;
        if !x.is_finite() {
            return Err(format!("`{s}`: `{p}` is not finite"));
        }
        v[k] = x;
    }
    Ok(V3::from(v))
}

/// Parse the process arguments and run.
pub fn run() -> Result<ExitCode> {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            // clap formats its own help and usage errors.
            let _ = e.print();
            return Ok(ExitCode::from(code));
        }
    };
    dispatch(cli)
}

/// Run one parsed command line.
pub fn dispatch(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Train(a) => cmd_train(a),
        Command::Sim(a) => cmd_sim(a),
        Command::Eval(a) => cmd_eval(a),
        Command::Report(a) => cmd_report(a),
        Command::Experiment(a) => cmd_experiment(a),
    }
}

fn cmd_experiment(a: ExperimentArgs) -> Result<ExitCode> {
    use crate::experiment;
    let cfg = ConfigArgs {
        config: a.file.clone(),
        set: a.set.clone(),
    };
    let stem = a.file.as_ref().and_then(|f| f.file_stem());
    let opts = experiment::ExperimentOptions {
        exe: std::env::current_exe().map_err(|e| Error::io("the wac binary", e))?,
        jobs: a.jobs,
        out: a.out.clone(),
        default_name: stem.map_or(
            if a.merge.is_empty() {
                "default"
            } else {
                "merge"
            }
            .to_string(),
            |s| s.to_string_lossy().into_owned(),
        ),
        root: PathBuf::from("experiments"),
        quiet: a.quiet,
    };
    let outcome = match (&a.resume, a.merge.is_empty()) {
        (Some(dir), _) => experiment::resume(dir, &opts)?,
        (None, false) if a.file.is_none() && a.set.is_empty() => {
            experiment::merge(None, &a.merge, &opts)?
        }
        (None, false) => experiment::merge(Some(&cfg.build(&[])?), &a.merge, &opts)?,
        (None, true) => experiment::run(&cfg.build(&[])?, &opts)?,
    };
    println!("summary: {}", outcome.dir.join("summary.md").display());
    if outcome.interrupted {
        return Ok(ExitCode::from(130));
    }
    if outcome.failed > 0 {
        eprintln!("wac: {} runs failed (see summary.md, Runs)", outcome.failed);
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_report(a: ReportArgs) -> Result<ExitCode> {
    let config = a.cfg.build(&[])?;
    let runs = report::load_runs(&a.runs)?;
    let fraction = config.eval.success_fraction;
    let summaries: Vec<_> = runs
        .iter()
        .map(|r| report::summarize(r, fraction))
        .collect();
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    let io = |e| Error::io("standard output", e);
    write!(w, "{}", report::table(&summaries)).map_err(io)?;
    if let Some(dir) = &a.out {
        let files = report::write(dir, &runs, fraction)?;
        writeln!(w, "wrote {} files into {}", files.len(), dir.display()).map_err(io)?;
    }
    w.flush().map_err(io)?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_eval(a: EvalArgs) -> Result<ExitCode> {
    let config = a.cfg.build(&[])?;
    let defaults = eval::EvalOptions::from_config(&config);
    let opts = eval::EvalOptions {
        episodes: a.episodes.unwrap_or(defaults.episodes),
        steps: a.steps.unwrap_or(defaults.steps),
        seed: a.seed.unwrap_or(defaults.seed),
        scenario: a.scenario.unwrap_or(defaults.scenario),
    };
    opts.check(&config)?;
    let mut models: Vec<Box<dyn Policy>> = Vec::new();
    if a.pid {
        models.push(Box::new(PidPolicy::nominal(&config)));
    }
    for path in &a.models {
        models.push(crate::train::checkpoint::load_policy(path)?);
    }
    if models.is_empty() {
        return Err(Error::Input("give MODEL paths or --pid".into()));
    }
    let report = eval::evaluate_models(&config, &mut models, &opts)?;
    let stdout = std::io::stdout();
    let mut w = stdout.lock();
    let io = |e| Error::io("standard output", e);
    write!(w, "{}", eval::output::table(&report)).map_err(io)?;
    if let Some(dir) = &a.out {
        let written = eval::write_report(dir, &report)?;
        writeln!(
            w,
            "wrote {} files into {}",
            written.files.len(),
            dir.display()
        )
        .map_err(io)?;
    }
    w.flush().map_err(io)?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_train(a: TrainArgs) -> Result<ExitCode> {
    let config = match &a.resume {
        Some(dir) => {
            // A resumed run keeps its own configuration; only the total steps may change.
            if a.cfg.config.is_some()
                || !a.cfg.set.is_empty()
                || a.algo.is_some()
                || a.seed.is_some()
            {
                return Err(Error::Input(
                    "--resume continues a run with its own config.toml; only --steps may be given with it".into(),
                ));
            }
            let mut b = ConfigBuilder::new();
            b.overlay_file(&dir.join("config.toml"))?;
            if let Some(n) = a.steps {
                b.set(&format!("train.steps={n}"))?;
            }
            b.build()?
        }
        None => {
            let mut cfg = a.cfg.clone();
            if let Some(algo) = a.algo {
                let name = match algo {
                    AlgoArg::Wac => "wac",
                    AlgoArg::Ddpg => "ddpg",
                    AlgoArg::Qac => "qac",
                };
                cfg.set.push(format!("train.algo={name}"));
            }
            if let Some(seed) = a.seed {
                cfg.set.push(format!("train.seed={seed}"));
            }
            if let Some(n) = a.steps {
                cfg.set.push(format!("train.steps={n}"));
            }
            cfg.build(&[])?
        }
    };
    let opts = crate::train::TrainOptions {
        out: a.out.clone(),
        resume: a.resume.clone(),
        quiet: a.quiet,
        runs_root: PathBuf::from("runs"),
    };
    let outcome = crate::train::train(&config, &opts)?;
    let s = &outcome.summary;
    let dir = outcome.run_dir.display();
    println!(
        "{} seed {}: {} steps, {} episodes ({} crashed), {:.1} s, {:.0} steps/s, {:.0} us per update",
        s.algo,
        s.seed,
        s.steps,
        s.episodes,
        s.crashes,
        s.wall_seconds,
        s.steps_per_second,
        s.update_mean_us
    );
    match &s.first_success {
        Some(f) => println!(
            "hover success first held at step {} ({:.1} s, {} episodes)",
            f.step, f.wall_seconds, f.episodes
        ),
        None => println!("hover success was not reached in {} steps", s.steps),
    }
    if s.interrupted {
        println!("interrupted: checkpoint saved; continue with `wac train --resume {dir}`");
        return Ok(ExitCode::from(130));
    }
    println!("run folder: {dir}");
    if !a.no_report {
        let mut models = vec![
            crate::train::checkpoint::load_policy(&outcome.run_dir)?,
            Box::new(PidPolicy::nominal(&config)) as Box<dyn Policy>,
        ];
        let opts = eval::EvalOptions::from_config(&config);
        let report = eval::evaluate_models(&config, &mut models, &opts)?;
        println!(
            "\nhover report: the best checkpoint beside the nominal PID, {} held-out episodes",
            opts.episodes
        );
        print!("{}", eval::output::table(&report));
        eval::write_report(&outcome.run_dir.join("report"), &report)?;
        println!(
            "report written to {}",
            outcome.run_dir.join("report").display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_sim(a: SimArgs) -> Result<ExitCode> {
    let config = a.cfg.build(&[])?;
    let driver = match (&a.actions, a.controller) {
        (Some(path), _) => simtool::Driver::Actions(simtool::read_actions_csv(path)?),
        (None, Some(SimController::Pid)) => simtool::Driver::Pid,
        (None, None) => {
            return Err(Error::Input(
                "give --actions FILE.csv or --controller pid".into(),
            ));
        }
    };
    let init = match (a.init_velocity, a.init_rates) {
        (None, None) => None,
        (v, w) => Some((v.unwrap_or_else(V3::zeros), w.unwrap_or_else(V3::zeros))),
    };
    let run = simtool::SimRun {
        driver,
        init,
        seed: a.seed,
        steps: a.steps,
    };
    match &a.out {
        Some(path) => {
            // Write to a temporary file, then rename: a failed run never leaves half a file.
            let tmp = path.with_extension("csv.tmp");
            let f = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
            let mut w = BufWriter::new(f);
            simtool::run(&config, &run, &mut w)?;
            w.flush().map_err(|e| Error::io(&tmp, e))?;
            drop(w);
            std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))?;
        }
        None => {
            let stdout = std::io::stdout();
            let mut w = BufWriter::new(stdout.lock());
            simtool::run(&config, &run, &mut w)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
