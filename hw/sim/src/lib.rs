//! The simulated world the emulated devices sense. No I/O and no clock: time is
//! passed in (nanoseconds since the start of the run) and every random number comes from
//! ChaCha generators seeded by the scenario's seed, so a run is a pure function of the scenario.
//!
//! * [`world`]: walls + clutter of a [`fuzzyloc_core::Map`] plus moving objects (people).
//! * [`robot`]: the skid-steer ATRV Jr following waypoints; its true pose by exact kinematics.
//! * [`encoders`]: wheel encoder ticks with diameter mismatch, turn slip, quantisation, stalls.
//! * [`laser`]: the SICK LMS model (ray cast, noise, dropouts, reserved codes) and scan timing.
//! * [`scenario`]: the scenario TOML format (world, path, devices, faults, timed events).
//! * [`Simulation`]: all of it stepped together at a fixed step.
//! * [`export`]: a simulated run as CARMEN-style records (true pose + odometry per scan).

pub mod encoders;
pub mod export;
pub mod laser;
pub mod robot;
pub mod scenario;
pub mod world;

use std::collections::VecDeque;

use fuzzyloc_core::geometry::{wrap_angle, Pose2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use encoders::{EncoderConfig, Encoders};
pub use fuzzyloc_codecs::sick::protocol::Variant as LmsVariant;
pub use laser::{LaserConfig, LaserModel, RangeCodes, RangeUnit, ScanScheduler, SimScan};
pub use robot::{BodyMotion, PathConfig, Phase, Robot};
pub use scenario::{Scenario, ScenarioError};
pub use world::{MovingCircle, World};

/// A standard normal variate (Box–Muller; `rand` 0.8 has no normal distribution without
/// `rand_distr`, and one formula is all we need).
pub fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.gen::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Everything the simulation needs besides the world.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub seed: u64,
    /// Fixed simulation step, nanoseconds (1 ms by default).
    pub step_ns: u64,
    pub path: PathConfig,
    pub encoders: EncoderConfig,
    pub laser: LaserConfig,
}

/// How far back [`Simulation::pose_at`] can look.
const HISTORY_NS: u64 = 3_000_000_000;

/// The world, the robot, its encoders and its laser, stepped together.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub world: World,
    robot: Robot,
    encoders: Encoders,
    laser: LaserModel,
    rng: ChaCha8Rng,
    step_ns: u64,
    t_ns: u64,
    /// `(time, true pose)` after every step of the last [`HISTORY_NS`].
    history: VecDeque<(u64, Pose2)>,
}

impl Simulation {
    pub fn new(world: World, cfg: SimConfig) -> Self {
        let robot = Robot::new(cfg.path);
        let mut history = VecDeque::new();
        history.push_back((0, robot.pose()));
        Self {
            world,
            robot,
            encoders: Encoders::new(cfg.encoders),
            laser: LaserModel::new(cfg.laser, cfg.seed),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            step_ns: cfg.step_ns.max(1),
            t_ns: 0,
            history,
        }
    }

    /// Current simulation time, nanoseconds since the start.
    pub fn time_ns(&self) -> u64 {
        self.t_ns
    }

    /// Steps the simulation until its time reaches `t_ns` (whole steps; never goes back).
    pub fn advance_to(&mut self, t_ns: u64) {
        let dt_s = self.step_ns as f64 * 1e-9;
        while self.t_ns + self.step_ns <= t_ns {
            let m = self.robot.step(dt_s);
            self.t_ns += self.step_ns;
            self.encoders.step(m, dt_s, self.t_ns, &mut self.rng);
            self.history.push_back((self.t_ns, self.robot.pose()));
            while self.history.len() > 2 && self.history[0].0 + HISTORY_NS < self.t_ns {
                self.history.pop_front();
            }
        }
    }

    pub fn true_pose(&self) -> Pose2 {
        self.robot.pose()
    }

    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// True pose at time `t_ns` (linear interpolation between steps; clamped to the history).
    pub fn pose_at(&self, t_ns: u64) -> Pose2 {
        let h = &self.history;
        let idx = h.partition_point(|&(t, _)| t <= t_ns);
        if idx == 0 {
            return h[0].1;
        }
        if idx >= h.len() {
            return h[h.len() - 1].1;
        }
        let (t0, p0) = h[idx - 1];
        let (t1, p1) = h[idx];
        let f = (t_ns - t0) as f64 / (t1 - t0) as f64;
        // A kidnap makes a jump inside one step: take the later pose rather than a blend.
        if (p1.x_m - p0.x_m).hypot(p1.y_m - p0.y_m) > 0.5 {
            return if f < 1.0 { p0 } else { p1 };
        }
        let dth = wrap_angle(p1.heading_rad - p0.heading_rad);
        Pose2::new(
            p0.x_m + f * (p1.x_m - p0.x_m),
            p0.y_m + f * (p1.y_m - p0.y_m),
            wrap_angle(p0.heading_rad + f * dth),
        )
    }

    /// Teleports the robot (a kidnap); the encoders see nothing of it.
    pub fn kidnap(&mut self, pose: Pose2) {
        self.robot.teleport(pose);
        self.history.push_back((self.t_ns, self.robot.pose()));
    }

    pub fn encoders(&self) -> &Encoders {
        &self.encoders
    }

    pub fn encoders_mut(&mut self) -> &mut Encoders {
        &mut self.encoders
    }

    /// Freezes the encoder counts for `duration_ns` from now (a stall event).
    pub fn stall_encoders(&mut self, duration_ns: u64) {
        self.encoders.stall_until(self.t_ns + duration_ns);
    }

    pub fn laser(&self) -> &LaserModel {
        &self.laser
    }

    /// Casts scan `seq` completed at `t_ns` (within the pose history) into `out`.
    pub fn scan_into(
        &self,
        seq: u64,
        t_ns: u64,
        variant: LmsVariant,
        unit: RangeUnit,
        mode: u8,
        out: &mut SimScan,
    ) {
        let pose = self.pose_at(t_ns);
        self.laser
            .scan_into(&self.world, pose, t_ns, seq, variant, unit, mode, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::{Map, Wall};

    fn sim(seed: u64) -> Simulation {
        let world = World::new(Map::new(
            "room",
            vec![
                Wall::new(0.0, 0.0, 6.0, 0.0),
                Wall::new(6.0, 0.0, 6.0, 4.0),
                Wall::new(6.0, 4.0, 0.0, 4.0),
                Wall::new(0.0, 4.0, 0.0, 0.0),
            ],
        ));
        let path = PathConfig {
            start: [1.0, 1.0, 0.0],
            waypoints: vec![[5.0, 1.0], [5.0, 3.0], [1.0, 3.0], [1.0, 1.0]],
            speed_m_s: 0.5,
            turn_rate_deg_s: 45.0,
            looped: true,
        };
        Simulation::new(
            world,
            SimConfig {
                seed,
                step_ns: 1_000_000,
                path,
                encoders: EncoderConfig::default(),
                laser: LaserConfig::default(),
            },
        )
    }

    #[test]
    fn runs_are_deterministic_from_the_seed() {
        let (mut a, mut b, mut c) = (sim(5), sim(5), sim(6));
        // Advancing in different chunks must not change anything.
        for k in 1..=200 {
            a.advance_to(k * 50_000_000);
        }
        b.advance_to(10_000_000_000);
        c.advance_to(10_000_000_000);
        assert_eq!(a.true_pose(), b.true_pose());
        assert_eq!(a.encoders().ticks(), b.encoders().ticks());
        assert_ne!(
            a.encoders().ticks(),
            c.encoders().ticks(),
            "another seed, other slip"
        );
        let (mut sa, mut sb) = (SimScan::default(), SimScan::default());
        a.scan_into(
            77,
            9_990_000_000,
            LmsVariant::A180_R100,
            RangeUnit::Mm,
            0,
            &mut sa,
        );
        b.scan_into(
            77,
            9_990_000_000,
            LmsVariant::A180_R100,
            RangeUnit::Mm,
            0,
            &mut sb,
        );
        assert_eq!(sa, sb);
    }

    #[test]
    fn pose_history_interpolates_between_steps() {
        let mut s = sim(1);
        s.advance_to(6_000_000_000);
        let p = s.pose_at(4_000_500_000);
        assert!((p.x_m - (1.0 + 0.5 * 4.0005)).abs() < 1e-3, "{p:?}");
        // Turning in place at (5, 1) from t = 8 s at 45°/s.
        s.advance_to(10_000_000_000);
        let q = s.pose_at(9_000_000_000);
        assert!(
            (q.x_m - 5.0).abs() < 1e-9 && (q.heading_rad - 45f64.to_radians()).abs() < 1e-6,
            "{q:?}"
        );
    }
}
