//! GPU results do not depend on how a call is split into dispatches, also where a dispatch
//! of many steps over grown networks would pass a software adapter's loop limit
//! (`standup::population::loop_budget`); and the kernel's canary stops a run whose dispatch
//! was cut short. On whatever adapter wgpu finds (lavapipe in CI).

use standup::gpu::GpuContext;
use standup::learner::{Hyper, Schedule};
use standup::population::loop_budget;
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

fn run_gpu(steps_per_dispatch: u32, budget: bool) -> Population<Plain> {
    let (task, specs) = growing();
    let mut pop = Population::new(task, &specs).unwrap();
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let mut g = GpuBackend::new(ctx, &pop).unwrap();
    g.set_steps_per_dispatch(steps_per_dispatch);
    g.set_loop_budget(budget);
    for _ in 0..3 {
        g.run(&mut pop, 500);
        pop.take_events();
    }
    g.sync_to_host(&mut pop);
    pop
}

#[test]
fn results_do_not_depend_on_the_steps_per_dispatch_at_grown_networks() {
    let one = run_gpu(1, true);
    let units = one.counters.iter().map(|c| c.units[0]).max().unwrap();
    assert!(units >= 150, "the networks grew to only {units} units");
    for per in [10, 1000] {
        let other = run_gpu(per, true);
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

#[test]
fn the_canary_stops_a_run_whose_dispatch_was_cut_short() {
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let llvmpipe = ctx.info.name.contains("llvmpipe");
    drop(ctx);
    // 1000 steps in one dispatch over growing networks: far past llvmpipe's limit.
    let r = std::panic::catch_unwind(|| run_gpu(1000, false));
    if llvmpipe {
        let err = r.expect_err("llvmpipe cut the dispatch short: the run must stop");
        let msg = err.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(msg.contains("cut a dispatch's loops short"), "{msg}");
    } else {
        // Hardware has no such limit: the unbounded dispatch runs as the bounded ones do.
        assert_eq!(r.unwrap().counters, run_gpu(10, true).counters);
    }
}

#[test]
fn the_step_bound_shrinks_dispatches_as_networks_grow_and_refuses_what_cannot_fit() {
    let (task, specs) = growing();
    let mut pop = Population::new(task, &specs).unwrap();
    let fresh =
        loop_budget::steps_within(&pop.layout, &pop.params, &pop.counters, 1, 10_000, 1).unwrap();
    for c in &mut pop.counters {
        c.units[0] = 200;
        c.units[1] = 200;
    }
    let grown =
        loop_budget::steps_within(&pop.layout, &pop.params, &pop.counters, 1, 10_000, 1).unwrap();
    assert!(fresh > grown && grown >= 1, "{fresh} then {grown} steps");
    // Each step of the grown networks stays within the budget by the measured costs
    // (about 250 back-edges a step plus 37 a unit).
    assert!(grown as u64 * (250 + 37 * 200) <= loop_budget::BUDGET);
    // Wider lanes (units spread over invocations) allow more steps.
    let wide =
        loop_budget::steps_within(&pop.layout, &pop.params, &pop.counters, 64, 10_000, 1).unwrap();
    assert!(wide > 8 * grown, "{wide} against {grown}");
    // Self-imitation over a 1000-step record at 200 units cannot fit one dispatch.
    for p in &mut pop.params {
        p.imitate = 1.0;
        p.imitate_epochs = 10;
    }
    let lay = pop.layout.with_trajectory(1002);
    assert_eq!(
        loop_budget::steps_within(&lay, &pop.params, &pop.counters, 1, 10, 1),
        None
    );
}
