//! `standup reproduce --quick` end to end: both experiments train, the comparison table is
//! printed and written beside the paper's figures, and the pictures of a run exist.

use std::process::Command;

fn standup() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_standup"));
    c.env("XDG_RUNTIME_DIR", std::env::temp_dir());
    c
}

/// `standup reproduce --quick --backend cpu --quiet [extra] --out OUT`, which must succeed;
/// its stdout.
fn quick(out: &std::path::Path, extra: &[&str]) -> String {
    let run = standup()
        .args(["reproduce", "--quick", "--backend", "cpu", "--quiet"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&run.stderr)
    );
    String::from_utf8(run.stdout).unwrap()
}

#[test]
fn quick_reproduce_prints_the_comparison_and_writes_everything() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let stdout = quick(&out, &[]);
    let written = std::fs::read_to_string(out.join("reproduce.md")).unwrap();
    assert_eq!(stdout, written, "the printed table is the written one");
    // One paper row and one measured row per experiment, with the paper's figures.
    for (label, paper) in [
        ("Exp. 1: plain", "| 15 | — | — | 5 | 0.33 (0.15–0.58) |"),
        (
            "Exp. 2: hierarchical",
            "| 13 | — | — | 5 | 0.38 (0.18–0.64) |",
        ),
    ] {
        let paper_row = stdout
            .lines()
            .find(|l| l.starts_with(&format!("| {label} | paper |")))
            .unwrap_or_else(|| panic!("no paper row for {label}:\n{stdout}"));
        assert!(paper_row.contains(paper), "{paper_row}");
        let ours = stdout
            .lines()
            .find(|l| l.starts_with(&format!("| {label} | standup |")))
            .unwrap_or_else(|| panic!("no measured row for {label}:\n{stdout}"));
        // --quick: 4 runs per experiment.
        assert!(ours.contains("| standup | 4 |"), "{ours}");
    }
    // How near the runs came, counted from their records.
    let near = stdout
        .lines()
        .find(|l| l.starts_with("Runs whose head stayed at standing height"))
        .unwrap_or_else(|| panic!("no hold line:\n{stdout}"));
    for task in ["plain", "hierarchical"] {
        let d = out.join(task);
        let lines = std::fs::read_to_string(d.join("runs.jsonl")).unwrap();
        assert_eq!(lines.lines().count(), 4, "{task}: one record per run");
        let held = lines
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
            .filter(|r| r["longest_hold"].as_f64().unwrap() >= 1.0 - 1e-4)
            .count();
        assert!(
            near.contains(&format!("{task} {held}/4 ")),
            "{task}: {near}"
        );
        let pics: Vec<String> = std::fs::read_dir(d.join("pictures"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        for want in [
            "success.svg",
            "learned.svg",
            "success_rate.svg",
            "units.svg",
        ] {
            assert!(
                pics.iter().any(|p| p.ends_with(want)),
                "{task}: no *{want} in {pics:?}"
            );
        }
        // A film strip is always drawn: of the best and median learned runs, or when none
        // learned of the nearest, which the report names and its strip labels.
        let learned = lines.lines().any(|l| l.contains("\"learned\":true"));
        let strips: Vec<&String> = pics.iter().filter(|p| p.ends_with("-strip.svg")).collect();
        assert!(!strips.is_empty(), "{task}: no film strip in {pics:?}");
        if !learned {
            assert_eq!(strips.len(), 1, "{task}: {strips:?}");
            let run = strips[0].trim_end_matches("-strip.svg");
            assert!(stdout.contains(&format!("nearest ({run}")), "{stdout}");
            let svg = std::fs::read_to_string(d.join("pictures").join(strips[0])).unwrap();
            assert!(svg.contains("did not stand up"), "{task}: strip label");
        }
        let label = if task == "plain" {
            "Exp. 1: plain"
        } else {
            "Exp. 2: hierarchical"
        };
        assert_eq!(
            !learned,
            stdout.contains(&format!("{label}: no run learned")),
            "{stdout}"
        );
    }
    // Running it again resumes: nothing is trained twice, the table is the same.
    let again = quick(&out, &[]);
    let lines = std::fs::read_to_string(out.join("plain/runs.jsonl")).unwrap();
    assert_eq!(lines.lines().count(), 4, "a second run adds no records");
    let strip_wall = |s: &str| -> Vec<String> {
        s.lines()
            .map(|l| l.rsplit_once("| ").map_or(l, |(a, _)| a).to_string())
            .collect()
    };
    assert_eq!(strip_wall(&again), strip_wall(&stdout));
    // The time is that of the recorded runs, not of the command that printed it: a rerun
    // that trains nothing shows the same.
    assert_eq!(again, stdout);
    // Runs of another configuration in the same directory (kept from earlier defaults) are
    // not counted: a successful run of a different config hash leaves the table as it was.
    let runs = out.join("plain/runs.jsonl");
    let first = lines.lines().next().unwrap();
    let mut other: serde_json::Value = serde_json::from_str(first).unwrap();
    let hash = other["config_hash"].as_str().unwrap().to_string();
    other["config_hash"] = "0123456789abcdef".into();
    other["run_id"] = other["run_id"]
        .as_str()
        .unwrap()
        .replace(&hash, "0123456789abcdef")
        .into();
    other["success"] = true.into();
    other["trials_to_success"] = 1.into();
    std::fs::write(&runs, format!("{lines}{other}\n")).unwrap();
    let mixed = quick(&out, &[]);
    assert_eq!(strip_wall(&mixed), strip_wall(&stdout));
    // Each stretch of rising wall_seconds in runs.jsonl is one command's population: records
    // of 100 → 200 s and then 50 → 80 s took 280 s in all.
    let walls = [100.0, 200.0, 50.0, 80.0];
    let mut k = 0;
    let edited: String = std::fs::read_to_string(&runs)
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if v["config_hash"].as_str() == Some(hash.as_str()) {
                v["wall_seconds"] = walls[k].into();
                k += 1;
            }
            format!("{v}\n")
        })
        .collect();
    assert_eq!(k, 4);
    std::fs::write(&runs, edited).unwrap();
    let timed = quick(&out, &[]);
    let row = timed
        .lines()
        .find(|l| l.starts_with("| Exp. 1: plain | standup |"))
        .unwrap();
    assert!(row.ends_with("| 280 s wall |"), "{row}");
}

#[test]
fn bad_flags_are_refused() {
    for args in [
        vec!["reproduce", "--seeds", "0"],
        vec!["reproduce", "--backend", "tpu"],
        vec!["reproduce", "--grid-trials", "0", "--with-grid"],
    ] {
        let dir = tempfile::tempdir().unwrap();
        let run = standup()
            .args(&args)
            .arg("--out")
            .arg(dir.path().join("r"))
            .output()
            .unwrap();
        assert_eq!(run.status.code(), Some(2), "{args:?}");
        assert!(!dir.path().join("r").exists(), "{args:?}: nothing written");
    }
}

#[test]
fn extended_reproduce_adds_the_rows_beyond_the_paper() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let stdout = quick(&out, &["--extended"]);
    for (label, dir) in [
        (
            "learned sub-goals (Q(λ) upper level)",
            "hierarchical-learned",
        ),
        ("fixed sub-goals, 750 trials", "hierarchical-750"),
        ("plain + centre/shape learning", "plain-shape"),
        ("hierarchical + centre/shape learning", "hierarchical-shape"),
    ] {
        let ours = stdout
            .lines()
            .find(|l| l.starts_with(&format!("| {label} | standup |")))
            .unwrap_or_else(|| panic!("no measured row for {label}:\n{stdout}"));
        assert!(ours.contains("| standup | 4 |"), "{ours}");
        let recs = standup::results::read_records(&out.join(dir).join("runs.jsonl")).unwrap();
        assert_eq!(recs.len(), 4, "{dir}");
        let shape = dir.ends_with("-shape");
        for r in &recs {
            let eta_c = r.params["learner"]["eta_c"].as_f64().unwrap();
            assert_eq!(eta_c > 0.0, shape, "{dir}: eta_c {eta_c}");
            assert_eq!(r.upper.is_some(), dir == "hierarchical-learned", "{dir}");
        }
    }
    // The paper's rows are still there, and the plans the upper level settled on are listed.
    assert!(
        stdout.contains("| Exp. 1: plain | standup | 4 |"),
        "{stdout}"
    );
    let plans = stdout
        .lines()
        .find(|l| l.contains("the upper level settled on"))
        .unwrap_or_else(|| panic!("no settled plans:\n{stdout}"));
    let listed: usize = plans
        .split("upright: ")
        .skip(1)
        .map(|p| p.split(' ').next().unwrap().parse::<usize>().unwrap())
        .sum();
    assert_eq!(listed, 4, "{plans}");
    // Each plan's successes, summed, are the learned runs' successes.
    let won: usize = plans
        .split(" succeeded)")
        .filter_map(|p| p.rsplit('(').next()?.parse::<usize>().ok())
        .sum();
    let recs =
        standup::results::read_records(&out.join("hierarchical-learned/runs.jsonl")).unwrap();
    assert_eq!(won, recs.iter().filter(|r| r.success).count(), "{plans}");
}
