//! WAC, watcher-actor-critic: DDPG plus the PID watcher and the scheduled blend
//! (docs/method.md §5).
//!
//! Read it beside `ddpg.rs`. What changes is how actions are chosen while the watcher is
//! active: lambda = lambda0 g(k) h(t) (formula 12), the executed action is
//! clip((1 - lambda) clip(mu(s) + n) + lambda a_W(s), -1, 1), and that executed action is what
//! replay stores. Learning is DDPG's, plus two optional terms: behaviour cloning towards the
//! watcher (weighted by the stored lambda) and online fine-tuning of the watcher's gain net.
//! From the withdrawal step on (or after an early withdrawal), WAC is DDPG exactly: the
//! watcher is not run, and with `wac.bc_after_withdrawal = "off"` (the default) the
//! behaviour-cloning term stops too, although transitions stored before the withdrawal still
//! carry lambda > 0 ("stored" keeps the term on them, the behaviour before this option).
//! `wac.bc_floor > 0` is the exception, the teacher that stays: the watcher keeps computing
//! its action at every step (it never acts once lambda is 0) and each sample's
//! behaviour-cloning weight is max(lambda, bc_floor), before and after the withdrawal.

use crate::config::{Algo, BcAfterWithdrawal, Config};
use crate::error::Result;
use crate::nn::{Real, TensorSet};
use crate::observation::sensor;
use crate::pid::Integrators;
use crate::rl::ac::BcTerm;
use crate::rl::learner::{Decision, EpisodeState, LearnStats, Learner, Shared};
use crate::rl::replay::Replay;
use crate::rl::schedule::Schedule;
use crate::rl::watcher::Watcher;
use crate::seeding::Rng;

/// The WAC learner.
#[derive(Clone, Debug)]
pub struct Wac {
    s: Shared,
    watcher: Watcher,
    schedule: Schedule,
    bc_weight: f64,
    bc_after: BcAfterWithdrawal,
    bc_floor: f64,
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
            bc_after: config.wac.bc_after_withdrawal,
            bc_floor: config.wac.bc_floor,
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

    fn act(&mut self, obs: &[f64], t: usize, k: u64, rng: &mut Rng) -> Decision {
        // ALGO: actor behaviour = clip(mu(s) + n, -1, 1), as DDPG
        let a_act = self.s.behaviour(obs, k, rng);
        // WAC: formula 12, lambda(k, t) = lambda0 g(k) h(t); withdrawn means never evaluated
        let lambda = if self.watching(k) {
            self.schedule.lambda(k, t)
        } else {
            0.0
        };
        if lambda <= 0.0 && self.bc_floor <= 0.0 {
            return Decision::actor(a_act);
        }
        // WAC: blend with the watcher; the executed (blended) action is what replay stores
        // (the watcher reads the 16 sensor values every network observation starts with).
        // With bc_floor > 0 the watcher also runs at lambda = 0: a teacher, never executed.
        let w = self.watcher.act(&sensor(obs));
        let action = std::array::from_fn(|i| {
            ((1.0 - lambda) * a_act[i] + lambda * w.action[i]).clamp(-1.0, 1.0)
        });
        Decision {
            action,
            lambda,
            a_w: w.action,
            integ: w.integ_before.to_array(),
            // the multipliers of a watcher that acted (a teacher at lambda = 0 did not)
            multipliers: (lambda > 0.0).then_some(w.multipliers),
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
        // WAC (optional): + bc_weight mean[lambda |mu(s) - a_W|^2], with the stored lambda,
        // while the watcher watches (after the withdrawal only with bc_after_withdrawal = stored
        // or a floor: each sample's weight is then max(lambda, bc_floor))
        let bc_on = watching || self.bc_after == BcAfterWithdrawal::Stored || self.bc_floor > 0.0;
        let bc = (self.bc_weight > 0.0 && bc_on).then_some(BcTerm {
            weight: self.bc_weight,
            floor: self.bc_floor,
        });
        // ALGO: every `actor_every` critic updates (TD3's delay; 1: always): the actor, then
        // the soft target update t <- tau online + (1 - tau) t
        if s.actor_due() {
            s.last_actor_loss = s.ac.actor_step(&s.batch, bc);
            s.ac.soft_update(s.tau);
        }
        // WAC (optional): fine-tune the gain net through the critic while the watcher acts
        let watcher_q = if self.finetune && watching {
            self.watcher.finetune(&s.batch.s, &s.idx, replay, &mut s.ac)
        } else {
            None
        };
        LearnStats {
            update: s.stats(critic_loss, s.last_actor_loss),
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
            critic_updates: self.s.critic_updates,
        }
    }

    fn set_episode_state(&mut self, e: &EpisodeState) {
        self.s.noise.state = e.noise;
        self.watcher
            .set_integrators(Integrators::from_array(e.integ));
        self.withdrawn = e.withdrawn;
        self.s.critic_updates = e.critic_updates;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::ddpg::Ddpg;
    use crate::rl::learner::testing::{collect, config};
    use crate::seeding;
    use crate::task::{HoverTask, Obs};

    fn wac(extra: &[&str]) -> (Config, Wac) {
        let c = config("wac", extra);
        let w = Wac::new(&c, &mut seeding::stream(0, "init")).unwrap();
        (c, w)
    }

    fn start(c: &Config) -> Obs {
        HoverTask::new(c).reset(&mut seeding::stream(3, "kick"))
    }

    #[test]
    fn the_executed_action_is_the_formula_12_blend() {
        let (c, mut w) = wac(&["wac.withdraw_step=1000"]);
        let obs = start(&c);
        w.begin_episode();
        let (k, t) = (250, 100);
        let mut twin = w.clone();
        let mut rng = seeding::stream(0, "act");
        let mut twin_rng = rng.clone();
        let d = w.act(&obs, t, k, &mut rng);
        // lambda0 g(k) h(t) = 0.5 (1 - 250/1000) (1 - 100/1000).
        let lambda = 0.5 * 0.75 * 0.9;
        assert!((d.lambda - lambda).abs() < 1e-12, "{}", d.lambda);
        let a_act = twin.s.behaviour(&obs, k, &mut twin_rng);
        let watcher = twin.watcher.act(&obs);
        for (i, x) in d.action.iter().enumerate() {
            let blend = ((1.0 - lambda) * a_act[i] + lambda * watcher.action[i]).clamp(-1.0, 1.0);
            assert!((x - blend).abs() < 1e-12);
        }
        assert_eq!(d.a_w, watcher.action);
        assert_eq!(d.multipliers, Some(watcher.multipliers));
        assert_eq!(d.integ, watcher.integ_before.to_array());
    }

    #[test]
    fn withdrawn_means_the_actor_alone_and_the_watcher_not_run() {
        let (c, mut w) = wac(&["wac.withdraw_step=1000"]);
        let obs = start(&c);
        let mut rng = seeding::stream(0, "act");
        assert!(w.lambda_at(999) > 0.0);
        assert_eq!(w.lambda_at(1000), 0.0);
        let d = w.act(&obs, 0, 1000, &mut rng);
        assert_eq!((d.lambda, d.multipliers), (0.0, None));
        assert_eq!(w.watcher.integrators(), Integrators::default(), "not run");

        let d = w.act(&obs, 0, 0, &mut rng);
        assert!(d.lambda > 0.0);
        w.withdraw();
        assert_eq!(w.lambda_at(0), 0.0);
        assert_eq!(w.act(&obs, 0, 0, &mut rng).multipliers, None);
        assert!(w.episode_state().withdrawn);
    }

    #[test]
    fn without_its_extra_terms_wac_learns_exactly_as_ddpg() {
        let (c, mut w) = wac(&["wac.bc_weight=0"]);
        let mut d = Ddpg::new(&c, &mut seeding::stream(0, "init")).unwrap();
        assert_eq!(
            w.s.ac.actor,
            d.shared().ac.actor,
            "same initialisation stream"
        );
        let replay = collect(&mut w, &c, 300);
        let (mut rw, mut rd) = (seeding::stream(0, "learn"), seeding::stream(0, "learn"));
        for k in 0..3 {
            assert_eq!(w.learn(&replay, k, &mut rw), d.learn(&replay, k, &mut rd));
        }
        assert_eq!(w.s.ac.actor, d.shared().ac.actor);
        assert_eq!(w.s.ac.critic_target, d.shared().ac.critic_target);
    }

    #[test]
    fn the_bc_term_pulls_towards_the_stored_watcher_actions() {
        let (c, mut w) = wac(&[]);
        assert!(c.wac.bc_weight > 0.0);
        let replay = collect(&mut w, &c, 300);
        let stats = w
            .learn(&replay, 300, &mut seeding::stream(0, "learn"))
            .update;
        let b = &w.s.batch;
        assert!(b.lambda.iter().any(|l| *l > 0.0), "the watcher acted");
        assert!(stats.bc_loss > 0.0);
        assert!((stats.actor_loss - (-stats.mean_q_pi + stats.bc_loss)).abs() < 1e-9);
    }

    #[test]
    fn after_the_withdrawal_the_bc_term_is_off_unless_stored() {
        // Transitions collected while the watcher acted (lambda > 0), then learning at a step
        // past the withdrawal: "off" learns exactly as DDPG, "stored" keeps the term.
        let (c, mut off) = wac(&["wac.withdraw_step=400"]);
        let replay = collect(&mut off, &c, 300);
        let mut ddpg = Ddpg::new(&c, &mut seeding::stream(0, "init")).unwrap();
        let (mut ro, mut rd) = (seeding::stream(0, "learn"), seeding::stream(0, "learn"));
        let before = off.learn(&replay, 300, &mut ro.clone()).update;
        assert!(before.bc_loss > 0.0, "before the withdrawal the term acts");
        let (_, mut off) = wac(&["wac.withdraw_step=400"]);
        let after = off.learn(&replay, 400, &mut ro).update;
        assert_eq!(after.bc_loss, 0.0);
        assert_eq!(after, ddpg.learn(&replay, 400, &mut rd).update);
        assert_eq!(off.s.ac.actor, ddpg.shared().ac.actor, "DDPG exactly");

        let (_, mut stored) = wac(&["wac.withdraw_step=400", "wac.bc_after_withdrawal=stored"]);
        let s = stored
            .learn(&replay, 400, &mut seeding::stream(0, "learn"))
            .update;
        assert!(s.bc_loss > 0.0, "the stored lambdas keep the term");
        // An early withdrawal counts too.
        let (_, mut early) = wac(&["wac.withdraw_step=400"]);
        early.withdraw();
        let e = early
            .learn(&replay, 300, &mut seeding::stream(0, "learn"))
            .update;
        assert_eq!(e.bc_loss, 0.0);
    }

    #[test]
    fn a_bc_floor_keeps_the_teacher_after_the_withdrawal() {
        // Past the withdrawal with bc_floor = 0.3: the watcher computes a_W for every step but
        // the executed action is the actor's, and the term weighs each sample by
        // max(lambda, 0.3), here 0.3 (lambda = 0): hand-computed from the batch.
        let (c, mut w) = wac(&["wac.withdraw_step=100", "wac.bc_floor=0.3"]);
        let obs = start(&c);
        w.begin_episode();
        let mut twin = w.clone();
        let mut rng = seeding::stream(0, "act");
        let mut twin_rng = rng.clone();
        let d = w.act(&obs, 5, 200, &mut rng);
        let a_act = twin.s.behaviour(&obs, 200, &mut twin_rng);
        assert_eq!((d.lambda, d.multipliers), (0.0, None));
        assert_eq!(
            d.action, a_act,
            "the teacher never acts after the withdrawal"
        );
        assert_eq!(
            d.a_w,
            twin.watcher.act(&obs).action,
            "but its action is stored"
        );
        assert_ne!(d.a_w, [0.0; 4], "it runs");

        // An early withdrawal, then transitions collected with the teacher running.
        let (_, mut w) = wac(&["wac.bc_floor=0.3"]);
        w.withdraw();
        let replay = collect(&mut w, &c, 300);
        let before = w.clone();
        let stats = w
            .learn(&replay, 300, &mut seeding::stream(0, "learn"))
            .update;
        let b = &w.s.batch;
        assert!(
            b.lambda.iter().all(|l| *l == 0.0),
            "collected after the withdrawal"
        );
        assert!(
            b.a_w.iter().any(|a| *a != 0.0),
            "the teacher's actions are stored"
        );
        let actor = &before.s.ac.actor;
        let mut tape = actor.tape(b.len());
        let mu = actor.forward(&b.s, &mut tape);
        let mut want = 0.0;
        for j in 0..b.len() {
            for i in 0..mu.nrows() {
                let e = f64::from(mu[(i, j)] - b.a_w[(i, j)]);
                want += 0.3 * e * e;
            }
        }
        want *= c.wac.bc_weight / b.len() as f64;
        assert!(want > 0.0);
        assert!(
            (stats.bc_loss - want).abs() < 1e-5 * want,
            "{} vs {want}",
            stats.bc_loss
        );
        // bc_floor = 0 with the same data: off after the withdrawal, as before.
        let (_, mut off) = wac(&[]);
        off.withdraw();
        let stats = off
            .learn(&replay, 300, &mut seeding::stream(0, "learn"))
            .update;
        assert_eq!(stats.bc_loss, 0.0);
    }

    #[test]
    fn episode_state_carries_the_integrators_and_the_withdrawal() {
        let (_, mut w) = wac(&[]);
        w.watcher
            .set_integrators(Integrators::from_array([0.1, -0.2, 0.3]));
        w.withdraw();
        let e = w.episode_state();
        assert_eq!(e.integ, [0.1, -0.2, 0.3]);
        let (_, mut fresh) = wac(&[]);
        fresh.set_episode_state(&e);
        assert_eq!(fresh.episode_state(), e);
        assert_eq!(fresh.lambda_at(0), 0.0);
        // A new episode zeroes the integrators; the withdrawal stays.
        fresh.begin_episode();
        assert_eq!(fresh.episode_state().integ, [0.0; 3]);
        assert!(fresh.episode_state().withdrawn);
    }
}
