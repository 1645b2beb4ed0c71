// Diagnostic entry points (tests). `probe_main`: evaluate the active pair's critic and actor of
// every learner (one workgroup each) at its stored input x_k, as step 1 of `step` does (the
// separable evaluation for a grid learner). Writes basis values where `step` does (scratch;
// for a separable grid, every unit's, 0 outside the kept products, as the CPU's basis), and
// V, A_0..A_3, max a (critic), max a (actor) as f32 bits into the learner's event words 2..9.
// `exp_main`: scratch[k] ← exp_fast(scratch[k]) for every word. Prepended at load time: the
// learner pipeline's files, step.wgsl excluded.

// A separable grid's basis from the kept products of `slot`, written densely: every unit's
// value at scratch[basis + u], 0 where no kept product falls.
fn grid_write_basis(s: Shape, count: u32, basis: u32, slot: u32) {
    for (var u = lid; u < count; u += WG) {
        scratch[basis + u] = 0.0;
    }
    storageBarrier();
    let m = grid_products(s, slot);
    var w = grid_walk(s, slot, lid, WG);
    for (var c = lid; c < m; c += WG) {
        let t = grid_term(s, slot, w);
        grid_advance(s, slot, &w);
        scratch[basis + t.u] = t.b;
    }
}

@compute @workgroup_size(WG)
fn probe_main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) li: u32) {
    let i = wid.y * nwg.x + wid.x;
    if i >= tc.n_learners {
        return;
    }
    lid = li;
    let l = learner_at(i);
    let p = params[i];
    let ctr = counters[i];
    let pair = ctr.subtask;
    let x = load_obs(l);
    let count_c = ctr.units[2u * pair];
    let count_a = ctr.units[2u * pair + 1u];
    let basis_a = l.scratch + 2u * tc.critic_cap;
    let ev_c = evaluate_net(p, critic_shape(), critic_offset(l, pair), count_c, x, l.scratch, 0u);
    let ev_a = evaluate_net(p, actor_shape(), actor_offset(l, pair), count_a, x, basis_a, 1u);
    if separable(p, count_c) {
        grid_write_basis(critic_shape(), count_c, l.scratch, 0u);
    }
    if separable(p, count_a) {
        grid_write_basis(actor_shape(), count_a, basis_a, 1u);
    }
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

// Word k = (row y, column x) of a dispatch in rows of num_workgroups.x workgroups of 64.
@compute @workgroup_size(64)
fn exp_main(@builtin(global_invocation_id) gid: vec3<u32>,
            @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = gid.y * nwg.x * 64u + gid.x;
    if k < arrayLength(&scratch) {
        scratch[k] = exp_fast(scratch[k]);
    }
}

