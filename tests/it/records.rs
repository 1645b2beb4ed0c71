//! The run directory's files under interruption and concurrency: the last line of runs.jsonl
//! and trials.jsonl after a killed writer, the output directory's lock, merges into a
//! directory, empty shards, and write errors. Every run is the pendulum task with a few
//! trials on the CPU.

use standup::lock::{host_name, DirLock};
use standup::results::{read_records, reconcile_trial_log};
use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn command(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_standup"));
    c.args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT");
    c
}

fn standup(args: &[&str]) -> Output {
    command(args).output().expect("run standup")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "exit {:?}\nstderr: {}",
        o.status.code(),
        stderr(o)
    );
}

/// `standup train --task pendulum` into `out` with 5 trials per run, then `extra`.
fn train(out: &Path, seeds: &str, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--task",
        "pendulum",
        "--seeds",
        seeds,
        "--trials",
        "5",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    standup(&args)
}

/// A sweep file of 2 configurations × 2 seeds on the pendulum; its path.
fn sweep_file(dir: &Path) -> PathBuf {
    let p = dir.join("sweep.toml");
    std::fs::write(
        &p,
        "task = \"pendulum\"\nseeds = 2\n[base]\nschedule.trials = 5\n[sweep.learner]\n\
         eta_v = [1.0, 5.0]\n",
    )
    .unwrap();
    p
}

fn sweep(file: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--backend",
        "cpu",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    standup(&args)
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap()
}

/// The run ids of a runs.jsonl, each with how often it appears.
fn id_counts(p: &Path) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for r in read_records(p).unwrap() {
        *m.entry(r.run_id).or_insert(0) += 1;
    }
    m
}

// ----------------------------------------------------------------------------------------
// Item: the last line of runs.jsonl.

/// A whole last record whose newline was never written counts as done on `--resume`: it is
/// kept (completed with its newline), not cut, and its run is not run again.
#[test]
fn resume_keeps_a_whole_last_record_without_its_newline() {
    let t = tempfile::tempdir().unwrap();
    // train
    let out = t.path().join("train");
    ok(&train(&out, "0..3", &[]));
    let runs = out.join("runs.jsonl");
    let full = read(&runs);
    std::fs::write(&runs, full.trim_end_matches('\n')).unwrap();
    assert_eq!(
        read_records(&runs).unwrap().len(),
        3,
        "the reader counts it"
    );
    ok(&train(&out, "0..3", &["--resume"]));
    assert_eq!(read(&runs), full, "nothing cut, nothing rerun");
    // sweep
    let out = t.path().join("sweep");
    let file = sweep_file(t.path());
    ok(&sweep(&file, &out, &[]));
    let runs = out.join("runs.jsonl");
    let full = read(&runs);
    assert_eq!(full.lines().count(), 4);
    std::fs::write(&runs, full.trim_end_matches('\n')).unwrap();
    ok(&sweep(&file, &out, &["--resume"]));
    assert_eq!(read(&runs), full, "nothing cut, nothing rerun");
}

/// A torn last line (half a record) is cut and its run runs again, once; the reader leaves it
/// out with a note on stderr, and so do `table` and `merge`.
#[test]
fn resume_cuts_a_torn_last_line_and_reruns_its_run() {
    let t = tempfile::tempdir().unwrap();
    for kind in ["train", "sweep"] {
        let out = t.path().join(kind);
        let file = sweep_file(t.path());
        let run = |extra: &[&str]| match kind {
            "train" => train(&out, "0..4", extra),
            _ => sweep(&file, &out, extra),
        };
        ok(&run(&[]));
        let runs = out.join("runs.jsonl");
        let full = read(&runs);
        let lines: Vec<&str> = full.lines().collect();
        assert_eq!(lines.len(), 4);
        let torn = format!(
            "{}\n{}\n{}\n{}",
            lines[0],
            lines[1],
            lines[2],
            &lines[3][..lines[3].len() / 2]
        );
        std::fs::write(&runs, &torn).unwrap();
        assert_eq!(read_records(&runs).unwrap().len(), 3);
        // table and merge read it, leave the torn line out, and say so.
        let o = standup(&["table", out.to_str().unwrap()]);
        ok(&o);
        assert!(
            stderr(&o).contains("runs.jsonl") && stderr(&o).contains("incomplete"),
            "{}",
            stderr(&o)
        );
        let merged = t.path().join(format!("{kind}-merged"));
        let o = standup(&[
            "merge",
            out.to_str().unwrap(),
            "--out",
            merged.to_str().unwrap(),
            "--quiet",
        ]);
        ok(&o);
        assert!(stderr(&o).contains("incomplete"), "{}", stderr(&o));
        assert_eq!(read_records(&merged.join("runs.jsonl")).unwrap().len(), 3);
        // The resumed run cuts it and runs that run again.
        ok(&run(&["--resume"]));
        let again = read(&runs);
        assert!(again.starts_with(&format!("{}\n{}\n{}\n", lines[0], lines[1], lines[2])));
        let counts = id_counts(&runs);
        assert_eq!(counts.len(), 4, "{kind}: every run once");
        assert!(counts.values().all(|&n| n == 1), "{kind}: {counts:?}");
    }
}

// ----------------------------------------------------------------------------------------
// Item: trials.jsonl on resume.

/// On `--resume`, the trial lines of runs that runs.jsonl does not hold are dropped and a
/// torn last line cut before the rerun appends, so the log ends up with each trial of each
/// run exactly once, as an uninterrupted train writes it.
#[test]
fn resume_reconciles_the_trial_log_with_the_records() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("r");
    ok(&train(&out, "0..3", &["--log-trials"]));
    let runs = out.join("runs.jsonl");
    let trials = out.join("trials.jsonl");
    let sorted = |s: &str| {
        let mut v: Vec<String> = s.lines().map(str::to_string).collect();
        v.sort();
        v
    };
    let want = sorted(&read(&trials));
    // Killed while the last run was under way: its record is missing, some of its trials are
    // logged, the last of them half written.
    let full = read(&runs);
    let mut lines: Vec<&str> = full.lines().collect();
    let lost: serde_json::Value = serde_json::from_str(lines.pop().unwrap()).unwrap();
    let lost = lost["run_id"].as_str().unwrap().to_string();
    std::fs::write(&runs, lines.join("\n") + "\n").unwrap();
    let log = read(&trials);
    let mine: Vec<&str> = log.lines().filter(|l| l.contains(&lost)).collect();
    assert!(mine.len() >= 2);
    let others: String = log
        .lines()
        .filter(|l| !l.contains(&lost))
        .map(|l| format!("{l}\n"))
        .collect();
    let partial = format!("{others}{}\n{}", mine[0], &mine[1][..mine[1].len() / 2]);
    std::fs::write(&trials, &partial).unwrap();
    ok(&train(&out, "0..3", &["--resume", "--log-trials"]));
    assert_eq!(sorted(&read(&trials)), want);
    assert!(read(&trials).ends_with('\n'));
}

/// The reconciliation itself: kept lines are untouched, a whole unterminated last line of a
/// finished run is completed, and a missing log stays missing.
#[test]
fn reconcile_trial_log_keeps_finished_runs_and_completes_a_whole_last_line() {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().join("trials.jsonl");
    reconcile_trial_log(&p, &HashSet::new()).unwrap();
    assert!(!p.exists());
    let a1 = r#"{"run_id":"a","event":{"trial":0}}"#;
    let b1 = r#"{"run_id":"b","event":{"trial":0}}"#;
    let a2 = r#"{"run_id":"a","event":{"trial":1}}"#;
    std::fs::write(&p, format!("{a1}\n{b1}\n{a2}")).unwrap();
    let done: HashSet<String> = ["a".to_string()].into();
    reconcile_trial_log(&p, &done).unwrap();
    assert_eq!(read(&p), format!("{a1}\n{a2}\n"));
    // A bad line in the middle is an error naming it, and the file is left alone.
    std::fs::write(&p, format!("{a1}\nnot json\n{a2}\n")).unwrap();
    let e = reconcile_trial_log(&p, &done).unwrap_err().to_string();
    assert!(e.contains("line 2"), "{e}");
    assert_eq!(read(&p), format!("{a1}\nnot json\n{a2}\n"));
}

// ----------------------------------------------------------------------------------------
// Item: one writer per output directory.

/// The message of a refused command names the holder.
fn names_holder(o: &Output, pid: u32) {
    assert_eq!(o.status.code(), Some(2), "stderr: {}", stderr(o));
    let want = format!("process {pid} on {}", host_name());
    assert!(stderr(o).contains(&want), "want {want:?} in {}", stderr(o));
}

/// While a process holds the directory, `train`, `sweep`, `reproduce` and `merge --out`
/// refuse it with exit 2 naming the holder, and write nothing there; once it lets go they
/// run.
#[test]
fn a_held_output_directory_is_refused_by_every_writer() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("held");
    std::fs::create_dir_all(&out).unwrap();
    let lock = DirLock::acquire(&out).unwrap();
    let me = std::process::id();
    assert_eq!(read(lock.path()), format!("{me} {}\n", host_name()));
    // A second lock in this process is refused too (each open file is its own holder).
    assert!(DirLock::acquire(&out).is_err());
    names_holder(&train(&out, "0..2", &[]), me);
    let file = sweep_file(t.path());
    names_holder(&sweep(&file, &out, &[]), me);
    let o = standup(&[
        "reproduce",
        "--quick",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    names_holder(&o, me);
    let src = t.path().join("src");
    ok(&train(&src, "0..2", &[]));
    let merge = |out: &Path| {
        standup(&[
            "merge",
            src.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
    };
    names_holder(&merge(&out), me);
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec![".lock".to_string()], "nothing written");
    drop(lock);
    ok(&merge(&out));
    assert_eq!(read_records(&out.join("runs.jsonl")).unwrap().len(), 2);
    ok(&train(&out, "0..3", &["--resume"]));
    assert_eq!(read_records(&out.join("runs.jsonl")).unwrap().len(), 3);
}

/// A lock file left by a process that is gone holds no lock: the next command takes it over
/// and writes its own pid.
#[test]
fn a_stale_lock_file_is_taken_over() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("stale");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join(".lock"), "999999999 gone.example\n").unwrap();
    let child = command(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "0..2",
        "--trials",
        "5",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ])
    .spawn()
    .unwrap();
    let pid = child.id();
    let o = child.wait_with_output().unwrap();
    ok(&o);
    assert_eq!(read(&out.join(".lock")), format!("{pid} {}\n", host_name()));
    assert_eq!(read_records(&out.join("runs.jsonl")).unwrap().len(), 2);
}

/// A running train holds its directory: a second train on it gets exit 2 naming the first's
/// pid while the first runs; once the first is killed, a resumed train takes the directory.
#[test]
fn a_second_train_on_a_running_trains_directory_is_refused_until_it_ends() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("busy");
    let mut first = command(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "0..1",
        "--trials",
        "100000000",
        "--backend",
        "cpu",
        "--threads",
        "1",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ])
    .stdout(Stdio::null())
    .stderr(Stdio::null())
    .spawn()
    .unwrap();
    let pid = first.id();
    // The lock file names its holder once the lock is taken.
    let want = format!("{pid} {}\n", host_name());
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(out.join(".lock")).ok().as_deref() != Some(want.as_str()) {
        assert!(
            first.try_wait().unwrap().is_none(),
            "the first train ended early"
        );
        assert!(
            Instant::now() < deadline,
            "the first train never took the lock"
        );
        std::thread::yield_now();
    }
    let o = train(&out, "0..1", &["--resume"]);
    names_holder(&o, pid);
    assert!(first.try_wait().unwrap().is_none(), "still running");
    first.kill().unwrap();
    first.wait().unwrap();
    ok(&train(&out, "0..1", &["--resume"]));
    assert_eq!(read_records(&out.join("runs.jsonl")).unwrap().len(), 1);
}

/// Concurrent atomic writes of one file never share a temporary file: every write succeeds,
/// the file is one of them whole, and no temporary is left behind.
#[test]
fn concurrent_atomic_writes_of_one_file_do_not_collide() {
    let t = tempfile::tempdir().unwrap();
    let path = t.path().join("table.md");
    std::thread::scope(|s| {
        for k in 0..8 {
            let path = &path;
            s.spawn(move || {
                let text = format!("{k}\n").repeat(1000);
                for _ in 0..50 {
                    standup::atomic_write::write_atomic(path, &text).unwrap();
                }
            });
        }
    });
    let text = read(&path);
    let first = text.lines().next().unwrap().to_string();
    assert_eq!(text, format!("{first}\n").repeat(1000));
    let names: Vec<String> = std::fs::read_dir(t.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["table.md".to_string()]);
}

// ----------------------------------------------------------------------------------------
// Item: empty shards.

/// A shard with no runs (more shards than runs) writes an empty runs.jsonl and a table, so
/// that merging every shard's directory works.
#[test]
fn an_empty_shard_writes_an_empty_runs_file_and_merges() {
    let t = tempfile::tempdir().unwrap();
    let file = sweep_file(t.path());
    let mut dirs = Vec::new();
    for i in 0..6 {
        let d = t.path().join(format!("shard{i}"));
        ok(&sweep(&file, &d, &["--shard", &format!("{i}/6")]));
        dirs.push(d);
    }
    for d in &dirs[4..] {
        assert_eq!(read(&d.join("runs.jsonl")), "");
        assert!(d.join("table.md").is_file());
    }
    let merged = t.path().join("merged");
    let mut args: Vec<String> = vec!["merge".into()];
    args.extend(dirs.iter().map(|d| d.to_string_lossy().into_owned()));
    args.extend([
        "--out".into(),
        merged.to_string_lossy().into(),
        "--quiet".into(),
    ]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    ok(&standup(&args));
    assert_eq!(id_counts(&merged.join("runs.jsonl")).len(), 4);
}

/// `plot` leaves out a torn last line of trials.jsonl, and says so on stderr.
#[test]
fn plot_notes_a_torn_last_line_of_the_trial_log() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("r");
    ok(&train(&out, "0..2", &["--log-trials"]));
    let trials = out.join("trials.jsonl");
    let log = read(&trials);
    let last = log.trim_end().lines().last().unwrap();
    let cut = log.len() - 1 - last.len() / 2;
    std::fs::write(&trials, &log[..cut]).unwrap();
    let o = standup(&[
        "plot",
        out.to_str().unwrap(),
        "--out",
        t.path().join("plots").to_str().unwrap(),
    ]);
    ok(&o);
    let e = stderr(&o);
    assert!(
        e.contains("trials.jsonl") && e.contains("incomplete"),
        "{e}"
    );
}
