//! Checkpoints: everything needed to evaluate a trained policy, or to resume training exactly.
//!
//! A checkpoint is a folder, written whole and swapped into place atomically:
//!
//! * `model.safetensors`: every network (actor, critic, their targets, the watcher's gain net)
//!   and every Adam state, with metadata naming the format, its version, the algorithm, the step
//!   and the resolved configuration (so the file alone is enough to fly the actor);
//! * `state.json`: the loop's state (counters, the episode in progress, every random stream, the
//!   noise and watcher state, the best evaluation so far, the format version);
//! * `config.toml`: the resolved configuration;
//! * `replay.safetensors` (optional): the replay buffer, for an exact resumption.
//!
//! A run folder keeps two, `checkpoints/latest` and `checkpoints/best` ([`super::RunFolder`]).
//!
//! Touches [`crate::nn::TensorSet`], [`crate::fsio`], [`crate::rl`] and [`crate::config`].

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
use crate::sim::{M3, State, V3};

/// The checkpoint format's name, in `model.safetensors` metadata.
pub const FORMAT: &str = "wac-checkpoint";
/// The checkpoint format's version.
pub const VERSION: u32 = 1;

/// The networks and optimisers of a checkpoint folder.
pub const MODEL_FILE: &str = "model.safetensors";
/// The loop's state of a checkpoint folder.
pub const STATE_FILE: &str = "state.json";
/// The replay buffer of a checkpoint folder (optional).
pub const REPLAY_FILE: &str = "replay.safetensors";

/// The simulator state, as plain arrays.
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
    /// Rotor speeds, rad/s.
    pub rotor: [f64; 4],
    /// Power of the last sub-step, W.
    pub power: f64,
}

impl From<&State> for SimState {
    fn from(s: &State) -> Self {
        let m = |m: &M3| -> [f64; 9] { std::array::from_fn(|i| m.as_slice()[i]) };
        SimState {
            p: s.p.into(),
            v: s.v.into(),
            omega: s.omega.into(),
            r: m(&s.r),
            b: m(&s.b),
            rotor: s.rotor,
            power: s.power,
        }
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

/// The training loop's state (`state.json`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainState {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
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
    /// Whether `replay.safetensors` was written with this checkpoint.
    pub replay_saved: bool,
}

impl TrainState {
    /// The state of a new run of `config`: nothing done yet, the learner's episode state as
    /// given, and every random stream of the loop derived from the master seed.
    pub fn new(config: &Config, learner: EpisodeState) -> TrainState {
        let t = &config.train;
        TrainState {
            format: FORMAT.into(),
            version: VERSION,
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
            replay_saved: false,
        }
    }
}

/// The model file of a checkpoint folder.
pub fn model_path(dir: &Path) -> PathBuf {
    dir.join(MODEL_FILE)
}

/// Write a checkpoint folder at `dir` atomically (built beside it, then swapped in).
pub fn save(
    dir: &Path,
    config: &Config,
    state: &TrainState,
    mut model: TensorSet,
    replay: Option<TensorSet>,
) -> Result<()> {
    let parent = dir
        .parent()
        .ok_or_else(|| Error::Other(format!("{}: no parent folder", dir.display())))?;
    crate::fsio::ensure_dir(parent)?;
    let name = dir.file_name().unwrap_or_default().to_string_lossy();
    let staging = parent.join(format!(".{name}.new{}", std::process::id()));
    if staging.exists() {
        std::fs::remove_dir_all(&staging).map_err(|e| Error::io(&staging, e))?;
    }
    crate::fsio::ensure_dir(&staging)?;
    let config_text = config.to_toml()?;
    model.set_meta("checkpoint_format", FORMAT);
    model.set_meta("checkpoint_version", VERSION.to_string());
    model.set_meta("algo", state.algo.clone());
    model.set_meta("global_step", state.global_step.to_string());
    model.set_meta("config_toml", config_text.clone());
    model.save(&model_path(&staging))?;
    if let Some(r) = replay {
        r.save(&staging.join(REPLAY_FILE))?;
    }
    fsio::write_json(&staging.join(STATE_FILE), state)?;
    fsio::write_atomic_str(&staging.join(super::CONFIG_FILE), &config_text)?;
    fsio::replace_dir(&staging, dir)
}

/// Find the checkpoint folder behind `path`: a checkpoint folder itself, a run folder (its
/// `checkpoints/best`, else `checkpoints/latest`), or a `model.safetensors` file.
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
    let path = model_path(dir);
    let set = TensorSet::load(&path)?;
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

/// Load the training state of a checkpoint folder.
pub fn load_state(dir: &Path) -> Result<TrainState> {
    let path = dir.join(STATE_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let s: TrainState = serde_json::from_str(&text)
        .map_err(|e| Error::Model(format!("{}: {e}", path.display())))?;
    if s.format != FORMAT || s.version != VERSION {
        return Err(Error::Model(format!(
            "{}: format {} version {}; this wac reads {FORMAT} version {VERSION}",
            path.display(),
            s.format,
            s.version
        )));
    }
    Ok(s)
}

/// The replay buffer saved with a checkpoint folder, holding at most `capacity` transitions.
pub fn load_replay(dir: &Path, capacity: usize) -> Result<Replay<Real>> {
    let set = TensorSet::load(&dir.join(REPLAY_FILE))?;
    Replay::load_from(&set, capacity)
}

/// The actor of a checkpoint (for evaluation and flight), with the checkpoint's configuration.
pub fn load_actor(path: &Path) -> Result<(Mlp<Real>, Config, PathBuf)> {
    let dir = resolve(path)?;
    let (set, config) = load_model(&dir)?;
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
        save(dir, config, &state, model, None).unwrap();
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
            ("observation.layout=extended", "[observation]"),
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
