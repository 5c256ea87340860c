//! `metrics.json`: what a scenario run measured, in SI units.

use formation_config::Config;
use formation_sim::SimWorld;
use serde::Serialize;

/// Per-robot results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RobotMetrics {
    /// Robot id.
    pub id: String,
    /// `leader` or `follower`.
    pub role: String,
    /// Formation error at the end of the run (0 for leaders), m.
    pub formation_error_final_m: f64,
    /// RMS of the formation error over the run, m.
    pub formation_error_rms_m: f64,
    /// Smallest clearance between the body outline and any obstacle or the bounds, m (< 0: collision).
    pub min_obstacle_clearance_m: f64,
    /// Smallest clearance between this body outline and another robot's, m.
    pub min_robot_clearance_m: f64,
    /// Smallest clearance between the body outline and the map bounds, m (< 0: left the map).
    pub min_bounds_clearance_m: f64,
    /// Number of contacts.
    pub collisions: usize,
    /// Contacts with obstacles, with the bounds and with other robots.
    pub contacts: ContactCounts,
    /// Ticks in which the safety filter changed this robot's command.
    pub safety_interventions: u64,
    /// Ticks in which the safety filter found no safe command and braked at the limit.
    pub safety_infeasible: u64,
    /// Number of mode transitions.
    pub mode_transitions: usize,
    /// Zeno bursts (5 transitions within 1 s, spec §7.5).
    pub zeno_bursts: usize,
    /// Largest number of transitions within any 1 s window.
    pub max_transitions_per_s: usize,
    /// Distance travelled by the axle centre, m.
    pub path_length_m: f64,
}

/// Contacts of one robot, by what it touched.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct ContactCounts {
    /// With an obstacle.
    pub obstacle: usize,
    /// With the map bounds.
    pub bounds: usize,
    /// With another robot.
    pub robot: usize,
}

/// The whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    /// Scenario name.
    pub scenario: String,
    /// Every leader reached its last goal.
    pub goal_reached: bool,
    /// Simulated time, s.
    pub sim_time_s: f64,
    /// Wall-clock time of the run, s.
    pub wall_time_s: f64,
    /// `sliding` or `naive`.
    pub automaton: String,
    /// Simulator seed.
    pub seed: u64,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// When every leader had arrived, s.
    pub arrival_time_s: Option<f64>,
    /// Why a leader stopped in BLOCKED (no path from where it stood), if one did.
    pub blocked: Option<String>,
    /// Per-robot results, in configuration order.
    pub robots: Vec<RobotMetrics>,
}

/// Formation error of robot `i` from true poses: for l-psi the distance between its offset point
/// and its slot point `p_L + l_d e(theta_L + psi_d)`; for l-l the norm of the two distance errors.
pub fn formation_error(cfg: &Config, world: &SimWorld, i: usize) -> f64 {
    let Some(f) = cfg.robots[i].formation else { return 0.0 };
    let p = world.true_pose(i).offset_point(cfg.robots[i].params.robot.a);
    let poses = f.leaders.map(|l| l.map(|l| world.true_pose(l)));
    f.spec.slot_error(p, [poses[0].as_ref(), poses[1].as_ref()]).unwrap_or(0.0)
}
