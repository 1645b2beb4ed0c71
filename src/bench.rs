//! Throughput measurement behind `standup bench` (docs/cli.md): simulated robot-seconds
//! advanced per wall second, summed over all learners.
//!
//! Every mode measures the code that `standup train` runs: `physics` steps the plain task's
//! plant ([`crate::task::plain::Plain`]) control step by control step with a fixed command,
//! in groups of [`LANES`] robots side by side ([`Task::advance_many`], as the CPU backend
//! steps its learners' robots); the learning modes run [`crate::population::run_group`] with the
//! task's training hyperparameters, optionally from networks pre-grown to K units
//! ([`prefill`]), a trial of control steps per call by default (as `train` calls its backend).
//! The fixed-grid modes (`pendulum`, `grid`) learn on their full grids from the first step, so
//! they take no K ([`grid_units`]).

use crate::population::{Backend, Population};
use crate::robot::lane::LANES;
use crate::robot::RobotParams;
use crate::task::{hierarchical, plain, Task};
use crate::task::{StepEnd, Transition};
use arrayvec::ArrayVec;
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
    /// Active units per network at the start of the measurement (0: empty networks, the
    /// first trials of a run; mode `physics`: 0, no networks).
    pub units: usize,
    /// Control steps per backend call.
    pub steps_per_call: u32,
    pub sim_seconds_per_second: f64,
    pub wall_seconds: f64,
}

/// Units per network of a fixed-grid mode's default configuration (`pendulum` 225, `grid`
/// 13,230), or None for a mode whose networks grow.
pub fn grid_units(mode: &str) -> Option<usize> {
    let kind = crate::config::TaskKind::parse(mode)?;
    let h = crate::config::Experiment::for_task(kind).learner;
    (h.basis == crate::learner::Basis::Grid).then(|| h.grid_n.iter().map(|&n| n as usize).product())
}

/// What one learning measurement runs.
#[derive(Clone, Copy, Debug)]
pub struct LearningBench<'a> {
    /// plain | hierarchical | hierarchical-learned | pendulum | grid.
    pub mode: &'a str,
    pub learners: usize,
    /// CPU worker threads (for the GPU: the threads that pre-grow the networks).
    pub threads: usize,
    /// Wall seconds of the timed part.
    pub seconds: f64,
    /// Pre-grow every network to this many active units (None or 0: start empty).
    pub units: Option<usize>,
    /// Control steps per backend call (None: one trial, as `train`).
    pub steps_per_call: Option<u32>,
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
pub(crate) fn thread_pool(threads: usize) -> crate::Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| crate::Error::Other(anyhow::anyhow!("cannot start {threads} threads: {e}")))
}

/// Control steps `train` gives one backend call: one trial of the task.
pub(crate) fn trial_steps(task: &dyn Task, dt: f64) -> u32 {
    ((task.trial_seconds() / dt as f32).ceil() as u32).max(1)
}

/// Advance every robot `steps` control steps of the plain task with the command `u`, on the
/// threads of `pool`: the plant path of training ([`Task::advance_many`] over groups of
/// [`LANES`] robots, then [`Task::observe`] of each, in contiguous blocks, a few per thread).
/// Trial ends are ignored.
pub(crate) fn advance_all(
    pool: &rayon::ThreadPool,
    task: &plain::Plain,
    states: &mut [f32],
    u: [f32; 2],
    steps: u32,
    dt: f32,
) {
    let len = task.state_len();
    let n = states.len() / len;
    let block = n
        .div_ceil(4 * pool.current_num_threads())
        .next_multiple_of(LANES);
    pool.install(|| {
        states.par_chunks_mut(block * len).for_each(|st| {
            let mut obs = [0.0f32; 6];
            let mut out = [Transition {
                reward: 0.0,
                end: StepEnd::Running,
                success: false,
            }; LANES];
            for group in st.chunks_mut(LANES * len) {
                for _ in 0..steps {
                    let mut refs: ArrayVec<&mut [f32], LANES> =
                        group.chunks_exact_mut(len).collect();
                    let m = refs.len();
                    task.advance_many(
                        &mut refs,
                        &[&u[..]; LANES][..m],
                        &[0; LANES][..m],
                        dt,
                        &mut out,
                    );
                    for s in refs.iter() {
                        task.observe(s, 0, &mut obs);
                    }
                }
            }
        })
    });
}

/// Mode `physics` on the CPU: the plain task's plant under a command that holds the initial
/// set-points (u = 0), no learning, `steps_per_call` control steps per call (default one
/// trial).
pub fn physics_cpu(
    learners: usize,
    threads: usize,
    seconds: f64,
    steps_per_call: Option<u32>,
) -> crate::Result<BenchResult> {
    let hyper = crate::config::Experiment::for_task(crate::config::TaskKind::Plain).learner;
    let dt = hyper.dt as f64;
    let task = plain::Plain::new(plain::PlainParams::default(), RobotParams::default(), dt)?;
    let len = task.state_len();
    let mut states = vec![0.0f32; learners * len];
    for s in states.chunks_exact_mut(len) {
        task.reset(0, 0, s);
    }
    let pool = thread_pool(threads)?;
    let per_call = steps_per_call.unwrap_or_else(|| trial_steps(&task, dt));
    let (calls, wall) = timed(seconds, || {
        advance_all(&pool, &task, &mut states, [0.0; 2], per_call, dt as f32)
    });
    let sim = calls as f64 * per_call as f64 * dt * learners as f64;
    Ok(BenchResult {
        mode: "physics".into(),
        backend: "cpu".into(),
        adapter: cpu_adapter_name(threads),
        learners,
        threads,
        units: 0,
        steps_per_call: per_call,
        sim_seconds_per_second: sim / wall,
        wall_seconds: wall,
    })
}

/// How the CPU backend names itself in records: the processor model and the thread count.
pub(crate) fn cpu_adapter_name(threads: usize) -> String {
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

/// Mode `physics` on the GPU: the robot shader alone (the GPU's plant), servo holding the
/// seated start, 0.1 s (10 control steps) per dispatch.
pub fn physics_gpu(
    ctx: crate::gpu::GpuContext,
    learners: usize,
    seconds: f64,
) -> crate::Result<(BenchResult, crate::gpu::GpuContext)> {
    use crate::robot::{self, Plant, Switches};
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
            units: 0,
            steps_per_call: 10,
            sim_seconds_per_second: sim / wall,
            wall_seconds: wall,
        },
        gpu.ctx,
    ))
}

/// The learners of the learning modes: seeds 0..n, the task's default hyperparameters (those
/// `standup train --task MODE` uses), an unlimited budget (learners restart trials as they
/// fall and never stop), no greedy evaluations; and the control step Δt.
fn learning_specs(mode: &str, n: usize) -> (Vec<crate::population::LearnerSpec>, f64) {
    let hyper = crate::config::Experiment::for_task(
        crate::config::TaskKind::parse(mode).expect("a learning mode is a task"),
    )
    .learner;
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

/// Pre-grow every network of every learner to `k` active units (at most its K_max) with the
/// CPU backend: the learners train with allocation forced on every step (e_max = 0,
/// a_min = 1, K_max = k), so the units lie along the trajectories they visit and the weights
/// have learned as they grew; pairs that no trial reached (later sub-tasks) take a copy of a
/// full pair. Then the training hyperparameters are restored and allocation requests dropped (a
/// copied pair's trace starts afresh when its sub-task begins). Deterministic: the same population gives the same networks.
pub fn prefill<T: Task>(
    backend: &mut crate::population::cpu::CpuBackend,
    pop: &mut Population<T>,
    upper: &mut Option<crate::task::hierarchical::upper::Scheduler>,
    k: usize,
) {
    let saved = pop.params.clone();
    let lay = pop.layout;
    let kc = k.min(lay.critic.capacity) as u32;
    let ka = k.min(lay.actor.capacity) as u32;
    for p in &mut pop.params {
        p.e_max = 0.0;
        p.a_min = 1.0;
        p.k_max_critic = kc.min(p.k_max_critic);
        p.k_max_actor = ka.min(p.k_max_actor);
    }
    let full = |c: &crate::learner::Counters, p: &crate::learner::Params, pair: usize| {
        c.units[2 * pair] >= p.k_max_critic && c.units[2 * pair + 1] >= p.k_max_actor
    };
    // Each step adds at most one unit per network: k + a few trials' worth of steps suffice.
    let limit = 8 * (k as u32 + 1000);
    let mut done = 0;
    while done < limit {
        backend.run(pop, 100);
        done += 100;
        let events = pop.take_events();
        if let Some(s) = upper.as_mut() {
            crate::train::plan_next_trials(s, &events, pop, backend);
        }
        let all = pop
            .counters
            .iter()
            .zip(&pop.params)
            .all(|(c, p)| (0..lay.n_pairs).any(|q| full(c, p, q)));
        if all {
            break;
        }
    }
    let ln = lay.nets_len();
    for (i, p) in saved.into_iter().enumerate() {
        let ctr = &mut pop.counters[i];
        let nets = &mut pop.nets[i * ln..(i + 1) * ln];
        // The fullest pair (the first of the fullest) fills the pairs left short.
        let best = (0..lay.n_pairs)
            .max_by_key(|&q| (ctr.units[2 * q] + ctr.units[2 * q + 1], usize::MAX - q))
            .unwrap_or(0);
        let (bc, _, ba) = lay.pair_offsets(best);
        for q in 0..lay.n_pairs {
            let (c0, _, a0) = lay.pair_offsets(q);
            if q != best && !full(ctr, &pop.params[i], q) {
                nets.copy_within(bc..bc + lay.critic.len(), c0);
                nets.copy_within(ba..ba + lay.actor.len(), a0);
                ctr.units[2 * q] = ctr.units[2 * best];
                ctr.units[2 * q + 1] = ctr.units[2 * best + 1];
            }
        }
        ctr.request = [0; crate::learner::MAX_NETS];
        ctr.refused = [0; crate::learner::MAX_NETS];
        pop.params[i] = p;
    }
}

/// Refuse a measurement of `learners` learners in `mode` that cannot fit in this machine's
/// free memory, before anything is allocated, as `train` refuses such a population.
pub fn check_memory(mode: &str, learners: usize) -> crate::Result<()> {
    let what = format!("--mode {mode} --learners {learners}");
    let per_learner = if mode == "physics" {
        let dt = crate::config::Experiment::for_task(crate::config::TaskKind::Plain)
            .learner
            .dt as f64;
        let task = plain::Plain::new(plain::PlainParams::default(), RobotParams::default(), dt)?;
        4 * task.state_len() as u64
    } else {
        let (specs, dt) = learning_specs(mode, 1);
        let hyper = std::slice::from_ref(&specs[0].hyper);
        let spec = std::mem::size_of::<crate::population::LearnerSpec>() as u64;
        let m = match mode {
            "plain" => {
                let t =
                    plain::Plain::new(plain::PlainParams::default(), RobotParams::default(), dt)?;
                crate::sweep::Memory::of(&t, hyper)?
            }
            "grid" => {
                let t =
                    plain::Plain::grid(plain::PlainParams::default(), RobotParams::default(), dt)?;
                crate::sweep::Memory::of(&t, hyper)?
            }
            "pendulum" => {
                crate::sweep::Memory::of(&crate::task::pendulum::Pendulum::default(), hyper)?
            }
            m => crate::sweep::Memory::of(&hier_task(m, dt)?, hyper)?,
        };
        m.host + spec
    };
    crate::sweep::check_population_memory(&what, learners as u64, per_learner)
}

/// The task of a learning mode.
fn hier_task(mode: &str, dt: f64) -> crate::Result<hierarchical::Hierarchical> {
    let e = crate::config::Experiment::for_task(
        crate::config::TaskKind::parse(mode).expect("a learning mode is a task"),
    );
    if mode == "hierarchical-learned" {
        hierarchical::Hierarchical::learned(e.hierarchical, e.upper, e.plain, e.robot, dt)
    } else {
        hierarchical::Hierarchical::new(e.hierarchical, e.plain, e.robot, dt)
    }
}

/// A learned upper level's scheduler with every learner's first trial planned.
fn scheduler<T: crate::train::Trainable>(
    pop: &mut Population<T>,
) -> Option<crate::task::hierarchical::upper::Scheduler> {
    let (p, last) = pop.task.upper().map(|(p, last)| (p.clone(), last))?;
    let seeds: Vec<u32> = pop.counters.iter().map(|c| c.seed).collect();
    let mut s = crate::task::hierarchical::upper::Scheduler::new(&p, last, &seeds);
    for i in 0..pop.len() {
        let w = s.plan_trial(i, 0);
        pop.write_plant(i, hierarchical::PLAN_OFFSET, &w);
    }
    Some(s)
}

/// Time `backend` on `pop`: `per_call` control steps per call, events taken (and a learned
/// upper level's plans written) after each call, as `train` does; returns (sim-s/s, wall s).
/// Simulated time is counted from the learners' own step counters (a planned learner waits at
/// each trial end for its next plan, so a call may advance it fewer than `per_call` steps).
fn drive<T: Task>(
    backend: &mut dyn Backend<T>,
    pop: &mut Population<T>,
    upper: &mut Option<crate::task::hierarchical::upper::Scheduler>,
    per_call: u32,
    seconds: f64,
    dt: f64,
) -> (f64, f64) {
    let steps = |pop: &Population<T>| {
        pop.counters
            .iter()
            .map(|c| c.total_steps as u64)
            .sum::<u64>()
    };
    let mut first = None;
    let (_, wall) = timed(seconds, || {
        backend.run(pop, per_call);
        let events = pop.take_events();
        if let Some(s) = upper.as_mut() {
            crate::train::plan_next_trials(s, &events, pop, backend);
        }
        // The first call is the warm-up, outside the timed part.
        first.get_or_insert_with(|| steps(pop));
    });
    let done = steps(pop) - first.unwrap_or(0);
    (done as f64 * dt / wall, wall)
}

fn result(b: &LearningBench, backend: &str, adapter: String, per_call: u32) -> BenchResult {
    BenchResult {
        mode: b.mode.into(),
        backend: backend.into(),
        adapter,
        learners: b.learners,
        threads: if backend == "cpu" { b.threads } else { 0 },
        units: grid_units(b.mode).unwrap_or(b.units.unwrap_or(0)),
        steps_per_call: per_call,
        sim_seconds_per_second: 0.0,
        wall_seconds: 0.0,
    }
}

/// The learning modes on the CPU: full learning steps (physics sub-steps, both networks, TD
/// updates, unit allocation) with the task's training hyperparameters, from networks of
/// `units` units; learners restart trials as they fall and never stop.
pub fn learning_cpu(b: &LearningBench) -> crate::Result<BenchResult> {
    use crate::population::cpu::CpuBackend;
    fn go<T: crate::train::Trainable>(b: &LearningBench, task: T) -> crate::Result<BenchResult> {
        let (specs, dt) = learning_specs(b.mode, b.learners);
        let mut backend = CpuBackend::new(b.threads)?;
        let per_call = b.steps_per_call.unwrap_or_else(|| trial_steps(&task, dt));
        let mut pop = Population::new(task, &specs)?;
        let mut upper = scheduler(&mut pop);
        if let Some(k) = b.units.filter(|&k| k > 0 && grid_units(b.mode).is_none()) {
            prefill(&mut backend, &mut pop, &mut upper, k);
        }
        let (rate, wall) = drive(&mut backend, &mut pop, &mut upper, per_call, b.seconds, dt);
        let mut r = result(b, "cpu", cpu_adapter_name(b.threads), per_call);
        r.sim_seconds_per_second = rate;
        r.wall_seconds = wall;
        Ok(r)
    }
    let dt = learning_specs(b.mode, 0).1;
    match b.mode {
        "plain" => go(
            b,
            plain::Plain::new(plain::PlainParams::default(), RobotParams::default(), dt)?,
        ),
        "grid" => go(
            b,
            plain::Plain::grid(plain::PlainParams::default(), RobotParams::default(), dt)?,
        ),
        "pendulum" => go(b, crate::task::pendulum::Pendulum::default()),
        m => go(b, hier_task(m, dt)?),
    }
}

/// The learning modes on the GPU: the same work as [`learning_cpu`] (networks pre-grown on
/// the CPU, then uploaded), counters and events read back after each call as a training run
/// does.
pub fn learning_gpu(
    ctx: crate::gpu::GpuContext,
    b: &LearningBench,
) -> crate::Result<(BenchResult, crate::gpu::GpuContext)> {
    use crate::population::cpu::CpuBackend;
    use crate::population::gpu::{GpuBackend, GpuTask};
    fn go<T: GpuTask + crate::train::Trainable>(
        ctx: crate::gpu::GpuContext,
        b: &LearningBench,
        task: T,
    ) -> crate::Result<(BenchResult, crate::gpu::GpuContext)> {
        let (specs, dt) = learning_specs(b.mode, b.learners);
        let adapter = ctx.adapter_name();
        let per_call = b.steps_per_call.unwrap_or_else(|| trial_steps(&task, dt));
        let mut pop = Population::new(task, &specs)?;
        let mut upper = scheduler(&mut pop);
        if let Some(k) = b.units.filter(|&k| k > 0 && grid_units(b.mode).is_none()) {
            prefill(&mut CpuBackend::new(b.threads)?, &mut pop, &mut upper, k);
        }
        let mut backend = GpuBackend::new(ctx, &pop)?;
        // The warm-up call compiles the pipeline.
        let (rate, wall) = drive(&mut backend, &mut pop, &mut upper, per_call, b.seconds, dt);
        // A dispatch a software adapter's loop limit cut would make the figure meaningless.
        Backend::<T>::fault(&backend)?;
        let mut r = result(b, "gpu", adapter, per_call);
        r.sim_seconds_per_second = rate;
        r.wall_seconds = wall;
        Ok((r, backend.into_context()))
    }
    let dt = learning_specs(b.mode, 0).1;
    match b.mode {
        "plain" => go(
            ctx,
            b,
            plain::Plain::new(plain::PlainParams::default(), RobotParams::default(), dt)?,
        ),
        "grid" => go(
            ctx,
            b,
            plain::Plain::grid(plain::PlainParams::default(), RobotParams::default(), dt)?,
        ),
        "pendulum" => go(ctx, b, crate::task::pendulum::Pendulum::default()),
        m => go(ctx, b, hier_task(m, dt)?),
    }
}
