//! Config resolution: the `--config` TOML file, then each `--set KEY=VALUE` in order, then `--seed N`,
//! validated after every step by deserialising into the command's typed config struct.
//!
//! The struct should carry `#[serde(default, deny_unknown_fields)]` (and so should each nested table's
//! struct): missing keys take the defaults, unknown keys are errors. Because the merged table is checked
//! after the file and after each override, an error is pinned on the step that caused it.

use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use toml::de::{DeTable, DeValue};
use toml::{Spanned, Table, Value};

use crate::error::{Error, Origin, Result};
use crate::run::CommonArgs;

/// The longest value excerpt quoted in an error message, in characters.
const MAX_QUOTED_VALUE: usize = 60;

/// One parsed `--set KEY=VALUE` argument.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    /// The whole argument, for error messages.
    pub arg: String,
    /// The key split at dots: `sac.lr` → `["sac", "lr"]`.
    pub key: Vec<String>,
    /// The value text after the first `=`, as written.
    pub raw: String,
    /// The value parsed as a TOML value (`3e-4`, `true`, `[1, 2]`, `"x"`), or the raw text as a string.
    pub value: Value,
}

impl Override {
    /// Parses `KEY=VALUE`. The key is dotted (`sac.lr`); each part uses only `A-Z a-z 0-9 _ -`.
    /// The value is a TOML value when it parses as one, otherwise the raw text as a string.
    pub fn parse(arg: &str) -> Result<Self> {
        let bad = |reason: String| Error::BadOverride {
            arg: arg.to_owned(),
            reason,
        };
        let (key, raw) = arg
            .split_once('=')
            .ok_or_else(|| bad("missing `=`".to_owned()))?;
        let key = key.trim();
        if key.is_empty() {
            return Err(bad("empty key".to_owned()));
        }
        let key: Vec<String> = key.split('.').map(str::to_owned).collect();
        if let Some(part) = key.iter().find(|part| !is_bare_key(part)) {
            return Err(bad(format!(
                "key part `{part}` must be non-empty and use only A-Z a-z 0-9 _ -"
            )));
        }
        Ok(Self {
            arg: arg.to_owned(),
            key,
            raw: raw.to_owned(),
            value: parse_value(raw),
        })
    }

    /// The key joined back with dots.
    pub fn dotted_key(&self) -> String {
        self.key.join(".")
    }
}

/// Parses a `--set` value: a TOML value (integer, float, bool, string, array, inline table, datetime) when
/// the text is one, else the text itself as a string, so `--set task=door-open` needs no quotes.
pub fn parse_value(raw: &str) -> Value {
    raw.parse::<Value>()
        .unwrap_or_else(|_| Value::String(raw.to_owned()))
}

/// A TOML bare key part (what a `--set` key may contain between dots).
fn is_bare_key(part: &str) -> bool {
    !part.is_empty()
        && part
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

/// The largest integer a config value may hold (10¹²), seeds excepted: no count, size or step
/// number of a run comes near it, and a larger one is a typo that would allocate or loop without
/// end.
pub const MAX_INTEGER: i64 = 1_000_000_000_000;

/// Checks every number in `value` (at dotted key `key`): floats must be finite, integers in
/// `[−MAX_INTEGER, MAX_INTEGER]` (any key named `seed` excepted).
fn check_numbers(key: &str, value: &Value, origin: &Origin) -> Result<()> {
    let bad = |reason: &str, shown: String| Error::BadValue {
        key: key.to_owned(),
        value: shown,
        origin: origin.clone(),
        reason: reason.to_owned(),
    };
    match value {
        Value::Float(x) if !x.is_finite() => Err(bad("must be a finite number", x.to_string())),
        Value::Integer(n)
            if n.unsigned_abs() > MAX_INTEGER as u64
                && key.rsplit('.').next().is_none_or(|k| !k.ends_with("seed")) =>
        {
            Err(bad(
                &format!("beyond any size a run can take (at most {MAX_INTEGER})"),
                n.to_string(),
            ))
        }
        Value::Table(t) => t.iter().try_for_each(|(k, v)| {
            let sub = if key.is_empty() {
                k.clone()
            } else {
                format!("{key}.{k}")
            };
            check_numbers(&sub, v, origin)
        }),
        Value::Array(items) => items.iter().try_for_each(|v| check_numbers(key, v, origin)),
        _ => Ok(()),
    }
}

/// Resolves a command's config from its [`CommonArgs`]: see [`resolve`].
pub fn resolve_config<C: DeserializeOwned + Default>(args: &CommonArgs) -> Result<C> {
    resolve_with_flags(args.config.as_deref(), &args.set, &args.flags, args.seed)
}

/// Resolves a config: defaults, overlaid by the TOML `file`, then each `sets` entry in order, then `seed`.
///
/// `seed` is applied exactly like a final `--set seed=N`: it overrides the file and any `--set seed=...`,
/// and it is an [`Error::UnknownKey`] for a config with no top-level `seed` key.
///
/// A `--set` value that parses as a TOML value of the wrong type is retried as a plain string before it is
/// an error, so `--set name=2024` works for a string field. Errors name the file and line, or the argument,
/// the dotted key, the value and serde's "expected ..." text.
///
/// `C` should be `#[serde(default, deny_unknown_fields)]` (hence the `Default` bound), as should each
/// struct it nests, so that omitted keys keep their defaults and unknown keys are errors.
pub fn resolve<C: DeserializeOwned + Default>(
    file: Option<&Path>,
    sets: &[String],
    seed: Option<u64>,
) -> Result<C> {
    resolve_with_flags(file, sets, &[], seed)
}

/// [`resolve`] with a command's shorthand flags (`--steps N` for `steps=N`, see
/// [`CommonArgs::add_flag`]) applied after the `--set`s and before `seed`; errors name the flag.
pub fn resolve_with_flags<C: DeserializeOwned + Default>(
    file: Option<&Path>,
    sets: &[String],
    flags: &[crate::run::Flag],
    seed: Option<u64>,
) -> Result<C> {
    let (mut table, mut config) = match file {
        Some(path) => load_file(path)?,
        None => {
            let table = Table::new();
            let config = check(&table).map_err(|e| classify(&e, "", "", Origin::Defaults))?;
            (table, config)
        }
    };
    for arg in sets {
        let ov = Override::parse(arg)?;
        config = apply(&mut table, &ov, Origin::Set(arg.clone()), true)?;
    }
    for flag in flags {
        let ov = Override::parse(&flag.set)?;
        config = apply(&mut table, &ov, Origin::Flag(flag.shown.clone()), true)?;
    }
    if let Some(n) = seed {
        let value = i64::try_from(n).map_err(|_| Error::WrongType {
            key: "seed".to_owned(),
            value: n.to_string(),
            origin: Origin::Seed(n),
            message: "TOML integers are signed 64-bit, expected at most 9223372036854775807"
                .to_owned(),
        })?;
        let ov = Override {
            arg: format!("seed={n}"),
            key: vec!["seed".to_owned()],
            raw: n.to_string(),
            value: Value::Integer(value),
        };
        config = apply(&mut table, &ov, Origin::Seed(n), false)?;
    }
    Ok(config)
}

/// Reads and checks the config file; returns its table and the config it gives.
fn load_file<C: DeserializeOwned>(path: &Path) -> Result<(Table, C)> {
    let text = autodiff::read_text_file(path).map_err(|source| Error::Io {
        action: "read config file",
        path: path.to_owned(),
        source,
    })?;
    let table: Table = text.parse().map_err(|e: toml::de::Error| Error::Parse {
        at: file_origin(path, &text, e.span()),
        message: e.message().trim().to_owned(),
    })?;
    check_numbers(
        "",
        &Value::Table(table.clone()),
        &file_origin(path, &text, None),
    )?;
    // From the text (not the table) so the error carries a span, hence a line.
    let config = toml::from_str::<C>(&text).map_err(|e| {
        let (key, value) = e
            .span()
            .and_then(|span| locate_key(&text, span.start))
            .unwrap_or_default();
        classify(&e, &key, &value, file_origin(path, &text, e.span()))
    })?;
    Ok((table, config))
}

/// Sets one override in `table` and checks the result; on a type error a non-string value is retried as
/// its raw text.
fn apply<C: DeserializeOwned>(
    table: &mut Table,
    ov: &Override,
    origin: Origin,
    string_fallback: bool,
) -> Result<C> {
    check_numbers(&ov.dotted_key(), &ov.value, &origin)?;
    let slot = slot_mut(table, ov)?;
    *slot = ov.value.clone();
    let err = match check(table) {
        Ok(config) => return Ok(config),
        Err(err) => err,
    };
    if string_fallback && !ov.value.is_str() {
        *slot_mut(table, ov)? = Value::String(ov.raw.clone());
        if let Ok(config) = check(table) {
            return Ok(config);
        }
    }
    Err(classify(&err, &ov.dotted_key(), &ov.raw, origin))
}

/// The value slot for `ov.key`, creating missing intermediate tables.
fn slot_mut<'t>(table: &'t mut Table, ov: &Override) -> Result<&'t mut Value> {
    let (last, parents) = ov
        .key
        .split_last()
        .expect("Override::parse rejects an empty key");
    let mut table = table;
    for (depth, part) in parents.iter().enumerate() {
        let entry = table
            .entry(part.clone())
            .or_insert(Value::Table(Table::new()));
        table = match entry {
            Value::Table(inner) => inner,
            other => {
                return Err(Error::BadOverride {
                    arg: ov.arg.clone(),
                    reason: format!(
                        "`{}` is a {}, not a table",
                        ov.key[..=depth].join("."),
                        other.type_str()
                    ),
                });
            }
        };
    }
    Ok(table.entry(last.clone()).or_insert(Value::Boolean(false)))
}

/// Deserialises the merged table into the typed config.
fn check<C: DeserializeOwned>(table: &Table) -> Result<C, toml::de::Error> {
    table.clone().try_into()
}

/// Turns a serde error into [`Error::UnknownKey`] or [`Error::WrongType`].
fn classify(err: &toml::de::Error, key: &str, value: &str, origin: Origin) -> Error {
    let message = err.message().trim().to_owned();
    let (key, value) = (key.to_owned(), value.to_owned());
    // serde's wording for `deny_unknown_fields`: "unknown field `x`, expected one of ...".
    if message.starts_with("unknown field") {
        Error::UnknownKey {
            key,
            value,
            origin,
            message,
        }
    } else {
        Error::WrongType {
            key,
            value,
            origin,
            message,
        }
    }
}

/// The file origin for a byte span of `text`: 1-based line and column of its start.
fn file_origin(path: &Path, text: &str, span: Option<Range<usize>>) -> Origin {
    let (line, column) = match span {
        Some(span) => {
            let (line, column) = line_column(text, span.start);
            (u32::try_from(line).ok(), u32::try_from(column).ok())
        }
        None => (None, None),
    };
    Origin::File {
        path: PathBuf::from(path),
        line,
        column,
    }
}

/// 1-based line and column (in characters) of byte offset `pos` in `text`.
fn line_column(text: &str, pos: usize) -> (usize, usize) {
    let pos = pos.min(text.len());
    let before = text.get(..pos).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// A value excerpt for an error message, trimmed and cut to [`MAX_QUOTED_VALUE`] characters.
fn quote(value: &str) -> String {
    let value = value.trim();
    if value.chars().count() > MAX_QUOTED_VALUE {
        let cut: String = value.chars().take(MAX_QUOTED_VALUE).collect();
        format!("{cut}...")
    } else {
        value.to_owned()
    }
}

/// The dotted key whose key or value text covers byte `pos` of the TOML `text`, and its value as written
/// (`<table>` for a table).
fn locate_key(text: &str, pos: usize) -> Option<(String, String)> {
    let doc = DeTable::parse(text).ok()?;
    let mut path = Vec::new();
    let value = find_in_table(text, doc.get_ref(), pos, &mut path)?;
    let mut key = String::new();
    for part in path {
        if !key.is_empty() && !part.starts_with('[') {
            key.push('.');
        }
        key.push_str(&part);
    }
    Some((key, value))
}

fn find_in_table(
    text: &str,
    table: &DeTable<'_>,
    pos: usize,
    path: &mut Vec<String>,
) -> Option<String> {
    for (key, value) in table.iter() {
        path.push(key.get_ref().to_string());
        if key.span().contains(&pos) {
            return Some(excerpt(text, value));
        }
        if let Some(found) = find_in_value(text, value, pos, path) {
            return Some(found);
        }
        path.pop();
    }
    None
}

fn find_in_value(
    text: &str,
    value: &Spanned<DeValue<'_>>,
    pos: usize,
    path: &mut Vec<String>,
) -> Option<String> {
    match value.get_ref() {
        DeValue::Table(table) => {
            if let Some(found) = find_in_table(text, table, pos, path) {
                return Some(found);
            }
        }
        DeValue::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                path.push(format!("[{i}]"));
                if let Some(found) = find_in_value(text, item, pos, path) {
                    return Some(found);
                }
                path.pop();
            }
        }
        _ => {}
    }
    value.span().contains(&pos).then(|| excerpt(text, value))
}

/// A value as written in `text`, for an error message; a table (whose span is only its header) is `<table>`.
fn excerpt(text: &str, value: &Spanned<DeValue<'_>>) -> String {
    match value.get_ref() {
        DeValue::Table(_) => "<table>".to_owned(),
        _ => quote(text.get(value.span()).unwrap_or_default()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::{Deserialize, Serialize};

    #[test]
    fn one_key_of_a_nested_attack_table_can_be_set_alone() {
        let sets = [
            "battle.inner.kl=as_coded".to_owned(),
            "sa_rl.budget.mapping=rescale".to_owned(),
        ];
        let c: crate::attack::AttackConfig = resolve(None, &sets, None).unwrap();
        assert_eq!(c.battle.inner.kl, adversary::KlForm::AsCoded);
        assert_eq!(
            c.battle.inner.perturbation,
            adversary::PerturbationForm::Budgeted
        );
        assert_eq!(c.sa_rl.budget.mapping, adversary::Mapping::Rescale);
        assert_eq!(c.sa_rl.budget.eps, 0.1);
    }

    /// Nested table of [`TestConfig`], like a `SacConfig`.
    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct TestSac {
        lr: f64,
        batch_size: u64,
        hidden: Vec<u64>,
        learnable_temp: bool,
    }

    impl Default for TestSac {
        fn default() -> Self {
            Self {
                lr: 1e-4,
                batch_size: 1024,
                hidden: vec![256, 256, 256],
                learnable_temp: true,
            }
        }
    }

    /// Unit-variant enum, like `Norm::{L1, Linf}`.
    #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
    #[serde(rename_all = "lowercase")]
    enum TestNorm {
        L1,
        Linf,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct TestConfig {
        seed: u64,
        task: String,
        eps: f32,
        norm: TestNorm,
        note: Option<String>,
        sac: TestSac,
    }

    impl Default for TestConfig {
        fn default() -> Self {
            Self {
                seed: 0,
                task: "door-lock".to_owned(),
                eps: 0.1,
                norm: TestNorm::L1,
                note: None,
                sac: TestSac::default(),
            }
        }
    }

    /// A config without a `seed` key.
    #[derive(Debug, Default, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct NoSeed {
        steps: u64,
    }

    fn sets(args: &[&str]) -> Vec<String> {
        args.iter().map(|s| s.to_string()).collect()
    }

    fn with_sets(args: &[&str]) -> Result<TestConfig> {
        resolve(None, &sets(args), None)
    }

    fn write_file(text: &str) -> (tempfile::TempDir, PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cfg.toml");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn no_file_no_overrides_gives_defaults() {
        assert_eq!(with_sets(&[]).unwrap(), TestConfig::default());
    }

    #[test]
    fn parse_value_kinds() {
        assert_eq!(parse_value("3"), Value::Integer(3));
        assert_eq!(parse_value("-7"), Value::Integer(-7));
        assert_eq!(parse_value("3e-4"), Value::Float(3e-4));
        assert_eq!(parse_value("0.5"), Value::Float(0.5));
        assert_eq!(parse_value("true"), Value::Boolean(true));
        assert_eq!(parse_value("false"), Value::Boolean(false));
        assert_eq!(parse_value("\"quoted\""), Value::String("quoted".into()));
        assert_eq!(parse_value("door-open"), Value::String("door-open".into()));
        assert_eq!(parse_value(""), Value::String(String::new()));
        assert_eq!(
            parse_value("[64, 64]"),
            Value::Array(vec![Value::Integer(64), Value::Integer(64)])
        );
    }

    #[test]
    fn override_parsing_splits_dotted_key_at_first_equals() {
        let ov = Override::parse("sac.lr=a=b").unwrap();
        assert_eq!(ov.key, vec!["sac", "lr"]);
        assert_eq!(ov.raw, "a=b");
        assert_eq!(ov.value, Value::String("a=b".into()));
        assert_eq!(ov.dotted_key(), "sac.lr");
    }

    #[test]
    fn overrides_of_each_type_apply() {
        let c = with_sets(&[
            "seed=42",
            "eps=0.05",
            "task=drawer-open",
            "norm=linf",
            "note=\"hello world\"",
            "sac.lr=3e-4",
            "sac.batch_size=512",
            "sac.hidden=[64, 32]",
            "sac.learnable_temp=false",
        ])
        .unwrap();
        assert_eq!(c.seed, 42);
        assert_eq!(c.eps, 0.05);
        assert_eq!(c.task, "drawer-open");
        assert_eq!(c.norm, TestNorm::Linf);
        assert_eq!(c.note.as_deref(), Some("hello world"));
        assert_eq!(c.sac.lr, 3e-4);
        assert_eq!(c.sac.batch_size, 512);
        assert_eq!(c.sac.hidden, vec![64, 32]);
        assert!(!c.sac.learnable_temp);
    }

    #[test]
    fn integer_is_accepted_for_a_float_key() {
        assert_eq!(with_sets(&["sac.lr=1"]).unwrap().sac.lr, 1.0);
    }

    #[test]
    fn toml_looking_value_falls_back_to_string_for_a_string_key() {
        let c = with_sets(&["task=2024", "note=true"]).unwrap();
        assert_eq!(c.task, "2024");
        assert_eq!(c.note.as_deref(), Some("true"));
    }

    #[test]
    fn later_override_wins() {
        assert_eq!(with_sets(&["seed=1", "seed=2"]).unwrap().seed, 2);
    }

    #[test]
    fn inline_table_override_replaces_the_table_and_keeps_defaults() {
        let c = with_sets(&["sac={ lr = 0.01 }"]).unwrap();
        assert_eq!(c.sac.lr, 0.01);
        assert_eq!(c.sac.batch_size, TestSac::default().batch_size);
    }

    #[test]
    fn unknown_key_error_names_the_key_and_the_allowed_keys() {
        let err = with_sets(&["sac.lrr=3e-4"]).unwrap_err();
        let Error::UnknownKey {
            ref key,
            ref value,
            ref origin,
            ..
        } = err
        else {
            panic!("expected UnknownKey, got {err:?}");
        };
        assert_eq!(key, "sac.lrr");
        assert_eq!(value, "3e-4");
        assert_eq!(origin, &Origin::Set("sac.lrr=3e-4".into()));
        let msg = err.to_string();
        assert!(msg.contains("`sac.lrr`"), "{msg}");
        assert!(msg.contains("`lr`"), "should list the allowed keys: {msg}");
    }

    #[test]
    fn unknown_top_level_table_is_an_unknown_key() {
        let err = with_sets(&["ppo.clip_coef=0.2"]).unwrap_err();
        assert!(matches!(err, Error::UnknownKey { ref key, .. } if key == "ppo.clip_coef"));
    }

    #[test]
    fn wrong_type_error_names_key_value_and_expected_type() {
        let err = with_sets(&["sac.lr=fast"]).unwrap_err();
        assert!(
            matches!(err, Error::WrongType { ref key, ref value, .. } if key == "sac.lr" && value == "fast"),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(msg.contains("`sac.lr`") && msg.contains("`fast`"), "{msg}");
        assert!(msg.contains("expected f64"), "{msg}");

        let msg = with_sets(&["sac.batch_size=1.5"]).unwrap_err().to_string();
        assert!(
            msg.contains("`sac.batch_size`") && msg.contains("expected u64"),
            "{msg}"
        );

        let msg = with_sets(&["sac.hidden=[1, \"x\"]"])
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("`sac.hidden`") && msg.contains("expected u64"),
            "{msg}"
        );
    }

    #[test]
    fn bad_enum_variant_lists_the_variants() {
        let msg = with_sets(&["norm=l3"]).unwrap_err().to_string();
        assert!(msg.contains("`norm`") && msg.contains("`linf`"), "{msg}");
    }

    #[test]
    fn malformed_override_is_a_bad_override_naming_the_argument() {
        for arg in ["sac.lr", "=3", "sac..lr=3", "sac.l r=3", ".lr=1"] {
            let err = with_sets(&[arg]).unwrap_err();
            assert!(
                matches!(err, Error::BadOverride { arg: ref a, .. } if a == arg),
                "{arg}: {err:?}"
            );
            assert!(err.to_string().contains(arg), "{err}");
        }
    }

    #[test]
    fn override_through_a_non_table_names_the_key() {
        // `eps` is only a default here, so the check against the struct catches it.
        let msg = with_sets(&["eps.x=1"]).unwrap_err().to_string();
        assert!(
            msg.contains("`eps.x`") && msg.contains("expected f32"),
            "{msg}"
        );
        // `eps` is already a value in the table: the override itself cannot be applied.
        let err = with_sets(&["eps=0.2", "eps.x=1"]).unwrap_err();
        assert!(matches!(err, Error::BadOverride { .. }), "{err:?}");
        assert!(
            err.to_string().contains("`eps` is a float, not a table"),
            "{err}"
        );
    }

    #[test]
    fn file_then_sets_then_seed() {
        let (_dir, path) = write_file("seed = 5\ntask = \"faucet-open\"\n[sac]\nlr = 0.001\n");
        let c: TestConfig = resolve(Some(&path), &sets(&["sac.lr=0.002"]), None).unwrap();
        assert_eq!(
            (c.seed, c.task.as_str(), c.sac.lr),
            (5, "faucet-open", 0.002)
        );
        assert_eq!(c.sac.batch_size, 1024, "unset keys keep their defaults");

        let c: TestConfig = resolve(Some(&path), &sets(&["seed=6"]), Some(7)).unwrap();
        assert_eq!(c.seed, 7, "--seed overrides the file and --set seed");
    }

    #[test]
    fn seed_without_a_seed_key_is_an_unknown_key_naming_seed() {
        let err = resolve::<NoSeed>(None, &[], Some(3)).unwrap_err();
        assert!(
            matches!(err, Error::UnknownKey { ref key, origin: Origin::Seed(3), .. } if key == "seed"),
            "{err:?}"
        );
        assert!(err.to_string().contains("--seed 3"), "{err}");
    }

    #[test]
    fn seed_beyond_i64_is_an_error_not_a_panic() {
        let err = resolve::<TestConfig>(None, &[], Some(u64::MAX)).unwrap_err();
        assert!(matches!(err, Error::WrongType { ref key, .. } if key == "seed"));
    }

    #[test]
    fn malformed_toml_file_error_names_file_and_line() {
        let (_dir, path) = write_file("seed = 1\n\n[sac\nlr = 3\n");
        let err = resolve::<TestConfig>(Some(&path), &[], None).unwrap_err();
        let Error::Parse {
            at: Origin::File { line, .. },
            ..
        } = &err
        else {
            panic!("expected Parse, got {err:?}");
        };
        assert_eq!(*line, Some(3));
        let msg = err.to_string();
        assert!(msg.contains("cfg.toml") && msg.contains("line 3"), "{msg}");
    }

    #[test]
    fn unknown_key_in_file_names_file_line_and_dotted_key() {
        let (_dir, path) = write_file("seed = 1\n[sac]\nlr = 0.1\nlrr = 0.2\n");
        let err = resolve::<TestConfig>(Some(&path), &[], None).unwrap_err();
        let Error::UnknownKey {
            key, value, origin, ..
        } = &err
        else {
            panic!("expected UnknownKey, got {err:?}");
        };
        assert_eq!(key, "sac.lrr");
        assert_eq!(value, "0.2");
        assert!(
            matches!(origin, Origin::File { line: Some(4), .. }),
            "{origin:?}"
        );
        assert!(err.to_string().contains("cfg.toml"), "{err}");
    }

    #[test]
    fn unknown_table_in_file_names_it() {
        let (_dir, path) = write_file("seed = 1\n\n[ppo]\nclip_coef = 0.2\n");
        let err = resolve::<TestConfig>(Some(&path), &[], None).unwrap_err();
        assert!(
            matches!(&err, Error::UnknownKey { key, value, origin: Origin::File { line: Some(3), .. }, .. }
                if key == "ppo" && value == "<table>"),
            "{err:?}"
        );
    }

    #[test]
    fn wrong_type_in_file_names_key_line_and_expected() {
        let (_dir, path) = write_file("[sac]\nbatch_size = \"big\"\n");
        let err = resolve::<TestConfig>(Some(&path), &[], None).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(&err, Error::WrongType { key, origin: Origin::File { line: Some(2), .. }, .. } if key == "sac.batch_size"),
            "{err:?}"
        );
        assert!(
            msg.contains("\"big\"") && msg.contains("expected u64"),
            "{msg}"
        );
    }

    #[test]
    fn missing_file_is_an_io_error_naming_the_file() {
        let path = Path::new("/nonexistent/battle/cfg.toml");
        let err = resolve::<TestConfig>(Some(path), &[], None).unwrap_err();
        assert!(matches!(err, Error::Io { .. }), "{err:?}");
        assert!(
            err.to_string().contains("/nonexistent/battle/cfg.toml"),
            "{err}"
        );
    }

    #[test]
    fn line_column_counts_from_one() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(line_column(text, 0), (1, 1));
        assert_eq!(line_column(text, 6), (2, 1));
        assert_eq!(line_column(text, text.find('=').unwrap()), (1, 3));
        assert_eq!(line_column(text, text.rfind('=').unwrap()), (2, 4));
    }
}
