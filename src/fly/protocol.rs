//! WACL v1, the flight-link protocol of `wac fly`: the codec of its four messages and the
//! receiver's sequence rule.
//!
//! Framing (docs/protocol.md §2): one message per UDP datagram, a 16-byte header
//! (magic "WA", version 1, msg_type, seq, t_send_us), a payload whose length is fixed by the
//! msg_type, and a CRC-32/ISO-HDLC trailer over header and payload. Every multi-byte field is
//! little-endian; every real value is an IEEE-754 `f32`.
//!
//! [`decode`] never panics and never allocates: any byte string is either a [`Datagram`] or a
//! [`DecodeError`] that the caller counts as `rx_rejected`. [`encode`] writes into a
//! caller-provided fixed buffer ([`Buf`]) and returns the bytes to send. [`SeqTracker`] is the
//! per-sender, per-msg_type duplicate and reorder filter (`rx_stale`), [`TxSeq`] the sender's
//! side of it.
//!
//! Sockets live in [`crate::fly::link`], modes in [`crate::fly::supervisor`].

use std::fmt;
use std::net::SocketAddr;

use crate::frames::NedState;
use crate::sim::V3;

/// The two magic bytes that open every datagram: ASCII "WA".
pub const MAGIC: [u8; 2] = [0x57, 0x41];
/// The protocol version this codec speaks.
pub const VERSION: u8 = 1;
/// Length of the header, bytes.
pub const HEADER_LEN: usize = 16;
/// Length of the CRC trailer, bytes.
pub const CRC_LEN: usize = 4;
/// Length of the longest datagram (a POSE), bytes.
pub const MAX_DATAGRAM_LEN: usize = HEADER_LEN + POSE_PAYLOAD_LEN + CRC_LEN;
/// A buffer that holds any WACL v1 datagram.
pub type Buf = [u8; MAX_DATAGRAM_LEN];

const POSE_PAYLOAD_LEN: usize = 88;
const MOTORS_PAYLOAD_LEN: usize = 32;
const COMMAND_PAYLOAD_LEN: usize = 16;
const STATUS_PAYLOAD_LEN: usize = 40;

/// POSE `valid` bit: the position is valid.
pub const VALID_POSITION: u8 = 1 << 0;
/// POSE `valid` bit: the velocity is valid.
pub const VALID_VELOCITY: u8 = 1 << 1;
/// POSE `valid` bit: the attitude is valid.
pub const VALID_ATTITUDE: u8 = 1 << 2;
/// POSE `valid` bit: the angular velocity is valid.
pub const VALID_ANGULAR_VELOCITY: u8 = 1 << 3;
/// All four POSE `valid` bits; a pose needs all of them (the upper four bits are ignored).
pub const VALID_ALL: u8 = VALID_POSITION | VALID_VELOCITY | VALID_ATTITUDE | VALID_ANGULAR_VELOCITY;

/// The CRC-32/ISO-HDLC of `bytes` (zlib/IEEE polynomial, reflected, init and xorout
/// 0xFFFFFFFF): the WACL trailer.
#[inline]
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

// =============================================================================================
// Field enums
// =============================================================================================

/// The kind of a message (header byte 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MsgType {
    /// 0x01, vehicle or estimator -> wac: the fused pose.
    Pose = 1,
    /// 0x02, wac -> vehicle: four motor commands and the mode.
    Motors = 2,
    /// 0x03, operator -> wac: ENGAGE, RELEASE, KILL, RESET, SET_TARGET.
    Command = 3,
    /// 0x04, wac -> operator: mode, reason, link counters, target.
    Status = 4,
}

impl MsgType {
    /// Every message type, in wire-value order.
    pub const ALL: [MsgType; 4] = [
        MsgType::Pose,
        MsgType::Motors,
        MsgType::Command,
        MsgType::Status,
    ];

    /// The type of a header byte, if known.
    pub fn from_u8(b: u8) -> Option<MsgType> {
        match b {
            1 => Some(MsgType::Pose),
            2 => Some(MsgType::Motors),
            3 => Some(MsgType::Command),
            4 => Some(MsgType::Status),
            _ => None,
        }
    }

    /// Payload length fixed by the type, bytes.
    pub const fn payload_len(self) -> usize {
        match self {
            MsgType::Pose => POSE_PAYLOAD_LEN,
            MsgType::Motors => MOTORS_PAYLOAD_LEN,
            MsgType::Command => COMMAND_PAYLOAD_LEN,
            MsgType::Status => STATUS_PAYLOAD_LEN,
        }
    }

    /// The exact datagram length of this type: header + payload + CRC, bytes.
    pub const fn datagram_len(self) -> usize {
        HEADER_LEN + self.payload_len() + CRC_LEN
    }

    /// A dense index 0..4, for per-type tables.
    pub const fn index(self) -> usize {
        self as usize - 1
    }

    /// The protocol's name of the type.
    pub const fn name(self) -> &'static str {
        match self {
            MsgType::Pose => "POSE",
            MsgType::Motors => "MOTORS",
            MsgType::Command => "COMMAND",
            MsgType::Status => "STATUS",
        }
    }
}

/// The mode of `wac fly` (MOTORS and STATUS byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Mode {
    /// Not flying: the flight controller holds the vehicle. Controls are NaN.
    Idle = 0,
    /// The policy flies: controls in [0, 1].
    Engaged = 1,
    /// A failsafe fired while engaged; latched until RESET. Controls are NaN.
    Failsafe = 2,
    /// Killed by the operator or by extreme tilt; latched until the process restarts.
    Killed = 3,
}

impl Mode {
    /// The mode of a wire byte, if known.
    pub fn from_u8(b: u8) -> Option<Mode> {
        match b {
            0 => Some(Mode::Idle),
            1 => Some(Mode::Engaged),
            2 => Some(Mode::Failsafe),
            3 => Some(Mode::Killed),
            _ => None,
        }
    }

    /// The protocol's name of the mode.
    pub const fn name(self) -> &'static str {
        match self {
            Mode::Idle => "IDLE",
            Mode::Engaged => "ENGAGED",
            Mode::Failsafe => "FAILSAFE",
            Mode::Killed => "KILLED",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why the mode is what it is, or why an ENGAGE was refused (MOTORS and STATUS byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Reason {
    /// Nothing to report.
    None = 0,
    /// No fresh valid POSE for `pose_timeout_ms` (or not yet for `engage_min_pose_ms`).
    PoseTimeout = 1,
    /// A POSE with a valid bit clear, a non-finite value, an unknown frame or a bad quaternion.
    PoseInvalid = 2,
    /// Tilt beyond the limit (engage, failsafe or kill).
    Tilt = 3,
    /// Outside the geofence box around the target.
    Geofence = 4,
    /// The policy returned a non-finite value.
    PolicyOutput = 5,
    /// Too many control cycles in a row slower than the control period.
    Overrun = 6,
    /// The operator sent KILL.
    OperatorKill = 7,
    /// The estimator's reset_counter changed (a jump in the pose).
    EstimatorReset = 8,
    /// The flight controller refused or ended the engagement (PX4 link: not armed, not in a
    /// mode ENGAGE starts from, no offboard in time, or it left offboard by itself).
    Vehicle = 9,
    /// ENGAGE accepted and being set up with the flight controller (PX4 link: the proof of
    /// life streams before the offboard switch); the mode is still IDLE.
    Engaging = 10,
}

impl Reason {
    /// The reason of a wire byte, if known.
    pub fn from_u8(b: u8) -> Option<Reason> {
        match b {
            0 => Some(Reason::None),
            1 => Some(Reason::PoseTimeout),
            2 => Some(Reason::PoseInvalid),
            3 => Some(Reason::Tilt),
            4 => Some(Reason::Geofence),
            5 => Some(Reason::PolicyOutput),
            6 => Some(Reason::Overrun),
            7 => Some(Reason::OperatorKill),
            8 => Some(Reason::EstimatorReset),
            9 => Some(Reason::Vehicle),
            10 => Some(Reason::Engaging),
            _ => None,
        }
    }

    /// The protocol's name of the reason.
    pub const fn name(self) -> &'static str {
        match self {
            Reason::None => "NONE",
            Reason::PoseTimeout => "POSE_TIMEOUT",
            Reason::PoseInvalid => "POSE_INVALID",
            Reason::Tilt => "TILT",
            Reason::Geofence => "GEOFENCE",
            Reason::PolicyOutput => "POLICY_OUTPUT",
            Reason::Overrun => "OVERRUN",
            Reason::OperatorKill => "OPERATOR_KILL",
            Reason::EstimatorReset => "ESTIMATOR_RESET",
            Reason::Vehicle => "VEHICLE",
            Reason::Engaging => "ENGAGING",
        }
    }
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// An operator command (COMMAND byte 0).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Cmd {
    /// Hand the vehicle to the policy (if the checks pass).
    Engage = 1,
    /// Hand the vehicle back to the flight controller.
    Release = 2,
    /// Stop the motors; latched until the process restarts.
    Kill = 3,
    /// Leave FAILSAFE for IDLE.
    Reset = 4,
    /// Set the hover target (world, protocol frame) from the parameter.
    SetTarget = 5,
}

impl Cmd {
    /// The command of a wire byte, if known.
    pub fn from_u8(b: u8) -> Option<Cmd> {
        match b {
            1 => Some(Cmd::Engage),
            2 => Some(Cmd::Release),
            3 => Some(Cmd::Kill),
            4 => Some(Cmd::Reset),
            5 => Some(Cmd::SetTarget),
            _ => None,
        }
    }

    /// The protocol's name of the command.
    pub const fn name(self) -> &'static str {
        match self {
            Cmd::Engage => "ENGAGE",
            Cmd::Release => "RELEASE",
            Cmd::Kill => "KILL",
            Cmd::Reset => "RESET",
            Cmd::SetTarget => "SET_TARGET",
        }
    }
}

impl fmt::Display for Cmd {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The world frame a POSE is expressed in (POSE byte 8). Both are z down and handled alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum PoseFrame {
    /// 1: local north-east-down.
    Ned = 1,
    /// 2: local forward-right-down with a fixed heading offset.
    Frd = 2,
}

impl PoseFrame {
    /// The frame of a wire byte, if known.
    pub fn from_u8(b: u8) -> Option<PoseFrame> {
        match b {
            1 => Some(PoseFrame::Ned),
            2 => Some(PoseFrame::Frd),
            _ => None,
        }
    }
}

// =============================================================================================
// Messages
// =============================================================================================

/// The 16-byte header of every datagram (magic and version are implied).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// The kind of message that follows.
    pub msg_type: MsgType,
    /// Per sender and per msg_type, +1 each message, wrapping at 2^32.
    pub seq: u32,
    /// The sender's monotonic clock when it sent the datagram, us.
    pub t_send_us: u64,
}

/// 0x01 POSE (vehicle or estimator -> wac): the fused state estimate, in the protocol frames
/// (world z down, body FRD, quaternion w, x, y, z Hamilton body -> world).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// When the estimate was valid, sender's clock, us.
    pub t_sample_us: u64,
    /// World frame byte: 1 NED, 2 FRD (see [`PoseFrame`]); kept raw so any byte round-trips.
    pub frame: u8,
    /// Validity bits ([`VALID_POSITION`] ... [`VALID_ANGULAR_VELOCITY`]); kept raw.
    pub valid: u8,
    /// +1 each time the estimator resets (a jump), wrapping.
    pub reset_counter: u8,
    /// Position, world, m.
    pub position: [f32; 3],
    /// Attitude quaternion (w, x, y, z), body -> world.
    pub q: [f32; 4],
    /// Velocity, world, m/s.
    pub velocity: [f32; 3],
    /// Angular velocity, body, rad/s.
    pub angular_velocity: [f32; 3],
    /// Position variance, world, m^2.
    pub position_variance: [f32; 3],
    /// Orientation variance (roll, pitch, yaw), rad^2.
    pub orientation_variance: [f32; 3],
}

/// Why a decoded POSE is invalid (docs/protocol.md §3, plus this codec's frame and
/// quaternion checks).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PoseProblem {
    /// These of the four `valid` bits are clear.
    MissingValid(u8),
    /// This field, read by the policy, holds a NaN or an infinity.
    NonFinite(&'static str),
    /// The frame byte is neither 1 (NED) nor 2 (FRD).
    UnknownFrame(u8),
    /// The quaternion's norm is this far from 1 (beyond the configured tolerance).
    QuaternionNorm(f32),
}

impl fmt::Display for PoseProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseProblem::MissingValid(bits) => write!(f, "valid bits 0x{bits:02x} clear"),
            PoseProblem::NonFinite(field) => write!(f, "non-finite {field}"),
            PoseProblem::UnknownFrame(b) => write!(f, "unknown frame {b}"),
            PoseProblem::QuaternionNorm(d) => write!(f, "quaternion norm off by {d}"),
        }
    }
}

impl Pose {
    /// A valid NED pose of a vehicle at rest at `position` (m, NED), rolled by `roll_deg` about
    /// its x axis, with zero variances: the usual pose of tests and benchmarks.
    pub fn still(t_sample_us: u64, position: [f32; 3], roll_deg: f64) -> Pose {
        let (s, c) = (0.5 * roll_deg.to_radians()).sin_cos();
        Pose {
            t_sample_us,
            frame: PoseFrame::Ned as u8,
            valid: VALID_ALL,
            reset_counter: 0,
            position,
            q: [c as f32, s as f32, 0.0, 0.0],
            velocity: [0.0; 3],
            angular_velocity: [0.0; 3],
            position_variance: [0.0; 3],
            orientation_variance: [0.0; 3],
        }
    }

    /// A valid NED pose with zero variances, from a kinematic state in the protocol frames.
    pub fn from_state(t_sample_us: u64, reset_counter: u8, s: &NedState) -> Pose {
        let v3 = |v: &V3| [v.x as f32, v.y as f32, v.z as f32];
        Pose {
            t_sample_us,
            frame: PoseFrame::Ned as u8,
            valid: VALID_ALL,
            reset_counter,
            position: v3(&s.p),
            q: s.q.map(|x| x as f32),
            velocity: v3(&s.v),
            angular_velocity: v3(&s.omega),
            position_variance: [0.0; 3],
            orientation_variance: [0.0; 3],
        }
    }

    /// The first reason this pose is invalid, or `None` if it is valid. A pose is invalid if
    /// any of the four valid bits is clear, any value the policy reads (position, q, velocity,
    /// angular velocity) is non-finite, the frame byte is unknown, or |‖q‖ - 1| exceeds
    /// `quat_norm_tolerance`. Variances are not read and not checked.
    pub fn problem(&self, quat_norm_tolerance: f32) -> Option<PoseProblem> {
        let missing = !self.valid & VALID_ALL;
        if missing != 0 {
            return Some(PoseProblem::MissingValid(missing));
        }
        let finite = |a: &[f32]| a.iter().all(|x| x.is_finite());
        for (name, ok) in [
            ("position", finite(&self.position)),
            ("q", finite(&self.q)),
            ("velocity", finite(&self.velocity)),
            ("angular_velocity", finite(&self.angular_velocity)),
        ] {
            if !ok {
                return Some(PoseProblem::NonFinite(name));
            }
        }
        if PoseFrame::from_u8(self.frame).is_none() {
            return Some(PoseProblem::UnknownFrame(self.frame));
        }
        let norm = self.q.iter().map(|x| x * x).sum::<f32>().sqrt();
        let off = (norm - 1.0).abs();
        // Written so that a NaN tolerance refuses every pose rather than none.
        let within = off <= quat_norm_tolerance;
        if !within {
            return Some(PoseProblem::QuaternionNorm(off));
        }
        None
    }

    /// The kinematic state of this pose in the protocol frames, in f64 (not validated: check
    /// [`Pose::problem`] first).
    pub fn state(&self) -> NedState {
        let v3 = |a: &[f32; 3]| V3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]));
        NedState {
            p: v3(&self.position),
            q: self.q.map(f64::from),
            v: v3(&self.velocity),
            omega: v3(&self.angular_velocity),
        }
    }
}

/// 0x02 MOTORS (wac -> vehicle): the mode and four motor commands in PX4 Quad-X order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Motors {
    /// `t_sample_us` of the POSE this answers (0 if none).
    pub t_sample_us: u64,
    /// `seq` of the POSE this answers (0 if none).
    pub pose_seq: u32,
    /// The mode of `wac fly`.
    pub mode: Mode,
    /// Why the mode is what it is.
    pub reason: Reason,
    /// Normalised thrust commands, PX4 order: in [0, 1] when ENGAGED, NaN otherwise.
    pub control: [f32; 4],
}

/// 0x03 COMMAND (operator -> wac).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// What to do.
    pub cmd: Cmd,
    /// The hover target (world, protocol frame, m) for SET_TARGET; 0 otherwise.
    pub param: [f32; 3],
}

/// 0x04 STATUS (wac -> operator): at the status rate and on every mode change.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Status {
    /// The mode of `wac fly`.
    pub mode: Mode,
    /// Why the mode is what it is, or why the last ENGAGE was refused.
    pub reason: Reason,
    /// Accepted POSE messages.
    pub rx_pose_ok: u32,
    /// Datagrams dropped for length, magic, version, CRC, type or a field value.
    pub rx_rejected: u32,
    /// Datagrams dropped because the sender may not send them.
    pub rx_foreign: u32,
    /// Messages dropped as duplicate or reordered.
    pub rx_stale: u32,
    /// `seq` of the last COMMAND accepted.
    pub last_cmd_seq: u32,
    /// Pose arrival to MOTORS sent in the last cycle, us.
    pub last_loop_us: f32,
    /// The hover target, world, m (NaN when none is set).
    pub target: [f32; 3],
}

/// Any WACL v1 message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Message {
    /// 0x01.
    Pose(Pose),
    /// 0x02.
    Motors(Motors),
    /// 0x03.
    Command(Command),
    /// 0x04.
    Status(Status),
}

impl Message {
    /// The header type of this message.
    pub fn msg_type(&self) -> MsgType {
        match self {
            Message::Pose(_) => MsgType::Pose,
            Message::Motors(_) => MsgType::Motors,
            Message::Command(_) => MsgType::Command,
            Message::Status(_) => MsgType::Status,
        }
    }
}

/// A decoded datagram: header and message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Datagram {
    /// The header (its `msg_type` matches the message).
    pub header: Header,
    /// The message.
    pub message: Message,
}

/// Why a datagram was rejected (all are counted as `rx_rejected`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// Shorter than the four bytes of magic, version and type.
    Short(usize),
    /// The first two bytes are not "WA".
    Magic,
    /// An unsupported version byte.
    Version(u8),
    /// An unknown msg_type byte.
    UnknownType(u8),
    /// The datagram length is not exactly the one of its msg_type.
    Length {
        /// The msg_type of the header.
        msg_type: MsgType,
        /// The received length, bytes.
        len: usize,
    },
    /// The CRC trailer does not match header + payload.
    Crc,
    /// An enumerated field holds an unknown value (MOTORS/STATUS mode or reason, COMMAND cmd).
    Field {
        /// The field's name.
        field: &'static str,
        /// The byte found.
        value: u8,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::Short(n) => write!(f, "datagram of {n} bytes is too short"),
            DecodeError::Magic => f.write_str("bad magic"),
            DecodeError::Version(v) => write!(f, "unsupported version {v}"),
            DecodeError::UnknownType(t) => write!(f, "unknown msg_type 0x{t:02x}"),
            DecodeError::Length { msg_type, len } => write!(
                f,
                "{} of {len} bytes (must be {})",
                msg_type.name(),
                msg_type.datagram_len()
            ),
            DecodeError::Crc => f.write_str("CRC mismatch"),
            DecodeError::Field { field, value } => write!(f, "unknown {field} value {value}"),
        }
    }
}

// =============================================================================================
// Byte cursors (bounds-safe by construction: a short read yields zeros, never a panic)
// =============================================================================================

struct Reader<'a> {
    rest: &'a [u8],
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Reader { rest: bytes }
    }
    fn bytes<const N: usize>(&mut self) -> [u8; N] {
        match self.rest.split_first_chunk::<N>() {
            Some((head, tail)) => {
                self.rest = tail;
                *head
            }
            None => {
                self.rest = &[];
                [0; N]
            }
        }
    }
    fn u8(&mut self) -> u8 {
        self.bytes::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.bytes())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.bytes())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.bytes())
    }
    fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.bytes())
    }
    fn f32s<const N: usize>(&mut self) -> [f32; N] {
        std::array::from_fn(|_| self.f32())
    }
}

struct Writer<'a> {
    rest: &'a mut [u8],
    written: usize,
}

impl<'a> Writer<'a> {
    fn new(buf: &'a mut [u8]) -> Self {
        Writer {
            rest: buf,
            written: 0,
        }
    }
    fn bytes<const N: usize>(&mut self, b: [u8; N]) {
        let rest = std::mem::take(&mut self.rest);
        if let Some((head, tail)) = rest.split_first_chunk_mut::<N>() {
            *head = b;
            self.rest = tail;
            self.written += N;
        }
    }
    fn u8(&mut self, x: u8) {
        self.bytes([x]);
    }
    fn u16(&mut self, x: u16) {
        self.bytes(x.to_le_bytes());
    }
    fn u32(&mut self, x: u32) {
        self.bytes(x.to_le_bytes());
    }
    fn u64(&mut self, x: u64) {
        self.bytes(x.to_le_bytes());
    }
    fn f32s(&mut self, xs: &[f32]) {
        for x in xs {
            self.bytes(x.to_le_bytes());
        }
    }
}

// =============================================================================================
// Encode and decode
// =============================================================================================

/// Encode `message` with `seq` and `t_send_us` into `buf`; returns the datagram (a prefix of
/// `buf`, exactly [`MsgType::datagram_len`] bytes). Allocates nothing. Reserved bytes are 0.
pub fn encode<'b>(message: &Message, seq: u32, t_send_us: u64, buf: &'b mut Buf) -> &'b [u8] {
    let msg_type = message.msg_type();
    let body_len = HEADER_LEN + msg_type.payload_len();
    let mut w = Writer::new(&mut buf[..]);
    w.bytes(MAGIC);
    w.u8(VERSION);
    w.u8(msg_type as u8);
    w.u32(seq);
    w.u64(t_send_us);
    match message {
        Message::Pose(p) => {
            w.u64(p.t_sample_us);
            w.u8(p.frame);
            w.u8(p.valid);
            w.u8(p.reset_counter);
            w.u8(0);
            w.f32s(&p.position);
            w.f32s(&p.q);
            w.f32s(&p.velocity);
            w.f32s(&p.angular_velocity);
            w.f32s(&p.position_variance);
            w.f32s(&p.orientation_variance);
        }
        Message::Motors(m) => {
            w.u64(m.t_sample_us);
            w.u32(m.pose_seq);
            w.u8(m.mode as u8);
            w.u8(m.reason as u8);
            w.u16(0);
            w.f32s(&m.control);
        }
        Message::Command(c) => {
            w.u8(c.cmd as u8);
            w.bytes([0u8; 3]);
            w.f32s(&c.param);
        }
        Message::Status(s) => {
            w.u8(s.mode as u8);
            w.u8(s.reason as u8);
            w.u16(0);
            w.u32(s.rx_pose_ok);
            w.u32(s.rx_rejected);
            w.u32(s.rx_foreign);
            w.u32(s.rx_stale);
            w.u32(s.last_cmd_seq);
            w.f32s(&[s.last_loop_us]);
            w.f32s(&s.target);
        }
    }
    debug_assert_eq!(w.written, body_len, "payload layout of {}", msg_type.name());
    let crc = crc32(&buf[..body_len]);
    buf[body_len..body_len + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    &buf[..body_len + CRC_LEN]
}

/// Decode one datagram, applying every framing rule of WACL v1 in this order: at least 4
/// bytes, magic, version, known msg_type, exact length for the type, CRC, then the enumerated
/// fields. Never panics, never allocates. Reserved bytes are ignored. The sequence rule is
/// the caller's ([`SeqTracker`]), as it needs the sender.
pub fn decode(bytes: &[u8]) -> Result<Datagram, DecodeError> {
    let [m0, m1, version, type_byte] = match bytes.first_chunk::<4>() {
        Some(b) => *b,
        None => return Err(DecodeError::Short(bytes.len())),
    };
    if [m0, m1] != MAGIC {
        return Err(DecodeError::Magic);
    }
    if version != VERSION {
        return Err(DecodeError::Version(version));
    }
    let msg_type = MsgType::from_u8(type_byte).ok_or(DecodeError::UnknownType(type_byte))?;
    if bytes.len() != msg_type.datagram_len() {
        return Err(DecodeError::Length {
            msg_type,
            len: bytes.len(),
        });
    }
    let Some((body, trailer)) = bytes.split_last_chunk::<CRC_LEN>() else {
        return Err(DecodeError::Short(bytes.len()));
    };
    if crc32(body) != u32::from_le_bytes(*trailer) {
        return Err(DecodeError::Crc);
    }
    let mut r = Reader::new(body);
    let _magic_version_type: [u8; 4] = r.bytes();
    let seq = r.u32();
    let t_send_us = r.u64();
    let header = Header {
        msg_type,
        seq,
        t_send_us,
    };
    let field = |field: &'static str, value: u8| DecodeError::Field { field, value };
    let message = match msg_type {
        MsgType::Pose => {
            let t_sample_us = r.u64();
            let frame = r.u8();
            let valid = r.u8();
            let reset_counter = r.u8();
            let _reserved = r.u8();
            Message::Pose(Pose {
                t_sample_us,
                frame,
                valid,
                reset_counter,
                position: r.f32s(),
                q: r.f32s(),
                velocity: r.f32s(),
                angular_velocity: r.f32s(),
                position_variance: r.f32s(),
                orientation_variance: r.f32s(),
            })
        }
        MsgType::Motors => {
            let t_sample_us = r.u64();
            let pose_seq = r.u32();
            let (mode, reason) = (r.u8(), r.u8());
            let _reserved = r.u16();
            Message::Motors(Motors {
                t_sample_us,
                pose_seq,
                mode: Mode::from_u8(mode).ok_or(field("mode", mode))?,
                reason: Reason::from_u8(reason).ok_or(field("reason", reason))?,
                control: r.f32s(),
            })
        }
        MsgType::Command => {
            let cmd = r.u8();
            let _reserved: [u8; 3] = r.bytes();
            Message::Command(Command {
                cmd: Cmd::from_u8(cmd).ok_or(field("cmd", cmd))?,
                param: r.f32s(),
            })
        }
        MsgType::Status => {
            let (mode, reason) = (r.u8(), r.u8());
            let _reserved = r.u16();
            Message::Status(Status {
                mode: Mode::from_u8(mode).ok_or(field("mode", mode))?,
                reason: Reason::from_u8(reason).ok_or(field("reason", reason))?,
                rx_pose_ok: r.u32(),
                rx_rejected: r.u32(),
                rx_foreign: r.u32(),
                rx_stale: r.u32(),
                last_cmd_seq: r.u32(),
                last_loop_us: r.f32(),
                target: r.f32s(),
            })
        }
    };
    Ok(Datagram { header, message })
}

// =============================================================================================
// Sequence numbers
// =============================================================================================

/// `seq` is newer than `last` under the protocol's wrapping rule: `(seq - last) as i32 > 0`.
#[inline]
pub fn seq_is_newer(seq: u32, last: u32) -> bool {
    (seq.wrapping_sub(last) as i32) > 0
}

/// How many senders a [`SeqTracker`] remembers; the least recently heard is forgotten first.
pub const SEQ_SENDERS: usize = 16;

#[derive(Clone, Copy, Debug)]
struct SeqSlot {
    sender: Option<SocketAddr>,
    /// Per msg_type: the last accepted seq and when it was accepted (us).
    last: [Option<(u32, u64)>; 4],
    heard_us: u64,
}

const EMPTY_SLOT: SeqSlot = SeqSlot {
    sender: None,
    last: [None; 4],
    heard_us: 0,
};

/// The receiver's duplicate and reorder filter: per sender (IP and port) and per msg_type,
/// a message is accepted only if its seq is newer than the last accepted one
/// ([`seq_is_newer`]). The first message of a kind from a sender is always accepted.
///
/// Fixed size, no allocation: it remembers [`SEQ_SENDERS`] senders and forgets the least
/// recently heard one when a new sender arrives. A (sender, msg_type) silent for longer than
/// `forget_after_us` is forgotten too, so a restarted sender whose seq starts again from 1 is
/// accepted as a new one instead of being dropped as stale until its seq catches up.
#[derive(Clone, Debug)]
pub struct SeqTracker {
    slots: [SeqSlot; SEQ_SENDERS],
    forget_after_us: u64,
}

impl SeqTracker {
    /// A tracker that forgets a (sender, msg_type) after `forget_after_us` of silence.
    pub fn new(forget_after_us: u64) -> Self {
        SeqTracker {
            slots: [EMPTY_SLOT; SEQ_SENDERS],
            forget_after_us,
        }
    }

    /// Accept (and remember) or refuse message `seq` of `msg_type` from `sender` at `now_us`.
    /// Returns false for a duplicate or reordered message (`rx_stale`).
    pub fn accept(&mut self, sender: SocketAddr, msg_type: MsgType, seq: u32, now_us: u64) -> bool {
        let k = msg_type.index();
        let i = match self.slots.iter().position(|s| s.sender == Some(sender)) {
            Some(i) => i,
            None => {
                // An empty slot, else the least recently heard sender.
                let i = self
                    .slots
                    .iter()
                    .enumerate()
                    .min_by_key(|(_, s)| (s.sender.is_some(), s.heard_us))
                    .map_or(0, |(i, _)| i);
                self.slots[i] = SeqSlot {
                    sender: Some(sender),
                    ..EMPTY_SLOT
                };
                i
            }
        };
        let slot = &mut self.slots[i];
        let fresh = match slot.last[k] {
            None => true,
            Some((last, at_us)) => {
                now_us.saturating_sub(at_us) > self.forget_after_us || seq_is_newer(seq, last)
            }
        };
        if fresh {
            slot.last[k] = Some((seq, now_us));
            slot.heard_us = now_us;
        }
        fresh
    }

    /// Forget every sender.
    pub fn clear(&mut self) {
        self.slots = [EMPTY_SLOT; SEQ_SENDERS];
    }
}

/// The sender's sequence numbers: per msg_type, starting at 1 (so that 0 can mean "none" in
/// MOTORS.pose_seq) and wrapping at 2^32.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TxSeq {
    next: [u32; 4],
}

impl Default for TxSeq {
    fn default() -> Self {
        Self::new()
    }
}

impl TxSeq {
    /// Every counter at 1.
    pub fn new() -> Self {
        TxSeq { next: [1; 4] }
    }

    /// Counters starting at `first` (a sender that wants to look new after a fast restart).
    pub fn starting_at(first: u32) -> Self {
        TxSeq { next: [first; 4] }
    }

    /// The seq for the next message of `msg_type` (and advance).
    pub fn next(&mut self, msg_type: MsgType) -> u32 {
        let k = msg_type.index();
        let s = self.next[k];
        self.next[k] = s.wrapping_add(1);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose() -> Pose {
        Pose {
            t_sample_us: 0x1122_3344_5566_7788,
            frame: 1,
            valid: VALID_ALL,
            reset_counter: 7,
            position: [1.0, -2.0, -3.5],
            q: [0.5, 0.5, -0.5, 0.5],
            velocity: [0.25, 0.5, -0.75],
            angular_velocity: [0.1, -0.2, 0.3],
            position_variance: [0.01, 0.02, 0.03],
            orientation_variance: [0.004, 0.005, 0.006],
        }
    }

    fn examples() -> [Message; 4] {
        [
            Message::Pose(pose()),
            Message::Motors(Motors {
                t_sample_us: 99,
                pose_seq: 0xdead_beef,
                mode: Mode::Engaged,
                reason: Reason::None,
                control: [0.1, 0.2, 0.3, 0.4],
            }),
            Message::Command(Command {
                cmd: Cmd::SetTarget,
                param: [1.5, -2.5, -2.0],
            }),
            Message::Status(Status {
                mode: Mode::Failsafe,
                reason: Reason::EstimatorReset,
                rx_pose_ok: 1,
                rx_rejected: 2,
                rx_foreign: 3,
                rx_stale: 4,
                last_cmd_seq: 5,
                last_loop_us: 123.5,
                target: [0.0, 1.0, -2.0],
            }),
        ]
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    #[test]
    fn every_message_round_trips_with_its_exact_length() {
        for m in examples() {
            let mut buf = [0u8; MAX_DATAGRAM_LEN];
            let bytes = encode(&m, 42, 1_000_001, &mut buf);
            assert_eq!(bytes.len(), m.msg_type().datagram_len());
            let d = decode(bytes).unwrap();
            assert_eq!(d.message, m);
            assert_eq!(
                d.header,
                Header {
                    msg_type: m.msg_type(),
                    seq: 42,
                    t_send_us: 1_000_001
                }
            );
        }
        assert_eq!(MsgType::Pose.datagram_len(), 108);
        assert_eq!(MsgType::Motors.datagram_len(), 52);
        assert_eq!(MsgType::Command.datagram_len(), 36);
        assert_eq!(MsgType::Status.datagram_len(), 60);
    }

    #[test]
    fn nan_controls_round_trip_bit_exactly() {
        let m = Message::Motors(Motors {
            t_sample_us: 0,
            pose_seq: 0,
            mode: Mode::Idle,
            reason: Reason::None,
            control: [f32::NAN; 4],
        });
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let bytes = encode(&m, 1, 2, &mut buf).to_vec();
        let Message::Motors(back) = decode(&bytes).unwrap().message else {
            panic!("not MOTORS");
        };
        assert!(back.control.iter().all(|x| x.is_nan()));
        let mut buf2 = [0u8; MAX_DATAGRAM_LEN];
        assert_eq!(encode(&Message::Motors(back), 1, 2, &mut buf2), &bytes[..]);
    }

    #[test]
    fn wire_layout_matches_the_contract() {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let m = Message::Command(Command {
            cmd: Cmd::Engage,
            param: [0.0; 3],
        });
        let b = encode(&m, 0x0403_0201, 0x0c0b_0a09_0807_0605, &mut buf);
        assert_eq!(
            &b[..20],
            &[
                0x57, 0x41, 1, 3, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 1, 0, 0, 0
            ]
        );
        let crc = crc32(&b[..32]).to_le_bytes();
        assert_eq!(&b[32..], &crc);

        // POSE field offsets (payload offset + 16).
        let p = pose();
        let b = encode(&Message::Pose(p), 0, 0, &mut buf);
        let at = |b: &[u8], o: usize| f32::from_le_bytes(b[16 + o..16 + o + 4].try_into().unwrap());
        let f = |o: usize| at(b, o);
        assert_eq!(&b[16..24], &p.t_sample_us.to_le_bytes());
        assert_eq!(&b[24..28], &[1, VALID_ALL, 7, 0]);
        assert_eq!(f(12), 1.0);
        assert_eq!(f(24), 0.5);
        assert_eq!(f(40), 0.25);
        assert_eq!(f(52), 0.1);
        assert_eq!(f(64), 0.01);
        assert_eq!(f(76), 0.004);
        assert_eq!(f(84), 0.006);

        // MOTORS: mode at 12, reason at 13, controls from 16.
        let b = encode(&examples()[1], 0, 0, &mut buf);
        assert_eq!(&b[16 + 8..16 + 16], &[0xef, 0xbe, 0xad, 0xde, 1, 0, 0, 0]);
        assert_eq!(at(b, 16), 0.1);
        assert_eq!(at(b, 28), 0.4);

        // STATUS: counters from 4, last_loop_us at 24, target from 28.
        let b = encode(&examples()[3], 0, 0, &mut buf);
        assert_eq!(&b[16..20], &[2, 8, 0, 0]);
        assert_eq!(&b[20..24], &1u32.to_le_bytes());
        assert_eq!(&b[36..40], &5u32.to_le_bytes());
        assert_eq!(at(b, 24), 123.5);
        assert_eq!(at(b, 36), -2.0);
    }

    #[test]
    fn every_receiver_rule_rejects() {
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let good = encode(&examples()[2], 5, 6, &mut buf).to_vec();
        assert!(decode(&good).is_ok());
        let with = |i: usize, v: u8| {
            let mut b = good.clone();
            b[i] = v;
            b
        };
        assert_eq!(decode(&[]), Err(DecodeError::Short(0)));
        assert_eq!(decode(&good[..3]), Err(DecodeError::Short(3)));
        assert_eq!(decode(&with(0, b'w')), Err(DecodeError::Magic));
        assert_eq!(decode(&with(2, 2)), Err(DecodeError::Version(2)));
        assert_eq!(decode(&with(3, 9)), Err(DecodeError::UnknownType(9)));
        assert_eq!(decode(&with(3, 0)), Err(DecodeError::UnknownType(0)));
        // A COMMAND header on a MOTORS-sized datagram, and the other way round.
        assert!(matches!(
            decode(&with(3, 2)),
            Err(DecodeError::Length {
                msg_type: MsgType::Motors,
                len: 36
            })
        ));
        let mut long = good.clone();
        long.push(0);
        assert!(matches!(decode(&long), Err(DecodeError::Length { .. })));
        assert!(matches!(
            decode(&good[..35]),
            Err(DecodeError::Length { .. })
        ));
        assert_eq!(decode(&with(20, 0x40)), Err(DecodeError::Crc));
        assert_eq!(decode(&with(35, good[35] ^ 1)), Err(DecodeError::Crc));
    }

    #[test]
    fn unknown_enumerated_fields_are_rejected_reserved_bytes_ignored() {
        let reseal = |mut b: Vec<u8>| {
            let n = b.len() - CRC_LEN;
            let crc = crc32(&b[..n]).to_le_bytes();
            b[n..].copy_from_slice(&crc);
            b
        };
        let mut buf = [0u8; MAX_DATAGRAM_LEN];
        let cmd = encode(&examples()[2], 1, 1, &mut buf).to_vec();
        let mut b = cmd.clone();
        b[16] = 6;
        assert_eq!(
            decode(&reseal(b)),
            Err(DecodeError::Field {
                field: "cmd",
                value: 6
            })
        );
        let mut b = cmd.clone();
        b[17] = 0xff; // reserved
        assert!(decode(&reseal(b)).is_ok());

        let motors = encode(&examples()[1], 1, 1, &mut buf).to_vec();
        let mut b = motors.clone();
        b[16 + 12] = 4;
        assert!(matches!(
            decode(&reseal(b)),
            Err(DecodeError::Field { field: "mode", .. })
        ));
        let mut b = motors.clone();
        b[16 + 13] = 11;
        assert!(matches!(
            decode(&reseal(b)),
            Err(DecodeError::Field {
                field: "reason",
                ..
            })
        ));
    }

    #[test]
    fn pose_validity() {
        let tol = 0.01;
        assert_eq!(pose().problem(tol), None);
        let mut p = pose();
        p.valid = VALID_ALL & !VALID_VELOCITY;
        assert_eq!(
            p.problem(tol),
            Some(PoseProblem::MissingValid(VALID_VELOCITY))
        );
        let mut p = pose();
        p.valid = 0xff; // upper bits are ignored
        assert_eq!(p.problem(tol), None);
        let mut p = pose();
        p.angular_velocity[2] = f32::INFINITY;
        assert_eq!(
            p.problem(tol),
            Some(PoseProblem::NonFinite("angular_velocity"))
        );
        let mut p = pose();
        p.position_variance[0] = f32::NAN; // not read by the policy
        assert_eq!(p.problem(tol), None);
        let mut p = pose();
        p.frame = 0;
        assert_eq!(p.problem(tol), Some(PoseProblem::UnknownFrame(0)));
        let mut p = pose();
        p.q = [0.0; 4];
        assert!(matches!(
            p.problem(tol),
            Some(PoseProblem::QuaternionNorm(_))
        ));
        p.q = [1.005, 0.0, 0.0, 0.0];
        assert_eq!(p.problem(tol), None);
    }

    #[test]
    fn sequence_rule_wraps_and_is_per_sender_and_type() {
        assert!(seq_is_newer(1, 0));
        assert!(!seq_is_newer(5, 5));
        assert!(!seq_is_newer(4, 5));
        assert!(seq_is_newer(0, u32::MAX));
        assert!(seq_is_newer(3, u32::MAX - 3));
        assert!(!seq_is_newer(u32::MAX, 2));
        assert!(!seq_is_newer(0x8000_0000, 0)); // exactly half way round is not newer

        let a: SocketAddr = "127.0.0.1:1000".parse().unwrap();
        let b: SocketAddr = "127.0.0.1:1001".parse().unwrap();
        let mut t = SeqTracker::new(1_000_000);
        assert!(t.accept(a, MsgType::Pose, 100, 0), "first is accepted");
        assert!(!t.accept(a, MsgType::Pose, 100, 10), "duplicate");
        assert!(t.accept(a, MsgType::Pose, 102, 20));
        assert!(!t.accept(a, MsgType::Pose, 101, 30), "reordered");
        assert!(t.accept(a, MsgType::Command, 1, 40), "first of its type");
        assert!(t.accept(b, MsgType::Pose, 1, 50), "first from another port");
        assert!(!t.accept(b, MsgType::Pose, 1, 60));
        // Across the wrap.
        assert!(t.accept(a, MsgType::Status, u32::MAX, 70));
        assert!(t.accept(a, MsgType::Status, 0, 80));
        assert!(!t.accept(a, MsgType::Status, u32::MAX, 90));
        // A sender silent for longer than the forget time starts afresh.
        assert!(!t.accept(a, MsgType::Pose, 1, 1_000_020));
        assert!(t.accept(a, MsgType::Pose, 1, 1_000_021));
    }

    #[test]
    fn tracker_evicts_the_least_recently_heard_sender() {
        let mut t = SeqTracker::new(u64::MAX);
        let addr = |port: u16| SocketAddr::from(([127, 0, 0, 1], port));
        assert!(t.accept(addr(1), MsgType::Pose, 10, 0));
        for k in 0..SEQ_SENDERS as u16 {
            // Port 1 keeps talking; ports 2.. come and go.
            assert!(t.accept(
                addr(1),
                MsgType::Pose,
                11 + u32::from(k),
                10 * u64::from(k) + 1
            ));
            assert!(t.accept(addr(2 + k), MsgType::Command, 1, 10 * u64::from(k) + 2));
        }
        // Port 1 was never evicted, so its old seq is still stale; port 2 was.
        assert!(!t.accept(addr(1), MsgType::Pose, 10, 1000));
        assert!(t.accept(addr(2), MsgType::Command, 1, 1001));
    }

    #[test]
    fn tx_seq_starts_at_one_per_type_and_wraps() {
        let mut s = TxSeq::new();
        assert_eq!(s.next(MsgType::Motors), 1);
        assert_eq!(s.next(MsgType::Motors), 2);
        assert_eq!(s.next(MsgType::Status), 1);
        let mut s = TxSeq::starting_at(u32::MAX);
        assert_eq!(s.next(MsgType::Pose), u32::MAX);
        assert_eq!(s.next(MsgType::Pose), 0);
    }
}
