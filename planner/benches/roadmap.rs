//! Roadmap build and one query on random maps of 10, 100 and 1000 obstacles in 100 m x 100 m.

use criterion::{BenchmarkId, Criterion, criterion_main};
use formation_config::map::{Bounds, Map, Obstacle};
use formation_control::vec2::Vec2;
use formation_planner::{Roadmap, RoadmapConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

/// Side of the square site, m.
const SIDE: f64 = 100.0;

/// `n` obstacles, half discs and half convex polygons (3 to 8 vertices), placed uniformly (they
/// may overlap), from a fixed seed. Radii are uniform in `[r/5, r]` with `r = min(2.5, 30/sqrt(n))`
/// m, so that 1000 obstacles still leave passages at the default clearance.
fn random_map(n: usize, seed: u64) -> Map {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut obstacles = Vec::with_capacity(n);
    let r_max = (30.0 / (n as f64).sqrt()).min(2.5);
    for i in 0..n {
        let r = rng.random_range(r_max / 5.0..r_max);
        let c = Vec2::new(rng.random_range(r..SIDE - r), rng.random_range(r..SIDE - r));
        if i % 2 == 0 {
            obstacles.push(Obstacle::Circle { center: c, radius: r });
        } else {
            let k = rng.random_range(3..=8);
            let phase = rng.random_range(0.0..std::f64::consts::TAU);
            let vertices = (0..k)
                .map(|j| {
                    let a = phase + std::f64::consts::TAU * j as f64 / k as f64;
                    c + Vec2::new(a.cos(), a.sin()) * r
                })
                .collect();
            obstacles.push(Obstacle::Polygon { vertices });
        }
    }
    Map { bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(SIDE, SIDE) }, obstacles }
}

/// A start and a goal with clearance, far apart across the map.
fn query(roadmap: &Roadmap) -> (Vec2, Vec2) {
    let c = roadmap.config().clearance;
    let free = |mut p: Vec2, step: Vec2| {
        while roadmap.clearance_at(p) < c {
            p += step;
        }
        p
    };
    (free(Vec2::new(3.0, 3.0), Vec2::new(0.25, 0.25)), free(Vec2::new(SIDE - 3.0, SIDE - 3.0), Vec2::new(-0.25, -0.25)))
}

fn bench(c: &mut Criterion) {
    let cfg = RoadmapConfig::default();
    let mut build = c.benchmark_group("build");
    for n in [10, 100, 1000] {
        let map = random_map(n, 42);
        build.bench_with_input(BenchmarkId::from_parameter(n), &map, |b, map| {
            b.iter(|| Roadmap::build(black_box(map), &cfg).unwrap())
        });
    }
    build.finish();
    let mut plan = c.benchmark_group("query");
    for n in [10, 100, 1000] {
        let roadmap = Roadmap::build(&random_map(n, 42), &cfg).unwrap();
        let (s, g) = query(&roadmap);
        let p = roadmap.plan(s, g).unwrap();
        eprintln!(
            "{n} obstacles: {:?}; query {s:?} -> {g:?}: {} sub-goals, {:.1} m",
            roadmap.stats(),
            p.subgoals.len(),
            p.length_m
        );
        plan.bench_with_input(BenchmarkId::from_parameter(n), &roadmap, |b, roadmap| {
            b.iter(|| roadmap.plan(black_box(s), black_box(g)).unwrap())
        });
    }
    plan.finish();
    let mut both = c.benchmark_group("build_and_query");
    let map = random_map(100, 42);
    let (s, g) = query(&Roadmap::build(&map, &cfg).unwrap());
    both.bench_function("100", |b| b.iter(|| Roadmap::build(black_box(&map), &cfg).unwrap().plan(s, g).unwrap()));
    both.finish();
}

/// The group, in a private module (criterion's generated function has no doc comment).
mod group {
    criterion::criterion_group!(benches, super::bench);
}

criterion_main!(group::benches);
