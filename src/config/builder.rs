//! The layered loading of a [`Config`]: the embedded defaults, then overlays (a preset, a
//! user's file), then `--set section.key=value`. Every layer may change only keys that exist,
//! with values of the same type (an integer is accepted as a number); the builder remembers
//! which layer set each key, so a validation problem names the file or flag it came from.

use std::collections::BTreeMap;
use std::path::Path;

use super::{Config, DEFAULT_TOML};
use crate::error::{Error, Result};

/// Builds a [`Config`] from the embedded defaults and user layers.
#[derive(Clone, Debug)]
pub struct ConfigBuilder {
    table: toml::Table,
    /// Which layer last set each dotted key (for error messages).
    origins: BTreeMap<String, String>,
}

impl Default for ConfigBuilder {
    fn default() -> Self {
        Self::new()
    }
}

impl ConfigBuilder {
    /// Start from the embedded defaults.
    pub fn new() -> Self {
        let table: toml::Table = toml::from_str(DEFAULT_TOML).expect("embedded config parses");
        ConfigBuilder {
            table,
            origins: BTreeMap::new(),
        }
    }

    /// Overlay TOML text; `origin` names it in errors (a path, or "preset ddpg").
    pub fn overlay_str(&mut self, text: &str, origin: &str) -> Result<&mut Self> {
        let layer: toml::Table = toml::from_str(text).map_err(|e| {
            Error::Config(format!(
                "{origin}: not valid TOML: {}",
                one_line(&e.to_string())
            ))
        })?;
        merge_table(&mut self.table, layer, "", origin, &mut self.origins)?;
        Ok(self)
    }

    /// Overlay a TOML file.
    pub fn overlay_file(&mut self, path: &Path) -> Result<&mut Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        self.overlay_str(&text, &path.display().to_string())
    }

    /// Apply one `section.key=value` override. The value is read as a TOML literal
    /// (`1e-3`, `true`, `[1, 2]`, `"text"`); a bare word is taken as a string.
    pub fn set(&mut self, assignment: &str) -> Result<&mut Self> {
        let origin = format!("--set {assignment}");
        let (key, raw) = assignment
            .split_once('=')
            .ok_or_else(|| Error::Config(format!("{origin}: expected section.key=value")))?;
        self.set_value(key.trim(), parse_literal(raw.trim()), &origin)
    }

    /// Set the dotted `key` to `value`, typed (no TOML text in between); `origin` names the
    /// layer in errors: the flag the user typed, such as `--bind 10.0.0.2:14600`.
    pub fn set_value(&mut self, key: &str, value: toml::Value, origin: &str) -> Result<&mut Self> {
        let mut parts: Vec<&str> = key.split('.').collect();
        if parts.len() < 2 || parts.iter().any(|p| p.is_empty()) {
            return Err(Error::Config(format!(
                "{origin}: key `{key}` must be section.key (for example train.seed)"
            )));
        }
        let last = parts.pop().unwrap_or_default();
        let mut layer = toml::Table::new();
        layer.insert(last.to_string(), value);
        let mut wrapped = layer;
        for p in parts.iter().rev() {
            let mut t = toml::Table::new();
            t.insert((*p).to_string(), toml::Value::Table(wrapped));
            wrapped = t;
        }
        merge_table(&mut self.table, wrapped, "", origin, &mut self.origins)?;
        Ok(self)
    }

    /// Deserialise and validate.
    pub fn build(&self) -> Result<Config> {
        let config: Config =
            toml::Value::Table(self.table.clone())
                .try_into()
                .map_err(|e: toml::de::Error| {
                    let msg = e.to_string();
                    let (what, key) = match msg.split_once("\nin `") {
                        Some((w, k)) => (w.trim().to_string(), k.trim_end_matches(['`', '\n'])),
                        None => (one_line(&msg), ""),
                    };
                    let origin = self
                        .origins
                        .get(key)
                        .map(String::as_str)
                        .unwrap_or("embedded defaults");
                    Error::Config(format!("{origin}: {key}: {what}"))
                })?;
        config.validate_with(&self.origins)?;
        Ok(config)
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn parse_literal(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    }
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Datetime(_) => "a date",
        toml::Value::Array(_) => "an array",
        toml::Value::Table(_) => "a table",
    }
}

/// Merge `layer` into `base`; every key must exist in `base` with a compatible type.
fn merge_table(
    base: &mut toml::Table,
    layer: toml::Table,
    prefix: &str,
    origin: &str,
    origins: &mut BTreeMap<String, String>,
) -> Result<()> {
    for (k, new) in layer {
        let path = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        let Some(old) = base.get_mut(&k) else {
            let known: Vec<&str> = base.keys().map(String::as_str).collect();
            let place = if prefix.is_empty() {
                "sections".to_string()
            } else {
                format!("keys in [{prefix}]")
            };
            return Err(Error::Config(format!(
                "{origin}: unknown key `{path}` (known {place}: {})",
                known.join(", ")
            )));
        };
        match (old, new) {
            (toml::Value::Table(o), toml::Value::Table(n)) => {
                merge_table(o, n, &path, origin, origins)?;
            }
            (old, new) => {
                let new = coerce(old, new).map_err(|new| {
                    Error::Config(format!(
                        "{origin}: {path} = {}: expected {}",
                        render(&new),
                        type_name(old)
                    ))
                })?;
                *old = new;
                origins.insert(path, origin.to_string());
            }
        }
    }
    Ok(())
}

fn render(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => format!("\"{s}\""),
        other => other.to_string(),
    }
}

/// Accept `new` in place of `old` if the types agree (an integer is accepted as a number).
fn coerce(old: &toml::Value, new: toml::Value) -> std::result::Result<toml::Value, toml::Value> {
    use toml::Value as V;
    match (old, new) {
        (V::Float(_), V::Integer(i)) => Ok(V::Float(i as f64)),
        (V::Array(o), V::Array(n)) => {
            // Arrays: coerce element-wise against the first element of the old array.
            match o.first() {
                None => Ok(V::Array(n)),
                Some(proto) => {
                    let mut out = Vec::with_capacity(n.len());
                    for x in n {
                        out.push(coerce(proto, x)?);
                    }
                    Ok(V::Array(out))
                }
            }
        }
        (V::Table(_), n @ V::Table(_)) => Ok(n),
        (o, n) if std::mem::discriminant(o) == std::mem::discriminant(&n) => Ok(n),
        (_, n) => Err(n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ActionMap;

    #[test]
    fn set_overrides_and_coerces_integers() {
        let mut b = ConfigBuilder::new();
        b.set("airframe.mass=1").unwrap();
        b.set("task.action_map=hover").unwrap();
        let c = b.build().unwrap();
        assert_eq!(c.airframe.mass, 1.0);
        assert_eq!(c.task.action_map, ActionMap::Hover);
    }

    #[test]
    fn the_cubic_tail_needs_a_reach_above_the_span() {
        let build = |sets: &[&str]| {
            let mut b = ConfigBuilder::new();
            for s in sets {
                b.set(s).unwrap();
            }
            b.build().map_err(|e| e.to_string())
        };
        // Unused (and not refused) with the parl map, as task.action_span.
        assert!(build(&["task.action_map=parl", "task.action_span_max=4"]).is_ok());
        let e = build(&[
            "task.action_map=hover",
            "task.action_span=2",
            "task.action_span_max=1.5",
        ])
        .unwrap_err();
        assert!(
            e.contains("task.action_span_max = 1.5: must be at least task.action_span"),
            "{e}"
        );
        let e = build(&[
            "task.action_map=hover",
            "task.action_span=0",
            "task.action_span_max=3",
        ])
        .unwrap_err();
        assert!(e.contains("task.action_span_max = 3"), "{e}");
        let c = build(&[
            "task.action_map=hover",
            "task.action_span=1.86",
            "task.action_span_max=4.8",
        ]);
        assert_eq!(c.unwrap().task.action_span_max, 4.8);
    }

    #[test]
    fn errors_name_origin_key_and_value() {
        let mut b = ConfigBuilder::new();
        let e = b.set("airframe.mas=1").unwrap_err().to_string();
        assert!(
            e.contains("unknown key `airframe.mas`") && e.contains("mass"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        let e = b
            .overlay_str("[airframe]\nmass = -1.0\n", "my.toml")
            .unwrap()
            .build();
        let e = e.unwrap_err().to_string();
        assert!(
            e.contains("my.toml: airframe.mass = -1: must be finite and > 0"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        let e = b.set("airframe.mass=heavy").unwrap_err().to_string();
        assert!(
            e.contains("airframe.mass = \"heavy\": expected a number"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        b.set("task.action_map=sideways").unwrap();
        let e = b.build().unwrap_err().to_string();
        assert!(
            e.contains("task.action_map") && e.contains("sideways"),
            "{e}"
        );

        let mut b = ConfigBuilder::new();
        b.set("airframe.substep=0.003").unwrap();
        let e = b.build().unwrap_err().to_string();
        assert!(e.contains("whole number of sub-steps"), "{e}");

        let mut b = ConfigBuilder::new();
        b.set("airframe.voltage_max=0.05").unwrap();
        let e = b.build().unwrap_err().to_string();
        assert!(e.contains("airframe.voltage_max = 0.05"), "{e}");

        let mut b = ConfigBuilder::new();
        let e = b
            .overlay_str("[airframe\nmass=1", "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("config: bad.toml: not valid TOML"), "{e}");
        assert!(!e.contains('\n'), "{e}");
    }
}
