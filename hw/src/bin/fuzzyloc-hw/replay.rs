//! `fuzzyloc-hw replay --carmen LOG` (owner: issue #8): publishes a CARMEN log's scans,
//! odometry and ground truth over iceoryx2 with the same publishers, services and stamps
//! (`fuzzyloc_shm::now_ns` at publication) as the live `fuzzyloc-hw run`, so `fuzzylocd` and
//! the clients run unchanged on recorded data.
//!
//! Per scan of the log, in file order: one cumulative odometry sample (the chosen odometry's
//! pose at the scan), then the scan, then the truth (the log's corrected pose) tagged with the
//! scan's `seq`. Odometry is published as one sample per scan because the logs' ODOM stamps
//! are not usable as a clock (the Intel log's are not monotonic and the re-anchoring copies are
//! stamped 0); the pose is the chained odometry at the scan, which is what interpolation at the
//! scan's stamp would give. A 1 Hz `HwStatus` reports what was published.
//!
//! Pacing: `--rate R` plays the log's time scaled by R (the log's scan times, made monotonic);
//! `--max` publishes as fast as the subscribers' event loop allows, with `--max-gap-ms`
//! between scans so a daemon can keep up (0 = no wait at all).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_hw::carmen::{CarmenLog, ReadConfig, SkidSteerNoise, SyntheticOdometry};
use fuzzyloc_hw::publish::{
    OdometryKind, OdometryPublisher, ScanPublisher, StatusPublisher, TruthPublisher,
};
use fuzzyloc_shm::iceoryx2::prelude::SignalHandlingMode;
use fuzzyloc_shm::services::{self, Root};
use fuzzyloc_shm::{now_ns, HwStatus, HW_DEVICE_LASER, HW_DEVICE_ODOMETRY};
use tracing::{info, warn};

/// Which odometry the replay publishes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReplayOdometry {
    /// The log's ODOM increments chained, re-anchoring copies skipped (real, lossy).
    Derived,
    /// The last ODOM line before each scan, as written (in corrected logs: re-anchored).
    Recorded,
    /// True increments + the declared skid-steer noise (seeded).
    Synthetic,
}

/// Which scans to replay.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ReplaySubset {
    All,
    Even,
    Odd,
}

#[derive(Debug, clap::Args)]
#[command(after_help = "Examples:\n  \
    fuzzyloc-hw replay --carmen intel-corrected.log.gz --rate 2\n  \
    fuzzyloc-hw replay --carmen fr079.log.gz --subset odd --odometry synthetic --seed 3 --max\n\n\
    Run `fuzzylocd --map MAP.toml` on the same root to localize on the log; a map built with\n\
    `fuzzyloc map build --subset even` pairs with `--subset odd` here.")]
pub struct ReplayArgs {
    /// CARMEN log (plain or .gz): FLASER / ROBOTLASER1 / RAWLASER1 scans, ODOM, PARAM.
    #[arg(long, value_name = "LOG")]
    pub carmen: PathBuf,
    /// Service root: samples go to fuzzyloc/<root>/...
    #[arg(long, env = "FUZZYLOC_ROOT", default_value = "default")]
    pub root: String,
    /// Playback speed: 1 = the log's own pace, 2 = twice as fast.
    #[arg(long, default_value_t = 1.0, conflicts_with = "max", value_name = "R")]
    pub rate: f64,
    /// As fast as possible (see --max-gap-ms).
    #[arg(long)]
    pub max: bool,
    /// With --max: pause between scans, milliseconds.
    #[arg(long, default_value_t = 2.0, value_name = "MS")]
    pub max_gap_ms: f64,
    /// Odometry to publish.
    #[arg(long, value_enum, default_value_t = ReplayOdometry::Derived)]
    pub odometry: ReplayOdometry,
    /// Seed of the synthetic odometry noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Which scans to replay (odd pairs with a map built from even).
    #[arg(long, value_enum, default_value_t = ReplaySubset::All)]
    pub subset: ReplaySubset,
    /// Stop after this many scans.
    #[arg(long, value_name = "N")]
    pub max_scans: Option<usize>,
    /// Wait this long before the first scan so subscribers can connect, seconds.
    #[arg(long, default_value_t = 0.5, value_name = "S")]
    pub startup_delay_s: f64,
}

/// The scans to replay and the odometry pose to publish with each (cumulative frame).
pub fn plan(log: &CarmenLog, a: &ReplayArgs) -> Vec<(usize, Pose2)> {
    let mut idx: Vec<usize> = (0..log.scans.len())
        .filter(|&i| match a.subset {
            ReplaySubset::All => true,
            ReplaySubset::Even => i % 2 == 0,
            ReplaySubset::Odd => i % 2 == 1,
        })
        .collect();
    if let Some(n) = a.max_scans {
        idx.truncate(n);
    }
    let mut synth = SyntheticOdometry::new(SkidSteerNoise::default(), a.seed);
    let mut out = Vec::with_capacity(idx.len());
    let mut cum = Pose2::IDENTITY;
    for (j, &i) in idx.iter().enumerate() {
        let pose = match a.odometry {
            ReplayOdometry::Derived => log.scans[i].derived_odometry,
            ReplayOdometry::Recorded => log.scans[i]
                .last_odom
                .map(|o| log.odometry[o].pose)
                .unwrap_or(log.scans[i].derived_odometry),
            ReplayOdometry::Synthetic => {
                if j > 0 {
                    let d = log.true_displacement(idx[j - 1], i).unwrap_or_default();
                    cum = cum.compose(&synth.corrupt(&d).as_pose());
                }
                cum
            }
        };
        out.push((i, pose));
    }
    out
}

pub fn run(a: &ReplayArgs) -> Result<()> {
    let rate_ok = a.rate.is_finite() && a.rate > 0.0;
    if !a.max && !rate_ok {
        bail!("--rate must be a positive number, got {}", a.rate);
    }
    let log = CarmenLog::read_file(&a.carmen, &ReadConfig::default())?;
    for b in log.bad_lines.iter().take(20) {
        warn!("{}: {b}", a.carmen.display());
    }
    if log.scans.is_empty() {
        bail!(
            "{}: no front-laser scan in {} lines",
            a.carmen.display(),
            log.n_lines
        );
    }
    let plan = plan(&log, a);
    info!(
        "{}: {} scans to replay ({} bad lines skipped), laser mount {:?}",
        a.carmen.display(),
        plan.len(),
        log.bad_lines.len(),
        log.laser_mount
    );
    if log.laser_mount != Pose2::IDENTITY {
        warn!(
            "the log's laser is mounted at {:?} on the robot: give fuzzylocd the same laser mount",
            log.laser_mount
        );
    }

    let root = Root::new(&a.root)?;
    let node = services::create_node_with("fuzzyloc-hw-replay", SignalHandlingMode::Disabled)?;
    let mut scan_pub = ScanPublisher::new(&node, &root)?;
    let mut odo_pub = OdometryPublisher::new(&node, &root, OdometryKind::Replay, 1.0)?;
    let mut truth_pub = TruthPublisher::new(&node, &root)?;
    let mut status_pub = StatusPublisher::new(&node, &root)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    std::thread::sleep(Duration::from_secs_f64(a.startup_delay_s.max(0.0)));
    info!("replaying under fuzzyloc/{root}/ (Ctrl-C to stop)");

    let t0_wall = now_ns();
    let t0_log = plan
        .first()
        .map(|&(i, _)| log.scans[i].scan.stamp_ns)
        .unwrap_or(0);
    let mut scratch = Vec::with_capacity(1024);
    let mut status = HwStatus {
        devices: HW_DEVICE_LASER | HW_DEVICE_ODOMETRY,
        ..Default::default()
    };
    let mut last_status = 0u64;
    let mut prev_pose: Option<Pose2> = None;
    let (mut translation_m, mut rotation_rad) = (0.0, 0.0);
    for &(i, odo) in &plan {
        if stop.load(Ordering::SeqCst) {
            info!("stopped by signal");
            break;
        }
        let s = &log.scans[i];
        // Pace on the log's clock (monotonic stamps) scaled by the rate.
        if a.max {
            if a.max_gap_ms > 0.0 {
                std::thread::sleep(Duration::from_secs_f64(a.max_gap_ms * 1e-3));
            }
        } else {
            let due = t0_wall + ((s.scan.stamp_ns - t0_log) as f64 / a.rate) as u64;
            let now = now_ns();
            if due > now {
                std::thread::sleep(Duration::from_nanos(due - now));
            }
        }
        let stamp = now_ns();
        // Cumulative translation and rotation, as an rFLEX-like base would count them.
        if let Some(p) = prev_pose {
            let d = p.between(&odo);
            translation_m += d.x_m.hypot(d.y_m);
            rotation_rad += d.heading_rad;
        }
        prev_pose = Some(odo);
        // The cumulative heading is published unwrapped (like the live reckoner's).
        let unwrapped = Pose2::new(odo.x_m, odo.y_m, rotation_rad + plan[0].1.heading_rad);
        match odo_pub.publish_cumulative(stamp, unwrapped, (0.0, 0.0), translation_m, rotation_rad)
        {
            Ok(_) => status.odometry_published += 1,
            Err(e) => {
                status.dropped += 1;
                warn!("odometry at scan line {}: {e}", s.line_no);
            }
        }
        let mut scan = s.scan.clone();
        scan.stamp_ns = stamp;
        match scan_pub.publish_core_scan(&scan, &mut scratch) {
            Ok(seq) => {
                status.scans_published += 1;
                if let Some(t) = s.truth {
                    if let Err(e) = truth_pub.publish(stamp, seq, t) {
                        warn!("truth at line {}: {e}", s.line_no);
                    }
                }
            }
            Err(e) => {
                status.dropped += 1;
                warn!("scan at line {}: {e}", s.line_no);
            }
        }
        if stamp - last_status >= 1_000_000_000 {
            last_status = stamp;
            status.uptime_ns = stamp - t0_wall;
            if let Err(e) = status_pub.publish(stamp, status) {
                warn!("status: {e}");
            }
        }
    }
    let stamp = now_ns();
    status.uptime_ns = stamp - t0_wall;
    status_pub.publish(stamp, status).ok();
    info!(
        "replayed {} scans and {} odometry samples ({} dropped) in {:.1} s",
        status.scans_published,
        status.odometry_published,
        status.dropped,
        (stamp - t0_wall) as f64 * 1e-9
    );
    Ok(())
}
