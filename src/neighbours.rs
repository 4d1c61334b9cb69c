//! Spatial neighbour search: a uniform grid of square cells over the agents' positions,
//! so that finding every agent within a radius costs the agents in the cells the circle
//! touches, not all N. One grid per step serves every agent's query, for riskshare's
//! decision and for ORCA alike (the same neighbour lists feed both).

use crate::model::Vec2;

/// The agents' indices bucketed by cell (a counting sort: `items[starts[c]..starts[c+1]]`
/// are the agents in cell `c`, ascending).
#[derive(Clone, Debug, Default)]
pub struct Grid {
    cell: f64,
    origin: Vec2,
    cols: usize,
    rows: usize,
    starts: Vec<usize>,
    items: Vec<usize>,
    scratch: Vec<usize>,
}

impl Grid {
    /// Rebuilds the grid over `positions` with cells of side `cell` (m), typically the
    /// query radius. The side grows when the positions spread over more than about four
    /// cells per agent (the queries stay exact, only slower), and a non-finite or
    /// non-positive `cell`, or a non-finite position, gives a single cell.
    pub fn rebuild(&mut self, positions: &[Vec2], cell: f64) {
        let n = positions.len();
        let finite = positions.iter().all(|p| p.x.is_finite() && p.y.is_finite());
        let (mut lo, mut hi) = (Vec2::repeat(f64::INFINITY), Vec2::repeat(f64::NEG_INFINITY));
        for p in positions {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let extent = if n > 0 { (hi - lo).max() } else { 0.0 };
        let max_cells = (4 * n).max(1) as f64;
        let usable = finite && cell.is_finite() && cell > 0.0 && extent.is_finite();
        self.cell = if usable {
            cell.max(extent / max_cells.sqrt())
        } else {
            f64::INFINITY
        };
        self.origin = if n > 0 && finite { lo } else { Vec2::zeros() };
        let span = |len: f64| -> usize {
            if self.cell.is_finite() {
                (len / self.cell).floor() as usize + 1
            } else {
                1
            }
        };
        self.cols = span(hi.x - lo.x).max(1);
        self.rows = span(hi.y - lo.y).max(1);
        let cells = self.cols * self.rows;
        self.starts.clear();
        self.starts.resize(cells + 1, 0);
        self.scratch.clear();
        for p in positions {
            let c = self.cell_of(*p);
            self.scratch.push(c);
            self.starts[c + 1] += 1;
        }
        for c in 0..cells {
            self.starts[c + 1] += self.starts[c];
        }
        self.items.clear();
        self.items.resize(n, 0);
        let mut fill = self.starts.clone();
        for (i, &c) in self.scratch.iter().enumerate() {
            self.items[fill[c]] = i;
            fill[c] += 1;
        }
    }

    /// The cell index of `p` (clamped into the grid).
    fn cell_of(&self, p: Vec2) -> usize {
        let (cx, cy) = self.coords(p);
        cy * self.cols + cx
    }

    fn coords(&self, p: Vec2) -> (usize, usize) {
        if !self.cell.is_finite() {
            return (0, 0);
        }
        let f = |v: f64, o: f64, len: usize| -> usize {
            let k = ((v - o) / self.cell).floor();
            if k.is_nan() || k < 0.0 {
                0
            } else {
                (k as usize).min(len - 1)
            }
        };
        (
            f(p.x, self.origin.x, self.cols),
            f(p.y, self.origin.y, self.rows),
        )
    }

    /// Every index `k` with `(positions[k] - p).norm_squared() <= radius^2` (the test the
    /// decision itself applies, so both find the same agents), ascending, into `out`
    /// (cleared first). `positions` must be the ones the grid was built over.
    pub fn within(&self, positions: &[Vec2], p: Vec2, radius: f64, out: &mut Vec<usize>) {
        out.clear();
        let r2 = radius * radius;
        let ((x0, y0), (x1, y1)) = if radius.is_finite() {
            (
                self.coords(p - Vec2::repeat(radius)),
                self.coords(p + Vec2::repeat(radius)),
            )
        } else {
            ((0, 0), (self.cols - 1, self.rows - 1))
        };
        for cy in y0..=y1 {
            let row = cy * self.cols;
            let (a, b) = (self.starts[row + x0], self.starts[row + x1 + 1]);
            out.extend(
                self.items[a..b]
                    .iter()
                    .copied()
                    .filter(|&k| (positions[k] - p).norm_squared() <= r2),
            );
        }
        out.sort_unstable();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(positions: &[Vec2], p: Vec2, r: f64) -> Vec<usize> {
        (0..positions.len())
            .filter(|&k| (positions[k] - p).norm_squared() <= r * r)
            .collect()
    }

    #[test]
    fn grid_queries_find_exactly_the_agents_a_scan_finds() {
        // A deterministic spread: clustered, far outliers, duplicates, points on cell edges.
        let mut positions: Vec<Vec2> = (0..400)
            .map(|k| {
                let t = k as f64 * 0.7;
                Vec2::new(
                    (t * 1.3).sin() * 20.0 + (k % 7) as f64,
                    (t * 0.9).cos() * 15.0,
                )
            })
            .collect();
        positions.extend([
            Vec2::new(1e4, -3e3),
            Vec2::new(3.0, 3.0),
            Vec2::new(3.0, 3.0),
        ]);
        let mut grid = Grid::default();
        let mut out = Vec::new();
        for cell in [0.5, 3.0, 50.0, f64::NAN] {
            grid.rebuild(&positions, cell);
            for (q, r) in [
                (0usize, 3.0),
                (10, 0.0),
                (401, 3.0),
                (402, 1e5),
                (7, f64::INFINITY),
            ] {
                grid.within(&positions, positions[q], r, &mut out);
                assert_eq!(
                    out,
                    brute(&positions, positions[q], r),
                    "cell {cell}, query {q}, r {r}"
                );
            }
        }
    }

    #[test]
    fn an_empty_grid_answers_nothing() {
        let mut grid = Grid::default();
        grid.rebuild(&[], 3.0);
        let mut out = vec![1];
        grid.within(&[], Vec2::zeros(), 3.0, &mut out);
        assert!(out.is_empty());
    }
}
