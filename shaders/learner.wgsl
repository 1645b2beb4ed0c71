// Continuous-time TD actor–critic over the population's buffers. Mirrors src/learner.rs
// (same names, same order of operations, centre and shape learning included).
// Prepended at load time: rng.wgsl, robot.wgsl, buffers.wgsl, gsbf.wgsl, the tasks, task.wgsl.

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
    return Shape(tc.dim, 1u, tc.critic_cap, tc.periodic);
}

fn actor_shape() -> Shape {
    return Shape(tc.dim, tc.n_act, tc.actor_cap, tc.periodic);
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
    return obs_offset(l) + tc.dim;
}

fn req_offset(l: Learner, net: u32) -> u32 {
    return noise_offset(l) + tc.n_act + net * (tc.dim + tc.n_act);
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
    for (var i = 0u; i < tc.dim; i++) {
        x[i] = state_f32(o + i);
    }
    return x;
}

fn store_obs(l: Learner, x: array<f32, MAX_DIM>) {
    let o = obs_offset(l);
    for (var i = 0u; i < tc.dim; i++) {
        set_state_f32(o + i, x[i]);
    }
}

// Ensure the networks of pair p have a unit: one at the first input they see, with weight
// v_init (critic) and 0 (actor).
fn seed_units(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, pair: u32,
              x: array<f32, MAX_DIM>) {
    var zero: array<f32, MAX_ACT>;
    var v_init: array<f32, MAX_ACT>;
    v_init[0] = p.v_init;
    if (*ctr).units[2u * pair] == 0u {
        if gsbf_add_unit(critic_shape(), critic_offset(l, pair), 0u, x, p.mu, v_init) {
            (*ctr).units[2u * pair] += 1u;
        }
    }
    if (*ctr).units[2u * pair + 1u] == 0u {
        if gsbf_add_unit(actor_shape(), actor_offset(l, pair), 0u, x, p.mu, zero) {
            (*ctr).units[2u * pair + 1u] += 1u;
        }
    }
}

// Start a critic's trace at e = Δt b(x): all other entries 0.
fn start_trace(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>, pair: u32,
               x: array<f32, MAX_DIM>) {
    let kc = tc.critic_cap;
    let basis = l.scratch + kc;
    let count = (*ctr).units[2u * pair];
    _ = gsbf_evaluate(critic_shape(), critic_offset(l, pair), count, x, basis);
    // Entries past the active units are 0 already: a unit's entry starts at 0 when it is
    // added, and only active units' entries change (the CPU clears the whole capacity).
    let t0 = trace_offset(l, pair);
    for (var u = 0u; u < count; u++) {
        nets[t0 + u] = p.dt * scratch[basis + u];
    }
}

// Begin the learner's next trial: plant reset, first sub-task, traces and noise restarted.
fn start_trial(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) {
    let seed = (*ctr).seed;
    let trial = (*ctr).trial;
    task_reset(l.state);
    (*ctr).subtask = 0u;
    (*ctr).step = 0u;
    (*ctr).trial_return = 0.0;
    (*ctr).trial_success = 0u;
    (*ctr).trial_started = 1u;
    let x = task_observe(l.state);
    store_obs(l, x);
    // Only active units' entries can be non-zero (see `start_trace`).
    for (var pair = 0u; pair < tc.n_pairs; pair++) {
        let t0 = trace_offset(l, pair);
        for (var u = 0u; u < (*ctr).units[2u * pair]; u++) {
            nets[t0 + u] = 0.0;
        }
    }
    let pair = task_pair_of(l.state, 0u);
    seed_units(l, p, ctr, pair, x);
    start_trace(l, p, ctr, pair, x);
    let n0 = noise_offset(l);
    for (var j = 0u; j < tc.n_act; j++) {
        set_state_f32(n0 + j, normal(seed, trial, 0u, STREAM_ACTOR_NOISE + j));
    }
}

fn request(l: Learner, ctr: ptr<function, Counters>, net: u32, x: array<f32, MAX_DIM>,
           goal: array<f32, MAX_ACT>, n_goal: u32) {
    if (*ctr).request[net] != 0u {
        (*ctr).merged[net] += 1u;
        return;
    }
    let o = req_offset(l, net);
    for (var i = 0u; i < tc.dim; i++) {
        set_state_f32(o + i, x[i]);
    }
    for (var j = 0u; j < n_goal; j++) {
        set_state_f32(o + tc.dim + j, goal[j]);
    }
    (*ctr).request[net] = 1u;
}

// What one step did (learner::StepInfo, the parts the backend's events need).
struct StepInfo {
    ran: bool,
    trial_ended: bool,
    how: u32,
    success: bool,
    subtask_reached: bool,
}

// One control step (src/learner.rs module docs give the order). Does nothing for a finished
// learner.
fn step(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) -> StepInfo {
    var info: StepInfo;
    if (*ctr).status != STATUS_RUNNING {
        return info;
    }
    info.ran = true;
    if (*ctr).trial_started == 0u {
        start_trial(l, p, ctr);
    }
    let na = tc.n_act;
    let kc = tc.critic_cap;
    let subtask = (*ctr).subtask;
    let pair = task_pair_of(l.state, subtask);
    let c0 = critic_offset(l, pair);
    let t0 = trace_offset(l, pair);
    let a0 = actor_offset(l, pair);
    let seed = (*ctr).seed;
    let trial = (*ctr).trial;

    let x = load_obs(l);
    var noise: array<f32, MAX_ACT>;
    let no = noise_offset(l);
    for (var j = 0u; j < na; j++) {
        noise[j] = state_f32(no + j);
    }

    // 1. V(x_k), A(x_k) with the current weights.
    let basis_c = l.scratch;
    let basis_next = l.scratch + kc;
    let basis_a = l.scratch + 2u * kc;
    let ev_c = gsbf_evaluate(critic_shape(), c0, (*ctr).units[2u * pair], x, basis_c);
    let ev_a = gsbf_evaluate(actor_shape(), a0, (*ctr).units[2u * pair + 1u], x, basis_a);
    let max_c = ev_c.max_activation;
    let max_a = ev_a.max_activation;
    let v = ev_c.y[0];
    let a = ev_a.y;
    let share = exploration_share(v, p.v0, p.v1);
    let sigma = p.sigma0 * share;
    // The trial's record for self-imitation: x_k, the executed pre-squash command, the pair.
    let k_rec = (*ctr).step;
    if p.imitate > 0.0 && k_rec < tc.traj_steps {
        let o = traj_offset(l) + k_rec * traj_words();
        for (var i = 0u; i < tc.dim; i++) {
            scratch[o + i] = x[i];
        }
        for (var j = 0u; j < na; j++) {
            scratch[o + tc.dim + j] = a[j] + sigma * noise[j];
        }
        scratch[o + tc.dim + na] = bitcast<f32>(pair);
    }

    // 2. Command and plant step.
    var u: array<f32, MAX_ACT>;
    for (var j = 0u; j < na; j++) {
        u[j] = tc.action_mid[j] + tc.action_half[j] * squash_with(p.squash, a[j] + sigma * noise[j]);
    }
    let tr = task_advance(l.state, u, subtask, p.dt);
    if tr.success {
        (*ctr).trial_success = 1u;
    }
    let x_next = task_observe(l.state);
    store_obs(l, x_next);

    // 3–4. Bootstrap value and TD error.
    var v_next: f32;
    if tr.end == END_FAILED {
        v_next = p.v_fail;
    } else if tr.end == END_SUBTASK_DONE {
        // docs/model.md §6.3: a finished sub-task's critic sees the best achievable value, 0, or with
        // `completion_bootstrap` the next sub-task's value of x_{k+1} (src/learner.rs).
        v_next = 0.0;
        if p.completion_bootstrap != 0u && subtask + 1u < tc.n_subtasks {
            let next = task_pair_of(l.state, subtask + 1u);
            let count = (*ctr).units[2u * next];
            v_next = p.v_init;
            if count > 0u {
                v_next = gsbf_evaluate(critic_shape(), critic_offset(l, next), count, x_next,
                                       basis_next).y[0];
            }
        }
    } else {
        v_next = gsbf_evaluate(critic_shape(), c0, (*ctr).units[2u * pair], x_next, basis_next).y[0];
    }
    var delta = td_error(tr.reward, v, v_next, p.dt, p.tau);
    if p.delta_max > 0.0 {
        delta = clamp(delta, -p.delta_max, p.delta_max);
    }
    var finite = is_finite(delta);
    for (var j = 0u; j < na; j++) {
        finite = finite && is_finite(u[j]);
    }
    for (var i = 0u; i < tc.dim; i++) {
        finite = finite && is_finite(x_next[i]);
    }
    if !finite {
        (*ctr).status = STATUS_DIVERGED;
        (*ctr).diverged_at = (*ctr).total_steps;
        return info;
    }
    (*ctr).trial_return += tr.reward * p.dt;

    // 5. Weight updates: critic through its trace, actor through n_k b^A(x_k); then, when on,
    // each network's centres and widths from its basis at x_k (scratch[basis_c..] and
    // scratch[basis_a..], still as step 1 left them: V(x_{k+1}) wrote scratch[basis_next..])
    // and its output before the update, with the updated weights.
    let shape_on = p.eta_c > 0.0 || p.eta_m > 0.0;
    var err_c: array<f32, MAX_ACT>;
    err_c[0] = delta;
    gsbf_lms(critic_shape(), c0, (*ctr).units[2u * pair], t0, true, err_c, p.eta_v * p.dt);
    if shape_on {
        gsbf_learn_shape(critic_shape(), c0, (*ctr).units[2u * pair], x, basis_c, ev_c.y,
                         err_c, p.eta_c * p.dt, p.eta_m * p.dt);
    }
    var err_a: array<f32, MAX_ACT>;
    let delta_a = actor_delta(delta, share, p.actor_delta_max, p.actor_sigma_scaled != 0u);
    for (var j = 0u; j < na; j++) {
        err_a[j] = delta_a * noise[j];
    }
    gsbf_lms(actor_shape(), a0, (*ctr).units[2u * pair + 1u], basis_a, false, err_a,
             p.eta_a * p.dt);
    if shape_on {
        gsbf_learn_shape(actor_shape(), a0, (*ctr).units[2u * pair + 1u], x, basis_a, a, err_a,
                         p.eta_c * p.dt, p.eta_m * p.dt);
    }

    // 6. Allocation tests at x_k; the units are added by `apply_allocations`.
    if allocation_wanted(abs(delta), max_c, p.e_max, p.a_min) {
        // The one-step TD target V + Δt δ (src/learner.rs explains the departure).
        var w: array<f32, MAX_ACT>;
        if p.zero_new_weight == 0u {
            w[0] = v + p.dt * delta;
        }
        request(l, ctr, 2u * pair, x, w, 1u);
    }
    var err_sq = 0.0;
    for (var j = 0u; j < na; j++) {
        err_sq += err_a[j] * err_a[j];
    }
    let err_norm = sqrt(err_sq);
    if allocation_wanted(err_norm, max_a, p.e_max, p.a_min) {
        var w: array<f32, MAX_ACT>;
        if p.zero_new_weight == 0u {
            // Same departure as the critic's: A + Δt δ n.
            for (var j = 0u; j < na; j++) {
                w[j] = a[j] + p.dt * err_a[j];
            }
        }
        request(l, ctr, 2u * pair + 1u, x, w, na);
    }

    // 7. Trace and noise.
    if tr.end == END_SUBTASK_DONE && subtask + 1u < tc.n_subtasks {
        // The next pair takes over from x_{k+1}; the noise process is kept (docs/model.md §11).
        (*ctr).subtask += 1u;
        (*ctr).best_subtask = max((*ctr).best_subtask, (*ctr).subtask);
        let next = task_pair_of(l.state, subtask + 1u);
        seed_units(l, p, ctr, next, x_next);
        start_trace(l, p, ctr, next, x_next);
        info.subtask_reached = true;
    } else {
        let decay = 1.0 - p.dt / p.kappa;
        let count = (*ctr).units[2u * pair];
        for (var k = 0u; k < count; k++) {
            nets[t0 + k] = decay * nets[t0 + k] + p.dt * scratch[basis_next + k];
        }
    }
    (*ctr).step += 1u;
    (*ctr).total_steps += 1u;
    let k1 = (*ctr).step;
    for (var j = 0u; j < na; j++) {
        let xi = normal(seed, trial, k1, STREAM_ACTOR_NOISE + j);
        set_state_f32(no + j, noise_next(noise[j], p.noise_a, xi));
    }

    // Trial end.
    let success = (*ctr).trial_success != 0u;
    var ended = true;
    var how = TRIAL_TIMEOUT;
    if tr.end == END_FAILED {
        how = TRIAL_FAILED;
    } else if tr.end == END_TIMEOUT {
        how = TRIAL_TIMEOUT;
    } else if tr.end == END_SUBTASK_DONE && !info.subtask_reached {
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
    info.trial_ended = ended;
    info.how = how;
    info.success = success;
    return info;
}

// Words of the scratch before a trial's record: the bases and the cache (src/learner.rs
// `Layout::traj_offset`, CACHE_WORDS = 4 + MAX_DIM).
fn traj_offset(l: Learner) -> u32 {
    return l.scratch + 2u * tc.critic_cap + tc.actor_cap + 4u + MAX_DIM;
}

fn traj_words() -> u32 {
    return tc.dim + tc.n_act + 1u;
}

// Self-imitation (src/learner.rs `imitate`): each actor moved towards the commands the trial
// just ended executed at its recorded states, `imitate_epochs` LMS passes in step order.
fn imitate(l: Learner, p: LearnerParams, ctr: ptr<function, Counters>) {
    let steps = min((*ctr).step, tc.traj_steps);
    let basis_a = l.scratch + 2u * tc.critic_cap;
    let na = tc.n_act;
    for (var e = 0u; e < p.imitate_epochs; e++) {
        for (var k = 0u; k < steps; k++) {
            let o = traj_offset(l) + k * traj_words();
            var x: array<f32, MAX_DIM>;
            for (var i = 0u; i < tc.dim; i++) {
                x[i] = scratch[o + i];
            }
            let pair = bitcast<u32>(scratch[o + tc.dim + na]);
            let a0 = actor_offset(l, pair);
            let count = (*ctr).units[2u * pair + 1u];
            let ev = gsbf_evaluate(actor_shape(), a0, count, x, basis_a);
            var err: array<f32, MAX_ACT>;
            for (var j = 0u; j < na; j++) {
                err[j] = scratch[o + tc.dim + j] - ev.y[j];
            }
            gsbf_lms(actor_shape(), a0, count, basis_a, false, err, p.imitate);
        }
    }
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
        for (var i = 0u; i < tc.dim; i++) {
            x[i] = state_f32(ro + i);
        }
        var w: array<f32, MAX_ACT>;
        for (var j = 0u; j < shape.n_out; j++) {
            w[j] = state_f32(ro + tc.dim + j);
        }
        added = gsbf_add_unit(shape, off, k, x, p.mu, w);
    }
    if added {
        (*ctr).units[net] += 1u;
        if is_critic {
            // The new unit's trace starts at 0 (docs/model.md §11).
            nets[trace_offset(l, pair) + k] = 0.0;
        }
    } else {
        (*ctr).refused[net] += 1u;
    }
}
