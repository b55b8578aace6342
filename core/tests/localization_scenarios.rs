//! Scenarios beyond the office: a corridor (several modes, resolved by travel), a symmetric
//! room (two modes, not localized), the active window against the full grid, determinism,
//! bad input, and a kidnapped robot.

#[path = "localization_sim.rs"]
mod sim;

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::map::Wall;
use fuzzyloc_core::{Displacement, Estimate, Localizer, LocalizerConfig, Map, Scan};
use sim::*;

fn drive(
    loc: &mut Localizer,
    truth: &[Pose2],
    seed: u64,
    mut each: impl FnMut(usize, &Pose2, &Localizer),
) {
    let map = loc.map().clone();
    let mut odo = Odometer::new(seed);
    let mut laser = Laser::new(seed + 1);
    let mut n = 0;
    for k in 0..truth.len() {
        if k > 0 {
            loc.handle_odometry(odo.measure(&truth[k - 1], &truth[k]))
                .unwrap();
        }
        if k % SCAN_EVERY == 0 {
            loc.handle_scan(&laser.scan(&map, &truth[k], k as u64 * 20_000_000));
            n += 1;
            each(n, &truth[k], loc);
        }
    }
}

/// A 20 m × 2 m corridor with one side room (door at x 9–10 on the left); the far end is
/// beyond the 8 m laser range at the start.
fn corridor() -> Map {
    Map::new(
        "corridor",
        vec![
            Wall::new(0.0, 0.0, 20.0, 0.0),
            Wall::new(20.0, 0.0, 20.0, 2.0),
            Wall::new(20.0, 2.0, 10.0, 2.0),
            Wall::new(9.0, 2.0, 0.0, 2.0),
            Wall::new(0.0, 2.0, 0.0, 0.0),
            Wall::new(9.0, 2.0, 9.0, 5.0),
            Wall::new(9.0, 5.0, 12.0, 5.0),
            Wall::new(12.0, 5.0, 12.0, 2.0),
        ],
    )
}

#[test]
fn corridor_several_modes_first_then_resolved_by_travel() {
    let map = corridor();
    let mut loc = Localizer::new(map, LocalizerConfig::new(mount())).unwrap();
    let truth = trajectory(Pose2::new(2.0, 0.7, 0.0), &[(16.0, 0.7)], 0.4, 0.8);
    let mut early_modes = 0;
    let mut early_localized = false;
    let mut last: Option<(Estimate, Pose2)> = None;
    drive(&mut loc, &truth, 21, |n, t, loc| {
        let e = loc.estimate();
        if (2..=8).contains(&n) {
            early_modes = early_modes.max(e.hypotheses.len());
            early_localized |= e.localized;
        }
        last = Some((e.clone(), *t));
    });
    assert!(
        early_modes >= 2,
        "the corridor is ambiguous at first: {early_modes} modes"
    );
    assert!(!early_localized);
    let (e, t) = last.unwrap();
    let (ep, eh) = errors(&e.pose, &t);
    assert!(e.localized, "{:?}", e.hypotheses);
    assert_eq!(e.hypotheses.len(), 1);
    assert!(
        ep < 0.3 && eh < 6f64.to_radians(),
        "{ep:.3} m {:.1}°",
        eh.to_degrees()
    );
}

#[test]
fn symmetric_room_reports_two_modes_and_is_not_localized() {
    // A 6 × 4 m room is point-symmetric: (x, y, θ) and (6 − x, 4 − y, θ + π) see the same.
    let map = Map::new(
        "sym",
        vec![
            Wall::new(0.0, 0.0, 6.0, 0.0),
            Wall::new(6.0, 0.0, 6.0, 4.0),
            Wall::new(6.0, 4.0, 0.0, 4.0),
            Wall::new(0.0, 4.0, 0.0, 0.0),
        ],
    );
    let mut loc = Localizer::new(map, LocalizerConfig::new(mount())).unwrap();
    let truth = trajectory(Pose2::new(1.5, 1.2, 0.4), &[(2.5, 1.6)], 0.3, 0.8);
    let mut last = None;
    drive(&mut loc, &truth, 5, |_, t, loc| {
        last = Some((loc.estimate().clone(), *t))
    });
    let (e, t) = last.unwrap();
    assert_eq!(e.hypotheses.len(), 2, "{:?}", e.hypotheses);
    assert!(!e.localized);
    let mirror = Pose2::new(
        6.0 - t.x_m,
        4.0 - t.y_m,
        t.heading_rad + std::f64::consts::PI,
    );
    for target in [t, mirror] {
        let best = e
            .hypotheses
            .iter()
            .map(|h| errors(&Pose2::new(h.x_m, h.y_m, h.heading_rad), &target))
            .fold((f64::INFINITY, 0.0), |a, b| if b.0 < a.0 { b } else { a });
        assert!(
            best.0 < 0.2 && best.1 < 6f64.to_radians(),
            "{target:?}: {best:?}"
        );
    }
    // The pose is the best mode's, not the centre of gravity between the modes (where the
    // robot is not); `localized` stays false.
    let h0 = &e.hypotheses[0];
    assert!((e.pose.x_m - h0.x_m).abs() < 1e-9 && (e.pose.y_m - h0.y_m).abs() < 1e-9);
}

fn office_truth() -> Vec<Pose2> {
    trajectory(
        Pose2::new(1.2, 6.2, 0.0),
        &[(4.75, 6.2), (4.75, 4.4), (8.0, 4.4)],
        0.4,
        0.8,
    )
}

#[test]
fn active_window_matches_the_full_grid() {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut full_cfg = LocalizerConfig::new(mount());
    full_cfg.grid.window.enabled = false;
    let mut win = Localizer::new(map.clone(), LocalizerConfig::new(mount())).unwrap();
    let mut full = Localizer::new(map, full_cfg).unwrap();
    let truth = office_truth();
    let mut odo = Odometer::new(3);
    let mut laser = Laser::new(4);
    let (mut compared, mut small_windows) = (0, 0);
    for k in 0..truth.len() {
        if k > 0 {
            let d = odo.measure(&truth[k - 1], &truth[k]);
            win.handle_odometry(d).unwrap();
            full.handle_odometry(d).unwrap();
        }
        if k % SCAN_EVERY != 0 {
            continue;
        }
        let scan = laser.scan(win.map(), &truth[k], 0);
        win.handle_scan(&scan);
        full.handle_scan(&scan);
        let (a, b) = (win.estimate(), full.estimate());
        assert_eq!(a.localized, b.localized, "scan at tick {k}");
        if a.localized {
            compared += 1;
            let (dp, dh) = errors(&a.pose, &b.pose);
            assert!(
                dp < 0.02 && dh < 1f64.to_radians(),
                "tick {k}: {dp:.4} m {:.2}°",
                dh.to_degrees()
            );
            assert!((a.reliability - b.reliability).abs() < 0.05);
            if win.grid().window().n_cells() * 20 < full.grid().window().n_cells() {
                small_windows += 1;
            }
        }
    }
    assert!(compared > 50, "{compared}");
    // After convergence the window is a small part of the grid most of the time.
    assert!(
        small_windows * 10 > compared * 8,
        "{small_windows} of {compared}"
    );
    let s = win.stats().grid;
    assert!(s.window_passes > s.full_passes, "{s:?}");
}

#[test]
fn deterministic_bit_for_bit() {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let truth = &office_truth()[..600];
    let mut a = Localizer::new(map.clone(), LocalizerConfig::new(mount())).unwrap();
    let mut b = Localizer::new(map, LocalizerConfig::new(mount())).unwrap();
    let mut ea = Vec::new();
    drive(&mut a, truth, 9, |_, _, l| ea.push(l.estimate().clone()));
    let mut eb = Vec::new();
    drive(&mut b, truth, 9, |_, _, l| eb.push(l.estimate().clone()));
    assert_eq!(ea, eb);
    assert_eq!(a.grid().heights(), b.grid().heights());
    assert_eq!(a.grid().centres_rad(), b.grid().centres_rad());
}

#[test]
fn absurd_odometry_is_rejected_and_a_scan_without_segments_only_predicts() {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut loc = Localizer::new(map, LocalizerConfig::new(mount())).unwrap();
    loc.set_pose(Pose2::new(3.0, 6.5, 0.0), 0.05, 0.05).unwrap();
    let before = loc.grid().heights().to_vec();
    let nan = Displacement {
        dx_m: f64::NAN,
        dy_m: 0.0,
        dtheta_rad: 0.0,
    };
    assert!(loc.handle_odometry(nan).is_err());
    assert!(loc
        .handle_odometry(Displacement {
            dx_m: 5.0,
            dy_m: 0.0,
            dtheta_rad: 0.0
        })
        .is_err());
    assert!(loc
        .handle_odometry(Displacement {
            dx_m: 0.0,
            dy_m: 0.0,
            dtheta_rad: 3.0
        })
        .is_err());
    assert_eq!(loc.stats().odometry_rejected, 3);
    assert_eq!(loc.grid().heights(), &before[..], "belief untouched");
    // A blind scan (every beam invalid) after 0.3 m forward: the belief only moves.
    loc.handle_odometry(Displacement {
        dx_m: 0.3,
        dy_m: 0.0,
        dtheta_rad: 0.0,
    })
    .unwrap();
    let blind = Scan::from_ranges(0, -1.57, 0.01, 8.0, vec![f32::NAN; 315]);
    let s = loc.handle_scan(&blind);
    assert!(s.only_predicted && s.n_segments_observed == 0);
    let e = loc.estimate();
    assert!(
        (e.pose.x_m - 3.3).abs() < 0.03 && (e.pose.y_m - 6.5).abs() < 0.03,
        "{:?}",
        e.pose
    );
    // Bad poses for set_pose.
    assert!(loc
        .set_pose(Pose2::new(f64::NAN, 1.0, 0.0), 0.1, 0.1)
        .is_err());
    assert!(loc.set_pose(Pose2::new(50.0, 1.0, 0.0), 0.1, 0.1).is_err());
    assert!(loc.set_pose(Pose2::new(1.0, 1.0, 0.0), -0.1, 0.1).is_err());
}

#[test]
fn too_large_a_map_is_refused_with_a_clear_error() {
    let map = fuzzyloc_core::map::builtin("basement").unwrap();
    let mut cfg = LocalizerConfig::new(mount());
    cfg.grid.build.max_cells = 10_000;
    let err = Localizer::new(map, cfg).unwrap_err();
    assert!(
        err.to_string()
            .contains("more than the configured maximum 10000"),
        "{err}"
    );
}

#[test]
fn kidnapped_robot_relocalises() {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut loc = Localizer::new(map, LocalizerConfig::new(mount())).unwrap();
    // Localize in room C, then carry the robot (no odometry) to room B and drive there.
    let first = trajectory(
        Pose2::new(4.75, 7.5, -std::f64::consts::FRAC_PI_2),
        &[(4.75, 6.0)],
        0.4,
        0.8,
    );
    let mut ok_before = false;
    drive(&mut loc, &first, 13, |_, t, l| {
        ok_before = l.estimate().localized && errors(&l.estimate().pose, t).0 < 0.2
    });
    assert!(ok_before);
    let second = trajectory(
        Pose2::new(5.0, 1.0, 0.9),
        &[(6.0, 2.8), (8.0, 2.8)],
        0.4,
        0.8,
    );
    let mut recovered_at = None;
    drive(&mut loc, &second, 17, |n, t, l| {
        let e = l.estimate();
        if recovered_at.is_none() && e.localized && errors(&e.pose, t).0 < 0.2 {
            recovered_at = Some(n);
        }
    });
    let n = recovered_at.expect("relocalised after the kidnap");
    assert!(n <= 40, "after {n} scans");
    assert!(loc.stats().grid.full_passes > 1);
}
