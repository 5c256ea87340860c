//! Each error has its own message and exit code; queries never panic; the special cases
//! (straight segment clear, start equal to goal, reuse of one roadmap) behave as documented.

use crate::common::*;
use formation_config::map::{Map, Obstacle};
use formation_control::vec2::Vec2;
use formation_planner::{Endpoint, PlanError, Roadmap, RoadmapConfig};
use std::collections::HashSet;

/// 20 m x 10 m with a disc at (10, 5) of radius 2.
fn disc_map() -> Map {
    map(20.0, 10.0, vec![Obstacle::Circle { center: Vec2::new(10.0, 5.0), radius: 2.0 }])
}

fn roadmap() -> Roadmap {
    Roadmap::build(&disc_map(), &RoadmapConfig::default()).unwrap()
}

#[test]
fn every_error_has_its_message_and_exit_code() {
    let r = roadmap();
    let ok = Vec2::new(2.0, 2.0);
    let cases: Vec<(PlanError, &str)> = vec![
        (r.plan(Vec2::new(f64::NAN, 1.0), ok).unwrap_err(), "start (NaN, 1) is not a finite point"),
        (r.plan(ok, Vec2::new(3.0, f64::INFINITY)).unwrap_err(), "goal (3, inf) is not a finite point"),
        (
            r.plan(Vec2::new(-1.0, 2.0), ok).unwrap_err(),
            "start (-1.000, 2.000) is outside the map bounds [0.000, 20.000] x [0.000, 10.000]",
        ),
        (
            r.plan(ok, Vec2::new(25.0, 2.5)).unwrap_err(),
            "goal (25.000, 2.500) is outside the map bounds [0.000, 20.000] x [0.000, 10.000]",
        ),
        (
            r.plan(Vec2::new(10.0, 5.0), ok).unwrap_err(),
            "start (10.000, 5.000) is blocked: its clearance -2.000 m to the obstacles and bounds is below the required 0.500 m",
        ),
        (
            r.plan(ok, Vec2::new(10.0, 7.25)).unwrap_err(),
            "goal (10.000, 7.250) is blocked: its clearance 0.250 m to the obstacles and bounds is below the required 0.500 m",
        ),
        (
            Roadmap::build(&disc_map(), &RoadmapConfig { clearance: 6.0, ..RoadmapConfig::default() })
                .unwrap()
                .plan(Vec2::new(0.5, 5.0), Vec2::new(19.5, 5.0))
                .unwrap_err(),
            "start (0.500, 5.000) is blocked: its clearance 0.500 m to the obstacles and bounds is below the required 6.000 m",
        ),
        (
            Roadmap::build(&disc_map(), &RoadmapConfig { clearance: 1.6, ..RoadmapConfig::default() })
                .unwrap()
                .plan(Vec2::new(2.0, 5.0), Vec2::new(18.0, 5.0))
                .unwrap_err(),
            "no path from (2.000, 5.000) to (18.000, 5.000) keeps the required clearance of 1.600 m",
        ),
        (
            Roadmap::build(&disc_map(), &RoadmapConfig { clearance: -1.0, ..RoadmapConfig::default() }).unwrap_err(),
            "invalid roadmap settings: clearance must be a positive number of metres, got -1",
        ),
        (
            Roadmap::build(&map(10.0, f64::NAN, vec![]), &RoadmapConfig::default()).unwrap_err(),
            "invalid map: bounds [0, 10] x [0, NaN] must be finite with max above min",
        ),
    ];
    let mut codes = HashSet::new();
    for (err, msg) in &cases {
        assert_eq!(err.to_string(), *msg);
        assert_ne!(err.exit_code(), 0);
        codes.insert(err.exit_code());
    }
    // One code per kind: 8 kinds above (non-finite start and goal share one, and so do the
    // two blocked starts); the bad map file is tested in known_maps.rs (code 2).
    assert_eq!(codes, HashSet::from([3, 4, 5, 6, 7, 8, 9, 10]));
    assert!(matches!(
        r.plan(Vec2::new(f64::NAN, 1.0), ok),
        Err(PlanError::InvalidInput { which: Endpoint::Start, .. })
    ));
    // The start is checked before the goal.
    assert!(matches!(r.plan(Vec2::new(-1.0, 0.0), Vec2::new(99.0, 0.0)), Err(PlanError::StartOutOfBounds { .. })));
}

#[test]
fn degenerate_maps_and_settings_are_refused() {
    let cfg = RoadmapConfig::default();
    let bad = [
        map(10.0, 10.0, vec![Obstacle::Circle { center: Vec2::new(5.0, f64::NAN), radius: 1.0 }]),
        map(10.0, 10.0, vec![Obstacle::Circle { center: Vec2::new(5.0, 5.0), radius: 0.0 }]),
        map(10.0, 10.0, vec![Obstacle::Polygon { vertices: vec![Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0)] }]),
        map(-10.0, 10.0, vec![]),
    ];
    for m in &bad {
        assert!(matches!(Roadmap::build(m, &cfg), Err(PlanError::InvalidMap(_))), "{m:?}");
    }
    let huge = RoadmapConfig { sample_spacing: 1e-6, ..cfg };
    let err = Roadmap::build(&disc_map(), &huge).unwrap_err();
    assert!(matches!(err, PlanError::InvalidConfig(_)), "{err}");
}

#[test]
fn straight_segment_and_start_equal_to_goal() {
    let r = roadmap();
    // Clear straight segment: just the goal.
    let (s, g) = (Vec2::new(1.0, 1.0), Vec2::new(19.0, 1.5));
    let plan = r.plan(s, g).unwrap();
    assert_eq!(plan.subgoals, vec![g]);
    assert_eq!(plan.path, vec![s, g]);
    assert!((plan.length_m - (g - s).norm()).abs() < 1e-12);
    assert!((plan.min_clearance_m - 1.0).abs() < 1e-9, "{}", plan.min_clearance_m);
    // Start equal to goal: one sub-goal, the goal, at zero length.
    let plan = r.plan(s, s).unwrap();
    assert_eq!(plan.subgoals, vec![s]);
    assert_eq!(plan.length_m, 0.0);
    // Around the disc: sub-goals above or below it, ending at the goal, clear of the disc.
    let (s, g) = (Vec2::new(2.0, 5.0), Vec2::new(18.0, 5.0));
    let plan = r.plan(s, g).unwrap();
    assert!(plan.subgoals.len() >= 2);
    check_plan(&disc_map(), &plan, s, g, 0.5).unwrap();
    let detour = plan.subgoals.iter().map(|p| (p.y - 5.0).abs()).fold(0.0, f64::max);
    assert!(detour >= 2.5 - 1e-9, "{:?}", plan.subgoals);
}

#[test]
fn one_roadmap_serves_many_queries() {
    fn shared<T: Send + Sync>(_: &T) {}
    let r = roadmap();
    shared(&r);
    let goal = Vec2::new(18.0, 5.0);
    let first = r.plan(Vec2::new(2.0, 5.0), goal).unwrap();
    // Replanning from points along the first plan (the leader moving) still reaches the goal.
    let mut prev = Vec2::new(2.0, 5.0);
    for &p in &first.subgoals {
        let mid = (prev + p) / 2.0;
        let again = r.plan(mid, goal).unwrap();
        check_plan(&disc_map(), &again, mid, goal, 0.5).unwrap();
        assert!(again.length_m <= first.length_m + 1e-9);
        prev = p;
    }
    assert!(r.node_count() > 0 && r.edge_count() > 0);
    assert_eq!(r.edges().count(), r.edge_count());
    assert!(r.edges().all(|(_, _, c)| c >= 0.5));
    assert_eq!(r.stats().edges, r.edge_count());
}

#[test]
fn clearance_weight_prefers_wide_passages() {
    // A narrow (2 m) gap on the direct line and a wide (8 m) detour.
    let m = map(40.0, 30.0, vec![rect(19.0, 0.0, 21.0, 14.0), rect(19.0, 16.0, 21.0, 22.0)]);
    let (s, g) = (Vec2::new(5.0, 10.0), Vec2::new(35.0, 10.0));
    let short = Roadmap::build(&m, &RoadmapConfig { clearance: 0.5, ..RoadmapConfig::default() }).unwrap();
    let safe =
        Roadmap::build(&m, &RoadmapConfig { clearance: 0.5, clearance_weight: 10.0, ..RoadmapConfig::default() })
            .unwrap();
    let p_short = short.plan(s, g).unwrap();
    let p_safe = safe.plan(s, g).unwrap();
    check_plan(&m, &p_short, s, g, 0.5).unwrap();
    check_plan(&m, &p_safe, s, g, 0.5).unwrap();
    // The raw path crosses the wall's line x = 20 in the gap (14 < y < 16).
    let through_gap = |p: &formation_planner::Plan| {
        p.path.windows(2).any(|w| {
            let (a, b) = (w[0], w[1]);
            if (a.x - 20.0) * (b.x - 20.0) > 0.0 || a.x == b.x {
                return false;
            }
            let y = a.y + (b.y - a.y) * (20.0 - a.x) / (b.x - a.x);
            y > 14.0 && y < 16.0
        })
    };
    assert!(through_gap(&p_short), "{:?}", p_short.path);
    assert!(!through_gap(&p_safe), "{:?}", p_safe.path);
    assert!(p_safe.length_m > p_short.length_m);
}

#[test]
fn extreme_settings_do_not_panic() {
    // A huge clearance weight saturates the edge costs instead of overflowing.
    let heavy = RoadmapConfig { clearance_weight: 1e300, ..RoadmapConfig::default() };
    let r = Roadmap::build(&disc_map(), &heavy).unwrap();
    let (s, g) = (Vec2::new(2.0, 5.0), Vec2::new(18.0, 5.0));
    check_plan(&disc_map(), &r.plan(s, g).unwrap(), s, g, 0.5).unwrap();
    assert_eq!(r.astar_cost(s, g), r.dijkstra_cost(s, g));
    // A planet-sized site with a coarse sampling.
    let big = map(
        1e12,
        1e12,
        vec![Obstacle::Circle { center: Vec2::new(5e11, 5e11), radius: 1e11 }, rect(1e11, 0.0, 2e11, 9e11)],
    );
    let cfg = RoadmapConfig { clearance: 1e9, sample_spacing: 1e10, clearance_weight: 1.0 };
    let r = Roadmap::build(&big, &cfg).unwrap();
    let (s, g) = (Vec2::new(5e10, 5e10), Vec2::new(9e11, 9e11));
    let plan = r.plan(s, g).unwrap();
    check_plan(&big, &plan, s, g, 1e9).unwrap();
    assert!(r.astar_cost(s, g).is_ok());
}

#[test]
fn debug_output_is_a_summary() {
    let text = format!("{:?}", roadmap());
    assert!(text.starts_with("Roadmap { config: RoadmapConfig { clearance: 0.5"), "{text}");
    assert!(text.contains("stats: RoadmapStats { sites: ") && text.len() < 400, "{text}");
}
