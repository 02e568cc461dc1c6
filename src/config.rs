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
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The embedded default configuration (`configs/wac.toml`).
pub const DEFAULT_TOML: &str = include_str!("../configs/wac.toml");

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
    /// Evaluation and its disturbance scenarios.
    pub eval: EvalConfig,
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
        self.eval.validate(&mut v);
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
            let base = key.split('[').next().unwrap_or(key);
            let origin = self
                .origins
                .get(base)
                .map(String::as_str)
                .unwrap_or("embedded defaults");
            self.problems
                .push(format!("{origin}: {key} = {value}: {allowed}"));
        }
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
}
