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
        // Integer hashing is exact on every adapter.
        assert_eq!(
            g[0].to_bits(),
            rng::key(seed, trial, step, stream),
            "hash of draw {i}"
        );
        let z = rng::normal(seed, trial, step, stream);
        assert!(g[1].is_finite(), "draw {i}: {}", g[1]);
        worst = worst.max((g[1] - z).abs() / z.abs().max(1.0));
    }
    // z = r cos(2π u2) with r = sqrt(−2 ln u1) ≤ sqrt(2 · 25 ln 2) = 5.9 (u1 ≥ 2^-25). Both
    // sides form the same f32 arguments; only ln, sqrt and cos round differently.
    let bound = if standup::train::is_software(&ctx.info) {
        // A software adapter (lavapipe) computes ln, cos and sqrt within a few ulps, as the
        // CPU does: with the three within 7 ulps together, |Δz| ≤ r × 7 ulp(1) = 5.9 × 7 ×
        // 2^-23 = 4.9e-6 over max(1, |z|), rounded up to 5e-6; measured on lavapipe 9.4e-7
        // (a fifth of it).
        5e-6
    } else {
        // WGSL's accuracy table for hardware: cos within 2^-11 absolute (on [−π, π]; beyond,
        // the table gives nothing and this assumes the same), so r |Δcos| ≤ 5.9 × 2^-11 =
        // 2.9e-3; ln within 2^-21 absolute on [0.5, 2] (else 3 ulps), so −2 ln u1 within
        // 2^-20 and r within sqrt(2^-20) = 9.8e-4 (the root's worst case, near u1 = 1);
        // sqrt within 2.5 ulps. Together 3.9e-3, rounded up to 4e-3.
        4e-3
    };
    println!("largest relative difference of a normal draw: {worst:e} (bound {bound:e})");
    assert!(
        worst < bound,
        "largest relative difference of a normal draw: {worst:e} (> {bound:e})"
    );
}
