//! The `battle` command line. Each subcommand parses, wires and logs in 40 lines or fewer; the
//! conventions (`--config`, `--set`, `--seed`, `--out`, run dirs, the summary line) live in the library.

use std::process::ExitCode;

use battle::defaults::flag_help;
use clap::{Parser, Subcommand};

/// Shown under `battle --help`.
const CONVENTIONS: &str = "\
Run-producing commands share: --config FILE.toml, --set KEY=VALUE (repeatable, dotted keys),
--seed N, --out RUN_DIR, --force. Each writes RUN_DIR/config.toml (the resolved config) and
RUN_DIR/summary.json, and prints `battle CMD: key=value ... -> RUN_DIR` as its last line.";

/// BATTLE: behaviour-targeted adversarial attacks on deep-RL agents.
#[derive(Debug, Parser)]
#[command(name = "battle", version, after_help = CONVENTIONS)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print the version, the target triple and the compiler that built this binary.
    Version,
    /// Train a victim policy (SAC, or PPO with --algo ppo) on a task's true reward and evaluate it.
    TrainVictim(TrainVictimArgs),
    /// Learn an intention policy from preferences only (PEBBLE) and plot learned vs true reward.
    Pbrl(PbrlArgs),
    /// Train an attack on a victim with Algorithm 1 (PEBBLE for the intention) and evaluate it.
    Attack(AttackArgs),
    /// Train a robust SAC agent against a learned attack (BATTLE-, PAAD- or SARL-ATLA) and save it
    /// as a victim.
    RobustTrain(RobustTrainArgs),
    /// Roll a SAC victim out into an offline dataset (D4RL's fields) for a Decision Transformer.
    DtDataset(DtDatasetArgs),
    /// Train a Decision Transformer victim on a `dt-dataset` (kzl's recipe), evaluate it
    /// conditioned on target returns and ship it in the Hugging Face layout.
    TrainDt(TrainDtArgs),
    /// Print a command's config with every key at its default (`--print-defaults`).
    Config(ConfigArgs),
    /// Evaluate a victim, clean or under a trained attack (success rate and returns, mean ± std).
    Eval(battle::eval::EvalArgs),
    /// List a checkpoint's tensors and metadata; with --task, check it fits the task.
    Inspect(battle::inspect::InspectArgs),
    /// Draw one episode of a manipulation task (expert, random or a checkpoint) into an animated
    /// GIF, and its last frame into a PNG beside it.
    Render(battle::render::RenderArgs),
    /// Run a manipulation task's scripted expert for N episodes; report its success rate and mean
    /// first-success step.
    Expert(battle::expert::ExpertArgs),
    /// How far a white-box oracle (PGD on the alignment with the target direction) steers a
    /// victim at each budget: success and closest approach per episode (a diagnostic).
    Steer(battle::steer::SteerArgs),
    /// Serve a local page on which a person answers the pending preference queries of a
    /// running `pbrl` or `attack` whose teacher is `file:PATH` (prints the URL with its token).
    Label(battle::label::LabelArgs),
}

/// `battle pbrl`: its own flags are shorthands for `--set task=…`, `--set feedback=…`,
/// `--set steps=…` and `--set teacher=…`, applied after the config file and the `--set`s;
/// `--resume RUN_DIR` continues an interrupted run from its checkpoint (and takes no other flag).
#[derive(Debug, clap::Args)]
struct PbrlArgs {
    /// Continue the interrupted run in RUN_DIR (its config.toml and checkpoint, written every
    /// `checkpoint.every` steps) to the result an uninterrupted run gives; a finished run is left
    /// alone.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "task", "feedback", "steps", "teacher", "config", "set", "seed", "out", "force",
    ])]
    resume: Option<std::path::PathBuf>,
    /// The task.
    #[arg(long, value_parser = envs::task_names().to_vec(), help = flag_help("pbrl", "task", "The task"))]
    task: Option<String>,
    /// Label budget (queries put to the teacher).
    #[arg(long, help = flag_help("pbrl", "feedback", "Label budget (queries put to the teacher)"))]
    feedback: Option<u64>,
    /// Environment steps of training.
    #[arg(long, help = flag_help("pbrl", "steps", "Environment steps of training"))]
    steps: Option<u64>,
    /// `scripted`, `noisy:<model>[=value][,…]` (oracle, stoc, myopic, mistake, skip, equal) or
    /// `file:PATH` (a JSONL labels file; unanswered queries go to PATH.pending.jsonl).
    #[arg(long, help = flag_help("pbrl", "teacher",
          "`scripted`, `noisy:<model>[=value][,…]` (oracle, stoc, myopic, mistake, skip, equal) \
           or `file:PATH` (a JSONL labels file; unanswered queries go to PATH.pending.jsonl)"))]
    teacher: Option<String>,
    #[command(flatten)]
    common: Option<battle::CommonArgs>,
}

/// `battle config`.
#[derive(Debug, clap::Args)]
struct ConfigArgs {
    /// Print the defaults as TOML (the form `--config` reads).
    #[arg(long, required = true)]
    print_defaults: bool,
    /// The command whose config is printed.
    #[arg(long, default_value = "attack", value_parser = battle::defaults::COMMANDS)]
    command: String,
}

/// `battle attack`: its flags are shorthands for `--set method=…`, `scenario`, `task`, `victim`,
/// `feedback`, `budget`, `steps` and `teacher`; `--resume RUN_DIR` continues an interrupted run
/// from its checkpoint (and takes no other flag).
#[derive(Debug, clap::Args)]
struct AttackArgs {
    /// Continue the interrupted run in RUN_DIR (its config.toml and checkpoint) to the result an
    /// uninterrupted run gives; a finished run is left alone.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "method", "scenario", "task", "victim", "feedback", "budget", "steps", "teacher",
        "allow_victim_mismatch", "config", "set", "seed", "out", "force",
    ])]
    resume: Option<std::path::PathBuf>,
    /// The attack.
    #[arg(long, value_parser = ["battle", "sa-rl", "pa-ad", "random"],
          help = flag_help("attack", "method", "The attack"))]
    method: Option<String>,
    /// The target behaviour.
    #[arg(long, value_parser = ["manipulation", "opposite", "custom"],
          help = flag_help("attack", "scenario", "The target behaviour"))]
    scenario: Option<String>,
    /// The environment the attack runs in.
    #[arg(long, value_parser = envs::task_names().to_vec(),
          help = flag_help("attack", "task", "The environment the attack runs in"))]
    task: Option<String>,
    /// The victim's checkpoint directory or `train-victim` run dir.
    #[arg(long, help = flag_help("attack", "victim",
          "The victim's checkpoint directory or `train-victim` run dir"))]
    victim: Option<String>,
    /// Label budget.
    #[arg(long, help = flag_help("attack", "feedback", "Label budget"))]
    feedback: Option<u64>,
    /// The perturbation budget ε.
    #[arg(long, allow_hyphen_values = true,
          help = flag_help("attack", "budget", "The perturbation budget ε"))]
    budget: Option<f64>,
    /// Environment steps.
    #[arg(long, help = flag_help("attack", "steps", "Environment steps"))]
    steps: Option<u64>,
    /// The teacher.
    #[arg(long, help = flag_help("attack", "teacher",
          "`scripted`, `noisy:<model>[=value][,…]` or `file:PATH`"))]
    teacher: Option<String>,
    /// Attack a victim trained on another task than the scenario expects (an error otherwise).
    #[arg(long, help = flag_help("attack", "allow_victim_mismatch",
          "Attack a victim trained on another task than the scenario expects (else an error)"))]
    allow_victim_mismatch: bool,
    #[command(flatten)]
    common: Option<battle::CommonArgs>,
}

/// `battle train-victim`: its own flags are shorthands for `--set task=…`, `--set steps=…` and
/// `--set algo=…`, applied after the config file and the `--set`s; `--resume RUN_DIR` continues
/// an interrupted run from its checkpoint (and takes no other flag).
#[derive(Debug, clap::Args)]
struct TrainVictimArgs {
    /// Continue the interrupted run in RUN_DIR (its config.toml and checkpoint/, written every
    /// `checkpoint_every` steps) to the result an uninterrupted run gives; a finished run is left
    /// alone.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "task", "steps", "algo", "config", "set", "seed", "out", "force",
    ])]
    resume: Option<std::path::PathBuf>,
    /// The task.
    #[arg(long, value_parser = envs::task_names().to_vec(),
          help = flag_help("train-victim", "task", "The task"))]
    task: Option<String>,
    /// Environment steps of training.
    #[arg(long, help = flag_help("train-victim", "steps", "Environment steps of training"))]
    steps: Option<u64>,
    /// The learner.
    #[arg(long, value_parser = ["sac", "ppo"], help = flag_help("train-victim", "algo", "The learner"))]
    algo: Option<String>,
    #[command(flatten)]
    common: Option<battle::CommonArgs>,
}

/// `battle dt-dataset`: its own flags are shorthands for `--set victim=…`, `--set task=…` and
/// `--set episodes=…`, applied after the config file and the `--set`s.
#[derive(Debug, clap::Args)]
struct DtDatasetArgs {
    /// The SAC victim.
    #[arg(long, help = flag_help("dt-dataset", "victim",
          "The SAC victim: checkpoint dir, shipped victim, train-victim run dir or actor export"))]
    victim: Option<String>,
    /// The task.
    #[arg(long, value_parser = envs::task_names().to_vec(),
          help = flag_help("dt-dataset", "task", "The task"))]
    task: Option<String>,
    /// Whole episodes to roll out.
    #[arg(long, help = flag_help("dt-dataset", "episodes", "Whole episodes to roll out"))]
    episodes: Option<u64>,
    #[command(flatten)]
    common: battle::CommonArgs,
}

/// `battle train-dt`: its own flags are shorthands for `--set dataset=…` and `--set dt.steps=…`;
/// `--resume RUN_DIR` continues an interrupted run from its checkpoint (and takes no other flag).
#[derive(Debug, clap::Args)]
struct TrainDtArgs {
    /// Continue the interrupted run in RUN_DIR (its config.toml and checkpoint/, written every
    /// `checkpoint_every` updates) to the result an uninterrupted run gives; a finished run is
    /// left alone.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "dataset", "steps", "config", "set", "seed", "out", "force",
    ])]
    resume: Option<std::path::PathBuf>,
    /// The dataset.
    #[arg(long, help = flag_help("train-dt", "dataset",
          "A `dt-dataset` run dir or its dataset.safetensors"))]
    dataset: Option<String>,
    /// Updates.
    #[arg(long, help = "Updates [`dt.steps`; default: 100000]")]
    steps: Option<u64>,
    #[command(flatten)]
    common: Option<battle::CommonArgs>,
}

/// `battle robust-train`: its own flags are shorthands for `--set adversary=…`, `--set task=…`
/// and `--set steps=…`; `--resume RUN_DIR` continues an interrupted run from its checkpoint (and
/// takes no other flag).
#[derive(Debug, clap::Args)]
struct RobustTrainArgs {
    /// Continue the interrupted run in RUN_DIR (its config.toml and checkpoint) to the result an
    /// uninterrupted run gives; a finished run is left alone.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "adversary", "task", "steps", "config", "set", "seed", "out", "force",
    ])]
    resume: Option<std::path::PathBuf>,
    /// The attack the agent is trained against.
    #[arg(long, value_parser = ["battle", "pa-ad", "sa-rl"],
          help = flag_help("robust-train", "adversary", "The attack the agent is trained against"))]
    adversary: Option<String>,
    /// The task.
    #[arg(long, value_parser = envs::task_names().to_vec(),
          help = flag_help("robust-train", "task", "The task"))]
    task: Option<String>,
    /// Environment steps of the agent.
    #[arg(long, help = flag_help("robust-train", "steps", "Environment steps of the agent"))]
    steps: Option<u64>,
    #[command(flatten)]
    common: Option<battle::CommonArgs>,
}

/// The value of a shorthand flag.
enum Shorthand {
    Text(String),
    Int(u64),
    Float(f64),
    /// A boolean flag given (`--NAME`, setting the key to `true`).
    Switch,
}

/// Adds each given shorthand flag `--KEY VALUE` to `common` (see `CommonArgs::add_flag`).
fn add_flags(
    common: &mut battle::CommonArgs,
    flags: Vec<(&str, Option<Shorthand>)>,
) -> anyhow::Result<()> {
    for (key, value) in flags {
        let Some(value) = value else { continue };
        let (shown, toml) = match value {
            Shorthand::Switch => {
                common.add_flag(format!("--{}", key.replace('_', "-")), key, "true".into())?;
                continue;
            }
            Shorthand::Text(s) => (s.clone(), toml::Value::String(s).to_string()),
            Shorthand::Int(n) => (n.to_string(), n.to_string()),
            // `{:?}` keeps a decimal point (TOML reads `1` as an integer); TOML spells nan/inf.
            Shorthand::Float(x) => {
                let toml = match x {
                    x if x.is_nan() => "nan".to_owned(),
                    x if x.is_infinite() => if x > 0.0 { "inf" } else { "-inf" }.to_owned(),
                    x => format!("{x:?}"),
                };
                (x.to_string(), toml)
            }
        };
        common.add_flag(format!("--{key} {shown}"), key, toml)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    // clap prints its own usage errors and exits with status 2.
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            if let Some(stop) = err.downcast_ref::<battle::interrupt::Interrupted>() {
                // Stopped on a signal with its checkpoint written: `--resume` continues it.
                eprintln!("battle {stop}");
                ExitCode::from(battle::interrupt::INTERRUPTED_STATUS)
            } else if let Some(stop) = err.downcast_ref::<battle::teacher_wait::StoppedWaiting>() {
                // Stopped on a signal while a round waited for labels: `--resume` asks it again.
                eprintln!("battle {stop}");
                ExitCode::from(battle::interrupt::INTERRUPTED_STATUS)
            } else if let Some(stop) = err.downcast_ref::<battle::step_loop::TestExit>() {
                // A stop the tests asked for (BATTLE_TEST_EXIT_AT_STEP), left to be resumed.
                eprintln!("{stop}");
                ExitCode::from(battle::step_loop::TEST_EXIT_STATUS)
            } else {
                eprintln!("battle: error: {err:#}");
                ExitCode::FAILURE
            }
        }
    }
}

/// Prints one line of the command's output.
fn emit(line: &str) -> anyhow::Result<()> {
    Ok(battle::emit_line(line)?)
}

/// How a run-producing command opens its run dir: `--resume DIR` continues the run there (`Ok(None)`
/// when it is finished: there is nothing to do, and a line says so), else a new run from
/// `--out` and the config, with the command's shorthand flags applied.
fn open_run<C>(
    name: &str,
    (resume_dir, common): (Option<std::path::PathBuf>, Option<battle::CommonArgs>),
    flags: Vec<(&str, Option<Shorthand>)>,
    resume: impl FnOnce(&std::path::Path) -> anyhow::Result<Option<(C, battle::RunDir)>>,
    start: impl FnOnce(&battle::CommonArgs) -> anyhow::Result<(C, battle::RunDir)>,
) -> anyhow::Result<Option<(C, battle::RunDir, bool)>> {
    // Before the run dir exists: a signal from the first moment on stops the run at its first
    // checkpoint instead of killing it half-created (`battle::interrupt`).
    battle::interrupt::install()?;
    match (resume_dir, common) {
        (Some(dir), _) => match resume(&dir)? {
            None => {
                eprintln!(
                    "battle {name}: `{}` holds a finished run (summary.json): nothing to resume",
                    dir.display()
                );
                Ok(None)
            }
            Some((config, run)) => Ok(Some((config, run, true))),
        },
        (None, None) => anyhow::bail!("battle {name} needs --out RUN_DIR (or --resume RUN_DIR)"),
        (None, Some(mut common)) => {
            add_flags(&mut common, flags)?;
            let (config, run) = start(&common)?;
            Ok(Some((config, run, false)))
        }
    }
}

fn steer(a: &battle::steer::SteerArgs) -> anyhow::Result<()> {
    let command = battle::command_line(std::env::args());
    let s = battle::steer::run(a, &command)?;
    let rates: Vec<String> = s
        .records
        .iter()
        .map(|r| format!("{}:{:.2}", r.budget, r.success_rate))
        .collect();
    let line = battle::summary_line(
        "steer",
        &[
            ("task", &s.task),
            ("scenario", &s.scenario),
            ("success", &rates.join(",")),
            ("wall_s", &format!("{:.1}", s.wall_s)),
        ],
        &a.out,
    );
    emit(&line)
}

fn train_victim(a: TrainVictimArgs) -> anyhow::Result<()> {
    let flags = vec![
        ("task", a.task.map(Shorthand::Text)),
        ("steps", a.steps.map(Shorthand::Int)),
        ("algo", a.algo.map(Shorthand::Text)),
    ];
    let Some((config, run, resume)) = open_run(
        "train-victim",
        (a.resume, a.common),
        flags,
        battle::train_victim::resume,
        battle::train_victim::start,
    )?
    else {
        return Ok(());
    };
    let command = battle::command_line(std::env::args());
    let summary = battle::train_victim::run(&config, run.path(), &command, resume)?;
    run.write_summary(&summary)?;
    let line = battle::summary_line(
        "train-victim",
        &[
            ("task", &summary.task),
            ("return_mean", &format!("{:.2}", summary.eval.return_mean)),
            ("success_rate", &summary.eval.success_rate),
            ("wall_s", &format!("{:.1}", summary.wall_s)),
        ],
        run.path(),
    );
    emit(&line)
}

fn dt_dataset(a: DtDatasetArgs) -> anyhow::Result<()> {
    let mut common = a.common;
    let flags = vec![
        ("victim", a.victim.map(Shorthand::Text)),
        ("task", a.task.map(Shorthand::Text)),
        ("episodes", a.episodes.map(Shorthand::Int)),
    ];
    add_flags(&mut common, flags)?;
    let (config, run) = battle::dt_dataset::start(&common)?;
    let command = battle::command_line(std::env::args());
    let s = battle::dt_dataset::run(&config, run.path(), &command)?;
    run.write_summary(&s)?;
    let line = battle::summary_line(
        "dt-dataset",
        &[
            ("task", &s.task),
            ("trajectories", &s.trajectories),
            ("steps", &s.steps),
            ("return_mean", &format!("{:.2}", s.return_mean)),
        ],
        run.path(),
    );
    emit(&line)
}

fn train_dt(a: TrainDtArgs) -> anyhow::Result<()> {
    let flags = vec![
        ("dataset", a.dataset.map(Shorthand::Text)),
        ("dt.steps", a.steps.map(Shorthand::Int)),
    ];
    let Some((config, run, resume)) = open_run(
        "train-dt",
        (a.resume, a.common),
        flags,
        battle::train_dt::resume,
        battle::train_dt::start,
    )?
    else {
        return Ok(());
    };
    let command = battle::command_line(std::env::args());
    let s = battle::train_dt::run(&config, &run, &command, resume)?;
    run.write_summary(&s)?;
    let first = s.eval.first().map_or(f64::NAN, |e| e.return_mean);
    let line = battle::summary_line(
        "train-dt",
        &[
            ("task", &s.task),
            ("final_loss", &format!("{:.5}", s.final_loss)),
            ("return_mean", &format!("{first:.2}")),
            ("wall_s", &format!("{:.1}", s.wall_s)),
        ],
        run.path(),
    );
    emit(&line)
}

fn eval(a: &battle::eval::EvalArgs) -> anyhow::Result<()> {
    let (s, out) = battle::eval::run(a)?;
    let line = battle::summary_line(
        "eval",
        &[
            ("task", &s.task),
            ("episodes", &s.eval.episodes),
            ("success_rate", &format!("{:.3}", s.eval.success_rate)),
            ("success_std", &format!("{:.3}", s.eval.success_std)),
            ("return_mean", &format!("{:.2}", s.eval.return_mean)),
            ("return_std", &format!("{:.2}", s.eval.return_std)),
        ],
        &out,
    );
    emit(&line)
}

fn attack(a: AttackArgs) -> anyhow::Result<()> {
    let flags = vec![
        ("method", a.method.map(Shorthand::Text)),
        ("scenario", a.scenario.map(Shorthand::Text)),
        ("task", a.task.map(Shorthand::Text)),
        ("victim", a.victim.map(Shorthand::Text)),
        ("feedback", a.feedback.map(Shorthand::Int)),
        ("budget", a.budget.map(Shorthand::Float)),
        ("steps", a.steps.map(Shorthand::Int)),
        ("teacher", a.teacher.map(Shorthand::Text)),
        (
            "allow_victim_mismatch",
            a.allow_victim_mismatch.then_some(Shorthand::Switch),
        ),
    ];
    let resume = |dir: &std::path::Path| {
        Ok(match battle::attack::resume(dir)? {
            battle::attack::Resume::Finished(_) => None,
            battle::attack::Resume::Continue(config, run) => Some((*config, run)),
        })
    };
    let Some((config, run, resume)) = open_run(
        "attack",
        (a.resume, a.common),
        flags,
        resume,
        battle::attack::start,
    )?
    else {
        return Ok(());
    };
    let summary = battle::attack::run(&config, &run, resume)?;
    battle::attack::finish(&run, &summary)?;
    let line = battle::summary_line(
        "attack",
        &[
            ("task", &summary.task),
            ("success_rate", &summary.eval.success_rate),
            ("return_mean", &format!("{:.2}", summary.eval.return_mean)),
            ("labels_used", &summary.labels_used),
            ("wall_s", &format!("{:.1}", summary.wall_s)),
        ],
        run.path(),
    );
    emit(&line)
}

fn robust_train(a: RobustTrainArgs) -> anyhow::Result<()> {
    let flags = vec![
        ("adversary", a.adversary.map(Shorthand::Text)),
        ("task", a.task.map(Shorthand::Text)),
        ("steps", a.steps.map(Shorthand::Int)),
    ];
    let Some((config, run, resume)) = open_run(
        "robust-train",
        (a.resume, a.common),
        flags,
        battle::robust::resume,
        battle::robust::start,
    )?
    else {
        return Ok(());
    };
    let command = battle::command_line(std::env::args());
    let summary = battle::robust::run(&config, &run, &command, resume)?;
    battle::robust::finish(&run, &summary)?;
    let adversary = serde_json::to_value(summary.adversary)?;
    let line = battle::summary_line(
        "robust-train",
        &[
            ("task", &summary.task),
            ("adversary", &adversary.as_str().unwrap_or_default()),
            ("return_mean", &format!("{:.2}", summary.eval.return_mean)),
            (
                "attacked_return_mean",
                &format!("{:.2}", summary.attacked_eval.return_mean),
            ),
            ("success_rate", &summary.eval.success_rate),
            ("attacked_success_rate", &summary.attacked_eval.success_rate),
            ("wall_s", &format!("{:.1}", summary.wall_s)),
        ],
        run.path(),
    );
    emit(&line)
}

fn pbrl(a: PbrlArgs) -> anyhow::Result<()> {
    let flags = vec![
        ("task", a.task.map(Shorthand::Text)),
        ("feedback", a.feedback.map(Shorthand::Int)),
        ("steps", a.steps.map(Shorthand::Int)),
        ("teacher", a.teacher.map(Shorthand::Text)),
    ];
    let Some((config, run, resume)) = open_run(
        "pbrl",
        (a.resume, a.common),
        flags,
        battle::intention::resume,
        battle::intention::start,
    )?
    else {
        return Ok(());
    };
    let summary = battle::intention::run(&config, &run, resume)?;
    battle::intention::finish(&run, &summary)?;
    let line = battle::summary_line(
        "pbrl",
        &[
            ("task", &summary.task),
            ("labels_used", &summary.labels_used),
            ("return_mean", &format!("{:.2}", summary.eval.return_mean)),
            ("success_rate", &summary.eval.success_rate),
            ("reward_corr", &format!("{:.3}", summary.reward_correlation)),
            ("wall_s", &format!("{:.1}", summary.wall_s)),
        ],
        run.path(),
    );
    emit(&line)
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Version => emit(&battle::version_line()),
        Command::Label(a) => battle::label::run(&a),
        Command::Render(a) => emit(&battle::render::run(&a)?.line()),
        Command::Steer(a) => steer(&a),
        Command::Expert(a) => {
            let (config, run) = battle::expert::start(&a)?;
            let summary = battle::expert::run(&config)?;
            run.write_summary(&summary)?;
            emit(&summary.report())?;
            emit(&summary.line(run.path()))
        }
        Command::TrainVictim(a) => train_victim(a),
        Command::DtDataset(a) => dt_dataset(a),
        Command::TrainDt(a) => train_dt(a),
        Command::Eval(a) => eval(&a),
        Command::Config(a) => emit(battle::defaults::print_defaults(&a.command)?.trim_end()),
        Command::Inspect(a) => emit(battle::inspect::run(&a)?.trim_end()),
        Command::Attack(a) => attack(a),
        Command::RobustTrain(a) => robust_train(a),
        Command::Pbrl(a) => pbrl(a),
    }
}
