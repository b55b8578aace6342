//! A small deterministic simulator shared by the localization scenario tests (included with
//! `#[path]`; it also checks itself here): ray-cast laser scans with clutter and 1 cm noise,
//! and skid-steer-like odometry errors (scale errors on translation and rotation, random walk).
#![allow(dead_code)]

use fuzzyloc_core::geometry::{angle_diff, Point2, Pose2};
use fuzzyloc_core::{Displacement, Localizer, Map, Scan};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub const ODOM_HZ: f64 = 50.0;
pub const SCAN_EVERY: usize = 10; // 5 Hz scans
pub const N_BEAMS: usize = 361;
pub const MAX_RANGE_M: f64 = 8.0;

/// The laser is 0.2 m ahead of the robot centre, facing forward.
pub fn mount() -> Pose2 {
    Pose2::new(0.2, 0.0, 0.0)
}

/// A truth trajectory at `ODOM_HZ` through `waypoints`: turn in place towards the next
/// waypoint, then drive straight to it (like a skid-steer platform).
pub fn trajectory(start: Pose2, waypoints: &[(f64, f64)], v_mps: f64, w_radps: f64) -> Vec<Pose2> {
    let dt = 1.0 / ODOM_HZ;
    let mut out = vec![start];
    let mut p = start;
    for &(x, y) in waypoints {
        let target = (y - p.y_m).atan2(x - p.x_m);
        loop {
            let e = angle_diff(target, p.heading_rad);
            if e.abs() < 1e-9 {
                break;
            }
            let step = e.clamp(-w_radps * dt, w_radps * dt);
            p.heading_rad = fuzzyloc_core::geometry::wrap_angle(p.heading_rad + step);
            out.push(p);
        }
        loop {
            let d = (x - p.x_m).hypot(y - p.y_m);
            if d < 1e-9 {
                break;
            }
            let s = d.min(v_mps * dt);
            p.x_m += s * p.heading_rad.cos();
            p.y_m += s * p.heading_rad.sin();
            out.push(p);
        }
    }
    out
}

/// Skid-steer-like odometry: the platform over-reports translation by `trans_scale` and
/// rotation by `rot_scale`, plus white noise on both.
pub struct Odometer {
    rng: ChaCha8Rng,
    pub trans_scale: f64,
    pub rot_scale: f64,
    pub trans_noise: f64,
    pub rot_noise_per_tick: f64,
}

impl Odometer {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            trans_scale: 1.02,
            rot_scale: 1.06,
            trans_noise: 0.02,
            rot_noise_per_tick: 0.001,
        }
    }
    pub fn measure(&mut self, from: &Pose2, to: &Pose2) -> Displacement {
        let d = Displacement::between(from, to);
        let ds = d.translation_m() * if d.dx_m < 0.0 { -1.0 } else { 1.0 };
        let moving = ds.abs() > 1e-9 || d.dtheta_rad.abs() > 1e-9;
        let n1: f64 = self.rng.gen_range(-1.0..1.0);
        let n2: f64 = self.rng.gen_range(-1.0..1.0);
        let ds_m = ds * (self.trans_scale + self.trans_noise * n1 * 1.7);
        let dth_m = d.dtheta_rad * self.rot_scale
            + if moving {
                self.rot_noise_per_tick * n2 * 1.7
            } else {
                0.0
            };
        Displacement::from_translation_rotation(ds_m, dth_m)
    }
}

/// The laser: 361 beams over 180°, 8 m, Gaussian-like noise of σ = 1 cm, clutter included.
pub struct Laser {
    rng: ChaCha8Rng,
    pub sigma_m: f64,
}

impl Laser {
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            sigma_m: 0.01,
        }
    }
    pub fn scan(&mut self, map: &Map, robot: &Pose2, stamp_ns: u64) -> Scan {
        let m = mount();
        let origin = robot.transform_point(Point2::new(m.x_m, m.y_m));
        let start = -std::f64::consts::FRAC_PI_2;
        let inc = std::f64::consts::PI / (N_BEAMS - 1) as f64;
        let mut ranges = Vec::with_capacity(N_BEAMS);
        for i in 0..N_BEAMS {
            let a = robot.heading_rad + m.heading_rad + start + i as f64 * inc;
            let r = match map.cast_ray(origin, a, MAX_RANGE_M, true) {
                Some(r) => {
                    // Sum of uniforms: σ = sigma_m, deterministic.
                    let n: f64 = (0..4).map(|_| self.rng.gen_range(-1.0..1.0)).sum::<f64>()
                        * (3.0f64 / 4.0).sqrt();
                    (r + self.sigma_m * n) as f32
                }
                None => f32::INFINITY,
            };
            ranges.push(r);
        }
        Scan::from_ranges(stamp_ns, start, inc, MAX_RANGE_M, ranges)
    }
}

/// Per scan: the estimate's pose, reliability, flags and hypotheses, and a digest of the belief.
pub type Trace = Vec<(u64, u64, u64, u64, bool, usize, u64)>;

/// Drives `loc` along `truth` with simulated odometry and scans of `map`.
pub fn drive(mut loc: Localizer, map: &Map, truth: &[Pose2]) -> Trace {
    let mut odo = Odometer::new(3);
    let mut laser = Laser::new(4);
    let mut out = Vec::new();
    for k in 1..truth.len() {
        loc.handle_odometry(odo.measure(&truth[k - 1], &truth[k]))
            .unwrap();
        if k % SCAN_EVERY == 0 {
            loc.handle_scan(&laser.scan(map, &truth[k], k as u64));
            let e = loc.estimate();
            let digest = loc
                .grid()
                .heights()
                .iter()
                .zip(loc.grid().centres_rad())
                .fold(0u64, |acc, (h, c)| {
                    acc.rotate_left(7) ^ u64::from(h.to_bits()) ^ (u64::from(c.to_bits()) << 32)
                });
            out.push((
                e.pose.x_m.to_bits(),
                e.pose.y_m.to_bits(),
                e.pose.heading_rad.to_bits(),
                e.reliability.to_bits(),
                e.localized,
                e.hypotheses.len(),
                digest,
            ));
        }
    }
    out
}

/// Position and heading error of an estimate against the truth.
pub fn errors(est: &Pose2, truth: &Pose2) -> (f64, f64) {
    (
        (est.x_m - truth.x_m).hypot(est.y_m - truth.y_m),
        angle_diff(est.heading_rad, truth.heading_rad).abs(),
    )
}

#[test]
fn trajectory_reaches_waypoints_and_odometry_is_biased() {
    let t = trajectory(
        Pose2::new(0.0, 0.0, 0.0),
        &[(1.0, 0.0), (1.0, 1.0)],
        0.5,
        1.0,
    );
    let end = t.last().unwrap();
    assert!((end.x_m - 1.0).abs() < 1e-9 && (end.y_m - 1.0).abs() < 1e-9);
    assert!((end.heading_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
    let mut odo = Odometer::new(1);
    let mut acc = Displacement::ZERO;
    for w in t.windows(2) {
        acc = acc.then(&odo.measure(&w[0], &w[1]));
    }
    // Over-reported rotation: about 6 % of 90°.
    assert!(
        (acc.dtheta_rad - 1.06 * std::f64::consts::FRAC_PI_2).abs() < 0.05,
        "{}",
        acc.dtheta_rad
    );
}

#[test]
fn laser_sees_the_walls() {
    let map = fuzzyloc_core::map::builtin("office").unwrap();
    let mut laser = Laser::new(2);
    let s = laser.scan(&map, &Pose2::new(1.2, 6.2, 0.0), 0);
    assert_eq!(s.len(), N_BEAMS);
    // Straight ahead from x = 1.4 in room C: the C/D divider at x = 5.5 (no clutter on the way).
    let mid = s.ranges_m[N_BEAMS / 2] as f64;
    assert!((mid - 4.1).abs() < 0.05, "{mid}");
}
