//! The CPU backend: rayon threads over contiguous blocks of learners.
//!
//! Each worker takes a block of neighbouring learners (contiguous in every buffer) and runs
//! them one after the other with [`super::run_learner`]. Nothing is shared between learners,
//! nothing is locked, and the hot path allocates nothing (events are pushed into vectors that
//! keep their capacity), so the result is the same for any thread count.

use super::{run_learner, Backend, Population};
use crate::task::Task;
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
        // Blocks of contiguous learners; a few per thread so that early finishers balance.
        let block = n.div_ceil(4 * self.threads).max(1);
        let lay = pop.layout;
        let (ln, ls, lst) = (lay.nets_len(), lay.scratch_len(), lay.state_len());
        let task = &pop.task;
        let params = &pop.params;
        let nets = pop.nets.par_chunks_mut(block * ln);
        let scratch = pop.scratch.par_chunks_mut(block * ls);
        let state = pop.state.par_chunks_mut(block * lst);
        let counters = pop.counters.par_chunks_mut(block);
        let events = pop.events.par_chunks_mut(block);
        let params = params.par_chunks(block);
        self.pool.install(|| {
            nets.zip(scratch)
                .zip(state)
                .zip(counters)
                .zip(events)
                .zip(params)
                .for_each(|(((((nets, scratch), state), counters), events), params)| {
                    for (i, ctr) in counters.iter_mut().enumerate() {
                        let mut l = crate::learner::LearnerMut {
                            nets: &mut nets[i * ln..(i + 1) * ln],
                            scratch: &mut scratch[i * ls..(i + 1) * ls],
                            state: &mut state[i * lst..(i + 1) * lst],
                            ctr,
                        };
                        run_learner(task, &lay, &params[i], &mut l, &mut events[i], steps);
                    }
                });
        });
    }
}
