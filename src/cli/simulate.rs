//! `standup simulate`: the plant alone, no learning; CSV out (docs/cli.md).

use crate::robot::{self, batch, Plant, RobotParams, Switches};
use clap::Args;
use std::io::Write;

/// Flags of `standup simulate`. Angles on the command line are in degrees; the CSV is in
/// radians and SI units.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Initial pose θ1,θ2,pitch in degrees (default: the seated state of docs/model.md §3.5, settled).
    /// An explicit pose, velocity or height starts exactly there, with no settle phase.
    #[arg(long, value_parser = super::args::parse_list::<3>, allow_hyphen_values = true)]
    pub pose: Option<[f64; 3]>,
    /// Initial velocity dx,dy,dpitch,dθ1,dθ2 (m/s, deg/s; default zeros).
    #[arg(long, value_parser = super::args::parse_list::<5>, allow_hyphen_values = true)]
    pub velocity: Option<[f64; 5]>,
    /// Put the lowest point of the robot H metres above the ground (default: resting on it).
    #[arg(long, value_parser = super::args::parse_non_negative, allow_hyphen_values = true)]
    pub height: Option<f64>,
    /// Constant servo set-points θd1,θd2 in degrees (default: hold the initial pose).
    #[arg(long, value_parser = super::args::parse_list::<2>, allow_hyphen_values = true)]
    pub target: Option<[f64; 2]>,
    /// Simulated seconds.
    #[arg(long, default_value_t = 10.0, value_parser = super::args::parse_positive, allow_hyphen_values = true)]
    pub duration: f64,
    /// Sample period of the CSV (s).
    #[arg(long, default_value_t = 0.01, value_parser = super::args::parse_positive, allow_hyphen_values = true)]
    pub dt_out: f64,
    /// Switch gravity off.
    #[arg(long)]
    pub no_gravity: bool,
    /// Switch ground contact off.
    #[arg(long)]
    pub no_contact: bool,
    /// Zero joint torque from the servo (the soft joint stops still act).
    #[arg(long)]
    pub no_servo: bool,
    /// Skip the settle phase of the default start.
    #[arg(long)]
    pub no_settle: bool,
    /// Write the CSV here instead of stdout.
    #[arg(long)]
    pub csv: Option<std::path::PathBuf>,
    /// Override a robot parameter: `robot.FIELD=VALUE` (file units: rad, SI; or `VALUEdeg`),
    /// repeatable, as in `standup train --set`.
    #[arg(long = "set")]
    pub set: Vec<String>,
}

/// Run `standup simulate`.
pub fn run(a: &SimulateArgs) -> crate::Result<()> {
    let mut params = RobotParams::default();
    params.validate()?;
    super::args::apply_sets(&mut params, &a.set)?;
    let sw = Switches {
        gravity: !a.no_gravity,
        contact: !a.no_contact,
        servo: !a.no_servo,
    };
    let deg = std::f64::consts::PI / 180.0;
    let plant = Plant::new(&params, sw);
    let explicit = a.pose.is_some() || a.velocity.is_some() || a.height.is_some();
    let pose = a.pose.map(|p| p.map(|v| v * deg)).unwrap_or([
        params.initial_hip,
        params.initial_knee,
        params.initial_pitch,
    ]);
    let mut st = robot::place(
        &plant,
        pose[0] as f32,
        pose[1] as f32,
        pose[2] as f32,
        a.height.unwrap_or(0.0) as f32,
    );
    if !explicit && !a.no_settle {
        // The settle phase always runs with the full physics on, as before every trial.
        let full = Plant::new(&params, Switches::default());
        robot::settle(&full, &mut st, params.settle_time);
    }
    if let Some(v) = a.velocity {
        let (dx, dy, dp, dt1, dt2) = (v[0], v[1], v[2] * deg, v[3] * deg, v[4] * deg);
        st.qd = [dx, dy, dp, dp + dt2, dp + dt2 + dt1].map(|x| x as f32);
    }
    // Default set-points: the pose's joint angles, which the settle phase also holds.
    let target = a
        .target
        .map(|t| [(t[0] * deg) as f32, (t[1] * deg) as f32])
        .unwrap_or([pose[0] as f32, pose[1] as f32]);

    let mut out: Box<dyn Write> = match &a.csv {
        Some(path) => Box::new(std::io::BufWriter::new(
            std::fs::File::create(path).map_err(|e| {
                crate::Error::bad(format!("--csv {}: cannot create: {e}", path.display()))
            })?,
        )),
        None => Box::new(std::io::BufWriter::new(std::io::stdout().lock())),
    };
    writeln!(out, "t,{}", crate::robot::CSV_COLUMNS)?;
    let dt = params.dt_sim;
    let per_sample = ((a.dt_out / dt).round() as u64).max(1);
    let total = (a.duration / dt).round() as u64;
    // Torques at t = 0 are those the first sub-step will apply.
    let (_, tau0) = batch::acceleration(&plant, &st.q, &st.qd, &st.anchor, st.touching, target);
    st.tau = tau0;
    for k in 0..=total {
        if k % per_sample == 0 {
            writeln!(out, "{}", crate::robot::csv_row(&plant, &st, k as f64 * dt))?;
        }
        if k < total {
            batch::substep(&plant, &mut st, target);
            if !st.is_finite() {
                return Err(crate::Error::Other(anyhow::anyhow!(
                    "the state became non-finite at t = {:.4} s",
                    (k + 1) as f64 * dt
                )));
            }
        }
    }
    out.flush()?;
    Ok(())
}
