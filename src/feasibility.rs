//! Feasibility of the rise (docs/model.md §3.7): can the plant stand up from the seated start at all?
//!
//! Two controller families drive the servo set-points (θd1, θd2) at the control step Δt:
//! - **open loop**: a schedule of set-point keyframes (step or linear interpolation), the last
//!   one held to the end of the trial;
//! - **feedback**: the same keyframes plus a scripted feedback rule. From keyframe
//!   `feedback.from_keyframe` on, and only once the hip has lifted off (docs/model.md §3.6), each joint's
//!   set-point adds `k_d·d + k_dd·ḋ + k_p·θp + k_dp·θ̇p` (d = CoM offset from the foot centre,
//!   θp = shank pitch, docs/model.md §3.1).
//!
//! Set-points are clipped to a command range, by default the actor's range of docs/model.md §4.2
//! (hip m ± h = 65° ± 95°, knee −75° ± 80°), so a controller found here is one the learner's
//! actor could output.
//!
//! The search is the cross-entropy method over the controller's parameter vector (diagonal
//! Gaussian, elite refit with smoothing), seeded through `rand`, with each generation evaluated
//! in parallel by rayon. Every evaluation is one 10-s trial of the f32 plant from a fixed start
//! state; a trial ends at the first failure contact (docs/model.md §3.6).
//!
//! Success ("stood", docs/model.md §3.6 Exp. 1): no failure bit in the 10-s trial and head height
//! ≥ 0.9 l at every control step of the final 1 s.

use crate::robot::{self, batch, Plant, RobotParams, RobotState, Switches};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

const DEG: f64 = std::f64::consts::PI / 180.0;

/// Trial length (s), docs/model.md §3.6.
pub(crate) const TRIAL_TIME: f64 = 10.0;
/// Control step Δt (s), docs/model.md §9.
pub const DT_CONTROL: f64 = 0.01;
/// Hip height (fraction of shank + thigh) above which the hip counts as lifted in the score.
const LIFTED_HIP: f64 = 0.25;
/// CoM offset behind the foot centre (m) that counts as over the sole in the score.
const OVER_FOOT: f64 = 0.05;
/// The final window in which the head must stay above 0.9 l (s), docs/model.md §3.6.
pub(crate) const FINAL_WINDOW: f64 = 1.0;

/// One set-point keyframe: held (or interpolated towards the next) for `duration` seconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// How long this keyframe lasts (s); the last keyframe lasts to the end of the trial.
    pub duration: f64,
    /// Hip set-point θd1 (rad).
    pub hip: f64,
    /// Knee set-point θd2 (rad).
    pub knee: f64,
}

/// Gains of the scripted feedback rule, per joint, on (d, ḋ, θp, θ̇p), in rad/m, rad/(m/s),
/// rad/rad and rad/(rad/s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Feedback {
    /// Added to the hip set-point.
    pub hip: [f64; 4],
    /// Added to the knee set-point.
    pub knee: [f64; 4],
    /// The rule acts from this keyframe on (and only once the hip has lifted off) ...
    pub from_keyframe: usize,
    /// ... up to, not including, this keyframe (none: to the end).
    #[serde(default)]
    pub to_keyframe: Option<usize>,
}

/// Range the set-points are clipped to (rad), per joint `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CommandRange {
    pub hip: [f64; 2],
    pub knee: [f64; 2],
}

impl CommandRange {
    /// The first choice of the actor's output range: hip 65° ± 95°, knee −75° ± 80°.
    pub fn actor_default() -> Self {
        CommandRange {
            hip: [-30.0 * DEG, 160.0 * DEG],
            knee: [-155.0 * DEG, 5.0 * DEG],
        }
    }
}

/// A scripted controller: keyframes, optional feedback, command range. Serialisable, so a
/// winning controller is kept as a fixture and replayed by [`replay`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Controller {
    pub keyframes: Vec<Keyframe>,
    /// Linear interpolation between keyframes (else step changes).
    pub interpolate: bool,
    pub feedback: Option<Feedback>,
    pub range: CommandRange,
    /// Longest airborne spell (s, no contact point touching) a trial with this controller may
    /// have; a longer one counts as a failure at the step it exceeds the limit. None: no limit.
    /// The search's `--max-flight`, kept with the controller so that a replay applies it too.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_flight: Option<f64>,
}

/// The airborne spells of one trial, against [`Controller::max_flight`]: the same rule for
/// [`replay`] and [`trace`].
struct Flight {
    /// Airborne control steps allowed in one spell.
    limit: usize,
    /// Control steps of the current spell.
    now: usize,
    /// Longest spell so far (control steps).
    longest: usize,
}

impl Flight {
    fn new(ctrl: &Controller) -> Self {
        Flight {
            limit: ctrl
                .max_flight
                .map_or(usize::MAX, |s| (s / DT_CONTROL).round() as usize),
            now: 0,
            longest: 0,
        }
    }

    /// Count one control step with contact bits `touching`; true when the spell has just
    /// passed the limit (a failure).
    fn exceeded_after(&mut self, touching: u32) -> bool {
        self.now = if touching == 0 { self.now + 1 } else { 0 };
        self.longest = self.longest.max(self.now);
        self.now > self.limit
    }
}

impl Controller {
    /// Index of the active keyframe at time t and the interpolation weight towards the next.
    fn phase(&self, t: f64) -> (usize, f64) {
        let mut t0 = 0.0;
        let n = self.keyframes.len();
        for (i, k) in self.keyframes.iter().enumerate() {
            if i + 1 == n || t < t0 + k.duration {
                let w = if i + 1 < n && k.duration > 0.0 {
                    ((t - t0) / k.duration).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                return (i, w);
            }
            t0 += k.duration;
        }
        (n.saturating_sub(1), 0.0)
    }

    /// Set-points (θd1, θd2) at time t given the observation and the hip lift-off flag.
    pub(crate) fn target(&self, t: f64, o: &batch::Observation, hip_lifted: bool) -> [f32; 2] {
        let (i, w) = self.phase(t);
        let k = self.keyframes[i];
        let (mut hip, mut knee) = (k.hip, k.knee);
        if self.interpolate && i + 1 < self.keyframes.len() {
            let nx = self.keyframes[i + 1];
            hip += w * (nx.hip - k.hip);
            knee += w * (nx.knee - k.knee);
        }
        if let Some(fb) = &self.feedback {
            let active = i >= fb.from_keyframe && fb.to_keyframe.map(|e| i < e).unwrap_or(true);
            if hip_lifted && active {
                let x = [
                    o.com_offset as f64,
                    o.com_offset_rate as f64,
                    o.pitch as f64,
                    o.dpitch as f64,
                ];
                hip += (0..4).map(|j| fb.hip[j] * x[j]).sum::<f64>();
                knee += (0..4).map(|j| fb.knee[j] * x[j]).sum::<f64>();
            }
        }
        [
            hip.clamp(self.range.hip[0], self.range.hip[1]) as f32,
            knee.clamp(self.range.knee[0], self.range.knee[1]) as f32,
        ]
    }

    /// The same controller with every keyframe set-point shifted by (hip, knee) rad.
    pub(crate) fn shifted(&self, hip: f64, knee: f64) -> Controller {
        let mut c = self.clone();
        for k in &mut c.keyframes {
            k.hip += hip;
            k.knee += knee;
        }
        c
    }
}

/// What one trial did.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// No failure and head ≥ 0.9 l over the final 1 s of the 10-s trial.
    pub stood: bool,
    /// Failure bits (batch::HEAD, batch::HIP, batch::KNEE) at the end of the trial; u32::MAX
    /// for a trial that failed with none (a non-finite state, or a flight longer than
    /// [`Controller::max_flight`]).
    pub failure: u32,
    /// Time of the first failure (s), if any.
    pub fall_time: Option<f64>,
    /// Lowest head height over the final 1 s (m); 0 if the trial failed before it.
    pub min_head_final: f64,
    /// Highest hip height reached (m).
    pub max_hip: f64,
    /// Longest spell with no point of the robot on the ground (s), up to the end or the
    /// failure: a rise that hops has one of tenths of a second.
    #[serde(default)]
    pub longest_flight: f64,
    /// Search score, the sum of: the mean over the trial of (head − l/3)/(0.9 l − l/3) clipped
    /// to [0, 1] (0 after a fall); the fraction of the trial with the hip above
    /// 0.25·(shank + thigh) before any fall; 0.5·min(highest hip / (shank + thigh), 1.2);
    /// the best simultaneous progress, with the foot on the ground, of the CoM towards the heel
    /// (d from its start value to −0.05 m), of the hip towards 0.25·(shank + thigh) and of |ḋ|
    /// towards 0 (from 1 m/s), in [0, 1]; and 1 if stood. The lifted fraction also needs the
    /// foot on the ground.
    /// Sitting still scores ≈ 0; standing from t ≈ 1 s scores ≈ 4.3.
    pub score: f64,
}

impl Outcome {
    /// The outcome in words and units, for the command line: whether it stood, how the trial
    /// ended, the highest hip, the lowest head over the final second, the longest airborne
    /// spell and the search score.
    pub fn describe(&self) -> String {
        let ended = match (self.failure, self.fall_time) {
            (0, _) => "no fall".to_string(),
            (bits, t) => {
                let what = if bits == u32::MAX {
                    "a non-finite state or a flight over the limit".to_string()
                } else {
                    let mut parts = Vec::new();
                    for (bit, name) in [
                        (crate::robot::batch::HEAD, "head"),
                        (crate::robot::batch::HIP, "hip"),
                        (crate::robot::batch::KNEE, "knee"),
                    ] {
                        if bits & bit != 0 {
                            parts.push(name);
                        }
                    }
                    format!("{} contact", parts.join(" and "))
                };
                match t {
                    Some(t) => format!("fell at {t:.2} s ({what})"),
                    None => format!("failed ({what})"),
                }
            }
        };
        format!(
            "stood: {}; {ended}; highest hip {:.2} m; lowest head over the final 1 s {:.2} m; \
             longest airborne spell {:.2} s; score {:.3}",
            if self.stood { "yes" } else { "no" },
            self.max_hip,
            self.min_head_final,
            self.longest_flight,
            self.score
        )
    }
}

/// Which start state a search begins from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Start {
    /// x(0) of docs/model.md §3.5: the seated pose, settled.
    Seated,
    /// The balanced crouch, the first choice of sub-goal 1, (120°, −120°, 30°), hip lifted, placed on
    /// the floor at rest with no settle.
    Crouch,
}

/// The start state of a search.
pub fn start_state(p: &RobotParams, pl: &Plant, start: Start) -> RobotState {
    match start {
        Start::Seated => robot::initial_state(p, pl),
        Start::Crouch => {
            let mut st = robot::place(
                pl,
                (120.0 * DEG) as f32,
                (-120.0 * DEG) as f32,
                (30.0 * DEG) as f32,
                0.0,
            );
            st.clear_trial_flags();
            st
        }
    }
}

/// Run one 10-s trial of `ctrl` from `start` and report what happened.
pub fn replay(pl: &Plant, start: &RobotState, ctrl: &Controller) -> Outcome {
    let standing = 0.9 * (pl.len_s + pl.len_h + pl.len_t) as f64;
    let leg = (pl.len_s + pl.len_h) as f64;
    let n_sub = robot::substeps_per_control(DT_CONTROL, pl.dt_sim as f64);
    let steps = (TRIAL_TIME / DT_CONTROL).round() as usize;
    let final_from = steps - (FINAL_WINDOW / DT_CONTROL).round() as usize;
    let mut st = *start;
    let h0 = (pl.len_s + pl.len_h + pl.len_t) as f64 / 3.0;
    let mut sum_h = 0.0;
    let mut lifted = 0usize;
    let d0 = (batch::observe(pl, &st).com_offset as f64).min(-OVER_FOOT - 1e-3);
    let mut progress = 0.0f64;
    let mut max_hip = batch::observe(pl, &st).hip_height as f64;
    let mut min_head_final = f64::INFINITY;
    let mut fall_time = None;
    let mut flight = Flight::new(ctrl);
    for k in 0..steps {
        let o = batch::observe(pl, &st);
        let target = ctrl.target(k as f64 * DT_CONTROL, &o, st.hip_lifted != 0);
        batch::advance(pl, &mut st, target, n_sub);
        let flew_too_long = flight.exceeded_after(st.touching);
        if st.failure != 0 || !st.is_finite() || flew_too_long {
            fall_time = Some((k + 1) as f64 * DT_CONTROL);
            break;
        }
        let o = batch::observe(pl, &st);
        sum_h += ((o.head_height as f64 - h0) / (standing - h0)).clamp(0.0, 1.0);
        let on_foot = st.touching & (batch::HEEL | batch::TOE) != 0;
        if on_foot && o.hip_height as f64 >= LIFTED_HIP * leg {
            lifted += 1;
        }
        let over = ((o.com_offset as f64 - d0) / (-OVER_FOOT - d0).max(1e-3)).clamp(0.0, 1.0);
        let up = (o.hip_height as f64 / (LIFTED_HIP * leg)).clamp(0.0, 1.0);
        let slow = (1.0 - (o.com_offset_rate as f64).abs()).clamp(0.0, 1.0);
        if on_foot {
            progress = progress.max(over.min(up).min(slow));
        }
        max_hip = max_hip.max(o.hip_height as f64);
        if k >= final_from {
            min_head_final = min_head_final.min(o.head_height as f64);
        }
    }
    let failed = fall_time.is_some();
    if failed || !min_head_final.is_finite() {
        min_head_final = 0.0;
    }
    let stood = !failed && min_head_final >= standing;
    let score = sum_h / steps as f64
        + lifted as f64 / steps as f64
        + 0.5 * (max_hip / leg).min(1.2)
        + progress
        + if stood { 1.0 } else { 0.0 };
    Outcome {
        stood,
        failure: if failed && st.failure == 0 {
            u32::MAX
        } else {
            st.failure
        },
        fall_time,
        min_head_final,
        max_hip,
        longest_flight: flight.longest as f64 * DT_CONTROL,
        score,
    }
}

/// One row of a replay trace: time, observation after the step, set-points used, contacts.
pub type TraceRow = (f64, batch::Observation, [f32; 2], u32);

/// Replay `ctrl` like [`replay`] and record every control step (to the first failure).
pub fn trace(pl: &Plant, start: &RobotState, ctrl: &Controller) -> Vec<TraceRow> {
    let n_sub = robot::substeps_per_control(DT_CONTROL, pl.dt_sim as f64);
    let steps = (TRIAL_TIME / DT_CONTROL).round() as usize;
    let mut st = *start;
    let mut rows = Vec::with_capacity(steps);
    let mut flight = Flight::new(ctrl);
    for k in 0..steps {
        let o = batch::observe(pl, &st);
        let target = ctrl.target(k as f64 * DT_CONTROL, &o, st.hip_lifted != 0);
        batch::advance(pl, &mut st, target, n_sub);
        let flew_too_long = flight.exceeded_after(st.touching);
        rows.push((
            (k + 1) as f64 * DT_CONTROL,
            batch::observe(pl, &st),
            target,
            st.touching,
        ));
        if st.failure != 0 || !st.is_finite() || flew_too_long {
            break;
        }
    }
    rows
}

/// Replay `ctrl`, and when `shift` > 0 also its four ±`shift` set-point shifts, and from each
/// of `others` (perturbed start states): the nominal outcome with the mean score, standing
/// only if every replay stood.
pub(crate) fn evaluate(
    pl: &Plant,
    start: &RobotState,
    others: &[RobotState],
    ctrl: &Controller,
    shift: f64,
) -> Outcome {
    let mut o = replay(pl, start, ctrl);
    let (mut total, mut n) = (o.score, 1.0);
    if shift > 0.0 {
        for (a, b) in [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)] {
            let r = replay(pl, start, &ctrl.shifted(a * shift, b * shift));
            total += r.score;
            n += 1.0;
            o.stood &= r.stood;
        }
    }
    for st in others {
        let r = replay(pl, st, ctrl);
        total += r.score;
        n += 1.0;
        o.stood &= r.stood;
    }
    o.score = total / n;
    o
}

/// Controller family of a search.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// Set-point keyframes only.
    OpenLoop,
    /// Keyframes plus the feedback rule on (d, ḋ, θp, θ̇p).
    Feedback,
}

/// What a search explores: the family, the number of keyframes, and the command range.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchSpace {
    pub family: Family,
    pub keyframes: usize,
    pub interpolate: bool,
    pub range: CommandRange,
    /// Feedback acts from this keyframe on ...
    pub feedback_from: usize,
    /// ... up to, not including, this one (none: to the end).
    pub feedback_to: Option<usize>,
    /// The longest airborne spell a candidate may have (s; none: no limit), see
    /// [`Controller::max_flight`].
    pub max_flight: Option<f64>,
}

/// Lower/upper bound, initial mean and initial spread of each searched parameter.
struct Dim {
    lo: f64,
    hi: f64,
    mean: f64,
    std: f64,
}

impl SearchSpace {
    fn dims(&self) -> Vec<Dim> {
        let r = &self.range;
        let mut v = Vec::new();
        let n = self.keyframes;
        for i in 0..n {
            // Initial guess: swing the trunk forward and fold the knee, then extend.
            let f = i as f64 / (n.max(2) - 1) as f64;
            let hip0 = (1.0 - f) * r.hip[1].min(150.0 * DEG) + f * 0.0;
            let knee0 = (1.0 - f) * r.knee[0].max(-150.0 * DEG) + f * 0.0;
            v.push(Dim {
                lo: 0.02,
                hi: 3.0,
                mean: 0.4,
                std: 0.3,
            });
            v.push(Dim {
                lo: r.hip[0],
                hi: r.hip[1],
                mean: hip0,
                std: 50.0 * DEG,
            });
            v.push(Dim {
                lo: r.knee[0],
                hi: r.knee[1],
                mean: knee0,
                std: 50.0 * DEG,
            });
        }
        if self.family == Family::Feedback {
            // Gains on d (rad/m), ḋ (rad/(m/s)), θp, θ̇p for hip then knee.
            for _ in 0..2 {
                for (lim, s) in [(20.0, 4.0), (5.0, 1.0), (5.0, 1.0), (1.0, 0.3)] {
                    v.push(Dim {
                        lo: -lim,
                        hi: lim,
                        mean: 0.0,
                        std: s,
                    });
                }
            }
        }
        v
    }

    /// The parameter vector of a controller (inverse of [`SearchSpace::controller`]); missing
    /// keyframes repeat the last one, missing gains are 0.
    pub(crate) fn params(&self, c: &Controller) -> Vec<f64> {
        let mut x = Vec::new();
        for i in 0..self.keyframes {
            let k = c.keyframes[i.min(c.keyframes.len() - 1)];
            x.extend([k.duration, k.hip, k.knee]);
        }
        if self.family == Family::Feedback {
            let fb = c.feedback.unwrap_or(Feedback {
                hip: [0.0; 4],
                knee: [0.0; 4],
                from_keyframe: self.feedback_from,
                to_keyframe: self.feedback_to,
            });
            x.extend(fb.hip);
            x.extend(fb.knee);
        }
        x
    }

    /// The controller of a parameter vector.
    pub(crate) fn controller(&self, x: &[f64]) -> Controller {
        let n = self.keyframes;
        let keyframes = (0..n)
            .map(|i| Keyframe {
                duration: x[3 * i],
                hip: x[3 * i + 1],
                knee: x[3 * i + 2],
            })
            .collect();
        let feedback = (self.family == Family::Feedback).then(|| {
            let g = &x[3 * n..3 * n + 8];
            Feedback {
                hip: [g[0], g[1], g[2], g[3]],
                knee: [g[4], g[5], g[6], g[7]],
                from_keyframe: self.feedback_from,
                to_keyframe: self.feedback_to,
            }
        });
        Controller {
            keyframes,
            interpolate: self.interpolate,
            feedback,
            range: self.range,
            max_flight: self.max_flight,
        }
    }
}

/// Settings of the cross-entropy search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchConfig {
    pub evals: usize,
    pub population: usize,
    pub elite: usize,
    pub seed: u64,
    /// Smoothing of the mean/std refit (1 = replace).
    pub smoothing: f64,
    /// Start the search around this controller (same space) with every initial spread scaled by
    /// `init_spread`, instead of the built-in initial guess.
    pub init: Option<Controller>,
    pub init_spread: f64,
    /// Lower bound on each spread, as a fraction of the parameter's range.
    pub min_std_frac: f64,
    /// When > 0, each candidate is also replayed with all keyframe set-points shifted by
    /// ±`robust_shift` rad (4 sign combinations); its score is the mean of the 5 scores and it
    /// stands only if all 5 stand.
    pub robust_shift: f64,
    /// Start states each candidate is also replayed from (`perturbed_starts`): a search for a
    /// rise that holds from perturbed starts, as the learners' evaluation asks.
    #[serde(skip)]
    pub robust_starts: Vec<RobotState>,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            evals: 4000,
            population: 80,
            elite: 10,
            seed: 0,
            smoothing: 0.7,
            min_std_frac: 0.01,
            robust_shift: 0.0,
            robust_starts: Vec::new(),
            init: None,
            init_spread: 0.3,
        }
    }
}

/// Result of a search.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SearchResult {
    pub best: Controller,
    pub outcome: Outcome,
    pub evals: usize,
    /// Evaluations used when the first standing controller was found.
    pub first_stood_at: Option<usize>,
}

/// Standard normal draw (Box–Muller).
fn gauss(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Cross-entropy search; `progress` is called after each generation with
/// (evaluations so far, best outcome so far, generation best score).
pub fn search(
    pl: &Plant,
    start: &RobotState,
    space: &SearchSpace,
    cfg: &SearchConfig,
    mut progress: impl FnMut(usize, &Outcome, f64),
) -> SearchResult {
    // Knee contact ends a search trial (docs/model.md §3.6 optional rule), so that kneeling never
    // scores; a controller that stands without it stands under either rule.
    let mut strict = *pl;
    strict.flags |= batch::FLAG_FAIL_ON_KNEE;
    let pl = &strict;
    let dims = space.dims();
    let mut mean: Vec<f64> = dims.iter().map(|d| d.mean).collect();
    let mut std: Vec<f64> = dims.iter().map(|d| d.std).collect();
    if let Some(c) = &cfg.init {
        let x = space.params(c);
        if x.len() == mean.len() {
            mean = x;
            std.iter_mut().for_each(|s| *s *= cfg.init_spread);
        }
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    let mut best: Option<(Vec<f64>, Outcome)> = None;
    let mut first_stood_at = None;
    let mut evals = 0;
    let pop = cfg.population.max(2);
    let elite = cfg.elite.clamp(1, pop);
    while evals < cfg.evals {
        let n = pop.min(cfg.evals - evals);
        let mut xs: Vec<Vec<f64>> = (0..n)
            .map(|_| {
                dims.iter()
                    .enumerate()
                    .map(|(j, d)| (mean[j] + std[j] * gauss(&mut rng)).clamp(d.lo, d.hi))
                    .collect()
            })
            .collect();
        // Keep the best so far in the generation (elitism).
        if let Some((bx, _)) = &best {
            xs[0] = bx.clone();
        }
        let outs: Vec<Outcome> = xs
            .par_iter()
            .map(|x| {
                let c = space.controller(x);
                evaluate(pl, start, &cfg.robust_starts, &c, cfg.robust_shift)
            })
            .collect();
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| outs[b].score.total_cmp(&outs[a].score));
        for (i, o) in outs.iter().enumerate() {
            if o.stood && first_stood_at.is_none() {
                first_stood_at = Some(evals + i + 1);
            }
        }
        evals += n;
        let top = order[0];
        let better = match &best {
            None => true,
            Some((_, o)) => outs[top].score > o.score,
        };
        if better {
            best = Some((xs[top].clone(), outs[top]));
        }
        let k = elite.min(n);
        for (j, d) in dims.iter().enumerate() {
            let m = order[..k].iter().map(|&i| xs[i][j]).sum::<f64>() / k as f64;
            let v = order[..k]
                .iter()
                .map(|&i| (xs[i][j] - m).powi(2))
                .sum::<f64>()
                / k as f64;
            let a = cfg.smoothing;
            mean[j] = a * m + (1.0 - a) * mean[j];
            std[j] = (a * v.sqrt() + (1.0 - a) * std[j]).max(cfg.min_std_frac * (d.hi - d.lo));
        }
        let (_, bo) = best.as_ref().expect("one generation ran");
        progress(evals, bo, outs[top].score);
    }
    let (bx, bo) = best.expect("at least one evaluation");
    SearchResult {
        best: space.controller(&bx),
        outcome: bo,
        evals,
        first_stood_at,
    }
}

/// `n` start states whose joint angles and pitch are perturbed by up to ±`shift` rad (uniform,
/// seeded), each placed and settled like the nominal start.
pub fn perturbed_starts(
    p: &RobotParams,
    start: Start,
    shift: f64,
    n: usize,
    seed: u64,
) -> Vec<RobotState> {
    if n == 0 {
        return Vec::new();
    }
    let pl = Plant::new(p, Switches::default());
    let st0 = start_state(p, &pl, start);
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let mut q = p.clone();
        let mut u = || (rng.random::<f64>() * 2.0 - 1.0) * shift;
        q.initial_hip += u();
        q.initial_knee += u();
        q.initial_pitch += u();
        let st = match start {
            Start::Seated => robot::initial_state(&q, &pl),
            Start::Crouch => {
                let base = batch::observe(&pl, &st0);
                let mut s = robot::place(
                    &pl,
                    base.theta1 + u() as f32,
                    base.theta2 + u() as f32,
                    base.pitch + u() as f32,
                    0.0,
                );
                s.clear_trial_flags();
                s
            }
        };
        out.push(st);
    }
    out
}

/// Margin of a controller: replays with every keyframe set-point shifted by ±`shift` rad
/// (the four sign combinations) and from `noisy` start states perturbed by up to ±`shift`
/// (`perturbed_starts`). Returns (stood count, total count).
pub fn margin(
    p: &RobotParams,
    start: Start,
    ctrl: &Controller,
    shift: f64,
    noisy: usize,
    seed: u64,
) -> (usize, usize) {
    let pl = Plant::new(p, Switches::default());
    let st0 = start_state(p, &pl, start);
    let mut runs: Vec<(Controller, RobotState)> =
        [(1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0)]
            .iter()
            .map(|&(a, b)| (ctrl.shifted(a * shift, b * shift), st0))
            .collect();
    for st in perturbed_starts(p, start, shift, noisy, seed) {
        runs.push((ctrl.clone(), st));
    }
    let stood = runs
        .par_iter()
        .filter(|(c, s)| replay(&pl, s, c).stood)
        .count();
    (stood, runs.len())
}

/// A controller kept as a file: the controller, the start it was searched from, the
/// `robot.FIELD=VALUE` overrides it was searched under (empty: the defaults), and the search's
/// record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Fixture {
    pub start: Start,
    pub overrides: Vec<String>,
    pub controller: Controller,
    pub outcome: Outcome,
    pub evals: usize,
    pub first_stood_at: Option<usize>,
}

/// Set one `RobotParams` field by its config name; `value` is in file units (radians, SI),
/// or degrees with a `deg` suffix.
pub fn set_param(p: &mut RobotParams, field: &str, value: &str) -> crate::Result<()> {
    crate::config::apply_robot_sets(p, &[format!("robot.{field}={value}")])
}
