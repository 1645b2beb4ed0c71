//! `standup table DIR [--format md|csv|json] [--group-by key,...] [--curve]`.

use crate::report;
use crate::results;
use clap::Args;
use std::path::PathBuf;

/// Flags of `standup table`.
#[derive(Debug, Args)]
pub struct TableArgs {
    /// Directory holding runs.jsonl.
    pub dir: PathBuf,
    /// Output format: md | csv | json.
    #[arg(long, default_value = "md")]
    pub format: String,
    /// Comma-separated grouping keys: record fields (task, config_hash, seed, backend, ...)
    /// or parameter paths (learner.eta_a, robot.trunk_length, ...). Default: task,config_hash.
    #[arg(long, value_delimiter = ',')]
    pub group_by: Vec<String>,
    /// Print the success-by-trial curve instead (CSV: keys, trial, fraction succeeded; runs
    /// that never succeeded are censored at their budget).
    #[arg(long)]
    pub curve: bool,
    /// Leave out the wall-time column, so that tables of the same runs compare byte for byte.
    #[arg(long)]
    pub no_wall: bool,
}

/// Run `standup table`.
pub fn run(a: &TableArgs) -> crate::Result<()> {
    if !["md", "csv", "json"].contains(&a.format.as_str()) {
        return Err(crate::Error::bad(format!(
            "--format {}: allowed: md, csv, json",
            a.format
        )));
    }
    let path = a.dir.join("runs.jsonl");
    if !path.exists() {
        return Err(crate::Error::bad(format!(
            "{}: no runs.jsonl here",
            a.dir.display()
        )));
    }
    let records = results::read_records(&path)?;
    if a.curve {
        out!("{}", curve_csv(&records, &a.group_by)?);
        return Ok(());
    }
    let groups = report::summarise(&records, &a.group_by)?;
    let text = match a.format.as_str() {
        "md" => report::to_markdown_with(&groups, !a.no_wall),
        "csv" => report::to_csv_with(&groups, !a.no_wall),
        _ => report::to_json_with(&groups, !a.no_wall),
    };
    out!("{text}");
    Ok(())
}

/// The success-by-trial curve of every group as CSV, one row per (group, trial) where the
/// fraction rises, plus a closing row at the group's budget. Each record is grouped once, so
/// the time is linear in the records.
pub fn curve_csv(records: &[results::RunRecord], keys: &[String]) -> crate::Result<String> {
    let groups = report::group(records, keys)?;
    let names: Vec<String> = groups
        .first()
        .map(|(k, _)| k.iter().map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    let mut out = names.join(",");
    out.push_str(if names.is_empty() { "" } else { "," });
    out.push_str("trial,fraction_succeeded\n");
    for (key, members) in groups {
        let budget = report::summarise_group(key.clone(), &members).budget;
        let prefix: String = key.iter().map(|(_, v)| format!("{v},")).collect();
        let mut last = 0.0;
        out.push_str(&format!("{prefix}0,0\n"));
        for (t, f) in report::success_curve(members.iter().copied()) {
            out.push_str(&format!("{prefix}{t},{f:.6}\n"));
            last = f;
        }
        out.push_str(&format!("{prefix}{budget},{last:.6}\n"));
    }
    Ok(out)
}
