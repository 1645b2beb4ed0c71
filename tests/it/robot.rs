//! The plant against physics: conservation laws, the f64 reference, rest and fall behaviour,
//! force limits (docs/model.md §3).

use nalgebra::Vector5;
use standup::robot::batch::{self, HEAD, HIP};
use standup::robot::reference::{Forces, Model, State};
use standup::robot::{self, Plant, RobotParams, RobotState, Switches};

const DEG: f64 = std::f64::consts::PI / 180.0;

fn free_flight() -> Switches {
    Switches {
        gravity: true,
        contact: false,
        servo: false,
    }
}

/// A tumbling robot in the air: every joint and the base move, and (checked) no joint stop is
/// touched over 2 s, so no dissipation is expected.
fn tumbling_state() -> State {
    let mut s = State::at_pose(30.0 * DEG, -40.0 * DEG, 10.0 * DEG, 0.0, 2.0);
    // (ẋ, ẏ, φ̇S, φ̇H, φ̇T): pitch 0.3 rad/s, knee −0.5 rad/s, hip +1 rad/s.
    s.qd = Vector5::new(0.4, 1.5, 0.3, -0.2, 0.8);
    s
}

fn within_stops(p: &RobotParams, s: &State) -> bool {
    let hip = s.q[4] - s.q[3];
    let knee = s.q[3] - s.q[2];
    hip > p.hip_min && hip < p.hip_max && knee > p.knee_min && knee < p.knee_max
}

#[test]
fn free_flight_conserves_energy_with_gravity() {
    let p = RobotParams::default();
    let m = Model::new(&p);
    let sw = free_flight();
    let mut s = tumbling_state();
    let e0 = m.energy(&s, sw);
    let mut worst = 0.0f64;
    for _ in 0..2000 {
        m.step(&mut s, [0.0, 0.0], sw);
        assert!(within_stops(&p, &s), "a joint stop was touched");
        worst = worst.max((m.energy(&s, sw) - e0).abs() / e0.abs());
    }
    assert!(worst < 1e-6, "relative energy drift {worst:e}");
}

#[test]
fn momentum_is_conserved_without_gravity_even_with_servo_torques() {
    let p = RobotParams::default();
    let m = Model::new(&p);
    let sw = Switches {
        gravity: false,
        contact: false,
        servo: true,
    };
    let mut s = tumbling_state();
    let (p0, l0) = m.momentum(&s);
    // Internal torques from a moving set-point; they must not change the total momenta (RK4
    // keeps these invariants to its truncation error, ~1e-9 relative here).
    for k in 0..2000 {
        let t = k as f64 * p.dt_sim;
        let target = [1.0 + 0.5 * (3.0 * t).sin(), -1.0 + 0.4 * (2.0 * t).cos()];
        m.step(&mut s, target, sw);
        let (pk, lk) = m.momentum(&s);
        assert!(
            (pk - p0).norm() < 1e-7 * p0.norm(),
            "linear momentum {pk} vs {p0}"
        );
        assert!(
            (lk - l0).abs() < 1e-7 * l0.abs(),
            "angular momentum {lk} vs {l0}"
        );
    }
    // The motion was not trivial: the joints moved.
    assert!((s.q[4] - s.q[3] - 30.0 * DEG).abs() > 0.1);
}

/// Joint and pitch angles (θ1, θ2, θp) of the reference and of the f32 state.
fn angles_ref(s: &State) -> [f64; 3] {
    [s.q[4] - s.q[3], s.q[3] - s.q[2], s.q[2]]
}

fn angles_f32(s: &RobotState) -> [f64; 3] {
    [
        (s.q[4] - s.q[3]) as f64,
        (s.q[3] - s.q[2]) as f64,
        s.q[2] as f64,
    ]
}

fn to_f32(s: &State) -> RobotState {
    let mut st = RobotState::default();
    for i in 0..5 {
        st.q[i] = s.q[i] as f32;
        st.qd[i] = s.qd[i] as f32;
    }
    st
}

#[test]
fn batched_f32_tracks_the_f64_reference_in_free_flight() {
    let p = RobotParams::default();
    let m = Model::new(&p);
    let sw = free_flight();
    let pl = Plant::new(&p, sw);
    let mut s = tumbling_state();
    let mut st = to_f32(&s);
    let mut worst = 0.0f64;
    for _ in 0..1000 {
        m.step(&mut s, [0.0, 0.0], sw);
        batch::substep(&pl, &mut st, [0.0, 0.0]);
        for (a, b) in angles_ref(&s).iter().zip(angles_f32(&st)) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-3, "angle error {worst:e} rad");
}

#[test]
fn batched_f32_tracks_the_f64_reference_through_the_settle_phase() {
    let p = RobotParams::default();
    let m = Model::new(&p);
    let sw = Switches::default();
    let pl = Plant::new(&p, sw);
    let mut st = robot::place(
        &pl,
        p.initial_hip as f32,
        p.initial_knee as f32,
        p.initial_pitch as f32,
        0.0,
    );
    let mut s = State::at_pose(
        p.initial_hip,
        p.initial_knee,
        p.initial_pitch,
        0.0,
        st.q[1] as f64,
    );
    let target = [p.initial_hip, p.initial_knee];
    let target32 = robot::initial_target(&p);
    let n = (p.settle_time / p.dt_sim).round() as usize;
    let mut worst = 0.0f64;
    for _ in 0..n {
        m.step(&mut s, target, sw);
        batch::substep(&pl, &mut st, target32);
        for (a, b) in angles_ref(&s).iter().zip(angles_f32(&st)) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-3, "angle error {worst:e} rad");
    // The settle really moved through contact: the robot tipped back onto its hip.
    assert!(st.touching & HIP != 0, "hip on the floor after settling");
    assert!((s.q[2] - p.initial_pitch).abs() > 2.0 * DEG);
}

#[test]
fn seated_start_settles_and_stays_at_rest_for_ten_seconds() {
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let mut st = robot::initial_state(&p, &pl);
    let start = st;
    let target = robot::initial_target(&p);
    let mut max_rate = 0.0f32;
    for _ in 0..1000 {
        batch::advance(&pl, &mut st, target, 10);
        max_rate = st.qd.iter().fold(max_rate, |m, v| m.max(v.abs()));
    }
    assert!(max_rate < 5e-3, "largest rate over 10 s: {max_rate}");
    for i in 0..5 {
        assert!(
            (st.q[i] - start.q[i]).abs() < 1e-3,
            "coordinate {i} drifted"
        );
    }
    assert_eq!(st.failure, 0);
    // It rests on the heel and the hip, as docs/model.md §3.5 says.
    assert_eq!(st.touching & (HEAD | HIP), HIP);
}

#[test]
fn upright_posture_held_by_the_servo_stays_up() {
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let mut st = robot::place(&pl, 0.0, 0.0, 0.0, 0.0);
    let standing = robot::standing_height(&p) as f32;
    for _ in 0..1000 {
        batch::advance(&pl, &mut st, [0.0, 0.0], 10);
        let o = batch::observe(&pl, &st);
        assert!(o.head_height > standing, "head fell to {}", o.head_height);
    }
    assert_eq!(st.failure, 0);
    let o = batch::observe(&pl, &st);
    assert!(o.com_offset.abs() < 0.02);
}

#[test]
fn upright_without_servo_falls_and_the_failure_rule_fires() {
    let p = RobotParams::default();
    let pl = Plant::new(
        &p,
        Switches {
            servo: false,
            ..Switches::default()
        },
    );
    // Upright with the trunk 2° forward: the limp joints buckle.
    let mut st = robot::place(&pl, (2.0 * DEG) as f32, 0.0, 0.0, 0.0);
    let mut fell_at = None;
    for k in 0..1000 {
        batch::advance(&pl, &mut st, [0.0, 0.0], 10);
        if st.failure != 0 {
            fell_at = Some(k);
            break;
        }
    }
    let k = fell_at.expect("the limp robot never fell");
    assert!(k > 10, "fell implausibly fast, at step {k}");
    assert!(st.failure & (HEAD | HIP) != 0);
    assert_eq!(st.hip_lifted, 1);
}

#[test]
fn torques_stay_within_limits_and_contact_forces_never_pull() {
    let p = RobotParams::default();
    let m = Model::new(&p);
    let sw = Switches::default();
    let pl = Plant::new(&p, sw);
    // Violent set-point changes from the seated start: saturating torques, impacts, slips.
    let mut st = robot::initial_state(&p, &pl);
    let mut s = State {
        q: Vector5::from_iterator(st.q.iter().map(|&v| v as f64)),
        qd: Vector5::from_iterator(st.qd.iter().map(|&v| v as f64)),
        anchor: [None; 5],
    };
    m.update_anchors(&mut s);
    let mut saturated = 0;
    let mut touching_steps = 0;
    for k in 0..3000 {
        let phase = (k / 300) % 4;
        let target = [[170.0, -160.0], [-30.0, 5.0], [90.0, -150.0], [0.0, 0.0]][phase]
            .map(|d: f64| d * DEG);
        let f: Forces = m.step(&mut s, target, sw);
        batch::substep(&pl, &mut st, target.map(|v| v as f32));
        for (i, lim) in [p.hip_torque_max, p.knee_torque_max].iter().enumerate() {
            assert!(f.servo[i].abs() <= lim + 1e-9);
            assert!((st.tau[i] as f64).abs() <= lim * (1.0 + 1e-6));
            if (f.servo[i].abs() - lim).abs() < 1e-9 {
                saturated += 1;
            }
        }
        for i in 0..5 {
            assert!(f.normal[i] >= 0.0, "normal force pulls: {}", f.normal[i]);
            assert!(f.tangential[i].abs() <= p.friction * f.normal[i] + 1e-9);
            if f.normal[i] > 0.0 {
                touching_steps += 1;
            }
        }
    }
    assert!(saturated > 100, "the torque limits were never reached");
    assert!(touching_steps > 1000, "the robot barely touched the ground");
}

#[test]
fn observables_match_the_geometry_of_the_seated_pose() {
    // docs/model.md §2: at (150°, −120°, −30°) the hip is exactly on the foot's level, 0.5 m behind,
    // the trunk vertical, the head 0.5 m above the hip, the CoM 1/3 m behind the foot.
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let st = RobotState::at_pose(
        (150.0 * DEG) as f32,
        (-120.0 * DEG) as f32,
        (-30.0 * DEG) as f32,
        0.0,
        0.0,
    );
    let o = batch::observe(&pl, &st);
    assert!(o.hip_height.abs() < 1e-6);
    assert!((o.head_height - 0.5).abs() < 1e-6);
    assert!((o.com_offset + 1.0 / 3.0).abs() < 1e-6);
    assert!(
        (batch::lowest_point(&pl, &st) + 0.05).abs() < 1e-6,
        "heel 5 cm below"
    );
}

/// `batch::advance` carries each sub-step's sines and cosines into the next one; it must give
/// the bits of calling `batch::substep` n times, here through the seated start's contacts, a
/// lift and a fall (touching, anchors, failure flags included).
#[test]
fn advance_equals_repeated_substeps_bit_for_bit() {
    let p = RobotParams::default();
    let pl = Plant::new(&p, Switches::default());
    let start = robot::initial_state(&p, &pl);
    let (mut a, mut b) = (start, start);
    let targets = [[3.5f32, -2.6], [1.0, -0.3], [0.0, 0.0], [2.8, -2.7]];
    for k in 0..200 {
        let t = targets[(k / 50) % targets.len()];
        batch::advance(&pl, &mut a, t, 10);
        for _ in 0..10 {
            batch::substep(&pl, &mut b, t);
        }
        assert_eq!(
            bytemuck::bytes_of(&a),
            bytemuck::bytes_of(&b),
            "control step {k}"
        );
    }
    assert_ne!(a.q, start.q);
    assert_ne!(a.touched, 0);
}

/// `batch::advance_lanes` steps eight robots side by side, one per vector lane; every robot
/// must end with the bits `batch::advance` gives it alone, through everything the equations
/// branch on: new, held and slipping contacts, joint stops, a lift-off, falls, the knee's
/// failure flag, an angle beyond the polynomial sin/cos range, a non-finite state, and the
/// other integrator.
#[test]
fn eight_robots_in_lanes_equal_each_robot_alone_bit_for_bit() {
    use standup::robot::lane::LANES;
    let p = RobotParams::default();
    for (semi, fail_on_knee) in [(false, false), (true, true)] {
        let mut p = p.clone();
        if semi {
            p.integrator = standup::robot::Integrator::SemiImplicitEuler;
        }
        p.fail_on_knee = fail_on_knee;
        let pl = Plant::new(&p, Switches::default());
        let seated = robot::initial_state(&p, &pl);
        let mut alone: [RobotState; LANES] = std::array::from_fn(|l| {
            let mut s = seated;
            match l {
                // Seated, in contact; different set-points below.
                0..=2 => {}
                // Dropped from 0.3 m with a spin: new contacts and slips on landing.
                3 => {
                    s = RobotState::at_pose(0.5, -2.0, 0.2, 0.0, 0.6);
                    s.qd = [1.5, -0.5, 4.0, -6.0, 8.0];
                }
                // Driven into the knee stop.
                4 => s.qd[3] = 40.0,
                // An angle past the polynomial range.
                5 => {
                    s.q[2] += 9000.0 * std::f32::consts::TAU;
                    s.q[3] += 9000.0 * std::f32::consts::TAU;
                    s.q[4] += 9000.0 * std::f32::consts::TAU;
                }
                // Sliding fast along the ground.
                6 => s.qd[0] = 3.0,
                // Not finite.
                _ => s.qd[2] = f32::NAN,
            }
            s
        });
        let mut lanes = alone;
        let targets = [
            [3.5f32, -2.6],
            [1.0, -0.3],
            [0.0, 0.0],
            [2.8, -2.7],
            [-0.6, -2.9],
        ];
        for k in 0..300 {
            let t: [[f32; 2]; LANES] =
                std::array::from_fn(|l| targets[(k / 40 + l) % targets.len()]);
            for l in 0..LANES {
                batch::advance(&pl, &mut alone[l], t[l], 10);
            }
            batch::advance_lanes(&pl, &mut lanes, &t, 10);
            for l in 0..LANES {
                assert_eq!(
                    bytemuck::bytes_of(&lanes[l]),
                    bytemuck::bytes_of(&alone[l]),
                    "semi-implicit {semi}, control step {k}, lane {l}"
                );
            }
        }
        // The branches were taken: contacts, falls, a lift-off, non-finite values.
        assert!(alone.iter().any(|s| s.failure != 0));
        assert!(alone.iter().any(|s| s.hip_lifted != 0));
        assert!(alone.iter().all(|s| s.touched != 0));
        assert!(!alone[7].is_finite());
    }
}

/// The plant's sines and cosines (`batch::sincos_fast`) are within 1e-7 of the exact values
/// on every 64th f32 of |x| ≤ `SINCOS_FAST_MAX` (libm's `sinf` itself is within 6e-8 there),
/// and are `sin_cos` beyond it.
#[test]
fn sincos_fast_is_within_1e_7_of_the_exact_values() {
    let max = batch::SINCOS_FAST_MAX;
    let mut worst = (0.0f64, 0.0f32);
    let mut n = 0u64;
    let mut bits = 0u32;
    loop {
        let a = f32::from_bits(bits);
        if a > max {
            break;
        }
        for x in [a, -a] {
            let (s, c) = batch::sincos_fast(x);
            let e = (s as f64 - (x as f64).sin())
                .abs()
                .max((c as f64 - (x as f64).cos()).abs());
            if e > worst.0 {
                worst = (e, x);
            }
            n += 1;
        }
        bits += 64;
    }
    assert!(n > 30_000_000, "{n} values");
    eprintln!("sincos worst {:e} at {}", worst.0, worst.1);
    assert!(worst.0 <= 1e-7, "worst error {:e} at {}", worst.0, worst.1);
    for x in [max * 1.5, -1.0e6, 3.0e9] {
        assert_eq!(batch::sincos_fast(x), x.sin_cos());
    }
    assert_eq!(batch::sincos_fast(0.0), (0.0, 1.0));
    assert!(batch::sincos_fast(f32::NAN).0.is_nan());
}
