//! A task with no GPU kernels trains through the same driver: `--backend cpu` and `auto` run
//! it on the CPU backend, `gpu` is an error naming the task.

use standup::config::{Experiment, TaskKind};
use standup::population::Backend;
use standup::population::Population;
use standup::task::{StepEnd, Task, Transition};
use standup::train::{cpu_backend, train, BackendChoice, RunOptions, Trainable};

/// A point on a line, pushed by the action toward 0 from x = 1: reward −|x|, a trial of
/// 2 s, success within 0.05 of the origin.
struct Reach;

impl Task for Reach {
    fn name(&self) -> &'static str {
        "reach"
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn act_dim(&self) -> usize {
        1
    }
    fn state_len(&self) -> usize {
        2
    }
    fn reward_range(&self) -> (f32, f32) {
        (-1.0, 0.0)
    }
    fn default_mu(&self) -> Vec<f32> {
        vec![4.0]
    }
    fn action_map(&self, _j: usize) -> (f32, f32) {
        (0.0, 1.0)
    }
    fn trial_seconds(&self) -> f32 {
        2.0
    }
    fn reset(&self, _seed: u32, _trial: u32, state: &mut [f32]) {
        state[0] = 1.0;
        state[1] = 0.0;
    }
    fn observe(&self, state: &[f32], _subtask: usize, obs: &mut [f32]) {
        obs[0] = state[0];
    }
    fn advance(&self, state: &mut [f32], action: &[f32], _subtask: usize, dt: f32) -> Transition {
        state[0] += action[0] * dt;
        state[1] += dt;
        let near = state[0].abs() < 0.05;
        let end = if state[0].abs() > 2.0 {
            StepEnd::Failed
        } else if state[1] >= self.trial_seconds() - 1e-4 {
            StepEnd::Timeout
        } else {
            StepEnd::Running
        };
        Transition {
            reward: -state[0].abs().min(1.0),
            end,
            success: near,
        }
    }
}

impl Trainable for Reach {
    fn backend(
        pop: &Population<Self>,
        opts: &RunOptions,
    ) -> standup::Result<Box<dyn Backend<Self>>> {
        cpu_backend(pop, opts)
    }
}

fn opts(backend: BackendChoice) -> RunOptions {
    RunOptions {
        threads: 2,
        backend,
        ..Default::default()
    }
}

#[test]
fn a_cpu_only_task_trains_on_cpu_and_auto_and_refuses_gpu() {
    let mut e = Experiment::for_task(TaskKind::Plain);
    e.schedule.trials = 6;
    e.schedule.eval_every = 3;
    let seeds = [0, 1, 2];
    let cpu = train(Reach, &e, &seeds, &opts(BackendChoice::Cpu)).unwrap();
    assert_eq!(cpu.len(), 3);
    for r in &cpu {
        assert_eq!(r.task, "reach");
        assert_eq!(r.backend, "cpu");
        assert!(r.trials >= 1 && r.trials <= 6, "{}", r.trials);
        assert!(r.run_id.starts_with("reach-"), "{}", r.run_id);
    }
    let auto = train(Reach, &e, &seeds, &opts(BackendChoice::Auto)).unwrap();
    let strip = |v: &[standup::results::RunRecord]| {
        let mut v: Vec<serde_json::Value> = v
            .iter()
            .map(|r| {
                let mut j = serde_json::to_value(r).unwrap();
                j.as_object_mut().unwrap().remove("wall_seconds");
                j
            })
            .collect();
        v.sort_by_key(|j| j["run_id"].as_str().unwrap().to_string());
        v
    };
    assert_eq!(strip(&cpu), strip(&auto), "auto takes the CPU backend");
    let err = train(Reach, &e, &seeds, &opts(BackendChoice::Gpu)).unwrap_err();
    assert_eq!(err.exit_code(), 2, "{err}");
    assert!(
        err.to_string().contains("task reach has no GPU kernels"),
        "{err}"
    );
}
