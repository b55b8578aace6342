//! The 2½-D fuzzy possibility grid: predict, observe, update, estimate (paper Section III).
//! This file holds the configuration, the cell storage, construction and the state changes
//! (reset, set pose); the cycle's stages are in `predict.rs`, `observe.rs` (wall segments),
//! `beams.rs` (the beam observation), `estimate.rs` and `window.rs` (the active window).
//!
//! Each cell `(x, y)` stores one heading trapezoid `G = (h, c, w1, w0, b)` ([`HeadingTrap`]) in
//! structure-of-arrays form. One cycle:
//!
//! * **predict** ([`PossibilityGrid::predict`]): odometry is accumulated until it is worth a step
//!   (never dropped). A step pushes every cell forward by its **own** heading (default,
//!   [`MotionModel::PerCell`]; the paper's global shift by the estimated heading is
//!   [`MotionModel::GlobalShift`]) with max aggregation. Each cell keeps its sub-cell offset, so
//!   no motion is lost to rounding and no bilinear diffusion is added. Then a fuzzy dilation
//!   (max–product, separable 3×3) whose reach grows with the distance travelled, not with the
//!   number of odometry messages: a blur budget `blur_per_m·|Δd| + blur_per_rad·|Δθ|` is
//!   accumulated in cells and every whole cell of it is one dilation whose weight at one cell
//!   is `exp(−g / blur_decay_m)`, so possibility falls with the distance slipped,
//!   `exp(−d / blur_decay_m)` in the city-block metric (graded blur; the full-strength plateau
//!   of the reference, a very large `blur_decay_m`, lost: docs/decisions.md); each step also has a
//!   soft edge `blur_edge` ([TCS] `BlurPosBias`). Heading widths grow with rotation
//!   and distance. Dilation is monotone (`h' ≥ h`).
//! * **observe + update** ([`PossibilityGrid::observe`]): for a wall segment `(ρ, φ)` each
//!   candidate map wall (long enough, visible from the cell, at matching distance, and long
//!   enough along its visible extent to hold the observed segment: the paper's "rectangle")
//!   gives a band with the segment's ρ trapezoid as cross-section and the heading trapezoid
//!   `c = β − φ` (both sides of every wall, β side-dependent). The union over candidates (with
//!   unwrapping) is intersected with the cell's trapezoid by the product, kept as its outer
//!   envelope ([`HeadingTrap::intersect`]); cells in no band get the floor. Then the grid is
//!   normalised (additive) and reset to ignorance if the maximum collapsed.
//! * **beams** ([`PossibilityGrid::observe_beams`]): the scan's free space and endpoints
//!   against the map's distance field, one discounted observation per scan.
//! * **estimate** ([`PossibilityGrid::estimate`]): CoG of the top region (`h > 0.8`),
//!   circular-mean heading, heading width, box, reliability `H − B`, focus, and the hypotheses
//!   (8-connected components of the top region).
//!
//! **Cost.** All loops run over an *active window*: the bounding box of cells above the floor,
//! grown by the motion and blur of the step. Outside it every cell is at the floor, so the
//! result equals the full-grid computation while the belief is consistent. A full pass runs
//! after a reset, every `window.full_pass_every` scans, and whenever reliability falls below
//! `window.full_pass_below_reliability` (a kidnapped robot), so relocalisation still covers
//! the whole map. Observation bands come from [`walls::WallTable`] (per tile and wall, sorted by
//! distance), so only cells in candidate bands are touched.
//!
//! Deviations from [TCS], all documented in the config: per-cell push-forward with sub-cell
//! offsets; rate-independent blur; continuous ρ ramp with half-widths and a cell-size allowance;
//! along-wall bounds; cells in no band (including those that see no wall) go to the floor;
//! flat trapezoids count their height as bias in the reliability; the beam observation
//! ([`beams`]).

pub mod beams;
mod estimate;
mod observe;
mod parts;
mod predict;
pub mod trapezoid;
pub mod walls;
mod window;

use std::f32::consts::TAU;

use crate::geometry::wrap_angle;
use crate::localizer::{Estimate, Hypothesis, MAX_HYPOTHESES};
use crate::map::Map;
use crate::odometry::Displacement;
use crate::pool::{SharedMut, Workers};
use crate::segment::FuzzySegment;

pub use beams::{BeamConfig, BeamOutcome, DistanceField};
pub use parts::{BuildProgress, GridParts, PARTS_VERSION};
pub use predict::DilateBand;
pub use trapezoid::HeadingTrap;
use walls::{Layout, WallTable, SIDE_BIT, TILE};
pub use walls::{PartsError, WallTableParts};

/// Heading weights in the estimate fall as `1 / (1 + core / HEADING_PRECISION_RAD)`.
const HEADING_PRECISION_RAD: f64 = 0.1;

/// A cell at most this much above the floor is at the floor: what observe's candidates skip
/// (with the discount), what the discounted write lands exactly on the new floor and what
/// predict does not push (rounding must not lift a cell out of the floor).
const FLOOR_TOL: f32 = 1e-7;

/// How predict moves the belief.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MotionModel {
    /// [ENG] Every cell moves by `R(c_cell)·(dx, dy)`, max aggregation: hypotheses with
    /// different headings move correctly during global localization.
    #[default]
    PerCell,
    /// [TCS/PAPER] One shift for the whole grid, from the current estimated heading.
    GlobalShift,
}

/// Heading trapezoid of the sensor model [ENG §2.4]: core = the segment's φ core +
/// `core_extra_rad`, support = φ support + `support_extra_rad` (absorbs discretisation and the
/// per-cell heading spread). ([TCS]'s fixed 20°/110° widths lost their comparison and were
/// removed; docs/decisions.md.)
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObsHeading {
    pub core_extra_rad: f64,
    pub support_extra_rad: f64,
}

/// [ENG] Discounting of the wall observations by their reliability `r` (possibility theory's
/// standard for a source that may be wrong; Saffiotti & Wesley 1996): the observation's
/// distribution becomes `max(S, 1 − r)`, so a cell it does not explain keeps `(1 − r)` of its
/// possibility instead of falling to the floor. `r` grows linearly from `min_reliability` to
/// `max_reliability` with the product of the segment's length (full at `full_length_m`) and
/// the scans that saw it (full at `full_observations`): a short piece seen once may be
/// furniture, a long wall seen in many scans rarely is. `min = max = 1` is the [PAPER] update
/// (every unexplained cell to the floor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallDiscount {
    pub min_reliability: f32,
    pub max_reliability: f32,
    pub full_length_m: f64,
    pub full_observations: u32,
}

impl WallDiscount {
    /// No discount: the [PAPER] update.
    pub const NONE: WallDiscount = WallDiscount {
        min_reliability: 1.0,
        max_reliability: 1.0,
        full_length_m: 1.0,
        full_observations: 1,
    };

    /// The reliability `r` of one wall observation.
    pub fn reliability(&self, seg: &FuzzySegment) -> f32 {
        let q_len = (seg.length_m() / self.full_length_m.max(1e-9)).clamp(0.0, 1.0);
        let q_obs = (f64::from(seg.n_observations) / f64::from(self.full_observations.max(1)))
            .clamp(0.0, 1.0);
        let (lo, hi) = (self.min_reliability, self.max_reliability);
        (lo + (hi - lo) * (q_len * q_obs) as f32).clamp(0.0, 1.0)
    }

    /// The first field out of its range, with the reason (the grid and the daemon's config
    /// reader both refuse it).
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        if !(self.min_reliability > 0.0 && self.min_reliability <= 1.0) {
            return Err(("min_reliability", "must be in (0, 1]"));
        }
        if !(self.max_reliability >= self.min_reliability && self.max_reliability <= 1.0) {
            return Err(("max_reliability", "must be in [min_reliability, 1]"));
        }
        if !(self.full_length_m > 0.0 && self.full_length_m.is_finite()) {
            return Err(("full_length_m", "must be a positive number of metres"));
        }
        if self.full_observations == 0 {
            return Err(("full_observations", "must be at least 1 scan"));
        }
        Ok(())
    }
}

impl Default for WallDiscount {
    fn default() -> Self {
        Self {
            min_reliability: 0.3,
            max_reliability: 0.9,
            full_length_m: 3.0,
            full_observations: 5,
        }
    }
}

/// Active-window settings (cost in proportion to the belief's extent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowConfig {
    /// Off: every operation covers the whole grid.
    pub enabled: bool,
    /// A cell is active when `h > floor + active_margin`. 0.1: the graded blur leaves tails a
    /// few hundredths above the floor far from the belief; at 0.02 they kept the window wide
    /// (Intel, derived odometry: median active region 40 → 6984 cells, cycle median
    /// 0.8 → 4.0 ms), at 0.1 the cycle is below the plateau blur's (docs/decisions.md).
    pub active_margin: f32,
    /// A full pass at least every this many scans (0: only when triggered by low reliability
    /// or by a scan none of whose walls matched inside the window). Off by default: a full
    /// pass costs the whole map.
    pub full_pass_every: u32,
    /// A full pass on the next scan when the reliability falls below this.
    pub full_pass_below_reliability: f64,
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            active_margin: 0.1,
            full_pass_every: 0,
            full_pass_below_reliability: 0.7,
        }
    }
}

/// How the grid and its wall table are built from the map.
#[derive(Debug, Clone, PartialEq)]
pub struct GridBuild {
    /// Cell side, metres. [PAPER] 0.10.
    pub cell_size_m: f64,
    /// Border around the map's bounding box, metres. [TCS] 0.3. Border cells stay at the floor.
    pub border_m: f64,
    /// Refuse grids with more cells than this (memory: ~60 B per cell plus the wall table).
    pub max_cells: usize,
    /// Laser maximum range used for visibility, metres (cells farther from a wall than this
    /// never match it). 8 m: a SICK LMS in mm mode.
    pub max_range_m: f64,
    /// Map walls shorter than this are never matched by observations (they still occlude).
    /// 1.0 m: maps built from scans hold a building's walls as fused pieces, many 1–2 m long
    /// (door jambs, pillars, the walls between doors); [TCS]'s 2.0 m, made for hand-drawn
    /// maps, ignores them.
    pub min_wall_length_m: f64,
    /// [ENG] Visibility: a map wall lying on another's line (both endpoints within this
    /// distance, directions within 10°) does not occlude it — one surface drawn twice. Maps
    /// built from scans hold such doubles a few centimetres apart, and exact occlusion then
    /// hid the real wall from the cells in front of it: at the true poses of Freiburg 079, a
    /// quarter of the segments that lie on a map wall were rejected (docs/real-data.md). Hand-
    /// drawn maps have no such pairs, so the default changes nothing there. 0 = [PAPER]
    /// exact occlusion by every other wall. Default 0.15 m.
    pub coplanar_occluder_m: f64,
}

/// Predict: how odometry moves and blurs the belief.
#[derive(Debug, Clone, PartialEq)]
pub struct PredictConfig {
    /// How predict moves the belief (normalisation after each update is always additive,
    /// [TCS]: `1 − H` added to every h and b, so conflict becomes uniform ignorance).
    pub motion: MotionModel,
    /// Odometry is accumulated until its translation reaches this or its rotation
    /// `step_rotation_rad` (then applied in full, never dropped).
    pub step_translation_m: f64,
    pub step_rotation_rad: f64,
    /// Position blur, metres of dilation reach per metre travelled and per radian turned.
    pub blur_per_m: f64,
    pub blur_per_rad: f64,
    /// Length over which the blur's possibility falls by the factor e, metres: a cell of reach
    /// weighs `exp(−cell_size / blur_decay_m)`, independent of the cell size. 2 m: a 0.5 m slip
    /// keeps 0.78, so the belief prefers the odometry's place along a corridor without excluding
    /// a slip. A very large value (1e9; `f64::INFINITY` in code) is the full-strength plateau.
    pub blur_decay_m: f64,
    /// Soft edge of every step's dilation (SE weight at one cell). [TCS] BlurPosBias 0.08.
    pub blur_edge: f32,
    /// Heading core growth per radian turned and per metre travelled; the support grows by
    /// twice as much. 0.3 per radian: real odometry turns 5–20 % wrong ([TCS] ≈ 10°/60° =
    /// 0.17 covers only good encoders).
    pub heading_growth_per_rad: f64,
    pub heading_growth_per_m: f64,
    /// Cells whose heading core is wider than this have no usable heading: per-cell predict
    /// leaves them in place instead of pushing them along an arbitrary centre.
    pub push_max_core_rad: f64,
}

/// Observe and update for one wall segment: the bands, the gate and the rejection reset.
#[derive(Debug, Clone, PartialEq)]
pub struct ObserveConfig {
    /// Slack when fitting the observed segment inside a wall's visible extent, metres.
    pub along_tolerance_m: f64,
    /// Band cross-section: half-widths are `rho_width_scale/2` times the segment's full ρ
    /// widths, plus the cell allowance (`g/2` core, `g/√2` support). 1 = the segment's own
    /// trapezoid [ENG §2.4]; 2 = [TCS], which compares half-distances with full widths.
    pub rho_width_scale: f64,
    /// Observations whose best cell `max h·μ` is below this are skipped as clutter
    /// ([ENG] pitfall 5); 0 disables.
    pub min_consistency: f32,
    /// [ENG] A scan whose observations were all rejected by the gate lowers the reported
    /// reliability to the best of their consistencies (otherwise the untouched belief keeps
    /// reporting its own sharpness): `localized` drops on the first such scan after a kidnap
    /// instead of when the reset comes.
    pub rejected_scans_lower_reliability: bool,
    /// After this many consecutive full-pass scans whose observations were all rejected as
    /// inconsistent with the belief, the belief is reset to ignorance (relocalisation after a
    /// kidnap); 0 disables. 15: after a turn with odometry errors true walls stay inconsistent
    /// with a sharp heading for a few scans; restarting global localization then, in a
    /// building of look-alike corridors, loses more than waiting.
    pub reset_after_rejected_scans: u32,
    /// [ENG] An applied observation moves each cell's sub-cell position, along the normal of
    /// its best-matching wall, onto the observed distance (cells stay inside their square).
    pub snap_offsets: bool,
    /// [ENG] Candidates of one observation in one cell whose heading supports do not overlap
    /// (a segment at the same distance from two perpendicular walls) are alternatives: keep
    /// the one the cell's belief supports best instead of their hull. `false` = [TCS] hull.
    pub disjoint_candidates_pick_best: bool,
    /// [ENG] The along-wall test ([PAPER] "rectangle": the observed segment fits inside the
    /// wall's visible extent from the cell, ± `along_tolerance_m`) relaxed to: at least this
    /// fraction of the segment's length lies on that extent (± the tolerance). LPS segments are
    /// unions over many scans and positions: a wall seen from the corridor and then from inside
    /// a room keeps the part no longer visible, one spanning a door bridges two collinear map
    /// walls, and heading slip while turning stretches the union; the strict test then rejects
    /// the true wall (the office loop lost track on every seed). A long segment still cannot
    /// match a much shorter wall. 1.0 = the strict [PAPER] test; 0.7 (default) tracks as
    /// well as 0.3–0.5 and notices a kidnap sooner (offline: after 54 scans; 0.5: 89, 0.3
    /// held the wrong pose for 839 scans in the bench; strict: 6).
    pub along_min_fraction: f32,
}

/// The estimate: the top region, its box and the localized flag.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateConfig {
    /// Top region threshold. [TCS] CoGThreshold 0.8.
    pub top_threshold: f32,
    /// Boxes extend this many cells beyond the top region's sub-cell positions: ½ for the
    /// cell itself, ½ for the sensor model's cell-size allowance, and one more cell measured
    /// on the simulated office, where the top region runs up to 0.2 m off the truth along the
    /// corridor: default 2 (truth in box 0.89–0.97 → 0.99–1.0 on six seeds of the bench
    /// scenario, errors unchanged; boxes 0.2 m larger on each axis). 1 = the earlier rule.
    pub box_margin_cells: f32,
    /// `localized` needs one hypothesis and `reliability · focus ≥ localized_quality`.
    pub localized_quality: f64,
    /// [ENG] With several hypotheses, the estimate's pose is the best one's (highest peak,
    /// then largest) instead of the centre of gravity of the whole top region ([PAPER]),
    /// which then lies between the places and is no place at all. The box still covers
    /// every hypothesis, and `localized` stays false. On by default.
    pub pose_from_best_hypothesis: bool,
}

/// Parameters of the grid. Defaults are documented per field; sources: [PAPER] = the paper's
/// value, [TCS] = the reference code's, [ENG] = our choice.
#[derive(Debug, Clone, PartialEq)]
pub struct GridConfig {
    /// Building the grid and its wall table.
    pub build: GridBuild,
    /// Cell bias floor. [TCS] 0.01.
    pub bias: f32,
    /// Predict.
    pub predict: PredictConfig,
    pub obs_heading: ObsHeading,
    pub discount: WallDiscount,
    /// Observe and update.
    pub observe: ObserveConfig,
    /// The estimate.
    pub estimate: EstimateConfig,
    pub window: WindowConfig,
    /// Threads of the data-parallel passes (the caller's included); 0 = the machine's
    /// available parallelism. The result is the same, bit for bit, for any count: work is
    /// split into bands of a fixed size and combined in band order.
    pub threads: usize,
    /// The beam observation ([`beams`]): endpoints and free space of a subsample of each
    /// scan's beams against the map.
    pub beams: BeamConfig,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            build: GridBuild {
                cell_size_m: 0.10,
                border_m: 0.30,
                max_cells: 4_000_000,
                max_range_m: 8.0,
                min_wall_length_m: 1.0,
                coplanar_occluder_m: 0.15,
            },
            bias: 0.01,
            predict: PredictConfig {
                motion: MotionModel::PerCell,
                step_translation_m: 0.005,
                step_rotation_rad: 0.25f64.to_radians(),
                blur_per_m: 0.10,
                blur_per_rad: 0.05,
                blur_decay_m: 2.0,
                blur_edge: 0.08,
                heading_growth_per_rad: 0.3,
                heading_growth_per_m: 2.0f64.to_radians(),
                push_max_core_rad: 90f64.to_radians(),
            },
            obs_heading: ObsHeading {
                core_extra_rad: 2f64.to_radians(),
                support_extra_rad: 15f64.to_radians(),
            },
            discount: WallDiscount::default(),
            observe: ObserveConfig {
                along_tolerance_m: 0.5,
                rho_width_scale: 1.0,
                min_consistency: 0.7,
                rejected_scans_lower_reliability: true,
                reset_after_rejected_scans: 15,
                snap_offsets: true,
                disjoint_candidates_pick_best: true,
                along_min_fraction: 0.7,
            },
            estimate: EstimateConfig {
                top_threshold: 0.8,
                box_margin_cells: 2.0,
                localized_quality: 0.5,
                pose_from_best_hypothesis: true,
            },
            window: WindowConfig::default(),
            threads: 0,
            beams: BeamConfig::default(),
        }
    }
}

/// Why a grid could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridBuildError {
    #[error("the grid would have {n_cells} cells, more than the configured maximum {max_cells}")]
    TooManyCells { n_cells: usize, max_cells: usize },
    #[error("the map has no wall")]
    EmptyMap,
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// Prebuilt parts ([`PossibilityGrid::from_parts`]) that do not fit.
    #[error("prebuilt grid parts refused: {0}")]
    InvalidParts(#[from] PartsError),
}

/// What one observation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObserveOutcome {
    /// Applied; `consistency` = max h after the product (before normalisation).
    Applied { consistency: f32, n_cells: u32 },
    /// No cell of the window can explain it (or it is malformed): belief untouched.
    NoCandidate,
    /// Best match below `min_consistency`: skipped as clutter, belief untouched.
    Rejected { consistency: f32 },
}

/// Counters (monotone over the grid's life).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GridStats {
    pub predict_steps: u64,
    pub observations_applied: u64,
    pub observations_rejected: u64,
    pub observations_unmatched: u64,
    pub resets_on_collapse: u64,
    /// Resets to ignorance after `reset_after_rejected_scans` scans of rejected observations.
    pub resets_on_rejection: u64,
    pub full_passes: u64,
    pub window_passes: u64,
}

/// Cells `[c0, c1) × [r0, r1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rect {
    pub c0: usize,
    pub c1: usize,
    pub r0: usize,
    pub r1: usize,
}

impl Rect {
    /// The smallest rectangle holding `acc` (if any) and cell `(c, r)`.
    #[inline]
    fn including(acc: Option<Rect>, c: usize, r: usize) -> Rect {
        match acc {
            None => Rect {
                c0: c,
                c1: c + 1,
                r0: r,
                r1: r + 1,
            },
            Some(a) => Rect {
                c0: a.c0.min(c),
                c1: a.c1.max(c + 1),
                r0: a.r0.min(r),
                r1: a.r1.max(r + 1),
            },
        }
    }

    #[inline]
    fn contains(&self, c: usize, r: usize) -> bool {
        c >= self.c0 && c < self.c1 && r >= self.r0 && r < self.r1
    }
    fn grow(&self, n: usize, within: &Rect) -> Rect {
        Rect {
            c0: self.c0.saturating_sub(n).max(within.c0),
            c1: (self.c1 + n).min(within.c1),
            r0: self.r0.saturating_sub(n).max(within.r0),
            r1: (self.r1 + n).min(within.r1),
        }
    }
    pub fn n_cells(&self) -> usize {
        (self.c1 - self.c0) * (self.r1 - self.r0)
    }
}

/// Structure-of-arrays cell storage.
#[derive(Debug, Clone, Default)]
struct Cells {
    h: Vec<f32>,
    c: Vec<f32>,
    core: Vec<f32>,
    sup: Vec<f32>,
    b: Vec<f32>,
    /// Sub-cell offset of the cell's belief from its centre, in cells, `[-0.5, 0.5]`.
    ox: Vec<f32>,
    oy: Vec<f32>,
}

impl Cells {
    fn new(n: usize, t: HeadingTrap) -> Self {
        Self {
            h: vec![t.h; n],
            c: vec![t.c; n],
            core: vec![t.core; n],
            sup: vec![t.support; n],
            b: vec![t.b; n],
            ox: vec![0.0; n],
            oy: vec![0.0; n],
        }
    }
    #[inline]
    fn get(&self, i: usize) -> HeadingTrap {
        HeadingTrap {
            h: self.h[i],
            c: self.c[i],
            core: self.core[i],
            support: self.sup[i],
            b: self.b[i],
        }
    }
    #[inline]
    fn set(&mut self, i: usize, t: HeadingTrap) {
        self.h[i] = t.h;
        self.c[i] = t.c;
        self.core[i] = t.core;
        self.sup[i] = t.support;
        self.b[i] = t.b;
    }
    #[inline]
    fn set_flat(&mut self, i: usize, v: f32) {
        self.set(i, HeadingTrap::flat(v));
        self.ox[i] = 0.0;
        self.oy[i] = 0.0;
    }
}

/// Rows per band of the data-parallel passes: a tile's height, so that a band of the
/// observation's candidate pass owns whole tiles. Fixed, whatever the thread count, so the
/// result does not depend on it.
const BAND_ROWS: usize = TILE;

/// Below this many cells a pass runs on the calling thread alone: waking the workers costs
/// more than they save (the bands are the same, so is the result).
const PARALLEL_MIN_CELLS: usize = 16 * 1024;

/// Runs `f` on every band `0..n_bands`: on the pool when `parallel`, on the calling thread
/// otherwise (the bands, and so the result, are the same).
fn run_bands(pool: &Workers, parallel: bool, n_bands: usize, f: &(dyn Fn(usize) + Sync)) {
    if parallel {
        pool.run(n_bands, f);
    } else {
        (0..n_bands).for_each(f);
    }
}

/// Whether a pass over `n_cells` cells is worth the pool ([`PARALLEL_MIN_CELLS`]).
fn large(n_cells: usize) -> bool {
    n_cells >= PARALLEL_MIN_CELLS
}

/// [`Cells`] shared by the bands of one [`Workers::run`], each writing its own range.
struct CellsShared {
    h: SharedMut<f32>,
    c: SharedMut<f32>,
    core: SharedMut<f32>,
    sup: SharedMut<f32>,
    b: SharedMut<f32>,
    ox: SharedMut<f32>,
    oy: SharedMut<f32>,
}

impl CellsShared {
    fn new(cells: &mut Cells) -> Self {
        Self {
            h: SharedMut::new(&mut cells.h),
            c: SharedMut::new(&mut cells.c),
            core: SharedMut::new(&mut cells.core),
            sup: SharedMut::new(&mut cells.sup),
            b: SharedMut::new(&mut cells.b),
            ox: SharedMut::new(&mut cells.ox),
            oy: SharedMut::new(&mut cells.oy),
        }
    }
    /// The cells `[a, b)`.
    ///
    /// # Safety
    /// As [`SharedMut::range`]: ranges in use at the same time do not overlap.
    unsafe fn range(&self, a: usize, b: usize) -> CellsMut<'_> {
        CellsMut {
            base: a,
            h: self.h.range(a, b),
            c: self.c.range(a, b),
            core: self.core.range(a, b),
            sup: self.sup.range(a, b),
            b: self.b.range(a, b),
            ox: self.ox.range(a, b),
            oy: self.oy.range(a, b),
        }
    }
}

/// A mutable band of [`Cells`], indexed by global cell index.
struct CellsMut<'a> {
    base: usize,
    h: &'a mut [f32],
    c: &'a mut [f32],
    core: &'a mut [f32],
    sup: &'a mut [f32],
    b: &'a mut [f32],
    ox: &'a mut [f32],
    oy: &'a mut [f32],
}

impl CellsMut<'_> {
    #[inline]
    fn get(&self, i: usize) -> HeadingTrap {
        let k = i - self.base;
        HeadingTrap {
            h: self.h[k],
            c: self.c[k],
            core: self.core[k],
            support: self.sup[k],
            b: self.b[k],
        }
    }
    #[inline]
    fn set(&mut self, i: usize, t: HeadingTrap) {
        let k = i - self.base;
        self.h[k] = t.h;
        self.c[k] = t.c;
        self.core[k] = t.core;
        self.sup[k] = t.support;
        self.b[k] = t.b;
    }
    #[inline]
    fn set_hb(&mut self, i: usize, h: f32, b: f32) {
        let k = i - self.base;
        self.h[k] = h;
        self.b[k] = b;
    }
    /// Writes `t` (offsets 0) into the cells `[a, b)`.
    fn fill(&mut self, a: usize, b: usize, t: HeadingTrap) {
        let (ka, kb) = (a - self.base, b - self.base);
        self.h[ka..kb].fill(t.h);
        self.c[ka..kb].fill(t.c);
        self.core[ka..kb].fill(t.core);
        self.sup[ka..kb].fill(t.support);
        self.b[ka..kb].fill(t.b);
        self.ox[ka..kb].fill(0.0);
        self.oy[ka..kb].fill(0.0);
    }
    /// Height `h` with no heading information (offsets kept).
    #[inline]
    fn flatten_at(&mut self, i: usize, h: f32) {
        let k = i - self.base;
        self.h[k] = h;
        self.b[k] = h;
        self.core[k] = TAU;
        self.sup[k] = TAU;
        self.c[k] = 0.0;
    }
}

/// One connected component being summarised.
#[derive(Debug, Clone, Copy, Default)]
struct Comp {
    sw: f64,
    sx: f64,
    sy: f64,
    sc: f64,
    ss: f64,
    peak: f32,
    n: u32,
    x0: f64,
    x1: f64,
    y0: f64,
    y1: f64,
    first: u32,
}

/// Where the cells are: the grid's size, cell side and origin.
#[derive(Debug, Clone)]
struct Geometry {
    width: usize,
    height: usize,
    g: f64,
    origin_x_m: f64,
    origin_y_m: f64,
    /// Cells whose centre lies inside the map's bounding box (the rest is border, at floor).
    inner: Rect,
    map_area_m2: f64,
}

/// What the map gives the sensor models: its wall table, distance field and uncertainty.
#[derive(Debug, Clone)]
struct MapModel {
    /// The map's declared wall uncertainty ([`Map::uncertainty_m`]), metres.
    uncertainty_m: f64,
    /// Per table wall, how far that uncertainty may turn it (full width, radians): a wall of
    /// length L whose ends may each be u off turns by up to ±atan(2u / L).
    wall_turn_rad: Vec<f32>,
    walls: WallTable,
    /// Distance to the nearest wall (beam observation).
    field: DistanceField,
    /// The field with the map's non-wall points added, for the beams' endpoints (`None`: the
    /// map has none, and the endpoints use `field`).
    endpoint_field: Option<DistanceField>,
}

/// Scratch of the wall observation (sized at construction).
#[derive(Debug, Clone)]
struct ObserveScratch {
    /// Best candidate of the union: its μ, the normal direction β towards its wall and the
    /// sub-cell offset along β (cells) that puts the cell's belief at the observed distance.
    s_mu: Vec<f32>,
    s_beta: Vec<f32>,
    s_snap: Vec<f32>,
    stamp: Vec<u32>,
    epoch: u32,
    touched: Vec<u32>,
    /// Per tile of the wall table: some cell of the window above the floor (observe).
    tile_live: Vec<bool>,
    /// Per band of tile rows: the cells the band touched (capacity: the band's cells) and its
    /// floor candidates and dead tiles (observe's parallel candidate pass).
    band_touched: Vec<Vec<u32>>,
    band_results: Vec<(usize, bool)>,
    /// Per band of tile rows: the maxima of the update's product (h, b, and h discounted).
    band_maxima: Vec<(f32, f32, f32)>,
}

/// Per-row state of the passes.
#[derive(Debug, Clone)]
struct RowState {
    /// Per row: some cell above the floor (dilation skips floor rows).
    row_active: Vec<bool>,
    /// Per band of rows, the rows the in-place dilation reads.
    dilate_bands: Vec<predict::DilateBand>,
    /// Per row: the value at which the front buffer's window part of that row is entirely
    /// flat (offsets 0), or NaN. Lets an update skip rows that are already at the new floor.
    row_floor: Vec<f32>,
}

/// Connected components of the top region (the hypotheses).
#[derive(Debug, Clone)]
struct Components {
    // Connected components.
    stamp: Vec<u32>,
    epoch: u32,
    stack: Vec<u32>,
    list: Vec<Comp>,
}

/// The beam observation's scratch and when it was last applied.
#[derive(Debug, Clone)]
struct BeamState {
    scratch: beams::BeamScratch,
    /// Per band of rows, the beam evaluation's partial results.
    bands: Vec<beams::BeamBand>,
    /// Motion since the beam observation was last applied (infinite after a reset).
    travel_m: f64,
    turn_rad: f64,
    /// How well the belief's best pose explained the last applied beam observation, in
    /// `[0, 1]` (1 until one is applied, and after a reset or a set pose).
    consistency: f32,
}

/// The window the operations cover, and the floor outside it.
#[derive(Debug, Clone)]
struct WindowState {
    window: Rect,
    active: Option<Rect>,
    /// Logical value of every cell outside the window (they are stored at `bias`).
    floor_h: f32,
    force_full: bool,
    scans_since_full: u32,
    full_this_scan: bool,
}

/// Odometry not yet applied, and the blur budget.
#[derive(Debug, Clone)]
struct MotionState {
    pending: Displacement,
    blur_acc_cells: f64,
    heading_ref_rad: f64,
}

/// The current scan's observation counts and consistencies.
#[derive(Debug, Clone)]
struct ScanTally {
    /// Minimum consistency `H − B` of the observations of the current scan.
    consistency: Option<f32>,
    last_shift: f32,
    attempted: u32,
    applied: u32,
    rejected: u32,
    /// Best consistency among the current scan's rejected observations.
    rejected_best: f32,
    /// Consecutive scans whose observations were all rejected or unmatched.
    scans_all_rejected: u32,
}

/// The possibility grid (see the module docs).
#[derive(Debug, Clone)]
pub struct PossibilityGrid {
    cfg: GridConfig,
    geom: Geometry,
    model: MapModel,
    front: Cells,
    back: Cells,
    /// Observation scratch: the per-cell union S, then the product result, and the cells'
    /// sub-cell offsets before the window is overwritten.
    scratch: Cells,
    obs: ObserveScratch,
    rows: RowState,
    comp: Components,
    beams: BeamState,
    view: WindowState,
    motion: MotionState,
    tally: ScanTally,
    stats: GridStats,
    /// The threads of the data-parallel passes ([`GridConfig::threads`]).
    pool: Workers,
}

/// A [`GridBuildError::InvalidParameter`] for `name`.
fn invalid(name: &'static str, reason: &str) -> GridBuildError {
    GridBuildError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

/// Checks the parameters that do not depend on the map.
fn check_config(cfg: &GridConfig) -> Result<(), GridBuildError> {
    if !(cfg.build.cell_size_m > 0.001 && cfg.build.cell_size_m.is_finite()) {
        return Err(invalid("cell_size_m", "must be a finite size above 1 mm"));
    }
    if !(cfg.build.border_m >= 0.0 && cfg.build.border_m.is_finite()) {
        return Err(invalid("border_m", "must be finite and non-negative"));
    }
    if !(cfg.build.max_range_m > 0.0 && cfg.build.max_range_m.is_finite()) {
        return Err(invalid("max_range_m", "must be positive"));
    }
    if !(cfg.build.coplanar_occluder_m >= 0.0 && cfg.build.coplanar_occluder_m.is_finite()) {
        return Err(invalid("coplanar_occluder_m", "must be finite and >= 0"));
    }
    if !(cfg.bias > 0.0 && cfg.bias < 0.5) {
        return Err(invalid("bias", "must be in (0, 0.5)"));
    }
    if !(cfg.estimate.top_threshold > cfg.bias && cfg.estimate.top_threshold < 1.0) {
        return Err(invalid("top_threshold", "must be in (bias, 1)"));
    }
    if cfg.predict.blur_decay_m.is_nan() || cfg.predict.blur_decay_m <= 0.0 {
        return Err(invalid(
            "blur_decay_m",
            "must be > 0 (inf: the full-strength plateau)",
        ));
    }
    if !(cfg.predict.blur_edge >= 0.0 && cfg.predict.blur_edge < 1.0) {
        return Err(invalid("blur_edge", "must be in [0, 1)"));
    }
    if let Err((field, reason)) = cfg.discount.validate() {
        return Err(GridBuildError::InvalidParameter {
            name: "discount",
            reason: format!("{field} {reason}"),
        });
    }
    Ok(())
}

/// The grid's geometry over `map`: the map's bounding box plus the border, in cells of
/// `cfg.build.cell_size_m`, and the cells whose centres lie inside the box. Refuses grids over
/// `cfg.build.max_cells` cells or wider than the wall table can index.
fn grid_layout(map: &Map, cfg: &GridConfig) -> Result<(Layout, Rect), GridBuildError> {
    let g = cfg.build.cell_size_m;
    let b = map.bounds();
    // Counted in f64 and checked before any cast: a huge or non-finite extent must not
    // saturate (`as usize`) and wrap (`+ 1`) into a small count that passes the cap.
    let side = |extent_m: f64| -> Option<usize> {
        let cells = ((extent_m + 2.0 * cfg.build.border_m) / g).ceil();
        // Below 2^40 the cast is exact and the `+ 1` cannot wrap.
        (cells.is_finite() && cells >= 0.0 && cells < (1u64 << 40) as f64)
            .then(|| cells as usize + 1)
    };
    let too_many = |n_cells: usize| GridBuildError::TooManyCells {
        n_cells,
        max_cells: cfg.build.max_cells,
    };
    let (Some(width), Some(height)) = (side(b.width_m()), side(b.height_m())) else {
        return Err(too_many(usize::MAX));
    };
    let n = width.checked_mul(height).ok_or(too_many(usize::MAX))?;
    if n > cfg.build.max_cells {
        return Err(too_many(n));
    }
    if width >= (SIDE_BIT as usize) || height >= (SIDE_BIT as usize) {
        return Err(invalid(
            "cell_size_m",
            "the grid would be wider than 32767 cells",
        ));
    }
    let origin_x_m = b.min_x_m - cfg.build.border_m;
    let origin_y_m = b.min_y_m - cfg.build.border_m;
    let first_in = |o: f64, m: f64| ((m - o) / g - 1e-9).ceil().max(0.0) as usize;
    let c0 = first_in(origin_x_m, b.min_x_m);
    let r0 = first_in(origin_y_m, b.min_y_m);
    // The 1e-9 keeps a wall exactly on a cell centre inside despite rounding.
    let c1 = (((b.max_x_m - origin_x_m) / g + 1e-9).floor() as usize + 1).min(width);
    let r1 = (((b.max_y_m - origin_y_m) / g + 1e-9).floor() as usize + 1).min(height);
    let layout = Layout {
        width,
        height,
        cell_m: g,
        origin_x_m,
        origin_y_m,
        inner: (c0, c1, r0, r1),
    };
    Ok((layout, Rect { c0, c1, r0, r1 }))
}

/// Per table wall, how far the map's wall uncertainty may turn it (full width, radians): a
/// wall of length L whose ends may each be u off turns by up to ±atan(2u / L).
fn wall_turns(walls: &WallTable, map_uncertainty_m: f64) -> Vec<f32> {
    walls
        .walls
        .iter()
        .map(|w| {
            if map_uncertainty_m > 0.0 {
                2.0 * (2.0 * map_uncertainty_m as f32 / w.length_m).atan()
            } else {
                0.0
            }
        })
        .collect()
}

/// The beam observation's distance field over `map`, at the lattice that suits cells of `g`.
fn beam_field(
    map: &Map,
    g: f64,
    source: parts::FieldSource<'_>,
) -> Result<DistanceField, GridBuildError> {
    let field_res = DistanceField::resolution_for(g);
    // Outer `?`: the lattice is too large; the inner result: parts that do not fill it.
    source.field(map, field_res).ok_or_else(|| {
        invalid(
            "cell_size_m",
            &format!(
                "the beam observation's distance field ({} m lattice over the map + 2.55 m) \
                 would hold more than {} points",
                field_res,
                beams::MAX_FIELD_POINTS
            ),
        )
    })?
}

impl PossibilityGrid {
    /// Builds the grid for `map`: geometry, cell–wall table, total ignorance.
    pub fn new(map: &Map, cfg: &GridConfig) -> Result<Self, GridBuildError> {
        Self::construct(map, cfg, parts::Source::Build(&BuildProgress::new()))
    }

    /// [`PossibilityGrid::new`] with the table and the field from `source`.
    fn construct(
        map: &Map,
        cfg: &GridConfig,
        source: parts::Source<'_>,
    ) -> Result<Self, GridBuildError> {
        if map.walls.is_empty() {
            return Err(GridBuildError::EmptyMap);
        }
        check_config(cfg)?;
        let (layout, inner) = grid_layout(map, cfg)?;
        let (width, height, g) = (layout.width, layout.height, layout.cell_m);
        // `grid_layout` checked that this product does not overflow.
        let n = width * height;
        let pool = Workers::new(cfg.threads).map_err(|e| invalid("threads", &e.to_string()))?;
        let (walls, field_source) = source.table(map, &layout, cfg, &pool)?;
        let map_uncertainty_m = if map.uncertainty_m.is_finite() {
            map.uncertainty_m.max(0.0)
        } else {
            0.0
        };
        let wall_turn_rad = wall_turns(&walls, map_uncertainty_m);
        let field = beam_field(map, g, field_source)?;
        let b = map.bounds();
        let flat = HeadingTrap::flat(cfg.bias);
        let (tiles_x, tiles_y) = (walls.tiles_x, walls.tiles_y);
        let mut grid = PossibilityGrid {
            cfg: cfg.clone(),
            geom: Geometry {
                width,
                height,
                g,
                origin_x_m: layout.origin_x_m,
                origin_y_m: layout.origin_y_m,
                inner,
                map_area_m2: (b.width_m() * b.height_m()).max(g * g),
            },
            model: MapModel {
                uncertainty_m: map_uncertainty_m,
                wall_turn_rad,
                walls,
                endpoint_field: field.with_points(map),
                field,
            },
            front: Cells::new(n, flat),
            back: Cells::new(n, flat),
            scratch: Cells::new(n, flat),
            obs: ObserveScratch {
                s_mu: vec![0.0; n],
                s_beta: vec![0.0; n],
                s_snap: vec![0.0; n],
                stamp: vec![0; n],
                epoch: 0,
                touched: Vec::with_capacity(n),
                tile_live: vec![false; tiles_x * tiles_y],
                band_touched: (0..tiles_y)
                    .map(|_| Vec::with_capacity(TILE * width))
                    .collect(),
                band_results: vec![(0, false); tiles_y],
                band_maxima: vec![(0.0, 0.0, 0.0); tiles_y],
            },
            rows: RowState {
                row_active: vec![false; height],
                dilate_bands: (0..height.div_ceil(BAND_ROWS))
                    .map(|_| predict::DilateBand::with_width(width))
                    .collect(),
                row_floor: vec![f32::NAN; height],
            },
            comp: Components {
                stamp: vec![0; n],
                epoch: 0,
                stack: Vec::with_capacity(n),
                list: Vec::with_capacity(4096),
            },
            beams: BeamState {
                scratch: beams::BeamScratch::new(&cfg.beams, map_uncertainty_m),
                bands: (0..height.div_ceil(BAND_ROWS))
                    .map(|_| beams::BeamBand::new(&cfg.beams))
                    .collect(),
                travel_m: f64::INFINITY,
                turn_rad: f64::INFINITY,
                consistency: 1.0,
            },
            view: WindowState {
                window: inner,
                active: Some(inner),
                floor_h: cfg.bias,
                force_full: true,
                scans_since_full: 0,
                full_this_scan: true,
            },
            motion: MotionState {
                pending: Displacement::ZERO,
                blur_acc_cells: 0.0,
                heading_ref_rad: 0.0,
            },
            tally: ScanTally {
                consistency: None,
                last_shift: 0.0,
                attempted: 0,
                applied: 0,
                rejected: 0,
                rejected_best: 0.0,
                scans_all_rejected: 0,
            },
            stats: GridStats::default(),
            pool,
        };
        grid.reset_ignorance();
        Ok(grid)
    }

    // ----- accessors -----

    pub fn width(&self) -> usize {
        self.geom.width
    }
    pub fn height(&self) -> usize {
        self.geom.height
    }
    pub fn cell_size_m(&self) -> f64 {
        self.geom.g
    }
    /// World x of the **centre** of cell (0, 0).
    pub fn origin_x_m(&self) -> f64 {
        self.geom.origin_x_m
    }
    pub fn origin_y_m(&self) -> f64 {
        self.geom.origin_y_m
    }
    /// Heights `h`, index `row·width + col`, row along +y. Cells outside the active window are
    /// stored at the bias; their logical value is [`PossibilityGrid::floor_height`].
    pub fn heights(&self) -> &[f32] {
        &self.front.h
    }
    /// Heading centres, radians in `[0, 2π)`.
    pub fn centres_rad(&self) -> &[f32] {
        &self.front.c
    }
    /// Full core widths, radians.
    pub fn cores_rad(&self) -> &[f32] {
        &self.front.core
    }
    /// Full support widths, radians.
    pub fn supports_rad(&self) -> &[f32] {
        &self.front.sup
    }
    pub fn biases(&self) -> &[f32] {
        &self.front.b
    }
    /// The value of every cell outside the active window.
    pub fn floor_height(&self) -> f32 {
        self.view.floor_h
    }
    /// The cells processed by the current scan.
    pub fn window(&self) -> Rect {
        self.view.window
    }
    /// Cells whose centres lie inside the map's bounds.
    pub fn inner(&self) -> Rect {
        self.geom.inner
    }
    pub fn config(&self) -> &GridConfig {
        &self.cfg
    }
    pub fn stats(&self) -> GridStats {
        self.stats
    }
    /// The precomputed cell–wall table.
    pub fn wall_table(&self) -> &WallTable {
        &self.model.walls
    }
    /// Odometry accumulated but not yet applied.
    pub fn pending(&self) -> Displacement {
        self.motion.pending
    }
    /// The trapezoid of cell `(col, row)` (logical value: the floor outside the window).
    pub fn cell(&self, col: usize, row: usize) -> HeadingTrap {
        if self.view.window.contains(col, row) {
            self.front.get(row * self.geom.width + col)
        } else {
            HeadingTrap::flat(self.view.floor_h)
        }
    }
    /// World centre of cell `(col, row)`.
    pub fn cell_centre(&self, col: usize, row: usize) -> (f64, f64) {
        (
            self.geom.origin_x_m + col as f64 * self.geom.g,
            self.geom.origin_y_m + row as f64 * self.geom.g,
        )
    }
    /// The cell containing world point `(x, y)`, if it is on the grid.
    pub fn cell_at(&self, x_m: f64, y_m: f64) -> Option<(usize, usize)> {
        let c = ((x_m - self.geom.origin_x_m) / self.geom.g).round();
        let r = ((y_m - self.geom.origin_y_m) / self.geom.g).round();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.geom.width && (r as usize) < self.geom.height)
            .then_some((c as usize, r as usize))
    }

    // ----- state changes -----

    /// Total ignorance (G0 = 1 everywhere inside the map).
    pub fn reset_ignorance(&mut self) {
        self.rows.row_floor.fill(f32::NAN);
        self.beams.travel_m = f64::INFINITY;
        self.beams.consistency = 1.0;
        let ign = HeadingTrap::ignorance(self.cfg.bias);
        let inner = self.geom.inner;
        self.fill_all_outside(self.cfg.bias);
        for r in inner.r0..inner.r1 {
            for c in inner.c0..inner.c1 {
                let i = r * self.geom.width + c;
                for cells in [&mut self.front, &mut self.back] {
                    cells.set(i, ign);
                    cells.ox[i] = 0.0;
                    cells.oy[i] = 0.0;
                }
            }
        }
        self.view.window = inner;
        self.view.active = Some(inner);
        self.view.floor_h = self.cfg.bias;
        self.motion.pending = Displacement::ZERO;
        self.motion.blur_acc_cells = 0.0;
        self.view.force_full = true;
        self.tally.consistency = None;
        self.tally.last_shift = 0.0;
    }

    /// Writes `v` (flat) into every cell of both buffers (construction and resets only).
    fn fill_all_outside(&mut self, v: f32) {
        for cells in [&mut self.front, &mut self.back] {
            cells.h.fill(v);
            cells.b.fill(v);
            cells.c.fill(0.0);
            cells.core.fill(TAU);
            cells.sup.fill(TAU);
            cells.ox.fill(0.0);
            cells.oy.fill(0.0);
        }
    }

    /// A known start [TCS `initialiseMap`]: `h = 1` in the box of half-size `half_xy_m`, falling
    /// as `1 − distance` (metres) outside; heading core `2·half_heading_rad`, support core + 90°.
    pub fn set_pose(
        &mut self,
        x_m: f64,
        y_m: f64,
        heading_rad: f64,
        half_xy_m: f64,
        half_heading_rad: f64,
    ) {
        self.rows.row_floor.fill(f32::NAN);
        self.tally.scans_all_rejected = 0;
        let bias = self.cfg.bias;
        self.fill_all_outside(bias);
        let core = (2.0 * half_heading_rad).min(std::f64::consts::TAU) as f32;
        let support = (core + std::f32::consts::FRAC_PI_2).min(TAU);
        let c = trapezoid::wrap_positive(heading_rad as f32);
        let inner = self.geom.inner;
        let mut act: Option<Rect> = None;
        for r in inner.r0..inner.r1 {
            for col in inner.c0..inner.c1 {
                let (cx, cy) = self.cell_centre(col, r);
                let dx = ((cx - x_m).abs() - half_xy_m).max(0.0);
                let dy = ((cy - y_m).abs() - half_xy_m).max(0.0);
                let h = (1.0 - dx.hypot(dy)) as f32;
                let i = r * self.geom.width + col;
                let t = HeadingTrap {
                    h: h.max(bias),
                    c,
                    core,
                    support,
                    b: bias,
                }
                .clamped(bias);
                self.front.set(i, t);
                self.back.set(i, t);
                if t.h > bias {
                    act = Some(Rect::including(act, col, r));
                }
            }
        }
        self.view.window = inner;
        self.view.active = act.or(Some(inner));
        self.view.floor_h = bias;
        self.motion.pending = Displacement::ZERO;
        self.motion.blur_acc_cells = 0.0;
        self.motion.heading_ref_rad = heading_rad;
        // A given pose is a prior, not a view: the beams wait for motion as after any
        // application (a standing robot's one view collapsed the ±σ box onto whatever fitted
        // best, 0.2 m along the office corridor; after a reset they apply at once).
        self.beams.travel_m = 0.0;
        self.beams.turn_rad = 0.0;
        self.beams.consistency = 1.0;
        self.view.force_full = true;
        self.tally.consistency = None;
    }
}

#[cfg(test)]
mod tests;
