//! Deterministic re-simulation of a saved policy (`standup replay`): one trial with the
//! final networks, exploration off (the actor's output without noise, σ = 0) and learning off.
//!
//! The same function makes the evaluation that `train --save-policies` records at the end of
//! a run (`save_final`) and the replay ([`replay`]), from the same saved f32 networks and a
//! task rebuilt from the run's `params`; so a replay with the program that trained reproduces
//! the recorded outcome exactly. A replay by a later program whose physics changed may differ;
//! [`Replay::matches_record`] says whether it did.

use crate::gsbf::{GsbfView, Shape};
use crate::learner::{self, Counters, Hyper, Layout, Params, Schedule};
use crate::policy::{NetworkData, NetworkInfo, Policy, PolicyHeader};
use crate::robot::{batch, Plant, RobotState};
use crate::task::plain::{PlainState, PLAIN_STATE_LEN};
use crate::task::Task;
use std::path::Path;

use crate::config::{Experiment, TaskKind};
use crate::evaluate::{Evaluation, Frame};
use crate::task::AnyTask;

/// A task rebuilt from a run's `params`: what the configuration's task builds, with what
/// the pictures need.
pub(crate) type ReplayTask = AnyTask;

impl AnyTask {
    /// The robot's plant (robot tasks).
    pub fn plant(&self) -> Option<&Plant> {
        match self {
            AnyTask::Pendulum(_) => None,
            AnyTask::Plain(t) => Some(&t.plant),
            AnyTask::Hierarchical(t) => Some(&t.base.plant),
        }
    }

    /// A learned hierarchical task with the upper level's plan fixed (a replay runs one
    /// trial with the networks of that plan); other tasks are returned as they are. A learned
    /// task needs a plan, and a plan needs a learned task.
    pub(crate) fn with_plan(
        self,
        plan: Option<crate::task::hierarchical::upper::Plan>,
        what: &str,
    ) -> crate::Result<Self> {
        match (self, plan) {
            (AnyTask::Hierarchical(t), plan) if t.upper.is_some() => {
                let up = t.upper.clone().expect("checked");
                let Some(plan) = plan.filter(|p| p.iter().all(|&a| a < up.candidates.len())) else {
                    return Err(crate::Error::bad(format!(
                        "{what}: a hierarchical-learned run needs the upper level's plan (one \
                         candidate index below {} per choice)",
                        up.candidates.len()
                    )));
                };
                let last = t.params.subgoals[crate::task::hierarchical::N_SUBTASKS - 1];
                let (goals, pairs) =
                    crate::task::hierarchical::upper::plan_subgoals(&up, plan, last);
                let n = t.n_pairs;
                Ok(AnyTask::Hierarchical(t.with_plan(goals, pairs, n)))
            }
            (rt, None) => Ok(rt),
            (_, Some(_)) => Err(crate::Error::bad(format!(
                "{what}: a plan is given, but the task has no learned upper level"
            ))),
        }
    }

    /// The sub-goal postures (θs1, θs2, θsp), rad (hierarchical; empty else).
    pub(crate) fn subgoals(&self) -> Vec<[f32; 3]> {
        match self {
            AnyTask::Hierarchical(t) => t.params.subgoals.to_vec(),
            _ => Vec::new(),
        }
    }
}

/// A section of `params`, or a message naming it.
fn section<T: serde::de::DeserializeOwned>(
    params: &serde_json::Value,
    key: &str,
    what: &str,
) -> crate::Result<T> {
    let v = params
        .get(key)
        .ok_or_else(|| crate::Error::bad(format!("{what}: params has no `{key}` section")))?;
    serde_json::from_value(v.clone())
        .map_err(|e| crate::Error::bad(format!("{what}: params.{key}: {e}")))
}

/// Rebuild the task and the learner's hot-path parameters from a run's `params`; `what`
/// names the source in messages.
pub(crate) fn rebuild(
    task: &str,
    params: &serde_json::Value,
    what: &str,
) -> crate::Result<(ReplayTask, Params)> {
    let Some(kind) = TaskKind::parse(task) else {
        return Err(crate::Error::bad(format!(
            "{what}: task `{task}` cannot be replayed (known: {})",
            TaskKind::ALL.map(TaskKind::name).join(", ")
        )));
    };
    let hyper: Hyper = section(params, "learner", what)?;
    let schedule: Schedule = section(params, "schedule", what)?;
    let mut e = Experiment::for_task(kind);
    e.learner = hyper.clone();
    for s in kind.sections() {
        match *s {
            "pendulum" => e.pendulum = section(params, s, what)?,
            "robot" => e.robot = section(params, s, what)?,
            "plain" => e.plain = section(params, s, what)?,
            "hierarchical" => e.hierarchical = section(params, s, what)?,
            "upper" => e.upper = section(params, s, what)?,
            _ => {}
        }
    }
    if kind == TaskKind::Pendulum {
        e.pendulum.validate()?;
    }
    let rt = kind.build(&e)?;
    let h = hyper.resolve(rt.as_task())?;
    Ok((rt, Params::new(&h, schedule)))
}

impl Frame {
    /// The robot's state (robot tasks: the plant state starts with a `PlainState`).
    pub fn robot(&self) -> Option<RobotState> {
        (self.plant.len() >= PLAIN_STATE_LEN).then(|| {
            bytemuck::pod_read_unaligned::<PlainState>(bytemuck::cast_slice(
                &self.plant[..PLAIN_STATE_LEN],
            ))
            .robot
        })
    }
}

/// A replayed trial.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The policy's header (run id, params, recorded evaluation).
    pub header: PolicyHeader,
    /// The rebuilt task.
    pub task: ReplayTask,
    /// Δt (s).
    pub dt: f64,
    /// The outcome of this replay.
    pub evaluation: Evaluation,
    /// Every control step, from the initial state on.
    pub frames: Vec<Frame>,
}

impl Replay {
    /// Whether this replay reproduced the evaluation recorded at the end of training: the same
    /// success and end, at the same time within one control step.
    pub fn matches_record(&self) -> bool {
        let (a, b) = (&self.evaluation, &self.header.evaluation);
        a.success == b.success && a.end == b.end && a.steps.abs_diff(b.steps) <= 1
    }
}

/// Check that saved networks fit the task: 2 per actor–critic pair, with its inputs and
/// outputs.
fn check_networks(
    task: &dyn Task,
    infos: &[NetworkInfo],
    networks: &[NetworkData],
) -> crate::Result<()> {
    let (d, na, pairs) = (task.obs_dim(), task.act_dim(), task.n_pairs());
    if infos.len() != 2 * pairs || networks.len() != infos.len() {
        return Err(crate::Error::bad(format!(
            "the policy holds {} networks; the {} task needs {}",
            infos.len(),
            task.name(),
            2 * pairs
        )));
    }
    for (k, i) in infos.iter().enumerate() {
        let n_out = if k % 2 == 0 { 1 } else { na };
        if i.dim as usize != d || i.n_out as usize != n_out {
            return Err(crate::Error::bad(format!(
                "network {}: {} inputs and {} outputs; the {} task needs {d} and {n_out}",
                i.name,
                i.dim,
                i.n_out,
                task.name()
            )));
        }
    }
    Ok(())
}

/// The actor of pair `pair` among saved networks (checked by [`check_networks`]).
fn saved_actor<'a>(
    task: &dyn Task,
    infos: &'a [NetworkInfo],
    networks: &'a [NetworkData],
    pair: usize,
) -> GsbfView<'a> {
    let (i, n) = (&infos[2 * pair + 1], &networks[2 * pair + 1]);
    GsbfView {
        shape: Shape {
            dim: task.obs_dim(),
            n_out: task.act_dim(),
            capacity: i.units as usize,
            periodic: i.periodic,
        },
        count: i.units as usize,
        centres: &n.centres,
        mu: &n.mu,
        weights: &n.weights,
    }
}

/// Evaluate fixed networks for one trial: the actor's output without noise, no learning
/// ([`crate::evaluate::episode`]), from the start of trial `eval_trial`.
/// `networks[2p]` is pair p's critic, `networks[2p + 1]` its actor. With `record`, every
/// state is returned as a [`Frame`].
pub(crate) fn evaluate(
    rt: &ReplayTask,
    p: &Params,
    infos: &[NetworkInfo],
    networks: &[NetworkData],
    seed: u32,
    eval_trial: u32,
    record: bool,
) -> crate::Result<(Evaluation, Vec<Frame>)> {
    let task = rt.as_task();
    check_networks(task, infos, networks)?;
    let actor = |pair: usize| saved_actor(task, infos, networks, pair);
    let max_units = infos.iter().map(|i| i.units as usize).max().unwrap_or(0);
    let mut basis = vec![0.0f32; max_units.max(1)];
    let mut state = vec![0.0f32; task.state_len()];
    task.reset(seed, eval_trial, &mut state);
    let mut frames = Vec::new();
    let evaluation = crate::evaluate::episode(
        task,
        p,
        &actor,
        &mut state,
        &mut basis,
        record.then_some(&mut frames),
    );
    Ok((evaluation, frames))
}

/// Assess a saved policy as training does ([`crate::evaluate::assess`], every start tried):
/// from x(0) and `starts` perturbed starts (default: the run's `schedule.eval_starts`), each
/// shifted by up to the run's `schedule.eval_perturb`.
pub fn assess_policy(
    policy: &Policy,
    starts: Option<u32>,
) -> crate::Result<crate::evaluate::Assessment> {
    let h = &policy.header;
    let what = format!("policy {}", h.run_id);
    let (rt, p) = rebuild(&h.task, &h.params, &what)?;
    let rt = rt.with_plan(h.plan, &what)?;
    let task = rt.as_task();
    check_networks(task, &h.networks, &policy.networks)?;
    let n = starts.unwrap_or(p.eval_starts);
    let states = crate::evaluate::starts(task, h.seed, n, p.eval_perturb);
    let actor = |pair: usize| saved_actor(task, &h.networks, &policy.networks, pair);
    let max_units = h
        .networks
        .iter()
        .map(|i| i.units as usize)
        .max()
        .unwrap_or(0);
    let mut basis = vec![0.0f32; max_units.max(1)];
    Ok(crate::evaluate::assess(
        task,
        &p,
        &actor,
        &states,
        &|_| {},
        &mut basis,
        true,
    ))
}

/// The networks of one learner as saved data (active units only).
pub(crate) fn networks_of(
    lay: &Layout,
    nets: &[f32],
    ctr: &Counters,
) -> (Vec<NetworkInfo>, Vec<NetworkData>) {
    let names = crate::results::network_names(lay.n_pairs);
    let mut infos = Vec::new();
    let mut data = Vec::new();
    for pair in 0..lay.n_pairs {
        for actor in [false, true] {
            let v = learner::network(lay, nets, ctr, pair, actor);
            let (k, dd, no) = (v.count, v.shape.dim, v.shape.n_out);
            let (centres, mu, weights) = v.packed();
            infos.push(NetworkInfo {
                name: names[2 * pair + actor as usize].clone(),
                dim: dd as u32,
                n_out: no as u32,
                periodic: v.shape.periodic,
                units: k as u32,
            });
            data.push(NetworkData {
                centres,
                mu,
                weights,
            });
        }
    }
    (infos, data)
}

/// At the end of a run: save learner's final networks as `DIR/policies/RUN_ID.policy`, with
/// the noise-free evaluation trial they give (returned, for the run record). The task is
/// rebuilt from the record's `params`, as a replay does.
pub(crate) fn save_final(
    dir: &Path,
    lay: &Layout,
    nets: &[f32],
    ctr: &Counters,
    rec: &crate::results::RunRecord,
) -> crate::Result<Evaluation> {
    let (infos, data) = networks_of(lay, nets, ctr);
    let what = format!("run {}", rec.run_id);
    let (rt, p) = rebuild(&rec.task, &rec.params, &what)?;
    let plan = rec.upper.as_ref().map(|u| u.plan);
    let rt = rt.with_plan(plan, &what)?;
    let (evaluation, _) = evaluate(&rt, &p, &infos, &data, rec.seed, ctr.trial, false)?;
    let policy = Policy {
        header: PolicyHeader {
            run_id: rec.run_id.clone(),
            task: rec.task.clone(),
            seed: rec.seed,
            config_hash: rec.config_hash.clone(),
            params: rec.params.clone(),
            version: env!("CARGO_PKG_VERSION").into(),
            trials: rec.trials,
            eval_trial: ctr.trial,
            subgoals: rt.subgoals(),
            plan,
            networks: infos,
            evaluation: evaluation.clone(),
        },
        networks: data,
    };
    policy.write(&crate::policy::policy_path(dir, &rec.run_id))?;
    Ok(evaluation)
}

/// Replay a policy: rebuild its task and run its evaluation trial again, recording every step.
pub(crate) fn replay_policy(policy: &Policy) -> crate::Result<Replay> {
    let h = &policy.header;
    let what = format!("policy {}", h.run_id);
    let (rt, p) = rebuild(&h.task, &h.params, &what)?;
    let rt = rt.with_plan(h.plan, &what)?;
    let (evaluation, frames) = evaluate(
        &rt,
        &p,
        &h.networks,
        &policy.networks,
        h.seed,
        h.eval_trial,
        true,
    )?;
    Ok(Replay {
        header: h.clone(),
        task: rt,
        dt: p.dt as f64,
        evaluation,
        frames,
    })
}

/// Replay run `run_id` of the run directory `dir` (its `policies/RUN_ID.policy`).
pub fn replay(dir: &Path, run_id: &str) -> crate::Result<Replay> {
    let path = crate::policy::policy_path(dir, run_id);
    if !path.exists() {
        let known = list_policies(dir);
        let hint = if known.is_empty() {
            format!(
                "{} holds no saved policies (train with --save-policies)",
                dir.display()
            )
        } else {
            format!("saved runs: {}", known.join(", "))
        };
        return Err(crate::Error::bad(format!(
            "--run {run_id}: no policy file {}; {hint}",
            path.display()
        )));
    }
    let policy = Policy::read(&path)?;
    // A file copied or renamed under another run's name would replay under its own id.
    if policy.header.run_id != run_id {
        return Err(crate::Error::bad(format!(
            "--run {run_id}: {} holds the policy of run {}, not {run_id} (the file name must \
             be the run id of its header)",
            path.display(),
            policy.header.run_id
        )));
    }
    replay_policy(&policy)
}

/// The run ids with a saved policy in `dir`, sorted.
pub fn list_policies(dir: &Path) -> Vec<String> {
    let mut out: Vec<String> = std::fs::read_dir(dir.join("policies"))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            e.file_name()
                .to_str()
                .and_then(|n| n.strip_suffix(".policy"))
                .map(str::to_string)
        })
        .collect();
    out.sort();
    out
}

/// The replay's trajectory as CSV. Robot tasks: the columns of `standup simulate` (torques of
/// the last sub-step), then the set-points `theta_d1,theta_d2` (rad) and `subtask`. The
/// pendulum: `t,theta,omega,u,subtask`.
pub fn trajectory_csv(r: &Replay) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    match (&r.task, r.task.plant()) {
        (AnyTask::Pendulum(_), _) | (_, None) => {
            s.push_str("t,theta,omega,u,subtask\n");
            for f in &r.frames {
                let _ = writeln!(
                    s,
                    "{:.4},{:.6},{:.6},{:.4},{}",
                    f.t,
                    crate::task::pendulum::wrap(f.plant[0]),
                    f.plant[1],
                    f.command.first().copied().unwrap_or(0.0),
                    f.subtask
                );
            }
        }
        (task, Some(plant)) => {
            let _ = writeln!(
                s,
                "t,{},theta_d1,theta_d2,subtask",
                crate::robot::CSV_COLUMNS
            );
            let base = match task {
                AnyTask::Plain(t) => t,
                AnyTask::Hierarchical(t) => &t.base,
                AnyTask::Pendulum(_) => unreachable!("handled above"),
            };
            for f in &r.frames {
                let st = f.robot().expect("robot task");
                let o = batch::observe(plant, &st);
                let sp = if f.step == 0 {
                    [o.theta1, o.theta2]
                } else {
                    base.set_points([f.command[0], f.command[1]])
                };
                let _ = writeln!(
                    s,
                    "{},{:.6},{:.6},{}",
                    crate::robot::csv_row(plant, &st, f.t),
                    sp[0],
                    sp[1],
                    f.subtask
                );
            }
        }
    }
    s
}
