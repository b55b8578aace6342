//! The algorithm's sections: `[extractor]`, `[lps]`, `[registration]`, `[grid]` and its subtables
//! `[grid.window]`, `[grid.beams]`, `[grid.discount]`, `[grid.obs_heading]`. Each section's keys
//! are declared once (`section_fields!`): the reader, the `--print-config` writer and the
//! table of (field, key) come from the same list.

use fuzzyloc_core::grid::{
    BeamConfig, EstimateConfig, GridBuild, GridConfig, MotionModel, ObsHeading, ObserveConfig,
    PredictConfig, WallDiscount, WindowConfig,
};
use fuzzyloc_core::lps::LpsConfig;
use fuzzyloc_core::registration::RegistrationConfig;
use fuzzyloc_core::segment::ExtractorConfig;
use fuzzyloc_core::LocalizerConfig;

use crate::section::{dump_key, Section, Unit};
use crate::ConfigError;

/// Applies the algorithm's sections of `top` (`[extractor]`, `[lps]`, `[registration]`, `[grid]` and its
/// subtables) to `localizer`, each section's unknown keys refused.
pub fn apply_sections(
    top: &mut Section<'_>,
    localizer: &mut LocalizerConfig,
) -> Result<(), ConfigError> {
    let path = top.path();
    if let Some(t) = top.table("extractor")? {
        let mut s = Section::new(path, "extractor", t);
        apply_extractor(&mut s, &mut localizer.extractor)?;
        s.finish()?;
        localizer
            .extractor
            .validate()
            .map_err(|e| ConfigError::Invalid {
                path: path.to_string(),
                key: format!("extractor.{}", e.name),
                reason: e.reason.clone(),
            })?;
    }
    if let Some(t) = top.table("lps")? {
        let mut s = Section::new(path, "lps", t);
        for k in ["max_translation_m", "max_rotation_rad"] {
            s.removed(
                k,
                "any gap between two scans widens the local perceptual state instead of \
                 clearing it (docs/decisions.md)",
            )?;
        }
        apply_lps(&mut s, &mut localizer.lps)?;
        check_lps(&s, &localizer.lps)?;
        s.finish()?;
        localizer.lps.validate().map_err(|e| ConfigError::Invalid {
            path: path.to_string(),
            key: format!("lps.{}", user_key(LPS_KEYS, e.name)),
            reason: e.reason.clone(),
        })?;
    }
    if let Some(t) = top.table("registration")? {
        let mut s = Section::new(path, "registration", t);
        apply_registration(&mut s, &mut localizer.registration)?;
        s.finish()?;
        let r = &localizer.registration;
        r.validate().map_err(|e| ConfigError::Invalid {
            path: path.to_string(),
            key: format!("registration.{}", user_key(REGISTRATION_KEYS, e.name)),
            reason: e.reason.clone(),
        })?;
    }
    if let Some(t) = top.table("grid")? {
        let mut s = Section::new(path, "grid", t);
        apply_grid(&mut s, &mut localizer.grid)?;
        if let Some(w) = s.table("window")? {
            let mut ws = Section::new(path, "grid.window", w);
            apply_window(&mut ws, &mut localizer.grid.window)?;
            ws.finish()?;
        }
        if let Some(b) = s.table("beams")? {
            let mut bs = Section::new(path, "grid.beams", b);
            apply_beams(&mut bs, &mut localizer.grid.beams)?;
            check_beams(&bs, &localizer.grid.beams)?;
            bs.finish()?;
        }
        if let Some(d) = s.table("discount")? {
            let mut ds = Section::new(path, "grid.discount", d);
            apply_discount(&mut ds, &mut localizer.grid.discount)?;
            check_discount(&ds, &localizer.grid.discount)?;
            ds.finish()?;
        }
        if let Some(o) = s.table("obs_heading")? {
            let mut os = Section::new(path, "grid.obs_heading", o);
            obs_heading(&mut os, &mut localizer.grid.obs_heading)?;
            os.finish()?;
        }
        s.finish()?;
    }
    Ok(())
}

/// The key of a field: its name, or the degrees key given with `as` (the field's radian name
/// is then refused naming it).
macro_rules! field_key {
    ($field:ident) => {
        stringify!($field)
    };
    ($field:ident as $key:ident) => {
        stringify!($key)
    };
}

/// A field's value as written: angles in degrees ([`Unit`]), the rest as they are.
macro_rules! field_text {
    (deg, $v:expr) => {
        Unit::Deg.show($v)
    };
    (deg_per_m, $v:expr) => {
        Unit::DegPerM.show($v)
    };
    (per_deg, $v:expr) => {
        Unit::PerDeg.show($v)
    };
    (deg_per_deg, $v:expr) => {
        Unit::DegPerDeg.show($v)
    };
    ($kind:ident, $v:expr) => {
        format!("{:?}", $v)
    };
}

/// Refuses the radian name of a degrees key.
macro_rules! field_renamed {
    ($s:ident, $kind:ident, $field:ident) => {};
    ($s:ident, deg, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::Deg)?
    };
    ($s:ident, deg_per_m, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::DegPerM)?
    };
    ($s:ident, per_deg, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::PerDeg)?
    };
    ($s:ident, deg_per_deg, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::DegPerDeg)?
    };
}

/// Declares, once, the keys of an algorithm section: a reader that applies them, a writer
/// that prints the defaults with their unit and meaning (`--print-config`), and the table
/// (field name, key). Key = field name, or for an angle the degrees key given with `as`
/// (kinds `deg`, `deg_per_m`, `per_deg`, `deg_per_deg`: converted to the core's radians when
/// read). The doc starts with the unit ("m; …", "degrees; …") when the value has one.
macro_rules! section_fields {
    ($apply:ident, $dump:ident, $keys:ident, $ty:ty {
        $($kind:ident $field:ident $(as $key:ident)? $doc:literal),* $(,)?
    }) => {
        fn $apply(s: &mut Section<'_>, c: &mut $ty) -> Result<(), ConfigError> {
            $( field_renamed!(s, $kind, $field $(as $key)?); )*
            $( if let Some(v) = s.$kind(field_key!($field $(as $key)?))? { c.$field = v; } )*
            Ok(())
        }
        fn $dump(c: &$ty, out: &mut String) {
            $( dump_key(out, field_key!($field $(as $key)?), &field_text!($kind, c.$field), $doc); )*
        }
        /// (field name, key) of every key of the section.
        #[allow(dead_code)]
        const $keys: &[(&str, &str)] = &[ $( (stringify!($field), field_key!($field $(as $key)?)), )* ];
    };
}

/// The key of the core's field `name` in a section's table (the name itself if not there).
fn user_key<'a>(keys: &[(&'a str, &'a str)], name: &'a str) -> &'a str {
    keys.iter()
        .find(|(field, _)| *field == name)
        .map_or(name, |(_, key)| key)
}

section_fields!(apply_extractor, dump_extractor, EXTRACTOR_KEYS, ExtractorConfig {
    f64 break_distance_m "m; consecutive scan points farther apart than this start a new piece",
    usize min_points "points; fewest points in a line group (IEPF N_min)",
    f64 rho_max_m "m; IEPF split threshold at short range (farthest point from the chord)",
    f64 rho_max_per_m "m per m of range; the split threshold grows with range: max(rho_max_m, this · r)",
    f64 fit_core_quantile "probability; Student's t quantile of the ρ fit factor's core width",
    f64 fit_support_quantile "probability; Student's t quantile of the ρ fit factor's support width",
    f64 range_core_m "m; laser range factor, full core width (about 1σ of the range noise)",
    f64 range_support_m "m; laser range factor, full support width (about 3σ)",
    f64 dead_reckoning_core_m "m; dead-reckoning factor of ρ, full core width",
    f64 dead_reckoning_support_m "m; dead-reckoning factor of ρ, full support width",
    f64 min_rho_width_m "m; narrowest ρ core (collinear points give a zero fit width)",
    f64 min_length_m "m; shortest segment extracted",
});

section_fields!(apply_lps, dump_lps, LPS_KEYS, LpsConfig {
    usize capacity "segments; most segments the local perceptual state keeps",
    f64 growth_per_m "m per m; ρ core growth per metre travelled",
    per_deg growth_per_rad_per_m as growth_per_deg_per_m "m per degree per m of range; ρ core growth per degree turned",
    deg_per_deg phi_growth_per_rad as phi_growth_deg_per_deg "degrees per degree; φ core growth per degree turned",
    f64 phi_match "similarity in [0, 1]; least φ similarity for two segments to fuse",
    f64 rho_match "similarity in [0, 1]; least ρ similarity for two segments to fuse",
    f64 min_overlap_m "m; least overlap along the line for two segments to fuse (0 = any)",
    u32 max_count "readings; cap of a segment's reading count (old segments stay open to evidence)",
    deg clean_max_angle_rad as clean_max_angle_deg "degrees; largest orientation difference of a containment merge",
    f64 clean_containment_tol_m "m; tolerance of the containment test along the line",
    u32 clean_min_points "readings; segments with fewer are deleted",
    f64 clean_min_length_m "m; segments shorter than this are deleted",
    f64 clean_shape_factor "ratio; a segment must be longer than 2 · ρ support · this",
    u32 forget_after_scans "scans; a segment not seen for longer is forgotten",
    f64 forget_support_m "m; a segment whose ρ support grew wider is forgotten",
    f64 wall_min_length_m "m; a wall (observed by the grid) is at least this long",
    u32 wall_min_points "readings; a wall has at least this many readings",
    f64 wall_max_support_m "m; a wall's ρ support is at most this wide",
    u32 wall_min_observations "scans; a wall was seen in at least this many scans",
    f64 wall_min_distance_m "m; a wall is at least this far from the robot",
});

section_fields!(apply_registration, dump_registration, REGISTRATION_KEYS, RegistrationConfig {
    bool enabled "the odometry increment corrected by the scan's segments against the LPS (off: dead reckoning alone, the paper's)",
    deg max_angle_rad as max_angle_deg "degrees; largest orientation difference of a candidate pair (rotation error corrected per scan)",
    f64 max_offset_m "m; largest ρ difference of a candidate pair",
    deg inlier_angle_rad as inlier_angle_deg "degrees; a pair within this of the rotation agrees with it",
    f64 inlier_offset_m "m; a pair within this of the translation agrees with it",
    f64 min_length_m "m; both segments of a pair are at least this long",
    usize min_pairs "segments; fresh segments that must agree for a correction",
});

section_fields!(apply_grid_build, dump_grid_build, GRID_BUILD_KEYS, GridBuild {
    f64 cell_size_m "m; side of a grid cell",
    f64 border_m "m; margin around the map's bounding box (kept at the floor)",
    usize max_cells "cells; larger grids are refused",
    f64 max_range_m "m; laser range used for visibility: farther walls never match a cell",
    f64 min_wall_length_m "m; shorter map walls are never matched (they still occlude)",
    f64 coplanar_occluder_m "m; a wall within this of another's line does not hide it (one surface drawn twice)",
});

section_fields!(apply_grid_predict, dump_grid_predict, GRID_PREDICT_KEYS, PredictConfig {
    f64 step_translation_m "m; odometry is applied once it adds up to this (or step_rotation_deg)",
    deg step_rotation_rad as step_rotation_deg "degrees; odometry is applied once it adds up to this (or step_translation_m)",
    f64 blur_per_m "m per m; blur reach per metre travelled",
    per_deg blur_per_rad as blur_per_deg "m per degree; blur reach per degree turned",
    f64 blur_decay_m "m; the blur's possibility falls by e over this distance slipped (1e9 = plateau)",
    f32 blur_edge "possibility; soft edge of every predict step (weight at one cell)",
    deg_per_deg heading_growth_per_rad as heading_growth_deg_per_deg "degrees per degree; heading core growth per degree turned (support: twice)",
    deg_per_m heading_growth_per_m as heading_growth_deg_per_m "degrees per m; heading core growth per metre travelled (support: twice)",
    deg push_max_core_rad as push_max_core_deg "degrees; cells with a wider heading core are not pushed by predict",
});

section_fields!(apply_grid_observe, dump_grid_observe, GRID_OBSERVE_KEYS, ObserveConfig {
    f64 along_tolerance_m "m; slack fitting a segment inside a wall's visible extent",
    f64 rho_width_scale "ratio; band half-widths are this / 2 times the segment's ρ widths",
    f32 min_consistency "possibility; observations no cell explains this well are skipped (0 = off)",
    bool rejected_scans_lower_reliability "a scan whose observations were all rejected lowers the reliability",
    u32 reset_after_rejected_scans "scans; this many all-rejected full-pass scans reset to ignorance",
    bool snap_offsets "an applied observation moves each cell's sub-cell position onto the observed distance",
    bool disjoint_candidates_pick_best "candidates with disjoint headings: keep the one the belief supports",
    f32 along_min_fraction "ratio; share of the segment that must lie on the wall's visible extent",
});

section_fields!(apply_grid_estimate, dump_grid_estimate, GRID_ESTIMATE_KEYS, EstimateConfig {
    f32 top_threshold "possibility; cells above it form the top region (estimate, box)",
    f32 box_margin_cells "cells; the box extends this far beyond the top region",
    f64 localized_quality "ratio; localized needs one hypothesis and reliability · focus ≥ this",
    bool pose_from_best_hypothesis "with several hypotheses, the pose is the best one's (not the centre of all)",
});

section_fields!(apply_grid_top, dump_grid_top, GRID_TOP_KEYS, GridConfig {
    f32 bias "possibility; floor of every cell",
    usize threads "threads; of the data-parallel passes (0 = the machine's cores; same result for any)",
});

/// The `[grid]` keys of every part of [`GridConfig`] (one flat section for the user).
#[cfg(test)]
const GRID_KEYS: [&[(&str, &str)]; 5] = [
    GRID_BUILD_KEYS,
    GRID_TOP_KEYS,
    GRID_PREDICT_KEYS,
    GRID_OBSERVE_KEYS,
    GRID_ESTIMATE_KEYS,
];

section_fields!(apply_window, dump_window, WINDOW_KEYS, WindowConfig {
    bool enabled "off: every operation covers the whole grid",
    f32 active_margin "possibility; a cell is active when above the floor by this",
    u32 full_pass_every "scans; a full pass at least this often (0 = only when triggered)",
    f64 full_pass_below_reliability "reliability; a full pass on the next scan below this",
});

section_fields!(apply_beams, dump_beams, BEAM_KEYS, BeamConfig {
    usize beams "beams; used per scan for endpoints and free space (0 = off)",
    f64 fall_m "m; an endpoint's match falls to 0 at this distance from the nearest wall",
    f32 crossing_reliability "reliability; of a beam's free space (a wall across it)",
    f32 endpoint_reliability "reliability; of an endpoint far from every wall (furniture, people)",
    f32 reliability "reliability; of the whole beam observation when every beam is explained",
    f32 independent_beams "beams; the beams are worth this many independent ones",
    f64 min_travel_m "m; the beams are applied again after this much travel (or min_turn_deg)",
    deg min_turn_rad as min_turn_deg "degrees; the beams are applied again after this much turning (or min_travel_m)",
    f32 full_share "ratio; share of beams a true pose explains; less bounds the reliability",
    f32 min_height "possibility; cells below it are not evaluated",
    deg extra_half_span_rad as extra_half_span_deg "degrees; headings sampled over the cell's core widened by this each side",
    deg max_half_span_rad as max_half_span_deg "degrees; at most this far either side of a cell's heading",
    deg heading_step_rad as heading_step_deg "degrees; spacing of the sampled headings",
    usize max_poses "poses; above this many cells × headings the scan skips the beams",
});

section_fields!(apply_discount, dump_discount, DISCOUNT_KEYS, WallDiscount {
    f32 min_reliability "reliability; of a short wall segment seen once (1 with max = 1: the paper's update)",
    f32 max_reliability "reliability; of a long wall seen in many scans (a cell it does not explain keeps 1 − this)",
    f64 full_length_m "m; a segment this long counts as fully long",
    u32 full_observations "scans; a wall seen in this many scans counts as fully confirmed",
});

fn check_discount(s: &Section<'_>, d: &WallDiscount) -> Result<(), ConfigError> {
    d.validate()
        .map_err(|(key, reason)| s.invalid(key, reason.to_string()))
}

fn check_beams(s: &Section<'_>, b: &BeamConfig) -> Result<(), ConfigError> {
    s.check(
        b.beams <= 1081,
        "beams",
        "must be at most 1081 (a scan's beams)",
    )?;
    s.check(
        b.fall_m > 0.0 && b.fall_m <= 2.0,
        "fall_m",
        "must be in (0, 2] metres",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.crossing_reliability),
        "crossing_reliability",
        "must be in [0, 1]",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.endpoint_reliability),
        "endpoint_reliability",
        "must be in [0, 1]",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.reliability),
        "reliability",
        "must be in [0, 1]",
    )?;
    s.check(
        b.independent_beams > 0.0 && b.independent_beams <= 1081.0,
        "independent_beams",
        "must be in (0, 1081]",
    )?;
    s.check(b.min_travel_m >= 0.0, "min_travel_m", "must be >= 0")?;
    s.check(
        b.min_turn_rad >= 0.0,
        "min_turn_deg",
        "must be >= 0 degrees",
    )?;
    s.check(
        b.full_share > 0.0 && b.full_share <= 1.0,
        "full_share",
        "must be in (0, 1]",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.min_height),
        "min_height",
        "must be in [0, 1]",
    )?;
    s.check(
        b.extra_half_span_rad >= 0.0,
        "extra_half_span_deg",
        "must be >= 0 degrees",
    )?;
    s.check(
        b.max_half_span_rad > 0.0 && b.max_half_span_rad <= 180f64.to_radians(),
        "max_half_span_deg",
        "must be in (0, 180] degrees",
    )?;
    s.check(
        b.heading_step_rad > 0.0 && b.heading_step_rad <= 180f64.to_radians(),
        "heading_step_deg",
        "must be in (0, 180] degrees",
    )?;
    s.check(
        b.max_poses <= 10_000_000,
        "max_poses",
        "must be at most 10 000 000",
    )
}

/// The angle keys of `[lps]` in degrees, before the core checks the rest in its units.
fn check_lps(s: &Section<'_>, l: &LpsConfig) -> Result<(), ConfigError> {
    s.check(
        l.growth_per_rad_per_m >= 0.0,
        "growth_per_deg_per_m",
        "must be >= 0",
    )?;
    s.check(
        l.phi_growth_per_rad >= 0.0,
        "phi_growth_deg_per_deg",
        "must be >= 0",
    )?;
    s.check_deg_range(l.clean_max_angle_rad, 0.0, 180.0, "clean_max_angle_deg")
}

const MOTIONS: [(&str, MotionModel); 2] = [
    ("per_cell", MotionModel::PerCell),
    ("global_shift", MotionModel::GlobalShift),
];

/// Keys of earlier versions, refused with what replaced them.
const REMOVED_GRID_KEYS: [(&str, &str); 3] = [
    (
        "envelope",
        "the product is always kept as the faithful outer envelope (the tight envelope lost \
         its comparison; docs/decisions.md)",
    ),
    (
        "normalisation",
        "normalisation is always additive (the divide variant lost its comparison; \
         docs/decisions.md)",
    ),
    (
        "rho_phi_coupling",
        "the band lies at ρ from the wall ([PAPER]); the coupling made the belief \
         overconfident (docs/decisions.md)",
    ),
];

fn apply_grid(s: &mut Section<'_>, g: &mut GridConfig) -> Result<(), ConfigError> {
    for (k, why) in REMOVED_GRID_KEYS {
        s.removed(k, why)?;
    }
    apply_grid_build(s, &mut g.build)?;
    apply_grid_top(s, g)?;
    apply_grid_predict(s, &mut g.predict)?;
    apply_grid_observe(s, &mut g.observe)?;
    apply_grid_estimate(s, &mut g.estimate)?;
    for (v, k) in [
        (g.predict.step_rotation_rad, "step_rotation_deg"),
        (g.predict.blur_per_rad, "blur_per_deg"),
        (
            g.predict.heading_growth_per_rad,
            "heading_growth_deg_per_deg",
        ),
        (g.predict.heading_growth_per_m, "heading_growth_deg_per_m"),
        (g.predict.push_max_core_rad, "push_max_core_deg"),
    ] {
        s.check(v >= 0.0, k, "must be >= 0")?;
    }
    s.check(g.build.cell_size_m > 0.0, "cell_size_m", "must be > 0")?;
    s.check(
        g.observe.rho_width_scale > 0.0,
        "rho_width_scale",
        "must be > 0",
    )?;
    s.check(
        g.predict.blur_decay_m > 0.0,
        "blur_decay_m",
        "must be > 0 metres (1e9: the full-strength plateau)",
    )?;
    s.check(
        (0.0..=1.0).contains(&g.observe.along_min_fraction),
        "along_min_fraction",
        "must be in [0, 1]",
    )?;
    s.check(
        g.estimate.box_margin_cells >= 0.0,
        "box_margin_cells",
        "must be >= 0",
    )?;
    s.check(
        (0.0..=1.0).contains(&g.build.coplanar_occluder_m),
        "coplanar_occluder_m",
        "must be in [0, 1] metres",
    )?;
    s.check(
        (0.0..=1.0).contains(&g.observe.min_consistency),
        "min_consistency",
        "must be in [0, 1]",
    )?;
    if let Some(v) = s.choice("motion", &MOTIONS)? {
        g.predict.motion = v;
    }
    Ok(())
}

fn obs_heading(s: &mut Section<'_>, o: &mut ObsHeading) -> Result<(), ConfigError> {
    const WHY: &str = "the observation's heading comes from the segment's φ trapezoid widened \
                       by core_extra_deg / support_extra_deg ([TCS]'s fixed widths lost their \
                       comparison; docs/decisions.md)";
    for k in ["mode", "core_rad", "support_rad"] {
        s.removed(k, WHY)?;
    }
    s.renamed("core_extra_rad", "core_extra_deg", Unit::Deg)?;
    s.renamed("support_extra_rad", "support_extra_deg", Unit::Deg)?;
    if let Some(v) = s.deg("core_extra_deg")? {
        o.core_extra_rad = v;
    }
    if let Some(v) = s.deg("support_extra_deg")? {
        o.support_extra_rad = v;
    }
    s.check(
        o.core_extra_rad >= 0.0,
        "core_extra_deg",
        "must be >= 0 degrees",
    )?;
    s.check(
        o.support_extra_rad >= 0.0,
        "support_extra_deg",
        "must be >= 0 degrees",
    )
}

fn name_of<T: PartialEq + Copy>(choices: &[(&'static str, T)], v: T) -> &'static str {
    choices
        .iter()
        .find(|(_, t)| *t == v)
        .map_or("?", |(n, _)| n)
}

fn dump_grid(g: &GridConfig, out: &mut String) {
    dump_grid_build(&g.build, out);
    dump_grid_top(g, out);
    dump_grid_predict(&g.predict, out);
    dump_grid_observe(&g.observe, out);
    dump_grid_estimate(&g.estimate, out);
    dump_key(
        out,
        "motion",
        &format!("{:?}", name_of(&MOTIONS, g.predict.motion)),
        "per_cell (each cell moves along its own heading) or global_shift (the paper's)",
    );
    out.push_str(
        "\n[grid.obs_heading]                   # heading of an observation's candidates\n",
    );
    dump_key(
        out,
        "core_extra_deg",
        &Unit::Deg.show(g.obs_heading.core_extra_rad),
        "degrees; added to the segment's φ core",
    );
    dump_key(
        out,
        "support_extra_deg",
        &Unit::Deg.show(g.obs_heading.support_extra_rad),
        "degrees; added to the segment's φ support",
    );
    out.push_str(
        "\n[grid.discount]                      # wall observations discounted by their reliability\n",
    );
    dump_discount(&g.discount, out);
    out.push_str(
        "\n[grid.window]                        # cost in proportion to the belief's extent\n",
    );
    dump_window(&g.window, out);
    out.push_str("\n[grid.beams]                         # the scan's endpoints and free space against the map\n");
    dump_beams(&g.beams, out);
}

/// The algorithm's sections at the core's defaults (`--print-config`), each key with its unit
/// and meaning.
pub fn dump_sections(out: &mut String) {
    let defaults = LocalizerConfig::new(fuzzyloc_core::Pose2::IDENTITY);
    out.push_str("\n[extractor]                          # scan → line segments (IEPF, orthogonal fit, fuzzy ρ)\n");
    dump_extractor(&defaults.extractor, out);
    out.push_str("\n[lps]                                # the local perceptual state: segments fused over time\n");
    dump_lps(&defaults.lps, out);
    out.push_str(
        "\n[registration]                       # the odometry increment corrected by the scan\n",
    );
    dump_registration(&defaults.registration, out);
    out.push_str("\n[grid]                               # the possibility grid: predict, observe, update, estimate\n");
    dump_grid(&defaults.grid, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A core check that surfaces names the user's key, not the core's field.
    #[test]
    fn core_checks_name_the_users_key() {
        assert_eq!(
            user_key(LPS_KEYS, "clean_max_angle_rad"),
            "clean_max_angle_deg"
        );
        assert_eq!(user_key(LPS_KEYS, "capacity"), "capacity");
        assert_eq!(user_key(GRID_PREDICT_KEYS, "blur_per_rad"), "blur_per_deg");
        assert_eq!(user_key(BEAM_KEYS, "heading_step_rad"), "heading_step_deg");
    }

    /// Every section's keys are printed once, each under its section's header.
    #[test]
    fn every_section_key_is_printed_once() {
        let mut out = String::new();
        dump_sections(&mut out);
        let mut section = "";
        let mut printed = Vec::new();
        for line in out.lines() {
            if let Some(rest) = line.strip_prefix('[') {
                section = rest.split(']').next().unwrap();
            } else if let Some((key, _)) = line.split_once(" = ") {
                printed.push(format!("{section}.{key}"));
            }
        }
        let mut expected = Vec::new();
        for (section, keys) in [
            ("extractor", EXTRACTOR_KEYS),
            ("lps", LPS_KEYS),
            ("registration", REGISTRATION_KEYS),
            ("grid.discount", DISCOUNT_KEYS),
            ("grid.window", WINDOW_KEYS),
            ("grid.beams", BEAM_KEYS),
        ] {
            expected.extend(keys.iter().map(|(_, k)| format!("{section}.{k}")));
        }
        for keys in GRID_KEYS {
            expected.extend(keys.iter().map(|(_, k)| format!("grid.{k}")));
        }
        expected.push("grid.motion".into());
        expected.push("grid.obs_heading.core_extra_deg".into());
        expected.push("grid.obs_heading.support_extra_deg".into());
        printed.sort();
        expected.sort();
        assert_eq!(printed, expected);
    }
}
