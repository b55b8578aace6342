//! Unit-level behaviour of the perception pipeline through its public API: the orthogonal fit,
//! the line transform under odometry, fusion of segments, and bad input.

use std::f64::consts::{FRAC_1_SQRT_2, FRAC_PI_2, FRAC_PI_4, PI};

use fuzzyloc_core::geometry::{angle_diff, NormalLine, Point2, Pose2};
use fuzzyloc_core::lps::{
    fuse, fuse_width, match_and_fuse, LocalPerceptualState, LpsConfig, PredictError,
};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::scan::Scan;
use fuzzyloc_core::segment::{
    fit_line, phi_width, EmptyReason, ExtractorConfig, FuzzySegment, SegmentExtractor,
};

fn pts(v: &[(f64, f64)]) -> Vec<Point2<f64>> {
    v.iter().map(|&(x, y)| Point2::new(x, y)).collect()
}

/// A fuzzy segment between two points with given widths and count.
fn seg(a: (f64, f64), b: (f64, f64), core: f64, support: f64, n: u32) -> FuzzySegment {
    let (pa, pb) = (Point2::new(a.0, a.1), Point2::new(b.0, b.1));
    let line = NormalLine::through(pa, pb);
    let t = line.direction();
    let (start, end) = if (pb - pa).dot(&t) >= 0.0 {
        (pa, pb)
    } else {
        (pb, pa)
    };
    let len = (pb - pa).norm();
    FuzzySegment {
        rho_m: line.rho_m,
        phi_rad: line.phi_rad,
        rho_core_m: core,
        rho_support_m: support,
        phi_core_rad: phi_width(core, len),
        phi_support_rad: phi_width(support, len),
        start,
        end,
        n_points: n,
        n_observations: 1,
        scans_since_seen: 0,
    }
}

#[test]
fn fit_is_exact_for_vertical_horizontal_and_diagonal_lines() {
    // Vertical x = 2 (normal along +x).
    let v: Vec<_> = (0..11).map(|i| (2.0, -1.0 + 0.2 * i as f64)).collect();
    let f = fit_line(&pts(&v)).unwrap();
    assert!((f.line.rho_m - 2.0).abs() < 1e-9);
    assert!(f.line.phi_rad.abs() < 1e-9);
    assert!((f.start.y + 1.0).abs() < 1e-9 && (f.end.y - 1.0).abs() < 1e-9);
    assert!(f.sigma_rho_m < 1e-9);
    // Vertical x = −2: ρ flips to positive, φ = π (inside (−π, π]).
    let v: Vec<_> = (0..11).map(|i| (-2.0, -1.0 + 0.2 * i as f64)).collect();
    let f = fit_line(&pts(&v)).unwrap();
    assert!((f.line.rho_m - 2.0).abs() < 1e-9);
    assert!((f.line.phi_rad - PI).abs() < 1e-9);
    // Horizontal y = 3.
    let h: Vec<_> = (0..9).map(|i| (-4.0 + i as f64, 3.0)).collect();
    let f = fit_line(&pts(&h)).unwrap();
    assert!((f.line.rho_m - 3.0).abs() < 1e-9);
    assert!((f.line.phi_rad - FRAC_PI_2).abs() < 1e-9);
    // Horizontal y = −0.5: φ = −π/2.
    let h: Vec<_> = (0..9).map(|i| (-4.0 + i as f64, -0.5)).collect();
    let f = fit_line(&pts(&h)).unwrap();
    assert!((f.line.rho_m - 0.5).abs() < 1e-9);
    assert!((f.line.phi_rad + FRAC_PI_2).abs() < 1e-9);
    // 45°: y = x + 1 → normal (−1, 1)/√2, ρ = 1/√2, φ = 3π/4.
    let d: Vec<_> = (0..7)
        .map(|i| (i as f64 * 0.3, i as f64 * 0.3 + 1.0))
        .collect();
    let f = fit_line(&pts(&d)).unwrap();
    assert!((f.line.rho_m - FRAC_1_SQRT_2).abs() < 1e-9);
    assert!((f.line.phi_rad - 3.0 * FRAC_PI_4).abs() < 1e-9);
    // Endpoints ordered along the direction (−sin φ, cos φ) and on the line.
    let t = f.line.direction();
    assert!((f.end - f.start).dot(&t) > 0.0);
    assert!(f.line.signed_distance(f.start).abs() < 1e-9);
    // Direction (−sin 3π/4, cos 3π/4) points down-left: the upper point comes first.
    assert!((f.start - Point2::new(1.8, 2.8)).norm() < 1e-9);
    assert!((f.end - Point2::new(0.0, 1.0)).norm() < 1e-9);
}

#[test]
fn fit_near_vertical_is_not_snapped() {
    // A line 3° off vertical: the reference code would snap it to exactly vertical.
    let a = 3f64.to_radians();
    let v: Vec<_> = (0..21)
        .map(|i| {
            let s = -1.0 + 0.1 * i as f64;
            (1.5 + s * a.sin(), s * a.cos())
        })
        .collect();
    let f = fit_line(&pts(&v)).unwrap();
    assert!(
        (angle_diff(f.line.phi_rad, -a)).abs() < 1e-9,
        "φ = {}",
        f.line.phi_rad
    );
    assert!((f.line.rho_m - 1.5 * a.cos()).abs() < 1e-9);
}

#[test]
fn fit_residual_gives_sigma_rho() {
    // Pairs of points at ±e about y = 1: λ_min = n e² / (n − 1), σ_ρ = sqrt(λ_min / n).
    let e = 0.01;
    let n = 20;
    let p: Vec<_> = (0..n)
        .map(|i| ((i / 2) as f64 * 0.1, 1.0 + if i % 2 == 0 { e } else { -e }))
        .collect();
    let f = fit_line(&pts(&p)).unwrap();
    let lambda = n as f64 * e * e / (n as f64 - 1.0);
    assert!(
        (f.lambda_min_m2 - lambda).abs() < 1e-6 * lambda,
        "{} vs {lambda}",
        f.lambda_min_m2
    );
    assert!((f.sigma_rho_m - (lambda / n as f64).sqrt()).abs() < 1e-9);
}

#[test]
fn degenerate_point_sets_have_no_fit() {
    assert!(fit_line(&pts(&[(1.0, 1.0)])).is_none());
    assert!(fit_line(&pts(&[(1.0, 1.0); 10])).is_none());
    assert!(fit_line(&pts(&[(1.0, f64::NAN), (2.0, 1.0), (3.0, 1.0)])).is_none());
    // An isotropic square has no preferred direction.
    assert!(fit_line(&pts(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])).is_none());
}

/// Predicts one segment through the LPS and compares with moving its endpoints.
fn check_transform(d: Displacement) {
    let s = seg((3.0, -1.0), (2.0, 4.0), 0.03, 0.06, 50);
    let mut lps = LocalPerceptualState::new(LpsConfig::default());
    lps.integrate(&[s]);
    assert_eq!(lps.segments().len(), 1);
    lps.predict(&d).unwrap();
    let moved = lps.segments()[0];
    let pose = d.as_pose();
    let a = pose.inverse_transform_point(s.start);
    let b = pose.inverse_transform_point(s.end);
    let expect = NormalLine::through(a, b);
    assert!(
        (moved.rho_m - expect.rho_m).abs() < 1e-12,
        "{d:?}: ρ {} vs {}",
        moved.rho_m,
        expect.rho_m
    );
    assert!(angle_diff(moved.phi_rad, expect.phi_rad).abs() < 1e-12);
    assert!(moved.rho_m >= 0.0 && moved.phi_rad > -PI && moved.phi_rad <= PI);
    // Endpoints are moved, in order along the new direction.
    let ends_match = ((moved.start - a).norm() < 1e-12 && (moved.end - b).norm() < 1e-12)
        || ((moved.start - b).norm() < 1e-12 && (moved.end - a).norm() < 1e-12);
    assert!(ends_match);
    assert!((moved.end - moved.start).dot(&expect.direction()) > 0.0);
}

#[test]
fn line_transform_matches_moved_endpoints() {
    check_transform(Displacement {
        dx_m: 0.7,
        dy_m: -0.4,
        dtheta_rad: 0.0,
    });
    check_transform(Displacement {
        dx_m: 0.0,
        dy_m: 0.0,
        dtheta_rad: 0.9,
    });
    check_transform(Displacement {
        dx_m: 0.5,
        dy_m: 0.3,
        dtheta_rad: -1.0,
    });
    // A translation that crosses the line: ρ changes sign and the normal flips.
    check_transform(Displacement {
        dx_m: 1.9,
        dy_m: 0.0,
        dtheta_rad: 0.2,
    });
}

#[test]
fn pure_translation_uses_rho_minus_d_dot_n() {
    // Wall x = 3; moving by (1, 0.5) puts it at x = 2. The reference code's polar coordinates
    // of the moved foot of the normal (2, −0.5) would give ρ ≈ 2.06.
    let s = seg((3.0, -1.0), (3.0, 1.0), 0.03, 0.06, 50);
    let mut lps = LocalPerceptualState::new(LpsConfig::default());
    lps.integrate(&[s]);
    lps.predict(&Displacement {
        dx_m: 1.0,
        dy_m: 0.5,
        dtheta_rad: 0.0,
    })
    .unwrap();
    let m = lps.segments()[0];
    assert!((m.rho_m - 2.0).abs() < 1e-12);
    assert!(m.phi_rad.abs() < 1e-12);
}

#[test]
fn predict_widens_with_motion() {
    let cfg = LpsConfig {
        growth_per_rad_per_m: 0.2,
        ..LpsConfig::default()
    };
    let s = seg((3.0, -1.0), (3.0, 1.0), 0.03, 0.06, 50);
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[s]);
    let d = Displacement {
        dx_m: 0.1,
        dy_m: 0.0,
        dtheta_rad: 0.05,
    };
    lps.predict(&d).unwrap();
    let m = lps.segments()[0];
    let mid = Pose2::new(0.1, 0.0, 0.05).inverse_transform_point(Point2::new(3.0, 0.0));
    let inc = cfg.growth_per_m * 0.1 + cfg.growth_per_rad_per_m * 0.05 * mid.coords.norm();
    assert!((m.rho_core_m - (0.03 + inc)).abs() < 1e-12);
    assert!((m.rho_support_m - (0.06 + 2.0 * inc)).abs() < 1e-12);
    let inc_phi = cfg.phi_growth_per_rad * 0.05;
    assert!((m.phi_core_rad - (s.phi_core_rad + inc_phi)).abs() < 1e-12);
    assert!((m.phi_support_rad - (s.phi_support_rad + 2.0 * inc_phi)).abs() < 1e-12);
}

/// A registration's correction moves the carried walls by the exact line transform and does
/// not widen them: the scan measured it.
#[test]
fn a_correction_moves_without_widening() {
    let s = seg((3.0, -1.0), (3.0, 1.0), 0.03, 0.06, 50);
    let mut lps = LocalPerceptualState::new(LpsConfig::default());
    lps.integrate(&[s]);
    let d = Displacement {
        dx_m: 0.05,
        dy_m: -0.02,
        dtheta_rad: 2f64.to_radians(),
    };
    lps.correct(&d);
    let m = lps.segments()[0];
    let want = s.line().in_frame(&d.as_pose());
    assert!(
        (m.rho_m - want.rho_m).abs() < 1e-12 && angle_diff(m.phi_rad, want.phi_rad).abs() < 1e-12
    );
    assert_eq!(
        (m.rho_core_m, m.rho_support_m),
        (s.rho_core_m, s.rho_support_m)
    );
    assert_eq!(
        (m.phi_core_rad, m.phi_support_rad),
        (s.phi_core_rad, s.phi_support_rad)
    );
    // A non-finite correction is ignored.
    lps.correct(&Displacement {
        dx_m: f64::NAN,
        ..d
    });
    assert_eq!(lps.segments()[0], m);
}

/// A long gap between two scans (3 m and a 100° turn) moves the carried walls exactly and widens
/// them by the same law as a short step: the LPS is not emptied, and the next view of a wall
/// fuses with it.
#[test]
fn a_long_gap_widens_the_lps_instead_of_emptying_it() {
    let cfg = LpsConfig::default();
    let s = seg((6.0, -2.0), (6.0, 2.0), 0.03, 0.06, 50);
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[s]);
    let d = Displacement {
        dx_m: 3.0,
        dy_m: 0.0,
        dtheta_rad: 100f64.to_radians(),
    };
    lps.predict(&d).unwrap();
    assert_eq!(lps.segments().len(), 1);
    let m = lps.segments()[0];
    // The wall x = 6 seen from (3, 0) turned by 100°: 3 m away, normal at −100°.
    assert!((m.rho_m - 3.0).abs() < 1e-9, "rho {}", m.rho_m);
    let phi_expected = (-100f64).to_radians();
    assert!((m.phi_rad - phi_expected).abs() < 1e-9, "phi {}", m.phi_rad);
    let inc = cfg.growth_per_m * 3.0;
    assert!((m.rho_core_m - (0.03 + inc)).abs() < 1e-12);
    assert!((m.rho_support_m - (0.06 + 2.0 * inc)).abs() < 1e-12);
    let inc_phi = cfg.phi_growth_per_rad * 100f64.to_radians();
    assert!((m.phi_core_rad - (s.phi_core_rad + inc_phi)).abs() < 1e-12);
    // The next scan's view of the same wall fuses with the carried one: one wall, seen twice.
    let pose = Pose2::new(3.0, 0.0, 100f64.to_radians());
    let a = pose.inverse_transform_point(Point2::new(6.0, -2.0));
    let b = pose.inverse_transform_point(Point2::new(6.0, 2.0));
    lps.integrate(&[seg((a.x, a.y), (b.x, b.y), 0.03, 0.06, 50)]);
    assert_eq!(lps.segments().len(), 1);
    assert_eq!(lps.segments()[0].n_observations, 2);
    // Fusion narrows what the gap widened.
    assert!(lps.segments()[0].rho_support_m < m.rho_support_m);
}

#[test]
fn fusing_identical_segments_keeps_widths_and_doubles_count() {
    let cfg = LpsConfig::default();
    let s = seg((2.0, -1.0), (2.5, 1.5), 0.03, 0.07, 30);
    let f = match_and_fuse(&s, &s, &cfg).expect("identical segments match");
    assert!((f.rho_core_m - s.rho_core_m).abs() < 1e-12);
    assert!((f.rho_support_m - s.rho_support_m).abs() < 1e-12);
    assert!((f.rho_m - s.rho_m).abs() < 1e-12);
    assert!(angle_diff(f.phi_rad, s.phi_rad).abs() < 1e-12);
    assert!((f.start - s.start).norm() < 1e-12 && (f.end - s.end).norm() < 1e-12);
    assert_eq!(f.n_points, 60);
    // Through the LPS: the same segment offered twice in one scan.
    let mut lps = LocalPerceptualState::new(cfg);
    let r = lps.integrate(&[s, s]);
    assert_eq!(r.n_fused, 1);
    assert_eq!(lps.segments().len(), 1);
    assert_eq!(lps.segments()[0].n_points, 60);
    assert!((lps.segments()[0].rho_support_m - 0.07).abs() < 1e-12);
    // Count cap.
    let big = FuzzySegment { n_points: 80, ..s };
    assert_eq!(
        match_and_fuse(&big, &big, &cfg).unwrap().n_points,
        cfg.max_count
    );
}

#[test]
fn fusing_offset_segments_widens_them() {
    let cfg = LpsConfig::default();
    let a = seg((2.0, -1.0), (2.0, 1.0), 0.03, 0.06, 40);
    let b = seg((2.02, -0.5), (2.02, 1.5), 0.03, 0.06, 40);
    let f = match_and_fuse(&a, &b, &cfg).expect("2 cm apart with 6 cm supports matches");
    // d = 0.02: core spread = 0.03 − (0.03 − 0.02) = 0.02 → (0.03 + 0.03 + 0.02)/2 = 0.04;
    // support spread = 0.06 − (0.06 − 0.02) = 0.02 → 0.07.
    assert!((f.rho_core_m - 0.04).abs() < 1e-9, "{}", f.rho_core_m);
    assert!((f.rho_support_m - 0.07).abs() < 1e-9, "{}", f.rho_support_m);
    assert!((f.rho_m - 2.01).abs() < 1e-9);
    // Union of extents.
    assert!((f.start.y + 1.0).abs() < 1e-9 && (f.end.y - 1.5).abs() < 1e-9);
    assert!((f.length_m() - 2.5).abs() < 1e-9);
    assert!((f.phi_core_rad - phi_width(0.04, 2.5)).abs() < 1e-12);
    // Far apart (beyond both supports): no match, and the width rule saturates at min(w1, w2).
    let c = seg((2.2, -0.5), (2.2, 1.5), 0.03, 0.06, 40);
    assert!(match_and_fuse(&a, &c, &cfg).is_none());
    assert!((fuse_width(0.03, 0.05, 1.0, 1.0, 1.0) - (0.04 + 0.5 * 0.03)).abs() < 1e-12);
    // Count weighting: a heavy segment dominates the position.
    let heavy = FuzzySegment { n_points: 90, ..a };
    let light = FuzzySegment { n_points: 10, ..b };
    let g = fuse(&heavy, &light, &cfg).unwrap();
    assert!((g.rho_m - (0.9 * 2.0 + 0.1 * 2.02)).abs() < 1e-9);
}

#[test]
fn collinear_disjoint_pieces_stay_separate() {
    let cfg = LpsConfig::default();
    let a = seg((2.0, -2.0), (2.0, -0.5), 0.03, 0.06, 40);
    let b = seg((2.0, 0.5), (2.0, 2.0), 0.03, 0.06, 40);
    assert!(match_and_fuse(&a, &b, &cfg).is_none());
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[a, b]);
    assert_eq!(lps.segments().len(), 2);
}

#[test]
fn nearly_opposite_normals_near_the_origin_fuse() {
    // A line passing 1 cm from the robot on either side: normals point opposite ways.
    let cfg = LpsConfig::default();
    let a = seg((0.01, -1.0), (0.01, 1.0), 0.03, 0.06, 40);
    let b = seg((-0.01, -0.8), (-0.01, 1.2), 0.03, 0.06, 40);
    assert!(angle_diff(a.phi_rad, b.phi_rad).abs() > 3.0);
    let f = match_and_fuse(&a, &b, &cfg).expect("same line seen from both sides of the origin");
    assert!(f.rho_m < 0.011);
    assert!((f.length_m() - 2.2).abs() < 1e-9);
}

#[test]
fn clean_merges_contained_segments() {
    // A short piece inside a long one, slightly tilted (outside φ matching, inside the clean
    // gate): containment merges it.
    let cfg = LpsConfig {
        phi_match: 0.99,
        rho_match: 0.99,
        ..LpsConfig::default()
    };
    let big = seg((2.0, -2.0), (2.0, 2.0), 0.03, 0.06, 80);
    let small = seg((2.01, -0.5), (1.99, 0.5), 0.03, 0.06, 20);
    let mut lps = LocalPerceptualState::new(cfg);
    let r = lps.integrate(&[big, small]);
    assert_eq!(r.n_fused, 0);
    assert_eq!(r.n_clean_merged, 1);
    assert_eq!(lps.segments().len(), 1);
    assert!((lps.segments()[0].length_m() - 4.0).abs() < 1e-3);
}

#[test]
fn wall_filter_needs_reobservation_length_and_distance() {
    // Re-observation as a filter (the default takes walls from their first observation).
    let cfg = LpsConfig {
        wall_min_observations: 2,
        ..LpsConfig::default()
    };
    let wall = seg((2.0, -1.5), (2.0, 1.5), 0.03, 0.06, 80);
    let short = seg((1.0, -0.25), (1.0, 0.25), 0.03, 0.06, 30);
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[wall, short]);
    assert_eq!(lps.segments().len(), 2);
    assert!(lps.wall_segments().is_empty(), "seen once: not yet a wall");
    lps.predict(&Displacement::ZERO).unwrap();
    lps.integrate(&[wall, short]);
    assert_eq!(lps.segments().len(), 2);
    assert_eq!(lps.wall_segments().len(), 1);
    assert!((lps.wall_segments()[0].rho_m - 2.0).abs() < 1e-9);
    assert_eq!(lps.wall_segments()[0].n_observations, 2);
    // With the default, the long wall is one from its first observation; the short piece
    // never is.
    let mut lps = LocalPerceptualState::new(LpsConfig::default());
    lps.integrate(&[wall, short]);
    assert_eq!(lps.wall_segments().len(), 1);
    assert!((lps.wall_segments()[0].rho_m - 2.0).abs() < 1e-9);
}

#[test]
fn unseen_segments_are_forgotten_and_capacity_is_bounded() {
    let cfg = LpsConfig {
        capacity: 8,
        forget_after_scans: 3,
        ..LpsConfig::default()
    };
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[seg((2.0, -1.5), (2.0, 1.5), 0.03, 0.06, 80)]);
    for k in 0..3 {
        lps.integrate(&[]);
        assert_eq!(lps.segments().len(), 1, "after {} empty scans", k + 1);
    }
    let r = lps.integrate(&[]);
    assert_eq!(r.n_forgotten, 1);
    assert!(lps.segments().is_empty());
    // Twenty distinct segments at once: at most `capacity` are kept.
    let many: Vec<_> = (0..20)
        .map(|i| {
            seg(
                (1.0 + i as f64, -1.0),
                (1.0 + i as f64, 1.0),
                0.03,
                0.06,
                50,
            )
        })
        .collect();
    let r = lps.integrate(&many);
    assert_eq!(r.n_over_capacity, 12);
    assert_eq!(lps.segments().len(), 8);
    // Grown too wide: forgotten.
    let mut lps = LocalPerceptualState::new(LpsConfig {
        forget_support_m: 0.1,
        ..LpsConfig::default()
    });
    lps.integrate(&[seg((2.0, -1.5), (2.0, 1.5), 0.03, 0.06, 80)]);
    // 1.5 m of travel: support 0.06 + 2·0.05·1.5 = 0.21 m > 0.1 m.
    lps.predict(&Displacement {
        dx_m: 1.5,
        dy_m: 0.0,
        dtheta_rad: 0.0,
    })
    .unwrap();
    let r = lps.integrate(&[]);
    assert_eq!(r.n_forgotten, 1);
}

#[test]
fn bad_odometry_leaves_the_lps_unchanged() {
    let mut lps = LocalPerceptualState::new(LpsConfig::default());
    lps.integrate(&[seg((2.0, -1.5), (2.0, 1.5), 0.03, 0.06, 80)]);
    let before = lps.segments().to_vec();
    let e = lps
        .predict(&Displacement {
            dx_m: f64::NAN,
            dy_m: 0.0,
            dtheta_rad: 0.0,
        })
        .unwrap_err();
    assert!(matches!(e, PredictError::NotFinite { .. }));
    assert!(e.to_string().contains("not finite"));
    assert_eq!(lps.segments(), &before[..]);
    // Invalid segments are skipped, counted, and change nothing.
    let mut bad = before[0];
    bad.rho_m = f64::INFINITY;
    let r = lps.integrate(&[bad]);
    assert_eq!(r.n_invalid, 1);
    assert_eq!(lps.segments().len(), 1);
    lps.clear();
    assert!(lps.segments().is_empty() && lps.wall_segments().is_empty());
}

fn scan(ranges: Vec<f32>, increment_rad: f64) -> Scan {
    Scan::from_ranges(0, -FRAC_PI_2, increment_rad, 8.0, ranges)
}

#[test]
fn bad_scans_give_empty_results_with_reasons() {
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut out = vec![seg((1.0, 0.0), (1.0, 1.0), 0.01, 0.02, 10)];
    let mount = Pose2::IDENTITY;

    let r = ex.extract(&Scan::default(), &mount, &mut out);
    assert!(out.is_empty());
    assert_eq!(r.empty_reason, Some(EmptyReason::EmptyScan));

    let r = ex.extract(
        &scan(vec![f32::NAN, 0.0, 8.0, f32::INFINITY, -1.0], 0.01),
        &mount,
        &mut out,
    );
    assert_eq!(
        r.empty_reason,
        Some(EmptyReason::NoUsableBeams { n_beams: 5 })
    );
    assert!(r
        .empty_reason
        .unwrap()
        .to_string()
        .contains("none of the 5 beams"));

    let r = ex.extract(&scan(vec![2.0; 4], 0.01), &mount, &mut out);
    assert_eq!(
        r.empty_reason,
        Some(EmptyReason::TooFewPoints {
            n_points: 4,
            min_points: 6
        })
    );

    // Collinear duplicates: twenty beams at the same angle and range are one point.
    let r = ex.extract(&scan(vec![2.0; 20], 0.0), &mount, &mut out);
    assert!(out.is_empty());
    assert_eq!(
        r.empty_reason,
        Some(EmptyReason::AllRejected {
            n_short: 0,
            n_degenerate: 1
        })
    );

    // Scattered isolated points: every piece is below N_min.
    let ranges: Vec<f32> = (0..40)
        .map(|i| if i % 2 == 0 { 1.0 } else { 6.0 })
        .collect();
    let r = ex.extract(&scan(ranges, 0.05), &mount, &mut out);
    assert_eq!(r.empty_reason, Some(EmptyReason::NoGroup { min_points: 6 }));

    let bad_mount = Pose2::new(f64::NAN, 0.0, 0.0);
    let r = ex.extract(&scan(vec![2.0; 20], 0.01), &bad_mount, &mut out);
    assert_eq!(r.empty_reason, Some(EmptyReason::BadMount));

    let r = ex.extract(
        &Scan::from_ranges(0, f64::NAN, 0.01, 8.0, vec![2.0; 20]),
        &mount,
        &mut out,
    );
    assert!(matches!(
        r.empty_reason,
        Some(EmptyReason::BadScanGeometry { .. })
    ));

    // A valid flag list shorter than the ranges: missing flags mean "not valid".
    let mut s = scan(vec![2.0; 20], 0.01);
    s.valid.truncate(3);
    let r = ex.extract(&s, &mount, &mut out);
    assert_eq!(
        r.empty_reason,
        Some(EmptyReason::TooFewPoints {
            n_points: 3,
            min_points: 6
        })
    );

    let cfg = ExtractorConfig {
        rho_max_m: -1.0,
        ..Default::default()
    };
    assert_eq!(cfg.validate().unwrap_err().name, "rho_max_m");
    let mut ex = SegmentExtractor::new(cfg);
    let r = ex.extract(&scan(vec![2.0; 20], 0.01), &mount, &mut out);
    assert_eq!(r.empty_reason, Some(EmptyReason::BadConfig));
}

#[test]
fn fuzzy_segment_widths_follow_the_factors() {
    // A perfect 3 m wall at x = 2: the fit factor is ~0, so widths are range ⊕ dead reckoning.
    let cfg = ExtractorConfig::default();
    let n = 61;
    let ranges: Vec<f32> = (0..n)
        .map(|i| {
            let a = -0.6 + 1.2 * i as f64 / (n - 1) as f64;
            (2.0 / a.cos()) as f32
        })
        .collect();
    let s = Scan::from_ranges(0, -0.6, 1.2 / (n - 1) as f64, 8.0, ranges);
    let mut ex = SegmentExtractor::new(cfg);
    let mut out = Vec::new();
    let r = ex.extract(&s, &Pose2::IDENTITY, &mut out);
    assert_eq!(r.empty_reason, None);
    assert_eq!(out.len(), 1);
    let f = out[0];
    assert_eq!(f.n_points, n as u32);
    assert!((f.rho_m - 2.0).abs() < 1e-6 && f.phi_rad.abs() < 1e-6);
    let core = cfg.range_core_m + cfg.dead_reckoning_core_m;
    let support = cfg.range_support_m + cfg.dead_reckoning_support_m;
    // f32 ranges leave a residual of ~1e-7 m: the fit factor is negligible.
    assert!((f.rho_core_m - core).abs() < 1e-5, "{}", f.rho_core_m);
    assert!((f.rho_support_m - support).abs() < 1e-5);
    let len = f.length_m();
    assert!((len - 2.0 * 2.0 * 0.6f64.tan()).abs() < 1e-5);
    assert!((f.phi_core_rad - (2.0 * f.rho_core_m / len).atan()).abs() < 1e-12);
    assert!((f.phi_support_rad - (2.0 * f.rho_support_m / len).atan()).abs() < 1e-12);
    // With every other factor off, widths fall back to the minimum.
    let bare = ExtractorConfig {
        range_core_m: 0.0,
        range_support_m: 0.0,
        dead_reckoning_core_m: 0.0,
        dead_reckoning_support_m: 0.0,
        ..cfg
    };
    let mut ex = SegmentExtractor::new(bare);
    ex.extract(&s, &Pose2::IDENTITY, &mut out);
    assert!(out[0].rho_core_m >= bare.min_rho_width_m - 1e-15);
    assert!(out[0].rho_support_m >= out[0].rho_core_m);
}

#[test]
fn short_segments_are_rejected_at_creation() {
    // 20 points over 0.2 m at 1 m: shorter than 0.3 m.
    let n = 20;
    let span = 0.2f64.atan();
    let ranges: Vec<f32> = (0..n)
        .map(|i| {
            let a = -0.5 * span + span * i as f64 / (n - 1) as f64;
            (1.0 / a.cos()) as f32
        })
        .collect();
    let s = Scan::from_ranges(0, -0.5 * span, span / (n - 1) as f64, 8.0, ranges);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut out = Vec::new();
    let r = ex.extract(&s, &Pose2::IDENTITY, &mut out);
    assert!(out.is_empty());
    assert_eq!(
        r.empty_reason,
        Some(EmptyReason::AllRejected {
            n_short: 1,
            n_degenerate: 0
        })
    );
}

#[test]
fn stale_segment_is_superseded_by_a_fresh_view_of_the_same_wall() {
    // A 4 m wall carried in the LPS, then seen again 3° off (an odometry heading error beyond
    // its φ widths): no fusion, but the fresh view replaces the stale one and inherits its
    // observation count.
    let wall = seg((2.0, -2.0), (2.0, 2.0), 0.03, 0.06, 100);
    let a = 3f64.to_radians();
    let rot = |x: f64, y: f64| (x * a.cos() - y * a.sin(), x * a.sin() + y * a.cos());
    let turned = seg(rot(2.0, -2.0), rot(2.0, 2.0), 0.03, 0.06, 100);
    let cfg = LpsConfig::default();
    assert!(
        match_and_fuse(&wall, &turned, &cfg).is_none(),
        "beyond the φ supports"
    );
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[wall]);
    lps.predict(&Displacement::ZERO).unwrap();
    lps.integrate(&[wall]);
    lps.predict(&Displacement::ZERO).unwrap();
    let r = lps.integrate(&[turned]);
    assert_eq!(r.n_fused, 0);
    assert_eq!(r.n_superseded, 1);
    assert_eq!(lps.segments().len(), 1);
    let s = lps.segments()[0];
    assert!(angle_diff(s.phi_rad, turned.phi_rad).abs() < 1e-12);
    assert_eq!(s.n_observations, 3);
    assert_eq!(s.scans_since_seen, 0);
    // Without the rule the stale copy stays next to the fresh one.
    let mut plain = LocalPerceptualState::new(LpsConfig {
        supersede: false,
        ..cfg
    });
    plain.integrate(&[wall]);
    plain.predict(&Displacement::ZERO).unwrap();
    plain.integrate(&[turned]);
    assert_eq!(plain.segments().len(), 2);
    // A parallel wall 0.3 m behind is a different object: not superseded.
    let behind = seg((2.3, -2.0), (2.3, 2.0), 0.03, 0.06, 100);
    let mut lps = LocalPerceptualState::new(cfg);
    lps.integrate(&[wall]);
    lps.predict(&Displacement::ZERO).unwrap();
    let r = lps.integrate(&[behind]);
    assert_eq!(r.n_superseded, 0);
    assert_eq!(lps.segments().len(), 2);
}

#[test]
fn configurations_are_validated_with_the_parameter_named() {
    assert!(ExtractorConfig::default().validate().is_ok());
    assert!(LpsConfig::default().validate().is_ok());
    let e = SegmentExtractor::try_new(ExtractorConfig {
        min_points: 1,
        ..Default::default()
    })
    .unwrap_err();
    assert_eq!(e.name, "min_points");
    assert!(e.to_string().contains("min_points"));
    let e = LocalPerceptualState::try_new(LpsConfig {
        growth_per_m: f64::NAN,
        ..Default::default()
    })
    .unwrap_err();
    assert_eq!(e.name, "growth_per_m");
    let e = LpsConfig {
        rho_match: 2.0,
        ..Default::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.name, "rho_match");
    let e = LpsConfig {
        capacity: 0,
        ..Default::default()
    }
    .validate()
    .unwrap_err();
    assert_eq!(e.name, "capacity");
    // `new` never fails: capacity 0 is raised to 1.
    let lps = LocalPerceptualState::new(LpsConfig {
        capacity: 0,
        ..Default::default()
    });
    assert_eq!(lps.config().capacity, 1);
}

#[test]
fn fit_factor_uses_student_t_intervals() {
    use fuzzyloc_core::segment::{fuzzy_segment_from_fit, student_t_quantile};
    // 12 points, pairs at ±2 cm about y = 1 over 1.1 m: σ_ρ = sqrt(λ_min / n).
    let e = 0.02;
    let p: Vec<_> = (0..12)
        .map(|i| ((i / 2) as f64 * 0.22, 1.0 + if i % 2 == 0 { e } else { -e }))
        .collect();
    let fit = fit_line(&pts(&p)).unwrap();
    let cfg = ExtractorConfig::default();
    let (tc, ts) = (
        student_t_quantile(0.84, 11.0),
        student_t_quantile(0.975, 11.0),
    );
    let s = fuzzy_segment_from_fit(&fit, tc, ts, &cfg).unwrap();
    let core = 2.0 * tc * fit.sigma_rho_m + cfg.range_core_m + cfg.dead_reckoning_core_m;
    let support = 2.0 * ts * fit.sigma_rho_m + cfg.range_support_m + cfg.dead_reckoning_support_m;
    assert!((s.rho_core_m - core).abs() < 1e-12);
    assert!((s.rho_support_m - support).abs() < 1e-12);
    // t(0.975, 11) ≈ 2.2010 and t(0.84, 11) ≈ 1.0415 (independent numeric integration of the
    // t density): the fit factor is ~2.1 and ~4.4 σ_ρ wide.
    assert!(
        (ts - 2.2010).abs() < 1e-4 && (tc - 1.0415).abs() < 1e-4,
        "{tc} {ts}"
    );
    assert_eq!(s.n_points, 12);
    assert!((s.length_m() - 1.1).abs() < 1e-9);
    assert!((s.phi_core_rad - (2.0 * core / 1.1).atan()).abs() < 1e-12);
}

#[test]
fn segments_are_in_the_robot_frame_through_the_mount() {
    // Laser 0.2 m ahead, 0.1 m left, turned 0.3 rad; a wall at x = 2 in the robot frame.
    let mount = Pose2::new(0.2, 0.1, 0.3);
    let n = 121;
    let (start, inc) = (-0.9, 1.2 / (n - 1) as f64);
    let ranges: Vec<f32> = (0..n)
        .map(|i| {
            let a = mount.heading_rad + start + i as f64 * inc;
            ((2.0 - mount.x_m) / a.cos()) as f32
        })
        .collect();
    let s = Scan::from_ranges(0, start, inc, 8.0, ranges);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut out = Vec::new();
    let r = ex.extract(&s, &mount, &mut out);
    assert_eq!(r.empty_reason, None);
    assert_eq!(out.len(), 1);
    assert!((out[0].rho_m - 2.0).abs() < 1e-5, "{}", out[0].rho_m);
    assert!(out[0].phi_rad.abs() < 1e-5);
    // Endpoints: the first and last beams' hits, in the robot frame.
    let y = |a: f64| mount.y_m + (2.0 - mount.x_m) * a.tan();
    let (y0, y1) = (
        y(mount.heading_rad + start),
        y(mount.heading_rad + start + 1.2),
    );
    assert!((out[0].start.y - y0).abs() < 1e-4 && (out[0].end.y - y1).abs() < 1e-4);
}
