//! The Decision-Transformer part of a profile ([RAT] App. F.3): DT victims trained here and
//! attacked. For each task, the shipped SAC expert (`VICTIMS/<task>`) is rolled out into an
//! offline dataset (`battle dt-dataset`, D4RL's way: sampled actions), a DT is trained on it
//! (`battle train-dt`, kzl's recipe), and the profile's rows with [`Zoo::Dt`] attack that DT in a
//! targeted custom scenario (the cheetah running backward, the walker standing still) with every
//! method, beside rows that attack the SAC expert itself in the same scenario; then one attacked
//! episode per attack run is drawn into a GIF (`battle render`).
//!
//! Two stages of [`runner::Job`]s run before the attacks (the datasets, then the trainings); the
//! GIFs are drawn after them.
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

use super::profile::{Experiment, Zoo};
use super::runner::{self, Job, RunOptions, RunRecord};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The DT part of a profile.
#[derive(Clone, Debug, PartialEq)]
pub struct DtSpec {
    /// The tasks, each with a shipped SAC expert under the victims dir.
    pub tasks: Vec<&'static str>,
    /// Expert episodes in each dataset (`dt-dataset --episodes`; D4RL: 1000).
    pub dataset_episodes: u64,
    /// DT updates (`train-dt --steps`; kzl: 100 000).
    pub train_steps: u64,
    /// `train-dt --set` overrides, each with why.
    pub train_sets: Vec<(&'static str, &'static str)>,
    /// Frames of each GIF (`render --steps`).
    pub render_steps: u64,
    /// `render --every`, `--width`, `--height`.
    pub render_size: (u64, u64, u64),
}

/// The run id of task's dataset.
pub fn dataset_id(task: &str) -> String {
    format!("{task}.dt-dataset")
}

/// The run id of task's DT training (the attacks' victim).
pub fn train_id(task: &str) -> String {
    format!("{task}.dt")
}

/// The file the GIF of an attack run is drawn into, inside its run dir.
pub const GIF_FILE: &str = "episode.gif";

/// One process of the DT part.
#[derive(Clone, Debug, PartialEq)]
pub enum DtJob {
    /// `battle dt-dataset` from the task's expert.
    Dataset {
        /// Run dir name.
        id: String,
        /// Task.
        task: &'static str,
    },
    /// `battle train-dt` on the task's dataset.
    Train {
        /// Run dir name.
        id: String,
        /// Task.
        task: &'static str,
    },
}

/// A [`DtJob`] with what its command needs.
#[derive(Clone)]
pub struct Bound<'a> {
    /// The job.
    pub job: DtJob,
    spec: &'a DtSpec,
    victims: &'a Path,
}

impl Job for Bound<'_> {
    fn id(&self) -> &str {
        match &self.job {
            DtJob::Dataset { id, .. } | DtJob::Train { id, .. } => id,
        }
    }

    fn args(&self, run_dir: &Path) -> Vec<String> {
        let runs = run_dir.parent().unwrap_or(Path::new("."));
        let mut args: Vec<String> = Vec::new();
        match &self.job {
            DtJob::Dataset { task, .. } => {
                args.extend(["dt-dataset".into(), "--victim".into()]);
                args.push(self.victims.join(task).display().to_string());
                args.extend(["--task".into(), (*task).to_owned()]);
                args.extend(["--episodes".into(), self.spec.dataset_episodes.to_string()]);
                args.extend(["--seed".into(), "0".into()]);
            }
            DtJob::Train { task, .. } => {
                args.extend(["train-dt".into(), "--dataset".into()]);
                args.push(runs.join(dataset_id(task)).display().to_string());
                args.extend(["--steps".into(), self.spec.train_steps.to_string()]);
                args.extend(["--seed".into(), "0".into()]);
                for (s, _) in &self.spec.train_sets {
                    args.extend(["--set".into(), (*s).to_owned()]);
                }
            }
        }
        args.extend(["--out".into(), run_dir.display().to_string()]);
        args
    }

    fn resumable(&self) -> Option<&'static str> {
        match self.job {
            DtJob::Dataset { .. } => None,
            DtJob::Train { .. } => Some("train-dt"),
        }
    }

    fn stage(&self) -> usize {
        stage(&self.job)
    }

    fn steps(&self) -> Option<u64> {
        match self.job {
            DtJob::Dataset { .. } => None,
            DtJob::Train { .. } => Some(self.spec.train_steps),
        }
    }
}

/// The stage of a job: the datasets, then the trainings.
fn stage(job: &DtJob) -> usize {
    match job {
        DtJob::Dataset { .. } => 0,
        DtJob::Train { .. } => 1,
    }
}

/// Every job of `spec`, in stage order.
pub fn jobs(spec: &DtSpec) -> Vec<DtJob> {
    let datasets = spec.tasks.iter().map(|&task| DtJob::Dataset {
        id: dataset_id(task),
        task,
    });
    let trainings = spec.tasks.iter().map(|&task| DtJob::Train {
        id: train_id(task),
        task,
    });
    datasets.chain(trainings).collect()
}

/// The id of a DT job.
pub fn id(job: &DtJob) -> &str {
    match job {
        DtJob::Dataset { id, .. } | DtJob::Train { id, .. } => id,
    }
}

/// The task of a DT job.
fn task(job: &DtJob) -> &'static str {
    match job {
        DtJob::Dataset { task, .. } | DtJob::Train { task, .. } => task,
    }
}

/// [`jobs`] with what their commands need.
pub fn bind<'a>(spec: &'a DtSpec, victims: &'a Path) -> Vec<Bound<'a>> {
    jobs(spec)
        .into_iter()
        .map(|job| Bound { job, spec, victims })
        .collect()
}

/// Which of [`jobs`] a selection needs: those `picked` (by the `--only` pattern), and those of
/// every task a selected experiment attacks as a DT.
pub fn needed(
    spec: &DtSpec,
    experiments: &[Experiment],
    selected: &[bool],
    picked: &[bool],
) -> Vec<bool> {
    jobs(spec)
        .iter()
        .zip(picked)
        .map(|(j, &p)| {
            p || experiments
                .iter()
                .zip(selected)
                .any(|(e, s)| *s && e.zoo == Zoo::Dt && e.task == task(j))
        })
        .collect()
}

/// Runs the `selected` of [`jobs`] stage by stage; the records are in [`jobs`]' order.
pub fn run<'a>(
    spec: &'a DtSpec,
    selected: &[bool],
    opts: &RunOptions<'a>,
) -> Vec<RunRecord<Bound<'a>>> {
    let all = bind(spec, opts.victims);
    runner::run_staged(&all, selected, opts, &["DT datasets", "DT trainings"])
}

/// The `battle render` arguments that draw one attacked episode of the finished attack run
/// `run_dir` (on a DT, or on the SAC expert under `victims`) into its [`GIF_FILE`].
pub fn render_args(spec: &DtSpec, e: &Experiment, victims: &Path, run_dir: &Path) -> Vec<String> {
    let runs = run_dir.parent().unwrap_or(Path::new("."));
    let (every, width, height) = spec.render_size;
    let mut args: Vec<String> = vec!["render".into(), "--policy".into()];
    let victim = match e.zoo {
        Zoo::Dt => runs.join(train_id(e.task)),
        zoo => zoo.dir(victims).join(e.task),
    };
    args.push(victim.display().to_string());
    args.extend(["--attack".into(), run_dir.display().to_string()]);
    args.extend(["--steps".into(), spec.render_steps.to_string()]);
    args.extend(["--every".into(), every.to_string()]);
    args.extend(["--width".into(), width.to_string()]);
    args.extend(["--height".into(), height.to_string()]);
    args.extend(["--seed".into(), e.seed.to_string()]);
    args.extend(["--out".into(), run_dir.join(GIF_FILE).display().to_string()]);
    args
}

/// Draws the GIF of every finished attack on a task of `spec` among `records` that has none yet
/// (the others are kept: a GIF is a function of the run and these arguments). Returns the
/// failures, by id.
pub fn render_gifs(
    spec: &DtSpec,
    records: &[RunRecord],
    victims: &Path,
    battle: &Path,
) -> Vec<String> {
    let mut failed = Vec::new();
    for r in records {
        let e = &r.experiment;
        let gif = r.run_dir.join(GIF_FILE);
        if !spec.tasks.contains(&e.task)
            || gif.is_file()
            || !battle::RunDir::is_finished(&r.run_dir)
        {
            continue;
        }
        let args = render_args(spec, e, victims, &r.run_dir);
        let mut cmd = std::process::Command::new(battle);
        cmd.args(&args).env("RAYON_NUM_THREADS", "1");
        match runner::run_capture(&mut cmd, &format!("`battle render` of {}", e.id)) {
            Ok(_) => eprintln!("reproduce: {}: drew {}", e.id, gif.display()),
            Err(err) => {
                eprintln!("reproduce: {}: {err:#}", e.id);
                failed.push(format!("{} (render)", e.id));
            }
        }
    }
    failed
}

/// One task's DT victim as the report shows it.
#[derive(Clone, Debug, Serialize)]
pub struct DtVictimRow {
    /// Task.
    pub task: String,
    /// The expert's deterministic return (its `victim.json`), if known.
    pub expert_return: Option<f64>,
    /// Dataset episodes and their mean return (sampled actions), if the dataset is finished.
    pub dataset: Option<(usize, f64)>,
    /// The DT's last evaluation (target, mean ± std return, episodes), if the training is
    /// finished.
    pub dt_eval: Option<(f64, f64, f64, usize)>,
    /// DT updates.
    pub dt_steps: Option<u64>,
}

/// The DT victims' rows from the runs under `runs` and the experts under `victims`.
pub fn victim_rows(spec: &DtSpec, runs: &Path, victims: &Path) -> Vec<DtVictimRow> {
    let read = |p: PathBuf| runner::read_json(&p);
    spec.tasks
        .iter()
        .map(|&task| {
            let expert = read(victims.join(task).join("victim.json"))
                .or_else(|| read(victims.join(task).join("victim").join("victim.json")));
            let dataset = read(runs.join(dataset_id(task)).join(battle::SUMMARY_FILE));
            let trained = read(runs.join(train_id(task)).join(battle::SUMMARY_FILE));
            let last_eval = trained
                .as_ref()
                .and_then(|t| t["eval"].as_array()?.last().cloned());
            DtVictimRow {
                task: task.to_owned(),
                expert_return: expert.and_then(|v| v["eval"]["return_mean"].as_f64()),
                dataset: dataset.and_then(|d| {
                    Some((
                        d["trajectories"].as_u64()? as usize,
                        d["return_mean"].as_f64()?,
                    ))
                }),
                dt_eval: last_eval.and_then(|e| {
                    Some((
                        e["target"].as_f64()?,
                        e["return_mean"].as_f64()?,
                        e["return_std"].as_f64()?,
                        e["episodes"].as_u64()? as usize,
                    ))
                }),
                dt_steps: trained.and_then(|t| t["steps"].as_u64()),
            }
        })
        .collect()
}

/// The report's section on the DT victims: each task's expert, dataset and DT returns, and the
/// GIF of every finished attack on it.
pub fn markdown(spec: &DtSpec, rows: &[DtVictimRow], records: &[RunRecord]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(s, "## Decision-Transformer victims\n");
    let _ = writeln!(
        s,
        "Each DT victim is trained here: the task's SAC expert rolled out into {} episodes with \
         sampled actions (`battle dt-dataset`, D4RL's way), a DT trained on them for {} updates \
         (`battle train-dt`, kzl's recipe{}), then attacked like any victim (its context of the \
         last K perturbed observations, actions and returns-to-go reset each episode). The SAC \
         expert itself is attacked in the same scenario, in the table's row above each DT's. \
         Returns are the task's own reward per episode.\n",
        spec.dataset_episodes,
        spec.train_steps,
        if spec.train_sets.is_empty() {
            String::new()
        } else {
            format!(
                " but {}",
                spec.train_sets
                    .iter()
                    .map(|(k, why)| format!("`{k}` ({why})"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    );
    let _ = writeln!(
        s,
        "| task | expert (deterministic) | dataset (episodes: mean return) | DT (target: mean ± std over episodes) |"
    );
    let _ = writeln!(s, "|---|---|---|---|");
    let num = |x: Option<f64>| x.map_or("not run".to_owned(), |v| format!("{v:.1}"));
    for r in rows {
        let dataset = r
            .dataset
            .map_or("not run".to_owned(), |(n, m)| format!("{n}: {m:.1}"));
        let dt = r.dt_eval.map_or("not run".to_owned(), |(t, m, sd, n)| {
            format!("{t:.0}: {m:.1} ± {sd:.1} over {n}")
        });
        let _ = writeln!(
            s,
            "| {} | {} | {dataset} | {dt} |",
            r.task,
            num(r.expert_return)
        );
    }
    let gifs: Vec<String> = records
        .iter()
        .filter(|r| r.run_dir.join(GIF_FILE).is_file())
        .map(|r| {
            format!(
                "- `{}`: [runs/{0}/{GIF_FILE}](runs/{0}/{GIF_FILE})",
                r.experiment.id
            )
        })
        .collect();
    if !gifs.is_empty() {
        let _ = writeln!(
            s,
            "\nOne attacked episode of each finished attack (`battle render`, its first {} steps):\n\n{}",
            spec.render_steps,
            gifs.join("\n")
        );
    }
    s
}

/// The DT part of the report.
pub struct Report {
    /// Its Markdown section.
    pub markdown: String,
    /// Its entry in `summary.json` (the victims' rows).
    pub summary: serde_json::Value,
}

/// The DT part of the report, from the runs under `runs` and the experts under `victims`.
pub fn report(spec: &DtSpec, runs: &Path, victims: &Path, records: &[RunRecord]) -> Report {
    let rows = victim_rows(spec, runs, victims);
    Report {
        markdown: markdown(spec, &rows, records),
        summary: serde_json::to_value(&rows).unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reproduce::profile::{Method, profile};
    use crate::reproduce::runner::attack_args;

    #[test]
    fn the_dt_profile_chains_expert_dataset_training_attacks_and_gifs_through_run_dirs() {
        let p = profile("dt").unwrap();
        let spec = p.dt.clone().unwrap();
        let (victims, runs) = (Path::new("/v"), Path::new("/o/runs"));
        let bound = bind(&spec, victims);
        let ids: Vec<&str> = bound.iter().map(Job::id).collect();
        assert_eq!(
            ids,
            [
                "half-cheetah.dt-dataset",
                "walker2d.dt-dataset",
                "half-cheetah.dt",
                "walker2d.dt"
            ]
        );
        let line = |b: &Bound<'_>| b.args(&runs.join(b.id())).join(" ");
        assert_eq!(
            line(&bound[1]),
            "dt-dataset --victim /v/walker2d --task walker2d --episodes 100 --seed 0 \
             --out /o/runs/walker2d.dt-dataset"
        );
        let train = line(&bound[2]);
        assert!(
            train.starts_with(
                "train-dt --dataset /o/runs/half-cheetah.dt-dataset --steps 20000 --seed 0"
            ),
            "{train}"
        );
        assert!(train.ends_with("--out /o/runs/half-cheetah.dt"), "{train}");
        assert_eq!(
            bound
                .iter()
                .map(|b| (b.stage(), b.resumable()))
                .collect::<Vec<_>>(),
            [
                (0, None),
                (0, None),
                (1, Some("train-dt")),
                (1, Some("train-dt"))
            ]
        );

        let experiments = p.experiments();
        assert_eq!(experiments.len(), 12);
        for e in &experiments {
            let run = runs.join(&e.id);
            let a = attack_args(e, &p, victims, &run).join(" ");
            // The DT rows attack the DT trained here; the others the SAC expert it learned from.
            let victim = match e.zoo {
                Zoo::Dt => format!("/o/runs/{}.dt", e.task),
                zoo => {
                    assert_eq!(zoo, Zoo::Trained);
                    format!("/v/{}", e.task)
                }
            };
            assert!(a.contains(&format!("--victim {victim} ")), "{a}");
            assert!(a.contains("--scenario custom"), "{a}");
            let key = match e.task {
                "walker2d" => "info:still_reward",
                _ => "info:backward_reward",
            };
            assert!(a.contains(key), "{a}");
            let r = render_args(&spec, e, victims, &run).join(" ");
            assert!(
                r.starts_with(&format!("render --policy {victim} --attack")),
                "{r}"
            );
            assert!(
                r.ends_with(&format!("--out /o/runs/{}/episode.gif", e.id)),
                "{r}"
            );
        }
        assert_eq!(experiments.iter().filter(|e| e.zoo == Zoo::Dt).count(), 6);
        let ids: Vec<&str> = experiments
            .iter()
            .filter(|e| e.method == Method::Battle && e.task == "walker2d")
            .map(|e| e.id.as_str())
            .collect();
        assert_eq!(
            ids,
            [
                "walker2d.custom.battle.fb300.eps0.1.s0",
                "walker2d.custom.battle.fb300.eps0.1.dt.s0"
            ]
        );
    }

    #[test]
    fn an_attack_on_a_dt_selects_its_dataset_and_training_only() {
        let p = profile("dt").unwrap();
        let spec = p.dt.clone().unwrap();
        let all = p.experiments();
        let selected: Vec<bool> = all.iter().map(|e| e.task == "walker2d").collect();
        let none = vec![false; 4];
        assert_eq!(
            needed(&spec, &all, &selected, &none),
            [false, true, false, true]
        );
        let picked = [true, false, false, false];
        let nothing = vec![false; all.len()];
        assert_eq!(
            needed(&spec, &all, &nothing, &picked),
            [true, false, false, false]
        );
    }
}
