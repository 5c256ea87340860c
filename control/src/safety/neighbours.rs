//! Finding each robot's other robots in one tick: a spatial hash grid over the fleet's offset
//! points, rebuilt by counting sort into buffers allocated once, or refreshed in place in the
//! ticks in which no robot changed its cell.
//!
//! A query visits the cells that the query disc's bounding box touches. The table has a
//! power-of-two number of buckets, at least twice the fleet. When the cells over the fleet's
//! bounding box fit in it (a fleet that drives together), each cell is its own bucket, indexed
//! row by row; otherwise (a fleet spread over a large site) cells are hashed into the table, and
//! two cells that share a bucket only cost a few distance checks. The members of each bucket
//! are stored together, point and reach side by side, so a query streams through memory.

use super::{MAX_NEIGHBOURS, Neighbour};
use crate::vec2::Vec2;

/// Where the other robots of the fleet are: what a robot's filter scans.
pub trait NeighbourSource {
    /// Calls `f(neighbour, squared distance)` for every robot other than robot `me` whose
    /// offset point lies within `range` of `p` (in no particular order). The square: most
    /// callers decide without the root.
    fn for_each_within(&self, me: usize, p: Vec2, range: f64, f: impl FnMut(Neighbour, f64));
}

/// A plain list of neighbours (none of them is `me`): for tests and small fleets.
impl NeighbourSource for [Neighbour] {
    fn for_each_within(&self, _me: usize, p: Vec2, range: f64, mut f: impl FnMut(Neighbour, f64)) {
        for n in self {
            let d2 = (n.point - p).norm_squared();
            if d2 <= range * range {
                f(*n, d2);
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

/// One robot in the grid: its point, reach, velocity, index and cell.
#[derive(Debug, Clone, Copy, Default)]
struct Member {
    point: Vec2,
    reach: f64,
    velocity: Vec2,
    index: u32,
    /// The cell, each coordinate wrapped to 32 bits (only compared, to skip the other cells of
    /// a hashed bucket; cells 2^32 apart, 6e9 m at the default cell, never meet in one query).
    cell: (i32, i32),
}

/// How cells map to buckets in one tick.
#[derive(Debug, Clone, Copy)]
enum Layout {
    /// Row by row over the fleet's bounding box: cell `(cx, cy)` is bucket
    /// `(cx - x0) + (cy - y0) * width`; no two cells share a bucket.
    Dense { x0: i64, y0: i64, width: i64, height: i64 },
    /// Hashed: cells may share a bucket.
    Hashed,
}

/// The grid. Built for a fleet size once; [`NeighbourGrid::rebuild`] and the queries allocate
/// nothing.
#[derive(Debug, Clone)]
pub struct NeighbourGrid {
    /// `1 / cell side`, 1/m.
    inv_cell: f64,
    mask: usize,
    layout: Layout,
    /// Start of each bucket's run in `members` (`buckets + 1` entries).
    starts: Vec<u32>,
    /// The robots sorted by bucket.
    members: Vec<Member>,
    /// Bucket of each robot (`u32::MAX`: not placed).
    bucket_of: Vec<u32>,
    /// Cell of each placed robot, this rebuild.
    cell_of_robot: Vec<(i64, i64)>,
    /// Where each placed robot is in `members`.
    member_of: Vec<u32>,
    /// Robots of the last full rebuild (None before the first): a refresh needs the same.
    built_for: Option<usize>,
}

/// Cells visited per axis at most; a query wider than this many cells visits a coarser block.
const MAX_CELLS_PER_AXIS: i64 = 8;

impl NeighbourGrid {
    /// A grid for `robots` robots with square cells of side `cell` (m, > 0).
    pub fn new(robots: usize, cell: f64) -> Self {
        let buckets = (2 * robots).next_power_of_two().max(16);
        let cell = if cell > 0.0 && cell.is_finite() { cell } else { 1.0 };
        Self {
            inv_cell: 1.0 / cell,
            mask: buckets - 1,
            layout: Layout::Hashed,
            starts: vec![0; buckets + 1],
            members: vec![Member::default(); robots],
            bucket_of: vec![u32::MAX; robots],
            cell_of_robot: vec![(0, 0); robots],
            member_of: vec![u32::MAX; robots],
            built_for: None,
        }
    }

    /// The cell of a point: its coordinates over the cell side, rounded to the nearest integer
    /// (clamped far beyond any map). Only monotony matters: a point within `r` of `p` lies in a
    /// cell between those of `p - r` and `p + r`.
    #[inline]
    fn cell_of(&self, p: Vec2) -> (i64, i64) {
        (round_to_int(p.x * self.inv_cell), round_to_int(p.y * self.inv_cell))
    }

    #[inline]
    fn bucket(&self, (cx, cy): (i64, i64)) -> usize {
        match self.layout {
            Layout::Dense { x0, y0, width, .. } => ((cx - x0) + (cy - y0) * width) as usize,
            Layout::Hashed => {
                let h =
                    (cx as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (cy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
                ((h ^ (h >> 29)) as usize) & self.mask
            }
        }
    }

    /// Chooses the layout for the robots whose cells were just computed: dense when the cells
    /// of their bounding box fit in the table.
    fn choose_layout(&mut self, lo: (i64, i64), hi: (i64, i64)) {
        let buckets = (self.mask + 1) as i64;
        let (width, height) =
            (hi.0.saturating_sub(lo.0).saturating_add(1), hi.1.saturating_sub(lo.1).saturating_add(1));
        self.layout = if lo.0 <= hi.0 && width <= buckets && height <= buckets && width * height <= buckets {
            Layout::Dense { x0: lo.0, y0: lo.1, width, height }
        } else {
            Layout::Hashed
        };
    }

    /// Places every robot with a known offset point (`points[i]`, with its reach).
    ///
    /// When the same robots are placed as in the last rebuild, each in the same cell (a fleet
    /// moves a few millimetres per tick), the members are only updated in place: the buckets,
    /// their order and every query's answer are those a full rebuild would give.
    ///
    /// Panics if `points` is longer than the fleet the grid was built for.
    pub fn rebuild(&mut self, points: &[Option<Neighbour>]) {
        if !self.refresh(points) {
            self.rebuild_all(points);
        }
    }

    /// Updates the placed robots' members in place if every robot is placed as in the last
    /// full rebuild and in the same cell; false (some members possibly updated) otherwise.
    fn refresh(&mut self, points: &[Option<Neighbour>]) -> bool {
        if self.built_for != Some(points.len()) {
            return false;
        }
        for (i, p) in points.iter().enumerate() {
            let slot = self.member_of[i];
            match p {
                Some(n) if placeable(n) => {
                    if slot == u32::MAX || self.cell_of(n.point) != self.cell_of_robot[i] {
                        return false;
                    }
                    let m = &mut self.members[slot as usize];
                    (m.point, m.reach, m.velocity) = (n.point, n.reach, n.velocity);
                }
                _ if slot != u32::MAX => return false,
                _ => {}
            }
        }
        true
    }

    /// [`NeighbourGrid::rebuild`] from scratch: cells, layout, counting sort.
    fn rebuild_all(&mut self, points: &[Option<Neighbour>]) {
        // Each placed robot's cell, and their bounding box.
        let (mut lo, mut hi) = ((i64::MAX, i64::MAX), (i64::MIN, i64::MIN));
        for (i, p) in points.iter().enumerate() {
            match p {
                Some(n) if placeable(n) => {
                    let c = self.cell_of(n.point);
                    self.cell_of_robot[i] = c;
                    self.bucket_of[i] = 0;
                    lo = (lo.0.min(c.0), lo.1.min(c.1));
                    hi = (hi.0.max(c.0), hi.1.max(c.1));
                }
                _ => self.bucket_of[i] = u32::MAX,
            }
        }
        self.choose_layout(lo, hi);
        // Counting sort by bucket.
        self.starts.fill(0);
        for i in 0..points.len() {
            if self.bucket_of[i] != u32::MAX {
                let b = self.bucket(self.cell_of_robot[i]);
                self.bucket_of[i] = b as u32;
                self.starts[b + 1] += 1;
            }
        }
        for b in 0..=self.mask {
            self.starts[b + 1] += self.starts[b];
        }
        let placed = self.starts[self.mask + 1];
        // Fill each bucket from its end: afterwards `starts[b + 1]` is the start of bucket b.
        for i in (0..points.len()).rev() {
            let b = self.bucket_of[i] as usize;
            self.member_of[i] = u32::MAX;
            if let (true, Some(n)) = (b != u32::MAX as usize, &points[i]) {
                self.starts[b + 1] -= 1;
                self.member_of[i] = self.starts[b + 1];
                self.members[self.starts[b + 1] as usize] = Member {
                    point: n.point,
                    reach: n.reach,
                    velocity: n.velocity,
                    index: i as u32,
                    cell: fold(self.cell_of_robot[i]),
                };
            }
        }
        self.starts.copy_within(1.., 0);
        self.starts[self.mask + 1] = placed;
        self.built_for = Some(points.len());
    }

    /// The nearest robots other than `me` within `range` of `p`.
    pub fn nearest(&self, me: usize, p: Vec2, range: f64) -> NeighbourList {
        let mut out = NeighbourList::default();
        self.for_each_within(me, p, range, |n, d2| out.offer(n, d2.sqrt()));
        out
    }
}

impl NeighbourSource for NeighbourGrid {
    fn for_each_within(&self, me: usize, p: Vec2, range: f64, mut f: impl FnMut(Neighbour, f64)) {
        if range.is_nan() || range < 0.0 || !p.x.is_finite() || !p.y.is_finite() {
            return;
        }
        let me = me as u32;
        let (lo, hi) = (self.cell_of(p - Vec2::repeat(range)), self.cell_of(p + Vec2::repeat(range)));
        if hi.0.saturating_sub(lo.0) >= MAX_CELLS_PER_AXIS || hi.1.saturating_sub(lo.1) >= MAX_CELLS_PER_AXIS {
            // A range of many cells: every robot is a candidate.
            let r2 = range * range;
            for m in &self.members[..self.starts[self.mask + 1] as usize] {
                let d2 = (m.point - p).norm_squared();
                if m.index != me && d2 <= r2 {
                    f(Neighbour { point: m.point, reach: m.reach, velocity: m.velocity }, d2);
                }
            }
            return;
        }
        let r2 = range * range;
        let mut visit = |members: &[Member], cell: Option<(i32, i32)>| {
            for m in members {
                let d2 = (m.point - p).norm_squared();
                if d2 <= r2 && m.index != me && cell.is_none_or(|c| m.cell == c) {
                    f(Neighbour { point: m.point, reach: m.reach, velocity: m.velocity }, d2);
                }
            }
        };
        match self.layout {
            Layout::Dense { x0, y0, width, height } => {
                // Only the cells over the fleet hold robots; the cells of one row are adjacent
                // buckets, so a row of the query is one run of members.
                let (x_lo, x_hi) = (lo.0.max(x0), hi.0.min(x0 + width - 1));
                if x_lo > x_hi {
                    return;
                }
                for cy in lo.1.max(y0)..=hi.1.min(y0 + height - 1) {
                    let (first, last) = (self.bucket((x_lo, cy)), self.bucket((x_hi, cy)));
                    visit(&self.members[self.starts[first] as usize..self.starts[last + 1] as usize], None);
                }
            }
            Layout::Hashed => {
                for cy in lo.1..=hi.1 {
                    for cx in lo.0..=hi.0 {
                        let b = self.bucket((cx, cy));
                        // Members of other cells that share the bucket are visited with their own cell.
                        let members = &self.members[self.starts[b] as usize..self.starts[b + 1] as usize];
                        visit(members, Some(fold((cx, cy))));
                    }
                }
            }
        }
    }
}

/// A robot with a finite point and reach can be placed in the grid.
#[inline]
fn placeable(n: &Neighbour) -> bool {
    n.point.x.is_finite() && n.point.y.is_finite() && n.reach.is_finite()
}

/// Largest cell coordinate, in cells (2^40: 1e12 m at the default cell).
const MAX_CELL: f64 = (1u64 << 40) as f64;

/// `1.5 * 2^52`: adding it to a number of magnitude below 2^51 rounds that number to an integer,
/// which the low bits of the sum then hold.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// `x` rounded to the nearest integer (ties to even; NaN and infinities clamped), without a call
/// into libm or the saturating conversion (the baseline x86-64 target has no rounding
/// instruction): a clamp, an addition and an integer subtraction. Monotone in `x`.
#[inline]
fn round_to_int(x: f64) -> i64 {
    let sum = x.clamp(-MAX_CELL, MAX_CELL) + ROUNDER;
    sum.to_bits() as i64 - ROUNDER.to_bits() as i64
}

/// A cell with each coordinate wrapped to 32 bits (see [`Member::cell`]).
#[inline]
fn fold((cx, cy): (i64, i64)) -> (i32, i32) {
    (cx as i32, cy as i32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{rng, uniform};

    #[test]
    fn cells_round_to_the_nearest_integer_and_keep_the_order() {
        for (x, want) in
            [(0.0, 0), (0.49, 0), (0.51, 1), (-0.51, -1), (2.5, 2), (3.5, 4), (-7.2, -7), (1e9 + 0.7, 1_000_000_001)]
        {
            assert_eq!(round_to_int(x), want, "{x}");
        }
        let big = MAX_CELL as i64;
        assert_eq!((round_to_int(1e300), round_to_int(-1e300)), (big, -big));
        assert_eq!((round_to_int(f64::INFINITY), round_to_int(f64::NEG_INFINITY)), (big, -big));
        let mut g = rng(3);
        let mut xs: Vec<f64> =
            (0..20_000).map(|k| uniform(&mut g, -1e6, 1e6) * if k % 2 == 0 { 1e-5 } else { 1.0 }).collect();
        xs.sort_by(f64::total_cmp);
        for w in xs.windows(2) {
            assert!(round_to_int(w[0]) <= round_to_int(w[1]), "{} {}", w[0], w[1]);
            assert!((round_to_int(w[0]) as f64 - w[0]).abs() <= 0.5, "{}", w[0]);
        }
    }

    #[test]
    fn grid_finds_the_same_neighbours_as_brute_force() {
        // Rebuilds with the hashed and with the dense layout.
        let mut layouts = [0; 2];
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
            layouts[matches!(grid.layout, Layout::Dense { .. }) as usize] += 1;
            for i in 0..n {
                let Some(me) = points[i] else { continue };
                let got = grid.nearest(i, me.point, range);
                let others: Vec<Neighbour> =
                    points.iter().enumerate().filter(|(j, _)| *j != i).filter_map(|(_, q)| *q).collect();
                let mut want = NeighbourList::default();
                others.for_each_within(i, me.point, range, |n, d2| want.offer(n, d2.sqrt()));
                assert_eq!(got, want, "seed {seed} robot {i}");
            }
        }
        assert!(layouts[0] > 5 && layouts[1] > 5, "layouts hashed / dense: {layouts:?}");
    }

    /// Every robot's neighbours from `grid`, and from a plain list.
    fn answers(grid: &NeighbourGrid, points: &[Option<Neighbour>], range: f64) -> Vec<(NeighbourList, NeighbourList)> {
        let mut out = Vec::new();
        for (i, me) in points.iter().enumerate() {
            let Some(me) = me else { continue };
            let others: Vec<Neighbour> =
                points.iter().enumerate().filter(|(j, _)| *j != i).filter_map(|(_, q)| *q).collect();
            let mut want = NeighbourList::default();
            others.for_each_within(i, me.point, range, |n, d2| want.offer(n, d2.sqrt()));
            out.push((grid.nearest(i, me.point, range), want));
        }
        out
    }

    #[test]
    fn a_grid_refreshed_in_place_answers_as_one_rebuilt() {
        // Fleets that drift a few centimetres per tick, some robots losing and regaining their
        // state, one with a NaN point: every tick is either refreshed in place (no robot changed
        // its cell) or rebuilt, and answers exactly as a grid rebuilt from scratch.
        let (mut refreshed, mut rebuilt) = (0, 0);
        for seed in 0..24 {
            let mut g = rng(100 + seed);
            let n = 2 + (seed as usize * 5) % 40;
            // Spread over 4 m (dense layout) or 400 m (hashed).
            let spread = if seed % 2 == 0 { 4.0 } else { 400.0 };
            let mut points: Vec<Option<Neighbour>> = (0..n)
                .map(|k| {
                    Some(Neighbour {
                        point: Vec2::new(uniform(&mut g, -spread, spread), uniform(&mut g, -spread, spread)),
                        reach: 0.3 + 0.01 * k as f64,
                        velocity: Vec2::new(0.3, 0.0),
                    })
                })
                .collect();
            let mut grid = NeighbourGrid::new(n, 1.0);
            for tick in 0..200 {
                for (k, p) in points.iter_mut().enumerate() {
                    match p {
                        Some(q) => {
                            q.point += Vec2::new(uniform(&mut g, -0.03, 0.03), uniform(&mut g, -0.03, 0.03));
                            q.reach = uniform(&mut g, 0.3, 0.5);
                            q.velocity = Vec2::new(uniform(&mut g, -1.0, 1.0), uniform(&mut g, -1.0, 1.0));
                        }
                        None => *p = Some(Neighbour { point: Vec2::zeros(), reach: 0.4, velocity: Vec2::zeros() }),
                    }
                    if (tick * 7 + k) % 97 == 0 {
                        *p = None;
                    }
                    if (tick * 3 + k) % 89 == 0 {
                        *p = p.map(|q| Neighbour { point: Vec2::new(f64::NAN, q.point.y), ..q });
                    }
                }
                let mut fresh = NeighbourGrid::new(n, 1.0);
                fresh.rebuild_all(&points);
                let before = grid.clone();
                if before.clone().refresh(&points) {
                    refreshed += 1
                } else {
                    rebuilt += 1
                }
                grid.rebuild(&points);
                for range in [0.4, 1.3, 9.0] {
                    let got = answers(&grid, &points, range);
                    for (k, (g, want)) in got.iter().enumerate() {
                        assert_eq!(g, want, "seed {seed} tick {tick} answer {k} range {range}");
                    }
                    assert_eq!(got, answers(&fresh, &points, range), "seed {seed} tick {tick}");
                }
                assert_eq!(grid.starts, fresh.starts, "seed {seed} tick {tick}");
            }
        }
        assert!(refreshed > 500 && rebuilt > 500, "refreshed {refreshed}, rebuilt {rebuilt}");
    }
}
