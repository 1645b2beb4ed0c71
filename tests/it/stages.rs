//! The learning stages of examples/experiments/ at a reduced size: what each stage's
//! configuration file must keep learning.

use crate::common::standup;

const EXPERIMENTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/experiments");

/// Train `task` with stage file `file` on `seeds` (plus `extra` flags); the runs' records.
fn train_stage(task: &str, file: &str, seeds: &str, extra: &[&str]) -> Vec<serde_json::Value> {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join(file);
    let config = format!("{EXPERIMENTS}/{file}.toml");
    let mut args = vec![
        "train", "--task", task, "--config", &config, "--seeds", seeds,
    ];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--quiet", "--out", out.to_str().unwrap()]);
    let o = standup(&args);
    assert!(
        o.status.success(),
        "{file}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    std::fs::read_to_string(out.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn stage_a_balance_is_learned_by_at_least_7_of_8_runs_within_150_trials() {
    let records = train_stage("plain", "stage-a-balance", "0..8", &[]);
    assert_eq!(records.len(), 8);
    let learned = records.iter().filter(|r| r["learned"] == true).count();
    // 32 of 32 on seeds 0..32 and on 1000..1032; 3 of 32 when the evaluation's perturbed
    // starts were not redrawn (a bent knee buckles during the settle).
    assert!(learned >= 7, "{learned} of 8 learned");
    for r in &records {
        if r["learned"] == true {
            assert!(r["trials_to_learned"].as_u64().unwrap() <= 150);
            assert_eq!(r["stands_from_x0"], true);
        }
    }
}

/// Runs learned (greedy, from x(0) and the perturbed starts) by stage file `file` on seeds
/// 1000..1016 within 600 trials, with the greedy policy standing from x(0) in each.
fn stage_c_learned_within_600(file: &str) -> usize {
    let records = train_stage("hierarchical", file, "1000..1016", &["--trials", "600"]);
    assert_eq!(records.len(), 16);
    let learned: Vec<&serde_json::Value> =
        records.iter().filter(|r| r["learned"] == true).collect();
    for r in &learned {
        assert_eq!(r["stands_from_x0"], true);
        assert!(r["trials_to_learned"].as_u64().unwrap() <= 600);
    }
    learned.len()
}

/// Self-imitation turns stage C's lucky trials into learnt stand-ups: on 16 seeds it was not
/// chosen on, at least 3 runs learn within 600 trials (4 when measured, against 1 without;
/// on 64 such seeds within 3,000 trials, 24 against 5).
#[test]
fn stage_c_with_self_imitation_learns_in_more_runs_than_without() {
    let with = stage_c_learned_within_600("stage-c-imitation");
    let without = stage_c_learned_within_600("stage-c-hierarchical");
    assert!(with >= 3, "{with} of 16 learned with self-imitation");
    assert!(
        with > without,
        "{with} with self-imitation, {without} without"
    );
}

#[test]
fn every_stage_file_trains_its_task() {
    for (task, file) in [
        ("plain", "stage-a-balance"),
        ("hierarchical", "stage-b-final-rise"),
        ("hierarchical", "stage-c-hierarchical"),
        ("hierarchical", "stage-c-imitation"),
        ("plain", "stage-d-plain"),
    ] {
        let records = train_stage(task, file, "1", &["--trials", "1"]);
        assert_eq!(records.len(), 1, "{file}");
    }
}
