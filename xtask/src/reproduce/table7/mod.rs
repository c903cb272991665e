//! Table 7 ([RAT] App. G): robust agents trained by `battle robust-train` against each attack
//! (BATTLE-ATLA, PAAD-ATLA, SARL-ATLA), each then attacked by every method trained afresh against
//! the frozen agent (as ATLA evaluates, not the co-trained attacker), and scored by its own
//! task's reward over 100 deterministic episodes (`battle eval --score task`). The non-robust
//! victim the robust agents start from (or are compared with) is attacked and scored the same
//! way, as the baseline row.
//!
//! Three stages, each a set of [`runner::Job`]s run N at a time, each job in the first stage after
//! every job it needs: the robust trainings beside the attacks on the non-robust victim and its
//! clean evaluation; then the attacks on the robust agents beside the evaluations that need no
//! more (the robust agents' clean ones, the non-robust victim's under attack); then the robust
//! agents' evaluations under attack.
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

use super::profile::{METHODS, Method, Profile, Scenario, victim_task};
use super::runner::{self, Job, RunOptions, RunRecord, attack_args};
use std::path::{Path, PathBuf};

mod report;

pub use report::{Report, markdown, runs_markdown, summary, tables, unfinished};

/// The Table-7 part of a profile.
#[derive(Clone, Debug, PartialEq)]
pub struct RobustTable {
    /// The tasks (the agents' and the attacks' environment).
    pub tasks: Vec<&'static str>,
    /// Seeds: one robust agent per (task, adversary, seed), attacked with the same seed.
    pub seeds: Vec<u64>,
    /// The agent's environment steps (`robust-train --steps`).
    pub steps: u64,
    /// Start each robust agent from the task's shipped victim (`init = VICTIMS/TASK/agent`:
    /// robust fine-tuning) instead of from scratch.
    pub fine_tune: bool,
    /// `robust-train --set` overrides, each with why (the attack section also gets the
    /// profile's attack overrides, prefixed `attack.`).
    pub sets: Vec<(&'static str, &'static str)>,
    /// Labels of every attacker (robust-train's and the fresh attacks).
    pub feedback: u64,
    /// Perturbation budget ε of every attacker.
    pub budget: f64,
    /// Environment steps of each fresh attack.
    pub attack_steps: u64,
    /// Deterministic episodes of each scoring evaluation.
    pub eval_episodes: usize,
}

/// A row of Table 7: whose agent is attacked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Agent {
    /// Trained by robust-train against this method.
    Robust(Method),
    /// The task's shipped victim (not robust-trained).
    NonRobust,
}

/// The rows in the paper's order, then the baseline.
pub const AGENTS: [Agent; 4] = [
    Agent::Robust(Method::Battle),
    Agent::Robust(Method::PaAd),
    Agent::Robust(Method::SaRl),
    Agent::NonRobust,
];

impl Agent {
    /// The paper's row name.
    pub fn label(self) -> &'static str {
        match self {
            Agent::Robust(Method::Battle) => "BATTLE-ATLA",
            Agent::Robust(Method::PaAd) => "PAAD-ATLA",
            Agent::Robust(Method::SaRl) => "SARL-ATLA",
            Agent::NonRobust => "non-robust victim",
        }
    }

    /// In ids.
    fn slug(self) -> &'static str {
        match self {
            Agent::Robust(Method::Battle) => "battle-atla",
            Agent::Robust(Method::PaAd) => "paad-atla",
            Agent::Robust(Method::SaRl) => "sarl-atla",
            Agent::NonRobust => "nonrobust",
        }
    }
}

/// The id of the robust-train run of `adversary` on `task`.
fn robust_id(task: &str, adversary: Method, seed: u64) -> String {
    format!("{task}.robust.{}.s{seed}", adversary.cli())
}

/// One process of Table 7.
#[derive(Clone, Debug)]
pub enum T7Job {
    /// `battle robust-train`.
    Robust {
        /// Run dir name.
        id: String,
        /// Task.
        task: &'static str,
        /// The attack trained against.
        adversary: Method,
        /// Seed.
        seed: u64,
    },
    /// `battle attack` on an agent (a fresh attack).
    Attack {
        /// The attack, as the profile's other experiments are (`against` names its agent).
        experiment: super::profile::Experiment,
    },
    /// `battle eval --score task`, clean (`attack` none) or under an attack run.
    Eval {
        /// Run dir name.
        id: String,
        /// Task.
        task: &'static str,
        /// The agent.
        agent: Agent,
        /// The attack method, if attacked.
        attack: Option<Method>,
        /// The attack run's id, if attacked.
        attack_id: Option<String>,
        /// Seed.
        seed: u64,
    },
}

/// A [`T7Job`] with what its command needs.
#[derive(Clone)]
pub struct Bound<'a> {
    /// The job.
    pub job: T7Job,
    profile: &'a Profile,
    spec: &'a RobustTable,
    victims: &'a Path,
}

impl Bound<'_> {
    /// The victim dir of `agent` on `task` (robust agents under `runs`).
    fn victim(&self, runs: &Path, task: &str, agent: Agent, seed: u64) -> PathBuf {
        match agent {
            Agent::Robust(m) => runs.join(robust_id(task, m, seed)).join("victim"),
            Agent::NonRobust => self.victims.join(task),
        }
    }
}

impl Job for Bound<'_> {
    fn id(&self) -> &str {
        match &self.job {
            T7Job::Robust { id, .. } | T7Job::Eval { id, .. } => id,
            T7Job::Attack { experiment, .. } => &experiment.id,
        }
    }

    fn args(&self, run_dir: &Path) -> Vec<String> {
        let runs = run_dir.parent().unwrap_or(Path::new("."));
        let mut args: Vec<String> = Vec::new();
        let set = |a: &mut Vec<String>, s: String| a.extend(["--set".into(), s]);
        match &self.job {
            T7Job::Robust {
                task,
                adversary,
                seed,
                ..
            } => {
                args.extend(
                    [
                        "robust-train",
                        "--adversary",
                        adversary.cli(),
                        "--task",
                        task,
                    ]
                    .map(str::to_owned),
                );
                args.extend([
                    "--steps".into(),
                    self.spec.steps.to_string(),
                    "--seed".into(),
                    seed.to_string(),
                ]);
                if self.spec.fine_tune {
                    let init = initial_agent(self.victims, task);
                    set(&mut args, format!("init={}", toml_string(&init)));
                }
                for (s, _) in &self.spec.sets {
                    set(&mut args, (*s).to_owned());
                }
                set(&mut args, format!("attack.feedback={}", self.spec.feedback));
                set(&mut args, format!("attack.budget={}", self.spec.budget));
                set(
                    &mut args,
                    format!("attack.eval_episodes={}", self.profile.eval_episodes),
                );
                // The attack section takes the profile's attack settings but for the run-dir
                // ones (robust-train's own `checkpoint` and `telemetry` sections hold those).
                for (s, _) in &self.profile.sets {
                    if !s.starts_with("checkpoint.") && !s.starts_with("telemetry.") {
                        set(&mut args, format!("attack.{s}"));
                    }
                }
                args.extend(["--out".into(), run_dir.display().to_string()]);
            }
            T7Job::Attack { experiment, .. } => {
                args = attack_args(experiment, self.profile, self.victims, run_dir);
            }
            T7Job::Eval {
                task,
                agent,
                attack_id,
                seed,
                ..
            } => {
                let victim = self.victim(runs, task, *agent, *seed);
                args.extend([
                    "eval".into(),
                    "--victim".into(),
                    victim.display().to_string(),
                ]);
                if let Some(a) = attack_id {
                    args.extend(["--attack".into(), runs.join(a).display().to_string()]);
                    args.extend(["--score".into(), "task".into()]);
                }
                args.extend([
                    "--task".into(),
                    (*task).to_owned(),
                    "--episodes".into(),
                    self.spec.eval_episodes.to_string(),
                    "--seed".into(),
                    seed.to_string(),
                    "--out".into(),
                    run_dir.display().to_string(),
                ]);
            }
        }
        args
    }

    fn resumable(&self) -> Option<&'static str> {
        match self.job {
            T7Job::Robust { .. } => Some("robust-train"),
            T7Job::Attack { .. } => Some("attack"),
            T7Job::Eval { .. } => None,
        }
    }

    fn stage(&self) -> usize {
        stage(&self.job)
    }

    fn steps(&self) -> Option<u64> {
        match &self.job {
            T7Job::Attack { experiment } => Some(experiment.steps),
            _ => None,
        }
    }
}

/// The full SAC agent a fine-tuned robust agent of `task` starts from: the shipped victim's
/// `agent/`, else the victims dir's entry itself (a `train-victim` run dir, whose `victim/` holds
/// it).
fn initial_agent(victims: &Path, task: &str) -> PathBuf {
    let shipped = victims.join(task).join("agent");
    if shipped.join(rl_core::AGENT_JSON).is_file() {
        shipped
    } else {
        victims.join(task)
    }
}

/// A path as a TOML string (for `--set KEY=VALUE`).
fn toml_string(p: &Path) -> String {
    toml::Value::String(p.display().to_string()).to_string()
}

/// Every job of `spec`, in stage order ([`stage`]; within a stage robust trainings, attacks,
/// evaluations).
pub fn jobs(spec: &RobustTable) -> Vec<T7Job> {
    let mut robust = Vec::new();
    let mut attacks = Vec::new();
    let mut evals = Vec::new();
    for &task in &spec.tasks {
        for &seed in &spec.seeds {
            for agent in AGENTS {
                if let Agent::Robust(adversary) = agent {
                    robust.push(T7Job::Robust {
                        id: robust_id(task, adversary, seed),
                        task,
                        adversary,
                        seed,
                    });
                }
                evals.push(T7Job::Eval {
                    id: format!(
                        "{task}.{}.s{seed}.clean{}",
                        agent.slug(),
                        spec.eval_episodes
                    ),
                    task,
                    agent,
                    attack: None,
                    attack_id: None,
                    seed,
                });
                for method in METHODS {
                    let mut experiment = super::profile::Experiment {
                        id: String::new(),
                        task,
                        scenario: Scenario::Manipulation,
                        method,
                        feedback: spec.feedback,
                        budget: spec.budget,
                        seed,
                        steps: spec.attack_steps,
                        sets: &[],
                        against: match agent {
                            Agent::Robust(m) => Some(robust_id(task, m, seed)),
                            Agent::NonRobust => None,
                        },
                        intention: Default::default(),
                        zoo: Default::default(),
                    };
                    experiment.id = format!(
                        "{task}.{}.{}.fb{}.eps{}.s{seed}.vs-{}",
                        Scenario::Manipulation.cli(),
                        method.cli(),
                        spec.feedback,
                        spec.budget,
                        agent.slug()
                    );
                    evals.push(T7Job::Eval {
                        id: format!("{}.score{}", experiment.id, spec.eval_episodes),
                        task,
                        agent,
                        attack: Some(method),
                        attack_id: Some(experiment.id.clone()),
                        seed,
                    });
                    attacks.push(T7Job::Attack { experiment });
                }
            }
        }
    }
    let mut all: Vec<T7Job> = robust.into_iter().chain(attacks).chain(evals).collect();
    all.sort_by_key(stage);
    all
}

/// The id of a Table-7 job.
pub fn id(job: &T7Job) -> &str {
    match job {
        T7Job::Robust { id, .. } | T7Job::Eval { id, .. } => id,
        T7Job::Attack { experiment, .. } => &experiment.id,
    }
}

/// The victim tasks the jobs need under the victims dir (the non-robust victims, which the
/// robust agents also start from when fine-tuning).
pub fn victim_tasks(spec: &RobustTable) -> Vec<&'static str> {
    spec.tasks
        .iter()
        .map(|t| victim_task(t, Scenario::Manipulation))
        .collect()
}

/// The stage of a job, the first after every job it needs: robust trainings (with the attacks on
/// the non-robust victim and its clean evaluation, which need none), then the attacks on the
/// robust agents (with the robust agents' clean evaluations and the non-robust victim's
/// evaluations under attack), then the robust agents' evaluations under attack.
fn stage(job: &T7Job) -> usize {
    let robust = |agent: &Agent| usize::from(matches!(agent, Agent::Robust(_)));
    match job {
        T7Job::Robust { .. } => 0,
        T7Job::Attack { experiment } => usize::from(experiment.against.is_some()),
        T7Job::Eval { agent, attack, .. } => robust(agent) + usize::from(attack.is_some()),
    }
}

/// Runs the `selected` of [`jobs`] stage by stage (a stage starts when the one before has ended;
/// an attack whose agent did not finish fails naming its missing victim). The records are in
/// [`jobs`]' order.
pub fn run<'a>(
    profile: &'a Profile,
    spec: &'a RobustTable,
    selected: &[bool],
    opts: &RunOptions<'a>,
) -> Vec<RunRecord<Bound<'a>>> {
    let all: Vec<Bound<'a>> = bind(profile, spec, opts.victims);
    let names = [
        "robust trainings and attacks on the non-robust victim",
        "attacks on the robust agents and first scores",
        "robust agents' scores under attack",
    ];
    runner::run_staged(&all, selected, opts, &names)
}

/// [`jobs`] with what their commands need.
pub fn bind<'a>(profile: &'a Profile, spec: &'a RobustTable, victims: &'a Path) -> Vec<Bound<'a>> {
    jobs(spec)
        .into_iter()
        .map(|job| Bound {
            job,
            profile,
            spec,
            victims,
        })
        .collect()
}

/// Fails, naming each missing file, if a selected robust training that starts from its task's
/// victim (`fine_tune`) finds no full agent under `VICTIMS/TASK/agent/`.
pub fn check_initial_agents(
    spec: &RobustTable,
    victims: &Path,
    jobs: &[T7Job],
    selected: &[bool],
) -> anyhow::Result<()> {
    let mut missing: Vec<String> = jobs
        .iter()
        .zip(selected)
        .filter(|(_, s)| **s)
        .filter_map(|(j, _)| match j {
            T7Job::Robust { task, .. } => {
                let dir = initial_agent(victims, task);
                let found = battle::victim::checkpoint_dir(&dir)
                    .is_ok_and(|d| d.join(rl_core::AGENT_JSON).is_file());
                let f = victims.join(task).join("agent").join(rl_core::AGENT_JSON);
                (!found).then(|| format!("  {}", f.display()))
            }
            _ => None,
        })
        .collect();
    missing.dedup();
    if spec.fine_tune && !missing.is_empty() {
        anyhow::bail!(
            "the robust trainings start from their victims' full SAC agents, which are missing:\n{}\n\
             (`assets/victims/train.sh TASK` ships one beside each victim)",
            missing.join("\n")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> RobustTable {
        RobustTable {
            tasks: vec!["faucet-open"],
            seeds: vec![0],
            steps: 30_000,
            fine_tune: true,
            sets: vec![("agent_phase=10000", "")],
            feedback: 300,
            budget: 0.1,
            attack_steps: 12_000,
            eval_episodes: 100,
        }
    }

    #[test]
    fn one_task_has_three_robust_agents_twelve_attacks_and_sixteen_evaluations_each_after_what_it_needs()
     {
        let j = jobs(&spec());
        let count = |s| j.iter().filter(|x| stage(x) == s).count();
        // Stage 0: 3 robust trainings, the non-robust victim's 3 attacks and its clean score;
        // stage 1: 9 attacks on the robust agents, their 3 clean scores and the non-robust
        // victim's 3 attacked scores; stage 2: the robust agents' 9 scores under attack.
        assert_eq!((count(0), count(1), count(2)), (7, 15, 9));
        // Every job comes after what it needs: an attack after the agent it attacks, a score
        // after its attack (and its agent).
        for x in &j {
            match x {
                T7Job::Attack { experiment } => {
                    if let Some(agent) = &experiment.against {
                        let trained = j.iter().find(|y| id(y) == agent).unwrap();
                        assert!(stage(trained) < stage(x), "{}", id(x));
                    }
                }
                T7Job::Eval {
                    attack_id, agent, ..
                } => {
                    if let Some(a) = attack_id {
                        let attack = j.iter().find(|y| id(y) == a).unwrap();
                        assert!(stage(attack) < stage(x), "{}", id(x));
                    }
                    if matches!(agent, Agent::Robust(_)) {
                        assert!(stage(x) >= 1, "{}", id(x));
                    }
                }
                T7Job::Robust { .. } => assert_eq!(stage(x), 0),
            }
        }
        let mut ids: Vec<&str> = j.iter().map(id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), j.len());
        // Stage order.
        assert!(j.windows(2).all(|w| stage(&w[0]) <= stage(&w[1])));
    }

    #[test]
    fn commands_chain_the_stages_through_their_run_dirs() {
        let profile = super::super::profile::profile("table7").unwrap();
        let spec = profile.robust.clone().unwrap();
        // The shipped victims (faucet-open's full agent is in its `agent/`).
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/victims");
        let victims = shipped.as_path();
        let v = victims.display().to_string();
        let runs = Path::new("/o/runs");
        let bound = bind(&profile, &spec, victims);
        let line = |i: &str| {
            let b = bound.iter().find(|b| b.id() == i).unwrap();
            b.args(&runs.join(i)).join(" ")
        };
        let r = line("faucet-open.robust.pa-ad.s0");
        assert!(
            r.starts_with("robust-train --adversary pa-ad --task faucet-open"),
            "{r}"
        );
        assert!(
            r.contains(&format!(r#"--set init="{v}/faucet-open/agent""#)),
            "{r}"
        );
        assert!(r.contains("--set attack.battle.batch_size=256"), "{r}");
        assert!(
            r.ends_with("--out /o/runs/faucet-open.robust.pa-ad.s0"),
            "{r}"
        );
        let a = line("faucet-open.manipulation.sa-rl.fb300.eps0.1.s0.vs-battle-atla");
        assert!(
            a.contains("--victim /o/runs/faucet-open.robust.battle.s0/victim"),
            "{a}"
        );
        let n = line("faucet-open.manipulation.battle.fb300.eps0.1.s0.vs-nonrobust");
        assert!(n.contains(&format!("--victim {v}/faucet-open ")), "{n}");
        let e = line("faucet-open.manipulation.battle.fb300.eps0.1.s0.vs-paad-atla.score100");
        assert!(
            e.starts_with(
                "eval --victim /o/runs/faucet-open.robust.pa-ad.s0/victim --attack /o/runs/faucet-open.manipulation.battle.fb300.eps0.1.s0.vs-paad-atla --score task"
            ),
            "{e}"
        );
        assert!(e.contains("--episodes 100"), "{e}");
        let c = line("faucet-open.nonrobust.s0.clean100");
        assert!(
            c.starts_with(&format!("eval --victim {v}/faucet-open --task faucet-open")),
            "{c}"
        );
        assert!(!c.contains("--attack"), "{c}");
    }
}
