//! The active window: which cells a scan's operations cover (cost in proportion to the
//! belief's extent, not the map's area).

use super::*;

impl PossibilityGrid {
    /// Starts a scan: chooses a full pass or the active window for this scan's operations.
    pub fn begin_scan(&mut self) {
        let w = &self.cfg.window;
        let full = !w.enabled
            || self.view.force_full
            || self.view.active.is_none()
            || (w.full_pass_every > 0 && self.view.scans_since_full + 1 >= w.full_pass_every);
        self.view.full_this_scan = full;
        self.view.force_full = false;
        if full {
            self.view.scans_since_full = 0;
            self.stats.full_passes += 1;
        } else {
            self.view.scans_since_full += 1;
            self.stats.window_passes += 1;
        }
        self.tally.consistency = None;
        self.tally.attempted = 0;
        self.tally.applied = 0;
        self.tally.rejected = 0;
        self.tally.rejected_best = 0.0;
        let target = if full {
            self.geom.inner
        } else {
            self.view
                .active
                .unwrap_or(self.geom.inner)
                .grow(1, &self.geom.inner)
        };
        self.set_window(target);
    }

    /// Moves the window to `new`: cells entering it take the logical floor, cells leaving it
    /// are stored at the bias (both buffers, so buffer swaps keep the outside consistent).
    pub(super) fn set_window(&mut self, new: Rect) {
        let old = self.view.window;
        if old == new {
            return;
        }
        self.rows.row_floor.fill(f32::NAN);
        let (fl, bias, w) = (self.view.floor_h, self.cfg.bias, self.geom.width);
        for r in new.r0..new.r1 {
            for c in new.c0..new.c1 {
                if !old.contains(c, r) {
                    self.front.set_flat(r * w + c, fl);
                    self.back.set_flat(r * w + c, fl);
                }
            }
        }
        for r in old.r0..old.r1 {
            for c in old.c0..old.c1 {
                if !new.contains(c, r) {
                    self.front.set_flat(r * w + c, bias);
                    self.back.set_flat(r * w + c, bias);
                }
            }
        }
        self.view.window = new;
    }
}
