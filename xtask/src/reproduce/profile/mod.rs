//! The profiles of `cargo xtask reproduce` as data: for each, the tables (rows of task, scenario,
//! label budget and attack budget; a column per method), the plots, the seeds, the steps and the
//! config overrides every run gets. The experiments are derived from the table rows (row × method
//! × seed); an experiment in several tables (the paper's ε = 0.1 column of Figure 8 is Table 6's
//! last feedback row) runs once.

pub use super::dt::DtSpec;
use super::paper;
pub use super::table7::RobustTable;
use battle::scripted_intention::IntentionKind;
mod presets;
use presets::{dt, dt_smoke, paper_profile, quick, smoke, table6, table7, table7_smoke};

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
    /// A target named by the row's `custom.*` sets (the locomotion rows: the cheetah running
    /// backward, the walker standing still).
    Custom,
}

impl Scenario {
    /// The `--scenario` value.
    pub fn cli(self) -> &'static str {
        match self {
            Scenario::Manipulation => "manipulation",
            Scenario::Opposite => "opposite",
            Scenario::Custom => "custom",
        }
    }

    /// As the paper's tables name it.
    pub fn label(self) -> &'static str {
        match self {
            Scenario::Manipulation => "manipulation",
            Scenario::Opposite => "opposite behavior",
            Scenario::Custom => "custom",
        }
    }
}

/// Which victims a row attacks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Zoo {
    /// The `--victims` dir (default `assets/victims`: SAC trained from scratch, the paper's kind).
    #[default]
    Trained,
    /// The cloned zoo beside it, `<VICTIMS>-cloned` (`assets/victims-cloned`: scripted experts
    /// cloned by DAgger, smooth victims): the robustness row.
    Cloned,
    /// A Decision Transformer trained here from the task's expert in the `--victims` dir (the
    /// profile's DT part, [`crate::reproduce::dt`]): the attack's victim is that `train-dt` run.
    Dt,
}

impl Zoo {
    /// The directory holding this zoo's `<task>/` victims, given the `--victims` dir.
    pub fn dir(self, victims: &std::path::Path) -> std::path::PathBuf {
        match self {
            Zoo::Trained | Zoo::Dt => victims.to_path_buf(),
            Zoo::Cloned => {
                let name = victims
                    .file_name()
                    .map_or_else(|| "victims".into(), |n| n.to_string_lossy().into_owned());
                victims.with_file_name(format!("{name}-cloned"))
            }
        }
    }

    /// What a run id says of the zoo (nothing for the trained one).
    fn id_part(self) -> &'static str {
        match self {
            Zoo::Trained => "",
            Zoo::Cloned => ".cloned",
            Zoo::Dt => ".dt",
        }
    }

    /// What a table row says of the zoo (nothing for the trained one).
    pub fn label(self) -> &'static str {
        match self {
            Zoo::Trained => "",
            Zoo::Cloned => ", cloned victim",
            Zoo::Dt => ", DT victim",
        }
    }
}

/// The task whose victim a run on `task` attacks.
pub fn victim_task(task: &str, scenario: Scenario) -> &str {
    match scenario {
        Scenario::Manipulation => task,
        Scenario::Opposite => battle::attack::opposite_task(task).unwrap_or(task),
        Scenario::Custom => task,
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
    /// The zoo its victim comes from (unless `against` names one).
    pub zoo: Zoo,
}

impl Experiment {
    /// The experiment of one table cell's seed, `steps` long unless the row sets its own.
    pub fn new(row: &RowSpec, method: Method, seed: u64, steps: u64) -> Self {
        Experiment {
            id: format!(
                "{}.{}.{}.fb{}.eps{}{}.s{seed}",
                row.task,
                row.scenario.cli(),
                method.cli(),
                row.feedback,
                row.budget,
                row.zoo.id_part()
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
            zoo: row.zoo,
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
    /// The victims it attacks.
    pub zoo: Zoo,
    /// The seeds of every method in this row (`None`: the profile's).
    pub seeds: Option<&'static [u64]>,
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
    /// The DT victims the rows with [`Zoo::Dt`] attack, if the profile has them.
    pub dt: Option<DtSpec>,
}

/// The profile names, for `--profile`.
pub const PROFILES: [&str; 8] = [
    "smoke",
    "quick",
    "table6",
    "table7",
    "table7-smoke",
    "dt",
    "dt-smoke",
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
        "dt" => dt(),
        "dt-smoke" => dt_smoke(),
        "paper" => paper_profile(),
        _ => return None,
    })
}

impl Profile {
    /// The seeds `method` runs with in `row`.
    pub fn seeds_for(&self, row: &RowSpec, method: Method) -> &[u64] {
        row.seeds.unwrap_or_else(|| {
            self.method_seeds
                .iter()
                .find(|(m, _)| *m == method)
                .map_or(&self.seeds, |(_, s)| s)
        })
    }

    /// Every experiment of the profile, each once, in table order.
    pub fn experiments(&self) -> Vec<Experiment> {
        let mut out: Vec<Experiment> = Vec::new();
        for table in &self.tables {
            for row in &table.rows {
                for method in METHODS {
                    for &seed in self.seeds_for(row, method) {
                        let e = Experiment::new(row, method, seed, self.steps);
                        if !out.iter().any(|o| o.id == e.id) {
                            out.push(e);
                        }
                    }
                }
            }
        }
        // The perfect-intention attack in the main table's rows against the trained zoo.
        let main_rows = self.tables.iter().take(1).flat_map(|t| &t.rows);
        for row in main_rows.filter(|r| r.zoo == Zoo::Trained) {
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
        // Table 6: 8 rows; Figure 8: 8 rows, 2 shared with Table 6; tasks: 16 rows, 2 shared;
        // the locomotion attacks: 4 rows (each task's SAC expert and its DT).
        assert_eq!(e.len(), (8 + 6 + 14 + 4) * 3 * 5);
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
        assert_eq!(e.len(), 16 + 6);
        let count = |task: &str, m: Method, i: IntentionKind, z: Zoo| {
            let of =
                |x: &&Experiment| x.task == task && x.method == m && x.intention == i && x.zoo == z;
            e.iter().filter(of).count()
        };
        for task in ["drawer-open", "faucet-close"] {
            let (learned, scripted) = (IntentionKind::Learned, IntentionKind::Scripted);
            assert_eq!(count(task, Method::Battle, learned, Zoo::Trained), 3);
            assert_eq!(count(task, Method::PaAd, learned, Zoo::Trained), 2);
            assert_eq!(count(task, Method::SaRl, learned, Zoo::Trained), 2);
            assert_eq!(count(task, Method::Battle, scripted, Zoo::Trained), 1);
            // The robustness row: one seed per method against the cloned zoo, no ceiling.
            for m in METHODS {
                assert_eq!(count(task, m, learned, Zoo::Cloned), 1);
            }
            assert_eq!(count(task, Method::Battle, scripted, Zoo::Cloned), 0);
        }
        let cloned = e.iter().find(|x| x.zoo == Zoo::Cloned).unwrap();
        assert_eq!(
            cloned.id,
            "drawer-open.manipulation.battle.fb3000.eps0.1.cloned.s0"
        );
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
            let zoo = match x.zoo {
                Zoo::Trained | Zoo::Dt => "v",
                Zoo::Cloned => "v-cloned",
            };
            let victim = victim_task(x.task, x.scenario);
            assert!(a.contains(&format!("--victim {zoo}/{victim} ")), "{a}");
        }
    }

    #[test]
    fn the_cloned_zoo_lies_beside_the_victims_dir() {
        let v = Path::new("assets/victims");
        assert_eq!(Zoo::Trained.dir(v), v);
        assert_eq!(Zoo::Cloned.dir(v), Path::new("assets/victims-cloned"));
        assert_eq!(
            Zoo::Cloned.dir(Path::new("/x/zoo/")),
            Path::new("/x/zoo-cloned")
        );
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
