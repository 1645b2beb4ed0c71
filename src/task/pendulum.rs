//! Doya's pendulum swing-up (docs/model.md §10): the learner's proving ground.
//!
//! ml² ω̇ = −μ ω + m g l sin θ + u, θ measured from upright (so θ = π hangs down),
//! |u| ≤ u_max, reward r = cos θ. Trials last 20 s and start hanging at rest (θ = π, ω = 0).
//!
//! * Over-rotation (docs/model.md §10): when the net rotation since the trial start exceeds 5π
//!   (2.5 turns), the trial ends as a **failure**, with terminal value V_fail = −τ (r = −1
//!   for ever), the same rule as a fall of the robot. Departure: the ReLe rule "r = −1 for 1 s,
//!   then end" is not used; docs/model.md §4.1 explains why a lump penalty can score better than it
//!   should, and one failure path keeps the learner code single. "Net rotation" (the unwrapped
//!   angle's distance from its start) is used rather than ∫|ω| dt, which a pumping swing-up
//!   would exceed within a few swings.
//! * Success, "swing up and hold": |θ| < π/4 continuously for ≥ 10 s within one trial.
//!
//! Integration: RK4 with `substeps` equal sub-steps per control step, u held constant; the
//! reward of a step is the mean of cos θ at the sub-step ends.
//!
//! Plant state (f32, per learner): `[θ (unwrapped), ω, θ at trial start, t, time upright,
//! success flag]`.

use crate::task::{StepEnd, Task, Transition};
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// Pendulum parameters (docs/model.md §10).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pendulum {
    /// m, mass (kg).
    pub mass: f32,
    /// l, length (m).
    pub length: f32,
    /// g (m/s²).
    pub gravity: f32,
    /// μ, viscous friction (N·m·s/rad).
    pub friction: f32,
    /// u_max, torque limit (N·m).
    pub u_max: f32,
    /// Trial length (s).
    pub trial_seconds: f32,
    /// RK4 sub-steps per control step.
    pub substeps: u32,
    /// Over-rotation limit on the net rotation within a trial (rad).
    pub over_rotation: f32,
    /// Upright criterion |θ| < this (rad).
    pub upright: f32,
    /// Time the pendulum must stay upright for a successful trial (s).
    pub hold_seconds: f32,
    /// Initial angle from upright (rad).
    pub theta0: f32,
    /// Start each trial at θ ~ U[−π, π) instead of `theta0` (Doya 2000's protocol, docs/model.md §10),
    /// drawn from the counter-based generator (stream `INITIAL_STATE`).
    pub random_start: bool,
}

impl Default for Pendulum {
    fn default() -> Self {
        Pendulum {
            mass: 1.0,
            length: 1.0,
            gravity: 9.8,
            friction: 0.01,
            u_max: 5.0,
            trial_seconds: 20.0,
            substeps: 5,
            over_rotation: 5.0 * PI,
            upright: 0.25 * PI,
            hold_seconds: 10.0,
            theta0: PI,
            random_start: false,
        }
    }
}

/// Indices into the plant state.
mod ix {
    pub(crate) const THETA: usize = 0;
    pub(crate) const OMEGA: usize = 1;
    pub(crate) const THETA_START: usize = 2;
    pub(crate) const TIME: usize = 3;
    pub(crate) const UP_TIME: usize = 4;
    pub(crate) const SUCCESS: usize = 5;
    pub(crate) const LEN: usize = 6;
}

/// θ wrapped into [−π, π).
#[inline]
pub fn wrap(theta: f32) -> f32 {
    (theta + PI).rem_euclid(2.0 * PI) - PI
}

impl Pendulum {
    /// Check the values.
    pub(crate) fn validate(&self) -> crate::Result<()> {
        let pos = [
            ("mass", self.mass),
            ("length", self.length),
            ("u_max", self.u_max),
            ("trial_seconds", self.trial_seconds),
            ("over_rotation", self.over_rotation),
            ("upright", self.upright),
            ("hold_seconds", self.hold_seconds),
        ];
        for (n, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::Error::bad(format!(
                    "pendulum.{n} = {v}: must be a positive number"
                )));
            }
        }
        if !(self.gravity.is_finite() && self.friction.is_finite() && self.friction >= 0.0) {
            return Err(crate::Error::bad(
                "pendulum.gravity and pendulum.friction must be finite, friction ≥ 0",
            ));
        }
        if !self.theta0.is_finite() {
            return Err(crate::Error::bad(format!(
                "pendulum.theta0 = {}: must be a finite angle in radians",
                self.theta0
            )));
        }
        if self.substeps == 0 || self.substeps > 1000 {
            return Err(crate::Error::bad(format!(
                "pendulum.substeps = {}: must be in 1..=1000",
                self.substeps
            )));
        }
        Ok(())
    }

    /// ω̇ for state (θ, ω) and torque u.
    #[inline]
    pub fn accel(&self, theta: f32, omega: f32, u: f32) -> f32 {
        let ml2 = self.mass * self.length * self.length;
        (-self.friction * omega + self.mass * self.gravity * self.length * theta.sin() + u) / ml2
    }

    /// One RK4 step of length h with torque u held.
    #[inline]
    pub(crate) fn rk4(&self, theta: f32, omega: f32, u: f32, h: f32) -> (f32, f32) {
        let k1t = omega;
        let k1w = self.accel(theta, omega, u);
        let k2t = omega + 0.5 * h * k1w;
        let k2w = self.accel(theta + 0.5 * h * k1t, k2t, u);
        let k3t = omega + 0.5 * h * k2w;
        let k3w = self.accel(theta + 0.5 * h * k2t, k3t, u);
        let k4t = omega + h * k3w;
        let k4w = self.accel(theta + h * k3t, k4t, u);
        (
            theta + h / 6.0 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t),
            omega + h / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w),
        )
    }
}

impl Task for Pendulum {
    fn name(&self) -> &'static str {
        "pendulum"
    }
    fn obs_dim(&self) -> usize {
        2
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn state_len(&self) -> usize {
        ix::LEN
    }
    fn reward_range(&self) -> (f32, f32) {
        (-1.0, 1.0)
    }
    fn periodic_inputs(&self) -> u32 {
        0b01
    }
    fn default_mu(&self) -> Vec<f32> {
        // Radii 0.33 rad and 1 rad/s; see `config::Experiment::for_task`.
        vec![3.0, 1.0]
    }
    fn action_map(&self, _j: usize) -> (f32, f32) {
        (0.0, self.u_max)
    }
    fn trial_seconds(&self) -> f32 {
        self.trial_seconds
    }
    fn reset(&self, seed: u32, trial: u32, s: &mut [f32]) {
        s[..ix::LEN].fill(0.0);
        let theta0 = if self.random_start {
            let h = crate::rng::key(seed, trial, 0, crate::rng::stream::INITIAL_STATE);
            PI * (2.0 * crate::rng::unit_open(h) - 1.0)
        } else {
            self.theta0
        };
        s[ix::THETA] = theta0;
        s[ix::THETA_START] = theta0;
    }
    fn eval_start(&self, seed: u32, k: u32, perturb: f32, s: &mut [f32]) {
        self.reset(seed, 0, s);
        if k > 0 {
            let u = crate::rng::uniform(seed, k, 0, crate::rng::stream::EVAL_START);
            s[ix::THETA] += perturb * (2.0 * u - 1.0);
            s[ix::THETA_START] = s[ix::THETA];
        }
    }
    fn observe(&self, s: &[f32], _subtask: usize, obs: &mut [f32]) {
        obs[0] = wrap(s[ix::THETA]);
        obs[1] = s[ix::OMEGA];
    }
    fn advance(&self, s: &mut [f32], action: &[f32], _subtask: usize, dt: f32) -> Transition {
        let u = action[0].clamp(-self.u_max, self.u_max);
        let n = self.substeps;
        let h = dt / n as f32;
        let (mut theta, mut omega) = (s[ix::THETA], s[ix::OMEGA]);
        let mut reward = 0.0;
        for _ in 0..n {
            (theta, omega) = self.rk4(theta, omega, u, h);
            reward += theta.cos();
        }
        reward /= n as f32;
        s[ix::THETA] = theta;
        s[ix::OMEGA] = omega;
        // Time is counted in steps of dt from the start: t = k·dt up to rounding.
        let t = s[ix::TIME] + dt;
        s[ix::TIME] = t;
        if wrap(theta).abs() < self.upright {
            s[ix::UP_TIME] += dt;
        } else {
            s[ix::UP_TIME] = 0.0;
        }
        // Half a step of slack absorbs the f32 rounding of the summed times.
        if s[ix::UP_TIME] >= self.hold_seconds - 0.5 * dt {
            s[ix::SUCCESS] = 1.0;
        }
        let end = if (theta - s[ix::THETA_START]).abs() > self.over_rotation {
            StepEnd::Failed
        } else if t >= self.trial_seconds - 0.5 * dt {
            StepEnd::Timeout
        } else {
            StepEnd::Running
        };
        Transition {
            reward,
            end,
            success: s[ix::SUCCESS] != 0.0,
        }
    }
}
