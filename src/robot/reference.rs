//! The scalar f64 reference of the plant, written to be read against docs/model.md §3.
//!
//! Generalised coordinates q = (x_f, y_f, φS, φH, φT): the foot centre (bottom centre of the
//! shank) and the absolute link angles from vertical, positive toward +x (the robot faces +x).
//! Unit vector along a link e(φ) = (sin φ, cos φ), perpendicular t(φ) = (cos φ, −sin φ).
//! Joint angles: knee θ2 = φH − φS, hip θ1 = φT − φH; pitch θp = φS.
//!
//! This form uses nalgebra and solves M q̈ = f with an LU decomposition; it is the yardstick the
//! f32 batched form (`batch.rs`) and the shaders are tested against.

use super::params::{Integrator, RobotParams};
use super::{Point, Switches, POINTS};
use nalgebra::{Matrix5, Vector2, Vector5};

/// Derived constants of docs/model.md §3.2.
#[derive(Clone, Debug)]
pub struct Model {
    pub p: RobotParams,
    /// Link lengths [S, H, T].
    pub len: [f64; 3],
    /// Link masses [S, H, T].
    pub mass: [f64; 3],
    /// Inertias about the link CoM [S, H, T]: m(L² + w²)/12 (uniform rectangle).
    pub inertia: [f64; 3],
    /// Total mass M.
    pub total_mass: f64,
    /// c_j: first moments of the chain about the foot, per link angle.
    pub c: [f64; 3],
    /// D_jk: the angular block of the mass matrix (before the cos(φj − φk) factor).
    pub d: [[f64; 3]; 3],
}

/// Full state of the reference simulation.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub q: Vector5<f64>,
    pub qd: Vector5<f64>,
    /// Tangential anchor of each contact point while it touches the ground.
    pub anchor: [Option<f64>; 5],
}

/// What the forces were at one evaluation (for logging and tests).
#[derive(Clone, Debug, Default)]
pub struct Forces {
    /// Servo torques (hip, knee), after saturation.
    pub servo: [f64; 2],
    /// Normal and tangential contact force per point.
    pub normal: [f64; 5],
    pub tangential: [f64; 5],
}

impl Model {
    pub fn new(p: &RobotParams) -> Self {
        let len = [p.shank_length, p.thigh_length, p.trunk_length];
        let mass = [p.shank_mass, p.thigh_mass, p.trunk_mass];
        let w = p.link_width;
        let inertia = [0, 1, 2].map(|i| mass[i] * (len[i] * len[i] + w * w) / 12.0);
        let [m_s, m_h, m_t] = mass;
        let [l_s, l_h, l_t] = len;
        let c = [
            (m_s / 2.0 + m_h + m_t) * l_s,
            (m_h / 2.0 + m_t) * l_h,
            (m_t / 2.0) * l_t,
        ];
        let d_ss = m_s * l_s * l_s / 4.0 + (m_h + m_t) * l_s * l_s + inertia[0];
        let d_hh = m_h * l_h * l_h / 4.0 + m_t * l_h * l_h + inertia[1];
        let d_tt = m_t * l_t * l_t / 4.0 + inertia[2];
        let d_sh = l_s * c[1];
        let d_st = l_s * c[2];
        let d_ht = l_h * c[2];
        Model {
            p: p.clone(),
            len,
            mass,
            inertia,
            total_mass: m_s + m_h + m_t,
            c,
            d: [[d_ss, d_sh, d_st], [d_sh, d_hh, d_ht], [d_st, d_ht, d_tt]],
        }
    }

    /// Mass matrix M(q).
    pub(crate) fn mass_matrix(&self, q: &Vector5<f64>) -> Matrix5<f64> {
        let phi = [q[2], q[3], q[4]];
        let mut m = Matrix5::zeros();
        m[(0, 0)] = self.total_mass;
        m[(1, 1)] = self.total_mass;
        for j in 0..3 {
            m[(0, 2 + j)] = self.c[j] * phi[j].cos();
            m[(2 + j, 0)] = m[(0, 2 + j)];
            m[(1, 2 + j)] = -self.c[j] * phi[j].sin();
            m[(2 + j, 1)] = m[(1, 2 + j)];
            for k in 0..3 {
                m[(2 + j, 2 + k)] = self.d[j][k] * (phi[j] - phi[k]).cos();
            }
        }
        m
    }

    /// Position of a contact point and its Jacobian rows ∂p/∂q (x row, y row).
    pub(crate) fn point(
        &self,
        q: &Vector5<f64>,
        which: Point,
    ) -> (Vector2<f64>, [Vector5<f64>; 2]) {
        let e = |phi: f64| Vector2::new(phi.sin(), phi.cos());
        let t = |phi: f64| Vector2::new(phi.cos(), -phi.sin());
        let [l_s, l_h, l_t] = self.len;
        let phi = [q[2], q[3], q[4]];
        let foot = Vector2::new(q[0], q[1]);
        // Coefficient of e(φ_j) in the point's position.
        let mut a = [0.0; 3];
        let mut p = foot;
        let mut jac_s = Vector2::zeros();
        match which {
            Point::Heel | Point::Toe => {
                let s = if which == Point::Heel { -1.0 } else { 1.0 };
                let half = 0.5 * self.p.link_width;
                p += s * half * t(phi[0]);
                // ∂t/∂φ = −e(φ).
                jac_s = -s * half * e(phi[0]);
            }
            Point::Knee => a = [l_s, 0.0, 0.0],
            Point::Hip => a = [l_s, l_h, 0.0],
            Point::Head => a = [l_s, l_h, l_t],
        }
        let mut jx = Vector5::new(1.0, 0.0, 0.0, 0.0, 0.0);
        let mut jy = Vector5::new(0.0, 1.0, 0.0, 0.0, 0.0);
        for j in 0..3 {
            p += a[j] * e(phi[j]);
            let dp = a[j] * t(phi[j]) + if j == 0 { jac_s } else { Vector2::zeros() };
            jx[2 + j] = dp.x;
            jy[2 + j] = dp.y;
        }
        (p, [jx, jy])
    }

    /// Joint angles (θ1 hip, θ2 knee) and rates.
    pub(crate) fn joints(q: &Vector5<f64>, qd: &Vector5<f64>) -> ([f64; 2], [f64; 2]) {
        ([q[4] - q[3], q[3] - q[2]], [qd[4] - qd[3], qd[3] - qd[2]])
    }

    /// Servo torque law of docs/model.md §3.3 with saturation.
    pub(crate) fn servo(&self, theta: [f64; 2], theta_dot: [f64; 2], target: [f64; 2]) -> [f64; 2] {
        let p = &self.p;
        let kp = [p.hip_kp, p.knee_kp];
        let kd = [p.hip_kd, p.knee_kd];
        let tmax = [p.hip_torque_max, p.knee_torque_max];
        [0, 1].map(|i| {
            (kp[i] * (target[i] - theta[i]) - kd[i] * theta_dot[i]).clamp(-tmax[i], tmax[i])
        })
    }

    /// Soft joint-stop torque (docs/model.md §3.4). Departure: the torque is clipped so that it only
    /// pushes out of the stop, never holds the joint in it (a pure −k·excess − b·θ̇ law pulls
    /// back while the joint leaves the stop fast).
    pub(crate) fn stop(&self, theta: [f64; 2], theta_dot: [f64; 2]) -> [f64; 2] {
        let p = &self.p;
        let lo = [p.hip_min, p.knee_min];
        let hi = [p.hip_max, p.knee_max];
        [0, 1].map(|i| {
            if theta[i] > hi[i] {
                (-p.stop_stiffness * (theta[i] - hi[i]) - p.stop_damping * theta_dot[i]).min(0.0)
            } else if theta[i] < lo[i] {
                (-p.stop_stiffness * (theta[i] - lo[i]) - p.stop_damping * theta_dot[i]).max(0.0)
            } else {
                0.0
            }
        })
    }

    /// Accelerations q̈ at (q, q̇) with the anchors of `anchor`.
    pub(crate) fn acceleration(
        &self,
        q: &Vector5<f64>,
        qd: &Vector5<f64>,
        anchor: &[Option<f64>; 5],
        target: [f64; 2],
        sw: Switches,
        forces: &mut Forces,
    ) -> Vector5<f64> {
        let g = if sw.gravity { self.p.gravity } else { 0.0 };
        let phi = [q[2], q[3], q[4]];
        let phid = [qd[2], qd[3], qd[4]];
        let (theta, theta_dot) = Self::joints(q, qd);
        let servo = if sw.servo {
            self.servo(theta, theta_dot, target)
        } else {
            [0.0; 2]
        };
        forces.servo = servo;
        let stop = self.stop(theta, theta_dot);
        let tau = [servo[0] + stop[0], servo[1] + stop[1]];
        // Generalised forces of the joint torques (τ1 hip, τ2 knee).
        let mut f = Vector5::new(0.0, 0.0, -tau[1], tau[1] - tau[0], tau[0]);
        // Velocity-product and gravity terms, moved to the right-hand side.
        for j in 0..3 {
            f[0] += self.c[j] * phi[j].sin() * phid[j] * phid[j];
            f[1] += self.c[j] * phi[j].cos() * phid[j] * phid[j];
            for k in 0..3 {
                f[2 + j] -= self.d[j][k] * (phi[j] - phi[k]).sin() * phid[k] * phid[k];
            }
            f[2 + j] += g * self.c[j] * phi[j].sin();
        }
        f[1] -= self.total_mass * g;
        if sw.contact {
            for (i, &pt) in POINTS.iter().enumerate() {
                let (p, [jx, jy]) = self.point(q, pt);
                forces.normal[i] = 0.0;
                forces.tangential[i] = 0.0;
                if p.y >= 0.0 {
                    continue;
                }
                let vx = jx.dot(qd);
                let vy = jy.dot(qd);
                let fn_ = (-self.p.contact_stiffness * p.y - self.p.contact_damping * vy).max(0.0);
                let a = anchor[i].unwrap_or(p.x);
                let limit = self.p.friction * fn_;
                let ft = (-self.p.friction_stiffness * (p.x - a) - self.p.friction_damping * vx)
                    .clamp(-limit, limit);
                forces.normal[i] = fn_;
                forces.tangential[i] = ft;
                f += jx * ft + jy * fn_;
            }
        }
        let m = self.mass_matrix(q);
        m.lu().solve(&f).expect("mass matrix is positive definite")
    }

    /// Advance one physics sub-step of `dt_sim`, then update the contact anchors.
    pub fn step(&self, s: &mut State, target: [f64; 2], sw: Switches) -> Forces {
        let h = self.p.dt_sim;
        let mut forces = Forces::default();
        match self.p.integrator {
            Integrator::Rk4 => {
                let (q0, v0) = (s.q, s.qd);
                let mut scratch = Forces::default();
                let a1 = self.acceleration(&q0, &v0, &s.anchor, target, sw, &mut forces);
                let (q1, v1) = (q0 + v0 * (h / 2.0), v0 + a1 * (h / 2.0));
                let a2 = self.acceleration(&q1, &v1, &s.anchor, target, sw, &mut scratch);
                let (q2, v2) = (q0 + v1 * (h / 2.0), v0 + a2 * (h / 2.0));
                let a3 = self.acceleration(&q2, &v2, &s.anchor, target, sw, &mut scratch);
                let (q3, v3) = (q0 + v2 * h, v0 + a3 * h);
                let a4 = self.acceleration(&q3, &v3, &s.anchor, target, sw, &mut scratch);
                s.q = q0 + (v0 + v1 * 2.0 + v2 * 2.0 + v3) * (h / 6.0);
                s.qd = v0 + (a1 + a2 * 2.0 + a3 * 2.0 + a4) * (h / 6.0);
            }
            Integrator::SemiImplicitEuler => {
                let a = self.acceleration(&s.q, &s.qd, &s.anchor, target, sw, &mut forces);
                s.qd += a * h;
                s.q += s.qd * h;
            }
        }
        if sw.contact {
            self.update_anchors(s);
        } else {
            s.anchor = [None; 5];
        }
        forces
    }

    /// Stick–slip bookkeeping after a step: a point that touches keeps (or gets) an anchor; if
    /// the spring would exceed the friction cone the anchor slides so the force sits on the cone.
    pub fn update_anchors(&self, s: &mut State) {
        for (i, &pt) in POINTS.iter().enumerate() {
            let (p, [jx, jy]) = self.point(&s.q, pt);
            if p.y >= 0.0 {
                s.anchor[i] = None;
                continue;
            }
            let Some(a) = s.anchor[i] else {
                s.anchor[i] = Some(p.x);
                continue;
            };
            let vx = jx.dot(&s.qd);
            let vy = jy.dot(&s.qd);
            let fn_ = (-self.p.contact_stiffness * p.y - self.p.contact_damping * vy).max(0.0);
            let limit = self.p.friction * fn_;
            let ft = -self.p.friction_stiffness * (p.x - a) - self.p.friction_damping * vx;
            if ft.abs() > limit {
                let fc = ft.signum() * limit;
                s.anchor[i] =
                    Some(p.x + (fc + self.p.friction_damping * vx) / self.p.friction_stiffness);
            }
        }
    }

    /// Kinetic + potential energy (J), potential measured from y = 0.
    pub fn energy(&self, s: &State, sw: Switches) -> f64 {
        let g = if sw.gravity { self.p.gravity } else { 0.0 };
        let kinetic = 0.5 * s.qd.dot(&(self.mass_matrix(&s.q) * s.qd));
        let mut height = self.total_mass * s.q[1];
        for j in 0..3 {
            height += self.c[j] * s.q[2 + j].cos();
        }
        kinetic + g * height
    }

    /// CoM positions and velocities of the links [S, H, T].
    pub(crate) fn link_coms(&self, s: &State) -> [(Vector2<f64>, Vector2<f64>); 3] {
        let e = |phi: f64| Vector2::new(phi.sin(), phi.cos());
        let t = |phi: f64| Vector2::new(phi.cos(), -phi.sin());
        let mut base = Vector2::new(s.q[0], s.q[1]);
        let mut vbase = Vector2::new(s.qd[0], s.qd[1]);
        let mut out = [(Vector2::zeros(), Vector2::zeros()); 3];
        for j in 0..3 {
            let (phi, phid, l) = (s.q[2 + j], s.qd[2 + j], self.len[j]);
            out[j] = (base + 0.5 * l * e(phi), vbase + 0.5 * l * t(phi) * phid);
            base += l * e(phi);
            vbase += l * t(phi) * phid;
        }
        out
    }

    /// Linear momentum (N·s) and angular momentum about the origin (N·m·s, counter-clockwise
    /// positive; the link angles are clockwise-positive, hence the minus on the spin terms).
    pub fn momentum(&self, s: &State) -> (Vector2<f64>, f64) {
        let mut p = Vector2::zeros();
        let mut l = 0.0;
        for (j, (c, v)) in self.link_coms(s).into_iter().enumerate() {
            p += self.mass[j] * v;
            l += self.mass[j] * (c.x * v.y - c.y * v.x) - self.inertia[j] * s.qd[2 + j];
        }
        (p, l)
    }
}

impl State {
    /// A state at rest at joint angles (θ1, θ2) and pitch θp, the foot at (x, y).
    pub fn at_pose(hip: f64, knee: f64, pitch: f64, x: f64, y: f64) -> Self {
        let phi_s = pitch;
        let phi_h = phi_s + knee;
        let phi_t = phi_h + hip;
        State {
            q: Vector5::new(x, y, phi_s, phi_h, phi_t),
            qd: Vector5::zeros(),
            anchor: [None; 5],
        }
    }
}
