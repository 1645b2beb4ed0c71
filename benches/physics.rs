//! Criterion benchmark of the batched physics sub-step (f32 form), per robot and integrator.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use standup::robot::{self, batch, Integrator, Plant, RobotParams, Switches};

fn substep(c: &mut Criterion) {
    let mut g = c.benchmark_group("batched_substep");
    let n = 1024usize;
    for integrator in [Integrator::Rk4, Integrator::SemiImplicitEuler] {
        let p = RobotParams {
            integrator,
            ..RobotParams::default()
        };
        let plant = Plant::new(&p, Switches::default());
        let start = robot::initial_state(&p, &plant);
        let mut states = vec![start; n];
        let target = robot::initial_target(&p);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_with_input(
            BenchmarkId::new(format!("{integrator:?}"), n),
            &n,
            |b, _| {
                b.iter(|| {
                    for s in states.iter_mut() {
                        batch::substep(&plant, s, target);
                    }
                })
            },
        );
    }
    g.finish();
}

criterion_group!(benches, substep);
criterion_main!(benches);
