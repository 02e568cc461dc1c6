//! QAC: actor-critic on the action value Q, without target networks (docs/method.md §3).
//!
//! DDPG minus its two backup networks: the TD target uses the current online actor and critic.
//! Read it beside `ddpg.rs`: the only differences are `targets = false` and no soft update.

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
        // ALGO: the actor every `actor_every` critic updates (TD3's delay; 1: always)
        if s.actor_due() {
            s.last_actor_loss = s.ac.actor_step(&s.batch, None);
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
    use crate::rl::learner::testing::{collect, config};
    use crate::seeding;

    #[test]
    fn the_td_target_uses_the_online_networks_and_both_learn() {
        let c = config("qac", &[]);
        let mut q = Qac::new(&c, &mut seeding::stream(0, "init")).unwrap();
        assert!(!q.s.ac.has_targets());
        let replay = collect(&mut q, &c, 200);
        let before = q.s.ac.clone();
        let stats = q
            .learn(&replay, 200, &mut seeding::stream(0, "learn"))
            .update;
        // The target of the batch it sampled, through the networks as they were.
        let mut again = before.clone();
        let mut y = vec![0.0; q.s.batch.len()];
        let mean_y = again.td_target(&q.s.batch, c.train.gamma, false, &mut y);
        assert_eq!(stats.mean_y, mean_y);
        assert_eq!(q.s.y, y);
        assert!(stats.critic_loss.is_finite() && stats.actor_loss.is_finite());
        assert_ne!(q.s.ac.critic, before.critic);
        assert_ne!(q.s.ac.actor, before.actor);
        assert_eq!(stats.bc_loss, 0.0);
    }
}
