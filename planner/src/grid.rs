//! A uniform bucket grid over the map bounds (compressed rows): each cell lists the items whose
//! bounding box overlaps it. Items outside the bounds are clamped into the border cells, so a box
//! query never misses an item whose box it overlaps.

use formation_control::vec2::Vec2;

/// Largest number of cells of one grid.
const MAX_CELLS: usize = 1 << 18;

/// Inclusive cell index ranges `(ix0, ix1, iy0, iy1)`.
pub(crate) type CellRange = (usize, usize, usize, usize);

/// Bucket grid of `u32` item ids.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    origin: Vec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// `starts[c]..starts[c + 1]` indexes `items` for cell `c = iy * nx + ix`.
    starts: Vec<u32>,
    items: Vec<u32>,
}

impl Grid {
    /// Builds a grid over `[min, max]` with cells of about `cell` metres holding the boxes `boxes`
    /// (item `i` is `boxes[i]`).
    pub(crate) fn build(min: Vec2, max: Vec2, cell: f64, boxes: &[(Vec2, Vec2)]) -> Self {
        let size = max - min;
        let mut cell = if cell.is_finite() && cell > 0.0 { cell } else { size.max() };
        // Keep the cell count bounded.
        while (size.x / cell).ceil() * (size.y / cell).ceil() > MAX_CELLS as f64 {
            cell *= 1.5;
        }
        let nx = ((size.x / cell).ceil() as usize).max(1);
        let ny = ((size.y / cell).ceil() as usize).max(1);
        let mut grid = Grid { origin: min, cell, nx, ny, starts: vec![0; nx * ny + 1], items: Vec::new() };
        let ranges: Vec<CellRange> = boxes.iter().map(|(lo, hi)| grid.range(*lo, *hi)).collect();
        for &(x0, x1, y0, y1) in &ranges {
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    grid.starts[iy * nx + ix + 1] += 1;
                }
            }
        }
        for c in 0..nx * ny {
            grid.starts[c + 1] += grid.starts[c];
        }
        let mut fill = grid.starts.clone();
        grid.items = vec![0; grid.starts[nx * ny] as usize];
        for (i, &(x0, x1, y0, y1)) in ranges.iter().enumerate() {
            for iy in y0..=y1 {
                for ix in x0..=x1 {
                    let c = iy * nx + ix;
                    grid.items[fill[c] as usize] = i as u32;
                    fill[c] += 1;
                }
            }
        }
        grid
    }

    /// Cell size, m.
    pub(crate) fn cell_size(&self) -> f64 {
        self.cell
    }

    /// Number of columns and rows.
    pub(crate) fn dims(&self) -> (usize, usize) {
        (self.nx, self.ny)
    }

    /// Column of `x`, clamped into the grid. The conversion truncates towards zero and takes
    /// NaN and negatives to 0, which is the floor clamped at 0 without a call to `floor` (the
    /// baseline x86-64 target has no rounding instruction: that call was 7 % of a 1000-obstacle
    /// build).
    fn ix(&self, x: f64) -> usize {
        (((x - self.origin.x) / self.cell) as usize).min(self.nx - 1)
    }

    /// Row of `y`, clamped into the grid (see [`Grid::ix`]).
    fn iy(&self, y: f64) -> usize {
        (((y - self.origin.y) / self.cell) as usize).min(self.ny - 1)
    }

    /// Cell of a point (clamped into the grid).
    pub(crate) fn cell_of(&self, p: Vec2) -> (usize, usize) {
        (self.ix(p.x), self.iy(p.y))
    }

    /// Cells overlapping the box `[lo, hi]` (clamped into the grid).
    pub(crate) fn range(&self, lo: Vec2, hi: Vec2) -> CellRange {
        (self.ix(lo.x), self.ix(hi.x), self.iy(lo.y), self.iy(hi.y))
    }

    /// Every item id, cell by cell: `all_items()[cell_span(ix, iy)]` is [`Grid::items`]`(ix, iy)`
    /// (for data laid out in the grid's order).
    pub(crate) fn all_items(&self) -> &[u32] {
        &self.items
    }

    /// The span of cell `(ix, iy)` in [`Grid::all_items`].
    #[inline]
    pub(crate) fn cell_span(&self, ix: usize, iy: usize) -> std::ops::Range<usize> {
        let c = iy * self.nx + ix;
        self.starts[c] as usize..self.starts[c + 1] as usize
    }

    /// Items of cell `(ix, iy)`.
    #[inline]
    pub(crate) fn items(&self, ix: usize, iy: usize) -> &[u32] {
        let c = iy * self.nx + ix;
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// Calls `f` with the items of every cell that may hold a point within Chebyshev distance `r`
    /// of the segment `a-b`, row by row, until `f` returns false. Returns false if stopped.
    pub(crate) fn visit_near_segment(&self, a: Vec2, b: Vec2, r: f64, mut f: impl FnMut(&[u32]) -> bool) -> bool {
        let (_, _, y0, y1) = self.range(a.inf(&b) - Vec2::repeat(r), a.sup(&b) + Vec2::repeat(r));
        let d = b - a;
        for iy in y0..=y1 {
            // The slab of this row, widened by r (the border rows extend to infinity).
            let lo_y = if iy == 0 { f64::NEG_INFINITY } else { self.origin.y + iy as f64 * self.cell - r };
            let hi_y = if iy + 1 == self.ny { f64::INFINITY } else { self.origin.y + (iy + 1) as f64 * self.cell + r };
            let (t0, t1) = if d.y == 0.0 {
                if a.y < lo_y || a.y > hi_y {
                    continue;
                }
                (0.0, 1.0)
            } else {
                let ta = (lo_y - a.y) / d.y;
                let tb = (hi_y - a.y) / d.y;
                let (ta, tb) = if ta <= tb { (ta, tb) } else { (tb, ta) };
                let (t0, t1) = (ta.max(0.0), tb.min(1.0));
                if t0 > t1 {
                    continue;
                }
                (t0, t1)
            };
            let xa = a.x + d.x * t0;
            let xb = a.x + d.x * t1;
            let x0 = self.ix(xa.min(xb) - r);
            let x1 = self.ix(xa.max(xb) + r);
            for ix in x0..=x1 {
                let items = self.items(ix, iy);
                if !items.is_empty() && !f(items) {
                    return false;
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_land_in_their_cells() {
        let boxes = vec![
            (Vec2::new(1.0, 1.0), Vec2::new(2.0, 2.0)),
            (Vec2::new(8.5, 0.5), Vec2::new(9.5, 9.5)),
            (Vec2::new(-5.0, -5.0), Vec2::new(-4.0, -4.0)),
        ];
        let g = Grid::build(Vec2::new(0.0, 0.0), Vec2::new(10.0, 10.0), 1.0, &boxes);
        assert_eq!(g.dims(), (10, 10));
        assert_eq!(g.items(1, 1), &[0]);
        assert_eq!(g.items(8, 5), &[1]);
        assert_eq!(g.items(0, 0), &[2]);
        let mut seen = Vec::new();
        g.visit_near_segment(Vec2::new(0.5, 5.0), Vec2::new(9.9, 5.0), 0.1, |it| {
            seen.extend_from_slice(it);
            true
        });
        // Rows 4 and 5 (y = 5 is on their border), columns 8 and 9.
        assert_eq!(seen, vec![1, 1, 1, 1]);
        seen.clear();
        g.visit_near_segment(Vec2::new(0.0, 0.0), Vec2::new(3.0, 3.0), 0.1, |it| {
            seen.extend_from_slice(it);
            true
        });
        seen.sort();
        seen.dedup();
        assert_eq!(seen, vec![0, 2]);
    }

    #[test]
    fn cells_are_the_clamped_floor_of_the_coordinates() {
        let g = Grid::build(Vec2::new(-2.0, 3.0), Vec2::new(8.0, 13.0), 1.0, &[]);
        for x in
            [-1e300, -3.0, -2.5, -2.0 - 1e-12, -2.0, -1.5, -1e-12, 0.0, 0.999_999, 1.0, 5.5, 7.999, 8.0, 9.0, 1e300]
        {
            let floor = ((x + 2.0) / 1.0_f64).floor().clamp(0.0, 9.0) as usize;
            assert_eq!(g.cell_of(Vec2::new(x, 3.0)).0, floor, "x = {x}");
            assert_eq!(
                g.cell_of(Vec2::new(-2.0, x + 5.0)).1,
                ((x + 2.0).floor().clamp(0.0, 9.0)) as usize,
                "y = {}",
                x + 5.0
            );
        }
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (ix, iy) = g.cell_of(Vec2::new(bad, bad));
            assert!(ix <= 9 && iy <= 9, "{bad}: ({ix}, {iy})");
        }
        assert_eq!(g.cell_of(Vec2::new(f64::INFINITY, f64::NEG_INFINITY)), (9, 0));
    }
}
