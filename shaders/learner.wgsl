// Continuous-time TD actor–critic over the population's buffers. Mirrors src/learner.rs
// (same names, same phases in the same order, centre and shape learning included).
//
// One workgroup steps one learner (gsbf.wgsl: unit u belongs to invocation u mod WG). Every
// invocation keeps its own copy of the learner's counters and of the step's scalars, which
// stay identical (they are computed from the same values), so all control flow is uniform
// over the workgroup. The plant (reset, advance, observation) and every write to the state,
// the counters, the events and the trial's record are done by invocation 0 alone; what the
// others need of it comes through workgroup memory or, after a `storageBarrier`, from the
// state.
// Prepended at load time: rng.wgsl, robot.wgsl, buffers.wgsl, gsbf.wgsl, the tasks, task.wgsl.

// The population's input and action dimensions (`Layout::dim`, `Layout::n_act`), set by the
// host when it builds the pipelines (src/population/gpu.rs), so that the compiler knows the
// trip count of every loop over inputs and actions.
override DIM: u32 = 6u;
override N_ACT: u32 = 2u;

// std::f32::consts::FRAC_2_PI and FRAC_PI_2 as Rust rounds them.
const FRAC_2_PI_F32: f32 = 0.63661975;
const FRAC_PI_2_F32: f32 = 1.5707964;

// learner::status.
const STATUS_RUNNING: u32 = 0u;
const STATUS_SUCCEEDED: u32 = 1u;
const STATUS_BUDGET: u32 = 2u;
const STATUS_DIVERGED: u32 = 3u;

// learner::TrialEnd, in declaration order.
const TRIAL_FAILED: u32 = 0u;
const TRIAL_TIMEOUT: u32 = 1u;
const TRIAL_SUCCEEDED: u32 = 2u;

// Where learner i's slices start in nets, scratch and state.
struct Learner {
    nets: u32,
    scratch: u32,
    state: u32,
}

fn learner_at(i: u32) -> Learner {
    return Learner(i * tc.nets_len, i * tc.scratch_len, i * tc.state_len);
}

fn critic_shape() -> Shape {
    return Shape(DIM, 1u, tc.critic_cap, tc.periodic);
}

fn actor_shape() -> Shape {
    return Shape(DIM, N_ACT, tc.actor_cap, tc.periodic);
}

// Layout::pair_offsets, split in three.
fn critic_offset(l: Learner, pair: u32) -> u32 {
    return l.nets + pair * tc.pair_len;
}

fn trace_offset(l: Learner, pair: u32) -> u32 {
    return critic_offset(l, pair) + tc.critic_len;
}

fn actor_offset(l: Learner, pair: u32) -> u32 {
    return trace_offset(l, pair) + tc.critic_cap;
}

fn obs_offset(l: Learner) -> u32 {
    return l.state + tc.plant_len;
}

fn noise_offset(l: Learner) -> u32 {
    return obs_offset(l) + DIM;
}

fn req_offset(l: Learner, net: u32) -> u32 {
    return noise_offset(l) + N_ACT + net * (DIM + N_ACT);
}

// s(z) = (2/π) atan(π z / 2).
fn squash(z: f32) -> f32 {
    return FRAC_2_PI_F32 * atan(FRAC_PI_2_F32 * z);
}

// The output function of kind `code` (src/learner.rs `squash_with`): 0 atan, 1 tanh, 2 clip.
fn squash_with(code: u32, z: f32) -> f32 {
    if code == 1u {
        return tanh(z);
    }
    if code == 2u {
        return clamp(z, -1.0, 1.0);
    }
    return squash(z);
}

// δ_k = r_k + ((1 − Δt/τ) V_next − V_k)/Δt.
fn td_error(r: f32, v: f32, v_next: f32, dt: f32, tau: f32) -> f32 {
    return r + ((1.0 - dt / tau) * v_next - v) / dt;
}

// σ/σ0 = clip((V1 − V)/(V1 − V0), 0, 1); σ = σ0 times it.
fn exploration_share(v: f32, v0: f32, v1: f32) -> f32 {
    return clamp((v1 - v) / (v1 - v0), 0.0, 1.0);
}

// The actor's δ: clipped at ±max (0 = no clip), times σ/σ0 when scaled (src/learner.rs).
fn actor_delta(delta: f32, share: f32, max_d: f32, scaled: bool) -> f32 {
    var d = delta;
    if max_d > 0.0 {
        d = clamp(delta, -max_d, max_d);
    }
    if scaled {
        d = d * share;
    }
    return d;
}

// n_{k+1} = a n_k + √(1 − a²) ξ.
fn noise_next(n: f32, a: f32, xi: f32) -> f32 {
    return a * n + sqrt(1.0 - a * a) * xi;
}

// f32::is_finite on the bits (a fast-math compiler may fold x == x away).
fn is_finite(x: f32) -> bool {
    return (bitcast<u32>(x) & 0x7f800000u) != 0x7f800000u;
}

fn load_obs(l: Learner) -> array<f32, MAX_DIM> {
    var x: array<f32, MAX_DIM>;
    let o = obs_offset(l);
    for (var i = 0u; i < DIM; i++) {
        x[i] = state_f32(o + i);
    }
    return x;
}

fn store_obs(l: Learner, x: array<f32, MAX_DIM>) {
    if lid != 0u {
        return;
    }
    let o = obs_offset(l);
    for (var i = 0u; i < DIM; i++) {
        set_state_f32(o + i, x[i]);
    }
}

// Ensure the networks of pair p have units: one at the first input they see, or with
// `p.grid` the whole grid, with weight v_init (critic) and 0 (actor).
fn seed_units(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, pair: u32,
              x: array<f32, MAX_DIM>) {
    var zero: array<f32, MAX_ACT>;
    var v_init: array<f32, MAX_ACT>;
    v_init[0] = p.v_init;
    if (*ctr).units[2u * pair] == 0u {
        if p.grid != 0u {
            (*ctr).units[2u * pair] = gsbf_fill_grid(critic_shape(), critic_offset(l, pair),
                                                     p.grid_n, p.grid_lo, p.grid_hi, v_init);
        } else if gsbf_add_unit(critic_shape(), critic_offset(l, pair), 0u, x, p.mu, v_init) {
            (*ctr).units[2u * pair] += 1u;
        }
    }
    if (*ctr).units[2u * pair + 1u] == 0u {
        if p.grid != 0u {
            (*ctr).units[2u * pair + 1u] = gsbf_fill_grid(actor_shape(), actor_offset(l, pair),
                                                          p.grid_n, p.grid_lo, p.grid_hi, zero);
        } else if gsbf_add_unit(actor_shape(), actor_offset(l, pair), 0u, x, p.mu, zero) {
            (*ctr).units[2u * pair + 1u] += 1u;
        }
    }
}

// Whether a network of `count` units is evaluated separably (src/learner.rs `eval`): a grid
// learner without centre and shape learning, whose network holds its whole grid (otherwise
// `evaluate_grid` falls back to the generic evaluation, and so does this kernel).
fn separable(p: LearnerParams, count: u32) -> bool {
    return p.separable != 0u && grid_units(critic_shape(), p.grid_n) == count;
}

// Evaluate a learner's network at x (src/learner.rs `eval`): separably into kept-entry slot
// `slot` (0 for critics, 1 for actors), or generically into scratch[basis..].
fn evaluate_net(p: LearnerParams, s: Shape, off: u32, count: u32, x: array<f32, MAX_DIM>,
                basis: u32, slot: u32) -> Evaluation {
    if separable(p, count) {
        return grid_evaluate(s, off, p.grid_n, x, slot);
    }
    return gsbf_evaluate(s, off, count, x, basis);
}

// Start a critic's trace at e = Δt b(x): all other entries 0.
fn start_trace(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, pair: u32,
               x: array<f32, MAX_DIM>) {
    let kc = tc.critic_cap;
    let basis = l.scratch + kc;
    let count = (*ctr).units[2u * pair];
    let t0 = trace_offset(l, pair);
    if separable(p, count) {
        _ = grid_evaluate(critic_shape(), critic_offset(l, pair), p.grid_n, x, 0u);
        for (var u = lid; u < kc; u += WG) {
            nets[t0 + u] = 0.0;
        }
        // The zeros are written before the kept units' Δt b (by other invocations).
        storageBarrier();
        grid_scatter_add(critic_shape(), t0, 0u, p.dt);
        return;
    }
    _ = gsbf_evaluate(critic_shape(), critic_offset(l, pair), count, x, basis);
    for (var u = lid; u < kc; u += WG) {
        nets[t0 + u] = select(0.0, p.dt * scratch[basis + u], u < count);
    }
}

// Begin the learner's next trial: plant reset, first sub-task, traces and noise restarted.
fn start_trial(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) {
    let seed = (*ctr).seed;
    let trial = (*ctr).trial;
    if lid == 0u {
        task_reset(l.state);
    }
    // The new plant state is seen by every invocation.
    storageBarrier();
    (*ctr).subtask = 0u;
    (*ctr).step = 0u;
    (*ctr).trial_return = 0.0;
    (*ctr).trial_success = 0u;
    (*ctr).trial_started = 1u;
    let x = task_observe(l.state);
    store_obs(l, x);
    for (var pair = 0u; pair < tc.n_pairs; pair++) {
        let t0 = trace_offset(l, pair);
        for (var u = lid; u < tc.critic_cap; u += WG) {
            nets[t0 + u] = 0.0;
        }
    }
    let pair = task_pair_of(l.state, 0u);
    seed_units(l, p, ctr, pair, x);
    start_trace(l, p, ctr, pair, x);
    if lid == 0u {
        let n0 = noise_offset(l);
        for (var j = 0u; j < N_ACT; j++) {
            set_state_f32(n0 + j, normal(seed, trial, 0u, STREAM_ACTOR_NOISE + j));
        }
    }
}

fn request(l: Learner, ctr: ptr<function, Counters>, net: u32, x: array<f32, MAX_DIM>,
           goal: array<f32, MAX_ACT>, n_goal: u32) {
    if (*ctr).request[net] != 0u {
        (*ctr).merged[net] += 1u;
        return;
    }
    (*ctr).request[net] = 1u;
    if lid != 0u {
        return;
    }
    let o = req_offset(l, net);
    for (var i = 0u; i < DIM; i++) {
        set_state_f32(o + i, x[i]);
    }
    for (var j = 0u; j < n_goal; j++) {
        set_state_f32(o + DIM + j, goal[j]);
    }
}

// What one step did (learner::StepInfo, the parts the backend's events need).
struct StepInfo {
    ran: bool,
    trial_ended: bool,
    how: u32,
    success: bool,
    subtask_reached: bool,
}

// The scalars of one step, the same in every invocation (src/learner.rs `StepVars`).
struct StepVars {
    pair: u32,
    subtask: u32,
    x: array<f32, MAX_DIM>,
    noise: array<f32, MAX_ACT>,
    // V(x_k), A(x_k), max_k a_k(x_k) of critic and actor, σ/σ0 and σ.
    v: f32,
    a: array<f32, MAX_ACT>,
    max_c: f32,
    max_a: f32,
    share: f32,
    sigma: f32,
    u: array<f32, MAX_ACT>,
    reward: f32,
    end: u32,
    x_next: array<f32, MAX_DIM>,
    v_next: f32,
    // Set when V(x_{k+1}) was evaluated with this pair's critic: its max activation.
    next_evaluated: bool,
    max_next: f32,
    delta: f32,
    err_a: array<f32, MAX_ACT>,
}

// The plant step's outcome, from invocation 0 to the workgroup.
var<workgroup> wg_reward: f32;
var<workgroup> wg_end: u32;
var<workgroup> wg_success: u32;
var<workgroup> wg_x_next: array<f32, MAX_DIM>;

// Where the cache of b(x_{k+1}) starts in the scratch (src/learner.rs `CACHE_WORDS`).
fn cache_offset(l: Learner) -> u32 {
    return l.scratch + 2u * tc.critic_cap + tc.actor_cap;
}

// 1. V(x_k), A(x_k) with the current weights. The critic's basis is the one the last step
// left for x_{k+1} when that is still valid (src/learner.rs `cached_basis`): the same bits,
// and only the output needs the updated weights.
fn values_at_x(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, sv: ptr<function, StepVars>) {
    let kc = tc.critic_cap;
    let pair = (*sv).pair;
    let c0 = critic_offset(l, pair);
    let a0 = actor_offset(l, pair);
    let basis_c = l.scratch;
    let basis_next = l.scratch + kc;
    let basis_a = l.scratch + 2u * kc;
    let count_c = (*ctr).units[2u * pair];
    let co = cache_offset(l);
    var hit = bitcast<u32>(scratch[co]) == (*ctr).total_steps + 1u
        && bitcast<u32>(scratch[co + 1u]) == pair
        && bitcast<u32>(scratch[co + 2u]) == count_c;
    for (var i = 0u; i < DIM; i++) {
        hit = hit && bitcast<u32>(scratch[co + 4u + i]) == bitcast<u32>((*sv).x[i]);
    }
    if hit {
        for (var u = lid; u < count_c; u += WG) {
            scratch[basis_c + u] = scratch[basis_next + u];
        }
        (*sv).max_c = scratch[co + 3u];
        (*sv).v = gsbf_output(critic_shape(), c0, count_c, basis_c)[0];
    } else {
        let ev_c = evaluate_net(p, critic_shape(), c0, count_c, (*sv).x, basis_c, 0u);
        (*sv).max_c = ev_c.max_activation;
        (*sv).v = ev_c.y[0];
    }
    let ev_a = evaluate_net(p, actor_shape(), a0, (*ctr).units[2u * pair + 1u], (*sv).x,
                            basis_a, 1u);
    (*sv).max_a = ev_a.max_activation;
    (*sv).a = ev_a.y;
    (*sv).share = exploration_share((*sv).v, p.v0, p.v1);
    (*sv).sigma = p.sigma0 * (*sv).share;
    // The trial's record for self-imitation: x_k, the executed pre-squash command, the pair.
    let k_rec = (*ctr).step;
    if lid == 0u && p.imitate > 0.0 && k_rec < tc.traj_steps {
        let o = traj_offset(l) + k_rec * traj_words();
        for (var i = 0u; i < DIM; i++) {
            scratch[o + i] = (*sv).x[i];
        }
        for (var j = 0u; j < N_ACT; j++) {
            scratch[o + DIM + j] = (*sv).a[j] + (*sv).sigma * (*sv).noise[j];
        }
        scratch[o + DIM + N_ACT] = bitcast<f32>(pair);
    }
}

// 2. Command and plant step: invocation 0 advances the plant and observes x_{k+1}; the
// outcome reaches every invocation through workgroup memory.
fn command_and_plant(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>,
                     sv: ptr<function, StepVars>) {
    for (var j = 0u; j < N_ACT; j++) {
        (*sv).u[j] = tc.action_mid[j]
            + tc.action_half[j] * squash_with(p.squash, (*sv).a[j] + (*sv).sigma * (*sv).noise[j]);
    }
    if lid == 0u {
        let tr = task_advance(l.state, (*sv).u, (*sv).subtask, p.dt);
        let x_next = task_observe(l.state);
        store_obs(l, x_next);
        wg_reward = tr.reward;
        wg_end = tr.end;
        wg_success = select(0u, 1u, tr.success);
        wg_x_next = x_next;
    }
    // The plant's new state (which the task's pair lookup reads) and the outcome.
    storageBarrier();
    workgroupBarrier();
    (*sv).reward = wg_reward;
    (*sv).end = wg_end;
    if wg_success != 0u {
        (*ctr).trial_success = 1u;
    }
    (*sv).x_next = wg_x_next;
}

// 3. Bootstrap value: V_fail on failure, 0 (or with `completion_bootstrap` the next
// sub-task's value) on a sub-task's completion, else V(x_{k+1}) with the current weights.
fn bootstrap(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, sv: ptr<function, StepVars>) {
    let basis_next = l.scratch + tc.critic_cap;
    let subtask = (*sv).subtask;
    (*sv).next_evaluated = false;
    // The critic to evaluate at x_{k+1}, if any (one call site: the evaluation is inlined
    // wherever it is called, and compiling it takes long on a software adapter).
    var pair = (*sv).pair;
    var evaluate = false;
    if (*sv).end == END_FAILED {
        (*sv).v_next = p.v_fail;
    } else if (*sv).end == END_SUBTASK_DONE {
        // docs/model.md §6.3: a finished sub-task's critic sees the best achievable value, 0, or with
        // `completion_bootstrap` the next sub-task's value of x_{k+1} (src/learner.rs).
        (*sv).v_next = 0.0;
        if p.completion_bootstrap != 0u && subtask + 1u < tc.n_subtasks {
            pair = task_pair_of(l.state, subtask + 1u);
            (*sv).v_next = p.v_init;
            evaluate = (*ctr).units[2u * pair] > 0u;
        }
    } else {
        evaluate = true;
        (*sv).next_evaluated = true;
    }
    if evaluate {
        let ev = evaluate_net(p, critic_shape(), critic_offset(l, pair), (*ctr).units[2u * pair],
                              (*sv).x_next, basis_next, 0u);
        (*sv).v_next = ev.y[0];
        (*sv).max_next = ev.max_activation;
    }
}

// 4. TD error; false (the learner diverged) when δ, the command or x_{k+1} is not finite.
fn td_error_phase(p: LearnerParams, ctr: ptr<function, Counters>, sv: ptr<function, StepVars>) -> bool {
    var delta = td_error((*sv).reward, (*sv).v, (*sv).v_next, p.dt, p.tau);
    if p.delta_max > 0.0 {
        delta = clamp(delta, -p.delta_max, p.delta_max);
    }
    (*sv).delta = delta;
    var finite = is_finite(delta);
    for (var j = 0u; j < N_ACT; j++) {
        finite = finite && is_finite((*sv).u[j]);
    }
    for (var i = 0u; i < DIM; i++) {
        finite = finite && is_finite((*sv).x_next[i]);
    }
    if !finite {
        (*ctr).status = STATUS_DIVERGED;
        (*ctr).diverged_at = (*ctr).total_steps;
        return false;
    }
    (*ctr).trial_return += (*sv).reward * p.dt;
    return true;
}

// 5. Weight updates: critic through its trace, actor through n_k b^A(x_k); then, when on,
// each network's centres and widths from its basis at x_k (scratch[basis_c..] and
// scratch[basis_a..], still as step 1 left them: V(x_{k+1}) wrote scratch[basis_next..])
// and its output before the update, with the updated weights. A separable grid's actor
// learns over its kept products at x_k (slot 1, as step 1 left it); its critic's step is
// taken in phase 7's pass over the trace (`grid_critic_and_trace`): nothing in between reads
// or writes the critic's weights or trace, so the result is the same.
fn weight_updates(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, sv: ptr<function, StepVars>) {
    let kc = tc.critic_cap;
    let pair = (*sv).pair;
    let c0 = critic_offset(l, pair);
    let t0 = trace_offset(l, pair);
    let a0 = actor_offset(l, pair);
    let basis_c = l.scratch;
    let basis_a = l.scratch + 2u * kc;
    let shape_on = p.eta_c > 0.0 || p.eta_m > 0.0;
    var err_c: array<f32, MAX_ACT>;
    err_c[0] = (*sv).delta;
    var y_c: array<f32, MAX_ACT>;
    y_c[0] = (*sv).v;
    if !separable(p, (*ctr).units[2u * pair]) {
        gsbf_lms(critic_shape(), c0, (*ctr).units[2u * pair], t0, true, err_c, p.eta_v * p.dt);
    }
    if shape_on {
        gsbf_learn_shape(critic_shape(), c0, (*ctr).units[2u * pair], (*sv).x, basis_c, y_c,
                         err_c, p.eta_c * p.dt, p.eta_m * p.dt);
    }
    let delta_a = actor_delta((*sv).delta, (*sv).share, p.actor_delta_max,
                              p.actor_sigma_scaled != 0u);
    for (var j = 0u; j < N_ACT; j++) {
        (*sv).err_a[j] = delta_a * (*sv).noise[j];
    }
    if separable(p, (*ctr).units[2u * pair + 1u]) {
        grid_lms(actor_shape(), a0, 1u, (*sv).err_a, p.eta_a * p.dt);
    } else {
        gsbf_lms(actor_shape(), a0, (*ctr).units[2u * pair + 1u], basis_a, false, (*sv).err_a,
                 p.eta_a * p.dt);
    }
    if shape_on {
        gsbf_learn_shape(actor_shape(), a0, (*ctr).units[2u * pair + 1u], (*sv).x, basis_a,
                         (*sv).a, (*sv).err_a, p.eta_c * p.dt, p.eta_m * p.dt);
    }
}

// 6. Allocation tests at x_k (none for a fixed grid); the units are added by
// `apply_allocations`.
fn allocation_requests(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>,
                       sv: ptr<function, StepVars>) {
    let na = N_ACT;
    let pair = (*sv).pair;
    if p.grid == 0u && allocation_wanted(abs((*sv).delta), (*sv).max_c, p.e_max, p.a_min) {
        // The one-step TD target V + Δt δ (src/learner.rs explains the departure).
        var w: array<f32, MAX_ACT>;
        if p.zero_new_weight == 0u {
            w[0] = (*sv).v + p.dt * (*sv).delta;
        }
        request(l, ctr, 2u * pair, (*sv).x, w, 1u);
    }
    var err_sq = 0.0;
    for (var j = 0u; j < na; j++) {
        err_sq += (*sv).err_a[j] * (*sv).err_a[j];
    }
    let err_norm = sqrt(err_sq);
    if p.grid == 0u && allocation_wanted(err_norm, (*sv).max_a, p.e_max, p.a_min) {
        var w: array<f32, MAX_ACT>;
        if p.zero_new_weight == 0u {
            // Same departure as the critic's: A + Δt δ n.
            for (var j = 0u; j < na; j++) {
                w[j] = (*sv).a[j] + p.dt * (*sv).err_a[j];
            }
        }
        request(l, ctr, 2u * pair + 1u, (*sv).x, w, na);
    }
}

// A separable critic's weight step (phase 5, deferred) and, with `decay`, its trace's decay,
// in one pass over the units: w += η_V Δt δ e_k, then e ← decay · e_k (src/learner.rs: the
// critic's `lms` over the trace, then `trace_step`'s first term).
fn grid_critic_and_trace(l: Learner, p: LearnerParams, sv: ptr<function, StepVars>, count: u32,
                         decay: bool) {
    let w0 = critic_offset(l, (*sv).pair) + weights_offset(critic_shape());
    let t0 = trace_offset(l, (*sv).pair);
    let g = p.eta_v * p.dt * (*sv).delta;
    let d = 1.0 - p.dt / p.kappa;
    for (var u = lid; u < count; u += WG) {
        let e = nets[t0 + u];
        nets[w0 + u] += g * e;
        if decay {
            nets[t0 + u] = d * e;
        }
    }
}

// 7. Trace and noise. Returns whether the next sub-task took over. A separable critic's
// trace takes its decay over every unit and Δt b(x_{k+1}) over the kept products of slot 0:
// the critic's evaluation at x_{k+1}, or, where the bootstrap evaluated none (a fall, the
// last sub-task's completion), its evaluation at x_k, the basis the CPU's trace step then
// reads (the last one written to its scratch for this critic).
fn trace_and_noise(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>,
                   sv: ptr<function, StepVars>) -> bool {
    let subtask = (*sv).subtask;
    var reached = false;
    let count_c = (*ctr).units[2u * (*sv).pair];
    let grid_c = separable(p, count_c);
    let next_pair = (*sv).end == END_SUBTASK_DONE && subtask + 1u < tc.n_subtasks;
    if grid_c {
        grid_critic_and_trace(l, p, sv, count_c, !next_pair);
    }
    if next_pair {
        // The next pair takes over from x_{k+1}; the noise process is kept (docs/model.md §11).
        (*ctr).subtask += 1u;
        (*ctr).best_subtask = max((*ctr).best_subtask, (*ctr).subtask);
        let next = task_pair_of(l.state, subtask + 1u);
        seed_units(l, p, ctr, next, (*sv).x_next);
        start_trace(l, p, ctr, next, (*sv).x_next);
        reached = true;
    } else if grid_c {
        // The decay is written before the kept units' Δt b (by other invocations).
        storageBarrier();
        grid_scatter_add(critic_shape(), trace_offset(l, (*sv).pair), 0u, p.dt);
    } else {
        let decay = 1.0 - p.dt / p.kappa;
        let count = (*ctr).units[2u * (*sv).pair];
        let t0 = trace_offset(l, (*sv).pair);
        let basis_next = l.scratch + tc.critic_cap;
        for (var k = lid; k < count; k += WG) {
            nets[t0 + k] = decay * nets[t0 + k] + p.dt * scratch[basis_next + k];
        }
    }
    (*ctr).step += 1u;
    (*ctr).total_steps += 1u;
    if lid == 0u {
        let k1 = (*ctr).step;
        let no = noise_offset(l);
        for (var j = 0u; j < N_ACT; j++) {
            let xi = normal((*ctr).seed, (*ctr).trial, k1, STREAM_ACTOR_NOISE + j);
            set_state_f32(no + j, noise_next((*sv).noise[j], p.noise_a, xi));
        }
    }
    return reached;
}

// Trial end: how the step ended the trial, if it did; self-imitation and the counters. Then
// b(x_{k+1}) is left for the next step when it will be the next critic basis (same trial,
// same pair, centres and widths unchanged by learning).
fn trial_end(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, sv: ptr<function, StepVars>,
             info: ptr<function, StepInfo>) {
    let success = (*ctr).trial_success != 0u;
    var ended = true;
    var how = TRIAL_TIMEOUT;
    let end = (*sv).end;
    if end == END_FAILED {
        how = TRIAL_FAILED;
    } else if end == END_TIMEOUT {
        how = TRIAL_TIMEOUT;
    } else if end == END_SUBTASK_DONE && !(*info).subtask_reached {
        // A last sub-task that reports completion ends the trial like a timeout.
        how = TRIAL_TIMEOUT;
    } else if success && p.stop_at_success != 0u {
        how = TRIAL_SUCCEEDED;
    } else {
        ended = false;
    }
    if ended {
        if success && p.imitate > 0.0 {
            imitate(l, p, ctr);
        }
        end_trial(p, ctr, success);
    }
    (*info).trial_ended = ended;
    (*info).how = how;
    (*info).success = success;
    if lid == 0u {
        let co = cache_offset(l);
        scratch[co] = 0.0;
        // (Not for a separable grid, which writes no basis.)
        if (*sv).next_evaluated && !ended && !(*info).subtask_reached
            && p.eta_c == 0.0 && p.eta_m == 0.0 && p.separable == 0u {
            scratch[co] = bitcast<f32>((*ctr).total_steps + 1u);
            scratch[co + 1u] = bitcast<f32>((*sv).pair);
            scratch[co + 2u] = bitcast<f32>((*ctr).units[2u * (*sv).pair]);
            scratch[co + 3u] = (*sv).max_next;
            for (var i = 0u; i < DIM; i++) {
                scratch[co + 4u + i] = (*sv).x_next[i];
            }
        }
    }
}

// One control step (src/learner.rs module docs give the order), by the whole workgroup.
// Does nothing for a finished learner.
fn step(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) -> StepInfo {
    var info: StepInfo;
    if (*ctr).status != STATUS_RUNNING {
        return info;
    }
    info.ran = true;
    // What invocation 0 wrote to the state and the scratch (the last step's x_{k+1}, noise and
    // cache) is seen by every invocation.
    storageBarrier();
    if (*ctr).trial_started == 0u {
        start_trial(l, p, ctr);
        storageBarrier();
    }
    var sv: StepVars;
    sv.subtask = (*ctr).subtask;
    sv.pair = task_pair_of(l.state, sv.subtask);
    sv.x = load_obs(l);
    let no = noise_offset(l);
    for (var j = 0u; j < N_ACT; j++) {
        sv.noise[j] = state_f32(no + j);
    }
    values_at_x(l, p, ctr, &sv);
    command_and_plant(l, p, ctr, &sv);
    bootstrap(l, p, ctr, &sv);
    if !td_error_phase(p, ctr, &sv) {
        if lid == 0u {
            scratch[cache_offset(l)] = 0.0;
        }
        return info;
    }
    weight_updates(l, p, ctr, &sv);
    allocation_requests(l, p, ctr, &sv);
    info.subtask_reached = trace_and_noise(l, p, ctr, &sv);
    trial_end(l, p, ctr, &sv, &info);
    return info;
}

// Words of the scratch before a trial's record: the bases and the cache (src/learner.rs
// `Layout::traj_offset`, CACHE_WORDS = 4 + MAX_DIM + MAX_NETS: the last MAX_NETS words are
// the CPU's records of the networks' widths, which this kernel leaves alone).
fn traj_offset(l: Learner) -> u32 {
    return l.scratch + 2u * tc.critic_cap + tc.actor_cap + 4u + MAX_DIM + MAX_NETS;
}

fn traj_words() -> u32 {
    return DIM + N_ACT + 1u;
}

// Self-imitation (src/learner.rs `imitate`): each actor moved towards the commands the trial
// just ended executed at its recorded states, `imitate_epochs` LMS passes in step order.
fn imitate(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) {
    // Invocation 0 alone, which wrote the record; the others wait for the updated weights.
    storageBarrier();
    if lid == 0u {
        let steps = min((*ctr).step, tc.traj_steps);
        let basis_a = l.scratch + 2u * tc.critic_cap;
        let na = N_ACT;
        for (var e = 0u; e < p.imitate_epochs; e++) {
            for (var k = 0u; k < steps; k++) {
                let o = traj_offset(l) + k * traj_words();
                var x: array<f32, MAX_DIM>;
                for (var i = 0u; i < DIM; i++) {
                    x[i] = scratch[o + i];
                }
                let pair = bitcast<u32>(scratch[o + DIM + na]);
                let a0 = actor_offset(l, pair);
                let count = (*ctr).units[2u * pair + 1u];
                let grid = separable(p, count);
                var ev: Evaluation;
                if grid {
                    ev = grid_evaluate_alone(actor_shape(), a0, p.grid_n, x, 1u);
                } else {
                    ev = gsbf_evaluate_alone(actor_shape(), a0, count, x, basis_a);
                }
                var err: array<f32, MAX_ACT>;
                for (var j = 0u; j < na; j++) {
                    err[j] = scratch[o + DIM + j] - ev.y[j];
                }
                if grid {
                    grid_lms_alone(actor_shape(), a0, 1u, err, p.imitate);
                } else {
                    gsbf_lms_alone(actor_shape(), a0, count, basis_a, err, p.imitate);
                }
            }
        }
    }
    storageBarrier();
}

fn end_trial(p: LearnerParams, ctr: ptr<function, Counters>, success: bool) {
    (*ctr).trial += 1u;
    (*ctr).trial_started = 0u;
    if success {
        (*ctr).successes += 1u;
        (*ctr).consecutive += 1u;
        if (*ctr).first_success == 0u {
            (*ctr).first_success = (*ctr).trial;
        }
        if (*ctr).consecutive == 3u && (*ctr).first_three == 0u {
            (*ctr).first_three = (*ctr).trial;
        }
    } else {
        (*ctr).consecutive = 0u;
    }
    if success && p.stop_at_success != 0u {
        (*ctr).status = STATUS_SUCCEEDED;
    } else if (*ctr).trial >= p.trials {
        (*ctr).status = select(STATUS_BUDGET, STATUS_SUCCEEDED, (*ctr).first_success > 0u);
    }
}

// The scheduler's part: add the units requested since the last call, after the weight
// updates. A request refused at capacity is counted in `refused`.
fn apply_allocations(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) {
    // The requests, written by invocation 0, are seen by every invocation.
    storageBarrier();
    for (var net = 0u; net < 2u * tc.n_pairs; net++) {
        if (*ctr).request[net] != 0u {
            (*ctr).request[net] = 0u;
            apply_request(l, p, ctr, net);
        }
    }
}

fn apply_request(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, net: u32) {
    let pair = net / 2u;
    let is_critic = net % 2u == 0u;
    var shape = actor_shape();
    var off = actor_offset(l, pair);
    var k_max = p.k_max_actor;
    if is_critic {
        shape = critic_shape();
        off = critic_offset(l, pair);
        k_max = p.k_max_critic;
    }
    let k = (*ctr).units[net];
    var added = false;
    if k < k_max {
        let ro = req_offset(l, net);
        var x: array<f32, MAX_DIM>;
        for (var i = 0u; i < DIM; i++) {
            x[i] = state_f32(ro + i);
        }
        var w: array<f32, MAX_ACT>;
        for (var j = 0u; j < shape.n_out; j++) {
            w[j] = state_f32(ro + DIM + j);
        }
        added = gsbf_add_unit(shape, off, k, x, p.mu, w);
    }
    if added {
        (*ctr).units[net] += 1u;
        if is_critic && k % WG == lid {
            // The new unit's trace starts at 0 (docs/model.md §11); its owner writes it.
            nets[trace_offset(l, pair) + k] = 0.0;
        }
    } else {
        (*ctr).refused[net] += 1u;
    }
}
