//! Figures with axes, titles, legends and colour scales, drawn with [`plotters`] on its bitmap
//! backend. The text is DejaVu Sans embedded in the binary (the `dejavu` crate, through
//! plotters' `ab_glyph` font backend): no fontconfig and no system fonts are needed. Known
//! flaw: plotters 0.3.7's `ab_glyph` drawing ignores each glyph's left side bearing, so narrow
//! glyphs sit at the left of their advance ("0.1 0", "in jected"); legible, not pretty.
//!
//! Two ways in:
//! - [`draw`]: a whole figure drawn by plotters (the bench's error plots and trajectories);
//! - [`framed_map`]: a picture rendered by the own [`Canvas`] (heat maps of the belief, walls,
//!   segments at one pixel per pixel) put inside a plotters frame: axes in metres, a title,
//!   the colour scale of the heat map and a legend. See docs/decisions.md for why the heat map
//!   itself stays on the canvas.

use std::sync::Once;

use image::RgbaImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::Color as _;

pub use plotters;

use crate::render::{Canvas, Color, ColorMap};

/// The font family every figure uses (registered by [`fonts`]).
pub const FONT: &str = "sans-serif";

/// Registers the embedded DejaVu Sans as [`FONT`] (normal, bold, oblique); idempotent.
pub fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for (style, bytes) in [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
            (FontStyle::Oblique, dejavu::sans::oblique()),
            (FontStyle::Italic, dejavu::sans::oblique()),
        ] {
            // The bytes are a valid TTF shipped with the crate: registration cannot fail.
            plotters::style::register_font(FONT, style, bytes)
                .unwrap_or_else(|_| panic!("the embedded DejaVu Sans is a valid font"));
        }
    });
}

/// The drawing area `draw`'s closure gets.
pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Why a figure could not be drawn: what plotters reported (a backend or layout error).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("drawing the figure: {0}")]
pub struct DrawError(pub String);

/// The result of drawing a figure (and of the closures that draw into one).
pub type Result<T> = std::result::Result<T, DrawError>;

/// Any plotters error as a [`DrawError`] (for `.map_err(plot::err)?`).
pub fn err(e: impl std::fmt::Display) -> DrawError {
    DrawError(e.to_string())
}

/// Draws a `width`×`height` figure on a white background with `f`; returns it as RGBA.
pub fn draw(width: u32, height: u32, f: impl FnOnce(&Area<'_>) -> Result<()>) -> Result<RgbaImage> {
    let buf = vec![255u8; width as usize * height as usize * 3];
    draw_over(width, height, buf, f)
}

/// Like [`draw`], on an RGB buffer that already holds a picture.
fn draw_over(
    width: u32,
    height: u32,
    mut rgb: Vec<u8>,
    f: impl FnOnce(&Area<'_>) -> Result<()>,
) -> Result<RgbaImage> {
    fonts();
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        f(&root)?;
        root.present().map_err(err)?;
    }
    let rgba: Vec<u8> = rgb
        .chunks_exact(3)
        .flat_map(|p| [p[0], p[1], p[2], 255])
        .collect();
    RgbaImage::from_raw(width, height, rgba).ok_or_else(|| err("figure buffer size"))
}

/// A canvas colour as a plotters colour (alpha kept).
pub fn rgba(c: Color) -> RGBAColor {
    RGBAColor(c.r, c.g, c.b, c.a as f64 / 255.0)
}

/// The text style of tick labels, axis titles, legends (px).
pub fn font(size: u32) -> TextStyle<'static> {
    fonts();
    (FONT, size).into_font().color(&BLACK)
}

/// A figure title (bold).
pub fn title_font(size: u32) -> TextStyle<'static> {
    fonts();
    (FONT, size)
        .into_font()
        .style(FontStyle::Bold)
        .color(&BLACK)
}

/// The colour scale of a heat map: what the colours mean.
#[derive(Debug, Clone, PartialEq)]
pub struct ColorScale {
    pub color_map: ColorMap,
    /// The value v in 0..1 is drawn as `color_map(v^gamma)` (as [`crate::render::HeatMapStyle`]).
    pub gamma: f32,
    /// Axis title of the scale, e.g. "possibility".
    pub label: String,
}

/// How an entry is drawn in a legend.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// A short line.
    Line,
    /// A box outline.
    Box,
    /// A cross.
    Cross,
    /// A filled square (areas, bands).
    Fill,
}

/// One legend entry.
#[derive(Debug, Clone, PartialEq)]
pub struct LegendItem {
    pub label: String,
    pub color: Color,
    pub mark: Mark,
}

impl LegendItem {
    pub fn new(label: impl Into<String>, color: Color, mark: Mark) -> Self {
        Self {
            label: label.into(),
            color,
            mark,
        }
    }
}

/// The border [`framed_map`] adds around the canvas, pixels: left (y axis), right (colour
/// scale and legend), top (title), bottom (x axis).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSize {
    pub left: u32,
    pub right: u32,
    pub top: u32,
    pub bottom: u32,
}

/// The frame of belief pictures (`fuzzyloc belief --png`, the bench's `beliefs.png`).
pub const MAP_FRAME: FrameSize = FrameSize {
    left: 64,
    right: 190,
    top: 34,
    bottom: 48,
};

/// Size of a [`framed_map`] of a `w`×`h` canvas.
pub fn framed_size(w: u32, h: u32) -> (u32, u32) {
    (
        MAP_FRAME.left + w + MAP_FRAME.right,
        MAP_FRAME.top + h + MAP_FRAME.bottom,
    )
}

/// Puts a canvas inside a frame of [`MAP_FRAME`]: the canvas at (left, top), axes in metres
/// along its left and bottom edges (the canvas' own world coordinates, margin included), the
/// title above, the colour scale (if any) and the legend on the right.
pub fn framed_map(
    canvas: &Canvas,
    title: &str,
    scale: Option<&ColorScale>,
    legend: &[LegendItem],
) -> Result<RgbaImage> {
    let (cw, ch) = (canvas.width_px(), canvas.height_px());
    let (w, h) = framed_size(cw, ch);
    let f = MAP_FRAME;
    // The canvas, composited over white, at (left, top).
    let mut rgb = vec![255u8; w as usize * h as usize * 3];
    for (x, y, p) in canvas.image().enumerate_pixels() {
        let i = (((y + f.top) * w + x + f.left) * 3) as usize;
        let a = p.0[3] as u32;
        for k in 0..3 {
            rgb[i + k] = ((p.0[k] as u32 * a + 255 * (255 - a)) / 255) as u8;
        }
    }
    let (x0, y1) = canvas.to_world(0.0, 0.0);
    let (x1, y0) = canvas.to_world(cw as f64, ch as f64);
    draw_over(w, h, rgb, |root| {
        // Axes around the canvas (no fill: the canvas stays).
        let mut chart = ChartBuilder::on(root)
            .margin_top(f.top)
            .margin_right(f.right)
            .y_label_area_size(f.left)
            .x_label_area_size(f.bottom)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .x_labels(((cw / 60).max(2)) as usize)
            .y_labels(((ch / 50).max(2)) as usize)
            .label_style(font(12))
            .axis_desc_style(font(13))
            .draw()
            .map_err(err)?;
        root.draw_text(title, &title_font(16), (f.left as i32, 8))
            .map_err(err)?;
        // The colour scale: a vertical bar, value 0 at the bottom, 1 at the top.
        let right_x = (f.left + cw) as i32 + 12;
        let mut legend_y = f.top as i32;
        if let Some(s) = scale {
            let bar_h = (ch as i32 - 20 - 18 * legend.len() as i32).clamp(60, 220);
            let bar = root
                .clone()
                .shrink((right_x as u32, f.top), (96u32, bar_h as u32 + 12));
            let mut c = ChartBuilder::on(&bar)
                .margin_top(6)
                .margin_bottom(6)
                .y_label_area_size(66)
                .build_cartesian_2d(0f64..1f64, 0f64..1f64)
                .map_err(err)?;
            c.configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_labels(6)
                .y_label_formatter(&|v| format!("{v:.1}"))
                .y_desc(s.label.as_str())
                .label_style(font(11))
                .axis_desc_style(font(12))
                .draw()
                .map_err(err)?;
            let n = 100;
            c.draw_series((0..n).map(|i| {
                let (a, b) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
                let v = ((a + b) / 2.0) as f32;
                let col = s.color_map.color(v.max(0.0).powf(s.gamma));
                Rectangle::new([(0.0, a), (1.0, b)], rgba(col).filled())
            }))
            .map_err(err)?;
            c.draw_series(std::iter::once(Rectangle::new(
                [(0.0, 0.0), (1.0, 1.0)],
                BLACK.stroke_width(1),
            )))
            .map_err(err)?;
            legend_y += bar_h + 24;
        }
        draw_legend(root, right_x, legend_y, legend)
    })
}

/// A plot of values against scans or time (both axes in `f64`).
pub type XyChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// Draws `targets` ((value, label)) as dashed horizontal lines across `[0, x_max]`, the first in
/// `first`, the others in `others`, each with its legend entry, then the legend box every plot
/// uses (upper right, translucent).
pub fn target_lines_and_legend<'b: 'a, 'a>(
    chart: &mut XyChart<'a, 'b>,
    x_max: f64,
    targets: &[(f64, &str)],
    first: Color,
    others: Color,
) -> Result<()> {
    for (i, &(tv, label)) in targets.iter().enumerate() {
        let c = rgba(if i == 0 { first } else { others });
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, tv), (x_max, tv)],
                8,
                6,
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.5))
        .label_font(font(13))
        .draw()
        .map_err(err)
}

/// A legend as a column of entries from (x, y) downwards, 18 px apart.
pub fn draw_legend(root: &Area<'_>, x: i32, y: i32, items: &[LegendItem]) -> Result<()> {
    for (k, it) in items.iter().enumerate() {
        let yc = y + 18 * k as i32 + 7;
        let col = rgba(it.color);
        match it.mark {
            Mark::Line => root.draw(&PathElement::new(
                vec![(x, yc), (x + 18, yc)],
                col.stroke_width(2),
            )),
            Mark::Box => root.draw(&Rectangle::new(
                [(x + 2, yc - 5), (x + 16, yc + 5)],
                col.stroke_width(2),
            )),
            Mark::Cross => root.draw(&Cross::new((x + 9, yc), 5, col.stroke_width(2))),
            Mark::Fill => root.draw(&Rectangle::new(
                [(x + 2, yc - 5), (x + 16, yc + 5)],
                col.filled(),
            )),
        }
        .map_err(err)?;
        root.draw_text(&it.label, &font(12), (x + 24, yc - 7))
            .map_err(err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::WorldRect;

    fn non_white(img: &RgbaImage, x0: u32, y0: u32, x1: u32, y1: u32) -> usize {
        (y0..y1)
            .flat_map(|y| (x0..x1).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0[..3] != [255, 255, 255])
            .count()
    }

    #[test]
    fn text_renders_without_system_fonts() {
        let img = draw(200, 40, |root| {
            root.draw_text("Possibility 0.5 m", &font(20), (5, 5))
                .map_err(err)?;
            Ok(())
        })
        .unwrap();
        assert!(
            non_white(&img, 0, 0, 200, 40) > 100,
            "the text drew no pixels"
        );
    }

    #[test]
    fn framed_map_has_axes_scale_and_legend_around_the_canvas() {
        let rect = WorldRect::new(0.0, 0.0, 5.0, 4.0).unwrap();
        let canvas = Canvas::new(rect, 40.0, 0, Color::WHITE).unwrap();
        let scale = ColorScale {
            color_map: ColorMap::Grey,
            gamma: 1.0,
            label: "possibility".into(),
        };
        let legend = [LegendItem::new("estimate", Color::RED, Mark::Box)];
        let img = framed_map(&canvas, "belief", Some(&scale), &legend).unwrap();
        assert_eq!((img.width(), img.height()), framed_size(200, 160));
        assert_eq!((img.width(), img.height()), (64 + 200 + 190, 34 + 160 + 48));
        let f = MAP_FRAME;
        // The canvas (white, nothing drawn) is left as it is.
        assert_eq!(
            non_white(&img, f.left + 5, f.top + 5, f.left + 195, f.top + 155),
            0
        );
        // Tick labels and the axis title on the left and at the bottom.
        assert!(non_white(&img, 0, f.top, f.left - 2, f.top + 160) > 50);
        assert!(non_white(&img, f.left, f.top + 162, f.left + 200, img.height()) > 50);
        // The title.
        assert!(non_white(&img, f.left, 0, f.left + 100, f.top - 4) > 30);
        // The colour bar: black at its top (possibility 1 in grey), white at its bottom.
        let bar_x = f.left + 200 + 12 + 66 + 15;
        let top = img.get_pixel(bar_x, f.top + 12).0;
        assert!(top[0] < 40, "top of the bar {top:?}");
        // The legend's red box.
        let red = (f.left + 200..img.width())
            .flat_map(|x| (f.top..img.height()).map(move |y| (x, y)))
            .filter(|&(x, y)| {
                let p = img.get_pixel(x, y).0;
                p[0] > 180 && p[1] < 80 && p[2] < 80
            })
            .count();
        assert!(red > 10, "no legend entry in red");
    }
}
