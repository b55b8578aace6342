//! A small PNG canvas in world coordinates, shared by the `fuzzyloc` CLI (`belief --png`), the
//! offline tools (`fuzzyloc map render`, `fuzzyloc eval`) and the bench.
//!
//! The canvas maps a rectangle of the world (metres, **y up**) onto an RGBA image at a given
//! number of pixels per metre, with an optional margin in pixels around it:
//!
//! ```text
//! px = margin + (x_m - min_x_m) * px_per_m        (continuous pixel coordinates: pixel (i, j)
//! py = margin + (max_y_m - y_m) * px_per_m         covers [i, i+1) x [j, j+1), centre i+0.5)
//! ```
//!
//! Everything is drawn with "over" alpha blending onto the image. Lines and circles are
//! anti-aliased by pixel coverage (distance from the pixel centre to the shape), so thin walls at
//! odd angles stay readable. A grid heat map ([`Canvas::heat_map`]) fills every pixel from the cell
//! that contains its centre, so there are no seams between cells whatever the scale.
//!
//! ```no_run
//! use fuzzyloc_figures::render::{Canvas, Color, ColorMap, GridView, HeatMapStyle, WorldRect};
//! let mut c = Canvas::new(WorldRect::new(0.0, 0.0, 12.5, 9.1)?, 40.0, 10, Color::WHITE)?;
//! let cells = vec![0.0f32, 0.5, 1.0, 0.25];
//! let grid = GridView::new(2, 2, 0.5, 1.0, 1.0, &cells)?;
//! c.heat_map(&grid, &HeatMapStyle::new(ColorMap::Heat))?;
//! c.line(0.0, 0.0, 12.5, 0.0, Color::BLACK, 2.0);
//! c.cross(3.0, 4.0, 8.0, Color::RED, 2.0);
//! c.save_png("out.png")?;
//! # Ok::<(), fuzzyloc_figures::render::RenderError>(())
//! ```

use std::path::{Path, PathBuf};

use fuzzyloc_core::map::{Clutter, Map};
use image::{Rgba, RgbaImage};

/// Largest image side accepted, in pixels (a 16k × 16k RGBA image is 1 GiB: refuse more).
pub const MAX_SIDE_PX: u32 = 16_384;

/// Why a canvas could not be created, drawn on or saved.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("invalid world bounds x {min_x_m}..{max_x_m} m, y {min_y_m}..{max_y_m} m: {reason}")]
    InvalidBounds {
        min_x_m: f64,
        min_y_m: f64,
        max_x_m: f64,
        max_y_m: f64,
        reason: &'static str,
    },
    #[error("invalid scale {px_per_m} px/m: must be finite and > 0")]
    InvalidScale { px_per_m: f64 },
    #[error(
        "image would be {width_px}x{height_px} px, more than {MAX_SIDE_PX} px per side: \
         lower the pixels per metre"
    )]
    TooLarge { width_px: u64, height_px: u64 },
    #[error("grid {width}x{height} needs {expected} values, got {got}")]
    GridShape {
        width: u32,
        height: u32,
        expected: usize,
        got: usize,
    },
    #[error("invalid grid geometry: {reason}")]
    GridGeometry { reason: &'static str },
    /// The message carries the image error (not also its `source()`: no repeat in `{:#}`).
    #[error("could not write PNG {path}: {error}")]
    Save {
        path: PathBuf,
        error: image::ImageError,
    },
}

/// An 8-bit RGBA colour; `a` = 255 is opaque.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Color {
    pub r: u8,
    pub g: u8,
    pub b: u8,
    pub a: u8,
}

impl Color {
    pub const WHITE: Color = Color::rgb(255, 255, 255);
    pub const BLACK: Color = Color::rgb(0, 0, 0);
    pub const RED: Color = Color::rgb(220, 30, 30);
    pub const GREEN: Color = Color::rgb(30, 160, 60);
    pub const BLUE: Color = Color::rgb(30, 80, 220);
    pub const ORANGE: Color = Color::rgb(245, 140, 20);
    pub const MAGENTA: Color = Color::rgb(200, 40, 200);
    pub const CYAN: Color = Color::rgb(20, 180, 200);
    pub const GREY: Color = Color::rgb(128, 128, 128);
    pub const TRANSPARENT: Color = Color::rgba(0, 0, 0, 0);

    pub const fn rgb(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b, a: 255 }
    }
    pub const fn rgba(r: u8, g: u8, b: u8, a: u8) -> Self {
        Self { r, g, b, a }
    }
    /// The same colour with its alpha scaled by `opacity` (clamped to 0..1).
    pub fn with_opacity(self, opacity: f32) -> Self {
        let o = if opacity.is_nan() {
            0.0
        } else {
            opacity.clamp(0.0, 1.0)
        };
        Self {
            a: (self.a as f32 * o).round() as u8,
            ..self
        }
    }
}

/// The rectangle of the world a canvas shows, in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldRect {
    pub min_x_m: f64,
    pub min_y_m: f64,
    pub max_x_m: f64,
    pub max_y_m: f64,
}

impl WorldRect {
    /// Checks that the bounds are finite and not empty.
    pub fn new(
        min_x_m: f64,
        min_y_m: f64,
        max_x_m: f64,
        max_y_m: f64,
    ) -> Result<Self, RenderError> {
        let err = |reason| RenderError::InvalidBounds {
            min_x_m,
            min_y_m,
            max_x_m,
            max_y_m,
            reason,
        };
        if ![min_x_m, min_y_m, max_x_m, max_y_m]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(err("not finite"));
        }
        if max_x_m <= min_x_m || max_y_m <= min_y_m {
            return Err(err("empty: max must be greater than min"));
        }
        Ok(Self {
            min_x_m,
            min_y_m,
            max_x_m,
            max_y_m,
        })
    }
    /// The bounds of a map's walls (and clutter), grown by `pad_m` on every side.
    pub fn around_map(map: &Map, pad_m: f64) -> Result<Self, RenderError> {
        let b = map.bounds();
        let mut r = (b.min_x_m, b.min_y_m, b.max_x_m, b.max_y_m);
        for c in &map.clutter {
            let (cx, cy, ext) = match *c {
                Clutter::Box {
                    centre,
                    width_m,
                    height_m,
                    ..
                } => (centre.x, centre.y, 0.5 * width_m.hypot(height_m)),
                Clutter::Circle { centre, radius_m } => (centre.x, centre.y, radius_m),
            };
            r = (
                r.0.min(cx - ext),
                r.1.min(cy - ext),
                r.2.max(cx + ext),
                r.3.max(cy + ext),
            );
        }
        Self::new(r.0 - pad_m, r.1 - pad_m, r.2 + pad_m, r.3 + pad_m)
    }
    /// The smallest rectangle containing both.
    pub fn union(&self, other: &WorldRect) -> WorldRect {
        WorldRect {
            min_x_m: self.min_x_m.min(other.min_x_m),
            min_y_m: self.min_y_m.min(other.min_y_m),
            max_x_m: self.max_x_m.max(other.max_x_m),
            max_y_m: self.max_y_m.max(other.max_y_m),
        }
    }
    pub fn width_m(&self) -> f64 {
        self.max_x_m - self.min_x_m
    }
    pub fn height_m(&self) -> f64 {
        self.max_y_m - self.min_y_m
    }
}

/// A read-only view of a regular grid of values, in the layout of the possibility grid:
/// index = row · width + col, row along +y, and `origin_*` is the world position of the
/// **centre** of cell (0, 0).
#[derive(Debug, Clone, Copy)]
pub struct GridView<'a> {
    pub width: u32,
    pub height: u32,
    pub cell_size_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
    pub values: &'a [f32],
}

impl<'a> GridView<'a> {
    /// Checks the shape (`values.len() == width·height`) and the geometry.
    pub fn new(
        width: u32,
        height: u32,
        cell_size_m: f64,
        origin_x_m: f64,
        origin_y_m: f64,
        values: &'a [f32],
    ) -> Result<Self, RenderError> {
        let expected = width as usize * height as usize;
        if values.len() != expected {
            return Err(RenderError::GridShape {
                width,
                height,
                expected,
                got: values.len(),
            });
        }
        if !(cell_size_m.is_finite() && cell_size_m > 0.0) {
            return Err(RenderError::GridGeometry {
                reason: "cell size must be finite and > 0",
            });
        }
        if !(origin_x_m.is_finite() && origin_y_m.is_finite()) {
            return Err(RenderError::GridGeometry {
                reason: "origin must be finite",
            });
        }
        Ok(Self {
            width,
            height,
            cell_size_m,
            origin_x_m,
            origin_y_m,
            values,
        })
    }
    /// The world rectangle covered by the cells (outer edges, not centres).
    pub fn world_rect(&self) -> WorldRect {
        let h = 0.5 * self.cell_size_m;
        WorldRect {
            min_x_m: self.origin_x_m - h,
            min_y_m: self.origin_y_m - h,
            max_x_m: self.origin_x_m - h + self.width as f64 * self.cell_size_m,
            max_y_m: self.origin_y_m - h + self.height as f64 * self.cell_size_m,
        }
    }
    /// The cell (col, row) containing a world point, if inside the grid.
    pub fn cell_at(&self, x_m: f64, y_m: f64) -> Option<(u32, u32)> {
        let r = self.world_rect();
        let col = ((x_m - r.min_x_m) / self.cell_size_m).floor();
        let row = ((y_m - r.min_y_m) / self.cell_size_m).floor();
        if col >= 0.0 && row >= 0.0 && col < self.width as f64 && row < self.height as f64 {
            Some((col as u32, row as u32))
        } else {
            None
        }
    }
    pub fn value(&self, col: u32, row: u32) -> f32 {
        self.values[row as usize * self.width as usize + col as usize]
    }
}

/// A colour map from a normalised value in 0..1 to a colour (piecewise linear).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorMap {
    /// White (0) to black (1): the paper's Fig. 9 look, high possibility is dark.
    Grey,
    /// Black → dark red → orange → pale yellow (an "inferno"-like ramp).
    Heat,
    /// Dark blue → teal → green → yellow (a "viridis"-like ramp, colour-blind friendly).
    Viridis,
}

impl ColorMap {
    fn stops(self) -> &'static [[u8; 3]] {
        match self {
            ColorMap::Grey => &[[255, 255, 255], [0, 0, 0]],
            ColorMap::Heat => &[
                [0, 0, 4],
                [87, 16, 110],
                [188, 55, 84],
                [249, 142, 9],
                [252, 255, 164],
            ],
            ColorMap::Viridis => &[
                [68, 1, 84],
                [59, 82, 139],
                [33, 145, 140],
                [94, 201, 98],
                [253, 231, 37],
            ],
        }
    }
    /// The colour of `t` in 0..1 (clamped; NaN gives the colour of 0).
    pub fn color(self, t: f32) -> Color {
        let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
        let stops = self.stops();
        let pos = t * (stops.len() - 1) as f32;
        let i = (pos.floor() as usize).min(stops.len() - 2);
        let f = pos - i as f32;
        let (a, b) = (stops[i], stops[i + 1]);
        let mix = |k: usize| (a[k] as f32 + (b[k] as f32 - a[k] as f32) * f).round() as u8;
        Color::rgb(mix(0), mix(1), mix(2))
    }
}

/// How a grid is painted by [`Canvas::heat_map`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeatMapStyle {
    pub color_map: ColorMap,
    /// Values mapped to 0 and 1 of the colour map; `None` = the finite min and max of the grid.
    pub range: Option<(f32, f32)>,
    /// Opacity of the painted cells, 0..1.
    pub opacity: f32,
    /// Cells with a value ≤ this are not painted (lets the background show through).
    pub skip_at_or_below: Option<f32>,
    /// The normalised value t in 0..1 is shown as t^gamma: < 1 makes small values visible
    /// (a possibility of 0.05 with gamma 0.5 is drawn like 0.22). 1 = linear.
    pub gamma: f32,
}

impl HeatMapStyle {
    pub fn new(color_map: ColorMap) -> Self {
        Self {
            color_map,
            range: None,
            opacity: 1.0,
            skip_at_or_below: None,
            gamma: 1.0,
        }
    }
    pub fn gamma(mut self, gamma: f32) -> Self {
        self.gamma = gamma;
        self
    }
    pub fn range(mut self, lo: f32, hi: f32) -> Self {
        self.range = Some((lo, hi));
        self
    }
    pub fn opacity(mut self, opacity: f32) -> Self {
        self.opacity = opacity;
        self
    }
    pub fn skip_at_or_below(mut self, v: f32) -> Self {
        self.skip_at_or_below = Some(v);
        self
    }
}

/// An RGBA image with a world → pixel transform (y up).
#[derive(Debug, Clone)]
pub struct Canvas {
    img: RgbaImage,
    world: WorldRect,
    px_per_m: f64,
    margin_px: u32,
}

impl Canvas {
    /// A canvas showing `world` at `px_per_m`, with `margin_px` pixels of border on each side,
    /// filled with `background`.
    pub fn new(
        world: WorldRect,
        px_per_m: f64,
        margin_px: u32,
        background: Color,
    ) -> Result<Self, RenderError> {
        // Re-validate: the fields are public, so a WorldRect may not come from `new`.
        let world = WorldRect::new(world.min_x_m, world.min_y_m, world.max_x_m, world.max_y_m)?;
        if !(px_per_m.is_finite() && px_per_m > 0.0) {
            return Err(RenderError::InvalidScale { px_per_m });
        }
        let side = |m: f64| px_ceil(m * px_per_m) + 2 * margin_px as u64;
        let (w, h) = (side(world.width_m()).max(1), side(world.height_m()).max(1));
        if w > MAX_SIDE_PX as u64 || h > MAX_SIDE_PX as u64 {
            return Err(RenderError::TooLarge {
                width_px: w,
                height_px: h,
            });
        }
        let bg = Rgba([background.r, background.g, background.b, background.a]);
        let img = RgbaImage::from_pixel(w as u32, h as u32, bg);
        Ok(Self {
            img,
            world,
            px_per_m,
            margin_px,
        })
    }

    /// The size that [`Canvas::new`] would give, without allocating (for "expected size" checks).
    pub fn size_for(world: &WorldRect, px_per_m: f64, margin_px: u32) -> (u32, u32) {
        let side = |m: f64| (px_ceil(m * px_per_m) + 2 * margin_px as u64).max(1) as u32;
        (side(world.width_m()), side(world.height_m()))
    }

    pub fn width_px(&self) -> u32 {
        self.img.width()
    }
    pub fn height_px(&self) -> u32 {
        self.img.height()
    }
    pub fn px_per_m(&self) -> f64 {
        self.px_per_m
    }
    pub fn world(&self) -> WorldRect {
        self.world
    }
    pub fn image(&self) -> &RgbaImage {
        &self.img
    }
    pub fn into_image(self) -> RgbaImage {
        self.img
    }
    /// The colour of a pixel (None outside the image).
    pub fn pixel(&self, x_px: u32, y_px: u32) -> Option<Color> {
        (x_px < self.img.width() && y_px < self.img.height()).then(|| {
            let p = self.img.get_pixel(x_px, y_px).0;
            Color::rgba(p[0], p[1], p[2], p[3])
        })
    }

    /// World (m) → continuous pixel coordinates (y down in the image).
    pub fn to_px(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let m = self.margin_px as f64;
        (
            m + (x_m - self.world.min_x_m) * self.px_per_m,
            m + (self.world.max_y_m - y_m) * self.px_per_m,
        )
    }
    /// Continuous pixel coordinates → world (m); the inverse of [`Canvas::to_px`].
    pub fn to_world(&self, x_px: f64, y_px: f64) -> (f64, f64) {
        let m = self.margin_px as f64;
        (
            self.world.min_x_m + (x_px - m) / self.px_per_m,
            self.world.max_y_m - (y_px - m) / self.px_per_m,
        )
    }
    /// The integer pixel whose area contains a world point (may be outside the image).
    pub fn pixel_of(&self, x_m: f64, y_m: f64) -> (i64, i64) {
        let (x, y) = self.to_px(x_m, y_m);
        (x.floor() as i64, y.floor() as i64)
    }

    /// Blends `color` with coverage `cov` (0..1) over the pixel; ignores pixels off the image.
    pub fn blend_pixel(&mut self, x_px: i64, y_px: i64, color: Color, cov: f32) {
        if x_px < 0
            || y_px < 0
            || x_px >= self.img.width() as i64
            || y_px >= self.img.height() as i64
        {
            return;
        }
        let a = (color.a as f32 / 255.0) * cov.clamp(0.0, 1.0);
        if a <= 0.0 {
            return;
        }
        let p = self.img.get_pixel_mut(x_px as u32, y_px as u32);
        let dst_a = p.0[3] as f32 / 255.0;
        let out_a = a + dst_a * (1.0 - a);
        let src = [color.r, color.g, color.b];
        for (k, &s) in src.iter().enumerate() {
            let d = p.0[k] as f32;
            let v = (s as f32 * a + d * dst_a * (1.0 - a)) / out_a;
            p.0[k] = v.round().clamp(0.0, 255.0) as u8;
        }
        p.0[3] = (out_a * 255.0).round() as u8;
    }

    /// A line between two world points, `width_px` pixels wide (anti-aliased, round caps).
    pub fn line(
        &mut self,
        x0_m: f64,
        y0_m: f64,
        x1_m: f64,
        y1_m: f64,
        color: Color,
        width_px: f64,
    ) {
        let (a, b) = (self.to_px(x0_m, y0_m), self.to_px(x1_m, y1_m));
        self.line_px(a, b, color, width_px);
    }

    /// A line in continuous pixel coordinates.
    pub fn line_px(&mut self, a: (f64, f64), b: (f64, f64), color: Color, width_px: f64) {
        if ![a.0, a.1, b.0, b.1, width_px].iter().all(|v| v.is_finite()) {
            return;
        }
        let hw = 0.5 * width_px.max(0.0);
        let reach = hw + 1.0;
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len2 = dx * dx + dy * dy;
        // Walk along the major axis; on each row (or column) only a short span around the
        // centre line can be covered, so the cost is O(length · width), not O(bounding box).
        let vertical = dy.abs() >= dx.abs();
        let (lo, hi) = if vertical {
            (a.1.min(b.1) - reach, a.1.max(b.1) + reach)
        } else {
            (a.0.min(b.0) - reach, a.0.max(b.0) + reach)
        };
        let limit = if vertical {
            self.img.height()
        } else {
            self.img.width()
        } as f64;
        let (lo, hi) = (lo.max(0.0).floor() as i64, hi.min(limit).ceil() as i64);
        let span = reach * std::f64::consts::SQRT_2 + 1.0;
        for major in lo..hi {
            let m = major as f64 + 0.5;
            // Centre of the line on this row/column, clamped to the segment.
            let t = if len2 == 0.0 {
                0.0
            } else if vertical {
                if dy == 0.0 {
                    0.0
                } else {
                    ((m - a.1) / dy).clamp(0.0, 1.0)
                }
            } else if dx == 0.0 {
                0.0
            } else {
                ((m - a.0) / dx).clamp(0.0, 1.0)
            };
            let c = if vertical { a.0 + t * dx } else { a.1 + t * dy };
            for minor in (c - span).floor() as i64..=(c + span).ceil() as i64 {
                let (px, py) = if vertical {
                    (minor, major)
                } else {
                    (major, minor)
                };
                let d = dist_to_segment((px as f64 + 0.5, py as f64 + 0.5), a, b);
                let cov = (hw + 0.5 - d).clamp(0.0, 1.0) as f32;
                if cov > 0.0 {
                    self.blend_pixel(px, py, color, cov);
                }
            }
        }
    }

    /// Connected line segments through world points (`closed` joins the last to the first).
    pub fn polyline(&mut self, points_m: &[(f64, f64)], closed: bool, color: Color, width_px: f64) {
        for w in points_m.windows(2) {
            self.line(w[0].0, w[0].1, w[1].0, w[1].1, color, width_px);
        }
        if closed && points_m.len() > 2 {
            let (f, l) = (points_m[0], points_m[points_m.len() - 1]);
            self.line(l.0, l.1, f.0, f.1, color, width_px);
        }
    }

    /// The outline of an axis-aligned world rectangle.
    pub fn rect(&mut self, r: &WorldRect, color: Color, width_px: f64) {
        let pts = [
            (r.min_x_m, r.min_y_m),
            (r.max_x_m, r.min_y_m),
            (r.max_x_m, r.max_y_m),
            (r.min_x_m, r.max_y_m),
        ];
        self.polyline(&pts, true, color, width_px);
    }

    /// A filled axis-aligned world rectangle; a pixel is painted when its centre is inside.
    pub fn fill_rect(&mut self, r: &WorldRect, color: Color) {
        let (x0, y0) = self.to_px(r.min_x_m, r.max_y_m);
        let (x1, y1) = self.to_px(r.max_x_m, r.min_y_m);
        let range = |a: f64, b: f64, n: u32| {
            let lo = (a - 0.5).ceil().max(0.0) as i64;
            let hi = ((b - 0.5).ceil() as i64).min(n as i64);
            lo..hi
        };
        let (w, h) = (self.img.width(), self.img.height());
        for py in range(y0, y1, h) {
            for px in range(x0, x1, w) {
                self.blend_pixel(px, py, color, 1.0);
            }
        }
    }

    /// The outline of a circle of world radius `radius_m` (anti-aliased).
    pub fn circle(&mut self, cx_m: f64, cy_m: f64, radius_m: f64, color: Color, width_px: f64) {
        let r_px = radius_m * self.px_per_m;
        let hw = 0.5 * width_px.max(0.0);
        self.disc_like(cx_m, cy_m, r_px + hw + 1.0, color, |d| {
            (hw + 0.5 - (d - r_px).abs()).clamp(0.0, 1.0)
        });
    }

    /// A filled circle of world radius `radius_m` (anti-aliased edge).
    pub fn fill_circle(&mut self, cx_m: f64, cy_m: f64, radius_m: f64, color: Color) {
        let r_px = radius_m * self.px_per_m;
        self.disc_like(cx_m, cy_m, r_px + 1.0, color, |d| {
            (r_px + 0.5 - d).clamp(0.0, 1.0)
        });
    }

    fn disc_like(
        &mut self,
        cx_m: f64,
        cy_m: f64,
        reach_px: f64,
        color: Color,
        coverage: impl Fn(f64) -> f64,
    ) {
        if !(cx_m.is_finite() && cy_m.is_finite() && reach_px.is_finite()) {
            return;
        }
        let (cx, cy) = self.to_px(cx_m, cy_m);
        let (w, h) = (self.img.width() as f64, self.img.height() as f64);
        let y_lo = (cy - reach_px).floor().max(0.0) as i64;
        let y_hi = (cy + reach_px).ceil().min(h) as i64;
        let x_lo = (cx - reach_px).floor().max(0.0) as i64;
        let x_hi = (cx + reach_px).ceil().min(w) as i64;
        for py in y_lo..y_hi {
            for px in x_lo..x_hi {
                let d = (px as f64 + 0.5 - cx).hypot(py as f64 + 0.5 - cy);
                let cov = coverage(d) as f32;
                if cov > 0.0 {
                    self.blend_pixel(px, py, color, cov);
                }
            }
        }
    }

    /// An "×" marker of `size_px` pixels (arm to arm) at a world point.
    pub fn cross(&mut self, x_m: f64, y_m: f64, size_px: f64, color: Color, width_px: f64) {
        let (cx, cy) = self.to_px(x_m, y_m);
        let h = 0.5 * size_px;
        self.line_px((cx - h, cy - h), (cx + h, cy + h), color, width_px);
        self.line_px((cx - h, cy + h), (cx + h, cy - h), color, width_px);
    }

    /// A pose marker: a circle of `radius_m` and a line along the heading (world angle, CCW).
    pub fn pose(
        &mut self,
        x_m: f64,
        y_m: f64,
        heading_rad: f64,
        radius_m: f64,
        color: Color,
        width_px: f64,
    ) {
        self.circle(x_m, y_m, radius_m, color, width_px);
        let (s, c) = heading_rad.sin_cos();
        let l = 2.0 * radius_m;
        self.line(x_m, y_m, x_m + c * l, y_m + s * l, color, width_px);
    }

    /// Paints a grid: each pixel whose centre lies in a cell gets that cell's colour. NaN cells
    /// and cells at or below `style.skip_at_or_below` are left unpainted.
    pub fn heat_map(
        &mut self,
        grid: &GridView<'_>,
        style: &HeatMapStyle,
    ) -> Result<(), RenderError> {
        // Re-check: the fields are public.
        let grid = GridView::new(
            grid.width,
            grid.height,
            grid.cell_size_m,
            grid.origin_x_m,
            grid.origin_y_m,
            grid.values,
        )?;
        let (lo, hi) = match style.range {
            Some(r) => r,
            None => finite_min_max(grid.values).unwrap_or((0.0, 1.0)),
        };
        let scale = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
        let gamma = if style.gamma.is_finite() && style.gamma > 0.0 {
            style.gamma
        } else {
            1.0
        };
        let r = grid.world_rect();
        let (x0, y0) = self.to_px(r.min_x_m, r.max_y_m);
        let (x1, y1) = self.to_px(r.max_x_m, r.min_y_m);
        let px_lo = (x0.floor().max(0.0)) as u32;
        let px_hi = (x1.ceil().min(self.img.width() as f64)).max(0.0) as u32;
        let py_lo = (y0.floor().max(0.0)) as u32;
        let py_hi = (y1.ceil().min(self.img.height() as f64)).max(0.0) as u32;
        for py in py_lo..py_hi {
            for px in px_lo..px_hi {
                let (xw, yw) = self.to_world(px as f64 + 0.5, py as f64 + 0.5);
                let Some((col, row)) = grid.cell_at(xw, yw) else {
                    continue;
                };
                let v = grid.value(col, row);
                if v.is_nan() || style.skip_at_or_below.is_some_and(|s| v <= s) {
                    continue;
                }
                let t = ((v - lo) * scale).clamp(0.0, 1.0);
                let t = if gamma == 1.0 { t } else { t.powf(gamma) };
                let c = style.color_map.color(t).with_opacity(style.opacity);
                self.blend_pixel(px as i64, py as i64, c, 1.0);
            }
        }
        Ok(())
    }

    /// Draws the map: walls as lines, clutter boxes and circles as thinner outlines.
    pub fn map(&mut self, map: &Map, wall: Color, wall_width_px: f64, clutter: Option<Color>) {
        for w in &map.walls {
            self.line(w.a.x, w.a.y, w.b.x, w.b.y, wall, wall_width_px);
        }
        let Some(cc) = clutter else { return };
        let cw = (0.5 * wall_width_px).max(1.0);
        for c in &map.clutter {
            match *c {
                Clutter::Box { .. } => {
                    for e in c.edges() {
                        self.line(e.a.x, e.a.y, e.b.x, e.b.y, cc, cw);
                    }
                }
                Clutter::Circle { centre, radius_m } => {
                    self.circle(centre.x, centre.y, radius_m, cc, cw)
                }
            }
        }
    }

    /// Text in a tiny built-in 3×5 font (digits, `.`, `-`, `+`, `:`, `%`, space and the letters
    /// `m s x y`), top-left corner at a pixel, each font pixel drawn as `scale`×`scale` pixels.
    /// Unknown characters are drawn as a hollow box. Meant for scale bars and axis ticks.
    pub fn text_px(&mut self, x_px: i64, y_px: i64, text: &str, scale: u32, color: Color) {
        let s = scale.max(1) as i64;
        let mut x = x_px;
        for ch in text.chars() {
            let rows = glyph(ch);
            for (ry, bits) in rows.iter().enumerate() {
                for rx in 0..3 {
                    if bits & (0b100 >> rx) != 0 {
                        for dy in 0..s {
                            for dx in 0..s {
                                self.blend_pixel(
                                    x + rx * s + dx,
                                    y_px + ry as i64 * s + dy,
                                    color,
                                    1.0,
                                );
                            }
                        }
                    }
                }
            }
            x += 4 * s;
        }
    }

    /// A scale bar of `length_m` with its label, at the bottom-left corner of the image.
    pub fn scale_bar(&mut self, length_m: f64, color: Color) {
        let len_px = length_m * self.px_per_m;
        let y = self.img.height() as f64 - 8.0;
        self.line_px((6.0, y), (6.0 + len_px, y), color, 2.0);
        self.line_px((6.0, y - 4.0), (6.0, y + 2.0), color, 2.0);
        self.line_px((6.0 + len_px, y - 4.0), (6.0 + len_px, y + 2.0), color, 2.0);
        let label = format!("{}m", trim_float(length_m));
        self.text_px(10 + len_px as i64, y as i64 - 5, &label, 2, color);
    }

    /// Writes the image as PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), RenderError> {
        let path = path.as_ref();
        self.img
            .save_with_format(path, image::ImageFormat::Png)
            .map_err(|error| RenderError::Save {
                path: path.to_path_buf(),
                error,
            })
    }

    /// The PNG bytes of the image (for tests and for writing to stdout).
    pub fn png_bytes(&self) -> Result<Vec<u8>, RenderError> {
        let mut out = std::io::Cursor::new(Vec::new());
        self.img
            .write_to(&mut out, image::ImageFormat::Png)
            .map_err(|error| RenderError::Save {
                path: PathBuf::from("<memory>"),
                error,
            })?;
        Ok(out.into_inner())
    }
}

/// A "nice" scale-bar length (1, 2 or 5 × 10^k metres) close to a fifth of `width_m`.
pub fn nice_scale_length_m(width_m: f64) -> f64 {
    let target = (width_m / 5.0).max(1e-3);
    let p = 10f64.powf(target.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|k| k * p)
        .find(|&l| l <= target)
        .unwrap_or(p)
}

/// Rounds a pixel extent up, ignoring floating-point dust: 153 cells × 0.1 m × 40 px/m is
/// 612.0000000000001, which must give 612 pixels, not 613.
fn px_ceil(px: f64) -> u64 {
    (px - 1e-6).ceil().max(0.0) as u64
}

fn trim_float(v: f64) -> String {
    let s = format!("{v:.2}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn finite_min_max(values: &[f32]) -> Option<(f32, f32)> {
    values
        .iter()
        .filter(|v| v.is_finite())
        .fold(None, |acc, &v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

fn dist_to_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 == 0.0 {
        0.0
    } else {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    };
    (p.0 - (a.0 + t * dx)).hypot(p.1 - (a.1 + t * dy))
}

/// 3×5 glyphs, one row per entry, bit 2 = left column.
fn glyph(ch: char) -> [u8; 5] {
    match ch.to_ascii_lowercase() {
        '0' => [0b111, 0b101, 0b101, 0b101, 0b111],
        '1' => [0b010, 0b110, 0b010, 0b010, 0b111],
        '2' => [0b111, 0b001, 0b111, 0b100, 0b111],
        '3' => [0b111, 0b001, 0b111, 0b001, 0b111],
        '4' => [0b101, 0b101, 0b111, 0b001, 0b001],
        '5' => [0b111, 0b100, 0b111, 0b001, 0b111],
        '6' => [0b111, 0b100, 0b111, 0b101, 0b111],
        '7' => [0b111, 0b001, 0b010, 0b010, 0b010],
        '8' => [0b111, 0b101, 0b111, 0b101, 0b111],
        '9' => [0b111, 0b101, 0b111, 0b001, 0b111],
        '.' => [0b000, 0b000, 0b000, 0b000, 0b010],
        '-' => [0b000, 0b000, 0b111, 0b000, 0b000],
        '+' => [0b000, 0b010, 0b111, 0b010, 0b000],
        ':' => [0b000, 0b010, 0b000, 0b010, 0b000],
        '%' => [0b101, 0b001, 0b010, 0b100, 0b101],
        ' ' => [0; 5],
        'm' => [0b000, 0b000, 0b111, 0b111, 0b101],
        's' => [0b011, 0b100, 0b010, 0b001, 0b110],
        'x' => [0b000, 0b101, 0b010, 0b010, 0b101],
        'y' => [0b101, 0b101, 0b010, 0b010, 0b010],
        _ => [0b111, 0b101, 0b101, 0b101, 0b111],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn canvas() -> Canvas {
        // 10 m × 5 m at 10 px/m, margin 2 → 104 × 54 px.
        Canvas::new(
            WorldRect::new(0.0, 0.0, 10.0, 5.0).unwrap(),
            10.0,
            2,
            Color::WHITE,
        )
        .unwrap()
    }

    #[test]
    fn size_and_transform_y_up() {
        let c = canvas();
        assert_eq!((c.width_px(), c.height_px()), (104, 54));
        assert_eq!(Canvas::size_for(&c.world(), 10.0, 2), (104, 54));
        assert_eq!(c.to_px(0.0, 0.0), (2.0, 52.0));
        assert_eq!(c.to_px(10.0, 5.0), (102.0, 2.0));
        // Higher y is higher up in the image (smaller row).
        assert!(c.to_px(1.0, 4.0).1 < c.to_px(1.0, 1.0).1);
        let (x, y) = c.to_world(c.to_px(3.3, 1.7).0, c.to_px(3.3, 1.7).1);
        assert!((x - 3.3).abs() < 1e-12 && (y - 1.7).abs() < 1e-12);
        assert_eq!(c.pixel_of(0.05, 4.95), (2, 2));
        // Floating-point dust does not add a pixel: 153 × 0.1 m at 40 px/m is 612 px.
        let g = [0.0f32; 153];
        let r = GridView::new(153, 1, 0.1, 0.05, 0.05, &g)
            .unwrap()
            .world_rect();
        assert_eq!(Canvas::size_for(&r, 40.0, 0).0, 612);
        assert_eq!(
            Canvas::new(r, 40.0, 3, Color::WHITE).unwrap().width_px(),
            618
        );
    }

    #[test]
    fn rejects_bad_geometry() {
        assert!(matches!(
            WorldRect::new(0.0, 0.0, 0.0, 1.0),
            Err(RenderError::InvalidBounds { .. })
        ));
        assert!(WorldRect::new(0.0, f64::NAN, 1.0, 1.0).is_err());
        let w = WorldRect::new(0.0, 0.0, 1.0, 1.0).unwrap();
        assert!(matches!(
            Canvas::new(w, 0.0, 0, Color::WHITE),
            Err(RenderError::InvalidScale { .. })
        ));
        let big = WorldRect::new(0.0, 0.0, 1000.0, 1.0).unwrap();
        assert!(matches!(
            Canvas::new(big, 100.0, 0, Color::WHITE),
            Err(RenderError::TooLarge { .. })
        ));
        let v = [0.0f32; 5];
        let e = GridView::new(2, 3, 0.1, 0.0, 0.0, &v).unwrap_err();
        assert!(e.to_string().contains("needs 6 values, got 5"), "{e}");
        assert!(GridView::new(1, 5, -0.1, 0.0, 0.0, &v).is_err());
    }

    #[test]
    fn horizontal_line_covers_its_row_only() {
        let mut c = canvas();
        c.line(1.0, 2.55, 9.0, 2.55, Color::BLACK, 1.0);
        let (_, row) = c.pixel_of(5.0, 2.55);
        let row = row as u32;
        for x in 15..=85 {
            assert_eq!(c.pixel(x, row), Some(Color::BLACK), "x={x}");
            assert_eq!(c.pixel(x, row - 2), Some(Color::WHITE));
            assert_eq!(c.pixel(x, row + 2), Some(Color::WHITE));
        }
        // Nothing beyond the end caps.
        assert_eq!(c.pixel(95, row), Some(Color::WHITE));
        assert_eq!(c.pixel(5, row), Some(Color::WHITE));
    }

    #[test]
    fn diagonal_line_is_continuous_and_thin() {
        let mut c = canvas();
        c.line(0.0, 0.0, 10.0, 5.0, Color::BLACK, 1.5);
        // Every column between the ends has a dark pixel, and no more than 4 touched pixels.
        for x in 3..101u32 {
            let touched: Vec<u8> = (0..c.height_px())
                .map(|y| c.pixel(x, y).unwrap().r)
                .filter(|&r| r < 255)
                .collect();
            assert!(!touched.is_empty(), "gap at column {x}");
            assert!(touched.len() <= 4, "column {x}: {touched:?}");
            assert!(
                touched.iter().any(|&r| r < 128),
                "column {x} too faint: {touched:?}"
            );
        }
    }

    #[test]
    fn alpha_blending_is_over() {
        let mut c = canvas();
        let r = WorldRect::new(1.0, 1.0, 2.0, 2.0).unwrap();
        c.fill_rect(&r, Color::rgba(0, 0, 0, 128));
        let (x, y) = c.pixel_of(1.5, 1.5);
        let p = c.pixel(x as u32, y as u32).unwrap();
        // 255 · (1 − 128/255) = 127.
        assert_eq!((p.r, p.g, p.b, p.a), (127, 127, 127, 255));
        c.fill_rect(&r, Color::RED);
        assert_eq!(c.pixel(x as u32, y as u32), Some(Color::RED));
        // Blending onto a transparent canvas keeps the source colour.
        let mut t = Canvas::new(r, 10.0, 0, Color::TRANSPARENT).unwrap();
        t.blend_pixel(3, 3, Color::rgba(200, 100, 0, 255), 0.5);
        let q = t.pixel(3, 3).unwrap();
        assert_eq!((q.r, q.g, q.b), (200, 100, 0));
        assert!((q.a as i32 - 128).abs() <= 1);
    }

    #[test]
    fn fill_rect_is_exact_on_pixel_edges() {
        let mut c = canvas();
        c.fill_rect(&WorldRect::new(1.0, 1.0, 2.0, 1.5).unwrap(), Color::BLUE);
        let painted = c
            .image()
            .pixels()
            .filter(|p| p.0[..3] == [Color::BLUE.r, Color::BLUE.g, Color::BLUE.b])
            .count();
        assert_eq!(painted, 10 * 5);
    }

    #[test]
    fn circle_outline_and_fill() {
        let mut c = canvas();
        c.circle(5.0, 2.5, 1.0, Color::BLACK, 1.0);
        let (cx, cy) = c.pixel_of(5.0, 2.5);
        // Centre untouched, rim dark at radius 10 px.
        assert_eq!(c.pixel(cx as u32, cy as u32), Some(Color::WHITE));
        let (rx, ry) = c.pixel_of(6.0 - 0.05, 2.5);
        assert!(c.pixel(rx as u32, ry as u32).unwrap().r < 128);
        let mut f = canvas();
        f.fill_circle(5.0, 2.5, 1.0, Color::BLACK);
        let dark = f.image().pixels().filter(|p| p.0[0] < 128).count() as f64;
        let area = std::f64::consts::PI * 10.0 * 10.0;
        assert!((dark - area).abs() / area < 0.05, "dark {dark} vs {area}");
    }

    #[test]
    fn cross_marks_its_centre() {
        let mut c = canvas();
        c.cross(3.0, 3.0, 8.0, Color::RED, 1.0);
        let (x, y) = c.pixel_of(3.0, 3.0);
        // The centre pixel straddles both arms.
        assert_ne!(c.pixel(x as u32, y as u32), Some(Color::WHITE));
        assert_ne!(c.pixel(x as u32 - 3, y as u32 - 3), Some(Color::WHITE));
        assert_eq!(c.pixel(x as u32, y as u32 - 3), Some(Color::WHITE));
    }

    #[test]
    fn heat_map_places_cells_by_centre_origin() {
        // 1 m cells; cell (0,0) centred at (1.5, 1.5) → covers x,y in [1,2).
        let v = [0.0f32, 1.0, 0.5, f32::NAN, 0.25, 0.75];
        let g = GridView::new(3, 2, 1.0, 1.5, 1.5, &v).unwrap();
        assert_eq!(g.cell_at(1.01, 1.01), Some((0, 0)));
        assert_eq!(g.cell_at(2.5, 1.2), Some((1, 0)));
        assert_eq!(g.cell_at(1.5, 2.5), Some((0, 1)));
        assert_eq!(g.cell_at(0.99, 1.5), None);
        let mut c = canvas();
        c.heat_map(&g, &HeatMapStyle::new(ColorMap::Grey)).unwrap();
        let at = |c: &Canvas, x: f64, y: f64| {
            let (px, py) = c.pixel_of(x, y);
            c.pixel(px as u32, py as u32).unwrap()
        };
        assert_eq!(at(&c, 1.5, 1.5), Color::WHITE); // value 0 → white in Grey
        assert_eq!(at(&c, 2.5, 1.5), Color::BLACK); // value 1 → black
        assert_eq!(at(&c, 3.5, 1.5).r, 128); // 0.5
        assert_eq!(at(&c, 1.5, 2.5), Color::WHITE); // NaN: not painted, background
        assert_eq!(at(&c, 2.5, 2.5).r, 191); // 0.25
        assert_eq!(at(&c, 0.5, 0.5), Color::WHITE); // outside the grid
                                                    // Every pixel inside the grid's rectangle is painted from exactly its cell: count black.
        let black = c.image().pixels().filter(|p| p.0[..3] == [0, 0, 0]).count();
        assert_eq!(black, 10 * 10);
    }

    #[test]
    fn heat_map_skip_and_range() {
        let v = [0.0f32, 2.0];
        let g = GridView::new(2, 1, 1.0, 0.5, 0.5, &v).unwrap();
        let mut c = canvas();
        c.heat_map(
            &g,
            &HeatMapStyle::new(ColorMap::Grey)
                .range(0.0, 4.0)
                .skip_at_or_below(0.0),
        )
        .unwrap();
        let (px, py) = c.pixel_of(1.5, 0.5);
        assert_eq!(c.pixel(px as u32, py as u32).unwrap().r, 128);
        let (px, py) = c.pixel_of(0.5, 0.5);
        assert_eq!(c.pixel(px as u32, py as u32), Some(Color::WHITE));
        // Gamma 0.5: the value 1 of range 0..4 (t = 0.25) is drawn like 0.5.
        let v = [1.0f32];
        let g = GridView::new(1, 1, 1.0, 0.5, 0.5, &v).unwrap();
        let mut c = canvas();
        c.heat_map(
            &g,
            &HeatMapStyle::new(ColorMap::Grey).range(0.0, 4.0).gamma(0.5),
        )
        .unwrap();
        let (px, py) = c.pixel_of(0.5, 0.5);
        assert_eq!(c.pixel(px as u32, py as u32).unwrap().r, 128);
    }

    #[test]
    fn colour_maps_hit_their_end_stops() {
        for cm in [ColorMap::Grey, ColorMap::Heat, ColorMap::Viridis] {
            let s = cm.stops();
            let first = s[0];
            let last = s[s.len() - 1];
            assert_eq!(cm.color(0.0), Color::rgb(first[0], first[1], first[2]));
            assert_eq!(cm.color(1.0), Color::rgb(last[0], last[1], last[2]));
            assert_eq!(cm.color(-3.0), cm.color(0.0));
            assert_eq!(cm.color(f32::NAN), cm.color(0.0));
        }
    }

    #[test]
    fn png_round_trip_keeps_pixels() {
        let mut c = canvas();
        c.line(0.0, 0.0, 10.0, 5.0, Color::MAGENTA, 2.0);
        c.scale_bar(nice_scale_length_m(10.0), Color::BLACK);
        let bytes = c.png_bytes().unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let back = image::load_from_memory(&bytes).unwrap().to_rgba8();
        assert_eq!(back.dimensions(), (104, 54));
        assert_eq!(back.as_raw(), c.image().as_raw());
        let dir = std::env::temp_dir().join(format!("fuzzyloc-render-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.png");
        c.save_png(&path).unwrap();
        let img = image::open(&path).unwrap();
        assert_eq!((img.width(), img.height()), (104, 54));
        std::fs::remove_dir_all(&dir).unwrap();
        let err = c.save_png("/nonexistent-dir/x.png").unwrap_err();
        assert!(err.to_string().contains("/nonexistent-dir/x.png"), "{err}");
    }

    #[test]
    fn nice_scale_lengths() {
        assert_eq!(nice_scale_length_m(12.5), 2.0);
        assert_eq!(nice_scale_length_m(42.6), 5.0);
        assert_eq!(nice_scale_length_m(100.0), 20.0);
        assert_eq!(nice_scale_length_m(3.0), 0.5);
        assert_eq!(trim_float(2.0), "2");
        assert_eq!(trim_float(0.5), "0.5");
    }

    #[test]
    fn text_draws_digit_pixels() {
        let mut c = canvas();
        c.text_px(10, 10, "1", 1, Color::BLACK);
        // '1' = 010/110/010/010/111 → 8 pixels.
        let dark = c.image().pixels().filter(|p| p.0[0] == 0).count();
        assert_eq!(dark, 8);
        assert_eq!(c.pixel(11, 10), Some(Color::BLACK));
        assert_eq!(c.pixel(10, 10), Some(Color::WHITE));
    }

    #[test]
    fn map_walls_are_drawn() {
        let map = Map::new("t", vec![fuzzyloc_core::map::Wall::new(1.0, 1.0, 9.0, 1.0)]);
        // A single horizontal wall has zero height: bounds must say so rather than divide by 0.
        let e = WorldRect::around_map(&map, 0.0).unwrap_err();
        assert!(e.to_string().contains("empty"), "{e}");
        let r = WorldRect::around_map(&map, 0.5).unwrap();
        assert_eq!(
            (r.min_x_m, r.min_y_m, r.max_x_m, r.max_y_m),
            (0.5, 0.5, 9.5, 1.5)
        );
        let mut c = canvas();
        c.map(&map, Color::BLACK, 2.0, Some(Color::GREY));
        let (x, y) = c.pixel_of(5.0, 1.0);
        assert!(c.pixel(x as u32, y as u32).unwrap().r < 64);
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(64))]

            /// world → pixel → world is the identity, and y is up.
            #[test]
            fn transform_round_trips(x in -5.0f64..15.0, y in -5.0f64..10.0, ppm in 1.0f64..80.0) {
                let c = Canvas::new(WorldRect::new(-5.0, -5.0, 15.0, 10.0).unwrap(), ppm, 3,
                    Color::WHITE).unwrap();
                let (px, py) = c.to_px(x, y);
                let (bx, by) = c.to_world(px, py);
                prop_assert!((bx - x).abs() < 1e-9 && (by - y).abs() < 1e-9);
                prop_assert!(c.to_px(x, y + 1.0).1 < py);
            }

            /// A line always covers the pixels of both of its end points, and never touches a
            /// pixel farther than its half width (+1 px of anti-aliasing) from the segment.
            #[test]
            fn lines_cover_their_ends_and_stay_close(
                x0 in 0.2f64..9.8, y0 in 0.2f64..4.8, x1 in 0.2f64..9.8, y1 in 0.2f64..4.8,
                w in 1.0f64..4.0,
            ) {
                let mut c = canvas();
                c.line(x0, y0, x1, y1, Color::BLACK, w);
                for (x, y) in [(x0, y0), (x1, y1)] {
                    let (px, py) = c.pixel_of(x, y);
                    prop_assert!(c.pixel(px as u32, py as u32).unwrap().r < 255);
                }
                let (a, b) = (c.to_px(x0, y0), c.to_px(x1, y1));
                for (px, py, p) in c.image().enumerate_pixels() {
                    if p.0[0] < 255 {
                        let d = dist_to_segment((px as f64 + 0.5, py as f64 + 0.5), a, b);
                        prop_assert!(d <= 0.5 * w + 0.5 + 1e-9, "pixel {px},{py} at {d}");
                    }
                }
            }

            /// Every pixel of a heat map gets the colour of the cell containing its centre.
            #[test]
            fn heat_map_pixels_come_from_their_cell(
                w in 1u32..6, h in 1u32..6, cell in 0.3f64..1.5, ox in 0.0f64..2.0, oy in 0.0f64..1.0,
            ) {
                let values: Vec<f32> = (0..w * h).map(|i| i as f32 / (w * h) as f32).collect();
                let g = GridView::new(w, h, cell, ox, oy, &values).unwrap();
                let mut c = Canvas::new(WorldRect::new(-1.0, -1.0, 12.0, 9.0).unwrap(), 7.0, 0,
                    Color::rgba(1, 2, 3, 255)).unwrap();
                c.heat_map(&g, &HeatMapStyle::new(ColorMap::Viridis).range(0.0, 1.0)).unwrap();
                for (px, py, p) in c.image().enumerate_pixels() {
                    let (x, y) = c.to_world(px as f64 + 0.5, py as f64 + 0.5);
                    let got = Color::rgba(p.0[0], p.0[1], p.0[2], p.0[3]);
                    match g.cell_at(x, y) {
                        Some((col, row)) => {
                            prop_assert_eq!(got, ColorMap::Viridis.color(g.value(col, row)));
                        }
                        None => prop_assert_eq!(got, Color::rgba(1, 2, 3, 255)),
                    }
                }
            }
        }
    }
}
