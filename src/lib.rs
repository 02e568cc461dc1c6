//! `wac`: train, evaluate and fly watcher-actor-critic (WAC) hover controllers for quadrotors.
//!
//! Layers, bottom to top (lower layers never import higher ones):
//!
//! * core: [`config`] (every parameter, embedded defaults, validation), [`error`], [`seeding`];
//! * physics: [`sim`] (the quadrotor, f64, sub-stepped), [`motor`] (the throttle motor model);
//! * task: [`task`] (the hover task: observation, reward, termination, action map), [`frames`]
//!   (the flight protocol's frames to the simulator's, motor order, the flight observation);
//! * control: [`pid`] (the cascaded hover PID that the watcher wraps), [`policy`] (what flies);
//! * learning: [`nn`] (hand-written networks, Adam, weights on disk), [`rl`] (the actor-critic
//!   update of QAC, DDPG and WAC);
//! * running: [`eval`] (seeded rollouts, hover metrics, disturbance scenarios, the report),
//!   [`train`] (the training loop and its run folder), [`experiment`] (`wac experiment`: many
//!   runs as child processes, the summary across seeds);
//! * output: [`plot`] (SVG figures), [`mcap_log`] (Foxglove logs, optionally on a thread),
//!   [`report`] (`wac report`: training figures and summary of run folders);
//! * tools: [`simtool`] (`wac sim`), [`tune`] (`wac tune`: PID gains of an airframe);
//! * flight: [`fly`] (the WACL v1 codec, the UDP link, the mode machine and failsafes, the
//!   flight loop of `wac fly`, the simulated vehicle of `wac sitl`, flight logs and reports);
//! * command line: [`cli`].

pub mod cli;
pub mod config;
pub mod error;
pub mod eval;
pub mod experiment;
pub mod fly;
pub mod frames;
pub mod fsio;
pub mod mcap_log;
pub mod motor;
pub mod nn;
pub mod observation;
pub mod perturb;
pub mod pid;
pub mod plot;
pub mod policy;
pub mod report;
pub mod rl;
pub mod run_folder;
pub mod seeding;
pub mod signals;
pub mod sim;
pub mod simtool;
pub mod task;
pub mod train;
pub mod tune;

pub use error::{Error, Result};
