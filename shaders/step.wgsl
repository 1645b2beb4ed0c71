// Entry point of the learner pipeline: one workgroup per learner (learner.wgsl), every
// learner advancing up to `tc.steps` control steps per dispatch; a host call of
// `tc.call_steps` steps is a sequence of such dispatches (the event list and the steps done so
// far persist between them in the learner's event header; the host clears it at the start of
// a call). Mirrors `run_learner` in src/population/mod.rs: allocation requests are applied
// every `chunk` steps of the learner's own step count, and events are recorded for the host
// (encoding in src/population/gpu.rs). Invocation 0 writes the events and the counters.
// Prepended at load time: rng, robot, buffers, gsbf, pendulum, plain, hierarchical, task, learner.

const EVENT_TRIAL_ENDED: u32 = 1u;
const EVENT_SUBTASK_REACHED: u32 = 2u;
const EVENT_DIVERGED: u32 = 3u;

fn push_event(base: u32, n: ptr<function, u32>, kind: u32, a: u32, b: u32, c: u32, d: u32,
              ef: vec2<u32>, units: array<u32, 16>) {
    if lid != 0u {
        *n += 1u;
        return;
    }
    let o = base + EVENT_HEADER + EVENT_WORDS * (*n);
    events[o] = kind;
    events[o + 1u] = a;
    events[o + 2u] = b;
    events[o + 3u] = c;
    events[o + 4u] = d;
    events[o + 5u] = ef[0];
    events[o + 6u] = ef[1];
    for (var k = 0u; k < MAX_NETS; k++) {
        events[o + 7u + k] = units[k];
    }
    *n += 1u;
}

// The learner a workgroup steps: workgroups are laid out in rows of `num_workgroups.x`.
fn learner_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.y * nwg.x + wid.x;
}

// 1 when the canary loop of any invocation of the workgroup was cut (step_main).
var<workgroup> wg_loop_cut: atomic<u32>;

@compute @workgroup_size(WG)
fn step_main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) li: u32) {
    let i = learner_index(wid, nwg);
    if i >= tc.n_learners {
        return;
    }
    lid = li;
    let l = learner_at(i);
    let p = params[i];
    var ctr = counters[i];
    let ev = i * EVENT_STRIDE;
    var n_events = events[ev];
    var done = events[ev + 1u];
    let budget = min(tc.steps, tc.call_steps - min(done, tc.call_steps));
    for (var s = 0u; s < budget; s++) {
        // A step records at most two events: stop early rather than lose one. The host's
        // next call goes on from here (results do not depend on call boundaries).
        if n_events + 2u > EVENT_CAPACITY {
            break;
        }
        let trial = ctr.trial;
        let info = step(l, p, &ctr);
        if !info.ran {
            break;
        }
        if ctr.status == STATUS_DIVERGED {
            push_event(ev, &n_events, EVENT_DIVERGED, ctr.diverged_at, 0u, 0u, 0u,
                       vec2<u32>(0u), ctr.units);
            break;
        }
        if info.subtask_reached {
            // c: the trial's control step at which the completion test passed.
            push_event(ev, &n_events, EVENT_SUBTASK_REACHED, trial, ctr.subtask, ctr.step, 0u,
                       vec2<u32>(0u), ctr.units);
        }
        if info.trial_ended {
            // Bit 9 of b: the task measures progress, (peak head bits, hold steps) in (e, f).
            let progress = select(0u, 1u, task_has_progress()) << 9u;
            push_event(ev, &n_events, EVENT_TRIAL_ENDED, trial,
                       info.how | (select(0u, 1u, info.success) << 8u) | progress,
                       ctr.total_steps, bitcast<u32>(ctr.trial_return), task_progress(l.state),
                       ctr.units);
        }
        if ctr.total_steps % p.chunk == 0u {
            apply_allocations(l, p, &ctr);
        }
        done += 1u;
        if ctr.status != STATUS_RUNNING {
            break;
        }
        // A planned task waits for its scheduler, and a learner due for a greedy evaluation
        // for the host: the rest of this call is skipped.
        let eval_due = p.eval_every != 0u && ctr.trial % p.eval_every == 0u;
        if info.trial_ended && (tc.planned != 0u || eval_due) {
            done = max(done, tc.call_steps);
            break;
        }
    }
    // The canary: lavapipe stops every loop of an invocation after its first trip once the
    // invocation's loops have run 65,535 iterations in all. A loop of two trips that ran one
    // says this dispatch was cut (the host stops; src/population/gpu.rs, LOOP_LIMIT_HIT).
    var trips = 0u;
    for (var k = 0u; k < tc.canary_trips; k++) {
        trips += 1u;
    }
    if trips < tc.canary_trips {
        atomicOr(&wg_loop_cut, 1u);
    }
    workgroupBarrier();
    if atomicLoad(&wg_loop_cut) != 0u {
        n_events |= LOOP_LIMIT_HIT;
    }
    // Every invocation has read the event header before invocation 0 rewrites it.
    storageBarrier();
    if lid == 0u {
        events[ev] = n_events;
        events[ev + 1u] = done;
        counters[i] = ctr;
    }
}
