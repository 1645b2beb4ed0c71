// The learner pipeline's types and bindings: the population's flat buffers (mirroring
// src/population/mod.rs), per-learner hyperparameters (src/learner.rs `Params`) and the task
// constants (src/population/gpu.rs `TaskConsts`). Prepended at load time: rng.wgsl, robot.wgsl.

const MAX_DIM: u32 = 8u;
const MAX_ACT: u32 = 4u;
const MAX_NETS: u32 = 16u;

// Mirrors src/learner.rs `Counters` field by field.
struct Counters {
    seed: u32,
    trial: u32,
    step: u32,
    trial_return: f32,
    total_steps: u32,
    subtask: u32,
    status: u32,
    trial_started: u32,
    trial_success: u32,
    first_success: u32,
    first_three: u32,
    consecutive: u32,
    successes: u32,
    diverged_at: u32,
    best_subtask: u32,
    units: array<u32, 16>,
    request: array<u32, 16>,
    merged: array<u32, 16>,
    refused: array<u32, 16>,
}

// src/learner.rs `Params`, member for member (its flags are u32 0/1).
struct LearnerParams {
    dt: f32,
    tau: f32,
    kappa: f32,
    eta_v: f32,
    eta_a: f32,
    sigma0: f32,
    noise_a: f32,
    v0: f32,
    v1: f32,
    v_fail: f32,
    delta_max: f32,
    e_max: f32,
    a_min: f32,
    zero_new_weight: u32,
    k_max_critic: u32,
    k_max_actor: u32,
    trials: u32,
    stop_at_success: u32,
    chunk: u32,
    v_init: f32,
    squash: u32,
    eta_c: f32,
    eta_m: f32,
    actor_delta_max: f32,
    actor_sigma_scaled: u32,
    completion_bootstrap: u32,
    // A learner waits at the end of every eval_every-th trial for the host's evaluation.
    eval_every: u32,
    // η_I and passes of the self-imitation after a successful trial (0: off).
    imitate: f32,
    imitate_epochs: u32,
    mu: array<f32, 8>,
    // Read by the host only (the evaluation settings).
    eval_starts: u32,
    eval_perturb: f32,
    learned_fraction: f32,
    stop_when_learned: u32,
    // A fixed grid: filled at first use, no allocation; `separable` evaluates it as a product
    // of 1-D softmaxes (gsbf.wgsl `grid_evaluate`).
    grid: u32,
    separable: u32,
    grid_n: array<u32, 8>,
    grid_lo: array<f32, 8>,
    grid_hi: array<f32, 8>,
}

// What every learner of the population shares: the task and the buffer layout.
struct TaskConsts {
    plant: Plant,
    // x(0) of the robot tasks, RobotState words (22 used).
    start: array<vec4<u32>, 6>,
    // Sub-goal postures (θs1, θs2, θsp, unused) per sub-task.
    subgoals: array<vec4<f32>, 3>,
    // Action map: command_j = action_mid[j] + action_half[j] s(·).
    action_mid: vec4<f32>,
    action_half: vec4<f32>,
    // Robot tasks: set-point map θd = mid + s·(s > 0 ? up : down), (hip, knee, unused, unused).
    set_point_mid: vec4<f32>,
    set_point_up: vec4<f32>,
    set_point_down: vec4<f32>,
    kind: u32,
    n_pairs: u32,
    n_subtasks: u32,
    plant_len: u32,
    substeps: u32,
    periodic: u32,
    steps: u32,
    critic_cap: u32,
    actor_cap: u32,
    critic_len: u32,
    actor_len: u32,
    pair_len: u32,
    nets_len: u32,
    scratch_len: u32,
    state_len: u32,
    mass: f32,
    length: f32,
    gravity: f32,
    friction: f32,
    u_max: f32,
    trial_seconds: f32,
    over_rotation: f32,
    upright: f32,
    hold_seconds: f32,
    theta0: f32,
    stand_height: f32,
    inv_length: f32,
    stand_seconds: f32,
    sigma_s: f32,
    completion_reward: f32,
    n_learners: u32,
    call_steps: u32,
    // 1: a scheduler writes each trial's plan; a learner stops at the end of a trial.
    planned: u32,
    // σ_s of the final sub-task's reward.
    final_sigma_s: f32,
    // 1: the final sub-task's success rule is the head height (FinalRule::Head).
    head_success: u32,
    // Control steps of a trial's record in the scratch (self-imitation; Layout::traj_steps).
    traj_steps: u32,
    // 2: the trips of step_main's closing canary loop (LOOP_LIMIT_HIT).
    canary_trips: u32,
    // 0, from the host: `exact` (gsbf.wgsl) ORs it into a float's bits.
    zero: u32,
    _pad2: u32,
    _pad3: u32,
}

// Per learner: a header (the number of events and the steps done in the current host call),
// then EVENT_CAPACITY events of EVENT_WORDS words (kind, a, b, c, d, e, f, the 16 unit counts
// at the event); src/population/gpu.rs decodes them.
const EVENT_CAPACITY: u32 = 15u;
const EVENT_HEADER: u32 = 2u;
// Set in a learner's event count when lavapipe's loop limit cut its dispatch (step_main).
const LOOP_LIMIT_HIT: u32 = 0x80000000u;
const EVENT_WORDS: u32 = 23u;
const EVENT_STRIDE: u32 = 347u;

@group(0) @binding(0) var<uniform> tc: TaskConsts;
@group(0) @binding(1) var<storage, read> params: array<LearnerParams>;
@group(0) @binding(2) var<storage, read_write> nets: array<f32>;
@group(0) @binding(3) var<storage, read_write> scratch: array<f32>;
// The plant state holds u32 fields too, so it is kept as raw words: floats go through bitcast,
// which moves the bits unchanged (an f32 load or store might flush a small integer's bits).
@group(0) @binding(4) var<storage, read_write> state: array<u32>;
@group(0) @binding(5) var<storage, read_write> counters: array<Counters>;
@group(0) @binding(6) var<storage, read_write> events: array<u32>;

fn state_f32(i: u32) -> f32 {
    return bitcast<f32>(state[i]);
}

fn set_state_f32(i: u32, v: f32) {
    state[i] = bitcast<u32>(v);
}

// Rust's f32::round: half-way cases away from zero (WGSL's round goes to even).
fn round_half_away(x: f32) -> f32 {
    let a = abs(x);
    let r = floor(a);
    return sign(x) * select(r, r + 1.0, a - r >= 0.5);
}
