//! `--status`: the progress of a submission's jobs, from their run dirs and from Slurm's view of
//! their tasks (`squeue`, and `sacct` where accounting is configured).

use super::{JobRecord, ManifestLine, RunState, run_state, slurm_dir};
use anyhow::{Context, Result};
use std::path::Path;
use std::process::Command;

/// The submitted arrays (`jobs.jsonl`), oldest first; none if there is no file.
pub fn read_jobs(out: &Path) -> Result<Vec<JobRecord>> {
    let path = slurm_dir(out).join("jobs.jsonl");
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            serde_json::from_str(l)
                .with_context(|| format!("parsing a line of `{}`", path.display()))
        })
        .collect()
}

/// The last step an experiment's run dir records (its last telemetry or metrics row).
fn last_step(run_dir: &Path) -> Option<u64> {
    ["scalars.jsonl", "metrics.jsonl"]
        .iter()
        .filter_map(|f| {
            let text = std::fs::read_to_string(run_dir.join(f)).ok()?;
            let last = text.lines().rev().find(|l| !l.trim().is_empty())?;
            serde_json::from_str::<serde_json::Value>(last).ok()?["step"].as_u64()
        })
        .max()
}

/// Slurm's view of the submitted tasks: experiment id → `STATE (elapsed)`, from `squeue` (pending
/// and running tasks) and, where accounting is configured, `sacct` (finished ones too).
fn slurm_states(jobs: &[JobRecord]) -> (Vec<(String, String)>, Option<String>) {
    let mut states: Vec<(String, String)> = Vec::new();
    let ids = jobs
        .iter()
        .map(|j| j.job_id.clone())
        .collect::<Vec<_>>()
        .join(",");
    let find = |job: &str, task: usize| -> Option<String> {
        let j = jobs.iter().find(|j| j.job_id == job)?;
        j.ids
            .iter()
            .find(|(i, _)| *i == j.offset + task)
            .map(|(_, id)| id.clone())
    };
    // `JOB_TASK STATE ELAPSED` lines.
    let mut parse = |text: &str, sep: char| {
        for line in text.lines() {
            let f: Vec<&str> = line.split(sep).map(str::trim).collect();
            if f.len() < 3 {
                continue;
            }
            let Some((job, task)) = f[0].split_once('_') else {
                continue;
            };
            let Ok(task) = task.parse::<usize>() else {
                continue;
            };
            if let Some(id) = find(job, task) {
                let state = format!("{} ({})", f[1], f[2]);
                match states.iter_mut().find(|(i, _)| *i == id) {
                    Some(s) => s.1 = state,
                    None => states.push((id, state)),
                }
            }
        }
    };
    let mut note = None;
    let sacct = Command::new("sacct")
        .args(["-n", "-P", "-X", "-j", &ids, "-o", "JobID,State,Elapsed"])
        .output();
    match sacct {
        Ok(o) if o.status.success() => parse(&String::from_utf8_lossy(&o.stdout), '|'),
        _ => {
            note = Some(
                "sacct unavailable (no accounting): finished tasks are read from their run dirs"
                    .into(),
            )
        }
    }
    // squeue last: the live state of pending and running tasks wins.
    match Command::new("squeue")
        .args(["-h", "-r", "-j", &ids, "-o", "%i|%T|%M"])
        .output()
    {
        Ok(o) if o.status.success() => parse(&String::from_utf8_lossy(&o.stdout), '|'),
        Ok(o) => {
            note = Some(format!(
                "squeue: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            ))
        }
        Err(e) => note = Some(format!("squeue: {e}")),
    }
    (states, note)
}

/// `--status`: one line per selected job of the manifest `lines` (its run dir's state and last
/// step, and Slurm's state of its task where it was submitted), then the totals.
pub fn status(lines: &[ManifestLine], out: &Path) -> Result<()> {
    let jobs = read_jobs(out)?;
    let (slurm, note) = if jobs.is_empty() {
        (Vec::new(), None)
    } else {
        slurm_states(&jobs)
    };
    let width = lines.iter().map(|l| l.id.len()).max().unwrap_or(2);
    println!("{:width$}  {:<24}  slurm", "experiment", "run dir");
    let mut totals = [0usize; 4];
    for l in lines {
        let state = run_state(&l.run_dir, &l.args);
        let step = last_step(&l.run_dir);
        let shown = match state {
            RunState::Finished => "finished".to_owned(),
            RunState::Interrupted => match (step, l.steps) {
                (Some(s), Some(total)) => {
                    format!(
                        "step {s}/{total} ({:.0} %)",
                        100.0 * s as f64 / total as f64
                    )
                }
                (Some(s), None) => format!("step {s}"),
                _ => "started".to_owned(),
            },
            RunState::Fresh => "not started".to_owned(),
            RunState::Stale => "another command's run".to_owned(),
        };
        totals[state as usize] += 1;
        let task = slurm
            .iter()
            .find(|(id, _)| *id == l.id)
            .map_or("-", |(_, s)| s.as_str());
        println!("{:width$}  {shown:<24}  {task}", l.id);
    }
    println!(
        "{} finished, {} started, {} not started, {} of another command; {} array(s) submitted",
        totals[RunState::Finished as usize],
        totals[RunState::Interrupted as usize],
        totals[RunState::Fresh as usize],
        totals[RunState::Stale as usize],
        jobs.len()
    );
    if let Some(n) = note {
        println!("({n})");
    }
    Ok(())
}
