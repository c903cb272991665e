//! Neural-network building blocks: parameters, layers, initialisers, optimisers, checkpoints.

pub mod checkpoint;
pub mod init;
pub mod linear;
pub mod mlp;
pub mod optim;
pub mod params;
pub mod state;
