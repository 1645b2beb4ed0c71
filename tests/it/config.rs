//! One configuration parser for every command: TOML files and `--set`, angles in degrees with
//! `deg`, the ±2π check, refused foreign sections and `task`; one seed syntax; `standup config`.

use crate::common;

use common::standup;
use standup::config::parse_seeds;
use standup::config::{apply_robot_sets, default_toml, Experiment, TaskKind};
use standup::robot::RobotParams;

fn load(task: &str, sets: &[&str]) -> standup::Result<Experiment> {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    Experiment::load(TaskKind::parse(task).expect("a task"), None, &sets)
}

fn err(task: &str, sets: &[&str]) -> String {
    load(task, sets).unwrap_err().to_string()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

#[test]
fn angles_take_degrees_everywhere_and_radians_within_a_turn() {
    let e = load("plain", &["plain.hip_mid=150deg", "robot.hip_max=200deg"]).unwrap();
    assert!(close(e.plain.hip_mid as f64, 150f64.to_radians()));
    assert!(close(e.robot.hip_max, 200f64.to_radians()));
    // The same key and value through the robot-only commands' path (simulate, feasibility).
    let mut p = RobotParams::default();
    apply_robot_sets(&mut p, &["robot.hip_max=200deg".to_string()]).unwrap();
    assert_eq!(p.hip_max, e.robot.hip_max);
    // Radians still work, and a bare key finds its section.
    let e = load("plain", &["hip_max=3.5"]).unwrap();
    assert_eq!(e.robot.hip_max, 3.5);
    // Arrays of angles, in degrees.
    let e = load(
        "hierarchical",
        &["hierarchical.subgoals=[[205deg, -150deg, -23deg], [211deg, -155deg, 5deg], [0, 0, 0]]"],
    )
    .unwrap();
    assert!(close(
        e.hierarchical.subgoals[1][1] as f64,
        (-155f64).to_radians()
    ));
    // Degrees without the suffix, or any angle beyond a turn, are refused with the key named.
    for (set, key) in [
        ("plain.hip_mid=150", "plain.hip_mid"),
        ("robot.hip_max=300", "robot.hip_max"),
        ("robot.hip_max=-7", "robot.hip_max"),
        ("robot.hip_max=400deg", "robot.hip_max"),
    ] {
        let m = err("plain", &[set]);
        assert!(m.contains(key) && m.contains("2π"), "{set}: {m}");
    }
    let mut p = RobotParams::default();
    let m = apply_robot_sets(&mut p, &["robot.hip_max=300".into()])
        .unwrap_err()
        .to_string();
    assert!(m.contains("robot.hip_max") && m.contains("2π"), "{m}");
    // A deg suffix on a key that is no angle is refused.
    assert!(err("plain", &["learner.eta_v=5deg"]).contains("not an angle"));
    // The pendulum's over-rotation limit is an angle beyond a turn (5π by default).
    let e = load("pendulum", &["pendulum.over_rotation=720deg"]).unwrap();
    assert!(close(
        e.pendulum.over_rotation as f64,
        4.0 * std::f64::consts::PI
    ));
}

#[test]
fn a_file_takes_degrees_and_is_checked_like_set() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("c.toml");
    std::fs::write(&file, "[robot]\nhip_max = \"200deg\"\nknee_min = -2.5\n").unwrap();
    let e = Experiment::load(TaskKind::Plain, Some(file.to_str().unwrap()), &[]).unwrap();
    assert!(close(e.robot.hip_max, 200f64.to_radians()));
    assert_eq!(e.robot.knee_min, -2.5);
    std::fs::write(&file, "[robot]\nhip_max = 200\n").unwrap();
    let m = Experiment::load(TaskKind::Plain, Some(file.to_str().unwrap()), &[])
        .unwrap_err()
        .to_string();
    assert!(m.contains("robot.hip_max") && m.contains("2π"), "{m}");
    std::fs::write(&file, "[upper]\nalpha = 0.3\n").unwrap();
    let m = Experiment::load(TaskKind::Plain, Some(file.to_str().unwrap()), &[])
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("upper") && m.contains("learner, schedule, robot, plain"),
        "{m}"
    );
}

#[test]
fn sections_of_other_tasks_and_the_task_itself_are_refused() {
    let m = err("plain", &["upper.alpha=0.3"]);
    assert!(
        m.contains("upper") && m.contains("its sections: learner, schedule, robot, plain"),
        "{m}"
    );
    let m = err("pendulum", &["robot.friction=1.5"]);
    assert!(m.contains("learner, schedule, pendulum"), "{m}");
    assert!(err("plain", &["task=pendulum"]).contains("--task"));
    // A bare key looks only in the task's own sections.
    assert!(err("pendulum", &["alpha=0.3"]).contains("unknown config key"));
    assert!(load("hierarchical-learned", &["upper.alpha=0.3"]).is_ok());
    // The unknown-key message names a command, not the program's type names.
    let m = err("plain", &["learner.etaa=1"]);
    assert!(m.contains("standup config") && !m.contains("Hyper"), "{m}");
    // The robot-only commands refuse every other section.
    let mut p = RobotParams::default();
    let m = apply_robot_sets(&mut p, &["learner.eta_v=1".into()])
        .unwrap_err()
        .to_string();
    assert!(m.contains("only robot.FIELD keys apply here"), "{m}");
}

#[test]
fn the_cli_refuses_bad_settings_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("o");
    let out = out.to_str().unwrap();
    for (args, needle) in [
        (
            vec!["train", "--task", "plain", "--set", "plain.hip_mid=150"],
            "plain.hip_mid",
        ),
        (
            vec!["train", "--task", "plain", "--set", "upper.alpha=0.3"],
            "upper",
        ),
        (
            vec!["train", "--task", "plain", "--set", "task=pendulum"],
            "--task",
        ),
        (
            vec!["simulate", "--set", "robot.hip_max=300"],
            "robot.hip_max",
        ),
        (
            vec!["train", "--task", "pendulum", "--seeds", "1,1"],
            "twice",
        ),
        (vec!["reproduce", "--seeds", "3..3"], "--seeds"),
        (vec!["config", "cartpole"], "cartpole"),
    ] {
        let mut a = args.clone();
        if a[0] != "config" && a[0] != "simulate" {
            a.extend(["--out", out]);
        }
        let o = standup(&a);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
    // simulate takes degrees on its --set as train does.
    let o = standup(&[
        "simulate",
        "--set",
        "robot.hip_max=200deg",
        "--duration",
        "0.01",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn one_seed_syntax() {
    assert_eq!(parse_seeds("2..5").unwrap(), vec![2, 3, 4]);
    assert_eq!(parse_seeds("3").unwrap(), vec![0, 1, 2]);
    assert_eq!(parse_seeds("1,5,9").unwrap(), vec![1, 5, 9]);
    assert_eq!(parse_seeds(" 7 , 2 ").unwrap(), vec![7, 2]);
    for bad in ["0", "5..2", "3..3", "1,1", "a..b", "1,,2", "", "-1"] {
        let e = parse_seeds(bad).unwrap_err();
        assert_eq!(e.exit_code(), 2, "{bad}");
        assert!(e.to_string().contains("--seeds"), "{bad}: {e}");
    }
}

#[test]
fn train_runs_the_seeds_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    for (seeds, want) in [("2", vec![0, 1]), ("4,1", vec![1, 4])] {
        let out = dir.path().join(seeds.replace(',', "_"));
        let o = standup(&[
            "train",
            "--task",
            "pendulum",
            "--seeds",
            seeds,
            "--trials",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut got: Vec<u64> = std::fs::read_to_string(out.join("runs.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<serde_json::Value>(l).unwrap()["seed"]
                    .as_u64()
                    .unwrap()
            })
            .collect();
        got.sort_unstable();
        assert_eq!(got, want, "--seeds {seeds}");
    }
}

#[test]
fn config_prints_every_task_s_defaults_and_train_reads_them_back() {
    let dir = tempfile::tempdir().unwrap();
    for kind in TaskKind::ALL {
        let task = &kind.name();
        let o = standup(&["config", task]);
        assert!(o.status.success());
        let text = String::from_utf8(o.stdout).unwrap();
        assert_eq!(text, default_toml(kind).unwrap());
        assert!(text.starts_with('#'), "commented");
        // Every key says what it is (and its unit where it has one).
        for line in text
            .lines()
            .filter(|l| !l.starts_with(['#', '[']) && l.contains(" = "))
        {
            if line.starts_with("task = ") {
                continue;
            }
            assert!(line.contains("  # "), "{task}: no note on `{line}`");
        }
        assert!(
            text.contains(
                "hip_max = 3.6651914291880923  # rad; hip soft stop, highest angle; 210.0°"
            ) || *task == "pendulum",
            "{task}"
        );
        let file = dir.path().join(format!("{task}.toml"));
        std::fs::write(&file, &text).unwrap();
        let read = Experiment::load(kind, Some(file.to_str().unwrap()), &[]).unwrap();
        let defaults = Experiment::for_task(kind);
        assert_eq!(read, defaults, "{task}");
        let t = kind.build(&read).unwrap();
        let hash = |e: &Experiment| {
            standup::results::config_hash(&kind.params_json(e, t.as_task()).unwrap())
        };
        assert_eq!(hash(&read), hash(&defaults), "{task}");
        // Only the task's own sections are printed (a file with others would be refused).
        let sections: Vec<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix('[')?.strip_suffix(']'))
            .collect();
        assert_eq!(sections, kind.sections());
    }
    // Through the command line: the same config hash with the file as without it.
    let file = dir.path().join("pendulum.toml");
    let mut hashes = Vec::new();
    for (name, extra) in [
        ("a", vec![]),
        ("b", vec!["--config", file.to_str().unwrap()]),
    ] {
        let out = dir.path().join(name);
        let mut args = vec![
            "train",
            "--task",
            "pendulum",
            "--seeds",
            "1",
            "--trials",
            "1",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = standup(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let line = std::fs::read_to_string(out.join("runs.jsonl")).unwrap();
        let v: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
        hashes.push(v["config_hash"].as_str().unwrap().to_string());
    }
    assert_eq!(hashes[0], hashes[1]);
}

#[test]
fn the_final_options_are_config_keys_and_records_read_back_as_written() {
    use standup::task::hierarchical::{FinalRule, HierarchicalParams};
    let e = Experiment::load(TaskKind::Hierarchical, None, &[]).unwrap();
    assert_eq!(e.hierarchical.final_sigma_s, Some(4.0));
    assert_eq!(e.hierarchical.success, FinalRule::Head);
    let v = serde_json::to_value(&e.hierarchical).unwrap();
    assert_eq!(v["success"], "head");
    let sets = [
        "hierarchical.final_sigma_s=3".to_string(),
        "hierarchical.success=tube".to_string(),
    ];
    let e = Experiment::load(TaskKind::Hierarchical, None, &sets).unwrap();
    assert_eq!(e.hierarchical.final_sigma_s, Some(3.0));
    assert_eq!(e.hierarchical.success, FinalRule::Tube);
    // A record leaves the tube rule out, and an absent key reads back as the tube
    // rule and the common σ_s: records written before these defaults read as they ran.
    let v = serde_json::to_value(&e.hierarchical).unwrap();
    assert!(v.get("success").is_none(), "{v}");
    let back: HierarchicalParams = serde_json::from_value(v).unwrap();
    assert_eq!(back, e.hierarchical);
    let mut old = serde_json::to_value(HierarchicalParams::default()).unwrap();
    let o = old.as_object_mut().unwrap();
    o.remove("final_sigma_s");
    o.remove("success");
    let back: HierarchicalParams = serde_json::from_value(old).unwrap();
    assert_eq!((back.final_sigma_s, back.success), (None, FinalRule::Tube));
    let bad = ["hierarchical.final_sigma_s=0".to_string()];
    let err = Experiment::load(TaskKind::Hierarchical, None, &bad).unwrap_err();
    assert!(
        err.to_string().contains("hierarchical.final_sigma_s"),
        "{err}"
    );
}
