//! The primitive ops, one file per family: forward pass, VJP and JVP side by side.

pub(crate) mod elementwise;
pub(crate) mod layout;
pub(crate) mod matmul;
pub(crate) mod reduce;
pub(crate) mod rowwise;
