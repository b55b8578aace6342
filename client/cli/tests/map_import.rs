//! `fuzzyloc map import|export` as a user runs them: outputs, JSON values, exit codes.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fuzzyloc_core::map::Map;

fn fuzzyloc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fuzzyloc"))
        .args(args)
        .env_remove("RUST_LOG")
        .output()
        .expect("run fuzzyloc")
}

/// `fuzzyloc map import YAML --out OUT EXTRA…`.
fn import(yaml: &str, out: &str, extra: &[&str]) -> Output {
    let mut args = vec!["map", "import", yaml, "--out", out];
    args.extend_from_slice(extra);
    fuzzyloc(&args)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A 4 × 3 m room at 0.05 m (one-cell border, free inside) with a nav2-style `map_type` key.
fn write_room(dir: &Path) -> PathBuf {
    let (w, h) = (80usize, 60usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for r in 0..h {
        for c in 0..w {
            let border = r == 0 || c == 0 || r == h - 1 || c == w - 1;
            pgm.push(if border { 0 } else { 254 });
        }
    }
    std::fs::write(dir.join("room.pgm"), pgm).unwrap();
    let yaml = dir.join("room.yaml");
    std::fs::write(
        &yaml,
        "image: room.pgm\nresolution: 0.05\norigin: [-2.0, -1.5, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmap_type: occupancy\n",
    )
    .unwrap();
    yaml
}

#[test]
fn import_writes_a_line_map_and_reports_its_quality() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = write_room(dir.path());
    let out = dir.path().join("room.toml");
    let o = import(yaml.to_str().unwrap(), out.to_str().unwrap(), &["--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["walls"], 4);
    // Inner faces of a one-cell border: (4 − 0.1) + (3 − 0.1) metres, twice.
    let len = j["wall_length_m"].as_f64().unwrap();
    assert!((len - 13.6).abs() < 0.11, "{len}");
    assert_eq!(j["boundary_share"], 1.0);
    assert_eq!(j["wall_share"], 1.0);
    assert_eq!(j["ignored_keys"], serde_json::json!(["map_type"]));
    assert_eq!(j["size_cells"], serde_json::json!([80, 60]));
    let map = Map::from_toml_str(&std::fs::read_to_string(&out).unwrap(), "room.toml").unwrap();
    assert_eq!(map.name, "room");
    let b = map.bounds();
    assert!(
        (b.min_x_m + 1.95).abs() < 0.051 && (b.max_y_m - 1.45).abs() < 0.051,
        "in the map frame: {b:?}"
    );
    // The raster itself as a simulator world: the ring's outer and inner outlines.
    let world = dir.path().join("world.toml");
    let o = import(
        yaml.to_str().unwrap(),
        out.to_str().unwrap(),
        &["--world-out", world.to_str().unwrap(), "--json"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(j["world_walls"], 8);
    let w = Map::from_toml_str(&std::fs::read_to_string(&world).unwrap(), "world.toml").unwrap();
    let b = w.bounds();
    assert!(
        (b.min_x_m + 2.0).abs() < 1e-9 && (b.max_x_m - 2.0).abs() < 1e-9,
        "the raster's edge: {b:?}"
    );
    // The human summary notes the ignored key.
    let o = import(yaml.to_str().unwrap(), out.to_str().unwrap(), &[]);
    assert!(o.status.success());
    let s = text(&o.stdout);
    assert!(
        s.contains("key `map_type` ignored") && s.contains("4 walls"),
        "{s}"
    );
}

#[test]
fn bad_input_exits_2_naming_the_file_and_a_failed_write_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = write_room(dir.path());
    let out = dir.path().join("o.toml");
    let o = out.to_str().unwrap();
    // A YAML naming an image that is not there (the real-world `empty.pgm` case).
    let broken = dir.path().join("empty_room.yaml");
    std::fs::write(
        &broken,
        std::fs::read_to_string(&yaml)
            .unwrap()
            .replace("room.pgm", "empty.pgm"),
    )
    .unwrap();
    std::fs::copy(
        dir.path().join("room.pgm"),
        dir.path().join("empty_room.pgm"),
    )
    .unwrap();
    let r = import(broken.to_str().unwrap(), o, &[]);
    assert_eq!(r.status.code(), Some(2));
    let e = text(&r.stderr);
    assert!(
        e.contains("empty_room.yaml: `image: empty.pgm` names")
            && e.contains("image files beside it: empty_room.pgm"),
        "{e}"
    );
    // Bad thresholds.
    let bad = dir.path().join("bad.yaml");
    std::fs::write(
        &bad,
        std::fs::read_to_string(&yaml)
            .unwrap()
            .replace("free_thresh: 0.196", "free_thresh: 0.8"),
    )
    .unwrap();
    let r = import(bad.to_str().unwrap(), o, &[]);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        text(&r.stderr).contains("bad.yaml: free_thresh 0.8 must be below occupied_thresh 0.65"),
        "{}",
        text(&r.stderr)
    );
    // Unsupported depth.
    std::fs::write(dir.path().join("deep.pgm"), b"P5 1 1 65535\n\0\0").unwrap();
    let deep = dir.path().join("deep.yaml");
    std::fs::write(
        &deep,
        std::fs::read_to_string(&yaml)
            .unwrap()
            .replace("room.pgm", "deep.pgm"),
    )
    .unwrap();
    let r = import(deep.to_str().unwrap(), o, &[]);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        text(&r.stderr).contains("deep.pgm: unsupported depth"),
        "{}",
        text(&r.stderr)
    );
    // Bad option.
    let r = import(yaml.to_str().unwrap(), o, &["--split-tolerance-m", "-1"]);
    assert_eq!(r.status.code(), Some(2));
    // A good map whose output cannot be written: a runtime failure.
    let nowhere = dir.path().join("no/such/dir/o.toml");
    let r = import(yaml.to_str().unwrap(), nowhere.to_str().unwrap(), &[]);
    assert_eq!(r.status.code(), Some(1), "{}", text(&r.stderr));
    assert!(text(&r.stderr).contains("writing"), "{}", text(&r.stderr));
}

#[test]
fn export_writes_yaml_and_pgm_that_import_back() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("office-lines.yaml");
    let r = fuzzyloc(&[
        "map",
        "export",
        "office",
        "--yaml",
        yaml.to_str().unwrap(),
        "--json",
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert_eq!(j["resolution_m"], 0.05);
    let pgm = std::fs::read(dir.path().join("office-lines.pgm")).unwrap();
    assert!(pgm.starts_with(b"P5\n"));
    let meta = std::fs::read_to_string(&yaml).unwrap();
    assert!(
        meta.contains("image: office-lines.pgm\n") && meta.contains("mode: trinary\n"),
        "{meta}"
    );
    let out = dir.path().join("back.toml");
    let r = import(yaml.to_str().unwrap(), out.to_str().unwrap(), &["--json"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let j: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert!(
        j["boundary_share"].as_f64().unwrap() >= 0.99
            && j["worst_wall_share"].as_f64().unwrap() >= 0.9,
        "{j}"
    );
    // A bad resolution is a usage error; an unwritable place a runtime one.
    let r = fuzzyloc(&[
        "map",
        "export",
        "office",
        "--yaml",
        yaml.to_str().unwrap(),
        "--resolution-m",
        "0",
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(
        text(&r.stderr).contains("resolution_m 0"),
        "{}",
        text(&r.stderr)
    );
    let nowhere = dir.path().join("no/such/x.yaml");
    let r = fuzzyloc(&[
        "map",
        "export",
        "office",
        "--yaml",
        nowhere.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(1));
    assert!(
        text(&r.stderr).contains("cannot write"),
        "{}",
        text(&r.stderr)
    );
}
