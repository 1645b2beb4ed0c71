//! GSBF network: basis, LMS, allocation, shape learning, fixed grid (docs/model.md §4.3, §7).

use proptest::strategy::Strategy;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use standup::gsbf::{allocation_wanted, Gsbf, BASIS_CUTOFF};

fn uniform(rng: &mut StdRng, lo: f32, hi: f32) -> f32 {
    lo + (hi - lo) * rng.random::<f32>()
}

#[test]
fn basis_sums_to_one_up_to_the_cutoff() {
    let mut rng = StdRng::seed_from_u64(1);
    let mut g = Gsbf::new(3, 1, 64);
    for _ in 0..40 {
        let c: Vec<f32> = (0..3).map(|_| uniform(&mut rng, -1.0, 1.0)).collect();
        let m: Vec<f32> = (0..3).map(|_| uniform(&mut rng, 0.5, 4.0)).collect();
        assert!(g.view_mut().add_unit(&c, &m, &[0.0]));
    }
    let mut basis = vec![0.0; 64];
    let mut y = [0.0];
    for trial in 0..200 {
        // Include inputs far from every unit: raw activations underflow to 0 there.
        let scale = if trial % 10 == 0 { 200.0 } else { 1.5 };
        let x: Vec<f32> = (0..3).map(|_| uniform(&mut rng, -scale, scale)).collect();
        let max_a = g.view().evaluate(&x, &mut basis, &mut y);
        let b = &basis[..40];
        assert!(b.iter().all(|v| v.is_finite() && *v >= 0.0 && *v <= 1.0));
        let sum: f32 = b.iter().sum();
        let cut = b.iter().filter(|&&v| v == 0.0).count() as f32;
        assert!(sum <= 1.0 + 1e-5, "sum {sum}");
        assert!(
            sum >= 1.0 - cut * BASIS_CUTOFF - 1e-5,
            "sum {sum}, {cut} cut"
        );
        if cut == 0.0 {
            assert!((sum - 1.0).abs() < 1e-5);
        }
        assert!((0.0..=1.0).contains(&max_a));
        if scale > 100.0 {
            assert!(max_a < 1e-30, "far input has raw max activation {max_a}");
            // The nearest unit (in the M-metric) dominates and the basis is still defined.
            assert!(b.iter().cloned().fold(0.0, f32::max) > 0.5);
        }
    }
    // A network whose units all sit on one point: the basis is uniform.
    let mut h = Gsbf::new(1, 1, 4);
    for _ in 0..4 {
        h.view_mut().add_unit(&[0.5], &[2.0], &[1.0]);
    }
    let mut b4 = [0.0; 4];
    h.view().evaluate(&[0.0], &mut b4, &mut y);
    assert!(b4.iter().all(|v| (v - 0.25).abs() < 1e-6));
    assert!((y[0] - 1.0).abs() < 1e-6);
}

#[test]
fn lms_converges_on_a_1d_target() {
    let target = |x: f32| (2.0 * std::f32::consts::PI * x).sin();
    let n = 20;
    let mut g = Gsbf::new(1, 1, n);
    g.view_mut().fill_grid(&[n], &[0.0], &[1.0]).unwrap();
    let mut rng = StdRng::seed_from_u64(2);
    let mut basis = vec![0.0; n];
    let mut y = [0.0];
    let rms = |g: &Gsbf| {
        let mut s = 0.0;
        for i in 0..200 {
            let x = (i as f32 + 0.5) / 200.0;
            let e = target(x) - g.view().output(&[x])[0];
            s += e * e;
        }
        (s / 200.0).sqrt()
    };
    let before = rms(&g);
    for _ in 0..20_000 {
        let x = rng.random::<f32>();
        g.view().evaluate(&[x], &mut basis, &mut y);
        let err = [target(x) - y[0]];
        g.view_mut().lms(&basis, &err, 0.5);
    }
    let after = rms(&g);
    assert!(before > 0.6, "before {before}");
    assert!(after < 0.06, "rms after LMS {after}");
}

#[test]
fn lms_converges_on_a_6d_target() {
    let target = |x: &[f32]| -> f32 { x.iter().map(|v| 0.3 * (1.5 * v).sin()).sum() };
    let mut g = Gsbf::new(6, 1, 729);
    g.view_mut()
        .fill_grid(&[3; 6], &[-1.0; 6], &[1.0; 6])
        .unwrap();
    assert_eq!(g.count, 729);
    let mut rng = StdRng::seed_from_u64(3);
    let mut basis = vec![0.0; 729];
    let mut y = [0.0];
    let test: Vec<Vec<f32>> = (0..300)
        .map(|_| (0..6).map(|_| uniform(&mut rng, -0.9, 0.9)).collect())
        .collect();
    let rms = |g: &Gsbf| {
        let s: f32 = test
            .iter()
            .map(|x| (target(x) - g.view().output(x)[0]).powi(2))
            .sum();
        (s / test.len() as f32).sqrt()
    };
    let before = rms(&g);
    for _ in 0..40_000 {
        let x: Vec<f32> = (0..6).map(|_| uniform(&mut rng, -1.0, 1.0)).collect();
        g.view().evaluate(&x, &mut basis, &mut y);
        g.view_mut().lms(&basis, &[target(&x) - y[0]], 0.5);
    }
    let after = rms(&g);
    assert!(before > 0.4, "before {before}");
    assert!(after < 0.1 * before, "rms {before} -> {after}");
}

#[test]
fn allocation_fires_exactly_when_both_conditions_hold() {
    let (e_max, a_min) = (0.1, (-0.5f32).exp());
    assert!(allocation_wanted(0.2, 0.5, e_max, a_min));
    assert!(!allocation_wanted(0.05, 0.5, e_max, a_min)); // small error
    assert!(!allocation_wanted(0.2, 0.7, e_max, a_min)); // covered input
    assert!(!allocation_wanted(0.05, 0.7, e_max, a_min));
    assert!(!allocation_wanted(0.1, 0.5, e_max, a_min)); // strict inequalities
    assert!(!allocation_wanted(0.2, a_min, e_max, a_min));

    // Grow a 1-D network along a sweep of inputs with a large error everywhere: a unit is
    // added exactly where the raw activation of the nearest unit drops below a_min, i.e. at
    // Mahalanobis distance > 1 (a_min = e^-1/2), never past capacity.
    let cap = 5;
    let mut g = Gsbf::new(1, 1, cap);
    let mu = [2.0f32];
    let mut basis = vec![0.0; cap];
    let mut y = [0.0];
    let mut refused = 0;
    let mut added_at = vec![];
    for i in 0..=600 {
        // Step 0.007: no input lands on the boundary distance 0.5 itself.
        let x = [i as f32 * 0.007];
        let max_a = g.view().evaluate(&x, &mut basis, &mut y);
        let nearest = (0..g.count as usize)
            .map(|u| (x[0] - g.data[u]).abs())
            .fold(f32::INFINITY, f32::min);
        let expect = g.count == 0 || (mu[0] * nearest) > 1.0;
        let want = allocation_wanted(1.0, max_a, e_max, a_min);
        assert_eq!(want, expect, "x {} max_a {max_a}", x[0]);
        if want {
            if g.view_mut().add_unit(&x, &mu, &[0.0]) {
                added_at.push(x[0]);
            } else {
                refused += 1;
            }
        }
        assert!(g.count as usize <= cap);
    }
    assert_eq!(g.count as usize, cap);
    assert_eq!(added_at.len(), cap);
    // Spacing just over one radius (0.5): 0, 0.504, 1.008, ...
    for w in added_at.windows(2) {
        assert!((w[1] - w[0] - 0.504).abs() < 1e-4, "{added_at:?}");
    }
    assert!(refused > 0, "capacity was never reached");
}

/// A 1-D target with a sharp feature that fixed widths fit poorly.
fn fit(shape_learning: bool) -> (f32, Vec<f32>) {
    let target = |x: f32| (-((x - 0.3) / 0.05).powi(2)).exp();
    let n = 6;
    let mut g = Gsbf::new(1, 1, n);
    g.view_mut().fill_grid(&[n], &[0.0], &[1.0]).unwrap();
    let mut rng = StdRng::seed_from_u64(4);
    let mut basis = vec![0.0; n];
    let mut y = [0.0];
    for _ in 0..60_000 {
        let x = rng.random::<f32>();
        g.view().evaluate(&[x], &mut basis, &mut y);
        let err = [target(x) - y[0]];
        let mut net = g.view_mut();
        if shape_learning {
            net.learn_shape(&[x], &basis, &y, &err, 0.002, 0.05);
        }
        net.lms(&basis, &err, 0.3);
    }
    let mut s = 0.0;
    for i in 0..500 {
        let x = (i as f32 + 0.5) / 500.0;
        s += (target(x) - g.view().output(&[x])[0]).powi(2);
    }
    let mu = g.data[n..2 * n].to_vec();
    ((s / 500.0).sqrt(), mu)
}

#[test]
fn shape_learning_reduces_error_and_keeps_widths_positive() {
    let (plain, mu_plain) = fit(false);
    let (shaped, mu_shaped) = fit(true);
    assert!(mu_plain.iter().all(|&m| (m - 12.0).abs() < 1e-4));
    assert!(mu_shaped.iter().all(|&m| m > 0.0 && m.is_finite()));
    assert!(mu_shaped.iter().any(|&m| (m - 12.0).abs() > 0.5));
    assert!(
        shaped < 0.8 * plain,
        "rms: fixed {plain}, shape learning {shaped}"
    );

    // A huge width rate: the unguarded step would drive μ through zero.
    let mut g = Gsbf::new(1, 1, 2);
    g.view_mut().add_unit(&[0.0], &[1.0], &[1.0]);
    g.view_mut().add_unit(&[1.0], &[1.0], &[-1.0]);
    let mut basis = [0.0; 2];
    let mut y = [0.0];
    for i in 0..1000 {
        let x = [(i % 7) as f32 * 0.3 - 0.5];
        g.view().evaluate(&x, &mut basis, &mut y);
        let err = [if i % 2 == 0 { 5.0 } else { -5.0 }];
        g.view_mut().learn_shape(&x, &basis, &y, &err, 0.0, 1e4);
        assert!(
            g.data[2..4].iter().all(|&m| m > 0.0),
            "mu {:?}",
            &g.data[2..4]
        );
    }
}

#[test]
fn a_centre_step_is_limited_to_one_radius() {
    // Two units at 0 (μ = 1) and 1 (μ = 100/99), an input at x = 100, in the M-metric 100
    // radii from both: b = (½, ½), y = 0, g_k = err b_k (w_k − y) = ±500 for err = 1e3. The
    // formula's centre step η_c g μ² (x − c) is about 5e7 for η_c = 1e3; the guarded step is
    // one radius 1/μ towards x for the unit with w > y, away from it for the other.
    let mut g = Gsbf::new(1, 1, 2);
    g.view_mut().add_unit(&[0.0], &[1.0], &[1.0]);
    g.view_mut().add_unit(&[1.0], &[100.0 / 99.0], &[-1.0]);
    let x = [100.0];
    let mut basis = [0.0; 2];
    let mut y = [0.0];
    g.view().evaluate(&x, &mut basis, &mut y);
    assert!(basis.iter().all(|&b| (b - 0.5).abs() < 1e-3), "{basis:?}");
    let before = g.data.clone();
    g.view_mut().learn_shape(&x, &basis, &y, &[1e3], 1e3, 0.0);
    for u in 0..2 {
        let (c0, mu, w) = (before[u], before[2 + u], before[4 + u]);
        let gk = 1e3 * (w - y[0]) * basis[u];
        let formula = 1e3 * gk * (x[0] - c0) * mu * mu;
        assert!(formula.abs() > 1e7, "unit {u}: formula step {formula}");
        assert_eq!(g.data[u] - c0, w.signum() / mu, "unit {u}");
        assert_eq!(g.data[2 + u], mu, "η_M = 0 leaves μ");
    }
    // A small rate: the formula's own step, unguarded.
    let mut h = Gsbf::new(1, 1, 2);
    h.data.copy_from_slice(&before);
    h.count = 2;
    h.view_mut().learn_shape(&x, &basis, &y, &[1e3], 1e-6, 0.0);
    for u in 0..2 {
        let gk = 1e3 * (before[4 + u] - y[0]) * basis[u];
        let formula = 1e-6 * gk * (x[0] - before[u]) * before[2 + u] * before[2 + u];
        assert!(formula.abs() > 0.01 && formula.abs() < 1.0 / before[2 + u]);
        assert_eq!(h.data[u], before[u] + formula, "unit {u}");
    }
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2000))]

    /// Random networks (1–6 inputs, some periodic, 1–5 units of random centres and widths
    /// 0.01–100), errors up to ±1e3, inputs up to 1e6 away, centre rates up to 1e30 and width
    /// rates up to 1e3: after every one of up to 300 steps, every centre is finite and every
    /// μ finite and positive. Each guard is needed: without the centre limit a centre
    /// overflows (to NaN), without the width limit μ goes negative (the shrunk cases are in
    /// gsbf.proptest-regressions, which proptest runs first).
    #[test]
    fn shape_learning_keeps_the_network_finite(
        dim in 1usize..=6,
        n_out in 1usize..=2,
        periodic in 0u32..64,
        units in proptest::collection::vec(
            (
                proptest::array::uniform6(-3.0f32..3.0),
                proptest::array::uniform6((-4.6f32..4.6).prop_map(f32::exp)),
                proptest::array::uniform2(-10.0f32..10.0),
            ),
            1..=5,
        ),
        // Rates up to 1e3, and centre rates far beyond (the centre guard holds whatever
        // the rate; the width guard only bounds μ from below).
        eta_c in proptest::prop_oneof![
            proptest::strategy::Just(0.0f32),
            0.0f32..1e3,
            (0.0f32..30.0).prop_map(|e| 10f32.powf(e)),
        ],
        eta_m in proptest::prop_oneof![proptest::strategy::Just(0.0f32), 0.0f32..1e3],
        steps in proptest::collection::vec(
            (
                proptest::array::uniform6(proptest::prop_oneof![
                    4 => -3.0f32..3.0,
                    1 => -1e6f32..1e6,
                ]),
                proptest::array::uniform2(-1e3f32..1e3),
            ),
            1..300,
        ),
    ) {
        let mut g = Gsbf::new(dim, n_out, units.len());
        g.shape.periodic = periodic & ((1 << dim) - 1);
        for (c, m, w) in &units {
            assert!(g.view_mut().add_unit(&c[..dim], &m[..dim], &w[..n_out]));
        }
        let k = units.len();
        let mut basis = vec![0.0; k];
        let mut y = [0.0; 2];
        for (s, (x, err)) in steps.iter().enumerate() {
            g.view().evaluate(&x[..dim], &mut basis, &mut y[..n_out]);
            g.view_mut()
                .learn_shape(&x[..dim], &basis, &y[..n_out], &err[..n_out], eta_c, eta_m);
            let v = g.view();
            let (c, m) = (&v.centres[..k * dim], &v.mu[..k * dim]);
            proptest::prop_assert!(
                c.iter().all(|v| v.is_finite()),
                "step {}: centres {:?}", s, c
            );
            proptest::prop_assert!(
                m.iter().all(|v| v.is_finite() && *v > 0.0),
                "step {}: mu {:?}", s, m
            );
        }
    }
}

#[test]
fn preliminary_grid_has_13230_units_over_the_spec_ranges() {
    let g = Gsbf::preliminary_grid(2);
    assert_eq!(g.count, 13_230);
    let v = g.view();
    let pi = std::f32::consts::PI;
    let expect_mu = [7.0 / pi, 3.0 / 16.7, 7.0 / pi, 3.0 / 16.7, 8.0, 0.5];
    let hi = [pi, 16.7, pi, 16.7, 1.25, 6.0];
    for u in 0..13_230 {
        for i in 0..6 {
            assert!((v.inv_width(u, i) - expect_mu[i]).abs() < 1e-4);
            assert!(v.centre(u, i).abs() < hi[i]);
        }
    }
    // docs/model.md §5: the grid's μ agree with the published (2.3, 0.18, 2.3, 0.18, 8.0, 0.5).
    assert!((expect_mu[0] - 2.3).abs() < 0.1 && (expect_mu[1] - 0.18).abs() < 0.01);
    // First and last centres: the grid corners, half a width inside the range.
    assert!((v.centre(0, 0) + pi * 6.0 / 7.0).abs() < 1e-5);
    assert!((v.centre(13_229, 4) - 1.125).abs() < 1e-5);
    // Capacity is checked.
    let mut small = Gsbf::new(2, 1, 8);
    assert!(small
        .view_mut()
        .fill_grid(&[3, 3], &[0.0; 2], &[1.0; 2])
        .is_err());
}

/// Random weights, then the separable grid evaluation against the generic one at `points`
/// random inputs drawn over `lo − margin .. hi + margin`. Returns the largest |Δy| and |Δb|.
fn separable_vs_generic(
    n: &[usize],
    lo: &[f32],
    hi: &[f32],
    periodic: u32,
    n_out: usize,
    points: usize,
) -> (f32, f32, usize) {
    let mut rng = StdRng::seed_from_u64(7);
    let d = n.len();
    let units: usize = n.iter().product();
    let mut g = Gsbf::new(d, n_out, units);
    g.shape.periodic = periodic;
    g.view_mut().fill_grid(n, lo, hi).unwrap();
    let w0 = 2 * units * d;
    for w in &mut g.data[w0..] {
        *w = uniform(&mut rng, -1.0, 1.0);
    }
    let mut b1 = vec![0.0; units];
    let mut b2 = vec![0.0; units];
    let mut y1 = vec![0.0; n_out];
    let mut y2 = vec![0.0; n_out];
    let (mut dy, mut db, mut kept) = (0.0f32, 0.0f32, 0);
    for _ in 0..points {
        let x: Vec<f32> = (0..d)
            .map(|i| {
                let m = 0.2 * (hi[i] - lo[i]);
                uniform(&mut rng, lo[i] - m, hi[i] + m)
            })
            .collect();
        // Stale values in the scratch must not leak into the result.
        b2.fill(0.5);
        let a1 = g.view().evaluate(&x, &mut b1, &mut y1);
        let a2 = g.view().evaluate_grid(n, &x, &mut b2, &mut y2);
        assert!(
            (a1 - a2).abs() <= 1e-5 * a1.max(1e-30),
            "max a {a1} vs {a2}"
        );
        for j in 0..n_out {
            dy = dy.max((y1[j] - y2[j]).abs());
        }
        for u in 0..units {
            db = db.max((b1[u] - b2[u]).abs());
            // The cut-off is the same: exactly the same units are non-zero.
            assert_eq!(
                b1[u] == 0.0,
                b2[u] == 0.0,
                "unit {u}: {} vs {}",
                b1[u],
                b2[u]
            );
        }
        kept += b2.iter().filter(|&&b| b != 0.0).count();
    }
    (dy, db, kept / points)
}

#[test]
fn separable_grid_evaluation_equals_the_generic_one_on_the_pendulum_grid() {
    let pi = std::f32::consts::PI;
    let tau = 2.0 * pi;
    // 15 × 15 over θ ∈ [−π, π) (periodic) and ω ∈ [−2π, 2π], 1 output.
    let (dy, db, kept) = separable_vs_generic(&[15, 15], &[-pi, -tau], &[pi, tau], 0b01, 1, 2000);
    assert!(dy < 1e-5 && db < 1e-5, "Δy {dy}, Δb {db}");
    assert!((4..=25).contains(&kept), "{kept} units above the cut-off");
}

#[test]
fn separable_grid_evaluation_equals_the_generic_one_on_the_preliminary_grid() {
    let pi = std::f32::consts::PI;
    let n = [7, 3, 7, 3, 10, 3];
    let hi = [pi, 16.7, pi, 16.7, 1.25, 6.0];
    let lo = hi.map(|h| -h);
    let (dy, db, kept) = separable_vs_generic(&n, &lo, &hi, 0, 2, 300);
    assert!(dy < 1e-5 && db < 1e-5, "Δy {dy}, Δb {db}");
    // A few dozen of the 13,230 units carry the output.
    assert!((8..=729).contains(&kept), "{kept} units above the cut-off");
    // The paper's grid itself (capacity = units).
    let g = Gsbf::preliminary_grid(2);
    let x = [0.3, -2.0, -1.0, 4.0, 0.2, -1.0];
    let mut b1 = vec![0.0; 13_230];
    let mut b2 = vec![0.0; 13_230];
    let (mut y1, mut y2) = ([0.0; 2], [0.0; 2]);
    let a1 = g.view().evaluate(&x, &mut b1, &mut y1);
    let a2 = g.view().evaluate_grid(&n, &x, &mut b2, &mut y2);
    assert!((a1 - a2).abs() < 1e-6);
    let s1: f32 = b1.iter().sum();
    let s2: f32 = b2.iter().sum();
    assert!((s1 - s2).abs() < 1e-5 && s1 > 0.9, "Σb {s1} vs {s2}");
}

#[test]
fn separable_grid_evaluation_falls_back_when_the_counts_do_not_describe_the_net() {
    let mut g = Gsbf::new(2, 1, 12);
    g.view_mut()
        .fill_grid(&[3, 4], &[0.0, 0.0], &[1.0, 2.0])
        .unwrap();
    let x = [0.4, 1.1];
    let (mut b1, mut b2) = (vec![0.0; 12], vec![0.0; 12]);
    let (mut y1, mut y2) = ([0.0], [0.0]);
    let wi = 2 * 12 * 2;
    for (u, w) in g.data[wi..].iter_mut().enumerate() {
        *w = u as f32;
    }
    g.view().evaluate(&x, &mut b1, &mut y1);
    // Wrong counts (same product): the generic path, so still the right answer.
    g.view().evaluate_grid(&[2, 6, 1], &x, &mut b2, &mut y2);
    assert_eq!(b1, b2);
    assert_eq!(y1, y2);
    g.view().evaluate_grid(&[3, 4], &x, &mut b2, &mut y2);
    assert!((y1[0] - y2[0]).abs() < 1e-5, "{} vs {}", y1[0], y2[0]);
}

/// The unrolled paths (no periodic input; 6 or 2 inputs; blocks of 8 units; 1 or 2 outputs)
/// against the generic loop, which a periodic bit beyond the inputs selects without changing
/// the arithmetic: the same bits for the basis, the output and the max activation, at unit
/// counts that leave partial blocks. The LMS step against the per-unit rule written out.
#[test]
fn unrolled_evaluation_and_lms_equal_the_generic_loops_bit_for_bit() {
    let mut rng = StdRng::seed_from_u64(7);
    for (dim, n_out, count) in [(6, 1, 203), (6, 2, 37), (2, 1, 9), (2, 2, 64), (6, 3, 13)] {
        let mut g = Gsbf::new(dim, n_out, 256);
        for _ in 0..count {
            let c: Vec<f32> = (0..dim).map(|_| uniform(&mut rng, -1.0, 1.0)).collect();
            let m: Vec<f32> = (0..dim).map(|_| uniform(&mut rng, 0.5, 6.0)).collect();
            let w: Vec<f32> = (0..n_out).map(|_| uniform(&mut rng, -2.0, 2.0)).collect();
            assert!(g.view_mut().add_unit(&c, &m, &w));
        }
        let mut generic = g.view();
        generic.shape.periodic = 1 << 7;
        let (mut b1, mut b2) = (vec![0.0; 256], vec![0.0; 256]);
        let (mut y1, mut y2) = ([0.0; 3], [0.0; 3]);
        let mut cut = 0;
        for _ in 0..50 {
            let x: Vec<f32> = (0..dim).map(|_| uniform(&mut rng, -1.2, 1.2)).collect();
            let a1 = g.view().evaluate(&x, &mut b1, &mut y1);
            let a2 = generic.evaluate(&x, &mut b2, &mut y2);
            assert_eq!(a1.to_bits(), a2.to_bits());
            for u in 0..count {
                assert_eq!(b1[u].to_bits(), b2[u].to_bits(), "dim {dim} unit {u}");
            }
            for j in 0..n_out {
                assert_eq!(y1[j].to_bits(), y2[j].to_bits(), "dim {dim} output {j}");
            }
            cut += b1[..count].iter().filter(|&&b| b == 0.0).count();
            // LMS: w_kj += (η err_j) b_k for every unit.
            let err: Vec<f32> = (0..n_out).map(|_| uniform(&mut rng, -1.0, 1.0)).collect();
            let mut expect = g.data.clone();
            let w0 = 2 * 256 * dim;
            for u in 0..count {
                for j in 0..n_out {
                    expect[w0 + j * 256 + u] += 0.3 * err[j] * b1[u];
                }
            }
            g.view_mut().lms(&b1, &err, 0.3);
            assert_eq!(g.data, expect);
            generic = g.view();
            generic.shape.periodic = 1 << 7;
        }
        assert!(cut > 0, "dim {dim}: no unit fell below the cut-off");
    }
}
