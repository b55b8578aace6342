//! Beam evidence: the scan's endpoints and free space against the map, as one possibility
//! distribution per scan (a fuzzy likelihood field).
//!
//! Wall segments give 1–3 observations per scan in a furnished room; every scan also holds a
//! few hundred beams. This observation uses a subsample of them:
//!
//! * **free space**: the beam passed through the space up to its endpoint, so no map wall may
//!   lie across it before `fall_m` short of the endpoint. The ray is sphere-traced through the
//!   distance field (each step as long as the distance to the nearest wall, at least one
//!   lattice step); coming within [`CROSS_M`] of a wall makes the beam inconsistent with the
//!   pose, possibility `1 − crossing_reliability`. The strong, asymmetric cue: a map wall
//!   across a beam is rarely explained by anything but a wrong pose or an open door. (Three
//!   fixed samples per beam almost never land within a few centimetres of the wall a beam
//!   crosses: such a test changes nothing on the logs.) It is traced at each cell's chosen
//!   heading only;
//! * **endpoint**: otherwise the beam ends at a point the map should explain. Its match `μ`
//!   falls linearly from 1 on a map wall to 0 at `fall_m` plus twice the map's declared
//!   uncertainty (the distance comes from a [`DistanceField`] built once per map), discounted
//!   to `ε + (1 − ε)·μ`, `ε = 1 − endpoint_reliability`. Weak: an endpoint short of every wall
//!   is most often furniture or a person (the simulated office's room C: the truth explains
//!   21 of 30 endpoints, a pose rotated by 180° in the next room 25). A cone, not a plateau: a
//!   band of full matches as wide as the map's scatter lets a pose 0.7 m along a corridor fit
//!   as well as the truth (Freiburg 079, first scan).
//!
//! The beams combine by the product, tempered by `τ` (the share of independent beams). The product over beams
//! is turned into a *relative* possibility, `S = min(1, exp(τ·(s − s_ref)))` with `s` its
//! logarithm and `s_ref` the score of the pose that best explains the scan *under the
//! belief* (the maximum of `G·exp(τ·s)`): the belief's best explanation keeps its
//! possibility, poses that fit the beams better are fully possible, and normalisation does
//! not raise the floor. (Relative to the best fitting pose alone, a low, unlikely cell that
//! happens to fit well would lower the whole belief, and the normalisation then raises the
//! floor for everyone.) The
//! whole observation is then discounted by its own reliability: `S' = max(S, 1 − r)` with
//! `r = reliability · q`, where `q` is the share of beams the best pose explains (a scan that
//! no pose explains well says little). A wrong observation therefore lowers the true pose by
//! at most the factor `1 − r`.
//!
//! The distribution is over `(x, y, θ)`: each evaluated cell samples headings across its own
//! heading core (and a little beyond), so the observation also says *which* heading of the
//! cell fits, and the cell's trapezoid is intersected with a narrow trapezoid at the best
//! heading. This is what lets the heading sharpen (the faithful envelope of the wall
//! observations keeps supports wide).
//!
//! Cost: only cells at or above `min_height` in the window are evaluated (the candidates of
//! the wall observations), `beams` beams × (1 + 1 free-space) lookups per sampled heading.

use std::f32::consts::TAU;

use crate::geometry::Point2;
use crate::map::Map;

use super::walls::{expect_len, PartsError};
use super::{run_bands, trapezoid, HeadingTrap, PossibilityGrid, BAND_ROWS};
use crate::pool::SharedMut;

/// Distance from the points of a lattice to the nearest map wall (and, for the endpoints' field
/// of [`DistanceField::with_points`], the nearest of the map's points), in centimetres, capped
/// at 2.55 m (`u8`): what a beam endpoint is compared with.
#[derive(Debug, Clone)]
pub struct DistanceField {
    x0_m: f32,
    y0_m: f32,
    inv_res: f32,
    res_m: f32,
    nx: usize,
    ny: usize,
    cm: Vec<u8>,
}

/// A traced beam closer than this to a map wall crosses it, metres (the lattice's rounding is
/// up to 3.5 cm at 5 cm spacing).
const CROSS_M: f32 = 0.03;

/// Most lattice points of a [`DistanceField`] (one byte each): 64 Mi, a 400 × 400 m floor at
/// 5 cm.
pub const MAX_FIELD_POINTS: usize = 1 << 26;

/// Most steps of one free-space trace (steps are at least one lattice spacing, and 2.55 m where
/// no wall is near: a bound, not a limit any building reaches).
const MAX_TRACE_STEPS: usize = 4096;

/// The cap of a [`DistanceField`], centimetres.
const FIELD_CAP_CM: u8 = 255;

impl DistanceField {
    /// The lattice size `(nx, ny)` for `map` at `res_m`, or `None` when it would hold more than
    /// [`MAX_FIELD_POINTS`] points (checked in floating point before any cast).
    pub fn size_for(map: &Map, res_m: f64) -> Option<(usize, usize)> {
        let cap_m = FIELD_CAP_CM as f64 / 100.0;
        let b = map.bounds();
        let nx = ((b.width_m() + 2.0 * cap_m) / res_m).ceil() + 1.0;
        let ny = ((b.height_m() + 2.0 * cap_m) / res_m).ceil() + 1.0;
        (nx.is_finite() && ny.is_finite() && nx * ny <= MAX_FIELD_POINTS as f64)
            .then_some((nx as usize, ny as usize))
    }

    /// Builds the field over the map's bounds grown by the cap, at `res_m` (exact point–segment
    /// distances at the lattice points; each wall only visits the lattice within the cap).
    /// `None` when the lattice would be too large ([`DistanceField::size_for`]).
    pub fn build(map: &Map, res_m: f64) -> Option<Self> {
        let cap_m = FIELD_CAP_CM as f64 / 100.0;
        let mut field = Self::lattice(map, res_m)?;
        let (nx, ny) = (field.nx, field.ny);
        let b = map.bounds();
        let (x0, y0) = (b.min_x_m - cap_m, b.min_y_m - cap_m);
        let mut cm = vec![FIELD_CAP_CM; nx * ny];
        for w in &map.walls {
            let (ax, ay, bx, by) = (w.a.x, w.a.y, w.b.x, w.b.y);
            let (dx, dy) = (bx - ax, by - ay);
            let len2 = (dx * dx + dy * dy).max(1e-12);
            let lo = |v: f64, o: f64| (((v - cap_m - o) / res_m).floor().max(0.0)) as usize;
            let hi =
                |v: f64, o: f64, n: usize| ((((v + cap_m - o) / res_m).ceil()) as usize).min(n - 1);
            let (i0, i1) = (lo(ax.min(bx), x0), hi(ax.max(bx), x0, nx));
            let (j0, j1) = (lo(ay.min(by), y0), hi(ay.max(by), y0, ny));
            for j in j0..=j1 {
                let py = y0 + j as f64 * res_m;
                for i in i0..=i1 {
                    let px = x0 + i as f64 * res_m;
                    let t = (((px - ax) * dx + (py - ay) * dy) / len2).clamp(0.0, 1.0);
                    let d = (px - ax - t * dx).hypot(py - ay - t * dy);
                    let v = (d * 100.0).round().min(FIELD_CAP_CM as f64) as u8;
                    let k = j * nx + i;
                    if v < cm[k] {
                        cm[k] = v;
                    }
                }
            }
        }
        field.cm = cm;
        Some(field)
    }

    /// This field of the walls with the map's non-wall points ([`Map::points`]) added: the
    /// distance to the nearest wall or point, for the endpoints (`None` without points). The
    /// points' distances spread by a two-pass chamfer (steps of one lattice spacing and its
    /// diagonal): each is the length of a lattice path to a point, never below the true
    /// distance and within a few per cent of it; the walls' distances stay as they are.
    pub fn with_points(&self, map: &Map) -> Option<Self> {
        if map.points.is_empty() {
            return None;
        }
        let (nx, ny) = (self.nx, self.ny);
        let res_cm = self.res_m * 100.0;
        // The points' own distances (the walls' stay exact), joined by the minimum.
        let mut d = vec![f32::INFINITY; nx * ny];
        for p in &map.points {
            let fi = (p.x as f32 - self.x0_m) * self.inv_res;
            let fj = (p.y as f32 - self.y0_m) * self.inv_res;
            let (i0, j0) = (fi.floor(), fj.floor());
            // The four lattice points around the point, at their exact distance.
            for (di, dj) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)] {
                let (i, j) = (i0 + di, j0 + dj);
                if i < 0.0 || j < 0.0 || i >= nx as f32 || j >= ny as f32 {
                    continue;
                }
                let v = (fi - i).hypot(fj - j) * res_cm;
                let k = j as usize * nx + i as usize;
                d[k] = d[k].min(v);
            }
        }
        let (straight, diagonal) = (res_cm, res_cm * std::f32::consts::SQRT_2);
        let relax = |d: &mut [f32], k: usize, n: usize, w: f32| {
            let v = d[n] + w;
            if v < d[k] {
                d[k] = v;
            }
        };
        for j in 0..ny {
            for i in 0..nx {
                let k = j * nx + i;
                if i > 0 {
                    relax(&mut d, k, k - 1, straight);
                }
                if j > 0 {
                    relax(&mut d, k, k - nx, straight);
                    if i > 0 {
                        relax(&mut d, k, k - nx - 1, diagonal);
                    }
                    if i + 1 < nx {
                        relax(&mut d, k, k - nx + 1, diagonal);
                    }
                }
            }
        }
        for j in (0..ny).rev() {
            for i in (0..nx).rev() {
                let k = j * nx + i;
                if i + 1 < nx {
                    relax(&mut d, k, k + 1, straight);
                }
                if j + 1 < ny {
                    relax(&mut d, k, k + nx, straight);
                    if i + 1 < nx {
                        relax(&mut d, k, k + nx + 1, diagonal);
                    }
                    if i > 0 {
                        relax(&mut d, k, k + nx - 1, diagonal);
                    }
                }
            }
        }
        let cm = d
            .iter()
            .zip(&self.cm)
            .map(|(&v, &w)| (v.round().min(FIELD_CAP_CM as f32) as u8).min(w))
            .collect();
        Some(Self {
            x0_m: self.x0_m,
            y0_m: self.y0_m,
            inv_res: self.inv_res,
            res_m: self.res_m,
            nx,
            ny,
            cm,
        })
    }

    /// The lattice of [`DistanceField::build`] without its distances.
    fn lattice(map: &Map, res_m: f64) -> Option<Self> {
        let cap_m = FIELD_CAP_CM as f64 / 100.0;
        let b = map.bounds();
        let (nx, ny) = Self::size_for(map, res_m)?;
        Some(Self {
            x0_m: (b.min_x_m - cap_m) as f32,
            y0_m: (b.min_y_m - cap_m) as f32,
            inv_res: (1.0 / res_m) as f32,
            res_m: res_m as f32,
            nx,
            ny,
            cm: Vec::new(),
        })
    }

    /// The distances, centimetres, row by row (`nx` per row): the field as plain data.
    pub fn to_parts(&self) -> Vec<u8> {
        self.cm.clone()
    }

    /// The field of [`DistanceField::to_parts`] back, for the map and lattice spacing it was
    /// built for: the lattice comes from them, and the distances must fill it exactly.
    pub fn from_parts(map: &Map, res_m: f64, cm: Vec<u8>) -> Result<Self, PartsError> {
        let Some(mut field) = Self::lattice(map, res_m) else {
            return Err(PartsError::Entry {
                what: "field",
                index: 0,
                reason: "the lattice for this map would be too large",
            });
        };
        expect_len("field", cm.len(), field.nx * field.ny)?;
        field.cm = cm;
        Ok(field)
    }

    /// The lattice spacing used for a grid of `cell_size_m` cells: half a cell, at least
    /// 2.5 cm (finer buys nothing against the map's scatter and costs memory).
    pub fn resolution_for(cell_size_m: f64) -> f64 {
        (0.5 * cell_size_m).max(0.025)
    }

    /// Distance to the nearest wall (or point) at the lattice point nearest `(x, y)`,
    /// centimetres (the cap outside the field).
    #[inline]
    pub fn cm_at(&self, x_m: f32, y_m: f32) -> u8 {
        let i = ((x_m - self.x0_m) * self.inv_res).round();
        let j = ((y_m - self.y0_m) * self.inv_res).round();
        if i < 0.0 || j < 0.0 || i >= self.nx as f32 || j >= self.ny as f32 {
            return FIELD_CAP_CM;
        }
        self.cm[j as usize * self.nx + i as usize]
    }

    /// The lattice spacing, metres.
    pub fn resolution_m(&self) -> f32 {
        self.res_m
    }

    /// Memory held, bytes.
    pub fn bytes(&self) -> usize {
        self.cm.len()
    }
}

/// Settings of the beam observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BeamConfig {
    /// Beams used per scan, evenly spread over the usable ones; 0 turns the observation off.
    pub beams: usize,
    /// The match of an endpoint falls linearly to 0 at this distance from the nearest map wall
    /// (metres; twice the map's declared uncertainty is added).
    pub fall_m: f64,
    /// Reliability of a beam's free space: a beam across a map wall lowers a pose's
    /// possibility to `1 − crossing_reliability` (of the best pose's). Doors open.
    pub crossing_reliability: f32,
    /// Reliability of an endpoint: an endpoint far from every map wall lowers a pose's
    /// possibility to `1 − endpoint_reliability`. Low: furniture, people.
    pub endpoint_reliability: f32,
    /// Reliability of the whole observation when the best pose explains every beam; scaled by
    /// the share of beams the best pose explains.
    pub reliability: f32,
    /// Neighbouring beams hit the same surface and share its map error, so `beams` beams are
    /// worth about this many independent ones: the log-score is scaled by
    /// `independent_beams / beams` (at most 1).
    pub independent_beams: f32,
    /// The observation is applied again only after the robot moved this far or turned this
    /// much since it was last applied (a standing robot sees the same view, the same
    /// furniture, the same map error: evidence once, as AMCL's `update_min_d`/`update_min_a`).
    pub min_travel_m: f64,
    pub min_turn_rad: f64,
    /// The share of beams a true pose explains in a furnished building (median 0.77 at the
    /// localized, correct estimates of the real logs; 0.37 at the wrong ones): a best pose
    /// explaining less bounds the reported reliability by `share / full_share`.
    pub full_share: f32,
    /// Cells below this height are not evaluated (they are not candidates of this scan).
    pub min_height: f32,
    /// Headings are sampled over the cell's core widened by this on each side (radians), at
    /// most `max_half_span_rad` either side of its centre, every `heading_step_rad` (at most
    /// 13 samples), and refined once around the best.
    pub extra_half_span_rad: f64,
    pub max_half_span_rad: f64,
    pub heading_step_rad: f64,
    /// At most this many cells × sampled headings per scan: a belief spread wider than that
    /// (global localization's first scans) skips the observation instead of blowing the
    /// cycle budget. About 30 ns per beam and pose.
    pub max_poses: usize,
}

impl Default for BeamConfig {
    fn default() -> Self {
        Self {
            beams: 30,
            fall_m: 0.30,
            crossing_reliability: 0.4,
            endpoint_reliability: 0.05,
            reliability: 0.8,
            independent_beams: 8.0,
            min_travel_m: 0.2,
            min_turn_rad: 10f64.to_radians(),
            full_share: 0.8,
            min_height: 0.5,
            extra_half_span_rad: 5f64.to_radians(),
            max_half_span_rad: 45f64.to_radians(),
            heading_step_rad: 2f64.to_radians(),
            max_poses: 8_000,
        }
    }
}

/// What the beam observation did this scan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BeamOutcome {
    /// Cells evaluated.
    pub n_cells: u32,
    /// Skipped: the candidate cells would have cost more than `max_poses` (a skipped scan
    /// keeps the last applied beam consistency).
    pub over_budget: bool,
    /// Skipped: the robot has not moved enough since the last application.
    pub standing: bool,
    /// Share of the beams explained at the best pose.
    pub best_share: f32,
    /// The discount floor `1 − r` that was applied.
    pub floor: f32,
}

/// Per-scan beam buffers (robot frame), sized at construction.
#[derive(Debug, Clone, Default)]
pub(super) struct BeamScratch {
    /// Endpoints.
    ex: Vec<f32>,
    ey: Vec<f32>,
    /// Unit direction of each beam and the length to trace for free space (robot frame; 0 for
    /// a beam too short to say anything).
    ux: Vec<f32>,
    uy: Vec<f32>,
    free_m: Vec<f32>,
    /// The laser's position (robot frame).
    lx: f32,
    ly: f32,
    /// Log-score of an endpoint at a given distance (cm) from the map, of an endpoint that
    /// explains nothing, and of a beam across a map wall (fixed by the config and the map).
    score_cm: Vec<f32>,
    endpoint_miss: f32,
    miss: f32,
    /// Evaluated cells and, for each, its chosen heading and that pose's log-score.
    cells: Vec<u32>,
    best_s: Vec<f32>,
    best_theta: Vec<f32>,
    /// Heading resolution of each cell's final sampling (the narrow core), radians.
    step: Vec<f32>,
}

/// One band of rows of the beam evaluation: its evaluated cells (as in [`BeamScratch`]) and
/// its best reference pose.
#[derive(Debug, Clone)]
pub(crate) struct BeamBand {
    cells: Vec<u32>,
    best_s: Vec<f32>,
    best_theta: Vec<f32>,
    step: Vec<f32>,
    v_ref: f32,
    s_ref: f32,
    hits_at_ref: f32,
}

impl BeamBand {
    /// Buffers for `cfg`: a band holds at most all evaluated cells (bounded by `max_poses`).
    pub(super) fn new(cfg: &BeamConfig) -> Self {
        let n = cfg.max_poses / 5 + 1;
        Self {
            cells: Vec::with_capacity(n),
            best_s: Vec::with_capacity(n),
            best_theta: Vec::with_capacity(n),
            step: Vec::with_capacity(n),
            v_ref: f32::NEG_INFINITY,
            s_ref: 0.0,
            hits_at_ref: 0.0,
        }
    }
    /// Bytes held by one band for `cfg` (the memory estimate).
    pub(crate) fn bytes_for(cfg: &BeamConfig) -> usize {
        4 * 4 * (cfg.max_poses / 5 + 1)
    }
}

impl BeamScratch {
    /// Buffers for `cfg`, and the score table for a map of declared uncertainty
    /// `map_uncertainty_m`.
    pub(super) fn new(cfg: &BeamConfig, map_uncertainty_m: f64) -> Self {
        let eps = (1.0 - cfg.endpoint_reliability).clamp(1e-3, 1.0);
        let fall_cm = (((cfg.fall_m + 2.0 * map_uncertainty_m) * 100.0) as f32).max(1.0);
        let score_cm = (0..=FIELD_CAP_CM as usize)
            .map(|d| {
                // At the cap the distance is unknown (2.55 m or more): a miss whatever `fall_m`.
                let mu = if d >= FIELD_CAP_CM as usize {
                    0.0
                } else {
                    (1.0 - d as f32 / fall_cm).max(0.0)
                };
                (eps + (1.0 - eps) * mu).ln()
            })
            .collect();
        Self {
            ex: Vec::with_capacity(cfg.beams),
            ey: Vec::with_capacity(cfg.beams),
            ux: Vec::with_capacity(cfg.beams),
            uy: Vec::with_capacity(cfg.beams),
            free_m: Vec::with_capacity(cfg.beams),
            lx: 0.0,
            ly: 0.0,
            score_cm,
            endpoint_miss: eps.ln(),
            miss: (1.0 - cfg.crossing_reliability).clamp(1e-3, 1.0).ln(),
            // Each evaluated cell costs at least 3 + 2 poses, and a scan over `max_poses` is
            // skipped: this bounds the buffers (no allocation per scan).
            cells: Vec::with_capacity(cfg.max_poses / 5 + 1),
            best_s: Vec::with_capacity(cfg.max_poses / 5 + 1),
            best_theta: Vec::with_capacity(cfg.max_poses / 5 + 1),
            step: Vec::with_capacity(cfg.max_poses / 5 + 1),
        }
    }
}

impl PossibilityGrid {
    /// The beam observation (module docs) for the usable beams of one scan, `points` in the
    /// robot frame with the laser at `laser` (robot frame), followed by the update and the
    /// additive normalisation. Cells below `min_height` and cells without a heading are left
    /// as they are.
    pub fn observe_beams(&mut self, points: &[Point2<f64>], laser: Point2<f64>) -> BeamOutcome {
        let cfg = self.cfg.beams;
        if cfg.beams == 0 || points.len() < 8 {
            return BeamOutcome::default();
        }
        if self.beams.travel_m < cfg.min_travel_m && self.beams.turn_rad < cfg.min_turn_rad {
            return BeamOutcome {
                standing: true,
                ..Default::default()
            };
        }
        self.prepare_beams(points, laser);
        let n_beams = self.beams.scratch.ex.len() as f32;
        let temper = (cfg.independent_beams / n_beams).min(1.0);
        let Some((s_ref, hits_at_best)) = self.evaluate_beam_cells(temper) else {
            return BeamOutcome {
                over_budget: true,
                ..Default::default()
            };
        };
        let n = self.beams.scratch.cells.len();
        if n == 0 {
            return BeamOutcome::default();
        }
        self.beams.travel_m = 0.0;
        self.beams.turn_rad = 0.0;
        let share = hits_at_best / n_beams;
        self.beams.consistency = (share / cfg.full_share.max(1e-3)).min(1.0);
        let r = (cfg.reliability * share).clamp(0.0, 1.0);
        let floor_s = 1.0 - r;
        // The update: each evaluated cell is intersected with a narrow trapezoid at its best
        // heading, of height max(S, 1 − r); headings outside the sampled span
        // keep the discount floor.
        let bias = self.cfg.bias;
        for k in 0..n {
            let i = self.beams.scratch.cells[k] as usize;
            let s = ((self.beams.scratch.best_s[k] - s_ref) * temper)
                .min(0.0)
                .exp()
                .max(floor_s);
            let step = self.beams.scratch.step[k];
            let obs = HeadingTrap {
                h: s,
                c: trapezoid::wrap_positive(self.beams.scratch.best_theta[k]),
                core: 2.0 * step,
                support: (6.0 * step).min(TAU),
                b: floor_s.min(s),
            };
            let t = self.front.get(i).intersect(&obs, bias);
            self.front.set(i, t);
        }
        self.rows.row_floor.fill(f32::NAN);
        self.normalise_window();
        BeamOutcome {
            n_cells: n as u32,
            over_budget: false,
            standing: false,
            best_share: share,
            floor: floor_s,
        }
    }

    /// Fills the beam buffers: a subsample of the endpoints and their free-space traces.
    fn prepare_beams(&mut self, points: &[Point2<f64>], laser: Point2<f64>) {
        let cfg = self.cfg.beams;
        let sc = &mut self.beams.scratch;
        sc.ex.clear();
        sc.ey.clear();
        sc.ux.clear();
        sc.uy.clear();
        sc.free_m.clear();
        sc.lx = laser.x as f32;
        sc.ly = laser.y as f32;
        let n = points.len();
        let k = cfg.beams.min(n);
        for j in 0..k {
            // Evenly over the usable beams, centred in each stride.
            let p = points[(j * n + n / 2) / k];
            sc.ex.push(p.x as f32);
            sc.ey.push(p.y as f32);
            let (dx, dy) = (p.x - laser.x, p.y - laser.y);
            let range = dx.hypot(dy).max(1e-6);
            sc.ux.push((dx / range) as f32);
            sc.uy.push((dy / range) as f32);
            sc.free_m
                .push((range - cfg.fall_m - 2.0 * self.model.uncertainty_m).max(0.0) as f32);
        }
    }

    /// Endpoint log-score and number of explained endpoints of pose `(x, y, θ)`; with
    /// `free_space`, beams across a map wall score as crossings instead.
    #[inline]
    fn beam_score(&self, x: f32, y: f32, theta: f32, free_space: bool) -> (f32, f32) {
        let sc = &self.beams.scratch;
        let f = self
            .model
            .endpoint_field
            .as_ref()
            .unwrap_or(&self.model.field);
        let (s, c) = theta.sin_cos();
        let mut total = 0.0f32;
        let mut hits = 0.0f32;
        for k in 0..sc.ex.len() {
            if free_space && self.crosses_wall(x, y, s, c, k) {
                total += sc.miss;
                continue;
            }
            let (ex, ey) = (sc.ex[k], sc.ey[k]);
            let d = f.cm_at(x + c * ex - s * ey, y + s * ex + c * ey);
            let v = sc.score_cm[d as usize];
            total += v;
            if v > 0.5 * sc.endpoint_miss {
                hits += 1.0;
            }
        }
        (total, hits)
    }

    /// Whether beam `k` from pose `(x, y)` at heading `(sin, cos)` passes within [`CROSS_M`] of
    /// a map wall before its free length (sphere tracing through the distance field).
    #[inline]
    fn crosses_wall(&self, x: f32, y: f32, s: f32, c: f32, k: usize) -> bool {
        let sc = &self.beams.scratch;
        let f = &self.model.field;
        let len = sc.free_m[k];
        if len <= 0.0 {
            return false;
        }
        let px = x + c * sc.lx - s * sc.ly;
        let py = y + s * sc.lx + c * sc.ly;
        let (dx, dy) = (c * sc.ux[k] - s * sc.uy[k], s * sc.ux[k] + c * sc.uy[k]);
        let min_step = f.resolution_m();
        let mut t = 0.0f32;
        for _ in 0..MAX_TRACE_STEPS {
            if t >= len {
                break;
            }
            let d = f.cm_at(px + t * dx, py + t * dy) as f32 * 0.01;
            if d <= CROSS_M {
                return true;
            }
            t += d.max(min_step);
        }
        false
    }

    /// The sampled heading span of a cell: half-width and step (radians) and sample count.
    #[inline]
    fn heading_sweep(&self, t: &HeadingTrap) -> (f32, f32, usize) {
        let cfg = &self.cfg.beams;
        let half = (0.5 * t.core + cfg.extra_half_span_rad as f32)
            .min(cfg.max_half_span_rad as f32)
            .min(0.5 * t.support.max(t.core));
        let steps = (2.0 * half / cfg.heading_step_rad.max(1e-3) as f32).ceil();
        let n = (steps.clamp(0.0, 12.0) as usize + 1).clamp(3, 13);
        (half, (2.0 * half / (n - 1) as f32).max(1e-4), n)
    }

    /// Whether a cell is a candidate of the beam observation.
    #[inline]
    fn beam_candidate(&self, t: &HeadingTrap) -> bool {
        t.h >= self.cfg.beams.min_height && t.core < TAU
    }

    /// Evaluates every candidate cell at its sampled headings; returns the log-score of the
    /// reference pose (the best posterior) and the beams it explains, or `None` when the
    /// candidates would cost more than `max_poses`.
    fn evaluate_beam_cells(&mut self, temper: f32) -> Option<(f32, f32)> {
        let win = self.view.window;
        let w = self.geom.width;
        let mut poses = 0usize;
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let t = self.front.get(r * w + c);
                if self.beam_candidate(&t) {
                    poses += self.heading_sweep(&t).2 + 2;
                }
            }
        }
        if poses > self.cfg.beams.max_poses {
            return None;
        }
        // Bands of rows on the pool, each with its own lists and best reference, joined in
        // band order (a strictly better reference wins, as in one pass): the same result for
        // any thread count.
        let n_bands = (win.r1 - win.r0).div_ceil(BAND_ROWS);
        let mut bands = std::mem::take(&mut self.beams.bands);
        {
            let shared = SharedMut::new(&mut bands);
            let this = &*self;
            let band = |k: usize| {
                // SAFETY: band k writes only its own slot.
                let out = unsafe { &mut shared.range(k, k + 1)[0] };
                let r0 = win.r0 + k * BAND_ROWS;
                this.beam_band(r0, (r0 + BAND_ROWS).min(win.r1), temper, out);
            };
            // Each pose costs about a microsecond: a handful is not worth waking the workers.
            run_bands(&self.pool, poses >= 64, n_bands, &band);
        }
        let sc = &mut self.beams.scratch;
        sc.cells.clear();
        sc.best_s.clear();
        sc.best_theta.clear();
        sc.step.clear();
        // The reference: the pose of the best posterior, `ln G + τ·s`.
        let mut v_ref = f32::NEG_INFINITY;
        let mut s_ref = 0.0;
        let mut hits_at_ref = 0.0;
        for b in &bands[..n_bands] {
            if b.v_ref > v_ref {
                v_ref = b.v_ref;
                s_ref = b.s_ref;
                hits_at_ref = b.hits_at_ref;
            }
            sc.cells.extend_from_slice(&b.cells);
            sc.best_s.extend_from_slice(&b.best_s);
            sc.best_theta.extend_from_slice(&b.best_theta);
            sc.step.extend_from_slice(&b.step);
        }
        self.beams.bands = bands;
        Some((s_ref, hits_at_ref))
    }

    /// The candidate cells of rows `[r0, r1)` at their sampled headings, into `out`.
    fn beam_band(&self, r0: usize, r1: usize, temper: f32, out: &mut BeamBand) {
        let win = self.view.window;
        let w = self.geom.width;
        let g = self.geom.g as f32;
        let (ox0, oy0) = (self.geom.origin_x_m as f32, self.geom.origin_y_m as f32);
        out.cells.clear();
        out.best_s.clear();
        out.best_theta.clear();
        out.step.clear();
        out.v_ref = f32::NEG_INFINITY;
        out.s_ref = 0.0;
        out.hits_at_ref = 0.0;
        for r in r0..r1 {
            for c in win.c0..win.c1 {
                let i = r * w + c;
                let t = self.front.get(i);
                if !self.beam_candidate(&t) {
                    continue;
                }
                let x = ox0 + (c as f32 + self.front.ox[i]) * g;
                let y = oy0 + (r as f32 + self.front.oy[i]) * g;
                let (half, step, n) = self.heading_sweep(&t);
                // Coarse sweep, then one refinement a third of a step either side of the best
                // sample (the second refinement is taken from the first's result, hence 2·fine).
                // The cell's own possibility of the heading joins the choice (the product's
                // maximum).
                let mut best = (f32::NEG_INFINITY, t.c, 0.0f32, f32::NEG_INFINITY);
                let fine = step / 3.0;
                for j in 0..n + 2 {
                    let th = if j < n {
                        t.c - half + j as f32 * step
                    } else if j == n {
                        best.1 - fine
                    } else {
                        best.1 + 2.0 * fine
                    };
                    let (s, hits) = self.beam_score(x, y, th, false);
                    let v = temper * s + t.membership(th).max(1e-6).ln();
                    if v > best.3 {
                        best = (s, th, hits, v);
                    }
                }
                // Free space at the chosen heading.
                let (s, hits) = self.beam_score(x, y, best.1, true);
                best = (
                    s,
                    best.1,
                    hits,
                    temper * s + t.membership(best.1).max(1e-6).ln(),
                );
                if best.3 > out.v_ref {
                    out.v_ref = best.3;
                    out.s_ref = best.0;
                    out.hits_at_ref = best.2;
                }
                out.cells.push(i as u32);
                out.best_s.push(best.0);
                out.best_theta.push(best.1);
                out.step.push(fine.max(0.5f32.to_radians()));
            }
        }
    }

    /// Additive normalisation of the whole window after an update that left cells outside
    /// the candidates untouched: `1 − H` is added to every h and b (and to the floor).
    fn normalise_window(&mut self) {
        let win = self.view.window;
        let w = self.geom.width;
        let shift = 1.0 - self.window_max_h();
        if shift <= 1e-6 {
            return;
        }
        let bias = self.cfg.bias;
        for r in win.r0..win.r1 {
            for i in r * w + win.c0..r * w + win.c1 {
                let mut t = self.front.get(i);
                t.h = (t.h + shift).min(1.0);
                t.b = (t.b + shift).min(t.h);
                self.front.set(i, t.clamped(bias));
            }
        }
        self.view.floor_h = (self.view.floor_h + shift).min(1.0);
        self.tally.last_shift = shift;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::GridConfig;
    use crate::map::Wall;

    /// A 6 × 4 m room with a 2 m wall sticking in from the north (so no pose is symmetric).
    fn room() -> Map {
        Map::new(
            "beams",
            vec![
                Wall::new(0.0, 0.0, 6.0, 0.0),
                Wall::new(6.0, 0.0, 6.0, 4.0),
                Wall::new(6.0, 4.0, 0.0, 4.0),
                Wall::new(0.0, 4.0, 0.0, 0.0),
                Wall::new(4.0, 4.0, 4.0, 2.0),
            ],
        )
    }

    /// 181 beams over 180° from `(x, y, θ)`, robot frame (laser at the robot's origin).
    fn scan_points(map: &Map, x: f64, y: f64, th: f64) -> Vec<Point2<f64>> {
        (0..181)
            .filter_map(|i| {
                let a = -std::f64::consts::FRAC_PI_2 + (i as f64).to_radians();
                map.cast_ray(Point2::new(x, y), th + a, 8.0, false)
                    .map(|r| Point2::new(r * a.cos(), r * a.sin()))
            })
            .collect()
    }

    /// The endpoints' field adds the map's points: near a point it is the distance to it
    /// (within the chamfer's few per cent, never below the true distance), elsewhere the
    /// walls' field, and without points there is none.
    #[test]
    fn the_endpoint_field_adds_the_maps_points() {
        let mut map = room();
        let res = 0.05;
        let walls = DistanceField::build(&map, res).unwrap();
        assert!(walls.with_points(&map).is_none());
        map.points = vec![Point2::new(2.0, 1.5), Point2::new(2.05, 1.5)];
        let f = walls.with_points(&map).unwrap();
        assert_eq!(f.to_parts().len(), walls.to_parts().len());
        let mut worst = 0.0f64;
        for j in 0..60 {
            for i in 0..80 {
                let (x, y) = (0.5 + i as f64 * 0.0625, 0.3 + j as f64 * 0.0575);
                let to_wall = map
                    .walls
                    .iter()
                    .map(|w| w.distance_m(Point2::new(x, y)))
                    .fold(f64::INFINITY, f64::min);
                let to_point = map
                    .points
                    .iter()
                    .map(|p| (x - p.x).hypot(y - p.y))
                    .fold(f64::INFINITY, f64::min);
                let truth_cm = (to_wall.min(to_point) * 100.0).min(FIELD_CAP_CM as f64);
                let got = f.cm_at(x as f32, y as f32) as f64;
                // The lattice point nearest (x, y) is up to half a diagonal spacing away.
                let lattice_cm = 100.0 * res * std::f64::consts::FRAC_1_SQRT_2;
                assert!(
                    got >= truth_cm - lattice_cm - 1.0,
                    "({x}, {y}): {got} < {truth_cm}"
                );
                assert!(
                    got <= 1.09 * truth_cm + lattice_cm + 1.0,
                    "({x}, {y}): {got} against {truth_cm}"
                );
                worst = worst.max(got - truth_cm);
                if to_point > 2.6 {
                    assert_eq!(got as u8, walls.cm_at(x as f32, y as f32), "({x}, {y})");
                }
            }
        }
        assert!(worst >= 0.0);
        // Near the points the field is theirs, below the walls' own.
        assert_eq!(f.cm_at(2.0, 1.5), 0);
        assert_eq!(f.cm_at(2.3, 1.5), 25);
        assert!(walls.cm_at(2.3, 1.5) > 100);
    }

    /// Paints the grid at the floor except the given cells (full window).
    fn paint(g: &mut PossibilityGrid, cells: &[((f64, f64), HeadingTrap)]) {
        let bias = g.cfg.bias;
        for i in 0..g.front.h.len() {
            g.front.set_flat(i, bias);
        }
        for &((x, y), t) in cells {
            let (c, r) = g.cell_at(x, y).unwrap();
            let i = r * g.geom.width + c;
            g.front.set(i, t);
            // The cell's belief sits exactly at (x, y).
            let (cx, cy) = g.cell_centre(c, r);
            g.front.ox[i] = ((x - cx) / g.geom.g) as f32;
            g.front.oy[i] = ((y - cy) / g.geom.g) as f32;
        }
        g.view.window = g.geom.inner;
        g.view.floor_h = bias;
    }

    fn trap(c_rad: f64, core_deg: f32, sup_deg: f32) -> HeadingTrap {
        HeadingTrap {
            h: 1.0,
            c: trapezoid::wrap_positive(c_rad as f32),
            core: core_deg.to_radians(),
            support: sup_deg.to_radians(),
            b: 0.01,
        }
    }

    fn cell(g: &PossibilityGrid, x: f64, y: f64) -> HeadingTrap {
        let (c, r) = g.cell_at(x, y).unwrap();
        g.cell(c, r)
    }

    /// Furniture the map's walls do not have: its endpoints explain nothing until the map holds
    /// it as points, and then the true pose explains them.
    #[test]
    fn endpoints_on_mapped_furniture_explain_the_pose() {
        let map = room();
        let mut world = map.clone();
        // A table in front of the robot: 1.2 × 0.8 m.
        world.clutter.push(crate::map::Clutter::Box {
            centre: Point2::new(3.2, 1.5),
            width_m: 0.8,
            height_m: 1.2,
            angle_rad: 0.0,
        });
        let (tx, ty, tth) = (1.5, 1.5, 0.0);
        let pts: Vec<Point2<f64>> = (0..181)
            .filter_map(|i| {
                let a = -std::f64::consts::FRAC_PI_2 + (i as f64).to_radians();
                world
                    .cast_ray(Point2::new(tx, ty), tth + a, 8.0, true)
                    .map(|r| Point2::new(r * a.cos(), r * a.sin()))
            })
            .collect();
        let t = trap(tth, 10.0, 40.0);
        let share_with = |m: &Map| {
            let mut g = PossibilityGrid::new(m, &GridConfig::default()).unwrap();
            paint(&mut g, &[((tx, ty), t)]);
            g.observe_beams(&pts, Point2::new(0.0, 0.0)).best_share
        };
        let without = share_with(&map);
        let mut with_points = map.clone();
        // The table's outline on the 5 cm raster, as `map build` writes it.
        for e in world.clutter[0].edges() {
            let n = (e.length_m() / 0.05).round() as usize;
            for k in 0..=n {
                let p = e.a + (e.b - e.a) * (k as f64 / n as f64);
                with_points.points.push(Point2::new(
                    (p.x / 0.05).round() * 0.05,
                    (p.y / 0.05).round() * 0.05,
                ));
            }
        }
        let with = share_with(&with_points);
        assert!(
            without < 0.8,
            "the table's beams explain nothing: {without}"
        );
        assert!(with > 0.95, "mapped, they do: {with}");
    }

    #[test]
    fn the_field_holds_the_distance_to_the_nearest_wall() {
        let map = room();
        let f = DistanceField::build(&map, 0.05).unwrap();
        // Lattice rounding moves the query by at most res/√2, the value by 0.5 cm.
        let tol_cm = 100.0 * 0.05 * std::f64::consts::FRAC_1_SQRT_2 + 0.51;
        for i in 0..200 {
            let x = -1.0 + 8.0 * ((i * 37 % 200) as f64 / 200.0);
            let y = -1.0 + 6.0 * ((i * 91 % 200) as f64 / 200.0);
            let d = map
                .walls
                .iter()
                .map(|w| w.distance_m(Point2::new(x, y)))
                .fold(f64::INFINITY, f64::min);
            let want = (d * 100.0).min(255.0);
            let got = f.cm_at(x as f32, y as f32) as f64;
            assert!(
                (got - want).abs() <= tol_cm,
                "({x}, {y}): {got} cm, want {want}"
            );
        }
        assert_eq!(
            f.cm_at(1e4, 0.0),
            FIELD_CAP_CM,
            "outside the field: the cap"
        );
    }

    #[test]
    fn the_true_pose_wins_and_its_heading_sharpens() {
        let map = room();
        let mut g = PossibilityGrid::new(&map, &GridConfig::default()).unwrap();
        let (tx, ty, tth) = (2.03, 1.47, 0.3);
        // The truth's cell believes a heading 8° off with a 30° core; a look-alike cell
        // (mirrored across the room) has the same trapezoid.
        let t = trap(tth + 8f64.to_radians(), 30.0, 90.0);
        paint(&mut g, &[((tx, ty), t), ((4.0, 1.0), t)]);
        let pts = scan_points(&map, tx, ty, tth);
        let out = g.observe_beams(&pts, Point2::new(0.0, 0.0));
        assert_eq!(out.n_cells, 2);
        assert!(
            out.best_share > 0.9,
            "the true pose explains its beams: {out:?}"
        );
        let truth = cell(&g, tx, ty);
        let other = cell(&g, 4.0, 1.0);
        assert!((truth.h - 1.0).abs() < 1e-6, "{truth:?}");
        assert!(other.h < 0.5, "the look-alike falls: {other:?}");
        // ...but by no more than the observation's discount.
        assert!(other.h >= out.floor - 1e-6, "{other:?} {out:?}");
        let err = trapezoid::circ_dist(truth.c, tth as f32).to_degrees();
        assert!(err < 2.0, "heading {}° off", err);
        assert!(truth.core < t.core, "the core narrows: {truth:?}");
    }

    #[test]
    fn a_scan_from_elsewhere_lowers_the_truth_by_at_most_the_discount() {
        let map = room();
        let mut g = PossibilityGrid::new(&map, &GridConfig::default()).unwrap();
        let t = trap(0.3, 20.0, 60.0);
        paint(&mut g, &[((2.0, 1.5), t), ((5.0, 3.0), t)]);
        // The beams come from a third place: neither cell explains them well.
        let pts = scan_points(&map, 1.0, 3.0, 2.0);
        let before = cell(&g, 2.0, 1.5).h;
        let out = g.observe_beams(&pts, Point2::new(0.0, 0.0));
        let cfg = BeamConfig::default();
        assert!(out.floor >= 1.0 - cfg.reliability - 1e-6, "{out:?}");
        for (x, y) in [(2.0, 1.5), (5.0, 3.0)] {
            assert!(cell(&g, x, y).h >= out.floor * before - 1e-6);
        }
    }

    #[test]
    fn too_few_beams_or_none_configured_change_nothing() {
        let map = room();
        let mut g = PossibilityGrid::new(&map, &GridConfig::default()).unwrap();
        let t = trap(0.3, 20.0, 60.0);
        paint(&mut g, &[((2.0, 1.5), t)]);
        let before = g.front.h.clone();
        let pts = scan_points(&map, 2.0, 1.5, 0.3);
        let out = g.observe_beams(&pts[..5], Point2::new(0.0, 0.0));
        assert_eq!(out, BeamOutcome::default());
        g.cfg.beams.beams = 0;
        let out = g.observe_beams(&pts, Point2::new(0.0, 0.0));
        assert_eq!(out, BeamOutcome::default());
        assert_eq!(g.front.h, before);
    }

    #[test]
    fn the_field_size_is_bounded_before_anything_is_allocated() {
        // 300 × 300 m: 37 M points at 5 cm, 148 M at 2.5 cm (over the 64 Mi bound).
        let big = Map::new("floor", vec![Wall::new(0.0, 0.0, 300.0, 300.0)]);
        assert!(DistanceField::size_for(&big, 0.05).is_some());
        assert_eq!(DistanceField::size_for(&big, 0.025), None);
        assert!(DistanceField::build(&big, 0.025).is_none());
        // Never finer than 2.5 cm, whatever the grid's cells.
        assert_eq!(DistanceField::resolution_for(0.001), 0.025);
        assert_eq!(DistanceField::resolution_for(0.10), 0.05);
    }

    #[test]
    fn an_absurd_range_is_traced_in_bounded_steps_and_explains_nothing() {
        let map = room();
        let mut g = PossibilityGrid::new(&map, &GridConfig::default()).unwrap();
        let t = trap(0.3, 20.0, 60.0);
        paint(&mut g, &[((2.0, 1.5), t)]);
        let mut pts = scan_points(&map, 2.0, 1.5, 0.3);
        let n = pts.len();
        // Every beam 10 000 km long: far outside the field, where steps are 2.55 m.
        for p in pts.iter_mut() {
            *p = Point2::new(p.x * 1e7, p.y * 1e7);
        }
        let out = g.observe_beams(&pts, Point2::new(0.0, 0.0));
        assert_eq!(out.n_cells, 1);
        assert_eq!(out.best_share, 0.0, "{out:?} ({n} beams)");
    }

    #[test]
    fn a_pose_that_explains_few_beams_is_not_reported_reliable() {
        use crate::localizer::{Estimate, MAX_HYPOTHESES};
        let map = room();
        let mut g = PossibilityGrid::new(&map, &GridConfig::default()).unwrap();
        let mut e = Estimate {
            hypotheses: Vec::with_capacity(MAX_HYPOTHESES),
            ..Default::default()
        };
        let t = trap(0.3, 20.0, 60.0);
        paint(&mut g, &[((2.0, 1.5), t)]);
        g.estimate(&mut e);
        assert!(e.localized && e.reliability > 0.9, "one sharp cell: {e:?}");
        // The same cell, but the scan was taken elsewhere: it explains few of the beams.
        paint(&mut g, &[((2.0, 1.5), t)]);
        let out = g.observe_beams(&scan_points(&map, 5.2, 3.4, 2.5), Point2::new(0.0, 0.0));
        assert!(out.best_share < 0.5, "{out:?}");
        g.estimate(&mut e);
        let bound = (out.best_share / g.cfg.beams.full_share) as f64;
        assert!(e.reliability <= bound + 1e-6, "{} > {bound}", e.reliability);
        assert!(!e.localized, "{e:?}");
        // A reset forgets it.
        g.reset_ignorance();
        paint(&mut g, &[((2.0, 1.5), t)]);
        g.estimate(&mut e);
        assert!(e.localized, "{e:?}");
    }
}
