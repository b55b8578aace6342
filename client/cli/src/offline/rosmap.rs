//! `fuzzyloc map import` (a ROS map_server / nav2 occupancy map → a line map) and
//! `fuzzyloc map export` (a line map → an occupancy map), on top of `fuzzyloc_mapio`.

use std::path::PathBuf;

use anyhow::{Context, Result};
use fuzzyloc_exit::UsageResultExt;
use fuzzyloc_mapio::{ExportConfig, ExtractConfig};

use super::load_map;

pub(super) const IMPORT_AFTER_HELP: &str = "\
Examples:
  fuzzyloc map import office.yaml --out office.toml
  fuzzyloc map import office.yaml --out office.toml --json
  fuzzyloc map export office.toml --yaml office-lines.yaml     (view in RViz / Foxglove)

The YAML is map_server's: image (PGM P5/P2 or PNG, 8-bit, relative to the YAML), resolution,
origin [x, y, yaw], negate, occupied_thresh, free_thresh, mode (trinary, scale or raw). Other
keys are ignored with a note. The walls are in the map frame of the YAML (origin and yaw
applied), so poses come out in the same frame as Nav2's.

Walls follow the occupied cells that border free space: the boundary is traced, split by the
localizer's IEPF, fitted by orthogonal regression, and collinear pieces are fused. Occupied
regions of fewer than --min-region-cells cells (specks) and occupied cells that border only
unknown space give no wall. A wall one cell thick becomes one line through its centre; the two
faces of a thicker wall become two lines.

--json reports the walls, their total length and the map quality within 0.10 m: the share of
occupied cells bordering free space near a wall (boundary_share) and the share of the wall
length near an occupied cell (wall_share, and the worst single wall).";

/// `fuzzyloc map import`.
#[derive(Debug, clap::Args)]
pub struct MapImportArgs {
    /// The map's YAML metadata (map_server / nav2_map_server format).
    #[arg(value_name = "MAP.yaml")]
    pub yaml: PathBuf,
    /// Output line map (TOML, the map format of `fuzzylocd` and `fuzzyloc eval`).
    #[arg(long, value_name = "MAP.toml")]
    pub out: PathBuf,
    /// IEPF split tolerance: every boundary point lies within this of its wall, metres
    /// (at least half a cell).
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub split_tolerance_m: f64,
    /// Shortest wall kept, metres.
    #[arg(long, default_value_t = 0.1, value_name = "M")]
    pub min_wall_length_m: f64,
    /// Occupied regions (8-connected) of fewer cells are specks and give no wall.
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub min_region_cells: usize,
    /// Also write the raster itself as a simulator world: every side of an occupied cell
    /// that borders a non-occupied one, as walls (for a bench scenario's `world.map_file`).
    #[arg(long, value_name = "WORLD.toml")]
    pub world_out: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `fuzzyloc map export`.
#[derive(Debug, clap::Args)]
pub struct MapExportArgs {
    /// Line map: a TOML file or the name of a built-in map.
    #[arg(value_name = "MAP")]
    pub map: String,
    /// Output YAML; the PGM is written beside it with the same stem.
    #[arg(long, value_name = "OUT.yaml")]
    pub yaml: PathBuf,
    /// Metres per pixel.
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub resolution_m: f64,
    /// Free border around the walls, metres.
    #[arg(long, default_value_t = 1.0, value_name = "M")]
    pub margin_m: f64,
    /// Wall thickness drawn, metres (0: one cell).
    #[arg(long, default_value_t = 0.0, value_name = "M")]
    pub wall_thickness_m: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

fn check_range(name: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<()> {
    if !(v.is_finite() && v >= lo && v <= hi) {
        fuzzyloc_exit::usage_bail!("--{name} {v}: must be {unit} in [{lo}, {hi}]");
    }
    Ok(())
}

pub fn import(a: &MapImportArgs) -> Result<()> {
    check_range(
        "split-tolerance-m",
        a.split_tolerance_m,
        0.001,
        1.0,
        "metres",
    )?;
    check_range(
        "min-wall-length-m",
        a.min_wall_length_m,
        0.0,
        100.0,
        "metres",
    )?;
    let cfg = ExtractConfig {
        split_tolerance_m: a.split_tolerance_m,
        min_wall_length_m: a.min_wall_length_m,
        min_region_cells: a.min_region_cells,
        ..ExtractConfig::default()
    };
    // Every import error is about the input files: a usage/configuration error (exit 2).
    let imported = fuzzyloc_mapio::import(&a.yaml, &cfg).usage()?;
    let q = imported.quality();
    let m = &imported.metadata;
    let header = format!(
        "# Imported by: fuzzyloc map import {} --split-tolerance-m {} --min-wall-length-m {} --min-region-cells {}\n\
         # From {} ({} x {} cells at {} m, mode {}, origin [{}, {}, {}]); {} walls, {:.1} m of wall\n",
        a.yaml.display(),
        a.split_tolerance_m,
        a.min_wall_length_m,
        a.min_region_cells,
        m.image_path.display(),
        imported.grid.width,
        imported.grid.height,
        m.resolution_m,
        m.mode.name(),
        m.origin_x_m,
        m.origin_y_m,
        m.origin_yaw_rad,
        q.walls,
        q.wall_length_m
    );
    std::fs::write(&a.out, header + &imported.map.to_toml_string())
        .with_context(|| format!("writing {}", a.out.display()))?;
    let world_walls = match &a.world_out {
        None => None,
        Some(path) => Some(write_world(&imported, path)?),
    };
    let (free, occupied, unknown) = imported.grid.counts();
    if a.json {
        let j = serde_json::json!({
            "yaml": a.yaml.display().to_string(),
            "image": m.image_path.display().to_string(),
            "out": a.out.display().to_string(),
            "mode": m.mode.name(),
            "negate": m.negate,
            "resolution_m": m.resolution_m,
            "origin": { "x_m": m.origin_x_m, "y_m": m.origin_y_m, "yaw_deg": m.origin_yaw_rad.to_degrees() },
            "size_cells": [imported.grid.width, imported.grid.height],
            "cells": { "free": free, "occupied": occupied, "unknown": unknown },
            "ignored_keys": m.ignored_keys,
            "speck_cells": imported.extraction.speck_cells,
            "pieces": imported.extraction.pieces,
            "walls": q.walls,
            "wall_length_m": q.wall_length_m,
            "uncertainty_m": imported.map.uncertainty_m,
            "tolerance_m": q.tolerance_m,
            "boundary_cells": q.boundary_cells,
            "boundary_share": q.boundary_share,
            "wall_share": q.wall_share,
            "worst_wall_share": q.worst_wall_share,
            "walls_below_90": q.walls_below_90,
            "world_out": a.world_out.as_ref().map(|p| p.display().to_string()),
            "world_walls": world_walls,
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        for k in &m.ignored_keys {
            println!(
                "note: {}: key `{k}` ignored (map_server does not read it)",
                a.yaml.display()
            );
        }
        println!(
            "{}: {} walls ({:.1} m) from {} x {} cells at {} m; within {} m: {:.1} % of the {} occupied cells bordering free space near a wall, {:.1} % of the wall length near an occupied cell (worst wall {:.1} %, {} walls below 90 %)",
            a.out.display(),
            q.walls,
            q.wall_length_m,
            imported.grid.width,
            imported.grid.height,
            m.resolution_m,
            q.tolerance_m,
            100.0 * q.boundary_share,
            q.boundary_cells,
            100.0 * q.wall_share,
            100.0 * q.worst_wall_share,
            q.walls_below_90
        );
    }
    Ok(())
}

/// Writes the raster's outline (map frame) as a line map for the simulator; its wall count.
fn write_world(imported: &fuzzyloc_mapio::Imported, path: &std::path::Path) -> Result<usize> {
    let g = &imported.grid;
    let walls = fuzzyloc_mapio::contour::outline_walls(g)
        .iter()
        .map(|w| {
            let (a, b) = (g.to_map(w.a), g.to_map(w.b));
            fuzzyloc_core::map::Wall::new(a.x, a.y, b.x, b.y)
        })
        .collect();
    let world = fuzzyloc_core::map::Map::new(format!("{}-world", imported.map.name), walls);
    world
        .validate(&path.display().to_string())
        .map_err(anyhow::Error::from)
        .usage()?;
    let image = imported.metadata.image_path.file_name().unwrap_or_default();
    let header = format!(
        "# The outline of the occupied cells of {}, for the simulator (fuzzyloc map import --world-out)\n",
        image.to_string_lossy()
    );
    std::fs::write(path, header + &world.to_toml_string())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(world.walls.len())
}

pub fn export(a: &MapExportArgs) -> Result<()> {
    let map = load_map(&a.map)?;
    let cfg = ExportConfig {
        resolution_m: a.resolution_m,
        margin_m: a.margin_m,
        wall_thickness_m: a.wall_thickness_m,
    };
    let s = match fuzzyloc_mapio::export(&map, &a.yaml, &cfg) {
        Ok(s) => s,
        // A write failure is the machine's (exit 1); anything else is a bad option (exit 2).
        Err(e @ fuzzyloc_mapio::ExportError::Write { .. }) => return Err(e.into()),
        Err(e) => return Err(e).usage(),
    };
    if a.json {
        let j = serde_json::json!({
            "yaml": s.yaml_path.display().to_string(),
            "image": s.image_path.display().to_string(),
            "size_cells": [s.width_px, s.height_px],
            "resolution_m": s.metadata.resolution_m,
            "origin": { "x_m": s.metadata.origin_x_m, "y_m": s.metadata.origin_y_m, "yaw_deg": 0.0 },
            "occupied_cells": s.occupied_cells,
            "walls": map.walls.len(),
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        println!(
            "{} + {}: {} walls drawn into {} x {} cells at {} m",
            s.yaml_path.display(),
            s.image_path.display(),
            map.walls.len(),
            s.width_px,
            s.height_px,
            s.metadata.resolution_m
        );
    }
    Ok(())
}
