//! WAC, watcher-actor-critic: DDPG plus the PID watcher and the scheduled blend (method.md 5).
//!
//! Read it beside `ddpg.rs`. What changes is how actions are chosen while the watcher is
//! active: lambda = lambda0 g(k) h(t) (formula 12), the executed action is
//! clip((1 - lambda) clip(mu(s) + n) + lambda a_W(s), -1, 1), and that executed action is what
//! replay stores. Learning is DDPG's, plus two optional terms: behaviour cloning towards the
//! watcher (weighted by the stored lambda) and online fine-tuning of the watcher's gain net.
//! From the withdrawal step on (or after an early withdrawal), WAC is DDPG exactly.
//!
//! Touches [`crate::rl::learner`], [`crate::rl::watcher`], [`crate::rl::schedule`] and
//! [`crate::rl::replay`].

use crate::config::{Algo, Config};
use crate::error::Result;
use crate::nn::{Real, TensorSet};
use crate::pid::Integrators;
use crate::rl::ac::BcTerm;
use crate::rl::learner::{Decision, EpisodeState, LearnStats, Learner, Shared};
use crate::rl::replay::Replay;
use crate::rl::schedule::Schedule;
use crate::rl::watcher::Watcher;
use crate::seeding::Rng;
use crate::task::Obs;

/// The WAC learner.
#[derive(Clone, Debug)]
pub struct Wac {
    s: Shared,
    watcher: Watcher,
    schedule: Schedule,
    bc_weight: f64,
    finetune: bool,
    withdrawn: bool,
}

impl Wac {
    /// Networks from `rng`, with target copies, and the watcher at its nominal gains.
    pub fn new(config: &Config, rng: &mut Rng) -> Result<Wac> {
        let s = Shared::new(config, true, rng)?;
        Ok(Wac {
            s,
            watcher: Watcher::new(config, rng),
            schedule: Schedule::new(&config.wac, config.task.episode_steps),
            bc_weight: config.wac.bc_weight,
            finetune: config.wac.finetune,
            withdrawn: false,
        })
    }

    /// The watcher (for logs and tests).
    pub fn watcher(&self) -> &Watcher {
        &self.watcher
    }

    fn watching(&self, k: u64) -> bool {
        !self.withdrawn && k < self.schedule.withdraw_step()
    }
}

impl Learner for Wac {
    fn algo(&self) -> Algo {
        Algo::Wac
    }

    fn begin_episode(&mut self) {
        self.s.noise.reset();
        // WAC: the watcher's integrators start at zero every episode.
        self.watcher.reset();
    }

    fn act(&mut self, obs: &Obs, t: usize, k: u64, rng: &mut Rng) -> Decision {
        // ALGO: actor behaviour = clip(mu(s) + n, -1, 1), as DDPG
        let a_act = self.s.behaviour(obs, k, rng);
        // WAC: formula 12, lambda(k, t) = lambda0 g(k) h(t); withdrawn means never evaluated
        let lambda = if self.watching(k) {
            self.schedule.lambda(k, t)
        } else {
            0.0
        };
        if lambda <= 0.0 {
            return Decision::actor(a_act);
        }
        // WAC: blend with the watcher; the executed (blended) action is what replay stores
        let w = self.watcher.act(obs);
        let action = std::array::from_fn(|i| {
            ((1.0 - lambda) * a_act[i] + lambda * w.action[i]).clamp(-1.0, 1.0)
        });
        Decision {
            action,
            lambda,
            a_w: w.action,
            integ: w.integ_before.to_array(),
            multipliers: Some(w.multipliers),
        }
    }

    fn learn(&mut self, replay: &Replay<Real>, k: u64, rng: &mut Rng) -> LearnStats {
        let watching = self.watching(k);
        let s = &mut self.s;
        s.sample(replay, rng);
        // ALGO: y = r + gamma (1 - terminated) Q'(s', mu'(s')) with the TARGET networks
        s.ac.td_target(&s.batch, s.gamma, true, &mut s.y);
        // ALGO: critic regression to y, then the actor through the updated critic
        let critic_loss = s.ac.critic_step(&s.batch, &s.y);
        // WAC (optional): + bc_weight mean[lambda |mu(s) - a_W|^2], with the stored lambda
        let bc = (self.bc_weight > 0.0).then_some(BcTerm {
            weight: self.bc_weight,
        });
        let actor_loss = s.ac.actor_step(&s.batch, bc);
        // ALGO: soft target update t <- tau online + (1 - tau) t
        s.ac.soft_update(s.tau);
        // WAC (optional): fine-tune the gain net through the critic while the watcher acts
        let watcher_q = if self.finetune && watching {
            self.watcher.finetune(&s.batch.s, &s.idx, replay, &mut s.ac)
        } else {
            None
        };
        LearnStats {
            update: s.stats(critic_loss, actor_loss),
            watcher_q,
        }
    }

    fn shared(&self) -> &Shared {
        &self.s
    }
    fn shared_mut(&mut self) -> &mut Shared {
        &mut self.s
    }

    fn lambda_at(&self, k: u64) -> f64 {
        if self.watching(k) {
            self.schedule.lambda(k, 0)
        } else {
            0.0
        }
    }

    fn withdraw(&mut self) {
        self.withdrawn = true;
    }

    fn save_to(&self, set: &mut TensorSet) -> Result<()> {
        self.s.ac.save_to(set)?;
        self.watcher.save_to(set)
    }

    fn load_from(&mut self, set: &TensorSet) -> Result<()> {
        self.s.ac.load_from(set)?;
        self.watcher.load_from(set)
    }

    fn episode_state(&self) -> EpisodeState {
        EpisodeState {
            noise: self.s.noise.state,
            integ: self.watcher.integrators().to_array(),
            withdrawn: self.withdrawn,
        }
    }

    fn set_episode_state(&mut self, e: &EpisodeState) {
        self.s.noise.state = e.noise;
        self.watcher
            .set_integrators(Integrators::from_array(e.integ));
        self.withdrawn = e.withdrawn;
    }
}
