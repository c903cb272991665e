//! summary.json: the settings, every experiment and its results, the tables and the plots.

use super::{Machine, ReportContext, RunResult, Table, utc};
use crate::reproduce::profile::PlotSpec;
use crate::reproduce::runner::RunRecord;
use serde_json::{Value, json};

/// The summary.json document of the report; `run_total` is the sum of the runs' wall times.
pub(super) fn summary_json(
    ctx: &ReportContext<'_>,
    records: &[RunRecord],
    results: &[Option<RunResult>],
    tables: &[Table],
    plots: &[(&PlotSpec, String, String)],
    machine: &Machine,
    run_total: f64,
) -> Value {
    let profile = ctx.profile;
    json!({
        "profile": profile.name,
        "description": profile.description,
        "command": ctx.command,
        "started_utc": utc(ctx.started),
        "wall_s": ctx.wall_s,
        "build_s": ctx.build_s,
        "runs_wall_s_sum": run_total,
        "jobs": ctx.jobs,
        "threads_per_job": ctx.threads,
        "resume_available": ctx.resume,
        "battle_version": ctx.battle_version,
        "git": ctx.git,
        "machine": machine,
        "run_builds": super::sections::run_builds(results).iter()
            .map(|(build, runs)| json!({"build": build, "runs": runs}))
            .collect::<Vec<_>>(),
        "settings": {
            "steps": profile.steps,
            "row_steps": profile.tables.iter().flat_map(|t| &t.rows)
                .map(|r| json!({"task": r.task, "scenario": r.scenario.cli(),
                    "steps": r.steps.unwrap_or(profile.steps),
                    "overrides": r.sets.iter().map(|(k, _)| *k).collect::<Vec<_>>()}))
                .collect::<Vec<_>>(),
            "eval_episodes": profile.eval_episodes,
            "seeds": profile.seeds,
            "method_seeds": profile.method_seeds.iter()
                .map(|(m, s)| (m.cli().to_owned(), json!(s)))
                .collect::<serde_json::Map<String, Value>>(),
            "ceiling_seeds": profile.ceiling_seeds,
            "overrides": profile.sets.iter().map(|(k, _)| *k).collect::<Vec<_>>(),
        },
        "victims": ctx.victims,
        "experiments": records.iter().zip(results).map(|(r, res)| json!({
            "id": r.experiment.id,
            "task": r.experiment.task,
            "scenario": r.experiment.scenario.cli(),
            "method": r.experiment.method.cli(),
            "intention": r.experiment.intention,
            "feedback": r.experiment.feedback,
            "budget": r.experiment.budget,
            "seed": r.experiment.seed,
            "run_dir": r.run_dir,
            "command": r.command,
            "outcome": r.outcome,
            "process_wall_s": r.process_wall_s,
            "error": r.error,
            "eval": res.as_ref().map(|x| json!({
                "success_rate": x.success_rate,
                "success_std": x.success_std,
                "return_mean": x.return_mean,
                "return_std": x.return_std,
                "episodes": x.episodes,
            })),
            "intention_success_rate": res.as_ref().and_then(|x| x.intention_success_rate),
            "wall_s": res.as_ref().map(|x| x.wall_s),
            "labels_used": res.as_ref().map(|x| x.labels_used),
        })).collect::<Vec<_>>(),
        "tables": tables,
        "plots": plots.iter().map(|(spec, rel, title)| json!({
            "file": rel,
            "title": title,
            "task": spec.row.task,
            "scenario": spec.row.scenario.cli(),
            "feedback": spec.row.feedback,
            "budget": spec.row.budget,
        })).collect::<Vec<_>>(),
    })
}
