//! The PX4 messages of the link and their wire form: XCDR1 little-endian, at the offsets of
//! the pinned release's `.msg` files ([`crate::fly::px4::layout`]), with no allocation.
//!
//! A sample on the wire is a 4-byte encapsulation header and a body. Writers here always send
//! `00 01 00 00` (CDR little-endian, what the Micro XRCE-DDS agent sends and what PX4's
//! client reads without checking). Readers accept only that representation: a big-endian or
//! XCDR2 sample would be misread field by field, so it is refused with
//! [`CdrError::Encoding`] and counted. A body shorter than the layout is refused
//! ([`CdrError::Short`]); trailing bytes (padding some writers add to a multiple of 4) are
//! ignored.
//!
//! | message | DDS type | body |
//! |---|---|---|
//! | [`VehicleOdometry`] | `px4_msgs::msg::dds_::VehicleOdometry_` | 114 |
//! | [`VehicleStatus`] (v1) | `px4_msgs::msg::dds_::VehicleStatus_` | 80 |
//! | [`VehicleCommandAck`] | `px4_msgs::msg::dds_::VehicleCommandAck_` | 25 |
//! | [`OffboardControlMode`] | `px4_msgs::msg::dds_::OffboardControlMode_` | 15 |
//! | [`ActuatorMotors`] | `px4_msgs::msg::dds_::ActuatorMotors_` | 68 |
//! | [`VehicleCommand`] | `px4_msgs::msg::dds_::VehicleCommand_` | 56 |
//!
//! Every `timestamp*` field on the DDS side is the companion's UNIX-epoch time in
//! microseconds (the agent's time sync converts to and from PX4's boot time); 0 means "now"
//! to PX4. NaN is carried bit for bit both ways.

use std::fmt;

/// The encapsulation header of every sample written: CDR (XCDR1) little-endian, options 0.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a sample could not be read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CdrError {
    /// Fewer than 4 bytes: no encapsulation header.
    NoHeader,
    /// The representation is not CDR little-endian (the two header bytes).
    Encoding([u8; 2]),
    /// The body is shorter than the message's layout.
    Short {
        /// The message.
        type_name: &'static str,
        /// Body bytes present.
        len: usize,
        /// Body bytes needed.
        need: usize,
    },
}

impl fmt::Display for CdrError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CdrError::NoHeader => write!(f, "no encapsulation header"),
            CdrError::Encoding(b) => write!(
                f,
                "representation {:02x} {:02x} is not CDR little-endian (00 01)",
                b[0], b[1]
            ),
            CdrError::Short {
                type_name,
                len,
                need,
            } => write!(
                f,
                "{type_name}: body of {len} bytes, the layout needs {need}"
            ),
        }
    }
}

impl std::error::Error for CdrError {}

/// A PX4 message with a fixed XCDR1 layout.
pub trait Px4Msg: Sized + Copy + Send + 'static {
    /// The type name in PX4 (`VehicleOdometry`).
    const NAME: &'static str;
    /// The DDS type name (`px4_msgs::msg::dds_::VehicleOdometry_`).
    const DDS_TYPE: &'static str;
    /// The body size, bytes.
    const SIZE: usize;
    /// Every field this codec writes or reads, with its offset: checked against the pinned
    /// release's `.msg` file by the tests.
    const FIELDS: &'static [(&'static str, usize)];
    /// Write the body into `body` (at least [`Px4Msg::SIZE`] bytes; bytes not covered by a
    /// field, padding and fields left at 0, are zeroed).
    fn encode_body(&self, body: &mut [u8]);
    /// Read a body of at least [`Px4Msg::SIZE`] bytes.
    fn decode_body(body: &[u8]) -> Self;

    /// The whole sample (header and body) into `out`; returns the bytes written
    /// (4 + [`Px4Msg::SIZE`]). `out` must hold them (a buffer of [`MAX_SAMPLE`] does).
    fn encode(&self, out: &mut [u8]) -> usize {
        out[..4].copy_from_slice(&CDR_LE_HEADER);
        let body = &mut out[4..4 + Self::SIZE];
        body.fill(0);
        self.encode_body(body);
        4 + Self::SIZE
    }

    /// Read a whole sample (header and body).
    fn decode(sample: &[u8]) -> Result<Self, CdrError> {
        let Some((head, body)) = sample.split_at_checked(4) else {
            return Err(CdrError::NoHeader);
        };
        decode_with(&[head[0], head[1]], body)
    }
}

/// The largest sample of the link (header and body), bytes.
pub const MAX_SAMPLE: usize = 4 + 114;

/// Read a body whose representation identifier (the first two header bytes) is `rep`.
pub fn decode_with<M: Px4Msg>(rep: &[u8; 2], body: &[u8]) -> Result<M, CdrError> {
    if rep != &[CDR_LE_HEADER[0], CDR_LE_HEADER[1]] {
        return Err(CdrError::Encoding(*rep));
    }
    if body.len() < M::SIZE {
        return Err(CdrError::Short {
            type_name: M::NAME,
            len: body.len(),
            need: M::SIZE,
        });
    }
    Ok(M::decode_body(body))
}

// --- little-endian field access (callers have checked the length) ----------------------------

fn rd<const N: usize>(b: &[u8], at: usize) -> [u8; N] {
    let mut a = [0; N];
    a.copy_from_slice(&b[at..at + N]);
    a
}
fn u8_at(b: &[u8], at: usize) -> u8 {
    b[at]
}
fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes(rd(b, at))
}
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(rd(b, at))
}
fn i32_at(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes(rd(b, at))
}
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(rd(b, at))
}
fn f32_at(b: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(rd(b, at))
}
fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(rd(b, at))
}
fn f32s<const N: usize>(b: &[u8], at: usize) -> [f32; N] {
    std::array::from_fn(|i| f32_at(b, at + 4 * i))
}
fn put(b: &mut [u8], at: usize, bytes: &[u8]) {
    b[at..at + bytes.len()].copy_from_slice(bytes);
}
fn put_f32s(b: &mut [u8], at: usize, v: &[f32]) {
    for (i, x) in v.iter().enumerate() {
        put(b, at + 4 * i, &x.to_le_bytes());
    }
}

// --- VehicleOdometry ------------------------------------------------------------------------

/// `VehicleOdometry.pose_frame` / `velocity_frame`: NED earth-fixed.
pub const FRAME_NED: u8 = 1;
/// `VehicleOdometry.pose_frame` / `velocity_frame`: FRD world-fixed (arbitrary heading).
pub const FRAME_FRD: u8 = 2;
/// `VehicleOdometry.velocity_frame`: FRD body-fixed.
pub const VELOCITY_FRAME_BODY_FRD: u8 = 3;

/// `/fmu/out/vehicle_odometry`: EKF2's fused pose (PX4 -> wac).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleOdometry {
    /// Publication time, us.
    pub timestamp: u64,
    /// Time the estimate is valid at, us.
    pub timestamp_sample: u64,
    /// 0 unknown, 1 NED, 2 FRD.
    pub pose_frame: u8,
    /// Position in `pose_frame`, m; NaN = invalid.
    pub position: [f32; 3],
    /// Quaternion (w, x, y, z), FRD body -> `pose_frame`; q[0] NaN = invalid.
    pub q: [f32; 4],
    /// 0 unknown, 1 NED, 2 FRD, 3 body FRD.
    pub velocity_frame: u8,
    /// Velocity in `velocity_frame`, m/s.
    pub velocity: [f32; 3],
    /// Angular velocity, body FRD, rad/s.
    pub angular_velocity: [f32; 3],
    /// Position variance, m^2.
    pub position_variance: [f32; 3],
    /// Orientation variance, rad^2.
    pub orientation_variance: [f32; 3],
    /// Velocity variance, m^2/s^2.
    pub velocity_variance: [f32; 3],
    /// +1 on every estimator reset.
    pub reset_counter: u8,
    /// Quality (0 unknown or invalid ... 100).
    pub quality: i8,
}

impl Px4Msg for VehicleOdometry {
    const NAME: &'static str = "VehicleOdometry";
    const DDS_TYPE: &'static str = "px4_msgs::msg::dds_::VehicleOdometry_";
    const SIZE: usize = 114;
    const FIELDS: &'static [(&'static str, usize)] = &[
        ("timestamp", 0),
        ("timestamp_sample", 8),
        ("pose_frame", 16),
        ("position", 20),
        ("q", 32),
        ("velocity_frame", 48),
        ("velocity", 52),
        ("angular_velocity", 64),
        ("position_variance", 76),
        ("orientation_variance", 88),
        ("velocity_variance", 100),
        ("reset_counter", 112),
        ("quality", 113),
    ];

    fn encode_body(&self, b: &mut [u8]) {
        put(b, 0, &self.timestamp.to_le_bytes());
        put(b, 8, &self.timestamp_sample.to_le_bytes());
        b[16] = self.pose_frame;
        put_f32s(b, 20, &self.position);
        put_f32s(b, 32, &self.q);
        b[48] = self.velocity_frame;
        put_f32s(b, 52, &self.velocity);
        put_f32s(b, 64, &self.angular_velocity);
        put_f32s(b, 76, &self.position_variance);
        put_f32s(b, 88, &self.orientation_variance);
        put_f32s(b, 100, &self.velocity_variance);
        b[112] = self.reset_counter;
        b[113] = self.quality as u8;
    }

    fn decode_body(b: &[u8]) -> Self {
        VehicleOdometry {
            timestamp: u64_at(b, 0),
            timestamp_sample: u64_at(b, 8),
            pose_frame: u8_at(b, 16),
            position: f32s(b, 20),
            q: f32s(b, 32),
            velocity_frame: u8_at(b, 48),
            velocity: f32s(b, 52),
            angular_velocity: f32s(b, 64),
            position_variance: f32s(b, 76),
            orientation_variance: f32s(b, 88),
            velocity_variance: f32s(b, 100),
            reset_counter: u8_at(b, 112),
            quality: u8_at(b, 113) as i8,
        }
    }
}

// --- VehicleStatus (v1) ---------------------------------------------------------------------

/// `VehicleStatus.arming_state`: disarmed.
pub const ARMING_STATE_DISARMED: u8 = 1;
/// `VehicleStatus.arming_state`: armed.
pub const ARMING_STATE_ARMED: u8 = 2;
/// `VehicleStatus.nav_state`: position control (a pilot's mode that holds position).
pub const NAV_STATE_POSCTL: u8 = 2;
/// `VehicleStatus.nav_state`: hold (auto loiter).
pub const NAV_STATE_AUTO_LOITER: u8 = 4;
/// `VehicleStatus.nav_state`: descend without position control.
pub const NAV_STATE_DESCEND: u8 = 12;
/// `VehicleStatus.nav_state`: flight termination.
pub const NAV_STATE_TERMINATION: u8 = 13;
/// `VehicleStatus.nav_state`: offboard.
pub const NAV_STATE_OFFBOARD: u8 = 14;
/// `VehicleStatus.nav_state`: auto land.
pub const NAV_STATE_AUTO_LAND: u8 = 18;

/// The name of a `nav_state` (for logs and messages).
pub fn nav_state_name(n: u8) -> &'static str {
    match n {
        0 => "MANUAL",
        1 => "ALTCTL",
        2 => "POSCTL",
        3 => "AUTO_MISSION",
        4 => "AUTO_LOITER",
        5 => "AUTO_RTL",
        6 => "POSITION_SLOW",
        10 => "ACRO",
        12 => "DESCEND",
        13 => "TERMINATION",
        14 => "OFFBOARD",
        15 => "STAB",
        17 => "AUTO_TAKEOFF",
        18 => "AUTO_LAND",
        19 => "AUTO_FOLLOW_TARGET",
        20 => "AUTO_PRECLAND",
        21 => "ORBIT",
        _ => "OTHER",
    }
}

/// `/fmu/out/vehicle_status_v1` (1.16): arming and navigation state (PX4 -> wac). Only the
/// fields the link uses; the other 31 are written as 0 and skipped when read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VehicleStatus {
    /// Publication time, us.
    pub timestamp: u64,
    /// 1 disarmed, 2 armed.
    pub arming_state: u8,
    /// When the current nav_state began, us.
    pub nav_state_timestamp: u64,
    /// The mode the user selected.
    pub nav_state_user_intention: u8,
    /// The active mode ([`NAV_STATE_OFFBOARD`], ...).
    pub nav_state: u8,
    /// In a failsafe.
    pub failsafe: bool,
    /// Every check needed to arm passes.
    pub pre_flight_checks_pass: bool,
}

impl Px4Msg for VehicleStatus {
    const NAME: &'static str = "VehicleStatus";
    const DDS_TYPE: &'static str = "px4_msgs::msg::dds_::VehicleStatus_";
    const SIZE: usize = 80;
    const FIELDS: &'static [(&'static str, usize)] = &[
        ("timestamp", 0),
        ("arming_state", 24),
        ("nav_state_timestamp", 32),
        ("nav_state_user_intention", 40),
        ("nav_state", 41),
        ("failsafe", 56),
        ("pre_flight_checks_pass", 79),
    ];

    fn encode_body(&self, b: &mut [u8]) {
        put(b, 0, &self.timestamp.to_le_bytes());
        b[24] = self.arming_state;
        put(b, 32, &self.nav_state_timestamp.to_le_bytes());
        b[40] = self.nav_state_user_intention;
        b[41] = self.nav_state;
        b[56] = u8::from(self.failsafe);
        b[79] = u8::from(self.pre_flight_checks_pass);
    }

    fn decode_body(b: &[u8]) -> Self {
        VehicleStatus {
            timestamp: u64_at(b, 0),
            arming_state: u8_at(b, 24),
            nav_state_timestamp: u64_at(b, 32),
            nav_state_user_intention: u8_at(b, 40),
            nav_state: u8_at(b, 41),
            failsafe: u8_at(b, 56) != 0,
            pre_flight_checks_pass: u8_at(b, 79) != 0,
        }
    }
}

// --- VehicleCommandAck ----------------------------------------------------------------------

/// `VehicleCommandAck.result`: accepted and executed.
pub const RESULT_ACCEPTED: u8 = 0;
/// `VehicleCommandAck.result`: temporarily rejected.
pub const RESULT_TEMPORARILY_REJECTED: u8 = 1;
/// `VehicleCommandAck.result`: denied.
pub const RESULT_DENIED: u8 = 2;
/// `VehicleCommandAck.result`: unsupported.
pub const RESULT_UNSUPPORTED: u8 = 3;

/// `/fmu/out/vehicle_command_ack`: PX4's answer to a VehicleCommand (PX4 -> wac).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VehicleCommandAck {
    /// Publication time, us.
    pub timestamp: u64,
    /// The command answered.
    pub command: u32,
    /// [`RESULT_ACCEPTED`], ...
    pub result: u8,
    /// Reason or progress.
    pub result_param1: u8,
    /// More about the result.
    pub result_param2: i32,
    /// The system the ack is for.
    pub target_system: u8,
    /// The component the ack is for.
    pub target_component: u16,
    /// The command came from outside PX4.
    pub from_external: bool,
}

impl Px4Msg for VehicleCommandAck {
    const NAME: &'static str = "VehicleCommandAck";
    const DDS_TYPE: &'static str = "px4_msgs::msg::dds_::VehicleCommandAck_";
    const SIZE: usize = 25;
    const FIELDS: &'static [(&'static str, usize)] = &[
        ("timestamp", 0),
        ("command", 8),
        ("result", 12),
        ("result_param1", 13),
        ("result_param2", 16),
        ("target_system", 20),
        ("target_component", 22),
        ("from_external", 24),
    ];

    fn encode_body(&self, b: &mut [u8]) {
        put(b, 0, &self.timestamp.to_le_bytes());
        put(b, 8, &self.command.to_le_bytes());
        b[12] = self.result;
        b[13] = self.result_param1;
        put(b, 16, &self.result_param2.to_le_bytes());
        b[20] = self.target_system;
        put(b, 22, &self.target_component.to_le_bytes());
        b[24] = u8::from(self.from_external);
    }

    fn decode_body(b: &[u8]) -> Self {
        VehicleCommandAck {
            timestamp: u64_at(b, 0),
            command: u32_at(b, 8),
            result: u8_at(b, 12),
            result_param1: u8_at(b, 13),
            result_param2: i32_at(b, 16),
            target_system: u8_at(b, 20),
            target_component: u16_at(b, 22),
            from_external: u8_at(b, 24) != 0,
        }
    }
}

// --- OffboardControlMode --------------------------------------------------------------------

/// `/fmu/in/offboard_control_mode`: the proof of life, and which set-points offboard uses
/// (wac -> PX4). The link only ever sends `direct_actuator = true` alone.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct OffboardControlMode {
    /// Publication time, us.
    pub timestamp: u64,
    /// Position set-points.
    pub position: bool,
    /// Velocity set-points.
    pub velocity: bool,
    /// Acceleration set-points.
    pub acceleration: bool,
    /// Attitude set-points.
    pub attitude: bool,
    /// Body-rate set-points.
    pub body_rate: bool,
    /// Thrust and torque set-points.
    pub thrust_and_torque: bool,
    /// Direct actuator set-points (ActuatorMotors).
    pub direct_actuator: bool,
}

impl OffboardControlMode {
    /// The proof of life of the link: `direct_actuator` alone.
    pub fn direct_actuator(timestamp: u64) -> OffboardControlMode {
        OffboardControlMode {
            timestamp,
            direct_actuator: true,
            ..OffboardControlMode::default()
        }
    }

    /// Whether exactly `direct_actuator` is set.
    pub fn is_direct_actuator_only(&self) -> bool {
        *self == OffboardControlMode::direct_actuator(self.timestamp)
    }
}

impl Px4Msg for OffboardControlMode {
    const NAME: &'static str = "OffboardControlMode";
    const DDS_TYPE: &'static str = "px4_msgs::msg::dds_::OffboardControlMode_";
    const SIZE: usize = 15;
    const FIELDS: &'static [(&'static str, usize)] = &[
        ("timestamp", 0),
        ("position", 8),
        ("velocity", 9),
        ("acceleration", 10),
        ("attitude", 11),
        ("body_rate", 12),
        ("thrust_and_torque", 13),
        ("direct_actuator", 14),
    ];

    fn encode_body(&self, b: &mut [u8]) {
        put(b, 0, &self.timestamp.to_le_bytes());
        for (i, f) in [
            self.position,
            self.velocity,
            self.acceleration,
            self.attitude,
            self.body_rate,
            self.thrust_and_torque,
            self.direct_actuator,
        ]
        .into_iter()
        .enumerate()
        {
            b[8 + i] = u8::from(f);
        }
    }

    fn decode_body(b: &[u8]) -> Self {
        let f = |i: usize| b[8 + i] != 0;
        OffboardControlMode {
            timestamp: u64_at(b, 0),
            position: f(0),
            velocity: f(1),
            acceleration: f(2),
            attitude: f(3),
            body_rate: f(4),
            thrust_and_torque: f(5),
            direct_actuator: f(6),
        }
    }
}

// --- ActuatorMotors -------------------------------------------------------------------------

/// `ActuatorMotors.control` has this many entries.
pub const NUM_CONTROLS: usize = 12;

/// `/fmu/in/actuator_motors`: motor set-points in PX4 order, [0, 1] for the non-reversible
/// motors of a multicopter, NaN = stopped (wac -> PX4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActuatorMotors {
    /// Publication time, us.
    pub timestamp: u64,
    /// Time of the sample the set-points answer (the odometry's `timestamp_sample`), us.
    pub timestamp_sample: u64,
    /// Bit k: motor k is reversible.
    pub reversible_flags: u16,
    /// Set-points; unused motors NaN.
    pub control: [f32; NUM_CONTROLS],
}

impl ActuatorMotors {
    /// Four motors in PX4 order, the other eight NaN (stopped).
    pub fn quad(timestamp: u64, timestamp_sample: u64, motors: &[f32; 4]) -> ActuatorMotors {
        let mut control = [f32::NAN; NUM_CONTROLS];
        control[..4].copy_from_slice(motors);
        ActuatorMotors {
            timestamp,
            timestamp_sample,
            reversible_flags: 0,
            control,
        }
    }
}

impl Px4Msg for ActuatorMotors {
    const NAME: &'static str = "ActuatorMotors";
    const DDS_TYPE: &'static str = "px4_msgs::msg::dds_::ActuatorMotors_";
    const SIZE: usize = 68;
    const FIELDS: &'static [(&'static str, usize)] = &[
        ("timestamp", 0),
        ("timestamp_sample", 8),
        ("reversible_flags", 16),
        ("control", 20),
    ];

    fn encode_body(&self, b: &mut [u8]) {
        put(b, 0, &self.timestamp.to_le_bytes());
        put(b, 8, &self.timestamp_sample.to_le_bytes());
        put(b, 16, &self.reversible_flags.to_le_bytes());
        put_f32s(b, 20, &self.control);
    }

    fn decode_body(b: &[u8]) -> Self {
        ActuatorMotors {
            timestamp: u64_at(b, 0),
            timestamp_sample: u64_at(b, 8),
            reversible_flags: u16_at(b, 16),
            control: f32s(b, 20),
        }
    }
}

// --- VehicleCommand -------------------------------------------------------------------------

/// `VEHICLE_CMD_NAV_LAND`: land where it is.
pub const VEHICLE_CMD_NAV_LAND: u32 = 21;
/// `VEHICLE_CMD_DO_SET_MODE`: param1 1 (custom), param2 main mode, param3 sub mode.
pub const VEHICLE_CMD_DO_SET_MODE: u32 = 176;
/// `VEHICLE_CMD_DO_FLIGHTTERMINATION`: param1 > 0.5 terminates.
pub const VEHICLE_CMD_DO_FLIGHTTERMINATION: u32 = 185;
/// `VEHICLE_CMD_COMPONENT_ARM_DISARM`: param1 1 arm, 0 disarm; param2 21196 forces.
pub const VEHICLE_CMD_COMPONENT_ARM_DISARM: u32 = 400;
/// `VEHICLE_CMD_COMPONENT_ARM_DISARM` param2 that forces a disarm in flight (MAVLink's magic).
pub const FORCE_DISARM_MAGIC: f32 = 21196.0;
/// PX4 custom main mode: position control.
pub const MAIN_MODE_POSCTL: f32 = 3.0;
/// PX4 custom main mode: auto (sub mode [`SUB_MODE_AUTO_LOITER`] or [`SUB_MODE_AUTO_LAND`]).
pub const MAIN_MODE_AUTO: f32 = 4.0;
/// PX4 custom main mode: offboard.
pub const MAIN_MODE_OFFBOARD: f32 = 6.0;
/// PX4 auto sub mode: loiter (hold).
pub const SUB_MODE_AUTO_LOITER: f32 = 3.0;
/// PX4 auto sub mode: land.
pub const SUB_MODE_AUTO_LAND: f32 = 6.0;

/// `/fmu/in/vehicle_command`: a command to PX4 (mode switches, disarm) (wac -> PX4).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehicleCommand {
    /// Publication time, us.
    pub timestamp: u64,
    /// Parameters 1-4.
    pub param1: f32,
    /// Parameter 2.
    pub param2: f32,
    /// Parameter 3.
    pub param3: f32,
    /// Parameter 4.
    pub param4: f32,
    /// Parameter 5 (f64: latitude).
    pub param5: f64,
    /// Parameter 6 (f64: longitude).
    pub param6: f64,
    /// Parameter 7.
    pub param7: f32,
    /// The command ([`VEHICLE_CMD_DO_SET_MODE`], ...).
    pub command: u32,
    /// The system that should execute it (1).
    pub target_system: u8,
    /// The component that should execute it (1).
    pub target_component: u8,
    /// Who sends it.
    pub source_system: u8,
    /// Who sends it (u16 from 1.15).
    pub source_component: u16,
    /// 0 for the first transmission.
    pub confirmation: u8,
    /// From outside PX4 (true for wac).
    pub from_external: bool,
}

impl VehicleCommand {
    /// A command from wac to system 1, component 1, with params 1-3 (the rest NaN-free 0).
    /// `source_system` / `source_component` identify wac (as MAVLink ids would).
    pub fn new(timestamp: u64, command: u32, p1: f32, p2: f32, p3: f32) -> VehicleCommand {
        VehicleCommand {
            timestamp,
            param1: p1,
            param2: p2,
            param3: p3,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command,
            target_system: 1,
            target_component: 1,
            source_system: 1,
            source_component: 1,
            confirmation: 0,
            from_external: true,
        }
    }
}

impl Px4Msg for VehicleCommand {
    const NAME: &'static str = "VehicleCommand";
    const DDS_TYPE: &'static str = "px4_msgs::msg::dds_::VehicleCommand_";
    const SIZE: usize = 56;
    const FIELDS: &'static [(&'static str, usize)] = &[
        ("timestamp", 0),
        ("param1", 8),
        ("param2", 12),
        ("param3", 16),
        ("param4", 20),
        ("param5", 24),
        ("param6", 32),
        ("param7", 40),
        ("command", 44),
        ("target_system", 48),
        ("target_component", 49),
        ("source_system", 50),
        ("source_component", 52),
        ("confirmation", 54),
        ("from_external", 55),
    ];

    fn encode_body(&self, b: &mut [u8]) {
        put(b, 0, &self.timestamp.to_le_bytes());
        put_f32s(b, 8, &[self.param1, self.param2, self.param3, self.param4]);
        put(b, 24, &self.param5.to_le_bytes());
        put(b, 32, &self.param6.to_le_bytes());
        put(b, 40, &self.param7.to_le_bytes());
        put(b, 44, &self.command.to_le_bytes());
        b[48] = self.target_system;
        b[49] = self.target_component;
        b[50] = self.source_system;
        put(b, 52, &self.source_component.to_le_bytes());
        b[54] = self.confirmation;
        b[55] = u8::from(self.from_external);
    }

    fn decode_body(b: &[u8]) -> Self {
        VehicleCommand {
            timestamp: u64_at(b, 0),
            param1: f32_at(b, 8),
            param2: f32_at(b, 12),
            param3: f32_at(b, 16),
            param4: f32_at(b, 20),
            param5: f64_at(b, 24),
            param6: f64_at(b, 32),
            param7: f32_at(b, 40),
            command: u32_at(b, 44),
            target_system: u8_at(b, 48),
            target_component: u8_at(b, 49),
            source_system: u8_at(b, 50),
            source_component: u16_at(b, 52),
            confirmation: u8_at(b, 54),
            from_external: u8_at(b, 55) != 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::px4::layout::layout_of;

    /// Every offset the codec uses is the pinned release's, and the size is the layout's.
    /// `complete`: the codec covers every field of the `.msg` (the messages it writes in
    /// full; VehicleStatus is read and written in part).
    fn check_layout<M: Px4Msg>(complete: bool) {
        let l = layout_of(M::NAME).unwrap();
        assert_eq!(M::SIZE, l.size, "{} size", M::NAME);
        for (name, off) in M::FIELDS {
            let f = l
                .field(name)
                .unwrap_or_else(|| panic!("{}.{name} is not in the .msg", M::NAME));
            assert_eq!(*off, f.offset, "{}.{name}", M::NAME);
        }
        if complete {
            let ours: Vec<&str> = M::FIELDS.iter().map(|(n, _)| *n).collect();
            let theirs: Vec<&str> = l.fields.iter().map(|f| f.name.as_str()).collect();
            assert_eq!(ours, theirs, "{} fields", M::NAME);
        }
        assert!(4 + M::SIZE <= MAX_SAMPLE);
        assert_eq!(M::DDS_TYPE, format!("px4_msgs::msg::dds_::{}_", M::NAME));
    }

    #[test]
    fn offsets_and_sizes_match_the_pinned_release() {
        check_layout::<VehicleOdometry>(true);
        check_layout::<ActuatorMotors>(true);
        check_layout::<OffboardControlMode>(true);
        check_layout::<VehicleCommand>(true);
        check_layout::<VehicleCommandAck>(true);
        check_layout::<VehicleStatus>(false);
        assert_eq!(
            [
                VehicleOdometry::SIZE,
                ActuatorMotors::SIZE,
                OffboardControlMode::SIZE,
                VehicleCommand::SIZE,
                VehicleStatus::SIZE
            ],
            [114, 68, 15, 56, 80]
        );
    }

    /// Little-endian bytes of a list of pieces, for hand-built samples.
    fn le(pieces: &[&[u8]]) -> Vec<u8> {
        pieces.concat()
    }

    fn odometry() -> VehicleOdometry {
        VehicleOdometry {
            timestamp: 0x0102_0304_0506_0708,
            timestamp_sample: 1_765_000_000_123_456,
            pose_frame: FRAME_NED,
            position: [1.5, -2.0, f32::NAN],
            q: [1.0, 0.0, -0.25, 0.5],
            velocity_frame: FRAME_NED,
            velocity: [0.125, 0.0, -3.0],
            angular_velocity: [0.5, -0.5, 1.0],
            position_variance: [0.01, 0.02, 0.03],
            orientation_variance: [0.1, 0.2, 0.3],
            velocity_variance: [1.0, 2.0, 3.0],
            reset_counter: 7,
            quality: -1,
        }
    }

    fn f(x: f32) -> [u8; 4] {
        x.to_le_bytes()
    }

    #[test]
    fn vehicle_odometry_against_hand_built_bytes() {
        let o = odometry();
        let want = le(&[
            &[0, 1, 0, 0],
            &[8, 7, 6, 5, 4, 3, 2, 1],
            &1_765_000_000_123_456u64.to_le_bytes(),
            &[1, 0, 0, 0],
            &f(1.5),
            &f(-2.0),
            &[0x00, 0x00, 0xc0, 0x7f], // the canonical quiet NaN, little-endian
            &f(1.0),
            &f(0.0),
            &f(-0.25),
            &f(0.5),
            &[1, 0, 0, 0],
            &f(0.125),
            &f(0.0),
            &f(-3.0),
            &f(0.5),
            &f(-0.5),
            &f(1.0),
            &f(0.01),
            &f(0.02),
            &f(0.03),
            &f(0.1),
            &f(0.2),
            &f(0.3),
            &f(1.0),
            &f(2.0),
            &f(3.0),
            &[7, 0xff],
        ]);
        assert_eq!(want.len(), 4 + 114);
        let mut buf = [0xaa; MAX_SAMPLE];
        let n = o.encode(&mut buf);
        assert_eq!(&buf[..n], &want[..]);
        let back = VehicleOdometry::decode(&want).unwrap();
        assert!(back.position[2].is_nan());
        assert_eq!(
            back.position[2].to_bits(),
            f32::NAN.to_bits(),
            "NaN bit for bit"
        );
        assert_eq!(back.timestamp, o.timestamp);
        assert_eq!((back.reset_counter, back.quality), (7, -1));
        assert_eq!(back.q, o.q);
        assert_eq!(back.velocity_variance, o.velocity_variance);
    }

    #[test]
    fn readers_refuse_other_encodings_and_short_bodies() {
        let mut buf = [0; MAX_SAMPLE];
        let n = odometry().encode(&mut buf);
        let mut be = buf;
        be[1] = 0x00; // CDR_BE
        assert_eq!(
            VehicleOdometry::decode(&be[..n]),
            Err(CdrError::Encoding([0, 0]))
        );
        let mut xcdr2 = buf;
        xcdr2[1] = 0x07; // CDR2_LE
        assert!(matches!(
            VehicleOdometry::decode(&xcdr2[..n]),
            Err(CdrError::Encoding([0, 7]))
        ));
        assert_eq!(
            VehicleOdometry::decode(&buf[..n - 1]),
            Err(CdrError::Short {
                type_name: "VehicleOdometry",
                len: 113,
                need: 114
            })
        );
        assert_eq!(VehicleOdometry::decode(&buf[..3]), Err(CdrError::NoHeader));
        // Trailing padding (a writer rounding to 4 bytes) is ignored.
        let mut padded = buf[..n].to_vec();
        padded.extend([0, 0]);
        assert_eq!(
            VehicleOdometry::decode(&padded).unwrap().timestamp,
            odometry().timestamp
        );
        assert!(
            CdrError::Encoding([0, 0])
                .to_string()
                .contains("not CDR little-endian")
        );
    }

    #[test]
    fn actuator_motors_against_hand_built_bytes() {
        let m = ActuatorMotors::quad(10, 9, &[0.25, 0.5, 1.0, 0.0]);
        let mut want = le(&[
            &[0, 1, 0, 0],
            &10u64.to_le_bytes(),
            &9u64.to_le_bytes(),
            &[0, 0, 0, 0],
            &f(0.25),
            &f(0.5),
            &f(1.0),
            &f(0.0),
        ]);
        for _ in 4..12 {
            want.extend(f32::NAN.to_le_bytes());
        }
        assert_eq!(want.len(), 4 + 68);
        let mut buf = [0; MAX_SAMPLE];
        let n = m.encode(&mut buf);
        assert_eq!(&buf[..n], &want[..]);
        let back = ActuatorMotors::decode(&want).unwrap();
        assert_eq!(&back.control[..4], &[0.25, 0.5, 1.0, 0.0]);
        assert!(back.control[4..].iter().all(|x| x.is_nan()));
        let mut flags = want.clone();
        flags[4 + 16] = 0x05;
        assert_eq!(ActuatorMotors::decode(&flags).unwrap().reversible_flags, 5);
    }

    #[test]
    fn offboard_control_mode_against_hand_built_bytes() {
        let m = OffboardControlMode::direct_actuator(0x1122);
        let want = [
            0, 1, 0, 0, 0x22, 0x11, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1,
        ];
        let mut buf = [0; MAX_SAMPLE];
        let n = m.encode(&mut buf);
        assert_eq!(&buf[..n], &want);
        let back = OffboardControlMode::decode(&want).unwrap();
        assert!(back.direct_actuator && back.is_direct_actuator_only());
        let mut pos = want;
        pos[4 + 8] = 1;
        let p = OffboardControlMode::decode(&pos).unwrap();
        assert!(p.position && !p.is_direct_actuator_only());
    }

    #[test]
    fn vehicle_command_against_hand_built_bytes() {
        let mut c = VehicleCommand::new(5, VEHICLE_CMD_DO_SET_MODE, 1.0, MAIN_MODE_OFFBOARD, 0.0);
        c.param5 = 47.5;
        c.param6 = -8.25;
        c.param7 = f32::NAN;
        c.source_component = 0x0190;
        let want = le(&[
            &[0, 1, 0, 0],
            &5u64.to_le_bytes(),
            &f(1.0),
            &f(6.0),
            &f(0.0),
            &f(0.0),
            &47.5f64.to_le_bytes(),
            &(-8.25f64).to_le_bytes(),
            &f32::NAN.to_le_bytes(),
            &176u32.to_le_bytes(),
            &[1, 1, 1, 0],
            &[0x90, 0x01],
            &[0, 1],
        ]);
        assert_eq!(want.len(), 4 + 56);
        let mut buf = [0; MAX_SAMPLE];
        let n = c.encode(&mut buf);
        assert_eq!(&buf[..n], &want[..]);
        let back = VehicleCommand::decode(&want).unwrap();
        assert_eq!(back.source_component, 0x0190);
        assert!(back.param7.is_nan());
        assert_eq!((back.param5, back.param6), (47.5, -8.25));
        assert_eq!((back.command, back.from_external), (176, true));
    }

    #[test]
    fn vehicle_status_against_hand_built_bytes() {
        let mut want = vec![0u8; 4 + 80];
        want[1] = 1;
        want[4..12].copy_from_slice(&99u64.to_le_bytes());
        want[4 + 24] = ARMING_STATE_ARMED;
        want[4 + 32..4 + 40].copy_from_slice(&77u64.to_le_bytes());
        want[4 + 40] = NAV_STATE_OFFBOARD;
        want[4 + 41] = NAV_STATE_AUTO_LOITER;
        want[4 + 56] = 1;
        want[4 + 79] = 1;
        let s = VehicleStatus::decode(&want).unwrap();
        assert_eq!(
            s,
            VehicleStatus {
                timestamp: 99,
                arming_state: ARMING_STATE_ARMED,
                nav_state_timestamp: 77,
                nav_state_user_intention: NAV_STATE_OFFBOARD,
                nav_state: NAV_STATE_AUTO_LOITER,
                failsafe: true,
                pre_flight_checks_pass: true,
            }
        );
        let mut buf = [0xee; MAX_SAMPLE];
        let n = s.encode(&mut buf);
        assert_eq!(&buf[..n], &want[..], "the fields not used are written as 0");
        assert_eq!(nav_state_name(s.nav_state), "AUTO_LOITER");
    }

    #[test]
    fn vehicle_command_ack_against_hand_built_bytes() {
        let a = VehicleCommandAck {
            timestamp: 3,
            command: VEHICLE_CMD_DO_SET_MODE,
            result: RESULT_DENIED,
            result_param1: 4,
            result_param2: -2,
            target_system: 1,
            target_component: 0x0102,
            from_external: true,
        };
        let want = le(&[
            &[0, 1, 0, 0],
            &3u64.to_le_bytes(),
            &176u32.to_le_bytes(),
            &[2, 4, 0, 0],
            &(-2i32).to_le_bytes(),
            &[1, 0, 0x02, 0x01],
            &[1],
        ]);
        let mut buf = [0; MAX_SAMPLE];
        let n = a.encode(&mut buf);
        assert_eq!(&buf[..n], &want[..]);
        assert_eq!(VehicleCommandAck::decode(&want).unwrap(), a);
    }
}
