//! The Decision Transformer (Chen et al., 2021) as Hugging Face's `DecisionTransformerModel`:
//! the victims of docs/baselines.md §5, loaded unchanged from hub checkpoints.
//!
//! - `config`: [`DtConfig`], read from `config.json`;
//! - `model`: [`DecisionTransformer`], its parameter layout and the batched forward pass on a
//!   tape;
//! - `load`: [`DecisionTransformer::from_pretrained`] (safetensors; pickle refused);
//! - `inference`: the tape-free, allocation-free batch-1 action
//!   ([`DecisionTransformer::predict_action_into`]).

mod config;
mod inference;
mod load;
mod model;

pub use config::{DEFAULT_CONTEXT_LEN, DtActivation, DtConfig, EMBED_LN_EPS};
pub use inference::DtScratch;
pub use load::{PICKLE_FILE, SAFETENSORS_FILE};
pub use model::{DecisionTransformer, DtInputs, DtOutputs};
