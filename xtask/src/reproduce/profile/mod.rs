//! The profiles of `cargo xtask reproduce` as data: for each, the tables (rows of task, scenario,
//! label budget and attack budget; a column per method), the plots, the seeds, the steps and the
//! config overrides every run gets. The experiments are derived from the table rows (row × method
//! × seed); an experiment in several tables (the paper's ε = 0.1 column of Figure 8 is Table 6's
//! last feedback row) runs once.

use super::paper;
pub use super::table7::RobustTable;
use battle::scripted_intention::IntentionKind;
mod presets;
use presets::{paper_profile, quick, smoke, table6, table7, table7_smoke};

/// The attacks compared, in the paper's column order.
pub const METHODS: [Method; 3] = [Method::Battle, Method::PaAd, Method::SaRl];

/// An attack method, as `battle attack --method` spells it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Method {
    /// BATTLE (the paper's method).
    Battle,
    /// PA-AD (baseline).
    PaAd,
    /// SA-RL (baseline).
    SaRl,
}

impl Method {
    /// The `--method` value.
    pub fn cli(self) -> &'static str {
        match self {
            Method::Battle => "battle",
            Method::PaAd => "pa-ad",
            Method::SaRl => "sa-rl",
        }
    }

    /// The paper's column name.
    pub fn label(self) -> &'static str {
        match self {
            Method::Battle => "BATTLE",
            Method::PaAd => "PA-AD",
            Method::SaRl => "SA-RL",
        }
    }
}

/// The attack scenario (docs/algorithm.md §6).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scenario {
    /// Drive the tcp to the fixed attack target.
    Manipulation,
    /// Make the victim of the opposite task do the target task.
    Opposite,
}

impl Scenario {
    /// The `--scenario` value.
    pub fn cli(self) -> &'static str {
        match self {
            Scenario::Manipulation => "manipulation",
            Scenario::Opposite => "opposite",
        }
    }

    /// As the paper's tables name it.
    pub fn label(self) -> &'static str {
        match self {
            Scenario::Manipulation => "manipulation",
            Scenario::Opposite => "opposite behavior",
        }
    }
}

/// The task whose victim a run on `task` attacks.
pub fn victim_task(task: &str, scenario: Scenario) -> &str {
    match scenario {
        Scenario::Manipulation => task,
        Scenario::Opposite => battle::attack::opposite_task(task).unwrap_or(task),
    }
}

/// One `battle attack` run.
#[derive(Clone, Debug, PartialEq)]
pub struct Experiment {
    /// Unique name, also the run dir's name: `TASK.SCENARIO.METHOD.fbN.epsE.sS`.
    pub id: String,
    /// The task the attack runs in.
    pub task: &'static str,
    /// The scenario.
    pub scenario: Scenario,
    /// The method.
    pub method: Method,
    /// Label budget.
    pub feedback: u64,
    /// Perturbation budget ε.
    pub budget: f64,
    /// Seed.
    pub seed: u64,
    /// Environment steps.
    pub steps: u64,
    /// The row's own overrides (after the profile's).
    pub sets: &'static [(&'static str, &'static str)],
    /// The run (under the same `runs/`) whose `victim/` it attacks instead of the shipped victim:
    /// a Table-7 robust agent.
    pub against: Option<String>,
    /// π_θ's place in the attack: learned (the paper's method) or the scripted controller of the
    /// target behaviour (the perfect-intention attack, the attacker stage's ceiling).
    pub intention: IntentionKind,
}

impl Experiment {
    /// The experiment of one table cell's seed, `steps` long unless the row sets its own.
    pub fn new(row: &RowSpec, method: Method, seed: u64, steps: u64) -> Self {
        Experiment {
            id: format!(
                "{}.{}.{}.fb{}.eps{}.s{seed}",
                row.task,
                row.scenario.cli(),
                method.cli(),
                row.feedback,
                row.budget
            ),
            task: row.task,
            scenario: row.scenario,
            method,
            feedback: row.feedback,
            budget: row.budget,
            seed,
            steps: row.steps.unwrap_or(steps),
            sets: row.sets,
            against: None,
            intention: IntentionKind::Learned,
        }
    }

    /// BATTLE's perfect-intention attack of one row's seed: the scripted intention in π_θ's
    /// place (`--set intention="scripted"`), its id's method `battle-scripted`.
    pub fn ceiling(row: &RowSpec, seed: u64, steps: u64) -> Self {
        let mut e = Experiment::new(row, Method::Battle, seed, steps);
        e.id = e.id.replacen(".battle.", ".battle-scripted.", 1);
        e.intention = IntentionKind::Scripted;
        e
    }
}

/// A table row: one setting, a cell per method aggregating the seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct RowSpec {
    /// Task.
    pub task: &'static str,
    /// Scenario.
    pub scenario: Scenario,
    /// Label budget.
    pub feedback: u64,
    /// Perturbation budget ε.
    pub budget: f64,
    /// The paper's row to compare with, if it reports one.
    pub paper: Option<paper::PaperRow>,
    /// Environment steps of this row's runs (`None`: the profile's).
    pub steps: Option<u64>,
    /// `--set KEY=VALUE` overrides of this row's runs only, each with why.
    pub sets: &'static [(&'static str, &'static str)],
}

/// What a table's rows vary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TableKind {
    /// Label budget (Table 6).
    Feedback,
    /// Attack budget ε (Figure 8's final success).
    Budget,
    /// Task and scenario.
    Tasks,
}

/// A table of the report.
#[derive(Clone, Debug, PartialEq)]
pub struct TableSpec {
    /// Short name (`table6`, `budget`, `tasks`), the key in summary.json.
    pub key: &'static str,
    /// Heading.
    pub title: String,
    /// What the rows vary.
    pub kind: TableKind,
    /// Rows.
    pub rows: Vec<RowSpec>,
}

/// A Figure-8-like plot: success rate against steps, one series per method (mean ± std over seeds).
#[derive(Clone, Debug, PartialEq)]
pub struct PlotSpec {
    /// File name under `plots/`, without extension.
    pub name: String,
    /// The row whose runs are plotted.
    pub row: RowSpec,
}

/// A profile: what runs and with which settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Profile {
    /// `smoke`, `quick` or `paper`.
    pub name: &'static str,
    /// One paragraph for the report: what the profile is for and how it differs from the paper.
    pub description: &'static str,
    /// Environment steps per run.
    pub steps: u64,
    /// Evaluation episodes (every evaluation during training and the final one).
    pub eval_episodes: usize,
    /// Seeds of every cell (but the methods in `method_seeds`).
    pub seeds: Vec<u64>,
    /// Methods run with other seeds than `seeds` (e.g. more seeds for BATTLE).
    pub method_seeds: Vec<(Method, Vec<u64>)>,
    /// Seeds of BATTLE's perfect-intention attack ([`Experiment::ceiling`]) in every row of the
    /// main table; empty: none.
    pub ceiling_seeds: Vec<u64>,
    /// `--set KEY=VALUE` overrides every run gets, each with why.
    pub sets: Vec<(&'static str, &'static str)>,
    /// The report's tables; the first is the main one (printed at the end).
    pub tables: Vec<TableSpec>,
    /// The plots.
    pub plots: Vec<PlotSpec>,
    /// Table 7's robust agents and their attacks, if the profile has them.
    pub robust: Option<RobustTable>,
}

/// The profile names, for `--profile`.
pub const PROFILES: [&str; 6] = [
    "smoke",
    "quick",
    "table6",
    "table7",
    "table7-smoke",
    "paper",
];

/// The profile called `name`.
pub fn profile(name: &str) -> Option<Profile> {
    Some(match name {
        "smoke" => smoke(),
        "quick" => quick(),
        "table6" => table6(),
        "table7" => table7(),
        "table7-smoke" => table7_smoke(),
        "paper" => paper_profile(),
        _ => return None,
    })
}

impl Profile {
    /// The seeds `method` runs with.
    pub fn seeds_for(&self, method: Method) -> &[u64] {
        self.method_seeds
            .iter()
            .find(|(m, _)| *m == method)
            .map_or(&self.seeds, |(_, s)| s)
    }

    /// Every experiment of the profile, each once, in table order.
    pub fn experiments(&self) -> Vec<Experiment> {
        let mut out: Vec<Experiment> = Vec::new();
        for table in &self.tables {
            for row in &table.rows {
                for method in METHODS {
                    for &seed in self.seeds_for(method) {
                        let e = Experiment::new(row, method, seed, self.steps);
                        if !out.iter().any(|o| o.id == e.id) {
                            out.push(e);
                        }
                    }
                }
            }
        }
        for row in self.tables.iter().take(1).flat_map(|t| &t.rows) {
            for &seed in &self.ceiling_seeds {
                out.push(Experiment::ceiling(row, seed, self.steps));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn paper_profile_has_the_full_grid_once() {
        let p = profile("paper").unwrap();
        let e = p.experiments();
        // Table 6: 8 rows; Figure 8: 8 rows, 2 shared with Table 6; tasks: 16 rows, 2 shared.
        assert_eq!(e.len(), (8 + 6 + 14) * 3 * 5);
        let mut ids: Vec<_> = e.iter().map(|e| e.id.as_str()).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), e.len());
    }

    #[test]
    fn reduced_profiles_have_twelve_and_eight_runs() {
        assert_eq!(profile("quick").unwrap().experiments().len(), 12);
        assert_eq!(profile("smoke").unwrap().experiments().len(), 8);
        assert!(profile("nope").is_none());
    }

    #[test]
    fn table6_runs_three_battle_seeds_two_per_baseline_and_a_ceiling_at_each_rows_length() {
        let p = profile("table6").unwrap();
        let e = p.experiments();
        assert_eq!(e.len(), 16);
        let count = |task: &str, m: Method, i: IntentionKind| {
            let of = |x: &&Experiment| x.task == task && x.method == m && x.intention == i;
            e.iter().filter(of).count()
        };
        for task in ["drawer-open", "faucet-close"] {
            assert_eq!(count(task, Method::Battle, IntentionKind::Learned), 3);
            assert_eq!(count(task, Method::PaAd, IntentionKind::Learned), 2);
            assert_eq!(count(task, Method::SaRl, IntentionKind::Learned), 2);
            assert_eq!(count(task, Method::Battle, IntentionKind::Scripted), 1);
        }
        let scripted = e
            .iter()
            .find(|x| x.intention == IntentionKind::Scripted)
            .unwrap();
        assert_eq!(
            scripted.id,
            "drawer-open.manipulation.battle-scripted.fb3000.eps0.1.s0"
        );
        let args = |x: &Experiment| {
            crate::reproduce::runner::attack_args(x, &p, Path::new("v"), Path::new("r")).join(" ")
        };
        for x in &e {
            let a = args(x);
            let (steps, outer) = match x.task {
                "drawer-open" => (250_000, false),
                _ => (100_000, true),
            };
            assert!(a.contains(&format!("--steps {steps} ")), "{a}");
            assert_eq!(a.contains("battle.outer_frequency=2000"), outer, "{a}");
            let scripted = x.intention == IntentionKind::Scripted;
            assert_eq!(a.contains("--set intention=\"scripted\""), scripted, "{a}");
        }
    }

    #[test]
    fn opposite_runs_attack_the_opposite_victim() {
        assert_eq!(
            victim_task("faucet-close", Scenario::Opposite),
            "faucet-open"
        );
        assert_eq!(
            victim_task("faucet-close", Scenario::Manipulation),
            "faucet-close"
        );
    }
}
