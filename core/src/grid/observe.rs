//! Observe and update for one wall segment: the sensor model (candidate walls, bands on both
//! sides, the along-wall test, the union without data association), the product with the
//! outer trapezoidal envelope and the additive normalisation.

use super::*;

impl PossibilityGrid {
    /// The sensor model for one wall segment (robot frame) followed by the update.
    pub fn observe(&mut self, seg: &FuzzySegment) -> ObserveOutcome {
        let cfg = &self.cfg;
        let vals = [
            seg.rho_m,
            seg.phi_rad,
            seg.rho_core_m,
            seg.rho_support_m,
            seg.phi_core_rad,
            seg.phi_support_rad,
        ];
        if vals.iter().any(|v| !v.is_finite())
            || seg.rho_m < 0.0
            || !seg.start.x.is_finite()
            || !seg.end.x.is_finite()
        {
            self.stats.observations_unmatched += 1;
            return ObserveOutcome::NoCandidate;
        }
        // Discounting by the observation's reliability r: the observation's distribution is
        // max(S, 1 − r), so a cell it does not explain keeps (1 − r) of its possibility.
        let keep = 1.0 - cfg.discount.reliability(seg);
        let g = self.geom.g;
        let bias = cfg.bias;
        let k = 0.5 * cfg.observe.rho_width_scale;
        // The map's own uncertainty widens core and support alike: a wall anywhere within
        // ±u of its line is fully possible (observation ⊕ crisp map interval).
        let u = self.model.uncertainty_m;
        let hc = (k * seg.rho_core_m.max(0.0) + 0.5 * g + u) as f32;
        let hs = ((k * seg.rho_support_m.max(seg.rho_core_m).max(0.0)
            + g * std::f64::consts::FRAC_1_SQRT_2
            + u) as f32)
            .max(hc + 1e-3);
        let (core_o, sup_o) = (
            seg.phi_core_rad + cfg.obs_heading.core_extra_rad,
            seg.phi_support_rad.max(seg.phi_core_rad) + cfg.obs_heading.support_extra_rad,
        );
        let (sp, cp) = seg.phi_rad.sin_cos();
        let s1 = -sp * seg.start.x + cp * seg.start.y;
        let s2 = -sp * seg.end.x + cp * seg.end.y;
        let (lo_p, hi_p) = (s1.min(s2) as f32, s1.max(s2) as f32);
        let p = BandParams {
            hc,
            hs,
            core_o: (core_o as f32).min(TAU),
            sup_o: (sup_o as f32).min(TAU),
            lo_p,
            hi_p,
            // Along-wall test: this much of the segment must lie on the wall's visible extent.
            min_on_wall: cfg.observe.along_min_fraction.clamp(0.0, 1.0) * (hi_p - lo_p),
            tol: cfg.observe.along_tolerance_m as f32,
            rho: seg.rho_m as f32,
            phi: seg.phi_rad,
            inv_g: (1.0 / g) as f32,
            bias,
            // The floor is not a candidate. Discounted, evidence would otherwise sort the
            // floor: an unexplained cell keeps (1 − r) of it and one in a band all of it, so
            // a place explained at the floor overtakes a poorly consistent true pose within
            // two or three observations (Freiburg 079, turning in a room with 1–2 walls per
            // scan, after the normalisation lifted the floor to 0.3–0.5). The floor is the
            // possibility of being anywhere else, one value for the whole map (cells outside
            // the window hold it implicitly), so a floor cell stays at the floor. The paper's
            // update (no discount) keeps its own rule: a floor cell is skipped only while the
            // floor is the bias, where the product cannot move it anyway.
            skip_floor: keep > 0.0 || self.view.floor_h <= bias + FLOOR_TOL,
            floor_cut: if keep > 0.0 {
                self.view.floor_h + FLOOR_TOL
            } else {
                bias + FLOOR_TOL
            },
        };

        self.obs.epoch = self.obs.epoch.wrapping_add(1);
        if self.obs.epoch == 0 {
            self.obs.stamp.fill(0);
            self.obs.epoch = 1;
        }
        // A tile whose cells all are at the floor is skipped whole (most of a full pass).
        if p.skip_floor {
            self.mark_live_tiles(p.floor_cut);
        }
        let (mut skipped_floor, dead_tiles) = self.candidates(&p, false);
        if self.obs.touched.is_empty() && skipped_floor == 0 && dead_tiles {
            // Whether only floor cells could explain it decides between a total conflict and
            // no candidate at all: ask the skipped tiles (rare: nothing else matched).
            skipped_floor = self.candidates(&p, true).0;
        }
        self.tally.attempted += 1;
        let snap_offsets = self.cfg.observe.snap_offsets;
        if self.obs.touched.is_empty() && skipped_floor > 0 {
            // Only floor cells could explain it: a total conflict with the belief above the
            // floor (H = bias). Reporting the floor's height instead (what the floor explains it
            // with) lost a Freiburg 079 tracking run (docs/decisions.md).
            if bias < self.cfg.observe.min_consistency {
                self.stats.observations_rejected += 1;
                self.tally.rejected += 1;
                self.tally.rejected_best = self.tally.rejected_best.max(bias);
                return ObserveOutcome::Rejected { consistency: bias };
            }
            self.stats.observations_applied += 1;
            self.tally.applied += 1;
            self.stats.resets_on_collapse += 1;
            self.reset_ignorance();
            return ObserveOutcome::Applied {
                consistency: bias,
                n_cells: 0,
            };
        }
        if self.obs.touched.is_empty() {
            self.stats.observations_unmatched += 1;
            return ObserveOutcome::NoCandidate;
        }
        // Pass 1: the product on the touched cells, into the scratch (with their offsets,
        // before pass 2 overwrites the window), per band of tile rows.
        let (hmax, bmax, hmax_disc) = self.product_pass(bias, keep);
        if hmax < self.cfg.observe.min_consistency {
            self.stats.observations_rejected += 1;
            self.tally.rejected += 1;
            self.tally.rejected_best = self.tally.rejected_best.max(hmax);
            return ObserveOutcome::Rejected { consistency: hmax };
        }
        self.stats.observations_applied += 1;
        self.tally.applied += 1;
        let consistency = hmax - bmax;
        self.tally.consistency = Some(
            self.tally
                .consistency
                .map_or(consistency, |c| c.min(consistency)),
        );
        if hmax <= bias + 1e-4 {
            // Every cell at the floor: the belief collapsed.
            self.stats.resets_on_collapse += 1;
            self.reset_ignorance();
            return ObserveOutcome::Applied {
                consistency: hmax,
                n_cells: 0,
            };
        }
        // Pass 2: write the window, normalised (additively: the conflict 1 − H becomes
        // ignorance). Discounted, the top is also bounded below by what the unexplained cells
        // keep, and so is the floor.
        let top = if keep > 0.0 {
            hmax_disc.max(keep * self.window_max_h())
        } else {
            hmax
        };
        let shift = 1.0 - top;
        let floor = ((self.view.floor_h * keep).max(bias) + shift).min(1.0);
        self.tally.last_shift = shift;
        self.write_pass(shift, floor, bias, snap_offsets, keep);
        self.view.floor_h = floor;
        let n = self.obs.touched.len() as u32;
        ObserveOutcome::Applied {
            consistency: hmax,
            n_cells: n,
        }
    }

    /// Marks the tiles of the window holding a cell above `floor` in `tile_live`.
    fn mark_live_tiles(&mut self, floor: f32) {
        let win = self.view.window;
        let tx = self.model.walls.tiles_x;
        for ty in win.r0 / TILE..=(win.r1 - 1) / TILE {
            self.obs.tile_live[ty * tx + win.c0 / TILE..=ty * tx + (win.c1 - 1) / TILE].fill(false);
        }
        for r in win.r0..win.r1 {
            let row = &self.front.h[r * self.geom.width..(r + 1) * self.geom.width];
            let base = (r / TILE) * tx;
            let mut c = win.c0;
            while c < win.c1 {
                let end = ((c / TILE + 1) * TILE).min(win.c1);
                let t = base + c / TILE;
                if !self.obs.tile_live[t] && row[c..end].iter().any(|&h| h > floor) {
                    self.obs.tile_live[t] = true;
                }
                c = end;
            }
        }
    }

    /// The candidate pass over the window's tiles, in bands of tile rows on the pool (each
    /// band writes only its own cells, and a cell's candidates come in the same order as in
    /// one pass, so the result does not depend on the threads). Fills `touched` in band order.
    /// Returns the candidates that fell on floor cells and whether dead tiles were skipped.
    /// `dead_only`: count the floor candidates of the dead tiles only, touching nothing.
    fn candidates(&mut self, p: &BandParams, dead_only: bool) -> (usize, bool) {
        let win = self.view.window;
        let w = self.geom.width;
        let (tx0, tx1) = (win.c0 / TILE, (win.c1 - 1) / TILE);
        let (ty0, ty1) = (win.r0 / TILE, (win.r1 - 1) / TILE);
        let ctx = TileCtx {
            walls: &self.model.walls,
            wall_turn_rad: &self.model.wall_turn_rad,
            front: &self.front,
            win,
            width: w,
            epoch: self.obs.epoch,
            pick_best: self.cfg.observe.disjoint_candidates_pick_best,
        };
        let tile_live = &self.obs.tile_live;
        let n = self.geom.width * self.geom.height;
        let stamp = SharedMut::new(&mut self.obs.stamp);
        let s_mu = SharedMut::new(&mut self.obs.s_mu);
        let s_beta = SharedMut::new(&mut self.obs.s_beta);
        let s_snap = SharedMut::new(&mut self.obs.s_snap);
        let scratch = CellsShared::new(&mut self.scratch);
        let touched = SharedMut::new(&mut self.obs.band_touched);
        let results = SharedMut::new(&mut self.obs.band_results);
        let band = |k: usize| {
            let ty = ty0 + k;
            let (a, b) = (ty * TILE * w, ((ty + 1) * TILE * w).min(n));
            // SAFETY: band k writes the cells of tile row ty only ([a, b)), its own touched
            // list and result; the arrays are not used otherwise during the run.
            let mut out = unsafe {
                BandOut {
                    base: a,
                    stamp: stamp.range(a, b),
                    s_mu: s_mu.range(a, b),
                    s_beta: s_beta.range(a, b),
                    s_snap: s_snap.range(a, b),
                    scratch: scratch.range(a, b),
                    touched: &mut touched.range(k, k + 1)[0],
                }
            };
            out.touched.clear();
            let (mut skipped, mut dead) = (0usize, false);
            for tx in tx0..=tx1 {
                let live = !p.skip_floor || tile_live[ty * ctx.walls.tiles_x + tx];
                dead |= !live;
                if live != dead_only {
                    skipped += observe_tile(&ctx, p, &mut out, tx, ty, dead_only);
                }
            }
            // SAFETY: result k belongs to band k.
            unsafe { results.range(k, k + 1)[0] = (skipped, dead) };
        };
        let n_bands = ty1 - ty0 + 1;
        if dead_only {
            (0..n_bands).for_each(band);
        } else {
            run_bands(&self.pool, large(win.n_cells()), n_bands, &band);
        }
        self.obs.touched.clear();
        let (mut skipped, mut dead) = (0, false);
        for k in 0..n_bands {
            self.obs
                .touched
                .extend_from_slice(&self.obs.band_touched[k]);
            skipped += self.obs.band_results[k].0;
            dead |= self.obs.band_results[k].1;
        }
        (skipped, dead)
    }
}

impl PossibilityGrid {
    /// The bands of tile rows of the current window: the first tile row and their number.
    fn obs_bands(&self) -> (usize, usize) {
        let win = self.view.window;
        let (ty0, ty1) = (win.r0 / TILE, (win.r1 - 1) / TILE);
        (ty0, ty1 - ty0 + 1)
    }

    /// Pass 1 of the update: the product of each touched cell with its candidate union (with
    /// `keep = 1 − r` > 0: discounted, `max(S, keep)`), into the scratch, and the cells'
    /// offsets saved there; returns the maxima of the undiscounted h and b (the gate's
    /// consistency) and of the discounted h (maxima: the same for any band split).
    fn product_pass(&mut self, bias: f32, keep: f32) -> (f32, f32, f32) {
        let keep_floor = (keep * self.view.floor_h).max(bias);
        let (ty0, n_bands) = self.obs_bands();
        let w = self.geom.width;
        let n = self.geom.width * self.geom.height;
        let front = &self.front;
        let touched = &self.obs.band_touched;
        let scratch = CellsShared::new(&mut self.scratch);
        let maxima = SharedMut::new(&mut self.obs.band_maxima);
        let band = |k: usize| {
            let ty = ty0 + k;
            let (a, b) = (ty * TILE * w, ((ty + 1) * TILE * w).min(n));
            // SAFETY: band k writes the scratch of its own tile row and its own maxima only.
            let (mut out, m) = unsafe { (scratch.range(a, b), &mut maxima.range(k, k + 1)[0]) };
            let (mut hmax, mut bmax, mut hdisc) = (bias, bias, bias);
            for &idx in &touched[k] {
                let i = idx as usize;
                let g = front.get(i);
                let mut r = g.intersect(&out.get(i), bias);
                hmax = hmax.max(r.h);
                bmax = bmax.max(r.b);
                if keep > 0.0 {
                    if r.h < keep * g.h {
                        // G · max(S, 1 − r) is the larger of G · S and (1 − r) · G; one
                        // trapezoid keeps the larger (their hull would widen the heading).
                        r = g.scaled(keep, bias);
                    } else {
                        // Never below what a cell nothing explains keeps (the floor).
                        r.b = r.b.max(keep_floor).min(r.h);
                    }
                }
                hdisc = hdisc.max(r.h);
                out.set(i, r);
                out.ox[i - a] = front.ox[i];
                out.oy[i - a] = front.oy[i];
            }
            *m = (hmax, bmax, hdisc);
        };
        run_bands(&self.pool, large(self.obs.touched.len()), n_bands, &band);
        self.obs.band_maxima[..n_bands]
            .iter()
            .fold((bias, bias, bias), |(h, b, d), &(bh, bb, bd)| {
                (h.max(bh), b.max(bb), d.max(bd))
            })
    }

    /// The largest height of the window's cells.
    pub(super) fn window_max_h(&self) -> f32 {
        let win = self.view.window;
        let mut m = self.view.floor_h;
        for r in win.r0..win.r1 {
            let row = &self.front.h[r * self.geom.width + win.c0..r * self.geom.width + win.c1];
            m = row.iter().fold(m, |m, &h| m.max(h));
        }
        m
    }

    /// Pass 2 of the update: the window's cells no candidate explains get the new floor (rows
    /// flat at the old floor are filled; with `keep = 1 − r` > 0 the other rows' cells keep
    /// `keep` of their heights, normalised), then the touched cells get their normalised
    /// product (and their offsets, snapped onto the observed distance), per band of tile rows.
    fn write_pass(&mut self, shift: f32, floor: f32, bias: f32, snap_offsets: bool, keep: f32) {
        let (ty0, n_bands) = self.obs_bands();
        let win = self.view.window;
        let (w, height) = (self.geom.width, self.geom.height);
        let n = w * height;
        let flat = HeadingTrap::flat(floor);
        // Discounted, a cell at the old floor (within the candidates' cut) lands exactly on
        // the new one: the floor is one value, and rounding must not lift a cell out of it.
        let old_floor_cut = self.view.floor_h + FLOOR_TOL;
        let (scratch, s_beta, s_snap) = (&self.scratch, &self.obs.s_beta, &self.obs.s_snap);
        let touched = &self.obs.band_touched;
        let front = CellsShared::new(&mut self.front);
        let row_floor = SharedMut::new(&mut self.rows.row_floor);
        let band = |k: usize| {
            let ty = ty0 + k;
            let (a, b) = (ty * TILE * w, ((ty + 1) * TILE * w).min(n));
            let (ra, rb) = (ty * TILE, ((ty + 1) * TILE).min(height));
            // SAFETY: band k writes the cells and row flags of its own tile row only.
            let (mut f, rf) = unsafe { (front.range(a, b), row_floor.range(ra, rb)) };
            // Rows already flat at the new floor (the usual case once converged: H = 1, so the
            // floor does not move) are skipped; the others are filled once.
            for r in ra.max(win.r0)..rb.min(win.r1) {
                if keep > 0.0 && rf[r - ra].is_nan() {
                    // Discounted: the cells no candidate explains keep (1 − r) of theirs. A
                    // row that ends flat at the floor is flagged so again (skipped next time).
                    let mut flat_row = true;
                    for i in r * w + win.c0..r * w + win.c1 {
                        let old = f.get(i);
                        let t = if old.h <= old_floor_cut {
                            flat
                        } else {
                            old.scaled_then_shifted(keep, shift, bias)
                        };
                        if t == flat {
                            // As a filled row: a flat cell has no sub-cell position.
                            f.ox[i - a] = 0.0;
                            f.oy[i - a] = 0.0;
                        } else {
                            flat_row = false;
                        }
                        f.set(i, t);
                    }
                    if flat_row {
                        rf[r - ra] = floor;
                    }
                } else if rf[r - ra] != floor {
                    f.fill(r * w + win.c0, r * w + win.c1, flat);
                    rf[r - ra] = floor;
                }
            }
            for &idx in &touched[k] {
                let i = idx as usize;
                let h = (scratch.h[i] + shift).min(1.0);
                let b = (scratch.b[i] + shift).min(h);
                let t = HeadingTrap {
                    h,
                    c: scratch.c[i],
                    core: scratch.core[i],
                    support: scratch.sup[i],
                    b,
                };
                f.set(i, t.clamped(bias));
                rf[i / w - ra] = f32::NAN;
                let (ox, oy) = (scratch.ox[i], scratch.oy[i]);
                let (ox, oy) = if snap_offsets {
                    // Move the sub-cell position along the best wall's normal onto the observed
                    // distance (the observation measures exactly that component).
                    let (sb, cb) = s_beta[i].sin_cos();
                    let corr = s_snap[i] - (ox * cb + oy * sb);
                    (
                        (ox + corr * cb).clamp(-0.5, 0.5),
                        (oy + corr * sb).clamp(-0.5, 0.5),
                    )
                } else {
                    (ox, oy)
                };
                f.ox[i - a] = ox;
                f.oy[i - a] = oy;
            }
        };
        run_bands(&self.pool, large(win.n_cells()), n_bands, &band);
    }
}

/// What the tiles of one observation read.
struct TileCtx<'a> {
    walls: &'a WallTable,
    wall_turn_rad: &'a [f32],
    front: &'a Cells,
    win: Rect,
    width: usize,
    epoch: u32,
    pick_best: bool,
}

/// What a band of tile rows writes: its cells' stamps, best candidates and union, and the
/// cells it touched.
struct BandOut<'a> {
    /// Global index of the band's first cell.
    base: usize,
    stamp: &'a mut [u32],
    s_mu: &'a mut [f32],
    s_beta: &'a mut [f32],
    s_snap: &'a mut [f32],
    scratch: CellsMut<'a>,
    touched: &'a mut Vec<u32>,
}

/// The candidates of one tile of the window: each cell in a band of a wall that passes
/// the along-wall test gets the union of its candidates in the scratch, and is touched.
/// Returns how many candidates fell on floor cells (skipped). `count_only`: only count
/// them, touching nothing.
fn observe_tile(
    ctx: &TileCtx<'_>,
    p: &BandParams,
    out: &mut BandOut<'_>,
    tx: usize,
    ty: usize,
    count_only: bool,
) -> usize {
    let win = ctx.win;
    let t = ctx.walls;
    let tile = ty * t.tiles_x + tx;
    let inside = tx * TILE >= win.c0
        && (tx + 1) * TILE <= win.c1
        && ty * TILE >= win.r0
        && (ty + 1) * TILE <= win.r1;
    let bias = p.bias;
    let epoch = ctx.epoch;
    let mut skipped_floor = 0usize;
    for grp in &t.groups[t.tile_start[tile] as usize..t.tile_start[tile + 1] as usize] {
        // No record of the group in the distance band (most groups of a full pass): the
        // search below would find none.
        if grp.far_m < p.rho - p.hs || grp.near_m > p.rho + p.hs {
            continue;
        }
        let ow = &t.walls[grp.wall as usize];
        if p.min_on_wall > ow.length_m + 2.0 * p.tol {
            continue;
        }
        // The map's uncertainty may turn the wall: the candidate heading is that much
        // less certain.
        let turn = ctx.wall_turn_rad[grp.wall as usize];
        let (core_w, sup_w) = ((p.core_o + turn).min(TAU), (p.sup_o + turn).min(TAU));
        let geo = t.geometry(tile, grp);
        let recs = &t.cell[grp.start as usize..grp.end as usize];
        let lo = recs.partition_point(|&r| geo.dist_m(r) < p.rho - p.hs);
        let hi = lo + recs[lo..].partition_point(|&r| geo.dist_m(r) <= p.rho + p.hs);
        if lo >= hi {
            continue;
        }
        // β = θ on the negative side (the wall lies along +n), θ + π on the positive.
        let c_neg = trapezoid::wrap_positive((ow.theta_rad - p.phi) as f32);
        let c_pos = trapezoid::wrap_positive((ow.theta_rad + std::f64::consts::PI - p.phi) as f32);
        let sig_neg = ow.u_dot_t;
        let beta_neg = ow.theta_rad as f32;
        let beta_pos = beta_neg + std::f32::consts::PI;
        for k in grp.start as usize + lo..grp.start as usize + hi {
            let rec = t.cell[k];
            let (col, row, pos) = geo.cell(rec);
            if !inside && !win.contains(col, row) {
                continue;
            }
            let dist = geo.dist_m(rec);
            let cand_c = if pos { c_pos } else { c_neg };
            let idx = row * ctx.width + col;
            let o = idx - out.base;
            let delta = (dist - p.rho).abs();
            let mu = if delta <= p.hc {
                1.0
            } else {
                1.0 - (1.0 - bias) * (delta - p.hc) / (p.hs - p.hc)
            };
            if mu <= bias {
                continue;
            }
            let sig = if pos { -sig_neg } else { sig_neg };
            let (a, b) = if sig > 0.0 {
                (p.lo_p, p.hi_p)
            } else {
                (-p.hi_p, -p.lo_p)
            };
            let foot = geo.foot_m(rec);
            let (v0, v1) = geo.vis_m(t.vis[k]);
            let on_wall = (foot + b).min(v1 + p.tol) - (foot + a).max(v0 - p.tol);
            if on_wall < p.min_on_wall - 1e-4 {
                continue;
            }
            // A floor cell stays at the floor whatever the candidate (see `skip_floor`).
            if p.skip_floor && ctx.front.h[idx] <= p.floor_cut {
                skipped_floor += 1;
                continue;
            }
            if count_only {
                continue;
            }
            let cand = HeadingTrap {
                h: mu,
                c: cand_c,
                core: core_w,
                support: sup_w,
                b: bias,
            };
            let beta = if pos { beta_pos } else { beta_neg };
            let snap = (dist - p.rho) * p.inv_g;
            if out.stamp[o] != epoch {
                out.stamp[o] = epoch;
                out.touched.push(idx as u32);
                out.s_mu[o] = mu;
                out.s_beta[o] = beta;
                out.s_snap[o] = snap;
                out.scratch.set(idx, cand);
                continue;
            }
            let s = out.scratch.get(idx);
            // Candidates from different walls (typically perpendicular ones at the same
            // distance) whose heading supports do not overlap are alternatives, not one
            // fuzzy heading: their hull would be a wide trapezoid centred between them
            // (45° off for perpendicular walls), and the product would drag the cell's
            // heading there. One trapezoid per cell cannot hold both, so keep the one the
            // cell's belief supports best (μ × prior possibility at its centre);
            // overlapping candidates are united as before.
            let apart = trapezoid::circ_dist(s.c, cand.c) > 0.5 * (s.support + cand.support);
            if apart && ctx.pick_best {
                let prior = ctx.front.get(idx);
                let score_s = s.h * prior.membership(s.c);
                let score_c = cand.h * prior.membership(cand.c);
                if score_c > score_s {
                    out.s_mu[o] = mu;
                    out.s_beta[o] = beta;
                    out.s_snap[o] = snap;
                    out.scratch.set(idx, cand);
                }
                continue;
            }
            if mu > out.s_mu[o] {
                out.s_mu[o] = mu;
                out.s_beta[o] = beta;
                out.s_snap[o] = snap;
            }
            let u = s.union(&cand, bias);
            out.scratch.set(idx, u);
        }
    }
    skipped_floor
}

/// The constants of one observation's sensor model (see [`PossibilityGrid::observe`]).
pub(super) struct BandParams {
    /// Half-widths of the distance band's core and support, metres.
    hc: f32,
    hs: f32,
    /// Heading core and support of the candidates, radians.
    core_o: f32,
    sup_o: f32,
    /// The segment's extent along its line, metres.
    lo_p: f32,
    hi_p: f32,
    min_on_wall: f32,
    tol: f32,
    rho: f32,
    phi: f64,
    inv_g: f32,
    bias: f32,
    /// Cells at or below `floor_cut` (the floor) are not candidates.
    skip_floor: bool,
    floor_cut: f32,
}
