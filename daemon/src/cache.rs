//! The start-up cache: the grid's built parts (core's [`GridParts`]: the cell–wall table and
//! the distance field) in a file, so that a restart on a large map takes the parts instead of
//! building them again (seconds on real buildings' maps).
//!
//! **Where.** One file per service root, `grid-<root>.bin`, in the cache directory
//! (`cache_dir`, else systemd's `$CACHE_DIRECTORY`, else no cache). The directory must be a
//! real directory owned by the daemon's user that no other user may write to ([`check_dir`]): a
//! cache is trusted for what no check can verify (each record's side and visible extent).
//!
//! **Format** (bincode 2 through serde, little-endian, fixed-size integers): a [`Header`] —
//! magic, [`FORMAT_VERSION`], the daemon's crate version, the key, the body's length and CRC-32
//! — then the body, the parts' arrays. The key is the 64-bit FNV-1a hash of
//! [`GridParts::inputs`]: core's parts version, the grid configuration that shapes the parts
//! and the map's walls.
//!
//! **Never trusted blindly.** A file larger than [`MAX_FILE_BYTES`] is not read; decoding is
//! bounded by the same size; a wrong magic, version, crate version or key (stale), a wrong
//! length (truncated) or checksum (corrupt) is a [`Miss`], and so are parts that core refuses
//! ([`Localizer::from_parts`] checks them against the map and the build's invariants). A miss is
//! logged with its reason and the parts are built and written again, atomically (a temporary
//! file in the same directory, then a rename), on a thread of their own while the daemon serves.

use std::fs::OpenOptions;
use std::io::{Read, Write};
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::time::Instant;

use fuzzyloc_core::grid::{BuildProgress, GridParts, WallTableParts};
use fuzzyloc_core::localizer::LocalizerBuildError;
use fuzzyloc_core::Localizer;
use serde::{Deserialize, Serialize};
use tracing::{info, warn};

use crate::config::DaemonConfig;

/// Version of the file's layout; a file of another version is rebuilt.
pub const FORMAT_VERSION: u32 = 1;

/// The first bytes of every cache file.
const MAGIC: [u8; 8] = *b"FZLGRID\0";

/// Largest cache file read, bytes (1 GiB; the table of a 200 m × 200 m floor at 10 cm is about
/// 150 MB).
pub const MAX_FILE_BYTES: usize = 1 << 30;

/// Largest header, bytes (the crate version is its only variable part).
const MAX_HEADER_BYTES: usize = 4096;

/// The encoding of both parts of the file; the limit bounds what decoding may allocate.
fn codec<const LIMIT: usize>() -> impl bincode::config::Config {
    bincode::config::standard()
        .with_little_endian()
        .with_fixed_int_encoding()
        .with_limit::<LIMIT>()
}

/// What the file starts with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
struct Header {
    magic: [u8; 8],
    format_version: u32,
    crate_version: String,
    key: u64,
    body_bytes: u64,
    body_crc32: u32,
}

/// The parts' arrays, as core's [`GridParts`] holds them.
#[derive(Debug, Serialize, Deserialize)]
struct Body {
    tile_start: Vec<u32>,
    group_wall: Vec<u32>,
    group_end: Vec<u32>,
    cell: Vec<u16>,
    vis: Vec<[u16; 2]>,
    field_cm: Vec<u8>,
}

impl From<GridParts> for Body {
    fn from(p: GridParts) -> Self {
        let WallTableParts {
            tile_start,
            group_wall,
            group_end,
            cell,
            vis,
        } = p.table;
        Body {
            tile_start,
            group_wall,
            group_end,
            cell,
            vis,
            field_cm: p.field_cm,
        }
    }
}

impl From<Body> for GridParts {
    fn from(b: Body) -> Self {
        GridParts {
            table: WallTableParts {
                tile_start: b.tile_start,
                group_wall: b.group_wall,
                group_end: b.group_end,
                cell: b.cell,
                vis: b.vis,
            },
            field_cm: b.field_cm,
        }
    }
}

/// The cache key of `config`'s map and grid configuration: FNV-1a (64 bits) of
/// [`GridParts::inputs`].
pub fn key(config: &DaemonConfig) -> u64 {
    GridParts::inputs(&config.map, &config.localizer.grid)
        .iter()
        .fold(0xcbf2_9ce4_8422_2325, |h, &b| {
            (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
        })
}

/// Why the cache could not be used (logged; the parts are then built).
#[derive(Debug, thiserror::Error)]
pub enum Miss {
    #[error("no cache file yet")]
    Absent,
    #[error("cannot read it: {0}")]
    Unreadable(std::io::Error),
    #[error("{0}")]
    Untrusted(String),
    #[error("{found} bytes, more than the {max} a cache file may have")]
    TooLarge { found: u64, max: usize },
    #[error("not a fuzzyloc grid cache (or its header is damaged): {0}")]
    BadHeader(String),
    #[error("written in cache format {found}, this fuzzylocd reads {expected}")]
    FormatVersion { found: u32, expected: u32 },
    #[error("written by fuzzylocd {found}, this is {expected}")]
    CrateVersion { found: String, expected: String },
    #[error("stale: built for another map or grid configuration (key {found:016x}, now {expected:016x})")]
    Stale { found: u64, expected: u64 },
    #[error("truncated or padded: the body has {found} bytes, the header says {expected}")]
    Truncated { found: usize, expected: u64 },
    #[error("corrupt: the body's checksum is {found:08x}, the header says {expected:08x}")]
    Checksum { found: u32, expected: u32 },
    #[error("corrupt: the body does not decode: {0}")]
    BadBody(String),
    #[error("refused by the localizer: {0}")]
    Refused(LocalizerBuildError),
}

/// A usable cache directory and this root's file in it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GridCache {
    file: PathBuf,
}

impl GridCache {
    /// The cache of root `root` in `dir`, which is created (mode 0700) when it does not exist
    /// and must pass [`check_dir`]. The error says what is wrong with the directory.
    pub fn open(dir: &Path, root: &str) -> Result<GridCache, String> {
        if !dir.is_absolute() {
            return Err(format!("{}: must be an absolute path", dir.display()));
        }
        if std::fs::symlink_metadata(dir).is_err_and(|e| e.kind() == std::io::ErrorKind::NotFound) {
            use std::os::unix::fs::DirBuilderExt;
            std::fs::DirBuilder::new()
                .mode(0o700)
                .create(dir)
                .map_err(|e| format!("{}: cannot create it: {e}", dir.display()))?;
        }
        check_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        Ok(GridCache {
            file: dir.join(format!("grid-{root}.bin")),
        })
    }

    /// The cache file.
    pub fn path(&self) -> &Path {
        &self.file
    }

    /// The localizer for `config` from the cache file, if it holds valid parts for `key`.
    pub fn load(&self, config: &DaemonConfig, key: u64) -> Result<Localizer, Miss> {
        let bytes = self.read()?;
        let parts = decode(&bytes, key)?;
        Localizer::from_parts(config.map.clone(), config.localizer_config(), parts)
            .map_err(Miss::Refused)
    }

    /// The file's bytes, if it is a regular file of this user's, not too large to read.
    fn read(&self) -> Result<Vec<u8>, Miss> {
        let file = OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&self.file)
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => Miss::Absent,
                _ if e.raw_os_error() == Some(libc::ELOOP) => {
                    Miss::Untrusted("is a symlink".to_string())
                }
                _ => Miss::Unreadable(e),
            })?;
        // The opened file's own metadata: what is read is what was checked.
        let m = file.metadata().map_err(Miss::Unreadable)?;
        if !m.is_file() {
            return Err(Miss::Untrusted("is not a regular file".to_string()));
        }
        // SAFETY: geteuid has no preconditions.
        let me = unsafe { libc::geteuid() };
        if m.uid() != me {
            return Err(Miss::Untrusted(format!(
                "owned by uid {}, not by this process's user (uid {me})",
                m.uid()
            )));
        }
        if m.len() > MAX_FILE_BYTES as u64 {
            return Err(Miss::TooLarge {
                found: m.len(),
                max: MAX_FILE_BYTES,
            });
        }
        let mut bytes = Vec::with_capacity(m.len() as usize);
        // Bounded even if the file grows after the check.
        file.take(MAX_FILE_BYTES as u64 + 1)
            .read_to_end(&mut bytes)
            .map_err(Miss::Unreadable)?;
        if bytes.len() > MAX_FILE_BYTES {
            return Err(Miss::TooLarge {
                found: bytes.len() as u64,
                max: MAX_FILE_BYTES,
            });
        }
        Ok(bytes)
    }

    /// Writes `parts` for `key`, atomically: a temporary file beside the cache file, renamed
    /// over it once written, so a reader sees the old file or the new one, never a part. It is
    /// not flushed to disk (a large table would stall on a busy disk): a file that a power cut
    /// damages fails its checksum and is built again. Returns the bytes written.
    pub fn store(&self, parts: GridParts, key: u64) -> std::io::Result<usize> {
        let bytes = encode(parts, key).map_err(std::io::Error::other)?;
        let name = self.file.file_name().unwrap_or_default().to_string_lossy();
        let tmp = self.file.with_file_name(format!(".{name}.tmp"));
        // One daemon per root (the control server is its lock), so the name is this daemon's
        // alone; a leftover from a crash is overwritten.
        let mut f = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW)
            .open(&tmp)?;
        f.write_all(&bytes)?;
        drop(f);
        std::fs::rename(&tmp, &self.file)?;
        Ok(bytes.len())
    }
}

/// Whether `dir` may hold the cache: a real directory (not a symlink) owned by this process's
/// user, which neither its group nor other users may write to (mode 0700, 0750 or 0755; what
/// systemd's `CacheDirectory=` makes).
pub fn check_dir(dir: &Path) -> Result<(), String> {
    let m = std::fs::symlink_metadata(dir).map_err(|e| format!("cannot read it: {e}"))?;
    if m.file_type().is_symlink() {
        return Err("is a symlink: name the directory itself".into());
    }
    if !m.is_dir() {
        return Err("is not a directory".into());
    }
    let mode = m.mode() & 0o7777;
    let found = format!("owner uid {}, mode {mode:04o}", m.uid());
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if m.uid() != me {
        return Err(format!(
            "{found}: not owned by this process's user (uid {me}); a cache is trusted, so only \
             its user may write there"
        ));
    }
    if mode & 0o022 != 0 {
        return Err(format!(
            "{found}: other users may write to it; use mode 0700 or 0755 (CacheDirectoryMode=)"
        ));
    }
    Ok(())
}

/// The file's bytes for `parts` under `key`.
fn encode(parts: GridParts, key: u64) -> Result<Vec<u8>, bincode::error::EncodeError> {
    let body = bincode::serde::encode_to_vec(Body::from(parts), codec::<MAX_FILE_BYTES>())?;
    let header = Header {
        magic: MAGIC,
        format_version: FORMAT_VERSION,
        crate_version: env!("CARGO_PKG_VERSION").to_string(),
        key,
        body_bytes: body.len() as u64,
        body_crc32: crc32fast::hash(&body),
    };
    let mut out = bincode::serde::encode_to_vec(&header, codec::<MAX_HEADER_BYTES>())?;
    out.extend_from_slice(&body);
    Ok(out)
}

/// The parts in `bytes` if they are a cache file for `key` of this format and crate version,
/// whole and undamaged (core checks the parts themselves).
fn decode(bytes: &[u8], key: u64) -> Result<GridParts, Miss> {
    let head = &bytes[..bytes.len().min(MAX_HEADER_BYTES)];
    let (header, used): (Header, usize) =
        bincode::serde::decode_from_slice(head, codec::<MAX_HEADER_BYTES>())
            .map_err(|e| Miss::BadHeader(e.to_string()))?;
    if header.magic != MAGIC {
        return Err(Miss::BadHeader("wrong magic bytes".to_string()));
    }
    if header.format_version != FORMAT_VERSION {
        return Err(Miss::FormatVersion {
            found: header.format_version,
            expected: FORMAT_VERSION,
        });
    }
    if header.crate_version != env!("CARGO_PKG_VERSION") {
        return Err(Miss::CrateVersion {
            found: header.crate_version,
            expected: env!("CARGO_PKG_VERSION").to_string(),
        });
    }
    if header.key != key {
        return Err(Miss::Stale {
            found: header.key,
            expected: key,
        });
    }
    let body = &bytes[used..];
    if body.len() as u64 != header.body_bytes {
        return Err(Miss::Truncated {
            found: body.len(),
            expected: header.body_bytes,
        });
    }
    let crc = crc32fast::hash(body);
    if crc != header.body_crc32 {
        return Err(Miss::Checksum {
            found: crc,
            expected: header.body_crc32,
        });
    }
    let (decoded, n): (Body, usize) =
        bincode::serde::decode_from_slice(body, codec::<MAX_FILE_BYTES>())
            .map_err(|e| Miss::BadBody(e.to_string()))?;
    if n != body.len() {
        return Err(Miss::BadBody(format!(
            "{} bytes left after the parts",
            body.len() - n
        )));
    }
    Ok(decoded.into())
}

/// Where the daemon's localizer came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Origin {
    /// The cache file held valid parts.
    Cache,
    /// Built (no cache, or the cache missed).
    Built,
}

/// The daemon's localizer, where it came from, and the thread writing the cache when it was
/// built (the daemon serves meanwhile; joining it is for tests and tools).
#[derive(Debug)]
pub struct Loaded {
    pub localizer: Localizer,
    pub origin: Origin,
    pub writing: Option<std::thread::JoinHandle<()>>,
}

/// The daemon's localizer: from `cache` when it holds valid parts for this map and grid
/// configuration, else built (counting the work in `progress`) and, when `write`, stored in
/// the cache for the next start, on a thread of its own. Cache problems are logged and never
/// fatal; an error is a localizer that cannot be built at all (a configuration problem).
pub fn localizer(
    config: &DaemonConfig,
    cache: Option<&GridCache>,
    progress: &BuildProgress,
    write: bool,
) -> Result<Loaded, LocalizerBuildError> {
    let key = key(config);
    if let Some(c) = cache {
        let t0 = Instant::now();
        match c.load(config, key) {
            Ok(localizer) => {
                info!(
                    "grid from the cache {} in {:.0} ms",
                    c.path().display(),
                    t0.elapsed().as_secs_f64() * 1e3
                );
                return Ok(Loaded {
                    localizer,
                    origin: Origin::Cache,
                    writing: None,
                });
            }
            Err(Miss::Absent) => info!("no grid cache at {} yet: building", c.path().display()),
            Err(e) => warn!("grid cache {}: {e}; building again", c.path().display()),
        }
    }
    let t0 = Instant::now();
    let localizer =
        Localizer::new_with_progress(config.map.clone(), config.localizer_config(), progress)?;
    info!(
        "grid built in {:.0} ms ({} cell-wall records)",
        t0.elapsed().as_secs_f64() * 1e3,
        localizer.grid().wall_table().len()
    );
    let writing = match (cache, write) {
        (Some(c), true) => write_in_background(c.clone(), localizer.grid().parts(), key),
        _ => None,
    };
    Ok(Loaded {
        localizer,
        origin: Origin::Built,
        writing,
    })
}

/// Stores `parts` on a thread of its own (encoding and flushing a large table takes a fifth of
/// a second that serving need not wait for); logs the outcome.
fn write_in_background(
    cache: GridCache,
    parts: GridParts,
    key: u64,
) -> Option<std::thread::JoinHandle<()>> {
    let spawned = std::thread::Builder::new()
        .name("grid-cache-write".into())
        .spawn(move || {
            let t0 = Instant::now();
            match cache.store(parts, key) {
                Ok(n) => info!(
                    "grid cache written: {} ({:.1} MB) in {:.0} ms",
                    cache.path().display(),
                    n as f64 / 1e6,
                    t0.elapsed().as_secs_f64() * 1e3
                ),
                Err(e) => warn!(
                    "cannot write the grid cache {}: {e}",
                    cache.path().display()
                ),
            }
        });
    match spawned {
        Ok(h) => Some(h),
        Err(e) => {
            warn!("cannot start the grid cache writer: {e}");
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::geometry::{Point2, Pose2};
    use fuzzyloc_core::odometry::Displacement;
    use fuzzyloc_core::scan::Scan;
    use std::os::unix::fs::PermissionsExt;

    fn config_text(map: &str, extra: &str) -> String {
        format!("map = {map:?}\n{extra}\n[laser_mount]\nx_m = 0.0\ny_m = 0.0\nheading_deg = 0.0\n")
    }

    fn config(map: &str, extra: &str) -> DaemonConfig {
        DaemonConfig::from_toml_str(&config_text(map, extra), "t.toml", None).unwrap()
    }

    /// A private cache directory (mode 0700) in a scratch directory.
    fn cache_dir() -> (tempfile::TempDir, GridCache) {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("cache");
        let cache = GridCache::open(&dir, "r1").unwrap();
        let mode = std::fs::metadata(&dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700, "created private");
        (tmp, cache)
    }

    /// A ray-cast scan of `config`'s map from `pose` (361 beams over 180°, 8 m).
    fn scan(config: &DaemonConfig, pose: &Pose2, stamp_ns: u64) -> Scan {
        let inc = std::f64::consts::PI / 360.0;
        let origin = Point2::new(pose.x_m, pose.y_m);
        let ranges = (0..361)
            .map(|i| {
                let a = pose.heading_rad - std::f64::consts::FRAC_PI_2 + i as f64 * inc;
                config
                    .map
                    .cast_ray(origin, a, 8.0, false)
                    .map_or(f32::INFINITY, |r| r as f32)
            })
            .collect();
        Scan::from_ranges(stamp_ns, -std::f64::consts::FRAC_PI_2, inc, 8.0, ranges)
    }

    /// The estimates of `loc` over a short drive from `start` (10 cm and 2° per scan).
    fn drive(mut loc: Localizer, config: &DaemonConfig, start: Pose2) -> Vec<String> {
        let step = Displacement {
            dx_m: 0.1,
            dy_m: 0.0,
            dtheta_rad: 2f64.to_radians(),
        };
        let mut pose = start;
        let mut out = Vec::new();
        for k in 0..12u64 {
            if k > 0 {
                loc.handle_odometry(step).unwrap();
                pose = pose.compose(&Pose2::new(step.dx_m, step.dy_m, step.dtheta_rad));
            }
            loc.handle_scan(&scan(config, &pose, k * 200_000_000));
            // Debug of f64 prints the shortest exact form: equal text, equal bits.
            out.push(format!("{:?}", loc.estimate()));
        }
        out
    }

    fn built(config: &DaemonConfig) -> Localizer {
        Localizer::new(config.map.clone(), config.localizer_config()).unwrap()
    }

    fn same_through_the_cache(config: &DaemonConfig, start: Pose2) {
        let (_tmp, cache) = cache_dir();
        let p = BuildProgress::new();
        let first = localizer(config, Some(&cache), &p, true).unwrap();
        assert_eq!(first.origin, Origin::Built);
        assert_eq!(p.fraction(), 1.0);
        first.writing.expect("a writer").join().unwrap();
        let first = first.localizer;
        let mode = std::fs::metadata(cache.path())
            .unwrap()
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, 0o600);
        let second = localizer(config, Some(&cache), &BuildProgress::new(), true).unwrap();
        assert_eq!(second.origin, Origin::Cache);
        assert!(second.writing.is_none());
        let second = second.localizer;
        assert_eq!(second.grid().parts(), first.grid().parts());
        let a = drive(built(config), config, start);
        let b = drive(second, config, start);
        assert!(
            a == b,
            "the localizer from the cache behaves as one built from scratch"
        );
        assert_ne!(a.first(), a.last(), "the scans moved the belief");
    }

    #[test]
    fn a_localizer_from_the_cache_is_the_built_one_on_the_office() {
        same_through_the_cache(&config("office", ""), Pose2::new(1.2, 6.2, 0.0));
    }

    #[test]
    fn a_localizer_from_the_cache_is_the_built_one_on_a_larger_map() {
        // 30 × 30 m: a ring corridor around a block of rooms, with doors.
        let mut walls = vec![
            [0.0, 0.0, 30.0, 0.0],
            [30.0, 0.0, 30.0, 30.0],
            [30.0, 30.0, 0.0, 30.0],
            [0.0, 30.0, 0.0, 0.0],
        ];
        for k in 0..5 {
            let a = 3.0 + 4.8 * k as f64;
            walls.push([a, 3.0, a + 3.8, 3.0]);
            walls.push([a, 27.0, a + 3.8, 27.0]);
            walls.push([3.0, a, 3.0, a + 3.8]);
            walls.push([27.0, a, 27.0, a + 3.8]);
            walls.push([a, 3.0, a, 27.0 - 2.0 * k as f64]);
        }
        let text: Vec<String> = walls.iter().map(|w| format!("  {w:?},")).collect();
        let tmp = tempfile::tempdir().unwrap();
        let map = tmp.path().join("ring.toml");
        std::fs::write(
            &map,
            format!("name = \"ring\"\nwalls = [\n{}\n]\n", text.join("\n")),
        )
        .unwrap();
        let config = config(&map.display().to_string(), "");
        assert!(built(&config).grid().width() > 300);
        same_through_the_cache(&config, Pose2::new(1.5, 1.5, 0.0));
    }

    /// Writes the cache for `config`, lets `damage` change the file's bytes, and returns the
    /// miss it then gives.
    fn miss_after(config: &DaemonConfig, damage: impl FnOnce(&mut Vec<u8>)) -> Miss {
        let (_tmp, cache) = cache_dir();
        cache
            .store(built(config).grid().parts(), key(config))
            .unwrap();
        let mut bytes = std::fs::read(cache.path()).unwrap();
        damage(&mut bytes);
        std::fs::write(cache.path(), &bytes).unwrap();
        let miss = cache.load(config, key(config)).unwrap_err();
        // And the daemon's path builds again, and mends the file.
        let rebuilt = localizer(config, Some(&cache), &BuildProgress::new(), true).unwrap();
        assert_eq!(rebuilt.origin, Origin::Built, "{miss}");
        rebuilt.writing.expect("a writer").join().unwrap();
        assert!(
            cache.load(config, key(config)).is_ok(),
            "rewritten after {miss}"
        );
        miss
    }

    /// The header of a cache file and where the body starts.
    fn header_of(bytes: &[u8]) -> (Header, usize) {
        bincode::serde::decode_from_slice(bytes, codec::<MAX_HEADER_BYTES>()).unwrap()
    }

    fn with_header(bytes: &mut Vec<u8>, edit: impl FnOnce(&mut Header)) {
        let (mut h, used) = header_of(bytes);
        edit(&mut h);
        let mut out = bincode::serde::encode_to_vec(&h, codec::<MAX_HEADER_BYTES>()).unwrap();
        out.extend_from_slice(&bytes[used..]);
        *bytes = out;
    }

    #[test]
    fn stale_corrupt_truncated_or_foreign_caches_are_rebuilt() {
        let c = config("office", "");
        let m = miss_after(&c, |b| {
            let n = b.len();
            b[n - 100] ^= 0x10;
        });
        assert!(matches!(m, Miss::Checksum { .. }), "{m}");
        let m = miss_after(&c, |b| b.truncate(b.len() - 1000));
        assert!(matches!(m, Miss::Truncated { .. }), "{m}");
        let m = miss_after(&c, |b| b.truncate(10));
        assert!(matches!(m, Miss::BadHeader(_)), "{m}");
        let m = miss_after(&c, |b| b.clear());
        assert!(matches!(m, Miss::BadHeader(_)), "{m}");
        let m = miss_after(&c, |b| b.extend_from_slice(&[0; 7]));
        assert!(matches!(m, Miss::Truncated { .. }), "{m}");
        let m = miss_after(&c, |b| b[0] = b'X');
        assert!(m.to_string().contains("not a fuzzyloc grid cache"), "{m}");
        let m = miss_after(&c, |b| with_header(b, |h| h.format_version += 1));
        assert!(
            matches!(
                m,
                Miss::FormatVersion {
                    found: 2,
                    expected: 1
                }
            ),
            "{m}"
        );
        let m = miss_after(&c, |b| with_header(b, |h| h.crate_version = "0.0.9".into()));
        assert!(m.to_string().contains("written by fuzzylocd 0.0.9"), "{m}");
        // A body whose length in the header is absurd: refused by the length, not allocated.
        let m = miss_after(&c, |b| with_header(b, |h| h.body_bytes = u64::MAX));
        assert!(matches!(m, Miss::Truncated { .. }), "{m}");
        // Another map's or another grid configuration's cache is stale.
        let (_tmp, cache) = cache_dir();
        cache.store(built(&c).grid().parts(), key(&c)).unwrap();
        for other in [
            config("basement", ""),
            config("office", "[grid]\ncell_size_m = 0.2"),
        ] {
            assert_ne!(key(&other), key(&c));
            let m = cache.load(&other, key(&other)).unwrap_err();
            assert!(matches!(m, Miss::Stale { .. }), "{m}");
            assert!(
                m.to_string().contains("another map or grid configuration"),
                "{m}"
            );
        }
        // What does not shape the grid keeps the key (and the cache).
        let tuned = config(
            "office",
            "budget_ms = 9\n[grid]\nthreads = 1\nblur_decay_m = 4.0",
        );
        assert_eq!(key(&tuned), key(&c));
        assert!(cache.load(&tuned, key(&tuned)).is_ok());
    }

    #[test]
    fn parts_that_pass_the_checksum_are_still_checked_by_the_localizer() {
        let c = config("office", "");
        let mut parts = built(&c).grid().parts();
        parts.table.group_wall[0] = 9_999;
        let (_tmp, cache) = cache_dir();
        cache.store(parts, key(&c)).unwrap();
        let m = cache.load(&c, key(&c)).unwrap_err();
        assert!(matches!(m, Miss::Refused(_)), "{m}");
        assert!(m.to_string().contains("group_wall[0]"), "{m}");
        // Parts of the right shape for another map (the key is the caller's promise).
        let mut wrong = built(&config("basement", "")).grid().parts();
        wrong.field_cm.truncate(10);
        cache.store(wrong, key(&c)).unwrap();
        let m = cache.load(&c, key(&c)).unwrap_err();
        assert!(matches!(m, Miss::Refused(_)), "{m}");
    }

    #[test]
    fn oversized_symlinked_or_foreign_files_are_not_read() {
        let c = config("office", "");
        let (tmp, cache) = cache_dir();
        // Larger than any cache: refused by its size, before it is read (a sparse file).
        let f = std::fs::File::create(cache.path()).unwrap();
        f.set_len(MAX_FILE_BYTES as u64 + 1).unwrap();
        let m = cache.load(&c, key(&c)).unwrap_err();
        assert!(matches!(m, Miss::TooLarge { .. }), "{m}");
        std::fs::remove_file(cache.path()).unwrap();
        assert!(matches!(cache.load(&c, key(&c)), Err(Miss::Absent)));
        // A symlink to a good cache elsewhere is not followed.
        let (_tmp2, elsewhere) = cache_dir();
        elsewhere.store(built(&c).grid().parts(), key(&c)).unwrap();
        std::os::unix::fs::symlink(elsewhere.path(), cache.path()).unwrap();
        let m = cache.load(&c, key(&c)).unwrap_err();
        assert!(matches!(m, Miss::Untrusted(_)), "{m}");
        // Writing replaces the symlink itself (the rename), never its target.
        cache.store(built(&c).grid().parts(), key(&c)).unwrap();
        assert!(!std::fs::symlink_metadata(cache.path())
            .unwrap()
            .file_type()
            .is_symlink());
        assert!(cache.load(&c, key(&c)).is_ok());
        // A file of another user (only root can make one here).
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } == 0 {
            std::os::unix::fs::chown(cache.path(), Some(4242), None).unwrap();
            let m = cache.load(&c, key(&c)).unwrap_err();
            assert!(m.to_string().contains("owned by uid 4242"), "{m}");
        }
        drop(tmp);
    }

    #[test]
    fn the_directory_must_be_private_to_the_daemons_user() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("c");
        std::fs::create_dir(&dir).unwrap();
        for (mode, ok) in [
            (0o700, true),
            (0o750, true),
            (0o755, true),
            (0o777, false),
            (0o770, false),
            (0o702, false),
        ] {
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(mode)).unwrap();
            let r = GridCache::open(&dir, "r");
            assert_eq!(r.is_ok(), ok, "{mode:o}: {r:?}");
            if let Err(e) = r {
                assert!(e.contains("other users may write to it"), "{e}");
                assert!(e.starts_with(&dir.display().to_string()), "{e}");
            }
        }
        let link = tmp.path().join("link");
        std::os::unix::fs::symlink(&dir, &link).unwrap();
        let e = GridCache::open(&link, "r").unwrap_err();
        assert!(e.contains("is a symlink"), "{e}");
        let file = tmp.path().join("file");
        std::fs::write(&file, "").unwrap();
        assert!(GridCache::open(&file, "r")
            .unwrap_err()
            .contains("not a directory"));
        assert!(GridCache::open(Path::new("rel/dir"), "r")
            .unwrap_err()
            .contains("absolute"));
        let e = GridCache::open(&tmp.path().join("no/such/parent"), "r").unwrap_err();
        assert!(e.contains("cannot create it"), "{e}");
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } == 0 {
            std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).unwrap();
            std::os::unix::fs::chown(&dir, Some(4242), None).unwrap();
            let e = GridCache::open(&dir, "r").unwrap_err();
            assert!(e.contains("not owned by this process's user"), "{e}");
        }
    }
}
