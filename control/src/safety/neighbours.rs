//! Finding each robot's other robots in one tick: a spatial hash grid over the fleet's offset
//! points, rebuilt by counting sort every tick into buffers allocated once.
//!
//! A query visits the cells that the query disc's bounding box touches. Cells are hashed into a
//! table of a power-of-two size of at least twice the fleet (an unbounded map needs no bounds);
//! two cells that share a bucket only cost a few distance checks. The members of each bucket
//! are stored together, point and reach side by side, so a query streams through memory.

use super::{MAX_NEIGHBOURS, Neighbour};
use crate::vec2::Vec2;

/// Where the other robots of the fleet are: what a robot's filter scans.
pub trait NeighbourSource {
    /// Calls `f(neighbour, distance)` for every robot other than robot `me` whose offset point
    /// lies within `range` of `p` (in no particular order).
    fn for_each_within(&self, me: usize, p: Vec2, range: f64, f: impl FnMut(Neighbour, f64));
}

/// A plain list of neighbours (none of them is `me`): for tests and small fleets.
impl NeighbourSource for [Neighbour] {
    fn for_each_within(&self, _me: usize, p: Vec2, range: f64, mut f: impl FnMut(Neighbour, f64)) {
        for n in self {
            let d = (n.point - p).norm();
            if d <= range {
                f(*n, d);
            }
        }
    }
}

/// The nearest other robots of one robot, nearest first, at most [`MAX_NEIGHBOURS`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourList {
    items: [Neighbour; MAX_NEIGHBOURS],
    distances: [f64; MAX_NEIGHBOURS],
    len: usize,
}

impl Default for NeighbourList {
    fn default() -> Self {
        let none = Neighbour { point: Vec2::zeros(), reach: 0.0, velocity: Vec2::zeros() };
        Self { items: [none; MAX_NEIGHBOURS], distances: [f64::INFINITY; MAX_NEIGHBOURS], len: 0 }
    }
}

impl NeighbourList {
    /// Offers a robot at distance `dist`; the list keeps the nearest, sorted.
    pub fn offer(&mut self, n: Neighbour, dist: f64) {
        let mut k = self.len;
        if k == MAX_NEIGHBOURS {
            if dist >= self.distances[k - 1] {
                return;
            }
            k -= 1;
        } else {
            self.len += 1;
        }
        while k > 0 && self.distances[k - 1] > dist {
            self.items[k] = self.items[k - 1];
            self.distances[k] = self.distances[k - 1];
            k -= 1;
        }
        self.items[k] = n;
        self.distances[k] = dist;
    }

    /// The neighbours, nearest first.
    pub fn as_slice(&self) -> &[Neighbour] {
        &self.items[..self.len]
    }

    /// Every robot farther than this may be missing: `range`, or the farthest of a full list.
    pub fn horizon(&self, range: f64) -> f64 {
        if self.len == MAX_NEIGHBOURS { self.distances[MAX_NEIGHBOURS - 1].min(range) } else { range }
    }
}

/// One robot in the grid: its point, reach and index.
#[derive(Debug, Clone, Copy, Default)]
struct Member {
    point: Vec2,
    reach: f64,
    velocity: Vec2,
    index: usize,
    cell: (i64, i64),
}

/// The grid. Built for a fleet size once; [`NeighbourGrid::rebuild`] and the queries allocate
/// nothing.
#[derive(Debug, Clone)]
pub struct NeighbourGrid {
    cell: f64,
    mask: usize,
    /// Start of each bucket's run in `members` (`buckets + 1` entries).
    starts: Vec<u32>,
    /// The robots sorted by bucket.
    members: Vec<Member>,
    /// Bucket of each robot (`usize::MAX`: not placed).
    bucket_of: Vec<usize>,
}

/// Cells visited per axis at most; a query wider than this many cells visits a coarser block.
const MAX_CELLS_PER_AXIS: i64 = 8;

impl NeighbourGrid {
    /// A grid for `robots` robots with square cells of side `cell` (m, > 0).
    pub fn new(robots: usize, cell: f64) -> Self {
        let buckets = (2 * robots).next_power_of_two().max(16);
        Self {
            cell: if cell > 0.0 && cell.is_finite() { cell } else { 1.0 },
            mask: buckets - 1,
            starts: vec![0; buckets + 1],
            members: vec![Member::default(); robots],
            bucket_of: vec![usize::MAX; robots],
        }
    }

    fn cell_of(&self, p: Vec2) -> (i64, i64) {
        ((p.x / self.cell).floor() as i64, (p.y / self.cell).floor() as i64)
    }

    fn bucket(&self, (cx, cy): (i64, i64)) -> usize {
        let h = (cx as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (cy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
        ((h ^ (h >> 29)) as usize) & self.mask
    }

    /// Places every robot with a known offset point (`points[i]`, with its reach).
    ///
    /// Panics if `points` is longer than the fleet the grid was built for.
    pub fn rebuild(&mut self, points: &[Option<Neighbour>]) {
        self.starts.fill(0);
        for (i, p) in points.iter().enumerate() {
            self.bucket_of[i] = match p {
                Some(n) if n.point.x.is_finite() && n.point.y.is_finite() && n.reach.is_finite() => {
                    let b = self.bucket(self.cell_of(n.point));
                    self.starts[b + 1] += 1;
                    b
                }
                _ => usize::MAX,
            };
        }
        for b in 0..=self.mask {
            self.starts[b + 1] += self.starts[b];
        }
        let placed = self.starts[self.mask + 1];
        // Fill each bucket from its end: afterwards `starts[b + 1]` is the start of bucket b.
        for i in (0..points.len()).rev() {
            let b = self.bucket_of[i];
            if let (true, Some(n)) = (b != usize::MAX, points[i]) {
                self.starts[b + 1] -= 1;
                let cell = self.cell_of(n.point);
                self.members[self.starts[b + 1] as usize] =
                    Member { point: n.point, reach: n.reach, velocity: n.velocity, index: i, cell };
            }
        }
        self.starts.copy_within(1.., 0);
        self.starts[self.mask + 1] = placed;
    }

    /// The nearest robots other than `me` within `range` of `p`.
    pub fn nearest(&self, me: usize, p: Vec2, range: f64) -> NeighbourList {
        let mut out = NeighbourList::default();
        self.for_each_within(me, p, range, |n, d| out.offer(n, d));
        out
    }
}

impl NeighbourSource for NeighbourGrid {
    fn for_each_within(&self, me: usize, p: Vec2, range: f64, mut f: impl FnMut(Neighbour, f64)) {
        if range.is_nan() || range < 0.0 || !p.x.is_finite() || !p.y.is_finite() {
            return;
        }
        let (lo, hi) = (self.cell_of(p - Vec2::repeat(range)), self.cell_of(p + Vec2::repeat(range)));
        if hi.0 - lo.0 >= MAX_CELLS_PER_AXIS || hi.1 - lo.1 >= MAX_CELLS_PER_AXIS {
            // A range of many cells: every robot is a candidate.
            let r2 = range * range;
            for m in &self.members[..self.starts[self.mask + 1] as usize] {
                let d2 = (m.point - p).norm_squared();
                if m.index != me && d2 <= r2 {
                    f(Neighbour { point: m.point, reach: m.reach, velocity: m.velocity }, d2.sqrt());
                }
            }
            return;
        }
        let r2 = range * range;
        for cx in lo.0..=hi.0 {
            for cy in lo.1..=hi.1 {
                let b = self.bucket((cx, cy));
                // Members of other cells that share the bucket are visited with their own cell.
                let members = &self.members[self.starts[b] as usize..self.starts[b + 1] as usize];
                for m in members.iter().filter(|m| m.cell == (cx, cy)) {
                    let d2 = (m.point - p).norm_squared();
                    if d2 <= r2 && m.index != me {
                        f(Neighbour { point: m.point, reach: m.reach, velocity: m.velocity }, d2.sqrt());
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{rng, uniform};

    #[test]
    fn grid_finds_the_same_neighbours_as_brute_force() {
        for seed in 0..40 {
            let mut g = rng(seed);
            let n = 1 + (seed as usize * 7) % 60;
            let spread = uniform(&mut g, 2.0, 30.0);
            let range = uniform(&mut g, 0.5, 12.0);
            let points: Vec<Option<Neighbour>> = (0..n)
                .map(|k| {
                    (k % 9 != 4).then(|| Neighbour {
                        point: Vec2::new(uniform(&mut g, -spread, spread), uniform(&mut g, -spread, spread)),
                        reach: k as f64,
                        velocity: Vec2::zeros(),
                    })
                })
                .collect();
            let mut grid = NeighbourGrid::new(n, 1.5);
            grid.rebuild(&points);
            for i in 0..n {
                let Some(me) = points[i] else { continue };
                let got = grid.nearest(i, me.point, range);
                let others: Vec<Neighbour> =
                    points.iter().enumerate().filter(|(j, _)| *j != i).filter_map(|(_, q)| *q).collect();
                let mut want = NeighbourList::default();
                others.for_each_within(i, me.point, range, |n, d| want.offer(n, d));
                assert_eq!(got, want, "seed {seed} robot {i}");
            }
        }
    }
}
