//! The daemon's TOML configuration: every key documented, every error naming the key.
//!
//! ```toml
//! root = "robot1"              # service root: services are fuzzyloc/<root>/...  (default "default")
//! map = "office"               # a built-in map name (office, basement) or a map file path
//!                              # (fuzzyloc_core::map::resolve; relative to the config file)
//!                              #                                                  (required)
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
//! Documented maxima: a map at most 100 000 walls with every coordinate within ±10 km;
//! `state_sigma_xy_m` in [0.01, 1000] m and `state_sigma_heading_deg` in [0.1, 180];
//! `state_file`'s directory must exist.
//!
//! [clients]                    # how many clients each service admits, each in [1, 1024]
//! pose_subscribers = 128       # `pose` subscribers (followers, planners)        (default 128)
//! status_subscribers = 128     # `daemon_status` subscribers                     (default 128)
//! lps_subscribers = 16         # `lps` subscribers (viewers)                      (default 16)
//! belief_subscribers = 8       # `belief` subscribers (viewers)                   (default 8)
//! control_clients = 128        # clients sending requests (status, relocalize)   (default 128)
//!                              # Clients take a request slot only when they send a request.
//! ```
//! and the localizer's keys, read by `fuzzyloc-config` (its crate docs list them):
//! `[laser_mount]` (required here), `max_odometry_jump_m`, `max_odometry_jump_deg`,
//! `max_scans_since_seen`, `prior_confirm_scans`, `[extractor]`, `[lps]`, `[registration]`, `[grid]` and its
//! subtables, angles in degrees.
//!
//! `fuzzylocd --print-config` prints all keys with their default values. Every key is read
//! with the same [`Section`] reader: unknown keys are refused by their dotted path with a typo
//! hint, wrong types and out-of-range values name the key.

use std::path::{Path, PathBuf};

use fuzzyloc_config::{dump_key, Section};
use fuzzyloc_core::{LaserMount, Localizer, LocalizerConfig, Map};
use fuzzyloc_shm::{SET_POSE_SIGMA_HEADING_RAD, SET_POSE_SIGMA_XY_M};

/// Why a configuration was refused: the reader's error, shared with the algorithm's keys.
pub use fuzzyloc_config::ConfigError;

/// Largest accepted `max_memory_mb`.
pub const MAX_MEMORY_MB: u64 = 65_536;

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
        let table = fuzzyloc_config::parse_table(text, path)?;
        let mut top = Section::new(path, "", &table);
        let root = top.string("root")?.unwrap_or_else(|| "default".to_string());
        if let Err(e) = fuzzyloc_shm::Root::new(&root) {
            return Err(top.invalid("root", e.to_string()));
        }
        let map_source = top.string("map")?.ok_or_else(|| top.missing("map"))?;
        let map = fuzzyloc_core::map::resolve(&map_source, base_dir, std::fs::File::open).map_err(
            |error| ConfigError::Map {
                path: path.to_string(),
                error,
            },
        )?;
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

        let laser_mount = fuzzyloc_config::read_laser_mount(&mut top)?;
        let mut localizer = LocalizerConfig::new(laser_mount);
        // The algorithm's top-level keys, then `[clients]`, then the algorithm's sections: the
        // order in which keys are read decides which of several errors is reported.
        fuzzyloc_config::apply_top_level_keys(&mut top, &mut localizer)?;
        let clients = read_clients(&mut top, path)?;
        fuzzyloc_config::apply_sections(&mut top, &mut localizer)?;
        top.finish()?;
        let max_memory_bytes = max_memory_mb << 20;
        fuzzyloc_config::check_limits(path, &localizer)?;
        check_memory(path, &map, &localizer, max_memory_bytes)?;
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

/// The memory the localizer would need, estimated before anything is allocated (`--check`
/// included).
fn check_memory(
    path: &str,
    map: &Map,
    localizer: &LocalizerConfig,
    max_memory_bytes: u64,
) -> Result<(), ConfigError> {
    let need = Localizer::estimate_memory(map, localizer);
    if need.total_bytes > max_memory_bytes {
        let max_memory_mb = max_memory_bytes >> 20;
        return Err(ConfigError::Invalid {
            path: path.to_string(),
            key: "max_memory_mb".to_string(),
            reason: format!(
                "the localizer for this map would need {need}, more than max_memory_mb = \
                 {max_memory_mb}: use a coarser grid.cell_size_m, a smaller map or a \
                 larger max_memory_mb"
            ),
        });
    }
    Ok(())
}

/// A complete config with every key at its default (for `--print-config`), each with its unit
/// and meaning.
pub fn default_config_text() -> String {
    let mut out = String::from(
        "# fuzzylocd configuration: every key with its default value, its unit and what it does.\n",
    );
    dump_service_keys(&mut out);
    fuzzyloc_config::dump_top_level_keys(&mut out);
    fuzzyloc_config::dump_laser_mount(&mut out);
    dump_clients(&mut out);
    fuzzyloc_config::dump_sections(&mut out);
    out
}

fn dump_keys(out: &mut String, keys: &[(&str, String, &str)]) {
    for (key, value, doc) in keys {
        dump_key(out, key, value, doc);
    }
}

/// The service's top-level keys: the service, the saved pose, the memory limit.
fn dump_service_keys(out: &mut String) {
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
    dump_key(
        out,
        "max_memory_mb",
        "2048",
        "MB; a map and grid estimated to need more are refused",
    );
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
    use fuzzyloc_core::Pose2;

    const MINIMAL: &str = "map = \"office\"\n[laser_mount]\nx_m = 0.1\ny_m = 0\nheading_deg = 0\n";

    fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
        DaemonConfig::from_toml_str(text, "test.toml", None)
    }

    /// The config crate's list of service keys (what `fuzzyloc eval --config` refuses) is
    /// exactly the daemon's top-level keys that are not localizer parameters: those of
    /// `--print-config` (the optional ones are commented out there) minus the algorithm's.
    #[test]
    fn service_keys_are_the_daemons_keys_that_are_not_the_algorithms() {
        let text = default_config_text();
        let uncommented: String = text
            .lines()
            .map(|l| match l.strip_prefix("# ") {
                // An optional key, commented out: `# key = value`.
                Some(k)
                    if k.split_once(" = ").is_some_and(|(key, _)| {
                        !key.is_empty() && key.chars().all(|c| c.is_ascii_lowercase() || c == '_')
                    }) =>
                {
                    k
                }
                _ => l,
            })
            .filter(|l| !l.starts_with('#'))
            .map(|l| format!("{l}\n"))
            .collect();
        let all = fuzzyloc_config::parse_table(&uncommented, "print-config").unwrap();
        let mut algorithm = String::new();
        fuzzyloc_config::dump_top_level_keys(&mut algorithm);
        fuzzyloc_config::dump_sections(&mut algorithm);
        let algorithm = fuzzyloc_config::parse_table(&algorithm, "algorithm").unwrap();
        let mut service: Vec<&str> = all
            .keys()
            .map(String::as_str)
            .filter(|k| !algorithm.contains_key(*k))
            .collect();
        let mut expected = fuzzyloc_config::SERVICE_KEYS.to_vec();
        service.sort_unstable();
        expected.sort_unstable();
        assert_eq!(service, expected);
        // And every one of them is a key the daemon reads (not an unknown key).
        for k in fuzzyloc_config::SERVICE_KEYS {
            assert!(all.contains_key(k), "{k}");
        }
    }

    /// The reader formats numbers in messages by shm's rule, like the rest of the daemon.
    #[test]
    fn the_readers_short_numbers_are_shms() {
        for v in [0.0, 1e-4, 2.5, -7.25, 1e6, 1e300, f64::NAN, f64::INFINITY] {
            assert_eq!(
                fuzzyloc_config::short_number(v),
                fuzzyloc_shm::short_number(v)
            );
        }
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

    /// The daemon reads the algorithm's keys through `fuzzyloc-config` (whose tests cover each
    /// key): one key per part reaches the localizer, and no printed key is in radians.
    #[test]
    fn the_algorithm_keys_reach_the_localizer() {
        let text = format!(
            "max_odometry_jump_m = 1.5\n{MINIMAL}[extractor]\nmin_points = 9\n[lps]\ncapacity = 10\n\
             [grid]\ncell_size_m = 0.2\n[grid.beams]\nmin_turn_deg = 5\n"
        );
        let c = parse(&text).unwrap();
        let l = &c.localizer;
        assert_eq!(l.max_odometry_jump_m, 1.5);
        assert_eq!(l.extractor.min_points, 9);
        assert_eq!(l.lps.capacity, 10);
        assert_eq!(l.grid.build.cell_size_m, 0.2);
        assert_eq!(l.grid.beams.min_turn_rad, 5f64.to_radians());
        assert_eq!(l.laser_mount, c.laser_mount);
        for line in default_config_text().lines() {
            let key = line.split('=').next().unwrap().trim();
            assert!(!key.contains("_rad"), "a radian key is printed: {line:?}");
        }
        let e = parse(&format!("{MINIMAL}[grid]\nblur_per_rad = 1\n")).unwrap_err();
        assert!(matches!(e, ConfigError::Renamed { .. }), "{e}");
        // The mount's degrees reach the daemon and its localizer alike.
        let c =
            parse("map = \"office\"\n[laser_mount]\nx_m = 0\ny_m = 0\nheading_deg = 90\n").unwrap();
        assert_eq!(c.laser_mount.heading_rad, std::f64::consts::FRAC_PI_2);
        assert_eq!(c.localizer.laser_mount, c.laser_mount);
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
        assert_eq!(ok.localizer.grid.build.coplanar_occluder_m, 0.0);
        assert_eq!(ok.localizer.grid.observe.along_min_fraction, 1.0);
        assert_eq!(ok.localizer.grid.estimate.box_margin_cells, 1.0);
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
        // A map file larger than any map is refused: at most the limit + 1 bytes are read.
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
