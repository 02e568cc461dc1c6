//! The two-branch critic Q(s, a) of docs/method.md §2.2.
//!
//! `hs = act(Ws s + bs)`, `ha = act(Wa a + ba)`, `h = act(Wj [hs; ha] + bj)`, `q = Wo h + bo`,
//! with one activation for the three hidden layers (docs/method.md §2.2: tanh; the golden file:
//! ReLU).
//! The branch outputs are written into one stacked `[hs; ha]` buffer, so the joint layer is a
//! single GEMM and no concatenation is copied. [`Critic::backward`] gives the gradient of any
//! per-sample loss with respect to every parameter and, on request, to both inputs: dQ/da is
//! what trains the actor. Parameters are one flat vector (ws, bs, wa, ba, wj, bj, wo, bo).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::nn::adam::Adam;
use crate::nn::float::Float;
use crate::nn::kernels::{
    Dense, DenseSlot, Mat, MatMut, PartGrads, act_derivative, act_derivative_serial, activate,
    activate_serial, col_block, dense_backward, dense_backward_cols, dense_forward,
    dense_forward_serial, gemm, gemm_serial, grad_step_rows, weight_grad_rows,
};
use crate::nn::mlp::fill_uniform;
use crate::nn::network::Network;
use crate::nn::pool::SendPtr;
use crate::nn::store::TensorSlot;
use crate::nn::{Activation, OutputInit};
use crate::seeding::Rng;
use std::ops::Range;

/// The critic's architecture.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CriticSpec {
    /// Observation width (16).
    pub obs_dim: usize,
    /// Action width (4).
    pub act_dim: usize,
    /// Width of the state branch (64).
    pub state_width: usize,
    /// Width of the action branch (64).
    pub action_width: usize,
    /// Width of the joint hidden layer (64).
    pub joint_width: usize,
    /// Activation of the three hidden layers (the output is linear).
    pub activation: Activation,
}

impl CriticSpec {
    /// The critic of docs/method.md §2.2: branches of 64, joint 64, tanh.
    pub fn method(obs_dim: usize, act_dim: usize) -> CriticSpec {
        CriticSpec {
            obs_dim,
            act_dim,
            state_width: 64,
            action_width: 64,
            joint_width: 64,
            activation: Activation::Tanh,
        }
    }

    fn check(&self) -> Result<()> {
        let w = [
            self.obs_dim,
            self.act_dim,
            self.state_width,
            self.action_width,
            self.joint_width,
        ];
        if w.contains(&0) {
            return Err(Error::Model(format!(
                "invalid critic architecture: {self:?}"
            )));
        }
        Ok(())
    }
}

/// The two-branch critic with parameters of type `T`.
#[derive(Clone, Debug, PartialEq)]
pub struct Critic<T> {
    spec: CriticSpec,
    state: DenseSlot,
    action: DenseSlot,
    joint: DenseSlot,
    out: DenseSlot,
    params: Vec<T>,
}

/// What a critic forward pass keeps for its backward pass, sized for one batch size.
#[derive(Clone, Debug)]
pub struct CriticTape<T> {
    n: usize,
    /// `[hs; ha]`, (state_width + action_width) x n.
    h: DMatrix<T>,
    /// Joint layer output, joint_width x n.
    j: DMatrix<T>,
    /// Q, 1 x n.
    q: DMatrix<T>,
    dh: DMatrix<T>,
    dj: DMatrix<T>,
    dq: DMatrix<T>,
    /// Where the six buffers are (h, j, q, dh, dj, dq), for the parts of one pool job; set by
    /// [`Critic::prepare`].
    ptrs: [SendPtr<T>; 6],
}

impl<T: Float> CriticTape<T> {
    /// A tape for `spec` and batch size `n`.
    pub fn new(spec: &CriticSpec, n: usize) -> Self {
        let hw = spec.state_width + spec.action_width;
        let mut t = CriticTape {
            n,
            h: DMatrix::zeros(hw, n),
            j: DMatrix::zeros(spec.joint_width, n),
            q: DMatrix::zeros(1, n),
            dh: DMatrix::zeros(hw, n),
            dj: DMatrix::zeros(spec.joint_width, n),
            dq: DMatrix::zeros(1, n),
            ptrs: [SendPtr(std::ptr::null_mut()); 6],
        };
        t.refresh();
        t
    }

    fn refresh(&mut self) {
        self.ptrs = [
            SendPtr(self.h.as_mut_ptr()),
            SendPtr(self.j.as_mut_ptr()),
            SendPtr(self.q.as_mut_ptr()),
            SendPtr(self.dh.as_mut_ptr()),
            SendPtr(self.dj.as_mut_ptr()),
            SendPtr(self.dq.as_mut_ptr()),
        ];
    }

    /// Columns `r` of Q (1 x r.len()), mutable.
    ///
    /// # Safety
    /// As [`Critic::forward_cols`]: the tape prepared, `r` within the batch and not
    /// overlapping the columns of any other view of the tape live at the same time.
    pub(crate) unsafe fn q_cols<'b>(&self, r: Range<usize>) -> &'b mut [T] {
        assert!(r.end <= self.n, "q_cols: columns outside the batch");
        // SAFETY: the caller's guarantee.
        unsafe { col_block(self.ptrs[2], 1, r) }
    }

    /// Columns `r` of dL/dQ (where the `backward_cols` methods start), mutable.
    ///
    /// # Safety
    /// As [`CriticTape::q_cols`].
    pub(crate) unsafe fn dq_cols<'b>(&self, r: Range<usize>) -> &'b mut [T] {
        assert!(r.end <= self.n, "dq_cols: columns outside the batch");
        // SAFETY: the caller's guarantee.
        unsafe { col_block(self.ptrs[5], 1, r) }
    }

    fn ensure(&mut self, spec: &CriticSpec, n: usize) {
        if self.n != n
            || self.h.nrows() != spec.state_width + spec.action_width
            || self.j.nrows() != spec.joint_width
        {
            *self = Self::new(spec, n);
        }
    }

    /// Q of the last forward pass (1 x n).
    pub fn q(&self) -> &DMatrix<T> {
        &self.q
    }

    /// The batch size the tape is sized for.
    pub fn batch_size(&self) -> usize {
        self.n
    }
}

/// Which gradients [`Critic::backward`] writes; each is computed only when asked for.
///
/// The critic step wants the parameter gradient alone ([`CriticGrads::params`]); the actor step
/// and the watcher's fine-tuning want dQ/da alone ([`CriticGrads::action`]).
#[derive(Debug)]
pub struct CriticGrads<'a, T> {
    /// dL/dparams, overwritten (length [`Network::num_params`], the parameter layout).
    pub params: Option<&'a mut [T]>,
    /// dL/ds, obs_dim x n.
    pub ds: Option<&'a mut DMatrix<T>>,
    /// dL/da, act_dim x n.
    pub da: Option<&'a mut DMatrix<T>>,
}

impl<'a, T> CriticGrads<'a, T> {
    /// The parameter gradient only.
    pub fn params(grad: &'a mut [T]) -> Self {
        CriticGrads {
            params: Some(grad),
            ds: None,
            da: None,
        }
    }
    /// dL/da only.
    pub fn action(da: &'a mut DMatrix<T>) -> Self {
        CriticGrads {
            params: None,
            ds: None,
            da: Some(da),
        }
    }
    /// dL/ds only.
    pub fn state(ds: &'a mut DMatrix<T>) -> Self {
        CriticGrads {
            params: None,
            ds: Some(ds),
            da: None,
        }
    }
    /// Every gradient.
    pub fn all(grad: &'a mut [T], ds: &'a mut DMatrix<T>, da: &'a mut DMatrix<T>) -> Self {
        CriticGrads {
            params: Some(grad),
            ds: Some(ds),
            da: Some(da),
        }
    }
}

impl<T: Float> Critic<T> {
    /// A critic of this architecture with every parameter zero. Fails on a zero width.
    pub fn zeros(spec: CriticSpec) -> Result<Self> {
        spec.check()?;
        let state = DenseSlot::at(0, spec.obs_dim, spec.state_width);
        let action = DenseSlot::at(state.end(), spec.act_dim, spec.action_width);
        let joint = DenseSlot::at(
            action.end(),
            spec.state_width + spec.action_width,
            spec.joint_width,
        );
        let out = DenseSlot::at(joint.end(), spec.joint_width, 1);
        Ok(Critic {
            params: vec![T::zero(); out.end()],
            spec,
            state,
            action,
            joint,
            out,
        })
    }

    /// docs/method.md §2.2 initialisation: U(+-1/sqrt(fan_in)) (the joint layer's fan-in is the
    /// sum of the branch widths), the output layer by `output` (U(+-3e-3) in docs/method.md §2.2).
    /// Draw order: ws, bs, wa, ba, wj, bj, wo, bo.
    pub fn init(spec: CriticSpec, output: OutputInit, rng: &mut Rng) -> Result<Self> {
        let mut c = Self::zeros(spec)?;
        for (s, init) in [
            (c.state, OutputInit::FanIn),
            (c.action, OutputInit::FanIn),
            (c.joint, OutputInit::FanIn),
            (c.out, output),
        ] {
            fill_uniform(&mut c.params[s.w..s.end()], init, s.inp, rng);
        }
        Ok(c)
    }

    /// A tape for batches of `n`.
    pub fn tape(&self, n: usize) -> CriticTape<T> {
        CriticTape::new(&self.spec, n)
    }

    /// Q(s, a) for a batch (`s` obs_dim x n, `a` act_dim x n); returns Q (1 x n), kept in `tape`.
    pub fn forward<'t>(
        &self,
        s: &DMatrix<T>,
        a: &DMatrix<T>,
        tape: &'t mut CriticTape<T>,
    ) -> &'t DMatrix<T> {
        let n = s.ncols();
        assert!(
            s.nrows() == self.spec.obs_dim && a.nrows() == self.spec.act_dim && a.ncols() == n,
            "critic input shapes: s {}x{}, a {}x{}",
            s.nrows(),
            s.ncols(),
            a.nrows(),
            a.ncols()
        );
        tape.ensure(&self.spec, n);
        let act = self.spec.activation;
        let hw = self.joint.inp;
        let sw = self.spec.state_width;
        let p = &self.params;
        {
            // The branches write [hs; ha] without activation; it is applied to the whole
            // stacked buffer at once below (one vector loop instead of one per column).
            let h = tape.h.as_mut_slice();
            dense_forward(
                Dense::new(p, self.state, Activation::Identity),
                Mat::col_major(s.as_slice(), s.nrows(), n),
                MatMut::new(h, sw, n, 1, hw),
            );
            dense_forward(
                Dense::new(p, self.action, Activation::Identity),
                Mat::col_major(a.as_slice(), a.nrows(), n),
                MatMut::new(&mut h[sw..], self.spec.action_width, n, 1, hw),
            );
            activate(h, act);
        }
        dense_forward(
            Dense::new(p, self.joint, act),
            Mat::col_major(tape.h.as_slice(), hw, n),
            MatMut::col_major(tape.j.as_mut_slice(), self.spec.joint_width, n),
        );
        dense_forward(
            Dense::new(p, self.out, Activation::Identity),
            Mat::col_major(tape.j.as_slice(), self.spec.joint_width, n),
            MatMut::col_major(tape.q.as_mut_slice(), 1, n),
        );
        &tape.q
    }

    /// Size `tape` for a batch of `n` that the parts of pool jobs then fill column by column
    /// (the `_cols` methods); call before every such job.
    pub(crate) fn prepare(&self, tape: &mut CriticTape<T>, n: usize) {
        tape.ensure(&self.spec, n);
        tape.refresh();
    }

    /// The forward pass of batch columns `r` on this thread (`s`, `a`: those columns of the
    /// inputs); Q of those columns is then in [`CriticTape::q_cols`]. The same numbers as
    /// [`Critic::forward`].
    ///
    /// # Safety
    /// `tape` was [`Critic::prepare`]d for this critic and the batch and is not otherwise used
    /// while the job runs; the parts calling `_cols` methods on the same tape at the same time
    /// have disjoint column ranges inside the batch.
    pub(crate) unsafe fn forward_cols(
        &self,
        s: Mat<'_, T>,
        a: Mat<'_, T>,
        tape: &CriticTape<T>,
        r: Range<usize>,
    ) {
        assert!(r.end <= tape.n, "forward_cols: columns outside the batch");
        let m = r.len();
        let act = self.spec.activation;
        let (hw, sw, jw) = (self.joint.inp, self.spec.state_width, self.spec.joint_width);
        let p = &self.params[..];
        // SAFETY: columns `r` of the tape's buffers are this part's alone; distinct buffers.
        let (h, j, q) = unsafe {
            (
                col_block(tape.ptrs[0], hw, r.clone()),
                col_block(tape.ptrs[1], jw, r.clone()),
                col_block(tape.ptrs[2], 1, r),
            )
        };
        dense_forward_serial(
            Dense::new(p, self.state, Activation::Identity),
            s,
            MatMut::new(h, sw, m, 1, hw),
        );
        dense_forward_serial(
            Dense::new(p, self.action, Activation::Identity),
            a,
            MatMut::new(&mut h[sw..], self.spec.action_width, m, 1, hw),
        );
        activate_serial(h, act);
        dense_forward_serial(
            Dense::new(p, self.joint, act),
            Mat::col_major(h, hw, m),
            MatMut::col_major(j, jw, m),
        );
        dense_forward_serial(
            Dense::new(p, self.out, Activation::Identity),
            Mat::col_major(j, jw, m),
            MatMut::col_major(q, 1, m),
        );
    }

    /// The output layer's backward pass of one part's columns: dL/dQ (`dq`, 1 x m) through
    /// the identity output into the joint layer's output gradient `dj` (joint width x m).
    fn output_backward_cols(&self, q: &[T], dq: &mut [T], dj: &mut [T]) {
        let m = q.len();
        dense_backward_cols(
            &self.params[..],
            self.out,
            Activation::Identity,
            Mat::col_major(q, 1, m),
            MatMut::col_major(dq, 1, m),
            Some(MatMut::col_major(dj, self.spec.joint_width, m)),
        );
    }

    /// The column-wise part of the backward pass for the parameter gradient, batch columns
    /// `r`, on this thread, after [`Critic::forward_cols`] of those columns and with dL/dQ in
    /// [`CriticTape::dq_cols`]: the pre-activation gradients of the joint layer and of both
    /// branches stay in the tape for [`Critic::grad_step`]. The same numbers as
    /// [`Critic::backward`] with [`CriticGrads::params`].
    ///
    /// # Safety
    /// As [`Critic::forward_cols`].
    pub(crate) unsafe fn backward_cols_params(&self, tape: &CriticTape<T>, r: Range<usize>) {
        // SAFETY: the caller's guarantee.
        let [h, j, q, dh, dj, dq] = unsafe { self.blocks(tape, r) };
        let m = q.len();
        let (hw, jw) = (self.joint.inp, self.spec.joint_width);
        let p = &self.params[..];
        self.output_backward_cols(q, dq, dj);
        dense_backward_cols(
            p,
            self.joint,
            self.spec.activation,
            Mat::col_major(j, jw, m),
            MatMut::col_major(dj, jw, m),
            Some(MatMut::col_major(&mut dh[..], hw, m)),
        );
        act_derivative_serial(dh, h, self.spec.activation);
    }

    /// dL/da of batch columns `r` into `da` (act_dim x r.len(), column-major) on this thread,
    /// after [`Critic::forward_cols`] of those columns and with dL/dQ in
    /// [`CriticTape::dq_cols`]. The same numbers as [`Critic::backward`] with
    /// [`CriticGrads::action`].
    ///
    /// # Safety
    /// As [`Critic::forward_cols`].
    pub(crate) unsafe fn backward_cols_action(
        &self,
        tape: &CriticTape<T>,
        r: Range<usize>,
        da: &mut [T],
    ) {
        // SAFETY: the caller's guarantee.
        let [h, j, q, dh, dj, dq] = unsafe { self.blocks(tape, r) };
        let m = q.len();
        let act = self.spec.activation;
        let (sw, aw, jw) = (
            self.spec.state_width,
            self.spec.action_width,
            self.spec.joint_width,
        );
        let hw = sw + aw;
        let p = &self.params[..];
        self.output_backward_cols(q, dq, dj);
        dense_backward_cols(
            p,
            self.joint,
            act,
            Mat::col_major(j, jw, m),
            MatMut::col_major(&mut dj[..], jw, m),
            None,
        );
        // Rows `sw..` of Wj^T dzj: columns `sw..` of the row-major Wj (as `backward`).
        let wj = Mat::new(&p[self.joint.w + sw..self.joint.b], jw, aw, hw, 1);
        gemm_serial(
            T::one(),
            wj.t(),
            Mat::col_major(dj, jw, m),
            T::zero(),
            MatMut::new(&mut dh[sw..], aw, m, 1, hw),
        );
        act_derivative_serial(dh, h, act);
        dense_backward_cols(
            p,
            self.action,
            Activation::Identity,
            Mat::new(&h[sw..], aw, m, 1, hw),
            MatMut::new(&mut dh[sw..], aw, m, 1, hw),
            Some(MatMut::col_major(da, self.spec.act_dim, m)),
        );
    }

    /// Columns `r` of the six tape buffers (h, j, q, dh, dj, dq).
    ///
    /// # Safety
    /// As [`Critic::forward_cols`].
    unsafe fn blocks<'b>(&self, tape: &CriticTape<T>, r: Range<usize>) -> [&'b mut [T]; 6] {
        assert!(r.end <= tape.n, "backward_cols: columns outside the batch");
        let (hw, jw) = (self.joint.inp, self.spec.joint_width);
        let lds = [hw, jw, 1, hw, jw, 1];
        // SAFETY: the caller's guarantee; six distinct buffers.
        std::array::from_fn(|i| unsafe { col_block(tape.ptrs[i], lds[i], r.clone()) })
    }

    /// The parameter gradient of batch columns `r` alone (their share of the sum over the
    /// batch) into `out` (the parameter layout, overwritten), on this thread, after
    /// [`Critic::backward_cols_params`] of those columns; `s` and `a` hold those columns of
    /// the batch. With every column in one part, the numbers of [`Critic::backward`] with
    /// [`CriticGrads::params`].
    ///
    /// # Safety
    /// As [`Critic::forward_cols`].
    pub(crate) unsafe fn grad_cols(
        &self,
        s: Mat<'_, T>,
        a: Mat<'_, T>,
        tape: &CriticTape<T>,
        r: Range<usize>,
        out: &mut [T],
    ) {
        assert!(
            out.len() == self.params.len(),
            "grad_cols: a gradient of the wrong length"
        );
        // SAFETY: the caller's guarantee.
        let [h, j, _q, dh, dj, dq] = unsafe { self.blocks(tape, r) };
        let m = dq.len();
        let (sw, aw, jw) = (
            self.spec.state_width,
            self.spec.action_width,
            self.spec.joint_width,
        );
        let hw = sw + aw;
        // (layer, its input, its pre-activation gradient), those columns.
        let layers = [
            (
                self.out,
                Mat::col_major(&j[..], jw, m),
                Mat::col_major(&dq[..], 1, m),
            ),
            (
                self.joint,
                Mat::col_major(&h[..], hw, m),
                Mat::col_major(&dj[..], jw, m),
            ),
            (self.state, s, Mat::new(&dh[..], sw, m, 1, hw)),
            (self.action, a, Mat::new(&dh[sw..], aw, m, 1, hw)),
        ];
        for (slot, x, dz) in layers {
            let (gw, gb) = out[slot.w..slot.end()].split_at_mut(slot.out * slot.inp);
            weight_grad_rows(slot, x, dz, 0..slot.out, gw, gb);
        }
    }

    /// After [`Critic::grad_cols`] of every part of the batch into `grads`: their sum into the
    /// gradient buffer and one step of `opt`, in one pool job split by each layer's output rows
    /// ([`grad_step_rows`]). With one part, the numbers of [`Critic::backward`] with
    /// [`CriticGrads::params`], then [`Adam::step`].
    pub(crate) fn grad_step(&mut self, grads: &PartGrads<'_, T>, opt: &mut Adam<T>) {
        grad_step_rows(&self.slots(), &mut self.params, grads, opt);
    }

    /// The four layers' parameter slots (weight then bias each): output, joint, state and
    /// action branch.
    pub(crate) fn slots(&self) -> [DenseSlot; 4] {
        [self.out, self.joint, self.state, self.action]
    }

    /// Backward pass after [`Critic::forward`] on the same `s`, `a`: given `dq` = dL/dQ per
    /// sample (length n), writes the gradients `want` asks for (see [`CriticGrads`]). With `dq`
    /// all ones the results are the gradients of sum(Q). Only the parts of the pass that an
    /// asked-for gradient needs are run.
    pub fn backward(
        &self,
        s: &DMatrix<T>,
        a: &DMatrix<T>,
        tape: &mut CriticTape<T>,
        dq: &[T],
        want: CriticGrads<'_, T>,
    ) {
        let CriticGrads {
            params: mut grad,
            ds,
            da,
        } = want;
        let n = s.ncols();
        assert!(
            tape.n == n && dq.len() == n,
            "critic backward: shapes differ from the forward pass"
        );
        if let Some(g) = grad.as_deref() {
            assert_eq!(
                g.len(),
                self.params.len(),
                "critic backward: gradient buffer has the wrong length"
            );
        }
        let act = self.spec.activation;
        let (sw, aw, jw) = (
            self.spec.state_width,
            self.spec.action_width,
            self.spec.joint_width,
        );
        let hw = sw + aw;
        let p = &self.params;
        tape.dq.as_mut_slice().copy_from_slice(dq);
        dense_backward(
            Dense::new(p, self.out, Activation::Identity),
            Mat::col_major(tape.j.as_slice(), jw, n),
            Mat::col_major(tape.q.as_slice(), 1, n),
            MatMut::col_major(tape.dq.as_mut_slice(), 1, n),
            grad.as_deref_mut(),
            Some(MatMut::col_major(tape.dj.as_mut_slice(), jw, n)),
        );
        // With no parameter gradient wanted, only the branches whose input gradient is asked
        // for need their part of dL/d[hs; ha] (the actor step wants da alone: half the GEMM).
        let whole = grad.is_some() || (ds.is_some() && da.is_some());
        dense_backward(
            Dense::new(p, self.joint, act),
            Mat::col_major(tape.h.as_slice(), hw, n),
            Mat::col_major(tape.j.as_slice(), jw, n),
            MatMut::col_major(tape.dj.as_mut_slice(), jw, n),
            grad.as_deref_mut(),
            whole.then(|| MatMut::col_major(tape.dh.as_mut_slice(), hw, n)),
        );
        let h = tape.h.as_slice();
        let dh = tape.dh.as_mut_slice();
        if !whole {
            // Rows `lo..lo + w` of Wj^T dzj: columns `lo..` of the row-major Wj.
            let (lo, w) = if da.is_some() { (sw, aw) } else { (0, sw) };
            let wj = Mat::new(&p[self.joint.w + lo..self.joint.b], jw, w, hw, 1);
            let dj = Mat::col_major(tape.dj.as_slice(), jw, n);
            gemm(
                T::one(),
                wj.t(),
                dj,
                T::zero(),
                MatMut::new(&mut dh[lo..], w, n, 1, hw),
            );
        }
        // Both branches' activation derivatives in one loop over the stacked buffer; the branch
        // passes below then see their pre-activation gradients (Identity).
        act_derivative(dh, h, act);
        if let Some(d) = ds.as_deref() {
            assert!(
                d.nrows() == self.spec.obs_dim && d.ncols() == n,
                "critic backward: ds has the wrong shape"
            );
        }
        if let Some(d) = da.as_deref() {
            assert!(
                d.nrows() == self.spec.act_dim && d.ncols() == n,
                "critic backward: da has the wrong shape"
            );
        }
        // The state branch is needed for its weights or for ds; the action branch likewise.
        if grad.is_some() || ds.is_some() {
            dense_backward(
                Dense::new(p, self.state, Activation::Identity),
                Mat::col_major(s.as_slice(), self.spec.obs_dim, n),
                Mat::new(h, sw, n, 1, hw),
                MatMut::new(&mut dh[..], sw, n, 1, hw),
                grad.as_deref_mut(),
                ds.map(|d| MatMut::col_major(d.as_mut_slice(), self.spec.obs_dim, n)),
            );
        }
        if grad.is_some() || da.is_some() {
            dense_backward(
                Dense::new(p, self.action, Activation::Identity),
                Mat::col_major(a.as_slice(), self.spec.act_dim, n),
                Mat::new(&h[sw..], aw, n, 1, hw),
                MatMut::new(&mut dh[sw..], aw, n, 1, hw),
                grad,
                da.map(|d| MatMut::col_major(d.as_mut_slice(), self.spec.act_dim, n)),
            );
        }
    }
}

/// A critic's architecture metadata is its [`CriticSpec`] plus `"kind": "critic"`.
impl<T: Float> Network<T> for Critic<T> {
    type Spec = CriticSpec;
    const KIND: &'static str = "critic";
    const NOUN: &'static str = "a critic";

    fn with_spec(spec: CriticSpec) -> Result<Self> {
        Self::zeros(spec)
    }
    fn spec(&self) -> &CriticSpec {
        &self.spec
    }
    /// ws, bs, wa, ba, wj, bj, wo, bo (weights row-major `[out][in]`).
    fn params(&self) -> &[T] {
        &self.params
    }
    fn params_mut(&mut self) -> &mut [T] {
        &mut self.params
    }
    /// The named tensors: `state.weight` `[state_width, obs_dim]`, `state.bias`, `action.*`,
    /// `joint.weight` `[joint_width, state_width + action_width]` (state columns first),
    /// `joint.bias`, `out.weight` `[1, joint_width]`, `out.bias` `[1]`.
    fn tensors(&self) -> Vec<TensorSlot> {
        let mut v = Vec::with_capacity(8);
        for (name, s) in [
            ("state", self.state),
            ("action", self.action),
            ("joint", self.joint),
            ("out", self.out),
        ] {
            v.push(TensorSlot::new(
                format!("{name}.weight"),
                vec![s.out, s.inp],
                s.w,
            ));
            v.push(TensorSlot::new(format!("{name}.bias"), vec![s.out], s.b));
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeding;

    /// As the MLP's test: the critic's four layers (the state and action branches read the
    /// strided halves of dh) summed by batch columns against [`Critic::backward`].
    #[test]
    fn column_shares_of_the_gradient_sum_to_the_whole_batch() {
        use crate::nn::AdamConfig;
        use crate::nn::kernels::GradParts;
        use crate::nn::mlp::tests::rel_diff;
        use crate::nn::pool::part_range;
        let mut rng = seeding::stream(5, "critic");
        let c: Critic<f32> = Critic::init(
            CriticSpec::method(16, 4),
            OutputInit::Uniform(0.1),
            &mut rng,
        )
        .unwrap();
        let n = 40;
        let s = DMatrix::from_fn(16, n, |i, j| ((i * 5 + j * 3) as f32 * 0.37).sin());
        let a = DMatrix::from_fn(4, n, |i, j| ((i * 7 + j) as f32 * 0.29).cos());
        let dq: Vec<f32> = (0..n).map(|j| (j as f32 * 0.41).sin()).collect();
        let len = c.num_params();
        let mut gref = vec![0.0; len];
        let mut tape = c.tape(n);
        c.forward(&s, &a, &mut tape);
        c.backward(&s, &a, &mut tape, &dq, CriticGrads::params(&mut gref));
        for parts in [1, 2, 3] {
            let mut c = c.clone();
            let mut tape = c.tape(n);
            c.prepare(&mut tape, n);
            let (mut grad, mut shares) = (vec![0.0; len], GradParts::new());
            let grads = shares.point(&mut grad, parts);
            let (sm, am) = (
                Mat::col_major(s.as_slice(), 16, n),
                Mat::col_major(a.as_slice(), 4, n),
            );
            for part in 0..parts {
                let r = part_range(n, parts, part);
                // SAFETY: one part at a time, each with its own columns and buffer.
                unsafe {
                    c.forward_cols(sm.cols(r.clone()), am.cols(r.clone()), &tape, r.clone());
                    tape.dq_cols(r.clone()).copy_from_slice(&dq[r.clone()]);
                    c.backward_cols_params(&tape, r.clone());
                    c.grad_cols(
                        sm.cols(r.clone()),
                        am.cols(r.clone()),
                        &tape,
                        r,
                        grads.part(part),
                    );
                }
            }
            let mut opt = Adam::new(len, AdamConfig::with_lr(1e-3));
            c.grad_step(&grads, &mut opt);
            if parts == 1 {
                assert_eq!(grad, gref, "one part: the whole batch's bits");
            } else {
                let d = rel_diff(&grad, &gref);
                assert!(d > 0.0 && d < 1e-5, "{parts} parts: gradient off by {d}");
            }
        }
    }

    #[test]
    fn layout_and_init() {
        let mut rng = seeding::stream(2, "critic");
        let c: Critic<f64> = Critic::init(
            CriticSpec::method(16, 4),
            OutputInit::Uniform(3e-3),
            &mut rng,
        )
        .expect("valid");
        assert_eq!(
            c.num_params(),
            16 * 64 + 64 + 4 * 64 + 64 + 128 * 64 + 64 + 64 + 1
        );
        let t = c.tensors();
        assert_eq!(t[4].name, "joint.weight");
        assert_eq!(t[4].shape, vec![64, 128]);
        assert!(c.params()[c.out.w..].iter().all(|w| w.abs() <= 3e-3));
        // Joint fan-in is 128.
        assert!(
            c.params()[c.joint.w..c.joint.b]
                .iter()
                .all(|w| w.abs() <= 1.0 / 128f64.sqrt())
        );
        let mut bad = CriticSpec::method(16, 4);
        bad.joint_width = 0;
        assert!(Critic::<f32>::zeros(bad).is_err());
    }
}
