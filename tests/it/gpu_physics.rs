//! The WGSL plant against the Rust f32 plant (learning off), on whatever adapter wgpu finds;
//! in CI that is Mesa's lavapipe. These tests fail, not skip, when no adapter exists.

use standup::gpu::{self, GpuContext, GpuPhysics};
use standup::robot::{self, batch, Plant, RobotParams, RobotState, Switches};

#[test]
fn every_shader_file_validates_offline() {
    let sources = gpu::shader_sources();
    assert!(!sources.is_empty());
    for (name, src) in sources {
        if let Err(e) = gpu::validate_wgsl(&src) {
            panic!("{name} does not validate:\n{e}");
        }
    }
}

/// 64 robots from the seated pose (not yet settled): 0.5 s settle holding it, then 1.5 s
/// towards per-learner set-points that throw them about (contacts made and broken, slips,
/// saturated torques, stops), with a few per-learner robot parameters varied too.
fn population() -> (Vec<Plant>, Vec<RobotState>, Vec<[f32; 2]>) {
    let deg = std::f32::consts::PI / 180.0;
    let mut plants = Vec::new();
    let mut states = Vec::new();
    let mut set_points = Vec::new();
    for i in 0..64 {
        let p = RobotParams {
            trunk_length: 0.4 + 0.2 * (i % 3) as f64 / 2.0,
            friction: [0.6, 1.0, 1.5][i % 3],
            ..RobotParams::default()
        };
        let pl = Plant::new(&p, Switches::default());
        states.push(robot::place(
            &pl,
            150.0 * deg,
            -120.0 * deg,
            -30.0 * deg,
            0.0,
        ));
        plants.push(pl);
        let a = i as f32 / 63.0;
        set_points.push([
            (-30.0 + 190.0 * a) * deg,
            (5.0 - 160.0 * (1.0 - a * a)) * deg,
        ]);
    }
    (plants, states, set_points)
}

#[test]
fn gpu_and_cpu_trajectories_agree_over_two_seconds_with_contact() {
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let (plants, mut cpu, set_points) = population();
    let hold: Vec<[f32; 2]> = cpu
        .iter()
        .zip(&plants)
        .map(|(s, p)| {
            let o = batch::observe(p, s);
            [o.theta1, o.theta2]
        })
        .collect();
    let settle = GpuPhysics::new(ctx, &plants, &cpu, &hold).unwrap();
    // Settle phase: 0.5 s in 10-ms dispatches.
    let mut worst = 0.0f32;
    let mut compare = |cpu: &[RobotState], gpu: &[RobotState]| {
        for (c, g) in cpu.iter().zip(gpu) {
            for k in 2..5 {
                worst = worst.max((c.q[k] - g.q[k]).abs());
            }
        }
    };
    for _ in 0..50 {
        settle.advance(10);
        for ((s, p), t) in cpu.iter_mut().zip(&plants).zip(&hold) {
            batch::advance(p, s, *t, 10);
        }
        compare(&cpu, &settle.states());
    }
    // Then 1.5 s towards the new set-points, from the GPU's own settled states.
    let settled = settle.states();
    let swing = GpuPhysics::new(settle.ctx, &plants, &settled, &set_points).unwrap();
    let mut touched = 0u32;
    for _ in 0..150 {
        swing.advance(10);
        for ((s, p), t) in cpu.iter_mut().zip(&plants).zip(&set_points) {
            batch::advance(p, s, *t, 10);
        }
        let g = swing.states();
        compare(&cpu, &g);
        touched |= g.iter().fold(0, |m, s| m | s.touched);
    }
    // Both sides run the same f32 operations in the same order; they part only where sin,
    // cos and sqrt round differently (and, on hardware, where the compiler contracts a·b + c
    // into one FMA), and 2 s of stiff contact amplify that. On lavapipe, whose sin and cos
    // are within an ulp or two of the CPU's (about 1e-7 on these angles), the largest
    // difference measured is 8.3e-6 rad: a growth of about 70 over the per-operation
    // difference. The software bound, 1e-4, is 12 times that. WGSL lets hardware sin and cos
    // err by 2^-11 = 4.9e-4 (absolute, on [−π, π]): at the same growth that is 0.034 rad,
    // and the hardware bound is 0.05 rad.
    let bound = if standup::train::is_software(&swing.ctx.info) {
        1e-4
    } else {
        0.05
    };
    println!("largest angle difference GPU vs CPU over 2 s: {worst:e} rad (bound {bound:e})");
    assert!(
        worst < bound,
        "largest angle difference {worst} rad (> {bound:e})"
    );
    assert_eq!(
        touched & 0b11111 & !0b100,
        0b11011,
        "heel, toe, hip and head all touched"
    );
    let fell = cpu.iter().filter(|s| s.failure != 0).count();
    assert!(
        fell > 0 && fell < 64,
        "{fell} of 64 fell: the set exercises both outcomes"
    );
}

#[test]
fn same_input_same_device_gives_identical_results() {
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let (plants, states, set_points) = population();
    let a = GpuPhysics::new(ctx, &plants, &states, &set_points).unwrap();
    a.advance(500);
    let first = a.states();
    let b = GpuPhysics::new(a.ctx, &plants, &states, &set_points).unwrap();
    b.advance(500);
    assert_eq!(
        bytemuck::cast_slice::<_, u8>(&first),
        bytemuck::cast_slice::<_, u8>(&b.states())
    );
}
