//! Import of generated ROS maps with known walls, the export round trip, and every error case.

use std::path::{Path, PathBuf};

use fuzzyloc_core::geometry::{Point2, Pose2, Vector2};
use fuzzyloc_core::map::{builtin, Map, Wall};
use fuzzyloc_mapio::{import, ExportConfig, ExtractConfig, ImportError};

const YAML_TAIL: &str = "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

fn dist_to_segment(p: Point2<f64>, w: &Wall) -> f64 {
    let d = w.b - w.a;
    let t = ((p - w.a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
    (w.a + d * t - p).norm()
}

fn angle_between_deg(a: &Wall, b: &Wall) -> f64 {
    let (u, v) = ((a.b - a.a).normalize(), (b.b - b.a).normalize());
    (u.x * v.y - u.y * v.x).abs().asin().to_degrees()
}

/// Whether point `p` lies inside the convex polygon `poly` (counter-clockwise).
fn inside_convex(p: Point2<f64>, poly: &[Point2<f64>]) -> bool {
    (0..poly.len()).all(|i| {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (e, q) = (b - a, p - a);
        e.x * q.y - e.y * q.x > 0.0
    })
}

fn corners(cx: f64, cy: f64, w: f64, h: f64, angle_rad: f64) -> Vec<Point2<f64>> {
    let (s, c) = angle_rad.sin_cos();
    let (hx, hy) = (
        Vector2::new(c, s) * (w / 2.0),
        Vector2::new(-s, c) * (h / 2.0),
    );
    let o = Point2::new(cx, cy);
    vec![o - hx - hy, o + hx - hy, o + hx + hy, o - hx + hy]
}

fn faces(poly: &[Point2<f64>]) -> Vec<Wall> {
    (0..poly.len())
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            Wall::new(a.x, a.y, b.x, b.y)
        })
        .collect()
}

/// Writes `name.yaml` + `name.pgm` into `dir`: a grid at `resolution_m` whose lower-left
/// corner sits at `origin` (with yaw), pixel values from `value(map-frame cell centre)`.
fn write_map(
    dir: &Path,
    name: &str,
    resolution_m: f64,
    origin: Pose2,
    size: (usize, usize),
    value: impl Fn(Point2<f64>) -> u8,
) -> PathBuf {
    let (w, h) = size;
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for img_row in 0..h {
        let row = h - 1 - img_row;
        for col in 0..w {
            let c = Point2::new(
                (col as f64 + 0.5) * resolution_m,
                (row as f64 + 0.5) * resolution_m,
            );
            pgm.push(value(origin.transform_point(c)));
        }
    }
    std::fs::write(dir.join(format!("{name}.pgm")), pgm).unwrap();
    let yaml = dir.join(format!("{name}.yaml"));
    std::fs::write(
        &yaml,
        format!(
            "image: {name}.pgm\nresolution: {resolution_m}\norigin: [{}, {}, {}]\n{YAML_TAIL}",
            origin.x_m, origin.y_m, origin.heading_rad
        ),
    )
    .unwrap();
    yaml
}

/// A 6 × 4 m room (walls 0.2 m thick, unknown beyond) with a 1.2 × 0.3 m pillar at 30°, on a
/// grid rotated by 0.35 rad: the walls recovered in the map frame are the room's inner faces
/// and the pillar's four faces, within 5 cm (both ends) and, for the walls of 1 m and more, 2°.
#[test]
fn known_walls_come_back_in_the_map_frame_within_5_cm_and_2_degrees() {
    let dir = tempfile::tempdir().unwrap();
    let room = corners(3.0, 2.0, 6.0, 4.0, 0.0);
    let pillar = corners(3.5, 2.0, 1.2, 0.3, 30f64.to_radians());
    let outer = corners(3.0, 2.0, 6.4, 4.4, 0.0);
    let yaw = 0.35f64;
    let res = 0.05;
    // The grid's lower-left corner: the room's bounding box in the rotated frame, less 0.5 m.
    let rot = Pose2::new(0.0, 0.0, yaw);
    let local: Vec<Point2<f64>> = outer
        .iter()
        .map(|p| rot.inverse_transform_point(*p))
        .collect();
    let min_x = local.iter().map(|p| p.x).fold(f64::INFINITY, f64::min) - 0.5;
    let min_y = local.iter().map(|p| p.y).fold(f64::INFINITY, f64::min) - 0.5;
    let max_x = local.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max) + 0.5;
    let max_y = local.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max) + 0.5;
    let o = rot.transform_point(Point2::new(min_x, min_y));
    let origin = Pose2::new(o.x, o.y, yaw);
    let size = (
        ((max_x - min_x) / res).ceil() as usize,
        ((max_y - min_y) / res).ceil() as usize,
    );
    let yaml = write_map(dir.path(), "room", res, origin, size, |p| {
        if inside_convex(p, &pillar) {
            0
        } else if inside_convex(p, &room) {
            254
        } else if inside_convex(p, &outer) {
            0
        } else {
            205
        }
    });
    let imported = import(&yaml, &ExtractConfig::default()).unwrap();
    let walls = &imported.map.walls;
    let mut known = faces(&room);
    known.extend(faces(&pillar));
    for k in &known {
        // A 0.3 m face is six cells: its direction is only known to about two cells over its
        // length (18°); the walls of 1 m and more must hold 2°.
        let max_angle_deg = if k.length_m() >= 1.0 {
            2.0
        } else {
            (2.0 * res / k.length_m()).atan().to_degrees()
        };
        let best = walls
            .iter()
            .filter(|w| angle_between_deg(w, k) <= max_angle_deg)
            .map(|w| {
                dist_to_segment(k.a, w)
                    .max(dist_to_segment(k.b, w))
                    .max(dist_to_segment(w.a, k))
                    .max(dist_to_segment(w.b, k))
            })
            .fold(f64::INFINITY, f64::min);
        assert!(
            best <= 0.05,
            "known face {k:?}: nearest wall within 2° is {best:.3} m off; walls {walls:?}"
        );
    }
    assert_eq!(
        walls.len(),
        known.len(),
        "one wall per face, nothing from the unknown outside: {walls:?}"
    );
    assert_eq!(imported.map.name, "room");
    assert!(imported.map.uncertainty_m > 0.0 && imported.map.uncertainty_m <= 0.05);
    let q = imported.quality();
    assert!(
        q.boundary_share >= 0.99 && q.worst_wall_share >= 0.99,
        "{q:?}"
    );
}

/// A thin wall (one cell) gives one line through the cells; a thick one its two faces; a speck
/// and occupied cells facing only unknown space give nothing.
#[test]
fn thin_walls_give_one_line_thick_walls_two_and_specks_none() {
    let dir = tempfile::tempdir().unwrap();
    let res = 0.1;
    let yaml = write_map(
        dir.path(),
        "lines",
        res,
        Pose2::new(-2.0, -1.0, 0.0),
        (60, 40),
        |p| {
            let thin = (p.y - 0.05).abs() < 0.05 && (0.0..3.0).contains(&p.x); // row y ∈ [0, 0.1]
            let thick = (p.y - 1.5).abs() < 0.2 && (0.0..3.0).contains(&p.x); // 4 rows
            let speck = (p.x - 2.55).abs() < 0.05 && (p.y + 0.55).abs() < 0.05;
            let far = p.x > 3.5 && p.y > 2.0; // unknown block with an occupied core
            let far_core = p.x > 3.8 && p.y > 2.3 && p.x < 3.9;
            if thin || thick || speck || far_core {
                0
            } else if far {
                205
            } else {
                254
            }
        },
    );
    let m = import(&yaml, &ExtractConfig::default()).unwrap().map;
    let horizontal: Vec<&Wall> = m
        .walls
        .iter()
        .filter(|w| (w.a.y - w.b.y).abs() < 0.02 && w.length_m() > 2.5)
        .collect();
    let at = |y: f64| {
        horizontal
            .iter()
            .filter(|w| (w.a.y - y).abs() < 0.03)
            .count()
    };
    assert_eq!(at(0.05), 1, "thin wall: one centre line: {:?}", m.walls);
    assert_eq!(
        (at(1.3), at(1.7)),
        (1, 1),
        "thick wall: both faces: {:?}",
        m.walls
    );
    assert!(
        m.walls.iter().all(|w| w.a.x < 3.2 && w.b.x < 3.2),
        "no wall from the speck or the unknown block: {:?}",
        m.walls
    );
}

#[test]
fn an_exported_line_map_imports_back_onto_its_walls() {
    let office = builtin("office").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("office.yaml");
    let s = fuzzyloc_mapio::export(&office, &yaml, &ExportConfig::default()).unwrap();
    assert_eq!(s.image_path, dir.path().join("office.pgm"));
    let back = import(&yaml, &ExtractConfig::default()).unwrap().map;
    // Every imported wall lies on an office wall ...
    for w in &back.walls {
        let near = office.walls.iter().any(|o| {
            angle_between_deg(w, o) <= 2.0
                && dist_to_segment(w.a, o) <= 0.05
                && dist_to_segment(w.b, o) <= 0.05
        });
        assert!(near, "imported {w:?} is on no office wall");
    }
    // ... and every office wall is covered by imported walls along 95 % of its length.
    for o in &office.walls {
        let n = 100;
        let covered = (0..n)
            .filter(|&k| {
                let p = o.a + (o.b - o.a) * ((k as f64 + 0.5) / n as f64);
                back.walls.iter().any(|w| dist_to_segment(p, w) <= 0.05)
            })
            .count();
        assert!(covered >= 95, "office wall {o:?}: {covered} % covered");
    }
}

fn good_yaml(dir: &Path, image: &str) -> PathBuf {
    let yaml = dir.join("map.yaml");
    std::fs::write(
        &yaml,
        format!("image: {image}\nresolution: 0.05\norigin: [0, 0, 0]\n{YAML_TAIL}"),
    )
    .unwrap();
    yaml
}

#[test]
fn a_missing_image_is_named_with_the_files_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("map.pgm"), b"P5 1 1 255\n\0").unwrap();
    std::fs::write(dir.path().join("other.png"), b"").unwrap();
    let yaml = good_yaml(dir.path(), "empty.pgm");
    let e = import(&yaml, &ExtractConfig::default()).unwrap_err();
    assert!(matches!(e, ImportError::MissingImage { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.starts_with(&format!(
            "{}: `image: empty.pgm` names {}",
            yaml.display(),
            dir.path().join("empty.pgm").display()
        )),
        "{msg}"
    );
    assert!(
        msg.ends_with("image files beside it: map.pgm, other.png"),
        "the YAML's namesake first: {msg}"
    );
}

#[test]
fn input_errors_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ExtractConfig::default();
    let e = import(&dir.path().join("nope.yaml"), &cfg).unwrap_err();
    assert!(
        matches!(e, ImportError::Read { .. }) && e.to_string().contains("nope.yaml: cannot read"),
        "{e}"
    );
    // Bad thresholds, through the whole import.
    let yaml = dir.path().join("t.yaml");
    std::fs::write(&yaml, "image: t.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.3\nfree_thresh: 0.5\n").unwrap();
    let e = import(&yaml, &cfg).unwrap_err();
    assert!(matches!(e, ImportError::Thresholds { .. }), "{e}");
    assert!(
        e.to_string().starts_with(&format!(
            "{}: free_thresh 0.5 must be below occupied_thresh 0.3",
            yaml.display()
        )),
        "{e}"
    );
    // 16-bit image.
    std::fs::write(dir.path().join("deep.pgm"), b"P5 1 1 1023\n\0\0").unwrap();
    let e = import(&good_yaml(dir.path(), "deep.pgm"), &cfg).unwrap_err();
    assert!(
        e.to_string()
            .contains("deep.pgm: unsupported depth: 16-bit PGM (maxval 1023)"),
        "{e}"
    );
    // Not an image at all.
    std::fs::write(dir.path().join("map.txt"), b"hello").unwrap();
    let e = import(&good_yaml(dir.path(), "map.txt"), &cfg).unwrap_err();
    assert!(
        e.to_string().contains("map.txt: unsupported image format"),
        "{e}"
    );
    // A map without any occupied cell next to free space.
    std::fs::write(dir.path().join("free.pgm"), b"P5 2 2 255\n\xfe\xfe\xfe\xfe").unwrap();
    let e = import(&good_yaml(dir.path(), "free.pgm"), &cfg).unwrap_err();
    assert!(
        matches!(
            e,
            ImportError::NoWalls {
                occupied_cells: 0,
                free_cells: 4,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("free.pgm: no wall found"), "{e}");
}

#[test]
fn negate_and_png_images_import_like_pgm() {
    let dir = tempfile::tempdir().unwrap();
    // A 40 × 20 room at 0.1 m: border occupied, inside free; written inverted as a PNG.
    let (w, h) = (40u32, 20u32);
    let img = image::GrayImage::from_fn(w, h, |x, y| {
        let border = x == 0 || y == 0 || x == w - 1 || y == h - 1;
        image::Luma([if border { 255 } else { 1 }])
    });
    img.save(dir.path().join("inv.png")).unwrap();
    let yaml = dir.path().join("inv.yaml");
    std::fs::write(&yaml, "image: inv.png\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\nnegate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n").unwrap();
    let m = import(&yaml, &ExtractConfig::default()).unwrap();
    assert_eq!(m.map.walls.len(), 4, "{:?}", m.map.walls);
    let b = m.map.bounds();
    // Inner faces of the one-cell border: x from 1.1 to 4.9, y from 2.1 to 3.9.
    for (got, want) in [
        (b.min_x_m, 1.1),
        (b.max_x_m, 4.9),
        (b.min_y_m, 2.1),
        (b.max_y_m, 3.9),
    ] {
        assert!((got - want).abs() < 0.051, "{got} vs {want}: {b:?}");
    }
}

#[test]
fn the_line_map_written_is_the_map_format() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = write_map(dir.path(), "sq", 0.05, Pose2::IDENTITY, (40, 40), |p| {
        if (0.5..1.5).contains(&p.x) && (0.5..1.5).contains(&p.y) {
            0
        } else {
            254
        }
    });
    let m = import(&yaml, &ExtractConfig::default()).unwrap().map;
    let again = Map::from_toml_str(&m.to_toml_string(), "again").unwrap();
    assert_eq!(again.walls.len(), 4);
    assert!((again.uncertainty_m - m.uncertainty_m).abs() < 1e-4);
}
