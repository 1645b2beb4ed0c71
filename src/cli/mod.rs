//! The command-line interface (the reference is docs/cli.md). Thin: every command
//! parses its flags, validates them, and calls the library.

use clap::{Parser, Subcommand};

/// `println!` that hands a failed write back as the command's error instead of panicking, so
/// that a reader who closes the pipe early (`standup table DIR | head -1`) ends the command
/// quietly ([`crate::Error::is_broken_pipe`]).
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($t)*).map_err($crate::Error::from)?
    }};
}

/// `print!` in the same way as [`outln!`].
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        write!(std::io::stdout().lock(), $($t)*).map_err($crate::Error::from)?
    }};
}

pub mod args;
pub mod bench;
pub mod config;
pub mod evaluate;
pub mod feasibility;
pub mod merge;
pub mod plot;
pub mod replay;
pub mod reproduce;
pub mod simulate;
pub mod sweep;
pub mod table;
pub mod train;

/// `standup`: learning to stand up (Morimoto & Doya, IROS 1998), as a population trainer.
#[derive(Debug, Parser)]
#[command(name = "standup", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Measure throughput (simulated robot-seconds per wall second).
    Bench(bench::BenchArgs),
    /// Run the robot with no learning; CSV out.
    Simulate(simulate::SimulateArgs),
    /// Search for a controller that stands the robot up (docs/model.md §3.7).
    Feasibility(feasibility::FeasibilityArgs),
    /// Train one population of learners.
    Train(train::TrainArgs),
    /// Run a sweep file's learner-runs (or one shard of them) as populations.
    Sweep(sweep::SweepArgs),
    /// Merge the runs.jsonl of several directories (e.g. shards), deduplicated by run id.
    Merge(merge::MergeArgs),
    /// Success-rate tables from a directory's runs.jsonl.
    Table(table::TableArgs),
    /// The paper's experiments (Table 3), side by side with its figures.
    Reproduce(reproduce::ReproduceArgs),
    /// Re-simulate a saved policy without exploration; trajectory and pictures.
    Replay(replay::ReplayArgs),
    /// Re-assess every saved policy of a run directory greedily, from x(0) and perturbed
    /// starts.
    Evaluate(evaluate::EvaluateArgs),
    /// Learning curves of a run directory (SVG and PNG).
    Plot(plot::PlotArgs),
    /// Print a task's complete default configuration (TOML, for --config).
    Config(config::ConfigArgs),
}

/// Run a parsed command line.
pub fn run(cli: Cli) -> crate::Result<()> {
    match cli.command {
        Command::Bench(a) => bench::run(&a),
        Command::Simulate(a) => simulate::run(&a),
        Command::Feasibility(a) => feasibility::run(&a),
        Command::Train(a) => train::run(&a).map(|_| ()),
        Command::Sweep(a) => sweep::run(&a),
        Command::Merge(a) => merge::run(&a),
        Command::Table(a) => table::run(&a),
        Command::Reproduce(a) => reproduce::run(&a),
        Command::Replay(a) => replay::run(&a),
        Command::Evaluate(a) => evaluate::run(&a),
        Command::Plot(a) => plot::run(&a),
        Command::Config(a) => config::run(&a),
    }
}
