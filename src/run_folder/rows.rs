//! The rows of the run folder's CSV files: `episodes.csv` ([`EpisodeRow`]), `evals.csv`
//! ([`EvalRow`]), `learn.csv` ([`LearnRow`]) and `timing.csv` ([`TimingRow`]). Each names its
//! columns once and writes and reads them (see [`super::csv`]).

use serde::{Deserialize, Serialize};

use super::csv::{Column, Row, RowReader, RowWriter};
use crate::error::{Error, Result};
use crate::pid::N_ADJUSTABLE;

/// serde for a float that may be NaN (a mean over no steps): JSON has no NaN, so serde_json
/// writes it as `null`; this reads `null` back as NaN (and a number as itself), so a
/// `summary.json` whose evaluation had no steady-window step reads back.
pub(crate) mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
        if x.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_f64(*x)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

const fn req(name: &'static str) -> Column {
    Column::required(name)
}
const fn opt(name: &'static str) -> Column {
    Column::optional(name)
}

/// One training episode (a row of `episodes.csv`): `global_step` and `wall_seconds` at its end.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EpisodeRow {
    /// Episode number (1 for the first).
    pub episode: u64,
    /// Environment steps at the end of the episode.
    pub global_step: u64,
    /// Episode return.
    pub ret: f64,
    /// Steps in the episode.
    pub length: u64,
    /// Ended in a crash.
    pub terminated: bool,
    /// Cut by the time limit.
    pub truncated: bool,
    /// Mean blend weight of the watcher (0 for QAC and DDPG).
    pub mean_lambda: f64,
    /// Wall time since the run started, at the end of the episode, s.
    pub wall_seconds: f64,
}

impl Row for EpisodeRow {
    const FILE: &'static str = "episodes.csv";
    const COLUMNS: &'static [Column] = &[
        req("episode"),
        req("global_step"),
        req("return"),
        req("length"),
        req("terminated"),
        req("truncated"),
        req("mean_lambda"),
        req("wall_seconds"),
    ];

    fn write(&self, w: &mut RowWriter) {
        w.int(self.episode);
        w.int(self.global_step);
        w.fixed(self.ret, 4);
        w.int(self.length);
        w.flag(self.terminated);
        w.flag(self.truncated);
        w.fixed(self.mean_lambda, 6);
        w.fixed(self.wall_seconds, 3);
    }

    fn read(r: &mut RowReader<'_>) -> Result<Self> {
        Ok(EpisodeRow {
            episode: r.get()?,
            global_step: r.get()?,
            ret: r.get()?,
            length: r.get()?,
            terminated: r.flag()?,
            truncated: r.flag()?,
            mean_lambda: r.get()?,
            wall_seconds: r.get()?,
        })
    }
}

/// One evaluation of the deterministic actor alone (a row of `evals.csv`, and the
/// `final_eval` of `summary.json`, which has no `wall_seconds`).
///
/// The optional fields are always written by `wac train`; a reader does without them.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRow {
    /// Environment steps at the evaluation.
    pub global_step: u64,
    /// Mean return.
    pub return_mean: f64,
    /// Standard deviation of the return.
    #[serde(with = "nan_as_null")]
    pub return_std: f64,
    /// Crashed episodes.
    pub crashes: u64,
    /// Fraction of steady-window steps inside the height band (NaN: no episode reached the
    /// steady window).
    #[serde(with = "nan_as_null")]
    pub time_in_band: f64,
    /// Mean horizontal distance from the start over the steady window, m (NaN: no episode
    /// reached the steady window).
    #[serde(with = "nan_as_null")]
    pub horizontal_drift: f64,
    /// Mean horizontal distance from the start at the end of the episodes, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_drift: Option<f64>,
    /// Mean episode length, steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_length: Option<f64>,
    /// Hover success held.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hover_success: Option<bool>,
    /// Training wall time at the evaluation, s (`evals.csv` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wall_seconds: Option<f64>,
}

impl Row for EvalRow {
    const FILE: &'static str = "evals.csv";
    const COLUMNS: &'static [Column] = &[
        req("global_step"),
        req("return_mean"),
        req("return_std"),
        req("crashes"),
        req("time_in_band"),
        req("horizontal_drift"),
        opt("final_drift"),
        opt("mean_length"),
        opt("hover_success"),
        opt("wall_seconds"),
    ];

    fn write(&self, w: &mut RowWriter) {
        w.int(self.global_step);
        w.fixed(self.return_mean, 4);
        w.fixed(self.return_std, 4);
        w.int(self.crashes);
        w.fixed(self.time_in_band, 6);
        w.fixed(self.horizontal_drift, 6);
        w.opt_fixed(self.final_drift, 6);
        w.opt_fixed(self.mean_length, 2);
        w.opt_flag(self.hover_success);
        w.opt_fixed(self.wall_seconds, 3);
    }

    fn read(r: &mut RowReader<'_>) -> Result<Self> {
        Ok(EvalRow {
            global_step: r.get()?,
            return_mean: r.get()?,
            return_std: r.get()?,
            crashes: r.get()?,
            time_in_band: r.get()?,
            horizontal_drift: r.get()?,
            final_drift: r.opt()?,
            mean_length: r.opt()?,
            hover_success: r.opt_flag()?,
            wall_seconds: r.opt()?,
        })
    }
}

/// The learner over the last 1,000 steps (a row of `learn.csv`): the last update's losses and
/// values, the noise, and the watcher's blend weight and gain multipliers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LearnRow {
    /// Environment steps.
    pub global_step: u64,
    /// Critic loss of the last update.
    pub critic_loss: f64,
    /// Actor loss of the last update (with the behaviour-cloning term).
    pub actor_loss: f64,
    /// Its behaviour-cloning part.
    pub bc_loss: f64,
    /// Mean Q(s, a) of the last batch.
    pub q_mean: f64,
    /// Mean TD target of the last batch.
    pub y_mean: f64,
    /// Mean Q(s, mu(s)) of the last batch.
    pub q_pi_mean: f64,
    /// Mean Q(s, a_W) of the last watcher fine-tuning step, if one ran.
    pub watcher_q: Option<f64>,
    /// Stationary standard deviation of the exploration noise.
    pub noise_std: f64,
    /// Mean blend weight over the window's steps.
    pub lambda_mean: f64,
    /// Fraction of the window's steps on which the watcher acted.
    pub lambda_active: f64,
    /// Mean gain multipliers over the steps the watcher acted (none if it did not).
    pub multipliers: Option<[f64; N_ADJUSTABLE]>,
}

impl Row for LearnRow {
    const FILE: &'static str = "learn.csv";
    /// The `m_*` columns follow [`crate::pid::ADJUSTABLE_NAMES`] (tested).
    const COLUMNS: &'static [Column] = &[
        req("global_step"),
        req("critic_loss"),
        req("actor_loss"),
        req("bc_loss"),
        req("q_mean"),
        req("y_mean"),
        req("q_pi_mean"),
        req("watcher_q"),
        req("noise_std"),
        req("lambda_mean"),
        req("lambda_active"),
        req("m_kp_z"),
        req("m_ki_z"),
        req("m_kd_z"),
        req("m_kp_att"),
        req("m_kd_att"),
        req("m_kp_xy"),
        req("m_kd_xy"),
    ];

    fn write(&self, w: &mut RowWriter) {
        w.int(self.global_step);
        w.sci(self.critic_loss, 6);
        w.sci(self.actor_loss, 6);
        w.sci(self.bc_loss, 6);
        w.fixed(self.q_mean, 5);
        w.fixed(self.y_mean, 5);
        w.fixed(self.q_pi_mean, 5);
        w.opt_fixed(self.watcher_q, 5);
        w.fixed(self.noise_std, 4);
        w.fixed(self.lambda_mean, 5);
        w.fixed(self.lambda_active, 4);
        for j in 0..N_ADJUSTABLE {
            w.opt_fixed(self.multipliers.map(|m| m[j]), 5);
        }
    }

    fn read(r: &mut RowReader<'_>) -> Result<Self> {
        let mut row = LearnRow {
            global_step: r.get()?,
            critic_loss: r.get()?,
            actor_loss: r.get()?,
            bc_loss: r.get()?,
            q_mean: r.get()?,
            y_mean: r.get()?,
            q_pi_mean: r.get()?,
            watcher_q: r.opt()?,
            noise_std: r.get()?,
            lambda_mean: r.get()?,
            lambda_active: r.get()?,
            multipliers: None,
        };
        let mut m = [None; N_ADJUSTABLE];
        for x in &mut m {
            *x = r.opt()?;
        }
        row.multipliers = match m.iter().filter(|x| x.is_some()).count() {
            0 => None,
            N_ADJUSTABLE => Some(m.map(|x| x.unwrap_or(f64::NAN))),
            _ => {
                return Err(Error::Input(format!(
                    "{}: step {}: the gain multipliers must be all given or all empty",
                    Self::FILE,
                    row.global_step
                )));
            }
        };
        Ok(row)
    }
}

/// Timing of a stretch of 10,000 steps of training (a row of `timing.csv`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TimingRow {
    /// Environment steps at the end of the stretch.
    pub steps: u64,
    /// Wall time per 10,000 environment steps, s.
    pub wall_seconds_per_10k: f64,
    /// Mean time of one optimisation step, us.
    pub update_mean_us: f64,
    /// 99th percentile of the time of one optimisation step, us.
    pub update_p99_us: f64,
    /// Mean time of one decision, us.
    pub decision_mean_us: Option<f64>,
    /// Environment steps per second.
    pub steps_per_second: Option<f64>,
}

impl Row for TimingRow {
    const FILE: &'static str = "timing.csv";
    const COLUMNS: &'static [Column] = &[
        req("steps"),
        req("wall_seconds_per_10k"),
        req("update_mean_us"),
        req("update_p99_us"),
        opt("decision_mean_us"),
        opt("steps_per_second"),
    ];

    fn write(&self, w: &mut RowWriter) {
        w.int(self.steps);
        w.fixed(self.wall_seconds_per_10k, 4);
        w.fixed(self.update_mean_us, 2);
        w.fixed(self.update_p99_us, 2);
        w.opt_fixed(self.decision_mean_us, 3);
        w.opt_fixed(self.steps_per_second, 1);
    }

    fn read(r: &mut RowReader<'_>) -> Result<Self> {
        Ok(TimingRow {
            steps: r.get()?,
            wall_seconds_per_10k: r.get()?,
            update_mean_us: r.get()?,
            update_p99_us: r.get()?,
            decision_mean_us: r.opt()?,
            steps_per_second: r.opt()?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::csv::parse_rows;
    use super::*;
    use crate::pid::ADJUSTABLE_NAMES;

    /// Write rows, read them back: the same rows (fields in column order on both sides).
    fn round_trip<R: Row + PartialEq + std::fmt::Debug>(rows: &[R]) {
        let mut text = R::header() + "\n";
        for r in rows {
            assert_eq!(r.line().split(',').count(), R::COLUMNS.len(), "{}", R::FILE);
            text += &(r.line() + "\n");
        }
        assert_eq!(
            parse_rows::<R>(&text, R::FILE).unwrap(),
            rows,
            "{}",
            R::FILE
        );
    }

    #[test]
    fn every_row_reads_back_what_it_wrote() {
        round_trip(&[EpisodeRow {
            episode: 3,
            global_step: 1200,
            ret: -12.5,
            length: 400,
            terminated: true,
            truncated: false,
            mean_lambda: 0.25,
            wall_seconds: 7.5,
        }]);
        round_trip(&[EvalRow {
            global_step: 2000,
            return_mean: 950.5,
            return_std: 3.25,
            crashes: 1,
            time_in_band: 0.875,
            horizontal_drift: 0.125,
            final_drift: Some(0.5),
            mean_length: Some(999.5),
            hover_success: Some(true),
            wall_seconds: Some(12.25),
        }]);
        let learn = LearnRow {
            global_step: 3000,
            critic_loss: 1.5e-3,
            actor_loss: -2.25,
            bc_loss: 0.125,
            q_mean: -3.5,
            y_mean: -3.25,
            q_pi_mean: -3.0,
            watcher_q: Some(-2.5),
            noise_std: 0.375,
            lambda_mean: 0.0625,
            lambda_active: 0.5,
            multipliers: Some([1.5, 1.25, 1.125, 0.5, 0.75, 0.875, 1.0625]),
        };
        round_trip(&[
            learn,
            LearnRow {
                watcher_q: None,
                multipliers: None,
                ..learn
            },
        ]);
        round_trip(&[TimingRow {
            steps: 10_000,
            wall_seconds_per_10k: 5.5,
            update_mean_us: 250.25,
            update_p99_us: 400.5,
            decision_mean_us: Some(12.125),
            steps_per_second: Some(1818.5),
        }]);
    }

    #[test]
    fn the_multiplier_columns_are_the_adjustable_gains() {
        let m: Vec<String> = LearnRow::COLUMNS
            .iter()
            .filter_map(|c| c.name.strip_prefix("m_").map(String::from))
            .collect();
        assert_eq!(m, ADJUSTABLE_NAMES);
    }

    #[test]
    fn the_header_is_what_train_has_always_written() {
        assert_eq!(
            EpisodeRow::header(),
            "episode,global_step,return,length,terminated,truncated,mean_lambda,wall_seconds"
        );
        assert_eq!(
            EvalRow::header(),
            "global_step,return_mean,return_std,crashes,time_in_band,horizontal_drift,\
             final_drift,mean_length,hover_success,wall_seconds"
        );
        assert_eq!(
            TimingRow::header(),
            "steps,wall_seconds_per_10k,update_mean_us,update_p99_us,decision_mean_us,\
             steps_per_second"
        );
        assert_eq!(
            LearnRow::header(),
            "global_step,critic_loss,actor_loss,bc_loss,q_mean,y_mean,q_pi_mean,watcher_q,\
             noise_std,lambda_mean,lambda_active,m_kp_z,m_ki_z,m_kd_z,m_kp_att,m_kd_att,\
             m_kp_xy,m_kd_xy"
        );
    }

    #[test]
    fn readers_need_only_the_required_columns_and_say_which_are_missing() {
        let rows: Vec<EvalRow> = parse_rows(
            "horizontal_drift,global_step,return_mean,return_std,crashes,time_in_band,extra\n\
             0.5,300,100,10,2,0.5,x\n",
            "evals.csv",
        )
        .unwrap();
        assert_eq!((rows[0].global_step, rows[0].crashes), (300, 2));
        assert_eq!((rows[0].final_drift, rows[0].wall_seconds), (None, None));
        let e = parse_rows::<EvalRow>("global_step,return_mean\n1,2\n", "evals.csv")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(
                "evals.csv: missing column `return_std`, `crashes`, `time_in_band`, \
                 `horizontal_drift` (columns: global_step, return_mean)"
            ),
            "{e}"
        );
        assert!(!e.contains('\n'));
        let e = parse_rows::<TimingRow>(
            "steps,wall_seconds_per_10k,update_mean_us,update_p99_us\n10,x,1,2\n",
            "timing.csv",
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("timing.csv:2: column `wall_seconds_per_10k`: `x`"),
            "{e}"
        );
    }
}
