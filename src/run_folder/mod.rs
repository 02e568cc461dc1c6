//! The run folder of `wac train`: every file a run writes and reads, with one owner each.
//!
//! ```text
//! RUN/
//!   config.toml          the resolved configuration (a resume reads it back)
//!   episodes.csv         one row per training episode          (rows::EpisodeRow)
//!   evals.csv            one row per periodic evaluation       (rows::EvalRow)
//!   learn.csv            the learner every 1,000 steps         (rows::LearnRow)
//!   timing.csv           wall and update times every 10,000    (rows::TimingRow)
//!   summary.json         what the run did                      (summary::Summary)
//!   wac.lock             held (flock) by the process writing the run, with its pid
//!   checkpoints/latest/  the last checkpoint (checkpoint)
//!   checkpoints/best/    the best evaluation's checkpoint
//!   checkpoints/replay/  the replay buffer's segment log
//!   report/              the hover report of `wac train` (eval::write_report)
//! ```
//!
//! [`RunFolder`] names the paths, creates a new run or reopens one to resume (either under the
//! folder's lock, [`fsio::FolderLock`]: one writing process at a time, a second one refused
//! naming the holder's pid), and reads and writes `config.toml`; [`Logs`] holds the four CSV
//! files open while training. The CSV rows
//! ([`rows`]) name their columns once, for the writer and for the readers (`wac report`,
//! `wac experiment --merge`), over the typed CSV layer of [`csv`]. [`summary`] owns
//! `summary.json` and [`checkpoint`] the checkpoint folders.

pub mod checkpoint;
pub mod csv;
pub mod rows;
pub mod summary;

use std::path::{Path, PathBuf};

use crate::config::{Config, ConfigBuilder};
use crate::error::{Error, Result};
use crate::fsio::{self, FolderLock};
use checkpoint::LogBytes;
use csv::Log;
pub use rows::{EpisodeRow, EvalRow, LearnRow, TimingRow};
pub use summary::Summary;

/// The configuration file of a run folder.
pub const CONFIG_FILE: &str = "config.toml";

/// A run folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunFolder {
    dir: PathBuf,
}

impl RunFolder {
    /// The run folder at `dir` (nothing is checked or created).
    pub fn at(dir: &Path) -> RunFolder {
        RunFolder {
            dir: dir.to_path_buf(),
        }
    }

    /// A new run folder at `dir` (created if needed), or `runs_root/<algo>-s<seed>-<time>/`
    /// without one, locked for this process; an error if it already holds a run or another
    /// process has it. Writes `config.toml`.
    pub fn create(
        dir: Option<&Path>,
        runs_root: &Path,
        config: &Config,
    ) -> Result<(RunFolder, FolderLock)> {
        let dir = match dir {
            Some(d) => d.to_path_buf(),
            None => fresh_dir(
                runs_root,
                &format!(
                    "{}-s{}-{}",
                    config.train.algo,
                    config.train.seed,
                    utc_stamp()
                ),
            ),
        };
        crate::fsio::ensure_dir(&dir)?;
        let lock = FolderLock::acquire(&dir)?;
        let run = RunFolder { dir };
        let ck = run.checkpoints();
        if [run.latest(), run.best(), ck.join(checkpoint::COMMIT_FILE)]
            .iter()
            .any(|p| p.exists())
        {
            return Err(Error::Input(format!(
                "{}: already holds a run (checkpoints/); resume it with --resume or choose another --out",
                run.dir.display()
            )));
        }
        // What a run stopped before its first checkpoint left (a segment, staged folders).
        if ck.exists() {
            std::fs::remove_dir_all(&ck).map_err(|e| Error::io(&ck, e))?;
        }
        fsio::remove_tmp_files(&run.dir)?;
        run.write_config(config)?;
        Ok((run, lock))
    }

    /// The run folder at `dir` reopened to resume it, locked for this process, with what a
    /// crash left put right ([`checkpoint::recover`]); returns what was put right, for the
    /// terminal.
    pub fn reopen(dir: &Path) -> Result<(RunFolder, FolderLock, Vec<String>)> {
        if !dir.is_dir() {
            return Err(Error::Input(format!(
                "{}: no such run folder to resume",
                dir.display()
            )));
        }
        let lock = FolderLock::acquire(dir)?;
        let run = RunFolder::at(dir);
        let done = checkpoint::recover(&run)?;
        if !run.resumable() {
            return Err(Error::Input(format!(
                "{}: no checkpoint to resume from (the run stopped before its first, at train.eval_every steps); start it again with --out",
                dir.display()
            )));
        }
        Ok((run, lock, done))
    }

    /// Is `dir` a run folder of `wac train` (a `config.toml` and an `episodes.csv`)?
    pub fn is_run_folder(dir: &Path) -> bool {
        dir.join(CONFIG_FILE).is_file() && dir.join(<EpisodeRow as csv::Row>::FILE).is_file()
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// The folder's name (or its path if it has none).
    pub fn name(&self) -> String {
        self.dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| self.dir.display().to_string())
    }

    /// `checkpoints/`.
    pub fn checkpoints(&self) -> PathBuf {
        self.dir.join("checkpoints")
    }

    /// `checkpoints/latest/`: the last checkpoint, the one a resume continues from.
    pub fn latest(&self) -> PathBuf {
        self.checkpoints().join("latest")
    }

    /// `checkpoints/best/`: the checkpoint of the best evaluation.
    pub fn best(&self) -> PathBuf {
        self.checkpoints().join("best")
    }

    /// `report/`: the hover report `wac train` writes at the end.
    pub fn report_dir(&self) -> PathBuf {
        self.dir.join("report")
    }

    /// Is there a checkpoint to resume from (or a committed one a crash left half in place,
    /// which [`RunFolder::reopen`] finishes)?
    pub fn resumable(&self) -> bool {
        self.latest().join(checkpoint::STATE_FILE).is_file()
            || self.checkpoints().join(checkpoint::COMMIT_FILE).is_file()
    }

    /// Write `config.toml` (atomically).
    pub fn write_config(&self, config: &Config) -> Result<()> {
        fsio::write_atomic_str(&self.dir.join(CONFIG_FILE), &config.to_toml()?)
    }

    /// The configuration builder with `config.toml` overlaid (for a resume, which may still
    /// change `train.steps`).
    pub fn config_builder(&self) -> Result<ConfigBuilder> {
        let mut b = ConfigBuilder::new();
        b.overlay_file(&self.dir.join(CONFIG_FILE))?;
        Ok(b)
    }

    /// The run's configuration, from `config.toml`.
    pub fn read_config(&self) -> Result<Config> {
        self.config_builder()?.build()
    }

    /// `summary.json`.
    pub fn read_summary(&self) -> Result<Summary> {
        Summary::read(&self.dir)
    }

    /// Every training episode of `episodes.csv`.
    pub fn read_episodes(&self) -> Result<Vec<EpisodeRow>> {
        csv::read_rows(&self.dir.join(<EpisodeRow as csv::Row>::FILE))
    }

    /// Every evaluation of `evals.csv`.
    pub fn read_evals(&self) -> Result<Vec<EvalRow>> {
        csv::read_rows(&self.dir.join(<EvalRow as csv::Row>::FILE))
    }

    /// Every row of `learn.csv`.
    pub fn read_learn(&self) -> Result<Vec<LearnRow>> {
        csv::read_rows(&self.dir.join(<LearnRow as csv::Row>::FILE))
    }

    /// Every row of `timing.csv`; empty if the file is missing.
    pub fn read_timing(&self) -> Result<Vec<TimingRow>> {
        let path = self.dir.join(<TimingRow as csv::Row>::FILE);
        if path.exists() {
            csv::read_rows(&path)
        } else {
            Ok(Vec::new())
        }
    }
}

/// The four CSV logs of a run, open while it trains.
pub struct Logs {
    /// `episodes.csv`.
    pub episodes: Log<EpisodeRow>,
    /// `evals.csv`.
    pub evals: Log<EvalRow>,
    /// `learn.csv`.
    pub learn: Log<LearnRow>,
    /// `timing.csv`.
    pub timing: Log<TimingRow>,
}

impl Logs {
    /// New logs (headers only) in a new run folder.
    pub fn create(run: &RunFolder) -> Result<Logs> {
        let d = run.path();
        Ok(Logs {
            episodes: Log::create(d)?,
            evals: Log::create(d)?,
            learn: Log::create(d)?,
            timing: Log::create(d)?,
        })
    }

    /// The logs of a run resumed from a checkpoint that saw them `len` bytes long, without
    /// what was written after it.
    pub fn resume(run: &RunFolder, len: &LogBytes) -> Result<Logs> {
        let d = run.path();
        Ok(Logs {
            episodes: Log::resume(d, len.episodes)?,
            evals: Log::resume(d, len.evals)?,
            learn: Log::resume(d, len.learn)?,
            timing: Log::resume(d, len.timing)?,
        })
    }

    /// The byte length of every log (for a checkpoint).
    pub fn bytes(&self) -> LogBytes {
        LogBytes {
            episodes: self.episodes.len(),
            evals: self.evals.len(),
            learn: self.learn.len(),
            timing: self.timing.len(),
        }
    }

    /// Flush and sync every log.
    pub fn sync(&mut self) -> Result<()> {
        self.episodes.sync()?;
        self.evals.sync()?;
        self.learn.sync()?;
        self.timing.sync()
    }
}

/// The current UTC time as `YYYYMMDD-HHMMSS` (for default folder names).
pub fn utc_stamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// `root/name`, or `root/name-2`, `root/name-3`, ... if it exists.
pub fn fresh_dir(root: &Path, name: &str) -> PathBuf {
    let mut dir = root.join(name);
    let mut k = 2;
    while dir.exists() {
        dir = root.join(format!("{name}-{k}"));
        k += 1;
    }
    dir
}

/// Days since 1970-01-01 to a civil date (Howard Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_dates() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(19_723), (2024, 1, 1));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
    }

    #[test]
    fn a_folder_with_a_run_is_not_reused() {
        let tmp = tempfile::tempdir().unwrap();
        let c = Config::embedded();
        let (run, lock) = RunFolder::create(Some(&tmp.path().join("r")), tmp.path(), &c).unwrap();
        assert_eq!(run.read_config().unwrap(), c);
        assert!(!RunFolder::is_run_folder(run.path()), "no episodes.csv yet");
        Logs::create(&run).unwrap();
        assert!(RunFolder::is_run_folder(run.path()));
        std::fs::create_dir_all(run.latest()).unwrap();
        // Held by this run: refused naming the holder.
        let e = RunFolder::create(Some(run.path()), tmp.path(), &c)
            .unwrap_err()
            .to_string();
        let pid = std::process::id();
        assert!(e.contains(&format!("in use by process {pid}")), "{e}");
        drop(lock);
        let e = RunFolder::create(Some(run.path()), tmp.path(), &c)
            .unwrap_err()
            .to_string();
        assert!(e.contains("already holds a run"), "{e}");
        let (named, _lock) = RunFolder::create(None, tmp.path(), &c).unwrap();
        assert!(named.name().starts_with("wac-s0-"), "{}", named.name());
    }
}
