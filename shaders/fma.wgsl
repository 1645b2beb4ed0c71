// Whether the adapter's `fma` rounds once: v[3k + 2] ← fma(v[3k], v[3k + 1], v[3k + 2]) for
// every triple (src/gpu/mod.rs `GpuContext::fma_rounds_once` gives it cases where one
// rounding and two differ).

@group(0) @binding(0) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(1)
fn fma_main() {
    for (var k = 0u; 3u * k + 2u < arrayLength(&v); k++) {
        v[3u * k + 2u] = fma(v[3u * k], v[3u * k + 1u], v[3u * k + 2u]);
    }
}
