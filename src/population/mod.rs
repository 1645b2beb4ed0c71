//! A population: many independent learners, stepped in lockstep over flat buffers.
//!
//! Every learner has the same [`Layout`], so its slices sit at a fixed stride in a few big
//! buffers (`nets`, `scratch`, `state`: f32; `counters`: [`Counters`], plain old data). A
//! backend advances every running learner a number of control steps per call; the CPU backend
//! ([`cpu`]) does it with threads, the GPU backend ([`gpu`]) the same step in WGSL over the same
//! buffers. Hyperparameters are per learner ([`Params`]), so one population can hold a sweep.
//! It may hold fewer learners than runs: its slots then take queued runs in turn, each as the
//! last one's learner finishes ([`Population::with_slots`], [`Population::refill`]).
//!
//! Results depend only on each learner's seed and parameters: noise is counter-based
//! ([`crate::rng`]), learners share nothing, and the unit-allocation scheduler runs on each
//! learner's own step count (every `chunk` steps), not on the call boundaries.

pub mod cpu;
pub mod gpu;
#[cfg(test)]
mod gpu_layout;

use crate::learner::{
    self, Counters, Hyper, Layout, LearnerMut, Params, Pending, Schedule, StepInfo, TrialEnd,
};
use crate::robot::lane::LANES;
use crate::task::{StepEnd, Task, Transition};
use serde::Serialize;

// A learned upper level's candidates and its final posture each hold an actor–critic pair.
const _: () = assert!(
    crate::task::hierarchical::upper::MAX_CANDIDATES + 1 == learner::MAX_PAIRS,
    "upper::MAX_CANDIDATES is one fewer than learner::MAX_PAIRS"
);

/// One learner to create: its seed, hyperparameters and schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnerSpec {
    /// Seed (the key of the learner's noise).
    pub seed: u32,
    /// Hyperparameters (resolved against the task on creation).
    pub hyper: Hyper,
    /// Trial budget and scheduling.
    pub schedule: Schedule,
}

/// Something that happened to a learner during a backend call.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "event")]
pub enum Event {
    /// A trial ended.
    TrialEnded {
        /// 0-based trial index.
        trial: u32,
        /// How.
        how: TrialEnd,
        /// Whether the success criterion was met.
        success: bool,
        /// Control steps of the run when the trial ended (the trial's length is the
        /// difference from the previous trial's).
        steps: u32,
        /// The trial's return ∫ r dt = Σ r_k Δt ([`Counters::trial_return`]).
        #[serde(rename = "return")]
        ret: f32,
        /// Units per network when the trial ended (critic 2p, actor 2p + 1). Not serialized:
        /// the trial log names them.
        #[serde(skip)]
        units: [u32; learner::MAX_NETS],
        /// The trial's peak head height and longest hold ([`crate::task::Task::progress`]).
        /// Not serialized: the trial log writes them in metres and seconds.
        #[serde(skip)]
        progress: Option<crate::task::Progress>,
    },
    /// A sub-task was completed; `subtask` is now active.
    SubtaskReached {
        /// 0-based trial index.
        trial: u32,
        /// The new active sub-task.
        subtask: u32,
        /// The trial's control step at which the completion test passed (1: its first step).
        step: u32,
    },
    /// A non-finite value appeared at this run step; the learner stopped.
    Diverged {
        /// Total control steps at divergence.
        step: u32,
    },
}

/// The population's buffers and per-learner parameters.
#[derive(Debug)]
pub struct Population<T: Task> {
    /// The task (parameters shared by all learners).
    pub task: T,
    /// Slice layout, the same for every learner.
    pub layout: Layout,
    /// Resolved hyperparameters per learner (for records).
    pub hypers: Vec<Hyper>,
    /// Hot-path parameters per learner.
    pub params: Vec<Params>,
    /// Networks and traces, `layout.nets_len()` per learner.
    pub nets: Vec<f32>,
    /// Basis scratch, `layout.scratch_len()` per learner.
    pub scratch: Vec<f32>,
    /// Plant, input, noise, allocation requests: `layout.state_len()` per learner.
    pub state: Vec<f32>,
    /// Counters, one block per learner.
    pub counters: Vec<Counters>,
    /// Events since the last [`Population::take_events`], per learner.
    pub events: Vec<Vec<Event>>,
    /// Per-step traces, per learner (off unless the driver turns a slot's on; the CPU
    /// backend records them, [`crate::trace`]).
    pub tracers: Vec<crate::trace::Tracer>,
    /// The run of the queue each slot holds (its index there; [`Population::with_slots`]).
    pub run_of: Vec<usize>,
    /// Every run the slots hold in turn, resolved, in queue order.
    queue: Vec<Queued>,
    /// The queue's next run to start.
    next: usize,
}

/// A run of a population's queue, resolved against the task.
#[derive(Debug)]
struct Queued {
    seed: u32,
    hyper: Hyper,
    params: Params,
}

impl<T: Task> Population<T> {
    /// Build a population: validates every learner's hyperparameters against the task.
    pub fn new(task: T, learners: &[LearnerSpec]) -> crate::Result<Self> {
        Self::with_slots(task, learners, learners.len())
    }

    /// A population of `slots` learners (at most `queue.len()`) through which every run of
    /// `queue` passes in order (0 slots are taken as 1): the first `slots` start now, and [`Population::refill`] puts
    /// the next one into a slot whose learner has finished. Validates every queued run, and
    /// lays the buffers out for all of them, so any run fits any slot.
    pub fn with_slots(task: T, queue: &[LearnerSpec], slots: usize) -> crate::Result<Self> {
        let slots = slots.clamp(1, queue.len().max(1)).min(queue.len());
        let mut resolved = Vec::with_capacity(queue.len());
        for s in queue {
            let h = s.hyper.resolve(&task)?;
            s.schedule.validate()?;
            resolved.push(Queued {
                seed: s.seed,
                params: Params::new(&h, s.schedule),
                hyper: h,
            });
        }
        let kc = resolved
            .iter()
            .map(|q| q.hyper.k_max_critic)
            .max()
            .unwrap_or(1) as usize;
        let ka = resolved
            .iter()
            .map(|q| q.hyper.k_max_actor)
            .max()
            .unwrap_or(1) as usize;
        // Self-imitation keeps a record of each trial: as many steps as the longest trial.
        let traj = resolved
            .iter()
            .filter(|q| q.params.imitate > 0.0)
            .map(|q| (task.trial_seconds() / q.params.dt).ceil() as usize + 2)
            .max()
            .unwrap_or(0);
        let layout = Layout::new(&task, kc, ka)?.with_trajectory(traj);
        let n = slots;
        let mut pop = Population {
            task,
            layout,
            hypers: resolved[..n].iter().map(|q| q.hyper.clone()).collect(),
            params: resolved[..n].iter().map(|q| q.params).collect(),
            nets: vec![0.0; n * layout.nets_len()],
            scratch: vec![0.0; n * layout.scratch_len()],
            state: vec![0.0; n * layout.state_len()],
            counters: vec![Counters::default(); n],
            events: (0..n).map(|_| Vec::with_capacity(16)).collect(),
            tracers: vec![crate::trace::Tracer::default(); n],
            run_of: (0..n).collect(),
            queue: resolved,
            next: n,
        };
        for i in 0..n {
            let seed = pop.queue[i].seed;
            learner::init(&mut pop.learner_mut(i), seed);
        }
        Ok(pop)
    }

    /// Runs of the queue not yet in a slot.
    pub fn pending(&self) -> usize {
        self.queue.len() - self.next
    }

    /// Every run of the queue (those in the slots, done and to come), in queue order: what
    /// a backend sizes itself for.
    pub fn queued_params(&self) -> impl Iterator<Item = &Params> {
        self.queue.iter().map(|q| &q.params)
    }

    /// Put the next queued run into slot i, whose learner has finished, exactly as
    /// [`Population::with_slots`] starts a run: its hyperparameters, zeroed slices and
    /// counters, its seed, no events. Returns the run's index in the queue, or None (and
    /// changes nothing) when the queue is empty. A backend that keeps the buffers elsewhere
    /// must be told ([`Backend::replace_learner`]).
    pub fn refill(&mut self, i: usize) -> Option<usize> {
        debug_assert!(self.finished(i), "slot {i} still runs");
        let k = self.next;
        let q = self.queue.get(k)?;
        self.next += 1;
        self.hypers[i] = q.hyper.clone();
        self.params[i] = q.params;
        self.run_of[i] = k;
        self.events[i].clear();
        self.tracers[i] = crate::trace::Tracer::default();
        let seed = q.seed;
        learner::init(&mut self.learner_mut(i), seed);
        Some(k)
    }

    /// Number of learners.
    pub fn len(&self) -> usize {
        self.counters.len()
    }

    /// Whether the population is empty.
    pub fn is_empty(&self) -> bool {
        self.counters.is_empty()
    }

    /// Learner i's slices.
    pub fn learner_mut(&mut self, i: usize) -> LearnerMut<'_> {
        let l = &self.layout;
        let (n, s, st) = (l.nets_len(), l.scratch_len(), l.state_len());
        LearnerMut {
            nets: &mut self.nets[i * n..(i + 1) * n],
            scratch: &mut self.scratch[i * s..(i + 1) * s],
            state: &mut self.state[i * st..(i + 1) * st],
            ctr: &mut self.counters[i],
        }
    }

    /// Learner i's networks and traces.
    pub fn nets_of(&self, i: usize) -> &[f32] {
        let n = self.layout.nets_len();
        &self.nets[i * n..(i + 1) * n]
    }

    /// Overwrite words `offset..offset + words.len()` of learner i's plant state (a
    /// scheduler's plan, between backend calls; see [`Backend::write_plant`]). Returns where
    /// they start in [`Population::state`].
    pub fn write_plant(&mut self, i: usize, offset: usize, words: &[f32]) -> usize {
        let o = i * self.layout.state_len() + offset;
        self.state[o..o + words.len()].copy_from_slice(words);
        o
    }

    /// Whether learner i has finished (succeeded, budget spent or diverged).
    pub(crate) fn finished(&self, i: usize) -> bool {
        self.counters[i].status != learner::status::RUNNING
    }

    /// Whether every learner has finished.
    pub fn all_finished(&self) -> bool {
        (0..self.len()).all(|i| self.finished(i))
    }

    /// Take the events of every learner (the buffers keep their capacity).
    pub fn take_events(&mut self) -> Vec<(usize, Event)> {
        let mut out = Vec::new();
        for (i, ev) in self.events.iter_mut().enumerate() {
            out.extend(ev.drain(..).map(|e| (i, e)));
        }
        out
    }
}

/// Something that advances a population.
pub trait Backend<T: Task> {
    /// `"cpu"` or `"gpu"`.
    fn name(&self) -> &'static str;
    /// What it runs on, e.g. `"cpu: 2 threads"`.
    fn adapter(&self) -> String;
    /// Advance every running learner by up to `steps` control steps.
    fn run(&mut self, pop: &mut Population<T>, steps: u32);
    /// Learner i's networks and traces as they are now (a backend that keeps them elsewhere,
    /// such as the GPU's, reads them back).
    fn learner_nets(&self, pop: &Population<T>, i: usize) -> Vec<f32> {
        pop.nets_of(i).to_vec()
    }
    /// Overwrite words `offset..offset + words.len()` of learner i's plant state, between
    /// calls (a scheduler's plan). A backend that keeps the state elsewhere writes it there too.
    fn write_plant(&mut self, pop: &mut Population<T>, i: usize, offset: usize, words: &[f32]) {
        pop.write_plant(i, offset, words);
    }
    /// End learner i's run with `status` between calls (a driver's decision, e.g.
    /// `learner::status::LEARNED`). A backend that keeps the counters elsewhere writes them
    /// there too.
    fn finish(&mut self, pop: &mut Population<T>, i: usize, status: u32) {
        pop.counters[i].status = status;
    }
    /// Slot i now holds another run ([`Population::refill`]): a backend that keeps the
    /// buffers elsewhere writes that learner's parameters, networks, scratch, state and
    /// counters there too.
    fn replace_learner(&mut self, _pop: &mut Population<T>, _i: usize) {}
    /// The adapter's device type, for a GPU backend.
    fn device_type(&self) -> Option<wgpu::DeviceType> {
        None
    }
    /// Bring every buffer the backend keeps elsewhere back into `pop`, so that another backend
    /// can go on from here (a GPU reads them back).
    fn download(&mut self, _pop: &mut Population<T>) {}
    /// An error when the last [`Backend::run`] could not do its work and the population's
    /// results are wrong from there on (a software adapter's loop limit); checked by the driver
    /// after every call.
    fn fault(&self) -> crate::Result<()> {
        Ok(())
    }
}

/// Advance one learner by up to `steps` control steps, applying its allocation requests every
/// `chunk` steps of its own step count and recording events. Shared by the CPU backend (as
/// [`run_group`]) and single-learner tools; this is the reference for the GPU kernel's
/// per-learner loop.
pub fn run_learner<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
    events: &mut Vec<Event>,
    steps: u32,
) {
    run_group(
        task,
        lay,
        std::slice::from_ref(p),
        std::slice::from_mut(l),
        std::slice::from_mut(events),
        &mut [],
        steps,
    );
}

/// [`run_learner`] for a group of up to [`LANES`] learners in lockstep: each control step,
/// every learner's networks up to its command ([`learner::step_begin`]), then their robots
/// side by side ([`Task::advance_many`]: one vector lane each), then every learner's
/// updates ([`learner::step_end`]). Each learner gets the results, events and stops
/// [`run_learner`] gives it alone; a stopped learner leaves the group.
pub fn run_group<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    params: &[Params],
    ls: &mut [LearnerMut],
    events: &mut [Vec<Event>],
    tracers: &mut [crate::trace::Tracer],
    steps: u32,
) {
    let n = ls.len();
    assert!(n <= LANES, "a group of {n} learners (at most {LANES})");
    let mut live = [false; LANES];
    live[..n].fill(true);
    let none = Transition {
        reward: 0.0,
        end: StepEnd::Running,
        success: false,
    };
    let mut pending: [Option<Pending>; LANES] = [None; LANES];
    let mut trial = [0u32; LANES];
    for _ in 0..steps {
        for i in 0..n {
            pending[i] = None;
            if live[i] {
                trial[i] = ls[i].ctr.trial;
                pending[i] = learner::step_begin(task, lay, &params[i], &mut ls[i]);
                live[i] = pending[i].is_some();
            }
        }
        let Some(first) = (0..n).find(|&i| live[i]) else {
            break;
        };
        let mut tr = [none; LANES];
        {
            let mut states: [&mut [f32]; LANES] = std::array::from_fn(|_| &mut [][..]);
            let mut actions: [&[f32]; LANES] = [&[]; LANES];
            let mut subtasks = [0usize; LANES];
            let mut m = 0;
            for (i, l) in ls.iter_mut().enumerate() {
                if let Some(p) = &pending[i] {
                    states[m] = &mut l.state[..lay.plant_len];
                    actions[m] = &p.command()[..lay.n_act];
                    subtasks[m] = p.subtask();
                    m += 1;
                }
            }
            let dt = params[first].dt;
            if (0..n).all(|i| !live[i] || params[i].dt == dt) {
                task.advance_many(&mut states[..m], &actions[..m], &subtasks[..m], dt, &mut tr);
            } else {
                let dts = (0..n).filter(|&i| live[i]).map(|i| params[i].dt);
                for (k, dt) in dts.enumerate() {
                    tr[k] = task.advance(states[k], actions[k], subtasks[k], dt);
                }
            }
        }
        let mut m = 0;
        for i in 0..n {
            let Some(pend) = pending[i].as_mut() else {
                continue;
            };
            let (p, l) = (&params[i], &mut ls[i]);
            let info = learner::step_end(task, lay, p, l, pend, tr[m]);
            m += 1;
            if let Some(t) = tracers.get_mut(i).filter(|t| t.wants(trial[i])) {
                let step = l.ctr.step.saturating_sub(1);
                t.record(trial[i], step, pend.subtask() as u32, &info, &*l.ctr);
            }
            live[i] = record_step(task, lay, p, l, &mut events[i], trial[i], &info);
        }
    }
}

/// A step's events and bookkeeping ([`run_learner`]); false when the learner stops here.
fn record_step<T: Task + ?Sized>(
    task: &T,
    lay: &Layout,
    p: &Params,
    l: &mut LearnerMut,
    events: &mut Vec<Event>,
    trial: u32,
    info: &StepInfo,
) -> bool {
    if l.ctr.status == learner::status::DIVERGED {
        events.push(Event::Diverged {
            step: l.ctr.diverged_at,
        });
        return false;
    }
    if let Some(subtask) = info.subtask_reached {
        events.push(Event::SubtaskReached {
            trial,
            subtask,
            step: l.ctr.step,
        });
    }
    if let Some((how, success)) = info.trial_end {
        events.push(Event::TrialEnded {
            trial,
            how,
            success,
            steps: l.ctr.total_steps,
            ret: l.ctr.trial_return,
            units: l.ctr.units,
            progress: task.progress(&l.state[..lay.plant_len]),
        });
    }
    if l.ctr.total_steps % p.chunk == 0 {
        learner::apply_allocations(lay, p, l);
    }
    if l.ctr.status != learner::status::RUNNING {
        return false;
    }
    // A planned task waits for its scheduler to write the next trial's plan, and a learner
    // due for a greedy evaluation waits for its driver.
    !(info.trial_end.is_some() && (task.planned() || p.eval_due(l.ctr.trial)))
}
