//! The occupancy grid: each cell free, occupied or unknown, placed in the map frame.

use fuzzyloc_core::geometry::{Point2, Pose2};

use crate::raster::Raster;
use crate::yaml::{MapMetadata, Mode};

/// What a cell is, for wall extraction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    Free,
    Occupied,
    Unknown,
}

/// A raster of cells. Cell (`col`, `row`) spans `[col, col+1] × [row, row+1]` ·
/// `resolution_m` in the grid frame; **row 0 is the bottom** (smallest y), unlike the image.
/// The grid frame sits at `origin` in the map frame (ROS: the pose of the lower-left corner).
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    pub width: usize,
    pub height: usize,
    pub resolution_m: f64,
    pub origin: Pose2,
    cells: Vec<Cell>,
}

impl OccupancyGrid {
    /// A grid of `width` × `height` cells, all `fill`.
    pub fn new(width: usize, height: usize, resolution_m: f64, origin: Pose2, fill: Cell) -> Self {
        Self {
            width,
            height,
            resolution_m,
            origin,
            cells: vec![fill; width * height],
        }
    }

    /// Classifies every pixel of `raster` as map_server does for `meta`'s mode, negate and
    /// thresholds (see [`Mode`]); the image's top row becomes the grid's last row.
    pub fn from_raster(raster: &Raster, meta: &MapMetadata) -> Self {
        let origin = Pose2::new(meta.origin_x_m, meta.origin_y_m, meta.origin_yaw_rad);
        let mut g = Self::new(
            raster.width,
            raster.height,
            meta.resolution_m,
            origin,
            Cell::Unknown,
        );
        for row in 0..raster.height {
            for col in 0..raster.width {
                let (shade, alpha) = raster.shade_and_alpha(col, row);
                let cell = classify(shade, alpha, meta);
                g.set(col, raster.height - 1 - row, cell);
            }
        }
        g
    }

    pub fn get(&self, col: usize, row: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    /// The cell, or `Unknown` outside the grid.
    pub fn get_or_unknown(&self, col: isize, row: isize) -> Cell {
        if col < 0 || row < 0 || col as usize >= self.width || row as usize >= self.height {
            Cell::Unknown
        } else {
            self.get(col as usize, row as usize)
        }
    }

    pub fn set(&mut self, col: usize, row: usize, cell: Cell) {
        self.cells[row * self.width + col] = cell;
    }

    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// Counts of (free, occupied, unknown) cells.
    pub fn counts(&self) -> (usize, usize, usize) {
        let mut c = (0, 0, 0);
        for cell in &self.cells {
            match cell {
                Cell::Free => c.0 += 1,
                Cell::Occupied => c.1 += 1,
                Cell::Unknown => c.2 += 1,
            }
        }
        c
    }

    /// Whether the occupied cell (`col`, `row`) has a free 4-neighbour: the cells a laser in
    /// the free space can see, those the walls must explain.
    pub fn is_boundary(&self, col: usize, row: usize) -> bool {
        let (c, r) = (col as isize, row as isize);
        self.get(col, row) == Cell::Occupied
            && [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|&(dc, dr)| self.get_or_unknown(c + dc, r + dr) == Cell::Free)
    }

    /// Centre of a cell in the grid frame, metres.
    pub fn cell_centre(&self, col: usize, row: usize) -> Point2<f64> {
        Point2::new(
            (col as f64 + 0.5) * self.resolution_m,
            (row as f64 + 0.5) * self.resolution_m,
        )
    }

    /// Grid frame (metres) → map frame.
    pub fn to_map(&self, p: Point2<f64>) -> Point2<f64> {
        self.origin.transform_point(p)
    }

    /// Map frame → grid frame (metres).
    pub fn to_grid(&self, p: Point2<f64>) -> Point2<f64> {
        self.origin.inverse_transform_point(p)
    }
}

/// One pixel's class. Trinary and scale read the occupancy `p = (255 − v) / 255` (`v / 255`
/// with negate) of the averaged colour channels; in trinary mode an alpha channel counts as
/// one more channel of value `255 − alpha` (map_server's rule), in scale mode a pixel that is
/// not opaque is unknown. Raw reads `v` as percent.
fn classify(shade: f64, alpha: Option<u8>, meta: &MapMetadata) -> Cell {
    let occ = match meta.mode {
        Mode::Raw => {
            if shade > 100.0 {
                return Cell::Unknown;
            }
            shade / 100.0
        }
        Mode::Scale if alpha.is_some_and(|a| a != 255) => return Cell::Unknown,
        Mode::Trinary | Mode::Scale => {
            let v = match (meta.mode, alpha) {
                (Mode::Trinary, Some(a)) => (3.0 * shade + (255.0 - a as f64)) / 4.0,
                _ => shade,
            };
            if meta.negate {
                v / 255.0
            } else {
                (255.0 - v) / 255.0
            }
        }
    };
    if occ > meta.occupied_thresh {
        Cell::Occupied
    } else if occ < meta.free_thresh {
        Cell::Free
    } else {
        Cell::Unknown
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn meta(mode: &str, negate: u8) -> MapMetadata {
        let text = format!("image: m.pgm\nresolution: 0.1\norigin: [1.0, 2.0, 0.5]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: {mode}\n");
        MapMetadata::parse(&text, Path::new("m.yaml")).unwrap()
    }

    #[test]
    fn trinary_scale_raw_and_negate_classify_like_map_server() {
        use Cell::*;
        let m = meta("trinary", 0);
        // 0 black → occupied, 254 → free, 205 (p = 0.196…, not below 0.196) → unknown.
        for (v, want) in [
            (0.0, Occupied),
            (89.0, Occupied),
            (90.0, Unknown),
            (205.0, Unknown),
            (206.0, Free),
            (254.0, Free),
        ] {
            assert_eq!(classify(v, None, &m), want, "trinary {v}");
        }
        let n = meta("trinary", 1);
        assert_eq!(classify(0.0, None, &n), Free);
        assert_eq!(classify(255.0, None, &n), Occupied);
        let s = meta("scale", 0);
        assert_eq!(classify(0.0, Some(255), &s), Occupied);
        assert_eq!(classify(0.0, Some(254), &s), Unknown, "not opaque");
        assert_eq!(
            classify(150.0, Some(255), &s),
            Unknown,
            "graded occupancy is no wall"
        );
        // Trinary averages alpha in: black, fully transparent → (0·3 + 255) / 4 → p = 0.75.
        assert_eq!(classify(0.0, Some(0), &m), Occupied);
        assert_eq!(classify(128.0, Some(0), &m), Unknown);
        assert_eq!(classify(128.0, Some(255), &m), Unknown);
        let r = meta("raw", 1);
        for (v, want) in [
            (0.0, Free),
            (19.0, Free),
            (50.0, Unknown),
            (66.0, Occupied),
            (100.0, Occupied),
            (101.0, Unknown),
            (255.0, Unknown),
        ] {
            assert_eq!(classify(v, None, &r), want, "raw {v} (negate ignored)");
        }
    }

    #[test]
    fn the_image_top_row_is_the_grid_top_and_cells_sit_at_the_origin_pose() {
        let raster = Raster {
            width: 2,
            height: 2,
            channels: 1,
            data: vec![0, 254, 254, 254],
        };
        let g = OccupancyGrid::from_raster(&raster, &meta("trinary", 0));
        assert_eq!(g.get(0, 1), Cell::Occupied, "top-left pixel → row 1");
        assert_eq!(g.get(0, 0), Cell::Free);
        assert_eq!(g.counts(), (3, 1, 0));
        assert!(g.is_boundary(0, 1));
        // Cell (0, 0)'s centre: 0.05 m along both grid axes from the origin, rotated 0.5 rad.
        let c = g.to_map(g.cell_centre(0, 0));
        let (s, co) = 0.5f64.sin_cos();
        assert!((c.x - (1.0 + 0.05 * co - 0.05 * s)).abs() < 1e-12);
        assert!((c.y - (2.0 + 0.05 * s + 0.05 * co)).abs() < 1e-12);
        let back = g.to_grid(c);
        assert!((back.x - 0.05).abs() < 1e-12 && (back.y - 0.05).abs() < 1e-12);
    }
}
