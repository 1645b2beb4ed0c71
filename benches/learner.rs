//! One learner step (critic and 2-output actor evaluation, TD update, allocation test) on a
//! 6-D input, with K = 32, 128, 512, 1000 units per network; one evaluation of the 13,230-unit
//! fixed grid, generic against separable; and the step's kernels at K = 1000: the block exp
//! against `f32::exp`, the softmax sum against its scalar reference, a full evaluation, the
//! output sum against its unit-by-unit reference, the LMS step and the trace step.

use criterion::{black_box, criterion_group, criterion_main, BenchmarkId, Criterion};
use standup::gsbf::Gsbf;
use standup::learner::{self, Hyper, Schedule};
use standup::population::{LearnerSpec, Population};
use standup::task::{StepEnd, Task, Transition};

/// A cheap 6-D plant (a damped linear oscillator per coordinate pair, driven by the two
/// actions), so that the measurement is the learner's cost, not the plant's.
#[derive(Debug, Clone)]
struct Oscillator6;

impl Task for Oscillator6 {
    fn name(&self) -> &'static str {
        "oscillator6"
    }
    fn obs_dim(&self) -> usize {
        6
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn state_len(&self) -> usize {
        6
    }
    fn reward_range(&self) -> (f32, f32) {
        (-1.0, 0.0)
    }
    fn default_mu(&self) -> Vec<f32> {
        vec![2.3, 0.18, 2.3, 0.18, 8.0, 0.5]
    }
    fn action_map(&self, _j: usize) -> (f32, f32) {
        (0.0, 1.0)
    }
    fn trial_seconds(&self) -> f32 {
        1e9
    }
    fn reset(&self, _seed: u32, _trial: u32, s: &mut [f32]) {
        s.copy_from_slice(&[0.5, 0.0, -0.5, 0.0, 0.1, 0.0]);
    }
    fn observe(&self, s: &[f32], _sub: usize, obs: &mut [f32]) {
        obs.copy_from_slice(&s[..6]);
    }
    fn advance(&self, s: &mut [f32], a: &[f32], _sub: usize, dt: f32) -> Transition {
        for p in 0..3 {
            let (x, v) = (s[2 * p], s[2 * p + 1]);
            let acc = -4.0 * x - 0.1 * v + a[p % 2];
            s[2 * p + 1] = v + dt * acc;
            s[2 * p] = x + dt * s[2 * p + 1];
        }
        Transition {
            reward: -(s[0] * s[0]).min(1.0),
            end: StepEnd::Running,
            success: false,
        }
    }
}

fn bench_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("learner_step_6d");
    for k in [32u32, 128, 512, 1000] {
        let hyper = Hyper {
            k_max_critic: k,
            k_max_actor: k,
            // The widths every unit gets below, so that the evaluations skip them as in
            // training (`learner::widths_are_mu`).
            mu: vec![2.3, 0.18, 2.3, 0.18, 8.0, 0.5],
            ..Hyper::default()
        };
        let spec = LearnerSpec {
            seed: 1,
            hyper,
            schedule: Schedule {
                trials: u32::MAX,
                stop_at_success: false,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        };
        let mut pop = Population::new(Oscillator6, &[spec]).unwrap();
        let lay = pop.layout;
        let p = pop.params[0];
        // Fill both networks to K units with centres along the trajectory region.
        {
            let mut l = pop.learner_mut(0);
            learner::start_trial(&Oscillator6, &lay, &p, &mut l);
            let (c0, _, a0) = lay.pair_offsets(0);
            for u in l.ctr.units[0]..k {
                let f = u as f32 / k as f32;
                let x = [
                    f - 0.5,
                    (7.0 * f).sin(),
                    0.5 - f,
                    (5.0 * f).cos(),
                    0.1 * f,
                    0.0,
                ];
                lay.critic
                    .view_mut(&mut l.nets[c0..], &mut l.ctr.units[0])
                    .add_unit(&x, &[2.3, 0.18, 2.3, 0.18, 8.0, 0.5], &[-0.5]);
                lay.actor
                    .view_mut(&mut l.nets[a0..], &mut l.ctr.units[1])
                    .add_unit(&x, &[2.3, 0.18, 2.3, 0.18, 8.0, 0.5], &[0.1, -0.1]);
            }
            assert_eq!(l.ctr.units[0], k);
        }
        g.bench_with_input(BenchmarkId::from_parameter(k), &k, |b, _| {
            b.iter(|| {
                let mut l = pop.learner_mut(0);
                let info = learner::step(&Oscillator6, &lay, &p, &mut l);
                // The allocation test runs; requests beyond capacity are refused, so K stays.
                learner::apply_allocations(&lay, &p, &mut l);
                info
            })
        });
    }
    g.finish();
}

/// One evaluation of the docs/model.md §7 grid, (7, 3, 7, 3, 10, 3) = 13,230 units, 2 outputs: the
/// generic path (every unit) against the separable one (1-D bases, kept products only).
fn bench_grid(c: &mut Criterion) {
    let mut g = c.benchmark_group("gsbf_evaluate_13230");
    let mut net = Gsbf::preliminary_grid(2);
    let w0 = 2 * 13_230 * 6;
    for (u, w) in net.data[w0..].iter_mut().enumerate() {
        *w = ((u * 7919) % 101) as f32 / 50.0 - 1.0;
    }
    let n = [7usize, 3, 7, 3, 10, 3];
    let x = [0.3f32, -2.0, -1.0, 4.0, 0.2, -1.0];
    let mut basis = vec![0.0f32; 13_230];
    let mut y = [0.0f32; 2];
    g.bench_function("generic", |b| {
        b.iter(|| net.view().evaluate(black_box(&x), &mut basis, &mut y))
    });
    g.bench_function("separable", |b| {
        b.iter(|| {
            net.view()
                .evaluate_grid(&n, black_box(&x), &mut basis, &mut y)
        })
    });
    g.finish();
}

/// The kernels of one 1000-unit evaluation, vectorised against the scalar reference.
fn bench_kernels(c: &mut Criterion) {
    let mut g = c.benchmark_group("gsbf_kernels_1000");
    let z: Vec<f32> = (0..1000)
        .map(|i| -((i * 37) % 1000) as f32 * 0.09)
        .collect();
    g.bench_function("exp_block", |b| {
        b.iter(|| {
            let mut acc = 0.0f32;
            for c in black_box(&z).chunks_exact(8) {
                acc += standup::gsbf::exp_block(c.try_into().unwrap())[7];
            }
            acc
        })
    });
    g.bench_function("f32_exp", |b| {
        b.iter(|| black_box(&z).iter().map(|v| v.exp()).sum::<f32>())
    });
    let mut v = z.clone();
    g.bench_function("exp_shifted_sum", |b| {
        b.iter(|| {
            v.copy_from_slice(&z);
            standup::gsbf::exp_shifted_sum(&mut v, 0.0)
        })
    });
    g.bench_function("exp_shifted_sum_ref", |b| {
        b.iter(|| {
            v.copy_from_slice(&z);
            standup::gsbf::exp_shifted_sum_ref(&mut v, 0.0)
        })
    });
    // A 1000-unit 2-output network over the region the plain task visits.
    let mut net = Gsbf::new(6, 2, 1000);
    for u in 0..1000 {
        let f = u as f32 / 1000.0;
        let x = [
            3.0 * f - 1.5,
            (7.0 * f).sin(),
            1.5 - 3.0 * f,
            (5.0 * f).cos(),
            0.1 * f,
            0.0,
        ];
        net.view_mut()
            .add_unit(&x, &[2.3, 0.18, 2.3, 0.18, 8.0, 0.5], &[0.1 * f, -0.1 * f]);
    }
    let x = [0.2f32, 0.5, -0.3, 0.1, 0.05, 0.0];
    let mut basis = vec![0.0f32; 1000];
    let mut y = [0.0f32; 2];
    g.bench_function("evaluate", |b| {
        b.iter(|| net.view().evaluate(black_box(&x), &mut basis, &mut y))
    });
    let mu = [2.3, 0.18, 2.3, 0.18, 8.0, 0.5];
    g.bench_function("evaluate_uniform", |b| {
        b.iter(|| {
            net.view()
                .evaluate_uniform(black_box(&x), &mu, &mut basis, &mut y)
        })
    });
    net.view().evaluate(&x, &mut basis, &mut y);
    g.bench_function("output_from_basis", |b| {
        b.iter(|| net.view().output_from_basis(black_box(&basis), &mut y))
    });
    g.bench_function("output_from_basis_ref", |b| {
        b.iter(|| net.view().output_from_basis_ref(black_box(&basis), &mut y))
    });
    g.bench_function("lms_2_outputs", |b| {
        b.iter(|| net.view_mut().lms(black_box(&basis), &[1e-6, -1e-6], 0.01))
    });
    let mut trace = vec![0.0f32; 1000];
    g.bench_function("trace_step", |b| {
        b.iter(|| standup::gsbf::trace_step(&mut trace, black_box(&basis), 0.98, 0.01))
    });
    g.finish();
}

criterion_group!(benches, bench_step, bench_grid, bench_kernels);
criterion_main!(benches);
