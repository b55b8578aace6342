//! Scan-to-LPS registration: the odometry error between two scans recovered from the walls
//! both see, within the odometry's noise (refined), beyond it (overruled), and not at all
//! where the walls do not constrain it.

use fuzzyloc_core::geometry::{NormalLine, Point2, Pose2};
use fuzzyloc_core::grid::{GridConfig, PredictConfig};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::registration::{
    OdometryPrior, Registrar, RegistrationConfig, Verdict, OVERRULE_MARGIN,
};
use fuzzyloc_core::segment::FuzzySegment;

/// A wall from `a` to `b` (world metres) as a fuzzy segment seen from `frame`, with a
/// segment's typical core widths (1 cm in ρ, 0.3° in φ).
fn seen_from(frame: &Pose2, a: (f64, f64), b: (f64, f64)) -> FuzzySegment {
    let p = frame.inverse_transform_point(Point2::new(a.0, a.1));
    let q = frame.inverse_transform_point(Point2::new(b.0, b.1));
    let line = NormalLine::through(p, q);
    // Endpoints ordered along the line direction, as the extractor writes them.
    let (start, end) = if (q - p).dot(&line.direction()) >= 0.0 {
        (p, q)
    } else {
        (q, p)
    };
    FuzzySegment {
        rho_m: line.rho_m,
        phi_rad: line.phi_rad,
        rho_core_m: 0.01,
        rho_support_m: 0.05,
        phi_core_rad: 0.3f64.to_radians(),
        phi_support_rad: 2f64.to_radians(),
        start,
        end,
        n_points: 40,
        n_observations: 1,
        scans_since_seen: 0,
    }
}

/// A wall between two points, world metres.
type Wall = ((f64, f64), (f64, f64));

/// A 6 m × 4 m room around the origin.
const ROOM: [Wall; 4] = [
    ((-3.0, -2.0), (3.0, -2.0)),
    ((3.0, -2.0), (3.0, 2.0)),
    ((3.0, 2.0), (-3.0, 2.0)),
    ((-3.0, 2.0), (-3.0, -2.0)),
];

/// Walls seen from the predicted pose (the carried segments) and from the true pose
/// `predicted ∘ error` (the fresh ones).
fn views(
    walls: &[Wall],
    predicted: Pose2,
    error: Displacement,
) -> (Vec<FuzzySegment>, Vec<FuzzySegment>) {
    let truth = predicted.compose(&error.as_pose());
    let carried = walls.iter().map(|&(a, b)| seen_from(&predicted, a, b));
    let fresh = walls.iter().map(|&(a, b)| seen_from(&truth, a, b));
    (carried.collect(), fresh.collect())
}

/// A grid motion model: blur per metre and per radian, heading growth per radian and per metre.
fn motion(
    blur_per_m: f64,
    blur_per_rad: f64,
    growth_per_rad: f64,
    growth_per_m: f64,
) -> GridConfig {
    let mut g = GridConfig::default();
    g.predict = PredictConfig {
        blur_per_m,
        blur_per_rad,
        heading_growth_per_rad: growth_per_rad,
        heading_growth_per_m: growth_per_m,
        ..g.predict
    };
    g
}

fn prior(translation_m: f64, rotation_deg: f64) -> OdometryPrior {
    OdometryPrior {
        sigma_translation_m: translation_m,
        sigma_rotation_rad: rotation_deg.to_radians(),
    }
}

fn registrar() -> Registrar {
    Registrar::new(RegistrationConfig::default(), 64, 256)
}

fn error(dx_m: f64, dy_m: f64, dtheta_deg: f64) -> Displacement {
    Displacement {
        dx_m,
        dy_m,
        dtheta_rad: dtheta_deg.to_radians(),
    }
}

#[test]
fn an_error_within_the_odometry_noise_is_refined_away() {
    let predicted = Pose2::new(0.4, -0.3, 0.5);
    let e = error(0.08, -0.05, 3.0);
    let (carried, fresh) = views(&ROOM, predicted, e);
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!(r.verdict, Verdict::Refined);
    assert_eq!(r.n_explained_refined, 4);
    let c = r
        .correction
        .expect("four walls constrain the whole increment");
    // The prior pulls toward the odometry by its share of the information: ~1 % here.
    assert!(
        (c.dx_m - e.dx_m).abs() < 2e-3,
        "dx {} vs {}",
        c.dx_m,
        e.dx_m
    );
    assert!(
        (c.dy_m - e.dy_m).abs() < 2e-3,
        "dy {} vs {}",
        c.dy_m,
        e.dy_m
    );
    let dtheta_err_deg = (c.dtheta_rad - e.dtheta_rad).to_degrees();
    assert!(dtheta_err_deg.abs() < 0.05, "dθ off by {dtheta_err_deg}°");
}

#[test]
fn no_error_gives_a_null_correction() {
    let (carried, fresh) = views(&ROOM, Pose2::new(1.0, 0.5, -2.0), error(0.0, 0.0, 0.0));
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    let c = r.correction.unwrap();
    assert_eq!(r.verdict, Verdict::Refined);
    assert!(
        c.translation_m() < 1e-9 && c.dtheta_rad.abs() < 1e-9,
        "{c:?}"
    );
}

#[test]
fn a_corridor_leaves_its_axis_to_the_odometry() {
    // Two long walls along x: they say nothing about motion along the corridor.
    let corridor = [((-5.0, -1.0), (5.0, -1.0)), ((5.0, 1.0), (-5.0, 1.0))];
    let e = error(0.2, 0.03, 1.0);
    let (carried, fresh) = views(&corridor, Pose2::new(0.0, 0.0, 0.0), e);
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    let c = r
        .correction
        .expect("two walls constrain rotation and the cross axis");
    assert!(c.dx_m.abs() < 1e-6, "along-axis correction {} m", c.dx_m);
    // The cross-axis error is measured (n·e, with n the carried wall's normal).
    assert!(
        (c.dy_m - e.dy_m).abs() < 3e-3,
        "dy {} vs {}",
        c.dy_m,
        e.dy_m
    );
    assert!((c.dtheta_rad - e.dtheta_rad).to_degrees().abs() < 0.05);
}

#[test]
fn a_slip_beyond_the_noise_is_overruled_by_the_scan() {
    // 8° of rotation error against a prior of 0.5°: the refined hypothesis finds no pair
    // within 3σ, the scan's own rotation explains all four walls.
    let e = error(0.03, 0.02, 8.0);
    let (carried, fresh) = views(&ROOM, Pose2::new(0.2, 0.1, 1.0), e);
    let r = registrar().register(&carried, &fresh, &prior(0.05, 0.5));
    assert_eq!(r.verdict, Verdict::Overruled);
    assert!(r.n_explained_free >= r.n_explained_refined + OVERRULE_MARGIN);
    let c = r.correction.unwrap();
    assert!((c.dtheta_rad - e.dtheta_rad).to_degrees().abs() < 0.1);
    assert!(
        (c.dx_m - e.dx_m).abs() < 5e-3 && (c.dy_m - e.dy_m).abs() < 5e-3,
        "{c:?}"
    );
}

#[test]
fn a_door_leaf_does_not_move_the_rotation() {
    // The room's walls agree on 1°; a door leaf beside the right wall, 7° off it in the fresh
    // scan only, pairs with that wall 8° off: outside the refined rotation's 3σ gate at a 2°
    // prior, and outvoted in the scan's own rotation mode, so neither hypothesis moves. (At a
    // 3° prior it would lie inside the gate and pull the refined mean: a known limit.)
    let predicted = Pose2::new(0.0, 0.0, 0.0);
    let e = error(0.02, 0.0, 1.0);
    let (carried, mut fresh) = views(&ROOM, predicted, e);
    let truth = predicted.compose(&e.as_pose());
    let c = (2.85f64, 0.0f64);
    let (s, co) = 7f64.to_radians().sin_cos();
    let (h, w) = (0.9, 0.9 * s / co);
    fresh.push(seen_from(&truth, (c.0 - w, c.1 - h), (c.0 + w, c.1 + h)));
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!(r.n_pairs, 5, "the leaf pairs with the right wall");
    assert_eq!(r.verdict, Verdict::Refined);
    let got = r.correction.unwrap();
    assert!(
        (got.dtheta_rad - e.dtheta_rad).to_degrees().abs() < 0.1,
        "{got:?}"
    );
    assert!((got.dx_m - e.dx_m).abs() < 5e-3, "{got:?}");
}

#[test]
fn a_line_passing_over_the_robot_still_pairs() {
    // A wall whose line runs 2 cm from the predicted pose and 3 cm past the true one on the
    // other side: its normal flips between the frames (ρ ≥ 0), and it still constrains x.
    let walls = [((0.02, -3.0), (0.02, 3.0)), ((-3.0, 2.0), (3.0, 2.0))];
    let e = error(0.05, 0.0, 0.5);
    let (carried, fresh) = views(&walls, Pose2::new(0.0, 0.0, 0.0), e);
    assert!(
        (carried[0].phi_rad - fresh[0].phi_rad).abs() > 3.0,
        "the normal flipped"
    );
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    let c = r.correction.expect("both walls pair");
    assert!((c.dx_m - e.dx_m).abs() < 3e-3, "{c:?}");
}

#[test]
fn too_little_evidence_leaves_the_odometry() {
    let (carried, fresh) = views(&ROOM[..1], Pose2::new(0.0, 0.0, 0.0), error(0.0, 0.05, 1.0));
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!((r.verdict, r.correction), (Verdict::NoEvidence, None));
    // Short segments do not count.
    let short = [((0.0, -2.0), (0.4, -2.0)), ((3.0, 0.0), (3.0, 0.4))];
    let (carried, fresh) = views(&short, Pose2::new(0.0, 0.0, 0.0), error(0.0, 0.05, 1.0));
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!((r.n_pairs, r.correction), (0, None));
    // Nor do walls moved beyond the gates (here 20° of rotation).
    let (carried, fresh) = views(&ROOM, Pose2::new(0.0, 0.0, 0.0), error(0.0, 0.0, 20.0));
    let r = registrar().register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!((r.n_pairs, r.correction), (0, None));
}

#[test]
fn disabled_registration_never_corrects() {
    let cfg = RegistrationConfig {
        enabled: false,
        ..RegistrationConfig::default()
    };
    let (carried, fresh) = views(&ROOM, Pose2::new(0.0, 0.0, 0.0), error(0.05, 0.0, 2.0));
    let r = Registrar::new(cfg, 64, 256).register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!(
        (r.verdict, r.correction, r.n_pairs),
        (Verdict::NoEvidence, None, 0)
    );
}

#[test]
fn buffers_never_grow_with_the_input() {
    let mut reg = Registrar::new(RegistrationConfig::default(), 8, 64);
    let before = reg.buffer_capacity();
    // 40 copies of the room: far more fresh segments and pairs than the buffers hold.
    let walls: Vec<_> = ROOM.iter().copied().cycle().take(160).collect();
    let (carried, fresh) = views(&walls, Pose2::new(0.0, 0.0, 0.0), error(0.01, 0.0, 0.5));
    let r = reg.register(&carried, &fresh, &prior(0.05, 2.0));
    assert_eq!(reg.buffer_capacity(), before);
    assert_eq!(r.n_pairs, 64, "the pair buffer fills and decides");
    // 40 pairs of the first fresh wall, 24 of the second: two walls explained.
    assert_eq!(r.n_explained_refined, 2);
    assert!(r.correction.is_some());
}

#[test]
fn the_prior_is_the_motion_model_of_the_increment() {
    let grid = motion(0.1, 0.05, 0.2, 0.03);
    // A standing robot's zero increment is known exactly (up to a numerical floor).
    let still = OdometryPrior::from_motion(&Displacement::ZERO, &grid);
    assert!(still.sigma_translation_m <= 1e-6 && still.sigma_translation_m > 0.0);
    assert!(still.sigma_rotation_rad <= 1e-6 && still.sigma_rotation_rad > 0.0);
    let d = Displacement {
        dx_m: 0.3,
        dy_m: 0.4,
        dtheta_rad: 0.2,
    };
    let p = OdometryPrior::from_motion(&d, &grid);
    assert!((p.sigma_translation_m - 0.5 * (0.1 * 0.5 + 0.05 * 0.2)).abs() < 1e-12);
    assert!((p.sigma_rotation_rad - 0.5 * (0.2 * 0.2 + 0.03 * 0.5)).abs() < 1e-12);
}

#[test]
fn bad_parameters_are_named() {
    let d = RegistrationConfig::default();
    assert!(d.validate().is_ok());
    let cases = [
        (
            RegistrationConfig {
                max_angle_rad: 90f64.to_radians(),
                ..d
            },
            "max_angle_rad",
        ),
        (
            RegistrationConfig {
                inlier_angle_rad: 0.0,
                ..d
            },
            "inlier_angle_rad",
        ),
        (
            RegistrationConfig {
                max_offset_m: f64::NAN,
                ..d
            },
            "max_offset_m",
        ),
        (
            RegistrationConfig {
                min_length_m: -1.0,
                ..d
            },
            "min_length_m",
        ),
        (RegistrationConfig { min_pairs: 0, ..d }, "min_pairs"),
    ];
    for (cfg, name) in cases {
        assert_eq!(cfg.validate().unwrap_err().name, name);
    }
}

#[test]
fn a_standing_robot_keeps_its_zero_increment() {
    // The scan differs by a fraction of a segment's precision (its noise, not motion): the
    // prior of a zero increment holds the correction at zero.
    let (carried, fresh) = views(&ROOM, Pose2::new(0.3, 0.2, 0.4), error(0.002, -0.001, 0.1));
    let still = OdometryPrior::from_motion(&Displacement::ZERO, &motion(0.1, 0.05, 0.3, 0.035));
    let r = registrar().register(&carried, &fresh, &still);
    assert_eq!(r.verdict, Verdict::Refined);
    let c = r.correction.unwrap();
    assert!(
        c.translation_m() < 1e-6 && c.dtheta_rad.abs() < 1e-6,
        "{c:?}"
    );
}
