//! `train --trace`: the per-step trace of chosen runs and trials, its charts, and what it
//! refuses; `robot.train_perturb` on the GPU backend.

use crate::common::standup;

const STAGE_B: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/examples/experiments/stage-b-final-rise.toml"
);

#[test]
fn a_trace_holds_every_step_of_the_traced_trials_and_plot_charts_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("t");
    let o = standup(&[
        "train",
        "--task",
        "hierarchical",
        "--config",
        STAGE_B,
        "--seeds",
        "0..3",
        "--trials",
        "4",
        "--trace",
        "1",
        "--trace-trials",
        "0,2",
        "--log-trials",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The length of each trial of run seed 1 from the trial log (whose `steps` count the
    // run's control steps so far).
    let runs = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let id = runs
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|r| r["seed"] == 1)
        .unwrap()["run_id"]
        .as_str()
        .unwrap()
        .to_string();
    let log = std::fs::read_to_string(out.join("trials.jsonl")).unwrap();
    let total = |trial: u64| -> usize {
        log.lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["run_id"] == id.as_str() && v["event"]["event"] == "trial_ended")
            .find(|v| v["event"]["trial"] == trial)
            .unwrap()["event"]["steps"]
            .as_u64()
            .unwrap() as usize
    };
    let steps_of = |trial: u64| total(trial) - if trial == 0 { 0 } else { total(trial - 1) };
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |c: &str| header.iter().position(|h| *h == c).unwrap();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    for want in [
        "v",
        "delta",
        "sigma",
        "a1",
        "z2",
        "s2",
        "actor_step",
        "units_actor3",
    ] {
        col(want);
    }
    for trial in [0u64, 2] {
        let steps: Vec<usize> = rows
            .iter()
            .filter(|r| r[col("trial")] == trial.to_string())
            .map(|r| r[col("step")].parse().unwrap())
            .collect();
        // One row per control step, from x_0 to the step that ended the trial.
        assert_eq!(
            steps,
            (0..steps_of(trial)).collect::<Vec<_>>(),
            "trial {trial}"
        );
    }
    assert!(rows
        .iter()
        .all(|r| r[col("seed")] == "1" && r[col("run_id")] == id));
    assert!(rows.iter().all(|r| ["0", "2"].contains(&r[col("trial")])));
    // σ is σ0 · share, and the squash of z is s (atan squash: |s| < 1).
    for r in &rows {
        let f = |c: &str| r[col(c)].parse::<f64>().unwrap();
        assert!(f("sigma") > 0.0 && f("share") > 0.0 && f("share") <= 1.0 + 1e-6);
        assert!(f("s1").abs() < 1.0 && f("s1").signum() == f("z1").signum());
    }
    let o = standup(&["plot", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for chart in ["value", "delta", "sigma", "actor-step", "a1", "a2", "units"] {
        let svg = out.join(format!("plots/trace-1-{chart}.svg"));
        let text = std::fs::read_to_string(&svg).unwrap_or_else(|e| panic!("{chart}: {e}"));
        assert!(text.contains("trial 0") && text.contains("trial 2") || chart == "units");
    }
}

#[test]
fn a_trace_of_a_seed_not_trained_or_on_the_gpu_is_refused_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    for (extra, names) in [
        (&["--trace", "5"][..], "seed 5"),
        (&["--trace", "0", "--backend", "gpu"][..], "--trace"),
    ] {
        let out = tmp.path().join("refused");
        let mut a = vec![
            "train", "--task", "pendulum", "--seeds", "0..2", "--trials", "2",
        ];
        a.extend_from_slice(extra);
        a.extend_from_slice(&["--out", out.to_str().unwrap()]);
        let o = standup(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(names), "{extra:?}: {err}");
        assert!(!out.join("runs.jsonl").exists());
    }
}

#[test]
fn perturbed_training_starts_keep_a_run_off_the_gpu_backend() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("p");
    let o = standup(&[
        "train",
        "--task",
        "plain",
        "--seeds",
        "0..2",
        "--trials",
        "2",
        "--set",
        "robot.train_perturb=3deg",
        "--backend",
        "gpu",
        "--allow-software-adapter",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("robot.train_perturb"), "{err}");
    // On the CPU it trains, and its records name the key.
    let o = standup(&[
        "train",
        "--task",
        "plain",
        "--seeds",
        "0..2",
        "--trials",
        "2",
        "--set",
        "robot.train_perturb=3deg",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let r: serde_json::Value = serde_json::from_str(runs.lines().next().unwrap()).unwrap();
    let v = r["params"]["robot"]["train_perturb"].as_f64().unwrap();
    assert!((v - 3f64.to_radians()).abs() < 1e-6, "{v}");
}
