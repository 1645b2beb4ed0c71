//! `standup merge DIR... --out DIR`: the union of the `runs.jsonl` of shards (or of any runs
//! directories), deduplicated by run id, into `OUT/runs.jsonl` and `OUT/table.md`.
//!
//! The same run id twice with the same content is one run; with different content (the
//! wall time and the adapter, which say where and how fast it ran, aside) it is an error
//! naming both files, and nothing is written. `OUT/runs.jsonl`, when it exists, is one of the
//! inputs, so merging again is a no-op. Records are written sorted by (task, config hash,
//! seed): the output does not depend on the order of the inputs. The output directory is
//! locked for the merge ([`crate::lock`]), so a running job there makes it refuse, and both
//! files are written whole (temporary file and rename).

use crate::report;
use crate::results::{self, RunRecord};
use clap::Args;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Flags of `standup merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Directories holding runs.jsonl (e.g. one per shard).
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// No summary line.
    #[arg(long)]
    pub quiet: bool,
}

/// A record as compared between copies: without the fields that say where it ran.
fn comparable(r: &RunRecord) -> serde_json::Value {
    let mut v = serde_json::to_value(r).expect("records serialise");
    if let Some(o) = v.as_object_mut() {
        o.remove("wall_seconds");
        o.remove("adapter");
    }
    v
}

/// The first field in which two records differ.
fn first_difference(a: &serde_json::Value, b: &serde_json::Value) -> String {
    match (a.as_object(), b.as_object()) {
        (Some(x), Some(y)) => x
            .iter()
            .find(|(k, v)| y.get(*k) != Some(*v))
            .map(|(k, v)| {
                format!(
                    "{k}: {v} vs {}",
                    y.get(k).unwrap_or(&serde_json::Value::Null)
                )
            })
            .unwrap_or_else(|| "field set".into()),
        _ => "record".into(),
    }
}

/// Merge the records of `inputs` (files), first copy of each run kept. Errors name both files
/// of a conflicting run.
pub fn merge_records(inputs: &[PathBuf]) -> crate::Result<(Vec<RunRecord>, usize)> {
    let mut seen: HashMap<String, (usize, serde_json::Value)> = HashMap::new();
    let mut out: Vec<RunRecord> = Vec::new();
    let mut duplicates = 0;
    for (f, path) in inputs.iter().enumerate() {
        for r in results::read_records(path)? {
            let c = comparable(&r);
            match seen.get(&r.run_id) {
                Some((_, prev)) if *prev == c => duplicates += 1,
                Some((g, prev)) => {
                    return Err(crate::Error::bad(format!(
                        "run {} differs between {} and {} ({}); not merged",
                        r.run_id,
                        inputs[*g].display(),
                        path.display(),
                        first_difference(prev, &c)
                    )))
                }
                None => {
                    seen.insert(r.run_id.clone(), (f, c));
                    out.push(r);
                }
            }
        }
    }
    out.sort_by(|a, b| {
        (&a.task, &a.config_hash, a.seed, &a.run_id).cmp(&(
            &b.task,
            &b.config_hash,
            b.seed,
            &b.run_id,
        ))
    });
    Ok((out, duplicates))
}

/// Whether two paths name the same directory.
fn same_dir(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
}

/// The input files of a merge into `out`: `out/runs.jsonl` when it exists, then each
/// directory's (the output directory itself once).
fn input_files(a: &MergeArgs) -> Vec<PathBuf> {
    let mut inputs: Vec<PathBuf> = Vec::new();
    let out_runs = a.out.join("runs.jsonl");
    if out_runs.exists() {
        inputs.push(out_runs.clone());
    }
    for d in &a.dirs {
        if out_runs.exists() && same_dir(d, &a.out) {
            continue;
        }
        inputs.push(d.join("runs.jsonl"));
    }
    inputs
}

/// Run `standup merge`.
pub fn run(a: &MergeArgs) -> crate::Result<()> {
    for d in &a.dirs {
        if !d.join("runs.jsonl").is_file() {
            return Err(crate::Error::bad(format!(
                "{}: no runs.jsonl here (merge takes directories written by sweep or train)",
                d.display()
            )));
        }
    }
    // A running train or sweep on --out would append after the merge read its runs.jsonl,
    // and the merged file would replace those lines: refuse it, and hold the directory from
    // before its runs.jsonl is read until the merge is written. A directory that does not
    // exist yet is made only once the inputs are known to merge (a conflict writes nothing),
    // and its runs.jsonl, if one appeared meanwhile, read once it is held.
    let early = if a.out.is_dir() {
        Some(crate::lock::DirLock::acquire(&a.out)?)
    } else {
        None
    };
    let mut inputs = input_files(a);
    let (mut records, mut duplicates) = merge_records(&inputs)?;
    let _lock = match early {
        Some(l) => l,
        None => {
            std::fs::create_dir_all(&a.out)
                .map_err(|err| crate::Error::bad(format!("--out {}: {err}", a.out.display())))?;
            let l = crate::lock::DirLock::acquire(&a.out)?;
            if a.out.join("runs.jsonl").exists() {
                // Written by another process in the meantime: it is an input too.
                inputs = input_files(a);
                (records, duplicates) = merge_records(&inputs)?;
            }
            l
        }
    };
    let out_runs = a.out.join("runs.jsonl");
    let mut text = String::new();
    for r in &records {
        text.push_str(&serde_json::to_string(r).map_err(|e| anyhow::anyhow!(e))?);
        text.push('\n');
    }
    crate::atomic_write::write_atomic(&out_runs, &text)?;
    report::write_table(&a.out)?;
    if !a.quiet {
        eprintln!(
            "standup: {} runs from {} files ({duplicates} duplicates dropped) in {}",
            records.len(),
            inputs.len(),
            out_runs.display()
        );
    }
    Ok(())
}
