//! The 3D scene of a recording as `foxglove.SceneUpdate` entities: the map (its bounds and
//! obstacles) in the `map` frame, each robot's body in its own frame (drawn wherever its
//! `foxglove.FrameTransform` puts it), and each leader's planned path with its sub-goals.
//!
//! Every `/scene` message carries the whole [`Scene`]: a player shows the last message of a
//! channel after a seek (Foxglove does), and a scene spread over several messages would lose
//! the map and the bodies there.

use formation_config::map::{Map, Obstacle};
use formation_control::vec2::Vec2;
use serde_json::{Value, json};

/// The fixed frame everything is placed in.
pub const MAP_FRAME: &str = "map";

/// `{sec, nsec}` of a time in seconds (negative or non-finite: 0).
pub fn stamp(t: f64) -> Value {
    let ns = nanos(t);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// A time in seconds as whole nanoseconds (negative or non-finite: 0).
pub fn nanos(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 { (t * 1e9).round() as u64 } else { 0 }
}

/// The quaternion of a rotation by `yaw` about z.
pub fn yaw_quaternion(yaw: f64) -> Value {
    let h = 0.5 * yaw;
    let nano = |q: f64| (q * 1e9).round() / 1e9;
    json!({"x": 0.0, "y": 0.0, "z": nano(h.sin()), "w": nano(h.cos())})
}

fn point(p: Vec2, z: f64) -> Value {
    json!({"x": p.x, "y": p.y, "z": z})
}

fn pose_at(p: Vec2, z: f64, yaw: f64) -> Value {
    json!({"position": point(p, z), "orientation": yaw_quaternion(yaw)})
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Value {
    json!({"r": r, "g": g, "b": b, "a": a})
}

/// The whole scene: its entities, each replaced by a newer one of the same id.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    entities: Vec<Value>,
}

impl Scene {
    /// The entities of `updates` (`foxglove.SceneUpdate`s), later ones replacing earlier ones
    /// of the same id.
    pub fn of(updates: impl IntoIterator<Item = Value>) -> Self {
        let mut scene = Self::default();
        for u in updates {
            scene.put(u);
        }
        scene
    }

    /// Adds the entities of `update`, replacing those of the same id.
    pub fn put(&mut self, update: Value) {
        let Value::Object(mut update) = update else { return };
        let Some(Value::Array(entities)) = update.remove("entities") else { return };
        for e in entities {
            match self.entities.iter_mut().find(|old| old["id"] == e["id"]) {
                Some(old) => *old = e,
                None => self.entities.push(e),
            }
        }
    }

    /// The whole scene as one `foxglove.SceneUpdate`.
    pub fn message(&self) -> Value {
        json!({"deletions": [], "entities": self.entities})
    }
}

/// An entity that lives until replaced (lifetime 0).
fn entity(t: f64, frame: &str, id: &str, frame_locked: bool) -> serde_json::Map<String, Value> {
    let mut e = serde_json::Map::new();
    e.insert("timestamp".into(), stamp(t));
    e.insert("frame_id".into(), frame.into());
    e.insert("id".into(), id.into());
    e.insert("lifetime".into(), stamp(0.0));
    e.insert("frame_locked".into(), frame_locked.into());
    e
}

fn line_loop(points: impl Iterator<Item = Vec2>, thickness: f64, color: Value) -> Value {
    let points: Vec<Value> = points.map(|p| point(p, 0.0)).collect();
    json!({"type": 1, "pose": pose_at(Vec2::zeros(), 0.0, 0.0), "thickness": thickness,
           "scale_invariant": false, "points": points, "color": color})
}

/// The map: its bounds as a loop, circles as cylinders, polygons as outlines.
pub fn map_scene(map: &Map, t: f64) -> Value {
    let b = &map.bounds;
    let corners = [b.min, Vec2::new(b.max.x, b.min.y), b.max, Vec2::new(b.min.x, b.max.y)];
    let mut bounds = entity(t, MAP_FRAME, "bounds", false);
    bounds.insert("lines".into(), json!([line_loop(corners.into_iter(), 0.05, color(0.6, 0.6, 0.6, 1.0))]));
    let mut obstacles = entity(t, MAP_FRAME, "obstacles", false);
    let (mut cylinders, mut lines) = (Vec::new(), Vec::new());
    let grey = || color(0.45, 0.45, 0.5, 0.9);
    for o in &map.obstacles {
        match o {
            Obstacle::Circle { center, radius } => cylinders.push(json!({
                "pose": pose_at(*center, 0.15, 0.0),
                "size": {"x": 2.0 * radius, "y": 2.0 * radius, "z": 0.3},
                "bottom_scale": 1.0, "top_scale": 1.0, "color": grey()})),
            Obstacle::Polygon { vertices } => lines.push(line_loop(vertices.iter().copied(), 0.08, grey())),
        }
    }
    obstacles.insert("cylinders".into(), cylinders.into());
    obstacles.insert("lines".into(), lines.into());
    json!({"deletions": [], "entities": [Value::Object(bounds), Value::Object(obstacles)]})
}

/// Each robot's body (radius `radius`, the offset point `a` ahead marked) in its own frame,
/// leaders orange, followers blue.
pub fn bodies_scene(robots: &[(String, f64, f64, bool)], t: f64) -> Value {
    let entities: Vec<Value> = robots
        .iter()
        .map(|(id, radius, a, leader)| {
            let c = if *leader { color(0.95, 0.55, 0.1, 0.9) } else { color(0.2, 0.5, 0.95, 0.9) };
            let mut e = entity(t, id, &format!("body/{id}"), true);
            e.insert(
                "cylinders".into(),
                json!([{"pose": pose_at(Vec2::zeros(), 0.1, 0.0), "size": {"x": 2.0 * radius, "y": 2.0 * radius, "z": 0.2},
                        "bottom_scale": 1.0, "top_scale": 1.0, "color": c}]),
            );
            e.insert(
                "cubes".into(),
                json!([{"pose": pose_at(Vec2::new(*a, 0.0), 0.22, 0.0), "size": {"x": 0.04, "y": 0.04, "z": 0.04},
                        "color": color(0.1, 0.1, 0.1, 1.0)}]),
            );
            e.insert(
                "texts".into(),
                json!([{"pose": pose_at(Vec2::zeros(), 0.45, 0.0), "billboard": true, "font_size": 14.0,
                        "scale_invariant": true, "color": color(1.0, 1.0, 1.0, 1.0), "text": id}]),
            );
            Value::Object(e)
        })
        .collect();
    json!({"deletions": [], "entities": entities})
}

/// A leader's planned path from `start` through `subgoals`, the sub-goals as spheres.
pub fn path_scene(robot: &str, start: Vec2, subgoals: &[Vec2], t: f64) -> Value {
    let mut e = entity(t, MAP_FRAME, &format!("path/{robot}"), false);
    let points: Vec<Value> = std::iter::once(start).chain(subgoals.iter().copied()).map(|p| point(p, 0.02)).collect();
    e.insert(
        "lines".into(),
        json!([{"type": 0, "pose": pose_at(Vec2::zeros(), 0.0, 0.0), "thickness": 0.04, "scale_invariant": false,
                "points": points, "color": color(0.1, 0.8, 0.3, 1.0)}]),
    );
    let spheres: Vec<Value> = subgoals
        .iter()
        .map(|g| {
            json!({"pose": pose_at(*g, 0.05, 0.0), "size": {"x": 0.15, "y": 0.15, "z": 0.15},
                        "color": color(0.1, 0.8, 0.3, 1.0)})
        })
        .collect();
    e.insert("spheres".into(), spheres.into());
    json!({"deletions": [], "entities": [Value::Object(e)]})
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scene_message_holds_every_entity_the_newest_of_each_id() {
        let one = |id: &str, n: u32| json!({"deletions": [], "entities": [{"id": id, "n": n}]});
        let mut scene = Scene::of([one("bounds", 0), one("path/leader", 1)]);
        scene.put(one("path/leader", 2));
        scene.put(one("body/a", 3));
        let m = scene.message();
        let got: Vec<(&str, u64)> = m["entities"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| (e["id"].as_str().unwrap(), e["n"].as_u64().unwrap()))
            .collect();
        assert_eq!(got, [("bounds", 0), ("path/leader", 2), ("body/a", 3)]);
    }
}
