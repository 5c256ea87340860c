//! Known answers on the maps shipped in `config/maps/`: the narrow gap (a 2 m gap in a wall) and
//! the maze (a 5 x 5 perfect maze whose unique route is written in the file).

use crate::common::*;
use formation_config::map::Map;
use formation_control::vec2::Vec2;
use formation_planner::{PlanError, Roadmap, RoadmapConfig};
use std::path::PathBuf;

fn map_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/maps").join(name)
}

fn load(name: &str) -> Map {
    formation_config::load_map_file(&map_path(name)).unwrap()
}

fn cfg(clearance: f64) -> RoadmapConfig {
    RoadmapConfig { clearance, ..RoadmapConfig::default() }
}

/// The points where the polyline `start, points...` crosses the vertical line `x`.
fn crossings(start: Vec2, points: &[Vec2], x: f64) -> Vec<f64> {
    let mut out = Vec::new();
    let mut prev = start;
    for &p in points {
        if (prev.x - x) * (p.x - x) <= 0.0 && prev.x != p.x {
            let t = (x - prev.x) / (p.x - prev.x);
            out.push(prev.y + t * (p.y - prev.y));
        }
        prev = p;
    }
    out
}

const GAP_START: Vec2 = Vec2::new(5.0, 16.0);
const GAP_GOAL: Vec2 = Vec2::new(35.0, 16.0);

#[test]
fn narrow_gap_passes_below_half_the_gap() {
    let map = load("narrow-gap.toml");
    for c in [0.3, 0.5, 0.8, 0.95] {
        let roadmap = Roadmap::from_map_file(&map_path("narrow-gap.toml"), &cfg(c)).unwrap();
        let plan = roadmap.plan(GAP_START, GAP_GOAL).unwrap();
        check_plan(&map, &plan, GAP_START, GAP_GOAL, c).unwrap();
        // Through the gap (y in [9 + c, 11 - c] at the wall's centre line), exactly once.
        let ys = crossings(GAP_START, &plan.subgoals, 20.0);
        assert_eq!(ys.len(), 1, "c = {c}: {:?}", plan.subgoals);
        assert!(ys[0] >= 9.0 + c - 1e-9 && ys[0] <= 11.0 - c + 1e-9, "c = {c}: crosses at y = {}", ys[0]);
        // No shorter than the best crossing allows; within 1 % of the taut string around the
        // inflated wall corners (about 2 * hypot(14, 5 + c) + 2).
        let lower = 2.0 * 15f64.hypot(5.0 + c);
        let taut = 2.0 * 14f64.hypot(5.0 + c) + 2.0;
        assert!(plan.length_m >= lower, "c = {c}: {} < {lower}", plan.length_m);
        assert!(plan.length_m <= taut * 1.01, "c = {c}: {} > {}", plan.length_m, taut * 1.01);
    }
}

#[test]
fn narrow_gap_blocks_above_half_the_gap() {
    for c in [1.05, 1.5, 3.0] {
        let roadmap = Roadmap::from_map_file(&map_path("narrow-gap.toml"), &cfg(c)).unwrap();
        let err = roadmap.plan(GAP_START, GAP_GOAL).unwrap_err();
        assert!(matches!(err, PlanError::NoPath { .. }), "c = {c}: {err}");
        assert_eq!(
            err.to_string(),
            format!("no path from (5.000, 16.000) to (35.000, 16.000) keeps the required clearance of {c:.3} m")
        );
        assert_eq!(err.exit_code(), 10);
        // Each side is still fine on its own.
        let plan = roadmap.plan(GAP_START, Vec2::new(5.0, 5.0)).unwrap();
        assert_eq!(plan.subgoals, vec![Vec2::new(5.0, 5.0)]);
    }
}

#[test]
fn narrow_gap_ends_near_the_wall_are_blocked() {
    let roadmap = Roadmap::from_map_file(&map_path("narrow-gap.toml"), &cfg(0.5)).unwrap();
    // Inside the wall.
    let err = roadmap.plan(GAP_START, Vec2::new(20.0, 5.0)).unwrap_err();
    assert!(matches!(err, PlanError::GoalBlocked { clearance, .. } if clearance < 0.0), "{err}");
    // 0.3 m from the wall, closer than the 0.5 m clearance.
    let err = roadmap.plan(Vec2::new(18.7, 5.0), GAP_GOAL).unwrap_err();
    match err {
        PlanError::StartBlocked { clearance, required, .. } => {
            assert!((clearance - 0.3).abs() < 1e-9 && required == 0.5);
        }
        e => panic!("{e}"),
    }
    // 0.3 m from the bounds' north side.
    let err = roadmap.plan(GAP_START, Vec2::new(30.0, 19.7)).unwrap_err();
    assert!(matches!(err, PlanError::GoalBlocked { .. }), "{err}");
}

/// The unique route of `config/maps/maze.toml` from cell (0, 0) to cell (4, 4).
const MAZE_ROUTE: [(i32, i32); 11] =
    [(0, 0), (0, 1), (1, 1), (1, 2), (1, 3), (2, 3), (3, 3), (3, 2), (4, 2), (4, 3), (4, 4)];

/// The maze cells that the polyline `start, points...` visits, in order (sampled every 5 cm).
fn cells_visited(start: Vec2, points: &[Vec2]) -> Vec<(i32, i32)> {
    let mut out: Vec<(i32, i32)> = Vec::new();
    let mut prev = start;
    for &p in points {
        let n = ((p - prev).norm() / 0.05).ceil().max(1.0) as usize;
        for k in 0..=n {
            let q = prev + (p - prev) * (k as f64 / n as f64);
            let cell = ((q.x / 8.0).floor() as i32, (q.y / 8.0).floor() as i32);
            if out.last() != Some(&cell) {
                out.push(cell);
            }
        }
        prev = p;
    }
    out
}

#[test]
fn maze_follows_its_unique_route() {
    let map = load("maze.toml");
    let (start, goal) = (Vec2::new(4.0, 4.0), Vec2::new(36.0, 36.0));
    for c in [0.5, 1.0, 1.4] {
        let roadmap = Roadmap::build(&map, &cfg(c)).unwrap();
        let plan = roadmap.plan(start, goal).unwrap();
        check_plan(&map, &plan, start, goal, c).unwrap();
        assert_eq!(cells_visited(start, &plan.subgoals), MAZE_ROUTE, "c = {c}: {:?}", plan.subgoals);
        assert_eq!(cells_visited(start, &plan.path[1..]), MAZE_ROUTE, "c = {c}");
        // At least one turn per change of direction of the route (6 of them) before the goal,
        // and a length between the door-to-door chords and the cell-centre route (80 m).
        assert!(plan.subgoals.len() >= 7, "c = {c}: {:?}", plan.subgoals);
        assert!(plan.length_m > 60.0 && plan.length_m < 90.0, "c = {c}: {}", plan.length_m);
        // Backwards, the same route reversed.
        let back = roadmap.plan(goal, start).unwrap();
        let mut rev = MAZE_ROUTE.to_vec();
        rev.reverse();
        assert_eq!(cells_visited(goal, &back.subgoals), rev, "c = {c}");
    }
}

#[test]
fn maze_doors_block_above_half_their_width() {
    let map = load("maze.toml");
    let (start, goal) = (Vec2::new(4.0, 4.0), Vec2::new(36.0, 36.0));
    let roadmap = Roadmap::build(&map, &cfg(1.6)).unwrap();
    let err = roadmap.plan(start, goal).unwrap_err();
    assert!(matches!(err, PlanError::NoPath { .. }), "{err}");
    // The cells themselves have 3.8 m of clearance: the ends are not blocked.
    let roadmap = Roadmap::build(&map, &cfg(3.7)).unwrap();
    assert!(matches!(roadmap.plan(start, goal), Err(PlanError::NoPath { .. })));
    assert!(matches!(Roadmap::build(&map, &cfg(3.9)).unwrap().plan(start, goal), Err(PlanError::StartBlocked { .. })));
}

#[test]
fn bad_map_files_are_errors() {
    let cfg = RoadmapConfig::default();
    let missing = map_path("no-such-map.toml");
    let err = Roadmap::from_map_file(&missing, &cfg).unwrap_err();
    assert!(matches!(err, PlanError::MapFile(_)), "{err}");
    assert!(err.to_string().starts_with("bad map file: "), "{err}");
    assert!(err.to_string().contains("no-such-map.toml"), "{err}");
    assert_eq!(err.exit_code(), 2);

    let dir = std::env::temp_dir().join(format!("formation-planner-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[bounds]\nmin = [0.0, 0.0]\nmax = [10.0]\n").unwrap();
    let err = Roadmap::from_map_file(&bad, &cfg).unwrap_err();
    assert!(matches!(err, PlanError::MapFile(_)), "{err}");
    assert!(err.to_string().contains("bad.toml:3"), "{err}");
    std::fs::write(&bad, "[bounds]\nmin = [0.0, 0.0]\nmax = [10.0, 10.0]\n[[obstacles]]\ncircle = { center = [5.0, 5.0], radius = -1.0 }\n").unwrap();
    assert!(matches!(Roadmap::from_map_file(&bad, &cfg), Err(PlanError::MapFile(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}
