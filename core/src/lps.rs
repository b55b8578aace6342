//! The local perceptual state: fuzzy segments kept coherent over time with odometry.
//!
//! The LPS is a bounded set of fuzzy segments in the **current robot frame** (the paper's
//! local perceptual state, section II). Each scan cycle is:
//! 1. [`LocalPerceptualState::predict`]: move every carried segment into the new robot frame
//!    with the exact line transform (`φ' = φ − dθ`, `ρ' = ρ − d·n`, [`NormalLine::in_frame`];
//!    the reference code gets ρ wrong under translation), move its endpoints, and widen it with
//!    the motion (\[ENG] §1.8: `core_ρ += k_t|Δd| + k_r|Δθ|·r_mid`, support by twice that,
//!    `core_φ += k_θ|Δθ|`, support by twice that).
//! 2. [`LocalPerceptualState::integrate`]: add the new segments, then greedily merge in place
//!    every pair that matches (φ-similarity, overlap along the line, ρ-similarity of the
//!    midpoints, §1.7), fusing count-weighted with the disagreement term, union of extents and a
//!    count cap; clean (containment merges and the shape filter, §1.9); forget segments not
//!    re-observed for K scans or grown too wide; refresh the wall filter.
//!
//! Similarities use the exact min-intersection ([`Trapezoid::similarity`]).
//!
//! Storage is one vector allocated at construction with room for `capacity` carried plus
//! `capacity` new segments; nothing grows with the number of scans processed.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI, TAU};

use crate::fuzzy::Trapezoid;
use crate::geometry::{wrap_angle, NormalLine, Point2, Vector2};
use crate::odometry::Displacement;
use crate::segment::{phi_width, ConfigError, FuzzySegment};

/// Parameters of the LPS. Metres, radians, counts of scans. Sources: \[TCS] = reference code,
/// \[ENG] = our choice, documented at the field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LpsConfig {
    /// Most segments kept after each update. Default 64 (the reference keeps 50 fused) \[ENG].
    pub capacity: usize,
    /// ρ core growth per metre travelled, `k_t` (dimensionless). Default 0.05 \[ENG] (≈ 2σ of the
    /// reference odometry noise `var_v = 0.0005·Δd²`).
    pub growth_per_m: f64,
    /// ρ core growth per radian turned per metre of range to the segment midpoint, `k_r`.
    /// Default 0 \[ENG, tuned on logs]. The design reference proposes 0.2 (≈ 2σ of the reference
    /// `var_w = 0.008·Δθ²` times the lever arm), but a heading error rotates a carried line
    /// about the robot and leaves its ρ unchanged (it is covered by `k_θ` and the supersede
    /// rule). On the CARMEN intel and freiburg-079 logs (ground-truth increments plus the
    /// reference noise model) 0.2 emptied the wall subset in 76 % / 20 % of the scans, 0 in
    /// 10 % / 0.1 %, with at most 0.04 duplicate walls per scan.
    pub growth_per_rad_per_m: f64,
    /// φ core growth per radian turned, `k_θ`. Default 0.2 \[ENG].
    pub phi_growth_per_rad: f64,
    /// Least φ-similarity for a match. Default 1e-4 \[TCS `PHI_MATCH`].
    pub phi_match: f64,
    /// Least ρ-similarity (of the midpoints' offsets) for a match. Default 0.005 \[TCS].
    pub rho_match: f64,
    /// Least overlap along the line for a match, metres (0 = any positive overlap). Default 0.
    pub min_overlap_m: f64,
    /// Reading-count cap, so old segments stay open to new evidence. Default 100 \[TCS].
    pub max_count: u32,
    /// Clean: largest orientation difference for a containment merge. Default 45° \[TCS].
    pub clean_max_angle_rad: f64,
    /// Clean: tolerance of the containment test along the line, metres. Default 0.0005 \[TCS].
    pub clean_containment_tol_m: f64,
    /// Clean: delete segments with fewer readings. Default 5 \[TCS].
    pub clean_min_points: u32,
    /// Clean: delete segments shorter than this, metres. Default 0.30 m \[TCS].
    pub clean_min_length_m: f64,
    /// Clean: shape test `2·v0_rho·shape < len`. Default 2 \[TCS `MIN_SEG_SHAPE`].
    pub clean_shape_factor: f64,
    /// Forget segments not re-observed for more than this many scans. Default 10 \[ENG].
    pub forget_after_scans: u32,
    /// Forget segments whose ρ support grew beyond this, metres. Default 0.5 m \[ENG].
    pub forget_support_m: f64,
    /// Wall filter: least length, metres. Default 0.8 m \[ENG].
    pub wall_min_length_m: f64,
    /// Wall filter: least number of readings. Default 10 \[ENG].
    pub wall_min_points: u32,
    /// Wall filter: largest ρ support width, metres. Default 0.15 m \[ENG].
    pub wall_max_support_m: f64,
    /// Wall filter: least number of scans it was observed in. Default 1: a wall from its first
    /// observation. Real logs keep a scan every 0.2–1 m and 4–32°, so a segment is rarely
    /// matched again within the LPS tolerances (Intel: 1.0 wall per scan reached the grid at 2,
    /// 2.8 at 1); clutter seen once is handled by the grid's gate and the beams.
    pub wall_min_observations: u32,
    /// Wall filter: least distance from the robot to the segment, metres. Default 0.3 m \[ENG].
    pub wall_min_distance_m: f64,
    /// Supersede \[ENG]: a carried segment not re-observed this scan is replaced by a fresh one
    /// that failed to fuse with it but clearly is the same object (orientation within
    /// `supersede_max_angle_rad`, ρ within `supersede_max_offset_m`, overlapping
    /// at least `supersede_min_overlap` of the carried segment's length); the fresh segment
    /// inherits its observation count. Without it, an odometry heading error larger than the
    /// narrow φ widths of a long wall leaves a stale duplicate for `forget_after_scans` scans.
    /// Defaults: on, 10°, 0.10 m, 0.5.
    pub supersede: bool,
    pub supersede_max_angle_rad: f64,
    pub supersede_max_offset_m: f64,
    pub supersede_min_overlap: f64,
}

/// Largest accepted [`LpsConfig::capacity`]: storage is `4 × capacity` segments, so 4096 is
/// a few megabytes, while a scan yields a few dozen segments.
pub const MAX_CAPACITY: usize = 4096;

impl LpsConfig {
    /// Checks every parameter; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |name: &'static str, reason: String| Err(ConfigError { name, reason });
        if !(1..=MAX_CAPACITY).contains(&self.capacity) {
            return bad(
                "capacity",
                format!("must be in [1, {MAX_CAPACITY}], got {}", self.capacity),
            );
        }
        let nonneg = [
            ("growth_per_m", self.growth_per_m),
            ("growth_per_rad_per_m", self.growth_per_rad_per_m),
            ("phi_growth_per_rad", self.phi_growth_per_rad),
            ("min_overlap_m", self.min_overlap_m),
            ("clean_containment_tol_m", self.clean_containment_tol_m),
            ("clean_min_length_m", self.clean_min_length_m),
            ("clean_shape_factor", self.clean_shape_factor),
            ("wall_min_length_m", self.wall_min_length_m),
            ("wall_min_distance_m", self.wall_min_distance_m),
            ("supersede_max_angle_rad", self.supersede_max_angle_rad),
            ("supersede_max_offset_m", self.supersede_max_offset_m),
            ("supersede_min_overlap", self.supersede_min_overlap),
        ];
        for (name, v) in nonneg {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        let positive = [
            ("forget_support_m", self.forget_support_m),
            ("wall_max_support_m", self.wall_max_support_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, format!("must be finite and > 0, got {v}"));
            }
        }
        for (name, v) in [("phi_match", self.phi_match), ("rho_match", self.rho_match)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, format!("must be in [0, 1], got {v}"));
            }
        }
        if !(0.0..=PI).contains(&self.clean_max_angle_rad) {
            return bad(
                "clean_max_angle_rad",
                format!("must be in [0, π], got {}", self.clean_max_angle_rad),
            );
        }
        if self.max_count == 0 {
            return bad("max_count", "must be ≥ 1".into());
        }
        Ok(())
    }
}

impl Default for LpsConfig {
    fn default() -> Self {
        Self {
            capacity: 64,
            growth_per_m: 0.05,
            growth_per_rad_per_m: 0.0,
            phi_growth_per_rad: 0.2,
            phi_match: 1e-4,
            rho_match: 0.005,
            min_overlap_m: 0.0,
            max_count: 100,
            clean_max_angle_rad: FRAC_PI_4,
            clean_containment_tol_m: 0.0005,
            clean_min_points: 5,
            clean_min_length_m: 0.30,
            clean_shape_factor: 2.0,
            forget_after_scans: 10,
            forget_support_m: 0.5,
            wall_min_length_m: 0.8,
            wall_min_points: 10,
            wall_max_support_m: 0.15,
            wall_min_observations: 1,
            wall_min_distance_m: 0.3,
            supersede: true,
            supersede_max_angle_rad: 10f64.to_radians(),
            supersede_max_offset_m: 0.10,
            supersede_min_overlap: 0.5,
        }
    }
}

/// Why `predict` left the LPS unchanged.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PredictError {
    #[error("odometry displacement is not finite: dx {dx_m}, dy {dy_m}, dθ {dtheta_rad}")]
    NotFinite {
        dx_m: f64,
        dy_m: f64,
        dtheta_rad: f64,
    },
}

/// What one [`LocalPerceptualState::integrate`] did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IntegrateReport {
    /// New segments offered.
    pub n_input: usize,
    /// New segments ignored: not finite or negative widths.
    pub n_invalid: usize,
    /// New segments ignored because more than `capacity` were offered at once.
    pub n_over_capacity: usize,
    /// Pairs fused by matching.
    pub n_fused: usize,
    /// Pairs merged by the containment clean.
    pub n_clean_merged: usize,
    /// Stale carried segments replaced by a fresh observation of the same object.
    pub n_superseded: usize,
    /// Segments deleted by the clean filter (count, length, shape).
    pub n_clean_deleted: usize,
    /// Segments forgotten (not seen for too long, or grown too wide).
    pub n_forgotten: usize,
    /// Segments evicted to stay within capacity.
    pub n_evicted: usize,
    /// Segments in the LPS and in the wall subset afterwards.
    pub n_segments: usize,
    pub n_walls: usize,
}

/// The local perceptual state (see the module documentation).
#[derive(Debug, Clone)]
pub struct LocalPerceptualState {
    config: LpsConfig,
    segments: Vec<FuzzySegment>,
    walls: Vec<FuzzySegment>,
}

impl LocalPerceptualState {
    /// An LPS (a zero capacity is raised to 1; see [`LpsConfig::validate`] to check a
    /// configuration, or [`LocalPerceptualState::try_new`]).
    pub fn new(config: LpsConfig) -> Self {
        let cap = config.capacity.max(1);
        let config = LpsConfig {
            capacity: cap,
            ..config
        };
        Self {
            config,
            segments: Vec::with_capacity(2 * cap),
            walls: Vec::with_capacity(2 * cap),
        }
    }

    /// An LPS, or the first invalid parameter of `config`.
    pub fn try_new(config: LpsConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        Ok(Self::new(config))
    }

    pub fn config(&self) -> &LpsConfig {
        &self.config
    }

    /// The full LPS (robot frame).
    pub fn segments(&self) -> &[FuzzySegment] {
        &self.segments
    }

    /// The wall-filtered subset (robot frame) that feeds the localizer.
    pub fn wall_segments(&self) -> &[FuzzySegment] {
        &self.walls
    }

    /// Allocated room of the internal buffers (segments + wall subset). Fixed at construction:
    /// it never grows with the number of scans processed.
    pub fn buffer_capacity(&self) -> usize {
        self.segments.capacity() + self.walls.capacity()
    }

    /// Empties the LPS (keeps the buffers).
    pub fn clear(&mut self) {
        self.segments.clear();
        self.walls.clear();
    }

    /// Moves every carried segment into the robot frame reached after `d` (expressed in the
    /// previous robot frame) and widens it with the motion. Any finite `d` is applied, however
    /// long the gap between two scans: the carried walls become wider, not forgotten, and the
    /// forgetting rules drop those that grew too wide. A non-finite `d` leaves the LPS
    /// unchanged and says why.
    pub fn predict(&mut self, d: &Displacement) -> Result<(), PredictError> {
        if !d.is_finite() {
            return Err(PredictError::NotFinite {
                dx_m: d.dx_m,
                dy_m: d.dy_m,
                dtheta_rad: d.dtheta_rad,
            });
        }
        self.move_segments(d, true);
        Ok(())
    }

    /// Moves every carried segment by a correction `d` of the last prediction (from
    /// [`crate::registration`]), without widening it: the scan itself measured `d`. A
    /// non-finite `d` is ignored.
    pub fn correct(&mut self, d: &Displacement) {
        if d.is_finite() {
            self.move_segments(d, false);
        }
    }

    fn move_segments(&mut self, d: &Displacement, widen: bool) {
        let dist = d.translation_m();
        let rot = wrap_angle(d.dtheta_rad).abs();
        // The exact line transform of `NormalLine::in_frame` (φ' = φ − dθ, ρ' = ρ − d·n),
        // written out so the displacement's sin/cos are computed once per call.
        let (sn, cs) = wrap_angle(d.dtheta_rad).sin_cos();
        let (dx, dy) = (d.dx_m, d.dy_m);
        // q = R(−dθ)(p − d).
        let to_new = |p: Point2<f64>| {
            let (x, y) = (p.x - dx, p.y - dy);
            Point2::new(cs * x + sn * y, -sn * x + cs * y)
        };
        let c = &self.config;
        for s in &mut self.segments {
            let (ns, nc) = s.phi_rad.sin_cos();
            let mut rho = s.rho_m - (dx * nc + dy * ns);
            let mut phi = wrap_fast(s.phi_rad - d.dtheta_rad);
            let mut n = Vector2::new(cs * nc + sn * ns, -sn * nc + cs * ns);
            if rho < 0.0 {
                rho = -rho;
                phi = wrap_fast(phi + PI);
                n = -n;
            }
            let project = |q: Point2<f64>| q - n * (q.coords.dot(&n) - rho);
            let a = project(to_new(s.start));
            let b = project(to_new(s.end));
            let t = Vector2::new(-n.y, n.x);
            let (a, b) = if (b - a).dot(&t) >= 0.0 {
                (a, b)
            } else {
                (b, a)
            };
            let mid = Point2::new(0.5 * (a.x + b.x), 0.5 * (a.y + b.y));
            let r_mid = mid.coords.norm();
            let (inc_rho, inc_phi) = if widen {
                (
                    c.growth_per_m * dist + c.growth_per_rad_per_m * rot * r_mid,
                    c.phi_growth_per_rad * rot,
                )
            } else {
                (0.0, 0.0)
            };
            s.rho_m = rho;
            s.phi_rad = phi;
            s.start = a;
            s.end = b;
            s.rho_core_m += inc_rho;
            s.rho_support_m += 2.0 * inc_rho;
            s.phi_core_rad = (s.phi_core_rad + inc_phi).min(PI);
            s.phi_support_rad = (s.phi_support_rad + 2.0 * inc_phi).min(PI);
        }
        self.refresh_walls();
    }

    /// Adds the segments of one scan (robot frame, same frame as the carried ones after
    /// [`LocalPerceptualState::predict`]), then matches, fuses, cleans, forgets and refreshes
    /// the wall filter. Invalid segments are skipped and counted.
    pub fn integrate(&mut self, new: &[FuzzySegment]) -> IntegrateReport {
        let cap = self.config.capacity;
        let mut report = IntegrateReport {
            n_input: new.len(),
            ..Default::default()
        };
        for s in &mut self.segments {
            s.scans_since_seen = s.scans_since_seen.saturating_add(1);
        }
        let mut added = 0;
        for s in new {
            if !segment_is_valid(s) {
                report.n_invalid += 1;
                continue;
            }
            if added >= cap {
                report.n_over_capacity += 1;
                continue;
            }
            let mut s = *s;
            s.n_observations = 1;
            s.scans_since_seen = 0;
            s.n_points = s.n_points.clamp(1, self.config.max_count);
            self.segments.push(s);
            added += 1;
        }
        report.n_fused = self.group();
        if self.config.supersede {
            report.n_superseded = self.supersede();
        }
        report.n_clean_merged = self.clean_merge();
        // Clean filter (count, length, shape) and forgetting.
        let c = self.config;
        let before = self.segments.len();
        self.segments.retain(|s| {
            let len = s.length_m();
            s.n_points >= c.clean_min_points
                && len >= c.clean_min_length_m
                && 2.0 * s.rho_support_m * c.clean_shape_factor < len
        });
        report.n_clean_deleted = before - self.segments.len();
        let before = self.segments.len();
        self.segments.retain(|s| {
            s.scans_since_seen <= c.forget_after_scans && s.rho_support_m <= c.forget_support_m
        });
        report.n_forgotten = before - self.segments.len();
        if self.segments.len() > cap {
            // Keep the freshest, then the best supported.
            self.segments.sort_unstable_by(|a, b| {
                a.scans_since_seen
                    .cmp(&b.scans_since_seen)
                    .then(b.n_points.cmp(&a.n_points))
            });
            report.n_evicted = self.segments.len() - cap;
            self.segments.truncate(cap);
        }
        self.refresh_walls();
        report.n_segments = self.segments.len();
        report.n_walls = self.walls.len();
        report
    }

    /// Greedy in-place agglomerative merge (§1.7): for every pair (i, j > i) that matches,
    /// replace i by the fusion, delete j, and rescan from i. Returns the number of fusions.
    fn group(&mut self) -> usize {
        let mut n_fused = 0;
        let mut i = 0;
        while i < self.segments.len() {
            let mut j = i + 1;
            let mut merged = false;
            while j < self.segments.len() {
                if let Some(f) = match_and_fuse(&self.segments[i], &self.segments[j], &self.config)
                {
                    self.segments[i] = f;
                    self.segments.swap_remove(j);
                    n_fused += 1;
                    merged = true;
                    break;
                }
                j += 1;
            }
            if !merged {
                i += 1;
            }
        }
        n_fused
    }

    /// Replaces stale carried segments by fresh observations of the same object (see
    /// [`LpsConfig::supersede`]). Returns the number replaced.
    fn supersede(&mut self) -> usize {
        let mut n = 0;
        let mut i = 0;
        while i < self.segments.len() {
            let stale = self.segments[i];
            if stale.scans_since_seen == 0 {
                i += 1;
                continue;
            }
            let hit = self
                .segments
                .iter()
                .position(|f| f.scans_since_seen == 0 && supersedes(f, &stale, &self.config));
            match hit {
                Some(j) => {
                    let fresh = &mut self.segments[j];
                    fresh.n_observations = fresh
                        .n_observations
                        .max(stale.n_observations.saturating_add(1));
                    self.segments.swap_remove(i);
                    n += 1;
                }
                None => i += 1,
            }
        }
        n
    }

    /// Containment merges (§1.9), greedy in place like [`Self::group`].
    fn clean_merge(&mut self) -> usize {
        let mut n = 0;
        let mut i = 0;
        while i < self.segments.len() {
            let mut j = i + 1;
            let mut merged = false;
            while j < self.segments.len() {
                let (a, b) = (&self.segments[i], &self.segments[j]);
                if contains(a, b, &self.config) || contains(b, a, &self.config) {
                    if let Some(f) = fuse(a, b, &self.config) {
                        self.segments[i] = f;
                        self.segments.swap_remove(j);
                        n += 1;
                        merged = true;
                        break;
                    }
                }
                j += 1;
            }
            if !merged {
                i += 1;
            }
        }
        n
    }

    fn refresh_walls(&mut self) {
        let c = &self.config;
        self.walls.clear();
        self.walls.extend(self.segments.iter().filter(|s| {
            s.length_m() >= c.wall_min_length_m
                && s.n_points >= c.wall_min_points
                && s.rho_support_m <= c.wall_max_support_m
                && s.n_observations >= c.wall_min_observations
                && s.distance_from_origin_m() >= c.wall_min_distance_m
        }));
    }
}

fn segment_is_valid(s: &FuzzySegment) -> bool {
    s.is_finite()
        && s.rho_m >= 0.0
        && s.rho_core_m >= 0.0
        && s.rho_support_m >= s.rho_core_m
        && s.phi_core_rad >= 0.0
        && s.phi_support_rad >= s.phi_core_rad
}

/// Orientation of `b` relative to `a` as undirected lines, in (−π/2, π/2]: normals pointing
/// nearly opposite ways (lines close to the origin) are the same orientation.
#[inline]
fn relative_orientation(a: &FuzzySegment, b: &FuzzySegment) -> f64 {
    let mut d = wrap_fast(b.phi_rad - a.phi_rad);
    if d > FRAC_PI_2 {
        d -= PI;
    } else if d <= -FRAC_PI_2 {
        d += PI;
    }
    d
}

/// Wraps to (−π, π] an angle known to lie in (−3π, 3π] (a difference or sum of wrapped angles),
/// without the cost of a floating-point remainder; falls back to [`wrap_angle`] otherwise.
#[inline]
fn wrap_fast(a: f64) -> f64 {
    if a > PI {
        let b = a - TAU;
        if b > PI {
            wrap_angle(a)
        } else {
            b
        }
    } else if a <= -PI {
        let b = a + TAU;
        if b <= -PI {
            wrap_angle(a)
        } else {
            b
        }
    } else {
        a
    }
}

/// Unit direction `(−sin φ, cos φ)` of a segment from its ordered endpoints (no trigonometry),
/// falling back to φ for a degenerate segment.
#[inline]
fn direction_of(s: &FuzzySegment) -> Vector2<f64> {
    let d = s.end - s.start;
    let l = d.norm();
    if l > 1e-12 {
        d / l
    } else {
        s.line().direction()
    }
}

/// The two segments expressed in the frame of their count-weighted mean orientation.
struct Aligned {
    /// Mean normal angle (not yet flipped for ρ ≥ 0).
    phi: f64,
    /// Midpoint offsets along the mean normal.
    ma: f64,
    mb: f64,
    /// Extents along the mean direction, sorted.
    va: (f64, f64),
    vb: (f64, f64),
    wa: f64,
    wb: f64,
}

fn align(a: &FuzzySegment, b: &FuzzySegment, delta: f64) -> Aligned {
    let na = a.n_points.max(1) as f64;
    let nb = b.n_points.max(1) as f64;
    let wa = na / (na + nb);
    let wb = nb / (na + nb);
    let phi = a.phi_rad + wb * delta;
    let (s, c) = phi.sin_cos();
    let n = Vector2::new(c, s);
    let t = Vector2::new(-s, c);
    let u = |p: Point2<f64>| p.coords.dot(&n);
    let v = |p: Point2<f64>| p.coords.dot(&t);
    let sorted = |x: f64, y: f64| if x <= y { (x, y) } else { (y, x) };
    Aligned {
        phi,
        ma: 0.5 * (u(a.start) + u(a.end)),
        mb: 0.5 * (u(b.start) + u(b.end)),
        va: sorted(v(a.start), v(a.end)),
        vb: sorted(v(b.start), v(b.end)),
        wa,
        wb,
    }
}

/// §1.7 matching: φ-similarity, overlap along the line, ρ-similarity of the midpoints; then
/// fusion. `None` when the pair does not match.
pub fn match_and_fuse(a: &FuzzySegment, b: &FuzzySegment, cfg: &LpsConfig) -> Option<FuzzySegment> {
    let delta = relative_orientation(a, b);
    // Cheap rejection: the φ supports do not even touch.
    if delta.abs() >= 0.5 * (a.phi_support_rad + b.phi_support_rad) {
        return None;
    }
    // Cheap rejection on ρ: the midpoints' offset along a's normal differs from the offset along
    // the mean normal by at most |m_b − m_a|·|δ|; if even then the supports cannot touch, the
    // ρ-similarity is 0.
    if cfg.rho_match > 0.0 {
        let ta = direction_of(a);
        let na_vec = Vector2::new(ta.y, -ta.x);
        let dm = b.midpoint() - a.midpoint();
        let gap = dm.dot(&na_vec).abs() - dm.norm() * delta.abs();
        if gap >= 0.5 * (a.rho_support_m + b.rho_support_m) {
            return None;
        }
    }
    let al = align(a, b, delta);
    let overlap = al.va.1.min(al.vb.1) - al.va.0.max(al.vb.0);
    if overlap <= cfg.min_overlap_m {
        return None;
    }
    let ra = Trapezoid::symmetric(al.ma, a.rho_core_m, a.rho_support_m);
    let rb = Trapezoid::symmetric(al.mb, b.rho_core_m, b.rho_support_m);
    if ra.similarity(&rb) < cfg.rho_match {
        return None;
    }
    // φ-similarity on the offsets from the mean orientation (checked last: the gates are
    // independent and this is the most expensive one to fail).
    let pa = Trapezoid::symmetric(-al.wb * delta, a.phi_core_rad, a.phi_support_rad);
    let pb = Trapezoid::symmetric(al.wa * delta, b.phi_core_rad, b.phi_support_rad);
    if pa.similarity(&pb) < cfg.phi_match {
        return None;
    }
    Some(fuse_aligned(a, b, &al, cfg))
}

/// §1.7 fusion without the matching gates (used by the clean step and by tests).
pub fn fuse(a: &FuzzySegment, b: &FuzzySegment, cfg: &LpsConfig) -> Option<FuzzySegment> {
    let delta = relative_orientation(a, b);
    let al = align(a, b, delta);
    let f = fuse_aligned(a, b, &al, cfg);
    f.is_finite().then_some(f)
}

/// Disagreement-aware width fusion: `(n1 w1 + n2 w2 + min(n1, n2)·spread)/n`, with
/// `spread = max(0, min(w1, w2) − max(0, (w1 + w2)/2 − d))`.
#[inline]
pub fn fuse_width(w1: f64, w2: f64, n1: f64, n2: f64, d: f64) -> f64 {
    let spread = (w1.min(w2) - (0.5 * (w1 + w2) - d).max(0.0)).max(0.0);
    (n1 * w1 + n2 * w2 + n1.min(n2) * spread) / (n1 + n2)
}

fn fuse_aligned(a: &FuzzySegment, b: &FuzzySegment, al: &Aligned, cfg: &LpsConfig) -> FuzzySegment {
    let na = a.n_points.max(1) as f64;
    let nb = b.n_points.max(1) as f64;
    let mut u = al.wa * al.ma + al.wb * al.mb;
    let mut phi = al.phi;
    let mut v0 = al.va.0.min(al.vb.0);
    let mut v1 = al.va.1.max(al.vb.1);
    if u < 0.0 {
        // Flip the normal: the direction flips too, so positions along it change sign.
        u = -u;
        phi += PI;
        (v0, v1) = (-v1, -v0);
    }
    let line = NormalLine::new(u, phi);
    let n = line.normal();
    let t = line.direction();
    let start = Point2::from(n * line.rho_m + t * v0);
    let end = Point2::from(n * line.rho_m + t * v1);
    let len = v1 - v0;
    let d = (al.ma - al.mb).abs();
    let rho_core = fuse_width(a.rho_core_m, b.rho_core_m, na, nb, d);
    let rho_support = fuse_width(a.rho_support_m, b.rho_support_m, na, nb, d).max(rho_core);
    // Observations: same scan → the larger; different scans → the sum.
    let n_obs = if a.scans_since_seen == b.scans_since_seen {
        a.n_observations.max(b.n_observations)
    } else {
        a.n_observations.saturating_add(b.n_observations)
    };
    FuzzySegment {
        rho_m: line.rho_m,
        phi_rad: line.phi_rad,
        rho_core_m: rho_core,
        rho_support_m: rho_support,
        phi_core_rad: phi_width(rho_core, len),
        phi_support_rad: phi_width(rho_support, len),
        start,
        end,
        n_points: (a.n_points.saturating_add(b.n_points)).min(cfg.max_count),
        n_observations: n_obs,
        scans_since_seen: a.scans_since_seen.min(b.scans_since_seen),
    }
}

/// Whether `fresh` is clearly the same object as `stale` (see [`LpsConfig::supersede`]).
fn supersedes(fresh: &FuzzySegment, stale: &FuzzySegment, cfg: &LpsConfig) -> bool {
    let delta = relative_orientation(stale, fresh);
    if delta.abs() > cfg.supersede_max_angle_rad {
        return false;
    }
    // Compare ρ itself, not the midpoints' offsets: a heading error of the odometry rotates the
    // carried line about the robot, which leaves ρ unchanged but shifts the midpoints' offsets in
    // proportion to their distance along the line.
    let same_side = wrap_fast(fresh.phi_rad - stale.phi_rad).abs() <= FRAC_PI_2;
    let rho_fresh = if same_side { fresh.rho_m } else { -fresh.rho_m };
    if (stale.rho_m - rho_fresh).abs() > cfg.supersede_max_offset_m {
        return false;
    }
    let al = align(stale, fresh, delta);
    let overlap = al.va.1.min(al.vb.1) - al.va.0.max(al.vb.0);
    overlap >= cfg.supersede_min_overlap * (al.va.1 - al.va.0)
}

/// §1.9 containment: `small`'s extent lies inside `big`'s (within the tolerance), the
/// orientations differ by at most the clean gate, and both endpoints of `small` lie within the
/// mean support width of `big`'s line.
fn contains(big: &FuzzySegment, small: &FuzzySegment, cfg: &LpsConfig) -> bool {
    if relative_orientation(big, small).abs() > cfg.clean_max_angle_rad {
        return false;
    }
    let t = direction_of(big);
    let n = Vector2::new(t.y, -t.x);
    let dist = |p: Point2<f64>| (p.coords.dot(&n) - big.rho_m).abs();
    let (b0, b1) = (big.start.coords.dot(&t), big.end.coords.dot(&t));
    let (b0, b1) = if b0 <= b1 { (b0, b1) } else { (b1, b0) };
    let tol = cfg.clean_containment_tol_m;
    let inside = |p: Point2<f64>| {
        let v = p.coords.dot(&t);
        v >= b0 - tol && v <= b1 + tol
    };
    let max_dist = 0.5 * (big.rho_support_m + small.rho_support_m);
    inside(small.start)
        && inside(small.end)
        && dist(small.start) <= max_dist
        && dist(small.end) <= max_dist
}
