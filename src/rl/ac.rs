//! The actor-critic update shared by QAC, DDPG, WAC and TD3 (docs/method.md §3-§5).
//!
//! [`ActorCritic`] holds the actor, the critic, optional target copies of both, their two Adam
//! states and every workspace an update needs, sized for the batch, so steady-state updates
//! allocate nothing in this code. An update is built from four pieces, in the DDPG order:
//!
//! 1. [`ActorCritic::td_target`]: y = r + gamma (1 - terminated) Q'(s2, mu'(s2)), with the
//!    target networks (DDPG, WAC) or the online ones (QAC);
//! 2. [`ActorCritic::critic_step`]: one Adam step on mean (Q(s, a) - y)^2;
//! 3. [`ActorCritic::actor_step`]: one Adam step on -mean Q(s, mu(s)) through the just-updated
//!    critic, plus the optional behaviour-cloning term of docs/method.md §5.5;
//! 4. [`ActorCritic::soft_update`]: t <- tau online + (1 - tau) t for both targets.
//!
//! The learners (`rl/qac.rs`, `rl/ddpg.rs`, `rl/wac.rs`, `rl/td3.rs`) call these pieces in that
//! order, each in its own `learn`; there is deliberately no one-call update here, so that what a
//! test or a benchmark measures is the learners' own update. TD3 adds a [`TwinCritic`] (Q2, its
//! target, its Adam state) with [`ActorCritic::add_twin`]: its TD target is
//! [`ActorCritic::td_target_twin`] (the target actor's smoothed action, the smaller of the two
//! target critics), [`ActorCritic::twin_critic_step`] steps Q2 on the same y, and
//! [`ActorCritic::soft_update`] moves Q2's target too. For the watcher's optional fine-tuning,
//! [`ActorCritic::critic_action_grad`] gives dQ/da on any batch without touching the critic, and
//! [`MlpLearner`] is a network with its own Adam state, tape and gradient buffer.
//! A [`Minibatch`] holds samples as matrix columns.

use nalgebra::DMatrix;

use crate::error::Result;
use crate::nn::kernels::{
    GradParts, Mat, col_block, for_rows_of, parts_for, range_of, run_parts, soft_update_serial,
    split_batch as split,
};
use crate::nn::pool::{SendPtr, part_range};
use crate::nn::{
    Adam, AdamConfig, Critic, CriticGrads, CriticTape, Float, Mlp, MlpTape, Network, TensorSet,
};

/// A minibatch of transitions, one sample per column. `r` is already reward-scaled.
#[derive(Clone, Debug, PartialEq)]
pub struct Minibatch<T> {
    /// Observations, obs_dim x n.
    pub s: DMatrix<T>,
    /// Executed (stored) actions, act_dim x n.
    pub a: DMatrix<T>,
    /// Scaled rewards, 1 x n.
    pub r: DMatrix<T>,
    /// Next observations, obs_dim x n.
    pub s2: DMatrix<T>,
    /// 1 where the episode terminated (no bootstrap), else 0; 1 x n.
    pub terminated: DMatrix<T>,
    /// WAC's blend weight lambda of each sample (0 for QAC and DDPG), 1 x n.
    pub lambda: DMatrix<T>,
    /// WAC's watcher action a_W of each sample, act_dim x n.
    pub a_w: DMatrix<T>,
}

impl<T: Float> Minibatch<T> {
    /// A zero batch of `n` samples.
    pub fn new(obs_dim: usize, act_dim: usize, n: usize) -> Self {
        Minibatch {
            s: DMatrix::zeros(obs_dim, n),
            a: DMatrix::zeros(act_dim, n),
            r: DMatrix::zeros(1, n),
            s2: DMatrix::zeros(obs_dim, n),
            terminated: DMatrix::zeros(1, n),
            lambda: DMatrix::zeros(1, n),
            a_w: DMatrix::zeros(act_dim, n),
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.s.ncols()
    }

    /// True if the batch has no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The optional behaviour-cloning term of the actor loss (docs/method.md §5.5):
/// `weight * mean_i[max(lambda_i, floor) |mu(s_i) - a_W,i|^2]`, using the batch's `lambda`
/// and `a_w`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BcTerm {
    /// beta_bc (0 turns the term off).
    pub weight: f64,
    /// Least per-sample weight (`wac.bc_floor`; 0: the stored lambda alone).
    pub floor: f64,
}

impl BcTerm {
    /// The weight of a sample whose stored blend weight is `lambda`: max(lambda, floor).
    fn sample_weight<T: Float>(&self, lambda: T) -> T {
        let floor = T::of_f64(self.floor);
        if lambda < floor { floor } else { lambda }
    }

    /// The term's value for the actor's outputs `mu` (act_dim x n) on `batch`.
    fn loss<T: Float>(&self, mu: &DMatrix<T>, batch: &Minibatch<T>) -> f64 {
        let mut sum = 0.0;
        for j in 0..mu.ncols() {
            let lam = self.sample_weight(batch.lambda[j]);
            for c in 0..mu.nrows() {
                let d = mu[(c, j)] - batch.a_w[(c, j)];
                sum += (lam * d * d).as_f64();
            }
        }
        self.weight * sum * (1.0 / mu.ncols() as f64)
    }
}

/// What one whole update reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Mean of the TD targets y.
    pub mean_y: f64,
    /// Mean Q(s, a) on the batch, before the critic step.
    pub mean_q: f64,
    /// Critic loss mean (Q(s, a) - y)^2, before the step.
    pub critic_loss: f64,
    /// Mean Q(s, mu(s)) through the updated critic, before the actor step.
    pub mean_q_pi: f64,
    /// Actor loss (including the behaviour-cloning term), before the step.
    pub actor_loss: f64,
    /// The behaviour-cloning part of the actor loss (0 without it).
    pub bc_loss: f64,
}

/// Reusable buffers of the update, sized for one batch size.
#[derive(Clone, Debug)]
struct Workspace<T> {
    n: usize,
    atape: MlpTape<T>,
    ctape: CriticTape<T>,
    agrad: Vec<T>,
    cgrad: Vec<T>,
    /// The other parts' shares of `agrad` and `cgrad` (see [`GradParts`]).
    agrad_parts: GradParts<T>,
    cgrad_parts: GradParts<T>,
    dq: Vec<T>,
    da: DMatrix<T>,
}

impl<T: Float> Workspace<T> {
    fn new(actor: &Mlp<T>, critic: &Critic<T>, n: usize) -> Self {
        Workspace {
            n,
            atape: actor.tape(n),
            ctape: critic.tape(n),
            agrad: vec![T::zero(); actor.num_params()],
            cgrad: vec![T::zero(); critic.num_params()],
            agrad_parts: GradParts::new(),
            cgrad_parts: GradParts::new(),
            dq: vec![T::zero(); n],
            da: DMatrix::zeros(critic.spec().act_dim, n),
        }
    }

    /// Resize for batches of `n` (allocates only when `n` changes).
    fn ensure(&mut self, n: usize) {
        if self.n != n {
            self.n = n;
            self.dq.resize(n, T::zero());
            self.da = DMatrix::zeros(self.da.nrows(), n);
        }
    }
}

/// TD3's second critic Q2 (docs/method.md §4.1): the critic's architecture with its own
/// parameters, a target copy Q2' (hard-copied at the start), its own Adam state, and the tape
/// and gradient buffer of its passes.
#[derive(Clone, Debug)]
pub struct TwinCritic<T> {
    /// The second critic Q2.
    pub critic: Critic<T>,
    /// Its target Q2'.
    pub target: Critic<T>,
    /// Adam on Q2.
    pub opt: Adam<T>,
    tape: CriticTape<T>,
    grad: Vec<T>,
    grad_parts: GradParts<T>,
    mean_q: f64,
}

impl<T: Float> TwinCritic<T> {
    /// Mean Q2(s, a) of the last [`ActorCritic::twin_critic_step`] (before it).
    pub fn mean_q(&self) -> f64 {
        self.mean_q
    }
}

/// Actor, critic, optional targets, their optimisers and workspaces.
#[derive(Clone, Debug)]
pub struct ActorCritic<T> {
    /// The actor mu(s).
    pub actor: Mlp<T>,
    /// The critic Q(s, a).
    pub critic: Critic<T>,
    /// The target actor mu' (DDPG, WAC), `None` for QAC.
    pub actor_target: Option<Mlp<T>>,
    /// The target critic Q' (DDPG, WAC), `None` for QAC.
    pub critic_target: Option<Critic<T>>,
    /// Adam on the actor.
    pub actor_opt: Adam<T>,
    /// Adam on the critic.
    pub critic_opt: Adam<T>,
    /// TD3's second critic, its target and its optimiser (`None` but for TD3).
    pub twin: Option<TwinCritic<T>>,
    ws: Workspace<T>,
    mean_q: f64,
    mean_q_pi: f64,
    mean_y: f64,
    bc_loss: f64,
}

impl<T: Float> ActorCritic<T> {
    /// Assemble the learner. With `targets`, the target networks start as hard copies of the
    /// online ones. Workspaces are sized for `batch_size` (other sizes work, and resize once).
    /// Panics if the actor's input or output width does not match the critic's.
    pub fn new(
        actor: Mlp<T>,
        critic: Critic<T>,
        targets: bool,
        actor_opt: AdamConfig,
        critic_opt: AdamConfig,
        batch_size: usize,
    ) -> Self {
        assert!(
            actor.input_dim() == critic.spec().obs_dim
                && actor.output_dim() == critic.spec().act_dim,
            "actor and critic disagree on the observation or action width"
        );
        let ws = Workspace::new(&actor, &critic, batch_size);
        ActorCritic {
            actor_target: targets.then(|| actor.clone()),
            critic_target: targets.then(|| critic.clone()),
            actor_opt: Adam::new(actor.num_params(), actor_opt),
            critic_opt: Adam::new(critic.num_params(), critic_opt),
            twin: None,
            actor,
            critic,
            ws,
            mean_q: 0.0,
            mean_q_pi: 0.0,
            mean_y: 0.0,
            bc_loss: 0.0,
        }
    }

    /// True if the learner has target networks (DDPG, WAC, TD3).
    pub fn has_targets(&self) -> bool {
        self.actor_target.is_some() && self.critic_target.is_some()
    }

    /// Add TD3's second critic `critic2` (its target a hard copy of it, Adam with `opt`).
    /// Panics without target networks or if `critic2`'s architecture is not the critic's.
    pub fn add_twin(&mut self, critic2: Critic<T>, opt: AdamConfig) {
        assert!(
            self.has_targets(),
            "a twin critic needs the target networks"
        );
        assert!(
            critic2.spec() == self.critic.spec(),
            "the twin critic's architecture differs from the critic's"
        );
        self.twin = Some(TwinCritic {
            target: critic2.clone(),
            opt: Adam::new(critic2.num_params(), opt),
            tape: critic2.tape(self.ws.n),
            grad: vec![T::zero(); critic2.num_params()],
            grad_parts: GradParts::new(),
            mean_q: 0.0,
            critic: critic2,
        });
    }

    /// Fill `y` (length n) with the TD targets r + gamma (1 - terminated) Q'(s2, mu'(s2)),
    /// through the targets when `use_targets`, else the online networks (QAC). No gradient
    /// flows through y. Returns mean y. Panics if `use_targets` and there are no targets.
    pub fn td_target(
        &mut self,
        batch: &Minibatch<T>,
        gamma: f64,
        use_targets: bool,
        y: &mut [T],
    ) -> f64 {
        let n = batch.len();
        assert_eq!(y.len(), n, "td_target: y has the wrong length");
        let (actor, critic) = if use_targets {
            match (&self.actor_target, &self.critic_target) {
                (Some(a), Some(c)) => (a, c),
                _ => panic!("td_target with use_targets but no target networks"),
            }
        } else {
            (&self.actor, &self.critic)
        };
        // One pool job: each part runs its batch columns through both targets and writes their
        // y (the same numbers as one thread: see nn::pool).
        let g = T::of_f64(gamma);
        actor.prepare(&mut self.ws.atape, n);
        critic.prepare(&mut self.ws.ctape, n);
        let (atape, ctape) = (&self.ws.atape, &self.ws.ctape);
        let sy = SendPtr(y.as_mut_ptr());
        let (od, ad) = (actor.input_dim(), actor.output_dim());
        let s2 = Mat::col_major(batch.s2.as_slice(), od, n);
        split(n, &|r| {
            // SAFETY: the tapes were prepared for this batch; each part has its own columns of
            // them and of y (in bounds: y has n elements).
            unsafe {
                actor.forward_cols(s2.cols(r.clone()), atape, r.clone());
                let a2 = atape.output_cols(r.clone());
                critic.forward_cols(
                    s2.cols(r.clone()),
                    Mat::col_major(a2, ad, r.len()),
                    ctape,
                    r.clone(),
                );
                let q2 = ctape.q_cols(r.clone());
                let y = range_of(sy, r.clone());
                for (k, i) in r.enumerate() {
                    y[k] = batch.r[i] + g * (T::one() - batch.terminated[i]) * q2[k];
                }
            }
        });
        let sum: f64 = y.iter().map(|v| v.as_f64()).sum();
        self.mean_y = sum / n as f64;
        self.mean_y
    }

    /// TD3's TD targets into `y` (length n): r + gamma (1 - terminated) min(Q1'(s2, a~),
    /// Q2'(s2, a~)) with the smoothed target action a~ = clip(mu'(s2) + noise, -1, 1) per
    /// component; `noise` (act_dim x n) is the smoothing noise, already clipped by the caller.
    /// No gradient flows through y. Returns mean y. Panics without targets or a twin critic.
    ///
    /// One pool job, as [`ActorCritic::td_target`]: each part runs its batch columns through the
    /// target actor and both target critics and writes their y.
    pub fn td_target_twin(
        &mut self,
        batch: &Minibatch<T>,
        gamma: f64,
        noise: &DMatrix<T>,
        y: &mut [T],
    ) -> f64 {
        let n = batch.len();
        assert_eq!(y.len(), n, "td_target_twin: y has the wrong length");
        let (Some(actor), Some(critic), Some(twin)) =
            (&self.actor_target, &self.critic_target, &mut self.twin)
        else {
            panic!("td_target_twin without target networks and a twin critic");
        };
        let (od, ad) = (actor.input_dim(), actor.output_dim());
        assert_eq!(
            noise.shape(),
            (ad, n),
            "td_target_twin: the noise has the wrong shape"
        );
        let g = T::of_f64(gamma);
        let (lo, hi) = (-T::one(), T::one());
        actor.prepare(&mut self.ws.atape, n);
        critic.prepare(&mut self.ws.ctape, n);
        twin.target.prepare(&mut twin.tape, n);
        let (atape, ctape, critic2, ctape2) =
            (&self.ws.atape, &self.ws.ctape, &twin.target, &twin.tape);
        let sy = SendPtr(y.as_mut_ptr());
        let s2 = Mat::col_major(batch.s2.as_slice(), od, n);
        let eps = noise.as_slice();
        split(n, &|r| {
            // SAFETY: the three tapes were prepared for this batch; each part has its own
            // columns of them and of y (in bounds: y has n elements).
            unsafe {
                actor.forward_cols(s2.cols(r.clone()), atape, r.clone());
                let a2 = atape.output_cols(r.clone());
                for (a, e) in a2.iter_mut().zip(&eps[r.start * ad..r.end * ad]) {
                    let v = *a + *e;
                    *a = if v < lo {
                        lo
                    } else if v > hi {
                        hi
                    } else {
                        v
                    };
                }
                let a2 = Mat::col_major(&*a2, ad, r.len());
                critic.forward_cols(s2.cols(r.clone()), a2, ctape, r.clone());
                critic2.forward_cols(s2.cols(r.clone()), a2, ctape2, r.clone());
                let (q1, q2) = (ctape.q_cols(r.clone()), ctape2.q_cols(r.clone()));
                let y = range_of(sy, r.clone());
                for (k, i) in r.enumerate() {
                    let q = if q2[k] < q1[k] { q2[k] } else { q1[k] };
                    y[k] = batch.r[i] + g * (T::one() - batch.terminated[i]) * q;
                }
            }
        });
        let sum: f64 = y.iter().map(|v| v.as_f64()).sum();
        self.mean_y = sum / n as f64;
        self.mean_y
    }

    /// One Adam step of the critic on mean (Q(s, a) - y)^2; returns that loss (before the step).
    ///
    /// Two pool jobs: the forward pass, dL/dQ, the column-wise backward pass and each part's
    /// share of the parameter gradient by batch columns, then the sum of the shares and Adam by
    /// rows; on one part the same numbers as [`ActorCritic::critic_loss_grad`] then
    /// [`Adam::step`], on more the same to rounding (and the same bits run to run).
    pub fn critic_step(&mut self, batch: &Minibatch<T>, y: &[T]) -> f64 {
        self.ws.ensure(batch.len());
        let (loss, mean_q) = regression_step(
            &mut self.critic,
            &mut self.critic_opt,
            &mut self.ws.ctape,
            (&mut self.ws.cgrad, &mut self.ws.cgrad_parts),
            batch,
            y,
        );
        self.mean_q = mean_q;
        loss
    }

    /// [`ActorCritic::critic_step`] for TD3's second critic Q2, on the same targets `y`; returns
    /// its loss (before the step). Panics without a twin critic.
    pub fn twin_critic_step(&mut self, batch: &Minibatch<T>, y: &[T]) -> f64 {
        let twin = self
            .twin
            .as_mut()
            .expect("twin_critic_step without a twin critic");
        let (loss, mean_q) = regression_step(
            &mut twin.critic,
            &mut twin.opt,
            &mut twin.tape,
            (&mut twin.grad, &mut twin.grad_parts),
            batch,
            y,
        );
        twin.mean_q = mean_q;
        loss
    }

    /// The critic loss mean (Q(s, a) - y)^2 and its gradient (critic parameter layout), without
    /// a step.
    pub fn critic_loss_grad(&mut self, batch: &Minibatch<T>, y: &[T]) -> (f64, &[T]) {
        let n = batch.len();
        assert_eq!(y.len(), n, "critic_step: y has the wrong length");
        self.ws.ensure(n);
        let two_over_n = T::of_f64(2.0 / n as f64);
        let (mut loss, mut qsum) = (0.0, 0.0);
        {
            let q = self.critic.forward(&batch.s, &batch.a, &mut self.ws.ctape);
            for i in 0..n {
                let d = q[i] - y[i];
                loss += d.as_f64() * d.as_f64();
                qsum += q[i].as_f64();
                self.ws.dq[i] = two_over_n * d;
            }
        }
        self.mean_q = qsum / n as f64;
        self.critic.backward(
            &batch.s,
            &batch.a,
            &mut self.ws.ctape,
            &self.ws.dq,
            CriticGrads::params(&mut self.ws.cgrad),
        );
        (loss / n as f64, &self.ws.cgrad)
    }

    /// One Adam step of the actor on -mean Q(s, mu(s)) through the current critic (call after
    /// [`ActorCritic::critic_step`]), plus `bc` if given; returns the loss (before the step).
    ///
    /// Two pool jobs: the forward passes of the actor and the critic, dL/da, the
    /// behaviour-cloning term, the actor's column-wise backward pass and each part's share of
    /// its gradient by batch columns, then the sum and Adam by rows; as
    /// [`ActorCritic::critic_step`], the numbers of [`ActorCritic::actor_loss_grad`] then
    /// [`Adam::step`] on one part.
    pub fn actor_step(&mut self, batch: &Minibatch<T>, bc: Option<BcTerm>) -> f64 {
        let n = batch.len();
        self.ws.ensure(n);
        let inv_n = 1.0 / n as f64;
        let bc = bc.filter(|b| b.weight != 0.0);
        let (actor, critic) = (&self.actor, &self.critic);
        let (od, ad) = (actor.input_dim(), actor.output_dim());
        if bc.is_some() {
            assert!(
                batch.lambda.len() == n && batch.a_w.shape() == (ad, n),
                "BC term: lambda or a_w has the wrong shape"
            );
        }
        let scale = T::of_f64(2.0 * bc.map_or(0.0, |b| b.weight) * inv_n);
        let minus_inv_n = T::of_f64(-inv_n);
        actor.prepare(&mut self.ws.atape, n);
        critic.prepare(&mut self.ws.ctape, n);
        let parts = parts_for(n);
        let grads = self.ws.agrad_parts.point(&mut self.ws.agrad, parts);
        let (atape, ctape, grads) = (&self.ws.atape, &self.ws.ctape, &grads);
        let sda = SendPtr(self.ws.da.as_mut_ptr());
        let s = Mat::col_major(batch.s.as_slice(), od, n);
        run_parts(parts, &|part| {
            let r = part_range(n, parts, part);
            let m = r.len();
            // SAFETY: the tapes were prepared for this batch; each part has its own columns of
            // them and of da (ad x n).
            unsafe {
                actor.forward_cols(s.cols(r.clone()), atape, r.clone());
                let mu = atape.output_cols(r.clone());
                critic.forward_cols(
                    s.cols(r.clone()),
                    Mat::col_major(mu, ad, m),
                    ctape,
                    r.clone(),
                );
                ctape.dq_cols(r.clone()).fill(minus_inv_n);
                let da = col_block(sda, ad, r.clone());
                critic.backward_cols_action(ctape, r.clone(), da);
                if let Some(bc) = bc {
                    for (k, jj) in r.clone().enumerate() {
                        let lam = bc.sample_weight(batch.lambda[jj]);
                        for c in 0..ad {
                            let d = mu[k * ad + c] - batch.a_w[(c, jj)];
                            da[k * ad + c] += scale * lam * d;
                        }
                    }
                }
                atape.output_grad_cols(r.clone()).copy_from_slice(da);
                actor.backward_cols(atape, r.clone());
                actor.grad_cols(s.cols(r.clone()), atape, r, grads.part(part));
            }
        });
        let qsum: f64 = self.ws.ctape.q().iter().map(|q| q.as_f64()).sum();
        self.mean_q_pi = qsum * inv_n;
        let mut loss = -self.mean_q_pi;
        if let Some(bc) = bc {
            self.bc_loss = bc.loss(self.ws.atape.output(), batch);
            loss += self.bc_loss;
        } else {
            self.bc_loss = 0.0;
        }
        self.actor.grad_step(grads, &mut self.actor_opt);
        loss
    }

    /// The actor loss (with `bc` if given) through the current critic and its gradient (actor
    /// parameter layout), without a step.
    pub fn actor_loss_grad(&mut self, batch: &Minibatch<T>, bc: Option<BcTerm>) -> (f64, &[T]) {
        let n = batch.len();
        self.ws.ensure(n);
        let inv_n = 1.0 / n as f64;
        let mu = self.actor.forward(&batch.s, &mut self.ws.atape);
        let qsum: f64 = self
            .critic
            .forward(&batch.s, mu, &mut self.ws.ctape)
            .iter()
            .map(|q| q.as_f64())
            .sum();
        self.mean_q_pi = qsum * inv_n;
        self.ws.dq.fill(T::of_f64(-inv_n));
        self.critic.backward(
            &batch.s,
            mu,
            &mut self.ws.ctape,
            &self.ws.dq,
            CriticGrads::action(&mut self.ws.da),
        );
        let mut loss = -self.mean_q_pi;
        if let Some(bc) = bc.filter(|b| b.weight != 0.0) {
            assert!(
                batch.lambda.len() == n && batch.a_w.shape() == mu.shape(),
                "BC term: lambda or a_w has the wrong shape"
            );
            let scale = T::of_f64(2.0 * bc.weight * inv_n);
            for j in 0..n {
                let lam = bc.sample_weight(batch.lambda[j]);
                for c in 0..mu.nrows() {
                    self.ws.da[(c, j)] += scale * lam * (mu[(c, j)] - batch.a_w[(c, j)]);
                }
            }
            self.bc_loss = bc.loss(mu, batch);
            loss += self.bc_loss;
        } else {
            self.bc_loss = 0.0;
        }
        self.actor.backward(
            &batch.s,
            &mut self.ws.atape,
            &self.ws.da,
            &mut self.ws.agrad,
            None,
        );
        (loss, &self.ws.agrad)
    }

    /// Soft update of both targets (and TD3's Q2') towards the online networks (no-op without
    /// targets).
    ///
    /// One pool job for all, split as the Adam steps were (by each layer's output rows, for the
    /// last batch size): each part moves the parameters its core has just written.
    pub fn soft_update(&mut self, tau: f64) {
        let (Some(at), Some(ct)) = (&mut self.actor_target, &mut self.critic_target) else {
            if let Some(t) = &mut self.actor_target {
                t.soft_update_from(&self.actor, tau);
            }
            if let Some(t) = &mut self.critic_target {
                t.soft_update_from(&self.critic, tau);
            }
            return;
        };
        assert!(
            at.spec() == self.actor.spec() && ct.spec() == self.critic.spec(),
            "soft update between networks of different architectures"
        );
        let tau = T::of_f64(tau);
        let critic_slots = self.critic.slots();
        let actor = (
            SendPtr(at.params_mut().as_mut_ptr()),
            self.actor.params(),
            self.actor.slots(),
        );
        let critic = (
            SendPtr(ct.params_mut().as_mut_ptr()),
            self.critic.params(),
            &critic_slots[..],
        );
        // TD3's Q2' in the same job.
        let twin_slots = self.twin.as_ref().map(|tw| tw.critic.slots());
        let twin = match (&mut self.twin, &twin_slots) {
            (Some(tw), Some(slots)) => {
                assert!(
                    tw.target.spec() == tw.critic.spec(),
                    "soft update between networks of different architectures"
                );
                Some((
                    SendPtr(tw.target.params_mut().as_mut_ptr()),
                    tw.critic.params(),
                    &slots[..],
                ))
            }
            _ => None,
        };
        let parts = parts_for(self.ws.n);
        run_parts(parts, &|part| {
            for (t, o, slots) in [Some(actor), Some(critic), twin].into_iter().flatten() {
                for_rows_of(slots, parts, part, &mut |r| {
                    // SAFETY: each part has its own rows of each target (laid out as the
                    // online network, checked by the architectures above).
                    let t = unsafe { range_of(t, r.clone()) };
                    soft_update_serial(t, &o[r], tau);
                });
            }
        });
    }

    /// Mean Q(s, a) of the last critic step (before it).
    pub fn mean_q(&self) -> f64 {
        self.mean_q
    }
    /// Mean Q(s, mu(s)) of the last actor step (before it).
    pub fn mean_q_pi(&self) -> f64 {
        self.mean_q_pi
    }
    /// Mean TD target of the last [`ActorCritic::td_target`].
    pub fn mean_y(&self) -> f64 {
        self.mean_y
    }
    /// The behaviour-cloning part of the last actor loss (0 without the term).
    pub fn bc_loss(&self) -> f64 {
        self.bc_loss
    }

    /// dQ(s_i, a_i)/da_i for every sample (act_dim x n) with the online critic, and mean Q;
    /// the critic is not changed. For the watcher's fine-tuning (docs/method.md §5.3).
    pub fn critic_action_grad(&mut self, s: &DMatrix<T>, a: &DMatrix<T>) -> (f64, &DMatrix<T>) {
        let n = s.ncols();
        self.ws.ensure(n);
        let qsum: f64 = self
            .critic
            .forward(s, a, &mut self.ws.ctape)
            .iter()
            .map(|q| q.as_f64())
            .sum();
        self.ws.dq.fill(T::one());
        self.critic.backward(
            s,
            a,
            &mut self.ws.ctape,
            &self.ws.dq,
            CriticGrads::action(&mut self.ws.da),
        );
        (qsum / n as f64, &self.ws.da)
    }

    /// Write every network and optimiser state into `set`: `actor`, `critic`, `actor_target`,
    /// `critic_target` (when present), `actor_adam`, `critic_adam`, and TD3's `critic2`,
    /// `critic2_target`, `critic2_adam` (with a twin critic).
    pub fn save_to(&self, set: &mut TensorSet) -> Result<()> {
        self.actor.save_to(set, "actor")?;
        self.critic.save_to(set, "critic")?;
        if let Some(t) = &self.actor_target {
            t.save_to(set, "actor_target")?;
        }
        if let Some(t) = &self.critic_target {
            t.save_to(set, "critic_target")?;
        }
        self.actor_opt
            .save_to(set, "actor_adam", &self.actor.tensors())?;
        self.critic_opt
            .save_to(set, "critic_adam", &self.critic.tensors())?;
        if let Some(tw) = &self.twin {
            tw.critic.save_to(set, "critic2")?;
            tw.target.save_to(set, "critic2_target")?;
            tw.opt.save_to(set, "critic2_adam", &tw.critic.tensors())?;
        }
        Ok(())
    }

    /// Restore everything [`ActorCritic::save_to`] wrote, checking every architecture. On
    /// error nothing changes.
    pub fn load_from(&mut self, set: &TensorSet) -> Result<()> {
        let mut next = self.clone();
        next.actor.load_into(set, "actor")?;
        next.critic.load_into(set, "critic")?;
        if let Some(t) = &mut next.actor_target {
            t.load_into(set, "actor_target")?;
        }
        if let Some(t) = &mut next.critic_target {
            t.load_into(set, "critic_target")?;
        }
        let (at, ct) = (next.actor.tensors(), next.critic.tensors());
        next.actor_opt.load_from(set, "actor_adam", &at)?;
        next.critic_opt.load_from(set, "critic_adam", &ct)?;
        if let Some(tw) = &mut next.twin {
            tw.critic.load_into(set, "critic2")?;
            tw.target.load_into(set, "critic2_target")?;
            let t2 = tw.critic.tensors();
            tw.opt.load_from(set, "critic2_adam", &t2)?;
        }
        *self = next;
        Ok(())
    }
}

/// One Adam step of `critic` (optimiser `opt`, workspaces `tape` and `grad`) on
/// mean (Q(s, a) - y)^2: the body of [`ActorCritic::critic_step`] and of
/// [`ActorCritic::twin_critic_step`]. Returns the loss and mean Q, both before the step.
fn regression_step<T: Float>(
    critic: &mut Critic<T>,
    opt: &mut Adam<T>,
    tape: &mut CriticTape<T>,
    (grad, grad_parts): (&mut [T], &mut GradParts<T>),
    batch: &Minibatch<T>,
    y: &[T],
) -> (f64, f64) {
    let n = batch.len();
    assert_eq!(y.len(), n, "critic_step: y has the wrong length");
    let two_over_n = T::of_f64(2.0 / n as f64);
    critic.prepare(tape, n);
    let parts = parts_for(n);
    let grads = grad_parts.point(grad, parts);
    {
        let (critic, ctape, grads) = (&*critic, &*tape, &grads);
        let (od, ad) = (critic.spec().obs_dim, critic.spec().act_dim);
        let (s, a) = (
            Mat::col_major(batch.s.as_slice(), od, n),
            Mat::col_major(batch.a.as_slice(), ad, n),
        );
        run_parts(parts, &|part| {
            let r = part_range(n, parts, part);
            // SAFETY: the tape was prepared for this batch; each part has its own columns and
            // its own gradient buffer.
            unsafe {
                critic.forward_cols(s.cols(r.clone()), a.cols(r.clone()), ctape, r.clone());
                let (q, dq) = (ctape.q_cols(r.clone()), ctape.dq_cols(r.clone()));
                for ((dqi, qi), yi) in dq.iter_mut().zip(q.iter()).zip(&y[r.clone()]) {
                    *dqi = two_over_n * (*qi - *yi);
                }
                critic.backward_cols_params(ctape, r.clone());
                critic.grad_cols(
                    s.cols(r.clone()),
                    a.cols(r.clone()),
                    ctape,
                    r,
                    grads.part(part),
                );
            }
        });
    }
    let (mut loss, mut qsum) = (0.0, 0.0);
    for (q, yi) in tape.q().iter().zip(y) {
        let d = *q - *yi;
        loss += d.as_f64() * d.as_f64();
        qsum += q.as_f64();
    }
    critic.grad_step(&grads, opt);
    (loss / n as f64, qsum / n as f64)
}

/// An MLP with its own Adam state, tape and gradient buffer: forward a batch, then backward an
/// upstream gradient and step. For the watcher's gain net (docs/method.md §5.3).
#[derive(Clone, Debug)]
pub struct MlpLearner<T> {
    /// The network.
    pub net: Mlp<T>,
    /// Its optimiser.
    pub opt: Adam<T>,
    tape: MlpTape<T>,
    grad: Vec<T>,
}

impl<T: Float> MlpLearner<T> {
    /// A learner for `net` with Adam `config`, workspaces sized for `batch_size`.
    pub fn new(net: Mlp<T>, config: AdamConfig, batch_size: usize) -> Self {
        MlpLearner {
            opt: Adam::new(net.num_params(), config),
            tape: net.tape(batch_size),
            grad: vec![T::zero(); net.num_params()],
            net,
        }
    }

    /// Forward pass of `x` (input_dim x n); the output (output_dim x n) is kept for backward.
    pub fn forward(&mut self, x: &DMatrix<T>) -> &DMatrix<T> {
        self.net.forward(x, &mut self.tape)
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &DMatrix<T> {
        self.tape.output()
    }

    /// Gradients of the loss whose dL/dy is `dy`, after [`MlpLearner::forward`] on the same `x`;
    /// no step. Returns them (same layout as the parameters).
    pub fn backward(&mut self, x: &DMatrix<T>, dy: &DMatrix<T>) -> &[T] {
        self.net
            .backward(x, &mut self.tape, dy, &mut self.grad, None);
        &self.grad
    }

    /// [`MlpLearner::backward`] then one Adam step.
    pub fn step(&mut self, x: &DMatrix<T>, dy: &DMatrix<T>) {
        self.net
            .backward(x, &mut self.tape, dy, &mut self.grad, None);
        self.opt.step(self.net.params_mut(), &self.grad);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::mlp::tests::rel_diff;
    use crate::nn::{CriticSpec, MlpSpec, OutputInit};
    use crate::seeding;

    fn learner(targets: bool) -> ActorCritic<f64> {
        let mut rng = seeding::stream(4, "ac");
        let a = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
        let c =
            Critic::init(CriticSpec::method(16, 4), OutputInit::FanIn, &mut rng).expect("valid");
        ActorCritic::new(
            a,
            c,
            targets,
            AdamConfig::with_lr(2e-4),
            AdamConfig::with_lr(1e-3),
            4,
        )
    }

    fn batch(n: usize) -> Minibatch<f64> {
        let mut b = Minibatch::new(16, 4, n);
        for (i, v) in
            b.s.iter_mut()
                .chain(b.s2.iter_mut())
                .chain(b.a.iter_mut())
                .enumerate()
        {
            *v = (i as f64 * 0.3).sin();
        }
        b.r.fill(0.5);
        b
    }

    #[test]
    fn terminated_samples_do_not_bootstrap() {
        let mut ac = learner(true);
        let mut b = batch(4);
        b.terminated[1] = 1.0;
        let mut y = vec![0.0; 4];
        ac.td_target(&b, 0.99, true, &mut y);
        assert_eq!(y[1], 0.5);
        assert!(y.iter().enumerate().all(|(i, v)| i == 1 || *v != 0.5));
    }

    #[test]
    fn qac_uses_the_online_networks_and_has_no_soft_update() {
        let mut ac = learner(false);
        assert!(!ac.has_targets());
        let b = batch(4);
        let mut y = vec![0.0; 4];
        ac.td_target(&b, 0.9, false, &mut y);
        let mut t = ac.actor.tape(4);
        let a2 = ac.actor.forward(&b.s2, &mut t).clone();
        let mut ct = ac.critic.tape(4);
        let q2 = ac.critic.forward(&b.s2, &a2, &mut ct).clone();
        for i in 0..4 {
            assert!((y[i] - (0.5 + 0.9 * q2[i])).abs() < 1e-15);
        }
        let before = ac.actor.clone();
        let critic_loss = ac.critic_step(&b, &y);
        let actor_loss = ac.actor_step(&b, None);
        assert!(critic_loss.is_finite() && actor_loss.is_finite());
        assert_ne!(ac.actor, before);
        assert_eq!(ac.critic_opt.steps(), 1);
        assert_eq!(ac.actor_opt.steps(), 1);
        ac.soft_update(0.5); // no targets: nothing to move
        assert!(ac.actor_target.is_none() && ac.critic_target.is_none());
    }

    #[test]
    fn targets_start_as_copies_and_follow_softly() {
        let mut ac = learner(true);
        assert_eq!(ac.actor_target.as_ref(), Some(&ac.actor));
        assert_eq!(ac.critic_target.as_ref(), Some(&ac.critic));
        let b = batch(4);
        let mut y = vec![0.0; 4];
        ac.td_target(&b, 0.99, true, &mut y);
        ac.critic_step(&b, &y);
        ac.actor_step(&b, None);
        // The steps move the online networks only; the soft update moves the targets by tau.
        let (ta, tc) = (
            ac.actor_target.clone().unwrap(),
            ac.critic_target.clone().unwrap(),
        );
        assert_ne!(ta, ac.actor);
        ac.soft_update(0.25);
        let moved = |t: &[f64], before: &[f64], online: &[f64]| {
            t.iter()
                .zip(before)
                .zip(online)
                .all(|((t, b), o)| (t - (0.25 * o + 0.75 * b)).abs() < 1e-15)
        };
        let (ta2, tc2) = (
            ac.actor_target.as_ref().unwrap(),
            ac.critic_target.as_ref().unwrap(),
        );
        assert!(moved(ta2.params(), ta.params(), ac.actor.params()));
        assert!(moved(tc2.params(), tc.params(), ac.critic.params()));
        // Another batch size resizes the workspaces and still works.
        let b7 = batch(7);
        let mut y7 = vec![0.0; 7];
        ac.td_target(&b7, 0.99, true, &mut y7);
        assert!(ac.critic_step(&b7, &y7).is_finite());
        assert!(ac.actor_step(&b7, None).is_finite());
    }

    #[test]
    fn failed_load_changes_nothing() {
        let mut ac = learner(true);
        let mut set = TensorSet::new();
        let mut other = learner(false);
        other.actor_step(&batch(4), None);
        other.save_to(&mut set).expect("save");
        let before = ac.actor.clone();
        assert!(ac.load_from(&set).is_err(), "the file has no targets");
        assert_eq!(ac.actor, before);
    }

    /// The update as the per-kernel path computes it: the forward passes for y, the loss
    /// gradients, then Adam and the soft updates one network at a time.
    fn by_kernels(ac: &mut ActorCritic<f32>, b: &Minibatch<f32>, bc: Option<BcTerm>) -> [f64; 3] {
        let n = b.len();
        let (at, ct) = (
            ac.actor_target.clone().unwrap(),
            ac.critic_target.clone().unwrap(),
        );
        let mut tape = at.tape(n);
        let a2 = at.forward(&b.s2, &mut tape).clone();
        let mut ctape = ct.tape(n);
        let q2 = ct.forward(&b.s2, &a2, &mut ctape).clone();
        let y: Vec<f32> = (0..n)
            .map(|i| b.r[i] + 0.99f32 * (1.0 - b.terminated[i]) * q2[i])
            .collect();
        let critic_loss = ac.critic_loss_grad(b, &y).0;
        let g = ac.ws.cgrad.clone();
        ac.critic_opt.step(ac.critic.params_mut(), &g);
        let actor_loss = actor_step_and_targets_by_hand(ac, b, bc);
        [
            y.iter().map(|v| f64::from(*v)).sum::<f64>() / n as f64,
            critic_loss,
            actor_loss,
        ]
    }

    /// TD3's update by the per-kernel path: the smoothed target action and both target critics
    /// by plain forward passes, each critic's loss gradient and Adam step one at a time, the
    /// actor through Q1, then the soft updates one network at a time.
    fn twin_by_kernels(
        ac: &mut ActorCritic<f32>,
        b: &Minibatch<f32>,
        noise: &DMatrix<f32>,
    ) -> [f64; 4] {
        let n = b.len();
        let at = ac.actor_target.clone().unwrap();
        let mut a2 = at.forward(&b.s2, &mut at.tape(n)).clone();
        for (a, e) in a2.iter_mut().zip(noise.iter()) {
            *a = (*a + *e).clamp(-1.0, 1.0);
        }
        let (c1, c2) = (
            ac.critic_target.clone().unwrap(),
            ac.twin.as_ref().unwrap().target.clone(),
        );
        let q1 = c1.forward(&b.s2, &a2, &mut c1.tape(n)).clone();
        let q2 = c2.forward(&b.s2, &a2, &mut c2.tape(n)).clone();
        let y: Vec<f32> = (0..n)
            .map(|i| b.r[i] + 0.99f32 * (1.0 - b.terminated[i]) * q1[i].min(q2[i]))
            .collect();
        let critic_loss = ac.critic_loss_grad(b, &y).0;
        let g = ac.ws.cgrad.clone();
        ac.critic_opt.step(ac.critic.params_mut(), &g);
        // Q2's loss gradient, by the same kernels.
        let tw = ac.twin.as_mut().unwrap();
        let mut tape = tw.critic.tape(n);
        let q = tw.critic.forward(&b.s, &b.a, &mut tape).clone();
        let two_over_n = (2.0 / n as f64) as f32;
        let dq: Vec<f32> = (0..n).map(|i| two_over_n * (q[i] - y[i])).collect();
        let twin_loss = (0..n)
            .map(|i| {
                let d = f64::from(q[i] - y[i]);
                d * d
            })
            .sum::<f64>()
            / n as f64;
        let mut g2 = vec![0.0f32; tw.critic.num_params()];
        tw.critic
            .backward(&b.s, &b.a, &mut tape, &dq, CriticGrads::params(&mut g2));
        tw.opt.step(tw.critic.params_mut(), &g2);
        let actor_loss = actor_step_and_targets_by_hand(ac, b, None);
        let tw = ac.twin.as_mut().unwrap();
        let c2 = tw.critic.clone();
        tw.target.soft_update_from(&c2, 0.01);
        [
            y.iter().map(|v| f64::from(*v)).sum::<f64>() / n as f64,
            critic_loss,
            twin_loss,
            actor_loss,
        ]
    }

    /// The per-kernel actor step (loss, gradient, Adam) and the soft update (tau 0.01) of the
    /// actor's and Q1's targets, as the reference of the pool-jobs tests. Returns the actor loss.
    fn actor_step_and_targets_by_hand(
        ac: &mut ActorCritic<f32>,
        b: &Minibatch<f32>,
        bc: Option<BcTerm>,
    ) -> f64 {
        let actor_loss = ac.actor_loss_grad(b, bc).0;
        let g = ac.ws.agrad.clone();
        ac.actor_opt.step(ac.actor.params_mut(), &g);
        let (a, c) = (ac.actor.clone(), ac.critic.clone());
        ac.actor_target.as_mut().unwrap().soft_update_from(&a, 0.01);
        ac.critic_target
            .as_mut()
            .unwrap()
            .soft_update_from(&c, 0.01);
        actor_loss
    }

    /// A deterministic minibatch of n samples (16 observations, 4 actions) with every field
    /// set: smooth non-trivial values, some terminated samples, lambdas 0, 0.4 and 0.8.
    fn test_batch(n: usize) -> Minibatch<f32> {
        let mut b = Minibatch::<f32>::new(16, 4, n);
        for (i, v) in
            b.s.iter_mut()
                .chain(b.s2.iter_mut())
                .chain(b.a.iter_mut())
                .chain(b.a_w.iter_mut())
                .enumerate()
        {
            *v = ((i as f32) * 0.37).sin();
        }
        for j in 0..n {
            b.r[j] = (j as f32 * 0.1).cos();
            b.terminated[j] = f32::from(j % 9 == 0);
            b.lambda[j] = (j % 3) as f32 * 0.4;
        }
        b
    }

    #[test]
    fn the_twin_pool_jobs_give_the_bits_of_the_per_kernel_update_or_run_to_run() {
        let mut rng = seeding::stream(9, "twin");
        let a: Mlp<f32> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
        let spec = CriticSpec::method(16, 4);
        let c = Critic::init(spec.clone(), OutputInit::Uniform(3e-3), &mut rng).expect("valid");
        let c2 = Critic::init(spec, OutputInit::Uniform(3e-3), &mut rng).expect("valid");
        let cfg = AdamConfig::with_lr(1e-3);
        let mut start = ActorCritic::new(a, c, true, cfg, cfg, 256);
        start.add_twin(c2, cfg);
        for (n, threads) in [(256, 1), (256, 2), (256, 3), (100, 2), (7, 2)] {
            crate::nn::pool::with_threads(threads, || {
                // More than one part: the column sums (see the test below); compared run to run.
                let exact = parts_for(n) == 1;
                let b = test_batch(n);
                // Noise large enough that some smoothed actions reach the +-1 clip.
                let noise = DMatrix::from_fn(4, n, |i, j| ((i * 7 + j * 3) as f32 * 0.61).sin());
                let (mut jobs, mut again, mut kernels) =
                    (start.clone(), start.clone(), start.clone());
                for _ in 0..3 {
                    let mut got = Vec::new();
                    for x in [&mut jobs, &mut again] {
                        let mut y = vec![0.0; n];
                        got.push([
                            x.td_target_twin(&b, 0.99, &noise, &mut y),
                            x.critic_step(&b, &y),
                            x.twin_critic_step(&b, &y),
                            x.actor_step(&b, None),
                        ]);
                        x.soft_update(0.01);
                    }
                    let want = twin_by_kernels(&mut kernels, &b, &noise);
                    let reference = if exact { &kernels } else { &again };
                    let want = if exact { want } else { got[1] };
                    assert_eq!(
                        got[0].map(f64::to_bits),
                        want.map(f64::to_bits),
                        "n {n}, {threads} threads"
                    );
                    let bits = |x: &ActorCritic<f32>| -> Vec<u32> {
                        let tw = x.twin.as_ref().unwrap();
                        [
                            x.actor.params(),
                            x.critic.params(),
                            tw.critic.params(),
                            x.actor_target.as_ref().unwrap().params(),
                            x.critic_target.as_ref().unwrap().params(),
                            tw.target.params(),
                            tw.opt.exp_avg(),
                            tw.opt.exp_avg_sq(),
                        ]
                        .iter()
                        .flat_map(|p| p.iter().map(|v| v.to_bits()))
                        .collect()
                    };
                    assert!(
                        bits(&jobs) == bits(reference),
                        "n {n}, {threads} threads: weights differ"
                    );
                }
                // The two critics stay apart (distinct draws, one shared y).
                let tw = jobs.twin.as_ref().unwrap();
                assert_ne!(tw.critic.params(), jobs.critic.params());
            });
        }
    }

    #[test]
    fn a_twin_critic_is_saved_and_loaded_under_its_own_names() {
        let mut rng = seeding::stream(3, "twin");
        let mut ac = learner(true);
        let c2 = Critic::init(CriticSpec::method(16, 4), OutputInit::FanIn, &mut rng).unwrap();
        ac.add_twin(c2, AdamConfig::with_lr(1e-3));
        let b = batch(4);
        let mut y = vec![0.0; 4];
        ac.td_target_twin(&b, 0.99, &DMatrix::from_element(4, 4, 0.1), &mut y);
        ac.critic_step(&b, &y);
        ac.twin_critic_step(&b, &y);
        ac.soft_update(0.5);
        let mut set = TensorSet::new();
        ac.save_to(&mut set).unwrap();
        let mut fresh = learner(true);
        let other = Critic::init(CriticSpec::method(16, 4), OutputInit::FanIn, &mut rng).unwrap();
        fresh.add_twin(other, AdamConfig::with_lr(1e-3));
        fresh.load_from(&set).unwrap();
        let (a, f) = (ac.twin.as_ref().unwrap(), fresh.twin.as_ref().unwrap());
        assert_eq!(f.critic, a.critic);
        assert_eq!(f.target, a.target);
        assert_eq!(f.opt, a.opt);
        assert_ne!(f.critic, ac.critic, "not the first critic's tensors");
        // Without a twin (DDPG), the file's second critic is not read.
        let mut plain = learner(true);
        plain.load_from(&set).unwrap();
        assert!(plain.twin.is_none());
    }

    /// The bits of every parameter, target, moment and gradient of a DDPG/WAC learner.
    fn learner_bits(x: &ActorCritic<f32>) -> Vec<u32> {
        [
            x.actor.params(),
            x.critic.params(),
            x.actor_target.as_ref().unwrap().params(),
            x.critic_target.as_ref().unwrap().params(),
            x.actor_opt.exp_avg_sq(),
            x.critic_opt.exp_avg(),
            &x.ws.agrad,
            &x.ws.cgrad,
        ]
        .iter()
        .flat_map(|p| p.iter().map(|v| v.to_bits()))
        .collect()
    }

    /// With one part per job (one thread, or a batch too small to split) the pool jobs give
    /// the bits of the per-kernel update; with more, the weight gradients are summed by batch
    /// columns, so they give the same bits run to run, the per-kernel forward passes exactly
    /// and its gradients to rounding.
    #[test]
    fn the_pool_jobs_give_the_bits_of_the_per_kernel_update() {
        let mut rng = seeding::stream(9, "ac");
        let a: Mlp<f32> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
        let c = Critic::init(
            CriticSpec::method(16, 4),
            OutputInit::Uniform(3e-3),
            &mut rng,
        )
        .expect("valid");
        let cfg = AdamConfig::with_lr(1e-3);
        let start = ActorCritic::new(a, c, true, cfg, cfg, 256);
        for (n, threads) in [(256, 1), (256, 2), (256, 3), (100, 2), (7, 2)] {
            crate::nn::pool::with_threads(threads, || {
                let exact = parts_for(n) == 1;
                let b = test_batch(n);
                // The floor is above a third of the lambdas (those at 0).
                let bc = Some(BcTerm {
                    weight: 0.7,
                    floor: 0.3,
                });
                let (mut jobs, mut again, mut kernels) =
                    (start.clone(), start.clone(), start.clone());
                for step in 0..3 {
                    let mut got = Vec::new();
                    for x in [&mut jobs, &mut again] {
                        let mut y = vec![0.0; n];
                        got.push([
                            x.td_target(&b, 0.99, true, &mut y),
                            x.critic_step(&b, &y),
                            x.actor_step(&b, bc),
                        ]);
                        x.soft_update(0.01);
                    }
                    let what = format!("n {n}, {threads} threads, step {step}");
                    assert_eq!(got[0].map(f64::to_bits), got[1].map(f64::to_bits), "{what}");
                    assert!(
                        learner_bits(&jobs) == learner_bits(&again),
                        "{what}: run to run"
                    );
                    let want = by_kernels(&mut kernels, &b, bc);
                    if exact {
                        assert_eq!(got[0].map(f64::to_bits), want.map(f64::to_bits), "{what}");
                        assert_eq!(jobs.bc_loss().to_bits(), kernels.bc_loss().to_bits());
                        assert_eq!(jobs.mean_q().to_bits(), kernels.mean_q().to_bits());
                        assert_eq!(jobs.mean_q_pi().to_bits(), kernels.mean_q_pi().to_bits());
                        assert!(
                            learner_bits(&jobs) == learner_bits(&kernels),
                            "{what}: weights differ"
                        );
                    } else if step == 0 {
                        // Same start: the TD target and the critic loss are forward passes.
                        assert_eq!(got[0][..2], want[..2], "{what}");
                        let d = rel_diff(&jobs.ws.cgrad, &kernels.ws.cgrad);
                        assert!(d < 1e-5, "{what}: critic gradient off by {d}");
                        assert!(
                            learner_bits(&jobs) != learner_bits(&kernels),
                            "{what}: the column sums round as the row sums do"
                        );
                    }
                }
            });
        }
    }
}
