//! The algorithm's keys in the daemon's config format (`fuzzylocd`'s file and `fuzzyloc eval
//! --config` share them): degrees converted to the core's radians, radian keys refused naming
//! their degrees key, range errors in degrees, keys of earlier versions refused with what
//! replaced them, and the printed defaults reading back to the core's bit for bit.

use fuzzyloc_config::{
    apply_sections, apply_top_level_keys, check_limits, dump_laser_mount, dump_sections,
    dump_top_level_keys, parse_table, read_laser_mount, ConfigError, Section,
};
use fuzzyloc_core::grid::{MotionModel, ObsHeading};
use fuzzyloc_core::{LocalizerConfig, Pose2};

const MINIMAL: &str = "map = \"office\"\n[laser_mount]\nx_m = 0.1\ny_m = 0\nheading_deg = 0\n";

/// Reads `text` as the daemon reads its algorithm keys: `[laser_mount]`, the localizer's
/// top-level keys and the sections, every key accounted for (`map` is the daemon's and only
/// consumed here).
fn parse(text: &str) -> Result<LocalizerConfig, ConfigError> {
    let table = parse_table(text, "test.toml")?;
    let mut top = Section::new("test.toml", "", &table);
    let _ = top.string("map")?;
    let mount = read_laser_mount(&mut top)?;
    let mut localizer = LocalizerConfig::new(mount);
    apply_top_level_keys(&mut top, &mut localizer)?;
    apply_sections(&mut top, &mut localizer)?;
    top.finish()?;
    check_limits("test.toml", &localizer)?;
    Ok(localizer)
}

/// The algorithm's part of `fuzzylocd --print-config`.
fn default_config_text() -> String {
    let mut out = String::from("map = \"office\"\n");
    dump_top_level_keys(&mut out);
    dump_laser_mount(&mut out);
    dump_sections(&mut out);
    out
}

/// Every key the core holds in radians is written in degrees: the radian name is refused
/// naming its degrees key and unit.
#[test]
fn radian_keys_are_refused_naming_their_degrees_key() {
    let cases = [
        (
            "",
            "max_odometry_jump_rad",
            "max_odometry_jump_deg",
            "degrees",
        ),
        ("laser_mount", "heading_rad", "heading_deg", "degrees"),
        (
            "lps",
            "growth_per_rad_per_m",
            "growth_per_deg_per_m",
            "per degree turned",
        ),
        (
            "lps",
            "phi_growth_per_rad",
            "phi_growth_deg_per_deg",
            "degrees per degree turned",
        ),
        (
            "lps",
            "clean_max_angle_rad",
            "clean_max_angle_deg",
            "degrees",
        ),
        ("grid", "step_rotation_rad", "step_rotation_deg", "degrees"),
        ("grid", "blur_per_rad", "blur_per_deg", "per degree turned"),
        (
            "grid",
            "heading_growth_per_rad",
            "heading_growth_deg_per_deg",
            "degrees per degree turned",
        ),
        (
            "grid",
            "heading_growth_per_m",
            "heading_growth_deg_per_m",
            "degrees per metre",
        ),
        ("grid", "push_max_core_rad", "push_max_core_deg", "degrees"),
        (
            "grid.obs_heading",
            "core_extra_rad",
            "core_extra_deg",
            "degrees",
        ),
        (
            "grid.obs_heading",
            "support_extra_rad",
            "support_extra_deg",
            "degrees",
        ),
        ("grid.beams", "min_turn_rad", "min_turn_deg", "degrees"),
        (
            "grid.beams",
            "extra_half_span_rad",
            "extra_half_span_deg",
            "degrees",
        ),
        (
            "grid.beams",
            "max_half_span_rad",
            "max_half_span_deg",
            "degrees",
        ),
        (
            "grid.beams",
            "heading_step_rad",
            "heading_step_deg",
            "degrees",
        ),
    ];
    for (section, old, new, unit) in cases {
        let dotted = |k: &str| {
            if section.is_empty() {
                k.to_string()
            } else {
                format!("{section}.{k}")
            }
        };
        let text = match section {
            "" => format!("{old} = 0.5\n{MINIMAL}"),
            "laser_mount" => {
                format!("map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\n{old} = 0.5\n")
            }
            _ => format!("{MINIMAL}[{section}]\n{old} = 0.5\n"),
        };
        let e = parse(&text).unwrap_err();
        assert_eq!(
            e,
            ConfigError::Renamed {
                path: "test.toml".into(),
                key: dotted(old),
                new_key: dotted(new),
                unit: unit.into(),
            },
            "{old}"
        );
        assert_eq!(
            e.to_string(),
            format!(
                "test.toml: key `{}` was renamed to `{}` ({unit})",
                dotted(old),
                dotted(new)
            )
        );
        // The degrees key is read in its place.
        let text = text.replace(&format!("{old} = 0.5"), &format!("{new} = 0.5"));
        parse(&text).unwrap_or_else(|e| panic!("{new}: {e}"));
    }
    // No printed key is in radians, and every renamed key is printed under its new name.
    let printed = default_config_text();
    for line in printed.lines() {
        let key = line.split('=').next().unwrap().trim();
        assert!(!key.contains("_rad"), "a radian key is printed: {line:?}");
    }
    for (_, _, new, _) in cases {
        assert!(
            printed.lines().any(|l| l.starts_with(&format!("{new} = "))),
            "{new} is not printed"
        );
    }
}

/// Degrees are converted to the core's radians when read (rates by their unit).
#[test]
fn degrees_are_converted_to_radians() {
    let text = "max_odometry_jump_deg = 30\nmap = \"office\"\n[laser_mount]\nx_m = 0\n\
                y_m = 0\nheading_deg = 90\n[lps]\ngrowth_per_deg_per_m = 0.001\n\
                phi_growth_deg_per_deg = 0.4\nclean_max_angle_deg = 30\n[grid]\n\
                step_rotation_deg = 1\nblur_per_deg = 0.002\n\
                heading_growth_deg_per_deg = 0.25\nheading_growth_deg_per_m = 3\n\
                push_max_core_deg = 60\n[grid.obs_heading]\ncore_extra_deg = 4\n\
                support_extra_deg = 16\n[grid.beams]\nmin_turn_deg = 5\n\
                extra_half_span_deg = 6\nmax_half_span_deg = 40\nheading_step_deg = 1.5\n";
    let c = parse(text).unwrap();
    let l = &c;
    assert_eq!(l.laser_mount.heading_rad, std::f64::consts::FRAC_PI_2);
    assert_eq!(l.max_odometry_jump_rad, 30f64.to_radians());
    assert_eq!(l.lps.growth_per_rad_per_m, 0.001f64.to_degrees());
    assert_eq!(l.lps.phi_growth_per_rad, 0.4);
    assert_eq!(l.lps.clean_max_angle_rad, 30f64.to_radians());
    let g = &l.grid;
    assert_eq!(g.predict.step_rotation_rad, 1f64.to_radians());
    assert_eq!(g.predict.blur_per_rad, 0.002f64.to_degrees());
    assert_eq!(g.predict.heading_growth_per_rad, 0.25);
    assert_eq!(g.predict.heading_growth_per_m, 3f64.to_radians());
    assert_eq!(g.predict.push_max_core_rad, 60f64.to_radians());
    assert_eq!(g.obs_heading.core_extra_rad, 4f64.to_radians());
    assert_eq!(g.obs_heading.support_extra_rad, 16f64.to_radians());
    assert_eq!(g.beams.min_turn_rad, 5f64.to_radians());
    assert_eq!(g.beams.extra_half_span_rad, 6f64.to_radians());
    assert_eq!(g.beams.max_half_span_rad, 40f64.to_radians());
    assert_eq!(g.beams.heading_step_rad, 1.5f64.to_radians());
}

/// The printed defaults read back to the core's defaults bit for bit, and show the degrees
/// the core's defaults were written as.
#[test]
fn printed_angle_defaults_are_the_cores_in_degrees() {
    let text = default_config_text();
    let d = LocalizerConfig::new(Pose2::IDENTITY);
    let c = parse(&text).unwrap();
    let l = &c;
    let bits = |a: f64, b: f64, what: &str| assert_eq!(a.to_bits(), b.to_bits(), "{what}");
    bits(
        l.max_odometry_jump_rad,
        d.max_odometry_jump_rad,
        "max_odometry_jump",
    );
    bits(l.laser_mount.heading_rad, 0.0, "heading");
    bits(
        l.lps.growth_per_rad_per_m,
        d.lps.growth_per_rad_per_m,
        "growth",
    );
    bits(
        l.lps.phi_growth_per_rad,
        d.lps.phi_growth_per_rad,
        "phi_growth",
    );
    bits(
        l.lps.clean_max_angle_rad,
        d.lps.clean_max_angle_rad,
        "clean_max_angle",
    );
    let (g, dg) = (&l.grid, &d.grid);
    bits(
        g.predict.step_rotation_rad,
        dg.predict.step_rotation_rad,
        "step_rotation",
    );
    bits(g.predict.blur_per_rad, dg.predict.blur_per_rad, "blur_per");
    bits(
        g.predict.heading_growth_per_rad,
        dg.predict.heading_growth_per_rad,
        "heading_growth/rad",
    );
    bits(
        g.predict.heading_growth_per_m,
        dg.predict.heading_growth_per_m,
        "heading_growth/m",
    );
    bits(
        g.predict.push_max_core_rad,
        dg.predict.push_max_core_rad,
        "push_max_core",
    );
    bits(
        g.obs_heading.core_extra_rad,
        dg.obs_heading.core_extra_rad,
        "core_extra",
    );
    bits(
        g.obs_heading.support_extra_rad,
        dg.obs_heading.support_extra_rad,
        "support_extra",
    );
    bits(g.beams.min_turn_rad, dg.beams.min_turn_rad, "min_turn");
    bits(
        g.beams.extra_half_span_rad,
        dg.beams.extra_half_span_rad,
        "extra_half_span",
    );
    bits(
        g.beams.max_half_span_rad,
        dg.beams.max_half_span_rad,
        "max_half_span",
    );
    bits(
        g.beams.heading_step_rad,
        dg.beams.heading_step_rad,
        "heading_step",
    );
    assert_eq!(*l, d);
    // The values the core's defaults were written as (`x.to_radians()` in the core).
    for line in [
        "heading_deg = 0.0",
        "clean_max_angle_deg = 45.0",
        "phi_growth_deg_per_deg = 0.2",
        "growth_per_deg_per_m = 0.0",
        "step_rotation_deg = 0.25",
        "heading_growth_deg_per_deg = 0.3",
        "heading_growth_deg_per_m = 2.0",
        "push_max_core_deg = 90.0",
        "core_extra_deg = 2.0",
        "support_extra_deg = 15.0",
        "min_turn_deg = 10.0",
        "extra_half_span_deg = 5.0",
        "max_half_span_deg = 45.0",
        "heading_step_deg = 2.0",
        // 0.05 m per radian.
        "blur_per_deg = 0.0008726646259971648",
        "max_odometry_jump_deg = 60.0",
    ] {
        assert!(
            text.lines().any(|l| l.starts_with(&format!("{line} "))),
            "{line:?} not in the printed defaults"
        );
    }
    let c = parse(&format!("max_odometry_jump_deg = 60\n{MINIMAL}")).unwrap();
    assert_eq!(c.max_odometry_jump_rad, 60f64.to_radians());
}

/// Range checks of angle keys name the degrees key and give the limits in degrees.
#[test]
fn angle_range_errors_are_in_degrees() {
    let mount = "map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 400\n";
    for (text, key, reason) in [
        (
            mount.to_string(),
            "laser_mount.heading_deg",
            "must be in [-360, 360] degrees, got 400",
        ),
        (
            format!("max_odometry_jump_deg = 0\n{MINIMAL}"),
            "max_odometry_jump_deg",
            "must be > 0 degrees",
        ),
        (
            format!("{MINIMAL}[lps]\nclean_max_angle_deg = 200\n"),
            "lps.clean_max_angle_deg",
            "must be in [0, 180] degrees, got 200",
        ),
        (
            format!("{MINIMAL}[lps]\nphi_growth_deg_per_deg = -0.1\n"),
            "lps.phi_growth_deg_per_deg",
            "must be >= 0",
        ),
        (
            format!("{MINIMAL}[lps]\ngrowth_per_deg_per_m = -1\n"),
            "lps.growth_per_deg_per_m",
            "must be >= 0",
        ),
        (
            format!("{MINIMAL}[grid]\nstep_rotation_deg = -1\n"),
            "grid.step_rotation_deg",
            "must be >= 0",
        ),
        (
            format!("{MINIMAL}[grid]\nblur_per_deg = -1\n"),
            "grid.blur_per_deg",
            "must be >= 0",
        ),
        (
            format!("{MINIMAL}[grid.beams]\nmax_half_span_deg = 190\n"),
            "grid.beams.max_half_span_deg",
            "must be in (0, 180] degrees",
        ),
        (
            format!("{MINIMAL}[grid.beams]\nheading_step_deg = 0\n"),
            "grid.beams.heading_step_deg",
            "must be in (0, 180] degrees",
        ),
        (
            format!("{MINIMAL}[grid.beams]\nmin_turn_deg = -5\n"),
            "grid.beams.min_turn_deg",
            "must be >= 0 degrees",
        ),
        (
            format!("{MINIMAL}[grid.obs_heading]\nsupport_extra_deg = -5\n"),
            "grid.obs_heading.support_extra_deg",
            "must be >= 0 degrees",
        ),
    ] {
        let e = parse(&text).unwrap_err();
        assert_eq!(
            e,
            ConfigError::Invalid {
                path: "test.toml".into(),
                key: key.into(),
                reason: reason.into()
            },
            "{key}"
        );
    }
    // The limits themselves are accepted.
    let c = parse(&format!(
        "{MINIMAL}[lps]\nclean_max_angle_deg = 180\n[grid.beams]\nmax_half_span_deg = 180\n"
    ))
    .unwrap();
    assert_eq!(c.lps.clean_max_angle_rad, std::f64::consts::PI);
    assert_eq!(c.grid.beams.max_half_span_rad, std::f64::consts::PI);
}

#[test]
fn algorithm_keys_are_applied() {
    let text = format!(
        "max_odometry_jump_m = 1.5\n{MINIMAL}[extractor]\nmin_points = 9\n[lps]\ncapacity = 10\n\
         [grid]\ncell_size_m = 0.2\nmotion = \"global_shift\"\n[grid.window]\nenabled = false\n\
         [grid.obs_heading]\ncore_extra_deg = 3\nsupport_extra_deg = 20\n\
         [grid.beams]\nbeams = 12\nmin_travel_m = 0.5\n"
    );
    let c = parse(&text).unwrap();
    let l = &c;
    assert_eq!(l.extractor.min_points, 9);
    assert_eq!(l.lps.capacity, 10);
    assert_eq!(l.grid.build.cell_size_m, 0.2);
    assert_eq!(l.grid.predict.motion, MotionModel::GlobalShift);
    assert!(!l.grid.window.enabled);
    assert_eq!(
        l.grid.obs_heading,
        ObsHeading {
            core_extra_rad: 3f64.to_radians(),
            support_extra_rad: 20f64.to_radians()
        }
    );
    assert_eq!((l.grid.beams.beams, l.grid.beams.min_travel_m), (12, 0.5));
    assert_eq!(l.max_odometry_jump_m, 1.5);
    // Keys of earlier versions are refused with what replaced them.
    for (section, line, key) in [
        ("grid", "normalisation = \"divide\"", "grid.normalisation"),
        ("grid", "envelope = \"tight\"", "grid.envelope"),
        ("grid", "rho_phi_coupling = true", "grid.rho_phi_coupling"),
        ("lps", "max_translation_m = 2.0", "lps.max_translation_m"),
        ("lps", "max_rotation_rad = 1.0", "lps.max_rotation_rad"),
        (
            "grid.obs_heading",
            "mode = \"fixed\"",
            "grid.obs_heading.mode",
        ),
    ] {
        let e = parse(&format!("{MINIMAL}[{section}]\n{line}\n")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Removed { key: k, replacement, .. }
                if k == key && replacement.contains("docs/decisions.md")),
            "{line}: {e}"
        );
    }
    let e = parse(&format!(
        "{MINIMAL}[grid.beams]\ncrossing_reliability = 1.5\n"
    ))
    .unwrap_err();
    assert!(
        matches!(&e, ConfigError::Invalid { key, .. } if key == "grid.beams.crossing_reliability"),
        "{e}"
    );
    let e = parse(&format!("{MINIMAL}[grid]\nmotion = \"teleport\"\n")).unwrap_err();
    assert!(
        matches!(&e, ConfigError::Invalid { key, .. } if key == "grid.motion"),
        "{e}"
    );
    let e = parse(&format!("{MINIMAL}[grid.window]\nenabeld = true\n")).unwrap_err();
    assert!(e.to_string().contains("`grid.window.enabeld`"), "{e}");
    let e = parse(&format!(
        "{MINIMAL}[grid.obs_heading]\ncore_extra_deg = -1.0\n"
    ))
    .unwrap_err();
    assert!(
        matches!(&e, ConfigError::Invalid { key, .. } if key == "grid.obs_heading.core_extra_deg"),
        "{e}"
    );
}
