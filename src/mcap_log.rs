//! MCAP logs that open in Foxglove: JSON messages with JSON Schemas.
//!
//! * [`McapLog`] writes one file on the calling thread. Any number of channels, each a topic
//!   with a JSON Schema, can be added at any time. The file goes through [`crate::fsio::Output`]:
//!   a regular file is written as `NAME.tmp<pid>` and renamed to `NAME` when it is finished, so
//!   a complete log is never confused with a partial one; a FIFO, a device or `-` (standard
//!   output) is streamed to in place.
//!   [`McapLog::finish`] finishes it; dropping an unfinished log (an early return, an error, a
//!   panic unwinding) finishes it too, so every exit path leaves a readable file. Only a killed
//!   process leaves the `.tmp<pid>`, which holds every chunk flushed so far (`mcap recover` reads it).
//!   It flushes (ends the current chunk) at least every `flush_every` while messages arrive.
//! * [`BackgroundLog`] runs an [`McapLog`] on its own thread, fed through a bounded queue by
//!   cloneable [`LogSender`]s, for loops that must not wait on the disk (the 100 Hz flight loop):
//!   sending never blocks; when the queue is full the message is dropped and counted. The thread
//!   flushes at least every `flush_every` even when idle.
//! * The schemas and message types of the Foxglove messages used here
//!   ([`FrameTransform`] on `/tf`, [`PoseInFrame`]) and of a plain vehicle state that plots.
//!
//! Messages are not compressed (the `mcap` crate is built without zstd and lz4): no C code to
//! build, and no core spent compressing next to a control loop.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU16, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde::Serialize;
use serde_json::{Value, json};

use crate::error::{Error, Result};
use crate::fsio::Output;

/// What the `mcap` writer writes into: an [`Output`] (which cannot seek: a FIFO cannot).
type Sink = mcap::write::NoSeek<Output>;

/// Schema name of Foxglove's transform message.
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
/// Schema name of Foxglove's pose message.
pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
/// Schema name of the plain vehicle state.
pub const VEHICLE_STATE: &str = "wac.VehicleState";

/// A JSON Schema and its name (the MCAP schema record).
#[derive(Clone, Debug, PartialEq)]
pub struct JsonSchema {
    /// Schema name, e.g. `foxglove.FrameTransform`.
    pub name: String,
    /// The JSON Schema document.
    pub schema: Value,
}

impl JsonSchema {
    /// A schema from its name and document.
    pub fn new(name: impl Into<String>, schema: Value) -> Self {
        JsonSchema {
            name: name.into(),
            schema,
        }
    }
}

fn time_schema(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "time",
        "description": description,
        "properties": {
            "sec": { "type": "integer", "minimum": 0 },
            "nsec": { "type": "integer", "minimum": 0, "maximum": 999_999_999 }
        }
    })
}

fn vector3_schema(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "foxglove.Vector3",
        "description": description,
        "properties": {
            "x": { "type": "number" },
            "y": { "type": "number" },
            "z": { "type": "number" }
        }
    })
}

fn quaternion_schema(description: &str) -> Value {
    json!({
        "type": "object",
        "title": "foxglove.Quaternion",
        "description": description,
        "properties": {
            "x": { "type": "number" },
            "y": { "type": "number" },
            "z": { "type": "number" },
            "w": { "type": "number" }
        }
    })
}

/// The JSON Schema of `foxglove.FrameTransform`.
pub fn frame_transform_schema() -> JsonSchema {
    JsonSchema::new(
        FRAME_TRANSFORM,
        json!({
            "title": FRAME_TRANSFORM,
            "description": "A transform between two reference frames in 3D space",
            "type": "object",
            "properties": {
                "timestamp": time_schema("Timestamp of the transform"),
                "parent_frame_id": { "type": "string", "description": "Name of the parent frame" },
                "child_frame_id": { "type": "string", "description": "Name of the child frame" },
                "translation": vector3_schema("Translation of the child frame in the parent frame"),
                "rotation": quaternion_schema("Rotation of the child frame in the parent frame")
            }
        }),
    )
}

/// The JSON Schema of `foxglove.PoseInFrame`.
pub fn pose_in_frame_schema() -> JsonSchema {
    JsonSchema::new(
        POSE_IN_FRAME,
        json!({
            "title": POSE_IN_FRAME,
            "description": "A timestamped pose for an object in a reference frame",
            "type": "object",
            "properties": {
                "timestamp": time_schema("Timestamp of the pose"),
                "frame_id": { "type": "string", "description": "Frame of reference for the pose" },
                "pose": {
                    "type": "object",
                    "title": "foxglove.Pose",
                    "description": "Pose in the frame",
                    "properties": {
                        "position": vector3_schema("Position, m"),
                        "orientation": quaternion_schema("Orientation")
                    }
                }
            }
        }),
    )
}

/// The JSON Schema of [`VehicleState`].
pub fn vehicle_state_schema() -> JsonSchema {
    let num = |d: &str| json!({ "type": "number", "description": d });
    let xyz = |d: &str| {
        json!({
            "type": "object",
            "description": d,
            "properties": { "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"} }
        })
    };
    JsonSchema::new(
        VEHICLE_STATE,
        json!({
            "title": VEHICLE_STATE,
            "description": "The quadrotor's state at one control step (world frame z up, body FLU)",
            "type": "object",
            "properties": {
                "timestamp": time_schema("Time of the sample"),
                "episode": { "type": "integer", "description": "Evaluation episode" },
                "step": { "type": "integer", "description": "Control step in the episode" },
                "position": xyz("Position relative to the start point, world, m"),
                "height": num("Height above the floor, m"),
                "height_error": num("Height minus the target height, m"),
                "velocity": xyz("Velocity, world, m/s"),
                "rates": xyz("Body rates, rad/s"),
                "attitude": {
                    "type": "object",
                    "description": "Euler angles (ZYX), deg",
                    "properties": {
                        "roll": {"type": "number"}, "pitch": {"type": "number"}, "yaw": {"type": "number"}
                    }
                },
                "volts": {
                    "type": "array", "items": { "type": "number" }, "minItems": 4, "maxItems": 4,
                    "description": "Motor voltages, V"
                },
                "force": xyz("External force (disturbance), world, N"),
                "power": num("Electrical power, W"),
                "reward": num("Step reward"),
                "terminated": { "type": "boolean", "description": "The episode crashed here" }
            }
        }),
    )
}

/// A Foxglove time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: u32,
    /// Nanoseconds, below 10^9.
    pub nsec: u32,
}

impl Time {
    /// From nanoseconds.
    pub fn from_nanos(ns: u64) -> Time {
        Time {
            sec: u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX),
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// A 3-vector.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<[f64; 3]> for Vector3 {
    fn from([x, y, z]: [f64; 3]) -> Self {
        Vector3 { x, y, z }
    }
}

/// A unit quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// The rotation R = Rz(yaw) Ry(pitch) Rx(roll) (angles in rad), as the simulator's
    /// observation extracts them.
    pub fn from_euler(roll: f64, pitch: f64, yaw: f64) -> Quaternion {
        let (sr, cr) = (0.5 * roll).sin_cos();
        let (sp, cp) = (0.5 * pitch).sin_cos();
        let (sy, cy) = (0.5 * yaw).sin_cos();
        Quaternion {
            w: cr * cp * cy + sr * sp * sy,
            x: sr * cp * cy - cr * sp * sy,
            y: cr * sp * cy + sr * cp * sy,
            z: cr * cp * sy - sr * sp * cy,
        }
    }
}

/// `foxglove.FrameTransform`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameTransform {
    /// Time.
    pub timestamp: Time,
    /// Parent frame.
    pub parent_frame_id: String,
    /// Child frame.
    pub child_frame_id: String,
    /// Child origin in the parent frame, m.
    pub translation: Vector3,
    /// Child orientation in the parent frame.
    pub rotation: Quaternion,
}

/// `foxglove.Pose`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pose {
    /// Position, m.
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `foxglove.PoseInFrame`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseInFrame {
    /// Time.
    pub timestamp: Time,
    /// Frame of the pose.
    pub frame_id: String,
    /// The pose.
    pub pose: Pose,
}

/// Euler angles, deg.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Attitude {
    /// Roll (about body x), deg.
    pub roll: f64,
    /// Pitch (about body y), deg.
    pub pitch: f64,
    /// Yaw (about world z), deg.
    pub yaw: f64,
}

/// The plain vehicle state ([`vehicle_state_schema`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct VehicleState {
    /// Time.
    pub timestamp: Time,
    /// Evaluation episode.
    pub episode: usize,
    /// Control step.
    pub step: usize,
    /// Position relative to the start point, world, m.
    pub position: Vector3,
    /// Height above the floor, m.
    pub height: f64,
    /// Height minus the target, m.
    pub height_error: f64,
    /// Velocity, world, m/s.
    pub velocity: Vector3,
    /// Body rates, rad/s.
    pub rates: Vector3,
    /// Euler angles, deg.
    pub attitude: Attitude,
    /// Motor voltages, V.
    pub volts: [f64; 4],
    /// External force, world, N.
    pub force: Vector3,
    /// Electrical power, W.
    pub power: f64,
    /// Step reward.
    pub reward: f64,
    /// The episode crashed here.
    pub terminated: bool,
}

/// A channel of a log, as returned when it is added.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ChannelId(u16);

/// What a finished log holds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LogSummary {
    /// The finished file.
    pub path: PathBuf,
    /// Messages written.
    pub messages: u64,
    /// Messages written per topic.
    pub per_topic: BTreeMap<String, u64>,
    /// Messages dropped because the queue was full or the writer had failed.
    pub dropped: u64,
}

fn mcap_error(path: &Path, e: mcap::McapError) -> Error {
    match e {
        mcap::McapError::Io(io) => Error::io(path, io),
        other => Error::Other(format!("{}: MCAP: {other}", path.display())),
    }
}

/// An MCAP file being written on the calling thread.
pub struct McapLog {
    writer: Option<mcap::Writer<Sink>>,
    path: PathBuf,
    schemas: HashMap<String, u16>,
    /// Per channel: MCAP id, topic, next sequence number, messages written.
    channels: Vec<(u16, String, u32, u64)>,
    flush_every: Duration,
    last_flush: Instant,
}

impl std::fmt::Debug for McapLog {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapLog")
            .field("path", &self.path)
            .field("channels", &self.channels.len())
            .field("open", &self.writer.is_some())
            .finish()
    }
}

impl McapLog {
    /// Start a log that becomes `path` when finished; flush at least every second.
    pub fn create(path: &Path) -> Result<McapLog> {
        McapLog::with_flush_interval(path, Duration::from_secs(1))
    }

    /// Start a log that flushes at least every `flush_every` while messages arrive.
    pub fn with_flush_interval(path: &Path, flush_every: Duration) -> Result<McapLog> {
        if path.file_name().is_none() {
            return Err(Error::Input(format!(
                "{}: not a file name for a log",
                path.display()
            )));
        }
        let out = Output::create_arg(path)?;
        let writer = mcap::WriteOptions::new()
            .profile("")
            .library(concat!("wac ", env!("CARGO_PKG_VERSION")))
            .disable_seeking(true)
            .create(mcap::write::NoSeek::new(out))
            .map_err(|e| mcap_error(path, e))?;
        Ok(McapLog {
            writer: Some(writer),
            path: path.to_path_buf(),
            schemas: HashMap::new(),
            channels: Vec::new(),
            flush_every,
            last_flush: Instant::now(),
        })
    }

    /// The path the finished log will have.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<Sink>> {
        match self.writer.as_mut() {
            Some(w) => Ok(w),
            None => Err(Error::Other(format!(
                "{}: the log is already finished",
                self.path.display()
            ))),
        }
    }

    /// Add a channel: `topic` with JSON messages following `schema`. A schema shared by
    /// several channels is stored once.
    pub fn add_channel(&mut self, topic: &str, schema: &JsonSchema) -> Result<ChannelId> {
        let path = self.path.clone();
        let schema_id = match self.schemas.get(&schema.name) {
            Some(id) => *id,
            None => {
                let data = serde_json::to_vec(&schema.schema)
                    .map_err(|e| Error::Other(format!("schema {}: {e}", schema.name)))?;
                let id = self
                    .writer()?
                    .add_schema(&schema.name, "jsonschema", &data)
                    .map_err(|e| mcap_error(&path, e))?;
                self.schemas.insert(schema.name.clone(), id);
                id
            }
        };
        let id = self
            .writer()?
            .add_channel(schema_id, topic, "json", &BTreeMap::new())
            .map_err(|e| mcap_error(&path, e))?;
        let index = u16::try_from(self.channels.len())
            .map_err(|_| Error::Other(format!("{}: too many channels", self.path.display())))?;
        self.channels.push((id, topic.to_string(), 0, 0));
        Ok(ChannelId(index))
    }

    /// Write one JSON-encoded message at `log_time_ns` (ns; also its publish time).
    pub fn write(&mut self, channel: ChannelId, log_time_ns: u64, json: &[u8]) -> Result<()> {
        let path = self.path.clone();
        let Some(&(id, _, seq, _)) = self.channels.get(usize::from(channel.0)) else {
            return Err(Error::Other(format!(
                "{}: unknown channel {}",
                self.path.display(),
                channel.0
            )));
        };
        let header = mcap::records::MessageHeader {
            channel_id: id,
            sequence: seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer()?
            .write_to_known_channel(&header, json)
            .map_err(|e| mcap_error(&path, e))?;
        let ch = &mut self.channels[usize::from(channel.0)];
        ch.2 = ch.2.wrapping_add(1);
        ch.3 += 1;
        self.flush_if_due()
    }

    /// Serialise `msg` as JSON and write it.
    pub fn write_json<T: Serialize>(
        &mut self,
        channel: ChannelId,
        log_time_ns: u64,
        msg: &T,
    ) -> Result<()> {
        let data = serde_json::to_vec(msg)
            .map_err(|e| Error::Other(format!("{}: {e}", self.path.display())))?;
        self.write(channel, log_time_ns, &data)
    }

    /// End the current chunk and push everything to the file.
    pub fn flush(&mut self) -> Result<()> {
        let path = self.path.clone();
        self.writer()?.flush().map_err(|e| mcap_error(&path, e))?;
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Flush if the last flush is `flush_every` old.
    pub fn flush_if_due(&mut self) -> Result<()> {
        if self.last_flush.elapsed() >= self.flush_every {
            self.flush()?;
        }
        Ok(())
    }

    fn summary(&self) -> LogSummary {
        let mut per_topic = BTreeMap::new();
        for (_, topic, _, n) in &self.channels {
            *per_topic.entry(topic.clone()).or_insert(0) += n;
        }
        LogSummary {
            path: self.path.clone(),
            messages: self.channels.iter().map(|c| c.3).sum(),
            per_topic,
            dropped: 0,
        }
    }

    fn finish_inner(&mut self) -> Result<LogSummary> {
        let Some(mut w) = self.writer.take() else {
            return Ok(self.summary());
        };
        w.finish().map_err(|e| mcap_error(&self.path, e))?;
        w.into_inner().into_inner().commit()?;
        Ok(self.summary())
    }

    /// Write the summary section and the footer, and move the file to its name.
    pub fn finish(mut self) -> Result<LogSummary> {
        self.finish_inner()
    }
}

impl Drop for McapLog {
    fn drop(&mut self) {
        if self.writer.is_some() {
            // An exit path that did not call finish(): finish anyway, so the file is readable.
            let _ = self.finish_inner();
        }
    }
}

/// Settings of a [`BackgroundLog`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogOptions {
    /// Messages the queue holds before new ones are dropped.
    pub queue: usize,
    /// Longest time between flushes.
    pub flush_every: Duration,
}

impl Default for LogOptions {
    fn default() -> Self {
        LogOptions {
            queue: 4096,
            flush_every: Duration::from_secs(1),
        }
    }
}

enum Command {
    Channel {
        id: u16,
        topic: String,
        schema: JsonSchema,
    },
    Message {
        id: u16,
        time: u64,
        data: Vec<u8>,
    },
    Flush,
    Finish,
}

#[derive(Debug, Default)]
struct Shared {
    next_channel: AtomicU16,
    dropped: AtomicU64,
}

/// Sends messages to a [`BackgroundLog`]; cheap to clone, one per producing thread.
#[derive(Clone, Debug)]
pub struct LogSender {
    tx: SyncSender<Command>,
    shared: Arc<Shared>,
}

impl LogSender {
    /// Add a channel. Waits for room in the queue (channels are added at start-up), so the
    /// channel exists before any message sent on it afterwards.
    pub fn add_channel(&self, topic: &str, schema: &JsonSchema) -> Result<ChannelId> {
        let id = self.shared.next_channel.fetch_add(1, Ordering::Relaxed);
        if id == u16::MAX {
            return Err(Error::Other("too many log channels".into()));
        }
        self.tx
            .send(Command::Channel {
                id,
                topic: topic.to_string(),
                schema: schema.clone(),
            })
            .map_err(|_| Error::Other("the log writer has stopped".into()))?;
        Ok(ChannelId(id))
    }

    /// Queue one JSON-encoded message; never blocks. Returns false (and counts the message as
    /// dropped) if the queue is full or the writer has stopped.
    pub fn send(&self, channel: ChannelId, log_time_ns: u64, data: Vec<u8>) -> bool {
        let cmd = Command::Message {
            id: channel.0,
            time: log_time_ns,
            data,
        };
        match self.tx.try_send(cmd) {
            Ok(()) => true,
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Serialise `msg` as JSON and queue it (see [`LogSender::send`]).
    pub fn send_json<T: Serialize>(&self, channel: ChannelId, log_time_ns: u64, msg: &T) -> bool {
        match serde_json::to_vec(msg) {
            Ok(data) => self.send(channel, log_time_ns, data),
            Err(_) => {
                self.shared.dropped.fetch_add(1, Ordering::Relaxed);
                false
            }
        }
    }

    /// Ask the writer to flush now; never blocks.
    pub fn flush(&self) {
        let _ = self.tx.try_send(Command::Flush);
    }

    /// Messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }
}

/// An [`McapLog`] on its own thread. [`BackgroundLog::finish`] (or dropping it) stops the
/// thread after the queued messages are written, and finishes the file.
#[derive(Debug)]
pub struct BackgroundLog {
    sender: LogSender,
    handle: Option<JoinHandle<Result<LogSummary>>>,
}

fn writer_loop(
    mut log: McapLog,
    rx: Receiver<Command>,
    flush_every: Duration,
) -> Result<LogSummary> {
    let mut map: HashMap<u16, ChannelId> = HashMap::new();
    let mut failure: Option<Error> = None;
    let mut lost = 0u64;
    loop {
        let wait = flush_every.saturating_sub(log.last_flush.elapsed());
        let cmd = match rx.recv_timeout(wait) {
            Ok(c) => Some(c),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let result = match cmd {
            None => Ok(()),
            Some(Command::Finish) => break,
            Some(Command::Flush) => log.flush(),
            Some(Command::Channel { id, topic, schema }) => {
                log.add_channel(&topic, &schema).map(|c| {
                    map.insert(id, c);
                })
            }
            Some(Command::Message { id, time, data }) => match map.get(&id) {
                _ if failure.is_some() => {
                    lost += 1;
                    Ok(())
                }
                Some(c) => log.write(*c, time, &data),
                None => Err(Error::Other(format!("message on unknown log channel {id}"))),
            },
        };
        if let Err(e) = result
            && failure.is_none()
        {
            failure = Some(e);
        }
        if failure.is_none()
            && let Err(e) = log.flush_if_due()
        {
            failure = Some(e);
        }
    }
    let summary = log.finish();
    match failure {
        Some(e) => Err(e),
        None => summary.map(|mut s| {
            s.dropped = lost;
            s
        }),
    }
}

impl BackgroundLog {
    /// Create the log file (errors here are immediate) and start its writer thread.
    pub fn spawn(path: &Path, opts: LogOptions) -> Result<BackgroundLog> {
        let log = McapLog::with_flush_interval(path, opts.flush_every)?;
        let (tx, rx) = sync_channel(opts.queue.max(1));
        let every = opts.flush_every;
        let handle = std::thread::Builder::new()
            .name("wac-mcap".into())
            .spawn(move || writer_loop(log, rx, every))
            .map_err(|e| Error::io(path, e))?;
        Ok(BackgroundLog {
            sender: LogSender {
                tx,
                shared: Arc::new(Shared::default()),
            },
            handle: Some(handle),
        })
    }

    /// A sender for this log.
    pub fn sender(&self) -> LogSender {
        self.sender.clone()
    }

    fn stop(&mut self) -> Result<LogSummary> {
        let Some(handle) = self.handle.take() else {
            return Err(Error::Other("the log is already finished".into()));
        };
        // Blocking: wait for room so the writer sees the request after the queued messages.
        let _ = self.sender.tx.send(Command::Finish);
        let mut summary = handle
            .join()
            .map_err(|_| Error::Other("the log writer thread panicked".into()))??;
        summary.dropped += self.sender.dropped();
        Ok(summary)
    }

    /// Write what is queued, finish the file and stop the thread.
    pub fn finish(mut self) -> Result<LogSummary> {
        self.stop()
    }
}

impl Drop for BackgroundLog {
    fn drop(&mut self) {
        if self.handle.is_some() {
            let _ = self.stop();
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Read a finished file back with the mcap crate: topic -> (schema name, encoding,
    /// message count), and every message parsed as JSON.
    pub(crate) fn read_back(path: &Path) -> BTreeMap<String, (String, String, u64)> {
        let bytes = std::fs::read(path).unwrap();
        let summary = mcap::read::Summary::read(&bytes)
            .unwrap()
            .expect("a summary");
        let stats = summary.stats.as_ref().expect("statistics");
        let mut out = BTreeMap::new();
        for (id, ch) in &summary.channels {
            let schema = ch.schema.as_ref().expect("a schema");
            assert_eq!(schema.encoding, "jsonschema");
            assert_eq!(ch.message_encoding, "json");
            let _: Value = serde_json::from_slice(&schema.data).expect("schema is JSON");
            let n = stats.channel_message_counts.get(id).copied().unwrap_or(0);
            out.insert(
                ch.topic.clone(),
                (schema.name.clone(), schema.encoding.clone(), n),
            );
        }
        let mut streamed = 0u64;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            let _: Value = serde_json::from_slice(&m.data).expect("message is JSON");
            streamed += 1;
        }
        assert_eq!(streamed, stats.message_count);
        out
    }

    fn transform(t: u64) -> FrameTransform {
        FrameTransform {
            timestamp: Time::from_nanos(t),
            parent_frame_id: "world".into(),
            child_frame_id: "pid".into(),
            translation: [1.0, 2.0, 3.0].into(),
            rotation: Quaternion::from_euler(0.1, 0.2, 0.3),
        }
    }

    #[test]
    fn quaternion_matches_the_zyx_rotation() {
        let q = Quaternion::from_euler(0.1, -0.2, 0.3);
        assert!(((q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z) - 1.0).abs() < 1e-12);
        // Rotate body x with the quaternion and compare with the first column of Rz Ry Rx.
        let r = nalgebra::Rotation3::from_euler_angles(0.1, -0.2, 0.3);
        let uq = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w, q.x, q.y, q.z,
        ));
        let diff = (uq.to_rotation_matrix().matrix() - r.matrix()).abs().max();
        assert!(diff < 1e-12, "{diff}");
        assert_eq!(
            Time::from_nanos(2_500_000_001),
            Time {
                sec: 2,
                nsec: 500_000_001
            }
        );
    }

    #[test]
    fn log_reads_back_and_drop_finishes_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.mcap");
        let mut log = McapLog::create(&path).unwrap();
        let tf = log.add_channel("/tf", &frame_transform_schema()).unwrap();
        let tf2 = log.add_channel("/tf2", &frame_transform_schema()).unwrap();
        let pose = log.add_channel("/pose", &pose_in_frame_schema()).unwrap();
        for k in 0..25u64 {
            log.write_json(tf, k * 10_000_000, &transform(k)).unwrap();
            if k % 5 == 0 {
                log.write_json(tf2, k * 10_000_000, &transform(k)).unwrap();
            }
        }
        let p = PoseInFrame {
            timestamp: Time::from_nanos(0),
            frame_id: "world".into(),
            pose: Pose {
                position: [0.0; 3].into(),
                orientation: Quaternion::from_euler(0.0, 0.0, 0.0),
            },
        };
        log.write_json(pose, 0, &p).unwrap();
        assert!(!path.exists(), "written under a temporary name");
        let s = log.finish().unwrap();
        assert_eq!(s.messages, 31);
        let got = read_back(&path);
        assert_eq!(
            got["/tf"],
            (FRAME_TRANSFORM.into(), "jsonschema".into(), 25)
        );
        assert_eq!(
            got["/tf2"],
            (FRAME_TRANSFORM.into(), "jsonschema".into(), 5)
        );
        assert_eq!(got["/pose"], (POSE_IN_FRAME.into(), "jsonschema".into(), 1));

        // An exit path without finish(): an error return drops the log mid-way.
        let path2 = dir.path().join("b.mcap");
        let early = || -> Result<()> {
            let mut log = McapLog::create(&path2)?;
            let ch = log.add_channel("/state", &vehicle_state_schema())?;
            log.write(ch, 5, br#"{"height": 5.0}"#)?;
            Err(Error::Other("something failed".into()))
        };
        assert!(early().is_err());
        let got = read_back(&path2);
        assert_eq!(
            got["/state"],
            (VEHICLE_STATE.into(), "jsonschema".into(), 1)
        );
        let mut left: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        assert_eq!(left, ["a.mcap", "b.mcap"], "no temporary left behind");
    }

    #[test]
    fn background_log_from_two_threads_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bg.mcap");
        let log = BackgroundLog::spawn(
            &path,
            LogOptions {
                queue: 100_000,
                flush_every: Duration::from_millis(5),
            },
        )
        .unwrap();
        let tx = log.sender();
        let tf = tx.add_channel("/tf", &frame_transform_schema()).unwrap();
        let tx2 = log.sender();
        let worker = std::thread::spawn(move || {
            let st = tx2.add_channel("/state", &vehicle_state_schema()).unwrap();
            for k in 0..300u64 {
                assert!(tx2.send(st, k, format!(r#"{{"step": {k}}}"#).into_bytes()));
            }
        });
        for k in 0..200u64 {
            assert!(tx.send_json(tf, k, &transform(k)));
        }
        std::thread::sleep(Duration::from_millis(20)); // idle: the timer flushes
        tx.flush();
        worker.join().unwrap();
        let s = log.finish().unwrap();
        assert_eq!((s.messages, s.dropped), (500, 0));
        let got = read_back(&path);
        assert_eq!(got["/tf"].2, 200);
        assert_eq!(got["/state"].2, 300);
        // After the writer stopped, sends are refused and counted, never blocking.
        assert!(!tx.send(tf, 0, b"{}".to_vec()));
        assert_eq!(tx.dropped(), 1);
    }

    #[test]
    fn full_queue_drops_instead_of_blocking_and_drop_finishes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("q.mcap");
        let sent;
        {
            let log = BackgroundLog::spawn(
                &path,
                LogOptions {
                    queue: 1,
                    flush_every: Duration::from_secs(1),
                },
            )
            .unwrap();
            let tx = log.sender();
            let ch = tx.add_channel("/state", &vehicle_state_schema()).unwrap();
            let start = Instant::now();
            sent = (0..20_000u64)
                .filter(|k| tx.send(ch, *k, b"{}".to_vec()))
                .count() as u64;
            assert!(start.elapsed() < Duration::from_secs(5));
            assert_eq!(sent + tx.dropped(), 20_000);
            // Dropped without finish(): the guard finishes the file.
        }
        // Every message the queue accepted is in the file.
        let got = read_back(&path);
        assert_eq!(got["/state"].2, sent);
    }
}
