//! `standup replay DIR --run ID`: re-simulate a saved policy with exploration and learning
//! off; write its trajectory and pictures.

use crate::plot;
use clap::Args;
use std::path::PathBuf;

/// Flags of `standup replay`.
#[derive(Debug, Clone, Args)]
pub struct ReplayArgs {
    /// Run directory of `standup train --save-policies`.
    pub dir: PathBuf,
    /// Run id (as in runs.jsonl; the file DIR/policies/ID.policy).
    #[arg(long = "run")]
    pub run: String,
    /// Film strip as SVG (a stick figure every 0.1 s).
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// Film strip as PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Animated SVG of the motion (SMIL).
    #[arg(long)]
    pub animate: Option<PathBuf>,
    /// Trajectory CSV: the columns of `standup simulate`, then theta_d1, theta_d2, subtask
    /// (the pendulum: t, theta, omega, u, subtask).
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Film-strip shift per frame (m).
    #[arg(long, default_value_t = plot::DEFAULT_SPACING)]
    pub spacing: f64,
}

/// Run `standup replay`.
pub fn run(a: &ReplayArgs) -> crate::Result<()> {
    if !(a.spacing.is_finite() && a.spacing >= 0.0) {
        return Err(crate::Error::bad(format!(
            "--spacing {}: must be a finite number ≥ 0",
            a.spacing
        )));
    }
    for p in [&a.svg, &a.png, &a.animate, &a.csv].into_iter().flatten() {
        if let Some(dir) = p.parent().filter(|d| !d.as_os_str().is_empty()) {
            if !dir.is_dir() {
                return Err(crate::Error::bad(format!(
                    "{}: the folder {} does not exist",
                    p.display(),
                    dir.display()
                )));
            }
        }
    }
    let r = crate::replay::replay(&a.dir, &a.run)?;
    let strip = (a.svg.is_some() || a.png.is_some()).then(|| plot::film_strip(&r, a.spacing));
    // The PNG first: a picture too large to draw is refused before any file is written.
    let png = match (&a.png, &strip) {
        (Some(_), Some(s)) => Some(s.to_png()?),
        _ => None,
    };
    if let (Some(p), Some(s)) = (&a.svg, &strip) {
        crate::atomic_write::write_atomic(p, s.to_svg())?;
    }
    if let (Some(p), Some(bytes)) = (&a.png, &png) {
        crate::atomic_write::write_atomic(p, bytes)?;
    }
    if let Some(p) = &a.animate {
        crate::atomic_write::write_atomic(p, plot::animation_svg(&r))?;
    }
    if let Some(p) = &a.csv {
        crate::atomic_write::write_atomic(p, crate::replay::trajectory_csv(&r))?;
    }
    outln!("{}: {}", r.header.run_id, r.evaluation.describe(r.dt));
    if !r.matches_record() {
        eprintln!(
            "standup: this replay differs from the evaluation recorded at the end of training \
             ({}); the policy was written by standup {}, this is {}",
            r.header.evaluation.describe(r.dt),
            r.header.version,
            env!("CARGO_PKG_VERSION")
        );
    }
    Ok(())
}
