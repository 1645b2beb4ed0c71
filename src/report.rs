//! Tables from run records: success rate with a Wilson 95 % interval, trials to success
//! (median and interquartile range), units per network.

use crate::results::RunRecord;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::Path;

/// Wilson score interval for `successes` out of `n` at z = 1.96: (low, high).
pub fn wilson(successes: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let z = 1.959_964f64;
    let nf = n as f64;
    let p = successes as f64 / nf;
    let denom = 1.0 + z * z / nf;
    let centre = (p + z * z / (2.0 * nf)) / denom;
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt() / denom;
    ((centre - half).max(0.0), (centre + half).min(1.0))
}

/// Quantile q of sorted values, linear interpolation between order statistics.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (pos - lo as f64) * (sorted[hi] - sorted[lo])
}

/// A Markdown table, one row per (task, config hash).
pub fn table_md(records: &[RunRecord]) -> String {
    let mut groups: BTreeMap<(String, String), Vec<&RunRecord>> = BTreeMap::new();
    for r in records {
        groups
            .entry((r.task.clone(), r.config_hash.clone()))
            .or_default()
            .push(r);
    }
    let mut s = String::new();
    s.push_str(
        "| task | config | runs | successes | rate (95% CI) | trials to success: median [IQR] \
         | units (mean over runs) | diverged |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for ((task, hash), rs) in &groups {
        let n = rs.len();
        let k = rs.iter().filter(|r| r.success).count();
        let (lo, hi) = wilson(k, n);
        let mut t: Vec<f64> = rs
            .iter()
            .filter_map(|r| r.trials_to_success.map(f64::from))
            .collect();
        t.sort_by(f64::total_cmp);
        let trials = if t.is_empty() {
            "–".to_string()
        } else {
            format!(
                "{:.0} [{:.0}, {:.0}]",
                quantile(&t, 0.5),
                quantile(&t, 0.25),
                quantile(&t, 0.75)
            )
        };
        let mut units: BTreeMap<&str, f64> = BTreeMap::new();
        for r in rs {
            for (name, c) in &r.units {
                *units.entry(name).or_default() += *c as f64 / n as f64;
            }
        }
        let units = units
            .iter()
            .map(|(k, v)| format!("{k} {v:.0}"))
            .collect::<Vec<_>>()
            .join(", ");
        let diverged = rs.iter().filter(|r| r.outcome == "diverged").count();
        let _ = writeln!(
            s,
            "| {task} | {hash} | {n} | {k} | {:.2} ({lo:.2}–{hi:.2}) | {trials} | {units} | {diverged} |",
            k as f64 / n as f64
        );
    }
    s
}

/// Write `table.md` for the records of `dir/runs.jsonl`, through a temporary file and a rename.
pub fn write_table(dir: &Path) -> crate::Result<()> {
    let records = crate::results::read_records(&dir.join("runs.jsonl"))?;
    let tmp = dir.join("table.md.tmp");
    std::fs::write(&tmp, table_md(&records))?;
    std::fs::rename(&tmp, dir.join("table.md"))?;
    Ok(())
}
