//! Hover metrics: pure functions of recorded trajectories.
//!
//! Nothing here runs the simulator, so every number can be checked by hand on a small
//! synthetic trajectory, and the trainer's periodic evaluation and `wac fly`'s hover report
//! can reuse the same definitions.
//!
//! Conventions:
//!
//! * Steps are counted from 1; sample k of a [`Trajectory`] is the state after step k. A window
//!   `(from, to]` holds the steps k with `from < k <= to`. The steady window is
//!   `(settle_steps, planned_steps]`: with the defaults, steps 201-1000 (the last 800, Python's
//!   `[200:1000]` on per-step rows). The full window is `(0, planned_steps]`.
//! * Statistics over several episodes pool every step of every episode in the window (as
//!   docs/method.md §5.2 does); a crashed episode contributes the steps it flew.
//! * Standard deviations are population deviations (divided by n).
//! * Deviations: x and y against the start point, z as height minus the target height.
//! * "In the band" is |height - target| < band, strictly, as in the reward.

use serde::Serialize;

use super::trajectory::{Sample, Trajectory};

/// A value per world axis.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PerAxis<T> {
    /// x (world, the start point's forward).
    pub x: T,
    /// y (world, left).
    pub y: T,
    /// z (world, up).
    pub z: T,
}

impl<T> PerAxis<T> {
    /// From an array in x, y, z order.
    pub fn from_array([x, y, z]: [T; 3]) -> Self {
        PerAxis { x, y, z }
    }
}

/// Deviation statistics of one axis, m.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Deviation {
    /// Mean of |deviation|, m.
    pub mean_abs: f64,
    /// Root mean square of the deviation, m.
    pub rms: f64,
    /// Largest |deviation|, m.
    pub max_abs: f64,
}

/// Mean and population standard deviation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

/// Amplitude of an angle, degrees.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Amplitude {
    /// Largest |angle|, degrees.
    pub max_abs_deg: f64,
    /// Population standard deviation of the angle, degrees.
    pub std_deg: f64,
}

/// How hard the motors work.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Effort {
    /// Mean over steps and motors of |U - U_hover|, V (U_hover of the nominal airframe).
    pub mean_abs_hover_offset: f64,
    /// Mean electrical power, W.
    pub mean_power: f64,
    /// Mean over steps and motors of |U_k - U_(k-1)|, V per control step (chatter).
    pub mean_abs_change: f64,
}

/// Statistics of the flight over one window of steps, pooled over episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FlightStats {
    /// Number of (episode, step) samples pooled.
    pub samples: usize,
    /// Deviation per axis: x, y from the start point, z from the target height, m.
    pub deviation: PerAxis<Deviation>,
    /// Mean horizontal distance from the start point, m.
    pub mean_horizontal_distance: f64,
    /// World velocity per axis, m/s.
    pub velocity: PerAxis<MeanStd>,
    /// Pitch amplitude.
    pub pitch: Amplitude,
    /// Roll amplitude.
    pub roll: Amplitude,
    /// Control effort.
    pub effort: Effort,
}

/// The hover-success rule (issue 4): no crash, and inside the height band for at least
/// `success_fraction` of the steady-window steps.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HoverCriterion {
    /// Steps left out at the start (the steady window is `(settle_steps, planned_steps]`).
    pub settle_steps: usize,
    /// Half-width of the height band, m.
    pub band: f64,
    /// Least fraction of steady-window steps inside the band.
    pub success_fraction: f64,
}

impl HoverCriterion {
    /// The rule of a configuration: `eval.settle_steps`, `task.band`, `eval.success_fraction`.
    pub fn new(config: &crate::config::Config) -> Self {
        HoverCriterion {
            settle_steps: config.eval.settle_steps,
            band: config.task.band,
            success_fraction: config.eval.success_fraction,
        }
    }
}

/// Every metric of one model over its evaluation episodes.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct HoverMetrics {
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes that ended in a crash.
    pub crashes: usize,
    /// Mean episode return.
    pub mean_return: f64,
    /// Population standard deviation of the episode return.
    pub std_return: f64,
    /// Mean episode length, steps.
    pub mean_length: f64,
    /// Fraction of steady-window steps inside the band, pooled over episodes; steps a
    /// crashed episode did not fly count as outside.
    pub time_in_band: f64,
    /// Horizontal hold: fraction of steady-window steps within [`HOLD_RADIUS`] of the target
    /// horizontally, pooled over episodes; steps a crashed episode did not fly count as
    /// outside.
    pub horizontal_hold: f64,
    /// Hover success: no crash and `time_in_band >= success_fraction`.
    pub hover_success: bool,
    /// Episodes that pass the rule on their own.
    pub successful_episodes: usize,
    /// Horizontal distance from the start point at the last step, mean over episodes, m.
    pub final_drift_mean: f64,
    /// Horizontal distance from the start point at the last step, largest, m.
    pub final_drift_max: f64,
    /// Statistics over the steady window.
    pub steady: FlightStats,
    /// Statistics over every step.
    pub full: FlightStats,
}

/// Running sums for a mean, RMS and max of |x|.
#[derive(Clone, Copy, Debug)]
struct Acc {
    n: usize,
    sum: f64,
    sum_abs: f64,
    sum_sq: f64,
    max_abs: f64,
}

impl Acc {
    fn new() -> Self {
        Acc {
            n: 0,
            sum: 0.0,
            sum_abs: 0.0,
            sum_sq: 0.0,
            max_abs: f64::NEG_INFINITY,
        }
    }
    fn push(&mut self, x: f64) {
        self.n += 1;
        self.sum += x;
        self.sum_abs += x.abs();
        self.sum_sq += x * x;
        self.max_abs = self.max_abs.max(x.abs());
    }
    fn n(&self) -> f64 {
        self.n as f64
    }
    fn mean(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n()
        }
    }
    fn mean_abs(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum_abs / self.n()
        }
    }
    fn rms(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            (self.sum_sq / self.n()).sqrt()
        }
    }
    fn std(&self) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        let m = self.mean();
        (self.sum_sq / self.n() - m * m).max(0.0).sqrt()
    }
    fn max_abs(&self) -> f64 {
        if self.n == 0 { f64::NAN } else { self.max_abs }
    }
    fn deviation(&self) -> Deviation {
        Deviation {
            mean_abs: self.mean_abs(),
            rms: self.rms(),
            max_abs: self.max_abs(),
        }
    }
    fn mean_std(&self) -> MeanStd {
        MeanStd {
            mean: self.mean(),
            std: self.std(),
        }
    }
    fn amplitude_deg(&self) -> Amplitude {
        Amplitude {
            max_abs_deg: self.max_abs().to_degrees(),
            std_deg: self.std().to_degrees(),
        }
    }
}

/// The samples of steps `from < k <= to` that the trajectory has.
fn window(t: &Trajectory, from: usize, to: usize) -> impl Iterator<Item = (usize, &Sample)> {
    t.samples
        .iter()
        .enumerate()
        .skip(from + 1)
        .take(to.saturating_sub(from))
}

/// Flight statistics over the steps `from < k <= to` of every trajectory, pooled.
/// `hover_voltage` (V) is the reference of the control effort.
pub fn flight_stats(
    trajs: &[Trajectory],
    from: usize,
    to: usize,
    hover_voltage: f64,
) -> FlightStats {
    let mut dev = [Acc::new(); 3];
    let mut vel = [Acc::new(); 3];
    let mut horiz = Acc::new();
    let mut pitch = Acc::new();
    let mut roll = Acc::new();
    let mut offset = Acc::new();
    let mut power = Acc::new();
    let mut change = Acc::new();
    for t in trajs {
        for (k, s) in window(t, from, to) {
            dev[0].push(s.pos[0]);
            dev[1].push(s.pos[1]);
            dev[2].push(s.height - t.target_height);
            for (a, v) in vel.iter_mut().zip(s.vel) {
                a.push(v);
            }
            horiz.push(s.horizontal_distance());
            pitch.push(s.pitch);
            roll.push(s.roll);
            power.push(s.power);
            for u in s.volts {
                offset.push(u - hover_voltage);
            }
            // Sample 0 has no voltages, so the first change is that of step 2.
            if k >= 2 {
                let prev = &t.samples[k - 1];
                for (u, p) in s.volts.iter().zip(prev.volts) {
                    change.push(u - p);
                }
            }
        }
    }
    FlightStats {
        samples: horiz.n,
        deviation: PerAxis::from_array(dev.map(|a| a.deviation())),
        mean_horizontal_distance: horiz.mean(),
        velocity: PerAxis::from_array(vel.map(|a| a.mean_std())),
        pitch: pitch.amplitude_deg(),
        roll: roll.amplitude_deg(),
        effort: Effort {
            mean_abs_hover_offset: offset.mean_abs(),
            mean_power: power.mean(),
            mean_abs_change: change.mean_abs(),
        },
    }
}

/// Steps of the steady window of a trajectory that are inside the band, and the window's
/// planned length (steps a crash cut off count as outside).
pub fn in_band_count(t: &Trajectory, rule: &HoverCriterion) -> (usize, usize) {
    let planned = t.planned_steps.saturating_sub(rule.settle_steps);
    let inside = window(t, rule.settle_steps, t.planned_steps)
        .filter(|(_, s)| (s.height - t.target_height).abs() < rule.band)
        .count();
    (inside, planned)
}

/// Radius of the horizontal hold, m: a step holds if the vehicle is this close to the target
/// horizontally.
pub const HOLD_RADIUS: f64 = 0.5;

/// Fraction of the steady window within [`HOLD_RADIUS`] of the target horizontally, pooled
/// over the trajectories (steps a crash cut off count as outside).
pub fn horizontal_hold(trajs: &[Trajectory], rule: &HoverCriterion) -> f64 {
    let (inside, planned) = trajs.iter().fold((0, 0), |(i, p), t| {
        let planned = t.planned_steps.saturating_sub(rule.settle_steps);
        let inside = window(t, rule.settle_steps, t.planned_steps)
            .filter(|(_, s)| s.horizontal_distance() < HOLD_RADIUS)
            .count();
        (i + inside, p + planned)
    });
    if planned == 0 {
        f64::NAN
    } else {
        inside as f64 / planned as f64
    }
}

/// Fraction of the steady window inside the band, pooled over the trajectories.
pub fn time_in_band(trajs: &[Trajectory], rule: &HoverCriterion) -> f64 {
    let (inside, planned) = trajs.iter().fold((0, 0), |(i, p), t| {
        let (a, b) = in_band_count(t, rule);
        (i + a, p + b)
    });
    if planned == 0 {
        f64::NAN
    } else {
        inside as f64 / planned as f64
    }
}

/// Hover success (issue 4): no trajectory crashed, and the pooled time in band is at least
/// `rule.success_fraction`. False for no trajectories.
pub fn hover_success(trajs: &[Trajectory], rule: &HoverCriterion) -> bool {
    !trajs.is_empty()
        && !trajs.iter().any(Trajectory::crashed)
        && time_in_band(trajs, rule) >= rule.success_fraction
}

/// Every metric of one model's trajectories. `hover_voltage` (V) is the nominal hover voltage,
/// the reference of the control effort.
pub fn hover_metrics(
    trajs: &[Trajectory],
    rule: &HoverCriterion,
    hover_voltage: f64,
) -> HoverMetrics {
    let mut ret = Acc::new();
    let mut len = Acc::new();
    let mut drift = Acc::new();
    for t in trajs {
        ret.push(t.total_reward());
        len.push(t.steps() as f64);
        drift.push(t.last().map_or(f64::NAN, Sample::horizontal_distance));
    }
    let planned = trajs.iter().map(|t| t.planned_steps).max().unwrap_or(0);
    HoverMetrics {
        episodes: trajs.len(),
        crashes: trajs.iter().filter(|t| t.crashed()).count(),
        mean_return: ret.mean(),
        std_return: ret.std(),
        mean_length: len.mean(),
        time_in_band: time_in_band(trajs, rule),
        horizontal_hold: horizontal_hold(trajs, rule),
        hover_success: hover_success(trajs, rule),
        successful_episodes: trajs
            .iter()
            .filter(|t| hover_success(std::slice::from_ref(*t), rule))
            .count(),
        final_drift_mean: drift.mean(),
        final_drift_max: drift.max_abs(),
        steady: flight_stats(trajs, rule.settle_steps, planned, hover_voltage),
        full: flight_stats(trajs, 0, planned, hover_voltage),
    }
}

/// When a vehicle counts as recovered: inside the height band, slow and not turning.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RecoveryCriterion {
    /// Half-width of the height band, m.
    pub band: f64,
    /// Largest speed, m/s.
    pub speed: f64,
    /// Largest body rate, rad/s.
    pub rate: f64,
}

impl RecoveryCriterion {
    /// The rule of a configuration: `task.band`, `eval.recovery_speed`, `eval.recovery_rate`.
    pub fn new(config: &crate::config::Config) -> Self {
        RecoveryCriterion {
            band: config.task.band,
            speed: config.eval.recovery_speed,
            rate: config.eval.recovery_rate,
        }
    }

    /// Whether one sample of `t` is recovered.
    pub fn holds(&self, t: &Trajectory, s: &Sample) -> bool {
        (s.height - t.target_height).abs() < self.band
            && s.speed() < self.speed
            && s.rate() < self.rate
    }
}

/// How one episode coped with a disturbance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "outcome")]
pub enum Recovery {
    /// The episode ended in a crash.
    Crashed,
    /// The vehicle was not recovered at the end of the episode.
    NotRecovered,
    /// Recovered this many seconds after the reference time, and stayed so to the end.
    Recovered {
        /// Recovery time, s.
        seconds: f64,
    },
}

/// Recovery time of one episode, timed from sample `from` (the end of a transient disturbance,
/// the start of a persistent one): the time from `from` to the first sample from which the
/// vehicle is recovered at every remaining sample of the episode. A crash is
/// [`Recovery::Crashed`]; a vehicle not recovered at the last sample is
/// [`Recovery::NotRecovered`].
pub fn recovery(t: &Trajectory, from: usize, rule: &RecoveryCriterion) -> Recovery {
    if t.crashed() {
        return Recovery::Crashed;
    }
    let n = t.samples.len();
    let mut first = n;
    for k in (from.min(n)..n).rev() {
        if rule.holds(t, &t.samples[k]) {
            first = k;
        } else {
            break;
        }
    }
    if first == n {
        Recovery::NotRecovered
    } else {
        Recovery::Recovered {
            seconds: (first - from) as f64 * t.dt,
        }
    }
}

/// Recovery over a model's episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct RecoverySummary {
    /// Start of the disturbance, s from the episode start.
    pub onset_s: f64,
    /// Time recovery is timed from (the end of a transient disturbance), s.
    pub from_s: f64,
    /// Episodes that crashed.
    pub crashed: usize,
    /// Episodes not recovered at their end.
    pub not_recovered: usize,
    /// Episodes that recovered.
    pub recovered: usize,
    /// Mean recovery time of the recovered episodes, s (NaN if none).
    pub mean_s: f64,
    /// Longest recovery time of the recovered episodes, s (NaN if none).
    pub max_s: f64,
}

/// Summarise the recovery of each episode; `onset_s` and `from_s` (s) are the start of the
/// disturbance and the time recovery is timed from.
pub fn recovery_summary(outcomes: &[Recovery], onset_s: f64, from_s: f64) -> RecoverySummary {
    let mut acc = Acc::new();
    let mut s = RecoverySummary {
        onset_s,
        from_s,
        ..RecoverySummary::default()
    };
    for r in outcomes {
        match r {
            Recovery::Crashed => s.crashed += 1,
            Recovery::NotRecovered => s.not_recovered += 1,
            Recovery::Recovered { seconds } => {
                s.recovered += 1;
                acc.push(*seconds);
            }
        }
    }
    s.mean_s = acc.mean();
    s.max_s = acc.max_abs();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(k: usize, pos: [f64; 3], height: f64) -> Sample {
        Sample {
            t: k as f64 * 0.5,
            pos,
            height,
            ..Sample::default()
        }
    }

    /// Four steps, target height 5, band 0.5, settle 1: the steady window is steps 2-4.
    fn tiny() -> Trajectory {
        let mut s = vec![
            sample(0, [0.0, 0.0, 0.0], 5.0),
            sample(1, [1.0, 0.0, 0.0], 4.0),
            sample(2, [0.0, 3.0, 0.0], 5.2),
            sample(3, [-2.0, 0.0, 0.0], 5.6),
            sample(4, [3.0, 4.0, 0.0], 4.9),
        ];
        // Velocities and angles of the steady steps.
        s[2].vel = [1.0, 0.0, -1.0];
        s[3].vel = [2.0, 0.0, 0.0];
        s[4].vel = [3.0, 0.0, 1.0];
        s[2].pitch = 0.1;
        s[3].pitch = -0.3;
        s[4].pitch = 0.2;
        s[2].roll = 0.05;
        s[3].roll = 0.05;
        s[4].roll = 0.05;
        // Volts around a hover voltage of 5 V.
        s[1].volts = [5.0; 4];
        s[2].volts = [6.0, 4.0, 5.0, 5.0];
        s[3].volts = [6.0, 6.0, 6.0, 6.0];
        s[4].volts = [5.0, 5.0, 5.0, 3.0];
        s[2].power = 10.0;
        s[3].power = 20.0;
        s[4].power = 30.0;
        for (k, x) in s.iter_mut().enumerate().skip(1) {
            x.reward = k as f64;
        }
        Trajectory {
            episode: 0,
            seed: 1,
            dt: 0.5,
            planned_steps: 4,
            target_height: 5.0,
            samples: s,
            fault: None,
        }
    }

    fn rule() -> HoverCriterion {
        HoverCriterion {
            settle_steps: 1,
            band: 0.5,
            success_fraction: 0.6,
        }
    }

    fn close(a: f64, b: f64) {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }

    #[test]
    fn steady_window_statistics_match_hand_computation() {
        let t = tiny();
        let f = flight_stats(std::slice::from_ref(&t), 1, 4, 5.0);
        assert_eq!(f.samples, 3);
        // x over steps 2-4: 0, -2, 3.
        close(f.deviation.x.mean_abs, 5.0 / 3.0);
        close(f.deviation.x.rms, (13.0f64 / 3.0).sqrt());
        close(f.deviation.x.max_abs, 3.0);
        // y: 3, 0, 4.
        close(f.deviation.y.mean_abs, 7.0 / 3.0);
        close(f.deviation.y.rms, (25.0f64 / 3.0).sqrt());
        close(f.deviation.y.max_abs, 4.0);
        // z - 5: 0.2, 0.6, -0.1.
        close(f.deviation.z.mean_abs, 0.9 / 3.0);
        close(f.deviation.z.rms, (0.41f64 / 3.0).sqrt());
        close(f.deviation.z.max_abs, 0.6);
        // Horizontal distance: 3, 2, 5.
        close(f.mean_horizontal_distance, 10.0 / 3.0);
        // vx: 1, 2, 3: mean 2, population std sqrt(2/3). vz: -1, 0, 1.
        close(f.velocity.x.mean, 2.0);
        close(f.velocity.x.std, (2.0f64 / 3.0).sqrt());
        close(f.velocity.y.std, 0.0);
        close(f.velocity.z.mean, 0.0);
        close(f.velocity.z.std, (2.0f64 / 3.0).sqrt());
        // Pitch 0.1, -0.3, 0.2 rad: max 0.3 rad, mean 0, std sqrt(0.14/3).
        close(f.pitch.max_abs_deg, 0.3f64.to_degrees());
        close(f.pitch.std_deg, (0.14f64 / 3.0).sqrt().to_degrees());
        close(f.roll.max_abs_deg, 0.05f64.to_degrees());
        assert!(f.roll.std_deg.abs() < 1e-6);
        // |U - 5| over 12 motor-steps: (1+1+0+0) + 4 + (0+0+0+2) = 8.
        close(f.effort.mean_abs_hover_offset, 8.0 / 12.0);
        close(f.effort.mean_power, 20.0);
        // |dU|: step 2 vs 1: 1+1+0+0; step 3 vs 2: 0+2+1+1; step 4 vs 3: 1+1+1+3 = 12 / 12.
        close(f.effort.mean_abs_change, 12.0 / 12.0);
    }

    #[test]
    fn full_window_and_episode_metrics() {
        let t = tiny();
        let f = flight_stats(std::slice::from_ref(&t), 0, 4, 5.0);
        assert_eq!(f.samples, 4);
        // z - 5 over steps 1-4: -1, 0.2, 0.6, -0.1.
        close(f.deviation.z.mean_abs, 1.9 / 4.0);
        close(f.deviation.z.max_abs, 1.0);

        let r = rule();
        // Steady steps 2-4 in band: 5.2 yes, 5.6 no, 4.9 yes.
        assert_eq!(in_band_count(&t, &r), (2, 3));
        close(time_in_band(std::slice::from_ref(&t), &r), 2.0 / 3.0);
        let m = hover_metrics(std::slice::from_ref(&t), &r, 5.0);
        assert_eq!((m.episodes, m.crashes), (1, 0));
        close(m.mean_return, 1.0 + 2.0 + 3.0 + 4.0);
        close(m.std_return, 0.0);
        close(m.mean_length, 4.0);
        assert!(m.hover_success && m.successful_episodes == 1);
        close(m.final_drift_mean, 5.0);
        close(m.final_drift_max, 5.0);
        assert_eq!(m.steady, flight_stats(std::slice::from_ref(&t), 1, 4, 5.0));
        assert_eq!(m.full, f);
        let strict = HoverCriterion {
            success_fraction: 0.7,
            ..r
        };
        assert!(!hover_success(std::slice::from_ref(&t), &strict));
    }

    #[test]
    fn crashes_count_missing_steps_as_outside_and_fail() {
        let good = tiny();
        let mut bad = tiny();
        bad.samples.truncate(3); // crashed at step 2
        bad.samples[2].terminated = true;
        assert!(bad.crashed() && bad.steps() == 2);
        let r = rule();
        // Steady window of the crashed episode: step 2 in band, steps 3-4 missing.
        assert_eq!(in_band_count(&bad, &r), (1, 3));
        let both = [good, bad];
        close(time_in_band(&both, &r), 3.0 / 6.0);
        let m = hover_metrics(&both, &r, 5.0);
        assert_eq!((m.crashes, m.successful_episodes), (1, 1));
        assert!(!m.hover_success);
        close(m.mean_return, (10.0 + 3.0) / 2.0);
        close(m.std_return, 3.5);
        close(m.mean_length, 3.0);
        // Final drift: 5 (good) and 3 (bad at step 2): mean 4, max 5.
        close(m.final_drift_mean, 4.0);
        close(m.final_drift_max, 5.0);
        // Pooled: steady steps 2-4 of the first, 2 of the second.
        assert_eq!(m.steady.samples, 4);
        close(m.steady.deviation.y.mean_abs, (3.0 + 0.0 + 4.0 + 3.0) / 4.0);
        assert!(!hover_success(&[], &r));
    }

    #[test]
    fn recovery_time_is_from_the_reference_to_staying_recovered() {
        let rule = RecoveryCriterion {
            band: 0.5,
            speed: 0.5,
            rate: 0.5,
        };
        let mut t = tiny();
        for s in &mut t.samples {
            s.vel = [0.0; 3];
        }
        // Heights 5, 4, 5.2, 5.6, 4.9: recovered at 0, 2 and 4; stays so from step 4.
        assert_eq!(recovery(&t, 1, &rule), Recovery::Recovered { seconds: 1.5 });
        assert_eq!(recovery(&t, 4, &rule), Recovery::Recovered { seconds: 0.0 });
        t.samples[4].rates = [0.0, 0.0, 1.0]; // turning at the end
        assert_eq!(recovery(&t, 1, &rule), Recovery::NotRecovered);
        t.samples[4].rates = [0.0; 3];
        t.samples[3].height = 5.0;
        assert_eq!(recovery(&t, 1, &rule), Recovery::Recovered { seconds: 0.5 });
        t.samples[2].vel = [0.0, 0.6, 0.0]; // too fast at step 2
        assert_eq!(recovery(&t, 1, &rule), Recovery::Recovered { seconds: 1.0 });
        t.samples[4].terminated = true;
        assert_eq!(recovery(&t, 1, &rule), Recovery::Crashed);

        let s = recovery_summary(
            &[
                Recovery::Crashed,
                Recovery::Recovered { seconds: 1.0 },
                Recovery::Recovered { seconds: 2.0 },
                Recovery::NotRecovered,
            ],
            3.0,
            3.5,
        );
        assert_eq!((s.crashed, s.not_recovered, s.recovered), (1, 1, 2));
        close(s.mean_s, 1.5);
        close(s.max_s, 2.0);
        close(s.onset_s, 3.0);
        close(s.from_s, 3.5);
        assert!(
            recovery_summary(&[Recovery::Crashed], 0.0, 0.0)
                .mean_s
                .is_nan()
        );
    }
}
