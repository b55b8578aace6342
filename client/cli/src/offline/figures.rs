//! PNG figures of the offline tools, drawn with [`crate::render`].

use std::path::Path;

use anyhow::Result;
use fuzzyloc_core::map::Map;
use fuzzyloc_hw::carmen::CarmenLog;

use super::eval::Evaluation;
use crate::render::{Canvas, Color, WorldRect};

/// Most scan points drawn in one figure (keeps the big logs quick to render).
const MAX_POINTS: usize = 400_000;

fn rect_around(map: &Map, log: Option<&CarmenLog>, idx: &[usize]) -> Result<WorldRect> {
    let mut r = WorldRect::around_map(map, 1.0)?;
    if let Some(log) = log {
        for &i in idx {
            if let Some(t) = log.scans[i].truth {
                r = r.union(&WorldRect::new(
                    t.x_m - 1.0,
                    t.y_m - 1.0,
                    t.x_m + 1.0,
                    t.y_m + 1.0,
                )?);
            }
        }
    }
    Ok(r)
}

/// Scan points of `idx` at their true poses (light grey), the true path (green), the map
/// (black), and a scale bar.
pub fn map_over_scans(
    map: &Map,
    log: Option<&CarmenLog>,
    idx: &[usize],
    px_per_m: f64,
    png: &Path,
) -> Result<()> {
    let mut c = Canvas::new(rect_around(map, log, idx)?, px_per_m, 20, Color::WHITE)?;
    if let Some(log) = log {
        let n_beams: usize = idx.iter().map(|&i| log.scans[i].scan.len()).sum();
        let stride = n_beams.div_ceil(MAX_POINTS).max(1);
        let mut pts = Vec::new();
        let dot = Color::rgba(70, 90, 150, 170);
        for &i in idx {
            let s = &log.scans[i];
            let Some(t) = s.truth else { continue };
            s.scan.points_in_robot_frame(&log.laser_mount, &mut pts);
            for p in pts.iter().step_by(stride) {
                if (p.x * p.x + p.y * p.y) > 30.0 * 30.0 {
                    continue;
                }
                let w = t.transform_point(*p);
                let (x, y) = c.pixel_of(w.x, w.y);
                c.blend_pixel(x, y, dot, 1.0);
            }
        }
        let path: Vec<(f64, f64)> = idx
            .iter()
            .filter_map(|&i| log.scans[i].truth)
            .map(|t| (t.x_m, t.y_m))
            .collect();
        c.polyline(&path, false, Color::GREEN.with_opacity(0.7), 1.0);
    }
    c.map(map, Color::BLACK, 2.0, None);
    c.scale_bar(
        crate::render::nice_scale_length_m(c.world().width_m()),
        Color::BLACK,
    );
    c.save_png(png)?;
    Ok(())
}

/// `trajectory.png` (map, true path green, estimates red; global: one panel for all runs) and
/// `error.png` (position error along the evaluated scans, 0.3 m line in grey).
pub fn evaluation(map: &Map, log: &CarmenLog, ev: &Evaluation, dir: &Path) -> Result<()> {
    let idx: Vec<usize> = ev
        .runs
        .iter()
        .flat_map(|r| r.series.iter().map(|s| s.scan))
        .collect();
    let mut c = Canvas::new(rect_around(map, Some(log), &idx)?, 30.0, 20, Color::WHITE)?;
    c.map(map, Color::BLACK, 1.5, None);
    for r in &ev.runs {
        let truth: Vec<(f64, f64)> = r
            .series
            .iter()
            .map(|s| (s.truth.x_m, s.truth.y_m))
            .collect();
        c.polyline(&truth, false, Color::GREEN, 2.0);
        let from = r.converged_at.unwrap_or(r.series.len());
        let est: Vec<(f64, f64)> = r.series[from..]
            .iter()
            .map(|s| (s.estimate.x_m, s.estimate.y_m))
            .collect();
        c.polyline(&est, false, Color::RED.with_opacity(0.8), 1.0);
        if ev.global_success_ratio.is_some() {
            let s = &r.series[0];
            let colour = if r.success {
                Color::BLUE
            } else {
                Color::MAGENTA
            };
            c.circle(s.truth.x_m, s.truth.y_m, 0.3, colour, 2.0);
        }
    }
    c.scale_bar(
        crate::render::nice_scale_length_m(c.world().width_m()),
        Color::BLACK,
    );
    c.save_png(dir.join("trajectory.png"))?;

    // Error plot: x = evaluated scan number (runs one after another), y = error in metres,
    // clipped at 1 m.
    let n = idx.len().max(2) as f64;
    let y_max = 1.0;
    let world = WorldRect::new(0.0, 0.0, n, y_max)?;
    let px_per_unit = (1200.0 / n).max(0.05);
    // Non-uniform scale: draw in a canvas whose "metres" are scans horizontally; rescale y.
    let y_scale = 300.0 / px_per_unit;
    let mut e = Canvas::new(
        WorldRect::new(0.0, 0.0, world.max_x_m, y_max * y_scale)?,
        px_per_unit,
        20,
        Color::WHITE,
    )?;
    e.line(0.0, 0.3 * y_scale, n, 0.3 * y_scale, Color::GREY, 1.0);
    e.line(
        0.0,
        0.1 * y_scale,
        n,
        0.1 * y_scale,
        Color::GREY.with_opacity(0.5),
        1.0,
    );
    let mut k = 0.0;
    for r in &ev.runs {
        let pts: Vec<(f64, f64)> = r
            .series
            .iter()
            .enumerate()
            .map(|(i, s)| (k + i as f64, s.position_error_m.min(y_max) * y_scale))
            .collect();
        let colour = if ev.global_success_ratio.is_some() && !r.success {
            Color::MAGENTA
        } else {
            Color::RED
        };
        e.polyline(&pts, false, colour, 1.0);
        if let Some(cv) = r.converged_at {
            e.cross(k + cv as f64, pts[cv].1, 6.0, Color::BLUE, 1.0);
        }
        k += r.series.len() as f64;
    }
    if matches!(ev.runs.len(), 1) || ev.global_success_ratio.is_none() {
        // Heading error too (degrees / 10 on the same axis: 10° at the 1 m line).
        for r in &ev.runs {
            let pts: Vec<(f64, f64)> = r
                .series
                .iter()
                .enumerate()
                .map(|(i, s)| (i as f64, (s.heading_error_deg / 10.0).min(y_max) * y_scale))
                .collect();
            e.polyline(&pts, false, Color::ORANGE.with_opacity(0.6), 1.0);
        }
    }
    e.save_png(dir.join("error.png"))?;
    Ok(())
}
