//! `wac tune`: the PID gains of an airframe, by a documented, deterministic procedure.
//!
//! 1. **Transfer** ([`transferred_gains`]): the paper's gains (`configs/wac.toml`, tuned on
//!    RLSchool's airframe) are carried over by matching the linearised closed loop at hover.
//!    Each loop's gain is scaled so that it commands the same acceleration per unit of error
//!    on the new airframe as on RLSchool's: altitude by the vertical acceleration per unit of
//!    command, 4 s / m (s = dT/du per rotor at the hover command); attitude by the angular
//!    acceleration per unit of command, s sum|y_i| / J_xx for roll and s sum|x_i| / J_yy for
//!    pitch (their geometric mean: one attitude gain serves both); the position loop (rad/m) is
//!    unchanged, since a tilt gives the same acceleration g tan(tilt) on every airframe. Yaw-rate
//!    damping (`kd_yaw`, off on RLSchool's airframe, where yaw torque exists only while rotors
//!    accelerate) is set so that the yaw rate decays at the rate RLSchool's `kd_att` damps roll:
//!    kd_yaw = rate / (4 s k_m / J_zz).
//! 2. **Search** ([`tune`]): a coordinate search from the transferred gains. Each round tries,
//!    for each of the eight gains in turn, the multipliers [`MULTIPLIERS`]; a trial replaces the
//!    incumbent only if it strictly lowers the objective: the mean hover error, the distance
//!    from the hover target sqrt(dxy^2 + dz^2) in m, over steps 201-1000 of `episodes` seeded
//!    episodes of the hover task (1000 steps), every step after a crash counting
//!    [`CRASH_ERROR`] m. (The task's return would not do: it has no horizontal position term,
//!    and the search then drops the position loop.) The kicks are drawn from
//!    `seeding::stream(seed + i, "tune-kick")`, i = 0..episodes (defaults: 20 episodes, seed
//!    1000000, 3 rounds), so the search never sees the kicks of the tests (`"sim-kick"`, seeds
//!    0-99).
//!
//! Everything is deterministic: the same configuration and options give the same gains.

use crate::config::{Airframe, Config, ConfigBuilder, MotorModel, PidConfig};
use crate::policy::{PidPolicy, Policy};
use crate::seeding;
use crate::task::HoverTask;

/// The hover error of a step after a crash, m.
pub const CRASH_ERROR: f64 = 10.0;

/// Steps of the start-kick recovery left out of the objective.
pub const SETTLE_STEPS: usize = 200;

/// The multipliers a round of the search tries on each gain.
pub const MULTIPLIERS: [f64; 4] = [0.5, 0.7, 1.4, 2.0];

/// The gains the search adjusts, by name.
pub const TUNED: [&str; 8] = [
    "kp_z", "ki_z", "kd_z", "kp_att", "kd_att", "kd_yaw", "kp_xy", "kd_xy",
];

/// Options of the search.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneOptions {
    /// Episodes of the objective.
    pub episodes: u64,
    /// Seed of the first episode's kick (episode i uses `seed + i`).
    pub seed: u64,
    /// Rounds of the coordinate search (0: the transferred gains only).
    pub rounds: usize,
}

impl Default for TuneOptions {
    fn default() -> Self {
        TuneOptions {
            episodes: 20,
            seed: 1_000_000,
            rounds: 3,
        }
    }
}

/// The objective of one set of gains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Score {
    /// Mean hover error over the steady steps, m (the objective: lower is better).
    pub error: f64,
    /// Mean episode return of the hover task (reported, not optimised).
    pub mean_return: f64,
    /// Episodes that crashed.
    pub crashes: u64,
}

/// What [`tune`] found.
#[derive(Clone, Debug, PartialEq)]
pub struct TuneResult {
    /// The transferred gains (step 1) and their score.
    pub start: (PidConfig, Score),
    /// The best gains found (step 2) and their score.
    pub best: (PidConfig, Score),
    /// Objective evaluations made.
    pub evaluations: usize,
}

/// dT/du per rotor at the hover command, N per unit of command (volts or throttle).
fn thrust_slope(a: &Airframe) -> f64 {
    match a.motor_model {
        MotorModel::Rlschool => {
            let w_h = (a.mass * a.gravity / (4.0 * a.thrust_coeffs[0])).sqrt();
            2.0 * a.thrust_coeffs[0] * w_h / a.motor_constant
        }
        MotorModel::Throttle => {
            let [_, c1, c2] = a.throttle.thrust_curve;
            c1 + 2.0 * c2 * a.hover_command()
        }
    }
}

/// Vertical, attitude and yaw acceleration per unit of command at hover.
fn authority(a: &Airframe) -> (f64, f64, f64) {
    let s = thrust_slope(a);
    let vertical = 4.0 * s / a.mass;
    let sum_x: f64 = a.rotor_positions.iter().map(|r| r[0].abs()).sum();
    let sum_y: f64 = a.rotor_positions.iter().map(|r| r[1].abs()).sum();
    let roll = s * sum_y / a.inertia[0];
    let pitch = s * sum_x / a.inertia[1];
    let yaw = match a.motor_model {
        MotorModel::Rlschool => 0.0,
        MotorModel::Throttle => 4.0 * s * a.throttle.yaw_torque / a.inertia[2],
    };
    (vertical, (roll * pitch).sqrt(), yaw)
}

/// Step 1: the paper's gains carried over to `airframe` by matching the linearised loops.
pub fn transferred_gains(airframe: &Airframe) -> PidConfig {
    let paper = Config::embedded();
    let (v0, att0, _) = authority(&paper.airframe);
    let (v1, att1, yaw1) = authority(airframe);
    let p = &paper.pid;
    let kz = v0 / v1;
    let ka = att0 / att1;
    let damping = p.gains.kd_att * att0;
    let mut out = p.clone();
    let g = &mut out.gains;
    g.kp_z *= kz;
    g.ki_z *= kz;
    g.kd_z *= kz;
    g.kp_att *= ka;
    g.kd_att *= ka;
    out.kd_yaw = if yaw1 > 0.0 { damping / yaw1 } else { 0.0 };
    out
}

fn get(p: &PidConfig, name: &str) -> f64 {
    let g = &p.gains;
    match name {
        "kp_z" => g.kp_z,
        "ki_z" => g.ki_z,
        "kd_z" => g.kd_z,
        "kp_att" => g.kp_att,
        "kd_att" => g.kd_att,
        "kd_yaw" => p.kd_yaw,
        "kp_xy" => g.kp_xy,
        _ => g.kd_xy,
    }
}

fn set(p: &mut PidConfig, name: &str, x: f64) {
    let g = &mut p.gains;
    match name {
        "kp_z" => g.kp_z = x,
        "ki_z" => g.ki_z = x,
        "kd_z" => g.kd_z = x,
        "kp_att" => g.kp_att = x,
        "kd_att" => g.kd_att = x,
        "kd_yaw" => p.kd_yaw = x,
        "kp_xy" => g.kp_xy = x,
        _ => g.kd_xy = x,
    }
}

/// The objective of `pid` on `config`'s task (see the module documentation).
pub fn score(config: &Config, pid: &PidConfig, opts: &TuneOptions) -> Score {
    let mut c = config.clone();
    c.pid = pid.clone();
    let steps = c.task.episode_steps;
    let mut task = HoverTask::new(&c);
    let mut policy = PidPolicy::nominal(&c);
    let (mut total, mut crashes, mut err, mut n) = (0.0, 0, 0.0, 0usize);
    for i in 0..opts.episodes {
        let mut obs = task.reset(&mut seeding::stream(opts.seed + i, "tune-kick"));
        policy.reset();
        loop {
            // The PID's output is finite for a finite observation; a fault ends the episode.
            let step = task.step(&policy.act(&obs));
            let crashed = match &step {
                Ok(s) => s.terminated,
                Err(_) => true,
            };
            if let Ok(s) = &step {
                total += s.reward;
                obs = s.obs;
            }
            if crashed {
                crashes += 1;
                let left = steps.saturating_sub(task.t().max(SETTLE_STEPS));
                err += CRASH_ERROR * left as f64;
                n += left;
                break;
            }
            if task.t() > SETTLE_STEPS {
                let p = task.quad.state.p;
                let dz = task.height() - c.task.target_height;
                err += (p.x * p.x + p.y * p.y + dz * dz).sqrt();
                n += 1;
            }
            if step.as_ref().is_ok_and(|s| s.done()) {
                break;
            }
        }
    }
    Score {
        error: err / n.max(1) as f64,
        mean_return: total / opts.episodes.max(1) as f64,
        crashes,
    }
}

/// Steps 1 and 2 on `config`'s airframe and task.
pub fn tune(config: &Config, opts: &TuneOptions) -> TuneResult {
    let start = transferred_gains(&config.airframe);
    let start_score = score(config, &start, opts);
    let (mut best, mut best_score) = (start.clone(), start_score);
    let mut evaluations = 1;
    for _ in 0..opts.rounds {
        for name in TUNED {
            let base = get(&best, name);
            if base == 0.0 {
                continue;
            }
            let mut round_best = None;
            for m in MULTIPLIERS {
                let mut trial = best.clone();
                set(&mut trial, name, base * m);
                let s = score(config, &trial, opts);
                evaluations += 1;
                let incumbent = round_best
                    .as_ref()
                    .map_or(best_score, |(_, s): &(_, Score)| *s);
                if s.error < incumbent.error {
                    round_best = Some((trial, s));
                }
            }
            if let Some((p, s)) = round_best {
                best = p;
                best_score = s;
            }
        }
    }
    TuneResult {
        start: (start, start_score),
        best: (best, best_score),
        evaluations,
    }
}

/// The tuned gains as a `[pid]` table (six significant digits), ready for an airframe file.
pub fn pid_toml(p: &PidConfig) -> String {
    let mut out = String::from("[pid]\n");
    for name in TUNED {
        out.push_str(&format!("{name} = {}\n", sig6(get(p, name))));
    }
    out
}

fn sig6(x: f64) -> String {
    let s = format!("{x:.5e}");
    // Round trip through the number so that e.g. 2.00000e-1 prints as 0.2.
    let v: f64 = s.parse().unwrap_or(x);
    format!("{v}")
}

/// Build the configuration `wac tune` tunes: the embedded defaults and `layers` (name, text).
pub fn config_with(layers: &[(&str, &str)]) -> crate::Result<Config> {
    let mut b = ConfigBuilder::new();
    for (name, text) in layers {
        b.overlay_str(text, name)?;
    }
    b.build()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transfer_keeps_the_paper_gains_on_the_paper_airframe() {
        let c = Config::embedded();
        let p = transferred_gains(&c.airframe);
        for name in TUNED {
            assert!(
                (get(&p, name) - get(&c.pid, name)).abs() < 1e-12 * get(&c.pid, name).max(1.0),
                "{name}"
            );
        }
        assert_eq!(p.kd_yaw, 0.0);
    }

    #[test]
    fn search_is_deterministic_and_never_worse() {
        let c = config_with(&[("crazyflie", crate::config::AIRFRAMES[0].1)]).unwrap();
        let opts = TuneOptions {
            episodes: 2,
            seed: 7,
            rounds: 1,
        };
        let a = tune(&c, &opts);
        let b = tune(&c, &opts);
        assert_eq!(a, b);
        assert!(a.best.1.error <= a.start.1.error);
        assert_eq!(a.evaluations, 1 + TUNED.len() * MULTIPLIERS.len());
        assert!(pid_toml(&a.best.0).starts_with("[pid]\nkp_z = "));
    }
}
