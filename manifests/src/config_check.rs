//! Checking the values of a config file against their documented ranges and vocabularies: the
//! one way the stages' TOML files (train.toml, curate.toml) say that a value is out of range,
//! naming the file, the line (when the file writes the key), the key, the value and the range or
//! the valid choices. (The mixture recipe validates its few values in
//! `wamdata_mixture::Recipe::validate`.)
//!
//! A stage lists its settings as `(key, value, Range)` — or walks its resolved config with
//! [`numeric_leaves`] and looks each key up in a table of ranges, so a new field without a
//! documented range fails that stage's tests — and calls [`check`]; [`ConfigError::with_line`]
//! adds the line once the text is known.

/// The documented range of a numeric setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Range {
    /// Finite and > 0.
    Positive,
    /// Finite and ≥ 0.
    NonNegative,
    /// In [0, 1).
    FractionBelowOne,
    /// In [0, 1].
    Fraction,
    /// An integer ≥ 1.
    AtLeastOne,
    /// An integer ≥ 0 (any count).
    Count,
    /// Finite, in [lo, hi].
    Between(f64, f64),
}

impl Range {
    /// Whether `v` is in the range.
    pub fn holds(self, v: f64) -> bool {
        match self {
            Range::Positive => v.is_finite() && v > 0.0,
            Range::NonNegative => v.is_finite() && v >= 0.0,
            Range::FractionBelowOne => (0.0..1.0).contains(&v),
            Range::Fraction => (0.0..=1.0).contains(&v),
            Range::AtLeastOne => v >= 1.0 && v.fract() == 0.0,
            Range::Count => v >= 0.0 && v.fract() == 0.0,
            Range::Between(lo, hi) => (lo..=hi).contains(&v),
        }
    }

    /// The range as the docs and the errors say it.
    pub fn text(self) -> String {
        match self {
            Range::Positive => "a finite number > 0".into(),
            Range::NonNegative => "a finite number >= 0".into(),
            Range::FractionBelowOne => "a fraction in [0, 1)".into(),
            Range::Fraction => "a fraction in [0, 1]".into(),
            Range::AtLeastOne => "an integer >= 1".into(),
            Range::Count => "an integer >= 0".into(),
            Range::Between(lo, hi) => format!("a number in [{lo}, {hi}]"),
        }
    }
}

/// A config value that is not valid.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A number out of its documented range.
    #[error("{file}{}: {key} = {value} is out of range: {range}", line_suffix(*.line))]
    Range {
        /// The config file.
        file: String,
        /// Its line, when the file writes the key (a default has none).
        line: Option<usize>,
        /// The dotted key (`episode.max_removed_fraction`).
        key: String,
        /// The value as read.
        value: String,
        /// The documented range.
        range: String,
    },
    /// A name that is not one of the valid choices.
    #[error("{file}{}: {key} = \"{value}\" is not one of: {choices}", line_suffix(*.line))]
    Choice {
        /// The config file.
        file: String,
        /// Its line, when the file writes the key.
        line: Option<usize>,
        /// The dotted key.
        key: String,
        /// The value as read.
        value: String,
        /// The valid choices, comma-separated.
        choices: String,
    },
    /// Two settings that contradict each other.
    #[error("{file}{}: {key}: {message}", line_suffix(*.line))]
    Conflict {
        /// The config file.
        file: String,
        /// The line of `key`, when the file writes it.
        line: Option<usize>,
        /// The dotted key the message is about.
        key: String,
        /// What does not hold.
        message: String,
    },
}

fn line_suffix(line: Option<usize>) -> String {
    line.map_or_else(String::new, |l| format!(":{l}"))
}

impl ConfigError {
    /// The dotted key the error is about.
    pub fn key(&self) -> &str {
        match self {
            ConfigError::Range { key, .. }
            | ConfigError::Choice { key, .. }
            | ConfigError::Conflict { key, .. } => key,
        }
    }

    /// The same error with the line of its key in `text` (the file's contents), when written.
    pub fn with_line(mut self, text: &str) -> ConfigError {
        let found = line_of(text, self.key());
        match &mut self {
            ConfigError::Range { line, .. }
            | ConfigError::Choice { line, .. }
            | ConfigError::Conflict { line, .. } => *line = found,
        }
        self
    }
}

/// Checks `settings` (`(key, value, range)`) in order; the first out of range is the error.
pub fn check<'a>(
    file: &str,
    settings: impl IntoIterator<Item = (&'a str, f64, Range)>,
) -> Result<(), ConfigError> {
    for (key, value, range) in settings {
        if !range.holds(value) {
            return Err(ConfigError::Range {
                file: file.to_string(),
                line: None,
                key: key.to_string(),
                value: value.to_string(),
                range: range.text(),
            });
        }
    }
    Ok(())
}

/// Checks that `value` of `key` is one of `choices`.
pub fn check_choice(
    file: &str,
    key: &str,
    value: &str,
    choices: &[&str],
) -> Result<(), ConfigError> {
    if choices.contains(&value) {
        return Ok(());
    }
    Err(ConfigError::Choice {
        file: file.to_string(),
        line: None,
        key: key.to_string(),
        value: value.to_string(),
        choices: choices.join(", "),
    })
}

/// Every numeric leaf of a resolved config (as serde serialises it) as `(dotted key, value)`,
/// in key order; arrays are left out.
pub fn numeric_leaves(config: &serde_json::Value) -> Vec<(String, f64)> {
    fn walk(v: &serde_json::Value, prefix: &str, out: &mut Vec<(String, f64)>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(x, &key, out);
                }
            }
            serde_json::Value::Number(n) => {
                out.push((prefix.to_string(), n.as_f64().unwrap_or(f64::NAN)));
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk(config, "", &mut out);
    out
}

/// The number at the dotted `key` of a resolved config; `NaN` for a `null` (how serde_json
/// writes a non-finite float), `None` where there is no number.
pub fn number_at(config: &serde_json::Value, key: &str) -> Option<f64> {
    let v = key.split('.').try_fold(config, |v, k| v.get(k))?;
    match v {
        serde_json::Value::Number(n) => n.as_f64(),
        serde_json::Value::Null => Some(f64::NAN),
        _ => None,
    }
}

/// The line (1-based) of `key` (`optim.lr`, `batch_size`) in TOML `text`: under its `[table]`
/// header, or as a dotted key at the top level. `None` when it is not written there (a default).
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    let (table, leaf) = key.rsplit_once('.').unwrap_or(("", key));
    let assigns = |line: &str, k: &str| {
        line.strip_prefix(k)
            .is_some_and(|rest| rest.trim_start().starts_with('='))
    };
    let mut current = String::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if let Some(h) = line.strip_prefix('[') {
            current = h
                .trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
            continue;
        }
        if (current == table && assigns(line, leaf)) || (current.is_empty() && assigns(line, key)) {
            return Some(i + 1);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_hold_and_refuse_non_finite_values() {
        for r in [
            Range::Positive,
            Range::NonNegative,
            Range::Fraction,
            Range::FractionBelowOne,
            Range::AtLeastOne,
            Range::Count,
            Range::Between(0.0, 255.0),
        ] {
            assert!(!r.holds(f64::NAN), "{r:?}");
            assert!(!r.holds(f64::INFINITY), "{r:?}");
            assert!(!r.holds(-1.0), "{r:?}");
        }
        assert!(Range::Fraction.holds(1.0) && !Range::FractionBelowOne.holds(1.0));
        assert!(!Range::Fraction.holds(7.0));
        assert!(!Range::AtLeastOne.holds(0.0) && !Range::AtLeastOne.holds(1.5));
        assert!(Range::Count.holds(0.0));
        assert!(
            Range::Between(0.0, 255.0).holds(255.0) && !Range::Between(0.0, 255.0).holds(256.0)
        );
    }

    #[test]
    fn errors_name_file_line_key_value_and_range() {
        let text = "[vision]\nroles = [\"head\"]\n\n[episode]\nmax_removed_fraction = 7.0\n";
        let e = check(
            "c.toml",
            [
                ("vision.frozen.min_run", 8.0, Range::AtLeastOne),
                ("episode.max_removed_fraction", 7.0, Range::Fraction),
            ],
        )
        .unwrap_err()
        .with_line(text);
        assert_eq!(
            e.to_string(),
            "c.toml:5: episode.max_removed_fraction = 7 is out of range: a fraction in [0, 1]"
        );
        let e = check_choice("c.toml", "vision.roles", "haed", &["head", "wrist"])
            .unwrap_err()
            .with_line(text);
        assert_eq!(
            e.to_string(),
            "c.toml:2: vision.roles = \"haed\" is not one of: head, wrist"
        );
        assert_eq!(line_of(text, "episode.min_segment_frames"), None);
    }

    #[test]
    fn numeric_leaves_walk_nested_tables() {
        let v = serde_json::json!({"a": {"b": 1, "c": [1, 2], "d": {"e": 0.5}}, "f": "x"});
        assert_eq!(
            numeric_leaves(&v),
            vec![("a.b".to_string(), 1.0), ("a.d.e".to_string(), 0.5)]
        );
        assert_eq!(number_at(&v, "a.d.e"), Some(0.5));
        assert_eq!(number_at(&v, "f"), None);
        assert!(
            number_at(&serde_json::json!({"x": null}), "x")
                .unwrap()
                .is_nan()
        );
    }
}
