//! CARMEN log files: a sans-IO reader and a writer.
//!
//! A CARMEN log is text, one message per line, space separated, each line ending with the
//! trailer `ipc_timestamp ipc_hostname logger_timestamp`. Recognised messages (CARMEN
//! `logger/writelog.c`, `readlog.c`):
//!
//! ```text
//! FLASER n r_1..r_n  x y theta  odom_x odom_y odom_theta              ipc_ts host logger_ts
//! RLASER (same as FLASER, rear laser: parsed, not used as a scan)
//! ODOM   x y theta tv rv accel                                         ipc_ts host logger_ts
//! PARAM  name value                                                    [ipc_ts] host logger_ts
//! RAWLASER<id>   type start fov res max_range accuracy remission_mode
//!                n r_1..r_n m rem_1..rem_m                             ipc_ts host logger_ts
//! ROBOTLASER<id> type start fov res max_range accuracy remission_mode
//!                n r_1..r_n m rem_1..rem_m laser_x laser_y laser_theta
//!                robot_x robot_y robot_theta tv rv fwd_safety side_safety turn_axis
//!                                                                      ipc_ts host logger_ts
//! ```
//!
//! Every other tag (NEFF, SYNC, TRUEPOS, ...) is skipped and counted; `#` lines are comments.
//! Parsing is strict: a recognised line with a missing, extra or non-numeric field is a
//! [`BadLine`] (line number + reason) and is skipped, never half-used.
//!
//! **Beam geometry.** RAWLASER/ROBOTLASER carry theirs. FLASER/RLASER follow CARMEN's
//! `carmen_laser_guess_fov` / `carmen_laser_guess_angle_increment`: beam `i` is at
//! `−π/2 + i·inc`, `inc = 1°` for 180/181 beams, `0.5°` for 360/361, `0.25°` for 400/401,
//! otherwise `fov/(n−1)` with the guessed FOV (180°); maximum range 80 m.
//!
//! **No return.** A beam is invalid when its range is `≤ 0`, `≥` the laser's maximum range, or
//! inside one of [`ReadConfig::no_return_bands_m`]: SICK units report "no echo" as saturated
//! values (81.83–81.91 m in the Intel and Freiburg logs, 51.05–51.11 m in the MIT logs,
//! 32.76 m in 16-bit mm mode) that are real numbers in the file, not NaN.
//!
//! **Ground truth and odometry.** The laser's robot pose is kept as the ground truth. A
//! SLAM-corrected log writes one corrected pose into both FLASER poses; that pose is the laser's
//! (FLASER's first pose), and the robot's is found through the mount. Odometry comes two ways:
//! as recorded (the ODOM lines, in file order), and *derived*: the ODOM-to-ODOM increments
//! chained, skipping the re-anchoring copy of the corrected pose that the corrected logs insert
//! right after each scan. On a raw log (no re-anchoring) the derived
//! odometry equals the recorded one.
//!
//! The parser itself does no I/O: [`parse_line`] takes text, [`CarmenLog::from_bytes`] takes
//! the file's bytes (gzip is recognised by its magic number). [`CarmenLog::read_file`] is the
//! thin I/O adapter the binaries use.

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};
use std::fmt::{self, Write as _};
use std::io::Read;
use std::path::Path;

use fuzzyloc_core::geometry::{wrap_angle, Pose2};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::scan::{LaserMount, Scan};
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// [`OdometryAgreement`]: a true increment this far backwards (metres) counts as reversing.
pub const BACKWARD_M: f64 = 0.02;

/// Derived odometry against the ground truth, increment by increment
/// ([`CarmenLog::derived_odometry_agreement`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OdometryAgreement {
    pub increments: usize,
    /// True path length over the increments, metres.
    pub path_m: f64,
    /// Increments whose true motion goes backwards by more than [`BACKWARD_M`], and how far.
    pub backward: usize,
    pub backward_m: f64,
    /// Of those, the ones the derived odometry reports as going forwards.
    pub backward_reported_forward: usize,
    /// |Δθ derived − Δθ true| per increment, degrees (quantiles: the one rule of every
    /// reported number, `fuzzyloc_score::stats::quantile_sorted`; 0 without increments).
    pub rotation_error_deg_median: f64,
    pub rotation_error_deg_p95: f64,
    /// |Δ(x, y) derived − Δ(x, y) true| per increment (robot frame), metres.
    pub translation_error_m_median: f64,
    pub translation_error_m_p95: f64,
}

/// CARMEN's assumed maximum range for FLASER/RLASER lines (`readlog.c`).
pub const FLASER_MAX_RANGE_M: f64 = 80.0;

/// Beam counts above this are refused as implausible (a corrupt count field would otherwise
/// swallow the rest of the line as ranges).
pub const MAX_READINGS: usize = 10_000;

/// Host name written by [`CarmenWriter`].
pub const WRITER_HOST: &str = "fuzzyloc";

/// Which laser message a record came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum LaserSource {
    /// `FLASER`: front laser, old format.
    Front,
    /// `RLASER`: rear laser, old format.
    Rear,
    /// `RAWLASER<id>`: laser without pose.
    Raw { id: u8 },
    /// `ROBOTLASER<id>`: laser with laser and robot pose.
    Robot { id: u8 },
}

impl LaserSource {
    /// The front laser is the one the localizer uses: FLASER, RAWLASER1, ROBOTLASER1.
    pub fn is_front(&self) -> bool {
        matches!(
            self,
            LaserSource::Front | LaserSource::Raw { id: 1 } | LaserSource::Robot { id: 1 }
        )
    }

    fn tag(&self) -> String {
        match self {
            LaserSource::Front => "FLASER".into(),
            LaserSource::Rear => "RLASER".into(),
            LaserSource::Raw { id } => format!("RAWLASER{id}"),
            LaserSource::Robot { id } => format!("ROBOTLASER{id}"),
        }
    }
}

/// A laser's geometry, as RAWLASER/ROBOTLASER state it or as CARMEN guesses it for FLASER.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserConfig {
    pub laser_type: i32,
    pub start_angle_rad: f64,
    pub fov_rad: f64,
    pub increment_rad: f64,
    pub max_range_m: f64,
    pub accuracy_m: f64,
    pub remission_mode: i32,
}

impl LaserConfig {
    /// CARMEN's guess for an old-format (FLASER/RLASER) line with `n` readings.
    pub fn guessed(n: usize) -> LaserConfig {
        let deg = PI / 180.0;
        let fov_rad = match n {
            181 | 361 => PI,
            180 => 179.0 * deg,
            360 => 179.5 * deg,
            401 => 100.0 * deg,
            // CARMEN writes `M_PI / 100.0 * 99.75` here, presumably meaning 99.75°; the
            // increment below (0.25°) is what fixes the beam angles either way.
            400 => 99.75 * deg,
            _ => PI,
        };
        let increment_rad = match n {
            180 | 181 => deg,
            360 | 361 => 0.5 * deg,
            400 | 401 => 0.25 * deg,
            _ if n > 1 => fov_rad / (n - 1) as f64,
            _ => deg,
        };
        LaserConfig {
            laser_type: 0,
            start_angle_rad: -FRAC_PI_2,
            fov_rad,
            increment_rad,
            max_range_m: FLASER_MAX_RANGE_M,
            accuracy_m: 0.01,
            remission_mode: 0,
        }
    }
}

/// The common line trailer.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Stamp {
    pub ipc_s: f64,
    pub host: String,
    pub logger_s: f64,
}

/// One laser message.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserRecord {
    pub source: LaserSource,
    pub config: LaserConfig,
    pub ranges_m: Vec<f32>,
    pub remissions: Vec<f32>,
    /// Laser pose in the world (FLASER first pose, ROBOTLASER laser pose).
    pub laser_pose: Option<Pose2>,
    /// Robot pose in the world (FLASER second pose, ROBOTLASER robot pose).
    pub robot_pose: Option<Pose2>,
    /// ROBOTLASER only (0 otherwise): translational and rotational velocity.
    pub tv_m_s: f64,
    pub rv_rad_s: f64,
    /// ROBOTLASER only: forward_safety_dist, side_safety_dist, turn_axis.
    pub safety: [f64; 3],
    pub stamp: Stamp,
}

/// One ODOM message: the robot's dead-reckoning pose and velocities.
#[derive(Debug, Clone, PartialEq)]
pub struct OdomRecord {
    pub pose: Pose2,
    pub tv_m_s: f64,
    pub rv_rad_s: f64,
    pub accel_m_s2: f64,
    pub stamp: Stamp,
}

/// One parsed line.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    Laser(LaserRecord),
    Odom(OdomRecord),
    Param {
        name: String,
        value: String,
        stamp: Stamp,
    },
}

/// What [`parse_line`] made of a line.
// Returned once per line and matched at once: boxing would only add an allocation per line.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Parsed {
    Record(Record),
    /// Blank line or `#` comment.
    Comment,
    /// A tag this reader does not use (NEFF, SYNC, TRUEPOS, ...).
    Unknown(String),
}

/// Why a recognised line was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineError {
    #[error("{tag}: missing field `{field}` (line too short)")]
    MissingField { tag: String, field: &'static str },
    #[error("{tag}: field `{field}` is not a number: {text:?}")]
    BadNumber {
        tag: String,
        field: &'static str,
        text: String,
    },
    #[error("{tag}: field `{field}` is not finite: {text:?}")]
    NotFinite {
        tag: String,
        field: &'static str,
        text: String,
    },
    #[error("{tag}: {count} readings is not plausible (expected 0..={max})", max = MAX_READINGS)]
    BadCount { tag: String, count: String },
    #[error("{tag}: range {index} is negative ({value} m)")]
    NegativeRange {
        tag: String,
        index: usize,
        value: f32,
    },
    #[error("{tag}: {n} unexpected field(s) after the trailer, starting with {first:?}")]
    TrailingFields {
        tag: String,
        n: usize,
        first: String,
    },
    #[error("{tag}: laser id {text:?} is not 1..=9")]
    BadLaserId { tag: String, text: String },
    #[error("the line is not valid UTF-8")]
    NotUtf8,
}

/// A refused line: its 1-based number and the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct BadLine {
    pub line_no: usize,
    pub error: LineError,
}

impl fmt::Display for BadLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "line {}: {}", self.line_no, self.error)
    }
}

/// A field cursor over one line's tokens.
struct Fields<'a> {
    tag: &'a str,
    toks: Vec<&'a str>,
    pos: usize,
    /// Index of the first trailer token (the trailer is parsed separately).
    end: usize,
}

impl<'a> Fields<'a> {
    fn err_missing(&self, field: &'static str) -> LineError {
        LineError::MissingField {
            tag: self.tag.to_string(),
            field,
        }
    }

    fn next_str(&mut self, field: &'static str) -> Result<&'a str, LineError> {
        if self.pos >= self.end {
            return Err(self.err_missing(field));
        }
        self.pos += 1;
        Ok(self.toks[self.pos - 1])
    }

    fn f64(&mut self, field: &'static str) -> Result<f64, LineError> {
        let t = self.next_str(field)?;
        parse_f64(self.tag, field, t)
    }

    fn f32(&mut self, field: &'static str) -> Result<f32, LineError> {
        let t = self.next_str(field)?;
        let v: f32 = t.parse().map_err(|_| LineError::BadNumber {
            tag: self.tag.to_string(),
            field,
            text: t.to_string(),
        })?;
        if !v.is_finite() {
            return Err(LineError::NotFinite {
                tag: self.tag.to_string(),
                field,
                text: t.into(),
            });
        }
        Ok(v)
    }

    fn i32(&mut self, field: &'static str) -> Result<i32, LineError> {
        let t = self.next_str(field)?;
        t.parse().map_err(|_| LineError::BadNumber {
            tag: self.tag.to_string(),
            field,
            text: t.to_string(),
        })
    }

    fn count(&mut self, field: &'static str) -> Result<usize, LineError> {
        let t = self.next_str(field)?;
        match t.parse::<usize>() {
            Ok(n) if n <= MAX_READINGS => Ok(n),
            _ => Err(LineError::BadCount {
                tag: self.tag.to_string(),
                count: t.to_string(),
            }),
        }
    }

    fn pose(
        &mut self,
        fx: &'static str,
        fy: &'static str,
        ft: &'static str,
    ) -> Result<Pose2, LineError> {
        Ok(Pose2::new(self.f64(fx)?, self.f64(fy)?, self.f64(ft)?))
    }

    fn ranges(&mut self, n: usize, field: &'static str) -> Result<Vec<f32>, LineError> {
        if self.end - self.pos < n {
            return Err(self.err_missing(field));
        }
        let mut out = Vec::with_capacity(n);
        for i in 0..n {
            let v = self.f32(field)?;
            if v < 0.0 && field == "range" {
                return Err(LineError::NegativeRange {
                    tag: self.tag.to_string(),
                    index: i,
                    value: v,
                });
            }
            out.push(v);
        }
        Ok(out)
    }

    /// All body fields must have been consumed.
    fn finish(&self) -> Result<(), LineError> {
        if self.pos < self.end {
            return Err(LineError::TrailingFields {
                tag: self.tag.to_string(),
                n: self.end - self.pos,
                first: self.toks[self.pos].to_string(),
            });
        }
        Ok(())
    }
}

fn parse_f64(tag: &str, field: &'static str, t: &str) -> Result<f64, LineError> {
    let v: f64 = t.parse().map_err(|_| LineError::BadNumber {
        tag: tag.to_string(),
        field,
        text: t.to_string(),
    })?;
    if !v.is_finite() {
        return Err(LineError::NotFinite {
            tag: tag.to_string(),
            field,
            text: t.to_string(),
        });
    }
    Ok(v)
}

/// Splits off the 3-token trailer `ipc_ts host logger_ts`. With `allow_short` (PARAM lines in
/// some logs, e.g. Intel's `PARAM name value nohost 0`) a 2-token `host logger_ts` trailer is
/// accepted when exactly `min_body` body tokens remain; `ipc_ts` then equals `logger_ts`.
fn split_trailer<'a>(
    tag: &'a str,
    toks: Vec<&'a str>,
    min_body: usize,
    allow_short: bool,
) -> Result<(Fields<'a>, Stamp), LineError> {
    let n = toks.len();
    let missing = |field| LineError::MissingField {
        tag: tag.to_string(),
        field,
    };
    if n < 2 {
        return Err(missing("ipc_timestamp"));
    }
    let logger_s = parse_f64(tag, "logger_timestamp", toks[n - 1])?;
    let host = toks[n - 2].to_string();
    let (ipc_s, end) = if allow_short && n - 2 == min_body {
        (logger_s, n - 2)
    } else {
        if n < 3 {
            return Err(missing("ipc_timestamp"));
        }
        (parse_f64(tag, "ipc_timestamp", toks[n - 3])?, n - 3)
    };
    Ok((
        Fields {
            tag,
            toks,
            pos: 0,
            end,
        },
        Stamp {
            ipc_s,
            host,
            logger_s,
        },
    ))
}

/// Parses one line (without its newline). Pure function: no state, no I/O.
pub fn parse_line(line: &str) -> Result<Parsed, LineError> {
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return Ok(Parsed::Comment);
    }
    let mut it = line.split_ascii_whitespace();
    let tag = it.next().unwrap_or_default();
    let toks: Vec<&str> = it.collect();
    let laser_id = |prefix: &str| -> Result<u8, LineError> {
        let rest = &tag[prefix.len()..];
        match rest.parse::<u8>() {
            Ok(id @ 1..=9) if rest.len() == 1 => Ok(id),
            _ => Err(LineError::BadLaserId {
                tag: tag.to_string(),
                text: rest.to_string(),
            }),
        }
    };
    match tag {
        "FLASER" | "RLASER" => {
            let source = if tag == "FLASER" {
                LaserSource::Front
            } else {
                LaserSource::Rear
            };
            let (mut f, stamp) = split_trailer(tag, toks, 0, false)?;
            let n = f.count("num_readings")?;
            let ranges_m = f.ranges(n, "range")?;
            let laser_pose = f.pose("x", "y", "theta")?;
            let robot_pose = f.pose("odom_x", "odom_y", "odom_theta")?;
            f.finish()?;
            Ok(Parsed::Record(Record::Laser(LaserRecord {
                source,
                config: LaserConfig::guessed(n),
                ranges_m,
                remissions: Vec::new(),
                laser_pose: Some(laser_pose),
                robot_pose: Some(robot_pose),
                tv_m_s: 0.0,
                rv_rad_s: 0.0,
                safety: [0.0; 3],
                stamp,
            })))
        }
        t if t.starts_with("RAWLASER") || t.starts_with("ROBOTLASER") => {
            let robot = t.starts_with("ROBOTLASER");
            let id = laser_id(if robot { "ROBOTLASER" } else { "RAWLASER" })?;
            let (mut f, stamp) = split_trailer(tag, toks, 0, false)?;
            let config = LaserConfig {
                laser_type: f.i32("laser_type")?,
                start_angle_rad: f.f64("start_angle")?,
                fov_rad: f.f64("fov")?,
                increment_rad: f.f64("angular_resolution")?,
                max_range_m: f.f64("maximum_range")?,
                accuracy_m: f.f64("accuracy")?,
                remission_mode: f.i32("remission_mode")?,
            };
            let n = f.count("num_readings")?;
            let ranges_m = f.ranges(n, "range")?;
            let m = f.count("num_remissions")?;
            let remissions = f.ranges(m, "remission")?;
            let mut rec = LaserRecord {
                source: if robot {
                    LaserSource::Robot { id }
                } else {
                    LaserSource::Raw { id }
                },
                config,
                ranges_m,
                remissions,
                laser_pose: None,
                robot_pose: None,
                tv_m_s: 0.0,
                rv_rad_s: 0.0,
                safety: [0.0; 3],
                stamp,
            };
            if robot {
                rec.laser_pose = Some(f.pose("laser_x", "laser_y", "laser_theta")?);
                rec.robot_pose = Some(f.pose("robot_x", "robot_y", "robot_theta")?);
                rec.tv_m_s = f.f64("tv")?;
                rec.rv_rad_s = f.f64("rv")?;
                rec.safety = [
                    f.f64("forward_safety_dist")?,
                    f.f64("side_safety_dist")?,
                    f.f64("turn_axis")?,
                ];
            }
            f.finish()?;
            Ok(Parsed::Record(Record::Laser(rec)))
        }
        "ODOM" => {
            let (mut f, stamp) = split_trailer(tag, toks, 6, false)?;
            let pose = f.pose("x", "y", "theta")?;
            let rec = OdomRecord {
                pose,
                tv_m_s: f.f64("tv")?,
                rv_rad_s: f.f64("rv")?,
                accel_m_s2: f.f64("accel")?,
                stamp,
            };
            f.finish()?;
            Ok(Parsed::Record(Record::Odom(rec)))
        }
        "PARAM" => {
            let (mut f, stamp) = split_trailer(tag, toks, 2, true)?;
            let name = f.next_str("param_name")?.to_string();
            if f.pos >= f.end {
                return Err(f.err_missing("param_value"));
            }
            let value = f.toks[f.pos..f.end].join(" ");
            Ok(Parsed::Record(Record::Param { name, value, stamp }))
        }
        other => Ok(Parsed::Unknown(other.to_string())),
    }
}

/// Options of [`CarmenLog::from_bytes`].
#[derive(Debug, Clone, PartialEq)]
pub struct ReadConfig {
    /// Closed range intervals (metres) that mean "no return" whatever the laser's maximum.
    /// Default: `[50.0, 52.0]` (MIT/Radish 51.x m saturation) and `[32.76, 32.768]` (16-bit mm
    /// saturation). Ranges `≥ max_range_m` are always no-return.
    pub no_return_bands_m: Vec<(f32, f32)>,
    /// Tolerance for recognising the re-anchoring ODOM copy of a scan pose.
    pub reanchor_tolerance: f64,
}

impl Default for ReadConfig {
    fn default() -> Self {
        Self {
            no_return_bands_m: vec![(50.0, 52.0), (32.76, 32.768)],
            reanchor_tolerance: 1e-6,
        }
    }
}

impl ReadConfig {
    /// Whether a range reading is a real echo for a laser of maximum range `max_range_m`.
    pub fn is_return(&self, range_m: f32, max_range_m: f64) -> bool {
        range_m.is_finite()
            && range_m > 0.0
            && (range_m as f64) < max_range_m
            && !self
                .no_return_bands_m
                .iter()
                .any(|&(lo, hi)| range_m >= lo && range_m <= hi)
    }
}

/// One front-laser scan of the log, ready for the localizer.
#[derive(Debug, Clone, PartialEq)]
pub struct LogScan {
    /// 1-based line number in the file.
    pub line_no: usize,
    /// The sweep; `valid` marks real echoes (see the module docs); `stamp_ns` is the ipc
    /// timestamp made strictly increasing (some logs are not monotonic).
    pub scan: Scan,
    /// Time in the log, seconds (ipc timestamp as written).
    pub time_s: f64,
    /// Ground truth: the robot pose written with the scan (in a corrected log, the corrected
    /// laser pose moved to the robot's origin through the mount).
    pub truth: Option<Pose2>,
    /// Laser pose written with the scan, if any.
    pub laser_pose: Option<Pose2>,
    /// Derived odometry pose at this scan (see the module docs).
    pub derived_odometry: Pose2,
    /// Index into [`CarmenLog::odometry`] of the last ODOM before this scan, if any.
    pub last_odom: Option<usize>,
    pub n_no_return: u32,
}

/// A log's messages in file order, for replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    Scan(usize),
    Odom(usize),
}

/// A whole log, parsed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CarmenLog {
    pub scans: Vec<LogScan>,
    /// ODOM lines as recorded, in file order (re-anchoring copies included).
    pub odometry: Vec<OdomRecord>,
    /// `true` for ODOM lines recognised as re-anchoring copies of the preceding scan's pose.
    pub odometry_reanchor: Vec<bool>,
    pub params: Vec<(String, String)>,
    pub events: Vec<Event>,
    /// Laser mounting pose on the robot: from ROBOTLASER1 (laser pose relative to robot pose)
    /// when present, else PARAM `robot_frontlaser_offset` / `_side_offset` / `_angular_offset`,
    /// else identity.
    pub laser_mount: LaserMount,
    pub bad_lines: Vec<BadLine>,
    /// Lines of tags this reader skips (and lasers other than the front one), by tag.
    pub skipped: BTreeMap<String, usize>,
    pub n_lines: usize,
}

/// Why a log file could not be read at all (bad lines are not this: see [`CarmenLog::bad_lines`]).
/// The message carries the I/O error; it is not also given as the `source()`, so that an error
/// chain (`{:#}`) does not print it twice.
#[derive(Debug, thiserror::Error)]
pub enum LogReadError {
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("{path}: gzip stream is corrupt: {error}")]
    Gzip { path: String, error: std::io::Error },
}

/// Whether `bytes` start with the gzip magic number.
pub fn is_gzip(bytes: &[u8]) -> bool {
    bytes.len() >= 2 && bytes[0] == 0x1f && bytes[1] == 0x8b
}

impl CarmenLog {
    /// Reads a plain or gzip-compressed log file.
    pub fn read_file(path: &Path, config: &ReadConfig) -> Result<CarmenLog, LogReadError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|error| LogReadError::Io {
            path: name.clone(),
            error,
        })?;
        Self::from_bytes(&bytes, &name, config)
    }

    /// Parses a log from its file content (gzip or plain). `source` names it in errors.
    pub fn from_bytes(
        bytes: &[u8],
        source: &str,
        config: &ReadConfig,
    ) -> Result<CarmenLog, LogReadError> {
        if is_gzip(bytes) {
            let mut text = Vec::with_capacity(bytes.len() * 5);
            flate2::read::MultiGzDecoder::new(bytes)
                .read_to_end(&mut text)
                .map_err(|e| LogReadError::Gzip {
                    path: source.to_string(),
                    error: e,
                })?;
            Ok(Self::from_text_bytes(&text, config))
        } else {
            Ok(Self::from_text_bytes(bytes, config))
        }
    }

    /// Parses uncompressed log text, line by line; lines that are not UTF-8 are bad lines.
    pub fn from_text_bytes(text: &[u8], config: &ReadConfig) -> CarmenLog {
        let mut b = LogBuilder::new(config.clone());
        for (i, raw) in text.split(|&c| c == b'\n').enumerate() {
            let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
            match std::str::from_utf8(raw) {
                Ok(s) => b.push_line(i + 1, s),
                Err(_) => b.log.bad_lines.push(BadLine {
                    line_no: i + 1,
                    error: LineError::NotUtf8,
                }),
            }
            b.log.n_lines = i + 1;
        }
        if text.ends_with(b"\n") {
            b.log.n_lines -= 1;
        }
        b.finish()
    }

    /// How the derived odometry agrees with the ground truth over consecutive pairs of
    /// `scans` (indices into [`CarmenLog::scans`], each with a truth): the numbers that say
    /// what a log's odometry can support (docs/real-data.md).
    pub fn derived_odometry_agreement(&self, scans: &[usize]) -> OdometryAgreement {
        let mut a = OdometryAgreement::default();
        let (mut rot, mut trans) = (Vec::new(), Vec::new());
        for w in scans.windows(2) {
            let Some(t) = self.true_displacement(w[0], w[1]) else {
                continue;
            };
            let d = self.derived_displacement(w[0], w[1]);
            a.increments += 1;
            a.path_m += t.translation_m();
            if t.dx_m < -BACKWARD_M {
                a.backward += 1;
                a.backward_m += -t.dx_m;
                if d.dx_m > 0.0 {
                    a.backward_reported_forward += 1;
                }
            }
            rot.push(wrap_angle(d.dtheta_rad - t.dtheta_rad).abs().to_degrees());
            trans.push((d.dx_m - t.dx_m).hypot(d.dy_m - t.dy_m));
        }
        use fuzzyloc_score::stats::{quantile_sorted, sorted_finite};
        let (rot, trans) = (sorted_finite(&rot), sorted_finite(&trans));
        let q = |v: &[f64], p: f64| quantile_sorted(v, p).unwrap_or(0.0);
        a.rotation_error_deg_median = q(&rot, 0.5);
        a.rotation_error_deg_p95 = q(&rot, 0.95);
        a.translation_error_m_median = q(&trans, 0.5);
        a.translation_error_m_p95 = q(&trans, 0.95);
        a
    }

    /// Derived-odometry displacement from scan `a` to scan `b` (robot frame at `a`).
    pub fn derived_displacement(&self, a: usize, b: usize) -> Displacement {
        Displacement::between(
            &self.scans[a].derived_odometry,
            &self.scans[b].derived_odometry,
        )
    }

    /// True displacement from scan `a` to scan `b`, if both have a ground truth.
    pub fn true_displacement(&self, a: usize, b: usize) -> Option<Displacement> {
        Some(Displacement::between(
            &self.scans[a].truth?,
            &self.scans[b].truth?,
        ))
    }

    /// Value of a PARAM, the last one written wins.
    pub fn param(&self, name: &str) -> Option<&str> {
        self.params
            .iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// Path length of the ground truth, metres.
    pub fn truth_path_length_m(&self) -> f64 {
        let t: Vec<Pose2> = self.scans.iter().filter_map(|s| s.truth).collect();
        t.windows(2)
            .map(|w| (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m))
            .sum()
    }
}

/// Incremental assembly of a [`CarmenLog`] from lines (also usable for streaming input).
#[derive(Debug)]
pub struct LogBuilder {
    config: ReadConfig,
    log: CarmenLog,
    last_raw_odom: Option<Pose2>,
    chain: Pose2,
    /// Robot pose of the last scan, while no ODOM has followed it yet.
    pending_anchor: Option<Pose2>,
    last_stamp_ns: Option<u64>,
    mount_from_robotlaser: bool,
}

impl LogBuilder {
    pub fn new(config: ReadConfig) -> Self {
        Self {
            config,
            log: CarmenLog::default(),
            last_raw_odom: None,
            chain: Pose2::IDENTITY,
            pending_anchor: None,
            last_stamp_ns: None,
            mount_from_robotlaser: false,
        }
    }

    /// Feeds one line (1-based `line_no`).
    pub fn push_line(&mut self, line_no: usize, line: &str) {
        match parse_line(line) {
            Ok(Parsed::Comment) => {}
            Ok(Parsed::Unknown(tag)) => *self.log.skipped.entry(tag).or_default() += 1,
            Ok(Parsed::Record(r)) => self.push_record(line_no, r),
            Err(error) => self.log.bad_lines.push(BadLine { line_no, error }),
        }
    }

    /// Feeds one parsed record.
    pub fn push_record(&mut self, line_no: usize, record: Record) {
        match record {
            Record::Param { name, value, .. } => self.log.params.push((name, value)),
            Record::Odom(o) => self.push_odom(o),
            Record::Laser(l) if l.source.is_front() => self.push_scan(line_no, l),
            Record::Laser(l) => *self.log.skipped.entry(l.source.tag()).or_default() += 1,
        }
    }

    fn push_odom(&mut self, o: OdomRecord) {
        let tol = self.config.reanchor_tolerance;
        let reanchor = match self.pending_anchor.take() {
            Some(a) => {
                (a.x_m - o.pose.x_m).abs() <= tol
                    && (a.y_m - o.pose.y_m).abs() <= tol
                    && wrap_angle(a.heading_rad - o.pose.heading_rad).abs() <= tol
            }
            None => false,
        };
        match self.last_raw_odom {
            Some(prev) if !reanchor => self.chain = self.chain.compose(&prev.between(&o.pose)),
            // The first ODOM starts the chain where the recorded odometry starts.
            None if !reanchor => self.chain = o.pose,
            _ => {}
        }
        if self.last_raw_odom.is_none() && reanchor {
            self.chain = o.pose;
        }
        self.last_raw_odom = Some(o.pose);
        self.log.events.push(Event::Odom(self.log.odometry.len()));
        self.log.odometry.push(o);
        self.log.odometry_reanchor.push(reanchor);
    }

    fn push_scan(&mut self, line_no: usize, l: LaserRecord) {
        let max_range_m = l.config.max_range_m;
        let valid: Vec<bool> = l
            .ranges_m
            .iter()
            .map(|&r| self.config.is_return(r, max_range_m))
            .collect();
        let n_no_return = valid.iter().filter(|v| !**v).count() as u32;
        // Stamps must increase for the localizer; the Intel log's are not monotonic.
        let t_ns = if l.stamp.ipc_s > 0.0 {
            (l.stamp.ipc_s * 1e9).round() as u64
        } else {
            0
        };
        let stamp_ns = match self.last_stamp_ns {
            Some(prev) if t_ns <= prev => prev + 1,
            _ => t_ns,
        };
        self.last_stamp_ns = Some(stamp_ns);
        if let (LaserSource::Robot { id: 1 }, Some(lp), Some(rp)) =
            (l.source, l.laser_pose, l.robot_pose)
        {
            if !self.mount_from_robotlaser {
                self.log.laser_mount = rp.between(&lp);
                self.mount_from_robotlaser = true;
            }
        }
        let scan = Scan {
            stamp_ns,
            start_angle_rad: l.config.start_angle_rad,
            increment_rad: l.config.increment_rad,
            max_range_m,
            ranges_m: l.ranges_m,
            valid,
        };
        self.pending_anchor = l.robot_pose;
        self.log.events.push(Event::Scan(self.log.scans.len()));
        self.log.scans.push(LogScan {
            line_no,
            scan,
            time_s: l.stamp.ipc_s,
            truth: l.robot_pose,
            laser_pose: l.laser_pose,
            derived_odometry: self.chain,
            last_odom: self.log.odometry.len().checked_sub(1),
            n_no_return,
        });
    }

    /// The assembled log.
    pub fn finish(mut self) -> CarmenLog {
        if !self.mount_from_robotlaser {
            let num = |name: &str| {
                self.log
                    .param(name)
                    .and_then(|v| v.parse::<f64>().ok())
                    .unwrap_or(0.0)
            };
            self.log.laser_mount = Pose2::new(
                num("robot_frontlaser_offset"),
                num("robot_frontlaser_side_offset"),
                num("robot_frontlaser_angular_offset"),
            );
            self.robot_pose_from_one_pose();
        }
        self.log
    }

    /// A SLAM-corrected log writes its one corrected pose into both FLASER poses. FLASER's
    /// first pose is the laser's (CARMEN's format), so that pose is the laser's and the robot's
    /// follows through the mount: taking it as the robot's shifts every scan's points by the
    /// mount, and the map built from them blurs (docs/decisions.md, "Ground truth of a corrected
    /// log"). Two different poses are the robot's and the laser's as written.
    fn robot_pose_from_one_pose(&mut self) {
        if self.log.laser_mount == Pose2::IDENTITY {
            return;
        }
        let to_robot = self.log.laser_mount.inverse();
        for s in &mut self.log.scans {
            if let (Some(laser), Some(robot)) = (s.laser_pose, s.truth) {
                if laser == robot {
                    s.truth = Some(laser.compose(&to_robot));
                }
            }
        }
    }
}

/// Writes CARMEN log lines (what the simulator exports and the tests read back).
/// Numbers are written with Rust's shortest round-trip formatting, so reading back is exact.
#[derive(Debug, Clone, Default)]
pub struct CarmenWriter {
    out: String,
}

impl CarmenWriter {
    /// A writer whose output starts with the usual header comment.
    pub fn new() -> Self {
        let mut w = Self { out: String::new() };
        w.out.push_str("# CARMEN log written by fuzzyloc\n");
        w.out
            .push_str("# message formats defined: PARAM ODOM FLASER ROBOTLASER1 RAWLASER1\n");
        w
    }

    fn trailer(&mut self, t_s: f64) {
        let _ = writeln!(self.out, " {t_s} {WRITER_HOST} {t_s}");
    }

    fn pose(&mut self, p: &Pose2) {
        let _ = write!(self.out, " {} {} {}", p.x_m, p.y_m, p.heading_rad);
    }

    fn floats(&mut self, v: &[f32]) {
        let _ = write!(self.out, " {}", v.len());
        for r in v {
            let _ = write!(self.out, " {r}");
        }
    }

    /// `PARAM name value`.
    pub fn param(&mut self, name: &str, value: &str, t_s: f64) -> &mut Self {
        let _ = write!(self.out, "PARAM {name} {value}");
        self.trailer(t_s);
        self
    }

    /// `ODOM x y theta tv rv accel`.
    pub fn odom(&mut self, pose: &Pose2, tv_m_s: f64, rv_rad_s: f64, t_s: f64) -> &mut Self {
        self.out.push_str("ODOM");
        self.pose(pose);
        let _ = write!(self.out, " {tv_m_s} {rv_rad_s} 0");
        self.trailer(t_s);
        self
    }

    /// `FLASER n ranges laser_pose robot_pose`. The beam geometry is CARMEN's guess from `n`
    /// (use 180/181/360/361 beams over −90°..90°), the no-return value is what the caller writes.
    pub fn flaser(
        &mut self,
        ranges_m: &[f32],
        laser_pose: &Pose2,
        robot_pose: &Pose2,
        t_s: f64,
    ) -> &mut Self {
        self.out.push_str("FLASER");
        self.floats(ranges_m);
        self.pose(laser_pose);
        self.pose(robot_pose);
        self.trailer(t_s);
        self
    }

    fn config(&mut self, c: &LaserConfig) {
        let _ = write!(
            self.out,
            " {} {} {} {} {} {} {}",
            c.laser_type,
            c.start_angle_rad,
            c.fov_rad,
            c.increment_rad,
            c.max_range_m,
            c.accuracy_m,
            c.remission_mode
        );
    }

    /// `RAWLASER1` with an explicit geometry and no remissions.
    pub fn raw_laser(&mut self, config: &LaserConfig, ranges_m: &[f32], t_s: f64) -> &mut Self {
        self.out.push_str("RAWLASER1");
        self.config(config);
        self.floats(ranges_m);
        self.out.push_str(" 0");
        self.trailer(t_s);
        self
    }

    /// `ROBOTLASER1` with an explicit geometry, no remissions and zero safety fields;
    /// `(tv_m_s, rv_rad_s)` are the robot's velocities.
    pub fn robot_laser(
        &mut self,
        config: &LaserConfig,
        ranges_m: &[f32],
        laser_pose: &Pose2,
        robot_pose: &Pose2,
        (tv_m_s, rv_rad_s): (f64, f64),
        t_s: f64,
    ) -> &mut Self {
        self.out.push_str("ROBOTLASER1");
        self.config(config);
        self.floats(ranges_m);
        self.out.push_str(" 0");
        self.pose(laser_pose);
        self.pose(robot_pose);
        let _ = write!(self.out, " {tv_m_s} {rv_rad_s} 0 0 0");
        self.trailer(t_s);
        self
    }

    /// A raw line (comments, other tags), newline added.
    pub fn raw_line(&mut self, line: &str) -> &mut Self {
        self.out.push_str(line);
        self.out.push('\n');
        self
    }

    pub fn as_str(&self) -> &str {
        &self.out
    }

    /// Forgets the text written so far (a streaming writer reuses one buffer per chunk).
    pub fn clear(&mut self) {
        self.out.clear();
    }

    pub fn into_string(self) -> String {
        self.out
    }

    /// The log gzip-compressed (what the shared logs look like).
    pub fn to_gzip(&self) -> Vec<u8> {
        use std::io::Write as _;
        let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        // Writing into a Vec cannot fail.
        enc.write_all(self.out.as_bytes()).expect("in-memory gzip");
        enc.finish().expect("in-memory gzip")
    }
}

/// A declared, seeded skid-steer-like odometry noise model: true
/// increments with a systematic rotation scale error, and Gaussian noise of
/// `σ_θ = k_rot·|Δθ| + k_rot_per_m·|Δd|`, `σ_d = k_trans·|Δd|` along the motion and
/// `σ_lat = k_lat·|Δd|` sideways (tracks skid).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkidSteerNoise {
    /// Reported rotation = true rotation × this (a skid-steer's effective track width is not
    /// its geometric one).
    pub rotation_scale: f64,
    pub k_rot: f64,
    pub k_rot_per_m_rad: f64,
    pub k_trans: f64,
    pub k_lat: f64,
}

impl Default for SkidSteerNoise {
    fn default() -> Self {
        Self {
            rotation_scale: 1.07,
            k_rot: 0.1,
            k_rot_per_m_rad: 1f64.to_radians(),
            k_trans: 0.05,
            k_lat: 0.02,
        }
    }
}

/// Synthetic odometry: [`SkidSteerNoise`] applied to true increments, deterministic per seed.
#[derive(Debug, Clone)]
pub struct SyntheticOdometry {
    pub noise: SkidSteerNoise,
    rng: ChaCha8Rng,
}

impl SyntheticOdometry {
    pub fn new(noise: SkidSteerNoise, seed: u64) -> Self {
        Self {
            noise,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    fn gauss(&mut self) -> f64 {
        // Box–Muller: two uniforms in (0, 1].
        let u1: f64 = 1.0 - self.rng.gen::<f64>();
        let u2: f64 = self.rng.gen::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos()
    }

    /// The noisy version of the true displacement `d`.
    pub fn corrupt(&mut self, d: &Displacement) -> Displacement {
        let dist = d.translation_m();
        let n = self.noise;
        let sigma_th = n.k_rot * d.dtheta_rad.abs() + n.k_rot_per_m_rad * dist;
        let (g_th, g_d, g_lat) = (self.gauss(), self.gauss(), self.gauss());
        let dtheta_rad = d.dtheta_rad * n.rotation_scale + sigma_th * g_th;
        let scale = 1.0 + n.k_trans * g_d;
        let lat = n.k_lat * dist * g_lat;
        // Sideways slip is perpendicular to the motion direction.
        let (ux, uy) = if dist > 1e-12 {
            (d.dx_m / dist, d.dy_m / dist)
        } else {
            (1.0, 0.0)
        };
        Displacement {
            dx_m: d.dx_m * scale - uy * lat,
            dy_m: d.dy_m * scale + ux * lat,
            dtheta_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flaser_geometry_follows_carmen() {
        let c = LaserConfig::guessed(180);
        assert!((c.increment_rad - 1f64.to_radians()).abs() < 1e-15);
        assert!((c.fov_rad - 179f64.to_radians()).abs() < 1e-12);
        let c = LaserConfig::guessed(361);
        assert!((c.increment_rad - 0.5f64.to_radians()).abs() < 1e-15);
        assert!((c.start_angle_rad + FRAC_PI_2).abs() < 1e-15);
        let c = LaserConfig::guessed(100);
        assert!((c.increment_rad - PI / 99.0).abs() < 1e-15);
    }

    #[test]
    fn short_param_trailer() {
        let p = parse_line("PARAM robot_frontlaser_offset 0.0 nohost 0").unwrap();
        let Parsed::Record(Record::Param { name, value, stamp }) = p else {
            panic!("{p:?}")
        };
        assert_eq!(
            (name.as_str(), value.as_str(), stamp.host.as_str()),
            ("robot_frontlaser_offset", "0.0", "nohost")
        );
        let p = parse_line("PARAM robot_allow_rear_motion off 1071078718.46 merci 1071078718.47")
            .unwrap();
        let Parsed::Record(Record::Param { value, stamp, .. }) = p else {
            panic!("{p:?}")
        };
        assert_eq!(value, "off");
        assert!((stamp.ipc_s - 1071078718.46).abs() < 1e-6);
    }
}
