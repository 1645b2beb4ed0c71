//! Tasks: a plant plus what is rewarded, seen by a learner through one small interface.
//!
//! A task is *parameters* (the `Task` value, shared by a population) acting on a per-learner
//! *state* (a slice of f32 in the population's state buffer), in the style of gymnax: nothing
//! hidden, nothing global. Each learner's plant state lives at a fixed stride, so the GPU
//! backend runs the same step in a WGSL kernel (`shaders/task.wgsl`) over the same buffer.
//!
//! Tasks: [`pendulum`] (docs/model.md §10, the learner's proving ground), [`plain`] (Exp. 1, and
//! `grid`, docs/model.md §7), [`hierarchical`] (Exp. 2, which uses [`StepEnd::SubtaskDone`] and
//! [`Task::n_subtasks`]; with a learned upper level, `hierarchical-learned`, also
//! [`Task::pair_of`] and [`Task::planned`]).

pub mod hierarchical;
pub mod pendulum;
pub mod plain;

/// How a control step ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum StepEnd {
    /// The trial goes on.
    Running = 0,
    /// Failure: the trial ends with the terminal value V_fail (docs/model.md §4.1).
    Failed = 1,
    /// The trial's time is up: truncation, the critic bootstraps from V(x_{k+1}).
    Timeout = 2,
    /// The active sub-task is complete (hierarchical tasks): terminal value 0 for its critic,
    /// the next sub-task's actor–critic takes over from this state (docs/model.md §6.3).
    SubtaskDone = 3,
}

/// What one control step returned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// r_k, the reward of the step.
    pub reward: f32,
    /// How the step ended.
    pub end: StepEnd,
    /// The task's success criterion has been met in this trial (sticky within the trial).
    pub success: bool,
}

/// How near a trial came to standing: read from the plant state when the trial ends, for the
/// trial log and the run record (the robot tasks; the pendulum has none).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    /// Highest head height of the trial (m).
    pub peak_head: f32,
    /// Longest run of control steps with the head at or above the standing height
    /// (`plain.stand_fraction` · l).
    pub hold_steps: u32,
}

/// A plant with its reward, termination and success rules.
pub trait Task: Sync + Send {
    /// Short name, used in run ids and records (`pendulum`, `plain`, ...).
    fn name(&self) -> &'static str;
    /// Observation (network input) dimension.
    fn obs_dim(&self) -> usize;
    /// Action dimension (actor outputs).
    fn act_dim(&self) -> usize;
    /// f32s of per-learner plant state.
    fn state_len(&self) -> usize;
    /// Number of sub-tasks, one actor–critic pair each (1 unless hierarchical).
    fn n_subtasks(&self) -> usize {
        1
    }
    /// Actor–critic pairs the learner holds (the number of sub-tasks unless a task maps
    /// several sub-goals to pairs of their own, as `hierarchical-learned` does).
    fn n_pairs(&self) -> usize {
        self.n_subtasks()
    }
    /// The actor–critic pair of sub-task `subtask`, read from the plant state.
    fn pair_of(&self, _state: &[f32], subtask: usize) -> usize {
        subtask
    }
    /// Whether a scheduler (the learned upper level of `hierarchical-learned`) writes each
    /// trial's plan (sub-goals and pairs) into the plant state between trials: then
    /// [`Task::reset`] keeps it, and a backend call stops a learner at the end of a trial so the
    /// plan of the next one is written first.
    fn planned(&self) -> bool {
        false
    }
    /// The range [r_min, r_max] of the running reward. With τ it sets the default noise
    /// schedule bounds V0 = r_min τ, V1 = r_max τ (docs/model.md §4.2: −τ and 0 for r ∈ [−1, 0]).
    fn reward_range(&self) -> (f32, f32);
    /// The reward assumed to last for ever after a failure: V_fail = fail_reward · τ
    /// (docs/model.md §4.1: −1, i.e. V_fail = −τ).
    fn fail_reward(&self) -> f32 {
        -1.0
    }
    /// Bit i set: input i is an angle that wraps at ±π (the networks measure it modulo 2π).
    fn periodic_inputs(&self) -> u32 {
        0
    }
    /// Default inverse widths μ of new units, one per input.
    fn default_mu(&self) -> Vec<f32>;
    /// Output map of action j: command = m + h · s(A_j + σ n_j); returns (m, h).
    fn action_map(&self, j: usize) -> (f32, f32);
    /// Trial length in seconds (for reports).
    fn trial_seconds(&self) -> f32;
    /// Put the plant in its initial state for a trial.
    fn reset(&self, seed: u32, trial: u32, state: &mut [f32]);
    /// Start `k` of a greedy evaluation ([`crate::evaluate`]): k = 0 is the first trial's
    /// start, x(0); k ≥ 1 is x(0) with each angle of the start pose shifted by up to
    /// ±`perturb` rad, drawn from (seed, k) (`crate::rng::stream::EVAL_START`) and redrawn
    /// until it settles at rest without a fall. A task without such a pose gives x(0) for
    /// every k.
    fn eval_start(&self, seed: u32, k: u32, perturb: f32, state: &mut [f32]) {
        let _ = (k, perturb);
        self.reset(seed, 0, state);
    }
    /// What in this task's configuration the GPU backend does not run, if anything (the
    /// driver then refuses `--backend gpu` and keeps `auto` on the CPU).
    fn gpu_obstacle(&self) -> Option<String> {
        None
    }
    /// The network input for the active sub-task.
    fn observe(&self, state: &[f32], subtask: usize, obs: &mut [f32]);
    /// Advance one control step of `dt` seconds holding `action`.
    fn advance(&self, state: &mut [f32], action: &[f32], subtask: usize, dt: f32) -> Transition;
    /// [`Task::advance`] for several learners at once: `states[i]` with `actions[i]` and
    /// `subtasks[i]`, its outcome into `out[i]`, each with the bits `advance` gives it alone.
    /// The default steps them one by one; the robot tasks step up to
    /// [`crate::robot::lane::LANES`] robots side by side in vector lanes
    /// ([`crate::robot::batch::advance_lanes`]).
    fn advance_many(
        &self,
        states: &mut [&mut [f32]],
        actions: &[&[f32]],
        subtasks: &[usize],
        dt: f32,
        out: &mut [Transition],
    ) {
        for (i, s) in states.iter_mut().enumerate() {
            out[i] = self.advance(s, actions[i], subtasks[i], dt);
        }
    }
    /// The trial's progress so far, if the task measures one.
    fn progress(&self, _state: &[f32]) -> Option<Progress> {
        None
    }
}

/// A built task of any kind: what a configuration's task ([`crate::config::TaskKind`])
/// builds, for the commands' dispatch (a population itself is generic over its task).
#[derive(Debug, Clone)]
pub enum AnyTask {
    /// `pendulum`.
    Pendulum(pendulum::Pendulum),
    /// `plain` and `grid`.
    Plain(plain::Plain),
    /// `hierarchical` and `hierarchical-learned`.
    Hierarchical(hierarchical::Hierarchical),
}

impl AnyTask {
    /// The task as the learner sees it.
    pub fn as_task(&self) -> &dyn Task {
        match self {
            AnyTask::Pendulum(t) => t,
            AnyTask::Plain(t) => t,
            AnyTask::Hierarchical(t) => t,
        }
    }
}
