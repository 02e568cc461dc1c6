//! The 6-DOF quadrotor simulator, in f64: RLSchool 0.3.1's (docs/model.md §1-§4) and the
//! normalised-throttle airframes of docs/airframes.md.
//!
//! State in, state out, and no randomness of its own: [`substep`] (RLSchool's motors, four
//! voltages) and [`substep_throttle`] (the throttle model of [`crate::motor`], four commands in
//! [0, 1]) are pure functions of the state, the command, the airframe constants and an optional
//! [`Disturbance`]; [`Quadrotor::step`] runs the sub-steps of one control step with the
//! airframe's motor model. The RLSchool quirks are kept on purpose (the general inverse
//! B = R^-1 rather than R^T, a rotation matrix that is never re-orthonormalised, the |r_i|
//! factor in the inflow speed, the electrical-torque yaw model, no gyroscopic term), because
//! parity with the environment the paper trained in requires them. The throttle model shares
//! the rigid-body integration (so the same B, R and sub-step scheme) and adds the gyroscopic
//! term -omega x (J omega), thrust-proportional yaw torque and rotor drag.
//!
//! The hover task, evaluation, `wac sitl` and the benchmarks all step the vehicle through this
//! module.

use nalgebra::{Matrix3, Vector3};

use crate::config::{Airframe, MotorModel};
use crate::motor::{MAX_DELAY_SUBSTEPS, ThrottleConsts};

/// A 3-vector of f64.
pub type V3 = Vector3<f64>;
/// A 3x3 matrix of f64.
pub type M3 = Matrix3<f64>;

/// A hard limit of the simulator was crossed (RLSchool raises an exception instead).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimFault {
    /// |p| beyond the valid zone.
    Range,
    /// |v| beyond the speed limit.
    Speed,
    /// |omega| beyond the rate limit.
    Spin,
    /// R became singular (cannot happen from a sane state).
    Singular,
}

impl std::fmt::Display for SimFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SimFault::Range => "position beyond the valid zone",
            SimFault::Speed => "speed beyond the limit",
            SimFault::Spin => "angular rate beyond the limit",
            SimFault::Singular => "rotation matrix became singular",
        })
    }
}

/// The simulator state (docs/model.md §1).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State {
    /// Position relative to the start point, world frame (z up), m.
    pub p: V3,
    /// Linear velocity, world frame, m/s.
    pub v: V3,
    /// Angular velocity, body frame (FLU), rad/s.
    pub omega: V3,
    /// Body-to-world matrix; integrated as a plain matrix, never re-orthonormalised.
    pub r: M3,
    /// The general inverse of `r`, refreshed after every sub-step (world to body).
    pub b: M3,
    /// Rotor angular speeds, rad/s (signed); for a throttle airframe, the delivered
    /// (lagged) commands d in [0, 1].
    pub rotor: [f64; 4],
    /// Total electrical power of the last sub-step, W (throttle: the ideal induced power).
    pub power: f64,
}

impl State {
    /// At the start point, level, still, rotors stopped.
    pub fn at_rest() -> State {
        State {
            p: V3::zeros(),
            v: V3::zeros(),
            omega: V3::zeros(),
            r: M3::identity(),
            b: M3::identity(),
            rotor: [0.0; 4],
            power: 0.0,
        }
    }

    /// Largest entry of |R^T R - I|: how far R has drifted from a rotation.
    pub fn orthonormality_error(&self) -> f64 {
        (self.r.transpose() * self.r - M3::identity()).abs().max()
    }
}

/// Outside influences on the vehicle; the default is none. Used by evaluation scenarios and
/// `wac sitl` fault injection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disturbance {
    /// External force in the world frame (wind, a push), N.
    pub force_world: V3,
    /// Thrust efficiency of each rotor (1 = nominal; a weak motor is below 1).
    pub thrust_scale: [f64; 4],
}

impl Default for Disturbance {
    fn default() -> Self {
        Disturbance {
            force_world: V3::zeros(),
            thrust_scale: [1.0; 4],
        }
    }
}

impl Disturbance {
    fn is_none(&self) -> bool {
        self.force_world == V3::zeros() && self.thrust_scale == [1.0; 4]
    }
}

/// Constants of the airframe, arranged for the sub-step.
#[derive(Clone, Debug, PartialEq)]
pub struct Consts {
    /// Sub-step h, s.
    pub h: f64,
    /// Sub-steps per control step.
    pub n_sub: usize,
    mass: f64,
    gravity_world: V3,
    inv_inertia: V3,
    drag_force: V3,
    drag_torque: V3,
    cog: V3,
    ct: [f64; 3],
    load_torque: f64,
    rotor_inertia: f64,
    phi: f64,
    phi_over_ra: f64,
    /// Rotor x, y and |r_i| (the inflow factor).
    rotor_xy: [[f64; 3]; 4],
    yaw_signs: [f64; 4],
    /// Voltage clip range, V.
    pub v_min: f64,
    /// Voltage clip range, V.
    pub v_max: f64,
    limit_p: f64,
    limit_v: f64,
    limit_w: f64,
    /// Diagonal of the inertia, kg m^2 (the throttle model's gyroscopic term).
    inertia: V3,
    /// The throttle motor model, if the airframe has it (None: RLSchool's motors).
    pub throttle: Option<ThrottleConsts>,
}

impl Consts {
    /// Arrange a (validated) airframe for the sub-step.
    pub fn new(a: &Airframe) -> Consts {
        let mut rotor_xy = [[0.0; 3]; 4];
        for (dst, r) in rotor_xy.iter_mut().zip(&a.rotor_positions) {
            *dst = [r[0], r[1], (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt()];
        }
        Consts {
            h: a.substep,
            n_sub: a.substeps(),
            mass: a.mass,
            gravity_world: V3::new(0.0, 0.0, -a.gravity),
            inv_inertia: V3::new(1.0 / a.inertia[0], 1.0 / a.inertia[1], 1.0 / a.inertia[2]),
            drag_force: V3::from(a.drag_force),
            drag_torque: V3::from(a.drag_torque),
            cog: V3::from(a.cog_offset),
            ct: a.thrust_coeffs,
            load_torque: a.motor_load_torque,
            rotor_inertia: a.rotor_inertia,
            phi: a.motor_constant,
            phi_over_ra: a.motor_constant / a.armature_resistance,
            rotor_xy,
            yaw_signs: a.yaw_signs,
            v_min: a.voltage_min,
            v_max: a.voltage_max,
            limit_p: a.limit_position,
            limit_v: a.limit_speed,
            limit_w: a.limit_rate,
            inertia: V3::from(a.inertia),
            throttle: match a.motor_model {
                MotorModel::Rlschool => None,
                MotorModel::Throttle => Some(ThrottleConsts::new(&a.throttle, a.substep)),
            },
        }
    }

    /// Control steps of past commands the motor delay reads: ceil(delay / n_sub) for a
    /// throttle airframe, 0 without a delay (and for RLSchool's motors).
    pub fn delay_steps(&self) -> usize {
        self.throttle
            .as_ref()
            .map_or(0, |m| m.delay.div_ceil(self.n_sub.max(1)))
    }
}

/// The skew matrix [u]x, so that [u]x w = u x w.
#[inline]
fn skew(u: &V3) -> M3 {
    M3::new(0.0, -u.z, u.y, u.z, 0.0, -u.x, -u.y, u.x, 0.0)
}

/// One physics sub-step of h seconds (docs/model.md §4), in RLSchool's order.
///
/// `volts` are clipped to the airframe's range with two comparisons, as RLSchool does.
#[must_use = "the sub-step returns the new state"]
#[inline]
pub fn substep(
    s: &State,
    volts: &[f64; 4],
    k: &Consts,
    dist: Option<&Disturbance>,
) -> Result<State, SimFault> {
    let h = k.h;
    // 4.1 rotors: body velocity once, then each rotor with the old speed for the torque and
    // the new speed for the thrust.
    let vb = s.b * s.v;
    let mut rotor = s.rotor;
    let mut thrust_sum = 0.0;
    let mut tau = V3::zeros();
    let mut power = 0.0;
    let mut yaw = 0.0;
    for i in 0..4 {
        let u = volts[i].max(k.v_min).min(k.v_max);
        let m_e = k.phi_over_ra * (u - k.phi * rotor[i]);
        power += (m_e * u / k.phi).abs();
        rotor[i] += h * (m_e - k.load_torque) / k.rotor_inertia;
        let [x, y, norm_r] = k.rotor_xy[i];
        let v1 = vb.z + norm_r * (s.omega.x * y - s.omega.y * x);
        let w = rotor[i];
        let sgn = if v1 > 0.0 { 1.0 } else { -1.0 };
        let mut t = k.ct[0] * w * w + k.ct[1] * w * v1 + k.ct[2] * v1 * v1 * sgn;
        if let Some(d) = dist {
            t *= d.thrust_scale[i];
        }
        thrust_sum += t;
        tau.x += t * y;
        tau.y -= t * x;
        yaw += k.yaw_signs[i] * m_e;
    }
    tau.z += yaw;

    // 4.2 other forces and torques, body frame.
    let speed = s.v.norm();
    let f_drag = -speed * k.drag_force.component_mul(&vb);
    let tau_drag = -s.omega.norm() * k.drag_torque.component_mul(&s.omega);
    let f_grav = k.mass * (s.b * k.gravity_world);
    let tau_grav = k.cog.cross(&f_grav);
    let mut force = f_grav + f_drag;
    force.z += thrust_sum;
    if let Some(d) = dist {
        force += s.b * d.force_world;
    }
    let tau = tau + tau_grav + tau_drag;
    integrate(s, &force, &tau, rotor, power, k)
}

/// The rigid body over one sub-step (docs/model.md §4.3-§4.5), from the body
/// force and torque; shared by both motor models.
#[inline(always)]
fn integrate(
    s: &State,
    force: &V3,
    tau: &V3,
    rotor: [f64; 4],
    power: f64,
    k: &Consts,
) -> Result<State, SimFault> {
    let h = k.h;
    // 4.3 translation, world frame: position with the old velocity, then velocity.
    let a_w = s.r * (force / k.mass);
    let p = s.p + h * s.v + (0.5 * h * h) * a_w;
    let v = s.v + h * a_w;

    // 4.4 rotation: midpoint rate for R, then the rate, then the general inverse.
    let alpha = k.inv_inertia.component_mul(tau);
    let omega_mid = s.omega + (0.5 * h) * alpha;
    let r = s.r + h * (s.r * skew(&omega_mid));
    let omega = s.omega + h * alpha;
    let b = r.try_inverse().ok_or(SimFault::Singular)?;

    // 4.5 hard limits (a NaN is not within any limit, so it faults too).
    let within = |x: f64, limit: f64| x <= limit;
    if !within(p.norm(), k.limit_p) {
        return Err(SimFault::Range);
    }
    if !within(v.norm(), k.limit_v) {
        return Err(SimFault::Speed);
    }
    if !within(omega.norm(), k.limit_w) {
        return Err(SimFault::Spin);
    }
    Ok(State {
        p,
        v,
        omega,
        r,
        b,
        rotor,
        power,
    })
}

/// One physics sub-step of h seconds with the throttle motor model (docs/airframes.md):
/// `cmd` is the command u in [0, 1] of each rotor *after* the motor delay (clipped to [0, 1]
/// by `clamp`, so a NaN passes, as in [`substep`]). Each rotor's delivered command
/// first takes one lag step; thrust, yaw torque, rotor drag and induced power use the new one.
#[must_use = "the sub-step returns the new state"]
#[inline]
pub fn substep_throttle(
    s: &State,
    cmd: &[f64; 4],
    k: &Consts,
    m: &ThrottleConsts,
    dist: Option<&Disturbance>,
) -> Result<State, SimFault> {
    let vb = s.b * s.v;
    let mut rotor = s.rotor;
    let mut thrust_sum = 0.0;
    let mut speed_sum = 0.0;
    let mut tau = V3::zeros();
    let mut power = 0.0;
    let mut yaw = 0.0;
    for i in 0..4 {
        let u = cmd[i].clamp(0.0, 1.0);
        let d = m.lag(rotor[i], u);
        rotor[i] = d;
        let mut t = m.thrust(d);
        if let Some(dist) = dist {
            t *= dist.thrust_scale[i];
        }
        let [x, y, _] = k.rotor_xy[i];
        thrust_sum += t;
        tau.x += t * y;
        tau.y -= t * x;
        yaw += k.yaw_signs[i] * t;
        speed_sum += (m.speed[0] + m.speed[1] * d).abs();
        power += m.power_per_t15 * t * t.sqrt();
    }
    tau.z += m.yaw_torque * yaw;

    // Drag (quadratic as RLSchool's, plus rotor drag), gravity and its torque, body frame.
    let speed = s.v.norm();
    let drag = V3::from(m.rotor_drag);
    let f_drag = -speed * k.drag_force.component_mul(&vb) - speed_sum * drag.component_mul(&vb);
    let tau_drag = -s.omega.norm() * k.drag_torque.component_mul(&s.omega);
    let f_grav = k.mass * (s.b * k.gravity_world);
    let tau_grav = k.cog.cross(&f_grav);
    let mut force = f_grav + f_drag;
    force.z += thrust_sum;
    if let Some(d) = dist {
        force += s.b * d.force_world;
    }
    let gyro = -s.omega.cross(&k.inertia.component_mul(&s.omega));
    let tau = tau + tau_grav + tau_drag + gyro;
    integrate(s, &force, &tau, rotor, power, k)
}

/// Slots of the motor delay line: enough past control steps for the longest delay when a
/// control step is a single sub-step.
const DELAY_SLOTS: usize = MAX_DELAY_SUBSTEPS + 1;

/// The commands of past control steps, for the throttle model's motor delay (no allocation).
#[derive(Clone, Debug, PartialEq)]
struct DelayLine {
    /// `past[head]` is the command of the last control step, `past[head - m + 1]` (mod
    /// `DELAY_SLOTS`) that of m >= 1 steps ago.
    past: [[f64; 4]; DELAY_SLOTS],
    head: usize,
}

impl DelayLine {
    fn new() -> Self {
        DelayLine {
            past: [[0.0; 4]; DELAY_SLOTS],
            head: 0,
        }
    }

    /// The command of `m` >= 1 control steps ago (0 before the episode: motors off).
    #[inline]
    fn ago(&self, m: usize) -> &[f64; 4] {
        &self.past[(self.head + DELAY_SLOTS + 1 - m.clamp(1, DELAY_SLOTS)) % DELAY_SLOTS]
    }

    #[inline]
    fn push(&mut self, cmd: &[f64; 4]) {
        self.head = (self.head + 1) % DELAY_SLOTS;
        self.past[self.head] = *cmd;
    }

    /// The commands of the last `m` control steps, the last first.
    fn last(&self, m: usize) -> Vec<[f64; 4]> {
        (1..=m).map(|k| *self.ago(k)).collect()
    }

    /// A line whose last commands are `past` (the last first, at most `DELAY_SLOTS`), zeros
    /// before them.
    fn with_last(past: &[[f64; 4]]) -> Self {
        let mut line = DelayLine::new();
        for cmd in past.iter().rev() {
            line.push(cmd);
        }
        line
    }
}

/// The command in effect at sub-step `j` of a control step of `n` sub-steps, with a delay of
/// `delay` sub-steps: this step's command once j >= delay, else that of ceil((delay - j) / n)
/// steps ago.
#[inline]
fn delayed<'a>(
    line: &'a DelayLine,
    now: &'a [f64; 4],
    j: usize,
    n: usize,
    delay: usize,
) -> &'a [f64; 4] {
    if j >= delay {
        now
    } else {
        line.ago((delay - j).div_ceil(n))
    }
}

/// The simulated vehicle: constants, state, and the current disturbance.
#[derive(Clone, Debug)]
pub struct Quadrotor {
    /// Arranged airframe constants.
    pub consts: Consts,
    /// Current state.
    pub state: State,
    /// Current outside influence (none by default).
    pub disturbance: Disturbance,
    /// Past commands, for a throttle airframe's motor delay.
    delay_line: DelayLine,
}

impl Quadrotor {
    /// A vehicle at rest at the start point.
    pub fn new(airframe: &Airframe) -> Quadrotor {
        Quadrotor {
            consts: Consts::new(airframe),
            state: State::at_rest(),
            disturbance: Disturbance::default(),
            delay_line: DelayLine::new(),
        }
    }

    /// Reset to the start point, level, rotors stopped, with the given world velocity and
    /// body rates (RLSchool 0.3.2+ reset: B = R = I).
    pub fn reset(&mut self, v0: V3, omega0: V3) {
        self.state = State {
            v: v0,
            omega: omega0,
            ..State::at_rest()
        };
        self.delay_line = DelayLine::new();
    }

    /// The commands of the past control steps the motor delay will still read (the last first,
    /// [`Consts::delay_steps`] of them; none without a delay): with [`Quadrotor::state`], the
    /// whole state of the vehicle, for a checkpoint.
    pub fn motor_delay(&self) -> Vec<[f64; 4]> {
        self.delay_line.last(self.consts.delay_steps())
    }

    /// Put back the commands [`Quadrotor::motor_delay`] gave (resuming from a checkpoint);
    /// refused unless they are as many as this airframe's delay reads.
    pub fn set_motor_delay(&mut self, past: &[[f64; 4]]) -> Result<(), String> {
        let want = self.consts.delay_steps();
        if past.len() != want {
            return Err(format!(
                "{} past motor command(s) given, but the motor delay reads the last {want}",
                past.len()
            ));
        }
        self.delay_line = DelayLine::with_last(past);
        Ok(())
    }

    /// One control step: the sub-steps of `control_dt` with the same motor command (volts for
    /// RLSchool's motors, u in [0, 1] for a throttle airframe, delayed by its motor delay).
    /// On a fault the state is left at the last good sub-step.
    pub fn step(&mut self, volts: &[f64; 4]) -> Result<(), SimFault> {
        let dist = if self.disturbance.is_none() {
            None
        } else {
            Some(&self.disturbance)
        };
        if self.consts.throttle.is_some() {
            return self.step_throttle(volts);
        }
        let mut s = self.state;
        for _ in 0..self.consts.n_sub {
            match substep(&s, volts, &self.consts, dist) {
                Ok(next) => s = next,
                Err(f) => {
                    self.state = s;
                    return Err(f);
                }
            }
        }
        self.state = s;
        Ok(())
    }
}

impl Quadrotor {
    /// [`Quadrotor::step`] of a throttle airframe: the delayed commands through
    /// [`substep_throttle`]. Kept out of line so the RLSchool step compiles as before.
    #[inline(never)]
    fn step_throttle(&mut self, cmd: &[f64; 4]) -> Result<(), SimFault> {
        let Some(m) = &self.consts.throttle else {
            return Ok(());
        };
        let dist = if self.disturbance.is_none() {
            None
        } else {
            Some(&self.disturbance)
        };
        let n = self.consts.n_sub;
        let mut s = self.state;
        let mut result = Ok(());
        for j in 0..n {
            let u = delayed(&self.delay_line, cmd, j, n, m.delay);
            match substep_throttle(&s, u, &self.consts, m, dist) {
                Ok(next) => s = next,
                Err(f) => {
                    result = Err(f);
                    break;
                }
            }
        }
        self.state = s;
        self.delay_line.push(cmd);
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn quad() -> Quadrotor {
        Quadrotor::new(&Config::embedded().airframe)
    }

    #[test]
    fn rotor_speed_matches_closed_form() {
        // w(n) = w_ss (1 - rho^n), rho = 1 - h phi^2 / (R_A J_m), independent of the rest.
        let a = Config::embedded().airframe;
        let rho =
            1.0 - a.substep * a.motor_constant.powi(2) / (a.armature_resistance * a.rotor_inertia);
        assert!((rho - 0.99425157993).abs() < 1e-11);
        for (u, n, want) in [
            (5.0, 1000, 282.337504949),
            (5.0, 10, 15.8662293456),
            (15.0, 1000, 860.492142517),
        ] {
            let mut q = quad();
            for _ in 0..n / 10 {
                q.step(&[u; 4]).unwrap();
            }
            let w_ss = (u - a.motor_load_torque * a.armature_resistance / a.motor_constant)
                / a.motor_constant;
            let closed = w_ss * (1.0 - rho.powi(n));
            for w in q.state.rotor {
                assert!((w - want).abs() < 1e-8, "{w} vs {want}");
                assert!((w - closed).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn inverse_is_kept_exact_while_tumbling() {
        let mut q = quad();
        q.reset(V3::new(0.8, 0.6, -0.4), V3::new(1.5, -2.0, 3.0));
        for _ in 0..300 {
            q.step(&[4.983; 4]).unwrap();
            let br = q.state.b * q.state.r - M3::identity();
            assert!(br.abs().max() < 1e-12);
        }
        // R drifts from orthonormal, as in RLSchool (G7: 1.43e-3).
        let e = q.state.orthonormality_error();
        assert!((e - 1.43e-3).abs() < 0.05e-3, "{e}");
    }

    #[test]
    fn a_vehicle_with_its_state_and_motor_delay_put_back_flies_on_identically() {
        // Iris with a 15-sub-step delay: each control step reads the commands of the two
        // before it.
        let mut b = crate::config::ConfigBuilder::new();
        b.overlay_str(crate::config::AIRFRAMES[1].1, "iris")
            .unwrap();
        b.set("airframe.throttle.delay=0.015").unwrap();
        let airframe = b.build().unwrap().airframe;
        let mut a = Quadrotor::new(&airframe);
        assert_eq!(a.consts.delay_steps(), 2);
        assert_eq!(
            a.motor_delay(),
            [[0.0; 4]; 2],
            "motors off before the episode"
        );
        let cmd = |k: usize| std::array::from_fn(|i| 0.55 + 0.05 * ((k + i) % 3) as f64);
        for k in 0..30 {
            a.step(&cmd(k)).unwrap();
        }
        assert_eq!(a.motor_delay(), [cmd(29), cmd(28)]);
        // A fresh vehicle with the state alone lags the delay line; with it, it is the same.
        let mut state_only = Quadrotor::new(&airframe);
        state_only.state = a.state;
        let mut b = Quadrotor::new(&airframe);
        b.state = a.state;
        b.set_motor_delay(&a.motor_delay()).unwrap();
        assert!(b.set_motor_delay(&[[0.5; 4]]).is_err(), "one command short");
        for k in 30..60 {
            a.step(&cmd(k)).unwrap();
            b.step(&cmd(k)).unwrap();
            state_only.step(&cmd(k)).unwrap();
            assert_eq!(a.state, b.state, "step {k}");
        }
        assert_ne!(a.state, state_only.state);
        // Without a delay there is nothing to keep.
        let q = quad();
        assert_eq!(q.consts.delay_steps(), 0);
        assert!(q.motor_delay().is_empty());
    }

    #[test]
    fn hard_limits_fault_instead_of_panicking() {
        let mut q = quad();
        q.reset(V3::new(150.0, 0.0, 0.0), V3::zeros());
        assert_eq!(q.step(&[5.0; 4]), Err(SimFault::Speed));
        let mut q = quad();
        q.reset(V3::zeros(), V3::new(2000.0, 0.0, 0.0));
        assert_eq!(q.step(&[5.0; 4]), Err(SimFault::Spin));
        let mut q = quad();
        q.state.p = V3::new(1000.0, 0.0, 0.0);
        q.state.v = V3::new(50.0, 0.0, 0.0);
        assert_eq!(q.step(&[5.0; 4]), Err(SimFault::Range));
    }
}
