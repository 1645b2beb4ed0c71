//! The GPU backend: the learner step in WGSL (`shaders/step.wgsl` and the files it includes),
//! over the population's own buffers, one invocation per learner.
//!
//! [`GpuBackend::new`] uploads a population's buffers once; each [`Backend::run`] is one
//! submission that advances every learner up to `steps` control steps (a few dispatches of
//! [`GpuBackend::set_steps_per_dispatch`] steps each) with the same per-learner
//! loop as [`super::run_learner`] (allocations every `chunk` steps of the learner's own step
//! count), then reads back only the counters and a short per-learner event list, which it
//! appends to `pop.events` as the CPU backend does. Networks, traces and plant states stay on
//! the device: [`GpuBackend::sync_to_host`] downloads them (for tests, records, saving), and
//! [`GpuBackend::upload`] sends host changes back.
//!
//! Per-learner hyperparameters sit in a storage buffer and the task in a uniform, so one
//! pipeline, built once, serves a whole sweep, centre and shape learning (η_c, η_M)
//! included. Fixed-grid networks (`learner.basis = "grid"`) are CPU-only: such learners are
//! refused with an error naming them.
//!
//! Event encoding (per learner: a header of the event count and the steps done in the call,
//! then 23 words per event: kind, six arguments, the 16 unit counts): kind 1 = trial ended
//! (trial, how | success << 8 | has-progress << 9, total steps, the return's f32 bits, the
//! peak head's f32 bits, the longest hold in steps), 2 = sub-task reached (trial, sub-task,
//! the trial's step), 3 = diverged (total steps). A learner stops early within a call when
//! its event list is nearly full (at most [`EVENT_CAPACITY`] per call); the next call goes on
//! from there.

use super::loop_budget;
use super::{Backend, Event, Population};
use crate::gpu::GpuContext;
use crate::learner::{Counters, Layout, Params, TrialEnd, MAX_DIM};
use crate::robot::{Plant, RobotState};
use crate::task::hierarchical::{FinalRule, Hierarchical, N_SUBTASKS};
use crate::task::pendulum::Pendulum;
use crate::task::plain::Plain;
use crate::task::Task;
use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

/// Events one learner can record per call (`EVENT_CAPACITY` in `shaders/buffers.wgsl`).
pub const EVENT_CAPACITY: usize = 15;
/// u32 words of one learner's event header: event count, steps done in the current call.
const EVENT_HEADER: usize = 2;
/// u32 words of one learner's event list.
/// Words per event: kind, six arguments, the learner's unit counts at the event.
const EVENT_WORDS: usize = 7 + crate::learner::MAX_NETS;
pub const EVENT_STRIDE: usize = EVENT_HEADER + EVENT_WORDS * EVENT_CAPACITY;
const _: () = assert!(EVENT_STRIDE == 347, "EVENT_STRIDE in shaders/buffers.wgsl");
/// Bit of an event list's count word: the dispatch's loops were cut short (the kernel's
/// canary, [`loop_budget`]).
const CUT_SHORT: u32 = 1 << 31;
/// Default control steps per dispatch (see [`GpuBackend::set_steps_per_dispatch`]).
pub const STEPS_PER_DISPATCH: u32 = 10;
/// Learners per workgroup of the learner kernels.
pub const WORKGROUP: u32 = 64;

/// Which task the shader runs (`TASK_*` in `shaders/task.wgsl`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum TaskKind {
    Pendulum = 0,
    Plain = 1,
    Hierarchical = 2,
}

/// The task and the buffer layout, as the shader's uniform `tc` (`TaskConsts` in
/// `shaders/buffers.wgsl`, field by field).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct TaskConsts {
    pub plant: Plant,
    /// x(0) of the robot tasks as raw words (a [`RobotState`] is 22).
    pub start: [u32; 24],
    /// (θs1, θs2, θsp, unused) per sub-task.
    pub subgoals: [[f32; 4]; 3],
    pub action_mid: [f32; 4],
    pub action_half: [f32; 4],
    /// Robot tasks: set-point map (hip, knee, unused, unused).
    pub set_point_mid: [f32; 4],
    pub set_point_up: [f32; 4],
    pub set_point_down: [f32; 4],
    pub kind: u32,
    pub n_pairs: u32,
    pub n_subtasks: u32,
    pub dim: u32,
    pub n_act: u32,
    pub plant_len: u32,
    pub substeps: u32,
    pub periodic: u32,
    pub steps: u32,
    pub critic_cap: u32,
    pub actor_cap: u32,
    pub critic_len: u32,
    pub actor_len: u32,
    pub pair_len: u32,
    pub nets_len: u32,
    pub scratch_len: u32,
    pub state_len: u32,
    pub mass: f32,
    pub length: f32,
    pub gravity: f32,
    pub friction: f32,
    pub u_max: f32,
    pub trial_seconds: f32,
    pub over_rotation: f32,
    pub upright: f32,
    pub hold_seconds: f32,
    pub theta0: f32,
    pub stand_height: f32,
    pub inv_length: f32,
    pub stand_seconds: f32,
    pub sigma_s: f32,
    pub completion_reward: f32,
    pub n_learners: u32,
    pub call_steps: u32,
    /// 1 when a scheduler writes each trial's plan ([`Task::planned`]).
    pub planned: u32,
    /// σ_s of the final sub-task's reward.
    pub final_sigma_s: f32,
    /// 1: the final sub-task's success rule is the head height (`FinalRule::Head`).
    pub head_success: u32,
    /// [`Layout::traj_steps`]: the steps of a trial's record in the scratch.
    pub traj_steps: u32,
    pub _pad: [u32; 2],
}

/// A learner's [`Params`] as the shader reads them (`LearnerParams` in `shaders/buffers.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuParams {
    pub dt: f32,
    pub tau: f32,
    pub kappa: f32,
    pub eta_v: f32,
    pub eta_a: f32,
    pub sigma0: f32,
    pub noise_a: f32,
    pub v0: f32,
    pub v1: f32,
    pub v_fail: f32,
    pub delta_max: f32,
    pub e_max: f32,
    pub a_min: f32,
    pub zero_new_weight: u32,
    pub k_max_critic: u32,
    pub k_max_actor: u32,
    pub trials: u32,
    pub stop_at_success: u32,
    pub chunk: u32,
    pub v_init: f32,
    pub squash: u32,
    pub eta_c: f32,
    pub eta_m: f32,
    pub actor_delta_max: f32,
    pub actor_sigma_scaled: u32,
    pub completion_bootstrap: u32,
    /// [`crate::learner::Schedule::eval_every`]: a learner waits at the end of every such
    /// trial for its driver's greedy evaluation.
    pub eval_every: u32,
    /// η_I of the self-imitation (0: off) and its passes ([`crate::learner::Hyper::imitate`]).
    pub imitate: f32,
    pub imitate_epochs: u32,
    pub mu: [f32; MAX_DIM],
}

impl GpuParams {
    /// From the hot-path parameters.
    pub fn new(p: &Params) -> GpuParams {
        GpuParams {
            dt: p.dt,
            tau: p.tau,
            kappa: p.kappa,
            eta_v: p.eta_v,
            eta_a: p.eta_a,
            sigma0: p.sigma0,
            noise_a: p.noise_a,
            v0: p.v0,
            v1: p.v1,
            v_fail: p.v_fail,
            delta_max: p.delta_max,
            e_max: p.e_max,
            a_min: p.a_min,
            zero_new_weight: p.zero_new_weight as u32,
            k_max_critic: p.k_max_critic,
            k_max_actor: p.k_max_actor,
            trials: p.schedule.trials,
            stop_at_success: p.schedule.stop_at_success as u32,
            chunk: p.schedule.chunk,
            v_init: p.v_init,
            squash: p.squash,
            eta_c: p.eta_c,
            eta_m: p.eta_m,
            actor_delta_max: p.actor_delta_max,
            actor_sigma_scaled: p.actor_sigma_scaled as u32,
            completion_bootstrap: p.completion_bootstrap as u32,
            eval_every: p.schedule.eval_every,
            imitate: p.imitate,
            imitate_epochs: p.imitate_epochs,
            mu: p.mu,
        }
    }
}

/// A task the GPU backend can run: its kind and constants, written into [`TaskConsts`]
/// (the layout fields are filled by the backend).
pub trait GpuTask: Task {
    /// Fill the task's part of the uniform.
    fn task_consts(&self, c: &mut TaskConsts);
}

impl GpuTask for Pendulum {
    fn task_consts(&self, c: &mut TaskConsts) {
        c.kind = TaskKind::Pendulum as u32;
        c.substeps = self.substeps;
        c.mass = self.mass;
        c.length = self.length;
        c.gravity = self.gravity;
        c.friction = self.friction;
        c.u_max = self.u_max;
        c.trial_seconds = self.trial_seconds;
        c.over_rotation = self.over_rotation;
        c.upright = self.upright;
        c.hold_seconds = self.hold_seconds;
        c.theta0 = self.theta0;
    }
}

impl GpuTask for Plain {
    fn task_consts(&self, c: &mut TaskConsts) {
        c.kind = TaskKind::Plain as u32;
        c.plant = self.plant;
        let words: &[u32] = bytemuck::cast_slice(std::slice::from_ref(&self.start));
        c.start[..words.len()].copy_from_slice(words);
        c.substeps = self.substeps();
        let p = &self.params;
        c.set_point_mid[..2].copy_from_slice(&[p.hip_mid, p.knee_mid]);
        c.set_point_up[..2].copy_from_slice(&[p.hip_up, p.knee_up]);
        c.set_point_down[..2].copy_from_slice(&[p.hip_down, p.knee_down]);
        c.trial_seconds = self.params.trial_seconds;
        c.stand_seconds = self.params.stand_seconds;
        // The same f32 operations as `Plain::new`.
        let l = self.robot.total_length() as f32;
        c.stand_height = self.params.stand_fraction * l;
        c.inv_length = 1.0 / l;
    }
}

impl GpuTask for Hierarchical {
    fn task_consts(&self, c: &mut TaskConsts) {
        self.base.task_consts(c);
        c.kind = TaskKind::Hierarchical as u32;
        for k in 0..N_SUBTASKS {
            c.subgoals[k][..3].copy_from_slice(&self.params.subgoals[k]);
            c.subgoals[k][3] = f32::from_bits(self.pairs[k]);
        }
        c.planned = self.planned() as u32;
        c.sigma_s = self.params.sigma_s;
        c.final_sigma_s = self.params.final_sigma();
        c.head_success = (self.params.success == FinalRule::Head) as u32;
        c.completion_reward = self.params.completion_reward;
    }
}

/// The task uniform for a population's task and layout.
pub fn task_consts<T: GpuTask>(task: &T, lay: &Layout, n: usize) -> TaskConsts {
    let mut c = TaskConsts::zeroed();
    task.task_consts(&mut c);
    for j in 0..lay.n_act {
        let (m, h) = task.action_map(j);
        c.action_mid[j] = m;
        c.action_half[j] = h;
    }
    let (c0, t0, a0) = lay.pair_offsets(0);
    let pair_len = if lay.n_pairs > 1 {
        lay.pair_offsets(1).0
    } else {
        lay.nets_len()
    };
    debug_assert_eq!(
        (c0, t0 - c0, a0 - t0),
        (0, lay.critic.len(), lay.critic.capacity)
    );
    c.n_pairs = lay.n_pairs as u32;
    c.n_subtasks = lay.n_subtasks as u32;
    c.dim = lay.dim as u32;
    c.n_act = lay.n_act as u32;
    c.plant_len = lay.plant_len as u32;
    c.periodic = lay.critic.periodic;
    c.critic_cap = lay.critic.capacity as u32;
    c.actor_cap = lay.actor.capacity as u32;
    c.critic_len = lay.critic.len() as u32;
    c.actor_len = lay.actor.len() as u32;
    c.pair_len = pair_len as u32;
    c.nets_len = lay.nets_len() as u32;
    c.scratch_len = lay.scratch_len() as u32;
    c.state_len = lay.state_len() as u32;
    c.traj_steps = lay.traj_steps as u32;
    c.n_learners = n as u32;
    c
}

/// The learner step on a GPU.
pub struct GpuBackend {
    ctx: GpuContext,
    step: wgpu::ComputePipeline,
    probe: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    consts: TaskConsts,
    consts_buf: wgpu::Buffer,
    nets: wgpu::Buffer,
    scratch: wgpu::Buffer,
    state: wgpu::Buffer,
    counters: wgpu::Buffer,
    events: wgpu::Buffer,
    /// Counters then events, mapped after every call.
    staging: wgpu::Buffer,
    counters_bytes: u64,
    events_bytes: u64,
    /// Host copy of the last call's event lists (kept, so calls do not allocate).
    event_words: Vec<u32>,
    n: usize,
    layout: Layout,
    steps_per_dispatch: u32,
    /// Whether a software adapter's dispatches are sized by [`loop_budget`] (always, except
    /// in the test of the kernel's canary).
    loop_budget: bool,
}

fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC
}

impl GpuBackend {
    /// Build the pipelines and upload `pop`. Fails with a message naming the population size
    /// when a buffer exceeds the adapter's limits, and naming the learner when one uses a
    /// fixed grid (CPU-only).
    pub fn new<T: GpuTask>(ctx: GpuContext, pop: &Population<T>) -> crate::Result<GpuBackend> {
        let n = pop.len();
        if let Some(i) = pop.params.iter().position(|p| p.grid) {
            return Err(crate::Error::bad(format!(
                "learner {i}: learner.basis = \"grid\": fixed-grid networks run on the CPU \
                 backend only for now; use --backend cpu or learner.basis = \"adaptive\""
            )));
        }
        let lay = pop.layout;
        let what = |buf: &str| format!("{buf} of a population of {n} learners");
        let f = 4u64;
        let nets_bytes = (n * lay.nets_len()) as u64 * f;
        let scratch_bytes = (n * lay.scratch_len()) as u64 * f;
        let state_bytes = (n * lay.state_len()) as u64 * f;
        let counters_bytes = std::mem::size_of_val(pop.counters.as_slice()) as u64;
        let events_bytes = (n * EVENT_STRIDE) as u64 * f;
        let params_bytes = (n * std::mem::size_of::<GpuParams>()) as u64;
        ctx.check_binding(&what("the networks"), nets_bytes)?;
        ctx.check_binding(&what("the basis scratch"), scratch_bytes)?;
        ctx.check_binding(&what("the plant states"), state_bytes)?;
        ctx.check_binding(&what("the counters"), counters_bytes)?;
        ctx.check_binding(&what("the event lists"), events_bytes)?;
        ctx.check_binding(&what("the hyperparameters"), params_bytes)?;
        let groups = (n as u32).div_ceil(WORKGROUP);
        if groups > ctx.limits.max_compute_workgroups_per_dimension {
            return Err(crate::Error::bad(format!(
                "a population of {n} learners needs {groups} workgroups, more than this \
                 adapter's limit of {} ({}); use fewer learners per population",
                ctx.limits.max_compute_workgroups_per_dimension, ctx.info.name
            )));
        }
        if ctx.limits.max_storage_buffers_per_shader_stage < 6 {
            return Err(crate::Error::bad(format!(
                "the learner pipeline needs 6 storage buffers per shader stage; {} offers {}",
                ctx.info.name, ctx.limits.max_storage_buffers_per_shader_stage
            )));
        }

        let layout = bind_group_layout(&ctx.device);
        let pipeline_layout = ctx
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("learner"),
                bind_group_layouts: &[Some(&layout)],
                immediate_size: 0,
            });
        let pipeline = |label: &str, src: String, entry: &str| {
            let checks = wgpu::ShaderRuntimeChecks {
                force_loop_bounding: false,
                ..wgpu::ShaderRuntimeChecks::checked()
            };
            let module = unsafe {
                ctx.device.create_shader_module_trusted(
                    wgpu::ShaderModuleDescriptor {
                        label: Some(label),
                        source: wgpu::ShaderSource::Wgsl(src.into()),
                    },
                    checks,
                )
            };
            ctx.device
                .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(label),
                    layout: Some(&pipeline_layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                })
        };
        let step = pipeline("learner step", crate::gpu::step_source(), "step_main");
        let probe = pipeline("learner probe", crate::gpu::probe_source(), "probe_main");

        let consts = task_consts(&pop.task, &lay, n);
        // wgpu refuses empty bindings: a population of 0 learners gets 16-byte buffers.
        let make = |label: &str, bytes: &[u8], usage| {
            let contents: &[u8] = if bytes.is_empty() { &[0; 16] } else { bytes };
            ctx.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents,
                    usage,
                })
        };
        let consts_buf = make(
            "task consts",
            bytemuck::bytes_of(&consts),
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let gp: Vec<GpuParams> = pop.params.iter().map(GpuParams::new).collect();
        let params = make("params", bytemuck::cast_slice(&gp), storage_usage());
        let nets = make("nets", bytemuck::cast_slice(&pop.nets), storage_usage());
        let scratch = make(
            "scratch",
            bytemuck::cast_slice(&pop.scratch),
            storage_usage(),
        );
        let state = make("state", bytemuck::cast_slice(&pop.state), storage_usage());
        let counters = make(
            "counters",
            bytemuck::cast_slice(&pop.counters),
            storage_usage(),
        );
        let events = make(
            "events",
            bytemuck::cast_slice(&vec![0u32; n * EVENT_STRIDE]),
            storage_usage(),
        );
        let staging = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("counters and events read-back"),
            size: (counters_bytes + events_bytes).max(16),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("learner"),
            layout: &layout,
            entries: &[
                entry(0, &consts_buf),
                entry(1, &params),
                entry(2, &nets),
                entry(3, &scratch),
                entry(4, &state),
                entry(5, &counters),
                entry(6, &events),
            ],
        });
        Ok(GpuBackend {
            ctx,
            step,
            probe,
            bind_group,
            consts,
            consts_buf,
            nets,
            scratch,
            state,
            counters,
            events,
            staging,
            counters_bytes,
            events_bytes,
            event_words: vec![0; n * EVENT_STRIDE],
            n,
            layout: lay,
            steps_per_dispatch: STEPS_PER_DISPATCH,
            loop_budget: true,
        })
    }

    /// The adapter.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Give the adapter back (e.g. to build the next population's backend).
    pub fn into_context(self) -> GpuContext {
        self.ctx
    }

    fn check<T: Task>(&self, pop: &Population<T>) {
        assert!(
            pop.len() == self.n && pop.layout == self.layout,
            "GpuBackend: built for {} learners, called with a population of {}",
            self.n,
            pop.len()
        );
    }

    /// Control steps per dispatch: a call of `steps` steps is recorded as ⌈steps / T⌉
    /// dispatches in one submission (results do not depend on T). Short dispatches keep each
    /// one well inside a driver's time limits; 0 is taken as 1.
    pub fn set_steps_per_dispatch(&mut self, t: u32) {
        self.steps_per_dispatch = t.max(1);
    }

    /// Let dispatches on a software adapter pass its loop limit (`false`), so that a test can
    /// see the kernel's canary stop the run ([`loop_budget`]).
    pub fn set_loop_budget(&mut self, on: bool) {
        self.loop_budget = on;
    }

    /// Record `call_steps` steps in dispatches of `per` (or one probe) and the read-back
    /// copies; submit.
    fn dispatch(&mut self, probe: bool, call_steps: u32, per: u32) {
        let per = per.clamp(1, call_steps.max(1));
        self.submit(probe, true, call_steps, per, call_steps.div_ceil(per));
    }

    /// Record `dispatches` dispatches of `per` steps of a call of `call_steps` (or one probe)
    /// and the read-back copies; submit. `first`: the call starts here (its event lists are
    /// cleared); a later part of the same call goes on from the steps already done.
    fn submit(&mut self, probe: bool, first: bool, call_steps: u32, per: u32, dispatches: u32) {
        if self.consts.steps != per || self.consts.call_steps != call_steps {
            self.consts.steps = per;
            self.consts.call_steps = call_steps;
            self.ctx
                .queue
                .write_buffer(&self.consts_buf, 0, bytemuck::bytes_of(&self.consts));
        }
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        if first {
            enc.clear_buffer(&self.events, 0, None);
        }
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_bind_group(0, &self.bind_group, &[]);
            let groups = (self.n as u32).div_ceil(WORKGROUP);
            if probe {
                pass.set_pipeline(&self.probe);
                pass.dispatch_workgroups(groups, 1, 1);
            } else {
                pass.set_pipeline(&self.step);
                for _ in 0..dispatches {
                    pass.dispatch_workgroups(groups, 1, 1);
                }
            }
        }
        enc.copy_buffer_to_buffer(&self.counters, 0, &self.staging, 0, self.counters_bytes);
        enc.copy_buffer_to_buffer(
            &self.events,
            0,
            &self.staging,
            self.counters_bytes,
            self.events_bytes,
        );
        self.ctx.queue.submit([enc.finish()]);
    }

    /// A call on a software adapter ([`loop_budget`]): submitted in parts of at most
    /// [`loop_budget::PARTS`]`[0]` steps, each in dispatches sized from the unit counts read
    /// back after the part before, until every learner has done the call's steps, waits, has
    /// finished or has a full event list.
    fn run_within_loop_budget<T: Task>(&mut self, pop: &mut Population<T>, steps: u32) {
        let mut first = true;
        let mut done = 0u32;
        while done < steps {
            // A learner takes at most ⌈part / per⌉ · per < 2 · part steps of a submission;
            // parts shrink until the units they may add leave room for a dispatch.
            let (part, per) = loop_budget::PARTS
                .iter()
                .map(|&p| p.min(steps - done))
                .find_map(|part| {
                    let want = self.steps_per_dispatch.min(part);
                    let (lay, params, counters) = (&self.layout, &pop.params, &pop.counters);
                    loop_budget::steps_within(lay, params, counters, 1, want, 2 * part)
                        .map(|per| (part, per))
                })
                .unwrap_or_else(|| panic!("{}", loop_budget::too_long(&self.ctx.info.name)));
            self.submit(false, first, steps, per, part.div_ceil(per));
            self.read_staging(&mut pop.counters);
            first = false;
            done += part;
            let busy = (0..self.n).any(|i| {
                let w = &self.event_words[i * EVENT_STRIDE..];
                let events = (w[0] & !CUT_SHORT) as usize;
                pop.counters[i].status == crate::learner::status::RUNNING
                    && w[1] < steps
                    && events + 2 <= EVENT_CAPACITY
                    && w[0] & CUT_SHORT == 0
            });
            if !busy {
                break;
            }
        }
    }

    /// Map the staging buffer and copy counters and event words out of it.
    fn read_staging(&mut self, counters: &mut [Counters]) {
        let slice = self.staging.slice(..);
        slice.map_async(wgpu::MapMode::Read, |r| {
            r.expect("map the read-back buffer")
        });
        self.ctx
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .expect("device poll");
        {
            let view = slice.get_mapped_range().expect("mapped range");
            let cb = self.counters_bytes as usize;
            bytemuck::cast_slice_mut::<Counters, u8>(counters).copy_from_slice(&view[..cb]);
            bytemuck::cast_slice_mut::<u32, u8>(&mut self.event_words)
                .copy_from_slice(&view[cb..cb + self.events_bytes as usize]);
        }
        self.staging.unmap();
    }

    /// Download the networks, scratch, plant states and counters into `pop`.
    pub fn sync_to_host<T: Task>(&self, pop: &mut Population<T>) {
        self.check(pop);
        if self.n == 0 {
            return;
        }
        pop.nets = self.ctx.read_back(&self.nets, pop.nets.len());
        pop.scratch = self.ctx.read_back(&self.scratch, pop.scratch.len());
        pop.state = self.ctx.read_back(&self.state, pop.state.len());
        pop.counters = self.ctx.read_back(&self.counters, pop.counters.len());
    }

    /// Send `pop`'s networks, scratch, plant states and counters to the device (after the host
    /// changed them).
    pub fn upload<T: Task>(&self, pop: &Population<T>) {
        self.check(pop);
        if self.n == 0 {
            return;
        }
        let q = &self.ctx.queue;
        q.write_buffer(&self.nets, 0, bytemuck::cast_slice(&pop.nets));
        q.write_buffer(&self.scratch, 0, bytemuck::cast_slice(&pop.scratch));
        q.write_buffer(&self.state, 0, bytemuck::cast_slice(&pop.state));
        q.write_buffer(&self.counters, 0, bytemuck::cast_slice(&pop.counters));
    }

    /// Evaluate every learner's active critic and actor at its stored input x_k on the device,
    /// as the first part of a step does (tests): per learner (V, A_0..A_3, max a critic, max a
    /// actor). The basis values land in the device scratch (see [`Self::sync_to_host`]).
    pub fn evaluate_networks<T: Task>(&mut self, pop: &mut Population<T>) -> Vec<[f32; 7]> {
        self.check(pop);
        if self.n == 0 {
            return Vec::new();
        }
        self.dispatch(true, 1, 1);
        self.read_staging(&mut pop.counters);
        (0..self.n)
            .map(|i| {
                let o = i * EVENT_STRIDE + EVENT_HEADER;
                let w = &self.event_words[o..o + 7];
                std::array::from_fn(|k| f32::from_bits(w[k]))
            })
            .collect()
    }
}

fn entry(binding: u32, buf: &wgpu::Buffer) -> wgpu::BindGroupEntry<'_> {
    wgpu::BindGroupEntry {
        binding,
        resource: buf.as_entire_binding(),
    }
}

fn bind_group_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    let buffer = |binding: u32, ty: wgpu::BufferBindingType| wgpu::BindGroupLayoutEntry {
        binding,
        visibility: wgpu::ShaderStages::COMPUTE,
        ty: wgpu::BindingType::Buffer {
            ty,
            has_dynamic_offset: false,
            min_binding_size: None,
        },
        count: None,
    };
    let rw = wgpu::BufferBindingType::Storage { read_only: false };
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("learner"),
        entries: &[
            buffer(0, wgpu::BufferBindingType::Uniform),
            buffer(1, wgpu::BufferBindingType::Storage { read_only: true }),
            buffer(2, rw),
            buffer(3, rw),
            buffer(4, rw),
            buffer(5, rw),
            buffer(6, rw),
        ],
    })
}

fn decode_how(h: u32) -> TrialEnd {
    match h {
        0 => TrialEnd::Failed,
        1 => TrialEnd::Timeout,
        _ => TrialEnd::Succeeded,
    }
}

impl<T: GpuTask> Backend<T> for GpuBackend {
    fn name(&self) -> &'static str {
        "gpu"
    }

    fn adapter(&self) -> String {
        self.ctx.adapter_name()
    }

    fn learner_nets(&self, pop: &Population<T>, i: usize) -> Vec<f32> {
        self.check(pop);
        let n = pop.layout.nets_len();
        self.ctx.read_back_range(&self.nets, i * n, n)
    }

    fn write_plant(&mut self, pop: &mut Population<T>, i: usize, offset: usize, words: &[f32]) {
        self.check(pop);
        let o = pop.write_plant(i, offset, words);
        self.ctx.queue.write_buffer(
            &self.state,
            (o * 4) as u64,
            bytemuck::cast_slice(&pop.state[o..o + words.len()]),
        );
    }

    fn finish(&mut self, pop: &mut Population<T>, i: usize, status: u32) {
        self.check(pop);
        pop.counters[i].status = status;
        let size = std::mem::size_of::<Counters>();
        self.ctx.queue.write_buffer(
            &self.counters,
            (i * size) as u64,
            bytemuck::bytes_of(&pop.counters[i]),
        );
    }

    fn device_type(&self) -> Option<wgpu::DeviceType> {
        Some(self.ctx.info.device_type)
    }

    fn download(&mut self, pop: &mut Population<T>) {
        self.sync_to_host(pop);
    }

    fn run(&mut self, pop: &mut Population<T>, steps: u32) {
        self.check(pop);
        if self.n == 0 || steps == 0 {
            return;
        }
        if self.loop_budget && self.ctx.info.device_type == wgpu::DeviceType::Cpu {
            self.run_within_loop_budget(pop, steps);
        } else {
            let per = self.steps_per_dispatch;
            self.dispatch(false, steps, per);
            self.read_staging(&mut pop.counters);
        }
        if let Some(i) = (0..self.n).find(|i| self.event_words[i * EVENT_STRIDE] & CUT_SHORT != 0) {
            panic!(
                "learner {i}: {}",
                loop_budget::cut_short(&self.ctx.info.name)
            );
        }
        for (i, events) in pop.events.iter_mut().enumerate() {
            let w = &self.event_words[i * EVENT_STRIDE..(i + 1) * EVENT_STRIDE];
            let count = ((w[0] & !CUT_SHORT) as usize).min(EVENT_CAPACITY);
            for e in w[EVENT_HEADER..EVENT_HEADER + EVENT_WORDS * count].chunks_exact(EVENT_WORDS) {
                events.push(match e[0] {
                    1 => Event::TrialEnded {
                        trial: e[1],
                        how: decode_how(e[2] & 0xff),
                        success: (e[2] >> 8) & 1 != 0,
                        steps: e[3],
                        ret: f32::from_bits(e[4]),
                        units: std::array::from_fn(|k| e[7 + k]),
                        progress: ((e[2] >> 9) & 1 != 0).then(|| crate::task::Progress {
                            peak_head: f32::from_bits(e[5]),
                            hold_steps: e[6],
                        }),
                    },
                    2 => Event::SubtaskReached {
                        trial: e[1],
                        subtask: e[2],
                        step: e[3],
                    },
                    _ => Event::Diverged { step: e[1] },
                });
            }
        }
    }
}

// The uniform's layout is fixed by WGSL's rules for `TaskConsts`: 560 bytes.
const _: () = assert!(std::mem::size_of::<TaskConsts>() == 560);
// `LearnerParams` (37 four-byte words; tests/it/gpu_learner.rs checks both against naga's layout).
const _: () = assert!(std::mem::size_of::<GpuParams>() == 148);
const _: () = assert!(std::mem::size_of::<RobotState>() == 88);
