//! How many control steps one GPU dispatch may take on a software adapter.
//!
//! Mesa's llvmpipe (lavapipe) ends every loop of a shader invocation once the invocation has
//! taken 65,535 loop back-edges in all (`LP_MAX_TGSI_LOOP_ITERATIONS`, shared by every loop of
//! the shader and by the eight invocations of one SIMD batch), silently: the rest of the
//! dispatch runs with its loops cut short, so networks are half evaluated and steps are lost.
//! A learner step walks its networks unit by unit, so a dispatch of many steps over grown
//! networks passes that count. On a software adapter the backend therefore bounds the
//! back-edges of a dispatch from the current unit counts and takes as many steps as fit in
//! [`BUDGET`]; the kernel's canary (`shaders/step.wgsl`) reports a dispatch that was cut short
//! all the same, and the backend stops with a message instead of returning wrong results.
//!
//! The bounds were measured on lavapipe (Mesa 22.3, 8-wide AVX2 batches): a step costs about
//! 250 back-edges plus 37 per unit of the larger network; the constants below keep a margin
//! over both, and `tests/gpu_dispatch.rs` checks that results do not depend on the dispatch
//! size at grown networks.

use crate::learner::{Counters, Layout, Params};

/// Steps of one submission on a software adapter, tried in this order: its dispatches are
/// sized for the units the networks may have grown to by its end, so a shorter part leaves
/// room where a longer one would not.
pub const PARTS: [u32; 6] = [50, 24, 12, 6, 3, 1];
/// llvmpipe's loop limit per invocation and dispatch.
pub const LIMIT: u64 = 65_535;
/// What a dispatch may spend of [`LIMIT`].
pub const BUDGET: u64 = 56_000;
/// Back-edges of one step that do not depend on the networks (plant, task, noise, events).
const STEP_FIXED: u64 = 400;
/// Invocations of one SIMD batch (llvmpipe with AVX2: 8 × 32 bits).
const BATCH: u64 = 8;
/// Fewest control steps of a trial assumed by the bound (a fall from the seated start takes
/// more than 20).
const MIN_TRIAL: u64 = 16;

/// Back-edges of the per-unit loops, counted from the kernel's loops (`shaders/gsbf.wgsl`,
/// `shaders/learner.wgsl`) with a tenth added: an evaluation walks a unit's inputs (d + 1),
/// its exponential (1) and its outputs (1 + n); an LMS update 1 + n; the trace 1.
struct PerUnit {
    /// One step: critic at x_k and x_{k+1}, actor at x_k, both LMS updates, the trace; with
    /// centre and width learning, both networks' shape updates.
    step: u64,
    /// A trial start: every pair's trace cleared, the critic evaluated, its trace set.
    start: u64,
    /// One imitation pass over one recorded step: the actor evaluated and updated.
    imitate: u64,
}

impl PerUnit {
    fn new(lay: &Layout, shape: bool) -> PerUnit {
        let (d, n) = (lay.dim as u64, lay.n_act as u64);
        let eval = |outs: u64| d + 3 + outs;
        let step =
            2 * eval(1) + eval(n) + 2 + (1 + n) + 1 + if shape { (d + 2) + (d + 1 + n) } else { 0 };
        let start = lay.n_pairs as u64 + eval(1) + 1;
        let imitate = eval(n) + 1 + n;
        let margin = |x: u64| x + x.div_ceil(10);
        PerUnit {
            step: margin(step),
            start: margin(start),
            imitate: margin(imitate),
        }
    }
}

/// The most steps (≥ 1) of a dispatch whose loop count stays within [`BUDGET`], at most
/// `want`, for learners with these counters and parameters, when each invocation walks every
/// `lanes`-th unit, in a submission of at most `steps` steps per learner (all its dispatches
/// take the same count). Units grow by at most one per network and step over the submission.
/// `None` when even one step may pass the budget (e.g. self-imitation over a long trial
/// record).
pub fn steps_within(
    lay: &Layout,
    params: &[Params],
    counters: &[Counters],
    lanes: u32,
    want: u32,
    steps: u32,
) -> Option<u32> {
    let lanes = lanes.max(1) as u64;
    let cap = lay.critic.capacity.max(lay.actor.capacity) as u64;
    let units = counters
        .iter()
        .flat_map(|c| c.units.iter().copied())
        .max()
        .unwrap_or(0) as u64;
    let shape = params.iter().any(|p| p.eta_c > 0.0 || p.eta_m > 0.0);
    let epochs = params
        .iter()
        .filter(|p| p.imitate > 0.0)
        .map(|p| p.imitate_epochs as u64)
        .max()
        .unwrap_or(0);
    let per = PerUnit::new(lay, shape);
    let u = (units + steps as u64).min(cap).div_ceil(lanes);
    // The invocations of one SIMD batch take a step's branches and loops together (a loop
    // runs as long as its longest lane), so a step costs the batch at most one trial start
    // whichever of its learners start; a learner starts at most once per MIN_TRIAL steps.
    let learners = if lanes == 1 { BATCH } else { 1 };
    let cost = |n: u64| -> u64 {
        let starts = n.min(learners * (1 + n / MIN_TRIAL));
        // A dispatch ends after a trial end that imitated (`shaders/step.wgsl`): one
        // imitation of the whole record per learner and dispatch at most.
        let imitations = n.min(learners);
        n * (STEP_FIXED + per.step * u)
            + starts * (STEP_FIXED + per.start * u)
            + imitations * epochs * lay.traj_steps as u64 * (per.imitate * u + 16)
    };
    if cost(1) > BUDGET {
        return None;
    }
    let mut n = 1u64;
    while n < want as u64 && cost(n + 1) <= BUDGET {
        n += 1;
    }
    Some(n as u32)
}

/// Why a population cannot run on `adapter` at all.
pub fn too_long(adapter: &str) -> String {
    format!(
        "one control step of this population may take more than {LIMIT} loop iterations, the \
         most {adapter} runs in one invocation before it cuts every loop short (self-imitation \
         over a long trial record does this); use --backend cpu"
    )
}

/// What the kernel's canary reported.
pub fn cut_short(adapter: &str) -> String {
    format!(
        "{adapter} cut a dispatch's loops short (its limit of {LIMIT} loop iterations per \
         invocation was reached although the step bound allowed the dispatch): the results \
         would be wrong, so the run stops; use --backend cpu"
    )
}
