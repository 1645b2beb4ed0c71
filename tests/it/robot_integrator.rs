//! Integrator accuracy, measured: the numbers quoted in `src/robot/batch.rs` come from here
//! (`cargo test --release --test it robot_integrator -- --nocapture`).

use nalgebra::Vector5;
use standup::robot::reference::{Model, State};
use standup::robot::{Integrator, RobotParams, Switches};

const DEG: f64 = std::f64::consts::PI / 180.0;

fn params(integrator: Integrator, dt_sim: f64) -> RobotParams {
    RobotParams {
        integrator,
        dt_sim,
        ..RobotParams::default()
    }
}

/// Relative energy drift over 2 s of free flight with gravity.
fn free_flight_drift(p: &RobotParams) -> f64 {
    let m = Model::new(p);
    let sw = Switches {
        gravity: true,
        contact: false,
        servo: false,
    };
    let mut s = State::at_pose(30.0 * DEG, -40.0 * DEG, 10.0 * DEG, 0.0, 2.0);
    s.qd = Vector5::new(0.4, 1.5, 0.3, -0.2, 0.8);
    let e0 = m.energy(&s, sw);
    let n = (2.0 / p.dt_sim).round() as usize;
    let mut worst = 0.0f64;
    for _ in 0..n {
        m.step(&mut s, [0.0, 0.0], sw);
        worst = worst.max((m.energy(&s, sw) - e0).abs() / e0.abs());
    }
    worst
}

/// Joint and pitch angles every 10 ms over 2 s of a servo swing from the seated pose, with
/// contacts, stick and slip: settle 0.5 s, then a fast swing of both joints.
fn swing(p: &RobotParams) -> Vec<[f64; 3]> {
    let m = Model::new(p);
    let sw = Switches::default();
    let mut s = State::at_pose(p.initial_hip, p.initial_knee, p.initial_pitch, 0.0, 0.05);
    let per = (0.01 / p.dt_sim).round() as usize;
    let mut out = Vec::new();
    for k in 0..(2.5 / p.dt_sim).round() as usize {
        let t = k as f64 * p.dt_sim;
        let target = if t < 0.5 {
            [p.initial_hip, p.initial_knee]
        } else {
            [170.0 * DEG, -155.0 * DEG]
        };
        m.step(&mut s, target, sw);
        if (k + 1) % per == 0 {
            out.push([s.q[4] - s.q[3], s.q[3] - s.q[2], s.q[2]]);
        }
    }
    out
}

fn max_error(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |i| (x[i] - y[i]).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn rk4_is_accurate_where_semi_implicit_euler_is_not() {
    let rk4 = params(Integrator::Rk4, 1e-3);
    let sie = params(Integrator::SemiImplicitEuler, 1e-3);
    let drift_rk4 = free_flight_drift(&rk4);
    let drift_sie = free_flight_drift(&sie);
    let fine = swing(&params(Integrator::Rk4, 1e-4));
    let err_rk4 = max_error(&swing(&rk4), &fine);
    let err_rk4_half = max_error(&swing(&params(Integrator::Rk4, 5e-4)), &fine);
    let err_sie = max_error(&swing(&sie), &fine);
    // Same cost as RK4 at 1 ms: four force evaluations per millisecond.
    let err_sie_quarter = max_error(
        &swing(&params(Integrator::SemiImplicitEuler, 2.5e-4)),
        &fine,
    );
    println!("free flight 2 s, relative energy drift: rk4 {drift_rk4:.2e}, semi-implicit euler {drift_sie:.2e}");
    println!("contact swing 2.5 s vs rk4 0.1 ms, max angle error (rad): rk4 1 ms {err_rk4:.2e}, rk4 0.5 ms {err_rk4_half:.2e}, semi-implicit euler 1 ms {err_sie:.2e}, 0.25 ms {err_sie_quarter:.2e}");
    assert!(drift_rk4 < 1e-8);
    assert!(drift_sie > 100.0 * drift_rk4);
    assert!(
        err_rk4 < 1e-3,
        "rk4 at 1 ms is {err_rk4:e} rad off the 0.1 ms solution"
    );
    assert!(err_sie > err_rk4);
}
