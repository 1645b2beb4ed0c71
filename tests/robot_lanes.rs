//! The eight-lane plant against the scalar f32 plant, robot by robot.

use standup::robot::{self, batch, lanes, Plant, RobotParams, RobotState, Switches};

fn group(pl: &Plant, n: usize) -> (Vec<RobotState>, Vec<[f32; 2]>) {
    let deg = std::f32::consts::PI / 180.0;
    let p = RobotParams::default();
    let start = robot::initial_state(&p, pl);
    let states = (0..n)
        .map(|i| {
            if i % 3 == 2 {
                robot::place(pl, (5.0 * i as f32) * deg, -10.0 * deg, 0.0, 0.3)
            } else {
                start
            }
        })
        .collect();
    let targets = (0..n)
        .map(|i| {
            let a = i as f32 / 7.0;
            [(-30.0 + 235.0 * a) * deg, (5.0 - 160.0 * (1.0 - a)) * deg]
        })
        .collect();
    (states, targets)
}

fn compare(n: usize, semi_implicit: bool) {
    let p = RobotParams {
        integrator: if semi_implicit {
            robot::Integrator::SemiImplicitEuler
        } else {
            robot::Integrator::Rk4
        },
        ..RobotParams::default()
    };
    let pl = Plant::new(&p, Switches::default());
    let (mut lane_states, targets) = group(&pl, n);
    let mut scalar = lane_states.clone();
    let mut worst = 0.0f32;
    let mut touched = 0;
    for _ in 0..150 {
        lanes::advance(&pl, &mut lane_states, &targets, 10);
        for (s, t) in scalar.iter_mut().zip(&targets) {
            batch::advance(&pl, s, *t, 10);
        }
        for (a, b) in lane_states.iter().zip(&scalar) {
            for k in 0..5 {
                worst = worst.max((a.q[k] - b.q[k]).abs());
            }
            assert_eq!(a.failure != 0, b.failure != 0, "the same robots fall");
            touched |= a.touched;
        }
    }
    assert!(
        worst < 1e-3,
        "{n} lanes: largest coordinate difference {worst}"
    );
    assert_eq!(
        touched & 0b11011,
        0b11011,
        "heel, toe, hip and head all touched"
    );
}

#[test]
fn eight_lanes_track_the_scalar_plant_through_contact() {
    compare(8, false);
    compare(8, true);
}

#[test]
fn a_partial_group_tracks_the_scalar_plant() {
    compare(3, false);
}

#[test]
fn a_robot_gets_the_same_result_whatever_shares_its_group() {
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let (states, targets) = group(&pl, 8);
    let mut full = states.clone();
    lanes::advance(&pl, &mut full, &targets, 500);
    let mut alone = vec![states[5]];
    lanes::advance(&pl, &mut alone, &targets[5..6], 500);
    assert_eq!(bytemuck::bytes_of(&alone[0]), bytemuck::bytes_of(&full[5]));
}
