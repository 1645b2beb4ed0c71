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
        let mut sum = 0.0f32;
        for l in basis.iter_mut() {
            let z = *l - lmax;
            // Below EXP_ZERO, e^z rounds to 0 in f32: the skip changes no value.
            *l = if z < EXP_ZERO { 0.0 } else { z.exp() };
            sum += *l;
        }
        let inv = 1.0 / sum;
        for b in basis.iter_mut() {
            let v = *b * inv;
            *b = if v < BASIS_CUTOFF { 0.0 } else { v };
        }
        self.output_from_basis(basis, y);
        lmax.exp()
    }

    /// y = Σ_k w_k b_k from a basis `evaluate` wrote for these units (the weights may have
    /// changed since), summed in unit order. Units cut to b = 0 add an exact 0 (finite weights).
    pub fn output_from_basis(&self, basis: &[f32], y: &mut [f32]) {
        let no = self.shape.n_out;
        let k = self.count;
        let basis = &basis[..k];
        match no {
            1 => {
                let mut y0 = 0.0f32;
                for (&b, &w) in basis.iter().zip(&self.weights[..k]) {
                    y0 += w * b;
                }
                y[0] = y0;
                return;
            }
            2 => {
                let (mut y0, mut y1) = (0.0f32, 0.0f32);
                for (&b, w) in basis.iter().zip(self.weights[..2 * k].chunks_exact(2)) {
                    y0 += w[0] * b;
                    y1 += w[1] * b;
                }
                y[0] = y0;
                y[1] = y1;
                return;
            }
            _ => {}
        }
        y[..no].fill(0.0);
        for (&b, w) in basis.iter().zip(self.weights[..no * k].chunks_exact(no)) {
            for j in 0..no {
                y[j] += w[j] * b;
            }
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
                lmax = lmax.max(l[j]);
            }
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
