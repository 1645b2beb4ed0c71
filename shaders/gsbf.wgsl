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
// go through workgroup memory in the fixed lane order of src/gsbf.rs `SUM_LANES`.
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

// y = Σ_k w_k b_k from the basis at scratch[basis..] (src/gsbf.rs `output_from_basis`):
// each owner adds every one of its units' terms to its lanes (a cut unit's is ±0, as on the
// CPU), then every invocation forms the same lane tree.
fn gsbf_output(s: Shape, off: u32, count: u32, basis: u32) -> array<f32, MAX_ACT> {
    // The previous sum's lanes have been read by everyone.
    workgroupBarrier();
    for (var l = lid; l < SUM_LANES; l += WG) {
        for (var j = 0u; j < s.n_out; j++) {
            wg_y[j * SUM_LANES + l] = 0.0;
        }
    }
    let w0 = off + weights_offset(s);
    for (var u = lid; u < count; u += WG) {
        let b = scratch[basis + u];
        let lane = u % SUM_LANES;
        for (var j = 0u; j < s.n_out; j++) {
            wg_y[j * SUM_LANES + lane] += nets[w0 + j * s.capacity + u] * b;
        }
    }
    workgroupBarrier();
    var y: array<f32, MAX_ACT>;
    for (var j = 0u; j < s.n_out; j++) {
        var p: array<f32, 64>;
        for (var l = 0u; l < SUM_LANES; l++) {
            p[l] = wg_y[j * SUM_LANES + l];
        }
        y[j] = lane_tree_sum(&p);
    }
    return y;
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
        let e = exp(scratch[basis + u] - lmax);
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
        let e = exp(scratch[basis + u] - lmax);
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

// gsbf_lms by one invocation alone, for every unit (basis in the scratch).
fn gsbf_lms_alone(s: Shape, off: u32, count: u32, basis: u32, err: array<f32, MAX_ACT>, eta: f32) {
    let w0 = off + weights_offset(s);
    for (var u = 0u; u < count; u++) {
        let b = scratch[basis + u];
        if b != 0.0 {
            for (var j = 0u; j < s.n_out; j++) {
                nets[w0 + j * s.capacity + u] += eta * err[j] * b;
            }
        }
    }
}

// LMS step w_kj += eta · err_j · b_k, with b from scratch[basis..] or, when `basis_in_nets`,
// from nets[basis..] (a critic's eligibility trace).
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
        if b != 0.0 {
            for (var j = 0u; j < s.n_out; j++) {
                nets[w0 + j * s.capacity + u] += eta * err[j] * b;
            }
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
