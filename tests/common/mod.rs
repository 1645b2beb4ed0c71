//! What several integration tests share.

use standup::population::{Backend, Population};
use standup::task::Task;
use std::process::{Command, Output};

/// Run the `standup` binary with `args` (Mesa gets a runtime directory); its output.
pub fn standup(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_standup"))
        .args(args)
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("run standup")
}

/// Run `pop` on backend `b`, `per_call` control steps a call, until every learner has
/// finished (at most 100,000 calls).
pub fn run_to_end<T: Task, B: Backend<T>>(b: &mut B, pop: &mut Population<T>, per_call: u32) {
    let mut calls = 0;
    while !pop.all_finished() {
        b.run(pop, per_call);
        calls += 1;
        assert!(calls < 100_000, "the population finishes");
    }
}

/// Whether two intervals (e.g. Wilson intervals) overlap.
pub fn overlap(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 <= b.1 && b.0 <= a.1
}
