//! Library part of the `fuzzyloc` command: the offline
//! tools (map building, evaluation on CARMEN logs) that go straight through `core`.

/// Offline tools: `fuzzyloc map build|render`, `fuzzyloc eval`.
pub mod offline;
/// The figures (fuzzyloc-figures), under the names the commands use.
pub use fuzzyloc_figures::{plot, render};
