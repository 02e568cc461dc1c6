//! The watcher (docs/method.md §5.1-§5.3): the cascaded PID with gains from a gain network.
//!
//! The gain net G(s) (16 -> 32 -> 32 -> 32 -> 7, tanh hidden layers, zero-initialised linear
//! output layer) gives multipliers m_j = 1 + r tanh(o_j) in (1 - r, 1 + r) around the nominal gains, so at the start
//! of training the watcher *is* the nominal PID, exactly. With `gain_net = false` the gains stay
//! nominal (an ablation). Optional online fine-tuning minimises -mean Q(s, a_W(s, I; K(s))) over
//! a replay batch, back through the critic's dQ/da, the PID's d(volts)/d(gains) and the gain net.

use nalgebra::DMatrix;

use crate::config::{Config, WacConfig};
use crate::error::Result;
use crate::nn::{
    Activation, AdamConfig, Float, Mlp, MlpSpec, MlpTape, Network, OutputInit, Real, TensorSet,
};
use crate::pid::{self, GainJacobian, Gains, Integrators, Limits, N_ADJUSTABLE};
use crate::rl::ac::{ActorCritic, MlpLearner};
use crate::rl::replay::Replay;
use crate::seeding::Rng;
use crate::task::{ACT_DIM, Action, ActionMapper, OBS_DIM, Obs};

/// What the watcher said for one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WatcherAction {
    /// The watcher's action, normalised to [-1, 1].
    pub action: Action,
    /// The integrators before this step (stored in replay for fine-tuning).
    pub integ_before: Integrators,
    /// The gain multipliers used.
    pub multipliers: [f64; N_ADJUSTABLE],
}

/// The PID watcher with its gain network.
#[derive(Clone, Debug)]
pub struct Watcher {
    nominal: Gains,
    limits: Limits,
    mapper: ActionMapper,
    range: f64,
    net: Option<MlpLearner<Real>>,
    one: DMatrix<Real>,
    one_tape: Option<MlpTape<Real>>,
    state: Integrators,
    // Fine-tuning workspaces.
    ws_aw: DMatrix<Real>,
    ws_do: DMatrix<Real>,
    ws_jac: Vec<GainJacobian>,
    ws_sat: Vec<[bool; ACT_DIM]>,
}

/// Gain multipliers 1 + range tanh(o_j) from the gain net's raw outputs.
fn multipliers(range: f64, o: impl Fn(usize) -> f64) -> [f64; N_ADJUSTABLE] {
    std::array::from_fn(|j| 1.0 + range * o(j).tanh())
}

impl Watcher {
    /// A watcher for a validated configuration; the gain net is initialised from `rng`
    /// (hidden layers U(+-1/sqrt(fan_in)), output layer zero).
    pub fn new(config: &Config, rng: &mut Rng) -> Watcher {
        let c: &WacConfig = &config.wac;
        let net = c.gain_net.then(|| {
            let spec = MlpSpec::stack(
                OBS_DIM,
                &config.network.watcher_hidden,
                N_ADJUSTABLE,
                Activation::Tanh,
                Activation::Identity,
            );
            let mlp = Mlp::init(spec, OutputInit::Zeros, rng);
            MlpLearner::new(
                mlp,
                AdamConfig::with_lr(c.finetune_lr),
                config.train.batch_size,
            )
        });
        let one_tape = net.as_ref().map(|n| n.net.tape(1));
        let n = config.train.batch_size;
        Watcher {
            nominal: config.pid.gains,
            limits: Limits::new(config),
            mapper: ActionMapper::for_task(&config.task, &config.airframe),
            range: c.multiplier_range,
            net,
            one: DMatrix::zeros(OBS_DIM, 1),
            one_tape,
            state: Integrators::default(),
            ws_aw: DMatrix::zeros(ACT_DIM, n),
            ws_do: DMatrix::zeros(N_ADJUSTABLE, n),
            ws_jac: vec![[[0.0; N_ADJUSTABLE]; ACT_DIM]; n],
            ws_sat: vec![[false; ACT_DIM]; n],
        }
    }

    /// Zero the PID's integrators (every episode start).
    pub fn reset(&mut self) {
        self.state = Integrators::default();
    }

    /// The current integrator state.
    pub fn integrators(&self) -> Integrators {
        self.state
    }

    /// Restore the integrator state (resuming mid-episode).
    pub fn set_integrators(&mut self, s: Integrators) {
        self.state = s;
    }

    /// The gain network, if there is one.
    pub fn gain_net(&self) -> Option<&Mlp<Real>> {
        self.net.as_ref().map(|n| &n.net)
    }

    /// The watcher's action for `obs`; advances the integrators.
    pub fn act(&mut self, obs: &Obs) -> WatcherAction {
        let multipliers = match (&self.net, &mut self.one_tape) {
            (Some(net), Some(tape)) => {
                for (d, &x) in self.one.as_mut_slice().iter_mut().zip(obs) {
                    *d = Real::of_f64(x);
                }
                let out = net.net.forward(&self.one, tape);
                let o: [f64; N_ADJUSTABLE] = std::array::from_fn(|j| out[(j, 0)].as_f64());
                multipliers(self.range, |j| o[j])
            }
            _ => [1.0; N_ADJUSTABLE],
        };
        let gains = self.nominal.scaled(&multipliers);
        let before = self.state;
        let (volts, after) = pid::evaluate(obs, &before, &gains, &self.limits, None);
        self.state = after;
        WatcherAction {
            action: self.mapper.action(&volts),
            integ_before: before,
            multipliers,
        }
    }

    /// One fine-tuning step of the gain net on the minibatch states `s` with the stored
    /// integrators of replay transitions `idx`: minimise -mean Q(s, a_W(s, I; K(s))). Returns
    /// mean Q(s, a_W) before the step, or `None` without a gain net.
    pub fn finetune(
        &mut self,
        s: &DMatrix<Real>,
        idx: &[usize],
        replay: &Replay<Real>,
        ac: &mut ActorCritic<Real>,
    ) -> Option<f64> {
        let q = self.finetune_gradient(s, idx, replay, ac)?;
        let net = self.net.as_mut()?;
        net.step(s, &self.ws_do);
        Some(q)
    }

    /// Forward and backward of the fine-tuning objective without a step: mean Q(s, a_W), with
    /// dL/d(gain-net output) left in the workspace and the parameter gradient of
    /// L = -mean Q(s, a_W) returned by [`Watcher::objective_gradient`].
    fn finetune_gradient(
        &mut self,
        s: &DMatrix<Real>,
        idx: &[usize],
        replay: &Replay<Real>,
        ac: &mut ActorCritic<Real>,
    ) -> Option<f64> {
        let n = s.ncols();
        let net = self.net.as_mut()?;
        if self.ws_aw.ncols() != n {
            self.ws_aw = DMatrix::zeros(ACT_DIM, n);
            self.ws_do = DMatrix::zeros(N_ADJUSTABLE, n);
            self.ws_jac.resize(n, [[0.0; N_ADJUSTABLE]; ACT_DIM]);
            self.ws_sat.resize(n, [false; ACT_DIM]);
        }
        // Forward: gains from the net, then the PID (in f64) with its gain Jacobian.
        let out = net.forward(s);
        let mut obs = [0.0; OBS_DIM];
        for j in 0..n {
            for (d, x) in obs.iter_mut().zip(s.column(j).iter()) {
                *d = x.as_f64();
            }
            let m = multipliers(self.range, |g| out[(g, j)].as_f64());
            let integ = Integrators::from_array(replay.integrators(idx[j]));
            let (volts, _) = pid::evaluate(
                &obs,
                &integ,
                &self.nominal.scaled(&m),
                &self.limits,
                Some(&mut self.ws_jac[j]),
            );
            for (i, u) in volts.iter().enumerate() {
                let a = self.mapper.to_action(*u);
                self.ws_sat[j][i] = a <= -1.0 || a >= 1.0;
                self.ws_aw[(i, j)] = Real::of_f64(a);
            }
        }
        // dQ/da at a = a_W, with the online critic (left unchanged).
        let (mean_q, dq_da) = ac.critic_action_grad(s, &self.ws_aw);
        // Chain: dL/do_g = sum_i (-dQ/da_i / n) (da_i/dU_i) (dU_i/dK_g) (dK_g/do_g).
        let nominal = self.nominal.adjustable();
        for j in 0..n {
            for g in 0..N_ADJUSTABLE {
                let t = out[(g, j)].as_f64().tanh();
                let dk_do = nominal[g] * self.range * (1.0 - t * t);
                let mut acc = 0.0;
                for i in 0..ACT_DIM {
                    if !self.ws_sat[j][i] {
                        let da_du =
                            1.0 / self.mapper.volts_per_unit_at(self.ws_aw[(i, j)].as_f64());
                        acc += -dq_da[(i, j)].as_f64() / n as f64 * da_du * self.ws_jac[j][i][g];
                    }
                }
                self.ws_do[(g, j)] = Real::of_f64(acc * dk_do);
            }
        }
        Some(mean_q)
    }

    /// The parameter gradient of the fine-tuning loss L = -mean Q(s, a_W) at the current gain
    /// net, and mean Q (for tests and diagnostics).
    pub fn objective_gradient(
        &mut self,
        s: &DMatrix<Real>,
        idx: &[usize],
        replay: &Replay<Real>,
        ac: &mut ActorCritic<Real>,
    ) -> Option<(f64, Vec<Real>)> {
        let q = self.finetune_gradient(s, idx, replay, ac)?;
        let net = self.net.as_mut()?;
        Some((q, net.backward(s, &self.ws_do).to_vec()))
    }

    /// The gain net's parameters, mutably (for tests).
    pub fn gain_net_params_mut(&mut self) -> Option<&mut [Real]> {
        self.net.as_mut().map(|n| n.net.params_mut())
    }

    /// Write the gain net and its optimiser into `set` (`watcher`, `watcher_adam`).
    pub fn save_to(&self, set: &mut TensorSet) -> Result<()> {
        if let Some(n) = &self.net {
            n.net.save_to(set, "watcher")?;
            n.opt.save_to(set, "watcher_adam", &n.net.tensors())?;
        }
        Ok(())
    }

    /// Restore what [`Watcher::save_to`] wrote.
    pub fn load_from(&mut self, set: &TensorSet) -> Result<()> {
        if let Some(n) = &mut self.net {
            n.net.load_into(set, "watcher")?;
            let slots = n.net.tensors();
            n.opt.load_from(set, "watcher_adam", &slots)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::policy::{PidPolicy, Policy};
    use crate::seeding;
    use crate::task::HoverTask;
    use rand::RngExt;

    #[test]
    fn finetune_gradient_matches_finite_differences() {
        use crate::nn::{Critic, Mlp, OutputInit};
        use crate::rl::ac::ActorCritic;
        use crate::rl::learner::{actor_spec, critic_spec};
        use crate::rl::replay::Transition;
        let config = crate::rl::learner::testing::config("wac", &[]);
        let mut rng = seeding::stream(3, "ft");
        let mut w = Watcher::new(&config, &mut rng);
        // Give the gain net a non-zero output layer so every multiplier moves.
        for p in w.gain_net_params_mut().unwrap().iter_mut() {
            *p += 0.05 * (rng.random::<f32>() - 0.5);
        }
        // A critic with O(1) output weights, so Q depends visibly on the action.
        let actor = Mlp::init(actor_spec(&config), OutputInit::FanIn, &mut rng);
        let critic = Critic::init(critic_spec(&config), OutputInit::FanIn, &mut rng).unwrap();
        let n = 16;
        let mut ac = ActorCritic::new(
            actor,
            critic,
            false,
            crate::nn::AdamConfig::with_lr(1e-3),
            crate::nn::AdamConfig::with_lr(1e-3),
            n,
        );
        // States near hover (no clamp active), from PID-flown steps.
        let mut task = HoverTask::new(&config);
        let mut pid = PidPolicy::nominal(&config);
        let mut replay = Replay::<Real>::new(4096);
        let mut obs = task.reset_with(
            crate::sim::V3::new(0.2, -0.1, 0.05),
            crate::sim::V3::zeros(),
        );
        let mut integ = [0.0; 3];
        for k in 0..400 {
            let u = pid.act(&obs);
            let s2 = task.step(&u).unwrap().obs;
            if k >= 300 {
                replay.push(&Transition {
                    s: &obs,
                    a: &[0.0; 4],
                    r: 0.0,
                    s2: &s2,
                    terminated: false,
                    truncated: false,
                    lambda: 0.5,
                    a_w: &[0.0; 4],
                    integ,
                });
            }
            integ = [0.01 * (k % 7) as f64, 0.0, 0.0];
            obs = s2;
        }
        let mut b = crate::rl::ac::Minibatch::<Real>::new(OBS_DIM, ACT_DIM, n);
        let mut idx = Vec::new();
        replay.sample(&mut seeding::stream(4, "s"), &mut b, &mut idx, false);
        let (_, grad) = w.objective_gradient(&b.s, &idx, &replay, &mut ac).unwrap();
        let loss = |w: &mut Watcher, ac: &mut ActorCritic<Real>| {
            -w.objective_gradient(&b.s, &idx, &replay, ac).unwrap().0
        };
        let np = grad.len();
        let mut checked = 0;
        for p in (0..np).step_by(np / 61) {
            let eps = 1e-2f32;
            let x0 = w.gain_net_params_mut().unwrap()[p];
            w.gain_net_params_mut().unwrap()[p] = x0 + eps;
            let up = loss(&mut w, &mut ac);
            w.gain_net_params_mut().unwrap()[p] = x0 - eps;
            let down = loss(&mut w, &mut ac);
            w.gain_net_params_mut().unwrap()[p] = x0;
            let fd = (up - down) / (2.0 * f64::from(eps));
            let g = f64::from(grad[p]);
            let tol = 2e-2 * g.abs().max(fd.abs()) + 2e-6;
            assert!(
                (fd - g).abs() <= tol,
                "param {p}: analytic {g:e}, finite difference {fd:e}"
            );
            if g.abs() > 1e-6 {
                checked += 1;
            }
        }
        assert!(
            checked >= 15,
            "only {checked} parameters had a visible gradient"
        );
    }

    #[test]
    fn watcher_at_nominal_multipliers_is_the_plain_pid() {
        let config = Config::embedded();
        let mut w = Watcher::new(&config, &mut seeding::stream(0, "w"));
        let mut pid = PidPolicy::nominal(&config);
        let mapper = ActionMapper::for_task(&config.task, &config.airframe);
        let mut task = HoverTask::new(&config);
        let mut obs = task.reset(&mut seeding::stream(5, "kick"));
        for _ in 0..300 {
            let wa = w.act(&obs);
            assert_eq!(wa.multipliers, [1.0; N_ADJUSTABLE]);
            let u = pid.act(&obs);
            let a = mapper.action(&u);
            for (x, y) in wa.action.iter().zip(a) {
                assert!((x - y).abs() < 1e-12);
            }
            obs = task.step(&mapper.volts(&wa.action)).unwrap().obs;
        }
    }
}
