//! Training: the loop that runs a learner on the hover task, writes its run folder, and keeps
//! nothing from being lost.
//!
//! [`train`] reads top to bottom like a CleanRL script: set up (a new run folder, or the latest
//! checkpoint of one), then one global step after another: the learner acts (QAC/DDPG: actor +
//! noise; WAC: blended with the watcher), the task steps, the transition goes to replay, and
//! after warm-up the learner updates. The lines marked `ALGO` are the algorithm; the rest is
//! bookkeeping, each piece named: `CurrentEpisode` (the episode in progress), `Window`
//! (what `learn.csv` and `timing.csv` report), `record_evaluation` (success, best score),
//! `save_checkpoint`.
//!
//! Every `eval_every` steps the deterministic actor alone flies fixed evaluation episodes on
//! its own environment, and a checkpoint is committed (`latest`, and `best` when the evaluation
//! is the best so far, as one unit; the replay transitions since the last checkpoint appended
//! to the segment log; the logs synced and their lengths recorded). SIGINT or SIGTERM finish
//! the current step, write a checkpoint, flush every file and return. `--resume` continues from
//! the latest checkpoint exactly, whether the run was interrupted or killed (SIGKILL, a power
//! cut, a full disk): the logs are cut back to the checkpoint and the run goes on as if it had
//! never stopped. The run folder is locked for the whole run. A non-finite loss or action stops
//! the run with an error saying where, keeping the last good checkpoint. The files are
//! [`crate::run_folder`]'s.

pub mod env;
pub mod progress;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rand::RngExt;

use crate::config::{Config, ReplayCheckpoint, Scenario};
use crate::error::{Error, Result};
use crate::eval::{self, EvalOptions};
use crate::fsio::FolderLock;
use crate::nn::{Real, TensorSet};
use crate::observation::{BuilderState, NetObs};
use crate::pid::N_ADJUSTABLE;
use crate::policy::{ActorPolicy, PidPolicy, Policy};
use crate::rl::learner::{Decision, LearnStats, Learner};
use crate::rl::make_learner;
use crate::rl::replay::{Replay, Transition};
use crate::run_folder::checkpoint::{self, FirstSuccess, Score, TrainState};
use crate::run_folder::{EpisodeRow, EvalRow, LearnRow, Logs, RunFolder, Summary, TimingRow};
use crate::seeding;
use crate::signals;
use crate::task::Step;
use env::{EnvStep, TrainEnv};
use progress::{Progress, Snapshot};

/// How `wac train` was asked to run (the rest is in the configuration).
#[derive(Clone, Debug, Default)]
pub struct TrainOptions {
    /// The run folder (default `runs/<algo>-s<seed>-<time>/`).
    pub out: Option<PathBuf>,
    /// Resume the run in this folder from its latest checkpoint.
    pub resume: Option<PathBuf>,
    /// No progress output.
    pub quiet: bool,
    /// Where new run folders go when `out` is not given.
    pub runs_root: PathBuf,
}

/// What a finished (or interrupted) run returns.
#[derive(Clone, Debug)]
pub struct TrainOutcome {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Its summary (`summary.json`).
    pub summary: Summary,
}

impl TrainOutcome {
    /// What the run did, for the terminal: the counters, the rates and the first success.
    pub fn text(&self) -> String {
        let s = &self.summary;
        let mut t = format!(
            "{} seed {}: {} steps, {} episodes ({} crashed), {:.1} s, {:.0} steps/s, {:.0} us per update\n",
            s.algo,
            s.seed,
            s.steps,
            s.episodes,
            s.crashes,
            s.wall_seconds,
            s.steps_per_second,
            s.update_mean_us
        );
        t += &match &s.first_success {
            Some(f) => format!(
                "hover success first held at step {} ({:.1} s, {} episodes)\n",
                f.step, f.wall_seconds, f.episodes
            ),
            None => format!("hover success was not reached in {} steps\n", s.steps),
        };
        t
    }
}

/// The hover report `wac train` ends with: the run's best checkpoint beside the nominal PID on
/// the held-out evaluation episodes of `[eval]`, written into the run folder's `report/`.
pub struct HoverReport {
    /// The evaluation.
    pub report: eval::EvalReport,
    /// Episodes flown per model.
    pub episodes: usize,
    /// Where the report was written.
    pub dir: PathBuf,
}

impl HoverReport {
    /// The report for the terminal: a heading, the side-by-side table, where it was written.
    pub fn text(&self) -> String {
        format!(
            "\nhover report: the best checkpoint beside the nominal PID, {} held-out episodes\n{}report written to {}\n",
            self.episodes,
            eval::output::table(&self.report),
            self.dir.display()
        )
    }
}

/// Fly the best checkpoint of the run in `run_dir` and the nominal PID on the evaluation
/// episodes of `config.eval`, and write the report into the run folder's `report/`.
pub fn hover_report(config: &Config, run_dir: &Path) -> Result<HoverReport> {
    let run = RunFolder::at(run_dir);
    let mut models: Vec<Box<dyn Policy>> = vec![
        checkpoint::load_policy(run.path())?,
        Box::new(PidPolicy::nominal(config)),
    ];
    let opts = EvalOptions::from_config(config);
    let report = eval::evaluate_models(config, &mut models, &opts)?;
    let dir = run.report_dir();
    eval::write_report(&dir, &report)?;
    Ok(HoverReport {
        report,
        episodes: opts.episodes,
        dir,
    })
}

/// Steps per row of `learn.csv`.
const LEARN_EVERY: u64 = 1000;
/// Steps per row of `timing.csv`.
const TIMING_EVERY: u64 = 10_000;
/// Steps per progress update.
const PROGRESS_EVERY: u64 = 100;

/// Train the learner of `config.train.algo` (or resume a run) and write its run folder.
pub fn train(config: &Config, opts: &TrainOptions) -> Result<TrainOutcome> {
    signals::install();
    let t = &config.train;

    // SETUP: the learner, the run folder, the loop's state and replay: new, or from the latest
    // checkpoint (networks, optimisers, random streams, replay, the episode in progress).
    let mut learner = make_learner(config, &mut seeding::stream(t.seed, "init"))?;
    let Opened {
        run,
        lock: _lock,
        mut logs,
        mut st,
        mut replay,
        episode,
        recovered,
        replay_restored,
    } = open(config, opts, learner.as_mut())?;
    let mut env = TrainEnv::new(config);
    let dim = env.obs_dim();
    let mut ep = match episode {
        Some(e) => CurrentEpisode::restore(&e, &mut env, st.episodes)?,
        None => {
            learner.begin_episode();
            CurrentEpisode::start(env.reset(&mut st.rng_kick, st.episodes))
        }
    };
    // Warm-up counts from the start of the buffer we have (a resume without replay refills).
    let learn_from = st.replay_start + t.learning_starts;

    // BOOKKEEPING: progress, the wall clock (continued on a resume), the current log window.
    let mut progress = Progress::new(t.steps, opts.quiet, t.progress_seconds, t.algo.name())
        .warm_up_until(learn_from);
    if opts.resume.is_some() {
        for line in &recovered {
            progress.println(&format!("{}: {line}", run.path().display()));
        }
        let replay_was = if replay_restored {
            format!("replay restored, {} transitions", replay.len())
        } else {
            "replay refilled from empty: the checkpoint did not log it (train.checkpoint_replay)"
                .into()
        };
        let at = st.global_step;
        progress.println(&format!(
            "resuming {} at step {at} ({replay_was})",
            run.path().display()
        ));
    }
    let wall0 = Instant::now() - Duration::from_secs_f64(st.wall_seconds);
    let wall = || wall0.elapsed().as_secs_f64();
    let mut win = Window::restore(&st.window);
    let mut snap = Snapshot {
        step: st.global_step,
        episodes: st.episodes,
        ..Snapshot::default()
    };
    let mut final_eval = None;
    let (mut interrupted, mut stopped_early) = (false, false);

    while st.global_step < t.steps {
        let k = st.global_step;

        // ALGO: act (QAC/DDPG: actor + noise; WAC: blended with the watcher)
        let timer = Instant::now();
        let d: Decision = if t.random_warmup && k < learn_from {
            Decision::actor(std::array::from_fn(|_| st.rng_act.random_range(-1.0..=1.0)))
        } else {
            learner.act(&ep.obs[..dim], ep.t, k, &mut st.rng_act)
        };
        win.decided(timer);
        if d.action.iter().any(|a| !a.is_finite()) {
            let at = format!("at step {k} (episode {}, step {})", st.episodes, ep.t);
            return Err(diverged(&run, "the actor's action is not finite", &at));
        }

        // ALGO: step the task with the executed action, store the transition (the learner's
        // reward: the task's plus any [train.shaping] terms)
        let es = env.step(&d.action)?;
        let step = es.step;
        replay.push(&Transition {
            s: &ep.obs[..dim],
            a: &d.action,
            r: t.reward_scale * es.shaped_reward,
            s2: &es.obs[..dim],
            terminated: step.terminated,
            truncated: step.truncated,
            lambda: d.lambda,
            a_w: &d.a_w,
            integ: d.integ,
        });
        ep.advance(&es, d.lambda);
        win.stepped(&d);
        st.global_step += 1;

        // ALGO: learn after warm-up, `updates_per_round` updates every `update_every` steps
        if st.global_step >= learn_from && st.global_step.is_multiple_of(t.update_every) {
            for _ in 0..t.updates_per_round {
                let timer = Instant::now();
                let stats = learner.learn(&replay, st.global_step, &mut st.rng_learn);
                let us = timer.elapsed().as_secs_f64() * 1e6;
                st.update_us_total += us;
                st.updates += 1;
                let u = &stats.update;
                if !(u.critic_loss.is_finite() && u.actor_loss.is_finite()) {
                    let at = format!(
                        "at step {} (critic {}, actor {})",
                        st.global_step, u.critic_loss, u.actor_loss
                    );
                    return Err(diverged(&run, "non-finite loss", &at));
                }
                win.learned(stats, us);
            }
        }

        // BOOKKEEPING: a finished episode gets its row in episodes.csv; the next one starts
        if step.done() {
            st.episodes += 1;
            if step.terminated {
                st.crashes += 1;
            }
            let row = ep.row(st.episodes, st.global_step, &step, wall());
            logs.episodes.push(&row)?;
            snap.episodes = st.episodes;
            snap.last_return = row.ret;
            learner.begin_episode();
            ep = CurrentEpisode::start(env.reset(&mut st.rng_kick, st.episodes));
        }

        // BOOKKEEPING: learn.csv every LEARN_EVERY steps, timing.csv every TIMING_EVERY
        if st.global_step.is_multiple_of(LEARN_EVERY) {
            logs.learn
                .push(&win.learn_row(st.global_step, learner.as_ref()))?;
        }
        if st.global_step.is_multiple_of(TIMING_EVERY) {
            let row = win.timing_row(st.global_step);
            logs.timing.push(&row)?;
            st.decision_us_total += win.decision_us_sum;
            st.decisions += win.decisions;
            snap.steps_per_second = row.steps_per_second.unwrap_or(0.0);
            win = Window::new();
        }

        // BOOKKEEPING: evaluate every `eval_every` steps and at the end, then checkpoint
        let last = st.global_step == t.steps;
        if st.global_step.is_multiple_of(t.eval_every) || last {
            let eval = evaluate(config, learner.as_ref(), st.global_step)?;
            let now = wall();
            logs.evals.push(&EvalRow {
                wall_seconds: Some(now),
                ..eval
            })?;
            let success = eval.hover_success == Some(true);
            let best = record_evaluation(&mut st, &eval, now);
            if success && config.wac.withdraw_on_success {
                learner.withdraw();
            }
            final_eval = Some(eval);
            snap.eval = Some((eval.return_mean, success));
            st.wall_seconds = now;
            let replay_too = t.checkpoint_replay == ReplayCheckpoint::Always
                || (last && t.checkpoint_replay != ReplayCheckpoint::Never);
            let capture = Capture::of(learner.as_ref(), &replay, &ep, &env, &win);
            let keep = Keep { replay_too, best };
            save_checkpoint(&run, config, &mut st, &capture, &mut logs, keep)?;
            summary(config, &st, final_eval, false, false).write(run.path())?;
            if t.stop_after_successes > 0 && st.consecutive_successes >= t.stop_after_successes {
                stopped_early = true;
                progress.println(&format!(
                    "hover success held at {} evaluations in a row: stopping at step {}",
                    st.consecutive_successes, st.global_step
                ));
                break;
            }
        }

        // BOOKKEEPING: progress
        snap.step = st.global_step;
        snap.lambda = learner.lambda_at(st.global_step);
        if st.global_step.is_multiple_of(PROGRESS_EVERY) {
            progress.update(&snap);
        }

        // Ctrl-C / SIGTERM: finish this step, save everything (with replay), stop
        if signals::stop_requested() && !last {
            interrupted = true;
            st.wall_seconds = wall();
            let capture = Capture::of(learner.as_ref(), &replay, &ep, &env, &win);
            let replay_too = t.checkpoint_replay != ReplayCheckpoint::Never;
            let keep = Keep {
                replay_too,
                best: false,
            };
            save_checkpoint(&run, config, &mut st, &capture, &mut logs, keep)?;
            break;
        }
    }

    // FINISH: the last window's decision times, the logs on disk, the summary.
    progress.finish();
    st.wall_seconds = wall();
    st.decision_us_total += win.decision_us_sum;
    st.decisions += win.decisions;
    logs.sync()?;
    let summary = summary(config, &st, final_eval, interrupted, stopped_early);
    summary.write(run.path())?;
    Ok(TrainOutcome {
        run_dir: run.path().to_path_buf(),
        summary,
    })
}

/// The error that stops a run whose numbers stopped being finite: `what` happened `at`.
fn diverged(run: &RunFolder, what: &str, at: &str) -> Error {
    // Name a checkpoint only if there is one (a run can diverge before its first).
    let latest = run.latest();
    let where_ = if latest.is_dir() {
        format!("the last good checkpoint is in {}", latest.display())
    } else {
        "no checkpoint was saved before it (the first comes at train.eval_every)".to_string()
    };
    Error::Diverged(format!("{}: {what} {at}; {where_}", run.path().display()))
}

/// A run folder opened for training, with the loop's state.
struct Opened {
    run: RunFolder,
    /// The folder's lock, held until the run returns.
    lock: FolderLock,
    logs: Logs,
    st: TrainState,
    replay: Replay<Real>,
    /// The episode in progress at the checkpoint (a resume), to be continued.
    episode: Option<checkpoint::Episode>,
    /// What a crash had left and was put right (a resume).
    recovered: Vec<String>,
    /// The replay buffer was rebuilt from the segment log (a resume).
    replay_restored: bool,
}

/// A new run folder, or the run of `opts.resume` restored from its latest checkpoint into
/// `learner`; either way the folder is locked first, and `config.toml` written (a resume may
/// have changed `train.steps`).
fn open(config: &Config, opts: &TrainOptions, learner: &mut dyn Learner) -> Result<Opened> {
    let capacity = config.train.buffer_capacity;
    match &opts.resume {
        Some(dir) => {
            let (run, lock, recovered) = RunFolder::reopen(dir)?;
            let ckpt = run.latest();
            let mut st = checkpoint::load_state(&ckpt)?;
            let (set, saved) = checkpoint::load_model(&ckpt)?;
            let state_file = ckpt.join(checkpoint::STATE_FILE);
            checkpoint::check_state(&st, &state_file, &set, &saved, config)?;
            learner.load_from(&set)?;
            learner.set_episode_state(&st.learner);
            checkpoint::prune_segments(&run, &st)?;
            let (replay, replay_restored) = match checkpoint::load_replay(&run, &st, capacity)? {
                Some(r) => (r, true),
                None => {
                    // A new buffer from here: a new segment log.
                    checkpoint::clear_segments(&run)?;
                    st.replay_start = st.global_step;
                    st.replay_logged = 0;
                    (Replay::new(capacity), false)
                }
            };
            let logs = Logs::resume(&run, &st.logs)?;
            run.write_config(config)?;
            let episode = st.episode.take();
            Ok(Opened {
                run,
                lock,
                logs,
                st,
                replay,
                episode,
                recovered,
                replay_restored,
            })
        }
        None => {
            let (run, lock) = RunFolder::create(opts.out.as_deref(), &opts.runs_root, config)?;
            let st = TrainState::new(config, learner.episode_state());
            let logs = Logs::create(&run)?;
            Ok(Opened {
                run,
                lock,
                logs,
                st,
                replay: Replay::new(capacity),
                episode: None,
                recovered: Vec::new(),
                replay_restored: false,
            })
        }
    }
}

/// The training episode in progress.
#[derive(Clone, Debug)]
struct CurrentEpisode {
    /// The current network observation.
    obs: NetObs,
    /// Steps taken.
    t: usize,
    /// Return so far.
    ret: f64,
    /// Sum of the blend weights so far.
    lambda_sum: f64,
}

impl CurrentEpisode {
    /// A new episode from its first observation.
    fn start(obs: NetObs) -> Self {
        CurrentEpisode {
            obs,
            t: 0,
            ret: 0.0,
            lambda_sum: 0.0,
        }
    }

    /// The episode of a checkpoint (training episode number `index`), with the simulator (the
    /// rigid body, the rotors, the motor delay line) and the observation builder put back
    /// where they were.
    fn restore(e: &checkpoint::Episode, env: &mut TrainEnv, index: u64) -> Result<Self> {
        env.task.restore(e.t);
        e.sim.restore(&mut env.task.quad)?;
        env.resume(index, BuilderState::from_slice(&e.builder));
        Ok(CurrentEpisode {
            obs: std::array::from_fn(|i| e.obs.get(i).copied().unwrap_or(0.0)),
            t: e.t,
            ret: e.ret,
            lambda_sum: e.lambda_sum,
        })
    }

    /// One step taken with blend weight `lambda`.
    fn advance(&mut self, es: &EnvStep, lambda: f64) {
        self.obs = es.obs;
        self.t += 1;
        self.ret += es.step.reward;
        self.lambda_sum += lambda;
    }

    /// Its row of `episodes.csv`, ended by `last` as episode number `episode`.
    fn row(&self, episode: u64, global_step: u64, last: &Step, wall_seconds: f64) -> EpisodeRow {
        EpisodeRow {
            episode,
            global_step,
            ret: self.ret,
            length: self.t as u64,
            terminated: last.terminated,
            truncated: last.truncated,
            mean_lambda: self.lambda_sum / self.t as f64,
            wall_seconds,
        }
    }

    /// As a checkpoint keeps it.
    fn saved(&self, env: &TrainEnv) -> checkpoint::Episode {
        checkpoint::Episode {
            t: self.t,
            ret: self.ret,
            lambda_sum: self.lambda_sum,
            sim: (&env.task.quad).into(),
            obs: self.obs[..env.obs_dim()].to_vec(),
            builder: env.builder_state().to_vec(),
        }
    }
}

/// What `learn.csv` and `timing.csv` report, accumulated over the steps since their last row.
struct Window {
    start: Instant,
    /// Steps since `start` (for the timing row; `steps` may include steps before a resume).
    timed: u64,
    update_us: Vec<f32>,
    decision_us_sum: f64,
    decisions: u64,
    /// The last update's statistics.
    stats: LearnStats,
    lambda_sum: f64,
    lambda_active: u64,
    mult_sum: [f64; N_ADJUSTABLE],
    steps: u64,
}

impl Window {
    fn new() -> Self {
        Window {
            start: Instant::now(),
            timed: 0,
            update_us: Vec::with_capacity(TIMING_EVERY as usize + 16),
            decision_us_sum: 0.0,
            decisions: 0,
            stats: LearnStats::default(),
            lambda_sum: 0.0,
            lambda_active: 0,
            mult_sum: [0.0; N_ADJUSTABLE],
            steps: 0,
        }
    }

    /// The window a checkpoint saved (a resume), its clock started now.
    fn restore(w: &checkpoint::LearnWindow) -> Self {
        let [critic_loss, actor_loss, bc_loss, mean_q, mean_y, mean_q_pi] = w.last_update;
        let mut mult_sum = [0.0; N_ADJUSTABLE];
        for (d, &x) in mult_sum.iter_mut().zip(&w.mult_sum) {
            *d = x;
        }
        Window {
            decision_us_sum: w.decision_us_sum,
            decisions: w.decisions,
            stats: LearnStats {
                update: crate::rl::ac::UpdateStats {
                    mean_y,
                    mean_q,
                    critic_loss,
                    mean_q_pi,
                    actor_loss,
                    bc_loss,
                },
                watcher_q: w.watcher_q,
            },
            lambda_sum: w.lambda_sum,
            lambda_active: w.lambda_active,
            mult_sum,
            steps: w.steps,
            ..Window::new()
        }
    }

    /// As a checkpoint keeps it.
    fn saved(&self) -> checkpoint::LearnWindow {
        let u = &self.stats.update;
        checkpoint::LearnWindow {
            steps: self.steps,
            lambda_sum: self.lambda_sum,
            lambda_active: self.lambda_active,
            mult_sum: self.mult_sum.to_vec(),
            last_update: [
                u.critic_loss,
                u.actor_loss,
                u.bc_loss,
                u.mean_q,
                u.mean_y,
                u.mean_q_pi,
            ],
            watcher_q: self.stats.watcher_q,
            decision_us_sum: self.decision_us_sum,
            decisions: self.decisions,
        }
    }

    /// A decision was made, started at `timer`.
    fn decided(&mut self, timer: Instant) {
        self.decision_us_sum += timer.elapsed().as_secs_f64() * 1e6;
        self.decisions += 1;
    }

    /// The task stepped with decision `d`.
    fn stepped(&mut self, d: &Decision) {
        self.lambda_sum += d.lambda;
        if let Some(m) = d.multipliers {
            self.lambda_active += 1;
            for (s, x) in self.mult_sum.iter_mut().zip(m) {
                *s += x;
            }
        }
        self.steps += 1;
        self.timed += 1;
    }

    /// An update that took `us` microseconds reported `stats`.
    fn learned(&mut self, stats: LearnStats, us: f64) {
        self.update_us.push(us as f32);
        self.stats = stats;
    }

    /// The `learn.csv` row at global step `step`.
    fn learn_row(&self, step: u64, learner: &dyn Learner) -> LearnRow {
        let u = &self.stats.update;
        let n = self.steps.max(1) as f64;
        let active = self.lambda_active as f64;
        LearnRow {
            global_step: step,
            critic_loss: u.critic_loss,
            actor_loss: u.actor_loss,
            bc_loss: u.bc_loss,
            q_mean: u.mean_q,
            y_mean: u.mean_y,
            q_pi_mean: u.mean_q_pi,
            watcher_q: self.stats.watcher_q,
            noise_std: learner.shared().noise.stationary_std(step),
            lambda_mean: self.lambda_sum / n,
            lambda_active: active / n,
            multipliers: (self.lambda_active > 0).then(|| self.mult_sum.map(|s| s / active)),
        }
    }

    /// The `timing.csv` row at global step `step` (sorts the update times).
    fn timing_row(&mut self, step: u64) -> TimingRow {
        let secs = self.start.elapsed().as_secs_f64();
        let (mean, p99) = mean_p99(&mut self.update_us);
        TimingRow {
            steps: step,
            wall_seconds_per_10k: secs * TIMING_EVERY as f64 / self.timed.max(1) as f64,
            update_mean_us: mean,
            update_p99_us: p99,
            decision_mean_us: Some(self.decision_us_sum / self.decisions.max(1) as f64),
            steps_per_second: Some(self.timed as f64 / secs.max(1e-9)),
        }
    }
}

/// Mean and 99th percentile (sorts the window in place).
fn mean_p99(xs: &mut [f32]) -> (f64, f64) {
    if xs.is_empty() {
        return (0.0, 0.0);
    }
    let mean = xs.iter().map(|&x| f64::from(x)).sum::<f64>() / xs.len() as f64;
    xs.sort_unstable_by(f32::total_cmp);
    let i = ((xs.len() as f64 * 0.99).ceil() as usize).clamp(1, xs.len()) - 1;
    (mean, f64::from(xs[i]))
}

/// Fly the deterministic actor alone on the training evaluation episodes.
fn evaluate(config: &Config, learner: &dyn Learner, step: u64) -> Result<EvalRow> {
    let mut policy = ActorPolicy::new(&learner.shared().ac.actor, config, "actor")?;
    let opts = EvalOptions {
        episodes: config.train.eval_episodes,
        steps: config.task.episode_steps,
        seed: config.train.eval_seed,
        scenario: Scenario::Nominal,
    };
    let r = eval::evaluate_policy(config, &mut policy, &opts, "actor")?;
    let m = &r.metrics;
    Ok(EvalRow {
        global_step: step,
        return_mean: m.mean_return,
        return_std: m.std_return,
        crashes: m.crashes as u64,
        time_in_band: m.time_in_band,
        horizontal_drift: m.steady.mean_horizontal_distance,
        final_drift: Some(m.final_drift_mean),
        mean_length: Some(m.mean_length),
        hover_success: Some(m.hover_success),
        wall_seconds: None,
    })
}

/// Count an evaluation made at wall time `wall` into the state: evaluations, successes in a
/// row, the first success, the best score. Returns whether it is the best so far.
fn record_evaluation(st: &mut TrainState, e: &EvalRow, wall: f64) -> bool {
    st.evaluations += 1;
    let success = e.hover_success == Some(true);
    if success {
        st.successful_evaluations += 1;
        st.consecutive_successes += 1;
        if st.first_success.is_none() {
            st.first_success = Some(FirstSuccess {
                step: st.global_step,
                wall_seconds: wall,
                episodes: st.episodes,
            });
        }
    } else {
        st.consecutive_successes = 0;
    }
    let score = Score {
        step: e.global_step,
        hover_success: success,
        crashes: e.crashes as usize,
        time_in_band: e.time_in_band,
        return_mean: e.return_mean,
    };
    let best = st.best.is_none_or(|b| score.better_than(&b));
    if best {
        st.best = Some(score);
    }
    best
}

/// What a checkpoint captures of the running loop, beside [`TrainState`].
struct Capture<'a> {
    learner: &'a dyn Learner,
    replay: &'a Replay<Real>,
    episode: &'a CurrentEpisode,
    env: &'a TrainEnv,
    window: &'a Window,
}

impl<'a> Capture<'a> {
    fn of(
        learner: &'a dyn Learner,
        replay: &'a Replay<Real>,
        episode: &'a CurrentEpisode,
        env: &'a TrainEnv,
        window: &'a Window,
    ) -> Self {
        Capture {
            learner,
            replay,
            episode,
            env,
            window,
        }
    }
}

/// Which checkpoints to write, and with what.
#[derive(Clone, Copy, Debug)]
struct Keep {
    /// Append the replay transitions since the last checkpoint to the segment log.
    replay_too: bool,
    /// Also write `best`.
    best: bool,
}

/// Commit a checkpoint: the logs synced (their lengths go into the state), the replay
/// segment, `checkpoints/latest` (and `checkpoints/best` if `keep.best`), as one unit.
fn save_checkpoint(
    run: &RunFolder,
    config: &Config,
    st: &mut TrainState,
    now: &Capture<'_>,
    logs: &mut Logs,
    keep: Keep,
) -> Result<()> {
    logs.sync()?;
    st.logs = logs.bytes();
    st.window = now.window.saved();
    st.learner = now.learner.episode_state();
    st.episode = Some(now.episode.saved(now.env));
    let mut model = TensorSet::new();
    now.learner.save_to(&mut model)?;
    let segment = if keep.replay_too {
        let seg = now.replay.segment(st.replay_logged)?;
        st.replay_logged = now.replay.pushed();
        Some(seg)
    } else {
        None
    };
    st.threads = crate::nn::pool::global().threads();
    let result = checkpoint::commit(
        run,
        checkpoint::Checkpoint {
            config,
            state: st,
            model,
            best: keep.best,
            segment,
        },
    );
    st.episode = None;
    result
}

/// `summary.json` for the state `st`.
fn summary(
    config: &Config,
    st: &TrainState,
    final_eval: Option<EvalRow>,
    interrupted: bool,
    stopped_early: bool,
) -> Summary {
    let pool = crate::nn::pool::global();
    Summary {
        format: crate::run_folder::summary::FORMAT.into(),
        version: crate::run_folder::summary::VERSION,
        algo: st.algo.clone(),
        seed: st.seed,
        steps: st.global_step,
        steps_planned: config.train.steps,
        episodes: st.episodes,
        crashes: st.crashes,
        updates: st.updates,
        wall_seconds: st.wall_seconds,
        steps_per_second: Summary::rate(st.global_step, st.wall_seconds),
        update_mean_us: st.update_us_total / st.updates.max(1) as f64,
        decision_mean_us: st.decision_us_total / st.decisions.max(1) as f64,
        threads: pool.threads(),
        pool_parts_by_caller: pool.stats().share_run_by_caller(pool.threads()),
        first_success: st.first_success,
        evaluations: st.evaluations,
        successful_evaluations: st.successful_evaluations,
        best: st.best,
        final_eval,
        interrupted,
        stopped_early,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(step: u64, success: bool, crashes: u64, band: f64) -> EvalRow {
        EvalRow {
            global_step: step,
            return_mean: 100.0 * band,
            return_std: 1.0,
            crashes,
            time_in_band: band,
            horizontal_drift: 0.1,
            final_drift: Some(0.2),
            mean_length: Some(1000.0),
            hover_success: Some(success),
            wall_seconds: None,
        }
    }

    #[test]
    fn evaluations_count_successes_in_a_row_and_keep_the_best() {
        let c = Config::embedded();
        let mut st = TrainState::new(&c, Default::default());
        st.global_step = 1000;
        st.episodes = 2;
        assert!(record_evaluation(&mut st, &eval(1000, false, 2, 0.5), 1.0));
        assert!(!record_evaluation(&mut st, &eval(2000, false, 3, 0.9), 2.0));
        st.global_step = 3000;
        assert!(record_evaluation(&mut st, &eval(3000, true, 0, 0.96), 3.0));
        assert!(!record_evaluation(&mut st, &eval(4000, true, 0, 0.95), 4.0));
        assert_eq!((st.evaluations, st.successful_evaluations), (4, 2));
        assert_eq!(st.consecutive_successes, 2);
        let first = st.first_success.unwrap();
        assert_eq!(
            (first.step, first.wall_seconds, first.episodes),
            (3000, 3.0, 2)
        );
        assert_eq!(st.best.map(|b| b.step), Some(3000));
        record_evaluation(&mut st, &eval(5000, false, 1, 0.2), 5.0);
        assert_eq!(st.consecutive_successes, 0);
        assert_eq!(
            st.first_success.unwrap().step,
            3000,
            "the first stays first"
        );
    }

    #[test]
    fn mean_and_99th_percentile() {
        assert_eq!(mean_p99(&mut []), (0.0, 0.0));
        let mut xs: Vec<f32> = (1..=200).rev().map(|x| x as f32).collect();
        assert_eq!(mean_p99(&mut xs), (100.5, 198.0));
    }
}
