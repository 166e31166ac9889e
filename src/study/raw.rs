//! The study file as read, before any value is checked: each table with
//! fixed keys deserialized into a raw struct whose fields hold the TOML
//! values as written (`None`: not given), and [`Ctx`], which reads those
//! values and names the file, the dotted key and the reason when one is not
//! what its key takes.
//!
//! A raw struct's keys are checked against the file's before it is
//! deserialized, so an unknown key is refused with this module's message (the
//! closest known key, and the list of them) rather than serde's; the
//! struct's `deny_unknown_fields` only guards that the list and the fields
//! agree. Values stay [`Value`]s because each key's refusal has its own
//! wording (`expected a whole number, found string`, `must be >= 1`, ...),
//! which the validation steps give.

use serde::Deserialize;
use serde::de::value::{MapDeserializer, SeqDeserializer};
use serde::de::{DeserializeOwned, Deserializer, IntoDeserializer, Visitor};
use toml::{Table, Value};

use super::config::StudyError;

/// Declares the raw struct of a table with fixed keys: one `Option<Value>`
/// field per key, and `KEYS`, the keys in the order messages list them.
macro_rules! raw_table {
    ($(#[$doc:meta])* $name:ident { $($key:ident),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub(super) struct $name {
            $(pub(super) $key: Option<Value>,)+
        }

        impl $name {
            /// The table's keys, in the order messages list them.
            pub(super) const KEYS: &'static [&'static str] = &[$(stringify!($key)),+];
        }
    };
}

raw_table! {
    /// The top-level tables of a study file.
    RawStudy { study, scenario, vary, gains, tolerance, requirement, sensitivity, search, tune, estimate }
}

raw_table! {
    /// `[study]`: the header.
    RawHeader { name, description, seed, runs, sampler, group_by, group_bins }
}

raw_table! {
    /// `normal = { mean, std, min, max }` of a `[vary.<param>]`.
    RawNormal { mean, std, min, max }
}

raw_table! {
    /// One `[[requirement]]`.
    RawRequirement { name, formula, scale }
}

raw_table! {
    /// `[sensitivity]`.
    RawSensitivity { metrics, bootstrap, confidence }
}

raw_table! {
    /// `[search]`.
    RawSearch { noise_seeds, budget }
}

raw_table! {
    /// `[estimate]`.
    RawEstimate { method, level_probability, per_level, max_levels, target_cov, budget }
}

raw_table! {
    /// `[tune]`.
    RawTune { start, gains, budget, train, validate, objective, cvar_level }
}

/// One `[[gains]]` table: its name, its design and its gain fields (every
/// other key, checked against the declared gain fields before it is read).
#[derive(Debug, Deserialize)]
pub(super) struct RawGainSet {
    pub(super) name: Option<Value>,
    pub(super) design: Option<Value>,
    pub(super) law: Option<Value>,
    #[serde(flatten)]
    pub(super) fields: Table,
}

impl RawStudy {
    /// Parses `text`: invalid TOML is refused with its line and column, an
    /// unknown top-level table by name.
    pub(super) fn parse(cx: &Ctx, text: &str) -> Result<RawStudy, StudyError> {
        let doc: Table = match text.parse::<Table>() {
            Ok(t) => t,
            Err(e) => {
                let (line, col) = e.span().map(|s| line_col(text, s.start)).unwrap_or((0, 0));
                return cx.err(format!("line {line} column {col}"), format!("invalid TOML: {}", e.message()));
            }
        };
        cx.read("", Value::Table(doc), RawStudy::KEYS, "table")
    }
}

/// The closest known key, if it is close enough to be a typo: a known key
/// that begins with `key` (a name cut short, the shortest such), else the
/// one fewest edits away.
pub fn suggest<'a>(key: &str, known: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let known: Vec<&str> = known.into_iter().collect();
    let cut_short =
        known.iter().filter(|k| key.len() >= 4 && k.len() > key.len() && k.starts_with(key)).min_by_key(|k| k.len());
    if let Some(k) = cut_short {
        return Some(k);
    }
    known
        .into_iter()
        .map(|k| (strsim::levenshtein(key, k), k))
        .filter(|(d, k)| *d <= 2.max(k.len() / 4))
        .min()
        .map(|(_, k)| k)
}

/// ` (did you mean `x`?)` when a known key is close to `key`, else empty.
pub(super) fn did_you_mean<'a>(key: &str, known: impl IntoIterator<Item = &'a str>) -> String {
    suggest(key, known).map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default()
}

/// The dotted key `path.key` (`key` at the top level).
pub(super) fn join(path: &str, key: &str) -> String {
    if path.is_empty() { key.to_string() } else { format!("{path}.{key}") }
}

/// Line and column (1-based) of byte `offset` in `text`.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(before.len(), |p| before.len() - p - 1) + 1;
    (line, col)
}

/// The study file being read: every refusal names it.
pub(super) struct Ctx<'a> {
    /// The study file.
    pub(super) file: &'a str,
}

impl Ctx<'_> {
    /// The refusal of `key` for `reason`.
    pub(super) fn err<T>(&self, key: impl Into<String>, reason: impl Into<String>) -> Result<T, StudyError> {
        Err(StudyError { file: self.file.to_string(), key: key.into(), reason: reason.into() })
    }

    /// The refusal of an unknown `key` under `path`: the closest known key,
    /// and the list of them.
    pub(super) fn unknown<'k, T>(
        &self,
        path: &str,
        key: &str,
        known: impl IntoIterator<Item = &'k str>,
        what: &str,
    ) -> Result<T, StudyError> {
        // The list as well as a guess: a near name may be another metric
        // (`ss_error_max` is close to `ss_error_mean` and to `ss_error_max_abs`).
        let known: Vec<&str> = known.into_iter().collect();
        self.err(
            join(path, key),
            format!(
                "unknown {what}{}; the known ones are {}",
                did_you_mean(key, known.iter().copied()),
                known.join(", ")
            ),
        )
    }

    /// The table `path` of a raw struct `T`: refused unless it is a table,
    /// and at its first key not in `known` (a `what`, for the message).
    pub(super) fn read<T: DeserializeOwned>(
        &self,
        path: &str,
        v: Value,
        known: &[&str],
        what: &str,
    ) -> Result<T, StudyError> {
        let t = self.table(path, &v)?;
        if let Some(key) = t.keys().find(|k| !known.contains(&k.as_str())) {
            return self.unknown(path, key, known.iter().copied(), what);
        }
        self.decode(path, v)
    }

    /// The table `path` as the raw struct `T`, its keys already checked.
    pub(super) fn decode<T: DeserializeOwned>(&self, path: &str, v: Value) -> Result<T, StudyError> {
        // Every field is a value or a table of them, so only a key the struct
        // lacks (a mistake in this module, which the tests rule out) fails.
        T::deserialize(Lossless(v)).or_else(|e| self.err(path, e.message().to_string()))
    }

    /// `v` as a table.
    pub(super) fn table<'v>(&self, key: &str, v: &'v Value) -> Result<&'v Table, StudyError> {
        v.as_table().map_or_else(|| self.err(key, format!("expected a table, found {}", v.type_str())), Ok)
    }

    /// `v` as a finite number.
    pub(super) fn number(&self, key: &str, v: &Value) -> Result<f64, StudyError> {
        let x = match v {
            Value::Float(f) => *f,
            Value::Integer(i) => *i as f64,
            other => {
                return self.err(key, format!("expected a number, found {}", other.type_str()));
            }
        };
        if !x.is_finite() {
            return self.err(key, "must be a finite number");
        }
        Ok(x)
    }

    /// `v` as a whole number of at least `min`.
    pub(super) fn integer(&self, key: &str, v: &Value, min: i64) -> Result<i64, StudyError> {
        match v {
            Value::Integer(i) if *i >= min => Ok(*i),
            Value::Integer(_) => self.err(key, format!("must be >= {min}")),
            other => self.err(key, format!("expected a whole number, found {}", other.type_str())),
        }
    }

    /// `v` as a string.
    pub(super) fn string<'v>(&self, key: &str, v: &'v Value) -> Result<&'v str, StudyError> {
        v.as_str().map_or_else(|| self.err(key, format!("expected a string, found {}", v.type_str())), Ok)
    }

    /// `v` as an array of finite numbers (an element at fault named `key[i]`).
    pub(super) fn numbers(&self, key: &str, v: &Value) -> Result<Vec<f64>, StudyError> {
        let arr = v
            .as_array()
            .map_or_else(|| self.err(key, format!("expected an array of numbers, found {}", v.type_str())), Ok)?;
        arr.iter().enumerate().map(|(i, x)| self.number(&format!("{key}[{i}]"), x)).collect()
    }
}

/// A TOML value as a serde deserializer that keeps dates and times.
/// `toml::Value`'s own hands a datetime over as its text, so a raw field
/// would hold `name = 1979-05-27` as the string "1979-05-27"; this one hands
/// it over as the TOML parser does, and the field holds a datetime, refused
/// as one.
struct Lossless(Value);

impl<'de> Deserializer<'de> for Lossless {
    type Error = toml::de::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.0 {
            Value::Datetime(d) => visitor.visit_map(toml_datetime::de::DatetimeDeserializer::new(d)),
            Value::Array(a) => {
                let mut seq = SeqDeserializer::new(a.into_iter().map(Lossless));
                let out = visitor.visit_seq(&mut seq)?;
                seq.end()?;
                Ok(out)
            }
            Value::Table(t) => {
                let mut map = MapDeserializer::new(t.into_iter().map(|(k, v)| (k, Lossless(v))));
                let out = visitor.visit_map(&mut map)?;
                map.end()?;
                Ok(out)
            }
            scalar => scalar.deserialize_any(visitor),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        // A key that is there is a value (an absent one never reaches here).
        visitor.visit_some(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf unit unit_struct
        newtype_struct seq tuple tuple_struct map struct enum identifier ignored_any
    }
}

impl IntoDeserializer<'_, toml::de::Error> for Lossless {
    type Deserializer = Lossless;

    fn into_deserializer(self) -> Lossless {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> Value {
        Value::Table(text.parse::<Table>().unwrap())
    }

    #[test]
    fn every_key_of_a_raw_struct_is_a_field_and_its_value_is_kept_as_written() {
        fn all<T: DeserializeOwned>(keys: &[&str]) -> T {
            let mut t = Table::new();
            for (i, k) in keys.iter().enumerate() {
                t.insert(k.to_string(), Value::Integer(i as i64));
            }
            Ctx { file: "f.toml" }.read::<T>("t", Value::Table(t), keys, "key").unwrap()
        }
        let s: RawStudy = all(RawStudy::KEYS);
        assert_eq!(s.tune, Some(Value::Integer(8)));
        let _: RawRequirement = all(RawRequirement::KEYS);
        let h: RawHeader = all(RawHeader::KEYS);
        assert_eq!((h.name, h.group_bins), (Some(Value::Integer(0)), Some(Value::Integer(6))));
        let _: RawNormal = all(RawNormal::KEYS);
        let _: RawSensitivity = all(RawSensitivity::KEYS);
        let _: RawSearch = all(RawSearch::KEYS);
        let t: RawTune = all(RawTune::KEYS);
        assert_eq!(t.cvar_level, Some(Value::Integer(6)));
        // Dates and times stay what they are, at any depth.
        let text = "study = 1979-05-27T07:32:00Z\ntune = { start = 07:32:00, gains = [1, 1979-05-27] }\nsearch = 2.5\n";
        let s: RawStudy = Ctx { file: "f.toml" }.read("", table(text), RawStudy::KEYS, "table").unwrap();
        let want = table(text);
        assert_eq!(s.study.as_ref().map(Value::type_str), Some("datetime"));
        assert_eq!(s.study.as_ref(), want.get("study"));
        assert_eq!(s.tune.as_ref(), want.get("tune"));
        assert_eq!(s.search, Some(Value::Float(2.5)));
        let g: RawGainSet =
            Ctx { file: "f.toml" }.decode("gains[0]", table("name = 1979-05-27\nforce_kp = 1979-05-27")).unwrap();
        assert_eq!(g.name.as_ref().map(Value::type_str), Some("datetime"));
        assert_eq!(g.fields.get("force_kp").map(Value::type_str), Some("datetime"));
    }

    #[test]
    fn an_unknown_key_or_a_value_that_is_no_table_is_refused_by_name() {
        let cx = Ctx { file: "f.toml" };
        let e = cx.read::<RawSearch>("search", table("budgte = 3"), RawSearch::KEYS, "key").unwrap_err();
        assert_eq!(e.key, "search.budgte");
        assert_eq!(e.reason, "unknown key (did you mean `budget`?); the known ones are noise_seeds, budget");
        let e = cx.read::<RawSearch>("search", Value::Integer(3), RawSearch::KEYS, "key").unwrap_err();
        assert_eq!((e.key.as_str(), e.reason.as_str()), ("search", "expected a table, found integer"));
        let e = RawStudy::parse(&cx, "[study]\nname = \"a\"\n[scenaro]\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml: scenaro: unknown table (did you mean `scenario`?); the known ones are study, scenario, vary, \
             gains, tolerance, requirement, sensitivity, search, tune, estimate"
        );
    }

    #[test]
    fn a_name_cut_short_is_suggested_whole() {
        // `ss_error_max` is two edits from `ss_error_mean` but the start of
        // `ss_error_max_abs`, which is what was meant.
        let metrics = ["ss_error_mean", "ss_error_rms", "ss_error_max_abs", "peak_force"];
        assert_eq!(suggest("ss_error_max", metrics), Some("ss_error_max_abs"));
        assert_eq!(suggest("ss_error_maen", metrics), Some("ss_error_mean"));
        assert_eq!(suggest("peak", metrics), Some("peak_force"));
        assert_eq!(suggest("zzz", metrics), None);
    }

    #[test]
    fn a_date_is_refused_as_a_date_not_read_as_its_text() {
        let e = super::super::Study::parse("[study]\nname = 1979-05-27\n", "f.toml").unwrap_err();
        assert_eq!(e.to_string(), "f.toml: study.name: expected a string, found datetime");
        let text = "[study]\nname = \"a\"\nruns = 1\n[[gains]]\nname = 07:32:00\n";
        let e = super::super::Study::parse(text, "f.toml").unwrap_err();
        assert_eq!(e.to_string(), "f.toml: gains[0].name: expected a string, found datetime");
    }
}
