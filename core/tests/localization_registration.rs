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

/// What one drive gave: per scan the true increment since the last scan, the received one and
/// the corrected one; the localizer's count of corrected scans; and every carried LPS wall's
/// angle to the map's nearest wall direction after each scan (degrees, from the truth).
struct Drive {
    increments: Vec<[Displacement; 3]>,
    corrected: u64,
    lps_angle_err_deg: Vec<f64>,
    /// The estimate's heading error after each scan (degrees).
    heading_err_deg: Vec<f64>,
}

fn increments(cfg: LocalizerConfig) -> (Vec<[Displacement; 3]>, u64) {
    let d = drive_office(cfg);
    (d.increments, d.corrected)
}

fn drive_office(cfg: LocalizerConfig) -> Drive {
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
    let mut lps_angle_err_deg = Vec::new();
    let mut heading_err_deg = Vec::new();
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
                // The grid and the LPS moved by exactly this (the wiring under test).
                assert_eq!(s.applied_increment, corrected);
                out.push([Displacement::between(&p, &truth[k]), s.odometry, corrected]);
            }
            assert_eq!(
                s.registration.correction.is_some(),
                s.registration.verdict != Verdict::NoEvidence
            );
            // The office's walls are axis-aligned: a carried wall's world direction (from the
            // true pose) is off by its angle to the nearest multiple of 90°.
            // Clutter (tables, bins) is not axis-aligned: segments more than 10° off are not
            // walls.
            lps_angle_err_deg.extend(
                loc.lps()
                    .iter()
                    .filter(|w| w.length_m() >= 1.0)
                    .map(|w| {
                        let world = w.phi_rad + truth[k].heading_rad;
                        let q = std::f64::consts::FRAC_PI_2;
                        (world - (world / q).round() * q).abs().to_degrees()
                    })
                    .filter(|e| *e < 10.0),
            );
            heading_err_deg.push(errors(&loc.estimate().pose, &truth[k]).1.to_degrees());
            last_scan_pose = Some(truth[k]);
        }
    }
    Drive {
        increments: out,
        corrected: loc.stats().odometry_corrected,
        lps_angle_err_deg,
        heading_err_deg,
    }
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

/// Wired in: the correction reaches the LPS, so its walls keep the building's directions where
/// dead reckoning lets a 6 % rotation error turn them, and it reaches the grid's motion, so the
/// estimate's typical heading error is lower too. (Its tail is not: on this drive the heading
/// p95 after convergence is about 1.4° with dead reckoning and 1.9° corrected, docs/decisions.md
/// "Odometry corrected by the scan".)
#[test]
fn the_correction_reaches_the_lps_and_the_grid() {
    let quantile = |v: &[f64], q: f64| {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[((v.len() - 1) as f64 * q) as usize]
    };
    let on = drive_office(LocalizerConfig::new(mount()));
    let mut cfg = LocalizerConfig::new(mount());
    cfg.registration.enabled = false;
    let off = drive_office(cfg);
    let lps = |d: &Drive| quantile(&d.lps_angle_err_deg, 0.95);
    // After global localization (the first 20 scans).
    let heading = |d: &Drive| quantile(&d.heading_err_deg[20..], 0.5);
    println!(
        "dead reckoning → corrected: LPS wall direction p95 {:.2}° → {:.2}°, estimate heading \
         median {:.2}° → {:.2}°",
        lps(&off),
        lps(&on),
        heading(&off),
        heading(&on)
    );
    assert!(lps(&on) < 0.6 * lps(&off));
    assert!(heading(&on) < 0.9 * heading(&off));
}
