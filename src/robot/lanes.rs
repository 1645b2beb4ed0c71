//! The f32 plant on eight robots at once (structure of arrays, one SIMD lane per robot): the
//! equations of [`super::batch`], statement for statement, with every branch on data turned
//! into a per-lane select. The CPU backend's physics runs through it; `tests/robot_lanes.rs`
//! checks it against the scalar form robot by robot.
//!
//! Why: the scalar form leaves most of a core's vector units idle; Mesa's lavapipe runs the
//! same WGSL eight lanes wide and was measured 2.2× faster than the scalar CPU backend on the
//! same two cores (`standup bench --mode physics`, 4096 robots). With AVX2 (detected at run
//! time) each [`F8`] operation is one instruction; without it, two SSE instructions.
//!
//! All lanes share one [`Plant`]. Lanes are independent: a robot's result does not depend on
//! the other robots of its group, nor on the instruction set chosen (IEEE arithmetic, no
//! fused operations), so determinism is kept. sin and cos come from [`sin_cos`], a polynomial
//! that vectorises (the C library's `sincosf` does not); it differs from `sincosf` by a few
//! units in the last place, so lanes and the scalar form agree to about 1e-6, not bitwise.

use super::batch::{Plant, RobotState, FLAG_CONTACT, FLAG_FAIL_ON_KNEE, FLAG_GRAVITY};
use super::batch::{FLAG_SEMI_IMPLICIT, FLAG_SERVO, HEAD, HIP, KNEE, N_POINTS};
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// Robots per group.
pub const LANES: usize = 8;

/// Eight f32 lanes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[repr(C, align(32))]
pub struct F8(pub [f32; LANES]);

macro_rules! lanewise {
    ($tr:ident, $f:ident, $op:tt) => {
        impl $tr for F8 {
            type Output = F8;
            #[inline(always)]
            fn $f(self, o: F8) -> F8 {
                let mut r = [0.0; LANES];
                for l in 0..LANES {
                    r[l] = self.0[l] $op o.0[l];
                }
                F8(r)
            }
        }
        impl $tr<f32> for F8 {
            type Output = F8;
            #[inline(always)]
            fn $f(self, o: f32) -> F8 {
                let mut r = [0.0; LANES];
                for l in 0..LANES {
                    r[l] = self.0[l] $op o;
                }
                F8(r)
            }
        }
    };
}
lanewise!(Add, add, +);
lanewise!(Sub, sub, -);
lanewise!(Mul, mul, *);
lanewise!(Div, div, /);

impl Mul<F8> for f32 {
    type Output = F8;
    #[inline(always)]
    fn mul(self, o: F8) -> F8 {
        o * self
    }
}

impl Neg for F8 {
    type Output = F8;
    #[inline(always)]
    fn neg(self) -> F8 {
        self * -1.0
    }
}

impl AddAssign for F8 {
    #[inline(always)]
    fn add_assign(&mut self, o: F8) {
        *self = *self + o;
    }
}

impl SubAssign for F8 {
    #[inline(always)]
    fn sub_assign(&mut self, o: F8) {
        *self = *self - o;
    }
}

/// Per-lane conditions.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct M8(pub [bool; LANES]);

impl F8 {
    #[inline(always)]
    pub fn splat(v: f32) -> F8 {
        F8([v; LANES])
    }
    #[inline(always)]
    fn map(self, f: impl Fn(f32) -> f32) -> F8 {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = f(self.0[l]);
        }
        F8(r)
    }
    #[inline(always)]
    fn zip(self, o: F8, f: impl Fn(f32, f32) -> f32) -> F8 {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = f(self.0[l], o.0[l]);
        }
        F8(r)
    }
    #[inline(always)]
    pub fn max(self, o: F8) -> F8 {
        self.zip(o, |a, b| if a > b { a } else { b })
    }
    #[inline(always)]
    pub fn min(self, o: F8) -> F8 {
        self.zip(o, |a, b| if a < b { a } else { b })
    }
    #[inline(always)]
    pub fn clamp(self, lo: F8, hi: F8) -> F8 {
        self.max(lo).min(hi)
    }
    #[inline(always)]
    pub fn lt(self, o: F8) -> M8 {
        let mut m = [false; LANES];
        for l in 0..LANES {
            m[l] = self.0[l] < o.0[l];
        }
        M8(m)
    }
    #[inline(always)]
    pub fn gt(self, o: F8) -> M8 {
        o.lt(self)
    }
    #[inline(always)]
    pub fn abs(self) -> F8 {
        self.map(f32::abs)
    }
}

impl M8 {
    /// Lane-wise `if self { a } else { b }`.
    #[inline(always)]
    pub fn select(self, a: F8, b: F8) -> F8 {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            r[l] = if self.0[l] { a.0[l] } else { b.0[l] };
        }
        F8(r)
    }
    #[inline(always)]
    fn any(self) -> bool {
        self.0.iter().any(|&b| b)
    }
}

/// sin and cos of one angle: reduction by quarter turns (π/2 in three parts, Cody–Waite, exact
/// for |x| < 2000 rad), then the minimax polynomials of the Cephes `sinf`/`cosf` on
/// [−π/4, π/4]. Absolute error below 2e-7 for |x| < 100 rad (tested).
#[inline(always)]
pub fn sin_cos(x: f32) -> (f32, f32) {
    const DP1: f32 = 1.570_312_5;
    const DP2: f32 = 4.837_513e-4;
    const DP3: f32 = 7.549_79e-8;
    let half = if x < 0.0 { -0.5 } else { 0.5 };
    let q = (x * std::f32::consts::FRAC_2_PI + half) as i32;
    let qf = q as f32;
    let r = ((x - qf * DP1) - qf * DP2) - qf * DP3;
    let z = r * r;
    let sin_r = r + r * z * (-1.666_665_5e-1 + z * (8.332_161e-3 + z * -1.951_529_6e-4));
    let cos_r =
        1.0 - 0.5 * z + z * z * (4.166_664_6e-2 + z * (-1.388_731_6e-3 + z * 2.443_315_7e-5));
    let (s, c) = if q & 1 != 0 {
        (cos_r, sin_r)
    } else {
        (sin_r, cos_r)
    };
    let s = if q & 2 != 0 { -s } else { s };
    let c = if (q + 1) & 2 != 0 { -c } else { c };
    (s, c)
}

#[inline(always)]
fn sin_cos8(x: F8) -> (F8, F8) {
    let mut s = [0.0; LANES];
    let mut c = [0.0; LANES];
    for l in 0..LANES {
        (s[l], c[l]) = sin_cos(x.0[l]);
    }
    (F8(s), F8(c))
}

/// Eight robots' state, one lane each.
#[derive(Clone, Copy, Debug, Default)]
pub struct Group {
    pub q: [F8; 5],
    pub qd: [F8; 5],
    pub anchor: [F8; 5],
    pub touching: [u32; LANES],
    pub touched: [u32; LANES],
    pub failure: [u32; LANES],
    pub hip_lifted: [u32; LANES],
    pub tau: [F8; 2],
}

impl Group {
    /// Gather up to eight robots (missing lanes repeat the last robot and are not scattered).
    pub fn gather(states: &[RobotState]) -> Group {
        let mut g = Group::default();
        for l in 0..LANES {
            let s = &states[l.min(states.len() - 1)];
            for k in 0..5 {
                g.q[k].0[l] = s.q[k];
                g.qd[k].0[l] = s.qd[k];
                g.anchor[k].0[l] = s.anchor[k];
            }
            g.touching[l] = s.touching;
            g.touched[l] = s.touched;
            g.failure[l] = s.failure;
            g.hip_lifted[l] = s.hip_lifted;
            g.tau[0].0[l] = s.tau[0];
            g.tau[1].0[l] = s.tau[1];
        }
        g
    }

    /// Write the lanes back to `states` (as many as there are).
    pub fn scatter(&self, states: &mut [RobotState]) {
        for (l, s) in states.iter_mut().enumerate().take(LANES) {
            for k in 0..5 {
                s.q[k] = self.q[k].0[l];
                s.qd[k] = self.qd[k].0[l];
                s.anchor[k] = self.anchor[k].0[l];
            }
            s.touching = self.touching[l];
            s.touched = self.touched[l];
            s.failure = self.failure[l];
            s.hip_lifted = self.hip_lifted[l];
            s.tau = [self.tau[0].0[l], self.tau[1].0[l]];
        }
    }
}

#[derive(Clone, Copy)]
struct Trig {
    s: [F8; 3],
    c: [F8; 3],
}

#[inline(always)]
fn trig_of(q: &[F8; 5]) -> Trig {
    let (s0, c0) = sin_cos8(q[2]);
    let (s1, c1) = sin_cos8(q[3]);
    let (s2, c2) = sin_cos8(q[4]);
    Trig {
        s: [s0, s1, s2],
        c: [c0, c1, c2],
    }
}

/// Position, velocity and angular Jacobian columns of contact point i (as `batch`).
#[inline(always)]
fn point_kinematics(pl: &Plant, q: &[F8; 5], qd: &[F8; 5], tr: &Trig, i: usize) -> [F8; 10] {
    let z = F8::splat(0.0);
    if i < 2 {
        let s = if i == 0 { 1.0 } else { -1.0 };
        let jx0 = s * pl.half_width * tr.s[0];
        let jy0 = s * pl.half_width * tr.c[0];
        let px = q[0] - s * pl.half_width * tr.c[0];
        let py = q[1] + s * pl.half_width * tr.s[0];
        return [
            px,
            py,
            qd[0] + jx0 * qd[2],
            qd[1] + jy0 * qd[2],
            jx0,
            z,
            z,
            jy0,
            z,
            z,
        ];
    }
    let a = [
        pl.len_s,
        if i >= 3 { pl.len_h } else { 0.0 },
        if i >= 4 { pl.len_t } else { 0.0 },
    ];
    let (mut px, mut py, mut vx, mut vy) = (q[0], q[1], qd[0], qd[1]);
    let mut jx = [z; 3];
    let mut jy = [z; 3];
    for j in 0..3 {
        px += a[j] * tr.s[j];
        py += a[j] * tr.c[j];
        jx[j] = a[j] * tr.c[j];
        jy[j] = -(a[j] * tr.s[j]);
        vx += jx[j] * qd[2 + j];
        vy += jy[j] * qd[2 + j];
    }
    [px, py, vx, vy, jx[0], jx[1], jx[2], jy[0], jy[1], jy[2]]
}

#[inline(always)]
fn point_heights(pl: &Plant, q: &[F8; 5], tr: &Trig) -> [F8; N_POINTS] {
    let knee = q[1] + pl.len_s * tr.c[0];
    let hip = knee + pl.len_h * tr.c[1];
    [
        q[1] + pl.half_width * tr.s[0],
        q[1] - pl.half_width * tr.s[0],
        knee,
        hip,
        hip + pl.len_t * tr.c[2],
    ]
}

#[inline(always)]
fn stop_torque(pl: &Plant, theta: F8, theta_dot: F8, lo: f32, hi: f32) -> F8 {
    let z = F8::splat(0.0);
    let above = (-pl.stop_stiffness * (theta - hi) - pl.stop_damping * theta_dot).min(z);
    let below = (-pl.stop_stiffness * (theta - lo) - pl.stop_damping * theta_dot).max(z);
    theta
        .gt(F8::splat(hi))
        .select(above, theta.lt(F8::splat(lo)).select(below, z))
}

#[inline(always)]
fn bits(touching: &[u32; LANES], bit: u32) -> M8 {
    let mut m = [false; LANES];
    for l in 0..LANES {
        m[l] = touching[l] & bit != 0;
    }
    M8(m)
}

/// q̈ and the servo torque, as `batch::acceleration`.
#[inline(always)]
fn acceleration(
    pl: &Plant,
    q: &[F8; 5],
    qd: &[F8; 5],
    anchor: &[F8; 5],
    touching: &[u32; LANES],
    target: [F8; 2],
) -> ([F8; 5], [F8; 2]) {
    let tr = trig_of(q);
    let z = F8::splat(0.0);
    let g = if pl.flags & FLAG_GRAVITY != 0 {
        pl.gravity
    } else {
        0.0
    };
    let theta = [q[4] - q[3], q[3] - q[2]];
    let theta_dot = [qd[4] - qd[3], qd[3] - qd[2]];
    let servo = if pl.flags & FLAG_SERVO != 0 {
        let hip_max = F8::splat(pl.hip_torque_max);
        let knee_max = F8::splat(pl.knee_torque_max);
        [
            (pl.hip_kp * (target[0] - theta[0]) - pl.hip_kd * theta_dot[0])
                .clamp(-hip_max, hip_max),
            (pl.knee_kp * (target[1] - theta[1]) - pl.knee_kd * theta_dot[1])
                .clamp(-knee_max, knee_max),
        ]
    } else {
        [z, z]
    };
    let tau1 = servo[0] + stop_torque(pl, theta[0], theta_dot[0], pl.hip_min, pl.hip_max);
    let tau2 = servo[1] + stop_torque(pl, theta[1], theta_dot[1], pl.knee_min, pl.knee_max);
    let c = [pl.c_s, pl.c_h, pl.c_t];
    let d = [
        [pl.d_ss, pl.d_sh, pl.d_st],
        [pl.d_sh, pl.d_hh, pl.d_ht],
        [pl.d_st, pl.d_ht, pl.d_tt],
    ];
    let e = [
        [pl.e_ss, pl.e_sh, pl.e_st],
        [pl.e_sh, pl.e_hh, pl.e_ht],
        [pl.e_st, pl.e_ht, pl.e_tt],
    ];
    let mut f = [z, z, -tau2, tau2 - tau1, tau1];
    let mut schur = [[z; 3]; 3];
    for j in 0..3 {
        let w2 = qd[2 + j] * qd[2 + j];
        f[0] += c[j] * tr.s[j] * w2;
        f[1] += c[j] * tr.c[j] * w2;
        f[2 + j] += g * c[j] * tr.s[j];
        for k in 0..3 {
            let cos_jk = tr.c[j] * tr.c[k] + tr.s[j] * tr.s[k];
            let sin_jk = tr.s[j] * tr.c[k] - tr.c[j] * tr.s[k];
            f[2 + j] -= d[j][k] * sin_jk * qd[2 + k] * qd[2 + k];
            schur[j][k] = e[j][k] * cos_jk;
        }
    }
    f[1] -= F8::splat(pl.total_mass * g);
    if pl.flags & FLAG_CONTACT != 0 {
        let heights = point_heights(pl, q, &tr);
        for i in 0..N_POINTS {
            let down = heights[i].lt(z);
            if !down.any() {
                continue;
            }
            let k = point_kinematics(pl, q, qd, &tr, i);
            let [px, py, vx, vy, jx0, jx1, jx2, jy0, jy1, jy2] = k;
            let f_n = (-pl.contact_stiffness * py - pl.contact_damping * vy).max(z);
            let a = bits(touching, 1 << i).select(anchor[i], px);
            let limit = pl.friction * f_n;
            let f_t =
                (-pl.friction_stiffness * (px - a) - pl.friction_damping * vx).clamp(-limit, limit);
            // Lanes whose point is above the ground add nothing.
            let f_n = down.select(f_n, z);
            let f_t = down.select(f_t, z);
            f[0] += f_t;
            f[1] += f_n;
            let jx = [jx0, jx1, jx2];
            let jy = [jy0, jy1, jy2];
            for j in 0..3 {
                f[2 + j] += jx[j] * f_t + jy[j] * f_n;
            }
        }
    }
    let inv_m = 1.0 / pl.total_mass;
    let mut r = [z; 3];
    for j in 0..3 {
        r[j] = f[2 + j] - c[j] * inv_m * (tr.c[j] * f[0] - tr.s[j] * f[1]);
    }
    let s = &schur;
    let a00 = s[1][1] * s[2][2] - s[1][2] * s[1][2];
    let a01 = s[0][2] * s[1][2] - s[0][1] * s[2][2];
    let a02 = s[0][1] * s[1][2] - s[0][2] * s[1][1];
    let a11 = s[0][0] * s[2][2] - s[0][2] * s[0][2];
    let a12 = s[0][2] * s[0][1] - s[0][0] * s[1][2];
    let a22 = s[0][0] * s[1][1] - s[0][1] * s[0][1];
    let inv_det = F8::splat(1.0) / (s[0][0] * a00 + s[0][1] * a01 + s[0][2] * a02);
    let acc = [
        (a00 * r[0] + a01 * r[1] + a02 * r[2]) * inv_det,
        (a01 * r[0] + a11 * r[1] + a12 * r[2]) * inv_det,
        (a02 * r[0] + a12 * r[1] + a22 * r[2]) * inv_det,
    ];
    let mut ax = f[0];
    let mut ay = f[1];
    for j in 0..3 {
        ax -= c[j] * tr.c[j] * acc[j];
        ay += c[j] * tr.s[j] * acc[j];
    }
    ([ax * inv_m, ay * inv_m, acc[0], acc[1], acc[2]], servo)
}

/// Anchors and fall bookkeeping after a sub-step, as `batch::after_substep`.
#[inline(always)]
fn after_substep(pl: &Plant, g: &mut Group) {
    let tr = trig_of(&g.q);
    let mut touching = [0u32; LANES];
    if pl.flags & FLAG_CONTACT != 0 {
        let heights = point_heights(pl, &g.q, &tr);
        for i in 0..N_POINTS {
            let down = heights[i].lt(F8::splat(0.0));
            if !down.any() {
                continue;
            }
            let [px, py, vx, vy, ..] = point_kinematics(pl, &g.q, &g.qd, &tr, i);
            let bit = 1u32 << i;
            for l in 0..LANES {
                if !down.0[l] {
                    continue;
                }
                touching[l] |= bit;
                if g.touching[l] & bit == 0 {
                    g.anchor[i].0[l] = px.0[l];
                    continue;
                }
                let f_n = (-pl.contact_stiffness * py.0[l] - pl.contact_damping * vy.0[l]).max(0.0);
                let limit = pl.friction * f_n;
                let f_t = -pl.friction_stiffness * (px.0[l] - g.anchor[i].0[l])
                    - pl.friction_damping * vx.0[l];
                if f_t.abs() > limit {
                    let f_c = if f_t > 0.0 { limit } else { -limit };
                    g.anchor[i].0[l] =
                        px.0[l] + (f_c + pl.friction_damping * vx.0[l]) / pl.friction_stiffness;
                }
            }
        }
    }
    let hip_y = g.q[1] + pl.len_s * tr.c[0] + pl.len_h * tr.c[1];
    for l in 0..LANES {
        g.touching[l] = touching[l];
        g.touched[l] |= touching[l];
        let mut fall = touching[l] & HEAD;
        if g.hip_lifted[l] != 0 {
            fall |= touching[l] & HIP;
        }
        if pl.flags & FLAG_FAIL_ON_KNEE != 0 {
            fall |= touching[l] & KNEE;
        }
        g.failure[l] |= fall;
        if hip_y.0[l] > pl.hip_lift_height {
            g.hip_lifted[l] = 1;
        }
    }
}

/// One physics sub-step of the group, as `batch::substep`.
#[inline(always)]
fn substep(pl: &Plant, g: &mut Group, target: [F8; 2]) {
    let h = pl.dt_sim;
    if pl.flags & FLAG_SEMI_IMPLICIT != 0 {
        let (a, tau) = acceleration(pl, &g.q, &g.qd, &g.anchor, &g.touching, target);
        for i in 0..5 {
            g.qd[i] += a[i] * h;
            g.q[i] += g.qd[i] * h;
        }
        g.tau = tau;
    } else {
        let (q0, v0) = (g.q, g.qd);
        let (a1, tau) = acceleration(pl, &q0, &v0, &g.anchor, &g.touching, target);
        let mut q1 = q0;
        let mut v1 = v0;
        for i in 0..5 {
            q1[i] = q0[i] + 0.5 * h * v0[i];
            v1[i] = v0[i] + 0.5 * h * a1[i];
        }
        let (a2, _) = acceleration(pl, &q1, &v1, &g.anchor, &g.touching, target);
        let mut q2 = q0;
        let mut v2 = v0;
        for i in 0..5 {
            q2[i] = q0[i] + 0.5 * h * v1[i];
            v2[i] = v0[i] + 0.5 * h * a2[i];
        }
        let (a3, _) = acceleration(pl, &q2, &v2, &g.anchor, &g.touching, target);
        let mut q3 = q0;
        let mut v3 = v0;
        for i in 0..5 {
            q3[i] = q0[i] + h * v2[i];
            v3[i] = v0[i] + h * a3[i];
        }
        let (a4, _) = acceleration(pl, &q3, &v3, &g.anchor, &g.touching, target);
        for i in 0..5 {
            g.q[i] = q0[i] + (h / 6.0) * (v0[i] + 2.0 * v1[i] + 2.0 * v2[i] + v3[i]);
            g.qd[i] = v0[i] + (h / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
        }
        g.tau = tau;
    }
    after_substep(pl, g);
}

#[inline(always)]
fn advance_group_body(pl: &Plant, g: &mut Group, target: [F8; 2], n: u32) {
    for _ in 0..n {
        substep(pl, g, target);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn advance_group_avx2(pl: &Plant, g: &mut Group, target: [F8; 2], n: u32) {
    advance_group_body(pl, g, target, n)
}

/// Advance a group `n` sub-steps holding per-lane set-points.
pub fn advance_group(pl: &Plant, g: &mut Group, target: [F8; 2], n: u32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { advance_group_avx2(pl, g, target, n) };
            return;
        }
    }
    advance_group_body(pl, g, target, n)
}

/// Advance up to eight robots sharing `pl`, each with its own set-points, `n` sub-steps.
pub fn advance(pl: &Plant, states: &mut [RobotState], targets: &[[f32; 2]], n: u32) {
    debug_assert!(!states.is_empty() && states.len() <= LANES && targets.len() == states.len());
    let mut g = Group::gather(states);
    let mut t = [F8::default(); 2];
    for l in 0..LANES {
        let k = l.min(targets.len() - 1);
        t[0].0[l] = targets[k][0];
        t[1].0[l] = targets[k][1];
    }
    advance_group(pl, &mut g, t, n);
    g.scatter(states);
}

#[cfg(test)]
mod tests {
    use super::sin_cos;

    #[test]
    fn sin_cos_matches_the_library_over_many_turns() {
        let mut worst = 0.0f64;
        for i in -200_000..=200_000 {
            let x = i as f32 * 5e-4; // −100 … 100 rad
            let (s, c) = sin_cos(x);
            let xd = x as f64;
            worst = worst
                .max((s as f64 - xd.sin()).abs())
                .max((c as f64 - xd.cos()).abs());
        }
        assert!(worst < 2e-7, "worst error {worst:e}");
    }
}
