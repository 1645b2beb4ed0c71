//! The WGSL learner against the CPU learner, on whatever adapter wgpu finds (lavapipe in CI).
//! These tests fail, not skip, when no adapter exists.

use crate::common::{overlap, run_to_end};
use standup::gpu::{self, GpuContext};
use standup::learner::{self, Counters, Hyper, Schedule, TrialEnd};
use standup::population::{
    cpu::CpuBackend, gpu::GpuBackend, gpu::GpuTask, Backend, Event, LearnerSpec, Population,
};
use standup::report::wilson;
use standup::robot::RobotParams;
use standup::task::hierarchical::{Hierarchical, HierarchicalParams};
use standup::task::pendulum::Pendulum;
use standup::task::plain::{Plain, PlainParams};
use standup::task::{Progress, Task};

fn ctx() -> GpuContext {
    GpuContext::new().expect("a GPU adapter (lavapipe in CI)")
}

/// Whether the adapter is a software one (lavapipe in CI: IEEE f32, transcendental functions
/// within an ulp or two of the CPU's, no FMA contraction), where the bounds below hold the GPU
/// to the CPU's numbers; on hardware, WGSL's accuracy table (`exp` within 3 + 2|x| ulps,
/// `sin`/`cos` within 2^-11 absolute on [−π, π], `log` within 3 ulps or 2^-21 absolute near 1)
/// and FMA contraction widen them, as each test says.
fn software() -> bool {
    static SOFTWARE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *SOFTWARE.get_or_init(|| standup::train::is_software(&ctx().info))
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
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect()
}

/// The robot tasks with the commands kept inside the soft stops: the knee's top at 5° (the first
/// choice; the default goes to 30°, into the stop), the hip's at 205° and the knee's
/// bottom at −155° (the defaults go to about 293° and −220°, past the 210° and −160° stops).
/// These tests compare trajectories step by
/// step; pressing into the stop (2000 N·m/rad) amplifies f32 rounding: with the default
/// range, one learning step differs by 1.0e-5 in the plant, and after 150 strongly exploring
/// steps by 0.46 rad in a joint. The stop itself is checked against the f64 reference in
/// tests/it/gpu_physics.rs, and learning outcomes with the default map in
/// `learning_outcomes_agree_with_the_cpu_within_their_confidence_intervals`.
fn parity_map() -> PlainParams {
    PlainParams {
        knee_up: 125f32.to_radians(),
        hip_up: 55f32.to_radians(),
        knee_down: 35f32.to_radians(),
        ..PlainParams::default()
    }
}

fn plain() -> Plain {
    Plain::new(parity_map(), RobotParams::default(), 0.01).unwrap()
}

fn hierarchical() -> Hierarchical {
    Hierarchical::new(
        HierarchicalParams::default(),
        parity_map(),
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
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// Largest |a − b| / max(|a|, |b|, floor) over two slices.
fn max_rel(a: &[f32], b: &[f32], floor: f32) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / x.abs().max(y.abs()).max(floor))
        .fold(0.0, f32::max)
}

/// The counters and events of two populations that ran the same steps on two backends are
/// equal, except the trial returns (f32 sums of rewards of plants that differ by rounding) and
/// the trials' peak head heights, which agree within `tol`. Returns the largest difference.
fn same_run<T: Task>(a: &mut Population<T>, b: &mut Population<T>, tol: f32) -> f32 {
    let split = |c: &[Counters]| -> (Vec<Counters>, Vec<f32>) {
        c.iter()
            .map(|c| {
                let rest = Counters {
                    trial_return: 0.0,
                    ..*c
                };
                (rest, c.trial_return)
            })
            .unzip()
    };
    let (ca, ra) = split(&a.counters);
    let (cb, rb) = split(&b.counters);
    assert_eq!(ca, cb);
    type Split = (Vec<(usize, Event)>, Vec<f32>, Vec<f32>);
    let split_events = |ev: Vec<(usize, Event)>| -> Split {
        let mut rest = Vec::new();
        let (mut rets, mut heads) = (Vec::new(), Vec::new());
        for (i, e) in ev {
            match e {
                Event::TrialEnded {
                    trial,
                    how,
                    success,
                    steps,
                    ret,
                    units,
                    progress,
                } => {
                    rets.push(ret);
                    heads.push(progress.map_or(0.0, |p| p.peak_head));
                    let progress = progress.map(|p| Progress {
                        peak_head: 0.0,
                        ..p
                    });
                    rest.push((
                        i,
                        Event::TrialEnded {
                            trial,
                            how,
                            success,
                            steps,
                            ret: 0.0,
                            units,
                            progress,
                        },
                    ));
                }
                e => rest.push((i, e)),
            }
        }
        (rest, rets, heads)
    };
    let (ea, era, eha) = split_events(a.take_events());
    let (eb, erb, ehb) = split_events(b.take_events());
    assert_eq!(ea, eb);
    let worst = max_abs(&ra, &rb)
        .max(max_abs(&era, &erb))
        .max(max_abs(&eha, &ehb));
    assert!(
        worst <= tol,
        "trial returns or peak heads differ by {worst:e} (> {tol:e})"
    );
    worst
}

#[test]
fn learner_shaders_validate_offline() {
    let names: Vec<&str> = gpu::shader_sources().iter().map(|s| s.0).collect();
    for f in [
        "gsbf.wgsl",
        "learner.wgsl",
        "task.wgsl",
        "step.wgsl",
        "probe.wgsl",
    ] {
        assert!(names.contains(&f), "{f} missing from shader_sources()");
    }
    for (name, src) in gpu::shader_sources() {
        if let Err(e) = gpu::validate_wgsl(&src) {
            panic!("{name} does not validate:\n{e}");
        }
    }
}

#[test]
fn host_structs_match_their_wgsl_mirrors_in_size() {
    use standup::learner::Params;
    use standup::population::gpu::TaskConsts;
    let src = gpu::step_source();
    let module = wgpu::naga::front::wgsl::parse_str(&src).expect("the step module parses");
    let size = |name: &str| {
        let (_, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("{name} missing from the step module"));
        ty.inner.size(module.to_ctx()) as usize
    };
    // `params` is an array of LearnerParams: its element size is the stride the host writes.
    assert_eq!(size("LearnerParams"), std::mem::size_of::<Params>());
    assert_eq!(size("TaskConsts"), std::mem::size_of::<TaskConsts>());
    assert_eq!(size("Counters"), std::mem::size_of::<Counters>());
}

/// Two identical populations, grown on the CPU for `warm` steps (networks with many units).
fn grown<T: Task + Clone>(task: &T, n: u32, warm: u32) -> (Population<T>, Population<T>) {
    grown_with(task, n, warm, &Hyper::default())
}

fn grown_with<T: Task + Clone>(
    task: &T,
    n: u32,
    warm: u32,
    hyper: &Hyper,
) -> (Population<T>, Population<T>) {
    let s = specs(n, hyper, 1000, 1);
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
    let (cpu_pop, mut gpu_pop) = grown(task, 64, warm);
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
    println!(
        "pendulum: outputs {p_out:.2e}, basis {p_basis:.2e}; plain: {r_out:.2e}, {r_basis:.2e}"
    );
    // The same networks and inputs on both sides: only exp (one per unit) and the softmax's
    // division round differently. On lavapipe exp is within an ulp or two: a basis value
    // within a few ulps, the outputs (weighted sums of them) likewise; measured at most 7.4e-7
    // (6 ulps). Software bound 4e-6, 5 times that. On hardware, exp(−x) errs by 3 + 2x ulps;
    // the basis values above the 1e-3 floor of `max_rel` come from units within x ≤ 20 of the
    // input (a softmax share above 1e-3 needs it, units being allocated wherever the largest
    // activation falls below a_min), so numerator and sum err by 43 ulps each: 86 ulps =
    // 1.0e-5. Hardware bound 4e-5.
    let bound = if software() { 4e-6 } else { 4e-5 };
    for (what, e) in [
        ("pendulum outputs", p_out),
        ("pendulum basis", p_basis),
        ("plain outputs", r_out),
        ("plain basis", r_basis),
    ] {
        assert!(e < bound, "{what}: relative error {e:e} (> {bound:e})");
    }
}

/// One step (learning on) from grown networks: weights, traces, plant and counters. Returns
/// the largest normwise relative difference of a learner's networks and traces, and the
/// largest absolute difference of a plant coordinate.
fn one_update_agrees<T: GpuTask + Clone>(task: &T, warm: u32) -> (f32, f32) {
    one_update_agrees_with(task, warm, &Hyper::default())
}

fn one_update_agrees_with<T: GpuTask + Clone>(task: &T, warm: u32, hyper: &Hyper) -> (f32, f32) {
    let (mut cpu_pop, mut gpu_pop) = grown_with(task, 64, warm, hyper);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    CpuBackend::new(1).unwrap().run(&mut cpu_pop, 1);
    g.run(&mut gpu_pop, 1);
    let counters = gpu_pop.counters.clone();
    g.sync_to_host(&mut gpu_pop);
    assert_eq!(counters, gpu_pop.counters);
    // One step's reward (≤ 0.01 in size) per learner: a few ulps of it, 1e-9, on lavapipe
    // (measured at most 3.7e-9); its exp at 3 + 2|x| ulps (|x| ≤ 2) on hardware, 8e-9.
    let ret = same_run(&mut cpu_pop, &mut gpu_pop, 1e-7);
    println!("{}: trial returns differ by {ret:.2e}", task.name());
    let lay = cpu_pop.layout;
    let nl = lay.nets_len();
    let nets = (0..cpu_pop.len())
        .map(|i| {
            norm_rel(
                &cpu_pop.nets[i * nl..(i + 1) * nl],
                &gpu_pop.nets[i * nl..(i + 1) * nl],
            )
        })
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

/// Bounds of one learning step from the same grown networks (the same for the options test
/// below): (networks and traces, normwise relative; plant coordinates, absolute).
///
/// Networks: a step changes weights by η δ b and traces by b: relative differences follow
/// those of the basis values b (see `network_evaluation_agrees_with_the_cpu`: 7.4e-7 at most
/// on lavapipe, 1.0e-5 on hardware) damped by the step's small share of each weight. Measured
/// on lavapipe at most 1.2e-7; software bound 1e-6 (8 times that), hardware 4e-5.
///
/// Plant: the command is the actor's output plus σ times a normal draw, which differ by the
/// basis's and `tests/gpu_rng.rs`'s differences (at most 9.4e-7 on lavapipe); ten physics
/// sub-steps of the servo and the stiff stops carry that into the joint velocities with a
/// gain of about 10: measured at most 9.8e-6 (absolute; velocities of several rad/s).
/// Software bound 4e-5, 4 times that. On hardware the normal draws may differ by up to 4e-3
/// (the hardware bound of `tests/gpu_rng.rs`), so at the same gain the hardware bound is 0.05.
fn one_step_bounds() -> (f32, f32) {
    if software() {
        (1e-6, 4e-5)
    } else {
        (4e-5, 0.05)
    }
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
    let (nets, plant) = one_step_bounds();
    for (what, e) in [
        ("pendulum nets", pn),
        ("plain nets", rn),
        ("hierarchical nets", hn),
    ] {
        assert!(e < nets, "{what}: relative error {e:e} (> {nets:e})");
    }
    for (what, e) in [
        ("pendulum plant", ps),
        ("plain plant", rs),
        ("hierarchical plant", hs),
    ] {
        assert!(e < plant, "{what}: absolute error {e:e} (> {plant:e})");
    }
}

/// The actor's own δ clip and its σ/σ0 scaling (both off by default) run the same on both
/// backends: one step from networks grown with them on, with strong exploration and a
/// pessimistic start so that the share lies inside (0, 1) and failing steps' δ pass the clip.
#[test]
fn one_step_with_the_actor_update_options_agrees_with_the_cpu() {
    let hyper = Hyper {
        actor_delta_max: 2.0,
        actor_sigma_scaled: true,
        sigma0: 3.0,
        v_init: -1.0,
        ..Hyper::default()
    };
    let (rn, rs) = one_update_agrees_with(&plain(), 300, &hyper);
    let (hn, hs) = one_update_agrees_with(&hierarchical(), 300, &hyper);
    println!("actor options: plain {rn:.2e}, {rs:.2e}; hierarchical {hn:.2e}, {hs:.2e}");
    // The bounds of `one_learning_step_agrees_with_the_cpu` (measured here on lavapipe: nets
    // 8.4e-8, plant 9.8e-6).
    let (nets, plant) = one_step_bounds();
    for (what, e) in [("plain nets", rn), ("hierarchical nets", hn)] {
        assert!(e < nets, "{what}: relative error {e:e} (> {nets:e})");
    }
    for (what, e) in [("plain plant", rs), ("hierarchical plant", hs)] {
        assert!(e < plant, "{what}: absolute error {e:e} (> {plant:e})");
    }
    // The options change the networks: the same warm-up without them ends elsewhere.
    let (on, _) = grown_with(&plain(), 64, 300, &hyper);
    let (off, _) = grown_with(
        &plain(),
        64,
        300,
        &Hyper {
            actor_delta_max: 0.0,
            actor_sigma_scaled: false,
            ..hyper.clone()
        },
    );
    assert_ne!(on.nets, off.nets);
}

/// Learning off (no exploration, no weight change, no allocation): the commands are the
/// action map's mid-points, and the trajectories of both backends must stay close.
fn learning_off_agrees<T: GpuTask + Clone>(task: &T, steps: u32) -> f32 {
    let hyper = Hyper {
        sigma0: 0.0,
        eta_v: 0.0,
        eta_a: 0.0,
        e_max: 1e30,
        ..Hyper::default()
    };
    let s = specs(64, &hyper, 1000, 1);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    CpuBackend::new(2).unwrap().run(&mut cpu_pop, steps);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    g.run(&mut gpu_pop, steps);
    g.sync_to_host(&mut gpu_pop);
    // Returns of up to 300 steps' rewards (≤ 0.01 each): 0 measured on lavapipe. The bound,
    // 1e-2, is for hardware, where the trajectories below may part by up to 0.05.
    let ret = same_run(&mut cpu_pop, &mut gpu_pop, 1e-2);
    println!("{}: trial returns differ by {ret:.2e}", task.name());
    let lay = cpu_pop.layout;
    let coords = if lay.plant_len == 6 { 2 } else { 10 };
    (0..cpu_pop.len())
        .map(|i| {
            let o = i * lay.state_len();
            max_abs(&cpu_pop.state[o..o + coords], &gpu_pop.state[o..o + coords])
        })
        .fold(0.0, f32::max)
}

#[test]
fn learning_off_trajectories_agree() {
    // Released from 2 rad, the pendulum swings freely for 5 s.
    let pendulum = Pendulum {
        theta0: 2.0,
        ..Pendulum::default()
    };
    let p = learning_off_agrees(&pendulum, 500);
    // The robot rises from the seated start towards the mid set-points for 3 s.
    let r = learning_off_agrees(&plain(), 300);
    let h = learning_off_agrees(&hierarchical(), 300);
    println!(
        "learning off, largest |Δq|, |Δq̇|: pendulum {p:.2e}, plain {r:.2e}, hierarchical {h:.2e}"
    );
    // No noise, no learning: only the plant's sin, cos and sqrt round differently. Measured
    // on lavapipe: pendulum 0, robot 1.9e-6 over 3 s; software bounds 1e-5 and 1e-4 (the
    // robot's, 50 times its figure, as in tests/gpu_physics.rs). On hardware sin and cos err
    // by up to 2^-11: at the growth tests/gpu_physics.rs measures (about 70 over 2 s), 0.05
    // for the robot; the pendulum's sine (g/l = 9.8) moves θ̇ by at most Δt g/l 2^-11 =
    // 4.8e-5 per 10-ms step, θ̇ by 0.024 in 500 steps and θ by their sum times Δt, 0.06:
    // hardware bound 0.1.
    let (bp, br) = if software() {
        (1e-5, 1e-4)
    } else {
        (0.1, 0.05)
    };
    assert!(p < bp, "pendulum: {p:e} (> {bp:e})");
    assert!(r < br, "plain: {r:e} (> {br:e})");
    assert!(h < br, "hierarchical: {h:e} (> {br:e})");
}

/// Per-trial outcomes of a finished population: (trials, failed, succeeded).
fn outcomes<T: Task>(pop: &mut Population<T>) -> (usize, usize, usize) {
    let ev = pop.take_events();
    let mut t = (0, 0, 0);
    for (_, e) in ev {
        if let Event::TrialEnded { how, success, .. } = e {
            t.0 += 1;
            t.1 += (how == TrialEnd::Failed) as usize;
            t.2 += success as usize;
        }
    }
    t
}

/// Learning on, fixed seeds, small budgets: the two backends' trajectories part (f32
/// rounding, then chaos), so their outcome rates are compared with Wilson 95 % intervals.
fn rates_agree<T: GpuTask + Clone>(task: &T, n: u32, trials: u32) -> String {
    let s = specs(n, &Hyper::default(), trials, 1);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    run_to_end(&mut CpuBackend::new(2).unwrap(), &mut cpu_pop, 1000);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    run_to_end(&mut g, &mut gpu_pop, 1000);
    let (c, g) = (outcomes(&mut cpu_pop), outcomes(&mut gpu_pop));
    let units = |p: &Population<T>| {
        p.counters.iter().map(|c| c.units[0] as f64).sum::<f64>() / p.len() as f64
    };
    let line = format!(
        "{}: trials cpu {} gpu {}; failed {} / {}; succeeded {} / {}; mean critic units {:.1} / {:.1}",
        task.name(),
        c.0,
        g.0,
        c.1,
        g.1,
        c.2,
        g.2,
        units(&cpu_pop),
        units(&gpu_pop)
    );
    assert!(c.0 > 0 && g.0 > 0, "{line}");
    for (what, k_c, k_g) in [("failed", c.1, g.1), ("succeeded", c.2, g.2)] {
        let (wc, wg) = (wilson(k_c, c.0), wilson(k_g, g.0));
        assert!(
            overlap(wc, wg),
            "{what}: cpu {wc:?}, gpu {wg:?} do not overlap; {line}"
        );
    }
    // Trials per learner: every learner spends its budget or stops at a success, on both.
    let (wc, wg) = (
        wilson(c.0 - c.2, (n * trials) as usize),
        wilson(g.0 - g.2, (n * trials) as usize),
    );
    assert!(overlap(wc, wg), "trial counts: {line}");
    line
}

#[test]
fn learning_outcomes_agree_with_the_cpu_within_their_confidence_intervals() {
    let pendulum = Pendulum {
        trial_seconds: 10.0,
        ..Pendulum::default()
    };
    // Statistics on any adapter: 128 learners × 10 pendulum trials (1280) and 128 × 3 plain
    // trials (384), failure and success rates within overlapping Wilson 95 % intervals.
    let p = rates_agree(&pendulum, 128, 10);
    // The default map, knee commands into the stop included.
    let plain = Plain::new(PlainParams::default(), RobotParams::default(), 0.01).unwrap();
    let r = rates_agree(&plain, 128, 3);
    println!("{p}\n{r}");
}

#[test]
fn the_same_seeds_give_identical_runs_on_one_device() {
    let s = specs(64, &Hyper::default(), 1000, 1);
    let run = || {
        let mut pop = Population::new(plain(), &s).unwrap();
        let mut g = GpuBackend::new(ctx(), &pop).unwrap();
        // Uneven calls: results do not depend on where the calls split the run.
        for steps in [1, 37, 162] {
            g.run(&mut pop, steps);
        }
        g.sync_to_host(&mut pop);
        let ev = pop.take_events();
        (pop.counters, pop.nets, ev)
    };
    let (c1, n1, e1) = run();
    let (c2, n2, e2) = run();
    assert!(c1.iter().all(|c| c.total_steps == 200 || c.status != 0));
    assert_eq!(c1, c2);
    assert_eq!(e1, e2);
    assert!(n1.iter().zip(&n2).all(|(a, b)| a.to_bits() == b.to_bits()));
    let units: u32 = c1.iter().map(|c| c.units[0] + c.units[1]).sum();
    assert!(units > 2 * 64, "networks grew: {units} units");
}

/// Shape learning at rate `eta` for both η_c and η_M.
fn shape_hyper(eta: f32) -> Hyper {
    Hyper {
        eta_c: eta,
        eta_m: eta,
        ..Hyper::default()
    }
}

/// The largest normwise relative difference, over learners, pairs and networks, between two
/// populations' (centres, μ, weights) of their active units. Both must have the same counts.
fn network_differences<T: Task>(a: &Population<T>, b: &Population<T>) -> [f32; 3] {
    let lay = a.layout;
    let mut worst = [0.0f32; 3];
    for i in 0..a.len() {
        assert_eq!(
            a.counters[i].units, b.counters[i].units,
            "units of learner {i}"
        );
        for pair in 0..lay.n_pairs {
            for actor in [false, true] {
                let ctr = &a.counters[i];
                let na = learner::network(&lay, a.nets_of(i), ctr, pair, actor);
                let nb = learner::network(&lay, b.nets_of(i), ctr, pair, actor);
                let (kd, kw) = (na.count * lay.dim, na.count * na.shape.n_out);
                let parts = [
                    (&na.centres[..kd], &nb.centres[..kd]),
                    (&na.mu[..kd], &nb.mu[..kd]),
                    (&na.weights[..kw], &nb.weights[..kw]),
                ];
                for (w, (x, y)) in worst.iter_mut().zip(parts) {
                    if !x.is_empty() {
                        *w = w.max(norm_rel(x, y));
                    }
                }
            }
        }
    }
    worst
}

/// How far centre and shape learning moved the units that `before` (nets and counters of the
/// same population, earlier) already had: the largest centre move in radii, max |Δc| μ, and
/// the largest relative width change, max |Δμ| / μ. Both are exactly 0 without it (a unit's
/// centre and widths are otherwise fixed at allocation).
fn shape_moved<T: Task>(
    before: &[f32],
    before_ctr: &[Counters],
    after: &Population<T>,
) -> (f32, f32) {
    let lay = after.layout;
    let nl = lay.nets_len();
    let (mut dc, mut dm) = (0.0f32, 0.0f32);
    for i in 0..after.len() {
        for pair in 0..lay.n_pairs {
            for actor in [false, true] {
                let old = &before[i * nl..(i + 1) * nl];
                let n0 = learner::network(&lay, old, &before_ctr[i], pair, actor);
                let n1 = learner::network(&lay, after.nets_of(i), &after.counters[i], pair, actor);
                for k in 0..n0.count * lay.dim {
                    dc = dc.max((n1.centres[k] - n0.centres[k]).abs() * n0.mu[k]);
                    dm = dm.max((n1.mu[k] - n0.mu[k]).abs() / n0.mu[k]);
                }
            }
        }
    }
    (dc, dm)
}

/// One step with centre and shape learning on, from networks grown (and reshaped) on the CPU
/// at rate `eta`: the step's own arithmetic, as in `one_learning_step_agrees_with_the_cpu`.
/// Returns the networks' differences and how much the step moved the units on the CPU.
fn one_shape_step_agrees<T: GpuTask + Clone>(
    task: &T,
    eta: f32,
    warm: u32,
) -> ([f32; 3], (f32, f32)) {
    let s = specs(64, &shape_hyper(eta), 1000, 1);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut cpu = CpuBackend::new(2).unwrap();
    cpu.run(&mut cpu_pop, warm);
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    cpu.run(&mut gpu_pop, warm);
    assert_eq!(cpu_pop.counters, gpu_pop.counters);
    let (before, before_ctr) = (cpu_pop.nets.clone(), cpu_pop.counters.clone());
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    cpu.run(&mut cpu_pop, 1);
    g.run(&mut gpu_pop, 1);
    g.sync_to_host(&mut gpu_pop);
    // One step's rewards added to returns the warm-up left (|return| < 8): the backends'
    // rewards differ by a few ulps of 0.01 (as in `one_update_agrees_with`), and the sum
    // rounds once more, by up to half an ulp of the return, 4.8e-7 (measured 1.2e-7).
    same_run(&mut cpu_pop, &mut gpu_pop, 1e-6);
    let d = network_differences(&cpu_pop, &gpu_pop);
    (d, shape_moved(&before, &before_ctr, &cpu_pop))
}

#[test]
fn one_step_of_centre_and_shape_learning_agrees_with_the_cpu() {
    let cases = [
        (
            "pendulum",
            one_shape_step_agrees(&Pendulum::default(), 10.0, 3000),
        ),
        ("plain", one_shape_step_agrees(&plain(), 1.0, 300)),
        (
            "hierarchical",
            one_shape_step_agrees(&hierarchical(), 1.0, 300),
        ),
    ];
    for (what, (d, (dc, dm))) in cases {
        println!(
            "{what}: relative differences centres {:.2e}, mu {:.2e}, weights {:.2e}; the step \
             moved centres up to {dc:.2e} radii, widths up to {dm:.2e}",
            d[0], d[1], d[2]
        );
        // The networks' bound of `one_learning_step_agrees_with_the_cpu`: the grown networks
        // are bit-equal and the step runs in the same order of operations, so only the plant
        // and the transcendental functions (exp, atan) round differently; measured on lavapipe
        // at most 2.4e-7 (2 ulps), against 1e-6 (software) and 4e-5 (hardware).
        let (bound, _) = one_step_bounds();
        for (part, e) in ["centres", "mu", "weights"].iter().zip(d) {
            assert!(
                e < bound,
                "{what} {part}: relative error {e:e} (> {bound:e})"
            );
        }
        // The step itself moved units by far more than the tolerance, so a backend that
        // skipped (or mis-ordered) either network's update would fail above.
        assert!(
            dc > 1e-3 && dm > 1e-3,
            "{what}: moved {dc:e} radii, widths {dm:e}"
        );
    }
}

/// A run with centre and shape learning on: counters and events (trial ends, sub-tasks) the
/// same on both backends, networks within `tol`. Returns the differences and how far the last
/// `tail` steps moved the units (on the CPU).
fn shape_run_agrees<T: GpuTask + Clone>(
    task: &T,
    eta: f32,
    steps: u32,
    tail: u32,
    tol: f32,
) -> ([f32; 3], (f32, f32)) {
    let s = specs(64, &shape_hyper(eta), 1000, 1);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut cpu = CpuBackend::new(2).unwrap();
    cpu.run(&mut cpu_pop, steps - tail);
    let (before, before_ctr) = (cpu_pop.nets.clone(), cpu_pop.counters.clone());
    cpu.run(&mut cpu_pop, tail);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    g.run(&mut gpu_pop, steps - tail);
    g.run(&mut gpu_pop, tail);
    g.sync_to_host(&mut gpu_pop);
    let trials: u32 = cpu_pop.counters.iter().map(|c| c.trial).sum();
    let moved = shape_moved(&before, &before_ctr, &cpu_pop);
    if !software() {
        // On hardware the plants part by far more than rounding within these runs (see
        // `learning_off_trajectories_agree`), allocation decisions differ, and the networks
        // are no longer comparable unit by unit: compare the 64 learners as populations.
        populations_agree(task.name(), &cpu_pop, &gpu_pop, steps);
        return ([0.0; 3], moved);
    }
    // Returns of up to `steps` rewards whose plants part by the differences below: measured
    // at most 6.6e-7 on lavapipe; bound 1e-4.
    let ret = same_run(&mut cpu_pop, &mut gpu_pop, 1e-4);
    let d = network_differences(&cpu_pop, &gpu_pop);
    println!(
        "{}, η_c = η_M = {eta}, {steps} steps ({trials} trials ended): relative differences \
         centres {:.2e}, mu {:.2e}, weights {:.2e}, returns {ret:.2e}; the last {tail} steps \
         moved centres up to {:.2e} radii, widths up to {:.2e}",
        task.name(),
        d[0],
        d[1],
        d[2],
        moved.0,
        moved.1
    );
    for (part, e) in ["centres", "mu", "weights"].iter().zip(d) {
        assert!(
            e < tol,
            "{} {part}: relative error {e:e} (> {tol:e})",
            task.name()
        );
    }
    (d, moved)
}

#[test]
fn runs_with_centre_and_shape_learning_agree_with_the_cpu() {
    // Tolerances: a single step agrees to ~2e-7 (the one-step test above); over a run the
    // plants' f32 rounding differences grow (the robot's contacts amplify them fastest: with
    // learning off, its joint states part by up to 1e-3 in 300 steps) and reach the networks
    // through the allocation sites, the basis and the TD errors. Measured on lavapipe
    // (centres, μ, weights): the pendulum (300 steps, η = 10) 7.9e-6, 9.3e-7, 1.5e-5; the
    // robot (100 steps, η = 1) 8.7e-5, 1.6e-5, 4.4e-4. The bounds, 1e-4 and 2e-3, leave a
    // factor of 4.5 to 7 over the worst part. Shape learning itself moves centres by radii
    // and widths by factors within these runs (asserted below), so a port error shows orders
    // of magnitude above the bounds. The robot runs 100 steps only: by 300 steps rounding
    // alone (shape learning off) has changed 3 of the 64 learners' allocation decisions, and
    // their networks are then no longer comparable unit by unit.
    // 1-s pendulum trials, so that its runs have trial ends (timeouts) to compare too.
    let pendulum = Pendulum {
        trial_seconds: 1.0,
        ..Pendulum::default()
    };
    let (_, (pc, pm)) = shape_run_agrees(&pendulum, 10.0, 300, 100, 1e-4);
    let (_, (rc, rm)) = shape_run_agrees(&plain(), 1.0, 100, 30, 2e-3);
    for (what, dc, dm) in [("pendulum", pc, pm), ("plain", rc, rm)] {
        assert!(
            dc > 0.01 && dm > 0.01,
            "{what}: moved {dc:e} radii, widths {dm:e}"
        );
    }
}

/// Two populations of the same 64 learners, run `steps` steps on two backends whose
/// trajectories parted, agree as populations: trials ended (Wilson 95 % intervals of the
/// ended trials per learner-step overlap) and the mean number of units per network (within
/// three standard errors of the difference, plus one unit).
fn populations_agree<T: Task>(what: &str, a: &Population<T>, b: &Population<T>, steps: u32) {
    let ended = |p: &Population<T>| p.counters.iter().map(|c| c.trial as usize).sum::<usize>();
    let n = a.len() * steps as usize;
    let (wa, wb) = (wilson(ended(a), n), wilson(ended(b), n));
    assert!(
        overlap(wa, wb),
        "{what}: trials ended cpu {wa:?}, gpu {wb:?} (Wilson 95 %, {n} learner-steps)"
    );
    let units = |p: &Population<T>| -> Vec<f64> {
        p.counters
            .iter()
            .flat_map(|c| c.units.iter().map(|&u| u as f64))
            .collect()
    };
    let (ua, ub) = (units(a), units(b));
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let var = |v: &[f64]| {
        let m = mean(v);
        v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0).max(1.0)
    };
    let se = ((var(&ua) + var(&ub)) / ua.len() as f64).sqrt();
    let (ma, mb) = (mean(&ua), mean(&ub));
    println!("{what}: units per network cpu {ma:.1}, gpu {mb:.1} (se {se:.2})");
    assert!(
        (ma - mb).abs() <= 3.0 * se + 1.0,
        "{what}: units per network cpu {ma:.1}, gpu {mb:.1} (se of the difference {se:.2})"
    );
}

/// Every output function runs the same on both backends: 64 plain learners with strong
/// exploration, so that commands reach the saturated ends, over 150 learning steps.
#[test]
fn every_output_function_agrees_with_the_cpu() {
    for squash in [learner::Squash::Tanh, learner::Squash::Clip] {
        let hyper = Hyper {
            squash,
            sigma0: 3.0,
            v_init: -1.0,
            ..Hyper::default()
        };
        let s = specs(64, &hyper, 1000, 1);
        let mut cpu_pop = Population::new(plain(), &s).unwrap();
        let mut gpu_pop = Population::new(plain(), &s).unwrap();
        CpuBackend::new(2).unwrap().run(&mut cpu_pop, 150);
        let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
        g.run(&mut gpu_pop, 150);
        g.sync_to_host(&mut gpu_pop);
        let lay = cpu_pop.layout;
        // Per learner, the largest |Δq|, |Δq̇| after 150 steps, in increasing order.
        let mut dev: Vec<f32> = (0..cpu_pop.len())
            .map(|i| {
                let o = i * lay.state_len();
                max_abs(&cpu_pop.state[o..o + 10], &gpu_pop.state[o..o + 10])
            })
            .collect();
        dev.sort_by(f32::total_cmp);
        let (median, q) = (dev[dev.len() / 2], dev[dev.len() - 4]);
        println!(
            "{squash:?}: |Δq|, |Δq̇| after 150 steps: median {median:.2e}, 4th largest {q:.2e}, \
             largest {:.2e}",
            dev[dev.len() - 1]
        );
        if !software() {
            // Hardware: 150 strongly exploring steps part the trajectories (the normal draws
            // alone may differ by 4e-3, tests/gpu_rng.rs); compare the populations.
            populations_agree(&format!("{squash:?}"), &cpu_pop, &gpu_pop, 150);
            continue;
        }
        // Saturated, strongly exploring commands for 150 steps, into the stops and through
        // contacts: the ulp-level differences of the first step (9.8e-6 in the plant, see
        // `one_step_bounds`) grow, on lavapipe, to a median of about 1e-5 and at most about
        // 1e-2 in all but the few learners whose contact or stop events fall one sub-step
        // apart (measured: one learner of 64 at 4.1e-2, the next 2.8e-4). So the bounds are
        // on the median, 1e-3, and on the 4th largest, 3e-2; an output function ported
        // wrongly moves the commands of every learner by tenths of their range from the first
        // step, and the joints by more than that within these 1.5 s.
        assert!(median < 1e-3, "{squash:?}: median {median:e}");
        assert!(q < 3e-2, "{squash:?}: 4th largest {q:e}");
        let falls = |p: &Population<Plain>| p.counters.iter().map(|c| c.trial).sum::<u32>();
        assert_eq!(falls(&cpu_pop), falls(&gpu_pop), "{squash:?}: trials ended");
    }
}
