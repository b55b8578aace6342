//! CARMEN reader and writer: round trips, geometry, bad lines, odometry recovery, noise model.
//! Every log here is written by the project itself (CarmenWriter or literal lines).

use std::f64::consts::{FRAC_PI_2, PI};

use fuzzyloc_carmen::{
    parse_line, CarmenLog, CarmenWriter, Event, LaserConfig, LaserSource, LineError, Parsed,
    ReadConfig, Record, SkidSteerNoise, SyntheticOdometry,
};
use fuzzyloc_core::geometry::{angle_diff, Pose2};
use fuzzyloc_core::odometry::Displacement;
use proptest::prelude::*;

fn read(text: &str) -> CarmenLog {
    CarmenLog::from_bytes(text.as_bytes(), "test.log", &ReadConfig::default()).unwrap()
}

fn pose_close(a: &Pose2, b: &Pose2, tol: f64) -> bool {
    (a.x_m - b.x_m).abs() < tol
        && (a.y_m - b.y_m).abs() < tol
        && angle_diff(a.heading_rad, b.heading_rad).abs() < tol
}

/// Ranges of a 181-beam sweep (−90°..90°, 1°) from the origin against the wall `x = d`,
/// with no return where the beam never hits it.
fn wall_ranges(d: f64, n: usize, no_return: f32) -> Vec<f32> {
    let inc = if n >= 360 { 0.5f64 } else { 1.0 }.to_radians();
    (0..n)
        .map(|i| {
            let a = -FRAC_PI_2 + i as f64 * inc;
            if a.cos() > 0.05 {
                (d / a.cos()).min(70.0) as f32
            } else {
                no_return
            }
        })
        .collect()
}

#[test]
fn flaser_beam_geometry_puts_a_wall_where_it_is() {
    for n in [180usize, 181, 360, 361] {
        let mut w = CarmenWriter::new();
        w.flaser(
            &wall_ranges(2.5, n, 81.83),
            &Pose2::IDENTITY,
            &Pose2::IDENTITY,
            1.0,
        );
        let log = read(w.as_str());
        assert_eq!(log.scans.len(), 1, "n = {n}");
        let s = &log.scans[0].scan;
        assert_eq!(s.len(), n);
        assert!((s.start_angle_rad + FRAC_PI_2).abs() < 1e-12);
        let inc_deg = if n >= 360 { 0.5 } else { 1.0 };
        assert!((s.increment_rad - f64::to_radians(inc_deg)).abs() < 1e-12);
        assert_eq!(s.max_range_m, 80.0);
        let mut pts = Vec::new();
        s.points_in_robot_frame(&Pose2::IDENTITY, &mut pts);
        assert!(pts.len() > n / 2, "n = {n}: {} points", pts.len());
        for p in &pts {
            assert!(
                (p.x - 2.5).abs() < 1e-4,
                "n = {n}: point {p:?} is off the wall x = 2.5"
            );
        }
        // The sideways beams (cos < 0.05) were written as no return and are invalid.
        assert_eq!(log.scans[0].n_no_return as usize, n - pts.len());
    }
}

#[test]
fn no_return_values_are_recognised() {
    let cfg = ReadConfig::default();
    for r in [81.83f32, 81.91, 80.0, 51.06, 51.11, 32.767, 0.0, f32::NAN] {
        assert!(!cfg.is_return(r, 80.0), "{r} must be no-return");
    }
    for r in [0.02f32, 5.0, 24.27, 49.9, 79.9] {
        assert!(cfg.is_return(r, 80.0), "{r} is a real echo");
    }
    // A laser's own maximum range wins (ROBOTLASER1 with an 8 m LMS).
    assert!(!cfg.is_return(8.0, 8.0));
    assert!(cfg.is_return(7.99, 8.0));
}

#[test]
fn robot_and_raw_laser_keep_their_geometry_and_mount() {
    let cfg = LaserConfig {
        laser_type: 1,
        start_angle_rad: -2.0,
        fov_rad: 4.0,
        increment_rad: 0.01,
        max_range_m: 30.0,
        accuracy_m: 0.01,
        remission_mode: 0,
    };
    let ranges: Vec<f32> = (0..401).map(|i| 1.0 + i as f32 * 0.01).collect();
    let robot = Pose2::new(3.0, 4.0, 0.5);
    let mount = Pose2::new(0.2, -0.05, 0.1);
    let laser = robot.compose(&mount);
    let mut w = CarmenWriter::new();
    w.robot_laser(&cfg, &ranges, &laser, &robot, (0.3, 0.1), 5.0);
    w.raw_laser(&cfg, &ranges, 5.1);
    let log = read(w.as_str());
    assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
    assert_eq!(log.scans.len(), 2);
    for s in &log.scans {
        assert_eq!(s.scan.start_angle_rad, -2.0);
        assert_eq!(s.scan.increment_rad, 0.01);
        assert_eq!(s.scan.max_range_m, 30.0);
        assert_eq!(s.scan.ranges_m, ranges);
    }
    assert_eq!(log.scans[0].truth, Some(robot));
    assert_eq!(log.scans[1].truth, None, "RAWLASER has no pose");
    assert!(
        pose_close(&log.laser_mount, &mount, 1e-12),
        "{:?}",
        log.laser_mount
    );
}

#[test]
fn mount_from_param_lines() {
    let text = "PARAM robot_frontlaser_offset -0.04 1.0 merci 1.0\n\
                PARAM robot_frontlaser_side_offset 0.01 nohost 0\n";
    let log = read(text);
    assert_eq!(log.param("robot_frontlaser_offset"), Some("-0.04"));
    assert!(pose_close(
        &log.laser_mount,
        &Pose2::new(-0.04, 0.01, 0.0),
        1e-15
    ));
}

/// A SLAM-corrected log writes its one corrected pose into both FLASER poses: that pose is the
/// laser's, and the robot sits the mount's offset away from it (here 0.1 m behind a laser mounted
/// 0.1 m ahead, along the heading). Two different poses are taken as written.
#[test]
fn one_corrected_pose_is_the_lasers_and_the_robot_follows_through_the_mount() {
    let mut w = CarmenWriter::new();
    w.param("robot_frontlaser_offset", "0.1", 0.0);
    let laser = Pose2::new(2.0, 1.0, FRAC_PI_2);
    w.flaser(&[1.0, 2.0, 3.0], &laser, &laser, 1.0);
    let robot = Pose2::new(5.0, 5.0, 0.0);
    w.flaser(
        &[1.0, 2.0, 3.0],
        &robot.compose(&Pose2::new(0.1, 0.0, 0.0)),
        &robot,
        2.0,
    );
    let log = read(w.as_str());
    let truth = log.scans[0].truth.unwrap();
    assert!(
        pose_close(&truth, &Pose2::new(2.0, 0.9, FRAC_PI_2), 1e-12),
        "{truth:?}"
    );
    assert_eq!(log.scans[0].laser_pose, Some(laser));
    assert_eq!(log.scans[1].truth, Some(robot));
    // Without a mount the one pose is the robot's as well.
    let mut w = CarmenWriter::new();
    w.flaser(&[1.0, 2.0, 3.0], &laser, &laser, 1.0);
    assert_eq!(read(w.as_str()).scans[0].truth, Some(laser));
}

#[test]
fn bad_lines_are_reported_with_their_number_and_skipped() {
    let good = "FLASER 3 1 2 3 0 0 0 0 0 0 1.0 h 1.0";
    let lines = [
        "# comment",
        good,                                               // 2: fine
        "FLASER 3 1 2 0 0 0 0 0 0 1.0 h 1.0",               // 3: one range short
        "FLASER 3 1 2 x 0 0 0 0 0 0 1.0 h 1.0",             // 4: not a number
        "FLASER 3 1 2 3 0 0 0 0 0 0 7 1.0 h 1.0",           // 5: one field too many
        "FLASER 3 1 -2 3 0 0 0 0 0 0 1.0 h 1.0",            // 6: negative range
        "ODOM nan 0 0 0 0 0 1.0 h 1.0",                     // 7: NaN pose
        "ODOM 1 2 3 0 0 1.0 h 1.0",                         // 8: accel missing
        "FLASER 99999999 1 2 3 1.0 h 1.0",                  // 9: absurd count
        "ROBOTLASER7x 0 0 0 0 0 0 0 0 0 0 0 0 0 0 0 1 h 1", // 10: bad id
        "NEFF 15",                                          // 11: unknown, skipped
        "ODOM 1 2 3 0 0 0 1.0 h 1.0",                       // 12: fine
        "",
    ];
    let log = read(&lines.join("\n"));
    let got: Vec<usize> = log.bad_lines.iter().map(|b| b.line_no).collect();
    assert_eq!(got, vec![3, 4, 5, 6, 7, 8, 9, 10]);
    assert_eq!(log.scans.len(), 1);
    assert_eq!(log.scans[0].line_no, 2);
    assert_eq!(log.odometry.len(), 1);
    assert_eq!(log.skipped.get("NEFF"), Some(&1));
    let e = |i: usize| &log.bad_lines[i].error;
    assert!(
        matches!(
            e(0),
            LineError::BadNumber {
                field: "odom_theta",
                ..
            } | LineError::MissingField { .. }
        ),
        "{:?}",
        e(0)
    );
    assert!(matches!(e(1), LineError::BadNumber { field: "range", text, .. } if text == "x"));
    assert!(matches!(e(2), LineError::TrailingFields { n: 1, first, .. } if first == "7"));
    assert!(matches!(e(3), LineError::NegativeRange { index: 1, .. }));
    assert!(matches!(e(4), LineError::NotFinite { field: "x", .. }));
    assert!(matches!(
        e(5),
        LineError::MissingField { field: "accel", .. }
    ));
    assert!(matches!(e(6), LineError::BadCount { .. }));
    assert!(matches!(e(7), LineError::BadLaserId { .. }));
    // The message names the line and what was wrong.
    let msg = log.bad_lines[3].to_string();
    assert!(
        msg.starts_with("line 6: FLASER: range 1 is negative"),
        "{msg}"
    );
}

#[test]
fn non_utf8_and_crlf_lines() {
    let mut bytes = b"ODOM 1 2 0.5 0 0 0 1.0 h 1.0\r\n".to_vec();
    bytes.extend_from_slice(b"ODOM \xff\xfe 2 0.5 0 0 0 1.0 h 1.0\r\n");
    bytes.extend_from_slice(b"ODOM 3 2 0.5 0 0 0 2.0 h 2.0\r\n");
    let log = CarmenLog::from_bytes(&bytes, "x", &ReadConfig::default()).unwrap();
    assert_eq!(log.odometry.len(), 2);
    assert_eq!(log.bad_lines.len(), 1);
    assert_eq!(log.bad_lines[0].line_no, 2);
    assert_eq!(log.bad_lines[0].error, LineError::NotUtf8);
    assert_eq!(log.n_lines, 3);
}

#[test]
fn gzip_and_plain_read_the_same() {
    let mut w = CarmenWriter::new();
    w.param("robot_frontlaser_offset", "0.1", 0.0);
    for k in 0..5 {
        let p = Pose2::new(k as f64 * 0.3, 0.1, 0.05 * k as f64);
        w.odom(&p, 0.3, 0.0, k as f64);
        w.flaser(&wall_ranges(3.0, 181, 81.91), &p, &p, k as f64 + 0.5);
        w.raw_line("NEFF 12.5");
    }
    let plain = read(w.as_str());
    let gz = CarmenLog::from_bytes(&w.to_gzip(), "x.gz", &ReadConfig::default()).unwrap();
    assert_eq!(plain, gz);
    assert_eq!(plain.scans.len(), 5);
    assert_eq!(plain.skipped.get("NEFF"), Some(&5));
    assert!(matches!(
        plain.events[..2],
        [Event::Odom(0), Event::Scan(0)]
    ));
    // A corrupt gzip stream is an error naming the file.
    let mut bad = w.to_gzip();
    let n = bad.len();
    bad.truncate(n / 2);
    let err = CarmenLog::from_bytes(&bad, "broken.log.gz", &ReadConfig::default()).unwrap_err();
    assert!(err.to_string().starts_with("broken.log.gz: gzip"), "{err}");
}

#[test]
fn stamps_increase_even_when_the_log_does_not() {
    let mut w = CarmenWriter::new();
    for t in [33.1, 32.9, 32.9, 35.0] {
        w.flaser(&[1.0, 2.0, 3.0], &Pose2::IDENTITY, &Pose2::IDENTITY, t);
    }
    let log = read(w.as_str());
    let st: Vec<u64> = log.scans.iter().map(|s| s.scan.stamp_ns).collect();
    assert!(st.windows(2).all(|p| p[1] > p[0]), "{st:?}");
    assert_eq!(st[0], 33_100_000_000);
    assert_eq!(st[3], 35_000_000_000);
    assert_eq!(log.scans[1].time_s, 32.9, "the written time is kept as is");
}

/// A log in the style of the SLAM-corrected Intel/Freiburg files: raw odometry drifts; after
/// each scan the ODOM stream is re-anchored at the corrected pose.
fn corrected_style_log(n_scans: usize, odoms_per_scan: usize) -> (String, Vec<Pose2>, Vec<Pose2>) {
    let mut w = CarmenWriter::new();
    let mut truth = Pose2::new(1.0, 2.0, 0.3);
    let mut raw = Pose2::IDENTITY;
    let mut anchor: Option<(Pose2, Pose2)> = None; // (corrected, raw) at the last scan
    let mut raw_at_scan = Vec::new();
    let mut truths = Vec::new();
    let mut t = 0.0;
    for k in 0..n_scans {
        for j in 0..odoms_per_scan {
            let step =
                Displacement::from_translation_rotation(0.05, 0.02 * ((k + j) % 5) as f64 - 0.03);
            truth = truth.compose(&step.as_pose());
            // The odometry over-reports rotation by 10 % and translation by 3 %.
            let odo = Displacement::from_translation_rotation(0.0515, step.dtheta_rad * 1.1);
            raw = raw.compose(&odo.as_pose());
            let logged = match anchor {
                Some((c, r)) => c.compose(&r.between(&raw)),
                None => raw,
            };
            t += 0.1;
            w.odom(&logged, 0.5, 0.0, t);
        }
        raw_at_scan.push(raw);
        truths.push(truth);
        w.flaser(&wall_ranges(4.0, 180, 81.83), &truth, &truth, t);
        // The re-anchoring copy, written like the shared logs do (zero times).
        w.raw_line(&format!(
            "ODOM {} {} {} 0 0 0 0 pippo 0",
            truth.x_m, truth.y_m, truth.heading_rad
        ));
        w.raw_line("NEFF 15");
        anchor = Some((truth, raw));
    }
    (w.into_string(), raw_at_scan, truths)
}

#[test]
fn derived_odometry_recovers_the_raw_increments() {
    let (text, raw, truth) = corrected_style_log(30, 4);
    let log = read(&text);
    assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
    assert_eq!(log.scans.len(), 30);
    assert_eq!(log.odometry_reanchor.iter().filter(|r| **r).count(), 30);
    for k in 1..30 {
        let got = log.derived_displacement(k - 1, k);
        let want = Displacement::between(&raw[k - 1], &raw[k]);
        assert!(
            pose_close(&got.as_pose(), &want.as_pose(), 1e-9),
            "scan {k}: {got:?} vs {want:?}"
        );
        assert_eq!(log.scans[k].truth, Some(truth[k]));
        // And it is really different from the truth: the drift is visible.
        let t = log.true_displacement(k - 1, k).unwrap();
        assert!((t.translation_m() - got.translation_m()).abs() > 1e-3);
    }
    // Over many scans the chain is exactly the raw odometry (up to the start frame).
    let got = log.derived_displacement(0, 29);
    let want = Displacement::between(&raw[0], &raw[29]);
    assert!(pose_close(&got.as_pose(), &want.as_pose(), 1e-9));
}

#[test]
fn odometry_agreement_measures_the_drift_and_finds_lost_reversing() {
    // The declared drift: 3 % of 0.2 m per increment, 10 % of the rotation; no reversing.
    let (text, _, _) = corrected_style_log(30, 4);
    let log = read(&text);
    let all: Vec<usize> = (0..30).collect();
    let a = log.derived_odometry_agreement(&all);
    assert_eq!(
        (a.increments, a.backward, a.backward_reported_forward),
        (29, 0, 0)
    );
    assert!((a.path_m - 29.0 * 0.2).abs() < 0.01, "{}", a.path_m);
    assert!(
        a.translation_error_m_median > 0.004 && a.translation_error_m_median < 0.01,
        "{a:?}"
    );
    assert!(
        a.rotation_error_deg_median > 0.0 && a.rotation_error_deg_p95 < 2.0,
        "{a:?}"
    );
    // A robot reversing 0.1 m per scan whose logged odometry lost the sign (as in the shared
    // corrected logs): every increment is a reversal reported forwards, 0.2 m wrong.
    let mut w = CarmenWriter::new();
    let mut truth = Pose2::new(0.0, 0.0, 0.5);
    for k in 0..10 {
        let t = k as f64;
        w.flaser(&wall_ranges(4.0, 180, 81.83), &truth, &truth, t);
        w.raw_line(&format!(
            "ODOM {} {} {} 0 0 0 0 pippo 0",
            truth.x_m, truth.y_m, truth.heading_rad
        ));
        let forward = truth.compose(&Pose2::new(0.1, 0.0, 0.0));
        w.odom(&forward, 0.1, 0.0, t + 0.5);
        truth = truth.compose(&Pose2::new(-0.1, 0.0, 0.0));
    }
    let log = read(w.as_str());
    let all: Vec<usize> = (0..10).collect();
    let a = log.derived_odometry_agreement(&all);
    assert_eq!(
        (a.increments, a.backward, a.backward_reported_forward),
        (9, 9, 9)
    );
    assert!((a.backward_m - 0.9).abs() < 1e-9);
    assert!((a.translation_error_m_median - 0.2).abs() < 1e-9, "{a:?}");
}

#[test]
fn derived_equals_recorded_on_a_raw_log() {
    let mut w = CarmenWriter::new();
    let mut odo = Pose2::new(5.0, -1.0, 1.0);
    let mut odoms = Vec::new();
    for k in 0..20 {
        odo = odo.compose(&Pose2::new(0.1, 0.0, 0.05));
        w.odom(&odo, 0.1, 0.05, k as f64);
        odoms.push(odo);
        // Truth differs from odometry; no re-anchoring follows.
        let truth = Pose2::new(k as f64 * 0.1, 0.0, 0.0);
        w.flaser(&[1.0, 2.0, 3.0], &truth, &truth, k as f64 + 0.05);
    }
    let log = read(w.as_str());
    assert!(log.odometry_reanchor.iter().all(|r| !r));
    for (k, (scan, odo)) in log.scans.iter().zip(&odoms).enumerate() {
        assert!(pose_close(&scan.derived_odometry, odo, 1e-9), "scan {k}");
        assert_eq!(scan.last_odom, Some(k));
    }
}

#[test]
fn synthetic_odometry_is_seeded_and_follows_its_declared_model() {
    let noise = SkidSteerNoise::default();
    let straight = Displacement::from_translation_rotation(1.0, 0.0);
    let turn = Displacement::from_translation_rotation(0.0, 1.0);
    let mut a = SyntheticOdometry::new(noise, 7);
    let mut b = SyntheticOdometry::new(noise, 7);
    let mut c = SyntheticOdometry::new(noise, 8);
    let (da, db, dc) = (
        a.corrupt(&straight),
        b.corrupt(&straight),
        c.corrupt(&straight),
    );
    assert_eq!(da, db, "same seed, same noise");
    assert_ne!(da, dc, "other seed, other noise");
    // No motion, no noise.
    assert_eq!(a.corrupt(&Displacement::ZERO), Displacement::ZERO);

    let n = 20_000;
    let (mut sx, mut sxx, mut st, mut stt, mut sy2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for _ in 0..n {
        let d = a.corrupt(&straight);
        sx += d.dx_m;
        sxx += d.dx_m * d.dx_m;
        st += d.dtheta_rad;
        stt += d.dtheta_rad * d.dtheta_rad;
        sy2 += d.dy_m * d.dy_m;
    }
    let nf = n as f64;
    let (mx, mt) = (sx / nf, st / nf);
    let (sdx, sdt, sdy) = (
        (sxx / nf - mx * mx).sqrt(),
        (stt / nf - mt * mt).sqrt(),
        (sy2 / nf).sqrt(),
    );
    assert!((mx - 1.0).abs() < 0.003, "mean forward {mx}");
    assert!((sdx - noise.k_trans).abs() < 0.003, "forward sigma {sdx}");
    assert!(
        mt.abs() < 0.001,
        "straight line has no systematic rotation: {mt}"
    );
    assert!(
        (sdt - noise.k_rot_per_m_rad).abs() < 0.001,
        "heading sigma per m {sdt}"
    );
    assert!((sdy - noise.k_lat).abs() < 0.002, "lateral sigma {sdy}");
    let mut s = 0.0;
    for _ in 0..n {
        s += a.corrupt(&turn).dtheta_rad;
    }
    assert!(
        (s / nf - noise.rotation_scale).abs() < 0.005,
        "rotation scale {}",
        s / nf
    );
}

#[test]
fn unknown_tags_and_rear_laser_are_skipped_not_errors() {
    let text = "NEFF 15\nTRUEPOS 1 2 3 1 2 3 1 h 1\nRLASER 3 1 2 3 0 0 0 0 0 0 1 h 1\nSYNC x\n";
    let log = read(text);
    assert!(log.bad_lines.is_empty());
    assert!(log.scans.is_empty());
    assert_eq!(log.skipped.values().sum::<usize>(), 4);
    assert_eq!(log.skipped.get("RLASER"), Some(&1));
    assert!(matches!(parse_line("NEFF 15"), Ok(Parsed::Unknown(t)) if t == "NEFF"));
}

fn finite() -> impl Strategy<Value = f64> {
    prop_oneof![-1e4..1e4f64, -1.0..1.0f64, Just(0.0)]
}

fn pose() -> impl Strategy<Value = Pose2> {
    (finite(), finite(), -PI..PI).prop_map(|(x, y, t)| Pose2::new(x, y, t))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn written_lines_read_back_exactly(
        ranges in prop::collection::vec(0.0f32..90.0, 0..400),
        lp in pose(), rp in pose(), t in 0.0..1e9f64, tv in finite(), rv in finite(),
    ) {
        let cfg = LaserConfig::guessed(361);
        let mut w = CarmenWriter::new();
        w.flaser(&ranges, &lp, &rp, t);
        w.odom(&rp, tv, rv, t);
        w.robot_laser(&cfg, &ranges, &lp, &rp, (tv, rv), t);
        w.raw_laser(&cfg, &ranges, t);
        w.param("some_name", "some_value", t);
        let recs: Vec<Record> = w.as_str().lines().filter_map(|l| match parse_line(l).unwrap() {
            Parsed::Record(r) => Some(r),
            _ => None,
        }).collect();
        prop_assert_eq!(recs.len(), 5);
        for (i, r) in recs.iter().enumerate() {
            match r {
                Record::Laser(l) => {
                    prop_assert_eq!(&l.ranges_m, &ranges);
                    prop_assert_eq!(l.stamp.ipc_s, t);
                    if i == 0 {
                        prop_assert_eq!(l.source, LaserSource::Front);
                        prop_assert_eq!(l.config, LaserConfig::guessed(ranges.len()));
                    } else {
                        prop_assert_eq!(l.config, cfg);
                    }
                    if i != 3 {
                        prop_assert_eq!(l.laser_pose, Some(lp));
                        prop_assert_eq!(l.robot_pose, Some(rp));
                    }
                    if i == 2 {
                        prop_assert_eq!((l.tv_m_s, l.rv_rad_s), (tv, rv));
                    }
                }
                Record::Odom(o) => {
                    prop_assert_eq!(o.pose, rp);
                    prop_assert_eq!((o.tv_m_s, o.rv_rad_s), (tv, rv));
                }
                Record::Param { name, value, stamp } => {
                    prop_assert_eq!(name, "some_name");
                    prop_assert_eq!(value, "some_value");
                    prop_assert_eq!(stamp.logger_s, t);
                }
            }
        }
    }

    #[test]
    fn truncated_laser_lines_never_parse(cut in 1usize..12, n in 1usize..20) {
        let mut w = CarmenWriter::new();
        let ranges: Vec<f32> = (0..n).map(|i| 1.0 + i as f32).collect();
        w.flaser(&ranges, &Pose2::new(1.0, 2.0, 0.5), &Pose2::new(1.0, 2.0, 0.5), 3.0);
        let line = w.as_str().lines().last().unwrap().to_string();
        let toks: Vec<&str> = line.split(' ').collect();
        let short = toks[..toks.len().saturating_sub(cut)].join(" ");
        prop_assert!(parse_line(&short).is_err(), "{} parsed", short);
    }
}
