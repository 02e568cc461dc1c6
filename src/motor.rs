//! The normalised-throttle motor model (`airframe.motor_model = "throttle"`, docs/airframes.md).
//!
//! A flight controller commands each rotor with u in [0, 1] (PX4's ActuatorMotors). Here the
//! rotor's *delivered command* d (its normalised speed: the rotor speed is affine in d,
//! omega = w0 + w1 d rad/s) follows u with a first-order lag whose time constant is
//! `time_constant_up` while d rises and `time_constant_down` while it falls, after an optional
//! pure delay. Per rotor, thrust is T = max(0, c0 + c1 d + c2 d^2) N and the yaw reaction is
//! s_i k_m T N m. The lag is discretised exactly for a command held over a sub-step h:
//! d <- u + (d - u) exp(-h / tau), tau = tau_up if u > d else tau_down.
//!
//! This module holds the parameters ([`ThrottleMotor`], a table of the airframe config), their
//! validation, the derived constants of the sub-step ([`ThrottleConsts`]) and the closed forms
//! the tests and the PID use (steady thrust, the hover command, the inverse thrust curve).
//! The sub-step itself is in [`crate::sim`].

use serde::{Deserialize, Serialize};

/// Air density of the energy term's induced-power model, kg/m^3 (ISA sea level).
pub const AIR_DENSITY: f64 = 1.225;

/// The longest motor delay, in sub-steps (80 ms at the default 1 ms sub-step).
pub const MAX_DELAY_SUBSTEPS: usize = 80;

/// Which motor model drives the rotors.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MotorModel {
    /// RLSchool's DC motor: the command is four voltages (docs/model.md §4).
    Rlschool,
    /// Normalised throttle u in [0, 1] per rotor with a lagged rotor and a thrust curve.
    Throttle,
}

impl MotorModel {
    /// The name as written in configs.
    pub fn name(self) -> &'static str {
        match self {
            MotorModel::Rlschool => "rlschool",
            MotorModel::Throttle => "throttle",
        }
    }
}

/// Parameters of the throttle motor model (`[airframe.throttle]`). Per rotor, SI units; d is
/// the delivered (lagged) command, dimensionless in [0, 1].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrottleMotor {
    /// Thrust curve c0 [N], c1 [N], c2 [N]: T = max(0, c0 + c1 d + c2 d^2) per rotor.
    pub thrust_curve: [f64; 3],
    /// Rotor speed map w0 [rad/s], w1 [rad/s]: omega = w0 + w1 d (used by the rotor drag).
    pub rotor_speed: [f64; 2],
    /// Time constant of the lag while the delivered command rises, s.
    pub time_constant_up: f64,
    /// Time constant of the lag while the delivered command falls, s.
    pub time_constant_down: f64,
    /// Pure delay between the command and the lag, s (a whole number of sub-steps; 0: none).
    pub delay: f64,
    /// Yaw torque per newton of thrust k_m, m: rotor i adds yaw_signs[i] k_m T_i to tau_z.
    pub yaw_torque: f64,
    /// Rotor drag K (body x, y, z), N s/(m rad): F = -(sum_i omega_i) K * (B v), body frame.
    pub rotor_drag: [f64; 3],
    /// Rotor (propeller) radius, m: the energy term's ideal induced power
    /// P_i = T_i^1.5 / sqrt(2 rho pi R^2), rho = 1.225 kg/m^3.
    pub rotor_radius: f64,
}

impl Default for ThrottleMotor {
    /// Neutral values (a 1:1 thrust curve, 20 ms lags); the defaults of `configs/wac.toml`.
    fn default() -> Self {
        ThrottleMotor {
            thrust_curve: [0.0, 0.0, 1.0],
            rotor_speed: [0.0, 1000.0],
            time_constant_up: 0.02,
            time_constant_down: 0.02,
            delay: 0.0,
            yaw_torque: 0.01,
            rotor_drag: [0.0; 3],
            rotor_radius: 0.1,
        }
    }
}

impl ThrottleMotor {
    /// Steady thrust of one rotor at delivered command `d`, N (the curve, floored at 0).
    #[inline]
    pub fn thrust(&self, d: f64) -> f64 {
        curve_thrust(&self.thrust_curve, d)
    }

    /// The command whose steady thrust is `t` N (see [`curve_command`]).
    pub fn command_for_thrust(&self, t: f64) -> f64 {
        curve_command(&self.thrust_curve, t)
    }

    /// The command whose steady thrust holds `mass` kg against `gravity` on `rotors` rotors.
    pub fn hover_command(&self, mass: f64, gravity: f64, rotors: usize) -> f64 {
        self.command_for_thrust(mass * gravity / rotors as f64)
    }

    /// The pure delay in whole sub-steps of `h` seconds.
    pub fn delay_substeps(&self, h: f64) -> usize {
        (self.delay / h).round().max(0.0) as usize
    }

    /// Record every problem of these parameters; `key` is the table's dotted name and `h` the
    /// sub-step, s.
    pub fn problems(&self, key: &str, h: f64) -> Vec<(String, String, String)> {
        let mut out = Vec::new();
        let mut bad = |k: &str, v: String, why: &str| {
            out.push((format!("{key}.{k}"), v, why.to_string()));
        };
        let [c0, c1, c2] = self.thrust_curve;
        if !(c0.is_finite() && c1.is_finite() && c2.is_finite()) {
            bad(
                "thrust_curve",
                format!("{:?}", self.thrust_curve),
                "must be finite",
            );
        } else if !(c1 >= 0.0 && c1 + 2.0 * c2 > 0.0 && c0 + c1 + c2 > c0.max(0.0)) {
            bad(
                "thrust_curve",
                format!("{:?}", self.thrust_curve),
                "must rise on [0, 1]: c1 >= 0 and c1 + 2 c2 > 0 (dT/du > 0 on the range)",
            );
        }
        let [w0, w1] = self.rotor_speed;
        if !(w0.is_finite() && w1.is_finite() && w0 >= 0.0 && w1 > 0.0) {
            bad(
                "rotor_speed",
                format!("{:?}", self.rotor_speed),
                "must be finite with w0 >= 0 and w1 > 0 rad/s",
            );
        }
        for (k, t) in [
            ("time_constant_up", self.time_constant_up),
            ("time_constant_down", self.time_constant_down),
        ] {
            if !(t.is_finite() && t > 0.0) {
                bad(k, t.to_string(), "must be finite and > 0 s");
            }
        }
        let n = self.delay / h;
        if !(self.delay.is_finite() && self.delay >= 0.0) {
            bad("delay", self.delay.to_string(), "must be finite and >= 0 s");
        } else if (n - n.round()).abs() > 1e-9 * n.max(1.0)
            || n.round() as usize > MAX_DELAY_SUBSTEPS
        {
            bad(
                "delay",
                self.delay.to_string(),
                &format!(
                    "must be a whole number of sub-steps ({h} s each), at most {MAX_DELAY_SUBSTEPS}"
                ),
            );
        }
        if !(self.yaw_torque.is_finite() && self.yaw_torque >= 0.0) {
            bad(
                "yaw_torque",
                self.yaw_torque.to_string(),
                "must be finite and >= 0 m",
            );
        }
        if !self.rotor_drag.iter().all(|k| k.is_finite() && *k >= 0.0) {
            bad(
                "rotor_drag",
                format!("{:?}", self.rotor_drag),
                "must be finite and >= 0",
            );
        }
        if !(self.rotor_radius.is_finite() && self.rotor_radius > 0.0) {
            bad(
                "rotor_radius",
                self.rotor_radius.to_string(),
                "must be finite and > 0 m",
            );
        }
        out
    }
}

/// Thrust of the curve `c` = (c0, c1, c2) N at command `d`: max(0, c0 + c1 d + c2 d^2).
#[inline]
pub fn curve_thrust(c: &[f64; 3], d: f64) -> f64 {
    (c[0] + d * (c[1] + d * c[2])).max(0.0)
}

/// The command in [0, 1] whose steady thrust on curve `c` is `t` N: the rising root, clamped
/// (0 below the curve's least thrust, 1 above its most). Requires a curve that rises on
/// [0, 1] (checked by validation).
#[inline]
pub fn curve_command(c: &[f64; 3], t: f64) -> f64 {
    let [c0, c1, c2] = *c;
    if t <= curve_thrust(c, 0.0) {
        return 0.0;
    }
    if t >= curve_thrust(c, 1.0) {
        return 1.0;
    }
    // The root with the rising slope, (-c1 + sqrt(c1^2 - 4 c2 (c0 - t))) / (2 c2), written as
    // 2 (t - c0) / (c1 + sqrt(...)) so that it holds for c2 = 0 and has no cancellation.
    let disc = (c1 * c1 - 4.0 * c2 * (c0 - t)).max(0.0);
    (2.0 * (t - c0) / (c1 + disc.sqrt())).clamp(0.0, 1.0)
}

/// The throttle model arranged for the sub-step of `h` seconds.
#[derive(Clone, Debug, PartialEq)]
pub struct ThrottleConsts {
    /// Thrust curve c0, c1, c2, N.
    pub curve: [f64; 3],
    /// Rotor speed map w0, w1, rad/s.
    pub speed: [f64; 2],
    /// exp(-h / tau_up): the fraction of the gap left after one rising sub-step.
    pub keep_up: f64,
    /// exp(-h / tau_down).
    pub keep_down: f64,
    /// Delay in sub-steps.
    pub delay: usize,
    /// k_m, m.
    pub yaw_torque: f64,
    /// Rotor drag K, N s/(m rad).
    pub rotor_drag: [f64; 3],
    /// 1 / sqrt(2 rho A): ideal induced power per T^1.5, W/N^1.5.
    pub power_per_t15: f64,
}

impl ThrottleConsts {
    /// Arrange validated parameters for a sub-step of `h` seconds.
    pub fn new(m: &ThrottleMotor, h: f64) -> ThrottleConsts {
        let area = std::f64::consts::PI * m.rotor_radius * m.rotor_radius;
        ThrottleConsts {
            curve: m.thrust_curve,
            speed: m.rotor_speed,
            keep_up: (-h / m.time_constant_up).exp(),
            keep_down: (-h / m.time_constant_down).exp(),
            delay: m.delay_substeps(h),
            yaw_torque: m.yaw_torque,
            rotor_drag: m.rotor_drag,
            power_per_t15: 1.0 / (2.0 * AIR_DENSITY * area).sqrt(),
        }
    }

    /// One lag sub-step of a delivered command `d` towards the command `u`.
    #[inline]
    pub fn lag(&self, d: f64, u: f64) -> f64 {
        let keep = if u > d { self.keep_up } else { self.keep_down };
        u + (d - u) * keep
    }

    /// Thrust of one rotor at delivered command `d`, N.
    #[inline]
    pub fn thrust(&self, d: f64) -> f64 {
        let [c0, c1, c2] = self.curve;
        (c0 + d * (c1 + d * c2)).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cf() -> ThrottleMotor {
        // The Crazyflie preset's curve (configs/airframes/crazyflie.toml).
        ThrottleMotor {
            thrust_curve: [5.48456e-4, 0.067673603655, 0.09149268135936375],
            rotor_speed: [380.8359, 2671.54803735],
            time_constant_up: 0.0646555886,
            time_constant_down: 0.0646555886,
            delay: 0.0,
            yaw_torque: 0.005964552,
            rotor_drag: [9.1785e-7, 9.1785e-7, 10.311e-7],
            rotor_radius: 0.0231348,
        }
    }

    #[test]
    fn steady_thrust_and_hover_command_by_hand() {
        let m = cf();
        // T(0.5) = 5.48456e-4 + 0.5 * 0.067673603655 + 0.25 * 0.091492681359 = 0.0572584
        let by_hand = 5.48456e-4 + 0.5 * 0.067673603655 + 0.25 * 0.09149268135936375;
        assert!((m.thrust(0.5) - by_hand).abs() < 1e-15);
        assert!((by_hand - 0.057258428167).abs() < 1e-11);
        // Förster's curve at 16-bit command 37287 gives 0.0686700 N, the hover thrust of 28 g:
        // 0.028 * 9.81 / 4 = 0.068670 N; the hover command is 37286.94 / 65535.
        let u = m.hover_command(0.028, 9.81, 4);
        assert!((u - 37286.935918 / 65535.0).abs() < 1e-8, "{u}");
        assert!((m.thrust(u) - 0.06867).abs() < 1e-12);
        assert_eq!(m.command_for_thrust(0.0), 0.0);
        assert_eq!(m.command_for_thrust(1.0), 1.0);
        // A linear curve inverts exactly.
        let lin = ThrottleMotor {
            thrust_curve: [0.5, 4.0, 0.0],
            ..ThrottleMotor::default()
        };
        assert!((lin.command_for_thrust(2.5) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn lag_is_the_exact_first_order_step_response() {
        let h = 0.001;
        let m = ThrottleMotor {
            time_constant_up: 0.0125,
            time_constant_down: 0.025,
            ..ThrottleMotor::default()
        };
        let k = ThrottleConsts::new(&m, h);
        // Rising from 0 to 0.8: d(t) = 0.8 (1 - exp(-t / 0.0125)).
        let mut d = 0.0;
        for n in 1..=50 {
            d = k.lag(d, 0.8);
            let t = n as f64 * h;
            assert!((d - 0.8 * (1.0 - (-t / 0.0125).exp())).abs() < 1e-14);
        }
        // After 25 ms (two tau_up) 86.47% of the step: 0.8 * (1 - e^-2) = 0.691732.
        let mut d = 0.0;
        for _ in 0..25 {
            d = k.lag(d, 0.8);
        }
        assert!((d - 0.691731773).abs() < 1e-9, "{d}");
        assert!((k.keep_up - (-0.08f64).exp()).abs() < 1e-15);
        // Falling from 0.8 to 0.2: d(t) = 0.2 + 0.6 exp(-t / 0.025), slower than the rise.
        let mut d = 0.8;
        for n in 1..=100 {
            d = k.lag(d, 0.2);
            let t = n as f64 * h;
            assert!((d - (0.2 + 0.6 * (-t / 0.025).exp())).abs() < 1e-14);
        }
        // At t = tau_down the gap is e^-1 of 0.6: d = 0.2 + 0.6 * 0.367879 = 0.420728.
        let mut d = 0.8;
        for _ in 0..25 {
            d = k.lag(d, 0.2);
        }
        assert!((d - 0.420727665).abs() < 1e-9, "{d}");
    }

    #[test]
    fn validation_names_the_bad_key() {
        let mut m = cf();
        assert!(m.problems("airframe.throttle", 0.001).is_empty());
        m.thrust_curve = [0.0, -1.0, 0.2];
        m.delay = 0.0015;
        m.time_constant_down = 0.0;
        let p = m.problems("airframe.throttle", 0.001);
        let keys: Vec<&str> = p.iter().map(|(k, _, _)| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "airframe.throttle.thrust_curve",
                "airframe.throttle.time_constant_down",
                "airframe.throttle.delay"
            ]
        );
        m = cf();
        m.delay = 0.003;
        assert!(m.problems("t", 0.001).is_empty());
        assert_eq!(m.delay_substeps(0.001), 3);
    }
}
