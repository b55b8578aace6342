//! Estimate: centre of gravity of the top region, heading, box, reliability, focus and the
//! hypotheses (connected components); the rejection reset and the next scan's window.

use super::*;

impl PossibilityGrid {
    /// Centre of gravity, heading, box, reliability, focus and hypotheses (paper Section III),
    /// written into `out` without allocating (its hypothesis vector keeps its capacity). Also
    /// records the active region for the next scan's window.
    pub fn estimate(&mut self, out: &mut Estimate) {
        // Only conflicts seen by a full pass count towards the reset: a segment that no wall
        // can explain anywhere is clutter, and the window may simply miss the robot.
        if self.view.full_this_scan && self.tally.rejected > 0 && self.tally.applied == 0 {
            self.tally.scans_all_rejected += 1;
            let limit = self.cfg.observe.reset_after_rejected_scans;
            if limit > 0 && self.tally.scans_all_rejected >= limit {
                self.stats.resets_on_rejection += 1;
                self.tally.scans_all_rejected = 0;
                self.reset_ignorance();
            }
        } else if self.tally.applied > 0 {
            self.tally.scans_all_rejected = 0;
        }
        let win = self.view.window;
        let w = self.geom.width;
        let g = self.geom.g;
        let top = self.cfg.estimate.top_threshold;
        let act_thr = self.view.floor_h + self.cfg.window.active_margin;
        let mut hmax = self.view.floor_h;
        let mut bmax = self.view.floor_h;
        let mut act: Option<Rect> = None;
        self.comp.epoch = self.comp.epoch.wrapping_add(1);
        if self.comp.epoch == 0 {
            self.comp.stamp.fill(0);
            self.comp.epoch = 1;
        }
        let ce = self.comp.epoch;
        self.comp.list.clear();
        let (mut sw, mut sx, mut sy, mut sc, mut ss, mut swid, mut shd) =
            (0f64, 0f64, 0f64, 0f64, 0f64, 0f64, 0f64);
        let (mut bx0, mut bx1, mut by0, mut by1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for r in win.r0..win.r1 {
            for c in win.c0..win.c1 {
                let i = r * w + c;
                let h = self.front.h[i];
                let flat = self.front.core[i] >= TAU;
                hmax = hmax.max(h);
                bmax = bmax.max(self.front.b[i]);
                if h > act_thr {
                    act = Some(Rect::including(act, c, r));
                }
                if h > top {
                    let hw = h as f64;
                    let x = self.geom.origin_x_m + (c as f64 + self.front.ox[i] as f64) * g;
                    let y = self.geom.origin_y_m + (r as f64 + self.front.oy[i] as f64) * g;
                    sw += hw;
                    sx += hw * x;
                    sy += hw * y;
                    swid += hw
                        * (if flat {
                            TAU
                        } else {
                            self.front.core[i] * 0.8 + self.front.sup[i] * 0.2
                        }) as f64;
                    if !flat {
                        // Weighted by possibility and by heading precision: a cell whose
                        // core is a hull of candidates 90° apart says little about heading.
                        let wh = hw / (1.0 + self.front.core[i] as f64 / HEADING_PRECISION_RAD);
                        let (s, co) = (self.front.c[i] as f64).sin_cos();
                        sc += wh * co;
                        ss += wh * s;
                        shd += wh;
                    }
                    bx0 = bx0.min(x);
                    bx1 = bx1.max(x);
                    by0 = by0.min(y);
                    by1 = by1.max(y);
                    if self.comp.stamp[i] != ce {
                        self.flood(c, r, ce);
                    }
                }
            }
        }
        self.view.active = act;
        let reliability_state = (hmax - bmax).max(0.0);
        let mut reliability = self
            .tally
            .consistency
            .map_or(reliability_state, |sc| sc.min(reliability_state));
        if self.cfg.observe.rejected_scans_lower_reliability
            && self.tally.applied == 0
            && self.tally.rejected > 0
        {
            // Every wall of this scan contradicts the belief: it is not a reliable one, even
            // though the belief itself (kept untouched by the gate) is still sharp.
            reliability = reliability.min(self.tally.rejected_best);
        }
        let reliability = reliability.max(0.0) as f64;
        // The reported reliability is also bounded by how much of the scan the belief's best
        // pose explains (the beam observation's consistency): a belief that holds only wrong
        // poses compares them with each other and keeps its sharpness, but explains few
        // beams. The window keeps its own rule (a full pass on every such scan would cost).
        let reported = reliability.min(self.beams.consistency as f64);
        out.reliability = reported;
        out.hypotheses.clear();
        if sw <= 0.0 {
            // No top region: every cell below `top_threshold`. Normalisation restores a peak
            // of 1, but only an applied observation normalises, and predict drops the cells
            // it moves off the map; with the peak below `min_consistency` every observation is
            // then rejected. Run full passes, so that those rejections count towards the
            // reset instead of the window freezing the belief for good (seen on Freiburg 079).
            out.localized = false;
            out.focus = 0.0;
            self.view.force_full = true;
            return;
        }
        let heading = if shd > 0.0 { ss.atan2(sc) } else { 0.0 };
        out.pose.x_m = sx / sw;
        out.pose.y_m = sy / sw;
        out.pose.heading_rad = wrap_angle(heading);
        out.heading_width_rad = swid / sw;
        // Each particle stands for its cell (±g/2) and the band allows another g/2 for the
        // discretisation (the sensor model's cell-size allowance): ±g around the particles.
        let m = self.cfg.estimate.box_margin_cells as f64 * g;
        out.box_min_x_m = bx0 - m;
        out.box_min_y_m = by0 - m;
        out.box_max_x_m = bx1 + m;
        out.box_max_y_m = by1 + m;
        let area = (out.box_max_x_m - out.box_min_x_m) * (out.box_max_y_m - out.box_min_y_m);
        out.focus = (1.0 - area / self.geom.map_area_m2).clamp(0.0, 1.0);
        // Hypotheses: best peaks first (ties: larger, then first in scan order).
        // Unstable sort: no allocation; `first` is unique, so the order is total anyway.
        self.comp.list.sort_unstable_by(|a, b| {
            b.peak
                .total_cmp(&a.peak)
                .then(b.n.cmp(&a.n))
                .then(a.first.cmp(&b.first))
        });
        if self.cfg.estimate.pose_from_best_hypothesis && self.comp.list.len() > 1 {
            let k = &self.comp.list[0];
            out.pose.x_m = k.sx / k.sw;
            out.pose.y_m = k.sy / k.sw;
            if k.sc != 0.0 || k.ss != 0.0 {
                out.pose.heading_rad = wrap_angle(k.ss.atan2(k.sc));
            }
        }
        for k in self.comp.list.iter().take(MAX_HYPOTHESES) {
            let peak = k.peak - self.tally.last_shift;
            out.hypotheses.push(Hypothesis {
                x_m: k.sx / k.sw,
                y_m: k.sy / k.sw,
                heading_rad: if k.sc == 0.0 && k.ss == 0.0 {
                    0.0
                } else {
                    wrap_angle(k.ss.atan2(k.sc))
                },
                box_min_x_m: k.x0 - m,
                box_min_y_m: k.y0 - m,
                box_max_x_m: k.x1 + m,
                box_max_y_m: k.y1 + m,
                peak: peak as f64,
                n_cells: k.n,
            });
        }
        out.localized = self.comp.list.len() == 1
            && reported * out.focus >= self.cfg.estimate.localized_quality;
        // The next scan's window: a full pass when the belief is in conflict or nothing in the
        // window explained this scan's walls (the robot may be elsewhere).
        if reliability < self.cfg.window.full_pass_below_reliability
            || (self.tally.attempted > 0 && self.tally.applied == 0)
        {
            self.view.force_full = true;
        }
    }

    /// 8-connected flood fill of the top region from `(c, r)` within the window.
    fn flood(&mut self, c: usize, r: usize, ce: u32) {
        let win = self.view.window;
        let w = self.geom.width;
        let g = self.geom.g;
        let top = self.cfg.estimate.top_threshold;
        let start = r * w + c;
        self.comp.stack.clear();
        self.comp.stack.push(start as u32);
        self.comp.stamp[start] = ce;
        let mut k = Comp {
            x0: f64::INFINITY,
            x1: f64::NEG_INFINITY,
            y0: f64::INFINITY,
            y1: f64::NEG_INFINITY,
            first: start as u32,
            ..Default::default()
        };
        while let Some(i) = self.comp.stack.pop() {
            let i = i as usize;
            let (cc, rr) = (i % w, i / w);
            let h = self.front.h[i];
            let hw = h as f64;
            k.sw += hw;
            let px = self.geom.origin_x_m + (cc as f64 + self.front.ox[i] as f64) * g;
            let py = self.geom.origin_y_m + (rr as f64 + self.front.oy[i] as f64) * g;
            k.sx += hw * px;
            k.sy += hw * py;
            k.x0 = k.x0.min(px);
            k.x1 = k.x1.max(px);
            k.y0 = k.y0.min(py);
            k.y1 = k.y1.max(py);
            if self.front.core[i] < TAU {
                let wh = hw / (1.0 + self.front.core[i] as f64 / HEADING_PRECISION_RAD);
                let (s, co) = (self.front.c[i] as f64).sin_cos();
                k.sc += wh * co;
                k.ss += wh * s;
            }
            k.peak = k.peak.max(h);
            k.n += 1;

            let rlo = if rr > win.r0 { rr - 1 } else { rr };
            let rhi = if rr + 1 < win.r1 { rr + 1 } else { rr };
            let clo = if cc > win.c0 { cc - 1 } else { cc };
            let chi = if cc + 1 < win.c1 { cc + 1 } else { cc };
            for nr in rlo..=rhi {
                for nc in clo..=chi {
                    let j = nr * w + nc;
                    if self.comp.stamp[j] != ce && self.front.h[j] > top {
                        self.comp.stamp[j] = ce;
                        self.comp.stack.push(j as u32);
                    }
                }
            }
        }
        if self.comp.list.len() < self.comp.list.capacity() {
            self.comp.list.push(k);
        } else if let Some(worst) = self
            .comp
            .list
            .iter_mut()
            .min_by(|a, b| a.peak.total_cmp(&b.peak))
        {
            // Bounded memory: keep the best peaks.
            if k.peak > worst.peak {
                *worst = k;
            }
        }
    }

    /// The number of hypotheses found by the last estimate (before truncation).
    pub fn n_components(&self) -> usize {
        self.comp.list.len()
    }
}
