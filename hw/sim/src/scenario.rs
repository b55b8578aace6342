//! The scenario file: one TOML file that names the world, the robot's path, the devices and
//! their settings, the seed and the timed events of a hardware-in-loop run. `fuzzyloc-emu
//! --scenario FILE` plays it; the bench's built-in scenarios (`hw/scenarios/*.toml`) use it.
//!
//! # Format (version 1)
//!
//! Units are in the key names (`_m`, `_s`, `_deg`, `_m_s`, `_deg_s`). Every table except
//! `[robot]` is optional and every key has a default, listed below. Unknown keys are errors (a
//! typo must not silently fall back to a default). Poses are `[x_m, y_m, heading_deg]` in the
//! world (map) frame, points `[x_m, y_m]`.
//!
//! ```toml
//! name = "office-loop"      # shown in logs; default: the file name
//! seed = 42                 # every random number of the run derives from it (default 1)
//! duration_s = 300.0        # the emulator exits after this long; 0 = run until stopped (default 0)
//! step_ms = 1.0             # simulation step (default 1 ms)
//!
//! [world]
//! map = "office"            # a built-in map: "office" or "basement" (fuzzyloc_core::map::builtin)
//! # map_file = "lab.toml"   # ...or a map file (core's map format), relative to this file.
//! #                         # Exactly one of map / map_file. Default: map = "office".
//! # localizer_map_file = "lines.toml"  # the daemon's map when it is not the world's walls
//! #                         # (e.g. lines imported from the raster the world is drawn from);
//! #                         # the bench gives it to the daemon, the simulator ignores it.
//! # Extra static clutter only the world has (same syntax as the map format's clutter),
//! # on top of the map's own clutter (which the localizer never sees either):
//! clutter = [ { box = [6.0, 4.4, 0.5, 0.5], angle_deg = 30.0 }, { circle = [3.0, 4.0, 0.2] } ]
//!
//! [[world.people]]          # moving round objects, any number (default none)
//! radius_m = 0.25
//! speed_m_s = 0.8           # 0 = standing still at path[0]
//! path = [[2.0, 4.4], [8.0, 4.4]]   # walked forth and back...
//! looped = false            # ...or as a closed loop (true)
//! phase_s = 0.0             # seconds already walked at t = 0
//!
//! [robot]                   # required: the path (sim::robot::PathConfig)
//! start = [1.0, 4.4, 0.0]   # true start pose
//! waypoints = [[8.0, 4.4], [8.0, 7.0], [1.0, 4.4]]  # turn in place to face each, then drive
//! speed_m_s = 0.4           # straight-leg speed (default 0.4, at most 3)
//! turn_rate_deg_s = 30.0    # in-place turn rate (default 30)
//! looped = true             # after the last waypoint start again at the first (default false: stop)
//!
//! [encoders]                # the wheel-encoder error model (sim::encoders::EncoderConfig)
//! ticks_per_m = 4000.0      # ticks per metre of nominal wheel travel (default 4000)
//! track_width_m = 0.55      # the track width the host's odometry uses (default 0.55)
//! left_diameter_scale = 1.0 # actual/nominal wheel diameter (defaults 1.0 and 1.01)
//! right_diameter_scale = 1.01
//! turn_slip = 0.08          # tracks turn (1 + turn_slip)× what the body turns (default 0.08)
//! turn_slip_sigma = 0.10    # σ of the per-turn random slip (default 0.10)
//! drive_slip_sigma = 0.02   # σ of the per-leg translation scale error; 0 = slip only while
//!                           # turning (default 0.02)
//! stalls_per_min = 0.0      # spontaneous encoder stalls (counts freeze) per minute (default 0)
//! stall_duration_s = 1.0    # (default 1)
//!
//! [laser]                   # the LMS sensor model (sim::laser::LaserConfig)
//! mount = [0.2, 0.0, 0.0]   # laser pose on the robot (default [0.2, 0, 0])
//! angle_deg = 180           # initial variant; the host may change it with 0x3B (default 180)
//! resolution_cdeg = 100     # 1/100° (100, 50, 25; default 100)
//! units = "mm"              # "mm" or "cm"; the host may change it with 0x77 (default "mm")
//! measuring_mode = 0        # configuration block D (0: 8 m / 80 m, 13-bit ranges; default 0)
//! max_range_m = 0.0         # physical reach; 0 = the largest encodable value (default 0)
//! range_sigma_m = 0.01      # Gaussian range noise σ (default 0.01)
//! dropout_prob = 0.002      # per beam: "measurement not valid" 0x1FFF (default 0.002)
//! dazzle_prob = 0.0         # per beam: "dazzling" 0x1FFE (default 0)
//!
//! [lms]                     # the emulated SICK LMS 2xx on a pty (emu::lms)
//! path = "/tmp/fuzzyloc/lms0"   # symlink to the pty; `--lms PATH` overrides; "" = no LMS
//! power_up_delay_s = 0.5    # from start (or a power cycle) to the 0x90 telegram (default 0.5;
//!                           # the real device takes ~30 s)
//! baud = 9600               # the baud the LMS starts at (default 9600; a host restart against a
//!                           # still-fast LMS is simulated with 38400 or 500000)
//! type_string = "LMS200;30106"  # reply to 0x3A (default)
//! crc_corruption_rate = 0.0 # fraction of telegrams sent with a flipped CRC byte (default 0)
//! byte_drop_rate = 0.0      # per byte sent (default 0)
//! garbage_bursts_per_min = 0.0  # random bytes injected between telegrams (default 0)
//! garbage_burst_len = 32    # bytes per burst (default 32)
//!
//! [encoder_bridge]          # the emulated odometry device (emu::arduino / emu::rflex)
//! kind = "arduino"          # "arduino" (ros_arduino_bridge, 57600), "rflex" (115200) or "none"
//! path = "/tmp/fuzzyloc/enc0"   # `--encoders PATH` overrides; "" = none
//! dist_ticks_per_m = 90810.0    # rFLEX translation ticks per metre (default: ATRV-Jr 90810)
//! angle_ticks_per_deg = 645.7718232379019 # rFLEX rotation ticks per degree (default: ATRV-Jr,
//!                               # 37000 per radian)
//! byte_drop_rate = 0.0
//! garbage_bursts_per_min = 0.0
//! garbage_burst_len = 32
//!
//! [truth]                   # ground truth over iceoryx2 (fuzzyloc_shm::Truth)
//! publish = true            # default true
//! root = "default"          # service root: fuzzyloc/<root>/truth (default "default";
//!                           # `--root` overrides)
//! rate_hz = 0.0             # extra samples at this rate besides one per scan sent (default 0)
//!
//! [[events]]                # timed events, any number, any order (sorted by at_s)
//! at_s = 20.0               # seconds since the start of the run
//! kind = "unplug"           # see the table below
//! device = "lms"            # "lms" or "encoders" (where the kind needs a device)
//! duration_s = 2.0
//! ```
//!
//! Event kinds and the keys each needs (other keys are errors):
//!
//! | kind | keys | effect |
//! |---|---|---|
//! | `unplug` | `device`, `duration_s` | the pty and its symlink disappear; after `duration_s` a new pty appears at the same path |
//! | `power_cycle` | `device = "lms"`, optional `duration_s` (off time, default 0) | the LMS restarts: 9600 baud, request mode, default variant/units, a new 0x90 after `power_up_delay_s` |
//! | `stall` | `device`, `duration_s` | the device neither sends nor answers for `duration_s` (bytes from the host are lost) |
//! | `garbage` | `device`, `bytes` | that many random bytes are sent at once |
//! | `crc_rate` | `device = "lms"`, `rate` | the CRC corruption rate from now on |
//! | `drop_rate` | `device`, `rate` | the byte drop rate from now on |
//! | `encoder_stall` | `duration_s` | the encoder counts freeze while the robot keeps moving |
//! | `kidnap` | `pose` | the robot is teleported to `pose` (`[x_m, y_m, heading_deg]`) and heads for its waypoint again |
//!
//! Parsing ([`Scenario::from_toml_str`]) is not I/O: the caller passes the text and its origin
//! (for error messages). [`Scenario::load`] reads a file; [`Scenario::world`] builds the world,
//! reading `map_file` relative to the scenario's directory.

use std::path::{Path, PathBuf};

use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::map::{self, Clutter, Map, MapLoadError};
use serde::{Deserialize, Serialize};

use super::encoders::EncoderConfig;
use super::laser::LaserConfig;
use super::robot::PathConfig;
use super::world::{MovingCircle, World};
use super::SimConfig;

/// Why a scenario could not be loaded: names the file, the key and the reason.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("{source_name}: {message}")]
    Toml {
        source_name: String,
        message: String,
    },
    #[error("{source_name}: {key}: {reason}")]
    Invalid {
        source_name: String,
        key: String,
        reason: String,
    },
    #[error("{path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// A key that was renamed (angles are degrees): names the key that replaced it.
    #[error("{source_name}: key `{key}` was renamed to `{new_key}` ({meaning})")]
    Renamed {
        source_name: String,
        key: &'static str,
        new_key: &'static str,
        meaning: &'static str,
    },
    #[error(transparent)]
    Map(#[from] MapLoadError),
}

/// Keys renamed when angles became degrees: (old, new, what the new one holds). A scenario that
/// still has the old key is refused naming the new one, not with "unknown field".
const RENAMED_KEYS: [(&str, &str, &str); 1] = [(
    "encoder_bridge.angle_ticks_per_rad",
    "encoder_bridge.angle_ticks_per_deg",
    "rFLEX rotation ticks per degree",
)];

/// The first renamed key `text` still has, if it is a TOML table at all (a syntax error is
/// left to the typed parse, which reports it).
fn renamed_key(text: &str) -> Option<(&'static str, &'static str, &'static str)> {
    let table: toml::Table = text.parse().ok()?;
    RENAMED_KEYS.into_iter().find(|(old, _, _)| {
        let (section, key) = old.split_once('.').expect("a dotted key");
        table
            .get(section)
            .and_then(toml::Value::as_table)
            .is_some_and(|t| t.contains_key(key))
    })
}

/// A scenario file (see the module documentation for the format).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    #[serde(default)]
    pub name: String,
    #[serde(default = "one")]
    pub seed: u64,
    #[serde(default)]
    pub duration_s: f64,
    #[serde(default = "one_f")]
    pub step_ms: f64,
    #[serde(default)]
    pub world: WorldSpec,
    pub robot: PathConfig,
    #[serde(default)]
    pub encoders: EncoderConfig,
    #[serde(default)]
    pub laser: LaserConfig,
    #[serde(default)]
    pub lms: LmsDevice,
    #[serde(default)]
    pub encoder_bridge: EncoderBridge,
    #[serde(default)]
    pub truth: TruthSpec,
    #[serde(default)]
    pub events: Vec<Event>,
    /// Directory of the file, for `map_file` (not part of the format).
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
}

fn one() -> u64 {
    1
}
fn one_f() -> f64 {
    1.0
}
fn default_burst() -> usize {
    32
}

/// `[world]`: the map and what only the world has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct WorldSpec {
    pub map: Option<String>,
    pub map_file: Option<PathBuf>,
    /// The localizer's map when it differs from the world's walls (read by the bench only).
    pub localizer_map_file: Option<PathBuf>,
    /// Extra clutter tables, in the map format's syntax (parsed by core's map parser).
    #[serde(default)]
    pub clutter: Vec<toml::Table>,
    #[serde(default)]
    pub people: Vec<MovingCircle>,
}

/// `[lms]`: the emulated laser device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LmsDevice {
    pub path: PathBuf,
    pub power_up_delay_s: f64,
    pub baud: u32,
    pub type_string: String,
    pub crc_corruption_rate: f64,
    pub byte_drop_rate: f64,
    pub garbage_bursts_per_min: f64,
    pub garbage_burst_len: usize,
}

impl Default for LmsDevice {
    fn default() -> Self {
        Self {
            path: PathBuf::new(),
            power_up_delay_s: 0.5,
            baud: 9600,
            type_string: "LMS200;30106".into(),
            crc_corruption_rate: 0.0,
            byte_drop_rate: 0.0,
            garbage_bursts_per_min: 0.0,
            garbage_burst_len: default_burst(),
        }
    }
}

/// Which odometry device is emulated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum BridgeKind {
    #[default]
    Arduino,
    Rflex,
    None,
}

/// `[encoder_bridge]`: the emulated odometry device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderBridge {
    pub kind: BridgeKind,
    pub path: PathBuf,
    pub dist_ticks_per_m: f64,
    /// rFLEX rotation ticks per degree of body rotation.
    pub angle_ticks_per_deg: f64,
    pub byte_drop_rate: f64,
    pub garbage_bursts_per_min: f64,
    pub garbage_burst_len: usize,
}

impl Default for EncoderBridge {
    fn default() -> Self {
        Self {
            kind: BridgeKind::Arduino,
            path: PathBuf::new(),
            dist_ticks_per_m: 90810.0,
            // The ATRV-Jr's 37000 ticks per radian (converts back to exactly 37000).
            angle_ticks_per_deg: 37000f64.to_radians(),
            byte_drop_rate: 0.0,
            garbage_bursts_per_min: 0.0,
            garbage_burst_len: default_burst(),
        }
    }
}

/// `[truth]`: ground-truth publishing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TruthSpec {
    pub publish: bool,
    pub root: String,
    pub rate_hz: f64,
}

impl Default for TruthSpec {
    fn default() -> Self {
        Self {
            publish: true,
            root: "default".into(),
            rate_hz: 0.0,
        }
    }
}

/// A device an event acts on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Device {
    Lms,
    Encoders,
}

/// What an event does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    Unplug,
    PowerCycle,
    Stall,
    Garbage,
    CrcRate,
    DropRate,
    EncoderStall,
    Kidnap,
}

/// `[[events]]`: one timed event. Which optional keys are needed depends on `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Event {
    pub at_s: f64,
    pub kind: EventKind,
    pub device: Option<Device>,
    pub duration_s: Option<f64>,
    pub bytes: Option<usize>,
    pub rate: Option<f64>,
    pub pose: Option<[f64; 3]>,
}

impl Event {
    /// Event time in simulation nanoseconds.
    pub fn at_ns(&self) -> u64 {
        (self.at_s * 1e9).round() as u64
    }

    pub fn duration_ns(&self) -> u64 {
        (self.duration_s.unwrap_or(0.0) * 1e9).round() as u64
    }

    /// The kidnap target pose (radians).
    pub fn target_pose(&self) -> Option<Pose2> {
        self.pose.map(|p| Pose2::new(p[0], p[1], p[2].to_radians()))
    }

    fn validate(&self) -> Result<(), (String, String)> {
        use EventKind::*;
        let bad = |k: &str, r: String| Err((k.to_string(), r));
        if !(self.at_s.is_finite() && self.at_s >= 0.0) {
            return bad("at_s", format!("must be a time ≥ 0 s, got {}", self.at_s));
        }
        // (needs device, needs duration, needs bytes, needs rate, needs pose)
        let (dev, dur, bytes, rate, pose) = match self.kind {
            Unplug | Stall => (true, true, false, false, false),
            PowerCycle => (true, false, false, false, false),
            Garbage => (true, false, true, false, false),
            CrcRate | DropRate => (true, false, false, true, false),
            EncoderStall => (false, true, false, false, false),
            Kidnap => (false, false, false, false, true),
        };
        let kind = format!("{:?}", self.kind).to_lowercase();
        let check = |needed: bool, present: bool, key: &str| -> Result<(), (String, String)> {
            match (needed, present) {
                (true, false) => bad(key, format!("event kind {kind} needs `{key}`")),
                (false, true) if !(key == "duration_s" && self.kind == PowerCycle) => {
                    bad(key, format!("event kind {kind} takes no `{key}`"))
                }
                _ => Ok(()),
            }
        };
        check(dev, self.device.is_some(), "device")?;
        check(dur, self.duration_s.is_some(), "duration_s")?;
        check(bytes, self.bytes.is_some(), "bytes")?;
        check(rate, self.rate.is_some(), "rate")?;
        check(pose, self.pose.is_some(), "pose")?;
        if matches!(self.kind, PowerCycle | CrcRate) && self.device != Some(Device::Lms) {
            return bad(
                "device",
                format!("event kind {kind} applies to device = \"lms\" only"),
            );
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d >= 0.0) {
                return bad("duration_s", format!("must be ≥ 0 s, got {d}"));
            }
        }
        if let Some(r) = self.rate {
            if !(0.0..=1.0).contains(&r) {
                return bad("rate", format!("{r} is not a probability"));
            }
        }
        if let Some(p) = self.pose {
            if !p.iter().all(|v| v.is_finite()) {
                return bad(
                    "pose",
                    "must be three finite numbers [x_m, y_m, heading_deg]".into(),
                );
            }
        }
        Ok(())
    }
}

impl Scenario {
    /// Parses and validates a scenario. `source` names the origin in errors.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Scenario, ScenarioError> {
        if let Some((key, new_key, meaning)) = renamed_key(text) {
            return Err(ScenarioError::Renamed {
                source_name: source.into(),
                key,
                new_key,
                meaning,
            });
        }
        let mut s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Toml {
            source_name: source.into(),
            message: e.to_string(),
        })?;
        let invalid = |key: String, reason: String| ScenarioError::Invalid {
            source_name: source.into(),
            key,
            reason,
        };
        if s.name.is_empty() {
            s.name = Path::new(source)
                .file_stem()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default();
        }
        if !(s.duration_s.is_finite() && s.duration_s >= 0.0) {
            return Err(invalid(
                "duration_s".into(),
                format!("must be ≥ 0 s, got {}", s.duration_s),
            ));
        }
        if !(s.step_ms > 0.0 && s.step_ms <= 100.0) {
            return Err(invalid(
                "step_ms".into(),
                format!("{} is outside (0, 100] ms", s.step_ms),
            ));
        }
        match (&s.world.map, &s.world.map_file) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "world".into(),
                    "give either `map` or `map_file`, not both".into(),
                ));
            }
            (Some(name), None) if map::builtin(name).is_none() => {
                return Err(invalid(
                    "world.map".into(),
                    format!(
                        "no built-in map {name:?} (built-in: {})",
                        map::BUILTIN_MAPS.join(", ")
                    ),
                ));
            }
            _ => {}
        }
        for (i, c) in s.world.clutter.iter().enumerate() {
            parse_clutter(c, source).map_err(|r| invalid(format!("world.clutter[{i}]"), r))?;
        }
        for (i, p) in s.world.people.iter().enumerate() {
            let radius_ok = p.radius_m.is_finite() && p.radius_m > 0.0;
            let speed_ok = p.speed_m_s.is_finite() && p.speed_m_s >= 0.0;
            if p.path.is_empty() || !radius_ok || !speed_ok {
                return Err(invalid(
                    format!("world.people[{i}]"),
                    "needs a non-empty path, radius_m > 0 and speed_m_s ≥ 0".into(),
                ));
            }
        }
        s.robot.validate().map_err(|r| invalid("robot".into(), r))?;
        s.encoders
            .validate()
            .map_err(|r| invalid("encoders".into(), r))?;
        s.laser.validate().map_err(|r| invalid("laser".into(), r))?;
        if ![9600, 19200, 38400, 500000].contains(&s.lms.baud) {
            return Err(invalid(
                "lms.baud".into(),
                format!(
                    "{} is not an LMS baud (9600, 19200, 38400, 500000)",
                    s.lms.baud
                ),
            ));
        }
        let rates = [
            ("lms.crc_corruption_rate", s.lms.crc_corruption_rate),
            ("lms.byte_drop_rate", s.lms.byte_drop_rate),
            (
                "encoder_bridge.byte_drop_rate",
                s.encoder_bridge.byte_drop_rate,
            ),
        ];
        for (k, v) in rates {
            if !(0.0..=1.0).contains(&v) {
                return Err(invalid(k.into(), format!("{v} is not a probability")));
            }
        }
        for (k, v) in [
            ("lms.power_up_delay_s", s.lms.power_up_delay_s),
            ("lms.garbage_bursts_per_min", s.lms.garbage_bursts_per_min),
            (
                "encoder_bridge.garbage_bursts_per_min",
                s.encoder_bridge.garbage_bursts_per_min,
            ),
            ("truth.rate_hz", s.truth.rate_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(k.into(), format!("must be ≥ 0, got {v}")));
            }
        }
        for (k, v) in [
            (
                "encoder_bridge.dist_ticks_per_m",
                s.encoder_bridge.dist_ticks_per_m,
            ),
            (
                "encoder_bridge.angle_ticks_per_deg",
                s.encoder_bridge.angle_ticks_per_deg,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(invalid(k.into(), format!("must be > 0, got {v}")));
            }
        }
        for (i, e) in s.events.iter().enumerate() {
            e.validate()
                .map_err(|(k, r)| invalid(format!("events[{i}].{k}"), r))?;
        }
        s.events.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Ok(s)
    }

    /// Reads and parses a scenario file; `map_file` is then resolved relative to it.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|error| ScenarioError::Io {
            path: path.into(),
            error,
        })?;
        let mut s = Self::from_toml_str(&text, &path.display().to_string())?;
        s.base_dir = path.parent().map(Path::to_path_buf);
        Ok(s)
    }

    /// The map the world is built on (reads `map_file` if the scenario names one).
    pub fn map(&self) -> Result<Map, ScenarioError> {
        match (&self.world.map, &self.world.map_file) {
            (_, Some(file)) => {
                let path = match &self.base_dir {
                    Some(d) if file.is_relative() => d.join(file),
                    _ => file.clone(),
                };
                let text = std::fs::read_to_string(&path).map_err(|error| ScenarioError::Io {
                    path: path.clone(),
                    error,
                })?;
                Ok(Map::from_toml_str(&text, &path.display().to_string())?)
            }
            (name, None) => {
                let name = name.as_deref().unwrap_or("office");
                map::builtin(name).ok_or_else(|| ScenarioError::Invalid {
                    source_name: self.name.clone(),
                    key: "world.map".into(),
                    reason: format!("no built-in map {name:?}"),
                })
            }
        }
    }

    /// The simulated world: the map, its clutter, the extra clutter and the people.
    pub fn world(&self) -> Result<World, ScenarioError> {
        let mut world = World::new(self.map()?);
        for c in &self.world.clutter {
            // Validated when parsed.
            if let Ok(c) = parse_clutter(c, &self.name) {
                world.map.clutter.push(c);
            }
        }
        world.movers = self.world.people.clone();
        Ok(world)
    }

    /// The simulation configuration of this scenario.
    pub fn sim_config(&self) -> SimConfig {
        SimConfig {
            seed: self.seed,
            step_ns: (self.step_ms * 1e6).round() as u64,
            path: self.robot.clone(),
            encoders: self.encoders.clone(),
            laser: self.laser.clone(),
        }
    }

    /// Whether the start pose and all waypoints are free of clutter (a sanity check the bench
    /// runs on its built-in scenarios).
    pub fn path_is_clear(&self, world: &World) -> Result<(), String> {
        let s = self.robot.start;
        if world.occupied(Point2::new(s[0], s[1]), 0.0) {
            return Err("robot.start lies inside clutter".into());
        }
        for (i, w) in self.robot.waypoints.iter().enumerate() {
            if world.occupied(Point2::new(w[0], w[1]), 0.0) {
                return Err(format!("robot.waypoints[{i}] lies inside clutter"));
            }
        }
        Ok(())
    }
}

/// One clutter table in the map format's syntax, parsed by core's map parser so the two
/// formats cannot drift apart.
fn parse_clutter(t: &toml::Table, source: &str) -> Result<Clutter, String> {
    let mut doc = toml::Table::new();
    doc.insert(
        "walls".into(),
        toml::Value::Array(vec![toml::Value::Array(vec![
            0.into(),
            0.into(),
            1.into(),
            0.into(),
        ])]),
    );
    doc.insert(
        "clutter".into(),
        toml::Value::Array(vec![toml::Value::Table(t.clone())]),
    );
    let m = Map::from_toml_str(&doc.to_string(), source).map_err(|e| e.reason)?;
    Ok(m.clutter[0])
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "[robot]\nstart = [1.0, 4.4, 0.0]\nwaypoints = [[8.0, 4.4]]\n";

    #[test]
    fn minimal_scenario_gets_the_documented_defaults() {
        let s = Scenario::from_toml_str(MINIMAL, "dir/mini.toml").unwrap();
        assert_eq!(s.name, "mini");
        assert_eq!(s.seed, 1);
        assert_eq!(s.lms.baud, 9600);
        assert_eq!(s.encoder_bridge.kind, BridgeKind::Arduino);
        assert_eq!(s.encoders, EncoderConfig::default());
        assert_eq!(s.laser, LaserConfig::default());
        assert_eq!(s.robot.speed_m_s, 0.4);
        assert!(s.truth.publish);
        let w = s.world().unwrap();
        assert_eq!(w.map.name, "office");
        assert_eq!(s.sim_config().step_ns, 1_000_000);
    }

    #[test]
    fn the_example_file_parses_and_its_path_is_clear() {
        let text = include_str!("../../scenarios/example.toml");
        let s = Scenario::from_toml_str(text, "example.toml").unwrap();
        let w = s.world().unwrap();
        assert!(!w.movers.is_empty());
        assert!(w.map.clutter.len() > map::builtin("office").unwrap().clutter.len());
        s.path_is_clear(&w).unwrap();
        assert!(s.events.windows(2).all(|e| e[0].at_s <= e[1].at_s));
        assert!(s.events.iter().any(|e| e.kind == EventKind::Kidnap));
    }

    #[test]
    fn errors_name_the_key_and_reason() {
        let e = Scenario::from_toml_str(
            &format!("{MINIMAL}[laser]\nangle_deg = 180\nresolution_cdeg = 25\n"),
            "s.toml",
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .starts_with("s.toml: laser: angle_deg/resolution_cdeg: 180°/25"),
            "{e}"
        );
        let e = Scenario::from_toml_str(
            &format!("{MINIMAL}[[events]]\nat_s = 3\nkind = \"unplug\"\ndevice = \"lms\"\n"),
            "s.toml",
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.toml: events[0].duration_s: event kind unplug needs `duration_s`"
        );
        let e = Scenario::from_toml_str(
            &format!(
                "{MINIMAL}[[events]]\nat_s = 3\nkind = \"kidnap\"\npose = [1, 2, 3]\nbytes = 4\n"
            ),
            "s.toml",
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("events[0].bytes: event kind kidnap takes no `bytes`"),
            "{e}"
        );
        let e = Scenario::from_toml_str(&format!("{MINIMAL}[lms]\nbuad = 9600\n"), "s.toml")
            .unwrap_err();
        assert!(e.to_string().contains("unknown field `buad`"), "{e}");
        let e = Scenario::from_toml_str(
            &format!("{MINIMAL}[encoder_bridge]\nangle_ticks_per_rad = 37000\n"),
            "s.toml",
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "s.toml: key `encoder_bridge.angle_ticks_per_rad` was renamed to \
             `encoder_bridge.angle_ticks_per_deg` (rFLEX rotation ticks per degree)"
        );
        let e = Scenario::from_toml_str(&format!("{MINIMAL}[world]\nmap = \"attic\"\n"), "s.toml")
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("world.map: no built-in map \"attic\""),
            "{e}"
        );
        let e = Scenario::from_toml_str(
            &format!("{MINIMAL}[world]\nclutter = [{{ box = [1, 1, -1, 1] }}]\n"),
            "s.toml",
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("world.clutter[0]: box width and height must be positive"),
            "{e}"
        );
        let e = Scenario::from_toml_str("seed = 3\n", "s.toml").unwrap_err();
        assert!(e.to_string().contains("missing field `robot`"), "{e}");
    }

    #[test]
    fn map_file_is_read_relative_to_the_scenario() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("box.toml"),
            "walls = [[0,0,4,0],[4,0,4,3],[4,3,0,3],[0,3,0,0]]\n",
        )
        .unwrap();
        let scen = dir.path().join("s.toml");
        std::fs::write(
            &scen,
            format!("[world]\nmap_file = \"box.toml\"\n{MINIMAL}"),
        )
        .unwrap();
        let s = Scenario::load(&scen).unwrap();
        assert_eq!(s.world().unwrap().map.walls.len(), 4);
        std::fs::write(
            &scen,
            format!("[world]\nmap_file = \"nope.toml\"\n{MINIMAL}"),
        )
        .unwrap();
        let e = Scenario::load(&scen).unwrap().world().unwrap_err();
        assert!(e.to_string().contains("nope.toml"), "{e}");
    }
}
