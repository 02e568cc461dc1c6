//! What the training loop asks of a learner ([`Learner`]), and the parts the four learners
//! share ([`Shared`]): the actor-critic with its optimisers, the exploration noise, the
//! minibatch, and the deterministic actor for acting one step at a time.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::config::{Algo, Config, TanhKind};
use crate::error::Result;
use crate::nn::{
    Activation, AdamConfig, Critic, CriticSpec, Float, Mlp, MlpSpec, MlpTape, OutputInit, Real,
    TensorSet,
};
use crate::pid::N_ADJUSTABLE;
use crate::rl::ac::{ActorCritic, Minibatch, UpdateStats};
use crate::rl::noise::Noise;
use crate::rl::replay::Replay;
use crate::seeding::Rng;
use crate::task::{ACT_DIM, Action};

/// What a learner decided for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// The action to execute (normalised, in [-1, 1]); this is what replay stores.
    pub action: Action,
    /// The watcher's blend weight (0 when no watcher acted).
    pub lambda: f64,
    /// The watcher's action (zeros when no watcher acted).
    pub a_w: Action,
    /// The watcher's integrators before the step.
    pub integ: [f64; 3],
    /// The watcher's gain multipliers, when it acted.
    pub multipliers: Option<[f64; N_ADJUSTABLE]>,
}

impl Decision {
    /// A decision of the actor alone.
    pub fn actor(action: Action) -> Decision {
        Decision {
            action,
            lambda: 0.0,
            a_w: [0.0; ACT_DIM],
            integ: [0.0; 3],
            multipliers: None,
        }
    }
}

/// What one learning step reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LearnStats {
    /// The actor-critic update.
    pub update: UpdateStats,
    /// Mean Q(s, a_W) before a watcher fine-tuning step, if one ran.
    pub watcher_q: Option<f64>,
}

/// Episode-scoped state a learner carries between steps (saved in checkpoints).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeState {
    /// The exploration noise's current value.
    pub noise: Action,
    /// The watcher's integrators (WAC).
    pub integ: [f64; 3],
    /// The watcher has been withdrawn early (WAC, performance trigger).
    pub withdrawn: bool,
    /// Critic updates made so far: the counter of the actor delay (`train.actor_every`).
    #[serde(default)]
    pub critic_updates: u64,
}

/// A learner of the hover task: QAC, DDPG, WAC or TD3.
pub trait Learner: Send {
    /// Which algorithm this is.
    fn algo(&self) -> Algo;
    /// Reset per-episode state at an episode start: the noise (and WAC's watcher).
    fn begin_episode(&mut self) {
        self.shared_mut().noise.reset();
    }
    /// The action for the network observation `obs` ([`crate::observation`], its first 16
    /// values the sensor observation) at step `t` of the episode and global step `k`: by
    /// default the behaviour of QAC, DDPG and TD3, clip(mu(s) + n, -1, 1).
    fn act(&mut self, obs: &[f64], _t: usize, k: u64, rng: &mut Rng) -> Decision {
        Decision::actor(self.shared_mut().behaviour(obs, k, rng))
    }
    /// One learning step from `replay` at global step `k`.
    fn learn(&mut self, replay: &Replay<Real>, k: u64, rng: &mut Rng) -> LearnStats;
    /// The shared parts (actor, critic, noise, ...).
    fn shared(&self) -> &Shared;
    /// The shared parts, mutably.
    fn shared_mut(&mut self) -> &mut Shared;
    /// The watcher's blend weight at the start of an episode at global step `k` (0 without).
    fn lambda_at(&self, _k: u64) -> f64 {
        0.0
    }
    /// Withdraw the watcher now (WAC's performance trigger); others ignore it.
    fn withdraw(&mut self) {}
    /// Write every network and optimiser into `set`.
    fn save_to(&self, set: &mut TensorSet) -> Result<()> {
        self.shared().ac.save_to(set)
    }
    /// Restore what [`Learner::save_to`] wrote.
    fn load_from(&mut self, set: &TensorSet) -> Result<()> {
        self.shared_mut().ac.load_from(set)
    }
    /// Episode-scoped state for a checkpoint.
    fn episode_state(&self) -> EpisodeState {
        EpisodeState {
            noise: self.shared().noise.state,
            critic_updates: self.shared().critic_updates,
            ..EpisodeState::default()
        }
    }
    /// Restore episode-scoped state from a checkpoint.
    fn set_episode_state(&mut self, s: &EpisodeState) {
        self.shared_mut().noise.state = s.noise;
        self.shared_mut().critic_updates = s.critic_updates;
    }
}

/// Values of the network observation of a configuration (`[observation]`).
pub fn obs_dim(config: &Config) -> usize {
    crate::observation::layout_dim(config.observation.layout)
}

/// `act` with tanh computed as `network.tanh` says.
fn with_tanh(config: &Config, act: Activation) -> Activation {
    match (act, config.network.tanh) {
        (Activation::Tanh, TanhKind::Fast) => Activation::TanhFast,
        _ => act,
    }
}

/// The actor's architecture for a configuration.
pub fn actor_spec(config: &Config) -> MlpSpec {
    MlpSpec::stack(
        obs_dim(config),
        &config.network.actor_hidden,
        ACT_DIM,
        with_tanh(config, config.network.activation.into()),
        with_tanh(config, Activation::Tanh),
    )
}

/// The critic's architecture for a configuration.
pub fn critic_spec(config: &Config) -> CriticSpec {
    CriticSpec {
        obs_dim: obs_dim(config),
        act_dim: ACT_DIM,
        state_width: config.network.critic_state,
        action_width: config.network.critic_action,
        joint_width: config.network.critic_joint,
        activation: with_tanh(config, config.network.activation.into()),
    }
}

/// The parts every learner has.
#[derive(Clone, Debug)]
pub struct Shared {
    /// Actor, critic, optional targets and their optimisers.
    pub ac: ActorCritic<Real>,
    /// Exploration noise.
    pub noise: Noise,
    /// The minibatch sampled at each learning step.
    pub batch: Minibatch<Real>,
    /// Replay indices of the minibatch.
    pub idx: Vec<usize>,
    /// Discount.
    pub gamma: f64,
    /// Soft-update rate.
    pub tau: f64,
    /// Fold the time limit into the terminal mask.
    pub timeout_is_terminal: bool,
    /// TD targets of the minibatch.
    pub y: Vec<Real>,
    /// The actor (and the soft target update) steps once every this many critic updates.
    pub actor_every: u64,
    /// Critic updates made so far (the actor delay's counter).
    pub critic_updates: u64,
    /// The actor loss of the latest actor step (reported on updates without one).
    pub last_actor_loss: f64,
    one: DMatrix<Real>,
    tape: MlpTape<Real>,
}

impl Shared {
    /// Build the networks from `rng` (docs/method.md §2.2 initialisation: U(+-1/sqrt(fan_in)),
    /// output layers U(+-3e-3)); `targets` adds hard-copied target networks.
    pub fn new(config: &Config, targets: bool, rng: &mut Rng) -> Result<Shared> {
        let t = &config.train;
        let actor = Mlp::init(actor_spec(config), OutputInit::Uniform(3e-3), rng);
        let critic = Critic::init(critic_spec(config), OutputInit::Uniform(3e-3), rng)?;
        let tape = actor.tape(1);
        let ac = ActorCritic::new(
            actor,
            critic,
            targets,
            AdamConfig::with_lr(t.actor_lr),
            AdamConfig::with_lr(t.critic_lr),
            t.batch_size,
        );
        Ok(Shared {
            ac,
            noise: Noise::new(&config.noise),
            batch: Minibatch::new(obs_dim(config), ACT_DIM, t.batch_size),
            idx: Vec::with_capacity(t.batch_size),
            gamma: t.gamma,
            tau: t.tau,
            timeout_is_terminal: t.timeout_is_terminal,
            y: vec![0.0; t.batch_size],
            actor_every: u64::from(t.actor_every),
            critic_updates: 0,
            last_actor_loss: 0.0,
            one: DMatrix::zeros(obs_dim(config), 1),
            tape,
        })
    }

    /// The deterministic actor's action mu(s).
    pub fn actor_action(&mut self, obs: &[f64]) -> Action {
        for (d, &x) in self.one.as_mut_slice().iter_mut().zip(obs) {
            *d = Real::of_f64(x);
        }
        let y = self.ac.actor.forward(&self.one, &mut self.tape);
        std::array::from_fn(|i| y[(i, 0)].as_f64())
    }

    /// The behaviour action clip(mu(s) + n, -1, 1), with the noise at global step `k`.
    pub fn behaviour(&mut self, obs: &[f64], k: u64, rng: &mut Rng) -> Action {
        let mu = self.actor_action(obs);
        let n = self.noise.sample(k, rng);
        std::array::from_fn(|i| (mu[i] + n[i]).clamp(-1.0, 1.0))
    }

    /// Count one critic update; true when the actor (and the targets) step after it: the n-th
    /// critic update (from 1) is followed by one when n is a multiple of `actor_every`.
    pub fn actor_due(&mut self) -> bool {
        self.critic_updates += 1;
        self.critic_updates.is_multiple_of(self.actor_every)
    }

    /// The statistics of the update just made, given its two losses.
    pub fn stats(&self, critic_loss: f64, actor_loss: f64) -> UpdateStats {
        UpdateStats {
            mean_y: self.ac.mean_y(),
            mean_q: self.ac.mean_q(),
            critic_loss,
            mean_q_pi: self.ac.mean_q_pi(),
            actor_loss,
            bc_loss: self.ac.bc_loss(),
        }
    }

    /// Sample a minibatch from `replay` into `self.batch` (indices in `self.idx`).
    pub fn sample(&mut self, replay: &Replay<Real>, rng: &mut Rng) {
        replay.sample(
            rng,
            &mut self.batch,
            &mut self.idx,
            self.timeout_is_terminal,
        );
    }
}

/// What the learners' unit tests share: a configuration and a replay buffer collected the way
/// training collects it (the learner acting on the hover task).
#[cfg(test)]
pub(crate) mod testing {
    use super::*;
    use crate::config::ConfigBuilder;
    use crate::rl::replay::Transition;
    use crate::seeding;
    use crate::train::env::TrainEnv;

    /// The built-in configuration with `algo`, a small batch and these `--set` overrides.
    /// The configuration of these unit tests: the classic set-up (`configs/classic.toml`:
    /// PARL's map, 16 observation values, no shaping, BC weight 1 without a floor), the mechanism
    /// the tests were written for, then `algo`, batch 16 and `extra`.
    pub fn config(algo: &str, extra: &[&str]) -> Config {
        let mut b = ConfigBuilder::new();
        b.overlay_str(crate::config::preset("classic").unwrap(), "classic")
            .unwrap();
        b.set(&format!("train.algo={algo}")).unwrap();
        b.set("train.batch_size=16").unwrap();
        for s in extra {
            b.set(s).unwrap();
        }
        b.build().unwrap()
    }

    /// `n` transitions of `learner` flying the training environment from global step 0.
    pub fn collect(learner: &mut dyn Learner, config: &Config, n: usize) -> Replay<Real> {
        let mut env = TrainEnv::new(config);
        let dim = env.obs_dim();
        let mut rng = seeding::stream(7, "collect");
        let mut replay = Replay::new(n);
        learner.begin_episode();
        let mut episode = 0;
        let mut obs = env.reset(&mut rng, episode);
        for k in 0..n as u64 {
            let d = learner.act(&obs[..dim], env.task.t(), k, &mut rng);
            let es = env.step(&d.action).unwrap();
            replay.push(&Transition {
                s: &obs[..dim],
                a: &d.action,
                r: config.train.reward_scale * es.shaped_reward,
                s2: &es.obs[..dim],
                terminated: es.step.terminated,
                truncated: es.step.truncated,
                lambda: d.lambda,
                a_w: &d.a_w,
                integ: d.integ,
            });
            obs = es.obs;
            if es.step.done() {
                learner.begin_episode();
                episode += 1;
                obs = env.reset(&mut rng, episode);
            }
        }
        replay
    }
}

#[cfg(test)]
mod tests {
    use super::testing::{collect, config};
    use super::*;
    use crate::nn::Network;
    use crate::rl::make_learner;
    use crate::seeding;
    use crate::task::OBS_DIM;

    #[test]
    fn network_shapes_follow_the_config() {
        let c = config(
            "ddpg",
            &[
                "network.actor_hidden=[8, 6]",
                "network.critic_state=5",
                "network.critic_action=3",
                "network.critic_joint=7",
                "network.activation=relu",
            ],
        );
        let a = actor_spec(&c);
        assert_eq!(a.sizes, [OBS_DIM, 8, 6, ACT_DIM]);
        assert_eq!(
            a.activations,
            [Activation::Relu, Activation::Relu, Activation::Tanh]
        );
        let q = critic_spec(&c);
        assert_eq!((q.state_width, q.action_width, q.joint_width), (5, 3, 7));
        assert_eq!(q.activation, Activation::Relu);
        let l = make_learner(&c, &mut seeding::stream(0, "init")).unwrap();
        assert_eq!(l.shared().ac.actor.spec(), &a);
        assert_eq!(l.shared().ac.critic.spec(), &q);
    }

    #[test]
    fn the_fast_tanh_is_opt_in_and_recorded_in_the_checkpoint() {
        use crate::config::ConfigBuilder;
        use crate::nn::{Mlp, TensorSet};
        // The default is the exact tanh.
        let exact = config("ddpg", &[]);
        assert_eq!(exact.network.tanh, TanhKind::Exact);
        assert!(
            actor_spec(&exact)
                .activations
                .iter()
                .all(|a| *a == Activation::Tanh)
        );
        // "fast": every tanh of the actor and the critic, nothing else.
        let c = config("ddpg", &["network.tanh=fast"]);
        let a = actor_spec(&c);
        assert!(a.activations.iter().all(|a| *a == Activation::TanhFast));
        assert_eq!(critic_spec(&c).activation, Activation::TanhFast);
        let relu = config("ddpg", &["network.tanh=fast", "network.activation=relu"]);
        assert_eq!(
            actor_spec(&relu).activations,
            [
                Activation::Relu,
                Activation::Relu,
                Activation::Relu,
                Activation::TanhFast
            ]
        );
        assert_eq!(critic_spec(&relu).activation, Activation::Relu);
        // The checkpoint's architecture records it, so a loaded actor (eval, fly) uses it.
        let l = make_learner(&c, &mut seeding::stream(0, "init")).unwrap();
        let mut set = TensorSet::new();
        l.save_to(&mut set).unwrap();
        let back = Mlp::<Real>::load_from(&set, "actor").unwrap();
        assert_eq!(back.spec(), &a);
        // An exact-tanh network refuses the fast one's weights (and the other way round).
        let mut other = make_learner(&exact, &mut seeding::stream(0, "init")).unwrap();
        assert!(other.load_from(&set).is_err());
        // Anything else is refused, naming the key.
        let mut b = ConfigBuilder::new();
        let e = b
            .set("network.tanh=quick")
            .err()
            .map(|e| e.to_string())
            .or_else(|| b.build().err().map(|e| e.to_string()))
            .expect("network.tanh=quick refused");
        assert!(e.contains("tanh"), "{e}");
    }

    #[test]
    fn make_learner_builds_the_configured_algorithm() {
        for (algo, targets) in [
            (Algo::Qac, false),
            (Algo::Ddpg, true),
            (Algo::Wac, true),
            (Algo::Td3, true),
        ] {
            let l = make_learner(&config(algo.name(), &[]), &mut seeding::stream(0, "i")).unwrap();
            assert_eq!(l.algo(), algo);
            assert_eq!(l.shared().ac.has_targets(), targets, "{algo}");
            assert_eq!(l.shared().ac.twin.is_some(), algo == Algo::Td3, "{algo}");
            assert_eq!(l.lambda_at(0) > 0.0, algo == Algo::Wac, "{algo}");
        }
    }

    #[test]
    fn behaviour_is_the_actor_plus_noise_clipped() {
        let quiet = config("ddpg", &["noise.sigma=0"]);
        let mut s = Shared::new(&quiet, true, &mut seeding::stream(1, "init")).unwrap();
        let obs = [0.3; OBS_DIM];
        let mut rng = seeding::stream(1, "act");
        assert_eq!(s.behaviour(&obs, 0, &mut rng), s.actor_action(&obs));

        let loud = config("ddpg", &["noise.sigma=50", "noise.kind=gaussian"]);
        let mut s = Shared::new(&loud, true, &mut seeding::stream(1, "init")).unwrap();
        let mut at_limit = 0;
        for k in 0..50 {
            let a = s.behaviour(&obs, k, &mut rng);
            assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)), "{a:?}");
            at_limit += a.iter().filter(|x| x.abs() == 1.0).count();
        }
        assert!(
            at_limit > 100,
            "large noise is clipped to +-1: {at_limit} of 200"
        );
    }

    #[test]
    fn save_and_load_restore_the_networks_and_the_episode_state() {
        let c = config("ddpg", &[]);
        let mut a = make_learner(&c, &mut seeding::stream(1, "init")).unwrap();
        let replay = collect(a.as_mut(), &c, 64);
        let mut rng = seeding::stream(1, "learn");
        for k in 0..3 {
            a.learn(&replay, k, &mut rng);
        }
        let mut set = TensorSet::new();
        a.save_to(&mut set).unwrap();
        let mut b = make_learner(&c, &mut seeding::stream(2, "init")).unwrap();
        assert_ne!(b.shared().ac.actor, a.shared().ac.actor);
        b.load_from(&set).unwrap();
        let (sa, sb) = (&a.shared().ac, &b.shared().ac);
        assert_eq!(sb.actor, sa.actor);
        assert_eq!(sb.critic, sa.critic);
        assert_eq!(sb.actor_target, sa.actor_target);
        assert_eq!(sb.critic_target, sa.critic_target);
        assert_eq!(sb.actor_opt, sa.actor_opt);
        assert_eq!(sb.critic_opt, sa.critic_opt);

        a.shared_mut().noise.state = [0.1, -0.2, 0.3, -0.4];
        b.set_episode_state(&a.episode_state());
        assert_eq!(b.shared().noise.state, [0.1, -0.2, 0.3, -0.4]);
        assert_eq!(b.episode_state(), a.episode_state());
    }
}
