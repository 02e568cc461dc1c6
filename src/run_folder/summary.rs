//! `summary.json` of a run folder: what the run did, written by `wac train` after every
//! evaluation and at the end, read by `wac experiment` (and `wac report` for the run's name).
//!
//! The file names its format and version (`format`, `version`); a file without them is
//! version 1 (written before they were added, the same layout). A reader of another version
//! says so in one line.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::checkpoint::{FirstSuccess, Score};
use super::rows::EvalRow;
use crate::error::{Error, Result};
use crate::fsio;

/// The file's name in the run folder.
pub const FILE: &str = "summary.json";
/// The value of `format`.
pub const FORMAT: &str = "wac-run-summary";
/// The version of the layout written here.
pub const VERSION: u32 = 1;

fn format_default() -> String {
    FORMAT.into()
}
fn version_default() -> u32 {
    1
}

/// `summary.json`: what the run did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// [`FORMAT`].
    #[serde(default = "format_default")]
    pub format: String,
    /// [`VERSION`] (1 in files written before the field existed).
    #[serde(default = "version_default")]
    pub version: u32,
    /// Algorithm.
    pub algo: String,
    /// Master seed.
    pub seed: u64,
    /// Environment steps taken.
    pub steps: u64,
    /// Total steps asked for.
    pub steps_planned: u64,
    /// Training episodes finished.
    pub episodes: u64,
    /// Training episodes that crashed.
    pub crashes: u64,
    /// Gradient updates made.
    pub updates: u64,
    /// Training wall time, s (evaluations included).
    pub wall_seconds: f64,
    /// Mean environment steps per second: `steps / wall_seconds`, written for readers of the
    /// file and computed again when it is read.
    #[serde(skip_deserializing)]
    pub steps_per_second: f64,
    /// Mean time of one optimisation step, us.
    pub update_mean_us: f64,
    /// Mean time of one decision (acting on one observation), us.
    pub decision_mean_us: f64,
    /// Threads the update ran on (`--threads`; 0 in files written before the field existed).
    #[serde(default)]
    pub threads: usize,
    /// Of the worker parts of the update's split jobs in this process, the share the training
    /// thread ran itself because no worker had started them (`nn::pool::Pool::stats`): 0 with
    /// one thread; near 1 when the other threads did not help (no free core).
    #[serde(default)]
    pub pool_parts_by_caller: f64,
    /// When hover success first held (step, wall time, episodes).
    pub first_success: Option<FirstSuccess>,
    /// Evaluations made.
    pub evaluations: u64,
    /// Evaluations meeting hover success.
    pub successful_evaluations: u64,
    /// The best evaluation (its checkpoint is `checkpoints/best`).
    pub best: Option<Score>,
    /// The last evaluation.
    pub final_eval: Option<EvalRow>,
    /// Stopped by SIGINT/SIGTERM (resumable).
    pub interrupted: bool,
    /// Stopped early by `train.stop_after_successes`.
    pub stopped_early: bool,
}

impl Summary {
    /// Steps per second for `steps` in `wall_seconds` (as written in the file).
    pub fn rate(steps: u64, wall_seconds: f64) -> f64 {
        steps as f64 / wall_seconds.max(1e-9)
    }

    /// Did the run finish its planned steps (or stop early on its success rule)?
    pub fn complete(&self) -> bool {
        !self.interrupted && (self.stopped_early || self.steps >= self.steps_planned)
    }

    /// Write the file into the run folder `dir` (atomically).
    pub fn write(&self, dir: &Path) -> Result<()> {
        fsio::write_json(&dir.join(FILE), self)
    }

    /// Read the file of the run folder `dir`.
    pub fn read(dir: &Path) -> Result<Summary> {
        let path = dir.join(FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let mut s: Summary = serde_json::from_str(&text)
            .map_err(|e| Error::Input(format!("{}: {e}", path.display())))?;
        if s.format != FORMAT || s.version != VERSION {
            return Err(Error::Input(format!(
                "{}: format `{}` version {}; this wac reads `{FORMAT}` version {VERSION}",
                path.display(),
                s.format,
                s.version
            )));
        }
        s.steps_per_second = Summary::rate(s.steps, s.wall_seconds);
        Ok(s)
    }
}

/// The part of `summary.json` that names a run (`algo`, `seed`), read leniently: `wac report`
/// labels a run by it when present, and by its folder otherwise.
#[derive(Clone, Debug, Default, Deserialize)]
pub struct SummaryName {
    /// [`Summary::algo`].
    pub algo: Option<String>,
    /// [`Summary::seed`].
    pub seed: Option<u64>,
}

impl SummaryName {
    /// The name in `dir`'s `summary.json`: `Ok(None)` without the file, an error if it is not
    /// JSON.
    pub fn read(dir: &Path) -> Result<Option<SummaryName>> {
        let path = dir.join(FILE);
        match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice(&bytes)
                .map(Some)
                .map_err(|e| Error::Input(format!("{}: {e}", path.display()))),
            Err(_) => Ok(None),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary() -> Summary {
        Summary {
            format: FORMAT.into(),
            version: VERSION,
            algo: "wac".into(),
            seed: 3,
            steps: 2000,
            steps_planned: 2000,
            episodes: 4,
            crashes: 1,
            updates: 1500,
            wall_seconds: 4.0,
            steps_per_second: 500.0,
            update_mean_us: 250.0,
            decision_mean_us: 12.0,
            threads: 2,
            pool_parts_by_caller: 0.25,
            first_success: None,
            evaluations: 2,
            successful_evaluations: 1,
            best: None,
            final_eval: None,
            interrupted: false,
            stopped_early: false,
        }
    }

    #[test]
    fn an_evaluation_without_a_steady_window_step_reads_back() {
        // Every evaluation episode crashed before step 200: the drift is a mean over no steps.
        let dir = tempfile::tempdir().unwrap();
        let mut s = summary();
        let e = crate::run_folder::EvalRow {
            global_step: 2000,
            return_mean: -300.0,
            return_std: 100.0,
            crashes: 10,
            time_in_band: 0.0,
            horizontal_drift: f64::NAN,
            final_drift: Some(0.7),
            mean_length: Some(120.0),
            hover_success: Some(false),
            wall_seconds: None,
        };
        s.final_eval = Some(e);
        s.write(dir.path()).unwrap();
        let text = std::fs::read_to_string(dir.path().join(FILE)).unwrap();
        assert!(text.contains("\"horizontal_drift\": null"), "{text}");
        let back = Summary::read(dir.path()).unwrap();
        let f = back.final_eval.unwrap();
        assert!(f.horizontal_drift.is_nan());
        assert_eq!((f.crashes, f.final_drift), (10, Some(0.7)));
        assert_eq!(back.steps, s.steps);
    }

    #[test]
    fn written_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let s = summary();
        s.write(dir.path()).unwrap();
        assert_eq!(Summary::read(dir.path()).unwrap(), s);
        assert!(s.complete());
        let name = SummaryName::read(dir.path()).unwrap().unwrap();
        assert_eq!((name.algo.as_deref(), name.seed), (Some("wac"), Some(3)));
        assert!(
            SummaryName::read(&dir.path().join("none"))
                .unwrap()
                .is_none()
        );
    }

    #[test]
    fn a_file_without_its_version_is_version_1_and_another_version_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let mut v = serde_json::to_value(summary()).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("format");
        o.remove("version");
        o.remove("steps_per_second");
        std::fs::write(dir.path().join(FILE), v.to_string()).unwrap();
        assert_eq!(Summary::read(dir.path()).unwrap(), summary());

        v["version"] = 2.into();
        std::fs::write(dir.path().join(FILE), v.to_string()).unwrap();
        let e = Summary::read(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("summary.json: format `wac-run-summary` version 2; this wac reads `wac-run-summary` version 1"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }
}
