//! The flight loop of `wac fly`: POSE in, policy, MOTORS out, with the mode machine, every
//! failsafe and the protocol's timing rules (docs/protocol.md §6, §9).
//!
//! One thread, one UDP socket ([`Link`]). Each [`Runner::turn`]:
//!
//! 1. runs the timers: [`Supervisor::tick`] (a pose timeout is noticed here, without a pose),
//!    the MOTORS repeat while not ENGAGED (`fly.motors_repeat_hz`), and STATUS
//!    (`fly.status_rate_hz`) to the operator;
//! 2. waits on the socket ([`Link::recv_within`], a `poll(2)`) until the earliest timer (the
//!    supervisor's deadline, the next repeat, the next STATUS), so the first MOTORS after a
//!    pose timeout goes out about a millisecond after the deadline (the protocol allows 20);
//! 3. handles what arrived: a POSE runs a control cycle ([`Runner::on_pose`]): supervisor,
//!    then (while ENGAGED) the observation built as in training ([`crate::frames::observation`]),
//!    the policy, volts to normalised PX4-order commands ([`MotorMap::to_px4`]), output
//!    shaping ([`Supervisor::shape`]), and the MOTORS answering the pose's seq, sent at once;
//!    a COMMAND goes to the supervisor and is answered by a STATUS.
//!
//! Every POSE is answered by exactly one MOTORS in every mode (NaN controls unless ENGAGED);
//! the repeat timer fills the silence when no pose arrives. A change of mode sends MOTORS
//! (if the answer to a pose did not already carry it) and STATUS at once.
//!
//! A cycle allocates nothing: the link decodes into fixed buffers, the observation and the
//! PID are fixed-size arrays, the latency histogram is allocated at start-up, and the log gets
//! plain `Copy` records on a pre-allocated queue ([`FlightLogger`]); JSON is built on the log's
//! own thread. (Only error paths, which format a message, allocate. A trained policy's own
//! inference is the policy's business.) `tests/fly_alloc.rs` checks this with a counting
//! allocator.
//!
//! [`Runner::run`] loops until told to stop, then sends a final non-ENGAGED MOTORS (an
//! ENGAGED vehicle is released: IDLE, so the flight controller holds position), logs the stop
//! and finishes the log.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use crate::config::{Config, FailsafeAction, LinkKind, TaskConfig};
use crate::error::{Error, Result};
use crate::fly::clock::{Clock, LatencyHistogram, LatencySummary};
use crate::fly::flight_log::{Cause, CycleRecord, FlightLogger, FlyInfo, PolicyRecord, Record};
use crate::fly::link::{Allow, Counters, Link, Received, Rx};
use crate::fly::protocol::{Cmd, Command, Message, Mode, MsgType, Pose, Reason};
use crate::fly::px4::handshake::{Event as Px4Event, Exit, MotorsOut};
use crate::fly::px4::link::{IoSummary, Px4Counters, Px4Link};
use crate::fly::supervisor::{Cadence, NAN_CONTROLS, Supervisor, Transition};
use crate::frames::{MotorMap, observation};
use crate::mcap_log::LogSummary;
use crate::policy::Policy;
use crate::sim::V3;

/// Longest wait on the socket when no timer is nearer, us: how often the loop looks at the
/// stop request.
pub const STOP_POLL_US: u64 = 50_000;

/// How a [`Runner`] runs, beyond the configuration.
#[derive(Clone, Debug, Default)]
pub struct FlyOptions {
    /// Write the flight log (MCAP) here.
    pub log: Option<PathBuf>,
    /// The standing hover target, world NED, m (`--target`); `None`: the position at ENGAGE.
    pub target: Option<V3>,
    /// The clock (shared with other threads in tests and `wac demo`); `None`: a new one.
    pub clock: Option<Clock>,
}

/// What a run did.
#[derive(Clone, Debug)]
pub struct FlySummary {
    /// POSE messages answered.
    pub cycles: u64,
    /// Cycles run while ENGAGED.
    pub engaged_cycles: u64,
    /// Pose arrival to MOTORS sent, over every cycle, us.
    pub loop_latency: LatencySummary,
    /// Pose arrival to MOTORS sent, over the ENGAGED cycles (the policy ran), us.
    pub engaged_latency: LatencySummary,
    /// The link counters at the end.
    pub counters: Counters,
    /// Mode at the end (before the final release).
    pub final_mode: Mode,
    /// Reason at the end.
    pub final_reason: Reason,
    /// Every mode transition, in order.
    pub transitions: Vec<Transition>,
    /// The finished flight log.
    pub log: Option<LogSummary>,
    /// The PX4 link's counters and its I/O thread's figures (`fly.link = "px4"`).
    pub px4: Option<(Px4Counters, IoSummary)>,
}

impl FlySummary {
    /// The run in a few lines, for the terminal.
    pub fn text(&self) -> String {
        let l = &self.engaged_latency;
        let c = &self.counters;
        let mut t = format!(
            "wac fly: {} cycles ({} engaged); pose arrival to MOTORS sent while engaged: \
             {}\n\
             link: rx_pose_ok {}, rx_rejected {}, rx_foreign {}, rx_stale {}, tx_err {}; \
             ended {} ({}), {} mode changes\n",
            self.cycles,
            self.engaged_cycles,
            l.text(),
            c.rx_pose_ok(),
            c.rx_rejected,
            c.rx_foreign,
            c.rx_stale,
            c.tx_err,
            self.final_mode,
            self.final_reason,
            self.transitions.len()
        );
        if let Some((c, io)) = &self.px4 {
            let l = &io.odometry_to_motors;
            t += &format!(
                "px4 link: odometry {}, status {}, acks {}, rejected {}; sent ActuatorMotors {}, \
                 OffboardControlMode {}, VehicleCommand {}; odometry arrival to ActuatorMotors \
                 published: {} ({} samples); {} problem(s) reported\n",
                c.rx_odometry,
                c.rx_status,
                c.rx_ack,
                c.rx_rejected,
                c.tx_motors,
                c.tx_proof,
                c.tx_command,
                l.text(),
                l.count,
                io.problems.len()
            );
        }
        if let Some(log) = &self.log {
            t += &format!(
                "wrote {} ({} messages, {} dropped)\n",
                log.path.display(),
                log.messages,
                log.dropped
            );
        }
        t
    }
}

/// The flight loop.
pub struct Runner {
    link: Link,
    sup: Supervisor,
    policy: Box<dyn Policy>,
    motors: MotorMap,
    task: TaskConfig,
    vehicle: SocketAddr,
    status_to: Option<SocketAddr>,
    operator: Option<SocketAddr>,
    motors_cadence: Cadence,
    status_cadence: Cadence,
    clock: Clock,
    last_loop_us: f32,
    hist: LatencyHistogram,
    engaged_hist: LatencyHistogram,
    cycles: u64,
    engaged_cycles: u64,
    /// Transitions so far (capacity reserved at start-up; a run with more allocates then).
    transitions: Vec<Transition>,
    log: Option<FlightLogger>,
    /// The PX4 link (`fly.link = "px4"`): poses come from it and motors go to it.
    px4: Option<Px4Link>,
    /// What a failsafe asks of PX4.
    failsafe_exit: Exit,
}

impl std::fmt::Debug for Runner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runner")
            .field("local", &self.link.local_addr())
            .field("vehicle", &self.vehicle)
            .field("mode", &self.sup.mode())
            .field("policy", &self.policy.name())
            .finish()
    }
}

impl Runner {
    /// Bind `fly.bind` and build the loop.
    pub fn new(config: &Config, policy: Box<dyn Policy>, opts: FlyOptions) -> Result<Runner> {
        let link = Self::bind(config)?;
        Self::with_link(config, policy, link, opts)
    }

    /// Bind the socket of `wac fly` (`fly.bind`) with its who-may-talk table: POSE from the
    /// vehicle's IP, COMMAND from the operators' IPs.
    pub fn bind(config: &Config) -> Result<Link> {
        let f = &config.fly;
        let allow = match f.link {
            LinkKind::Wacl => Allow::fly(f.vehicle_addr()?.ip(), &f.operator_ips()?),
            // Poses come over DDS; the UDP socket is the operator's only.
            LinkKind::Px4 => Allow::none().with(MsgType::Command, &f.operator_ips()?),
        };
        Link::bind(f.bind_addr()?, allow, f.seq_forget_us())
    }

    /// Build the loop on an already bound socket (from [`Runner::bind`], or another address
    /// for tests). MOTORS go to `fly.vehicle`.
    pub fn with_link(
        config: &Config,
        policy: Box<dyn Policy>,
        link: Link,
        opts: FlyOptions,
    ) -> Result<Runner> {
        let f = &config.fly;
        let vehicle = f.vehicle_addr()?;
        let mut sup = Supervisor::for_config(config)?;
        if !sup.set_default_target(opts.target) {
            return Err(Error::Input("--target must be finite".into()));
        }
        let clock = opts.clock.unwrap_or_default();
        let log = match &opts.log {
            Some(path) => {
                let info = FlyInfo {
                    policy: policy.name().to_string(),
                    bind: link.local_addr().to_string(),
                    vehicle: vehicle.to_string(),
                    operators: f.operators.clone(),
                    dt: config.airframe.control_dt,
                    target: opts.target.map(|t| [t.x, t.y, t.z]),
                    fly: serde_json::to_value(f).unwrap_or_default(),
                };
                Some(FlightLogger::spawn(path, clock, &info)?)
            }
            None => None,
        };
        let px4 = match f.link {
            LinkKind::Wacl => None,
            LinkKind::Px4 => Some(Px4Link::start(
                &crate::fly::px4::dds_options(&config.px4),
                crate::fly::px4::timing(&config.px4),
                clock,
            )?),
        };
        let failsafe_exit = match config.px4.failsafe_action {
            FailsafeAction::Land => Exit::Land,
            FailsafeAction::Hold => Exit::Hold,
        };
        Ok(Runner {
            px4,
            failsafe_exit,
            link,
            sup,
            policy,
            motors: MotorMap::new(&config.airframe)?,
            task: config.task.clone(),
            vehicle,
            status_to: f.status_addr()?,
            operator: None,
            motors_cadence: Cadence::new(f.motors_repeat_period_us()),
            status_cadence: Cadence::new(f.status_period_us()),
            clock,
            last_loop_us: 0.0,
            hist: LatencyHistogram::new(),
            engaged_hist: LatencyHistogram::new(),
            cycles: 0,
            engaged_cycles: 0,
            transitions: Vec::with_capacity(256),
            log,
        })
    }

    /// The address bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.link.local_addr()
    }

    /// The loop's clock.
    pub fn clock(&self) -> Clock {
        self.clock
    }

    /// The mode machine.
    pub fn supervisor(&self) -> &Supervisor {
        &self.sup
    }

    /// The link counters.
    pub fn counters(&self) -> &Counters {
        self.link.counters()
    }

    /// Cycle latency so far (pose arrival to MOTORS sent), us.
    pub fn latency(&self) -> LatencySummary {
        self.hist.summary()
    }

    fn log(&self, r: Record) {
        if let Some(l) = &self.log {
            l.log(r);
        }
    }

    /// Run until `stop()` returns true, then release, send the final MOTORS and finish the
    /// log. A socket failure ends the run with an error after the same clean-up.
    pub fn run(mut self, stop: &dyn Fn() -> bool) -> Result<FlySummary> {
        let start = self.clock.now_us();
        self.log(Record::Lifecycle {
            at_us: start,
            what: "start",
        });
        let result = loop {
            if stop() {
                break Ok(());
            }
            if let Err(e) = self.turn(STOP_POLL_US) {
                break Err(e);
            }
        };
        let what = if result.is_ok() { "stop" } else { "error" };
        let summary = self.shutdown(what);
        match (result, summary) {
            (Ok(()), s) => s,
            (Err(e), _) => Err(e),
        }
    }

    /// The end of a run: release an ENGAGED vehicle (IDLE), send a final non-ENGAGED MOTORS,
    /// log it and finish the log.
    pub fn shutdown(mut self, what: &'static str) -> Result<FlySummary> {
        let now = self.clock.now_us();
        let (final_mode, final_reason) = (self.sup.mode(), self.sup.reason());
        let release = Command {
            cmd: Cmd::Release,
            param: [0.0; 3],
        };
        if let Some(tr) = self.sup.on_command(now, &release).transition {
            self.note_transition(tr, Cause::Shutdown);
        }
        self.abort_engaging(now);
        self.send_motors(now, None, &NAN_CONTROLS);
        self.send_status(now);
        self.finish_px4();
        let now = self.clock.now_us();
        self.log(Record::Lifecycle { at_us: now, what });
        let log = match self.log.take() {
            Some(l) => Some(l.finish()?),
            None => None,
        };
        Ok(FlySummary {
            cycles: self.cycles,
            engaged_cycles: self.engaged_cycles,
            loop_latency: self.hist.summary(),
            engaged_latency: self.engaged_hist.summary(),
            counters: *self.link.counters(),
            final_mode,
            final_reason,
            transitions: std::mem::take(&mut self.transitions),
            log,
            px4: self.px4.take().map(|p| (*p.counters(), p.finish())),
        })
    }

    /// The PX4 link's part of stopping: let a hand-back (hold, land, kill) finish, for at most
    /// `px4.exit_timeout_ms` and a little, while PX4 reports its mode.
    fn finish_px4(&mut self) {
        let Some(p) = &self.px4 else {
            return;
        };
        let limit = self.clock.now_us() + p.handshake().timing().exit_timeout_us + 200_000;
        while self
            .px4
            .as_ref()
            .is_some_and(|p| p.handshake().phase() != crate::fly::px4::handshake::Phase::Idle)
            && self.clock.now_us() < limit
        {
            let now = self.clock.now_us();
            self.px4_timers(now);
            self.drain_px4();
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The earliest timer after `now`, capped at `now + max_wait_us`.
    fn next_wake_us(&self, now: u64, max_wait_us: u64) -> u64 {
        let mut wake = now.saturating_add(max_wait_us);
        if let Some(d) = self.sup.deadline_us() {
            wake = wake.min(d);
        }
        if self.sup.mode() != Mode::Engaged
            && let Some(t) = self.motors_cadence.next_us()
        {
            wake = wake.min(t);
        }
        if self.status_destination().is_some()
            && let Some(t) = self.status_cadence.next_us()
        {
            wake = wake.min(t);
        }
        if let Some(t) = self.px4.as_ref().and_then(|p| p.handshake().next_due_us()) {
            wake = wake.min(t);
        }
        wake
    }

    /// One turn of the loop: timers, then wait for at most one datagram until the earliest
    /// timer (or `max_wait_us`), and handle it. Allocates nothing.
    pub fn turn(&mut self, max_wait_us: u64) -> Result<()> {
        let now = self.clock.now_us();
        self.timers(now);
        let wake = self.next_wake_us(now, max_wait_us);
        // Every timer due at `now` has just run, so the next one is later. The wait ends
        // when a datagram arrives, or within about a millisecond after `wake` (never before).
        let wait = Duration::from_micros(wake.saturating_sub(now).max(1));
        let Some(fd) = self.px4.as_ref().map(|p| p.wake_fd()) else {
            let rx = self.link.recv_within(now, wait)?;
            let arrival = self.clock.now_us();
            self.handle(arrival, rx);
            return Ok(());
        };
        let (rx, _) = self.link.recv_within_or(now, wait, fd)?;
        let arrival = self.clock.now_us();
        self.handle(arrival, rx);
        self.drain_px4();
        Ok(())
    }

    /// Handle every sample the PX4 link holds: each odometry is a control cycle (its arrival
    /// is when the I/O thread took it from DDS); a status or an ack goes to the handshake.
    fn drain_px4(&mut self) {
        while let Some((inbound, pose)) = self.px4.as_mut().and_then(|p| p.recv()) {
            if let (crate::fly::px4::link::Inbound::Odometry(_, arrival), Some((seq, pose))) =
                (inbound, pose)
            {
                self.link.note_pose_accepted();
                self.on_pose(arrival, seq, &pose);
            }
        }
    }

    /// The handshake's timers and events at `now`.
    fn px4_timers(&mut self, now: u64) {
        let Some(event) = self.px4.as_mut().and_then(|p| p.poll(now)) else {
            return;
        };
        let what = match event {
            Px4Event::Offboard => {
                let engage = Command {
                    cmd: Cmd::Engage,
                    param: [0.0; 3],
                };
                let r = self.sup.on_command(now, &engage);
                match r.transition {
                    Some(tr) => self.on_transition(now, tr, Cause::Vehicle, true),
                    None => {
                        // The pose checks failed meanwhile: hand back (hold); STATUS says why.
                        if let Some(p) = self.px4.as_mut() {
                            p.handshake_mut().exit(now, Exit::Hold);
                        }
                        self.send_status(now);
                    }
                }
                "offboard: PX4 reports it"
            }
            Px4Event::Aborted => {
                self.sup.set_idle_reason(Reason::Vehicle);
                self.send_status(now);
                eprintln!(
                    "wac fly: px4: ENGAGE aborted: PX4 did not report offboard in time; asked it to hold"
                );
                "engage aborted: no offboard in time (hold commanded)"
            }
            Px4Event::TookOver { nav_state } => {
                if let Some(tr) = self.sup.hand_back(now, Reason::Vehicle) {
                    self.on_transition(now, tr, Cause::Vehicle, true);
                }
                eprintln!(
                    "wac fly: px4: PX4 left offboard by itself (now {}); released",
                    crate::fly::px4::msgs::nav_state_name(nav_state)
                );
                "PX4 left offboard by itself"
            }
            Px4Event::Left { confirmed: true } => "handed back: PX4 reports the new mode",
            Px4Event::Left { confirmed: false } => {
                "handed back: no report from PX4, proof of life stopped (COM_OF_LOSS_T acts)"
            }
        };
        self.log_px4(now, what);
    }

    fn log_px4(&self, now: u64, what: &'static str) {
        let (nav_state, arming_state) = self
            .px4
            .as_ref()
            .and_then(|p| p.handshake().status())
            .map_or((255, 0), |(s, _)| (s.nav_state, s.arming_state));
        self.log(Record::Px4 {
            at_us: now,
            what,
            nav_state,
            arming_state,
        });
    }

    /// A pending PX4 engagement is called off (RELEASE, RESET or stop while ENGAGING).
    fn abort_engaging(&mut self, now: u64) {
        let Some(p) = self.px4.as_mut() else {
            return;
        };
        if p.handshake().engaging() {
            p.handshake_mut().exit(now, Exit::Hold);
            if self.sup.reason() == Reason::Engaging {
                self.sup.set_idle_reason(Reason::None);
            }
            self.log_px4(now, "engage called off");
        }
    }

    /// Handle one datagram that has already been read (the loop's hot path).
    fn handle(&mut self, arrival: u64, rx: Rx) {
        match rx {
            Rx::Empty => {}
            Rx::Accepted(Received {
                from,
                header,
                message,
            }) => match message {
                Message::Pose(p) => self.on_pose(arrival, header.seq, &p),
                Message::Command(c) => self.on_command(arrival, from, header.seq, &c),
                // The who-may-talk table admits nothing else.
                Message::Motors(_) | Message::Status(_) => {}
            },
            Rx::Dropped(dropped) => self.log(Record::Dropped {
                at_us: arrival,
                dropped,
            }),
        }
    }

    /// The timers at `now`: the pose timeout, the MOTORS repeat, STATUS.
    fn timers(&mut self, now: u64) {
        if let Some(tr) = self.sup.tick(now) {
            self.on_transition(now, tr, Cause::Timer, true);
        }
        if self.px4.is_some() {
            self.px4_timers(now);
        }
        if self.sup.mode() != Mode::Engaged && self.motors_cadence.due(now) {
            self.send_motors(now, None, &NAN_CONTROLS);
        }
        if self.status_destination().is_some() && self.status_cadence.due(now) {
            self.send_status(now);
            self.log(Record::Link {
                at_us: now,
                counters: *self.link.counters(),
                mode: self.sup.mode(),
                reason: self.sup.reason(),
                last_loop_us: self.last_loop_us,
            });
        }
    }

    fn status_destination(&self) -> Option<SocketAddr> {
        self.status_to.or(self.operator)
    }

    fn note_transition(&mut self, tr: Transition, cause: Cause) {
        if tr.to == Mode::Engaged {
            self.policy.reset();
        }
        let exit = match tr.to {
            Mode::Killed => Some(Exit::Kill),
            Mode::Failsafe => Some(self.failsafe_exit),
            Mode::Idle if tr.from == Mode::Engaged => Some(Exit::Hold),
            _ => None,
        };
        if let (Some(exit), Some(p)) = (exit, self.px4.as_mut()) {
            p.handshake_mut().exit(tr.at_us, exit);
            let what = match exit {
                Exit::Hold => "hand back: hold commanded",
                Exit::Land => "hand back: land commanded",
                Exit::Kill => "kill: motors stopped, forced disarm commanded",
            };
            self.log_px4(tr.at_us, what);
        }
        if self.transitions.len() < self.transitions.capacity() {
            self.transitions.push(tr);
        }
        self.log(Record::Transition {
            tr,
            cause,
            target: self.sup.status_target(),
        });
    }

    /// A change of mode: note it, send MOTORS (if `send_motors` and the new mode is not
    /// ENGAGED: an ENGAGED MOTORS needs the policy, so it answers the next pose) and STATUS.
    fn on_transition(&mut self, now: u64, tr: Transition, cause: Cause, send_motors: bool) {
        self.note_transition(tr, cause);
        if send_motors && tr.to != Mode::Engaged {
            self.send_motors(now, None, &NAN_CONTROLS);
        }
        self.send_status(now);
    }

    /// Send MOTORS for the current mode; `answers` is the (t_sample_us, seq) of the pose it
    /// answers. Returns the seq sent (0 if the send failed; the link counts it).
    fn send_motors(&mut self, now: u64, answers: Option<(u64, u32)>, control: &[f32; 4]) -> u32 {
        let m = self.sup.motors(answers, control);
        let seq = match self.px4.as_mut() {
            None => self
                .link
                .send(&Message::Motors(m), self.vehicle, now)
                .unwrap_or(0),
            // Outside a control cycle only a kill in offboard publishes (NaN motors).
            Some(p) if p.handshake().motors() == MotorsOut::Stop => {
                p.publish_motors(now, m.t_sample_us, &m.control);
                p.counters().tx_motors
            }
            Some(_) => 0,
        };
        self.motors_cadence.mark(now);
        if answers.is_none() {
            self.log(Record::Motors {
                at_us: now,
                seq,
                motors: m,
            });
        }
        seq
    }

    fn send_status(&mut self, now: u64) {
        self.status_cadence.mark(now);
        let Some(to) = self.status_destination() else {
            return;
        };
        let st = self.sup.status(self.link.counters(), self.last_loop_us);
        let _ = self.link.send(&Message::Status(st), to, now);
        self.log(Record::Status {
            at_us: now,
            to,
            status: st,
        });
    }

    /// One control cycle: an accepted POSE that arrived at `arrival` (us) with `seq`.
    pub fn on_pose(&mut self, arrival: u64, seq: u32, pose: &Pose) {
        let mut pending: Option<(Transition, Cause)> =
            self.sup.on_pose(arrival, pose).map(|t| (t, Cause::Pose));
        let mut control = NAN_CONTROLS;
        let mut policy_record = None;
        if let Some(target) = self.sup.engaged_target() {
            let obs = observation(&pose.state(), &target, &self.task);
            let volts = self.policy.act(&obs);
            let raw = self.motors.to_px4(&volts);
            let shaped = self.sup.shape(arrival, &raw);
            control = shaped.control;
            if let Some(t) = shaped.transition {
                pending = Some((t, Cause::Policy));
            }
            policy_record = Some(PolicyRecord {
                obs,
                volts,
                raw,
                target: [target.x, target.y, target.z],
                policy_us: self.clock.now_us().saturating_sub(arrival),
            });
        }
        let was_engaged = policy_record.is_some();
        let answers = Some((pose.t_sample_us, seq));
        let m = self.sup.motors(answers, &control);
        let t_send = self.clock.now_us();
        let motors_seq = match self.px4.as_mut() {
            None => self
                .link
                .send(&Message::Motors(m), self.vehicle, t_send)
                .unwrap_or(0),
            // The answer to the pose that trips a failsafe already says FAILSAFE: no motors
            // (NaN would stop them before PX4 lands); only ENGAGED commands, or a kill's NaN.
            Some(p) if m.mode == Mode::Engaged || p.handshake().motors() == MotorsOut::Stop => {
                match p.publish_motors(t_send, pose.t_sample_us, &m.control) {
                    MotorsOut::Silent => 0,
                    _ => p.counters().tx_motors,
                }
            }
            Some(_) => 0,
        };
        let sent = self.clock.now_us();
        self.motors_cadence.mark(sent);
        let cycle_us = sent.saturating_sub(arrival);
        self.last_loop_us = cycle_us as f32;
        self.hist.record(cycle_us);
        self.cycles += 1;
        if was_engaged {
            self.engaged_hist.record(cycle_us);
            self.engaged_cycles += 1;
        }
        self.log(Record::Cycle(CycleRecord {
            arrival_us: arrival,
            sent_us: sent,
            pose_seq: seq,
            pose: *pose,
            policy: policy_record,
            motors: m,
            motors_seq,
        }));
        // The MOTORS above already carries a mode change of this pose; STATUS follows it.
        if let Some((tr, cause)) = pending {
            self.on_transition(sent, tr, cause, false);
        }
        if let Some(tr) = self.sup.on_cycle(sent, cycle_us) {
            self.on_transition(sent, tr, Cause::Overrun, true);
        }
    }

    /// An accepted COMMAND from `from`: to the supervisor, then STATUS to the operator (the
    /// answer `wac cmd` waits for).
    pub fn on_command(&mut self, now: u64, from: SocketAddr, seq: u32, command: &Command) {
        self.operator = Some(from);
        if self.px4.is_some() && self.px4_command(now, from, seq, command) {
            return;
        }
        let r = self.sup.on_command(now, command);
        self.log(Record::Command {
            at_us: now,
            from,
            seq,
            command: *command,
            outcome: r.outcome,
            mode: self.sup.mode(),
            reason: self.sup.reason(),
        });
        // A refused command changes nothing but STATUS.reason, which says why.
        match r.transition {
            Some(tr) => self.on_transition(now, tr, Cause::Command, true),
            None => self.send_status(now),
        }
    }

    /// The PX4 link's part of a COMMAND; true if it was handled here. ENGAGE from IDLE runs
    /// the pose checks, then the vehicle's ([`crate::fly::px4::handshake::Handshake::ready`]),
    /// then starts the proof of life (STATUS: IDLE, ENGAGING); the supervisor ENGAGES when PX4
    /// reports offboard. RELEASE and RESET call off a pending engagement. Everything else
    /// goes to the supervisor as with WACL.
    fn px4_command(&mut self, now: u64, from: SocketAddr, seq: u32, command: &Command) -> bool {
        use crate::fly::supervisor::CommandOutcome;
        let engaging = self.px4.as_ref().is_some_and(|p| p.handshake().engaging());
        let outcome = match command.cmd {
            Cmd::Engage if self.sup.mode() == Mode::Idle => {
                if engaging {
                    CommandOutcome::Ignored
                } else if let Err(why) = self.sup.engage_check(now) {
                    // The supervisor refuses it with its own reason.
                    let _ = why;
                    return false;
                } else {
                    let ready = self
                        .px4
                        .as_ref()
                        .map_or(Ok(()), |p| p.handshake().ready(now));
                    match ready {
                        Err(why) => {
                            eprintln!("wac fly: px4: ENGAGE refused: {why}");
                            self.sup.set_idle_reason(Reason::Vehicle);
                            CommandOutcome::Refused(Reason::Vehicle)
                        }
                        Ok(()) => {
                            if let Some(p) = self.px4.as_mut() {
                                p.handshake_mut().engage(now);
                            }
                            self.sup.set_idle_reason(Reason::Engaging);
                            self.log_px4(now, "engage: proof of life started");
                            CommandOutcome::Applied
                        }
                    }
                }
            }
            Cmd::Release | Cmd::Reset if engaging => {
                self.abort_engaging(now);
                CommandOutcome::Applied
            }
            _ => return false,
        };
        self.log(Record::Command {
            at_us: now,
            from,
            seq,
            command: *command,
            outcome,
            mode: self.sup.mode(),
            reason: self.sup.reason(),
        });
        self.send_status(now);
        true
    }
}
