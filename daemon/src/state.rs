//! The state file: the last reliable pose, written atomically (temp file + rename) so a crash
//! mid-write never leaves a torn file, read on start when `start_from_state` is set.

use std::io::Write;
use std::path::Path;

/// A saved pose (world frame), the map it belongs to, when it was saved and the odometry of
/// that moment: a restart must know how old the pose is and how far the robot moved since.
#[derive(Debug, Clone, PartialEq)]
pub struct SavedPose {
    pub map: String,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub reliability: f64,
    /// Wall-clock time of the save, seconds since the Unix epoch (0 until saved).
    pub saved_unix_s: f64,
    /// The hw process's cumulative odometry at the pose's scan, if there was odometry.
    pub odometry: Option<SavedOdometry>,
}

/// A cumulative odometry pose and its sample number (the stream of one hw process).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SavedOdometry {
    pub seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

/// Seconds since the Unix epoch now (the state file's clock; not the monotonic one, which
/// starts again at boot).
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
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
        let mut s = format!(
            "# fuzzylocd: last reliable pose (world frame)\nmap = {:?}\nx_m = {:?}\ny_m = {:?}\n\
             heading_rad = {:?}\nreliability = {:?}\nsaved_unix_s = {:?}\n",
            self.map, self.x_m, self.y_m, self.heading_rad, self.reliability, self.saved_unix_s
        );
        if let Some(o) = &self.odometry {
            s.push_str(&format!(
                "[odometry]                   # cumulative, of the hw process's stream\n\
                 seq = {}\nx_m = {:?}\ny_m = {:?}\nheading_rad = {:?}\n",
                o.seq, o.x_m, o.y_m, o.heading_rad
            ));
        }
        s
    }

    /// The age of the saved pose at `now_unix_s`; `None` when the file has no time or the time
    /// lies in the future (a clock that jumped): such a file cannot be trusted as recent.
    pub fn age_s(&self, now_unix_s: f64) -> Option<f64> {
        let age = now_unix_s - self.saved_unix_s;
        (self.saved_unix_s > 0.0 && age > -1.0).then_some(age.max(0.0))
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
        // A file of an older daemon has no time: it parses, and is then too old to use.
        let saved_unix_s = if t.contains_key("saved_unix_s") {
            num("saved_unix_s")?
        } else {
            0.0
        };
        let odometry = match t.get("odometry") {
            None => None,
            Some(toml::Value::Table(o)) => {
                let onum = |key: &str| -> Result<f64, StateError> {
                    match o.get(key) {
                        Some(toml::Value::Float(f)) if f.is_finite() => Ok(*f),
                        Some(toml::Value::Integer(i)) => Ok(*i as f64),
                        _ => Err(bad(&format!("odometry.{key}"), "missing or not a number")),
                    }
                };
                let seq = match o.get("seq") {
                    Some(toml::Value::Integer(i)) if *i >= 0 => *i as u64,
                    _ => return Err(bad("odometry.seq", "missing or not an integer")),
                };
                Some(SavedOdometry {
                    seq,
                    x_m: onum("x_m")?,
                    y_m: onum("y_m")?,
                    heading_rad: onum("heading_rad")?,
                })
            }
            Some(_) => return Err(bad("odometry", "must be a table")),
        };
        Ok(SavedPose {
            map,
            x_m: num("x_m")?,
            y_m: num("y_m")?,
            heading_rad: num("heading_rad")?,
            reliability: num("reliability")?,
            saved_unix_s,
            odometry,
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
            saved_unix_s: 1_766_300_000.25,
            odometry: Some(SavedOdometry {
                seq: 42,
                x_m: 3.5,
                y_m: -0.25,
                heading_rad: 7.0,
            }),
        };
        p.save(&path).unwrap();
        assert_eq!(SavedPose::load(&path).unwrap(), p, "bit-exact round trip");
        assert!(!path.with_extension("tmp").exists());
        assert_eq!(p.age_s(1_766_300_010.25), Some(10.0));
        assert_eq!(p.age_s(1_766_299_000.0), None, "saved in the future");
        let old = SavedPose::parse(
            "map = \"office\"\nx_m = 1\ny_m = 2\nheading_rad = 0\nreliability = 1\n",
            "s",
        )
        .unwrap();
        assert_eq!(
            old.age_s(unix_now_s()),
            None,
            "a file without time is never recent"
        );
        let e = SavedPose::parse(
            &format!(
                "{}[odometry]\nseq = 1\n",
                p.to_toml().split("[odometry]").next().unwrap()
            ),
            "s",
        )
        .unwrap_err();
        assert!(e.to_string().contains("odometry.x_m"), "{e}");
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
