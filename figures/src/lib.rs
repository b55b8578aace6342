//! fuzzyloc-figures: the figures of fuzzyloc's tools, one implementation for the `fuzzyloc` CLI
//! (`belief --png`, `map render`, `eval --figures`) and the bench's report.
//!
//! - [`render`]: the own rasteriser: maps, beliefs, LPS segments, scan points and trajectories
//!   drawn at one pixel per pixel into PNG files.
//! - [`plot`]: plots and frames with axes in units, titles, legends and colour scales
//!   (plotters with an embedded DejaVu Sans font), around the rasters or on their own.
//!
//! Pure drawing: it reads core's map types and writes images; no IPC, no device I/O.

/// Figures with axes, legends and colour scales (plotters, embedded font).
pub mod plot;
/// Drawing maps, beliefs, trajectories into PNG files.
pub mod render;
