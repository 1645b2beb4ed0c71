//! Continuous-time TD actor–critic (Doya 2000; docs/model.md §4.1, §4.2, §11) over flat buffers.
//!
//! One learner is four slices of its population's buffers ([`LearnerMut`]):
//!
//! * `nets` (f32): per actor–critic pair, `[critic GSBF | critic trace e (K_max) | actor GSBF]`
//!   (see [`crate::gsbf`] for a GSBF region);
//! * `scratch` (f32): basis values `b(x_k)`, `b(x_{k+1})` of the critic and `b^A(x_k)`, then
//!   `CACHE_WORDS` words that let the next step reuse `b(x_{k+1})` (see [`step`]);
//! * `state` (f32): the plant, the current input x_k, the noise n_k, and one pending
//!   unit-allocation request (x, target) per network;
//! * `ctr` ([`Counters`], u32 and one f32): seed, trial and step counters, the trial's return,
//!   unit counts, status.
//!
//! Per control step, in this order (docs/model.md §11):
//! 1. V_k = V(x_k), A_k = A(x_k) with the current weights; σ_k = σ0·clip((V1 − V_k)/(V1 − V0), 0, 1);
//! 2. command u_j = m_j + h_j s(A_j + σ_k n_j), s(z) = (2/π) atan(πz/2); the plant advances Δt;
//! 3. V_next = V_fail on failure, 0 on sub-task completion, else V(x_{k+1}) (current weights);
//! 4. δ_k = r_k + ((1 − Δt/τ) V_next − V_k)/Δt (optionally clipped at ±δ_max);
//! 5. critic w += η_V Δt δ e; actor w_j += η_A Δt δ n_j b^A(x_k); with η_c or η_M > 0, each
//!    network's centres and widths right after its weights
//!    ([`crate::gsbf::GsbfMut::learn_shape`] at x_k, with the basis and output of step 1 and
//!    the error δ, resp. δ n);
//! 6. allocation test at x_k (critic |δ|, actor ‖δ n‖, both with max a(x_k) < a_min): a request
//!    (x_k, target) is stored; [`apply_allocations`] adds it after the weight update, at the
//!    end of the chunk (every `chunk` steps; chunk = 1 is the paper's rule); its trace starts at 0;
//! 7. e_{k+1} = (1 − Δt/κ) e_k + Δt b(x_{k+1}); n_{k+1} = a n_k + √(1 − a²) ξ, a = e^{−Δt/τ_n}.
//!
//! All noise is counter-based: ξ_j = `rng::normal(seed, trial, k + 1, ACTOR_NOISE + j)`, and
//! n_0 = `rng::normal(seed, trial, 0, ACTOR_NOISE + j)`, so a learner's run depends only on its
//! seed and parameters.

use crate::gsbf::{allocation_wanted, Shape};
use crate::rng;
use crate::task::{StepEnd, Task, Transition};
use serde::{Deserialize, Serialize};

/// Largest input dimension a learner supports (the robot tasks use 6).
pub(crate) const MAX_DIM: usize = 8;
/// Scratch words after the bases: the stamp of the critic basis `b(x_{k+1})` left by the last
/// step, `[total_steps + 1, pair, unit count, max_k a_k(x_{k+1}), x_{k+1} (MAX_DIM)]`, the
/// integers as f32 bits. The GPU kernel keeps and checks them the same way (an adapter that
/// flushed the integers' bits, subnormal as f32, would only lose the reuse). Then, per network,
/// the CPU's record of its widths ([`widths_are_mu`]; the GPU leaves these words alone).
pub(crate) const CACHE_WORDS: usize = 4 + MAX_DIM + MAX_NETS;
/// Where the per-network width records start among the cache words.
const WIDTHS_WORD: usize = 4 + MAX_DIM;
/// Flag of a width record: a unit with other widths was found (below it, the count then).
const WIDTHS_OTHER: u32 = 1 << 31;

/// Largest action dimension.
pub(crate) const MAX_ACT: usize = 4;
/// Largest number of actor–critic pairs (the hierarchical task uses 3, the learned one one
/// per candidate sub-goal plus one).
pub(crate) const MAX_PAIRS: usize = 8;
/// Networks per learner at most (critic 2p, actor 2p + 1).
pub(crate) const MAX_NETS: usize = 2 * MAX_PAIRS;

/// Weight of a newly allocated unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NewWeight {
    /// The target ŷ(x) (the paper): V(x) + Δt δ for the critic, A(x) + Δt δ n for the actor,
    /// with the discrete TD error Δt δ (see [`step`] for why not δ).
    Target,
    /// 0, as in Morimoto's 2010 code.
    Zero,
}

/// How a learner's networks get their units.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Basis {
    /// Adaptive allocation (docs/model.md §4.3): one unit at the first input, more by the allocation rule.
    Adaptive,
    /// A fixed grid (docs/model.md §7): every network is filled with [`Hyper::grid_n`] units over
    /// [`Hyper::grid_lo`]..[`Hyper::grid_hi`] at its first use (weights 0, the critic's
    /// [`Hyper::v_init`]), and never allocates.
    Grid,
}

/// Learning hyperparameters of one learner (docs/model.md §4; defaults §9). Every symbol keeps
/// its name in docs/model.md. Stored per learner, so one population can hold a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Hyper {
    /// Δt, control and learning step (s).
    pub dt: f32,
    /// τ, discount time constant (s).
    pub tau: f32,
    /// κ, critic eligibility-trace time constant (s), 0 < κ ≤ τ.
    pub kappa: f32,
    /// η_V, critic learning rate (continuous form; the step is η_V Δt).
    pub eta_v: f32,
    /// η_A, actor learning rate.
    pub eta_a: f32,
    /// σ0, maximal exploration amplitude (pre-squash units).
    pub sigma0: f32,
    /// τ_n, time constant of the low-pass filtered exploration noise (s).
    pub tau_n: f32,
    /// V0, value at which the exploration reaches σ0. Absent: r_min·τ (−τ).
    pub v0: Option<f32>,
    /// V1, value at which the exploration stops. Absent: r_max·τ (0).
    pub v1: Option<f32>,
    /// V_fail, terminal value of a failing step. Absent: the task's fail reward · τ (−τ).
    pub v_fail: Option<f32>,
    /// δ_max: clip |δ| at this value; 0 = no clip (the default).
    pub delta_max: f32,
    /// Clip the δ of the actor's update (not the critic's) at ±this value; 0 = no clip (the default).
    pub actor_delta_max: f32,
    /// Scale the actor's update by σ(t)/σ0 = clip((V1 − V)/(V1 − V0), 0, 1), the share of
    /// the full exploration that was added at x_k: Δw^A = η_A Δt δ (σ/σ0) n b^A. Off (the default,
    /// Doya's rule): Δw^A = η_A Δt δ n b^A, which also moves the actor where σ = 0 and no
    /// perturbation was made.
    pub actor_sigma_scaled: bool,
    /// At a sub-task's completion, the finished critic bootstraps from the next sub-task's
    /// critic, V_next(x_{k+1}) (the alternative of docs/model.md §6.3; a next pair with no units yet gives
    /// `v_init`), so that a sub-task learns which completions the next one can go on from.
    /// Off (the default of docs/model.md §6.3): the best achievable value, 0.
    pub completion_bootstrap: bool,
    /// η_I, self-imitation rate: after a successful trial, the actor is moved towards the
    /// commands that trial executed (pre-squash A + σn at each of its states) by
    /// `imitate_epochs` LMS passes at this rate; 0 = off (the paper). Measured in
    /// docs/learning.md: 3 of 64 runs learned with η_I 1 and 10 passes, against 0–1 without.
    pub imitate: f32,
    /// Passes of the self-imitation over a successful trial.
    pub imitate_epochs: u32,
    /// e_max, allocation error threshold.
    pub e_max: f32,
    /// a_min, allocation activation threshold (default e^{−0.5}).
    pub a_min: f32,
    /// μ, inverse widths of new units, one per input. Empty: the task's default.
    pub mu: Vec<f32>,
    /// K_max of each critic.
    pub k_max_critic: u32,
    /// K_max of each actor.
    pub k_max_actor: u32,
    /// Weight of a new unit.
    pub new_weight: NewWeight,
    /// η_c, centre learning rate (continuous form); 0 = off (the default).
    pub eta_c: f32,
    /// η_M, width learning rate (continuous form); 0 = off (the default).
    pub eta_m: f32,
    /// Weight of a critic's first unit, i.e. the initial value estimate (docs/model.md §4.3: 0). With
    /// a grid, the weight of every critic unit.
    pub v_init: f32,
    /// Adaptive networks (docs/model.md §5) or fixed grids (docs/model.md §7).
    pub basis: Basis,
    /// The output function s(·) of the actor's command m + h s(A + σn).
    pub squash: Squash,
    /// Grid units per input (`basis = "grid"`), e.g. (7, 3, 7, 3, 10, 3) for docs/model.md §7. Each
    /// network holds their product; `k_max_critic`/`k_max_actor` are raised to it if smaller.
    pub grid_n: Vec<u32>,
    /// Lower end of each input's grid range: centres lo + w(2j + 1), w = (hi − lo)/(2n),
    /// μ = 1/w (docs/model.md §7). For a periodic input, [−π, π) spaces the units evenly round the circle.
    pub grid_lo: Vec<f32>,
    /// Upper end of each input's grid range.
    pub grid_hi: Vec<f32>,
}

impl Default for Hyper {
    fn default() -> Self {
        Hyper {
            dt: 0.01,
            tau: 1.0,
            kappa: 0.1,
            eta_v: 1.0,
            eta_a: 5.0,
            sigma0: 0.5,
            tau_n: 0.1,
            v0: None,
            v1: None,
            v_fail: None,
            delta_max: 0.0,
            actor_delta_max: 0.0,
            actor_sigma_scaled: false,
            completion_bootstrap: false,
            imitate: 0.0,
            imitate_epochs: 1,
            e_max: 0.1,
            a_min: (-0.5f32).exp(),
            mu: Vec::new(),
            k_max_critic: 500,
            k_max_actor: 500,
            new_weight: NewWeight::Target,
            eta_c: 0.0,
            eta_m: 0.0,
            v_init: 0.0,
            basis: Basis::Adaptive,
            squash: Squash::Atan,
            grid_n: Vec::new(),
            grid_lo: Vec::new(),
            grid_hi: Vec::new(),
        }
    }
}

impl Hyper {
    /// Check the values and fill the task-dependent defaults (V0, V1, V_fail, μ).
    pub(crate) fn resolve(&self, task: &dyn Task) -> crate::Result<Hyper> {
        let bad = |name: &str, v: f32, allowed: &str| {
            Err(crate::Error::bad(format!(
                "learner.{name} = {v}: must be {allowed}"
            )))
        };
        let pos = [
            ("dt", self.dt),
            ("tau", self.tau),
            ("kappa", self.kappa),
            ("tau_n", self.tau_n),
        ];
        for (n, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return bad(n, v, "a positive number");
            }
        }
        if self.dt >= self.kappa || self.dt >= self.tau {
            return bad("dt", self.dt, "smaller than tau and kappa");
        }
        let nonneg = [
            ("eta_v", self.eta_v),
            ("eta_a", self.eta_a),
            ("sigma0", self.sigma0),
            ("delta_max", self.delta_max),
            ("actor_delta_max", self.actor_delta_max),
            ("e_max", self.e_max),
            ("eta_c", self.eta_c),
            ("eta_m", self.eta_m),
            ("imitate", self.imitate),
        ];
        for (n, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(n, v, "a number ≥ 0");
            }
        }
        if !(self.a_min > 0.0 && self.a_min <= 1.0) {
            return bad("a_min", self.a_min, "in (0, 1]");
        }
        for (n, k) in [
            ("k_max_critic", self.k_max_critic),
            ("k_max_actor", self.k_max_actor),
        ] {
            if k == 0 || k > 1 << 20 {
                return Err(crate::Error::bad(format!(
                    "learner.{n} = {k}: must be in 1..=1048576"
                )));
            }
        }
        for (n, v) in [
            ("v_init", Some(self.v_init)),
            ("v0", self.v0),
            ("v1", self.v1),
            ("v_fail", self.v_fail),
        ] {
            if let Some(v) = v.filter(|v| !v.is_finite()) {
                return bad(n, v, "a finite number");
            }
        }
        let mut h = self.clone();
        let (r_min, r_max) = task.reward_range();
        h.v0 = Some(self.v0.unwrap_or(r_min * self.tau));
        h.v1 = Some(self.v1.unwrap_or(r_max * self.tau));
        h.v_fail = Some(self.v_fail.unwrap_or(task.fail_reward() * self.tau));
        if h.v1 <= h.v0 {
            return Err(crate::Error::bad(format!(
                "learner.v1 = {:?} must exceed learner.v0 = {:?}",
                h.v1, h.v0
            )));
        }
        if h.mu.is_empty() {
            h.mu = task.default_mu();
        }
        let d = task.obs_dim();
        if h.mu.len() != d {
            return Err(crate::Error::bad(format!(
                "learner.mu has {} values; the {} task has {d} inputs",
                h.mu.len(),
                task.name()
            )));
        }
        if h.mu.iter().any(|m| !(m.is_finite() && *m > 0.0)) {
            return Err(crate::Error::bad(format!(
                "learner.mu = {:?}: every value must be positive",
                h.mu
            )));
        }
        if h.basis == Basis::Grid {
            let units = h.check_grid(d, task.name())?;
            h.k_max_critic = h.k_max_critic.max(units);
            h.k_max_actor = h.k_max_actor.max(units);
        }
        Ok(h)
    }

    /// Validate the grid fields for `d` inputs; returns the number of units.
    fn check_grid(&self, d: usize, task: &str) -> crate::Result<u32> {
        let err = |m: String| Err(crate::Error::bad(m));
        for (name, len) in [
            ("grid_n", self.grid_n.len()),
            ("grid_lo", self.grid_lo.len()),
            ("grid_hi", self.grid_hi.len()),
        ] {
            if len != d {
                return err(format!(
                    "learner.{name} has {len} values; basis = \"grid\" on the {task} task \
                     needs one per input ({d})"
                ));
            }
        }
        if let Some(n) = self
            .grid_n
            .iter()
            .find(|&&n| n == 0 || n as usize > crate::gsbf::GRID_MAX_AXIS)
        {
            return err(format!(
                "learner.grid_n = {:?}: every count must be in 1..={} (found {n})",
                self.grid_n,
                crate::gsbf::GRID_MAX_AXIS
            ));
        }
        for i in 0..d {
            let (lo, hi) = (self.grid_lo[i], self.grid_hi[i]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return err(format!(
                    "learner.grid_lo[{i}] = {lo}, learner.grid_hi[{i}] = {hi}: need finite \
                     lo < hi"
                ));
            }
        }
        let units: u64 = self.grid_n.iter().map(|&n| n as u64).product();
        if units > 1 << 20 {
            return err(format!(
                "learner.grid_n = {:?}: {units} units exceed 1048576",
                self.grid_n
            ));
        }
        Ok(units as u32)
    }
}

/// How a learner's run is scheduled and judged (per learner, like [`Hyper`]).
///
/// Two readings of a run: the paper's, a *successful trial* (one training trial, exploration
/// noise on, that meets the task's success rule), and *learned*: at a greedy evaluation
/// (noise and learning off) the policy stands from x(0) and from at least
/// `learned_fraction` of the `eval_starts + 1` starts ([`crate::evaluate`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Schedule {
    /// Trial budget.
    pub trials: u32,
    /// End the run at the first successful trial (the trial ends when the criterion is met):
    /// the paper's reading. Off by default: a run goes on learning until it has learned.
    pub stop_at_success: bool,
    /// T: unit-allocation requests are applied every T control steps (1 = the paper's rule).
    pub chunk: u32,
    /// Greedy evaluation every this many trials (and at the end of the run); 0: only at the
    /// end. At 20, evaluations cost 9 % of the hierarchical task's training time (64 seeds ×
    /// 300 trials; 13 % at 10, of which 6 % is the last evaluation of every run).
    pub eval_every: u32,
    /// Perturbed starts of an evaluation, N, besides x(0).
    pub eval_starts: u32,
    /// Largest shift of each angle of the seated pose (rad) for a perturbed start, drawn
    /// uniformly before the settle phase from the run's seed (3° by default).
    pub eval_perturb: f32,
    /// A run has learned at the first evaluation where it stands from x(0) and from at
    /// least this fraction of all N + 1 starts.
    pub learned_fraction: f32,
    /// End the run at the evaluation where it has learned.
    pub stop_when_learned: bool,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule {
            trials: 300,
            stop_at_success: false,
            chunk: 1,
            eval_every: 20,
            eval_starts: 10,
            eval_perturb: 3.0f32.to_radians(),
            learned_fraction: 0.8,
            stop_when_learned: true,
        }
    }
}

impl Schedule {
    /// Check the values; messages name the key.
    pub(crate) fn validate(&self) -> crate::Result<()> {
        if self.chunk == 0 || self.trials == 0 {
            return Err(crate::Error::bad(format!(
                "schedule: chunk = {} and trials = {} must be ≥ 1",
                self.chunk, self.trials
            )));
        }
        if self.eval_starts > 1000 {
            return Err(crate::Error::bad(format!(
                "schedule.eval_starts = {}: must be at most 1000",
                self.eval_starts
            )));
        }
        if !(self.eval_perturb.is_finite() && (0.0..=0.5).contains(&self.eval_perturb)) {
            return Err(crate::Error::bad(format!(
                "schedule.eval_perturb = {}: must be in [0, 0.5] rad",
                self.eval_perturb
            )));
        }
        if !(self.learned_fraction.is_finite() && (0.0..=1.0).contains(&self.learned_fraction)) {
            return Err(crate::Error::bad(format!(
                "schedule.learned_fraction = {}: must be in [0, 1]",
                self.learned_fraction
            )));
        }
        Ok(())
    }
}

/// A yes/no of [`Params`] as one `u32` word, 0 or 1: the form the GPU reads (WGSL has no
/// `bool` in a storage buffer).
#[repr(transparent)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Flag(u32);

impl Flag {
    /// Whether the flag is set.
    #[inline]
    pub const fn get(self) -> bool {
        self.0 != 0
    }
}

impl From<bool> for Flag {
    fn from(b: bool) -> Flag {
        Flag(b as u32)
    }
}

/// A learner's resolved parameters: the hot-path copy (no heap, `Copy`) and, member for
/// member, the GPU's `LearnerParams` (`shaders/buffers.wgsl`), which the GPU backend uploads
/// as it is. The evaluation settings are read by the host only; they stay here so that one
/// struct holds all a learner's driver reads.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Params {
    /// Δt.
    pub dt: f32,
    /// τ.
    pub tau: f32,
    /// κ.
    pub kappa: f32,
    /// η_V.
    pub eta_v: f32,
    /// η_A.
    pub eta_a: f32,
    /// σ0.
    pub sigma0: f32,
    /// a = e^{−Δt/τ_n}, the noise filter coefficient.
    pub noise_a: f32,
    /// V0.
    pub v0: f32,
    /// V1.
    pub v1: f32,
    /// V_fail.
    pub v_fail: f32,
    /// δ_max (0 = off).
    pub delta_max: f32,
    /// e_max.
    pub e_max: f32,
    /// a_min.
    pub a_min: f32,
    /// New-unit weight is 0 instead of the target.
    pub zero_new_weight: Flag,
    /// K_max of each critic (≤ the layout's capacity).
    pub k_max_critic: u32,
    /// K_max of each actor.
    pub k_max_actor: u32,
    /// [`Schedule::trials`].
    pub trials: u32,
    /// [`Schedule::stop_at_success`].
    pub stop_at_success: Flag,
    /// [`Schedule::chunk`].
    pub chunk: u32,
    /// Weight of a critic's first unit.
    pub v_init: f32,
    /// The output function ([`Squash::code`]).
    pub squash: u32,
    /// η_c.
    pub eta_c: f32,
    /// η_M.
    pub eta_m: f32,
    /// The actor's own δ clip (0 = off).
    pub actor_delta_max: f32,
    /// Scale the actor's update by σ/σ0.
    pub actor_sigma_scaled: Flag,
    /// Bootstrap a finished sub-task from the next sub-task's critic.
    pub completion_bootstrap: Flag,
    /// [`Schedule::eval_every`]: a learner stops at the end of every such trial for its
    /// driver's greedy evaluation.
    pub eval_every: u32,
    /// η_I (0 = off).
    pub imitate: f32,
    /// Self-imitation passes.
    pub imitate_epochs: u32,
    /// μ of new units.
    pub mu: [f32; MAX_DIM],
    /// [`Schedule::eval_starts`] (host only).
    pub eval_starts: u32,
    /// [`Schedule::eval_perturb`] (host only).
    pub eval_perturb: f32,
    /// [`Schedule::learned_fraction`] (host only).
    pub learned_fraction: f32,
    /// [`Schedule::stop_when_learned`] (host only).
    pub stop_when_learned: Flag,
    /// Fixed-grid networks ([`Basis::Grid`]): filled at first use, no allocation.
    pub grid: Flag,
    /// Evaluate grids with [`crate::gsbf::GsbfView::evaluate_grid`]: set for grids without
    /// centre/shape learning (which would break the grid's regularity).
    pub separable: Flag,
    /// Grid units per input (0 past the input dimension).
    pub grid_n: [u32; MAX_DIM],
    /// Grid range lower ends.
    pub grid_lo: [f32; MAX_DIM],
    /// Grid range upper ends.
    pub grid_hi: [f32; MAX_DIM],
}

impl Params {
    /// From resolved hyperparameters (`Hyper::resolve`) and the learner's schedule.
    pub fn new(h: &Hyper, schedule: Schedule) -> Params {
        let mut mu = [1.0; MAX_DIM];
        mu[..h.mu.len()].copy_from_slice(&h.mu);
        let grid = h.basis == Basis::Grid;
        let (mut grid_n, mut grid_lo, mut grid_hi) = ([0; MAX_DIM], [0.0; MAX_DIM], [0.0; MAX_DIM]);
        if grid {
            grid_n[..h.grid_n.len()].copy_from_slice(&h.grid_n);
            grid_lo[..h.grid_lo.len()].copy_from_slice(&h.grid_lo);
            grid_hi[..h.grid_hi.len()].copy_from_slice(&h.grid_hi);
        }
        Params {
            dt: h.dt,
            tau: h.tau,
            kappa: h.kappa,
            eta_v: h.eta_v,
            eta_a: h.eta_a,
            sigma0: h.sigma0,
            noise_a: noise_coefficient(h.dt, h.tau_n),
            v0: h.v0.expect("resolved"),
            v1: h.v1.expect("resolved"),
            v_fail: h.v_fail.expect("resolved"),
            delta_max: h.delta_max,
            e_max: h.e_max,
            a_min: h.a_min,
            zero_new_weight: (h.new_weight == NewWeight::Zero).into(),
            k_max_critic: h.k_max_critic,
            k_max_actor: h.k_max_actor,
            trials: schedule.trials,
            stop_at_success: schedule.stop_at_success.into(),
            chunk: schedule.chunk,
            v_init: h.v_init,
            squash: h.squash.code(),
            eta_c: h.eta_c,
            eta_m: h.eta_m,
            actor_delta_max: h.actor_delta_max,
            actor_sigma_scaled: h.actor_sigma_scaled.into(),
            completion_bootstrap: h.completion_bootstrap.into(),
            eval_every: schedule.eval_every,
            imitate: h.imitate,
            imitate_epochs: h.imitate_epochs,
            mu,
            eval_starts: schedule.eval_starts,
            eval_perturb: schedule.eval_perturb,
            learned_fraction: schedule.learned_fraction,
            stop_when_learned: schedule.stop_when_learned.into(),
            grid: grid.into(),
            separable: (grid && h.eta_c == 0.0 && h.eta_m == 0.0).into(),
            grid_n,
            grid_lo,
            grid_hi,
        }
    }

    /// Whether the evaluations may take every unit's inverse widths to be [`Params::mu`], once
    /// [`widths_are_mu`] has checked the units: no grid basis (μ = 1/width per input) and no
    /// shape learning (η_c, η_M = 0), the cases where training writes other widths.
    #[inline]
    pub(crate) fn widths_uniform(&self) -> bool {
        !self.grid.get() && self.eta_c == 0.0 && self.eta_m == 0.0
    }

    /// Whether the greedy evaluation is due when `trials` trials have ended (the run goes on).
    pub(crate) fn eval_due(&self, trials: u32) -> bool {
        self.eval_every > 0 && trials > 0 && trials % self.eval_every == 0
    }
}

/// s(z) = (2/π) atan(π z / 2): Doya's saturating output, s(0) = 0, s'(0) = 1, |s| < 1.
#[inline]
pub fn squash(z: f32) -> f32 {
    std::f32::consts::FRAC_2_PI * (std::f32::consts::FRAC_PI_2 * z).atan()
}

/// The output function of kind `code` ([`Squash::code`]): atan (docs/model.md §4.2), tanh, or
/// the "no squashing" variant, a clip to [−1, 1].
#[inline]
pub fn squash_with(code: u32, z: f32) -> f32 {
    match code {
        1 => z.tanh(),
        2 => z.clamp(-1.0, 1.0),
        _ => squash(z),
    }
}

/// The actor's output function s(·), all with s(0) = 0, s'(0) = 1, |s| ≤ 1.
///
/// How fast s saturates decides what large commands cost the actor: with atan, commanding
/// 96 % of a half-range takes z ≈ 10, with tanh z ≈ 2, with the clip z = 0.96.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Squash {
    /// (2/π) atan(π z / 2), docs/model.md §4.2 (Doya's).
    Atan,
    /// tanh z.
    Tanh,
    /// clip(z, −1, 1): the "no squashing" variant of docs/model.md §4.2.
    Clip,
}

impl Squash {
    /// The code the kernels read (`LearnerParams.squash`).
    pub fn code(self) -> u32 {
        match self {
            Squash::Atan => 0,
            Squash::Tanh => 1,
            Squash::Clip => 2,
        }
    }
}

/// δ_k = r_k + ((1 − Δt/τ) V_next − V_k)/Δt (docs/model.md §4.1).
#[inline]
pub fn td_error(r: f32, v: f32, v_next: f32, dt: f32, tau: f32) -> f32 {
    r + ((1.0 - dt / tau) * v_next - v) / dt
}

/// σ/σ0 = clip((V1 − V)/(V1 − V0), 0, 1): the share of the full exploration at value V, so
/// that σ = σ0 · share (docs/model.md §4.2).
#[inline]
pub fn exploration_share(v: f32, v0: f32, v1: f32) -> f32 {
    ((v1 - v) / (v1 - v0)).clamp(0.0, 1.0)
}

/// The δ the actor's update uses: δ clipped at ±`max` (0 = no clip), times σ/σ0 (`share`)
/// when `scaled` ([`Hyper::actor_delta_max`], [`Hyper::actor_sigma_scaled`]).
#[inline]
pub fn actor_delta(delta: f32, share: f32, max: f32, scaled: bool) -> f32 {
    let d = if max > 0.0 {
        delta.clamp(-max, max)
    } else {
        delta
    };
    if scaled {
        d * share
    } else {
        d
    }
}

/// a = e^{−Δt/τ_n}: the exact discretisation of τ_n ṅ = −n + N(t) (unit stationary variance).
#[inline]
pub fn noise_coefficient(dt: f32, tau_n: f32) -> f32 {
    (-dt / tau_n).exp()
}

/// n_{k+1} = a n_k + √(1 − a²) ξ.
#[inline]
pub fn noise_next(n: f32, a: f32, xi: f32) -> f32 {
    a * n + (1.0 - a * a).sqrt() * xi
}

/// Run status of a learner.
pub mod status {
    /// Still learning.
    pub(crate) const RUNNING: u32 = 0;
    /// Finished with at least one successful trial.
    pub(crate) const SUCCEEDED: u32 = 1;
    /// Finished its trial budget without success.
    pub const BUDGET: u32 = 2;
    /// A non-finite value appeared; stopped.
    pub const DIVERGED: u32 = 3;
    /// Stopped by its driver at the greedy evaluation where it had learned
    /// ([`super::Schedule::stop_when_learned`]).
    pub(crate) const LEARNED: u32 = 4;
}

/// A learner's counters and running sums (plain old data: one block per learner in the
/// population).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Counters {
    /// The learner's seed (the key of all its noise).
    pub seed: u32,
    /// Current trial index (0-based) = trials finished.
    pub trial: u32,
    /// Control step within the trial.
    pub step: u32,
    /// Return of the current trial so far, ∫ r dt = Σ r_k Δt over its control steps (the
    /// failing step's reward included); after a trial's end, that trial's return.
    pub trial_return: f32,
    /// Control steps over the whole run.
    pub total_steps: u32,
    /// Active sub-task (actor–critic pair).
    pub subtask: u32,
    /// [`status`].
    pub status: u32,
    /// 1 once the current trial has been started.
    pub trial_started: u32,
    /// 1 once the success criterion was met in the current trial.
    pub trial_success: u32,
    /// 1-based index of the first successful trial (0: none yet).
    pub first_success: u32,
    /// 1-based index of the trial that completed the first 3 consecutive successes (0: none).
    pub first_three: u32,
    /// Current run of consecutive successful trials.
    pub consecutive: u32,
    /// Successful trials.
    pub successes: u32,
    /// Total steps at divergence (0 unless diverged).
    pub diverged_at: u32,
    /// Highest sub-task index reached in any trial.
    pub best_subtask: u32,
    /// Active units per network (critic 2p, actor 2p + 1).
    pub units: [u32; MAX_NETS],
    /// 1 where a network has a pending allocation request.
    pub request: [u32; MAX_NETS],
    /// Allocation requests seen while one was already pending (dropped, counted).
    pub merged: [u32; MAX_NETS],
    /// Allocation requests refused because the network was at capacity.
    pub refused: [u32; MAX_NETS],
}

/// Where each part of a learner lives in its slices. The same for every learner of a
/// population (capacities are the population's largest K_max).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Input dimension.
    pub dim: usize,
    /// Action dimension.
    pub n_act: usize,
    /// Actor–critic pairs.
    pub n_pairs: usize,
    /// Sub-tasks per trial.
    pub n_subtasks: usize,
    /// Plant state length.
    pub plant_len: usize,
    /// Critic network sizes.
    pub critic: Shape,
    /// Actor network sizes.
    pub actor: Shape,
    /// Control steps of a trial's record in the scratch (self-imitation; 0 = none kept).
    pub traj_steps: usize,
}

impl Layout {
    /// A layout for `task` with the given capacities.
    pub fn new(task: &dyn Task, k_critic: usize, k_actor: usize) -> crate::Result<Layout> {
        let dim = task.obs_dim();
        let n_act = task.act_dim();
        let n_pairs = task.n_pairs();
        let n_subtasks = task.n_subtasks();
        if dim > MAX_DIM || n_act > MAX_ACT || n_pairs > MAX_PAIRS || n_act == 0 {
            return Err(crate::Error::bad(format!(
                "task {}: {dim} inputs, {n_act} actions, {n_pairs} actor–critic pairs exceed \
                 the learner's limits ({MAX_DIM}, {MAX_ACT}, {MAX_PAIRS})",
                task.name()
            )));
        }
        Ok(Layout {
            dim,
            n_act,
            n_pairs,
            n_subtasks,
            plant_len: task.state_len(),
            critic: Shape {
                dim,
                n_out: 1,
                capacity: k_critic,
                periodic: task.periodic_inputs(),
            },
            actor: Shape {
                dim,
                n_out: n_act,
                capacity: k_actor,
                periodic: task.periodic_inputs(),
            },
            traj_steps: 0,
        })
    }

    /// The same layout keeping a record of `steps` control steps per trial in the scratch.
    pub(crate) fn with_trajectory(self, steps: usize) -> Layout {
        Layout {
            traj_steps: steps,
            ..self
        }
    }

    /// f32s of one recorded step: x (dim), the executed pre-squash command (n_act), the pair.
    fn traj_words(&self) -> usize {
        self.dim + self.n_act + 1
    }
    fn traj_offset(&self) -> usize {
        self.cache_offset() + CACHE_WORDS
    }

    fn pair_len(&self) -> usize {
        self.critic.len() + self.critic.capacity + self.actor.len()
    }
    /// f32s of networks and traces per learner.
    pub fn nets_len(&self) -> usize {
        self.n_pairs * self.pair_len()
    }
    /// f32s of scratch per learner.
    pub fn scratch_len(&self) -> usize {
        2 * self.critic.capacity
            + self.actor.capacity
            + CACHE_WORDS
            + self.traj_steps * self.traj_words()
    }
    fn cache_offset(&self) -> usize {
        2 * self.critic.capacity + self.actor.capacity
    }
    fn req_len(&self) -> usize {
        self.dim + self.n_act
    }
    /// f32s of state per learner.
    pub fn state_len(&self) -> usize {
        self.plant_len + self.dim + self.n_act + 2 * self.n_pairs * self.req_len()
    }
    /// Offsets in `nets` of pair p: (critic, trace, actor).
    pub fn pair_offsets(&self, p: usize) -> (usize, usize, usize) {
        let o = p * self.pair_len();
        let t = o + self.critic.len();
        (o, t, t + self.critic.capacity)
    }
    fn obs_offset(&self) -> usize {
        self.plant_len
    }
    fn noise_offset(&self) -> usize {
        self.plant_len + self.dim
    }
    fn req_offset(&self, net: usize) -> usize {
        self.noise_offset() + self.n_act + net * self.req_len()
    }
}

/// One learner's slices.
#[derive(Debug)]
pub struct LearnerMut<'a> {
    /// Networks and traces.
    pub nets: &'a mut [f32],
    /// Basis scratch.
    pub scratch: &'a mut [f32],
    /// Plant, input, noise, requests.
    pub state: &'a mut [f32],
    /// Counters.
    pub ctr: &'a mut Counters,
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialEnd {
    /// The plant failed (fell; the pendulum over-rotated).
    Failed,
    /// The trial's time ran out.
    Timeout,
    /// The success criterion was met and the run stops at success.
    Succeeded,
}

/// What one step did, for tests, logs and the backend's events.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInfo {
    /// r_k.
    pub reward: f32,
    /// V(x_k).
    pub v: f32,
    /// The bootstrap value used (V(x_{k+1}), V_fail or 0).
    pub v_next: f32,
    /// δ_k after clipping.
    pub delta: f32,
    /// σ_k.
    pub sigma: f32,
    /// Set when the step ended a trial: how, and whether the trial was a success.
    pub trial_end: Option<(TrialEnd, bool)>,
    /// Set when the step completed a sub-task (the index of the sub-task now active).
    pub subtask_reached: Option<u32>,
    /// The step's inner values, for a per-step trace ([`crate::trace`]).
    pub detail: StepDetail,
}

/// The inner values of one control step that a trace records ([`crate::trace`]): what the
/// learner saw, what it commanded and how far its actor moved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDetail {
    /// The actor–critic pair that acted.
    pub pair: u32,
    /// x_k, the network input (the first `dim` entries).
    pub x: [f32; MAX_DIM],
    /// A(x_k), the actor's output before noise.
    pub a: [f32; MAX_ACT],
    /// n_k, the noise process.
    pub noise: [f32; MAX_ACT],
    /// σ/σ0 at x_k.
    pub share: f32,
    /// The δ of the actor's update (after its clip and its σ/σ0 scale, [`actor_delta`]).
    pub delta_actor: f32,
}

/// Zero a learner's slices and set its seed: no units, no trial started.
pub(crate) fn init(l: &mut LearnerMut, seed: u32) {
    l.nets.fill(0.0);
    l.scratch.fill(0.0);
    l.state.fill(0.0);
    *l.ctr = Counters {
        seed,
        ..Counters::default()
    };
}

/// Ensure the networks of pair p have a unit: docs/model.md §4.3 (Morimoto's code): a network starts
/// with one unit at the first input it sees, with weight 0.
fn seed_units(lay: &Layout, p: &Params, l: &mut LearnerMut, pair: usize, x: &[f32]) {
    let (c0, _, a0) = lay.pair_offsets(pair);
    let zero = [0.0; MAX_ACT];
    let v_init = [p.v_init];
    for (net, shape, off, w) in [
        (2 * pair, lay.critic, c0, &v_init[..]),
        (2 * pair + 1, lay.actor, a0, &zero[..lay.n_act]),
    ] {
        if l.ctr.units[net] == 0 {
            let mut g = shape.view_mut(&mut l.nets[off..], &mut l.ctr.units[net]);
            if p.grid.get() {
                let d = lay.dim;
                let n: [usize; MAX_DIM] = p.grid_n.map(|n| n as usize);
                g.fill_grid(&n[..d], &p.grid_lo[..d], &p.grid_hi[..d])
                    .expect("grid validated against the capacity");
                for u in 0..g.count() {
                    g.set_weights(u, w);
                }
            } else {
                g.add_unit(x, &p.mu[..lay.dim], w);
            }
        }
    }
}

/// Evaluate a learner's network: the separable grid path when [`Params::separable`], else the
/// generic [`crate::gsbf::GsbfView::evaluate`] (the same values; see `evaluate_grid`).
#[inline]
pub(crate) fn eval(
    p: &Params,
    view: &crate::gsbf::GsbfView,
    x: &[f32],
    basis: &mut [f32],
    y: &mut [f32],
) -> f32 {
    if p.separable.get() {
        let n: [usize; MAX_DIM] = p.grid_n.map(|n| n as usize);
        view.evaluate_grid(&n[..view.shape.dim], x, basis, y)
    } else {
        view.evaluate(x, basis, y)
    }
}

/// Whether every unit of a learner's network `view` has the inverse widths `p.mu`, so that its
/// evaluation need not read them ([`crate::gsbf::GsbfView::evaluate_uniform`], the same
/// bits). `record` is the network's word among the scratch's cache words: the number of
/// leading units already checked (0 in a fresh learner), or [`WIDTHS_OTHER`] with the count
/// at which a unit with other widths was found. Only the units added since the last call are
/// read; a count below the record's (the slot holds a new learner) starts the check again.
/// Training writes no widths but those of new units, unless [`Params::widths_uniform`] is
/// false; a unit written into the network directly is checked when the count grows past it.
#[inline]
fn widths_are_mu(p: &Params, view: &crate::gsbf::GsbfView, record: &mut f32) -> bool {
    if !p.widths_uniform() {
        return false;
    }
    let r = record.to_bits();
    let n = (r & !WIDTHS_OTHER) as usize;
    // A count below the record's: a new learner in the slot, checked from its first unit.
    let (other, n) = if view.count < n {
        (false, 0)
    } else {
        (r & WIDTHS_OTHER != 0, n)
    };
    if other {
        return false;
    }
    let d = view.shape.dim;
    for u in n..view.count {
        if (0..d).any(|i| view.inv_width(u, i).to_bits() != p.mu[i].to_bits()) {
            *record = f32::from_bits(WIDTHS_OTHER | view.count as u32);
            return false;
        }
    }
    *record = f32::from_bits(view.count as u32);
    true
}

/// [`eval`] for a learner's network `net`, skipping the per-unit widths when
/// [`widths_are_mu`] says they are all `p.mu` (`cache`: the scratch's cache words).
#[inline]
fn eval_net(
    p: &Params,
    view: &crate::gsbf::GsbfView,
    net: usize,
    cache: &mut [f32],
    x: &[f32],
    basis: &mut [f32],
    y: &mut [f32],
) -> f32 {
    if !p.separable.get() && widths_are_mu(p, view, &mut cache[WIDTHS_WORD + net]) {
        view.evaluate_uniform(x, &p.mu, basis, y)
    } else {
        eval(p, view, x, basis, y)
    }
}

/// Start a critic's trace at e = Δt b(x): all other entries 0.
fn start_trace(lay: &Layout, p: &Params, l: &mut LearnerMut, pair: usize, x: &[f32]) {
    let (c0, t0, _) = lay.pair_offsets(pair);
    let kc = lay.critic.capacity;
    let (nets_c, nets_t) = l.nets.split_at_mut(t0);
    let view = lay.critic.view(&nets_c[c0..], l.ctr.units[2 * pair]);
    let basis = &mut l.scratch[kc..2 * kc];
    let mut v = [0.0];
    eval(p, &view, x, basis, &mut v);
    let trace = &mut nets_t[..kc];
    trace.fill(0.0);
    for (e, b) in trace.iter_mut().zip(&basis[..view.count]) {
        *e = p.dt * b;
    }
}

/// Begin the learner's next trial: plant reset, first sub-task, traces and noise restarted.
pub fn start_trial<T: Task + ?Sized>(task: &T, lay: &Layout, p: &Params, l: &mut LearnerMut) {
    let seed = l.ctr.seed;
    let trial = l.ctr.trial;
    task.reset(seed, trial, &mut l.state[..lay.plant_len]);
    l.ctr.subtask = 0;
    l.ctr.step = 0;
    l.ctr.trial_return = 0.0;
    l.ctr.trial_success = 0;
    l.ctr.trial_started = 1;
    let mut x = [0.0; MAX_DIM];
    task.observe(&l.state[..lay.plant_len], 0, &mut x[..lay.dim]);
    let o = lay.obs_offset();
    l.state[o..o + lay.dim].copy_from_slice(&x[..lay.dim]);
    for pair in 0..lay.n_pairs {
        let (_, t0, _) = lay.pair_offsets(pair);
        l.nets[t0..t0 + lay.critic.capacity].fill(0.0);
    }
    let pair = task.pair_of(&l.state[..lay.plant_len], 0);
    seed_units(lay, p, l, pair, &x[..lay.dim]);
    start_trace(lay, p, l, pair, &x[..lay.dim]);
    let n0 = lay.noise_offset();
    for j in 0..lay.n_act {
        l.state[n0 + j] = rng::normal(seed, trial, 0, rng::stream::ACTOR_NOISE + j as u32);
    }
}

fn request(
    lay: &Layout,
    state: &mut [f32],
    ctr: &mut Counters,
    net: usize,
    x: &[f32],
    target: &[f32],
) {
    if ctr.request[net] != 0 {
        ctr.merged[net] += 1;
        return;
    }
    let o = lay.req_offset(net);
    state[o..o + lay.dim].copy_from_slice(x);
    state[o + lay.dim..o + lay.dim + target.len()].copy_from_slice(target);
    ctr.request[net] = 1;
}

/// The scalars of one control step, passed from phase to phase of [`step`] (the GPU kernel's
/// `StepVars` in `shaders/learner.wgsl` holds the same).
#[derive(Debug, Clone, Copy)]
struct StepVars {
    /// The active sub-task and its actor–critic pair.
    subtask: usize,
    pair: usize,
    /// x_k and n_k.
    x: [f32; MAX_DIM],
    noise: [f32; MAX_ACT],
    /// V(x_k), A(x_k), max_k a_k(x_k) of the critic and of the actor.
    v: f32,
    a: [f32; MAX_ACT],
    max_c: f32,
    max_a: f32,
    /// σ/σ0 and σ at x_k.
    share: f32,
    sigma: f32,
    /// The command.
    u: [f32; MAX_ACT],
    /// The plant step's outcome and x_{k+1}.
    tr: Transition,
    x_next: [f32; MAX_DIM],
    /// The bootstrap value, and max_k a_k(x_{k+1}) when V(x_{k+1}) was evaluated with this
    /// pair's critic.
    v_next: f32,
    max_next: Option<f32>,
    /// δ_k after clipping, and the actor's error δ n.
    delta: f32,
    err_a: [f32; MAX_ACT],
}

/// One control step (module docs give the order), as its phases: values at x_k, command and
/// plant step, bootstrap, TD error, weight updates, allocation requests, trace and noise,
/// trial end. Does nothing for a finished learner.
pub fn step<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
) -> Option<StepInfo> {
    let mut sv = step_begin(task, lay, p, l)?;
    let tr = task.advance(
        &mut l.state[..lay.plant_len],
        &sv.command()[..lay.n_act],
        sv.subtask(),
        p.dt,
    );
    Some(step_end(task, lay, p, l, &mut sv, tr))
}

/// A control step between its two halves ([`step_begin`], [`step_end`]): x_k's values and the
/// command, waiting for the plant step.
#[derive(Clone, Copy, Debug)]
pub struct Pending(StepVars);

impl Pending {
    /// The command u_k (the first `n_act` entries).
    pub fn command(&self) -> &[f32; MAX_ACT] {
        &self.0.u
    }

    /// The active sub-task.
    pub fn subtask(&self) -> usize {
        self.0.subtask
    }
}

/// The first half of [`step`], up to the command: the trial started if due, V(x_k), A(x_k),
/// σ and u_k. None for a finished learner. The plant step ([`Task::advance`], or
/// [`Task::advance_many`] for several learners side by side) and [`step_end`] complete it.
pub fn step_begin<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
) -> Option<Pending> {
    if l.ctr.status != status::RUNNING {
        return None;
    }
    if l.ctr.trial_started == 0 {
        start_trial(task, lay, p, l);
    }
    let d = lay.dim;
    let na = lay.n_act;
    let subtask = l.ctr.subtask as usize;
    let mut sv = StepVars {
        subtask,
        pair: task.pair_of(&l.state[..lay.plant_len], subtask),
        x: [0.0; MAX_DIM],
        noise: [0.0; MAX_ACT],
        v: 0.0,
        a: [0.0; MAX_ACT],
        max_c: 0.0,
        max_a: 0.0,
        share: 0.0,
        sigma: 0.0,
        u: [0.0; MAX_ACT],
        tr: Transition {
            reward: 0.0,
            end: StepEnd::Running,
            success: false,
        },
        x_next: [0.0; MAX_DIM],
        v_next: 0.0,
        max_next: None,
        delta: 0.0,
        err_a: [0.0; MAX_ACT],
    };
    let o = lay.obs_offset();
    sv.x[..d].copy_from_slice(&l.state[o..o + d]);
    let no = lay.noise_offset();
    sv.noise[..na].copy_from_slice(&l.state[no..no + na]);

    values_at_x(lay, p, l, &mut sv);
    command(task, lay, p, &mut sv);
    Some(Pending(sv))
}

/// The second half of [`step`], given the plant step's outcome `tr` (the plant already
/// advanced): x_{k+1} observed, bootstrap, TD error, updates, allocation requests, trace and
/// noise, trial end.
pub fn step_end<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
    pending: &mut Pending,
    tr: Transition,
) -> StepInfo {
    let sv = &mut pending.0;
    after_plant(task, lay, l, sv, tr);
    bootstrap(task, lay, p, l, sv);
    let finite = td_error_phase(lay, p, l, sv);
    let info = |sv: &StepVars, trial_end, subtask_reached| StepInfo {
        reward: sv.tr.reward,
        v: sv.v,
        v_next: sv.v_next,
        delta: sv.delta,
        sigma: sv.sigma,
        trial_end,
        subtask_reached,
        detail: StepDetail {
            pair: sv.pair as u32,
            x: sv.x,
            a: sv.a,
            noise: sv.noise,
            share: sv.share,
            delta_actor: actor_delta(
                sv.delta,
                sv.share,
                p.actor_delta_max,
                p.actor_sigma_scaled.get(),
            ),
        },
    };
    if !finite {
        return info(sv, None, None);
    }
    weight_updates(lay, p, l, sv);
    allocation_requests(lay, p, l, sv);
    let subtask_reached = trace_and_noise(task, lay, p, l, sv);
    let trial_end = trial_end(lay, p, l, sv, subtask_reached);
    info(sv, trial_end, subtask_reached)
}

/// Phase 1: V(x_k), A(x_k) with the current weights; σ; the trial's record for self-imitation.
fn values_at_x(lay: &Layout, p: &Params, l: &mut LearnerMut, sv: &mut StepVars) {
    let (d, na) = (lay.dim, lay.n_act);
    let kc = lay.critic.capacity;
    let pair = sv.pair;
    let (c0, _, a0) = lay.pair_offsets(pair);
    let x = &sv.x[..d];
    let (basis_c, rest) = l.scratch.split_at_mut(kc);
    let (basis_next, basis_a) = rest.split_at_mut(kc);
    let mut v = [0.0f32];
    let (basis_a, cache) = basis_a.split_at_mut(lay.actor.capacity);
    let critic = lay.critic.view(&l.nets[c0..], l.ctr.units[2 * pair]);
    let actor = lay.actor.view(&l.nets[a0..], l.ctr.units[2 * pair + 1]);
    // The last step evaluated the critic at this x with the same centres and widths: its
    // basis holds, and only the output needs the updated weights (bit-identical values).
    let hit = cached_basis(cache, l.ctr.total_steps, pair, critic.count, x);
    cache[0] = 0.0;
    sv.max_c = match hit {
        Some(max_c) => {
            critic.output_from_basis(basis_next, &mut v);
            if p.eta_c > 0.0 || p.eta_m > 0.0 {
                // Shape learning reads b(x_k) after the bootstrap has overwritten this one.
                basis_c[..critic.count].copy_from_slice(&basis_next[..critic.count]);
            }
            max_c
        }
        None => eval_net(p, &critic, 2 * pair, cache, x, basis_c, &mut v),
    };
    sv.max_a = eval_net(p, &actor, 2 * pair + 1, cache, x, basis_a, &mut sv.a[..na]);
    sv.v = v[0];
    sv.share = exploration_share(sv.v, p.v0, p.v1);
    sv.sigma = p.sigma0 * sv.share;
    let k = l.ctr.step as usize;
    if p.imitate > 0.0 && k < lay.traj_steps {
        // The record follows the cache words in the scratch (`Layout::traj_offset`).
        let o = CACHE_WORDS + k * lay.traj_words();
        let rec = &mut cache[o..o + lay.traj_words()];
        rec[..d].copy_from_slice(x);
        for j in 0..na {
            rec[d + j] = sv.a[j] + sv.sigma * sv.noise[j];
        }
        rec[d + na] = f32::from_bits(pair as u32);
    }
}

/// Phase 2a: the command u_k = m + h s(A(x_k) + σ n_k).
fn command<T: Task + ?Sized>(task: &T, lay: &Layout, p: &Params, sv: &mut StepVars) {
    for j in 0..lay.n_act {
        let (m, h) = task.action_map(j);
        sv.u[j] = m + h * squash_with(p.squash, sv.a[j] + sv.sigma * sv.noise[j]);
    }
}

/// Phase 2b: after the plant step (outcome `tr`): x_{k+1} observed and stored.
fn after_plant<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    l: &mut LearnerMut,
    sv: &mut StepVars,
    tr: Transition,
) {
    let d = lay.dim;
    sv.tr = tr;
    if sv.tr.success {
        l.ctr.trial_success = 1;
    }
    task.observe(&l.state[..lay.plant_len], sv.subtask, &mut sv.x_next[..d]);
    let o = lay.obs_offset();
    l.state[o..o + d].copy_from_slice(&sv.x_next[..d]);
}

/// Phase 3: Bootstrap value: V_fail on failure, 0 on a sub-task's completion (or with
/// `completion_bootstrap` the next sub-task's V(x_{k+1})), else V(x_{k+1}) (current weights).
fn bootstrap<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
    sv: &mut StepVars,
) {
    let kc = lay.critic.capacity;
    let x_next = &sv.x_next[..lay.dim];
    let (basis_next, rest) = l.scratch[kc..].split_at_mut(kc);
    let cache = &mut rest[lay.actor.capacity..];
    let subtask = sv.subtask;
    sv.v_next = match sv.tr.end {
        StepEnd::Failed => p.v_fail,
        // docs/model.md §6.3: a finished sub-task's critic sees the best achievable value, 0, or with
        // `completion_bootstrap` the next sub-task's value of x_{k+1}.
        StepEnd::SubtaskDone if p.completion_bootstrap.get() && subtask + 1 < lay.n_subtasks => {
            let next = task.pair_of(&l.state[..lay.plant_len], subtask + 1);
            let count = l.ctr.units[2 * next];
            if count == 0 {
                p.v_init
            } else {
                let (cn, _, _) = lay.pair_offsets(next);
                let critic = lay.critic.view(&l.nets[cn..], count);
                let mut vn = [0.0f32];
                eval_net(p, &critic, 2 * next, cache, x_next, basis_next, &mut vn);
                vn[0]
            }
        }
        StepEnd::SubtaskDone => 0.0,
        StepEnd::Running | StepEnd::Timeout => {
            let (c0, _, _) = lay.pair_offsets(sv.pair);
            let critic = lay.critic.view(&l.nets[c0..], l.ctr.units[2 * sv.pair]);
            let mut vn = [0.0f32];
            let net = 2 * sv.pair;
            sv.max_next = Some(eval_net(
                p, &critic, net, cache, x_next, basis_next, &mut vn,
            ));
            vn[0]
        }
    };
}

/// Phase 4: TD error δ_k (clipped at ±δ_max when set); false, the learner marked diverged, when δ,
/// the command or x_{k+1} is not finite. Adds the step's reward to the trial's return.
fn td_error_phase(lay: &Layout, p: &Params, l: &mut LearnerMut, sv: &mut StepVars) -> bool {
    let mut delta = td_error(sv.tr.reward, sv.v, sv.v_next, p.dt, p.tau);
    if p.delta_max > 0.0 {
        delta = delta.clamp(-p.delta_max, p.delta_max);
    }
    sv.delta = delta;
    let finite = delta.is_finite()
        && sv.u[..lay.n_act].iter().all(|z| z.is_finite())
        && sv.x_next[..lay.dim].iter().all(|z| z.is_finite());
    if !finite {
        l.ctr.status = status::DIVERGED;
        l.ctr.diverged_at = l.ctr.total_steps;
        return false;
    }
    l.ctr.trial_return += sv.tr.reward * p.dt;
    true
}

/// Phase 5: Weight updates: critic through its trace, actor through n_k b^A(x_k); with η_c or
/// η_M > 0, each network's centres and widths right after its weights.
fn weight_updates(lay: &Layout, p: &Params, l: &mut LearnerMut, sv: &mut StepVars) {
    let (d, na) = (lay.dim, lay.n_act);
    let kc = lay.critic.capacity;
    let pair = sv.pair;
    let (c0, t0, a0) = lay.pair_offsets(pair);
    let x = &sv.x[..d];
    let delta = sv.delta;
    let (basis_c, rest) = l.scratch.split_at_mut(kc);
    let basis_a = &rest[kc..kc + lay.actor.capacity];
    {
        let (nets_c, nets_t) = l.nets.split_at_mut(t0);
        let trace = &nets_t[..kc];
        let mut critic = lay
            .critic
            .view_mut(&mut nets_c[c0..], &mut l.ctr.units[2 * pair]);
        critic.lms(trace, &[delta], p.eta_v * p.dt);
        if p.eta_c > 0.0 || p.eta_m > 0.0 {
            critic.learn_shape(
                x,
                basis_c,
                &[sv.v],
                &[delta],
                p.eta_c * p.dt,
                p.eta_m * p.dt,
            );
        }
    }
    let delta_a = actor_delta(
        delta,
        sv.share,
        p.actor_delta_max,
        p.actor_sigma_scaled.get(),
    );
    for j in 0..na {
        sv.err_a[j] = delta_a * sv.noise[j];
    }
    let mut actor = lay
        .actor
        .view_mut(&mut l.nets[a0..], &mut l.ctr.units[2 * pair + 1]);
    actor.lms(basis_a, &sv.err_a[..na], p.eta_a * p.dt);
    if p.eta_c > 0.0 || p.eta_m > 0.0 {
        actor.learn_shape(
            x,
            basis_a,
            &sv.a[..na],
            &sv.err_a[..na],
            p.eta_c * p.dt,
            p.eta_m * p.dt,
        );
    }
}

/// Phase 6: Allocation tests at x_k; the units are added by [`apply_allocations`].
fn allocation_requests(lay: &Layout, p: &Params, l: &mut LearnerMut, sv: &StepVars) {
    let (d, na) = (lay.dim, lay.n_act);
    let pair = sv.pair;
    let x = &sv.x[..d];
    if !p.grid.get() && allocation_wanted(sv.delta.abs(), sv.max_c, p.e_max, p.a_min) {
        // Departure: the target uses the discrete TD error Δt·δ (the error of the equivalent
        // discrete TD, docs/model.md §4.1), not δ itself. With the continuous δ = ΔV/Δt + ..., a unit
        // set to V + δ next to its neighbours makes the next δ about 1/Δt times larger, and
        // the next unit larger still: on the pendulum the weights grew to 1e29 within 60
        // trials. V + Δt δ = r Δt + (1 − Δt/τ) V(x_{k+1}) is the one-step TD target.
        let w = if p.zero_new_weight.get() {
            0.0
        } else {
            sv.v + p.dt * sv.delta
        };
        request(lay, l.state, l.ctr, 2 * pair, x, &[w]);
    }
    let err_norm = sv.err_a[..na].iter().map(|e| e * e).sum::<f32>().sqrt();
    if !p.grid.get() && allocation_wanted(err_norm, sv.max_a, p.e_max, p.a_min) {
        let mut w = [0.0f32; MAX_ACT];
        if !p.zero_new_weight.get() {
            // Same departure as the critic's: A + Δt δ n.
            for j in 0..na {
                w[j] = sv.a[j] + p.dt * sv.err_a[j];
            }
        }
        request(lay, l.state, l.ctr, 2 * pair + 1, x, &w[..na]);
    }
}

/// Phase 7: Trace and noise: e_{k+1} = (1 − Δt/κ) e_k + Δt b(x_{k+1}), or the next sub-task's pair
/// takes over (returned: the sub-task now active); n_{k+1}; the step counters.
fn trace_and_noise<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
    sv: &StepVars,
) -> Option<u32> {
    let kc = lay.critic.capacity;
    let subtask = sv.subtask;
    let mut subtask_reached = None;
    if sv.tr.end == StepEnd::SubtaskDone && subtask + 1 < lay.n_subtasks {
        // The next pair takes over from x_{k+1}; the noise process is kept (docs/model.md §11).
        l.ctr.subtask += 1;
        l.ctr.best_subtask = l.ctr.best_subtask.max(l.ctr.subtask);
        let next = task.pair_of(&l.state[..lay.plant_len], subtask + 1);
        let x_next = &sv.x_next[..lay.dim];
        seed_units(lay, p, l, next, x_next);
        start_trace(lay, p, l, next, x_next);
        subtask_reached = Some(l.ctr.subtask);
    } else {
        let (_, t0, _) = lay.pair_offsets(sv.pair);
        let decay = 1.0 - p.dt / p.kappa;
        let count = l.ctr.units[2 * sv.pair] as usize;
        crate::gsbf::trace_step(
            &mut l.nets[t0..t0 + count],
            &l.scratch[kc..kc + count],
            decay,
            p.dt,
        );
    }
    l.ctr.step += 1;
    l.ctr.total_steps += 1;
    let k1 = l.ctr.step;
    let no = lay.noise_offset();
    for j in 0..lay.n_act {
        let xi = rng::normal(
            l.ctr.seed,
            l.ctr.trial,
            k1,
            rng::stream::ACTOR_NOISE + j as u32,
        );
        l.state[no + j] = noise_next(sv.noise[j], p.noise_a, xi);
    }
    subtask_reached
}

/// Trial end: how the step ended the trial, if it did (with self-imitation after a success,
/// and the run's counters); then b(x_{k+1}) is left for the next step when it will be the
/// next critic basis: same trial, same pair, centres and widths unchanged by learning.
fn trial_end(
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
    sv: &StepVars,
    subtask_reached: Option<u32>,
) -> Option<(TrialEnd, bool)> {
    let success = l.ctr.trial_success != 0;
    let how = match sv.tr.end {
        StepEnd::Failed => Some(TrialEnd::Failed),
        StepEnd::Timeout => Some(TrialEnd::Timeout),
        // A last sub-task that reports completion ends the trial like a timeout.
        StepEnd::SubtaskDone if subtask_reached.is_none() => Some(TrialEnd::Timeout),
        _ if success && p.stop_at_success.get() => Some(TrialEnd::Succeeded),
        _ => None,
    };
    if how.is_some() {
        if success && p.imitate > 0.0 {
            imitate(lay, p, l);
        }
        end_trial(p, l, success);
    }
    // (Not for the separable grid path, whose output sums in another order.)
    let cache = &mut l.scratch[lay.cache_offset()..lay.scratch_len()];
    if let (Some(max_next), None, None) = (sv.max_next, how, subtask_reached) {
        if p.eta_c == 0.0 && p.eta_m == 0.0 && !p.separable.get() {
            let d = lay.dim;
            cache[0] = f32::from_bits(l.ctr.total_steps.wrapping_add(1));
            cache[1] = f32::from_bits(sv.pair as u32);
            cache[2] = f32::from_bits(l.ctr.units[2 * sv.pair]);
            cache[3] = max_next;
            cache[4..4 + d].copy_from_slice(&sv.x_next[..d]);
        }
    }
    how.map(|h| (h, success))
}

/// max_k a_k(x) of the critic basis the last step left in the scratch, if it is the basis of
/// pair `pair` with `count` units at exactly `x`, left by the step just before this one.
fn cached_basis(
    cache: &[f32],
    total_steps: u32,
    pair: usize,
    count: usize,
    x: &[f32],
) -> Option<f32> {
    let fresh = cache[0].to_bits() == total_steps.wrapping_add(1)
        && cache[1].to_bits() == pair as u32
        && cache[2].to_bits() == count as u32
        && x.iter()
            .zip(&cache[4..4 + x.len()])
            .all(|(a, b)| a.to_bits() == b.to_bits());
    fresh.then_some(cache[3])
}

/// Self-imitation ([`Hyper::imitate`]): move each actor towards the commands the trial just
/// ended executed at its recorded states, `imitate_epochs` LMS passes in step order.
fn imitate(lay: &Layout, p: &Params, l: &mut LearnerMut) {
    let (d, na) = (lay.dim, lay.n_act);
    let steps = (l.ctr.step as usize).min(lay.traj_steps);
    let ka = lay.actor.capacity;
    let (head, traj) = l.scratch.split_at_mut(lay.traj_offset());
    let basis = &mut head[2 * lay.critic.capacity..2 * lay.critic.capacity + ka];
    for _ in 0..p.imitate_epochs {
        for k in 0..steps {
            let rec = &traj[k * lay.traj_words()..(k + 1) * lay.traj_words()];
            let pair = rec[d + na].to_bits() as usize;
            let (_, _, a0) = lay.pair_offsets(pair);
            let mut y = [0.0f32; MAX_ACT];
            let view = lay.actor.view(&l.nets[a0..], l.ctr.units[2 * pair + 1]);
            eval(p, &view, &rec[..d], basis, &mut y[..na]);
            let mut err = [0.0f32; MAX_ACT];
            for j in 0..na {
                err[j] = rec[d + j] - y[j];
            }
            let mut actor = lay
                .actor
                .view_mut(&mut l.nets[a0..], &mut l.ctr.units[2 * pair + 1]);
            actor.lms(basis, &err[..na], p.imitate);
        }
    }
}

fn end_trial(p: &Params, l: &mut LearnerMut, success: bool) {
    let c = &mut *l.ctr;
    c.trial += 1;
    c.trial_started = 0;
    if success {
        c.successes += 1;
        c.consecutive += 1;
        if c.first_success == 0 {
            c.first_success = c.trial;
        }
        if c.consecutive == 3 && c.first_three == 0 {
            c.first_three = c.trial;
        }
    } else {
        c.consecutive = 0;
    }
    if success && p.stop_at_success.get() {
        c.status = status::SUCCEEDED;
    } else if c.trial >= p.trials {
        c.status = if c.first_success > 0 {
            status::SUCCEEDED
        } else {
            status::BUDGET
        };
    }
}

/// The scheduler's part (DESIGN "Chunks"): add the units requested since the last call, after
/// the weight updates. A request refused at capacity is counted in `refused`.
pub fn apply_allocations(lay: &Layout, p: &Params, l: &mut LearnerMut) {
    for net in 0..2 * lay.n_pairs {
        if l.ctr.request[net] == 0 {
            continue;
        }
        l.ctr.request[net] = 0;
        let pair = net / 2;
        let (c0, t0, a0) = lay.pair_offsets(pair);
        let (shape, off, k_max) = if net % 2 == 0 {
            (lay.critic, c0, p.k_max_critic)
        } else {
            (lay.actor, a0, p.k_max_actor)
        };
        if l.ctr.units[net] >= k_max {
            l.ctr.refused[net] += 1;
            continue;
        }
        let k = l.ctr.units[net] as usize;
        let ro = lay.req_offset(net);
        let (x, w) = l.state[ro..ro + lay.dim + shape.n_out].split_at(lay.dim);
        let mut g = shape.view_mut(&mut l.nets[off..], &mut l.ctr.units[net]);
        if g.add_unit(x, &p.mu[..lay.dim], w) {
            if net % 2 == 0 {
                // The new unit's trace starts at 0 (docs/model.md §11).
                l.nets[t0 + k] = 0.0;
            }
        } else {
            l.ctr.refused[net] += 1;
        }
    }
}

/// Read-only access to one network of a learner, e.g. for tests and reports.
pub fn network<'a>(
    lay: &Layout,
    nets: &'a [f32],
    ctr: &Counters,
    pair: usize,
    actor: bool,
) -> crate::gsbf::GsbfView<'a> {
    let (c0, _, a0) = lay.pair_offsets(pair);
    if actor {
        lay.actor.view(&nets[a0..], ctr.units[2 * pair + 1])
    } else {
        lay.critic.view(&nets[c0..], ctr.units[2 * pair])
    }
}

/// The critic trace of pair p (capacity entries).
pub fn trace<'a>(lay: &Layout, nets: &'a [f32], pair: usize) -> &'a [f32] {
    let (_, t0, _) = lay.pair_offsets(pair);
    &nets[t0..t0 + lay.critic.capacity]
}
