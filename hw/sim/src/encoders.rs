//! Wheel encoders of a skid-steer base, with the error sources that make its odometry "very
//! unreliable" (paper §II-B): wheel-diameter mismatch, slip that grows with turning (systematic
//! and random), quantisation and optional stalls.
//!
//! Model. The true body motion over a step is `(ds, dθ)`. With the nominal track width `b` (the
//! one the host's odometry uses) the wheel surfaces travel
//! `d_l = ds·(1+e) − (1+k)·b·dθ/2`, `d_r = ds·(1+e) + (1+k)·b·dθ/2`,
//! where `k` is the turn slip of the current turn manoeuvre (skidding makes the tracks spin more
//! than the body turns: an effective track wider than `b`) and `e` is the translation slip of
//! the current straight leg. `k = turn_slip + turn_slip_sigma·N(0,1)` is drawn once per turn and
//! `e = drive_slip_sigma·N(0,1)` once per leg, so the error grows with the angle turned (and the
//! distance driven), independent of the simulation step. A wheel whose diameter is `s` times
//! the nominal one turns `d/s` nominal-wheel distances: the encoder counts `d / s · ticks_per_m`
//! (cumulative, floored to whole ticks). During a stall both counters freeze.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::robot::BodyMotion;
use super::standard_normal;

/// The encoder error model. `Default` is the "very unreliable odometry" of the paper's ATRV Jr.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EncoderConfig {
    /// Encoder ticks per metre of (nominal) wheel travel, what the host converts with.
    pub ticks_per_m: f64,
    /// Track width the host's odometry uses (paper eq. 1–3 `b`), metres.
    pub track_width_m: f64,
    /// Actual / nominal diameter of the left wheels (1.0 = exact).
    pub left_diameter_scale: f64,
    /// Actual / nominal diameter of the right wheels.
    pub right_diameter_scale: f64,
    /// Systematic slip while turning: the tracks turn `(1 + turn_slip)` times what the body turns.
    pub turn_slip: f64,
    /// Standard deviation of the per-turn random slip (added to `turn_slip`).
    pub turn_slip_sigma: f64,
    /// Standard deviation of the per-leg translation scale error (0 = slip only while turning).
    pub drive_slip_sigma: f64,
    /// Mean number of spontaneous encoder stalls per minute (0 = never).
    pub stalls_per_min: f64,
    /// Duration of a spontaneous stall, seconds.
    pub stall_duration_s: f64,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        // 5–10 % systematic rotation error plus σ ≈ 0.1·|Δθ|, 1 % wheel mismatch, 2 %
        // translation noise per leg: "very unreliable" skid-steer odometry.
        Self {
            ticks_per_m: 4000.0,
            track_width_m: 0.55,
            left_diameter_scale: 1.0,
            right_diameter_scale: 1.01,
            turn_slip: 0.08,
            turn_slip_sigma: 0.10,
            drive_slip_sigma: 0.02,
            stalls_per_min: 0.0,
            stall_duration_s: 1.0,
        }
    }
}

impl EncoderConfig {
    /// A perfect encoder (no mismatch, no slip, no stalls), for tests and baselines.
    pub fn ideal() -> Self {
        Self {
            left_diameter_scale: 1.0,
            right_diameter_scale: 1.0,
            turn_slip: 0.0,
            turn_slip_sigma: 0.0,
            drive_slip_sigma: 0.0,
            stalls_per_min: 0.0,
            ..Self::default()
        }
    }

    /// Checks the values the model cannot work with; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            ("ticks_per_m", self.ticks_per_m),
            ("track_width_m", self.track_width_m),
            ("left_diameter_scale", self.left_diameter_scale),
            ("right_diameter_scale", self.right_diameter_scale),
        ];
        for (k, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{k}: must be a positive number, got {v}"));
            }
        }
        let nonneg = [
            ("turn_slip_sigma", self.turn_slip_sigma),
            ("drive_slip_sigma", self.drive_slip_sigma),
            ("stalls_per_min", self.stalls_per_min),
            ("stall_duration_s", self.stall_duration_s),
        ];
        for (k, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k}: must be a non-negative number, got {v}"));
            }
        }
        if !(self.turn_slip.is_finite() && self.turn_slip > -0.5 && self.turn_slip < 1.0) {
            return Err(format!(
                "turn_slip: {} is outside (-0.5, 1)",
                self.turn_slip
            ));
        }
        Ok(())
    }
}

/// Cumulative encoder state. Counters are `i64`; the wire protocols wrap them as they must.
#[derive(Debug, Clone)]
pub struct Encoders {
    cfg: EncoderConfig,
    /// Exact (unquantised) counts.
    acc_ticks: [f64; 2],
    /// Measured wheel distances (nominal-wheel metres), cumulative: what a perfect counter
    /// with infinite resolution would report.
    measured_m: [f64; 2],
    turn_k: f64,
    drive_e: f64,
    was_turning: bool,
    was_driving: bool,
    stalled_until_ns: u64,
    /// Offset subtracted from the counts after a host's reset (`r` of ros_arduino_bridge).
    zero: [i64; 2],
}

impl Encoders {
    pub fn new(cfg: EncoderConfig) -> Self {
        Self {
            turn_k: cfg.turn_slip,
            cfg,
            acc_ticks: [0.0; 2],
            measured_m: [0.0; 2],
            drive_e: 0.0,
            was_turning: false,
            was_driving: false,
            stalled_until_ns: 0,
            zero: [0; 2],
        }
    }

    pub fn config(&self) -> &EncoderConfig {
        &self.cfg
    }

    /// Accounts for one step of true body motion ending at `t_ns`.
    pub fn step(&mut self, m: BodyMotion, dt_s: f64, t_ns: u64, rng: &mut ChaCha8Rng) {
        let turning = m.dtheta_rad != 0.0;
        let driving = m.ds_m != 0.0;
        if turning && !self.was_turning {
            self.turn_k = self.cfg.turn_slip + self.cfg.turn_slip_sigma * standard_normal(rng);
        }
        if driving && !self.was_driving {
            self.drive_e = self.cfg.drive_slip_sigma * standard_normal(rng);
        }
        self.was_turning = turning;
        self.was_driving = driving;
        if self.cfg.stalls_per_min > 0.0 && rng.gen::<f64>() < self.cfg.stalls_per_min / 60.0 * dt_s
        {
            self.stall_until(t_ns + (self.cfg.stall_duration_s * 1e9) as u64);
        }
        if t_ns < self.stalled_until_ns {
            return;
        }
        let half = 0.5 * (1.0 + self.turn_k) * self.cfg.track_width_m * m.dtheta_rad;
        let ds = m.ds_m * (1.0 + self.drive_e);
        let wheel = [ds - half, ds + half];
        let scale = [self.cfg.left_diameter_scale, self.cfg.right_diameter_scale];
        for i in 0..2 {
            let d = wheel[i] / scale[i];
            self.measured_m[i] += d;
            self.acc_ticks[i] += d * self.cfg.ticks_per_m;
        }
    }

    /// Freezes both counters until `t_ns` (a stall event).
    pub fn stall_until(&mut self, t_ns: u64) {
        self.stalled_until_ns = self.stalled_until_ns.max(t_ns);
    }

    pub fn is_stalled(&self, t_ns: u64) -> bool {
        t_ns < self.stalled_until_ns
    }

    /// Cumulative counts `[left, right]` since the last [`Encoders::reset`], whole ticks.
    pub fn ticks(&self) -> [i64; 2] {
        [
            self.acc_ticks[0].floor() as i64 - self.zero[0],
            self.acc_ticks[1].floor() as i64 - self.zero[1],
        ]
    }

    /// Zeroes the reported counts (the host's encoder reset).
    pub fn reset(&mut self) {
        self.zero = [
            self.acc_ticks[0].floor() as i64,
            self.acc_ticks[1].floor() as i64,
        ];
    }

    /// Cumulative measured wheel distances `[left, right]` in nominal-wheel metres (unquantised).
    pub fn measured_wheels_m(&self) -> [f64; 2] {
        self.measured_m
    }

    /// What an rFLEX base reports from the same wheels: cumulative translation and rotation
    /// ticks (`(l+r)/2 · dist_ticks_per_m`, `(r−l)/b · angle_ticks_per_rad`), floored.
    pub fn rflex_counts(&self, dist_ticks_per_m: f64, angle_ticks_per_rad: f64) -> (i64, i64) {
        let [l, r] = self.measured_m;
        let trans = 0.5 * (l + r) * dist_ticks_per_m;
        let rot = (r - l) / self.cfg.track_width_m * angle_ticks_per_rad;
        (trans.floor() as i64, rot.floor() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::geometry::Pose2;
    use fuzzyloc_core::odometry::{Displacement, WheelDisplacement};
    use rand::SeedableRng;

    fn drive(enc: &mut Encoders, motion: BodyMotion, steps: usize, rng: &mut ChaCha8Rng) {
        for k in 0..steps {
            enc.step(motion, 0.001, (k as u64 + 1) * 1_000_000, rng);
        }
    }

    /// Dead reckoning from the counts (what the host does): eq. 1–3 on tick deltas.
    fn dead_reckon(enc_cfg: &EncoderConfig, ticks: &[[i64; 2]]) -> Pose2 {
        let mut pose = Pose2::IDENTITY;
        for w in ticks.windows(2) {
            let d = WheelDisplacement {
                left_m: (w[1][0] - w[0][0]) as f64 / enc_cfg.ticks_per_m,
                right_m: (w[1][1] - w[0][1]) as f64 / enc_cfg.ticks_per_m,
            };
            pose = pose.compose(&Displacement::from_wheels(d, enc_cfg.track_width_m).as_pose());
        }
        pose
    }

    #[test]
    fn mismatched_wheels_curve_the_predicted_way() {
        // Right wheels 1 % larger: they count 1 % less, so the odometry curves to the right
        // (clockwise) at dθ/ds = (1/s_r − 1/s_l)/b while the robot really drives straight.
        let cfg = EncoderConfig {
            right_diameter_scale: 1.01,
            ..EncoderConfig::ideal()
        };
        let mut enc = Encoders::new(cfg.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut samples = vec![enc.ticks()];
        for _ in 0..100 {
            drive(
                &mut enc,
                BodyMotion {
                    ds_m: 0.0005,
                    dtheta_rad: 0.0,
                },
                100,
                &mut rng,
            ); // 5 cm
            samples.push(enc.ticks());
        }
        let p = dead_reckon(&cfg, &samples);
        let predicted = (1.0 / 1.01 - 1.0) / cfg.track_width_m * 5.0;
        assert!(p.heading_rad < 0.0, "curves clockwise: {p:?}");
        assert!(
            (p.heading_rad - predicted).abs() < 0.002,
            "{} vs {predicted}",
            p.heading_rad
        );
        assert!(p.y_m < -0.1, "drifts to the right: {p:?}");
    }

    #[test]
    fn slip_only_while_turning_when_so_configured() {
        let cfg = EncoderConfig {
            turn_slip: 0.2,
            turn_slip_sigma: 0.05,
            ..EncoderConfig::ideal()
        };
        let mut enc = Encoders::new(cfg.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        drive(
            &mut enc,
            BodyMotion {
                ds_m: 0.0004,
                dtheta_rad: 0.0,
            },
            5000,
            &mut rng,
        ); // 2 m
        let [l, r] = enc.measured_wheels_m();
        assert!(
            (l - 2.0).abs() < 1e-9 && (r - 2.0).abs() < 1e-9,
            "no slip driving straight: {l} {r}"
        );
        let before = enc.measured_wheels_m();
        let dth = std::f64::consts::FRAC_PI_2 / 3000.0;
        drive(
            &mut enc,
            BodyMotion {
                ds_m: 0.0,
                dtheta_rad: dth,
            },
            3000,
            &mut rng,
        ); // 90° left
        let after = enc.measured_wheels_m();
        let odo_rot = ((after[1] - before[1]) - (after[0] - before[0])) / cfg.track_width_m;
        let k = odo_rot / std::f64::consts::FRAC_PI_2 - 1.0;
        assert!(
            k > 0.2 - 4.0 * 0.05 && k < 0.2 + 4.0 * 0.05 && (k - 0.2).abs() > 1e-6,
            "slip {k}"
        );
        // And driving straight again adds no rotation error.
        drive(
            &mut enc,
            BodyMotion {
                ds_m: 0.0004,
                dtheta_rad: 0.0,
            },
            2500,
            &mut rng,
        );
        let end = enc.measured_wheels_m();
        assert!(((end[1] - after[1]) - (end[0] - after[0])).abs() < 1e-9);
    }

    #[test]
    fn turn_slip_error_grows_with_the_angle_turned() {
        let cfg = EncoderConfig {
            turn_slip: 0.1,
            turn_slip_sigma: 0.0,
            ..EncoderConfig::ideal()
        };
        for turns in [1usize, 4] {
            let mut enc = Encoders::new(cfg.clone());
            let mut rng = ChaCha8Rng::seed_from_u64(3);
            let dth = std::f64::consts::FRAC_PI_2 / 1000.0;
            for _ in 0..turns {
                drive(
                    &mut enc,
                    BodyMotion {
                        ds_m: 0.0,
                        dtheta_rad: dth,
                    },
                    1000,
                    &mut rng,
                );
                drive(
                    &mut enc,
                    BodyMotion {
                        ds_m: 0.001,
                        dtheta_rad: 0.0,
                    },
                    100,
                    &mut rng,
                );
            }
            let [l, r] = enc.measured_wheels_m();
            let err = (r - l) / cfg.track_width_m - turns as f64 * std::f64::consts::FRAC_PI_2;
            assert!(
                (err - 0.1 * turns as f64 * std::f64::consts::FRAC_PI_2).abs() < 1e-9,
                "{err}"
            );
        }
    }

    #[test]
    fn counts_are_quantised_and_freeze_during_a_stall() {
        let cfg = EncoderConfig {
            ticks_per_m: 100.0,
            ..EncoderConfig::ideal()
        };
        let mut enc = Encoders::new(cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        enc.step(
            BodyMotion {
                ds_m: 0.0149,
                dtheta_rad: 0.0,
            },
            0.001,
            1_000_000,
            &mut rng,
        );
        assert_eq!(enc.ticks(), [1, 1], "1.49 ticks read as 1");
        enc.stall_until(10_000_000);
        enc.step(
            BodyMotion {
                ds_m: 1.0,
                dtheta_rad: 0.0,
            },
            0.001,
            2_000_000,
            &mut rng,
        );
        assert!(enc.is_stalled(2_000_000));
        assert_eq!(enc.ticks(), [1, 1], "frozen");
        enc.step(
            BodyMotion {
                ds_m: 0.01,
                dtheta_rad: 0.0,
            },
            0.001,
            11_000_000,
            &mut rng,
        );
        assert_eq!(enc.ticks(), [2, 2]);
        enc.reset();
        assert_eq!(enc.ticks(), [0, 0]);
        let (t, r) = enc.rflex_counts(90810.0, 37000.0);
        assert_eq!((t, r), ((0.0249f64 * 90810.0).floor() as i64, 0));
    }
}
