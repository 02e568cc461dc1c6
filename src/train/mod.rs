//! Training: the loop that runs a learner on the hover task, and its run folder.
//!
//! Touches [`crate::rl`], [`crate::task`], [`crate::fsio`] and [`crate::signals`].

pub mod progress;
