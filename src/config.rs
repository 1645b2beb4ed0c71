//! An experiment: the task, its parameters and the learners' hyperparameters, read from a
//! TOML file and `--set key=value` overrides, validated, and hashed into a stable id.
//!
//! ```toml
//! task = "pendulum"
//! [learner]            # crate::learner::Hyper
//! eta_v = 1.0
//! [schedule]           # crate::learner::Schedule
//! trials = 300
//! [pendulum]           # crate::task::pendulum::Pendulum
//! u_max = 5.0
//! [robot]              # crate::robot::RobotParams (radians, SI)
//! trunk_length = 0.5
//! [plain]              # crate::task::plain::PlainParams
//! stand_fraction = 0.9
//! [hierarchical]       # crate::task::hierarchical::HierarchicalParams
//! sigma_s = 1.0
//! [upper]              # crate::task::hierarchical::upper::UpperParams (task `hierarchical-learned`)
//! epsilon = 0.1
//! ```
//!
//! `--set` keys are dotted paths (`learner.eta_v=2`); a bare key (`eta_v=2`) is accepted when
//! exactly one section has it.

use crate::learner::{Basis, Hyper, Schedule};
use crate::robot::RobotParams;
use crate::task::hierarchical::upper::UpperParams;
use crate::task::hierarchical::{Hierarchical, HierarchicalParams};
use crate::task::pendulum::Pendulum;
use crate::task::plain::{Plain, PlainParams};
use crate::task::{AnyTask, Task};
use serde::{Deserialize, Serialize};

/// A task `standup train` knows: the one list every command (train, sweep, replay,
/// reproduce, config) names tasks from. Spelled in kebab case on the command line, in files
/// and in records (`hierarchical-learned`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum, Default,
)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    /// The pendulum swing-up (docs/model.md §10), the learner's proving ground.
    #[default]
    Pendulum,
    /// Exp. 1: the robot rises with one actor–critic pair and adaptive networks.
    Plain,
    /// Exp. 1 on a fixed grid of units (docs/model.md §7).
    Grid,
    /// Exp. 2: three sub-goals, one actor–critic pair each.
    Hierarchical,
    /// Exp. 2 with a learned upper level choosing the sub-goals of each trial.
    HierarchicalLearned,
}

impl TaskKind {
    /// Every task, in the order the help lists them.
    pub const ALL: [TaskKind; 5] = [
        TaskKind::Pendulum,
        TaskKind::Plain,
        TaskKind::Grid,
        TaskKind::Hierarchical,
        TaskKind::HierarchicalLearned,
    ];

    /// The task's name (`hierarchical-learned`).
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Pendulum => "pendulum",
            TaskKind::Plain => "plain",
            TaskKind::Grid => "grid",
            TaskKind::Hierarchical => "hierarchical",
            TaskKind::HierarchicalLearned => "hierarchical-learned",
        }
    }

    /// The task named `s`, if any.
    pub fn parse(s: &str) -> Option<TaskKind> {
        TaskKind::ALL.into_iter().find(|t| t.name() == s)
    }

    /// `one of pendulum, plain, …`: what a message about an unknown task says.
    pub(crate) fn names_message() -> String {
        format!("one of {}", TaskKind::ALL.map(TaskKind::name).join(", "))
    }

    /// Whether the task's plant is the robot (every task but the pendulum).
    pub(crate) fn is_robot(self) -> bool {
        self != TaskKind::Pendulum
    }

    /// Whether the task is Exp. 2's (fixed or learned sub-goals).
    pub(crate) fn is_hierarchical(self) -> bool {
        matches!(self, TaskKind::Hierarchical | TaskKind::HierarchicalLearned)
    }

    /// The configuration sections the task reads; a key of any other section is refused.
    pub fn sections(self) -> &'static [&'static str] {
        match self {
            TaskKind::Pendulum => &["learner", "schedule", "pendulum"],
            TaskKind::Hierarchical => &["learner", "schedule", "robot", "plain", "hierarchical"],
            TaskKind::HierarchicalLearned => &[
                "learner",
                "schedule",
                "robot",
                "plain",
                "hierarchical",
                "upper",
            ],
            TaskKind::Plain | TaskKind::Grid => &["learner", "schedule", "robot", "plain"],
        }
    }

    /// The task an experiment names, built and validated (its plant and x(0) included).
    pub fn build(self, e: &Experiment) -> crate::Result<AnyTask> {
        let dt = e.learner.dt as f64;
        Ok(match self {
            TaskKind::Pendulum => AnyTask::Pendulum(e.pendulum.clone()),
            TaskKind::Plain => AnyTask::Plain(Plain::new(e.plain.clone(), e.robot.clone(), dt)?),
            TaskKind::Grid => AnyTask::Plain(Plain::grid(e.plain.clone(), e.robot.clone(), dt)?),
            TaskKind::Hierarchical => AnyTask::Hierarchical(Hierarchical::new(
                e.hierarchical.clone(),
                e.plain.clone(),
                e.robot.clone(),
                dt,
            )?),
            TaskKind::HierarchicalLearned => AnyTask::Hierarchical(Hierarchical::learned(
                e.hierarchical.clone(),
                e.upper.clone(),
                e.plain.clone(),
                e.robot.clone(),
                dt,
            )?),
        })
    }

    /// The `params` object of an experiment's records: everything that determines a run
    /// (the task's sections only).
    pub fn params_json(self, e: &Experiment, task: &dyn Task) -> crate::Result<serde_json::Value> {
        let h = e.learner.resolve(task)?;
        let mut p = serde_json::json!({
            "task": self,
            "learner": h,
            "schedule": e.schedule,
        });
        for s in self.sections() {
            let v = match *s {
                "pendulum" => section(&e.pendulum)?,
                "robot" => section(&e.robot)?,
                "plain" => section(&e.plain)?,
                "hierarchical" => section(&e.hierarchical)?,
                "upper" => section(&e.upper)?,
                _ => continue,
            };
            p[*s] = v;
        }
        for (key, off) in EXTENSION_KEYS {
            let (sec, name) = key.split_once('.').expect("a dotted key");
            let off: serde_json::Value = serde_json::from_str(off).expect("a JSON literal");
            if let Some(obj) = p.get_mut(sec).and_then(|v| v.as_object_mut()) {
                if obj.get(name) == Some(&off) {
                    obj.remove(name);
                }
            }
        }
        Ok(p)
    }
}

/// Keys added to the model after runs were first recorded, each with its off value (a JSON
/// literal): at that value a key is left out of a record's `params`, so that a configuration
/// that does not use it keeps the config hash, run ids and records it had before the key
/// existed (records are read with every missing key at its default, which is its off value).
pub(crate) const EXTENSION_KEYS: &[(&str, &str)] = &[("robot.train_perturb", "0.0")];

impl std::fmt::Display for TaskKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A config section as JSON.
fn section<T: serde::Serialize>(v: &T) -> crate::Result<serde_json::Value> {
    serde_json::to_value(v).map_err(|e| crate::Error::Other(anyhow::anyhow!(e)))
}

/// Most learner-runs one sweep (or one `train`) expands to: 10^7. The run list alone takes
/// about 100 bytes a run, and no machine trains that many in one command.
pub const MAX_RUNS: u64 = 10_000_000;

/// Parse seeds, the one syntax of every command and sweep file: a half-open range `A..B`, a
/// count `N` (seeds `0..N`), or a comma-separated list of distinct seeds `1,5,9`.
pub fn parse_seeds(given: &str) -> crate::Result<Vec<u32>> {
    // A long list is named by its start in messages.
    let s = shorten(given, 80);
    let bad = || {
        crate::Error::bad(format!(
            "--seeds {s}: expected a half-open range A..B with A < B (e.g. 0..16), a count N ≥ 1 \
             (seeds 0..N) or a list of distinct seeds (e.g. 1,5,9)"
        ))
    };
    let too_many =
        |n: u64| crate::Error::bad(format!("--seeds {s}: {n} seeds; at most {}", MAX_RUNS));
    let t = given.trim();
    if let Some((a, b)) = t.split_once("..") {
        let a: u32 = a.trim().parse().map_err(|_| bad())?;
        let b: u32 = b.trim().parse().map_err(|_| bad())?;
        if a >= b {
            return Err(bad());
        }
        if (b - a) as u64 > MAX_RUNS {
            return Err(too_many((b - a) as u64));
        }
        return Ok((a..b).collect());
    }
    if t.contains(',') {
        let n = t.split(',').count() as u64;
        if n > MAX_RUNS {
            return Err(too_many(n));
        }
        let mut out: Vec<u32> = Vec::with_capacity(n as usize);
        let mut seen: std::collections::HashSet<u32> = std::collections::HashSet::new();
        for p in t.split(',') {
            let v: u32 = p.trim().parse().map_err(|_| bad())?;
            if !seen.insert(v) {
                return Err(crate::Error::bad(format!(
                    "--seeds {s}: seed {v} appears twice"
                )));
            }
            out.push(v);
        }
        return Ok(out);
    }
    let n: u64 = t.parse().map_err(|_| bad())?;
    if n == 0 {
        return Err(bad());
    }
    if n > MAX_RUNS {
        return Err(too_many(n));
    }
    Ok((0..n as u32).collect())
}

/// `s` as given when at most `max` characters long, else its first `max` characters and the
/// count of the rest: a value quoted in a message stays one line.
pub(crate) fn shorten(s: &str, max: usize) -> String {
    let n = s.chars().count();
    if n <= max {
        return s.to_string();
    }
    let head: String = s.chars().take(max).collect();
    format!("{head}… ({} more characters)", n - max)
}

/// A number for a message: as written when of ordinary size, else in exponent form (`1e-38`,
/// not 38 zeros).
fn number<T: Copy + Into<f64> + std::fmt::Display + std::fmt::LowerExp>(x: T) -> String {
    let v: f64 = x.into();
    if v == 0.0 || (1e-3..1e6).contains(&v.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// The smallest control step `learner.dt` (s): a trial is `trial_seconds / dt` steps, and a
/// step much below the robot's physics sub-step bound only makes a trial that never ends.
pub const MIN_DT: f32 = 1e-4;

/// Most control steps in one trial (`trial_seconds / learner.dt`): a trial's clock adds dt to
/// an f32 time, which stops advancing once dt is below half its spacing (2²⁰ steps keep dt
/// above 8 of it), so a longer trial would never end.
pub const MAX_TRIAL_STEPS: u64 = 1 << 20;

/// The whole configuration of one population (seeds aside).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Experiment {
    /// The task.
    pub task: TaskKind,
    /// Learning hyperparameters.
    pub learner: Hyper,
    /// Trial budget and scheduling.
    pub schedule: Schedule,
    /// Pendulum parameters (task `pendulum`).
    pub pendulum: Pendulum,
    /// The robot (tasks `plain`, `grid`, `hierarchical`): Table 1 and the simulation, SI units.
    pub robot: RobotParams,
    /// What the robot tasks reward and how set-points are mapped (tasks `plain`, `grid`,
    /// `hierarchical`).
    pub plain: PlainParams,
    /// Sub-goals and their reward (tasks `hierarchical`, `hierarchical-learned`; the latter
    /// uses only the final sub-goal of `subgoals`).
    pub hierarchical: HierarchicalParams,
    /// The upper level's candidates and learning settings (task `hierarchical-learned`).
    pub upper: UpperParams,
}

impl Default for Experiment {
    fn default() -> Self {
        Experiment::for_task(TaskKind::Pendulum)
    }
}

impl Experiment {
    /// The defaults for a task: docs/model.md §9, and for the pendulum docs/model.md §10 with the changes found
    /// by tuning on this implementation.
    ///
    /// Pendulum: Doya's 15 × 15 grid on (θ, ω) (`basis = "grid"`, θ periodic over [−π, π),
    /// ω over [−3π, 3π] rad/s) with τ = 1, κ = 0.1, η_A = 5 (docs/model.md §10) and three changes:
    /// η_V = 5 (Doya: 1), σ0 = 1 (Doya: 0.5), τ_n = 0.3 s (Doya: 1). V0/V1 = −τ/+τ (r ∈ [−1, 1]),
    /// no δ clip, V_init = 0. The measurements behind them: docs/experiments.md, "Pendulum defaults".
    pub fn for_task(task: TaskKind) -> Experiment {
        let mut e = Experiment {
            task,
            learner: Hyper::default(),
            schedule: Schedule::default(),
            pendulum: Pendulum::default(),
            robot: RobotParams::default(),
            plain: PlainParams::default(),
            hierarchical: HierarchicalParams::default(),
            upper: UpperParams::default(),
        };
        if task == TaskKind::Pendulum {
            let pi = std::f32::consts::PI;
            let l = &mut e.learner;
            l.basis = Basis::Grid;
            l.grid_n = vec![15, 15];
            l.grid_lo = vec![-pi, -3.0 * pi];
            l.grid_hi = vec![pi, 3.0 * pi];
            l.k_max_critic = 225;
            l.k_max_actor = 225;
            l.eta_v = 5.0;
            l.sigma0 = 1.0;
            l.tau_n = 0.3;
        }
        if task.is_robot() {
            robot_learner(&mut e.learner);
        }
        if task.is_hierarchical() {
            hierarchical_learner(&mut e.learner);
        }
        if task == TaskKind::HierarchicalLearned {
            // The budget of the journal follow-up's learned upper level: about 750 trials.
            e.schedule.trials = 750;
        }
        if task == TaskKind::Grid {
            // docs/model.md §7: (7, 3, 7, 3, 10, 3) units over (θ1, θ̇1, θ2, θ̇2, d, ḋ), ranges (c) from
            // the μ of docs/model.md §5: angles [−π, π], angular velocities ±16.7 rad/s, d ±1.25 m,
            // ḋ ±6 m/s.
            let l = &mut e.learner;
            let pi = std::f32::consts::PI;
            l.basis = Basis::Grid;
            l.grid_n = vec![7, 3, 7, 3, 10, 3];
            l.grid_lo = vec![-pi, -16.7, -pi, -16.7, -1.25, -6.0];
            l.grid_hi = vec![pi, 16.7, pi, 16.7, 1.25, 6.0];
        }
        e
    }

    /// Read a TOML file over the task's defaults, then apply `--set` overrides: the one
    /// configuration parser of every command (files and `--set` alike; angles may carry a
    /// `deg` suffix, see `ANGLE_KEYS`). Keys of sections the task does not use are refused,
    /// naming the task's sections ([`TaskKind::sections`]); `task` itself comes from `--task` only.
    pub fn load(task: TaskKind, file: Option<&str>, sets: &[String]) -> crate::Result<Experiment> {
        let mut table = toml::Value::try_from(Experiment::for_task(task))
            .map_err(|e| crate::Error::Other(anyhow::anyhow!("config: {e}")))?;
        let allowed = task.sections();
        let task_name = task.name();
        if let Some(path) = file {
            let text = std::fs::read_to_string(path)
                .map_err(|e| crate::Error::bad(format!("--config {path}: {e}")))?;
            let mut file: toml::Value = toml::from_str(&text)
                .map_err(|e| crate::Error::bad(format!("--config {path}: {e}")))?;
            let in_file = |e: crate::Error| crate::Error::bad(format!("--config {path}: {e}"));
            check_sections(&file, task_name, allowed).map_err(in_file)?;
            convert_angles(&mut file, "").map_err(in_file)?;
            merge(&mut table, file, "").map_err(in_file)?;
            if let Some(t) = table.get("task").and_then(|t| t.as_str()) {
                if t != task_name {
                    return Err(crate::Error::bad(format!(
                        "--config {path}: task = \"{t}\" but --task {task}"
                    )));
                }
            }
        }
        for s in sets {
            apply_set(&mut table, s, task_name, allowed)?;
        }
        check_finite(&table, "")?;
        check_angles(&table)?;
        let e: Experiment = table
            .try_into()
            .map_err(|e| crate::Error::bad(format!("config: {e}")))?;
        if e.learner.dt.is_nan() || e.learner.dt < MIN_DT {
            return Err(crate::Error::bad(format!(
                "learner.dt = {}: must be at least {MIN_DT} s (a trial is trial_seconds / dt \
                 control steps)",
                number(e.learner.dt)
            )));
        }
        let (key, trial_seconds) = if e.task == TaskKind::Pendulum {
            ("pendulum.trial_seconds", e.pendulum.trial_seconds)
        } else {
            ("plain.trial_seconds", e.plain.trial_seconds)
        };
        let steps = trial_seconds / e.learner.dt;
        if steps.is_nan() || steps as f64 > MAX_TRIAL_STEPS as f64 {
            return Err(crate::Error::bad(format!(
                "{key} = {} with learner.dt = {}: {} control steps per trial; at most \
                 {MAX_TRIAL_STEPS} (a trial's clock counts in steps of dt)",
                number(trial_seconds),
                number(e.learner.dt),
                number(steps.round())
            )));
        }
        e.pendulum.validate()?;
        e.robot.validate()?;
        if e.task.is_robot() {
            check_substeps(e.learner.dt, e.robot.dt_sim)?;
        }
        e.plain.validate()?;
        e.hierarchical.validate()?;
        if e.task == TaskKind::HierarchicalLearned {
            e.upper
                .validate(e.hierarchical.sigma_s, e.hierarchical.completion_reward)?;
        }
        Ok(e)
    }
}

/// Keys whose values are angles in radians: in a file or `--set` each number may be written
/// in degrees instead (`210deg`, `"210deg"` in a file), and every number must lie within
/// ±2π, so that a value given in degrees without the suffix is caught.
pub(crate) const ANGLE_KEYS: &[&str] = &[
    "robot.hip_min",
    "robot.hip_max",
    "robot.knee_min",
    "robot.knee_max",
    "robot.initial_hip",
    "robot.initial_knee",
    "robot.initial_pitch",
    "robot.train_perturb",
    "plain.hip_mid",
    "plain.hip_up",
    "plain.hip_down",
    "plain.knee_mid",
    "plain.knee_up",
    "plain.knee_down",
    "hierarchical.subgoals",
    "upper.candidates",
    "pendulum.upright",
    "pendulum.theta0",
    "schedule.eval_perturb",
];

/// Angles in radians that may exceed a turn (a rotation count): `deg` is accepted, no ±2π
/// bound.
pub(crate) const ROTATION_KEYS: &[&str] = &["pendulum.over_rotation"];

/// Refuse a file's sections that the task does not use, and `task` set to another task.
fn check_sections(file: &toml::Value, task: &str, allowed: &[&str]) -> crate::Result<()> {
    if let Some(t) = file.as_table() {
        for (k, v) in t {
            if k == "task" || !v.is_table() {
                continue;
            }
            if !allowed.contains(&k.as_str()) {
                return Err(foreign(k, task, allowed));
            }
        }
    }
    Ok(())
}

/// A section that `owner` (a task, or `robot` for the commands that read robot keys only)
/// does not read.
fn foreign(key: &str, owner: &str, allowed: &[&str]) -> crate::Error {
    if owner == "robot" {
        return crate::Error::bad(format!(
            "`{key}`: only robot.FIELD keys apply here (`standup config plain` lists them)"
        ));
    }
    crate::Error::bad(format!(
        "`{key}`: task {owner} has no such section (its sections: {}; `standup config {owner}` \
         prints them all)",
        allowed.join(", ")
    ))
}

/// Degrees to radians in a parsed configuration: every string `"Xdeg"` under an angle key
/// becomes the number X·π/180.
fn convert_angles(v: &mut toml::Value, path: &str) -> crate::Result<()> {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t.iter_mut() {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                convert_angles(v, &p)?;
            }
            Ok(())
        }
        v if is_angle(path) => deg_strings(v, path),
        _ => Ok(()),
    }
}

fn is_angle(path: &str) -> bool {
    ANGLE_KEYS.contains(&path) || ROTATION_KEYS.contains(&path)
}

fn deg_strings(v: &mut toml::Value, path: &str) -> crate::Result<()> {
    match v {
        toml::Value::String(s) => {
            let x = s
                .trim()
                .strip_suffix("deg")
                .and_then(|d| d.trim().parse::<f64>().ok())
                .ok_or_else(|| {
                    crate::Error::bad(format!(
                        "{path} = \"{s}\": expected an angle in radians or degrees (e.g. 210deg)"
                    ))
                })?;
            *v = toml::Value::Float(x.to_radians());
            Ok(())
        }
        toml::Value::Array(a) => a.iter_mut().try_for_each(|v| deg_strings(v, path)),
        _ => Ok(()),
    }
}

/// Rewrite every number written `Xdeg` in a `--set` value as radians, so that arrays of
/// angles (`[[205deg, -150deg, -23deg], ...]`) parse as TOML.
fn deg_tokens(raw: &str, key: &str) -> crate::Result<String> {
    let mut out = String::with_capacity(raw.len());
    let mut rest = raw;
    while let Some(i) = rest.find("deg") {
        let head = &rest[..i];
        let start = head
            .rfind(|c: char| !(c.is_ascii_digit() || ".eE+-_".contains(c) || c == ' '))
            .map_or(0, |j| j + 1);
        let number = head[start..].trim();
        let x: f64 = number.parse().map_err(|_| {
            crate::Error::bad(format!(
                "--set {key}={raw}: `{number}deg` is not a number of degrees"
            ))
        })?;
        out.push_str(&head[..start]);
        if head[start..].starts_with(' ') {
            out.push(' ');
        }
        out.push_str(&format!("{:?}", x.to_radians()));
        rest = &rest[i + 3..];
    }
    out.push_str(rest);
    Ok(out)
}

/// Every number under an angle key lies within ±2π rad.
fn check_angles(table: &toml::Value) -> crate::Result<()> {
    fn numbers(v: &toml::Value, out: &mut Vec<f64>) {
        match v {
            toml::Value::Float(x) => out.push(*x),
            toml::Value::Integer(i) => out.push(*i as f64),
            toml::Value::Array(a) => a.iter().for_each(|v| numbers(v, out)),
            _ => {}
        }
    }
    let limit = 2.0 * std::f64::consts::PI;
    for key in ANGLE_KEYS {
        let (section, field) = key.split_once('.').expect("dotted");
        let Some(v) = table.get(section).and_then(|s| s.get(field)) else {
            continue;
        };
        let mut xs = Vec::new();
        numbers(v, &mut xs);
        if let Some(x) = xs.iter().find(|x| x.abs() > limit + 1e-9) {
            return Err(crate::Error::bad(format!(
                "{key} = {x}: an angle in radians must lie within ±2π (±6.2832); for degrees \
                 write the value with a deg suffix, e.g. {key}={x}deg"
            )));
        }
    }
    Ok(())
}

/// Refuse NaN and ±∞ anywhere in a configuration (every numeric value of every section, in
/// arrays too): no parameter means anything at them, and many would run on silently. The
/// message names the key.
fn check_finite(v: &toml::Value, path: &str) -> crate::Result<()> {
    match v {
        toml::Value::Float(x) if !x.is_finite() => Err(crate::Error::bad(format!(
            "{path} = {x}: must be a finite number"
        ))),
        toml::Value::Table(t) => {
            for (k, v) in t {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                check_finite(v, &p)?;
            }
            Ok(())
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                check_finite(v, &format!("{path}[{i}]"))?;
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

/// Most physics sub-steps per control step (`learner.dt / robot.dt_sim`): beyond it a trial
/// takes hours of wall time for nothing the default 10 would not show.
pub(crate) const MAX_SUBSTEPS: f64 = 10_000.0;

/// A control step must be a whole number of physics sub-steps: the plant advances
/// round(Δt / dt_sim) sub-steps per control step ([`crate::robot::substeps_per_control`]), so
/// any other ratio would silently run the physics faster or slower than the learner's clock.
/// Tolerance 1e-6 relative (Δt is an f32).
pub(crate) fn check_substeps(dt: f32, dt_sim: f64) -> crate::Result<()> {
    let ratio = dt as f64 / dt_sim;
    let n = ratio.round();
    if n < 1.0 || (ratio - n).abs() > 1e-6 * ratio {
        return Err(crate::Error::bad(format!(
            "learner.dt = {dt} is not a whole multiple of robot.dt_sim = {dt_sim} (ratio \
             {ratio}); choose them so that learner.dt / robot.dt_sim is an integer ≥ 1"
        )));
    }
    if n > MAX_SUBSTEPS {
        return Err(crate::Error::bad(format!(
            "learner.dt = {dt}, robot.dt_sim = {dt_sim}: {n} physics sub-steps per control \
             step; at most {MAX_SUBSTEPS} (raise robot.dt_sim)"
        )));
    }
    Ok(())
}

/// The learner defaults of the robot tasks (`plain`, `grid`, `hierarchical`): the first choice (docs/model.md §9) with
/// the changes below, found by sweeping the learner on the plain task. The sub-goal tasks
/// change three more values and add one option ([`hierarchical_learner`]).
/// The last changes, which made the plain task learn: σ0 1.5 (was 4), the actor's own δ clip
/// at ±2 ([`Hyper::actor_delta_max`]) and its step scaled by σ/σ0
/// ([`Hyper::actor_sigma_scaled`]), with the set-point map's ends past the joint stops
/// (`PlainParams::hip_mid`). Before them, what mattered most: a pessimistic start (V_init −1),
/// slow large exploration (τ_n 0.5 s) and a failure value no worse than sitting for ever
/// (V_fail −1.8 = −0.9 τ). V_fail is absolute: a config that changes `learner.tau` should set
/// `learner.v_fail` with it (−0.9 τ). The sweeps, and what did not help:
/// docs/experiments.md, "Robot learner".
fn robot_learner(l: &mut Hyper) {
    l.tau = 2.0;
    l.kappa = 0.3;
    l.eta_a = 20.0;
    l.sigma0 = 1.5;
    l.actor_delta_max = 2.0;
    l.actor_sigma_scaled = true;
    l.tau_n = 0.5;
    l.v_init = -1.0;
    l.v_fail = Some(-1.8);
    l.k_max_critic = 1000;
    l.k_max_actor = 1000;
}

/// The sub-goal tasks' changes to [`robot_learner`]: η_A 40, κ 0.6 s, τ_n 0.7 s and the
/// finished sub-task bootstrapping from the next sub-task's critic
/// ([`Hyper::completion_bootstrap`]).
///
/// The sweep: docs/experiments.md, "Hierarchical learner".
///
/// η_A 40 lets the final sub-task's actor learn the catch from the few trials that reach it;
/// the longer trace and the bootstrap hand the final sub-task's falls back to the roll, so
/// that it completes in states the final sub-task can stand up from (held 50 → 52).
fn hierarchical_learner(l: &mut Hyper) {
    l.eta_a = 40.0;
    l.kappa = 0.6;
    l.tau_n = 0.7;
    l.completion_bootstrap = true;
}

/// Merge `src` into `dst`; keys must exist in `dst` (so typos are reported, not ignored).
fn merge(dst: &mut toml::Value, src: toml::Value, path: &str) -> crate::Result<()> {
    match (dst, src) {
        (toml::Value::Table(d), toml::Value::Table(s)) => {
            for (k, v) in s {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match d.get_mut(&k) {
                    Some(slot) if slot.is_table() => merge(slot, v, &p)?,
                    Some(slot) => *slot = coerce(slot, v, &p)?,
                    None if is_optional(&p) => {
                        d.insert(k, v);
                    }
                    None => return Err(unknown(&p)),
                }
            }
            Ok(())
        }
        (_, _) => Err(crate::Error::bad(format!("config: {path} must be a table"))),
    }
}

/// Keys whose default is "absent" (derived from other values).
pub(crate) const OPTIONAL_KEYS: [&str; 5] = [
    "learner.v0",
    "learner.v1",
    "learner.v_fail",
    "hierarchical.final_sigma_s",
    "hierarchical.success",
];

/// Whether `path` is one of [`OPTIONAL_KEYS`].
pub(crate) fn is_optional(path: &str) -> bool {
    OPTIONAL_KEYS.contains(&path)
}

fn unknown(path: &str) -> crate::Error {
    crate::Error::bad(format!(
        "unknown config key `{path}` (`standup config TASK` prints every key of a task with its \
         default)"
    ))
}

/// Integers given for float fields become floats.
fn coerce(old: &toml::Value, new: toml::Value, path: &str) -> crate::Result<toml::Value> {
    Ok(match (old, new) {
        (toml::Value::Float(_), toml::Value::Integer(i)) => toml::Value::Float(i as f64),
        (toml::Value::Array(_), toml::Value::Array(a)) if path != "learner.grid_n" => {
            toml::Value::Array(
                a.into_iter()
                    .map(|v| match v {
                        toml::Value::Integer(i) => toml::Value::Float(i as f64),
                        v => v,
                    })
                    .collect(),
            )
        }
        (o, n) if std::mem::discriminant(o) == std::mem::discriminant(&n) => n,
        (o, n) => {
            return Err(crate::Error::bad(format!(
                "config key `{path}` = {n}: expected a {}",
                o.type_str()
            )))
        }
    })
}

/// Apply one `--set KEY=VALUE` to a configuration table whose task reads the sections
/// `allowed`.
fn apply_set(table: &mut toml::Value, s: &str, task: &str, allowed: &[&str]) -> crate::Result<()> {
    let Some((key, raw)) = s.split_once('=') else {
        let example = if task == "robot" {
            "robot.FIELD=VALUE, e.g. --set robot.friction=1.5"
        } else {
            "key=value, e.g. --set learner.eta_v=2"
        };
        return Err(crate::Error::bad(format!("--set {s}: expected {example}")));
    };
    let key = key.trim();
    let raw = raw.trim();
    if key == "task" {
        return Err(crate::Error::bad(format!(
            "--set {s}: the task cannot be set by --set; use --task"
        )));
    }
    let path = if key.contains('.') {
        let section = key.split('.').next().expect("non-empty");
        if !allowed.contains(&section) {
            return Err(crate::Error::bad(format!(
                "--set {s}: {}",
                foreign(section, task, allowed)
            )));
        }
        key.to_string()
    } else {
        let sections: Vec<String> = allowed
            .iter()
            .filter(|sec| {
                table
                    .get(**sec)
                    .and_then(|t| t.as_table())
                    .is_some_and(|t| t.contains_key(key))
            })
            .map(|sec| format!("{sec}.{key}"))
            .collect();
        let optional = format!("learner.{key}");
        match sections.len() {
            1 => sections[0].clone(),
            0 if is_optional(&optional) => optional,
            0 => return Err(crate::Error::bad(format!("--set {s}: {}", unknown(key)))),
            _ => {
                return Err(crate::Error::bad(format!(
                    "--set {key}: ambiguous, use one of {}",
                    sections.join(", ")
                )))
            }
        }
    };
    let is_angle_key = is_angle(&path);
    let raw = if is_angle_key && !raw.starts_with('"') {
        deg_tokens(raw, &path)?
    } else if raw.ends_with("deg") && !is_angle_key {
        return Err(crate::Error::bad(format!(
            "--set {s}: `{path}` is not an angle; a deg suffix applies only to angles"
        )));
    } else {
        raw.to_string()
    };
    // Parse the value as TOML; anything that is not a TOML value is taken as a string.
    let mut value = toml::from_str::<toml::Table>(&format!("v = {raw}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_string()));
    if is_angle_key {
        deg_strings(&mut value, &path).map_err(|e| crate::Error::bad(format!("--set {s}: {e}")))?;
    }
    let mut nested = toml::Table::new();
    let mut parts: Vec<&str> = path.split('.').collect();
    let last = parts.pop().expect("non-empty key");
    nested.insert(last.to_string(), value);
    let mut v = toml::Value::Table(nested);
    for p in parts.iter().rev() {
        let mut t = toml::Table::new();
        t.insert(p.to_string(), v);
        v = toml::Value::Table(t);
    }
    merge(table, v, "").map_err(|e| crate::Error::bad(format!("--set {s}: {e}")))
}

/// Apply `--set robot.FIELD=VALUE` overrides to robot parameters alone (`standup simulate`,
/// `standup feasibility`), with the same parser, units and checks as `standup train --set`.
pub fn apply_robot_sets(p: &mut RobotParams, sets: &[String]) -> crate::Result<()> {
    if sets.is_empty() {
        return Ok(());
    }
    let mut robot = toml::Table::new();
    robot.insert(
        "robot".into(),
        toml::Value::try_from(&*p).map_err(|e| crate::Error::Other(anyhow::anyhow!(e)))?,
    );
    let mut table = toml::Value::Table(robot);
    for s in sets {
        apply_set(&mut table, s, "robot", &["robot"])?;
    }
    check_finite(&table, "")?;
    check_angles(&table)?;
    let r: RobotParams = table
        .get("robot")
        .cloned()
        .expect("robot section")
        .try_into()
        .map_err(|e| crate::Error::bad(format!("config: {e}")))?;
    r.validate()?;
    *p = r;
    Ok(())
}

/// The complete default configuration of `task` as a commented TOML file, the sections the
/// task reads only; `standup train --config` reads it unchanged, to the same configuration
/// (and config hash) as no file at all.
pub fn default_toml(task: TaskKind) -> crate::Result<String> {
    let table = toml::Value::try_from(Experiment::for_task(task))
        .map_err(|e| crate::Error::Other(anyhow::anyhow!("config: {e}")))?;
    let mut out = format!(
        "# The default configuration of task `{task}`, complete: every key with its default.\n\
         # `standup train --task {task} --config FILE` reads this file unchanged; change any\n\
         # value, or leave keys out to keep their defaults. Units: radians and SI; an angle may\n\
         # also be written in degrees as a string, e.g. \"210deg\". docs/model.md explains\n\
         # each key.\n\
         task = \"{task}\"\n"
    );
    for section in task.sections() {
        let Some(t) = table.get(*section).and_then(|t| t.as_table()) else {
            continue;
        };
        out.push_str(&format!("\n[{section}]\n"));
        if let Some(note) = SECTION_NOTES.iter().find(|(s, _)| s == section) {
            out.push_str(&format!("# {}\n", note.1));
        }
        for (k, v) in t {
            let path = format!("{section}.{k}");
            let mut line = format!("{k} = {}", toml_text(v));
            let mut note: Vec<String> = Vec::new();
            if let Some((_, n)) = KEY_NOTES.iter().find(|(key, _)| *key == path) {
                note.push(n.to_string());
            }
            if ANGLE_KEYS.contains(&path.as_str()) || ROTATION_KEYS.contains(&path.as_str()) {
                if !note.iter().any(|n| n.starts_with("rad")) {
                    note.insert(0, "rad".into());
                }
                note.push(degrees_text(v));
            }
            if !note.is_empty() {
                line.push_str(&format!("  # {}", note.join("; ")));
            }
            out.push_str(&line);
            out.push('\n');
        }
        for key in OPTIONAL_KEYS {
            if let Some(field) = key.strip_prefix(&format!("{section}.")) {
                if !t.contains_key(field) {
                    out.push_str(&format!(
                        "# {field}: absent by default ({}); set it to override\n",
                        optional_note(key)
                    ));
                }
            }
        }
    }
    Ok(out)
}

/// One line per key of [`default_toml`]: its unit (where it has one) and what it is.
const KEY_NOTES: &[(&str, &str)] = &[
    (
        "hierarchical.completion_reward",
        "a sub-task completes when its reward exceeds this",
    ),
    (
        "hierarchical.final_sigma_s",
        "rad, the final sub-task's reward width",
    ),
    (
        "hierarchical.mu",
        "inverse widths of new units for (θ1, θ̇1, θ2, θ̇2, θp, θ̇p)",
    ),
    (
        "hierarchical.sigma_s",
        "rad, reward width of sub-tasks 1 and 2",
    ),
    ("hierarchical.subgoals", "(θ1, θ2, θp) of each sub-goal"),
    (
        "hierarchical.success",
        "final rule: \"head\" (standing height) or \"tube\"",
    ),
    (
        "learner.a_min",
        "allocation: add a unit only where no unit's activation reaches this",
    ),
    ("learner.actor_delta_max", "clip on the actor's δ (0: none)"),
    (
        "learner.actor_sigma_scaled",
        "scale the actor's step by σ/σ0",
    ),
    (
        "learner.basis",
        "\"adaptive\" (allocated units) or \"grid\" (fixed grid)",
    ),
    (
        "learner.completion_bootstrap",
        "a finished sub-task's critic bootstraps from the next critic (off: 0)",
    ),
    ("learner.delta_max", "clip on |δ| (0: none)"),
    ("learner.dt", "s, control and learning step Δt"),
    ("learner.e_max", "allocation error threshold"),
    ("learner.eta_a", "actor learning rate η_A"),
    ("learner.eta_c", "centre learning rate (0: off)"),
    ("learner.eta_m", "width learning rate (0: off)"),
    ("learner.eta_v", "critic learning rate η_V"),
    (
        "learner.grid_hi",
        "grid: upper end of each input's range (rad, rad/s, m, m/s)",
    ),
    ("learner.grid_lo", "grid: lower end of each input's range"),
    (
        "learner.grid_n",
        "grid: units per input (empty: adaptive networks)",
    ),
    (
        "learner.imitate",
        "self-imitation rate after a successful trial (0: off)",
    ),
    ("learner.imitate_epochs", "passes of the self-imitation"),
    ("learner.k_max_actor", "most units per actor"),
    ("learner.k_max_critic", "most units per critic"),
    ("learner.kappa", "s, critic trace time constant κ"),
    (
        "learner.mu",
        "inverse widths of new units, per input (empty: the task's)",
    ),
    (
        "learner.new_weight",
        "weight of a new unit: \"target\" or \"zero\"",
    ),
    (
        "learner.sigma0",
        "largest exploration amplitude σ0 (before the squash)",
    ),
    (
        "learner.squash",
        "output function: \"atan\", \"tanh\" or \"clip\"",
    ),
    ("learner.tau", "s, discount time constant τ"),
    ("learner.tau_n", "s, exploration noise time constant τ_n"),
    ("learner.v_fail", "terminal value of a failing step"),
    (
        "learner.v_init",
        "initial value estimate (a critic's first unit's weight)",
    ),
    ("pendulum.friction", "N·m·s/rad, viscous friction μ"),
    ("pendulum.gravity", "m/s²"),
    (
        "pendulum.hold_seconds",
        "s upright that make a trial successful",
    ),
    ("pendulum.length", "m"),
    ("pendulum.mass", "kg"),
    (
        "pendulum.over_rotation",
        "rad, net rotation that ends a trial as a failure",
    ),
    (
        "pendulum.random_start",
        "start each trial at a uniform random angle",
    ),
    ("pendulum.substeps", "RK4 sub-steps per control step"),
    ("pendulum.theta0", "rad from upright, the start angle"),
    ("pendulum.trial_seconds", "s"),
    ("pendulum.u_max", "N·m, torque limit"),
    ("pendulum.upright", "rad, |θ| below this counts as upright"),
    (
        "plain.hip_down",
        "hip set-point span below the centre (s < 0)",
    ),
    ("plain.hip_mid", "hip set-point at s = 0"),
    (
        "plain.hip_up",
        "hip set-point span above the centre (s > 0)",
    ),
    ("plain.knee_down", "knee set-point span below the centre"),
    ("plain.knee_mid", "knee set-point at s = 0"),
    ("plain.knee_up", "knee set-point span above the centre"),
    (
        "plain.mu",
        "inverse widths of new units for (θ1, θ̇1, θ2, θ̇2, d, ḋ)",
    ),
    (
        "plain.stand_fraction",
        "standing head height, as a share of the total length",
    ),
    (
        "plain.stand_seconds",
        "s at standing height at the end of a successful trial",
    ),
    ("plain.trial_seconds", "s"),
    ("robot.contact_damping", "N·s/m, ground normal damping"),
    ("robot.contact_stiffness", "N/m, ground normal stiffness"),
    ("robot.dt_sim", "s, physics sub-step"),
    ("robot.fail_on_knee", "knee contact is a failure"),
    ("robot.friction", "Coulomb friction coefficient μ"),
    (
        "robot.friction_damping",
        "N·s/m, tangential (stick) damping",
    ),
    (
        "robot.friction_stiffness",
        "N/m, tangential (stick) stiffness",
    ),
    ("robot.gravity", "m/s²"),
    ("robot.hip_kd", "N·m·s/rad, hip velocity gain"),
    ("robot.hip_kp", "N·m/rad, hip position gain"),
    (
        "robot.hip_lift_height",
        "m, hip contact fails only after the hip rose above this",
    ),
    ("robot.hip_max", "hip soft stop, highest angle"),
    ("robot.hip_min", "hip soft stop, lowest angle"),
    ("robot.hip_torque_max", "N·m"),
    ("robot.initial_hip", "seated start, hip angle"),
    ("robot.initial_knee", "seated start, knee angle"),
    ("robot.initial_pitch", "seated start, shank pitch"),
    (
        "robot.train_perturb",
        "largest shift of each start angle of a training trial (0: every trial from x(0))",
    ),
    (
        "robot.integrator",
        "integrator of the sub-step: \"rk4\" or \"semi_implicit_euler\"",
    ),
    ("robot.knee_kd", "N·m·s/rad, knee velocity gain"),
    ("robot.knee_kp", "N·m/rad, knee position gain"),
    ("robot.knee_max", "knee soft stop, highest angle"),
    ("robot.knee_min", "knee soft stop, lowest angle"),
    ("robot.knee_torque_max", "N·m"),
    ("robot.link_width", "m, width of every link (the sole)"),
    (
        "robot.settle_time",
        "s, settle phase before the first trial",
    ),
    ("robot.shank_length", "m"),
    ("robot.shank_mass", "kg"),
    ("robot.stop_damping", "N·m·s/rad, soft-stop damping"),
    ("robot.stop_stiffness", "N·m/rad, soft-stop stiffness"),
    ("robot.thigh_length", "m"),
    ("robot.thigh_mass", "kg"),
    ("robot.trunk_length", "m"),
    ("robot.trunk_mass", "kg"),
    (
        "schedule.chunk",
        "control steps between unit allocations (1: every step)",
    ),
    (
        "schedule.eval_every",
        "trials between greedy evaluations (0: at the end only)",
    ),
    (
        "schedule.eval_perturb",
        "rad, largest shift of each start angle of a perturbed start",
    ),
    (
        "schedule.eval_starts",
        "perturbed starts per evaluation, besides x(0)",
    ),
    (
        "schedule.learned_fraction",
        "share of all starts that must stand to count as learned",
    ),
    (
        "schedule.stop_at_success",
        "end a run at its first successful trial",
    ),
    (
        "schedule.stop_when_learned",
        "end a run at the evaluation where it has learned",
    ),
    ("schedule.trials", "trial budget per run"),
    ("upper.alpha", "Q(λ) step size"),
    (
        "upper.candidates",
        "(θ1, θ2, θp) the upper level picks sub-goals 1 and 2 from",
    ),
    ("upper.epsilon", "probability of a random choice"),
    ("upper.gamma", "discount per decision"),
    ("upper.lambda", "trace decay"),
    ("upper.q_init", "initial Q value"),
];

/// One line of explanation per section, printed by [`default_toml`].
const SECTION_NOTES: &[(&str, &str)] = &[
    (
        "learner",
        "The actor–critic learner (docs/model.md §4, defaults §9, §10).",
    ),
    (
        "schedule",
        "Trial budget, stopping and greedy evaluation (docs/model.md §3.6).",
    ),
    ("pendulum", "The pendulum swing-up (docs/model.md §10)."),
    (
        "robot",
        "The robot and its simulation (docs/model.md §2, §3).",
    ),
    (
        "plain",
        "Trial, success rule, set-point map and unit widths (docs/model.md §5).",
    ),
    (
        "hierarchical",
        "Sub-goals and their reward (docs/model.md §6).",
    ),
    (
        "upper",
        "The learned upper level of `hierarchical-learned` (docs/model.md §6.1).",
    ),
];

fn optional_note(key: &str) -> &'static str {
    match key {
        "learner.v0" => "r_min · τ",
        "learner.v1" => "r_max · τ",
        "learner.v_fail" => "the task's failure reward · τ",
        "hierarchical.final_sigma_s" => "sigma_s",
        _ => "the tube rule",
    }
}

/// A TOML value as one line; floats in their shortest exact form.
fn toml_text(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(x) => float_text(*x),
        toml::Value::Array(a) => format!(
            "[{}]",
            a.iter().map(toml_text).collect::<Vec<_>>().join(", ")
        ),
        v => v.to_string(),
    }
}

/// The shortest text that reads back as `x`: a value an f32 holds exactly in f32 digits
/// (0.01, not 0.009999999776482582; it reads back into an f32 field exactly), any other in
/// f64 digits.
fn float_text(x: f64) -> String {
    let short = if (x as f32) as f64 == x {
        format!("{}", x as f32)
    } else {
        format!("{x}")
    };
    if short.contains(['.', 'e', 'i', 'n']) {
        short
    } else {
        format!("{short}.0")
    }
}

/// An angle value in degrees, for a comment.
fn degrees_text(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(x) => format!("{:.1}°", x.to_degrees()),
        toml::Value::Integer(i) => format!("{:.1}°", (*i as f64).to_degrees()),
        toml::Value::Array(a) => format!(
            "({})",
            a.iter().map(degrees_text).collect::<Vec<_>>().join(", ")
        ),
        _ => String::new(),
    }
}
