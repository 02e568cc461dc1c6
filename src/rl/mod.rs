//! Reinforcement-learning pieces built on [`crate::nn`]: the actor-critic update shared by the
//! three learners QAC, DDPG and WAC (method.md sections 3-5).

pub mod ac;
