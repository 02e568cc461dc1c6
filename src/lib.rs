//! `wac`: train, evaluate and fly watcher-actor-critic (WAC) hover controllers for quadrotors.
//!
//! Layers, bottom to top (lower layers never import higher ones):
//!
//! * core: [`config`] (every parameter, embedded defaults, validation), [`error`], [`seeding`];
//! * physics: [`sim`] (the RLSchool quadrotor, f64, sub-stepped);
//! * task: [`task`] (the hover task: observation, reward, termination, action map);
//! * control: [`pid`] (the cascaded hover PID that the watcher wraps), [`policy`] (what flies);
//! * running: [`eval`] (seeded rollouts, hover metrics, disturbance scenarios, the report);
//! * output: [`plot`] (SVG figures), [`mcap_log`] (Foxglove logs, optionally on a thread),
//!   [`report`] (`wac report`: training figures and summary of run folders);
//! * tools: [`simtool`] (`wac sim`);
//! * command line: [`cli`].

pub mod cli;
pub mod config;
pub mod error;
pub mod eval;
pub mod mcap_log;
pub mod pid;
pub mod plot;
pub mod policy;
pub mod report;
pub mod seeding;
pub mod sim;
pub mod simtool;
pub mod task;

pub use error::{Error, Result};
