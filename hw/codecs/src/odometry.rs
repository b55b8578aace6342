//! The odometry-source abstraction shared by the wheel-encoder bridges (ros_arduino_bridge,
//! rFLEX), and the dead-reckoning integrator that turns their samples into a cumulative pose
//! with the core's odometry model (paper eq. 1–3).
//!
//! Sources are sans-IO state machines, like the SICK session: the caller passes in time and the
//! bytes it read, and collects bytes to write, samples and events.

use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::odometry::{Displacement, WheelDisplacement};

/// What one sample measured since the previous one.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Motion {
    /// Distance travelled by each wheel (differential drive), metres.
    Wheels { left_m: f64, right_m: f64 },
    /// Body translation and rotation (what rFLEX reports).
    TranslationRotation {
        translation_m: f64,
        rotation_rad: f64,
    },
}

/// A timestamped displacement sample: the output of every odometry source.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct OdometrySample {
    /// Monotonic time the reading was taken (ns), estimated by the source.
    pub stamp_ns: u64,
    pub motion: Motion,
}

impl OdometrySample {
    /// The robot-frame displacement by the paper's eq. 1–3 (`track_width_m` is used only for
    /// wheel samples).
    pub fn displacement(&self, track_width_m: f64) -> Displacement {
        match self.motion {
            Motion::Wheels { left_m, right_m } => {
                Displacement::from_wheels(WheelDisplacement { left_m, right_m }, track_width_m)
            }
            Motion::TranslationRotation {
                translation_m,
                rotation_rad,
            } => Displacement::from_translation_rotation(translation_m, rotation_rad),
        }
    }
}

/// Something worth logging or counting that is not a sample.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum OdometryEvent {
    /// The device answered for the first time (or again after silence).
    Connected { detail: String },
    /// No valid reply within the timeout.
    Timeout { waited_ms: u64 },
    /// A reply or packet could not be parsed; `detail` says what and where.
    BadReply { detail: String },
    /// A delta implied an impossible speed; the sample was dropped and the baseline reset.
    ImplausibleJump { detail: String },
    /// The device reports something the operator must fix (e.g. firmware without USE_BASE).
    Misconfigured { detail: String },
}

/// Counters every source keeps (for the 1 Hz hw status).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct OdometryCounters {
    pub requests: u64,
    pub samples: u64,
    pub bad_replies: u64,
    pub timeouts: u64,
    pub jumps: u64,
}

/// A sans-IO odometry source.
pub trait OdometrySource {
    /// A short name for logs ("arduino", "rflex").
    fn name(&self) -> &'static str;
    /// Starts (or restarts after a reconnect) the protocol at `now_ns`.
    fn start(&mut self, now_ns: u64);
    /// Bytes read from the port at `now_ns`.
    fn handle_bytes(&mut self, now_ns: u64, bytes: &[u8]);
    /// Advances timers (poll period, timeouts) to `now_ns`.
    fn tick(&mut self, now_ns: u64);
    /// When `tick` should be called next, if any timer is pending.
    fn next_deadline_ns(&self) -> Option<u64>;
    /// Bytes to write to the port, in order.
    fn poll_write(&mut self) -> Option<Vec<u8>>;
    fn poll_sample(&mut self) -> Option<OdometrySample>;
    fn poll_event(&mut self) -> Option<OdometryEvent>;
    fn counters(&self) -> OdometryCounters;
    /// Bytes to send before closing the port (e.g. odometry off), if any.
    fn shutdown_bytes(&mut self) -> Vec<u8> {
        Vec::new()
    }
}

/// Boxed sources (the hw process picks the bridge at run time).
impl<S: OdometrySource + ?Sized> OdometrySource for Box<S> {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn start(&mut self, now_ns: u64) {
        (**self).start(now_ns)
    }
    fn handle_bytes(&mut self, now_ns: u64, bytes: &[u8]) {
        (**self).handle_bytes(now_ns, bytes)
    }
    fn tick(&mut self, now_ns: u64) {
        (**self).tick(now_ns)
    }
    fn next_deadline_ns(&self) -> Option<u64> {
        (**self).next_deadline_ns()
    }
    fn poll_write(&mut self) -> Option<Vec<u8>> {
        (**self).poll_write()
    }
    fn poll_sample(&mut self) -> Option<OdometrySample> {
        (**self).poll_sample()
    }
    fn poll_event(&mut self) -> Option<OdometryEvent> {
        (**self).poll_event()
    }
    fn counters(&self) -> OdometryCounters {
        (**self).counters()
    }
    fn shutdown_bytes(&mut self) -> Vec<u8> {
        (**self).shutdown_bytes()
    }
}

/// Integrates samples into a cumulative dead-reckoning pose and raw totals.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeadReckoner {
    pub track_width_m: f64,
    pub pose: Pose2,
    pub left_m: f64,
    pub right_m: f64,
    pub translation_m: f64,
    pub rotation_rad: f64,
    pub last_stamp_ns: u64,
    pub samples: u64,
}

impl DeadReckoner {
    pub fn new(track_width_m: f64) -> Self {
        Self {
            track_width_m,
            ..Default::default()
        }
    }

    /// Adds one sample; returns the displacement it contributed (robot frame at its start).
    pub fn add(&mut self, s: &OdometrySample) -> Displacement {
        let d = s.displacement(self.track_width_m);
        self.pose = self.pose.compose(&d.as_pose());
        match s.motion {
            Motion::Wheels { left_m, right_m } => {
                self.left_m += left_m;
                self.right_m += right_m;
                self.translation_m += 0.5 * (left_m + right_m);
                self.rotation_rad += d.dtheta_rad;
            }
            Motion::TranslationRotation {
                translation_m,
                rotation_rad,
            } => {
                self.translation_m += translation_m;
                self.rotation_rad += rotation_rad;
            }
        }
        self.last_stamp_ns = s.stamp_ns;
        self.samples += 1;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dead_reckoning_square() {
        // Four 1 m legs with 90° turns in place: back at the origin facing the start heading.
        let mut dr = DeadReckoner::new(0.5);
        let q = 0.25 * std::f64::consts::PI * 0.5; // wheel arc for 90° with b = 0.5
        for _ in 0..4 {
            dr.add(&OdometrySample {
                stamp_ns: 0,
                motion: Motion::Wheels {
                    left_m: 1.0,
                    right_m: 1.0,
                },
            });
            dr.add(&OdometrySample {
                stamp_ns: 0,
                motion: Motion::Wheels {
                    left_m: -q,
                    right_m: q,
                },
            });
        }
        assert!(
            dr.pose.x_m.abs() < 1e-9 && dr.pose.y_m.abs() < 1e-9,
            "{:?}",
            dr.pose
        );
        assert!(
            dr.pose.heading_rad.abs() < 1e-9
                || (dr.pose.heading_rad.abs() - 2.0 * std::f64::consts::PI).abs() < 1e-9
        );
        assert!((dr.rotation_rad - 2.0 * std::f64::consts::PI).abs() < 1e-9);
        assert!((dr.left_m - (4.0 - 4.0 * q)).abs() < 1e-12);
    }
}
