//! `fuzzyloc eval --config FILE`: localizer parameter overrides in the daemon's TOML format.
//!
//! The file holds the algorithm part of a `fuzzylocd` config — `max_odometry_jump_m`,
//! `max_odometry_jump_deg`, `max_scans_since_seen`, `prior_confirm_scans`, `[extractor]`,
//! `[lps]`, `[registration]`, `[grid]` and its subtables (keys = the core's field names, angles in degrees as
//! `…_deg`; `fuzzylocd --print-config` lists them) — and is read by the daemon's reader of
//! those keys ([`fuzzyloc_config::read_profile`]), so a profile tried here runs unchanged in
//! the daemon. The map and the laser mount come from the eval's arguments and the log, so the
//! file must not set `map`, `laser_mount` or the daemon's service keys.

use fuzzyloc_config::ConfigError;
use fuzzyloc_core::localizer::LocalizerConfig;
use fuzzyloc_core::scan::LaserMount;

/// Why a profile was refused; every variant names the file and the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: key `{key}` is not an algorithm parameter (the eval sets it itself)")]
    NotAlgorithm { path: String, key: String },
    #[error(transparent)]
    Config(#[from] ConfigError),
}

/// Applies the overrides in `text` (named `path` in errors) to the defaults for `mount`.
pub fn localizer_config(
    text: &str,
    path: &str,
    mount: LaserMount,
) -> Result<LocalizerConfig, ProfileError> {
    let table = fuzzyloc_config::parse_table(text, path)?;
    if let Some(key) = fuzzyloc_config::SERVICE_KEYS
        .iter()
        .find(|k| table.contains_key(**k))
    {
        return Err(ProfileError::NotAlgorithm {
            path: path.to_string(),
            key: key.to_string(),
        });
    }
    Ok(fuzzyloc_config::read_profile(&table, path, mount)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::grid::ObsHeading;
    use fuzzyloc_core::Pose2;

    const MOUNT: Pose2 = Pose2 {
        x_m: -0.04,
        y_m: 0.0,
        heading_rad: 0.0,
    };

    #[test]
    fn empty_profile_is_the_core_defaults_with_the_logs_mount() {
        let cfg = localizer_config("", "p.toml", MOUNT).unwrap();
        assert_eq!(cfg, LocalizerConfig::new(MOUNT));
    }

    #[test]
    fn overrides_reach_every_section_including_the_grid_options() {
        let text = r#"
max_odometry_jump_m = 3.5
max_scans_since_seen = 2
[lps]
growth_per_m = 0.08
[grid]
min_wall_length_m = 1.0
min_consistency = 0.0
reset_after_rejected_scans = 0
rho_width_scale = 2
snap_offsets = false
along_min_fraction = 1.0
[grid.obs_heading]
core_extra_deg = 20
support_extra_deg = 110
[grid.beams]
beams = 0
"#;
        let cfg = localizer_config(text, "p.toml", MOUNT).unwrap();
        assert_eq!(cfg.laser_mount, MOUNT);
        assert_eq!(cfg.max_odometry_jump_m, 3.5);
        assert_eq!(cfg.max_scans_since_seen, 2);
        assert_eq!(cfg.lps.growth_per_m, 0.08);
        assert_eq!(cfg.grid.build.min_wall_length_m, 1.0);
        assert_eq!(cfg.grid.observe.min_consistency, 0.0);
        assert_eq!(cfg.grid.observe.reset_after_rejected_scans, 0);
        assert_eq!(cfg.grid.observe.rho_width_scale, 2.0);
        assert!(!cfg.grid.observe.snap_offsets);
        assert_eq!(cfg.grid.observe.along_min_fraction, 1.0);
        assert_eq!(
            cfg.grid.obs_heading,
            ObsHeading {
                core_extra_rad: 20f64.to_radians(),
                support_extra_rad: 110f64.to_radians()
            }
        );
        assert_eq!(cfg.grid.beams.beams, 0);
        // Untouched fields keep the defaults.
        assert_eq!(
            cfg.grid.build.cell_size_m,
            LocalizerConfig::new(MOUNT).grid.build.cell_size_m
        );
    }

    #[test]
    fn errors_name_the_file_and_key() {
        let e = localizer_config("map = \"office\"", "p.toml", MOUNT).unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.toml: key `map` is not an algorithm parameter (the eval sets it itself)"
        );
        let e = localizer_config("[grid]\nmin_wal_length_m = 1.0", "p.toml", MOUNT).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("p.toml: unknown key `grid.min_wal_length_m`"),
            "{msg}"
        );
        let e = localizer_config("[grid]\nreset_after_rejected_scans = -1", "p.toml", MOUNT)
            .unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.toml: key `grid.reset_after_rejected_scans` must be a non-negative integer, \
             found integer `-1`"
        );
        let e = localizer_config("[grid", "p.toml", MOUNT).unwrap_err();
        assert!(e.to_string().starts_with("p.toml: not valid TOML"), "{e}");
        let e = localizer_config("[grid.beams]\nmin_turn_rad = 0.2", "p.toml", MOUNT).unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.toml: key `grid.beams.min_turn_rad` was renamed to `grid.beams.min_turn_deg` \
             (degrees)"
        );
    }

    /// The log's mount is kept exactly (its heading is only range-checked in degrees).
    #[test]
    fn the_logs_mount_is_kept_to_the_bit() {
        let mount = Pose2::new(0.1, -0.02, 0.1);
        assert_ne!(mount.heading_rad.to_degrees().to_radians(), 0.1);
        let cfg = localizer_config("max_odometry_jump_deg = 30", "p.toml", mount).unwrap();
        assert_eq!(cfg.laser_mount, mount);
        assert_eq!(cfg.max_odometry_jump_rad, 30f64.to_radians());
    }
}
