//! The grid's built parts as plain data (`PossibilityGrid::parts`, `Localizer::from_parts`):
//! a localizer made from the parts of another is the same localizer, bit for bit, and parts that
//! do not fit, or break an invariant of the build, are refused with a typed error (never a panic
//! or an index out of bounds).

#[path = "localization_sim.rs"]
mod sim;

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::grid::{
    BuildProgress, GridBuild, GridConfig, GridParts, PartsError, PossibilityGrid,
};
use fuzzyloc_core::localizer::LocalizerBuildError;
use fuzzyloc_core::map::{builtin, Map};
use fuzzyloc_core::{Localizer, LocalizerConfig};
use sim::*;

mod floor;
use floor::floor;

fn same_localizer_from_parts(map: Map, cfg: LocalizerConfig, truth: &[Pose2]) {
    let progress = BuildProgress::new();
    let built = Localizer::new_with_progress(map.clone(), cfg.clone(), &progress).unwrap();
    let (done, total) = progress.done_of_total();
    assert!(total > 1 && done == total, "{done} of {total}");
    assert_eq!(progress.fraction(), 1.0);
    let parts = built.grid().parts();
    assert!(!parts.table.cell.is_empty() && !parts.field_cm.is_empty());
    let again = Localizer::from_parts(map.clone(), cfg, parts.clone()).unwrap();
    assert_eq!(again.grid().parts(), parts, "the parts round-trip");
    assert_eq!(
        again.grid().wall_table().bytes(),
        built.grid().wall_table().bytes()
    );
    let a = drive(built, &map, truth);
    let b = drive(again, &map, truth);
    assert!(a.len() > 20, "{} scans", a.len());
    assert!(a.iter().any(|s| s.4), "it localizes at some point");
    assert_eq!(
        a, b,
        "the localizer from parts behaves bit for bit like the built one"
    );
}

#[test]
fn a_localizer_from_parts_is_the_built_one_bit_for_bit_on_the_office() {
    let map = builtin("office").unwrap();
    let truth = trajectory(
        Pose2::new(1.2, 6.2, 0.0),
        &[(4.75, 6.2), (4.75, 4.4), (8.0, 4.4)],
        0.4,
        0.8,
    );
    same_localizer_from_parts(map, LocalizerConfig::new(mount()), &truth);
}

#[test]
fn a_localizer_from_parts_is_the_built_one_bit_for_bit_on_a_larger_floor() {
    // 40 × 40 m (about 160 000 cells at 10 cm), global localization from ignorance.
    let map = floor(4);
    let truth = trajectory(
        Pose2::new(12.0, 12.0, 0.0),
        &[(17.5, 12.0), (17.5, 17.0), (13.0, 17.0)],
        0.5,
        0.8,
    );
    let cfg = LocalizerConfig::new(mount());
    same_localizer_from_parts(map, cfg, &truth);
}

fn office_parts() -> (Map, GridConfig, GridParts) {
    let map = builtin("office").unwrap();
    let cfg = GridConfig::default();
    let parts = PossibilityGrid::new(&map, &cfg).unwrap().parts();
    (map, cfg, parts)
}

fn refused(map: &Map, cfg: &GridConfig, parts: GridParts) -> PartsError {
    let loc_cfg = LocalizerConfig {
        grid: cfg.clone(),
        ..LocalizerConfig::new(mount())
    };
    let e = Localizer::from_parts(map.clone(), loc_cfg, parts.clone()).unwrap_err();
    assert!(
        e.to_string().starts_with("prebuilt grid parts refused: "),
        "{e}"
    );
    let LocalizerBuildError::InvalidParts(inner) = e else {
        panic!("not a parts error: {e}");
    };
    inner
}

#[test]
fn damaged_parts_are_refused_with_what_is_wrong() {
    let (map, cfg, good) = office_parts();
    let n_tiles = good.table.tile_start.len() - 1;
    let last = good.table.cell.len() - 1;
    type Damage = (&'static str, fn(&mut GridParts), &'static str);
    let damages: [Damage; 12] = [
        (
            "tile_start short",
            |p| {
                p.table.tile_start.pop();
            },
            "tile_start has",
        ),
        (
            "tile_start decreasing",
            |p| p.table.tile_start[1] = *p.table.tile_start.last().unwrap() + 1,
            "tile_start[2] decreases",
        ),
        ("first tile", |p| p.table.tile_start[0] = 1, "tile_start[0]"),
        (
            "group end short",
            |p| {
                p.table.group_end.pop();
            },
            "group_end has",
        ),
        (
            "vis short",
            |p| {
                p.table.vis.pop();
            },
            "vis has",
        ),
        (
            "unknown wall",
            |p| p.table.group_wall[0] = 10_000,
            "group_wall[0] names no observable wall",
        ),
        (
            "empty group",
            |p| p.table.group_end[1] = p.table.group_end[0],
            "group_end[1]",
        ),
        (
            "group past the records",
            |p| *p.table.group_end.last_mut().unwrap() += 1,
            "group_end",
        ),
        (
            "unused bits",
            |p| p.table.cell[0] |= 0x0400,
            "cell[0] unused bits",
        ),
        (
            "inverted extent",
            |p| p.table.vis[0] = [9, 3],
            "vis[0] the visible extent",
        ),
        (
            "field short",
            |p| {
                p.field_cm.pop();
            },
            "field has",
        ),
        ("field long", |p| p.field_cm.push(0), "field has"),
    ];
    for (what, damage, says) in damages {
        let mut p = good.clone();
        damage(&mut p);
        let e = refused(&map, &cfg, p);
        assert!(e.to_string().starts_with(says), "{what}: {e}");
    }
    // A record outside the map's cells (the office's last tile column is partly outside).
    let mut p = good.clone();
    let (w, h) = {
        let g = PossibilityGrid::new(&map, &cfg).unwrap();
        (g.width(), g.height())
    };
    assert!(w % 32 != 0 || h % 32 != 0, "the test needs a partial tile");
    for rec in p.table.cell.iter_mut() {
        *rec |= 0x3ff; // column and row 31 of their tile
    }
    let e = refused(&map, &cfg, p);
    assert!(
        e.to_string().contains("outside the map's cells") || e.to_string().contains("sorted"),
        "{e}"
    );
    // Records out of their distance order.
    let mut p = good.clone();
    let g0 = p.table.group_end[0] as usize;
    assert!(g0 >= 2);
    p.table.cell.swap(0, g0 - 1);
    p.table.vis.swap(0, g0 - 1);
    let e = refused(&map, &cfg, p);
    assert!(e.to_string().contains("sorted by distance"), "{e}");
    // Parts of another map or another cell size do not fit.
    let e = refused(&builtin("basement").unwrap(), &cfg, good.clone());
    assert!(
        matches!(
            e,
            PartsError::Length {
                what: "tile_start",
                ..
            }
        ),
        "{e}"
    );
    let mut coarse = cfg.clone();
    coarse.build.cell_size_m = 0.2;
    let e = refused(&map, &coarse, good.clone());
    assert!(matches!(e, PartsError::Length { .. }), "{e}");
    // Garbage of the right lengths everywhere: refused, never a panic.
    let mut p = good;
    for (k, v) in p.table.cell.iter_mut().enumerate() {
        *v = (k as u16).wrapping_mul(40_503);
    }
    let _ = refused(&map, &cfg, p);
    assert!(n_tiles > 1 && last > 0);
}

#[test]
fn the_inputs_change_with_everything_the_parts_depend_on_and_only_that() {
    let map = builtin("office").unwrap();
    let cfg = GridConfig::default();
    let base = GridParts::inputs(&map, &cfg);
    // What does not shape the table or the field leaves the inputs alone.
    let mut same = cfg.clone();
    same.threads = 3;
    same.predict.blur_decay_m = 5.0;
    same.build.max_cells = 123_456;
    assert_eq!(GridParts::inputs(&map, &same), base);
    let mut renamed = map.clone();
    renamed.name = "other".into();
    renamed.uncertainty_m = 0.2;
    assert_eq!(GridParts::inputs(&renamed, &cfg), base);
    // What does changes them.
    let changed = [
        GridConfig {
            build: GridBuild {
                cell_size_m: 0.05,
                ..cfg.build.clone()
            },
            ..cfg.clone()
        },
        GridConfig {
            build: GridBuild {
                border_m: 0.5,
                ..cfg.build.clone()
            },
            ..cfg.clone()
        },
        GridConfig {
            build: GridBuild {
                min_wall_length_m: 2.0,
                ..cfg.build.clone()
            },
            ..cfg.clone()
        },
        GridConfig {
            build: GridBuild {
                max_range_m: 10.0,
                ..cfg.build.clone()
            },
            ..cfg.clone()
        },
        GridConfig {
            build: GridBuild {
                coplanar_occluder_m: 0.0,
                ..cfg.build.clone()
            },
            ..cfg.clone()
        },
    ];
    for c in &changed {
        assert_ne!(GridParts::inputs(&map, c), base, "{c:?}");
    }
    let mut moved = map.clone();
    moved.walls[3].b.x += 1e-9;
    assert_ne!(GridParts::inputs(&moved, &cfg), base);
    let mut fewer = map;
    fewer.walls.pop();
    assert_ne!(GridParts::inputs(&fewer, &cfg), base);
}

/// FNV-1a, 64 bits.
fn fnv1a(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[test]
fn the_parts_version_pins_the_build() {
    // A cache keeps parts across builds of the program. If this fails, the table's or the
    // field's build changed what it makes: bump `PARTS_VERSION` (so that kept parts are
    // rebuilt) and put the new digest here.
    let (_, _, p) = office_parts();
    let t = &p.table;
    let digest = fnv1a(
        t.tile_start
            .iter()
            .chain(&t.group_wall)
            .chain(&t.group_end)
            .flat_map(|v| v.to_le_bytes())
            .chain(t.cell.iter().flat_map(|v| v.to_le_bytes()))
            .chain(t.vis.iter().flatten().flat_map(|v| v.to_le_bytes()))
            .chain(p.field_cm.iter().copied()),
    );
    assert_eq!(
        (fuzzyloc_core::grid::PARTS_VERSION, digest),
        (1, 9_247_396_551_480_841_650),
        "the build's output changed: bump PARTS_VERSION and update the digest"
    );
}
