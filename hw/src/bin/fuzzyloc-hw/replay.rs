//! `fuzzyloc-hw replay --carmen LOG`: publishes a CARMEN log's scans,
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
//! between scans so a daemon can keep up (0 = no wait at all). A jump in the log's time longer
//! than `--max-log-gap-s` (a log pieced together, a clock reset) is reported with its line and
//! skipped: the replay goes on at the next scan instead of waiting for hours. Every wait checks
//! for SIGINT/SIGTERM at least every 20 ms.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use fuzzyloc_carmen::{CarmenLog, LogScan, ReadConfig, SkidSteerNoise, SyntheticOdometry};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_exit::usage_bail;
use fuzzyloc_exit::{num, UsageResultExt};
use fuzzyloc_hw::publish::{
    OdometryKind, OdometryPublisher, ScanPublisher, StatusPublisher, TruthPublisher,
};
use fuzzyloc_shm::iceoryx2::prelude::{Node, SignalHandlingMode};
use fuzzyloc_shm::services::{self, Ipc, Root};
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
    Run `fuzzylocd --config robot.toml` (its `map` key names the map, its `root` this --root)\n\
    to localize on the log; a map built with `fuzzyloc map build --subset even` pairs with\n\
    `--subset odd` here.")]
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
    /// A jump in the log's time longer than this (seconds of log time) is reported and
    /// skipped instead of waited out.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub max_log_gap_s: f64,
}

/// A jump in the log's time that the replay skipped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogGap {
    /// Index in the plan of the scan after the jump.
    pub plan_idx: usize,
    pub gap_s: f64,
}

/// When each planned scan is due, nanoseconds after the first, on the log's clock scaled by
/// `rate`, with every jump longer than `max_gap_ns` removed (and reported).
pub fn schedule(stamps_ns: &[u64], rate: f64, max_gap_ns: u64) -> (Vec<u64>, Vec<LogGap>) {
    let mut due = Vec::with_capacity(stamps_ns.len());
    let mut gaps = Vec::new();
    let mut log_elapsed = 0u64;
    for (k, &t) in stamps_ns.iter().enumerate() {
        if k > 0 {
            let step = t.saturating_sub(stamps_ns[k - 1]);
            if step > max_gap_ns {
                gaps.push(LogGap {
                    plan_idx: k,
                    gap_s: step as f64 * 1e-9,
                });
            } else {
                log_elapsed += step;
            }
        }
        due.push((log_elapsed as f64 / rate) as u64);
    }
    (due, gaps)
}

/// Sleeps for `d` unless `stop` is raised first (checked every 20 ms); true when stopped.
fn sleep_unless_stopped(stop: &AtomicBool, d: Duration) -> bool {
    let end = Instant::now() + d;
    loop {
        if stop.load(Ordering::SeqCst) {
            return true;
        }
        let now = Instant::now();
        if now >= end {
            return false;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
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

/// Checks the pacing options (the log's path and the root are checked as they are used).
fn check_args(a: &ReplayArgs) -> Result<()> {
    let rate_ok = a.rate.is_finite() && a.rate > 0.0 && a.rate <= 1e6;
    if !a.max && !rate_ok {
        usage_bail!("--rate must be a number in (0, 1e6], got {}", num(a.rate));
    }
    if !(a.max_gap_ms.is_finite() && (0.0..=60_000.0).contains(&a.max_gap_ms)) {
        usage_bail!(
            "--max-gap-ms must be in [0, 60000], got {}",
            num(a.max_gap_ms)
        );
    }
    if !(a.startup_delay_s.is_finite() && (0.0..=3600.0).contains(&a.startup_delay_s)) {
        usage_bail!(
            "--startup-delay-s must be in [0, 3600], got {}",
            num(a.startup_delay_s)
        );
    }
    if !(a.max_log_gap_s.is_finite() && a.max_log_gap_s > 0.0 && a.max_log_gap_s <= 1e6) {
        usage_bail!(
            "--max-log-gap-s must be in (0, 1e6] seconds, got {}",
            num(a.max_log_gap_s)
        );
    }
    Ok(())
}

/// Reads the log named by `--carmen`, warns about its first 20 bad lines and refuses a log
/// without a front-laser scan. The log is named on the command line: one that cannot be read
/// is a usage error.
fn read_log(a: &ReplayArgs) -> Result<CarmenLog> {
    let log = CarmenLog::read_file(&a.carmen, &ReadConfig::default()).usage()?;
    for b in log.bad_lines.iter().take(20) {
        warn!("{}: {b}", a.carmen.display());
    }
    if log.scans.is_empty() {
        usage_bail!(
            "{}: no front-laser scan in {} lines",
            a.carmen.display(),
            log.n_lines
        );
    }
    Ok(log)
}

/// Logs what will be replayed: the skipped time jumps, the scan count and the laser mount.
fn report_plan(a: &ReplayArgs, log: &CarmenLog, plan: &[(usize, Pose2)], gaps: &[LogGap]) {
    for g in gaps {
        let line = log.scans[plan[g.plan_idx].0].line_no;
        warn!(
            "{}: the log's time jumps by {:.1} s before line {line} (more than --max-log-gap-s \
             {}): skipped",
            a.carmen.display(),
            g.gap_s,
            a.max_log_gap_s
        );
    }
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
}

/// A flag raised by SIGINT/SIGTERM.
fn stop_on_signal() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .context("installing the Ctrl-C handler")?;
    Ok(stop)
}

/// The replay's publishers and what they have published so far.
struct Replayer {
    scan_pub: ScanPublisher,
    odo_pub: OdometryPublisher,
    truth_pub: TruthPublisher,
    status_pub: StatusPublisher,
    scratch: Vec<f32>,
    /// Wall-clock start of the replay, nanoseconds.
    t0_wall: u64,
    status: HwStatus,
    last_status: u64,
    prev_pose: Option<Pose2>,
    /// Cumulative translation and rotation, as an rFLEX-like base would count them.
    translation_m: f64,
    rotation_rad: f64,
    /// The heading of the first planned odometry pose (the unwrapped heading starts there).
    heading0_rad: f64,
}

impl Replayer {
    fn new(node: &Node<Ipc>, root: &Root, heading0_rad: f64) -> Result<Self> {
        Ok(Self {
            scan_pub: ScanPublisher::new(node, root)?,
            odo_pub: OdometryPublisher::new(node, root, OdometryKind::Replay, 1.0)?,
            truth_pub: TruthPublisher::new(node, root)?,
            status_pub: StatusPublisher::new(node, root)?,
            scratch: Vec::with_capacity(1024),
            t0_wall: 0,
            status: HwStatus {
                devices: HW_DEVICE_LASER | HW_DEVICE_ODOMETRY,
                ..Default::default()
            },
            last_status: 0,
            prev_pose: None,
            translation_m: 0.0,
            rotation_rad: 0.0,
            heading0_rad,
        })
    }

    /// Publishes one planned scan at `stamp`: the odometry pose `odo` first, then the scan,
    /// then its truth; and the status once a second.
    fn publish(&mut self, s: &LogScan, odo: Pose2, stamp: u64) {
        if let Some(p) = self.prev_pose {
            let d = p.between(&odo);
            self.translation_m += d.x_m.hypot(d.y_m);
            self.rotation_rad += d.heading_rad;
        }
        self.prev_pose = Some(odo);
        // The cumulative heading is published unwrapped (like the live reckoner's).
        let unwrapped = Pose2::new(odo.x_m, odo.y_m, self.rotation_rad + self.heading0_rad);
        match self.odo_pub.publish_cumulative(
            stamp,
            unwrapped,
            (0.0, 0.0),
            self.translation_m,
            self.rotation_rad,
        ) {
            Ok(_) => self.status.odometry_published += 1,
            Err(e) => {
                self.status.dropped += 1;
                warn!("odometry at scan line {}: {e}", s.line_no);
            }
        }
        let mut scan = s.scan.clone();
        scan.stamp_ns = stamp;
        match self.scan_pub.publish_core_scan(&scan, &mut self.scratch) {
            Ok(seq) => {
                self.status.scans_published += 1;
                if let Some(t) = s.truth {
                    if let Err(e) = self.truth_pub.publish(stamp, seq, t) {
                        warn!("truth at line {}: {e}", s.line_no);
                    }
                }
            }
            Err(e) => {
                self.status.dropped += 1;
                warn!("scan at line {}: {e}", s.line_no);
            }
        }
        if stamp - self.last_status >= 1_000_000_000 {
            self.last_status = stamp;
            self.status.uptime_ns = stamp - self.t0_wall;
            if let Err(e) = self.status_pub.publish(stamp, self.status) {
                warn!("status: {e}");
            }
        }
    }

    /// Publishes the final status and logs the totals.
    fn finish(mut self, n_gaps: usize) {
        let stamp = now_ns();
        self.status.uptime_ns = stamp - self.t0_wall;
        self.status_pub.publish(stamp, self.status).ok();
        info!(
            "replayed {} scans and {} odometry samples ({} dropped, {} time jumps skipped) in \
             {:.1} s",
            self.status.scans_published,
            self.status.odometry_published,
            self.status.dropped,
            n_gaps,
            (stamp - self.t0_wall) as f64 * 1e-9
        );
    }
}

pub fn run(a: &ReplayArgs) -> Result<()> {
    // A subscriber, so that the warnings below (bad lines, time jumps) are shown.
    crate::init_logging();
    check_args(a)?;
    let root = Root::new(&a.root).context("--root").usage()?;
    let log = read_log(a)?;
    let plan = plan(&log, a);
    let stamps: Vec<u64> = plan
        .iter()
        .map(|&(i, _)| log.scans[i].scan.stamp_ns)
        .collect();
    let (due_ns, gaps) = schedule(&stamps, a.rate, (a.max_log_gap_s * 1e9) as u64);
    report_plan(a, &log, &plan, &gaps);

    let node = services::create_node_with("fuzzyloc-hw-replay", SignalHandlingMode::Disabled)?;
    let heading0_rad = plan.first().map_or(0.0, |&(_, odo)| odo.heading_rad);
    let mut replayer = Replayer::new(&node, &root, heading0_rad)?;
    let stop = stop_on_signal()?;
    let mut stopped = sleep_unless_stopped(&stop, Duration::from_secs_f64(a.startup_delay_s));
    info!("replaying under fuzzyloc/{root}/ (Ctrl-C to stop)");

    replayer.t0_wall = now_ns();
    for (k, &(i, odo)) in plan.iter().enumerate() {
        // Pace on the log's clock (monotonic stamps, long jumps removed) scaled by the rate.
        if !stopped {
            let wait = if a.max {
                Duration::from_secs_f64(a.max_gap_ms * 1e-3)
            } else {
                Duration::from_nanos((replayer.t0_wall + due_ns[k]).saturating_sub(now_ns()))
            };
            stopped = sleep_unless_stopped(&stop, wait);
        }
        if stopped {
            info!("stopped by signal");
            break;
        }
        replayer.publish(&log.scans[i], odo, now_ns());
    }
    replayer.finish(gaps.len());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_jump_in_the_logs_time_is_skipped_and_reported() {
        let s = 1_000_000_000u64;
        // 0.1 s steps, then a 3-hour jump, then 0.1 s steps again.
        let stamps = [10 * s, 10 * s + s / 10, 10_810 * s, 10_810 * s + s / 10];
        let (due, gaps) = schedule(&stamps, 2.0, 5 * s);
        assert_eq!(due, vec![0, s / 20, s / 20, s / 10]);
        assert_eq!(gaps.len(), 1);
        assert_eq!(gaps[0].plan_idx, 2);
        assert!((gaps[0].gap_s - 10_799.9).abs() < 1e-6, "{gaps:?}");
        // Below the limit nothing is skipped.
        let (due, gaps) = schedule(&stamps[..2], 1.0, 5 * s);
        assert_eq!((due, gaps), (vec![0, s / 10], vec![]));
    }

    #[test]
    fn waits_end_when_stopped() {
        let stop = AtomicBool::new(true);
        assert!(sleep_unless_stopped(&stop, Duration::from_secs(3600)));
        let go = AtomicBool::new(false);
        assert!(!sleep_unless_stopped(&go, Duration::ZERO));
    }
}
