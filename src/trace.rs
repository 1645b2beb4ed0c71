//! Per-step traces of chosen runs and trials (`standup train --trace SEEDS --trace-trials
//! TRIALS`): what the learner saw, valued, commanded and changed at every control step, into
//! `DIR/trace.csv` beside `trials.jsonl`, for taking a failing run apart
//! (`standup plot` charts it; docs/learning.md reads it).
//!
//! A traced learner runs on the CPU backend, whose step ([`crate::population::run_group`])
//! copies each traced step's values into its slot's [`Tracer`]; the driver drains the rows
//! after every backend call and writes them. Tracing changes nothing a run computes: its
//! records are those of an untraced run.

use crate::learner::{StepInfo, MAX_ACT, MAX_DIM, MAX_NETS};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Which runs and trials to trace: runs by seed, trials by their 0-based index (as in
/// `trials.jsonl`); `trials` None traces every trial.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TraceSpec {
    /// Seeds of the traced runs.
    pub seeds: Vec<u32>,
    /// Trials traced (sorted); None: all.
    pub trials: Option<Arc<Vec<u32>>>,
}

impl TraceSpec {
    /// `--trace SEEDS` and `--trace-trials TRIALS`: comma-separated numbers and half-open
    /// ranges `A..B` (`0,3`, `0..4`, `0,10..20,99`); a lone number is itself (not a count).
    pub fn parse(seeds: &str, trials: Option<&str>) -> crate::Result<TraceSpec> {
        let seeds = parse_set("--trace", seeds)?;
        let trials = match trials {
            None => None,
            Some(t) => Some(Arc::new(parse_set("--trace-trials", t)?)),
        };
        Ok(TraceSpec { seeds, trials })
    }

    /// The tracer of a slot holding the run with `seed`.
    pub(crate) fn tracer(spec: Option<&TraceSpec>, seed: u32) -> Tracer {
        let trials = match spec {
            Some(s) if s.seeds.contains(&seed) => match &s.trials {
                None => TraceTrials::All,
                Some(t) => TraceTrials::Some(t.clone()),
            },
            _ => TraceTrials::Off,
        };
        Tracer {
            trials,
            rows: Vec::new(),
        }
    }
}

/// Most numbers one `--trace` or `--trace-trials` set may hold.
const MAX_SET: u64 = 10_000_000;

/// A sorted set of numbers written as `0,3`, `0..4` or `0,10..20,99` (`flag` names it in a
/// message).
fn parse_set(flag: &str, s: &str) -> crate::Result<Vec<u32>> {
    let bad = || {
        crate::Error::bad(format!(
            "{flag} {s}: expected numbers and half-open ranges A..B with A < B, separated by \
             commas (e.g. 0,3 or 0..4 or 0,10..20,99)"
        ))
    };
    let mut out = Vec::new();
    for item in s.split(',') {
        let item = item.trim();
        if let Some((a, b)) = item.split_once("..") {
            let a: u32 = a.trim().parse().map_err(|_| bad())?;
            let b: u32 = b.trim().parse().map_err(|_| bad())?;
            if a >= b {
                return Err(bad());
            }
            if out.len() as u64 + (b - a) as u64 > MAX_SET {
                return Err(crate::Error::bad(format!(
                    "{flag} {s}: more than {MAX_SET} numbers"
                )));
            }
            out.extend(a..b);
        } else {
            out.push(item.parse().map_err(|_| bad())?);
        }
    }
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Which trials of a slot's run are traced.
#[derive(Debug, Clone, Default, PartialEq)]
pub enum TraceTrials {
    /// None: the run is not traced.
    #[default]
    Off,
    /// Every trial.
    All,
    /// These trials (sorted).
    Some(Arc<Vec<u32>>),
}

/// One slot's trace: which trials it records, and the rows since the driver last took them.
#[derive(Debug, Clone, Default)]
pub struct Tracer {
    /// The trials to record.
    pub trials: TraceTrials,
    /// Recorded steps not yet written.
    pub rows: Vec<TraceRow>,
}

impl Tracer {
    /// Whether the slot's run is traced at all.
    pub fn on(&self) -> bool {
        self.trials != TraceTrials::Off
    }

    /// Whether trial `trial` is recorded.
    #[inline]
    pub fn wants(&self, trial: u32) -> bool {
        match &self.trials {
            TraceTrials::Off => false,
            TraceTrials::All => true,
            TraceTrials::Some(t) => t.binary_search(&trial).is_ok(),
        }
    }

    /// Record one step: `info` of step `step` (0-based, within the trial) of `trial`, with
    /// the learner's counters after it.
    #[inline]
    pub(crate) fn record(
        &mut self,
        trial: u32,
        step: u32,
        subtask: u32,
        info: &StepInfo,
        ctr: &crate::learner::Counters,
    ) {
        self.rows.push(TraceRow {
            trial,
            step,
            subtask,
            info: *info,
            units: ctr.units,
            refused: ctr.refused,
            request: ctr.request,
        });
    }
}

/// One traced control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// 0-based trial.
    pub trial: u32,
    /// 0-based control step within the trial (x_k is the state at t = step · Δt).
    pub step: u32,
    /// The sub-task active at x_k.
    pub subtask: u32,
    /// The step's values.
    pub info: StepInfo,
    /// Units per network after the step (critic 2p, actor 2p + 1).
    pub units: [u32; MAX_NETS],
    /// Allocation requests refused at capacity so far, per network.
    pub refused: [u32; MAX_NETS],
    /// Allocation requests pending after the step (added at the end of the chunk), per
    /// network.
    pub request: [u32; MAX_NETS],
}

/// The columns of `trace.csv`, for a task with input dimension `dim`, `n_act` actions and
/// `n_pairs` actor–critic pairs.
pub fn columns(dim: usize, n_act: usize, n_pairs: usize) -> Vec<String> {
    let mut c: Vec<String> = ["run_id", "seed", "trial", "step", "t", "subtask", "pair"]
        .map(String::from)
        .to_vec();
    c.extend((1..=dim).map(|i| format!("x{i}")));
    c.extend(
        ["reward", "v", "v_next", "delta", "sigma", "share"]
            .iter()
            .map(|s| s.to_string()),
    );
    for j in 1..=n_act {
        c.push(format!("a{j}"));
    }
    for j in 1..=n_act {
        c.push(format!("noise{j}"));
    }
    for j in 1..=n_act {
        c.push(format!("z{j}"));
    }
    for j in 1..=n_act {
        c.push(format!("s{j}"));
    }
    c.push("delta_actor".into());
    c.push("actor_step".into());
    let names = crate::results::network_names(n_pairs);
    for prefix in ["units", "refused", "request"] {
        c.extend(names.iter().map(|n| format!("{prefix}_{n}")));
    }
    c
}

/// `DIR/trace.csv`, appended row by row (with a header when the file is new).
pub(crate) struct TraceWriter {
    w: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    dim: usize,
    n_act: usize,
    n_nets: usize,
}

impl TraceWriter {
    /// Open (or create) `path` for a task of these dimensions.
    pub(crate) fn open(
        path: &Path,
        dim: usize,
        n_act: usize,
        n_pairs: usize,
    ) -> crate::Result<TraceWriter> {
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| crate::Error::io(path, e))?;
        let empty = f.metadata().map(|m| m.len() == 0).unwrap_or(true);
        let mut w = TraceWriter {
            w: std::io::BufWriter::new(f),
            path: path.to_path_buf(),
            dim,
            n_act,
            n_nets: 2 * n_pairs,
        };
        if empty {
            let header = columns(dim, n_act, n_pairs).join(",");
            writeln!(w.w, "{header}").map_err(|e| crate::Error::io(path, e))?;
        }
        Ok(w)
    }

    /// Write the rows of the run `run_id` (seed `seed`, the learner's parameters `p`).
    pub(crate) fn write(
        &mut self,
        run_id: &str,
        seed: u32,
        p: &crate::learner::Params,
        rows: &[TraceRow],
    ) -> crate::Result<()> {
        let path = self.path.clone();
        for r in rows {
            self.row(run_id, seed, p, r)
                .map_err(|e| crate::Error::io(&path, e))?;
        }
        Ok(())
    }

    fn row(
        &mut self,
        run_id: &str,
        seed: u32,
        p: &crate::learner::Params,
        r: &TraceRow,
    ) -> std::io::Result<()> {
        let (dt, squash) = (p.dt, p.squash);
        let i = &r.info;
        let d = &i.detail;
        let w = &mut self.w;
        write!(
            w,
            "{run_id},{seed},{},{},{},{},{}",
            r.trial,
            r.step,
            r.step as f32 * dt,
            r.subtask,
            d.pair
        )?;
        for x in &d.x[..self.dim.min(MAX_DIM)] {
            write!(w, ",{x}")?;
        }
        write!(
            w,
            ",{},{},{},{},{},{}",
            i.reward, i.v, i.v_next, i.delta, i.sigma, d.share
        )?;
        let na = self.n_act.min(MAX_ACT);
        let z: [f32; MAX_ACT] = std::array::from_fn(|j| d.a[j] + i.sigma * d.noise[j]);
        let z = &z[..na];
        for a in &d.a[..na] {
            write!(w, ",{a}")?;
        }
        for n in &d.noise[..na] {
            write!(w, ",{n}")?;
        }
        for z in z {
            write!(w, ",{z}")?;
        }
        for z in z {
            write!(w, ",{}", crate::learner::squash_with(squash, *z))?;
        }
        let noise_norm = d.noise[..na].iter().map(|n| n * n).sum::<f32>().sqrt();
        // The actor's step ‖Δw‖ = η_A Δt |δ_A| ‖n‖ ‖b^A‖, with ‖b^A‖ ≤ 1 left out.
        let step = p.eta_a * dt * d.delta_actor.abs() * noise_norm;
        write!(w, ",{},{step}", d.delta_actor)?;
        for arr in [&r.units, &r.refused, &r.request] {
            for v in &arr[..self.n_nets.min(MAX_NETS)] {
                write!(w, ",{v}")?;
            }
        }
        writeln!(w)
    }

    /// Flush what was written.
    pub(crate) fn flush(&mut self) -> crate::Result<()> {
        self.w.flush().map_err(|e| crate::Error::io(&self.path, e))
    }
}
