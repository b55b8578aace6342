//! No map, however extreme or degenerate its numbers, may
//! reach a panic. Every map goes through the loader, then `Localizer::new`, then one scan; each
//! step either succeeds or refuses with an error that names the reason.

use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::localizer::LocalizerBuildError;
use fuzzyloc_core::map::{Wall, MAX_COORDINATE_M};
use fuzzyloc_core::{Localizer, LocalizerConfig, Map, Scan};
use proptest::prelude::*;

/// Coordinates that stress the arithmetic: ordinary, large, at the limit, past it, tiny.
fn coordinate() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -20.0..20.0f64,
        1 => Just(0.0),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
        1 => Just(1e-300),
        1 => Just(MAX_COORDINATE_M),
        1 => Just(-MAX_COORDINATE_M),
        1 => Just(MAX_COORDINATE_M * (1.0 + 1e-12)),
        1 => Just(1e15),
        1 => -1e7..1e7f64,
    ]
}

/// A wall, sometimes degenerate (a micrometre long, or nearly so).
fn wall() -> impl Strategy<Value = [f64; 4]> {
    prop_oneof![
        4 => [coordinate(), coordinate(), coordinate(), coordinate()],
        1 => (coordinate(), coordinate()).prop_map(|(x, y)| [x, y, x + 1.1e-6, y]),
        1 => (coordinate(), coordinate()).prop_map(|(x, y)| [x, y, x, y]),
    ]
}

/// A scan of a 4 × 3 m room seen from its centre: gives the grid something to observe.
fn room_scan() -> Scan {
    let room = Map::new(
        "room",
        vec![
            Wall::new(0.0, 0.0, 4.0, 0.0),
            Wall::new(4.0, 0.0, 4.0, 3.0),
            Wall::new(4.0, 3.0, 0.0, 3.0),
            Wall::new(0.0, 3.0, 0.0, 0.0),
        ],
    );
    let o = Point2::new(2.0, 1.5);
    let n = 361;
    let start = -std::f64::consts::FRAC_PI_2;
    let inc = std::f64::consts::PI / (n - 1) as f64;
    let ranges = (0..n)
        .map(|i| {
            room.cast_ray(o, start + i as f64 * inc, 8.0, false)
                .map_or(f32::INFINITY, |r| r as f32)
        })
        .collect();
    Scan::from_ranges(1, start, inc, 8.0, ranges)
}

fn toml_text(walls: &[[f64; 4]], uncertainty_m: f64) -> String {
    // `{:?}` writes every f64 so that it parses back to the same value (1e300, not 1000…0).
    let mut s = format!("uncertainty_m = {uncertainty_m:?}\nwalls = [\n");
    for w in walls {
        s.push_str(&format!(
            "  [{:?}, {:?}, {:?}, {:?}],\n",
            w[0], w[1], w[2], w[3]
        ));
    }
    s.push_str("]\n");
    s
}

/// Builds a localizer for `map` and feeds it one scan; on success the estimate is finite.
fn build_and_scan(map: Map) -> Result<(), LocalizerBuildError> {
    let mut cfg = LocalizerConfig::new(Pose2::new(0.0, 0.0, 0.0));
    // Small grids keep the test fast; the cap is what the arithmetic must respect.
    cfg.grid.build.max_cells = 200_000;
    let mut loc = Localizer::new(map, cfg)?;
    let summary = loc.handle_scan(&room_scan());
    assert_eq!(loc.stats().scans, 1);
    assert!(summary.n_segments_extracted > 0, "the room scan has walls");
    let e = loc.estimate();
    assert!(
        (0.0..=1.0).contains(&e.reliability),
        "reliability {}",
        e.reliability
    );
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn extreme_maps_load_or_refuse_and_never_panic(
        walls in proptest::collection::vec(wall(), 1..5),
        uncertainty_m in prop_oneof![Just(0.0), 0.0..1.0f64],
    ) {
        let within = |v: f64| v.abs() <= MAX_COORDINATE_M;
        let all_within = walls.iter().all(|w| w.iter().all(|&v| within(v)));
        let degenerate = walls
            .iter()
            .any(|w| Wall::new(w[0], w[1], w[2], w[3]).length_m() < 1e-6);
        match Map::from_toml_str(&toml_text(&walls, uncertainty_m), "prop.toml") {
            Ok(map) => {
                prop_assert!(all_within, "a coordinate beyond ±10 km was accepted");
                prop_assert!(!degenerate, "a zero-length wall was accepted");
                match build_and_scan(map) {
                    Ok(()) => {}
                    Err(LocalizerBuildError::TooManyCells { n_cells, max_cells }) => {
                        prop_assert!(n_cells > max_cells)
                    }
                    Err(e) => prop_assert!(false, "unexpected refusal: {e}"),
                }
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(e.entry.is_some(), "{msg}");
                prop_assert!(
                    msg.contains("zero-length") || msg.contains("±10000 m"),
                    "{msg}"
                );
            }
        }
        // Maps built in code skip the loader: `Localizer::new` must refuse them itself.
        let map = Map::new("code", walls.iter().map(|w| Wall::new(w[0], w[1], w[2], w[3])).collect());
        match build_and_scan(map) {
            Ok(()) => prop_assert!(all_within && !degenerate),
            Err(LocalizerBuildError::InvalidMap { entry, reason }) => {
                prop_assert!(entry.starts_with("walls["), "{entry}: {reason}");
                prop_assert!(!all_within || degenerate, "{entry}: {reason}")
            }
            Err(LocalizerBuildError::TooManyCells { n_cells, max_cells }) => {
                prop_assert!(n_cells > max_cells)
            }
            Err(e) => prop_assert!(false, "unexpected refusal: {e}"),
        }
    }
}

/// Two maps with coordinates of 1e300 m, which parse as TOML and would make the first scan
/// panic: refused at load, naming the wall.
#[test]
fn maps_with_extreme_walls_are_refused_at_load_naming_the_wall() {
    for (text, entry) in [
        ("walls = [[0,0,10,0],[0,0,1e300,5]]", "walls[1]"),
        ("walls = [[-1e300,-1e300,1e300,1e300]]", "walls[0]"),
    ] {
        let e = Map::from_toml_str(text, "m.toml").unwrap_err();
        assert_eq!(e.entry.as_deref(), Some(entry), "{e}");
        assert!(e.reason.contains("±10000 m"), "{e}");
        // No 300-digit number in the message.
        assert!(e.to_string().len() < 200, "{e}");
    }
}

/// Within the limit, a 20 km × 20 km map is too many cells, refused by count, not by panic.
#[test]
fn a_map_at_the_limit_is_refused_by_cell_count() {
    let m = MAX_COORDINATE_M;
    let map = Map::new("big", vec![Wall::new(-m, -m, m, m)]);
    let e = Localizer::new(map, LocalizerConfig::new(Pose2::new(0.0, 0.0, 0.0))).unwrap_err();
    assert!(
        matches!(e, LocalizerBuildError::TooManyCells { n_cells, max_cells } if n_cells > max_cells),
        "{e}"
    );
}

/// Refusals do not print 300-digit numbers.
#[test]
fn refusals_print_short_numbers() {
    use fuzzyloc_core::localizer::{OdometryRejected, SetPoseError};
    let e = SetPoseError::OutsideMap {
        x_m: 1e300,
        y_m: 2.0,
    };
    assert_eq!(e.to_string(), "pose (1.000e300, 2.00) is outside the map");
    let e = OdometryRejected::TooLarge {
        translation_m: 1e300,
        rotation_rad: 0.5,
    };
    assert_eq!(
        e.to_string(),
        "odometry jump too large: 1.000e300 m, 0.50 rad"
    );
}
