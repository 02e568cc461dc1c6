//! `[td3]`: TD3's target policy smoothing (docs/method.md §4.1). Its policy delay is
//! `train.actor_every`, shared with the other learners.

use serde::{Deserialize, Serialize};

use super::Validator;

/// TD3's target policy smoothing. Used only by `algo = "td3"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Td3Config {
    /// sigma_t: standard deviation of the Gaussian noise added to the target actor's action in
    /// the TD target, per component (normalised action units; 0: no smoothing).
    pub target_noise: f64,
    /// c: that noise is clipped to [-c, c] before it is added.
    pub noise_clip: f64,
}

impl Td3Config {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.nonneg("td3.target_noise", self.target_noise);
        v.nonneg("td3.noise_clip", self.noise_clip);
    }
}

#[cfg(test)]
mod tests {
    use crate::config::{Config, ConfigBuilder};

    fn error(set: &str) -> String {
        let mut b = ConfigBuilder::new();
        b.set(set).unwrap();
        b.build().unwrap_err().to_string()
    }

    #[test]
    fn td3_defaults_are_the_paper_s_and_bad_values_are_refused_by_key() {
        let c = Config::embedded().td3;
        assert_eq!((c.target_noise, c.noise_clip), (0.2, 0.5));
        for key in ["td3.target_noise", "td3.noise_clip"] {
            for v in ["-0.1", "inf", "-inf", "nan"] {
                let e = error(&format!("{key}={v}"));
                assert!(
                    e.contains(&format!("--set {key}={v}: {key} = "))
                        && e.contains("must be finite and >= 0"),
                    "{key}={v}: {e}"
                );
            }
            let mut b = ConfigBuilder::new();
            b.set(&format!("{key}=0")).unwrap();
            assert!(b.build().is_ok(), "{key}=0 is allowed");
        }
    }
}
