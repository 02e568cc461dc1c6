//! What flies the vehicle: the [`Policy`] interface and the PID behind it.
//!
//! Evaluation, `wac sim`, `wac fly` and `wac sitl` fly anything that maps an observation to
//! four motor voltages: a trained actor (wrapped with its action map) or the nominal PID.

use crate::config::Config;
use crate::nn::{ActorInference, Mlp, Real};
use crate::observation::{MAX_OBS, NetObs, ObsBuilder};
use crate::pid::{Gains, Limits, Pid};
use crate::task::{Action, ActionMapper, Obs};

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
            gains: config.pid.gains,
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

/// A trained actor as a [`Policy`]: the deterministic mu(s) of the network observation of
/// `config.observation` (built by the same [`ObsBuilder`] as in training, reset with the
/// policy), mapped to volts by the task's action map. Allocates nothing per call.
#[derive(Clone, Debug)]
pub struct ActorPolicy {
    infer: ActorInference<Real>,
    mapper: ActionMapper,
    builder: ObsBuilder,
    last: NetObs,
    name: String,
}

impl ActorPolicy {
    /// Wrap `actor` (copied) with the observation layout and the action map of `config`;
    /// fails if the actor's input is not that layout's.
    pub fn new(actor: &Mlp<Real>, config: &Config, name: &str) -> crate::Result<Self> {
        let builder = ObsBuilder::new(config);
        Ok(ActorPolicy {
            infer: ActorInference::new(actor, builder.dim())?,
            mapper: ActionMapper::for_task(&config.task, &config.airframe),
            builder,
            last: [0.0; MAX_OBS],
            name: name.to_string(),
        })
    }

    /// The actor's normalised action for the sensor observation `obs` (advances the
    /// observation builder: one call per control step).
    pub fn action(&mut self, obs: &Obs) -> Action {
        self.last = self.builder.build(obs);
        let a = self.infer.forward(&self.last[..self.builder.dim()]);
        self.builder.executed(&a);
        a
    }

    /// The network observation the last action was computed from.
    pub fn last_input(&self) -> &[f64] {
        &self.last[..self.builder.dim()]
    }
}

impl Policy for ActorPolicy {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self) {
        self.builder.reset();
    }
    fn act(&mut self, obs: &Obs) -> Action {
        let a = self.action(obs);
        self.mapper.volts(&a)
    }
}

/// A policy flown on another airframe than its own: its motor command, normalised over its
/// training airframe's command range to u in [0, 1] (what `wac fly` sends PX4), becomes the
/// flight airframe's command u over that one's range. For a throttle airframe the range is
/// [0, 1], so a volts policy's U becomes (U - U_min) / (U_max - U_min). `wac eval
/// --foreign-airframe` (the transfer experiment of docs/airframes.md).
pub struct Reframed {
    inner: Box<dyn Policy>,
    from: (f64, f64),
    to: (f64, f64),
    name: String,
}

impl Reframed {
    /// Wrap `inner`, trained on `trained`, to fly `flight`.
    pub fn new(
        inner: Box<dyn Policy>,
        trained: &crate::config::Airframe,
        flight: &crate::config::Airframe,
    ) -> Self {
        let name = format!("{} (on {})", inner.name(), flight.motor_model.name());
        Reframed {
            inner,
            from: trained.command_range(),
            to: flight.command_range(),
            name,
        }
    }
}

impl Policy for Reframed {
    fn name(&self) -> &str {
        &self.name
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn act(&mut self, obs: &Obs) -> Action {
        let (a, b) = self.from;
        let (c, d) = self.to;
        self.inner.act(obs).map(|u| c + (u - a) / (b - a) * (d - c))
    }
}
