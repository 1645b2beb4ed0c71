//! `standup sweep SWEEP.toml --out DIR [--shard i/n] [--resume]`: the learner-runs of a sweep
//! (or of one shard of it), one population per group of runs that can share one, each group's
//! runs flowing through at most `max_learners` slots; writes `DIR/runs.jsonl` and
//! `DIR/table.md` (docs/cli.md). The file format is in [`crate::sweep`].

use crate::gpu::GpuContext;
use crate::results;
use crate::sweep::{describe, Memory, Plan, PlannedRun, Shard, HOST_BUDGET_BYTES};
use crate::train::{BackendChoice, RunOptions, RunSpec};
use clap::Args;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Flags of `standup sweep`.
#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// The sweep file (TOML: task, config, seeds, max_learners, tables base and sweep.SECTION).
    pub sweep: PathBuf,
    /// Output directory (created if missing); required unless --dry-run.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run shard i of n (0 ≤ i < n): runs i, i + n, i + 2n, … of the sweep. Without it,
    /// SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT set the shard when present.
    #[arg(long)]
    pub shard: Option<String>,
    /// Skip learner-runs already in DIR/runs.jsonl; refused when it holds runs of a
    /// configuration the sweep does not have (another file, --trials).
    #[arg(long)]
    pub resume: bool,
    /// Print the expansion, the populations and the memory per learner; run nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Trial budget per learner (overrides schedule.trials of the base; a swept
    /// schedule.trials wins).
    #[arg(long)]
    pub trials: Option<u32>,
    /// Most learners held at once: each population's runs flow through this many slots,
    /// each taking the next run when its learner finishes (overrides the file's
    /// max_learners; default: as many as fit in 24 GiB, and on the GPU within the adapter's
    /// limits).
    #[arg(long)]
    pub max_learners: Option<usize>,
    /// Backend: auto | cpu | gpu.
    #[arg(long, value_enum, default_value_t = BackendChoice::Auto, hide_possible_values = true)]
    pub backend: BackendChoice,
    /// Let --backend gpu or auto take a software adapter (device type Cpu, e.g. Mesa's
    /// lavapipe), which they refuse otherwise.
    #[arg(long)]
    pub allow_software_adapter: bool,
    /// CPU worker threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// GPU backend: once at most N learners of a population are still running, the CPU
    /// backend finishes them (default: the CPU thread count on a software adapter, 0 on a
    /// hardware GPU).
    #[arg(long, value_name = "N")]
    pub gpu_tail: Option<usize>,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
}

/// The shard from `--shard`, else from Slurm's job-array variables, else the whole sweep.
pub fn shard_of(flag: Option<&str>) -> crate::Result<Shard> {
    match flag {
        Some(s) => Shard::parse(s),
        None => Ok(Shard::from_env(|k| std::env::var(k).ok())?.unwrap_or(Shard::ALL)),
    }
}

/// Run `standup sweep`.
pub fn run(a: &SweepArgs) -> crate::Result<()> {
    let shard = shard_of(a.shard.as_deref())?;
    let choice = a.backend;
    crate::population::cpu::check_threads(a.threads)?;
    let mut overrides = Vec::new();
    if let Some(t) = a.trials {
        if t == 0 {
            return Err(crate::Error::bad("--trials 0: must be ≥ 1"));
        }
        overrides.push(format!("schedule.trials={t}"));
    }
    if a.max_learners == Some(0) {
        return Err(crate::Error::bad("--max-learners 0: must be ≥ 1"));
    }
    if a.out.is_none() && !a.dry_run {
        return Err(crate::Error::bad(
            "--out DIR is required (or --dry-run to print the plan)",
        ));
    }
    let plan = Plan::load(&a.sweep, &overrides)?;
    let memory = plan.memory()?;
    let gpu = crate::train::gpu_for(choice, a.allow_software_adapter, true)
        .ok()
        .flatten();
    // The default population size fits in 24 GiB and in the memory free now.
    let budget = crate::sweep::available_memory()
        .unwrap_or(HOST_BUDGET_BYTES)
        .min(HOST_BUDGET_BYTES);
    let host_max = memory.max_host(budget).max(1);
    let gpu_max = gpu.as_ref().map(|c| memory.max_gpu(&c.limits, None).max(1));
    let max_learners = a
        .max_learners
        .or(plan.max_learners)
        .unwrap_or_else(|| gpu_max.unwrap_or(u64::MAX).min(host_max) as usize);
    let runs = plan.shard_runs(shard);
    let pops = plan.populations(&runs);
    if a.dry_run {
        out!(
            "{}",
            dry_run_text(
                &plan,
                shard,
                &runs,
                &pops,
                max_learners,
                &memory,
                gpu.as_ref()
            )
        );
        return Ok(());
    }
    drop(gpu);
    if let Some(largest) = pops.iter().map(|p| p.len().min(max_learners)).max() {
        crate::sweep::check_population_memory(
            &format!("population of {largest} learners (max_learners {max_learners})"),
            largest as u64,
            memory.host,
        )?;
    }
    let dir = a.out.as_deref().expect("checked above");
    let runs_path = dir.join("runs.jsonl");
    std::fs::create_dir_all(dir)
        .map_err(|err| crate::Error::bad(format!("--out {}: {err}", dir.display())))?;
    // One writer per directory, for the whole command.
    let _lock = crate::lock::DirLock::acquire(dir)?;
    if runs_path.exists() && !a.resume {
        return Err(crate::Error::bad(format!(
            "{} exists; pass --resume to skip the runs it holds, or choose another --out",
            runs_path.display()
        )));
    }
    let skip: HashSet<String> = if a.resume {
        let records = results::read_records(&runs_path)?;
        let mine: HashSet<String> = plan.configs.iter().map(|c| c.hash.clone()).collect();
        crate::cli::train::refuse_other_configurations(
            &runs_path,
            &records,
            &mine,
            &format!(
                "the {} configurations of {}",
                mine.len(),
                plan.path.display()
            ),
        )?;
        records.into_iter().map(|r| r.run_id).collect()
    } else {
        HashSet::new()
    };
    crate::cli::train::check_output_path(
        &dir.join("table.md"),
        false,
        "the table is written there",
    )?;
    // runs.jsonl exists from here on, empty for a shard with no runs (so that merging every
    // shard's directory works however many shards there are), its end repaired.
    drop(results::Appender::open(&runs_path)?);
    let opts = RunOptions {
        out: Some(dir.to_path_buf()),
        threads: a.threads,
        gpu_tail: a.gpu_tail,
        slots: Some(max_learners),
        progress: !a.quiet,
        log_trials: false,
        save_policies: false,
        skip: HashSet::new(),
        backend: choice,
        allow_software_adapter: a.allow_software_adapter,
        trace: None,
    };
    let mut new_runs = 0usize;
    let mut successes = 0usize;
    for (k, pop) in pops.iter().enumerate() {
        let todo: Vec<&PlannedRun> = pop.iter().filter(|r| !skip.contains(&r.run_id)).collect();
        if todo.is_empty() {
            continue;
        }
        let specs: Vec<RunSpec> = todo.iter().map(|r| plan.run_spec(r)).collect();
        let configs: HashSet<usize> = todo.iter().map(|r| r.config).collect();
        let task = plan.task_of(pop)?;
        let start = Instant::now();
        let recs = task.run_population(&specs, &opts)?;
        let wall = start.elapsed().as_secs_f64();
        let sim: f64 = recs.iter().map(|r| r.sim_seconds).sum();
        new_runs += recs.len();
        successes += recs.iter().filter(|r| r.success).count();
        if !a.quiet {
            eprintln!(
                "standup: population {}/{}: {} learner-runs through {} slots, {} \
                 configurations: {sim:.0} sim-s in {wall:.2} s wall, {:.0} sim-s/s",
                k + 1,
                pops.len(),
                specs.len(),
                specs.len().min(max_learners),
                configs.len(),
                sim / wall.max(1e-9)
            );
        }
    }
    crate::report::write_table(dir)?;
    if !a.quiet {
        eprintln!(
            "{}: shard {shard}: {successes}/{new_runs} new runs succeeded ({} skipped as \
             done); table in {}",
            plan.path.display(),
            runs.len() - new_runs,
            Path::new(dir).join("table.md").display()
        );
    }
    Ok(())
}

/// The `--dry-run` report.
fn dry_run_text(
    plan: &Plan,
    shard: Shard,
    runs: &[PlannedRun],
    pops: &[Vec<PlannedRun>],
    max_learners: usize,
    memory: &Memory,
    gpu: Option<&GpuContext>,
) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let total = plan.configs.len() * plan.seeds.len();
    let _ = writeln!(
        s,
        "sweep {}: task {}, {} configurations × {} seeds = {total} learner-runs",
        plan.path.display(),
        plan.task,
        plan.configs.len(),
        plan.seeds.len()
    );
    for axis in &plan.axes {
        let vals: Vec<String> = axis.values.iter().map(|v| v.to_string()).collect();
        let _ = writeln!(s, "axis {} = [{}]", axis.key, vals.join(", "));
    }
    let _ = writeln!(
        s,
        "shard {shard}: {} learner-runs in {} populations, each through at most \
         {max_learners} learner slots (max_learners: a slot takes the next run when its \
         learner finishes)",
        runs.len(),
        pops.len()
    );
    let _ = writeln!(s, "configuration,config_hash,runs_in_shard,values");
    for (c, conf) in plan.configs.iter().enumerate() {
        let n = runs.iter().filter(|r| r.config == c).count();
        let _ = writeln!(
            s,
            "{},{},{n},\"{}\"",
            c + 1,
            conf.hash,
            describe(&conf.values).replace('"', "\"\"")
        );
    }
    for (k, p) in pops.iter().enumerate() {
        let configs: HashSet<usize> = p.iter().map(|r| r.config).collect();
        let _ = writeln!(
            s,
            "population {}: {} learner-runs through {} slots, {} configurations",
            k + 1,
            p.len(),
            p.len().min(max_learners),
            configs.len()
        );
    }
    let _ = writeln!(
        s,
        "memory per learner: host {} bytes (CPU backend); GPU {} bytes ({})",
        memory.host,
        memory.gpu_total(),
        memory
            .gpu_buffers
            .iter()
            .map(|(n, b)| format!("{n} {b}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        s,
        "largest population in 24 GiB of RAM: {} learners",
        memory.max_host(HOST_BUDGET_BYTES)
    );
    // The GPU backend splits a population into chunks of learners, each of its buffers one
    // binding: the binding limit bounds a learner, the device's memory the population.
    let largest = pops
        .iter()
        .map(|p| p.len().min(max_learners))
        .max()
        .unwrap_or(0) as u64;
    let split = |per_chunk: u64| match crate::gpu::chunks_of(largest, per_chunk) {
        0 => "one learner does not fit".to_string(),
        1 => format!("{per_chunk} learners per binding, so 1 binding per buffer"),
        k => format!("{per_chunk} learners per binding, so {k} bindings per buffer"),
    };
    let cap = crate::gpu::MAX_BINDING_BYTES;
    let vulkan = memory.gpu_chunk_with(cap, 65535);
    let _ = writeln!(
        s,
        "GPU memory of the largest population here ({largest} learners): {} bytes, bounded by \
         the device's memory (wgpu does not report it)",
        largest * memory.gpu_total()
    );
    let _ = writeln!(
        s,
        "on a Vulkan or DX12 GPU (wgpu's cap of {cap} bytes per binding): {}",
        split(vulkan)
    );
    let webgpu = wgpu::Limits::default();
    let _ = writeln!(
        s,
        "at WebGPU's default limits ({} MiB per binding): {}",
        webgpu
            .max_storage_buffer_binding_size
            .min(webgpu.max_buffer_size)
            >> 20,
        split(memory.gpu_chunk(&webgpu))
    );
    let _ = writeln!(
        s,
        "largest population on any Vulkan or DX12 GPU with 80 GB of memory (wgpu's cap of \
         {cap} bytes per binding, {} learners per binding): {} learners",
        vulkan,
        if vulkan == 0 {
            0
        } else {
            80_000_000_000 / memory.gpu_total().max(1)
        }
    );
    if let Some(ctx) = gpu {
        let _ = writeln!(
            s,
            "on {} (its limits: {} bytes per binding): {}",
            ctx.adapter_name(),
            ctx.binding_bytes(),
            split(memory.gpu_chunk(&ctx.limits))
        );
    }
    s
}
