//! The training driver: one population of learner-runs on one task, from backend choice to
//! the records. Used by `standup train`, `standup sweep` and `standup reproduce` alike.

use crate::gpu::GpuContext;
use crate::learner::status;
use crate::population::cpu::CpuBackend;
use crate::population::experiment::{Experiment, TASKS};
use crate::population::gpu::{GpuBackend, GpuTask};
use crate::population::{Backend, Event, LearnerSpec, Population};
use crate::results::{self, Appender, RunRecord};
use crate::task::hierarchical::Hierarchical;
use crate::task::plain::Plain;
use crate::task::Task;
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

/// Parse `A..B` (half-open) into seeds.
pub fn parse_seeds(s: &str) -> crate::Result<Vec<u32>> {
    let bad = || {
        crate::Error::bad(format!(
            "--seeds {s}: expected a half-open range A..B with A < B, e.g. 0..16"
        ))
    };
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: u32 = a.trim().parse().map_err(|_| bad())?;
    let b: u32 = b.trim().parse().map_err(|_| bad())?;
    if a >= b {
        return Err(bad());
    }
    if (b - a) as u64 > crate::sweep::MAX_RUNS {
        return Err(crate::Error::bad(format!(
            "--seeds {s}: {} seeds; at most {}",
            b - a,
            crate::sweep::MAX_RUNS
        )));
    }
    Ok((a..b).collect())
}

/// Options of a training run that do not change its results.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Where to write runs.jsonl (and trials.jsonl, table.md); None: nowhere.
    pub out: Option<PathBuf>,
    /// CPU threads (0: one per core).
    pub threads: usize,
    /// Progress bar.
    pub progress: bool,
    /// Write trials.jsonl.
    pub log_trials: bool,
    /// Run ids to skip.
    pub skip: std::collections::HashSet<String>,
    /// Which backend advances the population.
    pub backend: BackendChoice,
    /// Save final networks and their evaluation (DIR/policies/).
    pub save_policies: bool,
}

/// `--backend`: which backend advances a population.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum BackendChoice {
    /// The multi-threaded CPU backend.
    #[default]
    Cpu,
    /// The GPU backend; an error when no adapter exists.
    Gpu,
    /// The GPU backend on a hardware adapter, else the CPU backend with a one-line notice. A
    /// software adapter (Mesa's lavapipe, device type Cpu) counts as none: the CPU backend is
    /// faster than the same WGSL on it.
    Auto,
}

impl BackendChoice {
    /// Parse `auto | cpu | gpu`.
    pub fn parse(s: &str) -> crate::Result<BackendChoice> {
        match s {
            "auto" => Ok(BackendChoice::Auto),
            "cpu" => Ok(BackendChoice::Cpu),
            "gpu" => Ok(BackendChoice::Gpu),
            b => Err(crate::Error::bad(format!(
                "--backend {b}: one of auto, cpu, gpu"
            ))),
        }
    }
}

/// The GPU a population runs on by `choice`, if any: the one rule of every command. `Gpu`
/// wants an adapter (an error without one); `Auto` takes a hardware adapter and otherwise
/// none, saying why on stderr unless `quiet`.
pub fn gpu_for(choice: BackendChoice, quiet: bool) -> crate::Result<Option<GpuContext>> {
    Ok(match choice {
        BackendChoice::Cpu => None,
        BackendChoice::Gpu => Some(GpuContext::new()?),
        BackendChoice::Auto => match GpuContext::new() {
            Ok(ctx) if ctx.info.device_type != wgpu::DeviceType::Cpu => Some(ctx),
            Ok(ctx) => {
                if !quiet {
                    eprintln!(
                        "standup: {} is a software adapter; using the CPU backend",
                        ctx.adapter_name()
                    );
                }
                None
            }
            Err(e) => {
                if !quiet {
                    eprintln!("standup: {e}; using the CPU backend");
                }
                None
            }
        },
    })
}

/// The backend for a population, by `choice` ([`gpu_for`]); says which once on stderr unless
/// `quiet`.
pub fn open_backend<T: GpuTask + 'static>(
    choice: BackendChoice,
    threads: usize,
    pop: &Population<T>,
    quiet: bool,
) -> crate::Result<Box<dyn Backend<T>>> {
    let backend: Box<dyn Backend<T>> = match gpu_for(choice, quiet)? {
        Some(ctx) => Box::new(GpuBackend::new(ctx, pop)?),
        None => Box::new(CpuBackend::new(threads)?),
    };
    if !quiet {
        eprintln!(
            "standup: backend {} on {}",
            backend.name(),
            backend.adapter()
        );
    }
    Ok(backend)
}

/// The `params` object of an experiment's records: everything that determines a run.
pub fn params_json(e: &Experiment, task: &dyn Task) -> crate::Result<serde_json::Value> {
    let h = e.learner.resolve(task)?;
    let mut p = serde_json::json!({
        "task": e.task,
        "learner": h,
        "schedule": e.schedule,
    });
    match e.task.as_str() {
        "pendulum" => p["pendulum"] = section(&e.pendulum)?,
        "hierarchical" | "hierarchical-learned" => {
            p["robot"] = section(&e.robot)?;
            p["plain"] = section(&e.plain)?;
            p["hierarchical"] = section(&e.hierarchical)?;
            if e.task == "hierarchical-learned" {
                p["upper"] = section(&e.upper)?;
            }
        }
        _ => {
            p["robot"] = section(&e.robot)?;
            p["plain"] = section(&e.plain)?;
        }
    }
    Ok(p)
}

/// A config section as JSON.
fn section<T: serde::Serialize>(v: &T) -> crate::Result<serde_json::Value> {
    serde_json::to_value(v).map_err(|e| crate::Error::Other(anyhow::anyhow!(e)))
}

/// One learner-run of a population: the learner to create and how its record is named.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Seed, hyperparameters and schedule.
    pub learner: LearnerSpec,
    /// The record's `run_id`.
    pub run_id: String,
    /// The record's `config_hash`.
    pub config_hash: String,
    /// The record's `params` (shared by the runs of one configuration).
    pub params: Arc<serde_json::Value>,
}

/// Train one learner per seed on `task` with the experiment's settings; returns the records
/// in the order the learners finished (ties in seed order), and writes them when asked.
pub fn train<T: GpuTask + 'static>(
    task: T,
    e: &Experiment,
    seeds: &[u32],
    opts: &RunOptions,
) -> crate::Result<Vec<RunRecord>> {
    let params = Arc::new(params_json(e, &task)?);
    let hash = results::config_hash(&params);
    let name = task.name();
    let runs: Vec<RunSpec> = seeds
        .iter()
        .map(|&seed| RunSpec {
            learner: LearnerSpec {
                seed,
                hyper: e.learner.clone(),
                schedule: e.schedule,
            },
            run_id: results::run_id(name, &hash, seed),
            config_hash: hash.clone(),
            params: params.clone(),
        })
        .filter(|r| !opts.skip.contains(&r.run_id))
        .collect();
    let out = run_population(task, &runs, opts)?;
    if let Some(dir) = &opts.out {
        crate::report::write_table(dir)?;
    }
    Ok(out)
}

/// Run one population of learner-runs (any mix of hyperparameters and schedules) on `task`
/// until every learner has finished; returns the records in the order the learners finished
/// (ties in population order), each appended to `opts.out/runs.jsonl` as it finishes.
/// `opts.skip` is not consulted: the caller chooses the runs.
pub fn run_population<T: GpuTask + 'static>(
    task: T,
    runs: &[RunSpec],
    opts: &RunOptions,
) -> crate::Result<Vec<RunRecord>> {
    let name = task.name();
    let specs: Vec<LearnerSpec> = runs.iter().map(|r| r.learner.clone()).collect();
    let mut pop = Population::new(task, &specs)?;
    // A learned upper level plans every learner's first trial before the backend takes the
    // state, and each next trial as the last one's end comes in.
    let mut upper = pop.task.upper().map(|(p, last)| {
        let seeds: Vec<u32> = specs.iter().map(|s| s.seed).collect();
        crate::upper::Scheduler::new(p, last, &seeds)
    });
    if let Some(s) = upper.as_mut() {
        for i in 0..pop.len() {
            let w = s.plan_trial(i, 0);
            pop.write_plant(i, crate::task::hierarchical::PLAN_OFFSET, &w);
        }
    }
    let mut backend = open_backend(opts.backend, opts.threads, &pop, !opts.progress)?;
    let adapter = backend.adapter();
    let backend_name = backend.name();
    let mut appender = match &opts.out {
        Some(dir) => Some(Appender::open(&dir.join("runs.jsonl"))?),
        None => None,
    };
    let mut trial_log = match (&opts.out, opts.log_trials) {
        (Some(dir), true) => Some(std::io::BufWriter::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(dir.join("trials.jsonl"))?,
        )),
        _ => None,
    };
    let bar = if opts.progress {
        indicatif::ProgressBar::new(pop.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} learners finished, {msg}, ETA {eta}",
        )
        .expect("valid template"),
    );
    let start = Instant::now();
    // Δt of each learner (a population may mix them); a call advances about one trial of the
    // learner with the smallest step.
    let dts: Vec<f64> = pop.hypers.iter().map(|h| h.dt as f64).collect();
    let dt_min = dts.iter().copied().fold(f64::INFINITY, f64::min);
    let steps_per_call = if dts.is_empty() {
        1
    } else {
        ((pop.task.trial_seconds() / dt_min as f32).ceil() as u32).max(1)
    };
    let mut recorded = vec![false; pop.len()];
    // Per learner: the best trial's peak head (m) and longest hold (control steps).
    let mut best: Vec<Option<crate::task::Progress>> = vec![None; pop.len()];
    let mut out = Vec::new();
    let mut successes = 0;
    while !pop.all_finished() {
        backend.run(&mut pop, steps_per_call);
        let sim: f64 = pop
            .counters
            .iter()
            .zip(&dts)
            .map(|(c, dt)| c.total_steps as f64 * dt)
            .sum::<f64>();
        bar.set_message(format!(
            "{successes} succeeded, {:.0} sim-s/s",
            sim / start.elapsed().as_secs_f64().max(1e-9)
        ));
        let events = pop.take_events();
        for (i, ev) in &events {
            if let Event::TrialEnded {
                progress: Some(p), ..
            } = ev
            {
                let b = best[*i].get_or_insert(*p);
                b.peak_head = b.peak_head.max(p.peak_head);
                b.hold_steps = b.hold_steps.max(p.hold_steps);
            }
        }
        if let Some(s) = upper.as_mut() {
            for (i, ev) in &events {
                match *ev {
                    Event::SubtaskReached { subtask, .. } => s.subtask_reached(*i, subtask),
                    Event::TrialEnded { trial, success, .. } => {
                        let more = !pop.finished(*i);
                        if let Some(w) = s.trial_ended(*i, trial, success, more) {
                            let o = crate::task::hierarchical::PLAN_OFFSET;
                            backend.write_plant(&mut pop, *i, o, &w);
                        }
                    }
                    Event::Diverged { .. } => {}
                }
            }
        }
        if let Some(w) = trial_log.as_mut() {
            let names = results::network_names(pop.layout.n_pairs);
            for (i, ev) in &events {
                let mut line = serde_json::json!({"run_id": runs[*i].run_id, "event": ev});
                if let Event::TrialEnded {
                    units, progress, ..
                } = ev
                {
                    // Units per network when the trial ended.
                    let units: serde_json::Map<String, serde_json::Value> = names
                        .iter()
                        .enumerate()
                        .map(|(k, n)| (n.clone(), units[k].into()))
                        .collect();
                    line["units"] = units.into();
                    if let Some(p) = progress {
                        line["peak_head"] = micro(p.peak_head as f64).into();
                        line["hold_seconds"] = hold_seconds(p, dts[*i]).into();
                    }
                }
                writeln!(w, "{line}")?;
            }
            w.flush()?;
        }
        for i in 0..pop.len() {
            if recorded[i] || !pop.finished(i) {
                continue;
            }
            recorded[i] = true;
            let c = pop.counters[i];
            let (success, tts, t3, trials, units, refusals, outcome, div) =
                results::from_counters(&c, pop.layout.n_pairs);
            successes += success as u32;
            let mut rec = RunRecord {
                run_id: runs[i].run_id.clone(),
                task: name.to_string(),
                seed: c.seed,
                config_hash: runs[i].config_hash.clone(),
                params: (*runs[i].params).clone(),
                success,
                trials_to_success: tts,
                trials_to_three: t3,
                trials,
                units,
                capacity_refusals: refusals,
                outcome: outcome.to_string(),
                diverged_at_step: div,
                sim_seconds: c.total_steps as f64 * dts[i],
                wall_seconds: start.elapsed().as_secs_f64(),
                backend: backend_name.into(),
                adapter: adapter.clone(),
                version: env!("CARGO_PKG_VERSION").into(),
                final_eval: None,
                upper: upper.as_ref().map(|s| s.record(i)),
                best_head: best[i].map(|p| p.peak_head),
                longest_hold: best[i].map(|p| hold_seconds(&p, dts[i]) as f32),
            };
            if let (true, Some(dir)) = (opts.save_policies, &opts.out) {
                let nets = backend.learner_nets(&pop, i);
                let eval = crate::replay::save_final(dir, &pop.layout, &nets, &c, &rec)?;
                rec.final_eval = Some(eval);
            }
            if let Some(a) = appender.as_mut() {
                a.append(&rec)?;
            }
            out.push(rec);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    debug_assert!(pop.counters.iter().all(|c| c.status != status::RUNNING));
    Ok(out)
}

/// A hold of `p.hold_steps` control steps of `dt` seconds, in seconds.
fn hold_seconds(p: &crate::task::Progress, dt: f64) -> f64 {
    micro(p.hold_steps as f64 * dt)
}

/// Rounded to 1e-6, so that the logs print the short decimal a value is (a hold of 85 steps
/// of an f32 Δt = 0.01 is 0.85 s, not 0.8499999810).
fn micro(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// A task of any kind, for the commands' dispatch (the population itself is generic).
pub trait AnyTask {
    /// The task as the learner sees it.
    fn as_task(&self) -> &dyn Task;
    /// The `params` object of the experiment's records on this task.
    fn params(&self, e: &Experiment) -> crate::Result<serde_json::Value>;
    /// Train one learner per seed ([`train`]).
    fn train(
        self: Box<Self>,
        e: &Experiment,
        seeds: &[u32],
        opts: &RunOptions,
    ) -> crate::Result<Vec<RunRecord>>;
    /// Run one population of learner-runs ([`run_population`]).
    fn run_population(
        self: Box<Self>,
        runs: &[RunSpec],
        opts: &RunOptions,
    ) -> crate::Result<Vec<RunRecord>>;
}

impl<T: GpuTask + 'static> AnyTask for T {
    fn as_task(&self) -> &dyn Task {
        self
    }
    fn params(&self, e: &Experiment) -> crate::Result<serde_json::Value> {
        params_json(e, self)
    }
    fn train(
        self: Box<Self>,
        e: &Experiment,
        seeds: &[u32],
        opts: &RunOptions,
    ) -> crate::Result<Vec<RunRecord>> {
        train(*self, e, seeds, opts)
    }
    fn run_population(
        self: Box<Self>,
        runs: &[RunSpec],
        opts: &RunOptions,
    ) -> crate::Result<Vec<RunRecord>> {
        run_population(*self, runs, opts)
    }
}

/// The task an experiment names, built and validated (its plant and x(0) included).
pub fn build_task(e: &Experiment) -> crate::Result<Box<dyn AnyTask>> {
    let dt = e.learner.dt as f64;
    Ok(match e.task.as_str() {
        "pendulum" => Box::new(e.pendulum.clone()),
        "plain" => Box::new(Plain::new(e.plain.clone(), e.robot.clone(), dt)?),
        "grid" => Box::new(Plain::grid(e.plain.clone(), e.robot.clone(), dt)?),
        "hierarchical" => Box::new(Hierarchical::new(
            e.hierarchical.clone(),
            e.plain.clone(),
            e.robot.clone(),
            dt,
        )?),
        "hierarchical-learned" => Box::new(Hierarchical::learned(
            e.hierarchical.clone(),
            e.upper.clone(),
            e.plain.clone(),
            e.robot.clone(),
            dt,
        )?),
        t => {
            return Err(crate::Error::bad(format!(
                "task {t}: unknown; one of {}",
                TASKS.join(", ")
            )))
        }
    })
}
