//! Hand-written neural networks (docs/method.md §2.2): dense layers, MLPs, the two-branch
//! critic, backpropagation, Adam, target-network updates, weights on disk, and allocation-free
//! single-sample inference.
//!
//! * [`mlp`]: [`Mlp`] (actor, watcher gain net) with batch forward and backward;
//! * [`critic`]: [`Critic`], Q(s, a) with gradients to every parameter and to s and a;
//! * [`network`]: [`Network`], what both are as a whole: copy, soft update, save, load;
//! * [`adam`]: [`Adam`], matching `torch.optim.Adam`;
//! * [`store`]: [`TensorSet`], safetensors files with metadata, atomic writes, checked loads;
//! * [`infer`]: [`ActorInference`] and [`MlpInference`] for the flight loop;
//! * [`float`]: the [`Float`] trait (f32 or f64) the code is generic over.
//!
//! Batches hold one sample per column (`DMatrix`, features x n); parameters are flat vectors
//! with weights row-major `[out][in]` as in PyTorch. Training runs in [`Real`] (chosen by
//! measurement, see BENCHMARKS.md); the golden tests run the same code in f64.

pub mod adam;
pub mod critic;
pub mod float;
pub(crate) mod gemm;
pub mod infer;
pub(crate) mod kernels;
pub mod mlp;
pub mod network;
pub mod pool;
pub mod store;

use serde::{Deserialize, Serialize};

pub use adam::{Adam, AdamConfig};
pub use critic::{Critic, CriticGrads, CriticSpec, CriticTape};
pub use float::Float;
pub use infer::{ActorInference, MlpInference};
pub use mlp::{Mlp, MlpSpec, MlpTape};
pub use network::Network;
pub use store::{TensorSet, TensorSlot};

/// The float type training runs in (see BENCHMARKS.md for the measurement behind it).
pub type Real = f32;

/// A layer's activation function.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// Hyperbolic tangent.
    Tanh,
    /// Hyperbolic tangent by a cheaper rational approximation ([`Float::tanh_rational`]): the
    /// opt-in `network.tanh = "fast"`. Not bit-identical to [`Activation::Tanh`].
    #[serde(rename = "tanh_fast")]
    TanhFast,
    /// max(0, x).
    Relu,
    /// No activation (a linear layer).
    #[serde(alias = "linear")]
    Identity,
}

impl From<crate::config::Activation> for Activation {
    fn from(a: crate::config::Activation) -> Self {
        match a {
            crate::config::Activation::Tanh => Activation::Tanh,
            crate::config::Activation::Relu => Activation::Relu,
        }
    }
}

impl Activation {
    /// The name used in files and configurations: `tanh`, `tanh_fast`, `relu`, `identity`.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Tanh => "tanh",
            Activation::TanhFast => "tanh_fast",
            Activation::Relu => "relu",
            Activation::Identity => "identity",
        }
    }

    /// Parse a name (`tanh`, `tanh_fast`, `relu`, `identity` or `linear`).
    pub fn parse(s: &str) -> Option<Activation> {
        match s {
            "tanh" => Some(Activation::Tanh),
            "tanh_fast" => Some(Activation::TanhFast),
            "relu" => Some(Activation::Relu),
            "identity" | "linear" => Some(Activation::Identity),
            _ => None,
        }
    }
}

/// How a network's output layer is initialised (the hidden layers always draw
/// U(+-1/sqrt(fan_in))).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OutputInit {
    /// U(+-1/sqrt(fan_in)), like the hidden layers.
    FanIn,
    /// U(+-limit) for weights and biases (docs/method.md §2.2: 3e-3 for the actor and the critic).
    Uniform(f64),
    /// All zeros (docs/method.md §5.3: the watcher's gain net, so it starts at the nominal gains).
    Zeros,
}
