//! Walls from the occupied/free boundary: contour runs ([`crate::contour`]) split by core's
//! IEPF and fitted by core's orthogonal regression, then collinear pieces fused.

use fuzzyloc_core::geometry::{Point2, Vector2};
use fuzzyloc_core::map::Wall;
use fuzzyloc_core::segment::{fit_line, iepf_split, ExtractorConfig, LineFit};

use crate::contour::{despeckle, trace_runs, Run};
use crate::grid::OccupancyGrid;

/// Parameters of [`extract_walls`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtractConfig {
    /// IEPF split tolerance (ρ_max): every boundary point of a piece lies within this of its
    /// chord, metres; raised to half a cell on coarse maps. Default 0.05 m.
    pub split_tolerance_m: f64,
    /// Fewest boundary points in a piece (IEPF N_min). Default 3.
    pub min_points: usize,
    /// 8-connected occupied regions of fewer cells are specks and dropped. Default 3.
    pub min_region_cells: usize,
    /// Shortest wall kept, metres. Default 0.1 m (the sides of a 0.3 m pillar are ~0.15 m).
    pub min_wall_length_m: f64,
    /// Fusing collinear pieces: largest direction difference, radians. Default 5°.
    pub fuse_max_angle_rad: f64,
    /// Fusing: largest gap between the pieces along the line, metres. Default 0.15 m.
    pub fuse_max_gap_m: f64,
    /// Fusing: largest distance of a piece's endpoints from the other's line, in cells.
    /// Default 1.5: the two faces of a wall one cell thick (one cell apart) become one line
    /// through the cells' centres; the faces of thicker walls stay two walls, as a laser
    /// sees them.
    pub fuse_max_offset_cells: f64,
}

impl Default for ExtractConfig {
    fn default() -> Self {
        Self {
            split_tolerance_m: 0.05,
            min_points: 3,
            min_region_cells: 3,
            min_wall_length_m: 0.1,
            fuse_max_angle_rad: 5f64.to_radians(),
            fuse_max_gap_m: 0.15,
            fuse_max_offset_cells: 1.5,
        }
    }
}

/// The walls of a grid, in the **grid frame** (metres), and what the extraction did.
#[derive(Debug, Clone, PartialEq)]
pub struct Extraction {
    pub walls: Vec<Wall>,
    /// Free-facing boundary runs traced.
    pub runs: usize,
    /// IEPF pieces fitted, before fusing.
    pub pieces: usize,
    /// Occupied cells dropped as specks.
    pub speck_cells: usize,
    /// 90 % quantile of the boundary points' distance from their wall, metres.
    pub residual_p90_m: f64,
}

/// A wall being built: the boundary points its line is fitted to, the line, and its extent
/// (the wall is the extent's two points projected on the line).
struct Piece {
    points: Vec<Point2<f64>>,
    fit: LineFit,
    ends: [Point2<f64>; 2],
}

impl Piece {
    /// The piece of one IEPF group. IEPF shares each split point between both groups, so a
    /// group starts and ends on the corner edges of its neighbours, half a cell off its own
    /// line: up to two such end points on each side are left out of the fit (on a short face
    /// they tilt it by degrees) but still bound its extent.
    fn from_group(group: &[Point2<f64>], resolution_m: f64) -> Option<Piece> {
        let n = group.len();
        // The ends are judged against the line of the group's inner points.
        let k = if n >= 9 { 2 } else { usize::from(n >= 5) };
        let inner = fit_line(&group[k..n - k]).or_else(|| fit_line(group))?;
        let off = |p: &Point2<f64>| inner.line.signed_distance(*p).abs() > 0.35 * resolution_m;
        let lo = group[..k].iter().take_while(|p| off(p)).count();
        let hi = n - group[n - k..].iter().rev().take_while(|p| off(p)).count();
        let fit = fit_line(&group[lo..hi])?;
        let ends = extremes(&fit, group.iter().copied());
        Some(Piece {
            points: group[lo..hi].to_vec(),
            fit,
            ends,
        })
    }

    fn length_m(&self) -> f64 {
        (self.ends[1] - self.ends[0])
            .dot(&self.fit.line.direction())
            .abs()
    }

    fn wall(&self) -> Wall {
        let (a, b) = (
            self.fit.line.project(self.ends[0]),
            self.fit.line.project(self.ends[1]),
        );
        Wall::new(a.x, a.y, b.x, b.y)
    }

    fn max_residual_m(&self) -> f64 {
        self.points
            .iter()
            .map(|p| self.fit.line.signed_distance(*p).abs())
            .fold(0.0, f64::max)
    }
}

/// The first and last of `points` along the direction of `fit`.
fn extremes(fit: &LineFit, points: impl Iterator<Item = Point2<f64>>) -> [Point2<f64>; 2] {
    let d = fit.line.direction();
    let (mut lo, mut hi) = ((f64::INFINITY, fit.start), (f64::NEG_INFINITY, fit.end));
    for p in points {
        let t = p.coords.dot(&d);
        if t < lo.0 {
            lo = (t, p);
        }
        if t > hi.0 {
            hi = (t, p);
        }
    }
    [lo.1, hi.1]
}

/// Extracts the walls of `grid` (see the module docs), longest first.
pub fn extract_walls(grid: &OccupancyGrid, cfg: &ExtractConfig) -> Extraction {
    let tol_m = cfg.split_tolerance_m.max(0.5 * grid.resolution_m);
    let (mask, speck_cells) = despeckle(grid, cfg.min_region_cells);
    let runs = trace_runs(grid, &mask);
    let iepf = ExtractorConfig {
        min_points: cfg.min_points.max(2),
        rho_max_m: tol_m,
        rho_max_per_m: 0.0,
        merge_adjacent: true,
        ..ExtractorConfig::default()
    };
    let mut pieces = Vec::new();
    for run in &runs {
        split_run(run, &iepf, grid.resolution_m, &mut pieces);
    }
    let n_pieces = pieces.len();
    let fuse = Fuse {
        max_sin: cfg.fuse_max_angle_rad.sin(),
        max_gap_m: cfg.fuse_max_gap_m,
        max_offset_m: cfg.fuse_max_offset_cells * grid.resolution_m,
        // The faces of a one-cell wall lie half a cell off their joint line, plus the
        // staircase of a sloped one.
        max_residual_m: tol_m.max(0.75 * grid.resolution_m),
    };
    let mut walls = fuse.all(pieces);
    walls.retain(|p| p.length_m() >= cfg.min_wall_length_m);
    walls.sort_by(|a, b| b.length_m().total_cmp(&a.length_m()));
    let mut residuals: Vec<f64> = walls
        .iter()
        .flat_map(|w| {
            w.points
                .iter()
                .map(|p| w.fit.line.signed_distance(*p).abs())
        })
        .collect();
    residuals.sort_by(f64::total_cmp);
    // The project's one quantile rule (linear interpolation between ranks).
    let residual_p90_m = fuzzyloc_score::stats::quantile_sorted(&residuals, 0.9).unwrap_or(0.0);
    Extraction {
        walls: walls.iter().map(Piece::wall).collect(),
        runs: runs.len(),
        pieces: n_pieces,
        speck_cells,
        residual_p90_m,
    }
}

/// IEPF on one run; each group becomes a fitted piece.
fn split_run(run: &Run, iepf: &ExtractorConfig, resolution_m: f64, out: &mut Vec<Piece>) {
    let mut pts = run.points.clone();
    if run.closed && pts.len() > 2 {
        // A closed loop starts at its point farthest from the centroid (a corner, on a
        // polygon) and ends there again, so no wall is cut at an arbitrary start.
        let n = pts.len() as f64;
        let c = pts.iter().fold(Vector2::zeros(), |s, p| s + p.coords) / n;
        let far = (0..pts.len())
            .max_by(|&a, &b| {
                (pts[a].coords - c)
                    .norm()
                    .total_cmp(&(pts[b].coords - c).norm())
            })
            .unwrap_or(0);
        pts.rotate_left(far);
        pts.push(pts[0]);
    }
    if pts.len() < iepf.min_points {
        return;
    }
    // Constant ρ_max: the "ranges" only matter when it grows with range.
    let ranges = vec![0.0; pts.len()];
    let (mut stack, mut groups) = (Vec::new(), Vec::new());
    iepf_split(
        &pts,
        &ranges,
        0,
        pts.len() - 1,
        iepf,
        &mut stack,
        &mut groups,
    );
    for (i, j) in groups {
        if let Some(p) = Piece::from_group(&pts[i..=j], resolution_m) {
            out.push(p);
        }
    }
}

/// The fusing rule for collinear pieces.
struct Fuse {
    max_sin: f64,
    max_gap_m: f64,
    max_offset_m: f64,
    max_residual_m: f64,
}

impl Fuse {
    /// Whether `b` lies along `a` closely enough to be one wall with it (cheap tests only).
    fn compatible(&self, a: &Piece, b: &Piece) -> bool {
        let (da, db) = (a.fit.line.direction(), b.fit.line.direction());
        if (da.x * db.y - da.y * db.x).abs() > self.max_sin {
            return false;
        }
        let (wa, wb) = (a.wall(), b.wall());
        let line = a.fit.line;
        if line.signed_distance(wb.a).abs() > self.max_offset_m
            || line.signed_distance(wb.b).abs() > self.max_offset_m
        {
            return false;
        }
        let t = |p: Point2<f64>| p.coords.dot(&da);
        let (a0, a1) = minmax(t(wa.a), t(wa.b));
        let (b0, b1) = minmax(t(wb.a), t(wb.b));
        (b0 - a1).max(a0 - b1) <= self.max_gap_m
    }

    /// `a` and `b` as one piece, if their joint fit still explains every point.
    fn merged(&self, a: &Piece, b: &Piece) -> Option<Piece> {
        let mut points = Vec::with_capacity(a.points.len() + b.points.len());
        points.extend_from_slice(&a.points);
        points.extend_from_slice(&b.points);
        let fit = fit_line(&points)?;
        let ends = extremes(&fit, a.ends.iter().chain(&b.ends).copied());
        let p = Piece { points, fit, ends };
        (p.max_residual_m() <= self.max_residual_m).then_some(p)
    }

    /// Fuses until no two pieces fuse; longer pieces absorb shorter ones first.
    fn all(&self, mut pieces: Vec<Piece>) -> Vec<Piece> {
        loop {
            pieces.sort_by(|a, b| b.length_m().total_cmp(&a.length_m()));
            let mut merged_any = false;
            let mut i = 0;
            while i < pieces.len() {
                let mut j = i + 1;
                while j < pieces.len() {
                    let m = if self.compatible(&pieces[i], &pieces[j]) {
                        self.merged(&pieces[i], &pieces[j])
                    } else {
                        None
                    };
                    match m {
                        Some(m) => {
                            pieces[i] = m;
                            pieces.swap_remove(j);
                            merged_any = true;
                        }
                        None => j += 1,
                    }
                }
                i += 1;
            }
            if !merged_any {
                return pieces;
            }
        }
    }
}

fn minmax(a: f64, b: f64) -> (f64, f64) {
    (a.min(b), a.max(b))
}
