//! The Decision Transformer (Chen et al., 2021) as Hugging Face's `DecisionTransformerModel`:
//! the victims of docs/baselines.md §5, loaded unchanged from hub checkpoints.
//!
//! - `config`: [`DtConfig`], read from `config.json`;
//! - `model`: [`DecisionTransformer`], its parameter layout and the batched forward pass on a
//!   tape;
//! - `load`: [`DecisionTransformer::from_pretrained`] (safetensors; pickle refused);
//! - `inference`: the tape-free, allocation-free batch-1 action
//!   ([`DecisionTransformer::predict_action_into`]);
//! - `context`: [`DtContext`], the rolling K-step context of the inference loop;
//! - `dataset`: [`DtDataset`], offline trajectories (D4RL's fields) in one safetensors file, and
//!   [`collect_trajectories`], a policy's rollouts;
//! - `train`: [`DtTrainer`], kzl's `gym/experiment.py` training recipe;
//! - `evaluate`: [`evaluate_dt`], return-conditioned episodes through [`DtContext`];
//! - [`DecisionTransformer::save_pretrained`] (in `load`): the Hugging Face layout.

mod config;
mod context;
mod dataset;
mod evaluate;
mod inference;
mod load;
mod model;
mod train;

pub use config::{DEFAULT_CONTEXT_LEN, DtActivation, DtConfig, EMBED_LN_EPS};
pub use context::DtContext;
pub use dataset::{DATASET_FORMAT, DtDataset, DtTrajectory, collect_trajectories};
pub use evaluate::{DtNormalization, evaluate_dt};
pub use inference::DtScratch;
pub use load::{PICKLE_FILE, SAFETENSORS_FILE};
pub use model::{DecisionTransformer, DtDropout, DtInputs, DtOutputs};
pub use train::{DtBatch, DtBatcher, DtTrainConfig, DtTrainer, PAD_ACTION, STATE_STD_EPS};
