//! Seeded airframe perturbations: the transfer evaluation (`eval.perturb`) and the minimal
//! per-episode training randomisation (`train.perturb`), docs/airframes.md "Transfer".
//!
//! [`perturb_airframe`] multiplies each parameter of [`PERTURBED`] by its own factor
//! 1 + s U(lo, hi), s = +1 or -1 with equal chance, so with `[lo, hi] = [0.1, 0.2]` every
//! parameter is off by 10-20% in a random direction. The draws come from the given stream in a
//! fixed order (per parameter: the sign, then the size), so an episode seed fixes the vehicle.

use rand::RngExt;

use crate::config::{Airframe, MotorModel};
use crate::seeding::Rng;

/// What a perturbation changes, in draw order. Each is one factor (an array's components are
/// scaled together, except the inertia, one factor per axis):
///
/// | name | throttle airframe | rlschool airframe |
/// | --- | --- | --- |
/// | `mass` | mass | mass |
/// | `inertia_x`, `inertia_y`, `inertia_z` | inertia[0], [1], [2] | the same |
/// | `thrust` | thrust_curve (all three coefficients: the thrust at every command) | thrust_coeffs[0] (C_T0) |
/// | `time_constant_up` | throttle.time_constant_up | rotor_inertia (tau_m = J_m R_A / phi^2) |
/// | `time_constant_down` | throttle.time_constant_down | (drawn, unused) |
/// | `yaw_torque` | throttle.yaw_torque | (drawn, unused) |
/// | `drag` | throttle.rotor_drag and drag_force | drag_force |
pub const PERTURBED: [&str; 9] = [
    "mass",
    "inertia_x",
    "inertia_y",
    "inertia_z",
    "thrust",
    "time_constant_up",
    "time_constant_down",
    "yaw_torque",
    "drag",
];

/// `a` with every parameter of [`PERTURBED`] scaled by 1 + s U(range[0], range[1]).
pub fn perturb_airframe(a: &Airframe, range: [f64; 2], rng: &mut Rng) -> Airframe {
    let [lo, hi] = range;
    let mut f = [1.0; PERTURBED.len()];
    for x in f.iter_mut() {
        let sign = if rng.random::<f64>() < 0.5 { -1.0 } else { 1.0 };
        let size = lo + (hi - lo) * rng.random::<f64>();
        *x = 1.0 + sign * size;
    }
    let mut b = a.clone();
    b.mass *= f[0];
    for k in 0..3 {
        b.inertia[k] *= f[1 + k];
    }
    b.drag_force.iter_mut().for_each(|d| *d *= f[8]);
    match a.motor_model {
        MotorModel::Throttle => {
            let t = &mut b.throttle;
            t.thrust_curve.iter_mut().for_each(|c| *c *= f[4]);
            t.time_constant_up *= f[5];
            t.time_constant_down *= f[6];
            t.yaw_torque *= f[7];
            t.rotor_drag.iter_mut().for_each(|d| *d *= f[8]);
        }
        MotorModel::Rlschool => {
            b.thrust_coeffs[0] *= f[4];
            b.rotor_inertia *= f[5];
        }
    }
    b
}

/// The factors [`perturb_airframe`] applied, parameter by parameter (for reports).
pub fn factors(a: &Airframe, b: &Airframe) -> [(&'static str, f64); PERTURBED.len()] {
    let ratio = |x: f64, y: f64| if x != 0.0 { y / x } else { 1.0 };
    let (thrust, up) = match a.motor_model {
        MotorModel::Throttle => (
            ratio(a.throttle.thrust_curve[2], b.throttle.thrust_curve[2]),
            ratio(a.throttle.time_constant_up, b.throttle.time_constant_up),
        ),
        MotorModel::Rlschool => (
            ratio(a.thrust_coeffs[0], b.thrust_coeffs[0]),
            ratio(a.rotor_inertia, b.rotor_inertia),
        ),
    };
    [
        ("mass", ratio(a.mass, b.mass)),
        ("inertia_x", ratio(a.inertia[0], b.inertia[0])),
        ("inertia_y", ratio(a.inertia[1], b.inertia[1])),
        ("inertia_z", ratio(a.inertia[2], b.inertia[2])),
        ("thrust", thrust),
        ("time_constant_up", up),
        (
            "time_constant_down",
            ratio(a.throttle.time_constant_down, b.throttle.time_constant_down),
        ),
        (
            "yaw_torque",
            ratio(a.throttle.yaw_torque, b.throttle.yaw_torque),
        ),
        (
            "drag",
            ratio(a.throttle.rotor_drag[0], b.throttle.rotor_drag[0]),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{AIRFRAMES, ConfigBuilder};
    use crate::seeding;

    #[test]
    fn every_parameter_is_off_by_the_range_and_the_draw_is_seeded() {
        let mut b = ConfigBuilder::new();
        b.overlay_str(AIRFRAMES[1].1, "iris").unwrap();
        let a = b.build().unwrap().airframe;
        let p = perturb_airframe(&a, [0.1, 0.2], &mut seeding::stream(5, "perturb"));
        let q = perturb_airframe(&a, [0.1, 0.2], &mut seeding::stream(5, "perturb"));
        assert_eq!(p, q);
        for (name, f) in factors(&a, &p) {
            let off = (f - 1.0).abs();
            assert!((0.1 - 1e-12..=0.2 + 1e-12).contains(&off), "{name}: {f}");
        }
        assert_eq!(p.rotor_positions, a.rotor_positions);
        assert_eq!(
            perturb_airframe(&a, [0.0, 0.0], &mut seeding::stream(5, "x")),
            a
        );
    }
}
