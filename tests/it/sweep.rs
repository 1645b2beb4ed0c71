//! Sweeps: expansion, shards and their merge, crash safety and resume, bad sweep files.
//! Every run is the pendulum task with a 30-trial budget (`examples/sweeps/pendulum.toml`:
//! two values of learner.eta_v × 8 seeds).

use standup::report::key_value;
use standup::results::{self, read_records, RunRecord};
use standup::sweep::{Plan, Shard};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

const EXAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/sweeps/pendulum.toml");
const TRIALS: &str = "30";
const RUNS: usize = 16;

fn standup(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_standup"));
    c.args(args)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .env_remove("SLURM_ARRAY_TASK_MIN")
        .env_remove("SLURM_ARRAY_TASK_STEP");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run standup")
}

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "exit {:?}\nstderr: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// `standup sweep EXAMPLE --out OUT` on the CPU with the tests' budget, then `extra`.
fn sweep_args<'a>(out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "sweep",
        EXAMPLE,
        "--out",
        out.to_str().unwrap(),
        "--trials",
        TRIALS,
        "--backend",
        "cpu",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    args
}

fn sweep_into(out: &Path, extra: &[&str], env: &[(&str, &str)]) {
    ok(&standup(&sweep_args(out, extra), env));
}

/// Tables that must agree byte for byte: one row per run, and one per swept value.
fn tables(dir: &Path) -> Vec<String> {
    let d = dir.to_str().unwrap();
    [
        vec!["table", d, "--format", "csv", "--no-wall"],
        vec![
            "table",
            d,
            "--format",
            "csv",
            "--no-wall",
            "--group-by",
            "learner.eta_v,seed",
        ],
        vec!["table", d, "--no-wall", "--group-by", "learner.eta_v"],
    ]
    .iter()
    .map(|a| ok(&standup(a, &[])))
    .collect()
}

/// A record without the fields that say where and how fast it ran.
fn strip(r: &RunRecord) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap();
    v["wall_seconds"] = serde_json::Value::Null;
    v["adapter"] = serde_json::Value::Null;
    v
}

/// The whole example sweep, in one population, run once for all tests.
fn baseline() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("all");
        sweep_into(&out, &[], &[]);
        (t, out)
    })
    .1
}

fn lines(path: &Path) -> usize {
    std::fs::read(path)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
}

#[test]
fn expansion_is_deterministic_with_stable_ids_and_shards_partition_it() {
    let t = tempfile::tempdir().unwrap();
    let file = t.path().join("s.toml");
    std::fs::write(
        &file,
        r#"
task = "pendulum"
seeds = 3
[sweep.learner]
sigma0 = { linear = [0.5, 1.5], count = 3 }
eta_a = { log = [1.0, 100.0], count = 3 }
tau_n = { uniform = [0.1, 1.0], count = 2, seed = 7 }
[sweep.pendulum]
mass = [1.0, 1.5]
"#,
    )
    .unwrap();
    let plan = Plan::load(&file, &[]).unwrap();
    assert_eq!(plan.configs.len(), 3 * 3 * 2 * 2);
    let axis = |k: &str| {
        plan.axes
            .iter()
            .find(|a| a.key == k)
            .unwrap()
            .values
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect::<Vec<f64>>()
    };
    assert_eq!(axis("learner.sigma0"), vec![0.5, 1.0, 1.5]);
    let eta_a = axis("learner.eta_a");
    assert_eq!((eta_a[0], eta_a[2]), (1.0, 100.0));
    assert!((eta_a[1] - 10.0).abs() < 1e-9, "{eta_a:?}");
    let tau_n = axis("learner.tau_n");
    assert!(tau_n.iter().all(|&v| (0.1..1.0).contains(&v)) && tau_n[0] != tau_n[1]);
    // The same file expands to the same list; another seed draws other samples.
    let again = Plan::load(&file, &[]).unwrap();
    assert_eq!(plan.runs(), again.runs());
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("seed = 7", "seed = 8");
    std::fs::write(&file, text).unwrap();
    assert_ne!(axis("learner.tau_n"), {
        let p = Plan::load(&file, &[]).unwrap();
        p.axes[2]
            .values
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect::<Vec<f64>>()
    });
    // Run ids are train's: task, hash of the full params, seed; all distinct.
    let runs = plan.runs();
    assert_eq!(runs.len(), 36 * 3);
    let ids: HashSet<&str> = runs.iter().map(|r| r.run_id.as_str()).collect();
    assert_eq!(ids.len(), runs.len());
    for r in &runs {
        let c = &plan.configs[r.config];
        assert_eq!(c.hash, results::config_hash(&c.params));
        assert_eq!(r.run_id, results::run_id("pendulum", &c.hash, r.seed));
        let mass = c.params["pendulum"]["mass"].as_f64().unwrap();
        let want = c.values.iter().find(|(k, _)| k == "pendulum.mass").unwrap();
        assert_eq!(mass, want.1.as_float().unwrap());
    }
    // Shards partition the list.
    let mut seen = Vec::new();
    for i in 0..5 {
        seen.extend(plan.shard_runs(Shard { index: i, count: 5 }));
    }
    seen.sort_by(|a, b| a.run_id.cmp(&b.run_id));
    let mut all = runs.clone();
    all.sort_by(|a, b| a.run_id.cmp(&b.run_id));
    assert_eq!(seen, all);
    // Populations: one per pendulum mass (its runs flow through max_learners slots),
    // covering every run in order.
    let pops = plan.populations(&runs);
    assert!(pops.iter().all(|p| !p.is_empty()));
    for p in &pops {
        let keys: HashSet<&str> = p
            .iter()
            .map(|r| plan.configs[r.config].population_key.as_str())
            .collect();
        assert_eq!(keys.len(), 1);
    }
    assert_eq!(pops.iter().map(Vec::len).sum::<usize>(), runs.len());
    // 54 runs per mass.
    assert_eq!(pops.len(), 2);
    assert!(pops.iter().all(|p| p.len() == 54));
}

#[test]
fn merged_shards_equal_the_unsharded_sweep_and_train() {
    let all = baseline();
    let t = tempfile::tempdir().unwrap();
    let shard = |i: usize| t.path().join(format!("shard{i}"));
    sweep_into(&shard(0), &["--shard", "0/3"], &[]);
    sweep_into(&shard(1), &["--shard", "1/3"], &[]);
    // A Slurm array --array=1-3: task id 3 is the last shard.
    sweep_into(
        &shard(2),
        &[],
        &[
            ("SLURM_ARRAY_TASK_ID", "3"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ],
    );
    let sizes: Vec<usize> = (0..3)
        .map(|i| lines(&shard(i).join("runs.jsonl")))
        .collect();
    assert_eq!(sizes, vec![6, 5, 5]);
    let merged = t.path().join("merged");
    let merge = |extra: &[&Path]| {
        let mut args: Vec<String> = vec!["merge".into()];
        for i in 0..3 {
            args.push(shard(i).to_string_lossy().into());
        }
        args.extend(extra.iter().map(|p| p.to_string_lossy().into_owned()));
        args.extend([
            "--out".into(),
            merged.to_string_lossy().into(),
            "--quiet".into(),
        ]);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        ok(&standup(&a, &[]));
        std::fs::read(merged.join("runs.jsonl")).unwrap()
    };
    let first = merge(&[]);
    assert_eq!(tables(&merged), tables(all));
    // Idempotent: again, and with the output among the inputs.
    assert_eq!(merge(&[]), first);
    assert_eq!(merge(&[&merged]), first);
    let ids: HashSet<String> = read_records(&merged.join("runs.jsonl"))
        .unwrap()
        .into_iter()
        .map(|r| r.run_id)
        .collect();
    assert_eq!(ids.len(), RUNS);

    // train with the same settings gives the same run ids and records.
    let trained = t.path().join("train");
    ok(&standup(
        &[
            "train",
            "--task",
            "pendulum",
            "--seeds",
            "0..8",
            "--trials",
            TRIALS,
            "--set",
            "learner.eta_v=5",
            "--backend",
            "cpu",
            "--quiet",
            "--out",
            trained.to_str().unwrap(),
        ],
        &[],
    ));
    let mut from_train: Vec<serde_json::Value> = read_records(&trained.join("runs.jsonl"))
        .unwrap()
        .iter()
        .map(strip)
        .collect();
    let mut from_sweep: Vec<serde_json::Value> = read_records(&all.join("runs.jsonl"))
        .unwrap()
        .iter()
        .filter(|r| r.params["learner"]["eta_v"] == 5.0)
        .map(strip)
        .collect();
    let by_id = |v: &mut Vec<serde_json::Value>| {
        v.sort_by_key(|r| r["run_id"].as_str().unwrap().to_string())
    };
    by_id(&mut from_train);
    by_id(&mut from_sweep);
    assert_eq!(from_train.len(), 8);
    assert_eq!(from_train, from_sweep);

    // The success-by-trial curve keeps failures in the denominator up to the budget.
    let curve = ok(&standup(
        &[
            "table",
            all.to_str().unwrap(),
            "--curve",
            "--group-by",
            "learner.eta_v",
        ],
        &[],
    ));
    let records = read_records(&all.join("runs.jsonl")).unwrap();
    for v in ["1.0", "5.0"] {
        let last = curve
            .lines()
            .rfind(|l| l.starts_with(&format!("{v},")))
            .unwrap();
        let k = records
            .iter()
            .filter(|r| r.success && key_value(r, "learner.eta_v").as_deref() == Some(v))
            .count();
        assert_eq!(
            last,
            format!("{v},{TRIALS},{:.6}", k as f64 / 8.0),
            "{curve}"
        );
    }
}

#[test]
fn merge_refuses_a_run_with_two_contents_and_accepts_other_wall_times() {
    let all = baseline();
    let t = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(all.join("runs.jsonl")).unwrap();
    let rewrite = |name: &str, f: &dyn Fn(usize, &mut serde_json::Value)| {
        let dir = t.path().join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let mut out = String::new();
        for (i, line) in text.lines().enumerate() {
            let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
            f(i, &mut v);
            out.push_str(&v.to_string());
            out.push('\n');
        }
        std::fs::write(dir.join("runs.jsonl"), out).unwrap();
        dir
    };
    let slower = rewrite("slower", &|_, v| {
        v["wall_seconds"] = serde_json::json!(1234.5);
    });
    let out = t.path().join("m1");
    ok(&standup(
        &[
            "merge",
            all.to_str().unwrap(),
            slower.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &[],
    ));
    assert_eq!(lines(&out.join("runs.jsonl")), RUNS);

    let changed = rewrite("changed", &|i, v| {
        if i == 3 {
            v["trials"] = serde_json::json!(v["trials"].as_u64().unwrap() + 1);
        }
    });
    let bad_id = serde_json::from_str::<serde_json::Value>(text.lines().nth(3).unwrap()).unwrap()
        ["run_id"]
        .as_str()
        .unwrap()
        .to_string();
    let out = t.path().join("m2");
    let o = standup(
        &[
            "merge",
            all.to_str().unwrap(),
            changed.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &[],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(&bad_id), "{err}");
    assert!(
        err.contains(&all.join("runs.jsonl").display().to_string()),
        "{err}"
    );
    assert!(
        err.contains(&changed.join("runs.jsonl").display().to_string()),
        "{err}"
    );
    assert!(err.contains("trials"), "{err}");
    assert!(!out.exists(), "nothing is written on a conflict");
}

#[test]
fn a_killed_sweep_resumes_without_losing_or_repeating_a_run() {
    let all = baseline();
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("killed");
    let runs = out.join("runs.jsonl");
    // One population of four slots, each refilled as its learner finishes: records arrive
    // over the whole run, so the kill lands between the first and the last.
    let mut child = Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(sweep_args(&out, &["--max-learners", "4"]))
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("SLURM_ARRAY_TASK_COUNT")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    loop {
        if lines(&runs) >= 1 {
            break;
        }
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the sweep ended ({status}) before writing a record");
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let before = std::fs::read(&runs).unwrap();
    let keep = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |i| i + 1);
    let done = before[..keep].to_vec();
    let n_done = lines(&runs);
    assert!(
        (1..RUNS).contains(&n_done),
        "killed after {n_done} of {RUNS} runs"
    );

    // Without --resume the directory is refused and left as it is.
    let o = standup(&sweep_args(&out, &[]), &[]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(&runs).unwrap(), before);

    sweep_into(&out, &["--resume", "--max-learners", "4"], &[]);
    let after = std::fs::read(&runs).unwrap();
    assert!(after.starts_with(&done), "a finished run was lost");
    let recs = read_records(&runs).unwrap();
    let ids: Vec<&str> = recs.iter().map(|r| r.run_id.as_str()).collect();
    let unique: HashSet<&str> = ids.iter().copied().collect();
    assert_eq!(ids.len(), unique.len(), "a run was recorded twice");
    let expected: HashSet<String> = read_records(&all.join("runs.jsonl"))
        .unwrap()
        .into_iter()
        .map(|r| r.run_id)
        .collect();
    assert_eq!(
        unique,
        expected.iter().map(String::as_str).collect::<HashSet<_>>()
    );
    assert_eq!(tables(&out), tables(all));
    // Resuming a finished sweep runs nothing and changes no record.
    sweep_into(&out, &["--resume"], &[]);
    assert_eq!(std::fs::read(&runs).unwrap(), after);
}

#[test]
fn bad_sweep_files_are_refused_with_exit_2_and_nothing_written() {
    let t = tempfile::tempdir().unwrap();
    let good = "task = \"pendulum\"\nseeds = 2\n[sweep.learner]\neta_v = [1.0, 5.0]\n";
    // (what, file, extra flags, environment, what the message names)
    type Case<'a> = (
        &'a str,
        &'a str,
        &'a [&'a str],
        &'a [(&'a str, &'a str)],
        &'a [&'a str],
    );
    let cases: &[Case] = &[
        (
            "unknown key",
            "task = \"pendulum\"\n[sweep.learner]\neta_q = [1.0, 2.0]\n",
            &[],
            &[],
            &["learner.eta_q", "eta_v"],
        ),
        (
            // The robot tasks set v_fail; the allowed keys name it once.
            "unknown key of a robot task",
            "task = \"plain\"\n[sweep.learner]\neta_q = [1.0, 2.0]\n",
            &[],
            &[],
            &["learner.eta_q", "v1, v_fail, v_init"],
        ),
        (
            "unknown section",
            "task = \"pendulum\"\n[sweep.learnr]\neta_v = [1.0, 2.0]\n",
            &[],
            &[],
            &["learnr", "learner"],
        ),
        (
            "unknown top-level key",
            "task = \"pendulum\"\nseed = 3\n",
            &[],
            &[],
            &["`seed`", "seeds"],
        ),
        (
            "empty range",
            "task = \"pendulum\"\n[sweep.learner]\neta_v = { linear = [1.0, 5.0], count = 0 }\n",
            &[],
            &[],
            &["learner.eta_v", "empty range", "count"],
        ),
        (
            "range with equal ends",
            "task = \"pendulum\"\n[sweep.learner]\neta_v = { linear = [2.0, 2.0], count = 3 }\n",
            &[],
            &[],
            &["learner.eta_v", "empty range"],
        ),
        (
            "empty list",
            "task = \"pendulum\"\n[sweep.learner]\neta_v = []\n",
            &[],
            &[],
            &["learner.eta_v", "empty list"],
        ),
        (
            "log range through zero",
            "task = \"pendulum\"\n[sweep.learner]\neta_v = { log = [0.0, 10.0], count = 3 }\n",
            &[],
            &[],
            &["learner.eta_v", "zero", "> 0"],
        ),
        (
            "log range below zero",
            "task = \"pendulum\"\n[sweep.learner]\neta_a = { log_uniform = [-1.0, 10.0], count = 3, seed = 1 }\n",
            &[],
            &[],
            &["learner.eta_a", "zero"],
        ),
        (
            "samples without a seed",
            "task = \"pendulum\"\n[sweep.learner]\neta_v = { uniform = [1.0, 5.0], count = 3 }\n",
            &[],
            &[],
            &["learner.eta_v", "seed"],
        ),
        (
            "value out of range",
            "task = \"pendulum\"\n[sweep.learner]\neta_v = [1.0, -2.0]\n",
            &[],
            &[],
            &["learner.eta_v", "-2", "≥ 0"],
        ),
        (
            "shard index out of range",
            good,
            &["--shard", "3/3"],
            &[],
            &["--shard 3/3", "0..3"],
        ),
        (
            "Slurm task out of range",
            good,
            &[],
            &[("SLURM_ARRAY_TASK_ID", "5"), ("SLURM_ARRAY_TASK_COUNT", "3")],
            &["SLURM_ARRAY_TASK_ID=5", "0..3"],
        ),
    ];
    for (i, (what, text, extra, env, needles)) in cases.iter().enumerate() {
        let file = t.path().join(format!("case{i}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = t.path().join(format!("out{i}"));
        let mut args = vec![
            "sweep",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            "cpu",
        ];
        args.extend_from_slice(extra);
        let o = standup(&args, env);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{what}: one message: {err}");
        for n in *needles {
            assert!(err.contains(n), "{what}: `{n}` not in: {err}");
        }
        assert!(!out.exists(), "{what}: {} was created", out.display());
    }
}

#[test]
fn dry_run_prints_the_plan_and_memory_and_writes_nothing() {
    let t = tempfile::tempdir().unwrap();
    let out = t.path().join("never");
    let text = ok(&standup(
        &[
            "sweep",
            EXAMPLE,
            "--dry-run",
            "--out",
            out.to_str().unwrap(),
            "--max-learners",
            "5",
            "--backend",
            "cpu",
        ],
        &[],
    ));
    assert!(
        text.contains("2 configurations × 8 seeds = 16 learner-runs"),
        "{text}"
    );
    assert!(
        text.contains("16 learner-runs in 1 populations, each through at most 5 learner slots"),
        "{text}"
    );
    let host: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("memory per learner: host "))
        .and_then(|l| l.split(' ').next())
        .unwrap()
        .parse()
        .unwrap();
    // Two 225-unit networks on two inputs, with traces: at least 225 × 2 × 4 × 4 bytes.
    assert!(host > 7_000, "{text}");
    assert!(
        text.contains("largest population in 24 GiB of RAM"),
        "{text}"
    );
    assert!(!out.exists());
}

/// Every sweep file shipped in `examples/sweeps/` loads and expands (each configuration
/// passes the same checks as `train --config`), so the README's examples cannot rot.
#[test]
fn the_example_sweep_files_all_expand() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/sweeps");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let plan = Plan::load(&path, &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            !plan.configs.is_empty() && !plan.seeds.is_empty(),
            "{}",
            path.display()
        );
        n += 1;
    }
    assert!(n >= 4, "{n} sweep files found");
}

/// The GPU population cap: the binding cap (wgpu's 2 GiB − 1 on Vulkan and DX12, whatever the
/// driver reports) bounds the learners per binding, and a population is split into as many
/// bindings per buffer as it needs, so the device's memory bounds the population; `--dry-run`
/// prints both for a plain population: about 19,000 learners per binding, about 630,000 in
/// 80 GB.
#[test]
fn the_gpu_population_cap_is_the_device_memory_not_one_binding() {
    use standup::gpu::{chunks_of, learners_per_chunk, MAX_BINDING_BYTES};
    assert_eq!(MAX_BINDING_BYTES, (1 << 31) - 1);
    // The largest buffer per learner decides; a learner never straddles two bindings.
    assert_eq!(learners_per_chunk([100, 1000], 10_999, 65535), 10);
    assert_eq!(learners_per_chunk([100, 1000], 10_999, 3), 9);
    assert_eq!(learners_per_chunk([100, 1000], 999, 65535), 0);
    assert_eq!(chunks_of(11, 4), 3);
    assert_eq!(chunks_of(0, 4), 1);
    assert_eq!(chunks_of(5, 0), 0);
    let t = tempfile::tempdir().unwrap();
    let sweep = t.path().join("plain.toml");
    std::fs::write(
        &sweep,
        "task = \"plain\"\nseeds = \"0..2\"\n\n[sweep.learner]\neta_v = [1.0]\n",
    )
    .unwrap();
    let text = ok(&standup(
        &[
            "sweep",
            sweep.to_str().unwrap(),
            "--dry-run",
            "--backend",
            "cpu",
        ],
        &[],
    ));
    // "memory per learner: host H bytes (CPU backend); GPU T bytes (nets N, scratch S, ...)"
    let line = text
        .lines()
        .find(|l| l.starts_with("memory per learner:"))
        .unwrap();
    let buffers: Vec<u64> = line
        .split_once('(')
        .and_then(|(_, r)| r.rsplit_once('(').map(|(_, b)| b))
        .unwrap()
        .trim_end_matches(')')
        .split(", ")
        .map(|nb| nb.split(' ').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(buffers.len(), 6, "{line}");
    let total: u64 = buffers.iter().sum();
    // The read-back buffer (counters and events) is bound by the same limit.
    let read_back = buffers[3] + buffers[4];
    let per_binding = learners_per_chunk(
        buffers.iter().copied().chain([read_back]),
        MAX_BINDING_BYTES,
        65535,
    );
    assert!(
        (18_000..20_000).contains(&per_binding),
        "{per_binding}: {line}"
    );
    let want = 80_000_000_000 / total;
    assert!((600_000..700_000).contains(&want), "{want}: {line}");
    let cap = text
        .lines()
        .find(|l| l.starts_with("largest population on any Vulkan or DX12 GPU"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(cap.contains("2147483647 bytes per binding"), "{cap}");
    assert!(
        cap.contains(&format!("{per_binding} learners per binding")),
        "{cap}"
    );
    assert!(cap.ends_with(&format!(": {want} learners")), "{cap}");
    let split = text
        .lines()
        .find(|l| l.starts_with("on a Vulkan or DX12 GPU"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(
        split.ends_with(&format!(
            "{per_binding} learners per binding, so 1 binding per buffer"
        )),
        "{split}"
    );
    let bytes = text
        .lines()
        .find(|l| l.starts_with("GPU memory of the largest population here (2 learners): "))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(bytes.contains(&format!(": {} bytes", 2 * total)), "{bytes}");
    assert!(!text.contains("4 GiB bindings"), "{text}");
}
