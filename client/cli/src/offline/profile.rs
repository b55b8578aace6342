//! `fuzzyloc eval --config FILE`: localizer parameter overrides in the daemon's TOML format.
//!
//! The file holds the algorithm part of a `fuzzylocd` config — `max_odometry_jump_m`,
//! `max_odometry_jump_rad`, `[extractor]`, `[lps]`, `[grid]`, `[grid.obs_heading]`,
//! `[grid.window]` (keys = the core's field names; `fuzzylocd --print-config` lists them) — and
//! is parsed by the daemon's own reader ([`DaemonConfig::from_toml_str`]), so a profile tried
//! here runs unchanged in the daemon. The map and the laser mount come from the eval's
//! arguments and the log, so the file must not set `map`, `laser_mount` or the daemon's
//! service keys. A few core fields the daemon format does not (yet) read are taken here:
//! `max_scans_since_seen` and, in `[grid]`, `reset_after_rejected_scans`, `rho_width_scale`,
//! `snap_offsets`, `box_margin_cells`.

use fuzzyloc_core::localizer::LocalizerConfig;
use fuzzyloc_core::scan::LaserMount;
use fuzzyloc_daemon::config::DaemonConfig;

/// Why a profile was refused; every variant names the file and the key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: not valid TOML: {reason}")]
    Syntax { path: String, reason: String },
    #[error("{path}: key `{key}` is not an algorithm parameter (the eval sets it itself)")]
    NotAlgorithm { path: String, key: String },
    #[error("{path}: key `{key}` must be {expected}")]
    WrongType {
        path: String,
        key: String,
        expected: &'static str,
    },
    #[error(transparent)]
    Daemon(#[from] fuzzyloc_daemon::ConfigError),
}

/// Top-level keys of a daemon config that are not algorithm parameters.
const NOT_ALGORITHM: [&str; 11] = [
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
];

/// Applies the overrides in `text` (named `path` in errors) to the defaults for `mount`.
pub fn localizer_config(
    text: &str,
    path: &str,
    mount: LaserMount,
) -> Result<LocalizerConfig, ProfileError> {
    let mut table: toml::Table =
        text.parse()
            .map_err(|e: toml::de::Error| ProfileError::Syntax {
                path: path.to_string(),
                reason: e.message().to_string(),
            })?;
    for key in NOT_ALGORITHM {
        if table.contains_key(key) {
            return Err(ProfileError::NotAlgorithm {
                path: path.to_string(),
                key: key.to_string(),
            });
        }
    }
    // Keys the daemon reader does not know: taken out here, applied after it.
    let wrong = |key: &str, expected| ProfileError::WrongType {
        path: path.to_string(),
        key: key.to_string(),
        expected,
    };
    let max_scans_since_seen = match table.remove("max_scans_since_seen") {
        None => None,
        Some(toml::Value::Integer(i)) if (0..=u32::MAX as i64).contains(&i) => Some(i as u32),
        Some(_) => return Err(wrong("max_scans_since_seen", "a non-negative integer")),
    };
    let mut extra = GridExtras::default();
    if let Some(toml::Value::Table(g)) = table.get_mut("grid") {
        extra.reset_after_rejected_scans = match g.remove("reset_after_rejected_scans") {
            None => None,
            Some(toml::Value::Integer(i)) if (0..=u32::MAX as i64).contains(&i) => Some(i as u32),
            Some(_) => {
                return Err(wrong(
                    "grid.reset_after_rejected_scans",
                    "a non-negative integer",
                ))
            }
        };
        extra.rho_width_scale = match g.remove("rho_width_scale") {
            None => None,
            Some(toml::Value::Float(f)) if f.is_finite() && f > 0.0 => Some(f),
            Some(toml::Value::Integer(i)) if i > 0 => Some(i as f64),
            Some(_) => return Err(wrong("grid.rho_width_scale", "a number > 0")),
        };
        extra.box_margin_cells = match g.remove("box_margin_cells") {
            None => None,
            Some(toml::Value::Float(f)) if f.is_finite() && f >= 0.0 => Some(f as f32),
            Some(toml::Value::Integer(i)) if i >= 0 => Some(i as f32),
            Some(_) => return Err(wrong("grid.box_margin_cells", "a number >= 0")),
        };
        extra.snap_offsets = match g.remove("snap_offsets") {
            None => None,
            Some(toml::Value::Boolean(b)) => Some(b),
            Some(_) => return Err(wrong("grid.snap_offsets", "true or false")),
        };
    }
    // The daemon reader needs a map and a mount: a built-in map (never used) and the log's.
    table.insert("map".into(), "office".into());
    let mut m = toml::Table::new();
    m.insert("x_m".into(), mount.x_m.into());
    m.insert("y_m".into(), mount.y_m.into());
    m.insert("heading_rad".into(), mount.heading_rad.into());
    table.insert("laser_mount".into(), m.into());
    let full = toml::to_string(&table).expect("a TOML table serialises");
    let mut cfg = DaemonConfig::from_toml_str(&full, path, None)?.localizer;
    if let Some(v) = max_scans_since_seen {
        cfg.max_scans_since_seen = v;
    }
    if let Some(v) = extra.reset_after_rejected_scans {
        cfg.grid.reset_after_rejected_scans = v;
    }
    if let Some(v) = extra.rho_width_scale {
        cfg.grid.rho_width_scale = v;
    }
    if let Some(v) = extra.box_margin_cells {
        cfg.grid.box_margin_cells = v;
    }
    if let Some(v) = extra.snap_offsets {
        cfg.grid.snap_offsets = v;
    }
    Ok(cfg)
}

#[derive(Default)]
struct GridExtras {
    reset_after_rejected_scans: Option<u32>,
    rho_width_scale: Option<f64>,
    box_margin_cells: Option<f32>,
    snap_offsets: Option<bool>,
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
    fn overrides_reach_every_section_and_the_extras() {
        let text = r#"
max_odometry_jump_m = 3.5
max_scans_since_seen = 2
[lps]
max_translation_m = 4.0
[grid]
min_wall_length_m = 1.0
min_consistency = 0.0
reset_after_rejected_scans = 0
rho_width_scale = 2
snap_offsets = false
[grid.obs_heading]
mode = "fixed"
core_rad = 0.349
support_rad = 1.92
"#;
        let cfg = localizer_config(text, "p.toml", MOUNT).unwrap();
        assert_eq!(cfg.laser_mount, MOUNT);
        assert_eq!(cfg.max_odometry_jump_m, 3.5);
        assert_eq!(cfg.max_scans_since_seen, 2);
        assert_eq!(cfg.lps.max_translation_m, 4.0);
        assert_eq!(cfg.grid.min_wall_length_m, 1.0);
        assert_eq!(cfg.grid.min_consistency, 0.0);
        assert_eq!(cfg.grid.reset_after_rejected_scans, 0);
        assert_eq!(cfg.grid.rho_width_scale, 2.0);
        assert!(!cfg.grid.snap_offsets);
        assert_eq!(
            cfg.grid.obs_heading,
            ObsHeading::Fixed {
                core_rad: 0.349,
                support_rad: 1.92
            }
        );
        // Untouched fields keep the defaults.
        assert_eq!(
            cfg.grid.cell_size_m,
            LocalizerConfig::new(MOUNT).grid.cell_size_m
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
            "p.toml: key `grid.reset_after_rejected_scans` must be a non-negative integer"
        );
        let e = localizer_config("[grid", "p.toml", MOUNT).unwrap_err();
        assert!(e.to_string().starts_with("p.toml: not valid TOML"), "{e}");
    }

    #[test]
    fn the_shipped_profile_parses() {
        let text = include_str!("../../../../docs/real-data.toml");
        let cfg = localizer_config(text, "docs/real-data.toml", MOUNT).unwrap();
        assert_ne!(cfg, LocalizerConfig::new(MOUNT));
    }
}
