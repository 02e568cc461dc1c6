//! Adam (Kingma and Ba 2015) as `torch.optim.Adam` computes it, over a flat parameter vector.
//!
//! Per step k (from 1): `g <- g + wd p`; `m <- m + (1 - b1)(g - m)`; `v <- b2 v + (1 - b2) g^2`;
//! `p <- p - (lr / (1 - b1^k)) m / (sqrt(v) / sqrt(1 - b2^k) + eps)`. The bias corrections are
//! computed in f64 whatever the parameter type. The moments and the step count can be saved
//! beside the weights ([`Adam::save_to`]) so training resumes exactly.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::nn::float::Float;
use crate::nn::kernels::{AdamStep, adam_update};
use crate::nn::store::{TensorSet, TensorSlot};

/// Adam's hyperparameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f64,
    /// Decay of the first moment (0.9).
    pub beta1: f64,
    /// Decay of the second moment (0.999).
    pub beta2: f64,
    /// Added to the denominator (1e-8).
    pub eps: f64,
    /// L2 weight decay added to the gradient, as torch's `weight_decay` (0: off).
    pub weight_decay: f64,
}

impl AdamConfig {
    /// torch's defaults with learning rate `lr`: betas (0.9, 0.999), eps 1e-8, no weight decay.
    pub fn with_lr(lr: f64) -> Self {
        AdamConfig {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

/// The optimiser state for one flat parameter vector.
#[derive(Clone, Debug, PartialEq)]
pub struct Adam<T> {
    /// Hyperparameters (may be changed between steps, e.g. a learning-rate schedule).
    pub config: AdamConfig,
    m: Vec<T>,
    v: Vec<T>,
    step: u64,
}

impl<T: Float> Adam<T> {
    /// A fresh state (zero moments, step 0) for `n` parameters.
    pub fn new(n: usize, config: AdamConfig) -> Self {
        Adam {
            config,
            m: vec![T::zero(); n],
            v: vec![T::zero(); n],
            step: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }
    /// First moments (same layout as the parameters).
    pub fn exp_avg(&self) -> &[T] {
        &self.m
    }
    /// Second moments.
    pub fn exp_avg_sq(&self) -> &[T] {
        &self.v
    }

    /// One step: update `params` in place from `grads`. Panics if the lengths differ from the
    /// state's.
    pub fn step(&mut self, params: &mut [T], grads: &[T]) {
        assert!(
            params.len() == self.m.len() && grads.len() == self.m.len(),
            "Adam: parameter count changed"
        );
        let consts = self.begin_step();
        adam_update(params, grads, &mut self.m, &mut self.v, consts);
    }

    /// Count one step and return its constants, for callers that apply the step themselves in
    /// parts ([`crate::nn::kernels::adam_serial`] on disjoint ranges, with [`Adam::moments_mut`]):
    /// the same numbers as [`Adam::step`].
    pub(crate) fn begin_step(&mut self) -> AdamStep<T> {
        self.step += 1;
        let c = self.config;
        let k = self.step.min(i32::MAX as u64) as i32;
        let bc1 = 1.0 - c.beta1.powi(k);
        let bc2 = 1.0 - c.beta2.powi(k);
        AdamStep {
            one_minus_beta1: T::of_f64(1.0 - c.beta1),
            beta2: T::of_f64(c.beta2),
            one_minus_beta2: T::of_f64(1.0 - c.beta2),
            step_size: T::of_f64(c.lr / bc1),
            inv_bc2_sqrt: T::of_f64(1.0 / bc2.sqrt()),
            eps: T::of_f64(c.eps),
            weight_decay: T::of_f64(c.weight_decay),
        }
    }

    /// The first and second moments, mutable (see [`Adam::begin_step`]).
    pub(crate) fn moments_mut(&mut self) -> (&mut [T], &mut [T]) {
        (&mut self.m, &mut self.v)
    }

    /// Write the moments as `{prefix}.exp_avg.{slot}` and `{prefix}.exp_avg_sq.{slot}` in the
    /// parameters' shapes (`slots` from the network's `tensors()`), and metadata
    /// `{prefix}.step` and `{prefix}.config` (JSON hyperparameters, for information).
    pub fn save_to(&self, set: &mut TensorSet, prefix: &str, slots: &[TensorSlot]) -> Result<()> {
        set.insert_flat(&format!("{prefix}.exp_avg"), slots, &self.m)?;
        set.insert_flat(&format!("{prefix}.exp_avg_sq"), slots, &self.v)?;
        set.set_meta(&format!("{prefix}.step"), self.step.to_string());
        let cfg = serde_json::to_string(&self.config)
            .map_err(|e| Error::Model(format!("Adam config: {e}")))?;
        set.set_meta(&format!("{prefix}.config"), cfg);
        Ok(())
    }

    /// Restore the moments and step count saved under `prefix`; the hyperparameters stay as
    /// they are (the run's configuration decides them). Nothing changes on error.
    pub fn load_from(&mut self, set: &TensorSet, prefix: &str, slots: &[TensorSlot]) -> Result<()> {
        let key = format!("{prefix}.step");
        let raw = set.require_meta(&key)?;
        let step: u64 = raw.parse().map_err(|_| {
            Error::Model(format!(
                "{}: metadata `{key}` = `{raw}` is not a step count",
                set.origin()
            ))
        })?;
        let mut m = self.m.clone();
        let mut v = self.v.clone();
        set.read_flat(&format!("{prefix}.exp_avg"), slots, &mut m)?;
        set.read_flat(&format!("{prefix}.exp_avg_sq"), slots, &mut v)?;
        if v.iter().any(|x| x.as_f64() < 0.0) {
            return Err(Error::Model(format!(
                "{}: `{prefix}.exp_avg_sq` has negative values",
                set.origin()
            )));
        }
        self.m = m;
        self.v = v;
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_against_the_gradient_sign() {
        let mut opt = Adam::<f64>::new(3, AdamConfig::with_lr(0.1));
        let mut p = vec![1.0, -1.0, 0.0];
        opt.step(&mut p, &[2.0, -0.5, 0.0]);
        // m_hat = g, v_hat = g^2, so the step is lr * g / (|g| + eps).
        assert!(
            (p[0] - 0.9).abs() < 1e-7 && (p[1] + 0.9).abs() < 1e-7 && p[2] == 0.0,
            "{p:?}"
        );
        assert_eq!(opt.steps(), 1);
    }

    #[test]
    fn weight_decay_adds_to_the_gradient() {
        let mut cfg = AdamConfig::with_lr(0.1);
        cfg.weight_decay = 1.0;
        let mut opt = Adam::<f64>::new(1, cfg);
        let mut p = vec![2.0];
        opt.step(&mut p, &[0.0]);
        assert!((p[0] - 1.9).abs() < 1e-9);
    }
}
