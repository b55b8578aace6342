//! What is expensive to build for a map, as plain data: the cell–wall table ([`WallTable`]) and
//! the beam observation's distance field ([`DistanceField`]). A caller that keeps them between
//! runs (the daemon's start-up cache) takes them out with [`PossibilityGrid::parts`] and makes the
//! same grid, bit for bit, from them with [`PossibilityGrid::from_parts`]. Core never stores
//! them itself: it has no I/O and no serialization framework.
//!
//! [`BuildProgress`] lets another thread show how far a build has come.

use std::sync::atomic::{AtomicUsize, Ordering};

use crate::map::Map;

use super::walls::{WallTable, WallTableParts};
use super::{DistanceField, GridBuildError, GridConfig, PossibilityGrid};

/// Version of what [`GridParts`] hold and of the builds that make them. It is part of
/// [`GridParts::inputs`], so parts kept from another version are never taken for this one's:
/// bump it whenever the table's or the field's build or layout changes (a test pins the build's
/// output on the office map and says so).
pub const PARTS_VERSION: u32 = 1;

/// How far a grid's construction has come, in work items (the table's tiles, then the distance
/// field). Written by the building thread, readable from any other.
#[derive(Debug, Default)]
pub struct BuildProgress {
    done: AtomicUsize,
    total: AtomicUsize,
}

impl BuildProgress {
    pub fn new() -> Self {
        Self::default()
    }

    /// `(done, total)`; the total is 0 until the build has started.
    pub fn done_of_total(&self) -> (usize, usize) {
        (
            self.done.load(Ordering::Relaxed),
            self.total.load(Ordering::Relaxed),
        )
    }

    /// The share done, in `[0, 1]` (0 before the build has started).
    pub fn fraction(&self) -> f64 {
        match self.done_of_total() {
            (_, 0) => 0.0,
            (done, total) => (done as f64 / total as f64).min(1.0),
        }
    }

    pub(crate) fn start(&self, total: usize) {
        self.done.store(0, Ordering::Relaxed);
        self.total.store(total, Ordering::Relaxed);
    }

    pub(crate) fn advance(&self, n: usize) {
        self.done.fetch_add(n, Ordering::Relaxed);
    }
}

/// The built parts of a [`PossibilityGrid`] as plain data (see the module docs).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct GridParts {
    pub table: WallTableParts,
    /// [`DistanceField::to_parts`].
    pub field_cm: Vec<u8>,
}

impl GridParts {
    /// The canonical bytes of everything the parts of a grid for `map` and `cfg` depend on
    /// (little-endian): [`PARTS_VERSION`], the configuration that shapes the table and the field
    /// (cell size, border, shortest matched wall, laser range, coplanar distance) and the map's
    /// walls. Equal inputs give equal parts; a cache keys its entries by a hash of these bytes.
    pub fn inputs(map: &Map, cfg: &GridConfig) -> Vec<u8> {
        let mut out = Vec::with_capacity(64 + 32 * map.walls.len());
        out.extend_from_slice(&PARTS_VERSION.to_le_bytes());
        for v in [
            cfg.build.cell_size_m,
            cfg.build.border_m,
            cfg.build.min_wall_length_m,
            cfg.build.max_range_m,
            cfg.build.coplanar_occluder_m,
        ] {
            out.extend_from_slice(&v.to_bits().to_le_bytes());
        }
        out.extend_from_slice(&(map.walls.len() as u64).to_le_bytes());
        for w in &map.walls {
            for v in [w.a.x, w.a.y, w.b.x, w.b.y] {
                out.extend_from_slice(&v.to_bits().to_le_bytes());
            }
        }
        out
    }

    /// Bytes held (for logs and the cache's size bound).
    pub fn bytes(&self) -> usize {
        let t = &self.table;
        4 * (t.tile_start.len() + t.group_wall.len() + t.group_end.len())
            + 2 * t.cell.len()
            + 4 * t.vis.len()
            + self.field_cm.len()
    }
}

/// Where construction takes the table and the field from.
pub(super) enum Source<'a> {
    /// Built, counting the work done.
    Build(&'a BuildProgress),
    /// Taken from parts, checked against the map and the configuration.
    Parts(GridParts),
}

impl<'a> Source<'a> {
    /// The cell–wall table, and the field's distances when they come from parts.
    pub(super) fn table(
        self,
        map: &Map,
        layout: &super::walls::Layout,
        cfg: &GridConfig,
        pool: &crate::pool::Workers,
    ) -> Result<(WallTable, FieldSource<'a>), GridBuildError> {
        match self {
            Source::Build(progress) => {
                let tiles =
                    layout.width.div_ceil(super::TILE) * layout.height.div_ceil(super::TILE);
                progress.start(tiles + 1);
                let table = WallTable::build_with_progress(
                    map,
                    layout,
                    cfg.build.min_wall_length_m,
                    cfg.build.max_range_m,
                    0.5 * layout.cell_m,
                    cfg.build.coplanar_occluder_m,
                    pool,
                    progress,
                );
                Ok((table, FieldSource::Build(progress)))
            }
            Source::Parts(parts) => {
                let table =
                    WallTable::from_parts(parts.table, map, layout, cfg.build.min_wall_length_m)?;
                Ok((table, FieldSource::Parts(parts.field_cm)))
            }
        }
    }
}

/// Where construction takes the distance field from (after the table).
pub(super) enum FieldSource<'a> {
    Build(&'a BuildProgress),
    Parts(Vec<u8>),
}

impl FieldSource<'_> {
    /// The field at `res_m`, or `None` when its lattice would be too large.
    pub(super) fn field(
        self,
        map: &Map,
        res_m: f64,
    ) -> Option<Result<DistanceField, GridBuildError>> {
        DistanceField::size_for(map, res_m)?;
        Some(match self {
            FieldSource::Build(progress) => {
                let field = DistanceField::build(map, res_m)?;
                progress.advance(1);
                Ok(field)
            }
            FieldSource::Parts(cm) => DistanceField::from_parts(map, res_m, cm).map_err(Into::into),
        })
    }
}

impl PossibilityGrid {
    /// [`PossibilityGrid::new`], counting the work done in `progress` as it goes (for a thread
    /// that shows it while this one builds).
    pub fn new_with_progress(
        map: &Map,
        cfg: &GridConfig,
        progress: &BuildProgress,
    ) -> Result<Self, GridBuildError> {
        Self::construct(map, cfg, Source::Build(progress))
    }

    /// The grid for `map` and `cfg` from the parts of one built for the same inputs
    /// ([`GridParts::inputs`]): the same grid, bit for bit, without building the table and the
    /// field. Parts that do not fit the map and the configuration, or break an invariant of the
    /// build, are refused ([`GridBuildError::InvalidParts`]).
    pub fn from_parts(
        map: &Map,
        cfg: &GridConfig,
        parts: GridParts,
    ) -> Result<Self, GridBuildError> {
        Self::construct(map, cfg, Source::Parts(parts))
    }

    /// The grid's built parts as plain data (a copy).
    pub fn parts(&self) -> GridParts {
        GridParts {
            table: self.model.walls.to_parts(),
            field_cm: self.model.field.to_parts(),
        }
    }
}
