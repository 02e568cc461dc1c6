//! `[wac]`: the watcher, its blend schedule lambda(k, t) and the behaviour-cloning term.

use serde::{Deserialize, Serialize};

use super::Validator;

/// Shape of a decay.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Decay {
    /// No decay (weight 1).
    None,
    /// Linear to zero.
    Linear,
    /// Exponential.
    Exponential,
}

/// What the behaviour-cloning term does once the watcher is withdrawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BcAfterWithdrawal {
    /// Off: from the withdrawal on WAC learns as DDPG exactly.
    Off,
    /// Kept on the stored transitions: those collected before the withdrawal carry their
    /// lambda > 0 and keep pulling the actor towards the watcher until they leave the buffer.
    Stored,
}

/// The watcher and its blend (docs/method.md §5). Used only by `algo = "wac"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WacConfig {
    /// Blend weight of the watcher at the start of training and of each episode.
    pub lambda0: f64,
    /// g(k): decay over training, to zero at `withdraw_step` (linear, exponential, none).
    pub training_decay: Decay,
    /// h(t): decay within an episode (linear: 1 - t/T; exponential: exp(-t/episode_tau); none).
    pub episode_decay: Decay,
    /// Time constant of the exponential within-episode decay, steps.
    pub episode_tau: f64,
    /// K_w: global step from which the watcher is withdrawn (never evaluated again).
    pub withdraw_step: u64,
    /// Also withdraw the watcher as soon as an evaluation meets hover success.
    pub withdraw_on_success: bool,
    /// Gains from the gain network (false: fixed nominal gains, an ablation).
    pub gain_net: bool,
    /// Half-width of the gain multipliers: m = 1 + range tanh(o), in (1 - range, 1 + range).
    pub multiplier_range: f64,
    /// Fine-tune the gain network online through the critic while lambda > 0.
    pub finetune: bool,
    /// Learning rate of the fine-tuning (Adam).
    pub finetune_lr: f64,
    /// Weight of the behaviour-cloning term lambda |mu(s) - a_W|^2 in the actor loss (0: off).
    pub bc_weight: f64,
    /// The behaviour-cloning term after the withdrawal: "off" (DDPG exactly) or "stored".
    pub bc_after_withdrawal: BcAfterWithdrawal,
    /// The teacher that stays: each sample's behaviour-cloning weight is max(lambda, bc_floor),
    /// and with bc_floor > 0 the watcher keeps computing (never executing) its action for every
    /// step, after the withdrawal too, so every stored transition carries a_W (0: off).
    pub bc_floor: f64,
}

impl WacConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.range("wac.lambda0", self.lambda0, 0.0, 1.0);
        v.positive("wac.episode_tau", self.episode_tau);
        v.check(
            "wac.withdraw_step",
            self.withdraw_step,
            self.withdraw_step >= 1,
            "must be at least 1",
        );
        v.check(
            "wac.multiplier_range",
            self.multiplier_range,
            self.multiplier_range >= 0.0 && self.multiplier_range < 1.0,
            "must be in [0, 1) so every gain stays positive",
        );
        v.learning_rate("wac.finetune_lr", self.finetune_lr);
        v.nonneg("wac.bc_weight", self.bc_weight);
        v.range("wac.bc_floor", self.bc_floor, 0.0, 1.0);
    }
}
