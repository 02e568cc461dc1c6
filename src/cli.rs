//! The command line: clap definitions and the one dispatch `match`.
//!
//! Commands are thin: each parses its arguments, builds the validated [`Config`], calls one
//! library function and prints. Doc comments here are the `--help` text.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::config::{Algo, Config, ConfigBuilder, Scenario};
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
    /// Run the quadrotor simulator: replay motor voltages or fly the nominal PID, CSV out
    /// (state and applied motor commands per step).
    Sim(SimArgs),
    /// Fly models on the same seeded hover episodes; a side-by-side table, and with --out a
    /// report (report.md, report.json, SVG figures, an MCAP log for Foxglove).
    Eval(EvalArgs),
    /// Training figures and a summary table of run folders (episodes.csv, evals.csv, ...),
    /// or the hover report of a flight log (FLIGHT.mcap of wac fly or wac sitl).
    Report(ReportArgs),
    /// Train every algorithm and ablation on several seeds (child processes, --jobs at a
    /// time), evaluate every final policy on the same episodes, and write summary.md,
    /// summary.json and figures with bootstrap confidence intervals (EXPERIMENTS.md).
    Experiment(ExperimentArgs),
    /// Fly a policy over WACL v1 (UDP): POSE in, MOTORS out, every failsafe; Ctrl-C releases.
    Fly(FlyArgs),
    /// The simulated vehicle of WACL v1: POSE at 100 Hz, the training simulator, a flight
    /// controller that holds, lands and stops, fault injection; ends with a hover report.
    Sitl(SitlArgs),
    /// Send one operator command to wac fly and print the STATUS that answers it
    /// (exit code 0 done, 1 refused, 3 no STATUS).
    Cmd(CmdArgs),
    /// Find the PID gains of an airframe: the paper's gains carried over by the linearised
    /// loops, then a deterministic coordinate search on the hover task's return (seeded
    /// episodes); prints a [pid] table for the airframe file (docs/airframes.md).
    Tune(TuneArgs),
    /// fly + sitl + ENGAGE on loopback in one process, ending with the hover report
    /// (exit code 0 for a hover of the engaged policy without failsafe; 1 otherwise).
    Demo(DemoArgs),
}

/// Configuration layers shared by every command.
#[derive(Debug, Args, Clone, Default)]
pub struct ConfigArgs {
    /// A TOML file overriding the built-in defaults (only the keys it sets change), or the
    /// name of a built-in preset: wac, ddpg, qac, paper, teacher, classic, td3.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// An airframe: a built-in preset (crazyflie, iris; docs/airframes.md) or a TOML file
    /// with an [airframe] table. Applied before --config.
    #[arg(long, value_name = "NAME|FILE.toml")]
    pub airframe: Option<PathBuf>,
    /// Override one key, e.g. `--set airframe.mass=0.6` (repeatable; applied last).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl ConfigArgs {
    /// Build and validate the configuration: defaults, then the file (or preset), then the
    /// `--set` overrides.
    pub fn build(&self) -> Result<Config> {
        self.build_with(&[])
    }

    /// [`ConfigArgs::build`] with a command's own flags applied last (they are the most
    /// specific); an error about a flag's value names the flag.
    pub fn build_with(&self, flags: &[KeyFlag]) -> Result<Config> {
        let mut b = ConfigBuilder::new();
        if let Some(path) = &self.airframe {
            match crate::config::airframe_preset(&path.to_string_lossy()) {
                Some(text) if !path.exists() => {
                    b.overlay_str(text, &format!("airframe {}", path.display()))?;
                }
                _ if path.exists() => {
                    b.overlay_file(path)?;
                }
                _ => {
                    let known: Vec<&str> =
                        crate::config::AIRFRAMES.iter().map(|(n, _)| *n).collect();
                    return Err(crate::Error::Config(format!(
                        "--airframe {}: no such file and no built-in airframe of that name (built-in: {})",
                        path.display(),
                        known.join(", ")
                    )));
                }
            }
        }
        if let Some(path) = &self.config {
            match crate::config::preset(&path.to_string_lossy()) {
                Some(text) if !path.exists() => {
                    b.overlay_str(text, &format!("preset {}", path.display()))?;
                }
                _ if path.exists() => {
                    b.overlay_file(path)?;
                }
                _ => {
                    let known: Vec<&str> = crate::config::PRESETS.iter().map(|(n, _)| *n).collect();
                    return Err(crate::Error::Config(format!(
                        "--config {}: no such file and no built-in preset of that name (built-in: {})",
                        path.display(),
                        known.join(", ")
                    )));
                }
            }
        }
        for s in &self.set {
            b.set(s)?;
        }
        for f in flags {
            f.apply(&mut b)?;
        }
        b.build()
    }
}

/// A command-line flag that stands for one configuration key, such as `--bind` for
/// `fly.bind`: its value goes into the builder typed, and an error names the flag as typed
/// (`--bind localhost:1: fly.bind = "localhost:1": must be a socket address IP:PORT`).
#[derive(Clone, Debug)]
pub struct KeyFlag {
    origin: String,
    key: &'static str,
    value: toml::Value,
}

impl KeyFlag {
    /// `flag value` sets `key` to the text `value`.
    pub fn text(flag: &str, key: &'static str, value: &str) -> Self {
        KeyFlag {
            origin: format!("{flag} {value}"),
            key,
            value: toml::Value::String(value.to_string()),
        }
    }

    /// Each `flag value` sets one entry of the list `key` (the list replaces the configured
    /// one).
    pub fn list(flag: &str, key: &'static str, values: &[String]) -> Self {
        let typed: Vec<String> = values.iter().map(|v| format!("{flag} {v}")).collect();
        KeyFlag {
            origin: typed.join(" "),
            key,
            value: toml::Value::Array(values.iter().cloned().map(toml::Value::String).collect()),
        }
    }

    /// `flag n` sets the whole number `key`.
    pub fn int(flag: &str, key: &'static str, n: u64) -> Result<Self> {
        let origin = format!("{flag} {n}");
        let n = i64::try_from(n)
            .map_err(|_| Error::Config(format!("{origin}: must be at most {}", i64::MAX)))?;
        Ok(KeyFlag {
            origin,
            key,
            value: toml::Value::Integer(n),
        })
    }

    fn apply(&self, b: &mut ConfigBuilder) -> Result<()> {
        b.set_value(self.key, self.value.clone(), &self.origin)?;
        Ok(())
    }
}

/// A number that must be finite and above 0 (a command-line value).
fn positive(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("`{s}` is not a finite number above 0")),
    }
}

/// A number that must be finite and at least 0 (a command-line value).
fn nonneg(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("`{s}` is not a finite number at least 0")),
    }
}

/// Arguments of `wac train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Learning algorithm (default: train.algo of the configuration, `wac`).
    #[arg(long, value_enum)]
    pub algo: Option<Algo>,
    /// Master seed (default: train.seed).
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Total environment steps (default: train.steps). With --resume, may extend the run.
    #[arg(long, allow_negative_numbers = true)]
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
    /// Threads that share each training update (default: the available cores; on a resume,
    /// the run's own count). The same count gives the same bits; another count rounds the
    /// gradients otherwise (docs/method.md §2.2).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=256))]
    pub threads: Option<u32>,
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
    #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
    pub seed: u64,
    /// Most control steps to run (default: the whole episode, or every row of --actions). A
    /// run ends at the episode limit (task.episode_steps) or a crash, and says so.
    #[arg(long, allow_negative_numbers = true)]
    pub steps: Option<usize>,
    /// Write the CSV here instead of standard output (`-`: standard output; a FIFO or device
    /// is written in place, a regular file replaced atomically).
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
    #[arg(long, allow_negative_numbers = true)]
    pub episodes: Option<usize>,
    /// Control steps per episode (default: eval.steps).
    #[arg(long, allow_negative_numbers = true)]
    pub steps: Option<usize>,
    /// Master seed of the evaluation episodes (default: eval.seed).
    #[arg(long, allow_negative_numbers = true)]
    pub seed: Option<u64>,
    /// Disturbance: nominal, gust, impulse, payload, weak-motor or sensor-noise
    /// (default: eval.scenario; parameters in [eval.*]).
    #[arg(long, value_parser = |s: &str| s.parse::<Scenario>())]
    pub scenario: Option<Scenario>,
    /// Fly models trained on another airframe than this configuration's (otherwise refused):
    /// each motor command goes through the normalised command u in [0, 1] of its training
    /// airframe into this one's, as `wac fly` would send it to PX4 (docs/airframes.md).
    #[arg(long)]
    pub foreign_airframe: bool,
    /// Write report.md, report.json, figures/ and eval.mcap into this directory.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Arguments of `wac report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Run folders written by `wac train`, or flight logs (.mcap) of `wac fly` or `wac sitl`.
    #[arg(value_name = "RUN_DIR|FLIGHT.mcap", required = true)]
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
    #[arg(long, allow_negative_numbers = true)]
    pub jobs: Option<usize>,
    /// Threads of each run (default: the available cores / the runs at a time, at least 1).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=256))]
    pub threads: Option<u32>,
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

/// What `wac fly` and `wac demo` fly (`wac demo`: the PID unless told).
#[derive(Debug, Args, Clone)]
#[group(multiple = false)]
pub struct PolicyArgs {
    /// A trained checkpoint (or run folder) to fly.
    #[arg(long, value_name = "CKPT")]
    pub policy: Option<PathBuf>,
    /// Fly a built-in controller instead (pid: the nominal PID).
    #[arg(long, value_enum)]
    pub controller: Option<SimController>,
}

impl PolicyArgs {
    /// Build the policy (a checkpoint must have been trained with this flight's task and
    /// airframe: [`crate::run_folder::checkpoint::load_policy_for`]).
    pub fn load(&self, config: &Config) -> Result<Box<dyn Policy>> {
        match &self.policy {
            Some(p) => crate::run_folder::checkpoint::load_policy_for(p, config),
            None => Ok(Box::new(PidPolicy::nominal(config))),
        }
    }
}

/// `--link`: which vehicle link the flight loop (and the simulated vehicle) speaks.
#[derive(Clone, Debug, Default, Args)]
pub struct LinkArgs {
    /// The vehicle link (fly.link): wacl (WACL v1, UDP) or px4 (PX4 uXRCE-DDS, [px4]).
    #[arg(long, value_name = "wacl|px4", value_parser = ["wacl", "px4"])]
    pub link: Option<String>,
}

impl LinkArgs {
    /// `--link` as a typed override of fly.link.
    fn flags(&self) -> Vec<KeyFlag> {
        self.link
            .iter()
            .map(|l| KeyFlag::text("--link", "fly.link", l))
            .collect()
    }
}

/// Arguments of `wac fly`.
#[derive(Debug, Args)]
pub struct FlyArgs {
    #[command(flatten)]
    pub what: PolicyArgs,
    /// The UDP address to bind (fly.bind).
    #[arg(long, value_name = "IP:PORT")]
    pub bind: Option<String>,
    /// The vehicle: MOTORS go here, POSE only from its IP (fly.vehicle).
    #[arg(long, value_name = "IP:PORT")]
    pub vehicle: Option<String>,
    /// An IP allowed to send COMMAND (repeatable; replaces fly.operators).
    #[arg(long = "operator", value_name = "IP")]
    pub operators: Vec<String>,
    /// Write the flight log (Foxglove MCAP) here (`-`: standard output, and the summary goes
    /// to standard error; a FIFO or device is written in place).
    #[arg(long, value_name = "FILE.mcap")]
    pub log: Option<PathBuf>,
    /// The hover target of every ENGAGE, world NED, m (default: the position at ENGAGE).
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3, allow_hyphen_values = true)]
    pub target: Option<V3>,
    #[command(flatten)]
    pub link: LinkArgs,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

impl FlyArgs {
    /// The flight's configuration: the layers of [`ConfigArgs`], then `--bind`, `--vehicle`,
    /// `--operator`.
    pub fn config(&self) -> Result<Config> {
        let mut flags = self.link.flags();
        if let Some(b) = &self.bind {
            flags.push(KeyFlag::text("--bind", "fly.bind", b));
        }
        if let Some(v) = &self.vehicle {
            flags.push(KeyFlag::text("--vehicle", "fly.vehicle", v));
        }
        if !self.operators.is_empty() {
            flags.push(KeyFlag::list(
                "--operator",
                "fly.operators",
                &self.operators,
            ));
        }
        self.cfg.build_with(&flags)
    }
}

/// Arguments of `wac sitl`.
#[derive(Debug, Args)]
pub struct SitlArgs {
    #[command(flatten)]
    pub link: LinkArgs,
    /// The vehicle address to bind (sitl.bind).
    #[arg(long, value_name = "IP:PORT")]
    pub bind: Option<String>,
    /// Where POSE goes: wac fly (sitl.fly).
    #[arg(long, value_name = "IP:PORT")]
    pub fly: Option<String>,
    /// Hover report window after ENGAGE, s; the run ends after it (sitl.report_duration_s).
    #[arg(long, value_name = "S", value_parser = positive, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Simulated seconds per wall second (1: real time).
    #[arg(long, default_value_t = 1.0, value_parser = positive, allow_negative_numbers = true)]
    pub pace: f64,
    /// The ground-truth log (default: sitl.mcap, in --out if given; `-`: standard output, and
    /// the report goes to standard error; a FIFO or device is written in place).
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "no_log")]
    pub log: Option<PathBuf>,
    /// Write no log.
    #[arg(long)]
    pub no_log: bool,
    /// Write report.md, report.json and figures/ here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

impl SitlArgs {
    /// The simulated vehicle's configuration: the layers of [`ConfigArgs`], then `--bind`,
    /// `--fly`.
    pub fn config(&self) -> Result<Config> {
        let mut flags = self.link.flags();
        if let Some(b) = &self.bind {
            flags.push(KeyFlag::text("--bind", "sitl.bind", b));
        }
        if let Some(f) = &self.fly {
            flags.push(KeyFlag::text("--fly", "sitl.fly", f));
        }
        self.cfg.build_with(&flags)
    }
}

/// An operator command.
#[derive(Debug, Subcommand, Clone, Copy)]
pub enum CmdAction {
    /// Hand the vehicle to the policy (if the ENGAGE checks pass).
    Engage,
    /// Hand it back to the flight controller (it holds position).
    Release,
    /// Stop the motors; latched until wac fly restarts.
    Kill,
    /// Leave FAILSAFE for IDLE.
    Reset,
    /// Set the hover target, world NED, m.
    Target {
        /// X,Y,Z (north, east, down), m.
        #[arg(value_parser = parse_vec3, allow_hyphen_values = true)]
        xyz: V3,
    },
}

/// Arguments of `wac cmd`.
#[derive(Debug, Args)]
pub struct CmdArgs {
    #[command(subcommand)]
    pub action: CmdAction,
    /// The address of wac fly.
    #[arg(
        long,
        value_name = "IP:PORT",
        default_value = "127.0.0.1:14600",
        global = true
    )]
    pub to: std::net::SocketAddr,
    /// How long to wait for STATUS, ms.
    #[arg(
        long,
        default_value_t = 500,
        global = true,
        allow_negative_numbers = true
    )]
    pub wait_ms: u64,
}

/// Arguments of `wac demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    #[command(flatten)]
    pub what: PolicyArgs,
    /// Hover report window after ENGAGE, s (sitl.report_duration_s: 20).
    #[arg(long, value_name = "S", value_parser = positive, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Simulated seconds per wall second (1: real time).
    #[arg(long, default_value_t = 1.0, value_parser = positive, allow_negative_numbers = true)]
    pub pace: f64,
    /// Wall time before the ENGAGE, s.
    #[arg(
        long,
        value_name = "S",
        default_value_t = 1.0,
        value_parser = nonneg,
        allow_negative_numbers = true
    )]
    pub engage_after: f64,
    /// Write fly.mcap, sitl.mcap, report.md, report.json and figures/ here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Fly without the push that comes a few seconds after ENGAGE (the [sitl] gust,
    /// sitl.gust_force_n for sitl.gust_s; placed by sitl.gust_at_s when that is set).
    #[arg(long)]
    pub no_push: bool,
    #[command(flatten)]
    pub link: LinkArgs,
    #[command(flatten)]
    pub cfg: ConfigArgs,
}

/// Arguments of `wac tune`.
#[derive(Debug, Args)]
pub struct TuneArgs {
    /// Episodes of the objective (kicks from seeds SEED, SEED + 1, ...).
    #[arg(long, default_value_t = 20, allow_negative_numbers = true)]
    pub episodes: u64,
    /// Seed of the first episode's kick (stream "tune-kick").
    #[arg(long, default_value_t = 1_000_000, allow_negative_numbers = true)]
    pub seed: u64,
    /// Rounds of the coordinate search (0: only the transferred gains).
    #[arg(long, default_value_t = 3, allow_negative_numbers = true)]
    pub rounds: usize,
    #[command(flatten)]
    pub cfg: ConfigArgs,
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
        Command::Fly(a) => cmd_fly(a),
        Command::Sitl(a) => cmd_sitl(a),
        Command::Cmd(a) => cmd_cmd(a),
        Command::Demo(a) => cmd_demo(a),
        Command::Tune(a) => cmd_tune(a),
    }
}

fn cmd_experiment(a: ExperimentArgs) -> Result<ExitCode> {
    use crate::experiment;
    let cfg = ConfigArgs {
        config: a.file.clone(),
        airframe: None,
        set: a.set.clone(),
    };
    let stem = a.file.as_ref().and_then(|f| f.file_stem());
    let opts = experiment::ExperimentOptions {
        exe: std::env::current_exe().map_err(|e| Error::io("the wac binary", e))?,
        jobs: a.jobs,
        threads: a.threads.map(|t| t as usize),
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
        (None, false) => experiment::merge(Some(&cfg.build()?), &a.merge, &opts)?,
        (None, true) => experiment::run(&cfg.build()?, &opts)?,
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

fn out_line(w: &mut impl Write, text: &str) -> Result<()> {
    w.write_all(text.as_bytes())
        .and_then(|()| w.flush())
        .map_err(|e| Error::io("standard output", e))
}

fn cmd_fly(a: FlyArgs) -> Result<ExitCode> {
    let config = a.config()?;
    if a.what.policy.is_none() && a.what.controller.is_none() {
        return Err(Error::Input(
            "give --policy CKPT or --controller pid".into(),
        ));
    }
    let policy = a.what.load(&config)?;
    crate::signals::install();
    let opts = crate::fly::runner::FlyOptions {
        log: a.log.clone(),
        target: a.target,
        clock: None,
    };
    let runner = crate::fly::runner::Runner::new(&config, policy, opts)?;
    let vehicle = match config.fly.link {
        crate::config::LinkKind::Wacl => config.fly.vehicle.clone(),
        crate::config::LinkKind::Px4 => format!(
            "PX4 over DDS (domain {}, namespace \"{}\", interface {})",
            config.px4.domain_id,
            config.px4.namespace,
            if config.px4.interface.is_empty() {
                "all"
            } else {
                &config.px4.interface
            }
        ),
    };
    eprintln!(
        "wac fly: bound {}, vehicle {}, operators {:?}; Ctrl-C to stop",
        runner.local_addr(),
        vehicle,
        config.fly.operators
    );
    let s = runner.run(&crate::signals::stop_requested)?;
    text_out(log_is_stdout(&a.log), &s.text())?;
    Ok(ExitCode::SUCCESS)
}

/// A log given as `-` takes standard output, so the human text goes to standard error.
fn log_is_stdout(log: &Option<PathBuf>) -> bool {
    log.as_deref().is_some_and(crate::fsio::is_stdout)
}

/// Print `text` on standard output, or on standard error when standard output carries data.
fn text_out(to_stderr: bool, text: &str) -> Result<()> {
    if to_stderr {
        out_line(&mut std::io::stderr().lock(), text)
    } else {
        out_line(&mut std::io::stdout().lock(), text)
    }
}

fn cmd_sitl(a: SitlArgs) -> Result<ExitCode> {
    let config = a.config()?;
    let to_stderr = log_is_stdout(&a.log) && !a.no_log;
    let log = match (&a.log, a.no_log, &a.out) {
        (_, true, _) => None,
        (Some(p), _, _) => Some(p.clone()),
        (None, _, Some(dir)) => {
            crate::fsio::ensure_dir(dir)?;
            Some(dir.join("sitl.mcap"))
        }
        (None, _, None) => Some(PathBuf::from("sitl.mcap")),
    };
    crate::signals::install();
    let opts = crate::fly::sitl::SitlOptions {
        window_s: a.duration,
        pace: a.pace,
        log,
        ..Default::default()
    };
    let s = if config.fly.link == crate::config::LinkKind::Px4 {
        let sitl = crate::fly::px4::sitl::Px4Sitl::new(&config, opts)?;
        eprintln!(
            "wac sitl: PX4 side over DDS (domain {}, namespace \"{}\"), armed in AUTO_LOITER; \
             waiting for offboard (wac cmd engage); Ctrl-C to stop",
            config.px4.domain_id, config.px4.namespace
        );
        sitl.run(&crate::signals::stop_requested)?
    } else {
        let sitl = crate::fly::sitl::Sitl::new(&config, opts)?;
        eprintln!(
            "wac sitl: bound {}, POSE to {}; waiting for ENGAGE (wac cmd engage); Ctrl-C to stop",
            sitl.local_addr(),
            config.sitl.fly
        );
        sitl.run(&crate::signals::stop_requested)?
    };
    let mut text = s.report.text();
    if let Some(p) = &s.px4 {
        text += &format!(
            "emulated PX4: ActuatorMotors applied {}, outside offboard {}, commands {}, \
             rejected samples {}, ends in {}\n",
            p.motors_applied,
            p.motors_outside_offboard,
            p.commands,
            p.rejected,
            crate::fly::px4::msgs::nav_state_name(p.nav_state)
        );
    }
    if let Some(dir) = &a.out {
        let files = s.report.write(dir)?;
        text += &format!("wrote {} files into {}\n", files.len(), dir.display());
    }
    if let Some(log) = &s.log {
        text += &format!("wrote {} ({} messages)\n", log.path.display(), log.messages);
    }
    text_out(to_stderr, &text)?;
    Ok(ExitCode::SUCCESS)
}

fn cmd_cmd(a: CmdArgs) -> Result<ExitCode> {
    use crate::fly::cmd;
    use crate::fly::protocol::{Cmd, Command as WaclCommand};
    let (c, param) = match a.action {
        CmdAction::Engage => (Cmd::Engage, [0.0; 3]),
        CmdAction::Release => (Cmd::Release, [0.0; 3]),
        CmdAction::Kill => (Cmd::Kill, [0.0; 3]),
        CmdAction::Reset => (Cmd::Reset, [0.0; 3]),
        CmdAction::Target { xyz } => (Cmd::SetTarget, [xyz.x, xyz.y, xyz.z].map(|v| v as f32)),
    };
    let command = WaclCommand { cmd: c, param };
    let reply = cmd::send(a.to, command, std::time::Duration::from_millis(a.wait_ms))?;
    out_line(
        &mut std::io::stdout().lock(),
        &(cmd::describe(&command, &reply) + "\n"),
    )?;
    Ok(match cmd::verdict(&command, reply.status.as_ref()) {
        cmd::Verdict::Done => ExitCode::SUCCESS,
        cmd::Verdict::Refused(_) => ExitCode::from(1),
        cmd::Verdict::NoReply => ExitCode::from(3),
    })
}

fn cmd_demo(a: DemoArgs) -> Result<ExitCode> {
    let mut config = a.cfg.build_with(&a.link.flags())?;
    if let Some(dir) = &a.out {
        crate::fsio::ensure_dir(dir)?;
    }
    crate::signals::install();
    let opts = crate::fly::demo::DemoOptions {
        window_s: a.duration,
        pace: a.pace,
        engage_after_s: a.engage_after,
        fly_log: a.out.as_ref().map(|d| d.join("fly.mcap")),
        sitl_log: a.out.as_ref().map(|d| d.join("sitl.mcap")),
    };
    let push = match crate::fly::demo::default_push_at(&config, &opts) {
        Some(at) if !a.no_push => {
            config.sitl.gust_at_s = at;
            format!(
                ", a push of {:?} N (NED) for {} s at {at} s (--no-push: none)",
                config.sitl.gust_force_n, config.sitl.gust_s
            )
        }
        _ => String::new(),
    };
    let what = a.what.clone();
    eprintln!(
        "wac demo: wac fly + wac sitl on loopback, ENGAGE after {} s, {} s report window{push}",
        a.engage_after,
        a.duration.unwrap_or(config.sitl.report_duration_s)
    );
    let r = crate::fly::demo::run(
        &config,
        move |c| what.load(c),
        &opts,
        &crate::signals::stop_requested,
    )?;
    let mut text = r.text();
    if let Some(dir) = &a.out {
        let files = r.sitl.report.write(dir)?;
        text += &format!(
            "wrote {} files, fly.mcap and sitl.mcap into {}\n",
            files.len(),
            dir.display()
        );
    }
    out_line(&mut std::io::stdout().lock(), &text)?;
    Ok(if r.sitl.report.clean_hover() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn cmd_report(a: ReportArgs) -> Result<ExitCode> {
    let config = a.cfg.build()?;
    let flights = a
        .runs
        .iter()
        .filter(|p| crate::fly::flight_report::is_mcap(p))
        .count();
    if flights > 0 {
        if flights != a.runs.len() {
            return Err(Error::Input(
                "give either run folders or flight logs (.mcap), not both".into(),
            ));
        }
        let mut text = String::new();
        for (i, path) in a.runs.iter().enumerate() {
            let r = crate::fly::flight_report::report_mcap(path, &config)?;
            text += &r.text();
            if let Some(dir) = &a.out {
                let dir = if a.runs.len() > 1 {
                    dir.join(format!("flight{i}"))
                } else {
                    dir.clone()
                };
                let files = r.write(&dir)?;
                text += &format!("wrote {} files into {}\n", files.len(), dir.display());
            }
        }
        out_line(&mut std::io::stdout().lock(), &text)?;
        return Ok(ExitCode::SUCCESS);
    }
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
    let config = a.cfg.build()?;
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
        let (policy, trained) = crate::run_folder::checkpoint::load_policy_and_config(path)?;
        let ignored = eval::ignored_keys(&config, &trained);
        if !ignored.is_empty() {
            eprintln!(
                "wac eval: {}: {} ignored: the policy flies with its own network and action map (from its weights file)",
                path.display(),
                ignored.join(", ")
            );
        }
        if trained.airframe == config.airframe {
            models.push(policy);
        } else if a.foreign_airframe {
            models.push(Box::new(crate::policy::Reframed::new(
                policy,
                &trained.airframe,
                &config.airframe,
            )));
        } else {
            return Err(Error::Config(format!(
                "{}: the policy was trained with another [airframe] section (motor model {}) than this evaluation's (motor model {}); evaluate it with the [airframe] of its config.toml, or give --foreign-airframe to fly it through the normalised motor command",
                path.display(),
                trained.airframe.motor_model.name(),
                config.airframe.motor_model.name()
            )));
        }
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
    let config = a.config()?;
    // A resume keeps the run's thread count unless told: another count gives other bits.
    let recorded = a
        .resume
        .as_deref()
        .and_then(crate::run_folder::checkpoint::recorded_threads);
    let threads = match (a.threads, recorded) {
        (Some(t), _) => t as usize,
        (None, Some(t)) => t,
        (None, None) => crate::nn::pool::available(),
    };
    if let (Some(dir), Some(r)) = (&a.resume, recorded)
        && r != threads
        && !a.quiet
    {
        eprintln!(
            "note: {} was trained on {r} thread(s); on {threads} it continues with other \
             numbers than a straight run would (docs/method.md §2.2)",
            dir.display()
        );
    }
    crate::nn::pool::set_threads(threads);
    let opts = crate::train::TrainOptions {
        out: a.out.clone(),
        resume: a.resume.clone(),
        quiet: a.quiet,
        runs_root: PathBuf::from("runs"),
    };
    let outcome = crate::train::train(&config, &opts)?;
    let dir = outcome.run_dir.display();
    let mut out = std::io::stdout().lock();
    out_line(&mut out, &outcome.text())?;
    if outcome.summary.interrupted {
        let resume =
            format!("interrupted: checkpoint saved; continue with `wac train --resume {dir}`\n");
        out_line(&mut out, &resume)?;
        return Ok(ExitCode::from(130));
    }
    out_line(&mut out, &format!("run folder: {dir}\n"))?;
    if !a.no_report {
        let r = crate::train::hover_report(&config, &outcome.run_dir)?;
        out_line(&mut out, &r.text())?;
    }
    Ok(ExitCode::SUCCESS)
}

impl TrainArgs {
    /// The run's configuration: for `--resume`, the run folder's own (only `--steps` may
    /// change it); otherwise the layers of [`ConfigArgs`], then `--algo`, `--seed`, `--steps`.
    pub fn config(&self) -> Result<Config> {
        let steps = self
            .steps
            .map(|n| KeyFlag::int("--steps", "train.steps", n))
            .transpose()?;
        if let Some(dir) = &self.resume {
            if self.cfg.config.is_some()
                || self.cfg.airframe.is_some()
                || !self.cfg.set.is_empty()
                || self.algo.is_some()
                || self.seed.is_some()
            {
                return Err(Error::Input(
                    "--resume continues a run with its own config.toml; only --steps may be given with it".into(),
                ));
            }
            let mut b = crate::run_folder::RunFolder::at(dir).config_builder()?;
            if let Some(f) = &steps {
                f.apply(&mut b)?;
            }
            return b.build();
        }
        let mut flags = Vec::new();
        if let Some(algo) = self.algo {
            flags.push(KeyFlag::text("--algo", "train.algo", algo.name()));
        }
        if let Some(seed) = self.seed {
            flags.push(KeyFlag::int("--seed", "train.seed", seed)?);
        }
        flags.extend(steps);
        self.cfg.build_with(&flags)
    }
}

fn cmd_tune(a: TuneArgs) -> Result<ExitCode> {
    use crate::tune;
    let config = a.cfg.build()?;
    let opts = tune::TuneOptions {
        episodes: a.episodes.max(1),
        seed: a.seed,
        rounds: a.rounds,
    };
    let r = tune::tune(&config, &opts);
    let line = |what: &str, s: &tune::Score| {
        format!(
            "# {what}: mean hover error {:.4} m over steps {}-{}, mean return {:.2}, {} of {} episodes crashed",
            s.error,
            tune::SETTLE_STEPS + 1,
            config.task.episode_steps,
            s.mean_return,
            s.crashes,
            opts.episodes
        )
    };
    println!(
        "# wac tune: motor model {}, {} episodes from seed {} (stream \"tune-kick\"), {} rounds, {} evaluations",
        config.airframe.motor_model.name(),
        opts.episodes,
        opts.seed,
        opts.rounds,
        r.evaluations
    );
    println!("{}", line("transferred gains", &r.start.1));
    print!(
        "{}",
        tune::pid_toml(&r.start.0)
            .replace("[pid]\n", "")
            .lines()
            .map(|l| format!("#   {l}\n"))
            .collect::<String>()
    );
    println!("{}", line("tuned gains", &r.best.1));
    print!("{}", tune::pid_toml(&r.best.0));
    Ok(ExitCode::SUCCESS)
}

fn cmd_sim(a: SimArgs) -> Result<ExitCode> {
    let config = a.cfg.build()?;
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
    // A regular file is replaced atomically (a failed run never leaves half a file); a FIFO, a
    // device or `-` is streamed to.
    let mut out = match &a.out {
        Some(path) => crate::fsio::Output::create_arg(path)?,
        None => crate::fsio::Output::stdout(),
    };
    let outcome = simtool::run(&config, &run, &mut out)?;
    out.commit()?;
    for note in outcome.notes() {
        eprintln!("wac sim: {note}");
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Command {
        let mut all = vec!["wac"];
        all.extend_from_slice(args);
        Cli::try_parse_from(all).unwrap().command
    }

    fn error(r: Result<Config>) -> String {
        r.unwrap_err().to_string()
    }

    #[test]
    fn a_bad_flag_value_is_reported_under_the_flag() {
        let Command::Fly(a) = parse(&["fly", "--controller", "pid", "--bind", "localhost:1"])
        else {
            unreachable!()
        };
        let e = error(a.config());
        assert!(
            e.contains("--bind localhost:1: fly.bind = \"localhost:1\": must be a socket address"),
            "{e}"
        );
        assert!(!e.contains("--set"), "{e}");
        let Command::Fly(a) = parse(&["fly", "--operator", "127.0.0.1", "--operator", "nope"])
        else {
            unreachable!()
        };
        let e = error(a.config());
        assert!(
            e.contains("--operator 127.0.0.1 --operator nope: fly.operators[1] = \"nope\""),
            "{e}"
        );
        let Command::Sitl(a) = parse(&["sitl", "--fly", "127.0.0.1:14601"]) else {
            unreachable!()
        };
        let e = error(a.config());
        assert!(
            e.contains(
                "--fly 127.0.0.1:14601: sitl.fly = \"127.0.0.1:14601\": must differ from sitl.bind"
            ),
            "{e}"
        );
        let Command::Train(a) = parse(&["train", "--steps", "0"]) else {
            unreachable!()
        };
        let e = error(a.config());
        assert!(
            e.contains("--steps 0: train.steps = 0: must be at least 1"),
            "{e}"
        );
        // A value with a quote in it stays the value (no TOML text in between).
        let Command::Fly(a) = parse(&["fly", "--bind", "1.2.3.4:5\"x"]) else {
            unreachable!()
        };
        assert!(error(a.config()).contains("fly.bind = \"1.2.3.4:5\"x\""));
    }

    #[test]
    fn flags_set_their_keys_after_the_set_overrides() {
        let Command::Train(a) = parse(&[
            "train",
            "--algo",
            "ddpg",
            "--seed",
            "7",
            "--set",
            "train.seed=3",
            "--set",
            "train.batch_size=64",
        ]) else {
            unreachable!()
        };
        let c = a.config().unwrap();
        assert_eq!(
            (c.train.algo, c.train.seed, c.train.batch_size),
            (Algo::Ddpg, 7, 64)
        );
        let Command::Fly(a) = parse(&[
            "fly",
            "--bind",
            "127.0.0.1:15000",
            "--vehicle",
            "127.0.0.1:15001",
            "--operator",
            "10.0.0.1",
        ]) else {
            unreachable!()
        };
        let f = a.config().unwrap().fly;
        assert_eq!(
            (f.bind.as_str(), f.vehicle.as_str(), f.operators),
            (
                "127.0.0.1:15000",
                "127.0.0.1:15001",
                vec!["10.0.0.1".to_string()]
            )
        );
    }

    #[test]
    fn algo_values_are_the_config_s() {
        for a in [Algo::Qac, Algo::Ddpg, Algo::Wac, Algo::Td3] {
            let Command::Train(t) = parse(&["train", "--algo", a.name()]) else {
                unreachable!()
            };
            assert_eq!(t.algo, Some(a));
        }
        assert!(Cli::try_parse_from(["wac", "train", "--algo", "sac"]).is_err());
    }

    #[test]
    fn pace_and_duration_must_be_positive() {
        for cmd in ["sitl", "demo"] {
            for (flag, v) in [("--pace", "0"), ("--duration", "-1"), ("--pace", "inf")] {
                let arg = format!("{flag}={v}");
                let e = Cli::try_parse_from(["wac", cmd, &arg])
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains(flag) && e.contains("not a finite number above 0"),
                    "{e}"
                );
            }
        }
        let Command::Demo(d) = parse(&["demo", "--pace", "4", "--duration", "2.5"]) else {
            unreachable!()
        };
        assert_eq!((d.pace, d.duration), (4.0, Some(2.5)));
    }

    #[test]
    fn a_negative_number_is_a_value_error_not_an_unknown_argument() {
        for args in [
            &["demo", "--duration", "-1"][..],
            &["sitl", "--duration", "-1"],
            &["sitl", "--pace", "-2.5"],
            &["demo", "--engage-after", "-1"],
            &["train", "--steps", "-1"],
            &["eval", "--episodes", "-3"],
            &["sim", "--controller", "pid", "--steps", "-5"],
        ] {
            let mut all = vec!["wac"];
            all.extend_from_slice(args);
            let e = Cli::try_parse_from(all).unwrap_err().to_string();
            assert!(!e.contains("unexpected argument"), "{args:?}: {e}");
            assert!(e.contains(args[args.len() - 2]), "{args:?}: {e}");
            assert!(e.contains("invalid value"), "{args:?}: {e}");
        }
    }

    #[test]
    fn an_unknown_preset_lists_the_presets() {
        let Command::Train(a) = parse(&["train", "--config", "papr"]) else {
            unreachable!()
        };
        let e = error(a.config());
        assert!(
            e.contains("--config papr: no such file and no built-in preset of that name (built-in: wac, ddpg, qac, paper, teacher, classic, td3, scratch)"),
            "{e}"
        );
    }

    #[test]
    fn resume_takes_only_steps() {
        let Command::Train(a) = parse(&["train", "--resume", "x", "--seed", "1"]) else {
            unreachable!()
        };
        assert!(error(a.config()).contains("only --steps may be given"));
    }
}
