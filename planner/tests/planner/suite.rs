//! Issue 17's suite: the planner's path length against the exact shortest path
//! ([`crate::reference`]) on mazes (the shipped one and random perfect ones), serpentines, spirals, random discs and polygons from 10 to
//! 1000 obstacles, and narrow gaps, each at several clearances.

use crate::common::*;
use crate::reference::{median_and_worst, ratio, shortest_length};
use formation_config::map::{Map, Obstacle};
use formation_control::vec2::Vec2;
use formation_planner::{Roadmap, RoadmapConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

/// A map of the suite with its query and clearances.
struct Case {
    name: String,
    map: Map,
    start: Vec2,
    goal: Vec2,
    clearances: Vec<f64>,
}

fn shipped(name: &str) -> Map {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/maps").join(name);
    formation_config::load_map_file(&path).unwrap()
}

/// A serpentine: `n` walls across a 40 m x 20 m site, open by 3 m at alternate ends.
fn serpentine(n: usize) -> Map {
    let gap = 40.0 / (n + 1) as f64;
    let walls = (1..=n)
        .map(|i| {
            let x = i as f64 * gap;
            if i % 2 == 1 { rect(x - 0.2, 0.0, x + 0.2, 17.0) } else { rect(x - 0.2, 3.0, x + 0.2, 20.0) }
        })
        .collect();
    map(40.0, 20.0, walls)
}

/// A square spiral: four nested rings of walls round the centre of a 40 m square, each open by
/// 3 m in the middle of one side, the openings turning east, north, west, south inwards.
fn spiral() -> Map {
    let (c, t, door) = (20.0, 0.2, 1.5);
    let mut walls = Vec::new();
    for (k, h) in [17.0, 13.0, 9.0, 5.0].into_iter().enumerate() {
        let (lo, hi) = (c - h, c + h);
        // Sides: east, north, west, south; the open one in two pieces.
        let sides = [
            ((hi - t, lo - t), (hi + t, hi + t), true),
            ((lo - t, hi - t), (hi + t, hi + t), false),
            ((lo - t, lo - t), (lo + t, hi + t), true),
            ((lo - t, lo - t), (hi + t, lo + t), false),
        ];
        for (s, ((x0, y0), (x1, y1), vertical)) in sides.into_iter().enumerate() {
            if s != k % 4 {
                walls.push(rect(x0, y0, x1, y1));
            } else if vertical {
                walls.push(rect(x0, y0, x1, c - door));
                walls.push(rect(x0, c + door, x1, y1));
            } else {
                walls.push(rect(x0, y0, c - door, y1));
                walls.push(rect(c + door, y0, x1, y1));
            }
        }
    }
    map(40.0, 40.0, walls)
}

/// A perfect maze of `k` x `k` cells of 4 m (a depth-first search from the south-west cell, one
/// path between any two cells), its inner walls 0.2 m thick, the bounds its outer wall.
fn perfect_maze(k: usize, seed: u64) -> Map {
    let (cell, t) = (4.0, 0.1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // Walls east of and north of each cell, as yet unbroken.
    let (mut east, mut north) = (vec![vec![true; k]; k], vec![vec![true; k]; k]);
    let mut seen = vec![vec![false; k]; k];
    seen[0][0] = true;
    let mut stack = vec![(0usize, 0usize)];
    while let Some(&(i, j)) = stack.last() {
        let mut next = Vec::new();
        if i + 1 < k && !seen[i + 1][j] {
            next.push((i + 1, j));
        }
        if i > 0 && !seen[i - 1][j] {
            next.push((i - 1, j));
        }
        if j + 1 < k && !seen[i][j + 1] {
            next.push((i, j + 1));
        }
        if j > 0 && !seen[i][j - 1] {
            next.push((i, j - 1));
        }
        let Some(&(a, b)) = next.get(rng.random_range(0..next.len().max(1))) else {
            stack.pop();
            continue;
        };
        match (a.cmp(&i), b.cmp(&j)) {
            (std::cmp::Ordering::Greater, _) => east[i][j] = false,
            (std::cmp::Ordering::Less, _) => east[a][j] = false,
            (_, std::cmp::Ordering::Greater) => north[i][j] = false,
            _ => north[i][b] = false,
        }
        seen[a][b] = true;
        stack.push((a, b));
    }
    let mut walls = Vec::new();
    for i in 0..k {
        for j in 0..k {
            let (x, y) = (i as f64 * cell, j as f64 * cell);
            if east[i][j] && i + 1 < k {
                walls.push(rect(x + cell - t, y - t, x + cell + t, y + cell + t));
            }
            if north[i][j] && j + 1 < k {
                walls.push(rect(x - t, y + cell - t, x + cell + t, y + cell + t));
            }
        }
    }
    let side = k as f64 * cell;
    map(side, side, walls)
}

/// `n` discs and convex polygons (3 to 8 vertices) in 100 m x 100 m, as the planner's benchmark
/// places them: radii in `[r/5, r]` with `r = min(2.5, 30/sqrt(n))` m, overlaps allowed.
fn random_field(n: usize, seed: u64) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let r_max = (30.0 / (n as f64).sqrt()).min(2.5);
    map(100.0, 100.0, discs_and_polygons(&mut rng, n, r_max / 5.0..r_max, |r| r..100.0 - r, 100.0, 8))
}

/// Every map of the suite.
fn cases() -> Vec<Case> {
    let mut out = vec![
        Case {
            name: "maze".into(),
            map: shipped("maze.toml"),
            start: Vec2::new(4.0, 4.0),
            goal: Vec2::new(36.0, 36.0),
            clearances: vec![0.3, 0.8, 1.4],
        },
        Case {
            name: "narrow gap".into(),
            map: shipped("narrow-gap.toml"),
            start: Vec2::new(5.0, 16.0),
            goal: Vec2::new(35.0, 16.0),
            clearances: vec![0.3, 0.6, 0.95],
        },
        Case {
            name: "spiral".into(),
            map: spiral(),
            start: Vec2::new(1.5, 1.5),
            goal: Vec2::new(20.0, 20.0),
            // The outer corridor is 2.8 m wide.
            clearances: vec![0.3, 0.8, 1.2],
        },
    ];
    for n in [4, 7] {
        out.push(Case {
            name: format!("serpentine of {n}"),
            map: serpentine(n),
            start: Vec2::new(1.5, 1.5),
            goal: Vec2::new(38.5, if n % 2 == 0 { 1.5 } else { 18.5 }),
            clearances: vec![0.3, 0.8, 1.4],
        });
    }
    for seed in [1, 2] {
        out.push(Case {
            name: format!("12 x 12 maze (seed {seed})"),
            map: perfect_maze(12, seed),
            start: Vec2::new(2.0, 2.0),
            goal: Vec2::new(46.0, 46.0),
            // Corridors 3.8 m wide.
            clearances: vec![0.3, 0.8, 1.5],
        });
    }
    for (n, seed) in [(10, 1), (10, 2), (30, 3), (30, 4), (100, 5), (100, 6), (300, 7), (1000, 42)] {
        let map = random_field(n, seed);
        let (start, goal) = (free_near(&map, Vec2::new(3.0, 3.0), 1.0), free_near(&map, Vec2::new(97.0, 97.0), 1.0));
        // Among 1000 obstacles a clearance of 1 m leaves no way across.
        let clearances = if n < 1000 { vec![0.5, 1.0] } else { vec![0.5, 0.7] };
        out.push(Case { name: format!("{n} obstacles (seed {seed})"), map, start, goal, clearances });
    }
    out
}

#[test]
fn on_every_map_of_the_suite_the_planner_is_within_2_percent_of_the_shortest() {
    let mut ratios = Vec::new();
    let mut misses = Vec::new();
    for case in cases() {
        for &c in &case.clearances {
            let Some((r, best)) = ratio(&case.map, c, case.start, case.goal) else {
                let best = shortest_length(&case.map, c, case.start, case.goal);
                panic!("{} at clearance {c}: the planner finds no path, the shortest is {best:?}", case.name);
            };
            eprintln!("{:>24} c {c:.2}: {r:.5} of {best:.3} m", case.name);
            assert!(r >= 1.0 - 1e-9, "{} at {c}: shorter than the shortest: {r}", case.name);
            if r > 1.02 {
                misses.push(format!("{} at {c}: {r:.4}", case.name));
            }
            ratios.push(r);
        }
    }
    let (median, worst) = median_and_worst(ratios);
    eprintln!("suite: median {median:.5}, worst {worst:.5}");
    assert!(misses.is_empty(), "more than 2 % longer than the shortest: {misses:?}");
}

/// Length against clearance on every map of the suite, from 0.2 m up in steps of 0.1 m until
/// no path is left. The exact shortest never grows as the clearance shrinks, nor does the
/// planner's: on maps of at most `MAX_VISIBILITY_POINTS` (10 000) corner points, as all of
/// these have, a plan also searches the tangent visibility graph of the corner points, and
/// that choice of corridor does not change with the clearance as the any-angle searches' can
/// (they alone grew by up to 0.3 % on the 100-obstacle field of seed 5, and by up to 0.23 % on
/// 600- and 1000-obstacle fields while the search stopped at 2500 points).
#[test]
fn the_length_does_not_grow_as_the_clearance_shrinks() {
    for case in cases() {
        let mut longer: Option<f64> = None;
        let mut worst: f64 = 0.0;
        // From the largest clearance down.
        let plans: Vec<(f64, usize)> = (0..12)
            .map(|k| 0.2 + 0.1 * k as f64)
            .map_while(|c| {
                let cfg = RoadmapConfig { clearance: c, ..RoadmapConfig::default() };
                let roadmap = Roadmap::build(&case.map, &cfg).unwrap();
                roadmap.plan(case.start, case.goal).ok().map(|p| (p.length_m, roadmap.stats().corners))
            })
            .collect();
        assert!(plans.len() >= 4, "{}: a path at 0.2 to 0.5 m at least", case.name);
        let corners = plans.iter().map(|p| p.1).max().unwrap_or(0);
        assert!(corners <= 10_000, "{}: {corners} corner points, beyond the visibility search", case.name);
        let lengths: Vec<f64> = plans.iter().map(|p| p.0).collect();
        for &l in lengths.iter().rev() {
            if let Some(prev) = longer {
                worst = worst.max(l / prev - 1.0);
            }
            longer = Some(l);
        }
        eprintln!(
            "{:>24}: worst growth {worst:.2e} over {} clearances, {corners} corner points",
            case.name,
            lengths.len()
        );
        assert!(worst <= 1e-12, "{}: the length grew by {worst} as the clearance shrank: {lengths:?}", case.name);
    }
}

/// A site of three obstacles whose shortest path passes north of the disc at (22.5, 12.2): the
/// any-angle search went south of it (1.95 % longer); the visibility graph of the corner points
/// finds the north side.
#[test]
fn on_a_small_site_the_corridor_round_the_far_side_of_a_disc_is_found() {
    let hexagon = Obstacle::Polygon {
        vertices: [
            (10.678470285898113, 4.7198750628404165),
            (9.659848372523523, 4.778138010772512),
            (9.100080222827664, 3.925117030904653),
            (9.558933986506394, 3.013833103104698),
            (10.577555899880984, 2.9555701551726026),
            (11.137324049576844, 3.808591135040462),
        ]
        .map(|(x, y)| Vec2::new(x, y))
        .to_vec(),
    };
    let m = map(
        30.0,
        20.0,
        vec![
            Obstacle::Circle { center: Vec2::new(19.23867046165297, 3.9299778250948214), radius: 2.4903686607878193 },
            hexagon,
            Obstacle::Circle { center: Vec2::new(22.483129697334558, 12.179993948407798), radius: 2.36220669629829 },
        ],
    );
    let (c, start, goal) = (0.8689159894346603, Vec2::new(1.5, 4.778322109124016), Vec2::new(28.5, 14.91636913957809));
    let (r, best) = ratio(&m, c, start, goal).expect("a path");
    assert!((best - 29.6185).abs() < 1e-3, "the shortest is the north side: {best}");
    assert!(r < 1.005, "{r}");
}

/// Random small sites (3 to 30 discs and polygons in 30 m x 20 m, clearances 0.2 to 1.2 m, ends
/// on opposite sides): within 1 % of the shortest (measured on 127 such sites: median 1.00016,
/// worst 1.00127; before the visibility search, worst 1.0195).
#[test]
fn on_small_random_sites_the_planner_is_within_1_percent_of_the_shortest() {
    use rand::Rng;
    let mut rng = ChaCha8Rng::seed_from_u64(991);
    let mut ratios = Vec::new();
    for _ in 0..60 {
        let n = rng.random_range(3..30);
        let m = map(30.0, 20.0, discs_and_polygons(&mut rng, n, 0.4..2.5, |_| 3.0..27.0, 20.0, 7));
        let c = rng.random_range(0.2..1.2);
        let s = free_near(&m, Vec2::new(1.5, rng.random_range(2.0..18.0)), c);
        let g = free_near(&m, Vec2::new(28.5, rng.random_range(2.0..18.0)), c);
        if let Some((r, _)) = ratio(&m, c, s, g) {
            assert!(r >= 1.0 - 1e-9, "shorter than the shortest: {r}");
            ratios.push(r);
        }
    }
    assert!(ratios.len() >= 40, "most sites have a path: {}", ratios.len());
    let (median, worst) = median_and_worst(ratios);
    eprintln!("small random sites: median {median:.5}, worst {worst:.5}");
    assert!(worst <= 1.01, "worst {worst}");
}
