//! Learning: the actor-critic update shared by QAC, DDPG and WAC (method.md sections 3-5),
//! replay, noise, the blend schedule, the watcher, and the three learners.
//!
//! Touches [`crate::nn`] (networks), [`crate::pid`] and [`crate::task`].

pub mod ac;
pub mod noise;
pub mod replay;
pub mod schedule;
pub mod watcher;
