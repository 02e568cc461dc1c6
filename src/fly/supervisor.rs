//! The mode machine of `wac fly`: modes, ENGAGE checks, every failsafe of WACL v1 and the
//! output shaping, as pure logic (docs/protocol.md §6).
//!
//! ```text
//! IDLE --ENGAGE (checks pass)--> ENGAGED --RELEASE--> IDLE
//! ENGAGED --trigger--> FAILSAFE --RESET--> IDLE
//! any --KILL--> KILLED (latched until the process restarts)
//! ```
//!
//! No sockets and no clocks: every method that depends on time takes `now_us`, the caller's
//! monotonic clock in microseconds, so every rule is unit-tested with explicit timestamps. The
//! runner feeds it each accepted POSE ([`Supervisor::on_pose`]) and COMMAND
//! ([`Supervisor::on_command`]), shapes the policy's output through it
//! ([`Supervisor::shape`]), reports each cycle's duration ([`Supervisor::on_cycle`]), and calls
//! [`Supervisor::tick`] from a timer (at the latest at [`Supervisor::deadline_us`]) so a pose
//! timeout is noticed without a pose arriving. Every method that can change the mode returns
//! the [`Transition`], on which the runner sends MOTORS and STATUS at once. [`Cadence`] is the
//! small timer for the periodic MOTORS repeat and STATUS.

use crate::config::{Config, FlyConfig};
use crate::error::Result;
use crate::fly::link::Counters;
use crate::fly::protocol::{Cmd, Command, Mode, Motors, Pose, Reason, Status};
use crate::frames::{MotorMap, tilt_of_quat};
use crate::sim::V3;
use crate::task::ACT_DIM;

/// NaN controls: what MOTORS carries in every mode but ENGAGED ("stop this motor").
pub const NAN_CONTROLS: [f32; ACT_DIM] = [f32::NAN; ACT_DIM];

/// The thresholds of the mode machine, in the units it computes in (us, rad, m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// Pose timeout, us.
    pub pose_timeout_us: u64,
    /// Unbroken run of fresh valid poses needed to ENGAGE, us.
    pub engage_min_pose_us: u64,
    /// Tilt limit of ENGAGE, rad.
    pub engage_max_tilt: f64,
    /// Tilt of FAILSAFE TILT, rad.
    pub tilt_failsafe: f64,
    /// Tilt of KILLED TILT, rad.
    pub tilt_kill: f64,
    /// Geofence half-width along north and east, m.
    pub fence_xy: f64,
    /// Geofence half-height, m.
    pub fence_z: f64,
    /// Cycles in a row slower than the period before FAILSAFE OVERRUN.
    pub overrun_count: u32,
    /// Control period, us.
    pub control_period_us: u64,
    /// Largest change of a motor command per cycle.
    pub slew_per_cycle: f64,
    /// Largest | |q| - 1 | of a valid pose.
    pub quat_norm_tolerance: f32,
}

impl Thresholds {
    /// From a validated `[fly]` section.
    pub fn new(c: &FlyConfig) -> Thresholds {
        Thresholds {
            pose_timeout_us: c.pose_timeout_us(),
            engage_min_pose_us: c.engage_min_pose_us(),
            engage_max_tilt: c.engage_max_tilt_deg.to_radians(),
            tilt_failsafe: c.tilt_failsafe_deg.to_radians(),
            tilt_kill: c.tilt_kill_deg.to_radians(),
            fence_xy: c.fence_xy_m,
            fence_z: c.fence_z_m,
            overrun_count: c.overrun_count,
            control_period_us: c.control_period_us(),
            slew_per_cycle: c.slew_per_cycle,
            quat_norm_tolerance: c.quat_norm_tolerance as f32,
        }
    }
}

/// A change of mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Transition {
    /// When, caller's clock, us.
    pub at_us: u64,
    /// The mode before.
    pub from: Mode,
    /// The mode after.
    pub to: Mode,
    /// Why (the new STATUS and MOTORS reason).
    pub reason: Reason,
}

/// What a COMMAND did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CommandOutcome {
    /// Carried out (possibly with no change, e.g. KILL while KILLED).
    Applied,
    /// Refused, for this reason (a refused ENGAGE also shows it in STATUS.reason).
    Refused(Reason),
    /// Its parameter is unusable (a non-finite SET_TARGET); nothing changed.
    Invalid,
    /// Not meaningful in this mode (e.g. RELEASE while IDLE, anything but KILL while KILLED);
    /// nothing changed.
    Ignored,
}

/// The result of [`Supervisor::on_command`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CommandResult {
    /// What the command did.
    pub outcome: CommandOutcome,
    /// The change of mode it caused, if any.
    pub transition: Option<Transition>,
}

/// The result of [`Supervisor::shape`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaped {
    /// The controls for MOTORS, PX4 order: in [0, 1] if still ENGAGED, NaN otherwise.
    pub control: [f32; ACT_DIM],
    /// FAILSAFE POLICY_OUTPUT, if the output was non-finite.
    pub transition: Option<Transition>,
}

/// The mode machine, the failsafes and the output shaping of `wac fly`.
#[derive(Clone, Debug)]
pub struct Supervisor {
    th: Thresholds,
    hover_u: f64,
    mode: Mode,
    reason: Reason,
    /// Arrival of the last fresh valid pose, us.
    fresh_at_us: Option<u64>,
    /// t_sample_us of the last valid pose (fresh or not).
    last_t_sample_us: Option<u64>,
    /// Start of the current unbroken run of fresh valid poses, us.
    run_since_us: Option<u64>,
    /// Why the run last started over (the reason of a refused ENGAGE while it is too short).
    run_broken_by: Reason,
    last_reset_counter: Option<u8>,
    /// Position (world, protocol frame) and tilt (rad) of the last valid pose.
    last_position: Option<V3>,
    last_tilt: f64,
    /// Whether the last pose was valid (`None`: no pose yet).
    last_pose_valid: Option<bool>,
    /// The hover target while ENGAGED.
    target: Option<V3>,
    /// The SET_TARGET for the next ENGAGE.
    requested: Option<V3>,
    /// The target of every ENGAGE that no SET_TARGET precedes (`wac fly --target`).
    default_target: Option<V3>,
    last_out: [f64; ACT_DIM],
    overruns: u32,
}

impl Supervisor {
    /// A supervisor in IDLE. `hover_u` is the normalised hover command, from which the slew
    /// limit starts at ENGAGE (the flight controller was hovering the vehicle).
    pub fn new(th: Thresholds, hover_u: f64) -> Supervisor {
        Supervisor {
            th,
            hover_u,
            mode: Mode::Idle,
            reason: Reason::None,
            fresh_at_us: None,
            last_t_sample_us: None,
            run_since_us: None,
            run_broken_by: Reason::PoseTimeout,
            last_reset_counter: None,
            last_position: None,
            last_tilt: f64::NAN,
            last_pose_valid: None,
            target: None,
            requested: None,
            default_target: None,
            last_out: [hover_u; ACT_DIM],
            overruns: 0,
        }
    }

    /// A supervisor for a validated configuration (`[fly]` and the airframe's hover command).
    pub fn for_config(config: &Config) -> Result<Supervisor> {
        let motors = MotorMap::new(&config.airframe)?;
        let hover_u = motors.volts_to_unit(config.airframe.hover_command());
        Ok(Supervisor::new(Thresholds::new(&config.fly), hover_u))
    }

    /// Set the target of every ENGAGE that no SET_TARGET precedes (world, protocol frame,
    /// m; `None`: the position at ENGAGE). Unlike a SET_TARGET it is not used up: it is the
    /// standing target of `wac fly --target`. A non-finite target is refused (returns false).
    pub fn set_default_target(&mut self, target: Option<V3>) -> bool {
        if target.is_some_and(|t| !t.iter().all(|c| c.is_finite())) {
            return false;
        }
        self.default_target = target;
        true
    }

    /// The thresholds in force.
    pub fn thresholds(&self) -> &Thresholds {
        &self.th
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The current reason (of the mode, or of the last refused ENGAGE).
    pub fn reason(&self) -> Reason {
        self.reason
    }

    /// The hover target while ENGAGED (world, protocol frame, m): `Some` exactly when the
    /// policy should fly.
    pub fn engaged_target(&self) -> Option<V3> {
        match self.mode {
            Mode::Engaged => self.target,
            _ => None,
        }
    }

    /// The target STATUS reports: the active one while ENGAGED, else the one the next ENGAGE
    /// would fly to (a SET_TARGET, else the default target), else NaN (the position at
    /// ENGAGE will be used).
    pub fn status_target(&self) -> [f32; 3] {
        let t = match self.mode {
            Mode::Engaged => self.target,
            _ => self.requested.or(self.default_target),
        };
        match t {
            Some(t) => [t.x as f32, t.y as f32, t.z as f32],
            None => [f32::NAN; 3],
        }
    }

    /// When [`Supervisor::tick`] must be called at the latest for the pose timeout to be
    /// noticed on time: the first microsecond at which it is crossed (while ENGAGED).
    pub fn deadline_us(&self) -> Option<u64> {
        match (self.mode, self.fresh_at_us) {
            (Mode::Engaged, Some(t)) => Some(t.saturating_add(self.th.pose_timeout_us + 1)),
            _ => None,
        }
    }

    fn go(&mut self, now_us: u64, to: Mode, reason: Reason) -> Option<Transition> {
        let from = self.mode;
        self.mode = to;
        self.reason = reason;
        if from == Mode::Engaged && to != Mode::Engaged {
            self.target = None;
        }
        (from != to).then_some(Transition {
            at_us: now_us,
            from,
            to,
            reason,
        })
    }

    /// Enter FAILSAFE (or KILLED) from ENGAGED.
    fn trip(&mut self, now_us: u64, to: Mode, reason: Reason) -> Option<Transition> {
        if self.mode == Mode::Engaged {
            self.go(now_us, to, reason)
        } else {
            None
        }
    }

    fn timed_out(&self, now_us: u64) -> bool {
        self.fresh_at_us
            .is_some_and(|t| now_us.saturating_sub(t) > self.th.pose_timeout_us)
    }

    fn break_run(&mut self, why: Reason) {
        self.run_since_us = None;
        self.run_broken_by = why;
    }

    fn outside_fence(&self, p: &V3, target: &V3) -> bool {
        let d = p - target;
        d.x.abs() > self.th.fence_xy || d.y.abs() > self.th.fence_xy || d.z.abs() > self.th.fence_z
    }

    /// An accepted POSE arrived at `now_us`. Updates the pose history and, while ENGAGED,
    /// applies the pose failsafes in this order: timeout crossed before this pose, invalid
    /// pose, estimator reset, tilt kill, tilt failsafe, geofence.
    ///
    /// A valid pose whose `t_sample_us` is not later than the previous valid one's (a frozen
    /// or rewound estimator) is used but is not fresh: it does not restart the pose timer, so
    /// a frozen estimator ends in POSE_TIMEOUT.
    pub fn on_pose(&mut self, now_us: u64, pose: &Pose) -> Option<Transition> {
        if self.mode == Mode::Engaged && self.timed_out(now_us) {
            return self.trip(now_us, Mode::Failsafe, Reason::PoseTimeout);
        }
        let reset = self
            .last_reset_counter
            .is_some_and(|c| c != pose.reset_counter);
        self.last_reset_counter = Some(pose.reset_counter);
        if pose.problem(self.th.quat_norm_tolerance).is_some() {
            self.last_pose_valid = Some(false);
            self.break_run(Reason::PoseInvalid);
            return self.trip(now_us, Mode::Failsafe, Reason::PoseInvalid);
        }
        if reset {
            self.break_run(Reason::EstimatorReset);
        }
        let fresh = self.last_t_sample_us.is_none_or(|t| pose.t_sample_us > t);
        self.last_t_sample_us = Some(pose.t_sample_us);
        if fresh {
            if self.timed_out(now_us) {
                self.break_run(Reason::PoseTimeout);
            }
            if self.run_since_us.is_none() {
                self.run_since_us = Some(now_us);
            }
            self.fresh_at_us = Some(now_us);
        } else {
            self.break_run(Reason::PoseTimeout);
        }
        let s = pose.state();
        let tilt = tilt_of_quat(&s.q);
        self.last_position = Some(s.p);
        self.last_tilt = tilt;
        self.last_pose_valid = Some(true);

        if self.mode != Mode::Engaged {
            return None;
        }
        if reset {
            return self.trip(now_us, Mode::Failsafe, Reason::EstimatorReset);
        }
        if tilt > self.th.tilt_kill {
            return self.trip(now_us, Mode::Killed, Reason::Tilt);
        }
        if tilt > self.th.tilt_failsafe {
            return self.trip(now_us, Mode::Failsafe, Reason::Tilt);
        }
        if let Some(target) = self.target
            && self.outside_fence(&s.p, &target)
        {
            return self.trip(now_us, Mode::Failsafe, Reason::Geofence);
        }
        None
    }

    /// A timer tick at `now_us`: notices a pose timeout while ENGAGED (FAILSAFE POSE_TIMEOUT)
    /// without waiting for a pose, and ends the run of fresh poses otherwise.
    pub fn tick(&mut self, now_us: u64) -> Option<Transition> {
        if !self.timed_out(now_us) {
            return None;
        }
        self.break_run(Reason::PoseTimeout);
        self.trip(now_us, Mode::Failsafe, Reason::PoseTimeout)
    }

    /// The ENGAGE checks at `now_us`: the target it would fly to, or why not. In order:
    /// a fresh valid pose within `pose_timeout_ms` (else POSE_TIMEOUT, or POSE_INVALID if the
    /// last pose was invalid), an unbroken run of fresh valid poses for `engage_min_pose_ms`
    /// (else the reason the run last started over: POSE_TIMEOUT, POSE_INVALID or
    /// ESTIMATOR_RESET), tilt under `engage_max_tilt_deg` (TILT), and the position inside the
    /// geofence around the target it would fly to (GEOFENCE).
    pub fn engage_check(&self, now_us: u64) -> std::result::Result<V3, Reason> {
        let position = match (self.last_pose_valid, self.last_position) {
            (Some(false), _) => return Err(Reason::PoseInvalid),
            (Some(true), Some(p)) => p,
            _ => return Err(Reason::PoseTimeout),
        };
        if self.fresh_at_us.is_none() || self.timed_out(now_us) {
            return Err(Reason::PoseTimeout);
        }
        match self.run_since_us {
            Some(since) if now_us.saturating_sub(since) >= self.th.engage_min_pose_us => {}
            _ => return Err(self.run_broken_by),
        }
        // Written so that a NaN tilt refuses.
        let level = self.last_tilt < self.th.engage_max_tilt;
        if !level {
            return Err(Reason::Tilt);
        }
        let target = self.requested.or(self.default_target).unwrap_or(position);
        if self.outside_fence(&position, &target) {
            return Err(Reason::Geofence);
        }
        Ok(target)
    }

    /// Note why an ENGAGE is pending or was refused by the vehicle (the PX4 link's
    /// [`Reason::Engaging`] and [`Reason::Vehicle`]); only in IDLE, where STATUS.reason says
    /// why the mode is not ENGAGED.
    pub fn set_idle_reason(&mut self, reason: Reason) {
        if self.mode == Mode::Idle {
            self.reason = reason;
        }
    }

    /// The flight controller ended the engagement by itself (a pilot took over, or its own
    /// failsafe): ENGAGED -> IDLE with `reason`. Not a failsafe of `wac fly`: the flight
    /// controller is already in charge.
    pub fn hand_back(&mut self, now_us: u64, reason: Reason) -> Option<Transition> {
        if self.mode == Mode::Engaged {
            self.go(now_us, Mode::Idle, reason)
        } else {
            None
        }
    }

    /// An accepted COMMAND arrived at `now_us`.
    ///
    /// * KILL: KILLED, OPERATOR_KILL, from any mode (while KILLED it changes nothing).
    /// * While KILLED every other command is ignored.
    /// * ENGAGE from IDLE: ENGAGED if [`Supervisor::engage_check`] passes; else refused, the
    ///   mode unchanged and STATUS.reason saying why. From FAILSAFE: refused (RESET first).
    /// * RELEASE from ENGAGED: IDLE. RESET from FAILSAFE: IDLE (from IDLE it clears the reason
    ///   of a refused ENGAGE).
    /// * SET_TARGET: while ENGAGED, moves the target if the vehicle is inside the geofence
    ///   around the new one (else refused, GEOFENCE); otherwise it is kept for the next
    ///   ENGAGE. A non-finite target is invalid.
    pub fn on_command(&mut self, now_us: u64, command: &Command) -> CommandResult {
        let done = |outcome, transition| CommandResult {
            outcome,
            transition,
        };
        if self.mode == Mode::Killed {
            let outcome = match command.cmd {
                Cmd::Kill => CommandOutcome::Applied,
                _ => CommandOutcome::Ignored,
            };
            return done(outcome, None);
        }
        match (command.cmd, self.mode) {
            (Cmd::Kill, _) => {
                let t = self.go(now_us, Mode::Killed, Reason::OperatorKill);
                done(CommandOutcome::Applied, t)
            }
            (Cmd::Engage, Mode::Idle) => match self.engage_check(now_us) {
                Ok(target) => {
                    self.target = Some(target);
                    self.requested = None;
                    self.last_out = [self.hover_u; ACT_DIM];
                    self.overruns = 0;
                    let t = self.go(now_us, Mode::Engaged, Reason::None);
                    done(CommandOutcome::Applied, t)
                }
                Err(why) => {
                    self.reason = why;
                    done(CommandOutcome::Refused(why), None)
                }
            },
            (Cmd::Engage, Mode::Failsafe) => done(CommandOutcome::Refused(self.reason), None),
            (Cmd::Release, Mode::Engaged) => {
                let t = self.go(now_us, Mode::Idle, Reason::None);
                done(CommandOutcome::Applied, t)
            }
            (Cmd::Reset, Mode::Failsafe) | (Cmd::Reset, Mode::Idle) => {
                let t = self.go(now_us, Mode::Idle, Reason::None);
                done(CommandOutcome::Applied, t)
            }
            (Cmd::SetTarget, mode) => {
                let [x, y, z] = command.param.map(f64::from);
                let target = V3::new(x, y, z);
                if !target.iter().all(|c| c.is_finite()) {
                    return done(CommandOutcome::Invalid, None);
                }
                if mode == Mode::Engaged {
                    match self.last_position {
                        Some(p) if !self.outside_fence(&p, &target) => {
                            self.target = Some(target);
                            done(CommandOutcome::Applied, None)
                        }
                        _ => done(CommandOutcome::Refused(Reason::Geofence), None),
                    }
                } else {
                    self.requested = Some(target);
                    done(CommandOutcome::Applied, None)
                }
            }
            _ => done(CommandOutcome::Ignored, None),
        }
    }

    /// Shape the policy's output at `now_us`: `raw` is the normalised motor commands in PX4
    /// order (see [`MotorMap::to_px4`]). A non-finite value trips FAILSAFE POLICY_OUTPUT.
    /// Otherwise each command is clamped to [0, 1], then moved from the last one by at most
    /// `slew_per_cycle`. Outside ENGAGED the controls are NaN.
    pub fn shape(&mut self, now_us: u64, raw: &[f64; ACT_DIM]) -> Shaped {
        if self.mode != Mode::Engaged {
            return Shaped {
                control: NAN_CONTROLS,
                transition: None,
            };
        }
        if raw.iter().any(|u| !u.is_finite()) {
            return Shaped {
                control: NAN_CONTROLS,
                transition: self.trip(now_us, Mode::Failsafe, Reason::PolicyOutput),
            };
        }
        let s = self.th.slew_per_cycle;
        let mut control = NAN_CONTROLS;
        for k in 0..ACT_DIM {
            let u = raw[k].clamp(0.0, 1.0);
            let last = self.last_out[k];
            let out = last + (u - last).clamp(-s, s);
            self.last_out[k] = out;
            control[k] = out as f32;
        }
        Shaped {
            control,
            transition: None,
        }
    }

    /// A control cycle took `cycle_us` (pose arrival to MOTORS sent). `overrun_count` cycles
    /// in a row slower than the control period trip FAILSAFE OVERRUN.
    pub fn on_cycle(&mut self, now_us: u64, cycle_us: u64) -> Option<Transition> {
        if self.mode != Mode::Engaged {
            self.overruns = 0;
            return None;
        }
        if cycle_us > self.th.control_period_us {
            self.overruns += 1;
            if self.overruns >= self.th.overrun_count {
                return self.trip(now_us, Mode::Failsafe, Reason::Overrun);
            }
        } else {
            self.overruns = 0;
        }
        None
    }

    /// The MOTORS message for now: the mode, the reason, the pose it answers (`None`: a
    /// repeat, answering nothing) and `control` while ENGAGED, NaN controls in every other
    /// mode whatever `control` holds.
    pub fn motors(&self, answers: Option<(u64, u32)>, control: &[f32; ACT_DIM]) -> Motors {
        let (t_sample_us, pose_seq) = answers.unwrap_or((0, 0));
        Motors {
            t_sample_us,
            pose_seq,
            mode: self.mode,
            reason: self.reason,
            control: match self.mode {
                Mode::Engaged => *control,
                _ => NAN_CONTROLS,
            },
        }
    }

    /// The STATUS message for now.
    pub fn status(&self, counters: &Counters, last_loop_us: f32) -> Status {
        Status {
            mode: self.mode,
            reason: self.reason,
            rx_pose_ok: counters.rx_pose_ok(),
            rx_rejected: counters.rx_rejected,
            rx_foreign: counters.rx_foreign,
            rx_stale: counters.rx_stale,
            last_cmd_seq: counters.last_cmd_seq,
            last_loop_us,
            target: self.status_target(),
        }
    }
}

/// A periodic deadline on the caller's clock: due when `period_us` has passed since it was
/// last marked (and at once before the first mark).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Cadence {
    period_us: u64,
    last_us: Option<u64>,
}

impl Cadence {
    /// A cadence of `period_us`.
    pub fn new(period_us: u64) -> Cadence {
        Cadence {
            period_us,
            last_us: None,
        }
    }

    /// Whether it is due at `now_us`.
    pub fn due(&self, now_us: u64) -> bool {
        self.next_us().is_none_or(|next| now_us >= next)
    }

    /// The thing was done at `now_us` (sent, for MOTORS and STATUS).
    pub fn mark(&mut self, now_us: u64) {
        self.last_us = Some(now_us);
    }

    /// When it is next due (`None`: now).
    pub fn next_us(&self) -> Option<u64> {
        self.last_us.map(|t| t.saturating_add(self.period_us))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fly::protocol::{VALID_ALL, VALID_ATTITUDE};

    const HOVER_U: f64 = 0.33;
    /// Where the vehicle hovers in these tests (NED, 2 m up).
    const HERE: [f32; 3] = [1.0, 2.0, -2.0];

    fn th() -> Thresholds {
        Thresholds::new(&Config::embedded().fly)
    }

    /// A valid pose at `p`, rolled by `roll_deg`, sampled at `t_sample_us`.
    fn pose(t_sample_us: u64, p: [f32; 3], roll_deg: f64) -> Pose {
        Pose::still(t_sample_us, p, roll_deg)
    }

    fn cmd(cmd: Cmd) -> Command {
        Command {
            cmd,
            param: [0.0; 3],
        }
    }

    fn target(p: [f32; 3]) -> Command {
        Command {
            cmd: Cmd::SetTarget,
            param: p,
        }
    }

    /// Level poses at HERE every 10 ms in [from, to); the pose's t_sample is its arrival.
    fn feed(s: &mut Supervisor, from: u64, to: u64) -> u64 {
        let mut t = from;
        while t < to {
            assert_eq!(s.on_pose(t, &pose(t, HERE, 0.0)), None);
            t += 10_000;
        }
        t
    }

    /// A supervisor that has just engaged at the returned time, 600 ms of poses in.
    fn engaged() -> (Supervisor, u64) {
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 600_000);
        let r = s.on_command(t, &cmd(Cmd::Engage));
        assert_eq!(r.outcome, CommandOutcome::Applied);
        assert_eq!(s.mode(), Mode::Engaged);
        (s, t)
    }

    fn assert_tripped(t: Option<Transition>, to: Mode, reason: Reason) {
        let t = t.expect("a transition");
        assert_eq!((t.from, t.to, t.reason), (Mode::Engaged, to, reason));
    }

    // --- mode transitions ------------------------------------------------------------------

    #[test]
    fn starts_idle_with_nan_motors() {
        let s = Supervisor::new(th(), HOVER_U);
        assert_eq!((s.mode(), s.reason()), (Mode::Idle, Reason::None));
        let m = s.motors(None, &[0.5; 4]);
        assert!(m.control.iter().all(|x| x.is_nan()));
        assert_eq!((m.pose_seq, m.t_sample_us), (0, 0));
        assert!(s.status_target().iter().all(|x| x.is_nan()));
        assert_eq!(s.engaged_target(), None);
    }

    #[test]
    fn idle_to_engaged_holds_the_position_at_engage() {
        let (s, t) = engaged();
        assert_eq!(s.reason(), Reason::None);
        let here = V3::new(1.0, 2.0, -2.0);
        assert_eq!(s.engaged_target(), Some(here));
        assert_eq!(s.status_target(), HERE);
        assert_eq!(s.deadline_us(), Some(t - 10_000 + 50_001));
    }

    #[test]
    fn engage_transition_is_reported() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 600_000);
        let r = s.on_command(t, &cmd(Cmd::Engage));
        assert_eq!(
            r.transition,
            Some(Transition {
                at_us: t,
                from: Mode::Idle,
                to: Mode::Engaged,
                reason: Reason::None
            })
        );
        // A second ENGAGE changes nothing.
        let r = s.on_command(t + 1, &cmd(Cmd::Engage));
        assert_eq!((r.outcome, r.transition), (CommandOutcome::Ignored, None));
    }

    #[test]
    fn engaged_to_idle_on_release() {
        let (mut s, t) = engaged();
        let r = s.on_command(t + 5, &cmd(Cmd::Release));
        assert_eq!(r.outcome, CommandOutcome::Applied);
        let tr = r.transition.unwrap();
        assert_eq!(
            (tr.from, tr.to, tr.reason),
            (Mode::Engaged, Mode::Idle, Reason::None)
        );
        assert_eq!(s.engaged_target(), None);
        assert!(s.motors(None, &[0.5; 4]).control[0].is_nan());
        // RELEASE while IDLE changes nothing.
        assert_eq!(
            s.on_command(t + 6, &cmd(Cmd::Release)).outcome,
            CommandOutcome::Ignored
        );
    }

    #[test]
    fn failsafe_is_latched_until_reset_then_idle() {
        let (mut s, t) = engaged();
        assert_tripped(s.tick(t + 60_000), Mode::Failsafe, Reason::PoseTimeout);
        // Poses come back; nothing but RESET leaves FAILSAFE.
        let t2 = feed(&mut s, t + 70_000, t + 800_000);
        for c in [Cmd::Engage, Cmd::Release] {
            let r = s.on_command(t2, &cmd(c));
            assert_eq!(r.transition, None);
            assert_eq!(
                (s.mode(), s.reason()),
                (Mode::Failsafe, Reason::PoseTimeout)
            );
        }
        assert_eq!(
            s.on_command(t2, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::PoseTimeout)
        );
        assert!(s.motors(None, &[0.5; 4]).control.iter().all(|x| x.is_nan()));
        let r = s.on_command(t2 + 1, &cmd(Cmd::Reset));
        let tr = r.transition.unwrap();
        assert_eq!(
            (tr.from, tr.to, tr.reason),
            (Mode::Failsafe, Mode::Idle, Reason::None)
        );
        // And from IDLE it can engage again.
        assert_eq!(
            s.on_command(t2 + 2, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );
    }

    #[test]
    fn kill_from_every_mode_is_latched() {
        // IDLE, ENGAGED and FAILSAFE all go to KILLED on KILL.
        let mut idle = Supervisor::new(th(), HOVER_U);
        let (mut eng, t) = engaged();
        let (mut fs, _) = engaged();
        assert!(fs.tick(t + 60_000).is_some());
        for (s, from) in [
            (&mut idle, Mode::Idle),
            (&mut eng, Mode::Engaged),
            (&mut fs, Mode::Failsafe),
        ] {
            let r = s.on_command(t + 70_000, &cmd(Cmd::Kill));
            let tr = r.transition.unwrap();
            assert_eq!(
                (tr.from, tr.to, tr.reason),
                (from, Mode::Killed, Reason::OperatorKill)
            );
            // KILLED ignores everything but KILL, and KILL changes nothing.
            let t2 = feed(s, t + 80_000, t + 900_000);
            for c in [Cmd::Engage, Cmd::Release, Cmd::Reset] {
                let r = s.on_command(t2, &cmd(c));
                assert_eq!((r.outcome, r.transition), (CommandOutcome::Ignored, None));
            }
            let r = s.on_command(t2, &target([0.0; 3]));
            assert_eq!(r.outcome, CommandOutcome::Ignored);
            let r = s.on_command(t2, &cmd(Cmd::Kill));
            assert_eq!((r.outcome, r.transition), (CommandOutcome::Applied, None));
            assert_eq!((s.mode(), s.reason()), (Mode::Killed, Reason::OperatorKill));
            assert_eq!(s.tick(t2 + 1_000_000), None);
            assert!(s.motors(None, &[0.5; 4]).control.iter().all(|x| x.is_nan()));
        }
    }

    // --- ENGAGE checks ---------------------------------------------------------------------

    #[test]
    fn engage_refused_without_enough_poses() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let r = s.on_command(0, &cmd(Cmd::Engage));
        assert_eq!(r.outcome, CommandOutcome::Refused(Reason::PoseTimeout));
        assert_eq!((s.mode(), s.reason()), (Mode::Idle, Reason::PoseTimeout));
        // 490 ms of poses is not 500 ms.
        let t = feed(&mut s, 0, 500_000);
        assert_eq!(
            s.on_command(t - 10_000 + 1, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::PoseTimeout)
        );
        assert_eq!(s.mode(), Mode::Idle);
        assert_eq!(
            s.on_command(t - 10_000 + 10_000, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied,
            "exactly 500 ms after the first pose"
        );
    }

    #[test]
    fn engage_refused_after_a_gap_or_when_poses_stopped() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 400_000);
        // A 60 ms gap restarts the run.
        let t = feed(&mut s, t + 50_000, t + 450_000);
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::PoseTimeout)
        );
        let t = feed(&mut s, t, t + 200_000);
        assert_eq!(
            s.on_command(t - 10_000, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );

        // Poses stopped 60 ms ago: refused even though the run was long.
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 1_000_000);
        assert_eq!(
            s.on_command(t + 50_000, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::PoseTimeout)
        );
    }

    #[test]
    fn engage_refused_while_poses_are_invalid() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 1_000_000);
        let mut bad = pose(t, HERE, 0.0);
        bad.valid = VALID_ALL & !VALID_ATTITUDE;
        assert_eq!(s.on_pose(t, &bad), None, "no failsafe while IDLE");
        assert_eq!(
            s.on_command(t + 1, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::PoseInvalid)
        );
        // Valid again, but the run starts over.
        let t2 = feed(&mut s, t + 10_000, t + 100_000);
        assert_eq!(
            s.on_command(t2, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::PoseInvalid)
        );
        assert_eq!(s.reason(), Reason::PoseInvalid);
        // RESET in IDLE clears a refusal reason.
        s.on_command(t2, &cmd(Cmd::Reset));
        assert_eq!((s.mode(), s.reason()), (Mode::Idle, Reason::None));
    }

    #[test]
    fn engage_refused_after_an_estimator_reset() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 1_000_000);
        let mut p = pose(t, HERE, 0.0);
        p.reset_counter = 1;
        assert_eq!(s.on_pose(t, &p), None);
        assert_eq!(
            s.on_command(t + 1, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::EstimatorReset)
        );
        // 500 ms after the reset, it engages.
        let mut k = t + 10_000;
        while k <= t + 500_000 {
            let mut p = pose(k, HERE, 0.0);
            p.reset_counter = 1;
            assert_eq!(s.on_pose(k, &p), None);
            k += 10_000;
        }
        assert_eq!(
            s.on_command(k, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );
    }

    #[test]
    fn engage_refused_when_tilted() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let mut t = 0;
        while t < 600_000 {
            s.on_pose(t, &pose(t, HERE, 10.5));
            t += 10_000;
        }
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::Tilt)
        );
        assert_eq!((s.mode(), s.reason()), (Mode::Idle, Reason::Tilt));
        s.on_pose(t, &pose(t, HERE, 9.5));
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );
    }

    #[test]
    fn engage_refused_outside_the_fence_of_a_set_target() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let t = feed(&mut s, 0, 600_000);
        let far = [HERE[0] + 3.5, HERE[1], HERE[2]];
        assert_eq!(
            s.on_command(t, &target(far)).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(s.status_target(), far);
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::Geofence)
        );
        // A target 1 m below (z down: +1) is inside the 1.5 m fence.
        let near = [HERE[0], HERE[1], HERE[2] + 1.0];
        s.on_command(t, &target(near));
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(s.engaged_target(), Some(V3::new(1.0, 2.0, -1.0)));
    }

    #[test]
    fn default_target_is_used_by_every_engage_until_a_set_target() {
        let mut s = Supervisor::new(th(), HOVER_U);
        let standing = [HERE[0] + 0.5, HERE[1], HERE[2]];
        assert!(s.set_default_target(Some(V3::new(0.5 + 1.0, 2.0, -2.0))));
        assert!(!s.set_default_target(Some(V3::new(f64::NAN, 0.0, 0.0))));
        assert_eq!(s.status_target(), standing);
        let t = feed(&mut s, 0, 600_000);
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(s.engaged_target(), Some(V3::new(1.5, 2.0, -2.0)));
        s.on_command(t, &cmd(Cmd::Release));
        // Still standing after the engagement; a SET_TARGET overrides it once.
        assert_eq!(s.status_target(), standing);
        s.on_command(t, &target(HERE));
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(s.engaged_target(), Some(V3::new(1.0, 2.0, -2.0)));
        s.on_command(t, &cmd(Cmd::Release));
        assert_eq!(s.status_target(), standing);
        // Outside the fence around the standing target: refused.
        assert!(s.set_default_target(Some(V3::new(10.0, 2.0, -2.0))));
        assert_eq!(
            s.on_command(t, &cmd(Cmd::Engage)).outcome,
            CommandOutcome::Refused(Reason::Geofence)
        );
    }

    #[test]
    fn set_target_while_engaged_and_invalid_targets() {
        let (mut s, t) = engaged();
        let moved = [HERE[0] + 1.0, HERE[1] - 1.0, HERE[2]];
        assert_eq!(
            s.on_command(t, &target(moved)).outcome,
            CommandOutcome::Applied
        );
        assert_eq!(s.status_target(), moved);
        let far = [HERE[0], HERE[1] + 4.0, HERE[2]];
        assert_eq!(
            s.on_command(t, &target(far)).outcome,
            CommandOutcome::Refused(Reason::Geofence)
        );
        assert_eq!((s.mode(), s.reason()), (Mode::Engaged, Reason::None));
        assert_eq!(s.status_target(), moved);
        let nan = [f32::NAN, 0.0, 0.0];
        assert_eq!(
            s.on_command(t, &target(nan)).outcome,
            CommandOutcome::Invalid
        );
        // After RELEASE the engagement's target is forgotten.
        s.on_command(t, &cmd(Cmd::Release));
        assert!(s.status_target()[0].is_nan());
    }

    // --- failsafe table, one test per row -------------------------------------------------

    #[test]
    fn failsafe_pose_timeout_noticed_by_the_timer() {
        let (mut s, t) = engaged();
        let last = t - 10_000; // the last pose's arrival
        assert_eq!(s.deadline_us(), Some(last + 50_001));
        assert_eq!(
            s.tick(last + 50_000),
            None,
            "exactly 50 ms is not a timeout"
        );
        assert_eq!(s.mode(), Mode::Engaged);
        let tr = s.tick(last + 50_001);
        assert_tripped(tr, Mode::Failsafe, Reason::PoseTimeout);
        assert_eq!(tr.unwrap().at_us, last + 50_001);
        assert_eq!(s.deadline_us(), None);
        let m = s.motors(None, &[0.5; 4]);
        assert_eq!((m.mode, m.reason), (Mode::Failsafe, Reason::PoseTimeout));
        assert!(m.control.iter().all(|x| x.is_nan()));
    }

    #[test]
    fn failsafe_pose_timeout_noticed_on_a_late_pose() {
        let (mut s, t) = engaged();
        let late = t - 10_000 + 50_001;
        assert_tripped(
            s.on_pose(late, &pose(late, HERE, 0.0)),
            Mode::Failsafe,
            Reason::PoseTimeout,
        );
    }

    #[test]
    fn failsafe_pose_timeout_when_the_estimator_freezes() {
        let (mut s, t) = engaged();
        // New datagrams, but t_sample_us no longer advances: not fresh.
        let frozen = pose(t - 10_000, HERE, 0.0);
        let mut k = t;
        let mut tripped = None;
        while k < t + 100_000 && tripped.is_none() {
            tripped = s.on_pose(k, &frozen).or_else(|| s.tick(k + 5_000));
            k += 10_000;
        }
        assert_tripped(tripped, Mode::Failsafe, Reason::PoseTimeout);
    }

    #[test]
    fn failsafe_invalid_pose() {
        for spoil in [
            |p: &mut Pose| p.valid &= !VALID_ATTITUDE,
            |p: &mut Pose| p.position[2] = f32::NAN,
            |p: &mut Pose| p.velocity[0] = f32::INFINITY,
            |p: &mut Pose| p.q = [0.0; 4],
            |p: &mut Pose| p.frame = 9,
        ] {
            let (mut s, t) = engaged();
            let mut p = pose(t, HERE, 0.0);
            spoil(&mut p);
            assert_tripped(s.on_pose(t, &p), Mode::Failsafe, Reason::PoseInvalid);
        }
    }

    #[test]
    fn failsafe_estimator_reset() {
        let (mut s, t) = engaged();
        let mut p = pose(t, HERE, 0.0);
        p.reset_counter = 1;
        assert_tripped(s.on_pose(t, &p), Mode::Failsafe, Reason::EstimatorReset);
    }

    #[test]
    fn failsafe_tilt() {
        let (mut s, t) = engaged();
        assert_eq!(s.on_pose(t, &pose(t, HERE, 34.0)), None);
        assert_tripped(
            s.on_pose(t + 10_000, &pose(t + 10_000, HERE, 36.0)),
            Mode::Failsafe,
            Reason::Tilt,
        );
    }

    #[test]
    fn kill_on_extreme_tilt() {
        let (mut s, t) = engaged();
        assert_tripped(
            s.on_pose(t, &pose(t, HERE, 61.0)),
            Mode::Killed,
            Reason::Tilt,
        );
        // Latched: RESET does not leave KILLED.
        assert_eq!(
            s.on_command(t + 1, &cmd(Cmd::Reset)).outcome,
            CommandOutcome::Ignored
        );
        assert_eq!(s.mode(), Mode::Killed);
    }

    #[test]
    fn failsafe_geofence() {
        for (offset, inside) in [
            ([2.9, -2.9, 1.4], true),
            ([3.1, 0.0, 0.0], false),
            ([0.0, -3.1, 0.0], false),
            ([0.0, 0.0, 1.6], false),
            ([0.0, 0.0, -1.6], false),
        ] {
            let (mut s, t) = engaged();
            let p = [
                HERE[0] + offset[0],
                HERE[1] + offset[1],
                HERE[2] + offset[2],
            ];
            let tr = s.on_pose(t, &pose(t, p, 0.0));
            if inside {
                assert_eq!(tr, None, "{offset:?}");
            } else {
                assert_tripped(tr, Mode::Failsafe, Reason::Geofence);
            }
        }
    }

    #[test]
    fn failsafe_policy_output() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (mut s, t) = engaged();
            let out = s.shape(t, &[0.3, bad, 0.3, 0.3]);
            assert!(out.control.iter().all(|x| x.is_nan()));
            assert_tripped(out.transition, Mode::Failsafe, Reason::PolicyOutput);
        }
    }

    #[test]
    fn failsafe_overrun() {
        let (mut s, t) = engaged();
        // Two slow cycles, a good one, two slow: not three in a row.
        for cycle in [10_001, 12_000, 10_000, 15_000, 20_000] {
            assert_eq!(s.on_cycle(t, cycle), None);
        }
        assert_tripped(s.on_cycle(t, 10_500), Mode::Failsafe, Reason::Overrun);
    }

    #[test]
    fn operator_kill_while_engaged() {
        let (mut s, t) = engaged();
        let r = s.on_command(t, &cmd(Cmd::Kill));
        assert_tripped(r.transition, Mode::Killed, Reason::OperatorKill);
    }

    // --- output shaping and messages -------------------------------------------------------

    #[test]
    fn output_is_clamped_then_slew_limited_from_hover() {
        let (mut s, t) = engaged();
        let out = s.shape(t, &[1.5, -0.5, 0.4, HOVER_U]);
        // From 0.33: up at most 0.25, down at most 0.25 (clamped to 0 first), 0.4 reached.
        let want = [0.58, 0.08, 0.4, 0.33];
        for (a, b) in out.control.iter().zip(want) {
            assert!((f64::from(*a) - b).abs() < 1e-6, "{:?}", out.control);
        }
        let out = s.shape(t, &[1.5, -0.5, 0.4, HOVER_U]);
        let want = [0.83, 0.0, 0.4, 0.33];
        for (a, b) in out.control.iter().zip(want) {
            assert!((f64::from(*a) - b).abs() < 1e-6, "{:?}", out.control);
        }
        let out = s.shape(t, &[1.5, -0.5, 0.4, HOVER_U]);
        assert_eq!(out.control[0], 1.0);
        let m = s.motors(Some((77, 5)), &out.control);
        assert_eq!((m.t_sample_us, m.pose_seq, m.mode), (77, 5, Mode::Engaged));
        assert_eq!(m.control, out.control);
    }

    #[test]
    fn nan_controls_in_every_non_engaged_mode() {
        let (mut s, t) = engaged();
        s.on_command(t, &cmd(Cmd::Release));
        let out = s.shape(t, &[0.5; 4]);
        assert!(out.control.iter().all(|x| x.is_nan()) && out.transition.is_none());
        for mode_maker in [Cmd::Release, Cmd::Kill] {
            let (mut s, t) = engaged();
            s.on_command(t, &cmd(mode_maker));
            assert!(s.motors(None, &[0.5; 4]).control.iter().all(|x| x.is_nan()));
        }
        let (mut s, t) = engaged();
        s.tick(t + 100_000);
        assert_eq!(s.mode(), Mode::Failsafe);
        assert!(s.shape(t, &[0.5; 4]).control.iter().all(|x| x.is_nan()));
    }

    #[test]
    fn slew_restarts_from_hover_on_each_engage() {
        let (mut s, t) = engaged();
        for _ in 0..4 {
            s.shape(t, &[1.0; 4]);
        }
        s.on_command(t, &cmd(Cmd::Release));
        let t = feed(&mut s, t, t + 20_000);
        s.on_command(t, &cmd(Cmd::Engage));
        let out = s.shape(t, &[1.0; 4]);
        assert!((f64::from(out.control[0]) - (HOVER_U + 0.25)).abs() < 1e-6);
    }

    #[test]
    fn status_carries_mode_counters_and_target() {
        let (s, _) = engaged();
        let c = Counters {
            accepted: [60, 0, 1, 0],
            rx_rejected: 2,
            rx_foreign: 3,
            rx_stale: 4,
            last_cmd_seq: 9,
            tx_ok: 0,
            tx_err: 0,
        };
        let st = s.status(&c, 42.0);
        assert_eq!((st.mode, st.reason), (Mode::Engaged, Reason::None));
        assert_eq!(
            (st.rx_pose_ok, st.rx_rejected, st.rx_foreign, st.rx_stale),
            (60, 2, 3, 4)
        );
        assert_eq!((st.last_cmd_seq, st.last_loop_us), (9, 42.0));
        assert_eq!(st.target, HERE);
    }

    #[test]
    fn cadence_is_due_once_per_period() {
        let mut c = Cadence::new(100_000);
        assert!(c.due(0), "due before the first mark");
        c.mark(5);
        assert!(!c.due(100_004));
        assert!(c.due(100_005));
        assert_eq!(c.next_us(), Some(100_005));
    }

    #[test]
    fn for_config_uses_the_airframe_hover_command() {
        let c = Config::embedded();
        let s = Supervisor::for_config(&c).unwrap();
        let want = (c.airframe.hover_voltage() - 0.1) / 14.9;
        assert!((s.hover_u - want).abs() < 1e-12);
        assert_eq!(s.thresholds().pose_timeout_us, 50_000);
    }
}
