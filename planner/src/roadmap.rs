//! The roadmap: the generalized Voronoi edges that admit the required clearance, as a weighted
//! graph with a spatial index of its nodes. Built once per map; queries only read it.

use crate::config::RoadmapConfig;
use crate::corners::Corners;
use crate::error::PlanError;
use crate::grid::Grid;
use crate::index::ObstacleIndex;
use crate::{sampling, voronoi};
use formation_config::map::{Bounds, Map, Obstacle};
use formation_control::vec2::Vec2;
use std::path::Path;

/// Most boundary samples a roadmap may use (about 100 bytes each while building).
pub const MAX_SITES: usize = 2_000_000;

/// Micrometres per metre: search costs are integers.
pub(crate) const COST_SCALE: f64 = 1e6;

/// Clearance below which the clearance weight stops growing, m.
const MIN_WEIGHTED_CLEARANCE: f64 = 1e-3;

/// One roadmap edge.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Edge {
    a: u32,
    b: u32,
    clearance: f64,
}

/// Size of a built roadmap, for logs and benchmarks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RoadmapStats {
    /// Boundary samples (Voronoi sites).
    pub sites: usize,
    /// Delaunay triangles of the samples.
    pub triangles: usize,
    /// Roadmap nodes (Voronoi vertices on a kept edge).
    pub nodes: usize,
    /// Roadmap edges (Voronoi edges that admit the clearance).
    pub edges: usize,
    /// Corner points round the obstacles that keep the clearance (nodes of the any-angle
    /// search only).
    pub corners: usize,
}

/// The roadmap of one map at one clearance: built once ([`Roadmap::build`]), queried many times
/// ([`Roadmap::plan`]). It is immutable, so it can be shared between threads.
#[derive(Clone)]
pub struct Roadmap {
    pub(crate) cfg: RoadmapConfig,
    pub(crate) index: ObstacleIndex,
    pub(crate) nodes: Vec<Vec2>,
    edges: Vec<Edge>,
    /// `adj[adj_start[n]..adj_start[n + 1]]` are the neighbours of node `n` and the edge costs.
    adj_start: Vec<u32>,
    adj: Vec<(u32, u64)>,
    pub(crate) node_grid: Grid,
    /// Where shortest paths bend: extra nodes of the any-angle search.
    pub(crate) corners: Corners,
    stats: RoadmapStats,
}

impl std::fmt::Debug for Roadmap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Roadmap").field("config", &self.cfg).field("stats", &self.stats).finish_non_exhaustive()
    }
}

/// Rejects a map with non-finite numbers or degenerate obstacles (a validated map never has any).
fn check_map(map: &Map) -> Result<(), PlanError> {
    let finite = |v: &Vec2| v.x.is_finite() && v.y.is_finite();
    let Bounds { min, max } = map.bounds;
    if !(finite(&min) && finite(&max) && max.x > min.x && max.y > min.y) {
        return Err(PlanError::InvalidMap(format!(
            "bounds [{}, {}] x [{}, {}] must be finite with max above min",
            min.x, max.x, min.y, max.y
        )));
    }
    for (i, o) in map.obstacles.iter().enumerate() {
        let ok = match o {
            Obstacle::Circle { center, radius } => finite(center) && radius.is_finite() && *radius > 0.0,
            Obstacle::Polygon { vertices } => vertices.len() >= 3 && vertices.iter().all(finite),
        };
        if !ok {
            return Err(PlanError::InvalidMap(format!("obstacle {i} is degenerate or not finite: {o:?}")));
        }
    }
    Ok(())
}

impl Roadmap {
    /// Builds the roadmap of `map` for the clearance and sampling of `cfg`.
    ///
    /// Fails with [`PlanError::InvalidConfig`] for unusable settings (including a sample spacing
    /// that would need more than [`MAX_SITES`] samples) and [`PlanError::InvalidMap`] for a map
    /// with non-finite numbers or degenerate obstacles.
    pub fn build(map: &Map, cfg: &RoadmapConfig) -> Result<Roadmap, PlanError> {
        cfg.validate()?;
        check_map(map)?;
        let h = cfg.sample_spacing;
        let wanted = sampling::count(map, h);
        if wanted > MAX_SITES as f64 {
            return Err(PlanError::InvalidConfig(format!(
                "sample_spacing {h} m needs about {wanted:.0} boundary samples on this map, more than {MAX_SITES}"
            )));
        }
        let index = ObstacleIndex::new(map);
        let (sites, boundaries) = sampling::sample(map, &index, h);
        let n_sites = sites.len();
        let diagram = voronoi::diagram(sites, &boundaries, &index, cfg.clearance, h)?;
        let n = diagram.nodes.len();
        let edges: Vec<Edge> = diagram.edges.iter().map(|&(a, b, clearance)| Edge { a, b, clearance }).collect();
        let mut adj_start = vec![0u32; n + 1];
        for e in &edges {
            adj_start[e.a as usize + 1] += 1;
            adj_start[e.b as usize + 1] += 1;
        }
        for i in 0..n {
            adj_start[i + 1] += adj_start[i];
        }
        let mut fill = adj_start.clone();
        let mut adj = vec![(0u32, 0u64); 2 * edges.len()];
        for e in &edges {
            let (pa, pb) = (diagram.nodes[e.a as usize], diagram.nodes[e.b as usize]);
            let cost = edge_cost((pb - pa).norm(), e.clearance, cfg.clearance_weight);
            adj[fill[e.a as usize] as usize] = (e.b, cost);
            fill[e.a as usize] += 1;
            adj[fill[e.b as usize] as usize] = (e.a, cost);
            fill[e.b as usize] += 1;
        }
        let size = map.bounds.size();
        let cell = (size.x * size.y / n.max(1) as f64).sqrt() * 2.0;
        let boxes: Vec<(Vec2, Vec2)> = diagram.nodes.iter().map(|p| (*p, *p)).collect();
        let node_grid = Grid::build(map.bounds.min, map.bounds.max, cell, &boxes);
        let corners = Corners::build(map, &index, cfg.clearance, &diagram.nodes);
        let stats = RoadmapStats {
            sites: n_sites,
            triangles: diagram.triangles,
            nodes: n,
            edges: edges.len(),
            corners: corners.points.len(),
        };
        Ok(Roadmap { cfg: *cfg, index, nodes: diagram.nodes, edges, adj_start, adj, node_grid, corners, stats })
    }

    /// Loads a map file (see [`formation_config::load_map_file`]) and builds its roadmap; a file
    /// that cannot be read or is not a valid map gives [`PlanError::MapFile`].
    pub fn from_map_file(path: &Path, cfg: &RoadmapConfig) -> Result<Roadmap, PlanError> {
        let map = formation_config::load_map_file(path)?;
        Roadmap::build(&map, cfg)
    }

    /// The settings the roadmap was built with.
    pub fn config(&self) -> &RoadmapConfig {
        &self.cfg
    }

    /// The map bounds.
    pub fn bounds(&self) -> &Bounds {
        self.index.bounds()
    }

    /// Number of nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.edges.len()
    }

    /// Sizes of the construction.
    pub fn stats(&self) -> RoadmapStats {
        self.stats
    }

    /// Every edge as its two end points and its exact clearance (m), for drawing.
    pub fn edges(&self) -> impl Iterator<Item = (Vec2, Vec2, f64)> + '_ {
        self.edges.iter().map(|e| (self.nodes[e.a as usize], self.nodes[e.b as usize], e.clearance))
    }

    /// Signed clearance of a point: its distance to the nearest obstacle or bounds' side, m,
    /// negative inside an obstacle or outside the bounds.
    pub fn clearance_at(&self, p: Vec2) -> f64 {
        self.index.point_clearance(p)
    }

    /// Exact clearance of the segment `a-b`: its smallest distance to the obstacles and the
    /// bounds' sides, m (0 when it touches or crosses an obstacle, negative outside the bounds).
    pub fn segment_clearance(&self, a: Vec2, b: Vec2) -> f64 {
        self.index.segment_clearance(a, b)
    }

    /// True when the segment `a-b` keeps the roadmap's required clearance.
    pub fn segment_is_clear(&self, a: Vec2, b: Vec2) -> bool {
        self.index.segment_is_clear(a, b, self.cfg.clearance)
    }

    /// Neighbours of node `n` with the edge costs.
    #[inline]
    pub(crate) fn neighbours(&self, n: u32) -> &[(u32, u64)] {
        let n = n as usize;
        &self.adj[self.adj_start[n] as usize..self.adj_start[n + 1] as usize]
    }

    /// Search cost of a segment between two free points (its clearance computed only when weighted).
    pub(crate) fn segment_cost(&self, a: Vec2, b: Vec2) -> u64 {
        let clearance =
            if self.cfg.clearance_weight > 0.0 { self.index.segment_clearance(a, b) } else { f64::INFINITY };
        edge_cost((b - a).norm(), clearance, self.cfg.clearance_weight)
    }
}

/// Search cost of a segment of `length` and `clearance`, µm (never below the length).
///
/// Capped at [`MAX_EDGE_COST`] (over a million kilometres), so that no sum along a path (at most
/// `2^23` edges, as a roadmap has fewer than `2^22` nodes) can overflow.
pub(crate) fn edge_cost(length: f64, clearance: f64, weight: f64) -> u64 {
    let factor = if weight > 0.0 { 1.0 + weight / clearance.max(MIN_WEIGHTED_CLEARANCE) } else { 1.0 };
    ((length * COST_SCALE * factor).ceil() as u64).min(MAX_EDGE_COST)
}

/// Largest cost of one edge, µm.
pub(crate) const MAX_EDGE_COST: u64 = 1 << 40;

/// Largest value of the A* heuristic, µm (a path costs at most `2^63`; adding this cannot wrap).
pub(crate) const MAX_HEURISTIC: u64 = 1 << 62;
