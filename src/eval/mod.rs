//! `wac eval`: fly policies on the same seeded hover episodes, under a disturbance scenario,
//! and judge them.
//!
//! Episode i of an evaluation with master seed s has the seed `derive(s, "eval", i)`; its start
//! kick comes from that seed's stream `"kick"`, and its scenario draws from `"scenario"` and
//! `"sensor-noise"`. So every model, and every scenario, flies from the same starts, and the
//! evaluation seeds never coincide with training streams (which use other purpose names).
//!
//! * [`trajectory`]: what one episode recorded;
//! * [`metrics`]: the hover metrics, hover success and recovery time, pure functions of
//!   trajectories;
//! * [`scenario`]: the disturbance scenarios;
//! * [`output`]: the terminal table, `report.md`, `report.json`, the figures and the MCAP log.

pub mod metrics;
pub mod output;
pub mod scenario;
pub mod trajectory;

use serde::Serialize;

use crate::config::{Config, Scenario};
use crate::error::{Error, Result};
use crate::policy::Policy;
use crate::seeding;
use crate::task::HoverTask;

pub use metrics::{
    HoverCriterion, HoverMetrics, Recovery, RecoveryCriterion, RecoverySummary, hover_metrics,
    hover_success,
};
pub use output::{WrittenReport, write_report};
pub use scenario::EpisodeScenario;
pub use trajectory::{Sample, Trajectory};

/// The most memory an evaluation keeps for its recorded trajectories (every step of every
/// episode of every model is kept for the metrics, figures and log): 1 GiB.
pub const MAX_KEPT_BYTES: u64 = 1 << 30;

/// What to evaluate: the `[eval]` defaults, overridden from the command line.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EvalOptions {
    /// Episodes per model.
    pub episodes: usize,
    /// Control steps per episode.
    pub steps: usize,
    /// Master seed of the evaluation episodes.
    pub seed: u64,
    /// Disturbance scenario.
    pub scenario: Scenario,
}

impl EvalOptions {
    /// The configuration's `[eval]` values.
    pub fn from_config(config: &Config) -> Self {
        EvalOptions {
            episodes: config.eval.episodes,
            steps: config.eval.steps,
            seed: config.eval.seed,
            scenario: config.eval.scenario,
        }
    }

    /// Bytes the recorded trajectories of `models` models take: one [`Sample`] per step and
    /// episode, plus the reset sample.
    pub fn kept_bytes(&self, models: usize) -> u128 {
        (self.steps as u128 + 1)
            * self.episodes as u128
            * models as u128
            * std::mem::size_of::<Sample>() as u128
    }

    /// Refuse an evaluation of `models` models whose trajectories would exceed
    /// [`MAX_KEPT_BYTES`] (a one-line error with the limit and the way around it).
    pub fn check_memory(&self, models: usize) -> Result<()> {
        let bytes = self.kept_bytes(models.max(1));
        if bytes <= u128::from(MAX_KEPT_BYTES) {
            return Ok(());
        }
        let per = std::mem::size_of::<Sample>() as u128;
        let most = u128::from(MAX_KEPT_BYTES) / per / models.max(1) as u128;
        Err(Error::Input(format!(
            "--steps {} x --episodes {} x {} model(s): eval keeps every step it flies ({per} bytes each), {:.1} GiB, over its {} GiB limit; give fewer --steps or --episodes (steps x episodes at most {most} per model), or evaluate the models one at a time",
            self.steps,
            self.episodes,
            models.max(1),
            bytes as f64 / (1u64 << 30) as f64,
            MAX_KEPT_BYTES >> 30,
        )))
    }

    /// Check these options against the configuration (they may come from the command line).
    pub fn check(&self, config: &Config) -> Result<()> {
        if self.episodes == 0 {
            return Err(Error::Input("--episodes must be at least 1".into()));
        }
        self.check_memory(1)?;
        if self.steps <= config.eval.settle_steps {
            return Err(Error::Input(format!(
                "--steps {} must exceed eval.settle_steps ({}): the metrics use the steps after it",
                self.steps, config.eval.settle_steps
            )));
        }
        let dt = config.airframe.control_dt;
        let onset = scenario::onset_seconds(config, self.scenario);
        let end = self.steps as f64 * dt;
        if onset >= end {
            let key = match self.scenario {
                Scenario::Gust => "eval.gust.start",
                Scenario::Impulse => "eval.impulse.time",
                _ => "eval.weak_motor.start",
            };
            return Err(Error::Input(format!(
                "{key} = {onset} s: the {} scenario would start after the {end} s episode ends",
                self.scenario
            )));
        }
        Ok(())
    }
}

/// The keys of this evaluation's configuration that cannot apply to a trained policy: its
/// network shape and action map come from its weights file. Returns the keys the evaluation
/// changed from the defaults and that differ from what the policy was `trained` with (so
/// `wac eval --set network.activation=relu` says it had no effect).
pub fn ignored_keys(config: &Config, trained: &Config) -> Vec<&'static str> {
    let d = Config::embedded();
    let mut keys = Vec::new();
    // A key counts when this evaluation set it away from the default and the policy was
    // trained with another value.
    macro_rules! check {
        ($($section:ident . $key:ident),* $(,)?) => {$(
            if config.$section.$key != d.$section.$key
                && config.$section.$key != trained.$section.$key
            {
                keys.push(concat!(stringify!($section), ".", stringify!($key)));
            }
        )*};
    }
    check!(
        network.actor_hidden,
        network.critic_state,
        network.critic_action,
        network.critic_joint,
        network.activation,
        network.tanh,
        network.watcher_hidden,
        task.action_map,
        task.action_span,
        task.action_span_max,
    );
    keys
}

/// The seed of evaluation episode `i` under master seed `seed`.
pub fn episode_seed(seed: u64, i: usize) -> u64 {
    seeding::derive(seed, "eval", i as u64)
}

/// The configuration an evaluation flies with: the time limit set to `steps`.
fn eval_config(config: &Config, steps: usize) -> Config {
    let mut c = config.clone();
    c.task.episode_steps = steps;
    c
}

/// Fly one episode: reset with the episode's kick, apply the scenario before every step, feed
/// the policy what the scenario lets it see, and record the true state.
pub fn rollout(
    config: &Config,
    policy: &mut dyn Policy,
    opts: &EvalOptions,
    episode: usize,
) -> Result<(Trajectory, EpisodeScenario)> {
    let cfg = eval_config(config, opts.steps);
    let seed = episode_seed(opts.seed, episode);
    let mut scenario = EpisodeScenario::new(&cfg, opts.scenario, seed, opts.steps);
    let mut flown = cfg.clone();
    flown.airframe = scenario.airframe().clone();
    let mut task = HoverTask::new(&flown);
    let start_height = cfg.task.start_height;
    let dt = cfg.airframe.control_dt;

    policy.reset();
    let mut obs = task.reset(&mut seeding::stream(seed, "kick"));
    let mut samples = Vec::with_capacity(opts.steps + 1);
    samples.push(Sample::from_state(0.0, &task.quad.state, start_height));
    let mut fault = None;
    for k in 1..=opts.steps {
        let seen = scenario.observe(&obs);
        let volts = policy.act(&seen);
        let dist = scenario.disturbance(k);
        task.quad.disturbance = dist;
        let step = task.step(&volts).map_err(|e| {
            Error::Other(format!(
                "model `{}`, episode {episode}, step {k}: {e}",
                policy.name()
            ))
        })?;
        let mut s = Sample::from_state(k as f64 * dt, &task.quad.state, start_height);
        s.volts = volts;
        s.force = dist.force_world.into();
        s.reward = step.reward;
        s.terminated = step.terminated;
        samples.push(s);
        obs = step.obs;
        if step.done() {
            fault = step.fault.map(|f| f.to_string());
            break;
        }
    }
    let traj = Trajectory {
        episode,
        seed,
        dt,
        planned_steps: opts.steps,
        target_height: cfg.task.target_height,
        samples,
        fault,
    };
    Ok((traj, scenario))
}

/// What one model did in one episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeSummary {
    /// Episode index.
    pub episode: usize,
    /// The episode's seed.
    pub seed: u64,
    /// Return.
    pub total_reward: f64,
    /// Steps flown.
    pub steps: usize,
    /// Ended in a crash.
    pub crashed: bool,
    /// Fraction of the steady window inside the band.
    pub time_in_band: f64,
    /// Passes the hover-success rule on its own.
    pub hover_success: bool,
    /// Horizontal distance from the start point at the last step, m.
    pub final_drift: f64,
    /// How it coped with the disturbance.
    pub recovery: Recovery,
    /// The weak rotor of a `weak-motor` episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub weak_motor: Option<usize>,
}

/// One model's evaluation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelReport {
    /// The model's label (its policy name, made unique within the report).
    pub name: String,
    /// The metrics over all episodes.
    pub metrics: HoverMetrics,
    /// Recovery from the disturbance over all episodes.
    pub recovery: RecoverySummary,
    /// Per-episode results.
    pub episodes: Vec<EpisodeSummary>,
    /// The recorded episodes (for figures and logs; not in `report.json`).
    #[serde(skip)]
    pub trajectories: Vec<Trajectory>,
}

/// A whole evaluation: every model on the same episodes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    /// The scenario flown.
    pub scenario: Scenario,
    /// The scenario and its parameters, in words.
    pub scenario_description: String,
    /// Episodes, steps, seed and scenario.
    pub options: EvalOptions,
    /// Control step, s.
    pub dt: f64,
    /// Target height, m.
    pub target_height: f64,
    /// The hover-success rule.
    pub hover_rule: HoverCriterion,
    /// The recovery rule.
    pub recovery_rule: RecoveryCriterion,
    /// Nominal hover command (the reference of the control effort): volts, or throttle.
    pub hover_voltage: f64,
    /// The motor command's unit: "V" (RLSchool's motors) or "throttle" (u in [0, 1]).
    pub command_unit: &'static str,
    /// Episode drawn in the figures.
    pub figure_episode: usize,
    /// Episodes written to the MCAP log.
    pub mcap_episodes: usize,
    /// The models, in the order given.
    pub models: Vec<ModelReport>,
}

/// Evaluate one policy: fly its episodes and compute its metrics. `name` labels it.
pub fn evaluate_policy(
    config: &Config,
    policy: &mut dyn Policy,
    opts: &EvalOptions,
    name: &str,
) -> Result<ModelReport> {
    opts.check(config)?;
    let rule = HoverCriterion::new(config);
    let rec_rule = RecoveryCriterion::new(config);
    let hover_voltage = config.airframe.hover_command();
    let mut trajectories = Vec::with_capacity(opts.episodes);
    let mut episodes = Vec::with_capacity(opts.episodes);
    let mut outcomes = Vec::with_capacity(opts.episodes);
    let (mut onset_s, mut from_s) = (0.0, 0.0);
    for i in 0..opts.episodes {
        let (t, sc) = rollout(config, policy, opts, i)?;
        let rec = metrics::recovery(&t, sc.recovery_from(), &rec_rule);
        onset_s = sc.onset() as f64 * t.dt;
        from_s = sc.recovery_from() as f64 * t.dt;
        let one = std::slice::from_ref(&t);
        episodes.push(EpisodeSummary {
            episode: i,
            seed: t.seed,
            total_reward: t.total_reward(),
            steps: t.steps(),
            crashed: t.crashed(),
            time_in_band: metrics::time_in_band(one, &rule),
            hover_success: hover_success(one, &rule),
            final_drift: t.last().map_or(f64::NAN, Sample::horizontal_distance),
            recovery: rec,
            weak_motor: sc.weak_motor(),
        });
        outcomes.push(rec);
        trajectories.push(t);
    }
    Ok(ModelReport {
        name: name.to_string(),
        metrics: hover_metrics(&trajectories, &rule, hover_voltage),
        recovery: metrics::recovery_summary(&outcomes, onset_s, from_s),
        episodes,
        trajectories,
    })
}

/// Labels for the models: their names, with `#2`, `#3`, ... added to repeats.
fn unique_names(names: &[String]) -> Vec<String> {
    let mut out: Vec<String> = Vec::with_capacity(names.len());
    for n in names {
        let base = if n.trim().is_empty() { "model" } else { n };
        let mut label = base.to_string();
        let mut k = 2;
        while out.contains(&label) {
            label = format!("{base}#{k}");
            k += 1;
        }
        out.push(label);
    }
    out
}

/// Evaluate every model on the same episodes. The library entry point of `wac eval`.
pub fn evaluate_models(
    config: &Config,
    models: &mut [Box<dyn Policy>],
    opts: &EvalOptions,
) -> Result<EvalReport> {
    opts.check(config)?;
    if models.is_empty() {
        return Err(Error::Input("no model to evaluate".into()));
    }
    opts.check_memory(models.len())?;
    let names: Vec<String> = models.iter().map(|m| m.name().to_string()).collect();
    let labels = unique_names(&names);
    let mut reports = Vec::with_capacity(models.len());
    for (m, label) in models.iter_mut().zip(&labels) {
        reports.push(evaluate_policy(config, m.as_mut(), opts, label)?);
    }
    Ok(EvalReport {
        scenario: opts.scenario,
        scenario_description: scenario::describe(config, opts.scenario),
        options: *opts,
        dt: config.airframe.control_dt,
        target_height: config.task.target_height,
        hover_rule: HoverCriterion::new(config),
        recovery_rule: RecoveryCriterion::new(config),
        hover_voltage: config.airframe.hover_command(),
        command_unit: config.airframe.command_unit(),
        figure_episode: config.eval.figure_episode.min(opts.episodes - 1),
        mcap_episodes: config.eval.mcap_episodes.min(opts.episodes),
        models: reports,
    })
}

#[cfg(test)]
mod tests;
