//! The network observation: what the actor and the critic see, built from the 16-value sensor
//! observation of [`crate::task::observe`] by one [`ObsBuilder`].
//!
//! The builder is the only place the layouts of `[observation]` live: the training loop, the
//! evaluation and `wac fly` (through [`crate::policy::ActorPolicy`]) each hold one, reset it at
//! every episode start (or engage), feed it every sensor observation and tell it every action
//! executed, so the policy sees in flight exactly what it saw in training. Every layout starts
//! with the 16 sensor values (so the watcher reads the same channels whatever the layout):
//!
//! | layout     | values | after the 16 sensor values                                       |
//! |------------|--------|------------------------------------------------------------------|
//! | `rlschool` | 16     | nothing (the paper's)                                             |
//! | `integral` | 19     | I_z, I_x, I_y: the PID's integrators of the height and heading-frame position errors |
//! | `extended` | 23     | I_z, I_x, I_y, then the previous executed normalised action (4)  |
//!
//! I_z += (target_height - z) dt and (I_x, I_y) += -(M b_p)_{x,y} dt with M = Ry(pitch) Rx(roll)
//! (the heading frame, yaw dropped out, exactly the PID's errors), each clamped to
//! +-`observation.integral_max`; they include the current observation's error (integrate, then
//! act, as the PID). The previous action is zero at an episode start.

use crate::config::{Config, ObsLayout};
use crate::task::{ACT_DIM, Action, OBS_DIM, OBS_HEIGHT, OBS_PITCH, OBS_ROLL, Obs};

/// Most values a network observation has (the `extended` layout).
pub const MAX_OBS: usize = OBS_DIM + 3 + ACT_DIM;

/// A network observation: the first [`ObsBuilder::dim`] values are used, the rest are zero.
pub type NetObs = [f64; MAX_OBS];

/// Values a layout has.
pub fn layout_dim(layout: ObsLayout) -> usize {
    match layout {
        ObsLayout::Rlschool => OBS_DIM,
        ObsLayout::Integral => OBS_DIM + 3,
        ObsLayout::Extended => OBS_DIM + 3 + ACT_DIM,
    }
}

/// The names of a layout's channels (logs, docs).
pub fn layout_names(layout: ObsLayout) -> Vec<&'static str> {
    let mut n: Vec<&'static str> = crate::task::OBS_NAMES.to_vec();
    if layout != ObsLayout::Rlschool {
        n.extend(["int_z", "int_x", "int_y"]);
    }
    if layout == ObsLayout::Extended {
        n.extend(["prev_a0", "prev_a1", "prev_a2", "prev_a3"]);
    }
    n
}

/// The 16 sensor values of a network observation.
#[inline]
pub fn sensor(obs: &[f64]) -> Obs {
    std::array::from_fn(|i| obs[i])
}

/// The state a builder carries between steps (saved in checkpoints for an exact resume).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BuilderState {
    /// Integrals (z, x, y), m s.
    pub integ: [f64; 3],
    /// The previous executed normalised action.
    pub prev: Action,
}

impl BuilderState {
    /// As a flat list (integrals, then the previous action).
    pub fn to_vec(&self) -> Vec<f64> {
        self.integ.iter().chain(self.prev.iter()).copied().collect()
    }

    /// From [`BuilderState::to_vec`]'s list; a short or empty list gives zeros for the rest.
    pub fn from_slice(x: &[f64]) -> Self {
        let at = |i: usize| x.get(i).copied().unwrap_or(0.0);
        BuilderState {
            integ: std::array::from_fn(at),
            prev: std::array::from_fn(|i| at(3 + i)),
        }
    }
}

/// Builds the network observation of `[observation]` step by step.
#[derive(Clone, Debug, PartialEq)]
pub struct ObsBuilder {
    layout: ObsLayout,
    dt: f64,
    target_height: f64,
    integral_max: f64,
    state: BuilderState,
}

impl ObsBuilder {
    /// The builder of a configuration's `[observation]`, at an episode start.
    pub fn new(config: &Config) -> Self {
        ObsBuilder {
            layout: config.observation.layout,
            dt: config.airframe.control_dt,
            target_height: config.task.target_height,
            integral_max: config.observation.integral_max,
            state: BuilderState::default(),
        }
    }

    /// The layout.
    pub fn layout(&self) -> ObsLayout {
        self.layout
    }

    /// Values of the observations it builds.
    pub fn dim(&self) -> usize {
        layout_dim(self.layout)
    }

    /// An episode starts: integrals and previous action to zero.
    pub fn reset(&mut self) {
        self.state = BuilderState::default();
    }

    /// The carried state.
    pub fn state(&self) -> BuilderState {
        self.state
    }

    /// Put back a carried state (resume).
    pub fn set_state(&mut self, s: BuilderState) {
        self.state = s;
    }

    /// The network observation for sensor observation `o`; advances the integrals by one
    /// control step. Call once per step, before acting.
    pub fn build(&mut self, o: &Obs) -> NetObs {
        let mut out = [0.0; MAX_OBS];
        out[..OBS_DIM].copy_from_slice(o);
        if self.layout == ObsLayout::Rlschool {
            return out;
        }
        let (st, ct) = o[OBS_PITCH].sin_cos();
        let (sp, cp) = o[OBS_ROLL].sin_cos();
        // The heading-frame position M b_p, M = Ry(pitch) Rx(roll), as the PID's loop.
        let hx = ct * o[3] + st * sp * o[4] + st * cp * o[5];
        let hy = cp * o[4] - sp * o[5];
        let err = [self.target_height - o[OBS_HEIGHT], -hx, -hy];
        let m = self.integral_max;
        for (i, e) in self.state.integ.iter_mut().zip(err) {
            *i = (*i + e * self.dt).clamp(-m, m);
        }
        out[OBS_DIM..OBS_DIM + 3].copy_from_slice(&self.state.integ);
        if self.layout == ObsLayout::Extended {
            out[OBS_DIM + 3..].copy_from_slice(&self.state.prev);
        }
        out
    }

    /// The normalised action executed after the last [`ObsBuilder::build`].
    pub fn executed(&mut self, a: &Action) {
        self.state.prev = *a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigBuilder;

    fn builder(layout: &str) -> ObsBuilder {
        let mut b = ConfigBuilder::new();
        b.set(&format!("observation.layout={layout}")).unwrap();
        b.set("observation.integral_max=0.05").unwrap();
        ObsBuilder::new(&b.build().unwrap())
    }

    fn obs() -> Obs {
        let mut o = [0.0; OBS_DIM];
        o[3] = 0.5; // b_x
        o[4] = -0.2; // b_y
        o[5] = 0.1; // b_z
        o[15] = 4.0; // z: 1 m below the 5 m target
        o
    }

    #[test]
    fn rlschool_is_the_sensor_observation() {
        let mut b = builder("rlschool");
        assert_eq!(b.dim(), 16);
        let o = obs();
        let n = b.build(&o);
        assert_eq!(&n[..16], &o[..]);
        assert!(n[16..].iter().all(|x| *x == 0.0));
        assert_eq!(layout_names(ObsLayout::Rlschool).len(), 16);
    }

    #[test]
    fn integrals_by_hand_clamped_and_reset() {
        let mut b = builder("extended");
        assert_eq!((b.dim(), layout_names(ObsLayout::Extended).len()), (23, 23));
        let mut o = obs();
        // Level: heading frame = body frame. Errors (1, -0.5, 0.2), dt 0.01.
        let n = b.build(&o);
        let want = [0.01, -0.005, 0.002];
        for k in 0..3 {
            assert!((n[16 + k] - want[k]).abs() < 1e-15, "{k}: {}", n[16 + k]);
        }
        assert_eq!(&n[19..23], &[0.0; 4], "no previous action at the start");
        b.executed(&[0.1, -0.2, 0.3, -0.4]);
        // Pitched 90 degrees: M b_p = (b_z, b_y, -b_x) for x: hx = b_z = 0.1.
        o[OBS_PITCH] = std::f64::consts::FRAC_PI_2;
        let n = b.build(&o);
        assert!((n[17] - (-0.005 - 0.001)).abs() < 1e-12, "{}", n[17]);
        assert_eq!(&n[19..23], &[0.1, -0.2, 0.3, -0.4]);
        for _ in 0..10 {
            b.build(&o);
        }
        let n = b.build(&o);
        assert!((n[16] - 0.05).abs() < 1e-15, "clamped at integral_max");
        let saved = b.state();
        b.reset();
        assert_eq!(b.state(), BuilderState::default());
        assert_eq!(BuilderState::from_slice(&saved.to_vec()), saved);
        let mut i = builder("integral");
        assert_eq!(i.dim(), 19);
        i.executed(&[1.0; 4]);
        assert!(i.build(&obs())[19..].iter().all(|x| *x == 0.0));
    }

    #[test]
    fn the_flight_observation_is_the_training_observation() {
        // One episode of the training environment, flown by an (untrained) actor through
        // ActorPolicy, the policy `wac eval` and `wac fly` fly. Fed the sensor observation the
        // training builder gets, the flight policy's 23 inputs equal the training ones bit for
        // bit at every step (reset, integrals, previous action: the same builder, the same
        // order). The sensor values `wac fly` builds from the NED pose (frames::observation)
        // agree with the simulator's to the simulator's own rotation drift: RLSchool integrates
        // R without re-orthonormalising it, a pose's quaternion is a true rotation.
        use crate::frames::{SimKinematics, observation, to_ned};
        use crate::policy::{ActorPolicy, Policy};
        use crate::sim::V3;
        use crate::train::env::TrainEnv;
        let mut b = ConfigBuilder::new();
        b.set("observation.layout=extended").unwrap();
        b.set("task.action_map=hover").unwrap();
        b.set("task.start_height=4.0").unwrap();
        let c = b.build().unwrap();
        let learner = crate::rl::make_learner(&c, &mut crate::seeding::stream(0, "init")).unwrap();
        let mut policy = ActorPolicy::new(&learner.shared().ac.actor, &c, "actor").unwrap();
        let mut env = TrainEnv::new(&c);
        let mut obs = env.reset(&mut crate::seeding::stream(5, "kick"), 0);
        let mut sensor_obs = env.task.obs();
        policy.reset();
        // The flight target in NED: the trained target's place (1 m above the start point).
        let target = V3::new(0.0, 0.0, -(c.task.target_height - c.task.start_height));
        let mut pose_worst = 0.0f64;
        for _ in 0..300 {
            let s = &env.task.quad.state;
            let k = SimKinematics {
                p: s.p,
                v: s.v,
                omega: s.omega,
                r: s.r,
            };
            let from_pose = observation(&to_ned(&k), &target, &c.task);
            for (x, y) in from_pose.iter().zip(&sensor_obs) {
                pose_worst = pose_worst.max((x - y).abs());
            }
            let a = policy.action(&sensor_obs);
            assert_eq!(policy.last_input(), &obs[..23], "step {}", env.task.t());
            let es = env.step(&a).unwrap();
            obs = es.obs;
            sensor_obs = es.step.obs;
            if es.step.done() {
                break;
            }
        }
        assert!(env.task.t() > 50, "the episode ran");
        assert!(
            pose_worst < 0.05,
            "pose and simulator differ by {pose_worst}"
        );
        assert!(
            obs[16..19].iter().any(|x| x.abs() > 1e-4),
            "the integrals moved"
        );
        assert!(
            obs[19..23].iter().any(|x| *x != 0.0),
            "the previous action is seen"
        );
    }
}
