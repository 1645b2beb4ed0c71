// Gaussian softmax basis function networks over the flat `nets` buffer. Mirrors src/gsbf.rs.
//
// A network is the region [centres: dim × K_max | mu: dim × K_max | weights: n_out × K_max]
// starting at word `off` of `nets`, input-major: input i of unit u at i · K_max + u of its
// part (output j's weight at j · K_max + u), so neighbouring invocations, which own
// neighbouring units, read neighbouring words. Its active count lives in the learner's Counters.
// Basis values are written to `scratch` at word `basis` (the caller's region).
//
// A workgroup of WG invocations serves one learner. Unit u belongs to invocation u mod WG:
// only its owner reads or writes the unit's log-activation and basis value (scratch), its
// weights, centre and widths (nets) and its trace entry, so per-unit work needs no
// synchronisation. Every invocation calls these functions with the same arguments (they are
// uniform over the workgroup), and all of them return the same results: the sums over units
// go through workgroup memory in the fixed lane order of src/gsbf.rs `SUM_LANES`. The softmax's
// exp is `exp_fast`, the CPU's own f32 exp, operation for operation.
//
// A fixed grid (`grid_evaluate`, src/gsbf.rs `evaluate_grid`) is evaluated as a product of 1-D
// softmaxes: each input's kept entries (those at or above the cut-off) go to workgroup memory,
// and the invocations share the kept products (product c belongs to invocation c mod WG); the
// outputs, the actor's LMS and the trace's new terms touch the kept products' units only.
// Prepended at load time: rng.wgsl, robot.wgsl, buffers.wgsl.

// Invocations per learner (the workgroup size); a divisor of SUM_LANES. Set per adapter by
// the host (src/population/gpu.rs).
override WG: u32 = 64u;

// This invocation's index in its workgroup (set by the entry point).
var<private> lid: u32;

// Lanes of a sum over units (src/gsbf.rs `SUM_LANES`): unit u adds to lane u mod 64 in unit
// order from +0, and the lanes are combined by the pairwise tree of `lane_tree_sum`. Lane l
// is owned by invocation l mod WG, the owner of its units.
const SUM_LANES: u32 = 64u;

// Per-invocation maxima of the log-activations.
var<workgroup> wg_max: array<f32, 64>;
// Lanes of the softmax denominator.
var<workgroup> wg_sum: array<f32, 64>;
// Lanes of the outputs: output j in [64 j, 64 j + 64).
var<workgroup> wg_y: array<f32, 256>;

const BASIS_CUTOFF: f32 = 0.001;
// std::f32::consts::TAU and 1.0 / TAU as Rust rounds them.
const TAU_F32: f32 = 6.2831855;
const INV_TAU_F32: f32 = 0.15915494;

struct Shape {
    dim: u32,
    n_out: u32,
    capacity: u32,
    periodic: u32,
}

fn shape_len(s: Shape) -> u32 {
    return s.capacity * (2u * s.dim + s.n_out);
}

fn mu_offset(s: Shape) -> u32 {
    return s.capacity * s.dim;
}

fn weights_offset(s: Shape) -> u32 {
    return 2u * s.capacity * s.dim;
}

// x_i − c_i, taken modulo 2π into [−π, π] when bit i of `periodic` is set.
fn angle_diff(x: f32, c: f32, i: u32, periodic: u32) -> f32 {
    let d = x - c;
    if (periodic & (1u << i)) != 0u {
        return d - TAU_F32 * round_half_away(d * INV_TAU_F32);
    }
    return d;
}

// log a_k(x) = −½ Σ_i (μ_i (x_i − c_i))² for unit u.
fn log_activation(s: Shape, off: u32, u: u32, x: array<f32, MAX_DIM>) -> f32 {
    let c0 = off + u;
    let m0 = off + mu_offset(s) + u;
    var acc = 0.0;
    for (var i = 0u; i < s.dim; i++) {
        let z = nets[m0 + i * s.capacity] * angle_diff(x[i], nets[c0 + i * s.capacity], i, s.periodic);
        acc += z * z;
    }
    return -0.5 * acc;
}

// The allocation rule (docs/model.md §4.3).
fn allocation_wanted(error: f32, max_activation: f32, e_max: f32, a_min: f32) -> bool {
    return error > e_max && max_activation < a_min;
}

struct Evaluation {
    y: array<f32, MAX_ACT>,
    // The raw max_k a_k(x) (0 for a network with no units).
    max_activation: f32,
}

// src/gsbf.rs `lane_tree_sum`: p[l] += p[l + w] for w = 32, 16, …, 1; returns p[0].
fn lane_tree_sum(p: ptr<function, array<f32, 64>>) -> f32 {
    for (var w = SUM_LANES / 2u; w > 0u; w = w / 2u) {
        for (var l = 0u; l < w; l++) {
            (*p)[l] = (*p)[l] + (*p)[l + w];
        }
    }
    return (*p)[0];
}

// −∞ (a literal would not be a valid constant).
fn neg_inf() -> f32 {
    return bitcast<f32>(0xff800000u);
}

// src/gsbf.rs `exp_fast`, constant for constant (checked by src/population/gpu_layout.rs):
// 0 below ln 2^-126, +∞ above ln(f32::MAX); z = n ln 2 + r, n = round(z log2 e) by the
// 1.5 · 2^23 shift, r by Cody–Waite in two fused steps, e^r by the degree-7 polynomial in
// fused steps, scaled by 2^n through the exponent bits.
const EXP_FAST_MIN: f32 = -87.33655;
const EXP_FAST_MAX: f32 = 88.72283;
const EXP_LOG2_E: f32 = 1.44269504088896340736;
const EXP_ROUND_SHIFT: f32 = 12582912.0;
const EXP_LN2_HI: f32 = 0.6933594;
const EXP_LN2_LO: f32 = -2.1219444e-4;
const EXP_P0: f32 = 1.9875691e-4;
const EXP_P1: f32 = 1.3981999e-3;
const EXP_P2: f32 = 8.333452e-3;
const EXP_P3: f32 = 4.1665796e-2;
const EXP_P4: f32 = 1.6666665e-1;
const EXP_P5: f32 = 0.5;

// x unchanged, through an integer OR with the host's zero (`tc.zero`): no compiler can fuse
// the operation that made x with the one that uses it, or reassociate across it. WGSL cannot
// ask for exact arithmetic, and lavapipe's compiler rewrites float expressions where it sees
// a gain ((a + b) − a becomes b); `exp_fast` and `fma_exact` must round as the CPU's do.
fn exact(x: f32) -> f32 {
    return bitcast<f32>(bitcast<u32>(x) | tc.zero);
}

// Whether `fma` rounds twice on this adapter (lavapipe computes it as a product and a sum),
// so that `fma_exact` emulates it: set by the host, which tries the adapter's fma
// (src/gpu/mod.rs `GpuContext::fma_rounds_once`).
override SOFT_FMA: bool = false;

// (s, e): s = a + b rounded, e its rounding error exactly (Knuth's TwoSum).
fn two_sum(a: f32, b: f32) -> vec2<f32> {
    let s = exact(a + b);
    let bb = exact(s - a);
    let ab = exact(s - bb);
    return vec2<f32>(s, exact(exact(a - ab) + exact(b - bb)));
}

// a = h + l with h of 12 significant bits (Veltkamp's split).
fn split_f32(a: f32) -> vec2<f32> {
    let t = exact(4097.0 * a);
    let h = exact(t - exact(t - a));
    return vec2<f32>(h, exact(a - h));
}

// (p, e): p = a · b rounded, e its rounding error exactly (Dekker's product; no overflow or
// underflow).
fn two_prod(a: f32, b: f32) -> vec2<f32> {
    let p = exact(a * b);
    let x = split_f32(a);
    let y = split_f32(b);
    var e = exact(exact(x.x * y.x) - p);
    e = exact(e + exact(x.x * y.y));
    e = exact(e + exact(x.y * y.x));
    e = exact(e + exact(x.y * y.y));
    return vec2<f32>(p, e);
}

// a + b rounded to odd: the sum if exact, else whichever of its two neighbouring floats has
// an odd last bit.
fn add_odd(a: f32, b: f32) -> f32 {
    let s = two_sum(a, b);
    let bits = bitcast<u32>(s.x);
    if s.y == 0.0 || (bits & 1u) != 0u {
        return s.x;
    }
    let away = (bits >> 31u) == (bitcast<u32>(s.y) >> 31u);
    return bitcast<f32>(select(bits - 1u, bits + 1u, away));
}

// a · b + c rounded once, as the CPU's `mul_add`: the adapter's fma, or where that rounds
// twice (`SOFT_FMA`) Boldo and Melquiond's emulation: the exact product as p + e, c + p as
// s + t, then s + (t + e rounded to odd) rounded to nearest, which is correctly rounded
// (IEEE Trans. Computers 57(4), 2008). Exact for the operands of `exp_fast` (no overflow or
// underflow of the products).
fn fma_exact(a: f32, b: f32, c: f32) -> f32 {
    if !SOFT_FMA {
        return fma(a, b, c);
    }
    let u = two_prod(a, b);
    let t = two_sum(c, u.x);
    return exact(t.x + add_odd(t.y, u.y));
}

fn exp_fast(z: f32) -> f32 {
    // NaN passes through (min and max need not propagate it).
    if (bitcast<u32>(z) & 0x7fffffffu) > 0x7f800000u {
        return z;
    }
    if z < EXP_FAST_MIN {
        return 0.0;
    }
    if z > EXP_FAST_MAX {
        return bitcast<f32>(0x7f800000u);
    }
    let t = exact(fma_exact(z, EXP_LOG2_E, EXP_ROUND_SHIFT));
    // n = t − 1.5 · 2^23, exactly, through the bits.
    let ni = bitcast<i32>(t) - bitcast<i32>(EXP_ROUND_SHIFT);
    let n = f32(ni);
    var r = exact(fma_exact(n, -EXP_LN2_HI, z));
    r = exact(fma_exact(n, -EXP_LN2_LO, r));
    var p = EXP_P0;
    p = exact(fma_exact(p, r, EXP_P1));
    p = exact(fma_exact(p, r, EXP_P2));
    p = exact(fma_exact(p, r, EXP_P3));
    p = exact(fma_exact(p, r, EXP_P4));
    p = exact(fma_exact(p, r, EXP_P5));
    let e = exact(exact(fma_exact(p, exact(r * r), r)) + 1.0);
    // n ∈ [−126, 128]: 2^n as exponent bits, 2^128 as 2^127 · 2.
    let scale = bitcast<f32>(u32(min(ni, 127) + 127) << 23u);
    return exact(e * scale) * select(1.0, 2.0, ni > 127);
}

// Clear this invocation's lanes of the `n_out` output sums (after everyone has read the last
// sum's lanes: the caller's barrier).
fn lanes_clear(n_out: u32) {
    for (var l = lid; l < SUM_LANES; l += WG) {
        for (var j = 0u; j < n_out; j++) {
            wg_y[j * SUM_LANES + l] = 0.0;
        }
    }
}

// The `n_out` output sums from their lanes, by the same tree in every invocation.
fn lanes_total(n_out: u32) -> array<f32, MAX_ACT> {
    workgroupBarrier();
    var y: array<f32, MAX_ACT>;
    for (var j = 0u; j < n_out; j++) {
        var p: array<f32, 64>;
        for (var l = 0u; l < SUM_LANES; l++) {
            p[l] = wg_y[j * SUM_LANES + l];
        }
        y[j] = lane_tree_sum(&p);
    }
    return y;
}

// y = Σ_k w_k b_k from the basis at scratch[basis..] (src/gsbf.rs `output_from_basis`):
// each owner adds every one of its units' terms to its lanes (a cut unit's is ±0, as on the
// CPU), then every invocation forms the same lane tree.
fn gsbf_output(s: Shape, off: u32, count: u32, basis: u32) -> array<f32, MAX_ACT> {
    // The previous sum's lanes have been read by everyone.
    workgroupBarrier();
    lanes_clear(s.n_out);
    let w0 = off + weights_offset(s);
    for (var u = lid; u < count; u += WG) {
        let b = scratch[basis + u];
        let lane = u % SUM_LANES;
        for (var j = 0u; j < s.n_out; j++) {
            wg_y[j * SUM_LANES + lane] += nets[w0 + j * s.capacity + u] * b;
        }
    }
    return lanes_total(s.n_out);
}

// b_k(x) into scratch[basis..basis + count], y(x), and max_k a_k(x); max-shifted softmax.
fn gsbf_evaluate(s: Shape, off: u32, count: u32, x: array<f32, MAX_DIM>, basis: u32) -> Evaluation {
    var out: Evaluation;
    if count == 0u {
        return out;
    }
    var lmax = neg_inf();
    for (var u = lid; u < count; u += WG) {
        let l = log_activation(s, off, u, x);
        scratch[basis + u] = l;
        lmax = max(lmax, l);
    }
    // The previous sum's lanes have been read by everyone.
    workgroupBarrier();
    wg_max[lid] = lmax;
    for (var l = lid; l < SUM_LANES; l += WG) {
        wg_sum[l] = 0.0;
    }
    workgroupBarrier();
    // The maximum is exact in any order.
    lmax = wg_max[0];
    for (var t = 1u; t < WG; t++) {
        lmax = max(lmax, wg_max[t]);
    }
    for (var u = lid; u < count; u += WG) {
        let e = exp_fast(scratch[basis + u] - lmax);
        scratch[basis + u] = e;
        wg_sum[u % SUM_LANES] += e;
    }
    workgroupBarrier();
    var p: array<f32, 64>;
    for (var l = 0u; l < SUM_LANES; l++) {
        p[l] = wg_sum[l];
    }
    let inv = 1.0 / lane_tree_sum(&p);
    for (var u = lid; u < count; u += WG) {
        let v = scratch[basis + u] * inv;
        scratch[basis + u] = select(v, 0.0, v < BASIS_CUTOFF);
    }
    out.y = gsbf_output(s, off, count, basis);
    // The built-in exp, as the CPU's f32::exp here: the allocation test alone reads it.
    out.max_activation = exp(lmax);
    return out;
}

// gsbf_evaluate by one invocation alone (unit order within each lane, the same lanes and
// tree): for work one invocation does while the others wait, such as self-imitation.
fn gsbf_evaluate_alone(s: Shape, off: u32, count: u32, x: array<f32, MAX_DIM>, basis: u32) -> Evaluation {
    var out: Evaluation;
    if count == 0u {
        return out;
    }
    var lmax = neg_inf();
    for (var u = 0u; u < count; u++) {
        let l = log_activation(s, off, u, x);
        scratch[basis + u] = l;
        lmax = max(lmax, l);
    }
    var lanes: array<f32, 64>;
    for (var u = 0u; u < count; u++) {
        let e = exp_fast(scratch[basis + u] - lmax);
        scratch[basis + u] = e;
        lanes[u % SUM_LANES] += e;
    }
    let inv = 1.0 / lane_tree_sum(&lanes);
    for (var u = 0u; u < count; u++) {
        let v = scratch[basis + u] * inv;
        scratch[basis + u] = select(v, 0.0, v < BASIS_CUTOFF);
    }
    let w0 = off + weights_offset(s);
    for (var j = 0u; j < s.n_out; j++) {
        var ly: array<f32, 64>;
        for (var u = 0u; u < count; u++) {
            ly[u % SUM_LANES] += nets[w0 + j * s.capacity + u] * scratch[basis + u];
        }
        out.y[j] = lane_tree_sum(&ly);
    }
    out.max_activation = exp(lmax);
    return out;
}

// gsbf_lms by one invocation alone, for every unit (basis in the scratch), b = 0 included.
fn gsbf_lms_alone(s: Shape, off: u32, count: u32, basis: u32, err: array<f32, MAX_ACT>, eta: f32) {
    let w0 = off + weights_offset(s);
    for (var u = 0u; u < count; u++) {
        let b = scratch[basis + u];
        for (var j = 0u; j < s.n_out; j++) {
            nets[w0 + j * s.capacity + u] += eta * err[j] * b;
        }
    }
}

// LMS step w_kj += eta · err_j · b_k, with b from scratch[basis..] or, when `basis_in_nets`,
// from nets[basis..] (a critic's eligibility trace). Every unit's term is added, b = 0 ones
// included, as on the CPU (they leave a finite weight unchanged, but not an infinite one).
fn gsbf_lms(s: Shape, off: u32, count: u32, basis: u32, basis_in_nets: bool,
            err: array<f32, MAX_ACT>, eta: f32) {
    let w0 = off + weights_offset(s);
    for (var u = lid; u < count; u += WG) {
        var b: f32;
        if basis_in_nets {
            b = nets[basis + u];
        } else {
            b = scratch[basis + u];
        }
        for (var j = 0u; j < s.n_out; j++) {
            nets[w0 + j * s.capacity + u] += eta * err[j] * b;
        }
    }
}

// Write unit `count` (centre x, inverse widths mu, weights w); its owner writes it. False,
// changing nothing, at capacity; the caller increments its count on true.
fn gsbf_add_unit(s: Shape, off: u32, count: u32, x: array<f32, MAX_DIM>,
                 mu: array<f32, MAX_DIM>, w: array<f32, MAX_ACT>) -> bool {
    if count >= s.capacity {
        return false;
    }
    if count % WG != lid {
        return true;
    }
    let m0 = off + mu_offset(s);
    let w0 = off + weights_offset(s);
    for (var i = 0u; i < s.dim; i++) {
        nets[off + i * s.capacity + count] = x[i];
        nets[m0 + i * s.capacity + count] = mu[i];
    }
    for (var j = 0u; j < s.n_out; j++) {
        nets[w0 + j * s.capacity + count] = w[j];
    }
    return true;
}

// Centre and shape learning (src/gsbf.rs `GsbfMut::learn_shape`, same order of operations),
// for the basis scratch[basis..] and output y evaluated at x:
//   Δc_ki = η_c Σ_j err_j b_k (w_kj − y_j) μ_ki² (x_i − c_ki), |Δc_ki| ≤ 1/μ_ki;
//   Δμ_ki = −η_M Σ_j err_j b_k (w_kj − y_j) μ_ki (x_i − c_ki)², μ_ki never below half.
fn gsbf_learn_shape(s: Shape, off: u32, count: u32, x: array<f32, MAX_DIM>, basis: u32,
                    y: array<f32, MAX_ACT>, err: array<f32, MAX_ACT>, eta_c: f32, eta_m: f32) {
    let m0 = off + mu_offset(s);
    let w0 = off + weights_offset(s);
    for (var u = lid; u < count; u += WG) {
        let b = scratch[basis + u];
        if b == 0.0 {
            continue;
        }
        var g = 0.0;
        for (var j = 0u; j < s.n_out; j++) {
            g += err[j] * (nets[w0 + j * s.capacity + u] - y[j]);
        }
        let gb = g * b;
        for (var i = 0u; i < s.dim; i++) {
            let co = off + i * s.capacity + u;
            let mo = m0 + i * s.capacity + u;
            let dx = angle_diff(x[i], nets[co], i, s.periodic);
            let m = nets[mo];
            // dx multiplies first, as in the Rust (a zero dx gives a zero step).
            let r = 1.0 / m;
            let dc = min(max(eta_c * gb * dx * m * m, -r), r);
            nets[co] += dc;
            let dm = -eta_m * gb * dx * dx * m;
            nets[mo] = max(m + dm, 0.5 * m);
        }
    }
}

// ---- Fixed grids: the separable evaluation (src/gsbf.rs `evaluate_grid`) ----
//
// A network filled by `gsbf_fill_grid` with n_i units along input i (input 0 slowest) has
// log a_k = Σ_i l_i(j_i), so its softmax is the product of 1-D softmaxes β_i(j). Every factor
// is ≤ 1, so a product at or above the cut-off needs every factor there: per input only those
// entries are kept (in workgroup memory, one of two slots: 0 the critic's, 1 the actor's, so
// that the actor's kept entries at x_k survive the critic's evaluation at x_{k+1}), and the
// kept products, M = Π_i (kept entries of input i), are shared by the invocations: product c
// (input d − 1 turning fastest, as the CPU's odometer) belongs to invocation c mod WG and adds
// its output terms to lane c mod 64. A product below the cut-off is a unit the CPU cuts to 0.

// src/gsbf.rs GRID_MAX_DIM and GRID_MAX_AXIS.
const GRID_MAX_DIM: u32 = 8u;
const GRID_MAX_AXIS: u32 = 64u;
// Words of one slot's kept entries: GRID_MAX_AXIS per input.
const GRID_SLOT: u32 = 512u;

// Per slot and input, the kept entries: unit offset j · stride_i and β_i(j), in j order.
var<workgroup> wg_kept_off: array<u32, 1024>;
var<workgroup> wg_kept_b: array<f32, 1024>;
// Per slot and input: the kept entries' count and the 1-D maximum of the log-activations.
var<workgroup> wg_kept_n: array<u32, 16>;
var<workgroup> wg_axis_max: array<f32, 16>;

// Units of the grid n (its first s.dim counts).
fn grid_units(s: Shape, n: array<u32, MAX_DIM>) -> u32 {
    var k = 1u;
    for (var i = 0u; i < s.dim; i++) {
        k *= n[i];
    }
    return k;
}

// Unit strides of the grid's inputs: input 0 varies slowest (src/gsbf.rs `fill_grid`).
fn grid_strides(s: Shape, n: array<u32, MAX_DIM>) -> array<u32, MAX_DIM> {
    var st: array<u32, MAX_DIM>;
    var k = 1u;
    for (var t = 0u; t < s.dim; t++) {
        let i = s.dim - 1u - t;
        st[i] = k;
        k *= n[i];
    }
    return st;
}

// Input i's 1-D softmax over its n_i grid entries (unit j · stride), its kept entries into
// `slot`: the operations of `evaluate_grid` in its order (l_j, their maximum, e^(l_j − max)
// summed in j order from 0, β = e · (1 / sum), kept at or above the cut-off).
fn grid_axis(s: Shape, off: u32, x: f32, i: u32, n_i: u32, stride: u32, slot: u32) {
    let base = slot * GRID_SLOT + i * GRID_MAX_AXIS;
    let c0 = off + i * s.capacity;
    let m0 = off + mu_offset(s) + i * s.capacity;
    var lmax = neg_inf();
    for (var j = 0u; j < n_i; j++) {
        let u = j * stride;
        let z = nets[m0 + u] * angle_diff(x, nets[c0 + u], i, s.periodic);
        let l = -0.5 * z * z;
        wg_kept_b[base + j] = l;
        lmax = max(lmax, l);
    }
    var sum = 0.0;
    for (var j = 0u; j < n_i; j++) {
        let e = exp_fast(wg_kept_b[base + j] - lmax);
        wg_kept_b[base + j] = e;
        sum += e;
    }
    let inv = 1.0 / sum;
    // Compacted in place: entry m ≤ j is written after entry j was read.
    var m = 0u;
    for (var j = 0u; j < n_i; j++) {
        let b = wg_kept_b[base + j] * inv;
        if b >= BASIS_CUTOFF {
            wg_kept_b[base + m] = b;
            wg_kept_off[base + m] = j * stride;
            m += 1u;
        }
    }
    wg_kept_n[slot * GRID_MAX_DIM + i] = m;
    wg_axis_max[slot * GRID_MAX_DIM + i] = lmax;
}

// The kept products of `slot`.
fn grid_products(s: Shape, slot: u32) -> u32 {
    var m = 1u;
    for (var i = 0u; i < s.dim; i++) {
        m *= wg_kept_n[slot * GRID_MAX_DIM + i];
    }
    return m;
}

// One kept product: its unit and its basis value (0 below the cut-off, or NaN).
struct GridTerm {
    u: u32,
    b: f32,
}

// A walk over the kept products of a slot, product c (input d − 1 turning fastest, as the
// CPU's odometer) as its digits, and the digits of the walk's step, so that going on needs
// no division: each digit adds its step's and the carry, once reduced (the first digit is
// left unreduced: a walk past the last product ends there).
struct GridWalk {
    pos: array<u32, MAX_DIM>,
    step: array<u32, MAX_DIM>,
}

// The digits of c in the kept counts of `slot`, the first one unreduced.
fn grid_digits(s: Shape, slot: u32, c: u32) -> array<u32, MAX_DIM> {
    var pos: array<u32, MAX_DIM>;
    var r = c;
    for (var t = 0u; t + 1u < s.dim; t++) {
        let i = s.dim - 1u - t;
        let kn = wg_kept_n[slot * GRID_MAX_DIM + i];
        pos[i] = r % kn;
        r = r / kn;
    }
    pos[0] = r;
    return pos;
}

// A walk from product `first` in steps of `step`.
fn grid_walk(s: Shape, slot: u32, first: u32, step: u32) -> GridWalk {
    return GridWalk(grid_digits(s, slot, first), grid_digits(s, slot, step));
}

fn grid_advance(s: Shape, slot: u32, w: ptr<function, GridWalk>) {
    var carry = 0u;
    for (var t = 0u; t + 1u < s.dim; t++) {
        let i = s.dim - 1u - t;
        let kn = wg_kept_n[slot * GRID_MAX_DIM + i];
        let v = (*w).pos[i] + (*w).step[i] + carry;
        carry = select(0u, 1u, v >= kn);
        (*w).pos[i] = v - carry * kn;
    }
    (*w).pos[0] += (*w).step[0] + carry;
}

// The walk's current product: b = 1 · β_0 · β_1 · …, in input order (`evaluate_grid`).
fn grid_term(s: Shape, slot: u32, w: GridWalk) -> GridTerm {
    var b = 1.0;
    var u = 0u;
    for (var i = 0u; i < s.dim; i++) {
        let o = slot * GRID_SLOT + i * GRID_MAX_AXIS + w.pos[i];
        b *= wg_kept_b[o];
        u += wg_kept_off[o];
    }
    return GridTerm(u, select(0.0, b, b >= BASIS_CUTOFF));
}

// The separable evaluation of a grid network (`count` = Π n_i units) at x: its kept entries
// into `slot`, y(x), and max_k a_k(x) = exp(Σ_i max_j l_i(j)). Writes no basis values: the
// kept entries in `slot` stand for them (`grid_term`) until the slot's next evaluation.
fn grid_evaluate(s: Shape, off: u32, n: array<u32, MAX_DIM>, x: array<f32, MAX_DIM>,
                 slot: u32) -> Evaluation {
    var out: Evaluation;
    let st = grid_strides(s, n);
    // Everyone is done with this slot's last entries and with the last sum's lanes.
    workgroupBarrier();
    for (var i = lid; i < s.dim; i += WG) {
        grid_axis(s, off, x[i], i, n[i], st[i], slot);
    }
    workgroupBarrier();
    var lsum = 0.0;
    for (var i = 0u; i < s.dim; i++) {
        lsum += wg_axis_max[slot * GRID_MAX_DIM + i];
    }
    lanes_clear(s.n_out);
    let w0 = off + weights_offset(s);
    let m = grid_products(s, slot);
    var w = grid_walk(s, slot, lid, WG);
    for (var c = lid; c < m; c += WG) {
        let t = grid_term(s, slot, w);
        grid_advance(s, slot, &w);
        if t.b != 0.0 {
            let lane = c % SUM_LANES;
            for (var j = 0u; j < s.n_out; j++) {
                wg_y[j * SUM_LANES + lane] += nets[w0 + j * s.capacity + t.u] * t.b;
            }
        }
    }
    out.y = lanes_total(s.n_out);
    out.max_activation = exp(lsum);
    return out;
}

// grid_evaluate by one invocation alone (the same entries, lanes and trees), for work one
// invocation does while the others wait (self-imitation).
fn grid_evaluate_alone(s: Shape, off: u32, n: array<u32, MAX_DIM>, x: array<f32, MAX_DIM>,
                       slot: u32) -> Evaluation {
    var out: Evaluation;
    let st = grid_strides(s, n);
    var lsum = 0.0;
    for (var i = 0u; i < s.dim; i++) {
        grid_axis(s, off, x[i], i, n[i], st[i], slot);
        lsum += wg_axis_max[slot * GRID_MAX_DIM + i];
    }
    let w0 = off + weights_offset(s);
    let m = grid_products(s, slot);
    for (var j = 0u; j < s.n_out; j++) {
        var ly: array<f32, 64>;
        var w = grid_walk(s, slot, 0u, 1u);
        for (var c = 0u; c < m; c++) {
            let t = grid_term(s, slot, w);
            grid_advance(s, slot, &w);
            if t.b != 0.0 {
                ly[c % SUM_LANES] += nets[w0 + j * s.capacity + t.u] * t.b;
            }
        }
        out.y[j] = lane_tree_sum(&ly);
    }
    out.max_activation = exp(lsum);
    return out;
}

// LMS step w_kj += eta · err_j · b_k over the kept products of `slot`: every other unit's
// b is 0, whose term (±0) leaves a finite weight as it is (`grid_lms_alone`: one invocation).
fn grid_lms(s: Shape, off: u32, slot: u32, err: array<f32, MAX_ACT>, eta: f32) {
    let w0 = off + weights_offset(s);
    let m = grid_products(s, slot);
    var w = grid_walk(s, slot, lid, WG);
    for (var c = lid; c < m; c += WG) {
        let t = grid_term(s, slot, w);
        grid_advance(s, slot, &w);
        if t.b != 0.0 {
            for (var j = 0u; j < s.n_out; j++) {
                nets[w0 + j * s.capacity + t.u] += eta * err[j] * t.b;
            }
        }
    }
}

fn grid_lms_alone(s: Shape, off: u32, slot: u32, err: array<f32, MAX_ACT>, eta: f32) {
    let w0 = off + weights_offset(s);
    let m = grid_products(s, slot);
    var w = grid_walk(s, slot, 0u, 1u);
    for (var c = 0u; c < m; c++) {
        let t = grid_term(s, slot, w);
        grid_advance(s, slot, &w);
        if t.b != 0.0 {
            for (var j = 0u; j < s.n_out; j++) {
                nets[w0 + j * s.capacity + t.u] += eta * err[j] * t.b;
            }
        }
    }
}

// nets[at + u] = nets[at + u] + scale · b_u over the kept products of `slot` (the new terms
// of a trace whose decay, or zeroing, has already been written and made visible).
fn grid_scatter_add(s: Shape, at: u32, slot: u32, scale: f32) {
    let m = grid_products(s, slot);
    var w = grid_walk(s, slot, lid, WG);
    for (var c = lid; c < m; c += WG) {
        let t = grid_term(s, slot, w);
        grid_advance(s, slot, &w);
        if t.b != 0.0 {
            nets[at + t.u] = nets[at + t.u] + scale * t.b;
        }
    }
}

// Fill a network with the grid n over [lo, hi] (src/gsbf.rs `fill_grid`, the same f32
// operations): width_i = (hi − lo) / (2 n_i), centres lo + width (2 j + 1), μ = 1 / width,
// output weights w; unit u's owner writes it. Returns the units, or 0 (writing nothing) when
// they exceed the capacity.
fn gsbf_fill_grid(s: Shape, off: u32, n: array<u32, MAX_DIM>, lo: array<f32, MAX_DIM>,
                  hi: array<f32, MAX_DIM>, w: array<f32, MAX_ACT>) -> u32 {
    let total = grid_units(s, n);
    if total > s.capacity {
        return 0u;
    }
    var width: array<f32, MAX_DIM>;
    for (var i = 0u; i < s.dim; i++) {
        width[i] = (hi[i] - lo[i]) / f32(2u * n[i]);
    }
    let m0 = off + mu_offset(s);
    let w0 = off + weights_offset(s);
    for (var u = lid; u < total; u += WG) {
        var r = u;
        for (var t = 0u; t < s.dim; t++) {
            let i = s.dim - 1u - t;
            let j = r % n[i];
            r = r / n[i];
            nets[off + i * s.capacity + u] = lo[i] + width[i] * f32(2u * j + 1u);
            nets[m0 + i * s.capacity + u] = 1.0 / width[i];
        }
        for (var j = 0u; j < s.n_out; j++) {
            nets[w0 + j * s.capacity + u] = w[j];
        }
    }
    return total;
}
