//! Property tests of the perception pipeline: IEPF grouping invariants, equivariance of the
//! orthogonal fit under rigid motions, and algebraic properties of trapezoids.

use std::f64::consts::PI;

use fuzzyloc_core::fuzzy::Trapezoid;
use fuzzyloc_core::geometry::{angle_diff, NormalLine, Point2, Pose2};
use fuzzyloc_core::scan::Scan;
use fuzzyloc_core::segment::{fit_line, iepf_split, ExtractorConfig, SegmentExtractor};
use proptest::prelude::*;

/// A polyline of `corners.len()` legs with jitter: scan-like point sequences with corners.
fn polyline_points(legs: &[(f64, f64, usize)], jitter: &[f64]) -> Vec<Point2<f64>> {
    let mut out = Vec::new();
    let mut p = Point2::new(1.0, -2.0);
    let mut k = 0;
    for &(heading, step, n) in legs {
        for _ in 0..n {
            let j = jitter[k % jitter.len()];
            k += 1;
            p += nalgebra::Vector2::new(heading.cos(), heading.sin()) * step;
            out.push(p + nalgebra::Vector2::new(-heading.sin(), heading.cos()) * j);
        }
    }
    out
}

fn check_groups(
    points: &[Point2<f64>],
    ranges: &[f64],
    cfg: &ExtractorConfig,
    groups: &[(usize, usize)],
) {
    let mut prev_last: Option<usize> = None;
    for &(i, j) in groups {
        assert!(j < points.len());
        assert!(j + 1 - i >= cfg.min_points, "group ({i}, {j}) below N_min");
        if let Some(pl) = prev_last {
            // Scan order: groups follow each other, sharing at most the split point.
            assert!(
                i >= pl,
                "group ({i}, {j}) starts before the previous one ended at {pl}"
            );
        }
        prev_last = Some(j);
        let chord = NormalLine::through(points[i], points[j]);
        for k in i..=j {
            let d = chord.signed_distance(points[k]).abs();
            let limit = cfg.rho_max_at(ranges[k]);
            assert!(
                d <= limit + 1e-9,
                "point {k} is {d} m from its chord (ρ_max {limit})"
            );
        }
    }
}

proptest! {
    #[test]
    fn iepf_groups_are_ordered_large_enough_and_close_to_their_chords(
        legs in prop::collection::vec((-PI..PI, 0.02f64..0.15, 3usize..40), 1..6),
        jitter in prop::collection::vec(-0.04f64..0.04, 1..50),
        rho_max in 0.02f64..0.3,
        per_m in 0.0f64..0.03,
        n_min in 2usize..12,
    ) {
        let points = polyline_points(&legs, &jitter);
        prop_assume!(points.len() >= 2);
        let ranges: Vec<f64> = points.iter().map(|p| p.coords.norm()).collect();
        let cfg = ExtractorConfig { rho_max_m: rho_max, rho_max_per_m: per_m, min_points: n_min, ..Default::default() };
        let mut stack = Vec::new();
        let mut groups = Vec::new();
        iepf_split(&points, &ranges, 0, points.len() - 1, &cfg, &mut stack, &mut groups);
        check_groups(&points, &ranges, &cfg, &groups);
        // A straight jitter-free run within ρ_max is never split.
        let straight: Vec<_> = (0..30).map(|i| Point2::new(2.0, -1.0 + 0.07 * i as f64)).collect();
        let r: Vec<f64> = straight.iter().map(|p| p.coords.norm()).collect();
        groups.clear();
        iepf_split(&straight, &r, 0, 29, &cfg, &mut stack, &mut groups);
        prop_assert_eq!(&groups[..], &[(0, 29)][..]);
    }

    #[test]
    fn extractor_groups_keep_the_invariants_on_random_scans(
        ranges in prop::collection::vec(0.1f32..7.9, 10..200),
        n_invalid in 0usize..30,
    ) {
        let n = ranges.len();
        let mut scan = Scan::from_ranges(0, -PI / 2.0, PI / (n - 1) as f64, 8.0, ranges);
        for k in 0..n_invalid.min(n) {
            let idx = (k * 7919) % n;
            scan.valid[idx] = false;
        }
        let cfg = ExtractorConfig::default();
        let mut ex = SegmentExtractor::new(cfg);
        let mut out = Vec::new();
        let report = ex.extract(&scan, &Pose2::new(0.2, 0.0, 0.0), &mut out);
        prop_assert_eq!(report.n_segments, out.len());
        prop_assert_eq!(report.empty_reason.is_none(), !out.is_empty());
        let pts = ex.last_points().to_vec();
        let r: Vec<f64> = pts.iter().map(|p| (p - Point2::new(0.2, 0.0)).norm()).collect();
        check_groups(&pts, &r, &cfg, ex.last_groups());
        for s in &out {
            prop_assert!(s.rho_m >= 0.0 && s.phi_rad > -PI && s.phi_rad <= PI);
            prop_assert!(s.length_m() >= cfg.min_length_m);
            prop_assert!(s.rho_support_m >= s.rho_core_m && s.rho_core_m >= cfg.min_rho_width_m);
            prop_assert!(s.line().signed_distance(s.start).abs() < 1e-9);
            prop_assert!((s.end - s.start).dot(&s.line().direction()) > 0.0);
        }
    }

    #[test]
    fn fit_is_equivariant_under_rigid_motions(
        rho in 0.0f64..6.0,
        phi in -PI..PI,
        half_len in 0.5f64..4.0,
        offsets in prop::collection::vec((-1.0f64..1.0, -0.05f64..0.05), 8..60),
        x in -5.0f64..5.0, y in -5.0f64..5.0, th in -PI..PI,
    ) {
        let line = NormalLine::new(rho, phi);
        let (n, t) = (line.normal(), line.direction());
        let foot = Point2::from(n * line.rho_m);
        let pts: Vec<_> = offsets.iter().map(|&(s, e)| foot + t * (s * half_len) + n * e).collect();
        let Some(f) = fit_line(&pts) else { return Ok(()); };
        prop_assert!(f.line.rho_m >= 0.0 && f.line.phi_rad > -PI && f.line.phi_rad <= PI);
        let pose = Pose2::new(x, y, th);
        let moved: Vec<_> = pts.iter().map(|&p| pose.inverse_transform_point(p)).collect();
        let g = fit_line(&moved).expect("a rigid motion keeps the scatter shape");
        let expect = f.line.in_frame(&pose);
        prop_assert!((g.line.rho_m - expect.rho_m).abs() < 1e-9, "ρ {} vs {}", g.line.rho_m, expect.rho_m);
        let dphi = angle_diff(g.line.phi_rad, expect.phi_rad).abs();
        // Through the origin the normal's sign is a convention.
        prop_assert!(dphi < 1e-9 || (expect.rho_m < 1e-9 && (PI - dphi).abs() < 1e-9), "dφ {}", dphi);
        prop_assert!((g.sigma_rho_m - f.sigma_rho_m).abs() < 1e-9);
        // Endpoints move with the points (up to the order convention).
        let (a, b) = (pose.inverse_transform_point(f.start), pose.inverse_transform_point(f.end));
        let same = (g.start - a).norm() < 1e-8 && (g.end - b).norm() < 1e-8;
        let swapped = (g.start - b).norm() < 1e-8 && (g.end - a).norm() < 1e-8;
        prop_assert!(same || swapped);
    }

    #[test]
    fn similarity_is_symmetric_bounded_and_one_on_itself(
        c1 in -2.0f64..2.0, w1 in 0.0f64..1.0, s1 in 0.0f64..1.0,
        c2 in -2.0f64..2.0, w2 in 0.0f64..1.0, s2 in 0.0f64..1.0,
    ) {
        let a = Trapezoid::symmetric(c1, w1, w1 + s1 + 1e-3);
        let b = Trapezoid::symmetric(c2, w2, w2 + s2 + 1e-3);
        let sab = a.similarity(&b);
        prop_assert!((sab - b.similarity(&a)).abs() < 1e-12);
        prop_assert!((0.0..=1.0).contains(&sab));
        prop_assert!((a.similarity(&a) - 1.0).abs() < 1e-12);
        // The intersection never exceeds either area.
        let i = a.intersection_area(&b);
        prop_assert!(i <= a.area() + 1e-12 && i <= b.area() + 1e-12);
        // α-cuts of the sum are sums of α-cuts.
        let s = a + b;
        for k in 0..=4 {
            let al = k as f64 / 4.0;
            let (l1, h1) = a.alpha_cut(al);
            let (l2, h2) = b.alpha_cut(al);
            let (l, h) = s.alpha_cut(al);
            prop_assert!((l - l1 - l2).abs() < 1e-12 && (h - h1 - h2).abs() < 1e-12);
        }
    }
}

/// A random segment in the robot frame built from two endpoints.
fn arb_segment() -> impl Strategy<Value = fuzzyloc_core::segment::FuzzySegment> {
    (
        (-6.0f64..6.0, -6.0f64..6.0),
        (-PI..PI, 0.3f64..4.0),
        (0.002f64..0.1, 1.0f64..3.0),
        1u32..150,
    )
        .prop_map(|((x, y), (dir, len), (core, ratio), n)| {
            let a = Point2::new(x, y);
            let b = a + nalgebra::Vector2::new(dir.cos(), dir.sin()) * len;
            let line = NormalLine::through(a, b);
            let t = line.direction();
            let (start, end) = if (b - a).dot(&t) >= 0.0 {
                (a, b)
            } else {
                (b, a)
            };
            fuzzyloc_core::segment::FuzzySegment {
                rho_m: line.rho_m,
                phi_rad: line.phi_rad,
                rho_core_m: core,
                rho_support_m: core * ratio,
                phi_core_rad: fuzzyloc_core::segment::phi_width(core, len),
                phi_support_rad: fuzzyloc_core::segment::phi_width(core * ratio, len),
                start,
                end,
                n_points: n,
                n_observations: 1,
                scans_since_seen: 0,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn lps_stays_bounded_and_well_formed(
        steps in prop::collection::vec(
            (prop::collection::vec(arb_segment(), 0..25), -0.3f64..0.3, -0.3f64..0.3, -0.5f64..0.5),
            1..30,
        ),
    ) {
        use fuzzyloc_core::lps::{LocalPerceptualState, LpsConfig};
        use fuzzyloc_core::odometry::Displacement;
        let cfg = LpsConfig { capacity: 16, ..LpsConfig::default() };
        let mut lps = LocalPerceptualState::new(cfg);
        let alloc = lps.buffer_capacity();
        for (segs, dx, dy, dth) in &steps {
            lps.predict(&Displacement { dx_m: *dx, dy_m: *dy, dtheta_rad: *dth }).unwrap();
            let r = lps.integrate(segs);
            prop_assert!(lps.segments().len() <= cfg.capacity);
            prop_assert_eq!(r.n_segments, lps.segments().len());
            prop_assert!(lps.wall_segments().len() <= lps.segments().len());
            for s in lps.segments() {
                prop_assert!(s.is_finite());
                prop_assert!(s.rho_m >= 0.0 && s.phi_rad > -PI && s.phi_rad <= PI);
                prop_assert!(s.rho_core_m >= 0.0 && s.rho_support_m >= s.rho_core_m);
                prop_assert!(s.n_points <= cfg.max_count);
                prop_assert!(s.scans_since_seen <= cfg.forget_after_scans);
                prop_assert!(s.rho_support_m <= cfg.forget_support_m);
                // Endpoints on the line, ordered along its direction.
                prop_assert!(s.line().signed_distance(s.start).abs() < 1e-6);
                prop_assert!(s.line().signed_distance(s.end).abs() < 1e-6);
                prop_assert!((s.end - s.start).dot(&s.line().direction()) >= 0.0);
            }
        }
        prop_assert_eq!(lps.buffer_capacity(), alloc);
    }
}
