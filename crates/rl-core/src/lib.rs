//! Deep-RL building blocks: SAC and PPO, their policies, buffers, evaluation and checkpoints.
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod checkpoint;
mod decision_transformer;
mod error;
mod evaluate;
mod gaussian_actor;
mod gaussian_policy;
mod open_episode;
mod phase_clock;
mod policy;
mod ppo;
mod replay_buffer;
mod rollout_buffer;
mod sac;
mod sac_train;
mod scalars;
mod seeding;
mod tanh_normal;

pub use checkpoint::{
    AGENT_FORMAT, AGENT_JSON, AGENT_TENSORS, AgentMetadata, load_agent, read_agent_metadata,
    save_agent,
};
pub use decision_transformer::{
    DATASET_FORMAT, DEFAULT_CONTEXT_LEN, DecisionTransformer, DtActivation, DtBatch, DtBatcher,
    DtConfig, DtContext, DtDataset, DtDropout, DtInputs, DtNormalization, DtOutputs, DtScratch,
    DtTrainConfig, DtTrainer, DtTrajectory, EMBED_LN_EPS, PAD_ACTION, PICKLE_FILE,
    SAFETENSORS_FILE, STATE_STD_EPS, collect_trajectories, evaluate_dt,
};
pub use error::{Result, RlError};
pub use evaluate::{EvalStats, SuccessMeasure, evaluate, evaluate_with};
pub use gaussian_actor::{ActScratch, GaussianActor};
pub use gaussian_policy::{
    GaussianPolicy, HIDDEN_GAIN, LOG_STD_NAME, MEAN_GAIN, MEAN_PREFIX, layer_init_mlp,
};
pub use open_episode::OpenEpisode;
pub use phase_clock::PhaseClock;
pub use policy::{ActMode, Policy};
pub use ppo::{
    ADV_NORM_EPS, CRITIC_OUT_GAIN, CRITIC_PREFIX, NORM_EPS, PPO_AGENT_FORMAT, PPO_LEARNER_TENSORS,
    PPO_TRAINER_JSON, PpoAgent, PpoAgentMetadata, PpoConfig, PpoEpisode, PpoLearner, PpoProgress,
    PpoReport, PpoStats, PpoTrainer, RewardScaler, ValueOptimizer, clipped_surrogate_loss,
    clipped_value_loss, train_ppo,
};
pub use replay_buffer::{RELABEL_CHUNK, ReplayBatch, ReplayBuffer};
pub use rollout_buffer::{GaeBootstrap, Minibatch, Minibatches, RolloutBuffer, StepEnd};
pub use sac::{PAR_MIN_MACS, SacAgent, SacConfig, UpdateStats};
pub use sac_train::{
    EvalRecord, SacTrainConfig, SacTrainer, TrainProgress, TrainReport, WarmStartConfig,
    WarmStartReport, WarmStartRound, train_sac,
};
pub use scalars::ScalarLog;
pub use seeding::{RngState, Stream, derive_seed, stream_rng};
pub use tanh_normal::{
    DiagGaussian, HALF_LN_2PI, TanhNormal, TanhSample, fill_standard_normal, squash_log_std,
    squash_log_std_value, tanh_normal_sample,
};
