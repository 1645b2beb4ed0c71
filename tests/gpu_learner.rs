//! The WGSL learner against the CPU learner, on whatever adapter wgpu finds (lavapipe in CI).
//! These tests fail, not skip, when no adapter exists.

use standup::gpu::{self, GpuContext};
use standup::learner::{self, Hyper, Schedule, TrialEnd};
use standup::population::{
    cpu::CpuBackend, gpu::GpuBackend, gpu::GpuTask, Backend, Event, LearnerSpec, Population,
};
use standup::report::wilson;
use standup::robot::RobotParams;
use standup::task::hierarchical::{Hierarchical, HierarchicalParams};
use standup::task::pendulum::Pendulum;
use standup::task::plain::{Plain, PlainParams};
use standup::task::Task;

fn ctx() -> GpuContext {
    GpuContext::new().expect("a GPU adapter (lavapipe in CI)")
}

fn specs(n: u32, hyper: &Hyper, trials: u32, chunk: u32) -> Vec<LearnerSpec> {
    (0..n)
        .map(|seed| LearnerSpec {
            seed: 1000 + seed,
            hyper: hyper.clone(),
            schedule: Schedule {
                trials,
                stop_at_success: true,
                chunk,
            },
        })
        .collect()
}

fn plain() -> Plain {
    Plain::new(PlainParams::default(), RobotParams::default(), 0.01).unwrap()
}

fn hierarchical() -> Hierarchical {
    Hierarchical::new(
        HierarchicalParams::default(),
        PlainParams::default(),
        RobotParams::default(),
        0.01,
    )
    .unwrap()
}

/// Normwise relative difference ‖a − b‖∞ / ‖a‖∞.
fn norm_rel(a: &[f32], b: &[f32]) -> f32 {
    let scale = a.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    max_abs(a, b) / scale.max(f32::MIN_POSITIVE)
}

/// Largest |a − b|.
fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

/// Largest |a − b| / max(|a|, |b|, floor) over two slices.
fn max_rel(a: &[f32], b: &[f32], floor: f32) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(floor))
        .fold(0.0, f32::max)
}

#[test]
fn learner_shaders_validate_offline() {
    let names: Vec<&str> = gpu::shader_sources().iter().map(|s| s.0).collect();
    for f in ["gsbf.wgsl", "learner.wgsl", "task.wgsl", "step.wgsl", "probe.wgsl"] {
        assert!(names.contains(&f), "{f} missing from shader_sources()");
    }
    for (name, src) in gpu::shader_sources() {
        if let Err(e) = gpu::validate_wgsl(&src) {
            panic!("{name} does not validate:\n{e}");
        }
    }
}

/// Two identical populations, grown on the CPU for `warm` steps (networks with many units).
fn grown<T: Task + Clone>(task: &T, n: u32, warm: u32) -> (Population<T>, Population<T>) {
    let hyper = Hyper::default();
    let s = specs(n, &hyper, 1000, 1);
    let mut a = Population::new(task.clone(), &s).unwrap();
    let mut b = Population::new(task.clone(), &s).unwrap();
    let mut cpu = CpuBackend::new(2).unwrap();
    cpu.run(&mut a, warm);
    cpu.run(&mut b, warm);
    assert_eq!(a.counters, b.counters);
    (a, b)
}

/// Network evaluation at each learner's current input: V, A, max a and every basis value.
fn evaluation_agrees<T: GpuTask + Clone>(task: &T, warm: u32) -> (f32, f32) {
    let (mut cpu_pop, mut gpu_pop) = grown(task, 64, warm);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    let out = g.evaluate_networks(&mut gpu_pop);
    g.sync_to_host(&mut gpu_pop);
    let lay = cpu_pop.layout;
    let kc = lay.critic.capacity;
    let (mut worst_out, mut worst_basis) = (0.0f32, 0.0f32);
    let mut units = 0;
    for (i, o) in out.iter().enumerate() {
        let ctr = cpu_pop.counters[i];
        let pair = ctr.subtask as usize;
        let x: Vec<f32> = {
            let st = &cpu_pop.state[i * lay.state_len()..(i + 1) * lay.state_len()];
            st[lay.plant_len..lay.plant_len + lay.dim].to_vec()
        };
        let nets = cpu_pop.nets_of(i);
        let critic = learner::network(&lay, nets, &ctr, pair, false);
        let actor = learner::network(&lay, nets, &ctr, pair, true);
        let mut bc = vec![0.0; kc];
        let mut ba = vec![0.0; lay.actor.capacity];
        let mut v = [0.0];
        let mut a = vec![0.0; lay.n_act];
        let mc = critic.evaluate(&x, &mut bc, &mut v);
        let ma = actor.evaluate(&x, &mut ba, &mut a);
        units += critic.count + actor.count;
        let mut cpu_out = vec![v[0]];
        cpu_out.extend(&a);
        cpu_out.extend([mc, ma]);
        let mut gpu_out = vec![o[0]];
        gpu_out.extend(&o[1..1 + lay.n_act]);
        gpu_out.extend([o[5], o[6]]);
        worst_out = worst_out.max(max_rel(&cpu_out, &gpu_out, 1e-3));
        let sc = &gpu_pop.scratch[i * lay.scratch_len()..];
        worst_basis = worst_basis.max(max_rel(&bc[..critic.count], &sc[..critic.count], 1e-3));
        let sa = &sc[2 * kc..2 * kc + actor.count];
        worst_basis = worst_basis.max(max_rel(&ba[..actor.count], sa, 1e-3));
    }
    assert!(units > 64 * 4, "the networks grew: {units} units");
    (worst_out, worst_basis)
}

#[test]
fn network_evaluation_agrees_with_the_cpu() {
    let (p_out, p_basis) = evaluation_agrees(&Pendulum::default(), 3000);
    let (r_out, r_basis) = evaluation_agrees(&plain(), 300);
    println!("pendulum: outputs {p_out:.2e}, basis {p_basis:.2e}; plain: {r_out:.2e}, {r_basis:.2e}");
    for (what, e) in [
        ("pendulum outputs", p_out),
        ("pendulum basis", p_basis),
        ("plain outputs", r_out),
        ("plain basis", r_basis),
    ] {
        assert!(e < 1e-5, "{what}: relative error {e:e}");
    }
}

/// One step (learning on) from grown networks: weights, traces, plant and counters. Returns
/// the largest normwise relative difference of a learner's networks and traces, and the
/// largest absolute difference of a plant coordinate.
fn one_update_agrees<T: GpuTask + Clone>(task: &T, warm: u32) -> (f32, f32) {
    let (mut cpu_pop, mut gpu_pop) = grown(task, 64, warm);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    CpuBackend::new(1).unwrap().run(&mut cpu_pop, 1);
    g.run(&mut gpu_pop, 1);
    let counters = gpu_pop.counters.clone();
    g.sync_to_host(&mut gpu_pop);
    assert_eq!(counters, gpu_pop.counters);
    assert_eq!(cpu_pop.counters, gpu_pop.counters);
    assert_eq!(cpu_pop.take_events(), gpu_pop.take_events());
    let lay = cpu_pop.layout;
    let nl = lay.nets_len();
    let nets = (0..cpu_pop.len())
        .map(|i| norm_rel(&cpu_pop.nets[i * nl..(i + 1) * nl], &gpu_pop.nets[i * nl..(i + 1) * nl]))
        .fold(0.0, f32::max);
    let mut state = 0.0f32;
    for i in 0..cpu_pop.len() {
        let r = i * lay.state_len()..i * lay.state_len() + lay.plant_len;
        let (a, b) = (&cpu_pop.state[r.clone()], &gpu_pop.state[r]);
        if lay.plant_len == 6 {
            state = state.max(max_abs(a, b));
        } else {
            // The robot's q, q̇ (words 0..10); the other words hold integers and anchors.
            state = state.max(max_abs(&a[..10], &b[..10]));
            assert_eq!(a[15..19], b[15..19], "contact masks of learner {i}");
            assert_eq!(a[22..24], b[22..24], "step counts of learner {i}");
        }
    }
    (nets, state)
}

#[test]
fn one_learning_step_agrees_with_the_cpu() {
    let (pn, ps) = one_update_agrees(&Pendulum::default(), 3000);
    let (rn, rs) = one_update_agrees(&plain(), 300);
    let (hn, hs) = one_update_agrees(&hierarchical(), 300);
    println!(
        "relative nets, absolute plant: pendulum {pn:.2e}, {ps:.2e}; plain {rn:.2e}, {rs:.2e}; \
         hierarchical {hn:.2e}, {hs:.2e}"
    );
    for (what, e) in [
        ("pendulum nets", pn),
        ("plain nets", rn),
        ("hierarchical nets", hn),
    ] {
        assert!(e < 1e-5, "{what}: relative error {e:e}");
    }
    for (what, e) in [
        ("pendulum plant", ps),
        ("plain plant", rs),
        ("hierarchical plant", hs),
    ] {
        assert!(e < 1e-5, "{what}: absolute error {e:e}");
    }
}
