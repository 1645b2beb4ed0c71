// Doya's pendulum swing-up. Mirrors src/task/pendulum.rs.
// Plant state words at `b`: [θ (unwrapped), ω, θ at trial start, t, time upright, success].

// std::f32::consts::PI as Rust rounds it.
const PI_F32: f32 = 3.1415927;

const PEND_THETA: u32 = 0u;
const PEND_OMEGA: u32 = 1u;
const PEND_THETA_START: u32 = 2u;
const PEND_TIME: u32 = 3u;
const PEND_UP_TIME: u32 = 4u;
const PEND_SUCCESS: u32 = 5u;
const PEND_LEN: u32 = 6u;

// f32::rem_euclid for y > 0: the remainder x − trunc(x/y)·y, computed exactly by fma as fmod
// is, then made non-negative.
fn rem_euclid(x: f32, y: f32) -> f32 {
    var r = fma(-trunc(x / y), y, x);
    if r < 0.0 {
        r += y;
    }
    return r;
}

// θ wrapped into [−π, π).
fn wrap(theta: f32) -> f32 {
    return rem_euclid(theta + PI_F32, 2.0 * PI_F32) - PI_F32;
}

fn pendulum_accel(theta: f32, omega: f32, u: f32) -> f32 {
    let ml2 = tc.mass * tc.length * tc.length;
    return (-tc.friction * omega + tc.mass * tc.gravity * tc.length * sin(theta) + u) / ml2;
}

fn pendulum_rk4(theta: f32, omega: f32, u: f32, h: f32) -> vec2<f32> {
    let k1t = omega;
    let k1w = pendulum_accel(theta, omega, u);
    let k2t = omega + 0.5 * h * k1w;
    let k2w = pendulum_accel(theta + 0.5 * h * k1t, k2t, u);
    let k3t = omega + 0.5 * h * k2w;
    let k3w = pendulum_accel(theta + 0.5 * h * k2t, k3t, u);
    let k4t = omega + h * k3w;
    let k4w = pendulum_accel(theta + h * k3t, k4t, u);
    return vec2<f32>(
        theta + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t),
        omega + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w),
    );
}

fn pendulum_reset(b: u32) {
    for (var k = 0u; k < PEND_LEN; k++) {
        set_state_f32(b + k, 0.0);
    }
    set_state_f32(b + PEND_THETA, tc.theta0);
    set_state_f32(b + PEND_THETA_START, tc.theta0);
}

fn pendulum_observe(b: u32) -> array<f32, MAX_DIM> {
    var obs: array<f32, MAX_DIM>;
    obs[0] = wrap(state_f32(b + PEND_THETA));
    obs[1] = state_f32(b + PEND_OMEGA);
    return obs;
}

fn pendulum_advance(b: u32, action: array<f32, MAX_ACT>, dt: f32) -> Transition {
    let u = clamp(action[0], -tc.u_max, tc.u_max);
    let n = tc.substeps;
    let h = dt / f32(n);
    var theta = state_f32(b + PEND_THETA);
    var omega = state_f32(b + PEND_OMEGA);
    var reward = 0.0;
    for (var k = 0u; k < n; k++) {
        let next = pendulum_rk4(theta, omega, u, h);
        theta = next.x;
        omega = next.y;
        reward += cos(theta);
    }
    reward /= f32(n);
    set_state_f32(b + PEND_THETA, theta);
    set_state_f32(b + PEND_OMEGA, omega);
    let t = state_f32(b + PEND_TIME) + dt;
    set_state_f32(b + PEND_TIME, t);
    if abs(wrap(theta)) < tc.upright {
        set_state_f32(b + PEND_UP_TIME, state_f32(b + PEND_UP_TIME) + dt);
    } else {
        set_state_f32(b + PEND_UP_TIME, 0.0);
    }
    if state_f32(b + PEND_UP_TIME) >= tc.hold_seconds - 0.5 * dt {
        set_state_f32(b + PEND_SUCCESS, 1.0);
    }
    var end = END_RUNNING;
    if abs(theta - state_f32(b + PEND_THETA_START)) > tc.over_rotation {
        end = END_FAILED;
    } else if t >= tc.trial_seconds - 0.5 * dt {
        end = END_TIMEOUT;
    }
    return Transition(reward, end, state_f32(b + PEND_SUCCESS) != 0.0);
}
