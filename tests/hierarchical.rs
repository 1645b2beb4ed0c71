//! Experiment 2's sub-task switch: it happens at the step the completion test passes, the
//! next pair takes over from that state, on the CPU and the GPU backends alike.

use standup::gpu::GpuContext;
use standup::learner::{Hyper, Schedule};
use standup::population::gpu::GpuBackend;
use standup::population::{cpu::CpuBackend, Backend, Event, LearnerSpec, Population};
use standup::robot::{self, batch, Plant, RobotParams, Switches};
use standup::task::hierarchical::{Hierarchical, HierarchicalParams};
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

fn population() -> Population<Hierarchical> {
    let specs: Vec<LearnerSpec> = (0..4)
        .map(|seed| LearnerSpec {
            seed,
            // No exploration and no learning: the robot holds still while sub-tasks pass.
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
            },
        })
        .collect();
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
                    subtask: 1
                },
                Event::SubtaskReached {
                    trial: 0,
                    subtask: 2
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
    let specs = [LearnerSpec {
        seed: 0,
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
        },
    }];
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
