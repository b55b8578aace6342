//! Trapezoidal fuzzy numbers: membership, α-cuts, fuzzy addition, similarity.
//!
//! A [`Trapezoid`] is the general fuzzy number `(a, b, c, d)` with `a ≤ b ≤ c ≤ d`: membership 0
//! outside `[a, d]`, 1 on the core `[b, c]`, linear on the flanks. Fuzzy segments store their ρ
//! and φ uncertainty as *symmetric* trapezoids (centre, full core width, full support width);
//! [`Trapezoid::symmetric`] converts.
//!
//! Similarity (paper Section II) is `S(A, B) = ½ (|A∩B|/|A| + |A∩B|/|B|)`, the mean of the two
//! overlap ratios of the min-intersection. Two forms are provided:
//! - [`Trapezoid::similarity`]: the **exact** integral of `min(μ_A, μ_B)` (piecewise linear, so
//!   the integral is computed exactly). **This is the one used for matching** in the LPS.
//! - [`Trapezoid::similarity_closed_form`]: the reference code's closed form (Gasós/Saffiotti's
//!   `matching`), exact for partially overlapping sets, approximate when one set contains the
//!   other with different slopes. Kept for comparison and tests.

use std::ops::Add;

/// Why a trapezoid could not be built.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TrapezoidError {
    #[error("trapezoid breakpoint is not finite: ({a}, {b}, {c}, {d})")]
    NotFinite { a: f64, b: f64, c: f64, d: f64 },
    #[error("trapezoid breakpoints are not ordered a ≤ b ≤ c ≤ d: ({a}, {b}, {c}, {d})")]
    NotOrdered { a: f64, b: f64, c: f64, d: f64 },
}

/// A trapezoidal fuzzy number `(a, b, c, d)`, `a ≤ b ≤ c ≤ d` (support `[a, d]`, core `[b, c]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trapezoid {
    a: f64,
    b: f64,
    c: f64,
    d: f64,
}

impl Trapezoid {
    /// A general trapezoid; the breakpoints must be finite and ordered.
    pub fn new(a: f64, b: f64, c: f64, d: f64) -> Result<Self, TrapezoidError> {
        if !(a.is_finite() && b.is_finite() && c.is_finite() && d.is_finite()) {
            return Err(TrapezoidError::NotFinite { a, b, c, d });
        }
        if !(a <= b && b <= c && c <= d) {
            return Err(TrapezoidError::NotOrdered { a, b, c, d });
        }
        Ok(Self { a, b, c, d })
    }

    /// The symmetric trapezoid `T(centre; core, support)` with **full** widths. Widths are taken
    /// as absolute values and the support is raised to the core if smaller, so this never fails
    /// for finite input.
    pub fn symmetric(centre: f64, core_width: f64, support_width: f64) -> Self {
        let core = core_width.abs();
        let support = support_width.abs().max(core);
        Self {
            a: centre - 0.5 * support,
            b: centre - 0.5 * core,
            c: centre + 0.5 * core,
            d: centre + 0.5 * support,
        }
    }

    /// A crisp number (all four breakpoints equal).
    pub fn crisp(x: f64) -> Self {
        Self {
            a: x,
            b: x,
            c: x,
            d: x,
        }
    }

    pub fn a(&self) -> f64 {
        self.a
    }
    pub fn b(&self) -> f64 {
        self.b
    }
    pub fn c(&self) -> f64 {
        self.c
    }
    pub fn d(&self) -> f64 {
        self.d
    }

    /// Midpoint of the core (for a symmetric trapezoid, its centre).
    pub fn centre(&self) -> f64 {
        0.5 * (self.b + self.c)
    }

    /// Full width of the core (α-cut at 1).
    pub fn core_width(&self) -> f64 {
        self.c - self.b
    }

    /// Full width of the support (α-cut at 0).
    pub fn support_width(&self) -> f64 {
        self.d - self.a
    }

    /// Area under the membership function, `((d − a) + (c − b)) / 2`.
    pub fn area(&self) -> f64 {
        0.5 * ((self.d - self.a) + (self.c - self.b))
    }

    /// Membership degree `μ(x) ∈ [0, 1]`. At a vertical flank (`a = b` or `c = d`) the point
    /// itself belongs to the core.
    #[inline]
    pub fn membership(&self, x: f64) -> f64 {
        if x < self.a || x > self.d {
            0.0
        } else if x < self.b {
            (x - self.a) / (self.b - self.a)
        } else if x <= self.c {
            1.0
        } else {
            (self.d - x) / (self.d - self.c)
        }
    }

    /// The α-cut `[lo, hi]` for `α ∈ [0, 1]` (clamped); `α = 0` gives the closed support.
    pub fn alpha_cut(&self, alpha: f64) -> (f64, f64) {
        let al = if alpha.is_nan() {
            0.0
        } else {
            alpha.clamp(0.0, 1.0)
        };
        (
            self.a + al * (self.b - self.a),
            self.d - al * (self.d - self.c),
        )
    }

    /// Fuzzy addition `A ⊕ B = (a+a', b+b', c+c', d+d')` (extension principle with min; exact for
    /// trapezoids).
    pub fn add(&self, other: &Trapezoid) -> Trapezoid {
        Trapezoid {
            a: self.a + other.a,
            b: self.b + other.b,
            c: self.c + other.c,
            d: self.d + other.d,
        }
    }

    /// The same trapezoid shifted by `dx`.
    pub fn shifted(&self, dx: f64) -> Trapezoid {
        Trapezoid {
            a: self.a + dx,
            b: self.b + dx,
            c: self.c + dx,
            d: self.d + dx,
        }
    }

    /// Exact area of the min-intersection, `∫ min(μ_A, μ_B) dx`.
    ///
    /// Both functions are piecewise linear with breakpoints at their `a, b, c, d`; between two
    /// consecutive breakpoints of the merged set the minimum is linear except for at most one
    /// crossing, where the interval is split. Each piece is then integrated exactly.
    pub fn intersection_area(&self, other: &Trapezoid) -> f64 {
        let lo = self.a.max(other.a);
        let hi = self.d.min(other.d);
        if hi <= lo {
            return 0.0;
        }
        // Merge the two sorted breakpoint lists (no general sort needed), clamped to the
        // common support.
        let pa = [self.a, self.b, self.c, self.d];
        let pb = [other.a, other.b, other.c, other.d];
        let mut xs = [0.0; 8];
        let (mut i, mut j) = (0, 0);
        for x in &mut xs {
            let take_a = j >= 4 || (i < 4 && pa[i] <= pb[j]);
            let v = if take_a {
                i += 1;
                pa[i - 1]
            } else {
                j += 1;
                pb[j - 1]
            };
            *x = v.clamp(lo, hi);
        }
        let mut area = 0.0;
        for w in xs.windows(2) {
            let (x0, x1) = (w[0], w[1]);
            let h = x1 - x0;
            if h <= 0.0 {
                continue;
            }
            // Both memberships are linear on the open interval: take the piece that holds its
            // midpoint and evaluate it at both ends (one-sided values at vertical flanks).
            let xm = 0.5 * (x0 + x1);
            let (fa0, fa1) = self.piece_ends(xm, x0, x1);
            let (fb0, fb1) = other.piece_ends(xm, x0, x1);
            let d0 = fa0 - fb0;
            let d1 = fa1 - fb1;
            if d0 * d1 < 0.0 {
                // Crossing at fraction s of the interval.
                let s = d0 / (d0 - d1);
                let xm_val = fa0 + s * (fa1 - fa0);
                let m0 = fa0.min(fb0);
                let m1 = fa1.min(fb1);
                area += 0.5 * (m0 + xm_val) * s * h + 0.5 * (xm_val + m1) * (1.0 - s) * h;
            } else {
                area += 0.5 * (fa0.min(fb0) + fa1.min(fb1)) * h;
            }
        }
        area
    }

    /// Degree of similarity, **exact**: `½ (|A∩B|/|A| + |A∩B|/|B|)` with the exact
    /// min-intersection area. A crisp operand (zero area) contributes the limit of its ratio,
    /// the other set's membership at that point. Result in `[0, 1]`; 1 for identical sets.
    pub fn similarity(&self, other: &Trapezoid) -> f64 {
        let inter = self.intersection_area(other);
        let ra = ratio(inter, self, other);
        let rb = ratio(inter, other, self);
        (0.5 * (ra + rb)).clamp(0.0, 1.0)
    }

    /// Degree of similarity, the reference code's **closed form** for symmetric trapezoids
    /// (`S(A, B)` of the module docs). Operands are read as symmetric trapezoids (core centre, core and
    /// support widths). Exact for partially overlapping sets; approximate (typically low) when
    /// one set lies inside the other with different slopes.
    pub fn similarity_closed_form(&self, other: &Trapezoid) -> f64 {
        let (ca, a1, a0) = (self.centre(), self.core_width(), self.support_width());
        let (cb, b1, b0) = (other.centre(), other.core_width(), other.support_width());
        let o0 = (ca + 0.5 * a0).min(cb + 0.5 * b0) - (ca - 0.5 * a0).max(cb - 0.5 * b0);
        if o0 < 1e-4 {
            return 0.0;
        }
        let o1 = (ca + 0.5 * a1).min(cb + 0.5 * b1) - (ca - 0.5 * a1).max(cb - 0.5 * b1);
        let slopes = (a0 - a1) + (b0 - b1);
        let inter = if o1 > 0.0 {
            0.5 * (o1 + o0)
        } else if slopes > 0.0 {
            o0 * o0 / slopes
        } else {
            0.0
        };
        let mut s = 0.0;
        if a0 + a1 > 0.0 {
            s += inter / (a0 + a1);
        }
        if b0 + b1 > 0.0 {
            s += inter / (b0 + b1);
        }
        s
    }
}

impl Trapezoid {
    /// Values at `x0` and `x1` of the linear piece of μ that contains `xm` (an interval with no
    /// breakpoint inside).
    #[inline]
    fn piece_ends(&self, xm: f64, x0: f64, x1: f64) -> (f64, f64) {
        if xm <= self.a || xm >= self.d {
            (0.0, 0.0)
        } else if xm < self.b {
            let k = 1.0 / (self.b - self.a);
            ((x0 - self.a) * k, (x1 - self.a) * k)
        } else if xm <= self.c {
            (1.0, 1.0)
        } else {
            let k = 1.0 / (self.d - self.c);
            ((self.d - x0) * k, (self.d - x1) * k)
        }
    }
}

impl Add for Trapezoid {
    type Output = Trapezoid;
    fn add(self, rhs: Trapezoid) -> Trapezoid {
        Trapezoid::add(&self, &rhs)
    }
}

/// `|A∩B| / |A|`, or its limit `μ_B(a)` when `A` is crisp.
#[inline]
fn ratio(inter: f64, a: &Trapezoid, b: &Trapezoid) -> f64 {
    let area = a.area();
    if area > 1e-300 {
        inter / area
    } else {
        b.membership(a.centre())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Composite Simpson integration of `min(μ_A, μ_B)` on a fine grid.
    fn numeric_intersection(a: &Trapezoid, b: &Trapezoid) -> f64 {
        let lo = a.a().min(b.a()) - 1.0;
        let hi = a.d().max(b.d()) + 1.0;
        let n = 200_000;
        let h = (hi - lo) / n as f64;
        let f = |x: f64| a.membership(x).min(b.membership(x));
        let mut s = f(lo) + f(hi);
        for i in 1..n {
            let x = lo + i as f64 * h;
            s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(x);
        }
        s * h / 3.0
    }

    #[test]
    fn membership_and_alpha_cuts() {
        let t = Trapezoid::new(0.0, 1.0, 2.0, 4.0).unwrap();
        assert_eq!(t.membership(-0.1), 0.0);
        assert!((t.membership(0.5) - 0.5).abs() < 1e-15);
        assert_eq!(t.membership(1.5), 1.0);
        assert!((t.membership(3.0) - 0.5).abs() < 1e-15);
        assert_eq!(t.membership(4.1), 0.0);
        assert_eq!(t.alpha_cut(0.0), (0.0, 4.0));
        assert_eq!(t.alpha_cut(1.0), (1.0, 2.0));
        let (lo, hi) = t.alpha_cut(0.5);
        assert!((lo - 0.5).abs() < 1e-15 && (hi - 3.0).abs() < 1e-15);
        assert!((t.area() - 2.5).abs() < 1e-15);
        assert!(Trapezoid::new(1.0, 0.0, 2.0, 3.0).is_err());
        assert!(Trapezoid::new(f64::NAN, 0.0, 2.0, 3.0).is_err());
    }

    #[test]
    fn symmetric_widths_round_trip() {
        let t = Trapezoid::symmetric(2.0, 0.2, 0.6);
        assert!((t.centre() - 2.0).abs() < 1e-15);
        assert!((t.core_width() - 0.2).abs() < 1e-15);
        assert!((t.support_width() - 0.6).abs() < 1e-15);
        // Support smaller than core is raised to the core.
        let u = Trapezoid::symmetric(0.0, 0.4, 0.1);
        assert_eq!(u.support_width(), u.core_width());
    }

    #[test]
    fn fuzzy_addition_adds_breakpoints_and_widths() {
        let a = Trapezoid::new(0.0, 1.0, 2.0, 4.0).unwrap();
        let b = Trapezoid::new(-1.0, 0.0, 0.5, 1.0).unwrap();
        let s = a + b;
        assert_eq!((s.a(), s.b(), s.c(), s.d()), (-1.0, 1.0, 2.5, 5.0));
        let x = Trapezoid::symmetric(1.0, 0.1, 0.3) + Trapezoid::symmetric(2.0, 0.02, 0.05);
        assert!((x.centre() - 3.0).abs() < 1e-12);
        assert!((x.core_width() - 0.12).abs() < 1e-12);
        assert!((x.support_width() - 0.35).abs() < 1e-12);
        // Extension principle: the α-cuts of a sum are the sums of the α-cuts.
        for k in 0..=10 {
            let al = k as f64 / 10.0;
            let (l1, h1) = a.alpha_cut(al);
            let (l2, h2) = b.alpha_cut(al);
            let (l, h) = s.alpha_cut(al);
            assert!((l - (l1 + l2)).abs() < 1e-12 && (h - (h1 + h2)).abs() < 1e-12);
        }
    }

    #[test]
    fn exact_similarity_matches_numeric_integration() {
        let cases = [
            (
                Trapezoid::symmetric(0.0, 0.2, 0.6),
                Trapezoid::symmetric(0.3, 0.1, 0.5),
            ),
            (
                Trapezoid::symmetric(0.0, 0.2, 0.6),
                Trapezoid::symmetric(0.05, 0.2, 0.6),
            ),
            (
                Trapezoid::symmetric(0.0, 0.0, 0.6),
                Trapezoid::symmetric(0.5, 0.0, 0.6),
            ),
            // Nested, different slopes (where the closed form is only approximate).
            (
                Trapezoid::symmetric(0.0, 0.1, 1.0),
                Trapezoid::symmetric(0.0, 0.4, 0.5),
            ),
            (
                Trapezoid::new(0.0, 0.0, 1.0, 1.0).unwrap(),
                Trapezoid::new(0.5, 1.0, 1.0, 3.0).unwrap(),
            ),
            (
                Trapezoid::new(-1.0, 0.2, 0.3, 2.0).unwrap(),
                Trapezoid::new(0.1, 0.4, 1.5, 1.7).unwrap(),
            ),
        ];
        for (a, b) in cases {
            let exact = a.intersection_area(&b);
            let num = numeric_intersection(&a, &b);
            // Simpson on a 2.5e-5 grid is O(h) accurate at vertical flanks.
            assert!((exact - num).abs() < 5e-5, "{a:?} {b:?}: {exact} vs {num}");
            let sym = b.intersection_area(&a);
            assert!((exact - sym).abs() < 1e-12);
            let s = a.similarity(&b);
            let s_num = 0.5 * (num / a.area() + num / b.area());
            assert!((s - s_num).abs() < 5e-5);
        }
        let t = Trapezoid::symmetric(1.0, 0.2, 0.4);
        assert!((t.similarity(&t) - 1.0).abs() < 1e-12);
        assert_eq!(t.similarity(&t.shifted(1.0)), 0.0);
    }

    #[test]
    fn closed_form_exact_when_partial_and_approximate_when_nested() {
        // Partial overlap: the closed form equals the exact integral.
        let pairs = [
            (
                Trapezoid::symmetric(0.0, 0.2, 0.6),
                Trapezoid::symmetric(0.3, 0.1, 0.5),
            ),
            (
                Trapezoid::symmetric(0.0, 0.2, 0.6),
                Trapezoid::symmetric(0.05, 0.2, 0.6),
            ),
            (
                Trapezoid::symmetric(0.0, 0.0, 0.6),
                Trapezoid::symmetric(0.5, 0.0, 0.6),
            ),
        ];
        for (a, b) in pairs {
            let cf = a.similarity_closed_form(&b);
            let ex = a.similarity(&b);
            assert!((cf - ex).abs() < 1e-9, "{cf} vs {ex}");
        }
        // Nested with different slopes: the closed form underestimates.
        let a = Trapezoid::symmetric(0.0, 0.1, 1.0);
        let b = Trapezoid::symmetric(0.0, 0.4, 0.5);
        let cf = a.similarity_closed_form(&b);
        let ex = a.similarity(&b);
        assert!(cf < ex - 0.05, "{cf} vs {ex}");
        let num = numeric_intersection(&a, &b);
        assert!((ex - 0.5 * (num / a.area() + num / b.area())).abs() < 1e-6);
    }

    #[test]
    fn crisp_operands_use_membership_limit() {
        let t = Trapezoid::symmetric(0.0, 0.2, 0.6);
        let p = Trapezoid::crisp(0.2);
        // Ratio for p is μ_t(0.2) = 0.5; ratio for t is 0 (a point has no area).
        assert!((p.similarity(&t) - 0.25).abs() < 1e-12);
        assert!((p.similarity(&p) - 1.0).abs() < 1e-12);
    }
}
