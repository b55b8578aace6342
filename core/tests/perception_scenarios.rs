//! Scenario tests on synthetic laser scans: a room of walls, a ray caster ([`Map::cast_ray`]),
//! Gaussian range noise σ = 1 cm, a seeded RNG.

use std::f64::consts::PI;

use fuzzyloc_core::geometry::{angle_diff, NormalLine, Point2, Pose2};
use fuzzyloc_core::lps::{LocalPerceptualState, LpsConfig};
use fuzzyloc_core::map::{ray_segment, Clutter, Map, Wall};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::scan::{LaserMount, Scan};
use fuzzyloc_core::segment::{ExtractorConfig, FuzzySegment, SegmentExtractor};
use nalgebra::Vector2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const N_BEAMS: usize = 361;
const MAX_RANGE_M: f64 = 8.0;
const SIGMA_M: f64 = 0.01;

fn mount() -> LaserMount {
    Pose2::new(0.15, 0.0, 0.0)
}

/// A 6 m × 4 m room.
fn room() -> Map {
    Map::new(
        "room",
        vec![
            Wall::new(0.0, 0.0, 6.0, 0.0),
            Wall::new(6.0, 0.0, 6.0, 4.0),
            Wall::new(6.0, 4.0, 0.0, 4.0),
            Wall::new(0.0, 4.0, 0.0, 0.0),
        ],
    )
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
}

fn beam_angle(i: usize) -> f64 {
    -PI / 2.0 + i as f64 * PI / (N_BEAMS - 1) as f64
}

/// A 361-beam, 180° scan from `pose` (world frame), noisy ranges; misses are max range.
fn synthetic_scan(map: &Map, pose: &Pose2, rng: &mut ChaCha8Rng) -> Scan {
    let origin = pose.transform_point(Point2::new(mount().x_m, mount().y_m));
    let ranges = (0..N_BEAMS)
        .map(|i| {
            let a = pose.heading_rad + mount().heading_rad + beam_angle(i);
            match map.cast_ray(origin, a, MAX_RANGE_M, true) {
                Some(r) => (r + SIGMA_M * gaussian(rng)) as f32,
                None => MAX_RANGE_M as f32,
            }
        })
        .collect();
    Scan::from_ranges(0, -PI / 2.0, PI / (N_BEAMS - 1) as f64, MAX_RANGE_M, ranges)
}

/// Number of beams whose first hit is wall `w` (walls only).
fn beams_on_wall(map: &Map, pose: &Pose2, w: usize) -> usize {
    let origin = pose.transform_point(Point2::new(mount().x_m, mount().y_m));
    (0..N_BEAMS)
        .filter(|&i| {
            let a = pose.heading_rad + beam_angle(i);
            let dir = Vector2::new(a.cos(), a.sin());
            let best = map
                .walls
                .iter()
                .enumerate()
                .filter_map(|(k, wall)| ray_segment(origin, dir, wall.a, wall.b).map(|t| (k, t)))
                .min_by(|x, y| x.1.total_cmp(&y.1));
            matches!(best, Some((k, t)) if k == w && t < MAX_RANGE_M)
        })
        .count()
}

/// The wall's line in the robot frame at `pose`.
fn wall_in_robot_frame(wall: &Wall, pose: &Pose2) -> NormalLine {
    wall.line().in_frame(pose)
}

fn matches_line(s: &FuzzySegment, l: &NormalLine, tol_rho_m: f64, tol_phi_rad: f64) -> bool {
    (s.rho_m - l.rho_m).abs() < tol_rho_m && angle_diff(s.phi_rad, l.phi_rad).abs() < tol_phi_rad
}

#[test]
fn every_visible_wall_is_found_within_2cm_and_1deg() {
    let map = room();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut out = Vec::new();
    let poses = [
        Pose2::new(2.0, 1.5, 0.3),
        Pose2::new(4.5, 3.0, -2.5),
        Pose2::new(1.0, 1.0, PI / 2.0),
        Pose2::new(3.0, 2.0, PI),
        Pose2::new(5.2, 0.8, 2.2),
    ];
    let tol_rho = 0.02;
    let tol_phi = 1f64.to_radians();
    for pose in &poses {
        let scan = synthetic_scan(&map, pose, &mut rng);
        let report = ex.extract(&scan, &mount(), &mut out);
        assert_eq!(report.empty_reason, None, "{pose:?}");
        for (w, wall) in map.walls.iter().enumerate() {
            if beams_on_wall(&map, pose, w) < 20 {
                continue;
            }
            let line = wall_in_robot_frame(wall, pose);
            let found = out.iter().any(|s| matches_line(s, &line, tol_rho, tol_phi));
            assert!(
                found,
                "wall {w} not found from {pose:?}: {line:?} vs {out:#?}"
            );
        }
        // No spurious segment: every segment lies on some wall.
        for s in &out {
            let on_wall = map
                .walls
                .iter()
                .any(|w| matches_line(s, &wall_in_robot_frame(w, pose), tol_rho, tol_phi));
            assert!(on_wall, "spurious segment from {pose:?}: {s:?}");
            assert!(s.rho_support_m < 0.1 && s.rho_core_m < s.rho_support_m);
        }
    }
}

#[test]
fn a_box_gives_short_segments_that_the_wall_filter_rejects() {
    let mut map = room();
    map.clutter.push(Clutter::Box {
        centre: Point2::new(4.0, 2.6),
        width_m: 0.6,
        height_m: 0.45,
        angle_rad: 0.2,
    });
    let box_edges = map.clutter[0].edges();
    let pose = Pose2::new(1.5, 1.5, 0.2);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut lps = LocalPerceptualState::new(LpsConfig::default());
    let mut out = Vec::new();
    let on_box = |s: &FuzzySegment| {
        box_edges
            .iter()
            .any(|e| matches_line(s, &wall_in_robot_frame(e, &pose), 0.03, 3f64.to_radians()))
    };
    let on_wall = |s: &FuzzySegment| {
        map.walls
            .iter()
            .any(|w| matches_line(s, &wall_in_robot_frame(w, &pose), 0.03, 2f64.to_radians()))
    };
    let mut saw_box = false;
    for _ in 0..4 {
        let scan = synthetic_scan(&map, &pose, &mut rng);
        ex.extract(&scan, &mount(), &mut out);
        saw_box |= out.iter().any(on_box);
        for s in out.iter().filter(|s| on_box(s)) {
            assert!(s.length_m() < 0.8, "box edge longer than its side: {s:?}");
        }
        lps.predict(&Displacement::ZERO).unwrap();
        lps.integrate(&out);
    }
    assert!(saw_box, "the box must be seen as segments");
    assert!(
        lps.segments().iter().any(on_box),
        "box segments are kept in the full LPS"
    );
    assert!(!lps.wall_segments().is_empty());
    for s in lps.wall_segments() {
        assert!(!on_box(s), "a box edge passed the wall filter: {s:?}");
        assert!(on_wall(s), "wall segment not on a wall: {s:?}");
    }
    // The walls in view pass the filter.
    for (w, wall) in map.walls.iter().enumerate() {
        if beams_on_wall(&map, &pose, w) < 60 {
            continue;
        }
        let line = wall_in_robot_frame(wall, &pose);
        assert!(
            lps.wall_segments()
                .iter()
                .any(|s| matches_line(s, &line, 0.03, 2f64.to_radians())),
            "wall {w} missing from the wall subset"
        );
    }
}

/// What a 50-scan drive through the room did to the LPS.
struct Drive {
    lps: LocalPerceptualState,
    extractor_capacity: usize,
    final_pose: Pose2,
    /// Most LPS segments on one wall at any scan (1 = no duplicate ever).
    max_per_wall: usize,
    /// LPS segments on no wall (or on several), summed over scans.
    n_off_wall: usize,
    /// The same, among the wall-filtered segments (what the localizer sees).
    n_off_wall_filtered: usize,
    /// Whether a wall's observation count ever fell.
    count_fell: bool,
    last_obs: [u32; 4],
    max_support_m: f64,
    max_len: usize,
}

/// Drives 50 scans along +x with a gentle weave; odometry gets Gaussian noise per step.
fn drive_fifty(noise_xy_m: f64, noise_heading_deg: f64, cfg: LpsConfig, seed: u64) -> Drive {
    let map = room();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut lps = LocalPerceptualState::new(cfg);
    let mut out = Vec::new();
    let mut prev = Pose2::new(1.0, 1.8, 0.0);
    let mut d = Drive {
        lps: LocalPerceptualState::new(cfg),
        extractor_capacity: 0,
        final_pose: prev,
        max_per_wall: 0,
        n_off_wall: 0,
        n_off_wall_filtered: 0,
        count_fell: false,
        last_obs: [0; 4],
        max_support_m: 0.0,
        max_len: 0,
    };
    let tol_phi = 4f64.to_radians();
    for k in 0..50 {
        let pose = Pose2::new(
            1.0 + 0.05 * k as f64,
            1.8 + 0.3 * (0.15 * k as f64).sin(),
            0.25 * (0.1 * k as f64).sin(),
        );
        let truth = Displacement::between(&prev, &pose);
        let noisy = Displacement {
            dx_m: truth.dx_m + noise_xy_m * gaussian(&mut rng),
            dy_m: truth.dy_m + noise_xy_m * gaussian(&mut rng),
            dtheta_rad: truth.dtheta_rad + noise_heading_deg.to_radians() * gaussian(&mut rng),
        };
        prev = pose;
        if k > 0 {
            lps.predict(&noisy).unwrap();
        }
        let scan = synthetic_scan(&map, &pose, &mut rng);
        ex.extract(&scan, &mount(), &mut out);
        lps.integrate(&out);
        d.max_len = d.max_len.max(lps.segments().len());
        let mut per_wall = [0usize; 4];
        for s in lps.segments() {
            d.max_support_m = d.max_support_m.max(s.rho_support_m);
            let hits: Vec<usize> = (0..4)
                .filter(|&w| {
                    matches_line(s, &wall_in_robot_frame(&map.walls[w], &pose), 0.08, tol_phi)
                })
                .collect();
            if hits.len() == 1 {
                per_wall[hits[0]] += 1;
            } else {
                d.n_off_wall += 1;
            }
        }
        d.max_per_wall = d.max_per_wall.max(*per_wall.iter().max().unwrap());
        for s in lps.wall_segments() {
            let on = (0..4).any(|w| {
                matches_line(s, &wall_in_robot_frame(&map.walls[w], &pose), 0.08, tol_phi)
            });
            d.n_off_wall_filtered += usize::from(!on);
        }
        for (w, last) in d.last_obs.iter_mut().enumerate() {
            let line = wall_in_robot_frame(&map.walls[w], &pose);
            if let Some(s) = lps
                .segments()
                .iter()
                .find(|s| matches_line(s, &line, 0.08, tol_phi))
            {
                d.count_fell |= s.n_observations < *last;
                *last = s.n_observations;
            }
        }
    }
    d.lps = lps;
    d.extractor_capacity = ex.buffer_capacity();
    d.final_pose = prev;
    d
}

#[test]
fn fifty_scans_with_noisy_odometry_keep_one_segment_per_wall() {
    let cfg = LpsConfig::default();
    let alloc = LocalPerceptualState::new(cfg).buffer_capacity();
    let ex_alloc = SegmentExtractor::new(ExtractorConfig::default()).buffer_capacity();
    // σ = 5 mm and 0.5° per 5 cm step.
    let d = drive_fifty(0.005, 0.5, cfg, 2024);
    assert_eq!(d.max_per_wall, 1, "a wall had duplicate segments");
    assert_eq!(d.n_off_wall, 0, "segments on no wall");
    assert_eq!(d.n_off_wall_filtered, 0);
    assert!(!d.count_fell);
    assert!(d.max_len <= cfg.capacity);
    // Walls in view all along (right, bottom, top) were fused at every scan; the one behind never.
    assert!(d.last_obs[1] >= 45, "{:?}", d.last_obs);
    assert!(
        d.last_obs[0] >= 40 && d.last_obs[2] >= 40,
        "{:?}",
        d.last_obs
    );
    assert_eq!(d.last_obs[3], 0);
    // Widths stay bounded (motion growth balanced by fusion).
    assert!(d.max_support_m < 0.15, "max ρ support {}", d.max_support_m);
    // The fused walls stay accurate and feed the wall filter.
    let map = room();
    for w in 0..3 {
        let line = wall_in_robot_frame(&map.walls[w], &d.final_pose);
        let s = d
            .lps
            .wall_segments()
            .iter()
            .find(|s| matches_line(s, &line, 0.03, 1.5f64.to_radians()));
        assert!(
            s.is_some(),
            "wall {w} not in the wall subset within 3 cm / 1.5°"
        );
        assert_eq!(s.unwrap().n_points, cfg.max_count);
    }
    assert_eq!(d.lps.buffer_capacity(), alloc, "the LPS must not grow");
    assert_eq!(
        d.extractor_capacity, ex_alloc,
        "361-beam scans fit the preallocated buffers"
    );
}

#[test]
fn harsh_odometry_needs_the_supersede_rule() {
    // σ = 2 cm and 2° per 5 cm step: heading errors beyond the φ widths of long walls.
    let with = drive_fifty(0.02, 2.0, LpsConfig::default(), 77);
    assert_eq!(with.max_per_wall, 1, "duplicates despite supersede");
    // Short corner fragments may appear for a scan; none reaches the localizer.
    assert_eq!(with.n_off_wall_filtered, 0);
    assert!(with.last_obs[1] >= 45, "{:?}", with.last_obs);
    let without = drive_fifty(
        0.02,
        2.0,
        LpsConfig {
            supersede: false,
            ..LpsConfig::default()
        },
        77,
    );
    assert!(
        without.max_per_wall >= 2,
        "plain matching keeps stale duplicates here"
    );
}
