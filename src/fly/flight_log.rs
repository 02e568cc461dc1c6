//! The flight log of `wac fly`: what the control loop records, and the thread that turns it
//! into a Foxglove MCAP file.
//!
//! The control thread must not allocate or wait on the disk, so it never builds JSON: it
//! hands plain `Copy` [`Record`]s to [`FlightLogger::log`], which puts them on a bounded
//! queue whose storage is allocated once at start-up (`try_send`; a full queue drops the
//! record and counts it, never blocks). A relay thread serialises each record into JSON
//! messages and passes them to a [`BackgroundLog`], whose own thread writes the MCAP file and
//! flushes it at least every second. [`FlightLogger::finish`] (or dropping the logger) drains
//! both queues and finishes the file, so every exit path, including SIGINT and SIGTERM
//! handled by the loop, leaves a complete log.
//!
//! Topics (all JSON with JSON Schemas, times on the wall clock):
//!
//! | topic | schema | what |
//! |---|---|---|
//! | `/fly/info` | `wac.FlyInfo` | once: addresses, thresholds, policy, target |
//! | `/fly/pose` | `wac.FlyPose` | every accepted POSE as received (NED, FRD), seq, arrival |
//! | `/fly/pose_ned` | `foxglove.PoseInFrame` | the same pose in frame `ned`, for the 3D panel |
//! | `/fly/observation` | `wac.Observation` | the 16 policy inputs, by name |
//! | `/fly/policy` | `wac.PolicyOutput` | volts (simulator order), raw and shaped commands (PX4) |
//! | `/fly/motors` | `wac.Motors` | every MOTORS sent (answers and repeats) |
//! | `/fly/timing` | `wac.LoopTiming` | pose arrival to MOTORS sent, policy time, us |
//! | `/fly/status` | `wac.Status` | every STATUS sent |
//! | `/fly/events` | `wac.FlyEvent` | mode transitions, commands and their outcome, dropped datagrams, start and shutdown |
//! | `/fly/link` | `wac.LinkCounters` | link counters, at the STATUS rate |

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::fly::clock::Clock;
use crate::fly::link::{Counters, Dropped};
use crate::fly::protocol::{Cmd, Command, Mode, Motors, Pose, Reason, Status};
use crate::fly::supervisor::{CommandOutcome, Transition};
use crate::mcap_log::{
    BackgroundLog, ChannelId, JsonSchema, LogOptions, LogSender, LogSummary, Time,
    pose_in_frame_schema,
};
use crate::task::{Action, OBS_NAMES, Obs};

/// Records the relay queue holds (about 0.5 kB each, allocated once).
pub const QUEUE_RECORDS: usize = 4096;

/// What the policy saw and said in one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolicyRecord {
    /// The observation.
    pub obs: Obs,
    /// The policy's motor voltages, simulator order, V.
    pub volts: Action,
    /// Those voltages as normalised commands in PX4 order, before shaping.
    pub raw: [f64; 4],
    /// The hover target, world NED, m.
    pub target: [f64; 3],
    /// Time spent building the observation and running the policy, us.
    pub policy_us: u64,
}

/// One control cycle: a POSE in, a MOTORS out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleRecord {
    /// Pose arrival, loop clock, us.
    pub arrival_us: u64,
    /// MOTORS sent, loop clock, us.
    pub sent_us: u64,
    /// seq of the POSE.
    pub pose_seq: u32,
    /// The POSE as received.
    pub pose: Pose,
    /// The policy's part, when it ran (ENGAGED).
    pub policy: Option<PolicyRecord>,
    /// The MOTORS sent (shaped controls).
    pub motors: Motors,
    /// seq of the MOTORS, 0 if the send failed.
    pub motors_seq: u32,
}

/// What caused a mode transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cause {
    /// A POSE (invalid, estimator reset, tilt, geofence, timeout noticed on arrival).
    Pose,
    /// The timer (pose timeout without a pose).
    Timer,
    /// The policy's output.
    Policy,
    /// Slow cycles.
    Overrun,
    /// An operator command.
    Command,
    /// The loop is stopping (SIGINT, SIGTERM, or told to).
    Shutdown,
    /// The flight controller (PX4 link: offboard confirmed, or PX4 left it by itself).
    Vehicle,
}

impl Cause {
    /// A lower-case name.
    pub const fn name(self) -> &'static str {
        match self {
            Cause::Pose => "pose",
            Cause::Vehicle => "vehicle",
            Cause::Timer => "timer",
            Cause::Policy => "policy",
            Cause::Overrun => "overrun",
            Cause::Command => "command",
            Cause::Shutdown => "shutdown",
        }
    }
}

/// One thing the control loop records. Plain data: building one allocates nothing.
// The records are moved into a queue allocated once; boxing the large variant would allocate
// on every cycle.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Record {
    /// A control cycle.
    Cycle(CycleRecord),
    /// A MOTORS that answers no pose (a repeat, a mode change, the final one).
    Motors {
        /// Sent at, us.
        at_us: u64,
        /// Its seq (0 if the send failed).
        seq: u32,
        /// The message.
        motors: Motors,
    },
    /// A STATUS sent.
    Status {
        /// Sent at, us.
        at_us: u64,
        /// To.
        to: SocketAddr,
        /// The message.
        status: Status,
    },
    /// A mode transition.
    Transition {
        /// The transition.
        tr: Transition,
        /// What caused it.
        cause: Cause,
        /// The target STATUS reports after it, world NED, m (NaN: none).
        target: [f32; 3],
    },
    /// An accepted COMMAND and what it did.
    Command {
        /// Arrival, us.
        at_us: u64,
        /// Sender.
        from: SocketAddr,
        /// Its seq.
        seq: u32,
        /// The command.
        command: Command,
        /// What it did.
        outcome: CommandOutcome,
        /// Mode and reason after it.
        mode: Mode,
        /// Reason after it.
        reason: Reason,
    },
    /// A dropped datagram (counted in the link counters).
    Dropped {
        /// Arrival, us.
        at_us: u64,
        /// Why.
        dropped: Dropped,
    },
    /// Link counters and mode, at the STATUS rate.
    Link {
        /// When, us.
        at_us: u64,
        /// The counters.
        counters: Counters,
        /// Mode.
        mode: Mode,
        /// Reason.
        reason: Reason,
        /// Last cycle, us.
        last_loop_us: f32,
    },
    /// A step of the PX4 link's handshake (docs/px4.md), with PX4's last reported state.
    Px4 {
        /// When, us.
        at_us: u64,
        /// What happened (`"engage: proof of life"`, `"offboard"`, `"hold"` ...).
        what: &'static str,
        /// PX4's last `nav_state` (255: none yet).
        nav_state: u8,
        /// PX4's last `arming_state` (0: none yet).
        arming_state: u8,
    },
    /// The loop started or stopped.
    Lifecycle {
        /// When, us.
        at_us: u64,
        /// `"start"`, `"stop"`, `"signal"`, `"error"`.
        what: &'static str,
    },
}

/// What the log says about the run, written once at the start (`/fly/info`).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FlyInfo {
    /// The policy's name.
    pub policy: String,
    /// The address bound.
    pub bind: String,
    /// The vehicle.
    pub vehicle: String,
    /// The operators' IPs.
    pub operators: Vec<String>,
    /// Control period, s.
    pub dt: f64,
    /// The hover target given at start-up (world NED, m), if any.
    pub target: Option<[f64; 3]>,
    /// The `[fly]` section in force.
    pub fly: Value,
}

fn obj(title: &str, description: &str, props: Value) -> JsonSchema {
    JsonSchema::new(
        title,
        json!({ "title": title, "description": description, "type": "object", "properties": props }),
    )
}

fn num(d: &str) -> Value {
    json!({ "type": "number", "description": d })
}

fn int(d: &str) -> Value {
    json!({ "type": "integer", "description": d })
}

fn string(d: &str) -> Value {
    json!({ "type": "string", "description": d })
}

fn xyz_schema(d: &str) -> Value {
    json!({
        "type": "object", "description": d,
        "properties": { "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"} }
    })
}

fn array4(d: &str) -> Value {
    json!({ "type": "array", "items": { "type": ["number", "null"] }, "minItems": 4, "maxItems": 4,
            "description": d })
}

fn time_prop() -> Value {
    json!({
        "type": "object", "description": "Time of the message",
        "properties": { "sec": {"type": "integer"}, "nsec": {"type": "integer"} }
    })
}

/// The schemas of every `wac fly` topic, in [`TOPICS`] order.
pub fn schemas() -> Vec<JsonSchema> {
    let q = json!({
        "type": "object", "description": "Attitude quaternion, body FRD -> world NED",
        "properties": { "w": {"type": "number"}, "x": {"type": "number"},
                        "y": {"type": "number"}, "z": {"type": "number"} }
    });
    let mut obs_props = serde_json::Map::new();
    obs_props.insert("timestamp".into(), time_prop());
    obs_props.insert("pose_seq".into(), int("seq of the POSE"));
    for name in OBS_NAMES {
        obs_props.insert(name.into(), num("observation channel (simulator frames)"));
    }
    vec![
        obj(
            "wac.FlyInfo",
            "The configuration of a wac fly run",
            json!({
                "policy": string("policy name"), "bind": string("address bound"),
                "vehicle": string("vehicle address"),
                "operators": { "type": "array", "items": {"type": "string"} },
                "dt": num("control period, s"),
                "target": { "type": ["array", "null"], "items": {"type": "number"},
                            "description": "start-up hover target, world NED, m" },
                "fly": { "type": "object", "description": "the [fly] section" }
            }),
        ),
        obj(
            "wac.FlyPose",
            "A WACL v1 POSE as received (world NED or FRD, body FRD)",
            json!({
                "timestamp": time_prop(),
                "seq": int("POSE seq"),
                "t_sample_us": int("when the estimate was valid, sender's clock, us"),
                "arrival_us": int("arrival, wac fly's clock, us"),
                "frame": int("1 NED, 2 FRD"), "valid": int("valid bits"),
                "reset_counter": int("estimator reset counter"),
                "position": xyz_schema("position, world, m"),
                "altitude": num("-z, m"),
                "q": q,
                "velocity": xyz_schema("velocity, world, m/s"),
                "angular_velocity": xyz_schema("angular velocity, body, rad/s"),
                "position_variance": xyz_schema("m^2"),
                "orientation_variance": xyz_schema("rad^2"),
                "tilt_deg": num("angle between body z and world z, deg")
            }),
        ),
        pose_in_frame_schema(),
        JsonSchema::new(
            "wac.Observation",
            json!({ "title": "wac.Observation", "type": "object",
                    "description": "The policy's 16 inputs, built as in training",
                    "properties": Value::Object(obs_props) }),
        ),
        obj(
            "wac.PolicyOutput",
            "What the policy asked for and what was sent",
            json!({
                "timestamp": time_prop(), "pose_seq": int("seq of the POSE"),
                "volts": array4("policy output, simulator rotor order, V"),
                "raw": array4("normalised commands, PX4 order, before shaping"),
                "shaped": array4("after clamp and slew limit, PX4 order (null: NaN)"),
                "target": xyz_schema("hover target, world NED, m")
            }),
        ),
        obj(
            "wac.Motors",
            "A WACL v1 MOTORS as sent",
            json!({
                "timestamp": time_prop(), "seq": int("MOTORS seq (0: send failed)"),
                "pose_seq": int("seq of the POSE answered (0: none)"),
                "t_sample_us": int("t_sample_us of the POSE answered"),
                "mode": string("IDLE, ENGAGED, FAILSAFE, KILLED"), "mode_code": int("mode byte"),
                "reason": string("reason name"), "reason_code": int("reason byte"),
                "control": array4("PX4 order, [0, 1]; null: NaN (stop)"),
                "answer": { "type": "boolean", "description": "answers a POSE" }
            }),
        ),
        obj(
            "wac.LoopTiming",
            "Time of one control cycle",
            json!({
                "timestamp": time_prop(), "pose_seq": int("seq of the POSE"),
                "loop_us": num("pose arrival to MOTORS sent, us"),
                "policy_us": num("observation and policy, us (0 when not engaged)")
            }),
        ),
        obj(
            "wac.Status",
            "A WACL v1 STATUS as sent",
            json!({
                "timestamp": time_prop(), "to": string("destination"),
                "mode": string("mode"), "reason": string("reason"),
                "rx_pose_ok": int(""), "rx_rejected": int(""), "rx_foreign": int(""),
                "rx_stale": int(""), "last_cmd_seq": int(""), "last_loop_us": num("us"),
                "target": xyz_schema("world NED, m (null: none)")
            }),
        ),
        obj(
            "wac.FlyEvent",
            "A mode transition, a command, a dropped datagram, start or stop",
            json!({
                "timestamp": time_prop(), "at_us": int("wac fly's clock, us"),
                "kind": string("transition, command, dropped, lifecycle"),
                "from": string("mode before (transition)"), "to": string("mode after"),
                "reason": string("reason"), "cause": string("what caused a transition"),
                "cmd": string("command"), "outcome": string("what the command did"),
                "sender": string("sender address"), "detail": string("more"),
                "target": xyz_schema("target after, world NED, m")
            }),
        ),
        obj(
            "wac.LinkCounters",
            "Link counters of wac fly",
            json!({
                "timestamp": time_prop(), "mode": string("mode"), "reason": string("reason"),
                "rx_pose_ok": int(""), "rx_command_ok": int(""), "rx_rejected": int(""),
                "rx_foreign": int(""), "rx_stale": int(""), "last_cmd_seq": int(""),
                "tx_ok": int(""), "tx_err": int(""), "last_loop_us": num("us"),
                "log_dropped": int("records the log queue dropped")
            }),
        ),
    ]
}

/// The topics, in [`schemas`] order.
pub const TOPICS: [&str; 10] = [
    "/fly/info",
    "/fly/pose",
    "/fly/pose_ned",
    "/fly/observation",
    "/fly/policy",
    "/fly/motors",
    "/fly/timing",
    "/fly/status",
    "/fly/events",
    "/fly/link",
];

/// Index of each topic in [`TOPICS`].
mod ch {
    pub const INFO: usize = 0;
    pub const POSE: usize = 1;
    pub const POSE_NED: usize = 2;
    pub const OBS: usize = 3;
    pub const POLICY: usize = 4;
    pub const MOTORS: usize = 5;
    pub const TIMING: usize = 6;
    pub const STATUS: usize = 7;
    pub const EVENTS: usize = 8;
    pub const LINK: usize = 9;
}

/// `[x, y, z]` as a JSON object (non-finite values become null).
pub fn xyz<T: Into<f64> + Copy>(v: [T; 3]) -> Value {
    json!({ "x": v[0].into(), "y": v[1].into(), "z": v[2].into() })
}

fn stamp(clock: &Clock, us: u64) -> (u64, Time) {
    let ns = clock.unix_ns(us);
    (ns, Time::from_nanos(ns))
}

fn dropped_event(d: &Dropped) -> (String, String) {
    match d {
        Dropped::Foreign { from, msg_type } => (
            from.to_string(),
            format!(
                "foreign: {} from a sender that may not send it",
                msg_type.map_or("a datagram", |t| t.name())
            ),
        ),
        Dropped::Rejected { from, error } => (
            from.map_or_else(|| "?".to_string(), |a| a.to_string()),
            format!("rejected: {error}"),
        ),
        Dropped::Stale { from, header } => (
            from.to_string(),
            format!(
                "stale: {} seq {} is not newer",
                header.msg_type.name(),
                header.seq
            ),
        ),
    }
}

fn outcome_name(o: &CommandOutcome) -> String {
    match o {
        CommandOutcome::Applied => "applied".into(),
        CommandOutcome::Refused(r) => format!("refused: {r}"),
        CommandOutcome::Invalid => "invalid".into(),
        CommandOutcome::Ignored => "ignored".into(),
    }
}

fn cmd_name(c: Cmd) -> &'static str {
    c.name()
}

/// The JSON messages of one record: (topic index, log time ns, message).
fn messages(clock: &Clock, r: &Record, log_dropped: u64) -> Vec<(usize, u64, Value)> {
    let mut out = Vec::with_capacity(6);
    match r {
        Record::Cycle(c) => {
            let (ns, ts) = stamp(clock, c.arrival_us);
            let p = &c.pose;
            let tilt = crate::frames::tilt_of_quat(&p.q.map(f64::from)).to_degrees();
            out.push((
                ch::POSE,
                ns,
                json!({
                    "timestamp": ts, "seq": c.pose_seq, "t_sample_us": p.t_sample_us,
                    "arrival_us": c.arrival_us, "frame": p.frame, "valid": p.valid,
                    "reset_counter": p.reset_counter, "position": xyz(p.position),
                    "altitude": -f64::from(p.position[2]),
                    "q": { "w": p.q[0], "x": p.q[1], "y": p.q[2], "z": p.q[3] },
                    "velocity": xyz(p.velocity), "angular_velocity": xyz(p.angular_velocity),
                    "position_variance": xyz(p.position_variance),
                    "orientation_variance": xyz(p.orientation_variance),
                    "tilt_deg": tilt
                }),
            ));
            out.push((
                ch::POSE_NED,
                ns,
                json!({
                    "timestamp": ts, "frame_id": "ned",
                    "pose": { "position": xyz(p.position),
                              "orientation": { "x": p.q[1], "y": p.q[2], "z": p.q[3], "w": p.q[0] } }
                }),
            ));
            if let Some(pr) = &c.policy {
                let mut o = serde_json::Map::new();
                o.insert("timestamp".into(), json!(ts));
                o.insert("pose_seq".into(), json!(c.pose_seq));
                for (name, v) in OBS_NAMES.iter().zip(pr.obs) {
                    o.insert((*name).into(), json!(v));
                }
                out.push((ch::OBS, ns, Value::Object(o)));
                out.push((
                    ch::POLICY,
                    ns,
                    json!({
                        "timestamp": ts, "pose_seq": c.pose_seq, "volts": pr.volts,
                        "raw": pr.raw, "shaped": c.motors.control, "target": xyz(pr.target)
                    }),
                ));
            }
            let (ns_sent, ts_sent) = stamp(clock, c.sent_us);
            out.push((
                ch::MOTORS,
                ns_sent,
                motors_json(ts_sent, c.motors_seq, &c.motors, true),
            ));
            out.push((
                ch::TIMING,
                ns_sent,
                json!({
                    "timestamp": ts_sent, "pose_seq": c.pose_seq,
                    "loop_us": c.sent_us.saturating_sub(c.arrival_us),
                    "policy_us": c.policy.map_or(0, |p| p.policy_us)
                }),
            ));
        }
        Record::Motors { at_us, seq, motors } => {
            let (ns, ts) = stamp(clock, *at_us);
            out.push((ch::MOTORS, ns, motors_json(ts, *seq, motors, false)));
        }
        Record::Status { at_us, to, status } => {
            let (ns, ts) = stamp(clock, *at_us);
            out.push((
                ch::STATUS,
                ns,
                json!({
                    "timestamp": ts, "to": to.to_string(), "mode": status.mode.name(),
                    "reason": status.reason.name(), "rx_pose_ok": status.rx_pose_ok,
                    "rx_rejected": status.rx_rejected, "rx_foreign": status.rx_foreign,
                    "rx_stale": status.rx_stale, "last_cmd_seq": status.last_cmd_seq,
                    "last_loop_us": status.last_loop_us, "target": xyz(status.target)
                }),
            ));
        }
        Record::Transition { tr, cause, target } => {
            let (ns, ts) = stamp(clock, tr.at_us);
            out.push((
                ch::EVENTS,
                ns,
                json!({
                    "timestamp": ts, "at_us": tr.at_us, "kind": "transition",
                    "from": tr.from.name(), "to": tr.to.name(), "reason": tr.reason.name(),
                    "cause": cause.name(), "target": xyz(*target),
                    "detail": format!("{} -> {} ({}, {})", tr.from, tr.to, tr.reason, cause.name())
                }),
            ));
        }
        Record::Command {
            at_us,
            from,
            seq,
            command,
            outcome,
            mode,
            reason,
        } => {
            let (ns, ts) = stamp(clock, *at_us);
            out.push((
                ch::EVENTS,
                ns,
                json!({
                    "timestamp": ts, "at_us": at_us, "kind": "command",
                    "cmd": cmd_name(command.cmd), "outcome": outcome_name(outcome),
                    "sender": from.to_string(), "to": mode.name(), "reason": reason.name(),
                    "target": xyz(command.param),
                    "detail": format!("{} seq {seq} from {from}: {}", command.cmd, outcome_name(outcome))
                }),
            ));
        }
        Record::Dropped { at_us, dropped } => {
            let (ns, ts) = stamp(clock, *at_us);
            let (sender, detail) = dropped_event(dropped);
            out.push((
                ch::EVENTS,
                ns,
                json!({ "timestamp": ts, "at_us": at_us, "kind": "dropped",
                        "sender": sender, "detail": detail }),
            ));
        }
        Record::Link {
            at_us,
            counters,
            mode,
            reason,
            last_loop_us,
        } => {
            let (ns, ts) = stamp(clock, *at_us);
            out.push((
                ch::LINK,
                ns,
                json!({
                    "timestamp": ts, "mode": mode.name(), "reason": reason.name(),
                    "rx_pose_ok": counters.rx_pose_ok(),
                    "rx_command_ok": counters.accepted[crate::fly::protocol::MsgType::Command.index()],
                    "rx_rejected": counters.rx_rejected, "rx_foreign": counters.rx_foreign,
                    "rx_stale": counters.rx_stale, "last_cmd_seq": counters.last_cmd_seq,
                    "tx_ok": counters.tx_ok, "tx_err": counters.tx_err,
                    "last_loop_us": last_loop_us, "log_dropped": log_dropped
                }),
            ));
        }
        Record::Px4 {
            at_us,
            what,
            nav_state,
            arming_state,
        } => {
            let (ns, ts) = stamp(clock, *at_us);
            out.push((
                ch::EVENTS,
                ns,
                json!({ "timestamp": ts, "at_us": at_us, "kind": "px4", "detail": what,
                        "nav_state": nav_state, "arming_state": arming_state,
                        "nav_state_name": crate::fly::px4::msgs::nav_state_name(*nav_state) }),
            ));
        }
        Record::Lifecycle { at_us, what } => {
            let (ns, ts) = stamp(clock, *at_us);
            out.push((
                ch::EVENTS,
                ns,
                json!({ "timestamp": ts, "at_us": at_us, "kind": "lifecycle", "detail": what }),
            ));
        }
    }
    out
}

fn motors_json(ts: Time, seq: u32, m: &Motors, answer: bool) -> Value {
    json!({
        "timestamp": ts, "seq": seq, "pose_seq": m.pose_seq, "t_sample_us": m.t_sample_us,
        "mode": m.mode.name(), "mode_code": m.mode as u8,
        "reason": m.reason.name(), "reason_code": m.reason as u8,
        "control": m.control, "answer": answer
    })
}

/// The control loop's side of the flight log: a bounded queue of [`Record`]s to a relay
/// thread that writes the MCAP file through a [`BackgroundLog`].
#[derive(Debug)]
pub struct FlightLogger {
    tx: Option<SyncSender<Record>>,
    dropped: Arc<AtomicU64>,
    handle: Option<JoinHandle<Result<LogSummary>>>,
}

fn relay(
    rx: Receiver<Record>,
    log: BackgroundLog,
    sender: LogSender,
    channels: Vec<ChannelId>,
    clock: Clock,
    dropped: Arc<AtomicU64>,
) -> Result<LogSummary> {
    while let Ok(r) = rx.recv() {
        let log_dropped = dropped.load(Ordering::Relaxed);
        for (topic, ns, msg) in messages(&clock, &r, log_dropped) {
            if let Some(c) = channels.get(topic) {
                sender.send_json(*c, ns, &msg);
            }
        }
    }
    let mut summary = log.finish()?;
    summary.dropped += dropped.load(Ordering::Relaxed);
    Ok(summary)
}

impl FlightLogger {
    /// Create the log file at `path` (errors here are immediate), write `/fly/info`, and
    /// start the relay and writer threads. Times are taken on `clock`.
    pub fn spawn(path: &Path, clock: Clock, info: &FlyInfo) -> Result<FlightLogger> {
        let log = BackgroundLog::spawn(
            path,
            LogOptions {
                queue: 8 * QUEUE_RECORDS,
                ..LogOptions::default()
            },
        )?;
        let sender = log.sender();
        let mut channels = Vec::with_capacity(TOPICS.len());
        for (topic, schema) in TOPICS.iter().zip(schemas()) {
            channels.push(sender.add_channel(topic, &schema)?);
        }
        let info_json = serde_json::to_value(info)
            .map_err(|e| Error::Other(format!("{}: fly info: {e}", path.display())))?;
        let (ns, ts) = stamp(&clock, clock.now_us());
        let mut info_msg = json!({ "timestamp": ts });
        if let (Some(m), Value::Object(i)) = (info_msg.as_object_mut(), info_json) {
            m.extend(i);
        }
        sender.send_json(channels[ch::INFO], ns, &info_msg);
        let (tx, rx) = sync_channel(QUEUE_RECORDS);
        let dropped = Arc::new(AtomicU64::new(0));
        let d = Arc::clone(&dropped);
        let handle = std::thread::Builder::new()
            .name("wac-fly-log".into())
            .spawn(move || relay(rx, log, sender, channels, clock, d))
            .map_err(|e| Error::io(path, e))?;
        Ok(FlightLogger {
            tx: Some(tx),
            dropped,
            handle: Some(handle),
        })
    }

    /// Queue one record; never blocks and never allocates. A full queue drops it (counted).
    #[inline]
    pub fn log(&self, r: Record) {
        let Some(tx) = &self.tx else {
            return;
        };
        match tx.try_send(r) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Records dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    fn stop(&mut self) -> Result<LogSummary> {
        self.tx = None;
        let Some(h) = self.handle.take() else {
            return Err(Error::Other("the flight log is already finished".into()));
        };
        h.join()
            .map_err(|_| Error::Other("the flight log thread panicked".into()))?
    }

    /// Write what is queued, finish the file and stop the threads.
    pub fn finish(mut self) -> Result<LogSummary> {
        self.stop()
    }
}

impl Drop for FlightLogger {
    fn drop(&mut self) {
        if self.handle.is_some() {
            let _ = self.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_record_becomes_valid_json_and_the_log_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fly.mcap");
        let clock = Clock::new();
        let info = FlyInfo {
            policy: "pid".into(),
            bind: "127.0.0.1:1".into(),
            vehicle: "127.0.0.1:2".into(),
            operators: vec!["127.0.0.1".into()],
            dt: 0.01,
            target: None,
            fly: json!({}),
        };
        let log = FlightLogger::spawn(&path, clock, &info).unwrap();
        let pose = Pose::still(5, [0.0, 0.0, -2.0], 0.0);
        let motors = Motors {
            t_sample_us: 5,
            pose_seq: 1,
            mode: Mode::Engaged,
            reason: Reason::None,
            control: [0.3, 0.3, f32::NAN, 0.3],
        };
        let addr: SocketAddr = "127.0.0.1:9".parse().unwrap();
        log.log(Record::Cycle(CycleRecord {
            arrival_us: 10,
            sent_us: 60,
            pose_seq: 1,
            pose,
            policy: Some(PolicyRecord {
                obs: [0.5; 16],
                volts: [5.0; 4],
                raw: [0.33; 4],
                target: [0.0, 0.0, -2.0],
                policy_us: 20,
            }),
            motors,
            motors_seq: 1,
        }));
        log.log(Record::Motors {
            at_us: 70,
            seq: 2,
            motors,
        });
        log.log(Record::Transition {
            tr: Transition {
                at_us: 80,
                from: Mode::Engaged,
                to: Mode::Failsafe,
                reason: Reason::PoseTimeout,
            },
            cause: Cause::Timer,
            target: [f32::NAN; 3],
        });
        log.log(Record::Command {
            at_us: 90,
            from: addr,
            seq: 3,
            command: Command {
                cmd: Cmd::Engage,
                param: [0.0; 3],
            },
            outcome: CommandOutcome::Refused(Reason::PoseTimeout),
            mode: Mode::Idle,
            reason: Reason::PoseTimeout,
        });
        log.log(Record::Dropped {
            at_us: 95,
            dropped: Dropped::Foreign {
                from: addr,
                msg_type: None,
            },
        });
        log.log(Record::Link {
            at_us: 100,
            counters: Counters::default(),
            mode: Mode::Idle,
            reason: Reason::None,
            last_loop_us: 50.0,
        });
        log.log(Record::Lifecycle {
            at_us: 110,
            what: "stop",
        });
        let s = log.finish().unwrap();
        assert_eq!(s.dropped, 0);
        let got = crate::mcap_log::tests::read_back(&path);
        for (topic, n) in [
            ("/fly/info", 1),
            ("/fly/pose", 1),
            ("/fly/pose_ned", 1),
            ("/fly/observation", 1),
            ("/fly/policy", 1),
            ("/fly/motors", 2),
            ("/fly/timing", 1),
            ("/fly/events", 4),
            ("/fly/link", 1),
        ] {
            assert_eq!(got[topic].2, n, "{topic}");
        }
    }
}
