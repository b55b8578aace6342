//! The report's PNG figures, like the paper's, each with a title, axes with units and a legend
//! (plotters, see `fuzzyloc_figures::plot`):
//! - `trajectory.png`: the map (walls black, clutter grey) with axes in metres, the true
//!   trajectory (green, circle at the start), the estimated one (red) and the uncertainty boxes
//!   (blue) every second (Fig. 9a, 11a);
//! - `errors.png`: position error (m, top) and heading error (degrees, bottom) over time (s)
//!   (Fig. 10, 12), with the converging phase shaded grey, kidnap recovery orange, faults red,
//!   and the targets of the scenario kind ([`error_targets`]) as labelled dashed lines;
//! - `beliefs.png`: a sequence of belief snapshots (possibility grid, dark = high, shown as
//!   `((h − min) / (max − min))^0.3` so that low possibilities stay visible, with that colour
//!   scale beside it), each with the LPS segments seen (blue: wall segments that feed the grid,
//!   cyan: the rest; placed at the daemon's pose), the estimate's box (red) and the truth (green
//!   cross) (Fig. 9b–c), axes in metres and a legend.
//!
//! Error axes are scaled to the 99th percentile of the scored errors (at least the targets), so
//! a single outlier does not flatten the plot; values above are drawn at the top.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::map::{Clutter, Map};
use fuzzyloc_figures::plot::plotters::prelude::*;
use fuzzyloc_figures::plot::plotters::style::Color as _;
use fuzzyloc_figures::plot::{self, ColorScale, LegendItem, Mark};
use fuzzyloc_figures::render::{Canvas, Color, ColorMap, GridView, HeatMapStyle, WorldRect};
use image::RgbaImage;

use super::scorer::{EstimateRecord, Evaluation, FaultWindow, Phase, ScoredEstimate};

/// One belief snapshot kept by the live scorer.
#[derive(Debug, Clone, PartialEq)]
pub struct BeliefSnapshot {
    /// Seconds since the first truth sample.
    pub t_s: f64,
    pub width: u32,
    pub height: u32,
    pub cell_size_m: f64,
    /// World position of the centre of cell (0, 0).
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    /// Cell possibilities (heights), index = row·width + col.
    pub heights: Vec<f32>,
    /// Time of the scan after which it was taken (monotonic ns).
    pub stamp_ns: u64,
    /// The estimate published for the same scan, if any.
    pub estimate: Option<EstimateRecord>,
    pub truth: Option<Pose2>,
    /// The robot pose the daemon placed the LPS at (falls back to the estimate).
    pub segments_pose: Option<Pose2>,
    /// The LPS segments at that time, robot frame, (x1, y1, x2, y2) and "passed the wall
    /// filter".
    pub segments_robot: Vec<([f64; 4], bool)>,
}

/// Pixels per metre so that the longer side of `world` is about `side_px`.
fn scale_for(world: &WorldRect, side_px: f64) -> f64 {
    (side_px / world.width_m().max(world.height_m())).clamp(5.0, 200.0)
}

const TRUTH: Color = Color::rgb(30, 160, 60);
const ESTIMATE: Color = Color::rgb(220, 30, 30);
const BOX: Color = Color::rgba(30, 80, 220, 150);
/// Display exponent of the possibilities in `beliefs.png`.
const BELIEF_GAMMA: f32 = 0.3;
const CLUTTER: Color = Color::rgb(150, 150, 150);
const SERIES: Color = Color::rgb(30, 80, 220);
const TARGET_P95: Color = Color::rgb(245, 140, 20);
const TARGET_MAX: Color = Color::rgb(200, 40, 200);
const CONVERGING: Color = Color::rgba(0, 0, 0, 40);
const KIDNAPPED: Color = Color::rgba(245, 140, 20, 70);
const FAULT: Color = Color::rgba(230, 60, 60, 60);

/// The error targets of a scenario kind drawn on `errors.png`, taken from its targets
/// ([`super::report::targets_of`]): (value, label) for position (m) and heading (degrees).
pub fn error_targets(kind: &str) -> [Vec<(f64, String)>; 2] {
    use super::report::{Bound, Metric};
    let mut out = [Vec::new(), Vec::new()];
    for t in super::report::targets_of(kind) {
        let (panel, what, unit) = match t.metric {
            Metric::PositionP95 => (0, "p95", " m"),
            Metric::PositionMax => (0, "max", " m"),
            Metric::PositionP95AfterFaults => (0, "p95 after faults", " m"),
            Metric::HeadingP95 => (1, "p95", "°"),
            Metric::HeadingMax => (1, "max", "°"),
            _ => continue,
        };
        let (Bound::AtMost(v) | Bound::Below(v)) = t.bound else {
            continue;
        };
        // Metres to the centimetre, degrees as written.
        let shown = if unit == " m" {
            format!("{v:.2}")
        } else {
            format!("{v}")
        };
        out[panel].push((v, format!("target {what} ≤ {shown}{unit}")));
    }
    out
}

/// Writes the three figures into `dir`; returns their paths. `kind` chooses the targets drawn
/// on the error plot (see [`error_targets`]).
pub fn write_all(
    dir: &Path,
    world: &Map,
    ev: &Evaluation,
    faults: &[FaultWindow],
    beliefs: &[BeliefSnapshot],
    kind: &str,
) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let p = dir.join("trajectory.png");
    trajectory(world, ev)?
        .image
        .save(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    out.push(p);
    let p = dir.join("errors.png");
    errors(ev, faults, kind)?
        .save(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    out.push(p);
    if !beliefs.is_empty() {
        let p = dir.join("beliefs.png");
        belief_sequence(world, beliefs)?
            .save(&p)
            .with_context(|| format!("writing {}", p.display()))?;
        out.push(p);
    }
    Ok(out)
}

/// A figure and where its world points are, pixels (for tests and annotations).
pub struct MapFigure {
    pub image: RgbaImage,
    /// Pixel of world (0, 0) and pixels per metre along x and y (y is negative: image rows
    /// grow downwards).
    origin_px: (f64, f64),
    scale: (f64, f64),
}

impl MapFigure {
    /// The pixel of a world point (m).
    pub fn pixel_of(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        (
            (self.origin_px.0 + x_m * self.scale.0).round() as i64,
            (self.origin_px.1 + y_m * self.scale.1).round() as i64,
        )
    }
}

/// Margins of the trajectory figure: y axis, legend, title, x axis (px).
const TRAJ_LEFT: u32 = 64;
const TRAJ_RIGHT: u32 = 220;
const TRAJ_TOP: u32 = 40;
const TRAJ_BOTTOM: u32 = 50;

/// Fig. 9a / 11a: map, true and estimated trajectories, uncertainty boxes; axes in metres at
/// one scale for x and y, a legend on the right.
pub fn trajectory(world: &Map, ev: &Evaluation) -> Result<MapFigure> {
    let rect = WorldRect::around_map(world, 0.5)?;
    let ppm = scale_for(&rect, 1000.0);
    let (pw, ph) = (
        (rect.width_m() * ppm).ceil() as u32,
        (rect.height_m() * ppm).ceil() as u32,
    );
    let (w, h) = (TRAJ_LEFT + pw + TRAJ_RIGHT, TRAJ_TOP + ph + TRAJ_BOTTOM);
    let mut corners = ((0, 0), (0, 0));
    let image = plot::draw(w, h, |root| {
        let mut chart = ChartBuilder::on(root)
            .margin_top(TRAJ_TOP)
            .margin_right(TRAJ_RIGHT)
            .y_label_area_size(TRAJ_LEFT)
            .x_label_area_size(TRAJ_BOTTOM)
            .build_cartesian_2d(rect.min_x_m..rect.max_x_m, rect.min_y_m..rect.max_y_m)
            .map_err(plot::err)?;
        chart
            .configure_mesh()
            .light_line_style(RGBAColor(0, 0, 0, 0.04))
            .bold_line_style(RGBAColor(0, 0, 0, 0.10))
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(plot::font(13))
            .axis_desc_style(plot::font(14))
            .draw()
            .map_err(plot::err)?;
        corners = (
            chart.backend_coord(&(0.0, 0.0)),
            chart.backend_coord(&(1.0, 1.0)),
        );
        let seg = |a: (f64, f64), b: (f64, f64), c: Color, w: u32| {
            PathElement::new(vec![a, b], plot::rgba(c).stroke_width(w))
        };
        chart
            .draw_series(
                world
                    .walls
                    .iter()
                    .map(|wl| seg((wl.a.x, wl.a.y), (wl.b.x, wl.b.y), Color::BLACK, 2)),
            )
            .map_err(plot::err)?;
        for c in &world.clutter {
            let pts: Vec<(f64, f64)> = match *c {
                Clutter::Box { .. } => {
                    let e = c.edges();
                    e.iter()
                        .map(|e| (e.a.x, e.a.y))
                        .chain(e.first().map(|e| (e.a.x, e.a.y)))
                        .collect()
                }
                Clutter::Circle { centre, radius_m } => (0..=32)
                    .map(|k| {
                        let a = k as f64 * std::f64::consts::TAU / 32.0;
                        (centre.x + radius_m * a.cos(), centre.y + radius_m * a.sin())
                    })
                    .collect(),
            };
            chart
                .draw_series(std::iter::once(PathElement::new(
                    pts,
                    plot::rgba(CLUTTER).stroke_width(1),
                )))
                .map_err(plot::err)?;
        }
        // Uncertainty boxes about once a second, localized estimates after convergence only.
        let mut next_t = f64::NEG_INFINITY;
        let mut boxes = Vec::new();
        for s in ev
            .series
            .iter()
            .filter(|s| s.phase != Phase::Converging && s.estimate.localized)
        {
            if s.t_s >= next_t {
                let e = &s.estimate;
                if WorldRect::new(e.box_min_x_m, e.box_min_y_m, e.box_max_x_m, e.box_max_y_m)
                    .is_ok()
                {
                    boxes.push(Rectangle::new(
                        [
                            (e.box_min_x_m, e.box_min_y_m),
                            (e.box_max_x_m, e.box_max_y_m),
                        ],
                        plot::rgba(BOX).stroke_width(1),
                    ));
                }
                next_t = s.t_s + 1.0;
            }
        }
        chart.draw_series(boxes).map_err(plot::err)?;
        // Truth, split at teleports (no line across a kidnap).
        for part in split_at_jumps(ev.truth.iter().map(|t| (t.pose.x_m, t.pose.y_m)), 0.5) {
            chart
                .draw_series(LineSeries::new(part, plot::rgba(TRUTH).stroke_width(2)))
                .map_err(plot::err)?;
        }
        // Estimates from convergence on (before it they jump around the map).
        let est = ev
            .series
            .iter()
            .filter(|s| s.phase != Phase::Converging)
            .map(|s| (s.estimate.pose.x_m, s.estimate.pose.y_m));
        for part in split_at_jumps(est, 0.5) {
            chart
                .draw_series(LineSeries::new(part, plot::rgba(ESTIMATE).stroke_width(1)))
                .map_err(plot::err)?;
        }
        if let Some(t) = ev.truth.first() {
            let p = t.pose;
            let tip = (
                p.x_m + 0.3 * p.heading_rad.cos(),
                p.y_m + 0.3 * p.heading_rad.sin(),
            );
            chart
                .draw_series([Circle::new(
                    (p.x_m, p.y_m),
                    5,
                    plot::rgba(TRUTH).stroke_width(2),
                )])
                .map_err(plot::err)?;
            chart
                .draw_series(std::iter::once(seg((p.x_m, p.y_m), tip, TRUTH, 2)))
                .map_err(plot::err)?;
        }
        root.draw_text(
            "Trajectories: truth and estimate",
            &plot::title_font(18),
            (TRAJ_LEFT as i32, 10),
        )
        .map_err(plot::err)?;
        plot::draw_legend(
            root,
            (TRAJ_LEFT + pw) as i32 + 16,
            TRAJ_TOP as i32,
            &[
                LegendItem::new("walls", Color::BLACK, Mark::Line),
                LegendItem::new("clutter", CLUTTER, Mark::Line),
                LegendItem::new("truth (○ start)", TRUTH, Mark::Line),
                LegendItem::new("estimate (converged)", ESTIMATE, Mark::Line),
                LegendItem::new("estimate box, every 1 s", BOX, Mark::Box),
            ],
        )
    })?;
    let ((x0, y0), (x1, y1)) = corners;
    Ok(MapFigure {
        image,
        origin_px: (x0 as f64, y0 as f64),
        scale: ((x1 - x0) as f64, (y1 - y0) as f64),
    })
}

fn split_at_jumps(points: impl Iterator<Item = (f64, f64)>, jump_m: f64) -> Vec<Vec<(f64, f64)>> {
    let mut parts: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    for p in points {
        let cur = parts.last_mut().expect("never empty");
        if let Some(&q) = cur.last() {
            if (p.0 - q.0).hypot(p.1 - q.1) > jump_m {
                parts.push(vec![p]);
                continue;
            }
        }
        cur.push(p);
    }
    parts.retain(|p| p.len() > 1);
    parts
}

/// A "nice" axis maximum (1, 1.5, 2, 3, 4, 5, 6 or 8 × 10^k) at or above `v`.
pub fn nice_ceiling(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let e = 10f64.powf(v.log10().floor());
    for m in [1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0] {
        if m * e >= v * (1.0 - 1e-12) {
            return m * e;
        }
    }
    10.0 * e
}

/// One panel of `errors.png`: series name, y axis title, axis maximum, targets, the value.
type ErrorPanel<'a> = (
    &'a str,
    &'a str,
    f64,
    &'a [(f64, &'a str)],
    fn(&ScoredEstimate) -> f64,
);

/// Size of `errors.png`, pixels.
pub const ERRORS_SIZE: (u32, u32) = (1100, 720);
/// Top of the two panels (the title is above), px.
const ERRORS_TITLE_PX: u32 = 36;

/// Fig. 10 / 12: position (m, top) and heading (degrees, bottom) error over time (s), the
/// phases as background bands, the targets of `kind` as dashed lines, each with a legend.
pub fn errors(ev: &Evaluation, faults: &[FaultWindow], kind: &str) -> Result<RgbaImage> {
    let t_max = nice_ceiling(ev.series.iter().map(|s| s.t_s).fold(1.0, f64::max));
    let t0_ns = ev.truth.first().map(|t| t.stamp_ns).unwrap_or(0);
    let [pos_targets, head_targets] = error_targets(kind);
    let pos_targets: Vec<(f64, &str)> = pos_targets.iter().map(|(v, l)| (*v, l.as_str())).collect();
    let head_targets: Vec<(f64, &str)> =
        head_targets.iter().map(|(v, l)| (*v, l.as_str())).collect();
    let scored = |s: &&ScoredEstimate| s.phase != Phase::Converging;
    let max_of = |f: &dyn Fn(&ScoredEstimate) -> f64| {
        let v: Vec<f64> = ev.series.iter().filter(scored).map(f).collect();
        let s = super::stats::sorted_finite(&v);
        super::stats::quantile_sorted(&s, 0.99).unwrap_or(0.0)
    };
    let top_target = |t: &[(f64, &str)], floor: f64| t.iter().map(|x| x.0).fold(floor, f64::max);
    let pos_max =
        nice_ceiling(max_of(&|s| s.score.position_error_m).max(top_target(&pos_targets, 0.2)));
    let head_max =
        nice_ceiling(max_of(&|s| s.score.heading_error_deg).max(top_target(&head_targets, 6.0)));
    let panels: [ErrorPanel<'_>; 2] = [
        (
            "position error",
            "position error (m)",
            pos_max,
            &pos_targets,
            |s| s.score.position_error_m,
        ),
        (
            "heading error",
            "heading error (°)",
            head_max,
            &head_targets,
            |s| s.score.heading_error_deg,
        ),
    ];
    let (w, h) = ERRORS_SIZE;
    let image = plot::draw(w, h, |root| {
        root.draw_text(
            "Localization error over time (axes cut at the 99th percentile)",
            &plot::title_font(18),
            (70, 10),
        )
        .map_err(plot::err)?;
        let body = root.clone().margin(ERRORS_TITLE_PX, 0, 0, 0);
        let halves = body.split_evenly((2, 1));
        for (area, (name, y_desc, v_max, targets, value)) in halves.iter().zip(panels) {
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .margin_right(20)
                .x_label_area_size(42)
                .y_label_area_size(62)
                .build_cartesian_2d(0.0..t_max, 0.0..v_max)
                .map_err(plot::err)?;
            chart
                .configure_mesh()
                .light_line_style(RGBAColor(0, 0, 0, 0.04))
                .bold_line_style(RGBAColor(0, 0, 0, 0.12))
                .x_desc("time (s)")
                .y_desc(y_desc)
                .label_style(plot::font(13))
                .axis_desc_style(plot::font(14))
                .draw()
                .map_err(plot::err)?;
            // Phases and faults as background bands.
            let band = |a: f64, b: f64, c: Color| {
                Rectangle::new([(a, 0.0), (b, v_max)], plot::rgba(c).filled())
            };
            let mut bands = Vec::new();
            let mut cur: Option<(Phase, f64, f64)> = None;
            for s in &ev.series {
                match cur {
                    Some((ph, a, _)) if ph == s.phase => cur = Some((ph, a, s.t_s)),
                    _ => {
                        bands.extend(cur);
                        cur = Some((s.phase, s.t_s, s.t_s));
                    }
                }
            }
            bands.extend(cur);
            let mut legend_bands = [false; 3];
            for (ph, a, b) in bands {
                let (c, k) = match ph {
                    Phase::Converging => (CONVERGING, 0),
                    Phase::Kidnapped => (KIDNAPPED, 1),
                    Phase::Tracking => continue,
                };
                legend_bands[k] = true;
                chart.draw_series([band(a, b, c)]).map_err(plot::err)?;
            }
            let ts = |ns: u64| (ns as f64 - t0_ns as f64) * 1e-9;
            for f in faults {
                legend_bands[2] = true;
                chart
                    .draw_series([band(ts(f.start_ns), ts(f.end_ns), FAULT)])
                    .map_err(plot::err)?;
            }
            // Legend entries of the bands (empty series that only carry a label).
            for (on, label, c) in [
                (legend_bands[0], "converging", CONVERGING),
                (legend_bands[1], "kidnap recovery", KIDNAPPED),
                (legend_bands[2], "fault injected", FAULT),
            ] {
                if on {
                    chart
                        .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
                        .map_err(plot::err)?
                        .label(label)
                        .legend(move |(x, y)| {
                            Rectangle::new([(x, y - 5), (x + 18, y + 5)], plot::rgba(c).filled())
                        });
                }
            }
            // The series, broken where there is no truth or no pose for more than half a
            // second; values above the axis are drawn at its top.
            let mut parts: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
            let mut prev_t = f64::NEG_INFINITY;
            for s in &ev.series {
                let v = value(s);
                if !v.is_finite() {
                    prev_t = f64::NEG_INFINITY;
                    continue;
                }
                if s.t_s - prev_t > 0.5 && !parts.last().expect("never empty").is_empty() {
                    parts.push(Vec::new());
                }
                parts
                    .last_mut()
                    .expect("never empty")
                    .push((s.t_s, v.min(v_max)));
                prev_t = s.t_s;
            }
            let style = plot::rgba(SERIES).stroke_width(1);
            for (k, part) in parts.into_iter().filter(|p| !p.is_empty()).enumerate() {
                let drawn = if part.len() == 1 {
                    chart
                        .draw_series(part.iter().map(|&p| Circle::new(p, 1, style.filled())))
                        .map_err(plot::err)?
                } else {
                    chart
                        .draw_series(LineSeries::new(part, style))
                        .map_err(plot::err)?
                };
                if k == 0 {
                    drawn.label(name).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], style.stroke_width(2))
                    });
                }
            }
            // Targets, dashed and labelled, and the legend.
            plot::target_lines_and_legend(&mut chart, t_max, targets, TARGET_P95, TARGET_MAX)?;
        }
        Ok(())
    })?;
    Ok(image)
}

/// Fig. 9b–c: belief snapshots in a mosaic of up to 3 columns.
pub fn belief_sequence(world: &Map, beliefs: &[BeliefSnapshot]) -> Result<RgbaImage> {
    let rect = WorldRect::around_map(world, 0.3)?;
    let cols = beliefs.len().min(3) as u32;
    let rows = (beliefs.len() as u32).div_ceil(3);
    let ppm = scale_for(&rect, if cols >= 3 { 420.0 } else { 600.0 });
    let scale = ColorScale {
        color_map: ColorMap::Grey,
        gamma: BELIEF_GAMMA,
        label: "possibility (min..max → 0..1)".into(),
    };
    let legend = [
        LegendItem::new("walls", Color::BLACK, Mark::Line),
        LegendItem::new("clutter", CLUTTER, Mark::Line),
        LegendItem::new("LPS wall segments", Color::BLUE, Mark::Line),
        LegendItem::new("other LPS segments", Color::CYAN, Mark::Line),
        LegendItem::new("estimate and its box", ESTIMATE, Mark::Box),
        LegendItem::new("truth", TRUTH, Mark::Cross),
    ];
    let panels: Vec<RgbaImage> = beliefs
        .iter()
        .map(|b| {
            let c = belief_panel(world, rect, ppm, b)?;
            Ok(plot::framed_map(
                &c,
                &format!("belief at {:.1} s", b.t_s),
                Some(&scale),
                &legend,
            )?)
        })
        .collect::<Result<_>>()?;
    let (pw, ph) = (panels[0].width(), panels[0].height());
    let gap = 6;
    let mut img = RgbaImage::from_pixel(
        cols * pw + (cols + 1) * gap,
        rows * ph + (rows + 1) * gap,
        image::Rgba([255, 255, 255, 255]),
    );
    for (i, p) in panels.iter().enumerate() {
        let (c, r) = (i as u32 % 3, i as u32 / 3);
        let x = gap + c * (pw + gap);
        let y = gap + r * (ph + gap);
        image::imageops::overlay(&mut img, p, x.into(), y.into());
    }
    Ok(img)
}

fn belief_panel(world: &Map, rect: WorldRect, ppm: f64, b: &BeliefSnapshot) -> Result<Canvas> {
    let mut c = Canvas::new(rect, ppm, 8, Color::WHITE)?;
    // Normalised to the snapshot's own range (the floor is the bias), then the gamma.
    let finite = || b.heights.iter().copied().filter(|v| v.is_finite());
    let lo = finite().fold(f32::INFINITY, f32::min);
    let hi = finite().fold(f32::NEG_INFINITY, f32::max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let shown: Vec<f32> = b
        .heights
        .iter()
        .map(|h| ((h - lo) / span).clamp(0.0, 1.0).powf(BELIEF_GAMMA))
        .collect();
    let grid = GridView::new(
        b.width,
        b.height,
        b.cell_size_m,
        b.origin_x_m,
        b.origin_y_m,
        &shown,
    )?;
    c.heat_map(
        &grid,
        &HeatMapStyle::new(ColorMap::Grey)
            .range(0.0, 1.0)
            .skip_at_or_below(0.0),
    )?;
    c.map(world, Color::BLACK, 1.5, Some(CLUTTER));
    if let Some(e) = &b.estimate {
        if let Ok(r) = WorldRect::new(e.box_min_x_m, e.box_min_y_m, e.box_max_x_m, e.box_max_y_m) {
            c.rect(&r, ESTIMATE, 1.5);
        }
        c.pose(
            e.pose.x_m,
            e.pose.y_m,
            e.pose.heading_rad,
            0.15,
            ESTIMATE,
            1.5,
        );
    }
    if let Some(at) = b.segments_pose.or(b.estimate.map(|e| e.pose)) {
        for (s, wall) in &b.segments_robot {
            let a = at.transform_point([s[0], s[1]].into());
            let q = at.transform_point([s[2], s[3]].into());
            let col = if *wall { Color::BLUE } else { Color::CYAN };
            c.line(a.x, a.y, q.x, q.y, col, 2.5);
        }
    }
    if let Some(t) = b.truth {
        c.cross(t.x_m, t.y_m, 10.0, TRUTH, 2.0);
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::super::scorer::synthetic::*;
    use super::super::scorer::{ScoreConfig, Scorer};
    use super::*;

    fn office() -> Map {
        fuzzyloc_core::map::builtin("office").expect("built-in office map")
    }

    fn synthetic_eval() -> Evaluation {
        let truth = truth_line(200, 0);
        let mut s = Scorer::new();
        for t in &truth {
            s.push_truth(*t);
        }
        for (i, t) in truth.iter().enumerate() {
            let err = if i < 3 {
                3.0
            } else {
                0.03 * ((i as f64) * 0.3).sin()
            };
            // 0.25 m to the side: the estimated trajectory does not hide the true one.
            let p = Pose2::new(t.pose.x_m + err, t.pose.y_m + 0.25, 0.02);
            s.push_estimate(estimate(i as u64, t.stamp_ns, p, i >= 3, 0.15));
        }
        s.evaluate(&ScoreConfig::default(), &[])
    }

    #[test]
    fn nice_ceilings() {
        assert_eq!(nice_ceiling(0.17), 0.2);
        assert_eq!(nice_ceiling(3.1), 4.0);
        assert_eq!(nice_ceiling(64.0), 80.0);
        assert_eq!(nice_ceiling(20.0), 20.0);
        assert_eq!(nice_ceiling(0.0), 1.0);
    }

    #[test]
    fn figures_are_written_and_show_the_trajectories() {
        let dir = tempfile::tempdir().unwrap();
        let ev = synthetic_eval();
        let heights: Vec<f32> = (0..20 * 10).map(|i| (i % 7) as f32 / 6.0).collect();
        let snap = BeliefSnapshot {
            t_s: 0.5,
            width: 20,
            height: 10,
            cell_size_m: 0.5,
            origin_x_m: 0.25,
            origin_y_m: 0.25,
            heights,
            stamp_ns: ev.series[10].estimate.scan_stamp_ns,
            estimate: Some(ev.series[10].estimate),
            truth: ev.series[10].truth,
            segments_pose: None,
            segments_robot: vec![
                ([1.0, -1.0, 1.0, 1.0], true),
                ([2.0, -1.0, 2.0, 0.0], false),
            ],
        };
        // FUZZYLOC_FIGURES_DIR=... keeps the figures for a look.
        let keep = std::env::var_os("FUZZYLOC_FIGURES_DIR").map(std::path::PathBuf::from);
        let out = keep.clone().unwrap_or_else(|| dir.path().to_path_buf());
        let faults = [FaultWindow {
            label: "unplug",
            start_ns: 3_000_000_000,
            end_ns: 5_000_000_000,
        }];
        let paths = write_all(
            &out,
            &office(),
            &ev,
            &faults,
            &[snap.clone(), snap],
            "office",
        )
        .unwrap();
        assert_eq!(paths.len(), 3);
        let traj = image::open(&paths[0]).unwrap().to_rgba8();
        // The true trajectory (green) passes through (2.0, 2.0): find a green pixel near it.
        let c = trajectory(&office(), &ev).unwrap();
        assert_eq!(
            (traj.width(), traj.height()),
            (c.image.width(), c.image.height())
        );
        let (px, py) = c.pixel_of(2.0, 2.0);
        let green_near = (-3..=3).any(|d| {
            let p = traj.get_pixel(px as u32, (py + d) as u32).0;
            p[1] > 120 && p[0] < 120
        });
        assert!(green_near, "no truth trajectory at (2, 2)");
        let (px, py) = c.pixel_of(2.0, 2.25);
        let red_near = (-3..=3).any(|d| {
            let p = traj.get_pixel(px as u32, (py + d) as u32).0;
            p[0] > 150 && p[1] < 100
        });
        assert!(red_near, "no estimated trajectory at (2, 2.25)");
        let err = image::open(&paths[1]).unwrap().to_rgba8();
        assert_eq!((err.width(), err.height()), ERRORS_SIZE);
        let bel = image::open(&paths[2]).unwrap().to_rgba8();
        assert!(bel.width() > 2 * bel.height() / 2);
        // The legends: the trajectory's on the right of the map has the truth's green and the
        // estimate's red; the error plot's has the targets' orange (p95) and magenta (max)
        // dashes in both panels; the beliefs carry a colour bar (black at its top).
        let count =
            |img: &RgbaImage, x0: u32, y0: u32, x1: u32, y1: u32, f: &dyn Fn([u8; 4]) -> bool| {
                (y0..y1.min(img.height()))
                    .flat_map(|y| (x0..x1.min(img.width())).map(move |x| (x, y)))
                    .filter(|&(x, y)| f(img.get_pixel(x, y).0))
                    .count()
            };
        let legend_x = traj.width() - 220;
        assert!(
            count(&traj, legend_x, 0, traj.width(), traj.height(), &|p| p[1]
                > 120
                && p[0] < 100)
                > 10
        );
        assert!(
            count(&traj, legend_x, 0, traj.width(), traj.height(), &|p| p[0]
                > 180
                && p[1] < 80)
                > 10
        );
        // Tick labels and axis titles left of and below the map are drawn (not background).
        assert!(count(&traj, 0, 40, 60, traj.height() - 50, &|p| p[0] < 128) > 50);
        assert!(
            count(
                &traj,
                64,
                traj.height() - 48,
                legend_x,
                traj.height(),
                &|p| p[0] < 128
            ) > 50
        );
        let orange = |p: [u8; 4]| p[0] > 200 && (100..180).contains(&p[1]) && p[2] < 80;
        let magenta = |p: [u8; 4]| p[0] > 150 && p[1] < 90 && p[2] > 150;
        let half = err.height() / 2;
        for (y0, y1) in [(36, half), (half, err.height())] {
            assert!(
                count(&err, 0, y0, err.width(), y1, &orange) > 50,
                "p95 target line"
            );
            assert!(
                count(&err, 0, y0, err.width(), y1, &magenta) > 50,
                "max target line"
            );
            // Tick labels along the left (not background).
            assert!(count(&err, 0, y0, 60, y1, &|p| p[0] < 128) > 50);
        }
        // The title above the panels.
        assert!(count(&err, 0, 0, err.width(), 34, &|p| p[0] < 128) > 100);
        let f = plot::MAP_FRAME;
        let dark = count(&bel, 0, 0, bel.width(), bel.height(), &|p| {
            p[0] < 40 && p[1] < 40 && p[2] < 40
        });
        assert!(dark > 100, "no colour bar");
        assert!(
            count(&bel, 0, f.top, f.left - 2, f.top + 100, &|p| p[0] < 128) > 30,
            "no y axis labels"
        );
    }

    #[test]
    fn trajectories_split_at_teleports() {
        let pts = [(0.0, 0.0), (0.1, 0.0), (3.0, 3.0), (3.1, 3.0), (3.2, 3.0)];
        let parts = split_at_jumps(pts.into_iter(), 0.5);
        assert_eq!(parts.len(), 2);
        assert_eq!(parts[1].len(), 3);
    }
}
