//! The PX4 link of `wac fly`: a DDS participant on a thread of its own, and the control
//! thread's allocation-free end of it.
//!
//! `rustdds` allocates when it hands out a sample and when it writes one, so the flight loop
//! does not call it. An I/O thread owns the participant, the readers of
//! `/fmu/out/{vehicle_odometry, vehicle_status_v1, vehicle_command_ack}` and the writers of
//! `/fmu/in/{offboard_control_mode, actuator_motors, vehicle_command}`. It waits on the readers
//! and on a waker with `mio`, decodes every sample ([`crate::fly::px4::msgs`]), stamps its
//! arrival on the flight loop's clock, and passes it to the control thread through a bounded
//! channel (allocated once) with a one-byte wake-up on a socket pair that the flight loop
//! polls beside its operator socket. The control thread's messages go back the same way.
//! Nothing the control thread does here allocates; `tests/fly_alloc.rs` counts it.
//!
//! The I/O thread also measures what the link is for: odometry arrival (the sample taken
//! from the reader) to the ActuatorMotors that answers it published (`write` returned),
//! matched by `timestamp_sample`. And every second it looks at the discovered endpoints and
//! reports, once each on stderr and in [`Px4Link::problems`], peers that would fail to match
//! in silence ([`crate::fly::px4::dds::Participant::problems`]), and the first match or the
//! absence of a PX4 odometry writer.
//!
//! [`pose_of`] turns a VehicleOdometry into the flight loop's pose: NaN is invalid, a body
//! velocity is rotated into the pose frame, `timestamp_sample` is the sample time and
//! `reset_counter` the estimator's reset counter.

use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::net::UnixDatagram;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

use rustdds::mio1::{Events, Interest, Poll, Token, Waker};

use crate::error::{Error, Result};
use crate::fly::clock::{Clock, LatencyHistogram, LatencySummary};
use crate::fly::protocol::{
    Pose, VALID_ANGULAR_VELOCITY, VALID_ATTITUDE, VALID_POSITION, VALID_VELOCITY,
};
use crate::fly::px4::dds::{DdsOptions, Participant, Reader, reader_qos, writer_qos};
use crate::fly::px4::handshake::{Handshake, MotorsOut, Timing};
use crate::fly::px4::msgs::{
    ActuatorMotors, CdrError, FRAME_FRD, FRAME_NED, OffboardControlMode, Px4Msg,
    VELOCITY_FRAME_BODY_FRD, VehicleCommand, VehicleCommandAck, VehicleOdometry, VehicleStatus,
};
use crate::frames::quat_to_matrix;
use crate::sim::V3;

/// Capacity of each channel between the threads (a second of odometry would be 100).
pub const QUEUE: usize = 256;

/// The flight loop's pose of a VehicleOdometry.
///
/// * `frame` is `pose_frame` (1 NED, 2 FRD; anything else makes the pose invalid);
/// * a valid bit is set when its values are all finite (PX4 marks an invalid estimate with
///   NaN): position, q, angular velocity, and velocity when `velocity_frame` is the pose
///   frame or body FRD (then rotated into the pose frame by q);
/// * `t_sample_us` is `timestamp_sample` (UNIX-epoch us on the DDS side), or `timestamp` if
///   that is 0; `reset_counter` is EKF2's.
pub fn pose_of(o: &VehicleOdometry) -> Pose {
    let finite = |a: &[f32]| a.iter().all(|x| x.is_finite());
    let mut valid = 0;
    if finite(&o.position) {
        valid |= VALID_POSITION;
    }
    if finite(&o.q) {
        valid |= VALID_ATTITUDE;
    }
    if finite(&o.angular_velocity) {
        valid |= VALID_ANGULAR_VELOCITY;
    }
    let mut velocity = o.velocity;
    let usable = if o.velocity_frame == VELOCITY_FRAME_BODY_FRD {
        if finite(&o.q) {
            let q = o.q.map(f64::from);
            let v = V3::new(
                f64::from(o.velocity[0]),
                f64::from(o.velocity[1]),
                f64::from(o.velocity[2]),
            );
            let w = quat_to_matrix(&q) * v;
            velocity = [w.x as f32, w.y as f32, w.z as f32];
            true
        } else {
            false
        }
    } else {
        matches!(o.velocity_frame, FRAME_NED | FRAME_FRD) && o.velocity_frame == o.pose_frame
    };
    if usable && finite(&velocity) {
        valid |= VALID_VELOCITY;
    }
    Pose {
        t_sample_us: if o.timestamp_sample != 0 {
            o.timestamp_sample
        } else {
            o.timestamp
        },
        frame: o.pose_frame,
        valid,
        reset_counter: o.reset_counter,
        position: o.position,
        q: o.q,
        velocity,
        angular_velocity: o.angular_velocity,
        position_variance: o.position_variance,
        orientation_variance: o.orientation_variance,
    }
}

/// A sample from PX4, as the I/O thread passes it on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Inbound {
    /// A VehicleOdometry and its arrival (flight loop clock, us).
    Odometry(VehicleOdometry, u64),
    /// A VehicleStatus and its arrival.
    Status(VehicleStatus, u64),
    /// A VehicleCommandAck and its arrival.
    Ack(VehicleCommandAck, u64),
    /// A sample that could not be read, on this topic.
    Rejected(&'static str, CdrError),
}

#[derive(Clone, Copy, Debug)]
enum Outbound {
    Motors(ActuatorMotors),
    Proof(OffboardControlMode),
    Command(VehicleCommand),
}

/// The link's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Px4Counters {
    /// VehicleOdometry samples read.
    pub rx_odometry: u32,
    /// VehicleStatus samples read.
    pub rx_status: u32,
    /// VehicleCommandAck samples read.
    pub rx_ack: u32,
    /// Samples refused (encoding, length).
    pub rx_rejected: u32,
    /// Samples lost because the control thread's queue was full.
    pub rx_overflow: u32,
    /// ActuatorMotors handed to the I/O thread.
    pub tx_motors: u32,
    /// OffboardControlMode handed to the I/O thread.
    pub tx_proof: u32,
    /// VehicleCommand handed to the I/O thread.
    pub tx_command: u32,
    /// Messages lost because the I/O thread's queue was full.
    pub tx_overflow: u32,
}

/// What the I/O thread measured and saw.
#[derive(Clone, Debug, Default)]
pub struct IoSummary {
    /// Odometry arrival (taken from the reader) to its ActuatorMotors published, us.
    pub odometry_to_motors: LatencySummary,
    /// Write errors.
    pub write_errors: u32,
    /// Every problem reported, in order.
    pub problems: Vec<String>,
}

/// The control thread's end of the PX4 link.
pub struct Px4Link {
    hs: Handshake,
    rx: Receiver<Inbound>,
    tx: SyncSender<Outbound>,
    waker: Arc<Waker>,
    wake_rx: UnixDatagram,
    stop: Arc<AtomicBool>,
    problems: Arc<AtomicU32>,
    thread: Option<JoinHandle<IoSummary>>,
    clock: Clock,
    seq: u32,
    counters: Px4Counters,
    drain: [u8; 64],
}

impl std::fmt::Debug for Px4Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Px4Link")
            .field("phase", &self.hs.phase())
            .field("counters", &self.counters)
            .finish()
    }
}

fn link_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::Link(format!("PX4 link: {what}: {e}"))
}

impl Px4Link {
    /// Join the DDS domain of `opts` on a new I/O thread and wait until its endpoints exist.
    /// Stamps use `clock` (UNIX-epoch us on the wire via [`Clock::unix_ns`]).
    pub fn start(opts: &DdsOptions, timing: Timing, clock: Clock) -> Result<Px4Link> {
        let (in_tx, rx) = sync_channel::<Inbound>(QUEUE);
        let (tx, out_rx) = sync_channel::<Outbound>(QUEUE);
        let (wake_tx, wake_rx) =
            UnixDatagram::pair().map_err(|e| link_err("cannot make a wake-up pair", e))?;
        for s in [&wake_tx, &wake_rx] {
            s.set_nonblocking(true)
                .map_err(|e| link_err("cannot make the wake-up non-blocking", e))?;
        }
        let (ready_tx, ready_rx) = sync_channel::<std::result::Result<Arc<Waker>, String>>(1);
        let stop = Arc::new(AtomicBool::new(false));
        let problems = Arc::new(AtomicU32::new(0));
        let opts = opts.clone();
        let (stop2, problems2) = (stop.clone(), problems.clone());
        let thread = std::thread::Builder::new()
            .name("px4-dds".into())
            .spawn(move || {
                io_thread(
                    &opts, clock, in_tx, out_rx, wake_tx, ready_tx, &stop2, &problems2,
                )
            })
            .map_err(|e| link_err("cannot start the DDS thread", e))?;
        let waker = match ready_rx.recv_timeout(Duration::from_secs(20)) {
            Ok(Ok(w)) => w,
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(Error::Link(e));
            }
            Err(_) => return Err(Error::Link("PX4 link: the DDS thread did not start".into())),
        };
        Ok(Px4Link {
            hs: Handshake::new(timing),
            rx,
            tx,
            waker,
            wake_rx,
            stop,
            problems,
            thread: Some(thread),
            clock,
            seq: 0,
            counters: Px4Counters::default(),
            drain: [0; 64],
        })
    }

    /// The descriptor to poll: readable when samples wait in [`Px4Link::recv`].
    pub fn wake_fd(&self) -> RawFd {
        self.wake_rx.as_raw_fd()
    }

    /// The handshake.
    pub fn handshake(&self) -> &Handshake {
        &self.hs
    }

    /// The handshake, to drive it.
    pub fn handshake_mut(&mut self) -> &mut Handshake {
        &mut self.hs
    }

    /// The counters.
    pub fn counters(&self) -> &Px4Counters {
        &self.counters
    }

    /// Problems reported so far by the I/O thread.
    pub fn problems(&self) -> u32 {
        self.problems.load(Ordering::Relaxed)
    }

    /// The next sample from PX4, if one waits. A status or an ack also goes to the handshake;
    /// an odometry comes back as a pose numbered from 1 (the flight loop's seq). Allocates
    /// nothing.
    pub fn recv(&mut self) -> Option<(Inbound, Option<(u32, Pose)>)> {
        let got = match self.rx.try_recv() {
            Ok(m) => m,
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => {
                // Clear the wake-ups that brought us here, then look again: a sample queued
                // after the first look may have had its wake-up cleared just now (one queued
                // after this second look leaves its wake-up pending for the next poll).
                while self.wake_rx.recv(&mut self.drain).is_ok() {}
                match self.rx.try_recv() {
                    Ok(m) => m,
                    Err(TryRecvError::Empty | TryRecvError::Disconnected) => return None,
                }
            }
        };
        let pose = match &got {
            Inbound::Odometry(o, _) => {
                self.counters.rx_odometry = self.counters.rx_odometry.wrapping_add(1);
                self.seq = self.seq.wrapping_add(1).max(1);
                Some((self.seq, pose_of(o)))
            }
            Inbound::Status(s, at) => {
                self.counters.rx_status = self.counters.rx_status.wrapping_add(1);
                self.hs.on_status(*at, s);
                None
            }
            Inbound::Ack(a, _) => {
                self.counters.rx_ack = self.counters.rx_ack.wrapping_add(1);
                self.hs.on_ack(a);
                None
            }
            Inbound::Rejected(..) => {
                self.counters.rx_rejected = self.counters.rx_rejected.wrapping_add(1);
                None
            }
        };
        Some((got, pose))
    }

    fn send(&mut self, m: Outbound) -> bool {
        match self.tx.try_send(m) {
            Ok(()) => {
                let _ = self.waker.wake();
                true
            }
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.counters.tx_overflow = self.counters.tx_overflow.wrapping_add(1);
                false
            }
        }
    }

    fn epoch_us(&self, now_us: u64) -> u64 {
        self.clock.unix_ns(now_us) / 1000
    }

    /// Publish the motor commands answering the odometry sampled at `t_sample_us`, if the
    /// handshake allows: the commands in offboard, NaN during a kill in offboard, nothing
    /// otherwise (ActuatorMotors never goes out while PX4 is not in offboard). Returns what
    /// went out.
    pub fn publish_motors(
        &mut self,
        now_us: u64,
        t_sample_us: u64,
        control: &[f32; 4],
    ) -> MotorsOut {
        let what = self.hs.motors();
        let m = match what {
            MotorsOut::Silent => return what,
            MotorsOut::Control => control,
            MotorsOut::Stop => &[f32::NAN; 4],
        };
        let msg = ActuatorMotors::quad(self.epoch_us(now_us), t_sample_us, m);
        if self.send(Outbound::Motors(msg)) {
            self.counters.tx_motors = self.counters.tx_motors.wrapping_add(1);
        }
        what
    }

    /// Run the handshake's timers at `now_us`: publish the proof of life and commands due.
    /// Returns the handshake's event, if any.
    pub fn poll(&mut self, now_us: u64) -> Option<crate::fly::px4::handshake::Event> {
        let o = self.hs.poll(now_us);
        let ts = self.epoch_us(now_us);
        if o.proof_of_life && self.send(Outbound::Proof(OffboardControlMode::direct_actuator(ts))) {
            self.counters.tx_proof = self.counters.tx_proof.wrapping_add(1);
        }
        if let Some((c, p1, p2, p3)) = o.command
            && self.send(Outbound::Command(VehicleCommand::new(ts, c, p1, p2, p3)))
        {
            self.counters.tx_command = self.counters.tx_command.wrapping_add(1);
        }
        o.event
    }

    /// Stop the I/O thread (after what was queued is written) and return its summary.
    pub fn finish(mut self) -> IoSummary {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.waker.wake();
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Px4Link {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        let _ = self.waker.wake();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

const T_ODOMETRY: Token = Token(0);
const T_STATUS: Token = Token(1);
const T_ACK: Token = Token(2);
const T_WAKE: Token = Token(3);

/// Take every sample waiting in `reader` and pass each on.
fn drain<M: Px4Msg>(
    reader: &mut Reader<M>,
    topic: &'static str,
    clock: &Clock,
    wrap: fn(M, u64) -> Inbound,
    out: &SyncSender<Inbound>,
    sent: &mut bool,
    mut on_odometry: impl FnMut(&M, u64),
) {
    while let Ok(Some(s)) = reader.take_next_sample() {
        let at = clock.now_us();
        let item = match s.into_value().0 {
            Ok(m) => {
                on_odometry(&m, at);
                wrap(m, at)
            }
            Err(e) => Inbound::Rejected(topic, e),
        };
        // A full queue drops the sample (the control thread is stalled; its pose timeout
        // will say so).
        let _ = out.try_send(item);
        *sent = true;
    }
}

#[allow(clippy::too_many_arguments)]
fn io_thread(
    opts: &DdsOptions,
    clock: Clock,
    in_tx: SyncSender<Inbound>,
    out_rx: Receiver<Outbound>,
    wake_tx: UnixDatagram,
    ready: SyncSender<std::result::Result<Arc<Waker>, String>>,
    stop: &AtomicBool,
    problems: &AtomicU32,
) -> IoSummary {
    let mut summary = IoSummary::default();
    let setup = || -> Result<_> {
        let p = Participant::new(opts)?;
        let mut odo = p.reader::<VehicleOdometry>(&reader_qos(4))?;
        let mut status = p.reader::<VehicleStatus>(&reader_qos(4))?;
        let mut ack = p.reader::<VehicleCommandAck>(&reader_qos(4))?;
        let proof = p.writer::<OffboardControlMode>(&writer_qos())?;
        let motors = p.writer::<ActuatorMotors>(&writer_qos())?;
        let command = p.writer::<VehicleCommand>(&writer_qos())?;
        let poll = Poll::new().map_err(|e| link_err("cannot make a poll", e))?;
        let reg = |r: io::Result<()>| r.map_err(|e| link_err("cannot register", e));
        reg(poll
            .registry()
            .register(&mut odo, T_ODOMETRY, Interest::READABLE))?;
        reg(poll
            .registry()
            .register(&mut status, T_STATUS, Interest::READABLE))?;
        reg(poll
            .registry()
            .register(&mut ack, T_ACK, Interest::READABLE))?;
        let waker =
            Waker::new(poll.registry(), T_WAKE).map_err(|e| link_err("cannot make a waker", e))?;
        Ok((
            p,
            odo,
            status,
            ack,
            proof,
            motors,
            command,
            poll,
            Arc::new(waker),
        ))
    };
    let (p, mut odo, mut status, mut ack, proof, motors, command, mut poll, waker) = match setup() {
        Ok(x) => x,
        Err(e) => {
            let _ = ready.send(Err(e.to_string()));
            return summary;
        }
    };
    let _ = ready.send(Ok(waker));
    let topic_odo: &'static str = "fmu/out/vehicle_odometry";
    let mut events = Events::with_capacity(16);
    let mut hist = LatencyHistogram::new();
    // (timestamp_sample, arrival) of the last odometry samples.
    let mut recent = [(u64::MAX, 0u64); 32];
    let mut k = 0usize;
    let start = clock.now_us();
    let mut next_check = start + 500_000;
    let mut seen_odometry_writer = false;
    let mut warned_absent = false;
    let mut reported: Vec<String> = Vec::new();
    let ns = opts.namespace.clone();
    let report = |line: String, reported: &mut Vec<String>| {
        if !reported.contains(&line) {
            eprintln!("wac fly: px4: {line}");
            problems.fetch_add(1, Ordering::Relaxed);
            reported.push(line);
        }
    };
    loop {
        let _ = poll.poll(&mut events, Some(Duration::from_millis(100)));
        let mut sent = false;
        drain(
            &mut odo,
            topic_odo,
            &clock,
            Inbound::Odometry,
            &in_tx,
            &mut sent,
            |o: &VehicleOdometry, at| {
                recent[k % recent.len()] = (o.timestamp_sample, at);
                k += 1;
            },
        );
        drain(
            &mut status,
            "fmu/out/vehicle_status_v1",
            &clock,
            Inbound::Status,
            &in_tx,
            &mut sent,
            |_, _| {},
        );
        drain(
            &mut ack,
            "fmu/out/vehicle_command_ack",
            &clock,
            Inbound::Ack,
            &in_tx,
            &mut sent,
            |_, _| {},
        );
        if sent {
            let _ = wake_tx.send(&[1]);
        }
        loop {
            match out_rx.try_recv() {
                Ok(Outbound::Motors(m)) => {
                    let ok = motors.write(m, None).is_ok();
                    let done = clock.now_us();
                    if !ok {
                        summary.write_errors += 1;
                    } else if let Some((_, at)) =
                        recent.iter().find(|(ts, _)| *ts == m.timestamp_sample)
                    {
                        hist.record(done.saturating_sub(*at));
                    }
                }
                Ok(Outbound::Proof(m)) => {
                    if proof.write(m, None).is_err() {
                        summary.write_errors += 1;
                    }
                }
                Ok(Outbound::Command(m)) => {
                    if command.write(m, None).is_err() {
                        summary.write_errors += 1;
                    }
                }
                Err(_) => break,
            }
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let now = clock.now_us();
        if now >= next_check {
            next_check = now + 1_000_000;
            for line in p.problems(false) {
                report(line, &mut reported);
            }
            let odometry = crate::fly::px4::dds::topic_of::<VehicleOdometry>(&ns);
            let has_writer = p.matched_writers(&odometry);
            if has_writer && !seen_odometry_writer {
                seen_odometry_writer = true;
                eprintln!(
                    "wac fly: px4: a writer of {odometry} matched after {:.1} s",
                    now.saturating_sub(start) as f64 / 1e6
                );
            }
            if !has_writer && !seen_odometry_writer && !warned_absent && now > start + 3_000_000 {
                warned_absent = true;
                report(
                    format!(
                        "no writer of {odometry} after 3 s (domain {}, interface {}): is \
                         MicroXRCEAgent running and PX4's client connected?",
                        opts.domain_id,
                        opts.interface.map_or("all".to_string(), |i| i.to_string())
                    ),
                    &mut reported,
                );
            }
        }
    }
    summary.odometry_to_motors = hist.summary();
    summary.problems = reported;
    summary
}

#[cfg(test)]
mod tests {
    use super::*;

    fn odometry() -> VehicleOdometry {
        VehicleOdometry {
            timestamp: 2,
            timestamp_sample: 1,
            pose_frame: FRAME_NED,
            position: [1.0, 2.0, -3.0],
            q: [1.0, 0.0, 0.0, 0.0],
            velocity_frame: FRAME_NED,
            velocity: [0.5, 0.0, 0.0],
            angular_velocity: [0.0, 0.1, 0.0],
            position_variance: [0.1; 3],
            orientation_variance: [0.2; 3],
            velocity_variance: [0.3; 3],
            reset_counter: 4,
            quality: 100,
        }
    }

    #[test]
    fn odometry_becomes_a_pose() {
        let p = pose_of(&odometry());
        assert_eq!(p.problem(0.01), None);
        assert_eq!((p.t_sample_us, p.reset_counter, p.frame), (1, 4, FRAME_NED));
        assert_eq!(p.position, [1.0, 2.0, -3.0]);
        let mut o = odometry();
        o.timestamp_sample = 0;
        assert_eq!(pose_of(&o).t_sample_us, 2, "0: the publication time");
    }

    #[test]
    fn nan_makes_the_pose_invalid_field_by_field() {
        for (spoil, bit) in [
            (
                (|o: &mut VehicleOdometry| o.position[1] = f32::NAN) as fn(&mut VehicleOdometry),
                VALID_POSITION,
            ),
            (|o: &mut VehicleOdometry| o.q[0] = f32::NAN, VALID_ATTITUDE),
            (
                |o: &mut VehicleOdometry| o.velocity[2] = f32::NAN,
                VALID_VELOCITY,
            ),
            (
                |o: &mut VehicleOdometry| o.angular_velocity[0] = f32::NAN,
                VALID_ANGULAR_VELOCITY,
            ),
            (
                |o: &mut VehicleOdometry| o.velocity_frame = 0,
                VALID_VELOCITY,
            ),
        ] {
            let mut o = odometry();
            spoil(&mut o);
            let p = pose_of(&o);
            assert_eq!(p.valid & bit, 0);
            assert!(p.problem(0.01).is_some());
        }
        let mut o = odometry();
        o.pose_frame = 0;
        assert!(pose_of(&o).problem(0.01).is_some(), "unknown frame");
    }

    #[test]
    fn body_velocity_is_rotated_into_the_pose_frame() {
        let mut o = odometry();
        // Yawed 90 degrees (nose east): 1 m/s forward is 1 m/s east.
        let h = std::f32::consts::FRAC_1_SQRT_2;
        o.q = [h, 0.0, 0.0, h];
        o.velocity_frame = VELOCITY_FRAME_BODY_FRD;
        o.velocity = [1.0, 0.0, 0.0];
        let p = pose_of(&o);
        assert_eq!(p.problem(0.01), None);
        assert!(p.velocity[0].abs() < 1e-6 && (p.velocity[1] - 1.0).abs() < 1e-6);
    }
}
