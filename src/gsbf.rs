//! Gaussian softmax basis function networks (GSBFN, docs/model.md §4.3–4.4), over flat f32 buffers.
//!
//! A network with capacity `K_max`, input dimension `dim` and `n_out` outputs owns one
//! contiguous region of `Shape::len()` floats:
//!
//! ```text
//! [ centres: K_max × dim | mu (inverse widths): K_max × dim | weights: K_max × n_out ]
//! ```
//!
//! plus an active unit count (`u32`, kept by the owner next to its other counters). Only the
//! first `count` units are live. The functions work on borrowed slices ([`GsbfView`],
//! [`GsbfMut`]) so that a population can keep many learners' networks back to back in a few big
//! `Vec<f32>`s, and a WGSL shader can index the same layout.
//!
//! * activation a_k(x) = exp(−½ ‖M_k (x − c_k)‖²), M_k = diag(μ_k);
//! * softmax basis b_k = a_k / Σ_l a_l, with b_k := 0 below [`BASIS_CUTOFF`] (Morimoto's code);
//! * output y = Σ_k w_k b_k.
//!
//! The basis is evaluated with a max-shift: log-activations first, then
//! b_k = exp(l_k − max l) / Σ exp(l_l − max l). This is algebraically the softmax above, but stays
//! defined when every raw a_k underflows to 0 (an input far from every unit); the code's
//! "if Σ a = 0 then b = a" fallback is then never needed. The allocation test still uses the raw
//! max_k a_k = exp(max l), which [`GsbfView::evaluate`] returns.

/// Basis values below this are set to 0 (docs/model.md §4.3, from Morimoto's code). The remaining
/// values are not renormalised, as in the code, so Σ b_k ≥ 1 − (number cut) × 0.001.
pub const BASIS_CUTOFF: f32 = 0.001;

/// e^z is 0 in f32 (below half the smallest subnormal, 1.4e-45) for every z below this.
const EXP_ZERO: f32 = -105.0;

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
    /// K_max: the most units the network can hold.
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
    /// Unit centres c_k, `capacity × dim`.
    pub centres: &'a [f32],
    /// Inverse widths μ_k (the diagonal of M_k), `capacity × dim`.
    pub mu: &'a [f32],
    /// Output weights w_k, `capacity × n_out`.
    pub weights: &'a [f32],
}

/// A network that can learn and grow.
#[derive(Debug)]
pub struct GsbfMut<'a> {
    /// Sizes.
    pub shape: Shape,
    /// Active units.
    pub count: &'a mut u32,
    /// Unit centres c_k, `capacity × dim`.
    pub centres: &'a mut [f32],
    /// Inverse widths μ_k, `capacity × dim`.
    pub mu: &'a mut [f32],
    /// Output weights w_k, `capacity × n_out`.
    pub weights: &'a mut [f32],
}

/// x_i − c_i, taken modulo 2π into [−π, π] when bit i of `periodic` is set.
#[inline]
pub fn angle_diff(x: f32, c: f32, i: usize, periodic: u32) -> f32 {
    let d = x - c;
    if periodic & (1 << i) != 0 {
        d - std::f32::consts::TAU * (d * (1.0 / std::f32::consts::TAU)).round()
    } else {
        d
    }
}

/// log a_k(x) = −½ Σ_i (μ_i (x_i − c_i))² for one unit.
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

impl<'a> GsbfView<'a> {
    /// Evaluate at `x`: writes b_k(x) into `basis[..count]` and y(x) into `y[..n_out]`, and
    /// returns the raw max_k a_k(x) (0 for a network with no units).
    pub fn evaluate(&self, x: &[f32], basis: &mut [f32], y: &mut [f32]) -> f32 {
        let d = self.shape.dim;
        let no = self.shape.n_out;
        let k = self.count;
        y[..no].fill(0.0);
        if k == 0 {
            return 0.0;
        }
        let x = &x[..d];
        let basis = &mut basis[..k];
        let lmax = self.log_activations(x, basis);
        let sum = exp_shifted_sum(basis, lmax);
        let inv = 1.0 / sum;
        for b in basis.iter_mut() {
            let v = *b * inv;
            *b = if v < BASIS_CUTOFF { 0.0 } else { v };
        }
        self.output_from_basis(basis, y);
        lmax.exp()
    }

    /// y = Σ_k w_k b_k from a basis `evaluate` wrote for these units (the weights may have
    /// changed since), summed in the fixed order of [`SUM_LANES`] lanes and a pairwise tree
    /// ([`lane_tree_sum`]), the order the GPU kernel sums in. Units cut to b = 0 add an exact 0
    /// (finite weights).
    ///
    /// Blocks of [`LANES`] units whose basis is all 0 are skipped: with finite weights each of
    /// their terms is ±0, and p + (±0) = p for every lane partial p (it starts at +0 and
    /// round-to-nearest never makes −0 from a sum with a +0 operand), so the result is
    /// bit-identical to the full sum. A non-finite weight in a skipped block (whose term would
    /// be NaN) sends the evaluation to the full sum, [`GsbfView::output_from_basis_ref`].
    pub fn output_from_basis(&self, basis: &[f32], y: &mut [f32]) {
        let bad = match self.shape.n_out {
            1 => self.output_lanes::<1>(basis, y),
            2 => self.output_lanes::<2>(basis, y),
            _ => true,
        };
        if bad {
            self.output_from_basis_ref(basis, y);
        }
    }

    /// The lane sums of [`GsbfView::output_from_basis`] for `NO` outputs; returns true (and
    /// leaves `y` unspecified) when a skipped block holds a non-finite weight.
    #[inline(always)]
    fn output_lanes<const NO: usize>(&self, basis: &[f32], y: &mut [f32]) -> bool {
        let k = self.count;
        let basis = &basis[..k];
        let w = &self.weights[..NO * k];
        let mut acc = [[0.0f32; SUM_LANES]; NO];
        let mut bad = false;
        // Unit u adds to lane u mod SUM_LANES; a block of LANES units starting at a multiple
        // of LANES maps to LANES consecutive lanes.
        let blocks = k / LANES;
        for (blk, (bc, wc)) in basis[..blocks * LANES]
            .chunks_exact(LANES)
            .zip(w[..NO * blocks * LANES].chunks_exact(NO * LANES))
            .enumerate()
        {
            if all_zero(bc) {
                bad |= !all_finite(wc);
                continue;
            }
            let o = blk * LANES % SUM_LANES;
            for (j, a) in acc.iter_mut().enumerate() {
                let a: &mut [f32; LANES] = (&mut a[o..o + LANES]).try_into().expect("a block");
                for l in 0..LANES {
                    a[l] += wc[NO * l + j] * bc[l];
                }
            }
        }
        for u in blocks * LANES..k {
            for (j, a) in acc.iter_mut().enumerate() {
                a[u % SUM_LANES] += w[NO * u + j] * basis[u];
            }
        }
        for (j, a) in acc.iter_mut().enumerate() {
            y[j] = lane_tree_sum(a);
        }
        bad
    }

    /// The reference form of [`GsbfView::output_from_basis`]: every unit's term, unit u into
    /// lane u mod [`SUM_LANES`] in unit order, then the lanes by [`lane_tree_sum`].
    pub fn output_from_basis_ref(&self, basis: &[f32], y: &mut [f32]) {
        let no = self.shape.n_out;
        let k = self.count;
        for j in 0..no {
            let mut lanes = [0.0f32; SUM_LANES];
            for u in 0..k {
                lanes[u % SUM_LANES] += self.weights[u * no + j] * basis[u];
            }
            y[j] = lane_tree_sum(&mut lanes);
        }
    }

    /// log a_k(x) of every active unit into `out[..count]`; returns their maximum.
    ///
    /// Inputs with no periodic component and the common sizes take a path with the input
    /// dimension fixed at compile time (unrolled, no bounds checks); it sums the squares in the
    /// same order as [`log_activation`], so the values are bit-identical.
    fn log_activations(&self, x: &[f32], out: &mut [f32]) -> f32 {
        if self.shape.periodic == 0 {
            match self.shape.dim {
                6 => return self.log_activations_fixed::<6>(x, out),
                2 => return self.log_activations_fixed::<2>(x, out),
                _ => {}
            }
        }
        let d = self.shape.dim;
        let mut lmax = f32::NEG_INFINITY;
        for (u, l) in out.iter_mut().enumerate() {
            let o = u * d;
            *l = log_activation(
                x,
                &self.centres[o..o + d],
                &self.mu[o..o + d],
                self.shape.periodic,
            );
            lmax = lmax.max(*l);
        }
        lmax
    }

    fn log_activations_fixed<const D: usize>(&self, x: &[f32], out: &mut [f32]) -> f32 {
        let x: [f32; D] = x[..D].try_into().expect("input of the network's dimension");
        let k = out.len();
        let mut lmax = f32::NEG_INFINITY;
        // Blocks of B units, input by input: each unit's sum keeps its order, the B lanes are
        // independent (vectorisable).
        const B: usize = 8;
        let blocks = k / B;
        let (head, tail) = out.split_at_mut(blocks * B);
        let cb = self.centres[..blocks * B * D].chunks_exact(B * D);
        let mb = self.mu[..blocks * B * D].chunks_exact(B * D);
        // Per-lane maxima, combined at the end: every l is −0 or below (or NaN, which max
        // ignores), so the maximum does not depend on the order it is taken in.
        let mut lanes_max = [f32::NEG_INFINITY; B];
        for ((l, c), m) in head.chunks_exact_mut(B).zip(cb).zip(mb) {
            let mut s = [0.0f32; B];
            for i in 0..D {
                for j in 0..B {
                    let z = m[j * D + i] * (x[i] - c[j * D + i]);
                    s[j] += z * z;
                }
            }
            for j in 0..B {
                l[j] = -0.5 * s[j];
                lanes_max[j] = lanes_max[j].max(l[j]);
            }
        }
        for m in lanes_max {
            lmax = lmax.max(m);
        }
        let centres = self.centres[blocks * B * D..k * D].chunks_exact(D);
        let mu = self.mu[blocks * B * D..k * D].chunks_exact(D);
        for ((l, c), m) in tail.iter_mut().zip(centres).zip(mu) {
            let mut s = 0.0f32;
            for i in 0..D {
                let z = m[i] * (x[i] - c[i]);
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
                let o = j * stride[i] * d + i;
                let z = self.mu[o] * angle_diff(x[i], self.centres[o], i, self.shape.periodic);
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
                let w = &self.weights[u * no..u * no + no];
                for j in 0..no {
                    y[j] += w[j] * b;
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
    pub fn count(&self) -> usize {
        *self.count as usize
    }

    /// LMS step (docs/model.md §4.3): w_kj += eta · err_j · b_k, with the basis from the last
    /// [`GsbfView::evaluate`] at the input the error belongs to.
    pub fn lms(&mut self, basis: &[f32], err: &[f32], eta: f32) {
        let no = self.shape.n_out;
        let k = *self.count as usize;
        let basis = &basis[..k];
        // Branch-free: a unit with b = 0 gets an exact +0 or −0 (finite errors).
        match no {
            1 => {
                let g = eta * err[0];
                for (w, &b) in self.weights[..k].iter_mut().zip(basis) {
                    *w += g * b;
                }
            }
            2 => {
                let (g0, g1) = (eta * err[0], eta * err[1]);
                for (w, &b) in self.weights[..2 * k].chunks_exact_mut(2).zip(basis) {
                    w[0] += g0 * b;
                    w[1] += g1 * b;
                }
            }
            _ => {
                for (w, &b) in self.weights[..no * k].chunks_exact_mut(no).zip(basis) {
                    for j in 0..no {
                        w[j] += eta * err[j] * b;
                    }
                }
            }
        }
    }

    /// Add a unit with centre `x`, inverse widths `mu` and output weights `w`. Returns false,
    /// changing nothing, when the network is at capacity (the caller reports it).
    pub fn add_unit(&mut self, x: &[f32], mu: &[f32], w: &[f32]) -> bool {
        let k = *self.count as usize;
        if k >= self.shape.capacity {
            return false;
        }
        let d = self.shape.dim;
        let no = self.shape.n_out;
        self.centres[k * d..k * d + d].copy_from_slice(&x[..d]);
        self.mu[k * d..k * d + d].copy_from_slice(&mu[..d]);
        self.weights[k * no..k * no + no].copy_from_slice(&w[..no]);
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
        for (u, &b) in basis[..*self.count as usize].iter().enumerate() {
            if b == 0.0 {
                continue;
            }
            let mut g = 0.0f32;
            for j in 0..no {
                g += err[j] * (self.weights[u * no + j] - y[j]);
            }
            let g = g * b;
            for i in 0..d {
                let o = u * d + i;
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
                self.centres[u * d + i] = lo[i] + width[i] * (2 * idx[i] + 1) as f32;
                self.mu[u * d + i] = 1.0 / width[i];
            }
        }
        let no = self.shape.n_out;
        self.weights[..total * no].fill(0.0);
        *self.count = total as u32;
        Ok(())
    }
}

/// Units per block of the vectorised passes.
pub const LANES: usize = 8;

/// Whether every value of the block is +0 (a cut basis value), by its bits.
#[inline(always)]
fn all_zero(b: &[f32]) -> bool {
    b.iter().fold(0u32, |a, &v| a | v.to_bits()) == 0
}

/// Whether every value is finite.
#[inline(always)]
fn all_finite(w: &[f32]) -> bool {
    w.iter().fold(true, |a, &v| a & v.is_finite())
}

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

/// e^(v − lmax) in place for every entry, returning their sum in the lane order of
/// [`SUM_LANES`] (the softmax denominator of [`GsbfView::evaluate`]). Bit-identical to
/// [`exp_shifted_sum_ref`]: a block whose entries all lie below `EXP_ZERO` is set to 0
/// without adding (each would add +0 to a lane partial ≥ +0), and the rest take
/// [`exp_block`], which equals `f32::exp` lane by lane.
pub fn exp_shifted_sum(v: &mut [f32], lmax: f32) -> f32 {
    #[cfg(target_arch = "x86_64")]
    if fast_exp_available() {
        // SAFETY: the CPU has AVX2 and FMA (checked by `fast_exp_available`).
        return unsafe { exp_shifted_sum_fma(v, lmax) };
    }
    exp_shifted_sum_ref(v, lmax)
}

/// The reference form of [`exp_shifted_sum`]: `f32::exp` unit by unit, unit u added to lane
/// u mod [`SUM_LANES`], the lanes combined by [`lane_tree_sum`].
pub fn exp_shifted_sum_ref(v: &mut [f32], lmax: f32) -> f32 {
    let mut lanes = [0.0f32; SUM_LANES];
    for (u, l) in v.iter_mut().enumerate() {
        let z = *l - lmax;
        // Below EXP_ZERO, e^z rounds to 0 in f32: the skip changes no value.
        *l = if z < EXP_ZERO { 0.0 } else { z.exp() };
        lanes[u % SUM_LANES] += *l;
    }
    lane_tree_sum(&mut lanes)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_shifted_sum_fma(v: &mut [f32], lmax: f32) -> f32 {
    let mut lanes = [0.0f32; SUM_LANES];
    let full = v.len() / LANES * LANES;
    let (head, tail) = v.split_at_mut(full);
    for (blk, c) in head.chunks_exact_mut(LANES).enumerate() {
        let mut z = [0.0f32; LANES];
        let mut live = false;
        for j in 0..LANES {
            z[j] = c[j] - lmax;
            // NaN counts as live (its exp is NaN, as in the reference).
            live |= z[j] >= EXP_ZERO || z[j].is_nan();
        }
        if !live {
            c.fill(0.0);
            continue;
        }
        let e = exp_lanes(&z);
        let o = blk * LANES % SUM_LANES;
        c.copy_from_slice(&e);
        for j in 0..LANES {
            lanes[o + j] += e[j];
        }
    }
    for (u, l) in tail.iter_mut().enumerate() {
        let z = *l - lmax;
        *l = if z < EXP_ZERO { 0.0 } else { z.exp() };
        lanes[(full + u) % SUM_LANES] += *l;
    }
    lane_tree_sum(&mut lanes)
}

// glibc's `expf` (sysdeps/ieee754/flt-32/e_expf.c, glibc ≥ 2.27, as compiled into its FMA
// variant `__expf_fma`): e^x = 2^(k/32) · 2^(r/32), k = round(32 x / ln 2), a cubic in r, in
// double precision, rounded once to f32. Constants as the library holds them.
/// 32/ln 2 (the bits of the f64; the constants are bit patterns).
const EXP_INV_LN2_N: u64 = 0x40471547652b82fe;
/// 1.5 · 2^52: adding it rounds to an integer.
const EXP_SHIFT: u64 = 0x4338000000000000;
const EXP_C0: u64 = 0x3ebc6af84b912394;
const EXP_C1: u64 = 0x3f2ebfce50fac4f3;
const EXP_C2: u64 = 0x3f962e42ff0c52d6;
/// 2^(i/32) with i·2^47 taken off the bits (added back with k).
const EXP_T: [u64; 32] = [
    0x3ff0000000000000,
    0x3fefd9b0d3158574,
    0x3fefb5586cf9890f,
    0x3fef9301d0125b51,
    0x3fef72b83c7d517b,
    0x3fef54873168b9aa,
    0x3fef387a6e756238,
    0x3fef1e9df51fdee1,
    0x3fef06fe0a31b715,
    0x3feef1a7373aa9cb,
    0x3feedea64c123422,
    0x3feece086061892d,
    0x3feebfdad5362a27,
    0x3feeb42b569d4f82,
    0x3feeab07dd485429,
    0x3feea47eb03a5585,
    0x3feea09e667f3bcd,
    0x3fee9f75e8ec5f74,
    0x3feea11473eb0187,
    0x3feea589994cce13,
    0x3feeace5422aa0db,
    0x3feeb737b0cdc5e5,
    0x3feec49182a3f090,
    0x3feed503b23e255d,
    0x3feee89f995ad3ad,
    0x3feeff76f2fb5e47,
    0x3fef199bdd85529c,
    0x3fef3720dcef9069,
    0x3fef5818dcfba487,
    0x3fef7c97337b9b5f,
    0x3fefa4afa2a490da,
    0x3fefd0765b6e4540,
];
/// The inputs glibc's main path serves: [log 2^-149, log 2^128) in f32 (below, it
/// underflows through a separate path; above, it overflows).
const EXP_LO: f32 = -103.278_93; // -0x1.9d1d9ep6
const EXP_HI: f32 = 88.722_83; // 0x1.62e42ep6

/// glibc's main path for one input in [`EXP_LO`, `EXP_HI`] (the fused steps where the
/// library's FMA build fuses them).
#[inline(always)]
fn expf_core(x: f32) -> f32 {
    let inv = f64::from_bits(EXP_INV_LN2_N);
    let shift = f64::from_bits(EXP_SHIFT);
    let (c0, c1, c2) = (
        f64::from_bits(EXP_C0),
        f64::from_bits(EXP_C1),
        f64::from_bits(EXP_C2),
    );
    let xd = x as f64;
    let kd = inv.mul_add(xd, shift);
    let ki = kd.to_bits();
    let kd = kd - shift;
    let r = inv.mul_add(xd, -kd);
    let s = f64::from_bits(EXP_T[(ki & 31) as usize].wrapping_add(ki << 47));
    let z = r.mul_add(c0, c1);
    let r2 = r * r;
    let y = r.mul_add(c2, 1.0);
    (z.mul_add(r2, y) * s) as f32
}

/// e^z lane by lane, equal to `f32::exp` bit for bit: glibc's main path, vectorisable, for
/// lanes in range, 0 below [`EXP_ZERO`], and `f32::exp` itself for the rest (a narrow band
/// near underflow, overflow, NaN). Call only with FMA enabled (the fused steps must fuse).
#[inline(always)]
fn exp_lanes(z: &[f32; LANES]) -> [f32; LANES] {
    let mut e = [0.0f32; LANES];
    let mut odd = false;
    for j in 0..LANES {
        let x = z[j];
        let inr = (EXP_LO..=EXP_HI).contains(&x);
        odd |= !inr & (x >= EXP_ZERO || x.is_nan());
        let v = expf_core(if inr { x } else { 0.0 });
        e[j] = if inr { v } else { 0.0 };
    }
    if odd {
        for j in 0..LANES {
            let x = z[j];
            if !(EXP_LO..=EXP_HI).contains(&x) && (x >= EXP_ZERO || x.is_nan()) {
                e[j] = x.exp();
            }
        }
    }
    e
}

/// e^z of each lane, equal to `f32::exp` bit for bit: vectorised where the CPU has AVX2 and
/// FMA and the C library's `expf` is glibc's (checked once, [`fast_exp_available`]), else
/// `f32::exp` lane by lane.
pub fn exp_block(z: &[f32; LANES]) -> [f32; LANES] {
    #[cfg(target_arch = "x86_64")]
    if fast_exp_available() {
        // SAFETY: the CPU has AVX2 and FMA.
        return unsafe { exp_block_fma(z) };
    }
    z.map(f32::exp)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn exp_block_fma(z: &[f32; LANES]) -> [f32; LANES] {
    exp_lanes(z)
}

/// Whether the vectorised exp is in use: the CPU has AVX2 and FMA, and `exp_lanes` equals
/// this process's `f32::exp` on a spread of inputs over the whole range (about 200,000 values
/// and the edges). Decided once; afterwards one atomic load.
pub fn fast_exp_available() -> bool {
    use std::sync::atomic::{AtomicU8, Ordering};
    static STATE: AtomicU8 = AtomicU8::new(0);
    match STATE.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => {
            let ok = fast_exp_self_check();
            STATE.store(if ok { 1 } else { 2 }, Ordering::Relaxed);
            ok
        }
    }
}

fn fast_exp_self_check() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            return false;
        }
        let mut z = [0.0f32; LANES];
        let mut n = 0;
        let mut ok = true;
        let mut check = |v: f32, z: &mut [f32; LANES], n: &mut usize| {
            z[*n] = v;
            *n += 1;
            if *n == LANES {
                // SAFETY: AVX2 and FMA were detected above.
                let e = unsafe { exp_block_fma(z) };
                ok &= e
                    .iter()
                    .zip(z.iter())
                    .all(|(a, b)| a.to_bits() == b.exp().to_bits());
                *n = 0;
            }
        };
        // Every 2^12-th f32 between −110 and 89 (both signs of the bit patterns), and the
        // edges of the main path.
        for bits in (0u32..0x42b4_0000).step_by(1 << 12) {
            check(f32::from_bits(bits), &mut z, &mut n);
            let neg = f32::from_bits(bits | 0x8000_0000);
            if neg > -110.0 {
                check(neg, &mut z, &mut n);
            }
        }
        for v in [EXP_LO, EXP_HI, EXP_ZERO, -0.0, 0.0, -1e-30, -88.0, -87.5] {
            check(v, &mut z, &mut n);
        }
        while n != 0 {
            check(-1.0, &mut z, &mut n);
        }
        ok
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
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
