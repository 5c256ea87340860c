//! The nearest other robot of every robot by body clearance (centre distance minus both radii),
//! found through a sorted uniform grid: about O(n log n) per update instead of the O(n^2) of
//! comparing every pair, and no allocation once the buffers have grown to the fleet's size.
//! The answer is exact: when the 3 x 3 cells around a robot cannot prove the nearest, it falls
//! back to comparing with every robot.

use formation_control::vec2::Vec2;

/// A robot's nearest other robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the other robot.
    pub index: usize,
    /// Body clearance to it, m (negative: the bodies overlap).
    pub clearance: f64,
}

/// Reusable nearest-neighbour search over robot discs.
#[derive(Debug, Clone)]
pub struct NearestRobots {
    cell: f64,
    /// (cell x, cell y, robot), sorted.
    sorted: Vec<(i64, i64, usize)>,
    nearest: Vec<Option<Neighbour>>,
}

impl NearestRobots {
    /// A search with square cells of side `cell` m (a few robot diameters works well).
    pub fn new(cell: f64) -> Self {
        Self { cell, sorted: Vec::new(), nearest: Vec::new() }
    }

    fn cell_of(&self, c: Vec2) -> (i64, i64) {
        ((c.x / self.cell).floor() as i64, (c.y / self.cell).floor() as i64)
    }

    /// The nearest other robot of every disc `(centre, radius)`; ties go to the lower index.
    pub fn update(&mut self, discs: &[(Vec2, f64)]) -> &[Option<Neighbour>] {
        self.sorted.clear();
        for (i, &(c, _)) in discs.iter().enumerate() {
            let (x, y) = self.cell_of(c);
            self.sorted.push((x, y, i));
        }
        self.sorted.sort_unstable();
        let r_max = discs.iter().map(|d| d.1).fold(0.0, f64::max);
        self.nearest.clear();
        self.nearest.resize(discs.len(), None);
        for (i, &(centre, radius)) in discs.iter().enumerate() {
            let mut best: Option<Neighbour> = None;
            let (kx, ky) = self.cell_of(centre);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    let key = (kx.saturating_add(dx), ky.saturating_add(dy));
                    let start = self.sorted.partition_point(|e| (e.0, e.1) < key);
                    for e in self.sorted[start..].iter().take_while(|e| (e.0, e.1) == key) {
                        best = closer(discs, i, e.2, best);
                    }
                }
            }
            // Every robot outside the 3 x 3 block has its centre at least one cell away.
            if !best.is_some_and(|b| b.clearance < self.cell - r_max - radius) {
                best = (0..discs.len()).fold(None, |b, j| closer(discs, i, j, b));
            }
            self.nearest[i] = best;
        }
        &self.nearest
    }
}

/// `best`, or robot `j` if it is a closer neighbour of robot `i` (ties go to the lower index).
#[inline]
fn closer(discs: &[(Vec2, f64)], i: usize, j: usize, best: Option<Neighbour>) -> Option<Neighbour> {
    if j == i {
        return best;
    }
    let clearance = (discs[j].0 - discs[i].0).norm() - discs[j].1 - discs[i].1;
    if best.is_none_or(|b| clearance < b.clearance || (clearance == b.clearance && j < b.index)) {
        Some(Neighbour { index: j, clearance })
    } else {
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_force(discs: &[(Vec2, f64)]) -> Vec<Option<Neighbour>> {
        (0..discs.len())
            .map(|i| {
                let mut best: Option<Neighbour> = None;
                for (j, &(c, r)) in discs.iter().enumerate() {
                    if j != i {
                        let clearance = (c - discs[i].0).norm() - r - discs[i].1;
                        if best.is_none_or(|b| clearance < b.clearance) {
                            best = Some(Neighbour { index: j, clearance });
                        }
                    }
                }
                best
            })
            .collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]
        #[test]
        fn matches_comparing_every_pair(
            discs in prop::collection::vec(((-30.0..30.0f64, -30.0..30.0f64), 0.05..0.6f64), 0..80),
            cell in 0.5..4.0f64,
        ) {
            let discs: Vec<(Vec2, f64)> = discs.into_iter().map(|((x, y), r)| (Vec2::new(x, y), r)).collect();
            let mut search = NearestRobots::new(cell);
            // Twice: the buffers are reused.
            search.update(&discs);
            let got = search.update(&discs).to_vec();
            prop_assert_eq!(got, brute_force(&discs));
        }
    }

    #[test]
    fn a_single_robot_has_no_neighbour_and_far_ones_are_still_found() {
        let mut search = NearestRobots::new(1.0);
        assert_eq!(search.update(&[(Vec2::new(0.0, 0.0), 0.2)]), [None]);
        let got = search.update(&[(Vec2::new(0.0, 0.0), 0.2), (Vec2::new(100.0, 0.0), 0.2)]).to_vec();
        assert_eq!(got[0], Some(Neighbour { index: 1, clearance: 99.6 }));
        assert_eq!(got[1], Some(Neighbour { index: 0, clearance: 99.6 }));
    }
}
