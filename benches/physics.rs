//! Criterion benchmarks of the plant (f32 form): one sub-step per robot and integrator, and a
//! control step robot by robot against eight robots in vector lanes.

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

/// One control step (10 sub-steps, the default Δt / dt_sim) of 1024 seated robots, as training
/// steps them: robot by robot (`batch::advance`) against eight at a time in vector lanes
/// (`batch::advance_lanes`, the same bits).
fn control_step(c: &mut Criterion) {
    use standup::robot::lane::LANES;
    let mut g = c.benchmark_group("control_step");
    let n = 1024usize;
    let p = RobotParams::default();
    let plant = Plant::new(&p, Switches::default());
    let start = robot::initial_state(&p, &plant);
    let target = robot::initial_target(&p);
    let mut states = vec![start; n];
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("advance", |b| {
        b.iter(|| {
            for s in states.iter_mut() {
                batch::advance(&plant, s, target, 10);
            }
        })
    });
    let mut groups = vec![[start; LANES]; n / LANES];
    let targets = [target; LANES];
    g.bench_function("advance_lanes", |b| {
        b.iter(|| {
            for s in groups.iter_mut() {
                batch::advance_lanes(&plant, s, &targets, 10);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, substep, control_step);
criterion_main!(benches);
