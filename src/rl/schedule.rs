//! The watcher's blend weight, formula 12 as reconstructed: lambda(k, t) = lambda0 g(k) h(t).
//!
//! g(k) falls over training (k = global env steps, warm-up included) and is cut to zero at the
//! withdrawal step K_w, after which the watcher is not evaluated at all; h(t) falls within an
//! episode (t = step index in the episode, 0..T-1). Shapes are config switches (docs/method.md
//! §5.4): linear or exponential for both, or none within the episode (an ablation).

use crate::config::{Decay, WacConfig};

/// The blend schedule of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    lambda0: f64,
    over_training: Decay,
    within_episode: Decay,
    withdraw_step: u64,
    episode_steps: f64,
    episode_tau: f64,
}

impl Schedule {
    /// The schedule of a (validated) WAC section for episodes of `episode_steps` steps.
    pub fn new(c: &WacConfig, episode_steps: usize) -> Schedule {
        Schedule {
            lambda0: c.lambda0,
            over_training: c.training_decay,
            within_episode: c.episode_decay,
            withdraw_step: c.withdraw_step,
            episode_steps: episode_steps as f64,
            episode_tau: c.episode_tau,
        }
    }

    /// The withdrawal step K_w.
    pub fn withdraw_step(&self) -> u64 {
        self.withdraw_step
    }

    /// g(k): the weight over training, 1 at k = 0, 0 from K_w on.
    pub fn over_training(&self, k: u64) -> f64 {
        if k >= self.withdraw_step {
            return 0.0;
        }
        let x = k as f64 / self.withdraw_step as f64;
        match self.over_training {
            Decay::None => 1.0,
            Decay::Linear => 1.0 - x,
            // kappa = K_w / 3, then the hard cut at K_w.
            Decay::Exponential => (-3.0 * x).exp(),
        }
    }

    /// h(t): the weight within an episode, 1 at t = 0.
    pub fn within_episode(&self, t: usize) -> f64 {
        let t = t as f64;
        match self.within_episode {
            Decay::None => 1.0,
            Decay::Linear => (1.0 - t / self.episode_steps).max(0.0),
            Decay::Exponential => (-t / self.episode_tau).exp(),
        }
    }

    /// lambda(k, t).
    pub fn lambda(&self, k: u64, t: usize) -> f64 {
        let g = self.over_training(k);
        if g == 0.0 {
            return 0.0;
        }
        self.lambda0 * g * self.within_episode(t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn schedule(training: Decay, episode: Decay) -> Schedule {
        let mut c = Config::embedded().wac;
        c.lambda0 = 0.5;
        c.withdraw_step = 300_000;
        c.training_decay = training;
        c.episode_decay = episode;
        c.episode_tau = 250.0;
        Schedule::new(&c, 1000)
    }

    #[test]
    fn linear_schedule_at_chosen_steps() {
        let s = schedule(Decay::Linear, Decay::Linear);
        assert_eq!(s.lambda(0, 0), 0.5);
        assert!((s.lambda(0, 500) - 0.25).abs() < 1e-15);
        assert!((s.lambda(150_000, 0) - 0.25).abs() < 1e-15);
        assert!((s.lambda(150_000, 500) - 0.125).abs() < 1e-15);
        assert!((s.lambda(0, 999) - 0.0005).abs() < 1e-15);
        assert!((s.lambda(299_999, 0) - 0.5 / 300_000.0).abs() < 1e-15);
        assert_eq!(s.lambda(300_000, 0), 0.0);
        assert_eq!(s.lambda(1_000_000, 0), 0.0);
    }

    #[test]
    fn exponential_and_flat_shapes() {
        let s = schedule(Decay::Exponential, Decay::None);
        assert!((s.lambda(100_000, 700) - 0.5 * (-1.0f64).exp()).abs() < 1e-15);
        assert!(s.lambda(299_999, 0) > 0.02);
        assert_eq!(s.lambda(300_000, 0), 0.0, "hard cut at K_w");
        let s = schedule(Decay::Linear, Decay::Exponential);
        assert!((s.lambda(0, 250) - 0.5 * (-1.0f64).exp()).abs() < 1e-15);
    }
}
