//! GPU results do not depend on how a call is split into dispatches, also where a dispatch
//! of many steps over grown networks would pass a software adapter's loop limit (the backend
//! caps its steps per dispatch there, `population::gpu::lavapipe_steps_per_dispatch`). On
//! whatever adapter wgpu finds (lavapipe in CI).

use standup::gpu::GpuContext;
use standup::learner::{Hyper, Schedule};
use standup::population::{gpu::GpuBackend, Backend, LearnerSpec, Population};
use standup::robot::RobotParams;
use standup::task::plain::{Plain, PlainParams};

/// Eight plain learners whose networks grow by a unit per step (every allocation test
/// passes), to 200 units: ten steps of them pass llvmpipe's limit in one invocation.
fn growing() -> (Plain, Vec<LearnerSpec>) {
    let task = Plain::new(PlainParams::default(), RobotParams::default(), 0.01).unwrap();
    let hyper = Hyper {
        e_max: 0.0,
        a_min: 1.0,
        k_max_critic: 200,
        k_max_actor: 200,
        ..Hyper::default()
    };
    let specs = (0..8)
        .map(|seed| LearnerSpec {
            seed,
            hyper: hyper.clone(),
            schedule: Schedule {
                trials: 50,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect();
    (task, specs)
}

fn run_gpu(steps_per_dispatch: u32) -> Population<Plain> {
    let (task, specs) = growing();
    let mut pop = Population::new(task, &specs).unwrap();
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let mut g = GpuBackend::new(ctx, &pop).unwrap();
    g.set_steps_per_dispatch(steps_per_dispatch);
    for _ in 0..3 {
        g.run(&mut pop, 500);
        pop.take_events();
    }
    g.sync_to_host(&mut pop);
    pop
}

#[test]
fn results_do_not_depend_on_the_steps_per_dispatch_at_grown_networks() {
    let one = run_gpu(1);
    let units = one.counters.iter().map(|c| c.units[0]).max().unwrap();
    assert!(units >= 150, "the networks grew to only {units} units");
    for per in [10, 1000] {
        let other = run_gpu(per);
        assert_eq!(one.counters, other.counters, "{per} steps per dispatch");
        assert!(
            one.nets == other.nets,
            "{per} steps per dispatch: networks differ"
        );
        assert!(
            one.state == other.state,
            "{per} steps per dispatch: plants differ"
        );
    }
}
