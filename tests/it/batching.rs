//! Continuous batching: runs that flow through fewer population slots than there are runs
//! (`train --slots`, a sweep's `max_learners`), each slot taking the next run when its
//! learner finishes, give every run the record it gets in one population of all the runs.

use standup::config::{Experiment, TaskKind};
use standup::population::LearnerSpec;
use standup::results::{read_records, RunRecord};
use standup::train::{BackendChoice, RunOptions, RunSpec};
use std::path::Path;
use std::sync::Arc;

/// Seed k with `trials[k]` trials each, on the experiment's settings, so that the learners
/// finish at different times.
fn runs(e: &Experiment, trials: &[u32]) -> Vec<RunSpec> {
    // The experiment's record params, from which a saved policy's task is rebuilt.
    let task = e.task.build(e).unwrap();
    let params = Arc::new(e.task.params_json(e, task.as_task()).unwrap());
    trials
        .iter()
        .enumerate()
        .map(|(k, &t)| {
            let mut schedule = e.schedule;
            schedule.trials = t;
            RunSpec {
                learner: LearnerSpec {
                    seed: k as u32,
                    hyper: e.learner.clone(),
                    schedule,
                },
                run_id: format!("run-{k}-{t}"),
                config_hash: format!("t{t}"),
                params: params.clone(),
            }
        })
        .collect()
}

/// The records without what may differ between populations (wall time, the backend and its
/// adapter, the trial of a CPU hand-off), sorted by run id.
fn comparable(mut recs: Vec<RunRecord>) -> Vec<RunRecord> {
    for r in &mut recs {
        r.wall_seconds = 0.0;
        r.backend.clear();
        r.adapter.clear();
        r.cpu_tail_from_trial = None;
    }
    recs.sort_by(|a, b| a.run_id.cmp(&b.run_id));
    recs
}

/// Train `runs` of experiment `e` with these options; the records, as returned.
fn population(e: &Experiment, runs: &[RunSpec], opts: &RunOptions) -> Vec<RunRecord> {
    e.task.build(e).unwrap().run_population(runs, opts).unwrap()
}

#[test]
fn cpu_runs_refilled_into_three_slots_match_one_population_of_ten_on_1_and_2_threads() {
    let mut e = Experiment::for_task(TaskKind::Pendulum);
    e.schedule.stop_at_success = true;
    let trials = [30, 12, 40, 5, 25, 40, 8, 33, 18, 40];
    let runs = runs(&e, &trials);
    let all = |threads| RunOptions {
        threads,
        ..RunOptions::default()
    };
    let reference = comparable(population(&e, &runs, &all(2)));
    assert_eq!(reference.len(), 10);
    // The learners end at different trials, so slots are refilled mid-run.
    let ends: std::collections::HashSet<u32> = reference.iter().map(|r| r.trials).collect();
    assert!(ends.len() >= 4, "{ends:?}");
    for (threads, slots) in [(1, 3), (2, 3), (2, 1), (1, 10)] {
        let opts = RunOptions {
            slots: Some(slots),
            ..all(threads)
        };
        let recs = population(&e, &runs, &opts);
        assert!(recs.iter().all(|r| r.backend == "cpu"));
        assert_eq!(
            comparable(recs),
            reference,
            "{threads} threads, {slots} slots"
        );
    }
}

#[test]
fn a_learned_upper_level_restarts_with_each_refilled_slot() {
    let mut e = Experiment::for_task(TaskKind::HierarchicalLearned);
    e.schedule.eval_every = 2;
    let runs = runs(&e, &[3, 6, 2, 5, 4]);
    let one = comparable(population(&e, &runs, &RunOptions::default()));
    assert!(one.iter().all(|r| r.upper.is_some()));
    let opts = RunOptions {
        slots: Some(2),
        threads: 2,
        ..RunOptions::default()
    };
    assert_eq!(comparable(population(&e, &runs, &opts)), one);
}

/// Whether a GPU adapter (lavapipe in CI) exists; the GPU test is skipped without one.
fn gpu() -> bool {
    standup::gpu::GpuContext::new().is_ok()
}

#[test]
fn gpu_runs_refilled_into_two_slots_match_one_population_with_the_same_networks() {
    if !gpu() {
        eprintln!("no GPU adapter: skipped");
        return;
    }
    let mut e = Experiment::for_task(TaskKind::Plain);
    e.schedule.stop_at_success = true;
    let runs = runs(&e, &[3, 1, 4, 2, 1, 3]);
    let tmp = tempfile::tempdir().unwrap();
    let train = |dir: &Path, slots| {
        std::fs::create_dir_all(dir).unwrap();
        let opts = RunOptions {
            out: Some(dir.to_path_buf()),
            threads: 2,
            backend: BackendChoice::Gpu,
            allow_software_adapter: true,
            // No hand-off to the CPU backend: every learner runs on the GPU.
            gpu_tail: Some(0),
            save_policies: true,
            slots,
            ..RunOptions::default()
        };
        let recs = population(&e, &runs, &opts);
        assert!(recs.iter().all(|r| r.backend == "gpu"));
        assert_eq!(recs.len(), runs.len());
        // As written, each as its run finished.
        comparable(read_records(&dir.join("runs.jsonl")).unwrap())
    };
    let (a, b) = (tmp.path().join("all"), tmp.path().join("two"));
    let one = train(&a, None);
    assert_eq!(train(&b, Some(2)), one);
    // The final networks, bit for bit.
    for r in &one {
        let name = format!("policies/{}.policy", r.run_id);
        let (pa, pb) = (
            std::fs::read(a.join(&name)).unwrap(),
            std::fs::read(b.join(&name)).unwrap(),
        );
        assert!(pa == pb, "{name} differs");
    }
}

fn standup(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .output()
        .expect("run standup")
}

fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn a_sweep_through_fewer_slots_than_runs_records_what_one_population_does() {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("sweep.toml");
    // Two masses (two populations) × two trial budgets (one population each) × 4 seeds.
    std::fs::write(
        &file,
        "task = \"pendulum\"\nseeds = 4\n[base]\nschedule.stop_at_success = true\n\
         [sweep.pendulum]\nmass = [1.0, 1.25]\n[sweep.schedule]\ntrials = [9, 30]\n",
    )
    .unwrap();
    let sweep = |out: &Path, max: &str| {
        ok(&standup(&[
            "sweep",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            "cpu",
            "--threads",
            "2",
            "--quiet",
            "--max-learners",
            max,
        ]));
        comparable(read_records(&out.join("runs.jsonl")).unwrap())
    };
    let wide = sweep(&tmp.path().join("wide"), "100");
    assert_eq!(wide.len(), 16);
    assert_eq!(sweep(&tmp.path().join("narrow"), "3"), wide);
    // A shard's runs are its queue.
    let shard = tmp.path().join("shard");
    ok(&standup(&[
        "sweep",
        file.to_str().unwrap(),
        "--out",
        shard.to_str().unwrap(),
        "--backend",
        "cpu",
        "--quiet",
        "--max-learners",
        "2",
        "--shard",
        "1/3",
    ]));
    let part = comparable(read_records(&shard.join("runs.jsonl")).unwrap());
    assert!(!part.is_empty());
    for r in &part {
        assert!(wide.contains(r), "{}", r.run_id);
    }
    // The plan says how the runs flow.
    let text = ok(&standup(&[
        "sweep",
        file.to_str().unwrap(),
        "--dry-run",
        "--backend",
        "cpu",
        "--max-learners",
        "3",
    ]));
    assert!(
        text.contains("16 learner-runs in 2 populations, each through at most 3 learner slots"),
        "{text}"
    );
    assert!(
        text.contains("population 1: 8 learner-runs through 3 slots, 2 configurations"),
        "{text}"
    );
}

#[test]
fn zero_slots_is_refused_naming_the_flag() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--out",
        out.to_str().unwrap(),
        "--learners",
        "2",
        "--slots",
        "0",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--slots 0"), "{err}");
    assert!(!out.exists(), "nothing is written");
}

#[test]
fn train_with_slots_writes_every_run_once() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = |n: &str| tmp.path().join(n);
    let train = |out: &Path, extra: &[&str]| {
        let mut args = vec![
            "train",
            "--task",
            "pendulum",
            "--out",
            out.to_str().unwrap(),
            "--learners",
            "6",
            "--trials",
            "20",
            "--backend",
            "cpu",
            "--quiet",
            "--set",
            "schedule.stop_at_success=true",
        ];
        args.extend_from_slice(extra);
        ok(&standup(&args));
        comparable(read_records(&out.join("runs.jsonl")).unwrap())
    };
    let all = train(&dir("all"), &[]);
    assert_eq!(all.len(), 6);
    assert_eq!(train(&dir("two"), &["--slots", "2", "--threads", "1"]), all);
    // More slots than runs: every run at once.
    assert_eq!(train(&dir("many"), &["--slots", "50"]), all);
}
