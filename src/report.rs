//! Tables from run records (`standup table`, and `table.md` after every `standup train`):
//! per group of runs, the success rate with its Wilson 95 % interval, trials to first success,
//! units per network, simulated and wall seconds; Markdown, CSV or JSON.
//!
//! Trials to success are summarised two ways. Over the successful runs: median and
//! interquartile range. Over all runs, with the runs that never succeeded *censored* at their
//! budget rather than dropped: the success-by-trial curve F(t) = (runs succeeded by trial t) /
//! (all runs), and its median, the first t with F(t) ≥ 1/2 ("> budget" when fewer than half
//! succeeded). Every run of a group has the same budget in practice; with mixed budgets the
//! curve is the plain fraction, which is exact up to the smallest budget.

use crate::results::RunRecord;
use serde::Serialize;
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

/// Units of one network over the runs of a group.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct UnitStats {
    pub mean: f64,
    pub min: u32,
    pub max: u32,
}

/// The summary of one group of runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Group {
    /// The grouping key values, in `--group-by` order.
    #[serde(serialize_with = "ordered_map")]
    pub key: Vec<(String, String)>,
    pub runs: usize,
    pub successes: usize,
    pub rate: f64,
    pub rate_low: f64,
    pub rate_high: f64,
    /// Over successful runs.
    pub trials_median: Option<f64>,
    pub trials_q1: Option<f64>,
    pub trials_q3: Option<f64>,
    /// Over all runs, failures censored at the budget: first t with F(t) ≥ 1/2.
    pub trials_median_censored: Option<u32>,
    /// The largest trial budget among the runs (`schedule.trials`; the trials run by a run that
    /// never succeeded).
    pub budget: u32,
    pub units: BTreeMap<String, UnitStats>,
    pub diverged: usize,
    /// Simulated seconds per run (mean) and over all runs.
    pub sim_seconds_mean: f64,
    pub sim_seconds_total: f64,
    /// The longest wall time of a run of the group (populations run their learners together).
    pub wall_seconds_max: f64,
    /// Robot tasks: runs whose head stayed at standing height for `plain.stand_seconds` in
    /// some trial (a success's hold, whether or not the trial ended standing).
    pub held: Option<usize>,
    /// Robot tasks: median over runs of the run's longest hold at standing height (s).
    pub longest_hold_median: Option<f64>,
    /// Robot tasks: median over runs of the run's highest head (m).
    pub best_head_median: Option<f64>,
    /// Runs with greedy evaluations (records of earlier versions have none: "not evaluated").
    pub evaluated: usize,
    /// Evaluated runs that learned (a robust greedy policy, [`crate::evaluate`]).
    pub learned: usize,
    /// learned / evaluated and its Wilson 95% interval (0 when none was evaluated).
    pub learned_rate: f64,
    pub learned_low: f64,
    pub learned_high: f64,
    /// Trials to learned over the runs that learned: median and quartiles.
    pub learned_median: Option<f64>,
    pub learned_q1: Option<f64>,
    pub learned_q3: Option<f64>,
    /// Median over evaluated runs of the last evaluation's stand_fraction.
    pub stand_fraction_median: Option<f64>,
}

fn ordered_map<S: serde::Serializer>(kv: &[(String, String)], s: S) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    let mut m = s.serialize_map(Some(kv.len()))?;
    for (k, v) in kv {
        m.serialize_entry(k, v)?;
    }
    m.end()
}

/// The value of a grouping key in a record: a record field (`task`, `config_hash`, `seed`,
/// `backend`, ...) or a dotted path into `params` (`learner.eta_a`, `robot.trunk_length`).
pub fn key_value(r: &RunRecord, key: &str) -> Option<String> {
    key_value_in(r, &serde_json::to_value(r).ok()?, key)
}

/// [`key_value`] with the record's fields as JSON (`fields`), made once per record.
fn key_value_in(r: &RunRecord, fields: &serde_json::Value, key: &str) -> Option<String> {
    let from = |v: &serde_json::Value| match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    if let Some(v) = fields.get(key) {
        if key != "params" {
            return Some(from(v));
        }
    }
    let mut v = &r.params;
    for part in key.split('.') {
        v = v.get(part)?;
    }
    Some(from(v))
}

/// The key names and values of one group, in `--group-by` order.
pub type GroupKey = Vec<(String, String)>;

/// Records grouped by `keys` (default: task and config hash), groups in key order, each
/// group's records in file order; every record's key computed once. Unknown keys are an error
/// naming the key.
pub fn group<'a>(
    records: &'a [RunRecord],
    keys: &[String],
) -> crate::Result<Vec<(GroupKey, Vec<&'a RunRecord>)>> {
    let keys: Vec<String> = if keys.is_empty() {
        vec!["task".into(), "config_hash".into()]
    } else {
        keys.to_vec()
    };
    let mut groups: BTreeMap<Vec<String>, Vec<&RunRecord>> = BTreeMap::new();
    for r in records {
        let fields = serde_json::to_value(r).map_err(|e| anyhow::anyhow!(e))?;
        let mut k = Vec::with_capacity(keys.len());
        for key in &keys {
            let v = key_value_in(r, &fields, key).ok_or_else(|| {
                crate::Error::bad(format!(
                    "--group-by {key}: no such field in run {} (use a record field such as \
                     task or seed, or a parameter path such as learner.eta_a)",
                    r.run_id
                ))
            })?;
            k.push(v);
        }
        groups.entry(k).or_default().push(r);
    }
    Ok(groups
        .into_iter()
        .map(|(k, rs)| (keys.iter().cloned().zip(k).collect(), rs))
        .collect())
}

/// Group records by `keys` (default: task and config hash) and summarise each group.
/// Unknown keys are an error naming the key.
pub fn summarise(records: &[RunRecord], keys: &[String]) -> crate::Result<Vec<Group>> {
    Ok(group(records, keys)?
        .into_iter()
        .map(|(k, rs)| summarise_group(k, &rs))
        .collect())
}

/// The wall time that recorded `records` (in the order of their file): a file holds the
/// runs in the order they finished and each `wall_seconds` counts from its population's
/// start, so every stretch of non-decreasing `wall_seconds` is one population (one command,
/// or one of a sweep's populations) and the time is the sum of each stretch's last value.
/// Runs killed before they finished, and the time between commands, are not in it.
pub fn recorded_wall_seconds<'a>(records: impl IntoIterator<Item = &'a RunRecord>) -> f64 {
    let mut total = 0.0;
    let mut last: Option<f64> = None;
    for r in records {
        let w = r.wall_seconds;
        match last {
            Some(l) if w < l => total += l,
            _ => {}
        }
        last = Some(w);
    }
    total + last.unwrap_or(0.0)
}

/// The summary of one group's runs.
pub fn summarise_group(key: GroupKey, rs: &[&RunRecord]) -> Group {
    let n = rs.len();
    let k = rs.iter().filter(|r| r.success).count();
    let (lo, hi) = wilson(k, n);
    let mut t: Vec<f64> = rs
        .iter()
        .filter_map(|r| r.trials_to_success.map(f64::from))
        .collect();
    t.sort_by(f64::total_cmp);
    let q = |p: f64| (!t.is_empty()).then(|| quantile(&t, p));
    // A run that never succeeded is censored at its budget: the configured trial budget
    // (schedule.trials), or the trials it ran when a record has no schedule.
    let budget = rs
        .iter()
        .map(|r| {
            let configured = r.params["schedule"]["trials"].as_u64().unwrap_or(0) as u32;
            r.trials.max(configured)
        })
        .max()
        .unwrap_or(0);
    let censored = success_curve(rs.iter().copied())
        .into_iter()
        .find(|&(_, f)| 2.0 * f >= 1.0)
        .map(|(t, _)| t);
    let mut units: BTreeMap<String, UnitStats> = BTreeMap::new();
    for r in rs {
        for (name, &c) in &r.units {
            let e = units.entry(name.clone()).or_insert(UnitStats {
                mean: 0.0,
                min: u32::MAX,
                max: 0,
            });
            e.mean += c as f64 / n as f64;
            e.min = e.min.min(c);
            e.max = e.max.max(c);
        }
    }
    let sim_total: f64 = rs.iter().map(|r| r.sim_seconds).sum();
    // The progress fields, over the runs that carry them (the robot tasks' records).
    let holds: Vec<(f64, f64)> = rs
        .iter()
        .filter_map(|r| {
            let need = r.params["plain"]["stand_seconds"].as_f64().unwrap_or(1.0);
            r.longest_hold.map(|h| (h as f64, need))
        })
        .collect();
    let median_of = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| quantile(&v, 0.5))
    };
    let evaluated: Vec<&&RunRecord> = rs.iter().filter(|r| r.learned.is_some()).collect();
    let learned = evaluated.iter().filter(|r| r.learned == Some(true)).count();
    let (llo, lhi) = if evaluated.is_empty() {
        (0.0, 0.0)
    } else {
        wilson(learned, evaluated.len())
    };
    let mut tl: Vec<f64> = rs
        .iter()
        .filter_map(|r| r.trials_to_learned.map(f64::from))
        .collect();
    tl.sort_by(f64::total_cmp);
    let ql = |p: f64| (!tl.is_empty()).then(|| quantile(&tl, p));
    Group {
        key,
        runs: n,
        successes: k,
        rate: k as f64 / n as f64,
        rate_low: lo,
        rate_high: hi,
        trials_median: q(0.5),
        trials_q1: q(0.25),
        trials_q3: q(0.75),
        trials_median_censored: censored,
        budget,
        units,
        diverged: rs.iter().filter(|r| r.outcome == "diverged").count(),
        sim_seconds_mean: sim_total / n as f64,
        sim_seconds_total: sim_total,
        wall_seconds_max: rs.iter().map(|r| r.wall_seconds).fold(0.0, f64::max),
        // A hold counts whole control steps: allow the f32 rounding of steps × Δt.
        held: (!holds.is_empty()).then(|| holds.iter().filter(|(h, n)| *h >= n - 1e-4).count()),
        longest_hold_median: median_of(holds.iter().map(|(h, _)| *h).collect()),
        best_head_median: median_of(
            rs.iter()
                .filter_map(|r| r.best_head)
                .map(f64::from)
                .collect(),
        ),
        evaluated: evaluated.len(),
        learned,
        learned_rate: if evaluated.is_empty() {
            0.0
        } else {
            learned as f64 / evaluated.len() as f64
        },
        learned_low: llo,
        learned_high: lhi,
        learned_median: ql(0.5),
        learned_q1: ql(0.25),
        learned_q3: ql(0.75),
        stand_fraction_median: median_of(
            evaluated
                .iter()
                .filter_map(|r| r.stand_fraction)
                .map(f64::from)
                .collect(),
        ),
    }
}

/// The success-by-trial curve of a set of runs: (t, fraction of all runs that succeeded at or
/// before trial t), at each trial where the fraction rises. Runs that never succeeded stay in
/// the denominator (censored at their budget).
pub fn success_curve<'a>(rs: impl Iterator<Item = &'a RunRecord>) -> Vec<(u32, f64)> {
    let mut n = 0usize;
    let mut t: Vec<u32> = Vec::new();
    for r in rs {
        n += 1;
        if let Some(s) = r.trials_to_success {
            t.push(s);
        }
    }
    t.sort_unstable();
    let mut out: Vec<(u32, f64)> = Vec::new();
    for (i, &s) in t.iter().enumerate() {
        let f = (i + 1) as f64 / n as f64;
        match out.last_mut() {
            Some(last) if last.0 == s => last.1 = f,
            _ => out.push((s, f)),
        }
    }
    out
}

fn opt(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v:.0}"))
}

/// The rate cell of a group's Markdown row: `0.33 (0.15–0.58)`.
pub fn rate_text(g: &Group) -> String {
    format!("{:.2} ({:.2}–{:.2})", g.rate, g.rate_low, g.rate_high)
}

/// The trials-to-success cell: median [q1, q3] over the successful runs.
pub fn trials_text(g: &Group) -> String {
    format!(
        "{} [{}, {}]",
        opt(g.trials_median),
        opt(g.trials_q1),
        opt(g.trials_q3)
    )
}

/// The learned cell: `12/64, 0.19 (0.11–0.30)`, or `not evaluated` for records of earlier
/// versions; runs not evaluated are left out of the count.
pub fn learned_text(g: &Group) -> String {
    if g.evaluated == 0 {
        return "not evaluated".into();
    }
    let mut s = format!(
        "{}/{}, {:.2} ({:.2}–{:.2})",
        g.learned, g.evaluated, g.learned_rate, g.learned_low, g.learned_high
    );
    if g.evaluated < g.runs {
        let _ = write!(s, "; {} not evaluated", g.runs - g.evaluated);
    }
    s
}

/// The trials-to-learned cell: median [q1, q3] over the runs that learned.
pub fn learned_trials_text(g: &Group) -> String {
    format!(
        "{} [{}, {}]",
        opt(g.learned_median),
        opt(g.learned_q1),
        opt(g.learned_q3)
    )
}

/// The units cell: per network, mean (min–max).
pub fn units_text(u: &BTreeMap<String, UnitStats>) -> String {
    u.iter()
        .map(|(k, s)| format!("{k} {:.0} ({}–{})", s.mean, s.min, s.max))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The hold cell: runs that held for the success's time in some trial, and the median
/// longest hold, e.g. `3 (0.46)`; `–` for a task that measures no progress.
pub(crate) fn held_text(g: &Group) -> String {
    match (g.held, g.longest_hold_median) {
        (Some(k), Some(m)) => format!("{k} ({m:.2})"),
        _ => "–".into(),
    }
}

fn censored_text(g: &Group) -> String {
    match g.trials_median_censored {
        Some(t) => t.to_string(),
        None => format!("> {}", g.budget),
    }
}

/// Markdown.
pub(crate) fn to_markdown(groups: &[Group]) -> String {
    to_markdown_with(groups, true)
}

/// Markdown; `wall`: with the wall-time column (it differs run to run).
pub fn to_markdown_with(groups: &[Group], wall: bool) -> String {
    let keys: Vec<String> = groups
        .first()
        .map(|g| g.key.iter().map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    let mut s = String::new();
    for k in &keys {
        let _ = write!(s, "| {k} ");
    }
    s.push_str(
        "| runs | learned (95% CI) | trials to learned: median [IQR] | successes (a successful \
         trial) | rate (95% CI) | trials to success: median [IQR] | median, all runs \
         (censored) | units: mean (min–max) | diverged | held (longest hold, median s) | sim s \
         / run |",
    );
    s.push_str(if wall { " wall s |\n" } else { "\n" });
    s.push_str(&"|---".repeat(keys.len() + 11 + wall as usize));
    s.push_str("|\n");
    for g in groups {
        for (_, v) in &g.key {
            let _ = write!(s, "| {v} ");
        }
        let _ = write!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {:.0} |",
            g.runs,
            learned_text(g),
            learned_trials_text(g),
            g.successes,
            rate_text(g),
            trials_text(g),
            censored_text(g),
            units_text(&g.units),
            g.diverged,
            held_text(g),
            g.sim_seconds_mean,
        );
        if wall {
            let _ = write!(s, " {:.1} |", g.wall_seconds_max);
        }
        s.push('\n');
    }
    s
}

fn csv_field(v: &str) -> String {
    if v.contains([',', '"', '\n']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

/// CSV, one row per group; units as one column per network (mean). `wall`: with the
/// `wall_seconds_max` column (it differs run to run).
pub fn to_csv_with(groups: &[Group], wall: bool) -> String {
    let keys: Vec<String> = groups
        .first()
        .map(|g| g.key.iter().map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    let nets: std::collections::BTreeSet<String> = groups
        .iter()
        .flat_map(|g| g.units.keys().cloned())
        .collect();
    let mut s = String::new();
    let mut header: Vec<String> = keys.clone();
    header.extend(
        [
            "runs",
            "successes",
            "rate",
            "rate_low",
            "rate_high",
            "trials_median",
            "trials_q1",
            "trials_q3",
            "trials_median_censored",
            "budget",
            "diverged",
            "sim_seconds_mean",
            "held",
            "longest_hold_median",
            "best_head_median",
            "evaluated",
            "learned",
            "learned_rate",
            "learned_low",
            "learned_high",
            "trials_to_learned_median",
            "stand_fraction_median",
        ]
        .map(String::from),
    );
    if wall {
        header.push("wall_seconds_max".into());
    }
    header.extend(nets.iter().map(|n| format!("units_{n}")));
    s.push_str(&header.join(","));
    s.push('\n');
    let o = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v}"));
    for g in groups {
        let mut row: Vec<String> = g.key.iter().map(|(_, v)| csv_field(v)).collect();
        row.extend([
            g.runs.to_string(),
            g.successes.to_string(),
            format!("{:.6}", g.rate),
            format!("{:.6}", g.rate_low),
            format!("{:.6}", g.rate_high),
            o(g.trials_median),
            o(g.trials_q1),
            o(g.trials_q3),
            g.trials_median_censored
                .map_or(String::new(), |t| t.to_string()),
            g.budget.to_string(),
            g.diverged.to_string(),
            format!("{:.3}", g.sim_seconds_mean),
            g.held.map_or(String::new(), |k| k.to_string()),
            g.longest_hold_median
                .map_or(String::new(), |v| format!("{v:.3}")),
            g.best_head_median
                .map_or(String::new(), |v| format!("{v:.3}")),
            g.evaluated.to_string(),
            g.learned.to_string(),
            format!("{:.6}", g.learned_rate),
            format!("{:.6}", g.learned_low),
            format!("{:.6}", g.learned_high),
            o(g.learned_median),
            g.stand_fraction_median
                .map_or(String::new(), |v| format!("{v:.3}")),
        ]);
        if wall {
            row.push(format!("{:.3}", g.wall_seconds_max));
        }
        row.extend(nets.iter().map(|n| {
            g.units
                .get(n)
                .map_or(String::new(), |u| format!("{:.2}", u.mean))
        }));
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s
}

/// JSON: an array of groups. `wall`: with `wall_seconds_max` (it differs run to run).
pub fn to_json_with(groups: &[Group], wall: bool) -> String {
    let mut v = serde_json::to_value(groups).expect("groups serialise");
    if !wall {
        for g in v.as_array_mut().into_iter().flatten() {
            if let Some(o) = g.as_object_mut() {
                o.remove("wall_seconds_max");
            }
        }
    }
    serde_json::to_string_pretty(&v).expect("groups serialise") + "\n"
}

/// The Markdown table of records grouped by task and config hash.
pub(crate) fn table_md(records: &[RunRecord]) -> String {
    to_markdown(&summarise(records, &[]).expect("default keys exist in every record"))
}

/// Write `table.md` for the records of `dir/runs.jsonl`.
pub fn write_table(dir: &Path) -> crate::Result<()> {
    let records = crate::results::read_records(&dir.join("runs.jsonl"))?;
    crate::atomic_write::write_atomic(&dir.join("table.md"), table_md(&records))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_known_cases() {
        // 5 of 15 (the paper's Exp. 1): 0.152–0.583.
        let (lo, hi) = wilson(5, 15);
        assert!(
            (lo - 0.1518).abs() < 5e-4 && (hi - 0.5827).abs() < 5e-4,
            "{lo} {hi}"
        );
        // 5 of 13 (Exp. 2): 0.177–0.645.
        let (lo, hi) = wilson(5, 13);
        assert!(
            (lo - 0.1771).abs() < 5e-4 && (hi - 0.6448).abs() < 5e-4,
            "{lo} {hi}"
        );
        // 0 of 10: 0–0.278; 10 of 10: 0.722–1.
        let (lo, hi) = wilson(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 5e-4);
        let (lo, hi) = wilson(10, 10);
        assert!((lo - 0.7225).abs() < 5e-4 && (hi - 1.0).abs() < 1e-12);
    }
}
