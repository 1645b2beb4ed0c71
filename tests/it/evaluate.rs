//! Greedy evaluation (`learned`): noise-free and learning-free, the same episode as a learner
//! trial with exploration and learning off, invisible to learning, the same on both backends,
//! and `standup evaluate` on saved policies.

use standup::config::{Experiment, TaskKind};
use standup::evaluate::{assess, episode, starts};
use standup::learner::{self, Schedule};
use standup::population::cpu::CpuBackend;
use standup::population::{Backend, LearnerSpec, Population};
use standup::results::{read_records, RunRecord};
use standup::task::plain::Plain;
use standup::task::Task;
use standup::train::{train, RunOptions};
use std::path::Path;
use std::process::Command;

fn plain(e: &Experiment) -> Plain {
    Plain::new(e.plain.clone(), e.robot.clone(), e.learner.dt as f64).unwrap()
}

fn standup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .output()
        .expect("run standup")
}

/// A plain learner after `trials` trials, paused at a trial's end (its networks grown).
fn trained_plain(seed: u32, trials: u32) -> Population<Plain> {
    let e = Experiment::for_task(TaskKind::Plain);
    let spec = LearnerSpec {
        seed,
        hyper: e.learner.clone(),
        schedule: Schedule {
            trials: 1000,
            eval_every: 1,
            ..Schedule::default()
        },
    };
    let mut pop = Population::new(plain(&e), &[spec]).unwrap();
    let mut cpu = CpuBackend::new(1).unwrap();
    while pop.counters[0].trial < trials {
        // With an evaluation due after every trial, a call ends at the trial's end.
        cpu.run(&mut pop, 100_000);
    }
    assert_eq!(pop.counters[0].trial, trials);
    assert_eq!(pop.counters[0].trial_started, 0, "paused at a trial's end");
    pop
}

#[test]
fn two_assessments_of_the_same_networks_agree_and_change_nothing() {
    let pop = trained_plain(3, 40);
    let before: Vec<u32> = pop.nets.iter().map(|v| v.to_bits()).collect();
    let (lay, ctr) = (pop.layout, pop.counters[0]);
    assert!(ctr.units[1] > 10, "the actor has grown: {:?}", ctr.units);
    let p = &pop.params[0];
    let actor = |pair: usize| learner::network(&lay, pop.nets_of(0), &ctr, pair, true);
    let st = starts(&pop.task, ctr.seed, 10, 3f32.to_radians());
    assert_eq!(st.len(), 11);
    // The perturbed starts differ from x(0) and from each other, by a few degrees at most.
    assert!(st[1] != st[0] && st[2] != st[1]);
    let mut basis = vec![0.0; lay.actor.capacity];
    let a = assess(&pop.task, p, &actor, &st, &|_| {}, &mut basis, true);
    let b = assess(&pop.task, p, &actor, &st, &|_| {}, &mut basis, true);
    assert_eq!(a, b);
    assert_eq!((a.starts, a.tried), (11, 11));
    let after: Vec<u32> = pop.nets.iter().map(|v| v.to_bits()).collect();
    assert_eq!(
        before, after,
        "an evaluation leaves the networks as they were"
    );
    // Cut short: a policy that fails from x(0) is not tried further, with the same x(0).
    let c = assess(&pop.task, p, &actor, &st, &|_| {}, &mut basis, false);
    assert_eq!(c.from_x0, a.from_x0);
    if !a.from_x0.success {
        assert_eq!((c.tried, c.stands), (1, 0));
    }
}

#[test]
fn an_episode_is_a_learner_trial_with_noise_and_learning_off() {
    let mut pop = trained_plain(5, 30);
    let lay = pop.layout;
    let nets = pop.nets.clone();
    let ctr = pop.counters[0];
    let p = pop.params[0];
    let actor = |pair: usize| learner::network(&lay, &nets, &ctr, pair, true);
    let mut state = vec![0.0; pop.task.state_len()];
    pop.task.eval_start(ctr.seed, 0, 0.0, &mut state);
    let mut basis = vec![0.0; lay.actor.capacity];
    let mut frames = Vec::new();
    let ep = episode(
        &pop.task,
        &p,
        &actor,
        &mut state,
        &mut basis,
        Some(&mut frames),
    );
    // The learner's own next trial, with σ0 = 0 (no exploration), η_V = η_A = 0 (no weight
    // change) and e_max at the largest f32 (no allocation).
    let mut greedy = p;
    greedy.sigma0 = 0.0;
    greedy.eta_v = 0.0;
    greedy.eta_a = 0.0;
    greedy.e_max = f32::MAX;
    pop.params[0] = greedy;
    let task = pop.task.clone();
    let mut l = pop.learner_mut(0);
    let mut steps = 0;
    let end = loop {
        let info = learner::step(&task, &lay, &greedy, &mut l).expect("running");
        steps += 1;
        // Step by step, the plant follows the episode's frames exactly.
        assert_eq!(
            &l.state[..lay.plant_len],
            &frames[steps as usize].plant[..],
            "step {steps}"
        );
        if let Some(end) = info.trial_end {
            break end;
        }
    };
    assert_eq!(steps, ep.steps);
    assert_eq!(end.1, ep.success);
    let after: Vec<u32> = l.nets.iter().map(|v| v.to_bits()).collect();
    let before: Vec<u32> = nets.iter().map(|v| v.to_bits()).collect();
    // Only the critic's traces moved (they are not weights).
    let (c0, t0, a0) = lay.pair_offsets(0);
    assert_eq!(before[c0..t0], after[c0..t0], "critic");
    assert_eq!(before[a0..], after[a0..], "actor");
}

#[test]
fn evaluations_do_not_change_what_is_learned() {
    // The same runs with an evaluation every 4 trials and with none but the last: every
    // field that learning decides is the same.
    let run = |every: u32| {
        let mut e = Experiment::for_task(TaskKind::Plain);
        e.schedule.trials = 24;
        e.schedule.eval_every = every;
        let r = train(plain(&e), &e, &[0, 1, 2], &RunOptions::default()).unwrap();
        let mut r: Vec<RunRecord> = r;
        r.sort_by_key(|r| r.seed);
        r
    };
    let (with, without) = (run(4), run(0));
    for (a, b) in with.iter().zip(&without) {
        assert_eq!(a.trials, 24);
        assert_eq!(
            (a.trials_to_success, &a.units, a.sim_seconds, a.best_head),
            (b.trials_to_success, &b.units, b.sim_seconds, b.best_head),
            "seed {}",
            a.seed
        );
        assert_eq!(a.evaluations.len(), 6, "trials 4, 8, …, 24");
        assert_eq!(b.evaluations.len(), 1, "the last only");
        // The last evaluations see the same networks.
        assert_eq!(a.evaluations.last(), b.evaluations.last());
        assert_eq!(a.stand_fraction, b.stand_fraction);
        assert_eq!(a.learned, Some(false));
    }
}

/// `train` with `args` into `dir` on `backend`; its records by seed.
fn train_cli(dir: &Path, backend: &str, args: &[&str]) -> Vec<RunRecord> {
    let mut all = vec![
        "train",
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
        "--backend",
        backend,
        "--allow-software-adapter",
    ];
    all.extend_from_slice(args);
    let o = standup(&all);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut r = read_records(&dir.join("runs.jsonl")).unwrap();
    r.sort_by_key(|r| r.seed);
    r
}

#[test]
fn learned_is_the_same_on_both_backends() {
    let tmp = tempfile::tempdir().unwrap();
    // Scripted: a pendulum whose success rule every trial meets (any angle counts as upright
    // after 0.1 s), evaluated every 5 trials: every run learns at its first evaluation and
    // stops there, on the GPU as on the CPU (the learner waits at trial 5 for its driver).
    let scripted = [
        "--task",
        "pendulum",
        "--learners",
        "4",
        "--trials",
        "20",
        "--set",
        "learner.basis=adaptive",
        "--set",
        "pendulum.upright=4",
        "--set",
        "pendulum.hold_seconds=0.1",
        "--set",
        "schedule.eval_every=5",
    ];
    let c = train_cli(&tmp.path().join("c"), "cpu", &scripted);
    let g = train_cli(&tmp.path().join("g"), "gpu", &scripted);
    for (a, b) in c.iter().zip(&g) {
        assert_eq!(b.backend, "gpu");
        for r in [a, b] {
            assert_eq!(
                (r.learned, r.trials_to_learned, r.trials, r.outcome.as_str()),
                (Some(true), Some(5), 5, "learned"),
                "{} seed {}",
                r.backend,
                r.seed
            );
            assert_eq!(r.evaluations, vec![[5, 11, 11]]);
        }
    }
    // Unscripted: plain, 6 learners × 6 trials, evaluated every 2: the same evaluations,
    // trial by trial (none stands this early), on both backends. Both checks hold on any
    // adapter, hardware included: the scripted runs' outcomes are forced (every trial
    // succeeds), and these follow from the schedule and from nobody standing after 6 trials,
    // not from the runs agreeing number by number.
    let short = [
        "--task",
        "plain",
        "--learners",
        "6",
        "--trials",
        "6",
        "--set",
        "schedule.eval_every=2",
    ];
    let c = train_cli(&tmp.path().join("pc"), "cpu", &short);
    let g = train_cli(&tmp.path().join("pg"), "gpu", &short);
    for (a, b) in c.iter().zip(&g) {
        assert_eq!(a.trials, 6);
        assert_eq!(b.trials, 6);
        let trials = |r: &RunRecord| r.evaluations.iter().map(|e| e[0]).collect::<Vec<_>>();
        assert_eq!(trials(a), vec![2, 4, 6]);
        assert_eq!(trials(b), vec![2, 4, 6]);
        assert_eq!(a.learned, b.learned);
        // The last evaluation tries every start on both.
        assert_eq!(a.evaluations[2][2], 11);
        assert_eq!(b.evaluations[2][2], 11);
    }
}

#[test]
fn standup_evaluate_finds_a_standing_policy_and_refuses_a_damaged_one() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p");
    // The pendulum's swing-up, learned and saved at the evaluation where it learned.
    let recs = train_cli(
        &dir,
        "cpu",
        &[
            "--task",
            "pendulum",
            "--seeds",
            "0..2",
            "--trials",
            "200",
            "--save-policies",
        ],
    );
    for r in &recs {
        assert_eq!(r.learned, Some(true), "seed {}", r.seed);
        assert_eq!(r.saved_policy.as_deref(), Some("final"));
        assert_eq!(r.outcome, "learned");
    }
    let o = standup(&["evaluate", dir.to_str().unwrap(), "--format", "json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(rows.len(), 2);
    for (row, r) in rows.iter().zip(&recs) {
        assert_eq!(row["run_id"], r.run_id.as_str());
        assert_eq!(row["stands_from_x0"], true);
        // The same assessment as the run's last one, to the bit.
        assert_eq!(
            row["stand_fraction"].as_f64().unwrap() as f32,
            r.stand_fraction.unwrap()
        );
        assert!(r.stand_fraction.unwrap() >= 0.8);
    }
    // Fewer starts on request.
    let o = standup(&[
        "evaluate",
        dir.to_str().unwrap(),
        "--starts",
        "2",
        "--format",
        "csv",
    ]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.lines().skip(1).all(|l| l.ends_with(",3")), "{text}");
    // A damaged policy file: exit 2, naming it.
    let path = dir
        .join("policies")
        .join(format!("{}.policy", recs[0].run_id));
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xff;
    std::fs::write(&path, &bytes).unwrap();
    let o = standup(&["evaluate", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&recs[0].run_id), "{err}");
    // A missing one: exit 2, naming the run.
    std::fs::remove_file(&path).unwrap();
    let o = standup(&["evaluate", dir.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("missing") && err.contains(&recs[0].run_id),
        "{err}"
    );
}

#[test]
fn records_of_earlier_versions_read_as_not_evaluated() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("old");
    let recs = train_cli(
        &dir,
        "cpu",
        &["--task", "pendulum", "--seeds", "0..2", "--trials", "5"],
    );
    // The same records without the fields this version added, as an earlier one wrote them.
    let mut text = String::new();
    for r in &recs {
        let mut v = serde_json::to_value(r).unwrap();
        let o = v.as_object_mut().unwrap();
        for k in [
            "learned",
            "trials_to_learned",
            "stand_fraction",
            "stands_from_x0",
            "evaluations",
            "saved_policy",
        ] {
            o.remove(k);
        }
        text.push_str(&serde_json::to_string(&v).unwrap());
        text.push('\n');
    }
    std::fs::write(dir.join("runs.jsonl"), text).unwrap();
    let back = read_records(&dir.join("runs.jsonl")).unwrap();
    assert!(back.iter().all(|r| r.learned.is_none()));
    let o = standup(&["table", dir.to_str().unwrap()]);
    assert!(o.status.success());
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.contains("| not evaluated |"), "{table}");
    let o = standup(&["table", dir.to_str().unwrap(), "--format", "csv"]);
    let csv = String::from_utf8_lossy(&o.stdout);
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    let col = |k: &str| row[head.iter().position(|h| *h == k).unwrap()];
    assert_eq!((col("evaluated"), col("learned")), ("0", "0"));
    // The plot draws them too, from runs.jsonl alone (no trial log was written).
    let o = standup(&["plot", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
