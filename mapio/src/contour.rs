//! Contour tracing of the occupied/free boundary on the cracks between cells.
//!
//! Every side of an occupied cell whose neighbour is not occupied is a directed edge with the
//! occupied cell on its left; following them gives closed loops around each 8-connected
//! occupied region (and around its holes). At a vertex where two occupied cells touch only
//! diagonally the loop turns right, so a staircase one cell thick stays one region. A loop's
//! edges whose right-hand neighbour is free form the *runs* that walls are fitted to; edges
//! facing unknown cells or the outside end a run (unknown-only regions give no run at all).
//! Each run is the sequence of its edges' midpoints: the surface a laser would see.

use fuzzyloc_core::geometry::Point2;

use crate::grid::{Cell, OccupancyGrid};

/// A chain of boundary points facing free space, grid frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    pub points: Vec<Point2<f64>>,
    /// The run is a whole loop (its last point is followed by its first).
    pub closed: bool,
}

/// Directions of travel along an edge: east, north, west, south.
const DIRS: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

/// The occupied mask of `grid` with 8-connected occupied regions of fewer than
/// `min_region_cells` cells removed (specks: noise, a person, a chair leg); removed cells are
/// treated as free. Returns the mask and the number of cells removed.
pub fn despeckle(grid: &OccupancyGrid, min_region_cells: usize) -> (Vec<bool>, usize) {
    let (w, h) = (grid.width, grid.height);
    let mut occ: Vec<bool> = grid.cells().iter().map(|c| *c == Cell::Occupied).collect();
    if min_region_cells <= 1 {
        return (occ, 0);
    }
    let mut seen = vec![false; w * h];
    let mut region = Vec::new();
    let mut stack = Vec::new();
    let mut removed = 0;
    for start in 0..w * h {
        if !occ[start] || seen[start] {
            continue;
        }
        region.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(k) = stack.pop() {
            region.push(k);
            let (c, r) = ((k % w) as i64, (k / w) as i64);
            for dr in -1..=1 {
                for dc in -1..=1 {
                    let (nc, nr) = (c + dc, r + dr);
                    if nc < 0 || nr < 0 || nc >= w as i64 || nr >= h as i64 {
                        continue;
                    }
                    let n = nr as usize * w + nc as usize;
                    if occ[n] && !seen[n] {
                        seen[n] = true;
                        stack.push(n);
                    }
                }
            }
        }
        if region.len() < min_region_cells {
            removed += region.len();
            for &k in &region {
                occ[k] = false;
            }
        }
    }
    (occ, removed)
}

/// The free-facing runs of every boundary loop of the occupied `mask` (see the module docs).
/// A cell outside `mask` counts as free when `grid` says free or when it was a removed speck.
pub fn trace_runs(grid: &OccupancyGrid, mask: &[bool]) -> Vec<Run> {
    let tracer = Tracer { grid, mask };
    let (w, h) = (grid.width, grid.height);
    // One visited flag per (cell, side); side = direction of the edge with the cell on its left.
    let mut visited = vec![0u8; w * h];
    let mut runs = Vec::new();
    let mut edges = Vec::new();
    for row in 0..h as i64 {
        for col in 0..w as i64 {
            if !tracer.occupied(col, row) {
                continue;
            }
            for d in 0..4 {
                let v = start_vertex(col, row, d);
                if !tracer.edge_exists(v, d)
                    || visited[(row as usize) * w + col as usize] & (1 << d) != 0
                {
                    continue;
                }
                edges.clear();
                tracer.follow(v, d, &mut visited, &mut edges);
                split_runs(&edges, grid.resolution_m, &mut runs);
            }
        }
    }
    runs
}

/// The vertex an edge with cell (`col`, `row`) on its left starts from, for direction `d`.
fn start_vertex(col: i64, row: i64, d: usize) -> (i64, i64) {
    match d {
        0 => (col, row),
        1 => (col + 1, row),
        2 => (col + 1, row + 1),
        _ => (col, row + 1),
    }
}

/// The cells left and right of the edge from vertex `v` in direction `d`.
fn sides(v: (i64, i64), d: usize) -> ((i64, i64), (i64, i64)) {
    let (x, y) = v;
    match d {
        0 => ((x, y), (x, y - 1)),
        1 => ((x - 1, y), (x, y)),
        2 => ((x - 1, y - 1), (x - 1, y)),
        _ => ((x, y - 1), (x - 1, y - 1)),
    }
}

/// One traced edge: its midpoint (in cells) and whether the cell on its right is free.
#[derive(Debug, Clone, Copy)]
struct Edge {
    mid_x: f64,
    mid_y: f64,
    faces_free: bool,
}

struct Tracer<'a> {
    grid: &'a OccupancyGrid,
    mask: &'a [bool],
}

impl Tracer<'_> {
    fn occupied(&self, col: i64, row: i64) -> bool {
        col >= 0
            && row >= 0
            && (col as usize) < self.grid.width
            && (row as usize) < self.grid.height
            && self.mask[row as usize * self.grid.width + col as usize]
    }

    fn edge_exists(&self, v: (i64, i64), d: usize) -> bool {
        let (l, r) = sides(v, d);
        self.occupied(l.0, l.1) && !self.occupied(r.0, r.1)
    }

    fn faces_free(&self, cell: (i64, i64)) -> bool {
        // Not occupied in the mask: free in the grid, or a removed speck (then free space).
        let c = self.grid.get_or_unknown(cell.0 as isize, cell.1 as isize);
        c == Cell::Free || (c == Cell::Occupied && !self.occupied(cell.0, cell.1))
    }

    /// Follows the loop through edge (`v0`, `d0`) back to it, appending its edges.
    fn follow(&self, v0: (i64, i64), d0: usize, visited: &mut [u8], out: &mut Vec<Edge>) {
        let (mut v, mut d) = (v0, d0);
        loop {
            let (l, r) = sides(v, d);
            visited[l.1 as usize * self.grid.width + l.0 as usize] |= 1 << d;
            out.push(Edge {
                mid_x: v.0 as f64 + 0.5 * DIRS[d].0 as f64,
                mid_y: v.1 as f64 + 0.5 * DIRS[d].1 as f64,
                faces_free: self.faces_free(r),
            });
            v = (v.0 + DIRS[d].0, v.1 + DIRS[d].1);
            // Right turn first: at a diagonal touch it joins the two cells (8-connectivity);
            // elsewhere exactly one of the three continuations exists.
            d = [(d + 3) % 4, d, (d + 1) % 4]
                .into_iter()
                .find(|&nd| self.edge_exists(v, nd))
                .expect("a boundary loop always continues");
            if v == v0 && d == d0 {
                return;
            }
        }
    }
}

/// Appends the maximal free-facing stretches of the closed loop `edges` to `out`.
fn split_runs(edges: &[Edge], resolution_m: f64, out: &mut Vec<Run>) {
    let n = edges.len();
    let point = |e: &Edge| Point2::new(e.mid_x * resolution_m, e.mid_y * resolution_m);
    let Some(first_blocked) = edges.iter().position(|e| !e.faces_free) else {
        out.push(Run {
            points: edges.iter().map(point).collect(),
            closed: true,
        });
        return;
    };
    // Start right after a blocked edge, so no run wraps around the loop's start.
    let mut current: Vec<Point2<f64>> = Vec::new();
    for k in 1..=n {
        let e = &edges[(first_blocked + k) % n];
        if e.faces_free {
            current.push(point(e));
        } else if !current.is_empty() {
            out.push(Run {
                points: std::mem::take(&mut current),
                closed: false,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::geometry::Pose2;

    /// A grid from text rows, top row first: `#` occupied, `.` free, `?` unknown.
    pub(crate) fn grid_from(rows: &[&str]) -> OccupancyGrid {
        let h = rows.len();
        let w = rows[0].len();
        let mut g = OccupancyGrid::new(w, h, 1.0, Pose2::IDENTITY, Cell::Free);
        for (k, line) in rows.iter().enumerate() {
            for (col, ch) in line.chars().enumerate() {
                let c = match ch {
                    '#' => Cell::Occupied,
                    '?' => Cell::Unknown,
                    _ => Cell::Free,
                };
                g.set(col, h - 1 - k, c);
            }
        }
        g
    }

    fn runs(rows: &[&str], min_region: usize) -> Vec<Run> {
        let g = grid_from(rows);
        let (mask, _) = despeckle(&g, min_region);
        trace_runs(&g, &mask)
    }

    #[test]
    fn a_block_in_free_space_is_one_closed_run_of_its_perimeter() {
        let r = runs(&["....", ".##.", ".##.", "...."], 1);
        assert_eq!(r.len(), 1);
        assert!(r[0].closed);
        assert_eq!(r[0].points.len(), 8, "2 × 2 block: 8 unit edges");
        // Midpoints lie on the block's sides x ∈ {1, 3}, y ∈ {1, 3}.
        for p in &r[0].points {
            let on_x = (p.x - 1.0).abs() < 1e-12 || (p.x - 3.0).abs() < 1e-12;
            let on_y = (p.y - 1.0).abs() < 1e-12 || (p.y - 3.0).abs() < 1e-12;
            assert!(on_x ^ on_y, "{p:?}");
        }
    }

    #[test]
    fn a_diagonal_staircase_is_one_region_and_one_loop() {
        let r = runs(&[".....", "...#.", "..#..", ".#...", "....."], 1);
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].points.len(), 12, "three cells, four free sides each");
    }

    #[test]
    fn edges_facing_unknown_or_the_outside_end_runs() {
        // A wall along the top border with free space below, unknown at the right end.
        let r = runs(&["#####", "...??", "....."], 1);
        let total: usize = r.iter().map(|x| x.points.len()).sum();
        assert_eq!(
            total, 3,
            "only the three bottom sides facing free cells: {r:?}"
        );
        assert!(r.iter().all(|x| !x.closed));
        // Occupied cells bordering only unknown give nothing.
        assert!(runs(&["?????", "?###?", "?????"], 1).is_empty());
    }

    #[test]
    fn specks_are_removed_and_count_as_free() {
        let rows = ["......", ".#....", "......", "...###", "...###"];
        let g = grid_from(&rows);
        let (mask, removed) = despeckle(&g, 2);
        assert_eq!(removed, 1);
        let r = trace_runs(&g, &mask);
        assert_eq!(r.len(), 1, "only the big block: {r:?}");
        assert!(!r[0].closed, "it touches the border (outside is unknown)");
        assert_eq!(r[0].points.len(), 5, "3 on top + 2 on its left side");
    }

    #[test]
    fn a_hole_is_traced_as_its_own_loop() {
        let r = runs(&["#####", "#...#", "#####"], 1);
        assert_eq!(r.len(), 1, "the outer loop faces the outside only: {r:?}");
        assert!(r[0].closed);
        assert_eq!(r[0].points.len(), 8, "the hole's 3 + 3 + 1 + 1 sides");
    }
}

/// The occupied region's outline as walls, exactly: every side of an occupied cell whose
/// neighbour is not occupied (free, unknown or outside), consecutive sides along one grid line
/// joined. Grid frame, metres. A simulated world drawn this way is the raster itself, as the
/// laser of the simulator sees walls (`fuzzyloc map import --world-out`).
pub fn outline_walls(grid: &OccupancyGrid) -> Vec<fuzzyloc_core::map::Wall> {
    let (w, h) = (grid.width as i64, grid.height as i64);
    let occ = |c: i64, r: i64| {
        c >= 0 && r >= 0 && c < w && r < h && grid.get(c as usize, r as usize) == Cell::Occupied
    };
    let res = grid.resolution_m;
    let mut walls = Vec::new();
    // Horizontal sides on grid line y = r (between rows r − 1 and r), joined along x.
    for r in 0..=h {
        let mut start: Option<i64> = None;
        for c in 0..=w {
            let side = c < w && occ(c, r) != occ(c, r - 1);
            match (side, start) {
                (true, None) => start = Some(c),
                (false, Some(s)) => {
                    walls.push(fuzzyloc_core::map::Wall::new(
                        s as f64 * res,
                        r as f64 * res,
                        c as f64 * res,
                        r as f64 * res,
                    ));
                    start = None;
                }
                _ => {}
            }
        }
    }
    // Vertical sides on grid line x = c, joined along y.
    for c in 0..=w {
        let mut start: Option<i64> = None;
        for r in 0..=h {
            let side = r < h && occ(c, r) != occ(c - 1, r);
            match (side, start) {
                (true, None) => start = Some(r),
                (false, Some(s)) => {
                    walls.push(fuzzyloc_core::map::Wall::new(
                        c as f64 * res,
                        s as f64 * res,
                        c as f64 * res,
                        r as f64 * res,
                    ));
                    start = None;
                }
                _ => {}
            }
        }
    }
    walls
}

#[cfg(test)]
mod outline_tests {
    use super::tests::grid_from;
    use super::*;

    #[test]
    fn the_outline_is_every_occupied_side_joined_along_grid_lines() {
        // An L of three cells and a lone cell touching it diagonally.
        let g = grid_from(&["#...", "##.#", "...."]);
        let walls = outline_walls(&g);
        let total: f64 = walls.iter().map(|w| w.length_m()).sum();
        assert_eq!(total, 8.0 + 4.0, "L perimeter 8, lone cell 4");
        // The L's bottom side is one wall of two cells: y = 1, x from 0 to 2.
        assert!(
            walls
                .iter()
                .any(|w| w.a.y == 1.0 && w.b.y == 1.0 && w.a.x == 0.0 && w.b.x == 2.0),
            "{walls:?}"
        );
        assert_eq!(walls.len(), 6 + 4);
    }
}
