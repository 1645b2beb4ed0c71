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
        "--allow-software-adapter",
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(&args)
        .output()
        .expect("run standup")
}

/// Whether the adapter is a software one (lavapipe in CI), on which the GPU's f32 arithmetic
/// follows the CPU's closely enough for learning runs to agree run by run; false without one.
fn software() -> bool {
    standup::gpu::GpuContext::new().is_ok_and(|c| standup::train::is_software(&c.info))
}

/// Runs on two backends that parted agree as samples: successes within overlapping Wilson
/// 95 % intervals, and the mean simulated seconds per trial within three standard errors of
/// the difference plus 0.5 s (n = the runs, 6 here).
fn samples_agree(a: &[RunRecord], b: &[RunRecord]) {
    use standup::report::wilson;
    let ok = |r: &[RunRecord]| wilson(r.iter().filter(|r| r.success).count(), r.len());
    let (wa, wb) = (ok(a), ok(b));
    assert!(wa.0 <= wb.1 && wb.0 <= wa.1, "successes {wa:?} vs {wb:?}");
    let per_trial = |r: &[RunRecord]| -> Vec<f64> {
        r.iter()
            .map(|r| r.sim_seconds / r.trials.max(1) as f64)
            .collect()
    };
    let (pa, pb) = (per_trial(a), per_trial(b));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let var = |v: &[f64]| {
        let m = mean(v);
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)
    };
    let se = ((var(&pa) + var(&pb)) / pa.len() as f64).sqrt();
    assert!(
        (mean(&pa) - mean(&pb)).abs() <= 3.0 * se + 0.5,
        "seconds per trial {} vs {} (se {se})",
        mean(&pa),
        mean(&pb)
    );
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
    }
    if !software() {
        // On hardware the runs part within the first trial (learning amplifies the GPU's
        // approximate exp, sin and cos); compare the six runs as samples.
        samples_agree(&gr, &cr);
        return gr.into_iter().zip(cr).collect();
    }
    for (a, b) in gr.iter().zip(&cr) {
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
    // Perturbed training starts and the per-step trace are the CPU backend's only; `gpu`
    // refuses them before it looks for an adapter, naming what to use instead.
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&str, Vec<&str>, &str); 2] = [
        (
            "plain",
            vec!["--set", "robot.train_perturb=3deg"],
            "robot.train_perturb",
        ),
        ("pendulum", vec!["--trace", "0"], "--trace"),
    ];
    for (i, (task, extra, names)) in cases.iter().enumerate() {
        let dir = tmp.path().join(format!("x{i}"));
        let o = train_task(&dir, task, "gpu", extra);
        assert_eq!(o.status.code(), Some(2), "{task}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(names), "{task}: {err}");
        assert!(err.contains("use --backend cpu or --backend auto"), "{err}");
        assert!(
            !dir.join("runs.jsonl").exists(),
            "{task}: nothing is written"
        );
    }
}

#[test]
fn gpu_backend_imitates_successful_trials_as_the_cpu_does() {
    // A pendulum whose every trial succeeds (any angle counts as upright): after every trial
    // the actor is moved towards the commands it executed, on both backends. Trials of 1 s:
    // self-imitation runs a trial's record in one step, and two passes over a 2-s record
    // come close to lavapipe's loop limit (docs/performance.md).
    let sets = |imitate: &str| {
        vec![
            "--set".to_string(),
            "learner.basis=adaptive".into(),
            "--set".into(),
            "pendulum.upright=4".into(),
            "--set".into(),
            "pendulum.hold_seconds=0.1".into(),
            "--set".into(),
            "pendulum.trial_seconds=1".into(),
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
    let hardware = !software();
    let mut changed = 0;
    for ((a, b), z) in g.iter().zip(&c).zip(&off) {
        assert_eq!(a.backend, "gpu");
        // Every trial succeeds by construction, on any adapter.
        assert_eq!((a.trials, b.trials), (4, 4));
        assert_eq!(a.trials_to_success, Some(1));
        changed += (b.units != z.units || b.sim_seconds != z.sim_seconds) as u32;
        if hardware {
            continue;
        }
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
    }
    if hardware {
        // On hardware the runs part; the six runs' unit counts and trial lengths as samples.
        samples_agree(&g, &c);
    }
    assert!(
        changed >= 2,
        "imitation changes what the runs do ({changed} of 6)"
    );
}

#[test]
fn a_gpu_population_hands_its_last_learners_to_the_cpu_backend() {
    // --gpu-tail 6: the learners still running after the first call (about one trial's
    // steps; 16 trials take several) move to the CPU backend and finish there, with the
    // results the CPU backend gives alone (within the backends' agreement).
    let tmp = tempfile::tempdir().unwrap();
    let run = |name: &str, backend: &str, tail: &str| {
        let dir = tmp.path().join(name);
        let o = Command::new(env!("CARGO_BIN_EXE_standup"))
            .args([
                "train",
                "--task",
                "plain",
                "--learners",
                "6",
                "--trials",
                "16",
            ])
            .args(["--quiet", "--backend", backend, "--gpu-tail", tail])
            .args(["--allow-software-adapter", "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut r = read_records(&dir.join("runs.jsonl")).unwrap();
        r.sort_by_key(|r| r.seed);
        r
    };
    let (tail, none, cpu) = (
        run("t", "gpu", "6"),
        run("n", "gpu", "0"),
        run("c", "cpu", "6"),
    );
    let mut moved = 0;
    for (g, c) in tail.iter().zip(&cpu) {
        if let Some(at) = g.cpu_tail_from_trial {
            assert!(
                at < g.trials,
                "seed {}: from trial {at} of {}",
                g.seed,
                g.trials
            );
            moved += 1;
        }
        assert_eq!(g.backend, "gpu");
        assert_eq!(c.cpu_tail_from_trial, None);
        assert_eq!(
            (g.trials, &g.outcome),
            (c.trials, &c.outcome),
            "seed {}",
            g.seed
        );
        // As in `trains_alike`: trial lengths agree to well within a control step per trial.
        assert!(
            (g.sim_seconds - c.sim_seconds).abs() <= 0.05 * c.sim_seconds + 0.05,
            "seed {}: {} vs {} simulated seconds",
            g.seed,
            g.sim_seconds,
            c.sim_seconds
        );
    }
    assert!(
        moved > 0,
        "no learner was still running after the first call"
    );
    assert!(none.iter().all(|r| r.cpu_tail_from_trial.is_none()));
}

#[test]
fn the_default_tail_is_the_cpu_threads_on_a_software_adapter_and_none_on_hardware() {
    use standup::train::tail_limit;
    use wgpu::DeviceType;
    assert_eq!(tail_limit(None, Some(DeviceType::Cpu), 3), 3);
    assert_eq!(tail_limit(None, Some(DeviceType::DiscreteGpu), 3), 0);
    assert_eq!(tail_limit(Some(5), Some(DeviceType::DiscreteGpu), 3), 5);
    // The CPU backend has no tail to hand over.
    assert_eq!(tail_limit(Some(5), None, 3), 0);
}

/// `standup ARGS` (Mesa gets a runtime directory).
fn standup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("run standup")
}

/// The adapter wgpu offers here, if any: (name, whether it is a software adapter).
fn adapter() -> Option<(String, bool)> {
    let ctx = standup::gpu::GpuContext::new().ok()?;
    Some((
        ctx.info.name.clone(),
        standup::train::is_software(&ctx.info),
    ))
}

/// A one-configuration plain sweep of two seeds and one trial, written into `dir`.
fn tiny_sweep(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("tiny.toml");
    std::fs::write(
        &path,
        "task = \"plain\"\nseeds = \"0..2\"\n\n[base]\nschedule.trials = 1\n\n\
         [sweep.learner]\neta_v = [1.0]\n",
    )
    .unwrap();
    path
}

#[test]
fn a_software_adapter_is_refused_unless_allowed() {
    let Some((name, true)) = adapter() else {
        eprintln!("no software adapter here: nothing to refuse");
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tiny_sweep(tmp.path());
    let out = |d: &str| tmp.path().join(d).to_str().unwrap().to_string();
    let (t, s, r) = (out("t"), out("s"), out("r"));
    // Every command that takes --backend refuses it under `gpu`, naming it and the flag.
    for args in [
        vec![
            "train",
            "--task",
            "plain",
            "--learners",
            "2",
            "--trials",
            "1",
            "--out",
            &t,
        ],
        vec!["sweep", sweep.to_str().unwrap(), "--quiet", "--out", &s],
        vec![
            "bench",
            "--mode",
            "physics",
            "--learners",
            "2",
            "--seconds",
            "0.05",
        ],
        vec!["reproduce", "--quick", "--quiet", "--out", &r],
    ] {
        let mut a = args.clone();
        a.extend(["--backend", "gpu"]);
        let o = standup(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains("software adapter"), "{a:?}: {err}");
        assert!(err.contains(&name), "{a:?}: {err}");
        assert!(err.contains("--allow-software-adapter"), "{a:?}: {err}");
    }
    // Under `auto` it counts as none, with a notice, unless the flag is given.
    let run = |dir: &str, extra: &[&str]| {
        let dir = tmp.path().join(dir);
        let mut a = vec![
            "train",
            "--task",
            "plain",
            "--learners",
            "2",
            "--trials",
            "1",
            "--backend",
            "auto",
            "--out",
            dir.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        let o = standup(&a);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let recs = read_records(&dir.join("runs.jsonl")).unwrap();
        (recs, String::from_utf8_lossy(&o.stderr).to_string())
    };
    let (recs, err) = run("auto", &[]);
    assert!(recs.iter().all(|r| r.backend == "cpu"), "{err}");
    assert!(
        err.contains(&format!("{name} (")) && err.contains("is a software adapter; using the CPU"),
        "{err}"
    );
    let (recs, err) = run("auto-allowed", &["--allow-software-adapter"]);
    for r in &recs {
        assert_eq!(r.backend, "gpu", "{err}");
        // The record names the adapter and its device type.
        assert!(
            r.adapter.starts_with(&name) && r.adapter.ends_with(", Cpu)"),
            "{}",
            r.adapter
        );
    }
}

#[test]
fn every_task_runs_under_backend_auto_on_the_gpu_where_there_is_one() {
    // Every task has GPU kernels, the fixed grids (pendulum, grid) included: `auto` takes the
    // adapter for each (a software one only with --allow-software-adapter), and says nothing
    // of a fallback.
    let tmp = tempfile::tempdir().unwrap();
    let gpu = adapter().is_some();
    for kind in standup::config::TaskKind::ALL {
        let task = kind.name();
        let dir = tmp.path().join(task);
        let o = standup(&[
            "train",
            "--task",
            task,
            "--learners",
            "2",
            "--trials",
            "1",
            "--backend",
            "auto",
            "--allow-software-adapter",
            "--out",
            dir.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{task}: {err}");
        let recs = read_records(&dir.join("runs.jsonl")).unwrap();
        assert_eq!(recs.len(), 2, "{task}");
        let want = if gpu { "gpu" } else { "cpu" };
        for r in &recs {
            assert_eq!(r.backend, want, "{task}: {err}");
        }
        if gpu {
            assert!(!err.contains("using the CPU backend"), "{task}: {err}");
        }
    }
    // The pendulum sweep of the README (fixed 15 x 15 grids), likewise.
    let sweep = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/sweeps/pendulum.toml");
    let dir = tmp.path().join("sweep");
    let o = standup(&[
        "sweep",
        sweep,
        "--trials",
        "1",
        "--backend",
        "auto",
        "--allow-software-adapter",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let recs = read_records(&dir.join("runs.jsonl")).unwrap();
    assert_eq!(recs.len(), 16);
    let want = if gpu { "gpu" } else { "cpu" };
    assert!(recs.iter().all(|r| r.backend == want), "{err}");
}

#[test]
fn sweep_and_bench_records_name_the_adapter_and_its_device_type() {
    let Some((name, software)) = adapter() else {
        eprintln!("no GPU adapter here");
        return;
    };
    let kind = if software { ", Cpu)" } else { ")" };
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tiny_sweep(tmp.path());
    let dir = tmp.path().join("s");
    let o = standup(&[
        "sweep",
        sweep.to_str().unwrap(),
        "--backend",
        "gpu",
        "--allow-software-adapter",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let recs = read_records(&dir.join("runs.jsonl")).unwrap();
    assert_eq!(recs.len(), 2);
    for r in &recs {
        assert_eq!(r.backend, "gpu");
        assert!(
            r.adapter.starts_with(&name) && r.adapter.ends_with(kind),
            "{}",
            r.adapter
        );
    }
    let o = standup(&[
        "bench",
        "--json",
        "--backend",
        "gpu",
        "--allow-software-adapter",
        "--mode",
        "physics",
        "--learners",
        "2,3",
        "--seconds",
        "0.05",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    for r in &rows {
        assert_eq!(r["backend"], "gpu");
        let a = r["adapter"].as_str().unwrap();
        assert!(a.starts_with(&name) && a.ends_with(kind), "{a}");
    }
}

#[test]
fn a_dispatch_cut_by_a_software_loop_limit_stops_the_run_with_a_clear_error() {
    // Self-imitation runs a trial's record in one step: four passes over a 1-s record pass
    // lavapipe's limit of 65,535 loop iterations per invocation, which silently ends every loop.
    // The kernel's canary loop sees it and the run stops (exit 2) instead of going on with
    // skipped work; a hardware GPU has no such limit and runs it.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("x");
    let set = [
        "--set",
        "learner.basis=adaptive",
        "--set",
        "pendulum.upright=4",
        "--set",
        "pendulum.hold_seconds=0.1",
        "--set",
        "pendulum.trial_seconds=1",
        "--set",
        "schedule.stop_when_learned=false",
        "--set",
        "learner.imitate=1",
        "--set",
        "learner.imitate_epochs=4",
    ];
    let o = train_task(&dir, "pendulum", "gpu", &set);
    let err = String::from_utf8_lossy(&o.stderr);
    if software() {
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("loop limit of this software adapter"), "{err}");
        assert!(err.contains("--backend cpu"), "{err}");
    } else {
        assert!(o.status.success(), "{err}");
    }
}
