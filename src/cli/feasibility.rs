//! `standup feasibility`: search for a controller that stands the robot up (docs/model.md §3.7).

use crate::feasibility::{self, CommandRange, Family, SearchConfig, SearchSpace, Start};
use crate::robot::{Plant, RobotParams, Switches};
use clap::Args;

/// Flags of `standup feasibility`. Angles on the command line are in degrees.
#[derive(Debug, Args)]
pub struct FeasibilityArgs {
    /// Start state: the settled seated x(0), or the balanced crouch (120°, −120°, 30°) with the
    /// hip lifted, placed at rest.
    #[arg(long, value_enum, default_value_t = Start::Seated)]
    pub start: Start,
    /// Controller family.
    #[arg(long, value_enum, default_value_t = Family::Feedback)]
    pub family: Family,
    /// Number of trial evaluations.
    #[arg(long, default_value_t = 4000)]
    pub evals: usize,
    /// Candidates per generation.
    #[arg(long, default_value_t = 80)]
    pub population: usize,
    /// Elite candidates refit per generation.
    #[arg(long, default_value_t = 10)]
    pub elite: usize,
    /// Seed of the search.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of set-point keyframes.
    #[arg(long, default_value_t = 4)]
    pub keyframes: usize,
    /// Interpolate linearly between keyframes (default: step changes).
    #[arg(long)]
    pub interpolate: bool,
    /// The feedback rule acts from this keyframe on.
    #[arg(long, default_value_t = 1)]
    pub feedback_from: usize,
    /// ... and stops at this keyframe (default: acts to the end).
    #[arg(long)]
    pub feedback_to: Option<usize>,
    /// Hip command range lo,hi (deg; default −30,160, the actor's first range: the learners'
    /// map now reaches about 293°, and a rise was found with -30,205).
    #[arg(long, value_parser = super::args::parse_list::<2>, allow_hyphen_values = true)]
    pub hip_range: Option<[f64; 2]>,
    /// Knee command range lo,hi (deg; default −155,5, the actor's first range; the learners'
    /// map now spans about −220° to 30°).
    #[arg(long, value_parser = super::args::parse_list::<2>, allow_hyphen_values = true)]
    pub knee_range: Option<[f64; 2]>,
    /// Override a robot parameter: `robot.FIELD=VALUE` (file units: rad, SI; or `VALUEdeg`).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Write the best controller and its outcome here (JSON).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
    /// Replay this controller file instead of searching.
    #[arg(long)]
    pub replay: Option<std::path::PathBuf>,
    /// Score each candidate over its nominal and ±DEG set-point shifts (0: nominal only).
    #[arg(long, default_value_t = 0.0)]
    pub robust_deg: f64,
    /// Also score each candidate from N start states perturbed by up to ±DEG (`--robust-deg`),
    /// drawn once per search from another stream than the margin's starts.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub robust_starts: usize,
    /// The margin printed for the best (or replayed) controller: the four set-point shifts of
    /// ±DEG, and starts perturbed by up to ±DEG.
    #[arg(long, value_name = "DEG", default_value_t = 2.0)]
    pub margin_deg: f64,
    /// ... from this many perturbed starts (besides the 4 set-point shifts).
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub margin_starts: usize,
    /// With --replay: write the trajectory here (CSV, radians and SI).
    #[arg(long)]
    pub trace: Option<std::path::PathBuf>,
    /// Start the search around the controller in this file (same --keyframes/--family).
    #[arg(long)]
    pub init: Option<std::path::PathBuf>,
    /// With --init: scale of the initial spreads.
    #[arg(long, default_value_t = 0.3)]
    pub init_spread: f64,
    /// Count an airborne spell longer than S seconds (no point of the robot on the ground)
    /// as a failure: a search for a rise that keeps contact, as in the paper's motion, rather
    /// than a hop. The limit is saved with the controller and applies to its replays.
    #[arg(long, value_name = "S", value_parser = super::args::parse_non_negative, allow_hyphen_values = true)]
    pub max_flight: Option<f64>,
    /// Print progress every N generations (0: none).
    #[arg(long, default_value_t = 5)]
    pub progress_every: usize,
}

/// Run `standup feasibility`.
pub fn run(a: &FeasibilityArgs) -> crate::Result<()> {
    let deg = std::f64::consts::PI / 180.0;
    let mut params = RobotParams::default();
    super::args::apply_sets(&mut params, &a.set)?;
    if a.keyframes == 0 {
        return Err(crate::Error::bad("--keyframes 0: need at least 1"));
    }
    if a.evals == 0 {
        return Err(crate::Error::bad("--evals 0: need at least 1"));
    }
    if a.population == 0 {
        return Err(crate::Error::bad("--population 0: need at least 1"));
    }
    for (flag, r) in [("--hip-range", a.hip_range), ("--knee-range", a.knee_range)] {
        if let Some([lo, hi]) = r {
            if lo >= hi {
                return Err(crate::Error::bad(format!(
                    "{flag} {lo},{hi}: need lo < hi (degrees)"
                )));
            }
        }
    }
    let (md, ms) = (a.margin_deg, a.margin_starts);
    if !(md.is_finite() && md >= 0.0) {
        return Err(crate::Error::bad(format!(
            "--margin-deg {md}: need a finite angle ≥ 0"
        )));
    }
    if a.robust_starts > 0 && a.robust_deg <= 0.0 {
        return Err(crate::Error::bad(format!(
            "--robust-starts {}: needs --robust-deg > 0 (the starts' perturbation)",
            a.robust_starts
        )));
    }
    let plant = Plant::new(&params, Switches::default());
    let start = feasibility::start_state(&params, &plant, a.start);
    if let Some(path) = &a.replay {
        let text = std::fs::read_to_string(path)
            .map_err(|e| crate::Error::bad(format!("--replay {}: {e}", path.display())))?;
        let f: feasibility::Fixture = serde_json::from_str(&text)
            .map_err(|e| crate::Error::bad(format!("--replay {}: {e}", path.display())))?;
        if a.set.is_empty() {
            super::args::apply_sets(&mut params, &f.overrides)?;
        }
        let plant = Plant::new(&params, Switches::default());
        let start = feasibility::start_state(&params, &plant, f.start);
        let o = feasibility::replay(&plant, &start, &f.controller);
        outln!("replay of {}: {}", path.display(), o.describe());
        let (ok, n) = feasibility::margin(&params, f.start, &f.controller, md * deg, ms, a.seed);
        outln!("margin (±{md}° set-points, ±{md}° start): {ok}/{n} stood");
        if let Some(tp) = &a.trace {
            let mut out = String::from(
                "t,theta1,theta2,pitch,dtheta1,dtheta2,dpitch,d,dd,head,hip,target1,target2,contacts\n",
            );
            for (t, o, g, c) in feasibility::trace(&plant, &start, &f.controller) {
                out += &format!(
                    "{t:.2},{:.4},{:.4},{:.4},{:.3},{:.3},{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{}\n",
                    o.theta1, o.theta2, o.pitch, o.dtheta1, o.dtheta2, o.dpitch, o.com_offset,
                    o.com_offset_rate, o.head_height, o.hip_height, g[0], g[1],
                    crate::robot::contact_letters(c)
                );
            }
            std::fs::write(tp, out)
                .map_err(|e| crate::Error::bad(format!("--trace {}: {e}", tp.display())))?;
        }
        return Ok(());
    }
    let mut range = CommandRange::actor_default();
    if let Some(r) = a.hip_range {
        range.hip = [r[0] * deg, r[1] * deg];
    }
    if let Some(r) = a.knee_range {
        range.knee = [r[0] * deg, r[1] * deg];
    }
    let space = SearchSpace {
        family: a.family,
        keyframes: a.keyframes,
        interpolate: a.interpolate,
        range,
        feedback_from: a.feedback_from,
        feedback_to: a.feedback_to,
        max_flight: a.max_flight,
    };
    let init = match &a.init {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| crate::Error::bad(format!("--init {}: {e}", path.display())))?;
            let f: feasibility::Fixture = serde_json::from_str(&text)
                .map_err(|e| crate::Error::bad(format!("--init {}: {e}", path.display())))?;
            Some(f.controller)
        }
        None => None,
    };
    let cfg = SearchConfig {
        init,
        init_spread: a.init_spread,
        evals: a.evals,
        population: a.population,
        elite: a.elite,
        seed: a.seed,
        robust_shift: a.robust_deg * deg,
        robust_starts: feasibility::perturbed_starts(
            &params,
            a.start,
            a.robust_deg * deg,
            a.robust_starts,
            a.seed ^ 0x5eed_0f57_a475,
        ),
        ..SearchConfig::default()
    };
    let mut gen = 0;
    let every = a.progress_every;
    let r = feasibility::search(&plant, &start, &space, &cfg, |n, best, g| {
        gen += 1;
        if every > 0 && gen % every == 0 {
            eprintln!(
                "evaluations {n:6}: this generation's best score {g:.3}; best so far: {}",
                best.describe()
            );
        }
    });
    let o = &r.outcome;
    let name = |v: Option<clap::builder::PossibleValue>| {
        v.map(|v| v.get_name().to_string()).unwrap_or_default()
    };
    use clap::ValueEnum as _;
    outln!(
        "search from the {} start, {} controllers, {} evaluations",
        name(a.start.to_possible_value()),
        name(a.family.to_possible_value()),
        r.evals
    );
    outln!("best: {}", o.describe());
    match r.first_stood_at {
        Some(n) => outln!("first stood at evaluation {n}"),
        None => outln!("no evaluation stood"),
    }
    // The margin of the best, standing or not: under --robust-starts the best may fall from
    // one of the search's starts and still stand from most.
    let (ok, n) = feasibility::margin(&params, a.start, &r.best, md * deg, ms, a.seed);
    outln!("margin (±{md}° set-points, ±{md}° start): {ok}/{n} stood");
    if let Some(path) = &a.out {
        let f = feasibility::Fixture {
            start: a.start,
            overrides: a.set.clone(),
            controller: r.best.clone(),
            outcome: r.outcome,
            evals: r.evals,
            first_stood_at: r.first_stood_at,
        };
        let text = serde_json::to_string_pretty(&f).map_err(anyhow::Error::from)?;
        std::fs::write(path, text)
            .map_err(|e| crate::Error::bad(format!("--out {}: {e}", path.display())))?;
    }
    Ok(())
}
