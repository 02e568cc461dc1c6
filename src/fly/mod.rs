//! The companion-computer side: `wac fly`, `wac sitl`, `wac cmd` and `wac demo`, and what
//! they are built from.
//!
//! * [`protocol`]: the WACL v1 codec and the receiver's sequence rule;
//! * [`px4`]: the PX4 link (`fly.link = "px4"`): PX4 1.16's uXRCE-DDS topics, the offboard
//!   handshake, and PX4's side for `wac sitl --link px4` (docs/px4.md);
//! * [`link`]: a UDP socket with the protocol's who-may-talk rule and link counters;
//! * [`supervisor`]: the mode machine, every failsafe and the output shaping, as pure logic
//!   driven by explicit timestamps;
//! * [`clock`]: the loops' monotonic microsecond clock and latency histogram;
//! * [`runner`]: the flight loop of `wac fly` (POSE in, policy, MOTORS out, timers);
//! * [`flight_log`]: its MCAP log, written off the control thread;
//! * [`sitl`]: the simulated vehicle of `wac sitl` and its fault injection;
//! * [`flight_report`]: the hover report of a flight (from `wac sitl`, or from a log);
//! * [`cmd`]: the operator's commands (`wac cmd`);
//! * [`demo`]: fly + sitl + ENGAGE on loopback (`wac demo`).
//!
//! Frame conversions and the flight observation live one layer down, in [`crate::frames`].

pub mod clock;
pub mod cmd;
pub mod demo;
pub mod flight_log;
pub mod flight_report;
pub mod link;
pub mod protocol;
pub mod px4;
pub mod runner;
pub mod sitl;
pub mod supervisor;
