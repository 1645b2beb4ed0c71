//! Greedy evaluation: what a policy does with exploration and learning off.
//!
//! An *episode* is one trial of a task driven by the actor's output alone (σ = 0, no weight
//! change, no allocation) from a given start state. An *assessment* runs episodes from x(0)
//! and from N perturbed starts ([`crate::task::Task::eval_start`]): a run has *learned* when
//! its policy stands from x(0) and from at least a fraction ([`crate::learner::Schedule::learned_fraction`])
//! of all N + 1 starts. Training assesses every learner every [`crate::learner::Schedule::eval_every`] trials
//! and at the end ([`crate::train`](mod@crate::train)); `standup evaluate` and `standup replay` run the same
//! episodes from saved policies, so the three agree to the bit.

use crate::gsbf::GsbfView;
use crate::learner::{self, Params};
use crate::task::{StepEnd, Task};
use serde::{Deserialize, Serialize};

/// How an evaluation trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EvalEnd {
    /// The plant failed (the robot fell; the pendulum over-rotated).
    Failed,
    /// The trial's time ran out.
    Timeout,
    /// A value became non-finite.
    Diverged,
}

/// The outcome of one noise-free trial with fixed networks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// How the trial ended.
    pub end: EvalEnd,
    /// Whether the task's success criterion was met (for the robot: it stood up).
    pub success: bool,
    /// Control steps the trial lasted.
    pub steps: u32,
    /// The trial's length, steps × Δt (s).
    pub seconds: f64,
    /// The control step (1-based) at which the success criterion was first met.
    pub success_step: Option<u32>,
    /// The control step (1-based) at which each later sub-task became active (hierarchical).
    pub subtask_steps: Vec<u32>,
}

impl Evaluation {
    /// One line for people, e.g. `succeeded; timeout at 10.00 s (1000 steps)`.
    pub fn describe(&self, dt: f64) -> String {
        let end = match self.end {
            EvalEnd::Failed => "failed",
            EvalEnd::Timeout => "timeout",
            EvalEnd::Diverged => "diverged",
        };
        let mut s = format!(
            "{}; {end} at {:.2} s ({} steps)",
            if self.success {
                "succeeded"
            } else {
                "did not succeed"
            },
            self.seconds,
            self.steps
        );
        for (k, st) in self.subtask_steps.iter().enumerate() {
            s.push_str(&format!(
                "; sub-goal {} reached at {:.2} s",
                k + 1,
                *st as f64 * dt
            ));
        }
        s
    }
}

/// One recorded control step of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Control steps since the trial start (0: the initial state).
    pub step: u32,
    /// Time since the trial start (s).
    pub t: f64,
    /// The active sub-task (0-based) when this state was reached.
    pub subtask: u32,
    /// The commands u applied during the step that led here (zeros for step 0).
    pub command: Vec<f32>,
    /// The task's plant state.
    pub plant: Vec<f32>,
}

/// One trial from the plant state `state` (changed in place) with the actor's output alone:
/// u_j = m_j + h_j s(A_j(x)), no noise, no learning. `actor(pair)` is pair p's actor;
/// `basis` holds at least as many values as the largest actor has units. With `frames`,
/// every state from the start on is pushed there.
pub fn episode<'a>(
    task: &dyn Task,
    p: &Params,
    actor: &dyn Fn(usize) -> GsbfView<'a>,
    state: &mut [f32],
    basis: &mut [f32],
    mut frames: Option<&mut Vec<Frame>>,
) -> Evaluation {
    let (d, na) = (task.obs_dim(), task.act_dim());
    let n_subtasks = task.n_subtasks();
    let dt = p.dt;
    let limit = 2 * (task.trial_seconds() / dt).ceil() as u32 + 10;
    if let Some(f) = frames.as_mut() {
        f.push(Frame {
            step: 0,
            t: 0.0,
            subtask: 0,
            command: vec![0.0; na],
            plant: state.to_vec(),
        });
    }
    let (mut subtask, mut steps) = (0usize, 0u32);
    let mut success_step = None;
    let mut subtask_steps = Vec::new();
    let mut x = [0.0f32; learner::MAX_DIM];
    let end = loop {
        task.observe(state, subtask, &mut x[..d]);
        let mut a = [0.0f32; learner::MAX_ACT];
        let pair = task.pair_of(state, subtask);
        learner::eval(p, &actor(pair), &x[..d], basis, &mut a[..na]);
        let mut u = [0.0f32; learner::MAX_ACT];
        for j in 0..na {
            let (m, h) = task.action_map(j);
            u[j] = m + h * learner::squash_with(p.squash, a[j]);
        }
        let tr = task.advance(state, &u[..na], subtask, dt);
        steps += 1;
        if tr.success && success_step.is_none() {
            success_step = Some(steps);
        }
        let finite = u[..na].iter().all(|v| v.is_finite()) && state.iter().all(|v| v.is_finite());
        let mut end = match tr.end {
            StepEnd::Running => None,
            StepEnd::Failed => Some(EvalEnd::Failed),
            StepEnd::Timeout => Some(EvalEnd::Timeout),
            StepEnd::SubtaskDone if subtask + 1 < n_subtasks => {
                subtask += 1;
                subtask_steps.push(steps);
                None
            }
            // A last sub-task that reports completion ends the trial like a timeout.
            StepEnd::SubtaskDone => Some(EvalEnd::Timeout),
        };
        if !finite {
            end = Some(EvalEnd::Diverged);
        } else if end.is_none() && steps >= limit {
            end = Some(EvalEnd::Timeout);
        }
        if let Some(f) = frames.as_mut() {
            f.push(Frame {
                step: steps,
                t: steps as f64 * dt as f64,
                subtask: subtask as u32,
                command: u[..na].to_vec(),
                plant: state.to_vec(),
            });
        }
        if let Some(e) = end {
            break e;
        }
    };
    Evaluation {
        end,
        success: success_step.is_some(),
        steps,
        // Rounded to the microsecond: Δt is an f32 (0.01 is 0.009999999776).
        seconds: (steps as f64 * dt as f64 * 1e6).round() / 1e6,
        success_step,
        subtask_steps,
    }
}

/// The start states of an assessment of the run with `seed`: x(0), then `n` perturbed
/// starts ([`Task::eval_start`]).
pub fn starts(task: &dyn Task, seed: u32, n: u32, perturb: f32) -> Vec<Vec<f32>> {
    (0..=n)
        .map(|k| {
            let mut s = vec![0.0f32; task.state_len()];
            task.eval_start(seed, k, perturb, &mut s);
            s
        })
        .collect()
}

/// A policy's assessment: episodes from x(0) and from the perturbed starts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Assessment {
    /// The episode from x(0).
    pub from_x0: Evaluation,
    /// Starts from which the policy met the success rule, x(0) included.
    pub stands: u32,
    /// Starts of the assessment: N + 1.
    pub starts: u32,
    /// Starts run: N + 1, or 1 where the episode from x(0) failed and the assessment was
    /// cut short (it cannot have learned then).
    pub tried: u32,
}

impl Assessment {
    /// stands / (N + 1), counting starts not tried as not standing.
    pub fn stand_fraction(&self) -> f32 {
        self.stands as f32 / self.starts.max(1) as f32
    }

    /// Whether the policy stands from x(0) and from at least `fraction` of the starts.
    pub(crate) fn learned(&self, fraction: f32) -> bool {
        self.from_x0.success && self.stands as f64 >= fraction as f64 * self.starts as f64 - 1e-9
    }
}

/// Assess a policy from `starts` (the first is x(0); see [`starts`]). `prepare` fills in
/// what a start needs beyond the task's (a learned upper level's plan) before its episode.
/// Unless `full`, a policy that fails from x(0) is not tried from the other starts.
pub fn assess<'a>(
    task: &dyn Task,
    p: &Params,
    actor: &dyn Fn(usize) -> GsbfView<'a>,
    starts: &[Vec<f32>],
    prepare: &dyn Fn(&mut [f32]),
    basis: &mut [f32],
    full: bool,
) -> Assessment {
    let mut state = vec![0.0f32; task.state_len()];
    let mut from_x0: Option<Evaluation> = None;
    let (mut stands, mut tried) = (0, 0);
    for s in starts {
        if !full && from_x0.as_ref().is_some_and(|e| !e.success) {
            break;
        }
        state.copy_from_slice(s);
        prepare(&mut state);
        let e = episode(task, p, actor, &mut state, basis, None);
        stands += e.success as u32;
        tried += 1;
        from_x0.get_or_insert(e);
    }
    Assessment {
        from_x0: from_x0.expect("at least x(0)"),
        stands,
        starts: starts.len() as u32,
        tried,
    }
}
