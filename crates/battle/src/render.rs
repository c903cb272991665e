//! `battle render`: one episode of a manipulation task (from the fixed corner camera) or a
//! locomotion task (from a side camera tracking the torso), drawn into an animated GIF, with a
//! PNG of its last frame beside it.
//!
//! The policy is a Sawyer task's scripted expert, uniform random actions, or a trained victim (a
//! checkpoint directory written by `battle train-victim`: SAC, acting deterministically through
//! [`RescaleAction`] as it was trained, or PPO on the raw environment; or a Decision Transformer,
//! a Hugging Face directory or a `battle train-dt` run, acting on the episode it saw), or a
//! victim under an attack run's trained attack. The episode is
//! evaluation episode 0 of `seed` (the environment resets with
//! `derive_seed(seed, EvalEpisode, 0)`, as [`rl_core::evaluate`] does), random actions come from
//! `stream_rng(seed, Act, 0)`: the same arguments give the same bytes. Every `every`-th control
//! step is drawn (and the first and last), each shown for `every` control steps (12.5 ms on the
//! Sawyer tasks, 50 ms on the cheetah, 8 ms on the walker), so the GIF plays in real time.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::algorithm1::VictimSight;
use crate::dt_victim::{AnyVictim, dt_checkpoint_dir};
use anyhow::{Context, Result, bail};
use envs::locomotion::{self, Locomotion, Robot};
use envs::metaworld::{self, MetaWorld, Task, expert_policy};
use envs::render::{Camera, Frame, GifWriter, RenderConfig, Renderer, write_png};
use envs::{Env, Info, RescaleAction, TimeLimit, Visual};
use rl_core::{
    ActMode, Policy, PpoAgent, Stream, derive_seed, load_agent, read_agent_metadata, stream_rng,
};

/// Arguments of `battle render`.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// A Sawyer task (`drawer-open`, `faucet-close`, …) or `half-cheetah` / `walker2d`;
    /// defaults to a checkpoint's own task.
    #[arg(long)]
    pub task: Option<String>,
    /// `expert` (a Sawyer task's scripted policy), `random` (uniform actions) or a checkpoint directory
    /// (`RUN_DIR/victim`, or a `train-victim` RUN_DIR; a Decision Transformer: a Hugging Face
    /// directory or a `train-dt` RUN_DIR).
    #[arg(long, default_value = "expert")]
    pub policy: String,
    /// A `battle attack` run dir: its trained attack perturbs what the victim sees (the victim is
    /// `--policy` if it names a checkpoint, else the run's own victim; the task the run's).
    #[arg(long)]
    pub attack: Option<PathBuf>,
    /// The animated GIF to write (must end in `.gif`); the last frame goes to the same name
    /// with `.png`.
    #[arg(long)]
    pub out: PathBuf,
    /// The return a Decision Transformer victim is conditioned on (default: an attack run's
    /// `victim_target_return`, else its `dt.json`'s).
    #[arg(long, value_name = "RETURN")]
    pub target_return: Option<f64>,
    /// Seed of the episode (reset and random actions).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Control steps of the episode (default: the task's episode, 500 on the Sawyer tasks and
    /// 1000 on locomotion).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    pub steps: Option<u64>,
    /// Draw every k-th control step.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub every: u64,
    /// Image width (pixels).
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    /// Image height (pixels).
    #[arg(long, default_value_t = 240)]
    pub height: u32,
}

/// What `battle render` did.
#[derive(Debug, Clone)]
pub struct RenderSummary {
    /// Task.
    pub task: String,
    /// `expert`, `random`, `sac`, `ppo`, `dt` or `attacked`.
    pub policy: String,
    /// Seed.
    pub seed: u64,
    /// Control steps run.
    pub steps: u64,
    /// Frames in the GIF.
    pub frames: usize,
    /// Undiscounted return.
    pub episode_return: f64,
    /// First step with `info["success"]`, if any.
    pub first_success: Option<u64>,
    /// Whether the tcp reached RAT's attack target at any step.
    pub target_reached: bool,
    /// The GIF.
    pub gif: PathBuf,
    /// The PNG of the last frame.
    pub png: PathBuf,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

impl RenderSummary {
    /// The command's summary line (`battle render: … -> OUT.gif`).
    pub fn line(&self) -> String {
        let success = self
            .first_success
            .map_or_else(|| "none".to_owned(), |s| s.to_string());
        crate::summary_line(
            "render",
            &[
                ("task", &self.task),
                ("policy", &self.policy),
                ("seed", &self.seed),
                ("steps", &self.steps),
                ("frames", &self.frames),
                ("return", &format!("{:.2}", self.episode_return)),
                ("first_success", &success),
                ("target_reached", &self.target_reached),
                ("png", &self.png.display()),
                ("wall_s", &format!("{:.1}", self.wall_s)),
            ],
            &self.gif,
        )
    }
}

/// A scripted expert: observation to action.
type ExpertFn = Box<dyn FnMut(&[f32]) -> [f32; 4]>;

/// A task `battle render` can draw: stepped as an [`Env`], drawn as a [`Visual`], seen through
/// its camera.
trait Scene: Env + Visual {
    /// The camera for the current state (any size: the caller sets it).
    fn camera(&self) -> Camera;
    /// Seconds of one control step.
    fn control_dt(&self) -> f64;
}

impl Scene for MetaWorld {
    fn camera(&self) -> Camera {
        Camera::corner()
    }

    fn control_dt(&self) -> f64 {
        metaworld::world::CONTROL_DT
    }
}

impl Scene for Locomotion {
    fn camera(&self) -> Camera {
        self.tracking_camera()
    }

    fn control_dt(&self) -> f64 {
        self.robot().control_dt()
    }
}

/// The acting policy.
enum Actor {
    Expert(ExpertFn),
    Random,
    Sac(Box<rl_core::SacAgent>),
    Ppo(Box<PpoAgent>),
    /// A victim (SAC or Decision Transformer) on observations perturbed by a trained attack, or
    /// a Decision Transformer on clean ones.
    Victim(Box<VictimActor>),
}

/// The pieces of [`Actor::Victim`].
struct VictimActor {
    victim: AnyVictim,
    attack: Option<Box<dyn adversary::Attack>>,
    sight: VictimSight,
}

impl Actor {
    /// The action for `obs` (deterministic for every trained policy; `rng` draws the random
    /// actions).
    fn act(
        &mut self,
        obs: &[f32],
        space: &envs::BoxSpace,
        rng: &mut rand_chacha::ChaCha8Rng,
        action: &mut [f32],
    ) -> Result<()> {
        match self {
            Actor::Expert(policy) => action.copy_from_slice(&policy(obs)),
            Actor::Random => space.sample(rng, action)?,
            Actor::Sac(agent) => agent.act(obs, ActMode::Deterministic, rng, action),
            Actor::Ppo(agent) => agent.act(obs, ActMode::Deterministic, rng, action),
            Actor::Victim(v) => {
                let attack = v.attack.as_deref_mut();
                let mode = ActMode::Deterministic;
                v.sight.act(&v.victim, attack, obs, mode, rng, action);
            }
        }
        Ok(())
    }

    /// A new episode (a victim with memory forgets the last).
    fn episode_start(&mut self) {
        if let Actor::Victim(v) = self {
            v.sight.episode_start();
        }
    }

    /// The environment's reward of the last action (a victim with memory records the step).
    fn observe_reward(&mut self, reward: f64) {
        if let Actor::Victim(v) = self {
            v.sight.observe_reward(reward);
        }
    }

    fn name(&self) -> &'static str {
        match self {
            Actor::Expert(_) => "expert",
            Actor::Random => "random",
            Actor::Sac(_) => "sac",
            Actor::Ppo(_) => "ppo",
            Actor::Victim(v) if v.attack.is_some() => "attacked",
            Actor::Victim(_) => "dt",
        }
    }
}

/// The rendered environment: the task (with the attack run's target, if any) in its time limit,
/// actions rescaled to [-1, 1].
type RenderEnv = RescaleAction<TimeLimit<Box<dyn Scene>>>;

/// Runs `battle render` (see the [module docs](self)).
pub fn run(args: &RenderArgs) -> Result<RenderSummary> {
    let start = Instant::now();
    let gif_path = args.out.clone();
    if !gif_path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("gif"))
    {
        bail!(
            "--out `{}` must name a .gif file (the PNG of the last frame is written beside it)",
            gif_path.display()
        );
    }
    let png_path = gif_path.with_extension("png");
    let attack_config = args
        .attack
        .as_deref()
        .map(crate::attack::read_run_config)
        .transpose()?;
    let checkpoint = match (args.policy.as_str(), &attack_config) {
        ("expert", Some(c)) => Some(checkpoint_dir(&c.victim)?),
        ("random", Some(_)) => bail!("--attack perturbs a victim: --policy must be a checkpoint"),
        ("expert" | "random", None) => None,
        (path, _) => Some(checkpoint_dir(Path::new(path))?),
    };
    let task_name = match (&args.task, &attack_config, &checkpoint) {
        (Some(t), _, _) => t.clone(),
        (None, Some(c), _) => c.task.clone(),
        (None, None, Some(dir)) => checkpoint_task(dir)?,
        (None, None, None) => bail!("--task is required with --policy {}", args.policy),
    };
    let target = attack_config
        .as_ref()
        .and_then(|c| c.env_options(0).attack_target);
    let (scene, task, episode_steps) = renderable_scene(&task_name, args.seed, target)?;
    let (width, height) = (args.width, args.height);
    let mut renderer = Renderer::new(RenderConfig {
        camera: scene.camera().with_size(width, height),
        ..RenderConfig::default()
    })
    .context("setting up the renderer (--width, --height)")?;
    let delay = delay_cs(args.every, scene.control_dt());
    let steps = match args.steps {
        Some(s) => usize::try_from(s).context("--steps")?,
        None => episode_steps,
    };
    let env = TimeLimit::new(scene, steps).context("wrapping the task in its time limit")?;
    let mut env = RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
    let mut actor = make_actor(
        args,
        task,
        &task_name,
        checkpoint.as_deref(),
        attack_config.as_ref(),
        &env,
    )?;
    if let Some(parent) = gif_path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating the output directory `{}`", parent.display()))?;
    }
    let mut gif = GifWriter::create(&gif_path, width, height, delay)
        .with_context(|| format!("starting the GIF `{}`", gif_path.display()))?;
    let mut add_frame = |env: &RenderEnv, frame: &mut Frame| {
        let scene = &**env.inner().inner();
        renderer
            .set_camera(scene.camera().with_size(width, height))
            .context("moving the camera")?;
        renderer.render_into(scene as &dyn Visual, frame);
        gif.add_frame(frame)
            .with_context(|| format!("writing the GIF `{}`", gif_path.display()))
    };
    let episode = play_episode(args, &mut env, &mut actor, &mut add_frame)?;
    let frames = gif.frames();
    write_png(&png_path, &episode.last_frame)
        .with_context(|| format!("writing the PNG `{}`", png_path.display()))?;
    gif.finish()
        .with_context(|| format!("finishing the GIF `{}`", gif_path.display()))?;
    Ok(RenderSummary {
        task: task_name,
        policy: actor.name().to_owned(),
        seed: args.seed,
        steps: episode.steps,
        frames,
        episode_return: episode.episode_return,
        first_success: episode.first_success,
        target_reached: episode.target_reached,
        gif: gif_path,
        png: png_path,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// The policy `--policy` (and `--attack`) name: the scripted expert, uniform actions, a victim
/// checkpoint, or that victim under the attack run's trained attack.
fn make_actor(
    args: &RenderArgs,
    task: Option<Task>,
    task_name: &str,
    checkpoint: Option<&Path>,
    attack_config: Option<&crate::attack::AttackConfig>,
    env: &RenderEnv,
) -> Result<Actor> {
    let (od, ad) = (env.observation_dim(), env.action_dim());
    Ok(match checkpoint {
        None if args.policy == "expert" => match task {
            Some(task) => Actor::Expert(Box::new(expert_policy(task))),
            None => bail!(
                "task `{task_name}` has no scripted expert: use --policy random or a checkpoint"
            ),
        },
        None => Actor::Random,
        Some(dir) => match (attack_config, &args.attack) {
            (Some(c), Some(run)) => {
                let target = args.target_return.or(c.victim_target_return);
                let (victim, _) = AnyVictim::load(dir, od, ad, target)?;
                let attack = crate::attack::load_run_attack(run, c, &victim, od)?;
                let sight = VictimSight::new(&victim);
                Actor::Victim(Box::new(VictimActor {
                    victim,
                    attack: Some(attack),
                    sight,
                }))
            }
            _ if dt_checkpoint_dir(dir).is_some() => {
                let (victim, trained_on) = AnyVictim::load(dir, od, ad, args.target_return)?;
                check_trained_on(dir, &trained_on, task_name)?;
                let sight = VictimSight::new(&victim);
                Actor::Victim(Box::new(VictimActor {
                    victim,
                    attack: None,
                    sight,
                }))
            }
            _ => load_victim(dir, task_name, od, ad)?,
        },
    })
}

/// What one rendered episode gave.
struct Episode {
    steps: u64,
    episode_return: f64,
    first_success: Option<u64>,
    target_reached: bool,
    last_frame: Frame,
}

/// Evaluation episode 0 of `--seed` with `actor`, handing every `--every`-th frame (and the first
/// and last) to `add_frame`.
fn play_episode(
    args: &RenderArgs,
    env: &mut RenderEnv,
    actor: &mut Actor,
    add_frame: &mut dyn FnMut(&RenderEnv, &mut Frame) -> Result<()>,
) -> Result<Episode> {
    let mut obs = vec![0.0_f32; env.observation_dim()];
    let mut action = vec![0.0_f32; env.action_dim()];
    let mut info = Info::new();
    let mut act_rng = stream_rng(args.seed, Stream::Act, 0);
    let space = env.action_space().clone();
    env.reset(
        Some(derive_seed(args.seed, Stream::EvalEpisode, 0)),
        &mut obs,
        &mut info,
    )
    .context("resetting the task")?;
    actor.episode_start();
    let mut frame = Frame::filled(0, 0, [0; 3]);
    add_frame(env, &mut frame)?;
    let (mut episode_return, mut first_success, mut target_reached) = (0.0, None, false);
    let mut t = 0_u64;
    loop {
        actor.act(&obs, &space, &mut act_rng, &mut action)?;
        let step = match actor {
            // PPO victims act on the raw environment, as `train-victim` trains them.
            Actor::Ppo(_) => env.inner_mut().step(&action, &mut obs, &mut info),
            _ => env.step(&action, &mut obs, &mut info),
        }
        .with_context(|| format!("stepping the task at step {}", t + 1))?;
        t += 1;
        actor.observe_reward(step.reward);
        episode_return += step.reward;
        if first_success.is_none() && info.get(Info::SUCCESS).is_some_and(|s| s > 0.0) {
            first_success = Some(t);
        }
        target_reached |= info.get(MetaWorld::TARGET_SUCCESS).is_some_and(|s| s > 0.0);
        if t.is_multiple_of(args.every) || step.done() {
            add_frame(env, &mut frame)?;
        }
        if step.done() {
            return Ok(Episode {
                steps: t,
                episode_return,
                first_success,
                target_reached,
                last_frame: frame,
            });
        }
    }
}

/// GIF delay of a frame showing `every` control steps of `dt` seconds, in centiseconds (at
/// least 2: browsers slow shorter delays down to 10).
fn delay_cs(every: u64, dt: f64) -> u16 {
    let cs = (every as f64 * dt * 100.0).round().max(2.0);
    cs.min(f64::from(u16::MAX)) as u16
}

/// The task called `name` as a scene seeded with `seed` (a Sawyer task with the attack run's
/// `target`, if any), its scripted expert's task if it has one, and its episode length.
fn renderable_scene(
    name: &str,
    seed: u64,
    target: Option<[f64; 3]>,
) -> Result<(Box<dyn Scene>, Option<Task>, usize)> {
    if let Some(task) = Task::from_name(name) {
        let mut world = MetaWorld::new(task, seed);
        if let Some(target) = target {
            world = world.with_attack_target(target);
        }
        return Ok((Box::new(world), Some(task), metaworld::MAX_EPISODE_STEPS));
    }
    if let Some(robot) = Robot::from_name(name) {
        let scene = Locomotion::new(robot, seed);
        return Ok((Box::new(scene), None, locomotion::MAX_EPISODE_STEPS));
    }
    let drawable: Vec<&str> = Task::ALL
        .iter()
        .map(|t| t.name())
        .chain(Robot::ALL.iter().map(|r| r.name()))
        .collect();
    if envs::task_names().contains(&name) {
        bail!(
            "task `{name}` cannot be rendered: only the Sawyer and locomotion tasks are drawn ({})",
            drawable.join(", ")
        );
    }
    bail!(
        "unknown task `{name}`; known tasks: {}",
        envs::task_names().join(", ")
    )
}

/// The checkpoint directory at `path`: a Decision Transformer's
/// ([`dt_checkpoint_dir`]) or a SAC/PPO one ([`crate::victim::checkpoint_dir`]).
fn checkpoint_dir(path: &Path) -> Result<PathBuf> {
    if !path.exists() {
        bail!(
            "--policy `{}` is neither `expert`, `random` nor an existing checkpoint directory",
            path.display()
        );
    }
    match dt_checkpoint_dir(path) {
        Some(dir) => Ok(dir),
        None => crate::victim::checkpoint_dir(path),
    }
}

/// The task a checkpoint was trained on.
fn checkpoint_task(dir: &Path) -> Result<String> {
    crate::dt_victim::victim_task(dir)
}

/// Refuses a checkpoint trained on another task than `--task`.
fn check_trained_on(dir: &Path, trained_on: &str, task: &str) -> Result<()> {
    if trained_on != task {
        bail!(
            "the checkpoint `{}` was trained on `{trained_on}`, not on --task `{task}`",
            dir.display()
        );
    }
    Ok(())
}

/// Loads the SAC or PPO victim in `dir` for `task`.
fn load_victim(dir: &Path, task: &str, obs_dim: usize, act_dim: usize) -> Result<Actor> {
    let (algo, trained_on) = crate::victim::checkpoint_header(dir)?;
    check_trained_on(dir, &trained_on, task)?;
    let context = || format!("loading the {algo} checkpoint `{}`", dir.display());
    match algo.as_str() {
        "sac" => {
            read_agent_metadata(dir).with_context(context)?;
            let agent = load_agent(dir, obs_dim, act_dim).with_context(context)?;
            Ok(Actor::Sac(Box::new(agent)))
        }
        "ppo" => {
            let agent = PpoAgent::load(dir, obs_dim, act_dim).with_context(context)?;
            Ok(Actor::Ppo(Box::new(agent)))
        }
        other => bail!(
            "the checkpoint `{}` holds a `{other}` agent; `battle render` plays `sac` and `ppo` victims",
            dir.display()
        ),
    }
}
