//! `[task]`: the hover task (episode length, start and target height, reward weights) and the
//! action map.

use serde::{Deserialize, Serialize};

use super::Validator;

/// How the policy's normalised action a in [-1, 1] maps to motor volts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionMap {
    /// PARL's map: U = U_min + (a + 1)(U_max - U_min)/2 (a = 0 is a strong climb).
    Parl,
    /// Hover-centred: U = U_hover + a (U_max - U_min)/2, clipped (a = 0 hovers).
    Hover,
}

/// The hover task (RLSchool `hovering_control`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Time limit in control steps; reaching it truncates the episode.
    pub episode_steps: usize,
    /// Height of the start point above the floor, m (offset of the `z` channel).
    pub start_height: f64,
    /// Target height above the floor, m.
    pub target_height: f64,
    /// Half-width of the rewarded height band, m.
    pub band: f64,
    /// Per-axis amplitude of the uniform start kick on the world velocity, m/s.
    pub reset_velocity: f64,
    /// Per-axis amplitude of the uniform start kick on the body rates, rad/s.
    pub reset_rate: f64,
    /// Alive bonus per step and cap of the energy term.
    pub healthy_reward: f64,
    /// Weight of the speed penalty -|v|.
    pub speed_weight: f64,
    /// Weight of the spin penalty -|omega|.
    pub spin_weight: f64,
    /// Reward inside the band.
    pub band_reward: f64,
    /// Floor of the linear height penalty outside the band.
    pub height_penalty_floor: f64,
    /// Round incoming voltages to f32 and back (RLSchool parity).
    pub f32_actions: bool,
    /// Normalised action to volts map.
    pub action_map: ActionMap,
    /// Half-width of the `hover` map, in command units: U = U_hover + action_span a (0: half
    /// the command range, (U_max - U_min) / 2). Unused by the `parl` map.
    pub action_span: f64,
    /// Reach of the `hover` map at |a| = 1, in command units (0: `action_span`, the linear
    /// map). Above `action_span` the map gains a cubic tail, U = U_hover + s a + (S - s) a^3
    /// (s = action_span, S = action_span_max): the slope at hover stays s (fine control and
    /// small exploration noise there) while the ends reach the PID's recovery commands.
    /// Unused by the `parl` map.
    pub action_span_max: f64,
}

impl TaskConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.check(
            "task.episode_steps",
            self.episode_steps,
            self.episode_steps >= 1,
            "must be at least 1",
        );
        v.positive("task.start_height", self.start_height);
        v.positive("task.target_height", self.target_height);
        v.positive("task.band", self.band);
        v.nonneg("task.reset_velocity", self.reset_velocity);
        v.nonneg("task.reset_rate", self.reset_rate);
        v.finite("task.healthy_reward", self.healthy_reward);
        v.finite("task.speed_weight", self.speed_weight);
        v.finite("task.spin_weight", self.spin_weight);
        v.finite("task.band_reward", self.band_reward);
        v.finite("task.height_penalty_floor", self.height_penalty_floor);
        v.nonneg("task.action_span", self.action_span);
        v.nonneg("task.action_span_max", self.action_span_max);
        if self.action_span_max > 0.0 && self.action_map == ActionMap::Hover {
            v.check(
                "task.action_span_max",
                self.action_span_max,
                self.action_span > 0.0 && self.action_span_max >= self.action_span,
                "must be at least task.action_span (and task.action_span set above 0)",
            );
        }
    }
}
