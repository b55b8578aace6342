//! `fuzzyloc-hw run`: device threads (one per serial port, each with its own reconnect loop)
//! feed the main thread, which owns the iceoryx2 node (its ports are single-threaded) and
//! publishes scans, odometry and the 1 Hz status.
//!
//! `HwStatus::last_error_code` values:
//! 0 none · 1 laser port cannot be opened · 2 laser link lost · 3 laser initialisation step
//! failed · 4 laser silent while streaming · 5 odometry port cannot be opened · 6 odometry link
//! lost · 7 odometry reply timeout or bad reply · 8 odometry bridge misconfigured (e.g. firmware
//! without USE_BASE) · 9 publish failed · 10 implausible odometry jump dropped.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use anyhow::Context;
use fuzzyloc_codecs::arduino::{ArduinoConfig, ArduinoSource};
use fuzzyloc_codecs::odometry::{OdometryEvent, OdometrySample, OdometrySource};
use fuzzyloc_codecs::rflex::{RflexConfig, RflexSource};
use fuzzyloc_codecs::sick::protocol::{Baud, MeasuringMode, Units, Variant};
use fuzzyloc_codecs::sick::session::{LmsScan, Session, SessionConfig, SessionEvent};
use fuzzyloc_exit::{num, UsageResultExt};
use fuzzyloc_hw::driver::{LmsDriver, OdometryDriver};
use fuzzyloc_hw::publish::{OdometryKind, OdometryPublisher, ScanPublisher, StatusPublisher};
use fuzzyloc_hw::serial::{Backoff, SerialLink, SerialOptions};
use fuzzyloc_shm::iceoryx2::prelude::SignalHandlingMode;
use fuzzyloc_shm::services::{self, Root};
use fuzzyloc_shm::{now_ns, HwStatus, HW_DEVICE_LASER, HW_DEVICE_ODOMETRY};
use serde::{Deserialize, Serialize};
use tracing::{debug, error, info, warn};

/// Laser section of the TOML config.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LaserToml {
    pub enabled: bool,
    pub port: PathBuf,
    /// Rates to probe, in order.
    pub bauds: Vec<u32>,
    /// Rate to run at.
    pub baud: u32,
    pub angle_deg: u16,
    pub resolution_deg: f64,
    /// "mm" or "cm".
    pub units: String,
    /// Config block D (0 = 8 m / 80 m with field flags).
    pub measuring_mode: u8,
    /// Wait this long for the power-on telegram (LMS switched on with the port).
    pub power_up_wait_s: f64,
    pub allow_config_write: bool,
    pub inter_byte_delay_us: u32,
    /// Laser pose on the robot (`[laser.mount]`). Scans are published in the laser frame; the
    /// daemon applies the mount from its own config (logged here to cross-check).
    pub mount: MountToml,
}

/// `[laser.mount]`: the laser's pose on the robot, like the daemon's `[laser_mount]`.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct MountToml {
    /// Metres forward of the robot's origin.
    pub x_m: f64,
    /// Metres to the left.
    pub y_m: f64,
    /// Degrees counter-clockwise from the robot's forward axis.
    pub heading_deg: f64,
}

impl Default for LaserToml {
    fn default() -> Self {
        Self {
            enabled: true,
            port: PathBuf::from("/dev/ttyUSB0"),
            bauds: vec![9600, 38400, 500_000, 19200],
            baud: 38400,
            angle_deg: 180,
            resolution_deg: 0.5,
            units: "mm".into(),
            measuring_mode: 0,
            power_up_wait_s: 0.0,
            allow_config_write: true,
            inter_byte_delay_us: 0,
            mount: MountToml::default(),
        }
    }
}

/// Odometry section of the TOML config.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryToml {
    /// "arduino", "rflex" or "none".
    pub kind: String,
    pub port: PathBuf,
    /// 0 = the bridge's default (57600 arduino, 115200 rflex).
    pub baud: u32,
    /// 0 = the kind's default (4000 arduino, 90810 rflex ATRV-Jr).
    pub ticks_per_m: f64,
    /// rFLEX rotation ticks per degree (0 = ATRV-Jr 37000 per radian, 645.77 per degree).
    pub ticks_per_deg: f64,
    pub track_width_m: f64,
    pub poll_hz: f64,
    pub timeout_ms: u64,
}

impl Default for OdometryToml {
    fn default() -> Self {
        Self {
            kind: "none".into(),
            port: PathBuf::from("/dev/ttyACM0"),
            baud: 0,
            ticks_per_m: 0.0,
            ticks_per_deg: 0.0,
            track_width_m: 0.5,
            poll_hz: 10.0,
            timeout_ms: 100,
        }
    }
}

/// The whole `fuzzyloc-hw run` configuration file.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct HwToml {
    /// Service root: samples go to fuzzyloc/<root>/...
    pub root: Option<String>,
    pub laser: LaserToml,
    pub odometry: OdometryToml,
}

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Flags override the config file. Print the effective configuration with \
    --print-config (TOML) and use it as a starting point for --config."
)]
pub struct RunArgs {
    /// TOML configuration file ([laser], [odometry] sections; see --print-config).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// Service root (fuzzyloc/<root>/scan ...).
    #[arg(long, env = "FUZZYLOC_ROOT")]
    pub root: Option<String>,
    /// Laser serial port, e.g. /dev/ttyUSB0 or /dev/serial/by-id/...
    #[arg(long)]
    pub laser_port: Option<PathBuf>,
    /// Rates to probe for the LMS, comma-separated (it powers up at 9600).
    #[arg(long, value_delimiter = ',')]
    pub laser_bauds: Option<Vec<u32>>,
    /// Rate to switch the LMS to: 9600, 19200, 38400 (default) or 500000 (RS-422 only).
    #[arg(long)]
    pub laser_baud: Option<u32>,
    /// Scan variant ANGLE/RESOLUTION in degrees: 180/1, 180/0.5 (default), 100/1, 100/0.5,
    /// 100/0.25.
    #[arg(long)]
    pub variant: Option<String>,
    /// Range units: mm (default; 8 m range, 1 mm) or cm (80 m range, 1 cm). Written to the LMS
    /// EEPROM only if it differs.
    #[arg(long)]
    pub units: Option<String>,
    /// Laser mount on the robot: X_M,Y_M,HEADING_DEG (metres, metres, degrees).
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 1..=3,
        allow_negative_numbers = true,
        value_name = "X_M,Y_M,HEADING_DEG"
    )]
    pub mount: Option<Vec<f64>>,
    /// Listen this many seconds for the LMS power-on telegram before probing.
    #[arg(long)]
    pub power_up_wait_s: Option<f64>,
    /// Do not run the laser.
    #[arg(long)]
    pub no_laser: bool,
    /// Odometry bridge: arduino (ros_arduino_bridge), rflex (iRobot ATRV) or none.
    #[arg(long)]
    pub odometry: Option<String>,
    /// Odometry bridge serial port, e.g. /dev/ttyACM0 (Arduino) or /dev/ttyS0 (rFLEX).
    #[arg(long)]
    pub odometry_port: Option<PathBuf>,
    /// Odometry bridge rate (default 57600 for arduino, 115200 for rflex).
    #[arg(long)]
    pub odometry_baud: Option<u32>,
    /// Encoder ticks per metre of wheel travel (arduino, default 4000) or of translation
    /// (rflex, default ATRV-Jr 90810).
    #[arg(long)]
    pub ticks_per_m: Option<f64>,
    /// rFLEX rotation ticks per degree (default ATRV-Jr: 37000 per radian, 645.77 per degree).
    #[arg(long)]
    pub ticks_per_deg: Option<f64>,
    /// Renamed to --ticks-per-deg: refused naming it.
    #[arg(long, hide = true, allow_negative_numbers = true)]
    pub ticks_per_rad: Option<f64>,
    /// Effective track width for wheel odometry (paper eq. 1–3), metres (default 0.5).
    #[arg(long)]
    pub track_width: Option<f64>,
    /// ros_arduino_bridge `e` poll rate, Hz (default 10).
    #[arg(long)]
    pub poll_hz: Option<f64>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Print the 1 Hz status as JSON lines on stdout.
    #[arg(long)]
    pub json: bool,
    /// Stop after this many seconds (tests, benches).
    #[arg(long)]
    pub duration_s: Option<f64>,
}

fn parse_variant(s: &str) -> anyhow::Result<(u16, f64)> {
    let (a, r) = s
        .split_once('/')
        .with_context(|| format!("variant {s:?}: expected ANGLE/RESOLUTION, e.g. 180/0.5"))?;
    let a: u16 = a
        .trim()
        .parse()
        .with_context(|| format!("variant {s:?}: bad angle"))?;
    let r: f64 = r
        .trim()
        .parse()
        .with_context(|| format!("variant {s:?}: bad resolution"))?;
    Ok((a, r))
}

/// Keys in radians, refused naming the degrees key that replaced them.
const RENAMED_KEYS: [(&str, &str, &str); 2] = [
    (
        "laser.mount.heading_rad",
        "laser.mount.heading_deg",
        "degrees",
    ),
    (
        "odometry.ticks_per_rad",
        "odometry.ticks_per_deg",
        "rotation ticks per degree",
    ),
];

/// Parses a config file's text (`source` names it in errors). Keys in radians are refused
/// naming their degrees key, and the mount array `[x_m, y_m, heading_rad]` naming its table.
pub fn parse_config_text(text: &str, source: &Path) -> anyhow::Result<HwToml> {
    let invalid = || format!("invalid config {}", source.display());
    let table: toml::Table = text.parse().with_context(invalid)?;
    let get = |dotted: &str| {
        let mut v: Option<&toml::Value> = None;
        for (i, k) in dotted.split('.').enumerate() {
            v = if i == 0 {
                table.get(k)
            } else {
                v.and_then(|t| t.as_table()).and_then(|t| t.get(k))
            };
        }
        v
    };
    if get("laser.mount").is_some_and(toml::Value::is_array) {
        anyhow::bail!(
            "{}: key `laser.mount` = [x_m, y_m, heading_rad] was renamed to the table \
             [laser.mount] with x_m, y_m and heading_deg (degrees)",
            source.display()
        );
    }
    for (old, new, unit) in RENAMED_KEYS {
        if get(old).is_some() {
            anyhow::bail!(
                "{}: key `{old}` was renamed to `{new}` ({unit})",
                source.display()
            );
        }
    }
    toml::from_str(text).with_context(invalid)
}

/// Loads the file (if any) and applies the flags.
pub fn effective_config(a: &RunArgs) -> anyhow::Result<HwToml> {
    anyhow::ensure!(
        a.ticks_per_rad.is_none(),
        "--ticks-per-rad was renamed to --ticks-per-deg (rotation ticks per degree)"
    );
    let mut c = match &a.config {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read config {}", p.display()))?;
            parse_config_text(&text, p)?
        }
        None => HwToml::default(),
    };
    if a.root.is_some() {
        c.root = a.root.clone();
    }
    let l = &mut c.laser;
    if let Some(v) = &a.laser_port {
        l.port = v.clone();
    }
    if let Some(v) = &a.laser_bauds {
        l.bauds = v.clone();
    }
    if let Some(v) = a.laser_baud {
        l.baud = v;
    }
    if let Some(v) = &a.variant {
        (l.angle_deg, l.resolution_deg) = parse_variant(v)?;
    }
    if let Some(v) = &a.units {
        l.units = v.clone();
    }
    if let Some(v) = &a.mount {
        anyhow::ensure!(
            v.len() == 3,
            "--mount needs X_M,Y_M,HEADING_DEG (three numbers), got {}",
            v.len()
        );
        l.mount = MountToml {
            x_m: v[0],
            y_m: v[1],
            heading_deg: v[2],
        };
    }
    if let Some(v) = a.power_up_wait_s {
        l.power_up_wait_s = v;
    }
    if a.no_laser {
        l.enabled = false;
    }
    let o = &mut c.odometry;
    if let Some(v) = &a.odometry {
        o.kind = v.clone();
    }
    if let Some(v) = &a.odometry_port {
        o.port = v.clone();
    }
    if let Some(v) = a.odometry_baud {
        o.baud = v;
    }
    if let Some(v) = a.ticks_per_m {
        o.ticks_per_m = v;
    }
    if let Some(v) = a.ticks_per_deg {
        o.ticks_per_deg = v;
    }
    if let Some(v) = a.track_width {
        o.track_width_m = v;
    }
    if let Some(v) = a.poll_hz {
        o.poll_hz = v;
    }
    Ok(c)
}

/// Range checks of the values no later stage checks; each message names the
/// config key and its flag. Limits: a mount within 10 m of the robot centre and its heading
/// within ±360°, a track width in
/// (0, 10] m, a poll rate in (0, 1000] Hz, a reply timeout in (0, 60 000] ms, a power-up wait
/// in [0, 600] s, tick scales finite and >= 0 (0 = the bridge's default).
pub fn validate(c: &HwToml) -> anyhow::Result<()> {
    let l = &c.laser;
    let m = &l.mount;
    for (i, (key, v, limit, unit)) in [
        ("x_m", m.x_m, 10.0, " m"),
        ("y_m", m.y_m, 10.0, " m"),
        ("heading_deg", m.heading_deg, 360.0, "°"),
    ]
    .into_iter()
    .enumerate()
    {
        anyhow::ensure!(
            v.is_finite() && v.abs() <= limit,
            "laser.mount.{key} (--mount element {}) must be a finite number within ±{limit}{unit}, got {}",
            i + 1,
            num(v)
        );
    }
    anyhow::ensure!(
        l.power_up_wait_s.is_finite() && (0.0..=600.0).contains(&l.power_up_wait_s),
        "laser.power_up_wait_s (--power-up-wait-s) must be in [0, 600] s, got {}",
        num(l.power_up_wait_s)
    );
    if c.odometry.kind == "none" {
        return Ok(());
    }
    let o = &c.odometry;
    anyhow::ensure!(
        o.track_width_m.is_finite() && o.track_width_m > 0.0 && o.track_width_m <= 10.0,
        "odometry.track_width_m (--track-width) must be in (0, 10] m, got {}",
        num(o.track_width_m)
    );
    anyhow::ensure!(
        o.poll_hz.is_finite() && o.poll_hz > 0.0 && o.poll_hz <= 1000.0,
        "odometry.poll_hz (--poll-hz) must be in (0, 1000] Hz, got {}",
        num(o.poll_hz)
    );
    anyhow::ensure!(
        o.timeout_ms > 0 && o.timeout_ms <= 60_000,
        "odometry.timeout_ms must be in (0, 60000] ms, got {}",
        o.timeout_ms
    );
    for (key, v) in [
        ("odometry.ticks_per_m (--ticks-per-m)", o.ticks_per_m),
        ("odometry.ticks_per_deg (--ticks-per-deg)", o.ticks_per_deg),
    ] {
        anyhow::ensure!(
            v.is_finite() && (0.0..=1e9).contains(&v),
            "{key} must be in [0, 1e9] (0 = the bridge's default), got {}",
            num(v)
        );
    }
    Ok(())
}

/// Validates the laser section into a session configuration.
pub fn session_config(l: &LaserToml) -> anyhow::Result<SessionConfig> {
    let baud = |b: u32| {
        Baud::from_bits_per_s(b).with_context(|| {
            format!("laser baud {b} is not an LMS rate (9600, 19200, 38400, 500000)")
        })
    };
    let variant = Variant {
        angle_deg: l.angle_deg,
        resolution_cdeg: (l.resolution_deg * 100.0).round() as u16,
    };
    anyhow::ensure!(
        variant.is_supported(),
        "variant {}/{} is not supported: use 180/1, 180/0.5, 100/1, 100/0.5 or 100/0.25",
        l.angle_deg,
        l.resolution_deg
    );
    let units = match l.units.as_str() {
        "mm" => Units::Millimetres,
        "cm" => Units::Centimetres,
        u => anyhow::bail!("laser units {u:?}: use \"mm\" or \"cm\""),
    };
    anyhow::ensure!(
        MeasuringMode(l.measuring_mode).range_bits().is_some(),
        "measuring mode {:#04x} has no ranges (use 0x00-0x06 or 0x0F)",
        l.measuring_mode
    );
    anyhow::ensure!(
        !l.bauds.is_empty(),
        "laser bauds: list at least one rate to probe"
    );
    Ok(SessionConfig {
        bauds: l
            .bauds
            .iter()
            .map(|b| baud(*b))
            .collect::<anyhow::Result<_>>()?,
        target_baud: baud(l.baud)?,
        variant,
        units,
        measuring_mode: MeasuringMode(l.measuring_mode),
        power_up_wait_ms: (l.power_up_wait_s.max(0.0) * 1000.0) as u64,
        allow_config_write: l.allow_config_write,
        ..SessionConfig::default()
    })
}

/// Counters shared between a device thread and the main thread.
#[derive(Debug, Default)]
struct DeviceStats {
    telegrams: AtomicU64,
    crc_errors: AtomicU64,
    resyncs: AtomicU64,
    naks: AtomicU64,
    reconnects: AtomicU64,
    dropped: AtomicU64,
    /// Scans missing from the stream (gaps in the scan timing; SessionCounters::scans_missed).
    missed: AtomicU64,
    /// Streaming. Stored with `Release` after the messages and counts of what the device
    /// delivered before, so that a reader that loads it (`Acquire`) and then empties the channel
    /// has them all ([`Publishing::status`]).
    connected: AtomicBool,
    last_error: AtomicU32,
}

enum Msg {
    Scan(LmsScan),
    Odometry(OdometrySample),
}

fn sleep_unless_stopped(stop: &AtomicBool, d: Duration) {
    let end = std::time::Instant::now() + d;
    while !stop.load(Ordering::Relaxed) && std::time::Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20).min(d));
    }
}

fn laser_thread(
    port: PathBuf,
    opts: SerialOptions,
    cfg: SessionConfig,
    tx: SyncSender<Msg>,
    back: Receiver<LmsScan>,
    stats: Arc<DeviceStats>,
    stop: Arc<AtomicBool>,
) {
    let mut session = Some(Session::new(cfg));
    let mut backoff = Backoff::default();
    let mut first = true;
    while !stop.load(Ordering::Relaxed) {
        let link = match SerialLink::open(&port, opts.clone()) {
            Ok(l) => l,
            Err(e) => {
                stats.last_error.store(1, Ordering::Relaxed);
                let d = backoff.next_delay();
                if backoff.attempts <= 1 || backoff.attempts % 10 == 0 {
                    error!(target: "laser", "{e} (retrying in {d:?})");
                }
                sleep_unless_stopped(&stop, d);
                continue;
            }
        };
        if !first {
            stats.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        info!(target: "laser", "opened {}", port.display());
        let mut drv = LmsDriver::new(session.take().expect("session"), link, now_ns);
        let result = loop {
            if stop.load(Ordering::Relaxed) {
                if let Err(e) = drv.stop() {
                    warn!(target: "laser", "could not leave continuous mode: {e}");
                }
                break Ok(());
            }
            while let Ok(s) = back.try_recv() {
                drv.session_mut().recycle(s);
            }
            let r = drv.poll(
                Duration::from_millis(50),
                &mut |s| match tx.try_send(Msg::Scan(s)) {
                    Ok(()) => None,
                    Err(mpsc::TrySendError::Full(Msg::Scan(s))) => {
                        stats.dropped.fetch_add(1, Ordering::Relaxed);
                        Some(s)
                    }
                    Err(_) => None,
                },
                &mut |e| log_laser_event(e, &stats),
            );
            let c = drv.session().counters();
            stats.telegrams.store(c.telegrams, Ordering::Relaxed);
            stats.crc_errors.store(c.crc_errors, Ordering::Relaxed);
            stats.resyncs.store(c.resyncs, Ordering::Relaxed);
            stats.naks.store(c.naks, Ordering::Relaxed);
            stats.missed.store(c.scans_missed, Ordering::Relaxed);
            if let Err(e) = r {
                break Err(e);
            }
        };
        stats.connected.store(false, Ordering::Release);
        let (s, _link) = drv.into_parts();
        session = Some(s);
        match result {
            Ok(()) => break,
            Err(e) => {
                stats.last_error.store(2, Ordering::Relaxed);
                error!(target: "laser", "{e}");
                backoff.reset();
                sleep_unless_stopped(&stop, backoff.next_delay());
            }
        }
    }
}

fn log_laser_event(e: &SessionEvent, stats: &DeviceStats) {
    match e {
        SessionEvent::Streaming { .. } => {
            stats.connected.store(true, Ordering::Release);
            info!(target: "laser", "{e:?}");
        }
        SessionEvent::Silence { .. } => {
            stats.connected.store(false, Ordering::Release);
            stats.last_error.store(4, Ordering::Relaxed);
            warn!(target: "laser", "{e:?}: re-initialising");
        }
        SessionEvent::StepFailed { .. } => {
            stats.last_error.store(3, Ordering::Relaxed);
            warn!(target: "laser", "{e:?}");
        }
        SessionEvent::NoAnswer { .. }
        | SessionEvent::Retry { .. }
        | SessionEvent::Nak
        | SessionEvent::BadTelegram { .. }
        | SessionEvent::LmsError { .. } => warn!(target: "laser", "{e:?}"),
        _ => info!(target: "laser", "{e:?}"),
    }
}

fn make_source(
    o: &OdometryToml,
) -> anyhow::Result<(Box<dyn OdometrySource + Send>, OdometryKind, u32)> {
    Ok(match o.kind.as_str() {
        "arduino" => {
            let cfg = ArduinoConfig {
                ticks_per_m: if o.ticks_per_m > 0.0 {
                    o.ticks_per_m
                } else {
                    4000.0
                },
                poll_hz: o.poll_hz,
                reply_timeout_ms: o.timeout_ms,
                ..ArduinoConfig::default()
            };
            let baud = if o.baud > 0 { o.baud } else { 57600 };
            (
                Box::new(ArduinoSource::new(cfg)),
                OdometryKind::Wheels,
                baud,
            )
        }
        "rflex" => {
            let d = RflexConfig::default();
            let cfg = RflexConfig {
                ticks_per_m: if o.ticks_per_m > 0.0 {
                    o.ticks_per_m
                } else {
                    d.ticks_per_m
                },
                // Per degree as written, per radian in the bridge.
                ticks_per_rad: if o.ticks_per_deg > 0.0 {
                    o.ticks_per_deg.to_degrees()
                } else {
                    d.ticks_per_rad
                },
                ..d
            };
            let baud = if o.baud > 0 { o.baud } else { 115_200 };
            (Box::new(RflexSource::new(cfg)), OdometryKind::Rflex, baud)
        }
        k => anyhow::bail!("odometry kind {k:?}: use arduino, rflex or none"),
    })
}

fn odometry_thread(
    port: PathBuf,
    baud: u32,
    source: Box<dyn OdometrySource + Send>,
    tx: SyncSender<Msg>,
    stats: Arc<DeviceStats>,
    stop: Arc<AtomicBool>,
) {
    let mut source = Some(source);
    let mut backoff = Backoff::default();
    let mut first = true;
    let opts = SerialOptions {
        baud,
        ..Default::default()
    };
    while !stop.load(Ordering::Relaxed) {
        let link = match SerialLink::open(&port, opts.clone()) {
            Ok(l) => l,
            Err(e) => {
                stats.last_error.store(5, Ordering::Relaxed);
                let d = backoff.next_delay();
                if backoff.attempts <= 1 || backoff.attempts % 10 == 0 {
                    error!(target: "odometry", "{e} (retrying in {d:?})");
                }
                sleep_unless_stopped(&stop, d);
                continue;
            }
        };
        if !first {
            stats.reconnects.fetch_add(1, Ordering::Relaxed);
        }
        first = false;
        info!(target: "odometry", "opened {} at {baud} baud", port.display());
        let mut drv = OdometryDriver::new(source.take().expect("source"), link, now_ns);
        let result = loop {
            if stop.load(Ordering::Relaxed) {
                let _ = drv.stop();
                break Ok(());
            }
            let r = drv.poll(
                Duration::from_millis(50),
                &mut |s| {
                    stats.connected.store(true, Ordering::Release);
                    if tx.try_send(Msg::Odometry(s)).is_err() {
                        stats.dropped.fetch_add(1, Ordering::Relaxed);
                    }
                },
                &mut |e| match e {
                    OdometryEvent::Connected { .. } => info!(target: "odometry", "{e:?}"),
                    OdometryEvent::Misconfigured { detail } => {
                        stats.last_error.store(8, Ordering::Relaxed);
                        error!(target: "odometry", "{detail}");
                    }
                    OdometryEvent::ImplausibleJump { detail } => {
                        stats.last_error.store(10, Ordering::Relaxed);
                        warn!(target: "odometry", "{detail}");
                    }
                    OdometryEvent::Timeout { .. } | OdometryEvent::BadReply { .. } => {
                        stats.last_error.store(7, Ordering::Relaxed);
                        stats.connected.store(false, Ordering::Release);
                        debug!(target: "odometry", "{e:?}");
                    }
                },
            );
            let c = drv.source().counters();
            stats
                .telegrams
                .store(c.samples + c.bad_replies, Ordering::Relaxed);
            stats.crc_errors.store(c.bad_replies, Ordering::Relaxed);
            if let Err(e) = r {
                break Err(e);
            }
        };
        stats.connected.store(false, Ordering::Release);
        let (mut s, _link) = drv.into_parts();
        s.start(now_ns()); // fresh baseline after a reconnect: no jump across the gap
        source = Some(s);
        match result {
            Ok(()) => break,
            Err(e) => {
                stats.last_error.store(6, Ordering::Relaxed);
                error!(target: "odometry", "{e}");
                backoff.reset();
                sleep_unless_stopped(&stop, backoff.next_delay());
            }
        }
    }
}

/// An odometry source with its kind and baud rate.
type OdometryDevice = (Box<dyn OdometrySource + Send>, OdometryKind, u32);

/// The devices the config enables: the laser's session and the odometry source. Refuses a
/// config that enables neither.
fn enabled_devices(
    cfg: &HwToml,
) -> anyhow::Result<(Option<SessionConfig>, Option<OdometryDevice>)> {
    let session_cfg = if cfg.laser.enabled {
        Some(session_config(&cfg.laser).usage()?)
    } else {
        None
    };
    let odo = if cfg.odometry.kind == "none" {
        None
    } else {
        Some(make_source(&cfg.odometry).usage()?)
    };
    if session_cfg.is_none() && odo.is_none() {
        fuzzyloc_exit::usage_bail!(
            "nothing to run: the laser is disabled and odometry kind is none"
        );
    }
    Ok((session_cfg, odo))
}

/// A flag raised by SIGINT/SIGTERM.
fn stop_on_signal() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Relaxed))
        .context("cannot install the SIGINT/SIGTERM handler")?;
    Ok(stop)
}

/// Starts the laser's device thread; it returns the published scans' buffers through `back`.
fn spawn_laser(
    l: &LaserToml,
    sc: SessionConfig,
    tx: SyncSender<Msg>,
    back: Receiver<LmsScan>,
    stats: Arc<DeviceStats>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<()>> {
    info!(
        "laser {} probing {:?} → {} baud, {}°/{}°, {}, mount {:?}",
        l.port.display(),
        l.bauds,
        l.baud,
        l.angle_deg,
        l.resolution_deg,
        l.units,
        l.mount
    );
    let (port, opts) = (
        l.port.clone(),
        SerialOptions {
            baud: l.bauds[0],
            inter_byte_delay_us: l.inter_byte_delay_us,
            ..Default::default()
        },
    );
    std::thread::Builder::new()
        .name("laser".into())
        .spawn(move || laser_thread(port, opts, sc, tx, back, stats, stop))
}

/// Starts the odometry's device thread.
fn spawn_odometry(
    o: &OdometryToml,
    source: Box<dyn OdometrySource + Send>,
    baud: u32,
    tx: SyncSender<Msg>,
    stats: Arc<DeviceStats>,
    stop: Arc<AtomicBool>,
) -> std::io::Result<JoinHandle<()>> {
    let port = o.port.clone();
    info!("odometry {} ({}) at {baud} baud", port.display(), o.kind);
    std::thread::Builder::new()
        .name("odometry".into())
        .spawn(move || odometry_thread(port, baud, source, tx, stats, stop))
}

/// The main thread's publishers and what they have published.
struct Publishing {
    scan_pub: ScanPublisher,
    odo_pub: Option<OdometryPublisher>,
    status_pub: StatusPublisher,
    /// Hands each published scan back to the laser thread.
    back_tx: mpsc::Sender<LmsScan>,
    scans: u64,
    odos: u64,
    publish_errors: u64,
    /// 9 once a publish has failed, else 0 (`HwStatus::last_error_code`).
    last_pub_err: u32,
}

impl Publishing {
    /// Publishes one message of a device thread.
    fn publish(&mut self, msg: Msg) {
        match msg {
            Msg::Scan(s) => {
                match self.scan_pub.publish(
                    s.stamp_ns,
                    s.start_angle_rad,
                    s.increment_rad,
                    s.max_range_m as f64,
                    &s.ranges_m,
                ) {
                    Ok(_) => self.scans += 1,
                    Err(e) => {
                        self.publish_errors += 1;
                        self.last_pub_err = 9;
                        warn!("scan not published: {e}");
                    }
                }
                let _ = self.back_tx.send(s);
            }
            Msg::Odometry(s) => {
                if let Some(p) = self.odo_pub.as_mut() {
                    match p.publish_sample(&s) {
                        Ok(_) => self.odos += 1,
                        Err(e) => {
                            self.publish_errors += 1;
                            self.last_pub_err = 9;
                            warn!("odometry not published: {e}");
                        }
                    }
                }
            }
        }
    }

    /// The status after `uptime_ns`: the devices' counters summed, the main thread's counts,
    /// and the first error code among publishing, odometry and laser. Which devices stream is
    /// read first, and then every message still in `rx` is published: so a status that shows a
    /// device's link down accounts for everything that link delivered (published, or counted
    /// as dropped), whatever the scheduling of the threads. (The bench relies on it to count
    /// every scan of a run.)
    fn status(
        &mut self,
        uptime_ns: u64,
        rx: &Receiver<Msg>,
        laser: &DeviceStats,
        odo: &DeviceStats,
    ) -> HwStatus {
        let mut devices = 0;
        if laser.connected.load(Ordering::Acquire) {
            devices |= HW_DEVICE_LASER;
        }
        if odo.connected.load(Ordering::Acquire) {
            devices |= HW_DEVICE_ODOMETRY;
        }
        while let Ok(msg) = rx.try_recv() {
            self.publish(msg);
        }
        let sum = |f: fn(&DeviceStats) -> &AtomicU64| {
            f(laser).load(Ordering::Relaxed) + f(odo).load(Ordering::Relaxed)
        };
        let last_error_code = [
            self.last_pub_err,
            odo.last_error.load(Ordering::Relaxed),
            laser.last_error.load(Ordering::Relaxed),
        ]
        .into_iter()
        .find(|c| *c != 0)
        .unwrap_or(0);
        HwStatus {
            uptime_ns,
            telegrams: sum(|s| &s.telegrams),
            crc_errors: sum(|s| &s.crc_errors),
            resyncs: sum(|s| &s.resyncs),
            naks: sum(|s| &s.naks),
            reconnects: sum(|s| &s.reconnects),
            // Lost in hw: queue full, publish failed, or missing from the stream.
            dropped: sum(|s| &s.dropped) + sum(|s| &s.missed) + self.publish_errors,
            scans_published: self.scans,
            odometry_published: self.odos,
            last_error_code,
            devices,
            ..HwStatus::default()
        }
    }

    /// Publishes the status `st` at `now`, and prints it as a JSON line with `json`.
    fn publish_status(&mut self, now: u64, st: HwStatus, json: bool) {
        if let Err(e) = self.status_pub.publish(now, st) {
            warn!("status not published: {e}");
        }
        if json {
            println!(
                "{}",
                serde_json::json!({
                    "uptime_s": st.uptime_ns as f64 * 1e-9, "telegrams": st.telegrams,
                    "crc_errors": st.crc_errors, "resyncs": st.resyncs, "naks": st.naks,
                    "reconnects": st.reconnects, "dropped": st.dropped,
                    "scans_published": st.scans_published,
                    "odometry_published": st.odometry_published,
                    "last_error_code": st.last_error_code, "devices": st.devices,
                })
            );
        }
    }
}

pub fn run(a: &RunArgs) -> anyhow::Result<()> {
    let cfg = effective_config(a).usage()?;
    validate(&cfg).usage()?;
    if a.print_config {
        print!("{}", toml::to_string(&cfg)?);
        return Ok(());
    }
    crate::init_logging();
    let root = Root::new(cfg.root.as_deref().unwrap_or("default"))
        .context("root")
        .usage()?;
    let (session_cfg, odo) = enabled_devices(&cfg)?;

    let stop = stop_on_signal()?;
    // We handle signals ourselves (ctrlc), so iceoryx2 must not.
    let node = services::create_node_with("fuzzyloc-hw", SignalHandlingMode::Disabled)?;
    let scan_pub = ScanPublisher::new(&node, &root)?;
    let status_pub = StatusPublisher::new(&node, &root)?;
    let (tx, rx) = mpsc::sync_channel::<Msg>(64);
    let laser_stats = Arc::new(DeviceStats::default());
    let odo_stats = Arc::new(DeviceStats::default());
    let mut threads = Vec::new();
    let (back_tx, back_rx) = mpsc::channel::<LmsScan>();
    if let Some(sc) = session_cfg {
        let (tx, st, stop) = (tx.clone(), laser_stats.clone(), stop.clone());
        threads.push(spawn_laser(&cfg.laser, sc, tx, back_rx, st, stop)?);
    }
    let mut odo_pub = None;
    if let Some((source, kind, baud)) = odo {
        odo_pub = Some(OdometryPublisher::new(
            &node,
            &root,
            kind,
            cfg.odometry.track_width_m,
        )?);
        let (tx, st, stop) = (tx.clone(), odo_stats.clone(), stop.clone());
        threads.push(spawn_odometry(&cfg.odometry, source, baud, tx, st, stop)?);
    }
    drop(tx);
    let mut out = Publishing {
        scan_pub,
        odo_pub,
        status_pub,
        back_tx,
        scans: 0,
        odos: 0,
        publish_errors: 0,
        last_pub_err: 0,
    };

    let t0 = now_ns();
    let end_ns = a.duration_s.map(|s| t0 + (s * 1e9) as u64);
    let mut next_status = t0 + 1_000_000_000;
    info!("publishing under fuzzyloc/{root}/ (Ctrl-C to stop)");
    while !stop.load(Ordering::Relaxed) {
        match rx.recv_timeout(Duration::from_millis(50)) {
            Ok(msg) => out.publish(msg),
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        let now = now_ns();
        if now >= next_status {
            next_status += 1_000_000_000;
            let st = out.status(now - t0, &rx, &laser_stats, &odo_stats);
            out.publish_status(now, st, a.json);
        }
        if end_ns.is_some_and(|e| now >= e) {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        let _ = t.join();
    }
    // What the devices delivered before they stopped is published too, with a last status.
    let now = now_ns();
    let st = out.status(now - t0, &rx, &laser_stats, &odo_stats);
    out.publish_status(now, st, a.json);
    info!(
        "stopped: {} scans, {} odometry samples published",
        out.scans, out.odos
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_file_and_flags_combine_and_validate() {
        let c = parse_config_text(
            "root = \"lab\"\n[laser]\nport = \"/dev/ttyS1\"\nbaud = 500000\nangle_deg = 100\n\
             resolution_deg = 0.25\nunits = \"cm\"\n[odometry]\nkind = \"rflex\"\n",
            Path::new("robot.toml"),
        )
        .unwrap();
        assert_eq!(c.root.as_deref(), Some("lab"));
        let s = session_config(&c.laser).unwrap();
        assert_eq!(s.target_baud, Baud::B500000);
        assert_eq!(s.variant, Variant::A100_R25);
        assert_eq!(s.units, Units::Centimetres);
        let (_, kind, baud) = make_source(&c.odometry).unwrap();
        assert_eq!((kind, baud), (OdometryKind::Rflex, 115_200));
        let bad = LaserToml {
            resolution_deg: 0.25,
            angle_deg: 180,
            ..LaserToml::default()
        };
        let e = session_config(&bad).unwrap_err().to_string();
        assert!(e.contains("not supported"), "{e}");
        let e = session_config(&LaserToml {
            baud: 57600,
            ..LaserToml::default()
        })
        .unwrap_err();
        assert!(e.to_string().contains("57600"));
        let e = parse_config_text("[laser]\nbogus = 1\n", Path::new("x.toml")).unwrap_err();
        assert!(format!("{e:#}").contains("bogus"), "{e:#}");
        assert_eq!(parse_variant("180/0.5").unwrap(), (180, 0.5));
        assert!(parse_variant("180").is_err());
        // The mount and the rFLEX rotation scale are in degrees; the radian keys are refused
        // naming their new key.
        let c = parse_config_text(
            "[laser.mount]\nx_m = 0.2\ny_m = -0.1\nheading_deg = 90\n\
             [odometry]\nkind = \"rflex\"\nticks_per_deg = 645.7718232379019\n",
            Path::new("robot.toml"),
        )
        .unwrap();
        assert_eq!(
            c.laser.mount,
            MountToml {
                x_m: 0.2,
                y_m: -0.1,
                heading_deg: 90.0
            }
        );
        assert_eq!(c.odometry.ticks_per_deg, 645.7718232379019);
        validate(&c).unwrap();
        for (text, msg) in [
            (
                "[laser]\nmount = [0.2, 0, 1.57]\n",
                "robot.toml: key `laser.mount` = [x_m, y_m, heading_rad] was renamed to the table \
                 [laser.mount] with x_m, y_m and heading_deg (degrees)",
            ),
            (
                "[laser.mount]\nx_m = 0.2\nheading_rad = 1.57\n",
                "robot.toml: key `laser.mount.heading_rad` was renamed to \
                 `laser.mount.heading_deg` (degrees)",
            ),
            (
                "[odometry]\nticks_per_rad = 37000\n",
                "robot.toml: key `odometry.ticks_per_rad` was renamed to \
                 `odometry.ticks_per_deg` (rotation ticks per degree)",
            ),
        ] {
            let e = parse_config_text(text, Path::new("robot.toml")).unwrap_err();
            assert_eq!(format!("{e:#}"), msg);
        }
        let mut far = HwToml::default();
        far.laser.mount.heading_deg = 400.0;
        let e = validate(&far).unwrap_err().to_string();
        assert_eq!(
            e,
            "laser.mount.heading_deg (--mount element 3) must be a finite number within ±360°, \
             got 400"
        );
        // The printed default config parses back to itself.
        let d = HwToml::default();
        assert_eq!(
            parse_config_text(&toml::to_string(&d).unwrap(), Path::new("-")).unwrap(),
            d
        );
    }
}
