//! `standup train` (placeholder while the trainer is built).
use clap::Args;

/// Flags of `standup train`.
#[derive(Debug, Args)]
pub struct TrainArgs {}

/// Run `standup train`.
pub fn run(_a: &TrainArgs) -> crate::Result<()> {
    Err(crate::Error::bad("standup train: not available yet"))
}
