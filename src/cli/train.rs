//! `standup train`: one population of learners on one task; writes `DIR/runs.jsonl` and
//! `DIR/table.md`. The driver itself is [`crate::train`](mod@crate::train).

use crate::config::parse_seeds;
use crate::config::{Experiment, TaskKind};
use crate::lock::DirLock;
use crate::results;
use crate::train::{BackendChoice, RunOptions};
use clap::Args;
use std::path::{Path, PathBuf};

/// Flags of `standup train`.
#[derive(Debug, Clone, Args)]
pub struct TrainArgs {
    /// Task: pendulum | plain | grid | hierarchical | hierarchical-learned.
    #[arg(long, value_enum, hide_possible_values = true)]
    pub task: TaskKind,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Seeds: a half-open range A..B, a count N (0..N) or a list 1,5,9 (default 0..16).
    #[arg(long, conflicts_with = "learners")]
    pub seeds: Option<String>,
    /// Number of learners, seeds 0..N.
    #[arg(long)]
    pub learners: Option<u32>,
    /// Trial budget per learner (overrides schedule.trials).
    #[arg(long)]
    pub trials: Option<u32>,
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
    /// Hold at most N learners at once: the runs flow through N slots, each taking the next
    /// run when its learner finishes (continuous batching; default: every run at once).
    /// Records do not depend on it, only their order in runs.jsonl.
    #[arg(long, value_name = "N")]
    pub slots: Option<usize>,
    /// TOML configuration file: any of the task's keys (`standup config TASK` prints them
    /// all with their defaults); keys of sections the task does not read are refused.
    #[arg(long)]
    pub config: Option<String>,
    /// Override one configuration value, e.g. --set learner.eta_v=2 or --set
    /// robot.hip_max=200deg (radians and SI, or degrees with deg; repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Skip learner-runs already in DIR/runs.jsonl; refused when it holds runs of another
    /// configuration (another task, --trials, --set or --config).
    #[arg(long)]
    pub resume: bool,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Also write every trial's end to DIR/trials.jsonl.
    #[arg(long)]
    pub log_trials: bool,
    /// Save each run's final networks in DIR/policies/RUN_ID.policy, with a noise-free
    /// evaluation trial (recorded as `final_eval` in runs.jsonl), for `standup replay`.
    #[arg(long)]
    pub save_policies: bool,
    /// Record every control step of the runs with these seeds (the seeds syntax) in
    /// DIR/trace.csv: V, δ, σ, the actor's output, noise and step, the command before and
    /// after the squash, the sub-task, units and refused allocations per network. Runs on
    /// the CPU backend; the records are those of an untraced run.
    #[arg(long, value_name = "SEEDS")]
    pub trace: Option<String>,
    /// With --trace: only these trials (0-based, as in trials.jsonl; the seeds syntax, e.g.
    /// 0..5 or 0,99,999; default: every trial).
    #[arg(long, value_name = "TRIALS", requires = "trace")]
    pub trace_trials: Option<String>,
}

/// Run `standup train`; returns the config hash of its runs (the same for every seed).
/// `--resume` continues the same configuration only ([`refuse_other_configurations`]).
pub fn run(a: &TrainArgs) -> crate::Result<String> {
    run_with(a, false)
}

/// [`run`] for `standup reproduce`, whose experiment folders keep the runs of earlier
/// defaults beside the current ones (it reads only the current configuration's runs back):
/// `--resume` there adds this configuration's missing runs whatever else the file holds.
pub fn run_beside_other_configurations(a: &TrainArgs) -> crate::Result<String> {
    run_with(a, true)
}

/// Refuse `--resume` into a `runs.jsonl` that holds runs of another configuration (another
/// task, `--trials`, `--set` or `--config`): it would run every seed again and leave two
/// experiments in one file. `mine` is the set of config hashes this command runs (a config
/// hash covers the task); `what` names them in the message.
pub(crate) fn refuse_other_configurations(
    runs: &std::path::Path,
    records: &[results::RunRecord],
    mine: &std::collections::HashSet<String>,
    what: &str,
) -> crate::Result<()> {
    let mut other: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
    for r in records {
        if !mine.contains(&r.config_hash) {
            *other
                .entry((r.task.as_str(), r.config_hash.as_str()))
                .or_default() += 1;
        }
    }
    if other.is_empty() {
        return Ok(());
    }
    let list: Vec<String> = other
        .iter()
        .map(|((t, h), n)| format!("{t} config {h} ({n} runs)"))
        .collect();
    Err(crate::Error::bad(format!(
        "--resume: {} holds runs of another configuration than {what}: {}. --resume only adds \
         the missing runs of the same configuration: give it the options of the recorded runs \
         (standup table {} lists their config hashes), or choose another --out for the new \
         configuration",
        runs.display(),
        list.join(", "),
        runs.parent()
            .map_or(".".into(), |d| d.display().to_string())
    )))
}

/// Refuse an output path that a command would fail to write only after its training:
/// `path` must be a file or missing (`dir` false), or a directory or missing (`dir` true).
pub(crate) fn check_output_path(path: &std::path::Path, dir: bool, why: &str) -> crate::Result<()> {
    match std::fs::metadata(path) {
        Ok(m) if m.is_dir() != dir => Err(crate::Error::bad(format!(
            "{}: {} ({why}); move it away, or choose another --out",
            path.display(),
            if dir {
                "not a directory"
            } else {
                "a directory"
            }
        ))),
        _ => Ok(()),
    }
}

fn run_with(a: &TrainArgs, beside_others: bool) -> crate::Result<String> {
    let backend = a.backend;
    crate::population::cpu::check_threads(a.threads)?;
    if a.slots == Some(0) {
        return Err(crate::Error::bad("--slots 0: must be ≥ 1"));
    }
    let seeds = match (&a.seeds, a.learners) {
        (Some(s), _) => parse_seeds(s)?,
        (None, Some(0)) => return Err(crate::Error::bad("--learners 0: must be ≥ 1")),
        (None, Some(n)) if n as u64 > crate::config::MAX_RUNS => {
            return Err(crate::Error::bad(format!(
                "--learners {n}: at most {}",
                crate::config::MAX_RUNS
            )))
        }
        (None, Some(n)) => (0..n).collect(),
        (None, None) => (0..16).collect(),
    };
    let trace = match &a.trace {
        Some(s) => Some(crate::trace::TraceSpec::parse(
            s,
            a.trace_trials.as_deref(),
        )?),
        None => None,
    };
    if let Some(t) = &trace {
        let missing: Vec<String> = t
            .seeds
            .iter()
            .filter(|s| !seeds.contains(s))
            .map(u32::to_string)
            .collect();
        if !missing.is_empty() {
            return Err(crate::Error::bad(format!(
                "--trace {}: seed {} is not among the runs' seeds (--seeds takes a count N as \
                 0..N; --trace names seeds themselves)",
                a.trace.as_deref().unwrap_or(""),
                missing.join(", ")
            )));
        }
    }
    if trace.is_some() && backend == BackendChoice::Gpu {
        return Err(crate::Error::bad(
            "--trace: a per-step trace is recorded by the CPU backend only; use --backend cpu \
             or --backend auto",
        ));
    }
    let mut e = Experiment::load(a.task, a.config.as_deref(), &a.sets)?;
    if let Some(t) = a.trials {
        if t == 0 {
            return Err(crate::Error::bad("--trials 0: must be ≥ 1"));
        }
        e.schedule.trials = t;
    }
    // Validate everything (the task's plant and x(0) included) before touching the output
    // directory.
    let task = e.task.build(&e)?;
    let params = e.task.params_json(&e, task.as_task())?;
    // The whole population (its slots) is allocated at once: refuse one that cannot fit.
    let memory = crate::sweep::Memory::of(task.as_task(), std::slice::from_ref(&e.learner))?;
    let what = match (&a.seeds, a.learners) {
        (Some(s), _) => format!("--seeds {s}"),
        (None, Some(n)) => format!("--learners {n}"),
        (None, None) => "the default seeds".to_string(),
    };
    let held = a.slots.map_or(seeds.len(), |n| n.min(seeds.len()));
    let what = match a.slots {
        Some(n) if n < seeds.len() => format!("{what} in --slots {n}"),
        _ => what,
    };
    crate::sweep::check_population_memory(&what, held as u64, memory.host)?;
    let dir = a.out.as_path();
    let runs = dir.join("runs.jsonl");
    std::fs::create_dir_all(dir)
        .map_err(|err| crate::Error::bad(format!("--out {}: {err}", dir.display())))?;
    // One writer per directory, for the whole command.
    let _lock = DirLock::acquire(dir)?;
    if runs.exists() && !a.resume {
        return Err(crate::Error::bad(format!(
            "{} exists; pass --resume to skip the runs it holds, or choose another --out",
            runs.display()
        )));
    }
    let hash = results::config_hash(&params);
    let skip = if a.resume {
        let records = results::read_records(&runs)?;
        if !beside_others {
            let mine = std::iter::once(hash.clone()).collect();
            refuse_other_configurations(
                &runs,
                &records,
                &mine,
                &format!("this command's ({} config {hash})", a.task),
            )?;
        }
        records.into_iter().map(|r| r.run_id).collect()
    } else {
        Default::default()
    };
    // Paths written after training, checked before it.
    check_output_path(&dir.join("table.md"), false, "the table is written there")?;
    if a.save_policies {
        let policies = dir.join("policies");
        check_output_path(&policies, true, "--save-policies writes the policies there")?;
        std::fs::create_dir_all(&policies).map_err(|e| crate::Error::io(&policies, e))?;
    }
    // The trial log holds only runs of runs.jsonl before anything is appended to it.
    results::reconcile_trial_log(&dir.join("trials.jsonl"), &skip)?;
    let opts = RunOptions {
        out: Some(dir.to_path_buf()),
        threads: a.threads,
        gpu_tail: a.gpu_tail,
        slots: a.slots,
        progress: !a.quiet,
        log_trials: a.log_trials,
        save_policies: a.save_policies,
        skip,
        backend,
        allow_software_adapter: a.allow_software_adapter,
        trace,
    };
    let recs = task.train(&e, &seeds, &opts)?;
    if !a.quiet {
        let k = recs.iter().filter(|r| r.success).count();
        eprintln!(
            "{}: {k}/{} new runs succeeded (config {hash}); table in {}",
            a.task,
            recs.len(),
            Path::new(dir).join("table.md").display()
        );
    }
    Ok(hash)
}
