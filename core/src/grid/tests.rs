//! Unit and property tests of the grid. Scenario tests with the simulated
//! laser live in `core/tests/localization*.rs`.

use super::*;
use crate::geometry::Point2;
use crate::map::Wall;
use proptest::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};

fn room(w: f64, h: f64) -> Map {
    Map::new(
        "room",
        vec![
            Wall::new(0.0, 0.0, w, 0.0),
            Wall::new(w, 0.0, w, h),
            Wall::new(w, h, 0.0, h),
            Wall::new(0.0, h, 0.0, 0.0),
        ],
    )
}

/// Two 4 × 4 m rooms side by side, sharing the wall x = 4.
fn two_rooms() -> Map {
    let mut m = room(8.0, 4.0);
    m.walls.push(Wall::new(4.0, 0.0, 4.0, 4.0));
    m
}

/// A confident belief facing +x (core 0.1 rad, support 1 rad) above the height `b`.
fn facing_east(b: f32) -> HeadingTrap {
    HeadingTrap {
        h: 1.0,
        c: 0.0,
        core: 0.1,
        support: 1.0,
        b,
    }
}

fn grid(map: &Map) -> PossibilityGrid {
    PossibilityGrid::new(map, &GridConfig::default()).unwrap()
}

/// The sensor model's own shape shows without the discount: every cell it does not explain
/// goes to the floor (the paper's update).
fn undiscounted() -> GridConfig {
    GridConfig {
        discount: WallDiscount::NONE,
        ..Default::default()
    }
}

fn est(g: &mut PossibilityGrid) -> Estimate {
    let mut e = Estimate {
        hypotheses: Vec::with_capacity(MAX_HYPOTHESES),
        ..Default::default()
    };
    g.estimate(&mut e);
    e
}

/// Everything at the floor (the bias) except the given cells.
fn paint(g: &mut PossibilityGrid, cells: &[((f64, f64), HeadingTrap)]) {
    let bias = g.cfg.bias;
    paint_on_floor(g, bias, cells);
}

/// Everything at `floor` except the given cells.
fn paint_on_floor(g: &mut PossibilityGrid, floor: f32, cells: &[((f64, f64), HeadingTrap)]) {
    let inner = g.geom.inner;
    for r in inner.r0..inner.r1 {
        for c in inner.c0..inner.c1 {
            let i = r * g.geom.width + c;
            g.front.set_flat(i, floor);
            g.back.set_flat(i, floor);
        }
    }
    for &((x, y), t) in cells {
        let (c, r) = g.cell_at(x, y).unwrap();
        g.front.set(r * g.geom.width + c, t);
    }
    g.view.window = inner;
    g.view.active = Some(inner);
    g.view.floor_h = floor;
    g.view.force_full = true;
    g.rows.row_floor.fill(f32::NAN);
}

fn seg(rho: f64, phi: f64, half_len: f64) -> FuzzySegment {
    let n = Point2::new(rho * phi.cos(), rho * phi.sin());
    let t = crate::geometry::Vector2::new(-phi.sin(), phi.cos());
    FuzzySegment {
        rho_m: rho,
        phi_rad: phi,
        rho_core_m: 0.02,
        rho_support_m: 0.05,
        phi_core_rad: 0.01,
        phi_support_rad: 0.03,
        start: n - t * half_len,
        end: n + t * half_len,
        n_points: 100,
        n_observations: 3,
        scans_since_seen: 0,
    }
}

#[test]
fn too_many_cells_is_refused_with_the_numbers() {
    let cfg = GridConfig {
        build: GridBuild {
            max_cells: 1000,
            ..GridConfig::default().build.clone()
        },
        ..GridConfig::default()
    };
    let e = PossibilityGrid::new(&room(10.0, 10.0), &cfg).unwrap_err();
    match e {
        GridBuildError::TooManyCells { n_cells, max_cells } => {
            assert_eq!(max_cells, 1000);
            assert!(n_cells > 10_000, "{n_cells}");
        }
        other => panic!("{other:?}"),
    }
    assert!(e_string(&room(10.0, 10.0), cfg).contains("more than the configured maximum 1000"));
    let bad = GridConfig {
        build: GridBuild {
            cell_size_m: f64::NAN,
            ..GridConfig::default().build.clone()
        },
        ..GridConfig::default()
    };
    assert!(matches!(
        PossibilityGrid::new(&room(4.0, 3.0), &bad),
        Err(GridBuildError::InvalidParameter {
            name: "cell_size_m",
            ..
        })
    ));
    assert_eq!(
        PossibilityGrid::new(&Map::default(), &GridConfig::default()).unwrap_err(),
        GridBuildError::EmptyMap
    );
}

fn e_string(m: &Map, cfg: GridConfig) -> String {
    PossibilityGrid::new(m, &cfg).unwrap_err().to_string()
}

#[test]
fn geometry_and_ignorance() {
    let m = room(4.0, 3.0);
    let mut g = grid(&m);
    // 4 m + 2·0.3 m border at 0.1 m: 47 cells (centres from −0.3 to 4.3).
    assert_eq!(g.width(), 47);
    assert_eq!(g.height(), 37);
    assert!((g.origin_x_m() + 0.3).abs() < 1e-12 && (g.cell_size_m() - 0.1).abs() < 1e-12);
    let (cx, cy) = g.cell_centre(3, 3);
    assert!(cx.abs() < 1e-9 && cy.abs() < 1e-9);
    // G0 = 1 inside the map, floor on the border.
    assert_eq!(g.heights()[3 * 47 + 3], 1.0);
    assert_eq!(g.heights()[0], 0.01);
    assert_eq!(g.heights().len(), 47 * 37);
    let e = est(&mut g);
    assert!(e.focus < 0.01, "ignorance has no focus");
    println!("{:?}", e.pose);
    assert!(!e.localized);
    assert!((e.pose.x_m - 2.0).abs() < 0.01 && (e.pose.y_m - 1.5).abs() < 0.01);
}

#[test]
fn a_bright_cell_moves_by_plus_delta_in_world_coordinates() {
    for motion in [MotionModel::PerCell, MotionModel::GlobalShift] {
        let m = room(10.0, 8.0);
        let cfg = GridConfig {
            predict: PredictConfig {
                motion,
                blur_edge: 0.0,
                blur_per_m: 0.0,
                blur_per_rad: 0.0,
                ..GridConfig::default().predict.clone()
            },
            ..GridConfig::default()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        let heading = 30f64.to_radians();
        g.set_pose(3.0, 2.0, heading, 0.01, 0.05);
        paint(
            &mut g,
            &[(
                (3.0, 2.0),
                HeadingTrap {
                    h: 1.0,
                    c: heading as f32,
                    core: 0.1,
                    support: 0.5,
                    b: 0.01,
                },
            )],
        );
        g.motion.heading_ref_rad = heading;
        // 1.3 m forward and 0.2 m to the left in the robot frame, in several pieces.
        let d = Displacement {
            dx_m: 0.13,
            dy_m: 0.02,
            dtheta_rad: 0.0,
        };
        for _ in 0..10 {
            g.begin_scan();
            g.predict(&d);
            est(&mut g);
        }
        let e = est(&mut g);
        let (s, c) = heading.sin_cos();
        let (ex, ey) = (3.0 + c * 1.3 - s * 0.2, 2.0 + s * 1.3 + c * 0.2);
        assert_eq!(e.hypotheses.len(), 1, "{motion:?}");
        assert!(
            (e.pose.x_m - ex).abs() < 1e-4 && (e.pose.y_m - ey).abs() < 1e-4,
            "{motion:?} {:?} vs ({ex}, {ey})",
            e.pose
        );
        // The cell holding it is the one nearest to the moved position.
        let (col, row) = g.cell_at(ex, ey).unwrap();
        assert_eq!(g.cell(col, row).h, 1.0);
        assert!((e.pose.heading_rad - heading).abs() < 1e-5);
    }
}

#[test]
fn rotation_turns_every_heading_and_widens_it() {
    let m = room(6.0, 4.0);
    let mut g = grid(&m);
    g.set_pose(3.0, 2.0, 0.0, 0.3, 0.05);
    let before = g.cell(30 + 3, 20 + 3);
    g.begin_scan();
    g.predict(&Displacement {
        dx_m: 0.0,
        dy_m: 0.0,
        dtheta_rad: 0.5,
    });
    let after = g.cell(33, 23);
    assert!((after.c - 0.5).abs() < 1e-6);
    assert!(after.core > before.core && after.support > before.support);
    let growth = g.config().predict.heading_growth_per_rad as f32;
    assert!((after.core - before.core - growth * 0.5).abs() < 1e-5);
}

#[test]
fn small_motions_accumulate_and_are_never_dropped() {
    let m = room(6.0, 4.0);
    let cfg = GridConfig {
        predict: PredictConfig {
            step_translation_m: 0.05,
            blur_edge: 0.0,
            ..GridConfig::default().predict.clone()
        },
        ..GridConfig::default()
    };
    let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
    g.set_pose(2.0, 2.0, 0.0, 0.01, 0.05);
    paint(
        &mut g,
        &[(
            (2.0, 2.0),
            HeadingTrap {
                h: 1.0,
                c: 0.0,
                core: 0.1,
                support: 0.5,
                b: 0.01,
            },
        )],
    );
    let tiny = Displacement {
        dx_m: 0.004,
        dy_m: 0.0,
        dtheta_rad: 0.0,
    };
    let mut steps = 0;
    for _ in 0..250 {
        g.begin_scan();
        if g.predict(&tiny) {
            steps += 1;
        }
    }
    g.flush_pending();
    let e = est(&mut g);
    assert!((15..=20).contains(&steps), "{steps} steps of ≥ 5 cm");
    assert!(
        (e.pose.x_m - 3.0).abs() < 1e-3,
        "250 × 4 mm = 1 m: {}",
        e.pose.x_m
    );
}

/// The graded blur (module docs, predict): for a single bright cell it gives `exp(−d / decay)` at
/// city-block distance d within the reach (Chebyshev radius = the budget's whole cells), the
/// floor beyond it; `decay = inf` is the full-strength plateau.
#[test]
fn graded_blur_falls_with_the_city_block_distance_and_inf_is_the_plateau() {
    let m = room(6.0, 4.0);
    for decay in [2.0, 0.5, f64::INFINITY] {
        let g_m = GridConfig::default().build.cell_size_m;
        let n = 4usize;
        let cfg = GridConfig {
            predict: PredictConfig {
                // 4.5 cells of budget for a 0.5 rad turn: 4 whole dilations.
                blur_per_rad: (n as f64 + 0.5) * g_m / 0.5,
                blur_edge: 0.0,
                blur_per_m: 0.0,
                blur_decay_m: decay,
                ..GridConfig::default().predict.clone()
            },
            ..GridConfig::default()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        g.set_pose(3.0, 2.0, 0.0, 0.01, 0.05);
        let bright = HeadingTrap {
            h: 1.0,
            c: 0.0,
            core: 0.1,
            support: 0.5,
            b: 0.01,
        };
        paint(&mut g, &[((3.0, 2.0), bright)]);
        let (c0, r0) = g.cell_at(3.0, 2.0).unwrap();
        g.begin_scan();
        g.predict(&Displacement {
            dx_m: 0.0,
            dy_m: 0.0,
            dtheta_rad: 0.5,
        });
        let e = (-g_m / decay).exp() as f32;
        let bias = cfg.bias;
        for dr in -6i64..=6 {
            for dc in -6i64..=6 {
                let h = g
                    .cell((c0 as i64 + dc) as usize, (r0 as i64 + dr) as usize)
                    .h;
                let inside = dc.unsigned_abs() as usize <= n && dr.unsigned_abs() as usize <= n;
                let want = if inside {
                    e.powi((dc.abs() + dr.abs()) as i32).max(bias)
                } else {
                    bias
                };
                assert!(
                    (h - want).abs() < 1e-5,
                    "decay {decay}: ({dc}, {dr}) holds {h}, want {want}"
                );
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    #[test]
    fn dilation_is_monotone(dth in -0.5f64..0.5, blur in 0.0f64..0.5, edge in 0.0f32..0.99) {
        let m = room(5.0, 4.0);
        let cfg = GridConfig { predict: PredictConfig { blur_per_rad: blur, blur_edge: edge, ..GridConfig::default().predict.clone() }, ..GridConfig::default() };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        g.set_pose(2.5, 2.0, 1.0, 0.2, 0.1);
        paint(&mut g, &[
            ((2.5, 2.0), HeadingTrap { h: 1.0, c: 1.0, core: 0.2, support: 1.0, b: 0.01 }),
            ((1.0, 1.0), HeadingTrap { h: 0.6, c: 2.0, core: 0.3, support: 1.5, b: 0.2 }),
            ((1.1, 1.0), HeadingTrap { h: 0.4, c: 2.0, core: 0.3, support: 1.5, b: 0.1 }),
        ]);
        let before = g.heights().to_vec();
        g.begin_scan();
        // Pure rotation: nothing moves, so the dilation alone decides.
        g.predict(&Displacement { dx_m: 0.0, dy_m: 0.0, dtheta_rad: dth });
        g.flush_pending();
        for (i, (&a, &b)) in before.iter().zip(g.heights()).enumerate() {
            prop_assert!(b >= a, "cell {} fell from {} to {}", i, a, b);
        }
        for (&h, &b) in g.heights().iter().zip(g.biases()) {
            prop_assert!(b <= h && b >= 0.01 && h <= 1.0);
        }
    }
}

/// The separable dilation computed the plain way, from a copy into fresh buffers: each cell
/// takes all fields of the first strictly greatest of itself, then the left/upper and the
/// right/lower neighbour (weighted by `e`), `b` the maximum weighted bias, flat when they meet.
fn reference_dilation(src: &Cells, win: Rect, w: usize, e: f32, floor_h: f32) -> Cells {
    let mut cur = src.clone();
    for pass in 0..2 {
        let prev = cur.clone();
        let active = |r: usize| (win.c0..win.c1).any(|c| prev.h[r * w + c] > floor_h + 1e-6);
        for r in win.r0..win.r1 {
            let busy = if pass == 0 {
                active(r)
            } else {
                active(r) || (r > win.r0 && active(r - 1)) || (r + 1 < win.r1 && active(r + 1))
            };
            if !busy {
                continue;
            }
            for c in win.c0..win.c1 {
                let i = r * w + c;
                let n: [Option<usize>; 2] = if pass == 0 {
                    [(c > win.c0).then(|| i - 1), (c + 1 < win.c1).then(|| i + 1)]
                } else {
                    [(r > win.r0).then(|| i - w), (r + 1 < win.r1).then(|| i + w)]
                };
                let (mut best, mut hb, mut bb) = (i, prev.h[i], prev.b[i]);
                for j in n.into_iter().flatten() {
                    if e * prev.h[j] > hb {
                        hb = e * prev.h[j];
                        best = j;
                    }
                    bb = bb.max(e * prev.b[j]);
                }
                cur.set(i, prev.get(best));
                cur.ox[i] = prev.ox[best];
                cur.oy[i] = prev.oy[best];
                let b = bb.min(hb);
                if hb - b <= 1e-6 {
                    cur.set(i, HeadingTrap::flat(hb));
                } else {
                    cur.h[i] = hb;
                    cur.b[i] = b;
                }
            }
        }
    }
    cur
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
    /// In place, in bands on the pool, with copies of the rows it still needs: the same bits as
    /// the plain computation, for a window that cuts bands and rows and for 1 or 3 threads.
    #[test]
    fn the_in_place_dilation_equals_the_plain_one(
        seed in 0u64..1_000_000,
        e in 0.05f32..0.99,
        threads in prop::sample::select(vec![1usize, 3]),
        margin in 0usize..40,
    ) {
        // 16 × 14 m at 0.1 m: about 23 k cells (the pool runs), five bands of rows.
        let m = room(16.0, 14.0);
        let cfg = GridConfig { threads, ..Default::default() };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        let mut x = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut rnd = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32
        };
        let inner = g.geom.inner;
        let w = g.geom.width;
        for r in inner.r0..inner.r1 {
            for c in inner.c0..inner.c1 {
                let i = r * w + c;
                // Floor rows and patches, flat cells and heading trapezoids, and stripes of
                // equal heights, where two neighbours tie and which one wins is part of the
                // result (rows: up before down; columns: left before right).
                // Whole floor stripes too: a busy row, floor rows, a busy row again (the
                // pass across rows then reads the previous busy row's originals in place).
                let t = if (r / 7 + c / 9) % 3 == 0 || r % 11 < 3 || rnd() < 0.3 {
                    HeadingTrap::flat(0.01)
                } else if (r / 6 + c / 6) % 4 == 1 {
                    let low = if (r / 6) % 2 == 0 { r % 2 == 0 } else { c % 2 == 0 };
                    let h = if low { 0.3 } else { 0.9 };
                    HeadingTrap { h, c: std::f32::consts::TAU * rnd(), core: 1.0, support: 2.0, b: 0.01 }
                        .clamped(0.01)
                } else if rnd() < 0.2 {
                    HeadingTrap::flat(0.01 + 0.99 * rnd())
                } else {
                    let h = 0.02 + 0.98 * rnd();
                    let core = 6.0 * rnd();
                    HeadingTrap { h, c: std::f32::consts::TAU * rnd(), core, support: core + 0.3 * rnd(), b: 0.01 + 0.5 * rnd() * (h - 0.01) }
                        .clamped(0.01)
                };
                g.front.set(i, t);
                g.front.ox[i] = rnd() - 0.5;
                g.front.oy[i] = rnd() - 0.5;
            }
        }
        let win = Rect {
            c0: inner.c0 + margin / 2,
            c1: inner.c1 - margin,
            r0: inner.r0 + margin,
            r1: inner.r1 - margin / 3,
        };
        g.view.window = win;
        g.view.floor_h = 0.01;
        // Twice: the second pass starts from the first one's in-place result.
        let once = reference_dilation(&g.front, win, w, e, g.view.floor_h);
        let want = reference_dilation(&once, win, w, e, g.view.floor_h);
        g.dilate(e);
        g.dilate(e);
        for (name, a, b) in [
            ("h", &g.front.h, &want.h), ("c", &g.front.c, &want.c), ("core", &g.front.core, &want.core),
            ("support", &g.front.sup, &want.sup), ("b", &g.front.b, &want.b),
            ("ox", &g.front.ox, &want.ox), ("oy", &g.front.oy, &want.oy),
        ] {
            let bad = a.iter().zip(b).position(|(p, q)| p.to_bits() != q.to_bits());
            prop_assert!(bad.is_none(), "{}: first difference at cell {:?}", name, bad);
        }
    }
}

#[test]
fn two_symmetric_blobs_give_two_hypotheses_and_low_focus() {
    let m = room(10.0, 4.0);
    let mut g = grid(&m);
    let t = HeadingTrap {
        h: 1.0,
        c: 0.5,
        core: 0.2,
        support: 1.0,
        b: 0.01,
    };
    let mut cells = Vec::new();
    for dx in [-0.1, 0.0, 0.1] {
        for dy in [-0.1, 0.0, 0.1] {
            cells.push(((2.0 + dx, 1.0 + dy), t));
            cells.push(((8.0 + dx, 3.0 + dy), t));
        }
    }
    paint(&mut g, &cells);
    let e = est(&mut g);
    assert_eq!(e.hypotheses.len(), 2);
    for h in &e.hypotheses {
        assert_eq!(h.n_cells, 9);
        let near_a = (h.x_m - 2.0).abs() < 1e-6 && (h.y_m - 1.0).abs() < 1e-6;
        let near_b = (h.x_m - 8.0).abs() < 1e-6 && (h.y_m - 3.0).abs() < 1e-6;
        assert!(near_a || near_b, "{h:?}");
    }
    // The pose is the best hypothesis's (equal peaks and sizes: the first in scan order), not
    // the CoG between them, where nothing is.
    assert!((e.pose.x_m - 2.0).abs() < 1e-6 && (e.pose.y_m - 1.0).abs() < 1e-6);
    let mut paper = g.clone();
    paper.cfg.estimate.pose_from_best_hypothesis = false;
    let e_paper = est(&mut paper);
    assert!((e_paper.pose.x_m - 5.0).abs() < 1e-6 && (e_paper.pose.y_m - 2.0).abs() < 1e-6);
    assert!(!e.localized);
    let two = e.focus;
    // One blob alone: high focus, localized.
    paint(
        &mut g,
        &cells
            .iter()
            .copied()
            .filter(|c| c.0 .0 < 5.0)
            .collect::<Vec<_>>(),
    );
    let one = est(&mut g);
    assert_eq!(one.hypotheses.len(), 1);
    assert!(
        two < 0.7 && one.focus > 0.99,
        "focus two {two}, one {}",
        one.focus
    );
    assert!(one.localized);
}

#[test]
fn observation_makes_a_band_at_the_segment_distance_on_both_sides_of_walls() {
    // Two rooms sharing a wall at x = 4: the shared wall is seen from both sides.
    let m = two_rooms();
    let mut g = PossibilityGrid::new(&m, &undiscounted()).unwrap();
    g.begin_scan();
    // A wall straight ahead (φ = 0) at 1.5 m, 1 m long.
    let out = g.observe(&seg(1.5, 0.0, 0.5));
    assert!(matches!(out, ObserveOutcome::Applied { .. }), "{out:?}");
    let e = est(&mut g);
    // Cells 1.5 m from x = 4 on the left (heading 0) and on the right (heading π), and from
    // the outer walls x = 8 (heading 0) and x = 0 (heading π).
    for (x, heading) in [(2.5, 0.0), (5.5, PI), (6.5, 0.0), (1.5, PI)] {
        let (c, r) = g.cell_at(x, 2.0).unwrap();
        let t = g.cell(c, r);
        assert_eq!(t.h, 1.0, "x = {x}");
        assert!(
            crate::geometry::angle_diff(t.c as f64, heading).abs() < 0.02,
            "x = {x}: {}",
            t.c
        );
    }
    // Far from every band: the floor.
    let (c, r) = g.cell_at(2.0, 2.0).unwrap();
    assert!(g.cell(c, r).h < 0.02);
    // A wall 1.5 m away along y exists too (y = 0 and y = 4 from y = 1.5 / 2.5), with the
    // heading turned by ±90°.
    let (c, r) = g.cell_at(3.0, 1.5).unwrap();
    let t = g.cell(c, r);
    assert_eq!(t.h, 1.0);
    assert!(crate::geometry::angle_diff(t.c as f64, -FRAC_PI_2).abs() < 0.02);
    // A single segment is ambiguous: the bands cover the whole building.
    assert!(!e.localized && e.focus < 0.5, "{} {}", e.localized, e.focus);
    // The band follows the segment's trapezoid: full at the core, floor beyond the support.
    let (c, r) = g.cell_at(2.3, 2.0).unwrap();
    assert!(g.cell(c, r).h < 0.02, "0.2 m off the band");
}

#[test]
fn the_along_wall_test_needs_the_configured_fraction_of_the_segment_on_the_wall() {
    let m = two_rooms();
    // Segments 1.5 m ahead of a cell at (2.5, 2.0) facing the 4 m divider x = 4: at most
    // 4 m + 2 × 0.5 m tolerance of a segment can lie on that wall. (fraction, half length,
    // matched): the strict [PAPER] test (1.0) refuses a 6 m segment; the default 0.7 takes it
    // (an LPS union that spans a door); a 12 m segment needs 0.3 × 12 = 3.6 m on the wall.
    let cases = [
        (1.0, 3.0, false),
        (0.7, 3.0, true),
        (1.0, 1.5, true),
        (0.5, 6.0, false),
        (0.3, 6.0, true),
    ];
    for (fraction, half_len, matched) in cases {
        let cfg = GridConfig {
            observe: ObserveConfig {
                along_min_fraction: fraction,
                ..undiscounted().observe.clone()
            },
            ..undiscounted()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        g.begin_scan();
        g.observe(&seg(1.5, 0.0, half_len));
        let (c, r) = g.cell_at(2.5, 2.0).unwrap();
        let h = g.cell(c, r).h;
        assert_eq!(
            h == 1.0,
            matched,
            "fraction {fraction}, {} m segment: h = {h}",
            2.0 * half_len
        );
        if !matched {
            assert!(h < 0.02, "fraction {fraction}: h = {h}");
        }
        // The cell 1.5 m below y = 4, facing it, holds every one of these segments.
        let (c, r) = g.cell_at(4.0, 2.5).unwrap();
        assert_eq!(g.cell(c, r).h, 1.0, "fraction {fraction}, below y = 4");
    }
}

#[test]
fn the_maps_uncertainty_widens_the_band_by_as_much() {
    // From ignorance, a segment 1.5 m ahead: cells 1.5 m from the divider x = 4 are full.
    // 0.2 m off the band is at the floor for an exact map and full for a map whose walls
    // may be 0.2 m off; 0.35 m off is below full for both (on the slope for the uncertain
    // map) and 0.4 m off at the floor for both.
    let m = two_rooms();
    for (u, at_02, at_035) in [(0.0, false, false), (0.2, true, false)] {
        let map = m.clone().with_uncertainty(u);
        let mut g = PossibilityGrid::new(&map, &undiscounted()).unwrap();
        g.begin_scan();
        g.observe(&seg(1.5, 0.0, 0.5));
        let h = |g: &PossibilityGrid, x: f64| {
            let (c, r) = g.cell_at(x, 2.0).unwrap();
            g.cell(c, r).h
        };
        assert_eq!(h(&g, 2.5), 1.0, "u = {u}: on the band");
        assert_eq!(
            h(&g, 2.3) == 1.0,
            at_02,
            "u = {u}: 0.2 m off: {}",
            h(&g, 2.3)
        );
        if !at_02 {
            assert!(h(&g, 2.3) < 0.02);
        }
        assert_eq!(h(&g, 2.15) == 1.0, at_035, "u = {u}: 0.35 m off");
        assert!(h(&g, 2.1) < 0.02, "u = {u}: 0.4 m off: {}", h(&g, 2.1));
    }
}

#[test]
fn the_maps_uncertainty_widens_the_candidate_heading_by_the_walls_possible_turn() {
    // The robot 1.5 m in front of the 4 m divider, its belief sharp at a heading 3.4° off the
    // wall's: the observation's heading core (±1.3°) leaves it at the slope of the trapezoid
    // for an exact map. A map whose walls may be 0.1 m off at each end may turn that wall by
    // ±atan(0.2 / 4) = ±2.9°; the candidate's core widens by 5.7° in all, to ±4.2°, which
    // covers the 3.4°: consistency 1.
    let m = two_rooms();
    let consistency_at = |u: f64| {
        let mut g = grid(&m.clone().with_uncertainty(u));
        let sharp = HeadingTrap {
            h: 1.0,
            c: 3.4f32.to_radians(),
            core: 0.01,
            support: 0.05,
            b: 0.01,
        };
        paint(&mut g, &[((2.5, 2.0), sharp)]);
        g.begin_scan();
        match g.observe(&seg(1.5, 0.0, 0.5)) {
            ObserveOutcome::Applied { consistency, .. }
            | ObserveOutcome::Rejected { consistency } => consistency,
            ObserveOutcome::NoCandidate => panic!("u = {u}: no candidate"),
        }
    };
    let (exact, uncertain) = (consistency_at(0.0), consistency_at(0.1));
    assert!(exact < 0.8, "exact map: {exact}");
    assert!(uncertain > 0.99, "uncertain map: {uncertain}");
}

#[test]
fn with_several_hypotheses_the_pose_can_be_the_best_ones() {
    let m = room(10.0, 4.0);
    let strong = HeadingTrap {
        h: 1.0,
        c: 0.5,
        core: 0.2,
        support: 1.0,
        b: 0.01,
    };
    let weak = HeadingTrap {
        h: 0.9,
        c: 2.0,
        ..strong
    };
    let mut cells = Vec::new();
    for dx in [-0.1, 0.0, 0.1] {
        for dy in [-0.1, 0.0, 0.1] {
            cells.push(((2.0 + dx, 1.0 + dy), strong));
            cells.push(((8.0 + dx, 3.0 + dy), weak));
        }
    }
    for best in [false, true] {
        let cfg = GridConfig {
            estimate: EstimateConfig {
                pose_from_best_hypothesis: best,
                ..GridConfig::default().estimate.clone()
            },
            ..GridConfig::default()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        paint(&mut g, &cells);
        let e = est(&mut g);
        assert_eq!(e.hypotheses.len(), 2);
        assert!(!e.localized);
        // The box covers both places either way.
        assert!(e.box_min_x_m < 2.0 && e.box_max_x_m > 8.0);
        if best {
            assert!((e.pose.x_m - 2.0).abs() < 1e-6 && (e.pose.y_m - 1.0).abs() < 1e-6);
            assert!(
                (e.pose.heading_rad - 0.5).abs() < 1e-5,
                "{}",
                e.pose.heading_rad
            );
        } else {
            // [PAPER] the centre of gravity, nearer the stronger blob (weights h).
            assert!(e.pose.x_m > 2.5 && e.pose.x_m < 5.0, "{}", e.pose.x_m);
        }
    }
}

#[test]
fn a_belief_without_a_top_region_runs_full_passes_and_is_reset_after_the_rejections() {
    // Every cell below the top threshold (0.8) and below the gate (0.7): no hypothesis, every
    // observation rejected. The window must not freeze that belief: full passes count the
    // rejections and the configured streak resets it to ignorance.
    let m = room(8.0, 4.0);
    let mut g = grid(&m);
    let low = HeadingTrap {
        h: 0.6,
        c: 0.0,
        core: 0.1,
        support: 0.5,
        b: 0.01,
    };
    paint(&mut g, &[((2.0, 2.0), low), ((2.1, 2.0), low)]);
    let mut e = est(&mut g);
    assert!(e.hypotheses.is_empty() && !e.localized);
    let limit = g.config().observe.reset_after_rejected_scans as usize;
    for k in 0..limit {
        g.begin_scan();
        assert!(g.view.full_this_scan, "scan {k}: a full pass");
        // A wall 1.5 m ahead: the best cell explains it at h·μ ≤ 0.6 < 0.7.
        let out = g.observe(&seg(1.5, 0.0, 0.5));
        assert!(
            matches!(out, ObserveOutcome::Rejected { .. }),
            "scan {k}: {out:?}"
        );
        g.estimate(&mut e);
    }
    assert_eq!(g.stats().resets_on_rejection, 1);
    let (c, r) = g.cell_at(5.0, 1.0).unwrap();
    assert_eq!(g.cell(c, r).h, 1.0, "ignorance after the reset");
}

#[test]
fn a_scan_whose_walls_are_all_rejected_is_not_reported_as_reliable() {
    // A sharp belief at (2, 2) facing +x (the wall x = 8 is 6 m ahead), and a scan that sees
    // a wall 1.5 m ahead: the belief cannot explain it, the gate rejects it and the belief is
    // untouched. With the option the estimate says so (reliability at most the rejected
    // consistency, not localized); without it the untouched belief still reports itself.
    let m = room(8.0, 4.0);
    let sharp = HeadingTrap {
        h: 1.0,
        c: 0.0,
        core: 0.05,
        support: 0.2,
        b: 0.01,
    };
    for lower in [true, false] {
        let cfg = GridConfig {
            observe: ObserveConfig {
                rejected_scans_lower_reliability: lower,
                ..GridConfig::default().observe.clone()
            },
            ..GridConfig::default()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        paint(&mut g, &[((2.0, 2.0), sharp)]);
        let before = est(&mut g);
        assert!(before.localized && before.reliability > 0.9, "{before:?}");
        g.begin_scan();
        let consistency = match g.observe(&seg(1.5, 0.0, 0.5)) {
            ObserveOutcome::Rejected { consistency } => consistency as f64,
            other => panic!("expected a rejection, got {other:?}"),
        };
        let mut e = before.clone();
        g.estimate(&mut e);
        if lower {
            assert!(
                e.reliability <= consistency + 1e-9,
                "{} > {consistency}",
                e.reliability
            );
            assert!(!e.localized);
        } else {
            assert!((e.reliability - before.reliability).abs() < 1e-6);
            assert!(e.localized);
        }
        // The pose itself is the untouched belief's either way.
        assert!((e.pose.x_m - before.pose.x_m).abs() < 1e-9);
        // An applied observation in the next scan restores the belief's own reliability.
        g.begin_scan();
        let _ = g.observe(&seg(6.0, 0.0, 0.5));
        g.estimate(&mut e);
        assert!(e.localized, "an explained wall: {e:?}");
    }
}

#[test]
fn malformed_segments_leave_the_belief_untouched() {
    let m = room(6.0, 4.0);
    let mut g = grid(&m);
    g.set_pose(3.0, 2.0, 0.3, 0.3, 0.1);
    let before = (
        g.heights().to_vec(),
        g.centres_rad().to_vec(),
        g.cores_rad().to_vec(),
    );
    g.begin_scan();
    let mut s = seg(1.0, 0.0, 0.5);
    s.rho_m = f64::NAN;
    assert_eq!(g.observe(&s), ObserveOutcome::NoCandidate);
    let mut s = seg(1.0, 0.0, 0.5);
    s.end.x = f64::INFINITY;
    assert_eq!(g.observe(&s), ObserveOutcome::NoCandidate);
    // Nothing at 20 m in a 6 m room.
    assert_eq!(g.observe(&seg(20.0, 0.0, 0.5)), ObserveOutcome::NoCandidate);
    assert_eq!(
        before,
        (
            g.heights().to_vec(),
            g.centres_rad().to_vec(),
            g.cores_rad().to_vec()
        )
    );
    assert!(!g.predict(&Displacement {
        dx_m: f64::NAN,
        dy_m: 0.0,
        dtheta_rad: 0.0
    }));
    assert_eq!(before.0, g.heights().to_vec());
}

#[test]
fn update_normalises_and_keeps_the_invariants() {
    let m = room(6.0, 4.0);
    let mut g = grid(&m);
    for (rho, phi) in [(2.0, 0.0), (1.5, FRAC_PI_2), (2.5, -FRAC_PI_2)] {
        g.begin_scan();
        g.observe(&seg(rho, phi, 0.4));
        est(&mut g);
        let hmax = g.heights().iter().copied().fold(0.0f32, f32::max);
        assert_eq!(hmax, 1.0, "normalised");
        for i in 0..g.heights().len() {
            let (h, b) = (g.heights()[i], g.biases()[i]);
            assert!(h.is_normal() && b.is_normal(), "no subnormals");
            assert!((0.01..=1.0).contains(&b) && b <= h && h <= 1.0);
            assert!(g.cores_rad()[i] <= g.supports_rad()[i] + 1e-6);
            assert!((0.0..TAU).contains(&g.centres_rad()[i]));
        }
    }
    // Walls 2 m ahead, 1.5 m left, 2.5 m right in a 6 × 4 room: (4, 2.5) facing +x, or the
    // point-symmetric (2, 1.5) facing −x.
    let e = est(&mut g);
    assert_eq!(e.hypotheses.len(), 2, "{:?}", e.hypotheses);
    let mut xs: Vec<f64> = e.hypotheses.iter().map(|h| h.x_m).collect();
    xs.sort_by(f64::total_cmp);
    assert!(
        (xs[0] - 2.0).abs() < 0.06 && (xs[1] - 4.0).abs() < 0.06,
        "{xs:?}"
    );
    assert!(!e.localized);
}

#[test]
fn a_collapsed_belief_is_reset_to_ignorance() {
    let m = room(6.0, 4.0);
    let cfg = GridConfig {
        observe: ObserveConfig {
            min_consistency: 0.0,
            ..GridConfig::default().observe.clone()
        },
        ..GridConfig::default()
    };
    let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
    // Certain at (4, 2) facing +x, nothing anywhere else.
    paint(
        &mut g,
        &[(
            (4.0, 2.0),
            HeadingTrap {
                h: 1.0,
                c: 0.0,
                core: 0.1,
                support: 0.4,
                b: 0.01,
            },
        )],
    );
    g.begin_scan();
    // A wall 2 m ahead: at (4, 2) facing +x the wall is 2 m ahead, so choose 0.7 m: only cells
    // elsewhere (all at the floor) can explain it.
    g.observe(&seg(0.7, 0.0, 0.4));
    assert_eq!(g.stats().resets_on_collapse, 1);
    assert!(
        g.heights()[g.geom.inner.r0 * g.geom.width + g.geom.inner.c0] == 1.0,
        "back to G0 = 1"
    );
}

#[test]
fn reliability_is_height_minus_bias() {
    let m = room(6.0, 4.0);
    let cfg = GridConfig {
        observe: ObserveConfig {
            min_consistency: 0.0,
            ..GridConfig::default().observe.clone()
        },
        ..GridConfig::default()
    };
    let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
    let t = HeadingTrap {
        h: 1.0,
        c: 0.0,
        core: 0.1,
        support: 0.4,
        b: 0.01,
    };
    paint(&mut g, &[((3.0, 2.0), t)]);
    g.view.floor_h = 0.01;
    assert!((est(&mut g).reliability - 0.99).abs() < 1e-6);
    // A conflicting observation raises the bias: reliability falls.
    g.begin_scan();
    // x = 0 is 3 m behind (3, 2) facing +x; observed at 2.922 m, on the band's ramp (μ ≈ ½).
    let out = g.observe(&seg(2.922, PI, 0.4));
    let ObserveOutcome::Applied { consistency, .. } = out else {
        panic!("{out:?}")
    };
    assert!((0.3..0.7).contains(&consistency), "{consistency}");
    let e = est(&mut g);
    assert!(
        (e.reliability - (consistency as f64 - 0.01)).abs() < 1e-3,
        "{} {consistency}",
        e.reliability
    );
}

#[test]
fn disjoint_candidates_keep_the_one_the_belief_supports() {
    // The cell (1.55, 1.55) is 1.55 m from the walls x = 0 and y = 0. A segment 1.55 m behind
    // the robot (φ = π) is the wall x = 0 at heading 0, or the wall y = 0 at heading +90°:
    // two candidates 90° apart in one cell. The belief there says heading 0, but vaguely (as
    // after a turn in place with skid-steer odometry): core 60°, support 120°.
    let m = room(6.0, 4.0);
    let prior = HeadingTrap {
        h: 1.0,
        c: 0.0,
        core: 60f32.to_radians(),
        support: 120f32.to_radians(),
        b: 0.01,
    };
    let heading_after = |pick_best: bool| {
        let cfg = GridConfig {
            observe: ObserveConfig {
                disjoint_candidates_pick_best: pick_best,
                ..GridConfig::default().observe.clone()
            },
            ..GridConfig::default()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        paint(&mut g, &[((1.55, 1.55), prior)]);
        let out = g.observe(&seg(1.55, PI, 0.4));
        assert!(matches!(out, ObserveOutcome::Applied { .. }), "{out:?}");
        let (c, r) = g.cell_at(1.55, 1.55).unwrap();
        let t = g.front.get(r * g.geom.width + c);
        (
            trapezoid::unwrap_near(t.c, 0.0).to_degrees(),
            t.core.to_degrees(),
        )
    };
    let (c_best, core_best) = heading_after(true);
    assert!(c_best.abs() < 3.0, "centre {c_best:.1}°");
    assert!(core_best < 12.0, "core {core_best:.1}°");
    // The [TCS] hull unites both: the product keeps the prior's core from 0° to 30°, the
    // centre pulled ~15° towards the other wall's heading.
    let (c_hull, core_hull) = heading_after(false);
    assert!(
        c_hull > 10.0 && core_hull > 25.0,
        "{c_hull:.1}° / {core_hull:.1}°"
    );
}

#[test]
fn the_band_lies_at_rho_from_the_wall_whatever_the_segments_position_along_it() {
    // A 16 × 4 m room; a column of cells at x = 5 whose heading is known to be 0 (narrow
    // core). The segment is the north wall (y = 4) seen 1 m long, 6 m ahead and to the left,
    // with φ off by 1°: the band is at ρ from the wall ([PAPER]), not where the midpoint
    // would put it under the prior heading.
    let m = room(16.0, 4.0);
    let rho = 2.0;
    let phi = 91f64.to_radians();
    let n = Point2::new(rho * phi.cos(), rho * phi.sin());
    let t = crate::geometry::Vector2::new(-phi.sin(), phi.cos());
    let mut s = seg(rho, phi, 0.5);
    s.start = n + t * (-6.0 - 0.5);
    s.end = n + t * (-6.0 + 0.5);
    let prior = HeadingTrap {
        h: 1.0,
        c: 0.0,
        core: 0.2f32.to_radians(),
        support: 20f32.to_radians(),
        b: 0.01,
    };
    let column: Vec<_> = (0..30)
        // Cell centres (the grid's origin is at −0.3 m).
        .map(|k| ((5.0, 0.5 + 0.1 * k as f64), prior))
        .collect();
    let cfg = GridConfig {
        observe: ObserveConfig {
            snap_offsets: false,
            ..GridConfig::default().observe.clone()
        },
        ..GridConfig::default()
    };
    let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
    paint(&mut g, &column);
    g.begin_scan();
    let outcome = g.observe(&s);
    assert!(
        matches!(outcome, ObserveOutcome::Applied { .. }),
        "{outcome:?}"
    );
    // The band's centre: the h-weighted mean y of the column's cells at full height.
    let (mut sum, mut w) = (0.0, 0.0);
    for &((x, y), _) in &column {
        let (c, r) = g.cell_at(x, y).unwrap();
        let h = g.cell(c, r).h as f64;
        if h > 0.99 {
            sum += y;
            w += 1.0;
        }
    }
    assert!(w > 0.0, "no cell at full height");
    let peak = sum / w;
    assert!((peak - (4.0 - rho)).abs() <= 0.06, "band at y = {peak}");
}

#[test]
fn a_discounted_observation_keeps_what_it_does_not_explain() {
    // Two rooms sharing the wall x = 4. Cell A at (2.5, 2.0) facing +x sees that wall 1.5 m
    // ahead; cell B at (2.0, 2.0), also facing +x, sees no wall at 1.5 m in any direction.
    let m = two_rooms();
    let s = seg(1.5, 0.0, 0.5);
    let belief = facing_east(0.01);
    let discount = WallDiscount::default();
    let r = discount.reliability(&s);
    assert!(
        r > discount.min_reliability && r < discount.max_reliability,
        "r {r}"
    );
    for (cfg_discount, b_expected) in [(discount, 1.0 - r), (WallDiscount::NONE, 0.01)] {
        let cfg = GridConfig {
            discount: cfg_discount,
            ..Default::default()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        paint(&mut g, &[((2.5, 2.0), belief), ((2.0, 2.0), belief)]);
        g.begin_scan();
        let out = g.observe(&s);
        assert!(matches!(out, ObserveOutcome::Applied { .. }), "{out:?}");
        let at = |g: &PossibilityGrid, x: f64| {
            let (c, row) = g.cell_at(x, 2.0).unwrap();
            g.cell(c, row)
        };
        // A explains it fully: still the top, nothing to normalise.
        assert!((at(&g, 2.5).h - 1.0).abs() < 1e-6);
        // B keeps (1 − r) of its possibility and its heading (the paper: the floor).
        let b = at(&g, 2.0);
        assert!(
            (b.h - b_expected).abs() < 1e-4,
            "B {b:?}, expected {b_expected}"
        );
        if cfg_discount != WallDiscount::NONE {
            assert!(b.c.abs() < 1e-6 && (b.core - 0.1).abs() < 1e-6, "{b:?}");
        }
        // A cell that was at the floor stays there.
        assert!(at(&g, 6.0).h <= 0.01 + 1e-6);
    }
}

#[test]
fn a_discounted_observation_is_still_gated_on_its_own_consistency() {
    // Cell A (2.5, 2.0) sees the divider x = 4 at 1.5 m when facing +x, but its belief faces
    // 60° off with a wide support: the segment explains it at about 0.3 only. Discounted with
    // r = 0.1 the observation would keep 0.9 everywhere; the gate asks the undiscounted
    // consistency, rejects it, and the belief is untouched.
    let m = two_rooms();
    let cfg = GridConfig {
        discount: WallDiscount {
            min_reliability: 0.1,
            max_reliability: 0.1,
            ..WallDiscount::default()
        },
        ..Default::default()
    };
    let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
    let belief = HeadingTrap {
        h: 1.0,
        c: 60f32.to_radians(),
        core: 0.1,
        support: 3.0,
        b: 0.01,
    };
    paint(&mut g, &[((2.5, 2.0), belief)]);
    g.begin_scan();
    match g.observe(&seg(1.5, 0.0, 0.5)) {
        ObserveOutcome::Rejected { consistency } => {
            assert!(consistency > 0.2 && consistency < 0.5, "{consistency}");
        }
        other => panic!("expected a rejection, got {other:?}"),
    }
    let (c, r) = g.cell_at(2.5, 2.0).unwrap();
    assert_eq!(g.cell(c, r), belief);
}

#[test]
fn after_a_conflict_no_cell_falls_below_what_an_unexplained_cell_keeps() {
    // A raised floor (0.3, after conflicting evidence) and a wide belief: every cell of the
    // window, explained or not, keeps at least (1 − r) of the old floor plus the shift, and
    // the floor outside the window follows the same rule.
    let m = two_rooms();
    let mut g = grid(&m);
    let belief = facing_east(0.3);
    let floor0 = 0.3;
    paint_on_floor(
        &mut g,
        floor0,
        &[((2.5, 2.0), belief), ((2.0, 2.0), belief)],
    );
    g.begin_scan();
    let s = seg(1.5, 0.0, 0.5);
    let keep = 1.0 - g.cfg.discount.reliability(&s);
    assert!(matches!(g.observe(&s), ObserveOutcome::Applied { .. }));
    // A explains it fully at heading 0: the top stays 1, no shift.
    let (c, r) = g.cell_at(2.5, 2.0).unwrap();
    assert!((g.cell(c, r).h - 1.0).abs() < 1e-6);
    let lowest = keep * floor0;
    assert!(
        (g.floor_height() - lowest).abs() < 1e-5,
        "{}",
        g.floor_height()
    );
    for r in g.geom.inner.r0..g.geom.inner.r1 {
        for c in g.geom.inner.c0..g.geom.inner.c1 {
            let t = g.cell(c, r);
            assert!(t.b >= lowest - 1e-5, "({c}, {r}): {t:?}");
        }
    }
}

#[test]
fn discounted_evidence_does_not_sort_the_floor() {
    // A raised floor (0.3) and one belief cell A that explains the segment. Cell C at the
    // floor also lies in the segment's band (the divider x = 4 at 1.5 m facing +x), cell D in
    // none. Discounted, both stay at the floor: the floor is one value for the whole map, and
    // a place explained at the floor must not climb over a poorly consistent belief. The
    // paper's update (no discount) keeps its rule: C ends above D.
    let m = two_rooms();
    let belief = facing_east(0.3);
    let s = seg(1.5, 0.0, 0.5);
    for discounted in [true, false] {
        let cfg = if discounted {
            GridConfig::default()
        } else {
            undiscounted()
        };
        let mut g = PossibilityGrid::new(&m, &cfg).unwrap();
        paint_on_floor(&mut g, 0.3, &[((2.5, 2.0), belief)]);
        g.begin_scan();
        assert!(matches!(g.observe(&s), ObserveOutcome::Applied { .. }));
        let at = |x: f64, y: f64| {
            let (c, r) = g.cell_at(x, y).unwrap();
            g.cell(c, r)
        };
        assert!((at(2.5, 2.0).h - 1.0).abs() < 1e-6);
        let (c_in_band, d_no_band) = (at(2.5, 1.0), at(3.0, 2.0));
        if discounted {
            let floor = g.floor_height();
            assert!(floor < 0.3, "{floor}");
            for (name, t) in [("C", c_in_band), ("D", d_no_band)] {
                assert_eq!(t, HeadingTrap::flat(floor), "{name}, floor {floor}");
            }
        } else {
            assert!((c_in_band.h - 0.3).abs() < 1e-3, "C {c_in_band:?}");
            assert!(d_no_band.h <= 0.01 + 1e-6, "D {d_no_band:?}");
        }
    }
}

proptest! {
    #[test]
    fn the_wall_reliability_grows_with_length_and_observations_within_its_bounds(
        half_len in 0.05f64..5.0, n in 1u32..40, extra_len in 0.0f64..2.0, extra_n in 0u32..10,
    ) {
        let d = WallDiscount::default();
        let mut s = seg(2.0, 0.3, half_len);
        s.n_observations = n;
        let r = d.reliability(&s);
        prop_assert!(r >= d.min_reliability - 1e-6 && r <= d.max_reliability + 1e-6);
        let mut longer = seg(2.0, 0.3, half_len + extra_len);
        longer.n_observations = n + extra_n;
        prop_assert!(d.reliability(&longer) >= r - 1e-6);
        // The paper's update: every observation fully reliable.
        prop_assert_eq!(WallDiscount::NONE.reliability(&s), 1.0);
    }
}
