//! Continuous-time TD actor–critic: noise process, TD error, critic convergence, allocation
//! scheduling, divergence (docs/model.md §4.1, §4.2, §11).

use standup::learner::{
    self, noise_coefficient, noise_next, squash, status, td_error, Basis, Hyper, Params, Schedule,
};
use standup::population::cpu::CpuBackend;
use standup::population::{Backend, Event, LearnerSpec, Population};
use standup::rng;
use standup::task::{StepEnd, Task, Transition};

/// A 1-D plant that drifts at constant speed whatever the action: x_k = x0 + c k Δt.
/// Reward r = reward_slope · x + reward_offset; fails when x > x_fail; times out at `seconds`.
/// Learner seed `nan_seed` gets a NaN reward at its 50th step.
#[derive(Debug, Clone)]
struct Drift {
    speed: f32,
    reward_slope: f32,
    reward_offset: f32,
    x_fail: f32,
    seconds: f32,
    nan_seed: u32,
}

impl Default for Drift {
    fn default() -> Self {
        Drift {
            speed: 0.5,
            reward_slope: 0.0,
            reward_offset: -0.5,
            x_fail: f32::INFINITY,
            seconds: 2.0,
            nan_seed: u32::MAX,
        }
    }
}

impl Task for Drift {
    fn name(&self) -> &'static str {
        "drift"
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn state_len(&self) -> usize {
        4 // x, t, steps, seed
    }
    fn reward_range(&self) -> (f32, f32) {
        (-1.0, 0.0)
    }
    fn default_mu(&self) -> Vec<f32> {
        vec![2.0]
    }
    fn action_map(&self, _j: usize) -> (f32, f32) {
        (0.0, 1.0)
    }
    fn trial_seconds(&self) -> f32 {
        self.seconds
    }
    fn reset(&self, seed: u32, _trial: u32, s: &mut [f32]) {
        s[0] = 0.0;
        s[1] = 0.0;
        s[2] = 0.0;
        s[3] = seed as f32;
    }
    fn observe(&self, s: &[f32], _sub: usize, obs: &mut [f32]) {
        obs[0] = s[0];
    }
    fn advance(&self, s: &mut [f32], _a: &[f32], _sub: usize, dt: f32) -> Transition {
        s[2] += 1.0;
        s[0] = self.speed * s[2] * dt;
        s[1] = s[2] * dt;
        let mut reward = self.reward_slope * s[0] + self.reward_offset;
        if s[3] as u32 == self.nan_seed && s[2] == 50.0 {
            reward = f32::NAN;
        }
        let end = if s[0] > self.x_fail {
            StepEnd::Failed
        } else if s[1] >= self.seconds - 0.5 * dt {
            StepEnd::Timeout
        } else {
            StepEnd::Running
        };
        Transition {
            reward,
            end,
            success: false,
        }
    }
}

fn spec(seed: u32, hyper: Hyper, trials: u32) -> LearnerSpec {
    LearnerSpec {
        seed,
        hyper,
        schedule: Schedule {
            trials,
            stop_at_success: false,
            chunk: 1,
            eval_every: 0,
            ..Default::default()
        },
    }
}

#[test]
fn exploration_noise_is_stationary_with_the_right_autocorrelation() {
    let (dt, tau_n) = (0.01f32, 0.1f32);
    let a = noise_coefficient(dt, tau_n);
    assert!((a - (-0.1f32).exp()).abs() < 1e-7);
    // The learner's recursion and keys: n_0 from step 0, ξ from steps 1, 2, ...
    let (seed, trial) = (11, 4);
    let stream = rng::stream::ACTOR_NOISE;
    let n_steps = 400_000u32;
    let mut n = rng::normal(seed, trial, 0, stream);
    let (mut s1, mut s2, mut s11) = (0f64, 0f64, 0f64);
    let mut prev = n as f64;
    for k in 1..=n_steps {
        n = noise_next(n, a, rng::normal(seed, trial, k, stream));
        let z = n as f64;
        s1 += z;
        s2 += z * z;
        s11 += z * prev;
        prev = z;
    }
    let m = n_steps as f64;
    let mean = s1 / m;
    let var = s2 / m - mean * mean;
    let rho = (s11 / m - mean * mean) / var;
    // Effective sample size ≈ m (1 − a²)/(1 + a²) ≈ 40,000: standard error of the variance
    // ≈ 0.007, of the mean ≈ 0.02 (over 4 correlation times each), of ρ ≈ 0.001.
    assert!(mean.abs() < 0.06, "mean {mean}");
    assert!((var - 1.0).abs() < 0.04, "stationary variance {var}");
    assert!(
        (rho - a as f64).abs() < 0.005,
        "lag-1 autocorrelation {rho}, expected {a}"
    );

    // The noise the learner starts each trial from is N(0, 1) across trials.
    let (mut t1, mut t2) = (0f64, 0f64);
    for trial in 0..20_000 {
        let z = rng::normal(5, trial, 0, stream) as f64;
        t1 += z;
        t2 += z * z;
    }
    assert!((t1 / 20_000.0).abs() < 0.03);
    assert!((t2 / 20_000.0 - 1.0).abs() < 0.04);
}

#[test]
fn the_output_functions() {
    use standup::learner::{squash_with, Squash};
    for k in [Squash::Atan, Squash::Tanh, Squash::Clip] {
        let c = k.code();
        assert_eq!(squash_with(c, 0.0), 0.0, "{k:?}");
        // s'(0) = 1.
        assert!((squash_with(c, 1e-3) - 1e-3).abs() < 1e-7, "{k:?}");
        // Odd, bounded by 1, monotone.
        let mut last = -1.0f32;
        for i in -400..=400 {
            let z = i as f32 * 0.05;
            let s = squash_with(c, z);
            assert!((s + squash_with(c, -z)).abs() < 1e-6, "{k:?} odd at {z}");
            assert!(s.abs() <= 1.0 && s >= last, "{k:?} at {z}: {s}");
            last = s;
        }
    }
    // What 96 % of a half-range costs: atan z ≈ 10, tanh z ≈ 2, the clip 0.96.
    assert!(squash_with(Squash::Atan.code(), 9.0) < 0.96);
    assert!(squash_with(Squash::Atan.code(), 11.0) > 0.96);
    assert!(squash_with(Squash::Tanh.code(), 2.0) > 0.96);
    assert!(squash_with(Squash::Tanh.code(), 1.9) < 0.96);
    assert_eq!(squash_with(Squash::Clip.code(), 0.96), 0.96);
    assert_eq!(squash_with(Squash::Clip.code(), 7.0), 1.0);
    // The atan code is Doya's squash of docs/model.md §4.2.
    assert_eq!(squash_with(Squash::Atan.code(), 0.7), squash(0.7));
}

#[test]
fn squash_and_exploration_schedule() {
    assert_eq!(squash(0.0), 0.0);
    assert!((squash(1e-3) - 1e-3).abs() < 1e-8);
    assert!(squash(1e6) < 1.0 && squash(1e6) > 0.999);
    assert!((squash(-2.0) + squash(2.0)).abs() < 1e-7);
    let sigma = |v: f32| 0.5 * learner::exploration_share(v, -1.0, 0.0);
    assert_eq!(sigma(-5.0), 0.5);
    assert_eq!(sigma(0.5), 0.0);
    assert!((sigma(-0.25) - 0.125).abs() < 1e-7);
}

/// With learning off, a learner's δ on the drift trajectory equals the formula evaluated with
/// an independent evaluation of the known value function.
#[test]
fn td_error_matches_the_formula_on_a_known_trajectory() {
    let task = Drift {
        reward_slope: -0.3,
        reward_offset: 0.1,
        x_fail: 0.62,
        ..Drift::default()
    };
    let hyper = Hyper {
        eta_v: 0.0,
        eta_a: 0.0,
        e_max: 1e9, // no allocation
        tau: 0.8,
        ..Hyper::default()
    };
    let mut pop = Population::new(task.clone(), &[spec(1, hyper.clone(), 1)]).unwrap();
    let lay = pop.layout;
    let p = pop.params[0];
    assert!((p.v_fail + 0.8).abs() < 1e-7, "V_fail = −τ");
    // A known critic: a 12-unit grid on [−0.5, 1.5] with V(c) = sin(3c) at the centres.
    let mut critic = standup::gsbf::Gsbf::new(1, 1, 12);
    critic.view_mut().fill_grid(&[12], &[-0.5], &[1.5]).unwrap();
    for u in 0..12 {
        critic.data[24 + u] = (3.0 * critic.data[u]).sin();
    }
    {
        let l = pop.learner_mut(0);
        let (c0, _, _) = lay.pair_offsets(0);
        let region = lay.critic.len();
        // Copy the grid into the learner's (larger) critic region, layout by layout.
        let mut g = lay
            .critic
            .view_mut(&mut l.nets[c0..c0 + region], &mut l.ctr.units[0]);
        let src = critic.view();
        for u in 0..12 {
            assert!(g.add_unit(
                &src.centres[u..u + 1],
                &src.mu[u..u + 1],
                &src.weights[u..u + 1]
            ));
        }
    }
    let v = |x: f32| critic.view().output(&[x])[0];
    let dt = hyper.dt;
    let mut failed = false;
    for k in 0..200 {
        let x = task.speed * k as f32 * dt;
        let x1 = task.speed * (k + 1) as f32 * dt;
        let r = task.reward_slope * x1 + task.reward_offset;
        let info = {
            let mut l = pop.learner_mut(0);
            learner::step(&task, &lay, &p, &mut l)
        };
        let Some(info) = info else { break };
        assert!((info.v - v(x)).abs() < 1e-5, "V(x_{k})");
        let v_next = if x1 > task.x_fail { -0.8 } else { v(x1) };
        let expect = td_error(r, v(x), v_next, dt, 0.8);
        assert!(
            (info.delta - expect).abs() < 2e-3 * (1.0 + expect.abs()),
            "step {k}: δ {} expected {expect}",
            info.delta
        );
        // Written out: r + ((1 − Δt/τ) V' − V)/Δt.
        let by_hand = r + ((1.0 - dt / 0.8) * v_next - v(x)) / dt;
        assert!((expect - by_hand).abs() < 1e-4);
        if x1 > task.x_fail {
            assert_eq!(info.v_next, -0.8);
            assert_eq!(info.trial_end, Some((learner::TrialEnd::Failed, false)));
            failed = true;
            break;
        }
    }
    assert!(failed, "the drift plant should fail at x > 0.62");
    assert_eq!(pop.counters[0].status, status::BUDGET);
}

/// Constant reward r: the value of every state is r τ (with truncation at the timeout, the
/// fixed point of the discrete TD error is exactly V = r τ). The slope mode of the two-unit
/// critic converges slowly (its δ is partly cancelled by dV/dt), hence 300 short trials.
#[test]
fn critic_learns_the_value_of_a_constant_reward() {
    let task = Drift::default();
    let hyper = Hyper {
        eta_v: 2.0,
        eta_a: 0.0,
        ..Hyper::default()
    };
    let mut pop = Population::new(task, &[spec(2, hyper, 300)]).unwrap();
    let mut cpu = CpuBackend::new(1).unwrap();
    while !pop.all_finished() {
        cpu.run(&mut pop, 1000);
    }
    let c = pop.counters[0];
    assert_eq!(c.trial, 300);
    assert!(c.units[0] >= 1);
    let critic = learner::network(&pop.layout, pop.nets_of(0), &c, 0, false);
    for x in [0.0f32, 0.2, 0.5, 0.8, 0.95] {
        let v = critic.output(&[x])[0];
        assert!((v + 0.5).abs() < 0.02, "V({x}) = {v}, expected −0.5");
    }
}

#[test]
fn units_are_added_at_chunk_ends_with_zero_trace_and_capacity_is_reported() {
    let task = Drift {
        reward_slope: -1.0,
        reward_offset: 0.3,
        ..Drift::default()
    };
    let hyper = Hyper {
        k_max_critic: 3,
        mu: vec![8.0],
        ..Hyper::default()
    };
    let mut pop = Population::new(task.clone(), &[spec(3, hyper.clone(), 3)]).unwrap();
    let lay = pop.layout;
    let p = pop.params[0];
    // The first input gets a unit in each network at the trial start.
    {
        let mut l = pop.learner_mut(0);
        learner::start_trial(&task, &lay, &p, &mut l);
    }
    assert_eq!(pop.counters[0].units[0], 1);
    assert_eq!(pop.counters[0].units[1], 1);
    let mut added_at = None;
    for k in 0..400 {
        let before = pop.counters[0].units[0];
        {
            let mut l = pop.learner_mut(0);
            learner::step(&task, &lay, &p, &mut l).unwrap();
            // A pending request is not yet a unit: it is applied by the scheduler.
            assert_eq!(l.ctr.units[0], before);
            learner::apply_allocations(&lay, &p, &mut l);
        }
        if pop.counters[0].units[0] > before {
            let tr = learner::trace(&lay, pop.nets_of(0), 0);
            assert_eq!(tr[before as usize], 0.0, "new unit's trace starts at 0");
            added_at.get_or_insert(k);
        }
        if pop.counters[0].trial_started == 0 {
            break;
        }
    }
    assert!(added_at.is_some());
    let c = pop.counters[0];
    assert_eq!(c.units[0], 3, "capacity 3 reached");
    assert!(c.refused[0] > 0, "requests at capacity are counted");

    // With chunk T = 50, units appear only at multiples of 50 steps.
    let mut s = spec(4, hyper, 1);
    s.schedule.chunk = 50;
    let mut pop = Population::new(task, &[s]).unwrap();
    let mut cpu = CpuBackend::new(1).unwrap();
    let mut last = 0;
    for k in 1..=199u32 {
        cpu.run(&mut pop, 1);
        let u = pop.counters[0].units[0];
        if u != last && k > 1 {
            assert_eq!(k % 50, 0, "unit added at step {k}");
        }
        last = u;
    }
    assert!(last > 1);
}

#[test]
fn the_trial_return_sums_every_reward_times_dt_including_the_failing_step() {
    // r_k = −x_k − 0.1 with x_k = 0.005 k: the trial fails at step 101 (x > 0.5).
    let task = Drift {
        reward_slope: -1.0,
        reward_offset: -0.1,
        x_fail: 0.5,
        ..Drift::default()
    };
    let trials = 3;
    let mut pop = Population::new(task.clone(), &[spec(0, Hyper::default(), trials)]).unwrap();
    let (lay, p) = (pop.layout, pop.params[0]);
    let dt = p.dt;
    // Σ r_k Δt over k = 1..=101 in closed form.
    let n = 101.0;
    let expect = (-0.005 * n * (n + 1.0) / 2.0 - 0.1 * n) * dt as f64;
    let mut sum = 0.0f32;
    let mut ends = vec![];
    while let Some(info) = learner::step(&task, &lay, &p, &mut pop.learner_mut(0)) {
        sum += info.reward * dt;
        assert_eq!(pop.counters[0].trial_return, sum, "the running return");
        if let Some((how, _)) = info.trial_end {
            assert_eq!(how, learner::TrialEnd::Failed);
            let x = task.speed * 101.0 * dt;
            assert_eq!(
                info.reward,
                task.reward_slope * x + task.reward_offset,
                "the failing step's reward"
            );
            ends.push(sum);
            sum = 0.0;
        }
        learner::apply_allocations(&lay, &p, &mut pop.learner_mut(0));
    }
    assert_eq!(ends.len(), trials as usize);
    for r in &ends {
        assert!(
            (*r as f64 - expect).abs() < 1e-5,
            "return {r}, expected {expect}"
        );
    }

    // The backend's events carry the same returns; the counter restarts with each trial.
    let mut pop = Population::new(task, &[spec(0, Hyper::default(), trials)]).unwrap();
    let mut cpu = CpuBackend::new(1).unwrap();
    let mut rets = vec![];
    while !pop.all_finished() {
        cpu.run(&mut pop, 37);
        for (_, e) in pop.take_events() {
            if let Event::TrialEnded { ret, steps, .. } = e {
                assert_eq!(steps, 101 * (rets.len() as u32 + 1));
                rets.push(ret);
            }
        }
    }
    assert_eq!(rets, ends);
}

#[test]
fn a_diverging_learner_stops_and_the_others_go_on() {
    let task = Drift {
        nan_seed: 1,
        ..Drift::default()
    };
    let specs: Vec<_> = (0..3).map(|s| spec(s, Hyper::default(), 2)).collect();
    let mut pop = Population::new(task, &specs).unwrap();
    let mut cpu = CpuBackend::new(2).unwrap();
    let mut events = vec![];
    while !pop.all_finished() {
        cpu.run(&mut pop, 77);
        events.extend(pop.take_events());
    }
    assert_eq!(pop.counters[1].status, status::DIVERGED);
    assert_eq!(pop.counters[1].diverged_at, 49);
    assert!(events.contains(&(1, Event::Diverged { step: 49 })));
    for i in [0, 2] {
        assert_eq!(pop.counters[i].status, status::BUDGET);
        assert_eq!(pop.counters[i].trial, 2);
    }
    let ends = events
        .iter()
        .filter(|(i, e)| *i == 0 && matches!(e, Event::TrialEnded { .. }))
        .count();
    assert_eq!(ends, 2);
}

#[test]
fn bad_hyperparameters_are_rejected_with_the_field_name() {
    let bad = [
        Hyper {
            kappa: 0.0,
            ..Hyper::default()
        },
        Hyper {
            mu: vec![1.0, 2.0],
            ..Hyper::default()
        },
        Hyper {
            a_min: 1.5,
            ..Hyper::default()
        },
    ];
    for (h, name) in bad.into_iter().zip(["kappa", "mu", "a_min"]) {
        let e = Population::new(Drift::default(), &[spec(0, h, 1)]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains(name), "{e}");
    }
}

fn grid_hyper(v_init: f32) -> Hyper {
    Hyper {
        basis: Basis::Grid,
        grid_n: vec![4],
        grid_lo: vec![0.0],
        grid_hi: vec![2.0],
        eta_v: 5.0,
        eta_a: 1.0,
        v_init,
        ..Hyper::default()
    }
}

#[test]
fn grid_networks_are_filled_at_the_start_and_never_allocate() {
    let task = Drift::default();
    let mut pop = Population::new(task.clone(), &[spec(5, grid_hyper(-0.25), 300)]).unwrap();
    // The capacity is raised to the grid (the default K_max 500 is larger, so it stays).
    assert_eq!(pop.hypers[0].k_max_critic, 500);
    let lay = pop.layout;
    let p = pop.params[0];
    assert!(p.grid.get() && p.separable.get());
    {
        let mut l = pop.learner_mut(0);
        learner::start_trial(&task, &lay, &p, &mut l);
    }
    let c = pop.counters[0];
    assert_eq!((c.units[0], c.units[1]), (4, 4));
    let critic = learner::network(&lay, pop.nets_of(0), &c, 0, false);
    // Centres 0.25, 0.75, 1.25, 1.75; μ = 1/0.25; every critic weight is v_init.
    assert!((critic.centres[0] - 0.25).abs() < 1e-6);
    assert!((critic.centres[3] - 1.75).abs() < 1e-6);
    assert!((critic.mu[3] - 4.0).abs() < 1e-5);
    assert!(critic.weights[..4].iter().all(|&w| w == -0.25));
    assert!((critic.output(&[0.7])[0] + 0.25).abs() < 1e-3);
    let mut cpu = CpuBackend::new(1).unwrap();
    while !pop.all_finished() {
        cpu.run(&mut pop, 500);
    }
    let c = pop.counters[0];
    assert_eq!(c.trial, 300);
    assert_eq!((c.units[0], c.units[1]), (4, 4));
    assert_eq!(c.refused[..2], [0, 0]);
    assert_eq!(c.merged[..2], [0, 0]);
    // The critic moved from −0.25 towards the value of the constant reward, r τ = −0.5 (the
    // slope modes converge slowly, see `critic_learns_the_value_of_a_constant_reward`).
    let critic = learner::network(&pop.layout, pop.nets_of(0), &c, 0, false);
    for x in [0.1f32, 0.5] {
        let v = critic.output(&[x])[0];
        assert!((v + 0.5).abs() < 0.07, "V({x}) = {v}, expected −0.5");
    }
    // Near the trial's end (x = 1) the units are seen mostly through the bootstrap and lag.
    let v = critic.output(&[0.9])[0];
    assert!((-0.5..-0.3).contains(&v), "V(0.9) = {v}");

    // A grid larger than K_max raises the capacity to the grid.
    let big = Hyper {
        grid_n: vec![60],
        k_max_critic: 10,
        k_max_actor: 20,
        ..grid_hyper(0.0)
    };
    let pop = Population::new(task, &[spec(0, big, 1)]).unwrap();
    assert_eq!(pop.layout.critic.capacity, 60);
    assert_eq!(pop.layout.actor.capacity, 60);
}

#[test]
fn separable_and_generic_grid_evaluation_give_the_same_run() {
    let task = Drift {
        reward_slope: -1.0,
        reward_offset: 0.3,
        x_fail: 1.5,
        ..Drift::default()
    };
    let h = grid_hyper(0.0);
    let mut a = Population::new(task.clone(), &[spec(9, h.clone(), 20)]).unwrap();
    let mut b = Population::new(task.clone(), &[spec(9, h, 20)]).unwrap();
    let lay = a.layout;
    let pa = a.params[0];
    let pb = Params {
        separable: false.into(),
        ..pa
    };
    let mut max_dv = 0.0f32;
    for _ in 0..4000 {
        let ia = learner::step(&task, &lay, &pa, &mut a.learner_mut(0));
        let ib = learner::step(&task, &lay, &pb, &mut b.learner_mut(0));
        let (Some(ia), Some(ib)) = (ia, ib) else {
            assert_eq!(ia.is_none(), ib.is_none());
            break;
        };
        max_dv = max_dv
            .max((ia.v - ib.v).abs())
            .max((ia.delta - ib.delta).abs() * pa.dt);
        assert_eq!(ia.trial_end, ib.trial_end);
    }
    assert_eq!(a.counters[0].trial, b.counters[0].trial);
    assert!(a.counters[0].trial >= 10);
    assert!(max_dv < 1e-4, "largest difference {max_dv}");
}

#[test]
fn bad_grids_are_rejected_with_the_key() {
    let cases = [
        (
            Hyper {
                grid_n: vec![],
                ..grid_hyper(0.0)
            },
            "learner.grid_n",
        ),
        (
            Hyper {
                grid_n: vec![0],
                ..grid_hyper(0.0)
            },
            "learner.grid_n",
        ),
        (
            Hyper {
                grid_hi: vec![-1.0],
                ..grid_hyper(0.0)
            },
            "learner.grid_lo[0]",
        ),
        (
            Hyper {
                grid_lo: vec![0.0, 1.0],
                ..grid_hyper(0.0)
            },
            "learner.grid_lo",
        ),
    ];
    for (h, key) in cases {
        let e = Population::new(Drift::default(), &[spec(0, h, 1)]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
        assert!(e.to_string().contains(key), "{e}");
    }
    // Adaptive networks ignore the grid fields.
    let h = Hyper {
        basis: Basis::Adaptive,
        ..grid_hyper(0.0)
    };
    assert!(Population::new(Drift::default(), &[spec(0, h, 1)]).is_ok());
}

/// The CPU step reuses the critic basis b(x_{k+1}) of the step before as b(x_k). The value it
/// reports must still be a fresh evaluation of the current critic at x_k, bit for bit: on the
/// plain robot task with its default learner (units added, weights learning, trials ending),
/// compare every step's V_k with `GsbfView::evaluate` at the learner's input before the step.
#[test]
fn the_reused_critic_basis_gives_the_fresh_value_bit_for_bit() {
    use standup::config::{Experiment, TaskKind};
    use standup::task::plain::Plain;
    let e = Experiment::for_task(TaskKind::Plain);
    let task = Plain::new(e.plain.clone(), e.robot.clone(), e.learner.dt as f64).unwrap();
    let mut pop = Population::new(task.clone(), &[spec(3, e.learner.clone(), 1_000_000)]).unwrap();
    let lay = pop.layout;
    let p = pop.params[0];
    let (mut compared, mut trials_seen, mut max_units) = (0, 0, 0);
    let mut basis = vec![0.0; lay.critic.capacity];
    for _ in 0..4000 {
        let fresh = {
            let c = pop.counters[0];
            if c.trial_started == 0 {
                None
            } else {
                let o = lay.plant_len;
                let x: Vec<f32> = pop.state[o..o + lay.dim].to_vec();
                let critic = learner::network(&lay, pop.nets_of(0), &c, 0, false);
                let mut v = [0.0];
                critic.evaluate(&x, &mut basis, &mut v);
                Some(v[0])
            }
        };
        let info = {
            let mut l = pop.learner_mut(0);
            let info = learner::step(&task, &lay, &p, &mut l).expect("running");
            learner::apply_allocations(&lay, &p, &mut l);
            info
        };
        if let Some(v) = fresh {
            assert_eq!(info.v.to_bits(), v.to_bits(), "step {compared}");
            compared += 1;
        }
        if info.trial_end.is_some() {
            trials_seen += 1;
        }
        max_units = max_units.max(pop.counters[0].units[0]);
    }
    assert!(compared > 3900, "{compared} steps compared");
    assert!(trials_seen >= 2, "{trials_seen} trials ended");
    assert!(max_units >= 20, "the critic grew to {max_units} units only");
}

#[test]
fn the_actors_delta_is_clipped_and_scaled_by_the_exploration_share() {
    use standup::learner::{actor_delta, exploration_share};
    assert_eq!(actor_delta(7.0, 0.5, 5.0, true), 2.5);
    assert_eq!(actor_delta(-7.0, 0.5, 5.0, false), -5.0);
    assert_eq!(actor_delta(3.0, 0.25, 0.0, true), 0.75);
    assert_eq!(actor_delta(3.0, 0.25, 0.0, false), 3.0);
    assert_eq!(actor_delta(-30.0, 0.0, 5.0, true), 0.0);
    // The share is the schedule's clip((V1 − V)/(V1 − V0), 0, 1).
    for (v, share) in [
        (-3.0f32, 1.0),
        (-1.5, 0.75),
        (-0.5, 0.25),
        (0.0, 0.0),
        (0.6, 0.0),
    ] {
        assert_eq!(exploration_share(v, -2.0, 0.0), share, "V = {v}");
    }
}

/// One learner after `steps` steps on the drift task, whose reward falls as x grows.
fn drift_run(hyper: Hyper, steps: u32) -> Population<Drift> {
    let task = Drift {
        reward_slope: -1.0,
        reward_offset: 0.0,
        ..Drift::default()
    };
    let mut pop = Population::new(task, &[spec(7, hyper, 1000)]).unwrap();
    CpuBackend::new(1).unwrap().run(&mut pop, steps);
    pop
}

/// The actor's largest |w| after a drift run.
fn actor_weights_after(hyper: Hyper, steps: u32) -> f32 {
    let pop = drift_run(hyper, steps);
    let c = pop.counters[0];
    let actor = learner::network(&pop.layout, pop.nets_of(0), &c, 0, true);
    (0..actor.count)
        .flat_map(|u| (0..actor.shape.n_out).map(move |j| actor.weight(u, j)))
        .fold(0.0f32, |m, w| m.max(w.abs()))
}

#[test]
fn the_scaled_actor_does_not_move_where_nothing_was_explored() {
    // V1 far below every value: σ = 0 at every step, so no noise reaches the commands. Doya's
    // rule (the default) still moves the actor by η_A Δt δ n b^A; the scaled rule
    // leaves every weight at 0 (the first unit's 0, and new units' A + Δt·0).
    let base = Hyper {
        v0: Some(-100.0),
        v1: Some(-50.0),
        ..Hyper::default()
    };
    let doya = actor_weights_after(base.clone(), 400);
    assert!(doya > 1e-3, "Doya's rule: max |w| = {doya:e}");
    let scaled = actor_weights_after(
        Hyper {
            actor_sigma_scaled: true,
            ..base
        },
        400,
    );
    assert_eq!(scaled, 0.0);
}

#[test]
fn the_actors_delta_clip_bounds_its_steps_and_leaves_the_critic_alone() {
    // Each step moves an actor weight by at most η_A Δt · max_d · |n| · b ≤ η_A Δt max_d |n|;
    // the unit-variance noise stays within ±6 here, so 400 steps and a new unit's own step
    // bound |w| by 401 · η_A Δt · max_d · 6.
    let base = Hyper {
        v_init: -1.0,
        sigma0: 1.0,
        ..Hyper::default()
    };
    let max_d = 1e-4;
    let bound = 401.0 * base.eta_a * base.dt * max_d * 6.0;
    let free = actor_weights_after(base.clone(), 400);
    assert!(
        free > 10.0 * bound,
        "unclipped: max |w| = {free}, bound {bound}"
    );
    let clipped = actor_weights_after(
        Hyper {
            actor_delta_max: max_d,
            ..base.clone()
        },
        400,
    );
    assert!(clipped <= bound, "clipped: max |w| = {clipped} > {bound}");
    // The critic's δ is not clipped: its first weight learns as without the clip.
    let critic_w0 = |h: Hyper| {
        let pop = drift_run(h, 400);
        let c = pop.counters[0];
        learner::network(&pop.layout, pop.nets_of(0), &c, 0, false).weights[0]
    };
    let (a, b) = (
        critic_w0(base.clone()),
        critic_w0(Hyper {
            actor_delta_max: max_d,
            ..base
        }),
    );
    assert!(a != -1.0 && (a - b).abs() < 1e-6, "critic w0: {a} vs {b}");
}
