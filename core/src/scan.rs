//! The laser scan model: what one SICK LMS sweep is, as the algorithm sees it.

use crate::geometry::{Point2, Pose2};

/// Where the laser sits on the robot (its pose in the robot frame). A deployment fact: no default.
pub type LaserMount = Pose2;

/// One laser sweep. Beam `i` points at `start_angle_rad + i·increment_rad` in the laser frame.
///
/// A beam is used only when `valid[i]` holds and its range is finite, positive and strictly
/// below `max_range_m`; everything else (no return, dazzle, max range, NaN, ∞) is dropped before
/// extraction and never becomes a point at 0 m or at max range.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Scan {
    /// Acquisition time, monotonic, nanoseconds. Data, not a clock read: the caller stamps it.
    pub stamp_ns: u64,
    pub start_angle_rad: f64,
    pub increment_rad: f64,
    pub max_range_m: f64,
    pub ranges_m: Vec<f32>,
    pub valid: Vec<bool>,
}

impl Scan {
    /// A scan whose validity is derived from the ranges alone (finite, > 0, < max range).
    pub fn from_ranges(
        stamp_ns: u64,
        start_angle_rad: f64,
        increment_rad: f64,
        max_range_m: f64,
        ranges_m: Vec<f32>,
    ) -> Self {
        let valid = ranges_m
            .iter()
            .map(|&r| r.is_finite() && r > 0.0 && (r as f64) < max_range_m)
            .collect();
        Self {
            stamp_ns,
            start_angle_rad,
            increment_rad,
            max_range_m,
            ranges_m,
            valid,
        }
    }

    pub fn len(&self) -> usize {
        self.ranges_m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ranges_m.is_empty()
    }

    /// Whether beam `i` is usable (see the type's documentation).
    #[inline]
    pub fn is_usable(&self, i: usize) -> bool {
        let r = self.ranges_m[i];
        self.valid.get(i).copied().unwrap_or(false)
            && r.is_finite()
            && r > 0.0
            && (r as f64) < self.max_range_m
    }

    /// Appends the usable beams as points in the robot frame, in scan order, to `out`
    /// (cleared first; the caller owns the buffer so nothing is allocated per scan).
    pub fn points_in_robot_frame(&self, mount: &LaserMount, out: &mut Vec<Point2<f64>>) {
        out.clear();
        for i in 0..self.ranges_m.len() {
            if !self.is_usable(i) {
                continue;
            }
            let a = self.start_angle_rad + i as f64 * self.increment_rad;
            let r = self.ranges_m[i] as f64;
            out.push(mount.transform_point(Point2::new(r * a.cos(), r * a.sin())));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unusable_beams_never_become_points() {
        let scan = Scan::from_ranges(
            0,
            0.0,
            0.1,
            8.0,
            vec![1.0, f32::NAN, 0.0, 8.0, f32::INFINITY, -1.0, 2.0],
        );
        let mut pts = Vec::new();
        scan.points_in_robot_frame(&Pose2::IDENTITY, &mut pts);
        assert_eq!(pts.len(), 2);
        assert!((pts[0].x - 1.0).abs() < 1e-9);
        let a = 0.6f64;
        assert!((pts[1].x - 2.0 * a.cos()).abs() < 1e-6);
    }
}
