//! docs/model.md §3.7: the kept controllers stand the robot up under the committed defaults.

use standup::feasibility::{self, Fixture, Start};
use standup::robot::{batch, standing_height, Plant, RobotParams, Switches};

fn load(name: &str) -> Fixture {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// Replay a fixture under the committed defaults from its start and check it stands.
fn assert_stands(name: &str, start: Start) {
    let f = load(name);
    assert_eq!(f.start, start);
    assert!(
        f.overrides.is_empty(),
        "{name} was found under overrides {:?}, not the defaults",
        f.overrides
    );
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let st = feasibility::start_state(&p, &pl, start);
    let o = feasibility::replay(&pl, &st, &f.controller);
    assert_eq!(o.failure, 0, "{name}: fell at {:?}", o.fall_time);
    assert!(o.fall_time.is_none());
    assert!(
        o.min_head_final >= standing_height(&p),
        "{name}: head {:.3} m in the final 1 s, need {:.3} m",
        o.min_head_final,
        standing_height(&p)
    );
    assert!(o.stood);

    // The trace agrees, step by step, with the success test of docs/model.md §3.6.
    let rows = feasibility::trace(&pl, &st, &f.controller);
    assert_eq!(rows.len(), 1000);
    let last = &rows[900..];
    assert!(last
        .iter()
        .all(|(_, o, _, _)| o.head_height as f64 >= 0.9 * p.total_length()));
    let (_, end, _, contacts) = rows[rows.len() - 1];
    assert_eq!(contacts & (batch::HEAD | batch::HIP | batch::KNEE), 0);
    assert!(end.hip_height > 0.9, "hip at {:.3} m", end.hip_height);
}

#[test]
fn crouch_controller_stands() {
    assert_stands("crouch_controller.json", Start::Crouch);
}

#[test]
fn seated_controller_stands_under_the_defaults() {
    assert_stands("standup_controller.json", Start::Seated);
}

#[test]
fn seated_controller_has_margin() {
    let f = load("standup_controller.json");
    let p = RobotParams::default();
    let deg = std::f64::consts::PI / 180.0;
    let (stood, total) = feasibility::margin(&p, Start::Seated, &f.controller, 2.0 * deg, 4, 7);
    assert_eq!(total, 8);
    assert!(stood >= 6, "only {stood}/{total} perturbed replays stood");
}

/// The perturbed starts are seeded (the same seed gives the same starts, another seed others),
/// each is placed and settled at rest, and the margin counts the four set-point shifts plus
/// the replays from exactly those starts.
#[test]
fn the_margin_counts_the_shifts_and_the_seeded_perturbed_starts() {
    let f = load("standup_controller.json");
    let p = RobotParams::default();
    let deg = std::f64::consts::PI / 180.0;
    let starts = feasibility::perturbed_starts(&p, Start::Seated, 3.0 * deg, 6, 11);
    assert_eq!(starts.len(), 6);
    assert_eq!(
        starts,
        feasibility::perturbed_starts(&p, Start::Seated, 3.0 * deg, 6, 11)
    );
    let other = feasibility::perturbed_starts(&p, Start::Seated, 3.0 * deg, 6, 12);
    assert!(starts.iter().zip(&other).all(|(a, b)| a != b));
    let pl = Plant::new(&p, Switches::default());
    let nominal = feasibility::start_state(&p, &pl, Start::Seated);
    for s in &starts {
        assert_ne!(*s, nominal);
        let o = batch::observe(&pl, s);
        assert!(o.dtheta1.abs() < 1e-2 && o.dtheta2.abs() < 1e-2 && o.dpitch.abs() < 1e-2);
    }
    let (shifts, four) = feasibility::margin(&p, Start::Seated, &f.controller, 3.0 * deg, 0, 11);
    assert_eq!(four, 4);
    let from_starts = starts
        .iter()
        .filter(|s| feasibility::replay(&pl, s, &f.controller).stood)
        .count();
    assert_eq!(
        feasibility::margin(&p, Start::Seated, &f.controller, 3.0 * deg, 6, 11),
        (shifts + from_starts, 10)
    );
}

/// A rise from the seated x(0) exists on the default plant that the learners' `learned`
/// measure would accept: the kept robust controller (found by `standup feasibility
/// --robust-deg 3 --robust-starts N`, docs/experiments.md "A rise from perturbed starts")
/// stands from x(0) and from at least 80 % of 128 starts perturbed by up to ±3°, drawn from a
/// stream its search never saw (107 of 128 when kept).
#[test]
fn a_rise_stands_from_four_in_five_perturbed_starts() {
    assert_stands("robust_standup_controller.json", Start::Seated);
    let f = load("robust_standup_controller.json");
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let deg = std::f64::consts::PI / 180.0;
    let starts = feasibility::perturbed_starts(&p, Start::Seated, 3.0 * deg, 128, 1);
    let stood = starts
        .iter()
        .filter(|s| feasibility::replay(&pl, s, &f.controller).stood)
        .count();
    assert!(
        stood * 5 >= 128 * 4,
        "{stood} of 128 perturbed starts stood"
    );
    // The first kept rise, searched from x(0) alone, holds from fewer.
    let old = load("standup_controller.json");
    let old_stood = starts
        .iter()
        .filter(|s| feasibility::replay(&pl, s, &old.controller).stood)
        .count();
    assert!(old_stood < stood, "{old_stood} against {stood}");
}

/// Stage B's final rise (from the last sub-goal, (211°, −155°, 5°), at rest) has a rise that
/// holds from nearly every start perturbed by up to ±3°: the kept controller, found by one
/// search scored from 16 perturbed starts (`final_rise_controller.json`, docs/learning.md),
/// stands from its start and from at least 60 of 64 held-out starts (63 when kept).
#[test]
fn the_final_rise_stands_from_nearly_every_perturbed_start() {
    let f = load("final_rise_controller.json");
    let mut p = RobotParams::default();
    apply_overrides(&mut p, &f.overrides);
    let deg = std::f64::consts::PI / 180.0;
    assert!((p.initial_hip - 211.0 * deg).abs() < 1e-9);
    let pl = Plant::new(&p, Switches::default());
    let st = feasibility::start_state(&p, &pl, Start::Seated);
    assert!(feasibility::replay(&pl, &st, &f.controller).stood);
    let stood = feasibility::perturbed_starts(&p, Start::Seated, 3.0 * deg, 64, 1)
        .iter()
        .filter(|s| feasibility::replay(&pl, s, &f.controller).stood)
        .count();
    assert!(stood >= 60, "{stood} of 64 perturbed starts stood");
}

#[test]
fn sitting_still_does_not_stand() {
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let st = feasibility::start_state(&p, &pl, Start::Seated);
    let hold = feasibility::Controller {
        keyframes: vec![feasibility::Keyframe {
            duration: 10.0,
            hip: p.initial_hip,
            knee: p.initial_knee,
        }],
        interpolate: false,
        feedback: None,
        range: feasibility::CommandRange::actor_default(),
        max_flight: None,
    };
    let o = feasibility::replay(&pl, &st, &hold);
    assert!(!o.stood);
    assert_eq!(o.failure, 0);
    assert!(o.min_head_final < 0.6, "head {:.3}", o.min_head_final);
    assert!(o.score < 0.1, "score {:.3}", o.score);
}

#[test]
fn set_param_accepts_degrees_and_rejects_unknown_fields() {
    let mut p = RobotParams::default();
    feasibility::set_param(&mut p, "friction", "1.5").unwrap();
    assert_eq!(p.friction, 1.5);
    feasibility::set_param(&mut p, "knee_min", "-170deg").unwrap();
    assert!((p.knee_min + 170f64.to_radians()).abs() < 1e-12);
    assert!(feasibility::set_param(&mut p, "no_such_field", "1").is_err());
    assert!(feasibility::set_param(&mut p, "friction", "-1").is_err());
}

#[test]
fn the_kept_rise_hops_and_a_longer_trunk_rises_without_leaving_the_ground() {
    // The kept controller (trunk 0.5 m) stands by hopping: with airborne spells limited to
    // 0.05 s, the same controller fails at its first long flight.
    let f = load("standup_controller.json");
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let st = feasibility::start_state(&p, &pl, Start::Seated);
    let rows = feasibility::trace(&pl, &st, &f.controller);
    let longest_flight = |rows: &[feasibility::TraceRow]| {
        let (mut run, mut best) = (0usize, 0usize);
        for (_, _, _, c) in rows {
            run = if *c == 0 { run + 1 } else { 0 };
            best = best.max(run);
        }
        best as f64 * feasibility::DT_CONTROL
    };
    let hop = longest_flight(&rows);
    assert!(hop > 0.2, "longest flight {hop:.2} s");
    let free = feasibility::replay(&pl, &st, &f.controller);
    assert!((free.longest_flight - hop).abs() < 1e-9, "{free:?}");
    let limited = feasibility::Controller {
        max_flight: Some(0.05),
        ..f.controller.clone()
    };
    let o = feasibility::replay(&pl, &st, &limited);
    assert!(!o.stood);
    assert_eq!(o.failure, u32::MAX, "a flight, not a contact, ends it");
    let first_flight_end = rows
        .iter()
        .scan(0usize, |run, (t, _, _, c)| {
            *run = if *c == 0 { *run + 1 } else { 0 };
            Some((*t, *run))
        })
        .find(|&(_, run)| run == 6)
        .map(|(t, _)| t)
        .unwrap();
    let fell = o.fall_time.unwrap();
    assert!(
        (fell - first_flight_end).abs() < 1e-9,
        "{fell} vs {first_flight_end}"
    );

    // Found under --max-flight 0.05 with a 0.7-m trunk: it stands under that limit, and its
    // longest spell with no contact is within it.
    let g = load("flightfree_trunk07_controller.json");
    assert_eq!(g.controller.max_flight, Some(0.05));
    let mut q = RobotParams::default();
    apply_overrides(&mut q, &g.overrides);
    assert_eq!(q.trunk_length, 0.7);
    let pl = Plant::new(&q, Switches::default());
    let st = feasibility::start_state(&q, &pl, Start::Seated);
    let o = feasibility::replay(&pl, &st, &g.controller);
    assert!(o.stood, "{o:?}");
    assert!(o.min_head_final >= standing_height(&q));
    let rows = feasibility::trace(&pl, &st, &g.controller);
    assert_eq!(rows.len(), 1000);
    assert!(longest_flight(&rows) <= 0.05 + 1e-9);
    assert!((o.longest_flight - longest_flight(&rows)).abs() < 1e-9);
    // The same rise with the default 0.5-m trunk does not stand.
    let pl5 = Plant::new(&p, Switches::default());
    let st5 = feasibility::start_state(&p, &pl5, Start::Seated);
    assert!(!feasibility::replay(&pl5, &st5, &g.controller).stood);
}

/// Apply a fixture's `robot.FIELD=VALUE` overrides.
fn apply_overrides(p: &mut RobotParams, sets: &[String]) {
    for s in sets {
        let (k, v) = s.split_once('=').unwrap();
        feasibility::set_param(p, k.strip_prefix("robot.").unwrap(), v).unwrap();
    }
}

/// `standup feasibility` reports in words and units, with no program-internal notation.
#[test]
fn the_command_reports_in_words_and_units() {
    let fixture = format!(
        "{}/tests/fixtures/standup_controller.json",
        env!("CARGO_MANIFEST_DIR")
    );
    let run = |args: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_standup"))
            .args(args)
            .env("XDG_RUNTIME_DIR", std::env::temp_dir())
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap() + &String::from_utf8(o.stderr).unwrap()
    };
    let replay = run(&["feasibility", "--replay", &fixture]);
    assert!(
        replay.contains("stood: yes; no fall; highest hip"),
        "{replay}"
    );
    assert!(
        replay.contains(" m; lowest head over the final 1 s "),
        "{replay}"
    );
    let search = run(&[
        "feasibility",
        "--evals",
        "6",
        "--population",
        "3",
        "--elite",
        "1",
        "--progress-every",
        "1",
    ]);
    assert!(
        search.contains("search from the seated start, feedback controllers, 6 evaluations"),
        "{search}"
    );
    assert!(search.contains("best: stood: no; fell at "), "{search}");
    assert!(search.contains("no evaluation stood"), "{search}");
    for internal in ["Some(", "None", "Seated", "Feedback"] {
        assert!(!search.contains(internal), "{internal} in {search}");
    }
    // The help states the defaults the search uses.
    let help = run(&["feasibility", "--help"]);
    assert!(
        help.contains("default −30,160") && help.contains("default −155,5"),
        "{help}"
    );
}
