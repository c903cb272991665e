//! Run dirs: the common `--config/--set/--seed/--out/--force` arguments, atomic writes of `config.toml`
//! and `summary.json`, and the one-line summary each command prints last.
//!
//! A run dir holds a *finished* run once it has a `summary.json`; commands write it last.

use std::fmt::Display;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::config::resolve_config;
use crate::error::{Error, Result};

/// Name of the resolved config in a run dir.
pub const CONFIG_FILE: &str = "config.toml";
/// Name of the summary in a run dir; its presence marks the run finished.
pub const SUMMARY_FILE: &str = "summary.json";

/// The command line as a record of how a run was made, without this machine's paths: the
/// program as `battle`, and the home directory of an argument as `~`.
pub fn command_line(args: impl IntoIterator<Item = String>) -> String {
    let home = std::env::var("HOME").ok().filter(|h| h.len() > 1);
    let mut words = vec!["battle".to_owned()];
    for arg in args.into_iter().skip(1) {
        words.push(match &home {
            Some(h) => arg.replace(&format!("{h}/"), "~/"),
            None => arg,
        });
    }
    words.join(" ")
}

/// Arguments shared by every run-producing subcommand; `#[command(flatten)]` it into the subcommand.
#[derive(Debug, Clone, PartialEq, Eq, clap::Args)]
pub struct CommonArgs {
    /// TOML config file; keys it omits keep the command's defaults.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// Override one config key, after the file; repeatable, applied in order.
    /// Dotted keys reach nested tables (`--set sac.lr=3e-4`); VALUE is TOML, else a string.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = check_override)]
    pub set: Vec<String>,
    /// Random seed; same as a final `--set seed=N` (an error if the config has no `seed` key).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Run dir: receives config.toml, summary.json and the command's outputs.
    #[arg(long, value_name = "RUN_DIR")]
    pub out: PathBuf,
    /// Reuse a run dir that holds a finished run (its summary.json is deleted first).
    #[arg(long)]
    pub force: bool,
    /// The command's shorthand flags (`--steps N` …), applied after the `--set`s
    /// ([`CommonArgs::add_flag`]).
    #[arg(skip)]
    pub flags: Vec<Flag>,
}

/// A shorthand flag of a command, standing for one `--set KEY=VALUE`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Flag {
    /// The flag as the user typed it (`--budget 0.1`), for messages.
    pub shown: String,
    /// The `KEY=VALUE` it stands for.
    pub set: String,
}

impl CommonArgs {
    /// Arguments with only `--out` given, as a base for tests and programmatic runs.
    pub fn new(out: impl Into<PathBuf>) -> Self {
        Self {
            config: None,
            set: Vec::new(),
            seed: None,
            out: out.into(),
            force: false,
            flags: Vec::new(),
        }
    }

    /// Adds the shorthand flag `--NAME VALUE` (typed as `shown`) for the config key `key` with the
    /// TOML value `toml`. A `--set` of the same key is an [`Error::FlagConflict`]: the flag does
    /// not silently win.
    pub fn add_flag(&mut self, shown: String, key: &str, toml: String) -> Result<()> {
        if let Some(set) = self
            .set
            .iter()
            .find(|s| crate::config::Override::parse(s).is_ok_and(|ov| ov.dotted_key() == key))
        {
            return Err(Error::FlagConflict {
                flag: shown,
                set: set.clone(),
                key: key.to_owned(),
            });
        }
        self.flags.push(Flag {
            shown,
            set: format!("{key}={toml}"),
        });
        Ok(())
    }
}

/// clap value parser for `--set`: rejects a malformed `KEY=VALUE` at parse time, naming `--set`.
fn check_override(arg: &str) -> Result<String, String> {
    crate::config::Override::parse(arg)
        .map(|_| arg.to_owned())
        .map_err(|e| e.to_string())
}

/// The start of every run-producing command: resolve the config (nothing is touched if that fails), open
/// the run dir (refusing a finished run unless `--force`), and write the resolved `config.toml`.
pub fn start<C: Serialize + DeserializeOwned + Default>(args: &CommonArgs) -> Result<(C, RunDir)> {
    let config: C = resolve_config(args)?;
    let run = RunDir::create(&args.out, args.force)?;
    run.write_config(&config)?;
    Ok((config, run))
}

/// The config of the interrupted `battle COMMAND` run in `dir` (its `config.toml`), for
/// `--resume`: an error if `dir` is no run dir of that command; `None` if the run is finished
/// (it has a `summary.json`: nothing to resume). The caller checks the config, then opens the
/// run dir.
pub fn read_interrupted_run<C: DeserializeOwned>(
    dir: &Path,
    command: &str,
) -> anyhow::Result<Option<C>> {
    use anyhow::Context as _;
    if !dir.is_dir() {
        anyhow::bail!("--resume {}: no such run dir", dir.display());
    }
    let path = dir.join(CONFIG_FILE);
    if !path.is_file() {
        anyhow::bail!(
            "--resume {}: no `{CONFIG_FILE}` there: not a `battle {command}` run dir",
            dir.display()
        );
    }
    let text = autodiff::read_text_file(&path)
        .with_context(|| format!("reading the {command} run's config `{}`", path.display()))?;
    let config = toml::from_str(&text)
        .with_context(|| format!("parsing the {command} run's config `{}`", path.display()))?;
    Ok((!RunDir::is_finished(dir)).then_some(config))
}

/// The lock file of a run dir: an advisory exclusive lock held for the command's lifetime, with
/// the holder's pid inside.
pub const LOCK_FILE: &str = ".battle.lock";

/// A run directory, locked for as long as this value (or a clone of it) lives: a second command
/// into the same dir fails at once with [`Error::RunDirLocked`] naming the holder's pid. Every
/// file goes in through [`RunDir::write_atomic`], so a file is either complete or absent, never
/// half-written, even if the command fails or is killed mid-write.
#[derive(Debug, Clone)]
pub struct RunDir {
    path: PathBuf,
    _lock: std::sync::Arc<File>,
}

impl PartialEq for RunDir {
    fn eq(&self, other: &Self) -> bool {
        self.path == other.path
    }
}

impl Eq for RunDir {}

impl RunDir {
    /// Creates (or reuses) the run dir at `path`, with parents.
    ///
    /// A dir holding a finished run (a `summary.json`) is an [`Error::RunFinished`] unless `force`; with
    /// `force` its `summary.json` is deleted first, so an interrupted rerun never looks finished. Other
    /// files are left in place and replaced as the new run writes them. A dir without `summary.json`
    /// (an interrupted run) is reused as is.
    pub fn create(path: impl Into<PathBuf>, force: bool) -> Result<Self> {
        let path = path.into();
        if path.exists() && !path.is_dir() {
            return Err(Error::NotADirectory { path });
        }
        if !force && path.join(SUMMARY_FILE).exists() {
            return Err(Error::RunFinished { path });
        }
        std::fs::create_dir_all(&path).map_err(|source| Error::Io {
            action: "create run dir",
            path: path.clone(),
            source,
        })?;
        let lock = lock_dir(&path)?;
        let summary = path.join(SUMMARY_FILE);
        if summary.exists() {
            if !force {
                return Err(Error::RunFinished { path });
            }
            std::fs::remove_file(&summary).map_err(|source| Error::Io {
                action: "remove the old summary",
                path: summary,
                source,
            })?;
            sync_dir(&path)?;
        }
        Ok(Self {
            path,
            _lock: std::sync::Arc::new(lock),
        })
    }

    /// The run dir's path, as given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether the dir at `path` holds a finished run (has a `summary.json`).
    pub fn is_finished(path: &Path) -> bool {
        path.join(SUMMARY_FILE).exists()
    }

    /// Writes `bytes` to the file `name` in the run dir, atomically: see [`RunDir::write_atomic_with`].
    pub fn write_atomic(&self, name: &str, bytes: &[u8]) -> Result<PathBuf> {
        self.write_atomic_with(name, |w| w.write_all(bytes))
    }

    /// Streams the file `name` into the run dir atomically: `write` fills a temporary file in the same dir,
    /// which is fsynced and renamed over `name`, then the dir is fsynced. If `write` fails (or panics), or
    /// any step fails, the temporary file is removed and an existing `name` is left untouched.
    pub fn write_atomic_with(
        &self,
        name: &str,
        write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
    ) -> Result<PathBuf> {
        write_atomic_in(&self.path, name, write)
    }

    /// Writes the resolved config as `config.toml` (TOML, every key, defaults included).
    pub fn write_config<C: Serialize>(&self, config: &C) -> Result<PathBuf> {
        let body = toml::to_string_pretty(config).map_err(|e| Error::Serialize {
            what: "the resolved config".to_owned(),
            message: e.to_string(),
        })?;
        let text = format!(
            "# Resolved config (defaults, then --config, then --set, then --seed), written by battle {}.\n\
             # Rerun with: --config RUN_DIR/{CONFIG_FILE}\n\n{body}",
            crate::VERSION
        );
        self.write_atomic(CONFIG_FILE, text.as_bytes())
    }

    /// Writes `summary` as pretty JSON to `summary.json`, which marks the run finished: call it last.
    pub fn write_summary<S: Serialize>(&self, summary: &S) -> Result<PathBuf> {
        let mut json = serde_json::to_vec_pretty(summary).map_err(|e| Error::Serialize {
            what: "the summary".to_owned(),
            message: e.to_string(),
        })?;
        json.push(b'\n');
        self.write_atomic(SUMMARY_FILE, &json)
    }
}

/// Streams the file `name` into `dir` atomically (see [`RunDir::write_atomic_with`]): for files
/// in a run dir's subdirectories, written by the command that holds the run dir.
pub fn write_atomic_in(
    dir: &Path,
    name: &str,
    write: impl FnOnce(&mut dyn Write) -> io::Result<()>,
) -> Result<PathBuf> {
    if name.is_empty() || name == "." || name == ".." || name.contains(['/', '\\']) {
        return Err(Error::BadFileName {
            name: name.to_owned(),
        });
    }
    let dest = dir.join(name);
    let io_err = |action: &'static str, path: &Path| {
        let path = path.to_owned();
        move |source| Error::Io {
            action,
            path,
            source,
        }
    };
    // Dropping `tmp` on any early return (or unwind) deletes the temporary file.
    let prefix = format!(".{name}.");
    let mut tmp = temp_builder(&prefix)
        .tempfile_in(dir)
        .map_err(io_err("create a temporary file in", dir))?;
    {
        let mut w = BufWriter::new(tmp.as_file_mut());
        write(&mut w).map_err(io_err("write", &dest))?;
        w.flush().map_err(io_err("write", &dest))?;
    }
    tmp.as_file()
        .sync_all()
        .map_err(io_err("sync", tmp.path()))?;
    tmp.persist(&dest)
        .map_err(|e| io_err("rename a temporary file to", &dest)(e.error))?;
    sync_dir(dir)?;
    Ok(dest)
}

/// Takes the exclusive advisory lock of the run dir `dir` ([`LOCK_FILE`]) and writes this
/// process's pid into it; the lock ends when the file is closed (at exit, however it exits).
fn lock_dir(dir: &Path) -> Result<File> {
    let path = dir.join(LOCK_FILE);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .map_err(|source| Error::Io {
            action: "open the lock file",
            path: path.clone(),
            source,
        })?;
    match file.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut text = String::new();
            let _ = io::Read::read_to_string(&mut file, &mut text);
            return Err(Error::RunDirLocked {
                path: dir.to_owned(),
                holder: text.trim().parse().ok(),
            });
        }
        Err(std::fs::TryLockError::Error(source)) => {
            return Err(Error::Io {
                action: "lock",
                path,
                source,
            });
        }
    }
    let pid = std::process::id().to_string();
    file.set_len(0)
        .and_then(|()| io::Seek::seek(&mut file, io::SeekFrom::Start(0)))
        .and_then(|_| file.write_all(pid.as_bytes()))
        .map_err(|source| Error::Io {
            action: "write the lock file",
            path,
            source,
        })?;
    Ok(file)
}

/// The temporary-file pattern for `name`: `.NAME.XXXXXX.tmp` (hidden, and matched by the repo's `*.tmp`
/// ignore), created with the usual 0644 mode rather than tempfile's 0600.
fn temp_builder(prefix: &str) -> tempfile::Builder<'_, 'static> {
    let mut builder = tempfile::Builder::new();
    builder.prefix(prefix).suffix(".tmp");
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        builder.permissions(std::fs::Permissions::from_mode(0o644));
    }
    builder
}

/// Fsyncs a directory so a rename or removal in it is durable (a no-op off Unix).
fn sync_dir(dir: &Path) -> Result<()> {
    #[cfg(unix)]
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(|source| Error::Io {
            action: "sync",
            path: dir.to_owned(),
            source,
        })?;
    #[cfg(not(unix))]
    let _ = (dir, File::open);
    Ok(())
}

/// The one line every run-producing command prints last on stdout:
/// `battle CMD: k1=v1 k2=v2 -> RUN_DIR`. Values that are empty or contain spaces, `=` or quotes are quoted.
pub fn summary_line(command: &str, fields: &[(&str, &dyn Display)], run_dir: &Path) -> String {
    let mut line = format!("battle {command}:");
    for (key, value) in fields {
        let value = value.to_string();
        let plain = !value.is_empty()
            && !value
                .chars()
                .any(|c| c.is_whitespace() || c == '=' || c == '"');
        if plain {
            line.push_str(&format!(" {key}={value}"));
        } else {
            line.push_str(&format!(" {key}={value:?}"));
        }
    }
    line.push_str(&format!(" -> {}", run_dir.display()));
    line
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        lr: f64,
        hidden: Vec<u32>,
    }

    impl Default for Inner {
        fn default() -> Self {
            Self {
                lr: 3e-4,
                hidden: vec![256, 256],
            }
        }
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Cfg {
        seed: u64,
        task: String,
        eps: f32,
        gamma: f64,
        note: Option<String>,
        sac: Inner,
    }

    impl Default for Cfg {
        fn default() -> Self {
            Self {
                seed: 1,
                task: "door-lock".to_owned(),
                eps: 0.1,
                gamma: 0.99,
                note: None,
                sac: Inner::default(),
            }
        }
    }

    #[derive(Debug, Parser)]
    struct TestCli {
        #[command(flatten)]
        common: CommonArgs,
    }

    /// Entries of `dir` whose name ends in `.tmp`.
    fn temp_files(dir: &Path) -> Vec<String> {
        std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".tmp"))
            .collect()
    }

    #[test]
    fn common_args_parse_from_the_command_line() {
        let cli = TestCli::try_parse_from([
            "t", "--config", "c.toml", "--set", "a=1", "--set", "b.c=x", "--seed", "3", "--out",
            "runs/x", "--force",
        ])
        .unwrap();
        assert_eq!(cli.common.config.as_deref(), Some(Path::new("c.toml")));
        assert_eq!(cli.common.set, vec!["a=1", "b.c=x"]);
        assert_eq!(cli.common.seed, Some(3));
        assert_eq!(cli.common.out, Path::new("runs/x"));
        assert!(cli.common.force);
    }

    #[test]
    fn bad_common_args_are_clap_errors_naming_the_argument() {
        let cases: [(&[&str], &str); 3] = [
            (&["t"], "--out"),
            (&["t", "--out", "d", "--seed", "abc"], "--seed"),
            (&["t", "--out", "d", "--set", "no-equals"], "--set"),
        ];
        for (argv, name) in cases {
            let err = TestCli::try_parse_from(argv).unwrap_err().to_string();
            assert!(err.contains(name), "{argv:?}: {err}");
        }
    }

    #[test]
    fn resolved_config_round_trips_through_config_toml() {
        let dir = tempfile::tempdir().unwrap();
        let mut args = CommonArgs::new(dir.path().join("run"));
        args.set = vec![
            "sac.lr=1e-3".into(),
            "note=hi there".into(),
            "eps=0.3".into(),
        ];
        args.seed = Some(9);
        let (config, run): (Cfg, RunDir) = start(&args).unwrap();
        assert_eq!(config.seed, 9);
        assert_eq!(config.sac.lr, 1e-3);

        let written = run.path().join(CONFIG_FILE);
        let mut again = CommonArgs::new(dir.path().join("run2"));
        again.config = Some(written.clone());
        let back: Cfg = resolve_config(&again).unwrap();
        assert_eq!(back, config);
        let text = std::fs::read_to_string(written).unwrap();
        assert!(
            text.contains("gamma = 0.99"),
            "defaults are written too:\n{text}"
        );
    }

    #[test]
    fn bad_config_leaves_no_run_dir() {
        let dir = tempfile::tempdir().unwrap();
        let mut args = CommonArgs::new(dir.path().join("run"));
        args.set = vec!["sac.lrr=1".into()];
        assert!(matches!(start::<Cfg>(&args), Err(Error::UnknownKey { .. })));
        assert!(!args.out.exists());
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        let path = run.write_atomic("a.txt", b"first").unwrap();
        run.write_atomic("a.txt", b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        assert!(temp_files(run.path()).is_empty());
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(&path).unwrap().permissions().mode();
            assert_eq!(mode & 0o777, 0o644);
        }
    }

    #[test]
    fn failing_writer_leaves_old_file_intact_and_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        run.write_atomic("metrics.csv", b"old complete file\n")
            .unwrap();
        let err = run
            .write_atomic_with("metrics.csv", |w| {
                w.write_all(b"half a ro")?;
                Err(io::Error::other("simulated crash mid-write"))
            })
            .unwrap_err();
        assert!(
            matches!(
                err,
                Error::Io {
                    action: "write",
                    ..
                }
            ),
            "{err:?}"
        );
        assert_eq!(
            std::fs::read(run.path().join("metrics.csv")).unwrap(),
            b"old complete file\n"
        );
        assert!(temp_files(run.path()).is_empty());

        // A failure for a file that did not exist yet leaves nothing behind.
        run.write_atomic_with("new.csv", |_| Err(io::Error::other("boom")))
            .unwrap_err();
        assert!(!run.path().join("new.csv").exists());
        assert!(temp_files(run.path()).is_empty());
    }

    #[test]
    fn panicking_writer_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        let caught = std::panic::catch_unwind(|| {
            run.write_atomic_with("x.bin", |w| {
                w.write_all(b"partial")?;
                panic!("simulated panic mid-write")
            })
        });
        assert!(caught.is_err());
        assert!(!run.path().join("x.bin").exists());
        assert!(temp_files(run.path()).is_empty());
    }

    #[test]
    fn failed_rename_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        // A directory where the file should go makes the final rename fail.
        std::fs::create_dir(run.path().join("blocked.json")).unwrap();
        let err = run.write_atomic("blocked.json", b"{}").unwrap_err();
        assert!(matches!(err, Error::Io { .. }), "{err:?}");
        assert!(temp_files(run.path()).is_empty());
    }

    #[test]
    fn write_into_a_vanished_dir_fails_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path().join("gone"), false).unwrap();
        std::fs::remove_dir_all(run.path()).unwrap();
        let err = run
            .write_summary(&serde_json::json!({"ok": true}))
            .unwrap_err();
        assert!(err.to_string().contains("gone"), "{err}");
        assert!(!run.path().exists());
    }

    #[test]
    fn a_locked_run_dir_is_refused_naming_its_holder_and_freed_on_drop() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run");
        let first = RunDir::create(&path, false).unwrap();
        first.write_atomic("a.txt", b"first's").unwrap();
        let clone = first.clone();
        drop(first);
        // A clone keeps the lock: the second command is refused at once, before touching the dir.
        let err = RunDir::create(&path, true).unwrap_err();
        match &err {
            Error::RunDirLocked { holder, .. } => {
                assert_eq!(*holder, Some(std::process::id()), "{err}")
            }
            other => panic!("{other:?}"),
        }
        assert!(err.to_string().contains(&std::process::id().to_string()));
        assert_eq!(std::fs::read(path.join("a.txt")).unwrap(), b"first's");
        drop(clone);
        let again = RunDir::create(&path, false).unwrap();
        assert_eq!(again.path(), path);
    }

    #[test]
    fn bad_file_names_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        for name in ["", ".", "..", "a/b", "../x"] {
            assert!(
                matches!(run.write_atomic(name, b"x"), Err(Error::BadFileName { .. })),
                "{name}"
            );
        }
    }

    #[test]
    fn finished_run_dir_is_refused_unless_forced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run");
        // Each command's `RunDir` is dropped (its lock released) before the next one's.
        let run = RunDir::create(&path, false).unwrap();
        run.write_config(&Cfg::default()).unwrap();
        drop(run);
        assert!(!RunDir::is_finished(&path));
        // An unfinished run dir (no summary yet) is reused.
        let run = RunDir::create(&path, false).unwrap();
        run.write_summary(&serde_json::json!({"return": 1.5}))
            .unwrap();
        drop(run);
        assert!(RunDir::is_finished(&path));

        let err = RunDir::create(&path, false).unwrap_err();
        assert!(matches!(err, Error::RunFinished { .. }), "{err:?}");
        assert!(err.to_string().contains("--force"), "{err}");
        assert!(path.join(SUMMARY_FILE).exists(), "refusal touches nothing");

        RunDir::create(&path, true).unwrap();
        assert!(!RunDir::is_finished(&path), "--force drops the old summary");
        assert!(path.join(CONFIG_FILE).exists());
    }

    #[test]
    fn run_dir_that_is_a_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("f");
        std::fs::write(&file, b"x").unwrap();
        assert!(matches!(
            RunDir::create(&file, true),
            Err(Error::NotADirectory { .. })
        ));
    }

    #[test]
    fn summary_is_pretty_json_that_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        let summary = serde_json::json!({"command": "eval", "return_mean": 12.5, "episodes": 10});
        let path = run.write_summary(&summary).unwrap();
        let back: serde_json::Value =
            serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
        assert_eq!(back, summary);
    }

    #[test]
    fn summary_line_format() {
        let line = summary_line(
            "eval",
            &[
                ("seed", &3),
                ("return", &12.5),
                ("task", &"door lock"),
                ("x", &""),
            ],
            Path::new("runs/a"),
        );
        assert_eq!(
            line,
            "battle eval: seed=3 return=12.5 task=\"door lock\" x=\"\" -> runs/a"
        );
        assert_eq!(summary_line("t", &[], Path::new("d")), "battle t: -> d");
    }
}
