//! `[network]`: the shapes of the actor, the critic and the watcher's gain network.

use serde::{Deserialize, Serialize};

use super::Validator;

/// The most hidden layers a network may have (the paper's have 2; every layer costs time in
/// every step of training and flight).
pub const MAX_HIDDEN_LAYERS: usize = 16;

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// Hyperbolic tangent.
    Tanh,
    /// Rectified linear unit.
    Relu,
}

/// How tanh is computed in the actor and the critic (`network.tanh`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TanhKind {
    /// The accurate vectorised tanh (a few units in the last place; the default).
    #[default]
    Exact,
    /// A cheaper rational approximation (worst error 3.6e-7 in f32, about 10% faster updates
    /// measured, BENCHMARKS.md): changes the numbers, so only on request. Recorded in the
    /// checkpoint's architecture (`tanh_fast`), so evaluation and flight use it too.
    Fast,
}

/// Network shapes (docs/method.md §2.2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// Actor hidden widths (16 -> ... -> 4, tanh output).
    pub actor_hidden: Vec<usize>,
    /// Critic state-branch width.
    pub critic_state: usize,
    /// Critic action-branch width.
    pub critic_action: usize,
    /// Critic joint-layer width.
    pub critic_joint: usize,
    /// Activation of every hidden layer.
    pub activation: Activation,
    /// How tanh is computed in the actor and the critic (the actor's output and any tanh
    /// hidden layer); the watcher's gain net always uses the exact one.
    #[serde(default)]
    pub tanh: TanhKind,
    /// Watcher gain-network hidden widths (16 -> ... -> 7, linear output).
    pub watcher_hidden: Vec<usize>,
}

impl NetworkConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        for (key, widths) in [
            ("network.actor_hidden", &self.actor_hidden),
            ("network.watcher_hidden", &self.watcher_hidden),
        ] {
            v.check(
                key,
                format!("{widths:?}"),
                (1..=MAX_HIDDEN_LAYERS).contains(&widths.len())
                    && widths.iter().all(|w| (1..=4096).contains(w)),
                format!("must list 1 to {MAX_HIDDEN_LAYERS} widths, each in 1..=4096"),
            );
        }
        for (key, w) in [
            ("network.critic_state", self.critic_state),
            ("network.critic_action", self.critic_action),
            ("network.critic_joint", self.critic_joint),
        ] {
            v.check(key, w, (1..=4096).contains(&w), "must be in 1..=4096");
        }
    }
}
