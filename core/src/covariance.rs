//! The pose covariance a planner expects (3 × 3 over x, y, yaw; m², rad²; 1 σ semantics), from
//! the possibilistic estimate's box, heading width and hypotheses. Pure: the daemon publishes
//! it, `fuzzyloc eval` and the bench score its 2σ ellipse against the truth.
//!
//! # The mapping
//! The grid gives no probability, so the covariance is a declared reading of what it gives:
//!
//! 1. **One mode: the truth uniform over its box.** A hypothesis's box is the bounding box of
//!    its top-region cells widened by the discretisation margin. The position is read as
//!    uniform over it, taken about the mode's centre of gravity (a box lopsided around the
//!    pose says the error is not centred either):
//!    `σx² = half_width_x² / 3 + (box_centre_x − x)²`, the same for y.
//! 2. **Heading: quadratic in the α-cut width.** The heading width `w` (the α-cut width at the
//!    estimate) is wide by construction (the trapezoids' support margins and blur): about 73°
//!    while the heading error is about 1°, so it is no σ itself. It is mapped so that a full
//!    circle is a uniform heading and the narrow widths of a tracked robot shrink
//!    quadratically: `σθ = (π/√3)·(w / 2π)²` (73° → 4.3°, 36° → 1.1°, 360° → 104°).
//! 3. **Several modes.** The modes are mixed with weights proportional to their peak
//!    possibility, around the *reported* pose (which is the best mode's): each contributes its
//!    own covariance plus the outer product of its offset from the reported pose. A second
//!    mode therefore raises the covariance along the line between the two, as a planner needs.
//! 4. **No top region** (nothing is known): uniform over the map's bounds and heading.
//!
//! Position and heading are uncorrelated within a mode; the mixture adds the correlation of
//! the modes' offsets. The constants were calibrated once on the bench and on the real-data
//! protocol together (docs/decisions.md, "Pose covariance"), never per log.

use std::f64::consts::PI;

use crate::geometry::angle_diff;
use crate::localizer::Estimate;
use crate::map::Bounds;

/// σ of a position uniform over a box, per unit of its half-extent (1/√3).
pub const UNIFORM_SIGMA_PER_HALF_WIDTH: f64 = 0.577_350_269_189_625_8; // 1 / √3
/// Half-width of a box (or heading interval) per unit of the σ it is to have: √3, the inverse
/// of [`UNIFORM_SIGMA_PER_HALF_WIDTH`].
pub const HALF_WIDTH_PER_SIGMA: f64 = 1.732_050_807_568_877_2; // √3

/// The half-width of the uniform box whose standard deviation is `sigma` (a set pose's 1 σ,
/// as AMCL's initial pose gives it): the reading of item 1 turned around, so a pose set with σ
/// is published back with about σ (plus the grid's discretisation margin). The same rule for a
/// heading interval, capped at ±π.
pub fn half_width_for_sigma(sigma: f64) -> f64 {
    sigma * HALF_WIDTH_PER_SIGMA
}

/// [`half_width_for_sigma`] for a heading: at most the whole circle (±π).
pub fn heading_half_width_for_sigma_rad(sigma_rad: f64) -> f64 {
    half_width_for_sigma(sigma_rad).min(PI)
}

/// σ of a heading uniform over the circle (the most the heading can be unknown).
pub const UNIFORM_HEADING_SIGMA_RAD: f64 = PI / 1.732_050_807_568_877_2; // π / √3

/// A symmetric 3 × 3 covariance over (x, y, yaw), row-major, m², m·rad, rad².
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseCovariance {
    pub m: [[f64; 3]; 3],
}

impl PoseCovariance {
    /// A diagonal covariance from standard deviations.
    pub fn diagonal(sigma_x_m: f64, sigma_y_m: f64, sigma_heading_rad: f64) -> Self {
        let mut m = [[0.0; 3]; 3];
        m[0][0] = sigma_x_m * sigma_x_m;
        m[1][1] = sigma_y_m * sigma_y_m;
        m[2][2] = sigma_heading_rad * sigma_heading_rad;
        Self { m }
    }

    /// From row-major (the shared-memory message's layout).
    pub fn from_row_major(c: &[f64; 9]) -> Self {
        Self {
            m: [[c[0], c[1], c[2]], [c[3], c[4], c[5]], [c[6], c[7], c[8]]],
        }
    }

    /// Row-major, as the shared-memory message carries it.
    pub fn to_row_major(&self) -> [f64; 9] {
        let m = &self.m;
        [
            m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2],
        ]
    }

    /// The squared Mahalanobis distance of a position error (dx, dy) under the x–y block, or
    /// `None` when the block is singular. The 2σ ellipse holds the points with a value ≤ 4.
    pub fn position_mahalanobis_sq(&self, dx_m: f64, dy_m: f64) -> Option<f64> {
        let (a, b, d) = (self.m[0][0], self.m[0][1], self.m[1][1]);
        let det = a * d - b * b;
        if det.is_nan() || det <= 0.0 || det.is_infinite() {
            return None;
        }
        Some((d * dx_m * dx_m - 2.0 * b * dx_m * dy_m + a * dy_m * dy_m) / det)
    }

    /// Whether (dx, dy) lies inside the ellipse of `k` σ (boundary included).
    pub fn position_within_sigmas(&self, dx_m: f64, dy_m: f64, k: f64) -> bool {
        self.position_mahalanobis_sq(dx_m, dy_m)
            .is_some_and(|d2| d2 <= k * k)
    }

    /// σ of the heading, radians.
    pub fn sigma_heading_rad(&self) -> f64 {
        self.m[2][2].max(0.0).sqrt()
    }

    fn add_scaled(&mut self, other: &PoseCovariance, w: f64) {
        for (row, orow) in self.m.iter_mut().zip(other.m.iter()) {
            for (v, o) in row.iter_mut().zip(orow.iter()) {
                *v += w * o;
            }
        }
    }

    fn add_outer(&mut self, d: [f64; 3], w: f64) {
        for (i, row) in self.m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += w * d[i] * d[j];
            }
        }
    }
}

/// One mode's own covariance from its box (min/max corners) and centre of gravity.
fn mode_covariance(
    centre: (f64, f64),
    box_min: (f64, f64),
    box_max: (f64, f64),
    sigma_heading_rad: f64,
) -> PoseCovariance {
    let axis = |c: f64, lo: f64, hi: f64| {
        let half = 0.5 * (hi - lo).max(0.0);
        let bias = 0.5 * (lo + hi) - c;
        ((half * UNIFORM_SIGMA_PER_HALF_WIDTH).powi(2) + bias * bias).sqrt()
    };
    PoseCovariance::diagonal(
        axis(centre.0, box_min.0, box_max.0),
        axis(centre.1, box_min.1, box_max.1),
        sigma_heading_rad,
    )
}

/// σ of the heading from the estimate's α-cut heading width (full width, radians): see the
/// module documentation, item 2.
pub fn heading_sigma_rad(heading_width_rad: f64) -> f64 {
    if !heading_width_rad.is_finite() {
        return UNIFORM_HEADING_SIGMA_RAD;
    }
    let u = (heading_width_rad.max(0.0) / std::f64::consts::TAU).min(1.0);
    UNIFORM_HEADING_SIGMA_RAD * u * u
}

/// The covariance of `e` (see the module documentation). `map_bounds` is used when the
/// estimate has no top region (no hypothesis): the pose is then anywhere on the map.
pub fn pose_covariance(e: &Estimate, map_bounds: &Bounds) -> PoseCovariance {
    let sigma_h = heading_sigma_rad(e.heading_width_rad);
    if e.hypotheses.is_empty() {
        let uniform = |w: f64| w.max(0.0) / 12f64.sqrt();
        return PoseCovariance::diagonal(
            uniform(map_bounds.width_m()),
            uniform(map_bounds.height_m()),
            UNIFORM_HEADING_SIGMA_RAD,
        );
    }
    let total_peak: f64 = e.hypotheses.iter().map(|h| h.peak.max(0.0)).sum();
    let n = e.hypotheses.len() as f64;
    let mut out = PoseCovariance::default();
    for h in &e.hypotheses {
        // Peaks are possibilities (≥ 0); all zero means no preference among the modes.
        let w = if total_peak > 0.0 {
            h.peak.max(0.0) / total_peak
        } else {
            1.0 / n
        };
        let own = mode_covariance(
            (h.x_m, h.y_m),
            (h.box_min_x_m, h.box_min_y_m),
            (h.box_max_x_m, h.box_max_y_m),
            sigma_h,
        );
        out.add_scaled(&own, w);
        let d = [
            h.x_m - e.pose.x_m,
            h.y_m - e.pose.y_m,
            angle_diff(h.heading_rad, e.pose.heading_rad),
        ];
        out.add_outer(d, w);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Pose2;
    use crate::localizer::Hypothesis;

    fn bounds() -> Bounds {
        Bounds {
            min_x_m: 0.0,
            min_y_m: 0.0,
            max_x_m: 12.0,
            max_y_m: 6.0,
        }
    }

    fn hyp(x: f64, y: f64, half_m: f64, peak: f64) -> Hypothesis {
        Hypothesis {
            x_m: x,
            y_m: y,
            heading_rad: 0.3,
            box_min_x_m: x - half_m,
            box_min_y_m: y - half_m,
            box_max_x_m: x + half_m,
            box_max_y_m: y + half_m,
            peak,
            n_cells: 4,
        }
    }

    fn estimate(hyps: Vec<Hypothesis>, heading_width_rad: f64) -> Estimate {
        let h0 = hyps.first().copied().unwrap_or_default();
        Estimate {
            pose: Pose2::new(h0.x_m, h0.y_m, h0.heading_rad),
            heading_width_rad,
            box_min_x_m: h0.box_min_x_m,
            box_min_y_m: h0.box_min_y_m,
            box_max_x_m: h0.box_max_x_m,
            box_max_y_m: h0.box_max_y_m,
            hypotheses: hyps,
            ..Default::default()
        }
    }

    fn is_symmetric_psd(c: &PoseCovariance) -> bool {
        let m = &c.m;
        let sym = (0..3).all(|i| (0..3).all(|j| (m[i][j] - m[j][i]).abs() < 1e-12));
        // Sylvester's criterion on the leading minors, with a tolerance for semidefinite.
        let m1 = m[0][0];
        let m2 = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        let m3 = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
        // Leading minors alone do not prove semidefiniteness: also every diagonal ≥ 0 and
        // each 2 × 2 principal minor ≥ 0.
        let p = |i: usize, j: usize| m[i][i] * m[j][j] - m[i][j] * m[j][i];
        sym && m1 >= 0.0
            && m2 >= -1e-12
            && m3 >= -1e-12
            && (0..3).all(|i| m[i][i] >= 0.0)
            && p(0, 2) >= -1e-12
            && p(1, 2) >= -1e-12
    }

    #[test]
    fn one_centred_mode_is_uniform_over_its_box() {
        let w = 73f64.to_radians();
        let e = estimate(vec![hyp(3.0, 2.0, 0.4, 1.0)], w);
        let c = pose_covariance(&e, &bounds());
        // Uniform over [−0.4, 0.4]: variance 0.8² / 12.
        assert!((c.m[0][0] - 0.64 / 12.0).abs() < 1e-12, "{:?}", c.m);
        assert!((c.m[1][1] - 0.64 / 12.0).abs() < 1e-12);
        let expected_h = UNIFORM_HEADING_SIGMA_RAD * (73.0f64 / 360.0).powi(2);
        assert!((c.sigma_heading_rad() - expected_h).abs() < 1e-12);
        assert!(
            (expected_h.to_degrees() - 4.3).abs() < 0.05,
            "{}",
            expected_h.to_degrees()
        );
        assert_eq!(c.m[0][1], 0.0);
        assert!(is_symmetric_psd(&c));
    }

    #[test]
    fn covariance_grows_with_the_box_and_the_heading_width() {
        let mut prev = PoseCovariance::default();
        for (i, half) in [0.2, 0.4, 0.8, 1.6].into_iter().enumerate() {
            let width = 0.05 * (i + 1) as f64;
            let c = pose_covariance(&estimate(vec![hyp(3.0, 2.0, half, 1.0)], width), &bounds());
            assert!(is_symmetric_psd(&c));
            assert!(c.m[0][0] > prev.m[0][0] && c.m[1][1] > prev.m[1][1]);
            assert!(c.m[2][2] > prev.m[2][2]);
            prev = c;
        }
        // A heading known not at all: the uniform σ, never more.
        let c = pose_covariance(
            &estimate(vec![hyp(3.0, 2.0, 0.2, 1.0)], std::f64::consts::TAU),
            &bounds(),
        );
        assert!((c.sigma_heading_rad() - UNIFORM_HEADING_SIGMA_RAD).abs() < 1e-12);
        assert!(heading_sigma_rad(50.0) <= UNIFORM_HEADING_SIGMA_RAD);
        assert_eq!(heading_sigma_rad(f64::NAN), UNIFORM_HEADING_SIGMA_RAD);
    }

    #[test]
    fn a_lopsided_box_adds_its_offset() {
        let mut h = hyp(3.0, 2.0, 0.4, 1.0);
        h.box_max_x_m += 0.6; // box centre 0.3 m ahead of the pose
        let c = pose_covariance(&estimate(vec![h], 0.2), &bounds());
        // Box [2.6, 4.0]: variance 1.4² / 12, plus the 0.3 m offset of its centre.
        assert!(
            (c.m[0][0] - (1.96 / 12.0 + 0.09)).abs() < 1e-12,
            "{:?}",
            c.m
        );
    }

    #[test]
    fn a_second_mode_raises_the_covariance_along_its_offset() {
        let one = pose_covariance(&estimate(vec![hyp(3.0, 2.0, 0.3, 1.0)], 0.2), &bounds());
        let mut second = hyp(5.0, 4.0, 0.3, 0.9);
        second.heading_rad = 0.3 + 0.5;
        let two = pose_covariance(
            &estimate(vec![hyp(3.0, 2.0, 0.3, 1.0), second], 0.2),
            &bounds(),
        );
        assert!(is_symmetric_psd(&two), "{:?}", two.m);
        assert!(two.m[0][0] > one.m[0][0] + 1.0 && two.m[1][1] > one.m[1][1] + 1.0);
        assert!(two.m[2][2] > one.m[2][2]);
        // Offset (2, 2, 0.5) with weight 0.9 / 1.9: positive x–y and x–yaw correlation.
        let w = 0.9 / 1.9;
        assert!((two.m[0][1] - w * 4.0).abs() < 1e-12, "{:?}", two.m);
        assert!((two.m[0][2] - w * 1.0).abs() < 1e-12);
        // The error towards the second mode is inside 2σ; sideways by the same amount is not.
        assert!(two.position_within_sigmas(2.0, 2.0, 2.0));
        assert!(!two.position_within_sigmas(2.0, -2.0, 2.0));
        // A weaker second mode raises it less.
        let weak = pose_covariance(
            &estimate(vec![hyp(3.0, 2.0, 0.3, 1.0), hyp(5.0, 4.0, 0.3, 0.1)], 0.2),
            &bounds(),
        );
        assert!(weak.m[0][0] < two.m[0][0] && weak.m[0][0] > one.m[0][0]);
    }

    #[test]
    fn nothing_known_is_uniform_over_the_map() {
        let c = pose_covariance(&estimate(Vec::new(), 0.0), &bounds());
        assert!((c.m[0][0] - 144.0 / 12.0).abs() < 1e-12);
        assert!((c.m[1][1] - 36.0 / 12.0).abs() < 1e-12);
        assert!((c.sigma_heading_rad() - UNIFORM_HEADING_SIGMA_RAD).abs() < 1e-12);
        assert!(is_symmetric_psd(&c));
    }

    #[test]
    fn mahalanobis_matches_the_axes() {
        let c = PoseCovariance::diagonal(0.1, 0.2, 0.05);
        assert!((c.position_mahalanobis_sq(0.2, 0.0).unwrap() - 4.0).abs() < 1e-12);
        assert!((c.position_mahalanobis_sq(0.0, 0.4).unwrap() - 4.0).abs() < 1e-12);
        assert!(c.position_within_sigmas(0.2, 0.0, 2.0));
        assert!(!c.position_within_sigmas(0.15, 0.3, 2.0));
        assert_eq!(
            PoseCovariance::default().position_mahalanobis_sq(0.0, 0.0),
            None
        );
        let r = c.to_row_major();
        assert_eq!((r[0], r[4], r[8]), (c.m[0][0], c.m[1][1], c.m[2][2]));
        assert_eq!(PoseCovariance::from_row_major(&r), c);
    }
}
