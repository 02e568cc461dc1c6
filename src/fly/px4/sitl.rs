//! `wac sitl --link px4`: PX4's side of the link over the training simulator.
//!
//! [`Px4Emulator`] is PX4's offboard logic as the link meets it (PX4-Autopilot
//! `docs/en/flight_modes/offboard.md`, `commander`), as pure logic on the simulated clock:
//!
//! * the vehicle starts in the air, **armed**, in AUTO_LOITER (position hold by its own PID);
//! * **proof of life**: OffboardControlMode with `direct_actuator` alone; a stream is unbroken
//!   while no gap exceeds `COM_OF_LOSS_T` (`sitl.offboard_loss_ms`); an OffboardControlMode
//!   asking for anything else does not count;
//! * **mode switch**: VehicleCommand DO_SET_MODE (param1 1): main mode 6 (offboard) is
//!   accepted only while armed and after more than a second of unbroken proof of life
//!   (else temporarily rejected); 4/3 AUTO_LOITER (hold) and 3 POSCTL hold position; 4/6
//!   AUTO_LAND and NAV_LAND land; each answered by a VehicleCommandAck;
//! * **disarm**: COMPONENT_ARM_DISARM param1 0 in the air only with param2 21196 (forced):
//!   the motors stop; DO_FLIGHTTERMINATION likewise;
//! * **loss**: in OFFBOARD, no proof of life for `COM_OF_LOSS_T`: `COM_OBL_RC_ACT` = Land
//!   (the value docs/px4.md asks for);
//! * **direct actuators**: ActuatorMotors in OFFBOARD drive the motors (PX4 order, [0, 1],
//!   NaN stopped); PX4 keeps the last set-point when they stop. ActuatorMotors outside OFFBOARD
//!   are ignored and counted ([`Px4Emulator::motors_outside_offboard`]): the link must never
//!   send them.
//!
//! [`Px4Sitl`] runs it on DDS with PX4's topic names, types and QoS (best-effort transient-local
//! writers of `/fmu/out`, best-effort readers of `/fmu/in`), VehicleOdometry every step (NED,
//! UNIX-epoch stamps), VehicleStatus at 5 Hz and on every change, and the `[sitl]` faults that
//! apply to this link: pose faults, vehicle faults, and drops and delays of the odometry (the
//! WACL-only duplicate, reorder and corrupt rates are refused at start).

use std::time::Duration;

use rustdds::mio1::{Events, Interest, Poll, Token};
use serde_json::json;

use crate::config::Config;
use crate::error::{Error, Result};
use crate::fly::clock::Clock;
use crate::fly::flight_report::FlightReport;
use crate::fly::protocol::Pose;
use crate::fly::px4::dds::{Participant, Reader, Writer, px4_in_qos, px4_out_qos};
use crate::fly::px4::msgs::{
    ARMING_STATE_ARMED, ARMING_STATE_DISARMED, ActuatorMotors, FORCE_DISARM_MAGIC, FRAME_NED,
    MAIN_MODE_AUTO, MAIN_MODE_OFFBOARD, MAIN_MODE_POSCTL, MAX_SAMPLE, NAV_STATE_AUTO_LAND,
    NAV_STATE_AUTO_LOITER, NAV_STATE_OFFBOARD, NAV_STATE_POSCTL, NAV_STATE_TERMINATION,
    OffboardControlMode, Px4Msg, RESULT_ACCEPTED, RESULT_DENIED, RESULT_TEMPORARILY_REJECTED,
    RESULT_UNSUPPORTED, SUB_MODE_AUTO_LAND, SUB_MODE_AUTO_LOITER, VEHICLE_CMD_COMPONENT_ARM_DISARM,
    VEHICLE_CMD_DO_FLIGHTTERMINATION, VEHICLE_CMD_DO_SET_MODE, VEHICLE_CMD_NAV_LAND,
    VehicleCommand, VehicleCommandAck, VehicleOdometry, VehicleStatus, nav_state_name,
};
use crate::fly::sitl::{FcMode, LinkFaults, SimVehicle, SitlLog, SitlOptions, SitlSummary};

/// PX4 accepts offboard after more than this much proof of life, us.
pub const PROOF_BEFORE_OFFBOARD_US: u64 = 1_000_000;

/// PX4's offboard rules over a [`SimVehicle`], on the simulated clock (us).
#[derive(Debug)]
pub struct Px4Emulator {
    of_loss_us: u64,
    armed: bool,
    nav_state: u8,
    nav_since_us: u64,
    proof_since_us: Option<u64>,
    proof_last_us: Option<u64>,
    /// ActuatorMotors received outside OFFBOARD (the link must send none).
    pub motors_outside_offboard: u32,
    /// ActuatorMotors applied in OFFBOARD.
    pub motors_applied: u32,
    /// OffboardControlMode received that ask for more than `direct_actuator`.
    pub proof_not_direct: u32,
    /// VehicleCommands received.
    pub commands: u32,
    changed: bool,
}

impl Px4Emulator {
    /// Armed in AUTO_LOITER at time 0; `of_loss_us` is `COM_OF_LOSS_T`.
    pub fn new(of_loss_us: u64) -> Px4Emulator {
        Px4Emulator {
            of_loss_us,
            armed: true,
            nav_state: NAV_STATE_AUTO_LOITER,
            nav_since_us: 0,
            proof_since_us: None,
            proof_last_us: None,
            motors_outside_offboard: 0,
            motors_applied: 0,
            proof_not_direct: 0,
            commands: 0,
            changed: true,
        }
    }

    /// The navigation state.
    pub fn nav_state(&self) -> u8 {
        self.nav_state
    }

    /// Armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Whether the status changed since the last call (a VehicleStatus is due at once).
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    fn proof_fresh(&self, now_us: u64) -> bool {
        self.proof_last_us
            .is_some_and(|t| now_us.saturating_sub(t) <= self.of_loss_us)
    }

    fn set_nav(&mut self, now_us: u64, nav: u8, v: &mut SimVehicle, fc: FcMode, why: &str) {
        if self.nav_state != nav {
            self.nav_state = nav;
            self.nav_since_us = now_us;
            self.changed = true;
        }
        v.command(fc, why);
    }

    /// An OffboardControlMode at `now_us`.
    pub fn on_proof(&mut self, now_us: u64, m: &OffboardControlMode) {
        if !m.is_direct_actuator_only() {
            self.proof_not_direct += 1;
            return;
        }
        if !self.proof_fresh(now_us) {
            self.proof_since_us = Some(now_us);
        }
        self.proof_last_us = Some(now_us);
    }

    /// An ActuatorMotors: applied in OFFBOARD, counted and ignored otherwise.
    pub fn on_motors(&mut self, m: &ActuatorMotors, v: &mut SimVehicle) {
        if self.nav_state == NAV_STATE_OFFBOARD && self.armed {
            self.motors_applied += 1;
            v.direct([m.control[0], m.control[1], m.control[2], m.control[3]]);
        } else {
            self.motors_outside_offboard += 1;
        }
    }

    /// A VehicleCommand at `now_us`: the ack's result.
    pub fn on_command(&mut self, now_us: u64, c: &VehicleCommand, v: &mut SimVehicle) -> u8 {
        self.commands += 1;
        if c.target_system != 1 || c.target_component != 1 {
            return RESULT_DENIED;
        }
        match c.command {
            VEHICLE_CMD_DO_SET_MODE if c.param1 == 1.0 => {
                match (c.param2, c.param3) {
                    (m, _) if m == MAIN_MODE_OFFBOARD => {
                        let proof = self.proof_fresh(now_us)
                            && self.proof_since_us.is_some_and(|t| {
                                now_us.saturating_sub(t) > PROOF_BEFORE_OFFBOARD_US
                            });
                        if !self.armed || !proof {
                            return RESULT_TEMPORARILY_REJECTED;
                        }
                        self.set_nav(
                            now_us,
                            NAV_STATE_OFFBOARD,
                            v,
                            FcMode::Offboard,
                            "DO_SET_MODE offboard",
                        );
                    }
                    (m, s) if m == MAIN_MODE_AUTO && s == SUB_MODE_AUTO_LOITER => {
                        self.set_nav(
                            now_us,
                            NAV_STATE_AUTO_LOITER,
                            v,
                            FcMode::Hold,
                            "DO_SET_MODE hold",
                        );
                    }
                    (m, s) if m == MAIN_MODE_AUTO && s == SUB_MODE_AUTO_LAND => {
                        self.set_nav(
                            now_us,
                            NAV_STATE_AUTO_LAND,
                            v,
                            FcMode::Land,
                            "DO_SET_MODE land",
                        );
                    }
                    (m, _) if m == MAIN_MODE_POSCTL => {
                        self.set_nav(
                            now_us,
                            NAV_STATE_POSCTL,
                            v,
                            FcMode::Hold,
                            "DO_SET_MODE position",
                        );
                    }
                    _ => return RESULT_UNSUPPORTED,
                }
                RESULT_ACCEPTED
            }
            VEHICLE_CMD_NAV_LAND => {
                self.set_nav(now_us, NAV_STATE_AUTO_LAND, v, FcMode::Land, "NAV_LAND");
                RESULT_ACCEPTED
            }
            VEHICLE_CMD_COMPONENT_ARM_DISARM if c.param1 == 0.0 => {
                let on_ground = matches!(v.fc_mode(), FcMode::Landed);
                if c.param2 != FORCE_DISARM_MAGIC && !on_ground {
                    return RESULT_DENIED;
                }
                self.armed = false;
                self.changed = true;
                v.command(FcMode::Stopped, "disarmed by command");
                RESULT_ACCEPTED
            }
            VEHICLE_CMD_COMPONENT_ARM_DISARM => {
                if self.armed {
                    RESULT_ACCEPTED
                } else {
                    RESULT_DENIED
                }
            }
            VEHICLE_CMD_DO_FLIGHTTERMINATION if c.param1 > 0.5 => {
                self.armed = false;
                self.set_nav(
                    now_us,
                    NAV_STATE_TERMINATION,
                    v,
                    FcMode::Stopped,
                    "flight termination",
                );
                RESULT_ACCEPTED
            }
            _ => RESULT_UNSUPPORTED,
        }
    }

    /// After a step at `now_us`: offboard loss, and what the vehicle did by itself (landed,
    /// crashed: disarmed).
    pub fn after_step(&mut self, now_us: u64, v: &mut SimVehicle) {
        if self.nav_state == NAV_STATE_OFFBOARD && !self.proof_fresh(now_us) {
            let why = format!(
                "offboard loss: no OffboardControlMode for {} ms (COM_OBL_RC_ACT: land)",
                self.of_loss_us / 1000
            );
            self.set_nav(now_us, NAV_STATE_AUTO_LAND, v, FcMode::Land, &why);
        }
        if self.armed
            && matches!(
                v.fc_mode(),
                FcMode::Landed | FcMode::Crashed | FcMode::Stopped
            )
        {
            self.armed = false;
            self.changed = true;
        }
    }

    /// The VehicleStatus now (`epoch_us`: the stamp).
    pub fn status(&self, epoch_us: u64, epoch_of_sim: impl Fn(u64) -> u64) -> VehicleStatus {
        VehicleStatus {
            timestamp: epoch_us,
            arming_state: if self.armed {
                ARMING_STATE_ARMED
            } else {
                ARMING_STATE_DISARMED
            },
            nav_state_timestamp: epoch_of_sim(self.nav_since_us),
            nav_state_user_intention: self.nav_state,
            nav_state: self.nav_state,
            failsafe: false,
            pre_flight_checks_pass: true,
        }
    }
}

/// The VehicleOdometry of a pose of the simulated vehicle (NED), with UNIX-epoch stamps.
pub fn odometry_of(p: &Pose, timestamp: u64, timestamp_sample: u64) -> VehicleOdometry {
    VehicleOdometry {
        timestamp,
        timestamp_sample,
        pose_frame: FRAME_NED,
        position: p.position,
        q: p.q,
        velocity_frame: FRAME_NED,
        velocity: p.velocity,
        angular_velocity: p.angular_velocity,
        position_variance: p.position_variance,
        orientation_variance: p.orientation_variance,
        velocity_variance: [0.0; 3],
        reset_counter: p.reset_counter,
        quality: 100,
    }
}

struct Endpoints {
    p: Participant,
    odometry: Writer<VehicleOdometry>,
    status: Writer<VehicleStatus>,
    ack: Writer<VehicleCommandAck>,
    proof: Reader<OffboardControlMode>,
    motors: Reader<ActuatorMotors>,
    command: Reader<VehicleCommand>,
    poll: Poll,
}

/// The emulated PX4 and the simulated vehicle on DDS.
pub struct Px4Sitl {
    ep: Endpoints,
    vehicle: SimVehicle,
    px4: Px4Emulator,
    faults: LinkFaults,
    clock: Clock,
    opts: SitlOptions,
    config: Config,
    log: Option<SitlLog>,
    /// UNIX-epoch us of simulated time 0.
    epoch0_us: u64,
    rejected: u32,
}

impl std::fmt::Debug for Px4Sitl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Px4Sitl")
            .field("participant", &self.ep.p)
            .finish()
    }
}

impl Px4Sitl {
    /// Join the DDS domain of `[px4]` as PX4 and build the vehicle. Refuses the WACL-only
    /// link faults.
    pub fn new(config: &Config, opts: SitlOptions) -> Result<Px4Sitl> {
        let s = &config.sitl;
        for (key, v) in [
            ("sitl.duplicate_rate", s.duplicate_rate),
            ("sitl.reorder_rate", s.reorder_rate),
            ("sitl.corrupt_rate", s.corrupt_rate),
        ] {
            if v != 0.0 {
                return Err(Error::Config(format!(
                    "{key} = {v}: applies to WACL datagrams only; with fly.link = \"px4\" it must \
                     be 0 (RTPS drops duplicates and late samples itself; UDP checksums catch \
                     corruption)"
                )));
            }
        }
        let p = Participant::new(&crate::fly::px4::dds_options(&config.px4))?;
        let odometry = p.writer::<VehicleOdometry>(&px4_out_qos())?;
        let status = p.writer::<VehicleStatus>(&px4_out_qos())?;
        let ack = p.writer::<VehicleCommandAck>(&px4_out_qos())?;
        let mut proof = p.reader::<OffboardControlMode>(&px4_in_qos())?;
        let mut motors = p.reader::<ActuatorMotors>(&px4_in_qos())?;
        let mut command = p.reader::<VehicleCommand>(&px4_in_qos())?;
        let poll = Poll::new().map_err(|e| Error::Link(format!("sitl: poll: {e}")))?;
        let reg =
            |r: std::io::Result<()>| r.map_err(|e| Error::Link(format!("sitl: register: {e}")));
        reg(poll
            .registry()
            .register(&mut proof, Token(0), Interest::READABLE))?;
        reg(poll
            .registry()
            .register(&mut motors, Token(1), Interest::READABLE))?;
        reg(poll
            .registry()
            .register(&mut command, Token(2), Interest::READABLE))?;
        let clock = opts.clock.unwrap_or_default();
        let log = match &opts.log {
            Some(path) => Some(SitlLog::spawn(path, config, &opts, clock)?),
            None => None,
        };
        Ok(Px4Sitl {
            ep: Endpoints {
                p,
                odometry,
                status,
                ack,
                proof,
                motors,
                command,
                poll,
            },
            vehicle: SimVehicle::new(config)?,
            px4: Px4Emulator::new(config.sitl.offboard_loss_ms * 1000),
            faults: LinkFaults::new(&config.sitl),
            epoch0_us: clock.unix_ns(clock.now_us()) / 1000,
            clock,
            opts,
            config: config.clone(),
            log,
            rejected: 0,
        })
    }

    /// The simulated vehicle.
    pub fn vehicle(&self) -> &SimVehicle {
        &self.vehicle
    }

    /// The emulated PX4.
    pub fn px4(&self) -> &Px4Emulator {
        &self.px4
    }

    fn sim_us(&self) -> u64 {
        (self.vehicle.time() * 1e6).round() as u64
    }

    fn pump(&mut self) {
        let now = self.sim_us();
        while let Ok(Some(s)) = self.ep.proof.take_next_sample() {
            match s.into_value().0 {
                Ok(m) => self.px4.on_proof(now, &m),
                Err(_) => self.rejected += 1,
            }
        }
        while let Ok(Some(s)) = self.ep.motors.take_next_sample() {
            match s.into_value().0 {
                Ok(m) => self.px4.on_motors(&m, &mut self.vehicle),
                Err(_) => self.rejected += 1,
            }
        }
        while let Ok(Some(s)) = self.ep.command.take_next_sample() {
            let c = match s.into_value().0 {
                Ok(c) => c,
                Err(_) => {
                    self.rejected += 1;
                    continue;
                }
            };
            let result = self.px4.on_command(now, &c, &mut self.vehicle);
            let ack = VehicleCommandAck {
                timestamp: self.clock.unix_ns(self.clock.now_us()) / 1000,
                command: c.command,
                result,
                result_param1: 0,
                result_param2: 0,
                target_system: c.source_system,
                target_component: c.source_component,
                from_external: false,
            };
            let _ = self.ep.ack.write(ack, None);
        }
    }

    fn publish_status(&mut self) {
        let e0 = self.epoch0_us;
        let s = self
            .px4
            .status(self.clock.unix_ns(self.clock.now_us()) / 1000, |t| e0 + t);
        let _ = self.ep.status.write(s, None);
    }

    fn send_odometry(&mut self, now_wall: u64) {
        let pose = self.vehicle.pose();
        let o = odometry_of(
            &pose,
            self.clock.unix_ns(now_wall) / 1000,
            self.epoch0_us + pose.t_sample_us,
        );
        let mut buf = [0u8; MAX_SAMPLE];
        let n = o.encode(&mut buf);
        self.faults.outgoing(now_wall, &buf[..n]);
        self.release(now_wall);
    }

    fn release(&mut self, now_wall: u64) {
        while let Some(b) = self.faults.due_out(now_wall) {
            if let Ok(o) = VehicleOdometry::decode(&b) {
                let _ = self.ep.odometry.write(o, None);
            }
        }
    }

    /// Run: a step and an odometry every `control_dt / pace` of wall time, a status every
    /// 200 ms of simulated time and on every change, until the report window after the first
    /// offboard step is over, `max_s` of simulated time, or `stop()`.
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
        let status_every = (0.2 / dt).round().max(1.0) as u64;
        let mut late_steps = 0u64;
        let mut next_tick = self.clock.now_us();
        let mut first = true;
        let mut events = Events::with_capacity(8);
        loop {
            self.pump();
            let now = self.clock.now_us();
            if now >= next_tick {
                if !first {
                    self.vehicle.step();
                    let t = self.sim_us();
                    self.px4.after_step(t, &mut self.vehicle);
                }
                first = false;
                self.send_odometry(now);
                let k = self.vehicle.steps();
                if self.px4.take_changed() || k.is_multiple_of(status_every) {
                    self.publish_status();
                }
                if let Some(l) = &self.log {
                    let (faults, px4) = (self.faults.stats, &self.px4);
                    let j = json!({
                        "link": "px4", "nav_state": nav_state_name(px4.nav_state()),
                        "armed": px4.armed(), "motors_applied": px4.motors_applied,
                        "motors_outside_offboard": px4.motors_outside_offboard,
                        "commands": px4.commands, "rejected": self.rejected, "faults": faults
                    });
                    l.step(&self.clock, now, &mut self.vehicle, |_| j);
                }
                next_tick += period_us;
                if now > next_tick + 3 * period_us {
                    late_steps += 1;
                    next_tick = now + period_us;
                }
                let window_done = self
                    .vehicle
                    .engaged_at()
                    .is_some_and(|e| k >= e + window_steps);
                if window_done || max_steps.is_some_and(|m| k >= m) {
                    break;
                }
            }
            if stop() {
                break;
            }
            let now = self.clock.now_us();
            let mut wake = next_tick;
            if let Some(r) = self.faults.next_release() {
                wake = wake.min(r);
            }
            self.release(now);
            let wait = wake.saturating_sub(now);
            if wait > 0 {
                let _ = self
                    .ep
                    .poll
                    .poll(&mut events, Some(Duration::from_micros(wait)));
            }
        }
        let mut report = FlightReport::new(&self.vehicle.record(), window_s, &self.config);
        report.source = "wac sitl (PX4 link) ground truth".into();
        let log = match self.log.take() {
            Some(l) => Some(l.finish()?),
            None => None,
        };
        for line in self.ep.p.problems(true) {
            eprintln!("wac sitl: px4: {line}");
        }
        Ok(SitlSummary {
            report,
            fc_mode: self.vehicle.fc_mode(),
            steps: self.vehicle.steps(),
            engaged_at_s: self.vehicle.engaged_at().map(|k| k as f64 * dt),
            events: self.vehicle.events().to_vec(),
            counters: Default::default(),
            faults: self.faults.stats,
            late_steps,
            log,
            px4: Some(Px4SitlStats {
                motors_applied: self.px4.motors_applied,
                motors_outside_offboard: self.px4.motors_outside_offboard,
                proof_not_direct: self.px4.proof_not_direct,
                commands: self.px4.commands,
                rejected: self.rejected,
                nav_state: self.px4.nav_state(),
            }),
        })
    }
}

/// What the emulated PX4 saw (`wac sitl --link px4`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Px4SitlStats {
    /// ActuatorMotors applied in OFFBOARD.
    pub motors_applied: u32,
    /// ActuatorMotors received outside OFFBOARD (must be 0).
    pub motors_outside_offboard: u32,
    /// OffboardControlMode asking for more than `direct_actuator`.
    pub proof_not_direct: u32,
    /// VehicleCommands received.
    pub commands: u32,
    /// Samples that could not be read.
    pub rejected: u32,
    /// The nav_state at the end.
    pub nav_state: u8,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::px4::msgs::NAV_STATE_AUTO_LOITER;

    fn cmd(c: u32, p1: f32, p2: f32, p3: f32) -> VehicleCommand {
        VehicleCommand::new(0, c, p1, p2, p3)
    }

    fn offboard() -> VehicleCommand {
        cmd(VEHICLE_CMD_DO_SET_MODE, 1.0, MAIN_MODE_OFFBOARD, 0.0)
    }

    #[test]
    fn offboard_needs_more_than_a_second_of_proof_of_life() {
        let c = Config::embedded();
        let mut v = SimVehicle::new(&c).unwrap();
        let mut px4 = Px4Emulator::new(500_000);
        assert_eq!(
            (px4.nav_state(), px4.armed()),
            (NAV_STATE_AUTO_LOITER, true)
        );
        assert_eq!(
            px4.on_command(0, &offboard(), &mut v),
            RESULT_TEMPORARILY_REJECTED
        );
        let proof = OffboardControlMode::direct_actuator(0);
        let mut t = 0;
        while t <= 1_000_000 {
            px4.on_proof(t, &proof);
            t += 100_000;
        }
        assert_eq!(
            px4.on_command(1_000_000, &offboard(), &mut v),
            RESULT_TEMPORARILY_REJECTED,
            "exactly one second is not more"
        );
        px4.on_proof(1_050_000, &proof);
        assert_eq!(
            px4.on_command(1_050_000, &offboard(), &mut v),
            RESULT_ACCEPTED
        );
        assert_eq!(px4.nav_state(), NAV_STATE_OFFBOARD);
        assert_eq!(v.fc_mode(), FcMode::Offboard);
        // A proof of life that asks for position control does not count.
        let mut pos = proof;
        pos.position = true;
        px4.on_proof(1_060_000, &pos);
        assert_eq!(px4.proof_not_direct, 1);
    }

    #[test]
    fn motors_apply_only_in_offboard_and_loss_lands() {
        let c = Config::embedded();
        let mut v = SimVehicle::new(&c).unwrap();
        let mut px4 = Px4Emulator::new(500_000);
        let m = ActuatorMotors::quad(0, 0, &[0.3; 4]);
        px4.on_motors(&m, &mut v);
        assert_eq!((px4.motors_outside_offboard, px4.motors_applied), (1, 0));
        let proof = OffboardControlMode::direct_actuator(0);
        for k in 0..12 {
            px4.on_proof(k * 100_000, &proof);
        }
        px4.on_command(1_100_000, &offboard(), &mut v);
        px4.on_motors(&m, &mut v);
        assert_eq!(px4.motors_applied, 1);
        px4.after_step(1_600_000, &mut v);
        assert_eq!(px4.nav_state(), NAV_STATE_OFFBOARD, "500 ms is not a loss");
        px4.after_step(1_600_001, &mut v);
        assert_eq!(px4.nav_state(), NAV_STATE_AUTO_LAND);
        assert_eq!(v.fc_mode(), FcMode::Land);
    }

    #[test]
    fn mode_commands_and_forced_disarm() {
        let c = Config::embedded();
        let mut v = SimVehicle::new(&c).unwrap();
        let mut px4 = Px4Emulator::new(500_000);
        let land = cmd(
            VEHICLE_CMD_DO_SET_MODE,
            1.0,
            MAIN_MODE_AUTO,
            SUB_MODE_AUTO_LAND,
        );
        assert_eq!(px4.on_command(0, &land, &mut v), RESULT_ACCEPTED);
        assert_eq!(px4.nav_state(), NAV_STATE_AUTO_LAND);
        let hold = cmd(
            VEHICLE_CMD_DO_SET_MODE,
            1.0,
            MAIN_MODE_AUTO,
            SUB_MODE_AUTO_LOITER,
        );
        assert_eq!(px4.on_command(0, &hold, &mut v), RESULT_ACCEPTED);
        assert_eq!(
            (px4.nav_state(), v.fc_mode()),
            (NAV_STATE_AUTO_LOITER, FcMode::Hold)
        );
        let soft = cmd(VEHICLE_CMD_COMPONENT_ARM_DISARM, 0.0, 0.0, 0.0);
        assert_eq!(
            px4.on_command(0, &soft, &mut v),
            RESULT_DENIED,
            "not in the air"
        );
        let forced = cmd(
            VEHICLE_CMD_COMPONENT_ARM_DISARM,
            0.0,
            FORCE_DISARM_MAGIC,
            0.0,
        );
        assert_eq!(px4.on_command(0, &forced, &mut v), RESULT_ACCEPTED);
        assert!(!px4.armed());
        assert_eq!(v.fc_mode(), FcMode::Stopped);
        let mut other = hold;
        other.target_system = 2;
        assert_eq!(px4.on_command(0, &other, &mut v), RESULT_DENIED);
        assert_eq!(
            px4.on_command(0, &cmd(12345, 0.0, 0.0, 0.0), &mut v),
            RESULT_UNSUPPORTED
        );
    }
}
