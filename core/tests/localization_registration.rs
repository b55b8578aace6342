//! The odometry increment corrected by the scan, end to end through `Localizer`: on the office
//! drive with a skid-steer's over-reported rotation (6 %), the corrected increments' rotation
//! error is a fraction of the received ones', and with `[registration] enabled = false` nothing
//! is corrected (the paper's dead reckoning).

#[path = "localization_sim.rs"]
mod sim;

use fuzzyloc_core::geometry::{angle_diff, Pose2};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::registration::Verdict;
use fuzzyloc_core::{Localizer, LocalizerConfig};
use sim::*;

/// Per scan: the true increment since the last scan, the received one and the corrected one;
/// and the localizer's count of corrected scans.
fn increments(cfg: LocalizerConfig) -> (Vec<[Displacement; 3]>, u64) {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut loc = Localizer::new(map.clone(), cfg).unwrap();
    let truth = trajectory(
        Pose2::new(1.2, 6.2, 0.0),
        &[(4.75, 6.2), (4.75, 4.4), (8.0, 4.4), (8.0, 6.2)],
        0.4,
        0.8,
    );
    let mut odo = Odometer::new(5);
    let mut laser = Laser::new(6);
    let mut out = Vec::new();
    let mut last_scan_pose: Option<Pose2> = None;
    for k in 1..truth.len() {
        loc.handle_odometry(odo.measure(&truth[k - 1], &truth[k]))
            .unwrap();
        if k % SCAN_EVERY == 0 {
            let s = loc.handle_scan(&laser.scan(&map, &truth[k], k as u64));
            if let Some(p) = last_scan_pose {
                let corrected = match s.registration.correction {
                    Some(c) => s.odometry.then(&c),
                    None => s.odometry,
                };
                out.push([Displacement::between(&p, &truth[k]), s.odometry, corrected]);
            }
            assert_eq!(
                s.registration.correction.is_some(),
                s.registration.verdict != Verdict::NoEvidence
            );
            last_scan_pose = Some(truth[k]);
        }
    }
    (out, loc.stats().odometry_corrected)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn the_scan_corrects_an_over_reported_rotation() {
    let (inc, corrected) = increments(LocalizerConfig::new(mount()));
    let rot_err_deg = |j: usize| {
        median(
            inc.iter()
                .filter(|i| i[0].dtheta_rad.abs() > 0.05) // the turns
                .map(|i| {
                    angle_diff(i[j].dtheta_rad, i[0].dtheta_rad)
                        .abs()
                        .to_degrees()
                })
                .collect(),
        )
    };
    let (received, fixed) = (rot_err_deg(1), rot_err_deg(2));
    println!("turns: rotation error median {received:.3}° received, {fixed:.3}° corrected; {corrected} of {} scans corrected", inc.len());
    assert!(
        received > 0.5,
        "the odometry over-reports turns: {received}°"
    );
    assert!(fixed < 0.5 * received, "turns: {received}° → {fixed}°");
    // Most scans see enough walls for a correction.
    assert!(
        corrected as usize > inc.len() / 2,
        "{corrected} of {}",
        inc.len()
    );
}

#[test]
fn disabled_registration_is_dead_reckoning() {
    let mut cfg = LocalizerConfig::new(mount());
    cfg.registration.enabled = false;
    let (inc, corrected) = increments(cfg);
    assert_eq!(corrected, 0);
    assert!(inc.iter().all(|i| i[1] == i[2]));
}
