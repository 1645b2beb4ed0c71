//! Run records: one JSON line per finished learner-run in `runs.jsonl` (CLI.md), appended and
//! flushed line by line so that a killed run loses nothing that finished.

use crate::learner::{status, Counters};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::io::Write;
use std::path::Path;

/// One finished learner-run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunRecord {
    /// Stable id: `{task}-{config_hash}-{seed}`.
    pub run_id: String,
    /// Task name.
    pub task: String,
    /// Seed.
    pub seed: u32,
    /// Hash of `params` (16 hex digits, FNV-1a 64 of its JSON).
    pub config_hash: String,
    /// Every parameter used (task, learner, schedule, plant).
    pub params: serde_json::Value,
    /// A successful trial happened within the budget.
    pub success: bool,
    /// 1-based index of the first successful trial.
    pub trials_to_success: Option<u32>,
    /// 1-based index of the trial completing the first 3 consecutive successes (SPEC §3.6).
    pub trials_to_three: Option<u32>,
    /// Trials run.
    pub trials: u32,
    /// Units per network at the end of the run.
    pub units: BTreeMap<String, u32>,
    /// Allocation requests refused because the network was at capacity (0 for most runs).
    pub capacity_refusals: BTreeMap<String, u32>,
    /// How the run ended: `learned` (stopped at the evaluation where it had learned),
    /// `succeeded` (its budget ended after a successful trial, or it stopped at one), `budget`
    /// or `diverged`.
    pub outcome: String,
    /// Control step at which the run diverged.
    pub diverged_at_step: Option<u32>,
    /// Simulated seconds over all trials.
    pub sim_seconds: f64,
    /// Wall-clock seconds from the population's start until this learner finished.
    pub wall_seconds: f64,
    /// `cpu` or `gpu`.
    pub backend: String,
    /// The adapter, e.g. `cpu: 2 threads`.
    pub adapter: String,
    /// Program version.
    pub version: String,
    /// The noise-free evaluation trial with the final networks (`train --save-policies`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_eval: Option<crate::replay::Evaluation>,
    /// Task `hierarchical-learned`: what the upper level settled on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<crate::upper::UpperRecord>,
    /// Robot tasks: the highest head height of any trial (m). A progress measure for runs
    /// that did not succeed; standing, the head is at l (1.5 m with the default links).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub best_head: Option<f32>,
    /// Whether the run learned: at a greedy evaluation its policy stood from x(0) and from
    /// at least `schedule.learned_fraction` of the starts ([`crate::evaluate`]). Absent in
    /// records of earlier versions, which were not evaluated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned: Option<bool>,
    /// Trials run before the evaluation at which the run learned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trials_to_learned: Option<u32>,
    /// The last evaluation's share of starts that stood, of `schedule.eval_starts + 1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stand_fraction: Option<f32>,
    /// Whether the last evaluation stood from x(0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stands_from_x0: Option<bool>,
    /// Every evaluation of the run: (trials run, starts that stood, starts tried). An
    /// evaluation whose start from x(0) failed tries no other start (it cannot have learned),
    /// except the last, which tries all `schedule.eval_starts + 1`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub evaluations: Vec<[u32; 3]>,
    /// Which policy `--save-policies` saved: `final`, the networks at the end of the run
    /// (the ones that learned, for a run that stopped when it learned).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub saved_policy: Option<String>,
    /// Robot tasks: the longest time the head stayed at or above the standing height
    /// (`plain.stand_fraction` · l) in one trial (s). A success holds it for the trial's final
    /// `plain.stand_seconds` (the hierarchical task's default success rule asks for its final
    /// posture tube instead, `hierarchical.success`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub longest_hold: Option<f32>,
}

/// FNV-1a 64 of a string, as 16 hex digits: a stable hash across builds and platforms.
pub fn fnv1a_hex(s: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// The hash of a parameter object.
pub fn config_hash(params: &serde_json::Value) -> String {
    fnv1a_hex(&params.to_string())
}

/// The run id of (task, config hash, seed).
pub fn run_id(task: &str, config_hash: &str, seed: u32) -> String {
    format!("{task}-{config_hash}-{seed}")
}

/// Network names of a learner with `n_pairs` actor–critic pairs, index 2p critic, 2p+1 actor.
pub fn network_names(n_pairs: usize) -> Vec<String> {
    if n_pairs == 1 {
        return vec!["critic".into(), "actor".into()];
    }
    (1..=n_pairs)
        .flat_map(|p| [format!("critic{p}"), format!("actor{p}")])
        .collect()
}

/// Outcome string of a finished learner.
pub fn outcome(c: &Counters) -> &'static str {
    match c.status {
        status::SUCCEEDED => "succeeded",
        status::DIVERGED => "diverged",
        status::LEARNED => "learned",
        _ => "budget",
    }
}

/// The record fields that come from a learner's counters: (success, trials_to_success,
/// trials_to_three, trials, units, refusals, outcome, diverged_at_step).
#[allow(clippy::type_complexity)]
pub fn from_counters(
    c: &Counters,
    n_pairs: usize,
) -> (
    bool,
    Option<u32>,
    Option<u32>,
    u32,
    BTreeMap<String, u32>,
    BTreeMap<String, u32>,
    &'static str,
    Option<u32>,
) {
    let names = network_names(n_pairs);
    let units = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), c.units[i]))
        .collect();
    let refused = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.clone(), c.refused[i]))
        .collect();
    let nz = |v: u32| (v > 0).then_some(v);
    // A diverged trial counts as run.
    let trials = if c.status == status::DIVERGED {
        c.trial + 1
    } else {
        c.trial
    };
    (
        c.first_success > 0,
        nz(c.first_success),
        nz(c.first_three),
        trials,
        units,
        refused,
        outcome(c),
        (c.status == status::DIVERGED).then_some(c.diverged_at),
    )
}

/// Run ids already in a `runs.jsonl` (empty when the file does not exist).
pub fn read_ids(path: &Path) -> crate::Result<HashSet<String>> {
    Ok(read_records(path)?.into_iter().map(|r| r.run_id).collect())
}

/// All records of a `runs.jsonl` (empty when the file does not exist). A torn last line (a
/// killed writer) is skipped; any other bad line is an error.
pub fn read_records(path: &Path) -> crate::Result<Vec<RunRecord>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e.into()),
    };
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let mut out = Vec::with_capacity(lines.len());
    for (i, line) in lines.iter().enumerate() {
        match serde_json::from_str::<RunRecord>(line) {
            Ok(r) => out.push(r),
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {}
            Err(e) => {
                return Err(crate::Error::bad(format!(
                    "{}: line {}: {e}",
                    path.display(),
                    i + 1
                )))
            }
        }
    }
    Ok(out)
}

/// Appends records to a `runs.jsonl`, one flushed line each.
#[derive(Debug)]
pub struct Appender {
    file: std::fs::File,
}

impl Appender {
    /// Open (create) for appending. A torn last line (a writer killed mid-line) is cut off
    /// first: it is not a record, and its run, absent from the complete lines, runs again. No
    /// complete line is ever touched.
    pub fn open(path: &Path) -> crate::Result<Self> {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        let text = std::fs::read(path)?;
        if !text.is_empty() && text.last() != Some(&b'\n') {
            let keep = text.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            file.set_len(keep as u64)?;
        }
        Ok(Appender { file })
    }

    /// Append one record and flush it.
    pub fn append(&mut self, r: &RunRecord) -> crate::Result<()> {
        let mut line = serde_json::to_string(r).map_err(|e| anyhow::anyhow!(e))?;
        line.push('\n');
        self.file.write_all(line.as_bytes())?;
        self.file.flush()?;
        Ok(())
    }
}
