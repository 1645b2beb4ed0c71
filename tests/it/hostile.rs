//! The records under a hostile user: merges that must copy every byte, files repeated or cut
//! inside a character, `--resume` with another configuration, stderr closed or full, crafted
//! policy files, requests that would hang or abort, outputs that are FIFOs, links or a
//! foreign lock, stale temporaries, and inputs whose checks must stay linear. Each test
//! builds its conditions itself (a FIFO and a link stand in for device nodes); runs are the
//! pendulum task with a few trials on the CPU.

use proptest::prelude::*;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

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

/// A command (or call) still running after this long is taken as hung, and its test fails
/// instead of the suite hanging. It is no measure of speed: every command here ends within
/// seconds, and the defects that [`within`] guards against cost hours or never end.
const HANG: Duration = Duration::from_secs(120);

/// Run `c` to its end, or kill it once it has run [`HANG`] (a command that hangs fails the
/// test rather than the suite); its output.
fn within(mut c: Command) -> Output {
    let child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run standup");
    let pid = child.id() as libc::pid_t;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || tx.send(child.wait_with_output().expect("wait for standup")));
    match rx.recv_timeout(HANG) {
        Ok(o) => o,
        Err(_) => {
            // SAFETY: kill(2) on the child this function started, not yet reaped (its
            // waiting thread has not returned).
            unsafe { libc::kill(pid, libc::SIGKILL) };
            panic!("still running after {HANG:?}: hung");
        }
    }
}

/// `f` on a thread, its result, failing the test once it has run [`HANG`].
fn call_within<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || tx.send(f()));
    rx.recv_timeout(HANG)
        .unwrap_or_else(|_| panic!("still running after {HANG:?}: hung"))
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

/// Exit 2 with every one of `words` in the message, and no panic.
fn refused(o: &Output, words: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "stderr: {e}");
    for w in words {
        assert!(e.contains(w), "want {w:?} in {e}");
    }
    assert!(!e.contains("panicked"), "{e}");
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The `train` command line of the pendulum task into `out`, 3 trials per run, then `extra`.
fn train_args<'a>(out: &'a Path, seeds: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "train",
        "--task",
        "pendulum",
        "--seeds",
        seeds,
        "--trials",
        "3",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    args
}

fn train(out: &Path, seeds: &str, extra: &[&str]) -> Output {
    standup(&train_args(out, seeds, extra))
}

fn lines(p: &Path) -> Vec<String> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

/// The `runs` cell of each group of `standup table DIR --format json`.
fn table_runs(dir: &Path) -> Vec<u64> {
    let o = standup(&["table", s(dir), "--format", "json"]);
    ok(&o);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    v.as_array()
        .unwrap()
        .iter()
        .map(|g| g["runs"].as_u64().unwrap())
        .collect()
}

// Merge copies the records; every number stays what the run wrote.
#[test]
fn merge_copies_every_record_byte_for_byte() {
    let t = tempfile::tempdir().unwrap();
    let (a, m) = (t.path().join("a"), t.path().join("m"));
    ok(&train(&a, "0..3", &[]));
    ok(&standup(&["merge", s(&a), "--out", s(&m), "--quiet"]));
    let mut from = lines(&a.join("runs.jsonl"));
    let mut merged = lines(&m.join("runs.jsonl"));
    assert!(merged[0].contains("\"over_rotation\":15.707963943481445"));
    from.sort();
    merged.sort();
    assert_eq!(
        from, merged,
        "the merged lines are the shard's, wall time included"
    );
    // Parsed exactly, every record's params hash to its config hash.
    for r in standup::results::read_records(&m.join("runs.jsonl")).unwrap() {
        assert_eq!(standup::results::config_hash(&r.params), r.config_hash);
    }
    // Merging again changes nothing.
    let before = std::fs::read(m.join("runs.jsonl")).unwrap();
    ok(&standup(&["merge", s(&a), "--out", s(&m), "--quiet"]));
    assert_eq!(std::fs::read(m.join("runs.jsonl")).unwrap(), before);
}

/// A record line written by hand: every field as given, `floats` in `params` and
/// `sim_seconds`, `extra` (raw JSON members, `,"k":v`) at the end.
fn record_line(hash: &str, seed: u32, floats: &[String], wall: &str, extra: &str) -> String {
    let sim = floats.first().map_or("1.5", String::as_str);
    format!(
        "{{\"run_id\":\"pendulum-{hash}-{seed}\",\"task\":\"pendulum\",\"seed\":{seed},\
         \"config_hash\":\"{hash}\",\"params\":{{\"task\":\"pendulum\",\"x\":[{}]}},\
         \"success\":false,\"trials_to_success\":null,\"trials_to_three\":null,\"trials\":5,\
         \"units\":{{\"actor\":3,\"critic\":4}},\"capacity_refusals\":{{\"actor\":0,\
         \"critic\":0}},\"outcome\":\"budget\",\"diverged_at_step\":null,\"sim_seconds\":{sim},\
         \"wall_seconds\":{wall},\"backend\":\"cpu\",\"adapter\":\"cpu: 2 threads\",\
         \"version\":\"0.1.0\"{extra}}}",
        floats.join(",")
    )
}

/// A float as a run's writer may print it: shortest round trip, 17 significant digits (in
/// exponent form, or positional as `%.17g` prints ordinary magnitudes), or an f32 widened to
/// f64 (`15.707963943481445`).
fn float_text() -> impl Strategy<Value = String> {
    (
        prop_oneof![
            any::<f64>().prop_filter("finite", |x| x.is_finite()),
            -1e3f64..1e3
        ],
        0..4u8,
    )
        .prop_map(|(x, form)| {
            let e = if x == 0.0 {
                0
            } else {
                x.abs().log10().floor() as i32
            };
            match form {
                0 => format!("{x:?}"),
                1 => format!("{x:.16e}"),
                2 if (-5..=15).contains(&e) => format!("{:.*}", (16 - e) as usize, x),
                3 if (x as f32).is_finite() => format!("{:?}", x as f32 as f64),
                _ => format!("{x:.16e}"),
            }
        })
}

/// Members a newer version or a user may add: `,"x_name":value`.
fn unknown_fields() -> impl Strategy<Value = String> {
    proptest::collection::vec(
        (
            "[a-z]{1,6}",
            prop_oneof![
                any::<String>().prop_map(|v| serde_json::to_string(&v).unwrap()),
                float_text(),
                float_text().prop_map(|f| format!("{{\"note\":[{f},true,null]}}")),
            ],
        ),
        0..3,
    )
    .prop_map(|fs| {
        fs.iter()
            .enumerate()
            .map(|(i, (k, v))| format!(",\"x_{k}{i}\":{v}"))
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    // Whatever the records hold (floats of 17 digits, unknown fields), the merge of two
    // shards holds each run's line exactly once, byte for byte: a run in one shard, in both
    // as the same line, or in both with another wall time (the first shard's line kept).
    #[test]
    fn merged_records_are_the_shards_lines(
        records in proptest::collection::vec(
            (
                proptest::collection::vec(float_text(), 1..4),
                (float_text(), float_text()),
                unknown_fields(),
                0..4u8,
            ),
            1..8,
        )
    ) {
        let t = tempfile::tempdir().unwrap();
        let (a, b, m) = (t.path().join("a"), t.path().join("b"), t.path().join("m"));
        std::fs::create_dir_all(&a).unwrap();
        std::fs::create_dir_all(&b).unwrap();
        let (mut in_a, mut in_b, mut all) = (String::new(), String::new(), BTreeSet::new());
        for (seed, (floats, (wall, other_wall), extra, shard)) in records.iter().enumerate() {
            let line = record_line("00112233aabbccdd", seed as u32, floats, wall, extra);
            // Shard a, shard b, both, or both with b's copy timed otherwise.
            if *shard != 1 {
                in_a.push_str(&line);
                in_a.push('\n');
            }
            match shard {
                0 => {}
                3 => {
                    let copy = record_line("00112233aabbccdd", seed as u32, floats, other_wall, extra);
                    in_b.push_str(&copy);
                    in_b.push('\n');
                }
                _ => {
                    in_b.push_str(&line);
                    in_b.push('\n');
                }
            }
            all.insert(line);
        }
        std::fs::write(a.join("runs.jsonl"), &in_a).unwrap();
        std::fs::write(b.join("runs.jsonl"), &in_b).unwrap();
        let o = standup(&["merge", s(&a), s(&b), "--out", s(&m), "--quiet"]);
        prop_assert!(o.status.success(), "{}", stderr(&o));
        let merged = lines(&m.join("runs.jsonl"));
        prop_assert_eq!(merged.len(), all.len());
        let got: BTreeSet<String> = merged.into_iter().collect();
        prop_assert_eq!(got, all);
    }
}

// Fields this version does not know are kept, and compared.
#[test]
fn merge_keeps_unknown_fields_and_refuses_copies_that_differ_in_one() {
    let t = tempfile::tempdir().unwrap();
    let (a, b, m) = (t.path().join("a"), t.path().join("b"), t.path().join("m"));
    for d in [&a, &b] {
        std::fs::create_dir_all(d).unwrap();
    }
    let f = ["0.1".to_string()];
    let note = |v: &str| {
        record_line(
            "0123456789abcdef",
            0,
            &f,
            "1.0",
            &format!(",\"note\":\"{v}\""),
        )
    };
    std::fs::write(a.join("runs.jsonl"), format!("{}\n", note("left"))).unwrap();
    ok(&standup(&["merge", s(&a), "--out", s(&m), "--quiet"]));
    assert_eq!(lines(&m.join("runs.jsonl")), vec![note("left")]);
    // The same run, another annotation: a conflict, and nothing written.
    std::fs::write(b.join("runs.jsonl"), format!("{}\n", note("right"))).unwrap();
    let before = std::fs::read(m.join("runs.jsonl")).unwrap();
    let o = standup(&["merge", s(&a), s(&b), "--out", s(&m), "--quiet"]);
    refused(
        &o,
        &[
            "pendulum-0123456789abcdef-0",
            "note",
            "differs",
            s(&b.join("runs.jsonl")),
        ],
    );
    assert_eq!(std::fs::read(m.join("runs.jsonl")).unwrap(), before);
}

// A run recorded twice counts once, everywhere.
#[test]
fn a_run_recorded_twice_counts_once() {
    let t = tempfile::tempdir().unwrap();
    let a = t.path().join("a");
    ok(&train(&a, "0..2", &[]));
    let runs = a.join("runs.jsonl");
    let text = std::fs::read_to_string(&runs).unwrap();
    std::fs::write(&runs, format!("{text}{text}")).unwrap();
    assert_eq!(table_runs(&a), vec![2]);
    let o = standup(&["table", s(&a)]);
    ok(&o);
    assert!(stderr(&o).contains("repeat"), "{}", stderr(&o));
    // --resume runs the third seed only, and its table counts three runs.
    ok(&train(&a, "0..3", &["--resume"]));
    assert_eq!(
        lines(&runs).len(),
        5,
        "the repeated lines are kept, one run added"
    );
    let table = std::fs::read_to_string(a.join("table.md")).unwrap();
    let row = table
        .lines()
        .find(|l| l.starts_with("| pendulum |"))
        .unwrap();
    assert_eq!(row.split(" | ").nth(2), Some("3"), "{table}");
    assert_eq!(table_runs(&a), vec![3]);
    // Two lines of one run that differ: no count is right, so the file is refused.
    let first = &lines(&runs)[0];
    let changed = first.replace("\"trials\":3", "\"trials\":2");
    assert_ne!(&changed, first);
    std::fs::write(&runs, format!("{first}\n{changed}\n")).unwrap();
    refused(
        &standup(&["table", s(&a)]),
        &[s(&runs), "lines 1 and 2", "trials"],
    );
}

// --resume continues one configuration, and refuses another.
#[test]
fn resume_refuses_another_configuration() {
    let t = tempfile::tempdir().unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    ok(&train(&a, "0..2", &[]));
    let runs = a.join("runs.jsonl");
    let before = std::fs::read(&runs).unwrap();
    let recorded = standup::results::read_records(&runs).unwrap()[0]
        .config_hash
        .clone();
    // The configuration of --trials 4, recorded elsewhere.
    ok(&standup(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "1",
        "--trials",
        "4",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        s(&b),
    ]));
    let other = standup::results::read_records(&b.join("runs.jsonl")).unwrap()[0]
        .config_hash
        .clone();
    let o = standup(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "0..2",
        "--trials",
        "4",
        "--backend",
        "cpu",
        "--quiet",
        "--resume",
        "--out",
        s(&a),
    ]);
    refused(&o, &["--resume", s(&runs), &recorded, &other, "--out"]);
    refused(
        &train(&a, "0..2", &["--resume", "--set", "learner.eta_v=2"]),
        &["--resume", &recorded],
    );
    refused(
        &standup(&[
            "train",
            "--task",
            "plain",
            "--seeds",
            "0..2",
            "--trials",
            "3",
            "--backend",
            "cpu",
            "--quiet",
            "--resume",
            "--out",
            s(&a),
        ]),
        &["--resume", &recorded],
    );
    assert_eq!(std::fs::read(&runs).unwrap(), before, "nothing written");
    // The same configuration resumes, more seeds included.
    ok(&train(&a, "0..3", &["--resume"]));
    assert_eq!(lines(&runs).len(), 3);
    // A sweep resumed with another budget is refused the same way.
    let sweep = t.path().join("s.toml");
    std::fs::write(
        &sweep,
        "task = \"pendulum\"\nseeds = 1\n[base]\nschedule.trials = 3\n[sweep.learner]\n\
         eta_v = [1.0, 5.0]\n",
    )
    .unwrap();
    let sw = t.path().join("sw");
    let sweep_args = |extra: &[&str]| {
        let mut v = vec![
            "sweep",
            s(&sweep),
            "--out",
            s(&sw),
            "--backend",
            "cpu",
            "--quiet",
        ];
        v.extend_from_slice(extra);
        standup(&v)
    };
    ok(&sweep_args(&[]));
    let before = std::fs::read(sw.join("runs.jsonl")).unwrap();
    refused(
        &sweep_args(&["--resume", "--trials", "4"]),
        &["--resume", "another configuration"],
    );
    assert_eq!(std::fs::read(sw.join("runs.jsonl")).unwrap(), before);
    ok(&sweep_args(&["--resume"]));
}

// A last line cut inside a character is a torn last line.
#[test]
fn a_last_line_torn_inside_a_character_is_a_torn_line() {
    let t = tempfile::tempdir().unwrap();
    let (a, m) = (t.path().join("a"), t.path().join("m"));
    ok(&train(&a, "0..2", &[]));
    let runs = a.join("runs.jsonl");
    let whole = std::fs::read(&runs).unwrap();
    // A third record whose adapter name is not ASCII, cut inside its "é".
    let first = lines(&runs)[0]
        .replace("\"seed\":0", "\"seed\":2")
        .replacen("\"adapter\":\"", "\"adapter\":\"é", 1);
    let cut = first.find('é').unwrap() + 1;
    let mut torn = whole.clone();
    torn.extend_from_slice(&first.as_bytes()[..cut]);
    std::fs::write(&runs, &torn).unwrap();
    assert_eq!(table_runs(&a), vec![2]);
    ok(&standup(&["merge", s(&a), "--out", s(&m), "--quiet"]));
    assert_eq!(lines(&m.join("runs.jsonl")).len(), 2);
    let o = train(&a, "0..3", &["--resume"]);
    ok(&o);
    let now = std::fs::read(&runs).unwrap();
    assert_eq!(&now[..whole.len()], &whole[..], "the whole lines are kept");
    assert_eq!(
        lines(&runs).len(),
        3,
        "the torn line is cut and its run recorded"
    );
    // Bytes that are not UTF-8 inside the file are an error naming the line.
    let mut bad = whole[..whole.len() - 1].to_vec();
    bad.extend_from_slice(b"\xff\n");
    bad.extend_from_slice(&whole);
    std::fs::write(&runs, &bad).unwrap();
    refused(&standup(&["table", s(&a)]), &[s(&runs), "line 2"]);
}

// Progress output never costs a run.
#[test]
fn a_closed_or_full_stderr_costs_no_run() {
    let t = tempfile::tempdir().unwrap();
    // stderr a pipe whose reader is gone.
    let a = t.path().join("a");
    let mut c = command(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "0..4",
        "--trials",
        "20",
        "--backend",
        "cpu",
        "--out",
        s(&a),
    ]);
    let mut child = c
        .stderr(Stdio::piped())
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    drop(child.stderr.take());
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    assert_eq!(
        standup::results::read_records(&a.join("runs.jsonl"))
            .unwrap()
            .len(),
        4
    );
    // stderr a full device, for train, merge and plot.
    let full = || {
        Stdio::from(
            std::fs::OpenOptions::new()
                .write(true)
                .open("/dev/full")
                .unwrap(),
        )
    };
    let b = t.path().join("b");
    let o = command(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "0..4",
        "--trials",
        "20",
        "--backend",
        "cpu",
        "--out",
        s(&b),
    ])
    .stderr(full())
    .output()
    .unwrap();
    assert!(o.status.success(), "{:?}", o.status);
    assert_eq!(
        standup::results::read_records(&b.join("runs.jsonl"))
            .unwrap()
            .len(),
        4
    );
    let m = t.path().join("m");
    let o = command(&["merge", s(&a), s(&b), "--out", s(&m)])
        .stderr(full())
        .output()
        .unwrap();
    assert!(o.status.success(), "{:?}", o.status);
    assert_eq!(lines(&m.join("runs.jsonl")).len(), 4);
    let o = command(&["plot", s(&a)]).stderr(full()).output().unwrap();
    assert!(o.status.success(), "{:?}", o.status);
    // A refusal keeps its exit code when its message cannot be written.
    let o = command(&["table", s(&t.path().join("none"))])
        .stderr(full())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

/// FNV-1a 64, the policy file's checksum.
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// A trained directory with one saved policy: (directory, run id).
fn saved_policy(t: &Path) -> (PathBuf, String) {
    let dir = t.join("p");
    ok(&standup(&[
        "train",
        "--task",
        "pendulum",
        "--seeds",
        "1",
        "--trials",
        "1",
        "--backend",
        "cpu",
        "--quiet",
        "--save-policies",
        "--out",
        s(&dir),
    ]));
    let id = standup::results::read_records(&dir.join("runs.jsonl")).unwrap()[0]
        .run_id
        .clone();
    (dir, id)
}

// Sizes in a policy header that would wrap are refused, not trusted.
#[test]
fn a_policy_whose_sizes_wrap_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let (dir, id) = saved_policy(t.path());
    let path = standup::policy::policy_path(&dir, &id);
    let bytes = std::fs::read(&path).unwrap();
    let hlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let mut header: serde_json::Value = serde_json::from_slice(&bytes[16..16 + hlen]).unwrap();
    // units = dim = 2^31, no outputs: units · (2 · dim) · 4 bytes is 2^65, 0 when wrapped.
    header["networks"]
        .as_array_mut()
        .unwrap()
        .push(serde_json::json!({
            "name": "crafted", "dim": 1u64 << 31, "n_out": 0, "periodic": 0, "units": 1u64 << 31,
        }));
    let header = serde_json::to_vec(&header).unwrap();
    let mut crafted = bytes[..12].to_vec();
    crafted.extend_from_slice(&(header.len() as u32).to_le_bytes());
    crafted.extend_from_slice(&header);
    crafted.extend_from_slice(&bytes[16 + hlen..bytes.len() - 8]);
    let sum = fnv1a64(&crafted);
    crafted.extend_from_slice(&sum.to_le_bytes());
    std::fs::write(&path, &crafted).unwrap();
    let name = path.display().to_string();
    refused(
        &standup(&["replay", s(&dir), "--run", &id]),
        &[&name, "damaged"],
    );
    refused(&standup(&["evaluate", s(&dir)]), &[&name, "damaged"]);
    let err = standup::Policy::read(&path).unwrap_err();
    assert_eq!(err.exit_code(), 2, "{err}");
}

// Bench refuses a population that cannot fit, as train does.
#[test]
fn bench_refuses_a_population_larger_than_memory() {
    // Ten million plain learners take over a terabyte.
    if standup::sweep::available_memory().is_some_and(|m| m < 10_000_000 * 100_000) {
        for mode in ["plain", "hierarchical"] {
            let o = standup(&[
                "bench",
                "--mode",
                mode,
                "--learners",
                "10000000",
                "--backend",
                "cpu",
            ]);
            refused(&o, &["--learners 10000000", "GiB", "free"]);
        }
    }
    if standup::sweep::available_memory().is_some() {
        let o = standup(&[
            "bench",
            "--mode",
            "physics",
            "--learners",
            "4000000000000",
            "--backend",
            "cpu",
        ]);
        refused(&o, &["--learners 4000000000000"]);
    }
}

// Every control step has a lower bound.
#[test]
fn a_control_step_below_its_bound_is_refused() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    let c = command(&train_args(&out, "1", &["--set", "learner.dt=1e-38"]));
    let o = within(c);
    refused(&o, &["learner.dt = 1e-38", "at least"]);
    // A trial too long for its clock (dt stops adding to an f32 time) is refused too.
    let c = command(&train_args(
        &out,
        "1",
        &[
            "--set",
            "learner.dt=1e-4",
            "--set",
            "pendulum.trial_seconds=1e6",
        ],
    ));
    let o = within(c);
    refused(
        &o,
        &["pendulum.trial_seconds = 1e6", "control steps per trial"],
    );
    let c = command(&[
        "train",
        "--task",
        "plain",
        "--seeds",
        "1",
        "--trials",
        "1",
        "--backend",
        "cpu",
        "--quiet",
        "--set",
        "plain.trial_seconds=1e30",
        "--out",
        s(&out),
    ]);
    let o = within(c);
    refused(&o, &["plain.trial_seconds = 1e30"]);
    assert!(!out.join("runs.jsonl").exists());
    let sweep = t.path().join("s.toml");
    std::fs::write(
        &sweep,
        "task = \"pendulum\"\nseeds = 1\n[sweep.learner]\ndt = [0.01, 1e-7]\n",
    )
    .unwrap();
    refused(
        &standup(&["sweep", s(&sweep), "--dry-run"]),
        &["learner.dt"],
    );
}

// A FIFO or a link is written through, never replaced.
#[test]
fn outputs_write_through_fifos_and_links() {
    use std::os::unix::fs::FileTypeExt;
    let t = tempfile::tempdir().unwrap();
    let (dir, id) = saved_policy(t.path());
    let fifo = t.path().join("fifo.csv");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
    };
    ok(&standup(&[
        "replay",
        s(&dir),
        "--run",
        &id,
        "--csv",
        s(&fifo),
    ]));
    let csv = reader.join().unwrap();
    assert!(csv.starts_with("t,theta,omega,u,subtask\n"), "{csv}");
    let kind = std::fs::symlink_metadata(&fifo).unwrap().file_type();
    assert!(kind.is_fifo(), "the FIFO is still one");
    // A reader that stops early (`head -c 16`) ends the command quietly, as a closed stdout
    // does: the CSV (about 70 kB) is more than the pipe holds, so the write meets the
    // closed end whenever the reader leaves.
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || {
            let mut head = [0u8; 16];
            std::io::Read::read_exact(&mut std::fs::File::open(fifo).unwrap(), &mut head).unwrap();
            head
        })
    };
    let o = standup(&["replay", s(&dir), "--run", &id, "--csv", s(&fifo)]);
    ok(&o);
    assert_eq!(&reader.join().unwrap(), b"t,theta,omega,u,");
    assert!(!stderr(&o).contains("Broken pipe"), "{}", stderr(&o));
    assert!(csv.len() > 65_536, "{} bytes", csv.len());
    // A link to a file: the file is written, the link stays.
    let target = t.path().join("target.svg");
    std::fs::write(&target, "old").unwrap();
    let link = t.path().join("link.svg");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    ok(&standup(&[
        "replay",
        s(&dir),
        "--run",
        &id,
        "--animate",
        s(&link),
        "--svg",
        s(&link),
    ]));
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::read_to_string(&target)
        .unwrap()
        .starts_with("<svg"));
    // A link to nothing is refused, naming it, and stays.
    let dangling = t.path().join("dangling.csv");
    std::os::unix::fs::symlink(t.path().join("nowhere"), &dangling).unwrap();
    refused(
        &standup(&["replay", s(&dir), "--run", &id, "--csv", s(&dangling)]),
        &[s(&dangling), "does not exist"],
    );
    assert!(std::fs::symlink_metadata(&dangling)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(!t.path().join("nowhere").exists());
}

// A lock that is a link is refused; its target is not written.
#[test]
fn a_lock_that_is_a_link_is_refused_and_its_target_kept() {
    let t = tempfile::tempdir().unwrap();
    let victim = t.path().join("victim");
    std::fs::write(&victim, "precious\n").unwrap();
    let out = t.path().join("o");
    std::fs::create_dir_all(&out).unwrap();
    std::os::unix::fs::symlink(&victim, out.join(".lock")).unwrap();
    refused(
        &train(&out, "1", &[]),
        &[s(&out.join(".lock")), "not a plain file"],
    );
    let shard = t.path().join("shard");
    std::fs::create_dir_all(&shard).unwrap();
    std::fs::write(shard.join("runs.jsonl"), "").unwrap();
    refused(
        &standup(&["merge", s(&shard), "--out", s(&out)]),
        &[s(&out.join(".lock"))],
    );
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious\n");
    assert!(!out.join("runs.jsonl").exists());
}

// No temporary directory is made where there is none.
#[test]
fn a_missing_temporary_directory_is_not_made() {
    let t = tempfile::tempdir().unwrap();
    let missing = t.path().join("none");
    let o = command(&["config", "pendulum"])
        .env_remove("XDG_RUNTIME_DIR")
        .env("TMPDIR", missing.join("deeper"))
        .output()
        .unwrap();
    ok(&o);
    assert!(!missing.exists(), "TMPDIR was made");
}

/// A file at `path`, last written `age` ago.
fn aged_file(path: &Path, age: Duration) {
    std::fs::write(path, vec![0u8; 1024]).unwrap();
    let f = std::fs::OpenOptions::new().write(true).open(path).unwrap();
    f.set_modified(std::time::SystemTime::now() - age).unwrap();
}

// Temporaries of writers killed mid-write are removed by the next writer.
#[test]
fn temporaries_of_killed_writers_are_removed() {
    let t = tempfile::tempdir().unwrap();
    let (dir, _) = saved_policy(t.path());
    let m = t.path().join("m");
    std::fs::create_dir_all(&m).unwrap();
    // No process has a pid this large.
    let dead = 4_000_000_000u32;
    let old = Duration::from_secs(3600);
    let stale_merge = m.join(format!(".runs.jsonl.{dead}.Ab12Cd.tmp"));
    let stale_policy = dir
        .join("policies")
        .join(format!(".x.policy.{dead}.Zz09yY.tmp"));
    let live = m.join(format!(".table.md.{}.Qq11Ww.tmp", std::process::id()));
    let fresh = m.join(format!(".table.md.{dead}.Ee22Rr.tmp"));
    let other = m.join(".notes.tmp");
    aged_file(&stale_merge, old);
    aged_file(&stale_policy, old);
    aged_file(&live, old);
    aged_file(&fresh, Duration::ZERO);
    aged_file(&other, old);
    ok(&standup(&["merge", s(&dir), "--out", s(&m), "--quiet"]));
    assert!(
        !stale_merge.exists(),
        "a killed merge's temporary is removed"
    );
    assert!(live.exists(), "a live writer's temporary is kept");
    assert!(fresh.exists(), "a temporary written a moment ago is kept");
    assert!(other.exists(), "a file of another name is kept");
    ok(&standup(&[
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
        "--resume",
        "--out",
        s(&dir),
    ]));
    assert!(
        !stale_policy.exists(),
        "a killed policy write's temporary is removed"
    );
}

// Output paths are checked before training.
#[test]
fn save_policies_into_a_file_is_refused_before_training() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("o");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("policies"), "mine\n").unwrap();
    let o = train(&out, "0..2", &["--save-policies"]);
    refused(&o, &[s(&out.join("policies")), "not a directory"]);
    assert!(!out.join("runs.jsonl").exists(), "nothing trained");
    assert_eq!(
        std::fs::read_to_string(out.join("policies")).unwrap(),
        "mine\n"
    );
}

// A huge seed range stays a range, and a long list is checked in linear time.
#[test]
fn huge_seed_lists_are_refused_at_once() {
    let t = tempfile::tempdir().unwrap();
    // Ten million plain learners take over a terabyte: refused where that does not fit,
    // naming the range as given (made a list of ten million seeds, its pairwise check took
    // hours, and the message quoted them all).
    if standup::sweep::available_memory().is_some_and(|m| m < 10_000_000 * 100_000) {
        let out = t.path().join("r");
        let o = within(command(&[
            "reproduce",
            "--seeds",
            "0..10000000",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            s(&out),
        ]));
        refused(&o, &["--seeds 0..10000000", "10000000 learners"]);
        assert!(stderr(&o).len() < 400, "{} bytes", stderr(&o).len());
        assert!(!out.join("plain").join("runs.jsonl").exists());
    }
    // Five million seeds with one repeated at the end: a pairwise check takes hours, a
    // linear one a moment. The message names the seed and quotes the list's start only.
    let mut list: String = (0..5_000_000u32)
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    list.push_str(",4999999");
    let err = call_within(move || standup::config::parse_seeds(&list).map_err(|e| e.to_string()))
        .unwrap_err();
    assert!(err.contains("seed 4999999 appears twice"), "{err}");
    assert!(err.starts_with("--seeds 0,1,2,3,"), "{err}");
    assert!(err.len() < 400, "{} bytes", err.len());
    // The same list without the repeat is five million seeds, in order.
    let list: String = (0..5_000_000u32)
        .map(|v| v.to_string())
        .collect::<Vec<_>>()
        .join(",");
    let seeds = call_within(move || standup::config::parse_seeds(&list).unwrap());
    assert_eq!(seeds.len(), 5_000_000);
    assert!(seeds.iter().enumerate().all(|(i, &v)| v == i as u32));
}

// The curve of many groups takes time linear in the records.
#[test]
fn table_curve_is_linear_in_the_records() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("d");
    std::fs::create_dir_all(&dir).unwrap();
    // 20,000 runs in 10,000 configurations, 2 runs each: grouping each record once takes a
    // second; serialising every record once per group took hours.
    let params: Vec<String> = (0..100).map(|i| format!("{}", 0.1 + i as f64)).collect();
    let groups = 10_000u32;
    let mut text = String::new();
    for c in 0..groups {
        let hash = format!("{c:016x}");
        for seed in 0..2u32 {
            let extra = if c % 3 == 0 {
                format!(",\"x_t\":{c}")
            } else {
                String::new()
            };
            let mut line = record_line(&hash, seed, &params, "1.0", &extra);
            // Seed 0 succeeds at trial 1 + c % 4; seed 1 never does (a budget of 5 trials).
            if seed == 0 {
                line = line.replace(
                    "\"success\":false,\"trials_to_success\":null",
                    &format!("\"success\":true,\"trials_to_success\":{}", 1 + c % 4),
                );
            }
            text.push_str(&line);
            text.push('\n');
        }
    }
    std::fs::write(dir.join("runs.jsonl"), text).unwrap();
    let o = within(command(&["table", s(&dir), "--curve"]));
    ok(&o);
    let out = String::from_utf8(o.stdout).unwrap();
    let mut rows = out.lines();
    assert_eq!(
        rows.next(),
        Some("task,config_hash,trial,fraction_succeeded")
    );
    // Each group: its start, the rise to one half, and the close at the budget.
    let rows: Vec<&str> = rows.collect();
    assert_eq!(rows.len(), 3 * groups as usize);
    for c in [0u32, 3, 4_998, groups - 1] {
        let g = format!("pendulum,{c:016x}");
        let mine: Vec<&str> = rows.iter().copied().filter(|r| r.starts_with(&g)).collect();
        assert_eq!(
            mine,
            vec![
                format!("{g},0,0"),
                format!("{g},{},0.500000", 1 + c % 4),
                format!("{g},5,0.500000"),
            ],
            "group {c}"
        );
    }
}

// A key given as two axes is refused, naming both.
#[test]
fn a_sweep_key_given_twice_is_refused_naming_both() {
    let t = tempfile::tempdir().unwrap();
    let f = t.path().join("s.toml");
    std::fs::write(
        &f,
        "task = \"pendulum\"\nseeds = 1\n[sweep.learner]\neta_v = [1.0]\n[sweep]\n\
         \"learner.eta_v\" = [2.0]\n",
    )
    .unwrap();
    let words = [
        "learner.eta_v",
        "[sweep.learner] eta_v",
        "[sweep] \"learner.eta_v\"",
    ];
    refused(&standup(&["sweep", s(&f), "--dry-run"]), &words);
    let out = t.path().join("o");
    refused(&standup(&["sweep", s(&f), "--out", s(&out)]), &words);
    assert!(!out.exists());
    std::fs::write(
        &f,
        "task = \"pendulum\"\nseeds = 1\n[base.learner]\neta_v = 1.0\n[base]\n\
         \"learner.eta_v\" = 2.0\n",
    )
    .unwrap();
    refused(
        &standup(&["sweep", s(&f), "--dry-run"]),
        &["base key `learner.eta_v`", "[base.learner] eta_v"],
    );
}
