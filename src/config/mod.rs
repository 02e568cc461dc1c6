//! Every parameter of `wac`, in one typed configuration, with its defaults embedded.
//!
//! The defaults live in `configs/wac.toml`, which is compiled into the binary, so every command
//! works with no files. A run's configuration is built in layers: the embedded defaults, then
//! optional overlays (a named preset such as `ddpg`, a user's `--config FILE.toml`), then
//! `--set section.key=value` overrides. Each layer may only change keys that exist, with values
//! of the same type; the result is deserialised into [`Config`] and validated before any work
//! starts. Error messages name the layer (file), the key and the value, and say what is allowed.
//!
//! One file per section (or group): `airframe`, `task`, `pid`, `train`, `network`, `noise`,
//! `wac`, `td3`, `observation`, `fly` (`[fly]` and `[sitl]`), `eval`, `experiment`; each defines its section's types
//! and validation, with its tests beside it. `builder` is the layered loading, `validate` the
//! problem collector. A new section: a file, a field of [`Config`], a table in
//! `configs/wac.toml`, a `validate` call in [`Config::validate`].
//!
//! Every other module receives its section of [`Config`].

mod airframe;
mod builder;
mod eval;
mod experiment;
mod fly;
mod network;
mod noise;
mod observation;
mod pid;
mod px4;
mod task;
mod td3;
mod train;
mod validate;
mod wac;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

pub use crate::motor::{MotorModel, ThrottleMotor};
pub use airframe::Airframe;
pub use builder::ConfigBuilder;
pub use eval::{
    EvalConfig, GustConfig, ImpulseConfig, PayloadConfig, Scenario, SensorNoiseConfig,
    WeakMotorConfig,
};
pub use experiment::{AblationConfig, ExperimentConfig, QualityConfig};
pub use fly::{FlyConfig, SitlConfig};
pub use network::{Activation, NetworkConfig, TanhKind};
pub use noise::{NoiseConfig, NoiseKind};
pub use observation::{ObsLayout, ObservationConfig};
pub use pid::{PidConfig, PidGains};
pub use px4::{FailsafeAction, LinkKind, Px4Config};
pub use task::{ActionMap, TaskConfig};
pub use td3::Td3Config;
pub use train::{Algo, ReplayCheckpoint, ShapingConfig, TrainConfig};
pub use validate::{Validator, is_name};
pub use wac::{BcAfterWithdrawal, Decay, WacConfig};

use crate::error::{Error, Result};

/// The embedded default configuration (`configs/wac.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../configs/wac.toml");

/// The airframe presets of `configs/airframes/`, embedded: `--airframe NAME` (or `--config
/// NAME`) overlays one. Each sets `[airframe]`, its PID gains, action map and scaled
/// disturbances (docs/airframes.md).
pub const AIRFRAMES: [(&str, &str); 2] = [
    (
        "crazyflie",
        include_str!("../../configs/airframes/crazyflie.toml"),
    ),
    ("iris", include_str!("../../configs/airframes/iris.toml")),
];

/// The presets of `configs/`, embedded: `--config NAME` uses one when no file NAME exists.
pub const PRESETS: [(&str, &str); 8] = [
    ("wac", DEFAULT_TOML),
    ("ddpg", include_str!("../../configs/ddpg.toml")),
    ("qac", include_str!("../../configs/qac.toml")),
    ("paper", include_str!("../../configs/paper.toml")),
    ("teacher", include_str!("../../configs/teacher.toml")),
    ("classic", include_str!("../../configs/classic.toml")),
    ("td3", include_str!("../../configs/td3.toml")),
    ("scratch", include_str!("../../configs/scratch.toml")),
];

/// The text of preset `name`, a configuration or an airframe preset (also accepts
/// `configs/NAME.toml` and `configs/airframes/NAME.toml` spelled out).
pub fn preset(name: &str) -> Option<&'static str> {
    let base = name
        .strip_prefix("configs/")
        .unwrap_or(name)
        .trim_end_matches(".toml");
    PRESETS
        .iter()
        .find(|(n, _)| *n == base)
        .map(|(_, t)| *t)
        .or_else(|| airframe_preset(base))
}

/// The text of airframe preset `name` (also accepts `airframes/NAME.toml`).
pub fn airframe_preset(name: &str) -> Option<&'static str> {
    let base = name.strip_prefix("configs/").unwrap_or(name);
    let base = base
        .strip_prefix("airframes/")
        .unwrap_or(base)
        .trim_end_matches(".toml");
    AIRFRAMES.iter().find(|(n, _)| *n == base).map(|(_, t)| *t)
}

/// The whole configuration of a `wac` run. Each command uses the sections it needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Physical parameters of the vehicle.
    pub airframe: Airframe,
    /// The hover task.
    pub task: TaskConfig,
    /// What the policy's networks see.
    pub observation: ObservationConfig,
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
    /// TD3's target policy smoothing.
    pub td3: Td3Config,
    /// `wac fly`: the flight loop's addresses, rates, modes and failsafes.
    pub fly: FlyConfig,
    /// `wac sitl`: the simulated vehicle and its fault injection.
    pub sitl: SitlConfig,
    /// The PX4 link (`fly.link = "px4"`): DDS domain, namespace, interface, handshake timing.
    pub px4: Px4Config,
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
        let mut v = Validator::new(origins);
        self.airframe.validate(&mut v);
        self.task.validate(&mut v);
        self.observation.validate(&mut v);
        v.check(
            "wac.finetune",
            self.wac.finetune,
            !self.wac.finetune || self.observation.layout == ObsLayout::Rlschool,
            "must be false unless observation.layout = \"rlschool\" (the gain net reads the 16 sensor values of the replayed observations)",
        );
        self.pid.validate(&mut v);
        self.train.validate(&mut v);
        self.network.validate(&mut v);
        self.noise.validate(&mut v);
        self.wac.validate(&mut v);
        self.td3.validate(&mut v);
        self.fly.validate(&mut v, &self.airframe);
        self.sitl.validate(&mut v, &self.airframe);
        self.px4.validate(&mut v);
        self.eval.validate(&mut v);
        self.experiment.validate(&mut v);
        v.finish()
    }

    /// The configuration as TOML text (written into every run folder).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Other(format!("cannot serialise the config: {e}")))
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
    fn every_preset_is_valid_and_the_benchmarked_set_ups_are_what_they_say() {
        for (name, text) in PRESETS {
            let mut b = ConfigBuilder::new();
            b.overlay_str(text, name).unwrap();
            b.build().unwrap_or_else(|e| panic!("preset {name}: {e}"));
        }
        // The quality benchmark's ablation `name` (configs/experiments/quality.toml, the numbers
        // of EXPERIMENTS.md), built over the defaults.
        let quality = include_str!("../../configs/experiments/quality.toml");
        let ablation = |name: &str| {
            let mut bench = ConfigBuilder::new();
            bench.overlay_str(quality, "quality.toml").unwrap();
            let e = bench.build().unwrap().experiment;
            let a = e.ablation.iter().find(|a| a.name == name).unwrap().clone();
            for s in &a.set {
                bench.set(s).unwrap();
            }
            bench.build().unwrap()
        };
        let same = |p: &Config, b: &Config, what: &str| {
            assert_eq!(p.task, b.task, "{what}");
            assert_eq!(p.observation, b.observation, "{what}");
            assert_eq!(p.wac, b.wac, "{what}");
            assert_eq!(p.train.shaping, b.train.shaping, "{what}");
            assert_eq!(p.train.randomize, b.train.randomize, "{what}");
            assert_eq!(p.network, b.network, "{what}");
        };
        // The built-in default is the benchmark's "teacher-tail", key for key.
        same(&Config::embedded(), &ablation("teacher-tail"), "default");
        // `--config teacher` is its "teacher" (the linear map), not the default.
        let mut preset = ConfigBuilder::new();
        preset
            .overlay_str(preset_text("teacher"), "teacher")
            .unwrap();
        let p = preset.build().unwrap();
        same(&p, &ablation("teacher"), "teacher");
        assert_ne!(p.task, Config::embedded().task, "not the default");
        // `--config classic` is the old default: the task, observation, shaping and BC term of
        // the paper's set-up but for the BC weight.
        let mut classic = ConfigBuilder::new();
        classic
            .overlay_str(preset_text("classic"), "classic")
            .unwrap();
        let c = classic.build().unwrap();
        let mut paper = ConfigBuilder::new();
        paper.overlay_str(preset_text("paper"), "paper").unwrap();
        let pp = paper.build().unwrap();
        assert_eq!(c.task, pp.task);
        assert_eq!(c.observation, pp.observation);
        assert_eq!(c.train.shaping, pp.train.shaping);
        assert_eq!((c.wac.bc_weight, c.wac.bc_floor), (1.0, 0.0));
        assert_eq!(c.task.action_map, ActionMap::Parl);
        // `--config scratch` is QAC at batch 64 on the classic task, observation and reward.
        let mut scratch = ConfigBuilder::new();
        scratch
            .overlay_str(preset_text("scratch"), "scratch")
            .unwrap();
        let s = scratch.build().unwrap();
        assert_eq!(s.task, c.task);
        assert_eq!(s.observation, c.observation);
        assert_eq!(s.train.shaping, c.train.shaping);
        assert_eq!((s.train.algo, s.train.batch_size), (Algo::Qac, 64));
    }

    fn preset_text(name: &str) -> &'static str {
        preset(name).unwrap()
    }
}
