//! Planar geometry shared by every stage: poses, angle wrapping, lines in Hessian normal form.
//!
//! Conventions (fixed for the whole crate): metres and radians; angles wrapped to (−π, π];
//! a line is `x cos φ + y sin φ = ρ` with `ρ ≥ 0`.

use std::f64::consts::{PI, TAU};

pub use nalgebra::{Point2, Vector2};

/// Wraps an angle to (−π, π].
#[inline]
pub fn wrap_angle(a_rad: f64) -> f64 {
    let mut a = a_rad % TAU;
    if a <= -PI {
        a += TAU;
    } else if a > PI {
        a -= TAU;
    }
    a
}

/// Wraps an angle to [0, 2π).
#[inline]
pub fn wrap_angle_positive(a_rad: f64) -> f64 {
    let a = a_rad.rem_euclid(TAU);
    if a >= TAU {
        0.0
    } else {
        a
    }
}

/// Smallest signed difference `a − b`, wrapped to (−π, π].
#[inline]
pub fn angle_diff(a_rad: f64, b_rad: f64) -> f64 {
    wrap_angle(a_rad - b_rad)
}

/// A planar pose: position and heading of a frame expressed in a parent frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
}

impl Pose2 {
    pub const IDENTITY: Pose2 = Pose2 {
        x_m: 0.0,
        y_m: 0.0,
        heading_rad: 0.0,
    };

    pub fn new(x_m: f64, y_m: f64, heading_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            heading_rad,
        }
    }

    /// Maps a point given in this pose's frame into the parent frame.
    #[inline]
    pub fn transform_point(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.heading_rad.sin_cos();
        Point2::new(self.x_m + c * p.x - s * p.y, self.y_m + s * p.x + c * p.y)
    }

    /// Maps a point given in the parent frame into this pose's frame.
    #[inline]
    pub fn inverse_transform_point(&self, p: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.heading_rad.sin_cos();
        let dx = p.x - self.x_m;
        let dy = p.y - self.y_m;
        Point2::new(c * dx + s * dy, -s * dx + c * dy)
    }

    /// `self ⊕ other`: `other` is expressed in this pose's frame.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let p = self.transform_point(Point2::new(other.x_m, other.y_m));
        Pose2::new(p.x, p.y, wrap_angle(self.heading_rad + other.heading_rad))
    }

    /// The inverse pose: parent frame expressed in this frame.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.heading_rad.sin_cos();
        Pose2::new(
            -(c * self.x_m + s * self.y_m),
            s * self.x_m - c * self.y_m,
            wrap_angle(-self.heading_rad),
        )
    }

    /// `self⁻¹ ⊕ other`: `other` expressed in this pose's frame.
    pub fn between(&self, other: &Pose2) -> Pose2 {
        self.inverse().compose(other)
    }

    pub fn is_finite(&self) -> bool {
        self.x_m.is_finite() && self.y_m.is_finite() && self.heading_rad.is_finite()
    }
}

/// An infinite line in Hessian normal form, `x cos φ + y sin φ = ρ`, with `ρ ≥ 0`, `φ ∈ (−π, π]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalLine {
    pub rho_m: f64,
    pub phi_rad: f64,
}

impl NormalLine {
    /// Builds a line from any (ρ, φ), flipping to `(−ρ, φ + π)` when ρ < 0.
    pub fn new(rho_m: f64, phi_rad: f64) -> Self {
        if rho_m < 0.0 {
            Self {
                rho_m: -rho_m,
                phi_rad: wrap_angle(phi_rad + PI),
            }
        } else {
            Self {
                rho_m,
                phi_rad: wrap_angle(phi_rad),
            }
        }
    }

    /// The line through two distinct points.
    pub fn through(a: Point2<f64>, b: Point2<f64>) -> Self {
        let d = b - a;
        // Normal = direction rotated by −90°; any sign, `new` fixes ρ ≥ 0.
        let phi = d.y.atan2(d.x) - std::f64::consts::FRAC_PI_2;
        let rho = a.x * phi.cos() + a.y * phi.sin();
        Self::new(rho, phi)
    }

    /// Unit normal `(cos φ, sin φ)`, pointing from the origin towards the line.
    #[inline]
    pub fn normal(&self) -> Vector2<f64> {
        Vector2::new(self.phi_rad.cos(), self.phi_rad.sin())
    }

    /// Unit direction along the line, `(−sin φ, cos φ)`.
    #[inline]
    pub fn direction(&self) -> Vector2<f64> {
        Vector2::new(-self.phi_rad.sin(), self.phi_rad.cos())
    }

    /// Signed distance `p·n − ρ` (negative on the origin's side).
    #[inline]
    pub fn signed_distance(&self, p: Point2<f64>) -> f64 {
        p.x * self.phi_rad.cos() + p.y * self.phi_rad.sin() - self.rho_m
    }

    /// Orthogonal projection of `p` onto the line.
    #[inline]
    pub fn project(&self, p: Point2<f64>) -> Point2<f64> {
        p - self.normal() * self.signed_distance(p)
    }

    /// The same line seen from a frame whose pose in the current frame is `frame`.
    ///
    /// Under `q = R(−θ)(p − d)`, `φ' = φ − θ` and `ρ' = ρ − d·n` (then flipped if negative).
    /// The reference code recomputes (ρ, φ) from the moved foot of the normal, which is wrong
    /// under translation; this is the exact transform.
    pub fn in_frame(&self, frame: &Pose2) -> NormalLine {
        let n = self.normal();
        let rho = self.rho_m - (frame.x_m * n.x + frame.y_m * n.y);
        NormalLine::new(rho, self.phi_rad - frame.heading_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_is_in_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle_positive(-0.5) - (TAU - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn compose_and_between_are_inverse() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let b = Pose2::new(-0.3, 4.0, -2.9);
        let d = a.between(&b);
        let b2 = a.compose(&d);
        assert!((b2.x_m - b.x_m).abs() < 1e-12);
        assert!((b2.y_m - b.y_m).abs() < 1e-12);
        assert!(angle_diff(b2.heading_rad, b.heading_rad).abs() < 1e-12);
    }

    #[test]
    fn line_in_frame_matches_moved_points() {
        let a = Point2::new(2.0, -1.0);
        let b = Point2::new(3.0, 4.0);
        let line = NormalLine::through(a, b);
        let frame = Pose2::new(0.5, 3.0, 1.1);
        let moved = line.in_frame(&frame);
        let expect = NormalLine::through(
            frame.inverse_transform_point(a),
            frame.inverse_transform_point(b),
        );
        assert!((moved.rho_m - expect.rho_m).abs() < 1e-12);
        assert!(angle_diff(moved.phi_rad, expect.phi_rad).abs() < 1e-12);
    }
}
