//! A line map as a ROS occupancy map (YAML + binary PGM), for RViz, Foxglove or map_server.

use std::path::{Path, PathBuf};

use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::map::Map;

use crate::error::ExportError;
use crate::grid::{Cell, OccupancyGrid};
use crate::raster::MAX_PIXELS;
use crate::yaml::{MapMetadata, Mode};

/// Parameters of [`export`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportConfig {
    /// Metres per pixel. Default 0.05 m.
    pub resolution_m: f64,
    /// Free border around the walls' bounds, metres. Default 1 m.
    pub margin_m: f64,
    /// Wall thickness drawn, metres; 0 draws each wall one cell thick. Default 0.
    pub wall_thickness_m: f64,
}

impl Default for ExportConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            margin_m: 1.0,
            wall_thickness_m: 0.0,
        }
    }
}

/// Pixel values written: map_saver's (0 occupied, 254 free).
const OCCUPIED_PX: u8 = 0;
const FREE_PX: u8 = 254;
const UNKNOWN_PX: u8 = 205;

/// What [`export`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ExportSummary {
    pub yaml_path: PathBuf,
    pub image_path: PathBuf,
    pub width_px: usize,
    pub height_px: usize,
    pub occupied_cells: usize,
    pub metadata: MapMetadata,
}

fn check(cfg: &ExportConfig) -> Result<(), ExportError> {
    let bad = |name: &'static str, value: f64, reason: &str| {
        Err(ExportError::Option {
            name,
            value,
            reason: reason.into(),
        })
    };
    if !(cfg.resolution_m.is_finite() && cfg.resolution_m >= 0.001 && cfg.resolution_m <= 10.0) {
        return bad(
            "resolution_m",
            cfg.resolution_m,
            "must be metres per pixel in [0.001, 10]",
        );
    }
    if !(cfg.margin_m.is_finite() && (0.0..=100.0).contains(&cfg.margin_m)) {
        return bad("margin_m", cfg.margin_m, "must be metres in [0, 100]");
    }
    if !(cfg.wall_thickness_m.is_finite() && (0.0..=2.0).contains(&cfg.wall_thickness_m)) {
        return bad(
            "wall_thickness_m",
            cfg.wall_thickness_m,
            "must be metres in [0, 2]",
        );
    }
    Ok(())
}

/// Draws the walls of `map` into a grid: free everywhere within the bounds plus margin (a line
/// map says nothing of unknown space), walls occupied. Yaw 0; the origin is the lower-left
/// corner of the bounds less the margin and half a cell.
pub fn rasterize(map: &Map, cfg: &ExportConfig) -> Result<OccupancyGrid, ExportError> {
    check(cfg)?;
    if map.walls.is_empty() {
        return Err(ExportError::NoWalls);
    }
    let b = map.bounds();
    let res = cfg.resolution_m;
    // Shifted by half a cell so that walls on round coordinates run through cell centres
    // (the import then finds them where they were, not half a cell off).
    let (x0, y0) = (
        b.min_x_m - cfg.margin_m - 0.5 * res,
        b.min_y_m - cfg.margin_m - 0.5 * res,
    );
    let w = ((b.width_m() + 2.0 * cfg.margin_m) / res).ceil().max(1.0) + 1.0;
    let h = ((b.height_m() + 2.0 * cfg.margin_m) / res).ceil().max(1.0) + 1.0;
    if !(w * h).is_finite() || w * h > MAX_PIXELS as f64 {
        return Err(ExportError::TooLarge {
            width_px: w.min(usize::MAX as f64) as usize,
            height_px: h.min(usize::MAX as f64) as usize,
            max_cells: MAX_PIXELS,
        });
    }
    let (w, h) = (w as usize, h as usize);
    let mut g = OccupancyGrid::new(w, h, res, Pose2::new(x0, y0, 0.0), Cell::Free);
    let half_t = 0.5 * cfg.wall_thickness_m;
    // Samples a quarter cell apart: consecutive samples fall in the same or adjacent cells, so
    // the drawn line is 8-connected. A thick wall needs them only a quarter thickness apart:
    // the cells within reach of the samples cover the band either way.
    let step_m = (0.25 * res).max(0.25 * cfg.wall_thickness_m);
    let reach = ((half_t + step_m) / res).ceil() as isize;
    for wall in &map.walls {
        let (a, bb) = (g.to_grid(wall.a), g.to_grid(wall.b));
        let n = (((bb - a).norm() / step_m).ceil() as usize).max(1);
        for k in 0..=n {
            let p = a + (bb - a) * (k as f64 / n as f64);
            let (c0, r0) = ((p.x / res).floor() as isize, (p.y / res).floor() as isize);
            for r in r0 - reach..=r0 + reach {
                for c in c0 - reach..=c0 + reach {
                    if c < 0 || r < 0 || c as usize >= w || r as usize >= h {
                        continue;
                    }
                    let centre = g.cell_centre(c as usize, r as usize);
                    if (c, r) == (c0, r0) || segment_distance(centre, a, bb) <= half_t {
                        g.set(c as usize, r as usize, Cell::Occupied);
                    }
                }
            }
        }
    }
    Ok(g)
}

fn segment_distance(p: Point2<f64>, a: Point2<f64>, b: Point2<f64>) -> f64 {
    let d = b - a;
    let l2 = d.norm_squared();
    let t = if l2 > 0.0 {
        ((p - a).dot(&d) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm()
}

/// A binary PGM (P5) of `grid`, image top row = grid's last row.
pub fn pgm_bytes(grid: &OccupancyGrid) -> Vec<u8> {
    let mut out = format!(
        "P5\n# fuzzyloc map export, {} m/pixel\n{} {}\n255\n",
        grid.resolution_m, grid.width, grid.height
    )
    .into_bytes();
    out.reserve(grid.width * grid.height);
    for row in (0..grid.height).rev() {
        for col in 0..grid.width {
            out.push(match grid.get(col, row) {
                Cell::Occupied => OCCUPIED_PX,
                Cell::Free => FREE_PX,
                Cell::Unknown => UNKNOWN_PX,
            });
        }
    }
    out
}

/// Writes `map` as `yaml_path` and a PGM beside it with the same stem.
pub fn export(
    map: &Map,
    yaml_path: &Path,
    cfg: &ExportConfig,
) -> Result<ExportSummary, ExportError> {
    let stem = yaml_path
        .file_stem()
        .filter(|s| !s.is_empty())
        .ok_or_else(|| ExportError::BadPath {
            path: yaml_path.to_path_buf(),
        })?;
    let image = format!("{}.pgm", stem.to_string_lossy());
    let image_path = yaml_path.with_file_name(&image);
    let grid = rasterize(map, cfg)?;
    let metadata = MapMetadata {
        image: image.clone(),
        image_path: image_path.clone(),
        resolution_m: grid.resolution_m,
        origin_x_m: grid.origin.x_m,
        origin_y_m: grid.origin.y_m,
        origin_yaw_rad: 0.0,
        negate: false,
        occupied_thresh: 0.65,
        free_thresh: 0.196,
        mode: Mode::Trinary,
        ignored_keys: Vec::new(),
    };
    let write = |path: &Path, bytes: &[u8]| {
        std::fs::write(path, bytes).map_err(|source| ExportError::Write {
            path: path.to_path_buf(),
            source,
        })
    };
    write(&image_path, &pgm_bytes(&grid))?;
    write(yaml_path, metadata.to_yaml_string().as_bytes())?;
    Ok(ExportSummary {
        yaml_path: yaml_path.to_path_buf(),
        image_path,
        width_px: grid.width,
        height_px: grid.height,
        occupied_cells: grid.counts().1,
        metadata,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::Wall;

    #[test]
    fn walls_are_drawn_one_cell_thick_on_cell_centres_inside_a_free_margin() {
        let map = Map::new(
            "t",
            vec![Wall::new(0.0, 0.0, 1.0, 0.0), Wall::new(0.0, 0.0, 0.0, 0.5)],
        );
        let cfg = ExportConfig {
            resolution_m: 0.1,
            margin_m: 0.3,
            wall_thickness_m: 0.0,
        };
        let g = rasterize(&map, &cfg).unwrap();
        assert!((g.origin.x_m + 0.35).abs() < 1e-12 && (g.origin.y_m + 0.35).abs() < 1e-12);
        // 1.0 m + 2 × 0.3 m margin → 16 cells + 1 for the half-cell shift.
        assert_eq!((g.width, g.height), (17, 12));
        // The x-axis wall: row 3 (centre y = 0), columns 3..=13 (centres 0 … 1.0 m).
        let occupied: Vec<(usize, usize)> = (0..g.height)
            .flat_map(|r| (0..g.width).map(move |c| (c, r)))
            .filter(|&(c, r)| g.get(c, r) == Cell::Occupied)
            .collect();
        assert_eq!(occupied.len(), 11 + 5, "{occupied:?}");
        assert!((3..=13).all(|c| g.get(c, 3) == Cell::Occupied));
        assert!((3..=8).all(|r| g.get(3, r) == Cell::Occupied));
        let thick = rasterize(
            &map,
            &ExportConfig {
                wall_thickness_m: 0.3,
                ..cfg
            },
        )
        .unwrap();
        assert!(thick.counts().1 > 2 * occupied.len());
        let pgm = pgm_bytes(&g);
        assert!(pgm.starts_with(b"P5\n"));
        assert_eq!(
            pgm.len() - pgm.windows(4).position(|w| w == b"255\n").unwrap() - 4,
            17 * 12
        );
    }

    #[test]
    fn bad_options_and_empty_or_huge_maps_are_refused() {
        let map = Map::new("t", vec![Wall::new(0.0, 0.0, 1.0, 0.0)]);
        for cfg in [
            ExportConfig {
                resolution_m: 0.0,
                ..Default::default()
            },
            ExportConfig {
                margin_m: f64::NAN,
                ..Default::default()
            },
            ExportConfig {
                wall_thickness_m: -1.0,
                ..Default::default()
            },
        ] {
            assert!(
                matches!(rasterize(&map, &cfg), Err(ExportError::Option { .. })),
                "{cfg:?}"
            );
        }
        assert!(matches!(
            rasterize(&Map::default(), &ExportConfig::default()),
            Err(ExportError::NoWalls)
        ));
        let huge = Map::new("h", vec![Wall::new(-9000.0, -9000.0, 9000.0, 9000.0)]);
        let e = rasterize(
            &huge,
            &ExportConfig {
                resolution_m: 0.001,
                ..Default::default()
            },
        )
        .unwrap_err();
        assert!(matches!(e, ExportError::TooLarge { .. }), "{e}");
    }
}
