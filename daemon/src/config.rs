//! The daemon's TOML configuration: every key documented, every error naming the key.
//!
//! ```toml
//! root = "robot1"              # service root: services are fuzzyloc/<root>/...  (default "default")
//! map = "office"               # a built-in map name (office, basement) or a map TOML file path,
//!                              # relative paths are relative to the config file   (required)
//! budget_ms = 18.0             # cycle budget; slower cycles count as overruns    (default 18)
//! belief_rate_hz = 1.0         # belief snapshots per second, 0 = only on request (default 1)
//! scan_timeout_ms = 500        # no scan for this long → state "no input", logged (default 500)
//! state_file = "/var/lib/fuzzyloc/robot1.pose"  # last reliable pose              (default none)
//! save_pose_period_s = 5.0     # how often the reliable pose is written           (default 5)
//! start_from_state = false     # begin from the saved pose instead of ignorance   (default false)
//! state_sigma_xy_m = 0.3       # uncertainty of that start, 1 σ metres            (default 0.3)
//! state_sigma_heading_deg = 6  # and 1 σ degrees (box ±√3·σ, like set-pose)       (default 6)
//! state_max_age_s = 120        # a saved pose older than this is not used         (default 120)
//! cache_dir = "/var/cache/fuzzyloc"  # start-up cache of the built grid (default: systemd's
//!                              # $CACHE_DIRECTORY if set, else none; "" = none)
//! max_memory_mb = 2048         # refuse a map/grid whose estimated memory exceeds this
//!                              # (default 2048, at most 65536)
//!
//! Documented maxima: `lps.capacity` in [1, 4096], `grid.max_cells` at most 2^24,
//! a map at most 100 000 walls with every coordinate within ±10 km; `laser_mount.x_m`/`y_m`
//! within ±10 m and `heading_deg` within ±360°; `state_sigma_xy_m` in [0.01, 1000] m and
//! `state_sigma_heading_deg` in [0.1, 180]; `state_file`'s directory must exist.
//!
//! [laser_mount]                # the laser's pose in the robot frame              (required)
//! x_m = 0.0
//! y_m = 0.0
//! heading_deg = 0.0           # degrees, counter-clockwise
//!
//! max_odometry_jump_m = 2.0    # one odometry step above this is rejected        (core default)
//! max_odometry_jump_deg = 60   # degrees                                          (core default)
//! max_scans_since_seen = 0      # LPS segments older than this many scans are not observed
//! prior_confirm_scans = 5       # a set pose / saved pose is not localized until this many
//!                              # scans confirmed it (0 = trusted at once; at most 1000)
//!
//! [clients]                    # how many clients each service admits, each in [1, 1024]
//! pose_subscribers = 128       # `pose` subscribers (followers, planners)        (default 128)
//! status_subscribers = 128     # `daemon_status` subscribers                     (default 128)
//! lps_subscribers = 16         # `lps` subscribers (viewers)                      (default 16)
//! belief_subscribers = 8       # `belief` subscribers (viewers)                   (default 8)
//! control_clients = 128        # clients sending requests (status, relocalize)   (default 128)
//!                              # Clients take a request slot only when they send a request.
//!
//! [extractor]                  # fuzzyloc_core::segment::ExtractorConfig, field names as keys
//! [lps]                        # fuzzyloc_core::lps::LpsConfig, field names as keys
//! [grid]                       # fuzzyloc_core::grid::GridConfig (cell_size_m = 0.10, ...);
//!                              # enums as strings:
//!                              # motion = "per_cell" | "global_shift"
//! [grid.obs_heading]           # core_extra_deg, support_extra_deg
//! [grid.discount]              # fuzzyloc_core::grid::WallDiscount (wall observations discounted by reliability)
//! [grid.window]                # fuzzyloc_core::grid::WindowConfig
//! [grid.beams]                 # fuzzyloc_core::grid::BeamConfig (the beam observation)
//! ```
//! `fuzzylocd --print-config` prints all keys with their default values. The defaults of the
//! algorithm sections are those of the core (documented there, with their source).
//!
//! Angles are written in degrees and converted to the core's radians when read: an angle is
//! `…_deg`, an angle per metre `…_deg_per_m`, a length per angle turned `…_per_deg` (per
//! degree), an angle per angle turned `…_deg_per_deg` (a ratio: the same number as per radian).
//! The core's `…_rad` field names are refused as keys, naming the `…_deg` key that replaced
//! them.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use fuzzyloc_core::grid::{
    BeamConfig, GridConfig, MotionModel, ObsHeading, WallDiscount, WindowConfig,
};
use fuzzyloc_core::localizer::MAX_CELLS_LIMIT;

/// Most grid worker threads a config may ask for.
const MAX_GRID_THREADS: usize = 64;
use fuzzyloc_core::lps::LpsConfig;
use fuzzyloc_core::map::{builtin, BUILTIN_MAPS};
use fuzzyloc_core::segment::ExtractorConfig;
use fuzzyloc_core::{LaserMount, Localizer, LocalizerConfig, Map, Pose2};
use fuzzyloc_shm::{short_number, SET_POSE_SIGMA_HEADING_RAD, SET_POSE_SIGMA_XY_M};

/// Largest accepted `max_memory_mb`.
pub const MAX_MEMORY_MB: u64 = 65_536;

/// Why a configuration was refused. Every variant names the key (dotted path) or the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {reason}")]
    Read { path: String, reason: String },
    #[error("{path}: not valid TOML: {reason}")]
    Syntax { path: String, reason: String },
    #[error("{path}: unknown key `{key}`{hint}")]
    UnknownKey {
        path: String,
        key: String,
        hint: String,
    },
    #[error("{path}: key `{key}` must be {expected}, found {found}")]
    WrongType {
        path: String,
        key: String,
        expected: &'static str,
        found: String,
    },
    #[error("{path}: missing required key `{key}`")]
    Missing { path: String, key: String },
    #[error("{path}: key `{key}`: {reason}")]
    Invalid {
        path: String,
        key: String,
        reason: String,
    },
    #[error("{path}: key `map`: {reason}")]
    Map { path: String, reason: String },
    #[error("{path}: key `{key}` was removed: {replacement}")]
    Removed {
        path: String,
        key: String,
        replacement: &'static str,
    },
    /// A key in the core's radians, refused: the human interface is in degrees.
    #[error("{path}: key `{key}` was renamed to `{new_key}` ({unit})")]
    Renamed {
        path: String,
        key: String,
        new_key: String,
        unit: String,
    },
}

/// The unit a human writes an angle quantity in, and its conversion to the core's radians.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Unit {
    /// Degrees → radians.
    Deg,
    /// Degrees per metre → radians per metre.
    DegPerM,
    /// Per degree turned → per radian turned.
    PerDeg,
    /// Degrees per degree turned = radians per radian turned (a ratio).
    DegPerDeg,
}

impl Unit {
    fn name(self) -> &'static str {
        match self {
            Unit::Deg => "degrees",
            Unit::DegPerM => "degrees per metre",
            Unit::PerDeg => "per degree turned",
            Unit::DegPerDeg => "degrees per degree turned",
        }
    }
    /// From the written value to the core's.
    fn to_core(self) -> fn(f64) -> f64 {
        match self {
            Unit::Deg | Unit::DegPerM => f64::to_radians,
            Unit::PerDeg => f64::to_degrees,
            Unit::DegPerDeg => |v| v,
        }
    }
    fn core_to_written(self) -> fn(f64) -> f64 {
        match self {
            Unit::Deg | Unit::DegPerM => f64::to_degrees,
            Unit::PerDeg => f64::to_radians,
            Unit::DegPerDeg => |v| v,
        }
    }
    /// The shortest decimal that reads back to exactly `core` (so `--print-config` parses
    /// back to the core's defaults bit for bit).
    fn show(self, core: f64) -> String {
        let written = self.core_to_written()(core);
        (0..17)
            .filter_map(|digits| format!("{written:.digits$e}").parse::<f64>().ok())
            .find(|v| self.to_core()(*v) == core)
            .map_or_else(|| format!("{written:?}"), |v| format!("{v:?}"))
    }
}

/// The whole daemon configuration.
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    pub root: String,
    /// What `map` said (for logs) and the loaded map.
    pub map_source: String,
    pub map: Map,
    pub budget_ns: u64,
    pub belief_rate_hz: f64,
    pub scan_timeout_ms: u64,
    pub state_file: Option<PathBuf>,
    pub save_pose_period_s: f64,
    pub start_from_state: bool,
    pub state_sigma_xy_m: f64,
    pub state_sigma_heading_rad: f64,
    /// A saved pose older than this is not used, seconds.
    pub state_max_age_s: f64,
    /// Where the start-up cache of the built grid lives (`cache_dir`).
    pub cache_dir: CacheDir,
    /// How many clients each client-facing service admits (`[clients]`).
    pub clients: fuzzyloc_shm::ClientCapacity,
    /// Most memory the localizer may need, by [`Localizer::estimate_memory`], bytes.
    pub max_memory_bytes: u64,
    pub laser_mount: LaserMount,
    /// The localizer configuration: laser mount, odometry gate and the algorithm sections.
    pub localizer: LocalizerConfig,
}

/// The `cache_dir` key: where the start-up cache of the built grid lives
/// ([`crate::cache`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CacheDir {
    /// Not set: the directory systemd gives the unit with `CacheDirectory=`
    /// (`$CACHE_DIRECTORY`) when there is one, else no cache.
    Default,
    /// `cache_dir = ""`: no cache.
    Off,
    /// `cache_dir = "/absolute/path"`.
    At(PathBuf),
}

impl CacheDir {
    /// The directory to use, given `$CACHE_DIRECTORY` (systemd lists one per
    /// `CacheDirectory=` entry, colon-separated: the first is used).
    pub fn resolve(&self, cache_directory_env: Option<&std::ffi::OsStr>) -> Option<PathBuf> {
        match self {
            CacheDir::Off => None,
            CacheDir::At(p) => Some(p.clone()),
            CacheDir::Default => {
                let env = cache_directory_env?.to_str()?;
                let first = env.split(':').next().unwrap_or("");
                (!first.is_empty()).then(|| PathBuf::from(first))
            }
        }
    }
}

impl DaemonConfig {
    /// The localizer configuration (laser mount and the algorithm sections).
    pub fn localizer_config(&self) -> LocalizerConfig {
        self.localizer.clone()
    }

    /// Reads and validates a config file.
    pub fn from_file(path: &Path) -> Result<DaemonConfig, ConfigError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            path: shown.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &shown, path.parent())
    }

    /// Parses config text; `path` names the origin in errors, `base_dir` resolves relative map
    /// paths.
    pub fn from_toml_str(
        text: &str,
        path: &str,
        base_dir: Option<&Path>,
    ) -> Result<DaemonConfig, ConfigError> {
        let table: toml::Table =
            text.parse()
                .map_err(|e: toml::de::Error| ConfigError::Syntax {
                    path: path.to_string(),
                    reason: e.message().to_string(),
                })?;
        let mut top = Section::new(path, "", &table);
        let root = top.string("root")?.unwrap_or_else(|| "default".to_string());
        if let Err(e) = fuzzyloc_shm::Root::new(&root) {
            return Err(top.invalid("root", e.to_string()));
        }
        let map_source = top.string("map")?.ok_or_else(|| top.missing("map"))?;
        let map = load_map(&map_source, path, base_dir)?;
        let budget_ms = top.f64("budget_ms")?.unwrap_or(18.0);
        top.check(
            budget_ms > 0.0 && budget_ms < 10_000.0,
            "budget_ms",
            "must be in (0, 10000)",
        )?;
        let belief_rate_hz = top.f64("belief_rate_hz")?.unwrap_or(1.0);
        top.check(
            (0.0..=100.0).contains(&belief_rate_hz),
            "belief_rate_hz",
            "must be in [0, 100]",
        )?;
        let scan_timeout_ms = top.u64("scan_timeout_ms")?.unwrap_or(500);
        top.check(
            scan_timeout_ms >= 10,
            "scan_timeout_ms",
            "must be at least 10",
        )?;
        let state_file = read_state_file(&mut top)?;
        let cache_dir = read_cache_dir(&mut top)?;
        let save_pose_period_s = top.f64("save_pose_period_s")?.unwrap_or(5.0);
        top.check(
            save_pose_period_s >= 0.1,
            "save_pose_period_s",
            "must be at least 0.1",
        )?;
        let start_from_state = top.bool("start_from_state")?.unwrap_or(false);
        if start_from_state && state_file.is_none() {
            return Err(top.invalid("start_from_state", "needs `state_file`".to_string()));
        }
        let state_sigma_xy_m = top.f64("state_sigma_xy_m")?.unwrap_or(0.3);
        let (lo, hi) = SET_POSE_SIGMA_XY_M;
        top.check_range(state_sigma_xy_m, lo, hi, "state_sigma_xy_m")?;
        let sigma_deg = top.f64("state_sigma_heading_deg")?.unwrap_or(6.0);
        let (lo, hi) = SET_POSE_SIGMA_HEADING_RAD;
        top.check_range(
            sigma_deg,
            lo.to_degrees(),
            hi.to_degrees(),
            "state_sigma_heading_deg",
        )?;
        let state_max_age_s = top.f64("state_max_age_s")?.unwrap_or(120.0);
        top.check_range(state_max_age_s, 1.0, 1e7, "state_max_age_s")?;
        let max_memory_mb = top.u64("max_memory_mb")?.unwrap_or(2048);
        top.check_range(
            max_memory_mb as f64,
            1.0,
            MAX_MEMORY_MB as f64,
            "max_memory_mb",
        )?;

        let laser_mount = read_laser_mount(&mut top, path)?;

        let mut localizer = LocalizerConfig::new(laser_mount);
        if let Some(v) = top.f64("max_odometry_jump_m")? {
            top.check(v > 0.0, "max_odometry_jump_m", "must be > 0")?;
            localizer.max_odometry_jump_m = v;
        }
        top.renamed("max_odometry_jump_rad", "max_odometry_jump_deg", Unit::Deg)?;
        if let Some(v) = top.deg("max_odometry_jump_deg")? {
            top.check(v > 0.0, "max_odometry_jump_deg", "must be > 0 degrees")?;
            localizer.max_odometry_jump_rad = v;
        }
        if let Some(v) = top.u32("max_scans_since_seen")? {
            localizer.max_scans_since_seen = v;
        }
        if let Some(v) = top.u32("prior_confirm_scans")? {
            top.check_range(v as f64, 0.0, 1000.0, "prior_confirm_scans")?;
            localizer.prior_confirm_scans = v;
        }
        let clients = read_clients(&mut top, path)?;
        apply_algorithm_sections(&mut top, path, &mut localizer)?;
        top.finish()?;
        let max_memory_bytes = max_memory_mb << 20;
        check_limits(path, &map, &localizer, max_memory_bytes)?;
        Ok(DaemonConfig {
            root,
            map_source,
            map,
            budget_ns: (budget_ms * 1e6) as u64,
            belief_rate_hz,
            scan_timeout_ms,
            state_file,
            save_pose_period_s,
            start_from_state,
            state_sigma_xy_m,
            state_sigma_heading_rad: sigma_deg.to_radians(),
            state_max_age_s,
            cache_dir,
            max_memory_bytes,
            clients,
            laser_mount,
            localizer,
        })
    }
}

/// `state_file`, checked once here instead of failing at every save period.
fn read_state_file(top: &mut Section<'_>) -> Result<Option<PathBuf>, ConfigError> {
    let state_file = top.string("state_file")?.map(PathBuf::from);
    if let Some(f) = &state_file {
        let dir = match f.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !dir.is_dir() {
            return Err(top.invalid(
                "state_file",
                format!("its directory {} does not exist", dir.display()),
            ));
        }
        if f.is_dir() {
            return Err(top.invalid("state_file", format!("{} is a directory", f.display())));
        }
    }
    Ok(state_file)
}

/// `cache_dir`: unset = the default, `""` = no cache, otherwise an absolute path.
fn read_cache_dir(top: &mut Section<'_>) -> Result<CacheDir, ConfigError> {
    Ok(match top.string("cache_dir")? {
        None => CacheDir::Default,
        Some(d) if d.is_empty() => CacheDir::Off,
        Some(d) if Path::new(&d).is_absolute() => CacheDir::At(PathBuf::from(d)),
        Some(d) => {
            return Err(top.invalid(
                "cache_dir",
                format!("{d:?} must be an absolute path (\"\" for no cache)"),
            ))
        }
    })
}

/// `[laser_mount]` (required): within 10 m of the robot centre, heading in degrees.
fn read_laser_mount(top: &mut Section<'_>, path: &str) -> Result<Pose2, ConfigError> {
    let mount_table = top
        .table("laser_mount")?
        .ok_or_else(|| top.missing("laser_mount"))?;
    let mut m = Section::new(path, "laser_mount", mount_table);
    m.renamed("heading_rad", "heading_deg", Unit::Deg)?;
    let laser_mount = Pose2::new(
        m.f64("x_m")?.ok_or_else(|| m.missing("x_m"))?,
        m.f64("y_m")?.ok_or_else(|| m.missing("y_m"))?,
        m.deg("heading_deg")?
            .ok_or_else(|| m.missing("heading_deg"))?,
    );
    for (k, v, limit) in [
        ("x_m", laser_mount.x_m, 10.0),
        ("y_m", laser_mount.y_m, 10.0),
    ] {
        m.check_range(v, -limit, limit, k)?;
    }
    m.check_deg_range(laser_mount.heading_rad, -360.0, 360.0, "heading_deg")?;
    m.finish()?;
    Ok(laser_mount)
}

/// `[clients]`: each service's capacity.
fn read_clients(
    top: &mut Section<'_>,
    path: &str,
) -> Result<fuzzyloc_shm::ClientCapacity, ConfigError> {
    let mut clients = fuzzyloc_shm::ClientCapacity::default();
    if let Some(t) = top.table("clients")? {
        let mut s = Section::new(path, "clients", t);
        let c = &mut clients;
        for (k, slot) in [
            ("pose_subscribers", &mut c.pose_subscribers),
            ("status_subscribers", &mut c.status_subscribers),
            ("lps_subscribers", &mut c.lps_subscribers),
            ("belief_subscribers", &mut c.belief_subscribers),
            ("control_clients", &mut c.control_clients),
        ] {
            if let Some(v) = s.usize(k)? {
                s.check_range(v as f64, 1.0, fuzzyloc_shm::MAX_CLIENT_CAPACITY as f64, k)?;
                *slot = v;
            }
        }
        s.finish()?;
    }
    Ok(clients)
}

/// The algorithm's sections: `[extractor]`, `[lps]`, `[grid]` and its subtables.
fn apply_algorithm_sections(
    top: &mut Section<'_>,
    path: &str,
    localizer: &mut LocalizerConfig,
) -> Result<(), ConfigError> {
    if let Some(t) = top.table("extractor")? {
        let mut s = Section::new(path, "extractor", t);
        apply_extractor(&mut s, &mut localizer.extractor)?;
        s.finish()?;
        localizer
            .extractor
            .validate()
            .map_err(|e| ConfigError::Invalid {
                path: path.to_string(),
                key: format!("extractor.{}", e.name),
                reason: e.reason.clone(),
            })?;
    }
    if let Some(t) = top.table("lps")? {
        let mut s = Section::new(path, "lps", t);
        for k in ["max_translation_m", "max_rotation_rad"] {
            s.removed(
                k,
                "any gap between two scans widens the local perceptual state instead of \
                 clearing it (docs/decisions.md)",
            )?;
        }
        apply_lps(&mut s, &mut localizer.lps)?;
        check_lps(&s, &localizer.lps)?;
        s.finish()?;
        localizer.lps.validate().map_err(|e| ConfigError::Invalid {
            path: path.to_string(),
            key: format!("lps.{}", user_key(LPS_KEYS, e.name)),
            reason: e.reason.clone(),
        })?;
    }
    if let Some(t) = top.table("grid")? {
        let mut s = Section::new(path, "grid", t);
        apply_grid(&mut s, &mut localizer.grid)?;
        if let Some(w) = s.table("window")? {
            let mut ws = Section::new(path, "grid.window", w);
            apply_window(&mut ws, &mut localizer.grid.window)?;
            ws.finish()?;
        }
        if let Some(b) = s.table("beams")? {
            let mut bs = Section::new(path, "grid.beams", b);
            apply_beams(&mut bs, &mut localizer.grid.beams)?;
            check_beams(&bs, &localizer.grid.beams)?;
            bs.finish()?;
        }
        if let Some(d) = s.table("discount")? {
            let mut ds = Section::new(path, "grid.discount", d);
            apply_discount(&mut ds, &mut localizer.grid.discount)?;
            check_discount(&ds, &localizer.grid.discount)?;
            ds.finish()?;
        }
        if let Some(o) = s.table("obs_heading")? {
            let mut os = Section::new(path, "grid.obs_heading", o);
            obs_heading(&mut os, &mut localizer.grid.obs_heading)?;
            os.finish()?;
        }
        s.finish()?;
    }
    Ok(())
}

/// Size limits, and the memory the localizer would need, before anything is allocated.
fn check_limits(
    path: &str,
    map: &Map,
    localizer: &LocalizerConfig,
    max_memory_bytes: u64,
) -> Result<(), ConfigError> {
    let invalid = |key: &str, reason: String| ConfigError::Invalid {
        path: path.to_string(),
        key: key.to_string(),
        reason,
    };
    if localizer.grid.max_cells > MAX_CELLS_LIMIT {
        return Err(invalid(
            "grid.max_cells",
            format!(
                "must be at most {MAX_CELLS_LIMIT}, got {}",
                localizer.grid.max_cells
            ),
        ));
    }
    if localizer.grid.threads > MAX_GRID_THREADS {
        return Err(invalid(
            "grid.threads",
            format!(
                "must be at most {MAX_GRID_THREADS} (0 = the machine's cores), got {}",
                localizer.grid.threads
            ),
        ));
    }
    // Estimated before anything is allocated (`--check` included).
    let need = Localizer::estimate_memory(map, localizer);
    if need.total_bytes > max_memory_bytes {
        let max_memory_mb = max_memory_bytes >> 20;
        return Err(invalid(
            "max_memory_mb",
            format!(
                "the localizer for this map would need {need}, more than max_memory_mb = \
                 {max_memory_mb}: use a coarser grid.cell_size_m, a smaller map or a \
                 larger max_memory_mb"
            ),
        ));
    }
    Ok(())
}

fn load_map(source: &str, path: &str, base_dir: Option<&Path>) -> Result<Map, ConfigError> {
    if let Some(m) = builtin(source) {
        return Ok(m);
    }
    let looks_like_file = source.contains('/') || source.ends_with(".toml");
    if !looks_like_file {
        return Err(ConfigError::Map {
            path: path.to_string(),
            reason: format!(
                "{source:?} is neither a built-in map ({}) nor a .toml file path",
                BUILTIN_MAPS.join(", ")
            ),
        });
    }
    let mut file = PathBuf::from(source);
    if file.is_relative() {
        if let Some(dir) = base_dir {
            file = dir.join(file);
        }
    }
    // A huge file is refused by its size, before it is read.
    if let Ok(md) = std::fs::metadata(&file) {
        let max = fuzzyloc_core::map::MAX_MAP_TEXT_BYTES as u64;
        if md.len() > max {
            return Err(ConfigError::Map {
                path: path.to_string(),
                reason: format!(
                    "{} is {} MB, more than the {} MB a map may have",
                    file.display(),
                    md.len() >> 20,
                    max >> 20
                ),
            });
        }
    }
    let text = std::fs::read_to_string(&file).map_err(|e| ConfigError::Map {
        path: path.to_string(),
        reason: format!("cannot read {}: {e}", file.display()),
    })?;
    Map::from_toml_str(&text, &file.display().to_string()).map_err(|e| ConfigError::Map {
        path: path.to_string(),
        reason: e.to_string(),
    })
}

/// One TOML table being read; remembers which keys were used so leftovers can be refused.
struct Section<'a> {
    path: &'a str,
    prefix: &'static str,
    table: &'a toml::Table,
    used: BTreeSet<&'a str>,
    /// Every key asked for (present or not): the known keys, for typo hints.
    asked: Vec<&'a str>,
}

impl<'a> Section<'a> {
    fn new(path: &'a str, prefix: &'static str, table: &'a toml::Table) -> Self {
        Section {
            path,
            prefix,
            table,
            used: BTreeSet::new(),
            asked: Vec::new(),
        }
    }
    fn key(&self, k: &str) -> String {
        if self.prefix.is_empty() {
            k.to_string()
        } else {
            format!("{}.{k}", self.prefix)
        }
    }
    fn get(&mut self, k: &'a str) -> Option<&'a toml::Value> {
        self.asked.push(k);
        let v = self.table.get(k);
        if v.is_some() {
            self.used.insert(k);
        }
        v
    }
    fn wrong(&self, k: &str, expected: &'static str, v: &toml::Value) -> ConfigError {
        ConfigError::WrongType {
            path: self.path.to_string(),
            key: self.key(k),
            expected,
            found: format!("{} `{v}`", v.type_str()),
        }
    }
    /// A key that no longer exists: refused with what replaced it.
    fn removed(&self, k: &str, replacement: &'static str) -> Result<(), ConfigError> {
        if self.table.contains_key(k) {
            return Err(ConfigError::Removed {
                path: self.path.to_string(),
                key: self.key(k),
                replacement,
            });
        }
        Ok(())
    }
    fn missing(&self, k: &str) -> ConfigError {
        ConfigError::Missing {
            path: self.path.to_string(),
            key: self.key(k),
        }
    }
    fn invalid(&self, k: &str, reason: String) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.to_string(),
            key: self.key(k),
            reason,
        }
    }
    fn check(&self, ok: bool, k: &str, reason: &str) -> Result<(), ConfigError> {
        if ok {
            Ok(())
        } else {
            Err(self.invalid(k, reason.to_string()))
        }
    }
    /// `v` within `[lo, hi]`, or an error naming the key and the range (numbers kept short).
    fn check_range(&self, v: f64, lo: f64, hi: f64, k: &str) -> Result<(), ConfigError> {
        if v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.invalid(
                k,
                format!(
                    "must be in [{}, {}], got {}",
                    short_number(lo),
                    short_number(hi),
                    short_number(v)
                ),
            ))
        }
    }
    fn f64(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Float(f)) if f.is_finite() => Ok(Some(*f)),
            Some(toml::Value::Integer(i)) => Ok(Some(*i as f64)),
            Some(v) => Err(self.wrong(k, "a finite number", v)),
        }
    }
    fn f32(&mut self, k: &'a str) -> Result<Option<f32>, ConfigError> {
        Ok(self.f64(k)?.map(|v| v as f32))
    }
    /// An angle written in degrees, returned in radians.
    fn deg(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::Deg.to_core()))
    }
    /// An angle per metre written in degrees per metre, returned in radians per metre.
    fn deg_per_m(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::DegPerM.to_core()))
    }
    /// A quantity per angle turned written per degree, returned per radian.
    fn per_deg(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::PerDeg.to_core()))
    }
    /// An angle per angle turned: a ratio, the same number in degrees as in radians.
    fn deg_per_deg(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::DegPerDeg.to_core()))
    }
    /// The core's radian name `old` of the key `new`: refused, naming `new` and its unit.
    fn renamed(&self, old: &str, new: &str, unit: Unit) -> Result<(), ConfigError> {
        if self.table.contains_key(old) {
            return Err(ConfigError::Renamed {
                path: self.path.to_string(),
                key: self.key(old),
                new_key: self.key(new),
                unit: unit.name().to_string(),
            });
        }
        Ok(())
    }
    /// An angle `rad` (read from the degrees key `k`) within `[lo, hi]` degrees, or an error
    /// naming the key and the range in degrees.
    fn check_deg_range(&self, rad: f64, lo: f64, hi: f64, k: &str) -> Result<(), ConfigError> {
        if rad >= lo.to_radians() && rad <= hi.to_radians() {
            Ok(())
        } else {
            Err(self.invalid(
                k,
                format!(
                    "must be in [{}, {}] degrees, got {}",
                    short_number(lo),
                    short_number(hi),
                    short_number(rad.to_degrees())
                ),
            ))
        }
    }
    /// A string that must be one of `choices` (given as `(text, value)`).
    fn choice<T: Copy>(
        &mut self,
        k: &'a str,
        choices: &[(&str, T)],
    ) -> Result<Option<T>, ConfigError> {
        let Some(v) = self.string(k)? else {
            return Ok(None);
        };
        match choices.iter().find(|(name, _)| *name == v) {
            Some((_, t)) => Ok(Some(*t)),
            None => {
                let names: Vec<String> = choices.iter().map(|(n, _)| format!("{n:?}")).collect();
                Err(self.invalid(k, format!("{v:?} is not one of {}", names.join(", "))))
            }
        }
    }
    fn u64(&mut self, k: &'a str) -> Result<Option<u64>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Integer(i)) if *i >= 0 => Ok(Some(*i as u64)),
            Some(v) => Err(self.wrong(k, "a non-negative integer", v)),
        }
    }
    fn u32(&mut self, k: &'a str) -> Result<Option<u32>, ConfigError> {
        match self.u64(k)? {
            None => Ok(None),
            Some(v) => u32::try_from(v)
                .map(Some)
                .map_err(|_| self.invalid(k, "too large".into())),
        }
    }
    fn usize(&mut self, k: &'a str) -> Result<Option<usize>, ConfigError> {
        Ok(self.u32(k)?.map(|v| v as usize))
    }
    fn bool(&mut self, k: &'a str) -> Result<Option<bool>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Boolean(b)) => Ok(Some(*b)),
            Some(v) => Err(self.wrong(k, "true or false", v)),
        }
    }
    fn string(&mut self, k: &'a str) -> Result<Option<String>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::String(s)) => Ok(Some(s.clone())),
            Some(v) => Err(self.wrong(k, "a string", v)),
        }
    }
    fn table(&mut self, k: &'a str) -> Result<Option<&'a toml::Table>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Table(t)) => Ok(Some(t)),
            Some(v) => Err(self.wrong(k, "a table", v)),
        }
    }
    /// Refuses the first key that was not read.
    fn finish(self) -> Result<(), ConfigError> {
        match self.table.keys().find(|k| !self.used.contains(k.as_str())) {
            None => Ok(()),
            Some(k) => Err(ConfigError::UnknownKey {
                path: self.path.to_string(),
                key: self.key(k),
                hint: self
                    .asked
                    .iter()
                    .find(|c| close(c, k))
                    .map(|c| format!(" (did you mean `{}`?)", self.key(c)))
                    .unwrap_or_default(),
            }),
        }
    }
}

/// A typo hint: same length ±1 and at most 2 differing positions after aligning the prefix.
fn close(a: &str, b: &str) -> bool {
    if a.len().abs_diff(b.len()) > 1 {
        return false;
    }
    let common = a.bytes().zip(b.bytes()).take_while(|(x, y)| x == y).count();
    let ra: Vec<u8> = a.bytes().rev().collect();
    let rb: Vec<u8> = b.bytes().rev().collect();
    let tail = ra.iter().zip(rb.iter()).take_while(|(x, y)| x == y).count();
    common + tail + 2 >= a.len().max(b.len())
}

/// One line of `--print-config`: `key = value`, then its unit and meaning as a comment.
fn dump_key(out: &mut String, key: &str, value: &str, doc: &str) {
    let kv = format!("{key} = {value}");
    out.push_str(&format!("{kv:<36} # {doc}\n"));
}

/// The key of a field: its name, or the degrees key given with `as` (the field's radian name
/// is then refused naming it).
macro_rules! field_key {
    ($field:ident) => {
        stringify!($field)
    };
    ($field:ident as $key:ident) => {
        stringify!($key)
    };
}

/// A field's value as written: angles in degrees ([`Unit`]), the rest as they are.
macro_rules! field_text {
    (deg, $v:expr) => {
        Unit::Deg.show($v)
    };
    (deg_per_m, $v:expr) => {
        Unit::DegPerM.show($v)
    };
    (per_deg, $v:expr) => {
        Unit::PerDeg.show($v)
    };
    (deg_per_deg, $v:expr) => {
        Unit::DegPerDeg.show($v)
    };
    ($kind:ident, $v:expr) => {
        format!("{:?}", $v)
    };
}

/// Refuses the radian name of a degrees key.
macro_rules! field_renamed {
    ($s:ident, $kind:ident, $field:ident) => {};
    ($s:ident, deg, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::Deg)?
    };
    ($s:ident, deg_per_m, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::DegPerM)?
    };
    ($s:ident, per_deg, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::PerDeg)?
    };
    ($s:ident, deg_per_deg, $field:ident as $key:ident) => {
        $s.renamed(stringify!($field), stringify!($key), Unit::DegPerDeg)?
    };
}

/// Declares, once, the keys of an algorithm section: a reader that applies them, a writer
/// that prints the defaults with their unit and meaning (`--print-config`), and the table
/// (field name, key). Key = field name, or for an angle the degrees key given with `as`
/// (kinds `deg`, `deg_per_m`, `per_deg`, `deg_per_deg`: converted to the core's radians when
/// read). The doc starts with the unit ("m; …", "degrees; …") when the value has one.
macro_rules! section_fields {
    ($apply:ident, $dump:ident, $keys:ident, $ty:ty {
        $($kind:ident $field:ident $(as $key:ident)? $doc:literal),* $(,)?
    }) => {
        fn $apply(s: &mut Section<'_>, c: &mut $ty) -> Result<(), ConfigError> {
            $( field_renamed!(s, $kind, $field $(as $key)?); )*
            $( if let Some(v) = s.$kind(field_key!($field $(as $key)?))? { c.$field = v; } )*
            Ok(())
        }
        fn $dump(c: &$ty, out: &mut String) {
            $( dump_key(out, field_key!($field $(as $key)?), &field_text!($kind, c.$field), $doc); )*
        }
        /// (field name, key) of every key of the section.
        #[allow(dead_code)]
        const $keys: &[(&str, &str)] = &[ $( (stringify!($field), field_key!($field $(as $key)?)), )* ];
    };
}

/// The key of the core's field `name` in a section's table (the name itself if not there).
fn user_key<'a>(keys: &[(&'a str, &'a str)], name: &'a str) -> &'a str {
    keys.iter()
        .find(|(field, _)| *field == name)
        .map_or(name, |(_, key)| key)
}

section_fields!(apply_extractor, dump_extractor, EXTRACTOR_KEYS, ExtractorConfig {
    f64 break_distance_m "m; consecutive scan points farther apart than this start a new piece",
    usize min_points "points; fewest points in a line group (IEPF N_min)",
    f64 rho_max_m "m; IEPF split threshold at short range (farthest point from the chord)",
    f64 rho_max_per_m "m per m of range; the split threshold grows with range: max(rho_max_m, this · r)",
    f64 fit_core_quantile "probability; Student's t quantile of the ρ fit factor's core width",
    f64 fit_support_quantile "probability; Student's t quantile of the ρ fit factor's support width",
    f64 range_core_m "m; laser range factor, full core width (about 1σ of the range noise)",
    f64 range_support_m "m; laser range factor, full support width (about 3σ)",
    f64 dead_reckoning_core_m "m; dead-reckoning factor of ρ, full core width",
    f64 dead_reckoning_support_m "m; dead-reckoning factor of ρ, full support width",
    f64 min_rho_width_m "m; narrowest ρ core (collinear points give a zero fit width)",
    f64 min_length_m "m; shortest segment extracted",
});

section_fields!(apply_lps, dump_lps, LPS_KEYS, LpsConfig {
    usize capacity "segments; most segments the local perceptual state keeps",
    f64 growth_per_m "m per m; ρ core growth per metre travelled",
    per_deg growth_per_rad_per_m as growth_per_deg_per_m "m per degree per m of range; ρ core growth per degree turned",
    deg_per_deg phi_growth_per_rad as phi_growth_deg_per_deg "degrees per degree; φ core growth per degree turned",
    f64 phi_match "similarity in [0, 1]; least φ similarity for two segments to fuse",
    f64 rho_match "similarity in [0, 1]; least ρ similarity for two segments to fuse",
    f64 min_overlap_m "m; least overlap along the line for two segments to fuse (0 = any)",
    u32 max_count "readings; cap of a segment's reading count (old segments stay open to evidence)",
    deg clean_max_angle_rad as clean_max_angle_deg "degrees; largest orientation difference of a containment merge",
    f64 clean_containment_tol_m "m; tolerance of the containment test along the line",
    u32 clean_min_points "readings; segments with fewer are deleted",
    f64 clean_min_length_m "m; segments shorter than this are deleted",
    f64 clean_shape_factor "ratio; a segment must be longer than 2 · ρ support · this",
    u32 forget_after_scans "scans; a segment not seen for longer is forgotten",
    f64 forget_support_m "m; a segment whose ρ support grew wider is forgotten",
    f64 wall_min_length_m "m; a wall (observed by the grid) is at least this long",
    u32 wall_min_points "readings; a wall has at least this many readings",
    f64 wall_max_support_m "m; a wall's ρ support is at most this wide",
    u32 wall_min_observations "scans; a wall was seen in at least this many scans",
    f64 wall_min_distance_m "m; a wall is at least this far from the robot",
});

section_fields!(apply_grid_scalars, dump_grid_scalars, GRID_KEYS, GridConfig {
    f64 cell_size_m "m; side of a grid cell",
    f64 border_m "m; margin around the map's bounding box (kept at the floor)",
    usize max_cells "cells; larger grids are refused",
    f64 max_range_m "m; laser range used for visibility: farther walls never match a cell",
    f64 min_wall_length_m "m; shorter map walls are never matched (they still occlude)",
    f64 coplanar_occluder_m "m; a wall within this of another's line does not hide it (one surface drawn twice)",
    f32 bias "possibility; floor of every cell",
    f64 step_translation_m "m; odometry is applied once it adds up to this (or step_rotation_deg)",
    deg step_rotation_rad as step_rotation_deg "degrees; odometry is applied once it adds up to this (or step_translation_m)",
    f64 blur_per_m "m per m; blur reach per metre travelled",
    per_deg blur_per_rad as blur_per_deg "m per degree; blur reach per degree turned",
    f64 blur_decay_m "m; the blur's possibility falls by e over this distance slipped (1e9 = plateau)",
    f32 blur_edge "possibility; soft edge of every predict step (weight at one cell)",
    deg_per_deg heading_growth_per_rad as heading_growth_deg_per_deg "degrees per degree; heading core growth per degree turned (support: twice)",
    deg_per_m heading_growth_per_m as heading_growth_deg_per_m "degrees per m; heading core growth per metre travelled (support: twice)",
    deg push_max_core_rad as push_max_core_deg "degrees; cells with a wider heading core are not pushed by predict",
    f64 along_tolerance_m "m; slack fitting a segment inside a wall's visible extent",
    f64 rho_width_scale "ratio; band half-widths are this / 2 times the segment's ρ widths",
    f32 min_consistency "possibility; observations no cell explains this well are skipped (0 = off)",
    bool rejected_scans_lower_reliability "a scan whose observations were all rejected lowers the reliability",
    u32 reset_after_rejected_scans "scans; this many all-rejected full-pass scans reset to ignorance",
    bool snap_offsets "an applied observation moves each cell's sub-cell position onto the observed distance",
    bool disjoint_candidates_pick_best "candidates with disjoint headings: keep the one the belief supports",
    f32 along_min_fraction "ratio; share of the segment that must lie on the wall's visible extent",
    f32 top_threshold "possibility; cells above it form the top region (estimate, box)",
    f32 box_margin_cells "cells; the box extends this far beyond the top region",
    f64 localized_quality "ratio; localized needs one hypothesis and reliability · focus ≥ this",
    bool pose_from_best_hypothesis "with several hypotheses, the pose is the best one's (not the centre of all)",
    usize threads "threads; of the data-parallel passes (0 = the machine's cores; same result for any)",
});

section_fields!(apply_window, dump_window, WINDOW_KEYS, WindowConfig {
    bool enabled "off: every operation covers the whole grid",
    f32 active_margin "possibility; a cell is active when above the floor by this",
    u32 full_pass_every "scans; a full pass at least this often (0 = only when triggered)",
    f64 full_pass_below_reliability "reliability; a full pass on the next scan below this",
});

section_fields!(apply_beams, dump_beams, BEAM_KEYS, BeamConfig {
    usize beams "beams; used per scan for endpoints and free space (0 = off)",
    f64 fall_m "m; an endpoint's match falls to 0 at this distance from the nearest wall",
    f32 crossing_reliability "reliability; of a beam's free space (a wall across it)",
    f32 endpoint_reliability "reliability; of an endpoint far from every wall (furniture, people)",
    f32 reliability "reliability; of the whole beam observation when every beam is explained",
    f32 independent_beams "beams; the beams are worth this many independent ones",
    f64 min_travel_m "m; the beams are applied again after this much travel (or min_turn_deg)",
    deg min_turn_rad as min_turn_deg "degrees; the beams are applied again after this much turning (or min_travel_m)",
    f32 full_share "ratio; share of beams a true pose explains; less bounds the reliability",
    f32 min_height "possibility; cells below it are not evaluated",
    deg extra_half_span_rad as extra_half_span_deg "degrees; headings sampled over the cell's core widened by this each side",
    deg max_half_span_rad as max_half_span_deg "degrees; at most this far either side of a cell's heading",
    deg heading_step_rad as heading_step_deg "degrees; spacing of the sampled headings",
    usize max_poses "poses; above this many cells × headings the scan skips the beams",
});

section_fields!(apply_discount, dump_discount, DISCOUNT_KEYS, WallDiscount {
    f32 min_reliability "reliability; of a short wall segment seen once (1 with max = 1: the paper's update)",
    f32 max_reliability "reliability; of a long wall seen in many scans (a cell it does not explain keeps 1 − this)",
    f64 full_length_m "m; a segment this long counts as fully long",
    u32 full_observations "scans; a wall seen in this many scans counts as fully confirmed",
});

fn check_discount(s: &Section<'_>, d: &WallDiscount) -> Result<(), ConfigError> {
    d.validate()
        .map_err(|(key, reason)| s.invalid(key, reason.to_string()))
}

fn check_beams(s: &Section<'_>, b: &BeamConfig) -> Result<(), ConfigError> {
    s.check(
        b.beams <= 1081,
        "beams",
        "must be at most 1081 (a scan's beams)",
    )?;
    s.check(
        b.fall_m > 0.0 && b.fall_m <= 2.0,
        "fall_m",
        "must be in (0, 2] metres",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.crossing_reliability),
        "crossing_reliability",
        "must be in [0, 1]",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.endpoint_reliability),
        "endpoint_reliability",
        "must be in [0, 1]",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.reliability),
        "reliability",
        "must be in [0, 1]",
    )?;
    s.check(
        b.independent_beams > 0.0 && b.independent_beams <= 1081.0,
        "independent_beams",
        "must be in (0, 1081]",
    )?;
    s.check(b.min_travel_m >= 0.0, "min_travel_m", "must be >= 0")?;
    s.check(
        b.min_turn_rad >= 0.0,
        "min_turn_deg",
        "must be >= 0 degrees",
    )?;
    s.check(
        b.full_share > 0.0 && b.full_share <= 1.0,
        "full_share",
        "must be in (0, 1]",
    )?;
    s.check(
        (0.0..=1.0).contains(&b.min_height),
        "min_height",
        "must be in [0, 1]",
    )?;
    s.check(
        b.extra_half_span_rad >= 0.0,
        "extra_half_span_deg",
        "must be >= 0 degrees",
    )?;
    s.check(
        b.max_half_span_rad > 0.0 && b.max_half_span_rad <= 180f64.to_radians(),
        "max_half_span_deg",
        "must be in (0, 180] degrees",
    )?;
    s.check(
        b.heading_step_rad > 0.0 && b.heading_step_rad <= 180f64.to_radians(),
        "heading_step_deg",
        "must be in (0, 180] degrees",
    )?;
    s.check(
        b.max_poses <= 10_000_000,
        "max_poses",
        "must be at most 10 000 000",
    )
}

/// The angle keys of `[lps]` in degrees, before the core checks the rest in its units.
fn check_lps(s: &Section<'_>, l: &LpsConfig) -> Result<(), ConfigError> {
    s.check(
        l.growth_per_rad_per_m >= 0.0,
        "growth_per_deg_per_m",
        "must be >= 0",
    )?;
    s.check(
        l.phi_growth_per_rad >= 0.0,
        "phi_growth_deg_per_deg",
        "must be >= 0",
    )?;
    s.check_deg_range(l.clean_max_angle_rad, 0.0, 180.0, "clean_max_angle_deg")
}

const MOTIONS: [(&str, MotionModel); 2] = [
    ("per_cell", MotionModel::PerCell),
    ("global_shift", MotionModel::GlobalShift),
];

/// Keys of earlier versions, refused with what replaced them.
const REMOVED_GRID_KEYS: [(&str, &str); 3] = [
    (
        "envelope",
        "the product is always kept as the faithful outer envelope (the tight envelope lost \
         its comparison; docs/decisions.md)",
    ),
    (
        "normalisation",
        "normalisation is always additive (the divide variant lost its comparison; \
         docs/decisions.md)",
    ),
    (
        "rho_phi_coupling",
        "the band lies at ρ from the wall ([PAPER]); the coupling made the belief \
         overconfident (docs/decisions.md)",
    ),
];

fn apply_grid(s: &mut Section<'_>, g: &mut GridConfig) -> Result<(), ConfigError> {
    for (k, why) in REMOVED_GRID_KEYS {
        s.removed(k, why)?;
    }
    apply_grid_scalars(s, g)?;
    for (v, k) in [
        (g.step_rotation_rad, "step_rotation_deg"),
        (g.blur_per_rad, "blur_per_deg"),
        (g.heading_growth_per_rad, "heading_growth_deg_per_deg"),
        (g.heading_growth_per_m, "heading_growth_deg_per_m"),
        (g.push_max_core_rad, "push_max_core_deg"),
    ] {
        s.check(v >= 0.0, k, "must be >= 0")?;
    }
    s.check(g.cell_size_m > 0.0, "cell_size_m", "must be > 0")?;
    s.check(g.rho_width_scale > 0.0, "rho_width_scale", "must be > 0")?;
    s.check(
        g.blur_decay_m > 0.0,
        "blur_decay_m",
        "must be > 0 metres (1e9: the full-strength plateau)",
    )?;
    s.check(
        (0.0..=1.0).contains(&g.along_min_fraction),
        "along_min_fraction",
        "must be in [0, 1]",
    )?;
    s.check(
        g.box_margin_cells >= 0.0,
        "box_margin_cells",
        "must be >= 0",
    )?;
    s.check(
        (0.0..=1.0).contains(&g.coplanar_occluder_m),
        "coplanar_occluder_m",
        "must be in [0, 1] metres",
    )?;
    s.check(
        (0.0..=1.0).contains(&g.min_consistency),
        "min_consistency",
        "must be in [0, 1]",
    )?;
    if let Some(v) = s.choice("motion", &MOTIONS)? {
        g.motion = v;
    }
    Ok(())
}

fn obs_heading(s: &mut Section<'_>, o: &mut ObsHeading) -> Result<(), ConfigError> {
    const WHY: &str = "the observation's heading comes from the segment's φ trapezoid widened \
                       by core_extra_deg / support_extra_deg ([TCS]'s fixed widths lost their \
                       comparison; docs/decisions.md)";
    for k in ["mode", "core_rad", "support_rad"] {
        s.removed(k, WHY)?;
    }
    s.renamed("core_extra_rad", "core_extra_deg", Unit::Deg)?;
    s.renamed("support_extra_rad", "support_extra_deg", Unit::Deg)?;
    if let Some(v) = s.deg("core_extra_deg")? {
        o.core_extra_rad = v;
    }
    if let Some(v) = s.deg("support_extra_deg")? {
        o.support_extra_rad = v;
    }
    s.check(
        o.core_extra_rad >= 0.0,
        "core_extra_deg",
        "must be >= 0 degrees",
    )?;
    s.check(
        o.support_extra_rad >= 0.0,
        "support_extra_deg",
        "must be >= 0 degrees",
    )
}

fn name_of<T: PartialEq + Copy>(choices: &[(&'static str, T)], v: T) -> &'static str {
    choices
        .iter()
        .find(|(_, t)| *t == v)
        .map_or("?", |(n, _)| n)
}

fn dump_grid(g: &GridConfig, out: &mut String) {
    dump_grid_scalars(g, out);
    dump_key(
        out,
        "motion",
        &format!("{:?}", name_of(&MOTIONS, g.motion)),
        "per_cell (each cell moves along its own heading) or global_shift (the paper's)",
    );
    out.push_str(
        "\n[grid.obs_heading]                   # heading of an observation's candidates\n",
    );
    dump_key(
        out,
        "core_extra_deg",
        &Unit::Deg.show(g.obs_heading.core_extra_rad),
        "degrees; added to the segment's φ core",
    );
    dump_key(
        out,
        "support_extra_deg",
        &Unit::Deg.show(g.obs_heading.support_extra_rad),
        "degrees; added to the segment's φ support",
    );
    out.push_str(
        "\n[grid.discount]                      # wall observations discounted by their reliability\n",
    );
    dump_discount(&g.discount, out);
    out.push_str(
        "\n[grid.window]                        # cost in proportion to the belief's extent\n",
    );
    dump_window(&g.window, out);
    out.push_str("\n[grid.beams]                         # the scan's endpoints and free space against the map\n");
    dump_beams(&g.beams, out);
}

/// A complete config with every key at its default (for `--print-config`), each with its unit
/// and meaning.
pub fn default_config_text() -> String {
    let mut out = String::from(
        "# fuzzylocd configuration: every key with its default value, its unit and what it does.\n",
    );
    dump_service_keys(&mut out);
    out.push_str(
        "\n[laser_mount]                        # required: the laser's pose on the robot\n",
    );
    let mount: [(&str, String, &str); 3] = [
        ("x_m", "0.0".into(), "m; forward of the robot's origin"),
        ("y_m", "0.0".into(), "m; to the left of the robot's origin"),
        (
            "heading_deg",
            "0.0".into(),
            "degrees; counter-clockwise from the robot's forward axis",
        ),
    ];
    dump_keys(&mut out, &mount);
    dump_clients(&mut out);
    let defaults = LocalizerConfig::new(Pose2::IDENTITY);
    out.push_str("\n[extractor]                          # scan → line segments (IEPF, orthogonal fit, fuzzy ρ)\n");
    dump_extractor(&defaults.extractor, &mut out);
    out.push_str("\n[lps]                                # the local perceptual state: segments fused over time\n");
    dump_lps(&defaults.lps, &mut out);
    out.push_str("\n[grid]                               # the possibility grid: predict, observe, update, estimate\n");
    dump_grid(&defaults.grid, &mut out);
    out
}

fn dump_keys(out: &mut String, keys: &[(&str, String, &str)]) {
    for (key, value, doc) in keys {
        dump_key(out, key, value, doc);
    }
}

/// The top-level keys: the service, the saved pose, the limits.
fn dump_service_keys(out: &mut String) {
    let defaults = LocalizerConfig::new(Pose2::IDENTITY);
    let service: [(&str, String, &str); 5] = [
        (
            "root",
            "\"default\"".into(),
            "service root (robot name): services are fuzzyloc/<root>/...",
        ),
        (
            "map",
            "\"office\"".into(),
            "required; a built-in name or the path of a map .toml",
        ),
        (
            "budget_ms",
            "18.0".into(),
            "ms; a cycle longer than this counts as an overrun",
        ),
        (
            "belief_rate_hz",
            "1.0".into(),
            "Hz; belief snapshots published (0 = only on request)",
        ),
        (
            "scan_timeout_ms",
            "500".into(),
            "ms; no scan for this long: status says the input is silent",
        ),
    ];
    dump_keys(out, &service);
    out.push_str("# state_file = \"/var/lib/fuzzyloc/default.pose\"   # path; where the pose is saved (its directory must exist)\n");
    let saved_pose: [(&str, String, &str); 5] = [
        (
            "save_pose_period_s",
            "5.0".into(),
            "s; the pose is saved this often",
        ),
        (
            "start_from_state",
            "false".into(),
            "start from the saved pose (a prior to confirm), not from ignorance",
        ),
        (
            "state_sigma_xy_m",
            "0.3".into(),
            "m, 1 sigma; position uncertainty of a saved pose",
        ),
        (
            "state_sigma_heading_deg",
            "6.0".into(),
            "degrees, 1 sigma; heading uncertainty of a saved pose",
        ),
        (
            "state_max_age_s",
            "120.0".into(),
            "s; an older saved pose is not used",
        ),
    ];
    dump_keys(out, &saved_pose);
    out.push_str("# cache_dir = \"/var/cache/fuzzyloc\"      # path; start-up cache of the built grid (default: $CACHE_DIRECTORY from systemd's CacheDirectory=, else none; \"\" = none)\n");
    let limits: [(&str, String, &str); 5] = [
        (
            "max_memory_mb",
            "2048".into(),
            "MB; a map and grid estimated to need more are refused",
        ),
        (
            "max_odometry_jump_m",
            format!("{:?}", defaults.max_odometry_jump_m),
            "m; one odometry message moving more is refused as absurd",
        ),
        (
            "max_odometry_jump_deg",
            Unit::Deg.show(defaults.max_odometry_jump_rad),
            "degrees; one odometry message turning more is refused as absurd",
        ),
        (
            "max_scans_since_seen",
            format!("{:?}", defaults.max_scans_since_seen),
            "scans; LPS walls seen at most this long ago feed the grid (0 = this scan's)",
        ),
        (
            "prior_confirm_scans",
            format!("{:?}", defaults.prior_confirm_scans),
            "scans; a given pose is localized after this many confirming scans (0 = at once)",
        ),
    ];
    dump_keys(out, &limits);
}

/// `[clients]`: each service's capacity.
fn dump_clients(out: &mut String) {
    let c = fuzzyloc_shm::ClientCapacity::default();
    out.push_str("\n[clients]                            # how many clients each service admits, each in [1, 1024]\n");
    let clients: [(&str, String, &str); 5] = [
        (
            "pose_subscribers",
            c.pose_subscribers.to_string(),
            "clients; of the pose",
        ),
        (
            "status_subscribers",
            c.status_subscribers.to_string(),
            "clients; of the status",
        ),
        (
            "lps_subscribers",
            c.lps_subscribers.to_string(),
            "clients; of the local perceptual state",
        ),
        (
            "belief_subscribers",
            c.belief_subscribers.to_string(),
            "clients; of the belief snapshots",
        ),
        (
            "control_clients",
            c.control_clients.to_string(),
            "clients; of the control service (relocalize, set-pose)",
        ),
    ];
    dump_keys(out, &clients);
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = "map = \"office\"\n[laser_mount]\nx_m = 0.1\ny_m = 0\nheading_deg = 0\n";

    fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
        DaemonConfig::from_toml_str(text, "test.toml", None)
    }

    #[test]
    fn minimal_config_gets_documented_defaults() {
        let c = parse(MINIMAL).unwrap();
        assert_eq!(c.root, "default");
        assert_eq!(c.budget_ns, 18_000_000);
        assert_eq!(c.belief_rate_hz, 1.0);
        assert_eq!(c.laser_mount, Pose2::new(0.1, 0.0, 0.0));
        assert_eq!(c.localizer, LocalizerConfig::new(Pose2::new(0.1, 0.0, 0.0)));
        assert!(!c.map.walls.is_empty());
    }

    #[test]
    fn the_printed_defaults_parse_back_to_the_defaults() {
        let c = parse(&default_config_text()).unwrap();
        assert_eq!(c.localizer, LocalizerConfig::new(Pose2::IDENTITY));
        assert_eq!(c.budget_ns, 18_000_000);
    }

    #[test]
    fn every_printed_key_says_what_it_does_and_in_which_unit() {
        let text = default_config_text();
        let units = [
            "m;",
            "m,",
            "degrees;",
            "degrees per",
            "m per",
            "ms;",
            "s;",
            "Hz;",
            "MB;",
            "degrees,",
            "cells;",
            "scans;",
            "segments;",
            "readings;",
            "points;",
            "beams;",
            "poses;",
            "threads;",
            "clients;",
            "possibility;",
            "probability;",
            "ratio;",
            "reliability;",
            "similarity",
            "required;",
        ];
        let mut keys = 0;
        for line in text.lines() {
            let l = line.trim_start_matches("# ");
            let Some((kv, doc)) = l.split_once(" # ") else {
                assert!(
                    line.is_empty() || line.starts_with('[') || line.starts_with("# fuzzylocd"),
                    "a key without its doc: {line:?}"
                );
                continue;
            };
            if kv.starts_with('[') {
                continue;
            }
            keys += 1;
            let doc = doc.trim();
            assert!(doc.len() >= 12, "{line:?}");
            // Numbers carry their unit; flags and names say what they switch.
            let value = kv.split_once('=').map(|(_, v)| v.trim()).unwrap_or("");
            if value.parse::<f64>().is_ok() && !kv.trim_start().starts_with("enabled") {
                assert!(
                    units.iter().any(|u| doc.starts_with(u) || doc.contains(u)),
                    "no unit: {line:?}"
                );
            }
        }
        assert!(keys > 90, "{keys} keys");
    }

    /// Every key the core holds in radians is written in degrees: the radian name is refused
    /// naming its degrees key and unit.
    #[test]
    fn radian_keys_are_refused_naming_their_degrees_key() {
        let cases = [
            (
                "",
                "max_odometry_jump_rad",
                "max_odometry_jump_deg",
                "degrees",
            ),
            ("laser_mount", "heading_rad", "heading_deg", "degrees"),
            (
                "lps",
                "growth_per_rad_per_m",
                "growth_per_deg_per_m",
                "per degree turned",
            ),
            (
                "lps",
                "phi_growth_per_rad",
                "phi_growth_deg_per_deg",
                "degrees per degree turned",
            ),
            (
                "lps",
                "clean_max_angle_rad",
                "clean_max_angle_deg",
                "degrees",
            ),
            ("grid", "step_rotation_rad", "step_rotation_deg", "degrees"),
            ("grid", "blur_per_rad", "blur_per_deg", "per degree turned"),
            (
                "grid",
                "heading_growth_per_rad",
                "heading_growth_deg_per_deg",
                "degrees per degree turned",
            ),
            (
                "grid",
                "heading_growth_per_m",
                "heading_growth_deg_per_m",
                "degrees per metre",
            ),
            ("grid", "push_max_core_rad", "push_max_core_deg", "degrees"),
            (
                "grid.obs_heading",
                "core_extra_rad",
                "core_extra_deg",
                "degrees",
            ),
            (
                "grid.obs_heading",
                "support_extra_rad",
                "support_extra_deg",
                "degrees",
            ),
            ("grid.beams", "min_turn_rad", "min_turn_deg", "degrees"),
            (
                "grid.beams",
                "extra_half_span_rad",
                "extra_half_span_deg",
                "degrees",
            ),
            (
                "grid.beams",
                "max_half_span_rad",
                "max_half_span_deg",
                "degrees",
            ),
            (
                "grid.beams",
                "heading_step_rad",
                "heading_step_deg",
                "degrees",
            ),
        ];
        for (section, old, new, unit) in cases {
            let dotted = |k: &str| {
                if section.is_empty() {
                    k.to_string()
                } else {
                    format!("{section}.{k}")
                }
            };
            let text = match section {
                "" => format!("{old} = 0.5\n{MINIMAL}"),
                "laser_mount" => {
                    format!("map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\n{old} = 0.5\n")
                }
                _ => format!("{MINIMAL}[{section}]\n{old} = 0.5\n"),
            };
            let e = parse(&text).unwrap_err();
            assert_eq!(
                e,
                ConfigError::Renamed {
                    path: "test.toml".into(),
                    key: dotted(old),
                    new_key: dotted(new),
                    unit: unit.into(),
                },
                "{old}"
            );
            assert_eq!(
                e.to_string(),
                format!(
                    "test.toml: key `{}` was renamed to `{}` ({unit})",
                    dotted(old),
                    dotted(new)
                )
            );
            // The degrees key is read in its place.
            let text = text.replace(&format!("{old} = 0.5"), &format!("{new} = 0.5"));
            parse(&text).unwrap_or_else(|e| panic!("{new}: {e}"));
        }
        // No printed key is in radians, and every renamed key is printed under its new name.
        let printed = default_config_text();
        for line in printed.lines() {
            let key = line.split('=').next().unwrap().trim();
            assert!(!key.contains("_rad"), "a radian key is printed: {line:?}");
        }
        for (_, _, new, _) in cases {
            assert!(
                printed.lines().any(|l| l.starts_with(&format!("{new} = "))),
                "{new} is not printed"
            );
        }
    }

    /// Degrees are converted to the core's radians when read (rates by their unit).
    #[test]
    fn degrees_are_converted_to_radians() {
        let text = "max_odometry_jump_deg = 30\nmap = \"office\"\n[laser_mount]\nx_m = 0\n\
                    y_m = 0\nheading_deg = 90\n[lps]\ngrowth_per_deg_per_m = 0.001\n\
                    phi_growth_deg_per_deg = 0.4\nclean_max_angle_deg = 30\n[grid]\n\
                    step_rotation_deg = 1\nblur_per_deg = 0.002\n\
                    heading_growth_deg_per_deg = 0.25\nheading_growth_deg_per_m = 3\n\
                    push_max_core_deg = 60\n[grid.obs_heading]\ncore_extra_deg = 4\n\
                    support_extra_deg = 16\n[grid.beams]\nmin_turn_deg = 5\n\
                    extra_half_span_deg = 6\nmax_half_span_deg = 40\nheading_step_deg = 1.5\n";
        let c = parse(text).unwrap();
        let l = &c.localizer;
        assert_eq!(c.laser_mount.heading_rad, std::f64::consts::FRAC_PI_2);
        assert_eq!(l.laser_mount.heading_rad, std::f64::consts::FRAC_PI_2);
        assert_eq!(l.max_odometry_jump_rad, 30f64.to_radians());
        assert_eq!(l.lps.growth_per_rad_per_m, 0.001f64.to_degrees());
        assert_eq!(l.lps.phi_growth_per_rad, 0.4);
        assert_eq!(l.lps.clean_max_angle_rad, 30f64.to_radians());
        let g = &l.grid;
        assert_eq!(g.step_rotation_rad, 1f64.to_radians());
        assert_eq!(g.blur_per_rad, 0.002f64.to_degrees());
        assert_eq!(g.heading_growth_per_rad, 0.25);
        assert_eq!(g.heading_growth_per_m, 3f64.to_radians());
        assert_eq!(g.push_max_core_rad, 60f64.to_radians());
        assert_eq!(g.obs_heading.core_extra_rad, 4f64.to_radians());
        assert_eq!(g.obs_heading.support_extra_rad, 16f64.to_radians());
        assert_eq!(g.beams.min_turn_rad, 5f64.to_radians());
        assert_eq!(g.beams.extra_half_span_rad, 6f64.to_radians());
        assert_eq!(g.beams.max_half_span_rad, 40f64.to_radians());
        assert_eq!(g.beams.heading_step_rad, 1.5f64.to_radians());
    }

    /// The printed defaults read back to the core's defaults bit for bit, and show the degrees
    /// the core's defaults were written as.
    #[test]
    fn printed_angle_defaults_are_the_cores_in_degrees() {
        let text = default_config_text();
        let d = LocalizerConfig::new(Pose2::IDENTITY);
        let c = parse(&text).unwrap();
        let l = &c.localizer;
        let bits = |a: f64, b: f64, what: &str| assert_eq!(a.to_bits(), b.to_bits(), "{what}");
        bits(
            l.max_odometry_jump_rad,
            d.max_odometry_jump_rad,
            "max_odometry_jump",
        );
        bits(l.laser_mount.heading_rad, 0.0, "heading");
        bits(
            l.lps.growth_per_rad_per_m,
            d.lps.growth_per_rad_per_m,
            "growth",
        );
        bits(
            l.lps.phi_growth_per_rad,
            d.lps.phi_growth_per_rad,
            "phi_growth",
        );
        bits(
            l.lps.clean_max_angle_rad,
            d.lps.clean_max_angle_rad,
            "clean_max_angle",
        );
        let (g, dg) = (&l.grid, &d.grid);
        bits(g.step_rotation_rad, dg.step_rotation_rad, "step_rotation");
        bits(g.blur_per_rad, dg.blur_per_rad, "blur_per");
        bits(
            g.heading_growth_per_rad,
            dg.heading_growth_per_rad,
            "heading_growth/rad",
        );
        bits(
            g.heading_growth_per_m,
            dg.heading_growth_per_m,
            "heading_growth/m",
        );
        bits(g.push_max_core_rad, dg.push_max_core_rad, "push_max_core");
        bits(
            g.obs_heading.core_extra_rad,
            dg.obs_heading.core_extra_rad,
            "core_extra",
        );
        bits(
            g.obs_heading.support_extra_rad,
            dg.obs_heading.support_extra_rad,
            "support_extra",
        );
        bits(g.beams.min_turn_rad, dg.beams.min_turn_rad, "min_turn");
        bits(
            g.beams.extra_half_span_rad,
            dg.beams.extra_half_span_rad,
            "extra_half_span",
        );
        bits(
            g.beams.max_half_span_rad,
            dg.beams.max_half_span_rad,
            "max_half_span",
        );
        bits(
            g.beams.heading_step_rad,
            dg.beams.heading_step_rad,
            "heading_step",
        );
        assert_eq!(*l, d);
        // The values the core's defaults were written as (`x.to_radians()` in the core).
        for line in [
            "heading_deg = 0.0",
            "clean_max_angle_deg = 45.0",
            "phi_growth_deg_per_deg = 0.2",
            "growth_per_deg_per_m = 0.0",
            "step_rotation_deg = 0.25",
            "heading_growth_deg_per_deg = 0.3",
            "heading_growth_deg_per_m = 2.0",
            "push_max_core_deg = 90.0",
            "core_extra_deg = 2.0",
            "support_extra_deg = 15.0",
            "min_turn_deg = 10.0",
            "extra_half_span_deg = 5.0",
            "max_half_span_deg = 45.0",
            "heading_step_deg = 2.0",
            // 0.05 m per radian.
            "blur_per_deg = 0.0008726646259971648",
            "max_odometry_jump_deg = 60.0",
        ] {
            assert!(
                text.lines().any(|l| l.starts_with(&format!("{line} "))),
                "{line:?} not in the printed defaults"
            );
        }
        let c = parse(&format!("max_odometry_jump_deg = 60\n{MINIMAL}")).unwrap();
        assert_eq!(c.localizer.max_odometry_jump_rad, 60f64.to_radians());
    }

    /// Range checks of angle keys name the degrees key and give the limits in degrees.
    #[test]
    fn angle_range_errors_are_in_degrees() {
        let mount = "map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 400\n";
        for (text, key, reason) in [
            (
                mount.to_string(),
                "laser_mount.heading_deg",
                "must be in [-360, 360] degrees, got 400",
            ),
            (
                format!("max_odometry_jump_deg = 0\n{MINIMAL}"),
                "max_odometry_jump_deg",
                "must be > 0 degrees",
            ),
            (
                format!("{MINIMAL}[lps]\nclean_max_angle_deg = 200\n"),
                "lps.clean_max_angle_deg",
                "must be in [0, 180] degrees, got 200",
            ),
            (
                format!("{MINIMAL}[lps]\nphi_growth_deg_per_deg = -0.1\n"),
                "lps.phi_growth_deg_per_deg",
                "must be >= 0",
            ),
            (
                format!("{MINIMAL}[lps]\ngrowth_per_deg_per_m = -1\n"),
                "lps.growth_per_deg_per_m",
                "must be >= 0",
            ),
            (
                format!("{MINIMAL}[grid]\nstep_rotation_deg = -1\n"),
                "grid.step_rotation_deg",
                "must be >= 0",
            ),
            (
                format!("{MINIMAL}[grid]\nblur_per_deg = -1\n"),
                "grid.blur_per_deg",
                "must be >= 0",
            ),
            (
                format!("{MINIMAL}[grid.beams]\nmax_half_span_deg = 190\n"),
                "grid.beams.max_half_span_deg",
                "must be in (0, 180] degrees",
            ),
            (
                format!("{MINIMAL}[grid.beams]\nheading_step_deg = 0\n"),
                "grid.beams.heading_step_deg",
                "must be in (0, 180] degrees",
            ),
            (
                format!("{MINIMAL}[grid.beams]\nmin_turn_deg = -5\n"),
                "grid.beams.min_turn_deg",
                "must be >= 0 degrees",
            ),
            (
                format!("{MINIMAL}[grid.obs_heading]\nsupport_extra_deg = -5\n"),
                "grid.obs_heading.support_extra_deg",
                "must be >= 0 degrees",
            ),
        ] {
            let e = parse(&text).unwrap_err();
            assert_eq!(
                e,
                ConfigError::Invalid {
                    path: "test.toml".into(),
                    key: key.into(),
                    reason: reason.into()
                },
                "{key}"
            );
        }
        // The limits themselves are accepted.
        let c = parse(&format!(
            "{MINIMAL}[lps]\nclean_max_angle_deg = 180\n[grid.beams]\nmax_half_span_deg = 180\n"
        ))
        .unwrap();
        assert_eq!(c.localizer.lps.clean_max_angle_rad, std::f64::consts::PI);
        assert_eq!(
            c.localizer.grid.beams.max_half_span_rad,
            std::f64::consts::PI
        );
        // A core check that surfaces names the user's key.
        assert_eq!(
            user_key(LPS_KEYS, "clean_max_angle_rad"),
            "clean_max_angle_deg"
        );
        assert_eq!(user_key(LPS_KEYS, "capacity"), "capacity");
        assert_eq!(user_key(GRID_KEYS, "blur_per_rad"), "blur_per_deg");
    }

    #[test]
    fn the_cache_dir_is_absolute_empty_for_none_or_systemds() {
        assert_eq!(parse(MINIMAL).unwrap().cache_dir, CacheDir::Default);
        let c = parse(&format!("cache_dir = \"/var/cache/x\"\n{MINIMAL}")).unwrap();
        assert_eq!(c.cache_dir, CacheDir::At(PathBuf::from("/var/cache/x")));
        let c = parse(&format!("cache_dir = \"\"\n{MINIMAL}")).unwrap();
        assert_eq!(c.cache_dir, CacheDir::Off);
        let e = parse(&format!("cache_dir = \"cache\"\n{MINIMAL}")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "cache_dir"),
            "{e}"
        );
        assert!(e.to_string().contains("absolute path"), "{e}");
        let env = |s: &str| Some(std::ffi::OsString::from(s));
        let d = CacheDir::Default;
        assert_eq!(d.resolve(None), None);
        assert_eq!(
            d.resolve(env("/var/cache/fuzzyloc:/var/cache/other").as_deref()),
            Some(PathBuf::from("/var/cache/fuzzyloc"))
        );
        assert_eq!(d.resolve(env("").as_deref()), None);
        assert_eq!(
            CacheDir::Off.resolve(env("/var/cache/fuzzyloc").as_deref()),
            None
        );
        let at = CacheDir::At(PathBuf::from("/c"));
        assert_eq!(at.resolve(env("/d").as_deref()), Some(PathBuf::from("/c")));
    }

    #[test]
    fn algorithm_keys_are_applied() {
        let text = format!(
            "max_odometry_jump_m = 1.5\n{MINIMAL}[extractor]\nmin_points = 9\n[lps]\ncapacity = 10\n\
             [grid]\ncell_size_m = 0.2\nmotion = \"global_shift\"\n[grid.window]\nenabled = false\n\
             [grid.obs_heading]\ncore_extra_deg = 3\nsupport_extra_deg = 20\n\
             [grid.beams]\nbeams = 12\nmin_travel_m = 0.5\n"
        );
        let c = parse(&text).unwrap();
        let l = &c.localizer;
        assert_eq!(l.extractor.min_points, 9);
        assert_eq!(l.lps.capacity, 10);
        assert_eq!(l.grid.cell_size_m, 0.2);
        assert_eq!(l.grid.motion, MotionModel::GlobalShift);
        assert!(!l.grid.window.enabled);
        assert_eq!(
            l.grid.obs_heading,
            ObsHeading {
                core_extra_rad: 3f64.to_radians(),
                support_extra_rad: 20f64.to_radians()
            }
        );
        assert_eq!((l.grid.beams.beams, l.grid.beams.min_travel_m), (12, 0.5));
        assert_eq!(l.max_odometry_jump_m, 1.5);
        // Keys of earlier versions are refused with what replaced them.
        for (section, line, key) in [
            ("grid", "normalisation = \"divide\"", "grid.normalisation"),
            ("grid", "envelope = \"tight\"", "grid.envelope"),
            ("grid", "rho_phi_coupling = true", "grid.rho_phi_coupling"),
            ("lps", "max_translation_m = 2.0", "lps.max_translation_m"),
            ("lps", "max_rotation_rad = 1.0", "lps.max_rotation_rad"),
            (
                "grid.obs_heading",
                "mode = \"fixed\"",
                "grid.obs_heading.mode",
            ),
        ] {
            let e = parse(&format!("{MINIMAL}[{section}]\n{line}\n")).unwrap_err();
            assert!(
                matches!(&e, ConfigError::Removed { key: k, replacement, .. }
                    if k == key && replacement.contains("docs/decisions.md")),
                "{line}: {e}"
            );
        }
        let e = parse(&format!(
            "{MINIMAL}[grid.beams]\ncrossing_reliability = 1.5\n"
        ))
        .unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "grid.beams.crossing_reliability"),
            "{e}"
        );
        let e = parse(&format!("{MINIMAL}[grid]\nmotion = \"teleport\"\n")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "grid.motion"),
            "{e}"
        );
        let e = parse(&format!("{MINIMAL}[grid.window]\nenabeld = true\n")).unwrap_err();
        assert!(e.to_string().contains("`grid.window.enabeld`"), "{e}");
        let e = parse(&format!(
            "{MINIMAL}[grid.obs_heading]\ncore_extra_deg = -1.0\n"
        ))
        .unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "grid.obs_heading.core_extra_deg"),
            "{e}"
        );
    }

    #[test]
    fn unknown_keys_are_named_with_their_section() {
        let e = parse(&format!("{MINIMAL}[extractor]\nbreak_distanse_m = 1.0\n")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::UnknownKey { key, .. } if key == "extractor.break_distanse_m"),
            "{e}"
        );
        let e = parse(&format!("cell_sise = 1\n{MINIMAL}")).unwrap_err();
        assert!(e.to_string().contains("`cell_sise`"), "{e}");
        let e = parse(&format!("bugdet_ms = 1\n{MINIMAL}")).unwrap_err();
        assert!(e.to_string().contains("did you mean `budget_ms`"), "{e}");
    }

    #[test]
    fn type_and_range_errors_name_the_key() {
        let e = parse(&format!("budget_ms = \"fast\"\n{MINIMAL}")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::WrongType { key, .. } if key == "budget_ms"),
            "{e}"
        );
        let e = parse(&format!("belief_rate_hz = -1\n{MINIMAL}")).unwrap_err();
        assert!(matches!(&e, ConfigError::Invalid { key, .. } if key == "belief_rate_hz"));
        let e = parse(&format!("{MINIMAL}[extractor]\nfit_core_quantile = 2.0\n")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "extractor.fit_core_quantile"),
            "{e}"
        );
        for (line, key) in [
            ("along_min_fraction = 1.5", "grid.along_min_fraction"),
            ("rho_width_scale = 0", "grid.rho_width_scale"),
            ("box_margin_cells = -1", "grid.box_margin_cells"),
            ("coplanar_occluder_m = -0.1", "grid.coplanar_occluder_m"),
            ("min_consistency = 1.2", "grid.min_consistency"),
            ("cell_size_m = 0", "grid.cell_size_m"),
            ("blur_decay_m = 0", "grid.blur_decay_m"),
            ("blur_decay_m = -2.0", "grid.blur_decay_m"),
        ] {
            let e = parse(&format!("{MINIMAL}[grid]\n{line}\n")).unwrap_err();
            assert!(
                matches!(&e, ConfigError::Invalid { key: k, .. } if k == key),
                "{line}: {e}"
            );
        }
        for (line, key) in [
            ("min_reliability = 0", "grid.discount.min_reliability"),
            ("max_reliability = 0.2", "grid.discount.max_reliability"),
            ("full_length_m = 0", "grid.discount.full_length_m"),
            ("full_observations = 0", "grid.discount.full_observations"),
        ] {
            let e = parse(&format!("{MINIMAL}[grid.discount]\n{line}\n")).unwrap_err();
            assert!(
                matches!(&e, ConfigError::Invalid { key: k, .. } if k == key),
                "{line}: {e}"
            );
        }
        // The paper's update: every wall observation fully reliable.
        let paper = parse(&format!(
            "{MINIMAL}[grid.discount]\nmin_reliability = 1.0\nmax_reliability = 1.0\n"
        ))
        .unwrap();
        assert_eq!(paper.localizer.grid.discount.min_reliability, 1.0);
        assert_eq!(paper.localizer.grid.discount.max_reliability, 1.0);
        let ok = parse(&format!(
            "{MINIMAL}[grid]\nalong_min_fraction = 1.0\n\
             box_margin_cells = 1\ncoplanar_occluder_m = 0\n"
        ))
        .unwrap();
        assert_eq!(ok.localizer.grid.coplanar_occluder_m, 0.0);
        assert_eq!(ok.localizer.grid.along_min_fraction, 1.0);
        assert_eq!(ok.localizer.grid.box_margin_cells, 1.0);
        let e = parse("map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\n").unwrap_err();
        assert!(matches!(&e, ConfigError::Missing { key, .. } if key == "laser_mount.heading_deg"));
        let e = parse("root = \"a/b\"\nmap = \"office\"\n").unwrap_err();
        assert!(matches!(&e, ConfigError::Invalid { key, .. } if key == "root"));
        let e = parse(&format!("start_from_state = true\n{MINIMAL}")).unwrap_err();
        assert!(e.to_string().contains("state_file"), "{e}");
    }

    #[test]
    fn bad_maps_and_syntax_are_reported() {
        let e = parse("map = \"atlantis\"\n").unwrap_err();
        assert!(e.to_string().contains("office"), "{e}");
        let e = parse("map = \"/nonexistent/x.toml\"\n").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
        let e = parse("map = \n").unwrap_err();
        assert!(matches!(e, ConfigError::Syntax { .. }));
    }

    /// Out-of-range values are refused naming the key, with short
    /// numbers; memory is estimated before anything is allocated.
    #[test]
    fn range_and_size_checks_name_the_key() {
        let mount = |x: &str| {
            format!("map = \"office\"\n[laser_mount]\nx_m = {x}\ny_m = 0\nheading_deg = 0\n")
        };
        let e = parse(&mount("1e300")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "laser_mount.x_m"),
            "{e}"
        );
        assert!(
            e.to_string().contains("1.000e300") && e.to_string().len() < 120,
            "{e}"
        );
        let e = parse(&mount("nan")).unwrap_err();
        assert!(e.to_string().contains("laser_mount.x_m"), "{e}");
        for (text, key) in [
            (format!("{MINIMAL}[lps]\ncapacity = 0\n"), "lps.capacity"),
            (
                format!("{MINIMAL}[lps]\ncapacity = 1000000000\n"),
                "lps.capacity",
            ),
            (
                format!("{MINIMAL}[grid]\nmax_cells = 4294967295\n"),
                "grid.max_cells",
            ),
            (
                format!("state_sigma_xy_m = 1e300\n{MINIMAL}"),
                "state_sigma_xy_m",
            ),
            (
                format!("state_sigma_heading_deg = 1e-300\n{MINIMAL}"),
                "state_sigma_heading_deg",
            ),
            (format!("max_memory_mb = 0\n{MINIMAL}"), "max_memory_mb"),
            (
                format!("state_file = \"/nonexistent-dir-r14/x.pose\"\n{MINIMAL}"),
                "state_file",
            ),
        ] {
            let e = parse(&text).unwrap_err();
            assert!(
                matches!(&e, ConfigError::Invalid { key: k, .. } if k == key),
                "{key}: {e}"
            );
            assert!(e.to_string().len() < 200, "{e}");
        }
        let e = parse(&format!(
            "state_file = \"/nonexistent-dir-r14/x.pose\"\n{MINIMAL}"
        ))
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("/nonexistent-dir-r14 does not exist"),
            "{e}"
        );
        // A fine grid on the basement needs more than a 32 MB budget: refused with the estimate.
        let text = "max_memory_mb = 32\nmap = \"basement\"\n[laser_mount]\nx_m = 0\ny_m = 0\n\
                    heading_deg = 0\n[grid]\ncell_size_m = 0.05\n";
        let e = parse(text).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "max_memory_mb"),
            "{e}"
        );
        assert!(e.to_string().contains("would need about"), "{e}");
        assert!(e.to_string().contains("MB"), "{e}");
        let c = parse(&format!("max_memory_mb = 64\n{MINIMAL}")).unwrap();
        assert_eq!(c.max_memory_bytes, 64 << 20);
        // [clients]: each service's client capacity, bounded.
        let c = parse(&format!("{MINIMAL}[clients]\npose_subscribers = 256\n")).unwrap();
        assert_eq!(c.clients.pose_subscribers, 256);
        assert_eq!(c.clients.belief_subscribers, 8);
        assert_eq!(parse(MINIMAL).unwrap().clients.pose_subscribers, 128);
        let e = parse(&format!("{MINIMAL}[clients]\ncontrol_clients = 0\n")).unwrap_err();
        assert!(
            matches!(&e, ConfigError::Invalid { key, .. } if key == "clients.control_clients"),
            "{e}"
        );
        let e = parse(&format!("{MINIMAL}[clients]\npose_subscriber = 9\n")).unwrap_err();
        assert!(
            e.to_string()
                .contains("did you mean `clients.pose_subscribers`"),
            "{e}"
        );
        // A map file larger than any map is refused by its size, before it is read.
        let big = tempfile::NamedTempFile::with_suffix(".toml").unwrap();
        big.as_file()
            .set_len(fuzzyloc_core::map::MAX_MAP_TEXT_BYTES as u64 + 1)
            .unwrap();
        let text = format!(
            "map = {:?}\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 0\n",
            big.path().display().to_string()
        );
        let e = parse(&text).unwrap_err();
        assert!(matches!(e, ConfigError::Map { .. }), "{e}");
        assert!(e.to_string().contains("more than the 64 MB"), "{e}");
        let dir = std::env::temp_dir();
        let ok = format!("state_file = {:?}\n{MINIMAL}", dir.join("r14.pose"));
        assert!(parse(&ok).is_ok());
    }
}
