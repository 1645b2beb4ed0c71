//! The upper level of `hierarchical-learned`: Watkins's Q(λ) checked by hand and on a small
//! problem with known values; the plan reaches the kernels (sub-goals, pairs, the stop at a
//! trial's end) on the CPU and the GPU backends alike.

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use standup::gpu::GpuContext;
use standup::learner::{Hyper, Schedule};
use standup::population::gpu::GpuBackend;
use standup::population::{cpu::CpuBackend, Backend, Event, LearnerSpec, Population};
use standup::robot::{self, batch, Plant, RobotParams, Switches};
use standup::task::hierarchical::upper::{
    credited, end_reward, plan_subgoals, QLambda, Scheduler, UpperParams,
};
use standup::task::hierarchical::{plan_words, Hierarchical, HierarchicalParams, PLAN_OFFSET};
use standup::task::plain::PlainParams;
use standup::task::Task;

fn params(alpha: f32, gamma: f32, lambda: f32, epsilon: f32) -> UpperParams {
    UpperParams {
        alpha,
        gamma,
        lambda,
        epsilon,
        ..UpperParams::default()
    }
}

fn close(a: f32, b: f32) -> bool {
    (a - b).abs() < 1e-6
}

/// Two candidates, Q(x0, ·) = (0.2, 0), Q(c0, ·) = (0.5, 0.1); α 0.5, γ 0.9, λ 0.8.
fn start() -> QLambda {
    let mut q = QLambda::new(2, 0.0);
    q.q[..4].copy_from_slice(&[0.2, 0.0, 0.5, 0.1]);
    q
}

#[test]
fn one_trial_updates_q_as_watkins_q_lambda_by_hand() {
    let p = params(0.5, 0.9, 0.8, 0.0);

    // Plan (0, 0), both sub-goals reached, success (+1). Step 1: δ = 0 + 0.9·0.5 − 0.2 =
    // 0.25, Q(x0, 0) = 0.325; the next choice is greedy, so e(x0, 0) = γλ = 0.72. Step 2:
    // δ = 1 − 0.5 = 0.5, Q(c0, 0) = 0.75 and Q(x0, 0) += 0.5·0.5·0.72 = 0.18.
    let mut q = start();
    let d = q.update(&p, [0, 0], 2, end_reward(true, 2, 3));
    assert!(close(d[0], 0.25) && close(d[1], 0.5), "{d:?}");
    assert!(close(q.q[0], 0.505), "{:?}", q.q);
    assert!(close(q.q[2], 0.75), "{:?}", q.q);
    assert!(close(q.q[1], 0.0) && close(q.q[3], 0.1), "{:?}", q.q);

    // Plan (0, 1): the second choice is not greedy, the trace is cut.
    let mut q = start();
    q.update(&p, [0, 1], 2, 1.0);
    assert!(close(q.q[0], 0.325), "{:?}", q.q);
    assert!(close(q.q[3], 0.55), "{:?}", q.q);

    // Sub-goal 1 never reached (a fall, −1): only the first choice learns, no bootstrap.
    let mut q = start();
    let d = q.update(&p, [0, 1], 0, end_reward(false, 0, 3));
    assert_eq!(d.len(), 1);
    assert!(close(q.q[0], -0.4), "{:?}", q.q);
    assert!(close(q.q[2], 0.5) && close(q.q[3], 0.1), "{:?}", q.q);

    // The end reward: +1 for a success, else k/3 − 1.
    assert!(close(end_reward(false, 1, 3), -2.0 / 3.0));
    assert!(close(end_reward(false, 2, 3), -1.0 / 3.0));
}

/// A problem with three candidates and known action values: sub-goal a is reached with
/// probability c1[a], then sub-goal b with c2[a][b], then the trial succeeds with s[b].
#[test]
fn q_lambda_learns_the_values_of_a_small_problem() {
    let c1 = [0.9, 0.5, 0.2];
    let c2 = [[0.3, 0.8, 0.6], [0.9, 0.9, 0.9], [0.5, 0.5, 0.5]];
    let s = [0.1, 0.7, 0.3];
    // γ = 1: Q*(c_a, b) = c2·(s·1 + (1 − s)·(−1/3)) + (1 − c2)·(−2/3);
    // Q*(x0, a) = c1·max_b Q*(c_a, b) + (1 − c1)·(−1).
    let mut q2 = [[0.0f32; 3]; 3];
    let mut q1 = [0.0f32; 3];
    for a in 0..3 {
        for b in 0..3 {
            q2[a][b] = c2[a][b] * (s[b] - (1.0 - s[b]) / 3.0) - (1.0 - c2[a][b]) * 2.0 / 3.0;
        }
        let best = q2[a].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        q1[a] = c1[a] * best - (1.0 - c1[a]);
    }
    for lambda in [0.0, 0.9] {
        let p = UpperParams {
            candidates: UpperParams::default().candidates[..3].to_vec(),
            ..params(0.001, 1.0, lambda, 0.5)
        };
        let mut q = QLambda::new(3, 0.0);
        let mut rng = StdRng::seed_from_u64(11);
        for trial in 0..400_000 {
            let plan = q.plan(&p, 3, trial);
            let [a, b] = plan;
            let (done, success) = if rng.random::<f32>() >= c1[a] {
                (0, false)
            } else if rng.random::<f32>() >= c2[a][b] {
                (1, false)
            } else {
                (2, rng.random::<f32>() < s[b])
            };
            q.update(&p, plan, done, end_reward(success, done, 3));
        }
        for a in 0..3 {
            assert!(
                (q.row(0)[a] - q1[a]).abs() < 0.05,
                "λ {lambda}: Q(x0, {a}) = {}, Q* = {}",
                q.row(0)[a],
                q1[a]
            );
            for (b, (&got, &want)) in q.row(1 + a).iter().zip(&q2[a]).enumerate() {
                assert!(
                    (got - want).abs() < 0.05,
                    "λ {lambda}: Q(c{a}, {b}) = {got}, Q* = {want}"
                );
            }
        }
        // The optimum: sub-goal 0 (likely reached), then 1 (reached and most successful).
        assert_eq!(q.greedy_plan(), [0, 1], "λ {lambda}");
    }
}

/// A skip (the candidate just reached, chosen again) completes its sub-task at once and is no
/// sub-task of its own: a trial that ends in the final sub-task after a skip scores −2/3, as
/// one that never reached its second sub-goal; after two sub-goals −1/3; a success +1 either
/// way. Otherwise a skip would be worth more than any second sub-goal not yet learned.
#[test]
fn a_skip_earns_no_credit_of_its_own() {
    let p = params(0.5, 1.0, 0.0, 0.0);
    let n = p.candidates.len();
    // Learner 0's trial 0 with plan (0, second), forced by Q; both sub-goals are reached.
    // Returns Q(c0, second) after the update.
    let run = |second: usize, success: bool| -> f32 {
        let mut s = Scheduler::new(&p, [0.0; 3], &[5]);
        s.q[0].q[0] = 0.1; // Q(x0, 0)
        s.q[0].q[n + second] = 0.1; // Q(c0, second)
        let (goals, pairs) = plan_subgoals(&p, [0, second], [0.0; 3]);
        let want = plan_words(goals, pairs);
        let words = s.plan_trial(0, 0);
        let bits = |w: &[f32]| w.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&words), bits(&want), "plan (0, {second}) expected");
        s.subtask_reached(0, 1);
        s.subtask_reached(0, 2);
        assert!(s.trial_ended(0, 0, success, false).is_none());
        s.q[0].row(1)[second]
    };
    let after = |end: f32| 0.1 + 0.5 * (end - 0.1);
    for (second, success, end) in [
        (0, false, -2.0 / 3.0),
        (1, false, -1.0 / 3.0),
        (0, true, 1.0),
        (1, true, 1.0),
    ] {
        let q = run(second, success);
        assert!(
            close(q, after(end)),
            "plan (0, {second}), success {success}: Q(c0, {second}) = {q}, want {}",
            after(end)
        );
    }
    assert_eq!(credited([2, 2], 2, false), 1);
    assert_eq!(credited([2, 2], 1, false), 1);
    assert_eq!(credited([2, 1], 2, false), 2);
    assert_eq!(credited([2, 2], 2, true), 2);
}

#[test]
fn plans_explore_at_the_rate_epsilon_and_repeat_by_seed() {
    let p = params(0.1, 1.0, 0.9, 0.2);
    let mut q = QLambda::new(5, 0.0);
    q.q[2] = 1.0; // greedy first choice: 2
    let n = 20_000;
    let other = (0..n).filter(|&t| q.plan(&p, 7, t)[0] != 2).count();
    // ε (n − 1)/n of the choices leave the greedy one: 0.16.
    let rate = other as f64 / n as f64;
    assert!((rate - 0.16).abs() < 0.01, "{rate}");
    assert_eq!(q.plan(&p, 7, 123), q.plan(&p, 7, 123));
    let differs = (0..200).any(|t| q.plan(&p, 7, t) != q.plan(&p, 8, t));
    assert!(differs, "seeds draw their own choices");
}

/// A learned task whose candidate 0 is the settled start posture: choosing it completes
/// sub-task 1 at the first step.
fn learned() -> (Hierarchical, UpperParams) {
    let p = RobotParams::default();
    let plant = Plant::new(&p, Switches::default());
    let o = batch::observe(&plant, &robot::initial_state(&p, &plant));
    let here = [o.theta1, o.theta2, o.pitch];
    let upper = UpperParams {
        candidates: vec![here, [2.1, -2.1, 0.5], [1.05, -1.05, 0.35]],
        ..UpperParams::default()
    };
    let t = Hierarchical::learned(
        HierarchicalParams::default(),
        upper.clone(),
        PlainParams::default(),
        p,
        0.01,
    )
    .unwrap();
    (t, upper)
}

fn learned_population() -> Population<Hierarchical> {
    let (t, upper) = learned();
    let specs: Vec<LearnerSpec> = (0..3)
        .map(|seed| LearnerSpec {
            seed,
            hyper: Hyper {
                sigma0: 0.0,
                eta_v: 0.0,
                eta_a: 0.0,
                k_max_critic: 50,
                k_max_actor: 50,
                ..Hyper::default()
            },
            schedule: Schedule {
                trials: 5,
                stop_at_success: false,
                chunk: 1,
                eval_every: 0,
                ..Default::default()
            },
        })
        .collect();
    let mut pop = Population::new(t, &specs).unwrap();
    // Learner i: sub-goal 1 = the start posture (candidate 0), sub-goal 2 = candidate 1 + i%2.
    for i in 0..3 {
        let (goals, pairs) = plan_subgoals(&upper, [0, 1 + i % 2], [0.0; 3]);
        pop.write_plant(i, PLAN_OFFSET, &plan_words(goals, pairs));
    }
    pop
}

fn check_plan(backend: &mut dyn Backend<Hierarchical>, pop: &mut Population<Hierarchical>) {
    assert_eq!(pop.task.name(), "hierarchical-learned");
    assert_eq!(pop.layout.n_pairs, 4);
    // One call far longer than a trial: each learner stops at the end of its first trial.
    backend.run(pop, 3000);
    for (i, c) in pop.counters.iter().enumerate() {
        let b = 1 + i % 2;
        assert_eq!(
            c.trial,
            1,
            "{} learner {i}: one trial, then a stop",
            backend.name()
        );
        assert_eq!(c.step, 1000, "learner {i}: the trial ran its 10 s");
        assert_eq!(
            c.best_subtask, 1,
            "learner {i}: sub-goal 1 at the start, then no more"
        );
        // Pairs: candidate 0 (sub-task 1) and candidate b (sub-task 2) have units; the other
        // candidate and the final posture's pair (3) have none.
        for pair in 0..4 {
            let used = pair == 0 || pair == b;
            assert_eq!(
                c.units[2 * pair] > 0,
                used,
                "{} learner {i} pair {pair}: units {:?}",
                backend.name(),
                &c.units[..8]
            );
        }
    }
    let events = pop.take_events();
    for i in 0..3 {
        let mine: Vec<Event> = events
            .iter()
            .filter(|(l, _)| *l == i)
            .map(|(_, e)| *e)
            .collect();
        assert_eq!(mine.len(), 2, "{mine:?}");
        assert_eq!(
            mine[0],
            Event::SubtaskReached {
                trial: 0,
                subtask: 1,
                step: 1
            }
        );
        assert!(matches!(mine[1], Event::TrialEnded { trial: 0, .. }));
    }
    // The next call goes on with trial 1 (the plan left as it was).
    backend.run(pop, 5);
    assert!(pop.counters.iter().all(|c| c.trial == 1 && c.step == 5));
}

#[test]
fn the_plan_picks_sub_goals_and_pairs_and_a_trial_end_stops_the_cpu() {
    let mut pop = learned_population();
    check_plan(&mut CpuBackend::new(2).unwrap(), &mut pop);
}

#[test]
fn the_plan_picks_sub_goals_and_pairs_and_a_trial_end_stops_the_gpu() {
    let mut pop = learned_population();
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let mut gpu = GpuBackend::new(ctx, &pop).unwrap();
    check_plan(&mut gpu, &mut pop);
}

#[test]
fn a_plan_written_between_calls_reaches_the_gpu() {
    let mut pop = learned_population();
    let (_, upper) = learned();
    let ctx = GpuContext::new().expect("a GPU adapter (lavapipe in CI)");
    let mut gpu = GpuBackend::new(ctx, &pop).unwrap();
    gpu.run(&mut pop, 3000);
    pop.take_events();
    // Trial 1 of learner 0: the final posture straight after the start (plan (0, 0): sub-task
    // 2 is complete at once as well).
    let (goals, pairs) = plan_subgoals(&upper, [0, 0], [0.0; 3]);
    gpu.write_plant(&mut pop, 0, PLAN_OFFSET, &plan_words(goals, pairs));
    gpu.run(&mut pop, 3);
    let reached: Vec<u32> = pop
        .take_events()
        .iter()
        .filter_map(|(l, e)| match e {
            Event::SubtaskReached { subtask, .. } if *l == 0 => Some(*subtask),
            _ => None,
        })
        .collect();
    assert_eq!(
        reached,
        vec![1, 2],
        "sub-tasks 1 and 2 complete at the first steps"
    );
    gpu.sync_to_host(&mut pop);
    assert!(pop.counters[0].units[6] > 0, "the final pair (3) took over");
}

fn train(dir: &std::path::Path, backend: &str) -> Vec<standup::results::RunRecord> {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_standup"))
        .args([
            "train",
            "--task",
            "hierarchical-learned",
            "--seeds",
            "0..6",
            "--trials",
            "12",
            "--quiet",
            "--backend",
            backend,
            "--allow-software-adapter",
            "--set",
            "learner.k_max_critic=200",
            "--set",
            "learner.k_max_actor=200",
            "--out",
            dir.to_str().unwrap(),
        ])
        .output()
        .expect("run standup");
    assert!(
        out.status.success(),
        "{backend}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut r = standup::results::read_records(&dir.join("runs.jsonl")).unwrap();
    r.sort_by_key(|r| r.seed);
    r
}

#[test]
fn the_upper_level_learns_the_same_on_both_backends() {
    let tmp = tempfile::tempdir().unwrap();
    let cpu = train(&tmp.path().join("cpu"), "cpu");
    let gpu = train(&tmp.path().join("gpu"), "gpu");
    assert_eq!(cpu.len(), 6);
    // On a software adapter (lavapipe in CI) the lower levels agree run by run. On hardware,
    // whose exp, sin and cos are approximate, 12 learning trials part them; there the
    // per-backend properties below still hold, and the successes agree as samples (Wilson
    // 95 % intervals of the 6 runs overlap).
    let software =
        standup::gpu::GpuContext::new().is_ok_and(|c| standup::train::is_software(&c.info));
    if !software {
        use standup::report::wilson;
        let ok = |r: &[standup::results::RunRecord]| {
            wilson(r.iter().filter(|r| r.success).count(), r.len())
        };
        let (wc, wg) = (ok(&cpu), ok(&gpu));
        assert!(wc.0 <= wg.1 && wg.0 <= wc.1, "successes {wc:?} vs {wg:?}");
    }
    for (c, g) in cpu.iter().zip(&gpu) {
        let (uc, ug) = (c.upper.as_ref().unwrap(), g.upper.as_ref().unwrap());
        if software {
            // The scheduler is the same CPU code on both; it sees the same sub-task
            // completions and successes when the lower levels agree, so Q agrees bit for bit.
            assert_eq!(uc, ug, "seed {}", c.seed);
            assert_eq!(c.outcome, g.outcome);
        }
        assert_eq!(
            ug.recent_first.iter().sum::<u32>(),
            12,
            "one plan per trial on the GPU"
        );
        assert_eq!(
            uc.recent_first.iter().sum::<u32>(),
            12,
            "one plan per trial"
        );
        assert!(uc.q_start.iter().all(|q| (-1.0..=1.0).contains(q)));
        // The upper level explores: q_init 0 lies above every outcome but a success, so a
        // learner that has not succeeded tries every candidate first.
        assert!(
            c.success || uc.recent_first.iter().all(|&k| k > 0),
            "seed {}: first choices {:?}",
            c.seed,
            uc.recent_first
        );
    }
}
