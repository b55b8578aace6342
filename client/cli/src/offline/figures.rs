//! PNG figures of the offline tools: maps and trajectories drawn with [`crate::render`] inside
//! a [`crate::plot::framed_map`] frame (axes in metres, title, legend), the error plot with
//! plotters.

use std::path::Path;

use anyhow::{Context, Result};
use fuzzyloc_carmen::CarmenLog;
use fuzzyloc_core::map::Map;
use image::RgbaImage;

use super::eval::Evaluation;
use crate::plot::plotters::prelude::*;
use crate::plot::plotters::style::Color as _;
use crate::plot::{self, LegendItem, Mark};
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
/// (black), with axes in metres and a legend.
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
    let mut legend = vec![LegendItem::new("walls", Color::BLACK, Mark::Line)];
    if log.is_some() {
        legend.push(LegendItem::new(
            "scan points at the true poses",
            Color::rgb(70, 90, 150),
            Mark::Fill,
        ));
        legend.push(LegendItem::new("true path", Color::GREEN, Mark::Line));
    }
    let title = format!("map: {} walls", map.walls.len());
    plot::framed_map(&c, &title, None, &legend)?
        .save(png)
        .with_context(|| format!("writing {}", png.display()))?;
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
    let mut legend = vec![
        LegendItem::new("walls", Color::BLACK, Mark::Line),
        LegendItem::new("true path", Color::GREEN, Mark::Line),
        LegendItem::new("estimate (converged)", Color::RED, Mark::Line),
    ];
    if ev.global_success_ratio.is_some() {
        legend.push(LegendItem::new("start, succeeded", Color::BLUE, Mark::Box));
        legend.push(LegendItem::new("start, failed", Color::MAGENTA, Mark::Box));
    }
    let p = dir.join("trajectory.png");
    plot::framed_map(&c, "evaluation: truth and estimates", None, &legend)?
        .save(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    let p = dir.join("error.png");
    error_figure(ev)?
        .save(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    Ok(())
}

/// One panel of `error.png`: series name, y axis title, axis maximum, targets, the value.
type Panel = (
    &'static str,
    &'static str,
    f64,
    Vec<(f64, &'static str)>,
    fn(&super::eval::Scored) -> f64,
);

/// Size of `error.png`, pixels.
pub const ERROR_SIZE: (u32, u32) = (1200, 720);

/// `error.png`: position error (m, top, clipped at 1 m) and heading error (°, bottom, clipped
/// at 20°) along the evaluated scans (the runs one after another), with the protocol's
/// tracking targets (docs/real-data.md: p95 ≤ 0.25 m, p95 ≤ 5°) and the 0.3 m success bound
/// dashed and labelled, and the scan of convergence of each run as a blue cross.
pub fn error_figure(ev: &Evaluation) -> Result<RgbaImage> {
    let n = ev.runs.iter().map(|r| r.series.len()).sum::<usize>().max(2) as f64;
    let global = ev.global_success_ratio.is_some();
    let panels: [Panel; 2] = [
        (
            "position error",
            "position error (m)",
            1.0,
            vec![
                (0.25, "tracking target p95 ≤ 0.25 m"),
                (0.3, "success bound 0.3 m"),
            ],
            |s| s.score.position_error_m,
        ),
        (
            "heading error",
            "heading error (°)",
            20.0,
            vec![(5.0, "tracking target p95 ≤ 5°")],
            |s| s.score.heading_error_deg,
        ),
    ];
    let (w, h) = ERROR_SIZE;
    let image = plot::draw(w, h, |root| {
        root.draw_text(
            "Error along the evaluated scans (values above the axis drawn at its top)",
            &plot::title_font(18),
            (70, 10),
        )
        .map_err(plot::err)?;
        let halves = root.clone().margin(36, 0, 0, 0).split_evenly((2, 1));
        for (area, (name, y_desc, y_max, targets, value)) in halves.iter().zip(panels) {
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .margin_right(20)
                .x_label_area_size(42)
                .y_label_area_size(62)
                .build_cartesian_2d(0.0..n, 0.0..y_max)
                .map_err(plot::err)?;
            chart
                .configure_mesh()
                .light_line_style(RGBAColor(0, 0, 0, 0.04))
                .bold_line_style(RGBAColor(0, 0, 0, 0.12))
                .x_desc(if global {
                    "evaluated scan (runs one after another)"
                } else {
                    "evaluated scan"
                })
                .y_desc(y_desc)
                .x_label_formatter(&|v| format!("{v:.0}"))
                .label_style(plot::font(13))
                .axis_desc_style(plot::font(14))
                .draw()
                .map_err(plot::err)?;
            let mut k = 0.0;
            let (mut labelled_ok, mut labelled_bad, mut labelled_conv) = (false, false, false);
            for r in &ev.runs {
                let failed = global && !r.success;
                let c = plot::rgba(if failed { Color::MAGENTA } else { Color::RED });
                let pts: Vec<(f64, f64)> = r
                    .series
                    .iter()
                    .enumerate()
                    .map(|(i, s)| (k + i as f64, value(s).min(y_max)))
                    .collect();
                let drawn = chart
                    .draw_series(LineSeries::new(pts.iter().copied(), c.stroke_width(1)))
                    .map_err(plot::err)?;
                let first = if failed {
                    &mut labelled_bad
                } else {
                    &mut labelled_ok
                };
                if !*first {
                    *first = true;
                    let label = match (global, failed) {
                        (false, _) => name.to_string(),
                        (true, false) => format!("{name}, successful start"),
                        (true, true) => format!("{name}, failed start"),
                    };
                    drawn.label(label).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                    });
                }
                if let Some(cv) = r.converged_at.filter(|&cv| cv < pts.len()) {
                    let blue = plot::rgba(Color::BLUE);
                    let drawn = chart
                        .draw_series([Cross::new(pts[cv], 5, blue.stroke_width(2))])
                        .map_err(plot::err)?;
                    if !labelled_conv {
                        labelled_conv = true;
                        drawn
                            .label("converged")
                            .legend(move |(x, y)| Cross::new((x + 9, y), 5, blue.stroke_width(2)));
                    }
                }
                k += r.series.len() as f64;
            }
            plot::target_lines_and_legend(&mut chart, n, &targets, Color::ORANGE, Color::GREY)?;
        }
        Ok(())
    })?;
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::super::eval::{Run, Scored};
    use super::*;
    use fuzzyloc_core::geometry::Pose2;

    #[test]
    fn map_render_is_framed_with_axes_and_legend() {
        let map = fuzzyloc_core::map::builtin("office").unwrap();
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("office.png");
        map_over_scans(&map, None, &[], 20.0, &png).unwrap();
        let img = image::open(&png).unwrap().to_rgba8();
        // The office with 1 m around it at 20 px/m plus the 20 px margin, in the frame.
        let r = WorldRect::around_map(&map, 1.0).unwrap();
        let (cw, ch) = Canvas::size_for(&r, 20.0, 20);
        assert_eq!((img.width(), img.height()), plot::framed_size(cw, ch));
        let f = plot::MAP_FRAME;
        let dark = |x0: u32, y0: u32, x1: u32, y1: u32| {
            (y0..y1)
                .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                .filter(|&(x, y)| img.get_pixel(x, y).0[0] < 128)
                .count()
        };
        assert!(dark(0, f.top, f.left - 2, f.top + ch) > 50, "y axis labels");
        assert!(
            dark(f.left, f.top + ch + 2, f.left + cw, img.height()) > 50,
            "x axis labels"
        );
        assert!(
            dark(f.left + cw + 4, f.top, img.width(), f.top + 20) > 20,
            "legend"
        );
        assert!(dark(f.left, f.top, f.left + cw, f.top + ch) > 500, "walls");
    }

    #[test]
    fn error_figure_has_axes_targets_and_legend() {
        let series: Vec<Scored> = (0..300)
            .map(|i| Scored {
                scan: i,
                truth: Pose2::new(0.0, 0.0, 0.0),
                estimate: Pose2::new(0.0, 0.0, 0.0),
                score: fuzzyloc_score::PoseScore {
                    position_error_m: 0.05 + 0.02 * (i as f64 * 0.1).sin(),
                    heading_error_deg: 1.0,
                    truth_in_box: true,
                    truth_in_2sigma: true,
                    heading_in_2sigma: true,
                },
                localized: true,
                cycle_ms: 1.0,
                path_m: i as f64 * 0.1,
                n_segments: 5,
            })
            .collect();
        let ev = Evaluation {
            runs: vec![Run {
                series,
                converged_at: Some(3),
                success: true,
                ..Default::default()
            }],
            ..Default::default()
        };
        let img = error_figure(&ev).unwrap();
        assert_eq!((img.width(), img.height()), ERROR_SIZE);
        let count = |y0: u32, y1: u32, f: &dyn Fn([u8; 4]) -> bool| {
            (y0..y1)
                .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
                .filter(|&(x, y)| f(img.get_pixel(x, y).0))
                .count()
        };
        let orange = |p: [u8; 4]| p[0] > 200 && (100..180).contains(&p[1]) && p[2] < 80;
        let red = |p: [u8; 4]| p[0] > 180 && p[1] < 80 && p[2] < 80;
        let blue = |p: [u8; 4]| p[2] > 180 && p[0] < 80;
        let half = img.height() / 2;
        for (y0, y1) in [(36, half), (half, img.height())] {
            assert!(count(y0, y1, &orange) > 100, "target line");
            assert!(count(y0, y1, &red) > 100, "series");
            assert!(count(y0, y1, &blue) > 5, "convergence mark");
        }
        // Tick labels on the left.
        let left = (36..img.height())
            .flat_map(|y| (0..60).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0[0] < 128)
            .count();
        assert!(left > 100);
    }
}
