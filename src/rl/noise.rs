//! Exploration noise in normalised action units: Ornstein-Uhlenbeck and Gaussian.
//!
//! One independent process per motor. OU follows docs/method.md §2.4:
//! n <- n + theta (mu - n) dt + sigma sqrt(dt) eps, with dt in env steps (1 by default, so the
//! correlation time is 1/theta steps, about 6.7). The noise is reset to mu at every episode
//! start. An optional linear decay scales sigma from 1 to `sigma_final_fraction` over
//! `decay_steps` global steps. The state is plain data so checkpoints can carry it.

use rand::RngExt;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::{NoiseConfig, NoiseKind};
use crate::seeding::Rng;
use crate::task::{ACT_DIM, Action};

/// Exploration noise for the four motors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    cfg: NoiseConfig,
    /// Current OU state (zero for Gaussian noise).
    pub state: Action,
}

impl Noise {
    /// Noise with the given (validated) parameters, at its reset value.
    pub fn new(cfg: &NoiseConfig) -> Noise {
        Noise {
            cfg: cfg.clone(),
            state: [cfg.mu; ACT_DIM],
        }
    }

    /// Reset to mu (every episode start).
    pub fn reset(&mut self) {
        self.state = [self.cfg.mu; ACT_DIM];
    }

    /// The noise scale sigma at global step `k` (after the optional linear decay).
    pub fn sigma(&self, k: u64) -> f64 {
        let c = &self.cfg;
        if c.decay_steps == 0 {
            return c.sigma;
        }
        let f = (k as f64 / c.decay_steps as f64).min(1.0);
        c.sigma * (1.0 - f * (1.0 - c.sigma_final_fraction))
    }

    /// The stationary standard deviation of the noise at global step `k` (logged).
    pub fn stationary_std(&self, k: u64) -> f64 {
        let s = self.sigma(k);
        match self.cfg.kind {
            NoiseKind::Gaussian => s,
            NoiseKind::Ou => {
                let (th, dt) = (self.cfg.theta, self.cfg.dt);
                s * (dt / (1.0 - (1.0 - th * dt).powi(2))).sqrt()
            }
        }
    }

    /// Draw the next noise sample at global step `k`.
    pub fn sample(&mut self, k: u64, rng: &mut Rng) -> Action {
        let s = self.sigma(k);
        let c = &self.cfg;
        match c.kind {
            NoiseKind::Gaussian => {
                std::array::from_fn(|_| s * rng.sample::<f64, _>(StandardNormal))
            }
            NoiseKind::Ou => {
                let sq = c.dt.sqrt();
                for n in &mut self.state {
                    let eps: f64 = rng.sample(StandardNormal);
                    *n += c.theta * (c.mu - *n) * c.dt + s * sq * eps;
                }
                self.state
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::seeding;

    fn stats(kind: NoiseKind, theta: f64, sigma: f64, dt: f64) -> (f64, f64, f64, Noise) {
        let mut cfg = Config::embedded().noise;
        cfg.kind = kind;
        cfg.theta = theta;
        cfg.sigma = sigma;
        cfg.dt = dt;
        let mut n = Noise::new(&cfg);
        let mut rng = seeding::stream(11, "noise-test");
        for _ in 0..1000 {
            n.sample(0, &mut rng);
        }
        let samples: Vec<f64> = (0..400_000).map(|_| n.sample(0, &mut rng)[2]).collect();
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        let var = samples.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / samples.len() as f64;
        let cov1 = samples
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (samples.len() - 1) as f64;
        (mean, var.sqrt(), cov1 / var, n)
    }

    #[test]
    fn ou_statistics_match_the_closed_form() {
        // Discrete OU: stationary var = sigma^2 dt / (1 - (1 - theta dt)^2), lag-1
        // autocorrelation 1 - theta dt. Default: std about 0.38, correlation time 6.7 steps.
        let (mean, std, rho, n) = stats(NoiseKind::Ou, 0.15, 0.2, 1.0);
        let want_std = (0.04f64 / (1.0 - 0.85f64.powi(2))).sqrt();
        assert!((want_std - 0.3796).abs() < 1e-3);
        assert!((n.stationary_std(0) - want_std).abs() < 1e-12);
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((std - want_std).abs() < 0.01, "std {std} vs {want_std}");
        assert!((rho - 0.85).abs() < 0.01, "lag-1 autocorrelation {rho}");
    }

    #[test]
    fn gaussian_noise_is_white() {
        let (mean, std, rho, _) = stats(NoiseKind::Gaussian, 0.15, 0.1, 1.0);
        assert!(mean.abs() < 0.002 && (std - 0.1).abs() < 0.002 && rho.abs() < 0.01);
    }

    #[test]
    fn reset_and_decay() {
        let mut cfg = Config::embedded().noise;
        cfg.decay_steps = 100;
        cfg.sigma_final_fraction = 0.25;
        let mut n = Noise::new(&cfg);
        let mut rng = seeding::stream(1, "x");
        n.sample(0, &mut rng);
        assert_ne!(n.state, [0.0; 4]);
        n.reset();
        assert_eq!(n.state, [0.0; 4]);
        assert_eq!(n.sigma(0), cfg.sigma);
        assert!((n.sigma(50) - cfg.sigma * 0.625).abs() < 1e-12);
        assert!((n.sigma(1000) - cfg.sigma * 0.25).abs() < 1e-12);
    }
}
