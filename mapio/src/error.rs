//! Typed errors: each names the file and what is wrong with it.

use std::path::PathBuf;

/// Why a ROS map could not be imported. Every variant names the file it is about.
#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{}: cannot read: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not valid YAML: {reason}", path.display())]
    Yaml { path: PathBuf, reason: String },
    /// A key of the metadata is missing or has a bad value.
    #[error("{}: `{key}`: {reason}", path.display())]
    Key {
        path: PathBuf,
        key: String,
        reason: String,
    },
    /// `free_thresh` and `occupied_thresh` are each valid but do not make a classification.
    #[error("{}: free_thresh {free_thresh} must be below occupied_thresh {occupied_thresh} (a pixel cannot be both free and occupied)", path.display())]
    Thresholds {
        path: PathBuf,
        free_thresh: f64,
        occupied_thresh: f64,
    },
    /// The image the YAML names does not exist.
    #[error("{}: `image: {image}` names {}, which does not exist{hint}", yaml.display(), resolved.display())]
    MissingImage {
        yaml: PathBuf,
        image: String,
        resolved: PathBuf,
        /// `"; beside it: a.pgm, b.pgm"` or empty.
        hint: String,
    },
    /// The image is not a PGM or PNG, or a variant of them that maps do not use.
    #[error("{}: unsupported image format: {what}", path.display())]
    UnsupportedFormat { path: PathBuf, what: String },
    /// The samples are wider than 8 bits.
    #[error("{}: unsupported depth: {what}; only 8-bit maps are read (ImageMagick: `convert IN -depth 8 OUT`)", path.display())]
    UnsupportedDepth { path: PathBuf, what: String },
    /// The image is a PGM or PNG but broken (truncated, bad header).
    #[error("{}: malformed image: {reason}", path.display())]
    Malformed { path: PathBuf, reason: String },
    #[error("{}: {reason}", path.display())]
    TooLarge { path: PathBuf, reason: String },
    /// The raster has no occupied cell next to a free one (after dropping specks).
    #[error("{}: no wall found: {occupied_cells} occupied and {free_cells} free cells, {boundary_cells} occupied cells bordering free space (check negate and the thresholds)", path.display())]
    NoWalls {
        path: PathBuf,
        occupied_cells: usize,
        free_cells: usize,
        boundary_cells: usize,
    },
    /// The extracted walls do not form a valid line map (e.g. beyond ±10 km).
    #[error("{0}")]
    Map(#[from] fuzzyloc_core::map::MapLoadError),
}

/// Why a line map could not be exported as an occupancy map.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// An export option is out of range.
    #[error("{name} {value}: {reason}")]
    Option {
        name: &'static str,
        value: f64,
        reason: String,
    },
    #[error("the map has no walls: nothing to draw")]
    NoWalls,
    #[error("the raster would be {width_px} x {height_px} pixels, more than {max_cells} cells; use a coarser resolution")]
    TooLarge {
        width_px: usize,
        height_px: usize,
        max_cells: usize,
    },
    #[error("{}: the YAML path has no file name", path.display())]
    BadPath { path: PathBuf },
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}
