//! This machine's ceilings for the roofline of docs/throughput.md, one core: f32 FMA
//! throughput (AVX2, 8 lanes, 10 independent accumulators), the block exp's throughput
//! ([`standup::gsbf::exp_block`]), a latency-bound chain of dependent f32 adds (the softmax and
//! output sums, which keep their order), and read bandwidth from a 128 KiB buffer (one
//! learner's two 1000-unit networks, L2-resident).
//!
//! `cargo run --release --example peak`

use std::hint::black_box;
use std::time::Instant;

fn best_of(reps: usize, mut f: impl FnMut() -> f64) -> f64 {
    (0..reps).map(|_| f()).fold(f64::INFINITY, f64::min)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop(n: usize, a: f32) -> f32 {
    use std::arch::x86_64::*;
    let av = _mm256_set1_ps(a);
    let b = _mm256_set1_ps(1.000_001);
    let mut r = [_mm256_setzero_ps(); 10];
    for _ in 0..n {
        for v in r.iter_mut() {
            *v = _mm256_fmadd_ps(*v, b, av);
        }
    }
    let mut out = [0.0f32; 8];
    let mut t = _mm256_setzero_ps();
    for v in r {
        t = _mm256_add_ps(t, v);
    }
    _mm256_storeu_ps(out.as_mut_ptr(), t);
    out.iter().sum()
}

fn main() {
    // FMA: 10 accumulators × 8 lanes × 2 flops per iteration.
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("fma") {
        let n = 20_000_000;
        let s = best_of(5, || {
            let t = Instant::now();
            // SAFETY: FMA detected (AVX2 comes with it on every FMA CPU this runs on).
            black_box(unsafe { fma_loop(n, black_box(1e-7)) });
            t.elapsed().as_secs_f64()
        });
        println!(
            "fma f32 peak (1 core): {:.1} GFLOP/s",
            n as f64 * 160.0 / s / 1e9
        );
    }
    // Block exp throughput over a 1000-entry vector (a network's worth).
    let z: Vec<f32> = (0..1000).map(|i| -(i as f32) * 0.1).collect();
    let reps = 20_000;
    let s = best_of(5, || {
        let t = Instant::now();
        let mut acc = 0.0f32;
        for _ in 0..reps {
            for c in black_box(&z).chunks_exact(8) {
                let e = standup::gsbf::exp_block(c.try_into().unwrap());
                acc += e[0];
            }
        }
        black_box(acc);
        t.elapsed().as_secs_f64()
    });
    println!(
        "block exp: {:.2} ns per value (vectorised: {})",
        s / (reps as f64 * 1000.0) * 1e9,
        standup::gsbf::simd_available()
    );
    let s = best_of(5, || {
        let t = Instant::now();
        let mut acc = 0.0f32;
        for _ in 0..reps / 4 {
            for &v in black_box(&z) {
                acc += v.exp();
            }
        }
        black_box(acc);
        t.elapsed().as_secs_f64()
    });
    println!(
        "f32::exp (libm): {:.2} ns per value",
        s / (reps as f64 / 4.0 * 1000.0) * 1e9
    );
    // Dependent adds: the latency of one link of an ordered sum.
    let n = 200_000_000u64;
    let s = best_of(3, || {
        let t = Instant::now();
        let mut acc = 0.0f32;
        let d = black_box(1e-9f32);
        for _ in 0..n {
            acc += d;
        }
        black_box(acc);
        t.elapsed().as_secs_f64()
    });
    println!("dependent f32 add: {:.2} ns each", s / n as f64 * 1e9);
    // Read bandwidth, 128 KiB buffer.
    let buf = vec![1.0f32; 32 * 1024];
    let reps = 50_000;
    let s = best_of(5, || {
        let t = Instant::now();
        let mut acc = [0.0f32; 16];
        for _ in 0..reps {
            for c in black_box(&buf).chunks_exact(16) {
                for l in 0..16 {
                    acc[l] += c[l];
                }
            }
        }
        black_box(acc);
        t.elapsed().as_secs_f64()
    });
    println!(
        "read bandwidth, 128 KiB (L2): {:.1} GB/s",
        (reps * buf.len() * 4) as f64 / s / 1e9
    );
}
