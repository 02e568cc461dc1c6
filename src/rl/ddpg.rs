//! DDPG (Lillicrap et al. 2015; PARL's quadrotor baseline): docs/method.md §4.
//!
//! Target actor and critic start as hard copies; the TD target uses them; after every critic
//! and actor step both targets move by a soft update. `wac.rs` is this file plus the watcher
//! and the blend.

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
        // ALGO: every `actor_every` critic updates (TD3's delay; 1: always): the actor, then
        // the soft target update t <- tau online + (1 - tau) t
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
    use crate::nn::Network;
    use crate::rl::learner::testing::{collect, config};
    use crate::seeding;

    #[test]
    fn learn_is_target_critic_actor_soft_update_in_that_order() {
        let c = config("ddpg", &["train.tau=0.1"]);
        let mut d = Ddpg::new(&c, &mut seeding::stream(0, "init")).unwrap();
        let replay = collect(&mut d, &c, 200);
        let before = d.s.ac.clone();
        assert_eq!(before.actor_target.as_ref(), Some(&before.actor));
        let stats = d
            .learn(&replay, 200, &mut seeding::stream(0, "learn"))
            .update;

        // The same pieces by hand on the batch it sampled.
        let batch = d.s.batch.clone();
        let mut ac = before;
        let mut y = vec![0.0; batch.len()];
        let mean_y = ac.td_target(&batch, c.train.gamma, true, &mut y);
        let critic_loss = ac.critic_step(&batch, &y);
        let actor_loss = ac.actor_step(&batch, None);
        ac.soft_update(c.train.tau);
        assert_eq!(
            (stats.mean_y, stats.critic_loss, stats.actor_loss),
            (mean_y, critic_loss, actor_loss)
        );
        assert_eq!(d.s.ac.actor, ac.actor);
        assert_eq!(d.s.ac.critic, ac.critic);
        assert_eq!(d.s.ac.actor_target, ac.actor_target);
        assert_eq!(d.s.ac.critic_target, ac.critic_target);
        // The targets moved, and only part of the way.
        let t = d.s.ac.actor_target.as_ref().unwrap();
        assert!(t != &d.s.ac.actor && t.params() != ac.actor.params());
    }

    #[test]
    fn the_actor_and_the_targets_step_every_actor_every_critic_updates() {
        let c = config("ddpg", &["train.tau=0.1", "train.actor_every=3"]);
        let mut d = Ddpg::new(&c, &mut seeding::stream(0, "init")).unwrap();
        let replay = collect(&mut d, &c, 200);
        let mut rng = seeding::stream(0, "learn");
        for n in 1..=7u64 {
            let (actor, critic) = (d.s.ac.actor.clone(), d.s.ac.critic.clone());
            let target = d.s.ac.critic_target.clone();
            let stats = d.learn(&replay, 200, &mut rng).update;
            assert_ne!(d.s.ac.critic, critic, "the critic steps every time ({n})");
            let due = n % 3 == 0;
            assert_eq!(d.s.ac.actor != actor, due, "actor at update {n}");
            assert_eq!(d.s.ac.critic_target != target, due, "targets at update {n}");
            assert_eq!(stats.actor_loss, d.s.last_actor_loss);
        }
        assert_eq!(d.episode_state().critic_updates, 7);
        // The counter is part of the checkpointed state, so a resume keeps the phase.
        let mut e = Ddpg::new(&c, &mut seeding::stream(0, "init")).unwrap();
        e.set_episode_state(&d.episode_state());
        assert_eq!(e.s.critic_updates, 7);
    }
}
