//! Every scenario file shipped in hw/scenarios/ parses, builds its world, keeps its path out of
//! clutter, and runs offline (a few seconds in virtual time) with scans of the right size.

use fuzzyloc_sim::export::{simulate_run, RunSampling};
use fuzzyloc_sim::scenario::Scenario;
use fuzzyloc_sim::Simulation;

#[test]
fn shipped_scenarios_are_valid_and_run() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        n += 1;
        let s = Scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let world = s
            .world()
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        s.path_is_clear(&world)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let variant = s.laser.variant().unwrap();
        let mut sim = Simulation::new(world, s.sim_config());
        let sampling = RunSampling {
            variant,
            unit: s.laser.units,
            measuring_mode: s.laser.measuring_mode,
            baud: 500_000,
            duration_s: 3.0,
        };
        let run = simulate_run(&mut sim, sampling);
        assert!(run.len() > 30, "{}: {} scans", path.display(), run.len());
        assert!(run
            .iter()
            .all(|r| r.scan.values.len() == variant.n_values()));
        // The laser sees walls: most beams have a return in an indoor map.
        let returns = run[0].scan.values.iter().filter(|&&v| v < 8183).count();
        assert!(
            returns * 2 > variant.n_values(),
            "{}: {returns} returns",
            path.display()
        );
    }
    assert!(n >= 1, "no scenario files in {}", dir.display());
}
