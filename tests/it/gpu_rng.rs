//! The WGSL generator draws the numbers `src/rng.rs` draws.

use standup::gpu::{GpuContext, RNG_WGSL};
use standup::rng;
use wgpu::util::DeviceExt;

const ENTRY: &str = r#"
@group(0) @binding(0) var<storage, read_write> out: array<vec2<f32>>;
@compute @workgroup_size(64)
fn draw(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= arrayLength(&out) { return; }
    let h = rng_key(i % 7u, i / 7u, i * 3u, STREAM_ACTOR_NOISE + (i % 2u));
    out[i] = vec2<f32>(bitcast<f32>(h), normal(i % 7u, i / 7u, i * 3u, STREAM_ACTOR_NOISE + (i % 2u)));
}
"#;

#[test]
fn gpu_generator_matches_the_cpu_generator() {
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let n = 4096usize;
    let pipeline = ctx.pipeline("rng", &format!("{RNG_WGSL}\n{ENTRY}"), "draw");
    let buf = ctx
        .device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: &vec![0u8; n * 8],
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        });
    let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: buf.as_entire_binding(),
        }],
    });
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups((n as u32).div_ceil(64), 1, 1);
    }
    ctx.queue.submit([enc.finish()]);
    let got: Vec<[f32; 2]> = ctx.read_back(&buf, n);
    let mut worst = 0.0f32;
    for (i, g) in got.iter().enumerate() {
        let i = i as u32;
        let (seed, trial, step, stream) = (i % 7, i / 7, i * 3, rng::stream::ACTOR_NOISE + i % 2);
        assert_eq!(
            g[0].to_bits(),
            rng::key(seed, trial, step, stream),
            "hash of draw {i}"
        );
        let z = rng::normal(seed, trial, step, stream);
        worst = worst.max((g[1] - z).abs() / z.abs().max(1.0));
    }
    assert!(
        worst < 1e-5,
        "largest relative difference of a normal draw: {worst:e}"
    );
}
