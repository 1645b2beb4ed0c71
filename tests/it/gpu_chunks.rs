//! A GPU population split into chunks of learners (each chunk's buffers one binding each, so
//! that a population is bounded by the device's memory rather than by one binding) computes
//! what the same population in one chunk does, bit for bit: counters, events, networks and
//! plant states over several calls with trial ends, and the host's reads and writes of single
//! learners on either side of a chunk boundary. A learner too large for one binding is
//! refused, naming the buffer. On whatever adapter wgpu finds (lavapipe in CI), with a small
//! binding cap forced through `GpuBackend::with_limits` or `STANDUP_GPU_MAX_BINDING`.

use standup::gpu::GpuContext;
use standup::learner::{status, Hyper, Schedule};
use standup::population::{gpu::GpuBackend, Backend, Event, LearnerSpec, Population};
use standup::robot::RobotParams;
use standup::task::plain::{Plain, PlainParams};
use std::process::Command;

fn ctx() -> GpuContext {
    GpuContext::new().expect("a GPU adapter (lavapipe in CI)")
}

/// Eleven plain learners whose networks grow by a unit on most steps, to 64 units.
fn population() -> Population<Plain> {
    let task = Plain::new(PlainParams::default(), RobotParams::default(), 0.01).unwrap();
    let hyper = Hyper {
        e_max: 0.0,
        a_min: 1.0,
        k_max_critic: 64,
        k_max_actor: 64,
        ..Hyper::default()
    };
    let specs: Vec<LearnerSpec> = (0..11)
        .map(|seed| LearnerSpec {
            seed: 40 + seed,
            hyper: hyper.clone(),
            schedule: Schedule {
                trials: 50,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect();
    Population::new(task, &specs).unwrap()
}

/// A binding cap that holds the networks of four learners and not of five (the networks are
/// each learner's largest buffer here).
fn cap_of_four(pop: &Population<Plain>) -> u64 {
    4 * pop.layout.nets_len() as u64 * 4 + 4
}

/// The backend over `pop`: in one chunk, or (`split`) in chunks of 4, 4 and 3 learners.
fn backend(pop: &Population<Plain>, split: bool) -> GpuBackend {
    let cap = split.then(|| cap_of_four(pop));
    let g = GpuBackend::with_limits(ctx(), pop, None, cap).unwrap();
    let want: &[usize] = if split { &[4, 4, 3] } else { &[11] };
    assert_eq!(g.chunk_lens(), want);
    g
}

/// Whether two populations hold the same counters, networks, scratch and plant states, bit
/// for bit.
fn same_bits(a: &Population<Plain>, b: &Population<Plain>, what: &str) {
    for i in 0..a.len() {
        assert_eq!(
            a.counters[i], b.counters[i],
            "{what}: learner {i}'s counters"
        );
    }
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(bits(&a.nets) == bits(&b.nets), "{what}: networks differ");
    assert!(
        bits(&a.scratch) == bits(&b.scratch),
        "{what}: scratch differs"
    );
    assert!(
        bits(&a.state) == bits(&b.state),
        "{what}: plant states differ"
    );
}

/// One call of `steps` steps on both; their events, after checking they agree.
fn run_both(
    a: (&mut GpuBackend, &mut Population<Plain>),
    b: (&mut GpuBackend, &mut Population<Plain>),
    steps: u32,
) -> Vec<(usize, Event)> {
    a.0.run(a.1, steps);
    b.0.run(b.1, steps);
    assert_eq!(a.1.counters, b.1.counters);
    let (ea, eb) = (a.1.take_events(), b.1.take_events());
    assert_eq!(ea, eb);
    ea
}

#[test]
fn three_chunks_of_unequal_sizes_compute_what_one_chunk_does() {
    let mut one = population();
    let mut three = population();
    let mut g1 = backend(&one, false);
    let mut g3 = backend(&three, true);
    let mut trial_ends = 0;
    for _ in 0..4 {
        let events = run_both((&mut g1, &mut one), (&mut g3, &mut three), 400);
        trial_ends += events
            .iter()
            .filter(|(_, e)| matches!(e, Event::TrialEnded { .. }))
            .count();
    }
    assert!(trial_ends >= 11, "only {trial_ends} trials ended");
    assert!(one.counters.iter().all(|c| c.units[0] > 1), "no unit grew");
    g1.sync_to_host(&mut one);
    g3.sync_to_host(&mut three);
    same_bits(&one, &three, "after 4 calls");
    assert_eq!(
        g1.evaluate_networks(&mut one),
        g3.evaluate_networks(&mut three)
    );
}

#[test]
fn host_reads_and_writes_cross_the_chunk_boundaries() {
    let mut one = population();
    let mut three = population();
    let mut g1 = backend(&one, false);
    let mut g3 = backend(&three, true);
    run_both((&mut g1, &mut one), (&mut g3, &mut three), 300);
    // One learner's networks: the first and last of every chunk.
    for i in [0, 3, 4, 7, 8, 10] {
        let (a, b) = (g1.learner_nets(&one, i), g3.learner_nets(&three, i));
        assert!(a == b, "learner {i}'s networks differ");
        assert!(
            a.iter().any(|&x| x != 0.0),
            "learner {i}'s networks are empty"
        );
    }
    g1.sync_to_host(&mut one);
    g3.sync_to_host(&mut three);
    same_bits(&one, &three, "after one call");
    // A plan written into single plants on either side of the boundaries: learner 0's plant.
    let plant_len = one.layout.plant_len;
    let words: Vec<f32> = one.state[..plant_len].to_vec();
    for i in [3, 4, 8, 10] {
        g1.write_plant(&mut one, i, 0, &words);
        g3.write_plant(&mut three, i, 0, &words);
    }
    // A driver's decision for the last learner of the second chunk and the first of the third.
    for i in [7, 8] {
        g1.finish(&mut one, i, status::BUDGET);
        g3.finish(&mut three, i, status::BUDGET);
    }
    run_both((&mut g1, &mut one), (&mut g3, &mut three), 300);
    for i in [7, 8] {
        assert_eq!(three.counters[i].status, status::BUDGET, "learner {i}");
    }
    g1.sync_to_host(&mut one);
    g3.sync_to_host(&mut three);
    same_bits(&one, &three, "after the writes");
    // The host changes learner 3 (the end of the first chunk) into a copy of learner 5 and
    // uploads; a download gives back what was uploaded, and both go on alike.
    for pop in [&mut one, &mut three] {
        let lay = pop.layout;
        for (v, len) in [
            (&mut pop.nets, lay.nets_len()),
            (&mut pop.scratch, lay.scratch_len()),
            (&mut pop.state, lay.state_len()),
        ] {
            v.copy_within(5 * len..6 * len, 3 * len);
        }
        pop.counters[3] = pop.counters[5];
    }
    g1.upload(&one);
    g3.upload(&three);
    let uploaded = (
        three.nets.clone(),
        three.state.clone(),
        three.counters.clone(),
    );
    g3.sync_to_host(&mut three);
    assert!(
        uploaded
            == (
                three.nets.clone(),
                three.state.clone(),
                three.counters.clone()
            )
    );
    run_both((&mut g1, &mut one), (&mut g3, &mut three), 300);
    assert_eq!(
        one.counters[3], one.counters[5],
        "the copy went on as its original"
    );
    g1.sync_to_host(&mut one);
    g3.sync_to_host(&mut three);
    same_bits(&one, &three, "after the upload");
}

#[test]
fn a_learner_larger_than_a_binding_is_refused_naming_the_buffer() {
    let pop = population();
    let nets = pop.layout.nets_len() as u64 * 4;
    let e = match GpuBackend::with_limits(ctx(), &pop, None, Some(nets - 4)) {
        Ok(_) => panic!("a binding of {} bytes took a learner's networks", nets - 4),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("the networks of one learner"), "{e}");
    assert!(e.contains(&format!("{nets} bytes")), "{e}");
    assert!(
        e.contains(&format!("{} bytes per binding", nets - 4)),
        "{e}"
    );
    // A cap of exactly one learner's largest buffer: a chunk per learner.
    let g = GpuBackend::with_limits(ctx(), &pop, None, Some(nets)).unwrap();
    assert_eq!(g.chunk_lens(), vec![1; 11]);
}

fn train(dir: &std::path::Path, env: &[(&str, &str)]) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_standup"));
    c.args([
        "train",
        "--task",
        "plain",
        "--out",
        dir.to_str().unwrap(),
        "--learners",
        "5",
        "--trials",
        "2",
        "--quiet",
        "--backend",
        "gpu",
        "--allow-software-adapter",
    ])
    .env("XDG_RUNTIME_DIR", std::env::temp_dir())
    .env_remove("STANDUP_GPU_MAX_BINDING");
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("run standup")
}

/// `STANDUP_GPU_MAX_BINDING` lowers the binding limit of `train`: a bad value and a limit
/// below one learner's networks are refused with exit 2 and a message naming them; a limit of
/// two learners' networks trains the same runs as none.
#[test]
fn standup_gpu_max_binding_splits_a_training_population() {
    let t = tempfile::tempdir().unwrap();
    let o = train(&t.path().join("bad"), &[("STANDUP_GPU_MAX_BINDING", "2GB")]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("STANDUP_GPU_MAX_BINDING = \"2GB\""), "{e}");
    let o = train(
        &t.path().join("small"),
        &[("STANDUP_GPU_MAX_BINDING", "1000")],
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("the networks of one learner"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    // The default plain learner's networks: 112,000 bytes (`sweep --dry-run` prints them).
    let mut records = Vec::new();
    for (name, env) in [("one", None), ("three", Some("224004"))] {
        let dir = t.path().join(name);
        let env: Vec<(&str, &str)> = env
            .map(|v| ("STANDUP_GPU_MAX_BINDING", v))
            .into_iter()
            .collect();
        let o = train(&dir, &env);
        assert!(
            o.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let mut r = standup::results::read_records(&dir.join("runs.jsonl")).unwrap();
        r.sort_by_key(|r| r.seed);
        assert_eq!(r.len(), 5);
        records.push(r);
    }
    for (a, b) in records[0].iter().zip(&records[1]) {
        assert_eq!(a.run_id, b.run_id);
        assert_eq!(
            (
                a.success,
                a.trials,
                &a.units,
                &a.outcome,
                a.trials_to_success
            ),
            (
                b.success,
                b.trials,
                &b.units,
                &b.outcome,
                b.trials_to_success
            ),
            "seed {}",
            a.seed
        );
        assert_eq!(
            a.sim_seconds.to_bits(),
            b.sim_seconds.to_bits(),
            "seed {}",
            a.seed
        );
    }
}
