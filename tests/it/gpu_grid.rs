//! Fixed grids on the GPU backend (lavapipe in CI): the WGSL softmax's exp against the CPU's,
//! the separable evaluation against the generic one of the same units, and grid learners
//! (the pendulum's 15 × 15 grid, the `grid` task's 13,230 units) against the CPU backend's.
//! These tests fail, not skip, when no adapter exists.

use crate::common::{overlap, run_to_end};
use standup::config::{Experiment, TaskKind};
use standup::gpu::GpuContext;
use standup::gsbf::{self, angle_diff, GsbfView, BASIS_CUTOFF};
use standup::learner::{self, Counters, Hyper, Layout, Schedule};
use standup::population::gpu::{exp_fast_on, GpuBackend, GpuTask};
use standup::population::{cpu::CpuBackend, Backend, Event, LearnerSpec, Population};
use standup::report::wilson;
use standup::task::pendulum::Pendulum;
use standup::task::plain::{Plain, PlainParams};
use standup::task::Task;

fn ctx() -> GpuContext {
    GpuContext::new().expect("a GPU adapter (lavapipe in CI)")
}

/// Whether the adapter is a software one (lavapipe in CI), on which the GPU's plant follows
/// the CPU's closely enough for learning runs to agree run by run.
fn software() -> bool {
    static SOFTWARE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *SOFTWARE.get_or_init(|| standup::train::is_software(&ctx().info))
}

/// The unit roundoff of f32, 2^-24.
const U: f64 = f32::EPSILON as f64 / 2.0;

#[test]
fn the_wgsl_exp_is_the_cpus_exp_fast_bit_for_bit() {
    let c = ctx();
    // Every 257th f32 from −100 to 100 (both ends beyond the flush and the overflow), the
    // ends and their neighbours, ±0 and ±∞.
    let (lo, hi) = ((-100.0f32).to_bits(), 100.0f32.to_bits());
    let mut z: Vec<f32> = (0x8000_0000..=lo)
        .step_by(257)
        .map(f32::from_bits)
        .collect();
    z.extend((0..=hi).step_by(257).map(f32::from_bits));
    for e in [gsbf::EXP_FAST_MIN, gsbf::EXP_FAST_MAX] {
        z.extend([
            e,
            f32::from_bits(e.to_bits() + 1),
            f32::from_bits(e.to_bits() - 1),
        ]);
    }
    z.extend([0.0, -0.0, f32::INFINITY, f32::NEG_INFINITY]);
    let gpu = exp_fast_on(&c, &z);
    let (mut differ, mut flushed) = (0, 0);
    let mut first = None;
    for (&x, &g) in z.iter().zip(&gpu) {
        let e = gsbf::exp_fast(x);
        if e.to_bits() == g.to_bits() {
            continue;
        }
        if e.is_subnormal() && g == 0.0 {
            // An adapter that flushes subnormal results (none below 2^-126 reaches a softmax
            // denominator of at least 1).
            flushed += 1;
        } else {
            differ += 1;
            first.get_or_insert((x, e, g));
        }
    }
    println!(
        "{} values on {} (fma rounds once: {}): {differ} differ, {flushed} flushed",
        z.len(),
        c.adapter_name(),
        c.fma_rounds_once()
    );
    assert_eq!(differ, 0, "first (z, cpu, gpu): {first:?}");
    assert!(exp_fast_on(&c, &[f32::NAN])[0].is_nan());
    // lavapipe's fma rounds twice (a product and a sum), and the kernels emulate it there.
    if software() {
        assert!(!c.fma_rounds_once());
    }
}

/// A small counter-based generator for test inputs.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    /// Uniform in [0, 1).
    fn unit(&mut self) -> f32 {
        (self.next() >> 40) as f32 / (1u64 << 24) as f32
    }
}

/// Grid learners with `hyper` on the first trial's first step, then every network's weights
/// drawn in [−1, 1] and each learner's input x_k placed for the evaluation: per input, at a
/// random point within three widths of the range, on a centre, halfway between two centres
/// (where two entries of each input share the softmax, and the products of such inputs'
/// outer entries fall below the cut-off while their factors do not), or five widths beyond
/// an end of the range.
fn evaluation_population<T: Task + Clone>(task: &T, hyper: &Hyper, n: u32) -> Population<T> {
    let specs = specs(n, hyper, 10, 700);
    let mut pop = Population::new(task.clone(), &specs).unwrap();
    CpuBackend::new(2).unwrap().run(&mut pop, 1);
    let lay = pop.layout;
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let d = lay.dim;
    for i in 0..pop.len() {
        let nl = lay.nets_len();
        let (c0, _, a0) = lay.pair_offsets(0);
        let [mut kc, mut ka] = [pop.counters[i].units[0], pop.counters[i].units[1]];
        let nets = &mut pop.nets[i * nl..(i + 1) * nl];
        for (shape, off, count) in [(lay.critic, c0, &mut kc), (lay.actor, a0, &mut ka)] {
            let g = shape.view_mut(&mut nets[off..], count);
            for w in g.weights.iter_mut() {
                *w = 2.0 * rng.unit() - 1.0;
            }
        }
        let o = i * lay.state_len() + lay.plant_len;
        for k in 0..d {
            let (n_k, lo, hi) = (hyper.grid_n[k] as f32, hyper.grid_lo[k], hyper.grid_hi[k]);
            let w = (hi - lo) / (2.0 * n_k);
            let j = (rng.unit() * n_k).floor().min(n_k - 1.0);
            pop.state[o + k] = match rng.next() % 5 {
                0 | 1 => lo - 3.0 * w + rng.unit() * (hi - lo + 6.0 * w),
                2 => lo + w * (2.0 * j + 1.0),
                3 => lo + w * (2.0 * j + 2.0),
                _ if rng.next() % 2 == 0 => lo - 5.0 * w,
                _ => hi + 5.0 * w,
            };
        }
    }
    pop
}

fn specs(n: u32, hyper: &Hyper, trials: u32, seed0: u32) -> Vec<LearnerSpec> {
    (0..n)
        .map(|k| LearnerSpec {
            seed: seed0 + k,
            hyper: hyper.clone(),
            schedule: Schedule {
                trials,
                stop_at_success: true,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect()
}

/// The grid's axis index of unit u on input i (input 0 slowest).
fn axis_index(n: &[usize], u: usize, i: usize) -> usize {
    let stride: usize = n[i + 1..].iter().product();
    (u / stride) % n[i]
}

/// What one comparison of two evaluations of the same grid network found: the largest
/// difference of a basis value and of an output, each over its derived bound (≤ 1 passes),
/// and the units cut on one side only, and of those whose factors all pass the cut-off, the
/// products that fall below it.
#[derive(Default, Debug)]
struct Agreement {
    basis: f64,
    output: f64,
    basis_rel: f64,
    output_rel: f64,
    flips: usize,
    partial_cuts: usize,
    kept: usize,
}

impl Agreement {
    /// Adds unit k, whose basis values are `b` (CPU, GPU) and whose basis bound is `eps`
    /// (relative), to the agreement, and its terms of the output bounds: Σ_j |w| |Δb| into
    /// `dy` and Σ_j |w b| into `wb`. A unit kept on one side only must lie within that bound
    /// of the cut-off, and counts with its whole value.
    fn add_unit(
        &mut self,
        net: &GsbfView,
        k: usize,
        (bc, bg): (f64, f64),
        eps: f64,
        dy: &mut [f64],
        wb: &mut [f64],
    ) {
        let big = bc.max(bg);
        let dk = if (bc == 0.0) != (bg == 0.0) {
            self.flips += 1;
            self.basis = self.basis.max((big / BASIS_CUTOFF as f64 - 1.0) / eps);
            big
        } else {
            if big > 0.0 {
                let diff = (bc - bg).abs();
                self.basis = self.basis.max(diff / (eps * big));
                self.basis_rel = self.basis_rel.max(diff / big);
                self.kept += 1;
            }
            eps * big
        };
        for j in 0..dy.len() {
            let w = net.weight(k, j).abs() as f64;
            dy[j] += w * dk;
            wb[j] += w * big;
        }
    }

    fn merge(&mut self, o: Agreement) {
        self.basis = self.basis.max(o.basis);
        self.output = self.output.max(o.output);
        self.basis_rel = self.basis_rel.max(o.basis_rel);
        self.output_rel = self.output_rel.max(o.output_rel);
        self.flips += o.flips;
        self.partial_cuts += o.partial_cuts;
        self.kept += o.kept;
    }
}

/// The GPU's separable evaluation (`gpu_b`, `gpu_y`) of a grid network against the CPU's
/// generic one of the same units (`evaluate`: every unit's log-activation, one softmax over
/// them, the cut, the lane sums), both at x, within bounds derived from the operations.
///
/// Both start from the same per-input terms t_i = z_i², z_i = μ_i (x_i − c_i) (the same f32
/// operations on the same centres and widths), and compute the same real number, the grid's
/// softmax being exactly the product of its inputs' 1-D softmaxes; they differ by rounding.
/// With u = 2^-24 and first-order error terms:
/// * generic: l_k = −½ Σ_i t_i, summed with (d − 1) roundings, so its error and that of the
///   maximum are within (d − 1) u (|l_k| + |l_max|); the difference l_k − l_max rounds once
///   (u |l_k − l_max|), `exp_fast` errs by 2 ulp (4 u); the denominator S adds the weighted
///   errors of its terms and its own lane sum's, (⌈K/64⌉ + 6) u; 1/S and the product b round
///   once each (2 u);
/// * separable, per input i and entry j: l_ij − max_j rounds once, `exp_fast` 4 u, the 1-D
///   denominator S_i adds its terms' weighted errors and (n_i − 1) u, then 2 u; the product of
///   the d factors rounds d − 1 times.
///
/// A basis value may differ by the sum of both bounds times itself; a unit kept on one side
/// only must lie within that bound of the cut-off. An output y = Σ_k w_k b_k may differ by
/// Σ_k |w_k| |Δb_k| (the bound of each unit, or its whole kept value where it is cut on one
/// side) plus both sums' rounding, (⌈K/64⌉ + ⌈M/64⌉ + 14) u Σ_k |w_k b_k| (each term rounds
/// once, each lane sum by its length, each tree by 6).
fn separable_agrees_with_generic(
    net: &GsbfView,
    n: &[usize],
    x: &[f32],
    gpu_b: &[f32],
    gpu_y: &[f32],
) -> Agreement {
    let (d, k_units) = (net.shape.dim, net.count);
    let per = net.shape.periodic;
    // The terms t_i of each input's entries, as both sides compute them.
    let t: Vec<Vec<f64>> = (0..d)
        .map(|i| {
            let stride: usize = n[i + 1..].iter().product();
            (0..n[i])
                .map(|j| {
                    let u = j * stride;
                    let z = net.inv_width(u, i) * angle_diff(x[i], net.centre(u, i), i, per);
                    (z * z) as f64
                })
                .collect()
        })
        .collect();
    // Separable: per input, entry errors and the 1-D denominators' weighted errors.
    let mut eps_beta: Vec<Vec<f64>> = Vec::with_capacity(d);
    for ti in &t {
        let l: Vec<f64> = ti.iter().map(|t| -0.5 * t).collect();
        let lmax = l.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = l.iter().map(|l| (l - lmax).exp()).collect();
        let eps_e: Vec<f64> = l.iter().map(|l| U * (l - lmax).abs() + 4.0 * U).collect();
        let s: f64 = e.iter().sum();
        let eps_s = e.iter().zip(&eps_e).map(|(e, ep)| e * ep).sum::<f64>() / s
            + (ti.len() as f64 - 1.0) * U;
        eps_beta.push(eps_e.iter().map(|ep| ep + eps_s + 2.0 * U).collect());
    }
    // Generic: per unit.
    let lk: Vec<f64> = (0..k_units)
        .map(|k| -0.5 * (0..d).map(|i| t[i][axis_index(n, k, i)]).sum::<f64>())
        .collect();
    let lmax = lk.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let eps_e: Vec<f64> = lk
        .iter()
        .map(|l| (d as f64 - 1.0) * U * (l.abs() + lmax.abs()) + U * (l - lmax).abs() + 4.0 * U)
        .collect();
    let e: Vec<f64> = lk.iter().map(|l| (l - lmax).exp()).collect();
    let s: f64 = e.iter().sum();
    let eps_s = e.iter().zip(&eps_e).map(|(e, ep)| e * ep).sum::<f64>() / s
        + ((k_units as f64 / 64.0).ceil() + 6.0) * U;
    let mut cpu_b = vec![0.0f32; k_units];
    let mut cpu_y = vec![0.0f32; net.shape.n_out];
    net.evaluate(x, &mut cpu_b, &mut cpu_y);
    let mut a = Agreement::default();
    let no = net.shape.n_out;
    let (mut dy_bound, mut wb) = (vec![0.0f64; no], vec![0.0f64; no]);
    let kept_products: usize = (0..d)
        .map(|i| {
            let stride: usize = n[i + 1..].iter().product();
            (0..n[i])
                .filter(|&j| gpu_b_factor_kept(net, n, x, i, j, stride))
                .count()
        })
        .product();
    for k in 0..k_units {
        let eps_sep: f64 = (0..d)
            .map(|i| eps_beta[i][axis_index(n, k, i)])
            .sum::<f64>()
            + (d as f64 - 1.0) * U;
        let eps = (eps_e[k] + eps_s + 2.0 * U + eps_sep) * (1.0 + 1e-3);
        a.add_unit(
            net,
            k,
            (cpu_b[k] as f64, gpu_b[k] as f64),
            eps,
            &mut dy_bound,
            &mut wb,
        );
    }
    let m = kept_products as f64;
    for j in 0..no {
        let bound =
            dy_bound[j] + ((k_units as f64 / 64.0).ceil() + (m / 64.0).ceil() + 14.0) * U * wb[j];
        let diff = (cpu_y[j] as f64 - gpu_y[j] as f64).abs();
        a.output = a.output.max(diff / bound.max(f64::MIN_POSITIVE));
        a.output_rel = a.output_rel.max(diff / wb[j].max(f64::MIN_POSITIVE));
    }
    // Products of kept factors cut as products (the partial cut-offs the test must meet).
    a.partial_cuts = kept_products
        - (0..k_units)
            .filter(|&k| gpu_b[k] > 0.0)
            .count()
            .min(kept_products);
    a
}

/// Whether entry j of input i passes the cut-off in its 1-D softmax (the CPU's
/// `evaluate_grid` arithmetic, for counting products).
fn gpu_b_factor_kept(
    net: &GsbfView,
    n: &[usize],
    x: &[f32],
    i: usize,
    j: usize,
    stride: usize,
) -> bool {
    let per = net.shape.periodic;
    let l: Vec<f32> = (0..n[i])
        .map(|m| {
            let u = m * stride;
            let z = net.inv_width(u, i) * angle_diff(x[i], net.centre(u, i), i, per);
            -0.5 * z * z
        })
        .collect();
    let lmax = l.iter().cloned().fold(f32::NEG_INFINITY, f32::max);
    let e: Vec<f32> = l.iter().map(|l| gsbf::exp_fast(l - lmax)).collect();
    let s: f32 = e.iter().sum();
    e[j] * (1.0 / s) >= BASIS_CUTOFF
}

/// The GPU's separable evaluation against the CPU's own (`evaluate_grid`): the same
/// operations in the same order but for the exp (f32::exp on the CPU, within 1 ulp; `exp_fast`
/// on the GPU, within 2) and the output sums (the CPU's in product order, the GPU's in lanes).
/// Each 1-D entry e_ij then differs by 3 ulp (6 u); its denominator, summed in the same order
/// from inputs that differ so, by that and both sums' rounding, 2 (n_i − 1) u; the reciprocal
/// and the product round on both sides (4 u): a factor differs by (2 n_i + 14) u, a basis
/// value by the sum over its inputs and both products' rounding, 2 (d − 1) u. An output
/// differs by Σ |w| |Δb| and both sums' rounding, (M + ⌈M/64⌉ + 7) u Σ |w b|.
fn separable_agrees_with_cpu_separable(
    net: &GsbfView,
    n: &[usize],
    x: &[f32],
    gpu_b: &[f32],
    gpu_y: &[f32],
) -> Agreement {
    let d = net.shape.dim;
    let eps = ((0..d).map(|i| 2.0 * n[i] as f64 + 14.0).sum::<f64>() + 2.0 * (d as f64 - 1.0))
        * U
        * (1.0 + 1e-3);
    let mut cpu_b = vec![0.0f32; net.count];
    let mut cpu_y = vec![0.0f32; net.shape.n_out];
    net.evaluate_grid(n, x, &mut cpu_b, &mut cpu_y);
    let mut a = Agreement::default();
    let no = net.shape.n_out;
    let (mut dy, mut wb) = (vec![0.0f64; no], vec![0.0f64; no]);
    let mut m = 0usize;
    for k in 0..net.count {
        let (bc, bg) = (cpu_b[k] as f64, gpu_b[k] as f64);
        let big = bc.max(bg);
        if big > 0.0 {
            m += 1;
        }
        a.add_unit(net, k, (bc, bg), eps, &mut dy, &mut wb);
    }
    for j in 0..no {
        let bound = dy[j] + (m as f64 + (m as f64 / 64.0).ceil() + 7.0) * U * wb[j];
        let diff = (cpu_y[j] as f64 - gpu_y[j] as f64).abs();
        a.output = a.output.max(diff / bound.max(f64::MIN_POSITIVE));
        a.output_rel = a.output_rel.max(diff / wb[j].max(f64::MIN_POSITIVE));
    }
    a
}

/// Evaluate every learner's critic and actor on the GPU (separably) and on the CPU; the
/// agreements with the generic and with the CPU's separable evaluation.
fn evaluations_agree<T: GpuTask + Clone>(task: &T, hyper: &Hyper) -> (Agreement, Agreement) {
    let mut pop = evaluation_population(task, hyper, 32);
    assert!(pop.params[0].separable.get());
    let mut g = GpuBackend::new(ctx(), &pop).unwrap();
    let out = g.evaluate_networks(&mut pop);
    g.sync_to_host(&mut pop);
    let lay = pop.layout;
    let n: Vec<usize> = hyper.grid_n.iter().map(|&k| k as usize).collect();
    let (mut generic, mut own) = (Agreement::default(), Agreement::default());
    for (i, o) in out.iter().enumerate() {
        let ctr = pop.counters[i];
        assert_eq!(ctr.units[0] as usize, n.iter().product::<usize>());
        let o0 = i * lay.state_len() + lay.plant_len;
        let x = pop.state[o0..o0 + lay.dim].to_vec();
        let sc = &pop.scratch[i * lay.scratch_len()..(i + 1) * lay.scratch_len()];
        let kc = lay.critic.capacity;
        let nets = pop.nets_of(i);
        let critic = learner::network(&lay, nets, &ctr, 0, false);
        let actor = learner::network(&lay, nets, &ctr, 0, true);
        let cases = [
            (critic, &sc[..critic.count], &o[..1]),
            (
                actor,
                &sc[2 * kc..2 * kc + actor.count],
                &o[1..1 + lay.n_act],
            ),
        ];
        for (net, b, y) in cases {
            generic.merge(separable_agrees_with_generic(&net, &n, &x, b, y));
            own.merge(separable_agrees_with_cpu_separable(&net, &n, &x, b, y));
        }
    }
    (generic, own)
}

fn pendulum_grid() -> Hyper {
    Experiment::for_task(TaskKind::Pendulum).learner
}

fn robot_grid() -> Hyper {
    Experiment::for_task(TaskKind::Grid).learner
}

fn robot_task() -> Plain {
    let e = Experiment::for_task(TaskKind::Grid);
    Plain::new(e.plain, e.robot, e.learner.dt as f64).unwrap()
}

#[test]
fn the_separable_gpu_evaluation_equals_the_generic_evaluation_of_the_same_units() {
    // The pendulum's 15 × 15 grid (θ periodic), the `grid` task's 7 × 3 × 7 × 3 × 10 × 3,
    // and the edges of what a grid may be: one unit on the periodic input, the most units
    // (64) on the other, over ranges that put most inputs outside.
    let edges = Hyper {
        grid_n: vec![1, 64],
        grid_lo: vec![-0.5, -2.0],
        grid_hi: vec![0.5, 2.0],
        ..pendulum_grid()
    };
    let cases = [
        (
            "pendulum",
            evaluations_agree(&Pendulum::default(), &pendulum_grid()),
        ),
        ("grid", evaluations_agree(&robot_task(), &robot_grid())),
        ("edges", evaluations_agree(&Pendulum::default(), &edges)),
    ];
    for (what, (g, own)) in cases {
        println!(
            "{what}: against the generic evaluation, basis {:.2e} relative ({:.3} of its \
             bound), outputs {:.2e} of Σ|w b| ({:.3} of the bound), {} units kept, {} cut on \
             one side, {} kept products cut; against the CPU's separable evaluation, basis \
             {:.2e} ({:.3}), outputs {:.2e} ({:.3})",
            g.basis_rel,
            g.basis,
            g.output_rel,
            g.output,
            g.kept,
            g.flips,
            g.partial_cuts,
            own.basis_rel,
            own.basis,
            own.output_rel,
            own.output
        );
        for (against, a) in [("generic", &g), ("separable", &own)] {
            assert!(
                a.basis <= 1.0,
                "{what} vs {against}: basis at {} of its bound",
                a.basis
            );
            assert!(
                a.output <= 1.0,
                "{what} vs {against}: outputs at {} of their bound",
                a.output
            );
        }
        assert!(g.kept > 32 * 4, "{what}: {} units kept", g.kept);
        // The inputs halfway between centres cut products of kept factors.
        if what != "edges" {
            assert!(g.partial_cuts > 0, "{what}: no partial cut-off met");
        }
    }
}

/// Normwise relative difference ‖a − b‖∞ / ‖a‖∞.
fn norm_rel(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0.0f32, |m, x| m.max(x.abs())) as f64;
    let diff = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max) as f64;
    diff / scale.max(f64::MIN_POSITIVE)
}

/// A learner's critic and actor (pair 0) in its network words `nets`.
fn pair0<'a>(lay: &Layout, nets: &'a [f32], ctr: &Counters) -> (GsbfView<'a>, GsbfView<'a>) {
    (
        learner::network(lay, nets, ctr, 0, false),
        learner::network(lay, nets, ctr, 0, true),
    )
}

/// Normwise relative differences of two copies `a`, `b` of a learner's networks (pair 0,
/// relative to `a`): critic weights, actor weights, critic trace.
fn differences(lay: &Layout, a: &[f32], b: &[f32], ctr: &Counters) -> [f64; 3] {
    let ((ca, aa), (cb, ab)) = (pair0(lay, a, ctr), pair0(lay, b, ctr));
    let (kc, ka) = (ca.count, aa.count * lay.n_act);
    [
        norm_rel(&ca.weights[..kc], &cb.weights[..kc]),
        norm_rel(&aa.weights[..ka], &ab.weights[..ka]),
        norm_rel(
            &learner::trace(lay, a, 0)[..kc],
            &learner::trace(lay, b, 0)[..kc],
        ),
    ]
}

/// The counters of two populations that ran the same steps, but for the trial returns (f32
/// sums of rewards, which differ by rounding).
fn same_counters(a: &[Counters], b: &[Counters]) {
    let strip = |c: &[Counters]| -> Vec<Counters> {
        c.iter()
            .map(|c| Counters {
                trial_return: 0.0,
                ..*c
            })
            .collect()
    };
    assert_eq!(strip(a), strip(b));
}

/// The bounds of one learning step's differences, derived per learner from the step's
/// arithmetic and the plant's observed difference; see `one_grid_learning_step_agrees_with_the_cpu`.
struct StepBound {
    /// Relative bound of a basis value of a separable evaluation against the CPU's, and of an
    /// output (relative to Σ_k |w_k| b_k ≤ ‖w‖∞).
    eps_b: f64,
    eps_y: f64,
}

impl StepBound {
    fn new(hyper: &Hyper) -> StepBound {
        let d = hyper.grid_n.len() as f64;
        let n: Vec<f64> = hyper.grid_n.iter().map(|&k| k as f64).collect();
        let eps_b = (n.iter().map(|k| 2.0 * k + 14.0).sum::<f64>() + 2.0 * (d - 1.0)) * U;
        let m: f64 = n.iter().map(|k| k.min(4.0)).product();
        StepBound {
            eps_b,
            eps_y: eps_b + (m + (m / 64.0).ceil() + 7.0) * U,
        }
    }
}

/// Grid learners grown on the CPU for `warm` steps, then one more step on each backend:
/// per part (critic weights, actor weights, trace), the largest difference over its bound
/// (≤ 1 passes), the largest normwise relative difference, and the sum of the learners'
/// differences over the sum of the step's own changes on the CPU.
fn one_grid_step_agrees<T: GpuTask + Clone>(
    task: &T,
    hyper: &Hyper,
    warm: u32,
) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let s = specs(32, hyper, 1000, 300);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut cpu = CpuBackend::new(2).unwrap();
    cpu.run(&mut cpu_pop, warm);
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    cpu.run(&mut gpu_pop, warm);
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    let before = cpu_pop.nets.clone();
    cpu.run(&mut cpu_pop, 1);
    g.run(&mut gpu_pop, 1);
    g.sync_to_host(&mut gpu_pop);
    same_counters(&cpu_pop.counters, &gpu_pop.counters);
    let lay = cpu_pop.layout;
    let sb = StepBound::new(hyper);
    let (mut sum_diff, mut sum_step) = ([0.0f64; 3], [0.0f64; 3]);
    let mu: Vec<f64> = (0..lay.dim)
        .map(|i| 2.0 * hyper.grid_n[i] as f64 / (hyper.grid_hi[i] - hyper.grid_lo[i]) as f64)
        .collect();
    let (dt, eta_v, eta_a) = (hyper.dt as f64, hyper.eta_v as f64, hyper.eta_a as f64);
    let kappa = hyper.kappa as f64;
    let (mut over, mut rel) = ([0.0f64; 3], [0.0f64; 3]);
    for i in 0..cpu_pop.len() {
        let ctr = &cpu_pop.counters[i];
        let (na, nb) = (cpu_pop.nets_of(i), gpu_pop.nets_of(i));
        let ((ca, aa), (cb, ab)) = (pair0(&lay, na, ctr), pair0(&lay, nb, ctr));
        assert_eq!(ca.centres, cb.centres, "learner {i}: critic centres");
        assert_eq!(aa.mu, ab.mu, "learner {i}: actor widths");
        let inf = |v: &[f32]| v.iter().fold(0.0f32, |m, x| m.max(x.abs())) as f64;
        let (kc, ka) = (ca.count, aa.count * lay.n_act);
        let (wv, wa) = (inf(&ca.weights[..kc]), inf(&aa.weights[..ka]));
        // x_{k+1} of both plants.
        let o = i * lay.state_len() + lay.plant_len;
        let dx: f64 = (0..lay.dim)
            .map(|k| mu[k] * (cpu_pop.state[o + k] - gpu_pop.state[o + k]).abs() as f64)
            .sum();
        // |∂b_k/∂x_i| ≤ 8 μ_i b_k (kept units lie within 4 widths of x on each input), so
        // |ΔV(x_{k+1})| from the plants' difference is within 8 ‖w_V‖ Σ_i μ_i |Δx_i|.
        let dv = 2.0 * sb.eps_y * wv + 8.0 * wv * dx;
        let ddelta = dv / dt;
        // |δ| of the actor's step: its clip, or the TD error's range (|r| ≤ 1, |V| ≤ ‖w_V‖).
        let delta_a = if hyper.actor_delta_max > 0.0 {
            hyper.actor_delta_max as f64
        } else {
            1.0 + 2.0 * wv / dt
        };
        let eps_bx = sb.eps_b + 8.0 * dx;
        // Critic: η_V Δt Δδ e, e ≤ κ; actor: η_A Δt (Δδ |n| b + |δ_a| |n| Δb), |n| ≤ 4,
        // b ≤ 1; trace: Δt Δb(x_{k+1}) relative to its entries' Δt b.
        let bounds = [
            eta_v * dt * ddelta * kappa / wv,
            eta_a * dt * 4.0 * (ddelta + delta_a * sb.eps_b) / wa,
            eps_bx,
        ];
        let parts = differences(&lay, na, nb, ctr);
        let nb0 = &before[i * lay.nets_len()..(i + 1) * lay.nets_len()];
        let step = differences(&lay, na, nb0, ctr);
        for k in 0..3 {
            over[k] = over[k].max(parts[k] / bounds[k] * (1.0 - 1e-3));
            rel[k] = rel[k].max(parts[k]);
            sum_diff[k] += parts[k];
            sum_step[k] += step[k];
        }
    }
    (
        over,
        rel,
        std::array::from_fn(|k| sum_diff[k] / sum_step[k]),
    )
}

/// One learning step of grid learners, from the same grown networks on both backends.
///
/// Bound, derived per learner: the step's values V(x_k), A(x_k), V(x_{k+1}) come from
/// separable evaluations that agree with the CPU's separable ones within
/// `separable_agrees_with_cpu_separable`'s bounds: a basis value within ε_b =
/// (Σ_i (2 n_i + 14) + 2 (d − 1)) u (90 u for the pendulum, 256 u for the 6-input grid), an
/// output within ε_y = ε_b + (M + ⌈M/64⌉ + 7) u of Σ |w b| ≤ ‖w‖∞, M ≤ Π min(n_i, 4) kept
/// products (16 and 1728). The plants part too (lavapipe's robot, whose sines round
/// differently; the pendulum's agree to the bit there): V(x_{k+1}) moves by
/// 8 ‖w_V‖ Σ_i μ_i |Δx_i| more, |Δx_i| read from the two populations. The TD error
/// δ = r + ((1 − Δt/τ) V' − V)/Δt differs by those over Δt; the critic's step η_V Δt δ e,
/// every trace entry below κ, by η_V Δt κ |Δδ|; the actor's, η_A Δt δ_a n b^A, by
/// η_A Δt 4 (|Δδ| + |δ_a| ε_b) (|n| ≤ 4, b ≤ 1, |δ_a| within its clip or the TD error's
/// range); a trace entry by its new term's Δt (ε_b + 8 Σ_i μ_i |Δx_i|) b. Each part is
/// compared normwise, relative to its ‖·‖∞ on the CPU. The bounds are worst cases (a lane sum
/// of M terms within (M − 1) u of its magnitude, every |n| at 4): the differences measure far
/// below them, and below a hundredth of what the step itself changed.
#[test]
fn one_grid_learning_step_agrees_with_the_cpu() {
    let cases = [
        (
            "pendulum",
            one_grid_step_agrees(&Pendulum::default(), &pendulum_grid(), 3000),
        ),
        (
            "grid",
            one_grid_step_agrees(&robot_task(), &robot_grid(), 200),
        ),
    ];
    for (what, (over, rel, share)) in cases {
        println!(
            "{what}: one step, relative differences critic {:.2e}, actor {:.2e}, trace {:.2e} \
             ({:.3}, {:.3}, {:.3} of their bounds; {:.1e}, {:.1e}, {:.1e} of the step's own \
             changes)",
            rel[0], rel[1], rel[2], over[0], over[1], over[2], share[0], share[1], share[2]
        );
        for (k, part) in ["critic", "actor", "trace"].iter().enumerate() {
            assert!(over[k] <= 1.0, "{what} {part}: at {} of its bound", over[k]);
            // The step changed every part by far more: a backend that skipped or misapplied
            // an update would differ by the change itself.
            assert!(
                share[k] < 1e-2,
                "{what} {part}: {} of the step's change",
                share[k]
            );
        }
    }
}

/// Each learner's trials to its first success (`None`: none within the budget), and the
/// population's per-trial outcomes (trials, successes), from a finished population's events.
fn trials_to_success<T: Task>(pop: &mut Population<T>) -> (Vec<Option<u32>>, usize, usize) {
    let mut first = vec![None; pop.len()];
    let (mut trials, mut successes) = (0, 0);
    for (i, e) in pop.take_events() {
        if let Event::TrialEnded { trial, success, .. } = e {
            trials += 1;
            successes += success as usize;
            if success && first[i].is_none() {
                first[i] = Some(trial + 1);
            }
        }
    }
    (first, trials, successes)
}

/// `n` grid learners from seed `seed0`, `trials` trials each (stopping at the first success),
/// run to the end on the CPU backend and on the GPU's: their trials to success and outcome
/// counts (trials, successes), CPU first.
type Outcomes = (Vec<Option<u32>>, usize, usize);
fn learn_on_both<T: GpuTask + Clone>(
    task: &T,
    hyper: &Hyper,
    n: u32,
    trials: u32,
    seed0: u32,
) -> (Outcomes, Outcomes) {
    let s = specs(n, hyper, trials, seed0);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    run_to_end(&mut CpuBackend::new(2).unwrap(), &mut cpu_pop, 2000);
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    run_to_end(&mut g, &mut gpu_pop, 2000);
    (
        trials_to_success(&mut cpu_pop),
        trials_to_success(&mut gpu_pop),
    )
}

/// The pendulum's swing-up with 8-s trials and a 1-s hold, which its 15 × 15 grid learns
/// in 10–20 trials (seeds 0..8 on the CPU: 11 to 20).
fn short_pendulum() -> Pendulum {
    Pendulum {
        trial_seconds: 8.0,
        hold_seconds: 1.0,
        ..Pendulum::default()
    }
}

/// The `grid` task eased to "do not fall for 1 s" (1-s trials; the head above 0.3 l, about
/// the seated head, at the end): its 13,230-unit networks learn it in 1–30 trials from the
/// seated start (the untrained actor falls within about 0.7 s).
fn eased_robot_task() -> Plain {
    let e = Experiment::for_task(TaskKind::Grid);
    let params = PlainParams {
        trial_seconds: 1.0,
        stand_fraction: 0.3,
        stand_seconds: 0.1,
        ..e.plain
    };
    Plain::new(params, e.robot, e.learner.dt as f64).unwrap()
}

/// Grid learners run `steps` steps from the start on both backends (learning on, trials
/// ending and restarting): per part (critic weights, actor weights, trace), the largest
/// normwise relative difference over the learners, and the trials ended.
fn grid_run_differences<T: GpuTask + Clone>(
    task: &T,
    hyper: &Hyper,
    n: u32,
    steps: u32,
) -> ([f64; 3], u32) {
    let s = specs(n, hyper, 1000, 500);
    let mut cpu_pop = Population::new(task.clone(), &s).unwrap();
    CpuBackend::new(2).unwrap().run(&mut cpu_pop, steps);
    let mut gpu_pop = Population::new(task.clone(), &s).unwrap();
    let mut g = GpuBackend::new(ctx(), &gpu_pop).unwrap();
    // Uneven calls: the GPU's results do not depend on where the calls split the run.
    g.run(&mut gpu_pop, steps / 3);
    g.run(&mut gpu_pop, steps - steps / 3);
    g.sync_to_host(&mut gpu_pop);
    same_counters(&cpu_pop.counters, &gpu_pop.counters);
    let lay = cpu_pop.layout;
    let mut rel = [0.0f64; 3];
    for i in 0..cpu_pop.len() {
        let ctr = &cpu_pop.counters[i];
        let (na, nb) = (cpu_pop.nets_of(i), gpu_pop.nets_of(i));
        let (ca, _) = pair0(&lay, na, ctr);
        assert!(
            ca.weights[..ca.count].iter().any(|&w| w != 0.0),
            "learner {i} learned"
        );
        let parts = differences(&lay, na, nb, ctr);
        for k in 0..3 {
            rel[k] = rel[k].max(parts[k]);
        }
    }
    let trials = cpu_pop.counters.iter().map(|c| c.trial).sum();
    (rel, trials)
}

/// A scripted seed learns in the same number of trials on both backends: the pendulum's
/// swing-up on its 15 × 15 grid, and the `grid` task's 13,230-unit networks on the eased
/// criterion. Seeds 0..8 of each are printed; the scripted seed, 1 (13 and 10 trials on the
/// CPU: learnt, not a lucky first trial), must agree, and, the networks parting by rounding
/// only, so must most of the others.
#[test]
fn a_scripted_seed_takes_the_same_trials_to_success_on_both_backends() {
    let cases = [
        (
            "pendulum",
            learn_on_both(&short_pendulum(), &pendulum_grid(), 8, 100, 0),
        ),
        (
            "grid",
            learn_on_both(&eased_robot_task(), &robot_grid(), 8, 40, 0),
        ),
    ];
    for (what, ((c, ..), (g, ..))) in cases {
        let same = c.iter().zip(&g).filter(|(a, b)| a == b).count();
        println!("{what}: trials to success, seeds 0..8: cpu {c:?}, gpu {g:?} ({same} of 8 alike)");
        assert!(
            c[1].is_some_and(|t| t >= 5),
            "{what}: the scripted seed learns, in more than a few trials: {c:?}"
        );
        assert_eq!(c[1], g[1], "{what}: the scripted seed's trials to success");
        if software() {
            assert!(same >= 6, "{what}: {same} of 8 seeds alike");
        }
    }
}

/// 32 seeds per task: the share of learners that succeed, and the per-trial success rate,
/// within overlapping Wilson 95 % intervals on the two backends.
#[test]
fn grid_success_rates_agree_within_their_wilson_intervals_on_32_seeds() {
    let cases = [
        (
            "pendulum",
            learn_on_both(&short_pendulum(), &pendulum_grid(), 32, 15, 100),
        ),
        (
            "grid",
            learn_on_both(&eased_robot_task(), &robot_grid(), 32, 10, 100),
        ),
    ];
    for (what, (c, g)) in cases {
        let learned = |o: &Outcomes| o.0.iter().filter(|t| t.is_some()).count();
        let (lc, lg) = (learned(&c), learned(&g));
        let (wc, wg) = (wilson(lc, 32), wilson(lg, 32));
        let (tc, tg) = (wilson(c.2, c.1), wilson(g.2, g.1));
        println!(
            "{what}: learners that succeeded cpu {lc}/32 {wc:.2?}, gpu {lg}/32 {wg:.2?}; \
             successful trials cpu {}/{} {tc:.3?}, gpu {}/{} {tg:.3?}",
            c.2, c.1, g.2, g.1
        );
        assert!(overlap(wc, wg), "{what}: learners that succeeded");
        assert!(overlap(tc, tg), "{what}: per-trial success rates");
        // Neither all nor none: the comparison can tell a broken learner from a working one.
        assert!(lc > 4 && lc < 32, "{what}: {lc} of 32 learned on the CPU");
    }
}

/// Grid learners over a run of many steps, trials ending and restarting: the networks agree
/// within tolerances measured on lavapipe, where both plants agree to rounding (the
/// pendulum's to the bit). Each step's difference is within its derived bound
/// (`one_grid_learning_step_agrees_with_the_cpu`); over a run they add up, and grow where the
/// plants part (the robot's contacts amplify rounding fastest). The run changes every weight
/// by its whole size (they start at zero), so a port error shows at order one.
#[test]
fn grid_learning_runs_agree_with_the_cpu() {
    let pendulum = Pendulum {
        trial_seconds: 1.0,
        ..Pendulum::default()
    };
    let (p, pt) = grid_run_differences(&pendulum, &pendulum_grid(), 32, 2000);
    let (r, rt) = grid_run_differences(&robot_task(), &robot_grid(), 16, 300);
    for (what, d, trials, tol) in [("pendulum", p, pt, 1e-4), ("grid", r, rt, 1e-2)] {
        println!(
            "{what}: relative differences critic {:.2e}, actor {:.2e}, trace {:.2e} \
             ({trials} trials ended)",
            d[0], d[1], d[2]
        );
        assert!(trials > 0, "{what}: trials ended within the run");
        if software() {
            for (k, part) in ["critic", "actor", "trace"].iter().enumerate() {
                assert!(d[k] < tol, "{what} {part}: {:e} (> {tol:e})", d[k]);
            }
        }
    }
}
