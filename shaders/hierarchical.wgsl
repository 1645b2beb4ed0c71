// Experiment 2, "hierarchical". Mirrors src/task/hierarchical.rs.
// Plant state words at `b`: a HierState = PlainState (26 words) + sub-goals (3 × 3) +
// final_steps + the actor–critic pair of each sub-task (3). With `tc.planned` the host's
// scheduler writes sub-goals and pairs between trials, and a reset keeps them.

const N_SUBTASKS: u32 = 3u;
const HIER_SUBGOALS: u32 = 26u;
const HIER_FINAL_STEPS: u32 = 35u;
const HIER_PAIRS: u32 = 36u;

fn subgoal_reward(posture: vec3<f32>, subgoal: vec3<f32>, sigma_s: f32) -> f32 {
    var d2 = 0.0;
    for (var i = 0u; i < 3u; i++) {
        let d = posture[i] - subgoal[i];
        d2 += d * d;
    }
    return exp(-d2 / (sigma_s * sigma_s)) - 1.0;
}

fn hierarchical_reset(b: u32) {
    plain_reset(b);
    if tc.planned == 0u {
        for (var k = 0u; k < N_SUBTASKS; k++) {
            for (var i = 0u; i < 3u; i++) {
                set_state_f32(b + HIER_SUBGOALS + 3u * k + i, tc.subgoals[k][i]);
            }
            // The fourth word of a sub-goal holds its pair.
            state[b + HIER_PAIRS + k] = bitcast<u32>(tc.subgoals[k][3]);
        }
    }
    state[b + HIER_FINAL_STEPS] = 0u;
}

fn hierarchical_pair_of(b: u32, subtask: u32) -> u32 {
    return state[b + HIER_PAIRS + min(subtask, N_SUBTASKS - 1u)];
}

fn hierarchical_observe(b: u32) -> array<f32, MAX_DIM> {
    let o = observe(tc.plant, load_robot(b));
    var obs: array<f32, MAX_DIM>;
    obs[0] = o.theta1;
    obs[1] = o.dtheta1;
    obs[2] = o.theta2;
    obs[3] = o.dtheta2;
    obs[4] = o.pitch;
    obs[5] = o.dpitch;
    return obs;
}

fn hierarchical_advance(b: u32, action: array<f32, MAX_ACT>, subtask: u32, dt: f32) -> Transition {
    // The plain step moves the robot, counts steps and detects falls and the timeout.
    let base = plain_advance(b, action, dt);
    let completion = tc.completion_reward;
    let last = subtask + 1u >= N_SUBTASKS;
    let sigma_s = select(tc.sigma_s, tc.final_sigma_s, last);
    let o = observe(tc.plant, load_robot(b));
    if base.end == END_FAILED {
        return base;
    }
    let g = b + HIER_SUBGOALS + 3u * min(subtask, N_SUBTASKS - 1u);
    let reward = subgoal_reward(
        vec3<f32>(o.theta1, o.theta2, o.pitch),
        vec3<f32>(state_f32(g), state_f32(g + 1u), state_f32(g + 2u)),
        sigma_s,
    );
    // The success rule (FinalRule): the final tube, or the head at standing height, which
    // the plain step has just counted.
    var standing = reward > completion;
    if tc.head_success != 0u {
        standing = state[b + PLAIN_HIGH_STEPS] > 0u;
    }
    var final_steps = state[b + HIER_FINAL_STEPS];
    if last && standing {
        final_steps += 1u;
    } else {
        final_steps = 0u;
    }
    state[b + HIER_FINAL_STEPS] = final_steps;
    var end = END_RUNNING;
    if base.end == END_TIMEOUT {
        end = END_TIMEOUT;
    } else if !last && reward > completion {
        end = END_SUBTASK_DONE;
    }
    let hold = u32(round_half_away(tc.stand_seconds / dt));
    return Transition(reward, end, last && end == END_TIMEOUT && final_steps >= hold);
}
