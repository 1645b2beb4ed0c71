//! Experiment 1, "plain" (docs/model.md §5): one actor–critic on (θ1, θ̇1, θ2, θ̇2, d, ḋ), reward
//! (y/l)² − 1 with y the head height, −1 and the end of the trial on a fall, 10-s trials from
//! the settled seated state x(0).
//!
//! Success (docs/model.md §3.6, (c)): the trial reaches its end without a fall, and the head stayed at
//! or above 0.9 l during the final second.
//!
//! Plant state (per learner): a `PlainState` — the robot's f32 state plus the step count
//! and the time the head has continuously been high.

use crate::robot::lane::LANES;
use crate::robot::{self, batch, Plant, RobotParams, RobotState, Switches};
use crate::task::{Progress, StepEnd, Task, Transition};
use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};

/// Parameters of the plain task: the robot and what is rewarded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlainParams {
    /// Trial length (s), (a).
    pub trial_seconds: f32,
    /// Head height counted as standing, as a fraction of the total length l (c).
    pub stand_fraction: f32,
    /// How long the head must stay that high at the end of a trial (s) (c).
    pub stand_seconds: f32,
    /// Set-point map of the hip: the actor's squashed output s ∈ (−1, 1) becomes
    /// θd1 = hip_mid + s · (hip_up if s > 0 else hip_down) (rad).
    ///
    /// Defaults (c): s = 0 commands the seated pose of Table 2, so exploration starts from rest; the
    /// top, about 293° (hip_up 2.5 rad), lies past the hip's 210° soft stop, so the actor throws
    /// the trunk against the stop with any s ≥ 0.42 instead of needing s → 1. Why, and the sweep
    /// of the map's ends: docs/experiments.md, "Set-point map".
    pub hip_mid: f32,
    pub hip_up: f32,
    pub hip_down: f32,
    /// Set-point map of the knee, as for the hip: seated −120°, range [−220°, 30°] (the bottom
    /// past the −160° stop: docs/experiments.md, "Set-point map", (3)).
    ///
    /// Departure from the first choice (c), measured: the top of the range is 30°, past the knee's
    /// soft stop at 5° (first choice: 5°), so that the actor can lock the knee straight against the
    /// stop with any s ≥ 0.8 instead of holding exactly s = 0.96 (the 5° top) with an
    /// atan-squashed output of about 10. Started upright (robot.initial_* = 0; a
    /// balance-only check, 16 seeds × 150 trials, the robot tasks' learner defaults):
    /// range to 5°: 0/16 learners balanced for a whole 10-s trial (longest hold 1.0–1.9 s);
    /// to 30°: 16/16, first after a median of 25 trials (4–59). From the seated start
    /// (8 seeds × 1000 trials) the rise itself stays the bottleneck: 0/8 either way, best
    /// head 1.53 m (to 30°) and 1.48 m (to 5°).
    pub knee_mid: f32,
    pub knee_up: f32,
    pub knee_down: f32,
    /// Initial inverse widths μ of new units for (θ1, θ̇1, θ2, θ̇2, d, ḋ), docs/model.md §5 (a).
    pub mu: [f32; 6],
}

impl Default for PlainParams {
    fn default() -> Self {
        let deg = std::f32::consts::PI / 180.0;
        PlainParams {
            trial_seconds: 10.0,
            stand_fraction: 0.9,
            stand_seconds: 1.0,
            hip_mid: 150.0 * deg,
            // 2.5 rad ≈ 143°: the top at ≈ 293°, past the 210° stop (doc of `hip_mid`).
            hip_up: 2.5,
            hip_down: 180.0 * deg,
            knee_mid: -120.0 * deg,
            knee_up: 150.0 * deg,
            // 1.75 rad ≈ 100°: the bottom at ≈ −220°, past the −160° stop.
            knee_down: 1.75,
            mu: [2.3, 0.18, 2.3, 0.18, 8.0, 0.5],
        }
    }
}

impl PlainParams {
    /// Check the values; messages name the field.
    pub(crate) fn validate(&self) -> crate::Result<()> {
        for (name, v) in [
            ("trial_seconds", self.trial_seconds),
            ("stand_fraction", self.stand_fraction),
            ("hip_up", self.hip_up),
            ("hip_down", self.hip_down),
            ("knee_up", self.knee_up),
            ("knee_down", self.knee_down),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(crate::Error::bad(format!(
                    "plain.{name} = {v}: must be a finite number > 0"
                )));
            }
        }
        if !(self.stand_seconds >= 0.0 && self.stand_seconds <= self.trial_seconds) {
            return Err(crate::Error::bad(format!(
                "plain.stand_seconds = {}: must be in [0, trial_seconds = {}]",
                self.stand_seconds, self.trial_seconds
            )));
        }
        if let Some(m) = self.mu.iter().find(|m| !(m.is_finite() && **m > 0.0)) {
            return Err(crate::Error::bad(format!(
                "plain.mu contains {m}: every inverse width must be a finite number > 0"
            )));
        }
        Ok(())
    }
}

/// Per-learner plant state of the robot tasks.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub(crate) struct PlainState {
    pub robot: RobotState,
    /// Control steps taken in this trial.
    pub steps: u32,
    /// Control steps for which the head has continuously been at or above the standing height.
    pub high_steps: u32,
    /// Highest head height in this trial (m), a progress measure for the logs.
    pub peak_head: f32,
    /// Longest run of `high_steps` in this trial (control steps), a progress measure for
    /// the logs: the longest the head has stayed at or above the standing height.
    pub longest_high: u32,
}

/// f32 words of a [`PlainState`].
pub(crate) const PLAIN_STATE_LEN: usize = std::mem::size_of::<PlainState>() / 4;

/// The plain task, ready to run: parameters plus what is derived from them once.
#[derive(Debug, Clone)]
pub struct Plain {
    pub params: PlainParams,
    pub robot: RobotParams,
    pub plant: Plant,
    /// x(0): the settled seated state (docs/model.md §3.5).
    pub start: RobotState,
    /// Sub-steps per control step.
    substeps: u32,
    /// Standing height 0.9 l (m) and 1/l.
    stand_height: f32,
    inv_length: f32,
    /// `plain`, or `grid` for the fixed-grid baseline (docs/model.md §7): the same task, learned with
    /// fixed-grid networks (`learner.basis = "grid"`).
    name: &'static str,
}

impl Plain {
    /// Derive the plant and x(0). `dt` is the control step of the learner.
    pub fn new(params: PlainParams, robot: RobotParams, dt: f64) -> crate::Result<Plain> {
        params.validate()?;
        robot.validate()?;
        let plant = Plant::new(&robot, Switches::default());
        let start = robot::initial_state(&robot, &plant);
        let l = robot.total_length() as f32;
        Ok(Plain {
            substeps: robot::substeps_per_control(dt, robot.dt_sim),
            stand_height: params.stand_fraction * l,
            inv_length: 1.0 / l,
            params,
            robot,
            plant,
            start,
            name: "plain",
        })
    }

    /// The same task under the name `grid`, for the fixed-grid baseline of docs/model.md §7.
    pub(crate) fn grid(params: PlainParams, robot: RobotParams, dt: f64) -> crate::Result<Plain> {
        Ok(Plain {
            name: "grid",
            ..Plain::new(params, robot, dt)?
        })
    }

    fn state<'a>(&self, s: &'a [f32]) -> &'a PlainState {
        bytemuck::from_bytes(bytemuck::cast_slice(&s[..PLAIN_STATE_LEN]))
    }

    fn state_mut<'a>(&self, s: &'a mut [f32]) -> &'a mut PlainState {
        bytemuck::from_bytes_mut(bytemuck::cast_slice_mut(&mut s[..PLAIN_STATE_LEN]))
    }

    /// Physics sub-steps per control step.
    pub(crate) fn substeps(&self) -> u32 {
        self.substeps
    }

    /// Servo set-points (θd1, θd2) of squashed actor outputs s ∈ (−1, 1).
    pub(crate) fn set_points(&self, s: [f32; 2]) -> [f32; 2] {
        let p = &self.params;
        let map = |s: f32, mid: f32, up: f32, down: f32| mid + s * if s > 0.0 { up } else { down };
        [
            map(s[0], p.hip_mid, p.hip_up, p.hip_down),
            map(s[1], p.knee_mid, p.knee_up, p.knee_down),
        ]
    }

    /// The start pose of x(0) with its angles (hip, knee, pitch) shifted by `shift` (rad),
    /// placed on the floor and settled as x(0) is ([`robot::settle`]); `None` when the robot
    /// falls during the settle or is not at rest at its end ([`at_rest`]).
    pub(crate) fn shifted_start(&self, shift: [f32; 3]) -> Option<RobotState> {
        let r = &self.robot;
        let mut st = robot::place(
            &self.plant,
            r.initial_hip as f32 + shift[0],
            r.initial_knee as f32 + shift[1],
            r.initial_pitch as f32 + shift[2],
            0.0,
        );
        let failure = robot::settle(&self.plant, &mut st, r.settle_time);
        (failure == 0 && at_rest(&st)).then_some(st)
    }

    /// Perturbed start `k` of the run with `seed`, with shifts of up to ±`perturb` rad drawn
    /// from `stream` ([`start_shift`]): the first of [`START_DRAWS`] draws whose settle ends
    /// at rest without a fall, so that every start is one the policy can still act from (a
    /// shift that bends an upright knee buckles during the settle); x(0) if none does.
    pub(crate) fn perturbed_start(
        &self,
        seed: u32,
        k: u32,
        perturb: f32,
        stream: u32,
    ) -> RobotState {
        (0..START_DRAWS)
            .find_map(|draw| self.shifted_start(start_shift(seed, k, draw, perturb, stream)))
            .unwrap_or(self.start)
    }

    /// The robot's observables in a plant state slice.
    pub(crate) fn observation(&self, s: &[f32]) -> batch::Observation {
        batch::observe(&self.plant, &self.state(s).robot)
    }
}

impl Task for Plain {
    fn name(&self) -> &'static str {
        self.name
    }
    fn obs_dim(&self) -> usize {
        6
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn state_len(&self) -> usize {
        PLAIN_STATE_LEN
    }
    fn reward_range(&self) -> (f32, f32) {
        (-1.0, 0.0)
    }
    fn default_mu(&self) -> Vec<f32> {
        self.params.mu.to_vec()
    }
    /// The learner's command is the squashed output s itself; `Plain::set_points` maps it.
    fn action_map(&self, _j: usize) -> (f32, f32) {
        (0.0, 1.0)
    }
    fn trial_seconds(&self) -> f32 {
        self.params.trial_seconds
    }
    /// x(0), or with `robot.train_perturb` > 0 a start shifted from (seed, trial) as the
    /// evaluation's are, from a stream of its own ([`Plain::perturbed_start`]).
    fn reset(&self, seed: u32, trial: u32, s: &mut [f32]) {
        let perturb = self.robot.train_perturb as f32;
        let robot = if perturb > 0.0 {
            self.perturbed_start(seed, trial, perturb, crate::rng::stream::TRAIN_START)
        } else {
            self.start
        };
        *self.state_mut(s) = PlainState {
            robot,
            ..Default::default()
        };
    }
    fn eval_start(&self, seed: u32, k: u32, perturb: f32, s: &mut [f32]) {
        let robot = if k == 0 {
            self.start
        } else {
            self.perturbed_start(seed, k, perturb, crate::rng::stream::EVAL_START)
        };
        *self.state_mut(s) = PlainState {
            robot,
            ..Default::default()
        };
    }
    fn gpu_obstacle(&self) -> Option<String> {
        (self.robot.train_perturb > 0.0).then(|| {
            "perturbed training starts (robot.train_perturb > 0) are drawn and settled by the \
             CPU backend only"
                .into()
        })
    }
    fn progress(&self, s: &[f32]) -> Option<Progress> {
        let st = self.state(s);
        Some(Progress {
            peak_head: st.peak_head,
            hold_steps: st.longest_high,
        })
    }
    fn observe(&self, s: &[f32], _subtask: usize, obs: &mut [f32]) {
        let o = self.observation(s);
        obs[..6].copy_from_slice(&[
            o.theta1,
            o.dtheta1,
            o.theta2,
            o.dtheta2,
            o.com_offset,
            o.com_offset_rate,
        ]);
    }
    fn advance(&self, s: &mut [f32], action: &[f32], _subtask: usize, dt: f32) -> Transition {
        let set_points = self.set_points([action[0], action[1]]);
        batch::advance(
            &self.plant,
            &mut self.state_mut(s).robot,
            set_points,
            self.substeps,
        );
        self.after_robot(s, dt)
    }
    fn advance_many(
        &self,
        states: &mut [&mut [f32]],
        actions: &[&[f32]],
        _subtasks: &[usize],
        dt: f32,
        out: &mut [Transition],
    ) {
        self.advance_robots(states, actions, dt, out);
    }
}

impl Plain {
    /// [`Task::advance_many`]: the robots [`LANES`] at a time in vector lanes (a lone one by
    /// [`batch::advance`]), then each learner's bookkeeping ([`Plain::after_robot`]).
    pub(crate) fn advance_robots(
        &self,
        states: &mut [&mut [f32]],
        actions: &[&[f32]],
        dt: f32,
        out: &mut [Transition],
    ) {
        for (c, group) in states.chunks_mut(LANES).enumerate() {
            let i0 = c * LANES;
            if group.len() == 1 {
                let set_points = self.set_points([actions[i0][0], actions[i0][1]]);
                let st = self.state_mut(group[0]);
                batch::advance(&self.plant, &mut st.robot, set_points, self.substeps);
            } else {
                // Lanes past the group's end step a copy of its first robot, and are dropped.
                let first = self.state(group[0]).robot;
                let mut robots = [first; LANES];
                let mut targets = [self.set_points([actions[i0][0], actions[i0][1]]); LANES];
                for (l, s) in group.iter().enumerate() {
                    robots[l] = self.state(s).robot;
                    targets[l] = self.set_points([actions[i0 + l][0], actions[i0 + l][1]]);
                }
                batch::advance_lanes(&self.plant, &mut robots, &targets, self.substeps);
                for (l, s) in group.iter_mut().enumerate() {
                    self.state_mut(s).robot = robots[l];
                }
            }
            for (l, s) in group.iter_mut().enumerate() {
                out[i0 + l] = self.after_robot(s, dt);
            }
        }
    }

    /// The control step's bookkeeping after the robot moved: step count, head height, the
    /// reward, failure, timeout and success ([`Task::advance`]).
    fn after_robot(&self, s: &mut [f32], dt: f32) -> Transition {
        let st = self.state_mut(s);
        st.steps += 1;
        let o = batch::observe(&self.plant, &st.robot);
        st.peak_head = st.peak_head.max(o.head_height);
        if o.head_height >= self.stand_height {
            st.high_steps += 1;
        } else {
            st.high_steps = 0;
        }
        st.longest_high = st.longest_high.max(st.high_steps);
        if st.robot.failure != 0 {
            return Transition {
                reward: -1.0,
                end: StepEnd::Failed,
                success: false,
            };
        }
        let y = o.head_height.max(0.0) * self.inv_length;
        let total = (self.params.trial_seconds / dt).round() as u32;
        let timeout = st.steps >= total;
        let hold = (self.params.stand_seconds / dt).round() as u32;
        Transition {
            reward: y * y - 1.0,
            end: if timeout {
                StepEnd::Timeout
            } else {
                StepEnd::Running
            },
            success: timeout && st.high_steps >= hold,
        }
    }
}

/// Draws of one perturbed start before it falls back to x(0) ([`Plain::perturbed_start`]).
pub(crate) const START_DRAWS: u32 = 16;

/// A settled robot is at rest when no coordinate moves faster than this (rad/s or m/s): the
/// seated x(0) settles to below 1e-3 (`robot.settle_time`), a sagging bent-knee stance moves
/// at 0.1–1 rad/s when its settle ends.
pub(crate) const REST_RATE: f32 = 0.05;

/// Whether no coordinate of `st` moves faster than [`REST_RATE`].
pub(crate) fn at_rest(st: &RobotState) -> bool {
    st.qd.iter().all(|v| v.abs() < REST_RATE)
}

/// The shifts (hip, knee, pitch) of draw `draw` of perturbed start `k` of the run with `seed`:
/// uniform in ±`perturb` rad each, from `stream` + the angle's index (draw 0 is the
/// evaluation's start as it was before starts were redrawn).
pub(crate) fn start_shift(seed: u32, k: u32, draw: u32, perturb: f32, stream: u32) -> [f32; 3] {
    std::array::from_fn(|j| {
        let u = crate::rng::uniform(seed, k, draw, stream + j as u32);
        perturb * (2.0 * u - 1.0)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plain() -> Plain {
        Plain::new(PlainParams::default(), RobotParams::default(), 0.01).unwrap()
    }

    /// The plain task started at rest in a pose (hip, knee, pitch in degrees).
    fn posed(hip: f64, knee: f64, pitch: f64, train_perturb_deg: f64) -> Plain {
        let robot = RobotParams {
            initial_hip: hip.to_radians(),
            initial_knee: knee.to_radians(),
            initial_pitch: pitch.to_radians(),
            train_perturb: train_perturb_deg.to_radians(),
            ..RobotParams::default()
        };
        Plain::new(PlainParams::default(), robot, 0.01).unwrap()
    }

    /// Every start a policy takes over from, for `seeds` × `n` starts: the evaluation's
    /// perturbed starts (3°) and the training starts.
    fn starts(t: &Plain, seeds: std::ops::Range<u32>, n: u32) -> Vec<(u32, u32, RobotState)> {
        let mut out = Vec::new();
        let mut s = vec![0.0f32; t.state_len()];
        for seed in seeds {
            for k in 1..=n {
                t.eval_start(seed, k, 3f32.to_radians(), &mut s);
                out.push((seed, k, t.state(&s).robot));
                t.reset(seed, k, &mut s);
                out.push((seed, k, t.state(&s).robot));
            }
        }
        out
    }

    #[test]
    fn every_perturbed_start_is_at_rest_and_standing_where_x0_stands() {
        // Seated (the paper's x(0)), upright (the balance stage) and the crouch of the last
        // sub-goal; training starts shifted by up to 6°.
        for (hip, knee, pitch) in [
            (150.0, -120.0, -30.0),
            (0.0, 0.0, 0.0),
            (211.0, -155.0, 5.0),
        ] {
            let t = posed(hip, knee, pitch, 6.0);
            let head0 = batch::observe(&t.plant, &t.start).head_height;
            for (seed, k, st) in starts(&t, 0..24, 10) {
                let o = batch::observe(&t.plant, &st);
                let rates = [o.dtheta1, o.dtheta2, o.dpitch, st.qd[0], st.qd[1]];
                assert!(
                    rates.iter().all(|r| r.abs() < REST_RATE),
                    "pose ({hip}, {knee}, {pitch}), seed {seed}, start {k}: rates {rates:?}"
                );
                // Not fallen: the head within 10 cm of x(0)'s, and holding the pose another
                // half second raises no failure.
                assert!(
                    (o.head_height - head0).abs() < 0.1,
                    "pose ({hip}, {knee}, {pitch}), seed {seed}, start {k}: head {} vs {head0}",
                    o.head_height
                );
                let mut held = st;
                assert_eq!(robot::settle(&t.plant, &mut held, 0.5), 0);
            }
        }
    }

    #[test]
    fn an_upright_start_with_a_bent_knee_is_redrawn_and_a_seated_one_never_is() {
        // Upright, a knee shifted into flexion buckles during the settle (the head reaches
        // the floor at about 2.7 s for 3°): that draw is refused.
        let up = posed(0.0, 0.0, 0.0, 0.0);
        assert!(up.shifted_start([0.0, -3f32.to_radians(), 0.0]).is_none());
        assert!(up.shifted_start([0.0, 3f32.to_radians(), 0.0]).is_some());
        let redrawn = (0..32)
            .flat_map(|seed| (1..=10).map(move |k| (seed, k)))
            .filter(|&(seed, k)| {
                let shift = start_shift(seed, k, 0, 3f32.to_radians(), EVAL);
                up.shifted_start(shift).is_none()
            })
            .count();
        // About half the draws bend the knee; most of those buckle.
        assert!((80..=200).contains(&redrawn), "{redrawn} of 320 redrawn");
        // Seated, the first draw always settles: the evaluation's starts (and so its records)
        // are the ones drawn before starts were redrawn.
        let seated = plain();
        for seed in 0..64 {
            for k in 1..=10 {
                let shift = start_shift(seed, k, 0, 3f32.to_radians(), EVAL);
                assert!(
                    seated.shifted_start(shift).is_some(),
                    "seed {seed}, start {k}"
                );
            }
        }
    }

    const EVAL: u32 = crate::rng::stream::EVAL_START;

    #[test]
    fn training_starts_are_reproducible_and_not_the_evaluations() {
        let t = posed(150.0, -120.0, -30.0, 3.0);
        let a = starts(&t, 0..8, 10);
        let b = starts(&t, 0..8, 10);
        assert_eq!(a, b, "the same seed gives the same starts");
        let mut distinct = std::collections::HashSet::new();
        for pair in a.chunks(2) {
            let (eval, train) = (pair[0].2, pair[1].2);
            assert_ne!(eval.q, train.q, "seed {}, start {}", pair[0].0, pair[0].1);
            distinct.insert(train.q.map(f32::to_bits));
        }
        assert_eq!(distinct.len(), 80, "every training trial has its own start");
        // Off (0), every trial starts from x(0) itself.
        let off = plain();
        let mut s = vec![0.0f32; off.state_len()];
        for trial in 0..5 {
            off.reset(3, trial, &mut s);
            assert_eq!(off.state(&s).robot, off.start);
        }
    }

    #[test]
    fn reward_at_the_start_and_upright() {
        let t = plain();
        let mut s = vec![0.0f32; t.state_len()];
        t.reset(0, 0, &mut s);
        // s = 0 commands the seated pose.
        assert_eq!(
            t.set_points([0.0, 0.0]),
            crate::robot::initial_target(&t.robot)
        );
        let tr = t.advance(&mut s, &[0.0, 0.0], 0, 0.01);
        // Seated, head at ≈0.47 m of l = 1.5 m: r ≈ (0.47/1.5)² − 1 ≈ −0.90.
        assert!((tr.reward + 0.90).abs() < 0.01, "reward {}", tr.reward);
        assert_eq!(tr.end, StepEnd::Running);
        // Upright and held for the whole trial: reward ≈ 0, success at the timeout.
        let mut st = PlainState {
            robot: crate::robot::place(&t.plant, 0.0, 0.0, 0.0, 0.0),
            ..Default::default()
        };
        let s = bytemuck::cast_slice_mut::<PlainState, f32>(std::slice::from_mut(&mut st));
        let mut last = None;
        // Upright set-points (0, 0): s = −mid/down for the hip, −mid/up for the knee.
        let p = &t.params;
        let up = [-p.hip_mid / p.hip_down, -p.knee_mid / p.knee_up];
        let d = t.set_points(up);
        assert!(d[0].abs() < 1e-5 && d[1].abs() < 1e-5, "{d:?}");
        for _ in 0..1000 {
            last = Some(t.advance(s, &up, 0, 0.01));
        }
        let last = last.unwrap();
        assert_eq!(last.end, StepEnd::Timeout);
        assert!(last.success);
        assert!(last.reward > -0.01, "reward {}", last.reward);
        // Its progress: the head at l the whole trial, every step at standing height.
        let p = t.progress(s).unwrap();
        assert_eq!(p.hold_steps, 1000);
        assert!(
            (p.peak_head - 1.5).abs() < 0.01,
            "peak head {}",
            p.peak_head
        );
    }

    #[test]
    fn a_fall_ends_the_trial_with_minus_one() {
        let t = plain();
        let mut st = PlainState {
            robot: crate::robot::place(&t.plant, 0.0, 0.0, 0.0, 0.0),
            ..Default::default()
        };
        let s = bytemuck::cast_slice_mut::<PlainState, f32>(std::slice::from_mut(&mut st));
        // Hip flexed hard while upright: the trunk throws the robot over.
        let mut end = None;
        for k in 0..1000 {
            let tr = t.advance(s, &[0.9, -0.9], 0, 0.01);
            if tr.end != StepEnd::Running {
                end = Some((k, tr));
                break;
            }
        }
        let (k, tr) = end.expect("it fell");
        assert_eq!(tr.end, StepEnd::Failed);
        assert_eq!(tr.reward, -1.0);
        assert!(!tr.success);
        assert!(k < 500);
        // It stood at first, then fell: the hold is the first part of the trial only.
        let p = t.progress(s).unwrap();
        assert!(
            p.hold_steps >= 1 && p.hold_steps < k as u32,
            "{p:?}, fell at {k}"
        );
    }
}
