//! Sweeps: a file naming a task, a base configuration, seeds and hyperparameter values,
//! expanded into a deterministic list of learner-runs; shards of that list; and the
//! populations that run a shard.
//!
//! ```toml
//! task = "pendulum"
//! config = "base.toml"      # optional, relative to this file: a `--config` file of train
//! seeds = "0..8"            # a half-open range, a count (8 = 0..8) or a list [1, 5, 9]
//! max_learners = 4096       # optional: the most learners held at once (a population's slots)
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
//! grouped by the former, in order of first appearance, and each group is one population
//! whose runs flow through at most `max_learners` slots (a slot takes the next run when its
//! learner finishes: [`crate::train::run_population`]).

use crate::config::{is_optional, Experiment, TaskKind, MAX_RUNS, OPTIONAL_KEYS};
use crate::learner::{Hyper, Layout, Params};
use crate::population::{Event, LearnerSpec};
use crate::results;
use crate::task::AnyTask;
use crate::task::Task;
use crate::train::RunSpec;
use rand::{Rng, SeedableRng};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Ways to give an axis's values (besides a plain list).
pub(crate) const VALUE_KINDS: &[&str] = &["values", "linear", "log", "uniform", "log_uniform"];

/// 24 GiB, the host memory the largest-population figure is given for.
pub const HOST_BUDGET_BYTES: u64 = 24 << 30;

/// Most configurations of a sweep (the product of its axes' lengths) and most values of one
/// axis: 10^5. Each configuration is a validated experiment (about 0.1 ms each), counted
/// before any is built.
pub(crate) const MAX_CONFIGS: u64 = 100_000;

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
    pub(crate) fn contains(&self, k: usize) -> bool {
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

/// A value as the file gives it, and as a `T` where it has `T`'s type. Deserializing one never
/// fails, so the checks that follow name the key and show the value as written (serde's type
/// errors name neither).
#[derive(Debug)]
struct Given<T> {
    /// The value as written.
    raw: toml::Value,
    /// The value as a `T`; None where it is not one.
    value: Option<T>,
}

impl<'de, T: DeserializeOwned> Deserialize<'de> for Given<T> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = toml::Value::deserialize(d)?;
        let value = T::deserialize(raw.clone()).ok();
        Ok(Given { raw, value })
    }
}

/// A sweep file as written (the format is in the module docs).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    /// The task's name.
    task: Option<Given<String>>,
    /// A `train --config` file, relative to the sweep file.
    config: Option<Given<String>>,
    /// The seeds; 0..16 where absent.
    seeds: Option<Given<SeedsForm>>,
    /// The most learners one population holds.
    max_learners: Option<Given<u64>>,
    /// Config sections applied to every configuration.
    base: Option<Given<toml::Table>>,
    /// Config sections whose keys are axes.
    sweep: Option<Given<toml::Table>>,
}

/// The forms of `seeds`.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum SeedsForm {
    /// `"A..B"`, half-open.
    Range(String),
    /// `N`: seeds 0..N.
    Count(u64),
    /// The seeds themselves.
    List(Vec<u32>),
}

/// The forms of an axis's values.
#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum AxisSpec {
    /// The values themselves.
    List(Vec<toml::Value>),
    /// One of [`VALUE_KINDS`], with `count` and `seed`.
    Table(Box<ValueTable>),
}

/// The ends of a range or a distribution, `[lo, hi]`.
type Ends = [Given<f64>; 2];

/// An axis given as a table: exactly one of [`VALUE_KINDS`] (the fields of that name), with
/// `count` for a range or a distribution and `seed` for samples.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ValueTable {
    values: Option<Given<Vec<toml::Value>>>,
    linear: Option<Given<Ends>>,
    log: Option<Given<Ends>>,
    uniform: Option<Given<Ends>>,
    log_uniform: Option<Given<Ends>>,
    count: Option<Given<u64>>,
    seed: Option<Given<u64>>,
}

/// How a [`ValueTable`] gives its values.
enum Kind<'a> {
    /// `values = [...]`.
    Values(&'a Given<Vec<toml::Value>>),
    /// A range or a distribution: its name in [`VALUE_KINDS`] and its ends.
    Spread(&'static str, &'a Given<Ends>),
}

impl AxisSpec {
    /// The spec at `sweep.KEY`. Where no form fits, serde says only that; the message names
    /// the key and, for a table, what is wrong with it (an unknown key).
    fn parse(key: &str, spec: &toml::Value) -> Result<AxisSpec, String> {
        AxisSpec::deserialize(spec.clone()).map_err(|_| {
            let table = spec
                .is_table()
                .then(|| ValueTable::deserialize(spec.clone()).err());
            match table.flatten() {
                Some(e) => format!("sweep.{key}: {}", e.message()),
                None => format!(
                    "sweep.{key} = {spec}: expected a list of values or a table with one of {} \
                     (and count, seed), e.g. {{ linear = [1, 5], count = 3 }}",
                    VALUE_KINDS.join(", ")
                ),
            }
        })
    }
}

impl ValueTable {
    /// The one kind the table gives.
    fn kind(&self, key: &str) -> Result<Kind<'_>, String> {
        let mut found: Vec<(&str, Kind)> = Vec::new();
        if let Some(v) = &self.values {
            found.push(("values", Kind::Values(v)));
        }
        let spreads = [
            ("linear", &self.linear),
            ("log", &self.log),
            ("uniform", &self.uniform),
            ("log_uniform", &self.log_uniform),
        ];
        for (name, ends) in spreads {
            if let Some(e) = ends {
                found.push((name, Kind::Spread(name, e)));
            }
        }
        if found.len() == 1 {
            return Ok(found.remove(0).1);
        }
        let names: Vec<&str> = found.iter().map(|(n, _)| *n).collect();
        Err(format!(
            "sweep.{key}: give exactly one of {} (found {})",
            VALUE_KINDS.join(", "),
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        ))
    }

    /// The axis's values; `default` is the key's default value.
    fn values(&self, key: &str, default: Option<&toml::Value>) -> Result<Vec<toml::Value>, String> {
        match self.kind(key)? {
            Kind::Values(v) => self.listed(key, default, v),
            Kind::Spread(kind, ends) => self.spread(key, default, kind, ends),
        }
    }

    /// `values = [...]`: a list, with neither count nor seed.
    fn listed(
        &self,
        key: &str,
        default: Option<&toml::Value>,
        v: &Given<Vec<toml::Value>>,
    ) -> Result<Vec<toml::Value>, String> {
        for (k, present) in [
            ("count", self.count.is_some()),
            ("seed", self.seed.is_some()),
        ] {
            if present {
                return Err(format!(
                    "sweep.{key}: `{k}` goes with a range or a distribution, not values"
                ));
            }
        }
        match &v.value {
            Some(a) => list_values(key, default, a, &v.raw),
            None => Err(format!("sweep.{key}: values = {}: expected a list", v.raw)),
        }
    }

    /// `count` values of a numeric key from a range or a distribution between the ends.
    fn spread(
        &self,
        key: &str,
        default: Option<&toml::Value>,
        kind: &str,
        ends: &Given<Ends>,
    ) -> Result<Vec<toml::Value>, String> {
        let integer = integer_key(key, kind, default)?;
        let (lo, hi) = finite_ends(key, kind, ends)?;
        let count = self.count(key, kind)?;
        let shown = format!("{kind} = {}, count = {count}", ends.raw);
        if count == 0 {
            return Err(format!(
                "sweep.{key}: {shown} is an empty range; count must be ≥ 1"
            ));
        }
        if lo == hi && count > 1 {
            return Err(format!(
                "sweep.{key}: {shown} is an empty range (both ends {lo}); give two different \
                 ends, or a list"
            ));
        }
        let log = kind == "log" || kind == "log_uniform";
        if log && !(lo > 0.0 && hi > 0.0) {
            return Err(format!(
                "sweep.{key}: {kind} = {} passes through zero or below; both ends must be > 0 \
                 (a range that includes 0 is linear or uniform)",
                ends.raw
            ));
        }
        let seed = self.seed(key, kind)?;
        Ok(points(lo, hi, count, log, seed)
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

    /// `count`: at most [`MAX_CONFIGS`].
    fn count(&self, key: &str, kind: &str) -> Result<usize, String> {
        match &self.count {
            Some(Given { value: Some(c), .. }) if *c <= MAX_CONFIGS => Ok(*c as usize),
            Some(Given { value: Some(c), .. }) => Err(format!(
                "sweep.{key}: count = {c}: at most {MAX_CONFIGS} values per axis"
            )),
            Some(c) => Err(format!(
                "sweep.{key}: count = {}: expected an integer ≥ 1",
                c.raw
            )),
            None => Err(format!("sweep.{key}: {kind} needs a count, e.g. count = 4")),
        }
    }

    /// `seed`: required by samples (uniform, log_uniform), refused elsewhere.
    fn seed(&self, key: &str, kind: &str) -> Result<Option<u64>, String> {
        let random = kind == "uniform" || kind == "log_uniform";
        match (&self.seed, random) {
            (Some(Given { value: Some(s), .. }), true) => Ok(Some(*s)),
            (Some(s), true) => Err(format!(
                "sweep.{key}: seed = {}: expected an integer ≥ 0",
                s.raw
            )),
            (None, true) => Err(format!(
                "sweep.{key}: {kind} needs its own seed, e.g. seed = 1"
            )),
            (Some(_), false) => Err(format!(
                "sweep.{key}: `seed` goes with uniform or log_uniform, not {kind}"
            )),
            (None, false) => Ok(None),
        }
    }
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

/// Whether a range at `key` takes integers (its default is one); an error where the key is
/// not numeric.
fn integer_key(key: &str, kind: &str, default: Option<&toml::Value>) -> Result<bool, String> {
    match default {
        Some(toml::Value::Integer(_)) => Ok(true),
        Some(toml::Value::Float(_)) | None => Ok(false),
        Some(d) => {
            let t = d.type_str();
            let a = if t.starts_with(['a', 'e', 'i', 'o', 'u']) {
                "an"
            } else {
                "a"
            };
            Err(format!(
                "sweep.{key}: {kind} needs a numeric key, but `{key}` is {a} {t}; give a list"
            ))
        }
    }
}

/// The numbers of `[lo, hi]`, both finite.
fn finite_ends(key: &str, kind: &str, ends: &Given<Ends>) -> Result<(f64, f64), String> {
    match &ends.value {
        Some([Given { value: Some(a), .. }, Given { value: Some(b), .. }])
            if a.is_finite() && b.is_finite() =>
        {
            Ok((*a, *b))
        }
        Some(_) => Err(format!(
            "sweep.{key}: {kind} = {}: both ends must be finite numbers",
            ends.raw
        )),
        None => Err(format!(
            "sweep.{key}: {kind} = {}: expected [lo, hi], two numbers",
            ends.raw
        )),
    }
}

/// `count` points from `lo` to `hi` (in log where `log`): evenly spaced with both ends
/// included, or, with a seed, drawn uniformly.
fn points(lo: f64, hi: f64, count: usize, log: bool, seed: Option<u64>) -> Vec<f64> {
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
    let mut values: Vec<f64> = raw
        .into_iter()
        .map(|x| if log { x.exp() } else { x })
        .collect();
    // The ends of a range are given exactly; exp(ln x) need not return x.
    if seed.is_none() && count > 1 {
        values[0] = lo;
        values[count - 1] = hi;
    }
    values
}

/// An axis given as a list (`shown` as written): at least one value, and arrays where the key
/// holds an array.
fn list_values(
    key: &str,
    default: Option<&toml::Value>,
    list: &[toml::Value],
    shown: &toml::Value,
) -> Result<Vec<toml::Value>, String> {
    if list.is_empty() {
        return Err(format!(
            "sweep.{key} = {shown}: empty list; give at least one value"
        ));
    }
    if matches!(default, Some(toml::Value::Array(_))) && list.iter().any(|v| !v.is_array()) {
        return Err(format!(
            "sweep.{key} = {shown}: `{key}` holds an array, so give a list of arrays, e.g. \
             [[1, 2], [3, 4]]"
        ));
    }
    Ok(list.to_vec())
}

/// The values of one axis from its spec; `default` is the key's default value.
fn axis_values(
    key: &str,
    default: Option<&toml::Value>,
    spec: &toml::Value,
) -> Result<Vec<toml::Value>, String> {
    match AxisSpec::parse(key, spec)? {
        AxisSpec::List(list) => list_values(key, default, &list, spec),
        AxisSpec::Table(table) => table.values(key, default),
    }
}

/// The values if no two are the same (compared as text, so that a long axis is checked in
/// linear time).
fn distinct(key: &str, values: Vec<toml::Value>) -> Result<Vec<toml::Value>, String> {
    let mut first: HashMap<String, usize> = HashMap::with_capacity(values.len());
    for (i, v) in values.iter().enumerate() {
        if let Some(&j) = first.get(&v.to_string()) {
            return Err(format!(
                "sweep.{key}: value {v} appears twice (values {} and {}); each configuration \
                 must be distinct",
                j + 1,
                i + 1
            ));
        }
        first.insert(v.to_string(), i);
    }
    Ok(values)
}

/// Seeds from the file: `"A..B"`, a count `N` (0..N) or a list; 0..16 where absent.
fn parse_seeds(path: &Path, given: Option<&Given<SeedsForm>>) -> crate::Result<Vec<u32>> {
    let Some(given) = given else {
        return Ok((0..16).collect());
    };
    let bad = || {
        bad_file(
            path,
            format!(
                "seeds = {}: expected a half-open range \"A..B\" with A < B, a count N ≥ 1 \
                 (seeds 0..N), or a non-empty list of distinct seeds",
                given.raw
            ),
        )
    };
    let seeds: Vec<u32> = match &given.value {
        Some(SeedsForm::Range(s)) => crate::config::parse_seeds(s).map_err(|e| {
            if e.to_string().contains("at most") {
                bad_file(path, format!("seeds = \"{s}\": at most {MAX_RUNS} seeds"))
            } else {
                bad()
            }
        })?,
        Some(SeedsForm::Count(n)) if *n > MAX_RUNS => {
            return Err(bad_file(
                path,
                format!("seeds = {n}: at most {MAX_RUNS} seeds"),
            ))
        }
        Some(SeedsForm::Count(n)) if *n >= 1 => (0..*n as u32).collect(),
        Some(SeedsForm::List(list)) if !list.is_empty() => list.clone(),
        _ => return Err(bad()),
    };
    let mut sorted = seeds.clone();
    sorted.sort_unstable();
    sorted.dedup();
    if sorted.len() != seeds.len() {
        return Err(bad());
    }
    Ok(seeds)
}

/// A TOML value as `--set` takes it.
fn set_string(key: &str, v: &toml::Value) -> String {
    format!("{key}={v}")
}

/// Read and parse a sweep file. A TOML syntax error keeps toml's report (the line and an
/// excerpt); anything else is one line.
fn read_sweep_file(path: &Path) -> crate::Result<SweepFile> {
    let text = std::fs::read_to_string(path).map_err(|e| bad_file(path, e))?;
    toml::from_str::<SweepFile>(&text).map_err(|e| match toml::from_str::<toml::Table>(&text) {
        Err(syntax) => bad_file(path, syntax),
        Ok(_) => bad_file(path, e.message()),
    })
}

impl SweepFile {
    /// `task`.
    fn task(&self, path: &Path) -> crate::Result<TaskKind> {
        let Some(given) = &self.task else {
            return Err(bad_file(
                path,
                format!("no `task`; {}", TaskKind::names_message()),
            ));
        };
        given
            .value
            .as_deref()
            .and_then(TaskKind::parse)
            .ok_or_else(|| {
                bad_file(
                    path,
                    format!("task = {}: {}", given.raw, TaskKind::names_message()),
                )
            })
    }

    /// The path of `config`, which must exist (relative to the sweep file).
    fn config_path(&self, path: &Path) -> crate::Result<Option<String>> {
        let Some(given) = &self.config else {
            return Ok(None);
        };
        let Some(c) = &given.value else {
            return Err(bad_file(
                path,
                format!("config = {}: expected a file name", given.raw),
            ));
        };
        let p = path.parent().unwrap_or(Path::new(".")).join(c);
        if !p.is_file() {
            return Err(bad_file(
                path,
                format!(
                    "config = \"{c}\": no such file ({}; paths are relative to the sweep file)",
                    p.display()
                ),
            ));
        }
        Ok(Some(p.to_string_lossy().into_owned()))
    }

    /// `max_learners`, ≥ 1.
    fn max_learners(&self, path: &Path) -> crate::Result<Option<usize>> {
        match &self.max_learners {
            None => Ok(None),
            Some(Given { value: Some(n), .. }) if *n >= 1 => Ok(Some(*n as usize)),
            Some(n) => Err(bad_file(
                path,
                format!("max_learners = {}: expected an integer ≥ 1", n.raw),
            )),
        }
    }
}

/// The (dotted key, value) leaves of the table `name` (`base` or `sweep`), each key one of the
/// task's config keys.
fn section(
    path: &Path,
    defaults: &toml::Value,
    name: &str,
    given: Option<&Given<toml::Table>>,
) -> crate::Result<Vec<(String, toml::Value)>> {
    let mut out = Vec::new();
    match given {
        None => {}
        Some(Given { value: Some(t), .. }) => {
            leaves(defaults, t, "", path, name, &mut out)?;
            refuse_repeated_keys(path, name, t, &out)?;
        }
        Some(g) => {
            return Err(bad_file(
                path,
                format!("{name} = {}: expected a table, [{name}]", g.raw),
            ))
        }
    }
    Ok(out)
}

/// Refuse a key that the table `name` gives twice, once as a section's key and once as a
/// dotted key (`[sweep.learner] eta_v` and `[sweep] "learner.eta_v"`): one of them would win
/// silently. The message names both spellings.
fn refuse_repeated_keys(
    path: &Path,
    name: &str,
    table: &toml::Table,
    leaves: &[(String, toml::Value)],
) -> crate::Result<()> {
    let mut seen: HashSet<&str> = HashSet::with_capacity(leaves.len());
    for (key, _) in leaves {
        if seen.insert(key.as_str()) {
            continue;
        }
        let mut spellings = Vec::new();
        spellings_of(table, key, &format!("[{name}]"), &mut spellings);
        return Err(bad_file(
            path,
            format!(
                "{name} key `{key}` is given twice ({}); give it once",
                spellings.join(" and ")
            ),
        ));
    }
    Ok(())
}

/// How the dotted `key` is written in `table` (a section `header` such as `[sweep]`): each
/// spelling as `[SECTION] key`, quoted where the written key holds a dot.
fn spellings_of(table: &toml::Table, key: &str, header: &str, out: &mut Vec<String>) {
    let quote = |k: &str| {
        if k.contains('.') {
            format!("\"{k}\"")
        } else {
            k.to_string()
        }
    };
    for (k, v) in table {
        if k == key {
            out.push(format!("{header} {}", quote(k)));
        } else if let (Some(rest), toml::Value::Table(t)) = (
            key.strip_prefix(k.as_str())
                .and_then(|r| r.strip_prefix('.')),
            v,
        ) {
            let inner = format!("{}.{}]", header.trim_end_matches(']'), quote(k));
            spellings_of(t, rest, &inner, out);
        }
    }
}

/// The axes of the `sweep` table, in key order, each with its values.
fn axes(
    path: &Path,
    defaults: &toml::Value,
    sweep: Option<&Given<toml::Table>>,
) -> crate::Result<Vec<Axis>> {
    let specs = section(path, defaults, "sweep", sweep)?;
    let mut axes = Vec::with_capacity(specs.len());
    for (key, spec) in specs {
        let default = default_at(defaults, &key, path, "sweep")?;
        let values = axis_values(&key, default, &spec)
            .and_then(|values| distinct(&key, values))
            .map_err(|m| bad_file(path, m))?;
        axes.push(Axis { key, values });
    }
    Ok(axes)
}

/// The number of configurations (the product of the axes' lengths), counted before anything
/// is built: a product of long axes is refused, not expanded, and so are more than
/// [`MAX_RUNS`] learner-runs with `seeds` seeds each.
fn count_configs(path: &Path, axes: &[Axis], seeds: usize) -> crate::Result<usize> {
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
    let total_runs = n_configs as u64 * seeds as u64;
    if total_runs > MAX_RUNS {
        return Err(bad_file(
            path,
            format!(
                "{n_configs} configurations × {seeds} seeds = {total_runs} learner-runs: at most \
                 {MAX_RUNS}"
            ),
        ));
    }
    Ok(n_configs)
}

/// The axis values of configuration `c` (0-based): mixed radix, the last axis fastest.
fn values_at(axes: &[Axis], c: usize) -> Vec<(String, toml::Value)> {
    let mut rest = c;
    let mut values = vec![(String::new(), toml::Value::Boolean(false)); axes.len()];
    for (slot, axis) in values.iter_mut().zip(axes).rev() {
        let n = axis.values.len();
        *slot = (axis.key.clone(), axis.values[rest % n].clone());
        rest /= n;
    }
    values
}

/// What the learners of one population share: the params but `learner` and `schedule`, and Δt.
fn population_key(params: &serde_json::Value, e: &Experiment) -> String {
    let mut shared = params.clone();
    if let Some(obj) = shared.as_object_mut() {
        obj.remove("learner");
        obj.remove("schedule");
        obj.insert("dt".into(), serde_json::json!(e.learner.dt));
    }
    shared.to_string()
}

/// Configuration `c` (0-based) of the sweep, with the axis `values` over the base `sets`:
/// loaded and validated as `train --config FILE --set …` loads it and hashed as `train`
/// hashes it; and the task's record name.
fn configuration(
    path: &Path,
    task: TaskKind,
    config: Option<&str>,
    sets: &[String],
    values: Vec<(String, toml::Value)>,
    c: usize,
) -> crate::Result<(Configuration, String)> {
    let mut all = sets.to_vec();
    all.extend(values.iter().map(|(k, v)| set_string(k, v)));
    let shown = describe(&values);
    let bad = |m: &dyn std::fmt::Display| {
        bad_file(path, format!("configuration {} ({shown}): {m}", c + 1))
    };
    let exp = Experiment::load(task, config, &all).map_err(|e| {
        // The values came from this file, not from --set: drop that prefix.
        let mut m = e.to_string();
        if let Some(set) = all.iter().find(|s| m.starts_with(&format!("--set {s}: "))) {
            m = m[format!("--set {set}: ").len()..].to_string();
        }
        bad(&m)
    })?;
    let t = task.build(&exp).map_err(|e| bad(&e))?;
    let params = task.params_json(&exp, t.as_task()).map_err(|e| bad(&e))?;
    if exp.schedule.trials == 0 || exp.schedule.chunk == 0 {
        return Err(bad(&format!(
            "schedule.trials = {} and schedule.chunk = {} must be ≥ 1",
            exp.schedule.trials, exp.schedule.chunk
        )));
    }
    let hash = results::config_hash(&params);
    let population_key = population_key(&params, &exp);
    let conf = Configuration {
        experiment: exp,
        values,
        params: Arc::new(params),
        hash,
        population_key,
    };
    Ok((conf, t.as_task().name().to_string()))
}

/// The `n` configurations of the sweep, in order, no two the same after loading; and the
/// task's record name.
fn configurations(
    path: &Path,
    task: TaskKind,
    config: Option<&str>,
    sets: &[String],
    axes: &[Axis],
    n: usize,
) -> crate::Result<(Vec<Configuration>, String)> {
    let mut configs: Vec<Configuration> = Vec::with_capacity(n);
    let mut by_hash: HashMap<String, usize> = HashMap::new();
    let mut task_name = String::new();
    for c in 0..n {
        let (conf, name) = configuration(path, task, config, sets, values_at(axes, c), c)?;
        if let Some(&other) = by_hash.get(&conf.hash) {
            return Err(bad_file(
                path,
                format!(
                    "configurations {} ({}) and {} ({}) are the same after loading (e.g. two \
                     values that are equal in f32); each must be distinct",
                    other + 1,
                    describe(&configs[other].values),
                    c + 1,
                    describe(&conf.values)
                ),
            ));
        }
        by_hash.insert(conf.hash.clone(), c);
        configs.push(conf);
        task_name = name;
    }
    Ok((configs, task_name))
}

impl Plan {
    /// Read, expand and validate a sweep file. `overrides` are `--set` strings applied after
    /// the base configuration and before the axes (e.g. `schedule.trials=40` from `--trials`).
    pub fn load(path: &Path, overrides: &[String]) -> crate::Result<Plan> {
        let file = read_sweep_file(path)?;
        let task = file.task(path)?;
        let config = file.config_path(path)?;
        let seeds = parse_seeds(path, file.seeds.as_ref())?;
        let max_learners = file.max_learners(path)?;
        let defaults = toml::Value::try_from(Experiment::for_task(task))
            .map_err(|e| crate::Error::Other(anyhow::anyhow!("config: {e}")))?;
        let base = section(path, &defaults, "base", file.base.as_ref())?;
        let mut sets: Vec<String> = base.iter().map(|(k, v)| set_string(k, v)).collect();
        sets.extend(overrides.iter().cloned());
        let axes = axes(path, &defaults, file.sweep.as_ref())?;
        let n = count_configs(path, &axes, seeds.len())?;
        let (configs, task_name) = configurations(path, task, config.as_deref(), &sets, &axes, n)?;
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

    /// Group runs into populations by what learners of a population must share, in order of
    /// first appearance, runs in order: each group's runs flow through one population's
    /// slots (`max_learners` of them at most, refilled as learners finish).
    pub fn populations(&self, runs: &[PlannedRun]) -> Vec<Vec<PlannedRun>> {
        let mut order: Vec<&str> = Vec::new();
        let mut groups: BTreeMap<&str, Vec<PlannedRun>> = BTreeMap::new();
        for r in runs {
            let key = self.configs[r.config].population_key.as_str();
            if !groups.contains_key(key) {
                order.push(key);
            }
            groups.entry(key).or_default().push(r.clone());
        }
        order
            .into_iter()
            .map(|key| groups.remove(key).unwrap_or_default())
            .collect()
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
    /// GPU bytes per learner in each storage buffer (one binding per buffer and chunk of learners).
    pub gpu_buffers: Vec<(&'static str, u64)>,
    /// GPU bytes per learner of each buffer one chunk of a GPU population binds or maps (the
    /// above and the read-back of counters and event lists; `population::gpu::chunk_buffer_bytes`).
    pub gpu_chunk_buffers: Vec<u64>,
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
        let gpu = crate::population::gpu::learner_buffers(&lay);
        let (nets, scratch, state, counters) = (gpu[0].2, gpu[1].2, gpu[2].2, gpu[3].2);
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
            gpu_buffers: gpu.iter().map(|&(name, _, b)| (name, b)).collect(),
            gpu_chunk_buffers: crate::population::gpu::chunk_buffer_bytes(&lay)
                .iter()
                .map(|&(_, b)| b)
                .collect(),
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

    /// The learners of one chunk of a GPU population at these limits (the backend splits a
    /// population into such chunks, each of its buffers one binding):
    /// [`crate::gpu::learners_per_chunk`], 0 when one learner does not fit.
    pub fn gpu_chunk(&self, limits: &wgpu::Limits) -> u64 {
        self.gpu_chunk_with(
            limits
                .max_storage_buffer_binding_size
                .min(limits.max_buffer_size),
            limits.max_compute_workgroups_per_dimension,
        )
    }

    /// The learners of one chunk at `binding_bytes` per binding and at most `max_workgroups`
    /// workgroups per dimension.
    pub fn gpu_chunk_with(&self, binding_bytes: u64, max_workgroups: u32) -> u64 {
        crate::gpu::learners_per_chunk(
            self.gpu_chunk_buffers.iter().copied(),
            binding_bytes,
            max_workgroups,
        )
    }

    /// The largest population a GPU with these limits takes: 0 when one learner's slice of a
    /// buffer exceeds a binding; else as many learners as fit in `memory` bytes (all buffers
    /// together), or `u64::MAX` when the memory is not known (wgpu does not report it). The
    /// population is split into chunks of [`Memory::gpu_chunk`] learners, so the binding
    /// limit bounds a learner, not the population.
    pub fn max_gpu(&self, limits: &wgpu::Limits, memory: Option<u64>) -> u64 {
        if self.gpu_chunk(limits) == 0 {
            return 0;
        }
        memory.map_or(u64::MAX, |m| m / self.gpu_total().max(1))
    }
}
