//! Precomputed cell–wall geometry (paper Section III): for every observable map wall and every
//! cell within laser range that can see it, the distance to the wall's line, the side (which
//! fixes the normal direction β from the cell towards the wall), and the **visible extent**
//! along the wall (occlusion by all other walls, computed exactly, and the range limit).
//!
//! Records are grouped by (tile of 32×32 cells, wall) and sorted by distance inside a group,
//! so that an observation at distance ρ finds its band by binary search and a window of the
//! grid visits only the tiles it overlaps: the cost of an observation is the number of cells
//! in its candidate bands, never cells × walls.

use crate::geometry::{NormalLine, Point2};
use crate::map::{Map, Wall};
use crate::pool::{SharedMut, Workers};

use super::BuildProgress;

/// Side length of a tile, cells.
pub const TILE: usize = 32;

/// Bit of a record's cell telling that the cell is on the positive side of the wall's line.
pub const SIDE_BIT: u16 = 0x8000;

/// One map wall that observations may be matched against.
#[derive(Debug, Clone, Copy)]
pub struct ObsWall {
    /// Index in `Map::walls`.
    pub map_index: u32,
    /// Normal form of the wall line, `x cos θ + y sin θ = ρ`.
    pub theta_rad: f64,
    pub rho_m: f64,
    /// Along-wall direction `u = (b − a)/L` dotted with the line direction `(−sin θ, cos θ)`.
    pub u_dot_t: f32,
    pub length_m: f32,
    /// `(sin θ, cos θ)` of the normal, the first endpoint and the unit direction `u`: what a
    /// record's distance and foot point are computed from (the build's own expressions).
    sin_theta: f64,
    cos_theta: f64,
    ax_m: f64,
    ay_m: f64,
    ux: f64,
    uy: f64,
    /// Quantum of the stored visible extent: the wall's length over `u16::MAX`, metres.
    vis_q_m: f64,
}

/// A (tile, wall) group of records `[start, end)`, with the distances of its nearest and
/// farthest record (its first and last: records are sorted by distance), so that an
/// observation whose band misses them skips the group without searching its records.
#[derive(Debug, Clone, Copy)]
pub struct Group {
    pub wall: u32,
    pub start: u32,
    pub end: u32,
    pub near_m: f32,
    pub far_m: f32,
}

/// Structure-of-arrays cell–wall records, 6 bytes each.
///
/// A record stores only what cannot be recomputed: which cell of its tile it is (and the
/// side), and its visible extent quantised to `u16` fractions of the wall's length (rounded
/// outwards, so the extent never shrinks). The distance to the wall's line and the foot point
/// are computed from the cell and the wall by the build's own expressions
/// ([`RecordGeometry`]), bit for bit the values the records were sorted by.
#[derive(Debug, Default, Clone)]
pub struct WallTable {
    pub walls: Vec<ObsWall>,
    /// Groups of tile `t` are `groups[tile_start[t] .. tile_start[t + 1]]`.
    pub tile_start: Vec<u32>,
    pub groups: Vec<Group>,
    pub tiles_x: usize,
    pub tiles_y: usize,
    /// Column (bits 0–4) and row (bits 5–9) within the tile, [`SIDE_BIT`] when the cell is
    /// on the positive side of the wall's line; sorted by distance within a group.
    pub cell: Vec<u16>,
    /// Visible extent along the wall, `[vis_min, vis_max]` in units of the wall's `vis_q_m`.
    pub vis: Vec<[u16; 2]>,
    /// The grid's geometry (cell centres).
    origin_x_m: f64,
    origin_y_m: f64,
    cell_m: f64,
}

/// A [`WallTable`]'s records as plain data ([`WallTable::to_parts`], [`WallTable::from_parts`]):
/// what is expensive to build, without what the map and the grid's layout give back.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WallTableParts {
    /// Groups of tile `t` are `tile_start[t] .. tile_start[t + 1]` (one entry per tile, plus
    /// one).
    pub tile_start: Vec<u32>,
    /// Per group, its observable wall (index among the map's walls at least `min_wall_m` long,
    /// in map order).
    pub group_wall: Vec<u32>,
    /// Per group, the end of its records; a group's records start where the previous group's
    /// end.
    pub group_end: Vec<u32>,
    /// Per record, [`WallTable::cell`].
    pub cell: Vec<u16>,
    /// Per record, [`WallTable::vis`].
    pub vis: Vec<[u16; 2]>,
}

/// Why prebuilt parts were refused: they do not fit the map and the configuration, or they
/// break an invariant of the build.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PartsError {
    #[error("{what} has {found} entries, expected {expected}")]
    Length {
        what: &'static str,
        found: usize,
        expected: usize,
    },
    #[error("{what}[{index}] {reason}")]
    Entry {
        what: &'static str,
        index: usize,
        reason: &'static str,
    },
}

pub(crate) fn expect_len(
    what: &'static str,
    found: usize,
    expected: usize,
) -> Result<(), PartsError> {
    if found == expected {
        Ok(())
    } else {
        Err(PartsError::Length {
            what,
            found,
            expected,
        })
    }
}

/// The geometry of one (tile, wall) group: decodes its records.
#[derive(Debug, Clone, Copy)]
pub struct RecordGeometry {
    col0: usize,
    row0: usize,
    origin_x_m: f64,
    origin_y_m: f64,
    cell_m: f64,
    wall: ObsWall,
}

impl RecordGeometry {
    /// Column and row of the record's cell in the grid, and whether it is on the positive side.
    #[inline]
    pub fn cell(&self, rec: u16) -> (usize, usize, bool) {
        (
            self.col0 + (rec & 31) as usize,
            self.row0 + ((rec >> 5) & 31) as usize,
            rec & SIDE_BIT != 0,
        )
    }

    #[inline]
    fn centre(&self, rec: u16) -> (f64, f64) {
        let (col, row, _) = self.cell(rec);
        (
            self.origin_x_m + col as f64 * self.cell_m,
            self.origin_y_m + row as f64 * self.cell_m,
        )
    }

    /// Distance from the cell centre to the wall's line, metres.
    #[inline]
    pub fn dist_m(&self, rec: u16) -> f32 {
        let (x, y) = self.centre(rec);
        let w = &self.wall;
        (x * w.cos_theta + y * w.sin_theta - w.rho_m).abs() as f32
    }

    /// Along-wall coordinate (from the wall's first endpoint) of the cell's foot point, metres.
    #[inline]
    pub fn foot_m(&self, rec: u16) -> f32 {
        let (x, y) = self.centre(rec);
        let w = &self.wall;
        ((x - w.ax_m) * w.ux + (y - w.ay_m) * w.uy) as f32
    }

    /// The visible extent `[vis_min, vis_max]`, metres.
    #[inline]
    pub fn vis_m(&self, v: [u16; 2]) -> (f32, f32) {
        let q = self.wall.vis_q_m;
        ((v[0] as f64 * q) as f32, (v[1] as f64 * q) as f32)
    }
}

/// Grid geometry needed to build the table.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    pub width: usize,
    pub height: usize,
    pub cell_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    /// Cells that may hold belief: `[col0, col1) × [row0, row1)`.
    pub inner: (usize, usize, usize, usize),
}

#[inline]
fn cross(ax: f64, ay: f64, bx: f64, by: f64) -> f64 {
    ax * by - ay * bx
}

/// Interval of `t ∈ [lo, hi]` where `a + b·t > 0` (strict), as `(lo', hi')` with `lo' ≥ hi'`
/// meaning empty.
#[inline]
fn positive_part(a: f64, b: f64, lo: f64, hi: f64) -> (f64, f64) {
    if b.abs() < 1e-12 {
        if a > 1e-12 {
            (lo, hi)
        } else {
            (hi, lo)
        }
    } else {
        let t0 = -a / b;
        if b > 0.0 {
            (lo.max(t0), hi)
        } else {
            (lo, hi.min(t0))
        }
    }
}

/// A wall as an occluder, with its line's normal form computed once (the table tests every
/// occluder against every cell, and computing the line per test was most of the build).
#[derive(Debug, Clone, Copy)]
struct Occluder {
    a: Point2<f64>,
    b: Point2<f64>,
    /// Unit normal `(cos φ, sin φ)` and distance ρ of the wall's line.
    nx: f64,
    ny: f64,
    rho_m: f64,
    /// Bounding box `(x0, y0, x1, y1)`.
    bbox: (f64, f64, f64, f64),
}

impl Occluder {
    fn new(k: &Wall) -> Self {
        let line = NormalLine::through(k.a, k.b);
        let n = line.normal();
        Self {
            a: k.a,
            b: k.b,
            nx: n.x,
            ny: n.y,
            rho_m: line.rho_m,
            bbox: bbox(k),
        }
    }
}

fn bbox(w: &Wall) -> (f64, f64, f64, f64) {
    (
        w.a.x.min(w.b.x),
        w.a.y.min(w.b.y),
        w.a.x.max(w.b.x),
        w.a.y.max(w.b.y),
    )
}

/// Whether two boxes `(x0, y0, x1, y1)` overlap once `b` is grown by `margin`.
fn boxes_meet(a: (f64, f64, f64, f64), b: (f64, f64, f64, f64), margin: f64) -> bool {
    a.2 >= b.0 - margin && a.0 <= b.2 + margin && a.3 >= b.1 - margin && a.1 <= b.3 + margin
}

/// Part of wall `j` (as `A + t·u`, `t ∈ [lo, hi]`) hidden from `p` by wall `k`, if any.
fn occluded(
    p: Point2<f64>,
    a: Point2<f64>,
    u: (f64, f64),
    lo: f64,
    hi: f64,
    k: &Occluder,
) -> Option<(f64, f64)> {
    let (e1x, e1y) = (k.a.x - p.x, k.a.y - p.y);
    let (e2x, e2y) = (k.b.x - p.x, k.b.y - p.y);
    let s0 = cross(e1x, e1y, e2x, e2y);
    if s0.abs() < 1e-12 {
        return None; // seen edge-on
    }
    let sg = s0.signum();
    let (apx, apy) = (a.x - p.x, a.y - p.y);
    // Inside the wedge p→k.a … p→k.b.
    let (mut l, mut h) = positive_part(
        sg * cross(e1x, e1y, apx, apy),
        sg * cross(e1x, e1y, u.0, u.1),
        lo,
        hi,
    );
    let (l2, h2) = positive_part(
        sg * cross(apx, apy, e2x, e2y),
        sg * cross(u.0, u.1, e2x, e2y),
        lo,
        hi,
    );
    l = l.max(l2);
    h = h.min(h2);
    // Beyond k's line (on the other side from p).
    let side_p = p.x * k.nx + p.y * k.ny - k.rho_m;
    if side_p.abs() < 1e-9 {
        return None;
    }
    let base = k.nx * a.x + k.ny * a.y - k.rho_m;
    let slope = k.nx * u.0 + k.ny * u.1;
    let (l3, h3) = positive_part(-side_p.signum() * base, -side_p.signum() * slope, lo, hi);
    l = l.max(l3);
    h = h.min(h3);
    (h - l > 1e-9).then_some((l, h))
}

/// Hull of `[lo, hi]` minus the union of `occ` (which is sorted in place).
fn visible_hull(lo: f64, hi: f64, occ: &mut [(f64, f64)]) -> Option<(f64, f64)> {
    occ.sort_by(|x, y| x.0.total_cmp(&y.0));
    // First visible point from the left.
    let mut first = lo;
    for &(l, h) in occ.iter() {
        if l <= first + 1e-9 {
            first = first.max(h);
        } else {
            break;
        }
    }
    if first >= hi - 1e-9 {
        return None;
    }
    // Last visible point from the right.
    occ.sort_by(|x, y| y.1.total_cmp(&x.1));
    let mut last = hi;
    for &(l, h) in occ.iter() {
        if h >= last - 1e-9 {
            last = last.min(l);
        } else {
            break;
        }
    }
    (last > first).then_some((first, last))
}

impl WallTable {
    /// Builds the table. `min_wall_m`: shorter walls are never matched (they still occlude).
    /// `max_range_m`: laser range; `min_visible_m`: shortest visible piece that counts.
    /// `coplanar_m`: a wall never occludes another whose line it lies on, within this distance
    /// at both its endpoints ([`Wall::lies_along`]): two such lines are one
    /// surface drawn twice, as in maps built from scans, where a wall's fused pieces lie a few
    /// centimetres apart and the front copy would hide the other from every cell. 0 = exact
    /// occlusion by every other wall.
    pub fn build(
        map: &Map,
        layout: &Layout,
        min_wall_m: f64,
        max_range_m: f64,
        min_visible_m: f64,
        coplanar_m: f64,
        pool: &Workers,
    ) -> WallTable {
        let progress = BuildProgress::new();
        Self::build_with_progress(
            map,
            layout,
            min_wall_m,
            max_range_m,
            min_visible_m,
            coplanar_m,
            pool,
            &progress,
        )
    }

    /// [`WallTable::build`], counting each finished tile in `progress` (whose total the
    /// caller set), so that another thread can show how far the build has come.
    #[allow(clippy::too_many_arguments)]
    pub fn build_with_progress(
        map: &Map,
        layout: &Layout,
        min_wall_m: f64,
        max_range_m: f64,
        min_visible_m: f64,
        coplanar_m: f64,
        pool: &Workers,
        progress: &BuildProgress,
    ) -> WallTable {
        let mut t = WallTable::empty(map, layout, min_wall_m);
        let all_occluders: Vec<Occluder> = map.walls.iter().map(Occluder::new).collect();
        // Occluders worth testing per observable wall: those near the wall's range box.
        let occluders: Vec<Vec<usize>> = t
            .walls
            .iter()
            .map(|ow| {
                let (x0, y0, x1, y1) = bbox(&map.walls[ow.map_index as usize]);
                let r = max_range_m;
                let j = &map.walls[ow.map_index as usize];
                (0..map.walls.len())
                    .filter(|&k| {
                        let (a0, b0, a1, b1) = bbox(&map.walls[k]);
                        k != ow.map_index as usize
                            && a1 >= x0 - r
                            && a0 <= x1 + r
                            && b1 >= y0 - r
                            && b0 <= y1 + r
                            && !map.walls[k].lies_along(j, coplanar_m)
                    })
                    .collect()
            })
            .collect();
        let ctx = BuildCtx {
            map,
            layout,
            walls: &t.walls,
            occluders: &occluders,
            all_occluders: &all_occluders,
            max_range_m,
            min_visible_m,
        };
        // Tile rows are built independently on the pool and joined in row order: the table
        // is the same whatever the thread count.
        let mut rows: Vec<WallTable> = vec![WallTable::default(); t.tiles_y];
        let shared = SharedMut::new(&mut rows);
        let tiles_x = t.tiles_x;
        pool.run(t.tiles_y, &|ty| {
            // SAFETY: row ty writes only its own slot.
            let out = unsafe { &mut shared.range(ty, ty + 1)[0] };
            out.tile_start.push(0);
            let mut scratch = TileScratch::default();
            for tx in 0..tiles_x {
                ctx.build_tile(tx, ty, out, &mut scratch);
                out.tile_start.push(out.groups.len() as u32);
                progress.advance(1);
            }
        });
        t.tile_start.push(0);
        for row in rows {
            let (g0, r0) = (t.groups.len() as u32, t.cell.len() as u32);
            t.tile_start
                .extend(row.tile_start[1..].iter().map(|&k| g0 + k));
            t.groups.extend(row.groups.iter().map(|g| Group {
                start: r0 + g.start,
                end: r0 + g.end,
                ..*g
            }));
            t.cell.extend_from_slice(&row.cell);
            t.vis.extend_from_slice(&row.vis);
        }
        t.set_group_ranges();
        t
    }

    /// Each group's nearest and farthest distance, from its first and last record (the
    /// records' own distances, bit for bit).
    fn set_group_ranges(&mut self) {
        for tile in 0..self.tiles_x * self.tiles_y {
            let (g0, g1) = (
                self.tile_start[tile] as usize,
                self.tile_start[tile + 1] as usize,
            );
            for k in g0..g1 {
                let g = self.groups[k];
                let geo = self.geometry(tile, &g);
                self.groups[k].near_m = geo.dist_m(self.cell[g.start as usize]);
                self.groups[k].far_m = geo.dist_m(self.cell[g.end as usize - 1]);
            }
        }
    }

    /// A table without records: the map's observable walls and the grid's geometry.
    fn empty(map: &Map, layout: &Layout, min_wall_m: f64) -> WallTable {
        let mut t = WallTable {
            tiles_x: layout.width.div_ceil(TILE),
            tiles_y: layout.height.div_ceil(TILE),
            origin_x_m: layout.origin_x_m,
            origin_y_m: layout.origin_y_m,
            cell_m: layout.cell_m,
            ..Default::default()
        };
        for (i, w) in map.walls.iter().enumerate() {
            if w.length_m() < min_wall_m {
                continue;
            }
            let line = w.line();
            let len = w.length_m();
            let u = (w.b - w.a) / len;
            let tdir = line.direction();
            let (sin_theta, cos_theta) = line.phi_rad.sin_cos();
            t.walls.push(ObsWall {
                map_index: i as u32,
                theta_rad: line.phi_rad,
                rho_m: line.rho_m,
                u_dot_t: (u.dot(&tdir)).signum() as f32,
                length_m: len as f32,
                sin_theta,
                cos_theta,
                ax_m: w.a.x,
                ay_m: w.a.y,
                ux: (w.b.x - w.a.x) / len,
                uy: (w.b.y - w.a.y) / len,
                vis_q_m: len / u16::MAX as f64,
            });
        }
        t
    }

    /// The records as plain data (see [`WallTableParts`]).
    pub fn to_parts(&self) -> WallTableParts {
        WallTableParts {
            tile_start: self.tile_start.clone(),
            group_wall: self.groups.iter().map(|g| g.wall).collect(),
            group_end: self.groups.iter().map(|g| g.end).collect(),
            cell: self.cell.clone(),
            vis: self.vis.clone(),
        }
    }

    /// The table of [`WallTable::to_parts`] back, for the map and layout it was built for.
    /// The walls and the geometry come from `map`, `layout` and `min_wall_m`; the parts are
    /// checked against them and against the build's invariants (counts, indices, records inside
    /// the map's cells, groups sorted by distance), so damaged parts give an error, never a
    /// table that could index out of bounds. What cannot be checked without building again is
    /// each record's side and visible extent.
    pub fn from_parts(
        parts: WallTableParts,
        map: &Map,
        layout: &Layout,
        min_wall_m: f64,
    ) -> Result<WallTable, PartsError> {
        let mut t = WallTable::empty(map, layout, min_wall_m);
        let WallTableParts {
            tile_start,
            group_wall,
            group_end,
            cell,
            vis,
        } = parts;
        let n_tiles = t.tiles_x * t.tiles_y;
        expect_len("tile_start", tile_start.len(), n_tiles + 1)?;
        expect_len("group_end", group_end.len(), group_wall.len())?;
        expect_len("vis", vis.len(), cell.len())?;
        let entry = |what, index, reason| {
            Err(PartsError::Entry {
                what,
                index,
                reason,
            })
        };
        if tile_start[0] != 0 {
            return entry("tile_start", 0, "the first tile must start at group 0");
        }
        for (i, w) in tile_start.windows(2).enumerate() {
            if w[1] < w[0] {
                return entry("tile_start", i + 1, "decreases");
            }
        }
        if tile_start[n_tiles] as usize != group_wall.len() {
            return entry(
                "tile_start",
                n_tiles,
                "does not end at the number of groups",
            );
        }
        let mut start = 0u32;
        for (i, (&wall, &end)) in group_wall.iter().zip(&group_end).enumerate() {
            if wall as usize >= t.walls.len() {
                return entry("group_wall", i, "names no observable wall of the map");
            }
            if end <= start {
                return entry("group_end", i, "a group must hold at least one record");
            }
            t.groups.push(Group {
                wall,
                start,
                end,
                near_m: 0.0,
                far_m: f32::INFINITY,
            });
            start = end;
        }
        if start as usize != cell.len() {
            return entry(
                "group_end",
                group_end.len(),
                "does not end at the number of records",
            );
        }
        t.tile_start = tile_start;
        t.cell = cell;
        t.vis = vis;
        t.check_records(layout)?;
        t.set_group_ranges();
        Ok(t)
    }

    /// The per-tile and per-record invariants of a build (see [`WallTable::from_parts`]).
    fn check_records(&self, layout: &Layout) -> Result<(), PartsError> {
        let (c0, c1, r0, r1) = layout.inner;
        let entry = |what, index, reason| {
            Err(PartsError::Entry {
                what,
                index,
                reason,
            })
        };
        for tile in 0..self.tiles_x * self.tiles_y {
            let (g0, g1) = (
                self.tile_start[tile] as usize,
                self.tile_start[tile + 1] as usize,
            );
            for (k, g) in self.groups[g0..g1].iter().enumerate() {
                if k > 0 && g.wall <= self.groups[g0 + k - 1].wall {
                    return entry("group_wall", g0 + k, "walls of a tile must increase");
                }
                let geo = self.geometry(tile, g);
                let mut prev_m = f32::NEG_INFINITY;
                for i in g.start as usize..g.end as usize {
                    let rec = self.cell[i];
                    if rec & !(SIDE_BIT | 0x3ff) != 0 {
                        return entry("cell", i, "unused bits are set");
                    }
                    let (col, row, _) = geo.cell(rec);
                    if !(c0..c1).contains(&col) || !(r0..r1).contains(&row) {
                        return entry("cell", i, "lies outside the map's cells");
                    }
                    if self.vis[i][0] > self.vis[i][1] {
                        return entry("vis", i, "the visible extent ends before it starts");
                    }
                    let d_m = geo.dist_m(rec);
                    if d_m.total_cmp(&prev_m).is_lt() {
                        return entry("cell", i, "a group's records must be sorted by distance");
                    }
                    prev_m = d_m;
                }
            }
        }
        Ok(())
    }

    /// Number of cell–wall records.
    pub fn len(&self) -> usize {
        self.cell.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cell.is_empty()
    }

    /// Bytes held by the records and their groups (for the README's memory figures).
    pub fn bytes(&self) -> usize {
        self.len() * (2 + 4)
            + self.groups.len() * std::mem::size_of::<Group>()
            + self.tile_start.len() * 4
    }

    /// The decoder of the records of group `g` of tile `tile`.
    #[inline]
    pub fn geometry(&self, tile: usize, g: &Group) -> RecordGeometry {
        RecordGeometry {
            col0: (tile % self.tiles_x) * TILE,
            row0: (tile / self.tiles_x) * TILE,
            origin_x_m: self.origin_x_m,
            origin_y_m: self.origin_y_m,
            cell_m: self.cell_m,
            wall: self.walls[g.wall as usize],
        }
    }

    /// The visibility record of `(col, row)` for observable wall `wi`, if the cell sees it:
    /// `(distance, positive side, foot, vis_min, vis_max)`. Linear in the group size: tests only.
    pub fn lookup(&self, col: usize, row: usize, wi: usize) -> Option<(f32, bool, f32, f32, f32)> {
        let tile = (row / TILE) * self.tiles_x + col / TILE;
        let gs = &self.groups[self.tile_start[tile] as usize..self.tile_start[tile + 1] as usize];
        let g = gs.iter().find(|g| g.wall as usize == wi)?;
        let geo = self.geometry(tile, g);
        (g.start as usize..g.end as usize)
            .find(|&i| {
                let (c, r, _) = geo.cell(self.cell[i]);
                (c, r) == (col, row)
            })
            .map(|i| {
                let rec = self.cell[i];
                let (vmin, vmax) = geo.vis_m(self.vis[i]);
                (
                    geo.dist_m(rec),
                    rec & SIDE_BIT != 0,
                    geo.foot_m(rec),
                    vmin,
                    vmax,
                )
            })
    }
}

/// Buffers reused across the tiles of one row.
#[derive(Default)]
struct TileScratch {
    occ: Vec<(f64, f64)>,
    tile_occluders: Vec<usize>,
    records: Vec<(f32, u16, u16, f64, f64)>,
}

/// What every tile of the build reads.
struct BuildCtx<'a> {
    map: &'a Map,
    layout: &'a Layout,
    walls: &'a [ObsWall],
    /// Per observable wall, the walls near enough to occlude it.
    occluders: &'a [Vec<usize>],
    all_occluders: &'a [Occluder],
    max_range_m: f64,
    min_visible_m: f64,
}

impl BuildCtx<'_> {
    /// Appends the groups and records of tile (tx, ty) to `t`.
    fn build_tile(&self, tx: usize, ty: usize, t: &mut WallTable, s: &mut TileScratch) {
        let layout = self.layout;
        let (max_range_m, min_visible_m) = (self.max_range_m, self.min_visible_m);
        let g = layout.cell_m;
        let (c0, c1, r0, r1) = layout.inner;
        let (tc0, tc1) = ((tx * TILE).max(c0), ((tx + 1) * TILE).min(c1));
        let (tr0, tr1) = ((ty * TILE).max(r0), ((ty + 1) * TILE).min(r1));
        if tc0 >= tc1 || tr0 >= tr1 {
            return;
        }
        // Tile centre box for a quick range cull.
        let bx0 = layout.origin_x_m + tc0 as f64 * g;
        let bx1 = layout.origin_x_m + tc1 as f64 * g;
        let by0 = layout.origin_y_m + tr0 as f64 * g;
        let by1 = layout.origin_y_m + tr1 as f64 * g;
        for (wi, ow) in self.walls.iter().enumerate() {
            let w = &self.map.walls[ow.map_index as usize];
            let (x0, y0, x1, y1) = bbox(w);
            let r = max_range_m + g;
            if x1 < bx0 - r || x0 > bx1 + r || y1 < by0 - r || y0 > by1 + r {
                continue;
            }
            // Only an occluder that meets the hull of the tile and the wall can hide a part of
            // the wall from a cell of the tile (the hidden part lies in the triangle
            // cell–wall); the boxes' margin keeps the cull conservative.
            let hull = (x0.min(bx0), y0.min(by0), x1.max(bx1), y1.max(by1));
            s.tile_occluders.clear();
            s.tile_occluders.extend(
                self.occluders[wi]
                    .iter()
                    .copied()
                    .filter(|&k| boxes_meet(self.all_occluders[k].bbox, hull, g)),
            );
            let len = w.length_m();
            let u = ((w.b.x - w.a.x) / len, (w.b.y - w.a.y) / len);
            let (st, ct) = ow.theta_rad.sin_cos();
            s.records.clear();
            for row in tr0..tr1 {
                let y = layout.origin_y_m + row as f64 * g;
                for col in tc0..tc1 {
                    let x = layout.origin_x_m + col as f64 * g;
                    let sd = x * ct + y * st - ow.rho_m;
                    let d = sd.abs();
                    if d < 1e-6 || d > max_range_m {
                        continue;
                    }
                    let foot = (x - w.a.x) * u.0 + (y - w.a.y) * u.1;
                    let half = (max_range_m * max_range_m - d * d).sqrt();
                    let lo = (foot - half).max(0.0);
                    let hi = (foot + half).min(len);
                    if hi - lo < min_visible_m {
                        continue;
                    }
                    let p = Point2::new(x, y);
                    s.occ.clear();
                    for &k in &s.tile_occluders {
                        if let Some(iv) = occluded(p, w.a, u, lo, hi, &self.all_occluders[k]) {
                            s.occ.push(iv);
                        }
                    }
                    let Some((vmin, vmax)) = visible_hull(lo, hi, &mut s.occ) else {
                        continue;
                    };
                    if vmax - vmin < min_visible_m {
                        continue;
                    }
                    let side = if sd > 0.0 { SIDE_BIT } else { 0 };
                    s.records
                        .push((d as f32, col as u16, row as u16 | side, vmin, vmax));
                }
            }
            if s.records.is_empty() {
                continue;
            }
            s.records
                .sort_by(|a, b| a.0.total_cmp(&b.0).then(a.2.cmp(&b.2)).then(a.1.cmp(&b.1)));
            let start = t.cell.len() as u32;
            let q = ow.vis_q_m;
            for &(_, col, rs, vmin, vmax) in &s.records {
                let local =
                    (col as usize - tx * TILE) | (((rs & !SIDE_BIT) as usize - ty * TILE) << 5);
                t.cell.push(local as u16 | (rs & SIDE_BIT));
                // Outwards: the stored extent holds the computed one.
                let lo = (vmin / q).floor().clamp(0.0, u16::MAX as f64) as u16;
                let hi = (vmax / q).ceil().clamp(0.0, u16::MAX as f64) as u16;
                t.vis.push([lo, hi]);
            }
            // The distances are filled in once the rows are joined (`set_group_ranges`).
            t.groups.push(Group {
                wall: wi as u32,
                start,
                end: t.cell.len() as u32,
                near_m: 0.0,
                far_m: f32::INFINITY,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout_for(map: &Map, g: f64) -> Layout {
        let b = map.bounds();
        let w = ((b.width_m()) / g).ceil() as usize + 1;
        let h = ((b.height_m()) / g).ceil() as usize + 1;
        Layout {
            width: w,
            height: h,
            cell_m: g,
            origin_x_m: b.min_x_m,
            origin_y_m: b.min_y_m,
            inner: (0, w, 0, h),
        }
    }

    #[test]
    fn occlusion_interval_is_exact() {
        // Wall j along y = 4 from x = 0 to 10; an occluder along y = 2 from x = 4 to 6.
        // Seen from (5, 0) the occluder hides x ∈ [3, 7] of wall j.
        let k = Occluder::new(&Wall::new(4.0, 2.0, 6.0, 2.0));
        let iv = occluded(
            Point2::new(5.0, 0.0),
            Point2::new(0.0, 4.0),
            (1.0, 0.0),
            0.0,
            10.0,
            &k,
        )
        .unwrap();
        assert!(
            (iv.0 - 3.0).abs() < 1e-9 && (iv.1 - 7.0).abs() < 1e-9,
            "{iv:?}"
        );
        // From above the wall (beyond it) nothing is hidden.
        assert!(occluded(
            Point2::new(5.0, 5.0),
            Point2::new(0.0, 4.0),
            (1.0, 0.0),
            0.0,
            10.0,
            &k
        )
        .is_none());
        let mut occ = vec![iv];
        assert_eq!(visible_hull(0.0, 10.0, &mut occ), Some((0.0, 10.0)));
        let mut occ = vec![(0.0, 3.0), (2.0, 4.0), (8.0, 10.0)];
        assert_eq!(visible_hull(0.0, 10.0, &mut occ), Some((4.0, 8.0)));
    }

    #[test]
    fn a_wall_drawn_twice_does_not_hide_itself_but_a_wall_in_front_does() {
        // A: y = 3, x ∈ [0, 8]; B: a second copy 5 cm in front, x ∈ [4, 9]; a floor wall.
        let walls = vec![
            Wall::new(0.0, 3.0, 8.0, 3.0),
            Wall::new(4.0, 2.95, 9.0, 2.95),
            Wall::new(0.0, 0.0, 9.0, 0.0),
        ];
        let map = Map::new("twice", walls.clone());
        let lay = layout_for(&map, 0.1);
        // From the cell at (2.0, 1.0), with exact occlusion B hides A beyond x ≈ 4.05.
        let (col, row) = (20, 10);
        let t = WallTable::build(&map, &lay, 2.0, 8.0, 0.05, 0.0, &Workers::new(2).unwrap());
        let (_, _, _, vmin, vmax) = t.lookup(col, row, 0).unwrap();
        assert!(
            vmin.abs() < 1e-4 && (vmax - 4.05).abs() < 0.01,
            "{vmin} {vmax}"
        );
        // One surface: A is visible over its whole length, and so is B.
        let t = WallTable::build(&map, &lay, 2.0, 8.0, 0.05, 0.15, &Workers::new(2).unwrap());
        let (_, _, _, vmin, vmax) = t.lookup(col, row, 0).unwrap();
        assert!(
            vmin.abs() < 1e-4 && (vmax - 8.0).abs() < 1e-4,
            "{vmin} {vmax}"
        );
        assert!(t.lookup(col, row, 1).is_some());
        // A real wall 1 m in front (y = 2, x ∈ [3, 9]) still hides A beyond x = 4.
        let mut front = walls;
        front.push(Wall::new(3.0, 2.0, 9.0, 2.0));
        let map = Map::new("front", front);
        let t = WallTable::build(&map, &lay, 2.0, 8.0, 0.05, 0.15, &Workers::new(2).unwrap());
        let (_, _, _, vmin, vmax) = t.lookup(col, row, 0).unwrap();
        assert!(
            vmin.abs() < 1e-4 && (vmax - 4.0).abs() < 1e-3,
            "{vmin} {vmax}"
        );
        // Nearly parallel but 10° off is not the same surface.
        let base = Wall::new(0.0, 0.0, 4.0, 0.0);
        assert!(!Wall::new(0.0, 0.0, 1.0, 0.2).lies_along(&base, 0.25));
        assert!(Wall::new(1.0, 0.1, 3.0, 0.05).lies_along(&base, 0.15));
        assert!(
            !Wall::new(1.0, 0.1, 3.0, 0.05).lies_along(&base, 0.0),
            "0 = never"
        );
    }

    #[test]
    fn two_rooms_see_only_their_walls() {
        // Two 4 × 3 rooms side by side sharing the wall x = 4, with no door.
        let map = Map::new(
            "two",
            vec![
                Wall::new(0.0, 0.0, 8.0, 0.0),
                Wall::new(8.0, 0.0, 8.0, 3.0),
                Wall::new(8.0, 3.0, 0.0, 3.0),
                Wall::new(0.0, 3.0, 0.0, 0.0),
                Wall::new(4.0, 0.0, 4.0, 3.0),
            ],
        );
        let lay = layout_for(&map, 0.1);
        let t = WallTable::build(&map, &lay, 2.0, 8.0, 0.05, 0.0, &Workers::new(2).unwrap());
        // Cell (2.0, 1.5): wall 1 (x = 8) is hidden by the shared wall; wall 3 (x = 0) is seen.
        let (col, row) = (20, 15);
        assert!(t.lookup(col, row, 1).is_none());
        let (d, _, _, vmin, vmax) = t.lookup(col, row, 3).unwrap();
        assert!((d - 2.0).abs() < 1e-5 && vmin.abs() < 1e-5 && (vmax - 3.0).abs() < 1e-5);
        // The shared wall is seen from both sides with opposite sides.
        let (d1, s1, ..) = t.lookup(20, 15, 4).unwrap();
        let (d2, s2, ..) = t.lookup(60, 15, 4).unwrap();
        assert!((d1 - 2.0).abs() < 1e-5 && (d2 - 2.0).abs() < 1e-5 && s1 != s2);
        // The bottom wall, seen from the left room, is visible only over x ∈ [0, 4].
        let (_, _, foot, vmin, vmax) = t.lookup(20, 15, 0).unwrap();
        assert!(
            (foot - 2.0).abs() < 1e-5 && vmin.abs() < 1e-5 && (vmax - 4.0).abs() < 1e-4,
            "{vmin} {vmax}"
        );
        // Groups are sorted by distance.
        for tile in 0..t.tile_start.len() - 1 {
            for g in &t.groups[t.tile_start[tile] as usize..t.tile_start[tile + 1] as usize] {
                let geo = t.geometry(tile, g);
                let d: Vec<f32> = (g.start..g.end)
                    .map(|k| geo.dist_m(t.cell[k as usize]))
                    .collect();
                assert!(d.windows(2).all(|w| w[0] <= w[1]));
            }
        }
    }

    #[test]
    fn compact_records_decode_to_the_geometry_and_hold_the_exact_extent() {
        // Rooms and a door, plus a 90 m wall (a quantum of 1.4 mm).
        let walls = vec![
            Wall::new(0.0, 0.0, 90.0, 0.0),
            Wall::new(0.0, 0.0, 0.0, 6.0),
            Wall::new(0.0, 6.0, 12.0, 6.0),
            Wall::new(6.0, 0.0, 6.0, 2.5),
            Wall::new(6.0, 3.5, 6.0, 6.0),
            Wall::new(3.0, 3.0, 4.0, 3.6),
        ];
        let map = Map::new("compact", walls.clone());
        let lay = layout_for(&map, 0.1);
        let t = WallTable::build(&map, &lay, 2.0, 8.0, 0.05, 0.0, &Workers::new(2).unwrap());
        assert!(t.len() > 10_000, "{}", t.len());
        assert_eq!(
            t.bytes() - t.len() * 6,
            t.groups.len() * 20 + t.tile_start.len() * 4
        );
        // The memory estimate's size of a group is the real one.
        assert_eq!(
            std::mem::size_of::<Group>() as u64,
            crate::localizer::WALL_GROUP_BYTES
        );
        let mut widened = 0usize;
        for tile in 0..t.tile_start.len() - 1 {
            for g in &t.groups[t.tile_start[tile] as usize..t.tile_start[tile + 1] as usize] {
                let geo = t.geometry(tile, g);
                let ow = &t.walls[g.wall as usize];
                let w = &walls[ow.map_index as usize];
                let len = w.length_m();
                // The group's range is its records' nearest and farthest distance, exactly.
                let d: Vec<f32> = (g.start..g.end)
                    .map(|k| geo.dist_m(t.cell[k as usize]))
                    .collect();
                assert_eq!(g.near_m, d.iter().copied().fold(f32::INFINITY, f32::min));
                assert_eq!(g.far_m, d.iter().copied().fold(f32::NEG_INFINITY, f32::max));
                for k in g.start as usize..g.end as usize {
                    let (col, row, pos) = geo.cell(t.cell[k]);
                    assert_eq!(
                        (col / TILE, row / TILE),
                        (tile % t.tiles_x, tile / t.tiles_x)
                    );
                    let (x, y) = (col as f64 * 0.1, row as f64 * 0.1);
                    // Distance, side and foot against the wall's two endpoints.
                    let (ux, uy) = ((w.b.x - w.a.x) / len, (w.b.y - w.a.y) / len);
                    let cross = (x - w.a.x) * uy - (y - w.a.y) * ux;
                    let foot = (x - w.a.x) * ux + (y - w.a.y) * uy;
                    assert!((geo.dist_m(t.cell[k]) as f64 - cross.abs()).abs() < 1e-5);
                    assert!((geo.foot_m(t.cell[k]) as f64 - foot).abs() < 1e-5);
                    let sd = x * ow.theta_rad.cos() + y * ow.theta_rad.sin() - ow.rho_m;
                    assert_eq!(pos, sd > 0.0);
                    // The stored extent holds the range-clipped extent's visible part and is
                    // at most one quantum wider on each side.
                    let (v0, v1) = geo.vis_m(t.vis[k]);
                    let half = (64.0 - cross * cross).sqrt();
                    let (lo, hi) = ((foot - half).max(0.0), (foot + half).min(len));
                    let q = len / u16::MAX as f64;
                    // (f32 storage: 8 µm at 90 m.)
                    assert!(v0 as f64 >= lo - q - 1e-5 && (v1 as f64) <= hi + q + 1e-5);
                    assert!(v0 <= v1 && (v1 - v0) as f64 >= 0.05 - 1e-6);
                    widened += ((v0 as f64) < lo - 1e-5) as usize;
                }
            }
        }
        // Outward rounding shows somewhere (the quantum is not a divisor of every extent).
        assert!(widened > 0);
        // The extent of a record equals the exact one within a quantum, and holds it.
        let (col, row) = (20, 10);
        let (_, _, _, v0, v1) = t.lookup(col, row, 0).unwrap();
        let exact = WallTable::build(&map, &lay, 2.0, 8.0, 0.05, 0.0, &Workers::new(1).unwrap());
        let (_, _, _, e0, e1) = exact.lookup(col, row, 0).unwrap();
        assert_eq!(
            (v0, v1),
            (e0, e1),
            "the table does not depend on the thread count"
        );
        // From (2, 1) the wall x = 6 (y ≤ 2.5) hides y = 0 beyond x = 6.
        let q = (90.0 / u16::MAX as f64) as f32;
        assert!(
            v0 <= 1e-6 && v1 >= 6.0 - 1e-5 && v1 <= 6.0 + q + 1e-5,
            "{v0} {v1}"
        );
    }

    #[test]
    fn range_limit_bounds_the_extent() {
        let map = Map::new(
            "line",
            vec![
                Wall::new(0.0, 0.0, 30.0, 0.0),
                Wall::new(0.0, 5.0, 30.0, 5.0),
            ],
        );
        let lay = layout_for(&map, 0.1);
        let t = WallTable::build(&map, &lay, 2.0, 5.0, 0.05, 0.0, &Workers::new(2).unwrap());
        // From (10, 3) the range circle of 5 m cuts y = 0 at x = 10 ± 4.
        let (d, _, _, vmin, vmax) = t.lookup(100, 30, 0).unwrap();
        assert!((d - 3.0).abs() < 1e-5 && (vmin - 6.0).abs() < 1e-4 && (vmax - 14.0).abs() < 1e-4);
    }
}
