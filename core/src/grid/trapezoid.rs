//! The heading trapezoid of one cell, `G = (h, c, w1, w0, b)` (algorithm.md §2.1), and the two
//! operations of the sensor model and the update: the hull **union** with angle unwrapping
//! (§2.4) and the product **intersection** kept as its outer trapezoidal envelope (§2.5).
//!
//! Angles are radians in `f32` (storage precision of the grid); widths are **full** widths.

use std::f32::consts::{PI, TAU};

/// Gap below which a height equals a bias ("flat" trapezoid, no heading information).
const FLAT_EPS: f32 = 1e-6;

/// How the product of two heading trapezoids is turned back into a trapezoid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EnvelopeMode {
    /// [TCS `intersectionEnveloped`]: core between the end of the first ascent and the start of
    /// the last descent of the product sampled at the 8 breakpoints; support = hull of both
    /// supports, so supports never shrink (algorithm.md §2.5, pitfall 13). The one change: the
    /// height is the maximum over the core breakpoints (equal to TCS for unimodal products).
    #[default]
    Faithful,
    /// Deviation: height = exact maximum of the product (breakpoints and the vertices of its
    /// quadratic pieces), support edges as close as possible while the symmetric trapezoid still
    /// dominates the product everywhere. Supports can shrink.
    Tight,
}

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

    /// Consistency rules of [TCS `CheckConsistency`] (algorithm.md §2.1):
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

    /// Product intersection kept as a trapezoid (algorithm.md §2.5), then clamped.
    #[inline]
    pub fn intersect(&self, o: &HeadingTrap, mode: EnvelopeMode, bias: f32) -> HeadingTrap {
        // Fast path: a flat operand only scales the other (exact for both modes, except that
        // the faithful support is the hull of both supports).
        if self.is_flat() || o.is_flat() {
            let (flat, other) = if self.is_flat() { (self, o) } else { (o, self) };
            let mut r = HeadingTrap {
                h: flat.h * other.h,
                c: other.c,
                core: other.core,
                support: other.support,
                b: flat.h * other.b,
            };
            if mode == EnvelopeMode::Faithful {
                r.support = self.support.max(o.support);
            }
            return r.clamped(bias);
        }
        let c1 = self.c;
        let c2 = unwrap_near(o.c, c1);
        let a = self.breakpoints(c1);
        let bb = o.breakpoints(c2);
        let x = merge_sorted(a, bb);
        let mut y = [0.0f32; 8];
        for i in 0..8 {
            y[i] = self.membership(x[i]) * o.membership(x[i]);
        }
        match mode {
            EnvelopeMode::Faithful => faithful_envelope(&x, &y, bias),
            EnvelopeMode::Tight => tight_envelope(self, o, &x, bias),
        }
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

/// Number of samples per piece used to fit the tight support (the vertex is added exactly).
const TIGHT_SAMPLES: usize = 16;

fn tight_envelope(g: &HeadingTrap, s: &HeadingTrap, x: &[f32; 8], bias: f32) -> HeadingTrap {
    let prod = |t: f32| g.membership(t) * s.membership(t);
    let c1 = g.c;
    // The product's pieces on the whole circle: both operands' breakpoints, also shifted by
    // ±2π, inside [c1 − π, c1 + π]. On each piece both memberships are linear, so the product
    // is quadratic with at most one interior extremum (its vertex).
    let mut bp = [0.0f32; 26];
    let mut n = 0;
    bp[n] = c1 - PI;
    n += 1;
    bp[n] = c1 + PI;
    n += 1;
    for &xi in x {
        for shift in [-TAU, 0.0, TAU] {
            let t = xi + shift;
            if t > c1 - PI && t < c1 + PI {
                bp[n] = t;
                n += 1;
            }
        }
    }
    let bp = &mut bp[..n];
    bp.sort_by(f32::total_cmp);
    // Candidates for the maximum (breakpoints and vertices).
    let mut hmax = 0.0f32;
    let mut tbest = c1;
    let cand = |t: f32, hmax: &mut f32, tbest: &mut f32| {
        let p = prod(t);
        if p > *hmax {
            *hmax = p;
            *tbest = t;
        }
    };
    for i in 0..n {
        cand(bp[i], &mut hmax, &mut tbest);
        if i + 1 < n && bp[i + 1] - bp[i] > 1e-6 {
            if let Some(t) = vertex(&prod, bp[i], bp[i + 1]) {
                cand(t, &mut hmax, &mut tbest);
            }
        }
    }
    // The top plateau, measured around the best point so that it never straddles the
    // window's ends.
    let tol = hmax * 1e-5 + 1e-8;
    let (mut xl, mut xr) = (f32::INFINITY, f32::NEG_INFINITY);
    for i in 0..n {
        let mut take = |t: f32| {
            if prod(t) >= hmax - tol {
                let t = unwrap_near(t, tbest);
                xl = xl.min(t);
                xr = xr.max(t);
            }
        };
        take(bp[i]);
        if i + 1 < n && bp[i + 1] - bp[i] > 1e-6 {
            if let Some(t) = vertex(&prod, bp[i], bp[i + 1]) {
                take(t);
            }
        }
    }
    let centre = 0.5 * (xl + xr);
    let half_core = 0.5 * (xr - xl);
    // Every sample: evenly spaced on each piece plus the inner limits at its ends (where a
    // ramp meets a support edge the worst ratio is approached from inside).
    let samples = |f: &mut dyn FnMut(f32)| {
        for i in 0..n - 1 {
            let (u, v) = (bp[i], bp[i + 1]);
            if v - u <= 1e-7 {
                continue;
            }
            for k in 0..=TIGHT_SAMPLES {
                f(u + (v - u) * k as f32 / TIGHT_SAMPLES as f32);
            }
            let e = 1e-4_f32.min(0.5 * (v - u));
            f(u + e);
            f(v - e);
            if let Some(t) = vertex(&prod, u, v) {
                f(t);
            }
        }
    };
    // Bias: the product at the antipode of the core.
    let mut b = prod(centre + PI);
    // Ramp length so that the line from (core edge, hmax) to (support edge, b) stays above.
    let mut ramp = 0.0f32;
    if hmax - b > FLAT_EPS {
        samples(&mut |t| {
            let p = prod(t);
            let dist = circ_dist(t, centre) - half_core;
            if p > b && dist > 0.0 {
                ramp = ramp.max((hmax - b) * dist / (hmax - p).max(1e-6));
            }
        });
    }
    // A small margin keeps the envelope outside the product between samples.
    let mut half_support = half_core + ramp * 1.02 + 1e-4;
    if half_support >= PI {
        // The ramp cannot reach far enough: the support is the whole circle and the bias must
        // rise to dominate what the ramp leaves out.
        half_support = PI;
        let span = (PI - half_core).max(1e-6);
        samples(&mut |t| {
            let p = prod(t);
            let dist = circ_dist(t, centre) - half_core;
            if dist > 0.0 && p > b {
                b = b.max(hmax - (hmax - p) * span / dist + 1e-4);
            }
        });
        b = b.min(hmax);
    }
    // Beyond the support the envelope is flat at b: it must cover the product there too.
    samples(&mut |t| {
        if circ_dist(t, centre) >= half_support {
            b = b.max(prod(t));
        }
    });
    let gap = TAU - 2.0 * half_support;
    if gap > 0.0 {
        for k in 0..=TIGHT_SAMPLES {
            b = b.max(prod(
                centre + half_support + gap * k as f32 / TIGHT_SAMPLES as f32,
            ));
        }
        for &t in bp.iter() {
            if circ_dist(t, centre) >= half_support {
                b = b.max(prod(t));
            }
        }
    }
    HeadingTrap {
        h: hmax,
        c: centre,
        core: 2.0 * half_core,
        support: 2.0 * half_support,
        b: b.min(hmax),
    }
    .clamped(bias)
}

/// Interior vertex of the quadratic `f` on `[u, v]` (from three samples), if any.
#[inline]
fn vertex(f: &impl Fn(f32) -> f32, u: f32, v: f32) -> Option<f32> {
    let m = 0.5 * (u + v);
    let (fu, fm, fv) = (f(u), f(m), f(v));
    let half = 0.5 * (v - u);
    let curv = fu - 2.0 * fm + fv; // = 2·a·half²
    if curv.abs() < 1e-9 {
        return None;
    }
    let t = m - half * (fv - fu) / (2.0 * curv);
    (t > u && t < v).then_some(t)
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
        let r = HeadingTrap::ignorance(B).intersect(
            &trap(1.0, 30.0, 20.0, 110.0),
            EnvelopeMode::Faithful,
            B,
        );
        assert!((r.core - deg(20.0)).abs() < 1e-4 && (r.support - TAU).abs() < 1e-5 && r.h == 1.0);
        // 110° × 110° with centres 3° apart → core 17°, support 113°.
        let a = trap(1.0, 0.0, 20.0, 110.0);
        let b = trap(1.0, 3.0, 20.0, 110.0);
        let r = a.intersect(&b, EnvelopeMode::Faithful, B);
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

    proptest! {
        #[test]
        fn tight_envelope_dominates_the_product(g in arb_trap(), s in arb_trap()) {
            // Two supports over 180° can make the product bimodal (noted in TCS).
            prop_assume!(g.support <= PI || s.support <= PI);
            let r = g.intersect(&s, EnvelopeMode::Tight, B);
            for k in 0..1000 {
                let t = -PI + TAU * k as f32 / 1000.0;
                let p = (g.membership(t) * s.membership(t)).max(B);
                // 1e-3: f32 rounding at wrapped vertical edges, near the floor.
                prop_assert!(r.membership(t) >= p - 1e-3,
                    "t={} env={} prod={} r={:?}", t, r.membership(t), p, r);
            }
        }

        #[test]
        fn faithful_envelope_dominates_in_the_core(g in arb_trap(), s in arb_trap()) {
            prop_assume!(g.support <= PI || s.support <= PI);
            let r = g.intersect(&s, EnvelopeMode::Faithful, B);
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
            // Faithful mode only: the tight mode is a sampled fit (an outer envelope either
            // way, tested below, but its support and bias depend slightly on the sampling).
            // The 8-breakpoint algorithm works on one unwrapped interval: supports over 180°
            // reach around the circle and the operand order then matters (TCS has the same).
            let narrow = |t: HeadingTrap| {
                let support = t.support.min(deg(150.0)).max(deg(2.0));
                HeadingTrap { support, core: t.core.min(support - deg(2.0)), ..t }.clamped(B)
            };
            let (g, s) = (narrow(g), narrow(s));
            let a = g.intersect(&s, EnvelopeMode::Faithful, B);
            let b = s.intersect(&g, EnvelopeMode::Faithful, B);
            prop_assert!((a.h - b.h).abs() < 1e-5 && (a.b - b.b).abs() < 1e-5);
            if a.h - a.b >= 0.01 {
                prop_assert!((a.core - b.core).abs() < 2e-4 && (a.support - b.support).abs() < 2e-3);
                if a.core < TAU - 1e-3 {
                    prop_assert!(circ_dist(a.c, b.c) < 2e-4, "{:?} {:?}", a, b);
                }
            }
        }

        #[test]
        fn ignorance_is_the_identity(s in arb_trap()) {
            for mode in [EnvelopeMode::Faithful, EnvelopeMode::Tight] {
                let r = HeadingTrap::ignorance(B).intersect(&s, mode, B);
                prop_assert!((r.h - s.h).abs() < 1e-6);
                prop_assert!((r.core - s.core).abs() < 1e-5);
                if !s.is_flat() {
                    prop_assert!(circ_dist(r.c, s.c) < 1e-5);
                }
                if mode == EnvelopeMode::Tight {
                    prop_assert!((r.support - s.support).abs() < 1e-5);
                }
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
