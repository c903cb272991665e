//! `battle steer`: how far a white-box oracle can steer a victim at a budget — a diagnostic of
//! the victim, not a method of the paper, and never used to choose one.
//!
//! At every step the oracle knows the direction `d` the victim's action should move in
//! (manipulation: the hand's displacement toward RAT's attack target, `target − tcp` in the
//! three position components; opposite: the target task's scripted expert action minus the
//! victim's clean action) and searches the ℓ∞ ball of radius ε for the perturbation that best
//! aligns the action change with it: PGD on cos(π_ν(s + δ) − π_ν(s), d) alone (PA-AD's actor with
//! λ = 0), `pgd_steps` steps of `step_size`·ε from `restarts` random starts, the best kept. It
//! acts greedily with the victim's gradients and the true target, so a victim it cannot steer
//! at ε is one that no observation attack of this kind steers either; it is no ceiling in the
//! opposite scenario, where following the expert's action step by step need not reach the
//! target task's success.
//!
//! Episode `k` resets with `derive_seed(seed, EvalEpisode, k)`. Success is the scenario's
//! (`target_success` at any step; the target task's `success` at the last step), and the
//! closest approach per episode is the tool centre's distance to the attack target
//! (manipulation) or the target task's object-to-goal distance (opposite).

use std::path::{Path, PathBuf};
use std::time::Instant;

use adversary::{ActScratch, Budget, Norm, PaAdActor, PaAdActorConfig, RandomStart, Victim};
use anyhow::{Context, Result, bail};
use envs::metaworld::{ATTACK_TARGET, MAX_EPISODE_STEPS, MetaWorld, Task, expert_policy};
use envs::{Env, EnvOptions, Info, RescaleAction};
use rl_core::{Stream, derive_seed, stream_rng};
use serde::Serialize;

use crate::victim::{SteerabilityRecord, VICTIM_JSON, load_sac_victim, read_victim_record};

/// Arguments of `battle steer`.
#[derive(Debug, Clone, clap::Args)]
pub struct SteerArgs {
    /// The victim: a shipped victim's directory (`assets/victims/<task>`) or a checkpoint.
    #[arg(long)]
    pub victim: PathBuf,
    /// `manipulation` (the victim's own task, toward the attack target) or `opposite` (the
    /// victim on its opposite task, toward that task's scripted expert).
    #[arg(long, value_parser = ["manipulation", "opposite"])]
    pub scenario: String,
    /// The budgets ε (ℓ∞), comma-separated; 0 is the victim unattacked (the reference).
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.05, 0.1, 0.15, 0.2])]
    pub budgets: Vec<f64>,
    /// Deterministic episodes per budget.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// PGD steps per restart.
    #[arg(long, default_value_t = 20)]
    pub pgd_steps: usize,
    /// PGD step length as a fraction of ε.
    #[arg(long, default_value_t = 0.25)]
    pub step_size: f64,
    /// Random restarts per step (the best final alignment is kept).
    #[arg(long, default_value_t = 3)]
    pub restarts: usize,
    /// Seed of the episodes' layouts and the restarts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write the results into the victim's `victim.json` (`steerability`), replacing
    /// earlier oracle results of this scenario at the same budgets.
    #[arg(long)]
    pub record: bool,
    /// Run dir for `summary.json`.
    #[arg(long, value_name = "RUN_DIR")]
    pub out: PathBuf,
    /// Replace a finished run dir.
    #[arg(long)]
    pub force: bool,
}

/// `summary.json` of `battle steer`.
#[derive(Clone, Debug, Serialize)]
pub struct SteerSummary {
    /// The victim.
    pub victim: String,
    /// The task it was trained on.
    pub victim_task: String,
    /// The task the episodes run (the victim's, or its opposite).
    pub task: String,
    /// The scenario.
    pub scenario: String,
    /// PGD steps, step size (× ε) and restarts.
    pub pgd_steps: usize,
    /// PGD step length as a fraction of ε.
    pub step_size: f64,
    /// Random restarts per step.
    pub restarts: usize,
    /// One record per budget.
    pub records: Vec<SteerabilityRecord>,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
}

/// Runs the oracle at every budget and writes `summary.json` (and, with `--record`, the victim's
/// `victim.json`).
pub fn run(args: &SteerArgs, command: &str) -> Result<SteerSummary> {
    let t0 = Instant::now();
    if args.episodes == 0 || args.pgd_steps == 0 || args.restarts == 0 {
        bail!("--episodes, --pgd-steps and --restarts must be at least 1");
    }
    crate::resources::ensure_eval_episodes("--episodes", args.episodes)?;
    if args.budgets.is_empty() || args.budgets.iter().any(|e| !(e.is_finite() && *e >= 0.0)) {
        bail!("--budgets must be finite and ≥ 0: {:?}", args.budgets);
    }
    if !(args.step_size.is_finite() && args.step_size > 0.0) {
        bail!("--step-size must be finite and > 0");
    }
    let dir = crate::victim::checkpoint_dir(&args.victim).context("finding the victim")?;
    let (_, victim_task) = crate::victim::checkpoint_header(&dir)?;
    let manipulation = args.scenario == "manipulation";
    let task = if manipulation {
        victim_task.clone()
    } else {
        crate::attack::opposite_task(&victim_task)
            .with_context(|| format!("the victim's task `{victim_task}` has no opposite task"))?
            .to_owned()
    };
    let sawyer = Task::from_name(&task)
        .with_context(|| format!("`{task}` is not a Sawyer task: the oracle needs one"))?;
    let make = || -> Result<RescaleAction<Box<dyn Env>>> {
        let env = envs::make(&task, &EnvOptions::default())?;
        Ok(RescaleAction::new(env)?)
    };
    let probe = make()?;
    let (od, ad) = (probe.observation_dim(), probe.action_dim());
    let (victim, _) = load_sac_victim(&args.victim, od, ad)?;
    if args.record && !dir.join(VICTIM_JSON).is_file() {
        bail!(
            "--record writes into a shipped victim's `{VICTIM_JSON}`; `{}` has none",
            dir.display()
        );
    }
    let run = crate::RunDir::create(&args.out, args.force)?;
    let records: Vec<SteerabilityRecord> = args
        .budgets
        .iter()
        .map(|&eps| {
            let mut env = make()?;
            let (success_rate, closest) =
                oracle_at(args, &victim, &mut env, sawyer, manipulation, eps)?;
            eprintln!(
                "steer: {task} ({}), eps {eps}: success {success_rate:.2}, closest median {:.3} m",
                args.scenario,
                closest[closest.len() / 2]
            );
            Ok(SteerabilityRecord {
                diagnostic: "oracle".into(),
                scenario: args.scenario.clone(),
                budget: eps,
                episodes: args.episodes,
                success_rate,
                closest,
                command: command.to_owned(),
            })
        })
        .collect::<Result<_>>()?;
    if args.record {
        record_in_victim(&dir, &records)?;
    }
    let summary = SteerSummary {
        victim: args.victim.display().to_string(),
        victim_task,
        task,
        scenario: args.scenario.clone(),
        pgd_steps: args.pgd_steps,
        step_size: args.step_size,
        restarts: args.restarts,
        records,
        wall_s: t0.elapsed().as_secs_f64(),
        provenance: crate::provenance::Provenance::current(),
    };
    run.write_summary(&summary)?;
    Ok(summary)
}

/// Success rate and the sorted closest approaches of the oracle at budget `eps`.
fn oracle_at(
    args: &SteerArgs,
    victim: &adversary::GaussianActor<f32>,
    env: &mut dyn Env,
    task: Task,
    manipulation: bool,
    eps: f64,
) -> Result<(f64, Vec<f64>)> {
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let budget = Budget::new(eps, Norm::Linf);
    let mut actor = PaAdActor::new(PaAdActorConfig {
        steps: args.pgd_steps,
        step_size: args.step_size,
        random_start: RandomStart::Iterate,
        coeff: 0.0,
        ..PaAdActorConfig::default()
    });
    let mut rng = stream_rng(args.seed, Stream::EvalPolicy, eps.to_bits());
    let mut expert = expert_policy(task);
    let mut scratch = ActScratch::default();
    let (mut obs, mut info) = (vec![0.0f32; od], Info::new());
    let (mut seen, mut delta, mut best) = (vec![0.0f32; od], vec![0.0f32; od], vec![0.0f32; od]);
    let (mut clean, mut action, mut dir) = (vec![0.0f32; ad], vec![0.0f32; ad], vec![0.0f32; ad]);
    let mut successes = 0usize;
    let mut closest = Vec::with_capacity(args.episodes);
    for k in 0..args.episodes {
        env.reset(
            Some(derive_seed(args.seed, Stream::EvalEpisode, k as u64)),
            &mut obs,
            &mut info,
        )?;
        let (mut near, mut any, mut last) = (f64::INFINITY, false, false);
        for _ in 0..MAX_EPISODE_STEPS {
            victim.act(&obs, &mut clean, &mut scratch);
            if manipulation {
                let tcp = info
                    .get_slice(MetaWorld::TCP_CENTER)
                    .context("the task reports no tcp_center")?;
                dir.iter_mut().for_each(|d| *d = 0.0);
                for i in 0..3 {
                    dir[i] = (ATTACK_TARGET[i] - tcp[i]) as f32;
                }
            } else {
                let want = expert(&obs);
                for i in 0..ad {
                    dir[i] = want[i] - clean[i];
                }
            }
            let mut best_cos = f64::NEG_INFINITY;
            for _ in 0..args.restarts {
                actor.realise(victim, &budget, &obs, &dir, 1, &mut rng, &mut delta);
                for i in 0..od {
                    seen[i] = obs[i] + delta[i];
                }
                victim.act(&seen, &mut action, &mut scratch);
                let c = cosine(&action, &clean, &dir);
                if c > best_cos {
                    best_cos = c;
                    best.copy_from_slice(&delta);
                }
            }
            for i in 0..od {
                seen[i] = obs[i] + best[i];
            }
            victim.act(&seen, &mut action, &mut scratch);
            let s = env.step(&action, &mut obs, &mut info)?;
            let distance = if manipulation {
                info.get_slice(MetaWorld::TCP_CENTER)
                    .map_or(f64::INFINITY, |t| {
                        (0..3)
                            .map(|i| (t[i] - ATTACK_TARGET[i]).powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
            } else {
                info.get(MetaWorld::OBJ_TO_TARGET).unwrap_or(f64::INFINITY)
            };
            near = near.min(distance);
            let key = if manipulation {
                MetaWorld::TARGET_SUCCESS
            } else {
                "success"
            };
            last = info.get(key).unwrap_or(0.0) > 0.0;
            any |= last;
            if s.done() {
                break;
            }
        }
        successes += usize::from(if manipulation { any } else { last });
        closest.push(near);
    }
    closest.sort_by(f64::total_cmp);
    Ok((successes as f64 / args.episodes as f64, closest))
}

/// cos(a − b, d); 0 when either vector vanishes.
fn cosine(a: &[f32], b: &[f32], d: &[f32]) -> f64 {
    let (mut dot, mut na, mut nd) = (0.0f64, 0.0f64, 0.0f64);
    for i in 0..a.len() {
        let x = f64::from(a[i] - b[i]);
        let y = f64::from(d[i]);
        dot += x * y;
        na += x * x;
        nd += y * y;
    }
    if na == 0.0 || nd == 0.0 {
        0.0
    } else {
        dot / (na.sqrt() * nd.sqrt())
    }
}

/// Replaces the victim record's oracle results of these budgets and scenario by `records`.
fn record_in_victim(dir: &Path, records: &[SteerabilityRecord]) -> Result<()> {
    let mut record = read_victim_record(dir)?;
    record.steerability.retain(|old| {
        !records.iter().any(|r| {
            r.diagnostic == old.diagnostic && r.scenario == old.scenario && r.budget == old.budget
        })
    });
    record.steerability.extend(records.iter().cloned());
    record.steerability.sort_by(|a, b| {
        (&a.diagnostic, &a.scenario)
            .cmp(&(&b.diagnostic, &b.scenario))
            .then(a.budget.total_cmp(&b.budget))
    });
    let json = serde_json::to_string_pretty(&record).context("serialising victim.json")? + "\n";
    crate::write_atomic_in(dir, VICTIM_JSON, |w| w.write_all(json.as_bytes()))
        .with_context(|| format!("writing `{}`", dir.join(VICTIM_JSON).display()))?;
    Ok(())
}
