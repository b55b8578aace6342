//! The grid's data-parallel passes give the same result, bit for bit, for any thread count:
//! the same estimates and the same belief on every scan of a global localization (the office
//! at 5 cm, large enough that every pass runs on the pool).

#[path = "localization_sim.rs"]
mod sim;

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::{Localizer, LocalizerConfig};
use sim::*;

/// Per scan: the estimate's pose, width, reliability and flags, and a digest of the belief.
fn run(threads: usize) -> Trace {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut cfg = LocalizerConfig::new(mount());
    cfg.grid.build.cell_size_m = 0.05;
    cfg.grid.threads = threads;
    let loc = Localizer::new(map.clone(), cfg).unwrap();
    let cells = loc.grid().width() * loc.grid().height();
    assert!(
        cells > 40_000,
        "{cells} cells: the passes would not use the pool"
    );
    let truth = trajectory(
        Pose2::new(1.2, 6.2, 0.0),
        &[(4.75, 6.2), (4.75, 4.4), (8.0, 4.4)],
        0.4,
        0.8,
    );
    drive(loc, &map, &truth)
}

#[test]
fn one_two_and_eight_threads_give_the_same_bits() {
    let one = run(1);
    assert!(one.len() > 100);
    // It localizes (the comparison is not between three empty runs).
    assert!(
        one.iter().rev().take(20).all(|s| s.4),
        "not localized at the end"
    );
    for threads in [2, 8] {
        let other = run(threads);
        assert_eq!(one.len(), other.len());
        for (k, (a, b)) in one.iter().zip(&other).enumerate() {
            assert_eq!(a, b, "scan {k}: 1 thread vs {threads}");
        }
    }
}
