//! Odometry between scans: the cumulative dead-reckoning poses published by hw are buffered and
//! interpolated to each scan's time; the displacement handed to the localizer is the motion from
//! the pose already applied to the pose at the scan (so nothing is lost or counted twice, even
//! when samples are dropped or a scan is newer than the newest sample).

use std::collections::VecDeque;

use fuzzyloc_core::{Displacement, Pose2};
use fuzzyloc_shm::OdometrySample;

/// Samples kept (a 1 kHz stream over 0.25 s; older ones are never needed once a scan passed).
const CAPACITY: usize = 256;

/// A cumulative odometry pose (heading not wrapped) at a time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomPose {
    pub stamp_ns: u64,
    pub seq: u64,
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl OdomPose {
    fn pose(&self) -> Pose2 {
        Pose2::new(self.x_m, self.y_m, self.heading_rad)
    }
}

/// Why a sample was not buffered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleRejected {
    NotFinite,
    /// Older than the newest buffered sample (out of order).
    OutOfOrder,
}

/// What [`OdometryTracker::displacement_to`] found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub displacement: Displacement,
    /// Newest sample seq used (0 = none yet).
    pub odometry_seq: u64,
    /// No sample at all was available (displacement is zero).
    pub no_odometry: bool,
}

#[derive(Debug, Default)]
pub struct OdometryTracker {
    samples: VecDeque<OdomPose>,
    /// The odometry pose up to which motion was handed to the localizer.
    applied: Option<OdomPose>,
    /// Times the odometry stream restarted (seq went backwards).
    pub restarts: u64,
}

/// The displacement from `a` to `b`, rotation taken from the unwrapped cumulative headings.
fn between(a: &OdomPose, b: &OdomPose) -> Displacement {
    let mut d = Displacement::between(&a.pose(), &b.pose());
    d.dtheta_rad = b.heading_rad - a.heading_rad;
    d
}

impl OdometryTracker {
    pub fn new() -> Self {
        Self {
            samples: VecDeque::with_capacity(CAPACITY),
            applied: None,
            restarts: 0,
        }
    }

    /// Buffers one sample. A sequence number lower than the newest one means the publisher
    /// restarted (its cumulative pose starts again): the buffer and the baseline are reset, so
    /// the jump between the two streams is never applied as motion.
    pub fn push(&mut self, s: &OdometrySample) -> Result<(), SampleRejected> {
        if !s.is_finite() {
            return Err(SampleRejected::NotFinite);
        }
        let p = OdomPose {
            stamp_ns: s.stamp_ns,
            seq: s.seq,
            x_m: s.x_m,
            y_m: s.y_m,
            heading_rad: s.heading_rad,
        };
        if let Some(last) = self.samples.back() {
            if p.seq < last.seq {
                self.restarts += 1;
                self.samples.clear();
                self.applied = None;
            } else if p.stamp_ns < last.stamp_ns || p.seq == last.seq {
                return Err(SampleRejected::OutOfOrder);
            }
        }
        if self.samples.len() == CAPACITY {
            self.samples.pop_front();
        }
        self.samples.push_back(p);
        Ok(())
    }

    /// The cumulative pose at time `t_ns`: interpolated along the constant-curvature arc between
    /// the two samples around it, clamped to the oldest/newest sample outside them.
    pub fn pose_at(&self, t_ns: u64) -> Option<OdomPose> {
        let first = *self.samples.front()?;
        let last = *self.samples.back()?;
        if t_ns <= first.stamp_ns {
            return Some(first);
        }
        if t_ns >= last.stamp_ns {
            return Some(last);
        }
        // First sample at or after t (the deque is sorted by time).
        let i = self.samples.partition_point(|s| s.stamp_ns < t_ns);
        let (a, b) = (self.samples[i - 1], self.samples[i]);
        let f = (t_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
        let part = between(&a, &b).fraction(f);
        let p = a.pose().compose(&part.as_pose());
        Some(OdomPose {
            stamp_ns: t_ns,
            seq: a.seq,
            x_m: p.x_m,
            y_m: p.y_m,
            heading_rad: a.heading_rad + part.dtheta_rad,
        })
    }

    /// The motion since the previous call, up to the scan time `t_ns`; then forgets samples
    /// that can no longer be needed.
    pub fn displacement_to(&mut self, t_ns: u64) -> Motion {
        let Some(now) = self.pose_at(t_ns) else {
            return Motion {
                displacement: Displacement::ZERO,
                odometry_seq: 0,
                no_odometry: true,
            };
        };
        let newest_seq = self.samples.back().map_or(0, |s| s.seq);
        let d = match &self.applied {
            Some(prev) => between(prev, &now),
            None => Displacement::ZERO, // first scan: the baseline
        };
        self.applied = Some(now);
        // Keep the sample at/before t (the next interpolation may start there) and newer ones.
        while self.samples.len() >= 2 && self.samples[1].stamp_ns <= t_ns {
            self.samples.pop_front();
        }
        Motion {
            displacement: d,
            odometry_seq: newest_seq,
            no_odometry: false,
        }
    }

    /// The cumulative odometry pose of the last scan (what the state file records).
    pub fn applied(&self) -> Option<OdomPose> {
        self.applied
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::geometry::angle_diff;
    use proptest::prelude::*;

    fn sample(seq: u64, t_ms: u64, x: f64, y: f64, h: f64) -> OdometrySample {
        OdometrySample {
            stamp_ns: t_ms * 1_000_000,
            seq,
            x_m: x,
            y_m: y,
            heading_rad: h,
            ..Default::default()
        }
    }

    #[test]
    fn straight_line_interpolates_linearly() {
        let mut t = OdometryTracker::new();
        t.push(&sample(1, 0, 0.0, 0.0, 0.0)).unwrap();
        t.push(&sample(2, 100, 1.0, 0.0, 0.0)).unwrap();
        let p = t.pose_at(25_000_000).unwrap();
        assert!((p.x_m - 0.25).abs() < 1e-12 && p.y_m.abs() < 1e-12);
        assert_eq!(t.displacement_to(0).displacement, Displacement::ZERO); // baseline
        let m = t.displacement_to(50_000_000);
        assert!((m.displacement.dx_m - 0.5).abs() < 1e-12);
        assert_eq!(m.odometry_seq, 2);
    }

    #[test]
    fn no_motion_is_lost_when_scans_outrun_odometry() {
        let mut t = OdometryTracker::new();
        t.push(&sample(1, 0, 0.0, 0.0, 0.0)).unwrap();
        t.displacement_to(0);
        t.push(&sample(2, 10, 0.1, 0.0, 0.0)).unwrap();
        // Scan at 30 ms, newer than the newest sample: clamped to 0.1 m.
        let a = t.displacement_to(30_000_000).displacement;
        t.push(&sample(3, 40, 0.4, 0.0, 0.0)).unwrap();
        let b = t.displacement_to(40_000_000).displacement;
        assert!((a.dx_m + b.dx_m - 0.4).abs() < 1e-12, "{a:?} {b:?}");
    }

    #[test]
    fn a_restarted_stream_is_a_new_baseline_not_a_jump() {
        let mut t = OdometryTracker::new();
        t.push(&sample(100, 0, 50.0, 20.0, 3.0)).unwrap();
        t.displacement_to(0);
        t.push(&sample(1, 10, 0.0, 0.0, 0.0)).unwrap(); // hw restarted
        assert_eq!(t.restarts, 1);
        assert_eq!(
            t.displacement_to(10_000_000).displacement,
            Displacement::ZERO
        );
        t.push(&sample(2, 20, 0.2, 0.0, 0.0)).unwrap();
        assert!((t.displacement_to(20_000_000).displacement.dx_m - 0.2).abs() < 1e-12);
    }

    #[test]
    fn bad_samples_are_refused_and_change_nothing() {
        let mut t = OdometryTracker::new();
        t.push(&sample(1, 10, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(
            t.push(&sample(2, 20, f64::NAN, 0.0, 0.0)),
            Err(SampleRejected::NotFinite)
        );
        assert_eq!(
            t.push(&sample(2, 5, 1.0, 0.0, 0.0)),
            Err(SampleRejected::OutOfOrder)
        );
        assert_eq!(t.len(), 1);
        let m = OdometryTracker::new().displacement_to(5);
        assert!(m.no_odometry);
    }

    #[test]
    fn multi_turn_rotation_is_kept_unwrapped() {
        let mut t = OdometryTracker::new();
        t.push(&sample(1, 0, 0.0, 0.0, 0.0)).unwrap();
        t.displacement_to(0);
        t.push(&sample(2, 100, 0.0, 0.0, 3.5)).unwrap();
        let d = t.displacement_to(100_000_000).displacement;
        assert!((d.dtheta_rad - 3.5).abs() < 1e-12, "{d:?}");
    }

    proptest! {
        /// Summing the per-scan displacements of a constant-curvature drive reproduces the
        /// cumulative pose, whatever the scan times are.
        #[test]
        fn chained_displacements_reach_the_final_pose(
            v in -1.0f64..1.0, w in -1.5f64..1.5,
            scan_ms in proptest::collection::vec(1u64..1000, 1..20),
        ) {
            let mut t = OdometryTracker::new();
            let arc = |ms: u64| {
                let s = ms as f64 / 1000.0;
                let th = w * s;
                let (x, y) = if w.abs() < 1e-9 { (v * s, 0.0) } else {
                    (v / w * th.sin(), v / w * (1.0 - th.cos()))
                };
                (x, y, th)
            };
            for (i, ms) in (0..=1000u64).step_by(10).enumerate() {
                let (x, y, h) = arc(ms);
                t.push(&sample(i as u64 + 1, ms, x, y, h)).unwrap();
            }
            let mut times = scan_ms.clone();
            times.sort_unstable();
            times.insert(0, 0);
            times.push(1000);
            let mut acc = Pose2::IDENTITY;
            let mut heading = 0.0;
            for &ms in &times {
                let d = t.displacement_to(ms * 1_000_000).displacement;
                acc = acc.compose(&d.as_pose());
                heading += d.dtheta_rad;
            }
            let (x, y, h) = arc(1000);
            prop_assert!((acc.x_m - x).abs() < 1e-6 && (acc.y_m - y).abs() < 1e-6);
            prop_assert!(angle_diff(acc.heading_rad, h).abs() < 1e-6);
            prop_assert!((heading - h).abs() < 1e-9);
        }
    }
}
