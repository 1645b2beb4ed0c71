// Diagnostic entry point (tests): evaluate the active pair's critic and actor of every learner
// (one workgroup each) at its stored input x_k, as step 1 of `step` does. Writes basis values
// where `step` does (scratch), and V, A_0..A_3, max a (critic), max a (actor) as f32 bits into
// the learner's event words 2..9. Prepended at load time: the learner pipeline's files, step.wgsl excluded.

@compute @workgroup_size(WG)
fn probe_main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) li: u32) {
    let i = wid.y * nwg.x + wid.x;
    if i >= tc.n_learners {
        return;
    }
    lid = li;
    let l = learner_at(i);
    let ctr = counters[i];
    let pair = ctr.subtask;
    let x = load_obs(l);
    let ev_c = gsbf_evaluate(critic_shape(), critic_offset(l, pair), ctr.units[2u * pair], x,
                             l.scratch);
    let ev_a = gsbf_evaluate(actor_shape(), actor_offset(l, pair), ctr.units[2u * pair + 1u], x,
                             l.scratch + 2u * tc.critic_cap);
    if lid != 0u {
        return;
    }
    let ev = i * EVENT_STRIDE;
    events[ev] = 0u;
    events[ev + 2u] = bitcast<u32>(ev_c.y[0]);
    for (var j = 0u; j < MAX_ACT; j++) {
        events[ev + 3u + j] = bitcast<u32>(ev_a.y[j]);
    }
    events[ev + 7u] = bitcast<u32>(ev_c.max_activation);
    events[ev + 8u] = bitcast<u32>(ev_a.max_activation);
}
