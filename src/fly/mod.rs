//! The companion-computer side: what `wac fly` and `wac sitl` are built from.
//!
//! * [`protocol`]: the WACL v1 codec and the receiver's sequence rule;
//! * [`link`]: a UDP socket with the protocol's who-may-talk rule and link counters;
//! * [`supervisor`]: the mode machine, every failsafe and the output shaping, as pure logic
//!   driven by explicit timestamps.
//!
//! Frame conversions and the flight observation live one layer down, in [`crate::frames`].
//! Touches [`crate::config`] (the `[fly]` section), [`crate::frames`] and [`crate::sim`].

pub mod link;
pub mod protocol;
pub mod supervisor;
