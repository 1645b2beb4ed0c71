//! `standup config TASK`: the complete default configuration of a task, as a commented TOML
//! file that `standup train --config` reads unchanged.

use clap::Args;

/// Flags of `standup config`.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// Task: pendulum | plain | grid | hierarchical | hierarchical-learned.
    #[arg(value_enum, hide_possible_values = true)]
    pub task: crate::config::TaskKind,
}

/// Run `standup config`.
pub fn run(a: &ConfigArgs) -> crate::Result<()> {
    let text = crate::config::default_toml(a.task)?;
    out!("{text}");
    Ok(())
}
