//! `standup`: Morimoto & Doya (IROS 1998), "Reinforcement learning of dynamic motor
//! sequence: learning to stand up", reproduced as a population trainer.
//!
//! Module map (the paper's parts; the model is docs/model.md):
//! - [`robot`]: the plant — Table 1 parameters, kinematics, equations of motion, contact,
//!   PD servo, integrator; an f64 reference and the f32 batched form.
//! - [`rng`]: counter-based randomness shared by every backend.
//! - [`gsbf`]: Gaussian softmax basis function networks over flat buffers.
//! - [`learner`]: continuous-time TD actor–critic.
//! - [`task`]: what is rewarded (pendulum, plain, …).
//! - [`population`]: population buffers and backends.
//! - [`results`], [`report`]: run records and tables; [`lock`]: one writer per output
//!   directory.
//! - [`policy`], [`replay`], [`plot`]: saved networks, their replay, and pictures.
//! - [`sweep`]: sweep files, their expansion into learner-runs, shards and populations.
//! - [`cli`]: the command-line interface (thin; every command calls the library).

// Index loops over small fixed arrays are kept: the Rust kernels mirror the WGSL line by line.
#![allow(clippy::needless_range_loop)]

pub mod atomic_write;
pub mod bench;
pub mod cli;
pub mod config;
pub mod error;
pub mod evaluate;
pub mod feasibility;
pub mod gpu;
pub mod gsbf;
pub mod learner;
pub mod lock;
pub mod plot;
pub mod policy;
pub mod population;
pub mod replay;
pub mod report;
pub mod results;
pub mod rng;
pub mod robot;
pub mod sweep;
pub mod task;
pub mod train;

pub use error::{Error, Result};
