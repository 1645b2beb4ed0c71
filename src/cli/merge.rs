//! `standup merge DIR... --out DIR`: the union of the `runs.jsonl` of shards (or of any runs
//! directories), deduplicated by run id, into `OUT/runs.jsonl` and `OUT/table.md`.
//!
//! Each record is copied byte for byte, as its run wrote it (the fields this version does
//! not know included): merging changes no number. The same run id twice with the same
//! content is one run (the first copy is kept); with different content (the wall time and
//! the adapter, which say where and how fast it ran, aside; every other field compared,
//! unknown ones too) it is an error naming both files, and nothing is written. `OUT/runs.jsonl`, when it exists, is one of the
//! inputs, so merging again is a no-op. Records are written sorted by (task, config hash,
//! seed): the output does not depend on the order of the inputs. The output directory is
//! locked for the merge ([`crate::lock`]), so a running job there makes it refuse, and both
//! files are written whole (temporary file and rename).

use crate::report;
use crate::results;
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

/// Merge the record lines of `inputs` (files), first copy of each run kept, sorted by (task,
/// config hash, seed, run id); and the number of copies dropped. Each line is kept byte for
/// byte ([`results::RecordLine`]). Errors name both files (and lines) of a conflicting run.
pub fn merge_records(inputs: &[PathBuf]) -> crate::Result<(Vec<results::RecordLine>, usize)> {
    let mut seen: HashMap<String, (usize, usize)> = HashMap::new();
    let mut out: Vec<results::RecordLine> = Vec::new();
    let mut duplicates = 0;
    for (f, path) in inputs.iter().enumerate() {
        for l in results::read_lines(path)? {
            match seen.get(&l.record.run_id) {
                Some(&(g, k)) => {
                    let prev = &out[k];
                    prev.same_run_as(&l).map_err(|diff| {
                        crate::Error::bad(format!(
                            "run {} differs between {} (line {}) and {} (line {}) ({diff}); \
                             not merged",
                            l.record.run_id,
                            inputs[g].display(),
                            prev.number,
                            path.display(),
                            l.number
                        ))
                    })?;
                    duplicates += 1;
                }
                None => {
                    seen.insert(l.record.run_id.clone(), (f, out.len()));
                    out.push(l);
                }
            }
        }
    }
    out.sort_by(|a, b| {
        let (a, b) = (&a.record, &b.record);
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
    let mut text = String::with_capacity(records.iter().map(|l| l.text.len() + 1).sum());
    for l in &records {
        text.push_str(&l.text);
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
