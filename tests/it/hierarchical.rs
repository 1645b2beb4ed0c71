//! Experiment 2's sub-task switch: it happens at the step the completion test passes, the
//! next pair takes over from that state, on the CPU and the GPU backends alike.

use standup::gpu::GpuContext;
use standup::learner::{self, Hyper, Schedule};
use standup::population::gpu::GpuBackend;
use standup::population::{cpu::CpuBackend, Backend, Event, LearnerSpec, Population};
use standup::robot::{self, batch, Plant, RobotParams, Switches};
use standup::task::hierarchical::{FinalRule, Hierarchical, HierarchicalParams};
use standup::task::plain::PlainParams;

/// Sub-goals 1 and 2 at the settled start posture itself: sub-task 1 completes at the first
/// step and sub-task 2 at the second; the upright sub-task 3 then runs to the end.
fn task() -> Hierarchical {
    let p = RobotParams::default();
    let o = batch::observe(
        &Plant::new(&p, Switches::default()),
        &robot::initial_state(&p, &Plant::new(&p, Switches::default())),
    );
    let here = [o.theta1, o.theta2, o.pitch];
    let params = HierarchicalParams {
        subgoals: [here, here, [0.0, 0.0, 0.0]],
        ..HierarchicalParams::default()
    };
    Hierarchical::new(params, PlainParams::default(), p, 0.01).unwrap()
}

/// One trial of a learner that neither explores nor learns.
fn still(seed: u32) -> LearnerSpec {
    LearnerSpec {
        seed,
        hyper: Hyper {
            sigma0: 0.0,
            eta_v: 0.0,
            eta_a: 0.0,
            ..Hyper::default()
        },
        schedule: Schedule {
            trials: 1,
            stop_at_success: false,
            chunk: 1,
            eval_every: 0,
            ..Default::default()
        },
    }
}

fn population() -> Population<Hierarchical> {
    // No exploration and no learning: the robot holds still while sub-tasks pass.
    let specs: Vec<LearnerSpec> = (0..4).map(still).collect();
    Population::new(task(), &specs).unwrap()
}

fn check(backend: &mut dyn Backend<Hierarchical>) {
    let mut pop = population();
    backend.run(&mut pop, 5);
    for (i, c) in pop.counters.iter().enumerate() {
        assert_eq!(c.subtask, 2, "learner {i} is in the final sub-task");
        assert_eq!(c.step, 5);
        // Every pair has its first unit, seeded when it took over.
        assert!(
            c.units[..6].iter().all(|&u| u >= 1),
            "units {:?}",
            &c.units[..6]
        );
    }
    let events = pop.take_events();
    for i in 0..4 {
        let mine: Vec<Event> = events
            .iter()
            .filter(|(l, _)| *l == i)
            .map(|(_, e)| *e)
            .collect();
        assert_eq!(
            mine,
            vec![
                Event::SubtaskReached {
                    trial: 0,
                    subtask: 1,
                    step: 1
                },
                Event::SubtaskReached {
                    trial: 0,
                    subtask: 2,
                    step: 2
                },
            ],
            "{} learner {i}",
            backend.name()
        );
    }
}

#[test]
fn the_switch_happens_at_the_completion_step_on_the_cpu() {
    check(&mut CpuBackend::new(2).unwrap());
}

#[test]
fn the_switch_happens_at_the_completion_step_on_the_gpu() {
    let pop = population();
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    check(&mut GpuBackend::new(ctx, &pop).unwrap());
}

#[test]
fn holding_the_seat_under_the_default_subgoals_never_completes_sub_task_1() {
    let specs = [still(0)];
    let t = Hierarchical::new(
        HierarchicalParams::default(),
        PlainParams::default(),
        RobotParams::default(),
        0.01,
    )
    .unwrap();
    let mut pop = Population::new(t, &specs).unwrap();
    CpuBackend::new(1).unwrap().run(&mut pop, 1000);
    assert_eq!(pop.counters[0].best_subtask, 0);
    assert_eq!(pop.counters[0].trial, 1, "the one trial ran its 10 s");
}

/// Started upright and held there (learning off, the set-point map centred on (0, 0)), with
/// sub-goals 1 and 2 at that posture and the final sub-goal 30° of hip flexion away from it:
/// the robot stands, but outside the default final tube (F = e^{−0.27} − 1 = −0.24).
fn upright(final_sigma_s: Option<f32>, success: FinalRule) -> Population<Hierarchical> {
    let robot = RobotParams {
        initial_hip: 0.0,
        initial_knee: 0.0,
        initial_pitch: 0.0,
        ..RobotParams::default()
    };
    let plain = PlainParams {
        hip_mid: 0.0,
        knee_mid: 0.0,
        ..PlainParams::default()
    };
    let plant = Plant::new(&robot, Switches::default());
    let o = batch::observe(&plant, &robot::initial_state(&robot, &plant));
    let here = [o.theta1, o.theta2, o.pitch];
    let params = HierarchicalParams {
        subgoals: [here, here, [30f32.to_radians(), 0.0, 0.0]],
        final_sigma_s,
        success,
        ..HierarchicalParams::default()
    };
    let task = Hierarchical::new(params, plain, robot, 0.01).unwrap();
    let specs = [still(0)];
    Population::new(task, &specs).unwrap()
}

/// The one trial's successes and return.
fn outcome(
    pop: &mut Population<Hierarchical>,
    backend: &mut dyn Backend<Hierarchical>,
) -> (u32, f32) {
    backend.run(pop, 1000);
    let c = pop.counters[0];
    assert_eq!(c.trial, 1, "the trial ran its 10 s");
    assert_eq!(c.best_subtask, 2, "the final sub-task ran");
    (c.successes, c.trial_return)
}

/// Under the default rule the upright robot's trial does not succeed; under the head-height
/// rule it does; a final σ_s of 3 rad widens the final reward (F = −0.03) and with it the
/// tube. The same on both backends.
#[test]
fn the_final_reward_width_and_success_rule_apply_on_both_backends() {
    for (sigma, rule, succeeds, ret) in [
        (None, FinalRule::Tube, 0, -2.4),
        (None, FinalRule::Head, 1, -2.4),
        (Some(3.0), FinalRule::Tube, 1, -0.30),
    ] {
        let what = format!("final σ_s {sigma:?}, {rule:?}");
        let mut pop = upright(sigma, rule);
        let (k, r) = outcome(&mut pop, &mut CpuBackend::new(1).unwrap());
        assert_eq!(k, succeeds, "{what}: cpu successes");
        assert!((r - ret).abs() < 0.05, "{what}: cpu return {r}");
        let mut pop = upright(sigma, rule);
        let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
        let mut gpu = GpuBackend::new(ctx, &pop).unwrap();
        let (kg, rg) = outcome(&mut pop, &mut gpu);
        // The robot stands still (learning and exploration off), far from every threshold of
        // the success rule: the count is exact on any adapter.
        assert_eq!(kg, k, "{what}: gpu successes");
        // The return sums 1000 rewards of about 0.0024 each in the same order on both sides;
        // they differ by the rewards' own rounding (exp) and by the held plants' (sin, cos).
        // Measured on lavapipe: 0, 0 and 1.7e-6 (the wide final reward, where the plant's
        // small differences reach the reward); software bound 1e-5, 6 times that. On
        // hardware exp errs by 3 + 2|x| ulps (|x| ≤ 1: 5 ulps, 1000 × 5 ulp(0.0024) = 1.2e-6)
        // and sin and cos by up to 2^-11 in the plant, which holds its posture against the
        // servo's stiffness (a static offset, not a growing one): hardware bound 1e-3.
        let bound = if standup::train::is_software(&gpu.context().info) {
            1e-5
        } else {
            1e-3
        };
        println!(
            "{what}: returns cpu {r}, gpu {rg}, |Δ| {:e}",
            (rg - r).abs()
        );
        assert!(
            (rg - r).abs() < bound,
            "{what}: gpu return {rg}, cpu {r} (bound {bound:e})"
        );
    }
}

/// Pair 1's critic given one unit at the start posture, weight `w`: a one-unit softmax network
/// outputs its weight exactly, everywhere.
fn with_next_critic(pop: &mut Population<Hierarchical>, w: f32) {
    let lay = pop.layout;
    for i in 0..pop.len() {
        let x: Vec<f32> = pop.state[i * lay.state_len() + lay.plant_len..][..lay.dim].to_vec();
        let l = pop.learner_mut(i);
        let (c1, _, _) = lay.pair_offsets(1);
        let mut g = lay.critic.view_mut(&mut l.nets[c1..], &mut l.ctr.units[2]);
        assert!(g.add_unit(&x, &[0.1; 6], &[w]));
    }
}

/// Learners that complete sub-task 1 at their first step and sub-task 2 at their second,
/// with the critic learning and nothing else.
fn bootstrapping(
    n: u32,
    completion_bootstrap: bool,
    next_value: Option<f32>,
) -> Population<Hierarchical> {
    let specs: Vec<LearnerSpec> = (0..n)
        .map(|seed| {
            let mut s = still(seed);
            s.hyper.eta_v = 1.0;
            s.hyper.v_init = -0.6;
            s.hyper.completion_bootstrap = completion_bootstrap;
            s
        })
        .collect();
    let mut pop = Population::new(task(), &specs).unwrap();
    if let Some(w) = next_value {
        with_next_critic(&mut pop, w);
    }
    pop
}

/// docs/model.md §6.3: a finished sub-task's critic bootstraps from 0, or with
/// `completion_bootstrap` from the next sub-task's value of the state it hands over (V_init
/// when the next pair has no unit yet).
#[test]
fn a_completion_bootstraps_from_zero_or_from_the_next_critic() {
    for (on, next, expect) in [
        (false, Some(-0.37), 0.0),
        (true, Some(-0.37), -0.37),
        (true, None, -0.6),
    ] {
        let mut pop = bootstrapping(1, on, next);
        let lay = pop.layout;
        let p = pop.params[0];
        let task = pop.task.clone();
        let info = learner::step(&task, &lay, &p, &mut pop.learner_mut(0)).expect("running");
        assert_eq!(
            info.subtask_reached,
            Some(1),
            "sub-task 1 completes at step 1"
        );
        assert_eq!(info.v_next, expect, "bootstrap {on}, next critic {next:?}");
        let td = learner::td_error(info.reward, info.v, expect, p.dt, p.tau);
        assert!((info.delta - td).abs() < 1e-5 * (1.0 + td.abs()));
    }
}

/// The bootstrap runs the same on the GPU: two completions, then learning steps in the final
/// sub-task, agree with the CPU; and the option changes what pair 0's critic learns.
#[test]
fn the_completion_bootstrap_agrees_between_backends() {
    let steps = 4;
    let mut cpu = bootstrapping(4, true, Some(-0.37));
    CpuBackend::new(2).unwrap().run(&mut cpu, steps);
    let mut gpu = bootstrapping(4, true, Some(-0.37));
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let mut g = GpuBackend::new(ctx, &gpu).unwrap();
    g.run(&mut gpu, steps);
    g.sync_to_host(&mut gpu);
    // Four steps from the same state, the critic alone learning (η_V = 1). The returns sum 4
    // rewards of size ≤ 0.01: a few ulps of 0.04 (ulp 3.7e-9) on lavapipe, measured 1.9e-9;
    // on hardware add the rewards' exp (3 + 2|x| ulps, |x| ≤ 2): 4 × 7 ulp(0.01) = 2.6e-8.
    // Bound 1e-6, over 30 times either. The networks: 4 LMS updates at rate 1 through the
    // basis (exp) and δ, which carry the ulp-level differences of lavapipe's exp to 4.5e-6
    // (measured, absolute): software bound 2e-5, 4 times that. Hardware exp errs by up to 7
    // ulps here against lavapipe's one or two: at the same growth, 3e-5; hardware bound 1e-4.
    let mut worst_return = 0.0f32;
    for (a, b) in cpu.counters.iter().zip(gpu.counters.iter_mut()) {
        worst_return = worst_return.max((a.trial_return - b.trial_return).abs());
        b.trial_return = a.trial_return;
    }
    assert!(worst_return < 1e-6, "returns differ by {worst_return:e}");
    assert_eq!(cpu.counters, gpu.counters);
    let worst = cpu
        .nets
        .iter()
        .zip(&gpu.nets)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    println!("returns differ by {worst_return:e}, networks by {worst:e}");
    let bound = if standup::train::is_software(&g.context().info) {
        2e-5
    } else {
        1e-4
    };
    assert!(worst < bound, "networks differ by {worst:e} (> {bound:e})");
    let mut off = bootstrapping(4, false, Some(-0.37));
    CpuBackend::new(2).unwrap().run(&mut off, steps);
    let lay = cpu.layout;
    let (c0, t0, _) = lay.pair_offsets(0);
    let nl = lay.nets_len();
    for i in 0..4 {
        let critic0 = i * nl + c0..i * nl + t0;
        assert_ne!(
            cpu.nets[critic0.clone()],
            off.nets[critic0],
            "learner {i}: pair 0's critic learns the same with and without the bootstrap"
        );
    }
}
