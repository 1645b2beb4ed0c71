//! Run records: one JSON line per finished learner-run in `runs.jsonl` (docs/cli.md), appended and
//! flushed line by line so that a killed run loses nothing that finished.

use crate::learner::{status, Counters};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap, HashSet};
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
    /// 1-based index of the trial completing the first 3 consecutive successes (docs/model.md §3.6).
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
    /// A GPU run finished on the CPU backend ([`crate::train::tail_limit`]): the trials it had
    /// run on the GPU.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cpu_tail_from_trial: Option<u32>,
    /// Program version.
    pub version: String,
    /// The noise-free evaluation trial with the final networks (`train --save-policies`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_eval: Option<crate::evaluate::Evaluation>,
    /// Task `hierarchical-learned`: what the upper level settled on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upper: Option<crate::task::hierarchical::upper::UpperRecord>,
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
pub(crate) fn fnv1a_hex(s: &str) -> String {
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
pub(crate) fn network_names(n_pairs: usize) -> Vec<String> {
    if n_pairs == 1 {
        return vec!["critic".into(), "actor".into()];
    }
    (1..=n_pairs)
        .flat_map(|p| [format!("critic{p}"), format!("actor{p}")])
        .collect()
}

/// Outcome string of a finished learner.
pub(crate) fn outcome(c: &Counters) -> &'static str {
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

/// The one rule for the last line of a JSON-lines file that has no final newline (a writer
/// stopped after the line, before its newline, or in the middle of it, perhaps inside a
/// multi-byte character): it is a line when it parses as a whole entry (`complete`), and is
/// completed with a newline before anything is appended; otherwise it is torn, is not
/// counted, and is cut before appending. Reader ([`read_lines`]) and appender
/// ([`Appender::open`]) both follow it, so a run counted as done on `--resume` is never cut,
/// and a cut run is rerun.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Tail {
    /// Empty, or ends with a newline.
    Terminated,
    /// The last line lacks its newline but is a whole entry.
    Unterminated,
    /// The last line is part of an entry, from this byte offset to the end.
    Torn(usize),
}

/// Classify the end of `bytes` by [`Tail`]'s rule; `complete` says whether a line is a whole
/// entry.
pub(crate) fn tail_of(bytes: &[u8], complete: impl Fn(&[u8]) -> bool) -> Tail {
    if bytes.is_empty() || bytes.last() == Some(&b'\n') {
        return Tail::Terminated;
    }
    let start = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let line = &bytes[start..];
    if line.iter().all(u8::is_ascii_whitespace) || !complete(line) {
        Tail::Torn(start)
    } else {
        Tail::Unterminated
    }
}

/// Whether a line is a whole run record.
fn is_record(line: &[u8]) -> bool {
    serde_json::from_slice::<RunRecord>(line).is_ok()
}

/// The note on stderr for a torn last line: the file, and `what` is done with the line.
fn note_torn(path: &Path, what: &str) {
    eprintln!(
        "standup: {}: the last line is incomplete (its writer stopped mid-line); {what}",
        path.display()
    );
}

/// One record line of a `runs.jsonl`: the record, and the line exactly as it was written
/// (without its newline), so that copies (`standup merge`) keep every byte, the fields this
/// version does not know included.
#[derive(Debug, Clone)]
pub struct RecordLine {
    /// The parsed record.
    pub record: RunRecord,
    /// The line's text, byte for byte.
    pub text: String,
    /// 1-based line number in its file.
    pub number: usize,
}

impl RecordLine {
    /// The whole line as JSON (every field, known or not; numbers parsed exactly), without the
    /// fields that say where and how fast the run ran (`wall_seconds`, `adapter`): what two
    /// copies of one run must agree on. An error for a line that is a record but not a JSON
    /// value serde_json can hold (a number beyond f64 in a field this version skips).
    fn comparable(&self) -> Result<serde_json::Value, String> {
        let mut v: serde_json::Value = serde_json::from_str(&self.text)
            .map_err(|e| format!("line {} cannot be compared: {e}", self.number))?;
        if let Some(o) = v.as_object_mut() {
            o.remove("wall_seconds");
            o.remove("adapter");
        }
        Ok(v)
    }

    /// Whether `other` is a copy of the same run: the same line, or the same content but for
    /// where and how fast it ran. Otherwise the first field in which they differ.
    pub fn same_run_as(&self, other: &RecordLine) -> Result<(), String> {
        if self.text == other.text {
            return Ok(());
        }
        let (a, b) = (self.comparable()?, other.comparable()?);
        if a == b {
            return Ok(());
        }
        Err(first_difference(&a, &b))
    }
}

/// The first field in which two records differ, with both values.
fn first_difference(a: &serde_json::Value, b: &serde_json::Value) -> String {
    let (Some(x), Some(y)) = (a.as_object(), b.as_object()) else {
        return "record".into();
    };
    let null = serde_json::Value::Null;
    x.iter()
        .find(|(k, v)| y.get(*k) != Some(*v))
        .map(|(k, v)| format!("{k}: {v} vs {}", y.get(k).unwrap_or(&null)))
        .or_else(|| {
            y.iter()
                .find(|(k, _)| !x.contains_key(*k))
                .map(|(k, v)| format!("{k}: absent vs {v}"))
        })
        .unwrap_or_else(|| "field set".into())
}

/// Every record line of a `runs.jsonl`, in file order (empty when the file does not exist).
/// A last line without its newline counts when it is a whole record; a torn one ([`Tail`],
/// cut anywhere, inside a character too) is left out with a note on stderr; any other bad
/// line is an error naming the file and the line. Duplicates are kept: see [`read_records`].
pub fn read_lines(path: &Path) -> crate::Result<Vec<RecordLine>> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(crate::Error::io(path, e)),
    };
    let body = match tail_of(&bytes, is_record) {
        Tail::Torn(start) => {
            note_torn(path, "it is left out");
            &bytes[..start]
        }
        _ => &bytes[..],
    };
    let mut out = Vec::new();
    for (i, line) in body.split(|&b| b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let at = || format!("{}: line {}", path.display(), i + 1);
        let text = std::str::from_utf8(line)
            .map_err(|e| crate::Error::bad(format!("{}: not UTF-8 text ({e})", at())))?;
        let record = serde_json::from_str::<RunRecord>(text)
            .map_err(|e| crate::Error::bad(format!("{}: {e}", at())))?;
        out.push(RecordLine {
            record,
            text: text.to_string(),
            number: i + 1,
        });
    }
    Ok(out)
}

/// The record lines of a `runs.jsonl` with each run once: a run recorded twice (a file
/// appended to itself, a copy merged in by hand) counts once, its first line kept, with a
/// note on stderr; two lines of one run id that differ (beyond `wall_seconds` and `adapter`)
/// are an error naming both lines, since no count could be right.
pub fn read_unique_lines(path: &Path) -> crate::Result<Vec<RecordLine>> {
    let lines = read_lines(path)?;
    let mut first: HashMap<&str, usize> = HashMap::with_capacity(lines.len());
    let mut keep = vec![true; lines.len()];
    let mut repeated: Option<(usize, usize)> = None;
    let mut dropped = 0usize;
    for (k, l) in lines.iter().enumerate() {
        match first.entry(l.record.run_id.as_str()) {
            std::collections::hash_map::Entry::Vacant(v) => {
                v.insert(k);
            }
            std::collections::hash_map::Entry::Occupied(o) => {
                let f = &lines[*o.get()];
                f.same_run_as(l).map_err(|diff| {
                    crate::Error::bad(format!(
                        "{}: run {} is recorded twice with different results (lines {} and \
                         {}; {diff}); remove the wrong line",
                        path.display(),
                        l.record.run_id,
                        f.number,
                        l.number
                    ))
                })?;
                keep[k] = false;
                dropped += 1;
                repeated.get_or_insert((f.number, l.number));
            }
        }
    }
    if let Some((a, b)) = repeated {
        eprintln!(
            "standup: {}: {dropped} line(s) repeat a run recorded before (e.g. line {b} repeats \
             line {a}); each run counts once",
            path.display()
        );
    }
    Ok(lines
        .into_iter()
        .zip(keep)
        .filter_map(|(l, k)| k.then_some(l))
        .collect())
}

/// All records of a `runs.jsonl`, each run once ([`read_unique_lines`]; empty when the file
/// does not exist).
pub fn read_records(path: &Path) -> crate::Result<Vec<RunRecord>> {
    Ok(read_unique_lines(path)?
        .into_iter()
        .map(|l| l.record)
        .collect())
}

/// Bring the end of a JSON-lines file into [`Tail`]'s rule before appending to it: complete
/// an unterminated whole entry with its newline, cut a torn one. No other line is touched.
fn repair_tail(
    file: &mut std::fs::File,
    path: &Path,
    complete: impl Fn(&[u8]) -> bool,
) -> crate::Result<()> {
    let text = std::fs::read(path).map_err(|e| crate::Error::io(path, e))?;
    match tail_of(&text, complete) {
        Tail::Terminated => {}
        Tail::Unterminated => file
            .write_all(b"\n")
            .and_then(|_| file.flush())
            .map_err(|e| crate::Error::io(path, e))?,
        Tail::Torn(start) => {
            note_torn(path, "it is cut, and its run runs again");
            file.set_len(start as u64)
                .map_err(|e| crate::Error::io(path, e))?;
        }
    }
    Ok(())
}

/// Appends records to a `runs.jsonl`, one flushed line each.
#[derive(Debug)]
pub struct Appender {
    file: std::fs::File,
    path: std::path::PathBuf,
}

impl Appender {
    /// Open (create) for appending, the end repaired by `Tail`'s rule first: a whole last
    /// record without its newline gets it (the run is done, as [`read_records`] counts it); a
    /// torn last line is cut (it is not a record, and its run, absent from the complete
    /// lines, runs again). No complete line is ever touched.
    pub fn open(path: &Path) -> crate::Result<Self> {
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| crate::Error::io(path, e))?;
        repair_tail(&mut file, path, is_record)?;
        Ok(Appender {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Append one record and flush it.
    pub(crate) fn append(&mut self, r: &RunRecord) -> crate::Result<()> {
        let mut line = serde_json::to_string(r).map_err(|e| anyhow::anyhow!(e))?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|e| crate::Error::io(&self.path, e))
    }
}

/// Whether a line is a whole `trials.jsonl` entry: a JSON object with a `run_id`.
fn is_trial_line(line: &[u8]) -> bool {
    serde_json::from_slice::<serde_json::Value>(line)
        .is_ok_and(|v| v.get("run_id").is_some_and(|id| id.is_string()))
}

/// Make a `trials.jsonl` agree with its `runs.jsonl` before a resumed run appends to it: keep
/// the lines of the runs in `done` (the run ids recorded in runs.jsonl), drop those of runs
/// that never finished (they run again from trial 0 and log their trials anew), and repair
/// the end by `Tail`'s rule. Rewritten atomically, and only when something changes. A
/// missing file is left missing.
pub fn reconcile_trial_log(path: &Path, done: &HashSet<String>) -> crate::Result<()> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(crate::Error::io(path, e)),
    };
    let tail = tail_of(&bytes, is_trial_line);
    let body = match tail {
        Tail::Torn(start) => {
            note_torn(path, "it is cut");
            &bytes[..start]
        }
        _ => &bytes[..],
    };
    let mut kept: Vec<u8> = Vec::with_capacity(body.len() + 1);
    for (i, line) in body.split(|&b| b == b'\n').enumerate() {
        if line.iter().all(u8::is_ascii_whitespace) {
            continue;
        }
        let v: serde_json::Value = serde_json::from_slice(line)
            .map_err(|e| crate::Error::bad(format!("{}: line {}: {e}", path.display(), i + 1)))?;
        if v["run_id"].as_str().is_some_and(|id| done.contains(id)) {
            kept.extend_from_slice(line);
            kept.push(b'\n');
        }
    }
    if kept != bytes {
        crate::atomic_write::write_atomic(path, &kept)?;
    }
    Ok(())
}
