//! The client library and the `fuzzyloc` CLI against the real `fuzzylocd` as a separate process,
//! fed by the synthetic robot (ray-cast scans + odometry) on real iceoryx2 services. Every wait
//! is a watchdog; nothing asserts on timing.

use std::time::{Duration, Instant};

use fuzzyloc_client::{Client, ClientBuilder, PoseEstimateV2, ReceiveError, SetPose};
use fuzzyloc_core::map::builtin;
use fuzzyloc_core::Pose2;
use fuzzyloc_e2e::client_support::{expected_belief_png_size, png_size, run_cli};
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{daemon_config, unique_root, wait_for, Proc, Scratch, WATCHDOG};

/// Where the synthetic robot stands: in the office corridor, facing east.
const TRUTH: (f64, f64, f64) = (3.0, 4.85, 0.0);

fn still_robot(root: &str) -> SynthPublisher {
    let map = builtin("office").expect("office map");
    let pose = Pose2::new(TRUTH.0, TRUTH.1, TRUTH.2);
    SynthPublisher::spawn(root, map, Script::still(pose), Rates::default())
}

fn client(root: &str) -> Client {
    ClientBuilder::new(root)
        .node_name("client-test")
        .request_timeout(Duration::from_secs(20))
        .create()
        .expect("client")
}

/// Waits (watchdog) until the daemon answers requests and publishes poses.
fn wait_serving(c: &mut Client, d: &mut Proc) -> PoseEstimateV2 {
    wait_for("the daemon to serve the root", || {
        assert!(
            d.try_status().is_none(),
            "fuzzylocd exited: {}",
            d.stderr_text()
        );
        c.daemon_present().then_some(())
    });
    next_pose(c, d)
}

/// The next pose not seen yet (watchdog; tolerates the gaps of a restarting daemon).
fn next_pose(c: &mut Client, d: &mut Proc) -> PoseEstimateV2 {
    let start = Instant::now();
    loop {
        match c.wait_pose(Duration::from_millis(500)) {
            Ok(p) => return p,
            Err(ReceiveError::Timeout { .. }) => {}
            Err(e) => panic!("wait_pose failed: {e}"),
        }
        assert!(
            d.try_status().is_none(),
            "fuzzylocd exited: {}",
            d.stderr_text()
        );
        assert!(
            start.elapsed() < WATCHDOG,
            "watchdog: no pose; log:\n{}",
            d.stderr_text()
        );
    }
}

/// The first pose computed after a request was answered: everything already buffered at the
/// answer predates it, so drain, then take the next one.
fn first_pose_after_reply(c: &mut Client, d: &mut Proc) -> PoseEstimateV2 {
    let _ = c.latest_pose().expect("drain");
    next_pose(c, d)
}

fn box_area_m2(p: &PoseEstimateV2) -> f64 {
    (p.box_max_x_m - p.box_min_x_m).max(0.0) * (p.box_max_y_m - p.box_min_y_m).max(0.0)
}

#[test]
fn relocalize_and_set_pose_take_effect() {
    let dir = Scratch::new();
    let root = unique_root("ctl");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let _robot = still_robot(&root);
    let mut d = Proc::daemon(&cfg);
    let mut c = client(&root);
    wait_serving(&mut c, &mut d);

    // Relocalize: back to ignorance, so the first estimate after it is spread out.
    let r = c.relocalize().expect("relocalize accepted");
    assert!(r.status().scans_seen >= 1, "the reply carries the status");
    let global = first_pose_after_reply(&mut c, &mut d);

    // Set pose at the truth with a tight uncertainty: the estimate lands there, focused.
    let sigma_xy_m = 0.3;
    let req = SetPose::new(TRUTH.0, TRUTH.1, TRUTH.2)
        .sigma_xy_m(sigma_xy_m)
        .sigma_heading_rad(10f64.to_radians());
    c.set_pose(&req).expect("set-pose accepted");
    let set = first_pose_after_reply(&mut c, &mut d);
    let err_m = (set.x_m - TRUTH.0).hypot(set.y_m - TRUTH.1);
    assert!(
        err_m < 2.0 * sigma_xy_m,
        "after set-pose at the truth the estimate is {err_m:.2} m off: {set:?}"
    );
    let focused = box_area_m2(&set);
    assert!(
        focused < (4.0 * sigma_xy_m).powi(2),
        "box after set-pose: {focused:.2} m²"
    );
    assert!(
        box_area_m2(&global) > 4.0 * focused,
        "after relocalize the belief must be spread ({:.2} m²) compared with after set-pose \
         ({focused:.2} m²)",
        box_area_m2(&global)
    );

    // Again relocalize: the belief spreads out again.
    c.relocalize().expect("relocalize accepted");
    let again = first_pose_after_reply(&mut c, &mut d);
    assert!(
        box_area_m2(&again) > 4.0 * focused,
        "relocalize again: {again:?}"
    );

    // A pose outside the map is refused with the daemon's reason, and changes nothing.
    let e = c.set_pose(&SetPose::new(100.0, 100.0, 0.0)).unwrap_err();
    assert!(e.to_string().contains("outside the map"), "{e}");

    // The CLI does the same through the same services.
    let o = run_cli(
        Some(&root),
        &["set-pose", "3.0", "4.85", "0", "--sigma-xy", "0.3"],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let via_cli = first_pose_after_reply(&mut c, &mut d);
    let err_m = (via_cli.x_m - TRUTH.0).hypot(via_cli.y_m - TRUTH.1);
    assert!(err_m < 0.6, "after fuzzyloc set-pose: {via_cli:?}");
    let o = run_cli(Some(&root), &["relocalize"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn a_client_survives_daemon_restarts() {
    let dir = Scratch::new();
    let root = unique_root("restart");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let _robot = still_robot(&root);
    let mut c = client(&root);

    let mut first = Proc::daemon(&cfg);
    wait_serving(&mut c, &mut first);
    c.status().expect("status from the first daemon");

    // Crash: kill -9, then a new daemon on the same root. The same client gets poses again.
    first.kill9();
    let _ = c.latest_pose().expect("no error while the daemon is gone");
    let mut second = Proc::daemon(&cfg);
    let p = wait_serving(&mut c, &mut second);
    assert!(p.x_m.is_finite() && p.y_m.is_finite());
    let s = c.status().expect("status from the new daemon");
    assert!(s.scans_seen >= 1, "the new daemon processes scans: {s:?}");
    assert_eq!(
        c.reconnects(),
        0,
        "iceoryx2 reconnected the ports by itself"
    );

    // Clean stop (SIGTERM) and start again.
    second.signal(libc::SIGTERM);
    let st = second
        .wait_timeout(WATCHDOG)
        .expect("SIGTERM ends the daemon");
    assert_eq!(st.code(), Some(0), "{}", second.stderr_text());
    wait_for("the stopped daemon to be gone", || {
        (!c.daemon_present()).then_some(())
    });
    let mut third = Proc::daemon(&cfg);
    wait_serving(&mut c, &mut third);
    let o = run_cli(Some(&root), &["status", "--json"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("status JSON");
    assert!(v["scans_seen"].as_u64().unwrap() >= 1, "{v}");
}

#[test]
fn cli_pose_json_and_belief_png_from_the_real_daemon() {
    let dir = Scratch::new();
    let root = unique_root("clireal");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let _robot = still_robot(&root);
    let mut d = Proc::daemon(&cfg);
    let mut c = client(&root);
    wait_serving(&mut c, &mut d);

    let o = run_cli(Some(&root), &["pose", "--json"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("pose JSON");
    for k in [
        "x_m",
        "y_m",
        "heading_rad",
        "reliability",
        "box_min_x_m",
        "box_max_y_m",
    ] {
        assert!(v[k].is_number(), "{k} missing or not a number in {v}");
    }
    assert!(v["seq"].as_u64().unwrap() >= 1);
    assert!(v["localized"].is_boolean());

    // The belief picture: the grid's extent at 25 px/m plus a 6 px margin on each side.
    let snap = c.belief().expect("belief snapshot");
    assert_eq!(snap.data.len(), snap.header.n_floats());
    let png = dir.path().join("belief.png");
    let args = [
        "belief",
        "--png",
        png.to_str().unwrap(),
        "--px-per-m",
        "25",
        "--margin",
        "6",
    ];
    let o = run_cli(Some(&root), &args);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        png_size(&png),
        expected_belief_png_size(&snap.header, 25.0, 6)
    );
    // With the office walls overlaid (the grid covers the map, so the size is the same or
    // larger), as JSON.
    let png2 = dir.path().join("belief-map.png");
    let o = run_cli(
        Some(&root),
        &[
            "belief",
            "--png",
            png2.to_str().unwrap(),
            "--map",
            "office",
            "--json",
        ],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("belief JSON");
    let size = png_size(&png2);
    assert_eq!(
        (v["width_px"].as_u64(), v["height_px"].as_u64()),
        (Some(size.0 as u64), Some(size.1 as u64))
    );
    let no_map = expected_belief_png_size(&snap.header, 40.0, 10);
    assert!(
        size.0 >= no_map.0 && size.1 >= no_map.1,
        "{size:?} vs {no_map:?}"
    );
}
