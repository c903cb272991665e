//! `--publish DIR`: the shareable part of an output dir, copied to `DIR` (e.g. `results/table6`)
//! with this machine's paths made portable, ready to commit.
//!
//! What is copied: `REPORT.md`, `summary.json`, `FINDINGS.md` and `plots/*` of the output dir,
//! and of each run dir under `runs/` its `summary.json`, `metrics.jsonl`, `scalars.jsonl` and
//! `config.toml` — never checkpoints, victims, event files or logs. In every text file the
//! workspace root (with its trailing `/`) is dropped and the home directory is written `~`, so
//! a committed file names no absolute path of the machine that ran it. Every file is written
//! atomically; nothing in `DIR` is deleted.

use super::runner::write_atomic;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// The output dir's own files that are published.
const TOP_FILES: [&str; 3] = ["REPORT.md", "summary.json", "FINDINGS.md"];
/// The files of each run dir that are published.
const RUN_FILES: [&str; 5] = [
    "summary.json",
    "metrics.jsonl",
    "scalars.jsonl",
    "config.toml",
    super::dt::GIF_FILE,
];

/// Rewrites absolute paths: `root/` → ``, `home` → `~` (the longer prefix first).
#[derive(Clone, Debug)]
pub struct Portable {
    root: String,
    home: Option<String>,
}

impl Portable {
    /// Paths under `root` become relative to it; paths under `home` start with `~`.
    pub fn new(root: &Path, home: Option<&Path>) -> Self {
        let dir = |p: &Path| p.display().to_string().trim_end_matches('/').to_owned();
        Portable {
            root: format!("{}/", dir(root)),
            home: home.map(dir).filter(|h| !h.is_empty()),
        }
    }

    /// `text` with the machine's paths rewritten.
    pub fn rewrite(&self, text: &str) -> String {
        let text = text.replace(&self.root, "");
        match &self.home {
            Some(home) => text.replace(home.as_str(), "~"),
            None => text,
        }
    }
}

/// Refuses a `dest` that is `out` itself (checked before anything is written).
pub fn check(out: &Path, dest: &Path) -> Result<()> {
    let canonical = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
    if canonical(out) == canonical(dest) {
        bail!(
            "--publish `{}` is the output dir itself: name another dir (e.g. results/<profile>)",
            dest.display()
        );
    }
    Ok(())
}

/// A dir to copy from, the dir to copy to, and which of its file names are copied.
type Source = (PathBuf, PathBuf, fn(&str) -> bool);

fn is_plot(name: &str) -> bool {
    name.ends_with(".png") || name.ends_with(".svg")
}

fn is_run_file(name: &str) -> bool {
    RUN_FILES.contains(&name)
}

/// Copies the shareable files of `out` to `dest`; returns how many files it wrote.
pub fn publish(out: &Path, dest: &Path, portable: &Portable) -> Result<usize> {
    check(out, dest)?;
    let mut files: Vec<(PathBuf, PathBuf)> = TOP_FILES
        .iter()
        .map(|f| (out.join(f), dest.join(f)))
        .filter(|(from, _)| from.is_file())
        .collect();
    // Each source dir with the files it contributes: the plots, and each run's RUN_FILES.
    let mut sources: Vec<Source> = vec![(out.join("plots"), dest.join("plots"), is_plot)];
    for (id, dir) in run_dirs(out)? {
        sources.push((dir, dest.join("runs").join(id), is_run_file));
    }
    for (dir, to, wanted) in sources {
        for entry in list(&dir)? {
            let name = entry.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if wanted(name) && entry.is_file() {
                files.push((entry.clone(), to.join(name)));
            }
        }
    }
    for (from, to) in &files {
        let bytes = std::fs::read(from).with_context(|| format!("reading `{}`", from.display()))?;
        let text = from.extension().is_none_or(|e| e != "png" && e != "gif");
        let bytes = match String::from_utf8(bytes) {
            Ok(s) if text => portable.rewrite(&s).into_bytes(),
            Ok(s) => s.into_bytes(),
            Err(e) => e.into_bytes(),
        };
        write_atomic(to, &bytes)?;
    }
    Ok(files.len())
}

/// `(id, dir)` of every run dir under `out/runs/`, sorted by id.
fn run_dirs(out: &Path) -> Result<Vec<(String, PathBuf)>> {
    let mut dirs: Vec<(String, PathBuf)> = list(&out.join("runs"))?
        .into_iter()
        .filter(|p| p.is_dir())
        .filter_map(|p| Some((p.file_name()?.to_str()?.to_owned(), p)))
        .collect();
    dirs.sort();
    Ok(dirs)
}

/// The entries of `dir`, sorted (none if it does not exist).
fn list(dir: &Path) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        return Ok(Vec::new());
    }
    let mut entries = std::fs::read_dir(dir)
        .with_context(|| format!("listing `{}`", dir.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<std::io::Result<Vec<_>>>()
        .with_context(|| format!("listing `{}`", dir.display()))?;
    entries.sort();
    Ok(entries)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_become_relative_to_the_workspace_and_the_home_dir_a_tilde() {
        let p = Portable::new(Path::new("/work/main/"), Some(Path::new("/root")));
        let text = "--victim /work/main/assets/victims/x --out /root/runs/t6 /work/mainx";
        assert_eq!(
            p.rewrite(text),
            "--victim assets/victims/x --out ~/runs/t6 /work/mainx"
        );
        let nohome = Portable::new(Path::new("/w"), None);
        assert_eq!(nohome.rewrite("/w/a /root/b"), "a /root/b");
    }

    #[test]
    fn only_the_shareable_files_are_published_with_portable_paths() {
        let tmp = tempfile::tempdir().unwrap();
        let (out, dest) = (tmp.path().join("out"), tmp.path().join("dest"));
        let run = out.join("runs").join("a.s0");
        std::fs::create_dir_all(run.join("attack")).unwrap();
        std::fs::create_dir_all(out.join("plots")).unwrap();
        std::fs::create_dir_all(out.join("logs")).unwrap();
        let root = tmp.path().join("ws");
        let abs = format!("{}/assets/victims/t", root.display());
        for (path, text) in [
            (out.join("REPORT.md"), format!("victim {abs}")),
            (out.join("summary.json"), "{}".to_owned()),
            (out.join("logs").join("a.s0.log"), "log".to_owned()),
            (out.join("plots").join("p.png"), "png".to_owned()),
            (
                run.join("summary.json"),
                format!("{{\"victim\": \"{abs}\"}}"),
            ),
            (run.join("metrics.jsonl"), "{}\n".to_owned()),
            (run.join("config.toml"), "seed = 0\n".to_owned()),
            (run.join("episode.gif"), format!("GIF89a {abs}")),
            (run.join("checkpoint.safetensors"), "ckpt".to_owned()),
            (run.join("attack").join("actor.safetensors"), "w".to_owned()),
        ] {
            std::fs::write(path, text).unwrap();
        }
        let portable = Portable::new(&root, None);
        assert_eq!(publish(&out, &dest, &portable).unwrap(), 7);
        let read = |p: &str| std::fs::read_to_string(dest.join(p)).unwrap();
        assert_eq!(read("REPORT.md"), "victim assets/victims/t");
        assert_eq!(
            read("runs/a.s0/summary.json"),
            "{\"victim\": \"assets/victims/t\"}"
        );
        assert_eq!(read("plots/p.png"), "png");
        // Images are copied as they are, never rewritten.
        assert_eq!(read("runs/a.s0/episode.gif"), format!("GIF89a {abs}"));
        for absent in [
            "logs",
            "runs/a.s0/checkpoint.safetensors",
            "runs/a.s0/attack",
            "FINDINGS.md",
        ] {
            assert!(!dest.join(absent).exists(), "{absent}");
        }
        let err = publish(&out, &out, &portable).unwrap_err().to_string();
        assert!(err.contains("is the output dir itself"), "{err}");
    }
}
