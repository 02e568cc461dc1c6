//! Disturbance scenarios of `wac eval`: seeded perturbations of the simulator.
//!
//! Each scenario is drawn once per episode from the episode's seed (stream `"scenario"`), so
//! it is the same for every model and reproducible, and never depends on what the policy does.
//! Parameters come from the `[eval.*]` tables of the configuration.
//!
//! | scenario | what changes | recovery is timed from |
//! | --- | --- | --- |
//! | `nominal` | nothing | 0 (settling after the start kick) |
//! | `gust` | a world-frame force: horizontal mean `force` N in a direction drawn uniformly on the circle, times a raised-cosine envelope (ramps of `rise` s) from `start` for `duration` s, plus first-order low-pass turbulence of std `turbulence` N per axis (correlation time `correlation` s), also times the envelope | the gust's end, `start + duration` |
//! | `impulse` | a constant force of `impulse / (n dt)` N for n = max(1, round(`duration`/dt)) steps from `time`, in a direction drawn uniformly on the sphere (the momentum given is exactly `impulse` N s) | the push's end |
//! | `payload` | the airframe mass grows by `mass` kg and its centre of gravity moves towards the payload, hung `offset` m off-centre in a horizontal direction drawn uniformly; inertia is unchanged. The controller is not told | 0 |
//! | `weak-motor` | from `start`, rotor `motor` (or one drawn uniformly per episode) produces `scale` of its thrust | `start` |
//! | `sensor-noise` | the observation the policy sees gets zero-mean Gaussian noise, independent per step and channel (std per channel group); the simulator and the metrics keep the true state. Drawn from the stream `"sensor-noise"` | 0 |
//!
//! With `eval.perturb = [lo, hi]` (transfer), every episode first draws its own airframe from
//! the stream `"perturb"` of its seed ([`crate::perturb::perturb_airframe`]), whatever the
//! scenario; a payload is added to that airframe.
//!
//! Times are rounded to whole control steps: a disturbance starting at `start` acts from sample
//! k0 = round(start / dt) on, that is during steps k0 + 1, k0 + 2, ...

use std::f64::consts::TAU;

use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use crate::config::{Airframe, Config, Scenario};
use crate::seeding::{self, Rng};
use crate::sim::{Disturbance, V3};
use crate::task::{OBS_DIM, Obs};

/// Sample index at which a disturbance starting at `time` seconds begins to act.
fn onset_step(time: f64, dt: f64) -> usize {
    (time / dt).round().max(0.0) as usize
}

/// Standard deviation of the sensor noise of each observation channel.
fn noise_std(config: &Config) -> [f64; OBS_DIM] {
    let n = &config.eval.sensor_noise;
    let mut s = [0.0; OBS_DIM];
    s[0..3].fill(n.velocity);
    s[3..6].fill(n.position);
    s[6..9].fill(n.accel);
    s[9..12].fill(n.gyro);
    s[12..15].fill(n.angle);
    s[15] = n.height;
    s
}

/// A scenario as drawn for one episode.
#[derive(Clone, Debug)]
pub struct EpisodeScenario {
    kind: Scenario,
    /// External world force during step k (index k - 1), N.
    force: Vec<V3>,
    /// The weak rotor, its thrust scale, and the sample from which it is weak.
    weak: Option<(usize, f64, usize)>,
    /// Noise generator and per-channel standard deviations.
    noise: Option<(Rng, [f64; OBS_DIM])>,
    /// Airframe of the episode (the payload changes it).
    airframe: Airframe,
    onset: usize,
    recovery_from: usize,
}

impl EpisodeScenario {
    /// Draw `kind` for one episode of `steps` control steps with seed `episode_seed`.
    pub fn new(config: &Config, kind: Scenario, episode_seed: u64, steps: usize) -> Self {
        let dt = config.airframe.control_dt;
        let mut rng = seeding::stream(episode_seed, "scenario");
        let mut sc = EpisodeScenario {
            kind,
            force: vec![V3::zeros(); steps],
            weak: None,
            noise: None,
            airframe: config.airframe.clone(),
            onset: 0,
            recovery_from: 0,
        };
        let e = &config.eval;
        if e.perturb[1] > 0.0 {
            // Transfer: this episode's vehicle, drawn from its own stream.
            sc.airframe = crate::perturb::perturb_airframe(
                &config.airframe,
                e.perturb,
                &mut seeding::stream(episode_seed, "perturb"),
            );
        }
        match kind {
            Scenario::Nominal => {}
            Scenario::Gust => {
                let g = &e.gust;
                let theta = rng.random::<f64>() * TAU;
                let mean = g.force * V3::new(theta.cos(), theta.sin(), 0.0);
                // First-order low-pass turbulence with stationary std `turbulence`.
                let a = (-dt / g.correlation).exp();
                let b = (1.0 - a * a).sqrt();
                let mut normal = || -> V3 { V3::from_fn(|_, _| StandardNormal.sample(&mut rng)) };
                let mut turb = g.turbulence * normal();
                for (i, f) in sc.force.iter_mut().enumerate() {
                    // Step i + 1 runs from time i dt.
                    let env = gust_envelope(i as f64 * dt, g.start, g.duration, g.rise);
                    *f = env * (mean + turb);
                    turb = a * turb + b * g.turbulence * normal();
                }
                sc.onset = onset_step(g.start, dt);
                sc.recovery_from = onset_step(g.start + g.duration, dt);
            }
            Scenario::Impulse => {
                let p = &e.impulse;
                // Uniform on the sphere: z uniform in [-1, 1], azimuth uniform.
                let z = 2.0 * rng.random::<f64>() - 1.0;
                let phi = rng.random::<f64>() * TAU;
                let r = (1.0 - z * z).max(0.0).sqrt();
                let dir = V3::new(r * phi.cos(), r * phi.sin(), z);
                let n = ((p.duration / dt).round() as usize).max(1);
                let k0 = onset_step(p.time, dt);
                let f = p.impulse / (n as f64 * dt) * dir;
                for slot in sc.force.iter_mut().skip(k0).take(n) {
                    *slot = f;
                }
                sc.onset = k0;
                sc.recovery_from = k0 + n;
            }
            Scenario::Payload => {
                let p = &e.payload;
                let theta = rng.random::<f64>() * TAU;
                let at = [p.offset * theta.cos(), p.offset * theta.sin(), 0.0];
                let m0 = sc.airframe.mass;
                let m = m0 + p.mass;
                for (c, x) in sc.airframe.cog_offset.iter_mut().zip(at) {
                    *c = (m0 * *c + p.mass * x) / m;
                }
                sc.airframe.mass = m;
            }
            Scenario::WeakMotor => {
                let w = &e.weak_motor;
                let motor = match usize::try_from(w.motor) {
                    Ok(i) => i.min(3),
                    Err(_) => rng.random_range(0..4usize),
                };
                let k0 = onset_step(w.start, dt);
                sc.weak = Some((motor, w.scale, k0));
                sc.onset = k0;
                sc.recovery_from = k0;
            }
            Scenario::SensorNoise => {
                sc.noise = Some((
                    seeding::stream(episode_seed, "sensor-noise"),
                    noise_std(config),
                ));
            }
        }
        sc
    }

    /// Which scenario this is.
    pub fn kind(&self) -> Scenario {
        self.kind
    }

    /// The airframe the episode flies (differs from the configuration's for `payload` and
    /// under `eval.perturb`).
    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    /// Sample index from which the disturbance acts.
    pub fn onset(&self) -> usize {
        self.onset
    }

    /// Sample index recovery is timed from: the end of a transient disturbance (gust,
    /// impulse), the start of a persistent one, 0 for those active from the start.
    pub fn recovery_from(&self) -> usize {
        self.recovery_from.min(self.force.len())
    }

    /// The disturbance during step `k` (1-based: the step about to be taken).
    pub fn disturbance(&self, k: usize) -> Disturbance {
        let mut d = Disturbance::default();
        if let Some(f) = k.checked_sub(1).and_then(|i| self.force.get(i)) {
            d.force_world = *f;
        }
        if let Some((motor, scale, k0)) = self.weak
            && k > k0
        {
            d.thrust_scale[motor] = scale;
        }
        d
    }

    /// The weak rotor, if any.
    pub fn weak_motor(&self) -> Option<usize> {
        self.weak.map(|w| w.0)
    }

    /// What the policy sees: the true observation, plus noise under `sensor-noise`.
    pub fn observe(&mut self, obs: &Obs) -> Obs {
        match &mut self.noise {
            None => *obs,
            Some((rng, std)) => {
                let mut o = *obs;
                for (x, s) in o.iter_mut().zip(std.iter()) {
                    let n: f64 = StandardNormal.sample(rng);
                    *x += s * n;
                }
                o
            }
        }
    }
}

/// Envelope of the gust at time `t` (s): 0 outside `[start, start + duration)`, raised-cosine
/// ramps of `rise` seconds at both ends, 1 in between.
pub fn gust_envelope(t: f64, start: f64, duration: f64, rise: f64) -> f64 {
    let u = t - start;
    if u < 0.0 || u >= duration {
        return 0.0;
    }
    let ramp = |x: f64| 0.5 * (1.0 - (std::f64::consts::PI * x / rise).cos());
    if rise > 0.0 && u < rise {
        ramp(u)
    } else if rise > 0.0 && duration - u < rise {
        ramp(duration - u)
    } else {
        1.0
    }
}

/// A one-line description of a scenario with its parameters, for reports.
pub fn describe(config: &Config, kind: Scenario) -> String {
    let e = &config.eval;
    match kind {
        Scenario::Nominal => "nominal: no disturbance".to_string(),
        Scenario::Gust => format!(
            "gust: {} N horizontal wind in a random direction from {} s for {} s ({} s ramps), \
             turbulence {} N per axis (correlation {} s)",
            e.gust.force,
            e.gust.start,
            e.gust.duration,
            e.gust.rise,
            e.gust.turbulence,
            e.gust.correlation
        ),
        Scenario::Impulse => format!(
            "impulse: {} N s push in a random direction at {} s over {} s",
            e.impulse.impulse, e.impulse.time, e.impulse.duration
        ),
        Scenario::Payload => format!(
            "payload: +{} kg hung {} m off-centre in a random direction, unknown to the controller",
            e.payload.mass, e.payload.offset
        ),
        Scenario::WeakMotor => {
            let which = if e.weak_motor.motor < 0 {
                "a random rotor".to_string()
            } else {
                format!("rotor {}", e.weak_motor.motor)
            };
            format!(
                "weak-motor: {which} at {}% thrust from {} s",
                e.weak_motor.scale * 100.0,
                e.weak_motor.start
            )
        }
        Scenario::SensorNoise => {
            let n = &e.sensor_noise;
            format!(
                "sensor-noise: Gaussian observation noise, std velocity {} m/s, position {} m, \
                 accel {} m/s^2, gyro {} rad/s, angles {} rad, height {} m",
                n.velocity, n.position, n.accel, n.gyro, n.angle, n.height
            )
        }
    }
}

/// Onset of the scenario in seconds from the episode start (before rounding to steps).
pub fn onset_seconds(config: &Config, kind: Scenario) -> f64 {
    match kind {
        Scenario::Gust => config.eval.gust.start,
        Scenario::Impulse => config.eval.impulse.time,
        Scenario::WeakMotor => config.eval.weak_motor.start,
        Scenario::Nominal | Scenario::Payload | Scenario::SensorNoise => 0.0,
    }
}
