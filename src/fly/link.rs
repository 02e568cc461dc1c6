//! A UDP socket that speaks WACL v1: the who-may-talk rule, the duplicate filter and the link
//! counters of STATUS (docs/protocol.md §3, §4).
//!
//! [`Link::recv`] reads one datagram into a fixed buffer (no allocation) and classifies it:
//!
//! 1. from an IP that may send nothing here: dropped, `rx_foreign` (not even decoded);
//! 2. not a valid WACL v1 datagram ([`crate::fly::protocol::decode`] fails): `rx_rejected`;
//! 3. a msg_type this sender's IP may not send here: dropped, `rx_foreign`;
//! 4. a duplicate or reordered seq from this sender ([`SeqTracker`]): `rx_stale`;
//! 5. otherwise accepted and counted per type (`rx_pose_ok` for POSE; a COMMAND also sets
//!    `last_cmd_seq`).
//!
//! Who may send what is an [`Allow`] table: for `wac fly`, POSE only from the vehicle's IP and
//! COMMAND only from the operators' IPs ([`Allow::fly`]); the vehicle side and the operator
//! side have their own ([`Allow::vehicle`], [`Allow::operator`]). [`Link::send`] encodes into a
//! fixed buffer with this sender's per-type seq ([`TxSeq`]).

use std::io;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::time::Duration;

use crate::error::{Error, Result};
use crate::fly::protocol::{
    Buf, DecodeError, Header, MAX_DATAGRAM_LEN, Message, MsgType, SeqTracker, TxSeq, decode, encode,
};

/// Receive buffer length: one byte more than the longest datagram, so that a longer one
/// arrives truncated to a length no message has and is rejected.
pub const RX_BUF_LEN: usize = MAX_DATAGRAM_LEN + 1;

/// Which IP addresses may send which message types to this socket.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Allow {
    by_type: [Vec<IpAddr>; 4],
}

impl Allow {
    /// Nobody may send anything.
    pub fn none() -> Allow {
        Allow::default()
    }

    /// Also allow `msg_type` from `ips`.
    pub fn with(mut self, msg_type: MsgType, ips: &[IpAddr]) -> Allow {
        let list = &mut self.by_type[msg_type.index()];
        for ip in ips {
            let ip = ip.to_canonical();
            if !list.contains(&ip) {
                list.push(ip);
            }
        }
        self
    }

    /// `wac fly`: POSE from the vehicle's IP, COMMAND from the operators' IPs, nothing else.
    pub fn fly(vehicle: IpAddr, operators: &[IpAddr]) -> Allow {
        Allow::none()
            .with(MsgType::Pose, &[vehicle])
            .with(MsgType::Command, operators)
    }

    /// The vehicle (`wac sitl`, a bridge): MOTORS from the IP of `wac fly`, nothing else.
    pub fn vehicle(fly: IpAddr) -> Allow {
        Allow::none().with(MsgType::Motors, &[fly])
    }

    /// An operator (`wac cmd`): STATUS from the IP of `wac fly`, nothing else.
    pub fn operator(fly: IpAddr) -> Allow {
        Allow::none().with(MsgType::Status, &[fly])
    }

    /// Whether `ip` may send `msg_type`. IPv4-mapped IPv6 addresses count as IPv4.
    pub fn allows(&self, ip: IpAddr, msg_type: MsgType) -> bool {
        self.by_type[msg_type.index()].contains(&ip.to_canonical())
    }

    /// Whether `ip` may send anything at all.
    pub fn knows(&self, ip: IpAddr) -> bool {
        let ip = ip.to_canonical();
        self.by_type.iter().any(|list| list.contains(&ip))
    }
}

/// The link counters (the first five are STATUS fields). All wrap at 2^32.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Accepted messages per type, indexed by [`MsgType::index`].
    pub accepted: [u32; 4],
    /// Dropped for length, magic, version, CRC, type or a field value.
    pub rx_rejected: u32,
    /// Dropped because the sender may not send them.
    pub rx_foreign: u32,
    /// Dropped as duplicate or reordered.
    pub rx_stale: u32,
    /// seq of the last accepted COMMAND (0 before any).
    pub last_cmd_seq: u32,
    /// Datagrams sent.
    pub tx_ok: u32,
    /// Sends that failed.
    pub tx_err: u32,
}

impl Counters {
    /// Accepted POSE messages (STATUS.rx_pose_ok).
    pub fn rx_pose_ok(&self) -> u32 {
        self.accepted[MsgType::Pose.index()]
    }
}

/// An accepted message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Received {
    /// Who sent it.
    pub from: SocketAddr,
    /// Its header.
    pub header: Header,
    /// The message.
    pub message: Message,
}

/// Why a datagram was dropped (it has been counted already).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Dropped {
    /// The sender may not send this (`rx_foreign`); `msg_type` is `None` when the sender may
    /// send nothing at all and the datagram was not decoded.
    Foreign {
        /// The sender.
        from: SocketAddr,
        /// The type it sent, if decoded.
        msg_type: Option<MsgType>,
    },
    /// Not a valid WACL v1 datagram (`rx_rejected`).
    Rejected {
        /// The sender, if known.
        from: Option<SocketAddr>,
        /// What was wrong.
        error: DecodeError,
    },
    /// A duplicate or reordered message (`rx_stale`).
    Stale {
        /// The sender.
        from: SocketAddr,
        /// Its header.
        header: Header,
    },
}

/// What one [`Link::recv`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rx {
    /// Nothing to read (now, or within the wait).
    Empty,
    /// An accepted message.
    Accepted(Received),
    /// A datagram that was dropped and counted.
    Dropped(Dropped),
}

/// A bound UDP socket with the who-may-talk rule, the duplicate filter and the counters.
#[derive(Debug)]
pub struct Link {
    socket: UdpSocket,
    local: SocketAddr,
    allow: Allow,
    seq: SeqTracker,
    tx: TxSeq,
    counters: Counters,
    rx_buf: [u8; RX_BUF_LEN],
    tx_buf: Buf,
    /// Whether the socket blocks (a wait was set with [`Link::set_wait`]).
    blocking: std::cell::Cell<bool>,
}

/// Windows reports a datagram longer than the buffer as an error (WSAEMSGSIZE).
#[cfg(windows)]
fn too_long(e: &io::Error) -> bool {
    e.raw_os_error() == Some(10040)
}

#[cfg(not(windows))]
fn too_long(_: &io::Error) -> bool {
    false
}

impl Link {
    /// Bind `addr`, non-blocking, with the who-may-talk table `allow`; the duplicate filter
    /// forgets a sender after `seq_forget_us` of silence.
    pub fn bind(addr: SocketAddr, allow: Allow, seq_forget_us: u64) -> Result<Link> {
        let err = |what: &str, e: io::Error| Error::Link(format!("{what} {addr}: {e}"));
        let socket = UdpSocket::bind(addr).map_err(|e| err("cannot bind", e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| err("cannot make non-blocking", e))?;
        let local = socket
            .local_addr()
            .map_err(|e| err("no local address for", e))?;
        Ok(Link {
            socket,
            local,
            allow,
            seq: SeqTracker::new(seq_forget_us),
            tx: TxSeq::new(),
            counters: Counters::default(),
            rx_buf: [0; RX_BUF_LEN],
            tx_buf: [0; MAX_DATAGRAM_LEN],
            blocking: std::cell::Cell::new(false),
        })
    }

    /// The address actually bound (the port, if 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.local
    }

    /// The counters so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The who-may-talk table.
    pub fn allow(&self) -> &Allow {
        &self.allow
    }

    /// Use these sequence counters for sending (a sender that restarts quickly may start
    /// from a larger number to look newer than its previous run).
    pub fn set_tx_seq(&mut self, tx: TxSeq) {
        self.tx = tx;
    }

    /// How [`Link::recv`] waits: `None` returns at once when nothing is there; `Some(d)` waits
    /// up to `d` for a datagram (a zero `d` is the same as `None`).
    pub fn set_wait(&self, wait: Option<Duration>) -> Result<()> {
        let err = |e: io::Error| Error::Link(format!("{}: cannot set the wait: {e}", self.local));
        match wait.filter(|d| !d.is_zero()) {
            None => {
                self.socket.set_nonblocking(true).map_err(err)?;
                self.blocking.set(false);
                Ok(())
            }
            Some(d) => {
                self.socket.set_nonblocking(false).map_err(err)?;
                self.socket.set_read_timeout(Some(d)).map_err(err)?;
                self.blocking.set(true);
                Ok(())
            }
        }
    }

    /// Wait up to `wait` for a datagram, then read and classify it as [`Link::recv`] does
    /// (`Rx::Empty` if none came). Unlike a socket read timeout (which the kernel rounds up
    /// to its tick: 8 ms late on a 250 Hz kernel), the wait ends within about 1 ms of `wait`:
    /// on Unix it is a `poll(2)` (millisecond resolution, rounded up, never early), and the
    /// socket is left non-blocking. Elsewhere it falls back to the socket read timeout.
    /// Never allocates.
    pub fn recv_within(&mut self, now_us: u64, wait: Duration) -> Result<Rx> {
        if !wait.is_zero() && !self.wait_readable(wait)? {
            return Ok(Rx::Empty);
        }
        self.recv(now_us)
    }

    /// Like [`Link::recv_within`], but the wait also ends when `extra` (another descriptor,
    /// such as the PX4 link's wake-up) becomes readable; the flag says whether it is.
    #[cfg(unix)]
    pub fn recv_within_or(
        &mut self,
        now_us: u64,
        wait: Duration,
        extra: std::os::fd::RawFd,
    ) -> Result<(Rx, bool)> {
        use std::os::fd::AsRawFd;
        if self.blocking.get() {
            self.set_wait(None)?;
        }
        let ms = wait.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        let mut pfd = [
            libc::pollfd {
                fd: self.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: extra,
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: `pfd` is an initialised array of two pollfds (a socket this Link owns and a
        // descriptor the caller keeps open for the call), and the count is 2; poll(2) only
        // writes `revents`.
        let n = unsafe { libc::poll(pfd.as_mut_ptr(), 2, ms) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::Interrupted => Ok((Rx::Empty, false)),
                _ => Err(Error::Link(format!("poll on {}: {e}", self.local))),
            };
        }
        let extra_ready = pfd[1].revents != 0;
        let rx = if pfd[0].revents != 0 {
            self.recv(now_us)?
        } else {
            Rx::Empty
        };
        Ok((rx, extra_ready))
    }

    /// Count a POSE accepted from another transport (the PX4 link), so that
    /// STATUS.rx_pose_ok counts the poses the loop used whatever their link.
    pub fn note_pose_accepted(&mut self) {
        let c = &mut self.counters.accepted[MsgType::Pose.index()];
        *c = c.wrapping_add(1);
    }

    /// Whether a datagram is waiting, after waiting up to `wait` for one.
    #[cfg(unix)]
    fn wait_readable(&mut self, wait: Duration) -> Result<bool> {
        use std::os::fd::AsRawFd;
        if self.blocking.get() {
            self.set_wait(None)?;
        }
        let ms = wait.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
        let mut pfd = libc::pollfd {
            fd: self.socket.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: `pfd` is a valid, initialised pollfd for a socket this Link owns, and the
        // count is 1; poll(2) only writes `revents`.
        let n = unsafe { libc::poll(&mut pfd, 1, ms) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::Interrupted => Ok(false),
                _ => Err(Error::Link(format!("poll on {}: {e}", self.local))),
            };
        }
        // An error condition (POLLERR) is left for recv to report or clear.
        Ok(n > 0)
    }

    #[cfg(not(unix))]
    fn wait_readable(&mut self, wait: Duration) -> Result<bool> {
        self.set_wait(Some(wait))?;
        Ok(true)
    }

    /// Read and classify one datagram at `now_us` (caller's monotonic clock, us). Never
    /// allocates; a malformed or unwelcome datagram is counted and reported, never an error.
    /// Errors only for a socket failure.
    pub fn recv(&mut self, now_us: u64) -> Result<Rx> {
        let (len, from) = match self.socket.recv_from(&mut self.rx_buf) {
            Ok(r) => r,
            Err(e) => {
                return match e.kind() {
                    io::ErrorKind::WouldBlock
                    | io::ErrorKind::TimedOut
                    | io::ErrorKind::Interrupted
                    // An ICMP "port unreachable" for an earlier send, on some systems.
                    | io::ErrorKind::ConnectionReset
                    | io::ErrorKind::ConnectionRefused => Ok(Rx::Empty),
                    _ if too_long(&e) => {
                        self.counters.rx_rejected = self.counters.rx_rejected.wrapping_add(1);
                        Ok(Rx::Dropped(Dropped::Rejected {
                            from: None,
                            error: DecodeError::Length {
                                msg_type: MsgType::Pose,
                                len: RX_BUF_LEN,
                            },
                        }))
                    }
                    _ => Err(Error::Link(format!("receive on {}: {e}", self.local))),
                };
            }
        };
        Ok(match self.classify(len, from, now_us) {
            Ok(received) => Rx::Accepted(received),
            Err(dropped) => Rx::Dropped(dropped),
        })
    }

    fn classify(
        &mut self,
        len: usize,
        from: SocketAddr,
        now_us: u64,
    ) -> std::result::Result<Received, Dropped> {
        let c = &mut self.counters;
        let ip = from.ip();
        if !self.allow.knows(ip) {
            c.rx_foreign = c.rx_foreign.wrapping_add(1);
            return Err(Dropped::Foreign {
                from,
                msg_type: None,
            });
        }
        let bytes = self.rx_buf.get(..len).unwrap_or(&[]);
        let d = match decode(bytes) {
            Ok(d) => d,
            Err(error) => {
                c.rx_rejected = c.rx_rejected.wrapping_add(1);
                return Err(Dropped::Rejected {
                    from: Some(from),
                    error,
                });
            }
        };
        let msg_type = d.header.msg_type;
        if !self.allow.allows(ip, msg_type) {
            c.rx_foreign = c.rx_foreign.wrapping_add(1);
            return Err(Dropped::Foreign {
                from,
                msg_type: Some(msg_type),
            });
        }
        if !self.seq.accept(from, msg_type, d.header.seq, now_us) {
            c.rx_stale = c.rx_stale.wrapping_add(1);
            return Err(Dropped::Stale {
                from,
                header: d.header,
            });
        }
        let k = msg_type.index();
        c.accepted[k] = c.accepted[k].wrapping_add(1);
        if msg_type == MsgType::Command {
            c.last_cmd_seq = d.header.seq;
        }
        Ok(Received {
            from,
            header: d.header,
            message: d.message,
        })
    }

    /// Encode `message` with the next seq of its type and send it to `to`. Returns the seq
    /// used. Never allocates.
    pub fn send(&mut self, message: &Message, to: SocketAddr, t_send_us: u64) -> Result<u32> {
        let seq = self.tx.next(message.msg_type());
        let bytes = encode(message, seq, t_send_us, &mut self.tx_buf);
        match self.socket.send_to(bytes, to) {
            Ok(_) => {
                self.counters.tx_ok = self.counters.tx_ok.wrapping_add(1);
                Ok(seq)
            }
            Err(e) => {
                self.counters.tx_err = self.counters.tx_err.wrapping_add(1);
                Err(Error::Link(format!(
                    "send {} to {to}: {e}",
                    message.msg_type().name()
                )))
            }
        }
    }

    /// Send raw bytes to `to` (fault injection and tests: a corrupted or replayed datagram).
    pub fn send_raw(&mut self, bytes: &[u8], to: SocketAddr) -> Result<()> {
        match self.socket.send_to(bytes, to) {
            Ok(_) => {
                self.counters.tx_ok = self.counters.tx_ok.wrapping_add(1);
                Ok(())
            }
            Err(e) => {
                self.counters.tx_err = self.counters.tx_err.wrapping_add(1);
                Err(Error::Link(format!("send to {to}: {e}")))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::protocol::{Cmd, Command, Mode, Motors, Pose, Reason};

    fn pose() -> Message {
        Message::Pose(Pose::still(1, [0.0, 0.0, -2.0], 0.0))
    }

    fn command() -> Message {
        Message::Command(Command {
            cmd: Cmd::Engage,
            param: [0.0; 3],
        })
    }

    fn ip(s: &str) -> IpAddr {
        s.parse().unwrap()
    }

    #[test]
    fn allow_tables() {
        let a = Allow::fly(ip("127.0.0.2"), &[ip("127.0.0.1"), ip("10.0.0.5")]);
        assert!(a.allows(ip("127.0.0.2"), MsgType::Pose));
        assert!(!a.allows(ip("127.0.0.2"), MsgType::Command));
        assert!(a.allows(ip("10.0.0.5"), MsgType::Command));
        assert!(
            a.allows(ip("::ffff:10.0.0.5"), MsgType::Command),
            "v4-mapped"
        );
        assert!(!a.allows(ip("10.0.0.5"), MsgType::Pose));
        assert!(!a.allows(ip("127.0.0.2"), MsgType::Motors));
        assert!(!a.knows(ip("127.0.0.3")));
        assert!(Allow::vehicle(ip("127.0.0.1")).allows(ip("127.0.0.1"), MsgType::Motors));
        assert!(Allow::operator(ip("127.0.0.1")).allows(ip("127.0.0.1"), MsgType::Status));
        assert!(!Allow::none().knows(ip("127.0.0.1")));
    }

    /// Bind a sender socket on `addr`, or `None` where the system has only 127.0.0.1.
    fn sender(addr: &str) -> Option<UdpSocket> {
        match UdpSocket::bind(addr) {
            Ok(s) => Some(s),
            Err(e) => {
                eprintln!("skipping: cannot bind {addr}: {e}");
                None
            }
        }
    }

    #[test]
    fn loopback_foreign_senders_are_counted_never_accepted() {
        // The vehicle is 127.0.0.2, the operator 127.0.0.3; 127.0.0.1 is a stranger.
        let (Some(vehicle), Some(operator), Some(stranger)) = (
            sender("127.0.0.2:0"),
            sender("127.0.0.3:0"),
            sender("127.0.0.1:0"),
        ) else {
            return;
        };
        let mut link = Link::bind(
            "127.0.0.1:0".parse().unwrap(),
            Allow::fly(ip("127.0.0.2"), &[ip("127.0.0.3")]),
            1_000_000,
        )
        .unwrap();
        link.set_wait(Some(Duration::from_secs(2))).unwrap();
        let to = link.local_addr();
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let mut send = |s: &UdpSocket, m: &Message, seq: u32| {
            let b = encode(m, seq, 0, &mut buf);
            s.send_to(b, to).unwrap();
        };
        let motors = Message::Motors(Motors {
            t_sample_us: 0,
            pose_seq: 0,
            mode: Mode::Idle,
            reason: Reason::None,
            control: [f32::NAN; 4],
        });
        send(&stranger, &pose(), 1); // foreign: unknown IP
        send(&stranger, &command(), 1); // foreign: unknown IP (a stranger cannot KILL)
        send(&operator, &pose(), 1); // foreign: an operator may not send POSE
        send(&vehicle, &command(), 1); // foreign: the vehicle may not command
        send(&vehicle, &motors, 1); // foreign: nobody sends MOTORS to wac fly
        send(&vehicle, &pose(), 7); // accepted
        send(&vehicle, &pose(), 7); // stale: duplicate
        send(&vehicle, &pose(), 6); // stale: reordered
        send(&operator, &command(), 3); // accepted
        vehicle.send_to(b"WA\x01\x01 garbage", to).unwrap(); // rejected
        stranger.send_to(b"garbage", to).unwrap(); // foreign, not even decoded
        vehicle.send_to(&[0u8; 200], to).unwrap(); // rejected (too long)

        let mut accepted = Vec::new();
        for k in 0..12 {
            match link.recv(k).unwrap() {
                Rx::Accepted(r) => accepted.push(r),
                Rx::Dropped(_) => {}
                Rx::Empty => panic!("datagram {k} did not arrive"),
            }
        }
        assert_eq!(accepted.len(), 2);
        assert_eq!(accepted[0].message, pose());
        assert_eq!(accepted[0].from, vehicle.local_addr().unwrap());
        assert_eq!(accepted[1].header.seq, 3);
        let c = *link.counters();
        assert_eq!(c.rx_foreign, 6, "{c:?}");
        assert_eq!(c.rx_stale, 2, "{c:?}");
        assert_eq!(c.rx_rejected, 2, "{c:?}");
        assert_eq!(c.rx_pose_ok(), 1);
        assert_eq!(c.last_cmd_seq, 3);

        // Nothing more: an empty non-blocking read.
        link.set_wait(None).unwrap();
        assert_eq!(link.recv(100).unwrap(), Rx::Empty);
    }

    /// A sender that may talk to nobody, and a `wac fly` link taking everything from loopback.
    fn loopback_pair() -> (Link, Link) {
        let a = Link::bind("127.0.0.1:0".parse().unwrap(), Allow::none(), 1_000_000).unwrap();
        let b = Link::bind(
            "127.0.0.1:0".parse().unwrap(),
            Allow::fly(ip("127.0.0.1"), &[ip("127.0.0.1")]),
            1_000_000,
        )
        .unwrap();
        (a, b)
    }

    #[test]
    fn recv_within_waits_at_least_the_wait_and_wakes_on_a_datagram() {
        let (mut a, mut b) = loopback_pair();
        let start = std::time::Instant::now();
        assert_eq!(
            b.recv_within(0, Duration::from_millis(3)).unwrap(),
            Rx::Empty
        );
        assert!(start.elapsed() >= Duration::from_millis(3), "never early");
        // After a blocking wait was set, recv_within still works (and returns to polling).
        b.set_wait(Some(Duration::from_millis(1))).unwrap();
        a.send(&pose(), b.local_addr(), 1).unwrap();
        let got = b.recv_within(0, Duration::from_secs(2)).unwrap();
        assert!(matches!(got, Rx::Accepted(_)), "{got:?}");
        assert_eq!(b.recv_within(0, Duration::ZERO).unwrap(), Rx::Empty);
    }

    #[test]
    fn send_numbers_each_type_from_one() {
        let (mut a, mut b) = loopback_pair();
        b.set_wait(Some(Duration::from_secs(2))).unwrap();
        let to = b.local_addr();
        assert_eq!(a.send(&pose(), to, 10).unwrap(), 1);
        assert_eq!(a.send(&pose(), to, 11).unwrap(), 2);
        assert_eq!(a.send(&command(), to, 12).unwrap(), 1);
        let mut seqs = Vec::new();
        for k in 0..3 {
            let Rx::Accepted(r) = b.recv(k).unwrap() else {
                panic!("not accepted");
            };
            seqs.push((r.header.msg_type, r.header.seq, r.header.t_send_us));
        }
        assert_eq!(
            seqs,
            [
                (MsgType::Pose, 1, 10),
                (MsgType::Pose, 2, 11),
                (MsgType::Command, 1, 12)
            ]
        );
        assert_eq!(a.counters().tx_ok, 3);
    }
}
