//! Reinforcement-learning environments with Gymnasium semantics for the BATTLE reproduction.
//!
//! * [`Env`]: `reset(seed)` / `step(action)` writing `f32` observations into caller buffers, with
//!   [`BoxSpace`] observation and action spaces, named side values in a reusable [`Info`], and
//!   typed [`EnvError`]s for bad input instead of panics. Steps do not allocate.
//! * [`make`] / [`task_names`]: the task registry, returning `Box<dyn Env>` with the task's time
//!   limit, as `gym.make`.
//! * Wrappers over any `E: Env` (including `Box<dyn Env>`): [`TimeLimit`], [`RescaleAction`],
//!   [`NormalizeObservation`] (built on [`RunningMeanStd`]).
//! * Tasks: [`Pendulum`] (`pendulum`, Gymnasium `Pendulum-v1`), [`PointReach`] (`point-reach`),
//!   [`CartPoleContinuous`] (`cartpole-continuous`); gym's planar locomotion on rapier,
//!   [`Locomotion`] (`half-cheetah`, `walker2d`).
//!
//! * [`render`]: CPU software rendering of [`Visual`] scenes (every manipulation task) into RGB
//!   [`Frame`](render::Frame)s, and atomic PNG / animated-GIF writers.
//!
//! This crate depends on no learning crate; the RL crates depend on it for the trait.
//!
//! ```
//! use envs::{EnvOptions, Info, make};
//!
//! let mut env = make("pendulum", &EnvOptions::default())?;
//! let mut obs = vec![0.0_f32; env.observation_dim()];
//! let mut info = Info::new();
//! env.reset(Some(42), &mut obs, &mut info)?;
//! // obs = [cos θ, sin θ, θ̇]
//! assert!((obs[0].powi(2) + obs[1].powi(2) - 1.0).abs() < 1e-5);
//!
//! let mut ret = 0.0;
//! loop {
//!     let step = env.step(&[0.5], &mut obs, &mut info)?; // torque in [-2, 2]
//!     ret += step.reward;
//!     if step.done() {
//!         assert!(step.truncated && !step.terminated); // 200-step time limit
//!         break;
//!     }
//! }
//! assert!(ret < 0.0);
//! # Ok::<(), envs::EnvError>(())
//! ```

#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod cartpole_continuous;
mod env;
mod error;
mod info;
pub mod locomotion;
pub mod metaworld;
mod normalize_observation;
mod pendulum;
mod point_reach;
mod registry;
pub mod render;
mod rescale_action;
mod running_mean_std;
mod space;
mod time_limit;
pub mod visual;

pub use cartpole_continuous::CartPoleContinuous;
pub use env::{Env, Step};
pub use error::EnvError;
pub use info::Info;
pub use locomotion::{Locomotion, Robot};
pub use metaworld::{MetaWorld, Task};
pub use normalize_observation::{NormalizeConfig, NormalizeObservation};
pub use pendulum::Pendulum;
pub use point_reach::PointReach;
pub use registry::{Constructor, EnvOptions, all_task_names, make, register, task_names};
pub use rescale_action::RescaleAction;
pub use running_mean_std::{RunningMeanStd, RunningMeanStdState};
pub use space::BoxSpace;
pub use time_limit::TimeLimit;
pub use visual::{Geometry, Shape, Visual, VisualPose, VisualRole};
