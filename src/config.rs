//! Every parameter of `wac`, in one typed configuration, with its defaults embedded.
//!
//! The defaults live in `configs/wac.toml`, which is compiled into the binary, so every command
//! works with no files. A run's configuration is built in layers: the embedded defaults, then
//! optional overlays (a named preset such as `ddpg`, a user's `--config FILE.toml`), then
//! `--set section.key=value` overrides. Each layer may only change keys that exist, with values
//! of the same type; the result is deserialised into [`Config`] and validated before any work
//! starts. Error messages name the layer (file), the key and the value, and say what is allowed.
//!
//! Touches only [`crate::error`]. Every other module receives its section of [`Config`].

use std::collections::BTreeMap;
use std::fmt::Display;
use std::net::{IpAddr, SocketAddr};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The embedded default configuration (`configs/wac.toml`).
pub const DEFAULT_TOML: &str = include_str!("../configs/wac.toml");

/// The presets of `configs/`, embedded: `--config NAME` uses one when no file NAME exists.
pub const PRESETS: [(&str, &str); 4] = [
    ("wac", DEFAULT_TOML),
    ("ddpg", include_str!("../configs/ddpg.toml")),
    ("qac", include_str!("../configs/qac.toml")),
    ("paper", include_str!("../configs/paper.toml")),
];

/// The text of preset `name` (also accepts `configs/NAME.toml` spelled out).
pub fn preset(name: &str) -> Option<&'static str> {
    let base = name
        .strip_prefix("configs/")
        .unwrap_or(name)
        .trim_end_matches(".toml");
    PRESETS.iter().find(|(n, _)| *n == base).map(|(_, t)| *t)
}

// =============================================================================================
// Sections
// =============================================================================================

/// Physical parameters of the quadrotor (RLSchool 0.3.1 values by default). SI units.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Airframe {
    /// Mass, kg.
    pub mass: f64,
    /// Gravitational acceleration, m/s^2.
    pub gravity: f64,
    /// Diagonal of the inertia tensor, kg m^2.
    pub inertia: [f64; 3],
    /// Quadratic translational drag coefficients (diagonal), N s^2/m^2.
    pub drag_force: [f64; 3],
    /// Quadratic rotational drag coefficients (diagonal), N m s^2/rad^2.
    pub drag_torque: [f64; 3],
    /// Centre-of-gravity offset in the body frame, m.
    pub cog_offset: [f64; 3],
    /// Thrust polynomial C_T0, C_T1, C_T2: T = C_T0 w^2 + C_T1 w v1 + C_T2 v1^2 sgn(v1).
    pub thrust_coeffs: [f64; 3],
    /// Constant motor load torque M_m, N m.
    pub motor_load_torque: f64,
    /// Rotor plus propeller inertia J_m, kg m^2.
    pub rotor_inertia: f64,
    /// Armature resistance R_A, ohm.
    pub armature_resistance: f64,
    /// Motor (back-EMF and torque) constant phi, V s/rad.
    pub motor_constant: f64,
    /// Rotor positions in the body frame (FLU), m.
    pub rotor_positions: [[f64; 3]; 4],
    /// Sign of each motor's electrical torque in the yaw torque.
    pub yaw_signs: [f64; 4],
    /// Lowest motor voltage, V.
    pub voltage_min: f64,
    /// Highest motor voltage, V.
    pub voltage_max: f64,
    /// Physics sub-step h, s.
    pub substep: f64,
    /// Control step, s (a whole number of sub-steps).
    pub control_dt: f64,
    /// Position norm beyond which the simulator faults, m.
    pub limit_position: f64,
    /// Speed beyond which the simulator faults, m/s.
    pub limit_speed: f64,
    /// Angular rate beyond which the simulator faults, rad/s.
    pub limit_rate: f64,
}

impl Airframe {
    /// Sub-steps per control step (validated to be a whole number).
    pub fn substeps(&self) -> usize {
        (self.control_dt / self.substep).round() as usize
    }

    /// Steady-state hover voltage U_h = phi w_h + M_m R_A / phi, with w_h = sqrt(m g / (4 C_T0)).
    pub fn hover_voltage(&self) -> f64 {
        let w_h = (self.mass * self.gravity / (4.0 * self.thrust_coeffs[0])).sqrt();
        self.motor_constant * w_h
            + self.motor_load_torque * self.armature_resistance / self.motor_constant
    }

    /// Rotor time constant tau_m = J_m R_A / phi^2, s.
    pub fn rotor_time_constant(&self) -> f64 {
        self.rotor_inertia * self.armature_resistance / (self.motor_constant * self.motor_constant)
    }

    fn validate(&self, v: &mut Validator) {
        v.positive("airframe.mass", self.mass);
        v.positive("airframe.gravity", self.gravity);
        for (i, x) in self.inertia.iter().enumerate() {
            v.positive(&format!("airframe.inertia[{i}]"), *x);
        }
        for (i, x) in self.drag_force.iter().chain(&self.drag_torque).enumerate() {
            let key = if i < 3 {
                format!("airframe.drag_force[{i}]")
            } else {
                format!("airframe.drag_torque[{}]", i - 3)
            };
            v.check(
                &key,
                x,
                x.is_finite() && *x >= 0.0,
                "must be finite and >= 0",
            );
        }
        for (i, x) in self.cog_offset.iter().enumerate() {
            v.finite(&format!("airframe.cog_offset[{i}]"), *x);
        }
        v.positive("airframe.thrust_coeffs[0]", self.thrust_coeffs[0]);
        v.finite("airframe.thrust_coeffs[1]", self.thrust_coeffs[1]);
        v.finite("airframe.thrust_coeffs[2]", self.thrust_coeffs[2]);
        v.check(
            "airframe.motor_load_torque",
            self.motor_load_torque,
            self.motor_load_torque.is_finite() && self.motor_load_torque >= 0.0,
            "must be finite and >= 0",
        );
        v.positive("airframe.rotor_inertia", self.rotor_inertia);
        v.positive("airframe.armature_resistance", self.armature_resistance);
        v.positive("airframe.motor_constant", self.motor_constant);
        for (i, r) in self.rotor_positions.iter().enumerate() {
            v.check(
                &format!("airframe.rotor_positions[{i}]"),
                format!("{r:?}"),
                r.iter().all(|x| x.is_finite()) && (r[0] != 0.0 || r[1] != 0.0),
                "must be finite and off the body z axis",
            );
        }
        for (i, s) in self.yaw_signs.iter().enumerate() {
            v.check(
                &format!("airframe.yaw_signs[{i}]"),
                s,
                *s == 1.0 || *s == -1.0,
                "must be 1 or -1",
            );
        }
        v.finite("airframe.voltage_min", self.voltage_min);
        v.check(
            "airframe.voltage_max",
            self.voltage_max,
            self.voltage_max.is_finite() && self.voltage_max > self.voltage_min,
            format!(
                "must be finite and above voltage_min ({})",
                self.voltage_min
            ),
        );
        v.check(
            "airframe.substep",
            self.substep,
            self.substep.is_finite() && self.substep > 1e-8 && self.substep <= self.control_dt,
            format!("must be > 1e-8 s and <= control_dt ({} s)", self.control_dt),
        );
        v.positive("airframe.control_dt", self.control_dt);
        if self.substep > 1e-8 && self.control_dt > 0.0 {
            let n = self.control_dt / self.substep;
            v.check(
                "airframe.control_dt",
                self.control_dt,
                (n - n.round()).abs() < 1e-9 * n.max(1.0) && n.round() >= 1.0,
                format!(
                    "must be a whole number of sub-steps ({} s each)",
                    self.substep
                ),
            );
        }
        v.positive("airframe.limit_position", self.limit_position);
        v.positive("airframe.limit_speed", self.limit_speed);
        v.positive("airframe.limit_rate", self.limit_rate);
        if v.ok() {
            let uh = self.hover_voltage();
            v.check(
                "airframe.voltage_max",
                self.voltage_max,
                uh < self.voltage_max,
                format!("must exceed the hover voltage ({uh:.4} V) or the vehicle cannot hover"),
            );
        }
    }
}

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
}

impl TaskConfig {
    fn validate(&self, v: &mut Validator) {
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
    }
}

/// Nominal gains and limits of the cascaded hover PID (method.md section 5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PidConfig {
    /// Altitude P, V/m.
    pub kp_z: f64,
    /// Altitude I, V/(m s).
    pub ki_z: f64,
    /// Altitude D, V/(m/s).
    pub kd_z: f64,
    /// Attitude P, V/rad.
    pub kp_att: f64,
    /// Attitude D, V/(rad/s).
    pub kd_att: f64,
    /// Position P, rad/m.
    pub kp_xy: f64,
    /// Position I, rad/(m s).
    pub ki_xy: f64,
    /// Position D, rad/(m/s).
    pub kd_xy: f64,
    /// Limit of the commanded tilt, rad.
    pub tilt_max: f64,
    /// Anti-windup clamp of every integrator, m s.
    pub integral_max: f64,
    /// Floor of cos(roll) cos(pitch) in the tilt compensation.
    pub tilt_comp_floor: f64,
}

impl PidConfig {
    fn validate(&self, v: &mut Validator) {
        for (k, x) in [
            ("pid.kp_z", self.kp_z),
            ("pid.ki_z", self.ki_z),
            ("pid.kd_z", self.kd_z),
            ("pid.kp_att", self.kp_att),
            ("pid.kd_att", self.kd_att),
            ("pid.kp_xy", self.kp_xy),
            ("pid.ki_xy", self.ki_xy),
            ("pid.kd_xy", self.kd_xy),
        ] {
            v.nonneg(k, x);
        }
        v.check(
            "pid.tilt_max",
            self.tilt_max,
            self.tilt_max > 0.0 && self.tilt_max < std::f64::consts::FRAC_PI_2,
            "must be in (0, pi/2) rad",
        );
        v.nonneg("pid.integral_max", self.integral_max);
        v.check(
            "pid.tilt_comp_floor",
            self.tilt_comp_floor,
            self.tilt_comp_floor > 0.0 && self.tilt_comp_floor <= 1.0,
            "must be in (0, 1]",
        );
    }
}

/// The learning algorithm.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// Actor-critic on Q without target networks.
    Qac,
    /// Deep deterministic policy gradient (target networks, soft updates).
    Ddpg,
    /// DDPG plus the PID watcher and the scheduled blend.
    Wac,
}

impl Algo {
    /// The lower-case name (`qac`, `ddpg`, `wac`).
    pub fn name(self) -> &'static str {
        match self {
            Algo::Qac => "qac",
            Algo::Ddpg => "ddpg",
            Algo::Wac => "wac",
        }
    }
}

impl std::fmt::Display for Algo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// When a checkpoint carries the replay buffer (needed to resume exactly).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReplayCheckpoint {
    /// On an interruption and at the end of the run (periodic checkpoints stay small).
    Exit,
    /// With every checkpoint.
    Always,
    /// Never: a resume refills the buffer from empty.
    Never,
}

/// The training loop and the learner's hyperparameters (method.md section 7).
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
    /// Soft target update rate (DDPG, WAC).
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
}

impl TrainConfig {
    fn validate(&self, v: &mut Validator) {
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
        v.positive("train.actor_lr", self.actor_lr);
        v.positive("train.critic_lr", self.critic_lr);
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

/// What [`is_name`] allows, for messages.
const NAME_RULE: &str =
    "must be letters, digits, `-`, `_` or `.`, at most 64, not starting with `.`";

/// A name that is safe as a folder name: `[A-Za-z0-9_.-]{1,64}`, not starting with `.`.
pub fn is_name(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Activation {
    /// Hyperbolic tangent.
    Tanh,
    /// Rectified linear unit.
    Relu,
}

/// Network shapes (method.md section 2.2).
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
    /// Watcher gain-network hidden widths (16 -> ... -> 7, linear output).
    pub watcher_hidden: Vec<usize>,
}

impl NetworkConfig {
    fn validate(&self, v: &mut Validator) {
        for (key, widths) in [
            ("network.actor_hidden", &self.actor_hidden),
            ("network.watcher_hidden", &self.watcher_hidden),
        ] {
            v.check(
                key,
                format!("{widths:?}"),
                !widths.is_empty() && widths.iter().all(|w| (1..=4096).contains(w)),
                "must list at least one width, each in 1..=4096",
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

/// Kind of exploration noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    /// Ornstein-Uhlenbeck, one process per motor.
    Ou,
    /// Independent Gaussian noise.
    Gaussian,
}

/// Exploration noise, in normalised action units (method.md section 2.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Kind of noise.
    pub kind: NoiseKind,
    /// OU mean (and reset value).
    pub mu: f64,
    /// OU mean-reversion rate, per unit of `dt`.
    pub theta: f64,
    /// Noise scale (OU diffusion, or Gaussian standard deviation).
    pub sigma: f64,
    /// OU time step, in env steps.
    pub dt: f64,
    /// Global steps over which sigma decays linearly (0: no decay).
    pub decay_steps: u64,
    /// Fraction of sigma left after the decay.
    pub sigma_final_fraction: f64,
}

impl NoiseConfig {
    fn validate(&self, v: &mut Validator) {
        v.finite("noise.mu", self.mu);
        v.nonneg("noise.sigma", self.sigma);
        v.positive("noise.dt", self.dt);
        if self.kind == NoiseKind::Ou {
            v.check(
                "noise.theta",
                self.theta,
                self.theta > 0.0 && self.theta * self.dt < 2.0,
                "must be > 0 with theta * dt < 2 (a stable process)",
            );
        }
        v.range(
            "noise.sigma_final_fraction",
            self.sigma_final_fraction,
            0.0,
            1.0,
        );
    }
}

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

/// The watcher and its blend (method.md section 5). Used only by `algo = "wac"`.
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
}

impl WacConfig {
    fn validate(&self, v: &mut Validator) {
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
        v.positive("wac.finetune_lr", self.finetune_lr);
        v.nonneg("wac.bc_weight", self.bc_weight);
    }
}

/// Parse a socket address `IP:PORT` of the config (for the accessors after validation).
fn socket_addr(key: &str, text: &str) -> Result<SocketAddr> {
    text.trim().parse().map_err(|_| {
        Error::Config(format!(
            "{key} = \"{text}\": not a socket address IP:PORT (for example 127.0.0.1:14600)"
        ))
    })
}

/// Parse an IP address of the config.
fn ip_addr(key: &str, text: &str) -> Result<IpAddr> {
    text.trim().parse().map_err(|_| {
        Error::Config(format!(
            "{key} = \"{text}\": not an IP address (for example 127.0.0.1)"
        ))
    })
}

/// Record a problem unless `text` is a socket address.
fn check_socket_addr(v: &mut Validator, key: &str, text: &str) {
    v.check(
        key,
        format!("\"{text}\""),
        text.trim().parse::<SocketAddr>().is_ok(),
        "must be a socket address IP:PORT (for example 127.0.0.1:14600)",
    );
}

/// The longest duration a `*_ms` key may hold: one hour (keeps every microsecond count far
/// from overflow).
const MAX_MS: u64 = 3_600_000;

/// `wac fly`: addresses, rates and every threshold of the WACL v1 mode machine and failsafes
/// (`flight-protocol.md` sections 4 and 5). Durations in ms, angles in degrees, distances in m.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlyConfig {
    /// The one UDP address `wac fly` binds, IP:PORT.
    pub bind: String,
    /// The vehicle (bridge or `wac sitl`), IP:PORT: MOTORS go here, POSE is accepted only from
    /// this IP.
    pub vehicle: String,
    /// IP addresses allowed to send COMMAND.
    pub operators: Vec<String>,
    /// Where STATUS goes, IP:PORT; empty: to the sender of the last accepted COMMAND.
    pub status_to: String,
    /// Control period, ms: a cycle slower than this is an overrun. Must equal
    /// `airframe.control_dt`, the step the policy was trained at.
    pub control_period_ms: u64,
    /// STATUS rate, Hz (STATUS is also sent on every mode change).
    pub status_rate_hz: f64,
    /// Rate at which MOTORS repeats while not ENGAGED and no POSE arrives, Hz (>= 10).
    pub motors_repeat_hz: f64,
    /// No fresh valid POSE for longer than this while ENGAGED: FAILSAFE POSE_TIMEOUT, ms.
    pub pose_timeout_ms: u64,
    /// ENGAGE needs valid poses without a gap longer than `pose_timeout_ms` for this long, ms.
    pub engage_min_pose_ms: u64,
    /// ENGAGE needs the tilt under this, degrees.
    pub engage_max_tilt_deg: f64,
    /// Tilt over this while ENGAGED: FAILSAFE TILT, degrees.
    pub tilt_failsafe_deg: f64,
    /// Tilt over this while ENGAGED: KILLED TILT, degrees.
    pub tilt_kill_deg: f64,
    /// Geofence half-width around the target along each horizontal axis, m.
    pub fence_xy_m: f64,
    /// Geofence half-height around the target, m.
    pub fence_z_m: f64,
    /// This many control cycles in a row slower than the control period: FAILSAFE OVERRUN.
    pub overrun_count: u32,
    /// Largest change of a motor command per cycle while ENGAGED (command range 0..1).
    pub slew_per_cycle: f64,
    /// A POSE whose quaternion norm is further than this from 1 is invalid.
    pub quat_norm_tolerance: f64,
    /// A sender silent for longer than this is treated as new by the sequence filter (its
    /// next message is accepted whatever its seq), ms. At least `pose_timeout_ms`.
    pub seq_forget_ms: u64,
}

impl FlyConfig {
    /// The bind address.
    pub fn bind_addr(&self) -> Result<SocketAddr> {
        socket_addr("fly.bind", &self.bind)
    }

    /// The vehicle's address.
    pub fn vehicle_addr(&self) -> Result<SocketAddr> {
        socket_addr("fly.vehicle", &self.vehicle)
    }

    /// The operators' IP addresses.
    pub fn operator_ips(&self) -> Result<Vec<IpAddr>> {
        self.operators
            .iter()
            .enumerate()
            .map(|(i, s)| ip_addr(&format!("fly.operators[{i}]"), s))
            .collect()
    }

    /// The configured STATUS address, if any.
    pub fn status_addr(&self) -> Result<Option<SocketAddr>> {
        if self.status_to.trim().is_empty() {
            Ok(None)
        } else {
            socket_addr("fly.status_to", &self.status_to).map(Some)
        }
    }

    /// `control_period_ms` in us.
    pub fn control_period_us(&self) -> u64 {
        self.control_period_ms * 1000
    }

    /// `pose_timeout_ms` in us.
    pub fn pose_timeout_us(&self) -> u64 {
        self.pose_timeout_ms * 1000
    }

    /// `engage_min_pose_ms` in us.
    pub fn engage_min_pose_us(&self) -> u64 {
        self.engage_min_pose_ms * 1000
    }

    /// `seq_forget_ms` in us.
    pub fn seq_forget_us(&self) -> u64 {
        self.seq_forget_ms * 1000
    }

    /// The STATUS period, us.
    pub fn status_period_us(&self) -> u64 {
        (1e6 / self.status_rate_hz).round() as u64
    }

    /// The MOTORS repeat period while not ENGAGED, us.
    pub fn motors_repeat_period_us(&self) -> u64 {
        (1e6 / self.motors_repeat_hz).round() as u64
    }

    fn validate(&self, v: &mut Validator, airframe: &Airframe) {
        check_socket_addr(v, "fly.bind", &self.bind);
        check_socket_addr(v, "fly.vehicle", &self.vehicle);
        v.check(
            "fly.vehicle",
            format!("\"{}\"", self.vehicle),
            self.vehicle.trim() != self.bind.trim(),
            "must differ from fly.bind",
        );
        v.check(
            "fly.operators",
            format!("{:?}", self.operators),
            !self.operators.is_empty(),
            "must name at least one IP address (else nobody can send KILL)",
        );
        for (i, s) in self.operators.iter().enumerate() {
            v.check(
                &format!("fly.operators[{i}]"),
                format!("\"{s}\""),
                s.trim().parse::<IpAddr>().is_ok(),
                "must be an IP address (for example 127.0.0.1)",
            );
        }
        if !self.status_to.trim().is_empty() {
            check_socket_addr(v, "fly.status_to", &self.status_to);
        }
        let ms = |v: &mut Validator, key: &str, x: u64| {
            v.check(
                key,
                x,
                (1..=MAX_MS).contains(&x),
                format!("must be in [1, {MAX_MS}] ms"),
            );
        };
        ms(v, "fly.control_period_ms", self.control_period_ms);
        let dt_ms = airframe.control_dt * 1000.0;
        v.related(
            "fly.control_period_ms",
            self.control_period_ms,
            (self.control_period_ms as f64 - dt_ms).abs() < 1e-6,
            "the policy's training step, in ms:",
            "airframe.control_dt",
            airframe.control_dt,
        );
        v.positive("fly.status_rate_hz", self.status_rate_hz);
        v.check(
            "fly.status_rate_hz",
            self.status_rate_hz,
            self.status_rate_hz <= 1000.0,
            "must be at most 1000 Hz",
        );
        v.check(
            "fly.motors_repeat_hz",
            self.motors_repeat_hz,
            self.motors_repeat_hz.is_finite()
                && self.motors_repeat_hz >= 10.0
                && self.motors_repeat_hz <= 1000.0,
            "must be in [10, 1000] Hz (the protocol repeats MOTORS at 10 Hz or faster)",
        );
        ms(v, "fly.pose_timeout_ms", self.pose_timeout_ms);
        ms(v, "fly.engage_min_pose_ms", self.engage_min_pose_ms);
        v.positive("fly.engage_max_tilt_deg", self.engage_max_tilt_deg);
        v.related(
            "fly.engage_max_tilt_deg",
            self.engage_max_tilt_deg,
            self.engage_max_tilt_deg < self.tilt_failsafe_deg,
            "below",
            "fly.tilt_failsafe_deg",
            self.tilt_failsafe_deg,
        );
        v.related(
            "fly.tilt_failsafe_deg",
            self.tilt_failsafe_deg,
            self.tilt_failsafe_deg < self.tilt_kill_deg,
            "below",
            "fly.tilt_kill_deg",
            self.tilt_kill_deg,
        );
        v.check(
            "fly.tilt_kill_deg",
            self.tilt_kill_deg,
            self.tilt_kill_deg > 0.0 && self.tilt_kill_deg <= 180.0,
            "must be in (0, 180] degrees",
        );
        v.positive("fly.fence_xy_m", self.fence_xy_m);
        v.positive("fly.fence_z_m", self.fence_z_m);
        v.check(
            "fly.overrun_count",
            self.overrun_count,
            self.overrun_count >= 1,
            "must be at least 1",
        );
        v.check(
            "fly.slew_per_cycle",
            self.slew_per_cycle,
            self.slew_per_cycle > 0.0 && self.slew_per_cycle <= 1.0,
            "must be in (0, 1] (the command range is 0..1)",
        );
        v.check(
            "fly.quat_norm_tolerance",
            self.quat_norm_tolerance,
            self.quat_norm_tolerance > 0.0 && self.quat_norm_tolerance < 1.0,
            "must be in (0, 1)",
        );
        ms(v, "fly.seq_forget_ms", self.seq_forget_ms);
        v.related(
            "fly.seq_forget_ms",
            self.seq_forget_ms,
            self.seq_forget_ms >= self.pose_timeout_ms,
            "at least",
            "fly.pose_timeout_ms",
            self.pose_timeout_ms,
        );
    }
}

/// `wac sitl`: the simulated vehicle of WACL v1 (`flight-protocol.md` section 6) and its fault
/// injection. A time key `*_at_s` counts from the start of the run; a negative one means never.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SitlConfig {
    /// The vehicle address the simulator binds, IP:PORT (`fly.vehicle` of `wac fly`).
    pub bind: String,
    /// Where POSE goes, IP:PORT (`fly.bind` of `wac fly`); MOTORS is accepted only from this
    /// IP.
    pub fly: String,
    /// POSE rate and simulation rate, Hz: must be 1 / `airframe.control_dt`.
    pub rate_hz: f64,
    /// Start height above the ground, m: the vehicle starts there holding position, and that
    /// is the hover target of the report.
    pub start_height_m: f64,
    /// Silence from `wac fly` while engaged for this long: the flight controller lands, ms.
    pub offboard_loss_ms: u64,
    /// Length of the hover report window from ENGAGE, s (the paper: 20 s).
    pub report_duration_s: f64,
    /// Seed of the fault injection's random draws.
    pub seed: u64,
    /// Probability that a datagram (either way) is dropped.
    pub drop_rate: f64,
    /// Extra delay of every datagram, ms.
    pub delay_ms: f64,
    /// Uniform random extra delay on top of `delay_ms`, from 0 to this, ms.
    pub jitter_ms: f64,
    /// Probability that a datagram is sent twice.
    pub duplicate_rate: f64,
    /// Probability that a datagram is held back and sent after the next one.
    pub reorder_rate: f64,
    /// Probability that one random byte of a datagram is corrupted.
    pub corrupt_rate: f64,
    /// The pose stops changing (same values and t_sample_us, new seq) at this time, s.
    pub frozen_pose_at_s: f64,
    /// How long the pose stays frozen, s.
    pub frozen_pose_s: f64,
    /// One POSE carries NaN values at this time, s.
    pub nan_pose_at_s: f64,
    /// The estimator resets (reset_counter + 1) at this time, s.
    pub estimator_reset_at_s: f64,
    /// Outside push on the vehicle, world NED, N.
    pub gust_force_n: [f64; 3],
    /// When the push starts, s.
    pub gust_at_s: f64,
    /// How long the push lasts, s.
    pub gust_s: f64,
    /// The weak motor, PX4 number 1-4 (1 front-right, 2 back-left, 3 front-left,
    /// 4 back-right); 0: none.
    pub weak_motor: u8,
    /// Thrust efficiency of the weak motor, in (0, 1].
    pub weak_motor_efficiency: f64,
}

impl SitlConfig {
    /// The bind address.
    pub fn bind_addr(&self) -> Result<SocketAddr> {
        socket_addr("sitl.bind", &self.bind)
    }

    /// The address of `wac fly`.
    pub fn fly_addr(&self) -> Result<SocketAddr> {
        socket_addr("sitl.fly", &self.fly)
    }

    fn validate(&self, v: &mut Validator, airframe: &Airframe) {
        check_socket_addr(v, "sitl.bind", &self.bind);
        check_socket_addr(v, "sitl.fly", &self.fly);
        v.check(
            "sitl.fly",
            format!("\"{}\"", self.fly),
            self.fly.trim() != self.bind.trim(),
            "must differ from sitl.bind",
        );
        let hz = 1.0 / airframe.control_dt;
        v.related(
            "sitl.rate_hz",
            self.rate_hz,
            (self.rate_hz - hz).abs() < 1e-6 * hz,
            "one simulator step per POSE, 1 /",
            "airframe.control_dt",
            airframe.control_dt,
        );
        v.positive("sitl.start_height_m", self.start_height_m);
        v.check(
            "sitl.offboard_loss_ms",
            self.offboard_loss_ms,
            (1..=MAX_MS).contains(&self.offboard_loss_ms),
            format!("must be in [1, {MAX_MS}] ms"),
        );
        v.positive("sitl.report_duration_s", self.report_duration_s);
        for (key, p) in [
            ("sitl.drop_rate", self.drop_rate),
            ("sitl.duplicate_rate", self.duplicate_rate),
            ("sitl.reorder_rate", self.reorder_rate),
            ("sitl.corrupt_rate", self.corrupt_rate),
        ] {
            v.range(key, p, 0.0, 1.0);
        }
        v.check(
            "sitl.drop_rate",
            self.drop_rate,
            self.drop_rate < 1.0,
            "must be below 1 (1 drops every datagram)",
        );
        v.nonneg("sitl.delay_ms", self.delay_ms);
        v.nonneg("sitl.jitter_ms", self.jitter_ms);
        for (key, t) in [
            ("sitl.frozen_pose_at_s", self.frozen_pose_at_s),
            ("sitl.nan_pose_at_s", self.nan_pose_at_s),
            ("sitl.estimator_reset_at_s", self.estimator_reset_at_s),
            ("sitl.gust_at_s", self.gust_at_s),
        ] {
            v.finite(key, t);
        }
        v.positive("sitl.frozen_pose_s", self.frozen_pose_s);
        v.positive("sitl.gust_s", self.gust_s);
        for (i, f) in self.gust_force_n.iter().enumerate() {
            v.finite(&format!("sitl.gust_force_n[{i}]"), *f);
        }
        v.check(
            "sitl.weak_motor",
            self.weak_motor,
            self.weak_motor <= 4,
            "must be a PX4 motor number 1-4, or 0 for none",
        );
        v.check(
            "sitl.weak_motor_efficiency",
            self.weak_motor_efficiency,
            self.weak_motor_efficiency > 0.0 && self.weak_motor_efficiency <= 1.0,
            "must be in (0, 1]",
        );
    }
}

/// A disturbance scenario of `wac eval` (see [`crate::eval::scenario`] for what each does).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// No disturbance: the plain hover task.
    Nominal,
    /// A horizontal wind force over a time window, with seeded direction and turbulence.
    Gust,
    /// A short push in a seeded direction at a given time.
    Impulse,
    /// Extra mass, hung off-centre in a seeded direction; the controller is not told.
    Payload,
    /// One rotor (seeded or chosen) loses thrust efficiency from a given time.
    WeakMotor,
    /// Gaussian noise on the observation the policy sees (not on the ground truth).
    SensorNoise,
}

impl Scenario {
    /// Every scenario, in documentation order.
    pub const ALL: [Scenario; 6] = [
        Scenario::Nominal,
        Scenario::Gust,
        Scenario::Impulse,
        Scenario::Payload,
        Scenario::WeakMotor,
        Scenario::SensorNoise,
    ];

    /// The scenario's name as written in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Nominal => "nominal",
            Scenario::Gust => "gust",
            Scenario::Impulse => "impulse",
            Scenario::Payload => "payload",
            Scenario::WeakMotor => "weak-motor",
            Scenario::SensorNoise => "sensor-noise",
        }
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Scenario {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Scenario::ALL
            .into_iter()
            .find(|x| x.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Scenario::ALL.iter().map(|x| x.name()).collect();
                format!("unknown scenario `{s}` (known: {})", names.join(", "))
            })
    }
}

/// The `gust` scenario: a horizontal wind force with a raised-cosine envelope.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GustConfig {
    /// Peak mean force, N (world frame, horizontal; direction drawn per episode).
    pub force: f64,
    /// Start of the gust, s from the episode start.
    pub start: f64,
    /// Length of the gust including its ramps, s.
    pub duration: f64,
    /// Length of each raised-cosine ramp (up at the start, down at the end), s.
    pub rise: f64,
    /// Standard deviation of the turbulence on each world axis, N (scaled by the envelope).
    pub turbulence: f64,
    /// Correlation time of the turbulence (first-order low-pass), s.
    pub correlation: f64,
}

/// The `impulse` scenario: a short constant push.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImpulseConfig {
    /// Impulse of the push, N s (direction drawn per episode, uniform on the sphere).
    pub impulse: f64,
    /// Time of the push, s from the episode start.
    pub time: f64,
    /// Length of the push, s (rounded to whole control steps, at least one).
    pub duration: f64,
}

/// The `payload` scenario: extra mass the controller does not know about.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadConfig {
    /// Extra mass, kg.
    pub mass: f64,
    /// Horizontal distance of the payload from the body centre, m (direction drawn per episode).
    pub offset: f64,
}

/// The `weak-motor` scenario: one rotor loses thrust efficiency.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeakMotorConfig {
    /// Index of the weak rotor (0-3), or -1 to draw one per episode.
    pub motor: i64,
    /// Thrust efficiency of the weak rotor (1 = nominal).
    pub scale: f64,
    /// Time the rotor weakens, s from the episode start.
    pub start: f64,
}

/// The `sensor-noise` scenario: zero-mean Gaussian noise, independent per step and channel,
/// on the observation the policy sees. Standard deviations per group of channels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorNoiseConfig {
    /// Body-frame velocity channels, m/s.
    pub velocity: f64,
    /// Body-rotated displacement channels, m.
    pub position: f64,
    /// Accelerometer (gravity) channels, m/s^2.
    pub accel: f64,
    /// Gyro channels, rad/s.
    pub gyro: f64,
    /// Pitch, roll and yaw, rad.
    pub angle: f64,
    /// Height channel, m.
    pub height: f64,
}

/// Evaluation (`wac eval`): episodes, seeds, the hover-success rule and the scenarios.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Episodes per model.
    pub episodes: usize,
    /// Control steps per episode (the time limit of the evaluation task).
    pub steps: usize,
    /// Master seed of the evaluation episodes (start kicks and scenario draws).
    pub seed: u64,
    /// Disturbance scenario.
    pub scenario: Scenario,
    /// Steps left out of the steady-state window (the recovery from the start kick).
    pub settle_steps: usize,
    /// Hover success: least fraction of steady-window steps inside the height band.
    pub success_fraction: f64,
    /// Recovered: speed below this, m/s (and inside the height band).
    pub recovery_speed: f64,
    /// Recovered: body rate below this, rad/s.
    pub recovery_rate: f64,
    /// Episode drawn in the trajectory and time-series figures.
    pub figure_episode: usize,
    /// Episodes written to the MCAP log (the first N; 0 writes no log).
    pub mcap_episodes: usize,
    /// The `gust` scenario.
    pub gust: GustConfig,
    /// The `impulse` scenario.
    pub impulse: ImpulseConfig,
    /// The `payload` scenario.
    pub payload: PayloadConfig,
    /// The `weak-motor` scenario.
    pub weak_motor: WeakMotorConfig,
    /// The `sensor-noise` scenario.
    pub sensor_noise: SensorNoiseConfig,
}

impl EvalConfig {
    fn validate(&self, v: &mut Validator) {
        v.check(
            "eval.episodes",
            self.episodes,
            self.episodes >= 1,
            "must be at least 1",
        );
        v.check(
            "eval.steps",
            self.steps,
            self.steps >= 1,
            "must be at least 1",
        );
        v.check(
            "eval.settle_steps",
            self.settle_steps,
            self.settle_steps < self.steps,
            format!("must be below eval.steps ({})", self.steps),
        );
        v.range("eval.success_fraction", self.success_fraction, 0.0, 1.0);
        v.positive("eval.recovery_speed", self.recovery_speed);
        v.positive("eval.recovery_rate", self.recovery_rate);
        v.check(
            "eval.figure_episode",
            self.figure_episode,
            self.figure_episode < self.episodes,
            format!("must be below eval.episodes ({})", self.episodes),
        );
        let g = &self.gust;
        v.nonneg("eval.gust.force", g.force);
        v.nonneg("eval.gust.start", g.start);
        v.positive("eval.gust.duration", g.duration);
        v.check(
            "eval.gust.rise",
            g.rise,
            g.rise.is_finite() && g.rise >= 0.0 && 2.0 * g.rise <= g.duration,
            format!(
                "must be >= 0 and at most half of eval.gust.duration ({} s)",
                g.duration
            ),
        );
        v.nonneg("eval.gust.turbulence", g.turbulence);
        v.positive("eval.gust.correlation", g.correlation);
        let i = &self.impulse;
        v.nonneg("eval.impulse.impulse", i.impulse);
        v.nonneg("eval.impulse.time", i.time);
        v.positive("eval.impulse.duration", i.duration);
        v.nonneg("eval.payload.mass", self.payload.mass);
        v.nonneg("eval.payload.offset", self.payload.offset);
        let w = &self.weak_motor;
        v.check(
            "eval.weak_motor.motor",
            w.motor,
            (-1..=3).contains(&w.motor),
            "must be a rotor index 0-3, or -1 to draw one per episode",
        );
        v.range("eval.weak_motor.scale", w.scale, 0.0, 1.0);
        v.nonneg("eval.weak_motor.start", w.start);
        let n = &self.sensor_noise;
        for (k, x) in [
            ("eval.sensor_noise.velocity", n.velocity),
            ("eval.sensor_noise.position", n.position),
            ("eval.sensor_noise.accel", n.accel),
            ("eval.sensor_noise.gyro", n.gyro),
            ("eval.sensor_noise.angle", n.angle),
            ("eval.sensor_noise.height", n.height),
        ] {
            v.nonneg(k, x);
        }
    }
}

/// One ablation of `wac experiment`: a named set of overrides applied to one algorithm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationConfig {
    /// Its name: the group in the summary, the runs' `train.label`, part of their folder names.
    pub name: String,
    /// The algorithm it modifies.
    pub algo: Algo,
    /// `section.key=value` overrides, as with `--set`.
    pub set: Vec<String>,
}

/// `wac experiment`: which runs (algorithms x seeds, ablations), how many at a time, where the
/// experiment folder goes, and the summary's bootstrap (EXPERIMENTS.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name of the experiment folder `experiments/<name>-<time>/` (empty: the file's stem).
    pub name: String,
    /// Algorithms trained plainly on every seed.
    pub algos: Vec<Algo>,
    /// Seeds 0..seeds (unless `seed_list` is given).
    pub seeds: u64,
    /// Explicit seeds (non-empty: replaces `seeds`).
    pub seed_list: Vec<u64>,
    /// Environment steps of every run (0: train.steps).
    pub steps: u64,
    /// Runs at a time (0: the machine's available cores).
    pub jobs: usize,
    /// The experiment folder (empty: `experiments/<name>-<time>/`).
    pub out: String,
    /// Evaluate the nominal PID on the same episodes, as a reference row.
    pub pid_reference: bool,
    /// Bootstrap resamples of each confidence interval.
    pub bootstrap_resamples: usize,
    /// Seed of the bootstrap.
    pub bootstrap_seed: u64,
    /// Ablations, each run on every seed.
    pub ablation: Vec<AblationConfig>,
}

impl ExperimentConfig {
    /// The seeds of every run.
    pub fn seed_values(&self) -> Vec<u64> {
        if self.seed_list.is_empty() {
            (0..self.seeds).collect()
        } else {
            self.seed_list.clone()
        }
    }

    fn validate(&self, v: &mut Validator) {
        let mut seen = Vec::new();
        for (i, a) in self.algos.iter().enumerate() {
            v.check(
                &format!("experiment.algos[{i}]"),
                a,
                !seen.contains(a),
                "is listed twice",
            );
            seen.push(*a);
        }
        v.check(
            "experiment.algos",
            format!("{:?}", self.algos),
            !self.algos.is_empty() || !self.ablation.is_empty(),
            "must name at least one algorithm (or give an ablation)",
        );
        v.check(
            "experiment.seeds",
            self.seeds,
            (1..=10_000).contains(&self.seeds) || !self.seed_list.is_empty(),
            "must be in 1..=10000",
        );
        let mut sorted = self.seed_list.clone();
        sorted.sort_unstable();
        sorted.dedup();
        v.check(
            "experiment.seed_list",
            format!("{:?}", self.seed_list),
            sorted.len() == self.seed_list.len(),
            "must not repeat a seed",
        );
        v.check(
            "experiment.jobs",
            self.jobs,
            self.jobs <= 1024,
            "must be at most 1024 (0: every core)",
        );
        v.check(
            "experiment.name",
            format!("\"{}\"", self.name),
            self.name.is_empty() || is_name(&self.name),
            NAME_RULE,
        );
        v.check(
            "experiment.bootstrap_resamples",
            self.bootstrap_resamples,
            (100..=10_000_000).contains(&self.bootstrap_resamples),
            "must be in 100..=10000000",
        );
        let mut names: Vec<&str> = Vec::new();
        for (i, a) in self.ablation.iter().enumerate() {
            let key = format!("experiment.ablation[{i}].name");
            let n = a.name.as_str();
            v.check(&key, format!("\"{n}\""), is_name(n), NAME_RULE);
            v.check(
                &key,
                format!("\"{n}\""),
                !["qac", "ddpg", "wac", "pid"].contains(&n) && !names.contains(&n),
                "must be unique and not an algorithm's name or `pid`",
            );
            names.push(n);
            for (j, s) in a.set.iter().enumerate() {
                let k = s.split_once('=').map(|(k, _)| k.trim());
                v.check(
                    &format!("experiment.ablation[{i}].set[{j}]"),
                    format!("\"{s}\""),
                    k.is_some_and(|k| k.contains('.') && !k.starts_with("experiment.") && !["train.algo", "train.seed", "train.steps", "train.label"].contains(&k)),
                    "must be section.key=value, not experiment.*, train.algo, train.seed, train.steps or train.label (the experiment sets those)",
                );
            }
        }
    }
}

/// The whole configuration of a `wac` run. Each command uses the sections it needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Physical parameters of the vehicle.
    pub airframe: Airframe,
    /// The hover task.
    pub task: TaskConfig,
    /// The cascaded PID (watcher and baseline).
    pub pid: PidConfig,
    /// The training loop and hyperparameters.
    pub train: TrainConfig,
    /// Network shapes.
    pub network: NetworkConfig,
    /// Exploration noise.
    pub noise: NoiseConfig,
    /// The watcher and its blend schedule.
    pub wac: WacConfig,
    /// `wac fly`: the flight loop's addresses, rates, modes and failsafes.
    pub fly: FlyConfig,
    /// `wac sitl`: the simulated vehicle and its fault injection.
    pub sitl: SitlConfig,
    /// Evaluation and its disturbance scenarios.
    pub eval: EvalConfig,
    /// `wac experiment`: runs, seeds, ablations and the summary.
    pub experiment: ExperimentConfig,
}

impl Config {
    /// The embedded defaults, validated.
    pub fn embedded() -> Config {
        // The embedded file is tested; failing here is a build defect, not a user error.
        ConfigBuilder::new()
            .build()
            .expect("the embedded default configuration is valid")
    }

    /// Check every value; the error lists every problem found.
    pub fn validate(&self) -> Result<()> {
        self.validate_with(&BTreeMap::new())
    }

    fn validate_with(&self, origins: &BTreeMap<String, String>) -> Result<()> {
        let mut v = Validator {
            origins,
            problems: Vec::new(),
        };
        self.airframe.validate(&mut v);
        self.task.validate(&mut v);
        self.pid.validate(&mut v);
        self.train.validate(&mut v);
        self.network.validate(&mut v);
        self.noise.validate(&mut v);
        self.wac.validate(&mut v);
        self.fly.validate(&mut v, &self.airframe);
        self.sitl.validate(&mut v, &self.airframe);
        self.eval.validate(&mut v);
        self.experiment.validate(&mut v);
        v.finish()
    }

    /// The configuration as TOML text (written into every run folder).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Other(format!("cannot serialise the config: {e}")))
    }
}

// =============================================================================================
// Layered loading
// =============================================================================================

/// Builds a [`Config`] from the embedded defaults and user layers.
#[derive(Clone, Debug)]
pub struct ConfigBuilder {
    table: toml::Table,
    /// Which layer last set each dotted key (for error messages).
    origins: BTreeMap<String, String>,
}

impl Default for ConfigBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl ConfigBuilder {
    /// Start from the embedded defaults.
    pub fn new() -> Self {
        let table: toml::Table = toml::from_str(DEFAULT_TOML).expect("embedded config parses");
        ConfigBuilder {
            table,
            origins: BTreeMap::new(),
        }
    }

    /// Overlay TOML text; `origin` names it in errors (a path, or "preset ddpg").
    pub fn overlay_str(&mut self, text: &str, origin: &str) -> Result<&mut Self> {
        let layer: toml::Table = toml::from_str(text).map_err(|e| {
            Error::Config(format!(
                "{origin}: not valid TOML: {}",
                one_line(&e.to_string())
            ))
        })?;
        merge_table(&mut self.table, layer, "", origin, &mut self.origins)?;
        Ok(self)
    }

    /// Overlay a TOML file.
    pub fn overlay_file(&mut self, path: &Path) -> Result<&mut Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        self.overlay_str(&text, &path.display().to_string())
    }

    /// Apply one `section.key=value` override. The value is read as a TOML literal
    /// (`1e-3`, `true`, `[1, 2]`, `"text"`); a bare word is taken as a string.
    pub fn set(&mut self, assignment: &str) -> Result<&mut Self> {
        let origin = format!("--set {assignment}");
        let (key, raw) = assignment
            .split_once('=')
            .ok_or_else(|| Error::Config(format!("{origin}: expected section.key=value")))?;
        let key = key.trim();
        let raw = raw.trim();
        let value = parse_literal(raw);
        let mut parts: Vec<&str> = key.split('.').collect();
        if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
            return Err(Error::Config(format!(
                "{origin}: key `{key}` must be section.key (for example train.seed)"
            )));
        }
        let last = parts.pop().unwrap_or_default();
        let mut layer = toml::Table::new();
        layer.insert(last.to_string(), value);
        let mut wrapped = layer;
        for p in parts.iter().rev() {
            let mut t = toml::Table::new();
            t.insert((*p).to_string(), toml::Value::Table(wrapped));
            wrapped = t;
        }
        merge_table(&mut self.table, wrapped, "", &origin, &mut self.origins)?;
        Ok(self)
    }

    /// Deserialise and validate.
    pub fn build(&self) -> Result<Config> {
        let config: Config =
            toml::Value::Table(self.table.clone())
                .try_into()
                .map_err(|e: toml::de::Error| {
                    let msg = e.to_string();
                    let (what, key) = match msg.split_once("\nin `") {
                        Some((w, k)) => (w.trim().to_string(), k.trim_end_matches(['`', '\n'])),
                        None => (one_line(&msg), ""),
                    };
                    let origin = self
                        .origins
                        .get(key)
                        .map(String::as_str)
                        .unwrap_or("embedded defaults");
                    Error::Config(format!("{origin}: {key}: {what}"))
                })?;
        config.validate_with(&self.origins)?;
        Ok(config)
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn parse_literal(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// Merge `layer` into `base`; every key must exist in `base` with a compatible type.
fn merge_table(
    base: &mut toml::Table,
    layer: toml::Table,
    prefix: &str,
    origin: &str,
    origins: &mut BTreeMap<String, String>,
) -> Result<()> {
    for (k, new) in layer {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let Some(old) = base.get_mut(&k) else {
            let known: Vec<&str> = base.keys().map(String::as_str).collect();
            let place = if prefix.is_empty() {
                "sections".to_string()
            } else {
                format!("keys in [{prefix}]")
            };
            return Err(Error::Config(format!(
                "{origin}: unknown key `{path}` (known {place}: {})",
                known.join(", ")
            )));
        };
        match (old, new) {
            (toml::Value::Table(o), toml::Value::Table(n)) => {
                merge_table(o, n, &path, origin, origins)?;
            }
            (old, new) => {
                let new = coerce(old, new).map_err(|new| {
                    Error::Config(format!(
                        "{origin}: {path} = {}: expected {}",
                        render(&new),
                        type_name(old)
                    ))
                })?;
                *old = new;
                origins.insert(path, origin.to_string());
            }
        }
    }
    Ok(())
}

fn render(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("\"{s}\""),
        other => other.to_string(),
    }
}

/// Accept `new` in place of `old` if the types agree (an integer is accepted as a number).
fn coerce(old: &toml::Value, new: toml::Value) -> std::result::Result<toml::Value, toml::Value> {
    use toml::Value as V;
    match (old, new) {
        (V::Float(_), V::Integer(i)) => Ok(V::Float(i as f64)),
        (V::Array(o), V::Array(n)) => {
            // Arrays: coerce element-wise against the first element of the old array.
            match o.first() {
                None => Ok(V::Array(n)),
                Some(proto) => {
                    let mut out = Vec::with_capacity(n.len());
                    for x in n {
                        out.push(coerce(proto, x)?);
                    }
                    Ok(V::Array(out))
                }
            }
        }
        (V::Table(_), n @ V::Table(_)) => Ok(n),
        (o, n) if std::mem::discriminant(o) == std::mem::discriminant(&n) => Ok(n),
        (_, n) => Err(n),
    }
}

/// Collects validation problems, each naming its origin, key and value.
pub struct Validator<'a> {
    origins: &'a BTreeMap<String, String>,
    problems: Vec<String>,
}

impl Validator<'_> {
    /// Record a problem unless `ok`.
    pub fn check(&mut self, key: &str, value: impl Display, ok: bool, allowed: impl Display) {
        if !ok {
            let origin = self.origin(key).to_string();
            self.problems
                .push(format!("{origin}: {key} = {value}: {allowed}"));
        }
    }
    /// Record a problem unless `ok`, for a rule that relates `key` to `other`: the message
    /// names both keys, both values and where each came from.
    pub fn related(
        &mut self,
        key: &str,
        value: impl Display,
        ok: bool,
        relation: &str,
        other: &str,
        other_value: impl Display,
    ) {
        if !ok {
            let other_origin = self.origin(other).to_string();
            self.check(
                key,
                value,
                false,
                format!("must be {relation} {other} = {other_value} (from {other_origin})"),
            );
        }
    }
    fn origin(&self, key: &str) -> &str {
        let base = key.split('[').next().unwrap_or(key);
        self.origins
            .get(base)
            .map(String::as_str)
            .unwrap_or("embedded defaults")
    }
    /// Require a finite value > 0.
    pub fn positive(&mut self, key: &str, x: f64) {
        self.check(key, x, x.is_finite() && x > 0.0, "must be finite and > 0");
    }
    /// Require a finite value >= 0.
    pub fn nonneg(&mut self, key: &str, x: f64) {
        self.check(key, x, x.is_finite() && x >= 0.0, "must be finite and >= 0");
    }
    /// Require a finite value.
    pub fn finite(&mut self, key: &str, x: f64) {
        self.check(key, x, x.is_finite(), "must be finite");
    }
    /// Require `lo <= x <= hi`.
    pub fn range(&mut self, key: &str, x: f64, lo: f64, hi: f64) {
        self.check(
            key,
            x,
            x >= lo && x <= hi,
            format!("must be in [{lo}, {hi}]"),
        );
    }
    fn ok(&self) -> bool {
        self.problems.is_empty()
    }
    fn finish(self) -> Result<()> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Config(self.problems.join("; ")))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_defaults_are_valid_and_round_trip() {
        let c = Config::embedded();
        assert_eq!(c.airframe.substeps(), 10);
        assert!((c.airframe.hover_voltage() - 4.982686).abs() < 1e-6);
        assert!((c.airframe.rotor_time_constant() - 0.17396).abs() < 1e-5);
        let text = c.to_toml().unwrap();
        let mut b = ConfigBuilder::new();
        b.overlay_str(&text, "round trip").unwrap();
        assert_eq!(b.build().unwrap(), c);
    }

    #[test]
    fn set_overrides_and_coerces_integers() {
        let mut b = ConfigBuilder::new();
        b.set("airframe.mass=1").unwrap();
        b.set("task.action_map=hover").unwrap();
        let c = b.build().unwrap();
        assert_eq!(c.airframe.mass, 1.0);
        assert_eq!(c.task.action_map, ActionMap::Hover);
    }

    #[test]
    fn errors_name_origin_key_and_value() {
        let mut b = ConfigBuilder::new();
        let e = b.set("airframe.mas=1").unwrap_err().to_string();
        assert!(
            e.contains("unknown key `airframe.mas`") && e.contains("mass"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        let e = b
            .overlay_str("[airframe]\nmass = -1.0\n", "my.toml")
            .unwrap()
            .build();
        let e = e.unwrap_err().to_string();
        assert!(
            e.contains("my.toml: airframe.mass = -1: must be finite and > 0"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        let e = b.set("airframe.mass=heavy").unwrap_err().to_string();
        assert!(
            e.contains("airframe.mass = \"heavy\": expected a number"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        b.set("task.action_map=sideways").unwrap();
        let e = b.build().unwrap_err().to_string();
        assert!(
            e.contains("task.action_map") && e.contains("sideways"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        b.set("airframe.substep=0.003").unwrap();
        let e = b.build().unwrap_err().to_string();
        assert!(e.contains("whole number of sub-steps"), "{e}");

        let mut b = ConfigBuilder::new();
        b.set("airframe.voltage_max=0.05").unwrap();
        let e = b.build().unwrap_err().to_string();
        assert!(e.contains("airframe.voltage_max = 0.05"), "{e}");

        let mut b = ConfigBuilder::new();
        let e = b
            .overlay_str("[airframe\nmass=1", "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("config: bad.toml: not valid TOML"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }

    #[test]
    fn experiment_defaults_and_overlays() {
        let c = Config::embedded();
        let e = &c.experiment;
        assert_eq!(e.algos, [Algo::Qac, Algo::Ddpg, Algo::Wac]);
        assert_eq!(e.seed_values(), [0, 1, 2, 3, 4]);
        assert!(e.pid_reference && e.steps == 300_000 && e.jobs == 0);
        let names: Vec<&str> = e.ablation.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names[..2], ["wac-no-episode-decay", "wac-fixed-gains"]);
        // The behaviour-cloning ablation toggles the default: it adds the term while the
        // default WAC has none, and must remove it if the default gets one.
        let bc = e
            .ablation
            .iter()
            .find(|a| a.set.iter().any(|s| s.starts_with("wac.bc_weight=")))
            .expect("an ablation toggles wac.bc_weight");
        let mut b = ConfigBuilder::new();
        for s in &bc.set {
            b.set(s).unwrap();
        }
        let with = b.build().unwrap();
        assert_ne!(
            with.wac.bc_weight > 0.0,
            c.wac.bc_weight > 0.0,
            "{}",
            bc.name
        );
        assert_eq!(
            bc.name.ends_with("no-bc"),
            c.wac.bc_weight > 0.0,
            "{}",
            bc.name
        );

        // A file's ablations replace the default list; `ablation = []` runs none.
        let mut b = ConfigBuilder::new();
        b.overlay_str(
            "[experiment]\nseed_list = [4, 9]\n[[experiment.ablation]]\nname = \"slow\"\n\
             algo = \"ddpg\"\nset = [\"train.tau=0.0001\"]\n",
            "x.toml",
        )
        .unwrap();
        let c = b.build().unwrap();
        assert_eq!(c.experiment.seed_values(), [4, 9]);
        assert_eq!(c.experiment.ablation.len(), 1);
        assert_eq!(c.experiment.ablation[0].algo, Algo::Ddpg);
        let mut b = ConfigBuilder::new();
        b.set("experiment.ablation=[]").unwrap();
        assert!(b.build().unwrap().experiment.ablation.is_empty());
        let mut b = ConfigBuilder::new();
        b.set("train.label=wac-fixed-gains").unwrap();
        assert_eq!(b.build().unwrap().train.label, "wac-fixed-gains");
    }

    #[test]
    fn experiment_errors_name_origin_key_and_value() {
        let fails = |layer: &str, want: &str| {
            let mut b = ConfigBuilder::new();
            let e = b
                .overlay_str(layer, "e.toml")
                .and_then(|b| b.build())
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{layer}: {e}");
        };
        fails(
            "[experiment]\nalgos = [\"wac\", \"wac\"]\n",
            "e.toml: experiment.algos[1] = wac: is listed twice",
        );
        fails("[experiment]\nalgos = [\"sac\"]\n", "sac");
        fails(
            "[experiment]\nseeds = 0\n",
            "e.toml: experiment.seeds = 0: must be in 1..=10000",
        );
        fails(
            "[experiment]\nseed_list = [1, 1]\n",
            "experiment.seed_list = [1, 1]: must not repeat a seed",
        );
        fails(
            "[experiment]\nname = \"my run\"\n",
            "experiment.name = \"my run\": must be letters, digits",
        );
        fails(
            "[experiment]\nbootstrap_resamples = 10\n",
            "experiment.bootstrap_resamples = 10",
        );
        fails(
            "[[experiment.ablation]]\nname = \"ddpg\"\nalgo = \"wac\"\nset = []\n",
            "e.toml: experiment.ablation[0].name = \"ddpg\": must be unique and not an algorithm's name",
        );
        fails(
            "[[experiment.ablation]]\nname = \"a\"\nalgo = \"wac\"\nset = [\"train.seed=3\"]\n",
            "experiment.ablation[0].set[0] = \"train.seed=3\": must be section.key=value, not",
        );
        fails(
            "[[experiment.ablation]]\nname = \"a\"\nalgo = \"wac\"\nset = [\"gain_net\"]\n",
            "experiment.ablation[0].set[0] = \"gain_net\"",
        );
        fails(
            "[[experiment.ablation]]\nname = \"a\"\nalgo = \"wac\"\nsets = []\n",
            "sets",
        );
        fails(
            "[train]\nlabel = \"../x\"\n",
            "e.toml: train.label = \"../x\"",
        );
    }

    #[test]
    fn fly_and_sitl_defaults() {
        let c = Config::embedded();
        let f = &c.fly;
        assert_eq!(f.bind_addr().unwrap(), "127.0.0.1:14600".parse().unwrap());
        assert_eq!(
            f.vehicle_addr().unwrap(),
            "127.0.0.1:14601".parse().unwrap()
        );
        assert_eq!(
            f.operator_ips().unwrap(),
            vec![IpAddr::from([127, 0, 0, 1])]
        );
        assert_eq!(f.status_addr().unwrap(), None);
        assert_eq!(f.pose_timeout_us(), 50_000);
        assert_eq!(f.engage_min_pose_us(), 500_000);
        assert_eq!(f.control_period_us(), 10_000);
        assert_eq!(f.status_period_us(), 100_000);
        assert_eq!(f.motors_repeat_period_us(), 100_000);
        assert_eq!((f.tilt_failsafe_deg, f.tilt_kill_deg), (35.0, 60.0));
        assert_eq!((f.fence_xy_m, f.fence_z_m), (3.0, 1.5));
        assert_eq!((f.overrun_count, f.slew_per_cycle), (3, 0.25));
        let s = &c.sitl;
        assert_eq!(s.bind_addr().unwrap(), f.vehicle_addr().unwrap());
        assert_eq!(s.fly_addr().unwrap(), f.bind_addr().unwrap());
        assert_eq!((s.rate_hz, s.start_height_m), (100.0, 2.0));
        assert_eq!((s.offboard_loss_ms, s.report_duration_s), (500, 20.0));

        let mut b = ConfigBuilder::new();
        b.set("fly.status_to=127.0.0.1:14700").unwrap();
        b.set("fly.operators=[\"127.0.0.1\", \"::1\"]").unwrap();
        let c = b.build().unwrap();
        assert_eq!(
            c.fly.status_addr().unwrap(),
            Some("127.0.0.1:14700".parse().unwrap())
        );
        assert_eq!(c.fly.operator_ips().unwrap().len(), 2);
    }

    #[test]
    fn fly_and_sitl_errors_name_origin_key_and_value() {
        let fails = |layer: &str, want: &str| {
            let mut b = ConfigBuilder::new();
            let e = b
                .overlay_str(layer, "f.toml")
                .and_then(|b| b.build())
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{layer}: {e}");
        };
        fails(
            "[fly]\ntilt_kill_deg = 30.0\n",
            "embedded defaults: fly.tilt_failsafe_deg = 35: must be below fly.tilt_kill_deg = 30 \
             (from f.toml)",
        );
        fails(
            "[fly]\nengage_max_tilt_deg = 40.0\n",
            "f.toml: fly.engage_max_tilt_deg = 40: must be below fly.tilt_failsafe_deg = 35 \
             (from embedded defaults)",
        );
        fails(
            "[fly]\npose_timeout_ms = 0\n",
            "f.toml: fly.pose_timeout_ms = 0: must be in [1, 3600000] ms",
        );
        fails(
            "[fly]\npose_timeout_ms = 2000\n",
            "fly.seq_forget_ms = 1000: must be at least fly.pose_timeout_ms = 2000 (from f.toml)",
        );
        fails(
            "[fly]\nbind = \"localhost:14600\"\n",
            "f.toml: fly.bind = \"localhost:14600\": must be a socket address IP:PORT",
        );
        fails(
            "[fly]\nvehicle = \"127.0.0.1:14600\"\n",
            "fly.vehicle = \"127.0.0.1:14600\": must differ from fly.bind",
        );
        fails(
            "[fly]\noperators = [\"10.0.0.300\"]\n",
            "f.toml: fly.operators[0] = \"10.0.0.300\": must be an IP address",
        );
        fails(
            "[fly]\noperators = []\n",
            "fly.operators = []: must name at least one",
        );
        fails(
            "[fly]\nstatus_to = \"nowhere\"\n",
            "fly.status_to = \"nowhere\": must be a socket address",
        );
        fails(
            "[fly]\ncontrol_period_ms = 20\n",
            "f.toml: fly.control_period_ms = 20: must be the policy's training step, in ms: \
             airframe.control_dt = 0.01",
        );
        fails(
            "[fly]\nmotors_repeat_hz = 5.0\n",
            "fly.motors_repeat_hz = 5: must be in [10, 1000] Hz",
        );
        fails(
            "[fly]\nslew_per_cycle = 0.0\n",
            "fly.slew_per_cycle = 0: must be in (0, 1]",
        );
        fails(
            "[fly]\noverrun_count = 0\n",
            "fly.overrun_count = 0: must be at least 1",
        );
        fails(
            "[fly]\npose_timeout_ms = 50.5\n",
            "fly.pose_timeout_ms = 50.5: expected an integer",
        );
        fails(
            "[sitl]\nrate_hz = 50.0\n",
            "f.toml: sitl.rate_hz = 50: must be one simulator step per POSE, 1 / \
             airframe.control_dt = 0.01",
        );
        fails(
            "[sitl]\ndrop_rate = 1.5\n",
            "f.toml: sitl.drop_rate = 1.5: must be in [0, 1]",
        );
        fails(
            "[sitl]\nweak_motor = 5\n",
            "sitl.weak_motor = 5: must be a PX4 motor number 1-4, or 0 for none",
        );
        fails(
            "[sitl]\nweak_motor_efficiency = 0.0\n",
            "sitl.weak_motor_efficiency = 0: must be in (0, 1]",
        );
        fails(
            "[sitl]\njitter_ms = -1.0\n",
            "sitl.jitter_ms = -1: must be finite and >= 0",
        );
        fails(
            "[sitl]\nfly = \"127.0.0.1:14601\"\n",
            "sitl.fly = \"127.0.0.1:14601\": must differ from sitl.bind",
        );
        fails("[fly]\nbogus = 1\n", "unknown key `fly.bogus`");
    }
}
