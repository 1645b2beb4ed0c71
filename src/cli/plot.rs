//! `standup plot DIR`: learning curves from DIR/runs.jsonl and DIR/trials.jsonl.

use clap::Args;
use std::path::PathBuf;

/// Flags of `standup plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// Run directory of `standup train --log-trials`.
    pub dir: PathBuf,
    /// Output folder (default DIR/plots).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run `standup plot`.
pub fn run(a: &PlotArgs) -> crate::Result<()> {
    if !a.dir.is_dir() {
        return Err(crate::Error::bad(format!(
            "{}: not a directory",
            a.dir.display()
        )));
    }
    let out = a.out.clone().unwrap_or_else(|| a.dir.join("plots"));
    for p in crate::plot::write_learning_curves(&a.dir, &out)? {
        outln!("{}", p.display());
    }
    Ok(())
}
