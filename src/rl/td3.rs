//! TD3, twin delayed DDPG (Fujimoto et al. 2018): docs/method.md §4.1.
//!
//! Read it beside `ddpg.rs`. Three things change. Twin critics: a second critic Q2 (the
//! critic's architecture, initialised independently from the same seeded stream, with its own
//! Adam state and its own target), and the TD target takes the smaller of the two target
//! critics. Target policy smoothing: that target is evaluated at the target actor's action
//! plus clipped Gaussian noise (`[td3]`). The policy delay: the actor (through Q1 only) and the
//! soft update of the three targets step once every `train.actor_every` critic updates, the
//! counter every learner has (TD3 is normally run with 2: `--config td3`). Exploration is
//! DDPG's.

use nalgebra::DMatrix;
use rand::RngExt;
use rand_distr::StandardNormal;

use crate::config::{Algo, Config};
use crate::error::Result;
use crate::nn::{AdamConfig, Critic, Float, OutputInit, Real};
use crate::rl::learner::{LearnStats, Learner, Shared, critic_spec};
use crate::rl::replay::Replay;
use crate::seeding::Rng;
use crate::task::ACT_DIM;

/// The TD3 learner.
#[derive(Clone, Debug)]
pub struct Td3 {
    s: Shared,
    /// sigma_t, the smoothing noise's standard deviation (`td3.target_noise`).
    target_noise: f64,
    /// c, its clip (`td3.noise_clip`).
    noise_clip: f64,
    /// The clipped smoothing noise of the latest minibatch, act_dim x batch.
    eps: DMatrix<Real>,
}

impl Td3 {
    /// Networks from `rng` (the actor, Q1, then Q2), with target copies of all three.
    pub fn new(config: &Config, rng: &mut Rng) -> Result<Td3> {
        let mut s = Shared::new(config, true, rng)?;
        let q2 = Critic::init(critic_spec(config), OutputInit::Uniform(3e-3), rng)?;
        s.ac.add_twin(q2, AdamConfig::with_lr(config.train.critic_lr));
        Ok(Td3 {
            s,
            target_noise: config.td3.target_noise,
            noise_clip: config.td3.noise_clip,
            eps: DMatrix::zeros(ACT_DIM, config.train.batch_size),
        })
    }

    /// The clipped smoothing noise of the latest learning step (act_dim x batch).
    pub fn smoothing_noise(&self) -> &DMatrix<Real> {
        &self.eps
    }
}

impl Learner for Td3 {
    fn algo(&self) -> Algo {
        Algo::Td3
    }

    // ALGO: behaviour = clip(mu(s) + n, -1, 1): the default `Learner::act`, as DDPG.

    fn learn(&mut self, replay: &Replay<Real>, _k: u64, rng: &mut Rng) -> LearnStats {
        let s = &mut self.s;
        s.sample(replay, rng);
        // ALGO: smoothing noise eps = clip(N(0, sigma_t^2), -c, c) per action component, drawn
        // from the learning stream after the minibatch, sample after sample
        let n = s.batch.len();
        if self.eps.ncols() != n {
            self.eps = DMatrix::zeros(ACT_DIM, n);
        }
        let (sigma, c) = (self.target_noise, self.noise_clip);
        for e in self.eps.iter_mut() {
            let z: f64 = rng.sample(StandardNormal);
            *e = Real::of_f64((sigma * z).clamp(-c, c));
        }
        // ALGO: y = r + gamma (1 - terminated) min(Q1'(s', a~), Q2'(s', a~)) with the TARGET
        // networks, at a~ = clip(mu'(s') + eps, -1, 1)
        s.ac.td_target_twin(&s.batch, s.gamma, &self.eps, &mut s.y);
        // ALGO: both critics regress to the same y
        let critic_loss = s.ac.critic_step(&s.batch, &s.y);
        s.ac.twin_critic_step(&s.batch, &s.y);
        // ALGO: every `actor_every` critic updates (the policy delay): the actor through Q1,
        // then the soft update t <- tau online + (1 - tau) t of mu', Q1' and Q2'
        if s.actor_due() {
            s.last_actor_loss = s.ac.actor_step(&s.batch, None);
            s.ac.soft_update(s.tau);
        }
        LearnStats {
            update: s.stats(critic_loss, s.last_actor_loss),
            watcher_q: None,
        }
    }

    fn shared(&self) -> &Shared {
        &self.s
    }
    fn shared_mut(&mut self) -> &mut Shared {
        &mut self.s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Network, TensorSet};
    use crate::rl::ac::{ActorCritic, Minibatch};
    use crate::rl::learner::obs_dim;
    use crate::rl::learner::testing::{collect, config};
    use crate::seeding;

    fn td3(extra: &[&str]) -> (Config, Td3, Replay<Real>) {
        let c = config("td3", extra);
        let mut t = Td3::new(&c, &mut seeding::stream(0, "init")).unwrap();
        let replay = collect(&mut t, &c, 200);
        (c, t, replay)
    }

    /// The draws of one learning step by hand from `rng` (a copy of the stream `learn` got):
    /// the minibatch, then sigma_t z clipped to [-c, c] for every component, sample after
    /// sample.
    fn draws(
        c: &Config,
        replay: &Replay<Real>,
        rng: &mut Rng,
        clip: f64,
    ) -> (Minibatch<Real>, DMatrix<Real>) {
        let n = c.train.batch_size;
        let mut batch = Minibatch::new(obs_dim(c), ACT_DIM, n);
        let mut idx = Vec::new();
        replay.sample(rng, &mut batch, &mut idx, c.train.timeout_is_terminal);
        let mut eps = DMatrix::zeros(ACT_DIM, n);
        for j in 0..n {
            for i in 0..ACT_DIM {
                let z: f64 = rng.sample(StandardNormal);
                eps[(i, j)] = Real::of_f64((c.td3.target_noise * z).clamp(-clip, clip));
            }
        }
        (batch, eps)
    }

    /// y by hand with the per-kernel forward passes: a~ = clip(mu'(s') + eps, -1, 1), then
    /// r + gamma (1 - d) min(Q1'(s', a~), Q2'(s', a~)); also Q1' and Q2' themselves.
    fn y_by_hand(
        ac: &ActorCritic<Real>,
        b: &Minibatch<Real>,
        eps: &DMatrix<Real>,
        gamma: f64,
    ) -> (Vec<Real>, Vec<Real>, Vec<Real>) {
        let n = b.len();
        let at = ac.actor_target.as_ref().unwrap();
        let mut a2 = at.forward(&b.s2, &mut at.tape(n)).clone();
        for (a, e) in a2.iter_mut().zip(eps.iter()) {
            *a = (*a + *e).clamp(-1.0, 1.0);
        }
        let q1t = ac.critic_target.as_ref().unwrap();
        let q2t = &ac.twin.as_ref().unwrap().target;
        let q1: Vec<Real> = q1t
            .forward(&b.s2, &a2, &mut q1t.tape(n))
            .iter()
            .copied()
            .collect();
        let q2: Vec<Real> = q2t
            .forward(&b.s2, &a2, &mut q2t.tape(n))
            .iter()
            .copied()
            .collect();
        let g = gamma as Real;
        let y = (0..n)
            .map(|i| b.r[i] + g * (1.0 - b.terminated[i]) * q1[i].min(q2[i]))
            .collect();
        (y, q1, q2)
    }

    #[test]
    fn the_td_target_is_the_smaller_target_critic_at_the_smoothed_target_action() {
        // Target networks away from their online copies, so that a wrong network shows.
        let (c, mut t, replay) = td3(&["train.tau=0.5"]);
        let mut rng = seeding::stream(0, "learn");
        for k in 0..3 {
            t.learn(&replay, k, &mut rng);
        }
        // Target critics whose outputs vary from sample to sample (fan-in output layers), Q2'
        // shifted by the mean gap on the next batch, so that each is the smaller one somewhere.
        let mut init = seeding::stream(3, "targets");
        let spec = critic_spec(&c);
        let q1t = Critic::init(spec.clone(), OutputInit::FanIn, &mut init).unwrap();
        let mut q2t = Critic::init(spec, OutputInit::FanIn, &mut init).unwrap();
        let (b, _) = draws(&c, &replay, &mut rng.clone(), c.td3.noise_clip);
        let at = t.s.ac.actor_target.as_ref().unwrap();
        let a2 = at.forward(&b.s2, &mut at.tape(b.len())).clone();
        let n = b.len() as Real;
        let gap = (q1t.forward(&b.s2, &a2, &mut q1t.tape(b.len())).sum()
            - q2t.forward(&b.s2, &a2, &mut q2t.tape(b.len())).sum())
            / n;
        let out_bias = q2t
            .tensors()
            .iter()
            .find(|t| t.name == "out.bias")
            .unwrap()
            .offset;
        q2t.params_mut()[out_bias] += gap;
        t.s.ac.critic_target = Some(q1t);
        t.s.ac.twin.as_mut().unwrap().target = q2t;
        let before = t.s.ac.clone();
        let mut hand = rng.clone();
        let stats = t.learn(&replay, 3, &mut rng).update;

        let (batch, eps) = draws(&c, &replay, &mut hand, c.td3.noise_clip);
        assert_eq!(batch, t.s.batch, "the same minibatch");
        assert_eq!(
            &eps,
            t.smoothing_noise(),
            "the same noise draws, in the same order"
        );
        assert!(eps.iter().any(|e| e.abs() > 0.05), "the noise is there");
        let (y, q1, q2) = y_by_hand(&before, &batch, &eps, c.train.gamma);
        assert_eq!(t.s.y, y, "y by hand, bit for bit");
        let mean = y.iter().map(|v| f64::from(*v)).sum::<f64>() / y.len() as f64;
        assert_eq!(stats.mean_y, mean);
        // The minimum is taken both ways: each critic is the smaller one somewhere.
        assert!(q1.iter().zip(&q2).any(|(a, b)| a < b));
        assert!(q1.iter().zip(&q2).any(|(a, b)| b < a));
        // The noise matters: without it the targets differ.
        let (y0, ..) = y_by_hand(
            &before,
            &batch,
            &DMatrix::zeros(ACT_DIM, batch.len()),
            c.train.gamma,
        );
        assert_ne!(y0, y);
    }

    #[test]
    fn the_smoothing_noise_is_clipped_at_noise_clip() {
        let c_tiny = 1e-3;
        let (c, mut t, replay) = td3(&["train.tau=0.5", "td3.noise_clip=0.001"]);
        let mut rng = seeding::stream(0, "learn");
        t.learn(&replay, 0, &mut rng);
        let before = t.s.ac.clone();
        let mut hand = rng.clone();
        t.learn(&replay, 1, &mut rng);
        let eps = t.smoothing_noise();
        let bound = c_tiny as Real;
        assert!(eps.iter().all(|e| e.abs() <= bound), "{eps}");
        // sigma_t = 0.2 against c = 0.001: nearly every draw is clipped to +-c.
        let at_bound = eps.iter().filter(|e| e.abs() == bound).count();
        assert!(at_bound * 10 > eps.len() * 9, "{at_bound} of {}", eps.len());
        // y is the target at the clipped noise, by hand, and not at the unclipped one.
        let (batch, clipped) = draws(&c, &replay, &mut hand.clone(), c_tiny);
        assert_eq!(&clipped, eps);
        assert_eq!(t.s.y, y_by_hand(&before, &batch, &clipped, c.train.gamma).0);
        let (_, unclipped) = draws(&c, &replay, &mut hand, f64::INFINITY);
        assert_ne!(
            t.s.y,
            y_by_hand(&before, &batch, &unclipped, c.train.gamma).0
        );
    }

    #[test]
    fn the_actor_and_the_three_targets_step_every_actor_every_critic_updates() {
        let (_, mut t, replay) = td3(&["train.tau=0.1", "train.actor_every=2"]);
        let mut rng = seeding::stream(0, "learn");
        for n in 1..=6u64 {
            let ac = t.s.ac.clone();
            let tw = ac.twin.as_ref().unwrap();
            let stats = t.learn(&replay, 200, &mut rng).update;
            let now = &t.s.ac;
            let now_tw = now.twin.as_ref().unwrap();
            assert_ne!(now.critic, ac.critic, "Q1 steps every time ({n})");
            assert_ne!(now_tw.critic, tw.critic, "Q2 steps every time ({n})");
            let due = n % 2 == 0;
            assert_eq!(now.actor != ac.actor, due, "actor at update {n}");
            assert_eq!(now.actor_target != ac.actor_target, due, "mu' at {n}");
            assert_eq!(now.critic_target != ac.critic_target, due, "Q1' at {n}");
            assert_eq!(now_tw.target != tw.target, due, "Q2' at {n}");
            assert_eq!(now.actor_opt.steps(), n / 2);
            assert_eq!((now.critic_opt.steps(), now_tw.opt.steps()), (n, n));
            assert_eq!(stats.actor_loss, t.s.last_actor_loss);
        }
        // The soft update moved Q2' by tau towards Q2, like the others.
        let before = t.s.ac.clone();
        t.learn(&replay, 200, &mut rng);
        t.learn(&replay, 200, &mut rng);
        let (b, a) = (before.twin.as_ref().unwrap(), t.s.ac.twin.as_ref().unwrap());
        for ((new, old), online) in a
            .target
            .params()
            .iter()
            .zip(b.target.params())
            .zip(a.critic.params())
        {
            assert!((new - (0.1 * online + 0.9 * old)).abs() <= 1e-6 * (1.0 + old.abs()));
        }
    }

    #[test]
    fn the_twin_critics_start_distinct_and_both_learn() {
        let (_, mut t, replay) = td3(&[]);
        let ac = t.s.ac.clone();
        let tw = ac.twin.as_ref().unwrap();
        assert_eq!(tw.critic.spec(), ac.critic.spec());
        assert_ne!(tw.critic.params(), ac.critic.params(), "independent draws");
        assert_eq!(&tw.target, &tw.critic, "Q2' starts as a copy of Q2");
        assert_eq!(ac.critic_target.as_ref(), Some(&ac.critic));
        // Q1 is what DDPG would draw from the same seed; Q2 comes after it in the stream.
        let d = crate::rl::ddpg::Ddpg::new(&config("ddpg", &[]), &mut seeding::stream(0, "init"))
            .unwrap();
        assert_eq!(d.shared().ac.critic, ac.critic);
        assert_eq!(d.shared().ac.actor, ac.actor);
        let mut rng = seeding::stream(0, "learn");
        for k in 0..20 {
            t.learn(&replay, k, &mut rng);
        }
        let now = &t.s.ac;
        let now_tw = now.twin.as_ref().unwrap();
        assert_ne!(now.critic, ac.critic);
        assert_ne!(now_tw.critic, tw.critic);
        assert_ne!(now_tw.critic.params(), now.critic.params());
        assert_eq!((now.critic_opt.steps(), now_tw.opt.steps()), (20, 20));
        assert!(now_tw.mean_q().is_finite() && now_tw.mean_q() != now.mean_q());
        // Each critic regresses to y: steps on the last batch lower its loss there.
        let (b, y) = (t.s.batch.clone(), t.s.y.clone());
        let mut probe = t.s.ac.clone();
        let (q1_before, q2_before) = (probe.critic_step(&b, &y), probe.twin_critic_step(&b, &y));
        let (mut q1_after, mut q2_after) = (q1_before, q2_before);
        for _ in 0..30 {
            (q1_after, q2_after) = (probe.critic_step(&b, &y), probe.twin_critic_step(&b, &y));
        }
        assert!(q1_after < q1_before, "{q1_before} -> {q1_after}");
        assert!(q2_after < q2_before, "{q2_before} -> {q2_after}");
        assert_ne!(q1_before, q2_before);
    }

    fn bits(l: &Td3) -> Vec<(String, Vec<u32>)> {
        let mut set = TensorSet::new();
        l.save_to(&mut set).unwrap();
        set.names()
            .map(|n| {
                let shape = set.shape(n).unwrap().to_vec();
                let v = set.get::<f32>(n, &shape).unwrap();
                (n.to_string(), v.iter().map(|x| x.to_bits()).collect())
            })
            .collect()
    }

    #[test]
    fn the_same_seed_gives_the_same_bits() {
        let run = || {
            let (_, mut t, replay) = td3(&["train.actor_every=2"]);
            let mut rng = seeding::stream(0, "learn");
            for k in 0..5 {
                t.learn(&replay, k, &mut rng);
            }
            (bits(&t), t.s.y.clone())
        };
        let (a, b) = (run(), run());
        assert!(a.0.len() >= 9, "{} tensors", a.0.len());
        assert_eq!(a, b);
        // Another seed's initialisation differs (the comparison can fail).
        let c = config("td3", &[]);
        let other = Td3::new(&c, &mut seeding::stream(1, "init")).unwrap();
        assert_ne!(bits(&other), a.0);
    }

    #[test]
    fn save_and_load_restore_every_td3_tensor_and_the_run_goes_on_the_same() {
        let (c, mut a, replay) = td3(&["train.actor_every=2"]);
        let mut rng = seeding::stream(0, "learn");
        for k in 0..3 {
            a.learn(&replay, k, &mut rng);
        }
        let mut set = TensorSet::new();
        a.save_to(&mut set).unwrap();
        for name in ["critic2", "critic2_target", "critic2_adam"] {
            assert!(
                set.names().any(|n| n.starts_with(&format!("{name}."))),
                "{name} saved"
            );
        }
        let mut b = Td3::new(&c, &mut seeding::stream(5, "init")).unwrap();
        assert_ne!(bits(&b), bits(&a));
        b.load_from(&set).unwrap();
        b.set_episode_state(&a.episode_state());
        assert_eq!(bits(&b), bits(&a));
        let (ta, tb) = (a.s.ac.twin.as_ref().unwrap(), b.s.ac.twin.as_ref().unwrap());
        assert_eq!(ta.opt, tb.opt);
        // One more update each (an actor step: the phase of the delay was restored).
        let mut rng_b = rng.clone();
        a.learn(&replay, 3, &mut rng);
        b.learn(&replay, 3, &mut rng_b);
        assert_eq!(bits(&b), bits(&a));
        // A DDPG checkpoint has no second critic: refused, and nothing changes.
        let mut ddpg = TensorSet::new();
        crate::rl::ddpg::Ddpg::new(&config("ddpg", &[]), &mut seeding::stream(0, "init"))
            .unwrap()
            .save_to(&mut ddpg)
            .unwrap();
        let kept = bits(&b);
        assert!(b.load_from(&ddpg).is_err());
        assert_eq!(bits(&b), kept);
    }
}
