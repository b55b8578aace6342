//! The state file: the last reliable pose, written atomically (temp file + rename) so a crash
//! mid-write never leaves a torn file, read on start when `start_from_state` is set.

use std::io::Write;
use std::path::Path;

/// A saved pose (world frame) and the map it belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedPose {
    pub map: String,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub reliability: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("{path}: {reason}")]
    Io { path: String, reason: String },
    #[error("{path}: key `{key}`: {reason}")]
    Bad {
        path: String,
        key: String,
        reason: String,
    },
}

impl SavedPose {
    pub fn to_toml(&self) -> String {
        format!(
            "# fuzzylocd: last reliable pose (world frame)\nmap = {:?}\nx_m = {:?}\ny_m = {:?}\n\
             heading_rad = {:?}\nreliability = {:?}\n",
            self.map, self.x_m, self.y_m, self.heading_rad, self.reliability
        )
    }

    pub fn save(&self, path: &Path) -> Result<(), StateError> {
        let io = |e: std::io::Error| StateError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let tmp = path.with_extension("tmp");
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(self.to_toml().as_bytes()).map_err(io)?;
        f.sync_all().map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn load(path: &Path) -> Result<SavedPose, StateError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| StateError::Io {
            path: shown.clone(),
            reason: e.to_string(),
        })?;
        Self::parse(&text, &shown)
    }

    pub fn parse(text: &str, path: &str) -> Result<SavedPose, StateError> {
        let t: toml::Table = text.parse().map_err(|e: toml::de::Error| StateError::Io {
            path: path.to_string(),
            reason: e.message().to_string(),
        })?;
        let bad = |key: &str, reason: &str| StateError::Bad {
            path: path.to_string(),
            key: key.to_string(),
            reason: reason.to_string(),
        };
        let num = |key: &str| -> Result<f64, StateError> {
            match t.get(key) {
                Some(toml::Value::Float(f)) if f.is_finite() => Ok(*f),
                Some(toml::Value::Integer(i)) => Ok(*i as f64),
                Some(_) => Err(bad(key, "must be a finite number")),
                None => Err(bad(key, "missing")),
            }
        };
        let map = match t.get("map") {
            Some(toml::Value::String(s)) => s.clone(),
            _ => return Err(bad("map", "missing or not a string")),
        };
        Ok(SavedPose {
            map,
            x_m: num("x_m")?,
            y_m: num("y_m")?,
            heading_rad: num("heading_rad")?,
            reliability: num("reliability")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn save_load_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pose.toml");
        let p = SavedPose {
            map: "office".into(),
            x_m: 1.25,
            y_m: -3.5,
            heading_rad: 0.1 + 0.2,
            reliability: 0.75,
        };
        p.save(&path).unwrap();
        assert_eq!(SavedPose::load(&path).unwrap(), p, "bit-exact round trip");
        assert!(!path.with_extension("tmp").exists());
    }

    #[test]
    fn bad_files_name_the_key() {
        let e = SavedPose::parse("map = \"office\"\nx_m = 1\ny_m = \"a\"\n", "s").unwrap_err();
        assert!(e.to_string().contains("`y_m`"), "{e}");
        let e = SavedPose::parse("x_m = 1", "s").unwrap_err();
        assert!(e.to_string().contains("`map`"), "{e}");
        assert!(SavedPose::load(Path::new("/nonexistent/p")).is_err());
    }
}
