//! The SICK LMS 2xx sensor model: ray casting from the laser's mounting pose, range noise,
//! dropouts, the reserved range codes, units and variants, and the scan timing of the spinning
//! mirror.

use fuzzyloc_core::geometry::{Point2, Pose2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::standard_normal;
use super::world::World;
use fuzzyloc_codecs::sick::protocol::{MeasuringMode, Units, Variant};

/// Mirror revolutions per second.
pub const MIRROR_HZ: f64 = 75.0;

/// Measured-value unit (configuration block E; bits 14–15 of the B0 count word).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum RangeUnit {
    #[default]
    Mm,
    Cm,
}

impl From<RangeUnit> for Units {
    fn from(u: RangeUnit) -> Units {
        match u {
            RangeUnit::Mm => Units::Millimetres,
            RangeUnit::Cm => Units::Centimetres,
        }
    }
}

impl From<Units> for RangeUnit {
    fn from(u: Units) -> RangeUnit {
        match u {
            Units::Millimetres => RangeUnit::Mm,
            Units::Centimetres => RangeUnit::Cm,
        }
    }
}

impl RangeUnit {
    pub fn metres(&self) -> f64 {
        match self {
            RangeUnit::Mm => 0.001,
            RangeUnit::Cm => 0.01,
        }
    }
}

/// The range bits of a value word and the reserved codes, for a measuring mode (block D).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RangeCodes {
    /// 13, 14, 15 or 16 range bits.
    pub bits: u32,
}

impl RangeCodes {
    /// The codes of measuring mode `mode` (block D; range bits from the codec's
    /// [`MeasuringMode::range_bits`]); `None` for modes without ranges and for the 16-bit mode,
    /// which has no reserved codes for the model to send.
    pub fn for_mode(mode: u8) -> Option<Self> {
        let m = MeasuringMode(mode);
        if !m.has_reserved_codes() {
            return None;
        }
        m.range_bits().map(|bits| Self { bits })
    }
    fn all_ones(&self) -> u16 {
        ((1u32 << self.bits) - 1) as u16
    }
    /// "Measurement not valid" (0x1FFF in 13-bit modes): a dropout.
    pub fn invalid(&self) -> u16 {
        self.all_ones()
    }
    /// "Dazzling" (0x1FFE).
    pub fn dazzle(&self) -> u16 {
        self.all_ones() - 1
    }
    /// "Measured value > maximum" (0x1FF7): no return within range.
    pub fn beyond_max(&self) -> u16 {
        self.all_ones() - 8
    }
    /// The largest valid value (8182 in 13-bit modes).
    pub fn max_valid(&self) -> u16 {
        self.all_ones() - 9
    }
    /// Whether a value (range bits only) is one of the reserved codes.
    pub fn is_reserved(&self, v: u16) -> bool {
        v > self.max_valid()
    }
}

/// Laser parameters of a scenario. Angles in the file are degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LaserConfig {
    /// Laser pose on the robot `[x_m, y_m, heading_deg]` (the daemon's `laser_mount`).
    pub mount: [f64; 3],
    /// Initial scan angle (180 or 100). The host may change it with 0x3B.
    pub angle_deg: u16,
    /// Initial resolution in 1/100° (100, 50, 25).
    pub resolution_cdeg: u16,
    /// Initial unit (`"mm"` or `"cm"`). The host may change it with 0x77.
    pub units: RangeUnit,
    /// Initial measuring mode (configuration block D; 0 = 8 m / 80 m, 13-bit ranges).
    pub measuring_mode: u8,
    /// Physical reach of the sensor, metres; farther targets read "measured value > maximum".
    /// 0 = the largest value the units and mode can express (8.182 m in mm mode 0).
    pub max_range_m: f64,
    /// Gaussian range noise, metres (σ).
    pub range_sigma_m: f64,
    /// Probability that a beam reads "measurement not valid" instead of a range.
    pub dropout_prob: f64,
    /// Probability that a beam reads "dazzling".
    pub dazzle_prob: f64,
}

impl Default for LaserConfig {
    fn default() -> Self {
        Self {
            mount: [0.2, 0.0, 0.0],
            angle_deg: 180,
            resolution_cdeg: 100,
            units: RangeUnit::Mm,
            measuring_mode: 0,
            max_range_m: 0.0,
            range_sigma_m: 0.01,
            dropout_prob: 0.002,
            dazzle_prob: 0.0,
        }
    }
}

impl LaserConfig {
    pub fn variant(&self) -> Option<Variant> {
        Some(Variant {
            angle_deg: self.angle_deg,
            resolution_cdeg: self.resolution_cdeg,
        })
        .filter(Variant::is_supported)
    }

    pub fn mount_pose(&self) -> Pose2 {
        Pose2::new(self.mount[0], self.mount[1], self.mount[2].to_radians())
    }

    /// Checks the values the model cannot work with; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.variant().is_none() {
            return Err(format!(
                "angle_deg/resolution_cdeg: {}°/{} is not an LMS variant (180/100, 180/50, 100/100, 100/50, 100/25)",
                self.angle_deg, self.resolution_cdeg
            ));
        }
        if RangeCodes::for_mode(self.measuring_mode).is_none() {
            return Err(format!(
                "measuring_mode: {:#04x} is not a range mode the model knows",
                self.measuring_mode
            ));
        }
        if !self.mount.iter().all(|v| v.is_finite()) {
            return Err("mount: must be three finite numbers [x_m, y_m, heading_deg]".into());
        }
        for (k, v) in [
            ("max_range_m", self.max_range_m),
            ("range_sigma_m", self.range_sigma_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{k}: must be a non-negative number, got {v}"));
            }
        }
        for (k, v) in [
            ("dropout_prob", self.dropout_prob),
            ("dazzle_prob", self.dazzle_prob),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{k}: {v} is not a probability"));
            }
        }
        Ok(())
    }
}

/// One simulated sweep: the raw words the LMS sends and what is known about it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimScan {
    /// The LMS's own scan counter (mirror scans since power-up, including unsent ones).
    pub seq: u64,
    /// True acquisition time (completion of the sweep), simulation nanoseconds.
    pub stamp_ns: u64,
    /// True robot pose at acquisition.
    pub robot_pose: Pose2,
    /// True laser pose at acquisition (robot pose ∘ mount).
    pub laser_pose: Pose2,
    pub variant: Option<Variant>,
    pub unit: RangeUnit,
    pub measuring_mode: u8,
    /// Value words, range bits only (no field flags), exactly as encoded in the B0 telegram.
    pub values: Vec<u16>,
}

impl SimScan {
    /// Ranges as a driver decodes them: value × unit, NaN for reserved codes.
    pub fn ranges_m(&self) -> Vec<f32> {
        let codes = RangeCodes::for_mode(self.measuring_mode).unwrap_or(RangeCodes { bits: 13 });
        let unit = self.unit.metres();
        self.values
            .iter()
            .map(|&v| {
                if codes.is_reserved(v) {
                    f32::NAN
                } else {
                    (v as f64 * unit) as f32
                }
            })
            .collect()
    }
}

/// The laser model: stateless apart from its configuration; noise comes from a per-scan RNG
/// seeded by `(seed, seq)`, so a scan is the same whichever scans were sent before it.
#[derive(Debug, Clone)]
pub struct LaserModel {
    pub cfg: LaserConfig,
    seed: u64,
}

impl LaserModel {
    pub fn new(cfg: LaserConfig, seed: u64) -> Self {
        Self { cfg, seed }
    }

    /// Casts scan `seq` at time `t_ns` from `robot_pose` in the given variant, unit and mode
    /// into `out` (its buffer is reused). The whole sweep is cast from one pose: the motion
    /// during the 13–53 ms of a sweep is below the model's noise.
    #[allow(clippy::too_many_arguments)]
    pub fn scan_into(
        &self,
        world: &World,
        robot_pose: Pose2,
        t_ns: u64,
        seq: u64,
        variant: Variant,
        unit: RangeUnit,
        measuring_mode: u8,
        out: &mut SimScan,
    ) {
        let codes = RangeCodes::for_mode(measuring_mode).unwrap_or(RangeCodes { bits: 13 });
        let laser = robot_pose.compose(&self.cfg.mount_pose());
        let code_max_m = codes.max_valid() as f64 * unit.metres();
        let reach_m = if self.cfg.max_range_m > 0.0 {
            self.cfg.max_range_m.min(code_max_m)
        } else {
            code_max_m
        };
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ 0x1a5e_5ca1_0000_0000);
        rng.set_stream(seq);
        let t_s = t_ns as f64 * 1e-9;
        let origin = Point2::new(laser.x_m, laser.y_m);
        out.seq = seq;
        out.stamp_ns = t_ns;
        out.robot_pose = robot_pose;
        out.laser_pose = laser;
        out.variant = Some(variant);
        out.unit = unit;
        out.measuring_mode = measuring_mode;
        out.values.clear();
        let (a0, da) = (variant.start_angle_rad(), variant.increment_rad());
        for i in 0..variant.n_values() {
            // Draw every random number for every beam so beam i's noise does not depend on
            // what the other beams hit.
            let u_drop: f64 = rng.gen();
            let u_dazzle: f64 = rng.gen();
            let n = standard_normal(&mut rng);
            let angle = laser.heading_rad + a0 + i as f64 * da;
            let v = if u_drop < self.cfg.dropout_prob {
                codes.invalid()
            } else if u_dazzle < self.cfg.dazzle_prob {
                codes.dazzle()
            } else {
                match world.cast_ray(origin, angle, reach_m, t_s) {
                    None => codes.beyond_max(),
                    Some(r) => {
                        let noisy = (r + self.cfg.range_sigma_m * n).max(0.0);
                        let q = (noisy / unit.metres()).round();
                        if q > codes.max_valid() as f64 {
                            codes.beyond_max()
                        } else {
                            q as u16
                        }
                    }
                }
            };
            out.values.push(v);
        }
    }
}

/// When complete scans exist and which one the transmitter sends next.
///
/// The mirror completes scan `k` at `origin + (k+1)·period`. Whenever the serial line is idle
/// in continuous mode, the LMS sends the most recent complete scan it has not sent yet, or
/// waits for the next one. So the scan rate is `1/max(period, t_tx)` when `t_tx` is not a
/// multiple of the period (180°/1° at 38400 baud: 372 B take 96.9 ms → 10.3 Hz, Player's
/// observed "10 Hz"), and at 500000 baud it is the mirror rate (75 Hz, 37.5 Hz). The acquisition
/// time of the sent scan is its completion time, which may be up to one period before it starts
/// on the wire. (The alternative model, "one scan every ceil(t_tx/period)·period", would give
/// 9.4 Hz, 6 % below the observed 10 Hz.)
#[derive(Debug, Clone)]
pub struct ScanScheduler {
    origin_ns: u64,
    period_ns: u64,
    /// Index (relative to `origin_ns`) of the next scan not yet sent or skipped.
    next_unsent: u64,
    /// Scan counter at `origin_ns` (counts survive variant changes).
    seq_base: u64,
}

impl ScanScheduler {
    pub fn new(origin_ns: u64, period_ns: u64) -> Self {
        Self {
            origin_ns,
            period_ns: period_ns.max(1),
            next_unsent: 0,
            seq_base: 0,
        }
    }

    /// Restarts the mirror clock (after a variant change or a power cycle), keeping the counter
    /// increasing.
    pub fn restart(&mut self, now_ns: u64, period_ns: u64) {
        self.seq_base = self.completed_count(now_ns);
        self.origin_ns = now_ns;
        self.period_ns = period_ns.max(1);
        self.next_unsent = 0;
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Scans completed since power-up by `now_ns`.
    pub fn completed_count(&self, now_ns: u64) -> u64 {
        self.seq_base + now_ns.saturating_sub(self.origin_ns) / self.period_ns
    }

    /// Time the next scan completes after `now_ns`.
    pub fn next_completion_ns(&self, now_ns: u64) -> u64 {
        let k = now_ns.saturating_sub(self.origin_ns) / self.period_ns;
        self.origin_ns + (k + 1) * self.period_ns
    }

    /// The newest complete, unsent scan at `now_ns` as `(seq, acquisition_ns)`; older unsent
    /// ones are skipped (the LMS does not queue scans).
    pub fn take_latest(&mut self, now_ns: u64) -> Option<(u64, u64)> {
        let done = now_ns.saturating_sub(self.origin_ns) / self.period_ns;
        if done == 0 || done - 1 < self.next_unsent {
            return None;
        }
        let k = done - 1;
        self.next_unsent = k + 1;
        Some((self.seq_base + k, self.origin_ns + (k + 1) * self.period_ns))
    }

    /// Drops every complete scan (used when streaming starts, so the first scan is fresh).
    pub fn skip_to(&mut self, now_ns: u64) {
        self.next_unsent = now_ns.saturating_sub(self.origin_ns) / self.period_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::{Map, Wall};

    #[test]
    fn variants_counts_and_periods() {
        assert_eq!(Variant::A180_R100.n_values(), 181);
        assert_eq!(Variant::A180_R50.n_values(), 361);
        assert_eq!(Variant::A100_R25.n_values(), 401);
        assert_eq!(
            LaserConfig {
                resolution_cdeg: 25,
                ..LaserConfig::default()
            }
            .variant(),
            None
        );
        assert_eq!(Variant::A180_R50.scan_period_ns(), 26_666_666);
        assert!((Variant::A100_R50.start_angle_rad() + 50f64.to_radians()).abs() < 1e-12);
        let c = RangeCodes::for_mode(0).unwrap();
        assert_eq!(
            (c.invalid(), c.dazzle(), c.beyond_max(), c.max_valid()),
            (0x1FFF, 0x1FFE, 0x1FF7, 8182)
        );
        assert_eq!(RangeCodes::for_mode(3).unwrap().beyond_max(), 0x3FF7);
        assert_eq!(RangeCodes::for_mode(0x0F), None);
    }

    #[test]
    fn noise_free_scan_of_a_wall_is_exact() {
        let world = World::new(Map::new("w", vec![Wall::new(3.0, -20.0, 3.0, 20.0)]));
        let cfg = LaserConfig {
            mount: [0.5, 0.0, 0.0],
            range_sigma_m: 0.0,
            dropout_prob: 0.0,
            ..LaserConfig::default()
        };
        let model = LaserModel::new(cfg, 1);
        let mut s = SimScan::default();
        model.scan_into(
            &world,
            Pose2::IDENTITY,
            5,
            9,
            Variant::A180_R100,
            RangeUnit::Mm,
            0,
            &mut s,
        );
        assert_eq!(s.values.len(), 181);
        assert_eq!(s.values[90], 2500, "straight ahead from x = 0.5");
        // 60° to the left: 2.5 / cos 60° = 5 m.
        assert_eq!(s.values[150], 5000);
        // Along the wall (90°): no hit within 8.182 m.
        assert_eq!(s.values[180], 0x1FF7);
        assert!(s.ranges_m()[180].is_nan());
        assert_eq!(s.ranges_m()[90], 2.5);
        let mut cm = SimScan::default();
        model.scan_into(
            &world,
            Pose2::IDENTITY,
            5,
            9,
            Variant::A180_R100,
            RangeUnit::Cm,
            0,
            &mut cm,
        );
        assert_eq!(cm.values[90], 250);
        assert_eq!(cm.values[180], 0x1FF7, "parallel to the wall: never hit");
    }

    #[test]
    fn noise_is_per_scan_deterministic_and_dropouts_use_the_reserved_code() {
        let world = World::new(Map::new("w", vec![Wall::new(3.0, -20.0, 3.0, 20.0)]));
        let cfg = LaserConfig {
            range_sigma_m: 0.02,
            dropout_prob: 0.1,
            ..LaserConfig::default()
        };
        let model = LaserModel::new(cfg, 42);
        let (mut a, mut b, mut c) = (SimScan::default(), SimScan::default(), SimScan::default());
        let pose = Pose2::new(0.0, 0.0, 0.1);
        model.scan_into(
            &world,
            pose,
            0,
            3,
            Variant::A180_R50,
            RangeUnit::Mm,
            0,
            &mut a,
        );
        model.scan_into(
            &world,
            pose,
            0,
            4,
            Variant::A180_R50,
            RangeUnit::Mm,
            0,
            &mut b,
        );
        model.scan_into(
            &world,
            pose,
            0,
            3,
            Variant::A180_R50,
            RangeUnit::Mm,
            0,
            &mut c,
        );
        assert_eq!(a, c);
        assert_ne!(a.values, b.values);
        let drops = a.values.iter().filter(|&&v| v == 0x1FFF).count();
        assert!((15..=60).contains(&drops), "≈10 % of 361 dropped: {drops}");
    }

    #[test]
    fn scheduler_sends_the_latest_complete_scan_only() {
        let mut s = ScanScheduler::new(0, 10);
        assert_eq!(s.take_latest(9), None);
        assert_eq!(s.take_latest(10), Some((0, 10)));
        assert_eq!(s.take_latest(15), None);
        // The line was busy until 47: scans 1–3 completed, only 3 is sent.
        assert_eq!(s.take_latest(47), Some((3, 40)));
        assert_eq!(s.next_completion_ns(47), 50);
        s.restart(47, 20);
        assert_eq!(s.take_latest(67), Some((4, 67)));
    }
}
