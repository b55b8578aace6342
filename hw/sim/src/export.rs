//! A simulated run as per-scan records: the data of a CARMEN log (FLASER with the true pose in
//! its pose fields and the odometry in its odom fields, plus ODOM lines). The CARMEN text
//! writer itself lives in `fuzzyloc_carmen`; this module produces what it writes, in virtual time
//! (no pty, no clock: a 10-minute run takes well under a second).

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::odometry::{Displacement, WheelDisplacement};

use super::laser::{RangeUnit, ScanScheduler, SimScan};
use super::LmsVariant;
use super::Simulation;

/// One scan of a simulated run with the poses that belong to it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    /// Acquisition time, seconds since the start of the run.
    pub stamp_s: f64,
    /// True robot pose at acquisition (CARMEN FLASER `x y theta`).
    pub true_pose: Pose2,
    /// Dead-reckoned pose from the encoder ticks (CARMEN `odom_x odom_y odom_theta`), starting
    /// at the true start pose, integrated with the paper's eq. 1–3 between scans.
    pub odom_pose: Pose2,
    /// Cumulative encoder counts `[left, right]` at acquisition.
    pub ticks: [i64; 2],
    /// The scan (value words and decoded ranges via [`SimScan::ranges_m`]).
    pub scan: SimScan,
}

/// How an offline run is sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSampling {
    pub variant: LmsVariant,
    pub unit: RangeUnit,
    pub measuring_mode: u8,
    /// Serial baud that limits the scan rate; the scan sizes are those of 0xB0 telegrams.
    pub baud: u32,
    pub duration_s: f64,
}

/// Bytes of a continuous-mode 0xB0 telegram with `n` values on the wire (STX ADR LEN×2 CMD
/// COUNT×2, 2n value bytes, status, CRC×2): 372 for 181 values, 732 for 361.
pub fn b0_frame_bytes(n_values: usize) -> usize {
    2 * n_values + 10
}

/// Time to send `bytes` at `baud` with 8N1 framing (10 bits a byte), nanoseconds.
pub fn tx_time_ns(bytes: usize, baud: u32) -> u64 {
    (bytes as u128 * 10 * 1_000_000_000 / baud.max(1) as u128) as u64
}

/// Runs the simulation in virtual time and records every scan the LMS would send in
/// continuous mode (same scheduler as the emulator: the latest complete scan whenever the line
/// is idle).
pub fn simulate_run(sim: &mut Simulation, sampling: RunSampling) -> Vec<RunRecord> {
    let start = sim.true_pose();
    simulate_run_from(sim, sampling, start)
}

/// [`simulate_run`] continuing a dead-reckoned pose: the odometry of a run cut into pieces
/// (to apply a kidnap or a stall between them) stays continuous, as a robot's encoders would
/// — a kidnapped robot's odometry does not know it was carried.
pub fn simulate_run_from(
    sim: &mut Simulation,
    sampling: RunSampling,
    odom_start: Pose2,
) -> Vec<RunRecord> {
    let end_ns = (sampling.duration_s * 1e9) as u64;
    let mut sched = ScanScheduler::new(sim.time_ns(), sampling.variant.scan_period_ns());
    let tx = tx_time_ns(b0_frame_bytes(sampling.variant.n_values()), sampling.baud);
    let track = sim.encoders().config().track_width_m;
    let tpm = sim.encoders().config().ticks_per_m;
    let mut odom = odom_start;
    let mut last_ticks = sim.encoders().ticks();
    let mut now = sim.time_ns();
    let mut out = Vec::new();
    while now < end_ns {
        sim.advance_to(now);
        match sched.take_latest(now) {
            Some((seq, acq_ns)) => {
                let mut scan = SimScan::default();
                sim.scan_into(
                    seq,
                    acq_ns,
                    sampling.variant,
                    sampling.unit,
                    sampling.measuring_mode,
                    &mut scan,
                );
                // Odometry is read when the scan arrives (as a host would), the truth belongs
                // to the acquisition time.
                let ticks = sim.encoders().ticks();
                let d = WheelDisplacement {
                    left_m: (ticks[0] - last_ticks[0]) as f64 / tpm,
                    right_m: (ticks[1] - last_ticks[1]) as f64 / tpm,
                };
                odom = odom.compose(&Displacement::from_wheels(d, track).as_pose());
                last_ticks = ticks;
                out.push(RunRecord {
                    stamp_s: acq_ns as f64 * 1e-9,
                    true_pose: scan.robot_pose,
                    odom_pose: odom,
                    ticks,
                    scan,
                });
                now += tx;
            }
            None => now = sched.next_completion_ns(now),
        }
    }
    out
}

/// The range written for a reserved code (no return, dazzle, dropout): CARMEN's FLASER maximum
/// range, which readers take as "no return".
pub const CARMEN_NO_RETURN_M: f32 = fuzzyloc_carmen::FLASER_MAX_RANGE_M as f32;

/// A simulated run as a CARMEN log (written with [`fuzzyloc_carmen::CarmenWriter`]): PARAM lines
/// for the laser mount, then per scan an `ODOM` line with the dead-reckoned pose (and the
/// velocities since the previous scan) followed by the laser line. 180° scans are `FLASER`
/// (CARMEN's beam geometry for 181/361 beams is exactly the LMS's), 100° scans `ROBOTLASER1`
/// with their explicit geometry. Both laser poses are the *true* poses (laser and robot), as in
/// SLAM-corrected logs, so `fuzzyloc_carmen` reads them back as ground truth and the ODOM lines
/// as odometry. Reserved codes are written as [`CARMEN_NO_RETURN_M`].
pub fn to_carmen(records: &[RunRecord], mount: &Pose2) -> String {
    use fuzzyloc_carmen::{CarmenWriter, LaserConfig as CarmenLaser};
    let mut w = CarmenWriter::new();
    w.param("robot_frontlaser_offset", &mount.x_m.to_string(), 0.0);
    w.param("robot_frontlaser_side_offset", &mount.y_m.to_string(), 0.0);
    w.param(
        "robot_frontlaser_angular_offset",
        &mount.heading_rad.to_string(),
        0.0,
    );
    let mut prev: Option<&RunRecord> = None;
    let mut ranges = Vec::new();
    for r in records {
        let (tv, rv) = match prev {
            Some(p) if r.stamp_s > p.stamp_s => {
                let d = Displacement::between(&p.odom_pose, &r.odom_pose);
                let dt = r.stamp_s - p.stamp_s;
                (d.dx_m / dt, d.dtheta_rad / dt)
            }
            _ => (0.0, 0.0),
        };
        w.odom(&r.odom_pose, tv, rv, r.stamp_s);
        ranges.clear();
        ranges.extend(r.scan.ranges_m().into_iter().map(|v| {
            if v.is_nan() {
                CARMEN_NO_RETURN_M
            } else {
                v
            }
        }));
        match r.scan.variant {
            Some(v) if v.angle_deg == 180 => {
                w.flaser(&ranges, &r.scan.laser_pose, &r.true_pose, r.stamp_s);
            }
            v => {
                let v = v.unwrap_or(LmsVariant::A100_R100);
                let cfg = CarmenLaser {
                    laser_type: 0,
                    start_angle_rad: v.start_angle_rad(),
                    fov_rad: (v.angle_deg as f64).to_radians(),
                    increment_rad: v.increment_rad(),
                    max_range_m: CARMEN_NO_RETURN_M as f64,
                    accuracy_m: 0.01,
                    remission_mode: 0,
                };
                w.robot_laser(
                    &cfg,
                    &ranges,
                    &r.scan.laser_pose,
                    &r.true_pose,
                    (tv, rv),
                    r.stamp_s,
                );
            }
        }
        prev = Some(r);
    }
    w.into_string()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EncoderConfig, LaserConfig, PathConfig, SimConfig, World};
    use fuzzyloc_core::map::{Map, Wall};

    fn sim(enc: EncoderConfig) -> Simulation {
        let world = World::new(Map::new(
            "room",
            vec![
                Wall::new(0.0, 0.0, 8.0, 0.0),
                Wall::new(8.0, 0.0, 8.0, 5.0),
                Wall::new(8.0, 5.0, 0.0, 5.0),
                Wall::new(0.0, 5.0, 0.0, 0.0),
            ],
        ));
        let path = PathConfig {
            start: [1.0, 1.0, 0.0],
            waypoints: vec![[6.0, 1.0], [6.0, 4.0], [1.0, 4.0], [1.0, 1.0]],
            speed_m_s: 0.5,
            turn_rate_deg_s: 45.0,
            looped: true,
        };
        Simulation::new(
            world,
            SimConfig {
                seed: 3,
                step_ns: 1_000_000,
                path,
                encoders: enc,
                laser: LaserConfig::default(),
            },
        )
    }

    #[test]
    fn offline_run_rates_and_odometry() {
        let sampling = RunSampling {
            variant: LmsVariant::A180_R100,
            unit: RangeUnit::Mm,
            measuring_mode: 0,
            baud: 38400,
            duration_s: 20.0,
        };
        let ideal = simulate_run(&mut sim(EncoderConfig::ideal()), sampling);
        // 372 B at 38400 baud: 96.9 ms a scan, 10.3 Hz.
        let hz = (ideal.len() - 1) as f64 / (ideal.last().unwrap().stamp_s - ideal[0].stamp_s);
        assert!((hz - 10.32).abs() < 0.2, "{hz}");
        // Ideal encoders: odometry follows the truth up to quantisation and the one-scan lag.
        let worst = ideal
            .iter()
            .map(|r| (r.odom_pose.x_m - r.true_pose.x_m).hypot(r.odom_pose.y_m - r.true_pose.y_m))
            .fold(0.0, f64::max);
        assert!(worst < 0.06, "{worst}");
        let noisy = simulate_run(&mut sim(EncoderConfig::default()), sampling);
        let end = noisy.last().unwrap();
        let err =
            (end.odom_pose.x_m - end.true_pose.x_m).hypot(end.odom_pose.y_m - end.true_pose.y_m);
        assert!(err > 0.1, "default odometry is unreliable: {err}");
        assert_eq!(noisy.len(), ideal.len());
        assert_eq!(noisy[10].scan.values.len(), 181);
    }

    #[test]
    fn a_run_continued_after_a_kidnap_keeps_its_odometry_continuous() {
        let sampling = |d| RunSampling {
            variant: LmsVariant::A180_R100,
            unit: RangeUnit::Mm,
            measuring_mode: 0,
            baud: 500_000,
            duration_s: d,
        };
        let mut s = sim(EncoderConfig::ideal());
        let mut records = simulate_run(&mut s, sampling(3.0));
        let before = records.last().unwrap().clone();
        s.kidnap(Pose2::new(
            before.true_pose.x_m - 2.0,
            before.true_pose.y_m,
            0.5,
        ));
        records.extend(simulate_run_from(&mut s, sampling(6.0), before.odom_pose));
        let after = &records[records
            .iter()
            .position(|r| r.stamp_s > before.stamp_s)
            .unwrap()];
        // The truth jumps by 2 m; the odometry moves by one scan interval of driving at most.
        let jump = |a: &Pose2, b: &Pose2| (a.x_m - b.x_m).hypot(a.y_m - b.y_m);
        assert!(jump(&after.true_pose, &before.true_pose) > 1.5);
        assert!(jump(&after.odom_pose, &before.odom_pose) < 0.05);
    }

    #[test]
    fn carmen_export_reads_back_with_truth_odometry_and_ranges() {
        use fuzzyloc_carmen::{CarmenLog, ReadConfig};
        for variant in [LmsVariant::A180_R50, LmsVariant::A100_R100] {
            let sampling = RunSampling {
                variant,
                unit: RangeUnit::Mm,
                measuring_mode: 0,
                baud: 500_000,
                duration_s: 6.0,
            };
            let mut s = sim(EncoderConfig::default());
            let records = simulate_run(&mut s, sampling);
            let mount = s.laser().cfg.mount_pose();
            let text = to_carmen(&records, &mount);
            let log = CarmenLog::from_text_bytes(text.as_bytes(), &ReadConfig::default());
            assert!(log.bad_lines.is_empty(), "{:?}", log.bad_lines);
            assert_eq!(log.scans.len(), records.len());
            let m = log.laser_mount;
            assert!(
                (m.x_m - mount.x_m).abs() < 1e-9
                    && (m.y_m - mount.y_m).abs() < 1e-9
                    && (m.heading_rad - mount.heading_rad).abs() < 1e-9,
                "{m:?}"
            );
            for (ls, r) in log.scans.iter().zip(&records) {
                assert_eq!(ls.truth, Some(r.true_pose));
                assert_eq!(ls.scan.ranges_m.len(), variant.n_values());
                assert!((ls.scan.start_angle_rad - variant.start_angle_rad()).abs() < 1e-9);
                assert!((ls.scan.increment_rad - variant.increment_rad()).abs() < 1e-9);
                for ((&got, &word), &valid) in ls
                    .scan
                    .ranges_m
                    .iter()
                    .zip(&r.scan.values)
                    .zip(&ls.scan.valid)
                {
                    if word > 8182 {
                        assert!(!valid);
                    } else {
                        assert!(
                            valid && got == (word as f64 * 0.001) as f32,
                            "{got} vs {word}"
                        );
                    }
                }
                let odom = &log.odometry[ls.last_odom.unwrap()];
                assert_eq!(odom.pose, r.odom_pose);
            }
        }
    }
}
