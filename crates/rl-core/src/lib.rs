//! Deep-RL building blocks (work in progress).
#![warn(missing_docs)]

mod policy;

pub use policy::{ActMode, Policy};
