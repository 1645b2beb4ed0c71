//! Requests the program must refuse with exit 2 and a message naming what is wrong, rather
//! than run on with meaningless values, hang, or abort: non-finite configuration values, a
//! control step that is not a whole number of physics sub-steps, requests too large for the
//! machine, and file errors on the user's paths.

use std::path::Path;
use std::process::{Command, Output};

fn standup_in(args: &[&str], env: &[(&str, &str)], unset: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_standup"));
    c.args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT");
    for k in unset {
        c.env_remove(k);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run standup")
}

fn standup(args: &[&str]) -> Output {
    standup_in(args, &[], &[])
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2 with every one of `words` in the message.
fn refused(o: &Output, words: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "stderr: {e}");
    for w in words {
        assert!(e.contains(w), "want {w:?} in {e}");
    }
    assert!(!e.contains("panicked"), "{e}");
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "exit {:?}\nstderr: {}",
        o.status.code(),
        stderr(o)
    );
}

/// `train --task TASK` with `--set` overrides into `out`, 1 seed and 1 trial.
fn train_set(task: &str, out: &Path, sets: &[&str]) -> Output {
    let extra: Vec<&str> = sets.iter().flat_map(|s| ["--set", s]).collect();
    train_with(task, out, &extra)
}

/// `train --task TASK` into `out`, 1 seed and 1 trial, then the flags `extra`.
fn train_with(task: &str, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "train",
        "--task",
        task,
        "--seeds",
        "0..1",
        "--trials",
        "1",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    standup(&args)
}

/// A sweep file with `body`; its path.
fn sweep_file(dir: &Path, name: &str, body: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn non_finite_configuration_values_are_refused_naming_the_key() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    for key in [
        "learner.v_init",
        "learner.v0",
        "learner.v1",
        "learner.v_fail",
        "learner.eta_v",
        "pendulum.theta0",
        "pendulum.gravity",
        "upper.epsilon",
    ] {
        for v in ["nan", "inf", "-inf"] {
            let set = format!("{key}={v}");
            refused(&train_set("pendulum", &out, &[&set]), &[key]);
        }
    }
    // Robot sections and arrays, and a --config file.
    refused(
        &train_set("plain", &out, &["robot.gravity=nan"]),
        &["robot.gravity"],
    );
    refused(
        &train_set("plain", &out, &["plain.mu=[1, 1, nan, 1, 1, 1]"]),
        &["plain.mu[2]"],
    );
    let cfg = t.path().join("c.toml");
    std::fs::write(&cfg, "[learner]\nv_init = nan\n").unwrap();
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&o, &["learner.v_init"]);
    // A sweep axis too.
    let f = sweep_file(
        t.path(),
        "s.toml",
        "task = \"pendulum\"\nseeds = 1\n[sweep.learner]\nv_init = [0.0, nan]\n",
    );
    refused(&standup(&["sweep", &f, "--dry-run"]), &["learner.v_init"]);
    assert!(!out.exists(), "nothing written");
}

#[test]
fn a_control_step_that_is_not_a_whole_number_of_physics_steps_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    for sets in [
        &["robot.dt_sim=0.003"][..],
        &["learner.dt=0.015", "robot.dt_sim=0.002"][..],
        &["learner.dt=0.0005"][..],
    ] {
        refused(
            &train_set("plain", &out, sets),
            &["learner.dt", "robot.dt_sim", "whole multiple"],
        );
    }
    assert!(!out.exists());
    // Whole multiples pass (dry runs: the check is the configuration's).
    for dt_sim in ["0.002", "0.0025", "0.01"] {
        let f = sweep_file(
            t.path(),
            "ok.toml",
            &format!("task = \"plain\"\nseeds = 1\n[base]\nrobot.dt_sim = {dt_sim}\n"),
        );
        ok(&standup(&["sweep", &f, "--dry-run"]));
    }
}

#[test]
fn values_that_would_hang_are_bounded() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    refused(
        &train_set("plain", &out, &["robot.dt_sim=1e-9"]),
        &["robot.dt_sim"],
    );
    refused(
        &train_set("plain", &out, &["robot.settle_time=1e9"]),
        &["robot.settle_time"],
    );
    refused(
        &train_set("plain", &out, &["learner.dt=0.05", "robot.dt_sim=1e-6"]),
        &["sub-steps"],
    );
    refused(
        &standup(&[
            "train",
            "--task",
            "pendulum",
            "--threads",
            "99999999999",
            "--out",
            out.to_str().unwrap(),
        ]),
        &["--threads 99999999999", "at most"],
    );
    refused(&standup(&["feasibility", "--evals", "0"]), &["--evals 0"]);
    refused(
        &standup(&["feasibility", "--hip-range", "100,50"]),
        &["--hip-range", "lo < hi"],
    );
    refused(
        &standup(&["feasibility", "--knee-range", "5,5"]),
        &["--knee-range"],
    );
    refused(
        &standup(&["feasibility", "--set", "robot.settle_time=1e9"]),
        &["robot.settle_time"],
    );
    assert!(!out.exists());
}

#[test]
fn oversized_requests_are_refused_before_allocating() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    let o = out.to_str().unwrap();
    refused(
        &standup(&[
            "train",
            "--task",
            "pendulum",
            "--seeds",
            "0..99999999",
            "--out",
            o,
        ]),
        &["--seeds 0..99999999", "at most"],
    );
    refused(
        &standup(&[
            "train",
            "--task",
            "pendulum",
            "--seeds",
            "0..4000000000",
            "--out",
            o,
        ]),
        &["--seeds 0..4000000000"],
    );
    refused(
        &standup(&[
            "train",
            "--task",
            "pendulum",
            "--learners",
            "4000000000",
            "--out",
            o,
        ]),
        &["--learners 4000000000", "at most"],
    );
    // Within the seed limit, but not within this machine's memory (the plain task's
    // learners take about 120 kB each: ten million of them over a terabyte).
    let need = 10_000_000u64 * 100_000;
    if standup::sweep::available_memory().is_some_and(|m| m < need) {
        refused(
            &standup(&[
                "train",
                "--task",
                "plain",
                "--seeds",
                "0..9999999",
                "--out",
                o,
            ]),
            &["--seeds 0..9999999", "GiB", "free"],
        );
    }
    let bad = |name: &str, body: &str, words: &[&str]| {
        let f = sweep_file(t.path(), name, body);
        refused(&standup(&["sweep", &f, "--out", o]), words);
        refused(&standup(&["sweep", &f, "--dry-run"]), words);
    };
    bad(
        "seeds.toml",
        "task = \"pendulum\"\nseeds = 4000000000\n",
        &["seeds = 4000000000", "at most"],
    );
    bad(
        "range.toml",
        "task = \"pendulum\"\nseeds = \"0..4000000000\"\n",
        &["at most"],
    );
    bad(
        "count.toml",
        "task = \"pendulum\"\n[sweep.learner]\neta_v = { linear = [1, 5], count = 10000000000 }\n",
        &["count = 10000000000", "at most"],
    );
    bad(
        "product.toml",
        "task = \"pendulum\"\nseeds = 1\n[sweep.learner]\n\
         eta_v = { linear = [1, 5], count = 1000 }\n\
         eta_a = { linear = [1, 5], count = 1000 }\n\
         sigma0 = { linear = [0.1, 5], count = 1000 }\n",
        &["1000000000 configurations", "1000 × 1000 × 1000", "at most"],
    );
    bad(
        "runs.toml",
        "task = \"pendulum\"\nseeds = 1000\n[sweep.learner]\n\
         eta_v = { linear = [1, 5], count = 100000 }\n",
        &["100000000 learner-runs", "at most"],
    );
    assert!(!out.exists(), "nothing written");
}

#[test]
fn a_film_strip_too_large_to_draw_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("r");
    let o = standup(&[
        "train",
        "--task",
        "plain",
        "--seeds",
        "0..1",
        "--trials",
        "1",
        "--backend",
        "cpu",
        "--quiet",
        "--save-policies",
        "--out",
        dir.to_str().unwrap(),
    ]);
    ok(&o);
    let id = standup::results::read_records(&dir.join("runs.jsonl")).unwrap()[0]
        .run_id
        .clone();
    let png = t.path().join("strip.png");
    let svg = t.path().join("strip.svg");
    let replay = |spacing: &str| {
        standup(&[
            "replay",
            dir.to_str().unwrap(),
            "--run",
            &id,
            "--png",
            png.to_str().unwrap(),
            "--svg",
            svg.to_str().unwrap(),
            "--spacing",
            spacing,
        ])
    };
    refused(&replay("1e6"), &["pixels", "--spacing"]);
    assert!(!png.exists() && !svg.exists(), "nothing written");
    ok(&replay("0.5"));
    assert!(png.is_file() && svg.is_file());

    // A policy file copied under another run's name is refused, naming both ids.
    let other = id.rsplit_once('-').unwrap().0.to_string() + "-77";
    std::fs::copy(
        dir.join("policies").join(format!("{id}.policy")),
        dir.join("policies").join(format!("{other}.policy")),
    )
    .unwrap();
    let o = standup(&["replay", dir.to_str().unwrap(), "--run", &other]);
    refused(&o, &[&id, &other]);
}

#[test]
fn file_errors_on_the_users_paths_exit_2_naming_the_path() {
    let t = tempfile::tempdir().unwrap();
    // runs.jsonl is a directory.
    let out = t.path().join("a");
    std::fs::create_dir_all(out.join("runs.jsonl")).unwrap();
    let o = train_with("pendulum", &out, &["--resume"]);
    refused(&o, &[&out.join("runs.jsonl").display().to_string()]);
    // table.md is a directory.
    let out = t.path().join("b");
    std::fs::create_dir_all(out.join("table.md")).unwrap();
    let o = train_with("pendulum", &out, &[]);
    refused(&o, &[&out.join("table.md").display().to_string()]);
}

/// Unmounts a tmpfs when dropped.
struct Mount(std::path::PathBuf);

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

#[test]
fn a_full_disk_exits_2_naming_the_file() {
    let t = tempfile::tempdir().unwrap();
    let mnt = t.path().join("small");
    std::fs::create_dir_all(&mnt).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=64k", "tmpfs"])
        .arg(&mnt)
        .output()
        .is_ok_and(|o| o.status.success());
    if !mounted {
        eprintln!("skipped: cannot mount a small tmpfs here (needs root)");
        return;
    }
    let _guard = Mount(mnt.clone());
    // Fill it, leaving no room.
    {
        use std::io::Write;
        let mut f = std::fs::File::create(mnt.join("filler")).unwrap();
        let block = vec![0u8; 4096];
        while f.write_all(&block).is_ok() {}
        let _ = f.flush();
    }
    let out = mnt.join("run");
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "0..2",
        "--trials",
        "1",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    refused(&o, &[&out.display().to_string(), "No space left on device"]);
}

#[test]
fn runtime_directories_do_not_pile_up() {
    let t = tempfile::tempdir().unwrap();
    let tmp = t.path();
    // One left by a process that is gone.
    let stale = tmp.join("standup-runtime-999999999");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("x"), "").unwrap();
    let env = [("TMPDIR", tmp.to_str().unwrap())];
    let unset = ["XDG_RUNTIME_DIR"];
    // A failing command, --help (clap exits by itself) and a bad flag.
    standup_in(&["table", tmp.join("none").to_str().unwrap()], &env, &unset);
    standup_in(&["--help"], &env, &unset);
    standup_in(&["train", "--no-such-flag"], &env, &unset);
    let left: Vec<String> = std::fs::read_dir(tmp)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("standup-runtime-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
