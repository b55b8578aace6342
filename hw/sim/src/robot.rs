//! The skid-steer robot (the paper's iRobot ATRV Jr): a waypoint follower that turns in place at
//! corners and drives straight between them, and the exact kinematics of its true pose.

use fuzzyloc_core::geometry::{angle_diff, wrap_angle, Pose2};
use serde::{Deserialize, Serialize};

/// The path the robot follows and how fast. Angles in the file are degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathConfig {
    /// True start pose `[x_m, y_m, heading_deg]` in the world frame.
    pub start: [f64; 3],
    /// Waypoints `[x_m, y_m]` visited in order (the robot turns in place to face each one).
    pub waypoints: Vec<[f64; 2]>,
    /// Cruise speed on straight legs, m/s.
    #[serde(default = "default_speed")]
    pub speed_m_s: f64,
    /// Turn rate when turning in place at a waypoint, degrees per second.
    #[serde(default = "default_turn_rate")]
    pub turn_rate_deg_s: f64,
    /// After the last waypoint go back to the first and repeat (true), or stop (false).
    #[serde(default)]
    pub looped: bool,
}

fn default_speed() -> f64 {
    0.4
}
fn default_turn_rate() -> f64 {
    30.0
}

impl PathConfig {
    /// Checks the values a follower cannot work with; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        if !self.start.iter().all(|v| v.is_finite()) {
            return Err("start: must be three finite numbers [x_m, y_m, heading_deg]".into());
        }
        if let Some(i) = self
            .waypoints
            .iter()
            .position(|w| !w[0].is_finite() || !w[1].is_finite())
        {
            return Err(format!("waypoints[{i}]: not finite"));
        }
        if !(self.speed_m_s > 0.0 && self.speed_m_s <= 3.0) {
            return Err(format!(
                "speed_m_s: {} is outside (0, 3] m/s",
                self.speed_m_s
            ));
        }
        if !(self.turn_rate_deg_s > 0.0 && self.turn_rate_deg_s <= 360.0) {
            return Err(format!(
                "turn_rate_deg_s: {} is outside (0, 360]",
                self.turn_rate_deg_s
            ));
        }
        Ok(())
    }

    pub fn start_pose(&self) -> Pose2 {
        Pose2::new(
            self.start[0],
            self.start[1],
            wrap_angle(self.start[2].to_radians()),
        )
    }
}

/// The true motion of the body over one step, in the robot frame at the step's start.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyMotion {
    /// Forward distance, metres.
    pub ds_m: f64,
    /// Rotation, radians (counter-clockwise positive).
    pub dtheta_rad: f64,
}

/// What the follower is doing (the encoder model draws a new slip per manoeuvre).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Turning,
    Driving,
    Stopped,
}

/// Heading tolerance below which the follower stops turning and drives.
const HEADING_TOL_RAD: f64 = 1e-9;
/// Distance tolerance for "waypoint reached".
const ARRIVE_TOL_M: f64 = 1e-9;

/// The waypoint follower with its true pose.
#[derive(Debug, Clone)]
pub struct Robot {
    path: PathConfig,
    pose: Pose2,
    next: usize,
    phase: Phase,
}

impl Robot {
    pub fn new(path: PathConfig) -> Self {
        let pose = path.start_pose();
        let phase = if path.waypoints.is_empty() {
            Phase::Stopped
        } else {
            Phase::Turning
        };
        Self {
            path,
            pose,
            next: 0,
            phase,
        }
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Index of the waypoint being approached.
    pub fn target_index(&self) -> usize {
        self.next
    }

    /// Teleports the robot (a kidnap). It then heads for the waypoint it was approaching.
    pub fn teleport(&mut self, pose: Pose2) {
        self.pose = Pose2::new(pose.x_m, pose.y_m, wrap_angle(pose.heading_rad));
        if self.phase != Phase::Stopped {
            self.phase = Phase::Turning;
        }
    }

    /// Advances the robot by `dt_s` and returns the true body motion over the step.
    /// Turn in place until facing the waypoint, then drive straight to it, exactly.
    pub fn step(&mut self, dt_s: f64) -> BodyMotion {
        let mut motion = BodyMotion::default();
        let mut budget = dt_s;
        // A step may finish one manoeuvre and start the next; loop over at most a few.
        for _ in 0..4 {
            if budget <= 0.0 || self.phase == Phase::Stopped {
                break;
            }
            let w = self.path.waypoints[self.next];
            let (dx, dy) = (w[0] - self.pose.x_m, w[1] - self.pose.y_m);
            let dist = dx.hypot(dy);
            if dist <= ARRIVE_TOL_M {
                self.advance_waypoint();
                continue;
            }
            let bearing = dy.atan2(dx);
            let err = angle_diff(bearing, self.pose.heading_rad);
            if err.abs() > HEADING_TOL_RAD {
                self.phase = Phase::Turning;
                let rate = self.path.turn_rate_deg_s.to_radians();
                let need_s = err.abs() / rate;
                let used = need_s.min(budget);
                let dth = if need_s <= budget {
                    err
                } else {
                    err.signum() * rate * used
                };
                self.pose.heading_rad = if need_s <= budget {
                    bearing
                } else {
                    wrap_angle(self.pose.heading_rad + dth)
                };
                // Rotation only: the first part of a step cannot carry translation.
                motion = compose(
                    motion,
                    BodyMotion {
                        ds_m: 0.0,
                        dtheta_rad: dth,
                    },
                );
                budget -= used;
                continue;
            }
            self.phase = Phase::Driving;
            let need_s = dist / self.path.speed_m_s;
            let used = need_s.min(budget);
            let ds = if need_s <= budget {
                dist
            } else {
                self.path.speed_m_s * used
            };
            let (s, c) = self.pose.heading_rad.sin_cos();
            if need_s <= budget {
                self.pose.x_m = w[0];
                self.pose.y_m = w[1];
            } else {
                self.pose.x_m += ds * c;
                self.pose.y_m += ds * s;
            }
            motion = compose(
                motion,
                BodyMotion {
                    ds_m: ds,
                    dtheta_rad: 0.0,
                },
            );
            budget -= used;
        }
        motion
    }

    fn advance_waypoint(&mut self) {
        self.next += 1;
        if self.next >= self.path.waypoints.len() {
            if self.path.looped {
                self.next = 0;
            } else {
                self.next = self.path.waypoints.len() - 1;
                self.phase = Phase::Stopped;
                return;
            }
        }
        self.phase = Phase::Turning;
    }
}

/// Sums the parts of one step. Turning and driving never overlap inside a step's parts, and the
/// encoder model only needs the per-wheel path lengths, which add.
fn compose(a: BodyMotion, b: BodyMotion) -> BodyMotion {
    BodyMotion {
        ds_m: a.ds_m + b.ds_m,
        dtheta_rad: a.dtheta_rad + b.dtheta_rad,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> PathConfig {
        PathConfig {
            start: [1.0, 1.0, 0.0],
            waypoints: vec![[3.0, 1.0], [3.0, 3.0], [1.0, 3.0], [1.0, 1.0]],
            speed_m_s: 0.5,
            turn_rate_deg_s: 45.0,
            looped: false,
        }
    }

    #[test]
    fn follows_a_square_exactly_and_stops() {
        let mut r = Robot::new(square());
        let (mut dist, mut rot) = (0.0, 0.0);
        for _ in 0..40_000 {
            let m = r.step(0.001);
            dist += m.ds_m;
            rot += m.dtheta_rad;
        }
        assert_eq!(r.phase(), Phase::Stopped);
        let p = r.pose();
        assert!(
            (p.x_m - 1.0).abs() < 1e-9 && (p.y_m - 1.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!((dist - 8.0).abs() < 1e-9, "{dist}");
        // Three left turns of 90° (the first leg needs none).
        assert!((rot - 1.5 * std::f64::consts::PI).abs() < 1e-9, "{rot}");
    }

    #[test]
    fn turns_in_place_at_the_configured_rate() {
        let mut r = Robot::new(PathConfig {
            start: [0.0, 0.0, 0.0],
            waypoints: vec![[0.0, 5.0]],
            ..square()
        });
        for _ in 0..1000 {
            let m = r.step(0.001);
            assert_eq!(m.ds_m, 0.0, "no translation while turning");
        }
        // 1 s at 45°/s: 45° of the 90° turn done.
        assert!((r.pose().heading_rad - 45f64.to_radians()).abs() < 1e-9);
        assert_eq!(r.phase(), Phase::Turning);
        assert_eq!((r.pose().x_m, r.pose().y_m), (0.0, 0.0));
    }

    #[test]
    fn kidnapped_robot_heads_for_its_waypoint_again() {
        let mut r = Robot::new(square());
        for _ in 0..1000 {
            r.step(0.001);
        }
        assert_eq!(r.target_index(), 0);
        r.teleport(Pose2::new(2.0, 2.0, 3.0));
        let mut steps = 0;
        while r.target_index() == 0 {
            r.step(0.001);
            steps += 1;
            assert!(steps < 20_000, "never reached waypoint 0 after the kidnap");
        }
        // It arrived at waypoint 0 from the kidnap pose: turn (3 rad → −45°) then √2 m.
        let p = r.pose();
        assert!(
            (p.x_m - 3.0).abs() < 1e-9 && (p.y_m - 1.0).abs() < 1e-9,
            "{p:?}"
        );
        let turn_s = angle_diff(-std::f64::consts::FRAC_PI_4, 3.0).abs() / 45f64.to_radians();
        let expected_steps = ((turn_s + 2f64.sqrt() / 0.5) / 0.001).ceil() as i64;
        assert!(
            (steps - expected_steps).abs() <= 2,
            "{steps} vs {expected_steps}"
        );
    }
}
