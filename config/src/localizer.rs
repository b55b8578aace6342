//! The top-level keys of the localizer (laser mount, odometry gate, priors), its size limits,
//! and the reader of a whole localizer profile.

use fuzzyloc_core::localizer::MAX_CELLS_LIMIT;
use fuzzyloc_core::{LaserMount, LocalizerConfig, Pose2};

use crate::section::{dump_key, Section, Unit};
use crate::{apply_sections, ConfigError};

/// Most grid worker threads a config may ask for.
pub const MAX_GRID_THREADS: usize = 64;

/// Reads a localizer profile: `table` (of the file `path`, see [`parse_table`](crate::parse_table)) holds only
/// algorithm keys (those of [`apply_top_level_keys`] and [`apply_sections`]), applied over the
/// core's defaults for a laser at `mount`. Any other key is refused by its dotted path.
pub fn read_profile(
    table: &toml::Table,
    path: &str,
    mount: LaserMount,
) -> Result<LocalizerConfig, ConfigError> {
    let mut top = Section::new(path, "", table);
    let mut localizer = LocalizerConfig::new(mount);
    apply_top_level_keys(&mut top, &mut localizer)?;
    apply_sections(&mut top, &mut localizer)?;
    top.finish()?;
    check_limits(path, &localizer)?;
    Ok(localizer)
}

/// `[laser_mount]` (required): within 10 m of the robot centre, heading in degrees.
pub fn read_laser_mount(top: &mut Section<'_>) -> Result<LaserMount, ConfigError> {
    let mount_table = top
        .table("laser_mount")?
        .ok_or_else(|| top.missing("laser_mount"))?;
    let mut m = Section::new(top.path(), "laser_mount", mount_table);
    m.renamed("heading_rad", "heading_deg", Unit::Deg)?;
    let laser_mount = Pose2::new(
        m.f64("x_m")?.ok_or_else(|| m.missing("x_m"))?,
        m.f64("y_m")?.ok_or_else(|| m.missing("y_m"))?,
        m.deg("heading_deg")?
            .ok_or_else(|| m.missing("heading_deg"))?,
    );
    for (k, v, limit) in [
        ("x_m", laser_mount.x_m, 10.0),
        ("y_m", laser_mount.y_m, 10.0),
    ] {
        m.check_range(v, -limit, limit, k)?;
    }
    m.check_deg_range(laser_mount.heading_rad, -360.0, 360.0, "heading_deg")?;
    m.finish()?;
    Ok(laser_mount)
}

/// Applies the localizer's top-level keys of `top` to `localizer`: `max_odometry_jump_m`,
/// `max_odometry_jump_deg`, `max_scans_since_seen`, `prior_confirm_scans`.
pub fn apply_top_level_keys(
    top: &mut Section<'_>,
    localizer: &mut LocalizerConfig,
) -> Result<(), ConfigError> {
    if let Some(v) = top.f64("max_odometry_jump_m")? {
        top.check(v > 0.0, "max_odometry_jump_m", "must be > 0")?;
        localizer.max_odometry_jump_m = v;
    }
    top.renamed("max_odometry_jump_rad", "max_odometry_jump_deg", Unit::Deg)?;
    if let Some(v) = top.deg("max_odometry_jump_deg")? {
        top.check(v > 0.0, "max_odometry_jump_deg", "must be > 0 degrees")?;
        localizer.max_odometry_jump_rad = v;
    }
    if let Some(v) = top.u32("max_scans_since_seen")? {
        localizer.max_scans_since_seen = v;
    }
    if let Some(v) = top.u32("prior_confirm_scans")? {
        top.check_range(v as f64, 0.0, 1000.0, "prior_confirm_scans")?;
        localizer.prior_confirm_scans = v;
    }
    Ok(())
}

/// The size limits of a whole configuration (`grid.max_cells`, `grid.threads`), checked once
/// every key is read.
pub fn check_limits(path: &str, localizer: &LocalizerConfig) -> Result<(), ConfigError> {
    let invalid = |key: &str, reason: String| ConfigError::Invalid {
        path: path.to_string(),
        key: key.to_string(),
        reason,
    };
    if localizer.grid.build.max_cells > MAX_CELLS_LIMIT {
        return Err(invalid(
            "grid.max_cells",
            format!(
                "must be at most {MAX_CELLS_LIMIT}, got {}",
                localizer.grid.build.max_cells
            ),
        ));
    }
    if localizer.grid.threads > MAX_GRID_THREADS {
        return Err(invalid(
            "grid.threads",
            format!(
                "must be at most {MAX_GRID_THREADS} (0 = the machine's cores), got {}",
                localizer.grid.threads
            ),
        ));
    }
    Ok(())
}

/// `[laser_mount]` as `--print-config` writes it (a deployment fact: the values are
/// placeholders, the keys are required).
pub fn dump_laser_mount(out: &mut String) {
    out.push_str(
        "\n[laser_mount]                        # required: the laser's pose on the robot\n",
    );
    dump_key(out, "x_m", "0.0", "m; forward of the robot's origin");
    dump_key(out, "y_m", "0.0", "m; to the left of the robot's origin");
    dump_key(
        out,
        "heading_deg",
        "0.0",
        "degrees; counter-clockwise from the robot's forward axis",
    );
}

/// The keys of [`apply_top_level_keys`] at the core's defaults, one `--print-config` line each.
pub fn dump_top_level_keys(out: &mut String) {
    let defaults = LocalizerConfig::new(Pose2::IDENTITY);
    dump_key(
        out,
        "max_odometry_jump_m",
        &format!("{:?}", defaults.max_odometry_jump_m),
        "m; one odometry message moving more is refused as absurd",
    );
    dump_key(
        out,
        "max_odometry_jump_deg",
        &Unit::Deg.show(defaults.max_odometry_jump_rad),
        "degrees; one odometry message turning more is refused as absurd",
    );
    dump_key(
        out,
        "max_scans_since_seen",
        &format!("{:?}", defaults.max_scans_since_seen),
        "scans; LPS walls seen at most this long ago feed the grid (0 = this scan's)",
    );
    dump_key(
        out,
        "prior_confirm_scans",
        &format!("{:?}", defaults.prior_confirm_scans),
        "scans; a given pose is localized after this many confirming scans (0 = at once)",
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{dump_sections, parse_table};

    const MOUNT: Pose2 = Pose2 {
        x_m: -0.04,
        y_m: 0.0,
        heading_rad: 0.1,
    };

    fn profile(text: &str) -> Result<LocalizerConfig, ConfigError> {
        read_profile(&parse_table(text, "p.toml")?, "p.toml", MOUNT)
    }

    fn error(text: &str) -> String {
        profile(text).unwrap_err().to_string()
    }

    #[test]
    fn the_printed_defaults_read_back_to_the_cores_bit_for_bit() {
        assert_eq!(profile("").unwrap(), LocalizerConfig::new(MOUNT));
        let mut text = String::new();
        dump_top_level_keys(&mut text);
        dump_sections(&mut text);
        let c = profile(&text).unwrap();
        let d = LocalizerConfig::new(MOUNT);
        assert_eq!(c, d);
        // Equal floats can still differ in their bits (±0): the angles are compared by bits.
        let g = (&c.grid, &d.grid);
        for (a, b) in [
            (c.max_odometry_jump_rad, d.max_odometry_jump_rad),
            (c.lps.clean_max_angle_rad, d.lps.clean_max_angle_rad),
            (g.0.predict.blur_per_rad, g.1.predict.blur_per_rad),
            (g.0.beams.heading_step_rad, g.1.beams.heading_step_rad),
        ] {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn keys_are_applied_in_the_cores_units() {
        let c = profile(
            "max_odometry_jump_m = 1.5\nmax_odometry_jump_deg = 30\nprior_confirm_scans = 0\n\
             [lps]\ncapacity = 10\nphi_growth_deg_per_deg = 0.4\n\
             [registration]\nenabled = false\nmax_angle_deg = 8\nmin_pairs = 3\n\
             [grid]\nblur_per_deg = 0.002\nmotion = \"global_shift\"\n\
             [grid.beams]\nmin_turn_deg = 5\n",
        )
        .unwrap();
        assert_eq!(c.laser_mount, MOUNT);
        assert_eq!(c.max_odometry_jump_m, 1.5);
        assert_eq!(c.max_odometry_jump_rad, 30f64.to_radians());
        assert_eq!(c.prior_confirm_scans, 0);
        assert_eq!(c.lps.capacity, 10);
        assert_eq!(c.lps.phi_growth_per_rad, 0.4);
        assert!(!c.registration.enabled);
        assert_eq!(c.registration.max_angle_rad, 8f64.to_radians());
        assert_eq!(c.registration.min_pairs, 3);
        assert_eq!(c.grid.predict.blur_per_rad, 0.002f64.to_degrees());
        assert_eq!(
            c.grid.predict.motion,
            fuzzyloc_core::grid::MotionModel::GlobalShift
        );
        assert_eq!(c.grid.beams.min_turn_rad, 5f64.to_radians());
    }

    #[test]
    fn every_error_names_the_file_and_the_key() {
        for (text, message) in [
            ("[grid", "p.toml: not valid TOML: "),
            (
                "[grid.window]\nenabeld = true",
                "p.toml: unknown key `grid.window.enabeld` (did you mean `grid.window.enabled`?)",
            ),
            (
                "max_odometry_jump_n = 1",
                "p.toml: unknown key `max_odometry_jump_n` (did you mean `max_odometry_jump_m`?)",
            ),
            // The mount is the caller's (the log's): not a key of a profile.
            ("[laser_mount]\nx_m = 0", "p.toml: unknown key `laser_mount`"),
            (
                "[lps]\ncapacity = \"many\"",
                "p.toml: key `lps.capacity` must be a non-negative integer, found string `\"many\"`",
            ),
            (
                "[grid.beams]\nmin_turn_rad = 0.2",
                "p.toml: key `grid.beams.min_turn_rad` was renamed to `grid.beams.min_turn_deg` \
                 (degrees)",
            ),
            (
                "[grid]\nenvelope = \"tight\"",
                "p.toml: key `grid.envelope` was removed: the product is always kept as the \
                 faithful outer envelope (the tight envelope lost its comparison; \
                 docs/decisions.md)",
            ),
            (
                "prior_confirm_scans = 2000",
                "p.toml: key `prior_confirm_scans`: must be in [0, 1000], got 2000",
            ),
            (
                "[lps]\nclean_max_angle_deg = 200",
                "p.toml: key `lps.clean_max_angle_deg`: must be in [0, 180] degrees, got 200",
            ),
            (
                "[registration]\nmax_angle_deg = 90",
                "p.toml: key `registration.max_angle_deg`: must be in (0°, 45°], got 90",
            ),
            (
                "[registration]\nmin_pair = 3",
                "p.toml: unknown key `registration.min_pair` (did you mean \
                 `registration.min_pairs`?)",
            ),
            (
                "[grid]\nmotion = \"teleport\"",
                "p.toml: key `grid.motion`: \"teleport\" is not one of \"per_cell\", \
                 \"global_shift\"",
            ),
            (
                "[grid]\nmax_cells = 4294967295",
                "p.toml: key `grid.max_cells`: must be at most 16777216, got 4294967295",
            ),
            (
                "[grid]\nthreads = 65",
                "p.toml: key `grid.threads`: must be at most 64 (0 = the machine's cores), got 65",
            ),
        ] {
            let e = error(text);
            assert!(e.starts_with(message), "{text:?}: {e}");
        }
    }

    #[test]
    fn the_laser_mount_is_read_in_degrees_and_bounded() {
        let read = |text: &str| {
            let table = parse_table(text, "d.toml").unwrap();
            let mut top = Section::new("d.toml", "", &table);
            read_laser_mount(&mut top)
        };
        let m = read("[laser_mount]\nx_m = 0.1\ny_m = -0.2\nheading_deg = 90\n").unwrap();
        assert_eq!(m, Pose2::new(0.1, -0.2, 90f64.to_radians()));
        for (text, message) in [
            ("", "d.toml: missing required key `laser_mount`"),
            (
                "[laser_mount]\nx_m = 0\ny_m = 0\n",
                "d.toml: missing required key `laser_mount.heading_deg`",
            ),
            (
                "[laser_mount]\nx_m = 1e300\ny_m = 0\nheading_deg = 0\n",
                "d.toml: key `laser_mount.x_m`: must be in [-10, 10], got 1.000e300",
            ),
            (
                "[laser_mount]\nx_m = 0\ny_m = 0\nheading_rad = 0\n",
                "d.toml: key `laser_mount.heading_rad` was renamed to `laser_mount.heading_deg` \
                 (degrees)",
            ),
        ] {
            assert_eq!(read(text).unwrap_err().to_string(), message, "{text:?}");
        }
    }

    #[test]
    fn numbers_in_messages_are_short() {
        assert_eq!(crate::short_number(0.0), "0");
        assert_eq!(crate::short_number(2.5), "2.5");
        assert_eq!(crate::short_number(1e300), "1.000e300");
        assert_eq!(crate::short_number(-1e-300), "-1.000e-300");
        assert_eq!(crate::short_number(f64::INFINITY), "inf");
    }
}
