//! Predict: odometry accumulated into steps, the per-cell push-forward and the fuzzy
//! dilation whose reach follows the distance travelled.

use super::*;

impl PossibilityGrid {
    /// Accumulates `d` (robot frame at its start) and, when it is worth a step, applies it:
    /// push-forward, rotation, heading growth, dilation. Returns whether a step ran.
    pub fn predict(&mut self, d: &Displacement) -> bool {
        if !d.is_finite() {
            return false;
        }
        self.motion.pending = self.motion.pending.then(d);
        let p = self.motion.pending;
        if p.translation_m() < self.cfg.predict.step_translation_m
            && p.dtheta_rad.abs() < self.cfg.predict.step_rotation_rad
        {
            return false;
        }
        self.motion.pending = Displacement::ZERO;
        self.step(&p);
        true
    }

    /// Applies any pending odometry now, however small.
    pub fn flush_pending(&mut self) {
        let p = self.motion.pending;
        if p.translation_m() > 0.0 || p.dtheta_rad != 0.0 {
            self.motion.pending = Displacement::ZERO;
            self.step(&p);
        }
    }

    fn step(&mut self, p: &Displacement) {
        self.rows.row_floor.fill(f32::NAN);
        self.stats.predict_steps += 1;
        let g = self.geom.g;
        let trans = p.translation_m();
        let rot = p.dtheta_rad.abs();
        self.beams.travel_m += trans;
        self.beams.turn_rad += rot;
        self.motion.blur_acc_cells +=
            (self.cfg.predict.blur_per_m * trans + self.cfg.predict.blur_per_rad * rot) / g;
        let n_full = self.motion.blur_acc_cells.floor();
        self.motion.blur_acc_cells -= n_full;
        let n_full = n_full as usize;
        let grow_core = (self.cfg.predict.heading_growth_per_rad * rot
            + self.cfg.predict.heading_growth_per_m * trans) as f32;
        let grow_sup = 2.0 * grow_core;
        // Window: where the belief can be after this step.
        if !self.view.full_this_scan {
            let reach = (trans / g).ceil() as usize + n_full + 2;
            let base = self.view.active.unwrap_or(self.geom.inner);
            let target = base.grow(reach, &self.geom.inner);
            let union = Rect {
                c0: target.c0.min(self.view.window.c0),
                c1: target.c1.max(self.view.window.c1),
                r0: target.r0.min(self.view.window.r0),
                r1: target.r1.max(self.view.window.r1),
            };
            self.set_window(union);
        }
        let win = self.view.window;
        let w = self.geom.width;
        let fl = self.view.floor_h;
        {
            // The back buffer's window to the floor, in bands of rows on the pool.
            let flat = HeadingTrap::flat(fl);
            let back = CellsShared::new(&mut self.back);
            let n_bands = (win.r1 - win.r0).div_ceil(BAND_ROWS);
            run_bands(&self.pool, large(win.n_cells()), n_bands, &|k| {
                let r0 = win.r0 + k * BAND_ROWS;
                let r1 = (r0 + BAND_ROWS).min(win.r1);
                // SAFETY: band k writes the rows [r0, r1) only.
                let mut out = unsafe { back.range(r0 * w, r1 * w) };
                for r in r0..r1 {
                    out.fill(r * w + win.c0, r * w + win.c1, flat);
                }
            });
        }
        let (dx, dy, dth) = (p.dx_m / g, p.dy_m / g, p.dtheta_rad as f32);
        let global = self.cfg.predict.motion == MotionModel::GlobalShift;
        let (gs, gc) = self.motion.heading_ref_rad.sin_cos();
        let max_core = self.cfg.predict.push_max_core_rad as f32;
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let i = r * w + c;
                let h = self.front.h[i];
                if h <= fl + FLOOR_TOL {
                    continue;
                }
                let core = self.front.core[i];
                let (tc, tr, ox, oy) = if !global && core > max_core {
                    (
                        c as f64,
                        r as f64,
                        self.front.ox[i] as f64,
                        self.front.oy[i] as f64,
                    )
                } else {
                    let (s, co) = if global {
                        (gs, gc)
                    } else {
                        (self.front.c[i] as f64).sin_cos()
                    };
                    let px = c as f64 + self.front.ox[i] as f64 + co * dx - s * dy;
                    let py = r as f64 + self.front.oy[i] as f64 + s * dx + co * dy;
                    let (tc, tr) = (px.round(), py.round());
                    (tc, tr, px - tc, py - tr)
                };
                if tc < win.c0 as f64
                    || tr < win.r0 as f64
                    || tc >= win.c1 as f64
                    || tr >= win.r1 as f64
                {
                    continue; // moved off the map
                }
                let j = tr as usize * w + tc as usize;
                if h > self.back.h[j] {
                    let flat_src = core >= TAU;
                    self.back.h[j] = h;
                    self.back.b[j] = self.front.b[i];
                    if flat_src {
                        self.back.c[j] = 0.0;
                        self.back.core[j] = TAU;
                        self.back.sup[j] = TAU;
                    } else {
                        self.back.c[j] = trapezoid::wrap_positive(self.front.c[i] + dth);
                        self.back.core[j] = (core + grow_core).min(TAU);
                        self.back.sup[j] = (self.front.sup[i] + grow_sup).min(TAU);
                        if self.back.core[j] > self.back.sup[j] {
                            self.back.core[j] = self.back.sup[j];
                        }
                    }
                    self.back.ox[j] = ox as f32;
                    self.back.oy[j] = oy as f32;
                }
            }
        }
        std::mem::swap(&mut self.front, &mut self.back);
        self.motion.heading_ref_rad = wrap_angle(self.motion.heading_ref_rad + p.dtheta_rad);
        // Graded blur: each whole cell of reach costs the factor exp(−g / decay).
        let grade = (-g / self.cfg.predict.blur_decay_m).exp() as f32;
        for _ in 0..n_full {
            self.dilate(grade);
        }
        if self.cfg.predict.blur_edge > 0.0 {
            self.dilate(self.cfg.predict.blur_edge);
        }
    }

    /// Separable max–product dilation of the window with SE weight `e` at one cell (e² at
    /// the diagonals). Monotone: `h' ≥ h`. Both passes work in place, in bands of rows on the
    /// pool: a cell whose own values win is not written at all; otherwise its `h` and `b` are
    /// rewritten (all seven fields where a neighbour wins, the heading fields too where `h`
    /// and `b` meet and it flattens), and rows at the floor are not touched. The originals a
    /// pass still needs are kept first: the cell to the left (along rows), the rewritten cells
    /// of the row above and, at a band's edges, the neighbouring bands' rows (across rows).
    /// Any band split gives the same bits.
    pub(super) fn dilate(&mut self, e: f32) {
        let win = self.view.window;
        let w = self.geom.width;
        let thr = self.view.floor_h + 1e-6;
        let n_bands = (win.r1 - win.r0).div_ceil(BAND_ROWS);
        for pass in 0..2 {
            for r in win.r0..win.r1 {
                let row = &self.front.h[r * w + win.c0..r * w + win.c1];
                self.rows.row_active[r] = row.iter().any(|&h| h > thr);
            }
            if pass == 1 {
                // Each band's neighbour rows, as they are before any band writes.
                for (k, band) in self.rows.dilate_bands[..n_bands].iter_mut().enumerate() {
                    let r0 = win.r0 + k * BAND_ROWS;
                    let r1 = (r0 + BAND_ROWS).min(win.r1);
                    if r0 > win.r0 {
                        band.above.copy_row(&self.front, (r0 - 1) * w, &win);
                    }
                    if r1 < win.r1 {
                        band.below.copy_row(&self.front, r1 * w, &win);
                    }
                }
            }
            let cells = CellsShared::new(&mut self.front);
            let bands = SharedMut::new(&mut self.rows.dilate_bands);
            let row_active = &self.rows.row_active;
            run_bands(&self.pool, large(win.n_cells()), n_bands, &|k| {
                let r0 = win.r0 + k * BAND_ROWS;
                let r1 = (r0 + BAND_ROWS).min(win.r1);
                // SAFETY: band k writes the rows [r0, r1) and its own scratch only; bands do
                // not overlap, and what a band reads of its neighbours was copied before.
                let mut out = unsafe { cells.range(r0 * w, r1 * w) };
                let scratch = unsafe { &mut bands.range(k, k + 1)[0] };
                if pass == 0 {
                    for r in (r0..r1).filter(|&r| row_active[r]) {
                        dilate_along_row(&mut out, &win, w, r, e);
                    }
                } else {
                    dilate_across_rows(&mut out, scratch, row_active, &win, w, (r0, r1), e);
                }
            });
        }
    }
}

/// The originals of one row of the window (all seven fields), indexed from the window's
/// first column: a [`Cells`] one row long.
type RowCopy = Cells;

impl Cells {
    fn with_width(w: usize) -> Self {
        let v = || Vec::with_capacity(w);
        Self {
            h: v(),
            c: v(),
            core: v(),
            sup: v(),
            b: v(),
            ox: v(),
            oy: v(),
        }
    }

    /// Copies the window's part of the row starting at cell `row_start` of `src`.
    fn copy_row(&mut self, src: &Cells, row_start: usize, win: &Rect) {
        let from = [
            &src.h, &src.c, &src.core, &src.sup, &src.b, &src.ox, &src.oy,
        ];
        self.copy_from(from.map(|v| &v[..]), row_start + win.c0, row_start + win.c1);
    }

    /// Replaces the fields with `from[..][a..z]` (in the order h, c, core, sup, b, ox, oy).
    fn copy_from(&mut self, from: [&[f32]; 7], a: usize, z: usize) {
        let to = [
            &mut self.h,
            &mut self.c,
            &mut self.core,
            &mut self.sup,
            &mut self.b,
            &mut self.ox,
            &mut self.oy,
        ];
        for (dst, src) in to.into_iter().zip(from) {
            dst.clear();
            dst.extend_from_slice(&src[a..z]);
        }
    }

    /// The seven fields of cell `k` (h, c, core, sup, b, ox, oy).
    #[inline]
    fn fields(&self, k: usize) -> [f32; 7] {
        [
            self.h[k],
            self.c[k],
            self.core[k],
            self.sup[k],
            self.b[k],
            self.ox[k],
            self.oy[k],
        ]
    }
}

impl CellsMut<'_> {
    /// The seven fields of cell `i` (h, c, core, sup, b, ox, oy).
    #[inline]
    fn fields(&self, i: usize) -> [f32; 7] {
        let k = i - self.base;
        [
            self.h[k],
            self.c[k],
            self.core[k],
            self.sup[k],
            self.b[k],
            self.ox[k],
            self.oy[k],
        ]
    }

    /// Writes all seven fields of cell `i`.
    #[inline]
    fn set_fields(&mut self, i: usize, f: [f32; 7]) {
        let k = i - self.base;
        [
            self.h[k],
            self.c[k],
            self.core[k],
            self.sup[k],
            self.b[k],
            self.ox[k],
            self.oy[k],
        ] = f;
    }
}
/// Per band of rows, the rows the in-place pass across rows reads: the neighbouring bands'
/// edge rows (copied before the bands run) and the originals of the cells of the previous and
/// the current row that the pass rewrote (`*_mod` says which columns; an unflagged cell was
/// left as it was, so its original is in place). Sized once with the grid (no allocation per
/// scan).
#[derive(Debug, Clone, Default)]
pub struct DilateBand {
    above: RowCopy,
    below: RowCopy,
    prev: RowCopy,
    cur: RowCopy,
    prev_mod: Vec<bool>,
    cur_mod: Vec<bool>,
}

impl DilateBand {
    pub(super) fn with_width(w: usize) -> Self {
        Self {
            above: RowCopy::with_width(w),
            below: RowCopy::with_width(w),
            prev: RowCopy::with_width(w),
            cur: RowCopy::with_width(w),
            prev_mod: Vec::with_capacity(w),
            cur_mod: Vec::with_capacity(w),
        }
    }

    /// Bytes held by one band for a grid `width` cells wide (the memory estimate).
    pub(crate) fn bytes_for(width: u64) -> u64 {
        width.saturating_mul(4 * 7 * 4 + 2)
    }

    /// Sizes the sparse row copies to `n` columns, none rewritten (within the capacity).
    fn start_pass(&mut self, n: usize) {
        for r in [&mut self.prev, &mut self.cur] {
            for v in [
                &mut r.h,
                &mut r.c,
                &mut r.core,
                &mut r.sup,
                &mut r.b,
                &mut r.ox,
                &mut r.oy,
            ] {
                v.resize(n, 0.0);
            }
        }
        for m in [&mut self.prev_mod, &mut self.cur_mod] {
            m.clear();
            m.resize(n, false);
        }
    }
}

impl RowCopy {
    /// Writes the seven fields of column `kc`.
    #[inline]
    fn set_fields(&mut self, kc: usize, f: [f32; 7]) {
        [
            self.h[kc],
            self.c[kc],
            self.core[kc],
            self.sup[kc],
            self.b[kc],
            self.ox[kc],
            self.oy[kc],
        ] = f;
    }
}

/// Whether [`set_dilated`]`(dst, i, hb, bb)` would leave cell `i` exactly as it is (its own
/// `h` and `b` won): then the pass writes nothing there. Compared bit for bit, so skipping
/// the write cannot change a result.
#[inline]
fn dilation_keeps(dst: &CellsMut<'_>, i: usize, hb: f32, bb: f32) -> bool {
    let k = i - dst.base;
    if hb.to_bits() != dst.h[k].to_bits() {
        return false;
    }
    let b = bb.min(hb);
    if hb - b <= 1e-6 {
        // set_dilated flattens: unchanged only if the cell is flat at h already.
        dst.b[k].to_bits() == hb.to_bits()
            && dst.core[k].to_bits() == TAU.to_bits()
            && dst.sup[k].to_bits() == TAU.to_bits()
            && dst.c[k].to_bits() == 0f32.to_bits()
    } else {
        dst.b[k].to_bits() == b.to_bits()
    }
}

/// The new `h, b` of a cell whose best source (itself or a neighbour, the first strictly
/// greatest weighted height) is already in place: flat when they meet.
#[inline]
fn set_dilated(dst: &mut CellsMut<'_>, i: usize, hb: f32, bb: f32) {
    let b = bb.min(hb);
    if hb - b <= 1e-6 {
        dst.flatten_at(i, hb);
    } else {
        dst.set_hb(i, hb, b);
    }
}

/// Pass 0 of a dilation, in place along row `r`: each cell from itself and its left and
/// right neighbours. Only the `h, b` of the neighbours are read unless one wins; a cell that
/// keeps its own values is not written, and the left one's originals are saved only when it
/// was rewritten (otherwise they are in place).
fn dilate_along_row(dst: &mut CellsMut<'_>, win: &Rect, w: usize, r: usize, e: f32) {
    // The left neighbour's original h and b, and all its fields if it was rewritten.
    let mut left_hb: Option<(f32, f32)> = None;
    let mut left_saved: Option<[f32; 7]> = None;
    for c in win.c0..win.c1 {
        let i = r * w + c;
        let k = i - dst.base;
        let (oh, ob) = (dst.h[k], dst.b[k]);
        let (mut hb, mut bb) = (oh, ob);
        let mut from_left = false;
        let mut from_right = false;
        if let Some((lh, lb)) = left_hb {
            let v = e * lh;
            if v > hb {
                hb = v;
                from_left = true;
            }
            bb = bb.max(e * lb);
        }
        if c + 1 < win.c1 {
            let v = e * dst.h[k + 1];
            if v > hb {
                hb = v;
                from_left = false;
                from_right = true;
            }
            bb = bb.max(e * dst.b[k + 1]);
        }
        left_hb = Some((oh, ob));
        if !from_left && !from_right && dilation_keeps(dst, i, hb, bb) {
            left_saved = None;
            continue;
        }
        let own = dst.fields(i);
        // The winner's fields (its h and b are then replaced by the dilated ones).
        if from_left {
            let l = left_saved.unwrap_or_else(|| dst.fields(i - 1));
            dst.set_fields(i, l);
        } else if from_right {
            dst.set_fields(i, dst.fields(i + 1));
        }
        set_dilated(dst, i, hb, bb);
        left_saved = Some(own);
    }
}

/// Pass 1 of a dilation, in place over the rows `[r0, r1)` of one band: each cell from itself
/// and the cells above and below, as they were before the pass. A cell that keeps its own
/// values is not written; the originals of the cells rewritten in a row are kept for the next
/// row (the others are in place).
#[allow(clippy::too_many_arguments)]
fn dilate_across_rows(
    dst: &mut CellsMut<'_>,
    s: &mut DilateBand,
    row_active: &[bool],
    win: &Rect,
    w: usize,
    (r0, r1): (usize, usize),
    e: f32,
) {
    s.start_pass(win.c1 - win.c0);
    // Where the originals of row r − 1 are: the band above's copy, `s.prev` where the pass
    // rewrote it (row r − 1 was written) or the cells themselves; none above the window.
    let mut up = if r0 > win.r0 { Row::Above } else { Row::None };
    for r in r0..r1 {
        let busy = row_active[r]
            || (r > win.r0 && row_active[r - 1])
            || (r + 1 < win.r1 && row_active[r + 1]);
        if !busy {
            // Floor in, floor out: the row stays as it is.
            up = Row::Cells;
            continue;
        }
        // Row r + 1: in this band (not yet written), the band below's copy, or none.
        let down = if r + 1 < r1 {
            Row::Cells
        } else if r + 1 < win.r1 {
            Row::Below
        } else {
            Row::None
        };
        for c in win.c0..win.c1 {
            let i = r * w + c;
            let kc = c - win.c0;
            let k = i - dst.base;
            let (mut hb, mut bb) = (dst.h[k], dst.b[k]);
            // The first strictly greater weighted height wins: up, then down.
            let mut best = None;
            for (row, j) in [(up, i.wrapping_sub(w)), (down, i + w)] {
                let Some((nh, nb)) = row.hb(s, dst, kc, j) else {
                    continue;
                };
                let v = e * nh;
                if v > hb {
                    hb = v;
                    best = Some((row, j));
                }
                bb = bb.max(e * nb);
            }
            if best.is_none() && dilation_keeps(dst, i, hb, bb) {
                s.cur_mod[kc] = false;
                continue;
            }
            s.cur.set_fields(kc, dst.fields(i));
            s.cur_mod[kc] = true;
            if let Some((row, j)) = best {
                let f = row.fields(s, dst, kc, j);
                dst.set_fields(i, f);
            }
            set_dilated(dst, i, hb, bb);
        }
        std::mem::swap(&mut s.prev, &mut s.cur);
        std::mem::swap(&mut s.prev_mod, &mut s.cur_mod);
        up = Row::Prev;
    }
}

/// Where the originals of a neighbouring row are, for the pass across rows.
#[derive(Debug, Clone, Copy)]
enum Row {
    /// Outside the window.
    None,
    /// The band above's or below's edge row, copied before the bands ran.
    Above,
    Below,
    /// The previous row: the originals of its rewritten cells in `s.prev`, the rest in place.
    Prev,
    /// The cells themselves (a row not written in this pass).
    Cells,
}

impl Row {
    /// The copy holding column `kc`'s originals, if they are not in place.
    #[inline]
    fn copy(self, s: &DilateBand, kc: usize) -> Option<&RowCopy> {
        match self {
            Row::Above => Some(&s.above),
            Row::Below => Some(&s.below),
            Row::Prev if s.prev_mod[kc] => Some(&s.prev),
            Row::Prev | Row::None | Row::Cells => None,
        }
    }

    /// `h` and `b` of the neighbour: column offset `kc` in a copy, or cell `j` in place.
    #[inline]
    fn hb(self, s: &DilateBand, dst: &CellsMut<'_>, kc: usize, j: usize) -> Option<(f32, f32)> {
        match (self, self.copy(s, kc)) {
            (_, Some(r)) => Some((r.h[kc], r.b[kc])),
            (Row::Cells | Row::Prev, None) => Some((dst.h[j - dst.base], dst.b[j - dst.base])),
            _ => None,
        }
    }

    /// All seven fields of the neighbour (it exists: [`Row::hb`] gave its heights).
    #[inline]
    fn fields(self, s: &DilateBand, dst: &CellsMut<'_>, kc: usize, j: usize) -> [f32; 7] {
        self.copy(s, kc)
            .map_or_else(|| dst.fields(j), |r| r.fields(kc))
    }
}
