//! QAC: actor-critic on the action value Q, without target networks (method.md section 3).
//!
//! DDPG minus its two backup networks: the TD target uses the current online actor and critic.
//! Read it beside `ddpg.rs`: the only differences are `targets = false` and no soft update.
//!
//! Touches [`crate::rl::learner`] (shared parts) and [`crate::rl::replay`].

use crate::config::{Algo, Config};
use crate::error::Result;
use crate::nn::Real;
use crate::rl::learner::{LearnStats, Learner, Shared};
use crate::rl::replay::Replay;
use crate::seeding::Rng;

/// The QAC learner.
#[derive(Clone, Debug)]
pub struct Qac {
    s: Shared,
}

impl Qac {
    /// Networks from `rng`; no targets.
    pub fn new(config: &Config, rng: &mut Rng) -> Result<Qac> {
        Ok(Qac {
            s: Shared::new(config, false, rng)?,
        })
    }
}

impl Learner for Qac {
    fn algo(&self) -> Algo {
        Algo::Qac
    }

    // ALGO: behaviour = clip(mu(s) + n, -1, 1): the default `Learner::act`.

    fn learn(&mut self, replay: &Replay<Real>, _k: u64, rng: &mut Rng) -> LearnStats {
        let s = &mut self.s;
        s.sample(replay, rng);
        // ALGO: y = r + gamma (1 - terminated) Q(s', mu(s')) with the ONLINE networks
        s.ac.td_target(&s.batch, s.gamma, false, &mut s.y);
        // ALGO: critic regression to y, then the actor through the updated critic
        let critic_loss = s.ac.critic_step(&s.batch, &s.y);
        let actor_loss = s.ac.actor_step(&s.batch, None);
        LearnStats {
            update: s.stats(critic_loss, actor_loss),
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
