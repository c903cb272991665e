//! Preference-based RL as \[PEBBLE\] (Lee, Smith & Abbeel 2021, arXiv 2106.05091) and B-Pref
//! (Lee et al. 2021, arXiv 2111.03026) run it, the backbone of \[RAT\]'s intention policy
//! (`ChangWinde/RAT` `reward_model.py`, `train_RAT_mani.py`; spec: docs/algorithm.md §2–3).
//!
//! * [`TrajectoryStore`], [`QueryBatch`], [`PreferenceBuffer`]: segments and labelled pairs;
//! * [`RewardEnsemble`]: r̂ψ trained with the Bradley–Terry loss (\[RAT\] eq. (2)), saved and
//!   loaded with [`RewardEnsemble::save`] / [`RewardEnsemble::load`] (safetensors);
//! * [`Teacher`]: [`ScriptedTeacher`] (with the B-Pref noise models), [`FileTeacher`];
//! * [`select_queries`]: uniform, disagreement, entropy and k-center query selection;
//! * [`state_entropy_reward`]: the k-NN intrinsic reward of unsupervised pre-training;
//! * [`run_pebble`]: the loop; [`Pebble`] is the loop as a steppable state machine whose whole
//!   state [`Pebble::save_state`] / [`Pebble::load_state`] write into and restore from an
//!   `autodiff::StateDict` (resumable checkpoints, bit for bit).
//!
//! ```
//! use pbrl::{Answer, ScriptedTeacher, Teacher, TeacherConfig, TeacherContext, TrajectoryStore, SegmentStarts};
//! use rand::SeedableRng;
//! let mut store = TrajectoryStore::new(1, 1, 10).unwrap();
//! for t in 0..20 {
//!     store.add(&[t as f32], &[0.0], t as f64, t == 19);
//! }
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let batch = store.sample_pairs(4, 5, SegmentStarts::All, 0, &mut rng).unwrap();
//! let mut teacher = ScriptedTeacher::new(TeacherConfig::scripted()).unwrap();
//! let answers = teacher.answer(&batch, &TeacherContext::default(), &mut rng).unwrap();
//! for (i, a) in answers.iter().enumerate() {
//!     let [r0, r1] = batch.returns(i);
//!     assert_eq!(*a, if r0 < r1 { Answer::Prefer1 } else { Answer::Prefer0 });
//! }
//! ```
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod error;
mod pebble;
mod pebble_hooks;
mod pebble_loop;
mod preference;
mod query;
mod reward_model;
mod state_entropy;
mod teacher;

pub use error::{PbrlError, Result};
pub use pebble::{
    FeedbackBudget, FeedbackRound, PebbleConfig, PebbleProgress, PebbleReport, PebbleStats,
    RewardTracePoint, reward_correlation, reward_trace, run_pebble,
};
pub use pebble_hooks::{PebbleHooks, PlainPebble, Transition};
pub use pebble_loop::Pebble;
pub use preference::{
    Answer, LabelCounts, PreferenceBuffer, Query, QueryBatch, SegmentStarts, StoredPair,
    TrajectoryStore,
};
pub use query::{
    QuerySelection, disagreement_scores, entropy_scores, kcenter_greedy, select_queries, top_m,
};
pub use reward_model::{
    REWARD_FORMAT, REWARD_JSON, REWARD_TENSORS, RewardEnsemble, RewardModelConfig,
    RewardModelMetadata, RewardTrainStats,
};
pub use state_entropy::{
    IntrinsicRewardStats, KNN_CHUNK, RunningStatUpdate, kth_nearest_distances,
    pairwise_sq_distances, state_entropy_reward,
};
pub use teacher::{
    BadLine, FileTeacher, LabelLine, MAX_LABELS_BYTES, MAX_PENDING_LINE_BYTES, NOISE_MODELS,
    PendingQuery, PendingSegmentData, ScriptedTeacher, SilentWait, Teacher, TeacherConfig,
    TeacherContext, TeacherSpec, ThresholdSchedule, WaitForLabels, WaitObserver, append_label,
    pending_path, query_digest, read_labels, read_labels_lenient, read_pending_queries,
    remove_label, run_id, write_labels, write_pending_queries,
};
