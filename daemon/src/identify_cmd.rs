//! `formationd identify`: fits each robot's vehicle model to a set-point / response log
//! (`formationd run --record-response`, or `formationd hal --record-response`) and prints it
//! as the `[robots.vehicle]` table of the robot's configuration.

use anyhow::{Context, Result, bail};
use formation_control::identify::{Fit, Sample, identify};
use formation_control::kinematics::Twist;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// One robot's set-points and responses, in the log's order.
#[derive(Debug, Default)]
struct RobotLog {
    setpoints: Vec<Sample>,
    responses: Vec<Sample>,
}

/// Reads the log (`time_s,robot,kind,v_mps,w_radps`), by robot.
fn read_log(path: &Path) -> Result<BTreeMap<String, RobotLog>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut robots: BTreeMap<String, RobotLog> = BTreeMap::new();
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, "time_s,robot,kind,v_mps,w_radps")) => {}
        _ => bail!(
            "{}: not a set-point / response log (its first line is not `time_s,robot,kind,v_mps,w_radps`)",
            path.display()
        ),
    }
    for (n, line) in lines {
        let at = || format!("{}:{}", path.display(), n + 1);
        let f: Vec<&str> = line.split(',').collect();
        let [t, robot, kind, v, w] = f[..] else { bail!("{}: expected 5 fields, found {}", at(), f.len()) };
        let num = |s: &str, what: &str| s.trim().parse::<f64>().with_context(|| format!("{}: {what} `{s}`", at()));
        let sample = Sample { t: num(t, "time")?, twist: Twist::new(num(v, "speed")?, num(w, "yaw rate")?) };
        let log = robots.entry(robot.to_string()).or_default();
        match kind {
            "setpoint" => log.setpoints.push(sample),
            "response" => log.responses.push(sample),
            k => bail!("{}: kind `{k}` (expected `setpoint` or `response`)", at()),
        }
    }
    Ok(robots)
}

/// `formationd identify --log FILE [--robot ID]`: prints the fitted models.
pub fn run(log: &Path, only: Option<&str>) -> Result<()> {
    let robots = read_log(log)?;
    if let Some(id) = only
        && !robots.contains_key(id)
    {
        let have: Vec<&str> = robots.keys().map(String::as_str).collect();
        bail!("robot `{id}` is not in {} (it has {have:?})", log.display());
    }
    let mut out = String::new();
    for (id, r) in robots.iter().filter(|(id, _)| only.is_none_or(|o| o == id.as_str())) {
        let fit = identify(&r.setpoints, &r.responses).with_context(|| format!("robot `{id}`"))?;
        out.push_str(&describe(id, &fit, r));
    }
    print!("{out}");
    Ok(())
}

/// The fit of one robot as a configuration snippet with comments.
fn describe(id: &str, fit: &Fit, log: &RobotLog) -> String {
    let m = &fit.model;
    let mut s = String::new();
    let span = log.responses.last().map_or(0.0, |l| l.t) - log.responses.first().map_or(0.0, |f| f.t);
    let _ = writeln!(
        s,
        "# robot `{id}`: {} set-points, {} responses over {span:.1} s",
        log.setpoints.len(),
        log.responses.len()
    );
    let _ = writeln!(
        s,
        "# forward speed RMS error {:.4} m/s (the ideal vehicle: {:.4}); yaw rate {:.4} rad/s (ideal: {:.4})",
        fit.speed_rms.0, fit.speed_rms.1, fit.turn_rms.0, fit.turn_rms.1
    );
    if !fit.speed_identified {
        let _ = writeln!(s, "# the speed never changed by 0.05 m/s: delay and speed lag not identified");
    }
    if !fit.turn_identified {
        let _ = writeln!(s, "# the yaw rate never changed by 0.05 rad/s: turn lag and damping not identified");
    }
    let _ = writeln!(s, "# a cap is the largest value the log shows, given only where the log shows it act");
    let _ = writeln!(s, "[[robots]]\nid = \"{id}\"\n[robots.vehicle]");
    let _ = writeln!(s, "delay = {:.3}", m.delay);
    let _ = writeln!(s, "speed_time_constant = {:.3}", m.speed_time_constant);
    let _ = writeln!(s, "turn_time_constant = {:.3}", m.turn_time_constant);
    let _ = writeln!(s, "turn_damping = {:.3}", m.turn_damping);
    for (key, v) in
        [("max_turn_rate", m.max_turn_rate), ("max_accel", m.max_accel), ("max_turn_accel", m.max_turn_accel)]
    {
        if v.is_finite() {
            let _ = writeln!(s, "{key} = {v:.3}");
        } else {
            let _ = writeln!(s, "# {key}: not seen acting in the log");
        }
    }
    s.push('\n');
    s
}
