//! The cascaded hover PID (docs/method.md §5.1): the watcher's controller, the baseline, and
//! the flight controller emulated by `wac sitl`.
//!
//! The controller reads only the 16-value observation and its own integrators, so it sees what
//! the actor sees. Its state ([`Integrators`]) is kept apart from its gains ([`Gains`], passed
//! on every call), so a network can supply new gains each step without resetting it. The one
//! evaluation function, [`evaluate`], can also return the derivative of each motor voltage
//! with respect to the seven adjustable gains, for the watcher's optional fine-tuning.

use crate::config::{Config, MotorModel};
use crate::motor::curve_command;
use crate::task::{ACT_DIM, Action, OBS_HEIGHT, OBS_PITCH, OBS_ROLL, Obs};

/// Number of gains a network may adjust: Kp_z, Ki_z, Kd_z, Kp_att, Kd_att, Kp_xy, Kd_xy.
pub const N_ADJUSTABLE: usize = 7;
/// Names of the adjustable gains, in network-output order.
pub const ADJUSTABLE_NAMES: [&str; N_ADJUSTABLE] =
    ["kp_z", "ki_z", "kd_z", "kp_att", "kd_att", "kp_xy", "kd_xy"];

/// Roll sign of each motor in the mixer (raising motors 0 and 1 rolls positive).
const MIX_ROLL: [f64; ACT_DIM] = [1.0, 1.0, -1.0, -1.0];
/// Pitch sign of each motor in the mixer (raising motors 1 and 2 pitches positive).
const MIX_PITCH: [f64; ACT_DIM] = [-1.0, 1.0, 1.0, -1.0];

/// The PID gains, passed on every call: the configuration's type, so `[pid]` and the
/// controller name the eight gains once.
pub use crate::config::PidGains as Gains;

impl Gains {
    /// The adjustable gains as an array, in [`ADJUSTABLE_NAMES`] order.
    pub fn adjustable(&self) -> [f64; N_ADJUSTABLE] {
        [
            self.kp_z,
            self.ki_z,
            self.kd_z,
            self.kp_att,
            self.kd_att,
            self.kp_xy,
            self.kd_xy,
        ]
    }

    /// These gains with each adjustable gain multiplied by `m[j]` (Ki_xy unchanged).
    pub fn scaled(&self, m: &[f64; N_ADJUSTABLE]) -> Gains {
        Gains {
            kp_z: self.kp_z * m[0],
            ki_z: self.ki_z * m[1],
            kd_z: self.kd_z * m[2],
            kp_att: self.kp_att * m[3],
            kd_att: self.kd_att * m[4],
            kp_xy: self.kp_xy * m[5],
            ki_xy: self.ki_xy,
            kd_xy: self.kd_xy * m[6],
        }
    }
}

/// The fixed limits and set-points of the controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// Limit of the commanded pitch and roll, rad.
    pub tilt_max: f64,
    /// Clamp of every integrator, m s.
    pub integral_max: f64,
    /// Floor of cos(roll) cos(pitch) in the tilt compensation.
    pub tilt_comp_floor: f64,
    /// Feed-forward hover command (volts, or throttle u in [0, 1]).
    pub hover_voltage: f64,
    /// A throttle airframe's thrust curve (c0, c1, c2, N) and hover thrust per rotor (N): the
    /// tilt compensation inverts the curve. None: RLSchool's motors, U_h / sqrt(cos cos).
    pub tilt_curve: Option<([f64; 3], f64)>,
    /// Yaw-rate damping, command per rad/s (`pid.kd_yaw`; 0: yaw not controlled).
    pub kd_yaw: f64,
    /// Sign of each rotor's yaw reaction (`airframe.yaw_signs`).
    pub yaw_signs: [f64; ACT_DIM],
    /// Voltage range, V.
    pub v_min: f64,
    /// Voltage range, V.
    pub v_max: f64,
    /// Height set-point, in the observation's `z` channel, m.
    pub target_height: f64,
    /// Control period, s.
    pub dt: f64,
}

impl Limits {
    /// Limits for a validated configuration.
    pub fn new(c: &Config) -> Limits {
        Limits {
            tilt_max: c.pid.tilt_max,
            integral_max: c.pid.integral_max,
            tilt_comp_floor: c.pid.tilt_comp_floor,
            hover_voltage: c.airframe.hover_command(),
            tilt_curve: match c.airframe.motor_model {
                MotorModel::Rlschool => None,
                MotorModel::Throttle => Some((
                    c.airframe.throttle.thrust_curve,
                    c.airframe.mass * c.airframe.gravity / 4.0,
                )),
            },
            kd_yaw: c.pid.kd_yaw,
            yaw_signs: c.airframe.yaw_signs,
            v_min: c.airframe.command_range().0,
            v_max: c.airframe.command_range().1,
            target_height: c.task.target_height,
            dt: c.airframe.control_dt,
        }
    }
}

/// The controller's state: the altitude and the two horizontal integrators (m s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Integrators {
    /// Altitude integrator.
    pub z: f64,
    /// Integrator of the heading-frame forward error.
    pub x: f64,
    /// Integrator of the heading-frame left error.
    pub y: f64,
}

impl Integrators {
    /// As an array (z, x, y), for replay storage.
    pub fn to_array(self) -> [f64; 3] {
        [self.z, self.x, self.y]
    }
    /// From an array (z, x, y).
    pub fn from_array(a: [f64; 3]) -> Self {
        Integrators {
            z: a[0],
            x: a[1],
            y: a[2],
        }
    }
}

/// d(motor volts)/d(adjustable gain), per motor, in [`ADJUSTABLE_NAMES`] order.
pub type GainJacobian = [[f64; N_ADJUSTABLE]; ACT_DIM];

/// One evaluation of the PID: the four voltages and the integrators after this step, from the
/// observation and the integrators before it. If `jac` is given, it receives dU_i/dK_j (zero
/// where a clamp is active).
pub fn evaluate(
    o: &Obs,
    before: &Integrators,
    g: &Gains,
    lim: &Limits,
    jac: Option<&mut GainJacobian>,
) -> (Action, Integrators) {
    let clamp_i = |x: f64| x.clamp(-lim.integral_max, lim.integral_max);
    let (theta, phi) = (o[OBS_PITCH], o[OBS_ROLL]);
    let (st, ct) = theta.sin_cos();
    let (sp, cp) = phi.sin_cos();
    // 1. World vectors p = R b_p and v = R b_v with R = Rz(yaw) Ry(theta) Rx(phi). The horizontal
    //    loop works in the heading frame, Rz(-yaw) R = Ry(theta) Rx(phi), so the heading-frame
    //    vectors are M b with M = Ry Rx (yaw drops out); the vertical component is the world one.
    let m = |b0: f64, b1: f64, b2: f64| -> [f64; 3] {
        [
            ct * b0 + st * sp * b1 + st * cp * b2,
            cp * b1 - sp * b2,
            -st * b0 + ct * sp * b1 + ct * cp * b2,
        ]
    };
    let ph = m(o[3], o[4], o[5]);
    let vh = m(o[0], o[1], o[2]);

    // 2. Altitude loop (volts).
    let e_z = lim.target_height - o[OBS_HEIGHT];
    let i_z = clamp_i(before.z + e_z * lim.dt);
    let u_z = g.kp_z * e_z + g.ki_z * i_z - g.kd_z * vh[2];

    // 3. Horizontal loop in the heading frame: pitch drives forward, roll drives left negatively.
    let (e1, e2) = (-ph[0], -ph[1]);
    let i_x = clamp_i(before.x + e1 * lim.dt);
    let i_y = clamp_i(before.y + e2 * lim.dt);
    let theta_raw = g.kp_xy * e1 + g.ki_xy * i_x - g.kd_xy * vh[0];
    let phi_raw = g.kp_xy * e2 + g.ki_xy * i_y - g.kd_xy * vh[1];
    let theta_d = theta_raw.clamp(-lim.tilt_max, lim.tilt_max);
    let phi_d = -phi_raw.clamp(-lim.tilt_max, lim.tilt_max);

    // 4. Attitude loop (volts); yaw is not controlled.
    let u_phi = -g.kp_att * (phi - phi_d) - g.kd_att * o[9];
    let u_theta = -g.kp_att * (theta - theta_d) - g.kd_att * o[10];

    // 5. Mixer with tilt compensation (the command of hover thrust / cos cos: through the
    //    thrust curve for a throttle airframe), then saturation. Yaw-rate damping if enabled.
    let tilt = (cp * ct).max(lim.tilt_comp_floor);
    let feed = match &lim.tilt_curve {
        None => lim.hover_voltage / tilt.sqrt(),
        Some((curve, t_hover)) => curve_command(curve, t_hover / tilt),
    };
    let base = feed + u_z;
    let u_psi = -lim.kd_yaw * o[11];
    let mut volts = [0.0; ACT_DIM];
    let mut saturated = [false; ACT_DIM];
    for i in 0..ACT_DIM {
        let mut u = base + MIX_ROLL[i] * u_phi + MIX_PITCH[i] * u_theta;
        if lim.kd_yaw != 0.0 {
            // Raise the rotors whose reaction opposes the yaw rate.
            u += lim.yaw_signs[i] * u_psi;
        }
        volts[i] = u.clamp(lim.v_min, lim.v_max);
        saturated[i] = u <= lim.v_min || u >= lim.v_max;
    }

    if let Some(jac) = jac {
        let theta_free = theta_raw.abs() < lim.tilt_max;
        let phi_free = phi_raw.abs() < lim.tilt_max;
        // d theta_d / d(Kp_xy, Kd_xy) and d phi_d / d(Kp_xy, Kd_xy).
        let dth = if theta_free { [e1, -vh[0]] } else { [0.0, 0.0] };
        let dph = if phi_free { [-e2, vh[1]] } else { [0.0, 0.0] };
        for i in 0..ACT_DIM {
            let (sr, sp_) = (MIX_ROLL[i], MIX_PITCH[i]);
            jac[i] = if saturated[i] {
                [0.0; N_ADJUSTABLE]
            } else {
                [
                    e_z,
                    i_z,
                    -vh[2],
                    -sr * (phi - phi_d) - sp_ * (theta - theta_d),
                    -sr * o[9] - sp_ * o[10],
                    g.kp_att * (sr * dph[0] + sp_ * dth[0]),
                    g.kp_att * (sr * dph[1] + sp_ * dth[1]),
                ]
            };
        }
    }
    (
        volts,
        Integrators {
            z: i_z,
            x: i_x,
            y: i_y,
        },
    )
}

/// A PID with its integrators: the stateful controller for a rollout.
#[derive(Clone, Copy, Debug)]
pub struct Pid {
    /// Limits and set-points.
    pub limits: Limits,
    /// Current integrator state.
    pub state: Integrators,
}

impl Pid {
    /// A PID with zero integrators.
    pub fn new(limits: Limits) -> Pid {
        Pid {
            limits,
            state: Integrators::default(),
        }
    }

    /// Zero the integrators (every episode start).
    pub fn reset(&mut self) {
        self.state = Integrators::default();
    }

    /// Motor volts for this observation with these gains; advances the integrators.
    pub fn act(&mut self, o: &Obs, gains: &Gains) -> Action {
        let (u, next) = evaluate(o, &self.state, gains, &self.limits, None);
        self.state = next;
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::sim::V3;
    use crate::task::HoverTask;

    fn setup() -> (Config, Gains, Limits) {
        let c = Config::embedded();
        let g = c.pid.gains;
        let l = Limits::new(&c);
        (c, g, l)
    }

    #[test]
    fn level_at_target_gives_hover_voltage() {
        let (c, g, l) = setup();
        let mut t = HoverTask::new(&c);
        let o = t.reset_with(V3::zeros(), V3::zeros());
        let (u, _) = evaluate(&o, &Integrators::default(), &g, &l, None);
        for x in u {
            assert!((x - c.airframe.hover_voltage()).abs() < 1e-12);
        }
    }

    #[test]
    fn corrections_have_the_right_signs() {
        let (_, g, l) = setup();
        let mut o = [0.0; 16];
        o[8] = -9.8;
        o[15] = 4.0; // 1 m low: all motors up
        let (u, _) = evaluate(&o, &Integrators::default(), &g, &l, None);
        assert!(u.iter().all(|x| *x > l.hover_voltage));
        o[15] = 5.0;
        o[13] = 0.1; // rolled positive: push motors 2, 3 (the -y side) up
        let (u, _) = evaluate(&o, &Integrators::default(), &g, &l, None);
        assert!(u[2] > u[0] && u[3] > u[1]);
        o[13] = 0.0;
        o[3] = 1.0; // 1 m forward of the target: pitch negative (motors 0, 3 up)
        let (u, _) = evaluate(&o, &Integrators::default(), &g, &l, None);
        assert!(u[0] > u[1] && u[3] > u[2]);
    }

    #[test]
    fn gain_jacobian_matches_finite_differences() {
        let (_, g, l) = setup();
        let o = [
            0.3, -0.2, 0.1, 0.4, -0.3, 0.05, -0.5, 0.3, -9.7, 0.2, -0.1, 0.3, 0.04, -0.03, 0.7, 4.6,
        ];
        let before = Integrators {
            z: 0.1,
            x: -0.05,
            y: 0.02,
        };
        let mut jac = [[0.0; N_ADJUSTABLE]; ACT_DIM];
        evaluate(&o, &before, &g, &l, Some(&mut jac));
        let nominal = g.adjustable();
        for j in 0..N_ADJUSTABLE {
            let eps = 1e-6;
            let mut mp = [1.0; N_ADJUSTABLE];
            let mut mm = [1.0; N_ADJUSTABLE];
            mp[j] = 1.0 + eps / nominal[j];
            mm[j] = 1.0 - eps / nominal[j];
            let (up, _) = evaluate(&o, &before, &g.scaled(&mp), &l, None);
            let (um, _) = evaluate(&o, &before, &g.scaled(&mm), &l, None);
            for i in 0..ACT_DIM {
                let fd = (up[i] - um[i]) / (2.0 * eps);
                assert!(
                    (fd - jac[i][j]).abs() < 1e-6,
                    "motor {i} gain {j}: {fd} vs {}",
                    jac[i][j]
                );
            }
        }
    }
}
