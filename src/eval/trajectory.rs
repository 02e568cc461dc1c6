//! One recorded evaluation episode: the true state of the vehicle at every control step.
//!
//! A [`Trajectory`] is what the metrics, the figures and the MCAP log are computed from, so
//! each of them is a pure function of recorded data (a flight log can be turned into the same
//! type later). Sample 0 is the state just after the reset; sample k is the state after
//! control step k, with the voltages, external force and reward of that step.

use serde::Serialize;

use crate::sim::{State, V3};
use crate::task::{OBS_HEIGHT, OBS_PITCH, OBS_ROLL, OBS_YAW, observe_state};

/// The state of the vehicle at one control step, and what happened during that step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Sample {
    /// Time since the episode start, s.
    pub t: f64,
    /// Position relative to the start point, world frame (z up), m.
    pub pos: [f64; 3],
    /// Height above the floor, m.
    pub height: f64,
    /// Velocity, world frame, m/s.
    pub vel: [f64; 3],
    /// Body rates (FLU), rad/s.
    pub rates: [f64; 3],
    /// Pitch (rotation about body y), rad.
    pub pitch: f64,
    /// Roll (rotation about body x), rad.
    pub roll: f64,
    /// Yaw (rotation about world z), rad.
    pub yaw: f64,
    /// Motor voltages applied during the step that ended here, V (zero in sample 0).
    pub volts: [f64; 4],
    /// Total electrical power of the last sub-step, W.
    pub power: f64,
    /// External force on the vehicle during the step, world frame, N.
    pub force: [f64; 3],
    /// Reward of the step (zero in sample 0).
    pub reward: f64,
    /// The episode ended in a crash at this step.
    pub terminated: bool,
}

impl Sample {
    /// Sample a simulator state at time `t` (s); `start_height` (m) is the height of the
    /// start point above the floor. The step fields (volts, force, reward, terminated) are
    /// left at zero for the caller to fill.
    pub fn from_state(t: f64, s: &State, start_height: f64) -> Sample {
        let o = observe_state(s, start_height);
        Sample {
            t,
            pos: s.p.into(),
            height: o[OBS_HEIGHT],
            vel: s.v.into(),
            rates: s.omega.into(),
            pitch: o[OBS_PITCH],
            roll: o[OBS_ROLL],
            yaw: o[OBS_YAW],
            power: s.power,
            ..Sample::default()
        }
    }

    /// Horizontal distance from the start point, m.
    pub fn horizontal_distance(&self) -> f64 {
        self.pos[0].hypot(self.pos[1])
    }

    /// Speed, m/s.
    pub fn speed(&self) -> f64 {
        V3::from(self.vel).norm()
    }

    /// Magnitude of the body rate, rad/s.
    pub fn rate(&self) -> f64 {
        V3::from(self.rates).norm()
    }
}

/// One evaluation episode of one model.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Trajectory {
    /// Index of the evaluation episode (the same index means the same start for every model).
    pub episode: usize,
    /// The episode's derived seed.
    pub seed: u64,
    /// Control step, s.
    pub dt: f64,
    /// Steps the episode was to last (its time limit).
    pub planned_steps: usize,
    /// Target height above the floor, m.
    pub target_height: f64,
    /// Sample 0 is the reset state; sample k the state after step k.
    pub samples: Vec<Sample>,
    /// The simulator fault behind a crash, if any.
    pub fault: Option<String>,
}

impl Trajectory {
    /// Control steps flown.
    pub fn steps(&self) -> usize {
        self.samples.len().saturating_sub(1)
    }

    /// The episode ended in a crash.
    pub fn crashed(&self) -> bool {
        self.samples.last().is_some_and(|s| s.terminated)
    }

    /// Sum of the step rewards.
    pub fn total_reward(&self) -> f64 {
        self.samples.iter().skip(1).map(|s| s.reward).sum()
    }

    /// The last sample (the reset state if no step was flown).
    pub fn last(&self) -> Option<&Sample> {
        self.samples.last()
    }
}
