//! `wac`: train, evaluate and fly watcher-actor-critic (WAC) hover controllers for quadrotors.
//!
//! Layers, bottom to top, and the modules in each. Every module imports only modules listed
//! before it, so the list is also an order in which the crate could be built up
//! (`tests/layers.rs` checks every `crate::` path in `src/` against it, and that every module
//! is listed once).
//!
//! * base: [`error`] (the error type), [`fsio`] (atomic and special-file writes), [`seeding`]
//!   (named random streams), [`signals`] (Ctrl-C and SIGTERM);
//! * file formats: [`plot`] (SVG figures), [`mcap_log`] (Foxglove logs, optionally on a thread);
//! * parameters: [`motor`] (the throttle motor model's parameters and closed forms),
//!   [`config`] (every parameter, embedded defaults, validation), [`perturb`] (seeded airframe
//!   perturbations);
//! * physics: [`sim`] (the quadrotor, f64, sub-stepped, both motor models);
//! * task: [`task`] (the hover task: observation, reward, termination, action map),
//!   [`observation`] (what the networks see: the observation layouts and their one builder,
//!   the same in training and in flight), [`frames`] (the flight protocol's frames to the
//!   simulator's, motor order, the flight observation);
//! * control: [`pid`] (the cascaded hover PID that the watcher wraps), [`nn`] (hand-written
//!   networks, Adam, weights on disk, inference), [`policy`] (what flies: an actor or the PID);
//! * learning: [`rl`] (replay, noise, the blend schedule, the watcher, the actor-critic update
//!   and the learners QAC, DDPG, WAC and TD3), [`run_folder`] (every file of a training run:
//!   rows, summary, checkpoints);
//! * running: [`eval`] (seeded rollouts, hover metrics, disturbance scenarios, the report),
//!   [`train`] (the training loop), [`report`] (`wac report`: training figures and summary of
//!   run folders), [`experiment`] (`wac experiment`: many runs as child processes, the summary
//!   across seeds), [`simtool`] (`wac sim`), [`tune`] (`wac tune`: PID gains of an airframe);
//! * flight: [`fly`] (the WACL v1 codec, the UDP link, the PX4 link, the mode machine and
//!   failsafes, the flight loop of `wac fly`, the simulated vehicle of `wac sitl`, flight logs
//!   and reports);
//! * command line: [`cli`].
//!
//! The documents behind the code: `docs/method.md` (the learners), `docs/model.md` (the
//! simulator and the task), `docs/protocol.md` (WACL v1), `docs/px4.md`, `docs/airframes.md`.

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
