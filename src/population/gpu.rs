//! The GPU backend: the learner step in WGSL (`shaders/step.wgsl` and the files it includes),
//! over the population's own buffers, one workgroup per learner: its invocations share the
//! learner's units (unit u belongs to invocation u mod W) and step the scalar part together
//! (`shaders/learner.wgsl`). The workgroup size W divides 64, the lanes of the fixed order
//! both backends sum over units in ([`crate::gsbf::SUM_LANES`]), so W does not change results;
//! it is chosen per adapter (`default_workgroup`).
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
//! A storage binding holds at most the adapter's `max_storage_buffer_binding_size` (2 GiB − 1
//! on Vulkan and DX12), far less than a GPU's memory, so the population is split into chunks
//! of contiguous learners, as many per chunk as fit that limit in every buffer: each chunk has
//! its own buffers, task uniform, bind group and dispatch grid, over the shared pipelines, and
//! a call dispatches every chunk in the one submission. One chunk when everything fits.
//!
//! Per-learner hyperparameters sit in a storage buffer and the task in a uniform, so one
//! pipeline, built once, serves a whole sweep, centre and shape learning (η_c, η_M) and
//! fixed grids (`learner.basis = "grid"`, evaluated separably as on the CPU, a learner's
//! grid filled at its first use) included.
//!
//! Event encoding (per learner: a header of the event count and the steps done in the call,
//! then 23 words per event: kind, six arguments, the 16 unit counts): kind 1 = trial ended
//! (trial, how | success << 8 | has-progress << 9, total steps, the return's f32 bits, the
//! peak head's f32 bits, the longest hold in steps), 2 = sub-task reached (trial, sub-task,
//! the trial's step), 3 = diverged (total steps). A learner stops early within a call when
//! its event list is nearly full (at most `EVENT_CAPACITY` per call); the next call goes on
//! from there.

use super::{Backend, Event, Population};
use crate::gpu::GpuContext;
use crate::learner::{Counters, Layout, Params, TrialEnd};
use crate::robot::{Plant, RobotState};
use crate::task::hierarchical::{FinalRule, Hierarchical, N_SUBTASKS};
use crate::task::pendulum::Pendulum;
use crate::task::plain::Plain;
use crate::task::Task;
use bytemuck::{Pod, Zeroable};

/// Events one learner can record per call (`EVENT_CAPACITY` in `shaders/buffers.wgsl`).
pub(crate) const EVENT_CAPACITY: usize = 15;
/// u32 words of one learner's event header: event count, steps done in the current call.
const EVENT_HEADER: usize = 2;
/// u32 words of one learner's event list.
/// Words per event: kind, six arguments, the learner's unit counts at the event.
const EVENT_WORDS: usize = 7 + crate::learner::MAX_NETS;
pub(crate) const EVENT_STRIDE: usize = EVENT_HEADER + EVENT_WORDS * EVENT_CAPACITY;
const _: () = assert!(EVENT_STRIDE == 347, "EVENT_STRIDE in shaders/buffers.wgsl");
/// Default control steps per dispatch (see [`GpuBackend::set_steps_per_dispatch`]).
pub(crate) const STEPS_PER_DISPATCH: u32 = 10;
/// Workgroup sizes the learner kernels accept: the divisors of [`crate::gsbf::SUM_LANES`]
/// from 2 (one invocation per learner would own every unit, the old kernel's layout, which
/// measured slower and meets lavapipe's loop limit first; see [`UNITS_PER_INVOCATION`]).
pub(crate) const WORKGROUP_SIZES: [u32; 6] = [2, 4, 8, 16, 32, 64];

/// The workgroup size (invocations per learner) for an adapter and the population's largest
/// network capacity `k_max`: on a GPU, 32 (a warp); on a CPU adapter (lavapipe), 8 (its SIMD
/// width, measured fastest, docs/performance.md), or more where the networks are so large
/// that each invocation would own more than [`UNITS_PER_INVOCATION`] units
/// ([`GRID_UNITS_PER_INVOCATION`] when every learner's networks are separable grids).
pub(crate) fn default_workgroup(info: &wgpu::AdapterInfo, k_max: usize, separable: bool) -> u32 {
    match info.device_type {
        wgpu::DeviceType::Cpu => {
            let per = if separable {
                GRID_UNITS_PER_INVOCATION
            } else {
                UNITS_PER_INVOCATION
            };
            k_max.div_ceil(per).next_power_of_two().clamp(8, 64) as u32
        }
        _ => 32,
    }
}

/// Units an invocation owns at most on a CPU adapter when the workgroup size is chosen for it.
///
/// lavapipe ends every loop of a shader invocation once all its loops together have run
/// 65,535 iterations (a guard against endless loops, shared by all loops), silently: the
/// learner then skips steps and allocations. An invocation's loop iterations per control step
/// grow with the units it owns (≈ [`LOOP_ITERATIONS_PER_UNIT`] per unit, plus
/// [`LOOP_ITERATIONS_PER_STEP`] for the sums), so the workgroup size and the steps per
/// dispatch ([`lavapipe_steps_per_dispatch`]) keep a dispatch inside the limit.
pub(crate) const UNITS_PER_INVOCATION: usize = 64;
/// [`UNITS_PER_INVOCATION`] for a population of separable grids, whose loops run a few
/// iterations per unit and step ([`grid_iterations_per_unit`]): lavapipe ran the 13,230-unit
/// grid twice as fast with 16 invocations per learner as with 64 (docs/performance.md).
pub(crate) const GRID_UNITS_PER_INVOCATION: usize = 1024;
/// Loop iterations per owned unit and control step (log-activations over the inputs, exp, cut,
/// outputs, LMS, trace: counted from the kernel, rounded up).
pub(crate) const LOOP_ITERATIONS_PER_UNIT: u64 = 48;
/// Loop iterations per control step independent of the units (five sums' lane copies and
/// trees, the scalar part), rounded up.
pub(crate) const LOOP_ITERATIONS_PER_STEP: u64 = 1000;
/// A separable grid's kept products cost [`GRID_PASSES`] × (2 d + n_out + 1) loop iterations
/// each per step at most (the digits and the product over the inputs, the outputs), of at most
/// Π_i min(n_i, [`GRID_KEPT_PER_INPUT`]) per evaluation, shared by the invocations, and every
/// pass's 1-D softmaxes 3 n_i per input: passes are the three evaluations, the actor's LMS, the
/// trace's new terms, and a trial's or sub-task's start of the trace with its evaluation.
pub(crate) const GRID_PASSES: u64 = 7;
/// Entries of one input's 1-D softmax at or above the cut-off, at most, in a grid filled by
/// `fill_grid` (neighbouring centres lie 2 widths apart: a fifth entry would sit 4 widths or
/// more from x, below 3.4e-4 of the largest one).
pub(crate) const GRID_KEPT_PER_INPUT: u64 = 4;
/// lavapipe's limit of loop iterations per shader invocation, with a margin.
const LAVAPIPE_LOOP_BUDGET: u64 = 50_000;

/// Loop iterations per owned unit and control step of separable grid networks, at most: their
/// fill at first use, 2 (d + n_out + 1); a trial start's zeroing of every pair's trace and its
/// trace's start, n_pairs + 1; the step's pass over the critic and its trace, and a sub-task's
/// start of its trace, 1 each.
pub(crate) fn grid_iterations_per_unit(lay: &Layout) -> u64 {
    (2 * (lay.dim + lay.n_act + 1) + lay.n_pairs + 3) as u64
}

/// The most control steps per dispatch that keep every invocation of a workgroup of
/// `workgroup` inside lavapipe's loop limit for a population of layout `lay` (at least 1):
/// `grids` are the units per input of its fixed grids, if any, and `separable` says that every
/// learner evaluates a grid separably (no generic evaluation of its units).
pub(crate) fn lavapipe_steps_per_dispatch<'a>(
    lay: &Layout,
    workgroup: u32,
    grids: impl IntoIterator<Item = &'a [u32]>,
    separable: bool,
) -> u32 {
    let w = workgroup as u64;
    let k_max = lay.critic.capacity.max(lay.actor.capacity) as u64;
    let owned = k_max.div_ceil(w);
    let (dim, n_out) = (lay.dim as u64, lay.n_act as u64);
    let grid = grids
        .into_iter()
        .map(|n| {
            let products: u64 = n
                .iter()
                .map(|&k| (k as u64).min(GRID_KEPT_PER_INPUT))
                .product();
            let axis = n.iter().map(|&k| k as u64).max().unwrap_or(0);
            let per_pass =
                products.div_ceil(w) * (2 * dim + n_out + 1) + 3 * axis * dim.div_ceil(w);
            GRID_PASSES * per_pass
        })
        .max()
        .unwrap_or(0);
    let per_unit = if separable {
        grid_iterations_per_unit(lay)
    } else {
        LOOP_ITERATIONS_PER_UNIT
    };
    let per_step = per_unit * owned + LOOP_ITERATIONS_PER_STEP + grid;
    (LAVAPIPE_LOOP_BUDGET / per_step).clamp(1, u32::MAX as u64) as u32
}

/// Workgroups (x, y) of a dispatch with one workgroup per learner, within `max` per
/// dimension; learner i = y · x_count + x. None when even a square grid is too small.
pub(crate) fn learner_groups(n: usize, max: u32) -> Option<(u32, u32)> {
    let max = max.max(1) as u64;
    let n = (n as u64).max(1);
    let x = n.min(max);
    let y = n.div_ceil(x);
    (y <= max).then_some((x as u32, y as u32))
}

/// Which task the shader runs (`TASK_*` in `shaders/task.wgsl`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub(crate) enum TaskKind {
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
    /// Trips of the kernel's closing canary loop: 2 (a uniform, so that no compiler can fold
    /// the loop away). See [`LOOP_LIMIT_HIT`].
    pub canary_trips: u32,
    /// 0: `exact` in `shaders/gsbf.wgsl` ORs it into a float's bits, an identity that no
    /// compiler can see through.
    pub zero: u32,
    pub _pad: [u32; 2],
}

/// Bit of a learner's event count that the kernel sets when its closing two-trip loop ran
/// fewer than two trips: lavapipe's loop limit (65,535 iterations per invocation over all its
/// loops, after which every loop runs once and stops, without an error) cut the dispatch, and
/// the learner skipped work. The host then stops with a message rather than go on with wrong
/// results; a hardware GPU has no such limit.
pub(crate) const LOOP_LIMIT_HIT: u32 = 1 << 31;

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
pub(crate) fn task_consts<T: GpuTask>(task: &T, lay: &Layout, n: usize) -> TaskConsts {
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
    c.canary_trips = 2;
    c
}

/// The learner step on a GPU.
pub struct GpuBackend {
    ctx: GpuContext,
    /// The step and probe pipelines (the probe: tests' network evaluations), each built at
    /// its first use, once: on a software adapter, compiling the learner module takes tens of
    /// seconds.
    step: Option<wgpu::ComputePipeline>,
    probe: Option<wgpu::ComputePipeline>,
    /// The bind-group layout of both pipelines.
    bind_layout: wgpu::BindGroupLayout,
    /// The population in chunks of contiguous learners, each within one binding per buffer;
    /// one chunk when the whole population fits.
    chunks: Vec<Chunk>,
    /// Learners of every chunk but the last (which holds the rest), ≥ 1.
    per_chunk: usize,
    /// Host copy of the last call's event lists, all chunks' in learner order (kept, so calls
    /// do not allocate).
    event_words: Vec<u32>,
    n: usize,
    layout: Layout,
    steps_per_dispatch: u32,
    /// The most steps per dispatch this adapter and layout allow.
    max_steps_per_dispatch: u32,
    /// Invocations per learner.
    workgroup: u32,
    /// Why the results are wrong since a call (the loop limit's canary, [`LOOP_LIMIT_HIT`]);
    /// reported by [`Backend::fault`], and a further call panics.
    fault: Option<String>,
}

/// Learners `first..first + n` of the population: their buffers (each one binding), their task
/// uniform (`n_learners` = n), bind group and dispatch grid. The shaders index the buffers by
/// the learner's index within the chunk and use it for nothing else (seeds sit in the
/// counters), so a chunked population computes what an unchunked one does, bit for bit.
struct Chunk {
    first: usize,
    n: usize,
    consts: TaskConsts,
    bufs: Buffers,
    bind_group: wgpu::BindGroup,
    /// Workgroups of a dispatch (x, y), one per learner.
    groups: (u32, u32),
    counters_bytes: u64,
    events_bytes: u64,
}

fn storage_usage() -> wgpu::BufferUsages {
    wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC
}

/// Bytes per learner of each storage buffer of a GPU population, in binding order: (short
/// name, what it holds as messages say it, bytes). `sweep --dry-run` lists them; a chunk also
/// keeps a read-back of its counters and event lists ([`chunk_buffer_bytes`]).
pub(crate) fn learner_buffers(lay: &Layout) -> [(&'static str, &'static str, u64); 6] {
    let f = 4u64;
    [
        ("nets", "the networks", lay.nets_len() as u64 * f),
        ("scratch", "the basis scratch", lay.scratch_len() as u64 * f),
        ("state", "the plant states", lay.state_len() as u64 * f),
        (
            "counters",
            "the counters",
            std::mem::size_of::<Counters>() as u64,
        ),
        ("events", "the event lists", EVENT_STRIDE as u64 * f),
        (
            "params",
            "the hyperparameters",
            std::mem::size_of::<Params>() as u64,
        ),
    ]
}

/// Bytes per learner of each buffer one chunk binds or maps: every buffer of
/// [`learner_buffers`], then the read-back of the counters and event lists. Each must fit one
/// binding.
pub(crate) fn chunk_buffer_bytes(lay: &Layout) -> [(&'static str, u64); 7] {
    let b = learner_buffers(lay);
    let read_back = (
        "the read-back of the counters and event lists",
        b[3].2 + b[4].2,
    );
    [
        (b[0].1, b[0].2),
        (b[1].1, b[1].2),
        (b[2].1, b[2].2),
        (b[3].1, b[3].2),
        (b[4].1, b[4].2),
        (b[5].1, b[5].2),
        read_back,
    ]
}

/// The learners of one chunk ([`crate::gpu::learners_per_chunk`]) for buffers of at most
/// `binding_bytes` each; fails naming the buffer when one learner's slice of it does not fit.
fn chunk_learners(ctx: &GpuContext, lay: &Layout, binding_bytes: u64) -> crate::Result<usize> {
    let sizes = chunk_buffer_bytes(lay);
    if let Some((what, bytes)) = sizes.iter().find(|(_, b)| *b > binding_bytes) {
        return Err(crate::Error::bad(format!(
            "{what} of one learner need {bytes} bytes, more than this adapter's limit of \
             {binding_bytes} bytes per binding ({}); use smaller networks \
             (learner.k_max_critic, learner.k_max_actor)",
            ctx.info.name
        )));
    }
    let per = crate::gpu::learners_per_chunk(
        sizes.iter().map(|(_, b)| *b),
        binding_bytes,
        ctx.limits.max_compute_workgroups_per_dimension,
    );
    Ok(per.clamp(1, usize::MAX as u64) as usize)
}

/// The workgroups of a dispatch for a chunk of `n` learners ([`learner_groups`]), or a message
/// when the adapter cannot dispatch that many (chunks are sized to fit the grid).
fn dispatch_groups(ctx: &GpuContext, n: usize) -> crate::Result<(u32, u32)> {
    let max_groups = ctx.limits.max_compute_workgroups_per_dimension;
    learner_groups(n, max_groups).ok_or_else(|| {
        crate::Error::bad(format!(
            "a population of {n} learners needs one workgroup each, more than this \
             adapter's limit of {max_groups} × {max_groups} ({}); use fewer learners per \
             population",
            ctx.info.name
        ))
    })
}

/// Check that the adapter can run the learner pipelines with `workgroup` invocations per
/// learner.
fn check_pipeline_limits(ctx: &GpuContext, workgroup: u32) -> crate::Result<()> {
    if !WORKGROUP_SIZES.contains(&workgroup)
        || workgroup > ctx.limits.max_compute_workgroup_size_x
        || workgroup > ctx.limits.max_compute_invocations_per_workgroup
    {
        return Err(crate::Error::bad(format!(
            "workgroup size {workgroup}: must be one of {WORKGROUP_SIZES:?} and within \
             this adapter's limits ({})",
            ctx.info.name
        )));
    }
    if ctx.limits.max_storage_buffers_per_shader_stage < 6 {
        return Err(crate::Error::bad(format!(
            "the learner pipeline needs 6 storage buffers per shader stage; {} offers {}",
            ctx.info.name, ctx.limits.max_storage_buffers_per_shader_stage
        )));
    }
    Ok(())
}

/// The learner step pipeline (`probe`: the probe pipeline), built for `workgroup` invocations
/// per learner.
fn learner_pipeline(
    ctx: &GpuContext,
    layout: &wgpu::BindGroupLayout,
    workgroup: u32,
    lay: &Layout,
    probe: bool,
) -> wgpu::ComputePipeline {
    let pipeline_layout = ctx
        .device
        .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("learner"),
            bind_group_layouts: &[Some(layout)],
            immediate_size: 0,
        });
    let soft_fma = if ctx.fma_rounds_once() { 0.0 } else { 1.0 };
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
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[
                        ("WG", workgroup as f64),
                        ("DIM", lay.dim as f64),
                        ("N_ACT", lay.n_act as f64),
                        ("SOFT_FMA", soft_fma),
                    ],
                    ..Default::default()
                },
                cache: None,
            })
    };
    if probe {
        pipeline("learner probe", crate::gpu::probe_source(), "probe_main")
    } else {
        pipeline("learner step", crate::gpu::step_source(), "step_main")
    }
}

/// The device buffers of a chunk, in binding order, and its read-back buffer.
struct Buffers {
    consts: wgpu::Buffer,
    params: wgpu::Buffer,
    nets: wgpu::Buffer,
    scratch: wgpu::Buffer,
    state: wgpu::Buffer,
    counters: wgpu::Buffer,
    events: wgpu::Buffer,
    staging: wgpu::Buffer,
}

impl Buffers {
    /// Create (zeroed) the buffers of `n` learners of layout `lay`.
    fn create(ctx: &GpuContext, lay: &Layout, n: usize) -> Buffers {
        // wgpu refuses empty bindings: a population of 0 learners gets 16-byte buffers.
        let make = |label: &str, bytes: usize, usage| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: (bytes as u64).max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let storage = |label: &str, words: usize| make(label, n * words * 4, storage_usage());
        let counters = n * std::mem::size_of::<Counters>();
        let events = n * EVENT_STRIDE * 4;
        Buffers {
            consts: make(
                "task consts",
                std::mem::size_of::<TaskConsts>(),
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            params: make("params", n * std::mem::size_of::<Params>(), storage_usage()),
            nets: storage("nets", lay.nets_len()),
            scratch: storage("scratch", lay.scratch_len()),
            state: storage("state", lay.state_len()),
            counters: make("counters", counters, storage_usage()),
            events: storage("events", EVENT_STRIDE),
            staging: make(
                "counters and events read-back",
                counters + events,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
        }
    }

    /// The learner bind group over the buffers (bindings 0–6 of `shaders/buffers.wgsl`).
    fn bind_group(&self, ctx: &GpuContext, layout: &wgpu::BindGroupLayout) -> wgpu::BindGroup {
        ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("learner"),
            layout,
            entries: &[
                entry(0, &self.consts),
                entry(1, &self.params),
                entry(2, &self.nets),
                entry(3, &self.scratch),
                entry(4, &self.state),
                entry(5, &self.counters),
                entry(6, &self.events),
            ],
        })
    }
}

impl Chunk {
    /// The range of learner-major words (`per` words per learner) this chunk holds.
    fn words(&self, per: usize) -> std::ops::Range<usize> {
        self.first * per..(self.first + self.n) * per
    }

    /// Write `pop`'s hyperparameters (with `params`), networks, scratch, plant states and
    /// counters of this chunk's learners into its buffers.
    fn write<T: Task>(&self, ctx: &GpuContext, pop: &Population<T>, params: bool) {
        if self.n == 0 {
            return;
        }
        let q = &ctx.queue;
        let lay = &pop.layout;
        if params {
            let p = &pop.params[self.words(1)];
            q.write_buffer(&self.bufs.params, 0, bytemuck::cast_slice(p));
        }
        let nets = &pop.nets[self.words(lay.nets_len())];
        q.write_buffer(&self.bufs.nets, 0, bytemuck::cast_slice(nets));
        let scratch = &pop.scratch[self.words(lay.scratch_len())];
        q.write_buffer(&self.bufs.scratch, 0, bytemuck::cast_slice(scratch));
        let state = &pop.state[self.words(lay.state_len())];
        q.write_buffer(&self.bufs.state, 0, bytemuck::cast_slice(state));
        let counters = &pop.counters[self.words(1)];
        q.write_buffer(&self.bufs.counters, 0, bytemuck::cast_slice(counters));
    }
}

/// The message for an out-of-memory error while the buffers of `n` learners (`bytes` in all,
/// in `chunks` chunks) are created or filled.
fn out_of_memory(
    ctx: &GpuContext,
    n: usize,
    bytes: u64,
    chunks: usize,
    e: wgpu::Error,
) -> crate::Error {
    crate::Error::bad(format!(
        "a population of {n} learners needs {bytes} bytes of GPU memory ({chunks} bindings \
         per buffer), more than {} can give: {e}; use fewer learners per population",
        ctx.info.name
    ))
}

impl GpuBackend {
    /// Upload `pop` (the pipelines are compiled at their first use). Fails with a message
    /// naming the buffer when one learner's slice of it exceeds the adapter's binding limit,
    /// and naming the population size when the device runs out of memory. The workgroup size
    /// is the adapter's `default_workgroup`.
    ///
    /// The environment variables `STANDUP_GPU_WORKGROUP` (overrides the default workgroup
    /// size) and `STANDUP_GPU_MAX_BINDING` (bytes: lowers the adapter's limit per binding, so
    /// that the population is split into more chunks) are for measuring an adapter
    /// (docs/performance.md).
    pub fn new<T: GpuTask>(ctx: GpuContext, pop: &Population<T>) -> crate::Result<GpuBackend> {
        let workgroup = match std::env::var("STANDUP_GPU_WORKGROUP") {
            Ok(v) => Some(v.trim().parse::<u32>().map_err(|_| {
                crate::Error::bad(format!(
                    "STANDUP_GPU_WORKGROUP = {v:?}: must be one of {WORKGROUP_SIZES:?}"
                ))
            })?),
            Err(_) => None,
        };
        let max_binding =
            match std::env::var("STANDUP_GPU_MAX_BINDING") {
                Ok(v) => Some(v.trim().parse::<u64>().ok().filter(|&b| b > 0).ok_or_else(
                    || {
                        crate::Error::bad(format!(
                            "STANDUP_GPU_MAX_BINDING = {v:?}: must be a whole number of bytes \
                             ≥ 1 (the most bytes per storage binding; it only lowers the \
                             adapter's limit)"
                        ))
                    },
                )?),
                Err(_) => None,
            };
        Self::with_limits(ctx, pop, workgroup, max_binding)
    }

    /// [`GpuBackend::new`] with `workgroup` invocations per learner (one of
    /// `WORKGROUP_SIZES`; None: the adapter's default). Results do not depend on it.
    pub fn with_workgroup<T: GpuTask>(
        ctx: GpuContext,
        pop: &Population<T>,
        workgroup: Option<u32>,
    ) -> crate::Result<GpuBackend> {
        Self::with_limits(ctx, pop, workgroup, None)
    }

    /// [`GpuBackend::with_workgroup`] with at most `max_binding` bytes per storage binding
    /// (None: the adapter's limit; a larger value changes nothing), for tests and
    /// measurements: the population is split into chunks of as many contiguous learners as
    /// fit that limit in every buffer. Results do not depend on it.
    pub fn with_limits<T: GpuTask>(
        ctx: GpuContext,
        pop: &Population<T>,
        workgroup: Option<u32>,
        max_binding: Option<u64>,
    ) -> crate::Result<GpuBackend> {
        let n = pop.len();
        let lay = pop.layout;
        let binding_bytes = ctx.binding_bytes().min(max_binding.unwrap_or(u64::MAX));
        let per_chunk = chunk_learners(&ctx, &lay, binding_bytes)?.min(n.max(1));
        let k_max = lay.critic.capacity.max(lay.actor.capacity);
        // Every queued run counts: a slot may take any of them.
        let separable = pop.queued_params().all(|p| p.separable.get());
        let workgroup = workgroup.unwrap_or_else(|| default_workgroup(&ctx.info, k_max, separable));
        check_pipeline_limits(&ctx, workgroup)?;
        let max_steps_per_dispatch = match ctx.info.device_type {
            // Self-imitation runs a trial's record in one step: give it a dispatch of its own.
            // Every queued run counts: a slot may take any of them.
            wgpu::DeviceType::Cpu if pop.queued_params().any(|p| p.imitate > 0.0) => 1,
            wgpu::DeviceType::Cpu => lavapipe_steps_per_dispatch(
                &lay,
                workgroup,
                pop.queued_params()
                    .filter(|p| p.grid.get())
                    .map(|p| &p.grid_n[..lay.dim]),
                separable,
            ),
            _ => u32::MAX,
        };
        // Chunks of `per_chunk` learners, the last one the rest; one (empty) for 0 learners.
        let mut ranges = Vec::new();
        let mut first = 0;
        loop {
            let len = per_chunk.min(n - first);
            ranges.push((first, len, dispatch_groups(&ctx, len)?));
            first += len;
            if first >= n {
                break;
            }
        }
        let total: u64 = chunk_buffer_bytes(&lay).iter().map(|(_, b)| b).sum::<u64>() * n as u64;
        let oom = |e| out_of_memory(&ctx, n, total, ranges.len(), e);
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let bufs: Vec<Buffers> = ranges
            .iter()
            .map(|&(_, len, _)| Buffers::create(&ctx, &lay, len))
            .collect();
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(oom(e));
        }
        let layout = bind_group_layout(&ctx.device);
        let consts = task_consts(&pop.task, &lay, 0);
        let chunks: Vec<Chunk> = ranges
            .iter()
            .zip(bufs)
            .map(|(&(first, len, groups), bufs)| Chunk {
                first,
                n: len,
                consts: TaskConsts {
                    n_learners: len as u32,
                    ..consts
                },
                bind_group: bufs.bind_group(&ctx, &layout),
                bufs,
                groups,
                counters_bytes: (len * std::mem::size_of::<Counters>()) as u64,
                events_bytes: (len * EVENT_STRIDE * 4) as u64,
            })
            .collect();
        let scope = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        for c in &chunks {
            ctx.queue
                .write_buffer(&c.bufs.consts, 0, bytemuck::bytes_of(&c.consts));
            c.write(&ctx, pop, true);
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(oom(e));
        }
        Ok(GpuBackend {
            ctx,
            step: None,
            probe: None,
            bind_layout: layout,
            chunks,
            per_chunk,
            event_words: vec![0; n * EVENT_STRIDE],
            n,
            layout: lay,
            steps_per_dispatch: STEPS_PER_DISPATCH.min(max_steps_per_dispatch),
            max_steps_per_dispatch,
            workgroup,
            fault: None,
        })
    }

    /// Invocations per learner (the workgroup size the pipelines were built with).
    pub fn workgroup(&self) -> u32 {
        self.workgroup
    }

    /// The learners of each chunk, in order (one chunk unless the population exceeds the
    /// binding limit).
    pub fn chunk_lens(&self) -> Vec<usize> {
        self.chunks.iter().map(|c| c.n).collect()
    }

    /// The adapter.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// Give the adapter back (e.g. to build the next population's backend).
    pub(crate) fn into_context(self) -> GpuContext {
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

    /// The chunk of learner `i` and its index there.
    fn locate(&self, i: usize) -> (&Chunk, usize) {
        let c = &self.chunks[i / self.per_chunk];
        (c, i - c.first)
    }

    /// Control steps per dispatch: a call of `steps` steps is recorded as ⌈steps / T⌉
    /// dispatches in one submission (results do not depend on T). Short dispatches keep each
    /// one well inside a driver's time limits; 0 is taken as 1.
    /// On a CPU adapter T is capped by `lavapipe_steps_per_dispatch`.
    pub fn set_steps_per_dispatch(&mut self, t: u32) {
        self.steps_per_dispatch = t.max(1).min(self.max_steps_per_dispatch);
    }

    /// The steps per dispatch in use.
    pub fn steps_per_dispatch(&self) -> u32 {
        self.steps_per_dispatch
    }

    /// Record `call_steps` steps (or one probe) for every chunk, and the read-back copies;
    /// submit once.
    fn dispatch(&mut self, probe: bool, call_steps: u32) {
        let built = if probe { &self.probe } else { &self.step };
        if built.is_none() {
            let p = learner_pipeline(
                &self.ctx,
                &self.bind_layout,
                self.workgroup,
                &self.layout,
                probe,
            );
            *(if probe {
                &mut self.probe
            } else {
                &mut self.step
            }) = Some(p);
        }
        let per = self.steps_per_dispatch.min(call_steps.max(1));
        for c in &mut self.chunks {
            if c.consts.steps != per || c.consts.call_steps != call_steps {
                c.consts.steps = per;
                c.consts.call_steps = call_steps;
                self.ctx
                    .queue
                    .write_buffer(&c.bufs.consts, 0, bytemuck::bytes_of(&c.consts));
            }
        }
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        for c in &self.chunks {
            enc.clear_buffer(&c.bufs.events, 0, None);
        }
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            let (pipeline, dispatches) = if probe {
                (self.probe.as_ref().expect("built above"), 1)
            } else {
                (
                    self.step.as_ref().expect("built above"),
                    call_steps.div_ceil(per),
                )
            };
            pass.set_pipeline(pipeline);
            for _ in 0..dispatches {
                for c in &self.chunks {
                    pass.set_bind_group(0, &c.bind_group, &[]);
                    let (gx, gy) = c.groups;
                    pass.dispatch_workgroups(gx, gy, 1);
                }
            }
        }
        for c in &self.chunks {
            let b = &c.bufs;
            enc.copy_buffer_to_buffer(&b.counters, 0, &b.staging, 0, c.counters_bytes);
            enc.copy_buffer_to_buffer(&b.events, 0, &b.staging, c.counters_bytes, c.events_bytes);
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    /// Map every chunk's read-back buffer and copy counters and event words out of it.
    fn read_staging(&mut self, counters: &mut [Counters]) {
        for c in &self.chunks {
            c.bufs
                .staging
                .slice(..)
                .map_async(wgpu::MapMode::Read, |r| {
                    r.expect("map the read-back buffer")
                });
        }
        self.ctx
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .expect("device poll");
        for c in &self.chunks {
            {
                let view = c
                    .bufs
                    .staging
                    .slice(..)
                    .get_mapped_range()
                    .expect("mapped range");
                let cb = c.counters_bytes as usize;
                bytemuck::cast_slice_mut::<Counters, u8>(&mut counters[c.words(1)])
                    .copy_from_slice(&view[..cb]);
                bytemuck::cast_slice_mut::<u32, u8>(&mut self.event_words[c.words(EVENT_STRIDE)])
                    .copy_from_slice(&view[cb..cb + c.events_bytes as usize]);
            }
            c.bufs.staging.unmap();
        }
    }

    /// Download the networks, scratch, plant states and counters into `pop`.
    pub fn sync_to_host<T: Task>(&self, pop: &mut Population<T>) {
        self.check(pop);
        if self.n == 0 {
            return;
        }
        let lay = self.layout;
        for c in &self.chunks {
            let b = &c.bufs;
            self.read_into(&b.nets, &mut pop.nets[c.words(lay.nets_len())]);
            self.read_into(&b.scratch, &mut pop.scratch[c.words(lay.scratch_len())]);
            self.read_into(&b.state, &mut pop.state[c.words(lay.state_len())]);
            self.read_into(&b.counters, &mut pop.counters[c.words(1)]);
        }
    }

    /// Fill `dst` from the start of `buf`.
    fn read_into<P: Pod>(&self, buf: &wgpu::Buffer, dst: &mut [P]) {
        dst.copy_from_slice(&self.ctx.read_back::<P>(buf, dst.len()));
    }

    /// Send `pop`'s networks, scratch, plant states and counters to the device (after the host
    /// changed them).
    pub fn upload<T: Task>(&self, pop: &Population<T>) {
        self.check(pop);
        for c in &self.chunks {
            c.write(&self.ctx, pop, false);
        }
    }

    /// Evaluate every learner's active critic and actor at its stored input x_k on the device,
    /// as the first part of a step does (tests): per learner (V, A_0..A_3, max a critic, max a
    /// actor). The basis values land in the device scratch (see [`Self::sync_to_host`]).
    pub fn evaluate_networks<T: Task>(&mut self, pop: &mut Population<T>) -> Vec<[f32; 7]> {
        self.check(pop);
        if self.n == 0 {
            return Vec::new();
        }
        self.dispatch(true, 1);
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
/// `exp_fast` of `shaders/gsbf.wgsl` on `ctx`'s adapter, value by value (for tests: the WGSL
/// softmax's exp against [`crate::gsbf::exp_fast`]). At most 2^26 values per call.
pub fn exp_fast_on(ctx: &GpuContext, z: &[f32]) -> Vec<f32> {
    use wgpu::util::DeviceExt;
    assert!(
        z.len() <= 1 << 26,
        "exp_fast_on: at most 2^26 values per call"
    );
    if z.is_empty() {
        return Vec::new();
    }
    let soft = if ctx.fma_rounds_once() { 0.0 } else { 1.0 };
    let pipeline = ctx.pipeline_with(
        "exp_fast",
        &crate::gpu::probe_source(),
        "exp_main",
        &[("SOFT_FMA", soft)],
    );
    let init = |label: &str, contents: &[u8], usage| {
        ctx.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents,
                usage,
            })
    };
    let consts = init(
        "task consts",
        bytemuck::bytes_of(&TaskConsts::zeroed()),
        wgpu::BufferUsages::UNIFORM,
    );
    let values = init("exp_fast values", bytemuck::cast_slice(z), storage_usage());
    let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("exp_fast"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[entry(0, &consts), entry(3, &values)],
    });
    let groups = (z.len() as u32).div_ceil(64);
    let (gx, gy) = (groups.min(1024), groups.div_ceil(1024));
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind_group, &[]);
        pass.dispatch_workgroups(gx, gy, 1);
    }
    ctx.queue.submit([enc.finish()]);
    ctx.read_back(&values, z.len())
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
        let (c, j) = self.locate(i);
        self.ctx.read_back_range(&c.bufs.nets, j * n, n)
    }

    fn write_plant(&mut self, pop: &mut Population<T>, i: usize, offset: usize, words: &[f32]) {
        self.check(pop);
        let o = pop.write_plant(i, offset, words);
        let (c, _) = self.locate(i);
        let local = o - c.first * self.layout.state_len();
        self.ctx.queue.write_buffer(
            &c.bufs.state,
            (local * 4) as u64,
            bytemuck::cast_slice(&pop.state[o..o + words.len()]),
        );
    }

    fn finish(&mut self, pop: &mut Population<T>, i: usize, status: u32) {
        self.check(pop);
        pop.counters[i].status = status;
        let size = std::mem::size_of::<Counters>();
        let (c, j) = self.locate(i);
        self.ctx.queue.write_buffer(
            &c.bufs.counters,
            (j * size) as u64,
            bytemuck::bytes_of(&pop.counters[i]),
        );
    }

    fn replace_learner(&mut self, pop: &mut Population<T>, i: usize) {
        self.check(pop);
        let (c, j) = self.locate(i);
        let q = &self.ctx.queue;
        let lay = &pop.layout;
        let b = &c.bufs;
        // Learner i's words of each buffer, at its index j within the chunk.
        let put = |buf: &wgpu::Buffer, bytes: &[u8]| {
            q.write_buffer(buf, (j * bytes.len()) as u64, bytes);
        };
        put(&b.params, bytemuck::bytes_of(&pop.params[i]));
        let (n, s, st) = (lay.nets_len(), lay.scratch_len(), lay.state_len());
        put(&b.nets, bytemuck::cast_slice(&pop.nets[i * n..(i + 1) * n]));
        put(
            &b.scratch,
            bytemuck::cast_slice(&pop.scratch[i * s..(i + 1) * s]),
        );
        put(
            &b.state,
            bytemuck::cast_slice(&pop.state[i * st..(i + 1) * st]),
        );
        put(&b.counters, bytemuck::bytes_of(&pop.counters[i]));
    }

    fn device_type(&self) -> Option<wgpu::DeviceType> {
        Some(self.ctx.info.device_type)
    }

    fn download(&mut self, pop: &mut Population<T>) {
        self.sync_to_host(pop);
    }

    fn fault(&self) -> crate::Result<()> {
        match &self.fault {
            Some(f) => Err(crate::Error::bad(f.clone())),
            None => Ok(()),
        }
    }

    fn run(&mut self, pop: &mut Population<T>, steps: u32) {
        self.check(pop);
        if let Some(f) = &self.fault {
            panic!("a GPU population run on after its fault: {f}");
        }
        if self.n == 0 || steps == 0 {
            return;
        }
        self.dispatch(false, steps);
        self.read_staging(&mut pop.counters);
        if let Some(i) =
            (0..self.n).find(|i| self.event_words[i * EVENT_STRIDE] & LOOP_LIMIT_HIT != 0)
        {
            self.fault = Some(format!(
                "{}: the loop limit of this software adapter cut learner {i}'s dispatch of {} \
                 step(s) short, so the population's results would be wrong from here on \
                 (docs/performance.md, \"Runs on a software adapter\"); run it with --backend cpu",
                self.ctx.adapter_name(),
                self.steps_per_dispatch.min(steps),
            ));
            return;
        }
        for (i, events) in pop.events.iter_mut().enumerate() {
            let w = &self.event_words[i * EVENT_STRIDE..(i + 1) * EVENT_STRIDE];
            let count = (w[0] as usize).min(EVENT_CAPACITY);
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
// The storage buffer of `LearnerParams` is `Params` as it is: 67 four-byte words
// (src/population/gpu_layout.rs checks both structs against naga's layout, member by member).
const _: () = assert!(std::mem::size_of::<Params>() == 268);
const _: () = assert!(std::mem::size_of::<RobotState>() == 88);
