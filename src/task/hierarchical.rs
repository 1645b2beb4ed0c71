//! Experiment 2, "hierarchical" (docs/model.md §6): a fixed sequence of sub-goal postures splits the
//! stand-up into three sub-tasks, each with its own actor–critic pair on
//! (θ1, θ̇1, θ2, θ̇2, θp, θ̇p).
//!
//! * Reward of sub-task k: F = exp(−‖Θ − Θs_k‖² / σ_s²) − 1, Θ = (θ1, θ2, θp) in rad (docs/model.md §6.3,
//!   form (c)); −1 and the end of the trial on a fall, charged to the active sub-task.
//! * Sub-tasks 1 and 2 complete the step their reward exceeds −0.1 (a): the step ends with
//!   [`StepEnd::SubtaskDone`], and the next sub-task's pair takes over from that state.
//!   The finished sub-task's critic sees 0 there, or with `learner.completion_bootstrap`
//!   (on in these tasks' defaults) the next sub-task's value of that state.
//! * Sub-task 3 (upright) runs until the trial's 10 s are up.
//! * Success: sub-task 3 is active at the end, no fall, and during the final second the head
//!   stayed at standing height (the default, `success = "head"`, [`FinalRule::Head`]: the
//!   plain task's rule) or, with `success = "tube"`, its reward stayed above −0.1 (docs/model.md
//!   §6.3). `final_sigma_s` gives the final sub-task a reward width of its own (default 4).
//!
//! The sub-goal sequence and the actor–critic pair of each sub-task are data in each
//! learner's plant state, written at every trial start from the task's parameters. Task
//! `hierarchical-learned` ([`Hierarchical::learned`]) leaves them to a scheduler instead: the
//! upper level ([`crate::task::hierarchical::upper`]) writes each trial's plan between trials, and each candidate
//! sub-goal has an actor–critic pair of its own (pairs 0..n), the final posture pair n.

use crate::robot::RobotParams;
use crate::task::plain::{Plain, PlainParams, PlainState};
use crate::task::{Progress, StepEnd, Task, Transition};
pub mod upper;

use bytemuck::{Pod, Zeroable};
use serde::{Deserialize, Serialize};
use upper::UpperParams;

/// Number of sub-tasks (the final one is the upright posture).
pub(crate) const N_SUBTASKS: usize = 3;

/// Parameters of the hierarchical task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HierarchicalParams {
    /// Sub-goal postures (θs1, θs2, θsp) in rad, in order; the last is the final posture.
    /// Table 2 lost sub-goals 1 and 2. Defaults (c), by measurement: sub-goal 1 is the
    /// feet-in crouch (205°, −150°, −23°): hip and heel on the floor, the knee folded and the
    /// trunk thrown forward, the posture the servo reaches from x(0) holding set-points
    /// (201°, −155°) (`standup simulate --target 201,-155`); sub-goal 2 is the same crouch
    /// rolled onto the foot, (211°, −155°, 5°): the shank upright, the trunk against the hip's
    /// stop and the centre of mass over the sole, the posture the flight-free rise of
    /// `tests/fixtures/flightfree_trunk07_controller.json` passes at 0.73 s (0.7-m trunk); then
    /// upright (0, 0, 0), with its own reward width `final_sigma_s` 4 and the head rule.
    ///
    /// The search that found them: docs/experiments.md, "Hierarchical sub-goals".
    pub subgoals: [[f32; 3]; N_SUBTASKS],
    /// σ_s, the width of the sub-goal reward (rad) (c), for sub-tasks 1 and 2 (the final one
    /// has `final_sigma_s`). It stays 1.0: in the sub-goal search at η_A 40,
    /// 0.75 and 1.25 gave 9 and 1 successes against 20 (docs/experiments.md, "Hierarchical
    /// sub-goals"). The final sub-task measured alone, with the earlier learner, map and sub-goal 2:
    /// docs/experiments.md, "Sub-goal reward width".
    pub sigma_s: f32,
    /// Completion threshold on the reward (a): r > −0.1.
    pub completion_reward: f32,
    /// Initial inverse widths μ for (θ1, θ̇1, θ2, θ̇2, θp, θ̇p): the joints' values of docs/model.md §5
    /// (a), and for (θp, θ̇p) the same as the joint angles (c, docs/model.md §6.1).
    pub mu: [f32; 6],
    /// σ_s of the final sub-task's reward alone (rad); absent: `sigma_s`. It widens the
    /// final tube with it. Default 4 (c): from the rolled crouch, three to four radians from
    /// upright, a bell of width 1 is flat (F ≈ −1) and gives the final sub-task no direction
    /// (measurements at `subgoals` and `sigma_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_sigma_s: Option<f32>,
    /// The success rule of the final sub-task (absent from a record: `tube`, docs/model.md §3.6).
    /// Default `head` (c): the plain task's rule, so that both experiments count the same
    /// thing as standing; at `final_sigma_s` 4 the tube would also pass a deep crouch.
    #[serde(default, skip_serializing_if = "FinalRule::is_tube")]
    pub success: FinalRule,
}

/// How the final sub-task judges a success: over the trial's last `plain.stand_seconds`, with
/// the final sub-task active and no fall (docs/model.md §3.6), every step must meet the rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FinalRule {
    /// The final reward above the completion level: the posture within the final tube
    /// (docs/model.md §3.6, Exp. 2).
    #[default]
    Tube,
    /// The head at or above `plain.stand_fraction` · l: the plain task's rule, so that the
    /// two experiments count the same thing as standing.
    Head,
}

impl FinalRule {
    /// Whether this is the default rule (records leave it out).
    pub(crate) fn is_tube(&self) -> bool {
        *self == FinalRule::Tube
    }
}

impl Default for HierarchicalParams {
    fn default() -> Self {
        let deg = std::f32::consts::PI / 180.0;
        HierarchicalParams {
            subgoals: [
                [205.0 * deg, -150.0 * deg, -23.0 * deg],
                [211.0 * deg, -155.0 * deg, 5.0 * deg],
                [0.0, 0.0, 0.0],
            ],
            sigma_s: 1.0,
            completion_reward: -0.1,
            mu: [2.3, 0.18, 2.3, 0.18, 2.3, 0.18],
            final_sigma_s: Some(4.0),
            success: FinalRule::Head,
        }
    }
}

impl HierarchicalParams {
    /// σ_s of the final sub-task's reward: `final_sigma_s`, else `sigma_s`.
    pub(crate) fn final_sigma(&self) -> f32 {
        self.final_sigma_s.unwrap_or(self.sigma_s)
    }

    /// Check the values; messages name the field.
    pub(crate) fn validate(&self) -> crate::Result<()> {
        if !(self.sigma_s.is_finite() && self.sigma_s > 0.0) {
            return Err(crate::Error::bad(format!(
                "hierarchical.sigma_s = {}: must be a finite number > 0",
                self.sigma_s
            )));
        }
        if let Some(f) = self.final_sigma_s {
            if !(f.is_finite() && f > 0.0) {
                return Err(crate::Error::bad(format!(
                    "hierarchical.final_sigma_s = {f}: must be a finite number > 0"
                )));
            }
        }
        if !(self.completion_reward > -1.0 && self.completion_reward < 0.0) {
            return Err(crate::Error::bad(format!(
                "hierarchical.completion_reward = {}: must lie in (−1, 0)",
                self.completion_reward
            )));
        }
        if self.subgoals.iter().flatten().any(|v| !v.is_finite()) {
            return Err(crate::Error::bad(
                "hierarchical.subgoals: every angle must be a finite number (rad)",
            ));
        }
        if let Some(m) = self.mu.iter().find(|m| !(m.is_finite() && **m > 0.0)) {
            return Err(crate::Error::bad(format!(
                "hierarchical.mu contains {m}: every inverse width must be a finite number > 0"
            )));
        }
        Ok(())
    }
}

/// Per-learner plant state of the hierarchical task.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub(crate) struct HierState {
    pub base: PlainState,
    /// The learner's sub-goal sequence, (θs1, θs2, θsp) per sub-task.
    pub subgoals: [[f32; 3]; N_SUBTASKS],
    /// Consecutive steps of the final sub-task that meet its success rule ([`FinalRule`]).
    pub final_steps: u32,
    /// The actor–critic pair of each sub-task.
    pub pairs: [u32; N_SUBTASKS],
}

/// f32 words of a [`HierState`].
pub(crate) const HIER_STATE_LEN: usize = std::mem::size_of::<HierState>() / 4;
/// Word offset of `HierState::subgoals`; the plan is `HierState::subgoals` through
/// `HierState::pairs`.
pub const PLAN_OFFSET: usize = std::mem::offset_of!(HierState, subgoals) / 4;

/// The words a scheduler writes at [`PLAN_OFFSET`] for a plan: sub-goals, a cleared hold
/// counter, pairs.
pub fn plan_words(subgoals: [[f32; 3]; N_SUBTASKS], pairs: [u32; N_SUBTASKS]) -> Vec<f32> {
    let mut w: Vec<f32> = subgoals.iter().flatten().copied().collect();
    w.push(f32::from_bits(0));
    w.extend(pairs.iter().map(|&p| f32::from_bits(p)));
    w
}

/// The sub-goal reward F(Θ; Θs) = exp(−‖Θ − Θs‖² / σ_s²) − 1.
#[inline]
pub(crate) fn subgoal_reward(posture: [f32; 3], subgoal: [f32; 3], sigma_s: f32) -> f32 {
    let mut d2 = 0.0;
    for i in 0..3 {
        let d = posture[i] - subgoal[i];
        d2 += d * d;
    }
    (-d2 / (sigma_s * sigma_s)).exp() - 1.0
}

/// The hierarchical task, ready to run.
#[derive(Debug, Clone)]
pub struct Hierarchical {
    pub params: HierarchicalParams,
    /// The plant, x(0), the set-point map and the trial clock are those of the plain task.
    pub base: Plain,
    /// The actor–critic pair of each sub-task when the sequence is fixed (0, 1, 2).
    pub pairs: [u32; N_SUBTASKS],
    /// Actor–critic pairs per learner.
    pub n_pairs: usize,
    /// Task `hierarchical-learned`: the upper level's settings; the plan is the scheduler's.
    pub upper: Option<UpperParams>,
}

impl Hierarchical {
    /// Derive the plant and x(0). `dt` is the control step of the learners.
    pub fn new(
        params: HierarchicalParams,
        plain: PlainParams,
        robot: RobotParams,
        dt: f64,
    ) -> crate::Result<Hierarchical> {
        params.validate()?;
        Ok(Hierarchical {
            params,
            base: Plain::new(plain, robot, dt)?,
            pairs: [0, 1, 2],
            n_pairs: N_SUBTASKS,
            upper: None,
        })
    }

    /// Task `hierarchical-learned`: the sub-goals 1 and 2 of each trial are chosen by the
    /// upper level among `upper.candidates` (the final one stays `params.subgoals[2]`), one
    /// actor–critic pair per candidate plus one for the final posture.
    pub fn learned(
        params: HierarchicalParams,
        upper: UpperParams,
        plain: PlainParams,
        robot: RobotParams,
        dt: f64,
    ) -> crate::Result<Hierarchical> {
        upper.validate(params.sigma_s, params.completion_reward)?;
        let mut t = Hierarchical::new(params, plain, robot, dt)?;
        t.n_pairs = upper.candidates.len() + 1;
        t.upper = Some(upper);
        Ok(t)
    }

    /// A fixed sequence over a learned task's networks (the replay of a learned plan):
    /// sub-goals and pairs as given, `n_pairs` pairs.
    pub(crate) fn with_plan(
        mut self,
        subgoals: [[f32; 3]; N_SUBTASKS],
        pairs: [u32; N_SUBTASKS],
        n_pairs: usize,
    ) -> Hierarchical {
        self.params.subgoals = subgoals;
        self.pairs = pairs;
        self.n_pairs = n_pairs;
        self.upper = None;
        self
    }

    fn state_mut<'a>(&self, s: &'a mut [f32]) -> &'a mut HierState {
        bytemuck::from_bytes_mut(bytemuck::cast_slice_mut(&mut s[..HIER_STATE_LEN]))
    }
}

impl Task for Hierarchical {
    fn name(&self) -> &'static str {
        if self.upper.is_some() {
            "hierarchical-learned"
        } else {
            "hierarchical"
        }
    }
    fn obs_dim(&self) -> usize {
        6
    }
    fn act_dim(&self) -> usize {
        2
    }
    fn state_len(&self) -> usize {
        HIER_STATE_LEN
    }
    fn n_subtasks(&self) -> usize {
        N_SUBTASKS
    }
    fn n_pairs(&self) -> usize {
        self.n_pairs
    }
    fn pair_of(&self, s: &[f32], subtask: usize) -> usize {
        let st: &HierState = bytemuck::from_bytes(bytemuck::cast_slice(&s[..HIER_STATE_LEN]));
        st.pairs[subtask.min(N_SUBTASKS - 1)] as usize
    }
    fn planned(&self) -> bool {
        self.upper.is_some()
    }
    fn reward_range(&self) -> (f32, f32) {
        (-1.0, 0.0)
    }
    fn default_mu(&self) -> Vec<f32> {
        self.params.mu.to_vec()
    }
    fn action_map(&self, j: usize) -> (f32, f32) {
        self.base.action_map(j)
    }
    fn trial_seconds(&self) -> f32 {
        self.base.trial_seconds()
    }
    fn reset(&self, seed: u32, trial: u32, s: &mut [f32]) {
        self.base.reset(seed, trial, s);
        self.reset_goals(s);
    }
    fn eval_start(&self, seed: u32, k: u32, perturb: f32, s: &mut [f32]) {
        self.base.eval_start(seed, k, perturb, s);
        self.reset_goals(s);
    }
    fn gpu_obstacle(&self) -> Option<String> {
        self.base.gpu_obstacle()
    }
    fn progress(&self, s: &[f32]) -> Option<Progress> {
        self.base.progress(s)
    }
    fn observe(&self, s: &[f32], _subtask: usize, obs: &mut [f32]) {
        let o = self.base.observation(s);
        obs[..6].copy_from_slice(&[o.theta1, o.dtheta1, o.theta2, o.dtheta2, o.pitch, o.dpitch]);
    }
    fn advance(&self, s: &mut [f32], action: &[f32], subtask: usize, dt: f32) -> Transition {
        let base = self.base.advance(s, action, subtask, dt);
        self.goals(s, base, subtask, dt)
    }
    fn advance_many(
        &self,
        states: &mut [&mut [f32]],
        actions: &[&[f32]],
        subtasks: &[usize],
        dt: f32,
        out: &mut [Transition],
    ) {
        self.base.advance_robots(states, actions, dt, out);
        for (i, s) in states.iter_mut().enumerate() {
            out[i] = self.goals(s, out[i], subtasks[i], dt);
        }
    }
}

impl Hierarchical {
    /// A learned upper level (task `hierarchical-learned`): its settings and the final
    /// sub-goal posture that ends every plan.
    pub(crate) fn upper(&self) -> Option<(&UpperParams, [f32; 3])> {
        self.upper
            .as_ref()
            .map(|u| (u, self.params.subgoals[N_SUBTASKS - 1]))
    }

    /// The sub-task bookkeeping of a trial's start: the fixed task's sub-goals and pairs (a
    /// planned task keeps the plan its scheduler wrote).
    fn reset_goals(&self, s: &mut [f32]) {
        let planned = self.upper.is_some();
        let st = self.state_mut(s);
        if !planned {
            st.subgoals = self.params.subgoals;
            st.pairs = self.pairs;
        }
        st.final_steps = 0;
    }

    /// One control step of the sub-task `subtask` ([`Task::advance`]) after the plain step,
    /// whose outcome is `base`: the plain step moves the robot, counts steps and detects falls
    /// and the timeout; this adds the sub-goal's reward, completion and the final hold.
    fn goals(&self, s: &mut [f32], base: Transition, subtask: usize, dt: f32) -> Transition {
        let completion = self.params.completion_reward;
        let last = subtask + 1 >= N_SUBTASKS;
        let sigma_s = if last {
            self.params.final_sigma()
        } else {
            self.params.sigma_s
        };
        let o = self.base.observation(s);
        let st = self.state_mut(s);
        if base.end == StepEnd::Failed {
            return base;
        }
        let reward = subgoal_reward(
            [o.theta1, o.theta2, o.pitch],
            st.subgoals[subtask.min(N_SUBTASKS - 1)],
            sigma_s,
        );
        let standing = match self.params.success {
            FinalRule::Tube => reward > completion,
            // The plain step has just counted this step's head height.
            FinalRule::Head => st.base.high_steps > 0,
        };
        if last && standing {
            st.final_steps += 1;
        } else {
            st.final_steps = 0;
        }
        let end = match base.end {
            StepEnd::Timeout => StepEnd::Timeout,
            _ if !last && reward > completion => StepEnd::SubtaskDone,
            _ => StepEnd::Running,
        };
        let hold = (self.base.params.stand_seconds / dt).round() as u32;
        Transition {
            reward,
            end,
            success: last && end == StepEnd::Timeout && st.final_steps >= hold,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn task() -> Hierarchical {
        Hierarchical::new(
            HierarchicalParams::default(),
            PlainParams::default(),
            RobotParams::default(),
            0.01,
        )
        .unwrap()
    }

    #[test]
    fn reward_is_a_bell_on_the_subgoal() {
        let g = [1.0, -1.0, 0.5];
        assert_eq!(subgoal_reward(g, g, 1.0), 0.0);
        let r = subgoal_reward([1.0 + 0.325, -1.0, 0.5], g, 1.0);
        assert!(
            (r + 0.1).abs() < 2e-3,
            "tube radius 0.325 σ_s gives r = −0.1: {r}"
        );
        assert!(subgoal_reward([4.0, 2.0, -3.0], g, 1.0) < -0.999);
    }

    #[test]
    fn holding_the_start_scores_low_and_never_completes() {
        let t = task();
        let mut s = vec![0.0f32; t.state_len()];
        t.reset(0, 0, &mut s);
        let hold = [0.0, 0.0]; // s = 0: the seated pose
        for _ in 0..999 {
            let tr = t.advance(&mut s, &hold, 0, 0.01);
            assert_eq!(tr.end, StepEnd::Running);
            assert!(tr.reward < -0.5);
        }
        let tr = t.advance(&mut s, &hold, 0, 0.01);
        assert_eq!(tr.end, StepEnd::Timeout);
        assert!(!tr.success);
    }
}
