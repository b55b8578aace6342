//! The map_server / nav2_map_server YAML metadata: reading and writing.

use std::path::{Path, PathBuf};

use yaml_rust2::{Yaml, YamlLoader};

use crate::error::ImportError;

/// How pixel values become occupancy (the map_server `mode` key).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Occupied above `occupied_thresh`, free below `free_thresh`, unknown between (default).
    Trinary,
    /// As trinary, but values between the thresholds are graded occupancy, and a pixel that is
    /// not fully opaque is unknown. For walls a graded cell is neither free nor occupied.
    Scale,
    /// The 8-bit value is the occupancy in percent (0..=100; anything above is unknown);
    /// `negate` does not apply. For walls the thresholds are applied to value / 100.
    Raw,
}

impl Mode {
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Trinary => "trinary",
            Mode::Scale => "scale",
            Mode::Raw => "raw",
        }
    }
}

/// The metadata of a ROS occupancy map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapMetadata {
    /// The `image` value as written.
    pub image: String,
    /// `image` resolved against the YAML file's directory (absolute paths stay as they are).
    pub image_path: PathBuf,
    pub resolution_m: f64,
    /// Pose of the lower-left corner of the lower-left pixel in the map frame.
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    /// Counter-clockwise rotation of the raster about that corner.
    pub origin_yaw_rad: f64,
    pub negate: bool,
    pub occupied_thresh: f64,
    pub free_thresh: f64,
    pub mode: Mode,
    /// Keys that map_server does not read either (e.g. `map_type`): ignored.
    pub ignored_keys: Vec<String>,
}

/// Largest |origin| accepted, metres (the line map's own bound, see `fuzzyloc_core::map`).
const MAX_ORIGIN_M: f64 = fuzzyloc_core::map::MAX_COORDINATE_M;

impl MapMetadata {
    /// Parses the YAML text of `yaml_path` (the path only names the file in errors and anchors
    /// a relative `image`).
    pub fn parse(text: &str, yaml_path: &Path) -> Result<MapMetadata, ImportError> {
        let path = yaml_path.to_path_buf();
        let key_err = |key: &str, reason: String| ImportError::Key {
            path: path.clone(),
            key: key.to_string(),
            reason,
        };
        let docs = YamlLoader::load_from_str(text).map_err(|e| ImportError::Yaml {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let Some(Yaml::Hash(hash)) = docs.first() else {
            return Err(ImportError::Yaml {
                path,
                reason: "expected a mapping of keys (image, resolution, origin, ...)".into(),
            });
        };
        let mut ignored_keys = Vec::new();
        for k in hash.keys() {
            let name = scalar_text(k);
            if !matches!(
                name.as_str(),
                "image"
                    | "resolution"
                    | "origin"
                    | "negate"
                    | "occupied_thresh"
                    | "free_thresh"
                    | "mode"
            ) {
                tracing::info!(
                    "{}: ignoring key `{name}` (not read by map_server either)",
                    yaml_path.display()
                );
                ignored_keys.push(name);
            }
        }
        let get = |key: &str| hash.get(&Yaml::String(key.to_string()));
        let require = |key: &str| {
            get(key).ok_or_else(|| key_err(key, "missing (map_server requires it)".into()))
        };

        let image = match require("image")? {
            Yaml::String(s) if !s.trim().is_empty() => s.trim().to_string(),
            other => {
                return Err(key_err(
                    "image",
                    format!("must be a file name, got {}", describe(other)),
                ))
            }
        };
        let resolution_m = number(require("resolution")?)
            .filter(|r| r.is_finite() && *r > 0.0 && *r <= 100.0)
            .ok_or_else(|| {
                key_err(
                    "resolution",
                    format!(
                        "must be metres per pixel in (0, 100], got {}",
                        describe(get("resolution").unwrap_or(&Yaml::Null))
                    ),
                )
            })?;
        let origin = match require("origin")? {
            Yaml::Array(a) if a.len() == 3 => a.iter().map(number).collect::<Option<Vec<f64>>>(),
            _ => None,
        }
        .filter(|o| o.iter().all(|v| v.is_finite()) && o[0].abs() <= MAX_ORIGIN_M && o[1].abs() <= MAX_ORIGIN_M)
        .ok_or_else(|| key_err("origin", format!("must be [x, y, yaw] (metres, metres, radians; x and y within ±{MAX_ORIGIN_M:.0} m), got {}", describe(get("origin").unwrap_or(&Yaml::Null)))))?;
        let negate = match require("negate")? {
            Yaml::Integer(0) | Yaml::Boolean(false) => false,
            Yaml::Integer(1) | Yaml::Boolean(true) => true,
            other => {
                return Err(key_err(
                    "negate",
                    format!("must be 0 or 1, got {}", describe(other)),
                ))
            }
        };
        let thresh = |key: &str| -> Result<f64, ImportError> {
            number(require(key)?)
                .filter(|t| (0.0..=1.0).contains(t))
                .ok_or_else(|| {
                    key_err(
                        key,
                        format!(
                            "must be a probability in [0, 1], got {}",
                            describe(get(key).unwrap_or(&Yaml::Null))
                        ),
                    )
                })
        };
        let occupied_thresh = thresh("occupied_thresh")?;
        let free_thresh = thresh("free_thresh")?;
        if free_thresh >= occupied_thresh {
            return Err(ImportError::Thresholds {
                path,
                free_thresh,
                occupied_thresh,
            });
        }
        let mode = match get("mode") {
            None => Mode::Trinary,
            Some(Yaml::String(s)) => match s.trim().to_ascii_lowercase().as_str() {
                "trinary" => Mode::Trinary,
                "scale" => Mode::Scale,
                "raw" => Mode::Raw,
                _ => {
                    return Err(key_err(
                        "mode",
                        format!("`{s}`: expected trinary, scale or raw"),
                    ))
                }
            },
            Some(other) => {
                return Err(key_err(
                    "mode",
                    format!("must be trinary, scale or raw, got {}", describe(other)),
                ))
            }
        };
        let image_path = {
            let p = Path::new(&image);
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                yaml_path.parent().unwrap_or(Path::new("")).join(p)
            }
        };
        Ok(MapMetadata {
            image,
            image_path,
            resolution_m,
            origin_x_m: origin[0],
            origin_y_m: origin[1],
            origin_yaw_rad: origin[2],
            negate,
            occupied_thresh,
            free_thresh,
            mode,
            ignored_keys,
        })
    }

    /// The YAML text map_server reads (image name relative to the YAML's directory).
    pub fn to_yaml_string(&self) -> String {
        format!(
            "image: {}\nmode: {}\nresolution: {}\norigin: [{}, {}, {}]\nnegate: {}\noccupied_thresh: {}\nfree_thresh: {}\n",
            self.image,
            self.mode.name(),
            self.resolution_m,
            self.origin_x_m,
            self.origin_y_m,
            self.origin_yaw_rad,
            u8::from(self.negate),
            self.occupied_thresh,
            self.free_thresh
        )
    }
}

fn number(v: &Yaml) -> Option<f64> {
    match v {
        Yaml::Real(_) => v.as_f64(),
        Yaml::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn scalar_text(v: &Yaml) -> String {
    match v {
        Yaml::String(s) | Yaml::Real(s) => s.clone(),
        Yaml::Integer(i) => i.to_string(),
        Yaml::Boolean(b) => b.to_string(),
        other => format!("{other:?}"),
    }
}

/// A short description of a YAML value for an error message.
fn describe(v: &Yaml) -> String {
    match v {
        Yaml::Null | Yaml::BadValue => "nothing".into(),
        Yaml::Array(a) => format!(
            "a list of {} ({})",
            a.len(),
            a.iter().map(describe).collect::<Vec<_>>().join(", ")
        ),
        Yaml::Hash(_) => "a mapping".into(),
        Yaml::String(s) => format!("`{s}`"),
        other => scalar_text(other),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "image: room.pgm\nresolution: 0.05\norigin: [-1.5, 2, 0.3]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmap_type: occupancy\n";

    fn parse(text: &str) -> Result<MapMetadata, ImportError> {
        MapMetadata::parse(text, Path::new("/maps/room.yaml"))
    }

    #[test]
    fn reads_every_key_resolves_the_image_and_notes_unknown_keys() {
        let m = parse(GOOD).unwrap();
        assert_eq!(m.image_path, Path::new("/maps/room.pgm"));
        assert_eq!(
            (m.resolution_m, m.origin_x_m, m.origin_y_m, m.origin_yaw_rad),
            (0.05, -1.5, 2.0, 0.3)
        );
        assert!(!m.negate);
        assert_eq!((m.occupied_thresh, m.free_thresh), (0.65, 0.196));
        assert_eq!(m.mode, Mode::Trinary);
        assert_eq!(m.ignored_keys, vec!["map_type".to_string()]);
        let abs = parse(&GOOD.replace("room.pgm", "/elsewhere/x.png")).unwrap();
        assert_eq!(abs.image_path, Path::new("/elsewhere/x.png"));
        let m = parse(&format!("{GOOD}mode: scale\n")).unwrap();
        assert_eq!(m.mode, Mode::Scale);
        let m = parse(&GOOD.replace("negate: 0", "negate: true")).unwrap();
        assert!(m.negate);
    }

    #[test]
    fn written_metadata_reads_back() {
        let mut m = parse(GOOD).unwrap();
        m.mode = Mode::Raw;
        m.ignored_keys.clear();
        let again = MapMetadata::parse(&m.to_yaml_string(), Path::new("/maps/room.yaml")).unwrap();
        assert_eq!(again, m);
    }

    #[test]
    fn bad_values_name_the_file_and_key() {
        let cases = [
            (
                GOOD.replace("occupied_thresh: 0.65", "occupied_thresh: 1.5"),
                "occupied_thresh",
                "[0, 1]",
            ),
            (
                GOOD.replace("free_thresh: 0.196", "free_thresh: -0.1"),
                "free_thresh",
                "[0, 1]",
            ),
            (
                GOOD.replace("resolution: 0.05", "resolution: 0"),
                "resolution",
                "(0, 100]",
            ),
            (
                GOOD.replace("[-1.5, 2, 0.3]", "[-1.5, 2]"),
                "origin",
                "a list of 2",
            ),
            (
                GOOD.replace("[-1.5, 2, 0.3]", "[1e9, 2, 0]"),
                "origin",
                "±10000 m",
            ),
            (GOOD.replace("negate: 0", "negate: 2"), "negate", "0 or 1"),
            (GOOD.replace("image: room.pgm\n", ""), "image", "missing"),
            (
                format!("{GOOD}mode: fancy\n"),
                "mode",
                "trinary, scale or raw",
            ),
        ];
        for (text, key, says) in cases {
            let e = parse(&text).unwrap_err();
            let msg = e.to_string();
            assert!(
                matches!(&e, ImportError::Key { key: k, .. } if k == key),
                "{key}: {msg}"
            );
            assert!(msg.starts_with("/maps/room.yaml: `"), "{msg}");
            assert!(msg.contains(says), "{key}: {msg}");
        }
        let e = parse(&GOOD.replace("free_thresh: 0.196", "free_thresh: 0.7")).unwrap_err();
        assert!(
            matches!(e, ImportError::Thresholds { free_thresh, occupied_thresh, .. } if free_thresh == 0.7 && occupied_thresh == 0.65)
        );
        assert!(
            e.to_string().contains("must be below occupied_thresh"),
            "{e}"
        );
        let e = parse("image: [unclosed").unwrap_err();
        assert!(matches!(e, ImportError::Yaml { .. }), "{e}");
        let e = parse("- a\n- b\n").unwrap_err();
        assert!(e.to_string().contains("expected a mapping"), "{e}");
    }
}
