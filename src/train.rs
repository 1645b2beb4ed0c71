//! The training driver: one population of learner-runs on one task, from backend choice to
//! the records. Used by `standup train`, `standup sweep` and `standup reproduce` alike.

use crate::config::Experiment;
use crate::gpu::GpuContext;
use crate::learner::status;
use crate::population::cpu::CpuBackend;
use crate::population::gpu::{GpuBackend, GpuTask};
use crate::population::{Backend, Event, LearnerSpec, Population};
use crate::results::{self, Appender, RunRecord};
use crate::task::hierarchical::upper::UpperParams;
use crate::task::hierarchical::Hierarchical;
use crate::task::pendulum::Pendulum;
use crate::task::plain::Plain;
use crate::task::{AnyTask, Task};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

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
    /// `--allow-software-adapter`: a software adapter counts as a GPU ([`gpu_for`]).
    pub allow_software_adapter: bool,
    /// Save final networks and their evaluation (DIR/policies/).
    pub save_policies: bool,
    /// GPU backend: hand the learners still running to the CPU backend once at most this many
    /// remain ([`tail_limit`]); None: the default rule.
    pub gpu_tail: Option<usize>,
    /// Learners held at once (`--slots`): the runs flow through this many population slots,
    /// each refilled with the next run when its learner finishes (continuous batching;
    /// [`run_population`]). None: every run at once. Records do not depend on it.
    pub slots: Option<usize>,
    /// Per-step traces of chosen runs and trials into `out/trace.csv` ([`crate::trace`]);
    /// the traced population runs on the CPU backend. Records do not depend on it.
    pub trace: Option<crate::trace::TraceSpec>,
}

/// How many running learners a GPU population hands to the CPU backend: `requested`, or by
/// default the CPU's thread count on a software adapter (where the same learner runs slower
/// than on the CPU backend, so the last few would set the wall time) and 0 on hardware.
pub fn tail_limit(
    requested: Option<usize>,
    device: Option<wgpu::DeviceType>,
    threads: usize,
) -> usize {
    match (requested, device) {
        (_, None) => 0,
        (Some(n), Some(_)) => n,
        (None, Some(wgpu::DeviceType::Cpu)) => crate::population::cpu::resolve_threads(threads),
        (None, Some(_)) => 0,
    }
}

/// `--backend`: which backend advances a population.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// The GPU backend on a hardware adapter, else the CPU backend with a one-line notice. A
    /// software adapter (Mesa's lavapipe, device type Cpu) counts as none unless
    /// `--allow-software-adapter` is given: the CPU backend is faster than the same WGSL on
    /// it.
    Auto,
    /// The multi-threaded CPU backend.
    #[default]
    Cpu,
    /// The GPU backend; an error when no hardware adapter exists (a software adapter only
    /// with `--allow-software-adapter`).
    Gpu,
}

/// Whether an adapter is a software rasteriser (device type Cpu, e.g. Mesa's lavapipe).
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

/// The GPU a population runs on by `choice`, if any: the one rule of every command. `Gpu`
/// wants a hardware adapter, or a software one when `allow_software` (an error otherwise,
/// naming the adapter); `Auto` takes what `Gpu` would and otherwise none, saying why on
/// stderr unless `quiet`.
pub fn gpu_for(
    choice: BackendChoice,
    allow_software: bool,
    quiet: bool,
) -> crate::Result<Option<GpuContext>> {
    Ok(match choice {
        BackendChoice::Cpu => None,
        BackendChoice::Gpu => {
            let ctx = GpuContext::new()?;
            if is_software(&ctx.info) && !allow_software {
                return Err(crate::Error::bad(format!(
                    "--backend gpu: the adapter found, {}, is a software adapter (it runs the \
                     shaders on the CPU, slower than the CPU backend); pass \
                     --allow-software-adapter to use it anyway, or use --backend cpu",
                    ctx.adapter_name()
                )));
            }
            Some(ctx)
        }
        BackendChoice::Auto => match GpuContext::new() {
            Ok(ctx) if allow_software || !is_software(&ctx.info) => Some(ctx),
            Ok(ctx) => {
                if !quiet {
                    eprintln!(
                        "standup: {} is a software adapter; using the CPU backend \
                         (--allow-software-adapter takes it)",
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

/// What keeps a population off the GPU backend whatever the adapter, if anything: a per-step
/// trace, which only the CPU backend records.
pub(crate) fn gpu_obstacle<T: Task>(pop: &Population<T>) -> Option<String> {
    if let Some(why) = pop.task.gpu_obstacle() {
        return Some(why);
    }
    if pop.tracers.iter().any(|t| t.on()) {
        return Some("a per-step trace (--trace) is recorded by the CPU backend only".into());
    }
    None
}

/// The backend for a population, by `opts.backend` ([`gpu_for`]); says which once on stderr
/// when `opts.progress`. A population the GPU backend cannot run ([`gpu_obstacle`]) takes the CPU backend
/// under `Auto`, with a one-line notice, and is an error under `Gpu`.
pub(crate) fn open_backend<T: GpuTask + 'static>(
    pop: &Population<T>,
    opts: &RunOptions,
) -> crate::Result<Box<dyn Backend<T>>> {
    let quiet = !opts.progress;
    let choice = match (opts.backend, gpu_obstacle(pop)) {
        (BackendChoice::Gpu, Some(why)) => {
            return Err(crate::Error::bad(format!(
                "--backend gpu: {why}; use --backend cpu or --backend auto"
            )))
        }
        (BackendChoice::Auto, Some(why)) => {
            if !quiet {
                eprintln!("standup: {why}; using the CPU backend");
            }
            BackendChoice::Cpu
        }
        (c, _) => c,
    };
    let backend: Box<dyn Backend<T>> = match gpu_for(choice, opts.allow_software_adapter, quiet)? {
        Some(ctx) => Box::new(GpuBackend::new(ctx, pop)?),
        None => Box::new(CpuBackend::new(opts.threads)?),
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

/// A task the driver can train. Every task runs on the CPU backend ([`cpu_backend`]); a task
/// with WGSL kernels ([`GpuTask`]) also on the GPU (`open_backend`), and a task whose trials
/// a learned upper level plans says so here.
pub trait Trainable: Task + Sized + 'static {
    /// The backend for a population of this task by `opts.backend`; says which once on
    /// stderr when `opts.progress`.
    fn backend(pop: &Population<Self>, opts: &RunOptions) -> crate::Result<Box<dyn Backend<Self>>>;
    /// A learned upper level ([`Task::planned`]): its settings and the final sub-goal
    /// posture that ends every plan.
    fn upper(&self) -> Option<(&UpperParams, [f32; 3])> {
        None
    }
}

/// The backend of a task with no GPU kernels: the CPU backend for `cpu` and `auto`; `gpu` is
/// an error naming the task.
pub fn cpu_backend<T: Task + 'static>(
    pop: &Population<T>,
    opts: &RunOptions,
) -> crate::Result<Box<dyn Backend<T>>> {
    if opts.backend == BackendChoice::Gpu {
        return Err(crate::Error::bad(format!(
            "--backend gpu: task {} has no GPU kernels; use --backend cpu or --backend auto",
            pop.task.name()
        )));
    }
    let backend = CpuBackend::new(opts.threads)?;
    if opts.progress {
        eprintln!(
            "standup: backend {} on {}",
            Backend::<T>::name(&backend),
            Backend::<T>::adapter(&backend)
        );
    }
    Ok(Box::new(backend))
}

impl Trainable for Pendulum {
    fn backend(pop: &Population<Self>, opts: &RunOptions) -> crate::Result<Box<dyn Backend<Self>>> {
        open_backend(pop, opts)
    }
}

impl Trainable for Plain {
    fn backend(pop: &Population<Self>, opts: &RunOptions) -> crate::Result<Box<dyn Backend<Self>>> {
        open_backend(pop, opts)
    }
}

impl Trainable for Hierarchical {
    fn backend(pop: &Population<Self>, opts: &RunOptions) -> crate::Result<Box<dyn Backend<Self>>> {
        open_backend(pop, opts)
    }
    fn upper(&self) -> Option<(&UpperParams, [f32; 3])> {
        Hierarchical::upper(self)
    }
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
pub fn train<T: Trainable>(
    task: T,
    e: &Experiment,
    seeds: &[u32],
    opts: &RunOptions,
) -> crate::Result<Vec<RunRecord>> {
    let params = Arc::new(e.task.params_json(e, &task)?);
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
/// (ties in slot order), each appended to `opts.out/runs.jsonl` as it finishes.
/// `opts.skip` is not consulted: the caller chooses the runs.
///
/// The population holds `opts.slots` learners (default: every run): the runs start in
/// order, and when a learner has finished and its record is written, its slot takes the next
/// run (continuous batching: the last few slow learners of a batch do not leave the other
/// threads or workgroups idle while runs wait). A run's record does not depend on the slot
/// it ran in nor on what ran beside it; only the records' order does.
///
/// Every learner is assessed greedily ([`crate::evaluate`]) at the end of every
/// `schedule.eval_every`-th trial, where it waits for the driver, and when its run ends; a
/// learner that has learned stops there when `schedule.stop_when_learned`.
pub fn run_population<T: Trainable>(
    task: T,
    runs: &[RunSpec],
    opts: &RunOptions,
) -> crate::Result<Vec<RunRecord>> {
    let specs: Vec<LearnerSpec> = runs.iter().map(|r| r.learner.clone()).collect();
    if opts.slots == Some(0) {
        return Err(crate::Error::bad("--slots 0: must be ≥ 1"));
    }
    let slots = opts.slots.unwrap_or(specs.len());
    let mut pop = Population::with_slots(task, &specs, slots)?;
    for i in 0..pop.len() {
        pop.tracers[i] = crate::trace::TraceSpec::tracer(opts.trace.as_ref(), specs[i].seed);
    }
    // A learned upper level plans every learner's first trial before the backend takes the
    // state, and each next trial as the last one's end comes in.
    let mut upper = pop.task.upper().map(|(p, last)| {
        let seeds: Vec<u32> = specs[..pop.len()].iter().map(|s| s.seed).collect();
        crate::task::hierarchical::upper::Scheduler::new(p, last, &seeds)
    });
    if let Some(s) = upper.as_mut() {
        for i in 0..pop.len() {
            let w = s.plan_trial(i, 0);
            pop.write_plant(i, crate::task::hierarchical::PLAN_OFFSET, &w);
        }
    }
    let mut backend = T::backend(&pop, opts)?;
    let mut appender = match &opts.out {
        Some(dir) => Some(Appender::open(&dir.join("runs.jsonl"))?),
        None => None,
    };
    let mut trial_log = match (&opts.out, opts.log_trials) {
        (Some(dir), true) => Some(TrialLog::open(
            &dir.join("trials.jsonl"),
            pop.layout.n_pairs,
        )?),
        _ => None,
    };
    let mut trace_log = match (&opts.out, &opts.trace) {
        (Some(dir), Some(_)) => Some(crate::trace::TraceWriter::open(
            &dir.join("trace.csv"),
            pop.layout.dim,
            pop.layout.n_act,
            pop.layout.n_pairs,
        )?),
        _ => None,
    };
    let bar = progress_bar(opts.progress, runs.len());
    let start = Instant::now();
    // Δt of each slot's learner (a population may mix them); a call advances about one trial
    // of the queued run with the smallest step.
    let mut dts: Vec<f64> = pop.hypers.iter().map(|h| h.dt as f64).collect();
    let dt_min = pop
        .queued_params()
        .map(|p| p.dt as f64)
        .fold(f64::INFINITY, f64::min);
    let steps_per_call = if runs.is_empty() {
        1
    } else {
        ((pop.task.trial_seconds() / dt_min as f32).ceil() as u32).max(1)
    };
    let ctx = RecordContext {
        backend: backend.name(),
        adapter: backend.adapter(),
        start,
    };
    let tail = tail_limit(opts.gpu_tail, backend.device_type(), opts.threads);
    // Trials each learner had run when the population moved to the CPU backend (once the
    // queue is empty).
    let mut handed_at: Option<Vec<u32>> = None;
    let mut recorded = vec![false; pop.len()];
    // Per learner: the best trial's peak head (m) and longest hold (control steps).
    let mut best: Vec<Option<crate::task::Progress>> = vec![None; pop.len()];
    let mut judges: Vec<Judge> = (0..pop.len()).map(|_| Judge::default()).collect();
    let mut eval_seconds = 0.0;
    let mut out = Vec::new();
    let (mut successes, mut learned) = (0, 0);
    // Simulated seconds of the runs whose slots took another run since.
    let mut sim_done = 0.0;
    while !pop.all_finished() || pop.pending() > 0 {
        backend.run(&mut pop, steps_per_call);
        backend.fault()?;
        let sim: f64 = sim_done
            + pop
                .counters
                .iter()
                .zip(&dts)
                .map(|(c, dt)| c.total_steps as f64 * dt)
                .sum::<f64>();
        bar.set_message(format!(
            "{learned} learned, {successes} with a successful trial, {:.0} sim-s/s",
            sim / start.elapsed().as_secs_f64().max(1e-9)
        ));
        if let Some(w) = trace_log.as_mut() {
            for i in 0..pop.len() {
                if !pop.tracers[i].rows.is_empty() {
                    let run = &runs[pop.run_of[i]];
                    let seed = pop.counters[i].seed;
                    w.write(&run.run_id, seed, &pop.params[i], &pop.tracers[i].rows)?;
                    pop.tracers[i].rows.clear();
                }
            }
            w.flush()?;
        }
        let events = pop.take_events();
        note_progress(&events, &mut best);
        if let Some(s) = upper.as_mut() {
            plan_next_trials(s, &events, &mut pop, backend.as_mut());
        }
        if let Some(w) = trial_log.as_mut() {
            w.write_events(runs, &pop.run_of, &events, &dts)?;
        }
        // Greedy evaluations: learners waiting at an evaluation trial, and learners whose run
        // has just ended.
        let t0 = Instant::now();
        let mut due: Vec<usize> = events
            .iter()
            .filter_map(|(i, ev)| match ev {
                Event::TrialEnded { trial, .. }
                    if !pop.finished(*i) && pop.params[*i].eval_due(trial + 1) =>
                {
                    Some(*i)
                }
                _ => None,
            })
            .collect();
        due.extend((0..pop.len()).filter(|&i| pop.finished(i) && !recorded[i]));
        due.sort_unstable();
        due.dedup();
        let assessed = assess_learners(&pop, backend.as_ref(), upper.as_ref(), &mut judges, &due);
        for (i, a) in due.iter().zip(assessed) {
            let trials = pop.counters[*i].trial;
            let p = pop.params[*i];
            let j = &mut judges[*i];
            j.curve.push([trials, a.stands, a.tried]);
            if j.learned_at.is_none() && a.learned(p.learned_fraction) {
                j.learned_at = Some(trials);
                learned += 1;
                if p.stop_when_learned.get() && !pop.finished(*i) {
                    backend.finish(&mut pop, *i, status::LEARNED);
                }
            }
            if let Some(w) = trial_log.as_mut() {
                w.write_evaluation(&runs[pop.run_of[*i]].run_id, trials, &a)?;
            }
            j.last = Some(a);
        }
        eval_seconds += t0.elapsed().as_secs_f64();
        for i in 0..pop.len() {
            if recorded[i] || !pop.finished(i) {
                continue;
            }
            recorded[i] = true;
            let run = &runs[pop.run_of[i]];
            let mut rec = record(&pop, i, run, &ctx, &judges[i], best[i], dts[i]);
            if let Some(at) = &handed_at {
                rec.cpu_tail_from_trial = Some(at[i]);
            }
            rec.upper = upper.as_ref().map(|s| s.record(i));
            successes += rec.success as u32;
            if let (true, Some(dir)) = (opts.save_policies, &opts.out) {
                let nets = backend.learner_nets(&pop, i);
                let c = pop.counters[i];
                let eval = crate::replay::save_final(dir, &pop.layout, &nets, &c, &rec)?;
                rec.final_eval = Some(eval);
                rec.saved_policy = Some("final".into());
            }
            if let Some(a) = appender.as_mut() {
                a.append(&rec)?;
            }
            out.push(rec);
            bar.inc(1);
            // The slot takes the next queued run, started as a fresh population starts it.
            let sim = pop.counters[i].total_steps as f64 * dts[i];
            if pop.refill(i).is_some() {
                let seed = pop.counters[i].seed;
                pop.tracers[i] = crate::trace::TraceSpec::tracer(opts.trace.as_ref(), seed);
                sim_done += sim;
                recorded[i] = false;
                best[i] = None;
                judges[i] = Judge::default();
                dts[i] = pop.hypers[i].dt as f64;
                if let Some(s) = upper.as_mut() {
                    s.restart(i, pop.counters[i].seed);
                    let w = s.plan_trial(i, 0);
                    pop.write_plant(i, crate::task::hierarchical::PLAN_OFFSET, &w);
                }
                backend.replace_learner(&mut pop, i);
            }
        }
        // The tail: once few learners remain on a GPU and no run waits, the CPU backend
        // finishes them.
        let running = (0..pop.len()).filter(|&i| !pop.finished(i)).count();
        if handed_at.is_none() && pop.pending() == 0 && running > 0 && running <= tail {
            backend.download(&mut pop);
            backend = Box::new(CpuBackend::new(opts.threads)?);
            handed_at = Some(pop.counters.iter().map(|c| c.trial).collect());
            if opts.progress {
                eprintln!(
                    "standup: {running} learners left; the CPU backend ({}) finishes them",
                    backend.adapter()
                );
            }
        }
    }
    bar.finish_and_clear();
    debug_assert!(pop.counters.iter().all(|c| c.status != status::RUNNING));
    if opts.progress && !out.is_empty() {
        let wall = start.elapsed().as_secs_f64();
        eprintln!(
            "standup: greedy evaluations took {eval_seconds:.1} s of {wall:.1} s ({:.1} %)",
            100.0 * eval_seconds / wall.max(1e-9)
        );
    }
    Ok(out)
}

/// A learner's greedy evaluations so far.
#[derive(Debug, Default)]
struct Judge {
    /// Its start states (x(0) and the perturbed ones), made at its first evaluation.
    starts: Option<Vec<Vec<f32>>>,
    /// (trials run, starts that stood, starts tried) per evaluation.
    curve: Vec<[u32; 3]>,
    /// Trials run at the evaluation where it learned.
    learned_at: Option<u32>,
    /// The latest assessment.
    last: Option<crate::evaluate::Assessment>,
}

/// Assess learners `due` (in parallel), each with its networks as they are now; makes their
/// start states first where missing. A learned upper level's learners follow its greedy plan.
fn assess_learners<T: Task>(
    pop: &Population<T>,
    backend: &dyn Backend<T>,
    upper: Option<&crate::task::hierarchical::upper::Scheduler>,
    judges: &mut [Judge],
    due: &[usize],
) -> Vec<crate::evaluate::Assessment> {
    use rayon::prelude::*;
    let task = &pop.task;
    let missing: Vec<usize> = due
        .iter()
        .copied()
        .filter(|&i| judges[i].starts.is_none())
        .collect();
    let made: Vec<Vec<Vec<f32>>> = missing
        .par_iter()
        .map(|&i| {
            let p = pop.params[i];
            crate::evaluate::starts(task, pop.counters[i].seed, p.eval_starts, p.eval_perturb)
        })
        .collect();
    for (i, s) in missing.into_iter().zip(made) {
        judges[i].starts = Some(s);
    }
    // The networks leave the backend one learner at a time (a GPU reads them back).
    let nets: Vec<Vec<f32>> = due.iter().map(|&i| backend.learner_nets(pop, i)).collect();
    let plans: Vec<Option<Vec<f32>>> = due
        .iter()
        .map(|&i| upper.map(|s| s.greedy_words(i)))
        .collect();
    let lay = pop.layout;
    let judges = &*judges;
    due.par_iter()
        .zip(&nets)
        .zip(&plans)
        .map(|((&i, nets), plan)| {
            let ctr = pop.counters[i];
            let actor = |pair: usize| crate::learner::network(&lay, nets, &ctr, pair, true);
            let prepare = |state: &mut [f32]| {
                if let Some(w) = plan {
                    let o = crate::task::hierarchical::PLAN_OFFSET;
                    state[o..o + w.len()].copy_from_slice(w);
                }
            };
            let mut basis = vec![0.0f32; lay.actor.capacity.max(1)];
            let starts = judges[i].starts.as_deref().expect("made above");
            // A run's last assessment tries every start (its record's stand_fraction).
            let full = pop.finished(i);
            crate::evaluate::assess(
                task,
                &pop.params[i],
                &actor,
                starts,
                &prepare,
                &mut basis,
                full,
            )
        })
        .collect()
}

/// What every record of a population shares.
struct RecordContext {
    backend: &'static str,
    adapter: String,
    start: Instant,
}

/// The record of finished learner i.
fn record<T: Task>(
    pop: &Population<T>,
    i: usize,
    run: &RunSpec,
    ctx: &RecordContext,
    judge: &Judge,
    best: Option<crate::task::Progress>,
    dt: f64,
) -> RunRecord {
    let c = pop.counters[i];
    let (success, tts, t3, trials, units, refusals, outcome, div) =
        results::from_counters(&c, pop.layout.n_pairs);
    let last = judge.last.as_ref();
    RunRecord {
        run_id: run.run_id.clone(),
        task: pop.task.name().to_string(),
        seed: c.seed,
        config_hash: run.config_hash.clone(),
        params: (*run.params).clone(),
        success,
        trials_to_success: tts,
        trials_to_three: t3,
        trials,
        units,
        capacity_refusals: refusals,
        outcome: outcome.to_string(),
        diverged_at_step: div,
        sim_seconds: c.total_steps as f64 * dt,
        wall_seconds: ctx.start.elapsed().as_secs_f64(),
        backend: ctx.backend.into(),
        adapter: ctx.adapter.clone(),
        cpu_tail_from_trial: None,
        version: env!("CARGO_PKG_VERSION").into(),
        final_eval: None,
        upper: None,
        learned: Some(judge.learned_at.is_some()),
        trials_to_learned: judge.learned_at,
        stand_fraction: last.map(|a| a.stand_fraction()),
        stands_from_x0: last.map(|a| a.from_x0.success),
        evaluations: judge.curve.clone(),
        saved_policy: None,
        best_head: best.map(|p| p.peak_head),
        longest_hold: best.map(|p| hold_seconds(&p, dt) as f32),
    }
}

/// Keep each learner's best trial progress (peak head, longest hold).
fn note_progress(events: &[(usize, Event)], best: &mut [Option<crate::task::Progress>]) {
    for (i, ev) in events {
        if let Event::TrialEnded {
            progress: Some(p), ..
        } = ev
        {
            let b = best[*i].get_or_insert(*p);
            b.peak_head = b.peak_head.max(p.peak_head);
            b.hold_steps = b.hold_steps.max(p.hold_steps);
        }
    }
}

/// Feed a learned upper level the events, and write each next trial's plan (also the bench's
/// planning between calls).
pub(crate) fn plan_next_trials<T: Task>(
    s: &mut crate::task::hierarchical::upper::Scheduler,
    events: &[(usize, Event)],
    pop: &mut Population<T>,
    backend: &mut dyn Backend<T>,
) {
    for (i, ev) in events {
        match *ev {
            Event::SubtaskReached { subtask, .. } => s.subtask_reached(*i, subtask),
            Event::TrialEnded { trial, success, .. } => {
                let more = !pop.finished(*i);
                if let Some(w) = s.trial_ended(*i, trial, success, more) {
                    let o = crate::task::hierarchical::PLAN_OFFSET;
                    backend.write_plant(pop, *i, o, &w);
                }
            }
            Event::Diverged { .. } => {}
        }
    }
}

/// The progress bar of a population (hidden without `show`).
fn progress_bar(show: bool, n: usize) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(n as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} learners finished, {msg}, ETA {eta}",
        )
        .expect("valid template"),
    );
    bar
}

/// `trials.jsonl`: one line per event and per greedy evaluation. I/O errors name the file.
struct TrialLog {
    w: std::io::BufWriter<std::fs::File>,
    names: Vec<String>,
    path: std::path::PathBuf,
}

impl TrialLog {
    fn open(path: &std::path::Path, n_pairs: usize) -> crate::Result<TrialLog> {
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| crate::Error::io(path, e))?;
        Ok(TrialLog {
            w: std::io::BufWriter::new(f),
            names: results::network_names(n_pairs),
            path: path.to_path_buf(),
        })
    }

    /// Write one line.
    fn line(&mut self, line: &serde_json::Value) -> crate::Result<()> {
        writeln!(self.w, "{line}").map_err(|e| crate::Error::io(&self.path, e))
    }

    fn flush(&mut self) -> crate::Result<()> {
        self.w.flush().map_err(|e| crate::Error::io(&self.path, e))
    }

    /// The events of a call; slot i holds run `run_of[i]`.
    fn write_events(
        &mut self,
        runs: &[RunSpec],
        run_of: &[usize],
        events: &[(usize, Event)],
        dts: &[f64],
    ) -> crate::Result<()> {
        for (i, ev) in events {
            let run = &runs[run_of[*i]];
            let mut line = serde_json::json!({"run_id": run.run_id, "event": ev});
            if let Event::TrialEnded {
                units, progress, ..
            } = ev
            {
                // Units per network when the trial ended.
                let units: serde_json::Map<String, serde_json::Value> = self
                    .names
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
            self.line(&line)?;
        }
        self.flush()
    }

    /// A greedy evaluation after `trials` trials.
    fn write_evaluation(
        &mut self,
        run_id: &str,
        trials: u32,
        a: &crate::evaluate::Assessment,
    ) -> crate::Result<()> {
        let line = serde_json::json!({
            "run_id": run_id,
            "event": {
                "event": "evaluation",
                "trials": trials,
                "from_x0": a.from_x0.success,
                "stands": a.stands,
                "starts": a.starts,
                "tried": a.tried,
            },
        });
        self.line(&line)?;
        self.flush()
    }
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

impl AnyTask {
    /// Train one learner per seed ([`train`]).
    pub fn train(
        self,
        e: &Experiment,
        seeds: &[u32],
        opts: &RunOptions,
    ) -> crate::Result<Vec<RunRecord>> {
        match self {
            AnyTask::Pendulum(t) => train(t, e, seeds, opts),
            AnyTask::Plain(t) => train(t, e, seeds, opts),
            AnyTask::Hierarchical(t) => train(t, e, seeds, opts),
        }
    }

    /// Run one population of learner-runs ([`run_population`]).
    pub fn run_population(
        self,
        runs: &[RunSpec],
        opts: &RunOptions,
    ) -> crate::Result<Vec<RunRecord>> {
        match self {
            AnyTask::Pendulum(t) => run_population(t, runs, opts),
            AnyTask::Plain(t) => run_population(t, runs, opts),
            AnyTask::Hierarchical(t) => run_population(t, runs, opts),
        }
    }
}
