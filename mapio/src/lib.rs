//! ROS occupancy maps (map_server / nav2_map_server: YAML metadata + PGM or PNG image) to
//! fuzzyloc line maps, and back.
//!
//! * [`import`]: reads the YAML ([`yaml`]), decodes the image it names ([`raster`]),
//!   classifies each pixel free / occupied / unknown as map_server does ([`grid`]), traces the
//!   occupied/free boundary ([`contour`]), splits and fits it with the localizer's own IEPF and
//!   orthogonal regression and fuses collinear pieces ([`walls`]), and places the walls in the
//!   map frame through `origin` (x, y and yaw): poses come out in the same frame as the ROS
//!   map's. [`quality`] measures the result against the grid both ways.
//! * [`export`](export::export): draws a line map into a PGM and writes its YAML.
//!
//! Errors are typed ([`ImportError`], [`ExportError`]) and name the file and the problem.

pub mod contour;
pub mod error;
pub mod export;
pub mod grid;
pub mod quality;
pub mod raster;
pub mod walls;
pub mod yaml;

use std::path::Path;

use fuzzyloc_core::map::{Map, Wall};

pub use error::{ExportError, ImportError};
pub use export::{export, ExportConfig, ExportSummary};
pub use grid::{Cell, OccupancyGrid};
pub use quality::Quality;
pub use walls::{ExtractConfig, Extraction};
pub use yaml::{MapMetadata, Mode};

/// The tolerance of the map-quality targets ([`Quality`]), metres.
pub const QUALITY_TOLERANCE_M: f64 = 0.10;

/// An imported map: the line map, the grid it came from and what the extraction did.
#[derive(Debug, Clone)]
pub struct Imported {
    /// Walls in the map frame; named after the YAML's stem; its `uncertainty_m` is the
    /// boundary points' 90 % distance from their wall.
    pub map: Map,
    pub metadata: MapMetadata,
    pub grid: OccupancyGrid,
    pub extraction: Extraction,
}

impl Imported {
    /// The walls against the grid at [`QUALITY_TOLERANCE_M`].
    pub fn quality(&self) -> Quality {
        quality::measure(&self.grid, &self.map.walls, QUALITY_TOLERANCE_M)
    }
}

/// Reads a file, or says which file could not be read.
fn read(path: &Path) -> Result<Vec<u8>, ImportError> {
    std::fs::read(path).map_err(|source| ImportError::Read {
        path: path.to_path_buf(),
        source,
    })
}

/// Image files beside a missing one, the YAML's namesake first: `"; beside it: a.pgm"`.
fn missing_image_hint(yaml_path: &Path, image_path: &Path) -> String {
    let dir = image_path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Ok(entries) = std::fs::read_dir(dir) else {
        return String::new();
    };
    let mut names: Vec<String> = entries
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            let l = n.to_ascii_lowercase();
            l.ends_with(".pgm") || l.ends_with(".png")
        })
        .collect();
    if names.is_empty() {
        return String::new();
    }
    let stem = yaml_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    names.sort_by_key(|n| {
        (
            Path::new(n)
                .file_stem()
                .map(|s| s.to_string_lossy() != stem),
            n.clone(),
        )
    });
    names.truncate(5);
    format!("; image files beside it: {}", names.join(", "))
}

/// Reads the metadata of `yaml_path` and the image it names, and classifies the grid.
pub fn load_grid(yaml_path: &Path) -> Result<(MapMetadata, OccupancyGrid), ImportError> {
    let bytes = read(yaml_path)?;
    let text = String::from_utf8(bytes).map_err(|_| ImportError::Yaml {
        path: yaml_path.to_path_buf(),
        reason: "not UTF-8 text".into(),
    })?;
    let meta = MapMetadata::parse(&text, yaml_path)?;
    // A directory or an unreadable file is a read error, with the system's reason.
    if !meta.image_path.exists() {
        return Err(ImportError::MissingImage {
            yaml: yaml_path.to_path_buf(),
            image: meta.image.clone(),
            resolved: meta.image_path.clone(),
            hint: missing_image_hint(yaml_path, &meta.image_path),
        });
    }
    let raster = raster::decode(&read(&meta.image_path)?, &meta.image_path)?;
    let extent_m = raster.width.max(raster.height) as f64 * meta.resolution_m;
    if extent_m > 2.0 * fuzzyloc_core::map::MAX_COORDINATE_M {
        return Err(ImportError::TooLarge {
            path: yaml_path.to_path_buf(),
            reason: format!(
                "{} x {} pixels at {} m/pixel span {extent_m:.0} m, more than a line map's ±10 km",
                raster.width, raster.height, meta.resolution_m
            ),
        });
    }
    let grid = OccupancyGrid::from_raster(&raster, &meta);
    Ok((meta, grid))
}

/// Imports the ROS map `yaml_path` as a line map (see the crate docs).
pub fn import(yaml_path: &Path, cfg: &ExtractConfig) -> Result<Imported, ImportError> {
    let (metadata, grid) = load_grid(yaml_path)?;
    let extraction = walls::extract_walls(&grid, cfg);
    if extraction.walls.is_empty() {
        let (free, occupied, _) = grid.counts();
        let boundary = (0..grid.height)
            .flat_map(|r| (0..grid.width).map(move |c| (c, r)))
            .filter(|&(c, r)| grid.is_boundary(c, r))
            .count();
        return Err(ImportError::NoWalls {
            path: metadata.image_path.clone(),
            occupied_cells: occupied,
            free_cells: free,
            boundary_cells: boundary,
        });
    }
    let walls: Vec<Wall> = extraction
        .walls
        .iter()
        .map(|w| {
            let (a, b) = (grid.to_map(w.a), grid.to_map(w.b));
            Wall::new(a.x, a.y, b.x, b.y)
        })
        .collect();
    let name = yaml_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let map = Map::new(name, walls).with_uncertainty(extraction.residual_p90_m.min(1.0));
    map.validate(&yaml_path.display().to_string())?;
    Ok(Imported {
        map,
        metadata,
        grid,
        extraction,
    })
}
