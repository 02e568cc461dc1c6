//! Progress you can watch: a progress bar on a terminal, plain periodic lines otherwise, or
//! nothing with `--quiet`.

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
    fn message(&self) -> String {
        let mut m = format!(
            "ep {} | last return {:.0} | lambda {:.3} | {:.0} steps/s",
            self.episodes, self.last_return, self.lambda, self.steps_per_second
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

enum Mode {
    Quiet,
    Bar(ProgressBar),
    Lines { every: f64, last: Instant },
}

/// The progress display of one training run.
pub struct Progress {
    mode: Mode,
    total: u64,
    start: Instant,
}

impl Progress {
    /// A display for `total` steps: a bar on a terminal, lines every `line_seconds` otherwise.
    pub fn new(total: u64, quiet: bool, line_seconds: f64, label: &str) -> Progress {
        let mode = if quiet {
            Mode::Quiet
        } else if std::io::stdout().is_terminal() {
            let bar = ProgressBar::new(total);
            let style = ProgressStyle::with_template(
                "{prefix} {elapsed_precise} [{bar:30.cyan/blue}] {pos}/{len} steps | {msg} | ETA {eta}",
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
            start: Instant::now(),
        }
    }

    /// Update the display (cheap; call every step or every few steps).
    pub fn update(&mut self, s: &Snapshot) {
        match &mut self.mode {
            Mode::Quiet => {}
            Mode::Bar(bar) => {
                bar.set_position(s.step);
                bar.set_message(s.message());
            }
            Mode::Lines { every, last } => {
                if last.elapsed().as_secs_f64() >= *every {
                    *last = Instant::now();
                    let elapsed = self.start.elapsed().as_secs_f64();
                    let eta = if s.steps_per_second > 0.0 {
                        (self.total.saturating_sub(s.step)) as f64 / s.steps_per_second
                    } else {
                        f64::NAN
                    };
                    println!(
                        "[{elapsed:7.1} s] step {}/{} | {} | ETA {eta:.0} s",
                        s.step,
                        self.total,
                        s.message()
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
