//! `standup evaluate DIR [--starts N] [--format md|csv|json]`: re-assess every saved policy
//! of a run directory greedily, from x(0) and N perturbed starts.

use crate::evaluate::Assessment;
use crate::policy::{policy_path, Policy};
use clap::Args;
use std::path::PathBuf;

/// Flags of `standup evaluate`.
#[derive(Debug, Clone, Args)]
pub struct EvaluateArgs {
    /// Run directory of `standup train --save-policies`.
    pub dir: PathBuf,
    /// Perturbed starts besides x(0) (default: each run's `schedule.eval_starts`).
    #[arg(long)]
    pub starts: Option<u32>,
    /// Output format: md | csv | json.
    #[arg(long, default_value = "md")]
    pub format: String,
}

/// One policy's row.
#[derive(Debug, serde::Serialize)]
struct Row {
    run_id: String,
    stands_from_x0: bool,
    stand_fraction: f32,
    stands: u32,
    starts: u32,
}

/// Run `standup evaluate`.
pub fn run(a: &EvaluateArgs) -> crate::Result<()> {
    if !["md", "csv", "json"].contains(&a.format.as_str()) {
        return Err(crate::Error::bad(format!(
            "--format {}: allowed: md, csv, json",
            a.format
        )));
    }
    if a.starts.is_some_and(|n| n > 1000) {
        return Err(crate::Error::bad("--starts: at most 1000"));
    }
    let mut ids = crate::replay::list_policies(&a.dir);
    // Every run whose record says a policy was saved must have its file.
    let records = crate::results::read_records(&a.dir.join("runs.jsonl"))?;
    for r in records.iter().filter(|r| r.final_eval.is_some()) {
        if !ids.contains(&r.run_id) {
            return Err(crate::Error::bad(format!(
                "run {}: its policy {} is missing",
                r.run_id,
                policy_path(&a.dir, &r.run_id).display()
            )));
        }
    }
    if ids.is_empty() {
        return Err(crate::Error::bad(format!(
            "{} holds no saved policies (train with --save-policies)",
            a.dir.display()
        )));
    }
    ids.sort();
    let mut rows = Vec::with_capacity(ids.len());
    for id in &ids {
        let policy = Policy::read(&policy_path(&a.dir, id))?;
        let s: Assessment = crate::replay::assess_policy(&policy, a.starts)?;
        rows.push(Row {
            run_id: id.clone(),
            stands_from_x0: s.from_x0.success,
            stand_fraction: s.stand_fraction(),
            stands: s.stands,
            starts: s.starts,
        });
    }
    match a.format.as_str() {
        "json" => outln!(
            "{}",
            serde_json::to_string_pretty(&rows).map_err(|e| anyhow::anyhow!(e))?
        ),
        "csv" => {
            outln!("run_id,stands_from_x0,stand_fraction,stands,starts");
            for r in &rows {
                outln!(
                    "{},{},{:.4},{},{}",
                    r.run_id,
                    r.stands_from_x0,
                    r.stand_fraction,
                    r.stands,
                    r.starts
                );
            }
        }
        _ => {
            outln!("| run_id | stands from x(0) | stand_fraction | stood / starts |");
            outln!("|---|---|---|---|");
            for r in &rows {
                outln!(
                    "| {} | {} | {:.2} | {} / {} |",
                    r.run_id,
                    if r.stands_from_x0 { "yes" } else { "no" },
                    r.stand_fraction,
                    r.stands,
                    r.starts
                );
            }
        }
    }
    Ok(())
}
