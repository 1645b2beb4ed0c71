//! Saved policies and their replay (`train --save-policies`, `standup replay`): the replay
//! reproduces the evaluation recorded at the end of training; the pictures parse; bad policy
//! files are refused clearly.

use crate::common;
use common::standup;
use standup::evaluate::EvalEnd;
use standup::plot;
use standup::policy::{policy_path, Policy};
use standup::replay;
use standup::results::read_records;
use std::path::{Path, PathBuf};

/// Train `task` for `trials` trials on seeds 0..3 with saved policies; the run directory.
fn train(root: &Path, task: &str, trials: &str) -> PathBuf {
    train_with(root, task, trials, &[])
}

fn train_with(root: &Path, task: &str, trials: &str, extra: &[&str]) -> PathBuf {
    let dir = root.join(task);
    let mut args = vec![
        "train",
        "--task",
        task,
        "--seeds",
        "0..3",
        "--trials",
        trials,
        "--backend",
        "cpu",
        "--threads",
        "2",
        "--quiet",
        "--save-policies",
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = standup(&args);
    assert!(
        out.status.success(),
        "train {task}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    dir
}

#[test]
fn a_replay_reproduces_the_recorded_final_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    for (task, trials) in [
        ("plain", "8"),
        // After 4–8 trials every greedy hierarchical policy of seeds 0..3 holds on to the
        // 10 s; after 12 one of them falls, so the runs end differently (checked below).
        ("hierarchical", "12"),
        ("hierarchical-learned", "8"),
        ("pendulum", "5"),
    ] {
        let dir = train(tmp.path(), task, trials);
        let recs = read_records(&dir.join("runs.jsonl")).unwrap();
        assert_eq!(recs.len(), 3, "{task}");
        for rec in &recs {
            let recorded = rec
                .final_eval
                .clone()
                .expect("final_eval with --save-policies");
            let r = replay::replay(&dir, &rec.run_id).unwrap();
            assert!(r.matches_record(), "{task} {}", rec.run_id);
            // The same program: the same trial exactly.
            assert_eq!(r.evaluation, recorded, "{task} {}", rec.run_id);
            assert_eq!(r.header.evaluation, recorded);
            // A learned upper level: the evaluation followed the recorded greedy plan.
            assert_eq!(r.header.plan, rec.upper.as_ref().map(|u| u.plan), "{task}");
            assert_eq!(rec.upper.is_some(), task == "hierarchical-learned");
            assert_eq!(r.frames.len() as u32, recorded.steps + 1);
            // The last frame is where the trial ended, at the recorded time.
            let last = r.frames.last().unwrap();
            assert!((last.t - recorded.seconds).abs() < 1e-6);
            if recorded.end == EvalEnd::Failed {
                let fell = match r.task.plant() {
                    Some(_) => last.robot().unwrap().failure != 0,
                    None => true,
                };
                assert!(fell, "{task}: a failed trial ends in a fall");
            }
            // Sub-task switches happen at the recorded steps.
            for (k, &s) in recorded.subtask_steps.iter().enumerate() {
                assert_eq!(r.frames[s as usize].subtask, k as u32 + 1);
                assert_eq!(r.frames[s as usize - 1].subtask, k as u32);
            }
            // Deterministic: a second replay gives the same trajectory.
            let again = replay::replay(&dir, &rec.run_id).unwrap();
            assert_eq!(
                replay::trajectory_csv(&again),
                replay::trajectory_csv(&r),
                "{task}"
            );
        }
        // Not every run ends the same way, or the test would not tell replays apart.
        let steps: std::collections::HashSet<u32> = recs
            .iter()
            .map(|r| r.final_eval.as_ref().unwrap().steps)
            .collect();
        assert!(steps.len() > 1 || task == "pendulum", "{task}: {steps:?}");
    }
}

fn parse(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    roxmltree::Document::parse(&text)
        .unwrap_or_else(|e| panic!("{} is not XML: {e}", path.display()));
    text
}

fn count_groups(doc: &roxmltree::Document, class: &str) -> usize {
    doc.descendants()
        .filter(|n| n.has_tag_name("g") && n.attribute("class") == Some(class))
        .count()
}

#[test]
fn film_strips_animations_and_csv_of_a_replay() {
    let tmp = tempfile::tempdir().unwrap();
    // A loose completion test (r > −0.9), so that early policies reach sub-goals.
    let dir = train_with(
        tmp.path(),
        "hierarchical",
        "8",
        &["--set", "hierarchical.completion_reward=-0.9"],
    );
    let recs = read_records(&dir.join("runs.jsonl")).unwrap();
    // The evaluation that reached the most sub-goals, then the longest.
    let rec = recs
        .iter()
        .max_by_key(|r| {
            let e = r.final_eval.as_ref().unwrap();
            (e.subtask_steps.len(), e.steps)
        })
        .unwrap();
    let ev = rec.final_eval.clone().unwrap();
    let pics = tmp.path().join("pics");
    std::fs::create_dir_all(&pics).unwrap();
    let p = |n: &str| pics.join(n).to_str().unwrap().to_string();
    let out = standup(&[
        "replay",
        dir.to_str().unwrap(),
        "--run",
        &rec.run_id,
        "--svg",
        &p("strip.svg"),
        "--png",
        &p("strip.png"),
        "--animate",
        &p("motion.svg"),
        "--csv",
        &p("traj.csv"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains(&rec.run_id));
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Film strip: one figure every 0.1 s (10 steps) and the last state.
    let text = parse(&pics.join("strip.svg"));
    let doc = roxmltree::Document::parse(&text).unwrap();
    let steps = ev.steps as usize;
    let expected = steps / 10 + 1 + usize::from(steps % 10 != 0);
    assert_eq!(count_groups(&doc, "frame"), expected);
    assert_eq!(count_groups(&doc, "ground"), 1);
    assert_eq!(count_groups(&doc, "path"), 1);
    // The sub-goal postures (Fig. 6) and a mark per sub-goal reached.
    assert_eq!(count_groups(&doc, "subgoals"), 1);
    let subgoal_figures = doc
        .descendants()
        .find(|n| n.attribute("class") == Some("subgoals"))
        .unwrap()
        .children()
        .filter(|n| n.has_tag_name("circle"))
        .count();
    assert_eq!(subgoal_figures, 4, "x(0) and S1..S3");
    assert!(!ev.subtask_steps.is_empty(), "some sub-goal was reached");
    assert_eq!(count_groups(&doc, "reached"), ev.subtask_steps.len());
    let times: Vec<f64> = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("frame"))
        .map(|n| n.attribute("data-t").unwrap().parse().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[0] < w[1]));
    assert!((times.last().unwrap() - ev.seconds).abs() < 0.006);

    // The PNG decodes to the scene's size.
    let r = replay::replay(&dir, &rec.run_id).unwrap();
    let scene = plot::film_strip(&r, plot::DEFAULT_SPACING);
    let dec = png::Decoder::new(std::fs::File::open(pics.join("strip.png")).unwrap());
    let reader = dec.read_info().unwrap();
    let info = reader.info();
    assert_eq!((info.width, info.height), scene.size());
    assert!(info.width > info.height, "a strip is wide");

    // The animation: SMIL key frames every 0.02 s, for the body and the foot.
    let text = parse(&pics.join("motion.svg"));
    let doc = roxmltree::Document::parse(&text).unwrap();
    let anims: Vec<_> = doc
        .descendants()
        .filter(|n| n.has_tag_name("animate"))
        .collect();
    assert_eq!(anims.len(), 2);
    let keys = steps / 2 + 1 + usize::from(steps % 2 != 0);
    for a in &anims {
        assert_eq!(a.attribute("attributeName"), Some("points"));
        assert_eq!(a.attribute("values").unwrap().split(';').count(), keys);
        assert_eq!(a.attribute("keyTimes").unwrap().split(';').count(), keys);
    }

    // CSV: simulate's columns, then set-points and sub-task; one row per step.
    let csv = std::fs::read_to_string(pics.join("traj.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,x,y,pitch,theta1,theta2,dx,dy,dpitch,dtheta1,dtheta2,head_height,com_x,com_y,\
         com_offset,energy,tau1,tau2,contacts,theta_d1,theta_d2,subtask"
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), steps + 1);
    let last_sub: u32 = rows
        .last()
        .unwrap()
        .rsplit(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(last_sub as usize, ev.subtask_steps.len());

    // The library entry point for `reproduce`: every picture of a run into a folder.
    let written = plot::write_run_pictures(&dir, &rec.run_id, &tmp.path().join("lib")).unwrap();
    assert_eq!(written.len(), 4);
    assert!(written.iter().all(|p| p.exists()));
}

#[test]
fn old_truncated_or_missing_policies_are_refused_with_exit_2() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = train(tmp.path(), "plain", "3");
    let recs = read_records(&dir.join("runs.jsonl")).unwrap();
    let id = &recs[0].run_id;
    let path = policy_path(&dir, id);
    let good = std::fs::read(&path).unwrap();
    Policy::from_bytes(&good, "good").unwrap();
    let keep = tmp.path().join("keep.svg");
    std::fs::write(&keep, "earlier picture").unwrap();
    let d = dir.to_str().unwrap().to_string();
    let refused = |needle: &str| {
        let out = standup(&["replay", &d, "--run", id, "--svg", keep.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "stderr: {err}");
        assert!(err.contains(needle), "'{needle}' not in: {err}");
        assert_eq!(std::fs::read_to_string(&keep).unwrap(), "earlier picture");
    };
    // An older format version.
    let mut old = good.clone();
    old[8..12].copy_from_slice(&0u32.to_le_bytes());
    std::fs::write(&path, &old).unwrap();
    refused("format version 0 (an older format)");
    // Truncated, at several places: inside the fixed header, the JSON header, the networks.
    for cut in [5, 14, 40, good.len() - 9, good.len() - 1] {
        std::fs::write(&path, &good[..cut]).unwrap();
        refused("truncated");
    }
    // One flipped bit in the networks.
    let mut bad = good.clone();
    let n = bad.len();
    bad[n - 20] ^= 1;
    std::fs::write(&path, &bad).unwrap();
    refused("damaged");
    std::fs::write(&path, b"hello, world").unwrap();
    refused("not a standup policy file");
    // A run id with no policy names the saved ones.
    std::fs::write(&path, &good).unwrap();
    let out = standup(&["replay", &d, "--run", "plain-nope-0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains(id.as_str()));
    // And the good file replays.
    let out = standup(&["replay", &d, "--run", id, "--svg", keep.to_str().unwrap()]);
    assert!(out.status.success());
    parse(&keep);
}
