//! The CPU backend: rayon threads over contiguous blocks of learners.
//!
//! Each worker takes a block of neighbouring learners (contiguous in every buffer) and runs
//! them in groups of [`LANES`] with [`super::run_group`]: each step, the learners' networks one
//! after the other and their robots side by side in vector lanes. Nothing is shared between learners,
//! nothing is locked, and the hot path allocates nothing (events are pushed into vectors that
//! keep their capacity), so the result is the same for any thread count.

use super::{run_group, Backend, Population};
use crate::learner::LearnerMut;
use crate::robot::lane::LANES;
use crate::task::Task;
use arrayvec::ArrayVec;
use rayon::prelude::*;

/// Multi-threaded CPU backend.
#[derive(Debug)]
pub struct CpuBackend {
    pool: rayon::ThreadPool,
    threads: usize,
}

/// The most worker threads a backend takes: 4 per core (at least 16). More only cost memory
/// and scheduling, and a huge count would try to start that many threads.
pub(crate) fn max_threads() -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (4 * cores).max(16)
}

/// Check a `--threads` value (0: one per core) against `max_threads`.
pub fn check_threads(threads: usize) -> crate::Result<()> {
    let max = max_threads();
    if threads > max {
        return Err(crate::Error::bad(format!(
            "--threads {threads}: at most {max} on this machine (4 per core; 0: one per core)"
        )));
    }
    Ok(())
}

/// The worker threads a `--threads` value means: itself, or one per core for 0.
pub(crate) fn resolve_threads(threads: usize) -> usize {
    if threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        threads
    }
}

impl CpuBackend {
    /// A backend with `threads` worker threads (0: one per core).
    pub fn new(threads: usize) -> crate::Result<Self> {
        check_threads(threads)?;
        let threads = resolve_threads(threads);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| crate::Error::Other(anyhow::anyhow!("thread pool: {e}")))?;
        Ok(CpuBackend { pool, threads })
    }

    /// Worker threads.
    pub fn threads(&self) -> usize {
        self.threads
    }
}

impl<T: Task> Backend<T> for CpuBackend {
    fn name(&self) -> &'static str {
        "cpu"
    }

    fn adapter(&self) -> String {
        format!("cpu: {} threads", self.threads)
    }

    fn run(&mut self, pop: &mut Population<T>, steps: u32) {
        let n = pop.len();
        if n == 0 {
            return;
        }
        // Blocks of contiguous learners, a few per thread so that early finishers balance, in
        // whole groups of LANES (their robots step side by side).
        let block = n.div_ceil(4 * self.threads).next_multiple_of(LANES);
        let lay = pop.layout;
        let (ln, ls, lst) = (lay.nets_len(), lay.scratch_len(), lay.state_len());
        let task = &pop.task;
        let params = &pop.params;
        let nets = pop.nets.par_chunks_mut(block * ln);
        let scratch = pop.scratch.par_chunks_mut(block * ls);
        let state = pop.state.par_chunks_mut(block * lst);
        let counters = pop.counters.par_chunks_mut(block);
        let events = pop.events.par_chunks_mut(block);
        let tracers = pop.tracers.par_chunks_mut(block);
        let params = params.par_chunks(block);
        self.pool.install(|| {
            nets.zip(scratch)
                .zip(state)
                .zip(counters)
                .zip(events)
                .zip(tracers)
                .zip(params)
                .for_each(
                    |((((((nets, scratch), state), counters), events), tracers), params)| {
                        let groups = nets
                            .chunks_mut(LANES * ln)
                            .zip(scratch.chunks_mut(LANES * ls))
                            .zip(state.chunks_mut(LANES * lst))
                            .zip(counters.chunks_mut(LANES))
                            .zip(events.chunks_mut(LANES))
                            .zip(tracers.chunks_mut(LANES))
                            .zip(params.chunks(LANES));
                        for ((((((nets, scratch), state), counters), events), tracers), params) in
                            groups
                        {
                            let mut group: ArrayVec<LearnerMut, LANES> = nets
                                .chunks_mut(ln)
                                .zip(scratch.chunks_mut(ls))
                                .zip(state.chunks_mut(lst))
                                .zip(counters.iter_mut())
                                .map(|(((nets, scratch), state), ctr)| LearnerMut {
                                    nets,
                                    scratch,
                                    state,
                                    ctr,
                                })
                                .collect();
                            run_group(task, &lay, params, &mut group, events, tracers, steps);
                        }
                    },
                );
        });
    }
}
