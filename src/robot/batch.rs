//! The f32 batched form of the plant: the equations of `reference.rs`, written over plain
//! `Pod` structs so that population buffers hold them directly. `shaders/robot.wgsl` computes
//! the same equations with the same names and order of operations; where this file selects
//! between values both computed (its lane form, below), the shader branches.
//!
//! Differences from the reference, all for speed and none in the equations: cos(φj − φk) and
//! sin(φj − φk) come from the angle-sum identities on the three sin/cos pairs; the 5×5 system
//! is solved through its 3×3 Schur complement (the base coordinates eliminated); contact anchors are stored as a value plus
//! a bit in `touching` instead of an `Option`.
//!
//! ## Integrator (measured: `cargo test --release --test it robot_integrator -- --nocapture`,
//! `cargo bench --bench physics`)
//! RK4 at dt_sim = 1 ms is the default. Measured on the default model, in f64:
//! * free flight with gravity, 2 s: relative energy drift RK4 1.1e-14, semi-implicit Euler
//!   3.5e-3;
//! * seated start, 0.5 s settle and 2 s of a fast servo swing with contacts, stick and slip,
//!   against RK4 at 0.1 ms: largest joint/pitch angle error RK4 1 ms 6.3e-4 rad (0.5 ms:
//!   2.4e-4), semi-implicit Euler 1 ms 1.8e-3 rad (0.25 ms, the same cost as RK4 at 1 ms:
//!   4.6e-4). Contact switching limits both methods to low order, so with contacts the two
//!   are close at equal cost; in the smooth phases RK4 is far better;
//! * cost (criterion `batched_substep`, 1024 robots, one thread, medians): RK4 270 ns and
//!   semi-implicit Euler 129 ns per robot-sub-step on an idle machine (ratio 2.1); 1.29 µs
//!   and 0.48 µs when the other core was busy (ratio 2.7).
//!
//! The equations are written once, over a number type ([`super::lane::Lane`]): `f32` for one
//! robot ([`advance`]) or [`F8`] for eight side by side in the lanes of a vector
//! ([`advance_lanes`]), with the equations' branches as selects between values both computed,
//! so each lane gets the bits its robot gets alone. Training steps its learners' robots eight
//! at a time this way (`population::run_group`), and that is the plant path
//! `standup bench --mode physics` measures. The sines and cosines come from [`sincos_fast`]
//! (a polynomial within 1e-7, instead of libm's `sincosf`, which took a fifth of the time),
//! and both forms are compiled for AVX-512 and AVX2 too (no fused operations but the explicit
//! `mul_add`s, so the same bits in every build). `shaders/robot.wgsl` computes the same
//! polynomial.
//!
//! The learners' reward depends on fast transients through contact and on long smooth
//! swings; RK4 keeps energy and is accurate to 1e-3 rad through both. A population that
//! wants speed over accuracy can set `robot.integrator = "semi_implicit_euler"`.

use super::lane::{Lane, F8, LANES, M8};
use super::params::{Integrator, RobotParams};
use super::Switches;
use bytemuck::{Pod, Zeroable};

/// Number of contact points: heel, toe, knee, hip, head (bit order of the masks).
pub(crate) const N_POINTS: usize = 5;
/// Bit of each contact point in the `touching`/`touched`/`failure` masks.
pub(crate) const HEEL: u32 = 1;
pub(crate) const TOE: u32 = 2;
pub const KNEE: u32 = 4;
pub const HIP: u32 = 8;
pub const HEAD: u32 = 16;

/// Flag bits of [`Plant::flags`].
pub(crate) const FLAG_GRAVITY: u32 = 1;
pub(crate) const FLAG_CONTACT: u32 = 2;
pub(crate) const FLAG_SERVO: u32 = 4;
pub(crate) const FLAG_SEMI_IMPLICIT: u32 = 8;
pub(crate) const FLAG_FAIL_ON_KNEE: u32 = 16;

/// Per-learner plant constants (f32), derived once from [`RobotParams`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Plant {
    pub len_s: f32,
    pub len_h: f32,
    pub len_t: f32,
    pub half_width: f32,
    pub total_mass: f32,
    pub c_s: f32,
    pub c_h: f32,
    pub c_t: f32,
    pub d_ss: f32,
    pub d_hh: f32,
    pub d_tt: f32,
    pub d_sh: f32,
    pub d_st: f32,
    pub d_ht: f32,
    /// Schur-complement constants e_jk = D_jk − c_j c_k / M (see [`acceleration`]).
    pub e_ss: f32,
    pub e_hh: f32,
    pub e_tt: f32,
    pub e_sh: f32,
    pub e_st: f32,
    pub e_ht: f32,
    pub gravity: f32,
    pub dt_sim: f32,
    pub hip_kp: f32,
    pub knee_kp: f32,
    pub hip_kd: f32,
    pub knee_kd: f32,
    pub hip_torque_max: f32,
    pub knee_torque_max: f32,
    pub hip_min: f32,
    pub hip_max: f32,
    pub knee_min: f32,
    pub knee_max: f32,
    pub stop_stiffness: f32,
    pub stop_damping: f32,
    pub contact_stiffness: f32,
    pub contact_damping: f32,
    pub friction_stiffness: f32,
    pub friction_damping: f32,
    pub friction: f32,
    pub hip_lift_height: f32,
    pub flags: u32,
    pub _pad: [u32; 3],
}

/// Per-learner robot state (f32).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct RobotState {
    /// (x_f, y_f, φS, φH, φT).
    pub q: [f32; 5],
    /// Their rates.
    pub qd: [f32; 5],
    /// Tangential anchor x of each contact point (valid where its `touching` bit is set).
    pub anchor: [f32; 5],
    /// Points in contact after the last sub-step.
    pub touching: u32,
    /// Points that touched during any sub-step since the mask was last cleared.
    pub touched: u32,
    /// Contacts that count as a fall (docs/model.md §3.6), since the mask was last cleared.
    pub failure: u32,
    /// 1 once the hip has risen above `hip_lift_height` in this trial.
    pub hip_lifted: u32,
    /// Hip and knee servo torques of the last sub-step (N·m), for logs and tests.
    pub tau: [f32; 2],
    pub _pad: u32,
}

impl Plant {
    /// Derive the f32 constants from the parameters (same formulas as `reference::Model`).
    pub fn new(p: &RobotParams, sw: Switches) -> Self {
        let m = super::reference::Model::new(p);
        let mut flags = 0;
        if sw.gravity {
            flags |= FLAG_GRAVITY;
        }
        if sw.contact {
            flags |= FLAG_CONTACT;
        }
        if sw.servo {
            flags |= FLAG_SERVO;
        }
        if p.integrator == Integrator::SemiImplicitEuler {
            flags |= FLAG_SEMI_IMPLICIT;
        }
        if p.fail_on_knee {
            flags |= FLAG_FAIL_ON_KNEE;
        }
        let schur = |j: usize, k: usize| (m.d[j][k] - m.c[j] * m.c[k] / m.total_mass) as f32;
        Plant {
            len_s: m.len[0] as f32,
            len_h: m.len[1] as f32,
            len_t: m.len[2] as f32,
            half_width: (0.5 * p.link_width) as f32,
            total_mass: m.total_mass as f32,
            c_s: m.c[0] as f32,
            c_h: m.c[1] as f32,
            c_t: m.c[2] as f32,
            d_ss: m.d[0][0] as f32,
            d_hh: m.d[1][1] as f32,
            d_tt: m.d[2][2] as f32,
            d_sh: m.d[0][1] as f32,
            d_st: m.d[0][2] as f32,
            d_ht: m.d[1][2] as f32,
            e_ss: schur(0, 0),
            e_hh: schur(1, 1),
            e_tt: schur(2, 2),
            e_sh: schur(0, 1),
            e_st: schur(0, 2),
            e_ht: schur(1, 2),
            gravity: p.gravity as f32,
            dt_sim: p.dt_sim as f32,
            hip_kp: p.hip_kp as f32,
            knee_kp: p.knee_kp as f32,
            hip_kd: p.hip_kd as f32,
            knee_kd: p.knee_kd as f32,
            hip_torque_max: p.hip_torque_max as f32,
            knee_torque_max: p.knee_torque_max as f32,
            hip_min: p.hip_min as f32,
            hip_max: p.hip_max as f32,
            knee_min: p.knee_min as f32,
            knee_max: p.knee_max as f32,
            stop_stiffness: p.stop_stiffness as f32,
            stop_damping: p.stop_damping as f32,
            contact_stiffness: p.contact_stiffness as f32,
            contact_damping: p.contact_damping as f32,
            friction_stiffness: p.friction_stiffness as f32,
            friction_damping: p.friction_damping as f32,
            friction: p.friction as f32,
            hip_lift_height: p.hip_lift_height as f32,
            flags,
            _pad: [0; 3],
        }
    }
}

/// sin and cos of the three link angles.
#[derive(Clone, Copy)]
struct Trig<L: Lane = f32> {
    s: [L; 3],
    c: [L; 3],
}

impl<L: Lane> Trig<L> {
    /// By [`sincos_fast`], the three angles side by side (one vector of lanes where the build
    /// has them); an angle beyond [`SINCOS_FAST_MAX`] takes `sin_cos`.
    #[inline(always)]
    fn of(q: &[L; 5]) -> Trig<L> {
        let zero = L::splat(0.0);
        let mut tr = Trig {
            s: [zero; 3],
            c: [zero; 3],
        };
        let max = L::splat(SINCOS_FAST_MAX);
        let mut far = L::mask(false);
        for j in 0..3 {
            (tr.s[j], tr.c[j]) = sincos_reduced(q[2 + j]);
            far = far | q[2 + j].abs().gt(max);
        }
        if L::any(far) {
            for j in 0..3 {
                let x = q[2 + j];
                (tr.s[j], tr.c[j]) = x.sin_cos_where(x.abs().gt(max), tr.s[j], tr.c[j]);
            }
        }
        tr
    }
}

/// The largest |x| that [`sincos_fast`] reduces itself; beyond it (a robot spun 1,300 turns)
/// it is `f32::sin_cos`.
pub const SINCOS_FAST_MAX: f32 = 8192.0;
/// 2/π, and π/2 in three parts for the reduction x − n·π/2 by fused multiply-adds.
const FRAC_2_PI: f32 = std::f32::consts::FRAC_2_PI;
const PIO2_1: f32 = 1.570_796_4;
const PIO2_2: f32 = -4.371_139e-8;
const PIO2_3: f32 = -1.715_883_4e-15;
/// The named constants of [`sincos_fast`], which `shaders/robot.wgsl` copies (checked).
#[cfg(test)]
pub(crate) fn sincos_constants() -> [(&'static str, f32); 11] {
    [
        ("SIN_P0", SIN_POLY[0]),
        ("SIN_P1", SIN_POLY[1]),
        ("SIN_P2", SIN_POLY[2]),
        ("COS_P0", COS_POLY[0]),
        ("COS_P1", COS_POLY[1]),
        ("COS_P2", COS_POLY[2]),
        ("SINCOS_FAST_MAX", SINCOS_FAST_MAX),
        ("FRAC_2_PI", FRAC_2_PI),
        ("PIO2_1", PIO2_1),
        ("PIO2_2", PIO2_2),
        ("PIO2_3", PIO2_3),
    ]
}

/// Minimax polynomials on |r| ≤ π/4 (Cephes `sinf`, `cosf`): sin r = r + r³·S(r²),
/// cos r = 1 − r²/2 + r⁴·C(r²), highest degree first.
const SIN_POLY: [f32; 3] = [-1.951_529_6e-4, 8.332_161e-3, -1.666_665_5e-1];
const COS_POLY: [f32; 3] = [2.443_315_7e-5, -1.388_731_6e-3, 4.166_664_6e-2];

/// (sin x, cos x) in f32 arithmetic for the plant's link angles: x = n·π/2 + r, then the two
/// polynomials on r and the quadrant's signs and swap. Within 1e-7 of the exact values for
/// |x| ≤ [`SINCOS_FAST_MAX`] (tested on every 64th f32 of the range in tests/it/robot.rs),
/// `f32::sin_cos` beyond. Like `gsbf::exp_fast`, every step is an IEEE operation or an
/// explicit `mul_add`, so the bits are the same in every build and lane; about a third of
/// the time of libm's `sincosf`, which took a fifth of the plant's time.
#[inline(always)]
pub fn sincos_fast(x: f32) -> (f32, f32) {
    if x.abs() > SINCOS_FAST_MAX {
        return x.sin_cos();
    }
    sincos_reduced(x)
}

/// [`sincos_fast`] without the range check (garbage beyond [`SINCOS_FAST_MAX`]).
#[inline(always)]
fn sincos_reduced<L: Lane>(x: L) -> (L, L) {
    let k = L::splat;
    let n = (x * k(FRAC_2_PI)).round_ties_even();
    let r = (-n).mul_add(k(PIO2_1), x);
    let r = (-n).mul_add(k(PIO2_2), r);
    let r = (-n).mul_add(k(PIO2_3), r);
    let z = r * r;
    let ps = k(SIN_POLY[0])
        .mul_add(z, k(SIN_POLY[1]))
        .mul_add(z, k(SIN_POLY[2]));
    let sin_r = (ps * z).mul_add(r, r);
    let pc = k(COS_POLY[0])
        .mul_add(z, k(COS_POLY[1]))
        .mul_add(z, k(COS_POLY[2]));
    let cos_r = (pc * z).mul_add(z, k(-0.5).mul_add(z, k(1.0)));
    // Quadrant n mod 4: (s, c), (c, −s), (−s, −c), (−c, s).
    let (odd, two) = L::quadrant(n);
    let s = L::select(odd, cos_r, sin_r);
    let c = L::select(odd, -sin_r, cos_r);
    (L::select(two, -s, s), L::select(two, -c, c))
}

/// Position, velocity and the angular Jacobian columns of one contact point:
/// ∂p/∂φj = (jx[j], jy[j]); ∂p/∂(x, y) is the identity.
#[derive(Clone, Copy)]
struct PointKin<L: Lane> {
    px: L,
    py: L,
    vx: L,
    vy: L,
    jx: [L; 3],
    jy: [L; 3],
}

/// Heights of the five contact points (heel, toe, knee, hip, head), cheaply.
#[inline(always)]
fn point_heights<L: Lane>(pl: &Plant, q: &[L; 5], tr: &Trig<L>) -> [L; N_POINTS] {
    let k = L::splat;
    let knee = q[1] + k(pl.len_s) * tr.c[0];
    let hip = knee + k(pl.len_h) * tr.c[1];
    [
        q[1] + k(pl.half_width) * tr.s[0],
        q[1] - k(pl.half_width) * tr.s[0],
        knee,
        hip,
        hip + k(pl.len_t) * tr.c[2],
    ]
}

#[inline(always)]
fn point_kinematics<L: Lane>(
    pl: &Plant,
    q: &[L; 5],
    qd: &[L; 5],
    tr: &Trig<L>,
    i: usize,
) -> PointKin<L> {
    let k = L::splat;
    let mut jx = [k(0.0); 3];
    let mut jy = [k(0.0); 3];
    if i < 2 {
        // Heel (i = 0) and toe (i = 1): p = foot ∓ (w/2) t(φS), ∂p/∂φS = ±(w/2) e(φS).
        let s = if i == 0 { 1.0 } else { -1.0 };
        let sw = k(s * pl.half_width);
        jx[0] = sw * tr.s[0];
        jy[0] = sw * tr.c[0];
        let px = q[0] - sw * tr.c[0];
        let py = q[1] + sw * tr.s[0];
        return PointKin {
            px,
            py,
            vx: qd[0] + jx[0] * qd[2],
            vy: qd[1] + jy[0] * qd[2],
            jx,
            jy,
        };
    }
    // Knee (2), hip (3), head (4): p = foot + Σ_j a_j e(φj), ∂p/∂φj = a_j t(φj).
    let a = [
        pl.len_s,
        if i >= 3 { pl.len_h } else { 0.0 },
        if i >= 4 { pl.len_t } else { 0.0 },
    ];
    let mut px = q[0];
    let mut py = q[1];
    let mut vx = qd[0];
    let mut vy = qd[1];
    for j in 0..3 {
        px = px + k(a[j]) * tr.s[j];
        py = py + k(a[j]) * tr.c[j];
        jx[j] = k(a[j]) * tr.c[j];
        jy[j] = k(-a[j]) * tr.s[j];
        vx = vx + jx[j] * qd[2 + j];
        vy = vy + jy[j] * qd[2 + j];
    }
    PointKin {
        px,
        py,
        vx,
        vy,
        jx,
        jy,
    }
}

/// Servo torque with saturation (docs/model.md §3.3).
#[inline(always)]
pub(crate) fn servo_torque<L: Lane>(
    pl: &Plant,
    theta: [L; 2],
    theta_dot: [L; 2],
    target: [L; 2],
) -> [L; 2] {
    let k = L::splat;
    let t1 = (k(pl.hip_kp) * (target[0] - theta[0]) - k(pl.hip_kd) * theta_dot[0])
        .clamp(k(-pl.hip_torque_max), k(pl.hip_torque_max));
    let t2 = (k(pl.knee_kp) * (target[1] - theta[1]) - k(pl.knee_kd) * theta_dot[1])
        .clamp(k(-pl.knee_torque_max), k(pl.knee_torque_max));
    [t1, t2]
}

/// Soft joint stop of one joint; pushes out of the stop only (see `reference::Model::stop`).
#[inline(always)]
fn stop_torque<L: Lane>(pl: &Plant, theta: L, theta_dot: L, lo: f32, hi: f32) -> L {
    let k = L::splat;
    let (above, below) = (theta.gt(k(hi)), theta.lt(k(lo)));
    if !L::any(above | below) {
        return k(0.0);
    }
    let push_down =
        (k(-pl.stop_stiffness) * (theta - k(hi)) - k(pl.stop_damping) * theta_dot).min(k(0.0));
    let push_up =
        (k(-pl.stop_stiffness) * (theta - k(lo)) - k(pl.stop_damping) * theta_dot).max(k(0.0));
    L::select(above, push_down, L::select(below, push_up, k(0.0)))
}

/// Solve S x = r for a symmetric positive definite 3×3 S (upper triangle given), by the
/// adjugate: one division.
#[inline(always)]
fn solve_spd3<L: Lane>(s: &[[L; 3]; 3], r: &[L; 3]) -> [L; 3] {
    let a00 = s[1][1] * s[2][2] - s[1][2] * s[1][2];
    let a01 = s[0][2] * s[1][2] - s[0][1] * s[2][2];
    let a02 = s[0][1] * s[1][2] - s[0][2] * s[1][1];
    let a11 = s[0][0] * s[2][2] - s[0][2] * s[0][2];
    let a12 = s[0][2] * s[0][1] - s[0][0] * s[1][2];
    let a22 = s[0][0] * s[1][1] - s[0][1] * s[0][1];
    let inv_det = L::splat(1.0) / (s[0][0] * a00 + s[0][1] * a01 + s[0][2] * a02);
    [
        (a00 * r[0] + a01 * r[1] + a02 * r[2]) * inv_det,
        (a01 * r[0] + a11 * r[1] + a12 * r[2]) * inv_det,
        (a02 * r[0] + a12 * r[1] + a22 * r[2]) * inv_det,
    ]
}

/// A robot's state in the plant's number type: [`RobotState`] with each contact mask as one
/// condition per point.
#[derive(Clone, Copy)]
struct State<L: Lane> {
    q: [L; 5],
    qd: [L; 5],
    anchor: [L; 5],
    touching: [L::Mask; N_POINTS],
    touched: [L::Mask; N_POINTS],
    failure: [L::Mask; N_POINTS],
    hip_lifted: L::Mask,
    tau: [L; 2],
}

/// Bit i of `m` as a condition.
fn bits_to_masks(m: u32) -> [bool; N_POINTS] {
    std::array::from_fn(|i| m & (1 << i) != 0)
}

/// The conditions as bits.
fn masks_to_bits(m: &[bool; N_POINTS]) -> u32 {
    (0..N_POINTS).filter(|&i| m[i]).map(|i| 1 << i).sum()
}

impl State<f32> {
    #[inline(always)]
    fn load(st: &RobotState) -> Self {
        State {
            q: st.q,
            qd: st.qd,
            anchor: st.anchor,
            touching: bits_to_masks(st.touching),
            touched: bits_to_masks(st.touched),
            failure: bits_to_masks(st.failure),
            hip_lifted: st.hip_lifted != 0,
            tau: st.tau,
        }
    }

    #[inline(always)]
    fn store(&self, st: &mut RobotState) {
        st.q = self.q;
        st.qd = self.qd;
        st.anchor = self.anchor;
        st.touching = masks_to_bits(&self.touching);
        st.touched = masks_to_bits(&self.touched);
        st.failure = masks_to_bits(&self.failure);
        st.hip_lifted = self.hip_lifted as u32;
        st.tau = self.tau;
    }
}

impl State<F8> {
    #[inline(always)]
    fn load(st: &[RobotState; LANES]) -> Self {
        let f = |get: &dyn Fn(&RobotState) -> f32| F8(std::array::from_fn(|l| get(&st[l])));
        let m = |get: &dyn Fn(&RobotState) -> bool| M8::from_fn(|l| get(&st[l]));
        State {
            q: std::array::from_fn(|i| f(&|s| s.q[i])),
            qd: std::array::from_fn(|i| f(&|s| s.qd[i])),
            anchor: std::array::from_fn(|i| f(&|s| s.anchor[i])),
            touching: std::array::from_fn(|i| m(&|s| s.touching & (1 << i) != 0)),
            touched: std::array::from_fn(|i| m(&|s| s.touched & (1 << i) != 0)),
            failure: std::array::from_fn(|i| m(&|s| s.failure & (1 << i) != 0)),
            hip_lifted: m(&|s| s.hip_lifted != 0),
            tau: std::array::from_fn(|i| f(&|s| s.tau[i])),
        }
    }

    #[inline(always)]
    fn store(&self, st: &mut [RobotState; LANES]) {
        let bits =
            |m: &[M8; N_POINTS], l: usize| masks_to_bits(&std::array::from_fn(|i| m[i].get(l)));
        for (l, s) in st.iter_mut().enumerate() {
            s.q = self.q.map(|v| v.0[l]);
            s.qd = self.qd.map(|v| v.0[l]);
            s.anchor = self.anchor.map(|v| v.0[l]);
            s.touching = bits(&self.touching, l);
            s.touched = bits(&self.touched, l);
            s.failure = bits(&self.failure, l);
            s.hip_lifted = self.hip_lifted.get(l) as u32;
            s.tau = self.tau.map(|v| v.0[l]);
        }
    }
}

/// q̈ at (q, q̇). `anchor`/`touching` are the contact anchors at the start of the sub-step;
/// a point touching without an anchor gets a zero-length spring. Returns (q̈, servo torque).
#[inline(always)]
pub fn acceleration(
    pl: &Plant,
    q: &[f32; 5],
    qd: &[f32; 5],
    anchor: &[f32; 5],
    touching: u32,
    target: [f32; 2],
) -> ([f32; 5], [f32; 2]) {
    let touching = bits_to_masks(touching);
    acceleration_at(pl, q, qd, Trig::of(q), anchor, &touching, target)
}

/// [`acceleration`] with the sines and cosines of q's link angles already at hand.
#[inline(always)]
fn acceleration_at<L: Lane>(
    pl: &Plant,
    q: &[L; 5],
    qd: &[L; 5],
    tr: Trig<L>,
    anchor: &[L; 5],
    touching: &[L::Mask; N_POINTS],
    target: [L; 2],
) -> ([L; 5], [L; 2]) {
    let k = L::splat;
    let g = if pl.flags & FLAG_GRAVITY != 0 {
        pl.gravity
    } else {
        0.0
    };
    let theta = [q[4] - q[3], q[3] - q[2]];
    let theta_dot = [qd[4] - qd[3], qd[3] - qd[2]];
    let servo = if pl.flags & FLAG_SERVO != 0 {
        servo_torque(pl, theta, theta_dot, target)
    } else {
        [k(0.0), k(0.0)]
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
    let mut f = [k(0.0), k(0.0), -tau2, tau2 - tau1, tau1];
    // The angular block of M is S_jk = D_jk cos(φj − φk); with the base eliminated (Schur
    // complement) it becomes e_jk cos(φj − φk), e_jk = D_jk − c_j c_k / M.
    let mut schur = [[k(0.0); 3]; 3];
    for j in 0..3 {
        let w2 = qd[2 + j] * qd[2 + j];
        f[0] = f[0] + k(c[j]) * tr.s[j] * w2;
        f[1] = f[1] + k(c[j]) * tr.c[j] * w2;
        f[2 + j] = f[2 + j] + k(g * c[j]) * tr.s[j];
        for m in 0..3 {
            // cos(φj − φk) and sin(φj − φk) by the angle-sum identities.
            let cos_jk = tr.c[j] * tr.c[m] + tr.s[j] * tr.s[m];
            let sin_jk = tr.s[j] * tr.c[m] - tr.c[j] * tr.s[m];
            f[2 + j] = f[2 + j] - k(d[j][m]) * sin_jk * qd[2 + m] * qd[2 + m];
            schur[j][m] = k(e[j][m]) * cos_jk;
        }
    }
    f[1] = f[1] - k(pl.total_mass * g);

    if pl.flags & FLAG_CONTACT != 0 {
        let heights = point_heights(pl, q, &tr);
        for i in 0..N_POINTS {
            let down = !heights[i].ge(k(0.0));
            if !L::any(down) {
                continue;
            }
            let p = point_kinematics(pl, q, qd, &tr, i);
            let f_n = (k(-pl.contact_stiffness) * p.py - k(pl.contact_damping) * p.vy).max(k(0.0));
            let a = L::select(touching[i], anchor[i], p.px);
            let limit = k(pl.friction) * f_n;
            let f_t = (k(-pl.friction_stiffness) * (p.px - a) - k(pl.friction_damping) * p.vx)
                .clamp(-limit, limit);
            f[0] = L::select(down, f[0] + f_t, f[0]);
            f[1] = L::select(down, f[1] + f_n, f[1]);
            for j in 0..3 {
                f[2 + j] = L::select(down, f[2 + j] + (p.jx[j] * f_t + p.jy[j] * f_n), f[2 + j]);
            }
        }
    }
    // M q̈ = f with M = [[M·I, B], [Bᵀ, S]], B = [c_j cos φj; −c_j sin φj]:
    // (S − BᵀB/M) φ̈ = f_φ − Bᵀ f_xy / M, then (ẍ, ÿ) = (f_xy − B φ̈) / M.
    let inv_m = 1.0 / pl.total_mass;
    let mut r = [k(0.0); 3];
    for j in 0..3 {
        r[j] = f[2 + j] - k(c[j] * inv_m) * (tr.c[j] * f[0] - tr.s[j] * f[1]);
    }
    let a = solve_spd3(&schur, &r);
    let mut ax = f[0];
    let mut ay = f[1];
    for j in 0..3 {
        ax = ax - k(c[j]) * tr.c[j] * a[j];
        ay = ay + k(c[j]) * tr.s[j] * a[j];
    }
    ([ax * k(inv_m), ay * k(inv_m), a[0], a[1], a[2]], servo)
}

/// Stick–slip anchor update after a sub-step (see `reference::Model::update_anchors`), and the
/// fall bookkeeping of docs/model.md §3.6: head contact, or hip contact once the hip has lifted off.
/// Returns the sines and cosines of the new state's link angles.
#[inline(always)]
fn after_substep<L: Lane>(pl: &Plant, st: &mut State<L>) -> Trig<L> {
    let k = L::splat;
    let tr = Trig::of(&st.q);
    let mut touching = [L::mask(false); N_POINTS];
    if pl.flags & FLAG_CONTACT != 0 {
        let heights = point_heights(pl, &st.q, &tr);
        for i in 0..N_POINTS {
            let down = !heights[i].ge(k(0.0));
            if !L::any(down) {
                continue;
            }
            let p = point_kinematics(pl, &st.q, &st.qd, &tr, i);
            touching[i] = down;
            // A new contact anchors where it touched; a held one slips to the friction
            // cone's edge when its spring force leaves the cone.
            let was = st.touching[i];
            let f_n = (k(-pl.contact_stiffness) * p.py - k(pl.contact_damping) * p.vy).max(k(0.0));
            let limit = k(pl.friction) * f_n;
            let f_t =
                k(-pl.friction_stiffness) * (p.px - st.anchor[i]) - k(pl.friction_damping) * p.vx;
            let slips = f_t.abs().gt(limit);
            let f_c = L::select(f_t.gt(k(0.0)), limit, -limit);
            let slipped = p.px + (f_c + k(pl.friction_damping) * p.vx) / k(pl.friction_stiffness);
            let held = L::select(slips & was, slipped, st.anchor[i]);
            st.anchor[i] = L::select(down & !was, p.px, L::select(down, held, st.anchor[i]));
        }
    }
    st.touching = touching;
    for i in 0..N_POINTS {
        st.touched[i] = st.touched[i] | touching[i];
    }
    let head = 4;
    let hip = 3;
    let knee = 2;
    st.failure[head] = st.failure[head] | touching[head];
    st.failure[hip] = st.failure[hip] | (touching[hip] & st.hip_lifted);
    if pl.flags & FLAG_FAIL_ON_KNEE != 0 {
        st.failure[knee] = st.failure[knee] | touching[knee];
    }
    let hip_y = st.q[1] + k(pl.len_s) * tr.c[0] + k(pl.len_h) * tr.c[1];
    st.hip_lifted = st.hip_lifted | hip_y.gt(k(pl.hip_lift_height));
    tr
}

/// Advance one physics sub-step with servo set-points `target` (θd1, θd2).
#[inline]
pub fn substep(pl: &Plant, st: &mut RobotState, target: [f32; 2]) {
    let mut s = State::<f32>::load(st);
    let tr = Trig::of(&s.q);
    substep_at(pl, &mut s, tr, target);
    s.store(st);
}

/// [`substep`] given the sines and cosines of the state's link angles; returns those of the
/// new state (computed anyway by the contact bookkeeping), for the next sub-step.
#[inline(always)]
fn substep_at<L: Lane>(pl: &Plant, st: &mut State<L>, tr: Trig<L>, target: [L; 2]) -> Trig<L> {
    let k = L::splat;
    let h = pl.dt_sim;
    if pl.flags & FLAG_SEMI_IMPLICIT != 0 {
        let (a, tau) = acceleration_at(pl, &st.q, &st.qd, tr, &st.anchor, &st.touching, target);
        for i in 0..5 {
            st.qd[i] = st.qd[i] + a[i] * k(h);
            st.q[i] = st.q[i] + st.qd[i] * k(h);
        }
        st.tau = tau;
    } else {
        let (q0, v0) = (st.q, st.qd);
        let acc = |q: &[L; 5], v: &[L; 5]| {
            acceleration_at(pl, q, v, Trig::of(q), &st.anchor, &st.touching, target).0
        };
        let (a1, tau) = acceleration_at(pl, &q0, &v0, tr, &st.anchor, &st.touching, target);
        let half = k(0.5 * h);
        let mut q1 = q0;
        let mut v1 = v0;
        for i in 0..5 {
            q1[i] = q0[i] + half * v0[i];
            v1[i] = v0[i] + half * a1[i];
        }
        let a2 = acc(&q1, &v1);
        let mut q2 = q0;
        let mut v2 = v0;
        for i in 0..5 {
            q2[i] = q0[i] + half * v1[i];
            v2[i] = v0[i] + half * a2[i];
        }
        let a3 = acc(&q2, &v2);
        let mut q3 = q0;
        let mut v3 = v0;
        for i in 0..5 {
            q3[i] = q0[i] + k(h) * v2[i];
            v3[i] = v0[i] + k(h) * a3[i];
        }
        let a4 = acc(&q3, &v3);
        let (sixth, two) = (k(h / 6.0), k(2.0));
        for i in 0..5 {
            st.q[i] = q0[i] + sixth * (v0[i] + two * v1[i] + two * v2[i] + v3[i]);
            st.qd[i] = v0[i] + sixth * (a1[i] + two * a2[i] + two * a3[i] + a4[i]);
        }
        st.tau = tau;
    }
    after_substep(pl, st)
}

crate::gsbf::simd_dispatch! {
    /// Advance `n` sub-steps holding `target` (zero-order hold over a control step). Compiled
    /// for AVX-512 and AVX2 too (`gsbf::simd_dispatch!`): the wider register files and
    /// three-operand forms spill less; the same bits in every build (nothing is fused).
    pub fn advance(pl: &Plant, st: &mut RobotState, target: [f32; 2], n: u32) -> () = advance_impl
}

#[inline(always)]
fn advance_impl(pl: &Plant, st: &mut RobotState, target: [f32; 2], n: u32) {
    let mut s = State::<f32>::load(st);
    advance_state(pl, &mut s, target, n);
    s.store(st);
}

crate::gsbf::simd_dispatch! {
    /// [`advance`] for [`LANES`] robots side by side, one per vector lane, each with its own
    /// set-points: every robot ends with the bits [`advance`] gives it alone (the equations'
    /// branches are selects between values both computed). Training steps its learners'
    /// robots in groups of [`LANES`] this way (`population::run_group`).
    pub fn advance_lanes(
        pl: &Plant,
        st: &mut [RobotState; LANES],
        target: &[[f32; 2]; LANES],
        n: u32
    ) -> () = advance_lanes_impl
}

#[inline(always)]
fn advance_lanes_impl(
    pl: &Plant,
    st: &mut [RobotState; LANES],
    target: &[[f32; 2]; LANES],
    n: u32,
) {
    let mut s = State::<F8>::load(st);
    let target = [0, 1].map(|j| F8(std::array::from_fn(|l| target[l][j])));
    advance_state(pl, &mut s, target, n);
    s.store(st);
}

#[inline(always)]
fn advance_state<L: Lane>(pl: &Plant, st: &mut State<L>, target: [L; 2], n: u32) {
    let mut tr = Trig::of(&st.q);
    for _ in 0..n {
        tr = substep_at(pl, st, tr, target);
    }
}

/// What the learners and logs read off the state (docs/model.md §3.1).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Observation {
    pub theta1: f32,
    pub dtheta1: f32,
    pub theta2: f32,
    pub dtheta2: f32,
    pub pitch: f32,
    pub dpitch: f32,
    /// d = x_C − x_f: horizontal offset of the centre of mass from the foot centre (m).
    pub com_offset: f32,
    /// ḋ (m/s).
    pub com_offset_rate: f32,
    pub com_x: f32,
    pub com_y: f32,
    /// Height of the head (free end of the trunk) above the ground (m).
    pub head_height: f32,
    /// Height of the hip joint (m).
    pub hip_height: f32,
}

crate::gsbf::simd_dispatch! {
    /// Observables of a state (compiled like [`advance`]: every control step reads them, and
    /// the baseline build computes [`sincos_fast`]'s fused multiply-adds in software).
    pub fn observe(pl: &Plant, st: &RobotState) -> Observation = observe_impl
}

#[inline(always)]
fn observe_impl(pl: &Plant, st: &RobotState) -> Observation {
    let tr = Trig::of(&st.q);
    let (q, qd) = (&st.q, &st.qd);
    let c = [pl.c_s, pl.c_h, pl.c_t];
    let mut sx = 0.0;
    let mut sy = 0.0;
    let mut sv = 0.0;
    for j in 0..3 {
        sx += c[j] * tr.s[j];
        sy += c[j] * tr.c[j];
        sv += c[j] * tr.c[j] * qd[2 + j];
    }
    let d = sx / pl.total_mass;
    let hip_height = q[1] + pl.len_s * tr.c[0] + pl.len_h * tr.c[1];
    Observation {
        theta1: q[4] - q[3],
        dtheta1: qd[4] - qd[3],
        theta2: q[3] - q[2],
        dtheta2: qd[3] - qd[2],
        pitch: q[2],
        dpitch: qd[2],
        com_offset: d,
        com_offset_rate: sv / pl.total_mass,
        com_x: q[0] + d,
        com_y: q[1] + sy / pl.total_mass,
        head_height: hip_height + pl.len_t * tr.c[2],
        hip_height,
    }
}

/// Kinetic + potential energy (J), as in `reference::Model::energy`.
pub(crate) fn energy(pl: &Plant, st: &RobotState) -> f32 {
    let tr = Trig::of(&st.q);
    let g = if pl.flags & FLAG_GRAVITY != 0 {
        pl.gravity
    } else {
        0.0
    };
    let (q, qd) = (&st.q, &st.qd);
    let c = [pl.c_s, pl.c_h, pl.c_t];
    let d = [
        [pl.d_ss, pl.d_sh, pl.d_st],
        [pl.d_sh, pl.d_hh, pl.d_ht],
        [pl.d_st, pl.d_ht, pl.d_tt],
    ];
    let mut kin = 0.5 * pl.total_mass * (qd[0] * qd[0] + qd[1] * qd[1]);
    let mut height = pl.total_mass * q[1];
    for j in 0..3 {
        kin += qd[2 + j] * c[j] * (tr.c[j] * qd[0] - tr.s[j] * qd[1]);
        for k in 0..3 {
            let cos_jk = tr.c[j] * tr.c[k] + tr.s[j] * tr.s[k];
            kin += 0.5 * d[j][k] * cos_jk * qd[2 + j] * qd[2 + k];
        }
        height += c[j] * tr.c[j];
    }
    kin + g * height
}

/// Lowest point of the robot among the contact points (m).
pub fn lowest_point(pl: &Plant, st: &RobotState) -> f32 {
    let tr = Trig::of(&st.q);
    point_heights(pl, &st.q, &tr)
        .into_iter()
        .fold(f32::INFINITY, f32::min)
}

impl RobotState {
    /// At rest at joint angles (θ1, θ2) and pitch θp with the foot centre at (x, y).
    pub fn at_pose(hip: f32, knee: f32, pitch: f32, x: f32, y: f32) -> Self {
        RobotState {
            q: [x, y, pitch, pitch + knee, pitch + knee + hip],
            ..Default::default()
        }
    }

    /// Clear the per-trial bookkeeping (touched, failure, hip lift-off).
    pub(crate) fn clear_trial_flags(&mut self) {
        self.touched = 0;
        self.failure = 0;
        self.hip_lifted = 0;
    }

    /// True when every coordinate is finite.
    pub fn is_finite(&self) -> bool {
        self.q.iter().chain(self.qd.iter()).all(|v| v.is_finite())
    }
}

/// Where the robot's parts are, for drawing: (x, y) in metres of the heel, the toe, the foot
/// centre (ankle), the knee, the hip and the head, in that order.
pub(crate) fn link_points(pl: &Plant, st: &RobotState) -> [[f32; 2]; 6] {
    let tr = Trig::of(&st.q);
    let foot = [st.q[0], st.q[1]];
    let heel = [
        foot[0] - pl.half_width * tr.c[0],
        foot[1] + pl.half_width * tr.s[0],
    ];
    let toe = [
        foot[0] + pl.half_width * tr.c[0],
        foot[1] - pl.half_width * tr.s[0],
    ];
    let knee = [foot[0] + pl.len_s * tr.s[0], foot[1] + pl.len_s * tr.c[0]];
    let hip = [knee[0] + pl.len_h * tr.s[1], knee[1] + pl.len_h * tr.c[1]];
    let head = [hip[0] + pl.len_t * tr.s[2], hip[1] + pl.len_t * tr.c[2]];
    [heel, toe, foot, knee, hip, head]
}
