//! The heading trapezoid of one cell, `G = (h, c, w1, w0, b)` (paper Section III), and the two
//! operations of the sensor model and the update: the hull **union** with angle unwrapping
//! and the product **intersection** kept as its outer trapezoidal envelope.
//!
//! Angles are radians in `f32` (storage precision of the grid); widths are **full** widths.

use std::f32::consts::{PI, TAU};

/// Gap below which a height equals a bias ("flat" trapezoid, no heading information).
const FLAT_EPS: f32 = 1e-6;

/// One heading trapezoid. `μ(θ) = h` on the core, `b` outside the support, linear between.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingTrap {
    pub h: f32,
    /// Centre, radians in `[0, 2π)` once [`HeadingTrap::clamped`].
    pub c: f32,
    /// Full core width (α = 1), radians.
    pub core: f32,
    /// Full support width (α = 0), radians.
    pub support: f32,
    pub b: f32,
}

/// `a` wrapped to `[0, 2π)`.
#[inline]
pub fn wrap_positive(a: f32) -> f32 {
    // The hot loops pass angles within a turn of [0, 2π): there `rem_euclid` is one
    // subtraction or addition, exact for [2π, 4π) (Sterbenz) and the same rounding as
    // `rem_euclid`'s own `r + 2π` below 0. Skipping the `fmod` is 2 % of a global pass.
    if (0.0..TAU).contains(&a) {
        return a;
    }
    if (TAU..2.0 * TAU).contains(&a) {
        return a - TAU;
    }
    if a < 0.0 && a > -TAU {
        let r = a + TAU;
        return if r >= TAU { 0.0 } else { r };
    }
    let r = a.rem_euclid(TAU);
    if r >= TAU {
        0.0
    } else {
        r
    }
}

/// `a` shifted by a multiple of 2π to lie within π of `reference`.
#[inline]
pub fn unwrap_near(a: f32, reference: f32) -> f32 {
    let mut d = (a - reference).rem_euclid(TAU);
    if d > PI {
        d -= TAU;
    }
    reference + d
}

/// Distance on the circle, in `[0, π]`. Exact (no modular rounding) when `|a − b| ≤ π`, so
/// breakpoints on both sides of a centre are treated alike.
#[inline]
pub(crate) fn circ_dist(a: f32, b: f32) -> f32 {
    let mut d = (a - b).abs();
    if d > PI {
        d %= TAU;
        if d > PI {
            d = TAU - d;
        }
    }
    d
}

impl HeadingTrap {
    /// Total ignorance: `h = 1` for every heading (G0 of the paper).
    pub fn ignorance(bias: f32) -> Self {
        Self {
            h: 1.0,
            c: 0.0,
            core: TAU,
            support: TAU,
            b: bias,
        }
    }

    /// A flat trapezoid at level `v` (no heading information).
    pub fn flat(v: f32) -> Self {
        Self {
            h: v,
            c: 0.0,
            core: TAU,
            support: TAU,
            b: v,
        }
    }

    /// Possibility of heading `theta` (radians, any wrap).
    #[inline]
    pub fn membership(&self, theta: f32) -> f32 {
        self.membership_at_dist(circ_dist(theta, self.c))
    }

    #[inline]
    fn membership_at_dist(&self, d: f32) -> f32 {
        // A small slack at the edges: vertical edges (core = support) must not flip with the
        // rounding of the angle (the envelope stays on the outer side).
        let hc = 0.5 * self.core + 1e-5;
        let hs = 0.5 * self.support + 1e-5;
        if d <= hc {
            self.h
        } else if d >= hs {
            self.b
        } else {
            self.h - (self.h - self.b) * (d - hc) / (hs - hc)
        }
    }

    /// α-cut width at 0.8 as in [TCS] `locate`: `0.8·core + 0.2·support`.
    #[inline]
    pub fn width_at_08(&self) -> f32 {
        0.8 * self.core + 0.2 * self.support
    }

    /// Consistency rules of [TCS `CheckConsistency`]:
    /// `bias ≤ b ≤ h ≤ 1`, `0 ≤ core ≤ support ≤ 2π`, centre in `[0, 2π)`, flat when `h == b`.
    #[inline]
    pub fn clamped(mut self, bias: f32) -> Self {
        self.h = self.h.clamp(bias, 1.0);
        self.b = self.b.clamp(bias, self.h);
        self.support = self.support.clamp(0.0, TAU);
        self.core = self.core.clamp(0.0, self.support);
        self.c = wrap_positive(self.c);
        if self.h - self.b <= FLAT_EPS {
            self.b = self.h;
            self.core = TAU;
            self.support = TAU;
            self.c = 0.0;
        }
        self
    }

    /// The trapezoid with its heights scaled by `k` (the heading shape kept), clamped.
    #[inline]
    pub fn scaled(&self, k: f32, bias: f32) -> HeadingTrap {
        HeadingTrap {
            h: self.h * k,
            b: self.b * k,
            ..*self
        }
        .clamped(bias)
    }

    /// [`HeadingTrap::scaled`] by `k`, then `shift` added to both heights (the additive
    /// normalisation), clamped: the same result for a clamped trapezoid, without re-wrapping
    /// its centre (the hot loop of a discounted update).
    #[inline]
    pub fn scaled_then_shifted(&self, k: f32, shift: f32, bias: f32) -> HeadingTrap {
        let h = ((self.h * k).max(bias) + shift).min(1.0);
        let b = ((self.b * k).max(bias) + shift).min(h);
        if h - b <= FLAT_EPS {
            return HeadingTrap::flat(h);
        }
        HeadingTrap { h, b, ..*self }
    }

    /// True when the trapezoid carries no heading information.
    #[inline]
    pub fn is_flat(&self) -> bool {
        self.h - self.b <= FLAT_EPS || self.core >= TAU
    }

    /// Hull union with unwrapping [TCS `F2_5Cell.union`, ENG unwrap]: the other operand is
    /// returned when one sits at the floor; otherwise support and core are the hulls of both,
    /// `h` and `b` the maxima. The second centre is first moved within π of the first, so
    /// candidates at +179° and −179° give a 2° hull, not 358°.
    #[inline]
    pub fn union(&self, o: &HeadingTrap, bias: f32) -> HeadingTrap {
        if self.h <= bias + FLAT_EPS {
            return *o;
        }
        if o.h <= bias + FLAT_EPS {
            return *self;
        }
        let c2 = unwrap_near(o.c, self.c);
        let ls = (self.c - 0.5 * self.support).min(c2 - 0.5 * o.support);
        let rs = (self.c + 0.5 * self.support).max(c2 + 0.5 * o.support);
        let lc = (self.c - 0.5 * self.core).min(c2 - 0.5 * o.core);
        let rc = (self.c + 0.5 * self.core).max(c2 + 0.5 * o.core);
        // The result is symmetric about the middle of the core hull, so its support must reach
        // the farther of the two support edges on both sides to stay an outer hull.
        let c = 0.5 * (lc + rc);
        HeadingTrap {
            h: self.h.max(o.h),
            c,
            core: rc - lc,
            support: 2.0 * (c - ls).max(rs - c),
            b: self.b.max(o.b),
        }
        .clamped(bias)
    }

    /// The 4 breakpoints `c ∓ support/2, c ∓ core/2` around `centre` (already unwrapped).
    #[inline]
    fn breakpoints(&self, centre: f32) -> [f32; 4] {
        [
            centre - 0.5 * self.support,
            centre - 0.5 * self.core,
            centre + 0.5 * self.core,
            centre + 0.5 * self.support,
        ]
    }

    /// Product intersection kept as its outer trapezoidal envelope ([TCS]
    /// `intersectionEnveloped`), then clamped: core between the end of the first ascent and
    /// the start of the last descent of the product sampled at the 8 breakpoints; support =
    /// hull of both supports, so supports never shrink. The one change: the height is the
    /// maximum over the core breakpoints (equal to [TCS] for unimodal products). (A tight
    /// envelope whose supports can shrink lost its comparison: docs/decisions.md.)
    #[inline]
    pub fn intersect(&self, o: &HeadingTrap, bias: f32) -> HeadingTrap {
        // Fast path: a flat operand only scales the other (exact for both modes, except that
        // the faithful support is the hull of both supports).
        if self.is_flat() || o.is_flat() {
            // Both flat: the one first in the fixed order scales the other (commutative).
            let self_first = !o.is_flat() || (self.is_flat() && self.order_key() <= o.order_key());
            let (flat, other) = if self_first { (self, o) } else { (o, self) };
            let mut r = HeadingTrap {
                h: flat.h * other.h,
                c: other.c,
                core: other.core,
                support: other.support,
                b: flat.h * other.b,
            };
            r.support = self.support.max(o.support);
            return r.clamped(bias);
        }
        // The product is commutative, its sampled envelope is not: the breakpoints are
        // unwrapped around the first operand's centre, and when two of them (one of each
        // operand) nearly coincide, the 2π rounding can swap them and turn a point core into
        // a 90° one. Taking the operands in one fixed order makes the result a function of
        // the pair (found by the commutativity property test).
        let (p, q) = if self.order_key() <= o.order_key() {
            (self, o)
        } else {
            (o, self)
        };
        let c1 = p.c;
        let c2 = unwrap_near(q.c, c1);
        let a = p.breakpoints(c1);
        let bb = q.breakpoints(c2);
        let x = merge_sorted(a, bb);
        let mut y = [0.0f32; 8];
        for i in 0..8 {
            y[i] = p.membership(x[i]) * q.membership(x[i]);
        }
        faithful_envelope(&x, &y, bias)
    }

    /// A total order of trapezoids (their fields' bits; all are non-negative, so the bits
    /// order as the values do): which operand of an intersection comes first.
    #[inline]
    fn order_key(&self) -> (u32, u32, u32, u32, u32) {
        (
            self.c.to_bits(),
            self.core.to_bits(),
            self.support.to_bits(),
            self.h.to_bits(),
            self.b.to_bits(),
        )
    }
}

#[inline]
fn merge_sorted(a: [f32; 4], b: [f32; 4]) -> [f32; 8] {
    let mut out = [0.0f32; 8];
    let (mut i, mut j) = (0, 0);
    for slot in out.iter_mut() {
        if j >= 4 || (i < 4 && a[i] <= b[j]) {
            *slot = a[i];
            i += 1;
        } else {
            *slot = b[j];
            j += 1;
        }
    }
    out
}

/// Left end of the plateau reached by the initial non-decreasing run, and right end of the
/// plateau reached by the final non-increasing run (scanning from the right).
#[inline]
fn core_indices(y: &[f32; 8]) -> (usize, usize) {
    // Plateaus are compared with a relative tolerance so that the operand order (which shifts
    // the breakpoints by 2π and changes their rounding) does not change the result.
    let same = |a: f32, b: f32| (a - b).abs() <= 1e-6 * a.abs().max(b.abs()) + 1e-9;
    let mut i = 0;
    while i < 7 && (y[i + 1] >= y[i] || same(y[i + 1], y[i])) {
        i += 1;
    }
    let mut ib = i;
    while ib > 0 && same(y[ib - 1], y[i]) {
        ib -= 1;
    }
    let mut j = 7;
    while j > 0 && (y[j - 1] >= y[j] || same(y[j - 1], y[j])) {
        j -= 1;
    }
    let mut ic = j;
    while ic < 7 && same(y[ic + 1], y[j]) {
        ic += 1;
    }
    if ib > ic {
        std::mem::swap(&mut ib, &mut ic);
    }
    (ib, ic)
}

fn faithful_envelope(x: &[f32; 8], y: &[f32; 8], bias: f32) -> HeadingTrap {
    let (ib, ic) = core_indices(y);
    let mut h = y[ib];
    for &v in &y[ib..=ic] {
        h = h.max(v);
    }
    HeadingTrap {
        h,
        c: 0.5 * (x[ib] + x[ic]),
        core: x[ic] - x[ib],
        support: x[7] - x[0],
        b: y[0].max(y[7]),
    }
    .clamped(bias)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const B: f32 = 0.01;

    fn deg(d: f32) -> f32 {
        d.to_radians()
    }

    fn trap(h: f32, c_deg: f32, core_deg: f32, sup_deg: f32) -> HeadingTrap {
        HeadingTrap {
            h,
            c: deg(c_deg),
            core: deg(core_deg),
            support: deg(sup_deg),
            b: B,
        }
        .clamped(B)
    }

    #[test]
    fn membership_shape() {
        let t = trap(0.9, 10.0, 20.0, 60.0);
        assert_eq!(t.membership(deg(10.0)), 0.9);
        assert_eq!(t.membership(deg(19.9)), 0.9);
        assert!((t.membership(deg(30.0)) - (0.9 - 0.89 * 0.5)).abs() < 1e-4);
        assert_eq!(t.membership(deg(45.0)), B);
        // Wraps: 10° − 360°.
        assert_eq!(t.membership(deg(-350.0)), 0.9);
    }

    /// Found by the commutativity property: `g`'s support edge and `s`'s core edge 0.8 mrad
    /// apart; unwrapped around either centre they came out in either order, and the core
    /// of the envelope was 0° one way and 92° the other.
    #[test]
    fn a_narrow_and_a_wide_heading_intersect_the_same_in_either_order() {
        let g = HeadingTrap {
            h: 0.594_532_67,
            c: 0.381_488_53,
            core: 0.332_937_6,
            support: 1.029_460_1,
            b: 0.030_161_265,
        };
        let s = HeadingTrap {
            h: 0.646_830_8,
            c: 1.525_487,
            core: 1.257_092_4,
            support: deg(150.0),
            b: 0.311_484_55,
        };
        let (a, b) = (g.intersect(&s, B), s.intersect(&g, B));
        assert_eq!(a, b);
        assert!((a.h - 0.282_311_6).abs() < 1e-6, "{a:?}");
    }

    #[test]
    fn union_across_pi_is_narrow() {
        let a = trap(1.0, 179.0, 20.0, 110.0);
        let b = trap(1.0, -179.0, 20.0, 110.0);
        let u = a.union(&b, B);
        assert!(
            (u.core - deg(22.0)).abs() < 1e-4,
            "core {}",
            u.core.to_degrees()
        );
        assert!((u.support - deg(112.0)).abs() < 1e-4);
        assert!(circ_dist(u.c, PI) < 1e-4);
        // Order does not matter.
        let v = b.union(&a, B);
        assert!((v.core - u.core).abs() < 1e-5 && circ_dist(v.c, u.c) < 1e-4);
    }

    #[test]
    fn union_with_floor_is_identity() {
        let a = trap(0.7, 40.0, 20.0, 110.0);
        assert_eq!(a.union(&HeadingTrap::flat(B), B), a);
        assert_eq!(HeadingTrap::flat(B).union(&a, B), a);
    }

    #[test]
    fn faithful_numbers_from_the_design() {
        // ignorance × (core 20°, support 110°) → core 20°, support 360°.
        let r = HeadingTrap::ignorance(B).intersect(&trap(1.0, 30.0, 20.0, 110.0), B);
        assert!((r.core - deg(20.0)).abs() < 1e-4 && (r.support - TAU).abs() < 1e-5 && r.h == 1.0);
        // 110° × 110° with centres 3° apart → core 17°, support 113°.
        let a = trap(1.0, 0.0, 20.0, 110.0);
        let b = trap(1.0, 3.0, 20.0, 110.0);
        let r = a.intersect(&b, B);
        assert!((r.core - deg(17.0)).abs() < 1e-4, "{}", r.core.to_degrees());
        assert!((r.support - deg(113.0)).abs() < 1e-4);
        assert!(circ_dist(r.c, deg(1.5)) < 1e-4);
    }

    fn arb_trap() -> impl Strategy<Value = HeadingTrap> {
        (
            0.02f32..1.0,
            -400.0f32..400.0,
            0.0f32..200.0,
            1.0f32..200.0,
            0.0f32..0.5,
        )
            .prop_map(|(h, c, core, extra, bfrac)| {
                HeadingTrap {
                    h,
                    c: deg(c),
                    core: deg(core),
                    support: deg((core + extra).min(360.0)),
                    b: B + bfrac * (h - B).max(0.0),
                }
                .clamped(B)
            })
    }

    #[test]
    fn wrap_positive_at_the_edges_of_its_fast_paths() {
        let next_down = |x: f32| f32::from_bits(x.to_bits() - 1);
        for a in [
            0.0,
            -0.0,
            TAU,
            next_down(TAU),
            2.0 * TAU,
            next_down(2.0 * TAU),
            -TAU,
            f32::from_bits(0x8000_0001),
            -1e-9,
            1e-9,
            -next_down(TAU),
            100.0,
            -100.0,
        ] {
            let r = a.rem_euclid(TAU);
            let slow = if r >= TAU { 0.0 } else { r };
            assert_eq!(wrap_positive(a).to_bits(), slow.to_bits(), "{a}");
            assert!((0.0..TAU).contains(&wrap_positive(a)), "{a}");
        }
        assert!(wrap_positive(f32::NAN).is_nan());
    }

    proptest! {
        #[test]
        fn wrap_positive_is_rem_euclid_bit_for_bit(a in -40.0f32..40.0) {
            let r = a.rem_euclid(TAU);
            let slow = if r >= TAU { 0.0 } else { r };
            prop_assert_eq!(wrap_positive(a).to_bits(), slow.to_bits());
        }

        #[test]
        fn scaled_then_shifted_is_scaled_shifted_and_clamped(
            t in arb_trap(), k in 0.0f32..1.0, shift in 0.0f32..0.99,
        ) {
            let s = t.scaled(k, B);
            let slow = HeadingTrap {
                h: (s.h + shift).min(1.0),
                b: (s.b + shift).min((s.h + shift).min(1.0)),
                ..s
            }
            .clamped(B);
            prop_assert_eq!(t.scaled_then_shifted(k, shift, B), slow);
        }

        #[test]
        fn faithful_envelope_dominates_in_the_core(g in arb_trap(), s in arb_trap()) {
            prop_assume!(g.support <= PI || s.support <= PI);
            let r = g.intersect(&s, B);
            // Inside the core the envelope is at its height, which is never below the product
            // at the breakpoints there.
            let c2 = unwrap_near(s.c, g.c);
            let mut pts: Vec<f32> = g.breakpoints(g.c).into_iter().chain(s.breakpoints(c2)).collect();
            pts.retain(|&t| circ_dist(t, r.c) <= 0.5 * r.core + 1e-4);
            for t in pts {
                let p = (g.membership(t) * s.membership(t)).max(B);
                prop_assert!(r.membership(t) >= p - 1e-5);
            }
            // And the support is the hull of both supports: it never shrinks.
            prop_assert!(r.support >= g.support.max(s.support) - 1e-4);
        }

        #[test]
        fn intersection_is_commutative(g in arb_trap(), s in arb_trap()) {
            // Exactly, whatever the supports: the operands are taken in one fixed order.
            prop_assert_eq!(g.intersect(&s, B), s.intersect(&g, B));
        }

        /// Flat operands of both kinds (a full-circle core with `b < h`, as predict's growth
        /// makes them, and `h = b`): the fast path is commutative too.
        #[test]
        fn intersection_with_flat_operands_is_commutative(
            g in arb_trap(), h in 0.02f32..1.0, frac in 0.0f32..1.0, c in 0.0f32..TAU, hf in 0.01f32..1.0,
        ) {
            let full_core = HeadingTrap { h, c, core: TAU, support: TAU, b: B + frac * (h - B) }.clamped(B);
            let flat = HeadingTrap::flat(hf);
            // A second full-circle cell, with other heights.
            let other_full = HeadingTrap { h: hf, c: 0.5, core: TAU, support: TAU, b: B }.clamped(B);
            for (a, b) in [(full_core, flat), (full_core, g), (flat, g), (full_core, other_full)] {
                prop_assert_eq!(a.intersect(&b, B), b.intersect(&a, B));
            }
        }

        #[test]
        fn ignorance_is_the_identity(s in arb_trap()) {
            let r = HeadingTrap::ignorance(B).intersect(&s, B);
            prop_assert!((r.h - s.h).abs() < 1e-6);
            prop_assert!((r.core - s.core).abs() < 1e-5);
            if !s.is_flat() {
                prop_assert!(circ_dist(r.c, s.c) < 1e-5);
            }
        }

        #[test]
        fn union_dominates_both(a in arb_trap(), b in arb_trap()) {
            let u = a.union(&b, B);
            for k in 0..360 {
                let t = deg(k as f32);
                prop_assert!(u.membership(t) >= a.membership(t).max(b.membership(t)) - 1e-4
                    || u.support >= TAU - 1e-4 && u.h >= a.h.max(b.h) - 1e-6);
            }
        }
    }
}
