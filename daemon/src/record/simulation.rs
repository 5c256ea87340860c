//! `run.mcap` of a finished `formationd simulate` run: the scene at the start, every trace row
//! as a robot record, every mode change as a log line at its time, the metrics at the end.

use super::scene::{self, Scene};
use super::{LogLevel, McapRecorder, RecordError, RobotRecord};
use crate::simulate::{RunResult, TraceRow};
use formation_config::{Config, Role};
use formation_control::automaton::Mode;
use std::path::Path;

/// The record of one trace row.
pub fn record_of(row: &TraceRow) -> RobotRecord {
    RobotRecord {
        time: row.time,
        x: row.x,
        y: row.y,
        theta: row.theta,
        v: row.v,
        omega: row.omega,
        cmd_v: row.command.twist.v,
        cmd_omega: row.command.twist.omega,
        wheel_left: row.command.wheels.left,
        wheel_right: row.command.wheels.right,
        formation_error: row.formation_error,
        nearest_obstacle: row.nearest_obstacle,
        robot: row.robot as u32,
        mode: row.mode as u8,
        safety: row.safety as u8,
        valid: true,
    }
}

/// The scene of a fleet at `t`: the map, every body, every leader's planned path.
pub fn scene_of(cfg: &Config, subgoals: &[Vec<formation_control::vec2::Vec2>], t: f64) -> Scene {
    let mut updates = vec![scene::map_scene(&cfg.map, t)];
    let bodies: Vec<(String, f64, f64, bool)> = cfg
        .robots
        .iter()
        .map(|r| (r.id.clone(), r.params.robot.radius, r.params.robot.a, r.role == Role::Leader))
        .collect();
    updates.push(scene::bodies_scene(&bodies, t));
    for (r, goals) in cfg.robots.iter().zip(subgoals) {
        if let (Role::Leader, Some(start)) = (r.role, r.start) {
            updates.push(scene::path_scene(&r.id, start.origin(), goals, t));
        }
    }
    Scene::of(updates)
}

/// Writes the scene of a fleet at `t` (see [`scene_of`]) as one message.
pub fn write_scene(
    rec: &mut McapRecorder,
    cfg: &Config,
    subgoals: &[Vec<formation_control::vec2::Vec2>],
    t: f64,
) -> Result<(), RecordError> {
    rec.scene(t, &scene_of(cfg, subgoals, t).message())
}

/// Writes `result` to `path`; returns the messages written.
pub fn write(result: &RunResult, cfg: &Config, path: &Path) -> Result<u64, RecordError> {
    let ids: Vec<String> = cfg.robots.iter().map(|r| r.id.clone()).collect();
    let mut rec = McapRecorder::create(path, &ids)?;
    write_scene(&mut rec, cfg, &result.subgoals, 0.0)?;
    let mut transitions = result.transitions.iter().peekable();
    for row in &result.trace {
        while let Some(t) = transitions.next_if(|t| t.time <= row.time) {
            let id = &cfg.robots[t.robot].id;
            let mut text =
                format!("{id}: {} -> {} at ({:.2}, {:.2})", t.from.name(), t.to.name(), t.position.x, t.position.y);
            if let (Mode::Blocked, Some(why)) = (t.to, &result.metrics.blocked) {
                text.push_str(&format!(": {why}"));
            }
            rec.log(t.time, LogLevel::of_change_to(t.to), id, &text)?;
        }
        rec.robot(&record_of(row))?;
    }
    for t in transitions {
        let id = &cfg.robots[t.robot].id;
        rec.log(t.time, LogLevel::of_change_to(t.to), id, &format!("{id}: {} -> {}", t.from.name(), t.to.name()))?;
    }
    let end = result.trace.last().map_or(result.metrics.sim_time_s, |r| r.time);
    rec.metrics(end, &serde_json::to_value(&result.metrics).expect("metrics serialize"))?;
    rec.finish()
}
