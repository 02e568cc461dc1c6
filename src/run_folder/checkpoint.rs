//! Checkpoints: everything needed to evaluate a trained policy, or to resume training exactly,
//! even after the process was killed at any instant.
//!
//! A checkpoint folder holds:
//!
//! * `model.safetensors`: every network (actor, critic, their targets, the watcher's gain net)
//!   and every Adam state, with metadata naming the format, its version, the algorithm, the step
//!   and the resolved configuration (so the file alone is enough to fly the actor);
//! * `state.json`: the loop's state (counters, the episode in progress with the whole simulated
//!   vehicle, motor delay line included ([`SimState`]), every random stream, the noise and
//!   watcher state, the best evaluation so far, the `learn.csv` accumulators, the byte length
//!   of every CSV log, how much of the replay buffer is logged), with a CRC-32 of its text, and
//!   every field range-checked on load ([`check_state`]);
//! * `config.toml`: the resolved configuration.
//!
//! A run folder keeps two, `checkpoints/latest` and `checkpoints/best`, and the replay buffer as
//! a log of segments, `checkpoints/replay/<from>-<to>.safetensors`: each checkpoint appends the
//! transitions pushed since the one before (written and fsync'd before the checkpoint commits),
//! and segments wholly overwritten in the ring are removed, so the buffer is never rewritten
//! whole.
//!
//! [`commit`] writes a checkpoint as one unit: the segment, then `.latest.new/` (and
//! `.best.new/`) staged and synced, then the marker `checkpoints/COMMIT` (written atomically: the
//! commit point), then each staged folder renamed into place, then the marker removed. After a
//! crash, [`recover`] (run at the next start, under the folder's lock) rolls a marked commit
//! forward or drops an unmarked one, and removes every leftover: staged folders, the old
//! folders a rename moved aside, temporaries, segments the committed state does not know. So
//! `best` and `latest` never disagree, and nothing a crash leaves keeps a disk full.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::{Config, ConfigBuilder};
use crate::error::{Error, Result};
use crate::fsio;
use crate::nn::{Mlp, Network, Real, TensorSet};
use crate::policy::{ActorPolicy, Policy};
use crate::rl::learner::EpisodeState;
use crate::rl::replay::Replay;
use crate::seeding::{self, Rng};
use crate::sim::{Consts, M3, Quadrotor, State, V3};

/// The checkpoint format's name, in `model.safetensors` metadata.
pub const FORMAT: &str = "wac-checkpoint";
/// The checkpoint format's version.
pub const VERSION: u32 = 1;

/// The networks and optimisers of a checkpoint folder.
pub const MODEL_FILE: &str = "model.safetensors";
/// The loop's state of a checkpoint folder.
pub const STATE_FILE: &str = "state.json";
/// The version of `state.json` (2: checksummed, with the replay log and the log lengths).
pub const STATE_VERSION: u32 = 2;
/// The commit marker in `checkpoints/`: present from the commit point until every staged
/// folder is in place.
pub const COMMIT_FILE: &str = "COMMIT";
/// The replay segment log in `checkpoints/`.
pub const REPLAY_DIR: &str = "replay";
/// The names of the two checkpoint folders, in the order a commit puts them in place.
const SLOTS: [&str; 2] = ["latest", "best"];

/// The simulated vehicle's state, as plain arrays: the rigid body, the rotors (for a throttle
/// airframe their lagged commands) and the commands still in the motor delay line.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SimState {
    /// Position, world, m.
    pub p: [f64; 3],
    /// Velocity, world, m/s.
    pub v: [f64; 3],
    /// Body rates, rad/s.
    pub omega: [f64; 3],
    /// Body-to-world matrix, column-major.
    pub r: [f64; 9],
    /// Its inverse, column-major.
    pub b: [f64; 9],
    /// Rotor speeds, rad/s; for a throttle airframe, the delivered (lagged) commands in [0, 1].
    pub rotor: [f64; 4],
    /// Power of the last sub-step, W.
    pub power: f64,
    /// The motor commands of the past control steps the throttle model's delay still reads,
    /// the last first ([`Quadrotor::motor_delay`]: ceil(delay / sub-steps per control step) of
    /// them, none without a delay). Absent in checkpoints of older versions, which did not
    /// save it: [`check_state`] accepts those only for an airframe without a delay.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_delay: Option<Vec<[f64; 4]>>,
}

impl From<&Quadrotor> for SimState {
    fn from(q: &Quadrotor) -> Self {
        let s = &q.state;
        let m = |m: &M3| -> [f64; 9] { std::array::from_fn(|i| m.as_slice()[i]) };
        SimState {
            p: s.p.into(),
            v: s.v.into(),
            omega: s.omega.into(),
            r: m(&s.r),
            b: m(&s.b),
            rotor: s.rotor,
            power: s.power,
            motor_delay: Some(q.motor_delay()),
        }
    }
}

impl SimState {
    /// Put the vehicle `q`, of the checkpoint's airframe, back in this state: the rigid body,
    /// the rotors and the motor delay line (empty for an older checkpoint without one).
    pub fn restore(&self, q: &mut Quadrotor) -> Result<()> {
        q.state = State::from(self);
        q.set_motor_delay(self.motor_delay.as_deref().unwrap_or_default())
            .map_err(|e| Error::Model(format!("the checkpoint's episode in progress: {e}")))
    }
}

impl From<&SimState> for State {
    fn from(s: &SimState) -> Self {
        State {
            p: V3::from(s.p),
            v: V3::from(s.v),
            omega: V3::from(s.omega),
            r: M3::from_column_slice(&s.r),
            b: M3::from_column_slice(&s.b),
            rotor: s.rotor,
            power: s.power,
        }
    }
}

/// The episode in progress when the checkpoint was taken.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// Steps taken in it.
    pub t: usize,
    /// Return so far.
    pub ret: f64,
    /// Sum of the blend weights so far.
    pub lambda_sum: f64,
    /// The simulator state.
    pub sim: SimState,
    /// The current network observation.
    pub obs: Vec<f64>,
    /// The observation builder's state (integrals, previous action; empty in older
    /// checkpoints: zeros).
    #[serde(default)]
    pub builder: Vec<f64>,
}

/// An evaluation's score, for choosing the best checkpoint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Score {
    /// Global step of the evaluation.
    pub step: u64,
    /// It met hover success.
    pub hover_success: bool,
    /// Crashed evaluation episodes.
    pub crashes: usize,
    /// Fraction of steady-window steps in the band.
    pub time_in_band: f64,
    /// Mean return.
    pub return_mean: f64,
}

impl Score {
    /// Is this score better than `other`? Hover success first, then fewer crashes, then more
    /// time in band, then a higher return.
    pub fn better_than(&self, other: &Score) -> bool {
        let key = |s: &Score| (s.hover_success, -(s.crashes as i64));
        match key(self).cmp(&key(other)) {
            std::cmp::Ordering::Greater => true,
            std::cmp::Ordering::Less => false,
            std::cmp::Ordering::Equal => {
                (self.time_in_band, self.return_mean) > (other.time_in_band, other.return_mean)
            }
        }
    }
}

/// When hover success first held.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FirstSuccess {
    /// Global step of the evaluation.
    pub step: u64,
    /// Training wall time at that evaluation, s.
    pub wall_seconds: f64,
    /// Training episodes finished by then.
    pub episodes: u64,
}

/// The byte length of each CSV log at a checkpoint (a resume cuts the logs back to it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LogBytes {
    /// `episodes.csv`.
    pub episodes: u64,
    /// `evals.csv`.
    pub evals: u64,
    /// `learn.csv`.
    pub learn: u64,
    /// `timing.csv`.
    pub timing: u64,
}

/// What `learn.csv`'s next row is accumulating (saved so a resumed run writes the same rows).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LearnWindow {
    /// Steps in the window.
    pub steps: u64,
    /// Sum of the blend weights.
    pub lambda_sum: f64,
    /// Steps with the watcher active.
    pub lambda_active: u64,
    /// Sums of the watcher's gain multipliers over the active steps.
    pub mult_sum: Vec<f64>,
    /// The last update's losses and means: critic, actor, behaviour cloning, Q, y, Q(s, mu(s)).
    pub last_update: [f64; 6],
    /// The last update's mean watcher Q, if a fine-tuning step ran.
    pub watcher_q: Option<f64>,
    /// Decision time in the window, us (for `summary.json`).
    pub decision_us_sum: f64,
    /// Decisions in the window.
    pub decisions: u64,
}

/// The training loop's state (`state.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// `crc32:XXXXXXXX`, the CRC-32 of the file's text with these 8 digits as zeros (filled in
    /// when written, checked when read).
    #[serde(default)]
    pub checksum: String,
    /// [`FORMAT`].
    pub format: String,
    /// [`STATE_VERSION`].
    pub version: u32,
    /// Algorithm name.
    pub algo: String,
    /// Master seed.
    pub seed: u64,
    /// Environment steps taken.
    pub global_step: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Crashed episodes.
    pub crashes: u64,
    /// The episode in progress, if any.
    pub episode: Option<Episode>,
    /// Learner state of the episode (noise, watcher integrators, withdrawal).
    pub learner: EpisodeState,
    /// Random stream of the training start kicks.
    pub rng_kick: Rng,
    /// Random stream of exploration (noise, warm-up actions).
    pub rng_act: Rng,
    /// Random stream of replay sampling.
    pub rng_learn: Rng,
    /// Gradient updates made.
    pub updates: u64,
    /// Total time of the updates, us.
    pub update_us_total: f64,
    /// Total time of the decisions, us.
    pub decision_us_total: f64,
    /// Decisions timed.
    pub decisions: u64,
    /// Evaluations made.
    pub evaluations: u64,
    /// Evaluations that met hover success.
    pub successful_evaluations: u64,
    /// Training wall time so far, s.
    pub wall_seconds: f64,
    /// Best evaluation so far.
    pub best: Option<Score>,
    /// Evaluations in a row that met hover success.
    pub consecutive_successes: u32,
    /// When hover success first held.
    pub first_success: Option<FirstSuccess>,
    /// Global step at which the replay buffer started filling (0; or the step of a resume
    /// that had to refill it from empty).
    pub replay_start: u64,
    /// Transitions of the buffer (counted from `replay_start`) already in the segment log.
    pub replay_logged: u64,
    /// The CSV logs' byte lengths.
    pub logs: LogBytes,
    /// `learn.csv`'s accumulators.
    pub window: LearnWindow,
    /// Threads the updates ran on (`--threads`): another count rounds the weight gradients
    /// otherwise, so a resume keeps it unless told. 0: not recorded (before 2026-12-24, when
    /// every count gave one thread's numbers).
    #[serde(default)]
    pub threads: usize,
}

impl TrainState {
    /// The state of a new run of `config`: nothing done yet, the learner's episode state as
    /// given, and every random stream of the loop derived from the master seed.
    pub fn new(config: &Config, learner: EpisodeState) -> TrainState {
        let t = &config.train;
        TrainState {
            checksum: String::new(),
            format: FORMAT.into(),
            version: STATE_VERSION,
            algo: t.algo.name().into(),
            seed: t.seed,
            global_step: 0,
            episodes: 0,
            crashes: 0,
            episode: None,
            learner,
            rng_kick: seeding::stream(t.seed, "train-kick"),
            rng_act: seeding::stream(t.seed, "act"),
            rng_learn: seeding::stream(t.seed, "learn"),
            updates: 0,
            update_us_total: 0.0,
            decision_us_total: 0.0,
            decisions: 0,
            evaluations: 0,
            successful_evaluations: 0,
            wall_seconds: 0.0,
            best: None,
            consecutive_successes: 0,
            first_success: None,
            replay_start: 0,
            replay_logged: 0,
            logs: LogBytes::default(),
            window: LearnWindow::default(),
            threads: 0,
        }
    }

    /// Transitions pushed into the replay buffer since it started.
    pub fn replay_pushed(&self) -> u64 {
        self.global_step.saturating_sub(self.replay_start)
    }

    /// Is the whole replay buffer in the segment log (an exact resume)?
    pub fn replay_complete(&self) -> bool {
        self.replay_logged == self.replay_pushed()
    }
}

/// The model file of a checkpoint folder.
pub fn model_path(dir: &Path) -> PathBuf {
    dir.join(MODEL_FILE)
}

/// What one checkpoint writes.
pub struct Checkpoint<'a> {
    /// The resolved configuration.
    pub config: &'a Config,
    /// The loop's state.
    pub state: &'a TrainState,
    /// The networks and optimisers.
    pub model: TensorSet,
    /// Also replace `best`.
    pub best: bool,
    /// The replay transitions to append to the segment log (from [`Replay::segment`]).
    pub segment: Option<TensorSet>,
}

/// Commit a checkpoint of the run in `run` as one unit (the module's protocol). On an error
/// before the commit point everything staged is removed and the last checkpoint stays; the
/// caller holds the folder's lock.
pub fn commit(run: &super::RunFolder, c: Checkpoint<'_>) -> Result<()> {
    let root = run.checkpoints();
    fsio::ensure_dir(&root)?;
    let mut model = c.model;
    set_model_meta(&mut model, c.config, c.state)?;
    let mut slots = vec![SLOTS[0]];
    if c.best {
        slots.push(SLOTS[1]);
    }
    let mut written = Vec::new();
    let staged = (|| -> Result<()> {
        if let Some(seg) = &c.segment {
            let (from, to) = Replay::<Real>::segment_range(seg)?;
            if to > from {
                let dir = root.join(REPLAY_DIR);
                fsio::ensure_dir(&dir)?;
                let path = dir.join(segment_name(from, to));
                written.push(path.clone());
                seg.save(&path)?;
            }
        }
        for slot in &slots {
            let dir = staged_dir(&root, slot);
            written.push(dir.clone());
            write_folder(&dir, c.config, c.state, &model)?;
        }
        fsio::write_atomic_str(
            &root.join(COMMIT_FILE),
            &format!("{}\n", c.state.global_step),
        )
    })();
    if let Err(e) = staged {
        for p in written {
            let _ = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
        }
        return Err(e);
    }
    roll_forward(&root)?;
    prune_segments(run, c.state)
}

/// Put every staged folder in place and remove the commit marker (idempotent).
fn roll_forward(root: &Path) -> Result<()> {
    for slot in SLOTS {
        fsio::replace_dir(&staged_dir(root, slot), &root.join(slot))?;
    }
    let marker = root.join(COMMIT_FILE);
    std::fs::remove_file(&marker).map_err(|e| Error::io(&marker, e))?;
    fsio::sync_dir(root);
    Ok(())
}

/// Finish or undo a checkpoint commit a crash interrupted, and remove every leftover of one
/// (see the module doc). Returns what it did, for the terminal (empty: nothing to do).
pub fn recover(run: &super::RunFolder) -> Result<Vec<String>> {
    let root = run.checkpoints();
    let mut done = Vec::new();
    let removed = fsio::remove_tmp_files(run.path())?;
    if removed > 0 {
        done.push(format!("removed {removed} unfinished file(s)"));
    }
    if !root.is_dir() {
        return Ok(done);
    }
    if root.join(COMMIT_FILE).is_file() {
        roll_forward(&root)?;
        done.push("finished the interrupted checkpoint commit".into());
    }
    let mut stale = 0;
    for e in std::fs::read_dir(&root)
        .map_err(|e| Error::io(&root, e))?
        .flatten()
    {
        let name = e.file_name().to_string_lossy().into_owned();
        // Staged or moved-aside folders (`.latest.new`, `.best.old`, and the `.latest.new<pid>`
        // and `latest.tmp<pid>` of older versions) and temporaries.
        let leftover = (name.starts_with('.') && SLOTS.iter().any(|s| name[1..].starts_with(s)))
            || fsio::is_tmp_name(&name);
        if leftover {
            let p = e.path();
            let r = if p.is_dir() {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            r.map_err(|err| Error::io(&p, err))?;
            stale += 1;
        }
    }
    for dir in [
        run.latest(),
        run.best(),
        root.join(REPLAY_DIR),
        root.clone(),
    ] {
        stale += fsio::remove_tmp_files(&dir)?;
    }
    if stale > 0 {
        done.push(format!(
            "removed {stale} leftover(s) of an interrupted checkpoint"
        ));
    }
    Ok(done)
}

/// `.<slot>.new`, where a commit stages a checkpoint folder.
fn staged_dir(root: &Path, slot: &str) -> PathBuf {
    root.join(format!(".{slot}.new"))
}

/// A segment's file name: its first and one-past-last transition numbers.
fn segment_name(from: u64, to: u64) -> String {
    format!("{from:012}-{to:012}.safetensors")
}

/// The segment files of the log, as (from, to, path), sorted by `from`.
fn segments(run: &super::RunFolder) -> Result<Vec<(u64, u64, PathBuf)>> {
    let dir = run.checkpoints().join(REPLAY_DIR);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Ok(Vec::new());
    };
    let mut v = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let parsed = name.strip_suffix(".safetensors").and_then(|n| {
            let (a, b) = n.split_once('-')?;
            Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?))
        });
        if let Some((from, to)) = parsed {
            v.push((from, to, e.path()));
        }
    }
    v.sort();
    Ok(v)
}

/// Remove the segments the state `st` does not need: wholly overwritten in the ring, or
/// beyond what it logged (written by a commit that never happened).
pub fn prune_segments(run: &super::RunFolder, st: &TrainState) -> Result<()> {
    let capacity = capacity_of(run)?;
    let pushed = st.replay_pushed();
    let need_from = pushed - pushed.min(capacity);
    for (_, to, path) in segments(run)? {
        // Beyond what the state logged (a commit that never happened), or wholly overwritten.
        if to > st.replay_logged || to <= need_from {
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
    }
    Ok(())
}

/// Remove every segment (a resume that refills the buffer from empty starts a new log).
pub fn clear_segments(run: &super::RunFolder) -> Result<()> {
    for (_, _, path) in segments(run)? {
        std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
    }
    Ok(())
}

/// The replay capacity of the run (from its `config.toml`).
fn capacity_of(run: &super::RunFolder) -> Result<u64> {
    Ok(run.read_config()?.train.buffer_capacity.max(1) as u64)
}

/// The replay buffer of the state `st`, rebuilt from the segment log; `None` if the state's
/// buffer is not wholly logged (a checkpoint of `train.checkpoint_replay = "exit"` or
/// `"never"`).
pub fn load_replay(
    run: &super::RunFolder,
    st: &TrainState,
    capacity: usize,
) -> Result<Option<Replay<Real>>> {
    if !st.replay_complete() {
        return Ok(None);
    }
    let pushed = st.replay_pushed();
    let need_from = pushed - pushed.min(capacity.max(1) as u64);
    let mut sets = Vec::new();
    for (_, to, path) in segments(run)? {
        if to > need_from && to <= pushed {
            sets.push(TensorSet::load(&path)?);
        }
    }
    Replay::from_segments(capacity, pushed, &sets)
        .map(Some)
        .map_err(|e| {
            Error::Model(format!(
                "{}: {e}",
                run.checkpoints().join(REPLAY_DIR).display()
            ))
        })
}

/// Name the format, version, algorithm, step and configuration in the model's metadata.
fn set_model_meta(model: &mut TensorSet, config: &Config, state: &TrainState) -> Result<()> {
    model.set_meta("checkpoint_format", FORMAT);
    model.set_meta("checkpoint_version", VERSION.to_string());
    model.set_meta("algo", state.algo.clone());
    model.set_meta("global_step", state.global_step.to_string());
    model.set_meta("config_toml", config.to_toml()?);
    Ok(())
}

/// Write a checkpoint folder at `dir` (a new folder; every file synced).
fn write_folder(dir: &Path, config: &Config, state: &TrainState, model: &TensorSet) -> Result<()> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    fsio::ensure_dir(dir)?;
    model.save(&model_path(dir))?;
    fsio::write_atomic_str(&dir.join(STATE_FILE), &state_text(state)?)?;
    fsio::write_atomic_str(&dir.join(super::CONFIG_FILE), &config.to_toml()?)
}

/// Write a checkpoint folder at `dir` atomically (built beside it, then swapped in), without a
/// run folder around it (tests, tools).
pub fn save(dir: &Path, config: &Config, state: &TrainState, mut model: TensorSet) -> Result<()> {
    let parent = dir
        .parent()
        .ok_or_else(|| Error::Other(format!("{}: no parent folder", dir.display())))?;
    fsio::ensure_dir(parent)?;
    set_model_meta(&mut model, config, state)?;
    let name = dir.file_name().unwrap_or_default().to_string_lossy();
    let staging = parent.join(format!(".{name}.new"));
    write_folder(&staging, config, state, &model)?;
    fsio::replace_dir(&staging, dir)
}

/// The placeholder of the checksum while it is computed.
const CRC_BLANK: &str = "crc32:00000000";
/// The checksum's key as written.
const CRC_KEY: &str = "\"checksum\": \"";

/// `state.json`'s text, checksummed.
pub fn state_text(state: &TrainState) -> Result<String> {
    let mut st = state.clone();
    st.checksum = CRC_BLANK.into();
    let text = serde_json::to_string_pretty(&st)
        .map_err(|e| Error::Other(format!("{STATE_FILE}: cannot serialise: {e}")))?
        + "\n";
    let crc = crc32fast::hash(text.as_bytes());
    Ok(text.replacen(CRC_BLANK, &format!("crc32:{crc:08x}"), 1))
}

/// Parse `state.json`'s text (named `path` in messages): the checksum must match and the
/// format be this one.
pub fn parse_state(text: &str, path: &Path) -> Result<TrainState> {
    let bad = |what: String| Error::Model(format!("{}: {what}", path.display()));
    let at = text
        .find(CRC_KEY)
        .map(|i| i + CRC_KEY.len())
        .filter(|&i| text.get(i..i + CRC_BLANK.len()).is_some())
        .ok_or_else(|| bad("no checksum; written by an older wac, or edited".into()))?;
    let stored = &text[at..at + CRC_BLANK.len()];
    let blanked = format!(
        "{}{CRC_BLANK}{}",
        &text[..at],
        &text[at + CRC_BLANK.len()..]
    );
    let want = format!("crc32:{:08x}", crc32fast::hash(blanked.as_bytes()));
    if stored != want {
        return Err(bad(format!(
            "checksum {stored} does not match the contents ({want}): the file was edited or is damaged"
        )));
    }
    let s: TrainState = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    if s.format != FORMAT || s.version != STATE_VERSION {
        return Err(bad(format!(
            "format {} version {}; this wac resumes {FORMAT} version {STATE_VERSION}",
            s.format, s.version
        )));
    }
    Ok(s)
}

/// The thread count the run in `run_dir` was trained on, from its latest checkpoint (the
/// default `--threads` of a resume): 1 for a checkpoint written before the count was recorded
/// (every count then gave one thread's numbers); `None` if the checkpoint cannot be read (the
/// resume itself reports that).
pub fn recorded_threads(run_dir: &Path) -> Option<usize> {
    let latest = run_dir.join("checkpoints").join("latest");
    load_state(&latest).ok().map(|s| s.threads.max(1))
}

/// Load the training state of a checkpoint folder (checksum and format checked; see
/// [`check_state`] for the ranges).
pub fn load_state(dir: &Path) -> Result<TrainState> {
    let path = dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    parse_state(&text, &path)
}

/// Check every field of the state `s` (read from `path`) against the weights it was saved with
/// (`model`, with the configuration `saved` it carries) and the configuration `config` it is to
/// continue with: a one-line error naming the first field out of range.
pub fn check_state(
    s: &TrainState,
    path: &Path,
    model: &TensorSet,
    saved: &Config,
    config: &Config,
) -> Result<()> {
    let fail = |what: String| {
        Err(Error::Model(format!(
            "{}: {what}; the file was edited or is damaged",
            path.display()
        )))
    };
    let finite = |x: f64| x.is_finite();
    let nonneg = |x: f64| x.is_finite() && x >= 0.0;
    let weights_algo = model.meta("algo").unwrap_or("");
    if s.algo != weights_algo {
        return fail(format!(
            "algo = \"{}\" but the weights are of `{weights_algo}`",
            s.algo
        ));
    }
    if s.algo != config.train.algo.name() {
        return fail(format!(
            "algo = \"{}\" but the run's configuration trains `{}`",
            s.algo, config.train.algo
        ));
    }
    if s.seed != config.train.seed {
        return fail(format!(
            "seed = {} but the run's configuration has train.seed = {}",
            s.seed, config.train.seed
        ));
    }
    let g = s.global_step;
    let weights_step = model.meta("global_step").unwrap_or("");
    if weights_step != g.to_string() {
        return fail(format!(
            "global_step = {g} but the weights were saved at step {weights_step}"
        ));
    }
    let t = &saved.train;
    if g > t.steps {
        return fail(format!(
            "global_step = {g} exceeds the {} steps the checkpoint's run was set to",
            t.steps
        ));
    }
    let checks: [(&str, u64, u64); 8] = [
        ("episodes", s.episodes, g),
        ("crashes", s.crashes, s.episodes),
        (
            "updates",
            s.updates,
            g / t.update_every.max(1) * t.updates_per_round as u64,
        ),
        ("decisions", s.decisions, g),
        ("evaluations", s.evaluations, g),
        (
            "successful_evaluations",
            s.successful_evaluations,
            s.evaluations,
        ),
        (
            "consecutive_successes",
            u64::from(s.consecutive_successes),
            s.successful_evaluations,
        ),
        ("replay_start", s.replay_start, g),
    ];
    for (name, value, most) in checks {
        if value > most {
            return fail(format!("{name} = {value} exceeds {most}"));
        }
    }
    if s.replay_logged > s.replay_pushed() {
        return fail(format!(
            "replay_logged = {} exceeds the {} transitions pushed",
            s.replay_logged,
            s.replay_pushed()
        ));
    }
    for (name, x) in [
        ("wall_seconds", s.wall_seconds),
        ("update_us_total", s.update_us_total),
        ("decision_us_total", s.decision_us_total),
        ("window.decision_us_sum", s.window.decision_us_sum),
    ] {
        if !nonneg(x) {
            return fail(format!("{name} = {x} is not a finite time >= 0"));
        }
    }
    if let Some(f) = s.first_success
        && (f.step > g || f.episodes > s.episodes || !nonneg(f.wall_seconds))
    {
        return fail(format!(
            "first_success (step {}, episodes {}, {} s) lies beyond the run",
            f.step, f.episodes, f.wall_seconds
        ));
    }
    if let Some(b) = s.best
        && (b.step > g || !(0.0..=1.0).contains(&b.time_in_band) || !finite(b.return_mean))
    {
        return fail(format!(
            "best (step {}, time in band {}, return {}) is out of range",
            b.step, b.time_in_band, b.return_mean
        ));
    }
    let Some(e) = &s.episode else {
        return fail("no episode in progress".into());
    };
    let sim = &e.sim;
    let sim_finite = [
        &sim.p[..],
        &sim.v,
        &sim.omega,
        &sim.r,
        &sim.b,
        &sim.rotor,
        &[sim.power],
    ]
    .iter()
    .all(|xs| xs.iter().all(|x| x.is_finite()));
    if e.t >= config.task.episode_steps
        || !finite(e.ret)
        || !(0.0..=e.t as f64 + 1e-9).contains(&e.lambda_sum)
        || e.obs.len() != crate::observation::layout_dim(config.observation.layout)
        || !e.obs.iter().all(|x| x.is_finite())
        || !sim_finite
    {
        return fail(format!(
            "the episode in progress (step {}, return {}, {} observations) is out of range",
            e.t,
            e.ret,
            e.obs.len()
        ));
    }
    let reads = Consts::new(&config.airframe).delay_steps();
    match &sim.motor_delay {
        // A checkpoint of an older wac: without a delay there is nothing to restore.
        None if reads == 0 => {}
        None => {
            return Err(Error::Model(format!(
                "{}: the episode in progress has no motor delay line (written by an older wac, which did not save it), but airframe.throttle.delay = {} s reads the last {reads} motor commands: it cannot be resumed exactly; train the run again with --out",
                path.display(),
                config.airframe.throttle.delay
            )));
        }
        Some(past) if past.len() != reads || !past.iter().flatten().all(|x| x.is_finite()) => {
            return fail(format!(
                "the episode's motor delay line ({} commands) is not the last {reads} finite commands airframe.throttle.delay reads",
                past.len()
            ));
        }
        Some(_) => {}
    }
    let l = &s.learner;
    if !l.noise.iter().chain(&l.integ).all(|x| x.is_finite()) {
        return fail("the learner's noise or integrators are not finite".into());
    }
    let w = &s.window;
    if w.steps > g
        || w.lambda_active > w.steps
        || w.decisions > g
        || !(0.0..=w.steps as f64 + 1e-9).contains(&w.lambda_sum)
        || !(w.mult_sum.is_empty() || w.mult_sum.len() == crate::pid::N_ADJUSTABLE)
        || !w
            .mult_sum
            .iter()
            .chain(&w.last_update)
            .all(|x| x.is_finite())
        || !w.watcher_q.is_none_or(finite)
    {
        return fail(format!(
            "the learn.csv window ({} steps, lambda sum {}) is out of range",
            w.steps, w.lambda_sum
        ));
    }
    Ok(())
}

/// Find the weights file behind `path`: the file itself (a weights file of any name), or
/// the `model.safetensors` of a checkpoint folder or of a run folder's checkpoint
/// ([`resolve`]).
pub fn resolve_model(path: &Path) -> Result<PathBuf> {
    if path.is_file() {
        return Ok(path.to_path_buf());
    }
    resolve(path).map(|dir| model_path(&dir))
}

/// Find the checkpoint folder behind `path`: a checkpoint folder itself, a run folder (its
/// `checkpoints/best`, else `checkpoints/latest`), or the folder of a weights file.
pub fn resolve(path: &Path) -> Result<PathBuf> {
    if path.is_file() {
        return path
            .parent()
            .map(Path::to_path_buf)
            .ok_or_else(|| Error::Model(format!("{}: no folder", path.display())));
    }
    if model_path(path).is_file() {
        return Ok(path.to_path_buf());
    }
    let run = super::RunFolder::at(path);
    for d in [run.best(), run.latest()] {
        if model_path(&d).is_file() {
            return Ok(d);
        }
    }
    Err(Error::Model(format!(
        "{}: not a checkpoint (no model.safetensors) nor a run folder with checkpoints/best or checkpoints/latest",
        path.display()
    )))
}

/// Load and check `model.safetensors` of a checkpoint folder, with the configuration it
/// carries.
pub fn load_model(dir: &Path) -> Result<(TensorSet, Config)> {
    load_model_file(&model_path(dir))
}

/// Load and check a weights file (any name), with the configuration it carries.
pub fn load_model_file(path: &Path) -> Result<(TensorSet, Config)> {
    let set = TensorSet::load(path)?;
    let format = set.require_meta("checkpoint_format")?;
    if format != FORMAT {
        return Err(Error::Model(format!(
            "{}: format `{format}`, expected `{FORMAT}`",
            path.display()
        )));
    }
    let version = set.require_meta("checkpoint_version")?;
    if version != VERSION.to_string() {
        return Err(Error::Model(format!(
            "{}: checkpoint format version {version}; this wac reads version {VERSION}",
            path.display()
        )));
    }
    let text = set.require_meta("config_toml")?;
    let mut b = ConfigBuilder::new();
    b.overlay_str(text, &format!("{} (config)", path.display()))?;
    let config = b.build()?;
    Ok((set, config))
}

/// The actor of a checkpoint (for evaluation and flight), with the checkpoint's configuration.
pub fn load_actor(path: &Path) -> Result<(Mlp<Real>, Config, PathBuf)> {
    let dir = resolve(path)?;
    let (set, config) = load_model_file(&resolve_model(path)?)?;
    let actor = Mlp::<Real>::load_from(&set, "actor")?;
    Ok((actor, config, dir))
}

/// A trained policy from a checkpoint folder, a run folder (its best checkpoint) or a
/// `model.safetensors` file: the deterministic actor with the checkpoint's own action map.
/// Its name is the run folder's name (or the file's).
pub fn load_policy(path: &Path) -> Result<Box<dyn Policy>> {
    Ok(load_policy_and_config(path)?.0)
}

/// [`load_policy`], with the configuration the policy was trained with.
pub fn load_policy_and_config(path: &Path) -> Result<(Box<dyn Policy>, Config)> {
    let (actor, config, dir) = load_actor(path)?;
    let name = policy_name(path, &dir);
    let policy = ActorPolicy::new(&actor, &config, &name)?;
    Ok((Box::new(policy), config))
}

/// A trained policy to fly with the flight configuration `flight`: [`load_policy`], refused
/// unless the flight's `[task]`, `[airframe]` and `[observation]` are those the policy was
/// trained with (its observation and its action map depend on them).
pub fn load_policy_for(path: &Path, flight: &Config) -> Result<Box<dyn Policy>> {
    let (policy, trained) = load_policy_and_config(path)?;
    for (section, same) in [
        ("task", trained.task == flight.task),
        ("airframe", trained.airframe == flight.airframe),
        ("observation", trained.observation == flight.observation),
    ] {
        if !same {
            return Err(Error::Config(format!(
                "{}: the policy was trained with another [{section}] section than this flight's configuration; fly it with the [{section}] of its config.toml",
                path.display()
            )));
        }
    }
    Ok(policy)
}

/// A short label for a model path: the run folder's name, with `/latest` for a latest
/// checkpoint.
fn policy_name(path: &Path, dir: &Path) -> String {
    let leaf = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned());
    let ckpt = leaf(dir).unwrap_or_default();
    let run = dir.parent().and_then(Path::parent).and_then(leaf);
    match (ckpt.as_str(), run) {
        ("best", Some(r)) => r,
        ("latest", Some(r)) => format!("{r}/latest"),
        _ => leaf(path).unwrap_or_else(|| "model".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigBuilder;
    use crate::rl::make_learner;

    /// A checkpoint of an untrained learner of `config` in `dir`.
    fn checkpoint_of(config: &Config, dir: &Path) {
        let learner = make_learner(config, &mut seeding::stream(0, "init")).unwrap();
        let mut model = TensorSet::new();
        learner.save_to(&mut model).unwrap();
        let state = TrainState::new(config, learner.episode_state());
        save(dir, config, &state, model).unwrap();
    }

    #[test]
    fn a_policy_flies_only_with_the_task_airframe_and_observation_it_was_trained_with() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("ckpt");
        let trained = Config::embedded();
        checkpoint_of(&trained, &dir);
        assert!(load_policy_for(&dir, &trained).is_ok());
        // Other flight keys are the flight's business.
        let mut b = ConfigBuilder::new();
        b.set("fly.tilt_kill_deg=70").unwrap();
        assert!(load_policy_for(&dir, &b.build().unwrap()).is_ok());
        for (set, section) in [
            ("airframe.mass=0.6", "[airframe]"),
            ("task.band=0.3", "[task]"),
            ("observation.layout=rlschool", "[observation]"),
        ] {
            let mut b = ConfigBuilder::new();
            b.set(set).unwrap();
            let e = load_policy_for(&dir, &b.build().unwrap())
                .err()
                .expect("refused")
                .to_string();
            assert!(
                e.contains(&format!("trained with another {section} section")),
                "{set}: {e}"
            );
        }
    }
}
