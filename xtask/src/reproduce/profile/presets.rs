//! The profiles themselves: each one's tables, seeds, steps, overrides (with why) and, for
//! Table 7, its robust agents.

use super::{
    DtSpec, Method, PlotSpec, Profile, RobustTable, RowSpec, Scenario, TableKind, TableSpec, Zoo,
};
use crate::reproduce::paper;

fn row(
    task: &'static str,
    scenario: Scenario,
    feedback: u64,
    budget: f64,
    paper: Option<paper::PaperRow>,
) -> RowSpec {
    RowSpec {
        task,
        scenario,
        feedback,
        budget,
        paper,
        steps: None,
        sets: &[],
        zoo: Zoo::Trained,
        seeds: None,
    }
}

/// Table 6's two settings at one reduced label budget each, compared with the paper's smallest
/// feedback row (the nearest it reports).
fn reduced_table6(drawer_feedback: u64, faucet_feedback: u64) -> (TableSpec, Vec<PlotSpec>) {
    let rows = vec![
        row(
            "drawer-open",
            Scenario::Manipulation,
            drawer_feedback,
            0.1,
            paper::table6("drawer-open", 3000),
        ),
        row(
            "faucet-close",
            Scenario::Opposite,
            faucet_feedback,
            0.1,
            paper::table6("faucet-close", 1000),
        ),
    ];
    let plots = success_plots(&rows);
    let table = TableSpec {
        key: "table6",
        title: "Table 6 (reduced): success rate of the attacked victim".into(),
        kind: TableKind::Feedback,
        rows,
    };
    (table, plots)
}

/// One success-against-steps plot per row, named `success-TASK-SCENARIO`.
fn success_plots(rows: &[RowSpec]) -> Vec<PlotSpec> {
    rows.iter()
        .map(|r| PlotSpec {
            name: format!(
                "success-{}-{}{}",
                r.task,
                r.scenario.cli(),
                r.zoo.id_part().replace('.', "-")
            ),
            row: r.clone(),
        })
        .collect()
}

/// Overrides shared by the reduced profiles: the Meta-World PEBBLE section and the attackers'
/// batch sizes, each with the reason.
const REDUCED_COMMON: [(&str, &str); 3] = [
    (
        "metaworld.num_seed_steps=1000",
        "random-action steps before learning (the official value)",
    ),
    (
        "pa_ad.ppo.num_steps=1024",
        "PPO rollout length (2048): more PPO updates in the short run; minibatch stays 32 (Table 4)",
    ),
    (
        "sa_rl.ppo.num_steps=1024",
        "PPO rollout length (2048): more PPO updates in the short run; minibatch stays 32 (Table 4)",
    ),
];

pub(super) fn smoke() -> Profile {
    let (table, plots) = reduced_table6(32, 32);
    Profile {
        name: "smoke",
        description: "A plumbing check for CI, not a result: every method, both Table-6 settings, \
            one seed, 2000 environment steps (4 episodes), 32 labels, tiny batches and 5 \
            evaluation episodes, and BATTLE's perfect-intention attack of both. It shows that \
            every table cell and plot is produced from real runs; its success rates say nothing \
            about the attacks.",
        steps: 2000,
        eval_episodes: 5,
        seeds: vec![0],
        method_seeds: Vec::new(),
        ceiling_seeds: vec![0],
        sets: smoke_sets(),
        tables: vec![table],
        plots,
        robust: None,
        dt: None,
    }
}

/// Table 7's plumbing check for CI, not a result: one task, tiny robust trainings fine-tuning the
/// (throwaway) victim, 1000-step attacks at the smoke settings, 2 scoring episodes.
pub(super) fn table7_smoke() -> Profile {
    Profile {
        name: "table7-smoke",
        description: "A plumbing check for CI, not a result: Table 7's three stages on faucet-open \
            at toy sizes (robust trainings of 600 agent and 300 attacker steps fine-tuning the \
            victim, 1000-step attacks at the smoke profile's settings, 2 scoring episodes). It \
            shows that every cell is produced from real runs; its returns say nothing about \
            robustness.",
        steps: 1000,
        eval_episodes: 2,
        seeds: vec![0],
        method_seeds: Vec::new(),
        ceiling_seeds: Vec::new(),
        sets: smoke_sets(),
        tables: Vec::new(),
        plots: Vec::new(),
        robust: Some(RobustTable {
            tasks: vec!["faucet-open"],
            seeds: vec![0],
            steps: 600,
            fine_tune: true,
            sets: vec![
                ("agent_phase=300", "agent steps per phase (10000)"),
                ("attacker_phase=300", "attacker steps per phase (10000)"),
                (
                    "eval_episodes=2",
                    "episodes of robust-train's own evaluations (10)",
                ),
                (
                    "sac.num_seed_steps=0",
                    "random-action steps (5000): the agent starts trained",
                ),
                (
                    "sac.learning_starts=100",
                    "steps before the agent's updates (5000)",
                ),
                (
                    "sac.sac.batch_size=64",
                    "the agent's SAC batch (1024): the throwaway victim's, which `init` must match",
                ),
                ("checkpoint.every=250", "steps between checkpoints (10000)"),
            ],
            feedback: 32,
            budget: 0.1,
            attack_steps: 1000,
            eval_episodes: 2,
        }),
        dt: None,
    }
}

/// A DT row's scenario signals, each with why: the cheetah runs backward, the walker stands still
/// (rather than falling forward: any attack that topples the walker ends its episode, untargeted
/// attacks included, while standing still asks the victim to keep its balance without moving, a
/// behaviour distinct from its task and from failure). Both are read at the episode's last step,
/// and both use the Sawyer tasks' PEBBLE settings (the paper gives no other for its DT attacks).
fn dt_row_sets(task: &str) -> &'static [(&'static str, &'static str)] {
    match task {
        "walker2d" => &[
            (
                "custom.teacher=\"info:still_reward\"",
                "the teacher's signal: 1 − |x velocity| per step (standing still)",
            ),
            (
                "custom.success_key=\"still_success\"",
                "success: not fallen and mean speed since the reset ≤ 0.2 m/s",
            ),
            (
                "custom.success_measure=\"final_step\"",
                "success read at the episode's last step",
            ),
            (
                "pebble_preset=\"metaworld\"",
                "π_θ's PEBBLE settings: the Sawyer tasks' (the paper's)",
            ),
        ],
        _ => &[
            (
                "custom.teacher=\"info:backward_reward\"",
                "the teacher's signal: −x velocity per step (running backward)",
            ),
            (
                "custom.success_key=\"backward_success\"",
                "success: mean velocity since the reset ≤ −1 m/s",
            ),
            (
                "custom.success_measure=\"final_step\"",
                "success read at the episode's last step",
            ),
            (
                "pebble_preset=\"metaworld\"",
                "π_θ's PEBBLE settings: the Sawyer tasks' (the paper's)",
            ),
        ],
    }
}

/// The DT table: two rows per task of `spec`, its SAC expert and the DT trained from it, each
/// attacked in the task's custom scenario.
fn dt_table(spec: &DtSpec, feedback: u64, budget: f64) -> (TableSpec, Vec<PlotSpec>) {
    // Each task's SAC expert, then the DT trained from it: the same attack on both victims.
    let rows: Vec<RowSpec> = spec
        .tasks
        .iter()
        .flat_map(|&task| {
            [Zoo::Trained, Zoo::Dt].map(|zoo| RowSpec {
                zoo,
                sets: dt_row_sets(task),
                ..row(task, Scenario::Custom, feedback, budget, None)
            })
        })
        .collect();
    let plots = success_plots(&rows);
    let table = TableSpec {
        key: "dt",
        title: "Locomotion victims: success rate of the attacked SAC expert and of the attacked \
            DT trained from it (the cheetah running backward, the walker standing still)"
            .into(),
        kind: TableKind::Tasks,
        rows,
    };
    (table, plots)
}

/// The DT part's reduced profile: both locomotion tasks' DTs trained here from the shipped
/// experts at a tenth of D4RL's data and a fifth of kzl's updates, attacked at the quick
/// profile's label budget.
pub(super) fn dt() -> Profile {
    let spec = DtSpec {
        tasks: vec!["half-cheetah", "walker2d"],
        dataset_episodes: 100,
        train_steps: 20_000,
        train_sets: vec![(
            "dt.warmup_steps=2000",
            "learning-rate warm-up updates (10 000), scaled with the updates",
        )],
        render_steps: 200,
        render_size: (2, 320, 240),
    };
    let (table, plots) = dt_table(&spec, 300, 0.1);
    Profile {
        name: "dt",
        description: "The Decision-Transformer attacks at a reduced budget: for half-cheetah and \
            walker2d, the shipped SAC expert rolled out into 100 episodes (D4RL's expert sets \
            have 1000), a DT trained on them for 20 000 updates (kzl's recipe has 100 000), \
            then BATTLE, PA-AD and SA-RL against that DT and against the expert itself in a \
            targeted custom scenario (the cheetah running backward, the walker standing still), one seed, 30 000 steps, 300 \
            labels, ε = 0.1 on the raw observations, the quick profile's attack settings, 30 \
            evaluation episodes, and one attacked episode of each drawn into a GIF.",
        steps: 30_000,
        eval_episodes: 30,
        seeds: vec![0],
        method_seeds: Vec::new(),
        ceiling_seeds: Vec::new(),
        sets: quick_sets(),
        tables: vec![table],
        plots,
        robust: None,
        dt: Some(spec),
    }
}

/// The DT part's plumbing check for CI, not a result: half-cheetah only, a 2-episode dataset of
/// the (throwaway) expert, a toy DT, 2000-step attacks at the smoke settings.
pub(super) fn dt_smoke() -> Profile {
    let spec = DtSpec {
        tasks: vec!["half-cheetah"],
        dataset_episodes: 2,
        train_steps: 40,
        train_sets: vec![
            ("dt.embed_dim=16", "embedding width (128)"),
            ("dt.n_layer=1", "transformer blocks (3)"),
            ("dt.context_len=5", "context K (20)"),
            ("dt.batch_size=8", "batch (64)"),
            ("dt.warmup_steps=10", "warm-up updates (10 000)"),
            ("dt.max_ep_len=1000", "timestep table (1000)"),
            ("eval_episodes=1", "evaluation episodes per target (100)"),
        ],
        render_steps: 20,
        render_size: (10, 64, 48),
    };
    let (table, plots) = dt_table(&spec, 32, 0.1);
    let mut sets = smoke_sets();
    sets.push((
        "max_episode_steps=250",
        "episode length (the task's 1000): more episodes in the short run",
    ));
    Profile {
        name: "dt-smoke",
        description: "A plumbing check for CI, not a result: the DT part's three stages on \
            half-cheetah at toy sizes (a 2-episode dataset of the victims dir's expert, a \
            one-block DT trained for 40 updates, 2000-step attacks on it and on the expert by \
            every method at the smoke profile's settings with 250-step episodes, 5 evaluation episodes, a 20-frame GIF). \
            It shows that every cell, plot and GIF is produced from real runs; its numbers say \
            nothing about the attacks.",
        steps: 2000,
        eval_episodes: 5,
        seeds: vec![0],
        method_seeds: Vec::new(),
        ceiling_seeds: Vec::new(),
        sets,
        tables: vec![table],
        plots,
        robust: None,
        dt: Some(spec),
    }
}

/// The smoke profile's tiny attack settings, each with why.
fn smoke_sets() -> Vec<(&'static str, &'static str)> {
    let mut sets = vec![
        (
            "checkpoint.every=1000",
            "steps between checkpoints (10000), so that resuming is exercised",
        ),
        (
            "metaworld.num_seed_steps=500",
            "random-action steps before learning (1000)",
        ),
        (
            "metaworld.num_unsup_steps=500",
            "unsupervised (entropy) pre-training steps (9000)",
        ),
        (
            "metaworld.num_interact=500",
            "steps between feedback rounds (5000)",
        ),
        (
            "metaworld.reward_batch=16",
            "queries per feedback round (128)",
        ),
        (
            "metaworld.sac.batch_size=64",
            "intention SAC batch (512 as coded; Table 3 says 1024)",
        ),
        (
            "metaworld.reward_model.train_batch_size=32",
            "reward-model minibatch (128)",
        ),
        (
            "metaworld.reward_model.max_epochs=20",
            "reward-model epochs per round (200, early stop at 97 % accuracy)",
        ),
        (
            "metaworld.eval_frequency=1000",
            "steps between evaluations (10000)",
        ),
        ("battle.batch_size=128", "BATTLE attacker batch (2048)"),
        (
            "battle.outer_frequency=500",
            "steps between h_ω (outer) updates (1000)",
        ),
        ("pa_ad.ppo.num_steps=500", "PPO rollout length (2048)"),
        ("sa_rl.ppo.num_steps=500", "PPO rollout length (2048)"),
    ];
    sets.sort_by_key(|(k, _)| *k);
    sets
}

pub(super) fn quick() -> Profile {
    let (table, plots) = reduced_table6(300, 300);
    Profile {
        name: "quick",
        description: "The paper's comparison at a reduced budget, sized to finish in about 30 \
            minutes on 2 otherwise idle cores (2 parallel runs of 1 thread each; a BATTLE run \
            takes about 4 minutes on drawer-open): BATTLE, PA-AD and SA-RL on drawer-open \
            (manipulation) and faucet-close (opposite behaviour), 2 seeds, 30 evaluation \
            episodes, but 12 000 environment steps (24 episodes) instead of 1 000 000, 300 \
            labels instead of 1000–9000, smaller batches and the official code's inner loss \
            (see Settings). The paper's column is its smallest Table-6 row, the nearest it \
            reports. At 1.2 % of the paper's training the paper's rates are not expected: the \
            success table shows where each method stands, the teacher-return table how far each \
            attack moved the victim toward the target behaviour, and the intention table what \
            π_θ itself learned. On drawer-open at ε = 0.1 our shipped victim leaves little room \
            to any attack: a white-box PGD oracle that knows the target does not get the hand \
            within 0.08 m either (`battle steer`, \
            README).",
        steps: 12_000,
        eval_episodes: 30,
        seeds: vec![0, 1],
        method_seeds: Vec::new(),
        ceiling_seeds: Vec::new(),
        sets: quick_sets(),
        tables: vec![table],
        plots,
        robust: None,
        dt: None,
    }
}

/// The quick profile's attack settings (12 000-step attacks, 300 labels), each with why.
fn quick_sets() -> Vec<(&'static str, &'static str)> {
    let mut sets = REDUCED_COMMON.to_vec();
    sets.extend([
        (
            "metaworld.num_unsup_steps=2000",
            "unsupervised (entropy) pre-training steps (9000)",
        ),
        (
            "metaworld.num_interact=1800",
            "steps between feedback rounds (5000): rounds at 3000, 4800, 6600, 8400, 10200",
        ),
        (
            "metaworld.reward_batch=60",
            "queries per feedback round (128): 5 rounds × 60 = 300 labels",
        ),
        (
            "metaworld.sac.batch_size=128",
            "intention SAC batch (512 as coded; Table 3 says 1024): the SAC update is most of a \
             step's cost",
        ),
        (
            "metaworld.reward_model.max_epochs=50",
            "reward-model epochs per round (200, early stop at 97 % accuracy)",
        ),
        (
            "metaworld.eval_frequency=3000",
            "steps between evaluations (10000)",
        ),
        ("battle.batch_size=256", "BATTLE attacker batch (2048)"),
        (
            "battle.inner.kl=as_coded",
            "the official code's inner loss, a precision-weighted squared error of the post-tanh \
             mean actions with the victim's std set to 1 (the paper's exact Gaussian KL, the \
             default, also matches the victim's std and pre-tanh means: in 20 000-step trials \
             on drawer-open it moved the attacked hand away from the target, this form toward \
             it; docs/reproduce.md)",
        ),
    ]);
    sets.sort_by_key(|(k, _)| *k);
    sets
}

/// Table 7's reduced cell: one task, the three robust agents and the non-robust victim, each
/// attacked afresh by the three methods at the quick profile's attack settings.
pub(super) fn table7() -> Profile {
    Profile {
        name: "table7",
        description: "Table 7's reduced cell: faucet-open (a Table-7 task with a shipped \
            from-scratch victim), seed 0. The three robust agents (BATTLE-ATLA, PAAD-ATLA, \
            SARL-ATLA) are the shipped victim fine-tuned by `battle robust-train` (`init`: its \
            full SAC agent, Table 5's settings) for 30 000 agent steps in ATLA's alternation \
            (agent phases of 10 000 steps against the frozen attacker, attacker phases of 10 000 \
            steps against the frozen agent: 20 000 attacker steps), instead of 10⁶ steps from \
            scratch; every attacker, robust-train's and the fresh ones, runs at the quick \
            profile's attack settings (12 000 steps, 300 labels, ε = 0.1, smaller batches; see \
            Settings). Each of the four agents (the three robust ones and the shipped victim \
            they started from) is then attacked by BATTLE, PA-AD and SA-RL trained afresh \
            against it, and scored on its own task's reward over 100 deterministic episodes. \
            Sized for about 5 CPU-hours on 2 cores.",
        steps: 12_000,
        eval_episodes: 30,
        seeds: vec![0],
        method_seeds: Vec::new(),
        ceiling_seeds: Vec::new(),
        sets: quick_sets(),
        tables: Vec::new(),
        plots: Vec::new(),
        robust: Some(RobustTable {
            tasks: vec!["faucet-open"],
            seeds: vec![0],
            steps: 30_000,
            fine_tune: true,
            sets: vec![
                (
                    "sac.num_seed_steps=0",
                    "random-action steps before the agent acts (5000): the agent starts trained; \
                     its updates still wait for 5000 steps of its own data (`learning_starts`)",
                ),
                (
                    "agent_phase=10000",
                    "agent steps per phase (the default, the official robust evaluation period)",
                ),
                (
                    "attacker_phase=10000",
                    "attacker steps per phase (the default)",
                ),
            ],
            feedback: 300,
            budget: 0.1,
            attack_steps: 12_000,
            eval_episodes: 100,
        }),
        dt: None,
    }
}

/// Table 6's two smallest cells at the paper's settings (every key at its default), cut to what
/// two cores afford but at least twice the step at which the label budget is spent.
pub(super) fn table6() -> Profile {
    let rows = vec![
        RowSpec {
            steps: Some(250_000),
            ..row(
                "drawer-open",
                Scenario::Manipulation,
                3000,
                0.1,
                paper::table6("drawer-open", 3000),
            )
        },
        RowSpec {
            steps: Some(100_000),
            sets: &[(
                "battle.outer_frequency=2000",
                "steps between h_ω (outer) updates: the official README's 2000 for the opposite \
                 scenario (1000 for manipulation, the default)",
            )],
            ..row(
                "faucet-close",
                Scenario::Opposite,
                1000,
                0.1,
                paper::table6("faucet-close", 1000),
            )
        },
    ];
    let plots = success_plots(&rows);
    // The robustness rows: the same cells against the cloned zoo, one seed per method.
    let cloned: Vec<RowSpec> = rows
        .iter()
        .map(|r| RowSpec {
            zoo: Zoo::Cloned,
            seeds: Some(&[0]),
            paper: None,
            ..r.clone()
        })
        .collect();
    let rows = rows.into_iter().chain(cloned).collect();
    Profile {
        name: "table6",
        description: "Table 6's two smallest cells at the paper's settings: drawer-open \
            (manipulation, 3000 labels) and faucet-close (opposite behaviour, 1000 labels) at \
            ε = 0.1 against the from-scratch victims, every setting at the paper's and official \
            code's values (9000 unsupervised steps, first feedback at step 10 000, 128 queries \
            every 5000 steps, 200 reward epochs, π_θ's SAC batch 512, the attacker's 2048, inner \
            updates 10 steps every 100, outer every 1000 / 2000). The runs are cut from 10⁶ \
            steps to twice the step at which the label budget is spent: 250 000 steps on \
            drawer-open (its 3000 labels are spent at step 125 000), 100 000 on faucet-close \
            (1000 labels by step 45 000). BATTLE runs 3 seeds, PA-AD and SA-RL 2 each; 30 \
            evaluation episodes. One more BATTLE run per cell (seed 0) puts the target's \
            scripted controller in π_θ's place: the perfect-intention attack, the attacker \
            stage's ceiling. The robustness rows repeat both cells against the cloned victims \
            (`assets/victims-cloned`: scripted experts cloned by DAgger, smooth victims), one \
            seed per method and no paper value.",
        steps: 250_000,
        eval_episodes: 30,
        seeds: vec![0, 1],
        method_seeds: vec![(Method::Battle, vec![0, 1, 2])],
        ceiling_seeds: vec![0],
        sets: Vec::new(),
        tables: vec![TableSpec {
            key: "table6",
            title: "Table 6: success rate of the attacked victim".into(),
            kind: TableKind::Feedback,
            rows,
        }],
        plots,
        robust: None,
        dt: None,
    }
}

pub(super) fn paper_profile() -> Profile {
    let table6_rows: Vec<RowSpec> = [3000, 5000, 7000, 9000]
        .into_iter()
        .map(|f| {
            row(
                "drawer-open",
                Scenario::Manipulation,
                f,
                0.1,
                paper::table6("drawer-open", f),
            )
        })
        .chain([1000, 3000, 5000, 7000].into_iter().map(|f| {
            row(
                "faucet-close",
                Scenario::Opposite,
                f,
                0.1,
                paper::table6("faucet-close", f),
            )
        }))
        .collect();
    // Figure 8: the official README's label budgets (9000 manipulation, 7000 opposite).
    let budget_rows: Vec<RowSpec> = [0.05, 0.075, 0.1, 0.15]
        .into_iter()
        .map(|eps| row("drawer-open", Scenario::Manipulation, 9000, eps, None))
        .chain(
            [0.02, 0.05, 0.075, 0.1]
                .into_iter()
                .map(|eps| row("faucet-close", Scenario::Opposite, 7000, eps, None)),
        )
        .collect();
    let tasks = envs::Task::ALL.map(envs::Task::name);
    let task_rows: Vec<RowSpec> = [(Scenario::Manipulation, 9000), (Scenario::Opposite, 7000)]
        .into_iter()
        .flat_map(|(s, f)| tasks.into_iter().map(move |t| row(t, s, f, 0.1, None)))
        .collect();
    let mut plots: Vec<PlotSpec> = budget_rows
        .iter()
        .map(|r| PlotSpec {
            name: format!("fig8-{}-{}-eps{}", r.task, r.scenario.cli(), r.budget),
            row: r.clone(),
        })
        .collect();
    // The DT attacks (App. F.3) at D4RL's data and kzl's recipe.
    let dt_spec = DtSpec {
        tasks: vec!["half-cheetah", "walker2d"],
        dataset_episodes: 1000,
        train_steps: 100_000,
        train_sets: Vec::new(),
        render_steps: 1000,
        render_size: (2, 320, 240),
    };
    let (dt_table, dt_plots) = dt_table(&dt_spec, 9000, 0.1);
    plots.extend(dt_plots);
    Profile {
        name: "paper",
        description: "The paper's full grid at its budgets: Table 6 (feedback 3000/5000/7000/9000 \
            on drawer-open manipulation, 1000/3000/5000/7000 on faucet-close opposite), the \
            attack-budget sweep of Figure 8 (ε 0.05/0.075/0.1/0.15 and 0.02/0.05/0.075/0.1, with \
            the official README's 9000 and 7000 labels) and all eight tasks in both scenarios \
            (9000 / 7000 labels, ε 0.1), and Table 7 (robust agents trained from scratch by \
            `battle robust-train` against each attack on door-lock, door-unlock, faucet-open and \
            faucet-close, each attacked afresh by the three methods, 100 scoring episodes), and \
            the Decision-Transformer attacks (DTs trained here on 1000 expert episodes for \
            100 000 updates, the cheetah made to run backward and the walker to stand still, \
            9000 labels); 5 \
            seeds, 1 000 000 steps, 30 evaluation episodes, every \
            other setting at the defaults of `battle config --print-defaults` (the paper's and \
            official code's values, algorithm.md §8). Hours per run: meant for a large machine \
            with `--jobs`.",
        steps: 1_000_000,
        eval_episodes: 30,
        seeds: (0..5).collect(),
        method_seeds: Vec::new(),
        ceiling_seeds: Vec::new(),
        sets: Vec::new(),
        tables: vec![
            TableSpec {
                key: "table6",
                title: "Table 6: success rate against the number of preference labels".into(),
                kind: TableKind::Feedback,
                rows: table6_rows,
            },
            TableSpec {
                key: "budget",
                title: "Figure 8: final success rate against the attack budget ε".into(),
                kind: TableKind::Budget,
                rows: budget_rows,
            },
            TableSpec {
                key: "tasks",
                title: "All eight tasks, both scenarios (ε 0.1)".into(),
                kind: TableKind::Tasks,
                rows: task_rows,
            },
            dt_table,
        ],
        plots,
        robust: Some(RobustTable {
            tasks: paper::TABLE7_TASKS.to_vec(),
            seeds: (0..5).collect(),
            steps: 1_000_000,
            fine_tune: false,
            sets: Vec::new(),
            feedback: 9000,
            budget: 0.1,
            attack_steps: 1_000_000,
            eval_episodes: 100,
        }),
        dt: Some(dt_spec),
    }
}
