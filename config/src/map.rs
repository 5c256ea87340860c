//! The map: rectangular bounds and static obstacles (circles and simple polygons), in metres, ENU.

use formation_control::vec2::{Vec2, cross};

/// Axis-aligned bounds of the site.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// South-west corner, m.
    pub min: Vec2,
    /// North-east corner, m.
    pub max: Vec2,
}

impl Bounds {
    /// True when `p` lies inside the bounds (boundary included).
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// Distance from `p` (inside) to the nearest side; negative outside.
    pub fn inner_distance(&self, p: Vec2) -> f64 {
        (p.x - self.min.x).min(self.max.x - p.x).min(p.y - self.min.y).min(self.max.y - p.y)
    }

    /// Width and height, m.
    pub fn size(&self) -> Vec2 {
        self.max - self.min
    }
}

/// A static obstacle.
#[derive(Debug, Clone, PartialEq)]
pub enum Obstacle {
    /// A disc.
    Circle {
        /// Centre, m.
        center: Vec2,
        /// Radius, m.
        radius: f64,
    },
    /// A simple polygon (no self-intersection), vertices in either orientation.
    Polygon {
        /// Vertices, m; the last connects back to the first.
        vertices: Vec<Vec2>,
    },
}

impl Obstacle {
    /// True when `p` is inside (or on) the obstacle.
    pub fn contains(&self, p: Vec2) -> bool {
        match self {
            Obstacle::Circle { center, radius } => (p - center).norm() <= *radius,
            Obstacle::Polygon { vertices } => point_in_polygon(p, vertices),
        }
    }

    /// Axis-aligned box of the obstacle: (min, max).
    pub fn aabb(&self) -> (Vec2, Vec2) {
        match self {
            Obstacle::Circle { center, radius } => (center - Vec2::repeat(*radius), center + Vec2::repeat(*radius)),
            Obstacle::Polygon { vertices } => {
                let mut lo = Vec2::repeat(f64::INFINITY);
                let mut hi = Vec2::repeat(f64::NEG_INFINITY);
                for v in vertices {
                    lo = lo.inf(v);
                    hi = hi.sup(v);
                }
                (lo, hi)
            }
        }
    }
}

/// The site: bounds and obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    /// Bounds of the site.
    pub bounds: Bounds,
    /// Static obstacles; the index is the obstacle's id.
    pub obstacles: Vec<Obstacle>,
}

impl Map {
    /// True when `p` is inside some obstacle.
    pub fn in_obstacle(&self, p: Vec2) -> bool {
        self.obstacles.iter().any(|o| o.contains(p))
    }
}

/// Crossing-number test; points on the boundary may go either way.
pub fn point_in_polygon(p: Vec2, vertices: &[Vec2]) -> bool {
    let mut inside = false;
    let n = vertices.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (vertices[i], vertices[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// True when the closed segments `a1-a2` and `b1-b2` intersect.
pub fn segments_intersect(a1: Vec2, a2: Vec2, b1: Vec2, b2: Vec2) -> bool {
    let d1 = cross(&(a2 - a1), &(b1 - a1));
    let d2 = cross(&(a2 - a1), &(b2 - a1));
    let d3 = cross(&(b2 - b1), &(a1 - b1));
    let d4 = cross(&(b2 - b1), &(a2 - b1));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    let on = |p: Vec2, q: Vec2, r: Vec2| {
        r.x >= p.x.min(q.x) && r.x <= p.x.max(q.x) && r.y >= p.y.min(q.y) && r.y <= p.y.max(q.y)
    };
    (d1 == 0.0 && on(a1, a2, b1))
        || (d2 == 0.0 && on(a1, a2, b2))
        || (d3 == 0.0 && on(b1, b2, a1))
        || (d4 == 0.0 && on(b1, b2, a2))
}

/// The first pair of non-adjacent edges that intersect, if the polygon is not simple.
pub fn self_intersection(vertices: &[Vec2]) -> Option<(usize, usize)> {
    let n = vertices.len();
    for i in 0..n {
        for j in i + 1..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            if adjacent {
                continue;
            }
            let (a1, a2) = (vertices[i], vertices[(i + 1) % n]);
            let (b1, b2) = (vertices[j], vertices[(j + 1) % n]);
            if segments_intersect(a1, a2, b1, b2) {
                return Some((i, j));
            }
        }
    }
    None
}

/// Twice the signed area (positive counter-clockwise).
pub fn signed_area2(vertices: &[Vec2]) -> f64 {
    let n = vertices.len();
    (0..n).map(|i| cross(&vertices[i], &vertices[(i + 1) % n])).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Vec2> {
        vec![Vec2::new(0.0, 0.0), Vec2::new(2.0, 0.0), Vec2::new(2.0, 2.0), Vec2::new(0.0, 2.0)]
    }

    #[test]
    fn polygon_contains() {
        assert!(point_in_polygon(Vec2::new(1.0, 1.0), &square()));
        assert!(!point_in_polygon(Vec2::new(3.0, 1.0), &square()));
    }

    #[test]
    fn bowtie_self_intersects() {
        let bowtie = vec![Vec2::new(0.0, 0.0), Vec2::new(2.0, 2.0), Vec2::new(2.0, 0.0), Vec2::new(0.0, 2.0)];
        assert!(self_intersection(&bowtie).is_some());
        assert!(self_intersection(&square()).is_none());
    }

    #[test]
    fn area_sign() {
        assert!(signed_area2(&square()) > 0.0);
    }
}
