//! The protocol's frames and the simulator's, and every map between them used in flight.
//!
//! WACL v1 (docs/protocol.md §5) speaks a z-down world (NED, or FRD with a fixed
//! heading offset), an FRD body, and a Hamilton quaternion (w, x, y, z) from body to world.
//! The simulator and the policy's observation use a z-up world and an FLU body. With
//! C = diag(1, -1, -1) (a half turn about x, its own inverse):
//!
//! * p_sim = C p, v_sim = C v, omega_sim = C omega, R_sim = C R C;
//! * for quaternions, (w, x, y, z) -> (w, x, -y, -z).
//!
//! Also here: quaternion <-> rotation matrix, the tilt angle, the PX4 Quad-X motor order and
//! the volts <-> normalised motor command map ([`MotorMap`]), and [`observation`], which builds
//! the policy's observation from a protocol state and the hover target exactly as the
//! simulator does during training.

use crate::config::{Airframe, TaskConfig};
use crate::error::{Error, Result};
use crate::sim::{M3, V3};
use crate::task::{ACT_DIM, Action, Obs, observe};

/// A quaternion (w, x, y, z), Hamilton convention.
pub type Quat = [f64; 4];

/// A kinematic state in the protocol frames: world z down, body FRD.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NedState {
    /// Position, world, m.
    pub p: V3,
    /// Attitude (w, x, y, z), body FRD -> world.
    pub q: Quat,
    /// Velocity, world, m/s.
    pub v: V3,
    /// Angular velocity, body FRD, rad/s.
    pub omega: V3,
}

/// A kinematic state in the simulator's frames: world z up, body FLU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimKinematics {
    /// Position, world (z up), m.
    pub p: V3,
    /// Velocity, world (z up), m/s.
    pub v: V3,
    /// Angular velocity, body FLU, rad/s.
    pub omega: V3,
    /// Body FLU -> world (z up) rotation matrix.
    pub r: M3,
}

/// C v with C = diag(1, -1, -1): a vector from one frame convention to the other (either way).
#[inline]
pub fn flip(v: &V3) -> V3 {
    V3::new(v.x, -v.y, -v.z)
}

/// C R C: a rotation matrix from one convention to the other (either way).
#[inline]
pub fn flip_matrix(r: &M3) -> M3 {
    let c = M3::from_diagonal(&V3::new(1.0, -1.0, -1.0));
    c * r * c
}

/// (w, x, y, z) -> (w, x, -y, -z): the quaternion of C R C (either way).
#[inline]
pub fn flip_quat(q: &Quat) -> Quat {
    [q[0], q[1], -q[2], -q[3]]
}

/// The rotation matrix of a quaternion (w, x, y, z), normalised first. A zero or non-finite
/// quaternion gives non-finite entries (never a panic); validated poses have neither.
pub fn quat_to_matrix(q: &Quat) -> M3 {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let [w, x, y, z] = q.map(|c| c / n);
    M3::new(
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * y - w * z),
        2.0 * (x * z + w * y),
        2.0 * (x * y + w * z),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z - w * x),
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        1.0 - 2.0 * (x * x + y * y),
    )
}

/// The unit quaternion (w >= 0) of a rotation matrix (Shepperd's method). A matrix that has
/// drifted slightly from a rotation, as the simulator's does, gives the nearest-looking unit
/// quaternion.
pub fn matrix_to_quat(r: &M3) -> Quat {
    let (m00, m11, m22) = (r[(0, 0)], r[(1, 1)], r[(2, 2)]);
    let trace = m00 + m11 + m22;
    let q = if trace > 0.0 {
        let s = 2.0 * (trace + 1.0).sqrt();
        [
            0.25 * s,
            (r[(2, 1)] - r[(1, 2)]) / s,
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(1, 0)] - r[(0, 1)]) / s,
        ]
    } else if m00 > m11 && m00 > m22 {
        let s = 2.0 * (1.0 + m00 - m11 - m22).sqrt();
        [
            (r[(2, 1)] - r[(1, 2)]) / s,
            0.25 * s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
        ]
    } else if m11 > m22 {
        let s = 2.0 * (1.0 + m11 - m00 - m22).sqrt();
        [
            (r[(0, 2)] - r[(2, 0)]) / s,
            (r[(0, 1)] + r[(1, 0)]) / s,
            0.25 * s,
            (r[(1, 2)] + r[(2, 1)]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + m22 - m00 - m11).sqrt();
        [
            (r[(1, 0)] - r[(0, 1)]) / s,
            (r[(0, 2)] + r[(2, 0)]) / s,
            (r[(1, 2)] + r[(2, 1)]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    let sign = if q[0] < 0.0 { -1.0 } else { 1.0 };
    q.map(|c| sign * c / n)
}

/// The tilt of a body -> world rotation: the angle between the body z axis and the world z
/// axis, rad, in [0, pi]. The same in either convention (C R C has the same (2, 2) entry).
#[inline]
pub fn tilt(r: &M3) -> f64 {
    let horizontal = (r[(0, 2)] * r[(0, 2)] + r[(1, 2)] * r[(1, 2)]).sqrt();
    horizontal.atan2(r[(2, 2)])
}

/// The tilt of a quaternion (w, x, y, z), rad: 2 asin(sqrt(x^2 + y^2) / |q|).
#[inline]
pub fn tilt_of_quat(q: &Quat) -> f64 {
    tilt(&quat_to_matrix(q))
}

/// A protocol state in the simulator's frames.
pub fn to_sim(s: &NedState) -> SimKinematics {
    SimKinematics {
        p: flip(&s.p),
        v: flip(&s.v),
        omega: flip(&s.omega),
        r: quat_to_matrix(&flip_quat(&s.q)),
    }
}

/// A simulator state in the protocol frames (what `wac sitl` reports as its POSE).
pub fn to_ned(s: &SimKinematics) -> NedState {
    NedState {
        p: flip(&s.p),
        q: flip_quat(&matrix_to_quat(&s.r)),
        v: flip(&s.v),
        omega: flip(&s.omega),
    }
}

/// The policy's observation of a protocol state flying to `target` (world, protocol frame),
/// built exactly as the simulator builds it in training.
///
/// In training the displacement p is measured from the start point, which is the target
/// horizontally, the height channel is p_z + `start_height`, and the target is at height
/// `target_height`: the trained target sits at p* = (0, 0, target_height - start_height).
/// In flight the displacement from the flight target, in the simulator's frames, is put at
/// that place:
///
/// p_obs = C (p - target) + (0, 0, target_height - start_height),
///
/// so hovering at the flight target looks exactly like hovering at the trained target (and
/// the height channel reads target_height + altitude above the target). Velocity, rates and
/// attitude go through C; B is the inverse of R, as in the simulator. Then
/// [`crate::task::observe`] builds the 16 values.
pub fn observation(s: &NedState, target: &V3, task: &TaskConfig) -> Obs {
    let k = to_sim(s);
    let trained_target = V3::new(0.0, 0.0, task.target_height - task.start_height);
    let p = flip(&(s.p - target)) + trained_target;
    // R comes from a unit quaternion, so it is invertible; the transpose is its exact inverse
    // in exact arithmetic and the fallback should inversion ever fail.
    let b = k.r.try_inverse().unwrap_or_else(|| k.r.transpose());
    observe(&p, &k.v, &k.omega, &k.r, &b, task.start_height)
}

/// PX4 Quad-X motor order and the normalised motor command of the airframe.
///
/// `control[0]` = motor 1 front-right, `control[1]` = motor 2 back-left, `control[2]` =
/// motor 3 front-left, `control[3]` = motor 4 back-right. In the simulator's FLU body these
/// are the rotors at (+, -), (-, +), (+, +) and (-, -); with the RLSchool rotor positions that
/// is simulator rotors 3, 1, 0 and 2. The command is u = (V - V_min) / (V_max - V_min).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotorMap {
    px4_to_sim: [usize; ACT_DIM],
    v_min: f64,
    v_max: f64,
}

/// The (sign x, sign y) quadrant of each PX4 motor in the FLU body.
const PX4_QUADRANTS: [(f64, f64, &str); ACT_DIM] = [
    (1.0, -1.0, "front-right"),
    (-1.0, 1.0, "back-left"),
    (1.0, 1.0, "front-left"),
    (-1.0, -1.0, "back-right"),
];

impl MotorMap {
    /// The map for an airframe: each PX4 motor is the one rotor in its quadrant of
    /// `airframe.rotor_positions`. Errors if a quadrant has no rotor or more than one.
    pub fn new(airframe: &Airframe) -> Result<MotorMap> {
        let mut px4_to_sim = [0; ACT_DIM];
        for (k, (sx, sy, name)) in PX4_QUADRANTS.iter().enumerate() {
            let found: Vec<usize> = airframe
                .rotor_positions
                .iter()
                .enumerate()
                .filter(|(_, r)| r[0] * sx > 0.0 && r[1] * sy > 0.0)
                .map(|(i, _)| i)
                .collect();
            match found.as_slice() {
                [i] => px4_to_sim[k] = *i,
                _ => {
                    return Err(Error::Config(format!(
                        "airframe.rotor_positions = {:?}: PX4 Quad-X needs exactly one rotor \
                         {name} (FLU x {}, y {}), found {}",
                        airframe.rotor_positions,
                        if *sx > 0.0 { "> 0" } else { "< 0" },
                        if *sy > 0.0 { "> 0" } else { "< 0" },
                        found.len()
                    )));
                }
            }
        }
        Ok(MotorMap {
            px4_to_sim,
            v_min: airframe.command_range().0,
            v_max: airframe.command_range().1,
        })
    }

    /// `px4_to_sim()[k]` is the simulator rotor driven by PX4 `control[k]`.
    pub fn px4_to_sim(&self) -> [usize; ACT_DIM] {
        self.px4_to_sim
    }

    /// The one map from the airframe's own motor command to PX4's normalised [0, 1] (what
    /// WACL MOTORS and PX4's ActuatorMotors carry): u = (c - c_min) / (c_max - c_min) over
    /// the command range. For RLSchool's volt-driven airframe that is u = (V - 0.1) / 14.9, a
    /// linear map of *volts*, not of thrust (docs/px4.md, "The thrust curve", says how to fit
    /// the real vehicle to it). An airframe whose command is already [0, 1] (range 0..1)
    /// passes through unchanged, bit for bit. Not clamped; NaN stays NaN.
    #[inline]
    pub fn volts_to_unit(&self, volts: f64) -> f64 {
        if self.v_min == 0.0 && self.v_max == 1.0 {
            return volts;
        }
        (volts - self.v_min) / (self.v_max - self.v_min)
    }

    /// Voltage of a normalised command (not clamped; NaN stays NaN).
    #[inline]
    pub fn unit_to_volts(&self, u: f64) -> f64 {
        self.v_min + u * (self.v_max - self.v_min)
    }

    /// Simulator-order voltages to PX4-order normalised commands (not clamped).
    pub fn to_px4(&self, volts: &Action) -> [f64; ACT_DIM] {
        self.px4_to_sim.map(|i| self.volts_to_unit(volts[i]))
    }

    /// PX4-order normalised commands to simulator-order voltages (not clamped; NaN stays NaN,
    /// meaning "stop this motor").
    pub fn from_px4(&self, control: &[f32; ACT_DIM]) -> Action {
        let mut volts = [f64::NAN; ACT_DIM];
        for (k, &i) in self.px4_to_sim.iter().enumerate() {
            volts[i] = self.unit_to_volts(f64::from(control[k]));
        }
        volts
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::sim::State;
    use crate::task::observe_state;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn close(a: &M3, b: &M3, tol: f64) -> bool {
        (a - b).abs().max() < tol
    }

    fn axis_angle(axis: [f64; 3], angle: f64) -> Quat {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let (s, c) = (0.5 * angle).sin_cos();
        [c, s * axis[0] / n, s * axis[1] / n, s * axis[2] / n]
    }

    #[test]
    fn a_known_rotation() {
        // A quarter turn about world z (down): in NED the nose goes from north to east.
        let r = quat_to_matrix(&axis_angle([0.0, 0.0, 1.0], FRAC_PI_2));
        let nose = r * V3::new(1.0, 0.0, 0.0);
        assert!((nose - V3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!(tilt(&r).abs() < 1e-12);
        // In the simulator's z-up world, east is -y and the yaw reads -90 degrees.
        let rs = quat_to_matrix(&flip_quat(&axis_angle([0.0, 0.0, 1.0], FRAC_PI_2)));
        assert!((rs * V3::new(1.0, 0.0, 0.0) - V3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
        assert!(close(&rs, &flip_matrix(&r), 1e-12));
        // Nose up 30 degrees about body y (FRD pitch): tilt 30 degrees either way.
        let q = axis_angle([0.0, 1.0, 0.0], 30f64.to_radians());
        assert!((tilt_of_quat(&q) - 30f64.to_radians()).abs() < 1e-12);
        assert!((tilt(&flip_matrix(&quat_to_matrix(&q))) - 30f64.to_radians()).abs() < 1e-12);
        // Upside down.
        let q = axis_angle([1.0, 0.0, 0.0], std::f64::consts::PI);
        assert!((tilt_of_quat(&q) - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn quaternion_matrix_round_trips() {
        let axes = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.3, -0.5, 0.8],
            [-1.0, 1.0, 1.0],
            [0.0, 0.0, 1.0],
        ];
        for axis in axes {
            for angle in [0.0, 0.2, FRAC_PI_4, 2.0, 3.1, std::f64::consts::PI] {
                let q = axis_angle(axis, angle);
                let r = quat_to_matrix(&q);
                assert!((r.transpose() * r - M3::identity()).abs().max() < 1e-12);
                assert!((r.determinant() - 1.0).abs() < 1e-12);
                let back = matrix_to_quat(&r);
                let same = q.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-9);
                let negated = q.iter().zip(&back).all(|(a, b)| (a + b).abs() < 1e-9);
                assert!(same || negated, "{q:?} vs {back:?}");
                // The frame flip on quaternions is the flip on matrices.
                let flipped = quat_to_matrix(&flip_quat(&q));
                assert!(close(&flipped, &flip_matrix(&r), 1e-12));
            }
        }
    }

    #[test]
    fn state_round_trips_between_conventions() {
        let s = NedState {
            p: V3::new(1.0, 2.0, -3.0),
            q: axis_angle([0.2, 0.4, 0.9], 0.7),
            v: V3::new(-0.5, 0.25, 0.125),
            omega: V3::new(0.1, -0.2, 0.3),
        };
        let k = to_sim(&s);
        assert_eq!(k.p, V3::new(1.0, -2.0, 3.0));
        assert_eq!(k.v, V3::new(-0.5, -0.25, -0.125));
        assert_eq!(k.omega, V3::new(0.1, 0.2, -0.3));
        let back = to_ned(&k);
        assert_eq!(back.p, s.p);
        assert_eq!(back.v, s.v);
        assert_eq!(back.omega, s.omega);
        assert!(s.q.iter().zip(&back.q).all(|(a, b)| (a - b).abs() < 1e-12));
        // Altitude above the origin is -z.
        assert_eq!(k.p.z, -s.p.z);
    }

    #[test]
    fn hovering_at_the_target_looks_like_the_trained_target() {
        for (start, target_h) in [(5.0, 5.0), (4.0, 5.0), (2.0, 1.0)] {
            let mut c = Config::embedded();
            c.task.start_height = start;
            c.task.target_height = target_h;
            // The simulator at its target: displaced target_h - start above the start point.
            let mut sim = State::at_rest();
            sim.p = V3::new(0.0, 0.0, target_h - start);
            let want = observe_state(&sim, start);
            assert_eq!(want[15], target_h);
            // The vehicle level and still at a flight target somewhere in NED.
            let target = V3::new(12.0, -7.0, -2.0);
            let s = NedState {
                p: target,
                q: [1.0, 0.0, 0.0, 0.0],
                v: V3::zeros(),
                omega: V3::zeros(),
            };
            let got = observation(&s, &target, &c.task);
            assert_eq!(got, want);
        }
    }

    #[test]
    fn flight_offsets_match_simulator_offsets() {
        // 0.3 m north, 0.2 m east and 0.5 m above the target, moving and rotating: the
        // simulator state at the same offset from its target gives the same observation.
        let c = Config::embedded();
        let target = V3::new(3.0, 4.0, -2.0);
        let q = axis_angle([0.1, -0.3, 1.0], 0.4);
        let s = NedState {
            p: target + V3::new(0.3, 0.2, -0.5),
            q,
            v: V3::new(0.4, -0.1, 0.2),
            omega: V3::new(0.05, 0.1, -0.2),
        };
        let got = observation(&s, &target, &c.task);
        let r = quat_to_matrix(&flip_quat(&q));
        let mut sim = State::at_rest();
        sim.p = V3::new(0.3, -0.2, 0.5 + c.task.target_height - c.task.start_height);
        sim.v = V3::new(0.4, 0.1, -0.2);
        sim.omega = V3::new(0.05, -0.1, 0.2);
        sim.r = r;
        sim.b = r.try_inverse().unwrap();
        let want = observe_state(&sim, c.task.start_height);
        for (i, (a, b)) in got.iter().zip(&want).enumerate() {
            assert!((a - b).abs() < 1e-12, "channel {i}: {a} vs {b}");
        }
        assert!((got[15] - (c.task.target_height + 0.5)).abs() < 1e-12);
    }

    #[test]
    fn px4_order_matches_the_configured_rotors() {
        let a = Config::embedded().airframe;
        let m = MotorMap::new(&a).unwrap();
        assert_eq!(m.px4_to_sim(), [3, 1, 0, 2]);
        for (k, &i) in m.px4_to_sim().iter().enumerate() {
            let (sx, sy, _) = PX4_QUADRANTS[k];
            let r = a.rotor_positions[i];
            assert_eq!((r[0], r[1]), (0.18 * sx, 0.18 * sy));
        }
        assert_eq!(m.volts_to_unit(0.1), 0.0);
        assert_eq!(m.volts_to_unit(15.0), 1.0);
        let uh = m.volts_to_unit(a.hover_voltage());
        assert!((uh - (a.hover_voltage() - 0.1) / 14.9).abs() < 1e-15);
        let volts = [1.0, 2.0, 3.0, 4.0];
        let u = m.to_px4(&volts);
        assert!(
            (m.unit_to_volts(u[0]) - 4.0).abs() < 1e-12,
            "front-right is rotor 3"
        );
        let back = m.from_px4(&u.map(|x| x as f32));
        for (a, b) in back.iter().zip(&volts) {
            assert!((a - b).abs() < 1e-5);
        }
        assert!(m.from_px4(&[f32::NAN; 4]).iter().all(|v| v.is_nan()));

        // An airframe whose command is already [0, 1] passes through unchanged.
        let mut unit = a.clone();
        unit.voltage_min = 0.0;
        unit.voltage_max = 1.0;
        let mu = MotorMap::new(&unit).unwrap();
        for x in [
            0.0,
            0.3,
            0.1 + 0.2,
            1.0,
            -0.5,
            1.5,
            f64::NAN,
            f64::MIN_POSITIVE,
        ] {
            assert_eq!(mu.volts_to_unit(x).to_bits(), x.to_bits());
        }
        assert_eq!(mu.to_px4(&[0.1, 0.2, 0.3, 0.4]), [0.4, 0.2, 0.1, 0.3]);

        let mut bad = a.clone();
        bad.rotor_positions[3] = [0.18, 0.18, 0.0];
        let e = MotorMap::new(&bad).unwrap_err().to_string();
        assert!(e.contains("front-right") && e.contains("found 0"), "{e}");
    }
}
