//! A synthetic robot for cross-process tests: drives a scripted path through a built-in map,
//! publishes laser scans ray-cast with `fuzzyloc_core::Map::cast_ray` (walls and clutter),
//! cumulative odometry (the same motion as the truth, integrated with the core's
//! `Displacement`, paper eq. 1–3) and the truth, on the real iceoryx2 services of a root.

use std::f64::consts::PI;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use fuzzyloc_core::{Displacement, Map, Point2, Pose2};
use fuzzyloc_shm::services;
use fuzzyloc_shm::{now_ns, LaserScan, OdometrySample, OdometrySource, Root, Truth};

/// Laser mounting used by the synthetic robot (and by [`crate::daemon_config`]).
pub const LASER_X_M: f64 = 0.1;
/// A SICK LMS 2xx-like sweep: 181 beams over 180° at 1°, 8 m.
pub const N_BEAMS: usize = 181;
pub const START_ANGLE_RAD: f64 = -PI / 2.0;
pub const INCREMENT_RAD: f64 = PI / 180.0;
pub const MAX_RANGE_M: f64 = 8.0;

/// One piece of a scripted drive: constant speeds for a duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Leg {
    pub v_mps: f64,
    pub w_radps: f64,
    pub duration_s: f64,
}

/// A start pose and legs that are repeated forever.
#[derive(Debug, Clone, PartialEq)]
pub struct Script {
    pub start: Pose2,
    pub legs: Vec<Leg>,
}

impl Script {
    /// Office corridor (y = 4.85 m, clear of the pillar and the walls): 7 m east, turn,
    /// 7 m west, turn, repeat.
    pub fn office_corridor() -> Script {
        let turn = Leg {
            v_mps: 0.0,
            w_radps: 0.8,
            duration_s: PI / 0.8,
        };
        let straight = Leg {
            v_mps: 0.5,
            w_radps: 0.0,
            duration_s: 14.0,
        };
        Script {
            start: Pose2::new(1.0, 4.85, 0.0),
            legs: vec![straight, turn, straight, turn],
        }
    }

    /// Standing still at `pose`.
    pub fn still(pose: Pose2) -> Script {
        Script {
            start: pose,
            legs: vec![Leg {
                v_mps: 0.0,
                w_radps: 0.0,
                duration_s: 1.0,
            }],
        }
    }
}

/// The simulated robot state: truth in the map frame and odometry in its own frame.
#[derive(Debug, Clone)]
pub struct Robot {
    pub map: Map,
    pub script: Script,
    pub truth: Pose2,
    /// Cumulative odometry pose (starts at the identity), heading not wrapped.
    pub odom: Pose2,
    pub odom_heading_rad: f64,
    pub translation_m: f64,
    pub rotation_rad: f64,
    leg: usize,
    t_in_leg_s: f64,
}

impl Robot {
    pub fn new(map: Map, script: Script) -> Robot {
        Robot {
            map,
            truth: script.start,
            script,
            odom: Pose2::IDENTITY,
            odom_heading_rad: 0.0,
            translation_m: 0.0,
            rotation_rad: 0.0,
            leg: 0,
            t_in_leg_s: 0.0,
        }
    }

    /// Advances `dt_s` along the script (legs change at their ends).
    pub fn step(&mut self, mut dt_s: f64) {
        while dt_s > 1e-12 {
            let leg = self.script.legs[self.leg];
            let left = leg.duration_s - self.t_in_leg_s;
            let h = dt_s.min(left);
            let d = Displacement::from_translation_rotation(leg.v_mps * h, leg.w_radps * h);
            self.truth = self.truth.compose(&d.as_pose());
            let p = self.odom.compose(&d.as_pose());
            self.odom_heading_rad += d.dtheta_rad;
            self.odom = Pose2::new(p.x_m, p.y_m, self.odom_heading_rad);
            self.translation_m += leg.v_mps * h;
            self.rotation_rad += d.dtheta_rad;
            self.t_in_leg_s += h;
            dt_s -= h;
            if self.t_in_leg_s >= leg.duration_s - 1e-12 {
                self.leg = (self.leg + 1) % self.script.legs.len();
                self.t_in_leg_s = 0.0;
            }
        }
    }

    /// A scan from the true pose (NaN where nothing is hit within range).
    pub fn scan(&self, seq: u64, stamp_ns: u64) -> LaserScan {
        let laser = self.truth.compose(&Pose2::new(LASER_X_M, 0.0, 0.0));
        let mut s = LaserScan {
            stamp_ns,
            seq,
            start_angle_rad: START_ANGLE_RAD,
            increment_rad: INCREMENT_RAD,
            max_range_m: MAX_RANGE_M,
            ..Default::default()
        };
        let origin = Point2::new(laser.x_m, laser.y_m);
        for i in 0..N_BEAMS {
            let a = laser.heading_rad + START_ANGLE_RAD + i as f64 * INCREMENT_RAD;
            s.ranges_m[i] = match self.map.cast_ray(origin, a, MAX_RANGE_M, true) {
                Some(r) if r < MAX_RANGE_M => r as f32,
                _ => f32::NAN,
            };
        }
        s.n_ranges = N_BEAMS as u32;
        s
    }

    pub fn odometry(&self, seq: u64, stamp_ns: u64) -> OdometrySample {
        OdometrySample {
            stamp_ns,
            seq,
            x_m: self.odom.x_m,
            y_m: self.odom.y_m,
            heading_rad: self.odom_heading_rad,
            translation_m: self.translation_m,
            rotation_rad: self.rotation_rad,
            source: OdometrySource::Sim.code(),
            ..Default::default()
        }
    }
}

/// Rates of the synthetic publisher.
#[derive(Debug, Clone, Copy)]
pub struct Rates {
    pub scan_hz: f64,
    /// Odometry samples per scan.
    pub odom_per_scan: u32,
}

impl Default for Rates {
    fn default() -> Self {
        Rates {
            scan_hz: 20.0,
            odom_per_scan: 2,
        }
    }
}

/// A running publisher thread (its own iceoryx2 node; ports never leave the thread).
pub struct SynthPublisher {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<Result<u64, String>>>,
    truths: Arc<Mutex<Vec<Truth>>>,
}

impl SynthPublisher {
    /// Starts publishing scans, odometry and truth for `root` in real time.
    pub fn spawn(root: &str, map: Map, script: Script, rates: Rates) -> SynthPublisher {
        let stop = Arc::new(AtomicBool::new(false));
        let truths = Arc::new(Mutex::new(Vec::new()));
        let (s, t, r) = (stop.clone(), truths.clone(), root.to_string());
        let handle = std::thread::spawn(move || publish_loop(&r, map, script, rates, &s, &t));
        SynthPublisher {
            stop,
            handle: Some(handle),
            truths,
        }
    }

    /// The truth at the scan with sequence number `scan_seq`.
    pub fn truth_for_scan(&self, scan_seq: u64) -> Option<Truth> {
        let t = self.truths.lock().unwrap_or_else(|e| e.into_inner());
        t.iter().rev().find(|x| x.scan_seq == scan_seq).copied()
    }

    /// Stops and returns the number of scans published (or the thread's error).
    pub fn stop(mut self) -> Result<u64, String> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle
            .take()
            .expect("joined once")
            .join()
            .map_err(|_| "panicked".to_string())?
    }
}

impl Drop for SynthPublisher {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn publish_loop(
    root: &str,
    map: Map,
    script: Script,
    rates: Rates,
    stop: &AtomicBool,
    truths: &Mutex<Vec<Truth>>,
) -> Result<u64, String> {
    let e = |x: &dyn std::fmt::Display| x.to_string();
    let root = Root::new(root).map_err(|x| e(&x))?;
    let node = services::create_node("e2e-synth").map_err(|x| e(&x))?;
    let scans = services::scan(&node, &root)
        .and_then(|t| t.publisher())
        .map_err(|x| e(&x))?;
    let odom = services::odometry(&node, &root)
        .and_then(|t| t.publisher())
        .map_err(|x| e(&x))?;
    let truth = services::truth(&node, &root)
        .and_then(|t| t.publisher())
        .map_err(|x| e(&x))?;
    let mut robot = Robot::new(map, script);
    let n = rates.odom_per_scan.max(1);
    let tick = Duration::from_secs_f64(1.0 / (rates.scan_hz * n as f64));
    let (mut scan_seq, mut odom_seq, mut k) = (0u64, 0u64, 0u32);
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        robot.step(tick.as_secs_f64());
        odom_seq += 1;
        odom.send_copy(robot.odometry(odom_seq, now_ns()))
            .map_err(|x| e(&x))?;
        k += 1;
        if k == n {
            k = 0;
            scan_seq += 1;
            let msg = robot.scan(scan_seq, 0);
            let stamp_ns = now_ns();
            let t = Truth {
                stamp_ns,
                seq: scan_seq,
                scan_seq,
                x_m: robot.truth.x_m,
                y_m: robot.truth.y_m,
                heading_rad: robot.truth.heading_rad,
            };
            truths.lock().unwrap_or_else(|p| p.into_inner()).push(t);
            // Stamp right before sending: the latency measured downstream starts here.
            scans
                .send_copy(LaserScan {
                    stamp_ns: now_ns(),
                    ..msg
                })
                .map_err(|x| e(&x))?;
            truth.send_copy(t).map_err(|x| e(&x))?;
        }
        next += tick;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now; // fell behind: do not burst
        }
    }
    Ok(scan_seq)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::builtin;

    #[test]
    fn the_office_script_stays_inside_and_returns() {
        let map = builtin("office").unwrap();
        let b = map.bounds();
        let mut r = Robot::new(map, Script::office_corridor());
        let period: f64 = r.script.legs.iter().map(|l| l.duration_s).sum();
        let mut prev = Point2::new(r.truth.x_m, r.truth.y_m);
        let n = (period / 0.05).ceil() as usize;
        for i in 0..n {
            // Whole 50 ms steps, the last one shortened to end exactly at the period.
            r.step(if i + 1 < n {
                0.05
            } else {
                period - 0.05 * (n - 1) as f64
            });
            let p = Point2::new(r.truth.x_m, r.truth.y_m);
            assert!(b.contains(p.x, p.y));
            assert!(
                !r.map.segment_blocked(prev, p, None),
                "drove through a wall at {p:?}"
            );
            prev = p;
        }
        assert!((r.truth.x_m - 1.0).abs() < 1e-6 && (r.truth.y_m - 4.85).abs() < 1e-6);
        assert!(
            (r.odom_heading_rad - 2.0 * PI).abs() < 1e-9,
            "two half turns"
        );
        assert!((r.translation_m - 14.0).abs() < 1e-9);
    }

    #[test]
    fn scans_see_the_corridor_walls() {
        let r = Robot::new(builtin("office").unwrap(), Script::office_corridor());
        let s = r.scan(1, 0);
        // Beam 0 looks south (−90°) from (1.1, 4.85): the corridor's south wall at 3.6 m is
        // 1.25 m away (the door gap at x 0.6–1.5 is beside it, the wall segment starts at 1.5).
        let right = s.ranges()[0];
        let left = s.ranges()[N_BEAMS - 1];
        assert!((left - 0.35).abs() < 1e-3, "north wall at 5.2: {left}");
        assert!(right > 1.2, "south: {right}");
        assert_eq!(s.ranges().len(), N_BEAMS);
    }
}
