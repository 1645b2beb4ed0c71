//! `standup plot DIR`: learning curves from DIR/runs.jsonl and DIR/trials.jsonl.

use clap::Args;
use std::path::PathBuf;

/// Flags of `standup plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// Run directory of `standup train` (with `--log-trials` for the per-trial charts).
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
    let log = a.dir.join("trials.jsonl");
    if !log.exists() {
        eprintln!(
            "standup: {} is absent: drawing the charts of runs.jsonl only; the return, \
             success-rate, head, hold and units charts need `train --log-trials`",
            log.display()
        );
    }
    for p in crate::plot::write_learning_curves(&a.dir, &out)? {
        outln!("{}", p.display());
    }
    Ok(())
}
