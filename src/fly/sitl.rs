//! `wac sitl`: the simulated vehicle of WACL v1 (docs/protocol.md §10).
//!
//! * [`SimVehicle`] is the vehicle without sockets: the training simulator
//!   ([`crate::sim::Quadrotor`]), a ground, and an emulated flight controller whose own
//!   controller is the nominal PID ([`crate::pid`]). It starts in the air at
//!   `sitl.start_height_m` holding position (rotors at hover speed); while the last MOTORS is
//!   ENGAGED and fresh (heard within `sitl.offboard_loss_ms`) it applies those commands
//!   (offboard); after an IDLE (RELEASE) it holds position where it is; on FAILSAFE, or after
//!   `offboard_loss_ms` of silence while offboard, it lands with its own controller
//!   ([`LAND_SPEED`]); on KILLED it stops the motors. NaN stops a motor (the lowest voltage).
//!   It also makes the POSE of each step, with the pose faults of `[sitl]` (frozen pose, NaN
//!   pose, estimator reset), and applies the vehicle faults (gust, weak motor).
//! * [`LinkFaults`] are the link faults of `[sitl]`, seeded: drops (both ways), delay and
//!   jitter (both ways), duplicates, reordering and corrupted bytes (POSE, towards `wac fly`).
//! * [`Sitl`] is the socket loop: one simulator step and one POSE per `airframe.control_dt`,
//!   paced in real time (or `pace` times faster, for tests; a `poll(2)` wait, about 1 ms
//!   resolution), MOTORS read as they come. It
//!   writes its ground truth to an MCAP log and ends with a [`FlightReport`] over its own
//!   ground truth.
//!
//! Times: the pose and vehicle faults (`*_at_s`), `offboard_loss_ms` and the report are on the
//! simulator's clock (steps x dt); link delays and jitter are on the wall clock (they model
//! the network), so with `pace` > 1 they are longer in simulated time.
//!
//! Frames: the POSE world is NED with its origin on the ground below the start point; the
//! report's positions are offsets from the start point (x forward, y left, z up) and heights
//! are above the ground.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use rand::RngExt;
use serde::Serialize;
use serde_json::json;

use crate::config::{Config, MotorModel, SitlConfig, TaskConfig};
use crate::error::Result;
use crate::eval::Sample;
use crate::fly::clock::Clock;
use crate::fly::flight_log::xyz;
use crate::fly::flight_report::{FlightRecord, FlightReport};
use crate::fly::link::{Allow, Counters, Link, Received, Rx};
use crate::fly::protocol::{
    Buf, MAX_DATAGRAM_LEN, Message, Mode, Motors, MsgType, Pose, TxSeq, encode,
};
use crate::frames::{MotorMap, NedState, SimKinematics, flip, observation, to_ned};
use crate::mcap_log::{
    self, Attitude, BackgroundLog, ChannelId, FrameTransform, JsonSchema, LogOptions, LogSender,
    LogSummary, Quaternion, Time, VehicleState,
};
use crate::policy::{PidPolicy, Policy};
use crate::seeding::{self, Rng};
use crate::sim::{Disturbance, Quadrotor, State, V3};
use crate::task::{ACT_DIM, Action};

/// Descent speed of the flight controller's landing, m/s.
pub const LAND_SPEED: f64 = 0.5;
/// Touching the ground faster than this is a crash, m/s.
pub const CRASH_SPEED: f64 = 1.0;

/// The emulated flight controller's mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum FcMode {
    /// Position hold with its own PID (before ENGAGE, after RELEASE).
    Hold,
    /// Applying the ENGAGED MOTORS of `wac fly`.
    Offboard,
    /// Landing with its own PID (after FAILSAFE or offboard loss).
    Land,
    /// On the ground after a landing, motors off.
    Landed,
    /// Motors stopped (KILLED).
    Stopped,
    /// Hit the ground too fast, or the simulator faulted.
    Crashed,
}

impl FcMode {
    /// The name.
    pub const fn name(self) -> &'static str {
        match self {
            FcMode::Hold => "HOLD",
            FcMode::Offboard => "OFFBOARD",
            FcMode::Land => "LAND",
            FcMode::Landed => "LANDED",
            FcMode::Stopped => "STOPPED",
            FcMode::Crashed => "CRASHED",
        }
    }
}

/// Something that happened to the simulated vehicle.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SitlEvent {
    /// Simulated time, s.
    pub t: f64,
    /// `engaged` (the first offboard step), `fc_mode`, `fault`, `touchdown`, `crash`.
    pub kind: &'static str,
    /// In words.
    pub detail: String,
    /// A landing, a stop or a crash.
    pub alarm: bool,
}

fn at_step(at_s: f64, dt: f64) -> Option<u64> {
    (at_s >= 0.0).then(|| (at_s / dt).round() as u64)
}

/// The simulated vehicle and its emulated flight controller, without sockets.
#[derive(Debug)]
pub struct SimVehicle {
    quad: Quadrotor,
    fc_pid: PidPolicy,
    motors: MotorMap,
    task: TaskConfig,
    cfg: SitlConfig,
    dt: f64,
    v_min: f64,
    k: u64,
    fc: FcMode,
    /// Hold or landing set-point, world NED, m.
    hold: V3,
    last: Option<(Motors, u64)>,
    /// Direct motor commands in PX4 order (the PX4 link's ActuatorMotors), when no WACL
    /// MOTORS drives the vehicle.
    direct: Option<[f32; ACT_DIM]>,
    reset_counter: u8,
    frozen: Option<Pose>,
    nan_done: bool,
    reset_done: bool,
    engaged_at: Option<u64>,
    weak_rotor: Option<usize>,
    samples: Vec<Sample>,
    events: Vec<SitlEvent>,
    /// Events not yet taken by [`SimVehicle::take_events`].
    fresh_events: usize,
}

impl SimVehicle {
    /// At `sitl.start_height_m`, level, still, rotors at hover speed, holding position.
    pub fn new(config: &Config) -> Result<SimVehicle> {
        let a = &config.airframe;
        let motors = MotorMap::new(a)?;
        let mut quad = Quadrotor::new(a);
        // Rotors spun up to hover: the speed for RLSchool's motors, the delivered command for a
        // throttle airframe.
        let w_hover = match a.motor_model {
            MotorModel::Rlschool => (a.mass * a.gravity / (4.0 * a.thrust_coeffs[0])).sqrt(),
            MotorModel::Throttle => a.hover_command(),
        };
        quad.state = State {
            rotor: [w_hover; 4],
            ..State::at_rest()
        };
        let weak_rotor = match config.sitl.weak_motor {
            0 => None,
            n => motors.px4_to_sim().get(usize::from(n) - 1).copied(),
        };
        let mut v = SimVehicle {
            quad,
            fc_pid: PidPolicy::nominal(config),
            motors,
            task: config.task.clone(),
            cfg: config.sitl.clone(),
            dt: a.control_dt,
            v_min: a.command_range().0,
            k: 0,
            fc: FcMode::Hold,
            hold: V3::zeros(),
            last: None,
            direct: None,
            reset_counter: 0,
            frozen: None,
            nan_done: false,
            reset_done: false,
            engaged_at: None,
            weak_rotor,
            samples: Vec::with_capacity(4096),
            events: Vec::new(),
            fresh_events: 0,
        };
        v.hold = v.ned().p;
        v.samples.push(v.sample([0.0; ACT_DIM], V3::zeros()));
        Ok(v)
    }

    /// Steps flown.
    pub fn steps(&self) -> u64 {
        self.k
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.k as f64 * self.dt
    }

    /// The flight controller's mode.
    pub fn fc_mode(&self) -> FcMode {
        self.fc
    }

    /// The step at which ENGAGED commands were first applied.
    pub fn engaged_at(&self) -> Option<u64> {
        self.engaged_at
    }

    /// The true state (simulator frames, position from the start point).
    pub fn state(&self) -> &State {
        &self.quad.state
    }

    /// Height above the ground, m.
    pub fn height(&self) -> f64 {
        self.cfg.start_height_m + self.quad.state.p.z
    }

    /// The ground truth so far: sample k is the state after step k.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// Every event so far.
    pub fn events(&self) -> &[SitlEvent] {
        &self.events
    }

    /// The events since the last call.
    pub fn take_events(&mut self) -> &[SitlEvent] {
        let from = self.fresh_events;
        self.fresh_events = self.events.len();
        &self.events[from..]
    }

    fn event(&mut self, kind: &'static str, detail: String, alarm: bool) {
        self.events.push(SitlEvent {
            t: self.time(),
            kind,
            detail,
            alarm,
        });
    }

    fn set_fc(&mut self, to: FcMode, why: &str) {
        if self.fc == to {
            return;
        }
        let alarm = matches!(
            to,
            FcMode::Land | FcMode::Landed | FcMode::Stopped | FcMode::Crashed
        );
        let from = self.fc;
        self.fc = to;
        self.event(
            "fc_mode",
            format!("{} -> {} ({why})", from.name(), to.name()),
            alarm,
        );
        if to == FcMode::Offboard && self.engaged_at.is_none() {
            self.engaged_at = Some(self.k);
            self.event("engaged", "ENGAGED: offboard".into(), false);
        }
        if matches!(to, FcMode::Hold | FcMode::Land) {
            self.hold = self.ned().p;
            self.fc_pid.reset();
        }
    }

    /// The true state in the protocol frames (NED origin on the ground below the start).
    pub fn ned(&self) -> NedState {
        let s = &self.quad.state;
        to_ned(&SimKinematics {
            p: s.p + V3::new(0.0, 0.0, self.cfg.start_height_m),
            v: s.v,
            omega: s.omega,
            r: s.r,
        })
    }

    fn sample(&self, volts: Action, force: V3) -> Sample {
        let mut s = Sample::from_state(self.time(), &self.quad.state, self.cfg.start_height_m);
        s.volts = volts;
        s.force = force.into();
        s
    }

    /// A MOTORS from `wac fly` reached the flight controller (now, at the current step).
    pub fn receive(&mut self, m: Motors) {
        self.last = Some((m, self.k));
    }

    /// Motor commands in PX4 order reached the mixer directly (the PX4 link's ActuatorMotors,
    /// applied while the flight controller is in OFFBOARD; NaN stops a motor). The flight
    /// controller's mode is then set by [`SimVehicle::command`], not by MOTORS.
    pub fn direct(&mut self, control: [f32; ACT_DIM]) {
        self.direct = Some(control);
    }

    /// Put the emulated flight controller in `to` (the PX4 link's mode commands and offboard
    /// rules), saying why. Landed, crashed and stopped stay as they are, except that a stop
    /// (a kill) applies in the air too.
    pub fn command(&mut self, to: FcMode, why: &str) {
        if matches!(self.fc, FcMode::Landed | FcMode::Crashed | FcMode::Stopped) {
            return;
        }
        self.set_fc(to, why);
    }

    fn fresh(&self, at: u64) -> bool {
        (self.k.saturating_sub(at) as f64) * self.dt * 1000.0 <= self.cfg.offboard_loss_ms as f64
    }

    fn update_mode(&mut self) {
        let Some((m, at)) = self.last else {
            return;
        };
        if matches!(self.fc, FcMode::Landed | FcMode::Crashed | FcMode::Stopped) {
            return;
        }
        if m.mode == Mode::Killed {
            self.set_fc(FcMode::Stopped, &format!("KILLED, {}", m.reason));
            return;
        }
        match self.fc {
            FcMode::Hold if m.mode == Mode::Engaged && self.fresh(at) => {
                self.set_fc(FcMode::Offboard, "ENGAGED");
            }
            FcMode::Offboard if !self.fresh(at) => {
                let why = format!(
                    "offboard loss: no MOTORS for {} ms",
                    self.cfg.offboard_loss_ms
                );
                self.set_fc(FcMode::Land, &why);
            }
            FcMode::Offboard => match m.mode {
                Mode::Idle => self.set_fc(FcMode::Hold, "IDLE"),
                Mode::Failsafe => self.set_fc(FcMode::Land, &format!("FAILSAFE, {}", m.reason)),
                Mode::Engaged | Mode::Killed => {}
            },
            _ => {}
        }
    }

    fn pid_volts(&mut self) -> Action {
        let obs = observation(&self.ned(), &self.hold, &self.task);
        self.fc_pid.act(&obs)
    }

    /// One simulator step with the flight controller's decision, the vehicle faults and the
    /// ground.
    pub fn step(&mut self) {
        if matches!(self.fc, FcMode::Landed | FcMode::Crashed) {
            self.k += 1;
            self.samples.push(self.sample([0.0; ACT_DIM], V3::zeros()));
            return;
        }
        self.update_mode();
        let volts = match self.fc {
            FcMode::Hold => self.pid_volts(),
            FcMode::Land => {
                // The set-point sinks at LAND_SPEED to 0.5 m below the ground (z down).
                self.hold.z = (self.hold.z + LAND_SPEED * self.dt).min(0.5);
                self.pid_volts()
            }
            FcMode::Offboard => {
                let control = match (self.last, self.direct) {
                    (Some((m, _)), _) => m.control,
                    (None, Some(d)) => d,
                    (None, None) => [f32::NAN; ACT_DIM],
                };
                self.motors.from_px4(&control)
            }
            _ => [self.v_min; ACT_DIM],
        }
        .map(|u| if u.is_nan() { self.v_min } else { u });
        let step = self.k + 1;
        let dt = self.dt;
        let gust_on = at_step(self.cfg.gust_at_s, dt).is_some_and(|from| {
            step > from && step <= from + (self.cfg.gust_s / dt).round() as u64
        });
        let force = if gust_on {
            flip(&V3::from(self.cfg.gust_force_n))
        } else {
            V3::zeros()
        };
        if gust_on != (self.quad.disturbance.force_world != V3::zeros()) {
            let what = if gust_on {
                format!("gust {:?} N (NED) starts", self.cfg.gust_force_n)
            } else {
                "gust ends".to_string()
            };
            self.event("fault", what, false);
        }
        let mut dist = Disturbance {
            force_world: force,
            ..Disturbance::default()
        };
        if let Some(i) = self.weak_rotor {
            dist.thrust_scale[i] = self.cfg.weak_motor_efficiency;
        }
        self.quad.disturbance = dist;
        let fault = self.quad.step(&volts).err();
        self.k += 1;
        let mut terminated = false;
        if let Some(f) = fault {
            self.set_fc(FcMode::Crashed, &format!("simulator: {f}"));
            self.event("crash", format!("simulator fault: {f}"), true);
            terminated = true;
        } else if self.height() <= 0.0 {
            let s = &mut self.quad.state;
            let speed = s.v.norm();
            s.p.z = -self.cfg.start_height_m;
            s.v = V3::zeros();
            s.omega = V3::zeros();
            s.rotor = [0.0; 4];
            if speed < CRASH_SPEED && matches!(self.fc, FcMode::Land | FcMode::Hold) {
                self.event("touchdown", format!("landed at {speed:.2} m/s"), true);
                self.set_fc(FcMode::Landed, "touchdown");
            } else {
                self.event(
                    "crash",
                    format!("hit the ground at {speed:.2} m/s ({})", self.fc.name()),
                    true,
                );
                self.set_fc(FcMode::Crashed, "hit the ground");
                terminated = true;
            }
        }
        let mut s = self.sample(volts, force);
        s.terminated = terminated;
        self.samples.push(s);
    }

    /// The POSE of the current step (its t_sample_us is the simulated time), with the pose
    /// faults of `[sitl]`.
    pub fn pose(&mut self) -> Pose {
        let dt = self.dt;
        let k = self.k;
        if !self.reset_done && at_step(self.cfg.estimator_reset_at_s, dt).is_some_and(|a| k >= a) {
            self.reset_done = true;
            self.reset_counter = self.reset_counter.wrapping_add(1);
            self.event("fault", "estimator reset (reset_counter + 1)".into(), false);
        }
        let t_us = (k as f64 * dt * 1e6).round() as u64;
        let mut p = Pose::from_state(t_us, self.reset_counter, &self.ned());
        let frozen_now = at_step(self.cfg.frozen_pose_at_s, dt)
            .is_some_and(|a| k >= a && k < a + (self.cfg.frozen_pose_s / dt).round() as u64);
        if frozen_now {
            if self.frozen.is_none() {
                self.frozen = Some(p);
                self.event("fault", "pose frozen".into(), false);
            }
            if let Some(f) = self.frozen {
                p = f;
            }
        } else if self.frozen.take().is_some() {
            self.event("fault", "pose unfrozen".into(), false);
        }
        if !self.nan_done && at_step(self.cfg.nan_pose_at_s, dt).is_some_and(|a| k >= a) {
            self.nan_done = true;
            p.position[0] = f32::NAN;
            self.event("fault", "one NaN pose".into(), false);
        }
        p
    }

    /// The flight so far, for a report.
    pub fn record(&self) -> FlightRecord {
        FlightRecord {
            source: "wac sitl ground truth".into(),
            samples: self.samples.clone(),
            events: self
                .events
                .iter()
                .filter(|e| e.kind != "engaged")
                .map(|e| (e.t, e.detail.clone(), e.alarm))
                .collect(),
            engaged_at: self.engaged_at.map(|k| k as f64 * self.dt),
            target_height: self.cfg.start_height_m,
            dt: self.dt,
            truncated: false,
            damaged: 0,
            recovery_from: self
                .events
                .iter()
                .find(|e| e.detail == "gust ends")
                .map(|e| e.t),
        }
    }
}

/// What the link faults did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct FaultStats {
    /// POSE datagrams handed to the faults.
    pub poses: u64,
    /// POSE datagrams dropped.
    pub dropped_out: u64,
    /// MOTORS datagrams dropped.
    pub dropped_in: u64,
    /// POSE datagrams sent twice.
    pub duplicated: u64,
    /// POSE datagrams sent after the next one.
    pub reordered: u64,
    /// POSE datagrams with a corrupted byte.
    pub corrupted: u64,
}

/// The seeded link faults of `[sitl]`.
#[derive(Debug)]
pub struct LinkFaults {
    rng: Rng,
    drop: f64,
    duplicate: f64,
    reorder: f64,
    corrupt: f64,
    delay_us: u64,
    jitter_us: u64,
    order: u64,
    out: Vec<(u64, u64, Vec<u8>)>,
    held: Option<Vec<u8>>,
    inbox: Vec<(u64, u64, Motors)>,
    /// What they did so far.
    pub stats: FaultStats,
}

impl LinkFaults {
    /// The faults of `[sitl]`, seeded with `sitl.seed`.
    pub fn new(c: &SitlConfig) -> LinkFaults {
        LinkFaults {
            rng: seeding::stream(c.seed, "sitl-link"),
            drop: c.drop_rate,
            duplicate: c.duplicate_rate,
            reorder: c.reorder_rate,
            corrupt: c.corrupt_rate,
            delay_us: (c.delay_ms * 1000.0).round() as u64,
            jitter_us: (c.jitter_ms * 1000.0).round() as u64,
            order: 0,
            out: Vec::with_capacity(64),
            held: None,
            inbox: Vec::with_capacity(64),
            stats: FaultStats::default(),
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.rng.random::<f64>() < p
    }

    fn delay(&mut self) -> u64 {
        let jitter = if self.jitter_us > 0 {
            self.rng.random_range(0..=self.jitter_us)
        } else {
            0
        };
        self.delay_us + jitter
    }

    fn push_out(&mut self, release: u64, bytes: Vec<u8>) {
        self.order += 1;
        self.out.push((release, self.order, bytes));
    }

    /// Hand an outgoing datagram (a POSE) to the faults at `now_us` (wall clock).
    pub fn outgoing(&mut self, now_us: u64, bytes: &[u8]) {
        self.stats.poses += 1;
        if self.chance(self.drop) {
            self.stats.dropped_out += 1;
            return;
        }
        let mut b = bytes.to_vec();
        if self.chance(self.corrupt) && !b.is_empty() {
            let i = self.rng.random_range(0..b.len());
            b[i] ^= self.rng.random_range(1..=255u8);
            self.stats.corrupted += 1;
        }
        let release = now_us + self.delay();
        if self.chance(self.duplicate) {
            self.stats.duplicated += 1;
            let again = now_us + self.delay();
            self.push_out(again.max(release), b.clone());
        }
        if let Some(h) = self.held.take() {
            self.push_out(release, b);
            self.push_out(release, h);
        } else if self.chance(self.reorder) {
            self.stats.reordered += 1;
            self.held = Some(b);
        } else {
            self.push_out(release, b);
        }
    }

    /// The next outgoing datagram due at `now_us`, if any (in release order).
    pub fn due_out(&mut self, now_us: u64) -> Option<Vec<u8>> {
        let i = self
            .out
            .iter()
            .enumerate()
            .filter(|(_, (t, _, _))| *t <= now_us)
            .min_by_key(|(_, (t, o, _))| (*t, *o))
            .map(|(i, _)| i)?;
        Some(self.out.swap_remove(i).2)
    }

    /// An incoming MOTORS arrived at `now_us`: dropped, or held for the delay.
    pub fn incoming(&mut self, now_us: u64, m: Motors) {
        if self.chance(self.drop) {
            self.stats.dropped_in += 1;
            return;
        }
        let release = now_us + self.delay();
        self.order += 1;
        self.inbox.push((release, self.order, m));
    }

    /// The next incoming MOTORS due at `now_us`, if any.
    pub fn due_in(&mut self, now_us: u64) -> Option<Motors> {
        let i = self
            .inbox
            .iter()
            .enumerate()
            .filter(|(_, (t, _, _))| *t <= now_us)
            .min_by_key(|(_, (t, o, _))| (*t, *o))
            .map(|(i, _)| i)?;
        Some(self.inbox.swap_remove(i).2)
    }

    /// The earliest pending release, wall clock, us.
    pub fn next_release(&self) -> Option<u64> {
        self.out
            .iter()
            .map(|x| x.0)
            .chain(self.inbox.iter().map(|x| x.0))
            .min()
    }
}

/// How a [`Sitl`] runs, beyond the configuration.
#[derive(Clone, Debug)]
pub struct SitlOptions {
    /// Report window from the first ENGAGE, s; the run ends when it is over (default
    /// `sitl.report_duration_s`).
    pub window_s: Option<f64>,
    /// End after this much simulated time in any case, s.
    pub max_s: Option<f64>,
    /// Simulated seconds per wall second (1: real time).
    pub pace: f64,
    /// Write the ground truth (MCAP) here.
    pub log: Option<PathBuf>,
    /// The clock (shared with other threads in tests and `wac demo`).
    pub clock: Option<Clock>,
}

impl Default for SitlOptions {
    fn default() -> Self {
        SitlOptions {
            window_s: None,
            max_s: None,
            pace: 1.0,
            log: None,
            clock: None,
        }
    }
}

/// What a run did.
#[derive(Debug)]
pub struct SitlSummary {
    /// The hover report over the ground truth.
    pub report: FlightReport,
    /// The flight controller's mode at the end.
    pub fc_mode: FcMode,
    /// Steps simulated.
    pub steps: u64,
    /// Simulated time of the first ENGAGE, s.
    pub engaged_at_s: Option<f64>,
    /// Every event.
    pub events: Vec<SitlEvent>,
    /// Link counters (MOTORS received, foreign, rejected, stale ...).
    pub counters: Counters,
    /// What the link faults did.
    pub faults: FaultStats,
    /// Steps that ran more than three periods late (the schedule was restarted).
    pub late_steps: u64,
    /// The finished log.
    pub log: Option<LogSummary>,
    /// What the emulated PX4 saw (`--link px4`).
    pub px4: Option<crate::fly::px4::sitl::Px4SitlStats>,
}

pub(crate) struct SitlLog {
    log: BackgroundLog,
    tx: LogSender,
    truth: ChannelId,
    tf: ChannelId,
    events: ChannelId,
    link: ChannelId,
}

impl SitlLog {
    /// Open the ground-truth log at `path` and write `/sitl/info`.
    pub(crate) fn spawn(
        path: &std::path::Path,
        config: &Config,
        opts: &SitlOptions,
        clock: Clock,
    ) -> Result<SitlLog> {
        let log = BackgroundLog::spawn(path, LogOptions::default())?;
        let tx = log.sender();
        let info = tx.add_channel(
            "/sitl/info",
            &JsonSchema::new(
                "wac.SitlInfo",
                json!({"title": "wac.SitlInfo", "type": "object"}),
            ),
        )?;
        let truth = tx.add_channel("/sitl/truth", &mcap_log::vehicle_state_schema())?;
        let tf = tx.add_channel("/tf", &mcap_log::frame_transform_schema())?;
        let events = tx.add_channel("/sitl/events", &event_schema())?;
        let link_ch = tx.add_channel("/sitl/link", &link_schema())?;
        let ns = clock.unix_ns(clock.now_us());
        tx.send_json(
            info,
            ns,
            &json!({
                "timestamp": Time::from_nanos(ns), "dt": config.airframe.control_dt,
                "start_height_m": config.sitl.start_height_m,
                "report_duration_s": opts.window_s.unwrap_or(config.sitl.report_duration_s),
                "pace": opts.pace, "link": config.fly.link.name(),
                "sitl": serde_json::to_value(&config.sitl).unwrap_or_default()
            }),
        );
        Ok(SitlLog {
            log,
            tx,
            truth,
            tf,
            events,
            link: link_ch,
        })
    }

    /// Log the vehicle's last step at `now_us`: its ground truth, new events, and every 100
    /// steps the link's counters (`link`, called then).
    pub(crate) fn step(
        &self,
        clock: &Clock,
        now_us: u64,
        v: &mut SimVehicle,
        link: impl FnOnce(&SimVehicle) -> serde_json::Value,
    ) {
        let l = self;
        let ns = clock.unix_ns(now_us);
        let ts = Time::from_nanos(ns);
        if let Some(s) = v.samples.last() {
            let state = VehicleState {
                timestamp: ts,
                episode: 0,
                step: v.k as usize,
                position: s.pos.into(),
                height: s.height,
                height_error: s.height - v.cfg.start_height_m,
                velocity: s.vel.into(),
                rates: s.rates.into(),
                attitude: Attitude {
                    roll: s.roll.to_degrees(),
                    pitch: s.pitch.to_degrees(),
                    yaw: s.yaw.to_degrees(),
                },
                volts: s.volts,
                force: s.force.into(),
                power: s.power,
                reward: 0.0,
                terminated: s.terminated,
            };
            l.tx.send_json(l.truth, ns, &state);
            let tf = FrameTransform {
                timestamp: ts,
                parent_frame_id: "world".into(),
                child_frame_id: "sitl".into(),
                translation: [s.pos[0], s.pos[1], s.height].into(),
                rotation: Quaternion::from_euler(s.roll, s.pitch, s.yaw),
            };
            l.tx.send_json(l.tf, ns, &tf);
        }
        let fc = v.fc.name();
        for e in v.take_events() {
            l.tx.send_json(
                l.events,
                ns,
                &json!({ "timestamp": ts, "t": e.t, "kind": e.kind, "detail": e.detail,
                         "alarm": e.alarm, "fc_mode": fc }),
            );
        }
        if v.k.is_multiple_of(100) {
            let mut j = link(v);
            if let Some(o) = j.as_object_mut() {
                o.insert("timestamp".into(), json!(ts));
                o.insert("position_ned".into(), json!(xyz(v.ned().p.into())));
            }
            l.tx.send_json(l.link, ns, &j);
        }
    }

    /// Finish the log.
    pub(crate) fn finish(self) -> Result<LogSummary> {
        drop(self.tx);
        self.log.finish()
    }
}

fn event_schema() -> JsonSchema {
    JsonSchema::new(
        "wac.SitlEvent",
        json!({
            "title": "wac.SitlEvent", "type": "object",
            "description": "Flight controller modes, faults, touchdown and crash of wac sitl",
            "properties": {
                "timestamp": { "type": "object", "properties": { "sec": {"type": "integer"}, "nsec": {"type": "integer"} } },
                "t": { "type": "number", "description": "simulated time, s" },
                "kind": { "type": "string" }, "detail": { "type": "string" },
                "alarm": { "type": "boolean" }, "fc_mode": { "type": "string" }
            }
        }),
    )
}

fn link_schema() -> JsonSchema {
    JsonSchema::new(
        "wac.SitlLink",
        json!({
            "title": "wac.SitlLink", "type": "object",
            "description": "Link counters and fault statistics of wac sitl",
            "properties": {
                "rx_motors_ok": {"type": "integer"}, "rx_rejected": {"type": "integer"},
                "rx_foreign": {"type": "integer"}, "rx_stale": {"type": "integer"},
                "tx_ok": {"type": "integer"}, "faults": {"type": "object"}
            }
        }),
    )
}

/// The simulated vehicle on a UDP socket.
pub struct Sitl {
    link: Link,
    fly: SocketAddr,
    vehicle: SimVehicle,
    faults: LinkFaults,
    tx: TxSeq,
    buf: Buf,
    clock: Clock,
    opts: SitlOptions,
    config: Config,
    log: Option<SitlLog>,
}

impl std::fmt::Debug for Sitl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sitl")
            .field("local", &self.link.local_addr())
            .field("fly", &self.fly)
            .finish()
    }
}

impl Sitl {
    /// Bind `sitl.bind` and build the vehicle.
    pub fn new(config: &Config, opts: SitlOptions) -> Result<Sitl> {
        let link = Self::bind(config)?;
        Self::with_link(config, link, opts)
    }

    /// Bind the vehicle's socket (`sitl.bind`): MOTORS only from the IP of `sitl.fly`.
    pub fn bind(config: &Config) -> Result<Link> {
        let s = &config.sitl;
        let forget = config.fly.seq_forget_us();
        Link::bind(s.bind_addr()?, Allow::vehicle(s.fly_addr()?.ip()), forget)
    }

    /// Build on an already bound socket; POSE goes to `sitl.fly`.
    pub fn with_link(config: &Config, link: Link, opts: SitlOptions) -> Result<Sitl> {
        let clock = opts.clock.unwrap_or_default();
        let log = match &opts.log {
            Some(path) => Some(SitlLog::spawn(path, config, &opts, clock)?),
            None => None,
        };
        link.set_wait(None)?;
        Ok(Sitl {
            fly: config.sitl.fly_addr()?,
            link,
            vehicle: SimVehicle::new(config)?,
            faults: LinkFaults::new(&config.sitl),
            tx: TxSeq::new(),
            buf: [0; MAX_DATAGRAM_LEN],
            clock,
            opts,
            config: config.clone(),
            log,
        })
    }

    /// The address bound.
    pub fn local_addr(&self) -> SocketAddr {
        self.link.local_addr()
    }

    /// Send POSE here instead of `sitl.fly` (same IP: MOTORS are accepted from that IP only).
    pub fn set_fly(&mut self, addr: SocketAddr) {
        self.fly = addr;
    }

    /// The simulated vehicle.
    pub fn vehicle(&self) -> &SimVehicle {
        &self.vehicle
    }

    fn log_step(&mut self, now_us: u64) {
        let Some(l) = &self.log else {
            return;
        };
        let c = *self.link.counters();
        let faults = self.faults.stats;
        l.step(&self.clock, now_us, &mut self.vehicle, |_| {
            json!({
                "rx_motors_ok": c.accepted[MsgType::Motors.index()],
                "rx_rejected": c.rx_rejected, "rx_foreign": c.rx_foreign,
                "rx_stale": c.rx_stale, "tx_ok": c.tx_ok, "faults": faults
            })
        });
    }

    fn pump(&mut self, now_us: u64) -> Result<()> {
        loop {
            match self.link.recv(now_us)? {
                Rx::Empty => break,
                Rx::Accepted(Received {
                    message: Message::Motors(m),
                    ..
                }) => self.faults.incoming(now_us, m),
                Rx::Accepted(_) | Rx::Dropped(_) => {}
            }
        }
        while let Some(m) = self.faults.due_in(now_us) {
            self.vehicle.receive(m);
        }
        while let Some(b) = self.faults.due_out(now_us) {
            let _ = self.link.send_raw(&b, self.fly);
        }
        Ok(())
    }

    fn send_pose(&mut self, now_us: u64) -> Result<()> {
        let pose = self.vehicle.pose();
        let seq = self.tx.next(MsgType::Pose);
        let bytes = encode(&Message::Pose(pose), seq, now_us, &mut self.buf);
        self.faults.outgoing(now_us, bytes);
        while let Some(b) = self.faults.due_out(now_us) {
            let _ = self.link.send_raw(&b, self.fly);
        }
        Ok(())
    }

    /// Run: a step and a POSE every `control_dt / pace` of wall time, until the report window
    /// after the first ENGAGE is over, `max_s` of simulated time, or `stop()`.
    pub fn run(mut self, stop: &dyn Fn() -> bool) -> Result<SitlSummary> {
        let dt = self.config.airframe.control_dt;
        let pace = if self.opts.pace > 0.0 {
            self.opts.pace
        } else {
            1.0
        };
        let period_us = ((dt * 1e6) / pace).round().max(1.0) as u64;
        let window_s = self
            .opts
            .window_s
            .unwrap_or(self.config.sitl.report_duration_s);
        let window_steps = (window_s / dt).round() as u64;
        let max_steps = self.opts.max_s.map(|s| (s / dt).round() as u64);
        let mut late_steps = 0u64;
        let mut next_tick = self.clock.now_us();
        let mut first = true;
        let result: Result<()> = loop {
            let now = self.clock.now_us();
            if let Err(e) = self.pump(now) {
                break Err(e);
            }
            if now >= next_tick {
                if !first {
                    self.vehicle.step();
                }
                first = false;
                if let Err(e) = self.send_pose(now) {
                    break Err(e);
                }
                self.log_step(now);
                next_tick += period_us;
                if now > next_tick + 3 * period_us {
                    late_steps += 1;
                    next_tick = now + period_us;
                }
                let k = self.vehicle.steps();
                let window_done = self
                    .vehicle
                    .engaged_at()
                    .is_some_and(|e| k >= e + window_steps);
                if window_done || max_steps.is_some_and(|m| k >= m) {
                    break Ok(());
                }
            }
            if stop() {
                break Ok(());
            }
            let now = self.clock.now_us();
            let mut wake = next_tick;
            if let Some(r) = self.faults.next_release() {
                wake = wake.min(r);
            }
            let wait = wake.saturating_sub(now);
            if wait > 0 {
                // Wake for the next step or release, or earlier when a MOTORS arrives.
                match self.link.recv_within(now, Duration::from_micros(wait)) {
                    Ok(Rx::Accepted(Received {
                        message: Message::Motors(m),
                        ..
                    })) => self.faults.incoming(self.clock.now_us(), m),
                    Ok(_) => {}
                    Err(e) => break Err(e),
                }
            }
        };
        let mut report = FlightReport::new(&self.vehicle.record(), window_s, &self.config);
        report.source = "wac sitl ground truth".into();
        let log = match self.log.take() {
            Some(l) => Some(l.finish()?),
            None => None,
        };
        result?;
        Ok(SitlSummary {
            report,
            fc_mode: self.vehicle.fc_mode(),
            steps: self.vehicle.steps(),
            engaged_at_s: self.vehicle.engaged_at().map(|k| k as f64 * dt),
            events: self.vehicle.events().to_vec(),
            counters: *self.link.counters(),
            faults: self.faults.stats,
            late_steps,
            log,
            px4: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::protocol::Reason;

    fn motors(mode: Mode, control: [f32; 4]) -> Motors {
        Motors {
            t_sample_us: 0,
            pose_seq: 0,
            mode,
            reason: Reason::None,
            control,
        }
    }

    fn hover_u(c: &Config) -> f32 {
        let m = MotorMap::new(&c.airframe).unwrap();
        m.volts_to_unit(c.airframe.hover_command()) as f32
    }

    #[test]
    fn holds_position_at_the_start_height() {
        let c = Config::embedded();
        let mut v = SimVehicle::new(&c).unwrap();
        let p0 = v.pose();
        assert_eq!(p0.position, [0.0, 0.0, -2.0]);
        assert_eq!(p0.q, [1.0, 0.0, 0.0, 0.0]);
        for _ in 0..500 {
            v.step();
        }
        assert_eq!(v.fc_mode(), FcMode::Hold);
        assert!((v.height() - 2.0).abs() < 0.05, "{}", v.height());
        assert!(v.state().p.xy().norm() < 0.05);
        assert_eq!(v.samples().len(), 501);
        assert!(v.engaged_at().is_none());
    }

    #[test]
    fn offboard_then_release_holds_where_it_is() {
        let c = Config::embedded();
        let mut v = SimVehicle::new(&c).unwrap();
        let u = hover_u(&c);
        for _ in 0..50 {
            // Slightly more than hover: climbs.
            v.receive(motors(Mode::Engaged, [u + 0.02; 4]));
            v.step();
        }
        assert_eq!(v.fc_mode(), FcMode::Offboard);
        assert_eq!(v.engaged_at(), Some(0));
        let climbed = v.height();
        assert!(climbed > 2.02, "{climbed}");
        v.receive(motors(Mode::Idle, [f32::NAN; 4]));
        for _ in 0..300 {
            v.step();
        }
        assert_eq!(v.fc_mode(), FcMode::Hold);
        assert!(
            (v.height() - climbed).abs() < 0.3,
            "{} vs {climbed}",
            v.height()
        );
    }

    #[test]
    fn lands_on_failsafe_and_on_offboard_loss() {
        let c = Config::embedded();
        let u = hover_u(&c);
        for failsafe in [true, false] {
            let mut v = SimVehicle::new(&c).unwrap();
            v.receive(motors(Mode::Engaged, [u; 4]));
            v.step();
            assert_eq!(v.fc_mode(), FcMode::Offboard);
            if failsafe {
                v.receive(motors(Mode::Failsafe, [f32::NAN; 4]));
                v.step();
                assert_eq!(v.fc_mode(), FcMode::Land);
            } else {
                // Silence: still offboard for 500 ms, then it lands.
                for _ in 0..49 {
                    v.step();
                }
                assert_eq!(v.fc_mode(), FcMode::Offboard);
                for _ in 0..2 {
                    v.step();
                }
                assert_eq!(v.fc_mode(), FcMode::Land);
            }
            for _ in 0..1500 {
                v.step();
            }
            assert_eq!(v.fc_mode(), FcMode::Landed, "failsafe {failsafe}");
            assert!(v.height().abs() < 1e-9);
            assert!(!v.samples().iter().any(|s| s.terminated));
        }
    }

    #[test]
    fn killed_stops_the_motors_and_it_falls() {
        let c = Config::embedded();
        let mut v = SimVehicle::new(&c).unwrap();
        v.receive(motors(Mode::Killed, [f32::NAN; 4]));
        for _ in 0..200 {
            v.step();
        }
        assert_eq!(v.fc_mode(), FcMode::Crashed);
        assert!(v.samples().iter().any(|s| s.terminated));
        assert!(v.events().iter().any(|e| e.kind == "crash"));
    }

    #[test]
    fn pose_faults_and_gust() {
        let mut c = Config::embedded();
        c.sitl.frozen_pose_at_s = 0.1;
        c.sitl.frozen_pose_s = 0.05;
        c.sitl.nan_pose_at_s = 0.2;
        c.sitl.estimator_reset_at_s = 0.3;
        c.sitl.gust_at_s = 0.4;
        c.sitl.gust_s = 0.1;
        let mut v = SimVehicle::new(&c).unwrap();
        let mut poses = Vec::new();
        for _ in 0..60 {
            poses.push(v.pose());
            v.step();
        }
        // Frozen from step 10 to 14: the same t_sample_us.
        assert_eq!(poses[10].t_sample_us, poses[14].t_sample_us);
        assert!(poses[15].t_sample_us > poses[14].t_sample_us);
        assert!(poses[20].position[0].is_nan() && !poses[21].position[0].is_nan());
        assert_eq!((poses[29].reset_counter, poses[30].reset_counter), (0, 1));
        let gusty = v.samples().iter().filter(|s| s.force[0] != 0.0).count();
        assert_eq!(gusty, 10);
        assert!(v.events().iter().any(|e| e.detail.contains("gust ends")));
    }

    #[test]
    fn link_faults_are_seeded_and_counted() {
        let mut c = Config::embedded().sitl;
        c.drop_rate = 0.1;
        c.duplicate_rate = 0.1;
        c.reorder_rate = 0.1;
        c.corrupt_rate = 0.1;
        c.jitter_ms = 5.0;
        let run = |c: &SitlConfig| {
            let mut f = LinkFaults::new(c);
            let mut got = Vec::new();
            for k in 0..1000u64 {
                f.outgoing(k * 10_000, &k.to_le_bytes());
                while let Some(b) = f.due_out(k * 10_000 + 9_999) {
                    got.push(b);
                }
            }
            (f.stats, got)
        };
        let (s, got) = run(&c);
        assert_eq!(run(&c), (s, got.clone()), "same seed, same faults");
        for n in [s.dropped_out, s.duplicated, s.reordered, s.corrupted] {
            assert!((60..140).contains(&n), "{s:?}");
        }
        let in_order = got.windows(2).filter(|w| w[0] > w[1]).count();
        assert!(in_order > 50, "some arrive out of order");
    }
}
