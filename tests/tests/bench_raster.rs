//! The office-raster scenario (hw/scenarios/office-raster.toml): its world is drawn from an
//! occupancy raster and its localizer map is the walls imported from that raster. Checks that
//! the emulator and the bench read it, and that its two generated map files are what
//! `fuzzyloc map export office` + `fuzzyloc map import --world-out` give today.

use std::path::Path;

use fuzzyloc_core::map::{builtin, Map, Wall};
use fuzzyloc_e2e::bench::scenarios::BenchScenario;
use fuzzyloc_sim::Scenario;

fn scenario_dir() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../hw/scenarios"))
}

fn read_map(name: &str) -> Map {
    let p = scenario_dir().join(name);
    Map::from_toml_str(&std::fs::read_to_string(&p).unwrap(), name).unwrap()
}

fn same_walls(a: &[Wall], b: &[Wall], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: wall count");
    for (x, y) in a.iter().zip(b) {
        // The files hold 4 decimals.
        let d = (x.a - y.a).norm().max((x.b - y.b).norm());
        assert!(d < 1e-4, "{what}: {x:?} vs {y:?}");
    }
}

#[test]
fn the_scenario_is_valid_and_gives_the_daemon_the_imported_lines() {
    let path = scenario_dir().join("office-raster.toml");
    let s = Scenario::load(&path).unwrap();
    let world = s.world().unwrap();
    s.path_is_clear(&world).unwrap();
    assert_eq!(world.map.name, "office-raster-world");
    let text = std::fs::read_to_string(&path).unwrap();
    let b = BenchScenario::parse(&text, "office-raster.toml", Some(scenario_dir())).unwrap();
    assert!(
        b.map_for_daemon.ends_with("office-raster-lines.toml"),
        "{}",
        b.map_for_daemon
    );
    assert_eq!(b.kind().as_str(), "office");
}

#[test]
fn the_generated_maps_are_what_export_and_import_give() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("office-raster.yaml");
    fuzzyloc_mapio::export(&builtin("office").unwrap(), &yaml, &Default::default()).unwrap();
    let imported = fuzzyloc_mapio::import(&yaml, &Default::default()).unwrap();
    same_walls(
        &imported.map.walls,
        &read_map("maps/office-raster-lines.toml").walls,
        "lines",
    );
    let g = &imported.grid;
    let outline: Vec<Wall> = fuzzyloc_mapio::contour::outline_walls(g)
        .iter()
        .map(|w| {
            let (a, b) = (g.to_map(w.a), g.to_map(w.b));
            Wall::new(a.x, a.y, b.x, b.y)
        })
        .collect();
    same_walls(
        &outline,
        &read_map("maps/office-raster-world.toml").walls,
        "world",
    );
}
