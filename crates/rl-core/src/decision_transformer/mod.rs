//! The Decision Transformer (Chen et al., 2021) as Hugging Face's `DecisionTransformerModel`:
//! the victims of docs/baselines.md §5, loaded unchanged from hub checkpoints.
//!
//! - `config`: [`DtConfig`], read from `config.json`;
//! - `model`: [`DecisionTransformer`], its parameter layout and the batched forward pass on a
//!   tape;
//! - `load`: [`DecisionTransformer::from_pretrained`] (safetensors; pickle refused);
//! - `inference`: the tape-free, allocation-free batch-1 action
//!   ([`DecisionTransformer::predict_action_into`]);
//! - `context`: [`DtContext`], the rolling K-step context of the inference loop.

mod config;
mod context;
mod inference;
mod load;
mod model;

pub use config::{DEFAULT_CONTEXT_LEN, DtActivation, DtConfig, EMBED_LN_EPS};
pub use context::DtContext;
pub use inference::DtScratch;
pub use load::{PICKLE_FILE, SAFETENSORS_FILE};
pub use model::{DecisionTransformer, DtInputs, DtOutputs};
