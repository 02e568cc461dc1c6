//! What flies the vehicle: the [`Policy`] interface and the PID behind it.
//!
//! Evaluation, `wac sim`, `wac fly` and `wac sitl` fly anything that maps an observation to
//! four motor voltages: a trained actor (wrapped with its action map) or the nominal PID.
//!
//! Touches [`crate::task`] (observation and action types) and [`crate::pid`].

use crate::config::Config;
use crate::pid::{Gains, Limits, Pid};
use crate::task::{Action, Obs};

/// A controller for the hover task: observation in, motor volts out.
pub trait Policy {
    /// A short name for reports and logs.
    fn name(&self) -> &str;
    /// Forget any internal state (every episode start).
    fn reset(&mut self);
    /// Motor voltages for this observation.
    fn act(&mut self, obs: &Obs) -> Action;
}

/// The nominal cascaded PID as a [`Policy`].
#[derive(Clone, Debug)]
pub struct PidPolicy {
    pid: Pid,
    gains: Gains,
    name: String,
}

impl PidPolicy {
    /// The PID with the configuration's nominal gains.
    pub fn nominal(config: &Config) -> Self {
        PidPolicy {
            pid: Pid::new(Limits::new(config)),
            gains: Gains::nominal(&config.pid),
            name: "pid".to_string(),
        }
    }
}

impl Policy for PidPolicy {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self) {
        self.pid.reset();
    }
    fn act(&mut self, obs: &Obs) -> Action {
        self.pid.act(obs, &self.gains)
    }
}

/// Load a trained policy from a checkpoint folder or a run folder (its best checkpoint).
///
/// NOTE: placeholder until the training checkpoint format lands; it always fails cleanly.
pub fn load_policy(path: &std::path::Path, _config: &Config) -> crate::Result<Box<dyn Policy>> {
    Err(crate::Error::Model(format!(
        "{}: loading trained policies is not wired yet",
        path.display()
    )))
}
