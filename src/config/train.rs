//! `[train]`: the learning algorithm, the training loop's schedule and the learner's
//! hyperparameters.

use serde::{Deserialize, Serialize};

use super::Validator;
use super::validate::{NAME_RULE, is_name};

/// The learning algorithm (also the values of `wac train --algo`, hence `clap::ValueEnum`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Actor-critic on Q without target networks.
    Qac,
    /// Deep deterministic policy gradient (target networks, soft updates).
    Ddpg,
    /// DDPG plus the PID watcher and the scheduled blend.
    Wac,
    /// TD3: DDPG with twin critics, target policy smoothing and the actor delay.
    Td3,
}

impl Algo {
    /// The lower-case name (`qac`, `ddpg`, `wac`, `td3`).
    pub fn name(self) -> &'static str {
        match self {
            Algo::Qac => "qac",
            Algo::Ddpg => "ddpg",
            Algo::Wac => "wac",
            Algo::Td3 => "td3",
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Which checkpoints log the replay buffer (append the transitions since the last logged
/// checkpoint to `checkpoints/replay/`), so that a resume from them is exact.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplayCheckpoint {
    /// Only on an interruption and at the end: a resume after SIGKILL refills from empty.
    Exit,
    /// Every checkpoint (the default): a resume is exact after any crash.
    Always,
    /// Never: a resume refills the buffer from empty.
    Never,
}

/// The training loop and the learner's hyperparameters (docs/method.md §7).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Learning algorithm.
    pub algo: Algo,
    /// Master seed: every random stream of the run derives from it.
    pub seed: u64,
    /// Total environment steps.
    pub steps: u64,
    /// No gradient updates until the replay buffer holds this many transitions.
    pub learning_starts: u64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Replay capacity, transitions.
    pub buffer_capacity: usize,
    /// Discount factor.
    pub gamma: f64,
    /// Soft target update rate (DDPG, WAC, TD3).
    pub tau: f64,
    /// Actor learning rate (Adam).
    pub actor_lr: f64,
    /// Critic learning rate (Adam).
    pub critic_lr: f64,
    /// Factor applied to rewards before they enter replay.
    pub reward_scale: f64,
    /// Environment steps between rounds of gradient updates.
    pub update_every: u64,
    /// Gradient updates per round.
    pub updates_per_round: u32,
    /// The actor delay: the actor (and, with targets, the soft target update) steps once
    /// every this many critic updates (TD3's policy delay, which TD3 normally runs at 2: the
    /// `td3` preset; 1: after every critic update).
    pub actor_every: u32,
    /// Treat the time limit as terminal in the TD target (PARL parity); default bootstraps.
    pub timeout_is_terminal: bool,
    /// Uniform-random actions during warm-up instead of the behaviour policy.
    pub random_warmup: bool,
    /// Environment steps between evaluations (and checkpoints).
    pub eval_every: u64,
    /// Evaluation episodes (deterministic actor alone, fixed seeds).
    pub eval_episodes: usize,
    /// Seed of the evaluation episodes (distinct from the training streams).
    pub eval_seed: u64,
    /// Stop early once this many consecutive evaluations meet hover success (0: never).
    pub stop_after_successes: u32,
    /// Seconds between plain progress lines when stdout is not a terminal.
    pub progress_seconds: f64,
    /// When checkpoints carry the replay buffer.
    pub checkpoint_replay: ReplayCheckpoint,
    /// Name of the run's variant (an ablation), recorded in `config.toml`; `wac experiment
    /// --merge` groups runs by it (empty: by algorithm).
    pub label: String,
    /// Per-episode airframe randomisation: each training episode perturbs each airframe
    /// parameter by 1 +- U(lo, hi) (`crate::perturb`; [0, 0]: off). The watcher, the action map
    /// and the evaluations keep the nominal airframe.
    pub perturb: [f64; 2],
    /// Learner-side reward shaping (`[train.shaping]`): added to the task's reward before
    /// `reward_scale`, for what replay stores only; the task's reward (and every report) is
    /// unchanged.
    pub shaping: ShapingConfig,
    /// Per-episode training disturbances (`[train.randomize]`).
    pub randomize: RandomizeConfig,
}

/// Per-episode training disturbances: each training episode flies one of `scenarios`, the
/// `wac eval` scenarios with the parameters of their `[eval.*]` tables, drawn uniformly from
/// (seed, "randomize", episode index) (empty: every episode nominal, off).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomizeConfig {
    /// The scenarios drawn from, each equally likely (list one twice to weigh it double).
    pub scenarios: Vec<super::Scenario>,
}

/// Learner-side reward shaping terms, per step (all 0: the task's reward exactly).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapingConfig {
    /// Weight of -|p_xy|, the horizontal distance from the target, per metre.
    pub horizontal: f64,
    /// Weight of -|a_t - a_(t-1)|^2, the squared change of the normalised action (from an
    /// episode's second step on).
    pub action_rate: f64,
}

impl TrainConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        super::eval::check_perturb(v, "train.perturb", self.perturb);
        v.nonneg("train.shaping.horizontal", self.shaping.horizontal);
        v.nonneg("train.shaping.action_rate", self.shaping.action_rate);
        v.check(
            "train.steps",
            self.steps,
            self.steps >= 1,
            "must be at least 1",
        );
        v.check(
            "train.batch_size",
            self.batch_size,
            self.batch_size >= 1,
            "must be at least 1",
        );
        v.check(
            "train.buffer_capacity",
            self.buffer_capacity,
            self.buffer_capacity >= self.batch_size,
            format!("must be at least train.batch_size ({})", self.batch_size),
        );
        v.check(
            "train.learning_starts",
            self.learning_starts,
            self.learning_starts >= self.batch_size as u64,
            format!(
                "must be at least train.batch_size ({}) so the first batch can be drawn",
                self.batch_size
            ),
        );
        v.range("train.gamma", self.gamma, 0.0, 1.0);
        v.check(
            "train.tau",
            self.tau,
            self.tau > 0.0 && self.tau <= 1.0,
            "must be in (0, 1]",
        );
        v.learning_rate("train.actor_lr", self.actor_lr);
        v.learning_rate("train.critic_lr", self.critic_lr);
        v.positive("train.reward_scale", self.reward_scale);
        v.check(
            "train.update_every",
            self.update_every,
            self.update_every >= 1,
            "must be at least 1",
        );
        v.check(
            "train.updates_per_round",
            self.updates_per_round,
            self.updates_per_round >= 1,
            "must be at least 1",
        );
        v.check(
            "train.actor_every",
            self.actor_every,
            self.actor_every >= 1,
            "must be at least 1",
        );
        v.check(
            "train.eval_every",
            self.eval_every,
            self.eval_every >= 1,
            "must be at least 1",
        );
        v.check(
            "train.eval_episodes",
            self.eval_episodes,
            self.eval_episodes >= 1,
            "must be at least 1",
        );
        v.positive("train.progress_seconds", self.progress_seconds);
        v.check(
            "train.label",
            format!("\"{}\"", self.label),
            self.label.is_empty() || is_name(&self.label),
            NAME_RULE,
        );
    }
}
