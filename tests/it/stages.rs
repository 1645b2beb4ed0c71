//! The learning stages of examples/experiments/ at a reduced size: what each stage's
//! configuration file must keep learning.

use crate::common::standup;

const EXPERIMENTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/experiments");

#[test]
fn stage_a_balance_is_learned_by_at_least_7_of_8_runs_within_150_trials() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("a");
    let o = standup(&[
        "train",
        "--task",
        "plain",
        "--config",
        &format!("{EXPERIMENTS}/stage-a-balance.toml"),
        "--seeds",
        "0..8",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = runs
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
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

#[test]
fn every_stage_file_trains_its_task() {
    for (task, file) in [
        ("plain", "stage-a-balance"),
        ("hierarchical", "stage-b-final-rise"),
        ("hierarchical", "stage-c-hierarchical"),
        ("plain", "stage-d-plain"),
    ] {
        let path = format!("{EXPERIMENTS}/{file}.toml");
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join(file);
        let o = standup(&[
            "train",
            "--task",
            task,
            "--config",
            &path,
            "--seeds",
            "1",
            "--trials",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
}
