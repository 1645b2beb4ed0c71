// Experiment 1, "plain". Mirrors src/task/plain.rs.
// Plant state words at `b`: a PlainState = RobotState (22 words) + steps + high_steps +
// peak_head + longest_high.

const ROBOT_WORDS: u32 = 22u;
const PLAIN_STEPS: u32 = 22u;
const PLAIN_HIGH_STEPS: u32 = 23u;
const PLAIN_PEAK_HEAD: u32 = 24u;
const PLAIN_LONGEST_HIGH: u32 = 25u;

// Servo set-points (θd1, θd2) of squashed actor outputs s ∈ (−1, 1) (Plain::set_points).
fn set_points(s: vec2<f32>) -> vec2<f32> {
    let mid = tc.set_point_mid;
    let up = tc.set_point_up;
    let down = tc.set_point_down;
    return vec2<f32>(
        mid[0] + s[0] * select(down[0], up[0], s[0] > 0.0),
        mid[1] + s[1] * select(down[1], up[1], s[1] > 0.0),
    );
}

fn load_robot(b: u32) -> RobotState {
    var st: RobotState;
    for (var k = 0u; k < 5u; k++) {
        st.q[k] = state_f32(b + k);
        st.qd[k] = state_f32(b + 5u + k);
        st.anchor[k] = state_f32(b + 10u + k);
    }
    st.touching = state[b + 15u];
    st.touched = state[b + 16u];
    st.failure = state[b + 17u];
    st.hip_lifted = state[b + 18u];
    st.tau[0] = state_f32(b + 19u);
    st.tau[1] = state_f32(b + 20u);
    st._pad = state[b + 21u];
    return st;
}

fn store_robot(b: u32, st: RobotState) {
    for (var k = 0u; k < 5u; k++) {
        set_state_f32(b + k, st.q[k]);
        set_state_f32(b + 5u + k, st.qd[k]);
        set_state_f32(b + 10u + k, st.anchor[k]);
    }
    state[b + 15u] = st.touching;
    state[b + 16u] = st.touched;
    state[b + 17u] = st.failure;
    state[b + 18u] = st.hip_lifted;
    set_state_f32(b + 19u, st.tau[0]);
    set_state_f32(b + 20u, st.tau[1]);
    state[b + 21u] = st._pad;
}

fn plain_reset(b: u32) {
    for (var k = 0u; k < ROBOT_WORDS; k++) {
        state[b + k] = tc.start[k / 4u][k % 4u];
    }
    state[b + PLAIN_STEPS] = 0u;
    state[b + PLAIN_HIGH_STEPS] = 0u;
    state[b + PLAIN_PEAK_HEAD] = 0u;
    state[b + PLAIN_LONGEST_HIGH] = 0u;
}

fn plain_observe(b: u32) -> array<f32, MAX_DIM> {
    let o = observe(tc.plant, load_robot(b));
    var obs: array<f32, MAX_DIM>;
    obs[0] = o.theta1;
    obs[1] = o.dtheta1;
    obs[2] = o.theta2;
    obs[3] = o.dtheta2;
    obs[4] = o.com_offset;
    obs[5] = o.com_offset_rate;
    return obs;
}

fn plain_advance(b: u32, action: array<f32, MAX_ACT>, dt: f32) -> Transition {
    let set_point = set_points(vec2<f32>(action[0], action[1]));
    var st = load_robot(b);
    advance(tc.plant, &st, set_point, tc.substeps);
    store_robot(b, st);
    let steps = state[b + PLAIN_STEPS] + 1u;
    state[b + PLAIN_STEPS] = steps;
    let o = observe(tc.plant, st);
    set_state_f32(b + PLAIN_PEAK_HEAD, max(state_f32(b + PLAIN_PEAK_HEAD), o.head_height));
    var high_steps = state[b + PLAIN_HIGH_STEPS];
    if o.head_height >= tc.stand_height {
        high_steps += 1u;
    } else {
        high_steps = 0u;
    }
    state[b + PLAIN_HIGH_STEPS] = high_steps;
    state[b + PLAIN_LONGEST_HIGH] = max(state[b + PLAIN_LONGEST_HIGH], high_steps);
    if st.failure != 0u {
        return Transition(-1.0, END_FAILED, false);
    }
    let y = max(o.head_height, 0.0) * tc.inv_length;
    let total = u32(round_half_away(tc.trial_seconds / dt));
    let timeout = steps >= total;
    let hold = u32(round_half_away(tc.stand_seconds / dt));
    return Transition(y * y - 1.0, select(END_RUNNING, END_TIMEOUT, timeout),
                      timeout && high_steps >= hold);
}

// The trial's progress (Plain::progress): peak head height (bits) and longest hold (steps).
fn plain_progress(b: u32) -> vec2<u32> {
    return vec2<u32>(state[b + PLAIN_PEAK_HEAD], state[b + PLAIN_LONGEST_HIGH]);
}
