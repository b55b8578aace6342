//! Tracking on a CARMEN log written by the project (ray-cast drive through the built-in
//! office, exact odometry): the offline evaluation end to end, through the real localizer.

use super::eval::{evaluate, EvalConfig};
use fuzzyloc_carmen::{CarmenLog, CarmenWriter, ReadConfig};
use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::localizer::Localizer;
use fuzzyloc_core::localizer::LocalizerConfig;
use fuzzyloc_core::map::builtin;

/// A CARMEN log of a drive through the built-in office, written with the project's own
/// writer: ray-cast 361-beam scans every 0.1 m, exact odometry, truth in FLASER.
pub(crate) fn office_log() -> (fuzzyloc_core::map::Map, CarmenLog) {
    let office = builtin("office").expect("office");
    let path: [(f64, f64); 5] = [(2.0, 2.0), (5.0, 2.2), (6.0, 4.5), (9.5, 4.5), (10.5, 2.5)];
    let inc = 0.5f64.to_radians();
    let mut w = CarmenWriter::new();
    let mut t = 0.0;
    let mut scan_at = |pose: Pose2, w: &mut CarmenWriter| {
        let ranges: Vec<f32> = (0..361)
            .map(|i| {
                let a = pose.heading_rad - std::f64::consts::FRAC_PI_2 + i as f64 * inc;
                office
                    .cast_ray(Point2::new(pose.x_m, pose.y_m), a, 30.0, true)
                    .map_or(81.91, |r| r as f32)
            })
            .collect();
        t += 0.1;
        w.odom(&pose, 0.5, 0.0, t);
        w.flaser(&ranges, &pose, &pose, t + 0.01);
    };
    let mut heading = 0.0f64;
    for (k, seg) in path.windows(2).enumerate() {
        let (dx, dy) = (seg[1].0 - seg[0].0, seg[1].1 - seg[0].1);
        let target = dy.atan2(dx);
        // Corners: turn on the spot, at most 10° per scan (a robot's pace).
        let turn = fuzzyloc_core::geometry::angle_diff(target, heading);
        let n_turn = if k == 0 {
            0
        } else {
            (turn.abs() / 10f64.to_radians()).ceil() as usize
        };
        for j in 1..=n_turn {
            scan_at(
                Pose2::new(
                    seg[0].0,
                    seg[0].1,
                    heading + turn * j as f64 / n_turn as f64,
                ),
                &mut w,
            );
        }
        heading = target;
        let steps = (dx.hypot(dy) / 0.1).round() as usize;
        for s in 0..steps {
            let f = s as f64 / steps as f64;
            scan_at(
                Pose2::new(seg[0].0 + f * dx, seg[0].1 + f * dy, heading),
                &mut w,
            );
        }
    }
    let log =
        CarmenLog::from_bytes(w.as_str().as_bytes(), "office.log", &ReadConfig::default()).unwrap();
    (office, log)
}

#[test]
fn tracking_on_a_written_office_log_is_accurate() {
    let (office, log) = office_log();
    assert!(log.bad_lines.is_empty());
    let idx: Vec<usize> = (0..log.scans.len()).collect();
    let mut loc = Localizer::new(office, LocalizerConfig::new(log.laser_mount)).unwrap();
    let cfg = EvalConfig::default();
    let ev = evaluate(&log, &idx, &mut loc, &cfg, &mut || {});
    let p = ev.position_error_m.expect("converged");
    let h = ev.heading_error_deg.expect("converged");
    // A wrong scan geometry, mount, odometry frame or truth pairing would put the median far
    // off: these bound the whole pipeline (log -> reader -> odometry -> localizer -> scoring).
    assert!(p.median < 0.1 && p.p95 < 0.25, "{p:?}");
    assert!(h.median < 2.0, "{h:?}");
    // The scored series is the log's: every scan once, in order, paired with its own truth.
    let run = &ev.runs[0];
    assert_eq!(run.series.len(), log.scans.len());
    for (k, s) in run.series.iter().enumerate() {
        assert_eq!(s.scan, k);
        assert_eq!(Some(s.truth), log.scans[k].truth);
    }
    // Truth-in-box is the fraction of converged estimates whose box holds the truth. (How
    // often the localizer's box holds the truth is core's property: reported, not bounded,
    // here; it is 0.89 on this drive with the core of 2026-12-14.)
    let from = run.converged_at.expect("converged");
    let inside = run.series[from..]
        .iter()
        .filter(|s| s.score.truth_in_box)
        .count();
    let ratio = inside as f64 / (run.series.len() - from) as f64;
    assert_eq!(ev.truth_in_box_ratio, Some(ratio));
    assert!(ratio > 0.5, "truth in box {ratio}: {:?}", ev.to_json());
}
