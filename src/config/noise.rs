//! `[noise]`: exploration noise (Ornstein-Uhlenbeck or Gaussian) and its decay.

use serde::{Deserialize, Serialize};

use super::Validator;

/// Kind of exploration noise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseKind {
    /// Ornstein-Uhlenbeck, one process per motor.
    Ou,
    /// Independent Gaussian noise.
    Gaussian,
}

/// Exploration noise, in normalised action units (docs/method.md §2.4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseConfig {
    /// Kind of noise.
    pub kind: NoiseKind,
    /// OU mean (and reset value).
    pub mu: f64,
    /// OU mean-reversion rate, per unit of `dt`.
    pub theta: f64,
    /// Noise scale (OU diffusion, or Gaussian standard deviation).
    pub sigma: f64,
    /// OU time step, in env steps.
    pub dt: f64,
    /// Global steps over which sigma decays linearly (0: no decay).
    pub decay_steps: u64,
    /// Fraction of sigma left after the decay.
    pub sigma_final_fraction: f64,
}

impl NoiseConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.finite("noise.mu", self.mu);
        v.nonneg("noise.sigma", self.sigma);
        v.positive("noise.dt", self.dt);
        if self.kind == NoiseKind::Ou {
            v.check(
                "noise.theta",
                self.theta,
                self.theta > 0.0 && self.theta * self.dt < 2.0,
                "must be > 0 with theta * dt < 2 (a stable process)",
            );
        }
        v.range(
            "noise.sigma_final_fraction",
            self.sigma_final_fraction,
            0.0,
            1.0,
        );
    }
}
