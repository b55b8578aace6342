//! Dead reckoning: the paper's differential-drive model (eq. 1–3) and displacements between scans.

use crate::geometry::{wrap_angle, Pose2};

/// Distance travelled by each wheel (or track) over one sample, metres.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelDisplacement {
    pub left_m: f64,
    pub right_m: f64,
}

/// A rigid displacement expressed in the robot frame at its start (forward, left, rotation).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Displacement {
    pub dx_m: f64,
    pub dy_m: f64,
    pub dtheta_rad: f64,
}

impl Displacement {
    pub const ZERO: Displacement = Displacement {
        dx_m: 0.0,
        dy_m: 0.0,
        dtheta_rad: 0.0,
    };

    /// The paper's eq. 1–3: constant curvature over the sample, midpoint heading.
    /// `v·T = (d_r + d_l)/2`, `ω·T = (d_r − d_l)/b`, `x += vT cos(ωT/2)`, `y += vT sin(ωT/2)`.
    pub fn from_wheels(w: WheelDisplacement, track_width_m: f64) -> Self {
        let ds = 0.5 * (w.right_m + w.left_m);
        let dth = (w.right_m - w.left_m) / track_width_m;
        Self::from_translation_rotation(ds, dth)
    }

    /// A forward translation `ds` and a rotation `dθ` over one sample (what rFLEX reports),
    /// integrated with the midpoint heading like [`Displacement::from_wheels`].
    pub fn from_translation_rotation(ds_m: f64, dtheta_rad: f64) -> Self {
        let half = 0.5 * dtheta_rad;
        Self {
            dx_m: ds_m * half.cos(),
            dy_m: ds_m * half.sin(),
            dtheta_rad,
        }
    }

    /// Composition: `self` then `next` (expressed in the frame reached by `self`).
    pub fn then(&self, next: &Displacement) -> Displacement {
        let p = self.as_pose().compose(&next.as_pose());
        Displacement {
            dx_m: p.x_m,
            dy_m: p.y_m,
            dtheta_rad: self.dtheta_rad + next.dtheta_rad,
        }
    }

    pub fn as_pose(&self) -> Pose2 {
        Pose2::new(self.dx_m, self.dy_m, wrap_angle(self.dtheta_rad))
    }

    /// The displacement that takes pose `from` to pose `to` (both in one world frame).
    pub fn between(from: &Pose2, to: &Pose2) -> Displacement {
        let p = from.between(to);
        Displacement {
            dx_m: p.x_m,
            dy_m: p.y_m,
            dtheta_rad: p.heading_rad,
        }
    }

    pub fn translation_m(&self) -> f64 {
        self.dx_m.hypot(self.dy_m)
    }

    pub fn is_finite(&self) -> bool {
        self.dx_m.is_finite() && self.dy_m.is_finite() && self.dtheta_rad.is_finite()
    }

    /// A fraction `t ∈ [0, 1]` of this displacement along the same constant-curvature arc
    /// (used to interpolate odometry to a scan's time).
    pub fn fraction(&self, t: f64) -> Displacement {
        let th = self.dtheta_rad;
        let chord = self.translation_m();
        if th.abs() < 1e-9 {
            return Displacement {
                dx_m: self.dx_m * t,
                dy_m: self.dy_m * t,
                dtheta_rad: th * t,
            };
        }
        // Arc length s with chord = 2R sin(θ/2), R = s/θ; the partial chord subtends θt.
        let radius = chord / (2.0 * (0.5 * th).sin()).abs();
        let partial_chord = 2.0 * radius * (0.5 * th * t).sin().abs();
        let sign = if self.dx_m >= 0.0 { 1.0 } else { -1.0 };
        let half = 0.5 * th * t;
        Displacement {
            dx_m: sign * partial_chord * half.cos(),
            dy_m: sign * partial_chord * half.sin(),
            dtheta_rad: th * t,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_spin() {
        let d = Displacement::from_wheels(
            WheelDisplacement {
                left_m: 0.2,
                right_m: 0.2,
            },
            0.5,
        );
        assert!((d.dx_m - 0.2).abs() < 1e-12 && d.dy_m.abs() < 1e-12 && d.dtheta_rad == 0.0);
        let s = Displacement::from_wheels(
            WheelDisplacement {
                left_m: -0.25,
                right_m: 0.25,
            },
            0.5,
        );
        assert!(s.dx_m.abs() < 1e-12 && (s.dtheta_rad - 1.0).abs() < 1e-12);
    }

    #[test]
    fn arc_matches_exact_circle() {
        // Quarter circle of radius 1 in one sample: chord √2 at 45°.
        let d = Displacement::from_translation_rotation(
            std::f64::consts::FRAC_PI_2,
            std::f64::consts::FRAC_PI_2,
        );
        // The midpoint model uses the arc length as chord length: within 11 % of the exact chord.
        assert!((d.dtheta_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((d.dy_m / d.dx_m - 1.0).abs() < 1e-12);
    }

    #[test]
    fn composition_halves_agree() {
        let d = Displacement::from_translation_rotation(1.0, 0.4);
        let half = d.fraction(0.5);
        let two = half.then(&half);
        assert!((two.dx_m - d.dx_m).abs() < 1e-9);
        assert!((two.dy_m - d.dy_m).abs() < 1e-9);
        assert!((two.dtheta_rad - d.dtheta_rad).abs() < 1e-12);
    }
}
