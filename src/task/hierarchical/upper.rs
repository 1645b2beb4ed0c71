//! The upper level of task `hierarchical-learned`: a tabular Watkins Q(λ) learner that picks
//! the two intermediate sub-goal postures of each trial from a list of candidates, while the
//! lower level (one actor–critic pair per candidate, plus one for the final upright posture)
//! learns to reach them. It runs on the CPU, between trials, for both backends.
//!
//! * **States**: where the trial stands at a sub-task boundary: state 0 is x(0) (trial
//!   start), state 1 + c the sub-goal c just reached. A sub-task completes when its reward
//!   exceeds the completion level, i.e. inside a ball of radius ρ = σ_s √(−ln(1 + r_c))
//!   around its sub-goal (0.325 σ_s at r_c = −0.1), so the state after choosing c is 1 + c,
//!   known when the choice is made. Both choices of a trial are therefore drawn at its start
//!   (the second from state 1 + first choice), which is exactly what choosing at the boundary
//!   would do, and the kernels need no upper-level code. `UpperParams::validate` keeps the
//!   candidates more than ρ apart, so that none completes another's sub-task where it stands.
//! * **Actions**: a candidate index. Choosing the candidate just reached is a *skip*: the
//!   next sub-task completes at once (one intermediate sub-goal instead of two).
//! * **Reward**: 0 for a completed sub-task; at the trial's end +1 for a success, else
//!   k / 3 − 1 with k the sub-tasks completed, a skip not counted ([`credited`]): a fall or a
//!   timeout before sub-goal 1 scores −1, a trial that ends in the final sub-task after two
//!   sub-goals without success −1/3, after a skip −2/3. A choice that never took effect (its
//!   sub-task was never reached) is not updated.
//! * **Update** (Sutton & Barto, Watkins's Q(λ), accumulating traces): δ = r + γ max_a' Q(s', a')
//!   − Q(s, a) (no bootstrap at the end), e(s, a) += 1, Q += α δ e, then e ← γλ e if the next
//!   action was greedy, else e ← 0.
//! * **Exploration**: ε-greedy, ties broken at random; all randomness is counter-based
//!   ([`crate::rng`], stream `crate::rng::stream::UPPER`) on (seed, trial), so a learner's
//!   run does not depend on the backend or on the population around it.

use crate::rng;
use serde::{Deserialize, Serialize};

/// Choices per trial (the intermediate sub-goals; the last sub-goal is the final posture).
pub(crate) const CHOICES: usize = 2;

/// Settings of the upper level (config section `[upper]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UpperParams {
    /// Candidate sub-goal postures (θs1, θs2, θsp), rad. At most 7 (one actor–critic pair
    /// each, plus the final posture's, within the learner's 8 pairs). Defaults: the feet-in
    /// crouch on the floor (205°, −150°, −23°), the same crouch rolled onto the foot
    /// (211°, −155°, 5°) (the fixed task's sub-goals 1 and 2, 29° apart) and a posture of the
    /// rise, (150°, −140°, 40°). The upper level is not told their order: in 48 of 64 runs it
    /// settles on the fixed task's sequence, floor crouch then rolled crouch.
    ///
    /// A skip is not counted ([`credited`]): counted, a plan that picks one candidate twice scores
    /// −1/3 as soon as that candidate is reached, so the floor crouch twice (from which the final
    /// sub-task rarely succeeds) wins over the floor crouch then the rolled crouch. The sweep of
    /// candidates, skips and q_init: docs/experiments.md, "Upper-level candidates".
    pub candidates: Vec<[f32; 3]>,
    /// Step size α. Default 0.2: with the default candidates, seeds 0..64 and 128..192,
    /// α 0.05 / 0.1 / 0.2 / 0.3 give 26 + 28 / 35 + 26 / 39 + 29 / 33 + 31 successes within 750
    /// trials; over seeds 0..256, α 0.1 gives 134 and α 0.2 139. At α 0.2, on the same two
    /// blocks, ε 0.05 gives 38 + 32 and λ 0 37 + 30, against 39 + 29 for the defaults.
    pub alpha: f32,
    /// Discount per decision γ.
    pub gamma: f32,
    /// Trace decay λ.
    pub lambda: f32,
    /// Probability of a random choice, ε. Default 0: the choices are greedy, and the
    /// exploration comes from `q_init` 0, above every outcome but a success (rewards −1 …
    /// −1/3), so that untried sub-goals are tried first. Measured with the earlier five
    /// candidates and a counted skip (see `candidates`), `standup train --task
    /// hierarchical-learned` (750 trials), seeds 0..64 / 64..128 / 128..192: ε 0: 32 / 25 / 23
    /// successes (80 of 192, 0.42); ε 0.1 (the earlier default): 24 / 17 / 22 (63 of 192). On
    /// seeds 0..64 only: ε 0.02 / 0.05 / 0.2: 30 / 28 / 28; ε 0.02 with α 0.3: 31; α 0.3: 26;
    /// q_init 0.5: 23.
    pub epsilon: f32,
    /// Initial Q value of every (state, action).
    pub q_init: f32,
}

impl Default for UpperParams {
    fn default() -> Self {
        let deg = std::f32::consts::PI / 180.0;
        let c = |a: f32, b: f32, p: f32| [a * deg, b * deg, p * deg];
        UpperParams {
            candidates: vec![
                c(205.0, -150.0, -23.0),
                c(211.0, -155.0, 5.0),
                c(150.0, -140.0, 40.0),
            ],
            alpha: 0.2,
            gamma: 1.0,
            lambda: 0.9,
            epsilon: 0.0,
            q_init: 0.0,
        }
    }
}

/// Most candidates (one actor–critic pair each, the final posture's pair besides): one fewer
/// than the learner's most pairs, `learner::MAX_PAIRS` (checked in `population`, which depends
/// on both).
pub(crate) const MAX_CANDIDATES: usize = 7;

impl UpperParams {
    /// Check the values against the sub-goal reward's width σ_s and completion level r_c;
    /// messages name the field.
    pub(crate) fn validate(&self, sigma_s: f32, completion: f32) -> crate::Result<()> {
        let n = self.candidates.len();
        if n == 0 || n > MAX_CANDIDATES {
            return Err(crate::Error::bad(format!(
                "upper.candidates: {n} postures; between 1 and {MAX_CANDIDATES} are allowed"
            )));
        }
        if self.candidates.iter().flatten().any(|v| !v.is_finite()) {
            return Err(crate::Error::bad(
                "upper.candidates: every angle must be a finite number (rad)",
            ));
        }
        let radius = completion_radius(sigma_s, completion);
        for a in 0..n {
            for b in a + 1..n {
                let d = distance(self.candidates[a], self.candidates[b]);
                if d <= radius {
                    return Err(crate::Error::bad(format!(
                        "upper.candidates {a} and {b} are {d:.3} rad apart; they must be more \
                         than the completion radius ({radius:.3} rad at hierarchical.sigma_s = \
                         {sigma_s}) apart, so that neither completes the other's sub-task \
                         where it stands"
                    )));
                }
            }
        }
        for (name, v, lo, hi) in [
            ("alpha", self.alpha, 0.0, 1.0),
            ("gamma", self.gamma, 0.0, 1.0),
            ("lambda", self.lambda, 0.0, 1.0),
            ("epsilon", self.epsilon, 0.0, 1.0),
        ] {
            if !(v.is_finite() && v >= lo && v <= hi) || (name == "alpha" && v == 0.0) {
                return Err(crate::Error::bad(format!(
                    "upper.{name} = {v}: must lie in {}{lo}, {hi}]",
                    if name == "alpha" { "(" } else { "[" }
                )));
            }
        }
        if !self.q_init.is_finite() {
            return Err(crate::Error::bad(format!(
                "upper.q_init = {}: must be finite",
                self.q_init
            )));
        }
        Ok(())
    }
}

/// Radius of the ball in which the sub-goal reward exp(−d²/σ_s²) − 1 exceeds `completion`.
pub(crate) fn completion_radius(sigma_s: f32, completion: f32) -> f32 {
    sigma_s * (-(1.0 + completion).ln()).sqrt()
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    a.iter()
        .zip(&b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

/// The upper-level reward at a trial's end: +1 for a success, else k / n − 1 for k of n
/// sub-tasks credited ([`credited`]).
pub fn end_reward(success: bool, completed: usize, n_subtasks: usize) -> f32 {
    if success {
        1.0
    } else {
        completed as f32 / n_subtasks as f32 - 1.0
    }
}

/// The sub-tasks a trial's plan is credited with, of `completed`: a skip (the second choice
/// repeats the first, so its sub-task completes where the first ended) is no sub-task of its
/// own; in a trial that does not succeed it counts as not completed, so that a skip is worth
/// no more than a second sub-goal that is not reached. A successful trial keeps its count.
pub fn credited(plan: Plan, completed: usize, success: bool) -> usize {
    if !success && plan[1] == plan[0] && completed >= CHOICES {
        CHOICES - 1
    } else {
        completed
    }
}

/// One learner's upper level: Q over (state, action), states 0 (x(0)) and 1 + c.
#[derive(Debug, Clone, PartialEq)]
pub struct QLambda {
    /// Actions (candidates).
    pub n: usize,
    /// Q, row-major `(1 + n) × n`.
    pub q: Vec<f32>,
    trace: Vec<f32>,
}

/// A trial's choices: candidate indices, the first from x(0), the second from the first.
pub(crate) type Plan = [usize; CHOICES];

impl QLambda {
    /// Q = q_init everywhere.
    pub fn new(n: usize, q_init: f32) -> QLambda {
        QLambda {
            n,
            q: vec![q_init; (1 + n) * n],
            trace: vec![0.0; (1 + n) * n],
        }
    }

    /// Q(s, ·).
    pub fn row(&self, s: usize) -> &[f32] {
        &self.q[s * self.n..(s + 1) * self.n]
    }

    fn max(&self, s: usize) -> f32 {
        self.row(s)
            .iter()
            .copied()
            .fold(f32::NEG_INFINITY, f32::max)
    }

    fn is_greedy(&self, s: usize, a: usize) -> bool {
        self.row(s)[a] >= self.max(s)
    }

    /// The greedy action of state s (lowest index among ties).
    pub(crate) fn greedy(&self, s: usize) -> usize {
        let m = self.max(s);
        self.row(s).iter().position(|&v| v >= m).unwrap_or(0)
    }

    /// The greedy plan: the choice from x(0), then from the candidate it names.
    pub fn greedy_plan(&self) -> Plan {
        let a = self.greedy(0);
        [a, self.greedy(1 + a)]
    }

    /// ε-greedy choice in state s, ties broken at random; `draw` gives uniforms in [0, 1).
    fn choose(&self, s: usize, epsilon: f32, draw: &mut impl FnMut() -> f32) -> usize {
        let explore = draw() < epsilon;
        let u = draw();
        if explore {
            return ((u * self.n as f32) as usize).min(self.n - 1);
        }
        let m = self.max(s);
        let ties = self.row(s).iter().filter(|&&v| v >= m).count();
        let k = ((u * ties as f32) as usize).min(ties - 1);
        self.row(s)
            .iter()
            .enumerate()
            .filter(|(_, &v)| v >= m)
            .nth(k)
            .map(|(a, _)| a)
            .unwrap_or(0)
    }

    /// The plan of trial `trial` of learner `seed`.
    pub fn plan(&self, p: &UpperParams, seed: u32, trial: u32) -> Plan {
        let mut k = 0u32;
        let mut draw = || {
            k += 1;
            rng::uniform(seed, trial, k, rng::stream::UPPER)
        };
        let a = self.choose(0, p.epsilon, &mut draw);
        let b = self.choose(1 + a, p.epsilon, &mut draw);
        [a, b]
    }

    /// Learn from one trial that followed `plan`: `completed` sub-tasks were completed
    /// (0..=CHOICES), and the trial ended with upper-level reward `end` ([`end_reward`]).
    /// Returns the TD errors of the choices that took effect.
    pub fn update(&mut self, p: &UpperParams, plan: Plan, completed: usize, end: f32) -> Vec<f32> {
        self.trace.fill(0.0);
        let mut deltas = Vec::with_capacity(CHOICES);
        let mut s = 0;
        for (k, &a) in plan.iter().enumerate() {
            let sa = s * self.n + a;
            // Sub-task k completed and another choice follows: reward 0, state 1 + a. Else
            // the episode ends here (sub-task k was not completed, or the final sub-task
            // followed and its outcome is the trial's).
            let (r, next) = if completed > k && k + 1 < CHOICES {
                (0.0, Some(1 + a))
            } else {
                (end, None)
            };
            let target = r + next.map_or(0.0, |s2| p.gamma * self.max(s2));
            let delta = target - self.q[sa];
            // Greediness of the next choice, judged before this update (Watkins).
            let next_greedy = next.is_some_and(|s2| self.is_greedy(s2, plan[k + 1]));
            self.trace[sa] += 1.0;
            for (q, e) in self.q.iter_mut().zip(&self.trace) {
                *q += p.alpha * delta * e;
            }
            deltas.push(delta);
            match next {
                Some(s2) => {
                    let decay = if next_greedy { p.gamma * p.lambda } else { 0.0 };
                    self.trace.iter_mut().for_each(|e| *e *= decay);
                    s = s2;
                }
                None => break,
            }
        }
        deltas
    }
}

/// The postures and actor–critic pairs of a plan: sub-goals (candidate a, candidate b, the
/// final posture) and pairs (a, b, n).
pub fn plan_subgoals(p: &UpperParams, plan: Plan, last: [f32; 3]) -> ([[f32; 3]; 3], [u32; 3]) {
    let n = p.candidates.len() as u32;
    (
        [p.candidates[plan[0]], p.candidates[plan[1]], last],
        [plan[0] as u32, plan[1] as u32, n],
    )
}

/// What a run's upper level settled on (the `upper` field of its record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UpperRecord {
    /// The greedy plan at the end: candidate indices.
    pub plan: Plan,
    /// Its sub-goal postures (θs1, θs2, θsp) in degrees.
    pub subgoals_deg: [[f32; 3]; CHOICES],
    /// Q(x(0), ·) at the end, one value per candidate.
    pub q_start: Vec<f32>,
    /// How often each candidate was chosen first over the last 100 trials (or fewer).
    pub recent_first: Vec<u32>,
}

/// The upper level of a population: one [`QLambda`] per learner, the plan of each learner's
/// current trial and the sub-tasks it has completed, fed by the backend's events.
#[derive(Debug, Clone)]
pub struct Scheduler {
    params: UpperParams,
    last: [f32; 3],
    seeds: Vec<u32>,
    /// One learner each.
    pub q: Vec<QLambda>,
    plans: Vec<Plan>,
    completed: Vec<usize>,
    history: Vec<std::collections::VecDeque<usize>>,
}

/// Trials of history kept for [`UpperRecord::recent_first`].
const RECENT: usize = 100;

impl Scheduler {
    /// A scheduler for learners with these seeds; `last` is the final sub-goal.
    pub fn new(params: &UpperParams, last: [f32; 3], seeds: &[u32]) -> Scheduler {
        let n = params.candidates.len();
        Scheduler {
            params: params.clone(),
            last,
            seeds: seeds.to_vec(),
            q: vec![QLambda::new(n, params.q_init); seeds.len()],
            plans: vec![[0; CHOICES]; seeds.len()],
            completed: vec![0; seeds.len()],
            history: vec![std::collections::VecDeque::with_capacity(RECENT); seeds.len()],
        }
    }

    /// Choose learner i's plan for `trial`; returns the plant words to write at
    /// [`crate::task::hierarchical::PLAN_OFFSET`].
    pub fn plan_trial(&mut self, i: usize, trial: u32) -> Vec<f32> {
        let plan = self.q[i].plan(&self.params, self.seeds[i], trial);
        self.plans[i] = plan;
        self.completed[i] = 0;
        let h = &mut self.history[i];
        if h.len() == RECENT {
            h.pop_front();
        }
        h.push_back(plan[0]);
        let (goals, pairs) = plan_subgoals(&self.params, plan, self.last);
        crate::task::hierarchical::plan_words(goals, pairs)
    }

    /// Start learner i afresh with `seed`, as [`Scheduler::new`] starts each learner (a
    /// population slot that takes the next run); plan its trial 0 with
    /// [`Scheduler::plan_trial`] next.
    pub fn restart(&mut self, i: usize, seed: u32) {
        self.seeds[i] = seed;
        self.q[i] = QLambda::new(self.params.candidates.len(), self.params.q_init);
        self.plans[i] = [0; CHOICES];
        self.completed[i] = 0;
        self.history[i].clear();
    }

    /// A sub-task was completed in learner i's current trial; `subtask` is now active.
    pub fn subtask_reached(&mut self, i: usize, subtask: u32) {
        self.completed[i] = self.completed[i].max(subtask as usize);
    }

    /// Learner i's trial `trial` ended: learn, then, when `more` trials follow, plan trial
    /// `trial + 1` (the returned words, as [`Scheduler::plan_trial`]).
    pub fn trial_ended(
        &mut self,
        i: usize,
        trial: u32,
        success: bool,
        more: bool,
    ) -> Option<Vec<f32>> {
        let n_sub = CHOICES + 1;
        let plan = self.plans[i];
        let done = credited(plan, self.completed[i], success);
        let end = end_reward(success, done, n_sub);
        self.q[i].update(&self.params, plan, done, end);
        more.then(|| self.plan_trial(i, trial + 1))
    }

    /// The plant words of learner i's greedy plan (the one a greedy evaluation follows).
    pub(crate) fn greedy_words(&self, i: usize) -> Vec<f32> {
        let (goals, pairs) = plan_subgoals(&self.params, self.q[i].greedy_plan(), self.last);
        crate::task::hierarchical::plan_words(goals, pairs)
    }

    /// Learner i's record.
    pub(crate) fn record(&self, i: usize) -> UpperRecord {
        let q = &self.q[i];
        let plan = q.greedy_plan();
        let deg = 180.0 / std::f32::consts::PI;
        let mut recent = vec![0u32; q.n];
        for &a in &self.history[i] {
            recent[a] += 1;
        }
        UpperRecord {
            plan,
            subgoals_deg: plan.map(|a| self.params.candidates[a].map(|v| v * deg)),
            q_start: q.row(0).to_vec(),
            recent_first: recent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn completion_radius_matches_the_spec() {
        // docs/model.md §6.3: the tube radius at r = −0.1 is 0.325 σ_s.
        assert!((completion_radius(1.0, -0.1) - 0.3246).abs() < 1e-3);
    }

    #[test]
    fn the_default_candidates_are_valid() {
        UpperParams::default().validate(1.0, -0.1).unwrap();
        let mut p = UpperParams::default();
        // 17.2° from (150, −140, 40), inside its completion radius of 18.6°.
        p.candidates.push([2.618, -2.443, 0.398]);
        let e = p.validate(1.0, -0.1).unwrap_err().to_string();
        assert!(e.contains("candidates 2 and 3"), "{e}");
        // The two crouches, 29° apart, are allowed.
        let d = distance(p.candidates[0], p.candidates[1]);
        assert!(d > completion_radius(1.0, -0.1) && d < 0.55, "{d}");
    }
}
