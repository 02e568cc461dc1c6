//! Multilayer perceptrons: the actor (16-64-64-64-4, tanh) and the watcher's gain net
//! (16-32-32-32-7, tanh hidden, linear output), docs/method.md §2.2.
//!
//! An [`Mlp`] is a list of dense layers `y = act(W x + b)` with its parameters in one flat
//! vector (each weight row-major `[out][in]`, then its bias), so that Adam, target copies and
//! soft updates are single loops. [`Mlp::forward`] runs a batch (one sample per column) and
//! keeps every layer's output in an [`MlpTape`]; [`Mlp::backward`] turns an upstream gradient
//! into weight, bias and input gradients. Initialisation draws from a passed-in
//! [`crate::seeding::Rng`]. Copies, soft updates, saving and loading come from
//! [`Network`].

use nalgebra::DMatrix;
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::nn::adam::Adam;
use crate::nn::float::Float;
use crate::nn::kernels::{
    Dense, DenseSlot, Mat, MatMut, PartGrads, col_block, dense_backward, dense_backward_cols,
    dense_forward, dense_forward_serial, grad_step_rows, weight_grad_rows,
};
use crate::nn::network::Network;
use crate::nn::pool::SendPtr;
use crate::nn::store::TensorSlot;
use crate::nn::{Activation, OutputInit};
use crate::seeding::Rng;
use std::ops::Range;

/// The architecture of an MLP: layer widths (input first) and one activation per layer.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpSpec {
    /// Widths, input first: `[16, 64, 64, 64, 4]` is three hidden layers of 64.
    pub sizes: Vec<usize>,
    /// One activation per layer (`sizes.len() - 1` of them).
    pub activations: Vec<Activation>,
}

impl MlpSpec {
    /// A checked architecture: at least one layer, no zero width, one activation per layer.
    pub fn new(sizes: Vec<usize>, activations: Vec<Activation>) -> Result<MlpSpec> {
        if sizes.len() < 2 || sizes.contains(&0) || activations.len() != sizes.len() - 1 {
            return Err(Error::Model(format!(
                "invalid MLP architecture: sizes {sizes:?} with {} activations",
                activations.len()
            )));
        }
        Ok(MlpSpec { sizes, activations })
    }

    /// `inp -> hidden... -> out` with `hidden_act` on the hidden layers and `out_act` on the last.
    pub fn stack(
        inp: usize,
        hidden: &[usize],
        out: usize,
        hidden_act: Activation,
        out_act: Activation,
    ) -> MlpSpec {
        let mut sizes = vec![inp];
        sizes.extend_from_slice(hidden);
        sizes.push(out);
        let mut activations = vec![hidden_act; hidden.len()];
        activations.push(out_act);
        MlpSpec { sizes, activations }
    }

    /// The actor of docs/method.md §2.2: `obs -> 64 -> 64 -> 64 -> act`, tanh everywhere.
    pub fn actor(obs_dim: usize, act_dim: usize) -> MlpSpec {
        Self::stack(
            obs_dim,
            &[64, 64, 64],
            act_dim,
            Activation::Tanh,
            Activation::Tanh,
        )
    }

    /// The watcher gain net of docs/method.md §5.3: `obs -> 32 -> 32 -> 32 -> gains`, tanh
    /// hidden, linear out.
    pub fn gain_net(obs_dim: usize, gains: usize) -> MlpSpec {
        Self::stack(
            obs_dim,
            &[32, 32, 32],
            gains,
            Activation::Tanh,
            Activation::Identity,
        )
    }

    /// Number of layers.
    pub fn depth(&self) -> usize {
        self.activations.len()
    }
    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }
    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }
}

/// An MLP with parameters of type `T`.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp<T> {
    spec: MlpSpec,
    layers: Vec<DenseSlot>,
    params: Vec<T>,
}

/// Everything a batch forward pass keeps for the backward pass, sized for one batch size.
/// Resized (the only allocation) when a batch of another size comes.
#[derive(Clone, Debug)]
pub struct MlpTape<T> {
    n: usize,
    /// Output of each layer, `sizes[l + 1]` x n.
    outs: Vec<DMatrix<T>>,
    /// Gradient scratch of each layer's output, same shapes.
    grads: Vec<DMatrix<T>>,
    /// Where `outs` and `grads` live, for the parts of one pool job (each writes its own
    /// columns); set by [`MlpTape::refresh`] before every job.
    optrs: Vec<SendPtr<T>>,
    gptrs: Vec<SendPtr<T>>,
}

impl<T: Float> MlpTape<T> {
    /// A tape for `spec` and batch size `n`.
    pub fn new(spec: &MlpSpec, n: usize) -> Self {
        let outs: Vec<DMatrix<T>> = spec.sizes[1..]
            .iter()
            .map(|&w| DMatrix::zeros(w, n))
            .collect();
        let mut t = MlpTape {
            n,
            grads: outs.clone(),
            optrs: Vec::with_capacity(outs.len()),
            gptrs: Vec::with_capacity(outs.len()),
            outs,
        };
        t.refresh();
        t
    }

    /// Record where the buffers are (allocation-free after the first call).
    fn refresh(&mut self) {
        self.optrs.clear();
        self.optrs
            .extend(self.outs.iter_mut().map(|o| SendPtr(o.as_mut_ptr())));
        self.gptrs.clear();
        self.gptrs
            .extend(self.grads.iter_mut().map(|o| SendPtr(o.as_mut_ptr())));
    }

    /// Columns `r` of the output (out x r.len(), column-major), mutable.
    ///
    /// # Safety
    /// As [`Mlp::forward_cols`]: the tape prepared, `r` within the batch and not overlapping
    /// the columns of any other view of the tape that is live at the same time.
    pub(crate) unsafe fn output_cols<'b>(&self, r: Range<usize>) -> &'b mut [T] {
        let l = self.outs.len() - 1;
        // SAFETY: the caller's guarantee.
        unsafe { col_block(self.optrs[l], self.outs[l].nrows(), r) }
    }

    /// Columns `r` of the gradient of the output (where [`Mlp::backward_cols`] starts).
    ///
    /// # Safety
    /// As [`MlpTape::output_cols`].
    pub(crate) unsafe fn output_grad_cols<'b>(&self, r: Range<usize>) -> &'b mut [T] {
        let l = self.outs.len() - 1;
        // SAFETY: the caller's guarantee.
        unsafe { col_block(self.gptrs[l], self.outs[l].nrows(), r) }
    }

    fn ensure(&mut self, spec: &MlpSpec, n: usize) {
        if self.n != n
            || self.outs.len() != spec.depth()
            || self
                .outs
                .iter()
                .zip(&spec.sizes[1..])
                .any(|(o, w)| o.nrows() != *w)
        {
            *self = Self::new(spec, n);
        }
    }

    /// The last forward pass's output (out x n).
    pub fn output(&self) -> &DMatrix<T> {
        &self.outs[self.outs.len() - 1]
    }

    /// The batch size the tape is sized for.
    pub fn batch_size(&self) -> usize {
        self.n
    }
}

impl<T: Float> Mlp<T> {
    /// An MLP of this architecture with every parameter zero.
    pub fn zeros(spec: MlpSpec) -> Self {
        let mut layers = Vec::with_capacity(spec.depth());
        let mut off = 0;
        for l in 0..spec.depth() {
            let s = DenseSlot::at(off, spec.sizes[l], spec.sizes[l + 1]);
            off = s.end();
            layers.push(s);
        }
        Mlp {
            spec,
            layers,
            params: vec![T::zero(); off],
        }
    }

    /// docs/method.md §2.2 initialisation: every weight and bias U(+-1/sqrt(fan_in)), except the
    /// output layer, set by `output`. Draws layer by layer, weights in `[out][in]` order, then biases.
    pub fn init(spec: MlpSpec, output: OutputInit, rng: &mut Rng) -> Self {
        let mut net = Self::zeros(spec);
        let last = net.layers.len() - 1;
        for (l, s) in net.layers.clone().into_iter().enumerate() {
            let init = if l == last { output } else { OutputInit::FanIn };
            fill_uniform(&mut net.params[s.w..s.end()], init, s.inp, rng);
        }
        net
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.spec.input_dim()
    }
    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.spec.output_dim()
    }
    /// Layer `l`'s weight, row-major `[out][in]`.
    pub fn weight(&self, l: usize) -> &[T] {
        let s = self.layers[l];
        &self.params[s.w..s.b]
    }
    /// Layer `l`'s weight, mutable.
    pub fn weight_mut(&mut self, l: usize) -> &mut [T] {
        let s = self.layers[l];
        &mut self.params[s.w..s.b]
    }
    /// Layer `l`'s bias.
    pub fn bias(&self, l: usize) -> &[T] {
        let s = self.layers[l];
        &self.params[s.b..s.end()]
    }
    /// Layer `l`'s bias, mutable.
    pub fn bias_mut(&mut self, l: usize) -> &mut [T] {
        let s = self.layers[l];
        &mut self.params[s.b..s.end()]
    }

    /// A tape for batches of `n`.
    pub fn tape(&self, n: usize) -> MlpTape<T> {
        MlpTape::new(&self.spec, n)
    }

    /// Forward pass of the batch `x` (input_dim x n); returns the output (output_dim x n),
    /// which stays in `tape` with every hidden output. Panics if `x` has the wrong row count.
    pub fn forward<'t>(&self, x: &DMatrix<T>, tape: &'t mut MlpTape<T>) -> &'t DMatrix<T> {
        assert_eq!(x.nrows(), self.input_dim(), "MLP input has the wrong width");
        let n = x.ncols();
        tape.ensure(&self.spec, n);
        for (l, s) in self.layers.iter().enumerate() {
            let (before, rest) = tape.outs.split_at_mut(l);
            let input = if l == 0 {
                Mat::col_major(x.as_slice(), s.inp, n)
            } else {
                Mat::col_major(before[l - 1].as_slice(), s.inp, n)
            };
            let y = MatMut::col_major(rest[0].as_mut_slice(), s.out, n);
            dense_forward(
                Dense::new(&self.params, *s, self.spec.activations[l]),
                input,
                y,
            );
        }
        tape.output()
    }

    /// Size `tape` for a batch of `n` that the parts of pool jobs then fill column by column
    /// ([`Mlp::forward_cols`], [`Mlp::backward_cols`]); call before every such job.
    pub(crate) fn prepare(&self, tape: &mut MlpTape<T>, n: usize) {
        tape.ensure(&self.spec, n);
        tape.refresh();
    }

    /// The forward pass of batch columns `r` on this thread: `x` holds those columns of the
    /// input (input_dim x r.len()); every layer's output columns `r` go to the tape. The same
    /// numbers as [`Mlp::forward`] for those columns.
    ///
    /// # Safety
    /// `tape` was [`Mlp::prepare`]d for this network and the batch, and is not otherwise used
    /// while the job runs; the parts calling this (or any other `_cols` method on the same
    /// tape) at the same time have disjoint column ranges inside the batch.
    pub(crate) unsafe fn forward_cols(&self, x: Mat<'_, T>, tape: &MlpTape<T>, r: Range<usize>) {
        assert!(r.end <= tape.n, "forward_cols: columns outside the batch");
        let m = r.len();
        for (l, s) in self.layers.iter().enumerate() {
            let layer = Dense::new(&self.params[..], *s, self.spec.activations[l]);
            // SAFETY: columns `r` of the tape's buffers are this part's alone.
            let y = MatMut::col_major(
                unsafe { col_block(tape.optrs[l], s.out, r.clone()) },
                s.out,
                m,
            );
            if l == 0 {
                dense_forward_serial(layer, x, y);
            } else {
                // SAFETY: as above (another buffer than `y`'s).
                let xin = unsafe { col_block(tape.optrs[l - 1], s.inp, r.clone()) };
                dense_forward_serial(layer, Mat::col_major(xin, s.inp, m), y);
            }
        }
    }

    /// The column-wise part of the backward pass of batch columns `r` on this thread, after
    /// [`Mlp::forward_cols`] of the same columns and with dL/dy of those columns written to
    /// [`MlpTape::output_grad_cols`]: every layer's dL/dz, columns `r`, stays in the tape for
    /// [`Mlp::grad_step`]. No input gradient. The same numbers as [`Mlp::backward`].
    ///
    /// # Safety
    /// As [`Mlp::forward_cols`].
    pub(crate) unsafe fn backward_cols(&self, tape: &MlpTape<T>, r: Range<usize>) {
        assert!(r.end <= tape.n, "backward_cols: columns outside the batch");
        let m = r.len();
        for l in (0..self.layers.len()).rev() {
            let s = self.layers[l];
            // SAFETY: columns `r` of the tape's buffers are this part's alone; three distinct
            // buffers.
            let (y, dy, dx) = unsafe {
                (
                    col_block(tape.optrs[l], s.out, r.clone()),
                    col_block(tape.gptrs[l], s.out, r.clone()),
                    (l > 0).then(|| col_block(tape.gptrs[l - 1], s.inp, r.clone())),
                )
            };
            dense_backward_cols(
                &self.params,
                s,
                self.spec.activations[l],
                Mat::col_major(y, s.out, m),
                MatMut::col_major(dy, s.out, m),
                dx.map(|d| MatMut::col_major(d, s.inp, m)),
            );
        }
    }

    /// The weight and bias gradients of batch columns `r` alone (their share of the sum over
    /// the batch) into `out` (the parameter layout, overwritten), on this thread, after
    /// [`Mlp::backward_cols`] of those columns; `x` holds those columns of the input. With
    /// every column in one part, the numbers of [`Mlp::backward`].
    ///
    /// # Safety
    /// As [`Mlp::forward_cols`].
    pub(crate) unsafe fn grad_cols(
        &self,
        x: Mat<'_, T>,
        tape: &MlpTape<T>,
        r: Range<usize>,
        out: &mut [T],
    ) {
        assert!(
            r.end <= tape.n && out.len() == self.params.len(),
            "grad_cols: columns outside the batch or a gradient of the wrong length"
        );
        let m = r.len();
        for (l, s) in self.layers.iter().enumerate() {
            // SAFETY: columns `r` of the tape's buffers are this part's alone.
            let dz = unsafe { col_block(tape.gptrs[l], s.out, r.clone()) };
            let xin = if l == 0 {
                x
            } else {
                // SAFETY: as above (another buffer).
                Mat::col_major(
                    unsafe { col_block(tape.optrs[l - 1], s.inp, r.clone()) },
                    s.inp,
                    m,
                )
            };
            let (gw, gb) = out[s.w..s.end()].split_at_mut(s.out * s.inp);
            weight_grad_rows(*s, xin, Mat::col_major(dz, s.out, m), 0..s.out, gw, gb);
        }
    }

    /// After [`Mlp::grad_cols`] of every part of the batch into `grads`: their sum into the
    /// gradient buffer and one step of `opt`, in one pool job split by each layer's output rows
    /// ([`grad_step_rows`]). With one part, the numbers of [`Mlp::backward`] then
    /// [`Adam::step`].
    pub(crate) fn grad_step(&mut self, grads: &PartGrads<'_, T>, opt: &mut Adam<T>) {
        grad_step_rows(&self.layers, &mut self.params, grads, opt);
    }

    /// The layers' parameter slots (weight then bias each), in order.
    pub(crate) fn slots(&self) -> &[DenseSlot] {
        &self.layers
    }

    /// Backward pass after [`Mlp::forward`] on the same `x`: given `dy` = dL/dy (output_dim x
    /// n), writes dL/dparams into `grad` (overwritten; length [`Mlp::num_params`], same layout
    /// as the parameters) and, if `dx` is given (input_dim x n), dL/dx.
    pub fn backward(
        &self,
        x: &DMatrix<T>,
        tape: &mut MlpTape<T>,
        dy: &DMatrix<T>,
        grad: &mut [T],
        dx: Option<&mut DMatrix<T>>,
    ) {
        let n = x.ncols();
        let depth = self.layers.len();
        assert!(
            tape.n == n && dy.ncols() == n && dy.nrows() == self.output_dim(),
            "MLP backward: shapes differ from the forward pass"
        );
        assert_eq!(
            grad.len(),
            self.params.len(),
            "MLP backward: gradient buffer has the wrong length"
        );
        tape.grads[depth - 1].copy_from(dy);
        let mut dx = dx;
        if let Some(d) = dx.as_deref() {
            assert!(
                d.nrows() == self.input_dim() && d.ncols() == n,
                "MLP backward: dx has the wrong shape"
            );
        }
        for l in (0..depth).rev() {
            let s = self.layers[l];
            let (gbefore, grest) = tape.grads.split_at_mut(l);
            let input = if l == 0 {
                Mat::col_major(x.as_slice(), s.inp, n)
            } else {
                Mat::col_major(tape.outs[l - 1].as_slice(), s.inp, n)
            };
            let y = Mat::col_major(tape.outs[l].as_slice(), s.out, n);
            let dyl = MatMut::col_major(grest[0].as_mut_slice(), s.out, n);
            let dxl = if l > 0 {
                Some(MatMut::col_major(gbefore[l - 1].as_mut_slice(), s.inp, n))
            } else {
                dx.as_deref_mut()
                    .map(|d| MatMut::col_major(d.as_mut_slice(), s.inp, n))
            };
            dense_backward(
                Dense::new(&self.params, s, self.spec.activations[l]),
                input,
                y,
                dyl,
                Some(&mut *grad),
                dxl,
            );
        }
    }
}

/// An MLP's tensors are `layers.{l}.weight` `[out, in]` and `layers.{l}.bias` `[out]`; its
/// architecture metadata is `{"kind": "mlp", "sizes": [...], "activations": [...]}`.
impl<T: Float> Network<T> for Mlp<T> {
    type Spec = MlpSpec;
    const KIND: &'static str = "mlp";
    const NOUN: &'static str = "an MLP";

    fn with_spec(spec: MlpSpec) -> Result<Self> {
        let spec = MlpSpec::new(spec.sizes, spec.activations)?;
        Ok(Self::zeros(spec))
    }
    fn spec(&self) -> &MlpSpec {
        &self.spec
    }
    /// Layer by layer: weight (row-major `[out][in]`) then bias.
    fn params(&self) -> &[T] {
        &self.params
    }
    fn params_mut(&mut self) -> &mut [T] {
        &mut self.params
    }
    /// The named tensors of the flat parameter vector: `layers.{l}.weight` `[out, in]` and
    /// `layers.{l}.bias` `[out]`. Also the layout of gradients and Adam moments.
    fn tensors(&self) -> Vec<TensorSlot> {
        let mut v = Vec::with_capacity(2 * self.layers.len());
        for (l, s) in self.layers.iter().enumerate() {
            v.push(TensorSlot::new(
                format!("layers.{l}.weight"),
                vec![s.out, s.inp],
                s.w,
            ));
            v.push(TensorSlot::new(
                format!("layers.{l}.bias"),
                vec![s.out],
                s.b,
            ));
        }
        v
    }

    fn describe(spec: &MlpSpec) -> String {
        format!("{:?} {:?}", spec.sizes, spec.activations)
    }
}

/// Fill one layer's parameters (weight then bias) by `init`, `fan_in` the layer's input width.
pub(crate) fn fill_uniform<T: Float>(p: &mut [T], init: OutputInit, fan_in: usize, rng: &mut Rng) {
    let limit = match init {
        OutputInit::FanIn => 1.0 / (fan_in as f64).sqrt(),
        OutputInit::Uniform(l) => l,
        OutputInit::Zeros => {
            p.fill(T::zero());
            return;
        }
    };
    for x in p {
        *x = T::of_f64((2.0 * rng.random::<f64>() - 1.0) * limit);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::seeding;

    /// The largest |a - b| over the largest |b|.
    pub(crate) fn rel_diff<T: Float>(a: &[T], b: &[T]) -> f64 {
        let scale = b.iter().fold(0f64, |m, v| m.max(v.as_f64().abs()));
        let d = a
            .iter()
            .zip(b)
            .fold(0f64, |m, (x, y)| m.max((x.as_f64() - y.as_f64()).abs()));
        d / scale.max(f64::MIN_POSITIVE)
    }

    /// The weight gradients summed by batch columns (parts 1-3, each its own buffer, then
    /// [`Mlp::grad_step`]) against the whole batch's ([`Mlp::backward`] then [`Adam::step`]):
    /// one part gives the same bits, more the same numbers to rounding.
    #[test]
    fn column_shares_of_the_gradient_sum_to_the_whole_batch() {
        use crate::nn::AdamConfig;
        use crate::nn::kernels::GradParts;
        use crate::nn::pool::part_range;
        let mut rng = seeding::stream(4, "nn");
        let net: Mlp<f32> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(0.1), &mut rng);
        let n = 50;
        let x = DMatrix::from_fn(16, n, |i, j| ((i * 5 + j * 3) as f32 * 0.37).sin());
        let dy = DMatrix::from_fn(4, n, |i, j| ((i * 11 + j) as f32 * 0.23).cos());
        let len = net.num_params();
        let (mut reference, mut gref) = (net.clone(), vec![0.0; len]);
        let mut tape = reference.tape(n);
        reference.forward(&x, &mut tape);
        reference.backward(&x, &mut tape, &dy, &mut gref, None);
        let mut opt_ref = Adam::new(len, AdamConfig::with_lr(1e-3));
        opt_ref.step(reference.params_mut(), &gref);
        for parts in [1, 2, 3] {
            let mut net = net.clone();
            let mut tape = net.tape(n);
            net.prepare(&mut tape, n);
            let (mut grad, mut shares) = (vec![0.0; len], GradParts::new());
            let grads = shares.point(&mut grad, parts);
            let xm = Mat::col_major(x.as_slice(), 16, n);
            for part in 0..parts {
                let r = part_range(n, parts, part);
                // SAFETY: one part at a time, each with its own columns and buffer.
                unsafe {
                    net.forward_cols(xm.cols(r.clone()), &tape, r.clone());
                    tape.output_grad_cols(r.clone())
                        .copy_from_slice(&dy.as_slice()[r.start * 4..r.end * 4]);
                    net.backward_cols(&tape, r.clone());
                    net.grad_cols(xm.cols(r.clone()), &tape, r, grads.part(part));
                }
            }
            let mut opt = Adam::new(len, AdamConfig::with_lr(1e-3));
            net.grad_step(&grads, &mut opt);
            if parts == 1 {
                assert_eq!(grad, gref, "one part: the whole batch's bits");
                assert_eq!(net.params(), reference.params());
            } else {
                let d = rel_diff(&grad, &gref);
                assert!(d > 0.0 && d < 1e-5, "{parts} parts: gradient off by {d}");
                assert!(rel_diff(net.params(), reference.params()) < 1e-5);
            }
        }
    }

    #[test]
    fn init_respects_limits_and_zero_output() {
        let mut rng = seeding::stream(1, "nn");
        let net: Mlp<f64> = Mlp::init(MlpSpec::gain_net(16, 7), OutputInit::Zeros, &mut rng);
        assert!(net.weight(3).iter().chain(net.bias(3)).all(|w| *w == 0.0));
        assert!(net.weight(0).iter().all(|w| w.abs() <= 0.25));
        assert!(net.weight(1).iter().any(|w| w.abs() > 0.1));
        let actor: Mlp<f32> = Mlp::init(MlpSpec::actor(16, 4), OutputInit::Uniform(3e-3), &mut rng);
        assert!(actor.weight(3).iter().all(|w| w.abs() <= 3e-3));
        assert_eq!(
            actor.num_params(),
            16 * 64 + 64 + 2 * (64 * 64 + 64) + 64 * 4 + 4
        );
        // The zero output layer gives exactly zero outputs.
        let x = DMatrix::from_fn(16, 3, |i, j| (i as f64 - j as f64) * 0.3);
        let mut tape = net.tape(3);
        assert!(net.forward(&x, &mut tape).iter().all(|o| *o == 0.0));
    }

    #[test]
    fn same_seed_same_network() {
        let a: Mlp<f32> = Mlp::init(
            MlpSpec::actor(16, 4),
            OutputInit::Uniform(3e-3),
            &mut seeding::stream(5, "nn"),
        );
        let b: Mlp<f32> = Mlp::init(
            MlpSpec::actor(16, 4),
            OutputInit::Uniform(3e-3),
            &mut seeding::stream(5, "nn"),
        );
        assert_eq!(a, b);
    }

    #[test]
    fn spec_is_checked() {
        assert!(MlpSpec::new(vec![3], vec![]).is_err());
        assert!(MlpSpec::new(vec![3, 0, 2], vec![Activation::Tanh; 2]).is_err());
        assert!(MlpSpec::new(vec![3, 2], vec![Activation::Tanh; 2]).is_err());
        assert!(MlpSpec::new(vec![3, 2], vec![Activation::Relu]).is_ok());
    }
}
