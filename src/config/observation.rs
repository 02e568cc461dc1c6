//! `[observation]`: what the policy's networks see (the layout built by
//! [`crate::observation::ObsBuilder`] in training, evaluation and `wac fly` alike).

use serde::{Deserialize, Serialize};

use super::Validator;

/// The layout of the network observation. Every layout starts with RLSchool's 16 values, so
/// the watcher and the PID read the same first 16 channels whatever the layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObsLayout {
    /// RLSchool's 16 values (the paper's).
    Rlschool,
    /// The 16 values, then the integrals of the height error and of the horizontal position
    /// error (heading frame, as the PID's), 19 values.
    Integral,
    /// `integral`, then the previous normalised action, 23 values.
    Extended,
}

impl ObsLayout {
    /// The name as written in the configuration.
    pub fn name(self) -> &'static str {
        match self {
            ObsLayout::Rlschool => "rlschool",
            ObsLayout::Integral => "integral",
            ObsLayout::Extended => "extended",
        }
    }
}

/// What the policy sees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservationConfig {
    /// The layout.
    pub layout: ObsLayout,
    /// Clamp of every integral, m s (anti-windup, as `pid.integral_max`).
    pub integral_max: f64,
}

impl ObservationConfig {
    pub(super) fn validate(&self, v: &mut Validator) {
        v.positive("observation.integral_max", self.integral_max);
    }
}
