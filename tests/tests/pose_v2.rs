//! Pose v2 end to end: the real fuzzylocd publishes `PoseEstimate.v2` (covariance,
//! odometry pose) on `pose_v2` and the same estimates as v1 on `pose`. Watchdogs only.

use fuzzyloc_core::map::builtin;
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{daemon_config, unique_root, Observer, Proc, Scratch, WATCHDOG};
use fuzzyloc_shm::services;
use std::time::Instant;

#[test]
fn the_daemon_publishes_v2_with_a_covariance_holding_the_truth_and_v1_alike() {
    let dir = Scratch::new();
    let root = unique_root("posev2");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let mut daemon = Proc::daemon(&cfg);
    let v1 = Observer::new(&root);
    let node = services::create_node("e2e-v2").unwrap();
    let r = fuzzyloc_shm::Root::new(&root).unwrap();
    let v2 = services::pose_v2(&node, &r)
        .unwrap()
        .subscriber(Some(16))
        .unwrap();
    let feeder = SynthPublisher::spawn(
        &root,
        builtin("office").unwrap(),
        Script::office_corridor(),
        Rates::default(),
    );
    // A localized v2 pose computed with odometry, close to the truth.
    let until = Instant::now() + WATCHDOG;
    let (p, truth) = loop {
        assert!(Instant::now() < until, "no localized v2 pose");
        assert!(
            daemon.try_status().is_none(),
            "daemon died: {}",
            daemon.stderr_text()
        );
        let _ = v2
            .listener
            .timed_wait(|_| {}, std::time::Duration::from_millis(200));
        let mut found = None;
        while let Ok(Some(s)) = v2.subscriber.receive() {
            let p = *s.payload();
            if let Some(t) = feeder.truth_for_scan(p.scan_seq) {
                let err_m = (p.x_m - t.x_m).hypot(p.y_m - t.y_m);
                if p.is_localized() && p.odom_valid == 1 && err_m < 0.1 {
                    found = Some((p, t));
                }
            }
        }
        if let Some(hit) = found {
            break hit;
        }
    };
    // The covariance: symmetric, positive diagonal, the truth inside its 2σ ellipse.
    let c = p.cov();
    for (i, row) in c.iter().enumerate() {
        assert!(row[i] > 0.0, "{c:?}");
        for (j, v) in row.iter().enumerate() {
            assert_eq!(*v, c[j][i], "{c:?}");
        }
    }
    assert!(
        p.within_sigmas(truth.x_m, truth.y_m, 2.0),
        "{c:?} {truth:?}"
    );
    // map→odom ∘ odom = pose.
    let back = p.map_to_odom().unwrap().compose(&p.odom_pose().unwrap());
    assert!((back.x_m - p.x_m).abs() < 1e-9 && (back.y_m - p.y_m).abs() < 1e-9);
    assert!(fuzzyloc_shm::wrap_angle_rad(back.heading_rad - p.heading_rad).abs() < 1e-9);
    // A v1 reader gets the same estimate (the v2 message's first part).
    let same = v1
        .next_pose_where(WATCHDOG, |q| q.seq >= p.seq)
        .expect("v1 poses");
    if same.seq == p.seq {
        assert_eq!(same, p.estimate);
    } else {
        assert!(same.seq > p.seq, "v1 is published with every v2 pose");
    }
}
