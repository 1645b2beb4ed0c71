//! wgpu plumbing: the adapter and device, the WGSL sources, offline validation, and the
//! physics-only pipeline (learning off) that the parity tests and `standup bench` use.
//!
//! Shaders live in `shaders/`, one file per concept, mirroring `src/`; a pipeline's module is
//! the concatenation of the files it needs, in dependency order.

use crate::robot::{Plant, RobotState};
use bytemuck::{Pod, Zeroable};
use wgpu::util::DeviceExt;

/// `shaders/robot.wgsl`: the plant (mirrors `src/robot/batch.rs`).
pub(crate) const ROBOT_WGSL: &str = include_str!("../../shaders/robot.wgsl");
/// `shaders/rng.wgsl`: counter-based randomness (mirrors `src/rng.rs`).
pub const RNG_WGSL: &str = include_str!("../../shaders/rng.wgsl");
/// `shaders/physics.wgsl`: the physics-only entry point.
pub(crate) const PHYSICS_WGSL: &str = include_str!("../../shaders/physics.wgsl");
/// `shaders/buffers.wgsl`: the learner pipeline's types and bindings.
pub(crate) const BUFFERS_WGSL: &str = include_str!("../../shaders/buffers.wgsl");
/// `shaders/gsbf.wgsl`: GSBF networks (mirrors `src/gsbf.rs`).
pub(crate) const GSBF_WGSL: &str = include_str!("../../shaders/gsbf.wgsl");
/// `shaders/pendulum.wgsl`: the pendulum task (mirrors `src/task/pendulum.rs`).
pub(crate) const PENDULUM_WGSL: &str = include_str!("../../shaders/pendulum.wgsl");
/// `shaders/plain.wgsl`: the plain task (mirrors `src/task/plain.rs`).
pub(crate) const PLAIN_WGSL: &str = include_str!("../../shaders/plain.wgsl");
/// `shaders/hierarchical.wgsl`: the hierarchical task (mirrors `src/task/hierarchical.rs`).
pub(crate) const HIERARCHICAL_WGSL: &str = include_str!("../../shaders/hierarchical.wgsl");
/// `shaders/task.wgsl`: the task interface, dispatching on the task kind.
pub(crate) const TASK_WGSL: &str = include_str!("../../shaders/task.wgsl");
/// `shaders/learner.wgsl`: the actor–critic step (mirrors `src/learner.rs`).
pub(crate) const LEARNER_WGSL: &str = include_str!("../../shaders/learner.wgsl");
/// `shaders/step.wgsl`: the learner pipeline's entry point (mirrors `run_learner`).
pub(crate) const STEP_WGSL: &str = include_str!("../../shaders/step.wgsl");
/// `shaders/probe.wgsl`: network evaluation only, for tests.
pub(crate) const PROBE_WGSL: &str = include_str!("../../shaders/probe.wgsl");
/// `shaders/fma.wgsl`: the adapter's `fma` on given operands ([`GpuContext::fma_rounds_once`]).
pub(crate) const FMA_WGSL: &str = include_str!("../../shaders/fma.wgsl");

/// Everything the learner entry points need, in dependency order (no entry point).
pub(crate) fn learner_module() -> String {
    [
        RNG_WGSL,
        ROBOT_WGSL,
        BUFFERS_WGSL,
        GSBF_WGSL,
        PENDULUM_WGSL,
        PLAIN_WGSL,
        HIERARCHICAL_WGSL,
        TASK_WGSL,
        LEARNER_WGSL,
    ]
    .join("\n")
}

/// The source of the learner pipeline (`step_main`).
pub fn step_source() -> String {
    format!("{}\n{STEP_WGSL}", learner_module())
}

/// The source of the probe pipeline (`probe_main`).
pub(crate) fn probe_source() -> String {
    format!("{}\n{PROBE_WGSL}", learner_module())
}

/// Every shader file with the files it depends on prepended: (file name, full source).
pub fn shader_sources() -> Vec<(&'static str, String)> {
    vec![
        ("rng.wgsl", RNG_WGSL.to_string()),
        ("robot.wgsl", ROBOT_WGSL.to_string()),
        ("physics.wgsl", format!("{ROBOT_WGSL}\n{PHYSICS_WGSL}")),
        ("buffers.wgsl", format!("{ROBOT_WGSL}\n{BUFFERS_WGSL}")),
        (
            "gsbf.wgsl",
            format!("{ROBOT_WGSL}\n{BUFFERS_WGSL}\n{GSBF_WGSL}"),
        ),
        // The tasks and the learner call one another (task.wgsl dispatches to every task),
        // so each validates as part of the whole learner module.
        ("pendulum.wgsl", learner_module()),
        ("plain.wgsl", learner_module()),
        ("hierarchical.wgsl", learner_module()),
        ("task.wgsl", learner_module()),
        ("learner.wgsl", learner_module()),
        ("step.wgsl", step_source()),
        ("probe.wgsl", probe_source()),
        ("fma.wgsl", FMA_WGSL.to_string()),
    ]
}

/// Parse and validate WGSL with naga, with no device (device limits are checked later, when
/// a pipeline is created).
pub fn validate_wgsl(src: &str) -> Result<wgpu::naga::valid::ModuleInfo, String> {
    use wgpu::naga::{front::wgsl, valid};
    let module = wgsl::parse_str(src).map_err(|e| e.emit_to_string(src))?;
    valid::Validator::new(
        valid::ValidationFlags::all(),
        valid::Capabilities::default(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(src))
}

/// The most bytes one storage binding may hold on a Vulkan or DX12 adapter, whatever the
/// driver reports: wgpu clamps `max_storage_buffer_binding_size` at `i32::MAX` (2 GiB − 1),
/// because shader compilers compute byte offsets as signed 32-bit integers (NVIDIA's Vulkan
/// driver, for one, reports 4 GiB − 1, and wgpu offers this; Mesa's lavapipe reports 128 MiB).
pub const MAX_BINDING_BYTES: u64 = i32::MAX as u64;

/// The most learners one chunk of a GPU population holds (the backend splits a population
/// into chunks of contiguous learners, each chunk's buffers one binding each): every buffer's
/// slice of the chunk (`per_learner` bytes per learner, the read-back buffer of counters and
/// event lists among them) within one binding of `binding_bytes`, and one workgroup per
/// learner within a grid of `max_workgroups` × `max_workgroups`. 0 when one learner does not
/// fit; a population is then refused, else bounded only by the device's memory.
pub fn learners_per_chunk(
    per_learner: impl IntoIterator<Item = u64>,
    binding_bytes: u64,
    max_workgroups: u32,
) -> u64 {
    let groups = max_workgroups as u64;
    per_learner
        .into_iter()
        .map(|b| binding_bytes / b.max(1))
        .min()
        .unwrap_or(0)
        .min(groups * groups)
}

/// The chunks, and so the bindings per buffer, of a population of `n` learners at
/// `per_chunk` learners per chunk (at least one; 0 when `per_chunk` is).
pub fn chunks_of(n: u64, per_chunk: u64) -> u64 {
    if per_chunk == 0 {
        0
    } else {
        n.div_ceil(per_chunk).max(1)
    }
}

/// An adapter and its device.
pub struct GpuContext {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
    /// [`GpuContext::fma_rounds_once`], once tried.
    fma_once: std::sync::OnceLock<bool>,
}

impl GpuContext {
    /// Open the best adapter (`WGPU_BACKEND` and friends are honoured). Errors name the reason.
    pub fn new() -> crate::Result<GpuContext> {
        pollster::block_on(Self::open())
    }

    async fn open() -> crate::Result<GpuContext> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                ..Default::default()
            })
            .await
            .map_err(|e| crate::Error::Other(anyhow::anyhow!("no GPU adapter: {e}")))?;
        let info = adapter.get_info();
        // Ask for what the adapter offers: storage-buffer counts and sizes matter here.
        let limits = adapter.limits();
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("standup"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                ..Default::default()
            })
            .await
            .map_err(|e| crate::Error::Other(anyhow::anyhow!("cannot open {}: {e}", info.name)))?;
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            fma_once: std::sync::OnceLock::new(),
        })
    }

    /// "name (backend, device type)", as printed at start and recorded in runs.jsonl.
    pub fn adapter_name(&self) -> String {
        format!(
            "{} ({:?}, {:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// The most bytes one storage binding may hold here (the storage-binding and the buffer
    /// size limits).
    pub fn binding_bytes(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// Fail with a clear message when one binding of `bytes` would exceed the adapter's limits.
    pub(crate) fn check_binding(&self, what: &str, bytes: u64) -> crate::Result<()> {
        let max = self
            .limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size);
        if bytes > max {
            return Err(crate::Error::bad(format!(
                "{what} needs a {bytes}-byte buffer, more than this adapter's limit of {max} bytes ({}); use fewer learners per population",
                self.info.name
            )));
        }
        Ok(())
    }

    /// Whether WGSL's `fma` rounds once on this adapter, as IEEE's fused multiply-add (and
    /// Rust's `mul_add`) does, tried once on operands where one rounding and two differ.
    /// Mesa's lavapipe computes it as a product and a sum; the kernels then emulate it where
    /// they must round as the CPU does (`fma_exact` in `shaders/gsbf.wgsl`).
    pub fn fma_rounds_once(&self) -> bool {
        *self.fma_once.get_or_init(|| {
            // (1 + 2^-12)² − 1 = 2^-11 + 2^-24 exactly; the rounded square loses the 2^-24.
            let a = 1.0 + f32::EPSILON * 2048.0;
            let cases = [(a, a, -1.0f32), (-a, a, 1.0), (3.0, 1.0 / 3.0, -1.0)];
            let words: Vec<f32> = cases.iter().flat_map(|&(x, y, z)| [x, y, z]).collect();
            let buf = self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("fma cases"),
                    contents: bytemuck::cast_slice(&words),
                    usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
                });
            let pipeline = self.pipeline("fma", FMA_WGSL, "fma_main");
            let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some("fma"),
                layout: &pipeline.get_bind_group_layout(0),
                entries: &[wgpu::BindGroupEntry {
                    binding: 0,
                    resource: buf.as_entire_binding(),
                }],
            });
            let mut enc = self.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(&pipeline);
                pass.set_bind_group(0, &bind_group, &[]);
                pass.dispatch_workgroups(1, 1, 1);
            }
            self.queue.submit([enc.finish()]);
            let out: Vec<f32> = self.read_back(&buf, words.len());
            cases
                .iter()
                .enumerate()
                .all(|(k, &(x, y, z))| out[3 * k + 2].to_bits() == x.mul_add(y, z).to_bits())
        })
    }

    /// A compute pipeline from WGSL, with its bind-group layout inferred from the shader.
    pub fn pipeline(&self, label: &str, src: &str, entry: &str) -> wgpu::ComputePipeline {
        self.pipeline_with(label, src, entry, &[])
    }

    /// [`GpuContext::pipeline`] with values for the shader's `override` constants.
    pub fn pipeline_with(
        &self,
        label: &str,
        src: &str,
        entry: &str,
        constants: &[(&str, f64)],
    ) -> wgpu::ComputePipeline {
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            });
        self.device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(label),
                layout: None,
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    ..Default::default()
                },
                cache: None,
            })
    }

    /// Read a whole storage buffer back (blocking).
    pub fn read_back<T: Pod>(&self, buffer: &wgpu::Buffer, count: usize) -> Vec<T> {
        self.read_back_range(buffer, 0, count)
    }

    /// Read `count` elements from element `first` on.
    pub(crate) fn read_back_range<T: Pod>(
        &self,
        buffer: &wgpu::Buffer,
        first: usize,
        count: usize,
    ) -> Vec<T> {
        let bytes = (count * std::mem::size_of::<T>()) as u64;
        let offset = (first * std::mem::size_of::<T>()) as u64;
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read back"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(buffer, offset, &staging, 0, bytes);
        self.queue.submit([enc.finish()]);
        let slice = staging.slice(..);
        slice.map_async(wgpu::MapMode::Read, |r| r.expect("map for reading"));
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .expect("device poll");
        let view = slice.get_mapped_range().expect("mapped range");
        let out = bytemuck::cast_slice::<u8, T>(&view).to_vec();
        drop(view);
        staging.unmap();
        out
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct PhysicsParams {
    n_learners: u32,
    substeps: u32,
    _pad: [u32; 2],
}

/// Robots on the GPU with learning off: each holds its own set-points.
pub struct GpuPhysics {
    pub ctx: GpuContext,
    pipeline: wgpu::ComputePipeline,
    params: wgpu::Buffer,
    states: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    n: usize,
}

impl GpuPhysics {
    /// Upload plants, states and set-points (one each per learner).
    pub fn new(
        ctx: GpuContext,
        plants: &[Plant],
        states: &[RobotState],
        set_points: &[[f32; 2]],
    ) -> crate::Result<GpuPhysics> {
        let n = states.len();
        assert!(plants.len() == n && set_points.len() == n);
        ctx.check_binding("robot states", std::mem::size_of_val(states) as u64)?;
        ctx.check_binding("plants", std::mem::size_of_val(plants) as u64)?;
        let src = format!("{ROBOT_WGSL}\n{PHYSICS_WGSL}");
        let pipeline = ctx.pipeline("physics", &src, "physics_main");
        let storage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let make = |label: &str, bytes: &[u8], usage| {
            ctx.device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(label),
                    contents: bytes,
                    usage,
                })
        };
        let params = make(
            "physics params",
            bytemuck::bytes_of(&PhysicsParams {
                n_learners: n as u32,
                substeps: 0,
                _pad: [0; 2],
            }),
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        );
        let plants_buf = make("plants", bytemuck::cast_slice(plants), storage);
        let states_buf = make("states", bytemuck::cast_slice(states), storage);
        let set_points_buf = make("set points", bytemuck::cast_slice(set_points), storage);
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("physics"),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: params.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: plants_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: states_buf.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: set_points_buf.as_entire_binding(),
                },
            ],
        });
        Ok(GpuPhysics {
            ctx,
            pipeline,
            params,
            states: states_buf,
            bind_group,
            n,
        })
    }

    /// Advance every robot `substeps` sub-steps in one dispatch (no read-back).
    pub fn advance(&self, substeps: u32) {
        let p = PhysicsParams {
            n_learners: self.n as u32,
            substeps,
            _pad: [0; 2],
        };
        self.ctx
            .queue
            .write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.pipeline);
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.dispatch_workgroups((self.n as u32).div_ceil(64), 1, 1);
        }
        self.ctx.queue.submit([enc.finish()]);
    }

    /// Wait for the queue to drain.
    pub(crate) fn wait(&self) {
        self.ctx
            .device
            .poll(wgpu::PollType::Wait {
                submission_index: None,
                timeout: None,
            })
            .expect("device poll");
    }

    /// The robots' states.
    pub fn states(&self) -> Vec<RobotState> {
        self.ctx.read_back(&self.states, self.n)
    }
}
