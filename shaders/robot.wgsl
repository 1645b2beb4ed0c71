// The plant: equations of motion, PD servo, soft joint stops, ground contact, integrator.
// Mirrors src/robot/batch.rs line by line (same names, same order of operations).

const N_POINTS: u32 = 5u;
const HEEL: u32 = 1u;
const TOE: u32 = 2u;
const KNEE: u32 = 4u;
const HIP: u32 = 8u;
const HEAD: u32 = 16u;

const FLAG_GRAVITY: u32 = 1u;
const FLAG_CONTACT: u32 = 2u;
const FLAG_SERVO: u32 = 4u;
const FLAG_SEMI_IMPLICIT: u32 = 8u;
const FLAG_FAIL_ON_KNEE: u32 = 16u;

struct Plant {
    len_s: f32,
    len_h: f32,
    len_t: f32,
    half_width: f32,
    total_mass: f32,
    c_s: f32,
    c_h: f32,
    c_t: f32,
    d_ss: f32,
    d_hh: f32,
    d_tt: f32,
    d_sh: f32,
    d_st: f32,
    d_ht: f32,
    e_ss: f32,
    e_hh: f32,
    e_tt: f32,
    e_sh: f32,
    e_st: f32,
    e_ht: f32,
    gravity: f32,
    dt_sim: f32,
    hip_kp: f32,
    knee_kp: f32,
    hip_kd: f32,
    knee_kd: f32,
    hip_torque_max: f32,
    knee_torque_max: f32,
    hip_min: f32,
    hip_max: f32,
    knee_min: f32,
    knee_max: f32,
    stop_stiffness: f32,
    stop_damping: f32,
    contact_stiffness: f32,
    contact_damping: f32,
    friction_stiffness: f32,
    friction_damping: f32,
    friction: f32,
    hip_lift_height: f32,
    flags: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct RobotState {
    q: array<f32, 5>,
    qd: array<f32, 5>,
    anchor: array<f32, 5>,
    touching: u32,
    touched: u32,
    failure: u32,
    hip_lifted: u32,
    tau: array<f32, 2>,
    _pad: u32,
}

struct Trig {
    s: array<f32, 3>,
    c: array<f32, 3>,
}

// (sin x, cos x) as `batch::sincos_fast`: x = n·π/2 + r, Cephes' polynomials on r, the
// quadrant's signs; the built-in sin and cos beyond SINCOS_FAST_MAX.
const SINCOS_FAST_MAX: f32 = 8192.0;
const FRAC_2_PI: f32 = 0.63661977236758134;
const PIO2_1: f32 = 1.5707964;
const PIO2_2: f32 = -4.371139e-8;
const PIO2_3: f32 = -1.7158834e-15;
const SIN_P0: f32 = -1.9515296e-4;
const SIN_P1: f32 = 8.332161e-3;
const SIN_P2: f32 = -1.6666655e-1;
const COS_P0: f32 = 2.4433157e-5;
const COS_P1: f32 = -1.3887316e-3;
const COS_P2: f32 = 4.1666646e-2;

fn sincos_fast(x: f32) -> vec2<f32> {
    if abs(x) > SINCOS_FAST_MAX {
        return vec2<f32>(sin(x), cos(x));
    }
    let n = round(x * FRAC_2_PI);
    var r = fma(-n, PIO2_1, x);
    r = fma(-n, PIO2_2, r);
    r = fma(-n, PIO2_3, r);
    let z = r * r;
    let ps = fma(fma(SIN_P0, z, SIN_P1), z, SIN_P2);
    let sin_r = fma(ps * z, r, r);
    let pc = fma(fma(COS_P0, z, COS_P1), z, COS_P2);
    let cos_r = fma(pc * z, z, fma(-0.5, z, 1.0));
    let q = i32(n) & 3;
    var sc = select(vec2<f32>(sin_r, cos_r), vec2<f32>(cos_r, -sin_r), (q & 1) != 0);
    sc = select(sc, -sc, (q & 2) != 0);
    return sc;
}

fn trig_of(q: array<f32, 5>) -> Trig {
    var tr: Trig;
    for (var j = 0u; j < 3u; j++) {
        let sc = sincos_fast(q[2u + j]);
        tr.s[j] = sc.x;
        tr.c[j] = sc.y;
    }
    return tr;
}

struct PointKin {
    px: f32,
    py: f32,
    vx: f32,
    vy: f32,
    jx: array<f32, 3>,
    jy: array<f32, 3>,
}

fn point_heights(pl: Plant, q: array<f32, 5>, tr: Trig) -> array<f32, 5> {
    let knee = q[1] + pl.len_s * tr.c[0];
    let hip = knee + pl.len_h * tr.c[1];
    return array<f32, 5>(
        q[1] + pl.half_width * tr.s[0],
        q[1] - pl.half_width * tr.s[0],
        knee,
        hip,
        hip + pl.len_t * tr.c[2],
    );
}

fn point_kinematics(pl: Plant, q: array<f32, 5>, qd: array<f32, 5>, tr: Trig, i: u32) -> PointKin {
    var k: PointKin;
    if i < 2u {
        // Heel (i = 0) and toe (i = 1): p = foot ∓ (w/2) t(φS), ∂p/∂φS = ±(w/2) e(φS).
        let s = select(-1.0, 1.0, i == 0u);
        k.jx[0] = s * pl.half_width * tr.s[0];
        k.jy[0] = s * pl.half_width * tr.c[0];
        k.px = q[0] - s * pl.half_width * tr.c[0];
        k.py = q[1] + s * pl.half_width * tr.s[0];
        k.vx = qd[0] + k.jx[0] * qd[2];
        k.vy = qd[1] + k.jy[0] * qd[2];
        return k;
    }
    // Knee (2), hip (3), head (4): p = foot + Σ_j a_j e(φj), ∂p/∂φj = a_j t(φj).
    let a = array<f32, 3>(
        pl.len_s,
        select(0.0, pl.len_h, i >= 3u),
        select(0.0, pl.len_t, i >= 4u),
    );
    k.px = q[0];
    k.py = q[1];
    k.vx = qd[0];
    k.vy = qd[1];
    for (var j = 0u; j < 3u; j++) {
        k.px += a[j] * tr.s[j];
        k.py += a[j] * tr.c[j];
        k.jx[j] = a[j] * tr.c[j];
        k.jy[j] = -a[j] * tr.s[j];
        k.vx += k.jx[j] * qd[2u + j];
        k.vy += k.jy[j] * qd[2u + j];
    }
    return k;
}

fn servo_torque(pl: Plant, theta: vec2<f32>, theta_dot: vec2<f32>, set_point: vec2<f32>) -> vec2<f32> {
    let t1 = clamp(pl.hip_kp * (set_point.x - theta.x) - pl.hip_kd * theta_dot.x,
        -pl.hip_torque_max, pl.hip_torque_max);
    let t2 = clamp(pl.knee_kp * (set_point.y - theta.y) - pl.knee_kd * theta_dot.y,
        -pl.knee_torque_max, pl.knee_torque_max);
    return vec2<f32>(t1, t2);
}

fn stop_torque(pl: Plant, theta: f32, theta_dot: f32, lo: f32, hi: f32) -> f32 {
    if theta > hi {
        return min(-pl.stop_stiffness * (theta - hi) - pl.stop_damping * theta_dot, 0.0);
    } else if theta < lo {
        return max(-pl.stop_stiffness * (theta - lo) - pl.stop_damping * theta_dot, 0.0);
    }
    return 0.0;
}

fn solve_spd3(s: array<array<f32, 3>, 3>, r: array<f32, 3>) -> array<f32, 3> {
    let a00 = s[1][1] * s[2][2] - s[1][2] * s[1][2];
    let a01 = s[0][2] * s[1][2] - s[0][1] * s[2][2];
    let a02 = s[0][1] * s[1][2] - s[0][2] * s[1][1];
    let a11 = s[0][0] * s[2][2] - s[0][2] * s[0][2];
    let a12 = s[0][2] * s[0][1] - s[0][0] * s[1][2];
    let a22 = s[0][0] * s[1][1] - s[0][1] * s[0][1];
    let inv_det = 1.0 / (s[0][0] * a00 + s[0][1] * a01 + s[0][2] * a02);
    return array<f32, 3>(
        (a00 * r[0] + a01 * r[1] + a02 * r[2]) * inv_det,
        (a01 * r[0] + a11 * r[1] + a12 * r[2]) * inv_det,
        (a02 * r[0] + a12 * r[1] + a22 * r[2]) * inv_det,
    );
}

struct Accel {
    a: array<f32, 5>,
    servo: vec2<f32>,
}

fn acceleration(pl: Plant, q: array<f32, 5>, qd: array<f32, 5>, anchor: array<f32, 5>,
                touching: u32, set_point: vec2<f32>) -> Accel {
    let tr = trig_of(q);
    let g = select(0.0, pl.gravity, (pl.flags & FLAG_GRAVITY) != 0u);
    let theta = vec2<f32>(q[4] - q[3], q[3] - q[2]);
    let theta_dot = vec2<f32>(qd[4] - qd[3], qd[3] - qd[2]);
    var servo = vec2<f32>(0.0, 0.0);
    if (pl.flags & FLAG_SERVO) != 0u {
        servo = servo_torque(pl, theta, theta_dot, set_point);
    }
    let tau1 = servo.x + stop_torque(pl, theta.x, theta_dot.x, pl.hip_min, pl.hip_max);
    let tau2 = servo.y + stop_torque(pl, theta.y, theta_dot.y, pl.knee_min, pl.knee_max);

    let c = array<f32, 3>(pl.c_s, pl.c_h, pl.c_t);
    let d = array<array<f32, 3>, 3>(
        array<f32, 3>(pl.d_ss, pl.d_sh, pl.d_st),
        array<f32, 3>(pl.d_sh, pl.d_hh, pl.d_ht),
        array<f32, 3>(pl.d_st, pl.d_ht, pl.d_tt),
    );
    let e = array<array<f32, 3>, 3>(
        array<f32, 3>(pl.e_ss, pl.e_sh, pl.e_st),
        array<f32, 3>(pl.e_sh, pl.e_hh, pl.e_ht),
        array<f32, 3>(pl.e_st, pl.e_ht, pl.e_tt),
    );
    var f = array<f32, 5>(0.0, 0.0, -tau2, tau2 - tau1, tau1);
    // Angular block with the base eliminated (Schur complement): e_jk cos(φj − φk).
    var schur: array<array<f32, 3>, 3>;
    for (var j = 0u; j < 3u; j++) {
        let w2 = qd[2u + j] * qd[2u + j];
        f[0] += c[j] * tr.s[j] * w2;
        f[1] += c[j] * tr.c[j] * w2;
        f[2u + j] += g * c[j] * tr.s[j];
        for (var k = 0u; k < 3u; k++) {
            let cos_jk = tr.c[j] * tr.c[k] + tr.s[j] * tr.s[k];
            let sin_jk = tr.s[j] * tr.c[k] - tr.c[j] * tr.s[k];
            f[2u + j] -= d[j][k] * sin_jk * qd[2u + k] * qd[2u + k];
            schur[j][k] = e[j][k] * cos_jk;
        }
    }
    f[1] -= pl.total_mass * g;

    if (pl.flags & FLAG_CONTACT) != 0u {
        let heights = point_heights(pl, q, tr);
        for (var i = 0u; i < N_POINTS; i++) {
            if heights[i] >= 0.0 {
                continue;
            }
            let k = point_kinematics(pl, q, qd, tr, i);
            let f_n = max(-pl.contact_stiffness * k.py - pl.contact_damping * k.vy, 0.0);
            let a = select(k.px, anchor[i], (touching & (1u << i)) != 0u);
            let limit = pl.friction * f_n;
            let f_t = clamp(-pl.friction_stiffness * (k.px - a) - pl.friction_damping * k.vx,
                -limit, limit);
            f[0] += f_t;
            f[1] += f_n;
            for (var j = 0u; j < 3u; j++) {
                f[2u + j] += k.jx[j] * f_t + k.jy[j] * f_n;
            }
        }
    }
    let inv_m = 1.0 / pl.total_mass;
    var r: array<f32, 3>;
    for (var j = 0u; j < 3u; j++) {
        r[j] = f[2u + j] - c[j] * inv_m * (tr.c[j] * f[0] - tr.s[j] * f[1]);
    }
    let a = solve_spd3(schur, r);
    var ax = f[0];
    var ay = f[1];
    for (var j = 0u; j < 3u; j++) {
        ax -= c[j] * tr.c[j] * a[j];
        ay += c[j] * tr.s[j] * a[j];
    }
    var out: Accel;
    out.a = array<f32, 5>(ax * inv_m, ay * inv_m, a[0], a[1], a[2]);
    out.servo = servo;
    return out;
}

fn after_substep(pl: Plant, st: ptr<function, RobotState>) {
    let tr = trig_of((*st).q);
    var touching = 0u;
    if (pl.flags & FLAG_CONTACT) != 0u {
        let heights = point_heights(pl, (*st).q, tr);
        for (var i = 0u; i < N_POINTS; i++) {
            if heights[i] >= 0.0 {
                continue;
            }
            let k = point_kinematics(pl, (*st).q, (*st).qd, tr, i);
            let bit = 1u << i;
            touching |= bit;
            if ((*st).touching & bit) == 0u {
                (*st).anchor[i] = k.px;
                continue;
            }
            let f_n = max(-pl.contact_stiffness * k.py - pl.contact_damping * k.vy, 0.0);
            let limit = pl.friction * f_n;
            let f_t = -pl.friction_stiffness * (k.px - (*st).anchor[i]) - pl.friction_damping * k.vx;
            if abs(f_t) > limit {
                let f_c = select(-limit, limit, f_t > 0.0);
                (*st).anchor[i] = k.px + (f_c + pl.friction_damping * k.vx) / pl.friction_stiffness;
            }
        }
    }
    (*st).touching = touching;
    (*st).touched |= touching;
    var fall = touching & HEAD;
    if (*st).hip_lifted != 0u {
        fall |= touching & HIP;
    }
    if (pl.flags & FLAG_FAIL_ON_KNEE) != 0u {
        fall |= touching & KNEE;
    }
    (*st).failure |= fall;
    let hip_y = (*st).q[1] + pl.len_s * tr.c[0] + pl.len_h * tr.c[1];
    if hip_y > pl.hip_lift_height {
        (*st).hip_lifted = 1u;
    }
}

fn substep(pl: Plant, st: ptr<function, RobotState>, set_point: vec2<f32>) {
    let h = pl.dt_sim;
    if (pl.flags & FLAG_SEMI_IMPLICIT) != 0u {
        let acc = acceleration(pl, (*st).q, (*st).qd, (*st).anchor, (*st).touching, set_point);
        for (var i = 0u; i < 5u; i++) {
            (*st).qd[i] += acc.a[i] * h;
            (*st).q[i] += (*st).qd[i] * h;
        }
        (*st).tau = array<f32, 2>(acc.servo.x, acc.servo.y);
    } else {
        let q0 = (*st).q;
        let v0 = (*st).qd;
        let acc1 = acceleration(pl, q0, v0, (*st).anchor, (*st).touching, set_point);
        let a1 = acc1.a;
        var q1 = q0;
        var v1 = v0;
        for (var i = 0u; i < 5u; i++) {
            q1[i] = q0[i] + 0.5 * h * v0[i];
            v1[i] = v0[i] + 0.5 * h * a1[i];
        }
        let a2 = acceleration(pl, q1, v1, (*st).anchor, (*st).touching, set_point).a;
        var q2 = q0;
        var v2 = v0;
        for (var i = 0u; i < 5u; i++) {
            q2[i] = q0[i] + 0.5 * h * v1[i];
            v2[i] = v0[i] + 0.5 * h * a2[i];
        }
        let a3 = acceleration(pl, q2, v2, (*st).anchor, (*st).touching, set_point).a;
        var q3 = q0;
        var v3 = v0;
        for (var i = 0u; i < 5u; i++) {
            q3[i] = q0[i] + h * v2[i];
            v3[i] = v0[i] + h * a3[i];
        }
        let a4 = acceleration(pl, q3, v3, (*st).anchor, (*st).touching, set_point).a;
        for (var i = 0u; i < 5u; i++) {
            (*st).q[i] = q0[i] + (h / 6.0) * (v0[i] + 2.0 * v1[i] + 2.0 * v2[i] + v3[i]);
            (*st).qd[i] = v0[i] + (h / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
        }
        (*st).tau = array<f32, 2>(acc1.servo.x, acc1.servo.y);
    }
    after_substep(pl, st);
}

fn advance(pl: Plant, st: ptr<function, RobotState>, set_point: vec2<f32>, n: u32) {
    for (var k = 0u; k < n; k++) {
        substep(pl, st, set_point);
    }
}

// What the learners and logs read off the state (docs/model.md §3.1).
struct Observation {
    theta1: f32,
    dtheta1: f32,
    theta2: f32,
    dtheta2: f32,
    pitch: f32,
    dpitch: f32,
    com_offset: f32,
    com_offset_rate: f32,
    com_x: f32,
    com_y: f32,
    head_height: f32,
    hip_height: f32,
}

fn observe(pl: Plant, st: RobotState) -> Observation {
    let tr = trig_of(st.q);
    let c = array<f32, 3>(pl.c_s, pl.c_h, pl.c_t);
    var sx = 0.0;
    var sy = 0.0;
    var sv = 0.0;
    for (var j = 0u; j < 3u; j++) {
        sx += c[j] * tr.s[j];
        sy += c[j] * tr.c[j];
        sv += c[j] * tr.c[j] * st.qd[2u + j];
    }
    let d = sx / pl.total_mass;
    let hip_height = st.q[1] + pl.len_s * tr.c[0] + pl.len_h * tr.c[1];
    var o: Observation;
    o.theta1 = st.q[4] - st.q[3];
    o.dtheta1 = st.qd[4] - st.qd[3];
    o.theta2 = st.q[3] - st.q[2];
    o.dtheta2 = st.qd[3] - st.qd[2];
    o.pitch = st.q[2];
    o.dpitch = st.qd[2];
    o.com_offset = d;
    o.com_offset_rate = sv / pl.total_mass;
    o.com_x = st.q[0] + d;
    o.com_y = st.q[1] + sy / pl.total_mass;
    o.head_height = hip_height + pl.len_t * tr.c[2];
    o.hip_height = hip_height;
    return o;
}
