//! Gaussian softmax basis function networks (GSBFN, docs/model.md §4.3–4.4), over flat f32 buffers.
//!
//! A network with capacity `K_max`, input dimension `dim` and `n_out` outputs owns one
//! contiguous region of `Shape::len()` floats, input-major (structure of arrays):
//!
//! ```text
//! [ centres: dim × K_max | mu (inverse widths): dim × K_max | weights: n_out × K_max ]
//! ```
//!
//! Input i of unit u sits at `i · K_max + u` of its part, output j's weight of unit u at
//! `j · K_max + u`: a pass over the units reads each part as contiguous runs, which the CPU
//! kernels load as whole vectors and the GPU kernel's neighbouring invocations (neighbouring
//! units) read as neighbouring words. The active unit count (`u32`) is kept by the owner next
//! to its other counters; only the first `count` units of each run are live. The functions
//! work on borrowed slices ([`GsbfView`], [`GsbfMut`]) so that a population can keep many
//! learners' networks back to back in a few big `Vec<f32>`s, and a WGSL shader can index the
//! same layout. Saved policies keep their own unit-major order (`crate::policy`).
//!
//! * activation a_k(x) = exp(−½ ‖M_k (x − c_k)‖²), M_k = diag(μ_k);
//! * softmax basis b_k = a_k / Σ_l a_l, with b_k := 0 below [`BASIS_CUTOFF`] (Morimoto's code);
//! * output y = Σ_k w_k b_k.
//!
//! The basis is evaluated with a max-shift: log-activations first, then
//! b_k = exp(l_k − max l) / Σ exp(l_l − max l) ([`exp_fast`]). This is algebraically the
//! softmax above, but stays defined when every raw a_k underflows to 0 (an input far from
//! every unit); the code's "if Σ a = 0 then b = a" fallback is then never needed. The
//! allocation test still uses the raw max_k a_k = exp(max l), which [`GsbfView::evaluate`]
//! returns.

/// `fn $name(args) -> R` that calls `$imp(args)` compiled for the widest vector instructions
/// this CPU has: AVX-512 (F, VL), or AVX2 + FMA, or the baseline. `$imp` must be
/// `#[inline(always)]`, so that it and the kernels it calls are compiled into each build.
/// Every build gives the same bits (the kernels' lanes are independent and their only fused
/// operations are explicit `mul_add`s), so the choice changes only speed.
macro_rules! simd_dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),*) -> $r:ty = $imp:path) => {
        $(#[$m])*
        #[inline]
        $vis fn $name($($a: $t),*) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
                unsafe fn wide($($a: $t),*) -> $r {
                    $imp($($a),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn avx2($($a: $t),*) -> $r {
                    $imp($($a),*)
                }
                match $crate::gsbf::simd_level() {
                    // SAFETY: the CPU has AVX-512F/VL, AVX2 and FMA.
                    2 => return unsafe { wide($($a),*) },
                    // SAFETY: the CPU has AVX2 and FMA.
                    1 => return unsafe { avx2($($a),*) },
                    _ => {}
                }
            }
            $imp($($a),*)
        }
    };
}
pub(crate) use simd_dispatch;

/// Basis values below this are set to 0 (docs/model.md §4.3, from Morimoto's code). The remaining
/// values are not renormalised, as in the code, so Σ b_k ≥ 1 − (number cut) × 0.001.
pub const BASIS_CUTOFF: f32 = 0.001;

/// Most inputs [`GsbfView::evaluate_grid`] handles.
pub const GRID_MAX_DIM: usize = 8;
/// Most grid units along one input that [`GsbfView::evaluate_grid`] handles.
pub const GRID_MAX_AXIS: usize = 64;

/// Sizes of one network.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// Input dimension.
    pub dim: usize,
    /// Number of outputs (1 for a critic, 2 for the stand-up actor).
    pub n_out: usize,
    /// K_max: the most units the network can hold (the stride of the region's runs).
    pub capacity: usize,
    /// Bit i set: input i is an angle, and x_i − c_i is taken modulo 2π into [−π, π]
    /// (see [`angle_diff`]). Departure from docs/model.md §4.3, where no input is periodic: the
    /// pendulum's θ is, and its start (θ = π) sits on the wrap; without this the hanging
    /// state is split between units at +π and −π and every crossing makes a spurious
    /// δ ≈ ΔV/Δt. 0 for the robot tasks.
    pub periodic: u32,
}

impl Shape {
    /// Floats in the network's region.
    pub const fn len(&self) -> usize {
        self.capacity * (2 * self.dim + self.n_out)
    }

    /// Whether the region is empty (capacity 0).
    pub const fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn offsets(&self) -> (usize, usize) {
        let c = self.capacity * self.dim;
        (c, 2 * c)
    }

    /// Borrow a region (of at least `len()` floats) with `count` active units.
    pub fn view<'a>(&self, region: &'a [f32], count: u32) -> GsbfView<'a> {
        let (m0, w0) = self.offsets();
        GsbfView {
            shape: *self,
            count: count as usize,
            centres: &region[..m0],
            mu: &region[m0..w0],
            weights: &region[w0..self.len()],
        }
    }

    /// Borrow a region mutably, together with its active count.
    pub fn view_mut<'a>(&self, region: &'a mut [f32], count: &'a mut u32) -> GsbfMut<'a> {
        let (m0, w0) = self.offsets();
        let region = &mut region[..self.len()];
        let (centres, rest) = region.split_at_mut(m0);
        let (mu, weights) = rest.split_at_mut(w0 - m0);
        GsbfMut {
            shape: *self,
            count,
            centres,
            mu,
            weights,
        }
    }
}

/// A read-only network.
#[derive(Debug, Clone, Copy)]
pub struct GsbfView<'a> {
    /// Sizes.
    pub shape: Shape,
    /// Active units.
    pub count: usize,
    /// Unit centres c_k, `dim × capacity`, input-major ([`GsbfView::centre`]).
    pub centres: &'a [f32],
    /// Inverse widths μ_k (the diagonal of M_k), `dim × capacity`, input-major.
    pub mu: &'a [f32],
    /// Output weights w_k, `n_out × capacity`, output-major ([`GsbfView::weight`]).
    pub weights: &'a [f32],
}

/// A network that can learn and grow.
#[derive(Debug)]
pub struct GsbfMut<'a> {
    /// Sizes.
    pub shape: Shape,
    /// Active units.
    pub count: &'a mut u32,
    /// Unit centres c_k, `dim × capacity`, input-major.
    pub centres: &'a mut [f32],
    /// Inverse widths μ_k, `dim × capacity`, input-major.
    pub mu: &'a mut [f32],
    /// Output weights w_k, `n_out × capacity`, output-major.
    pub weights: &'a mut [f32],
}

/// x_i − c_i, taken modulo 2π into [−π, π] when bit i of `periodic` is set.
#[inline(always)]
pub fn angle_diff(x: f32, c: f32, i: usize, periodic: u32) -> f32 {
    let d = x - c;
    if periodic & (1 << i) != 0 {
        d - std::f32::consts::TAU * (d * (1.0 / std::f32::consts::TAU)).round()
    } else {
        d
    }
}

/// log a_k(x) = −½ Σ_i (μ_i (x_i − c_i))² for one unit, its centre and widths given as
/// `dim` values each (the inputs summed in order, as every evaluation sums them).
#[inline]
pub fn log_activation(x: &[f32], centre: &[f32], mu: &[f32], periodic: u32) -> f32 {
    let mut s = 0.0f32;
    for i in 0..x.len() {
        let z = mu[i] * angle_diff(x[i], centre[i], i, periodic);
        s += z * z;
    }
    -0.5 * s
}

/// The allocation rule (docs/model.md §4.3): add a unit when the error is large and no unit covers x.
#[inline]
pub fn allocation_wanted(error: f32, max_activation: f32, e_max: f32, a_min: f32) -> bool {
    error > e_max && max_activation < a_min
}

/// Units per block of the log-activation pass (independent sums the compiler packs into
/// vector registers).
const LOG_BLOCK: usize = 16;

impl<'a> GsbfView<'a> {
    /// Input i of unit u's centre.
    #[inline]
    pub fn centre(&self, u: usize, i: usize) -> f32 {
        self.centres[i * self.shape.capacity + u]
    }

    /// Input i of unit u's inverse width μ.
    #[inline]
    pub fn inv_width(&self, u: usize, i: usize) -> f32 {
        self.mu[i * self.shape.capacity + u]
    }

    /// Output j's weight of unit u.
    #[inline]
    pub fn weight(&self, u: usize, j: usize) -> f32 {
        self.weights[j * self.shape.capacity + u]
    }

    /// Unit u's centre, inverse widths and weights, each in input (output) order.
    pub fn unit(&self, u: usize) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (d, no) = (self.shape.dim, self.shape.n_out);
        (
            (0..d).map(|i| self.centre(u, i)).collect(),
            (0..d).map(|i| self.inv_width(u, i)).collect(),
            (0..no).map(|j| self.weight(u, j)).collect(),
        )
    }

    /// The active units' centres, inverse widths and weights in the same input-major order,
    /// packed with stride `count` (a region of capacity `count`).
    pub(crate) fn packed(&self) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (k, cap) = (self.count, self.shape.capacity);
        let runs = |part: &[f32], n: usize| -> Vec<f32> {
            (0..n)
                .flat_map(|i| part[i * cap..i * cap + k].iter().copied())
                .collect()
        };
        (
            runs(self.centres, self.shape.dim),
            runs(self.mu, self.shape.dim),
            runs(self.weights, self.shape.n_out),
        )
    }

    /// Evaluate at `x`: writes b_k(x) into `basis[..count]` and y(x) into `y[..n_out]`, and
    /// returns the raw max_k a_k(x) (0 for a network with no units).
    ///
    /// Three passes over the units: log-activations (input by input over blocks of units), the
    /// shifted exps and their ordered sum, then the cut and the output sums together. Built for
    /// the widest vector instructions the CPU has (`simd_dispatch!`); every build gives the
    /// same bits.
    pub fn evaluate(&self, x: &[f32], basis: &mut [f32], y: &mut [f32]) -> f32 {
        evaluate_simd(self, x, None, basis, y)
    }

    /// [`GsbfView::evaluate`] for a network whose every unit has the inverse widths `mu`
    /// (`dim` values; the caller guarantees it, e.g. a learner that allocates every unit with
    /// the same μ and learns no shapes): the same bits, without reading the per-unit widths,
    /// which are half of the bytes the log-activation pass reads.
    pub fn evaluate_uniform(&self, x: &[f32], mu: &[f32], basis: &mut [f32], y: &mut [f32]) -> f32 {
        evaluate_simd(self, x, Some(&mu[..self.shape.dim]), basis, y)
    }

    #[inline(always)]
    fn evaluate_impl(
        &self,
        x: &[f32],
        mu: Option<&[f32]>,
        basis: &mut [f32],
        y: &mut [f32],
    ) -> f32 {
        let d = self.shape.dim;
        let no = self.shape.n_out;
        let k = self.count;
        y[..no].fill(0.0);
        if k == 0 {
            return 0.0;
        }
        let x = &x[..d];
        let basis = &mut basis[..k];
        let lmax = self.log_activations(x, mu, basis);
        let sum = exp_shifted_sum_lanes(basis, lmax);
        let inv = 1.0 / sum;
        match no {
            1 => self.cut_and_output::<1>(basis, inv, y),
            2 => self.cut_and_output::<2>(basis, inv, y),
            _ => {
                for b in basis.iter_mut() {
                    let v = *b * inv;
                    *b = if v < BASIS_CUTOFF { 0.0 } else { v };
                }
                self.output_impl(basis, y);
            }
        }
        lmax.exp()
    }

    /// The cut (b = e · inv, 0 below [`BASIS_CUTOFF`]) and the `NO` output sums in one pass
    /// over the units: each unit's term goes to its lane as in [`GsbfView::output_impl`].
    /// Whole chunks of [`SUM_LANES`] units as fixed-size arrays, so the lanes stay in vector
    /// registers; the last partial chunk is padded with zero weights and a zero basis, whose
    /// +0 terms leave every lane unchanged (a lane starts at +0 and is never −0).
    #[inline(always)]
    fn cut_and_output<const NO: usize>(&self, basis: &mut [f32], inv: f32, y: &mut [f32]) {
        #[inline(always)]
        fn chunk<const NO: usize>(
            b: &mut [f32; SUM_LANES],
            w: [&[f32; SUM_LANES]; NO],
            inv: f32,
            lanes: &mut [[f32; SUM_LANES]; NO],
        ) {
            for l in 0..SUM_LANES {
                let v = b[l] * inv;
                let v = if v < BASIS_CUTOFF { 0.0 } else { v };
                b[l] = v;
                for j in 0..NO {
                    lanes[j][l] += w[j][l] * v;
                }
            }
        }
        let (k, cap) = (basis.len(), self.shape.capacity);
        let w: [&[f32]; NO] = std::array::from_fn(|j| &self.weights[j * cap..j * cap + k]);
        let mut lanes = [[0.0f32; SUM_LANES]; NO];
        let full = k / SUM_LANES * SUM_LANES;
        let (head, tail) = basis.split_at_mut(full);
        for (c, bc) in head.chunks_exact_mut(SUM_LANES).enumerate() {
            let u0 = c * SUM_LANES;
            let wc: [&[f32; SUM_LANES]; NO] =
                std::array::from_fn(|j| w[j][u0..u0 + SUM_LANES].try_into().expect("a chunk"));
            chunk(bc.try_into().expect("a chunk"), wc, inv, &mut lanes);
        }
        if !tail.is_empty() {
            let n = tail.len();
            let mut b = [0.0f32; SUM_LANES];
            b[..n].copy_from_slice(tail);
            let mut wp = [[0.0f32; SUM_LANES]; NO];
            for j in 0..NO {
                wp[j][..n].copy_from_slice(&w[j][full..]);
            }
            chunk(&mut b, std::array::from_fn(|j| &wp[j]), inv, &mut lanes);
            tail.copy_from_slice(&b[..n]);
        }
        for j in 0..NO {
            y[j] = lane_tree_sum(&mut lanes[j]);
        }
    }

    /// y = Σ_k w_k b_k from a basis `evaluate` wrote for these units (the weights may have
    /// changed since), summed in the fixed order of [`SUM_LANES`] lanes and a pairwise tree
    /// ([`lane_tree_sum`]), the order the GPU kernel sums in. Every unit's term is added (a cut
    /// unit's is ±0, which leaves a lane partial unchanged), so the result equals
    /// [`GsbfView::output_from_basis_ref`] bit for bit, non-finite weights included.
    pub fn output_from_basis(&self, basis: &[f32], y: &mut [f32]) {
        output_simd(self, basis, y)
    }

    #[inline(always)]
    fn output_impl(&self, basis: &[f32], y: &mut [f32]) {
        let (k, cap) = (self.count, self.shape.capacity);
        let basis = &basis[..k];
        let full = k / SUM_LANES * SUM_LANES;
        for j in 0..self.shape.n_out {
            let w = &self.weights[j * cap..j * cap + k];
            let mut lanes = [0.0f32; SUM_LANES];
            for (bc, wc) in basis[..full]
                .chunks_exact(SUM_LANES)
                .zip(w[..full].chunks_exact(SUM_LANES))
            {
                add_products(
                    &mut lanes,
                    bc.try_into().expect("a chunk"),
                    wc.try_into().expect("a chunk"),
                );
            }
            if full < k {
                // Zero padding: its +0 terms leave every lane unchanged.
                let (mut b, mut wp) = ([0.0f32; SUM_LANES], [0.0f32; SUM_LANES]);
                b[..k - full].copy_from_slice(&basis[full..]);
                wp[..k - full].copy_from_slice(&w[full..]);
                add_products(&mut lanes, &b, &wp);
            }
            y[j] = lane_tree_sum(&mut lanes);
        }
    }

    /// The reference form of [`GsbfView::output_from_basis`]: every unit's term, unit u into
    /// lane u mod [`SUM_LANES`] in unit order, then the lanes by [`lane_tree_sum`].
    pub fn output_from_basis_ref(&self, basis: &[f32], y: &mut [f32]) {
        let no = self.shape.n_out;
        let k = self.count;
        for j in 0..no {
            let mut lanes = [0.0f32; SUM_LANES];
            for u in 0..k {
                lanes[u % SUM_LANES] += self.weight(u, j) * basis[u];
            }
            y[j] = lane_tree_sum(&mut lanes);
        }
    }

    /// log a_k(x) of every active unit into `out[..count]`; returns their maximum. With `mu`,
    /// every unit's inverse widths are taken to be `mu` and the per-unit widths are not read.
    ///
    /// Blocks of [`LOG_BLOCK`] units, input by input: each unit's sum adds its inputs in order
    /// (the bits of [`log_activation`]), the units of a block are independent lanes. The
    /// maximum is taken per lane and combined at the end: every l is −0 or below (or NaN,
    /// which `max` skips), so it does not depend on the order.
    #[inline(always)]
    fn log_activations(&self, x: &[f32], mu: Option<&[f32]>, out: &mut [f32]) -> f32 {
        if self.shape.periodic == 0 {
            match self.shape.dim {
                6 => return self.log_activations_fixed::<6>(x, mu, out),
                2 => return self.log_activations_fixed::<2>(x, mu, out),
                _ => {}
            }
        }
        let (d, cap, per) = (self.shape.dim, self.shape.capacity, self.shape.periodic);
        let k = out.len();
        let width = |i: usize, u: usize| match mu {
            Some(m) => m[i],
            None => self.mu[i * cap + u],
        };
        let mut lanes_max = [f32::NEG_INFINITY; LOG_BLOCK];
        let full = k / LOG_BLOCK * LOG_BLOCK;
        for u0 in (0..full).step_by(LOG_BLOCK) {
            let mut s = [0.0f32; LOG_BLOCK];
            for i in 0..d {
                let c: &[f32; LOG_BLOCK] = self.centres[i * cap + u0..][..LOG_BLOCK]
                    .try_into()
                    .expect("a block");
                for j in 0..LOG_BLOCK {
                    let z = width(i, u0 + j) * angle_diff(x[i], c[j], i, per);
                    s[j] += z * z;
                }
            }
            let o: &mut [f32; LOG_BLOCK] =
                (&mut out[u0..u0 + LOG_BLOCK]).try_into().expect("a block");
            for j in 0..LOG_BLOCK {
                o[j] = -0.5 * s[j];
                lanes_max[j] = lanes_max[j].max(o[j]);
            }
        }
        let mut lmax = f32::NEG_INFINITY;
        for m in lanes_max {
            lmax = lmax.max(m);
        }
        for (u, l) in out.iter_mut().enumerate().skip(full) {
            let mut s = 0.0f32;
            for i in 0..d {
                let z = width(i, u) * angle_diff(x[i], self.centres[i * cap + u], i, per);
                s += z * z;
            }
            *l = -0.5 * s;
            lmax = lmax.max(*l);
        }
        lmax
    }

    /// [`GsbfView::log_activations`] for `D` inputs, none periodic: the runs of each input
    /// borrowed once, so the block loop has no bounds checks and no branches.
    #[inline(always)]
    fn log_activations_fixed<const D: usize>(
        &self,
        x: &[f32],
        mu: Option<&[f32]>,
        out: &mut [f32],
    ) -> f32 {
        let (cap, k) = (self.shape.capacity, out.len());
        let x: [f32; D] = x[..D].try_into().expect("input of the network's dimension");
        let c: [&[f32]; D] = std::array::from_fn(|i| &self.centres[i * cap..i * cap + k]);
        let m: [&[f32]; D] = std::array::from_fn(|i| &self.mu[i * cap..i * cap + k]);
        let mu: Option<[f32; D]> = mu.map(|m| m[..D].try_into().expect("D widths"));
        let mut lanes_max = [f32::NEG_INFINITY; LOG_BLOCK];
        let full = k / LOG_BLOCK * LOG_BLOCK;
        let (head, tail) = out.split_at_mut(full);
        for (b, o) in head.chunks_exact_mut(LOG_BLOCK).enumerate() {
            let u0 = b * LOG_BLOCK;
            let mut s = [0.0f32; LOG_BLOCK];
            for i in 0..D {
                let ci: &[f32; LOG_BLOCK] = c[i][u0..u0 + LOG_BLOCK].try_into().expect("a block");
                match mu {
                    Some(mu) => {
                        for j in 0..LOG_BLOCK {
                            let z = mu[i] * (x[i] - ci[j]);
                            s[j] += z * z;
                        }
                    }
                    None => {
                        let mi: &[f32; LOG_BLOCK] =
                            m[i][u0..u0 + LOG_BLOCK].try_into().expect("a block");
                        for j in 0..LOG_BLOCK {
                            let z = mi[j] * (x[i] - ci[j]);
                            s[j] += z * z;
                        }
                    }
                }
            }
            for j in 0..LOG_BLOCK {
                o[j] = -0.5 * s[j];
                lanes_max[j] = lanes_max[j].max(o[j]);
            }
        }
        let mut lmax = f32::NEG_INFINITY;
        for v in lanes_max {
            lmax = lmax.max(v);
        }
        for (t, l) in tail.iter_mut().enumerate() {
            let u = full + t;
            let mut s = 0.0f32;
            for i in 0..D {
                let w = mu.map_or(m[i][u], |mu| mu[i]);
                let z = w * (x[i] - c[i][u]);
                s += z * z;
            }
            *l = -0.5 * s;
            lmax = lmax.max(*l);
        }
        lmax
    }

    /// [`GsbfView::evaluate`] for a network filled by [`GsbfMut::fill_grid`] with `n[i]` units
    /// along input i (and centres and widths not changed since), in far fewer operations.
    ///
    /// A regular grid is separable: log a_k = Σ_i l_i(j_i), so the softmax over the grid is the
    /// product over inputs of 1-D softmaxes, b_k = Π_i β_i(j_i), β_i(j) = e^{l_i(j)} / Σ_j'
    /// e^{l_i(j')}. Every factor is ≤ 1, so b_k ≥ [`BASIS_CUTOFF`] needs β_i(j_i) ≥ the cut-off
    /// on every input: only those 1-D entries are kept, the products over the kept index sets
    /// are formed, and the cut-off is applied to each product. This is the generic evaluation's
    /// cut-off exactly; the values differ from it only by float rounding (~1e-7 relative). The
    /// 1-D centres and widths are read from the network itself (unit j·stride_i), so any
    /// lo/hi give the same result as the generic path. The whole `basis[..count]` is written
    /// (zeros outside the kept products), as the trace and LMS updates expect.
    ///
    /// Falls back to [`GsbfView::evaluate`] when `n` does not describe the network (wrong
    /// length, product ≠ count, or more than [`GRID_MAX_AXIS`] units on an input).
    pub fn evaluate_grid(&self, n: &[usize], x: &[f32], basis: &mut [f32], y: &mut [f32]) -> f32 {
        let d = self.shape.dim;
        let no = self.shape.n_out;
        if n.len() != d
            || d > GRID_MAX_DIM
            || n.iter().any(|&m| m == 0 || m > GRID_MAX_AXIS)
            || n.iter().product::<usize>() != self.count
        {
            return self.evaluate(x, basis, y);
        }
        y[..no].fill(0.0);
        // Strides: input 0 varies slowest (fill_grid's order).
        let mut stride = [0usize; GRID_MAX_DIM];
        let mut s = 1;
        for i in (0..d).rev() {
            stride[i] = s;
            s *= n[i];
        }
        // Kept 1-D entries per input: (unit offset j·stride_i, β_i(j)).
        let mut kept_off = [[0usize; GRID_MAX_AXIS]; GRID_MAX_DIM];
        let mut kept_b = [[0.0f32; GRID_MAX_AXIS]; GRID_MAX_DIM];
        let mut kept_n = [0usize; GRID_MAX_DIM];
        let mut lmax_total = 0.0f32;
        for i in 0..d {
            let mut l = [0.0f32; GRID_MAX_AXIS];
            let mut lmax = f32::NEG_INFINITY;
            for (j, lj) in l.iter_mut().enumerate().take(n[i]) {
                let u = j * stride[i];
                let z = self.inv_width(u, i)
                    * angle_diff(x[i], self.centre(u, i), i, self.shape.periodic);
                *lj = -0.5 * z * z;
                lmax = lmax.max(*lj);
            }
            lmax_total += lmax;
            let mut sum = 0.0f32;
            for lj in l.iter_mut().take(n[i]) {
                *lj = (*lj - lmax).exp();
                sum += *lj;
            }
            let inv = 1.0 / sum;
            let mut m = 0;
            for (j, &e) in l.iter().enumerate().take(n[i]) {
                let b = e * inv;
                if b >= BASIS_CUTOFF {
                    kept_off[i][m] = j * stride[i];
                    kept_b[i][m] = b;
                    m += 1;
                }
            }
            kept_n[i] = m;
        }
        let basis = &mut basis[..self.count];
        basis.fill(0.0);
        // Odometer over the kept index sets; input d−1 turns fastest.
        let mut pos = [0usize; GRID_MAX_DIM];
        'combos: loop {
            let mut b = 1.0f32;
            let mut u = 0usize;
            for i in 0..d {
                b *= kept_b[i][pos[i]];
                u += kept_off[i][pos[i]];
            }
            if b >= BASIS_CUTOFF {
                basis[u] = b;
                for j in 0..no {
                    y[j] += self.weight(u, j) * b;
                }
            }
            let mut i = d;
            loop {
                if i == 0 {
                    break 'combos;
                }
                i -= 1;
                pos[i] += 1;
                if pos[i] < kept_n[i] {
                    break;
                }
                pos[i] = 0;
            }
        }
        lmax_total.exp()
    }

    /// y(x) only, for callers without a scratch buffer at hand (tests, reports). Allocates.
    pub fn output(&self, x: &[f32]) -> Vec<f32> {
        let mut basis = vec![0.0; self.count.max(1)];
        let mut y = vec![0.0; self.shape.n_out];
        self.evaluate(x, &mut basis, &mut y);
        y
    }
}

simd_dispatch! {
    fn evaluate_simd(
        v: &GsbfView<'_>,
        x: &[f32],
        mu: Option<&[f32]>,
        basis: &mut [f32],
        y: &mut [f32]
    ) -> f32 = GsbfView::evaluate_impl
}

simd_dispatch! {
    fn output_simd(v: &GsbfView<'_>, basis: &[f32], y: &mut [f32]) -> () = GsbfView::output_impl
}

simd_dispatch! {
    fn lms_simd(g: &mut GsbfMut<'_>, basis: &[f32], err: &[f32], eta: f32) -> () = GsbfMut::lms_impl
}

impl<'a> GsbfMut<'a> {
    /// A read-only view of the same network.
    pub fn as_view(&self) -> GsbfView<'_> {
        GsbfView {
            shape: self.shape,
            count: *self.count as usize,
            centres: self.centres,
            mu: self.mu,
            weights: self.weights,
        }
    }

    /// Active units.
    pub(crate) fn count(&self) -> usize {
        *self.count as usize
    }

    /// Set unit u's weights (one per output).
    pub(crate) fn set_weights(&mut self, u: usize, w: &[f32]) {
        let cap = self.shape.capacity;
        for (j, &v) in w[..self.shape.n_out].iter().enumerate() {
            self.weights[j * cap + u] = v;
        }
    }

    /// LMS step (docs/model.md §4.3): w_kj += eta · err_j · b_k, with the basis from the last
    /// [`GsbfView::evaluate`] at the input the error belongs to. Branch-free: a unit with b = 0
    /// gets an exact ±0 (finite errors).
    pub fn lms(&mut self, basis: &[f32], err: &[f32], eta: f32) {
        lms_simd(self, basis, err, eta)
    }

    #[inline(always)]
    fn lms_impl(&mut self, basis: &[f32], err: &[f32], eta: f32) {
        let (k, cap) = (*self.count as usize, self.shape.capacity);
        let basis = &basis[..k];
        for j in 0..self.shape.n_out {
            let g = eta * err[j];
            for (w, &b) in self.weights[j * cap..j * cap + k].iter_mut().zip(basis) {
                *w += g * b;
            }
        }
    }

    /// Add a unit with centre `x`, inverse widths `mu` and output weights `w`. Returns false,
    /// changing nothing, when the network is at capacity (the caller reports it).
    pub fn add_unit(&mut self, x: &[f32], mu: &[f32], w: &[f32]) -> bool {
        let k = *self.count as usize;
        let cap = self.shape.capacity;
        if k >= cap {
            return false;
        }
        for i in 0..self.shape.dim {
            self.centres[i * cap + k] = x[i];
            self.mu[i * cap + k] = mu[i];
        }
        self.set_weights(k, w);
        *self.count += 1;
        true
    }

    /// Centre and shape learning (docs/model.md §4.3, gradient descent on E = ½ Σ_j err_j²), for the
    /// basis `basis` and output `y` evaluated at `x`:
    ///
    /// Δc_ki = η_c Σ_j err_j b_k (w_kj − y_j) μ_ki² (x_i − c_ki)
    /// Δμ_ki = −η_M Σ_j err_j b_k (w_kj − y_j) μ_ki (x_i − c_ki)²
    ///
    /// (M diagonal, so M ᵀM (x − c) and M (x − c)(x − c)ᵀ reduce to the elementwise forms.)
    /// Both steps use the unit's μ and x − c from before the step. Departures, so that the
    /// network stays finite and positive:
    /// * a centre step is limited to one radius, |Δc_ki| ≤ 1/μ_ki, so centres stay finite
    ///   whatever η_c; the formula alone throws a centre far past x when η_c is large, and to
    ///   ±∞ (then NaN) when the product overflows;
    /// * a width step is limited to halving μ, so μ stays positive; the formula alone can step
    ///   μ through zero when η_M is large. Growth is not limited: a large enough η_M can
    ///   overflow μ.
    pub fn learn_shape(
        &mut self,
        x: &[f32],
        basis: &[f32],
        y: &[f32],
        err: &[f32],
        eta_c: f32,
        eta_m: f32,
    ) {
        let d = self.shape.dim;
        let no = self.shape.n_out;
        let cap = self.shape.capacity;
        for (u, &b) in basis[..*self.count as usize].iter().enumerate() {
            if b == 0.0 {
                continue;
            }
            let mut g = 0.0f32;
            for j in 0..no {
                g += err[j] * (self.weights[j * cap + u] - y[j]);
            }
            let g = g * b;
            for i in 0..d {
                let o = i * cap + u;
                let dx = angle_diff(x[i], self.centres[o], i, self.shape.periodic);
                let m = self.mu[o];
                // x − c multiplies first: dx = 0 then gives a zero step even where the rest of
                // the product overflows (∞ · 0 would be NaN); an overflow elsewhere is ±∞ with
                // the step's sign, which the guards turn into their limits.
                let r = 1.0 / m;
                let dc = (eta_c * g * dx * m * m).max(-r).min(r);
                self.centres[o] += dc;
                let dm = -eta_m * g * dx * dx * m;
                self.mu[o] = (m + dm).max(0.5 * m);
            }
        }
    }

    /// Fill the network with a fixed grid (docs/model.md §7): `n[i]` units along input i over
    /// `[lo[i], hi[i]]`, width_i = (hi − lo)/(2 n_i), centres lo + width·(2j + 1), μ = 1/width,
    /// weights 0. Input 0 varies slowest. Fails when the grid exceeds the capacity.
    pub fn fill_grid(&mut self, n: &[usize], lo: &[f32], hi: &[f32]) -> crate::Result<()> {
        let d = self.shape.dim;
        if n.len() != d || lo.len() != d || hi.len() != d {
            return Err(crate::Error::bad(format!(
                "grid: {} counts and {}/{} bounds for a {d}-input network",
                n.len(),
                lo.len(),
                hi.len()
            )));
        }
        let total: usize = n.iter().product();
        if total > self.shape.capacity {
            return Err(crate::Error::bad(format!(
                "grid: {total} units exceed the network capacity {}",
                self.shape.capacity
            )));
        }
        let width: Vec<f32> = (0..d)
            .map(|i| (hi[i] - lo[i]) / (2 * n[i]) as f32)
            .collect();
        let mut idx = vec![0usize; d];
        for u in 0..total {
            let mut r = u;
            for i in (0..d).rev() {
                idx[i] = r % n[i];
                r /= n[i];
            }
            for i in 0..d {
                let o = i * self.shape.capacity + u;
                self.centres[o] = lo[i] + width[i] * (2 * idx[i] + 1) as f32;
                self.mu[o] = 1.0 / width[i];
            }
        }
        let cap = self.shape.capacity;
        for j in 0..self.shape.n_out {
            self.weights[j * cap..j * cap + total].fill(0.0);
        }
        *self.count = total as u32;
        Ok(())
    }
}

/// Values per call of [`exp_block`].
pub const LANES: usize = 8;

/// Lanes of the fixed summation order both backends use for a sum over units (the softmax
/// denominator, the outputs y_j): lane l sums units l, l + 64, l + 128, … in unit order from
/// +0, then [`lane_tree_sum`] combines the lanes. The GPU kernel's workgroup holds the lanes
/// in its invocations (its size divides 64), so both backends produce the same bits.
pub const SUM_LANES: usize = 64;

/// The lanes' total by the fixed pairwise tree: for width w = 32, 16, …, 1,
/// `p[l] = p[l] + p[l + w]` for l < w; returns `p[0]`. Overwrites `p`.
#[inline]
pub fn lane_tree_sum(p: &mut [f32; SUM_LANES]) -> f32 {
    let mut w = SUM_LANES / 2;
    while w > 0 {
        for l in 0..w {
            p[l] += p[l + w];
        }
        w /= 2;
    }
    p[0]
}

simd_dispatch! {
    /// e^(v − lmax) in place for every entry ([`exp_fast`]), returning their sum in the lane
    /// order of [`SUM_LANES`] (the softmax denominator of [`GsbfView::evaluate`]). The same bits
    /// on every x86-64 CPU and in [`exp_shifted_sum_ref`]: the vectorised build differs only in
    /// how many lanes one instruction serves.
    pub fn exp_shifted_sum(v: &mut [f32], lmax: f32) -> f32 = exp_shifted_sum_lanes
}

/// The reference form of [`exp_shifted_sum`]: [`exp_fast`] unit by unit, unit u added to lane
/// u mod [`SUM_LANES`], the lanes combined by [`lane_tree_sum`].
pub fn exp_shifted_sum_ref(v: &mut [f32], lmax: f32) -> f32 {
    let mut lanes = [0.0f32; SUM_LANES];
    for (u, l) in v.iter_mut().enumerate() {
        *l = exp_fast(*l - lmax);
        lanes[u % SUM_LANES] += *l;
    }
    lane_tree_sum(&mut lanes)
}

/// [`exp_shifted_sum_ref`] in chunks of [`SUM_LANES`] units, chunk entry j into lane j: the
/// same operations in the same order, in a form the compiler vectorises.
#[inline(always)]
fn exp_shifted_sum_lanes(v: &mut [f32], lmax: f32) -> f32 {
    #[inline(always)]
    fn chunk(c: &mut [f32; SUM_LANES], lmax: f32, lanes: &mut [f32; SUM_LANES]) {
        for l in 0..SUM_LANES {
            c[l] = exp_fast(c[l] - lmax);
            lanes[l] += c[l];
        }
    }
    let mut lanes = [0.0f32; SUM_LANES];
    let full = v.len() / SUM_LANES * SUM_LANES;
    let (head, tail) = v.split_at_mut(full);
    for c in head.chunks_exact_mut(SUM_LANES) {
        chunk(c.try_into().expect("a chunk"), lmax, &mut lanes);
    }
    if !tail.is_empty() {
        // Padding of −∞, whose e^(−∞) = +0 leaves every lane unchanged.
        let mut c = [f32::NEG_INFINITY; SUM_LANES];
        c[..tail.len()].copy_from_slice(tail);
        chunk(&mut c, lmax, &mut lanes);
        let n = tail.len();
        tail.copy_from_slice(&c[..n]);
    }
    lane_tree_sum(&mut lanes)
}

/// lanes[l] += w[l] · b[l] over one chunk of [`SUM_LANES`] units.
#[inline(always)]
fn add_products(lanes: &mut [f32; SUM_LANES], b: &[f32; SUM_LANES], w: &[f32; SUM_LANES]) {
    for l in 0..SUM_LANES {
        lanes[l] += w[l] * b[l];
    }
}

simd_dispatch! {
    /// The critic's eligibility trace step e ← decay · e + dt · b over the units (docs/model.md §4.1).
    pub fn trace_step(e: &mut [f32], b: &[f32], decay: f32, dt: f32) -> () = trace_step_impl
}

#[inline(always)]
fn trace_step_impl(e: &mut [f32], b: &[f32], decay: f32, dt: f32) {
    for (e, b) in e.iter_mut().zip(b) {
        *e = decay * *e + dt * b;
    }
}

/// Below this, [`exp_fast`] returns 0: ln of the smallest normal f32, 2^-126. The exact e^z
/// there is below 1.2e-38, nothing beside a softmax denominator ≥ 1 (the largest unit adds
/// e^0 = 1).
pub const EXP_FAST_MIN: f32 = -87.336_55;
/// Above this, [`exp_fast`] returns +∞ (ln of the largest f32).
pub const EXP_FAST_MAX: f32 = 88.722_83;
/// log2 e.
const LOG2_E: f32 = std::f32::consts::LOG2_E;
/// 1.5 · 2^23: adding it rounds a float of magnitude < 2^22 to an integer, held in the low
/// mantissa bits.
const ROUND_SHIFT: f32 = 12_582_912.0;
/// ln 2 in two parts (Cody–Waite): the high part has few mantissa bits, so n · high is exact.
const LN2_HI: f32 = 0.693_359_4;
const LN2_LO: f32 = -2.121_944_4e-4;
/// Minimax polynomial for (e^r − 1 − r)/r² on |r| ≤ ln2/2 (Cephes `expf`), highest degree
/// first.
const EXP_POLY: [f32; 6] = [
    1.987_569_1e-4,
    1.398_199_9e-3,
    8.333_452e-3,
    4.166_579_6e-2,
    1.666_666_5e-1,
    0.5,
];

/// The named constants of [`exp_fast`], which `shaders/gsbf.wgsl` copies (checked).
#[cfg(test)]
pub(crate) fn exp_constants() -> [(&'static str, f32); 12] {
    [
        ("EXP_FAST_MIN", EXP_FAST_MIN),
        ("EXP_FAST_MAX", EXP_FAST_MAX),
        ("EXP_LOG2_E", LOG2_E),
        ("EXP_ROUND_SHIFT", ROUND_SHIFT),
        ("EXP_LN2_HI", LN2_HI),
        ("EXP_LN2_LO", LN2_LO),
        ("EXP_P0", EXP_POLY[0]),
        ("EXP_P1", EXP_POLY[1]),
        ("EXP_P2", EXP_POLY[2]),
        ("EXP_P3", EXP_POLY[3]),
        ("EXP_P4", EXP_POLY[4]),
        ("EXP_P5", EXP_POLY[5]),
    ]
}

/// e^z in f32 arithmetic only, for the softmax: z = n ln 2 + r with n = round(z log2 e), e^r
/// by a degree-7 polynomial, then scaled by 2^n through the exponent bits. Relative error
/// ≤ 2 ulp against the exact value on [[`EXP_FAST_MIN`], [`EXP_FAST_MAX`]] (tested over every
/// 16th f32 in `tests/it/kernels.rs`); 0 below, +∞ above, NaN for NaN; e^0 = 1 exactly.
///
/// Every step is an IEEE operation or an explicit fused multiply-add (`mul_add`, correctly
/// rounded with or without FMA hardware), so the result is the same bits whatever the CPU and
/// however many lanes the compiler packs into one instruction (docs/throughput.md).
#[inline(always)]
pub fn exp_fast(z: f32) -> f32 {
    let zc = z.clamp(EXP_FAST_MIN, EXP_FAST_MAX);
    let t = zc.mul_add(LOG2_E, ROUND_SHIFT);
    let n = t - ROUND_SHIFT;
    let r = n.mul_add(-LN2_HI, zc);
    let r = n.mul_add(-LN2_LO, r);
    let mut p = EXP_POLY[0];
    for c in &EXP_POLY[1..] {
        p = p.mul_add(r, *c);
    }
    let e = p.mul_add(r * r, r) + 1.0;
    // n ∈ [−126, 128]: 2^n as exponent bits, 2^128 as 2^127 · 2.
    let ni = (t.to_bits() as i32).wrapping_sub(ROUND_SHIFT.to_bits() as i32);
    let top = ni > 127;
    let scale = f32::from_bits(((ni.min(127) + 127) as u32) << 23);
    let v = e * scale * if top { 2.0 } else { 1.0 };
    // Selects, not branches, so that the compiler vectorises; a NaN z passes the clamp and
    // every step as NaN, and fails both tests.
    let v = if z > EXP_FAST_MAX { f32::INFINITY } else { v };
    if z < EXP_FAST_MIN {
        0.0
    } else {
        v
    }
}

simd_dispatch! {
    /// e^z of each lane by [`exp_fast`] (vectorised where the CPU has AVX2 and FMA).
    pub fn exp_block(z: &[f32; LANES]) -> [f32; LANES] = exp_block_impl
}

#[inline(always)]
fn exp_block_impl(z: &[f32; LANES]) -> [f32; LANES] {
    let mut e = [0.0f32; LANES];
    for j in 0..LANES {
        e[j] = exp_fast(z[j]);
    }
    e
}

/// The widest build of the CPU kernels this CPU runs: 2 AVX-512F/VL (unless
/// `STANDUP_NO_AVX512` is set, for measurements), 1 AVX2 + FMA, 0 the baseline. Decided once;
/// afterwards one atomic load.
pub(crate) fn simd_level() -> u8 {
    static LEVEL: std::sync::OnceLock<u8> = std::sync::OnceLock::new();
    *LEVEL.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma");
            let avx512 = is_x86_feature_detected!("avx512f")
                && is_x86_feature_detected!("avx512vl")
                && std::env::var_os("STANDUP_NO_AVX512").is_none();
            match (avx2, avx512) {
                (true, true) => 2,
                (true, false) => 1,
                _ => 0,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        0
    })
}

/// Whether the CPU kernels run a vectorised build (AVX2 + FMA or wider). Every build gives the
/// same bits: this changes only speed.
pub fn simd_available() -> bool {
    simd_level() >= 1
}

/// One network that owns its buffer: for tests, benches and tools. Populations use
/// [`Shape::view`] over their own buffers instead.
#[derive(Debug, Clone)]
pub struct Gsbf {
    /// Sizes.
    pub shape: Shape,
    /// Active units.
    pub count: u32,
    /// The region, `shape.len()` floats.
    pub data: Vec<f32>,
}

impl Gsbf {
    /// An empty network.
    pub fn new(dim: usize, n_out: usize, capacity: usize) -> Self {
        let shape = Shape {
            dim,
            n_out,
            capacity,
            periodic: 0,
        };
        Gsbf {
            shape,
            count: 0,
            data: vec![0.0; shape.len()],
        }
    }

    /// The preliminary experiment's fixed grid (docs/model.md §7): (7, 3, 7, 3, 10, 3) = 13,230 units
    /// over (θ1, θ̇1, θ2, θ̇2, d, ḋ), with ranges ±π rad, ±16.7 rad/s, ±π, ±16.7, ±1.25 m, ±6 m/s.
    pub fn preliminary_grid(n_out: usize) -> Self {
        let n = [7, 3, 7, 3, 10, 3];
        let pi = std::f32::consts::PI;
        let hi = [pi, 16.7, pi, 16.7, 1.25, 6.0];
        let lo = hi.map(|h| -h);
        let mut g = Gsbf::new(6, n_out, n.iter().product());
        g.view_mut()
            .fill_grid(&n, &lo, &hi)
            .expect("the grid fits its own capacity");
        g
    }

    /// Read-only view.
    pub fn view(&self) -> GsbfView<'_> {
        self.shape.view(&self.data, self.count)
    }

    /// Mutable view.
    pub fn view_mut(&mut self) -> GsbfMut<'_> {
        self.shape.view_mut(&mut self.data, &mut self.count)
    }
}
