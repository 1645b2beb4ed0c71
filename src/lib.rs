//! `standup`: Morimoto & Doya (IROS 1998), "Reinforcement learning of dynamic motor
//! sequence: learning to stand up", reproduced as a population trainer.
//!
//! The API a program trains through, re-exported here: a configuration ([`Experiment`],
//! read with [`Experiment::load`], its task a [`TaskKind`]), the driver ([`train()`],
//! [`run_population`], [`BackendChoice`], [`RunOptions`], [`Trainable`] for a task of one's
//! own), the population and its backends ([`Population`], [`Backend`], [`CpuBackend`],
//! [`GpuBackend`]), the records ([`RunRecord`]), saved networks ([`Policy`]), their replay
//! ([`replay::replay`]) and pictures ([`plot`]).
//!
//! Module map (the paper's parts; the model is docs/model.md, the files docs/layout.md):
//! - [`robot`]: the plant — Table 1 parameters, kinematics, equations of motion, contact,
//!   PD servo, integrator; an f64 reference and the f32 batched form.
//! - [`rng`]: counter-based randomness shared by every backend.
//! - [`gsbf`]: Gaussian softmax basis function networks over flat buffers.
//! - [`learner`]: continuous-time TD actor–critic.
//! - [`task`]: what is rewarded (pendulum, plain, hierarchical with its upper level).
//! - [`config`]: the configuration of a population, every task's defaults and sections.
//! - [`population`]: population buffers and backends; [`gpu`]: the wgpu plumbing.
//! - [`train`](mod@train): the training driver; [`evaluate`]: greedy evaluations.
//! - [`results`], [`report`]: run records and tables; [`lock`]: one writer per output
//!   directory; [`atomic_write`]: whole-file writes.
//! - [`policy`], [`replay`], [`plot`]: saved networks, their replay, and pictures.
//! - [`sweep`]: sweep files, their expansion into learner-runs, shards and populations.
//! - [`feasibility`]: the search that settled whether the robot can stand up.
//! - `cli`, `bench`: the command-line interface (thin; every command calls the library) and
//!   its throughput measurements; public for the binary, not part of the API.

// Index loops over small fixed arrays are kept: the Rust kernels mirror the WGSL line by line.
#![allow(clippy::needless_range_loop)]

/// Notes and progress on stderr: `eprintln!` that drops a failed write instead of panicking.
/// A closed or full stderr (`2>&1 | head -c1`, `2>/dev/full`) must never cost a run, and a
/// note is all such a write carries. Defined before the modules, this macro shadows the
/// standard one in every module of the library.
macro_rules! eprintln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

pub mod atomic_write;
#[doc(hidden)]
pub mod bench;
#[doc(hidden)]
pub mod cli;
pub mod config;
pub(crate) mod error;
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
pub mod trace;
pub mod train;

pub use config::{Experiment, TaskKind};
pub use error::{Error, Result};
pub use policy::Policy;
pub use population::cpu::CpuBackend;
pub use population::gpu::GpuBackend;
pub use population::{Backend, Population};
pub use results::RunRecord;
pub use train::{run_population, train, BackendChoice, RunOptions, Trainable};
