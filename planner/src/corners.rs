//! Corner points: where a shortest path may bend, as extra nodes of the any-angle search.
//!
//! A shortest path that keeps the clearance `c` bends only on the obstacles grown by `c`: on the
//! arc of radius `c` round a convex vertex of a polygon, or on a disc grown to `r + c`. The
//! roadmap's nodes lie midway between obstacles, so an any-angle search whose turns are limited
//! to them reads a corridor that passes close by a vertex as longer than it is, and may choose
//! the wrong side of an obstacle. The corner points are the vertices of polygons circumscribed
//! about those arcs and discs (pieces of at most [`MAX_PIECE`]): every turn of a shortest path
//! has one within a few per cent of the arc's radius, and a path through them is longer than the
//! arcs by `2 r tan(d/2) - r d` per piece of angle `d` at most.
//!
//! They are search nodes only: which of them a path may use is decided by the search's line of
//! sight checks at the clearance, so a corner point adds no edge that is not checked.

use crate::grid::Grid;
use crate::index::ObstacleIndex;
use formation_config::map::{Map, Obstacle};
use formation_control::vec2::Vec2;
use std::f64::consts::{PI, TAU};

/// Largest angle of the arc one corner point stands for, rad.
const MAX_PIECE: f64 = PI / 3.0;

/// Corner points of a disc (pieces of 45 degrees).
const DISC_POINTS: usize = 8;

/// Roadmap nodes each corner point is linked to, at most (its nearest).
const NODE_LINKS: usize = 6;

/// Rings of cells searched for a corner point's nodes, at most (with about one node per cell):
/// a point with none so near is in a pocket that no roadmap edge enters, and stays unlinked.
const MAX_RING: usize = 4;

/// How far beyond the clearance the corner points stand, relative (and at least
/// [`MIN_STANDOFF`]), so that the lines of sight through them are not decided by rounding.
const STANDOFF: f64 = 1e-6;

/// Smallest standoff, m.
const MIN_STANDOFF: f64 = 1e-7;

/// The cone of directions from a corner point that run into the disc it was placed round: the
/// point lies outside the disc (of radius `c` round a polygon's vertex, or the grown disc), on
/// the two tangents to it at the ends of its piece of arc, and every ray from the point strictly
/// between those tangents enters the disc.
///
/// A shortest path among obstacles made of such pieces bends at a corner point only along a line
/// that supports the cone there (the cone lies on one side of it): the tangent-graph condition.
/// The segments along the circumscribed polygon, from one corner point to the next of its arc,
/// run along the tangents themselves and support both cones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Wedge {
    /// Unit direction along the tangent at the piece's first end (toward its touching point).
    first: Vec2,
    /// Unit direction along the tangent at the piece's last end (toward its touching point).
    last: Vec2,
}

/// Relative slack of [`Wedge::supports`]: a line along a tangent itself, as from one corner
/// point to the next of its arc, reads as supporting whatever the rounding of its direction.
const SUPPORT_SLACK: f64 = 1e-9;

impl Wedge {
    /// The cone of the piece of arc from direction `e1` to direction `e2` (unit vectors from the
    /// centre, `e2` counter-clockwise of `e1` by less than pi).
    fn between(e1: Vec2, e2: Vec2) -> Wedge {
        Wedge { first: Vec2::new(e1.y, -e1.x), last: Vec2::new(-e2.y, e2.x) }
    }

    /// True when the line through the corner point with direction `w` supports the cone: both of
    /// its tangents lie on one side of the line (or on it, within [`SUPPORT_SLACK`]).
    #[inline]
    pub(crate) fn supports(&self, w: Vec2) -> bool {
        let (a, b) = (w.x * self.first.y - w.y * self.first.x, w.x * self.last.y - w.y * self.last.x);
        let slack = SUPPORT_SLACK * (w.x.abs() + w.y.abs());
        (a >= -slack && b >= -slack) || (a <= slack && b <= slack)
    }
}

/// The corner points of a map and their links, built with the roadmap.
#[derive(Debug, Clone, Default)]
pub(crate) struct Corners {
    /// The points, each with at least the clearance.
    pub points: Vec<Vec2>,
    /// The cone of each point (same order as `points`).
    pub wedges: Vec<Wedge>,
    /// `links[links_start[k]..links_start[k + 1]]`: the roadmap nodes near point `k`, and its
    /// neighbours on the same arc (as corner ids: node count plus the point's index).
    links_start: Vec<u32>,
    links: Vec<u32>,
    /// `of_node[of_node_start[n]..of_node_start[n + 1]]`: the corner ids linked to node `n`.
    of_node_start: Vec<u32>,
    of_node: Vec<u32>,
}

/// `+1` when `vertices` run counter-clockwise, `-1` otherwise (by the signed area).
fn orientation(vertices: &[Vec2]) -> f64 {
    let n = vertices.len();
    let area2: f64 = (0..n)
        .map(|i| {
            let (a, b) = (vertices[i], vertices[(i + 1) % n]);
            a.x * b.y - a.y * b.x
        })
        .sum();
    if area2 >= 0.0 { 1.0 } else { -1.0 }
}

/// The unit vector at angle `a`.
fn unit(a: f64) -> Vec2 {
    Vec2::new(a.cos(), a.sin())
}

/// Corner points with their cones, in the order they were placed.
#[derive(Debug, Default)]
struct Placed {
    points: Vec<Vec2>,
    wedges: Vec<Wedge>,
}

/// Pushes the vertices of the polygon circumscribed about the arc of radius `r` round `center`
/// from angle `from` through `sweep` (> 0), in `pieces` equal pieces, standing off by
/// `standoff`, with their cones. The directions of the pieces' ends and middles are rotated on
/// from the first (two sines and cosines per arc rather than per point; a rounding error of a
/// few 1e-16 per piece).
fn arc_points(out: &mut Placed, center: Vec2, r: f64, from: f64, sweep: f64, pieces: usize, standoff: f64) {
    let d = sweep / pieces as f64;
    let radius = (r + standoff) / (0.5 * d).cos();
    let half = unit(0.5 * d);
    let rotate = |v: Vec2| Vec2::new(v.x * half.x - v.y * half.y, v.x * half.y + v.y * half.x);
    // The direction of the current piece's first end.
    let mut end = unit(from);
    for _ in 0..pieces {
        let middle = rotate(end);
        let next = rotate(middle);
        out.points.push(center + middle * radius);
        out.wedges.push(Wedge::between(end, next));
        end = next;
    }
}

/// Every corner point of `map` at clearance `c`, with the runs of points that follow one arc (so
/// that consecutive points of a run are neighbours), the last run closed (a disc) or not.
fn points(map: &Map, c: f64) -> (Placed, Vec<(usize, usize, bool)>) {
    let standoff = (c * STANDOFF).max(MIN_STANDOFF);
    let mut out = Placed::default();
    let mut runs = Vec::new();
    for o in &map.obstacles {
        match o {
            Obstacle::Circle { center, radius } => {
                let start = out.points.len();
                arc_points(&mut out, *center, radius + c, 0.0, TAU, DISC_POINTS, standoff);
                runs.push((start, out.points.len(), true));
            }
            Obstacle::Polygon { vertices } => {
                let s = orientation(vertices);
                let n = vertices.len();
                let start = out.points.len();
                for i in 0..n {
                    let (prev, v, next) = (vertices[(i + n - 1) % n], vertices[i], vertices[(i + 1) % n]);
                    let (d1, d2) = (v - prev, next - v);
                    // Convex where the boundary turns the polygon's own way.
                    let turn = s * (d1.x * d2.y - d1.y * d2.x);
                    if turn <= 0.0 || d1.norm_squared() == 0.0 || d2.norm_squared() == 0.0 {
                        continue;
                    }
                    // The outward normal of an edge of direction d is (d.y, -d.x) times s.
                    let from = (s * -d1.x).atan2(s * d1.y);
                    let to = (s * -d2.x).atan2(s * d2.y);
                    let mut sweep = s * (to - from);
                    sweep = sweep.rem_euclid(TAU);
                    if sweep <= 0.0 || sweep >= PI {
                        continue;
                    }
                    let pieces = (sweep / MAX_PIECE).ceil().max(1.0) as usize;
                    let first = if s > 0.0 { from } else { from - sweep };
                    arc_points(&mut out, v, c, first, sweep, pieces, standoff);
                }
                runs.push((start, out.points.len(), true));
            }
        }
    }
    (out, runs)
}

impl Corners {
    /// The corner points of `map` at clearance `c` that keep it (the others lie in another
    /// obstacle or outside the bounds), each linked to its [`NODE_LINKS`] nearest roadmap
    /// `nodes` and to its neighbours on its arc.
    pub(crate) fn build(map: &Map, index: &ObstacleIndex, c: f64, nodes: &[Vec2]) -> Corners {
        let (all, runs) = points(map, c);
        let n_nodes = nodes.len() as u32;
        // Kept points get consecutive ids.
        let mut id = vec![u32::MAX; all.points.len()];
        let (mut points, mut wedges) = (Vec::new(), Vec::new());
        for (k, (p, w)) in all.points.iter().zip(&all.wedges).enumerate() {
            if index.segment_is_clear(*p, *p, c) {
                id[k] = points.len() as u32;
                points.push(*p);
                wedges.push(*w);
            }
        }
        // (corner index, linked id) and (node, corner id) pairs, then one array each.
        let mut links = Vec::with_capacity(points.len() * (NODE_LINKS + 2));
        for &(start, end, closed) in &runs {
            let len = end - start;
            for k in start..end {
                let next = if k + 1 < end {
                    k + 1
                } else if closed && len > 2 {
                    start
                } else {
                    continue;
                };
                let (a, b) = (id[k], id[next]);
                if a != u32::MAX && b != u32::MAX && a != b {
                    links.push((a, n_nodes + b));
                    links.push((b, n_nodes + a));
                }
            }
        }
        let mut of_node = Vec::with_capacity(points.len() * NODE_LINKS);
        if !nodes.is_empty() {
            // About one node per cell: the first two rings hold the nearest few.
            let size = map.bounds.size();
            let cell = (size.x * size.y / nodes.len() as f64).sqrt();
            let boxes: Vec<(Vec2, Vec2)> = nodes.iter().map(|p| (*p, *p)).collect();
            let node_grid = Grid::build(map.bounds.min, map.bounds.max, cell, &boxes);
            // The nodes in the grid's order: a cell's nodes are read in one run.
            let in_cells: Vec<(Vec2, u32)> = node_grid.all_items().iter().map(|&n| (nodes[n as usize], n)).collect();
            for (k, p) in points.iter().enumerate() {
                for m in nearest_nodes(*p, &in_cells, &node_grid) {
                    links.push((k as u32, m));
                    of_node.push((m, n_nodes + k as u32));
                }
            }
        }
        let (links_start, links) = compress(points.len(), &links);
        let (of_node_start, of_node) = compress(nodes.len(), &of_node);
        Corners { points, wedges, links_start, links, of_node_start, of_node }
    }

    /// The ids linked to corner `k` (its index among the points).
    #[inline]
    pub(crate) fn links(&self, k: usize) -> &[u32] {
        &self.links[self.links_start[k] as usize..self.links_start[k + 1] as usize]
    }

    /// The corner ids linked to roadmap node `n`.
    #[inline]
    pub(crate) fn of_node(&self, n: usize) -> &[u32] {
        if n + 1 >= self.of_node_start.len() {
            return &[];
        }
        &self.of_node[self.of_node_start[n] as usize..self.of_node_start[n + 1] as usize]
    }
}

/// `(from, to)` pairs with `from < n` as one array of the `to`s ordered by `from` and the
/// start offset of each `from` (a counting sort).
fn compress(n: usize, pairs: &[(u32, u32)]) -> (Vec<u32>, Vec<u32>) {
    let mut start = vec![0u32; n + 1];
    for &(from, _) in pairs {
        start[from as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut flat = vec![0u32; pairs.len()];
    for &(from, to) in pairs {
        flat[fill[from as usize] as usize] = to;
        fill[from as usize] += 1;
    }
    (start, flat)
}

/// The [`NODE_LINKS`] roadmap nodes nearest to `p` among those of the first rings of cells round
/// its own that hold as many (fewer when the roadmap has fewer). Nearer ones may lie just across
/// a ring's border: the links need only be near, for the search to find the corner.
fn nearest_nodes(p: Vec2, in_cells: &[(Vec2, u32)], grid: &Grid) -> impl Iterator<Item = u32> {
    let (cx, cy) = grid.cell_of(p);
    let (nx, ny) = grid.dims();
    let max_ring = cx.max(nx - 1 - cx).max(cy).max(ny - 1 - cy).min(MAX_RING);
    // The nearest so far, nearest first.
    let mut best = [(f64::INFINITY, u32::MAX); NODE_LINKS];
    // Offers one cell's nodes; returns how many.
    let mut offer = |ix: usize, iy: usize| {
        let cell = &in_cells[grid.cell_span(ix, iy)];
        for &(q, n) in cell {
            let mut item = ((q - p).norm_squared(), n);
            if item.0 >= best[NODE_LINKS - 1].0 {
                continue;
            }
            for slot in &mut best {
                if item.0 < slot.0 {
                    std::mem::swap(slot, &mut item);
                }
            }
        }
        cell.len()
    };
    let mut count = 0;
    for ring in 0..=max_ring {
        let (y0, y1) = (cy.saturating_sub(ring), (cy + ring).min(ny - 1));
        let (x0, x1) = (cx.saturating_sub(ring), (cx + ring).min(nx - 1));
        for iy in y0..=y1 {
            if iy.abs_diff(cy) == ring {
                // The ring's top or bottom row.
                count += (x0..=x1).map(|ix| offer(ix, iy)).sum::<usize>();
            } else {
                // Its two sides.
                if cx >= ring {
                    count += offer(cx - ring, iy);
                }
                if ring > 0 && cx + ring < nx {
                    count += offer(cx + ring, iy);
                }
            }
        }
        if count >= NODE_LINKS {
            break;
        }
    }
    best.into_iter().filter(|b| b.1 != u32::MAX).map(|b| b.1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use formation_config::map::Bounds;

    fn map(obstacles: Vec<Obstacle>) -> Map {
        Map { bounds: Bounds { min: Vec2::new(0.0, 0.0), max: Vec2::new(20.0, 20.0) }, obstacles }
    }

    #[test]
    fn a_square_has_two_points_per_corner_on_the_arcs_circumscribed_polygon() {
        for vertices in [
            vec![Vec2::new(5.0, 5.0), Vec2::new(7.0, 5.0), Vec2::new(7.0, 7.0), Vec2::new(5.0, 7.0)],
            vec![Vec2::new(5.0, 5.0), Vec2::new(5.0, 7.0), Vec2::new(7.0, 7.0), Vec2::new(7.0, 5.0)],
        ] {
            let (placed, runs) = points(&map(vec![Obstacle::Polygon { vertices: vertices.clone() }]), 0.5);
            let pts = placed.points;
            assert_eq!(pts.len(), 8, "{pts:?}");
            assert_eq!(runs, vec![(0, 8, true)]);
            let radius = 0.5 / (PI / 8.0).cos();
            for p in &pts {
                // Each point lies outside the square's corner region, on the circumscribed arc.
                let v = vertices.iter().min_by(|a, b| (**a - *p).norm().total_cmp(&(**b - *p).norm())).unwrap();
                assert!(((*p - *v).norm() - radius).abs() < 1e-5, "{p:?} from {v:?}");
                let outside = p.x < 5.0 || p.x > 7.0 || p.y < 5.0 || p.y > 7.0;
                let diagonal = (p.x < 5.0 || p.x > 7.0) && (p.y < 5.0 || p.y > 7.0);
                assert!(outside && diagonal, "{p:?} is beyond both edges of its corner");
            }
        }
    }

    /// Distance from `center` to the line through `p` along `w`.
    fn line_distance(center: Vec2, p: Vec2, w: Vec2) -> f64 {
        let d = center - p;
        (d.x * w.y - d.y * w.x).abs() / w.norm()
    }

    #[test]
    fn a_line_supports_a_points_cone_exactly_when_it_misses_the_disc_it_stands_round() {
        // A disc and a triangle's sharp vertex (one piece of arc) and a square's (two pieces).
        let disc = Obstacle::Circle { center: Vec2::new(10.0, 10.0), radius: 1.0 };
        let triangle = vec![Vec2::new(2.0, 2.0), Vec2::new(8.0, 3.0), Vec2::new(2.5, 4.0)];
        let square = vec![Vec2::new(12.0, 2.0), Vec2::new(15.0, 2.0), Vec2::new(15.0, 5.0), Vec2::new(12.0, 5.0)];
        let c = 0.5;
        let m = map(vec![
            disc,
            Obstacle::Polygon { vertices: triangle.clone() },
            Obstacle::Polygon { vertices: square.clone() },
        ]);
        let (placed, runs) = points(&m, c);
        let standoff = (c * STANDOFF).max(MIN_STANDOFF);
        // The disc each point stands round: its own for the disc's points, its vertex's for the
        // polygons' (the one it is nearest).
        let round = |k: usize, p: Vec2| -> (Vec2, f64) {
            if k < runs[0].1 {
                (Vec2::new(10.0, 10.0), 1.0 + c + standoff)
            } else {
                let v =
                    triangle.iter().chain(&square).copied().min_by(|a, b| (*a - p).norm().total_cmp(&(*b - p).norm()));
                (v.unwrap(), c + standoff)
            }
        };
        let mut counts = [0usize; 2];
        for (k, (p, wedge)) in placed.points.iter().zip(&placed.wedges).enumerate() {
            let (center, r) = round(k, *p);
            for j in 0..720 {
                let a = j as f64 * PI / 360.0 + 1e-3;
                let w = unit(a) * (0.5 + j as f64 * 0.01);
                let gap = line_distance(center, *p, w) - r;
                if gap.abs() < 1e-7 {
                    continue;
                }
                assert_eq!(wedge.supports(w), gap > 0.0, "point {k} at {p:?}, direction {a}: gap {gap}");
                counts[wedge.supports(w) as usize] += 1;
            }
        }
        assert!(counts[0] > 0 && counts[1] > 0, "{counts:?}");
        // The segments from one point to the next of its run follow the circumscribed polygon:
        // tangent at both ends, in both directions, despite rounding.
        for &(start, end, _) in &runs {
            for k in start..end {
                let next = if k + 1 < end { k + 1 } else { start };
                let w = placed.points[next] - placed.points[k];
                assert!(placed.wedges[k].supports(w) && placed.wedges[next].supports(-w), "{k} -> {next}");
            }
        }
    }

    #[test]
    fn a_disc_has_eight_points_and_a_concave_vertex_none() {
        let disc = Obstacle::Circle { center: Vec2::new(10.0, 10.0), radius: 1.0 };
        let pts = points(&map(vec![disc]), 0.5).0.points;
        assert_eq!(pts.len(), DISC_POINTS);
        let r = 1.5 / (PI / 8.0).cos();
        assert!(pts.iter().all(|p| ((*p - Vec2::new(10.0, 10.0)).norm() - r).abs() < 1e-5));
        // An L: five convex corners of 90 degrees, two points each (pieces of at most 60), and
        // one concave.
        let l = vec![
            Vec2::new(2.0, 2.0),
            Vec2::new(8.0, 2.0),
            Vec2::new(8.0, 4.0),
            Vec2::new(4.0, 4.0),
            Vec2::new(4.0, 8.0),
            Vec2::new(2.0, 8.0),
        ];
        let pts = points(&map(vec![Obstacle::Polygon { vertices: l }]), 0.5).0.points;
        assert_eq!(pts.len(), 10);
        assert!(pts.iter().all(|p| (*p - Vec2::new(4.0, 4.0)).norm() > 0.5), "nothing at the concave vertex");
    }
}
