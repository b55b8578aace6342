//! The bench's scenarios: the built-in ones (embedded, so `fuzzyloc-bench office` works from any
//! directory), scenario files, and what the bench itself needs to know of a scenario (the map,
//! the laser, the encoder bridge, the timed events). The emulator parses the full format
//! (hw/sim/src/scenario.rs); the bench reads only these keys, and writes the run's copy with
//! its private device paths, service root, duration and speed.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::map::Map;
use toml::{Table, Value};

/// Built-in scenarios: name and file text (hw/scenarios/).
pub const BUILTIN: [(&str, &str); 4] = [
    ("office", include_str!("../../../hw/scenarios/office.toml")),
    (
        "basement",
        include_str!("../../../hw/scenarios/basement.toml"),
    ),
    (
        "office-kidnap",
        include_str!("../../../hw/scenarios/office-kidnap.toml"),
    ),
    (
        "office-faults",
        include_str!("../../../hw/scenarios/office-faults.toml"),
    ),
];

/// What kind of targets a scenario is judged by ([`super::report::targets`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Office,
    Basement,
    Kidnap,
    Faults,
}

impl Kind {
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Office => "office",
            Kind::Basement => "basement",
            Kind::Kidnap => "kidnap",
            Kind::Faults => "faults",
        }
    }
}

/// A timed event of the scenario, as far as the scorer cares.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedEvent {
    pub at_s: f64,
    pub kind: String,
    pub duration_s: f64,
    /// "lms", "encoders" or "" (kinds without a device).
    pub device: String,
}

/// A scenario as the bench sees it.
#[derive(Debug, Clone)]
pub struct BenchScenario {
    pub name: String,
    /// The whole file (rewritten for the run by [`BenchScenario::for_run`]).
    pub table: Table,
    /// The world map (walls, the map's and the scenario's clutter) for the figures; the
    /// localizer knows only the walls.
    pub world_map: Map,
    /// How the daemon's config names the map: a built-in name or an absolute file path.
    pub map_for_daemon: String,
    pub laser_mount: Pose2,
    pub angle_deg: u32,
    pub resolution_cdeg: u32,
    pub units: String,
    pub bridge_kind: String,
    /// Encoder calibration the hw process must use (the nominal values of the emulated robot).
    pub ticks_per_m: f64,
    pub track_width_m: f64,
    pub rflex_ticks_per_m: f64,
    pub rflex_ticks_per_deg: f64,
    pub duration_s: f64,
    pub power_up_delay_s: f64,
    pub crc_corruption_rate: f64,
    pub events: Vec<TimedEvent>,
}

fn get<'a>(t: &'a Table, path: &[&str]) -> Option<&'a Value> {
    let (last, head) = path.split_last()?;
    let mut cur = t;
    for k in head {
        cur = cur.get(*k)?.as_table()?;
    }
    cur.get(*last)
}

fn num(t: &Table, path: &[&str], default: f64, origin: &str) -> Result<f64> {
    match get(t, path) {
        None => Ok(default),
        Some(Value::Float(f)) => Ok(*f),
        Some(Value::Integer(i)) => Ok(*i as f64),
        Some(v) => bail!("{origin}: `{}` must be a number, found {v}", path.join(".")),
    }
}

fn string(t: &Table, path: &[&str], default: &str, origin: &str) -> Result<String> {
    match get(t, path) {
        None => Ok(default.to_string()),
        Some(Value::String(s)) => Ok(s.clone()),
        Some(v) => bail!("{origin}: `{}` must be a string, found {v}", path.join(".")),
    }
}

impl BenchScenario {
    /// A built-in name (see [`BUILTIN`]) or a path to a scenario file.
    pub fn resolve(spec: &str) -> Result<BenchScenario> {
        if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == spec) {
            return Self::parse(text, &format!("built-in scenario {name}"), None);
        }
        let path = Path::new(spec);
        if !path.exists() {
            let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
            bail!(
                "no scenario {spec:?}: not a built-in name ({}) and no such file",
                names.join(", ")
            );
        }
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let base = path
            .canonicalize()
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf));
        Self::parse(&text, &path.display().to_string(), base.as_deref())
    }

    /// Parses scenario text; `base_dir` resolves a relative `world.map_file`.
    pub fn parse(text: &str, origin: &str, base_dir: Option<&Path>) -> Result<BenchScenario> {
        let table: Table = text
            .parse()
            .with_context(|| format!("{origin}: not valid TOML"))?;
        let default_name = Path::new(origin)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        let name = string(&table, &["name"], &default_name, origin)?;
        let (_localizer_map, map_for_daemon) = match (
            get(&table, &["world", "map"]).and_then(Value::as_str),
            get(&table, &["world", "map_file"]).and_then(Value::as_str),
        ) {
            (Some(_), Some(_)) => bail!("{origin}: give one of `world.map` and `world.map_file`"),
            (None, Some(f)) => {
                let p = match base_dir {
                    Some(b) => b.join(f),
                    None => PathBuf::from(f),
                };
                let text = std::fs::read_to_string(&p)
                    .with_context(|| format!("{origin}: world.map_file {}", p.display()))?;
                let map = Map::from_toml_str(&text, &p.display().to_string())?;
                let abs = p.canonicalize().unwrap_or(p);
                (map, abs.display().to_string())
            }
            (m, None) => {
                let m = m.unwrap_or("office");
                let map = fuzzyloc_core::map::builtin(m).with_context(|| {
                    format!(
                        "{origin}: world.map = {m:?} is not a built-in map ({})",
                        fuzzyloc_core::map::BUILTIN_MAPS.join(", ")
                    )
                })?;
                (map, m.to_string())
            }
        };
        // A localizer map of its own (lines imported from the raster the world is drawn from).
        let map_for_daemon =
            match get(&table, &["world", "localizer_map_file"]).and_then(Value::as_str) {
                None => map_for_daemon,
                Some(f) => {
                    let p = base_dir.map_or_else(|| PathBuf::from(f), |b| b.join(f));
                    let text = std::fs::read_to_string(&p).with_context(|| {
                        format!("{origin}: world.localizer_map_file {}", p.display())
                    })?;
                    Map::from_toml_str(&text, &p.display().to_string())?;
                    p.canonicalize().unwrap_or(p).display().to_string()
                }
            };
        let mount = match get(&table, &["laser", "mount"]) {
            None => Pose2::new(0.2, 0.0, 0.0),
            Some(Value::Array(a)) if a.len() == 3 => {
                let f: Vec<f64> = a
                    .iter()
                    .map(|v| v.as_float().or(v.as_integer().map(|i| i as f64)))
                    .collect::<Option<_>>()
                    .with_context(|| format!("{origin}: laser.mount must be 3 numbers"))?;
                Pose2::new(f[0], f[1], f[2].to_radians())
            }
            Some(v) => bail!("{origin}: laser.mount must be [x_m, y_m, heading_deg], found {v}"),
        };
        // The emulator's own parser: the scenario must be valid for it, and its world (the map's
        // clutter plus the scenario's) is what the figures draw.
        let mut full = fuzzyloc_sim::Scenario::from_toml_str(text, origin)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        full.base_dir = base_dir.map(Path::to_path_buf);
        let world_map = full.world().map_err(|e| anyhow::anyhow!("{e}"))?.map;
        let mut events = Vec::new();
        if let Some(list) = table.get("events").and_then(Value::as_array) {
            for (i, e) in list.iter().enumerate() {
                let e = e
                    .as_table()
                    .with_context(|| format!("{origin}: events[{i}] must be a table"))?;
                events.push(TimedEvent {
                    at_s: num(e, &["at_s"], 0.0, origin)?,
                    kind: string(e, &["kind"], "", origin)?,
                    duration_s: num(e, &["duration_s"], 0.0, origin)?,
                    device: string(e, &["device"], "", origin)?,
                });
            }
        }
        Ok(BenchScenario {
            name,
            world_map,
            map_for_daemon,
            laser_mount: mount,
            angle_deg: num(&table, &["laser", "angle_deg"], 180.0, origin)? as u32,
            resolution_cdeg: num(&table, &["laser", "resolution_cdeg"], 100.0, origin)? as u32,
            units: string(&table, &["laser", "units"], "mm", origin)?,
            bridge_kind: string(&table, &["encoder_bridge", "kind"], "arduino", origin)?,
            ticks_per_m: num(&table, &["encoders", "ticks_per_m"], 4000.0, origin)?,
            track_width_m: num(&table, &["encoders", "track_width_m"], 0.55, origin)?,
            rflex_ticks_per_m: num(
                &table,
                &["encoder_bridge", "dist_ticks_per_m"],
                90810.0,
                origin,
            )?,
            rflex_ticks_per_deg: full.encoder_bridge.angle_ticks_per_deg,
            duration_s: num(&table, &["duration_s"], 0.0, origin)?,
            power_up_delay_s: num(&table, &["lms", "power_up_delay_s"], 0.5, origin)?,
            crc_corruption_rate: num(&table, &["lms", "crc_corruption_rate"], 0.0, origin)?,
            events,
            table,
        })
    }

    pub fn has_kidnap(&self) -> bool {
        self.events.iter().any(|e| e.kind == "kidnap")
    }

    /// Fault events (everything but a kidnap) or a CRC corruption rate.
    pub fn has_faults(&self) -> bool {
        self.crc_corruption_rate > 0.0 || self.events.iter().any(|e| e.kind != "kidnap")
    }

    pub fn kind(&self) -> Kind {
        if self.has_kidnap() {
            Kind::Kidnap
        } else if self.has_faults() {
            Kind::Faults
        } else if self.map_for_daemon == "basement" {
            Kind::Basement
        } else {
            Kind::Office
        }
    }

    /// Fault windows in seconds since the start of the scenario: the event's own duration, plus
    /// for a power cycle the LMS's power-up delay and about 2 s of re-initialisation.
    pub fn fault_windows_s(&self) -> Vec<(&'static str, f64, f64)> {
        self.events
            .iter()
            .filter_map(|e| {
                let (label, len) = match e.kind.as_str() {
                    "unplug" => ("unplug", e.duration_s),
                    "stall" => ("stall", e.duration_s),
                    "encoder_stall" => ("encoder stall", e.duration_s),
                    "power_cycle" => ("power cycle", e.duration_s + self.power_up_delay_s + 2.0),
                    "garbage" => ("garbage", 0.2),
                    _ => return None,
                };
                Some((label, e.at_s, e.at_s + len))
            })
            .collect()
    }

    /// The run's copy of the scenario: private device paths, the run's service root, the
    /// duration (the emulator's own exit time is a safety net a little after the bench's end)
    /// and the robot's speeds scaled by `speed`.
    pub fn for_run(
        &self,
        root: &str,
        lms_path: &Path,
        enc_path: &Path,
        duration_s: f64,
        speed: f64,
    ) -> Result<String> {
        let mut t = self.table.clone();
        let table_mut = |t: &mut Table, k: &str| -> Result<Table> {
            match t.remove(k) {
                None => Ok(Table::new()),
                Some(Value::Table(x)) => Ok(x),
                Some(v) => bail!("scenario `{k}` must be a table, found {v}"),
            }
        };
        t.insert("duration_s".into(), Value::Float(duration_s + 30.0));
        let mut lms = table_mut(&mut t, "lms")?;
        lms.insert("path".into(), Value::String(lms_path.display().to_string()));
        t.insert("lms".into(), Value::Table(lms));
        let mut enc = table_mut(&mut t, "encoder_bridge")?;
        if enc.get("kind").and_then(Value::as_str) != Some("none") {
            enc.insert("path".into(), Value::String(enc_path.display().to_string()));
        }
        t.insert("encoder_bridge".into(), Value::Table(enc));
        let mut truth = table_mut(&mut t, "truth")?;
        truth.insert("publish".into(), Value::Boolean(true));
        truth.insert("root".into(), Value::String(root.into()));
        // One truth sample per scan telegram: the bench counts emitted scans by them.
        truth.insert("rate_hz".into(), Value::Float(0.0));
        t.insert("truth".into(), Value::Table(truth));
        if (speed - 1.0).abs() > 1e-12 {
            let mut robot = table_mut(&mut t, "robot")?;
            for (k, default) in [("speed_m_s", 0.4), ("turn_rate_deg_s", 30.0)] {
                let v = num(&robot, &[k], default, "scenario")?;
                robot.insert(k.into(), Value::Float(v * speed));
            }
            t.insert("robot".into(), Value::Table(robot));
        }
        if let Some(m) = get(&self.table, &["world", "map_file"]).and_then(Value::as_str) {
            // The run's copy lives elsewhere: make the map path absolute.
            if Path::new(m).is_relative() {
                let mut w = table_mut(&mut t, "world")?;
                w.insert(
                    "map_file".into(),
                    Value::String(self.map_for_daemon.clone()),
                );
                t.insert("world".into(), Value::Table(w));
            }
        }
        Ok(toml::to_string(&t)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_parse_with_their_kinds() {
        let kinds: Vec<(String, Kind)> = BUILTIN
            .iter()
            .map(|(n, _)| {
                let s = BenchScenario::resolve(n).unwrap();
                (s.name.clone(), s.kind())
            })
            .collect();
        assert_eq!(kinds[0], ("office".to_string(), Kind::Office));
        assert_eq!(kinds[1], ("basement".to_string(), Kind::Basement));
        assert_eq!(kinds[2].1, Kind::Kidnap);
        assert_eq!(kinds[3].1, Kind::Faults);
        let office = BenchScenario::resolve("office").unwrap();
        assert_eq!((office.angle_deg, office.resolution_cdeg), (180, 50));
        assert!((office.laser_mount.x_m - 0.2).abs() < 1e-12);
        assert_eq!(office.world_map.name, "office");
    }

    #[test]
    fn fault_windows_of_the_faults_scenario() {
        let s = BenchScenario::resolve("office-faults").unwrap();
        let w = s.fault_windows_s();
        assert_eq!(w.len(), 3);
        assert_eq!(w[0], ("unplug", 15.0, 17.0));
        assert_eq!(w[1].0, "encoder stall");
        assert_eq!(w[2].0, "power cycle");
        assert!((w[2].2 - 42.5).abs() < 1e-9);
        assert!((s.crc_corruption_rate - 0.01).abs() < 1e-12);
    }

    #[test]
    fn the_run_copy_has_private_paths_root_and_scaled_speed() {
        let s = BenchScenario::resolve("office").unwrap();
        let text = s
            .for_run(
                "bench-1",
                Path::new("/tmp/x/lms0"),
                Path::new("/tmp/x/enc0"),
                20.0,
                2.0,
            )
            .unwrap();
        let t: Table = text.parse().unwrap();
        assert_eq!(t["lms"]["path"].as_str(), Some("/tmp/x/lms0"));
        assert_eq!(t["encoder_bridge"]["path"].as_str(), Some("/tmp/x/enc0"));
        assert_eq!(t["truth"]["root"].as_str(), Some("bench-1"));
        assert_eq!(t["duration_s"].as_float(), Some(50.0));
        assert!((t["robot"]["speed_m_s"].as_float().unwrap() - 0.9).abs() < 1e-12);
        // Everything else is kept.
        assert_eq!(t["laser"]["resolution_cdeg"].as_integer(), Some(50));
        assert_eq!(t["robot"]["waypoints"].as_array().unwrap().len(), 6);
    }

    #[test]
    fn unknown_scenarios_are_named_in_the_error() {
        let e = BenchScenario::resolve("ofice").unwrap_err().to_string();
        assert!(e.contains("ofice") && e.contains("office-kidnap"), "{e}");
        let e = BenchScenario::parse("[world]\nmap = \"cellar\"\n[robot]\n", "x.toml", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cellar"), "{e}");
    }
}
