//! The vehicle-side handshake of the PX4 link, as pure logic driven by explicit timestamps:
//! what `wac fly` publishes to PX4 in each mode, and when PX4 is taken to be in offboard.
//!
//! ```text
//! Idle --engage()--> Warmup --warmup_ms--> Switching --PX4 reports OFFBOARD--> Offboard
//!  ^                   |                      | switch_timeout_ms (abort)        |
//!  |                   +---- exit() ----------+----------------------------------+--> Leaving
//!  +---------- PX4 reports it left offboard, or exit_timeout_ms ------------------------+
//! Offboard --PX4 leaves OFFBOARD by itself--> Idle (PX4 is in charge)
//! ```
//!
//! | phase | OffboardControlMode | ActuatorMotors | VehicleCommand |
//! |---|---|---|---|
//! | Idle | none | none | none |
//! | Warmup | `direct_actuator`, `proof_of_life_hz` | none | none |
//! | Switching | as Warmup | none | DO_SET_MODE offboard, every `command_retry_ms` |
//! | Offboard | as Warmup | every answer to a pose | none |
//! | Leaving (hold, land) | as Warmup | none | DO_SET_MODE hold or land, every `command_retry_ms` |
//! | Leaving (kill) | as Warmup | NaN (stopped) while PX4 is in offboard | forced disarm, every `command_retry_ms` |
//!
//! PX4 is "in offboard" once it says so: a VehicleStatus with `nav_state` OFFBOARD, or an
//! accepted VehicleCommandAck of this link's DO_SET_MODE offboard (it comes before the next
//! 5 Hz status). It has "left" once a VehicleStatus says another `nav_state` (and, for a kill,
//! `arming_state` DISARMED). [`Handshake::ready`] is the vehicle's part of the ENGAGE checks:
//! a fresh VehicleStatus (within `status_timeout_ms`), armed, in POSCTL or AUTO_LOITER (modes
//! that hold position, where a RELEASE returns), no PX4 failsafe.
//!
//! The runner turns [`Event`]s into mode changes: [`Event::Offboard`] lets the supervisor
//! ENGAGE, [`Event::Aborted`] refuses the pending ENGAGE, [`Event::TookOver`] ends an
//! engagement that PX4 (a pilot, or PX4's own failsafe) ended.

use crate::fly::px4::msgs::{
    ARMING_STATE_ARMED, ARMING_STATE_DISARMED, FORCE_DISARM_MAGIC, MAIN_MODE_AUTO,
    MAIN_MODE_OFFBOARD, NAV_STATE_AUTO_LOITER, NAV_STATE_OFFBOARD, NAV_STATE_POSCTL,
    RESULT_ACCEPTED, SUB_MODE_AUTO_LAND, SUB_MODE_AUTO_LOITER, VEHICLE_CMD_COMPONENT_ARM_DISARM,
    VEHICLE_CMD_DO_SET_MODE, VehicleCommandAck, VehicleStatus, nav_state_name,
};

/// The handshake's timing (from `[px4]`), us and Hz.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// Proof-of-life period, us.
    pub proof_period_us: u64,
    /// Proof of life before the offboard switch, us (PX4 needs more than 1 s).
    pub warmup_us: u64,
    /// No offboard reported this long after the first switch command: abort, us.
    pub switch_timeout_us: u64,
    /// Leaving: stop the proof of life after this even if PX4 has not reported, us.
    pub exit_timeout_us: u64,
    /// Resend an unanswered command after this, us.
    pub command_retry_us: u64,
    /// A VehicleStatus older than this is stale, us.
    pub status_timeout_us: u64,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            proof_period_us: 50_000,
            warmup_us: 1_200_000,
            switch_timeout_us: 1_500_000,
            exit_timeout_us: 1_000_000,
            command_retry_us: 250_000,
            status_timeout_us: 1_500_000,
        }
    }
}

/// How an engagement ends on PX4's side.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// PX4 holds position (AUTO_LOITER): RELEASE, and a failsafe with `failsafe_action = "hold"`.
    Hold,
    /// PX4 lands (AUTO_LAND): a failsafe.
    Land,
    /// Motors stopped, forced disarm: KILL.
    Kill,
}

impl Exit {
    /// The command that asks for it: (command, param1, param2, param3).
    pub fn command(self) -> (u32, f32, f32, f32) {
        match self {
            Exit::Hold => (
                VEHICLE_CMD_DO_SET_MODE,
                1.0,
                MAIN_MODE_AUTO,
                SUB_MODE_AUTO_LOITER,
            ),
            Exit::Land => (
                VEHICLE_CMD_DO_SET_MODE,
                1.0,
                MAIN_MODE_AUTO,
                SUB_MODE_AUTO_LAND,
            ),
            Exit::Kill => (
                VEHICLE_CMD_COMPONENT_ARM_DISARM,
                0.0,
                FORCE_DISARM_MAGIC,
                0.0,
            ),
        }
    }

    /// The name.
    pub fn name(self) -> &'static str {
        match self {
            Exit::Hold => "hold",
            Exit::Land => "land",
            Exit::Kill => "kill",
        }
    }
}

/// The offboard switch command: DO_SET_MODE, custom, main mode OFFBOARD.
pub const OFFBOARD_COMMAND: (u32, f32, f32, f32) =
    (VEHICLE_CMD_DO_SET_MODE, 1.0, MAIN_MODE_OFFBOARD, 0.0);

/// Where the handshake is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Nothing published; PX4 flies in its own mode.
    Idle,
    /// Proof of life streaming since `since_us`; the switch comes after `warmup_us`.
    Warmup {
        /// Start of the proof of life.
        since_us: u64,
    },
    /// The offboard switch was first sent at `since_us`; waiting for PX4 to report it.
    Switching {
        /// First switch command.
        since_us: u64,
    },
    /// PX4 is in offboard and flies the link's motor commands.
    Offboard,
    /// Ending an engagement since `since_us`: the exit command until PX4 reports it.
    Leaving {
        /// How.
        exit: Exit,
        /// Since when.
        since_us: u64,
    },
}

/// What happened, for the runner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Event {
    /// PX4 reports offboard: the supervisor may ENGAGE.
    Offboard,
    /// The pending ENGAGE failed on PX4's side (no offboard in time); a hold command went out.
    Aborted,
    /// PX4 left offboard by itself (pilot or PX4 failsafe): the engagement is over.
    TookOver {
        /// The nav_state PX4 is in now.
        nav_state: u8,
    },
    /// An exit is complete (PX4 reported it, or `exit_timeout_ms` passed).
    Left {
        /// PX4 reported the exit (false: timed out; its offboard loss takes over).
        confirmed: bool,
    },
}

/// What to publish now (from [`Handshake::poll`]).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outputs {
    /// Publish an OffboardControlMode (`direct_actuator`) now.
    pub proof_of_life: bool,
    /// Publish this VehicleCommand now: (command, param1, param2, param3).
    pub command: Option<(u32, f32, f32, f32)>,
    /// Something the runner must act on.
    pub event: Option<Event>,
}

/// What ActuatorMotors may carry now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MotorsOut {
    /// Publish nothing (PX4 is not in offboard, or is being handed back).
    Silent,
    /// Publish the motor commands.
    Control,
    /// Publish NaN (motors stopped): a kill while PX4 is in offboard.
    Stop,
}

/// The vehicle-side handshake.
#[derive(Clone, Debug)]
pub struct Handshake {
    t: Timing,
    phase: Phase,
    status: Option<(VehicleStatus, u64)>,
    /// PX4's timestamp of an accepted ack of the offboard switch, until a status confirms.
    offboard_acked: Option<u64>,
    last_proof_us: Option<u64>,
    last_command_us: Option<u64>,
}

impl Handshake {
    /// Idle, no status yet.
    pub fn new(t: Timing) -> Handshake {
        Handshake {
            t,
            phase: Phase::Idle,
            status: None,
            offboard_acked: None,
            last_proof_us: None,
            last_command_us: None,
        }
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The timing.
    pub fn timing(&self) -> &Timing {
        &self.t
    }

    /// The last VehicleStatus and when it arrived.
    pub fn status(&self) -> Option<&(VehicleStatus, u64)> {
        self.status.as_ref()
    }

    /// Whether an ENGAGE is pending (proof of life streaming, PX4 not yet in offboard).
    pub fn engaging(&self) -> bool {
        matches!(self.phase, Phase::Warmup { .. } | Phase::Switching { .. })
    }

    fn px4_in_offboard(&self) -> bool {
        self.status
            .is_some_and(|(s, _)| s.nav_state == NAV_STATE_OFFBOARD)
    }

    /// A VehicleStatus arrived at `now_us`.
    pub fn on_status(&mut self, now_us: u64, s: &VehicleStatus) {
        self.status = Some((*s, now_us));
    }

    /// A VehicleCommandAck arrived.
    pub fn on_ack(&mut self, ack: &VehicleCommandAck) {
        if matches!(self.phase, Phase::Switching { .. })
            && ack.command == VEHICLE_CMD_DO_SET_MODE
            && ack.result == RESULT_ACCEPTED
        {
            self.offboard_acked = Some(ack.timestamp);
        }
    }

    /// The vehicle's part of the ENGAGE checks at `now_us`: why not, in words, or `Ok`.
    pub fn ready(&self, now_us: u64) -> Result<(), String> {
        if !matches!(self.phase, Phase::Idle) {
            return Err("an engagement is still being set up or handed back".into());
        }
        let Some((s, at)) = self.status else {
            return Err("no VehicleStatus from PX4 yet".into());
        };
        let age = now_us.saturating_sub(at);
        if age > self.t.status_timeout_us {
            return Err(format!("PX4's VehicleStatus is {} ms old", age / 1000));
        }
        if s.arming_state != ARMING_STATE_ARMED {
            return Err(format!(
                "PX4 is not armed (arming_state {})",
                s.arming_state
            ));
        }
        if s.failsafe {
            return Err("PX4 is in a failsafe".into());
        }
        if !matches!(s.nav_state, NAV_STATE_POSCTL | NAV_STATE_AUTO_LOITER) {
            return Err(format!(
                "PX4 is in {} (nav_state {}); ENGAGE starts from POSCTL or AUTO_LOITER",
                nav_state_name(s.nav_state),
                s.nav_state
            ));
        }
        Ok(())
    }

    /// Start an engagement at `now_us` (after [`Handshake::ready`] and the pose checks
    /// passed): the proof of life starts.
    pub fn engage(&mut self, now_us: u64) {
        self.phase = Phase::Warmup { since_us: now_us };
        self.offboard_acked = None;
        self.last_proof_us = None;
        self.last_command_us = None;
    }

    /// End an engagement (or a pending one) at `now_us`. From Warmup nothing was asked of
    /// PX4, so it simply stops; from Switching, Offboard or Leaving the exit command goes out
    /// until PX4 reports it. A kill from Idle disarms too (the operator's KILL stops the
    /// motors whatever mode PX4 is in). A kill replaces another exit; another exit does not
    /// replace a kill.
    pub fn exit(&mut self, now_us: u64, exit: Exit) {
        let leaving = Phase::Leaving {
            exit,
            since_us: now_us,
        };
        self.phase = match (self.phase, exit) {
            (
                Phase::Leaving {
                    exit: Exit::Kill, ..
                },
                _,
            ) => return,
            (Phase::Idle, Exit::Kill) => leaving,
            (Phase::Idle, _) => return,
            (Phase::Warmup { .. }, Exit::Kill) => leaving,
            (Phase::Warmup { .. }, _) => Phase::Idle,
            _ => leaving,
        };
        self.last_command_us = None;
    }

    /// What ActuatorMotors may carry now.
    pub fn motors(&self) -> MotorsOut {
        match self.phase {
            Phase::Offboard => MotorsOut::Control,
            Phase::Leaving {
                exit: Exit::Kill, ..
            } if self.px4_in_offboard() => MotorsOut::Stop,
            _ => MotorsOut::Silent,
        }
    }

    fn proof_due(&mut self, now_us: u64) -> bool {
        let due = self
            .last_proof_us
            .is_none_or(|t| now_us.saturating_sub(t) >= self.t.proof_period_us);
        if due {
            self.last_proof_us = Some(now_us);
        }
        due
    }

    fn command_due(&mut self, now_us: u64) -> bool {
        let due = self
            .last_command_us
            .is_none_or(|t| now_us.saturating_sub(t) >= self.t.command_retry_us);
        if due {
            self.last_command_us = Some(now_us);
        }
        due
    }

    /// The earliest time [`Handshake::poll`] has something to do, if any.
    pub fn next_due_us(&self) -> Option<u64> {
        let proof = self.last_proof_us.map_or(0, |t| t + self.t.proof_period_us);
        match self.phase {
            Phase::Idle => None,
            Phase::Warmup { since_us } => Some(proof.min(since_us + self.t.warmup_us)),
            Phase::Switching { .. } | Phase::Leaving { .. } => Some(
                proof.min(
                    self.last_command_us
                        .map_or(0, |t| t + self.t.command_retry_us),
                ),
            ),
            Phase::Offboard => Some(proof),
        }
    }

    /// The timers and PX4's reports at `now_us`: what to publish, and what happened.
    pub fn poll(&mut self, now_us: u64) -> Outputs {
        let mut out = Outputs::default();
        match self.phase {
            Phase::Idle => return out,
            Phase::Warmup { since_us } => {
                if now_us.saturating_sub(since_us) > self.t.warmup_us {
                    self.phase = Phase::Switching { since_us: now_us };
                    self.last_command_us = Some(now_us);
                    out.command = Some(OFFBOARD_COMMAND);
                }
            }
            Phase::Switching { since_us } => {
                if self.px4_in_offboard() || self.offboard_acked.is_some() {
                    self.phase = Phase::Offboard;
                    out.event = Some(Event::Offboard);
                } else if now_us.saturating_sub(since_us) > self.t.switch_timeout_us {
                    // PX4 may still switch on a late command: ask it to hold.
                    self.phase = Phase::Leaving {
                        exit: Exit::Hold,
                        since_us: now_us,
                    };
                    self.last_command_us = Some(now_us);
                    out.command = Some(Exit::Hold.command());
                    out.event = Some(Event::Aborted);
                } else if self.command_due(now_us) {
                    out.command = Some(OFFBOARD_COMMAND);
                }
            }
            Phase::Offboard => {
                // Left by itself: a status that says another mode, unless it is older (PX4's
                // timestamp) than the ack that confirmed the switch.
                if let Some((s, _)) = self.status
                    && s.nav_state != NAV_STATE_OFFBOARD
                    && self.offboard_acked.is_none_or(|ack| s.timestamp > ack)
                {
                    self.phase = Phase::Idle;
                    out.event = Some(Event::TookOver {
                        nav_state: s.nav_state,
                    });
                    return out;
                }
                if self.px4_in_offboard() {
                    // From now on a status is the word on the mode.
                    self.offboard_acked = None;
                }
            }
            Phase::Leaving { exit, since_us } => {
                let done = self.status.is_some_and(|(s, at)| {
                    at >= since_us
                        && s.nav_state != NAV_STATE_OFFBOARD
                        && (exit != Exit::Kill || s.arming_state == ARMING_STATE_DISARMED)
                });
                if done || now_us.saturating_sub(since_us) > self.t.exit_timeout_us {
                    self.phase = Phase::Idle;
                    out.event = Some(Event::Left { confirmed: done });
                    return out;
                }
                if self.command_due(now_us) {
                    out.command = Some(exit.command());
                }
            }
        }
        out.proof_of_life = self.proof_due(now_us);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::px4::msgs::{NAV_STATE_AUTO_LAND, RESULT_DENIED};

    const MS: u64 = 1000;

    fn status(arming: u8, nav: u8) -> VehicleStatus {
        VehicleStatus {
            timestamp: 0,
            arming_state: arming,
            nav_state_timestamp: 0,
            nav_state_user_intention: nav,
            nav_state: nav,
            failsafe: false,
            pre_flight_checks_pass: true,
        }
    }

    fn armed(nav: u8) -> VehicleStatus {
        status(ARMING_STATE_ARMED, nav)
    }

    /// Proof-of-life times, (time, command, param2) of each command, events.
    type Run = (Vec<u64>, Vec<(u64, u32, f32)>, Vec<Event>);

    /// Poll every ms from `from` to `to` (exclusive).
    fn run(h: &mut Handshake, from: u64, to: u64) -> Run {
        let (mut proofs, mut cmds, mut events) = (vec![], vec![], vec![]);
        let mut t = from;
        while t < to {
            let o = h.poll(t);
            if o.proof_of_life {
                proofs.push(t);
            }
            if let Some((c, _, p2, _)) = o.command {
                cmds.push((t, c, p2));
            }
            events.extend(o.event);
            t += MS;
        }
        (proofs, cmds, events)
    }

    #[test]
    fn idle_publishes_nothing() {
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        let (p, c, e) = run(&mut h, 0, 3000 * MS);
        assert!(p.is_empty() && c.is_empty() && e.is_empty());
        assert_eq!(h.motors(), MotorsOut::Silent);
        assert_eq!(h.next_due_us(), None);
    }

    #[test]
    fn engage_is_refused_until_px4_is_armed_in_a_holding_mode() {
        let mut h = Handshake::new(Timing::default());
        assert!(h.ready(0).unwrap_err().contains("no VehicleStatus"));
        h.on_status(0, &status(ARMING_STATE_DISARMED, NAV_STATE_POSCTL));
        assert!(h.ready(0).unwrap_err().contains("not armed"));
        h.on_status(0, &armed(NAV_STATE_AUTO_LAND));
        assert!(h.ready(0).unwrap_err().contains("AUTO_LAND"));
        let mut fs = armed(NAV_STATE_POSCTL);
        fs.failsafe = true;
        h.on_status(0, &fs);
        assert!(h.ready(0).unwrap_err().contains("failsafe"));
        h.on_status(0, &armed(NAV_STATE_AUTO_LOITER));
        assert_eq!(h.ready(1_500 * MS), Ok(()));
        assert!(
            h.ready(1_501 * MS).unwrap_err().contains("old"),
            "stale status"
        );
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        assert_eq!(h.ready(0), Ok(()));
    }

    #[test]
    fn engage_streams_proof_of_life_for_more_than_a_second_before_the_switch() {
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        h.engage(0);
        assert!(h.engaging());
        let (p, c, e) = run(&mut h, 0, 1_300 * MS);
        // Proof of life at 20 Hz from the start, no motors, one switch after 1.2 s (> 1 s).
        assert_eq!(p.first(), Some(&0));
        assert!(p.windows(2).all(|w| w[1] - w[0] == 50 * MS), "{p:?}");
        assert_eq!(
            c,
            vec![(1_201 * MS, VEHICLE_CMD_DO_SET_MODE, MAIN_MODE_OFFBOARD)]
        );
        assert!(e.is_empty());
        assert_eq!(
            h.motors(),
            MotorsOut::Silent,
            "no ActuatorMotors before offboard"
        );
        // Unanswered: repeated every 250 ms.
        let (_, c, _) = run(&mut h, 1_300 * MS, 1_700 * MS);
        assert_eq!(
            c,
            vec![(1_451 * MS, VEHICLE_CMD_DO_SET_MODE, MAIN_MODE_OFFBOARD)]
        );
        // PX4 reports offboard: ENGAGED, motors allowed.
        h.on_status(1_700 * MS, &armed(NAV_STATE_OFFBOARD));
        assert_eq!(h.poll(1_701 * MS).event, Some(Event::Offboard));
        assert_eq!(h.phase(), Phase::Offboard);
        assert_eq!(h.motors(), MotorsOut::Control);
        // While engaged: proof of life continues, no commands.
        let (p, c, e) = run(&mut h, 1_702 * MS, 2_702 * MS);
        assert_eq!(p.len(), 20);
        assert!(c.is_empty() && e.is_empty());
    }

    #[test]
    fn an_accepted_ack_is_offboard_before_the_next_status() {
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        h.engage(0);
        run(&mut h, 0, 1_202 * MS);
        let mut ack = VehicleCommandAck {
            timestamp: 1_205,
            command: VEHICLE_CMD_DO_SET_MODE,
            result: RESULT_DENIED,
            result_param1: 0,
            result_param2: 0,
            target_system: 1,
            target_component: 1,
            from_external: false,
        };
        h.on_ack(&ack);
        assert_eq!(h.poll(1_210 * MS).event, None, "a denial is not offboard");
        ack.result = RESULT_ACCEPTED;
        h.on_ack(&ack);
        assert_eq!(h.poll(1_220 * MS).event, Some(Event::Offboard));
        assert_eq!(
            h.motors(),
            MotorsOut::Control,
            "the old POSCTL status is not a take-over"
        );
        assert_eq!(h.poll(1_230 * MS).event, None);
        // A status older than the ack still saying POSCTL is no take-over; a newer one is.
        let mut old = armed(NAV_STATE_POSCTL);
        old.timestamp = 1_100;
        h.on_status(1_240 * MS, &old);
        assert_eq!(h.poll(1_241 * MS).event, None);
        let mut new = old;
        new.timestamp = 2_000;
        h.on_status(2_000 * MS, &new);
        assert_eq!(
            h.poll(2_001 * MS).event,
            Some(Event::TookOver {
                nav_state: NAV_STATE_POSCTL
            })
        );
        assert_eq!((h.phase(), h.motors()), (Phase::Idle, MotorsOut::Silent));
    }

    #[test]
    fn no_offboard_in_time_aborts_with_a_hold_command() {
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        h.engage(0);
        let (_, c, e) = run(&mut h, 0, 2_800 * MS);
        assert_eq!(e, vec![Event::Aborted]);
        let hold = c.iter().find(|(_, _, p2)| *p2 == MAIN_MODE_AUTO).unwrap();
        assert_eq!(hold.0, 2_702 * MS, "switch at 1.201 s + 1.5 s");
        assert!(matches!(
            h.phase(),
            Phase::Leaving {
                exit: Exit::Hold,
                ..
            }
        ));
        // PX4 says POSCTL (it never switched): done.
        h.on_status(2_800 * MS, &armed(NAV_STATE_POSCTL));
        assert_eq!(
            h.poll(2_801 * MS).event,
            Some(Event::Left { confirmed: true })
        );
        assert_eq!(h.phase(), Phase::Idle);
    }

    fn offboard() -> (Handshake, u64) {
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        h.engage(0);
        run(&mut h, 0, 1_202 * MS);
        h.on_status(1_250 * MS, &armed(NAV_STATE_OFFBOARD));
        assert_eq!(h.poll(1_251 * MS).event, Some(Event::Offboard));
        (h, 1_252 * MS)
    }

    #[test]
    fn release_ends_in_px4_hold_by_a_command() {
        let (mut h, t) = offboard();
        h.exit(t, Exit::Hold);
        assert_eq!(h.motors(), MotorsOut::Silent, "no motors once handed back");
        let (p, c, e) = run(&mut h, t, t + 300 * MS);
        assert_eq!(
            c.iter().map(|x| (x.1, x.2)).collect::<Vec<_>>(),
            vec![
                (VEHICLE_CMD_DO_SET_MODE, MAIN_MODE_AUTO),
                (VEHICLE_CMD_DO_SET_MODE, MAIN_MODE_AUTO)
            ]
        );
        assert_eq!(Exit::Hold.command().3, SUB_MODE_AUTO_LOITER);
        assert!(!p.is_empty(), "proof of life until PX4 has switched");
        assert!(e.is_empty());
        h.on_status(t + 300 * MS, &armed(NAV_STATE_AUTO_LOITER));
        assert_eq!(
            h.poll(t + 301 * MS).event,
            Some(Event::Left { confirmed: true })
        );
        let (p, c, _) = run(&mut h, t + 302 * MS, t + 2000 * MS);
        assert!(p.is_empty() && c.is_empty(), "silent after");
    }

    #[test]
    fn failsafe_ends_in_px4_land_by_a_command_and_silence_after_the_timeout() {
        let (mut h, t) = offboard();
        h.exit(t, Exit::Land);
        let (_, c, e) = run(&mut h, t, t + 1_100 * MS);
        assert!(
            c.iter().all(|x| x.2 == MAIN_MODE_AUTO) && c.len() == 5,
            "{c:?}"
        );
        assert_eq!(Exit::Land.command().3, SUB_MODE_AUTO_LAND);
        // PX4 never answered: after 1 s the proof of life stops (its offboard loss acts).
        assert_eq!(e, vec![Event::Left { confirmed: false }]);
        assert_eq!(h.phase(), Phase::Idle);
    }

    #[test]
    fn kill_stops_the_motors_then_disarms_by_force() {
        let (mut h, t) = offboard();
        h.exit(t, Exit::Kill);
        assert_eq!(
            h.motors(),
            MotorsOut::Stop,
            "NaN motors while still in offboard"
        );
        h.exit(t, Exit::Land);
        assert!(
            matches!(
                h.phase(),
                Phase::Leaving {
                    exit: Exit::Kill,
                    ..
                }
            ),
            "kill stays"
        );
        let o = h.poll(t);
        assert_eq!(
            o.command,
            Some((
                VEHICLE_CMD_COMPONENT_ARM_DISARM,
                0.0,
                FORCE_DISARM_MAGIC,
                0.0
            ))
        );
        // Out of offboard but still armed: not done, motors no longer published.
        h.on_status(t + 10 * MS, &armed(NAV_STATE_AUTO_LOITER));
        assert_eq!(h.motors(), MotorsOut::Silent);
        assert_eq!(h.poll(t + 11 * MS).event, None);
        h.on_status(
            t + 20 * MS,
            &status(ARMING_STATE_DISARMED, NAV_STATE_AUTO_LOITER),
        );
        assert_eq!(
            h.poll(t + 21 * MS).event,
            Some(Event::Left { confirmed: true })
        );
        // A kill from Idle disarms too.
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        h.exit(0, Exit::Kill);
        assert_eq!(
            h.poll(1).command.map(|c| c.0),
            Some(VEHICLE_CMD_COMPONENT_ARM_DISARM)
        );
        assert_eq!(
            h.motors(),
            MotorsOut::Silent,
            "never motors outside offboard"
        );
    }

    #[test]
    fn exit_during_warmup_stops_without_a_command() {
        let mut h = Handshake::new(Timing::default());
        h.on_status(0, &armed(NAV_STATE_POSCTL));
        h.engage(0);
        run(&mut h, 0, 500 * MS);
        h.exit(500 * MS, Exit::Hold);
        assert_eq!(h.phase(), Phase::Idle);
        let (p, c, _) = run(&mut h, 500 * MS, 3000 * MS);
        assert!(p.is_empty() && c.is_empty());
        // RELEASE while idle asks nothing of PX4.
        h.exit(3000 * MS, Exit::Hold);
        assert_eq!(h.phase(), Phase::Idle);
    }

    #[test]
    fn px4_leaving_offboard_by_itself_ends_the_engagement_silently() {
        let (mut h, t) = offboard();
        h.poll(t);
        h.on_status(t + 100 * MS, &armed(NAV_STATE_POSCTL));
        assert_eq!(
            h.poll(t + 101 * MS),
            Outputs {
                proof_of_life: false,
                command: None,
                event: Some(Event::TookOver {
                    nav_state: NAV_STATE_POSCTL
                })
            }
        );
        let (p, c, _) = run(&mut h, t + 102 * MS, t + 2000 * MS);
        assert!(
            p.is_empty() && c.is_empty(),
            "PX4 is in charge: nothing more"
        );
    }
}
