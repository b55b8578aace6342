//! The hardware-in-loop bench behind `fuzzyloc-bench`: supervisor of the emulator, the hw
//! process and the daemon; the scorer against ground truth; `report.json` and the figures.
//!
//! Layering: [`stats`], [`scorer`], [`report`] and [`figures`] are pure (tested with synthetic
//! runs); [`live`] subscribes over iceoryx2 and feeds the scorer; [`supervisor`] owns the child
//! processes; [`scenarios`] resolves built-in names and scenario files.

pub mod figures;
pub mod live;
pub mod report;
pub mod run;
pub mod scenarios;
pub mod scorer;
/// The order statistics, shared with `fuzzyloc eval` so both report the same numbers.
pub use fuzzyloc_score::stats;
pub mod supervisor;
