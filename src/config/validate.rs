//! The validator every section reports its problems to: each problem names the layer the key
//! came from (a file, a `--set`, or the embedded defaults), the key, its value and what is
//! allowed; all problems are reported together.

use std::collections::BTreeMap;
use std::fmt::Display;

use crate::error::{Error, Result};

/// What [`is_name`] allows, for messages.
pub(super) const NAME_RULE: &str =
    "must be letters, digits, `-`, `_` or `.`, at most 64, not starting with `.`";

/// The largest learning rate the validator accepts.
pub const MAX_LEARNING_RATE: f64 = 1.0;

/// A name that is safe as a folder name: `[A-Za-z0-9_.-]{1,64}`, not starting with `.`.
pub fn is_name(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// A number as a message shows it: `1e308`, not its 309 digits.
pub fn num(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && x != 0.0 && !(1e-4..1e15).contains(&a) {
        format!("{x:e}")
    } else {
        x.to_string()
    }
}

/// Collects validation problems, each naming its origin, key and value.
pub struct Validator<'a> {
    origins: &'a BTreeMap<String, String>,
    problems: Vec<String>,
}

impl<'a> Validator<'a> {
    /// A validator with no problems yet; `origins` maps each dotted key to the layer that set it.
    pub(super) fn new(origins: &'a BTreeMap<String, String>) -> Self {
        Validator {
            origins,
            problems: Vec::new(),
        }
    }

    /// Record a problem unless `ok`.
    pub fn check(&mut self, key: &str, value: impl Display, ok: bool, allowed: impl Display) {
        if !ok {
            let origin = self.origin(key).to_string();
            // A value from a file can be long (a list, a string): quote its start.
            let value = crate::error::quoted(&value.to_string());
            self.problems
                .push(format!("{origin}: {key} = {value}: {allowed}"));
        }
    }
    /// Record a problem unless `ok`, for a rule that relates `key` to `other`: the message
    /// names both keys, both values and where each came from.
    pub fn related(
        &mut self,
        key: &str,
        value: impl Display,
        ok: bool,
        relation: &str,
        other: &str,
        other_value: impl Display,
    ) {
        if !ok {
            let other_origin = self.origin(other).to_string();
            self.check(
                key,
                value,
                false,
                format!("must be {relation} {other} = {other_value} (from {other_origin})"),
            );
        }
    }
    fn origin(&self, key: &str) -> &str {
        let base = key.split('[').next().unwrap_or(key);
        self.origins
            .get(base)
            .map(String::as_str)
            .unwrap_or("embedded defaults")
    }
    /// Require a finite value > 0.
    pub fn positive(&mut self, key: &str, x: f64) {
        self.check(
            key,
            num(x),
            x.is_finite() && x > 0.0,
            "must be finite and > 0",
        );
    }
    /// Require a finite value >= 0.
    pub fn nonneg(&mut self, key: &str, x: f64) {
        self.check(
            key,
            num(x),
            x.is_finite() && x >= 0.0,
            "must be finite and >= 0",
        );
    }
    /// Require a learning rate: finite, > 0 and at most [`MAX_LEARNING_RATE`] (a larger step
    /// diverges on the first updates; the paper's rates are 1e-4 to 1e-3).
    pub fn learning_rate(&mut self, key: &str, x: f64) {
        self.check(
            key,
            num(x),
            x.is_finite() && x > 0.0 && x <= MAX_LEARNING_RATE,
            format!("must be a learning rate in (0, {MAX_LEARNING_RATE}]"),
        );
    }
    /// Require a finite value.
    pub fn finite(&mut self, key: &str, x: f64) {
        self.check(key, num(x), x.is_finite(), "must be finite");
    }
    /// Require `lo <= x <= hi`.
    pub fn range(&mut self, key: &str, x: f64, lo: f64, hi: f64) {
        self.check(
            key,
            num(x),
            x >= lo && x <= hi,
            format!("must be in [{lo}, {hi}]"),
        );
    }
    /// Whether no problem has been recorded yet (a check that needs valid inputs runs after).
    pub(super) fn ok(&self) -> bool {
        self.problems.is_empty()
    }
    /// Every problem, joined into one error; `Ok` if there is none.
    pub(super) fn finish(self) -> Result<()> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Config(self.problems.join("; ")))
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::config::ConfigBuilder;

    fn error(sets: &[&str]) -> String {
        let mut b = ConfigBuilder::new();
        for s in sets {
            b.set(s).unwrap();
        }
        b.build().unwrap_err().to_string()
    }

    #[test]
    fn learning_rates_are_bounded() {
        for key in ["train.actor_lr", "train.critic_lr", "wac.finetune_lr"] {
            for v in ["1e308", "1.5", "0", "-1e-3"] {
                let e = error(&[&format!("{key}={v}")]);
                assert!(
                    e.contains(&format!("{key} = "))
                        && e.contains("must be a learning rate in (0, 1]"),
                    "{key}={v}: {e}"
                );
                assert!(e.len() < 200, "{e}");
            }
        }
        let mut b = ConfigBuilder::new();
        b.set("train.actor_lr=1").unwrap();
        assert!(b.build().is_ok());
    }

    #[test]
    fn network_depth_is_bounded() {
        let deep = format!("[{}]", vec!["8"; 2000].join(","));
        for key in ["network.actor_hidden", "network.watcher_hidden"] {
            let e = error(&[&format!("{key}={deep}")]);
            assert!(e.contains("must list 1 to 16 widths"), "{e}");
            // The error names the key and what is allowed, and stays one line.
            assert!(!e.contains('\n'));
        }
        let mut b = ConfigBuilder::new();
        b.set(&format!(
            "network.actor_hidden=[{}]",
            vec!["8"; 16].join(",")
        ))
        .unwrap();
        assert!(b.build().is_ok());
    }
}
