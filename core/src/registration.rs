//! Scan-to-LPS registration: the odometry increment corrected by the scan's own segments
//! \[ENG, a deviation from the paper, docs/decisions.md "Odometry corrected by the scan"].
//!
//! The paper moves the local perceptual state by dead reckoning alone. On real robots that
//! increment is the largest error source between two scans: a skid-steer's rotation is off by
//! several degrees per increment, and a log's odometry may even report reversing as forward
//! motion. The carried segments, moved into the new frame by that increment, and the scan's
//! fresh segments describe the same walls; their disagreement *is* the odometry error.
//!
//! A line `(φ, ρ)` of the predicted frame P, seen from the true frame T = P ∘ δ,
//! `δ = (e, eθ)`, is `(φ − eθ, ρ − n(φ)·e)`. So every pair (carried c, fresh f) of one wall
//! says `eθ = φ_c − φ_f` and `n(φ_c)·e = ρ_c − ρ_f`: rotation and translation separate.
//! Two hypotheses are weighed:
//! - **Refined odometry.** Each fresh segment takes its nearest pair within 3σ of the odometry
//!   (pair σ from the segments' core widths, prior σ from the grid's motion model), and the
//!   pairs are fused with the prior by inverse variances: the rotation first, then the
//!   translation from the pairs that agree with it. A direction no wall constrains (a
//!   corridor's axis) keeps the odometry's value.
//! - **The scan's own rotation.** The length-weighted mode of all pairs' angle differences
//!   (parallel walls all agree on it, so a wrong choice between two parallel walls does not
//!   matter), with the translation refined as above.
//!
//! The second replaces the first only when it explains at least [`OVERRULE_MARGIN`] more
//! fresh segments (a slip beyond the odometry's noise). The translation is never overruled:
//! parallel structure pairs a wall with its neighbour a few centimetres off. The correction
//! `δ` is returned; the caller composes it into the increment (`d ∘ δ`) for the LPS and the
//! grid. A scan with fewer than `min_pairs` explained segments gets no correction: the odometry
//! stands. Sans-IO and allocation-free per scan: the buffers are sized at construction.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use crate::geometry::{wrap_angle, Vector2};
use crate::grid::GridConfig;
use crate::odometry::Displacement;
use crate::segment::{ConfigError, FuzzySegment};

/// Parameters of the registration. Metres and radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationConfig {
    /// Off = the paper's dead reckoning alone.
    pub enabled: bool,
    /// Largest orientation difference of a candidate pair (the odometry's rotation error per
    /// scan it can correct). Default 12°.
    pub max_angle_rad: f64,
    /// Largest ρ difference of a candidate pair (the translation error per scan it can
    /// correct). Default 0.40 m.
    pub max_offset_m: f64,
    /// Pairs whose angle difference is within this of the rotation's mode agree with it.
    /// Default 1.5° (the φ precision of a metre of wall).
    pub inlier_angle_rad: f64,
    /// Pairs whose ρ residual is within this of the translation agree with it. Default 0.06 m.
    pub inlier_offset_m: f64,
    /// Both segments of a pair are at least this long. Default 0.6 m.
    pub min_length_m: f64,
    /// A correction needs this many fresh segments it explains (rotation and offset within the
    /// inlier tolerances). Default 2.
    pub min_pairs: usize,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            max_angle_rad: 12f64.to_radians(),
            max_offset_m: 0.40,
            inlier_angle_rad: 1.5f64.to_radians(),
            inlier_offset_m: 0.06,
            min_length_m: 0.6,
            min_pairs: 2,
        }
    }
}

impl RegistrationConfig {
    /// Checks every parameter; the error names the first bad one (angles by their radian
    /// field name).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |name: &'static str, reason: String| Err(ConfigError { name, reason });
        let angles = [
            ("max_angle_rad", self.max_angle_rad),
            ("inlier_angle_rad", self.inlier_angle_rad),
        ];
        for (name, v) in angles {
            if !(v.is_finite() && v > 0.0 && v <= FRAC_PI_4) {
                return bad(
                    name,
                    format!("must be in (0°, 45°], got {}°", v.to_degrees()),
                );
            }
        }
        let lengths = [
            ("max_offset_m", self.max_offset_m),
            ("inlier_offset_m", self.inlier_offset_m),
            ("min_length_m", self.min_length_m),
        ];
        for (name, v) in lengths {
            if !(v.is_finite() && v > 0.0 && v <= 5.0) {
                return bad(name, format!("must be in (0, 5] m, got {v}"));
            }
        }
        if self.min_pairs == 0 {
            return bad("min_pairs", "must be ≥ 1".into());
        }
        Ok(())
    }
}

/// One candidate pair: a fresh segment and a carried one that may be the same wall.
#[derive(Debug, Clone, Copy)]
struct Pair {
    fresh: u16,
    /// `φ_c − φ_f`, radians.
    dphi_rad: f64,
    /// Normal of the carried line.
    normal: Vector2<f64>,
    /// `ρ_c − ρ_f`, metres.
    offset_m: f64,
    /// Overlap of the two along the line, metres: the pair's weight in the free estimate.
    weight_m: f64,
    /// The pair's 1σ in φ and ρ (half the two segments' core widths, combined).
    sigma_phi_rad: f64,
    sigma_rho_m: f64,
}

/// The odometry's own uncertainty over one increment, 1σ (from the grid's motion model: see
/// [`crate::grid::GridConfig`]'s blur and heading growth, whose reach is about 2σ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryPrior {
    pub sigma_translation_m: f64,
    pub sigma_rotation_rad: f64,
}

/// The smallest prior σ, a numerical floor only: the prior is the grid's own motion model for
/// this increment, so a standing robot's zero increment stands. A floor above the model
/// (5 mm and 0.25° were measured) let every scan of a fast scanner move odometry that was
/// better than the floor, and cost the simulated office and basement accuracy
/// (docs/decisions.md "Odometry corrected by the scan").
const MIN_SIGMA_TRANSLATION_M: f64 = 1e-6;
const MIN_SIGMA_ROTATION_RAD: f64 = 1e-6;

impl OdometryPrior {
    /// Half the grid's blur reach and heading core growth (`grid`'s motion model) for the
    /// increment `d`.
    pub fn from_motion(d: &Displacement, grid: &GridConfig) -> Self {
        let (t, r) = (d.translation_m(), wrap_angle(d.dtheta_rad).abs());
        Self {
            sigma_translation_m: (0.5
                * (grid.predict.blur_per_m * t + grid.predict.blur_per_rad * r))
                .max(MIN_SIGMA_TRANSLATION_M),
            sigma_rotation_rad: (0.5
                * (grid.predict.heading_growth_per_rad * r
                    + grid.predict.heading_growth_per_m * t))
                .max(MIN_SIGMA_ROTATION_RAD),
        }
    }
}

/// Which hypothesis the registration kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Verdict {
    /// Too few pairs: the odometry stands.
    #[default]
    NoEvidence,
    /// The odometry held; the scan refined it (fusion with the prior).
    Refined,
    /// The scan's own rotation explained at least [`OVERRULE_MARGIN`] more fresh segments than
    /// the refined odometry did: the odometry's rotation was wrong beyond its noise (a skid,
    /// a wheel slip in a turn) and the scan's rotation replaced it (the translation is still
    /// the refined one).
    Overruled,
}

/// Fresh segments the scan's own estimate must explain beyond the refined odometry's to
/// overrule it.
pub const OVERRULE_MARGIN: u32 = 2;

/// What one registration found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Registration {
    /// The correction `δ` (in the predicted frame), when one was accepted.
    pub correction: Option<Displacement>,
    pub verdict: Verdict,
    /// Candidate pairs; fresh segments explained by the refined odometry and by the scan's
    /// own estimate.
    pub n_pairs: u32,
    pub n_explained_refined: u32,
    pub n_explained_free: u32,
}

/// The registration's buffers, sized once.
#[derive(Debug, Clone)]
pub struct Registrar {
    config: RegistrationConfig,
    pairs: Vec<Pair>,
    /// Per fresh segment: the index of its chosen pair this round.
    chosen: Vec<Option<usize>>,
}

impl Registrar {
    /// Room for `max_pairs` candidate pairs and `max_fresh` fresh segments.
    pub fn new(config: RegistrationConfig, max_fresh: usize, max_pairs: usize) -> Self {
        Self {
            config,
            pairs: Vec::with_capacity(max_pairs),
            // Pairs name their fresh segment by a u16.
            chosen: Vec::with_capacity(max_fresh.min(usize::from(u16::MAX) + 1)),
        }
    }

    /// Allocated room (pairs + per-fresh slots); fixed at construction.
    pub fn buffer_capacity(&self) -> usize {
        self.pairs.capacity() + self.chosen.capacity()
    }

    /// The correction that brings the `carried` segments (already moved by the odometry) onto
    /// the `fresh` ones of this scan, both in the robot frame. Two hypotheses are weighed:
    /// the odometry refined by the scan (each pair fused with the `prior`), and the scan's
    /// own estimate; the second wins only by explaining clearly more fresh segments.
    pub fn register(
        &mut self,
        carried: &[FuzzySegment],
        fresh: &[FuzzySegment],
        prior: &OdometryPrior,
    ) -> Registration {
        let mut out = Registration::default();
        if !self.config.enabled {
            return out;
        }
        self.collect_pairs(carried, fresh);
        out.n_pairs = self.pairs.len() as u32;
        let n_fresh = fresh.len().min(self.chosen.capacity());
        let refined = self
            .refined_rotation(prior, n_fresh)
            .map(|r| self.translation(r, prior, n_fresh));
        let free = self
            .rotation_mode()
            .map(|r| self.translation(r, prior, n_fresh));
        out.n_explained_refined = refined.map_or(0, |d| self.explained(&d, n_fresh));
        out.n_explained_free = free.map_or(0, |d| self.explained(&d, n_fresh));
        let min = self.config.min_pairs as u32;
        (out.correction, out.verdict) = match (refined, free) {
            (_, Some(f))
                if out.n_explained_free >= min
                    && out.n_explained_free >= out.n_explained_refined + OVERRULE_MARGIN =>
            {
                (Some(f), Verdict::Overruled)
            }
            (Some(r), _) if out.n_explained_refined >= min => (Some(r), Verdict::Refined),
            _ => (None, Verdict::NoEvidence),
        };
        out
    }

    fn collect_pairs(&mut self, carried: &[FuzzySegment], fresh: &[FuzzySegment]) {
        let c = self.config;
        self.pairs.clear();
        let usable = |s: &FuzzySegment| s.length_m() >= c.min_length_m && s.is_finite();
        for (i, f) in fresh.iter().enumerate().take(self.chosen.capacity()) {
            if !usable(f) {
                continue;
            }
            for k in carried.iter().filter(|k| usable(k)) {
                let mut dphi_rad = wrap_angle(k.phi_rad - f.phi_rad);
                let mut offset_m = k.rho_m - f.rho_m;
                if dphi_rad.abs() > FRAC_PI_2 {
                    // The same line with its normal flipped, `(φ + π, −ρ)`: a line that passed
                    // over the robot between the two frames (ρ ≥ 0 flips φ by π).
                    dphi_rad = wrap_angle(dphi_rad - PI);
                    offset_m = k.rho_m + f.rho_m;
                }
                if dphi_rad.abs() > c.max_angle_rad || offset_m.abs() > c.max_offset_m {
                    continue;
                }
                let weight_m = overlap_m(k, f, c.max_offset_m);
                if weight_m <= 0.0 {
                    continue;
                }
                if self.pairs.len() == self.pairs.capacity() {
                    return; // full: the pairs found so far decide
                }
                let (s, co) = k.phi_rad.sin_cos();
                self.pairs.push(Pair {
                    fresh: i as u16,
                    dphi_rad,
                    normal: Vector2::new(co, s),
                    offset_m,
                    weight_m,
                    // Floored: a segment of zero width must not take an infinite weight.
                    sigma_phi_rad: (0.5 * k.phi_core_rad.hypot(f.phi_core_rad)).max(1e-4),
                    sigma_rho_m: (0.5 * k.rho_core_m.hypot(f.rho_core_m)).max(1e-4),
                });
            }
        }
    }

    /// The odometry's rotation refined: each fresh segment's nearest pair within 3σ of the
    /// odometry (pair and prior σ combined), fused with the prior by inverse variances. A
    /// plain weighted mean: a door leaf inside the gate pulls it (seeding it with the gated
    /// pairs' mode instead was measured and lost on the real logs, docs/decisions.md).
    fn refined_rotation(&mut self, prior: &OdometryPrior, n_fresh: usize) -> Option<f64> {
        let sp = prior.sigma_rotation_rad;
        self.choose(n_fresh, |p| {
            let r = p.dphi_rad.abs();
            (r <= 3.0 * p.sigma_phi_rad.hypot(sp)).then_some(r)
        });
        let (mut num, mut den) = (0.0, 1.0 / (sp * sp));
        let mut any = false;
        for p in self.chosen.iter().flatten().map(|&i| &self.pairs[i]) {
            let w = 1.0 / (p.sigma_phi_rad * p.sigma_phi_rad);
            num += w * p.dphi_rad;
            den += w;
            any = true;
        }
        any.then(|| num / den)
    }

    /// The translation for the rotation `dtheta_rad`, refined from the odometry's: each fresh
    /// segment's nearest pair that agrees with the rotation and lies within 3σ of the
    /// odometry, fused with the prior by inverse variances. The translation is not overruled
    /// like the rotation: parallel structure (door frames, shelves) pairs a wall with its
    /// neighbour a few centimetres off, and the rotation is what odometry gets badly wrong.
    fn translation(
        &mut self,
        dtheta_rad: f64,
        prior: &OdometryPrior,
        n_fresh: usize,
    ) -> Displacement {
        let st = prior.sigma_translation_m;
        let tol = self.config.inlier_angle_rad;
        self.choose(n_fresh, |p| {
            let r = p.offset_m.abs();
            let ok = wrap_angle(p.dphi_rad - dtheta_rad).abs() <= tol
                && r <= 3.0 * p.sigma_rho_m.hypot(st);
            ok.then_some(r)
        });
        let e = self.solve(1.0 / (st * st));
        Displacement {
            dx_m: e.x,
            dy_m: e.y,
            dtheta_rad,
        }
    }

    /// Per fresh segment, the pair with the least cost among those `cost` admits.
    fn choose(&mut self, n_fresh: usize, cost: impl Fn(&Pair) -> Option<f64>) {
        self.chosen.clear();
        self.chosen.resize(n_fresh, None);
        for (i, p) in self.pairs.iter().enumerate() {
            let Some(c) = cost(p) else { continue };
            let slot = &mut self.chosen[p.fresh as usize];
            let better = match *slot {
                None => true,
                Some(j) => cost(&self.pairs[j]).is_some_and(|cj| c < cj),
            };
            if better {
                *slot = Some(i);
            }
        }
    }

    /// Least squares of `n·e = offset` over the chosen pairs, each weighted by its `1/σ_ρ²`,
    /// with `prior_per_m2` (the prior's `1/σ²`) toward zero in every direction.
    fn solve(&self, prior_per_m2: f64) -> Vector2<f64> {
        let (mut a, mut b) = ([prior_per_m2, 0.0, prior_per_m2], Vector2::zeros());
        for p in self.chosen.iter().flatten().map(|&i| &self.pairs[i]) {
            let (n, w) = (p.normal, 1.0 / (p.sigma_rho_m * p.sigma_rho_m));
            a[0] += w * n.x * n.x;
            a[1] += w * n.x * n.y;
            a[2] += w * n.y * n.y;
            b += n * (w * p.offset_m);
        }
        let det = a[0] * a[2] - a[1] * a[1];
        if det <= 0.0 {
            return Vector2::zeros();
        }
        Vector2::new(
            (a[2] * b.x - a[1] * b.y) / det,
            (a[0] * b.y - a[1] * b.x) / det,
        )
    }

    /// Fresh segments that some pair explains under the correction `d` (within the inlier
    /// tolerances).
    fn explained(&mut self, d: &Displacement, n_fresh: usize) -> u32 {
        let (ta, to) = (self.config.inlier_angle_rad, self.config.inlier_offset_m);
        let e = Vector2::new(d.dx_m, d.dy_m);
        self.choose(n_fresh, |p| {
            let ok = wrap_angle(p.dphi_rad - d.dtheta_rad).abs() <= ta
                && (p.offset_m - p.normal.dot(&e)).abs() <= to;
            ok.then_some(0.0)
        });
        self.chosen.iter().filter(|c| c.is_some()).count() as u32
    }

    /// The length-weighted mode of the pairs' angle differences (triangular kernel of half
    /// width `inlier_angle_rad`), refined to the weighted mean of the pairs near it.
    fn rotation_mode(&self) -> Option<f64> {
        let tol = self.config.inlier_angle_rad;
        let support = |a: f64| -> f64 {
            self.pairs
                .iter()
                .map(|q| q.weight_m * (1.0 - wrap_angle(q.dphi_rad - a).abs() / tol).max(0.0))
                .sum()
        };
        let best = self
            .pairs
            .iter()
            .map(|p| (p.dphi_rad, support(p.dphi_rad)))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.total_cmp(&a.0)))?;
        let (mut sum, mut w) = (0.0, 0.0);
        for q in &self.pairs {
            let r = wrap_angle(q.dphi_rad - best.0);
            if r.abs() <= tol {
                sum += q.weight_m * r;
                w += q.weight_m;
            }
        }
        (w > 0.0).then(|| wrap_angle(best.0 + sum / w))
    }
}

/// Overlap of two nearly parallel segments along the first one's direction, metres, with
/// `margin_m` of slack at each end (a wall seen a little further this scan still overlaps).
fn overlap_m(a: &FuzzySegment, b: &FuzzySegment, margin_m: f64) -> f64 {
    let t = (a.end - a.start).normalize();
    let along = |p: crate::geometry::Point2<f64>| p.coords.dot(&t);
    let (a0, a1) = (along(a.start), along(a.end));
    let (b0, b1) = {
        let (x, y) = (along(b.start), along(b.end));
        if x <= y {
            (x, y)
        } else {
            (y, x)
        }
    };
    let lo = a0.max(b0 - margin_m);
    let hi = a1.min(b1 + margin_m);
    (hi - lo).min(a1 - a0).min(b1 - b0)
}
