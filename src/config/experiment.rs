//! `[experiment]`: which runs `wac experiment` makes (algorithms x seeds, ablations), how many
//! at a time, and the summary's bootstrap.

use serde::{Deserialize, Serialize};

use super::validate::{NAME_RULE, is_name};
use super::{Algo, Validator};

/// One ablation of `wac experiment`: a named set of overrides applied to one algorithm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AblationConfig {
    /// Its name: the group in the summary, the runs' `train.label`, part of their folder names.
    pub name: String,
    /// The algorithm it modifies.
    pub algo: Algo,
    /// `section.key=value` overrides, as with `--set`.
    pub set: Vec<String>,
}

/// `wac experiment`: which runs (algorithms x seeds, ablations), how many at a time, where the
/// experiment folder goes, and the summary's bootstrap (EXPERIMENTS.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Name of the experiment folder `experiments/<name>-<time>/` (empty: the file's stem).
    pub name: String,
    /// Algorithms trained plainly on every seed.
    pub algos: Vec<Algo>,
    /// Seeds 0..seeds (unless `seed_list` is given).
    pub seeds: u64,
    /// Explicit seeds (non-empty: replaces `seeds`).
    pub seed_list: Vec<u64>,
    /// Environment steps of every run (0: train.steps).
    pub steps: u64,
    /// Runs at a time (0: the machine's available cores).
    pub jobs: usize,
    /// The experiment folder (empty: `experiments/<name>-<time>/`).
    pub out: String,
    /// Evaluate the nominal PID on the same episodes, as a reference row.
    pub pid_reference: bool,
    /// Bootstrap resamples of each confidence interval.
    pub bootstrap_resamples: usize,
    /// Seed of the bootstrap.
    pub bootstrap_seed: u64,
    /// Ablations, each run on every seed.
    pub ablation: Vec<AblationConfig>,
    /// The policy-quality benchmark (`quality.md`, `quality.json`; src/experiment/quality.rs).
    pub quality: QualityConfig,
}

/// The policy-quality benchmark of `wac experiment`: every run's final policy
/// (`checkpoints/latest`) and the one `wac eval RUN` flies (`checkpoints/best`), beside the
/// nominal PID, on nominal and each scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QualityConfig {
    /// Run the benchmark after the runs (and after `--merge`).
    pub enabled: bool,
    /// Scenarios flown (nominal first, then the disturbances).
    pub scenarios: Vec<super::Scenario>,
    /// Episodes per model and scenario (the seeds of `eval.seed`).
    pub episodes: usize,
}

impl ExperimentConfig {
    /// The seeds of every run.
    pub fn seed_values(&self) -> Vec<u64> {
        if self.seed_list.is_empty() {
            (0..self.seeds).collect()
        } else {
            self.seed_list.clone()
        }
    }

    pub(super) fn validate(&self, v: &mut Validator) {
        v.check(
            "experiment.quality.episodes",
            self.quality.episodes,
            self.quality.episodes >= 1,
            "must be at least 1",
        );
        v.check(
            "experiment.quality.scenarios",
            format!("{:?}", self.quality.scenarios),
            !self.quality.enabled || !self.quality.scenarios.is_empty(),
            "must name at least one scenario when experiment.quality.enabled = true",
        );
        let mut seen = Vec::new();
        for (i, a) in self.algos.iter().enumerate() {
            v.check(
                &format!("experiment.algos[{i}]"),
                a,
                !seen.contains(a),
                "is listed twice",
            );
            seen.push(*a);
        }
        v.check(
            "experiment.algos",
            format!("{:?}", self.algos),
            !self.algos.is_empty() || !self.ablation.is_empty(),
            "must name at least one algorithm (or give an ablation)",
        );
        v.check(
            "experiment.seeds",
            self.seeds,
            (1..=10_000).contains(&self.seeds) || !self.seed_list.is_empty(),
            "must be in 1..=10000",
        );
        let mut sorted = self.seed_list.clone();
        sorted.sort_unstable();
        sorted.dedup();
        v.check(
            "experiment.seed_list",
            format!("{:?}", self.seed_list),
            sorted.len() == self.seed_list.len(),
            "must not repeat a seed",
        );
        v.check(
            "experiment.jobs",
            self.jobs,
            self.jobs <= 1024,
            "must be at most 1024 (0: every core)",
        );
        v.check(
            "experiment.name",
            format!("\"{}\"", self.name),
            self.name.is_empty() || is_name(&self.name),
            NAME_RULE,
        );
        v.check(
            "experiment.bootstrap_resamples",
            self.bootstrap_resamples,
            (100..=10_000_000).contains(&self.bootstrap_resamples),
            "must be in 100..=10000000",
        );
        let mut names: Vec<&str> = Vec::new();
        for (i, a) in self.ablation.iter().enumerate() {
            let key = format!("experiment.ablation[{i}].name");
            let n = a.name.as_str();
            v.check(&key, format!("\"{n}\""), is_name(n), NAME_RULE);
            v.check(
                &key,
                format!("\"{n}\""),
                n != "pid"
                    && !<Algo as clap::ValueEnum>::value_variants()
                        .iter()
                        .any(|a| a.name() == n)
                    && !names.contains(&n),
                "must be unique and not an algorithm's name or `pid`",
            );
            names.push(n);
            for (j, s) in a.set.iter().enumerate() {
                let k = s.split_once('=').map(|(k, _)| k.trim());
                v.check(
                    &format!("experiment.ablation[{i}].set[{j}]"),
                    format!("\"{s}\""),
                    k.is_some_and(|k| k.contains('.') && !k.starts_with("experiment.") && !["train.algo", "train.seed", "train.steps", "train.label"].contains(&k)),
                    "must be section.key=value, not experiment.*, train.algo, train.seed, train.steps or train.label (the experiment sets those)",
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, ConfigBuilder};

    #[test]
    fn experiment_defaults_and_overlays() {
        let c = Config::embedded();
        let e = &c.experiment;
        assert_eq!(e.algos, [Algo::Qac, Algo::Ddpg, Algo::Wac]);
        assert_eq!(e.seed_values(), [0, 1, 2, 3, 4]);
        assert!(e.pid_reference && e.steps == 300_000 && e.jobs == 0);
        let names: Vec<&str> = e.ablation.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names[..2], ["wac-no-episode-decay", "wac-fixed-gains"]);
        // The behaviour-cloning ablation toggles the default: it adds the term while the
        // default WAC has none, and must remove it if the default gets one.
        let bc = e
            .ablation
            .iter()
            .find(|a| a.set.iter().any(|s| s.starts_with("wac.bc_weight=")))
            .expect("an ablation toggles wac.bc_weight");
        let mut b = ConfigBuilder::new();
        for s in &bc.set {
            b.set(s).unwrap();
        }
        let with = b.build().unwrap();
        assert_ne!(
            with.wac.bc_weight > 0.0,
            c.wac.bc_weight > 0.0,
            "{}",
            bc.name
        );
        assert_eq!(
            bc.name.ends_with("no-bc"),
            c.wac.bc_weight > 0.0,
            "{}",
            bc.name
        );

        // A file's ablations replace the default list; `ablation = []` runs none.
        let mut b = ConfigBuilder::new();
        b.overlay_str(
            "[experiment]\nseed_list = [4, 9]\n[[experiment.ablation]]\nname = \"slow\"\n\
             algo = \"ddpg\"\nset = [\"train.tau=0.0001\"]\n",
            "x.toml",
        )
        .unwrap();
        let c = b.build().unwrap();
        assert_eq!(c.experiment.seed_values(), [4, 9]);
        assert_eq!(c.experiment.ablation.len(), 1);
        assert_eq!(c.experiment.ablation[0].algo, Algo::Ddpg);
        let mut b = ConfigBuilder::new();
        b.set("experiment.ablation=[]").unwrap();
        assert!(b.build().unwrap().experiment.ablation.is_empty());
        let mut b = ConfigBuilder::new();
        b.set("train.label=wac-fixed-gains").unwrap();
        assert_eq!(b.build().unwrap().train.label, "wac-fixed-gains");
    }

    #[test]
    fn experiment_errors_name_origin_key_and_value() {
        let fails = |layer: &str, want: &str| {
            let mut b = ConfigBuilder::new();
            let e = b
                .overlay_str(layer, "e.toml")
                .and_then(|b| b.build())
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{layer}: {e}");
        };
        fails(
            "[experiment]\nalgos = [\"wac\", \"wac\"]\n",
            "e.toml: experiment.algos[1] = wac: is listed twice",
        );
        fails("[experiment]\nalgos = [\"sac\"]\n", "sac");
        let mut b = ConfigBuilder::new();
        b.overlay_str("[experiment]\nalgos = [\"ddpg\", \"td3\"]\n", "e.toml")
            .unwrap();
        assert_eq!(b.build().unwrap().experiment.algos, [Algo::Ddpg, Algo::Td3]);
        fails(
            "[experiment]\nseeds = 0\n",
            "e.toml: experiment.seeds = 0: must be in 1..=10000",
        );
        fails(
            "[experiment]\nseed_list = [1, 1]\n",
            "experiment.seed_list = [1, 1]: must not repeat a seed",
        );
        fails(
            "[experiment]\nname = \"my run\"\n",
            "experiment.name = \"my run\": must be letters, digits",
        );
        fails(
            "[experiment]\nbootstrap_resamples = 10\n",
            "experiment.bootstrap_resamples = 10",
        );
        for algo in ["ddpg", "td3", "pid"] {
            fails(
                &format!("[[experiment.ablation]]\nname = \"{algo}\"\nalgo = \"wac\"\nset = []\n"),
                &format!(
                    "e.toml: experiment.ablation[0].name = \"{algo}\": must be unique and not an algorithm's name"
                ),
            );
        }
        fails(
            "[[experiment.ablation]]\nname = \"a\"\nalgo = \"wac\"\nset = [\"train.seed=3\"]\n",
            "experiment.ablation[0].set[0] = \"train.seed=3\": must be section.key=value, not",
        );
        fails(
            "[[experiment.ablation]]\nname = \"a\"\nalgo = \"wac\"\nset = [\"gain_net\"]\n",
            "experiment.ablation[0].set[0] = \"gain_net\"",
        );
        fails(
            "[[experiment.ablation]]\nname = \"a\"\nalgo = \"wac\"\nsets = []\n",
            "sets",
        );
        fails(
            "[train]\nlabel = \"../x\"\n",
            "e.toml: train.label = \"../x\"",
        );
    }
}
