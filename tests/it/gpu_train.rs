//! `standup train --backend gpu` end to end (lavapipe in CI): records name the GPU and its
//! adapter, and agree with the CPU backend's records of the same runs.

use standup::results::{read_records, RunRecord};
use std::process::Command;

fn train(dir: &std::path::Path, backend: &str, extra: &[&str]) -> std::process::Output {
    train_task(dir, "plain", backend, extra)
}

fn train_task(
    dir: &std::path::Path,
    task: &str,
    backend: &str,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "train",
        "--task",
        task,
        "--out",
        dir.to_str().unwrap(),
        "--learners",
        "6",
        "--trials",
        "4",
        "--quiet",
        "--backend",
        backend,
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(&args)
        .output()
        .expect("run standup")
}

/// Train the same runs on the GPU and the CPU with `extra` flags; the records, GPU's first,
/// paired by seed, after checking what every pair must share.
fn trains_alike(extra: &[&str]) -> Vec<(RunRecord, RunRecord)> {
    let tmp = tempfile::tempdir().unwrap();
    let (g, c) = (tmp.path().join("gpu"), tmp.path().join("cpu"));
    for (dir, backend) in [(&g, "gpu"), (&c, "cpu")] {
        let o = train(dir, backend, extra);
        assert!(
            o.status.success(),
            "{backend}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let mut gr = read_records(&g.join("runs.jsonl")).unwrap();
    let mut cr = read_records(&c.join("runs.jsonl")).unwrap();
    gr.sort_by_key(|r| r.seed);
    cr.sort_by_key(|r| r.seed);
    assert_eq!(gr.len(), 6);
    assert_eq!(cr.len(), 6);
    for (a, b) in gr.iter().zip(&cr) {
        assert_eq!(a.backend, "gpu");
        assert_eq!(b.backend, "cpu");
        assert!(!a.adapter.is_empty());
        assert_eq!(
            a.run_id, b.run_id,
            "the backend is not part of the run's identity"
        );
        assert_eq!(a.trials, b.trials, "seed {}", a.seed);
        assert_eq!(a.outcome, b.outcome, "seed {}", a.seed);
        // Trial lengths depend on f32 rounding through contact; over 4 trials they agree to
        // well within a control step per trial.
        assert!(
            (a.sim_seconds - b.sim_seconds).abs() <= 0.05 * b.sim_seconds + 0.05,
            "seed {}: {} vs {} simulated seconds",
            a.seed,
            a.sim_seconds,
            b.sim_seconds
        );
    }
    gr.into_iter().zip(cr).collect()
}

#[test]
fn gpu_backend_trains_and_agrees_with_the_cpu() {
    trains_alike(&[]);
}

#[test]
fn gpu_backend_trains_with_centre_and_shape_learning_and_agrees_with_the_cpu() {
    let set = ["--set", "learner.eta_c=1", "--set", "learner.eta_m=1"];
    for (a, b) in trains_alike(&set) {
        for r in [&a, &b] {
            assert_eq!(r.params["learner"]["eta_c"], 1.0);
            assert_eq!(r.params["learner"]["eta_m"], 1.0);
        }
    }
}

#[test]
fn gpu_backend_refuses_what_it_cannot_run_with_a_clear_message() {
    // Fixed grids (the `grid` task's basis) are CPU-only.
    let tmp = tempfile::tempdir().unwrap();
    let o = train_task(&tmp.path().join("x"), "grid", "gpu", &[]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("learner.basis = \"grid\""), "{err}");
}

#[test]
fn gpu_backend_imitates_successful_trials_as_the_cpu_does() {
    // A pendulum whose every trial succeeds (any angle counts as upright): after every trial
    // the actor is moved towards the commands it executed, on both backends. Trials of 2 s:
    // over 20-s trials, imitation at rate 1 amplifies the backends' last-bit differences
    // until the runs part (unit counts 9 against 17).
    let sets = |imitate: &str| {
        vec![
            "--set".to_string(),
            "learner.basis=adaptive".into(),
            "--set".into(),
            "pendulum.upright=4".into(),
            "--set".into(),
            "pendulum.hold_seconds=0.1".into(),
            "--set".into(),
            "pendulum.trial_seconds=2".into(),
            "--set".into(),
            "schedule.stop_when_learned=false".into(),
            "--set".into(),
            format!("learner.imitate={imitate}"),
            "--set".into(),
            "learner.imitate_epochs=2".into(),
        ]
    };
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, backend: &str, imitate: &str| {
        let s = sets(imitate);
        let extra: Vec<&str> = s.iter().map(String::as_str).collect();
        let dir = tmp.path().join(name);
        let o = train_task(&dir, "pendulum", backend, &extra);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut r = read_records(&dir.join("runs.jsonl")).unwrap();
        r.sort_by_key(|r| r.seed);
        r
    };
    let (g, c, off) = (
        run("g", "gpu", "1"),
        run("c", "cpu", "1"),
        run("o", "cpu", "0"),
    );
    assert_eq!(g.len(), 6);
    let mut changed = 0;
    for ((a, b), z) in g.iter().zip(&c).zip(&off) {
        assert_eq!(a.backend, "gpu");
        assert_eq!((a.trials, b.trials), (4, 4));
        assert_eq!(a.trials_to_success, Some(1));
        // The same networks grow on both: unit counts within a unit or two per network.
        for (n, &k) in &b.units {
            assert!(
                a.units[n].abs_diff(k) <= 2,
                "seed {}: {n} {} vs {k}",
                a.seed,
                a.units[n]
            );
        }
        assert!(
            (a.sim_seconds - b.sim_seconds).abs() <= 0.05 * b.sim_seconds + 0.05,
            "seed {}: {} vs {}",
            a.seed,
            a.sim_seconds,
            b.sim_seconds
        );
        changed += (b.units != z.units || b.sim_seconds != z.sim_seconds) as u32;
    }
    assert!(
        changed >= 2,
        "imitation changes what the runs do ({changed} of 6)"
    );
}
