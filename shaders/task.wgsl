// The task interface (mirrors src/task/mod.rs): one module holds every task, and the uniform
// `tc.kind` picks one, so a population runs without branches that differ between learners.

const TASK_PENDULUM: u32 = 0u;
const TASK_PLAIN: u32 = 1u;
const TASK_HIERARCHICAL: u32 = 2u;

// StepEnd.
const END_RUNNING: u32 = 0u;
const END_FAILED: u32 = 1u;
const END_TIMEOUT: u32 = 2u;
const END_SUBTASK_DONE: u32 = 3u;

struct Transition {
    reward: f32,
    end: u32,
    success: bool,
}

fn task_reset(b: u32) {
    if tc.kind == TASK_PENDULUM {
        pendulum_reset(b);
    } else if tc.kind == TASK_PLAIN {
        plain_reset(b);
    } else {
        hierarchical_reset(b);
    }
}

fn task_observe(b: u32) -> array<f32, MAX_DIM> {
    if tc.kind == TASK_PENDULUM {
        return pendulum_observe(b);
    } else if tc.kind == TASK_PLAIN {
        return plain_observe(b);
    }
    return hierarchical_observe(b);
}

// The actor–critic pair of sub-task `subtask` (the hierarchical tasks keep it in the state).
fn task_pair_of(b: u32, subtask: u32) -> u32 {
    if tc.kind == TASK_HIERARCHICAL {
        return hierarchical_pair_of(b, subtask);
    }
    return subtask;
}

fn task_advance(b: u32, action: array<f32, MAX_ACT>, subtask: u32, dt: f32) -> Transition {
    if tc.kind == TASK_PENDULUM {
        return pendulum_advance(b, action, dt);
    } else if tc.kind == TASK_PLAIN {
        return plain_advance(b, action, dt);
    }
    return hierarchical_advance(b, action, subtask, dt);
}

// Whether the task measures progress (Task::progress returns Some): the robot tasks.
fn task_has_progress() -> bool {
    return tc.kind != TASK_PENDULUM;
}

// The trial's progress (Task::progress): the peak head height's bits and the longest hold in
// control steps; zeros for a task that measures none.
fn task_progress(b: u32) -> vec2<u32> {
    if !task_has_progress() {
        return vec2<u32>(0u);
    }
    return plain_progress(b);
}
