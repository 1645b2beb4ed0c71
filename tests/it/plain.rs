//! Experiment 1 (task `plain`) through the trainer and the command line: determinism, run
//! records, tables, resume, bad configuration.

use standup::config::{Experiment, TaskKind};
use standup::results::{read_records, RunRecord};
use standup::task::plain::Plain;
use standup::train::{train, RunOptions};
use std::process::Command;

fn strip(r: &RunRecord) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap();
    v["wall_seconds"] = serde_json::Value::Null;
    v["adapter"] = serde_json::Value::Null;
    v
}

fn experiment(trials: u32) -> Experiment {
    let mut e = Experiment::for_task(TaskKind::Plain);
    e.schedule.trials = trials;
    e.schedule.stop_at_success = false;
    e
}

fn task(e: &Experiment) -> Plain {
    Plain::new(e.plain.clone(), e.robot.clone(), e.learner.dt as f64).unwrap()
}

#[test]
fn same_seed_same_record_alone_or_among_64_on_1_or_2_threads() {
    let e = experiment(6);
    let run = |seeds: &[u32], threads| {
        let opts = RunOptions {
            threads,
            ..RunOptions::default()
        };
        train(task(&e), &e, seeds, &opts).unwrap()
    };
    let alone = run(&[11], 1);
    let seeds: Vec<u32> = (0..64).collect();
    let crowd2 = run(&seeds, 2);
    let crowd1 = run(&seeds, 1);
    let in_crowd = crowd2.iter().find(|r| r.seed == 11).unwrap();
    assert_eq!(strip(&alone[0]), strip(in_crowd));
    let by_seed = |v: &[RunRecord]| {
        let mut v: Vec<serde_json::Value> = v.iter().map(strip).collect();
        v.sort_by_key(|r| r["seed"].as_u64());
        v
    };
    assert_eq!(by_seed(&crowd1), by_seed(&crowd2));
    // The runs did something, and seeds differ.
    assert!(alone[0].sim_seconds > 0.5 && alone[0].units["critic"] > 1);
    assert!(crowd2.iter().any(|r| r.units != crowd2[0].units));
}

fn standup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .output()
        .expect("run standup")
}

/// `standup train --task plain --out OUT ARGS...`.
fn train_plain(out: &std::path::Path, args: &[&str]) -> std::process::Output {
    let mut a = vec!["train", "--task", "plain", "--out", out.to_str().unwrap()];
    a.extend_from_slice(args);
    standup(&a)
}

#[test]
fn train_writes_records_and_the_table_reads_them_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp1");
    let o = train_plain(&out, &["--learners", "3", "--trials", "4", "--quiet"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recs = read_records(&out.join("runs.jsonl")).unwrap();
    assert_eq!(recs.len(), 3);
    let line = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    for field in [
        "run_id",
        "task",
        "seed",
        "config_hash",
        "params",
        "success",
        "trials_to_success",
        "trials",
        "units",
        "outcome",
        "sim_seconds",
        "wall_seconds",
        "backend",
        "adapter",
        "version",
    ] {
        assert!(v.get(field).is_some(), "runs.jsonl lacks {field}");
    }
    assert_eq!(v["task"], "plain");
    assert_eq!(v["trials"], 4);
    // The full robot and reward parameters are recorded, in SI units.
    assert_eq!(v["params"]["robot"]["thigh_length"], 0.5);
    assert!(v["params"]["plain"]["hip_mid"].as_f64().unwrap() > 1.5);
    assert!(std::fs::read_to_string(out.join("table.md"))
        .unwrap()
        .contains("| plain |"));

    let csv = standup(&["table", out.to_str().unwrap(), "--format", "csv"]);
    let csv = String::from_utf8(csv.stdout).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| row[header.iter().position(|h| *h == n).unwrap()];
    assert_eq!(col("runs"), "3");
    let k = recs.iter().filter(|r| r.success).count();
    assert_eq!(col("successes"), k.to_string());

    let json = standup(&[
        "table",
        out.to_str().unwrap(),
        "--format",
        "json",
        "--group-by",
        "seed",
    ]);
    let groups: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(groups.as_array().unwrap().len(), 3, "one group per seed");
    assert_eq!(groups[0]["runs"], 1);
}

/// The progress fields: per trial (`trials.jsonl`) the peak head height and the longest hold at
/// standing height, per run (`runs.jsonl`) the best of its trials. Started upright, the
/// learners of seeds 0 and 1 learn the balance within 60 trials, so holds of every length
/// occur: a success holds for the final second, a fall holds less than the trial lasted.
#[test]
fn runs_and_trials_record_the_peak_head_and_the_longest_hold() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("upright");
    let o = train_plain(
        &out,
        &[
            "--seeds",
            "0..2",
            "--trials",
            "60",
            "--set",
            "robot.initial_hip=0",
            "--set",
            "robot.initial_knee=0",
            "--set",
            "robot.initial_pitch=0",
            // All 60 trials, also after the greedy policy has learned (within 30 trials).
            "--set",
            "schedule.stop_when_learned=false",
            "--log-trials",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recs = read_records(&out.join("runs.jsonl")).unwrap();
    let log = std::fs::read_to_string(out.join("trials.jsonl")).unwrap();
    let trials: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|v: &serde_json::Value| v["event"]["event"] == "trial_ended")
        .collect();
    let stand = 0.9 * 1.5;
    let mut successes = 0;
    for r in &recs {
        let mine: Vec<&serde_json::Value> =
            trials.iter().filter(|t| t["run_id"] == r.run_id).collect();
        assert_eq!(mine.len() as u32, r.trials, "{}", r.run_id);
        let f = |t: &serde_json::Value, k: &str| t[k].as_f64().unwrap() as f32;
        let mut last_steps = 0;
        for t in &mine {
            let steps = t["event"]["steps"].as_u64().unwrap();
            let seconds = (steps - last_steps) as f32 * 0.01;
            last_steps = steps;
            let (head, hold) = (f(t, "peak_head"), f(t, "hold_seconds"));
            assert!(
                hold <= seconds + 1e-4,
                "hold {hold} s in a trial of {seconds} s"
            );
            assert!(head > 0.4 && head < 2.5, "peak head {head} m");
            if hold > 0.0 {
                assert!(
                    head >= stand,
                    "held {hold} s below standing height: {head} m"
                );
            }
            if t["event"]["success"].as_bool().unwrap() {
                successes += 1;
                assert!(hold >= 1.0 - 1e-4, "a success held only {hold} s");
            }
        }
        // The log rounds to 1e-6.
        let best = |k| mine.iter().map(|t| f(t, k)).fold(0.0, f32::max);
        let near = |a: Option<f32>, b: f32| a.is_some_and(|a| (a - b).abs() < 2e-6);
        assert!(near(r.best_head, best("peak_head")), "{}", r.run_id);
        assert!(near(r.longest_hold, best("hold_seconds")), "{}", r.run_id);
    }
    assert!(successes >= 1, "no trial stood: the test needs both kinds");
    // The table counts the runs that held for the success's 1 s.
    let json = standup(&["table", out.to_str().unwrap(), "--format", "json"]);
    let groups: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let held = recs
        .iter()
        .filter(|r| r.longest_hold.unwrap() >= 1.0 - 1e-4)
        .count();
    assert_eq!(groups[0]["held"], held);
    assert!(held >= 1);
    assert!(
        trials
            .iter()
            .any(|t| t["hold_seconds"].as_f64().unwrap() < 1.0),
        "every trial held: the test needs both kinds"
    );
}

#[test]
fn resume_completes_exactly_the_missing_runs_of_an_interrupted_train() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let args = |extra: &[&str]| {
        let mut a = vec!["--learners", "4", "--trials", "2", "--quiet"];
        a.extend_from_slice(extra);
        train_plain(&out, &a)
    };
    assert!(args(&[]).status.success());
    let full = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    assert_eq!(lines.len(), 4);
    // An interrupted run: two whole lines and half of a third.
    let torn = format!(
        "{}\n{}\n{}",
        lines[0],
        lines[1],
        &lines[2][..lines[2].len() / 2]
    );
    std::fs::write(out.join("runs.jsonl"), &torn).unwrap();
    // Without --resume it refuses and leaves the file alone.
    let o = args(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        std::fs::read_to_string(out.join("runs.jsonl")).unwrap(),
        torn
    );
    assert!(args(&["--resume"]).status.success());
    let recs = read_records(&out.join("runs.jsonl")).unwrap();
    let mut ids: Vec<&str> = recs.iter().map(|r| r.run_id.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), 4, "each run exactly once");
    assert_eq!(recs.len(), 4);
    // The two surviving lines are untouched, and the rerun runs equal the originals.
    let again = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    assert!(again.starts_with(&format!("{}\n{}\n", lines[0], lines[1])));
    let orig: Vec<serde_json::Value> = lines
        .iter()
        .map(|l| strip(&serde_json::from_str(l).unwrap()))
        .collect();
    for r in &recs {
        assert!(
            orig.contains(&strip(r)),
            "run {} differs after resume",
            r.run_id
        );
    }
}

#[test]
fn bad_configuration_names_the_key_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let cases: [(&[&str], &str); 5] = [
        (&["--set", "robot.trunk_lenght=0.6"], "robot.trunk_lenght"),
        (&["--set", "robot.trunk_length=-1"], "robot.trunk_length"),
        (
            &["--set", "plain.stand_fraction=true"],
            "plain.stand_fraction",
        ),
        (&["--set", "robot.integrator=euler"], "integrator"),
        (&["--set", "hierarchical.sigma_s=0"], "hierarchical.sigma_s"),
    ];
    for (extra, needle) in cases {
        let o = train_plain(&out, extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(needle), "{extra:?}: '{needle}' not in {err}");
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
}

#[test]
fn the_grid_baseline_runs_with_its_13230_units() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid");
    let o = standup(&[
        "train",
        "--task",
        "grid",
        "--out",
        out.to_str().unwrap(),
        "--learners",
        "2",
        "--trials",
        "2",
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recs = read_records(&out.join("runs.jsonl")).unwrap();
    assert_eq!(recs.len(), 2);
    for r in &recs {
        assert_eq!(r.task, "grid");
        assert!(r.run_id.starts_with("grid-"));
        assert_eq!(r.units["critic"], 13_230);
        assert_eq!(r.units["actor"], 13_230);
        assert_eq!(r.params["learner"]["basis"], "grid");
    }
}
