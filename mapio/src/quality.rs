//! How well a line map explains an occupancy grid, both ways.

use fuzzyloc_core::geometry::Point2;
use fuzzyloc_core::map::Wall;

use crate::grid::{Cell, OccupancyGrid};

/// Agreement of walls with a grid within a tolerance (the import's targets: ≥ 85 % of the
/// boundary cells, ≥ 90 % of each wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quality {
    pub tolerance_m: f64,
    /// Occupied cells with a free 4-neighbour (specks included: they are data too).
    pub boundary_cells: usize,
    /// Share of them whose centre lies within the tolerance of a wall.
    pub boundary_share: f64,
    pub walls: usize,
    pub wall_length_m: f64,
    /// Share of the total wall length within the tolerance of an occupied cell's centre.
    pub wall_share: f64,
    /// The smallest such share of a single wall (1 without walls).
    pub worst_wall_share: f64,
    /// Walls of which less than 90 % lies within the tolerance of an occupied cell.
    pub walls_below_90: usize,
}

fn dist_to_wall(p: Point2<f64>, w: &Wall) -> f64 {
    let d = w.b - w.a;
    let l2 = d.norm_squared();
    let t = if l2 > 0.0 {
        ((p - w.a).dot(&d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (w.a + d * t - p).norm()
}

/// Walls registered in square buckets of the grid frame, for near-wall queries.
struct Buckets {
    size_m: f64,
    cols: usize,
    rows: usize,
    lists: Vec<Vec<u32>>,
}

impl Buckets {
    fn new(walls: &[Wall], grid: &OccupancyGrid, pad_m: f64) -> Buckets {
        let size_m = 1.0f64.max(4.0 * pad_m);
        let cols = ((grid.width as f64 * grid.resolution_m) / size_m)
            .ceil()
            .max(1.0) as usize;
        let rows = ((grid.height as f64 * grid.resolution_m) / size_m)
            .ceil()
            .max(1.0) as usize;
        let mut lists = vec![Vec::new(); cols * rows];
        let idx = |v: f64, n: usize| ((v / size_m).floor().max(0.0) as usize).min(n - 1);
        for (k, w) in walls.iter().enumerate() {
            let (x0, x1) = (w.a.x.min(w.b.x) - pad_m, w.a.x.max(w.b.x) + pad_m);
            let (y0, y1) = (w.a.y.min(w.b.y) - pad_m, w.a.y.max(w.b.y) + pad_m);
            for r in idx(y0, rows)..=idx(y1, rows) {
                for c in idx(x0, cols)..=idx(x1, cols) {
                    lists[r * cols + c].push(k as u32);
                }
            }
        }
        Buckets {
            size_m,
            cols,
            rows,
            lists,
        }
    }

    /// Walls that may lie within the padding of `p` (all of them for points outside the grid).
    fn near(&self, p: Point2<f64>) -> &[u32] {
        let c = (p.x / self.size_m).floor();
        let r = (p.y / self.size_m).floor();
        if c < 0.0 || r < 0.0 || c as usize >= self.cols || r as usize >= self.rows {
            return &[];
        }
        &self.lists[r as usize * self.cols + c as usize]
    }
}

/// Measures `walls` (map frame) against `grid` within `tolerance_m`.
pub fn measure(grid: &OccupancyGrid, walls_map: &[Wall], tolerance_m: f64) -> Quality {
    let walls: Vec<Wall> = walls_map
        .iter()
        .map(|w| {
            let (a, b) = (grid.to_grid(w.a), grid.to_grid(w.b));
            Wall::new(a.x, a.y, b.x, b.y)
        })
        .collect();
    let buckets = Buckets::new(&walls, grid, tolerance_m);
    let (mut boundary, mut near) = (0usize, 0usize);
    for row in 0..grid.height {
        for col in 0..grid.width {
            if !grid.is_boundary(col, row) {
                continue;
            }
            boundary += 1;
            let p = grid.cell_centre(col, row);
            if buckets
                .near(p)
                .iter()
                .any(|&k| dist_to_wall(p, &walls[k as usize]) <= tolerance_m)
            {
                near += 1;
            }
        }
    }
    let (mut total_m, mut covered_m) = (0.0, 0.0);
    let (mut worst, mut below) = (1.0f64, 0usize);
    for w in &walls {
        let share = wall_share_near_occupied(grid, w, tolerance_m);
        total_m += w.length_m();
        covered_m += share * w.length_m();
        worst = worst.min(share);
        if share < 0.9 {
            below += 1;
        }
    }
    Quality {
        tolerance_m,
        boundary_cells: boundary,
        boundary_share: if boundary == 0 {
            1.0
        } else {
            near as f64 / boundary as f64
        },
        walls: walls.len(),
        wall_length_m: total_m,
        wall_share: if total_m > 0.0 {
            covered_m / total_m
        } else {
            1.0
        },
        worst_wall_share: worst,
        walls_below_90: below,
    }
}

/// Share of wall `w` (grid frame) within `tol_m` of an occupied cell's centre, sampled every
/// quarter cell.
fn wall_share_near_occupied(grid: &OccupancyGrid, w: &Wall, tol_m: f64) -> f64 {
    let res = grid.resolution_m;
    let n = ((w.length_m() / (0.25 * res)).ceil() as usize).max(1);
    let reach = (tol_m / res).ceil() as isize + 1;
    let mut hit = 0usize;
    for k in 0..n {
        let p = w.a + (w.b - w.a) * ((k as f64 + 0.5) / n as f64);
        let (c0, r0) = ((p.x / res).floor() as isize, (p.y / res).floor() as isize);
        let found = (r0 - reach..=r0 + reach).any(|r| {
            (c0 - reach..=c0 + reach).any(|c| {
                grid.get_or_unknown(c, r) == Cell::Occupied
                    && (grid.cell_centre(c as usize, r as usize) - p).norm() <= tol_m
            })
        });
        hit += usize::from(found);
    }
    hit as f64 / n as f64
}
