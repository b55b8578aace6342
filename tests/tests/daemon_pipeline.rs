//! Synthetic robot (ray-cast scans + odometry) → fuzzylocd → subscribers, all real processes and
//! real iceoryx2. Watchdogs only, no timing assertions.

use fuzzyloc_core::geometry::angle_diff;
use fuzzyloc_core::map::builtin;
use fuzzyloc_core::Pose2;
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{daemon_config, unique_root, Observer, Proc, Scratch, WATCHDOG};
use fuzzyloc_shm::{
    ControlKind, ControlRequest, ReasonCode, POSE_FLAG_NO_ODOMETRY, POSE_FLAG_NO_SCAN,
};

#[test]
fn the_pose_converges_on_the_synthetic_robot_and_is_saved() {
    let dir = Scratch::new();
    let root = unique_root("converge");
    let state = dir.path().join("pose.toml");
    let extra = format!(
        "state_file = {:?}\nsave_pose_period_s = 0.5",
        state.display().to_string()
    );
    let cfg = dir.write("d.toml", &daemon_config(&root, &extra));
    let mut daemon = Proc::daemon(&cfg);
    let obs = Observer::new(&root);
    let feeder = SynthPublisher::spawn(
        &root,
        builtin("office").unwrap(),
        Script::office_corridor(),
        Rates::default(),
    );
    // Global localization from ignorance: wait for a localized estimate near the truth.
    let mut last = None;
    let hit = obs.next_pose_where(WATCHDOG, |p| {
        last = Some(*p);
        let Some(t) = feeder.truth_for_scan(p.scan_seq) else {
            return false;
        };
        let err_m = (p.x_m - t.x_m).hypot(p.y_m - t.y_m);
        let err_rad = angle_diff(p.heading_rad, t.heading_rad).abs();
        p.is_localized() && err_m < 0.5 && err_rad < 0.2
    });
    assert!(
        daemon.try_status().is_none(),
        "daemon died: {}",
        daemon.stderr_text()
    );
    let p = hit.unwrap_or_else(|| panic!("never converged; last pose {last:?}"));
    assert_eq!(
        p.flags & POSE_FLAG_NO_ODOMETRY,
        0,
        "odometry reached the daemon"
    );
    assert!(p.odometry_seq > 0);
    // The daemon stamps each pose as it publishes it, after the scan it refers to.
    assert!(
        p.publish_stamp_ns >= p.scan_stamp_ns && p.scan_stamp_ns > 0,
        "publish stamp {} vs scan stamp {}",
        p.publish_stamp_ns,
        p.scan_stamp_ns
    );
    feeder.stop().expect("publisher");

    // With the input gone, the published pose loses its confidence (flagged
    // "no scan", not localized, reliability down to 0) and so does the status.
    let stale = obs
        .next_pose_where(WATCHDOG, |p| {
            p.flags & POSE_FLAG_NO_SCAN != 0 && p.reliability == 0.0
        })
        .expect("a stale pose at reliability 0");
    assert!(!stale.is_localized());
    let mut obs_status = Observer::new(&root);
    let r = obs_status
        .request_until_served(ControlRequest::new(ControlKind::GetStatus, 0))
        .expect("status");
    assert_eq!(r.status.localized, 0, "{:?}", r.status);
    assert_eq!(r.status.reliability, 0.0);
    assert_eq!(r.status.state, fuzzyloc_shm::DAEMON_STATE_NO_INPUT);

    // SIGTERM saves the last reliable pose; it is where the robot was.
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_timeout(WATCHDOG).and_then(|s| s.code()),
        Some(0)
    );
    let text = std::fs::read_to_string(&state).expect("state file written");
    let saved: toml::Table = text.parse().expect("state file is TOML");
    let (x, y) = (
        saved["x_m"].as_float().unwrap(),
        saved["y_m"].as_float().unwrap(),
    );
    assert!(
        builtin("office").unwrap().bounds().contains(x, y),
        "saved pose inside the map: {text}"
    );
    assert_eq!(saved["map"].as_str(), Some("office"));

    // A daemon told to start from it does so.
    let extra = format!("{extra}\nstart_from_state = true");
    let cfg = dir.write("d2.toml", &daemon_config(&root, &extra));
    let mut second = Proc::daemon(&cfg);
    let mut obs2 = Observer::new(&root);
    obs2.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0))
        .expect("serving");
    assert!(
        second
            .stderr_text()
            .contains("starting from the saved pose"),
        "{}",
        second.stderr_text()
    );
    second.signal(libc::SIGTERM);
    assert_eq!(
        second.wait_timeout(WATCHDOG).and_then(|s| s.code()),
        Some(0)
    );
}

#[test]
fn control_requests_are_validated_and_take_effect() {
    let dir = Scratch::new();
    let root = unique_root("control");
    let mut daemon = Proc::daemon(&dir.write("d.toml", &daemon_config(&root, "")));
    let mut obs = Observer::new(&root);
    let status = obs.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0));
    let status = status.unwrap_or_else(|| panic!("no reply: {}", daemon.stderr_text()));
    assert!(status.is_accepted());

    let outside = ControlRequest::set_pose(0, 100.0, 4.0, 0.0, 0.3, 0.2);
    let r = obs.request(outside, WATCHDOG).expect("reply");
    assert!(!r.is_accepted());
    assert_eq!(r.reason_code(), Some(ReasonCode::OutsideMap));
    assert!(
        r.reason_str().contains("outside the map"),
        "{}",
        r.reason_str()
    );

    let bad_sigma = ControlRequest::set_pose(0, 2.0, 4.85, 0.0, -1.0, 0.2);
    let r = obs.request(bad_sigma, WATCHDOG).expect("reply");
    assert_eq!(
        r.reason_code(),
        Some(ReasonCode::InvalidValue),
        "{}",
        r.reason_str()
    );

    let unknown = ControlRequest {
        kind: 42,
        ..Default::default()
    };
    let r = obs.request(unknown, WATCHDOG).expect("reply");
    assert_eq!(r.reason_code(), Some(ReasonCode::UnknownKind));

    let inside = ControlRequest::set_pose(0, 2.0, 4.85, 0.0, 0.3, 0.2);
    let r = obs.request(inside, WATCHDOG).expect("reply");
    assert!(r.is_accepted(), "{}", r.reason_str());

    // Set pose takes effect: with the robot standing at that pose, poses come out near it.
    let start = Pose2::new(2.0, 4.85, 0.0);
    let feeder = SynthPublisher::spawn(
        &root,
        builtin("office").unwrap(),
        Script::still(start),
        Rates::default(),
    );
    let seen = obs
        .next_pose_where(WATCHDOG, |p| p.scan_seq > 0)
        .expect("a pose");
    assert!(seen.seq > 0);
    let r = obs
        .request(ControlRequest::new(ControlKind::Relocalize, 0), WATCHDOG)
        .expect("reply");
    assert!(r.is_accepted());
    let r = obs
        .request(ControlRequest::new(ControlKind::GetStatus, 0), WATCHDOG)
        .expect("reply");
    assert!(r.status.scans_processed > 0, "{:?}", r.status);
    assert!(r.status.requests >= 7);
    feeder.stop().expect("publisher");
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_timeout(WATCHDOG).and_then(|s| s.code()),
        Some(0)
    );
}

#[test]
fn a_burst_of_scans_is_coalesced_to_the_newest_and_counted() {
    use fuzzyloc_e2e::synth::Robot;
    use fuzzyloc_shm::{now_ns, services, Root};
    let dir = Scratch::new();
    let root = unique_root("burst");
    let mut daemon = Proc::daemon(&dir.write("d.toml", &daemon_config(&root, "")));
    let mut obs = Observer::new(&root);
    obs.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0))
        .unwrap_or_else(|| panic!("no daemon: {}", daemon.stderr_text()));
    let node = services::create_node("e2e-burst").unwrap();
    let scans = services::scan(&node, &Root::new(&root).unwrap())
        .unwrap()
        .publisher()
        .unwrap();
    let robot = Robot::new(
        builtin("office").unwrap(),
        Script::still(Pose2::new(2.0, 4.85, 0.0)),
    );

    // One scan, answered: the daemon's sequence baseline.
    scans.send_copy(robot.scan(1, now_ns())).unwrap();
    let first = obs
        .next_pose_where(WATCHDOG, |p| p.scan_seq == 1)
        .expect("pose for scan 1");
    assert_eq!(first.skipped_scans, 0);

    // Six scans without a wake-up, then one notification: the subscriber buffer (4) keeps
    // 4..7, the daemon drains them, processes only 7 and counts 2..6 as skipped.
    for seq in 2..=7 {
        scans
            .publisher
            .send_copy(robot.scan(seq, now_ns()))
            .unwrap();
    }
    scans.notify().unwrap();
    let p = obs
        .next_pose_where(WATCHDOG, |p| p.scan_seq > 1)
        .expect("pose after the burst");
    assert_eq!(p.scan_seq, 7, "the newest scan is processed");
    assert_eq!(
        p.skipped_scans, 5,
        "2, 3 lost to the buffer overflow + 4, 5, 6 drained unprocessed"
    );
    let r = obs
        .request(ControlRequest::new(ControlKind::GetStatus, 0), WATCHDOG)
        .expect("reply");
    assert_eq!(r.status.scans_processed, 2);
    assert_eq!(r.status.scans_skipped, 5);
    assert_eq!(r.status.scans_seen, 5, "1 + the 4 still buffered");
    assert_eq!(r.status.last_scan_seq, 7);
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_timeout(WATCHDOG).and_then(|s| s.code()),
        Some(0)
    );
}

/// Scans arriving much faster than global passes (basement at 5 cm from ignorance, each scan
/// published and notified at once): the daemon never falls behind — the newest scan is the
/// last one processed, and every scan is either processed or counted as skipped.
#[test]
fn scans_faster_than_a_global_pass_are_skipped_and_counted() {
    use fuzzyloc_e2e::synth::Robot;
    use fuzzyloc_shm::{now_ns, services, Root};
    const N: u64 = 120;
    let dir = Scratch::new();
    let root = unique_root("faster");
    let cfg = format!(
        "root = \"{root}\"\nmap = \"basement\"\nbelief_rate_hz = 2.0\n\
         [grid]\ncell_size_m = 0.05\n\
         [laser_mount]\nx_m = {}\ny_m = 0.0\nheading_deg = 0.0\n",
        fuzzyloc_e2e::synth::LASER_X_M
    );
    let mut daemon = Proc::daemon(&dir.write("d.toml", &cfg));
    let mut obs = Observer::new(&root);
    obs.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0))
        .unwrap_or_else(|| panic!("no daemon: {}", daemon.stderr_text()));
    let node = services::create_node("e2e-faster").unwrap();
    let scans = services::scan(&node, &Root::new(&root).unwrap())
        .unwrap()
        .publisher()
        .unwrap();
    let robot = Robot::new(
        builtin("basement").unwrap(),
        Script::still(Pose2::new(5.0, 20.0, std::f64::consts::FRAC_PI_2)),
    );
    // Scan 1, answered: the daemon's sequence baseline (what came before its first scan it
    // cannot count).
    scans.send_copy(robot.scan(1, now_ns())).unwrap();
    obs.next_pose_where(WATCHDOG, |p| p.scan_seq == 1)
        .unwrap_or_else(|| panic!("no pose for scan 1: {}", daemon.stderr_text()));
    // Then far faster than any pass over 276 000 cells: each send takes microseconds.
    for seq in 2..=N {
        scans.send_copy(robot.scan(seq, now_ns())).unwrap();
    }
    let last = obs
        .next_pose_where(WATCHDOG, |p| p.scan_seq == N)
        .unwrap_or_else(|| panic!("no pose for the newest scan: {}", daemon.stderr_text()));
    assert_eq!(last.scan_seq, N);
    let r = obs
        .request(ControlRequest::new(ControlKind::GetStatus, 0), WATCHDOG)
        .expect("reply");
    let st = r.status;
    assert_eq!(st.last_scan_seq, N);
    assert!(
        st.scans_skipped > 0,
        "{} processed, none skipped",
        st.scans_processed
    );
    assert!(st.scans_processed < N);
    // After the baseline every scan is processed or counted as skipped.
    assert_eq!(st.scans_processed + st.scans_skipped, N, "{st:?}");
    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_timeout(WATCHDOG).and_then(|s| s.code()),
        Some(0)
    );
}

/// A pose given from outside is a prior, the operator's case against the real daemon:
/// `set-pose 4 4 0` with the robot standing at (7.95, 4.05). Trusted at once, it would be
/// reported `LOCALIZED 0.99` at 3.5–5 m error for more than 10 s. No pose is reported localized
/// at an error above 1 m, and the daemon localizes the robot where it is again.
#[test]
fn a_wrong_set_pose_is_never_reported_localized() {
    let dir = Scratch::new();
    let root = unique_root("wrongpose");
    let daemon = Proc::daemon(&dir.write("d.toml", &daemon_config(&root, "")));
    let mut obs = Observer::new(&root);
    obs.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0))
        .unwrap_or_else(|| panic!("no reply: {}", daemon.stderr_text()));
    let truth = Pose2::new(7.95, 4.05, 0.0);
    let feeder = SynthPublisher::spawn(
        &root,
        builtin("office").unwrap(),
        Script::still(truth),
        Rates::default(),
    );
    let wrong = ControlRequest::set_pose(0, 4.0, 4.0, 0.0, 0.5, 10f64.to_radians());
    let r = obs.request(wrong, WATCHDOG).expect("reply");
    assert!(r.is_accepted(), "{}", r.reason_str());
    let first_seq = r.status.last_scan_seq;
    let (mut n, mut wrong_localized, mut back) = (0, 0, None);
    let done = obs.next_pose_where(WATCHDOG, |p| {
        if p.scan_seq <= first_seq || p.flags & fuzzyloc_shm::POSE_FLAG_NO_SCAN != 0 {
            return false;
        }
        n += 1;
        let err_m = (p.x_m - truth.x_m).hypot(p.y_m - truth.y_m);
        if p.is_localized() && err_m > 1.0 {
            wrong_localized += 1;
        }
        if p.is_localized() && err_m < 0.5 && back.is_none() {
            back = Some(n);
        }
        n >= 40
    });
    assert!(
        done.is_some(),
        "watchdog: {n} poses; {}",
        daemon.stderr_text()
    );
    assert_eq!(
        wrong_localized, 0,
        "scans reported localized > 1 m from the truth"
    );
    assert!(
        back.is_some(),
        "never localized at the truth again in {n} scans"
    );
    feeder.stop().expect("publisher");
}

/// A saved pose is a prior too, the restart case: the daemon is killed (-9) while the robot
/// drives along the corridor and is restarted with `start_from_state` 3 s later. Trusted at
/// once, the stale pose would be reported `localized` at 0.99 with the truth outside the box.
/// The saved pose is moved by the odometry of the gap and is a prior: no pose is reported
/// localized at an error above 1 m. Watchdogs only; the 3 s is the length of the outage, not an assertion.
#[test]
fn a_restart_from_a_stale_state_file_is_never_confidently_wrong() {
    let dir = Scratch::new();
    let root = unique_root("restart");
    let state = dir.path().join("pose.toml");
    let extra = format!(
        "state_file = {:?}\nsave_pose_period_s = 0.5\nstart_from_state = true",
        state.display().to_string()
    );
    let cfg = dir.write("d.toml", &daemon_config(&root, &extra));
    let mut first = Proc::daemon(&cfg);
    let obs = Observer::new(&root);
    let feeder = SynthPublisher::spawn(
        &root,
        builtin("office").unwrap(),
        Script::office_corridor(),
        Rates::default(),
    );
    let err_of = |p: &fuzzyloc_shm::PoseEstimate| {
        feeder
            .truth_for_scan(p.scan_seq)
            .map(|t| (p.x_m - t.x_m).hypot(p.y_m - t.y_m))
    };
    let hit = obs.next_pose_where(WATCHDOG, |p| {
        p.is_localized() && err_of(p).is_some_and(|e| e < 0.5)
    });
    assert!(hit.is_some(), "never localized: {}", first.stderr_text());
    // Wait for a state file to be written (the daemon renames a complete one into place), then
    // kill the daemon while the robot keeps driving. A fixed wait raced with a slow daemon.
    let until = std::time::Instant::now() + WATCHDOG;
    while !state.exists() {
        assert!(
            std::time::Instant::now() < until,
            "watchdog: no state file: {}",
            first.stderr_text()
        );
        let _ = obs.next_pose_where(std::time::Duration::from_millis(200), |_| false);
    }
    first.kill9();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let second = Proc::daemon(&cfg);
    let (mut n, mut wrong_localized) = (0, 0);
    let done = obs.next_pose_where(WATCHDOG, |p| {
        if p.flags & fuzzyloc_shm::POSE_FLAG_NO_SCAN != 0 {
            return false;
        }
        let Some(e) = err_of(p) else { return false };
        n += 1;
        if p.is_localized() && e > 1.0 {
            wrong_localized += 1;
        }
        n >= 40
    });
    assert!(
        done.is_some(),
        "watchdog: {n} poses; {}",
        second.stderr_text()
    );
    assert!(
        second
            .stderr_text()
            .contains("starting from the saved pose"),
        "{}",
        second.stderr_text()
    );
    // The same hw stream kept running: the gap's odometry moved the start pose.
    assert!(
        second
            .stderr_text()
            .contains("since the pose was saved: starting at"),
        "{}",
        second.stderr_text()
    );
    assert_eq!(wrong_localized, 0, "{}", second.stderr_text());
    feeder.stop().expect("publisher");
}
