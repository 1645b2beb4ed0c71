//! Flag values shared by several commands: number lists, bounded numbers, and `--set` on the
//! robot section.

use crate::robot::RobotParams;

/// Parse `N` comma-separated finite numbers.
pub fn parse_list<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "expected {N} comma-separated numbers, got {} in '{s}'",
            parts.len()
        ));
    }
    let mut out = [0.0; N];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("'{p}' is not a finite number"))?;
    }
    Ok(out)
}

/// Parse a finite number > 0.
pub fn parse_positive(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("'{s}' must be a finite number > 0")),
    }
}

/// Parse a finite number ≥ 0.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("'{s}' must be a finite number >= 0")),
    }
}

/// Apply `--set robot.FIELD=VALUE` overrides: the configuration parser of `standup train`,
/// on the robot section alone.
pub fn apply_sets(p: &mut RobotParams, sets: &[String]) -> crate::Result<()> {
    crate::config::apply_robot_sets(p, sets)
}
