//! fuzzyloc-config: the TOML reader of the localizer's parameters
//! ([`fuzzyloc_core::LocalizerConfig`]), one format for `fuzzylocd` and the offline tools
//! (`fuzzyloc eval --config`), so that a profile tried offline runs unchanged in the daemon.
//!
//! ```toml
//! max_odometry_jump_m = 2.0    # one odometry step above this is rejected        (core default)
//! max_odometry_jump_deg = 60   # degrees                                          (core default)
//! max_scans_since_seen = 0     # LPS segments older than this many scans are not observed
//! prior_confirm_scans = 5      # a set pose / saved pose is not localized until this many
//!                              # scans confirmed it (0 = trusted at once; at most 1000)
//!
//! [laser_mount]                # the laser's pose in the robot frame (the daemon's; an
//! x_m = 0.0                    # offline profile takes it from the log instead)
//! y_m = 0.0
//! heading_deg = 0.0            # degrees, counter-clockwise
//!
//! [extractor]                  # fuzzyloc_core::segment::ExtractorConfig, field names as keys
//! [lps]                        # fuzzyloc_core::lps::LpsConfig, field names as keys
//! [registration]               # fuzzyloc_core::registration::RegistrationConfig
//! [grid]                       # fuzzyloc_core::grid::GridConfig (cell_size_m = 0.10, ...);
//!                              # enums as strings: motion = "per_cell" | "global_shift"
//! [grid.obs_heading]           # core_extra_deg, support_extra_deg
//! [grid.discount]              # fuzzyloc_core::grid::WallDiscount
//! [grid.window]                # fuzzyloc_core::grid::WindowConfig
//! [grid.beams]                 # fuzzyloc_core::grid::BeamConfig
//! ```
//!
//! Keys are the core's field names; defaults are the core's. Angles are written in degrees and
//! converted to the core's radians when read: an angle is `…_deg`, an angle per metre
//! `…_deg_per_m`, a length per angle turned `…_per_deg` (per degree), an angle per angle turned
//! `…_deg_per_deg` (a ratio: the same number as per radian). The core's `…_rad` field names
//! are refused as keys, naming the `…_deg` key that replaced them; keys of earlier versions are
//! refused with what replaced them; unknown keys are refused by their dotted path with a typo
//! hint. Documented maxima: `lps.capacity` in [1, 4096], `grid.max_cells` at most 2^24,
//! `grid.threads` at most 64, `laser_mount.x_m`/`y_m` within ±10 m and `heading_deg` within
//! ±360°.
//!
//! A whole profile is read with [`read_profile`]. A reader of a larger file (the daemon's)
//! reads its own keys with a [`Section`] and calls [`read_laser_mount`],
//! [`apply_top_level_keys`], [`apply_sections`] and, once every key is read, [`check_limits`];
//! `dump_*` write the same keys at their defaults for `--print-config`.
//!
//! ```
//! let table = fuzzyloc_config::parse_table("[grid]\ncell_size_m = 0.2\n", "p.toml")?;
//! let mount = fuzzyloc_core::Pose2::new(0.1, 0.0, 0.0);
//! let config = fuzzyloc_config::read_profile(&table, "p.toml", mount)?;
//! assert_eq!(config.grid.build.cell_size_m, 0.2);
//! let table = fuzzyloc_config::parse_table("[grid]\ncell_sise_m = 0.2\n", "p.toml")?;
//! let e = fuzzyloc_config::read_profile(&table, "p.toml", mount).unwrap_err();
//! assert_eq!(
//!     e.to_string(),
//!     "p.toml: unknown key `grid.cell_sise_m` (did you mean `grid.cell_size_m`?)"
//! );
//! # Ok::<(), fuzzyloc_config::ConfigError>(())
//! ```

mod error;
mod localizer;
mod section;
mod sections;

pub use error::ConfigError;
pub use localizer::{
    apply_top_level_keys, check_limits, dump_laser_mount, dump_top_level_keys, read_laser_mount,
    read_profile, MAX_GRID_THREADS,
};
pub use section::{dump_key, parse_table, short_number, Section};
pub use sections::{apply_sections, dump_sections};

/// The top-level keys of a `fuzzylocd` config that are not localizer parameters (the service,
/// the map, the laser mount, the saved pose, the memory limit, the clients): what an offline
/// profile must not set. The daemon's own tests tie this list to the keys it reads.
pub const SERVICE_KEYS: [&str; 15] = [
    "root",
    "map",
    "laser_mount",
    "budget_ms",
    "belief_rate_hz",
    "scan_timeout_ms",
    "state_file",
    "save_pose_period_s",
    "start_from_state",
    "state_sigma_xy_m",
    "state_sigma_heading_deg",
    "state_max_age_s",
    "cache_dir",
    "max_memory_mb",
    "clients",
];
