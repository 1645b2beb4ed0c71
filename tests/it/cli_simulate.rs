//! `standup simulate` and `standup bench` against the CLI reference (docs/cli.md).

use std::process::Command;

fn standup(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .output()
        .expect("run standup")
}

fn assert_bad_input(args: &[&str], needle: &str) {
    let out = standup(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: stderr {err}");
    assert!(err.contains(needle), "{args:?}: '{needle}' not in: {err}");
    assert!(out.stdout.is_empty(), "{args:?} wrote to stdout");
}

#[test]
fn bad_flags_give_a_clear_message_and_exit_code_2() {
    assert_bad_input(
        &["simulate", "--pose", "1,2"],
        "expected 3 comma-separated numbers",
    );
    assert_bad_input(
        &["simulate", "--pose", "1,x,3"],
        "'x' is not a finite number",
    );
    assert_bad_input(
        &["simulate", "--duration", "-1"],
        "must be a finite number > 0",
    );
    assert_bad_input(
        &["simulate", "--height", "-0.5"],
        "must be a finite number >= 0",
    );
    assert_bad_input(
        &["simulate", "--dt-out", "0"],
        "must be a finite number > 0",
    );
    assert_bad_input(&["simulate", "--frobnicate"], "--frobnicate");
    assert_bad_input(&["simulate", "--velocity", "1,2,3"], "expected 5");
    assert_bad_input(&["bench", "--mode", "walking"], "unknown mode");
    assert_bad_input(&["bench", "--learners", "0"], "--learners 0");
}

#[test]
fn bad_output_path_is_reported_and_nothing_is_written() {
    let out = standup(&[
        "simulate",
        "--duration",
        "0.1",
        "--csv",
        "/nonexistent/dir/out.csv",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/dir/out.csv"));
}

fn parse_csv(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

#[test]
fn default_simulation_writes_the_contract_columns_and_stays_seated() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sim.csv");
    let out = standup(&[
        "simulate",
        "--duration",
        "2",
        "--dt-out",
        "0.5",
        "--csv",
        path.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (header, rows) = parse_csv(&std::fs::read_to_string(&path).unwrap());
    let expected = "t,x,y,pitch,theta1,theta2,dx,dy,dpitch,dtheta1,dtheta2,head_height,com_x,com_y,com_offset,energy,tau1,tau2,contacts";
    assert_eq!(header.join(","), expected);
    assert_eq!(rows.len(), 5, "t = 0, 0.5, 1, 1.5, 2");
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    for r in &rows {
        assert_eq!(r.len(), header.len());
        // Settled on heel and hip, at rest: energy constant, no motion.
        assert_eq!(r[col("contacts")], "hp");
        let v: f64 = r[col("dtheta1")].parse().unwrap();
        assert!(v.abs() < 1e-2);
    }
    let e0: f64 = rows[0][col("energy")].parse().unwrap();
    let e1: f64 = rows[4][col("energy")].parse().unwrap();
    assert!((e0 - e1).abs() < 0.05, "energy {e0} -> {e1}");
}

#[test]
fn a_dropped_robot_lands_and_free_flight_keeps_energy() {
    // Dropped from 0.5 m, upright, servo holding: contact appears and the energy falls.
    let out = standup(&[
        "simulate",
        "--pose",
        "0,0,0",
        "--height",
        "0.5",
        "--target",
        "0,0",
        "--duration",
        "1",
        "--dt-out",
        "0.1",
    ]);
    assert!(out.status.success());
    let (header, rows) = parse_csv(&String::from_utf8_lossy(&out.stdout));
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    assert_eq!(rows[0][col("contacts")], "");
    assert!(rows.last().unwrap()[col("contacts")].contains('h'));
    // Free flight (no contact), no servo: energy stays put while the robot falls 1 s.
    let out = standup(&[
        "simulate",
        "--pose",
        "20,-30,5",
        "--height",
        "1",
        "--velocity",
        "0,2,10,30,-20",
        "--no-contact",
        "--no-servo",
        "--duration",
        "1",
        "--dt-out",
        "0.1",
    ]);
    assert!(out.status.success());
    let (header, rows) = parse_csv(&String::from_utf8_lossy(&out.stdout));
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let e: Vec<f64> = rows
        .iter()
        .map(|r| r[col("energy")].parse().unwrap())
        .collect();
    let spread =
        e.iter().cloned().fold(f64::MIN, f64::max) - e.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        spread < 1e-4 * e[0].abs(),
        "energy spread {spread} of {}",
        e[0]
    );
    let y0: f64 = rows[0][col("y")].parse().unwrap();
    let y1: f64 = rows.last().unwrap()[col("y")].parse().unwrap();
    assert!(y1 < y0 - 1.0, "it fell: {y0} -> {y1}");
}

#[test]
fn bench_json_lines_follow_the_contract() {
    let out = standup(&[
        "bench",
        "--json",
        "--backend",
        "cpu",
        "--mode",
        "physics",
        "--learners",
        "2",
        "--threads",
        "1",
        "--seconds",
        "0.05",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1);
    let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    assert_eq!(v["mode"], "physics");
    assert_eq!(v["backend"], "cpu");
    assert_eq!(v["learners"], 2);
    assert_eq!(v["threads"], 1);
    assert!(v["adapter"].as_str().unwrap().len() > 3);
    assert!(v["sim_seconds_per_second"].as_f64().unwrap() > 0.0);
    assert!(v["wall_seconds"].as_f64().unwrap() > 0.0);
}

#[test]
fn bench_rows_name_the_units_and_the_steps_per_call() {
    let out = standup(&[
        "bench",
        "--json",
        "--backend",
        "cpu",
        "--mode",
        "plain,hierarchical-learned",
        "--units",
        "40",
        "--steps-per-call",
        "10",
        "--learners",
        "2",
        "--threads",
        "1",
        "--seconds",
        "0.05",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let rows: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 2);
    for (r, mode) in rows.iter().zip(["plain", "hierarchical-learned"]) {
        assert_eq!(r["mode"], mode);
        assert_eq!(r["units"], 40);
        assert_eq!(r["steps_per_call"], 10);
        assert!(r["sim_seconds_per_second"].as_f64().unwrap() > 0.0);
    }
    assert_bad_input(&["bench", "--steps-per-call", "0"], "--steps-per-call 0");
}

#[test]
fn robot_parameters_can_be_set_and_bad_ones_are_named() {
    // Upright at rest on the floor: the head is at the sum of the link lengths, so a longer
    // trunk raises it by exactly the difference (less the contact sink, the same in both).
    let head_at_start = |sets: &[&str]| -> f64 {
        let mut args = vec![
            "simulate",
            "--pose",
            "0,0,0",
            "--target",
            "0,0",
            "--duration",
            "0.01",
        ];
        for s in sets {
            args.extend_from_slice(&["--set", s]);
        }
        let out = standup(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let (header, rows) = parse_csv(&String::from_utf8_lossy(&out.stdout));
        let col = header.iter().position(|h| h == "head_height").unwrap();
        rows[0][col].parse().unwrap()
    };
    let base = head_at_start(&[]);
    assert!((base - 1.5).abs() < 1e-3, "default head {base}");
    let longer = head_at_start(&["robot.trunk_length=0.8"]);
    assert!((longer - base - 0.3).abs() < 1e-5, "{longer} vs {base}");
    // Several --set flags apply together.
    let folded = head_at_start(&["robot.trunk_length=0.8", "robot.shank_length=0.3"]);
    assert!((folded - base - 0.1).abs() < 1e-5, "{folded} vs {base}");

    assert_bad_input(&["simulate", "--set", "robot.nope=1"], "robot.nope");
    assert_bad_input(
        &["simulate", "--set", "learner.eta_v=1"],
        "only robot.FIELD keys apply here",
    );
    assert_bad_input(&["simulate", "--set", "robot.friction=-1"], "friction");
    assert_bad_input(
        &["simulate", "--set", "robot.trunk_length"],
        "robot.FIELD=VALUE",
    );
}

#[test]
fn a_reader_that_closes_the_pipe_ends_the_command_quietly() {
    // `standup simulate | head -1` and the like: stdout is a pipe whose reader is gone before
    // the first write. The command stops without a panic or an error message, exit code 0.
    let fixture = format!(
        "{}/tests/fixtures/standup_controller.json",
        env!("CARGO_MANIFEST_DIR")
    );
    for args in [
        vec!["simulate", "--duration", "1"],
        vec!["feasibility", "--replay", fixture.as_str()],
    ] {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(env!("CARGO_BIN_EXE_standup"))
            .args(&args)
            .stdout(writer)
            .stderr(std::process::Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
        assert!(err.is_empty(), "{args:?} wrote to stderr: {err}");
    }
}
