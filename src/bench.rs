//! Throughput measurement behind `standup bench` (docs/cli.md): simulated robot-seconds
//! advanced per wall second, summed over all learners.

use crate::robot::lanes::{self, LANES};
use crate::robot::{self, Plant, RobotParams, RobotState, Switches};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// One line of `standup bench --json`.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    pub mode: String,
    pub backend: String,
    pub adapter: String,
    pub learners: usize,
    pub threads: usize,
    pub sim_seconds_per_second: f64,
    pub wall_seconds: f64,
}

/// Call `work` once to warm up, then repeatedly for at least `seconds` of wall time (at least
/// once); returns (timed calls, wall seconds).
fn timed(seconds: f64, mut work: impl FnMut()) -> (u64, f64) {
    work();
    let t0 = Instant::now();
    let mut calls = 0u64;
    while calls == 0 || t0.elapsed().as_secs_f64() < seconds {
        work();
        calls += 1;
    }
    (calls, t0.elapsed().as_secs_f64())
}

/// A rayon pool of exactly `threads` threads (built once per measurement, not per step).
pub fn thread_pool(threads: usize) -> crate::Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| crate::Error::Other(anyhow::anyhow!("cannot start {threads} threads: {e}")))
}

/// Advance every robot `substeps` physics sub-steps with the shared plant and its own
/// set-points, on the threads of `pool`, eight robots at a time ([`lanes`]). Robots are split
/// into contiguous chunks (whole groups of eight), a few per thread.
pub fn advance_all(
    pool: &rayon::ThreadPool,
    plant: &Plant,
    states: &mut [RobotState],
    targets: &[[f32; 2]],
    substeps: u32,
) {
    let groups = states.len().div_ceil(LANES);
    let chunk = LANES * groups.div_ceil(4 * pool.current_num_threads()).max(1);
    pool.install(|| {
        states
            .par_chunks_mut(chunk)
            .zip(targets.par_chunks(chunk))
            .for_each(|(st, tg)| {
                for (s, t) in st.chunks_mut(LANES).zip(tg.chunks(LANES)) {
                    lanes::advance(plant, s, t, substeps);
                }
            })
    });
}

/// Mode `physics` on the CPU: the servo holds the seated initial state, no learning.
pub fn physics_cpu(learners: usize, threads: usize, seconds: f64) -> crate::Result<BenchResult> {
    let p = RobotParams::default();
    let plant = Plant::new(&p, Switches::default());
    let start = robot::initial_state(&p, &plant);
    let mut states = vec![start; learners];
    let targets = vec![robot::initial_target(&p); learners];
    let pool = thread_pool(threads)?;
    // One call advances every robot 0.1 s, so per-call overhead is negligible at any size.
    let per_call = robot::substeps_per_control(0.1, p.dt_sim);
    let (calls, wall) = timed(seconds, || {
        advance_all(&pool, &plant, &mut states, &targets, per_call)
    });
    let sim = calls as f64 * per_call as f64 * p.dt_sim * learners as f64;
    Ok(BenchResult {
        mode: "physics".into(),
        backend: "cpu".into(),
        adapter: cpu_adapter_name(threads),
        learners,
        threads,
        sim_seconds_per_second: sim / wall,
        wall_seconds: wall,
    })
}

/// How the CPU backend names itself in records: the processor model and the thread count.
pub fn cpu_adapter_name(threads: usize) -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    format!("{model} ({threads} threads)")
}

/// Mode `physics` on the GPU: the same work as [`physics_cpu`], one dispatch per 0.1 s.
pub fn physics_gpu(
    ctx: crate::gpu::GpuContext,
    learners: usize,
    seconds: f64,
) -> crate::Result<(BenchResult, crate::gpu::GpuContext)> {
    let p = RobotParams::default();
    let plant = Plant::new(&p, Switches::default());
    let start = robot::initial_state(&p, &plant);
    let adapter = ctx.adapter_name();
    let gpu = crate::gpu::GpuPhysics::new(
        ctx,
        &vec![plant; learners],
        &vec![start; learners],
        &vec![robot::initial_target(&p); learners],
    )?;
    let per_call = robot::substeps_per_control(0.1, p.dt_sim);
    // The warm-up call compiles the pipeline.
    let (calls, wall) = timed(seconds, || {
        gpu.advance(per_call);
        gpu.wait();
    });
    let sim = calls as f64 * per_call as f64 * p.dt_sim * learners as f64;
    Ok((
        BenchResult {
            mode: "physics".into(),
            backend: "gpu".into(),
            adapter,
            learners,
            threads: 0,
            sim_seconds_per_second: sim / wall,
            wall_seconds: wall,
        },
        gpu.ctx,
    ))
}

/// The learners of the learning modes: seeds 0..n, the task's default hyperparameters (those
/// `standup train --task MODE` uses), an unlimited budget (learners restart trials as they
/// fall and never stop); and the control step Δt.
fn learning_specs(mode: &str, n: usize) -> (Vec<crate::population::LearnerSpec>, f64) {
    let hyper = crate::population::experiment::Experiment::for_task(mode).learner;
    let schedule = crate::learner::Schedule {
        trials: u32::MAX,
        stop_at_success: false,
        chunk: 1,
        // The bench runs no evaluations (`train`'s cost of them is reported apart).
        eval_every: 0,
        ..Default::default()
    };
    let specs = (0..n as u32)
        .map(|seed| crate::population::LearnerSpec {
            seed,
            hyper: hyper.clone(),
            schedule,
        })
        .collect();
    (specs, hyper.dt as f64)
}

/// Modes `plain` and `hierarchical` on the CPU: full learning steps (physics sub-steps, both
/// networks, TD updates, unit allocation) with the default hyperparameters; learners restart
/// trials as they fall and never stop (an unlimited budget).
pub fn learning_cpu(
    mode: &str,
    learners: usize,
    threads: usize,
    seconds: f64,
) -> crate::Result<BenchResult> {
    use crate::population::{cpu::CpuBackend, Backend, Population};
    use crate::task::{hierarchical, plain};
    let (specs, dt) = learning_specs(mode, learners);
    let mut backend = CpuBackend::new(threads)?;
    fn measure<T: crate::task::Task>(
        backend: &mut CpuBackend,
        pop: &mut Population<T>,
        seconds: f64,
        dt: f64,
    ) -> (f64, f64) {
        let per_call = 100u32;
        let (calls, wall) = timed(seconds, || {
            backend.run(pop, per_call);
            pop.take_events();
        });
        (
            calls as f64 * per_call as f64 * dt * pop.len() as f64 / wall,
            wall,
        )
    }
    let robot = RobotParams::default();
    let (rate, wall) = match mode {
        "plain" => {
            let task = plain::Plain::new(plain::PlainParams::default(), robot, dt)?;
            measure(
                &mut backend,
                &mut Population::new(task, &specs)?,
                seconds,
                dt,
            )
        }
        _ => {
            let task = hierarchical::Hierarchical::new(
                hierarchical::HierarchicalParams::default(),
                plain::PlainParams::default(),
                robot,
                dt,
            )?;
            measure(
                &mut backend,
                &mut Population::new(task, &specs)?,
                seconds,
                dt,
            )
        }
    };
    Ok(BenchResult {
        mode: mode.into(),
        backend: "cpu".into(),
        adapter: cpu_adapter_name(threads),
        learners,
        threads,
        sim_seconds_per_second: rate,
        wall_seconds: wall,
    })
}

/// Modes `plain` and `hierarchical` on the GPU: the same work as [`learning_cpu`] (full
/// learning steps, unlimited budget), 10 control steps (one dispatch) per call, counters and
/// events read back after each call as a training run does. (Fewer steps per call than the
/// CPU's 100, so that one call stays short on a software adapter.)
pub fn learning_gpu(
    ctx: crate::gpu::GpuContext,
    mode: &str,
    learners: usize,
    seconds: f64,
) -> crate::Result<(BenchResult, crate::gpu::GpuContext)> {
    use crate::population::gpu::{GpuBackend, GpuTask};
    use crate::population::{Backend, Population};
    use crate::task::{hierarchical, plain};
    let (specs, dt) = learning_specs(mode, learners);
    let adapter = ctx.adapter_name();
    fn measure<T: GpuTask>(
        ctx: crate::gpu::GpuContext,
        pop: &mut Population<T>,
        seconds: f64,
        dt: f64,
    ) -> crate::Result<(f64, f64, crate::gpu::GpuContext)> {
        let mut backend = GpuBackend::new(ctx, pop)?;
        let per_call = 10u32;
        // The warm-up call compiles the pipeline.
        let (calls, wall) = timed(seconds, || {
            backend.run(pop, per_call);
            pop.take_events();
        });
        let rate = calls as f64 * per_call as f64 * dt * pop.len() as f64 / wall;
        Ok((rate, wall, backend.into_context()))
    }
    let robot = RobotParams::default();
    let (rate, wall, ctx) = match mode {
        "plain" => {
            let task = plain::Plain::new(plain::PlainParams::default(), robot, dt)?;
            measure(ctx, &mut Population::new(task, &specs)?, seconds, dt)?
        }
        _ => {
            let task = hierarchical::Hierarchical::new(
                hierarchical::HierarchicalParams::default(),
                plain::PlainParams::default(),
                robot,
                dt,
            )?;
            measure(ctx, &mut Population::new(task, &specs)?, seconds, dt)?
        }
    };
    Ok((
        BenchResult {
            mode: mode.into(),
            backend: "gpu".into(),
            adapter,
            learners,
            threads: 0,
            sim_seconds_per_second: rate,
            wall_seconds: wall,
        },
        ctx,
    ))
}
