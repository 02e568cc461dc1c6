//! The PX4 link of the flight loop: `wac fly` over PX4's uXRCE-DDS topics, no MAVLink.
//!
//! * [`layout`]: the pinned release's `.msg` field lists (data in `msg/`) and their XCDR1
//!   offsets;
//! * [`msgs`]: the messages and their little-endian CDR codec, checked against [`layout`];
//! * [`dds`]: topic names, QoS, the `rustdds` adapter, a participant on one interface, and
//!   the report of peers that would not match;
//! * [`handshake`]: what `wac fly` publishes to PX4 in each mode (pure logic);
//! * [`link`]: the DDS I/O thread and the flight loop's allocation-free end of it;
//! * [`sitl`]: PX4's side over the training simulator (`wac sitl --link px4`).
//!
//! The flight loop ([`crate::fly::runner`]) is the same for both links: it takes its poses
//! from [`link::Px4Link`] instead of UDP and hands its motor commands to it, and turns the
//! handshake's events into mode changes. The link, its handshake table and the set-up on a
//! real vehicle are in `docs/px4.md`.

pub mod dds;
pub mod handshake;
pub mod layout;
pub mod link;
pub mod msgs;
pub mod sitl;

use crate::config::Px4Config;

/// The DDS options of a validated `[px4]` section.
pub fn dds_options(c: &Px4Config) -> dds::DdsOptions {
    dds::DdsOptions {
        domain_id: c.domain_id,
        namespace: c.namespace.trim_matches('/').to_string(),
        interface: c.interface_ip(),
    }
}

/// The handshake timing of a validated `[px4]` section.
pub fn timing(c: &Px4Config) -> handshake::Timing {
    let ms = |x: u64| x * 1000;
    handshake::Timing {
        proof_period_us: (1e6 / c.proof_of_life_hz).round() as u64,
        warmup_us: ms(c.warmup_ms),
        switch_timeout_us: ms(c.switch_timeout_ms),
        exit_timeout_us: ms(c.exit_timeout_ms),
        command_retry_us: ms(c.command_retry_ms),
        status_timeout_us: ms(c.status_timeout_ms),
    }
}
