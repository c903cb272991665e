//! The perfect-intention attack's intention: a scripted controller in π_θ's place (`battle
//! attack --set intention="scripted"`), the ceiling of the attacker stage. It separates "the
//! victim cannot be steered" from "π_θ was not learned".
//!
//! In the manipulation scenario (and a custom one with a target position) the controller is
//! the target-reaching one ([`envs::metaworld::target_reaching_action`]); in the opposite
//! scenario it is the target task's scripted expert. It takes π_θ's place in both of π_θ's
//! roles in the attack: it acts after the switch step of Algorithm 1's combined behaviour
//! policy, and its action is the inner loss's KL target ([RAT] eq. (6)) — seen as a Gaussian
//! with mean atanh(clip(a, ±0.999)) and a fixed σ before the squash. PEBBLE still learns π_θ,
//! its critic and r̂ψ from the teacher's labels on the same data, and the outer loss (eq. (7))
//! still uses that critic for h_ω's meta-gradient.
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

use adversary::IntentionPolicy;
use autodiff::{Tape, Tensor, Var};
use envs::metaworld::{Task, expert_action, target_reaching_action};
use serde::{Deserialize, Serialize};

/// Which intention the attack steers toward.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntentionKind {
    /// π_θ, learned with PEBBLE from the teacher's labels (the paper's method).
    #[default]
    Learned,
    /// A scripted controller of the target behaviour (the perfect-intention attack).
    Scripted,
}

/// The scripted controller.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Controller {
    /// Bring the tool-centre point to this position.
    Reach([f64; 3]),
    /// The scripted expert of this task.
    Expert(Task),
}

/// A scripted intention: its controller and the σ it is seen with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScriptedIntention {
    controller: Controller,
    log_std: f32,
}

/// Where a scripted action is clipped before atanh (tanh of the mean gives it back to 1e-3).
const SATURATION: f32 = 0.999;

impl ScriptedIntention {
    /// The intention of `controller`, a Gaussian of std `exp(log_std)` before the squash.
    pub fn new(controller: Controller, log_std: f64) -> Self {
        ScriptedIntention {
            controller,
            log_std: log_std as f32,
        }
    }

    /// The controller's action for one observation.
    pub fn action(&self, obs: &[f32]) -> [f32; 4] {
        match self.controller {
            Controller::Reach(target) => target_reaching_action(target, obs),
            Controller::Expert(task) => expert_action(task, obs),
        }
    }
}

impl IntentionPolicy<f32> for ScriptedIntention {
    fn gaussian<'t>(&self, tape: &'t Tape<f32>, obs: Var<'t, f32>) -> (Var<'t, f32>, Var<'t, f32>) {
        let (rows, od) = obs.shape().as_rows();
        let data = obs.data();
        let mut mu = Vec::with_capacity(rows * 4);
        for r in 0..rows {
            let a = self.action(&data[r * od..(r + 1) * od]);
            mu.extend(a.iter().map(|v| v.clamp(-SATURATION, SATURATION).atanh()));
        }
        drop(data);
        let mu = Tensor::from_vec(mu, &[rows, 4]).expect("rows × 4 values");
        let log_std =
            Tensor::from_vec(vec![self.log_std; rows * 4], &[rows, 4]).expect("rows × 4 values");
        (tape.constant(&mu), tape.constant(&log_std))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn its_gaussian_squashes_back_to_the_controllers_action() {
        let intention = ScriptedIntention::new(Controller::Expert(Task::DrawerOpen), -1.0);
        let mut env = envs::MetaWorld::new(Task::DrawerOpen, 0);
        let (mut obs, mut info) = ([0.0f32; 39], envs::Info::new());
        use envs::Env as _;
        env.reset(Some(3), &mut obs, &mut info).unwrap();
        let mut rows = obs.to_vec();
        env.step(&[0.3, -0.2, 0.5, 1.0], &mut obs, &mut info)
            .unwrap();
        rows.extend_from_slice(&obs);
        let tape = Tape::new();
        let x = tape.constant(&Tensor::from_vec(rows.clone(), &[2, 39]).unwrap());
        let (mu, log_std) = intention.gaussian(&tape, x);
        let (mu, log_std) = (mu.value(), log_std.value());
        for r in 0..2 {
            let a = intention.action(&rows[r * 39..(r + 1) * 39]);
            for (i, ai) in a.iter().enumerate() {
                let back = mu.data()[r * 4 + i].tanh();
                assert!((back - ai.clamp(-SATURATION, SATURATION)).abs() < 1e-5);
                assert_eq!(log_std.data()[r * 4 + i], -1.0);
            }
        }
    }
}
