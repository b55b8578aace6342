//! `fuzzyloc-hw replay` end to end: a CARMEN log written by the project (ray-cast scans in the
//! built-in office) is replayed over real iceoryx2; subscribers see exactly the log's scans,
//! truth and odometry, and `fuzzylocd` localizes on it. Watchdogs only, no timing assertions.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use fuzzyloc_carmen::{CarmenLog, CarmenWriter, ReadConfig};
use fuzzyloc_core::geometry::{angle_diff, Point2, Pose2};
use fuzzyloc_core::map::builtin;
use fuzzyloc_e2e::{
    daemon_config, synth, unique_root, workspace_bin, Observer, Proc, Scratch, WATCHDOG,
};
use fuzzyloc_shm::services;

/// A drive along the office corridor: 361-beam FLASER scans every 0.1 m from a laser mounted
/// `synth::LASER_X_M` ahead of the robot centre, ODOM lines equal to the true pose.
fn office_log(n_max: usize) -> String {
    let office = builtin("office").expect("office");
    let mount = Pose2::new(synth::LASER_X_M, 0.0, 0.0);
    let path: [(f64, f64); 3] = [(2.0, 4.85), (10.0, 4.85), (10.5, 3.0)];
    let inc = 0.5f64.to_radians();
    let mut w = CarmenWriter::new();
    w.param(
        "robot_frontlaser_offset",
        &synth::LASER_X_M.to_string(),
        0.0,
    );
    let mut t = 0.0;
    let mut n = 0;
    'outer: for seg in path.windows(2) {
        let (dx, dy) = (seg[1].0 - seg[0].0, seg[1].1 - seg[0].1);
        let steps = (dx.hypot(dy) / 0.1).round() as usize;
        for s in 0..steps {
            if n == n_max {
                break 'outer;
            }
            let f = s as f64 / steps as f64;
            let pose = Pose2::new(seg[0].0 + f * dx, seg[0].1 + f * dy, dy.atan2(dx));
            let laser = pose.compose(&mount);
            let ranges: Vec<f32> = (0..361)
                .map(|i| {
                    let a = laser.heading_rad - std::f64::consts::FRAC_PI_2 + i as f64 * inc;
                    office
                        .cast_ray(Point2::new(laser.x_m, laser.y_m), a, 30.0, true)
                        .map_or(81.91, |r| r as f32)
                })
                .collect();
            t += 0.1;
            w.odom(&pose, 0.5, 0.0, t);
            // FLASER's first pose is the laser's, its second the robot's.
            w.flaser(&ranges, &laser, &pose, t + 0.01);
            n += 1;
        }
    }
    w.into_string()
}

fn replay(log: &Path, root: &str, extra: &[&str]) -> Proc {
    let mut cmd = Command::new(workspace_bin("fuzzyloc-hw", "fuzzyloc-hw"));
    cmd.arg("replay")
        .arg("--carmen")
        .arg(log)
        .args(["--root", root])
        .args(extra);
    Proc::spawn("fuzzyloc-hw replay", cmd)
}

#[test]
fn replay_publishes_the_logs_scans_truth_and_odometry() {
    let dir = Scratch::new();
    let n = 40;
    let text = office_log(n);
    let path = dir.write("office.log", &text);
    let log = CarmenLog::from_bytes(text.as_bytes(), "office.log", &ReadConfig::default()).unwrap();
    assert_eq!(log.scans.len(), n);

    let root = unique_root("replay");
    let r = fuzzyloc_shm::Root::new(&root).unwrap();
    let node = services::create_node("e2e-replay-test").unwrap();
    let scans = services::scan(&node, &r)
        .unwrap()
        .subscriber(Some(16))
        .unwrap();
    let truth = services::truth(&node, &r)
        .unwrap()
        .subscriber(Some(16))
        .unwrap();
    let odo = services::odometry(&node, &r)
        .unwrap()
        .subscriber(Some(16))
        .unwrap();
    let mut proc = replay(
        &path,
        &root,
        &["--max", "--max-gap-ms", "20", "--startup-delay-s", "1"],
    );

    let (mut got_scans, mut got_truth, mut got_odo) = (Vec::new(), Vec::new(), Vec::new());
    let until = Instant::now() + WATCHDOG;
    while got_truth.len() < n && Instant::now() < until {
        while let Ok(Some(s)) = scans.subscriber.receive() {
            got_scans.push((
                s.seq,
                s.ranges().to_vec(),
                s.start_angle_rad,
                s.increment_rad,
            ));
        }
        while let Ok(Some(t)) = truth.subscriber.receive() {
            got_truth.push(*t);
        }
        while let Ok(Some(o)) = odo.subscriber.receive() {
            got_odo.push(*o);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let status = proc
        .wait_timeout(WATCHDOG)
        .expect("replay exits at the end of the log");
    assert!(status.success(), "replay failed: {}", proc.stderr_text());
    assert_eq!(got_scans.len(), n, "scans received");
    assert_eq!(got_truth.len(), n, "truth samples received");
    assert_eq!(got_odo.len(), n, "odometry samples received");
    for (k, ((seq, ranges, start, inc), t)) in got_scans.iter().zip(&got_truth).enumerate() {
        let s = &log.scans[k];
        assert_eq!(*seq, k as u64 + 1);
        assert_eq!(
            (*start, *inc),
            (s.scan.start_angle_rad, s.scan.increment_rad)
        );
        for (i, (&a, &b)) in ranges.iter().zip(&s.scan.ranges_m).enumerate() {
            if s.scan.valid[i] {
                assert_eq!(a, b, "scan {k} beam {i}");
            } else {
                assert!(
                    a.is_nan(),
                    "scan {k} beam {i}: no-return must be NaN, got {a}"
                );
            }
        }
        let p = s.truth.unwrap();
        assert_eq!(t.scan_seq, *seq);
        assert_eq!((t.x_m, t.y_m, t.heading_rad), (p.x_m, p.y_m, p.heading_rad));
    }
    // Odometry: consecutive cumulative poses move like the log's derived odometry.
    for k in 1..n {
        let (a, b) = (&got_odo[k - 1], &got_odo[k]);
        let got = Pose2::new(a.x_m, a.y_m, a.heading_rad).between(&Pose2::new(
            b.x_m,
            b.y_m,
            b.heading_rad,
        ));
        let want = log.derived_displacement(k - 1, k);
        assert!(
            (got.x_m - want.dx_m).abs() < 1e-9 && (got.y_m - want.dy_m).abs() < 1e-9,
            "odometry {k}"
        );
        assert!(angle_diff(got.heading_rad, want.dtheta_rad).abs() < 1e-9);
        assert!(b.stamp_ns > a.stamp_ns);
    }
}

#[test]
fn fuzzylocd_localizes_on_a_replayed_log() {
    let dir = Scratch::new();
    let text = office_log(usize::MAX);
    let path = dir.write("office.log", &text);
    let log = CarmenLog::from_bytes(text.as_bytes(), "office.log", &ReadConfig::default()).unwrap();
    let root = unique_root("replay-daemon");
    let mut daemon = Proc::daemon(&dir.write("d.toml", &daemon_config(&root, "")));
    let obs = Observer::new(&root);
    let mut replayer = replay(&path, &root, &["--rate", "2", "--startup-delay-s", "2"]);
    // The truth of each scan, by the scan's seq (the replay publishes scans in log order).
    let truth_of = |seq: u64| log.scans.get(seq.checked_sub(1)? as usize)?.truth;
    let mut last = None;
    let hit = obs.next_pose_where(WATCHDOG, |p| {
        last = Some(*p);
        let Some(t) = truth_of(p.scan_seq) else {
            return false;
        };
        let err_m = (p.x_m - t.x_m).hypot(p.y_m - t.y_m);
        p.is_localized() && err_m < 0.3 && angle_diff(p.heading_rad, t.heading_rad).abs() < 0.1
    });
    assert!(
        daemon.try_status().is_none(),
        "daemon died: {}",
        daemon.stderr_text()
    );
    let p = hit.unwrap_or_else(|| {
        panic!(
            "never localized on the replay; last pose {last:?}\nreplay: {}",
            replayer.stderr_text()
        )
    });
    assert!(p.odometry_seq > 0, "odometry reached the daemon");
    let status = replayer.wait_timeout(WATCHDOG).expect("replay ends");
    assert!(status.success(), "{}", replayer.stderr_text());
}
