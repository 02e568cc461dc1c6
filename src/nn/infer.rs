//! Single-sample inference for the 100 Hz flight loop, allocating nothing per call.
//!
//! [`MlpInference`] copies an [`Mlp`]'s parameters once into a layout made for one sample at a
//! time (each weight column-major, so a layer is a sum of scaled columns that the compiler
//! vectorises) and owns every buffer it needs. [`ActorInference`] wraps it with the task's
//! fixed sizes: 16 observation values in, 4 normalised actions out. The watcher's gain net can
//! use [`MlpInference`] directly. Results agree with the batch forward pass to rounding (the
//! sums run in another order).

use crate::error::{Error, Result};
use crate::nn::Activation;
use crate::nn::Network;
use crate::nn::float::Float;
#[cfg(target_arch = "x86_64")]
use crate::nn::float::has_avx2;
use crate::nn::mlp::Mlp;
use crate::task::{ACT_DIM, Action};

/// One layer's place in the inference buffers.
#[derive(Clone, Copy, Debug)]
struct Layer {
    w: usize,
    b: usize,
    inp: usize,
    out: usize,
    act: Activation,
}

/// An MLP prepared for one sample at a time.
#[derive(Clone, Debug)]
pub struct MlpInference<T> {
    layers: Vec<Layer>,
    /// Weights (column-major per layer) and biases.
    params: Vec<T>,
    /// Ping-pong activations, each as wide as the widest layer.
    a: Vec<T>,
    b: Vec<T>,
    input_dim: usize,
    output_dim: usize,
}

impl<T: Float> MlpInference<T> {
    /// Prepare `net` (a copy: later changes to `net` are not seen).
    pub fn new(net: &Mlp<T>) -> Self {
        let spec = net.spec();
        let mut params = Vec::with_capacity(net.num_params());
        let mut layers = Vec::with_capacity(spec.depth());
        for l in 0..spec.depth() {
            let (inp, out) = (spec.sizes[l], spec.sizes[l + 1]);
            let w = net.weight(l);
            let off = params.len();
            // Row-major [out][in] to column-major: column k holds the weights from input k.
            for k in 0..inp {
                for o in 0..out {
                    params.push(w[o * inp + k]);
                }
            }
            let b = params.len();
            params.extend_from_slice(net.bias(l));
            layers.push(Layer {
                w: off,
                b,
                inp,
                out,
                act: spec.activations[l],
            });
        }
        let widest = spec.sizes.iter().copied().max().unwrap_or(0);
        MlpInference {
            layers,
            params,
            a: vec![T::zero(); widest],
            b: vec![T::zero(); widest],
            input_dim: spec.input_dim(),
            output_dim: spec.output_dim(),
        }
    }

    /// Input width.
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }
    /// Output width.
    pub fn output_dim(&self) -> usize {
        self.output_dim
    }

    /// `y <- net(x)`. Panics if `x` or `y` has the wrong length.
    pub fn forward_into(&mut self, x: &[f64], y: &mut [f64]) {
        assert!(
            x.len() == self.input_dim && y.len() == self.output_dim,
            "inference: wrong input or output length"
        );
        for (a, xi) in self.a.iter_mut().zip(x) {
            *a = T::of_f64(*xi);
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU supports AVX2 (checked above).
            unsafe { run_avx2(&self.layers, &self.params, &mut self.a, &mut self.b) };
        } else {
            run(&self.layers, &self.params, &mut self.a, &mut self.b);
        }
        #[cfg(not(target_arch = "x86_64"))]
        run(&self.layers, &self.params, &mut self.a, &mut self.b);
        // After an odd number of layers the result is in `b`.
        let out = if self.layers.len() % 2 == 1 {
            &self.b
        } else {
            &self.a
        };
        for (yi, o) in y.iter_mut().zip(out) {
            *yi = o.as_f64();
        }
    }
}

#[inline(always)]
fn run<T: Float>(layers: &[Layer], p: &[T], a: &mut [T], b: &mut [T]) {
    let (mut src, mut dst) = (a, b);
    for l in layers {
        let y = &mut dst[..l.out];
        y.copy_from_slice(&p[l.b..l.b + l.out]);
        let w = &p[l.w..l.w + l.inp * l.out];
        for (k, col) in w.chunks_exact(l.out).enumerate() {
            let xk = src[k];
            for (yo, wo) in y.iter_mut().zip(col) {
                *yo += xk * *wo;
            }
        }
        match l.act {
            Activation::Tanh => {
                for v in y.iter_mut() {
                    *v = v.fast_tanh();
                }
            }
            Activation::TanhFast => {
                for v in y.iter_mut() {
                    *v = v.tanh_rational();
                }
            }
            Activation::Relu => {
                for v in y.iter_mut() {
                    if *v < T::zero() {
                        *v = T::zero();
                    }
                }
            }
            Activation::Identity => {}
        }
        std::mem::swap(&mut src, &mut dst);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn run_avx2<T: Float>(layers: &[Layer], p: &[T], a: &mut [T], b: &mut [T]) {
    run(layers, p, a, b)
}

/// The actor prepared for the flight loop: observation in, normalised action in [-1, 1] out.
#[derive(Clone, Debug)]
pub struct ActorInference<T> {
    net: MlpInference<T>,
}

impl<T: Float> ActorInference<T> {
    /// Prepare an actor; fails unless it maps `obs_dim` observation values (the layout of
    /// its `[observation]`) to 4 actions.
    pub fn new(actor: &Mlp<T>, obs_dim: usize) -> Result<Self> {
        if actor.input_dim() != obs_dim || actor.output_dim() != ACT_DIM {
            return Err(Error::Model(format!(
                "an actor of this observation layout maps {obs_dim} observations to {ACT_DIM} actions, this network maps {} to {}",
                actor.input_dim(),
                actor.output_dim()
            )));
        }
        Ok(ActorInference {
            net: MlpInference::new(actor),
        })
    }

    /// The actor's action for `obs` (normalised units; the actor's output activation decides
    /// the range, [-1, 1] for tanh). Allocates nothing.
    pub fn forward(&mut self, obs: &[f64]) -> Action {
        let mut y = [0.0; ACT_DIM];
        self.net.forward_into(obs, &mut y);
        y
    }
}
