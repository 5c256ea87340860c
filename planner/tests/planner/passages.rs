//! Completeness up to the passage width: a passage `w` wide is found for every clearance up to
//! `w / 2 - 0.5 mm` (the width is twice the clearance plus 1 mm), and refused from `w / 2 +
//! 0.5 mm`, whatever bounds it: walls, discs, corners, the map's sides, straight or curved.

use crate::common::*;
use formation_config::map::{Map, Obstacle};
use formation_control::vec2::Vec2;
use formation_planner::{PlanError, Roadmap, RoadmapConfig};

/// One single passage between a start and a goal: its map, its width, the ends.
pub(crate) struct Passage {
    pub name: &'static str,
    pub map: Map,
    pub width: f64,
    pub start: Vec2,
    pub goal: Vec2,
}

fn disc(x: f64, y: f64, r: f64) -> Obstacle {
    Obstacle::Circle { center: Vec2::new(x, y), radius: r }
}

fn triangle(a: (f64, f64), b: (f64, f64), c: (f64, f64)) -> Obstacle {
    Obstacle::Polygon { vertices: vec![Vec2::new(a.0, a.1), Vec2::new(b.0, b.1), Vec2::new(c.0, c.1)] }
}

/// Every passage closes the map from its bottom side to its top side but for the gap.
pub(crate) fn passages() -> Vec<Passage> {
    let (start, goal) = (Vec2::new(2.0, 5.0), Vec2::new(18.0, 5.0));
    let mut out = vec![
        // `../shared/repro/planner/gap_3m_clearance_1_49.toml`: a wall's end and a disc.
        Passage {
            name: "wall and disc",
            map: map(20.0, 12.0, vec![rect(9.0, 0.0, 11.0, 4.0), disc(10.0, 9.0, 2.0)]),
            width: 3.0,
            start: Vec2::new(2.0, 6.0),
            goal: Vec2::new(18.0, 6.0),
        },
        // A straight corridor 10 m long between two parallel walls.
        Passage {
            name: "corridor",
            map: map(20.0, 10.0, vec![rect(5.0, 0.0, 15.0, 4.0), rect(5.0, 6.2, 15.0, 10.0)]),
            width: 2.2,
            start,
            goal,
        },
        // Two discs, each touching one side of the map.
        Passage {
            name: "two discs",
            map: map(20.0, 10.0, vec![disc(10.0, 2.0, 2.0), disc(10.0, 8.0, 1.6)]),
            width: 2.4,
            start,
            goal,
        },
        // Two corners pointing at each other (a funnel on both sides).
        Passage {
            name: "two corners",
            map: map(
                20.0,
                10.0,
                vec![triangle((7.0, 0.0), (13.0, 0.0), (10.0, 3.9)), triangle((7.5, 10.0), (10.0, 6.5), (12.5, 10.0))],
            ),
            width: 2.6,
            start,
            goal,
        },
        // A wall's end and the map's bottom side.
        Passage {
            name: "wall and side",
            map: map(20.0, 10.0, vec![rect(9.0, 2.3, 11.0, 10.0)]),
            width: 2.3,
            start: Vec2::new(2.0, 1.9),
            goal: Vec2::new(18.0, 1.9),
        },
        // A disc and the map's top side: a curved passage.
        Passage {
            name: "disc and side",
            map: map(20.0, 10.0, vec![disc(10.0, 3.5, 3.5)]),
            width: 3.0,
            start: Vec2::new(2.0, 8.0),
            goal: Vec2::new(18.0, 8.0),
        },
    ];
    // The corridor between the walls and a disc also bounding it from above: the ridge turns.
    out.push(Passage {
        name: "corridor under a disc",
        map: map(20.0, 10.0, vec![rect(6.0, 0.0, 14.0, 3.0), disc(10.0, 7.6, 2.4)]),
        width: 2.2,
        start,
        goal,
    });
    // A corner and a disc, the narrowest line between them slanted.
    out.push(Passage {
        name: "corner and disc, slanted",
        map: map(20.0, 10.0, vec![triangle((6.0, 0.0), (12.0, 0.0), (9.0, 4.0)), disc(11.0, 8.2, 1.8)]),
        width: Vec2::new(2.0, 4.2).norm() - 1.8,
        start,
        goal,
    });
    out
}

/// The roadmap of `p` at clearance `c` with boundary samples `spacing` apart.
fn roadmap(p: &Passage, c: f64, spacing: f64) -> Roadmap {
    Roadmap::build(&p.map, &RoadmapConfig { clearance: c, sample_spacing: spacing, ..RoadmapConfig::default() })
        .unwrap()
}

/// Sample spacings tried: finer, the default, coarser than the passages' half-widths.
const SPACINGS: [f64; 3] = [0.25, 0.5, 1.0];

#[test]
fn a_passage_a_millimetre_wider_than_twice_the_clearance_is_found() {
    for (p, h) in passages().iter().flat_map(|p| SPACINGS.map(|h| (p, h))) {
        for c in [p.width / 2.0 - 0.0005, p.width / 2.0 - 0.002, p.width / 2.0 - 0.01, p.width / 2.0 - 0.05] {
            let plan = roadmap(p, c, h)
                .plan(p.start, p.goal)
                .unwrap_or_else(|e| panic!("{}: clearance {c} in a {} m passage, spacing {h}: {e}", p.name, p.width));
            check_plan(&p.map, &plan, p.start, p.goal, c).unwrap_or_else(|e| panic!("{}: clearance {c}: {e}", p.name));
            assert!(plan.min_clearance_m >= c, "{}: {} < {c}", p.name, plan.min_clearance_m);
        }
    }
}

#[test]
fn a_passage_half_a_millimetre_narrower_than_twice_the_clearance_is_refused() {
    for (p, h) in passages().iter().flat_map(|p| SPACINGS.map(|h| (p, h))) {
        let c = p.width / 2.0 + 0.0005;
        match roadmap(p, c, h).plan(p.start, p.goal) {
            Err(PlanError::NoPath { .. }) => {}
            other => panic!("{}: clearance {c} in a {} m passage, spacing {h}: {other:?}", p.name, p.width),
        }
    }
}
