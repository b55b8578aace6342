//! The `Localizer` facade: one owner of the perception state and the grid, one call per input.
//! The public signatures below are the contract that the daemon, the bench and the offline
//! evaluation are written against: keep them.

use crate::geometry::{Point2, Pose2};
use crate::grid::{
    BuildProgress, GridBuildError, GridConfig, GridParts, GridStats, ObserveOutcome, PartsError,
    PossibilityGrid,
};
use crate::lps::{LocalPerceptualState, LpsConfig};
use crate::map::Map;
use crate::odometry::Displacement;
use crate::registration::{OdometryPrior, Registrar, Registration, RegistrationConfig};
use crate::scan::{LaserMount, Scan};
use crate::segment::{ExtractorConfig, FuzzySegment, SegmentExtractor};

/// Largest accepted [`GridConfig::max_cells`] (2^24 ≈ 16.8 M cells, about 1.9 GB of grid
/// state at [`GRID_BYTES_PER_CELL`]).
pub const MAX_CELLS_LIMIT: usize = 1 << 24;

/// Bytes of grid state per cell: two belief buffers of 7 `f32`, 10 `f32` of scratch, five
/// `u32` stamps and work lists (the fifth: the bands' touched lists; see
/// `PossibilityGrid::new`).
pub const GRID_BYTES_PER_CELL: u64 = 2 * 7 * 4 + 10 * 4 + 5 * 4;

/// Bytes a localizer holds whatever the map: component and work lists, extractor and LPS
/// buffers, vector growth slack (measured: about 1.6 MB on the office map).
pub const FIXED_BYTES: u64 = 2 << 20;

/// Bytes per record of the cell–wall table (cell within its tile and side, quantised visible
/// extent; distance and foot are computed from the cell).
pub const WALL_RECORD_BYTES: u64 = 2 + 2 * 2;

/// Bytes per (tile, wall) group of the cell–wall table (wall, record range, distance range).
pub const WALL_GROUP_BYTES: u64 = 20;

/// What a localizer would allocate, estimated from the map and the configuration alone
/// (nothing is allocated to compute it). The wall-table figure is an upper bound: every cell
/// within `max_range_m` of a wall, before visibility prunes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MemoryEstimate {
    pub n_cells: u64,
    pub grid_bytes: u64,
    pub wall_records: u64,
    pub wall_table_bytes: u64,
    pub lps_bytes: u64,
    pub total_bytes: u64,
}

impl std::fmt::Display for MemoryEstimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mb = |b: u64| b as f64 / (1u64 << 20) as f64;
        write!(
            f,
            "about {:.0} MB (grid {} cells: {:.0} MB; cell–wall table up to {} records: {:.0} MB)",
            mb(self.total_bytes),
            self.n_cells,
            mb(self.grid_bytes),
            self.wall_records,
            mb(self.wall_table_bytes)
        )
    }
}

/// Most hypotheses reported in an [`Estimate`].
pub const MAX_HYPOTHESES: usize = 8;

/// Room for one scan's fresh segments (a 361-beam scan yields a few dozen).
const SEGMENTS_PER_SCAN: usize = 256;

/// Room for the registration's candidate pairs (each fresh segment pairs with the few carried
/// lines within its gates).
const REGISTRATION_PAIRS: usize = 1024;

/// Everything the localizer needs besides the map. Algorithm parameters have documented
/// defaults; the laser mounting pose is a deployment fact and must be given.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizerConfig {
    pub laser_mount: LaserMount,
    /// Scan → fuzzy segments (breakpoints, IEPF, orthogonal fit, uncertainty).
    pub extractor: ExtractorConfig,
    /// The local perceptual state (odometry, matching, fusion, cleaning, wall filter).
    pub lps: LpsConfig,
    /// The odometry increment corrected by the scan's segments against the LPS.
    pub registration: RegistrationConfig,
    /// The possibility grid (predict, observe, update, estimate).
    pub grid: GridConfig,
    /// A single odometry message moving more than this is rejected as absurd (metres,
    /// radians). Defaults 2 m and 60° [TCS motion gating].
    pub max_odometry_jump_m: f64,
    pub max_odometry_jump_rad: f64,
    /// Wall segments not re-observed for more than this many scans are kept in the LPS but
    /// not fed to the grid (they carry the odometry error since they were last seen).
    /// Default 0: only segments seen in the current scan.
    pub max_scans_since_seen: u32,
    /// A pose given from outside ([`Localizer::set_pose`]: an operator, a state file) is a
    /// prior, not a measurement: the estimate is not reported localized until this many
    /// consecutive scans confirmed it (at least two observations applied, more applied than
    /// rejected), and the same number of consecutive contradicting scans (more observations
    /// rejected than applied) drop it: the belief goes back to ignorance. Default 5 (1 s of a
    /// 5 Hz laser) [ENG]; 0 = a prior is trusted at once.
    pub prior_confirm_scans: u32,
}

impl LocalizerConfig {
    /// The documented defaults of every stage, for a laser mounted at `laser_mount`.
    pub fn new(laser_mount: LaserMount) -> Self {
        Self {
            laser_mount,
            extractor: ExtractorConfig::default(),
            lps: LpsConfig::default(),
            registration: RegistrationConfig::default(),
            grid: GridConfig::default(),
            max_odometry_jump_m: 2.0,
            // 60°, written as the degrees a config states it in (π/3 is one ulp more).
            max_odometry_jump_rad: 60f64.to_radians(),
            max_scans_since_seen: 0,
            prior_confirm_scans: 5,
        }
    }
}

/// One mode of the belief: a connected component of the top region.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hypothesis {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    pub box_min_x_m: f64,
    pub box_min_y_m: f64,
    pub box_max_x_m: f64,
    pub box_max_y_m: f64,
    /// Highest cell possibility in the component (before normalisation).
    pub peak: f64,
    pub n_cells: u32,
}

/// The localizer's output after each cycle.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Estimate {
    /// Centre of gravity of the top region and its circular-mean heading (world frame).
    pub pose: Pose2,
    /// α-cut width of the heading at the estimate, radians.
    pub heading_width_rad: f64,
    /// Bounding box of the top region.
    pub box_min_x_m: f64,
    pub box_min_y_m: f64,
    pub box_max_x_m: f64,
    pub box_max_y_m: f64,
    /// `max h − max b` before normalisation: how much the last observation left of the belief's
    /// peak above its floor (1 = no conflict).
    pub reliability: f64,
    /// `1 − box area / map area`.
    pub focus: f64,
    /// One mode and high reliability.
    pub localized: bool,
    /// Modes sorted by peak, best first, at most [`MAX_HYPOTHESES`].
    pub hypotheses: Vec<Hypothesis>,
}

/// What one [`Localizer::handle_scan`] did (cheap to copy; the estimate is read by reference).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ScanSummary {
    pub n_segments_extracted: u32,
    pub n_segments_lps: u32,
    pub n_segments_observed: u32,
    /// True when there was no usable segment and the belief was only predicted.
    pub only_predicted: bool,
    /// Observations skipped as clutter (best match below `min_consistency`) or unmatched.
    pub n_segments_rejected: u32,
    /// What the beam observation did.
    pub beams: crate::grid::BeamOutcome,
    /// The odometry increment since the last scan, as received (robot frame at that scan).
    pub odometry: Displacement,
    /// The increment the LPS and the grid were moved by: the received one corrected by the
    /// registration (`odometry ∘ correction`), or the received one.
    pub applied_increment: Displacement,
    /// What the scan-to-LPS registration found (the correction applied to the odometry).
    pub registration: Registration,
}

/// Counters over the localizer's life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LocalizerStats {
    pub scans: u64,
    pub scans_only_predicted: u64,
    pub odometry_accepted: u64,
    /// Absurd odometry messages (NaN, jumps): rejected, the belief untouched.
    pub odometry_rejected: u64,
    /// Scans whose odometry increment the registration corrected.
    pub odometry_corrected: u64,
    /// Scans whose accumulated odometry the LPS refused as not finite (it was cleared). A long
    /// gap between scans only widens the LPS.
    pub lps_resets: u64,
    /// Priors (set poses) confirmed by the observations, and dropped as contradicted.
    pub priors_confirmed: u64,
    pub priors_dropped: u64,
    pub grid: GridStats,
}

/// Why a localizer could not be built (e.g. the map's grid exceeds the configured cell cap).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalizerBuildError {
    #[error("the grid would have {n_cells} cells, more than the configured maximum {max_cells}")]
    TooManyCells { n_cells: usize, max_cells: usize },
    #[error("the map has no wall")]
    EmptyMap,
    /// A map built in code that the loader would have refused (see [`Map::validate`]).
    #[error("invalid map: {entry}: {reason}")]
    InvalidMap { entry: String, reason: String },
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// Prebuilt grid parts ([`Localizer::from_parts`]) that do not fit the map and the
    /// configuration, or break an invariant of the build.
    #[error("prebuilt grid parts refused: {0}")]
    InvalidParts(PartsError),
}

impl From<GridBuildError> for LocalizerBuildError {
    fn from(e: GridBuildError) -> Self {
        match e {
            GridBuildError::TooManyCells { n_cells, max_cells } => {
                Self::TooManyCells { n_cells, max_cells }
            }
            GridBuildError::EmptyMap => Self::EmptyMap,
            GridBuildError::InvalidParameter { name, reason } => {
                Self::InvalidParameter { name, reason }
            }
            GridBuildError::InvalidParts(e) => Self::InvalidParts(e),
        }
    }
}

/// Why an odometry displacement was rejected (the belief is left untouched).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum OdometryRejected {
    #[error("odometry is not finite")]
    NotFinite,
    #[error(
        "odometry jump too large: {} m, {} rad",
        short(*translation_m),
        short(*rotation_rad)
    )]
    TooLarge {
        translation_m: f64,
        rotation_rad: f64,
    },
}

/// A number for a message: 2 decimals when it reads well, else 4 significant digits in
/// exponent form (a refusal of 1e300 must not print 300 digits).
fn short(v: f64) -> String {
    if v.is_finite() && v.abs() < 1e6 {
        format!("{v:.2}")
    } else {
        format!("{v:.3e}")
    }
}

/// Why a pose could not be set.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SetPoseError {
    #[error("pose ({}, {}) is outside the map", short(*x_m), short(*y_m))]
    OutsideMap { x_m: f64, y_m: f64 },
    #[error("pose or uncertainty is not finite or not positive")]
    Invalid,
}

/// The localizer: one owner of the perception state and the grid, one call per input.
/// Deterministic (same inputs, same outputs, bit for bit) and allocation-free per scan once
/// built (all buffers are sized at construction).
#[derive(Debug)]
pub struct Localizer {
    map: Map,
    config: LocalizerConfig,
    estimate: Estimate,
    extractor: SegmentExtractor,
    lps: LocalPerceptualState,
    registrar: Registrar,
    grid: PossibilityGrid,
    segments: Vec<FuzzySegment>,
    observe_buf: Vec<FuzzySegment>,
    /// Odometry accumulated since the last scan (robot frame at the last scan).
    since_scan: Displacement,
    stats: LocalizerStats,
    /// A set pose not yet confirmed by the observations (see
    /// [`LocalizerConfig::prior_confirm_scans`]).
    prior: Option<PriorCheck>,
}

/// Progress of the confirmation of a prior.
#[derive(Debug, Clone, Copy)]
struct PriorCheck {
    confirmed_in_row: u32,
    contradicted_in_row: u32,
    /// The grid's reset count when the prior was set: a reset since leaves nothing of it.
    grid_resets: u64,
}

fn grid_resets(s: &GridStats) -> u64 {
    s.resets_on_collapse + s.resets_on_rejection
}

impl Localizer {
    pub fn new(map: Map, config: LocalizerConfig) -> Result<Localizer, LocalizerBuildError> {
        Self::with_grid(map, config, PossibilityGrid::new)
    }

    /// [`Localizer::new`], counting the grid's construction in `progress` as it goes (for a
    /// thread that shows it while this one builds).
    pub fn new_with_progress(
        map: Map,
        config: LocalizerConfig,
        progress: &BuildProgress,
    ) -> Result<Localizer, LocalizerBuildError> {
        Self::with_grid(map, config, |m, c| {
            PossibilityGrid::new_with_progress(m, c, progress)
        })
    }

    /// The localizer of [`Localizer::new`], with the grid's table and field taken from `parts`
    /// (of [`PossibilityGrid::parts`] for the same map and grid configuration) instead of
    /// being built: the same localizer, bit for bit. Parts that do not fit are refused
    /// ([`LocalizerBuildError::InvalidParts`]).
    pub fn from_parts(
        map: Map,
        config: LocalizerConfig,
        parts: GridParts,
    ) -> Result<Localizer, LocalizerBuildError> {
        Self::with_grid(map, config, |m, c| PossibilityGrid::from_parts(m, c, parts))
    }

    /// Checks the map and the configuration, then makes the grid with `make_grid`.
    fn with_grid(
        map: Map,
        config: LocalizerConfig,
        make_grid: impl FnOnce(&Map, &GridConfig) -> Result<PossibilityGrid, GridBuildError>,
    ) -> Result<Localizer, LocalizerBuildError> {
        if map.walls.is_empty() {
            return Err(LocalizerBuildError::EmptyMap);
        }
        map.validate(&map.name)
            .map_err(|e| LocalizerBuildError::InvalidMap {
                entry: e.entry.unwrap_or_default(),
                reason: e.reason,
            })?;
        config
            .extractor
            .validate()
            .map_err(|e| LocalizerBuildError::InvalidParameter {
                name: e.name,
                reason: e.reason,
            })?;
        if !(config.max_odometry_jump_m > 0.0 && config.max_odometry_jump_rad > 0.0) {
            return Err(LocalizerBuildError::InvalidParameter {
                name: "max_odometry_jump_m/rad",
                reason: "must be positive".into(),
            });
        }
        config
            .lps
            .validate()
            .map_err(|e| LocalizerBuildError::InvalidParameter {
                name: e.name,
                reason: e.reason,
            })?;
        config
            .registration
            .validate()
            .map_err(|e| LocalizerBuildError::InvalidParameter {
                name: e.name,
                reason: e.reason,
            })?;
        if config.grid.build.max_cells > MAX_CELLS_LIMIT {
            return Err(LocalizerBuildError::InvalidParameter {
                name: "max_cells",
                reason: format!(
                    "must be at most {MAX_CELLS_LIMIT}, got {}",
                    config.grid.build.max_cells
                ),
            });
        }
        let grid = make_grid(&map, &config.grid)?;
        let mut estimate = Estimate {
            hypotheses: Vec::with_capacity(MAX_HYPOTHESES),
            ..Default::default()
        };
        let mut grid = grid;
        grid.estimate(&mut estimate);
        Ok(Localizer {
            extractor: SegmentExtractor::new(config.extractor),
            lps: LocalPerceptualState::new(config.lps),
            registrar: Registrar::new(config.registration, SEGMENTS_PER_SCAN, REGISTRATION_PAIRS),
            segments: Vec::with_capacity(SEGMENTS_PER_SCAN),
            observe_buf: Vec::with_capacity(256),
            map,
            config,
            estimate,
            grid,
            since_scan: Displacement::ZERO,
            stats: LocalizerStats::default(),
            prior: None,
        })
    }
    /// The memory a localizer for `map` with `config` would allocate (see
    /// [`MemoryEstimate`]); saturates instead of overflowing on absurd inputs.
    pub fn estimate_memory(map: &Map, config: &LocalizerConfig) -> MemoryEstimate {
        let g = config.grid.build.cell_size_m;
        let b = map.bounds();
        let side = |extent_m: f64| ((extent_m + 2.0 * config.grid.build.border_m) / g).ceil() + 1.0;
        let n_cells_f = side(b.width_m()) * side(b.height_m());
        let to_u64 = |v: f64| {
            if v.is_finite() && v >= 0.0 {
                v.min(u64::MAX as f64) as u64
            } else {
                u64::MAX
            }
        };
        let n_cells = to_u64(n_cells_f);
        let r = config.grid.build.max_range_m;
        let wall_records_f: f64 = map
            .walls
            .iter()
            .map(|w| {
                ((2.0 * r * w.length_m() + std::f64::consts::PI * r * r) / (g * g)).min(n_cells_f)
            })
            .sum();
        let wall_records = to_u64(wall_records_f);
        // Groups: one per tile (32 × 32 cells) that a wall's range box covers.
        let tile_m = 32.0 * g;
        let wall_groups_f: f64 = map
            .walls
            .iter()
            .map(|w| {
                let (bw, bh) = ((w.a.x - w.b.x).abs(), (w.a.y - w.b.y).abs());
                ((bw + 2.0 * r) / tile_m + 2.0) * ((bh + 2.0 * r) / tile_m + 2.0)
            })
            .sum();
        // The beam observation's distance field (one byte a lattice point, over the map + 2.55 m)
        // and its per-scan buffers.
        // A field too large for the grid to build counts as unbounded.
        use crate::grid::DistanceField;
        // The endpoints' field with the map's points is a second one of the same size, built
        // through a transient buffer of 4 bytes a lattice point (counted: the peak).
        let fields = if map.points.is_empty() { 1 } else { 6 };
        let field_bytes = DistanceField::size_for(map, DistanceField::resolution_for(g))
            .map_or(u64::MAX, |(nx, ny)| (nx * ny) as u64)
            .saturating_mul(fields)
            .saturating_add(16 * map.points.len() as u64);
        // Per band of rows, the beam evaluation's partial lists.
        let n_bands = to_u64((side(b.height_m()) / 32.0).ceil());
        let beam_bytes = field_bytes
            .saturating_add((config.grid.beams.max_poses as u64 / 5 + 1).saturating_mul(20))
            .saturating_add(
                n_bands.saturating_mul(
                    crate::grid::beams::BeamBand::bytes_for(&config.grid.beams) as u64
                ),
            );
        // Per band of rows, the in-place dilation's row copies.
        let width = to_u64(side(b.width_m()));
        let dilate_bytes = n_bands.saturating_mul(crate::grid::DilateBand::bytes_for(width));
        let grid_bytes = n_cells
            .saturating_mul(GRID_BYTES_PER_CELL)
            .saturating_add(beam_bytes)
            .saturating_add(dilate_bytes);
        let wall_table_bytes = wall_records
            .saturating_mul(WALL_RECORD_BYTES)
            .saturating_add(to_u64(wall_groups_f).saturating_mul(WALL_GROUP_BYTES))
            .saturating_add((map.walls.len() as u64).saturating_mul(128));
        let lps_bytes = (config.lps.capacity as u64)
            .saturating_mul(4 * std::mem::size_of::<FuzzySegment>() as u64);
        MemoryEstimate {
            n_cells,
            grid_bytes,
            wall_records,
            wall_table_bytes,
            lps_bytes,
            total_bytes: grid_bytes
                .saturating_add(wall_table_bytes)
                .saturating_add(lps_bytes)
                .saturating_add(FIXED_BYTES),
        }
    }
    pub fn map(&self) -> &Map {
        &self.map
    }
    pub fn config(&self) -> &LocalizerConfig {
        &self.config
    }
    pub fn estimate(&self) -> &Estimate {
        &self.estimate
    }
    /// The possibility grid (read-only: cells, window, counters).
    pub fn grid(&self) -> &PossibilityGrid {
        &self.grid
    }
    pub fn stats(&self) -> LocalizerStats {
        LocalizerStats {
            grid: self.grid.stats(),
            ..self.stats
        }
    }
    /// The full local perceptual state (robot frame).
    pub fn lps(&self) -> &[FuzzySegment] {
        self.lps.segments()
    }
    /// The wall-filtered subset of the LPS that feeds the grid.
    pub fn wall_segments(&self) -> &[FuzzySegment] {
        self.lps.wall_segments()
    }
    /// Segments extracted from the last scan (robot frame), before LPS fusion.
    pub fn last_scan_segments(&self) -> &[FuzzySegment] {
        &self.segments
    }
    /// Accumulates one odometry displacement (robot frame at its start). NaN and jumps above
    /// the configured limits are rejected and counted; nothing is changed then.
    pub fn handle_odometry(&mut self, d: Displacement) -> Result<(), OdometryRejected> {
        if !d.is_finite() {
            self.stats.odometry_rejected += 1;
            return Err(OdometryRejected::NotFinite);
        }
        let t = d.translation_m();
        if t > self.config.max_odometry_jump_m
            || d.dtheta_rad.abs() > self.config.max_odometry_jump_rad
        {
            self.stats.odometry_rejected += 1;
            return Err(OdometryRejected::TooLarge {
                translation_m: t,
                rotation_rad: d.dtheta_rad,
            });
        }
        self.stats.odometry_accepted += 1;
        self.since_scan = self.since_scan.then(&d);
        Ok(())
    }
    /// Runs the full cycle for one scan: perception (extract → LPS predict → integrate), grid
    /// predict with the odometry since the last scan, one observation per wall segment, and
    /// the estimate. A scan without usable segments only predicts.
    pub fn handle_scan(&mut self, scan: &Scan) -> ScanSummary {
        self.stats.scans += 1;
        let mount = self.config.laser_mount;
        self.extractor.extract(scan, &mount, &mut self.segments);
        let d = self.since_scan;
        let odometry_received = d;
        self.since_scan = Displacement::ZERO;
        if self.lps.predict(&d).is_err() {
            // A displacement the LPS cannot apply: start it afresh (the grid still moves).
            self.lps.clear();
            self.stats.lps_resets += 1;
        }
        // The scan's segments against the carried ones: what the odometry got wrong.
        let prior = OdometryPrior::from_motion(&d, &self.config.grid);
        let registration = self
            .registrar
            .register(self.lps.segments(), &self.segments, &prior);
        let d = match registration.correction {
            Some(delta) => {
                self.lps.correct(&delta);
                self.stats.odometry_corrected += 1;
                d.then(&delta)
            }
            None => d,
        };
        self.lps.integrate(&self.segments);
        self.grid.begin_scan();
        self.grid.predict(&d);
        // Observe the wall segments re-observed in this scan (carried-only segments hold the
        // odometry error since they were last seen), the best supported first: with the
        // consistency gate, order matters slightly, and a fixed order keeps runs reproducible.
        self.observe_buf.clear();
        self.observe_buf.extend(
            self.lps
                .wall_segments()
                .iter()
                .filter(|s| s.scans_since_seen <= self.config.max_scans_since_seen),
        );
        // Unstable (no allocation) with a total key: equal keys are identical segments.
        self.observe_buf.sort_unstable_by(|a, b| {
            b.n_points
                .cmp(&a.n_points)
                .then(b.length_m().total_cmp(&a.length_m()))
                .then(a.rho_m.total_cmp(&b.rho_m))
                .then(a.phi_rad.total_cmp(&b.phi_rad))
        });
        let mut observed = 0u32;
        let mut rejected = 0u32;
        for seg in &self.observe_buf {
            match self.grid.observe(seg) {
                ObserveOutcome::Applied { .. } => observed += 1,
                ObserveOutcome::Rejected { .. } | ObserveOutcome::NoCandidate => rejected += 1,
            }
        }
        // The beams: endpoints and free space of a subsample of the points the extractor
        // made, against the map.
        let laser = Point2::new(mount.x_m, mount.y_m);
        let beams = self.grid.observe_beams(self.extractor.last_points(), laser);
        self.grid.estimate(&mut self.estimate);
        self.check_prior(observed, rejected);
        let only_predicted = observed == 0;
        if only_predicted {
            self.stats.scans_only_predicted += 1;
        }
        ScanSummary {
            n_segments_extracted: self.segments.len() as u32,
            n_segments_lps: self.lps.segments().len() as u32,
            n_segments_observed: observed,
            only_predicted,
            n_segments_rejected: rejected,
            beams,
            odometry: odometry_received,
            applied_increment: d,
            registration,
        }
    }
    /// The prior rule of [`LocalizerConfig::prior_confirm_scans`], after a scan's estimate.
    fn check_prior(&mut self, observed: u32, rejected: u32) {
        let Some(mut pc) = self.prior else {
            return;
        };
        let k = self.config.prior_confirm_scans;
        if grid_resets(&self.grid.stats()) != pc.grid_resets {
            self.prior = None; // the grid went back to ignorance: no prior left
            return;
        }
        if observed >= 2 && observed > rejected {
            pc.confirmed_in_row += 1;
            pc.contradicted_in_row = 0;
        } else {
            pc.confirmed_in_row = 0;
            if rejected > observed {
                pc.contradicted_in_row += 1;
            }
        }
        if pc.confirmed_in_row >= k {
            self.prior = None;
            self.stats.priors_confirmed += 1;
        } else if pc.contradicted_in_row >= k {
            self.prior = None;
            self.stats.priors_dropped += 1;
            self.reset_global();
        } else {
            self.prior = Some(pc);
            self.estimate.localized = false;
        }
    }

    /// Whether a set pose still waits for the observations to confirm it.
    pub fn prior_pending(&self) -> bool {
        self.prior.is_some()
    }

    /// Back to total ignorance (global localization). The LPS is kept: it is local.
    pub fn reset_global(&mut self) {
        self.prior = None;
        self.grid.reset_ignorance();
        self.grid.estimate(&mut self.estimate);
    }
    /// A known start: a box of ±`sigma_xy_m` around the pose, heading ±`sigma_heading_rad`.
    pub fn set_pose(
        &mut self,
        pose: Pose2,
        sigma_xy_m: f64,
        sigma_heading_rad: f64,
    ) -> Result<(), SetPoseError> {
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !pose.is_finite() || !positive(sigma_xy_m) || !positive(sigma_heading_rad) {
            return Err(SetPoseError::Invalid);
        }
        if !self.map.bounds().contains(pose.x_m, pose.y_m) {
            return Err(SetPoseError::OutsideMap {
                x_m: pose.x_m,
                y_m: pose.y_m,
            });
        }
        self.grid.set_pose(
            pose.x_m,
            pose.y_m,
            pose.heading_rad,
            sigma_xy_m,
            sigma_heading_rad,
        );
        self.grid.estimate(&mut self.estimate);
        if self.config.prior_confirm_scans > 0 {
            self.prior = Some(PriorCheck {
                confirmed_in_row: 0,
                contradicted_in_row: 0,
                grid_resets: grid_resets(&self.grid.stats()),
            });
            self.estimate.localized = false;
        }
        Ok(())
    }
}
