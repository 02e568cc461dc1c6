//! `wac cmd`: the operator's side of WACL v1. Sends one COMMAND to `wac fly` and waits
//! briefly for the STATUS that answers it.
//!
//! `wac fly` answers every accepted COMMAND at once with a STATUS to its sender (unless
//! `fly.status_to` sends STATUS elsewhere), so the first STATUS that reaches this socket
//! reflects the command. [`verdict`] reads it: ENGAGE succeeded if the mode is ENGAGED,
//! RELEASE and RESET if it is IDLE, KILL if it is KILLED, SET_TARGET if STATUS reports the
//! target asked for; anything else is a refusal, whose reason STATUS carries.
//!
//! Each run binds a new ephemeral port on the unspecified address of the destination's
//! family (the kernel picks the source IP, which must be one of `fly.operators`), so each run
//! is a new sender for the sequence rule and numbers its COMMAND 1.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::{Duration, Instant};

use crate::error::Result;
use crate::fly::link::{Allow, Link, Received, Rx};
use crate::fly::protocol::{Cmd, Command, Message, Mode, Reason, Status};

/// What came back.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reply {
    /// The seq the COMMAND was sent with.
    pub seq: u32,
    /// The first STATUS that arrived, if any within the wait.
    pub status: Option<Status>,
}

/// What the STATUS says about the command.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// It did what was asked.
    Done,
    /// It did not; why, in words.
    Refused(String),
    /// No STATUS arrived.
    NoReply,
}

/// Send `command` to `to` and wait up to `wait` for a STATUS from that IP.
pub fn send(to: SocketAddr, command: Command, wait: Duration) -> Result<Reply> {
    let any: IpAddr = match to {
        SocketAddr::V4(_) => Ipv4Addr::UNSPECIFIED.into(),
        SocketAddr::V6(_) => Ipv6Addr::UNSPECIFIED.into(),
    };
    let mut link = Link::bind(SocketAddr::new(any, 0), Allow::operator(to.ip()), 1_000_000)?;
    let start = Instant::now();
    let now_us = || u64::try_from(start.elapsed().as_micros()).unwrap_or(u64::MAX);
    let seq = link.send(&Message::Command(command), to, now_us())?;
    let mut deadline = start + wait;
    let mut pending: Option<Status> = None;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(Reply {
                seq,
                status: pending,
            });
        }
        link.set_wait(Some(left))?;
        if let Rx::Accepted(Received {
            message: Message::Status(s),
            ..
        }) = link.recv(now_us())?
        {
            // An ENGAGE over the PX4 link is set up first (IDLE, ENGAGING): wait for the
            // STATUS that says how it ended, up to ENGAGING_WAIT more.
            if command.cmd == Cmd::Engage && s.mode == Mode::Idle && s.reason == Reason::Engaging {
                if pending.is_none() {
                    deadline = deadline.max(Instant::now() + ENGAGING_WAIT);
                }
                pending = Some(s);
                continue;
            }
            return Ok(Reply {
                seq,
                status: Some(s),
            });
        }
    }
}

/// How long [`send`] keeps waiting after an ENGAGE is answered ENGAGING (the PX4 link's
/// proof of life and offboard switch take `px4.warmup_ms` and a little).
pub const ENGAGING_WAIT: Duration = Duration::from_secs(5);

/// Whether `status` shows `command` carried out.
pub fn verdict(command: &Command, status: Option<&Status>) -> Verdict {
    let Some(s) = status else {
        return Verdict::NoReply;
    };
    let want = match command.cmd {
        Cmd::Engage => Mode::Engaged,
        Cmd::Release | Cmd::Reset => Mode::Idle,
        Cmd::Kill => Mode::Killed,
        Cmd::SetTarget => {
            let same = s
                .target
                .iter()
                .zip(&command.param)
                .all(|(a, b)| (a - b).abs() <= 1e-6 * b.abs().max(1.0));
            return if same {
                Verdict::Done
            } else {
                Verdict::Refused(format!(
                    "the target is {:?} (mode {}, reason {})",
                    s.target, s.mode, s.reason
                ))
            };
        }
    };
    if s.mode == want {
        Verdict::Done
    } else {
        Verdict::Refused(format!("mode {}, reason {}", s.mode, s.reason))
    }
}

/// One line for the terminal.
pub fn describe(command: &Command, reply: &Reply) -> String {
    let what = match command.cmd {
        Cmd::SetTarget => format!("SET_TARGET {:?}", command.param),
        c => c.name().to_string(),
    };
    match (&reply.status, verdict(command, reply.status.as_ref())) {
        (_, Verdict::NoReply) | (None, _) => format!("{what}: no STATUS arrived"),
        (Some(s), v) => {
            let t = if s.target.iter().all(|x| x.is_finite()) {
                // (+ 0.0 turns -0.0 into 0.0.)
                let [x, y, z] = s.target.map(|v| v + 0.0);
                format!("{x:.3},{y:.3},{z:.3}")
            } else {
                "none".to_string()
            };
            let head = match v {
                Verdict::Done => "done".to_string(),
                Verdict::Refused(why) => format!("REFUSED ({why})"),
                Verdict::NoReply => unreachable!(),
            };
            format!(
                "{what}: {head}: mode {} reason {}, target {t}, rx_pose_ok {}, rx_rejected {}, \
                 rx_foreign {}, rx_stale {}, last_loop_us {:.0}",
                s.mode,
                s.reason,
                s.rx_pose_ok,
                s.rx_rejected,
                s.rx_foreign,
                s.rx_stale,
                s.last_loop_us
            )
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::protocol::Reason;

    fn status(mode: Mode, reason: Reason, target: [f32; 3]) -> Status {
        Status {
            mode,
            reason,
            rx_pose_ok: 1,
            rx_rejected: 0,
            rx_foreign: 0,
            rx_stale: 0,
            last_cmd_seq: 1,
            last_loop_us: 50.0,
            target,
        }
    }

    #[test]
    fn verdicts() {
        let c = |cmd| Command {
            cmd,
            param: [0.0; 3],
        };
        let nan = [f32::NAN; 3];
        assert_eq!(verdict(&c(Cmd::Engage), None), Verdict::NoReply);
        assert_eq!(
            verdict(
                &c(Cmd::Engage),
                Some(&status(Mode::Engaged, Reason::None, nan))
            ),
            Verdict::Done
        );
        let refused = verdict(
            &c(Cmd::Engage),
            Some(&status(Mode::Idle, Reason::PoseTimeout, nan)),
        );
        assert!(matches!(&refused, Verdict::Refused(w) if w.contains("POSE_TIMEOUT")));
        assert_eq!(
            verdict(
                &c(Cmd::Kill),
                Some(&status(Mode::Killed, Reason::OperatorKill, nan))
            ),
            Verdict::Done
        );
        assert!(matches!(
            verdict(
                &c(Cmd::Reset),
                Some(&status(Mode::Killed, Reason::OperatorKill, nan))
            ),
            Verdict::Refused(_)
        ));
        let t = Command {
            cmd: Cmd::SetTarget,
            param: [1.0, 2.0, -2.0],
        };
        assert_eq!(
            verdict(
                &t,
                Some(&status(Mode::Idle, Reason::None, [1.0, 2.0, -2.0]))
            ),
            Verdict::Done
        );
        assert!(matches!(
            verdict(&t, Some(&status(Mode::Idle, Reason::None, nan))),
            Verdict::Refused(_)
        ));
    }

    #[test]
    fn no_listener_means_no_reply() {
        // A port nobody answers on: the wait runs out.
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let to = sock.local_addr().unwrap();
        let r = send(
            to,
            Command {
                cmd: Cmd::Engage,
                param: [0.0; 3],
            },
            Duration::from_millis(50),
        )
        .unwrap();
        assert_eq!((r.seq, r.status), (1, None));
        let mut buf = [0u8; 64];
        let (n, _) = sock.recv_from(&mut buf).unwrap();
        assert_eq!(n, 36, "the COMMAND went out");
    }
}
