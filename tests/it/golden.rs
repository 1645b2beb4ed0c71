//! The records of a fixed set of runs (tests/fixtures/records/commands.txt) are the ones kept
//! in tests/fixtures/records/: every task, byte for byte apart from wall time and version.
//! A change meant to alter results rewrites them with scripts/golden-records.sh.

use crate::common::standup;
use std::path::Path;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/records");

/// A record file's lines without wall time and version, sorted (as the script writes them).
fn normalised(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines: Vec<String> = text
        .lines()
        .map(|l| {
            let mut l = l.to_string();
            for key in ["\"wall_seconds\":", "\"version\":"] {
                if let Some(i) = l.find(key) {
                    let end = l[i..].find(',').map_or(l.len(), |j| i + j + 1);
                    l.replace_range(i..end, "");
                }
            }
            l
        })
        .collect();
    lines.sort();
    lines
}

/// The fixture's commands: (name, arguments of `standup train`).
fn commands() -> Vec<(String, Vec<String>)> {
    let text = std::fs::read_to_string(format!("{FIXTURES}/commands.txt")).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let mut w = l.split_whitespace().map(String::from);
            (w.next().unwrap(), w.collect())
        })
        .collect()
}

/// Train `args` (plus `extra`) into `dir` and compare its records with fixture `name`.
fn check(name: &str, args: &[String], extra: &[&str], dir: &Path) {
    let mut a: Vec<&str> = vec!["train"];
    a.extend(args.iter().map(String::as_str));
    a.extend_from_slice(extra);
    a.extend_from_slice(&["--threads", "1", "--quiet", "--out", dir.to_str().unwrap()]);
    let o = standup(&a);
    assert!(
        o.status.success(),
        "{name}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in ["runs.jsonl", "trials.jsonl"] {
        let got = normalised(&dir.join(f));
        let want = normalised(&Path::new(FIXTURES).join(name).join(f));
        assert_eq!(got.len(), want.len(), "{name}/{f}: line count ({extra:?})");
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g, w, "{name}/{f} ({extra:?})");
        }
    }
}

#[test]
fn every_task_writes_the_records_it_wrote_before() {
    let tmp = tempfile::tempdir().unwrap();
    let cmds = commands();
    assert!(cmds.len() >= 6, "{} commands", cmds.len());
    for (name, args) in &cmds {
        check(name, args, &[], &tmp.path().join(name));
    }
}

#[test]
fn keys_at_their_off_value_and_a_trace_leave_the_records_as_they_were() {
    let tmp = tempfile::tempdir().unwrap();
    let cmds = commands();
    let (name, args) = cmds.iter().find(|(n, _)| n == "hierarchical").unwrap();
    let off = ["--set", "robot.train_perturb=0"];
    check(name, args, &off, &tmp.path().join("off"));
    let traced = ["--trace", "0..2", "--trace-trials", "0,3,9"];
    check(name, args, &traced, &tmp.path().join("traced"));
    // The trace holds the steps of the trials it was asked for, and only those.
    let trace = std::fs::read_to_string(tmp.path().join("traced/trace.csv")).unwrap();
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    let col = |c: &str| header.iter().position(|h| *h == c).unwrap();
    let (seed, trial) = (col("seed"), col("trial"));
    let mut seen = std::collections::BTreeSet::new();
    for line in trace.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        seen.insert((f[seed].to_string(), f[trial].to_string()));
    }
    let want: std::collections::BTreeSet<_> = ["0", "1"]
        .iter()
        .flat_map(|s| ["0", "3", "9"].map(|t| (s.to_string(), t.to_string())))
        .collect();
    assert_eq!(seen, want);
}
