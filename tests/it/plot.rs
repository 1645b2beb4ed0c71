//! `standup plot DIR`: learning curves from runs.jsonl and trials.jsonl, as SVG and PNG.

use crate::common;
use common::standup;
use standup::plot::{hex, learning_charts, CHART_SIZE, CURVE_COLOURS};
use standup::report::quantile;
use standup::results::read_records;
use std::path::Path;

/// Polylines drawn in `colour`, with their point counts.
fn curves(path: &Path, colour: (u8, u8, u8)) -> Vec<usize> {
    let text = std::fs::read_to_string(path).unwrap();
    let doc = roxmltree::Document::parse(&text)
        .unwrap_or_else(|e| panic!("{} is not XML: {e}", path.display()));
    assert_eq!(doc.root_element().tag_name().name(), "svg");
    doc.descendants()
        .filter(|n| n.has_tag_name("polyline"))
        .filter(|n| n.attribute("stroke").map(str::to_uppercase) == Some(hex(colour)))
        .map(|n| n.attribute("points").unwrap().split_whitespace().count())
        .collect()
}

/// One trial's end in trials.jsonl: (trial, how, total steps at its end, return).
type TrialEnd = (u64, String, u64, f64);

/// Per run id, its trial ends in order.
fn trial_ends(dir: &Path) -> std::collections::BTreeMap<String, Vec<TrialEnd>> {
    let log = std::fs::read_to_string(dir.join("trials.jsonl")).unwrap();
    let mut out = std::collections::BTreeMap::<String, Vec<TrialEnd>>::new();
    for line in log.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let e = &v["event"];
        if e["event"] != "trial_ended" {
            continue;
        }
        out.entry(v["run_id"].as_str().unwrap().to_string())
            .or_default()
            .push((
                e["trial"].as_u64().unwrap(),
                e["how"].as_str().unwrap().to_string(),
                e["steps"].as_u64().unwrap(),
                e["return"].as_f64().expect("a return per trial"),
            ));
    }
    out
}

fn png_size(path: &Path) -> (u32, u32) {
    let dec = png::Decoder::new(std::fs::File::open(path).unwrap());
    let reader = dec.read_info().unwrap();
    (reader.info().width, reader.info().height)
}

#[test]
fn learning_curves_of_a_run_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("h");
    let d = dir.to_str().unwrap();
    let trials = 12;
    let out = standup(&[
        "train",
        "--task",
        "hierarchical",
        "--seeds",
        "0..4",
        "--trials",
        &trials.to_string(),
        "--backend",
        "cpu",
        "--quiet",
        "--log-trials",
        "--out",
        d,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // trials.jsonl: each trial's end with the unit counts at that moment.
    let recs = read_records(&dir.join("runs.jsonl")).unwrap();
    let log = std::fs::read_to_string(dir.join("trials.jsonl")).unwrap();
    for rec in &recs {
        let ends: Vec<serde_json::Value> = log
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|v| v["run_id"] == rec.run_id.as_str() && v["event"]["event"] == "trial_ended")
            .collect();
        assert_eq!(ends.len() as u32, rec.trials);
        for name in rec.units.keys() {
            let u: Vec<u64> = ends
                .iter()
                .map(|v| v["units"][name].as_u64().expect("units per network"))
                .collect();
            assert!(u.windows(2).all(|w| w[0] <= w[1]), "{name}: {u:?}");
            // Units only grow after the last trial's end by the allocations of its last step.
            let last = *u.last().unwrap();
            let fin = rec.units[name] as u64;
            assert!(last <= fin && fin <= last + 1, "{name}: {last} then {fin}");
        }
    }

    // Returns ∫ r dt: the hierarchical rewards lie in [−1, 0], so a trial of k steps returns
    // between −k Δt and 0 (less the f32 rounding of the sum, under 1e-4 of it for these
    // lengths), and a failing one at most −Δt (its last reward is −1).
    let dt = 0.01f32 as f64;
    let ends = trial_ends(&dir);
    assert_eq!(ends.len(), recs.len());
    let mut failures = 0;
    for (id, run) in &ends {
        let mut prev = 0;
        for (trial, how, steps, ret) in run {
            let k = (steps - prev) as f64;
            prev = *steps;
            assert!(k >= 1.0, "{id} trial {trial}: {k} steps");
            let what = format!("{id} trial {trial} ({how}, {k} steps): return {ret}");
            assert!(*ret >= -k * dt * (1.0 + 1e-4) && *ret <= 0.0, "{what}");
            if how == "failed" {
                failures += 1;
                assert!(*ret <= -dt, "{what}");
            }
        }
    }
    assert!(failures > 0, "some trials fail in 12 trials of 4 runs");

    // The return chart: per trial index, the median and quartiles of the logged returns.
    let charts = learning_charts(&dir).unwrap();
    let chart = &charts.iter().find(|c| c.0 == "return").unwrap().1;
    assert!(chart.y_label.starts_with("return"), "{}", chart.y_label);
    let s = &chart.series[0];
    assert_eq!(s.points.len(), trials);
    for (t, (p, b)) in s.points.iter().zip(&s.band).enumerate() {
        let mut r: Vec<f64> = ends
            .values()
            .filter_map(|v| v.get(t))
            .map(|e| e.3)
            .collect();
        r.sort_by(f64::total_cmp);
        assert_eq!(p.0, (t + 1) as f64);
        assert_eq!(p.1, quantile(&r, 0.5), "median return of trial {t}: {r:?}");
        assert_eq!((b.1, b.2), (quantile(&r, 0.25), quantile(&r, 0.75)));
    }

    // The progress charts: per trial index, the median of the logged peak heads and holds.
    let log = std::fs::read_to_string(dir.join("trials.jsonl")).unwrap();
    let logged: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["event"]["event"] == "trial_ended")
        .collect();
    for (stem, field) in [("head", "peak_head"), ("hold", "hold_seconds")] {
        let chart = &charts.iter().find(|c| c.0 == stem).unwrap().1;
        let s = &chart.series[0];
        assert_eq!(s.points.len(), trials, "{stem}");
        for (t, p) in s.points.iter().enumerate() {
            let mut v: Vec<f64> = logged
                .iter()
                .filter(|e| e["event"]["trial"] == t)
                .map(|e| e[field].as_f64().unwrap())
                .collect();
            v.sort_by(f64::total_cmp);
            assert_eq!(p.1, quantile(&v, 0.5), "{stem}: median of trial {t}: {v:?}");
        }
    }

    let out = standup(&["plot", d]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plots = dir.join("plots");
    for stem in ["return", "head", "hold", "success", "units"] {
        assert_eq!(
            png_size(&plots.join(format!("{stem}.png"))),
            CHART_SIZE,
            "{stem}"
        );
    }
    // One median curve per trial, over the trials of the longest run.
    let median = curves(&plots.join("return.svg"), CURVE_COLOURS[0]);
    assert_eq!(median, vec![trials], "return.svg");
    // The success-by-trial curve.
    assert_eq!(
        curves(&plots.join("success.svg"), CURVE_COLOURS[0]).len(),
        1
    );
    // Six networks (critic1, actor1, ..., actor3): six curves, one colour each.
    let units = plots.join("units.svg");
    let per_colour: Vec<usize> = (0..6)
        .map(|k| curves(&units, CURVE_COLOURS[k]).len())
        .collect();
    assert_eq!(per_colour, vec![1; 6]);
}

/// Trial logs of the same runs on the CPU and GPU backends (lavapipe in CI): the same trials,
/// ending the same way, with returns that agree to within the rounding that also moves the
/// trial lengths (tests/it/gpu_train.rs).
#[test]
fn cpu_and_gpu_trial_logs_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let log = |backend: &str| {
        let dir = tmp.path().join(backend);
        let out = standup(&[
            "train",
            "--task",
            "plain",
            "--learners",
            "6",
            "--trials",
            "4",
            "--backend",
            backend,
            "--allow-software-adapter",
            "--quiet",
            "--log-trials",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{backend}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        trial_ends(&dir)
    };
    let (cpu, gpu) = (log("cpu"), log("gpu"));
    assert_eq!(cpu.len(), 6);
    assert_eq!(
        cpu.keys().collect::<Vec<_>>(),
        gpu.keys().collect::<Vec<_>>()
    );
    let dt = 0.01f32 as f64;
    // Trial by trial on a software adapter (lavapipe in CI); on hardware the runs part within
    // the first trials (approximate exp, sin, cos), and only each log's own properties hold.
    let software =
        standup::gpu::GpuContext::new().is_ok_and(|c| standup::train::is_software(&c.info));
    for (id, g) in &gpu {
        let mut prev = 0;
        for b in g {
            let k = b.2 - prev;
            prev = b.2;
            assert!(
                b.3 >= -(k as f64) * dt * (1.0 + 1e-4) && b.3 <= 0.0,
                "{id}: gpu {b:?}"
            );
        }
    }
    if !software {
        return;
    }
    for (id, c) in &cpu {
        let g = &gpu[id];
        assert_eq!(c.len(), g.len(), "{id}: trials");
        let mut prev = 0;
        for (a, b) in c.iter().zip(g) {
            let what = format!("{id}: cpu {a:?}, gpu {b:?}");
            assert_eq!((a.0, &a.1), (b.0, &b.1), "{what}");
            let k = a.2 - prev;
            prev = a.2;
            // The plain task's rewards lie in [−1, 0].
            assert!(
                a.3 >= -(k as f64) * dt * (1.0 + 1e-4) && a.3 <= 0.0,
                "{what}"
            );
            let steps_apart = a.2.abs_diff(b.2) as f64;
            assert!(
                (a.3 - b.3).abs() <= 0.05 * a.3.abs() + (steps_apart + 1.0) * dt,
                "{what}"
            );
        }
    }
}

#[test]
fn plot_without_a_trial_log_draws_the_charts_of_the_records() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("p");
    let d = dir.to_str().unwrap();
    let out = standup(&[
        "train",
        "--task",
        "plain",
        "--seeds",
        "0..2",
        "--trials",
        "2",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
        d,
    ]);
    assert!(out.status.success());
    // From runs.jsonl alone: the charts it holds, and a word on the ones that need the log.
    let out = standup(&["plot", d]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("trials.jsonl") && err.contains("--log-trials"),
        "{err}"
    );
    for f in ["success.svg", "learned.svg", "success.png", "learned.png"] {
        assert!(dir.join("plots").join(f).exists(), "{f}");
    }
    assert!(!dir.join("plots").join("return.svg").exists());
    let out = standup(&["plot", tmp.path().join("nothing").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}
