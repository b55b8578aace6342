//! The bench's scenarios: the built-in ones (embedded, so `fuzzyloc-bench office` works from any
//! directory), scenario files, and what the bench itself needs to know of a scenario (the map,
//! the laser, the encoder bridge, the timed events), taken from the emulator's own parser
//! (`fuzzyloc_sim::Scenario`, hw/sim/src/scenario.rs) so that the bench and the emulator
//! cannot disagree on a key or a default; and the run's copy of the file with its private
//! device paths, service root, duration and speed.

use std::path::Path;

use anyhow::{bail, Context, Result};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::map::Map;
use fuzzyloc_sim::scenario::{BridgeKind, Device, EventKind};
use fuzzyloc_sim::RangeUnit;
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
    /// The file as the emulator reads it (every value below comes from it).
    pub sim: fuzzyloc_sim::Scenario,
    /// `world.map_file` as an absolute path (what the run's copy names), if the world is a file.
    pub world_map_file: Option<String>,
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

/// The scenario file's name of an event kind (`kind = "..."`).
fn event_kind_name(k: EventKind) -> &'static str {
    match k {
        EventKind::Unplug => "unplug",
        EventKind::PowerCycle => "power_cycle",
        EventKind::Stall => "stall",
        EventKind::Garbage => "garbage",
        EventKind::CrcRate => "crc_rate",
        EventKind::DropRate => "drop_rate",
        EventKind::EncoderStall => "encoder_stall",
        EventKind::Kidnap => "kidnap",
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

    /// Parses scenario text with the emulator's own parser (its keys, defaults and checks are
    /// the ones that count: the emulator runs this file); `base_dir` resolves a relative
    /// `world.map_file` and `world.localizer_map_file`.
    pub fn parse(text: &str, origin: &str, base_dir: Option<&Path>) -> Result<BenchScenario> {
        let table: Table = text
            .parse()
            .with_context(|| format!("{origin}: not valid TOML"))?;
        let mut full = fuzzyloc_sim::Scenario::from_toml_str(text, origin)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        full.base_dir = base_dir.map(Path::to_path_buf);
        // A map file named by `key`: resolved, read and parsed here (so that its errors name
        // the scenario and the key), returned as an absolute path (the run's copy of the
        // scenario and the daemon's config live elsewhere).
        let map_file = |key: &str, f: &Path| -> Result<String> {
            let p = base_dir.map_or_else(|| f.to_path_buf(), |b| b.join(f));
            let text = std::fs::read_to_string(&p)
                .with_context(|| format!("{origin}: {key} {}", p.display()))?;
            Map::from_toml_str(&text, &p.display().to_string())?;
            Ok(p.canonicalize().unwrap_or(p).display().to_string())
        };
        let world_map_file = match &full.world.map_file {
            None => None,
            Some(f) => Some(map_file("world.map_file", f)?),
        };
        // A localizer map of its own (lines imported from the raster the world is drawn
        // from), else the world's (the emulator's parser refuses `world.map` and
        // `world.map_file` together).
        let map_for_daemon = match (&full.world.localizer_map_file, &world_map_file) {
            (Some(f), _) => map_file("world.localizer_map_file", f)?,
            (None, Some(w)) => w.clone(),
            (None, None) => full.world.map.clone().unwrap_or_else(|| "office".into()),
        };
        // The world (the map's clutter plus the scenario's) is what the figures draw; loading
        // it also checks the map.
        let world_map = full.world().map_err(|e| anyhow::anyhow!("{e}"))?.map;
        let [mx, my, mdeg] = full.laser.mount;
        let events = full
            .events
            .iter()
            .map(|e| TimedEvent {
                at_s: e.at_s,
                kind: event_kind_name(e.kind).to_string(),
                duration_s: e.duration_s.unwrap_or(0.0),
                device: match e.device {
                    Some(Device::Lms) => "lms",
                    Some(Device::Encoders) => "encoders",
                    None => "",
                }
                .to_string(),
            })
            .collect();
        Ok(BenchScenario {
            name: if full.name.is_empty() {
                "scenario".into()
            } else {
                full.name.clone()
            },
            world_map,
            map_for_daemon,
            laser_mount: Pose2::new(mx, my, mdeg.to_radians()),
            angle_deg: u32::from(full.laser.angle_deg),
            resolution_cdeg: u32::from(full.laser.resolution_cdeg),
            units: match full.laser.units {
                RangeUnit::Mm => "mm",
                RangeUnit::Cm => "cm",
            }
            .into(),
            bridge_kind: match full.encoder_bridge.kind {
                BridgeKind::Arduino => "arduino",
                BridgeKind::Rflex => "rflex",
                BridgeKind::None => "none",
            }
            .into(),
            ticks_per_m: full.encoders.ticks_per_m,
            track_width_m: full.encoders.track_width_m,
            rflex_ticks_per_m: full.encoder_bridge.dist_ticks_per_m,
            rflex_ticks_per_deg: full.encoder_bridge.angle_ticks_per_deg,
            duration_s: full.duration_s,
            power_up_delay_s: full.lms.power_up_delay_s,
            crc_corruption_rate: full.lms.crc_corruption_rate,
            events,
            table,
            world_map_file,
            sim: full,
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
            let p = &self.sim.robot;
            for (k, v) in [
                ("speed_m_s", p.speed_m_s),
                ("turn_rate_deg_s", p.turn_rate_deg_s),
            ] {
                robot.insert(k.into(), Value::Float(v * speed));
            }
            t.insert("robot".into(), Value::Table(robot));
        }
        if let Some(abs) = &self.world_map_file {
            // The run's copy lives elsewhere: the world's map path made absolute (the world's,
            // not the localizer's map when `world.localizer_map_file` names another one).
            let mut w = table_mut(&mut t, "world")?;
            w.insert("map_file".into(), Value::String(abs.clone()));
            t.insert("world".into(), Value::Table(w));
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

    /// A world drawn from one map file and a localizer given another: the daemon gets the
    /// localizer's, the run's copy of the scenario still simulates the world's.
    #[test]
    fn the_run_copy_keeps_the_world_map_when_the_localizer_has_its_own() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hw/scenarios");
        let s = BenchScenario::resolve(dir.join("office-raster.toml").to_str().unwrap()).unwrap();
        let world = dir
            .join("maps/office-raster-world.toml")
            .canonicalize()
            .unwrap();
        let lines = dir
            .join("maps/office-raster-lines.toml")
            .canonicalize()
            .unwrap();
        assert_eq!(s.map_for_daemon, lines.display().to_string());
        let copy = s
            .for_run(
                "r",
                Path::new("/tmp/x/lms0"),
                Path::new("/tmp/x/enc0"),
                20.0,
                1.0,
            )
            .unwrap();
        let t: Table = copy.parse().unwrap();
        assert_eq!(
            t["world"]["map_file"].as_str(),
            Some(world.display().to_string().as_str())
        );
    }

    #[test]
    fn unknown_scenarios_are_named_in_the_error() {
        let e = BenchScenario::resolve("ofice").unwrap_err().to_string();
        assert!(e.contains("ofice") && e.contains("office-kidnap"), "{e}");
        let text = "[world]\nmap = \"cellar\"\n[robot]\nstart = [1.0, 1.0, 0.0]\nwaypoints = [[2.0, 1.0]]\n";
        let e = BenchScenario::parse(text, "x.toml", None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cellar"), "{e}");
    }
}
