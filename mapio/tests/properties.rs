//! Property tests: any small raster, any bytes, any metadata text give walls that obey their
//! contract or an error naming the file, never a panic.

use std::path::Path;

use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_mapio::grid::{Cell, OccupancyGrid};
use fuzzyloc_mapio::raster::decode;
use fuzzyloc_mapio::walls::extract_walls;
use fuzzyloc_mapio::{quality, ExtractConfig, MapMetadata};
use proptest::prelude::*;

fn grid_strategy() -> impl Strategy<Value = OccupancyGrid> {
    (
        1usize..24,
        1usize..24,
        prop::sample::select(vec![0.02, 0.05, 0.1, 0.5]),
        -3.2f64..3.2,
    )
        .prop_flat_map(|(w, h, res, yaw)| {
            // Mostly free and occupied, some unknown: walls appear often.
            let cell = prop::sample::select(vec![
                Cell::Free,
                Cell::Free,
                Cell::Occupied,
                Cell::Occupied,
                Cell::Unknown,
            ]);
            prop::collection::vec(cell, w * h).prop_map(move |cells| {
                let mut g = OccupancyGrid::new(w, h, res, Pose2::new(-1.0, 2.0, yaw), Cell::Free);
                for (k, c) in cells.into_iter().enumerate() {
                    g.set(k % w, k / w, c);
                }
                g
            })
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Every wall is at least the minimum length, finite, and both its ends lie near the
    /// occupied/free boundary (within the split tolerance and one cell of a boundary cell).
    #[test]
    fn walls_of_any_raster_lie_on_its_boundary(g in grid_strategy()) {
        let cfg = ExtractConfig::default();
        let ex = extract_walls(&g, &cfg);
        let tol = cfg.split_tolerance_m.max(0.5 * g.resolution_m) + g.resolution_m;
        let boundary: Vec<Point2<f64>> = (0..g.height)
            .flat_map(|r| (0..g.width).map(move |c| (c, r)))
            .filter(|&(c, r)| g.is_boundary(c, r))
            .map(|(c, r)| g.cell_centre(c, r))
            .collect();
        if boundary.is_empty() {
            prop_assert!(ex.walls.is_empty(), "walls without a boundary: {:?}", ex.walls);
        }
        for w in &ex.walls {
            prop_assert!(w.a.x.is_finite() && w.a.y.is_finite() && w.b.x.is_finite() && w.b.y.is_finite());
            prop_assert!(w.length_m() >= cfg.min_wall_length_m - 1e-9, "{w:?}");
            for p in [w.a, w.b] {
                let d = boundary.iter().map(|q| (q - p).norm()).fold(f64::INFINITY, f64::min);
                prop_assert!(d <= tol + 1e-9, "end {p:?} is {d} m from the boundary");
            }
        }
        let walls_map: Vec<_> = ex.walls.iter().map(|w| {
            let (a, b) = (g.to_map(w.a), g.to_map(w.b));
            fuzzyloc_core::map::Wall::new(a.x, a.y, b.x, b.y)
        }).collect();
        let q = quality::measure(&g, &walls_map, 0.10);
        prop_assert_eq!(q.boundary_cells, boundary.len());
        prop_assert!((0.0..=1.0).contains(&q.boundary_share) && (0.0..=1.0).contains(&q.wall_share));
        prop_assert!(q.worst_wall_share <= q.wall_share + 1e-12 || ex.walls.is_empty());
    }

    /// Any bytes after a PGM or PNG signature decode to a consistent raster or an error that
    /// names the file.
    #[test]
    fn any_image_bytes_decode_or_name_the_file(
        magic in prop::sample::select(vec![&b"P5"[..], &b"P2"[..], &b"\x89PNG\r\n\x1a\n"[..], &b"P6"[..], &b""[..]]),
        header in prop::sample::select(vec![" 3 2 255\n", " 2 2 15\n", "\n# c\n4 1\n255\n", " 1 1 70000\n", " x\n", ""]),
        body in prop::collection::vec(any::<u8>(), 0..64),
    ) {
        let mut bytes = magic.to_vec();
        bytes.extend_from_slice(header.as_bytes());
        bytes.extend_from_slice(&body);
        match decode(&bytes, Path::new("x.img")) {
            Ok(r) => prop_assert_eq!(r.data.len(), r.width * r.height * r.channels),
            Err(e) => prop_assert!(e.to_string().starts_with("x.img: "), "{}", e),
        }
    }

    /// A valid binary PGM decodes to exactly its samples.
    #[test]
    fn binary_pgm_samples_round_trip(w in 1usize..16, h in 1usize..16, seed in any::<u64>()) {
        let samples: Vec<u8> = (0..w * h).map(|k| (seed.wrapping_mul(k as u64 + 7) >> 13) as u8).collect();
        let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
        bytes.extend_from_slice(&samples);
        let r = decode(&bytes, Path::new("x.pgm")).unwrap();
        prop_assert_eq!((r.width, r.height, r.channels), (w, h, 1));
        prop_assert_eq!(r.data, samples);
    }

    /// Metadata text with any values parses or fails naming the YAML file.
    #[test]
    fn any_metadata_parses_or_names_the_file(
        res in prop::sample::select(vec!["0.05", "0", "-1", "abc", "1e400", "[1]", ""]),
        origin in prop::sample::select(vec!["[0, 0, 0]", "[1, 2]", "[a, b, c]", "7", "[1e9, 0, 0]", "[0.5, -3, 3.1]"]),
        occ in prop::sample::select(vec!["0.65", "1.2", "0.1", "x"]),
        free in prop::sample::select(vec!["0.196", "0.9", "-0.2", "null"]),
        negate in prop::sample::select(vec!["0", "1", "2", "yes", "true"]),
        extra in prop::sample::select(vec!["", "map_type: occupancy\n", "mode: raw\n", "mode: 3\n", ":\n", "\t- bad\n"]),
    ) {
        let text = format!("image: m.pgm\nresolution: {res}\norigin: {origin}\nnegate: {negate}\noccupied_thresh: {occ}\nfree_thresh: {free}\n{extra}");
        match MapMetadata::parse(&text, Path::new("dir/m.yaml")) {
            Ok(m) => {
                prop_assert!(m.resolution_m > 0.0 && m.free_thresh < m.occupied_thresh);
                prop_assert_eq!(m.image_path, Path::new("dir/m.pgm"));
            }
            Err(e) => prop_assert!(e.to_string().starts_with("dir/m.yaml: "), "{}", e),
        }
    }
}
