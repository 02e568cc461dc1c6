//! Progress you can watch: a progress bar on a terminal, plain periodic lines otherwise, or
//! nothing with `--quiet`.
//!
//! A run has two phases at very different speeds: the warm-up (`train.learning_starts`
//! steps of acting only) and learning (an update per step). The speed shown is measured here,
//! over the last seconds of the current phase, and the ETA is per phase: during the warm-up it
//! covers the warm-up and says that the learning steps' speed is not known yet; during learning
//! it comes from the learning speed alone (a warm-up speed would promise "ETA 0 s").

use std::io::IsTerminal;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

/// A snapshot of training for the progress display.
#[derive(Clone, Copy, Debug, Default)]
pub struct Snapshot {
    /// Global environment steps so far.
    pub step: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// Return of the last finished episode.
    pub last_return: f64,
    /// Current watcher blend weight at the start of an episode (WAC; 0 otherwise).
    pub lambda: f64,
    /// Environment steps per second over the recent window.
    pub steps_per_second: f64,
    /// Last evaluation: mean return, and whether it met hover success.
    pub eval: Option<(f64, bool)>,
}

impl Snapshot {
    fn message(&self, steps_per_second: f64) -> String {
        let mut m = format!(
            "ep {} | last return {:.0} | lambda {:.3} | {:.0} steps/s",
            self.episodes, self.last_return, self.lambda, steps_per_second
        );
        if let Some((r, ok)) = self.eval {
            m.push_str(&format!(
                " | eval {:.0}{}",
                r,
                if ok { " (hover success)" } else { "" }
            ));
        }
        m
    }
}

/// The two phases of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Acting only, until the first update.
    WarmUp,
    /// An update per step.
    Learning,
}

/// Seconds over which [`Rate`] averages.
const RATE_WINDOW_S: f64 = 10.0;

/// Steps per second of the current phase, averaged over the last [`RATE_WINDOW_S`] seconds
/// (an exponential average; restarted when the phase changes).
#[derive(Clone, Copy, Debug)]
pub struct Rate {
    phase: Phase,
    last: Option<(f64, u64)>,
    rate: Option<f64>,
}

impl Rate {
    /// No measurement yet.
    pub fn new(phase: Phase) -> Rate {
        Rate {
            phase,
            last: None,
            rate: None,
        }
    }

    /// Record that `step` was reached at `t` seconds, in `phase`.
    pub fn update(&mut self, t: f64, step: u64, phase: Phase) {
        if phase != self.phase {
            *self = Rate::new(phase);
        }
        let Some((t0, s0)) = self.last else {
            self.last = Some((t, step));
            return;
        };
        let dt = t - t0;
        if dt <= 0.0 || step <= s0 {
            return;
        }
        let now = (step - s0) as f64 / dt;
        let w = (dt / RATE_WINDOW_S).min(1.0);
        self.rate = Some(self.rate.map_or(now, |r| r + w * (now - r)));
        self.last = Some((t, step));
    }

    /// Steps per second, once two points are known.
    pub fn get(&self) -> Option<f64> {
        self.rate
    }
}

/// A duration for the progress line: `42 s`, `3 min 20 s`, `1 h 05 min`.
pub fn fmt_duration(s: f64) -> String {
    if !s.is_finite() || s < 0.0 {
        return "?".into();
    }
    let s = s.round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, (s % 3600) / 60),
    }
}

/// The ETA text at `step` of `total`, with learning from step `learn_from`, at `rate` steps/s
/// of the current phase.
pub fn eta_text(step: u64, total: u64, learn_from: u64, rate: Option<f64>) -> String {
    let left = |to: u64| to.saturating_sub(step) as f64;
    let learn_from = learn_from.min(total);
    match rate.filter(|r| *r > 0.0) {
        _ if step >= total => "done".into(),
        Some(r) if step < learn_from => format!(
            "warm-up ETA {}, then {} learning steps (speed not known yet)",
            fmt_duration(left(learn_from) / r),
            total - learn_from
        ),
        Some(r) => format!("ETA {}", fmt_duration(left(total) / r)),
        None if step < learn_from => "warm-up, ETA ?".into(),
        None => "ETA ?".into(),
    }
}

enum Mode {
    Quiet,
    Bar(ProgressBar),
    Lines { every: f64, last: Instant },
}

/// The progress display of one training run.
pub struct Progress {
    mode: Mode,
    total: u64,
    learn_from: u64,
    start: Instant,
    rate: Rate,
}

impl Progress {
    /// A display for `total` steps: a bar on a terminal, lines every `line_seconds` otherwise.
    pub fn new(total: u64, quiet: bool, line_seconds: f64, label: &str) -> Progress {
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stdout().is_terminal() {
            let bar = ProgressBar::new(total);
            let style = ProgressStyle::with_template(
                "{prefix} {elapsed_precise} [{bar:30.cyan/blue}] {pos}/{len} steps | {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(label.to_string());
            Mode::Bar(bar)
        } else {
            Mode::Lines {
                every: line_seconds,
                last: Instant::now(),
            }
        };
        Progress {
            mode,
            total,
            learn_from: 0,
            start: Instant::now(),
            rate: Rate::new(Phase::Learning),
        }
    }

    /// Learning (updates) starts at step `step`: the steps before it are the warm-up, with
    /// an ETA and a speed of their own.
    pub fn warm_up_until(mut self, step: u64) -> Progress {
        self.learn_from = step;
        self
    }

    fn phase(&self, step: u64) -> Phase {
        if step < self.learn_from {
            Phase::WarmUp
        } else {
            Phase::Learning
        }
    }

    /// Update the display (cheap; call every step or every few steps).
    pub fn update(&mut self, s: &Snapshot) {
        if matches!(self.mode, Mode::Quiet) {
            return;
        }
        let elapsed = self.start.elapsed().as_secs_f64();
        let phase = self.phase(s.step);
        self.rate.update(elapsed, s.step, phase);
        let rate = self.rate.get();
        let eta = eta_text(s.step, self.total, self.learn_from, rate);
        let speed = rate.unwrap_or(s.steps_per_second);
        match &mut self.mode {
            Mode::Quiet => {}
            Mode::Bar(bar) => {
                bar.set_position(s.step);
                bar.set_message(format!("{} | {eta}", s.message(speed)));
            }
            Mode::Lines { every, last } => {
                if last.elapsed().as_secs_f64() >= *every {
                    *last = Instant::now();
                    println!(
                        "[{elapsed:7.1} s] step {}/{} | {} | {eta}",
                        s.step,
                        self.total,
                        s.message(speed)
                    );
                }
            }
        }
    }

    /// Print a line without breaking the bar.
    pub fn println(&self, line: &str) {
        match &self.mode {
            Mode::Quiet => {}
            Mode::Bar(bar) => bar.println(line),
            Mode::Lines { .. } => println!("{line}"),
        }
    }

    /// Remove the bar.
    pub fn finish(&self) {
        if let Mode::Bar(bar) = &self.mode {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eta_is_per_phase_and_never_a_warm_up_promise_for_the_whole_run() {
        // 100,000 steps, learning from 10,000; warm-up at 70,000 steps/s.
        let e = eta_text(5_000, 100_000, 10_000, Some(70_000.0));
        assert_eq!(
            e,
            "warm-up ETA 0 s, then 90000 learning steps (speed not known yet)"
        );
        // Learning at 800 steps/s: the rest of the run at that speed.
        assert_eq!(
            eta_text(20_000, 100_000, 10_000, Some(800.0)),
            "ETA 1 min 40 s"
        );
        assert_eq!(eta_text(20_000, 100_000, 10_000, None), "ETA ?");
        assert_eq!(eta_text(500, 100_000, 10_000, None), "warm-up, ETA ?");
        assert_eq!(eta_text(100_000, 100_000, 10_000, Some(5.0)), "done");
        assert_eq!(fmt_duration(7200.0), "2 h 00 min");
    }

    #[test]
    fn the_speed_restarts_with_the_learning_phase() {
        let mut r = Rate::new(Phase::WarmUp);
        r.update(0.0, 0, Phase::WarmUp);
        r.update(0.1, 7_000, Phase::WarmUp);
        assert_eq!(r.get(), Some(70_000.0));
        // Learning starts: the warm-up speed is forgotten, not averaged in.
        r.update(0.2, 10_000, Phase::Learning);
        assert_eq!(r.get(), None);
        r.update(1.2, 10_800, Phase::Learning);
        assert_eq!(r.get(), Some(800.0));
        // A slower stretch pulls the average down within the window.
        r.update(11.2, 14_800, Phase::Learning);
        assert_eq!(r.get(), Some(400.0));
    }
}
