//! The training environment: the hover task as the learner sees it.
//!
//! [`TrainEnv`] wraps [`HoverTask`] with the three things training adds to it, each a config
//! key: the network observation of `[observation]` ([`ObsBuilder`], the same builder
//! `wac eval` and `wac fly` use through [`crate::policy::ActorPolicy`]), the learner-side
//! reward shaping of `[train.shaping]` (added to the task's reward for replay only), and the
//! per-episode airframe of `train.perturb` (drawn from (seed, "perturb", episode index), so a
//! resume re-draws the same vehicle), and the per-episode disturbance of `[train.randomize]`:
//! one of the `wac eval` scenarios ([`EpisodeScenario`], the same code and `[eval.*]`
//! parameters as `wac eval`) drawn from (seed, "randomize", episode index), its forces and
//! weak rotor applied before every step and its sensor noise added to what the learner sees
//! (the network observation is built from the noisy sensor values, as in `wac eval`; the
//! task's reward and termination use the true state).
//!
//! Shaped reward of a step (before `train.reward_scale`):
//! r + r_shape, r_shape = -horizontal |p_xy| - action_rate |a_t - a_(t-1)|^2, with p_xy the
//! world horizontal displacement from the target after the step and the rate term from an
//! episode's second step on.

use rand::RngExt;

use crate::config::{Config, ShapingConfig};
use crate::error::Result;
use crate::eval::scenario::EpisodeScenario;
use crate::observation::{BuilderState, NetObs, ObsBuilder};
use crate::seeding::{self, Rng};
use crate::task::{Action, ActionMapper, HoverTask, OBS_DIM, Obs, Step};

/// One step of the training environment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvStep {
    /// The task's step (sensor observation, the task's reward, termination).
    pub step: Step,
    /// The network observation after the step.
    pub obs: NetObs,
    /// The learner's reward: the task's reward plus the shaping terms.
    pub shaped_reward: f64,
}

/// The hover task with the network observation, shaping and per-episode airframe of training.
#[derive(Clone, Debug)]
pub struct TrainEnv {
    /// The task (its vehicle, its step counter).
    pub task: HoverTask,
    builder: ObsBuilder,
    mapper: ActionMapper,
    shaping: ShapingConfig,
    config: Config,
    /// The episode's disturbance under `[train.randomize]` (None: off).
    scenario: Option<EpisodeScenario>,
}

impl TrainEnv {
    /// The training environment of a validated configuration.
    pub fn new(config: &Config) -> Self {
        TrainEnv {
            task: HoverTask::new(config),
            builder: ObsBuilder::new(config),
            mapper: ActionMapper::for_task(&config.task, &config.airframe),
            shaping: config.train.shaping.clone(),
            config: config.clone(),
            scenario: None,
        }
    }

    /// Values of the network observation.
    pub fn obs_dim(&self) -> usize {
        self.builder.dim()
    }

    /// Start training episode number `index` (0-based): its airframe, a start kick from `rng`,
    /// the builder reset. Returns the first network observation.
    pub fn reset(&mut self, rng: &mut Rng, index: u64) -> NetObs {
        self.episode_airframe(index);
        let o = self.task.reset(rng);
        self.builder.reset();
        let seen = self.seen(&o);
        self.builder.build(&seen)
    }

    /// Continue an episode of a checkpoint: the vehicle is already restored in `task`; the
    /// builder gets its saved state back and the airframe of episode `index`.
    pub fn resume(&mut self, index: u64, builder: BuilderState) {
        self.episode_airframe(index);
        self.builder.set_state(builder);
        // The scenario's sensor noise goes on where it stopped: one draw per observation
        // seen so far (the reset's and one per step).
        if let Some(sc) = &mut self.scenario {
            for _ in 0..=self.task.t() {
                sc.observe(&[0.0; OBS_DIM]);
            }
        }
    }

    /// The scenario of the current episode under `[train.randomize]`, if any.
    pub fn scenario(&self) -> Option<&EpisodeScenario> {
        self.scenario.as_ref()
    }

    /// What the learner sees of the sensor values `o`: `o`, plus the scenario's noise.
    fn seen(&mut self, o: &Obs) -> Obs {
        match &mut self.scenario {
            Some(sc) => sc.observe(o),
            None => *o,
        }
    }

    /// The builder's state (for a checkpoint).
    pub fn builder_state(&self) -> BuilderState {
        self.builder.state()
    }

    /// One step with the normalised action `a` (mapped to the motor command by the task's map).
    pub fn step(&mut self, a: &Action) -> Result<EnvStep> {
        let first = self.task.t() == 0;
        let prev = self.builder.state().prev;
        if let Some(sc) = &self.scenario {
            self.task.quad.disturbance = sc.disturbance(self.task.t() + 1);
        }
        let step = self.task.step(&self.mapper.volts(a))?;
        self.builder.executed(a);
        let seen = self.seen(&step.obs);
        let obs = self.builder.build(&seen);
        let p = &self.task.quad.state.p;
        let mut shaped_reward = step.reward;
        if self.shaping.horizontal > 0.0 {
            shaped_reward -= self.shaping.horizontal * p.x.hypot(p.y);
        }
        if self.shaping.action_rate > 0.0 && !first {
            let d2: f64 = a.iter().zip(prev).map(|(x, y)| (x - y) * (x - y)).sum();
            shaped_reward -= self.shaping.action_rate * d2;
        }
        Ok(EnvStep {
            step,
            obs,
            shaped_reward,
        })
    }

    /// Give the task the airframe and disturbance of training episode `index`: the configured
    /// airframe, or under `train.perturb` a perturbation of it drawn from (seed, "perturb",
    /// index); under `[train.randomize]` a scenario drawn from (seed, "randomize", index),
    /// which may change that airframe (payload).
    fn episode_airframe(&mut self, index: u64) {
        let t = &self.config.train;
        let mut airframe = None;
        if t.perturb[1] > 0.0 {
            let seed = seeding::derive(t.seed, "perturb", index);
            airframe = Some(crate::perturb::perturb_airframe(
                &self.config.airframe,
                t.perturb,
                &mut seeding::stream(seed, "perturb"),
            ));
        }
        let kinds = &t.randomize.scenarios;
        if !kinds.is_empty() {
            let seed = seeding::derive(t.seed, "randomize", index);
            let kind = kinds[seeding::stream(seed, "pick").random_range(0..kinds.len())];
            let mut c = self.config.clone();
            if let Some(a) = airframe.take() {
                c.airframe = a;
            }
            c.eval.perturb = [0.0, 0.0];
            let sc = EpisodeScenario::new(&c, kind, seed, self.config.task.episode_steps);
            airframe = Some(sc.airframe().clone());
            self.scenario = Some(sc);
        }
        if let Some(a) = airframe {
            self.task.quad.consts = crate::sim::Consts::new(&a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigBuilder;
    use crate::sim::V3;

    /// A training environment of the classic set-up (PARL's map, no shaping: what these tests
    /// were written for) with `set` on top.
    fn env(set: &[&str]) -> TrainEnv {
        let mut b = ConfigBuilder::new();
        b.overlay_str(crate::config::preset("classic").unwrap(), "classic")
            .unwrap();
        for s in set {
            b.set(s).unwrap();
        }
        TrainEnv::new(&b.build().unwrap())
    }

    #[test]
    fn shaping_terms_against_hand_computed_values() {
        let mut plain = env(&[]);
        let mut shaped = env(&[
            "train.shaping.horizontal=2.0",
            "train.shaping.action_rate=0.5",
        ]);
        for e in [&mut plain, &mut shaped] {
            e.task.reset_with(V3::new(1.0, -0.5, 0.0), V3::zeros());
            e.builder.reset();
        }
        let a1 = [0.1, 0.2, -0.3, 0.0];
        let a2 = [0.3, 0.2, -0.1, 0.5];
        // Step 1: no rate term (no previous action); step 2: |a2 - a1|^2 = 0.04 + 0.04 + 0.25.
        for (k, a) in [a1, a2].iter().enumerate() {
            let p = plain.step(a).unwrap();
            let s = shaped.step(a).unwrap();
            assert_eq!(p.step, s.step, "the task's step is untouched");
            assert_eq!(
                p.shaped_reward, p.step.reward,
                "no shaping: the task's reward"
            );
            let q = shaped.task.quad.state.p;
            let mut want = p.step.reward - 2.0 * (q.x * q.x + q.y * q.y).sqrt();
            if k == 1 {
                want -= 0.5 * 0.33;
            }
            assert!(q.x.abs() > 1e-3, "the vehicle has moved");
            assert!((s.shaped_reward - want).abs() < 1e-12, "{k}");
        }
    }

    #[test]
    fn episode_airframes_are_drawn_per_episode_from_the_seed() {
        let mut a = env(&["train.perturb=[0.1, 0.2]", "train.seed=4"]);
        let mut b = env(&["train.perturb=[0.1, 0.2]", "train.seed=4"]);
        let mut rng = seeding::stream(0, "kick");
        let nominal = env(&[]).task.quad.consts.clone();
        a.reset(&mut rng, 3);
        b.reset(&mut rng, 3);
        assert_eq!(
            a.task.quad.consts, b.task.quad.consts,
            "same seed, same vehicle"
        );
        assert_ne!(a.task.quad.consts, nominal);
        let third = a.task.quad.consts.clone();
        a.reset(&mut rng, 4);
        assert_ne!(
            a.task.quad.consts, third,
            "another episode, another vehicle"
        );
    }

    #[test]
    fn randomized_scenarios_are_drawn_per_episode_from_the_seed() {
        use crate::config::Scenario;
        let set = [
            "train.randomize.scenarios=[\"nominal\", \"payload\", \"sensor-noise\", \"gust\"]",
            "train.seed=4",
        ];
        let (mut a, mut b) = (env(&set), env(&set));
        let mut kinds = Vec::new();
        for index in 0..40 {
            a.reset(&mut seeding::stream(index, "kick"), index);
            b.reset(&mut seeding::stream(index, "kick"), index);
            let (ka, kb) = (a.scenario().unwrap().kind(), b.scenario().unwrap().kind());
            assert_eq!(ka, kb, "same seed and episode, same scenario");
            assert_eq!(a.task.quad.consts, b.task.quad.consts);
            kinds.push(ka);
        }
        for k in [
            Scenario::Nominal,
            Scenario::Payload,
            Scenario::SensorNoise,
            Scenario::Gust,
        ] {
            assert!(kinds.contains(&k), "{k:?} drawn in 40 episodes");
        }
        assert!(!kinds.contains(&Scenario::Impulse), "only the listed ones");
        let other = env(&[set[0], "train.seed=5"]);
        let mut other = other;
        let drawn: Vec<_> = (0..40)
            .map(|i| {
                other.reset(&mut seeding::stream(i, "kick"), i);
                other.scenario().unwrap().kind()
            })
            .collect();
        assert_ne!(drawn, kinds, "another seed, other draws");
        assert!(env(&[]).scenario().is_none(), "off by default");
    }

    #[test]
    fn a_randomized_episode_is_disturbed_as_wac_eval_disturbs_it() {
        use crate::config::Scenario;
        // Find a payload, a gust and a sensor-noise episode; each changes what the learner
        // sees against the same episode flown nominal, as its `wac eval` scenario does.
        let set = [
            "train.randomize.scenarios=[\"payload\", \"gust\", \"sensor-noise\"]",
            "observation.layout=extended",
        ];
        let mut e = env(&set);
        let nominal = env(&["observation.layout=extended"])
            .task
            .quad
            .consts
            .clone();
        let a = [0.0; 4];
        let mut seen = Vec::new();
        for index in 0..30 {
            let mut plain = env(&["observation.layout=extended"]);
            e.reset(&mut seeding::stream(9, "kick"), index);
            plain.reset(&mut seeding::stream(9, "kick"), index);
            let kind = e.scenario().unwrap().kind();
            if seen.contains(&kind) {
                continue;
            }
            seen.push(kind);
            let (mut d, mut p) = (e.step(&a).unwrap(), plain.step(&a).unwrap());
            for _ in 0..400 {
                d = e.step(&a).unwrap();
                p = plain.step(&a).unwrap();
            }
            match kind {
                Scenario::Payload => {
                    assert!(e.task.quad.consts != nominal, "heavier vehicle");
                    assert!(d.step.obs != p.step.obs);
                }
                Scenario::Gust => {
                    // At 4.01 s the gust blows (it starts at 3 s): the vehicle drifts.
                    assert!(e.task.quad.disturbance.force_world.norm() > 0.1);
                    assert!(e.task.quad.state.p != plain.task.quad.state.p);
                }
                Scenario::SensorNoise => {
                    // The true state is untouched; only what the learner sees is noisy.
                    assert_eq!(e.task.quad.state.p, plain.task.quad.state.p);
                    assert_eq!(d.step.obs, p.step.obs, "the task's sensor values are true");
                    assert!(d.obs != p.obs, "the network observation is noisy");
                    assert_eq!(d.step.reward, p.step.reward);
                }
                _ => unreachable!("only the listed scenarios"),
            }
        }
        assert_eq!(seen.len(), 3, "all three drawn in 30 episodes: {seen:?}");
    }

    #[test]
    fn a_resumed_randomized_episode_goes_on_with_the_same_noise_and_forces() {
        let set = [
            "train.randomize.scenarios=[\"sensor-noise\", \"gust\"]",
            "observation.layout=extended",
            "task.action_map=hover",
        ];
        for index in 0..4 {
            let mut a = env(&set);
            a.reset(&mut seeding::stream(1, "kick"), index);
            a.task.reset_with(V3::zeros(), V3::zeros()); // no kick: a = 0 hovers
            let act = [0.0; 4];
            for _ in 0..350 {
                a.step(&act).unwrap();
            }
            // A checkpoint: the task's state and the builder's; a new process resumes.
            let mut b = env(&set);
            b.task = a.task.clone();
            b.resume(index, a.builder_state());
            for _ in 0..10 {
                assert_eq!(
                    a.step(&act).unwrap(),
                    b.step(&act).unwrap(),
                    "episode {index}"
                );
            }
        }
    }
}
