//! The hover task: RLSchool's `hovering_control` on top of the simulator.
//!
//! Holds the environment API (`reset`, `step`), the one observation builder ([`observe`], used
//! by training, evaluation, `wac fly` and `wac sitl`, so simulation and flight cannot drift
//! apart), the reward term by term, the seeded start kick, the crash test, and the one map
//! between the policy's normalised actions and motor volts ([`ActionMapper`]).

use rand::RngExt;

use crate::config::{ActionMap, Airframe, Config, TaskConfig};
use crate::error::{Error, Result};
use crate::seeding::Rng;
use crate::sim::{M3, Quadrotor, SimFault, State, V3};

/// Length of the observation vector.
pub const OBS_DIM: usize = 16;
/// Number of motors (and of action components).
pub const ACT_DIM: usize = 4;
/// An observation, in RLSchool's order (see [`OBS_NAMES`]).
pub type Obs = [f64; OBS_DIM];
/// Four motor values (volts, or normalised actions in [-1, 1]).
pub type Action = [f64; ACT_DIM];

/// The observation channels, named as RLSchool's `info` dict and the fixtures' `obs_names`.
pub const OBS_NAMES: [&str; OBS_DIM] = [
    "b_v_x", "b_v_y", "b_v_z", "b_x", "b_y", "b_z", "acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y",
    "gyro_z", "pitch", "roll", "yaw", "z",
];

/// Index of the height channel.
pub const OBS_HEIGHT: usize = 15;
/// Index of the pitch channel (rotation about body y).
pub const OBS_PITCH: usize = 12;
/// Index of the roll channel (rotation about body x).
pub const OBS_ROLL: usize = 13;
/// Index of the yaw channel.
pub const OBS_YAW: usize = 14;

/// The gravity vector of the accelerometer channels (RLSchool hard-codes 9.8).
const OBS_GRAVITY: f64 = 9.8;

/// Build the 16-value observation (docs/model.md §5) from a kinematic state.
///
/// `p` is the displacement from the start point (world, z up), `v` the world velocity,
/// `omega` the body rates, `r` body-to-world and `b` its general inverse, `z_offset` the start
/// height above the floor.
#[inline]
pub fn observe(p: &V3, v: &V3, omega: &V3, r: &M3, b: &M3, z_offset: f64) -> Obs {
    let bv = b * v;
    let bp = b * p;
    let acc = b * V3::new(0.0, 0.0, -OBS_GRAVITY);
    let pitch = (-r[(2, 0)]).atan2((r[(2, 1)] * r[(2, 1)] + r[(2, 2)] * r[(2, 2)]).sqrt());
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    [
        bv.x,
        bv.y,
        bv.z,
        bp.x,
        bp.y,
        bp.z,
        acc.x,
        acc.y,
        acc.z,
        omega.x,
        omega.y,
        omega.z,
        pitch,
        roll,
        yaw,
        p.z + z_offset,
    ]
}

/// The observation of a simulator state.
#[inline]
pub fn observe_state(s: &State, z_offset: f64) -> Obs {
    observe(&s.p, &s.v, &s.omega, &s.r, &s.b, z_offset)
}

/// Maps normalised actions in [-1, 1] to the airframe's motor command and back: volts for
/// RLSchool's motors, u in [0, 1] for a throttle airframe (its `command_range`). The only place
/// this map lives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionMapper {
    map: ActionMap,
    v_min: f64,
    v_max: f64,
    half_range: f64,
    hover: f64,
    /// Coefficient of the `hover` map's cubic tail, S - s (0: linear).
    cubic: f64,
}

impl ActionMapper {
    /// The map of `task.action_map` for this airframe.
    pub fn new(map: ActionMap, airframe: &Airframe) -> Self {
        ActionMapper {
            map,
            v_min: airframe.command_range().0,
            v_max: airframe.command_range().1,
            half_range: 0.5 * (airframe.command_range().1 - airframe.command_range().0),
            hover: airframe.hover_command(),
            cubic: 0.0,
        }
    }

    /// The map of `task.action_map` with the half-width `task.action_span` (0: half the
    /// command range) for this airframe: the one every policy, the watcher and training use.
    pub fn for_task(task: &crate::config::TaskConfig, airframe: &Airframe) -> Self {
        let mut m = ActionMapper::new(task.action_map, airframe);
        if task.action_span > 0.0 && task.action_map == ActionMap::Hover {
            m.half_range = task.action_span;
            m.cubic = (task.action_span_max - task.action_span).max(0.0);
        }
        m
    }

    /// Volts for one normalised action component, clipped to the airframe's range.
    #[inline]
    pub fn to_volts(&self, a: f64) -> f64 {
        let u = match self.map {
            ActionMap::Parl => self.v_min + (a + 1.0) * self.half_range,
            ActionMap::Hover => self.hover + a * (self.half_range + self.cubic * a * a),
        };
        u.max(self.v_min).min(self.v_max)
    }

    /// The normalised action for a voltage, clipped to [-1, 1].
    #[inline]
    pub fn to_action(&self, u: f64) -> f64 {
        let a = match self.map {
            ActionMap::Parl => (u - self.v_min) / self.half_range - 1.0,
            ActionMap::Hover if self.cubic > 0.0 => {
                solve_cubic_tail(self.cubic, self.half_range, u - self.hover)
            }
            ActionMap::Hover => (u - self.hover) / self.half_range,
        };
        a.clamp(-1.0, 1.0)
    }

    /// Volts for a whole action.
    #[inline]
    pub fn volts(&self, a: &Action) -> Action {
        a.map(|x| self.to_volts(x))
    }

    /// Normalised action for four voltages.
    #[inline]
    pub fn action(&self, u: &Action) -> Action {
        u.map(|x| self.to_action(x))
    }

    /// Volts per unit of normalised action at `a` (the slope dU/da of the map: (U_max -
    /// U_min)/2 for `parl`, s + 3 (S - s) a^2 for `hover`).
    #[inline]
    pub fn volts_per_unit_at(&self, a: f64) -> f64 {
        match self.map {
            ActionMap::Parl => self.half_range,
            ActionMap::Hover => self.half_range + 3.0 * self.cubic * a * a,
        }
    }

    /// The normalised action that holds the hover voltage.
    pub fn hover_action(&self) -> f64 {
        self.to_action(self.hover)
    }
}

/// The real root a of c a^3 + s a = d (c, s > 0: the map is strictly increasing, so there is
/// exactly one), by Cardano's formula for the depressed cubic a^3 + p a + q = 0.
fn solve_cubic_tail(c: f64, s: f64, d: f64) -> f64 {
    let p = s / c;
    let q = -d / c;
    let r = (0.25 * q * q + p * p * p / 27.0).sqrt();
    (-0.5 * q + r).cbrt() + (-0.5 * q - r).cbrt()
}

/// What one step of the task returns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// The observation after the step.
    pub obs: Obs,
    /// The RLSchool hover reward of the step.
    pub reward: f64,
    /// The episode ended in a crash (or a simulator fault): do not bootstrap.
    pub terminated: bool,
    /// The time limit was reached without a crash: bootstrap.
    pub truncated: bool,
    /// The simulator fault behind a termination, if any.
    pub fault: Option<SimFault>,
}

impl Step {
    /// The episode is over (terminated or truncated).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// The hover environment: a quadrotor, the task constants and the step counter.
#[derive(Clone, Debug)]
pub struct HoverTask {
    /// The simulated vehicle (its disturbance may be set between steps).
    pub quad: Quadrotor,
    cfg: TaskConfig,
    control_dt: f64,
    t: usize,
    over: bool,
}

impl HoverTask {
    /// A task for a validated configuration; call a reset before stepping.
    pub fn new(config: &Config) -> HoverTask {
        HoverTask {
            quad: Quadrotor::new(&config.airframe),
            cfg: config.task.clone(),
            control_dt: config.airframe.control_dt,
            t: 0,
            over: false,
        }
    }

    /// The task section this environment runs with.
    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    /// Draw RLSchool's start kick from `rng`: per axis, a sign draw then (after all three
    /// signs) a magnitude draw, for the world velocity then the body rates.
    pub fn draw_kick(&self, rng: &mut Rng) -> (V3, V3) {
        let mut draw = |amp: f64| {
            let signs: [f64; 3] =
                std::array::from_fn(|_| if rng.random::<f64>() > 0.5 { 1.0 } else { -1.0 });
            let mags: [f64; 3] = std::array::from_fn(|_| rng.random::<f64>());
            V3::new(
                signs[0] * mags[0] * amp,
                signs[1] * mags[1] * amp,
                signs[2] * mags[2] * amp,
            )
        };
        let v = draw(self.cfg.reset_velocity);
        let w = draw(self.cfg.reset_rate);
        (v, w)
    }

    /// Reset with a random start kick from `rng`; returns the first observation.
    pub fn reset(&mut self, rng: &mut Rng) -> Obs {
        let (v, w) = self.draw_kick(rng);
        self.reset_with(v, w)
    }

    /// Reset with an exact start state (world velocity, body rates); no random kick.
    pub fn reset_with(&mut self, v0: V3, omega0: V3) -> Obs {
        self.quad.reset(v0, omega0);
        self.t = 0;
        self.over = false;
        self.obs()
    }

    /// Go on with an episode `t` steps in (resuming from a checkpoint); the vehicle, `quad`,
    /// is put back by the checkpoint ([`crate::run_folder::checkpoint::SimState::restore`]).
    pub fn restore(&mut self, t: usize) {
        self.t = t;
        self.over = false;
    }

    /// The current observation.
    pub fn obs(&self) -> Obs {
        observe_state(&self.quad.state, self.cfg.start_height)
    }

    /// Control steps taken in this episode.
    pub fn t(&self) -> usize {
        self.t
    }

    /// Current height above the floor, m.
    pub fn height(&self) -> f64 {
        self.quad.state.p.z + self.cfg.start_height
    }

    /// One control step with four motor voltages. Non-finite voltages are rejected, and so is
    /// a step after the episode ended.
    pub fn step(&mut self, volts: &Action) -> Result<Step> {
        if self.over {
            return Err(Error::Other(
                "step after the episode ended: reset the task first".into(),
            ));
        }
        if volts.iter().any(|u| !u.is_finite()) {
            return Err(Error::Input(format!(
                "non-finite motor voltage {volts:?} at step {}",
                self.t + 1
            )));
        }
        let u = if self.cfg.f32_actions {
            volts.map(|x| f64::from(x as f32))
        } else {
            *volts
        };
        self.t += 1;
        let fault = self.quad.step(&u).err();
        let s = &self.quad.state;
        let height = s.p.z + self.cfg.start_height;
        let crashed = fault.is_some() || height < 0.0;
        let reward = self.reward(s, crashed);
        let truncated = !crashed && self.t >= self.cfg.episode_steps;
        self.over = crashed || truncated;
        Ok(Step {
            obs: observe_state(s, self.cfg.start_height),
            reward,
            terminated: crashed,
            truncated,
            fault,
        })
    }

    /// The hover reward of a state (docs/model.md §8).
    fn reward(&self, s: &State, crashed: bool) -> f64 {
        let c = &self.cfg;
        let energy = -(self.control_dt * s.power).min(c.healthy_reward);
        let alive = if crashed { 0.0 } else { c.healthy_reward };
        let dz = (s.p.z + c.start_height - c.target_height).abs();
        let height = if dz < c.band {
            c.band_reward
        } else {
            (c.band - dz).max(c.height_penalty_floor)
        };
        energy + alive - c.speed_weight * s.v.norm() - c.spin_weight * s.omega.norm() + height
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeding;

    fn task() -> HoverTask {
        HoverTask::new(&Config::embedded())
    }

    #[test]
    fn reset_observation_is_the_kick() {
        let mut t = task();
        let o = t.reset_with(V3::new(1.0, -0.5, 0.3), V3::new(0.5, -1.0, 2.0));
        let want = [
            1.0, -0.5, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, -9.8, 0.5, -1.0, 2.0, 0.0, 0.0, 0.0, 5.0,
        ];
        for (a, b) in o.iter().zip(want) {
            assert_eq!(*a, b);
        }
    }

    #[test]
    fn kick_is_in_range_and_reproducible() {
        let t = task();
        let mut rng = seeding::stream(3, "kick");
        let mut rng2 = seeding::stream(3, "kick");
        let (mut vmax, mut wmax) = (0.0f64, 0.0f64);
        let mut signs = [0usize; 2];
        for _ in 0..2000 {
            let (v, w) = t.draw_kick(&mut rng);
            assert_eq!((v, w), t.draw_kick(&mut rng2));
            for k in 0..3 {
                assert!(v[k].abs() < 2.0 && w[k].abs() < 5.0);
                vmax = vmax.max(v[k].abs());
                wmax = wmax.max(w[k].abs());
                signs[usize::from(v[k] > 0.0)] += 1;
            }
        }
        assert!(vmax > 1.99 && wmax > 4.98, "the kick covers its range");
        assert!(
            signs[0] > 2700 && signs[1] > 2700,
            "both signs are drawn: {signs:?}"
        );
    }

    #[test]
    fn action_maps_invert_and_hit_the_documented_points() {
        let a = Config::embedded().airframe;
        let m = ActionMapper::new(ActionMap::Parl, &a);
        assert!((m.to_volts(-1.0) - 0.1).abs() < 1e-12);
        assert!((m.to_volts(0.0) - 7.55).abs() < 1e-12);
        assert!((m.to_volts(1.0) - 15.0).abs() < 1e-12);
        assert!((m.hover_action() + 0.344606).abs() < 1e-6);
        let h = ActionMapper::new(ActionMap::Hover, &a);
        assert!((h.to_volts(0.0) - a.hover_voltage()).abs() < 1e-12);
        for x in [-0.6, -0.3, 0.0, 0.4, 0.9] {
            assert!((m.to_action(m.to_volts(x)) - x).abs() < 1e-12);
            assert!((h.to_action(h.to_volts(x)) - x).abs() < 1e-12);
        }
    }

    #[test]
    fn the_cubic_tail_keeps_the_slope_at_hover_and_reaches_the_span_max() {
        let a = Config::embedded().airframe;
        let mut task = Config::embedded().task;
        task.action_map = ActionMap::Hover;
        task.action_span = 1.86;
        task.action_span_max = 4.8;
        let m = ActionMapper::for_task(&task, &a);
        let h = a.hover_voltage();
        // U = U_h + 1.86 a + 2.94 a^3, by hand at a few points.
        assert!((m.to_volts(0.0) - h).abs() < 1e-12);
        assert!((m.to_volts(1.0) - (h + 4.8)).abs() < 1e-12);
        assert!((m.to_volts(-1.0) - (h - 4.8)).abs() < 1e-12);
        assert!((m.to_volts(0.5) - (h + 0.93 + 2.94 * 0.125)).abs() < 1e-12);
        assert!((m.volts_per_unit_at(0.0) - 1.86).abs() < 1e-12);
        assert!((m.volts_per_unit_at(-0.5) - (1.86 + 3.0 * 2.94 * 0.25)).abs() < 1e-12);
        // Slope against a central difference, and the inverse round trip.
        for x in [-0.97, -0.6, -0.3, -1e-4, 0.0, 0.2, 0.55, 0.99] {
            assert!(
                (m.to_action(m.to_volts(x)) - x).abs() < 1e-12,
                "round trip at {x}"
            );
            let e = 1e-6;
            let fd = (m.to_volts(x + e) - m.to_volts(x - e)) / (2.0 * e);
            assert!((fd - m.volts_per_unit_at(x)).abs() < 1e-6, "slope at {x}");
        }
        // Beyond the reach: clipped to [-1, 1]; a 0 tail is the linear map, bit for bit.
        assert_eq!(m.to_action(h + 6.0), 1.0);
        assert_eq!(m.to_action(h - 6.0), -1.0);
        task.action_span_max = 0.0;
        let lin = ActionMapper::for_task(&task, &a);
        task.action_span_max = 1.86;
        let same = ActionMapper::for_task(&task, &a);
        for x in [-0.7, 0.1, 0.8] {
            assert_eq!(lin.to_volts(x).to_bits(), same.to_volts(x).to_bits());
            assert_eq!(
                lin.to_action(lin.to_volts(x)),
                same.to_action(same.to_volts(x))
            );
        }
    }

    #[test]
    fn reward_terms_at_hover_and_outside_the_band() {
        let mut t = task();
        t.reset_with(V3::zeros(), V3::zeros());
        // At the start point, still, with the hover power: 11 - 0.1156.
        let mut s = State::at_rest();
        s.power = 11.559;
        let r = t.reward(&s, false);
        assert!((r - (11.0 - 0.11559)).abs() < 1e-9);
        s.p.z = -1.5; // 1.5 m low: penalty 0.5 - 1.5 = -1
        s.v = V3::new(0.0, 3.0, 4.0); // |v| = 5
        assert!((t.reward(&s, false) - (1.0 - 0.11559 - 5.0 - 1.0)).abs() < 1e-9);
        s.p.z = 30.0; // floor at -20
        assert!((t.reward(&s, true) - (-0.11559 - 5.0 - 20.0)).abs() < 1e-9);
    }

    #[test]
    fn rejects_nan_and_steps_after_the_end() {
        let mut t = task();
        t.reset_with(V3::zeros(), V3::zeros());
        assert!(t.step(&[f64::NAN, 5.0, 5.0, 5.0]).is_err());
        let mut last = None;
        for _ in 0..200 {
            let s = t.step(&[0.1; 4]).unwrap();
            if s.done() {
                last = Some((t.t(), s));
                break;
            }
        }
        let (n, s) = last.unwrap();
        assert_eq!(n, 119, "free fall crashes on step 119");
        assert!(s.terminated && !s.truncated);
        assert!(t.step(&[5.0; 4]).is_err());
    }
}
