//! `fuzzyloc-hw record` writes what is published on a root as a CARMEN log
//! that reads back (and replays) with the same ranges, poses and stamps; SIGINT leaves a
//! complete, readable file; the size limit stops the recording with a clear message and a
//! file within the limit. The test publishes in lockstep with the recorder's debug lines (one
//! scan, then wait until it is written), so no scan is lost to a full queue on a slow machine.
//! Wall clock only as a watchdog.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use fuzzyloc_carmen::{CarmenLog, ReadConfig};
use fuzzyloc_core::geometry::{wrap_angle, Pose2};
use fuzzyloc_hw::publish::{OdometryKind, OdometryPublisher, ScanPublisher, TruthPublisher};
use fuzzyloc_shm::iceoryx2::prelude::SignalHandlingMode;
use fuzzyloc_shm::services::{self, Root};

const WATCHDOG: Duration = Duration::from_secs(60);

struct Proc {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
    stdout: Option<std::process::ChildStdout>,
}

impl Proc {
    fn spawn(args: &[&str]) -> Proc {
        let mut child = Command::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
            .args(args)
            .env("RUST_LOG", "info,fuzzyloc_hw=debug")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn fuzzyloc-hw");
        let (tx, lines) = mpsc::channel();
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        let stdout = child.stdout.take();
        Proc {
            child,
            lines,
            seen: Vec::new(),
            stdout,
        }
    }

    /// Waits (under the watchdog) for a stderr line containing one of `needles`; its index.
    fn wait_any(&mut self, needles: &[&str]) -> usize {
        let end = Instant::now() + WATCHDOG;
        while Instant::now() < end {
            match self.lines.recv_timeout(Duration::from_millis(100)) {
                Ok(l) => {
                    let hit = needles.iter().position(|n| l.contains(n));
                    self.seen.push(l);
                    if let Some(i) = hit {
                        return i;
                    }
                }
                // The stream ends when the process exits: nothing more can come.
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
        }
        let _ = self.child.kill();
        panic!("watchdog: none of {needles:?} in {:#?}", self.seen);
    }

    fn wait_exit(&mut self) -> (ExitStatus, String) {
        let end = Instant::now() + WATCHDOG;
        while Instant::now() < end {
            if let Some(s) = self.child.try_wait().unwrap() {
                while let Ok(l) = self.lines.recv_timeout(Duration::from_millis(200)) {
                    self.seen.push(l);
                }
                let mut out = String::new();
                if let Some(mut o) = self.stdout.take() {
                    std::io::Read::read_to_string(&mut o, &mut out).unwrap();
                }
                return (s, out);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        panic!("watchdog: still running; stderr {:#?}", self.seen);
    }

    fn stderr(&self) -> String {
        self.seen.join("\n")
    }
}

fn root(tag: &str) -> String {
    format!("rec{tag}{}", std::process::id())
}

/// The known samples of scan `k` (1-based): stamp, ranges (every 7th beam no return), odometry
/// (heading unwrapped past ±π, as the hw publishes it) and truth.
struct Known {
    stamp_ns: u64,
    ranges_m: Vec<f32>,
    odometry: Pose2,
    truth: Pose2,
}

fn known(k: u64, n_beams: usize) -> Known {
    let kf = k as f64;
    Known {
        // A monotonic clock some hours after boot, 13.3 ms apart (75 Hz).
        stamp_ns: 12_345_678_901_234 + k * 13_333_337,
        ranges_m: (0..n_beams)
            .map(|i| {
                if (i + k as usize).is_multiple_of(7) {
                    f32::NAN
                } else {
                    0.5 + ((i * 37 + k as usize * 11) % 7000) as f32 * 0.001
                }
            })
            .collect(),
        odometry: Pose2::new(0.1 * kf, -0.02 * kf, 0.4 * kf),
        truth: Pose2::new(3.0 + 0.1 * kf, 2.0, wrap_angle(0.1 + 0.4 * kf)),
    }
}

struct Publishers {
    _node: fuzzyloc_shm::iceoryx2::prelude::Node<services::Ipc>,
    scan: ScanPublisher,
    odometry: OdometryPublisher,
    truth: TruthPublisher,
}

fn publishers(root: &str) -> Publishers {
    let node = services::create_node_with("record-test", SignalHandlingMode::Disabled).unwrap();
    let root = Root::new(root).unwrap();
    Publishers {
        scan: ScanPublisher::new(&node, &root).unwrap(),
        odometry: OdometryPublisher::new(&node, &root, OdometryKind::Sim, 1.0).unwrap(),
        truth: TruthPublisher::new(&node, &root).unwrap(),
        _node: node,
    }
}

impl Publishers {
    /// Odometry (and truth) first, then the scan: the recorder then has both at the scan.
    fn publish(&mut self, s: &Known, with_truth: bool) -> u64 {
        self.odometry
            .publish_cumulative(s.stamp_ns, s.odometry, (0.0, 0.0), 0.0, 0.0)
            .unwrap();
        if with_truth {
            self.truth.publish(s.stamp_ns, 0, s.truth).unwrap();
        }
        let inc = 0.5f64.to_radians();
        let n = s.ranges_m.len();
        self.scan
            .publish(
                s.stamp_ns,
                -inc * (n - 1) as f64 / 2.0,
                inc,
                8.0,
                &s.ranges_m,
            )
            .unwrap()
    }
}

fn read(path: &Path) -> CarmenLog {
    let log = CarmenLog::read_file(path, &ReadConfig::default()).expect("a readable log");
    assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
    log
}

#[test]
fn a_recorded_log_reads_back_with_the_published_ranges_poses_and_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run.log.gz");
    let r = root("trip");
    let n = 12u64;
    let mut rec = Proc::spawn(&[
        "record",
        "--root",
        &r,
        "--carmen",
        out.to_str().unwrap(),
        "--mount",
        "0.2,-0.05,6",
        "--max-scans",
        &n.to_string(),
        "--json",
    ]);
    rec.wait_any(&["recording fuzzyloc/"]);
    let mut p = publishers(&r);
    let samples: Vec<Known> = (1..=n).map(|k| known(k, 361)).collect();
    for s in &samples {
        let seq = p.publish(s, true);
        rec.wait_any(&[&format!("scan {seq} written")]);
    }
    let (status, json) = rec.wait_exit();
    assert_eq!(status.code(), Some(0), "{}", rec.stderr());
    let j: serde_json::Value = serde_json::from_str(json.trim()).expect("--json summary");
    assert_eq!(j["stopped"], "max_scans");
    assert_eq!(j["scans"], n);
    assert_eq!(j["scans_with_truth"], n);
    assert_eq!(j["scans_missed"], 0);

    let log = read(&out);
    assert_eq!(log.scans.len(), n as usize);
    assert_eq!(log.param("fuzzyloc_robot_pose"), Some("truth"));
    let m = log.laser_mount;
    assert!(
        (m.x_m - 0.2).abs() < 1e-9 && (m.y_m + 0.05).abs() < 1e-9,
        "{m:?}"
    );
    // 6 degrees on the command line, radians in the log.
    assert!((m.heading_rad - 6f64.to_radians()).abs() < 1e-9, "{m:?}");
    for (ls, s) in log.scans.iter().zip(&samples) {
        // Stamps: seconds with the shortest round-trip digits, back to the nanosecond.
        assert_eq!(ls.scan.stamp_ns, s.stamp_ns);
        assert_eq!(ls.scan.ranges_m.len(), 361);
        assert!((ls.scan.increment_rad - 0.5f64.to_radians()).abs() < 1e-15);
        for (i, (&got, &want)) in ls.scan.ranges_m.iter().zip(&s.ranges_m).enumerate() {
            if want.is_nan() {
                assert!(!ls.scan.valid[i], "beam {i} should be no return");
            } else {
                assert!(ls.scan.valid[i] && got == want, "beam {i}: {got} vs {want}");
            }
        }
        assert_eq!(ls.truth, Some(s.truth));
        let o = log.odometry[ls.last_odom.expect("an ODOM before every scan")].pose;
        let want = s.odometry;
        assert!(
            o.x_m == want.x_m
                && o.y_m == want.y_m
                && (o.heading_rad - wrap_angle(want.heading_rad)).abs() < 1e-12,
            "{o:?} vs {want:?}"
        );
    }

    // The replay takes the recorded log as it takes any other.
    let mut replay = Proc::spawn(&[
        "replay",
        "--root",
        &root("trip-replay"),
        "--carmen",
        out.to_str().unwrap(),
        "--max",
        "--max-gap-ms",
        "0",
        "--startup-delay-s",
        "0",
    ]);
    let (status, _) = replay.wait_exit();
    assert_eq!(status.code(), Some(0), "{}", replay.stderr());
    assert!(
        replay.stderr().contains(&format!("replayed {n} scans")),
        "{}",
        replay.stderr()
    );
}

#[test]
fn sigint_leaves_a_complete_readable_log() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cut.log.gz");
    let r = root("int");
    let mut rec = Proc::spawn(&["record", "--root", &r, "--carmen", out.to_str().unwrap()]);
    rec.wait_any(&["recording fuzzyloc/"]);
    let mut p = publishers(&r);
    // No truth: each scan waits for the hold, then goes out with its odometry as robot pose.
    for k in 1..=3 {
        let seq = p.publish(&known(k, 181), false);
        rec.wait_any(&[&format!("scan {seq} written")]);
    }
    // Two more that are still held when the signal comes: they are written, not lost.
    p.publish(&known(4, 181), false);
    p.publish(&known(5, 181), false);
    std::thread::sleep(Duration::from_millis(50));
    unsafe { libc::kill(rec.child.id() as i32, libc::SIGINT) };
    let (status, _) = rec.wait_exit();
    assert_eq!(status.code(), Some(0), "{}", rec.stderr());
    assert!(
        rec.stderr().contains("stopped (signal)"),
        "{}",
        rec.stderr()
    );
    // A truncated gzip stream would fail to read: the trailer was written.
    let log = read(&out);
    assert!((3..=5).contains(&log.scans.len()), "{}", log.scans.len());
    assert_eq!(log.param("fuzzyloc_robot_pose"), Some("odometry"));
    let first = &log.scans[0];
    assert_eq!(
        first.truth,
        Some(known(1, 181).odometry)
            .map(|p| { Pose2::new(p.x_m, p.y_m, wrap_angle(p.heading_rad)) })
    );
}

#[test]
fn the_size_limit_stops_the_recording_with_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("small.log");
    let r = root("size");
    let limit_bytes = 20_000;
    let mut rec = Proc::spawn(&[
        "record",
        "--root",
        &r,
        "--carmen",
        out.to_str().unwrap(),
        "--max-mb",
        "0.02",
        "--json",
    ]);
    rec.wait_any(&["recording fuzzyloc/"]);
    let mut p = publishers(&r);
    let mut written = 0;
    for k in 1..=100 {
        let seq = p.publish(&known(k, 361), true);
        match rec.wait_any(&[&format!("scan {seq} written"), "size limit reached"]) {
            0 => written += 1,
            _ => break,
        }
    }
    let (status, json) = rec.wait_exit();
    let err = rec.stderr();
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(
        err.contains("size limit reached") && err.contains("raise --max-mb"),
        "{err}"
    );
    let j: serde_json::Value = serde_json::from_str(json.trim()).unwrap();
    assert_eq!(j["stopped"], "size_limit");
    let size = std::fs::metadata(&out).unwrap().len();
    assert!(size <= limit_bytes, "{size} bytes");
    assert_eq!(j["bytes"], size);
    // Every line whole: the refused scan left nothing behind.
    let log = read(&out);
    assert!(written >= 2, "{written}");
    assert_eq!(log.scans.len(), written);
}
