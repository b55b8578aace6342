//! Library part of the `fuzzyloc` command: PNG rendering shared with the bench, and the offline
//! tools (map building, evaluation on CARMEN logs) that go straight through `core`.

/// Offline tools: `fuzzyloc map build|render`, `fuzzyloc eval`.
pub mod offline;
/// Figures with axes, legends and colour scales (plotters, embedded font).
pub mod plot;
/// Drawing maps, beliefs, trajectories into PNG files.
pub mod render;
