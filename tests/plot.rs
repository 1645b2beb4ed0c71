//! `standup plot DIR`: learning curves from runs.jsonl and trials.jsonl, as SVG and PNG.

use standup::plot::{hex, CHART_SIZE, CURVE_COLOURS};
use standup::results::read_records;
use std::path::Path;
use std::process::Command;

fn standup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("run standup")
}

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

    let out = standup(&["plot", d]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let plots = dir.join("plots");
    for stem in ["return", "success", "units"] {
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

#[test]
fn plot_without_a_trial_log_is_refused_with_exit_2() {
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
    let out = standup(&["plot", d]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("trials.jsonl") && err.contains("--log-trials"),
        "{err}"
    );
    assert!(!dir.join("plots").join("return.svg").exists());
    let out = standup(&["plot", tmp.path().join("nothing").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}
