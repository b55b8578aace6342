//! fuzzyloc-daemon: `fuzzylocd`, the localizer daemon.
//!
//! One process owns the `Localizer` and sleeps in an iceoryx2 WaitSet on the scan, odometry and
//! control events (no busy polling). Per scan: the odometry received since the previous scan is
//! interpolated to the scan's time and applied, the cycle runs, and the pose and the local
//! perceptual state are published; belief snapshots go out at a configured rate and on request.
//! See `daemon/README.md` for running it, the measurements and the systemd unit.

pub mod belief;
pub mod cache;
pub mod config;
pub mod daemon;
pub mod engine;
pub mod histogram;
pub mod logging;
pub mod odometry;
pub mod state;

pub use config::{ConfigError, DaemonConfig};
pub use daemon::{force_clean, run, RunError};
