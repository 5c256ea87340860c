//! `formationd check-config`: validate a configuration and print a short summary.

use formation_config::{Config, HalConfig, Role, map::Obstacle};
use formation_control::automaton::FormationSpec;
use std::fmt::Write;

/// What a validated configuration leaves to chance, one line each: a MAVLink robot without a
/// `[vehicle]` model is taken to reach every command within one period, which no real rover
/// does; its safety filter then leaves out how far it coasts after a stop command.
pub fn warnings(cfg: &Config) -> Vec<String> {
    cfg.robots
        .iter()
        .filter(|r| matches!(r.hal, HalConfig::Mavlink(_)) && r.params.vehicle.is_ideal())
        .map(|r| {
            format!(
                "robot `{}` drives a MAVLink vehicle with the ideal vehicle model: the safety filter takes it to \
                 reach each command within one period and leaves out how far it coasts after a stop; fit its \
                 response (`formationd run --record-response`, `formationd identify`) and give it a [vehicle]",
                r.id
            )
        })
        .collect()
}

/// A short human-readable summary of a validated configuration.
pub fn summary(cfg: &Config) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{}: fleet `{}`, {} robots, {} Hz, {:?} automaton",
        cfg.source,
        cfg.fleet_name,
        cfg.robots.len(),
        cfg.control.rate_hz,
        cfg.control.automaton
    );
    for r in &cfg.robots {
        let hal = match &r.hal {
            HalConfig::Sim => "sim".to_string(),
            HalConfig::Mavlink(m) => format!("mavlink {} sysid {}", m.url, m.system_id),
        };
        let role = match (r.role, r.formation) {
            (Role::Leader, _) => "leader".to_string(),
            (Role::Follower, Some(f)) => {
                let names: Vec<&str> = f.leaders.iter().flatten().map(|&i| cfg.robots[i].id.as_str()).collect();
                match f.spec {
                    FormationSpec::LPsi(s) => {
                        format!("follows {} at l={:.2} m, psi={:.3} rad", names.join(","), s.l_d, s.psi_d)
                    }
                    FormationSpec::Ll(s) => {
                        format!("follows {} at l13={:.2} m, l23={:.2} m", names.join(","), s.l13_d, s.l23_d)
                    }
                }
            }
            (Role::Follower, None) => "follower".to_string(),
        };
        let start = r
            .start
            .map_or("start: measured".to_string(), |p| format!("start ({:.2}, {:.2}, {:.3})", p.x, p.y, p.theta));
        let _ = writeln!(
            s,
            "  {:<10} {:<42} {start} R={:.2} m a={:.2} m  [{hal}]",
            r.id, role, r.params.robot.radius, r.params.robot.a
        );
    }
    let circles = cfg.map.obstacles.iter().filter(|o| matches!(o, Obstacle::Circle { .. })).count();
    let b = cfg.map.bounds;
    let _ = writeln!(
        s,
        "map: [{:.1}, {:.1}] x [{:.1}, {:.1}] m, {} obstacles ({} circles, {} polygons)",
        b.min.x,
        b.max.x,
        b.min.y,
        b.max.y,
        cfg.map.obstacles.len(),
        circles,
        cfg.map.obstacles.len() - circles
    );
    let _ = match cfg.frame {
        formation_config::MapFrame::Geodetic(o) => {
            writeln!(
                s,
                "map frame: geodetic, origin {:.7}, {:.7}, {:.1} m (each vehicle's EKF origin placed on it)",
                o.lat, o.lon, o.alt
            )
        }
        formation_config::MapFrame::Local(_) => {
            writeln!(s, "map frame: local (every vehicle's EKF origin is the map origin)")
        }
        formation_config::MapFrame::Unspecified => writeln!(s, "map frame: simulated robots only"),
    };
    let goals: Vec<String> = cfg.mission.goals.iter().map(|g| format!("({:.1}, {:.1})", g.x, g.y)).collect();
    let _ = writeln!(
        s,
        "mission: {} goal(s) {}{}",
        goals.len(),
        goals.join(" "),
        if cfg.mission.plan { ", planned" } else { "" }
    );
    let _ = write!(s, "goal server: {} (system id {})", cfg.goal_server.url, cfg.goal_server.system_id);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mavlink_robot_without_a_vehicle_model_is_warned_of() {
        let rovers = formation_config::load_file(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/examples/ardupilot-rovers.toml"
        )))
        .unwrap();
        assert!(warnings(&rovers).is_empty(), "{:?}", warnings(&rovers));
        let mut ideal = rovers.clone();
        ideal.robots[1].params.vehicle = formation_control::vehicle::VehicleModel::IDEAL;
        let w = warnings(&ideal);
        assert_eq!(w.len(), 1);
        assert!(w[0].contains("`wing`") && w[0].contains("[vehicle]"), "{w:?}");
        let demo = formation_config::embedded_default().unwrap();
        assert!(warnings(&demo).is_empty(), "simulated robots are what their model says");
    }
}
