//! Sweeps: a file naming a task, a base configuration, seeds and hyperparameter values,
//! expanded into a deterministic list of learner-runs; shards of that list; and the
//! populations that run a shard.
//!
//! ```toml
//! task = "pendulum"
//! config = "base.toml"      # optional, relative to this file: a `--config` file of train
//! seeds = "0..8"            # a half-open range, a count (8 = 0..8) or a list [1, 5, 9]
//! max_learners = 4096       # optional: the most learners one population holds
//!
//! [base]                    # optional: config sections, as in a --config file
//! schedule.trials = 100
//!
//! [sweep.learner]           # one axis per key; keys as in the config file
//! eta_v = [2.0, 5.0]                                    # a list
//! sigma0 = { linear = [0.5, 1.5], count = 3 }           # evenly spaced, both ends included
//! eta_a = { log = [1.0, 100.0], count = 3 }             # evenly spaced in log, ends > 0
//! tau_n = { uniform = [0.1, 1.0], count = 4, seed = 7 } # samples, drawn with their own seed
//! kappa = { log_uniform = [0.05, 0.5], count = 4, seed = 8 }
//! ```
//!
//! The configurations are the Cartesian product of the axes, taken in key order with the last
//! key varying fastest; each is loaded and validated exactly as `train --config FILE --set
//! key=value` would load it, and hashed as `train` hashes it, so a configuration's run ids
//! are the ones `train` gives it. The run list is configuration-major, seeds in order. Shard
//! `i/n` takes runs i, i + n, i + 2n, … of it.
//!
//! Learners of one population share the task's parameters (the plant, the reward) and their
//! Δt, and differ in anything else (`learner.*` but `dt`, `schedule.*`): a shard's runs are
//! grouped by the former, in order of first appearance, and each group is cut into
//! populations of at most `max_learners`.

use crate::config::{is_optional, Experiment, TaskKind, MAX_RUNS, OPTIONAL_KEYS};
use crate::learner::{Counters, Hyper, Layout, Params};
use crate::population::gpu::{GpuParams, EVENT_STRIDE};
use crate::population::{Event, LearnerSpec};
use crate::results;
use crate::task::AnyTask;
use crate::task::Task;
use crate::train::RunSpec;
use rand::{Rng, SeedableRng};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Top-level keys of a sweep file.
pub const FILE_KEYS: &[&str] = &["task", "config", "seeds", "max_learners", "base", "sweep"];

/// Ways to give an axis's values (besides a plain list).
pub const VALUE_KINDS: &[&str] = &["values", "linear", "log", "uniform", "log_uniform"];

/// 24 GiB, the host memory the largest-population figure is given for.
pub const HOST_BUDGET_BYTES: u64 = 24 << 30;

/// Most configurations of a sweep (the product of its axes' lengths) and most values of one
/// axis: 10^5. Each configuration is a validated experiment (about 0.1 ms each), counted
/// before any is built.
pub const MAX_CONFIGS: u64 = 100_000;

/// The host memory this machine has free now (`MemAvailable` of /proc/meminfo), or None where
/// it cannot be read.
pub fn available_memory() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// Refuse a population of `learners` learners of `per_learner` host bytes each that does
/// not fit in the memory free now (it would abort the process when the allocation fails).
/// `what` names the request in the message.
pub fn check_population_memory(what: &str, learners: u64, per_learner: u64) -> crate::Result<()> {
    let need = learners.saturating_mul(per_learner);
    match available_memory() {
        Some(free) if need > free => Err(crate::Error::bad(format!(
            "{what}: {learners} learners need {:.1} GiB ({per_learner} bytes each), but this \
             machine has {:.1} GiB free; at most {} learners fit in one population",
            need as f64 / (1u64 << 30) as f64,
            free as f64 / (1u64 << 30) as f64,
            free / per_learner.max(1)
        ))),
        _ => Ok(()),
    }
}

/// One swept key and its values, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Dotted config key, e.g. `learner.eta_v`.
    pub key: String,
    /// The values, as TOML values of the key's type.
    pub values: Vec<toml::Value>,
}

/// One configuration of a sweep: the experiment and its record fields.
#[derive(Debug, Clone)]
pub struct Configuration {
    /// The validated experiment.
    pub experiment: Experiment,
    /// The axis values that made it, in axis order.
    pub values: Vec<(String, toml::Value)>,
    /// The records' `params`.
    pub params: Arc<serde_json::Value>,
    /// The records' `config_hash`.
    pub hash: String,
    /// Everything learners of one population must share (task parameters and Δt).
    pub population_key: String,
}

/// A sweep, expanded.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The sweep file.
    pub path: PathBuf,
    /// Task (as named in the file).
    pub task: TaskKind,
    /// The task's record name (`RunRecord::task`).
    pub task_name: String,
    /// The axes.
    pub axes: Vec<Axis>,
    /// The configurations, in expansion order.
    pub configs: Vec<Configuration>,
    /// Seeds, in order.
    pub seeds: Vec<u32>,
    /// `max_learners` of the file.
    pub max_learners: Option<usize>,
}

/// One learner-run of a plan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlannedRun {
    /// Index into [`Plan::configs`].
    pub config: usize,
    /// Seed.
    pub seed: u32,
    /// `results::run_id(task, config hash, seed)`.
    pub run_id: String,
}

/// Shard `index` of `count` (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// 0-based index.
    pub index: usize,
    /// Number of shards.
    pub count: usize,
}

impl Shard {
    /// The whole sweep.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parse `--shard i/n` (0 ≤ i < n).
    pub fn parse(s: &str) -> crate::Result<Shard> {
        let bad = || {
            crate::Error::bad(format!(
                "--shard {s}: expected i/n with 0 ≤ i < n, e.g. 0/4 (shards are numbered from 0)"
            ))
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 {
            return Err(crate::Error::bad(format!(
                "--shard {s}: the number of shards must be ≥ 1"
            )));
        }
        if index >= count {
            return Err(crate::Error::bad(format!(
                "--shard {s}: shard index {index} out of range; allowed 0..{count} (0/{count} \
                 to {}/{count})",
                count - 1
            )));
        }
        Ok(Shard { index, count })
    }

    /// The shard of a Slurm job array: `SLURM_ARRAY_TASK_ID` and `SLURM_ARRAY_TASK_COUNT`
    /// (with `SLURM_ARRAY_TASK_MIN` and `SLURM_ARRAY_TASK_STEP` when set, so that
    /// `--array=1-8` and `--array=0-14:2` map to shards 0..8). None when neither is set.
    pub fn from_env(get: impl Fn(&str) -> Option<String>) -> crate::Result<Option<Shard>> {
        let id = get("SLURM_ARRAY_TASK_ID");
        let count = get("SLURM_ARRAY_TASK_COUNT");
        let (id, count) = match (id, count) {
            (None, None) => return Ok(None),
            (Some(i), Some(c)) => (i, c),
            (i, c) => {
                return Err(crate::Error::bad(format!(
                    "SLURM_ARRAY_TASK_ID = {i:?} and SLURM_ARRAY_TASK_COUNT = {c:?}: set both \
                     (a Slurm job array does), or pass --shard i/n"
                )))
            }
        };
        let num = |name: &str, v: &str| -> crate::Result<usize> {
            v.trim().parse().map_err(|_| {
                crate::Error::bad(format!("{name}={v}: expected a non-negative integer"))
            })
        };
        let id_n = num("SLURM_ARRAY_TASK_ID", &id)?;
        let count_n = num("SLURM_ARRAY_TASK_COUNT", &count)?;
        let min = match get("SLURM_ARRAY_TASK_MIN") {
            Some(v) => num("SLURM_ARRAY_TASK_MIN", &v)?,
            None => 0,
        };
        let step = match get("SLURM_ARRAY_TASK_STEP") {
            Some(v) => num("SLURM_ARRAY_TASK_STEP", &v)?.max(1),
            None => 1,
        };
        let index = id_n.checked_sub(min).map(|d| d / step);
        match index {
            Some(index) if count_n > 0 && index < count_n => Ok(Some(Shard {
                index,
                count: count_n,
            })),
            _ => Err(crate::Error::bad(format!(
                "SLURM_ARRAY_TASK_ID={id} (SLURM_ARRAY_TASK_MIN={min}, STEP={step}, \
                 SLURM_ARRAY_TASK_COUNT={count}): shard index out of range; allowed 0..{count}"
            ))),
        }
    }

    /// Whether run `k` of the list belongs to this shard.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// An error about the sweep file.
fn bad_file(path: &Path, msg: impl std::fmt::Display) -> crate::Error {
    crate::Error::bad(format!("{}: {msg}", path.display()))
}

/// The default value at a dotted config key, or an error naming the key and what is allowed.
fn default_at<'a>(
    defaults: &'a toml::Value,
    key: &str,
    path: &Path,
    what: &str,
) -> crate::Result<Option<&'a toml::Value>> {
    let mut v = defaults;
    let parts: Vec<&str> = key.split('.').collect();
    for (depth, part) in parts.iter().enumerate() {
        let table = v.as_table().expect("walked only through tables");
        match table.get(*part) {
            Some(next) => v = next,
            None if depth + 1 == parts.len() && is_optional(key) => return Ok(None),
            None => {
                let section = parts[..depth].join(".");
                let mut allowed: Vec<String> = table.keys().cloned().collect();
                // Optional keys of this section, absent from the defaults unless a task sets
                // them.
                let prefix = format!("{section}.");
                allowed.extend(
                    OPTIONAL_KEYS
                        .iter()
                        .filter_map(|k| k.strip_prefix(prefix.as_str()))
                        .map(String::from),
                );
                allowed.sort();
                allowed.dedup();
                let place = if section.is_empty() {
                    "sections".to_string()
                } else {
                    format!("keys of [{section}]")
                };
                return Err(bad_file(
                    path,
                    format!(
                        "{what} `{key}` is not a config key; {place}: {}",
                        allowed.join(", ")
                    ),
                ));
            }
        }
        if depth + 1 < parts.len() && !v.is_table() {
            return Err(bad_file(
                path,
                format!(
                    "{what} `{key}`: `{}` is a value, not a section",
                    parts[..=depth].join(".")
                ),
            ));
        }
    }
    Ok(Some(v))
}

/// Flatten a table of config sections into (dotted key, value) leaves, following the
/// defaults' shape (a value is a leaf where the default is not a table).
fn leaves(
    defaults: &toml::Value,
    table: &toml::Table,
    prefix: &str,
    path: &Path,
    what: &str,
    out: &mut Vec<(String, toml::Value)>,
) -> crate::Result<()> {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        if key == "task" {
            return Err(bad_file(
                path,
                format!("{what} `task`: the task is the top-level `task` key, one per sweep"),
            ));
        }
        let d = default_at(defaults, &key, path, what)?;
        match (d, v) {
            (Some(d), toml::Value::Table(t)) if d.is_table() => {
                leaves(defaults, t, &key, path, what, out)?
            }
            (Some(d), _) if d.is_table() => {
                return Err(bad_file(
                    path,
                    format!("{what} `{key}` is a section; give its keys, e.g. [{what}.{key}]"),
                ))
            }
            _ => out.push((key, v.clone())),
        }
    }
    Ok(())
}

/// Numbers of a `[lo, hi]` pair.
fn pair(path: &Path, key: &str, kind: &str, v: &toml::Value) -> crate::Result<(f64, f64)> {
    let num = |v: &toml::Value| match v {
        toml::Value::Float(f) if f.is_finite() => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    match v.as_array().map(|a| a.as_slice()) {
        Some([a, b]) => match (num(a), num(b)) {
            (Some(a), Some(b)) => Ok((a, b)),
            _ => Err(bad_file(
                path,
                format!("sweep.{key}: {kind} = {v}: both ends must be finite numbers"),
            )),
        },
        _ => Err(bad_file(
            path,
            format!("sweep.{key}: {kind} = {v}: expected [lo, hi], two numbers"),
        )),
    }
}

/// The values of one axis from its spec: a list, or a table with one of [`VALUE_KINDS`].
fn axis_values(
    path: &Path,
    key: &str,
    default: Option<&toml::Value>,
    spec: &toml::Value,
) -> crate::Result<Vec<toml::Value>> {
    let list = |a: &[toml::Value], shown: &str| -> crate::Result<Vec<toml::Value>> {
        if a.is_empty() {
            return Err(bad_file(
                path,
                format!("sweep.{key} = {shown}: empty list; give at least one value"),
            ));
        }
        if matches!(default, Some(toml::Value::Array(_))) && a.iter().any(|v| !v.is_array()) {
            return Err(bad_file(
                path,
                format!(
                    "sweep.{key} = {shown}: `{key}` holds an array, so give a list of arrays, \
                     e.g. [[1, 2], [3, 4]]"
                ),
            ));
        }
        Ok(a.to_vec())
    };
    let table = match spec {
        toml::Value::Array(a) => return list(a, &spec.to_string()),
        toml::Value::Table(t) => t,
        other => {
            return Err(bad_file(
                path,
                format!(
                    "sweep.{key} = {other}: expected a list of values or a table with one of \
                     {} (and count, seed), e.g. {{ linear = [1, 5], count = 3 }}",
                    VALUE_KINDS.join(", ")
                ),
            ))
        }
    };
    for k in table.keys() {
        if !VALUE_KINDS.contains(&k.as_str()) && k != "count" && k != "seed" {
            return Err(bad_file(
                path,
                format!(
                    "sweep.{key}: unknown key `{k}`; allowed: {}, count, seed",
                    VALUE_KINDS.join(", ")
                ),
            ));
        }
    }
    let kinds: Vec<&str> = VALUE_KINDS
        .iter()
        .copied()
        .filter(|k| table.contains_key(*k))
        .collect();
    let kind = match kinds.as_slice() {
        [k] => *k,
        _ => {
            return Err(bad_file(
                path,
                format!(
                    "sweep.{key}: give exactly one of {} (found {})",
                    VALUE_KINDS.join(", "),
                    if kinds.is_empty() {
                        "none".to_string()
                    } else {
                        kinds.join(", ")
                    }
                ),
            ))
        }
    };
    let spec_v = &table[kind];
    if kind == "values" {
        for k in ["count", "seed"] {
            if table.contains_key(k) {
                return Err(bad_file(
                    path,
                    format!("sweep.{key}: `{k}` goes with a range or a distribution, not values"),
                ));
            }
        }
        return match spec_v.as_array() {
            Some(a) => list(a, &spec_v.to_string()),
            None => Err(bad_file(
                path,
                format!("sweep.{key}: values = {spec_v}: expected a list"),
            )),
        };
    }
    let integer = match default {
        Some(toml::Value::Integer(_)) => true,
        Some(toml::Value::Float(_)) | None => false,
        Some(d) => {
            return Err(bad_file(
                path,
                format!(
                    "sweep.{key}: {kind} needs a numeric key, but `{key}` is a {}; give a list",
                    d.type_str()
                ),
            ))
        }
    };
    let (lo, hi) = pair(path, key, kind, spec_v)?;
    let count = match table.get("count") {
        Some(toml::Value::Integer(c)) if *c >= 0 && *c as u64 <= MAX_CONFIGS => *c as usize,
        Some(toml::Value::Integer(c)) if *c >= 0 => {
            return Err(bad_file(
                path,
                format!("sweep.{key}: count = {c}: at most {MAX_CONFIGS} values per axis"),
            ))
        }
        Some(c) => {
            return Err(bad_file(
                path,
                format!("sweep.{key}: count = {c}: expected an integer ≥ 1"),
            ))
        }
        None => {
            return Err(bad_file(
                path,
                format!("sweep.{key}: {kind} needs a count, e.g. count = 4"),
            ))
        }
    };
    let shown = format!("{kind} = {spec_v}, count = {count}");
    if count == 0 {
        return Err(bad_file(
            path,
            format!("sweep.{key}: {shown} is an empty range; count must be ≥ 1"),
        ));
    }
    if lo == hi && count > 1 {
        return Err(bad_file(
            path,
            format!(
                "sweep.{key}: {shown} is an empty range (both ends {lo}); give two different \
                 ends, or a list"
            ),
        ));
    }
    let log = kind == "log" || kind == "log_uniform";
    if log && !(lo > 0.0 && hi > 0.0) {
        return Err(bad_file(
            path,
            format!(
                "sweep.{key}: {kind} = {spec_v} passes through zero or below; both ends must be \
                 > 0 (a range that includes 0 is linear or uniform)"
            ),
        ));
    }
    let random = kind == "uniform" || kind == "log_uniform";
    let seed = match (table.get("seed"), random) {
        (Some(toml::Value::Integer(s)), true) if *s >= 0 => Some(*s as u64),
        (Some(s), true) => {
            return Err(bad_file(
                path,
                format!("sweep.{key}: seed = {s}: expected an integer ≥ 0"),
            ))
        }
        (None, true) => {
            return Err(bad_file(
                path,
                format!("sweep.{key}: {kind} needs its own seed, e.g. seed = 1"),
            ))
        }
        (Some(_), false) => {
            return Err(bad_file(
                path,
                format!("sweep.{key}: `seed` goes with uniform or log_uniform, not {kind}"),
            ))
        }
        (None, false) => None,
    };
    let (a, b) = if log { (lo.ln(), hi.ln()) } else { (lo, hi) };
    let raw: Vec<f64> = match seed {
        None => (0..count)
            .map(|k| {
                if count == 1 {
                    a
                } else {
                    a + (b - a) * k as f64 / (count - 1) as f64
                }
            })
            .collect(),
        Some(s) => {
            let mut rng = rand_chacha::ChaCha12Rng::seed_from_u64(s);
            (0..count)
                .map(|_| a + (b - a) * rng.random::<f64>())
                .collect()
        }
    };
    let raw = raw.into_iter().map(|x| if log { x.exp() } else { x });
    // The ends of a range are given exactly; exp(ln x) need not return x.
    let mut values: Vec<f64> = raw.collect();
    if seed.is_none() && count > 1 {
        values[0] = lo;
        values[count - 1] = hi;
    }
    Ok(values
        .into_iter()
        .map(|x| {
            if integer {
                toml::Value::Integer(x.round() as i64)
            } else {
                toml::Value::Float(x)
            }
        })
        .collect())
}

/// Seeds from the file: `"A..B"`, a count `N` (0..N) or a list.
fn parse_seeds(path: &Path, v: Option<&toml::Value>) -> crate::Result<Vec<u32>> {
    let bad = |v: &toml::Value| {
        bad_file(
            path,
            format!(
                "seeds = {v}: expected a half-open range \"A..B\" with A < B, a count N ≥ 1 \
                 (seeds 0..N), or a non-empty list of distinct seeds"
            ),
        )
    };
    let seeds: Vec<u32> = match v {
        None => (0..16).collect(),
        Some(toml::Value::String(s)) => crate::config::parse_seeds(s).map_err(|e| {
            if e.to_string().contains("at most") {
                bad_file(path, format!("seeds = \"{s}\": at most {MAX_RUNS} seeds"))
            } else {
                bad(v.expect("present"))
            }
        })?,
        Some(toml::Value::Integer(n)) if *n >= 1 && *n as u64 > MAX_RUNS => {
            return Err(bad_file(
                path,
                format!("seeds = {n}: at most {MAX_RUNS} seeds"),
            ))
        }
        Some(toml::Value::Integer(n)) if *n >= 1 && *n <= u32::MAX as i64 => {
            (0..*n as u32).collect()
        }
        Some(toml::Value::Array(a)) if !a.is_empty() => {
            let mut out = Vec::with_capacity(a.len());
            for s in a {
                match s.as_integer() {
                    Some(i) if (0..=u32::MAX as i64).contains(&i) => out.push(i as u32),
                    _ => return Err(bad(v.expect("present"))),
                }
            }
            out
        }
        Some(other) => return Err(bad(other)),
    };
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    sorted.dedup();
    if sorted.len() != seeds.len() {
        return Err(bad(v.expect("a generated range has no repeats")));
    }
    Ok(seeds)
}

/// A TOML value as `--set` takes it.
fn set_string(key: &str, v: &toml::Value) -> String {
    format!("{key}={v}")
}

impl Plan {
    /// Read, expand and validate a sweep file. `overrides` are `--set` strings applied after
    /// the base configuration and before the axes (e.g. `schedule.trials=40` from `--trials`).
    pub fn load(path: &Path, overrides: &[String]) -> crate::Result<Plan> {
        let text = std::fs::read_to_string(path).map_err(|e| bad_file(path, e))?;
        let file: toml::Table = toml::from_str(&text).map_err(|e| bad_file(path, e))?;
        for k in file.keys() {
            if !FILE_KEYS.contains(&k.as_str()) {
                return Err(bad_file(
                    path,
                    format!("unknown key `{k}`; allowed: {}", FILE_KEYS.join(", ")),
                ));
            }
        }
        let task = match file.get("task") {
            Some(toml::Value::String(t)) if TaskKind::parse(t).is_some() => {
                TaskKind::parse(t).expect("checked")
            }
            Some(t) => {
                return Err(bad_file(
                    path,
                    format!("task = {t}: {}", TaskKind::names_message()),
                ))
            }
            None => {
                return Err(bad_file(
                    path,
                    format!("no `task`; {}", TaskKind::names_message()),
                ))
            }
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        let config = match file.get("config") {
            None => None,
            Some(toml::Value::String(c)) => {
                let p = dir.join(c);
                if !p.is_file() {
                    return Err(bad_file(
                        path,
                        format!(
                            "config = \"{c}\": no such file ({}; paths are relative to the \
                             sweep file)",
                            p.display()
                        ),
                    ));
                }
                Some(p.to_string_lossy().into_owned())
            }
            Some(c) => {
                return Err(bad_file(
                    path,
                    format!("config = {c}: expected a file name"),
                ))
            }
        };
        let seeds = parse_seeds(path, file.get("seeds"))?;
        let max_learners = match file.get("max_learners") {
            None => None,
            Some(toml::Value::Integer(n)) if *n >= 1 => Some(*n as usize),
            Some(n) => {
                return Err(bad_file(
                    path,
                    format!("max_learners = {n}: expected an integer ≥ 1"),
                ))
            }
        };
        let defaults = toml::Value::try_from(Experiment::for_task(task))
            .map_err(|e| crate::Error::Other(anyhow::anyhow!("config: {e}")))?;
        let section = |name: &str| -> crate::Result<Option<&toml::Table>> {
            match file.get(name) {
                None => Ok(None),
                Some(toml::Value::Table(t)) => Ok(Some(t)),
                Some(v) => Err(bad_file(
                    path,
                    format!("{name} = {v}: expected a table, [{name}]"),
                )),
            }
        };
        let mut base = Vec::new();
        if let Some(t) = section("base")? {
            leaves(&defaults, t, "", path, "base", &mut base)?;
        }
        let mut sets: Vec<String> = base.iter().map(|(k, v)| set_string(k, v)).collect();
        sets.extend(overrides.iter().cloned());
        let mut specs = Vec::new();
        if let Some(t) = section("sweep")? {
            leaves(&defaults, t, "", path, "sweep", &mut specs)?;
        }
        let mut axes = Vec::with_capacity(specs.len());
        for (key, spec) in &specs {
            let d = default_at(&defaults, key, path, "sweep")?;
            let values = axis_values(path, key, d, spec)?;
            // By text, so that a long axis is checked in linear time.
            let mut first: HashMap<String, usize> = HashMap::with_capacity(values.len());
            for (i, v) in values.iter().enumerate() {
                if let Some(&j) = first.get(&v.to_string()) {
                    return Err(bad_file(
                        path,
                        format!(
                            "sweep.{key}: value {v} appears twice (values {} and {}); each \
                             configuration must be distinct",
                            j + 1,
                            i + 1
                        ),
                    ));
                }
                first.insert(v.to_string(), i);
            }
            axes.push(Axis {
                key: key.clone(),
                values,
            });
        }
        // Counted before anything is built: a product of long axes is refused, not expanded.
        let n_configs = axes
            .iter()
            .try_fold(1u64, |n, a| n.checked_mul(a.values.len() as u64))
            .filter(|&n| n <= MAX_CONFIGS)
            .ok_or_else(|| {
                let lens: Vec<String> = axes.iter().map(|a| a.values.len().to_string()).collect();
                bad_file(
                    path,
                    format!(
                        "{} configurations ({}): at most {MAX_CONFIGS}",
                        axes.iter().map(|a| a.values.len() as f64).product::<f64>(),
                        lens.join(" × ")
                    ),
                )
            })? as usize;
        let total_runs = n_configs as u64 * seeds.len() as u64;
        if total_runs > MAX_RUNS {
            return Err(bad_file(
                path,
                format!(
                    "{n_configs} configurations × {} seeds = {total_runs} learner-runs: at most \
                     {MAX_RUNS}",
                    seeds.len()
                ),
            ));
        }
        let mut configs: Vec<Configuration> = Vec::with_capacity(n_configs);
        let mut by_hash: HashMap<String, usize> = HashMap::new();
        let mut task_name = String::new();
        for c in 0..n_configs {
            // Mixed radix, the last axis fastest.
            let mut rest = c;
            let mut values = vec![(String::new(), toml::Value::Boolean(false)); axes.len()];
            for (slot, axis) in values.iter_mut().zip(&axes).rev() {
                let n = axis.values.len();
                *slot = (axis.key.clone(), axis.values[rest % n].clone());
                rest /= n;
            }
            let mut all = sets.clone();
            all.extend(values.iter().map(|(k, v)| set_string(k, v)));
            let shown = describe(&values);
            let e = Experiment::load(task, config.as_deref(), &all).map_err(|e| {
                // The values came from this file, not from --set: drop that prefix.
                let mut m = e.to_string();
                if let Some(set) = all.iter().find(|s| m.starts_with(&format!("--set {s}: "))) {
                    m = m[format!("--set {set}: ").len()..].to_string();
                }
                bad_file(path, format!("configuration {} ({shown}): {m}", c + 1))
            })?;
            let t = task
                .build(&e)
                .map_err(|e| bad_file(path, format!("configuration {} ({shown}): {e}", c + 1)))?;
            let params = task
                .params_json(&e, t.as_task())
                .map_err(|e| bad_file(path, format!("configuration {} ({shown}): {e}", c + 1)))?;
            if e.schedule.trials == 0 || e.schedule.chunk == 0 {
                return Err(bad_file(
                    path,
                    format!(
                        "configuration {} ({shown}): schedule.trials = {} and schedule.chunk \
                         = {} must be ≥ 1",
                        c + 1,
                        e.schedule.trials,
                        e.schedule.chunk
                    ),
                ));
            }
            task_name = t.as_task().name().to_string();
            let hash = results::config_hash(&params);
            if let Some(&other) = by_hash.get(&hash) {
                return Err(bad_file(
                    path,
                    format!(
                        "configurations {} ({}) and {} ({shown}) are the same after loading \
                         (e.g. two values that are equal in f32); each must be distinct",
                        other + 1,
                        describe(&configs[other].values),
                        c + 1
                    ),
                ));
            }
            by_hash.insert(hash.clone(), configs.len());
            let mut shared = params.clone();
            if let Some(obj) = shared.as_object_mut() {
                obj.remove("learner");
                obj.remove("schedule");
                obj.insert("dt".into(), serde_json::json!(e.learner.dt));
            }
            configs.push(Configuration {
                experiment: e,
                values,
                params: Arc::new(params),
                hash,
                population_key: shared.to_string(),
            });
        }
        Ok(Plan {
            path: path.to_path_buf(),
            task,
            task_name,
            axes,
            configs,
            seeds,
            max_learners,
        })
    }

    /// Every learner-run, configuration-major, seeds in order.
    pub fn runs(&self) -> Vec<PlannedRun> {
        let mut out = Vec::with_capacity(self.configs.len() * self.seeds.len());
        for (c, conf) in self.configs.iter().enumerate() {
            for &seed in &self.seeds {
                out.push(PlannedRun {
                    config: c,
                    seed,
                    run_id: results::run_id(&self.task_name, &conf.hash, seed),
                });
            }
        }
        out
    }

    /// The runs of one shard: runs i, i + n, … of [`Plan::runs`].
    pub fn shard_runs(&self, shard: Shard) -> Vec<PlannedRun> {
        self.runs()
            .into_iter()
            .enumerate()
            .filter(|(k, _)| shard.contains(*k))
            .map(|(_, r)| r)
            .collect()
    }

    /// Cut runs into populations: grouped by what learners of a population must share, in
    /// order of first appearance, each group in pieces of at most `max_learners`.
    pub fn populations(&self, runs: &[PlannedRun], max_learners: usize) -> Vec<Vec<PlannedRun>> {
        let max = max_learners.max(1);
        let mut order: Vec<&str> = Vec::new();
        let mut groups: BTreeMap<&str, Vec<PlannedRun>> = BTreeMap::new();
        for r in runs {
            let key = self.configs[r.config].population_key.as_str();
            if !groups.contains_key(key) {
                order.push(key);
            }
            groups.entry(key).or_default().push(r.clone());
        }
        let mut out = Vec::new();
        for key in order {
            for piece in groups[key].chunks(max) {
                out.push(piece.to_vec());
            }
        }
        out
    }

    /// What the trainer needs to create and record a run.
    pub fn run_spec(&self, r: &PlannedRun) -> RunSpec {
        let c = &self.configs[r.config];
        RunSpec {
            learner: LearnerSpec {
                seed: r.seed,
                hyper: c.experiment.learner.clone(),
                schedule: c.experiment.schedule,
            },
            run_id: r.run_id.clone(),
            config_hash: c.hash.clone(),
            params: c.params.clone(),
        }
    }

    /// The task of a population of runs (they share it).
    pub fn task_of(&self, runs: &[PlannedRun]) -> crate::Result<AnyTask> {
        let c = runs.first().map_or(0, |r| r.config);
        let e = &self.configs[c].experiment;
        e.task.build(e)
    }

    /// Memory per learner of this sweep's largest configuration.
    pub fn memory(&self) -> crate::Result<Memory> {
        let e = &self.configs[0].experiment;
        let task = e.task.build(e)?;
        let hypers: Vec<Hyper> = self
            .configs
            .iter()
            .map(|c| c.experiment.learner.clone())
            .collect();
        Memory::of(task.as_task(), &hypers)
    }
}

/// `key=value, key=value` of a configuration's axis values.
pub fn describe(values: &[(String, toml::Value)]) -> String {
    if values.is_empty() {
        return "the base configuration".into();
    }
    values
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Bytes one learner takes, on the host (CPU backend) and in each GPU buffer.
#[derive(Debug, Clone, PartialEq)]
pub struct Memory {
    /// Host bytes per learner: population buffers, parameters, event list, bookkeeping.
    pub host: u64,
    /// GPU bytes per learner in each storage buffer (each buffer is one binding).
    pub gpu_buffers: Vec<(&'static str, u64)>,
}

impl Memory {
    /// The memory of a learner of `task` in a population whose learners have `hypers` (the
    /// buffers' stride is set by the largest K_max among them).
    pub fn of(task: &dyn Task, hypers: &[Hyper]) -> crate::Result<Memory> {
        let mut kc = 1usize;
        let mut ka = 1usize;
        let mut heap = 0usize;
        for h in hypers {
            let r = h.resolve(task)?;
            kc = kc.max(r.k_max_critic as usize);
            ka = ka.max(r.k_max_actor as usize);
            heap = heap.max(4 * (r.mu.len() + r.grid_n.len() + r.grid_lo.len() + r.grid_hi.len()));
        }
        let lay = Layout::new(task, kc, ka)?;
        let f = 4u64;
        let nets = lay.nets_len() as u64 * f;
        let scratch = lay.scratch_len() as u64 * f;
        let state = lay.state_len() as u64 * f;
        let counters = std::mem::size_of::<Counters>() as u64;
        let events = EVENT_STRIDE as u64 * f;
        let gpu_params = std::mem::size_of::<GpuParams>() as u64;
        // The population keeps each learner's resolved Hyper, hot Params, an event list of 16,
        // and the trainer its RunSpec, Δt and a finished flag.
        let host = nets
            + scratch
            + state
            + counters
            + (std::mem::size_of::<Hyper>()
                + heap
                + std::mem::size_of::<Params>()
                + std::mem::size_of::<Vec<Event>>()
                + 16 * std::mem::size_of::<Event>()
                + std::mem::size_of::<RunSpec>()
                + std::mem::size_of::<Hyper>()
                + heap
                + 8
                + 1) as u64;
        Ok(Memory {
            host,
            gpu_buffers: vec![
                ("nets", nets),
                ("scratch", scratch),
                ("state", state),
                ("counters", counters),
                ("events", events),
                ("params", gpu_params),
            ],
        })
    }

    /// GPU bytes per learner over all buffers.
    pub fn gpu_total(&self) -> u64 {
        self.gpu_buffers.iter().map(|(_, b)| b).sum()
    }

    /// The largest population whose host buffers fit in `bytes`.
    pub fn max_host(&self, bytes: u64) -> u64 {
        bytes / self.host.max(1)
    }

    /// The largest population a GPU with these limits takes: every buffer within its
    /// bindings ([`crate::gpu::BINDINGS_PER_BUFFER`] each, each within the adapter's binding
    /// size), the workgroup count within its limit, and (when known) the total within
    /// `memory`.
    pub fn max_gpu(&self, limits: &wgpu::Limits, memory: Option<u64>) -> u64 {
        let binding = limits
            .max_storage_buffer_binding_size
            .min(limits.max_buffer_size);
        self.max_gpu_with(
            binding,
            crate::gpu::BINDINGS_PER_BUFFER,
            limits.max_compute_workgroups_per_dimension,
            memory,
        )
    }

    /// The largest population when each buffer is spread over `bindings_per_buffer` bindings
    /// of at most `binding_bytes` each, at most `max_workgroups` workgroups are dispatched,
    /// and (when known) all buffers together fit in `memory` bytes.
    pub fn max_gpu_with(
        &self,
        binding_bytes: u64,
        bindings_per_buffer: u64,
        max_workgroups: u32,
        memory: Option<u64>,
    ) -> u64 {
        let mut n = crate::gpu::max_learners_in_bindings(
            self.gpu_buffers.iter().map(|(_, b)| *b),
            binding_bytes,
            bindings_per_buffer,
        );
        // One workgroup per learner, in a grid of at most max × max.
        let groups = max_workgroups as u64;
        n = n.min(groups * groups);
        if let Some(m) = memory {
            n = n.min(m / self.gpu_total().max(1));
        }
        n
    }
}
