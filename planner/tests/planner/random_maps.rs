//! Property tests on random maps: every plan is collision-free at the required clearance (checked
//! with parry2d, independently of the planner's own geometry), every sub-goal is in the bounds,
//! blocked ends and unreachable goals are reported as such, a goal the grid oracle reaches with
//! a margin is never reported unreachable, A* costs equal Dijkstra's, and nothing panics.

use crate::common::*;
use formation_config::geometry::MapGeometry;
use formation_config::map::Map;
use formation_control::vec2::Vec2;
use formation_planner::{PlanError, Roadmap, RoadmapConfig};
use proptest::prelude::*;

/// Margin of the grid oracle over the required clearance, m: half its cell plus the sampled
/// diagram's worst loss in a passage (`h^2 / (8 w)` with `h` at most 1 m, `w` at least 1 m).
const ORACLE_CELL: f64 = 0.25;
const ORACLE_MARGIN: f64 = ORACLE_CELL / 2.0 + 0.15;

fn settings() -> impl Strategy<Value = RoadmapConfig> {
    (0.2f64..1.5, 0.25f64..1.0, prop_oneof![Just(0.0), 0.0f64..3.0])
        .prop_map(|(clearance, sample_spacing, w)| RoadmapConfig { clearance, sample_spacing, clearance_weight: w })
}

/// A walled-off square room of inner side `side` centred at `c` (four overlapping walls).
fn room(c: Vec2, side: f64, thickness: f64) -> Vec<formation_config::map::Obstacle> {
    let (h, t) = (side / 2.0, thickness);
    vec![
        rect(c.x - h - t, c.y - h - t, c.x + h + t, c.y - h),
        rect(c.x - h - t, c.y + h, c.x + h + t, c.y + h + t),
        rect(c.x - h - t, c.y - h - t, c.x - h, c.y + h + t),
        rect(c.x + h, c.y - h - t, c.x + h + t, c.y + h + t),
    ]
}

fn check_query(map: &Map, roadmap: &Roadmap, start: Vec2, goal: Vec2) -> Result<(), TestCaseError> {
    let c = roadmap.config().clearance;
    let geo = MapGeometry::new(map);
    let (cs, cg) = (point_clearance(&geo, map, start), point_clearance(&geo, map, goal));
    match roadmap.plan(start, goal) {
        Ok(plan) => {
            prop_assert!(cs >= c - EPS && cg >= c - EPS, "planned from/to a blocked end: {cs} {cg}");
            check_plan(map, &plan, start, goal, c).map_err(TestCaseError::fail)?;
        }
        Err(PlanError::StartBlocked { clearance, .. }) => {
            prop_assert!(cs < c + EPS, "start reported blocked but has clearance {cs} >= {c}");
            prop_assert!((clearance - cs).abs() < 1e-6 || (clearance < 0.0 && cs < 0.0), "{clearance} vs {cs}");
        }
        Err(PlanError::GoalBlocked { clearance, .. }) => {
            prop_assert!(cs >= c - EPS);
            prop_assert!(cg < c + EPS, "goal reported blocked but has clearance {cg} >= {c}");
            prop_assert!((clearance - cg).abs() < 1e-6 || (clearance < 0.0 && cg < 0.0), "{clearance} vs {cg}");
        }
        Err(PlanError::NoPath { .. }) => {
            prop_assert!(cs >= c - EPS && cg >= c - EPS);
            let m = c + ORACLE_MARGIN;
            prop_assert!(
                !grid_connected(map, start, goal, m, ORACLE_CELL),
                "no path reported, but the grid oracle connects start and goal at clearance {m}"
            );
        }
        Err(e) => return Err(TestCaseError::fail(format!("unexpected error {e}"))),
    }
    Ok(())
}

proptest! {
    // No failure files in the source tree; a failure prints its minimal case.
    #![proptest_config(ProptestConfig { cases: 128, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn plans_are_collision_free_and_in_bounds(
        map in random_map(24),
        cfg in settings(),
        ends in prop::collection::vec((0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0), 4),
    ) {
        let roadmap = Roadmap::build(&map, &cfg).unwrap();
        // Every edge's reported clearance is the exact one (parry2d) and admits the robot.
        let geo = MapGeometry::new(&map);
        for (a, b, c) in roadmap.edges().step_by(7) {
            let want = segment_clearance(&geo, &map, a, b);
            prop_assert!((c - want).abs() < 1e-6, "edge {a:?}-{b:?}: clearance {c}, parry says {want}");
            prop_assert!(c >= cfg.clearance);
        }
        // One roadmap, several queries: the first between raw random points (often blocked),
        // the others between free points near random ones.
        for (k, (sx, sy, gx, gy)) in ends.into_iter().enumerate() {
            let (mut s, mut g) = (point_in(&map, sx, sy), point_in(&map, gx, gy));
            if k > 0 {
                (s, g) = (free_near(&map, s, cfg.clearance), free_near(&map, g, cfg.clearance));
            }
            check_query(&map, &roadmap, s, g)?;
        }
    }

    #[test]
    fn walled_off_goal_is_unreachable(
        map in random_map(8),
        cfg in settings(),
        (fx, fy, sx, sy) in (0.2f64..0.8, 0.2f64..0.8, 0.0f64..1.0, 0.0f64..1.0),
        side in 0.0f64..4.0,
        start_inside in any::<bool>(),
    ) {
        let mut map = map;
        let c = cfg.clearance;
        let side = 2.0 * c + 0.5 + side;
        let centre = point_in(&map, fx, fy);
        let walls = room(centre, side, 0.3);
        // Keep the room's interior free and the room inside the bounds.
        let b = map.bounds;
        prop_assume!(b.inner_distance(centre) > side / 2.0 + 0.3);
        map.obstacles.retain(|o| {
            let (lo, hi) = o.aabb();
            lo.x > centre.x + side / 2.0 || hi.x < centre.x - side / 2.0
                || lo.y > centre.y + side / 2.0 || hi.y < centre.y - side / 2.0
        });
        map.obstacles.extend(walls);
        let roadmap = Roadmap::build(&map, &cfg).unwrap();
        let outside = free_near(&map, point_in(&map, sx, sy), c);
        let geo = MapGeometry::new(&map);
        let inside_room = (outside - centre).amax() < side / 2.0 + 0.3 + c;
        prop_assume!(!inside_room && point_clearance(&geo, &map, outside) >= c + EPS);
        let (start, goal) = if start_inside { (centre, outside) } else { (outside, centre) };
        let r = roadmap.plan(start, goal);
        prop_assert!(matches!(r, Err(PlanError::NoPath { .. })), "{:?}", r);
        let r = roadmap.astar_cost(start, goal);
        prop_assert!(matches!(r, Err(PlanError::NoPath { .. })), "{:?}", r);
        // Inside the room, planning works.
        let inner = centre + Vec2::new(side / 2.0 - c - 0.1, side / 2.0 - c - 0.1);
        let plan = roadmap.plan(centre, inner).unwrap();
        check_plan(&map, &plan, centre, inner, c).map_err(TestCaseError::fail)?;
    }

    #[test]
    fn astar_cost_equals_dijkstra_cost(
        map in random_map(24),
        cfg in settings(),
        ends in prop::collection::vec((0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0, 0.0f64..1.0), 4),
    ) {
        let roadmap = Roadmap::build(&map, &cfg).unwrap();
        for (sx, sy, gx, gy) in ends {
            let (s, g) = (point_in(&map, sx, sy), point_in(&map, gx, gy));
            let (s, g) = (free_near(&map, s, cfg.clearance), free_near(&map, g, cfg.clearance));
            let a = roadmap.astar_cost(s, g);
            let d = roadmap.dijkstra_cost(s, g);
            prop_assert_eq!(&a, &d);
            if let Ok(cost) = a {
                // The cost is at least the straight-line length in µm, and the plan reports it.
                prop_assert!(cost as f64 >= (g - s).norm() * 1e6 - 1.0);
                let plan = roadmap.plan(s, g).unwrap();
                if plan.path.len() > 2 && cfg.clearance_weight > 0.0 {
                    prop_assert_eq!(plan.cost, cost);
                }
                if cfg.clearance_weight == 0.0 {
                    // Without a weight the plan's search is the any-angle one: its cost is the
                    // length of its path, each segment rounded up to the µm.
                    let length: f64 = plan.path.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
                    prop_assert!((plan.cost as f64 - length * 1e6).abs() <= plan.path.len() as f64);
                }
            }
        }
    }

    #[test]
    fn plan_never_panics(
        map in random_map(6),
        sx in prop_oneof![any::<f64>(), -10.0f64..60.0, Just(f64::NAN), Just(f64::INFINITY)],
        sy in prop_oneof![any::<f64>(), -10.0f64..60.0, Just(f64::NEG_INFINITY)],
        gx in prop_oneof![any::<f64>(), -10.0f64..60.0, Just(f64::NAN)],
        gy in prop_oneof![any::<f64>(), -10.0f64..60.0, Just(f64::MAX)],
    ) {
        let roadmap = Roadmap::build(&map, &RoadmapConfig::default()).unwrap();
        let (s, g) = (Vec2::new(sx, sy), Vec2::new(gx, gy));
        match roadmap.plan(s, g) {
            Err(PlanError::InvalidInput { .. }) => {
                prop_assert!(!(sx.is_finite() && sy.is_finite() && gx.is_finite() && gy.is_finite()));
            }
            Err(PlanError::StartOutOfBounds { .. }) => prop_assert!(!map.bounds.contains(s)),
            Err(PlanError::GoalOutOfBounds { .. }) => prop_assert!(!map.bounds.contains(g)),
            Err(PlanError::StartBlocked { .. } | PlanError::GoalBlocked { .. } | PlanError::NoPath { .. }) => {}
            Ok(plan) => check_plan(&map, &plan, s, g, 0.5).map_err(TestCaseError::fail)?,
            Err(e) => return Err(TestCaseError::fail(format!("unexpected error {e}"))),
        }
    }
}
