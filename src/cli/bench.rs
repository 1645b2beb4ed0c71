//! `standup bench`: throughput of the backends (docs/cli.md).

use crate::bench::{self, BenchResult};
use clap::Args;

/// Flags of `standup bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// One JSON object per line instead of a table.
    #[arg(long)]
    pub json: bool,
    /// auto | cpu | gpu (default: every backend this machine has).
    #[arg(long)]
    pub backend: Option<String>,
    /// Let --backend gpu or auto take a software adapter (device type Cpu, e.g. Mesa's
    /// lavapipe), which they refuse otherwise.
    #[arg(long)]
    pub allow_software_adapter: bool,
    /// Comma-separated modes: physics, plain, hierarchical, hierarchical-learned, and the
    /// fixed grids pendulum and grid (default: every mode).
    #[arg(long, value_delimiter = ',')]
    pub mode: Vec<String>,
    /// Comma-separated population sizes [default: 1,64,1024,4096].
    #[arg(long, value_delimiter = ',', hide_default_value = true, default_values_t = [1usize, 64, 1024, 4096])]
    pub learners: Vec<usize>,
    /// Comma-separated CPU thread counts (default: 1 and all cores).
    #[arg(long, value_delimiter = ',')]
    pub threads: Vec<usize>,
    /// Comma-separated unit counts: learning modes start from networks pre-grown to K active
    /// units per network (0: empty networks, a run's first trials).
    #[arg(long, value_delimiter = ',', default_values_t = [0usize])]
    pub units: Vec<usize>,
    /// Control steps per backend call (default: one trial, as `standup train` calls it).
    #[arg(long)]
    pub steps_per_call: Option<u32>,
    /// Print the GPU adapter wgpu offers (name, device type, driver), the limits the GPU
    /// backend depends on and, per task, the learners one binding holds and the GPU bytes per
    /// learner (a population is split into bindings of that many learners, up to the device's
    /// memory), as one JSON object, and exit.
    #[arg(long)]
    pub adapter_info: bool,
    /// Wall seconds per measurement.
    #[arg(long, default_value_t = 2.0, value_parser = super::args::parse_positive)]
    pub seconds: f64,
}

/// Modes that exist.
pub const MODES: [&str; 6] = [
    "physics",
    "plain",
    "hierarchical",
    "hierarchical-learned",
    "pendulum",
    "grid",
];

/// Run `standup bench`.
pub fn run(a: &BenchArgs) -> crate::Result<()> {
    if a.adapter_info {
        let ctx = crate::gpu::GpuContext::new()?;
        outln!("{}", adapter_info(&ctx)?);
        return Ok(());
    }
    let modes: Vec<String> = if a.mode.is_empty() {
        MODES.iter().map(|s| s.to_string()).collect()
    } else {
        a.mode.clone()
    };
    for m in &modes {
        if !MODES.contains(&m.as_str()) {
            return Err(crate::Error::bad(format!(
                "--mode {m}: unknown mode; allowed: {}",
                MODES.join(", ")
            )));
        }
    }
    let (want_cpu, want_gpu, gpu_required) = match a.backend.as_deref() {
        None => (true, true, false),
        Some("auto") => (true, true, false),
        Some("cpu") => (true, false, false),
        Some("gpu") => (false, true, true),
        Some(other) => {
            return Err(crate::Error::bad(format!(
                "--backend {other}: allowed: auto, cpu, gpu"
            )))
        }
    };
    if let Some(&n) = a.learners.iter().find(|&&n| n == 0) {
        return Err(crate::Error::bad(format!("--learners {n}: must be >= 1")));
    }
    for m in &modes {
        for &n in &a.learners {
            bench::check_memory(m, n)?;
        }
    }
    if a.steps_per_call == Some(0) {
        return Err(crate::Error::bad("--steps-per-call 0: must be >= 1"));
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = if a.threads.is_empty() {
        let mut t = vec![1, cores];
        t.dedup();
        t
    } else {
        a.threads.clone()
    };
    if let Some(&t) = threads.iter().find(|&&t| t == 0) {
        return Err(crate::Error::bad(format!("--threads {t}: must be >= 1")));
    }
    for &t in &threads {
        crate::population::cpu::check_threads(t)?;
    }
    if !a.json {
        outln!(
            "{:<20} {:<4} {:>8} {:>7} {:>5} {:>5} {:>14} {:>7}  adapter",
            "mode",
            "bk",
            "learners",
            "threads",
            "units",
            "steps",
            "sim-s/s",
            "wall-s"
        );
    }
    // The GPU by the one backend rule: `gpu` requires one, the default takes one if there is.
    let mut gpu = if want_gpu {
        let choice = if gpu_required {
            crate::train::BackendChoice::Gpu
        } else {
            crate::train::BackendChoice::Auto
        };
        let ctx = crate::train::gpu_for(choice, a.allow_software_adapter, false)?;
        if let Some(ctx) = &ctx {
            eprintln!("standup: GPU adapter {}", ctx.adapter_name());
        }
        ctx
    } else {
        None
    };
    for mode in &modes {
        // Physics has no networks and a fixed grid is full from the start: one row per size,
        // whatever --units.
        let fixed = mode == "physics" || bench::grid_units(mode).is_some();
        let units: &[usize] = if fixed { &[0] } else { &a.units };
        for &k in units {
            for &n in &a.learners {
                let b = bench::LearningBench {
                    mode,
                    learners: n,
                    threads: cores,
                    seconds: a.seconds,
                    units: Some(k),
                    steps_per_call: a.steps_per_call,
                };
                if want_cpu {
                    for &t in &threads {
                        let r = match mode.as_str() {
                            "physics" => bench::physics_cpu(n, t, a.seconds, a.steps_per_call)?,
                            _ => bench::learning_cpu(&bench::LearningBench { threads: t, ..b })?,
                        };
                        print_result(&r, a.json)?;
                    }
                }
                if let Some(ctx) = gpu.take() {
                    if mode == "physics" {
                        let (r, ctx) = bench::physics_gpu(ctx, n, a.seconds)?;
                        print_result(&r, a.json)?;
                        gpu = Some(ctx);
                        continue;
                    }
                    // A population too large for the adapter's buffers is reported and skipped
                    // (the context is opened again for the next size).
                    match bench::learning_gpu(ctx, &b) {
                        Ok((r, ctx)) => {
                            print_result(&r, a.json)?;
                            gpu = Some(ctx);
                        }
                        Err(e) => {
                            eprintln!("standup: {mode} on the GPU with {n} learners: {e}");
                            gpu = Some(crate::gpu::GpuContext::new()?);
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

fn print_result(r: &BenchResult, json: bool) -> crate::Result<()> {
    if json {
        outln!(
            "{}",
            serde_json::to_string(r).expect("bench result serialises")
        );
    } else {
        outln!(
            "{:<20} {:<4} {:>8} {:>7} {:>5} {:>5} {:>14.1} {:>7.2}  {}",
            r.mode,
            r.backend,
            r.learners,
            r.threads,
            r.units,
            r.steps_per_call,
            r.sim_seconds_per_second,
            r.wall_seconds,
            r.adapter
        );
    }
    Ok(())
}

/// The `--adapter-info` object: the adapter, its limits, and per task (default configuration)
/// the learners one binding per buffer holds and the GPU bytes per learner (a population is
/// split into chunks of that many learners, bounded by the device's memory).
fn adapter_info(ctx: &crate::gpu::GpuContext) -> crate::Result<serde_json::Value> {
    let l = &ctx.limits;
    let mut max = serde_json::Map::new();
    for task in crate::config::TaskKind::ALL {
        let e = crate::config::Experiment::load(task, None, &[])?;
        let t = task.build(&e)?;
        let m = crate::sweep::Memory::of(t.as_task(), std::slice::from_ref(&e.learner))?;
        max.insert(
            task.name().to_string(),
            serde_json::json!({
                "learners_per_binding": m.gpu_chunk(l),
                "gpu_bytes_per_learner": m.gpu_total(),
            }),
        );
    }
    Ok(serde_json::json!({
        "adapter": ctx.adapter_name(),
        "name": ctx.info.name,
        "backend": format!("{:?}", ctx.info.backend),
        "device_type": format!("{:?}", ctx.info.device_type),
        "software": crate::train::is_software(&ctx.info),
        "driver": ctx.info.driver,
        "driver_info": ctx.info.driver_info,
        "vendor": ctx.info.vendor,
        "device": ctx.info.device,
        "limits": {
            "max_storage_buffer_binding_size": l.max_storage_buffer_binding_size,
            "max_buffer_size": l.max_buffer_size,
            "max_storage_buffers_per_shader_stage": l.max_storage_buffers_per_shader_stage,
            "max_compute_workgroups_per_dimension": l.max_compute_workgroups_per_dimension,
            "max_compute_invocations_per_workgroup": l.max_compute_invocations_per_workgroup,
            "max_compute_workgroup_storage_size": l.max_compute_workgroup_storage_size,
        },
        "wgpu_binding_cap": crate::gpu::MAX_BINDING_BYTES,
        "population_bound": "the device's memory (wgpu does not report it): a population is \
            split into chunks of learners_per_binding learners, each of its buffers one binding",
        "tasks": max,
    }))
}
