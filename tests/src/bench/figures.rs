//! The report's PNG figures, like the paper's:
//! - `trajectory.png`: the map (walls black, clutter grey) with the true trajectory (green), the
//!   estimated one (red) and the uncertainty boxes (blue) every second (Fig. 9a, 11a);
//! - `errors.png`: position error (m, top) and heading error (degrees, bottom) over time
//!   (Fig. 10, 12), with the converging phase shaded grey, kidnap recovery orange, faults red,
//!   and the office targets as dashed lines;
//! - `beliefs.png`: a sequence of belief snapshots (possibility grid, dark = high, shown as
//!   `((h − min) / (max − min))^0.3` so that low possibilities stay visible), each with the LPS segments seen (blue: wall
//!   segments that feed the grid, cyan: the rest; placed at the daemon's pose), the estimate's
//!   box (red) and the truth (green cross) (Fig. 9b–c).
//!
//! Error axes are scaled to the 99th percentile of the scored errors (at least the office
//! targets), so a single outlier does not flatten the plot; values above are drawn at the top.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use fuzzyloc_cli::render::{Canvas, Color, ColorMap, GridView, HeatMapStyle, WorldRect};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::map::Map;
use image::RgbaImage;

use super::scorer::{EstimateRecord, Evaluation, FaultWindow, Phase};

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

/// Writes the three figures into `dir`; returns their paths.
pub fn write_all(
    dir: &Path,
    world: &Map,
    ev: &Evaluation,
    faults: &[FaultWindow],
    beliefs: &[BeliefSnapshot],
) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let p = dir.join("trajectory.png");
    trajectory(world, ev)?
        .save_png(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    out.push(p);
    let p = dir.join("errors.png");
    errors(ev, faults)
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

/// Fig. 9a / 11a: map, true and estimated trajectories, uncertainty boxes.
pub fn trajectory(world: &Map, ev: &Evaluation) -> Result<Canvas> {
    let rect = WorldRect::around_map(world, 0.5)?;
    let mut c = Canvas::new(rect, scale_for(&rect, 1100.0), 10, Color::WHITE)?;
    c.map(world, Color::BLACK, 2.0, Some(CLUTTER));

    // Uncertainty boxes about once a second, localized estimates after convergence only.
    let mut next_t = f64::NEG_INFINITY;
    for s in ev
        .series
        .iter()
        .filter(|s| s.phase != Phase::Converging && s.estimate.localized)
    {
        if s.t_s >= next_t {
            let e = &s.estimate;
            if let Ok(r) =
                WorldRect::new(e.box_min_x_m, e.box_min_y_m, e.box_max_x_m, e.box_max_y_m)
            {
                c.rect(&r, BOX, 1.0);
            }
            next_t = s.t_s + 1.0;
        }
    }
    // Truth, split at teleports (no line across a kidnap).
    for part in split_at_jumps(ev.truth.iter().map(|t| (t.pose.x_m, t.pose.y_m)), 0.5) {
        c.polyline(&part, false, TRUTH, 2.0);
    }
    // Estimates from convergence on (before it they jump around the map).
    let est = ev
        .series
        .iter()
        .filter(|s| s.phase != Phase::Converging)
        .map(|s| (s.estimate.pose.x_m, s.estimate.pose.y_m));
    for part in split_at_jumps(est, 0.5) {
        c.polyline(&part, false, ESTIMATE, 1.5);
    }
    if let Some(t) = ev.truth.first() {
        c.pose(t.pose.x_m, t.pose.y_m, t.pose.heading_rad, 0.2, TRUTH, 2.0);
    }
    c.scale_bar(1.0, Color::BLACK);
    Ok(c)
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

/// A simple time-series panel: data → pixels with a fixed plot area.
struct Panel {
    x0: f64,
    y0: f64,
    w: f64,
    h: f64,
    t_max: f64,
    v_max: f64,
}

impl Panel {
    fn px(&self, t: f64, v: f64) -> (f64, f64) {
        (
            self.x0 + self.w * (t / self.t_max).clamp(0.0, 1.0),
            self.y0 + self.h * (1.0 - (v / self.v_max).clamp(0.0, 1.0)),
        )
    }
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

fn fmt_tick(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 10.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

/// Fig. 10 / 12: position and heading error over time.
pub fn errors(ev: &Evaluation, faults: &[FaultWindow]) -> RgbaImage {
    let (w_px, panel_h) = (1100.0, 280.0);
    let h_px = 2.0 * panel_h + 60.0;
    let rect = WorldRect::new(0.0, 0.0, w_px, h_px).expect("constant rect");
    let mut c = Canvas::new(rect, 1.0, 0, Color::WHITE).expect("constant canvas");
    let t_max = nice_ceiling(ev.series.iter().map(|s| s.t_s).fold(1.0, f64::max));
    let t0_ns = ev.truth.first().map(|t| t.stamp_ns).unwrap_or(0);

    let scored = |s: &&super::scorer::ScoredEstimate| s.phase != Phase::Converging;
    let max_of = |f: &dyn Fn(&super::scorer::ScoredEstimate) -> f64| {
        let v: Vec<f64> = ev.series.iter().filter(scored).map(f).collect();
        let s = super::stats::sorted_finite(&v);
        super::stats::quantile_sorted(&s, 0.99).unwrap_or(0.0)
    };
    let pos_max = nice_ceiling(max_of(&|s| s.position_error_m).max(0.2));
    let head_max = nice_ceiling(max_of(&|s| s.heading_error_deg).max(6.0));

    for (k, (v_max, targets, value)) in [
        (
            pos_max,
            [0.10, 0.20],
            (|s: &super::scorer::ScoredEstimate| s.position_error_m) as fn(&_) -> f64,
        ),
        (head_max, [3.0, 6.0], |s: &super::scorer::ScoredEstimate| {
            s.heading_error_deg
        }),
    ]
    .into_iter()
    .enumerate()
    {
        let p = Panel {
            x0: 60.0,
            y0: 15.0 + k as f64 * (panel_h + 30.0),
            w: w_px - 80.0,
            h: panel_h - 20.0,
            t_max,
            v_max,
        };
        let shade = |c: &mut Canvas, t_a: f64, t_b: f64, col: Color| {
            let (xa, _) = p.px(t_a, 0.0);
            let (xb, _) = p.px(t_b, 0.0);
            if xb > xa {
                let (wa, wy0) = (xa, p.y0);
                let r = WorldRect {
                    min_x_m: wa,
                    max_x_m: xb,
                    min_y_m: h_px - (wy0 + p.h),
                    max_y_m: h_px - wy0,
                };
                c.fill_rect(&r, col);
            }
        };
        // Phases as background bands.
        let mut band: Option<(Phase, f64, f64)> = None;
        for s in &ev.series {
            match band {
                Some((ph, a, _)) if ph == s.phase => band = Some((ph, a, s.t_s)),
                _ => {
                    if let Some((ph, a, b)) = band {
                        shade(&mut c, a, b, phase_color(ph));
                    }
                    band = Some((s.phase, s.t_s, s.t_s));
                }
            }
        }
        if let Some((ph, a, b)) = band {
            shade(&mut c, a, b, phase_color(ph));
        }
        for f in faults {
            let ts = |ns: u64| (ns as f64 - t0_ns as f64) * 1e-9;
            shade(
                &mut c,
                ts(f.start_ns),
                ts(f.end_ns),
                Color::rgba(230, 60, 60, 60),
            );
        }
        // Axes, ticks, labels (the canvas is y-up in "world" = pixel units: flip).
        let line = |c: &mut Canvas, a: (f64, f64), b: (f64, f64), col: Color, w: f64| {
            c.line_px(a, b, col, w)
        };
        line(
            &mut c,
            (p.x0, p.y0 + p.h),
            (p.x0 + p.w, p.y0 + p.h),
            Color::BLACK,
            1.0,
        );
        line(&mut c, (p.x0, p.y0), (p.x0, p.y0 + p.h), Color::BLACK, 1.0);
        for i in 0..=5 {
            let v = v_max * i as f64 / 5.0;
            let (_, y) = p.px(0.0, v);
            line(&mut c, (p.x0 - 4.0, y), (p.x0, y), Color::BLACK, 1.0);
            if i > 0 {
                line(
                    &mut c,
                    (p.x0, y),
                    (p.x0 + p.w, y),
                    Color::rgba(0, 0, 0, 30),
                    1.0,
                );
            }
            c.text_px(4, y as i64 - 5, &fmt_tick(v), 2, Color::BLACK);
        }
        for i in 0..=10 {
            let t = t_max * i as f64 / 10.0;
            let (x, _) = p.px(t, 0.0);
            line(
                &mut c,
                (x, p.y0 + p.h),
                (x, p.y0 + p.h + 4.0),
                Color::BLACK,
                1.0,
            );
            c.text_px(
                x as i64 - 8,
                (p.y0 + p.h + 7.0) as i64,
                &fmt_tick(t),
                2,
                Color::BLACK,
            );
        }
        c.text_px(
            (p.x0 + p.w - 10.0) as i64,
            (p.y0 + p.h + 7.0) as i64,
            "s",
            2,
            Color::BLACK,
        );
        // Target lines, dashed.
        for tv in targets {
            let (_, y) = p.px(0.0, tv);
            let mut x = p.x0;
            while x < p.x0 + p.w {
                line(
                    &mut c,
                    (x, y),
                    ((x + 8.0).min(p.x0 + p.w), y),
                    Color::ORANGE,
                    1.0,
                );
                x += 14.0;
            }
        }
        // The series, broken where there is no truth or no pose for more than half a second.
        let mut prev: Option<(f64, (f64, f64))> = None;
        for s in &ev.series {
            let v = value(s);
            if !v.is_finite() {
                prev = None;
                continue;
            }
            let q = p.px(s.t_s, v);
            match prev {
                Some((t, a)) if s.t_s - t <= 0.5 => line(&mut c, a, q, Color::BLUE, 1.5),
                _ => c.fill_circle(q.0, h_px - q.1, 1.0, Color::BLUE),
            }
            prev = Some((s.t_s, q));
        }
    }
    c.into_image()
}

fn phase_color(p: Phase) -> Color {
    match p {
        Phase::Converging => Color::rgba(0, 0, 0, 40),
        Phase::Tracking => Color::TRANSPARENT,
        Phase::Kidnapped => Color::rgba(245, 140, 20, 70),
    }
}

/// Fig. 9b–c: belief snapshots in a mosaic of up to 3 columns.
pub fn belief_sequence(world: &Map, beliefs: &[BeliefSnapshot]) -> Result<RgbaImage> {
    let rect = WorldRect::around_map(world, 0.3)?;
    let cols = beliefs.len().min(3) as u32;
    let rows = (beliefs.len() as u32).div_ceil(3);
    let ppm = scale_for(&rect, if cols >= 3 { 520.0 } else { 700.0 });
    let panels: Vec<Canvas> = beliefs
        .iter()
        .map(|b| belief_panel(world, rect, ppm, b))
        .collect::<Result<_>>()?;
    let (pw, ph) = (panels[0].width_px(), panels[0].height_px());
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
        image::imageops::overlay(&mut img, p.image(), x.into(), y.into());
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
    c.text_px(10, 6, &format!("{:.1} s", b.t_s), 2, Color::BLACK);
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
        let paths = write_all(&out, &office(), &ev, &faults, &[snap.clone(), snap]).unwrap();
        assert_eq!(paths.len(), 3);
        let traj = image::open(&paths[0]).unwrap().to_rgba8();
        // The true trajectory (green) passes through (2.0, 2.0): find a green pixel near it.
        let c = trajectory(&office(), &ev).unwrap();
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
        let err = image::open(&paths[1]).unwrap();
        assert_eq!((err.width(), err.height()), (1100, 620));
        let bel = image::open(&paths[2]).unwrap();
        assert!(bel.width() > 2 * bel.height() / 2);
    }

    #[test]
    fn trajectories_split_at_teleports() {
        let pts = [(0.0, 0.0), (0.1, 0.0), (3.0, 3.0), (3.1, 3.0), (3.2, 3.0)];
        let parts = split_at_jumps(pts.into_iter(), 0.5);
        assert_eq!(parts.len(), 2);
        assert_eq!(parts[1].len(), 3);
    }
}
