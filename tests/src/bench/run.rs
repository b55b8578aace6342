//! One bench run end to end: write the run's scenario and daemon config, start the daemon, the
//! emulator and the hw process, score until the duration is over, drain, stop everything, and
//! write the report folder.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use fuzzyloc_shm::{now_ns, DaemonStatus, HwStatus, Root, HW_DEVICE_LASER};
use serde::Serialize;

use super::figures;
use super::live::{Live, SnapshotPlan};
use super::report::{self, Report, TargetCheck};
use super::scenarios::BenchScenario;
use super::scorer::{FaultWindow, ScoreConfig};
use super::stats::{median_p99, MedianP99};
use super::supervisor::{self, Supervisor};

/// What the user asked for.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub scenario: String,
    pub out: Option<PathBuf>,
    pub duration_s: Option<f64>,
    pub speed: f64,
    /// Show the progress line (stderr).
    pub progress: bool,
    /// Give up when no pose has arrived this long after the start.
    pub first_pose_timeout_s: f64,
}

/// Everything a run produced.
#[derive(Debug, Clone, Serialize)]
pub struct RunOutcome {
    pub scenario: String,
    pub kind: String,
    pub report_dir: PathBuf,
    pub duration_s: f64,
    pub speed: f64,
    pub root: String,
    pub scans_emitted: u64,
    /// Truth samples the scorer's subscription missed (counted as emitted scans).
    pub truth_missed_by_scorer: u64,
    pub path_length_m: f64,
    pub estimates_without_truth: usize,
    pub poses_missed_by_scorer: u64,
    pub targets: Vec<TargetCheck>,
    pub figures: Vec<PathBuf>,
    /// The run as a CARMEN log (`fuzzyloc-hw record`: scans, odometry, truth), for
    /// `fuzzyloc eval`, `fuzzyloc map build` and `fuzzyloc-hw replay`; `None` when the recorder
    /// failed (its log is in logs/fuzzyloc-hw-record.log).
    pub carmen_log: Option<PathBuf>,
    /// Where the end-to-end latency goes: scan acquisition → the daemon's publish (serial
    /// transmission, hw decode and publish, daemon wake-up and processing), the daemon's own
    /// processing, and publish → the scorer holding the pose (ms).
    pub latency_ms: LatencyBreakdown,
    /// The daemon's last status counters.
    pub daemon_status: Option<DaemonStatusSummary>,
    #[serde(skip)]
    pub report: Report,
}

#[derive(Debug, Clone, Serialize)]
pub struct LatencyBreakdown {
    pub acquisition_to_publish: Option<MedianP99>,
    pub daemon_processing: Option<MedianP99>,
    pub publish_to_client: Option<MedianP99>,
}

#[derive(Debug, Clone, Serialize)]
pub struct DaemonStatusSummary {
    pub scans_seen: u64,
    pub scans_processed: u64,
    pub scans_skipped: u64,
    pub scans_rejected: u64,
    pub odometry_seen: u64,
    pub odometry_rejected: u64,
    pub overruns: u64,
    pub beliefs_published: u64,
    pub cycle_p50_ms: f64,
    pub cycle_p99_ms: f64,
    pub cycle_max_ms: f64,
    pub overhead_p99_ms: f64,
}

/// `YYYYMMDD-HHMMSS` (UTC) for report folder names.
pub fn utc_timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The daemon's configuration for the run (keys: daemon/src/config.rs).
pub fn daemon_config(root: &str, s: &BenchScenario) -> String {
    format!(
        "# written by fuzzyloc-bench for scenario {name}\n\
         root = {root:?}\n\
         map = {map:?}\n\
         budget_ms = 18.0\n\
         belief_rate_hz = 5.0\n\
         scan_timeout_ms = 500\n\
         \n\
         [laser_mount]\n\
         x_m = {x}\n\
         y_m = {y}\n\
         heading_deg = {h}\n",
        name = s.name,
        map = s.map_for_daemon,
        x = s.laser_mount.x_m,
        y = s.laser_mount.y_m,
        h = s.laser_mount.heading_rad.to_degrees(),
    )
}

/// `ANGLE/RESOLUTION` in degrees as `fuzzyloc-hw --variant` takes it (50 cdeg → "180/0.5").
pub fn variant_arg(angle_deg: u32, resolution_cdeg: u32) -> String {
    let r = f64::from(resolution_cdeg) / 100.0;
    format!("{angle_deg}/{r}")
}

/// Command-line arguments of `fuzzyloc-hw run` for the run (flags: hw/src/bin/fuzzyloc-hw).
pub fn hw_args(root: &str, s: &BenchScenario, lms: &Path, enc: &Path) -> Vec<String> {
    let m = s.laser_mount;
    let mut a: Vec<String> = [
        "run",
        "--root",
        root,
        "--laser-port",
        &lms.display().to_string(),
        "--laser-baud",
        "500000",
        "--variant",
        &variant_arg(s.angle_deg, s.resolution_cdeg),
        "--units",
        &s.units,
        "--mount",
        &m.x_m.to_string(),
        &m.y_m.to_string(),
        &m.heading_rad.to_degrees().to_string(),
        "--odometry",
        &s.bridge_kind,
    ]
    .iter()
    .map(|x| x.to_string())
    .collect();
    match s.bridge_kind.as_str() {
        "arduino" => a.extend([
            "--odometry-port".into(),
            enc.display().to_string(),
            "--ticks-per-m".into(),
            s.ticks_per_m.to_string(),
            "--track-width".into(),
            s.track_width_m.to_string(),
        ]),
        "rflex" => a.extend([
            "--odometry-port".into(),
            enc.display().to_string(),
            "--ticks-per-m".into(),
            s.rflex_ticks_per_m.to_string(),
            "--ticks-per-deg".into(),
            s.rflex_ticks_per_deg.to_string(),
        ]),
        _ => {}
    }
    a
}

/// Command-line arguments of `fuzzyloc-hw record` for the run: the scenario's laser mount goes
/// into the log, so a replay of it needs no other file.
pub fn record_args(root: &str, s: &BenchScenario, out: &Path) -> Vec<String> {
    let m = s.laser_mount;
    vec![
        "record".into(),
        "--root".into(),
        root.into(),
        "--carmen".into(),
        out.display().to_string(),
        "--mount".into(),
        format!("{},{},{}", m.x_m, m.y_m, m.heading_rad.to_degrees()),
        "--force".into(),
        "--json".into(),
    ]
}

/// Command-line arguments of `fuzzyloc-emu` (flags: hw/emu/src/bin/fuzzyloc-emu.rs).
pub fn emu_args(
    root: &str,
    scenario_file: &Path,
    s: &BenchScenario,
    lms: &Path,
    enc: &Path,
) -> Vec<String> {
    let mut a = vec![
        "--scenario".to_string(),
        scenario_file.display().to_string(),
        "--root".to_string(),
        root.to_string(),
        "--lms".to_string(),
        lms.display().to_string(),
    ];
    if s.bridge_kind != "none" {
        a.extend(["--encoders".to_string(), enc.display().to_string()]);
    }
    a
}

fn wait_for_paths(paths: &[&Path], sup: &mut Supervisor, timeout: Duration) -> Result<()> {
    let t0 = Instant::now();
    while !paths.iter().all(|p| p.exists()) {
        if let Some((name, status, log)) = sup.exited() {
            bail!(
                "{name} exited ({status}) before creating its devices:\n{}",
                supervisor::log_tail(&log, 20)
            );
        }
        if t0.elapsed() > timeout {
            let missing: Vec<String> = paths
                .iter()
                .filter(|p| !p.exists())
                .map(|p| p.display().to_string())
                .collect();
            bail!(
                "the emulator did not create {} within {timeout:?}",
                missing.join(", ")
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

struct Progress {
    tty: bool,
    enabled: bool,
    last: Instant,
}

impl Progress {
    fn show(&mut self, line: &str) {
        if !self.enabled {
            return;
        }
        let every = if self.tty {
            Duration::from_millis(250)
        } else {
            Duration::from_secs(5)
        };
        if self.last.elapsed() < every {
            return;
        }
        self.last = Instant::now();
        let mut e = std::io::stderr().lock();
        if self.tty {
            let _ = write!(e, "\r\x1b[K{line}");
        } else {
            let _ = writeln!(e, "{line}");
        }
        let _ = e.flush();
    }
    fn finish(&mut self) {
        if self.enabled && self.tty {
            let _ = writeln!(std::io::stderr());
        }
    }
}

/// The scenario the options name and the run's duration, checked. These are usage errors
/// (exit code 2): a scenario that cannot be read, a flag out of range.
fn checked_options(opts: &RunOptions) -> Result<(BenchScenario, f64)> {
    let scenario = fuzzyloc_exit::UsageResultExt::usage(BenchScenario::resolve(&opts.scenario))?;
    if !(opts.speed.is_finite() && opts.speed > 0.0 && opts.speed <= 5.0) {
        fuzzyloc_exit::usage_bail!("--speed must be in (0, 5], got {}", opts.speed);
    }
    let duration_s = opts.duration_s.unwrap_or(if scenario.duration_s > 0.0 {
        scenario.duration_s
    } else {
        60.0
    });
    if !(duration_s.is_finite() && duration_s >= 3.0) {
        fuzzyloc_exit::usage_bail!("--duration must be at least 3 s, got {duration_s}");
    }
    Ok((scenario, duration_s))
}

/// The folders and names of one run.
struct RunPaths {
    /// The report folder (created) and its `logs/` (created).
    report_dir: PathBuf,
    logs: PathBuf,
    /// The recorder's CARMEN log of the run.
    carmen: PathBuf,
    /// The run's service root.
    root: String,
    root_v: Root,
    /// The emulator's devices, in a temporary folder removed when the run ends.
    lms: PathBuf,
    enc: PathBuf,
    _dev_guard: RemoveDirOnDrop,
}

impl RunPaths {
    fn create(opts: &RunOptions, scenario: &BenchScenario) -> Result<Self> {
        let report_dir = match &opts.out {
            Some(d) => d.clone(),
            None => PathBuf::from("reports").join(format!("{}-{}", scenario.name, utc_timestamp())),
        };
        std::fs::create_dir_all(&report_dir)
            .with_context(|| format!("creating the report folder {}", report_dir.display()))?;
        let report_dir = report_dir.canonicalize().unwrap_or(report_dir);
        let logs = report_dir.join("logs");
        std::fs::create_dir_all(&logs)?;

        // A unique service root and device directory per run: runs never see each other's
        // samples, and a crashed run's leftovers cannot confuse the next one.
        let root = format!("bench-{}-{}", std::process::id(), now_ns() % 1_000_000_000);
        let root_v = Root::new(&root)?;
        let dev_dir = std::env::temp_dir().join(format!("fuzzyloc-{root}"));
        std::fs::create_dir_all(&dev_dir)?;
        let _dev_guard = RemoveDirOnDrop(dev_dir.clone());
        Ok(Self {
            carmen: report_dir.join("run.log.gz"),
            report_dir,
            logs,
            root,
            root_v,
            lms: dev_dir.join("lms0"),
            enc: dev_dir.join("enc0"),
            _dev_guard,
        })
    }
}

/// One run's scenario, options and folders.
struct BenchRun<'a> {
    opts: &'a RunOptions,
    scenario: BenchScenario,
    duration_s: f64,
    paths: RunPaths,
}

impl BenchRun<'_> {
    /// Writes the emulator's scenario and the daemon's config into the report folder; their
    /// paths.
    fn write_configs(&self) -> Result<(PathBuf, PathBuf)> {
        let p = &self.paths;
        let scenario_path = p.report_dir.join("scenario.toml");
        std::fs::write(
            &scenario_path,
            self.scenario
                .for_run(&p.root, &p.lms, &p.enc, self.duration_s, self.opts.speed)?,
        )?;
        let daemon_path = p.report_dir.join("fuzzylocd.toml");
        std::fs::write(&daemon_path, daemon_config(&p.root, &self.scenario))?;
        Ok((scenario_path, daemon_path))
    }

    /// Starts the daemon, the recorder, the emulator and (once the emulator's devices exist)
    /// the hw process; when the emulator started, nanoseconds.
    fn start(
        &self,
        sup: &mut Supervisor,
        [emu_bin, hw_bin, daemon_bin]: &[PathBuf; 3],
        scenario_path: &Path,
        daemon_path: &Path,
    ) -> Result<u64> {
        let (p, s) = (&self.paths, &self.scenario);
        sup.spawn(
            "fuzzylocd",
            daemon_bin,
            [OsArg::from("--config"), daemon_path.into()],
            &p.logs.join("fuzzylocd.log"),
        )?;
        // Started before the emulator so that it subscribes before the first scan.
        sup.spawn(
            RECORDER,
            hw_bin,
            record_args(&p.root, s, &p.carmen),
            &p.logs.join("fuzzyloc-hw-record.log"),
        )?;
        let emu_start_ns = now_ns();
        sup.spawn(
            "fuzzyloc-emu",
            emu_bin,
            emu_args(&p.root, scenario_path, s, &p.lms, &p.enc),
            &p.logs.join("fuzzyloc-emu.log"),
        )?;
        let mut dev_paths = vec![p.lms.as_path()];
        if s.bridge_kind != "none" {
            dev_paths.push(p.enc.as_path());
        }
        wait_for_paths(&dev_paths, sup, Duration::from_secs(10))?;
        sup.spawn(
            "fuzzyloc-hw",
            hw_bin,
            hw_args(&p.root, s, &p.lms, &p.enc),
            &p.logs.join("fuzzyloc-hw.log"),
        )?;
        Ok(emu_start_ns)
    }

    /// Scores until the duration is over or `stop` is raised, showing progress; the reason
    /// the run failed, if a process exited or no pose arrived in time.
    fn watch(
        &self,
        live: &mut Live,
        sup: &mut Supervisor,
        stop: &AtomicBool,
    ) -> Result<Option<String>> {
        let mut progress = Progress {
            tty: std::io::stderr().is_terminal(),
            enabled: self.opts.progress,
            last: Instant::now() - Duration::from_secs(10),
        };
        let t0 = Instant::now();
        let cfg = ScoreConfig::default();
        let logs = &self.paths.logs;
        let mut failure: Option<String> = None;
        loop {
            live.wait_and_drain(Duration::from_millis(100))?;
            let el = t0.elapsed().as_secs_f64();
            if let Some((name, status, log)) = sup.exited() {
                failure = Some(format!(
                    "{name} exited ({status}) after {el:.1} s; last lines of {}:\n{}",
                    log.display(),
                    supervisor::log_tail(&log, 20)
                ));
                break;
            }
            if live.scorer.n_estimates() == 0 && el > self.opts.first_pose_timeout_s {
                failure = Some(format!(
                    "no pose after {el:.0} s (truth samples: {}); see the logs in {}:\nhw: {}\ndaemon: {}",
                    live.scorer.n_truth(),
                    logs.display(),
                    supervisor::log_tail(&logs.join("fuzzyloc-hw.log"), 8),
                    supervisor::log_tail(&logs.join("fuzzylocd.log"), 8)
                ));
                break;
            }
            if el >= self.duration_s || stop.load(Ordering::Relaxed) {
                break;
            }
            progress.show(&self.progress_line(live, el, &cfg));
        }
        progress.finish();
        Ok(failure)
    }

    /// The progress line after `el` seconds.
    fn progress_line(&self, live: &Live, el: f64, cfg: &ScoreConfig) -> String {
        let last = live.scorer.last_estimate();
        let err = live.scorer.latest_error_m(cfg);
        format!(
            "{} {:5.1}/{:.0} s  scans {:5}  {}  error {}  cycle {}",
            self.scenario.name,
            el,
            self.duration_s,
            live.scorer.n_estimates(),
            match last {
                Some(e) if e.localized => "localized",
                Some(_) => "searching",
                None => "waiting  ",
            },
            err.map(|e| format!("{e:6.3} m"))
                .unwrap_or_else(|| "   -    ".into()),
            last.map(|e| format!("{:.2} ms", e.cycle_ms))
                .unwrap_or_else(|| "-".into()),
        )
    }

    /// Stops the source first and waits until the run has drained ([`drained`]), then stops
    /// the recorder and the rest: every scan emitted is then localized, skipped or dropped with
    /// a count. The time limits are watchdogs only: no count depends on how long anything
    /// took. The recorder's log if it completed it.
    fn stop_and_drain(&self, live: &mut Live, sup: &mut Supervisor) -> Result<Option<PathBuf>> {
        // The emulator ends its stream and exits once the hw process has read every byte it
        // sent (it waits at most 5 s for that, fuzzyloc_emu::DRAIN_WATCHDOG).
        match sup.stop("fuzzyloc-emu", Duration::from_secs(15)) {
            Some(st) if st.success() => {}
            st => tracing::warn!("the emulator ended with {st:?}: its last scans may be lost"),
        }
        let emu_exit_ns = now_ns();
        let drain_until = Instant::now() + Duration::from_secs(30);
        while !drained(
            live.last_hw.as_ref(),
            live.last_daemon.as_ref(),
            live.last_pose_seq,
            emu_exit_ns,
        ) {
            if Instant::now() >= drain_until {
                tracing::warn!("the run did not drain within 30 s; its counts are incomplete");
                break;
            }
            live.wait_and_drain(Duration::from_millis(100))?;
        }
        // SIGTERM: the recorder writes the scans it still holds and completes the gzip stream.
        let carmen_log = match sup.stop(RECORDER, Duration::from_secs(10)) {
            Some(st) if st.success() => Some(self.paths.carmen.clone()),
            st => {
                tracing::warn!(
                    "the recorder ended with {st:?}; no run.log.gz (see {})",
                    self.paths.logs.join("fuzzyloc-hw-record.log").display()
                );
                None
            }
        };
        sup.stop_all(Duration::from_secs(3));
        live.drain()?;
        Ok(carmen_log)
    }

    /// The scenario's fault windows on the emulator's clock, which started at `emu_start_ns`.
    fn fault_windows(&self, emu_start_ns: u64) -> Vec<FaultWindow> {
        self.scenario
            .fault_windows_s()
            .iter()
            .map(|&(label, a, b)| FaultWindow {
                label,
                start_ns: emu_start_ns + (a * 1e9) as u64,
                end_ns: emu_start_ns + (b * 1e9) as u64,
            })
            .collect()
    }

    /// Writes `report.json` and the figures; the run's outcome.
    fn report(
        &self,
        live: &Live,
        ev: &super::scorer::Evaluation,
        faults: &[FaultWindow],
        carmen_log: Option<PathBuf>,
    ) -> Result<RunOutcome> {
        let report_dir = &self.paths.report_dir;
        let scenario = &self.scenario;
        let (daemon, hw) = live.counters();
        let rep = report::build(
            ev,
            &daemon,
            &hw,
            scenario.has_kidnap(),
            scenario.has_faults(),
        );
        std::fs::write(
            report_dir.join("report.json"),
            serde_json::to_string_pretty(&rep)? + "\n",
        )?;
        let snapshots = live.snapshots();
        let kind = scenario.kind();
        let figs = figures::write_all(
            report_dir,
            &scenario.world_map,
            ev,
            faults,
            &snapshots,
            kind.as_str(),
        )?;
        let targets = report::targets(kind.as_str(), &rep);
        Ok(RunOutcome {
            scenario: scenario.name.clone(),
            kind: scenario.kind().as_str().into(),
            report_dir: report_dir.clone(),
            duration_s: self.duration_s,
            speed: self.opts.speed,
            root: self.paths.root.clone(),
            scans_emitted: ev.scans_emitted,
            truth_missed_by_scorer: ev.truth_missed_by_scorer,
            path_length_m: ev.path_length_m,
            estimates_without_truth: ev.estimates_without_truth,
            poses_missed_by_scorer: ev.poses_missed_by_scorer,
            targets,
            figures: figs,
            carmen_log,
            latency_ms: LatencyBreakdown::of(ev),
            daemon_status: live.last_daemon.as_ref().map(DaemonStatusSummary::of),
            report: rep,
        })
    }
}

impl LatencyBreakdown {
    /// The breakdown of the run's estimates.
    fn of(ev: &super::scorer::Evaluation) -> Self {
        Self {
            // A publish stamp of 0 (not filled in) gives NaN, which the statistics drop.
            acquisition_to_publish: median_p99(&series_ms(ev, |e| {
                stamped(e.publish_ns) - e.scan_stamp_ns as f64
            })),
            daemon_processing: median_p99(&series_ms(ev, |e| e.processing_ms * 1e6)),
            publish_to_client: median_p99(&series_ms(ev, |e| {
                e.recv_ns as f64 - stamped(e.publish_ns)
            })),
        }
    }
}

impl DaemonStatusSummary {
    fn of(d: &DaemonStatus) -> Self {
        Self {
            scans_seen: d.scans_seen,
            scans_processed: d.scans_processed,
            scans_skipped: d.scans_skipped,
            scans_rejected: d.scans_rejected,
            odometry_seen: d.odometry_seen,
            odometry_rejected: d.odometry_rejected,
            overruns: d.overruns,
            beliefs_published: d.beliefs_published,
            cycle_p50_ms: d.cycle_p50_ns as f64 * 1e-6,
            cycle_p99_ms: d.cycle_p99_ns as f64 * 1e-6,
            cycle_max_ms: d.cycle_max_ns as f64 * 1e-6,
            overhead_p99_ms: d.overhead_p99_ns as f64 * 1e-6,
        }
    }
}

/// Runs one scenario; `stop` is raised by Ctrl-C (the run then ends early but still reports).
pub fn run(opts: &RunOptions, stop: Arc<AtomicBool>) -> Result<RunOutcome> {
    let (scenario, duration_s) = checked_options(opts)?;
    let (_bin_dir, bins) = supervisor::locate_binaries()?;
    let paths = RunPaths::create(opts, &scenario)?;
    let run = BenchRun {
        opts,
        scenario,
        duration_s,
        paths,
    };
    let (scenario_path, daemon_path) = run.write_configs()?;

    let plan = SnapshotPlan {
        n_first: 3,
        every_s: (duration_s / 3.0).max(1.0),
        max: 6,
    };
    let mut live = Live::connect(&run.paths.root_v, plan)?;
    let mut sup = Supervisor::new();
    let emu_start_ns = run.start(&mut sup, &bins, &scenario_path, &daemon_path)?;
    let failure = run.watch(&mut live, &mut sup, &stop)?;
    let carmen_log = run.stop_and_drain(&mut live, &mut sup)?;
    drop(sup);

    let faults = run.fault_windows(emu_start_ns);
    let ev = live.scorer.evaluate(&ScoreConfig::default(), &faults);
    let outcome = run.report(&live, &ev, &faults, carmen_log)?;
    let report_dir = &run.paths.report_dir;
    std::fs::write(
        report_dir.join("run.json"),
        serde_json::to_string_pretty(&outcome)? + "\n",
    )?;
    write_series_csv(&report_dir.join("errors.csv"), &ev)?;
    write_odometry_csv(&report_dir.join("odometry.csv"), &live)?;
    write_truth_csv(&report_dir.join("truth.csv"), &ev)?;
    drop(live);
    cleanup_dead_nodes();
    if let Some(f) = failure {
        bail!("{f}\n(partial report in {})", report_dir.display());
    }
    Ok(outcome)
}

/// Whether the run has drained after the emulator exited at `emu_exit_ns` (it exits only once
/// the hw process has read every byte it sent), by counts and states, never by elapsed time:
/// - a hw status taken after that shows the laser link down: such a status accounts for every
///   scan the link delivered (published, or counted as dropped; see fuzzyloc-hw `run`), so its
///   counts are final;
/// - the daemon has accounted for every scan the hw process published (processed, skipped or
///   rejected);
/// - the bench has the daemon's pose of its last scan or a later one (pose sequence numbers
///   count processed scans, plus the stale poses published once scans stop).
///
/// On a loaded machine the hw process and the daemon can be seconds behind the emulator; a
/// wait for a fixed time, or a cut-off by time, then left their last scans uncounted.
fn drained(
    hw: Option<&HwStatus>,
    daemon: Option<&DaemonStatus>,
    last_pose_seq: u64,
    emu_exit_ns: u64,
) -> bool {
    let (Some(h), Some(d)) = (hw, daemon) else {
        return false;
    };
    let hw_final = h.stamp_ns > emu_exit_ns && h.devices & HW_DEVICE_LASER == 0;
    let accounted = d.scans_processed + d.scans_skipped + d.scans_rejected;
    hw_final && accounted >= h.scans_published && last_pose_seq >= d.scans_processed
}

/// A stamp as f64, NaN when it was never set.
fn stamped(ns: u64) -> f64 {
    if ns == 0 {
        f64::NAN
    } else {
        ns as f64
    }
}

/// One value per estimate, ns → ms.
fn series_ms(
    ev: &super::scorer::Evaluation,
    f: impl Fn(&super::scorer::EstimateRecord) -> f64,
) -> Vec<f64> {
    ev.series.iter().map(|s| f(&s.estimate) * 1e-6).collect()
}

/// Per-scan errors for plotting elsewhere.
fn write_series_csv(path: &Path, ev: &super::scorer::Evaluation) -> Result<()> {
    let mut s = String::from(
        "t_s,scan_stamp_ns,x_m,y_m,heading_rad,truth_x_m,truth_y_m,truth_heading_rad,\
         position_error_m,heading_error_deg,localized,truth_in_box,cycle_ms,phase,\
         reliability,segments_extracted,segments_lps,segments_observed,flags\n",
    );
    for e in &ev.series {
        let t = e.truth.unwrap_or_default();
        let m = &e.estimate;
        s.push_str(&format!(
            "{:.4},{},{:.4},{:.4},{:.5},{:.4},{:.4},{:.5},{:.4},{:.3},{},{},{:.4},{:?},{:.4},{},{},{},{}\n",
            e.t_s,
            m.scan_stamp_ns,
            m.pose.x_m,
            m.pose.y_m,
            m.pose.heading_rad,
            t.x_m,
            t.y_m,
            t.heading_rad,
            e.score.position_error_m,
            e.score.heading_error_deg,
            u8::from(m.localized),
            u8::from(e.score.truth_in_box),
            m.cycle_ms,
            e.phase,
            m.reliability,
            m.n_segments[0],
            m.n_segments[1],
            m.n_segments[2],
            m.flags,
        ));
    }
    std::fs::write(path, s).with_context(|| format!("writing {}", path.display()))
}

/// Every odometry sample the run received.
fn write_odometry_csv(path: &Path, live: &Live) -> Result<()> {
    let mut odo = String::from("stamp_ns,x_m,y_m,heading_rad\n");
    for (t, x, y, h) in &live.odometry_log {
        odo.push_str(&format!("{t},{x:.5},{y:.5},{h:.6}\n"));
    }
    std::fs::write(path, odo)?;
    Ok(())
}

/// Every truth sample the run received, with the scan it belongs to.
fn write_truth_csv(path: &Path, ev: &super::scorer::Evaluation) -> Result<()> {
    let mut truth = String::from("stamp_ns,scan_seq,x_m,y_m,heading_rad\n");
    for t in &ev.truth {
        truth.push_str(&format!(
            "{},{},{:.5},{:.5},{:.6}\n",
            t.stamp_ns, t.scan_seq, t.pose.x_m, t.pose.y_m, t.pose.heading_rad
        ));
    }
    std::fs::write(path, truth)?;
    Ok(())
}

/// Reclaims the shared memory of nodes that died (a child killed with SIGKILL): creating a node
/// runs iceoryx2's dead-node cleanup.
pub fn cleanup_dead_nodes() {
    match fuzzyloc_shm::services::create_node_with(
        "fuzzyloc-bench-cleanup",
        fuzzyloc_shm::iceoryx2::prelude::SignalHandlingMode::Disabled,
    ) {
        Ok(n) => {
            let c = n.try_cleanup_dead_nodes();
            tracing::debug!(
                cleanups = c.cleanups,
                failed = c.failed_cleanups,
                "dead-node cleanup"
            );
        }
        Err(e) => tracing::warn!("dead-node cleanup skipped: {e}"),
    }
}

type OsArg = std::ffi::OsString;

/// The supervisor's name of the run's `fuzzyloc-hw record`.
const RECORDER: &str = "fuzzyloc-hw-record";

struct RemoveDirOnDrop(PathBuf);
impl Drop for RemoveDirOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hw_and_emu_arguments_follow_the_scenario() {
        let s = BenchScenario::resolve("basement").unwrap();
        let a = hw_args("r1", &s, Path::new("/d/lms0"), Path::new("/d/enc0"));
        let after = |flag: &str| a[a.iter().position(|x| x == flag).unwrap() + 1].clone();
        assert_eq!(a[0], "run");
        assert_eq!(after("--root"), "r1");
        assert_eq!(after("--laser-port"), "/d/lms0");
        assert_eq!(after("--variant"), "180/0.5");
        assert_eq!(after("--odometry"), "rflex");
        assert_eq!(after("--ticks-per-deg"), 37000f64.to_radians().to_string());
        assert_eq!(after("--mount"), "0.2");
        assert_eq!(variant_arg(100, 25), "100/0.25");
        assert_eq!(variant_arg(180, 100), "180/1");
        let e = emu_args(
            "r1",
            Path::new("/o/scenario.toml"),
            &s,
            Path::new("/d/lms0"),
            Path::new("/d/enc0"),
        );
        assert_eq!(
            e,
            [
                "--scenario",
                "/o/scenario.toml",
                "--root",
                "r1",
                "--lms",
                "/d/lms0",
                "--encoders",
                "/d/enc0"
            ]
        );
        let r = record_args("r1", &s, Path::new("/o/run.log.gz"));
        assert_eq!(
            r,
            [
                "record",
                "--root",
                "r1",
                "--carmen",
                "/o/run.log.gz",
                "--mount",
                "0.2,0,0",
                "--force",
                "--json"
            ]
        );
        let d = daemon_config("r1", &s);
        assert!(
            d.contains("root = \"r1\"")
                && d.contains("map = \"basement\"")
                && d.contains("x_m = 0.2")
        );
    }

    /// The run has drained only with a hw status taken after the emulator exited that shows
    /// the laser down, a daemon that accounted for every scan it published, and the pose of
    /// the daemon's last scan.
    #[test]
    fn the_run_drains_on_final_counts_not_on_time() {
        let exit_ns = 50_000_000_000;
        let hw = HwStatus {
            stamp_ns: exit_ns + 1,
            scans_published: 532,
            dropped: 2,
            devices: fuzzyloc_shm::HW_DEVICE_ODOMETRY,
            ..HwStatus::default()
        };
        let daemon = DaemonStatus {
            scans_processed: 529,
            scans_skipped: 2,
            scans_rejected: 1,
            ..DaemonStatus::default()
        };
        assert!(drained(Some(&hw), Some(&daemon), 529, exit_ns));
        // Not yet: a status from before the exit, or with the laser still streaming (scans of
        // the link may still be on their way through the hw process).
        let before = HwStatus {
            stamp_ns: exit_ns,
            ..hw
        };
        assert!(!drained(Some(&before), Some(&daemon), 529, exit_ns));
        let streaming = HwStatus {
            devices: HW_DEVICE_LASER,
            ..hw
        };
        assert!(!drained(Some(&streaming), Some(&daemon), 529, exit_ns));
        // The daemon one scan behind, or the bench one pose behind.
        let behind = DaemonStatus {
            scans_processed: 528,
            ..daemon
        };
        assert!(!drained(Some(&hw), Some(&behind), 529, exit_ns));
        assert!(!drained(Some(&hw), Some(&daemon), 528, exit_ns));
        assert!(!drained(None, Some(&daemon), 529, exit_ns));
        assert!(!drained(Some(&hw), None, 529, exit_ns));
    }

    #[test]
    fn utc_timestamps_have_the_folder_format() {
        let t = utc_timestamp();
        assert_eq!(t.len(), 15);
        assert_eq!(&t[8..9], "-");
        assert!(t[..8]
            .chars()
            .chain(t[9..].chars())
            .all(|c| c.is_ascii_digit()));
        assert!(t.starts_with("20"));
    }
}
