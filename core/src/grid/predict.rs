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
        self.pending = self.pending.then(d);
        let p = self.pending;
        if p.translation_m() < self.cfg.step_translation_m
            && p.dtheta_rad.abs() < self.cfg.step_rotation_rad
        {
            return false;
        }
        self.pending = Displacement::ZERO;
        self.step(&p);
        true
    }

    /// Applies any pending odometry now, however small.
    pub fn flush_pending(&mut self) {
        let p = self.pending;
        if p.translation_m() > 0.0 || p.dtheta_rad != 0.0 {
            self.pending = Displacement::ZERO;
            self.step(&p);
        }
    }

    fn step(&mut self, p: &Displacement) {
        self.row_floor.fill(f32::NAN);
        self.stats.predict_steps += 1;
        let g = self.g;
        let trans = p.translation_m();
        let rot = p.dtheta_rad.abs();
        self.beam_travel_m += trans;
        self.beam_turn_rad += rot;
        self.blur_acc_cells += (self.cfg.blur_per_m * trans + self.cfg.blur_per_rad * rot) / g;
        let n_full = self.blur_acc_cells.floor();
        self.blur_acc_cells -= n_full;
        let n_full = n_full as usize;
        let grow_core =
            (self.cfg.heading_growth_per_rad * rot + self.cfg.heading_growth_per_m * trans) as f32;
        let grow_sup = 2.0 * grow_core;
        // Window: where the belief can be after this step.
        if !self.full_this_scan {
            let reach = (trans / g).ceil() as usize + n_full + 2;
            let base = self.active.unwrap_or(self.inner);
            let target = base.grow(reach, &self.inner);
            let union = Rect {
                c0: target.c0.min(self.window.c0),
                c1: target.c1.max(self.window.c1),
                r0: target.r0.min(self.window.r0),
                r1: target.r1.max(self.window.r1),
            };
            self.set_window(union);
        }
        let win = self.window;
        let w = self.width;
        let fl = self.floor_h;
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
        let global = self.cfg.motion == MotionModel::GlobalShift;
        let (gs, gc) = self.heading_ref_rad.sin_cos();
        let max_core = self.cfg.push_max_core_rad as f32;
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let i = r * w + c;
                let h = self.front.h[i];
                if h <= fl + 1e-7 {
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
        self.heading_ref_rad = wrap_angle(self.heading_ref_rad + p.dtheta_rad);
        // Graded blur: each whole cell of reach costs the factor exp(−g / decay).
        let grade = (-g / self.cfg.blur_decay_m).exp() as f32;
        for _ in 0..n_full {
            self.dilate(grade);
        }
        if self.cfg.blur_edge > 0.0 {
            self.dilate(self.cfg.blur_edge);
        }
    }

    /// Separable max–product dilation of the window with SE weight `e` at one cell (e² at
    /// the diagonals). Monotone: `h' ≥ h`. Each pass writes every row from the rows around it
    /// in the source buffer, so bands of rows run on the pool (any band split gives the same
    /// bits).
    fn dilate(&mut self, e: f32) {
        let win = self.window;
        let w = self.width;
        let thr = self.floor_h + 1e-6;
        for pass in 0..2 {
            for r in win.r0..win.r1 {
                let row = &self.front.h[r * w + win.c0..r * w + win.c1];
                self.row_active[r] = row.iter().any(|&h| h > thr);
            }
            let src = &self.front;
            let dst = CellsShared::new(&mut self.back);
            let row_active = &self.row_active;
            let n_bands = (win.r1 - win.r0).div_ceil(BAND_ROWS);
            run_bands(&self.pool, large(win.n_cells()), n_bands, &|band| {
                let r0 = win.r0 + band * BAND_ROWS;
                let r1 = (r0 + BAND_ROWS).min(win.r1);
                // SAFETY: band `band` writes the rows [r0, r1) only; bands do not overlap,
                // and `back` is not touched otherwise during the run.
                let mut out = unsafe { dst.range(r0 * w, r1 * w) };
                for r in r0..r1 {
                    dilate_row(src, &mut out, row_active, &win, w, r, e, pass);
                }
            });
            std::mem::swap(&mut self.front, &mut self.back);
        }
    }
}

/// One row of one dilation pass (`pass` 0: along the row, 1: across rows), from `src` into
/// `dst` (the band of rows holding `r`).
#[allow(clippy::too_many_arguments)]
fn dilate_row(
    src: &Cells,
    dst: &mut CellsMut<'_>,
    row_active: &[bool],
    win: &Rect,
    w: usize,
    r: usize,
    e: f32,
    pass: usize,
) {
    let busy = if pass == 0 {
        row_active[r]
    } else {
        row_active[r] || (r > win.r0 && row_active[r - 1]) || (r + 1 < win.r1 && row_active[r + 1])
    };
    if !busy {
        // Floor in, floor out.
        dst.copy_range(src, r * w + win.c0, r * w + win.c1);
        return;
    }
    for c in win.c0..win.c1 {
        let i = r * w + c;
        let mut best = i;
        let mut hb = src.h[i];
        let mut bb = src.b[i];
        let neighbours: [Option<usize>; 2] = if pass == 0 {
            [(c > win.c0).then(|| i - 1), (c + 1 < win.c1).then(|| i + 1)]
        } else {
            [(r > win.r0).then(|| i - w), (r + 1 < win.r1).then(|| i + w)]
        };
        for j in neighbours.into_iter().flatten() {
            let v = e * src.h[j];
            if v > hb {
                hb = v;
                best = j;
            }
            bb = bb.max(e * src.b[j]);
        }
        dst.copy_from(src, i, best);
        let b = bb.min(hb);
        if hb - b <= 1e-6 {
            dst.flatten_at(i, hb);
        } else {
            dst.set_hb(i, hb, b);
        }
    }
}
