//! A pose given from outside (set-pose, state file) is a prior, not a
//! measurement: it is not reported localized until `prior_confirm_scans` consecutive scans
//! applied consistent observations.

#[path = "localization_sim.rs"]
mod sim;

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::{Localizer, LocalizerConfig};
use sim::*;

/// Scans of a still robot at `truth` after a set-pose at `prior`: (localized, error m) per scan.
fn run(prior: Pose2, truth: Pose2, sigma_xy_m: f64, n: usize) -> Vec<(bool, f64, u32, u32)> {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut loc = Localizer::new(map.clone(), LocalizerConfig::new(mount())).unwrap();
    loc.set_pose(prior, sigma_xy_m, 10f64.to_radians()).unwrap();
    let mut laser = Laser::new(3);
    (0..n)
        .map(|k| {
            let s = loc.handle_scan(&laser.scan(&map, &truth, k as u64 * 200_000_000));
            let e = loc.estimate();
            (
                e.localized,
                errors(&e.pose, &truth).0,
                s.n_segments_observed,
                s.n_segments_rejected,
            )
        })
        .collect()
}

/// The operator's case: `set-pose 4 4 0` with the robot at (7.95, 4.05). Trusted at once, the
/// pose would be reported localized at 4.3 m error on every one of 40 scans. It is never
/// localized away from the truth; the contradicted prior is dropped after 5 scans and the
/// belief relocalizes globally.
#[test]
fn a_wrong_set_pose_is_never_reported_localized_and_is_dropped() {
    let truth = Pose2::new(7.95, 4.05, 0.0);
    for sigma_xy_m in [0.5, 1.0] {
        let r = run(Pose2::new(4.0, 4.0, 0.0), truth, sigma_xy_m, 40);
        let wrong_localized = r.iter().filter(|(l, e, ..)| *l && *e > 1.0).count();
        assert_eq!(wrong_localized, 0, "σ {sigma_xy_m}: {r:?}");
        let back = r.iter().position(|(l, e, ..)| *l && *e < 0.5);
        // Measured: localized near the truth again at scan 7 (index 6), 1.2 s at 5 Hz.
        assert!(back.is_some_and(|k| k <= 10), "σ {sigma_xy_m}: {r:?}");
    }
}

/// A right prior is confirmed: localized once 5 consecutive scans applied consistent
/// observations, not before.
#[test]
fn a_right_set_pose_is_localized_after_five_confirming_scans() {
    let truth = Pose2::new(7.95, 4.05, 0.0);
    let r = run(truth, truth, 0.5, 12);
    let first = r.iter().position(|(l, ..)| *l).expect("localized");
    // The scans up to the first localized one end with 5 confirming ones in a row.
    let confirming = |&(_, _, o, j): &(bool, f64, u32, u32)| o >= 2 && o > j;
    assert!(first >= 4, "localized before 5 scans: {r:?}");
    assert!(r[first - 4..=first].iter().all(confirming), "{r:?}");
    assert!(r[first..].iter().all(|(l, e, ..)| *l && *e < 0.5), "{r:?}");
}

/// With the rule off (`prior_confirm_scans = 0`) a prior is trusted at once, as before.
#[test]
fn the_rule_can_be_turned_off() {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut cfg = LocalizerConfig::new(mount());
    cfg.prior_confirm_scans = 0;
    let mut loc = Localizer::new(map, cfg).unwrap();
    loc.set_pose(Pose2::new(7.95, 4.05, 0.0), 0.5, 0.2).unwrap();
    assert!(!loc.prior_pending());
}
