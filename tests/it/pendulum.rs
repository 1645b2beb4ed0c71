//! Doya's pendulum swing-up (docs/model.md §10): plant, learning, determinism, `standup train`.

use standup::config::{Experiment, TaskKind};
use standup::learner::{status, Basis};
use standup::population::cpu::CpuBackend;
use standup::population::{Backend, LearnerSpec, Population};
use standup::results::RunRecord;
use standup::task::pendulum::{wrap, Pendulum};
use standup::task::{StepEnd, Task};
use standup::train::{train, RunOptions};
use std::process::Command;

#[test]
fn rk4_pendulum_conserves_energy_without_friction_and_torque() {
    let p = Pendulum {
        friction: 0.0,
        over_rotation: 1e9,
        trial_seconds: 1e9,
        ..Pendulum::default()
    };
    let energy = |s: &[f32]| 0.5 * s[1] * s[1] + p.gravity * s[0].cos();
    let mut s = [0.0f32; 6];
    p.reset(0, 0, &mut s);
    s[0] = 3.0; // near hanging, large swing
    let e0 = energy(&s);
    let mut min_cos = 1.0f32;
    for _ in 0..2000 {
        let t = p.advance(&mut s, &[0.0], 0, 0.01);
        assert_eq!(t.end, StepEnd::Running);
        min_cos = min_cos.min(s[0].cos());
    }
    assert!((energy(&s) - e0).abs() < 1e-3, "drift {}", energy(&s) - e0);
    // It swings through the bottom (cos θ = −1) and back.
    assert!(min_cos < -0.99);
    // Upright is an equilibrium; gravity pulls away from it: θ̈ = g sin θ.
    assert!((p.accel(0.1, 0.0, 0.0) - 9.8 * 0.1f32.sin()).abs() < 1e-5);
    assert!((wrap(3.5) - (3.5 - 2.0 * std::f32::consts::PI)).abs() < 1e-6);
}

#[test]
fn pendulum_rules_over_rotation_timeout_success() {
    let p = Pendulum::default();
    let mut s = [0.0f32; 6];
    // Full torque one way: u_max < mgl, so it cannot spin from rest; give it speed instead.
    p.reset(0, 0, &mut s);
    s[1] = 12.0;
    let mut end = StepEnd::Running;
    for _ in 0..1000 {
        end = p.advance(&mut s, &[5.0], 0, 0.01).end;
        if end != StepEnd::Running {
            break;
        }
    }
    assert_eq!(end, StepEnd::Failed, "over-rotation past 5π is a failure");
    // Held upright with a balancing torque: success after 10 s, timeout at 20 s.
    p.reset(0, 0, &mut s);
    s[0] = 0.0;
    let mut success_at = None;
    for k in 1..=2000 {
        let u = -20.0 * s[0] - 5.0 * s[1];
        let t = p.advance(&mut s, &[u], 0, 0.01);
        if t.success && success_at.is_none() {
            success_at = Some(k);
        }
        if k < 2000 {
            assert_eq!(t.end, StepEnd::Running);
        } else {
            assert_eq!(t.end, StepEnd::Timeout);
        }
        assert!((t.reward - 1.0).abs() < 1e-3);
    }
    assert_eq!(success_at, Some(1000));
}

fn strip(r: &RunRecord) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap();
    v["wall_seconds"] = serde_json::Value::Null;
    v["adapter"] = serde_json::Value::Null;
    v
}

#[test]
fn same_seed_same_result_alone_or_in_a_population_on_1_or_2_threads() {
    let mut e = Experiment::for_task(TaskKind::Pendulum);
    e.schedule.trials = 4;
    e.schedule.stop_at_success = false;
    let run = |seeds: &[u32], threads| {
        train(
            Pendulum::default(),
            &e,
            seeds,
            &RunOptions {
                threads,
                ..RunOptions::default()
            },
        )
        .unwrap()
    };
    let alone = run(&[5], 1);
    let crowd = run(&[0, 1, 2, 3, 4, 5, 6, 7, 8], 2);
    let crowd1 = run(&[0, 1, 2, 3, 4, 5, 6, 7, 8], 1);
    let five = crowd.iter().find(|r| r.seed == 5).unwrap();
    assert_eq!(strip(&alone[0]), strip(five));
    assert_eq!(alone[0].units["critic"], 225);
    for (a, b) in crowd.iter().zip(&crowd1) {
        assert_eq!(strip(a), strip(b));
    }

    // Bit-identical network buffers, alone vs in a population, 1 vs 2 threads.
    let nets = |seeds: &[u32], threads: usize, want: u32| {
        let specs: Vec<_> = seeds
            .iter()
            .map(|&seed| LearnerSpec {
                seed,
                hyper: e.learner.clone(),
                schedule: e.schedule,
            })
            .collect();
        let mut pop = Population::new(Pendulum::default(), &specs).unwrap();
        let mut cpu = CpuBackend::new(threads).unwrap();
        // Uneven call lengths: the results must not depend on them.
        for steps in [333, 1000, 2001, 1, 4000, 8000] {
            cpu.run(&mut pop, steps);
        }
        let i = seeds.iter().position(|&s| s == want).unwrap();
        (pop.nets_of(i).to_vec(), pop.counters[i])
    };
    let (n1, c1) = nets(&[7], 1, 7);
    let (n2, c2) = nets(&[3, 9, 7, 1], 2, 7);
    assert_eq!(c1, c2);
    assert!(n1.iter().zip(&n2).all(|(a, b)| a.to_bits() == b.to_bits()));
    // Different seeds differ.
    let (n3, _) = nets(&[3, 9, 7, 1], 2, 3);
    assert_ne!(n1, n3);
}

/// The learner's proof: learners swing up from hanging and hold (|θ| < π/4 for 10 s) within
/// 300 trials, in a training trial (the paper's reading) and greedily: a run has learned when
/// its policy, noise and learning off, swings up from the hanging start and from 80 % of 10
/// starts shifted by up to 3°; it stops there. The targets are at least 12 of 16 for each;
/// with the defaults (15 × 15 grid, see `Experiment::for_task`) all 16 learn (trials to
/// learned 20–180, median 60) and 15 have a successful trial first (the 16th stopped when it
/// learned, before any noisy trial succeeded), so the bounds (12 of 16, medians ≤ 150 and
/// ≤ 200) leave room for floating-point differences between platforms without hiding a
/// regression.
#[test]
fn pendulum_learns_to_swing_up_and_hold() {
    let e = Experiment::for_task(TaskKind::Pendulum);
    assert_eq!(e.schedule.trials, 300);
    assert!(!e.schedule.stop_at_success);
    assert!(e.schedule.stop_when_learned);
    let seeds: Vec<u32> = (0..16).collect();
    let recs = train(
        Pendulum::default(),
        &e,
        &seeds,
        &RunOptions {
            threads: 2,
            ..RunOptions::default()
        },
    )
    .unwrap();
    assert_eq!(recs.len(), 16);
    let ok: Vec<u32> = recs.iter().filter_map(|r| r.trials_to_success).collect();
    let summary: Vec<_> = recs
        .iter()
        .map(|r| (r.seed, r.trials_to_success, r.units.clone()))
        .collect();
    assert!(ok.len() >= 12, "{} of 16 succeeded: {summary:?}", ok.len());
    assert!(recs.iter().all(|r| r.units == recs[0].units));
    let mut sorted = ok.clone();
    sorted.sort_unstable();
    let median = sorted[sorted.len() / 2];
    assert!(
        median <= 150,
        "median trials to success {median}: {summary:?}"
    );
    assert!(recs.iter().all(|r| r.outcome != "diverged"));
    assert!(ok.iter().all(|&t| (1..=300).contains(&t)));
    let mut learned: Vec<u32> = recs.iter().filter_map(|r| r.trials_to_learned).collect();
    assert!(
        learned.len() >= 12,
        "{} of 16 learned: {recs:?}",
        learned.len()
    );
    learned.sort_unstable();
    assert!(
        learned[learned.len() / 2] <= 200,
        "trials to learned {learned:?}"
    );
    for r in recs.iter().filter(|r| r.learned == Some(true)) {
        assert_eq!(r.outcome, "learned");
        assert_eq!(
            Some(r.trials),
            r.trials_to_learned,
            "a run stops where it learned"
        );
        assert!(r.stand_fraction.unwrap() >= 0.8 && r.stands_from_x0 == Some(true));
    }
}

fn standup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn train_cli_writes_records_refuses_overwrite_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("p");
    let out_s = out.to_str().unwrap();
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--out",
        out_s,
        "--seeds",
        "0..2",
        "--trials",
        "2",
        "--threads",
        "2",
        "--quiet",
        "--set",
        "eta_a=4",
        "--log-trials",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let recs: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(recs.len(), 2);
    for r in &recs {
        for f in [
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
            assert!(r.get(f).is_some(), "missing {f}");
        }
        assert_eq!(r["task"], "pendulum");
        assert_eq!(r["backend"], "cpu");
        assert_eq!(r["adapter"], "cpu: 2 threads");
        assert_eq!(r["params"]["learner"]["eta_a"], 4.0);
        assert_eq!(r["trials"], 2);
        assert!(r["units"]["critic"].as_u64().unwrap() >= 1);
        assert!(r["run_id"]
            .as_str()
            .unwrap()
            .ends_with(&format!("-{}", r["seed"])));
    }
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(
        table.contains("| pendulum |") && table.contains("| 2 |"),
        "{table}"
    );
    assert!(std::fs::read_to_string(out.join("trials.jsonl"))
        .unwrap()
        .contains("trial_ended"));

    // Never overwrite.
    let o = standup(&[
        "train", "--task", "pendulum", "--out", out_s, "--seeds", "0..3",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--resume"));
    assert_eq!(
        std::fs::read_to_string(out.join("runs.jsonl")).unwrap(),
        text
    );

    // Resume: only seed 2 is new (same config, so the same run ids for 0 and 1).
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--out",
        out_s,
        "--seeds",
        "0..3",
        "--trials",
        "2",
        "--quiet",
        "--set",
        "learner.eta_a=4",
        "--resume",
        "--log-trials",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text2 = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    assert!(text2.starts_with(&text));
    let lines: Vec<&str> = text2.lines().collect();
    assert_eq!(lines.len(), 3);
    assert!(lines[2].contains("\"seed\":2"));
}

#[test]
fn train_cli_rejects_bad_input_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let out_s = out.to_str().unwrap();
    let cases: &[(&[&str], &str)] = &[
        (&["--task", "cartpole"], "--task"),
        (&["--task", "pendulum", "--seeds", "5..2"], "--seeds"),
        (&["--task", "pendulum", "--set", "learner.etaa=1"], "etaa"),
        (&["--task", "pendulum", "--set", "eta_v=fast"], "eta_v"),
        (&["--task", "pendulum", "--set", "kappa=-1"], "kappa"),
        (
            &["--task", "pendulum", "--backend", "gpu", "--trace", "0"],
            "recorded by the CPU backend only",
        ),
        (
            &["--task", "pendulum", "--backend", "tpu"],
            "'tpu' for '--backend",
        ),
        (&["--task", "pendulum", "--trials", "0"], "--trials"),
        (
            &["--task", "pendulum", "--config", "/nonexistent.toml"],
            "--config",
        ),
        (&["--task", "pendulum", "--frobnicate"], "frobnicate"),
    ];
    for (args, needle) in cases {
        let mut a = vec!["train", "--out", out_s];
        a.extend_from_slice(args);
        let o = standup(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert!(
        !out.join("runs.jsonl").exists(),
        "nothing written on bad input"
    );

    // A config file is read and checked like --set.
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[learner]\neta_v = 2\n[schedule]\ntrials = 1\n").unwrap();
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--out",
        out_s,
        "--learners",
        "1",
        "--quiet",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
    let r: serde_json::Value = serde_json::from_str(line.trim()).unwrap();
    assert_eq!(r["params"]["learner"]["eta_v"], 2.0);
    assert_eq!(r["trials"], 1);
}

#[test]
fn capacity_is_reported_not_silently_capped() {
    let mut e = Experiment::for_task(TaskKind::Pendulum);
    e.learner.basis = Basis::Adaptive;
    e.learner.k_max_critic = 4;
    e.schedule.trials = 2;
    e.schedule.stop_at_success = false;
    let specs = [LearnerSpec {
        seed: 1,
        hyper: e.learner.clone(),
        schedule: e.schedule,
    }];
    let mut pop = Population::new(Pendulum::default(), &specs).unwrap();
    let mut cpu = CpuBackend::new(1).unwrap();
    while !pop.all_finished() {
        cpu.run(&mut pop, 2000);
    }
    let c = pop.counters[0];
    assert_eq!(c.status, status::BUDGET);
    assert_eq!(c.units[0], 4);
    assert!(c.refused[0] > 0);
    let (.., refusals, _, _) = standup::results::from_counters(&c, 1);
    assert_eq!(refusals["critic"], c.refused[0]);
}
