//! The integration tests, one crate (one binary to link): a module per area, and
//! `tests/common` for what several share.

#[path = "../common/mod.rs"]
mod common;

mod batching;
mod cli_simulate;
mod config;
mod cpu_only;
mod docs;
mod evaluate;
mod feasibility;
mod golden;
mod gpu_chunks;
mod gpu_dispatch;
mod gpu_grid;
mod gpu_learner;
mod gpu_physics;
mod gpu_rng;
mod gpu_train;
mod gpu_units;
mod gsbf;
mod hierarchical;
mod hostile;
mod kernels;
mod learner;
mod limits;
mod modules;
mod pendulum;
mod plain;
mod plot;
mod records;
mod replay;
mod reproduce;
mod robot;
mod robot_integrator;
mod stages;
mod sweep;
mod trace;
mod upper;
