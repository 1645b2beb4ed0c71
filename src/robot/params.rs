//! Table 1 of the paper and the simulation choices of docs/model.md §3, as data.
//!
//! Every field can be overridden from a config file (`[robot]` table, radians and SI units).
//! Values marked (c) are choices made here where the paper is silent or illegible; where a
//! default differs from the first choice, the field's doc says why and what was measured
//! (docs/departures.md).

use serde::{Deserialize, Serialize};

/// Which integrator advances the plant over one physics sub-step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Integrator {
    /// Classical 4th-order Runge–Kutta: 4 force evaluations per sub-step.
    Rk4,
    /// Semi-implicit (symplectic) Euler: 1 force evaluation per sub-step.
    SemiImplicitEuler,
}

/// Physical parameters of the robot and of its simulation (docs/model.md §2–3).
///
/// Links: trunk (carries the head), thigh, shank (its free end is the foot). Joint 1 is the
/// hip (trunk vs thigh), joint 2 the knee (thigh vs shank). Angles in radians.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobotParams {
    /// Trunk length (m). Lost from Table 1; default 0.5 (c).
    ///
    /// At 0.7 m a rise that keeps contact with the ground exists (`standup feasibility`), but the
    /// learners do not gain from it, so the default stays 0.5 m: docs/experiments.md, "Trunk length".
    pub trunk_length: f64,
    /// Thigh length (m), Table 1 (a).
    pub thigh_length: f64,
    /// Shank length (m), Table 1 (a).
    pub shank_length: f64,
    /// Link width (m), Table 1 (a); sets the sole width and the rectangle inertia.
    ///
    /// A near point foot (the alternative to the 0.2-m sole) makes the rise harder, not easier. With
    /// `standup feasibility --hip-range -30,205 --knee-range -155,30 --keyframes 6 --evals
    /// 4000 --seed 1`, the best hip height is 1.25 m at 0.2 m (the best fell at 3.6 s) and
    /// 0.24 m at 0.02 m (it fell at 0.59 s). With the plain learner from seated (16 seeds ×
    /// 1000 trials), 0.02 m gave no success.
    pub link_width: f64,
    /// Trunk mass (kg), Table 1 (a).
    pub trunk_mass: f64,
    /// Thigh mass (kg), Table 1 (a).
    pub thigh_mass: f64,
    /// Shank mass (kg), Table 1 (a).
    pub shank_mass: f64,
    /// Gravity (m/s²) (c).
    pub gravity: f64,

    /// Hip torque limit (N·m), Table 1 (a).
    pub hip_torque_max: f64,
    /// Knee torque limit (N·m), Table 1 (a).
    pub knee_torque_max: f64,
    /// Hip position gain k1 (N·m/rad), Table 1 (a).
    pub hip_kp: f64,
    /// Knee position gain k2 (N·m/rad), Table 1 (a).
    pub knee_kp: f64,
    /// Hip velocity gain b1 (N·m·s/rad), Table 1 (a).
    pub hip_kd: f64,
    /// Knee velocity gain b2 (N·m·s/rad), Table 1 (a).
    pub knee_kd: f64,

    /// Soft stop: lowest hip angle θ1 (rad) (c).
    pub hip_min: f64,
    /// Soft stop: highest hip angle θ1 (rad) (c). The first choice was 170°; default **210°**
    /// (the trunk may swing past the thigh, as planar links built side by side can), the
    /// first relaxation (docs/model.md §3.7) under which a rise from the seated x(0) was found
    /// (`standup feasibility`; the kept controller is `tests/fixtures/standup_controller.json`).
    /// The searches at 170°, 180°, 200° and 210°: docs/experiments.md, "Hip stop".
    ///
    /// The actor's hip command range of docs/model.md §4.2 must then reach 205°: m = 87.5°, h = 117.5°.
    pub hip_max: f64,
    /// Soft stop: lowest knee angle θ2 (rad) (c).
    pub knee_min: f64,
    /// Soft stop: highest knee angle θ2 (rad) (c).
    ///
    /// Measured, not changed: with the knee pressed into this 5° stop (the actor's lock, knee
    /// command 30°), the standing robot is not passively stable. Started upright at rest, no
    /// constant hip set-point in [−10°, 6°] keeps it up for 4 s. With a straight stop
    /// (0°, stop stiffness 1e4) the same lock stands for hip set-points −6° … 3°, from pitch
    /// rates up to ±20°/s. Learning does not gain from it:
    /// `standup train --task plain --seeds 0..64 --trials 2000 --set robot.knee_max=0
    /// --set robot.stop_stiffness=10000` gave 0/64, against 1/64 with the defaults. The
    /// learned rises do not arrive slowly enough for any stance to catch them.
    pub knee_max: f64,
    /// Stop stiffness k_lim (N·m/rad) (c).
    pub stop_stiffness: f64,
    /// Stop damping b_lim (N·m·s/rad) (c).
    pub stop_damping: f64,

    /// Ground normal stiffness k_n (N/m) (c).
    pub contact_stiffness: f64,
    /// Ground normal damping b_n (N·s/m) (c).
    pub contact_damping: f64,
    /// Tangential (stick) stiffness k_t (N/m) (c).
    pub friction_stiffness: f64,
    /// Tangential (stick) damping b_t (N·s/m) (c).
    pub friction_damping: f64,
    /// Coulomb friction coefficient μ (c).
    pub friction: f64,

    /// Physics sub-step (s) (c).
    pub dt_sim: f64,
    /// Integrator of the sub-step.
    pub integrator: Integrator,

    /// Initial hip angle θ1 (rad), Table 2 (a/c): 150°.
    pub initial_hip: f64,
    /// Initial knee angle θ2 (rad), Table 2 (a/c): −120°.
    pub initial_knee: f64,
    /// Initial pitch θp (rad), Table 2 (a/c): −30°.
    pub initial_pitch: f64,
    /// Settle phase before every trial (s), docs/model.md §3.5. The first choice was 0.5 s (c);
    /// measured (`standup simulate --no-settle`): at 0.5 s the hip still moves at 0.26 rad/s
    /// (the servo lets the trunk sag back from 150° to 141°, an underdamped swing), and all
    /// joint and pitch rates fall below 1e-3 rad/s only after 2.5 s. Default 3 s. The settle
    /// runs once per plant, not per trial, so its length costs nothing.
    pub settle_time: f64,
    /// Largest shift (rad) of each start angle (hip, knee, pitch) of a training trial's start,
    /// drawn from (seed, trial) and settled as the evaluation's perturbed starts are; 0 (the
    /// default) = every trial from x(0), the paper's schedule.
    pub train_perturb: f64,

    /// Hip lift-off height (m): hip contact is a failure only after the hip rose above it.
    pub hip_lift_height: f64,
    /// Whether knee contact is a failure (docs/model.md §3.6 optional rule; off by default).
    pub fail_on_knee: bool,
}

impl Default for RobotParams {
    fn default() -> Self {
        let deg = std::f64::consts::PI / 180.0;
        RobotParams {
            trunk_length: 0.5,
            thigh_length: 0.5,
            shank_length: 0.5,
            link_width: 0.2,
            trunk_mass: 20.0,
            thigh_mass: 20.0,
            shank_mass: 20.0,
            gravity: 9.81,
            hip_torque_max: 260.0,
            knee_torque_max: 700.0,
            hip_kp: 100.0,
            knee_kp: 300.0,
            hip_kd: 10.0,
            knee_kd: 30.0,
            hip_min: -40.0 * deg,
            hip_max: 210.0 * deg,
            knee_min: -160.0 * deg,
            knee_max: 5.0 * deg,
            stop_stiffness: 2000.0,
            stop_damping: 50.0,
            contact_stiffness: 1.0e5,
            contact_damping: 1.0e3,
            friction_stiffness: 1.0e5,
            friction_damping: 1.0e3,
            friction: 1.0,
            dt_sim: 1.0e-3,
            integrator: Integrator::Rk4,
            initial_hip: 150.0 * deg,
            initial_knee: -120.0 * deg,
            initial_pitch: -30.0 * deg,
            settle_time: 3.0,
            train_perturb: 0.0,
            hip_lift_height: 0.10,
            fail_on_knee: false,
        }
    }
}

/// Smallest physics sub-step `robot.dt_sim` (s): a bound so that a typo cannot make every
/// trial take days.
pub(crate) const MIN_DT_SIM: f64 = 1e-6;

/// Longest settle phase `robot.settle_time` (s), for the same reason.
pub(crate) const MAX_SETTLE_TIME: f64 = 100.0;

/// Most sub-steps of the settle phase (`settle_time / dt_sim`): 10^7, a few seconds of wall
/// time.
pub(crate) const MAX_SETTLE_STEPS: f64 = 1e7;

impl RobotParams {
    /// Total length l = trunk + thigh + shank (m); the Exp. 1 reward is (y/l)² − 1.
    pub fn total_length(&self) -> f64 {
        self.trunk_length + self.thigh_length + self.shank_length
    }

    /// Check every field; the message names the field, its value and what is allowed.
    pub fn validate(&self) -> crate::Result<()> {
        let positive = [
            ("trunk_length", self.trunk_length),
            ("thigh_length", self.thigh_length),
            ("shank_length", self.shank_length),
            ("link_width", self.link_width),
            ("trunk_mass", self.trunk_mass),
            ("thigh_mass", self.thigh_mass),
            ("shank_mass", self.shank_mass),
            ("hip_torque_max", self.hip_torque_max),
            ("knee_torque_max", self.knee_torque_max),
            ("dt_sim", self.dt_sim),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::Error::bad(format!(
                    "robot.{name} = {v}: must be a finite number > 0"
                )));
            }
        }
        let non_negative = [
            ("gravity", self.gravity),
            ("hip_kp", self.hip_kp),
            ("knee_kp", self.knee_kp),
            ("hip_kd", self.hip_kd),
            ("knee_kd", self.knee_kd),
            ("stop_stiffness", self.stop_stiffness),
            ("stop_damping", self.stop_damping),
            ("contact_stiffness", self.contact_stiffness),
            ("contact_damping", self.contact_damping),
            ("friction_stiffness", self.friction_stiffness),
            ("friction_damping", self.friction_damping),
            ("friction", self.friction),
            ("settle_time", self.settle_time),
            ("hip_lift_height", self.hip_lift_height),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::Error::bad(format!(
                    "robot.{name} = {v}: must be a finite number >= 0"
                )));
            }
        }
        if self.dt_sim > 0.01 {
            return Err(crate::Error::bad(format!(
                "robot.dt_sim = {}: must be at most 0.01 s (contact stiffness needs small steps)",
                self.dt_sim
            )));
        }
        if self.dt_sim < MIN_DT_SIM {
            return Err(crate::Error::bad(format!(
                "robot.dt_sim = {}: must be at least {MIN_DT_SIM} s (smaller steps only cost \
                 time: RK4 at 1e-3 s is converged)",
                self.dt_sim
            )));
        }
        if self.settle_time > MAX_SETTLE_TIME {
            return Err(crate::Error::bad(format!(
                "robot.settle_time = {}: must be at most {MAX_SETTLE_TIME} s (the robot is at \
                 rest after about 3 s)",
                self.settle_time
            )));
        }
        let settle_steps = self.settle_time / self.dt_sim;
        if settle_steps > MAX_SETTLE_STEPS {
            return Err(crate::Error::bad(format!(
                "robot.settle_time = {}, robot.dt_sim = {}: {settle_steps:.0} settle sub-steps; \
                 at most {MAX_SETTLE_STEPS} (shorten the settle or raise robot.dt_sim)",
                self.settle_time, self.dt_sim
            )));
        }
        if !(self.train_perturb.is_finite() && (0.0..=0.5).contains(&self.train_perturb)) {
            return Err(crate::Error::bad(format!(
                "robot.train_perturb = {}: must be in [0, 0.5] rad",
                self.train_perturb
            )));
        }
        for (lo_name, lo, hi_name, hi) in [
            ("hip_min", self.hip_min, "hip_max", self.hip_max),
            ("knee_min", self.knee_min, "knee_max", self.knee_max),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(crate::Error::bad(format!(
                    "robot.{lo_name} = {lo}, robot.{hi_name} = {hi}: need finite values with {lo_name} < {hi_name}"
                )));
            }
        }
        for (name, v) in [
            ("initial_hip", self.initial_hip),
            ("initial_knee", self.initial_knee),
            ("initial_pitch", self.initial_pitch),
        ] {
            if !v.is_finite() {
                return Err(crate::Error::bad(format!(
                    "robot.{name} = {v}: must be a finite angle in radians"
                )));
            }
        }
        Ok(())
    }
}
