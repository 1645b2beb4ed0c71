//! The CPU step's vectorised kernels against their scalar references (bit for bit), and the
//! determinism of full-network populations: the same results for 1 and 2 threads and for a
//! learner alone and in a population.

#![allow(clippy::needless_range_loop)] // the reference is written unit by unit

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use standup::config::{Experiment, TaskKind};
use standup::gsbf::{self, Gsbf, BASIS_CUTOFF, LANES};
use standup::learner::{Hyper, Schedule};
use standup::population::cpu::CpuBackend;
use standup::population::{Backend, LearnerSpec, Population};
use standup::task::plain::Plain;

/// Whether two f32 are the same value bit for bit (any NaN equals any NaN).
fn same(a: f32, b: f32) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Distance in units in the last place between an f32 and the exact value (an f64), measured
/// in the f32 spacing at the exact value.
fn ulps(got: f32, exact: f64) -> f64 {
    let e = exact as f32;
    let spacing = (f32::from_bits(e.to_bits() + 1) - e) as f64;
    ((got as f64 - exact) / spacing).abs()
}

#[test]
fn the_fast_exp_is_within_two_ulp_of_the_exact_value_and_its_block_form_is_bit_identical() {
    eprintln!("vectorised kernels in use: {}", gsbf::simd_available());
    let mut z = [0.0f32; LANES];
    let mut n = 0;
    let mut checked = 0u64;
    let mut worst = 0.0f64;
    let mut run = |v: f32, z: &mut [f32; LANES], n: &mut usize| {
        z[*n] = v;
        *n += 1;
        if *n == LANES {
            let e = gsbf::exp_block(z);
            for j in 0..LANES {
                let x = z[j];
                let s = gsbf::exp_fast(x);
                assert!(
                    same(e[j], s),
                    "exp_block({x:e}) = {} but exp_fast = {s}",
                    e[j]
                );
                if x.is_nan() {
                    assert!(s.is_nan());
                } else if x < gsbf::EXP_FAST_MIN {
                    assert_eq!(s.to_bits(), 0, "exp({x:e}) below the flush point");
                } else if x > gsbf::EXP_FAST_MAX {
                    assert_eq!(s, f32::INFINITY, "exp({x:e})");
                } else {
                    let exact = (x as f64).exp();
                    let u = ulps(s, exact);
                    worst = worst.max(u);
                    assert!(u <= 2.0, "exp({x:e}) = {s:e}, exact {exact:e}: {u:.2} ulp");
                }
            }
            checked += LANES as u64;
            *n = 0;
        }
    };
    // Every 16th f32 from 0 to 89 and from −0 to −110 (the range the softmax sees and past
    // both ends), then the special values.
    for bits in (0u32..0x42b2_0000).step_by(16) {
        run(f32::from_bits(bits), &mut z, &mut n);
    }
    for bits in (0x8000_0000u32..0xc2dc_0000).step_by(16) {
        run(f32::from_bits(bits), &mut z, &mut n);
    }
    for v in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MIN_POSITIVE,
        -f32::MIN_POSITIVE,
        1e-45,
        -1e-45,
        gsbf::EXP_FAST_MAX,
        88.72283,
        88.5,
        gsbf::EXP_FAST_MIN,
        -87.33654,
        -87.0,
        -105.0,
        -1e30,
        1e30,
        0.0,
        -0.0,
    ] {
        run(v, &mut z, &mut n);
    }
    while n != 0 {
        run(-0.5, &mut z, &mut n);
    }
    assert!(checked > 50_000_000);
    assert_eq!(gsbf::exp_fast(0.0), 1.0);
    assert_eq!(gsbf::exp_fast(-0.0), 1.0);
    eprintln!("worst error: {worst:.3} ulp");
}

#[test]
fn the_shifted_exp_sum_equals_the_reference_bit_for_bit() {
    let mut rng = StdRng::seed_from_u64(3);
    for len in [0usize, 1, 7, 8, 9, 64, 203, 1000] {
        for spread in [1.0f32, 30.0, 200.0, 2000.0] {
            let mut v: Vec<f32> = (0..len).map(|_| -rng.random::<f32>() * spread).collect();
            if len > 20 {
                // Whole blocks far away, entries in the underflow band, −∞, −0.
                for x in &mut v[8..16] {
                    *x = -500.0;
                }
                v[3] = -104.0;
                v[17] = f32::NEG_INFINITY;
                v[18] = -0.0;
            }
            let lmax = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let (mut a, mut b) = (v.clone(), v.clone());
            let sa = gsbf::exp_shifted_sum(&mut a, lmax);
            let sb = gsbf::exp_shifted_sum_ref(&mut b, lmax);
            assert!(same(sa, sb), "len {len} spread {spread}: {sa} vs {sb}");
            for (x, y) in a.iter().zip(&b) {
                assert!(same(*x, *y));
            }
        }
    }
}

/// A 6-input network of `k` units spread over a box, weights in ±2.
fn network(rng: &mut StdRng, k: usize, n_out: usize) -> Gsbf {
    let mut g = Gsbf::new(6, n_out, 1000);
    for _ in 0..k {
        let c: Vec<f32> = (0..6).map(|_| rng.random_range(-1.0..1.0)).collect();
        let m: Vec<f32> = (0..6).map(|_| rng.random_range(0.5..8.0)).collect();
        let w: Vec<f32> = (0..n_out).map(|_| rng.random_range(-2.0..2.0)).collect();
        assert!(g.view_mut().add_unit(&c, &m, &w));
    }
    g
}

/// The evaluation written out unit by unit with `gsbf::exp_fast`, as docs/model.md §4.3 and the module docs
/// state it: the reference every vectorised path must equal.
fn reference(g: &Gsbf, x: &[f32], basis: &mut [f32], y: &mut [f32]) -> f32 {
    let v = g.view();
    let d = v.shape.dim;
    let k = v.count;
    let mut lmax = f32::NEG_INFINITY;
    for u in 0..k {
        let (c, m, _) = v.unit(u);
        basis[u] = gsbf::log_activation(x, &c[..d], &m[..d], 0);
        lmax = lmax.max(basis[u]);
    }
    let mut lanes = [0.0f32; 64];
    for u in 0..k {
        let z = basis[u] - lmax;
        basis[u] = gsbf::exp_fast(z);
        lanes[u % 64] += basis[u];
    }
    let inv = 1.0 / tree(&mut lanes);
    for b in &mut basis[..k] {
        let q = *b * inv;
        *b = if q < BASIS_CUTOFF { 0.0 } else { q };
    }
    let no = v.shape.n_out;
    for j in 0..no {
        let mut lanes = [0.0f32; 64];
        for u in 0..k {
            lanes[u % 64] += v.weight(u, j) * basis[u];
        }
        y[j] = tree(&mut lanes);
    }
    lmax.exp()
}

/// The fixed order of a sum over units (docs/performance.md): 64 lanes, unit u into lane
/// u mod 64 from +0, then the pairwise tree p[l] += p[l + w] for w = 32, 16, …, 1.
fn tree(p: &mut [f32; 64]) -> f32 {
    for w in [32, 16, 8, 4, 2, 1] {
        for l in 0..w {
            p[l] += p[l + w];
        }
    }
    p[0]
}

#[test]
fn sums_over_units_take_the_lane_order_not_the_unit_order() {
    // 1 + 2^-24 + 2^-24 + …: in unit order every small term is lost to rounding; in lanes
    // of 64 the small terms of lanes 1.. meet each other first and survive.
    let n = 256;
    let mut v = vec![2f32.powi(-24); n];
    v[0] = 1.0;
    let serial = v.iter().fold(0.0f32, |a, &b| a + b);
    assert_eq!(serial, 1.0);
    let mut lanes = [0.0f32; 64];
    for (u, &x) in v.iter().enumerate() {
        lanes[u % 64] += x;
    }
    let expect = tree(&mut lanes);
    assert!(expect > 1.0);
    let mut p = [0.0f32; 64];
    for (u, &x) in v.iter().enumerate() {
        p[u % 64] += x;
    }
    // exp_shifted_sum of ln v with lmax 0 gives back v's sum in the lane order.
    let mut logs: Vec<f32> = v.iter().map(|x| x.ln()).collect();
    let s = gsbf::exp_shifted_sum(&mut logs, 0.0);
    let mut logs2: Vec<f32> = v.iter().map(|x| x.ln()).collect();
    let s_ref = gsbf::exp_shifted_sum_ref(&mut logs2, 0.0);
    assert_eq!(s.to_bits(), s_ref.to_bits());
    let mut lanes = [0.0f32; 64];
    for (u, &x) in logs2.iter().enumerate() {
        lanes[u % 64] += x;
    }
    assert_eq!(s.to_bits(), tree(&mut lanes).to_bits());
    assert!(s > 1.0, "the lane order keeps the small terms: {s}");
    // The output sum, 1 output and 2, with weights 1: the same lane order.
    for n_out in [1usize, 2] {
        let mut g = Gsbf::new(1, n_out, n);
        for _ in 0..n {
            assert!(g.view_mut().add_unit(&[0.0], &[1.0], &vec![1.0; n_out]));
        }
        let mut y = [0.0f32; 2];
        g.view().output_from_basis(&v, &mut y);
        for j in 0..n_out {
            assert_eq!(
                y[j].to_bits(),
                expect.to_bits(),
                "{n_out} outputs, output {j}"
            );
        }
        g.view().output_from_basis_ref(&v, &mut y);
        assert_eq!(y[0].to_bits(), expect.to_bits());
    }
    assert_eq!(gsbf::lane_tree_sum(&mut p).to_bits(), expect.to_bits());
}

#[test]
fn full_network_evaluation_equals_the_unit_by_unit_reference_bit_for_bit() {
    let mut rng = StdRng::seed_from_u64(11);
    for (k, n_out) in [(1000, 1), (1000, 2), (999, 2), (250, 1), (13, 2)] {
        let g = network(&mut rng, k, n_out);
        let (mut b1, mut b2) = (vec![0.0; 1000], vec![0.0; 1000]);
        let (mut y1, mut y2) = ([0.0; 2], [0.0; 2]);
        let mut cut = 0;
        for _ in 0..40 {
            let x: Vec<f32> = (0..6).map(|_| rng.random_range(-1.2..1.2)).collect();
            let a1 = g.view().evaluate(&x, &mut b1, &mut y1);
            let a2 = reference(&g, &x, &mut b2, &mut y2);
            assert!(same(a1, a2));
            for u in 0..k {
                assert!(same(b1[u], b2[u]), "K {k} unit {u}");
            }
            for j in 0..n_out {
                assert!(
                    same(y1[j], y2[j]),
                    "K {k} output {j}: {} vs {}",
                    y1[j],
                    y2[j]
                );
            }
            cut += b1[..k]
                .chunks(LANES)
                .filter(|c| c.iter().all(|&b| b == 0.0))
                .count();
        }
        if k >= 250 {
            assert!(
                cut > 0,
                "K {k}: no block of cut units, the cut went untested"
            );
        }
    }
}

#[test]
fn evaluation_with_uniform_widths_equals_the_general_one_bit_for_bit() {
    let mut rng = StdRng::seed_from_u64(17);
    // 6 and 2 inputs (the fixed-dimension passes), 3 inputs and a periodic input (the general
    // pass); unit counts with and without a partial block.
    for (dim, periodic, k, n_out) in [
        (6usize, 0u32, 1000usize, 1usize),
        (6, 0, 999, 2),
        (6, 0, 13, 2),
        (2, 0, 1000, 2),
        (3, 0, 333, 1),
        (2, 0b01, 517, 1),
    ] {
        let mu: Vec<f32> = (0..dim).map(|_| rng.random_range(0.5..8.0)).collect();
        let mut g = Gsbf::new(dim, n_out, 1000);
        g.shape.periodic = periodic;
        for _ in 0..k {
            let c: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.0..1.0)).collect();
            let w: Vec<f32> = (0..n_out).map(|_| rng.random_range(-2.0..2.0)).collect();
            assert!(g.view_mut().add_unit(&c, &mu, &w));
        }
        let (mut b1, mut b2) = (vec![0.0; 1000], vec![0.0; 1000]);
        let (mut y1, mut y2) = ([0.0; 2], [0.0; 2]);
        for t in 0..40 {
            let mut x: Vec<f32> = (0..dim).map(|_| rng.random_range(-1.2..1.2)).collect();
            if t == 0 {
                x[0] = 40.0; // far from every unit: every raw activation underflows
            }
            let a1 = g.view().evaluate(&x, &mut b1, &mut y1);
            let a2 = g.view().evaluate_uniform(&x, &mu, &mut b2, &mut y2);
            assert!(same(a1, a2), "dim {dim} K {k}: max {a1} vs {a2}");
            for u in 0..k {
                assert!(same(b1[u], b2[u]), "dim {dim} K {k} unit {u}");
            }
            for j in 0..n_out {
                assert!(same(y1[j], y2[j]), "dim {dim} K {k} output {j}");
            }
        }
        // A unit with other widths is seen by the general evaluation only: the fast path is
        // for networks whose widths are all `mu`, which the caller guarantees.
        let other: Vec<f32> = mu.iter().map(|m| m * 3.0).collect();
        let c = vec![0.0; dim];
        let w = vec![1.0; n_out];
        if g.view_mut().add_unit(&c, &other, &w) {
            let x = vec![0.1; dim];
            g.view().evaluate(&x, &mut b1, &mut y1);
            g.view().evaluate_uniform(&x, &mu, &mut b2, &mut y2);
            assert!(
                !same(b1[k], b2[k]),
                "dim {dim}: the widths were read after all"
            );
        }
    }
}

#[test]
fn the_output_sum_adds_every_unit_so_a_cut_unit_with_a_non_finite_weight_makes_nan() {
    let mut rng = StdRng::seed_from_u64(5);
    let mut g = network(&mut rng, 64, 1);
    let mut basis = vec![0.0f32; 64];
    basis[40] = 0.5;
    let w0 = 2 * 1000 * 6;
    g.data[w0 + 3] = f32::INFINITY; // a cut unit: inf · 0 = NaN, as in the reference
    let (mut y1, mut y2) = ([0.0f32], [0.0f32]);
    g.view().output_from_basis(&basis, &mut y1);
    g.view().output_from_basis_ref(&basis, &mut y2);
    assert!(y1[0].is_nan() && y2[0].is_nan());
    g.data[w0 + 3] = 1.0;
    g.view().output_from_basis(&basis, &mut y1);
    g.view().output_from_basis_ref(&basis, &mut y2);
    assert!(same(y1[0], y2[0]));
}

fn specs(seeds: std::ops::Range<u32>, hyper: &Hyper) -> Vec<LearnerSpec> {
    seeds
        .map(|seed| LearnerSpec {
            seed,
            hyper: hyper.clone(),
            schedule: Schedule {
                trials: u32::MAX,
                stop_at_success: false,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect()
}

/// Plain-task learners whose networks fill to K_max = 1000 within the first thousand steps
/// (allocation on every step), then run full: nets and counters after `steps`.
fn full_run(seeds: std::ops::Range<u32>, threads: usize, steps: u32) -> (Vec<f32>, Vec<[u32; 2]>) {
    let e = Experiment::for_task(TaskKind::Plain);
    let hyper = Hyper {
        e_max: 0.0,
        a_min: 1.0,
        ..e.learner.clone()
    };
    let task = Plain::new(e.plain.clone(), e.robot.clone(), hyper.dt as f64).unwrap();
    let mut pop = Population::new(task, &specs(seeds, &hyper)).unwrap();
    let mut backend = CpuBackend::new(threads).unwrap();
    let mut done = 0;
    while done < steps {
        backend.run(&mut pop, 250);
        pop.take_events();
        done += 250;
    }
    let units = pop
        .counters
        .iter()
        .map(|c| [c.units[0], c.units[1]])
        .collect();
    (pop.nets.clone(), units)
}

#[test]
fn full_networks_give_the_same_results_for_any_thread_count_and_alone() {
    let (one, u1) = full_run(0..4, 1, 1500);
    let (two, u2) = full_run(0..4, 2, 1500);
    assert!(u1.iter().all(|u| u[0] == 1000 && u[1] == 1000), "{u1:?}");
    assert_eq!(u1, u2);
    assert!(one.iter().zip(&two).all(|(a, b)| same(*a, *b)));
    let (alone, ua) = full_run(2..3, 2, 1500);
    assert_eq!(ua[0], u1[2]);
    let per = one.len() / 4;
    assert!(alone
        .iter()
        .zip(&one[2 * per..3 * per])
        .all(|(a, b)| same(*a, *b)));
}

/// The hierarchical task of its default experiment.
fn hierarchical() -> (Experiment, standup::task::hierarchical::Hierarchical) {
    let e = Experiment::for_task(TaskKind::Hierarchical);
    let task = standup::task::hierarchical::Hierarchical::new(
        e.hierarchical.clone(),
        e.plain.clone(),
        e.robot.clone(),
        e.learner.dt as f64,
    )
    .unwrap();
    (e, task)
}

#[test]
fn prefilled_networks_are_deterministic_and_the_same_for_any_thread_count() {
    let fill = |threads: usize| {
        let (e, task) = hierarchical();
        let mut pop = Population::new(task, &specs(0..3, &e.learner)).unwrap();
        let mut backend = CpuBackend::new(threads).unwrap();
        standup::bench::prefill(&mut backend, &mut pop, &mut None, 300);
        (
            pop.nets.clone(),
            pop.counters.iter().map(|c| c.units).collect::<Vec<_>>(),
            pop.params[0].e_max,
        )
    };
    let (a, ua, e_max) = fill(1);
    let (b, ub, _) = fill(2);
    assert_eq!(ua, ub);
    assert!(a.iter().zip(&b).all(|(x, y)| same(*x, *y)));
    // Every network of every pair has 300 units, and training's e_max is back.
    for u in &ua {
        assert!(u[..6].iter().all(|&k| k == 300), "{u:?}");
    }
    assert_eq!(
        e_max,
        Experiment::for_task(TaskKind::Hierarchical).learner.e_max
    );
}

/// Whether every active unit of every network in `nets` (one learner's, `units` per network)
/// has the inverse widths `mu`.
fn widths_all(lay: &standup::learner::Layout, nets: &[f32], units: &[u32], mu: &[f32]) -> bool {
    (0..lay.n_pairs).all(|p| {
        let (c0, _, a0) = lay.pair_offsets(p);
        [
            (lay.critic, c0, units[2 * p]),
            (lay.actor, a0, units[2 * p + 1]),
        ]
        .into_iter()
        .all(|(shape, off, k)| {
            let v = shape.view(&nets[off..], k);
            (0..v.count).all(|u| (0..lay.dim).all(|i| v.inv_width(u, i) == mu[i]))
        })
    })
}

#[test]
fn training_gives_every_unit_the_learners_widths_so_the_evaluations_may_skip_them() {
    // The premise of `Params::widths_uniform`: with no grid and no shape learning, every unit
    // training allocates (the first of each network, the allocation rule's, a prefill's
    // copies of a full pair) has the learner's μ.
    let (e, task) = hierarchical();
    let mut pop = Population::new(task, &specs(0..2, &e.learner)).unwrap();
    let mut backend = CpuBackend::new(2).unwrap();
    standup::bench::prefill(&mut backend, &mut pop, &mut None, 200);
    backend.run(&mut pop, 3000);
    let lay = pop.layout;
    let per = pop.nets.len() / 2;
    for i in 0..2 {
        let p = pop.params[i];
        assert!(pop.counters[i].units[..6].iter().all(|&k| k >= 200));
        assert!(widths_all(
            &lay,
            &pop.nets[i * per..(i + 1) * per],
            &pop.counters[i].units,
            &p.mu
        ));
    }
    let (nets, units) = full_run(0..2, 2, 1500);
    let e = Experiment::for_task(TaskKind::Plain);
    let task = Plain::new(e.plain.clone(), e.robot.clone(), e.learner.dt as f64).unwrap();
    let pop = Population::new(task, &specs(0..2, &e.learner)).unwrap();
    let per = nets.len() / 2;
    for (i, u) in units.iter().enumerate() {
        assert_eq!(u, &[1000, 1000]);
        assert!(widths_all(
            &pop.layout,
            &nets[i * per..(i + 1) * per],
            u,
            &pop.params[i].mu
        ));
    }
}

#[test]
fn a_unit_written_with_other_widths_turns_the_width_shortcut_off() {
    // The evaluations skip the per-unit widths only while every unit has the learner's μ; a
    // unit written into a network directly, with other widths, is seen at the next step.
    let e = Experiment::for_task(TaskKind::Plain);
    let task = Plain::new(e.plain.clone(), e.robot.clone(), e.learner.dt as f64).unwrap();
    let mut pop = Population::new(task.clone(), &specs(0..1, &e.learner)).unwrap();
    let lay = pop.layout;
    let p = pop.params[0];
    for _ in 0..50 {
        standup::learner::step(&task, &lay, &p, &mut pop.learner_mut(0)).expect("running");
    }
    let x: Vec<f32> = pop.state[lay.plant_len..lay.plant_len + lay.dim].to_vec();
    let (c0, _, _) = lay.pair_offsets(0);
    {
        let l = pop.learner_mut(0);
        let mut g = lay.critic.view_mut(&mut l.nets[c0..], &mut l.ctr.units[0]);
        let wide: Vec<f32> = p.mu[..lay.dim].iter().map(|m| m / 3.0).collect();
        let mut c = x.clone();
        c[0] += 0.5;
        assert!(g.add_unit(&c, &wide, &[5.0]));
    }
    let (expect, shortcut) = {
        let view = lay.critic.view(&pop.nets[c0..], pop.counters[0].units[0]);
        let mut basis = vec![0.0; lay.critic.capacity];
        let mut y = [0.0f32];
        view.evaluate_uniform(&x, &p.mu, &mut basis, &mut y);
        (view.output(&x)[0], y[0])
    };
    // With the learner's own widths the inserted unit's value would differ.
    assert!(
        !same(shortcut, expect),
        "the inserted unit's widths make no difference"
    );
    let info = standup::learner::step(&task, &lay, &p, &mut pop.learner_mut(0)).expect("running");
    assert!(
        same(info.v, expect),
        "V(x) {} but the critic gives {expect}",
        info.v
    );
}
