//! The GPU kernel's units in parallel (one workgroup per learner): networks grown to hundreds
//! of units agree with the CPU backend, and the workgroup size does not change results, bit
//! for bit. (The two backends agree within rounding, not bit for bit: lavapipe's `exp`, `sin`
//! and `cos` differ from glibc's in the last bits.)

use standup::gpu::GpuContext;
use standup::learner::{Counters, Hyper, Schedule};
use standup::population::{cpu::CpuBackend, gpu::GpuBackend, Backend, LearnerSpec, Population};
use standup::task::pendulum::Pendulum;
use standup::task::plain::Plain;
use standup::task::Task;

fn ctx() -> GpuContext {
    GpuContext::new().expect("a GPU adapter (lavapipe in CI)")
}

fn specs(n: u32, hyper: &Hyper, trials: u32) -> Vec<LearnerSpec> {
    (0..n)
        .map(|seed| LearnerSpec {
            seed: 500 + seed,
            hyper: hyper.clone(),
            schedule: Schedule {
                trials,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect()
}

/// Allocation on nearly every step (narrow units, no error threshold): networks fill by
/// hundreds of units within a trial.
fn growing(task: &Plain) -> Hyper {
    Hyper {
        e_max: 0.0,
        a_min: 0.999,
        mu: task.default_mu().iter().map(|m| 3.0 * m).collect(),
        k_max_critic: 700,
        k_max_actor: 700,
        ..Hyper::default()
    }
}

/// Run `steps` control steps (in calls of `per_call`) on `backend`; the population after.
fn run<T: Task, B: Backend<T>>(b: &mut B, pop: &mut Population<T>, steps: u32, per_call: u32) {
    let mut done = 0;
    while done < steps {
        let n = per_call.min(steps - done);
        b.run(pop, n);
        done += n;
    }
}

fn gpu_run<T: standup::population::gpu::GpuTask + Clone>(
    task: &T,
    s: &[LearnerSpec],
    workgroup: Option<u32>,
    steps: u32,
) -> Population<T> {
    let mut pop = Population::new(task.clone(), s).unwrap();
    let mut g = GpuBackend::with_workgroup(ctx(), &pop, workgroup).unwrap();
    if let Some(w) = workgroup {
        assert_eq!(g.workgroup(), w);
    }
    run(&mut g, &mut pop, steps, 250);
    g.sync_to_host(&mut pop);
    pop
}

/// Whether two populations hold the same counters and the same networks, bit for bit.
fn same_bits<T: Task>(a: &Population<T>, b: &Population<T>) -> Result<(), String> {
    if a.counters != b.counters {
        let i = (0..a.len())
            .find(|&i| a.counters[i] != b.counters[i])
            .unwrap();
        return Err(format!(
            "learner {i}: counters {:?} vs {:?}",
            a.counters[i], b.counters[i]
        ));
    }
    let bad = a
        .nets
        .iter()
        .zip(&b.nets)
        .filter(|(x, y)| x.to_bits() != y.to_bits())
        .count();
    if bad > 0 {
        return Err(format!("{bad} network words differ"));
    }
    Ok(())
}

/// Normwise relative difference ‖a − b‖∞ / ‖a‖∞.
fn norm_rel(a: &[f32], b: &[f32]) -> f32 {
    let scale = a.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let diff = a
        .iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
    diff / scale.max(f32::MIN_POSITIVE)
}

#[test]
fn networks_grown_to_hundreds_of_units_agree_with_the_cpu() {
    let task = Plain::new(Default::default(), Default::default(), 0.01).unwrap();
    let s = specs(8, &growing(&task), 4);
    let steps = 400;
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    run(&mut CpuBackend::new(2).unwrap(), &mut cpu_pop, steps, 250);
    let gpu_pop = gpu_run(&task, &s, None, steps);
    let units: Vec<u32> = cpu_pop.counters.iter().map(|c| c.units[0]).collect();
    assert!(
        units.iter().all(|&k| k >= 200),
        "the critics grew to hundreds of units: {units:?}"
    );
    // The same steps, allocations, trials and unit counts; the returns within rounding.
    for (c, g) in cpu_pop.counters.iter().zip(&gpu_pop.counters) {
        let strip = |c: &Counters| Counters {
            trial_return: 0.0,
            ..*c
        };
        assert_eq!(strip(c), strip(g));
        assert!((c.trial_return - g.trial_return).abs() <= 1e-4 * c.trial_return.abs());
    }
    // Networks and traces within rounding: centres, widths, weights of every unit.
    let worst = norm_rel(&cpu_pop.nets, &gpu_pop.nets);
    assert!(worst < 1e-4, "networks differ by {worst:e}");
}

#[test]
fn the_workgroup_size_does_not_change_results() {
    let task = Plain::new(Default::default(), Default::default(), 0.01).unwrap();
    let s = specs(6, &growing(&task), 3);
    let base = gpu_run(&task, &s, Some(2), 600);
    let units: u32 = base.counters.iter().map(|c| c.units[0]).sum();
    assert!(units > 6 * 200, "networks grew: {units} units");
    for w in [4, 8, 64] {
        let other = gpu_run(&task, &s, Some(w), 600);
        same_bits(&base, &other).unwrap_or_else(|e| panic!("W = {w}: {e}"));
    }
}

#[test]
fn self_imitation_does_not_depend_on_the_workgroup_size() {
    // Every trial succeeds (any angle counts as upright), so every trial ends in imitation.
    let task = Pendulum {
        upright: 4.0,
        hold_seconds: 0.1,
        trial_seconds: 2.0,
        ..Default::default()
    };
    // One pass over 200 recorded steps: within lavapipe's loop limit per dispatch
    // (src/population/gpu.rs `UNITS_PER_INVOCATION`).
    let hyper = Hyper {
        imitate: 1.0,
        imitate_epochs: 1,
        ..Hyper::default()
    };
    let s = specs(4, &hyper, 3);
    let base = gpu_run(&task, &s, Some(2), 400);
    assert!(base.counters.iter().all(|c| c.successes >= 1));
    for w in [8, 64] {
        let other = gpu_run(&task, &s, Some(w), 400);
        same_bits(&base, &other).unwrap_or_else(|e| panic!("W = {w}: {e}"));
    }
}

#[test]
fn the_gpu_leaves_the_critic_basis_for_the_next_step_as_the_cpu_does() {
    // After a step that evaluated V(x_{k+1}), the scratch's cache words stamp that basis for
    // the next step (src/learner.rs `CACHE_WORDS`): the same stamps on both backends.
    let task = Plain::new(Default::default(), Default::default(), 0.01).unwrap();
    let s = specs(4, &Hyper::default(), 3);
    let g = gpu_run(&task, &s, None, 37);
    let mut c = Population::new(task.clone(), &s).unwrap();
    run(&mut CpuBackend::new(1).unwrap(), &mut c, 37, 250);
    let lay = g.layout;
    let len = lay.scratch_len();
    let co = 2 * lay.critic.capacity + lay.actor.capacity;
    for i in 0..4 {
        let words = |p: &Population<Plain>| -> Vec<u32> {
            p.scratch[i * len + co..i * len + co + 3]
                .iter()
                .map(|x| x.to_bits())
                .collect()
        };
        assert_eq!(g.counters[i].total_steps, 37);
        assert_eq!(words(&g), vec![38, 0, g.counters[i].units[0]]);
        assert_eq!(words(&g), words(&c));
        let (ga, ca) = (g.scratch[i * len + co + 3], c.scratch[i * len + co + 3]);
        assert!((ga - ca).abs() <= 1e-4 * ca, "max activation {ga} vs {ca}");
    }
}
