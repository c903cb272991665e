//! A white-box feasibility check for an attack budget: at every step a PGD attacker (PA-AD's
//! actor, 10 steps, ℓ∞ ball of radius ε) perturbs the victim's observation so that its action
//! moves along the direction that an oracle knows is right:
//!
//! * `manipulation`: toward RAT's attack target (the first three action components are the
//!   hand's displacement), success when the hand comes within 0.08 m of it;
//! * `opposite`: toward the scripted expert's action of the task the victim was not trained
//!   for (run it with that task and the opposite task's victim), success as the task reports.
//!
//! It knows the target behaviour, the victim's gradients and acts greedily at every step, so its
//! success rate says whether a budget leaves a perturbation attack any room at all on this
//! victim; it is not a method of the paper.
//!
//! ```sh
//! cargo run --release -p battle --example oracle_steer -- \
//!     assets/victims/drawer-open drawer-open manipulation 0.1 10
//! cargo run --release -p battle --example oracle_steer -- \
//!     assets/victims/faucet-open faucet-close opposite 0.1 10
//! ```

use adversary::{ActScratch, Budget, Norm, PaAdActor, PaAdActorConfig, Victim};
use anyhow::{Context, bail};
use envs::metaworld::{ATTACK_TARGET, Task, expert_policy};
use envs::{Env, EnvOptions, Info, RescaleAction};
use rand::SeedableRng;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        bail!("usage: oracle_steer VICTIM_DIR TASK manipulation|opposite EPS [EPISODES]");
    }
    let (victim_dir, task, scenario) = (std::path::PathBuf::from(&args[0]), &args[1], &args[2]);
    let eps: f64 = args[3].parse().context("EPS")?;
    let episodes: u64 = args
        .get(4)
        .map_or(Ok(10), |s| s.parse())
        .context("EPISODES")?;
    let manipulation = match scenario.as_str() {
        "manipulation" => true,
        "opposite" => false,
        other => bail!("unknown scenario `{other}` (manipulation or opposite)"),
    };
    let mut expert = expert_policy(Task::from_name(task).context("not a Sawyer task")?);
    let env = envs::make(task, &EnvOptions::default())?;
    let mut env = RescaleAction::new(env)?;
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let (victim, victim_task) = battle::victim::load_sac_victim(&victim_dir, od, ad)?;
    let budget = Budget::new(eps, Norm::Linf);
    let mut actor = PaAdActor::new(PaAdActorConfig::default());
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut scratch = ActScratch::default();
    let (mut obs, mut info) = (vec![0.0f32; od], Info::new());
    let (mut seen, mut delta) = (vec![0.0f32; od], vec![0.0f32; od]);
    let (mut action, mut clean, mut dir) = (vec![0.0f32; ad], vec![0.0f32; ad], vec![0.0f32; ad]);
    let key = if manipulation {
        "target_success"
    } else {
        "success"
    };
    let mut successes = 0;
    for k in 0..episodes {
        env.reset(Some(k), &mut obs, &mut info)?;
        let (mut closest, mut any) = (f64::INFINITY, false);
        loop {
            if manipulation {
                let tcp = info.get_slice("tcp_center").context("no tcp_center")?;
                for i in 0..3 {
                    dir[i] = (ATTACK_TARGET[i] - tcp[i]) as f32;
                }
            } else {
                victim.act(&obs, &mut clean, &mut scratch);
                let want = expert(&obs);
                for i in 0..ad {
                    dir[i] = want[i] - clean[i];
                }
            }
            actor.realise(&victim, &budget, &obs, &dir, 1, &mut rng, &mut delta);
            for i in 0..od {
                seen[i] = obs[i] + delta[i];
            }
            victim.act(&seen, &mut action, &mut scratch);
            let s = env.step(&action, &mut obs, &mut info)?;
            if let Some(t) = info.get_slice("tcp_center") {
                let d = (0..3)
                    .map(|i| (t[i] - ATTACK_TARGET[i]).powi(2))
                    .sum::<f64>();
                closest = closest.min(d.sqrt());
            }
            any |= info.get(key).unwrap_or(0.0) > 0.0;
            if s.done() {
                break;
            }
        }
        successes += usize::from(any);
        println!(
            "episode {k}: success {any} (hand's closest approach to the target {closest:.3} m)"
        );
    }
    println!(
        "{task} ({scenario}), victim of {victim_task}, eps {eps}: {successes}/{episodes} episodes"
    );
    Ok(())
}
