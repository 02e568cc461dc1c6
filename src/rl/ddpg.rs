//! DDPG (Lillicrap et al. 2015; PARL's quadrotor baseline): method.md section 4.
//!
//! Target actor and critic start as hard copies; the TD target uses them; after every critic
//! and actor step both targets move by a soft update. `wac.rs` is this file plus the watcher
//! and the blend.
//!
//! Touches [`crate::rl::learner`] (shared parts) and [`crate::rl::replay`].

use crate::config::{Algo, Config};
use crate::error::Result;
use crate::nn::Real;
use crate::rl::learner::{LearnStats, Learner, Shared};
use crate::rl::replay::Replay;
use crate::seeding::Rng;

/// The DDPG learner.
#[derive(Clone, Debug)]
pub struct Ddpg {
    s: Shared,
}

impl Ddpg {
    /// Networks from `rng`, with target copies.
    pub fn new(config: &Config, rng: &mut Rng) -> Result<Ddpg> {
        Ok(Ddpg {
            s: Shared::new(config, true, rng)?,
        })
    }
}

impl Learner for Ddpg {
    fn algo(&self) -> Algo {
        Algo::Ddpg
    }

    // ALGO: behaviour = clip(mu(s) + n, -1, 1): the default `Learner::act`.

    fn learn(&mut self, replay: &Replay<Real>, _k: u64, rng: &mut Rng) -> LearnStats {
        let s = &mut self.s;
        s.sample(replay, rng);
        // ALGO: y = r + gamma (1 - terminated) Q'(s', mu'(s')) with the TARGET networks
        s.ac.td_target(&s.batch, s.gamma, true, &mut s.y);
        // ALGO: critic regression to y, then the actor through the updated critic
        let critic_loss = s.ac.critic_step(&s.batch, &s.y);
        let actor_loss = s.ac.actor_step(&s.batch, None);
        // ALGO: soft target update t <- tau online + (1 - tau) t
        s.ac.soft_update(s.tau);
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
