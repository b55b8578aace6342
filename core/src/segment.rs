//! Fuzzy segments: breakpoints + IEPF, orthogonal fit in normal form, trapezoidal ρ/φ uncertainty.
//!
//! One scan becomes fuzzy segments in five steps (paper Section II):
//! 1. **Points.** Usable beams (valid, finite, `0 < r < max_range`) become points in the robot
//!    frame through the laser mount; everything else is dropped, never turned into a point.
//! 2. **Breakpoints.** The point sequence is cut wherever two consecutive points are more than
//!    [`ExtractorConfig::break_distance_m`] apart.
//! 3. **IEPF (split only).** Each piece is split at the point farthest from its chord (the line
//!    through its first and last points) while that distance exceeds `ρ_max`, with `ρ_max`
//!    optionally growing with range: `ρ_max(r) = max(rho_max_m, rho_max_per_m · r)`. When ρ_max
//!    depends on range, the split point is the one with the largest ratio `distance / ρ_max(r)`
//!    (the classic farthest point when ρ_max is constant). **The split point is shared** by both
//!    halves (standard IEPF: a corner point lies on both walls). Sets with fewer than `N_min`
//!    points are discarded as noise. An explicit stack keeps groups in scan order. Optionally
//!    (default on, [`ExtractorConfig::merge_adjacent`]) adjacent groups are then re-joined while
//!    their union passes the same chord test, which undoes splits at a noisy point of a wall
//!    parallel to the chord.
//! 4. **Orthogonal regression** in Hessian normal form, closed form
//!    `φ = ½·atan2(−2Sxy, Syy − Sxx)`, no snapping; endpoints are the extreme points along the
//!    line direction, projected on the line; `σ_ρ = sqrt(λ_min / n)`.
//! 5. **Fuzzy segment.** ρ trapezoid = fit factor (Student-t intervals) ⊕ laser range factor ⊕
//!    dead-reckoning bound, with a minimum width; φ widths `atan(2·v/len)`; segments shorter than
//!    [`ExtractorConfig::min_length_m`] are rejected.

use std::f64::consts::PI;

use crate::fuzzy::Trapezoid;
use crate::geometry::{wrap_angle, NormalLine, Point2};
use crate::scan::{LaserMount, Scan};

/// A fuzzy segment `FS = (φ, ρ, tρ, p_i, p_f, N)` in the robot frame (or the world frame for
/// map building). Widths are **full** widths of symmetric trapezoids (as everywhere in the
/// crate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FuzzySegment {
    /// Normal-form line `x cos φ + y sin φ = ρ`, `ρ ≥ 0`, `φ ∈ (−π, π]`.
    pub rho_m: f64,
    pub phi_rad: f64,
    /// ρ trapezoid: full core width (α = 1) and full support width (α = 0), metres.
    pub rho_core_m: f64,
    pub rho_support_m: f64,
    /// φ trapezoid: full core and support widths, radians.
    pub phi_core_rad: f64,
    pub phi_support_rad: f64,
    /// Endpoints, projected on the line, ordered along the line direction `(−sin φ, cos φ)`.
    pub start: Point2<f64>,
    pub end: Point2<f64>,
    /// Number of laser readings supporting the segment (capped on fusion).
    pub n_points: u32,
    /// Number of scans in which the segment was observed (1 at creation).
    pub n_observations: u32,
    /// Scans since it was last re-observed (0 when seen in the current scan).
    pub scans_since_seen: u32,
}

impl FuzzySegment {
    pub fn length_m(&self) -> f64 {
        (self.end - self.start).norm()
    }

    /// The infinite line carrying the segment.
    pub fn line(&self) -> NormalLine {
        NormalLine {
            rho_m: self.rho_m,
            phi_rad: self.phi_rad,
        }
    }

    /// Midpoint of the two endpoints.
    pub fn midpoint(&self) -> Point2<f64> {
        Point2::new(
            0.5 * (self.start.x + self.end.x),
            0.5 * (self.start.y + self.end.y),
        )
    }

    /// The ρ trapezoid `T(ρ; rho_core, rho_support)`.
    pub fn rho_trapezoid(&self) -> Trapezoid {
        Trapezoid::symmetric(self.rho_m, self.rho_core_m, self.rho_support_m)
    }

    /// The φ trapezoid `T(φ; phi_core, phi_support)` (centre not wrapped: compare angles
    /// through differences).
    pub fn phi_trapezoid(&self) -> Trapezoid {
        Trapezoid::symmetric(self.phi_rad, self.phi_core_rad, self.phi_support_rad)
    }

    /// Euclidean distance from the origin (the robot) to the closest point of the segment.
    pub fn distance_from_origin_m(&self) -> f64 {
        let d = self.end - self.start;
        let l2 = d.norm_squared();
        let t = if l2 > 0.0 {
            (-(self.start.coords.dot(&d)) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.start + d * t).coords.norm()
    }

    /// All numeric fields finite.
    pub fn is_finite(&self) -> bool {
        self.rho_m.is_finite()
            && self.phi_rad.is_finite()
            && self.rho_core_m.is_finite()
            && self.rho_support_m.is_finite()
            && self.phi_core_rad.is_finite()
            && self.phi_support_rad.is_finite()
            && self.start.x.is_finite()
            && self.start.y.is_finite()
            && self.end.x.is_finite()
            && self.end.y.is_finite()
    }
}

/// Parameters of [`SegmentExtractor`]. Metres and radians. Defaults are documented per field;
/// sources: \[TCS] = the reference code's value, \[ENG] = our choice (core/README.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtractorConfig {
    /// Breakpoint distance `d_break`: consecutive points farther apart start a new piece.
    /// Default 0.5 m \[ENG]; the reference default of 1.5 m bridges doorways (a segment spanning
    /// a door is longer than either wall and matches neither).
    pub break_distance_m: f64,
    /// IEPF `N_min`: fewest points per group. Default 6 \[TCS].
    pub min_points: usize,
    /// IEPF `ρ_max` floor, metres. Default 0.08 m \[ENG]: the reference 0.30 m is coarse for a
    /// laser (pitfall 11), while below ~6σ of the range noise the chord through two noisy
    /// endpoints splits straight walls into short, poorly oriented fragments.
    pub rho_max_m: f64,
    /// IEPF `ρ_max` growth with range: `ρ_max(r) = max(rho_max_m, rho_max_per_m · r)`.
    /// Default 0.015 (1.5 cm per metre) \[ENG]; 0 gives the paper's constant ρ_max.
    pub rho_max_per_m: f64,
    /// After splitting, join adjacent groups whose union still passes the chord test. Default
    /// true \[ENG]: plain IEPF (false) splits a wall parallel to the chord at its noisiest point
    /// and leaves short, badly oriented fragments.
    pub merge_adjacent: bool,
    /// Fit-factor quantiles (core, support) of Student's t with `n − 1` d.o.f.; each factor is
    /// a full width `2·t(p, n−1)·σ_ρ`. Defaults 0.84 and 0.975 \[TCS].
    pub fit_core_quantile: f64,
    pub fit_support_quantile: f64,
    /// Laser range factor, full widths (core, support), metres. Defaults 0.01 / 0.03 m
    /// (1σ / 3σ for σ_r ≈ 1 cm, SICK LMS 2xx datasheet order) \[ENG].
    pub range_core_m: f64,
    pub range_support_m: f64,
    /// Dead-reckoning bound, full widths (core, support), metres. Defaults 0.0095 / 0.019 m:
    /// `o = sqrt(nᵀ P0 n)` with the reference initial covariance `P0 = 9e-5 m²·I`, core = o,
    /// support = 2o \[TCS].
    pub dead_reckoning_core_m: f64,
    pub dead_reckoning_support_m: f64,
    /// Smallest ρ core width, metres (degenerate collinear scatter gives σ_ρ = 0). Default
    /// 0.001 m \[ENG]. The support is at least the core.
    pub min_rho_width_m: f64,
    /// Shortest segment accepted at creation, metres. Default 0.30 m \[TCS].
    pub min_length_m: f64,
}

impl Default for ExtractorConfig {
    fn default() -> Self {
        Self {
            break_distance_m: 0.5,
            min_points: 6,
            rho_max_m: 0.08,
            rho_max_per_m: 0.015,
            merge_adjacent: true,
            fit_core_quantile: 0.84,
            fit_support_quantile: 0.975,
            range_core_m: 0.01,
            range_support_m: 0.03,
            dead_reckoning_core_m: 0.0095,
            dead_reckoning_support_m: 0.019,
            min_rho_width_m: 0.001,
            min_length_m: 0.30,
        }
    }
}

impl ExtractorConfig {
    /// `ρ_max` at range `r`.
    #[inline]
    pub fn rho_max_at(&self, range_m: f64) -> f64 {
        self.rho_max_m.max(self.rho_max_per_m * range_m)
    }

    /// Checks every parameter; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError {
                    name,
                    reason: format!("must be finite and > 0, got {v}"),
                })
            }
        };
        let nonneg = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError {
                    name,
                    reason: format!("must be finite and ≥ 0, got {v}"),
                })
            }
        };
        pos("break_distance_m", self.break_distance_m)?;
        if self.min_points < 2 {
            return Err(ConfigError {
                name: "min_points",
                reason: format!(
                    "must be ≥ 2 (a line needs two points), got {}",
                    self.min_points
                ),
            });
        }
        pos("rho_max_m", self.rho_max_m)?;
        nonneg("rho_max_per_m", self.rho_max_per_m)?;
        for (name, q) in [
            ("fit_core_quantile", self.fit_core_quantile),
            ("fit_support_quantile", self.fit_support_quantile),
        ] {
            if !(q > 0.5 && q < 1.0) {
                return Err(ConfigError {
                    name,
                    reason: format!("must be in (0.5, 1), got {q}"),
                });
            }
        }
        nonneg("range_core_m", self.range_core_m)?;
        nonneg("range_support_m", self.range_support_m)?;
        nonneg("dead_reckoning_core_m", self.dead_reckoning_core_m)?;
        nonneg("dead_reckoning_support_m", self.dead_reckoning_support_m)?;
        pos("min_rho_width_m", self.min_rho_width_m)?;
        pos("min_length_m", self.min_length_m)?;
        Ok(())
    }
}

/// A bad configuration parameter (of [`ExtractorConfig`] or [`crate::lps::LpsConfig`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid perception parameter {name}: {reason}")]
pub struct ConfigError {
    pub name: &'static str,
    pub reason: String,
}

/// Why a scan produced no segment (see [`ExtractReport::empty_reason`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EmptyReason {
    #[error("the scan has no beam")]
    EmptyScan,
    #[error("the scan geometry is not finite (start angle {start_angle_rad}, increment {increment_rad})")]
    BadScanGeometry {
        start_angle_rad: f64,
        increment_rad: f64,
    },
    #[error("the laser mount pose is not finite")]
    BadMount,
    #[error("the extractor configuration is invalid")]
    BadConfig,
    #[error("none of the {n_beams} beams is usable (invalid, no return, max range, NaN or ∞)")]
    NoUsableBeams { n_beams: usize },
    #[error("only {n_points} usable points, fewer than N_min = {min_points}")]
    TooFewPoints { n_points: usize, min_points: usize },
    #[error("no IEPF group reached N_min = {min_points} points")]
    NoGroup { min_points: usize },
    #[error("every candidate was rejected ({n_short} shorter than the minimum length, {n_degenerate} degenerate fits)")]
    AllRejected { n_short: usize, n_degenerate: usize },
}

/// What one [`SegmentExtractor::extract`] call did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ExtractReport {
    pub n_beams: usize,
    pub n_points: usize,
    /// Pieces after breakpoints.
    pub n_pieces: usize,
    /// IEPF groups with at least N_min points.
    pub n_groups: usize,
    pub n_segments: usize,
    pub n_rejected_short: usize,
    pub n_rejected_degenerate: usize,
    /// `Some` when no segment was produced: why.
    pub empty_reason: Option<EmptyReason>,
}

/// An orthogonal line fit of a point set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    pub line: NormalLine,
    /// Extreme points along the line direction `(−sin φ, cos φ)`, projected on the line.
    pub start: Point2<f64>,
    pub end: Point2<f64>,
    pub n_points: usize,
    /// Smaller eigenvalue of the scatter matrix (n − 1 normalisation): residual variance normal
    /// to the line, m².
    pub lambda_min_m2: f64,
    /// Standard error of the line offset, `sqrt(λ_min / n)`, metres.
    pub sigma_rho_m: f64,
}

/// Orthogonal (total least squares) line fit in Hessian normal form.
///
/// `φ = ½·atan2(−2Sxy, Syy − Sxx)`, `ρ = x̄ cos φ + ȳ sin φ` (flipped to ρ ≥ 0, φ wrapped to
/// (−π, π]); no special cases for vertical or horizontal lines. Returns `None` for fewer than
/// two points, non-finite input, or a scatter with no direction (all points coincide, or an
/// isotropic cloud).
pub fn fit_line(points: &[Point2<f64>]) -> Option<LineFit> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let nf = n as f64;
    let (mut sx, mut sy) = (0.0, 0.0);
    for p in points {
        sx += p.x;
        sy += p.y;
    }
    let (mx, my) = (sx / nf, sy / nf);
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for p in points {
        let dx = p.x - mx;
        let dy = p.y - my;
        sxx += dx * dx;
        syy += dy * dy;
        sxy += dx * dy;
    }
    let k = 1.0 / (nf - 1.0);
    let (sxx, syy, sxy) = (sxx * k, syy * k, sxy * k);
    if !(sxx.is_finite() && syy.is_finite() && sxy.is_finite() && mx.is_finite() && my.is_finite())
    {
        return None;
    }
    let trace = sxx + syy;
    let disc = ((sxx - syy) * (sxx - syy) + 4.0 * sxy * sxy).sqrt();
    // No direction: coincident points (trace 0) or isotropic scatter (both eigenvalues equal).
    // The spread threshold is relative to the coordinates' magnitude: the mean of identical
    // values can differ from them by an ulp.
    if trace <= 1e-24 * (mx * mx + my * my).max(1.0) || disc <= 1e-12 * trace {
        return None;
    }
    let lambda_min = (0.5 * (trace - disc)).max(0.0);
    let phi = 0.5 * (-2.0 * sxy).atan2(syy - sxx);
    let line = NormalLine::new(mx * phi.cos() + my * phi.sin(), phi);
    let t = line.direction();
    let (mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut pmin, mut pmax) = (points[0], points[0]);
    for p in points {
        let v = p.x * t.x + p.y * t.y;
        if v < vmin {
            vmin = v;
            pmin = *p;
        }
        if v > vmax {
            vmax = v;
            pmax = *p;
        }
    }
    Some(LineFit {
        line,
        start: line.project(pmin),
        end: line.project(pmax),
        n_points: n,
        lambda_min_m2: lambda_min,
        sigma_rho_m: (lambda_min / nf).sqrt(),
    })
}

/// IEPF (split only) on `points[first..=last]` pieces. Appends the accepted groups to `out` as
/// inclusive index pairs `(first, last)` **in scan order**; `stack` is scratch space (cleared).
///
/// `ranges_m[i]` is the range of point `i` (for range-dependent ρ_max). The split point is
/// shared by both halves; groups with fewer than `cfg.min_points` points are dropped. With
/// `cfg.merge_adjacent`, adjacent groups are re-joined while their union passes the chord test,
/// so every returned group satisfies it.
pub fn iepf_split(
    points: &[Point2<f64>],
    ranges_m: &[f64],
    first: usize,
    last: usize,
    cfg: &ExtractorConfig,
    stack: &mut Vec<(usize, usize)>,
    out: &mut Vec<(usize, usize)>,
) {
    stack.clear();
    let n_min = cfg.min_points.max(2);
    if last >= points.len() || last < first {
        return;
    }
    let start = out.len();
    stack.push((first, last));
    // Right halves are pushed before left halves so that groups pop in scan order.
    while let Some((i, j)) = stack.pop() {
        if j + 1 - i < n_min {
            continue;
        }
        let (worst, k_worst) = worst_point(points, ranges_m, i, j, cfg);
        if worst > 1.0 {
            stack.push((k_worst, j));
            stack.push((i, k_worst));
        } else {
            out.push((i, j));
        }
    }
    if cfg.merge_adjacent {
        // Undo needless splits: on a flat stretch parallel to the chord the farthest point is
        // just the noisiest one. Adjacent groups (sharing the split point, or contiguous) are
        // joined, left to right, while the union still passes the IEPF chord test.
        let mut w = start;
        for r in (start + 1)..out.len() {
            let (ci, cj) = out[w];
            let (ni, nj) = out[r];
            if ni <= cj + 1 && worst_point(points, ranges_m, ci, nj, cfg).0 <= 1.0 {
                out[w] = (ci, nj);
            } else {
                w += 1;
                out[w] = (ni, nj);
            }
        }
        if out.len() > start {
            out.truncate(w + 1);
        }
    }
}

/// The interior point of `points[i..=j]` with the largest ratio `distance to chord / ρ_max(r)`,
/// as `(ratio, index)` (`(0, i)` when there is no interior point).
fn worst_point(
    points: &[Point2<f64>],
    ranges_m: &[f64],
    i: usize,
    j: usize,
    cfg: &ExtractorConfig,
) -> (f64, usize) {
    let a = points[i];
    let b = points[j];
    let dir = b - a;
    let len = dir.norm();
    let mut worst = 0.0;
    let mut k_worst = i;
    for (k, p) in points.iter().enumerate().take(j).skip(i + 1) {
        // Distance to the infinite line through the chord endpoints (or to `a` when they
        // coincide).
        let dist = if len > 1e-12 {
            ((p.x - a.x) * dir.y - (p.y - a.y) * dir.x).abs() / len
        } else {
            (p - a).norm()
        };
        let r = ranges_m.get(k).copied().unwrap_or(0.0);
        let ratio = dist / cfg.rho_max_at(r);
        if ratio > worst {
            worst = ratio;
            k_worst = k;
        }
    }
    (worst, k_worst)
}

/// Quantile `t(p, df)` of Student's t distribution (`df > 0`, may be `f64::INFINITY` for the
/// normal limit). Computed by safeguarded Newton iteration on the exact CDF (regularized
/// incomplete beta by continued fraction); accurate to ~1e-10. Returns NaN for `p ∉ (0, 1)` or
/// `df ≤ 0`.
pub fn student_t_quantile(p: f64, df: f64) -> f64 {
    stats::t_quantile(p, df)
}

/// Special functions for the t quantile (own implementation: Lanczos log-gamma, Lentz continued
/// fraction for the incomplete beta, series/continued fraction for the incomplete gamma).
pub(crate) mod stats {
    use std::f64::consts::PI;

    /// ln Γ(x) for x > 0 (Lanczos, g = 7, 9 terms; ~1e-15 relative).
    pub fn ln_gamma(x: f64) -> f64 {
        const G: f64 = 7.0;
        const C: [f64; 9] = [
            0.999_999_999_999_809_9,
            676.520_368_121_885_1,
            -1_259.139_216_722_402_8,
            771.323_428_777_653_1,
            -176.615_029_162_140_6,
            12.507_343_278_686_905,
            -0.138_571_095_265_720_12,
            9.984_369_578_019_572e-6,
            1.505_632_735_149_311_6e-7,
        ];
        if x < 0.5 {
            // Reflection.
            return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
        }
        let x = x - 1.0;
        let mut a = C[0];
        let t = x + G + 0.5;
        for (i, c) in C.iter().enumerate().skip(1) {
            a += c / (x + i as f64);
        }
        0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
    }

    /// Continued fraction for the incomplete beta (modified Lentz).
    fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
        const TINY: f64 = 1e-300;
        let qab = a + b;
        let qap = a + 1.0;
        let qam = a - 1.0;
        let mut c = 1.0;
        let mut d = 1.0 - qab * x / qap;
        if d.abs() < TINY {
            d = TINY;
        }
        d = 1.0 / d;
        let mut h = d;
        for m in 1..=20_000 {
            let m = m as f64;
            let m2 = 2.0 * m;
            let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
            d = 1.0 + aa * d;
            if d.abs() < TINY {
                d = TINY;
            }
            c = 1.0 + aa / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            h *= d * c;
            let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
            d = 1.0 + aa * d;
            if d.abs() < TINY {
                d = TINY;
            }
            c = 1.0 + aa / c;
            if c.abs() < TINY {
                c = TINY;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        h
    }

    /// Regularized incomplete beta `I_x(a, b)`.
    pub fn inc_beta(a: f64, b: f64, x: f64) -> f64 {
        if x <= 0.0 {
            return 0.0;
        }
        if x >= 1.0 {
            return 1.0;
        }
        let ln_front =
            ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
        let front = ln_front.exp();
        if x < (a + 1.0) / (a + b + 2.0) {
            front * beta_cf(a, b, x) / a
        } else {
            1.0 - front * beta_cf(b, a, 1.0 - x) / b
        }
    }

    /// Upper tail `P(T > t)` of Student's t for `t ≥ 0`: `½ I_{ν/(ν+t²)}(ν/2, ½)`.
    fn t_upper_tail(t: f64, df: f64) -> f64 {
        let t2 = t * t;
        // Use the complementary argument when x is close to 1 to keep precision.
        let x = df / (df + t2);
        if x > 0.5 {
            0.5 * (1.0 - inc_beta(0.5, 0.5 * df, t2 / (df + t2)))
        } else {
            0.5 * inc_beta(0.5 * df, 0.5, x)
        }
    }

    fn t_pdf(t: f64, df: f64) -> f64 {
        let ln_c = ln_gamma(0.5 * (df + 1.0)) - ln_gamma(0.5 * df) - 0.5 * (df * PI).ln();
        (ln_c - 0.5 * (df + 1.0) * (1.0 + t * t / df).ln()).exp()
    }

    /// Regularized upper incomplete gamma `Q(a, x)`.
    fn inc_gamma_upper(a: f64, x: f64) -> f64 {
        if x <= 0.0 {
            return 1.0;
        }
        let ln_front = a * x.ln() - x - ln_gamma(a);
        if x < a + 1.0 {
            // Series for P.
            let mut ap = a;
            let mut sum = 1.0 / a;
            let mut del = sum;
            for _ in 0..10_000 {
                ap += 1.0;
                del *= x / ap;
                sum += del;
                if del.abs() < sum.abs() * 1e-16 {
                    break;
                }
            }
            1.0 - sum * ln_front.exp()
        } else {
            // Continued fraction for Q (modified Lentz).
            const TINY: f64 = 1e-300;
            let mut b = x + 1.0 - a;
            let mut c = 1.0 / TINY;
            let mut d = 1.0 / b;
            let mut h = d;
            for i in 1..10_000 {
                let an = -(i as f64) * (i as f64 - a);
                b += 2.0;
                d = an * d + b;
                if d.abs() < TINY {
                    d = TINY;
                }
                c = b + an / c;
                if c.abs() < TINY {
                    c = TINY;
                }
                d = 1.0 / d;
                let del = d * c;
                h *= del;
                if (del - 1.0).abs() < 1e-16 {
                    break;
                }
            }
            ln_front.exp() * h
        }
    }

    /// Upper tail of the standard normal, `P(Z > z)` for `z ≥ 0`: `½ Q(½, z²/2)`.
    fn normal_upper_tail(z: f64) -> f64 {
        0.5 * inc_gamma_upper(0.5, 0.5 * z * z)
    }

    fn normal_pdf(z: f64) -> f64 {
        (-0.5 * z * z).exp() / (2.0 * PI).sqrt()
    }

    /// Solves `tail(x) = q` for `x ≥ 0` (tail decreasing, pdf its negative derivative).
    fn solve_tail(q: f64, tail: impl Fn(f64) -> f64, pdf: impl Fn(f64) -> f64) -> f64 {
        // Bracket [lo, hi] with tail(lo) ≥ q ≥ tail(hi).
        let mut lo = 0.0;
        let mut hi = 1.0;
        let mut guard = 0;
        while tail(hi) > q && guard < 200 {
            lo = hi;
            hi *= 2.0;
            guard += 1;
        }
        let mut x = 0.5 * (lo + hi);
        for _ in 0..200 {
            let f = tail(x) - q;
            if f > 0.0 {
                lo = x;
            } else {
                hi = x;
            }
            let deriv = pdf(x);
            let mut next = if deriv > 0.0 { x + f / deriv } else { f64::NAN };
            if !(next > lo && next < hi) {
                next = 0.5 * (lo + hi);
            }
            if (next - x).abs() <= 1e-13 * x.abs().max(1.0) || hi - lo <= 1e-14 * hi.max(1.0) {
                return next;
            }
            x = next;
        }
        x
    }

    pub fn t_quantile(p: f64, df: f64) -> f64 {
        if !(p > 0.0 && p < 1.0) || df.is_nan() || df <= 0.0 {
            return f64::NAN;
        }
        if p == 0.5 {
            return 0.0;
        }
        let (q, sign) = if p > 0.5 { (1.0 - p, 1.0) } else { (p, -1.0) };
        let x = if df.is_infinite() || df > 1e7 {
            solve_tail(q, normal_upper_tail, normal_pdf)
        } else if df == 1.0 {
            (PI * (0.5 - q)).tan()
        } else {
            solve_tail(q, |t| t_upper_tail(t, df), |t| t_pdf(t, df))
        };
        sign * x
    }
}

/// Number of degrees of freedom whose quantiles are cached (covers any scan of up to 1024 beams;
/// larger groups are computed on the fly).
const QUANTILE_CACHE_DF: usize = 1024;

/// Turns scans into fuzzy segments, reusing its internal buffers (no allocation per scan once
/// the buffers have grown to the scan size).
#[derive(Debug, Clone)]
pub struct SegmentExtractor {
    config: ExtractorConfig,
    config_ok: bool,
    points: Vec<Point2<f64>>,
    ranges: Vec<f64>,
    stack: Vec<(usize, usize)>,
    groups: Vec<(usize, usize)>,
    /// Lazily filled Student-t quantiles by d.o.f. (NaN = not yet computed): (core, support).
    t_cache: Vec<(f64, f64)>,
    /// Cached beam direction table for the last scan geometry: (start, increment, n) → cos/sin.
    trig_key: (f64, f64, usize),
    trig: Vec<(f64, f64)>,
}

impl SegmentExtractor {
    /// An extractor; with an invalid configuration every scan yields
    /// [`EmptyReason::BadConfig`] (use [`SegmentExtractor::try_new`] to be told why up front).
    pub fn new(config: ExtractorConfig) -> Self {
        Self {
            config,
            config_ok: config.validate().is_ok(),
            points: Vec::with_capacity(1024),
            ranges: Vec::with_capacity(1024),
            stack: Vec::with_capacity(64),
            groups: Vec::with_capacity(128),
            t_cache: vec![(f64::NAN, f64::NAN); QUANTILE_CACHE_DF + 1],
            trig_key: (f64::NAN, f64::NAN, 0),
            trig: Vec::with_capacity(1024),
        }
    }

    /// An extractor, or the first invalid parameter of `config`.
    pub fn try_new(config: ExtractorConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self::new(config))
    }

    pub fn config(&self) -> &ExtractorConfig {
        &self.config
    }

    /// Allocated room of the internal buffers, in elements. Once the first scans have sized
    /// them it stays constant: extraction allocates nothing per scan.
    pub fn buffer_capacity(&self) -> usize {
        self.points.capacity()
            + self.ranges.capacity()
            + self.stack.capacity()
            + self.groups.capacity()
            + self.trig.capacity()
            + self.t_cache.capacity()
    }

    /// The usable points of the last extracted scan (robot frame, scan order).
    pub fn last_points(&self) -> &[Point2<f64>] {
        &self.points
    }

    /// The IEPF groups of the last extracted scan, inclusive index pairs into
    /// [`SegmentExtractor::last_points`].
    pub fn last_groups(&self) -> &[(usize, usize)] {
        &self.groups
    }

    /// Student-t quantiles (core, support) for `df` degrees of freedom, cached.
    fn t_quantiles(&mut self, df: usize) -> (f64, f64) {
        let c = &self.config;
        if df < self.t_cache.len() {
            let e = self.t_cache[df];
            if e.0.is_nan() {
                let v = (
                    student_t_quantile(c.fit_core_quantile, df as f64),
                    student_t_quantile(c.fit_support_quantile, df as f64),
                );
                self.t_cache[df] = v;
                return v;
            }
            return e;
        }
        (
            student_t_quantile(c.fit_core_quantile, df as f64),
            student_t_quantile(c.fit_support_quantile, df as f64),
        )
    }

    /// Extracts the fuzzy segments of one scan into `out` (cleared first), in the robot frame.
    /// Segments come out in scan order with `n_observations = 1`, `scans_since_seen = 0`.
    pub fn extract(
        &mut self,
        scan: &Scan,
        mount: &LaserMount,
        out: &mut Vec<FuzzySegment>,
    ) -> ExtractReport {
        out.clear();
        self.points.clear();
        self.ranges.clear();
        self.groups.clear();
        let mut report = ExtractReport {
            n_beams: scan.len(),
            ..Default::default()
        };
        let empty = |mut r: ExtractReport, why: EmptyReason| {
            r.empty_reason = Some(why);
            r
        };
        if !self.config_ok {
            return empty(report, EmptyReason::BadConfig);
        }
        if scan.is_empty() {
            return empty(report, EmptyReason::EmptyScan);
        }
        if !(scan.start_angle_rad.is_finite() && scan.increment_rad.is_finite()) {
            return empty(
                report,
                EmptyReason::BadScanGeometry {
                    start_angle_rad: scan.start_angle_rad,
                    increment_rad: scan.increment_rad,
                },
            );
        }
        if !mount.is_finite() {
            return empty(report, EmptyReason::BadMount);
        }
        self.scan_to_points(scan, mount);
        report.n_points = self.points.len();
        if self.points.is_empty() {
            return empty(
                report,
                EmptyReason::NoUsableBeams {
                    n_beams: scan.len(),
                },
            );
        }
        if self.points.len() < self.config.min_points {
            return empty(
                report,
                EmptyReason::TooFewPoints {
                    n_points: self.points.len(),
                    min_points: self.config.min_points,
                },
            );
        }
        // Breakpoints, then IEPF on each piece.
        let n = self.points.len();
        let mut piece_start = 0;
        let bd2 = self.config.break_distance_m * self.config.break_distance_m;
        for i in 1..=n {
            let cut = i == n || (self.points[i] - self.points[i - 1]).norm_squared() > bd2;
            if cut {
                report.n_pieces += 1;
                iepf_split(
                    &self.points,
                    &self.ranges,
                    piece_start,
                    i - 1,
                    &self.config,
                    &mut self.stack,
                    &mut self.groups,
                );
                piece_start = i;
            }
        }
        report.n_groups = self.groups.len();
        if self.groups.is_empty() {
            return empty(
                report,
                EmptyReason::NoGroup {
                    min_points: self.config.min_points,
                },
            );
        }
        for gi in 0..self.groups.len() {
            let (i, j) = self.groups[gi];
            let Some(fit) = fit_line(&self.points[i..=j]) else {
                report.n_rejected_degenerate += 1;
                continue;
            };
            let (tc, ts) = self.t_quantiles(fit.n_points - 1);
            match fuzzy_segment_from_fit(&fit, tc, ts, &self.config) {
                Some(seg) => out.push(seg),
                None => report.n_rejected_short += 1,
            }
        }
        report.n_segments = out.len();
        if out.is_empty() {
            return empty(
                report,
                EmptyReason::AllRejected {
                    n_short: report.n_rejected_short,
                    n_degenerate: report.n_rejected_degenerate,
                },
            );
        }
        report
    }

    /// Usable beams → robot-frame points and their laser ranges, with a cached trig table.
    fn scan_to_points(&mut self, scan: &Scan, mount: &LaserMount) {
        let key = (scan.start_angle_rad, scan.increment_rad, scan.len());
        if self.trig_key != key {
            self.trig.clear();
            for i in 0..scan.len() {
                let a = scan.start_angle_rad + i as f64 * scan.increment_rad;
                let (s, c) = a.sin_cos();
                self.trig.push((c, s));
            }
            self.trig_key = key;
        }
        let (ms, mc) = mount.heading_rad.sin_cos();
        for i in 0..scan.len() {
            if !scan.is_usable(i) {
                continue;
            }
            let r = scan.ranges_m[i] as f64;
            let (c, s) = self.trig[i];
            let (lx, ly) = (r * c, r * s);
            self.points.push(Point2::new(
                mount.x_m + mc * lx - ms * ly,
                mount.y_m + ms * lx + mc * ly,
            ));
            self.ranges.push(r);
        }
    }
}

/// Builds the fuzzy segment of a fit (steps 4–5 of the module docs), given the Student-t
/// quantiles for `n − 1` d.o.f.; `None` when shorter than `cfg.min_length_m` or not finite.
pub fn fuzzy_segment_from_fit(
    fit: &LineFit,
    t_core: f64,
    t_support: f64,
    cfg: &ExtractorConfig,
) -> Option<FuzzySegment> {
    let len = (fit.end - fit.start).norm();
    if len.is_nan() || len < cfg.min_length_m {
        return None;
    }
    // Fit factor ⊕ laser range factor ⊕ dead-reckoning bound: full widths add.
    let fit_tr = Trapezoid::symmetric(
        fit.line.rho_m,
        2.0 * t_core * fit.sigma_rho_m,
        2.0 * t_support * fit.sigma_rho_m,
    );
    let range_tr = Trapezoid::symmetric(0.0, cfg.range_core_m, cfg.range_support_m);
    let dr_tr = Trapezoid::symmetric(0.0, cfg.dead_reckoning_core_m, cfg.dead_reckoning_support_m);
    let rho_tr = fit_tr + range_tr + dr_tr;
    let core = rho_tr.core_width().max(cfg.min_rho_width_m);
    let support = rho_tr.support_width().max(core);
    let seg = FuzzySegment {
        rho_m: fit.line.rho_m,
        phi_rad: fit.line.phi_rad,
        rho_core_m: core,
        rho_support_m: support,
        phi_core_rad: phi_width(core, len),
        phi_support_rad: phi_width(support, len),
        start: fit.start,
        end: fit.end,
        n_points: u32::try_from(fit.n_points).unwrap_or(u32::MAX),
        n_observations: 1,
        scans_since_seen: 0,
    };
    seg.is_finite().then_some(seg)
}

/// φ width from a ρ width and the segment length, `atan(2·v/len)`: the ρ width `v` over the
/// segment's half length.
#[inline]
pub fn phi_width(rho_width_m: f64, length_m: f64) -> f64 {
    if length_m > 0.0 {
        (2.0 * rho_width_m / length_m).atan()
    } else {
        PI
    }
}

/// Re-expresses `(ρ, φ)` with ρ ≥ 0 and φ wrapped (helper for callers building segments).
#[inline]
pub fn normalise_line(rho_m: f64, phi_rad: f64) -> (f64, f64) {
    if rho_m < 0.0 {
        (-rho_m, wrap_angle(phi_rad + PI))
    } else {
        (rho_m, wrap_angle(phi_rad))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn student_t_quantiles_match_table() {
        // Reference values (standard tables, 4+ significant digits).
        let table = [
            (0.975, 1.0, 12.7062),
            (0.975, 2.0, 4.3027),
            (0.975, 5.0, 2.5706),
            (0.975, 10.0, 2.2281),
            (0.975, 30.0, 2.0423),
            (0.975, 100.0, 1.9840),
            (0.95, 10.0, 1.8125),
            (0.84, 10.0, 1.0464),
            (0.84, 1.0, 1.8190),
            (0.995, 3.0, 5.8409),
        ];
        for (p, df, want) in table {
            let got = student_t_quantile(p, df);
            assert!(
                (got - want).abs() < 6e-4,
                "t({p}, {df}) = {got}, want {want}"
            );
        }
        // Normal limit: t(0.84, ∞) = z(0.84) = 0.994458, t(0.975, ∞) = 1.959964.
        assert!((student_t_quantile(0.84, f64::INFINITY) - 0.994458).abs() < 1e-5);
        assert!((student_t_quantile(0.975, f64::INFINITY) - 1.959964).abs() < 1e-5);
        // Large df approaches the normal limit from above.
        let big = student_t_quantile(0.975, 1e6);
        assert!(big > 1.959964 && big < 1.96);
        // Symmetry and bad input.
        assert!((student_t_quantile(0.025, 10.0) + 2.2281).abs() < 6e-4);
        assert_eq!(student_t_quantile(0.5, 7.0), 0.0);
        assert!(student_t_quantile(1.0, 7.0).is_nan());
        assert!(student_t_quantile(0.9, 0.0).is_nan());
        assert!(student_t_quantile(f64::NAN, 3.0).is_nan());
    }

    #[test]
    fn t_cdf_round_trips_through_quantile() {
        for df in [1.5, 3.0, 7.0, 25.0, 300.0] {
            for p in [0.6, 0.84, 0.9, 0.975, 0.999] {
                let t = student_t_quantile(p, df);
                let x = df / (df + t * t);
                let cdf = 1.0 - 0.5 * stats::inc_beta(0.5 * df, 0.5, x);
                assert!((cdf - p).abs() < 1e-10, "df {df} p {p}: cdf {cdf}");
            }
        }
    }
}
