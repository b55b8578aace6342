//! Alternative wall extraction for `map import` (measured against contour tracing): scans
//! ray-cast in the occupancy grid from sampled free cells, fed through `map build`'s builder.

use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::map::Wall;
use fuzzyloc_core::scan::Scan;
use fuzzyloc_core::segment::ExtractorConfig;
use fuzzyloc_mapio::{Cell, OccupancyGrid};

use super::mapbuild::{MapBuildConfig, MapBuilder};

/// Range to the first occupied cell from `o` (grid frame, metres) along `angle_rad`, by
/// stepping cell to cell (Amanatides–Woo); `None` at unknown space, the border or max range.
fn cast(grid: &OccupancyGrid, o: Point2<f64>, angle_rad: f64, max_m: f64) -> Option<f64> {
    let res = grid.resolution_m;
    let (dx, dy) = (angle_rad.cos(), angle_rad.sin());
    let (mut c, mut r) = ((o.x / res).floor() as isize, (o.y / res).floor() as isize);
    let step_c = if dx > 0.0 { 1 } else { -1 };
    let step_r = if dy > 0.0 { 1 } else { -1 };
    let next = |cell: isize, step: isize, p: f64, d: f64| {
        if d.abs() < 1e-12 {
            f64::INFINITY
        } else {
            let edge = (cell + isize::from(step > 0)) as f64 * res;
            (edge - p) / d
        }
    };
    let (mut t_c, mut t_r) = (next(c, step_c, o.x, dx), next(r, step_r, o.y, dy));
    let (dt_c, dt_r) = (res / dx.abs().max(1e-12), res / dy.abs().max(1e-12));
    loop {
        let t = if t_c < t_r {
            c += step_c;
            let t = t_c;
            t_c += dt_c;
            t
        } else {
            r += step_r;
            let t = t_r;
            t_r += dt_r;
            t
        };
        if t > max_m {
            return None;
        }
        match grid.get_or_unknown(c, r) {
            Cell::Occupied => return Some(t),
            Cell::Unknown => return None,
            Cell::Free => {}
        }
    }
}

/// Walls (map frame) from 360° scans of 0.5° taken every `spacing_m` on free cells.
pub fn walls_by_raycast(grid: &OccupancyGrid, spacing_m: f64, cfg: MapBuildConfig) -> Vec<Wall> {
    const MAX_RANGE_M: f64 = 10.0;
    let inc = 0.5f64.to_radians();
    let n_beams = 720;
    let mut b = MapBuilder::new(cfg, ExtractorConfig::default(), Pose2::IDENTITY);
    let step = ((spacing_m / grid.resolution_m).round() as usize).max(1);
    for row in (step / 2..grid.height).step_by(step) {
        for col in (step / 2..grid.width).step_by(step) {
            if grid.get(col, row) != Cell::Free {
                continue;
            }
            let o = grid.cell_centre(col, row);
            let ranges: Vec<f32> = (0..n_beams)
                .map(|i| {
                    let a = -std::f64::consts::PI + i as f64 * inc;
                    cast(grid, o, a, MAX_RANGE_M).map_or(MAX_RANGE_M as f32 + 1.0, |t| t as f32)
                })
                .collect();
            let scan = Scan::from_ranges(0, -std::f64::consts::PI, inc, MAX_RANGE_M, ranges);
            let p = grid.to_map(o);
            b.add_scan(&scan, &Pose2::new(p.x, p.y, grid.origin.heading_rad));
        }
    }
    b.finish().0
}
