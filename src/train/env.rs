//! The training environment: the hover task as the learner sees it.
//!
//! [`TrainEnv`] wraps [`HoverTask`] with the three things training adds to it, each a config
//! key: the network observation of `[observation]` ([`ObsBuilder`], the same builder
//! `wac eval` and `wac fly` use through [`crate::policy::ActorPolicy`]), the learner-side
//! reward shaping of `[train.shaping]` (added to the task's reward for replay only), and the
//! per-episode airframe of `train.perturb` (drawn from (seed, "perturb", episode index), so a
//! resume re-draws the same vehicle).
//!
//! Shaped reward of a step (before `train.reward_scale`):
//! r + r_shape, r_shape = -horizontal |p_xy| - action_rate |a_t - a_(t-1)|^2, with p_xy the
//! world horizontal displacement from the target after the step and the rate term from an
//! episode's second step on.

use crate::config::{Config, ShapingConfig};
use crate::error::Result;
use crate::observation::{BuilderState, NetObs, ObsBuilder};
use crate::seeding::{self, Rng};
use crate::task::{Action, ActionMapper, HoverTask, Step};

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
        self.builder.build(&o)
    }

    /// Continue an episode of a checkpoint: the vehicle is already restored in `task`; the
    /// builder gets its saved state back and the airframe of episode `index`.
    pub fn resume(&mut self, index: u64, builder: BuilderState) {
        self.episode_airframe(index);
        self.builder.set_state(builder);
    }

    /// The builder's state (for a checkpoint).
    pub fn builder_state(&self) -> BuilderState {
        self.builder.state()
    }

    /// One step with the normalised action `a` (mapped to the motor command by the task's map).
    pub fn step(&mut self, a: &Action) -> Result<EnvStep> {
        let first = self.task.t() == 0;
        let prev = self.builder.state().prev;
        let step = self.task.step(&self.mapper.volts(a))?;
        self.builder.executed(a);
        let obs = self.builder.build(&step.obs);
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

    /// Give the task the airframe of training episode `index`: the configured one, or under
    /// `train.perturb` a perturbation of it drawn from (seed, "perturb", index).
    fn episode_airframe(&mut self, index: u64) {
        let t = &self.config.train;
        if t.perturb[1] > 0.0 {
            let seed = seeding::derive(t.seed, "perturb", index);
            let a = crate::perturb::perturb_airframe(
                &self.config.airframe,
                t.perturb,
                &mut seeding::stream(seed, "perturb"),
            );
            self.task.quad.consts = crate::sim::Consts::new(&a);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigBuilder;
    use crate::sim::V3;

    fn env(set: &[&str]) -> TrainEnv {
        let mut b = ConfigBuilder::new();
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
}
