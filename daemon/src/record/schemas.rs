//! JSON schemas of the recorded channels: Foxglove's well-known `foxglove.*` types (in their
//! JSON encoding: the app recognises them by name and draws them) and Formation's own.
//!
//! Each schema lists the fields this recorder writes; the Foxglove ones follow
//! <https://docs.foxglove.dev/docs/visualization/message-schemas> (times as `{sec, nsec}`,
//! lengths in metres, orientations as quaternions).

use serde_json::{Value, json};

/// `{sec, nsec}`: a time or a duration.
fn time() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}}})
}

fn vector3() -> Value {
    json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}})
}

fn quaternion() -> Value {
    json!({"type": "object", "properties": {
        "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}})
}

fn pose() -> Value {
    json!({"type": "object", "properties": {"position": vector3(), "orientation": quaternion()}})
}

fn color() -> Value {
    json!({"type": "object", "properties": {
        "r": {"type": "number"}, "g": {"type": "number"}, "b": {"type": "number"}, "a": {"type": "number"}}})
}

fn array_of(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

/// `foxglove.FrameTransform`: one robot's pose in the map frame.
pub fn frame_transform() -> Value {
    json!({
        "title": "foxglove.FrameTransform",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3(),
            "rotation": quaternion(),
        }
    })
}

/// `foxglove.SceneUpdate`: the map, the robots' bodies, the planned paths.
pub fn scene_update() -> Value {
    let cylinder = json!({"type": "object", "properties": {
        "pose": pose(), "size": vector3(), "bottom_scale": {"type": "number"},
        "top_scale": {"type": "number"}, "color": color()}});
    let sphere = json!({"type": "object", "properties": {"pose": pose(), "size": vector3(), "color": color()}});
    let cube = sphere.clone();
    let line = json!({"type": "object", "properties": {
        "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": pose(), "thickness": {"type": "number"}, "scale_invariant": {"type": "boolean"},
        "points": array_of(vector3()), "color": color(), "colors": array_of(color()),
        "indices": array_of(json!({"type": "integer"}))}});
    let text = json!({"type": "object", "properties": {
        "pose": pose(), "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
        "scale_invariant": {"type": "boolean"}, "color": color(), "text": {"type": "string"}}});
    // Every object lists its properties: Foxglove derives the channel's datatypes from them
    // (an object without `properties` fails the whole channel).
    let arrow = json!({"type": "object", "properties": {
        "pose": pose(), "shaft_length": {"type": "number"}, "shaft_diameter": {"type": "number"},
        "head_length": {"type": "number"}, "head_diameter": {"type": "number"}, "color": color()}});
    let triangles = json!({"type": "object", "properties": {
        "pose": pose(), "points": array_of(vector3()), "color": color(), "colors": array_of(color()),
        "indices": array_of(json!({"type": "integer"}))}});
    let model = json!({"type": "object", "properties": {
        "pose": pose(), "scale": vector3(), "color": color(), "override_color": {"type": "boolean"},
        "url": {"type": "string"}, "media_type": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"}}});
    let entity = json!({"type": "object", "properties": {
        "timestamp": time(), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": time(), "frame_locked": {"type": "boolean"},
        "metadata": array_of(json!({"type": "object", "properties": {"key": {"type": "string"}, "value": {"type": "string"}}})),
        "arrows": array_of(arrow), "cubes": array_of(cube), "spheres": array_of(sphere),
        "cylinders": array_of(cylinder), "lines": array_of(line), "triangles": array_of(triangles),
        "texts": array_of(text), "models": array_of(model)}});
    json!({
        "title": "foxglove.SceneUpdate",
        "type": "object",
        "properties": {
            "deletions": array_of(json!({"type": "object", "properties": {
                "timestamp": time(), "type": {"type": "integer"}, "id": {"type": "string"}}})),
            "entities": array_of(entity),
        }
    })
}

/// `foxglove.Log`: mode changes, failsafes, BLOCKED, denials.
pub fn log() -> Value {
    json!({
        "title": "foxglove.Log",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer"},
        }
    })
}

/// `formation.RobotState`: one robot in one tick.
pub fn robot_state() -> Value {
    let number = |description: &str| json!({"type": "number", "description": description});
    json!({
        "title": "formation.RobotState",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "robot": {"type": "string"},
            "x": number("m, map frame"),
            "y": number("m, map frame"),
            "theta": number("heading, rad in (-pi, pi]"),
            "v": number("applied forward speed, m/s"),
            "omega": number("applied yaw rate, rad/s"),
            "cmd_v": number("commanded forward speed, m/s"),
            "cmd_omega": number("commanded yaw rate, rad/s"),
            "wheel_left": number("commanded left wheel speed, rad/s"),
            "wheel_right": number("commanded right wheel speed, rad/s"),
            "mode": {"type": "string"},
            "formation_error": number("distance from the slot, m (0 for a leader)"),
            "nearest_obstacle": number("m from P to the nearest sensed boundary; absent: nothing sensed"),
            "safety": {"type": "string", "enum": ["off", "nominal", "modified", "braked"]},
        }
    })
}

/// `formation.Metrics`: the run's summary (`metrics.json`), written once at its end.
pub fn metrics() -> Value {
    // Fields without a value are left out: Foxglove reads no union types (a number or null).
    let number = |description: &str| json!({"type": "number", "description": description});
    let robot = json!({"type": "object", "properties": {
        "id": {"type": "string"}, "role": {"type": "string", "enum": ["leader", "follower"]},
        "formation_error_final_m": number("m"), "formation_error_rms_m": number("m"),
        "min_obstacle_clearance_m": number("m, body to obstacle"), "min_robot_clearance_m": number("m, body to body"),
        "min_bounds_clearance_m": number("m, body to the map's sides"), "collisions": {"type": "integer"},
        "contacts": {"type": "object", "description": "contacts by what was touched", "properties": {
            "obstacle": {"type": "integer"}, "bounds": {"type": "integer"}, "robot": {"type": "integer"}}},
        "safety_interventions": {"type": "integer"},
        "safety_infeasible": {"type": "integer"}, "mode_transitions": {"type": "integer"},
        "zeno_bursts": {"type": "integer"}, "max_transitions_per_s": number("1/s"),
        "path_length_m": number("m")}});
    json!({
        "title": "formation.Metrics",
        "type": "object",
        "properties": {
            "scenario": {"type": "string"},
            "goal_reached": {"type": "boolean"},
            "sim_time_s": number("s"),
            "wall_time_s": number("s"),
            "automaton": {"type": "string"},
            "seed": {"type": "integer"},
            "rate_hz": number("Hz"),
            "arrival_time_s": number("s; absent: not reached"),
            "blocked": {"type": "string", "description": "why the mission stopped; absent: it did not"},
            "robots": array_of(robot),
        }
    })
}

/// `formation.FleetStatus`: the fleet at 10 Hz, as the recording saw it.
pub fn fleet_status() -> Value {
    let count = |description: &str| json!({"type": "integer", "minimum": 0, "description": description});
    let modes: serde_json::Map<String, Value> = formation_control::automaton::Mode::ALL
        .iter()
        .map(|m| (m.name().to_string(), json!({"type": "integer", "minimum": 0})))
        .collect();
    json!({
        "title": "formation.FleetStatus",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "robots": count("robots in the fleet"),
            "modes": {"type": "object", "description": "robots in each mode", "properties": modes},
            "failsafe": count("robots in FAILSAFE"),
            "safety_interventions": count("robots whose command the safety filter changed this tick"),
            "records_lost": count("robot records the recording lost so far (its writer fell behind)"),
        }
    })
}

/// `formation.Goals`: sub-goals a robot received (a new mission), in the map frame.
pub fn goals() -> Value {
    json!({
        "title": "formation.Goals",
        "type": "object",
        "properties": {
            "timestamp": time(),
            "robot": {"type": "string"},
            "subgoals": array_of(json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}})),
        }
    })
}
