//! [`Network`]: what every network is as a whole, apart from its forward and backward pass.
//!
//! A network here is a flat parameter vector, a list of named tensors inside it and an
//! architecture (its spec). Everything a learner or a checkpoint does to a whole network is
//! written once on top of that: a hard copy (a target's initialisation), a soft update
//! (`t <- tau online + (1 - tau) t`), saving into a [`TensorSet`] with the architecture as
//! metadata `{prefix}.arch` (JSON: the spec's fields plus `kind`), loading a new network from
//! one, and loading into an existing one after checking that the stored architecture is the
//! same. [`crate::nn::Mlp`] and [`crate::nn::Critic`] implement it; a twin critic (TD3) is two
//! [`crate::nn::Critic`]s and needs nothing new.

use std::fmt::Debug;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};
use crate::nn::float::Float;
use crate::nn::kernels::soft_update;
use crate::nn::store::{TensorSet, TensorSlot};

/// A network with parameters of type `T` in one flat vector.
pub trait Network<T: Float>: Sized {
    /// The architecture, as written to and read from `{prefix}.arch`.
    type Spec: Clone + Debug + PartialEq + Serialize + DeserializeOwned;

    /// The `kind` entry of the architecture metadata (`mlp`, `critic`).
    const KIND: &'static str;
    /// How messages name this kind of network (`an MLP`, `a critic`).
    const NOUN: &'static str;

    /// A network of this architecture with every parameter zero; an error if the architecture
    /// is invalid (a zero width, a missing activation).
    fn with_spec(spec: Self::Spec) -> Result<Self>;
    /// The architecture.
    fn spec(&self) -> &Self::Spec;
    /// Every parameter, in the layout of [`Network::tensors`].
    fn params(&self) -> &[T];
    /// Every parameter, mutable.
    fn params_mut(&mut self) -> &mut [T];
    /// The named tensors of the flat parameter vector (also the layout of gradients and of
    /// Adam's moments).
    fn tensors(&self) -> Vec<TensorSlot>;

    /// The architecture as messages show it (default: its `Debug` form).
    fn describe(spec: &Self::Spec) -> String {
        format!("{spec:?}")
    }

    /// Number of parameters.
    fn num_params(&self) -> usize {
        self.params().len()
    }

    /// Hard copy of `other`'s parameters (a target network's initialisation).
    /// Panics if the architectures differ.
    fn copy_from(&mut self, other: &Self) {
        assert_eq!(
            self.spec(),
            other.spec(),
            "copy between {} networks of different architectures",
            Self::KIND
        );
        self.params_mut().copy_from_slice(other.params());
    }

    /// Soft update towards `online`: `self <- tau online + (1 - tau) self`.
    /// Panics if the architectures differ.
    fn soft_update_from(&mut self, online: &Self, tau: f64) {
        assert_eq!(
            self.spec(),
            online.spec(),
            "soft update between {} networks of different architectures",
            Self::KIND
        );
        soft_update(self.params_mut(), online.params(), T::of_f64(tau));
    }

    /// Write the tensors as `{prefix}.{tensor}` and the architecture as metadata
    /// `{prefix}.arch`.
    fn save_to(&self, set: &mut TensorSet, prefix: &str) -> Result<()> {
        set.insert_flat(prefix, &self.tensors(), self.params())?;
        let mut arch = serde_json::to_value(self.spec())
            .map_err(|e| Error::Model(format!("{} architecture: {e}", Self::KIND)))?;
        arch["kind"] = serde_json::Value::from(Self::KIND);
        set.set_meta(&format!("{prefix}.arch"), arch.to_string());
        Ok(())
    }

    /// A network built from the architecture and tensors stored under `prefix`.
    fn load_from(set: &TensorSet, prefix: &str) -> Result<Self> {
        let spec = read_spec::<T, Self>(set, prefix)?;
        let mut net = Self::with_spec(spec)
            .map_err(|e| Error::Model(format!("{}: `{prefix}`: {e}", set.origin())))?;
        let tensors = net.tensors();
        set.read_flat(prefix, &tensors, net.params_mut())?;
        Ok(net)
    }

    /// Load the tensors stored under `prefix` into this network, checking that the stored
    /// architecture is this one. On error nothing changes.
    fn load_into(&mut self, set: &TensorSet, prefix: &str) -> Result<()> {
        let spec = read_spec::<T, Self>(set, prefix)?;
        if spec != *self.spec() {
            return Err(Error::Model(format!(
                "{}: `{prefix}` is {} {}, expected {}",
                set.origin(),
                Self::NOUN,
                Self::describe(&spec),
                Self::describe(self.spec())
            )));
        }
        let tensors = self.tensors();
        set.read_flat(prefix, &tensors, self.params_mut())
    }
}

/// The architecture recorded under `{prefix}.arch`, checked to be of kind `N::KIND`.
fn read_spec<T: Float, N: Network<T>>(set: &TensorSet, prefix: &str) -> Result<N::Spec> {
    let key = format!("{prefix}.arch");
    let raw = set.require_meta(&key)?;
    let bad = |e: String| {
        Error::Model(format!(
            "{}: metadata `{key}` is not {} architecture: {e}",
            set.origin(),
            N::NOUN
        ))
    };
    let mut v: serde_json::Value = serde_json::from_str(raw).map_err(|e| bad(e.to_string()))?;
    let kind = v
        .get("kind")
        .and_then(|k| k.as_str())
        .unwrap_or("")
        .to_string();
    if kind != N::KIND {
        return Err(Error::Model(format!(
            "{}: `{prefix}` is a `{kind}`, expected {}",
            set.origin(),
            N::NOUN
        )));
    }
    if let Some(o) = v.as_object_mut() {
        o.remove("kind");
    }
    serde_json::from_value(v).map_err(|e| bad(e.to_string()))
}
