//! Learning: replay, noise, the blend schedule, the watcher, and the three learners.
//!
//! Touches [`crate::nn`] (networks), [`crate::pid`] and [`crate::task`].

pub mod noise;
pub mod schedule;
