//! The line map of walls, the clutter that only a simulated world has, and a ray caster.
//!
//! File format (TOML, metres):
//! ```toml
//! name = "office"                      # optional
//! uncertainty_m = 0.05                 # optional: how far the walls may be off (default 0)
//! walls = [[x1, y1, x2, y2], ...]      # the localization map
//! clutter = [                          # optional: in the world, never in the localizer
//!   { box = [cx, cy, width, height], angle_deg = 0.0 },
//!   { circle = [cx, cy, radius] },
//! ]
//! points = [[x, y], ...]               # optional: non-wall surfaces the map's scans saw
//! ```
//! Parsing a string is not I/O: the caller reads the file and passes its name for errors.
//! [`resolve`] is the one rule for a map named by a user: a built-in name or a file.

use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};

use crate::geometry::{NormalLine, Point2, Vector2};

/// A wall: a line segment between two distinct points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wall {
    pub a: Point2<f64>,
    pub b: Point2<f64>,
}

impl Wall {
    pub fn new(x1: f64, y1: f64, x2: f64, y2: f64) -> Self {
        Self {
            a: Point2::new(x1, y1),
            b: Point2::new(x2, y2),
        }
    }
    pub fn length_m(&self) -> f64 {
        (self.b - self.a).norm()
    }
    /// Distance from `p` to the nearest point of the wall, metres.
    pub fn distance_m(&self, p: Point2<f64>) -> f64 {
        let d = self.b - self.a;
        let t = ((p - self.a).dot(&d) / d.norm_squared().max(1e-12)).clamp(0.0, 1.0);
        (p - (self.a + t * d)).norm()
    }
    pub fn line(&self) -> NormalLine {
        NormalLine::through(self.a, self.b)
    }
    /// Whether this wall lies on `other`'s line: both its endpoints within `tol_m` of that
    /// line and the two directions within [`ALONG_MAX_ANGLE_RAD`] (false for `tol_m <= 0` and
    /// for a zero-length wall). Two such walls are one surface drawn twice.
    pub fn lies_along(&self, other: &Wall, tol_m: f64) -> bool {
        let (u, v) = (other.b - other.a, self.b - self.a);
        let (lu, lv) = (u.norm(), v.norm());
        if tol_m <= 0.0 || lu <= 0.0 || lv <= 0.0 {
            return false;
        }
        let line = other.line();
        (u.x * v.y - u.y * v.x).abs() / (lu * lv) <= ALONG_MAX_ANGLE_RAD.sin()
            && line.signed_distance(self.a).abs() <= tol_m
            && line.signed_distance(self.b).abs() <= tol_m
    }
}

/// Largest magnitude of any map coordinate, metres: a building fits in ±10 km. Beyond it the
/// grid's cell arithmetic loses meaning (and a value like 1e300 overflows every count), so the
/// loader refuses it and [`Map::validate`] reports it for maps built in code.
pub const MAX_COORDINATE_M: f64 = 10_000.0;

/// Most walls in a map. A large building drawn wall by wall has a few thousand; beyond this the
/// cell–wall table alone would need gigabytes.
pub const MAX_WALLS: usize = 100_000;
/// Most non-wall points a map may hold ([`Map::points`]).
pub const MAX_POINTS: usize = 2_000_000;

/// Longest map text accepted by [`Map::from_toml_str`], bytes (about 600 bytes per wall at
/// [`MAX_WALLS`]): a larger text is refused before it is parsed.
pub const MAX_MAP_TEXT_BYTES: usize = 64 << 20;

/// Largest angle between two walls that [`Wall::lies_along`] treats as one line.
pub const ALONG_MAX_ANGLE_RAD: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// An object of the simulated world that the localization map does not contain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clutter {
    /// A rectangle centred at `centre`, of full `width_m` × `height_m`, rotated by `angle_rad`.
    Box {
        centre: Point2<f64>,
        width_m: f64,
        height_m: f64,
        angle_rad: f64,
    },
    /// A round object (radiator seen from above, a person, a bin).
    Circle { centre: Point2<f64>, radius_m: f64 },
}

impl Clutter {
    /// The four edges of a box (empty for a circle).
    pub fn edges(&self) -> Vec<Wall> {
        match *self {
            Clutter::Box {
                centre,
                width_m,
                height_m,
                angle_rad,
            } => {
                let (s, c) = angle_rad.sin_cos();
                let hx = Vector2::new(c, s) * (width_m / 2.0);
                let hy = Vector2::new(-s, c) * (height_m / 2.0);
                let p = [
                    centre + hx + hy,
                    centre - hx + hy,
                    centre - hx - hy,
                    centre + hx - hy,
                ];
                (0..4)
                    .map(|i| Wall {
                        a: p[i],
                        b: p[(i + 1) % 4],
                    })
                    .collect()
            }
            Clutter::Circle { .. } => Vec::new(),
        }
    }

    /// Distance along the ray to the first hit, if any.
    pub fn ray_hit(&self, origin: Point2<f64>, dir: Vector2<f64>) -> Option<f64> {
        match *self {
            Clutter::Circle { centre, radius_m } => ray_circle(origin, dir, centre, radius_m),
            Clutter::Box { .. } => self
                .edges()
                .iter()
                .filter_map(|w| ray_segment(origin, dir, w.a, w.b))
                .reduce(f64::min),
        }
    }
}

/// Axis-aligned bounds of a map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub min_x_m: f64,
    pub min_y_m: f64,
    pub max_x_m: f64,
    pub max_y_m: f64,
}

impl Bounds {
    pub fn width_m(&self) -> f64 {
        self.max_x_m - self.min_x_m
    }
    pub fn height_m(&self) -> f64 {
        self.max_y_m - self.min_y_m
    }
    pub fn contains(&self, x_m: f64, y_m: f64) -> bool {
        x_m >= self.min_x_m && x_m <= self.max_x_m && y_m >= self.min_y_m && y_m <= self.max_y_m
    }
}

/// A map: walls (what the localizer knows) and clutter (what only the world has).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Map {
    pub name: String,
    pub walls: Vec<Wall>,
    pub clutter: Vec<Clutter>,
    /// How far a wall's line may lie from the real surface, metres (0 = exact, a hand-drawn
    /// or simulated map). A map built from scans declares its own scatter here, and the
    /// sensor model widens its bands by it ([`crate::grid::GridConfig`]).
    pub uncertainty_m: f64,
    /// Places where the map's scans saw something that is not a wall (furniture, pillars), one
    /// per occupied cell of a 5 cm raster. The beam observation explains endpoints by them as
    /// well as by the walls; walls alone give the segments, the free space and the grid's
    /// geometry. Empty for drawn maps.
    pub points: Vec<Point2<f64>>,
}

/// Why a map could not be loaded. Names the file, the entry and the reason.
#[derive(Debug, Clone, PartialEq)]
pub struct MapLoadError {
    /// The file (or other origin) the text came from.
    pub source: String,
    /// The offending key and entry index, e.g. `walls[3]`, when there is one.
    pub entry: Option<String>,
    pub reason: String,
}

impl fmt::Display for MapLoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.entry {
            Some(e) => write!(f, "{}: {}: {}", self.source, e, self.reason),
            None => write!(f, "{}: {}", self.source, self.reason),
        }
    }
}

impl std::error::Error for MapLoadError {}

impl Map {
    pub fn new(name: impl Into<String>, walls: Vec<Wall>) -> Self {
        Self {
            name: name.into(),
            walls,
            clutter: Vec::new(),
            uncertainty_m: 0.0,
            points: Vec::new(),
        }
    }

    /// The same map, declaring its walls uncertain by `uncertainty_m` (see the field).
    pub fn with_uncertainty(mut self, uncertainty_m: f64) -> Self {
        self.uncertainty_m = uncertainty_m;
        self
    }

    /// Checks what the loader checks, for a map built in code: at least one wall, every
    /// coordinate finite and within ±[`MAX_COORDINATE_M`], no zero-length wall. `source`
    /// names the origin in the error.
    pub fn validate(&self, source: &str) -> Result<(), MapLoadError> {
        let err = |entry: String, reason: String| MapLoadError {
            source: source.to_string(),
            entry: Some(entry),
            reason,
        };
        if self.walls.is_empty() {
            return Err(err("walls".into(), "the map has no walls".into()));
        }
        let too_many = |what: &str, n: usize, max: usize| {
            err(
                what.into(),
                format!("{n} {what}, more than the {max} accepted"),
            )
        };
        if self.walls.len() > MAX_WALLS {
            return Err(too_many("walls", self.walls.len(), MAX_WALLS));
        }
        for (i, w) in self.walls.iter().enumerate() {
            check_coordinates(&[w.a.x, w.a.y, w.b.x, w.b.y])
                .map_err(|r| err(format!("walls[{i}]"), r))?;
            if w.length_m() < 1e-6 {
                return Err(err(
                    format!("walls[{i}]"),
                    "zero-length wall (both endpoints coincide)".into(),
                ));
            }
        }
        for (i, c) in self.clutter.iter().enumerate() {
            let nums = match *c {
                Clutter::Box {
                    centre,
                    width_m,
                    height_m,
                    angle_rad,
                } => vec![centre.x, centre.y, width_m, height_m, angle_rad],
                Clutter::Circle { centre, radius_m } => vec![centre.x, centre.y, radius_m],
            };
            check_coordinates(&nums).map_err(|r| err(format!("clutter[{i}]"), r))?;
        }
        if self.points.len() > MAX_POINTS {
            return Err(too_many("points", self.points.len(), MAX_POINTS));
        }
        for (i, p) in self.points.iter().enumerate() {
            check_coordinates(&[p.x, p.y]).map_err(|r| err(format!("points[{i}]"), r))?;
        }
        Ok(())
    }

    /// Parses the TOML map format (see the module docs). `source` names the origin in errors.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Map, MapLoadError> {
        let err = |entry: Option<String>, reason: String| MapLoadError {
            source: source.to_string(),
            entry,
            reason,
        };
        if text.len() > MAX_MAP_TEXT_BYTES {
            return Err(err(
                None,
                format!(
                    "the map text is {} MB, more than the {} MB accepted",
                    text.len() >> 20,
                    MAX_MAP_TEXT_BYTES >> 20
                ),
            ));
        }
        let table: toml::Table = text
            .parse()
            .map_err(|e: toml::de::Error| err(None, format!("not valid TOML: {}", e.message())))?;
        for key in table.keys() {
            if !matches!(
                key.as_str(),
                "name" | "walls" | "clutter" | "uncertainty_m" | "points"
            ) {
                return Err(err(
                    Some(key.clone()),
                    "unknown key (expected name, uncertainty_m, walls, clutter, points)".into(),
                ));
            }
        }
        let uncertainty_m = match table.get("uncertainty_m") {
            None => 0.0,
            Some(v) => match v.as_float().or_else(|| v.as_integer().map(|i| i as f64)) {
                Some(u) if u.is_finite() && (0.0..=1.0).contains(&u) => u,
                _ => {
                    return Err(err(
                        Some("uncertainty_m".into()),
                        "must be a number of metres in [0, 1]".into(),
                    ))
                }
            },
        };
        let name = match table.get("name") {
            None => String::new(),
            Some(toml::Value::String(s)) => s.clone(),
            Some(_) => return Err(err(Some("name".into()), "must be a string".into())),
        };
        let walls_v = table
            .get("walls")
            .ok_or_else(|| err(None, "missing key `walls`".into()))?
            .as_array()
            .ok_or_else(|| {
                err(
                    Some("walls".into()),
                    "must be an array of [x1, y1, x2, y2]".into(),
                )
            })?;
        if walls_v.len() > MAX_WALLS {
            return Err(err(
                Some("walls".into()),
                format!(
                    "{} walls, more than the {MAX_WALLS} accepted",
                    walls_v.len()
                ),
            ));
        }
        let mut walls = Vec::with_capacity(walls_v.len());
        for (i, w) in walls_v.iter().enumerate() {
            let entry = Some(format!("walls[{i}]"));
            let nums = numbers(w, 4).map_err(|r| err(entry.clone(), r))?;
            check_coordinates(&nums).map_err(|r| err(entry.clone(), r))?;
            let wall = Wall::new(nums[0], nums[1], nums[2], nums[3]);
            if wall.length_m() < 1e-6 {
                return Err(err(
                    entry,
                    "zero-length wall (both endpoints coincide)".into(),
                ));
            }
            walls.push(wall);
        }
        if walls.is_empty() {
            return Err(err(Some("walls".into()), "the map has no walls".into()));
        }
        let mut clutter = Vec::new();
        if let Some(c) = table.get("clutter") {
            let arr = c
                .as_array()
                .ok_or_else(|| err(Some("clutter".into()), "must be an array of tables".into()))?;
            for (i, item) in arr.iter().enumerate() {
                let entry = Some(format!("clutter[{i}]"));
                let t = item
                    .as_table()
                    .ok_or_else(|| err(entry.clone(), "must be a table".into()))?;
                let c = parse_clutter(t).map_err(|r| err(entry.clone(), r))?;
                clutter.push(c);
            }
        }
        // Their count and coordinates are checked by `validate` below, with the walls'.
        let points = match table.get("points") {
            None => Vec::new(),
            Some(v) => v
                .as_array()
                .ok_or_else(|| err(Some("points".into()), "must be an array of [x, y]".into()))?
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    numbers(p, 2)
                        .map(|n| Point2::new(n[0], n[1]))
                        .map_err(|r| err(Some(format!("points[{i}]")), r))
                })
                .collect::<Result<Vec<_>, _>>()?,
        };
        let map = Map {
            name,
            walls,
            clutter,
            uncertainty_m,
            points,
        };
        // Clutter sizes and positions get the same bound as wall coordinates.
        map.validate(source)?;
        Ok(map)
    }

    /// Writes the map in the TOML format read by [`Map::from_toml_str`].
    pub fn to_toml_string(&self) -> String {
        let mut s = String::new();
        if !self.name.is_empty() {
            s.push_str(&format!("name = {:?}\n", self.name));
        }
        if self.uncertainty_m > 0.0 {
            s.push_str(&format!("uncertainty_m = {:.4}\n", self.uncertainty_m));
        }
        s.push_str("walls = [\n");
        for w in &self.walls {
            s.push_str(&format!(
                "  [{:.4}, {:.4}, {:.4}, {:.4}],\n",
                w.a.x, w.a.y, w.b.x, w.b.y
            ));
        }
        s.push_str("]\n");
        if !self.clutter.is_empty() {
            s.push_str("clutter = [\n");
            for c in &self.clutter {
                match *c {
                    Clutter::Box {
                        centre,
                        width_m,
                        height_m,
                        angle_rad,
                    } => s.push_str(&format!(
                        "  {{ box = [{:.4}, {:.4}, {:.4}, {:.4}], angle_deg = {:.3} }},\n",
                        centre.x,
                        centre.y,
                        width_m,
                        height_m,
                        angle_rad.to_degrees()
                    )),
                    Clutter::Circle { centre, radius_m } => s.push_str(&format!(
                        "  {{ circle = [{:.4}, {:.4}, {:.4}] }},\n",
                        centre.x, centre.y, radius_m
                    )),
                }
            }
            s.push_str("]\n");
        }
        if !self.points.is_empty() {
            s.push_str("points = [\n");
            for p in &self.points {
                s.push_str(&format!("  [{:.3}, {:.3}],\n", p.x, p.y));
            }
            s.push_str("]\n");
        }
        s
    }

    /// Bounds of the walls (clutter lies inside the building by construction).
    pub fn bounds(&self) -> Bounds {
        let mut b = Bounds {
            min_x_m: f64::INFINITY,
            min_y_m: f64::INFINITY,
            max_x_m: f64::NEG_INFINITY,
            max_y_m: f64::NEG_INFINITY,
        };
        for w in &self.walls {
            for p in [w.a, w.b] {
                b.min_x_m = b.min_x_m.min(p.x);
                b.min_y_m = b.min_y_m.min(p.y);
                b.max_x_m = b.max_x_m.max(p.x);
                b.max_y_m = b.max_y_m.max(p.y);
            }
        }
        b
    }

    /// The range along a ray from `origin` at world angle `angle_rad` to the first wall (and,
    /// when `with_clutter`, clutter) closer than `max_range_m`; `None` when nothing is hit.
    pub fn cast_ray(
        &self,
        origin: Point2<f64>,
        angle_rad: f64,
        max_range_m: f64,
        with_clutter: bool,
    ) -> Option<f64> {
        let dir = Vector2::new(angle_rad.cos(), angle_rad.sin());
        let mut best = f64::INFINITY;
        for w in &self.walls {
            if let Some(t) = ray_segment(origin, dir, w.a, w.b) {
                best = best.min(t);
            }
        }
        if with_clutter {
            for c in &self.clutter {
                if let Some(t) = c.ray_hit(origin, dir) {
                    best = best.min(t);
                }
            }
        }
        (best < max_range_m).then_some(best)
    }

    /// Whether the open segment `p`→`q` crosses any wall (other than those in `skip`).
    pub fn segment_blocked(&self, p: Point2<f64>, q: Point2<f64>, skip: Option<usize>) -> bool {
        let d = q - p;
        let len = d.norm();
        if len < 1e-12 {
            return false;
        }
        let dir = d / len;
        self.walls.iter().enumerate().any(|(i, w)| {
            Some(i) != skip
                && ray_segment(p, dir, w.a, w.b).is_some_and(|t| t > 1e-9 && t < len - 1e-9)
        })
    }
}

/// Names of the maps compiled into the crate (see [`builtin`]).
pub const BUILTIN_MAPS: &[&str] = &["office", "basement"];

/// A built-in map by name: `office` (≈12.5 × 9.1 m, rooms off a corridor, the paper's office
/// scale) or `basement` (≈15.3 × 42.6 m, long corridors). Both carry clutter (tables, radiators,
/// cabinets) for the simulator; the localizer only ever sees `walls`. The text is compiled in
/// with `include_str!`, so this does no I/O.
pub fn builtin(name: &str) -> Option<Map> {
    let text = match name {
        "office" => include_str!("../maps/office.toml"),
        "basement" => include_str!("../maps/basement.toml"),
        _ => return None,
    };
    // The files are part of the crate and are checked by a test, so a failure here is a bug.
    Some(Map::from_toml_str(text, &format!("builtin:{name}")).expect("built-in map parses"))
}

/// Why [`resolve`] found no map: each variant names what was tried.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapResolveError {
    /// Not a built-in name, and not written like a map file either (no `/`, no `.toml`).
    #[error("{spec:?} is neither a built-in map ({}) nor a .toml file path", BUILTIN_MAPS.join(", "))]
    Unknown { spec: String },
    /// The file could not be opened or read, or is not UTF-8 text.
    #[error("cannot read {}: {reason}", file.display())]
    Read { file: PathBuf, reason: String },
    /// The file holds more than [`MAX_MAP_TEXT_BYTES`].
    #[error("{} is more than the {} MB a map may have", file.display(), MAX_MAP_TEXT_BYTES >> 20)]
    TooLarge { file: PathBuf },
    /// The file's text is not a valid map (the error names the file and the entry).
    #[error(transparent)]
    Parse(#[from] MapLoadError),
}

/// The one rule for a map named by a user (a config's `map`, a command's `--map` or `MAP`): a
/// built-in name ([`BUILTIN_MAPS`]) is that map; anything else must be written like a map file
/// (it contains a `/` or ends in `.toml`), and a relative path is taken relative to `base_dir`
/// (the config file's directory; `None`: the working directory). A file named like a built-in
/// map is therefore read as `./office`, not `office`.
///
/// The crate does no I/O of its own: `open` opens the file (`std::fs::File::open`; a test can
/// hand it bytes), and at most [`MAX_MAP_TEXT_BYTES`] + 1 bytes are read from it, so a huge
/// file (or a device) is refused without being read whole.
pub fn resolve<R: std::io::Read>(
    spec: &str,
    base_dir: Option<&Path>,
    open: impl FnOnce(PathBuf) -> std::io::Result<R>,
) -> Result<Map, MapResolveError> {
    if let Some(m) = builtin(spec) {
        return Ok(m);
    }
    if !(spec.contains('/') || spec.ends_with(".toml")) {
        return Err(MapResolveError::Unknown {
            spec: spec.to_string(),
        });
    }
    let file = match base_dir {
        Some(dir) if Path::new(spec).is_relative() => dir.join(spec),
        _ => PathBuf::from(spec),
    };
    let read_error = |reason: String| MapResolveError::Read {
        file: file.clone(),
        reason,
    };
    let mut bytes = Vec::new();
    open(file.clone())
        .and_then(|r| {
            r.take(MAX_MAP_TEXT_BYTES as u64 + 1)
                .read_to_end(&mut bytes)
        })
        .map_err(|e| read_error(e.to_string()))?;
    if bytes.len() > MAX_MAP_TEXT_BYTES {
        return Err(MapResolveError::TooLarge { file });
    }
    // The words of `std::fs::read_to_string`'s refusal.
    let text = String::from_utf8(bytes)
        .map_err(|_| read_error("stream did not contain valid UTF-8".to_string()))?;
    Ok(Map::from_toml_str(&text, &file.display().to_string())?)
}

fn numbers(v: &toml::Value, n: usize) -> Result<Vec<f64>, String> {
    let arr = v
        .as_array()
        .ok_or_else(|| format!("must be an array of {n} numbers"))?;
    if arr.len() != n {
        return Err(format!(
            "must have exactly {n} numbers, found {}",
            arr.len()
        ));
    }
    arr.iter()
        .enumerate()
        .map(|(k, x)| {
            let f = match x {
                toml::Value::Float(f) => *f,
                toml::Value::Integer(i) => *i as f64,
                other => {
                    return Err(format!(
                        "element {k} is not a number ({})",
                        other.type_str()
                    ))
                }
            };
            if f.is_finite() {
                Ok(f)
            } else {
                Err(format!("element {k} is not finite ({f})"))
            }
        })
        .collect()
}

/// Every value finite and within ±[`MAX_COORDINATE_M`] (values shown with 4 significant
/// digits, never as 300-digit numbers).
fn check_coordinates(nums: &[f64]) -> Result<(), String> {
    for (k, &f) in nums.iter().enumerate() {
        if !f.is_finite() {
            return Err(format!("element {k} is not finite ({f})"));
        }
        if f.abs() > MAX_COORDINATE_M {
            return Err(format!(
                "element {k} ({f:.3e}) is beyond ±{MAX_COORDINATE_M:.0} m (a building fits in ±10 km)"
            ));
        }
    }
    Ok(())
}

fn parse_clutter(t: &toml::Table) -> Result<Clutter, String> {
    if let Some(b) = t.get("box") {
        let n = numbers(b, 4).map_err(|e| format!("box {e}"))?;
        let angle_deg = match t.get("angle_deg") {
            None => 0.0,
            Some(v) => v
                .as_float()
                .or(v.as_integer().map(|i| i as f64))
                .ok_or("angle_deg must be a number")?,
        };
        if n[2] <= 0.0 || n[3] <= 0.0 {
            return Err("box width and height must be positive".into());
        }
        Ok(Clutter::Box {
            centre: Point2::new(n[0], n[1]),
            width_m: n[2],
            height_m: n[3],
            angle_rad: angle_deg.to_radians(),
        })
    } else if let Some(c) = t.get("circle") {
        let n = numbers(c, 3).map_err(|e| format!("circle {e}"))?;
        if n[2] <= 0.0 {
            return Err("circle radius must be positive".into());
        }
        Ok(Clutter::Circle {
            centre: Point2::new(n[0], n[1]),
            radius_m: n[2],
        })
    } else {
        Err("expected a `box = [cx, cy, w, h]` or `circle = [cx, cy, r]` entry".into())
    }
}

/// Distance `t ≥ 0` along the unit ray `origin + t·dir` to segment `a`–`b`, if it is hit.
#[inline]
pub fn ray_segment(
    origin: Point2<f64>,
    dir: Vector2<f64>,
    a: Point2<f64>,
    b: Point2<f64>,
) -> Option<f64> {
    let e = b - a;
    let denom = dir.x * e.y - dir.y * e.x;
    if denom.abs() < 1e-15 {
        return None;
    }
    let w = a - origin;
    let t = (w.x * e.y - w.y * e.x) / denom;
    let u = (w.x * dir.y - w.y * dir.x) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Distance along the unit ray to a circle, if it is hit from outside.
#[inline]
pub fn ray_circle(
    origin: Point2<f64>,
    dir: Vector2<f64>,
    centre: Point2<f64>,
    radius_m: f64,
) -> Option<f64> {
    let oc = origin - centre;
    let b = oc.dot(&dir);
    let c = oc.dot(&oc) - radius_m * radius_m;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t >= 0.0).then_some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROOM: &str = "name = \"room\"\nwalls = [[0,0,4,0],[4,0,4,3],[4,3,0,3],[0,3,0,0]]\nclutter = [{ box = [2.0, 1.5, 0.4, 0.4] }, { circle = [3.0, 2.0, 0.2] }]\n";

    #[test]
    fn parses_and_round_trips() {
        let m = Map::from_toml_str(ROOM, "room.toml").unwrap();
        assert_eq!(m.walls.len(), 4);
        assert_eq!(m.clutter.len(), 2);
        let again = Map::from_toml_str(&m.to_toml_string(), "again").unwrap();
        assert_eq!(again.walls.len(), 4);
        assert!((again.walls[1].b.y - 3.0).abs() < 1e-9);
        assert_eq!(again.clutter.len(), 2);
        assert_eq!(again.uncertainty_m, 0.0);
        assert!(!m.to_toml_string().contains("uncertainty_m"));
    }

    #[test]
    fn uncertainty_is_read_written_and_checked() {
        let m = Map::from_toml_str(&format!("uncertainty_m = 0.04\n{ROOM}"), "u.toml").unwrap();
        assert_eq!(m.uncertainty_m, 0.04);
        let again = Map::from_toml_str(&m.to_toml_string(), "again").unwrap();
        assert!((again.uncertainty_m - 0.04).abs() < 1e-9);
        for bad in ["-0.1", "2.0", "\"a\"", "nan"] {
            let e = Map::from_toml_str(&format!("uncertainty_m = {bad}\n{ROOM}"), "u.toml")
                .unwrap_err();
            assert_eq!(e.entry.as_deref(), Some("uncertainty_m"), "{bad}: {e}");
            assert!(e.reason.contains("[0, 1]"), "{e}");
        }
    }

    #[test]
    fn points_are_read_written_and_checked() {
        let m = Map::from_toml_str(
            &format!("{ROOM}points = [[1.25, 2.5], [3, 0.05]]\n"),
            "p.toml",
        )
        .unwrap();
        assert_eq!(
            m.points,
            vec![Point2::new(1.25, 2.5), Point2::new(3.0, 0.05)]
        );
        let again = Map::from_toml_str(&m.to_toml_string(), "again").unwrap();
        assert_eq!(again.points, m.points);
        // None written for a map without them; none read.
        let plain = Map::from_toml_str(ROOM, "room.toml").unwrap();
        assert!(plain.points.is_empty());
        assert!(!plain.to_toml_string().contains("points"));
        for (bad, entry) in [
            ("points = 3", "points"),
            ("points = [[1, 2, 3]]", "points[0]"),
            ("points = [[0, 0], [1e300, 0]]", "points[1]"),
            ("points = [[\"a\", 0]]", "points[0]"),
        ] {
            let e = Map::from_toml_str(&format!("{ROOM}{bad}\n"), "p.toml").unwrap_err();
            assert_eq!(e.entry.as_deref(), Some(entry), "{bad}: {e}");
        }
        let mut big = plain.clone();
        big.points = vec![Point2::new(1.0, 1.0); MAX_POINTS + 1];
        assert_eq!(
            big.validate("big").unwrap_err().entry.as_deref(),
            Some("points")
        );
    }

    #[test]
    fn errors_name_entry_and_reason() {
        let e = Map::from_toml_str("walls = [[0,0,1,0],[1,1,1,1]]", "m.toml").unwrap_err();
        assert_eq!(e.entry.as_deref(), Some("walls[1]"));
        assert!(e.to_string().contains("m.toml: walls[1]: zero-length"));
        let e = Map::from_toml_str("walls = [[0,0,\"a\",0]]", "m.toml").unwrap_err();
        assert!(e.reason.contains("element 2 is not a number"), "{e}");
        let e = Map::from_toml_str("walls = [[0,0,nan,0]]", "m.toml").unwrap_err();
        assert!(e.reason.contains("not finite"), "{e}");
        let e = Map::from_toml_str("wals = []", "m.toml").unwrap_err();
        assert_eq!(e.entry.as_deref(), Some("wals"));
    }

    #[test]
    fn ray_caster_hits_walls_and_clutter() {
        let m = Map::from_toml_str(ROOM, "room").unwrap();
        let o = Point2::new(1.0, 1.5);
        let r = m.cast_ray(o, 0.0, 10.0, false).unwrap();
        assert!((r - 3.0).abs() < 1e-12);
        let r = m.cast_ray(o, 0.0, 10.0, true).unwrap();
        assert!((r - 0.8).abs() < 1e-12);
        let r = m
            .cast_ray(
                Point2::new(3.0, 1.0),
                std::f64::consts::FRAC_PI_2,
                10.0,
                true,
            )
            .unwrap();
        assert!((r - 0.8).abs() < 1e-12);
        assert_eq!(m.cast_ray(o, 0.0, 2.0, false), None);
        assert!(m.segment_blocked(Point2::new(1.0, 1.0), Point2::new(5.0, 1.0), None));
        assert!(!m.segment_blocked(Point2::new(1.0, 1.0), Point2::new(3.0, 1.0), None));
    }

    #[test]
    fn builtin_maps_parse_and_have_the_papers_scale() {
        for &name in BUILTIN_MAPS {
            let m = builtin(name).unwrap();
            assert_eq!(m.name, name);
            assert!(
                !m.clutter.is_empty(),
                "{name} has clutter for the simulator"
            );
            let b = m.bounds();
            for c in &m.clutter {
                let centre = match *c {
                    Clutter::Box { centre, .. } | Clutter::Circle { centre, .. } => centre,
                };
                assert!(
                    b.contains(centre.x, centre.y),
                    "{name}: clutter inside the walls"
                );
            }
        }
        let o = builtin("office").unwrap().bounds();
        assert!((o.width_m() - 12.5).abs() < 0.05 && (o.height_m() - 9.1).abs() < 0.05);
        let b = builtin("basement").unwrap().bounds();
        assert!((b.width_m() - 15.3).abs() < 0.05 && (b.height_m() - 42.6).abs() < 0.05);
        assert!(builtin("nowhere").is_none());
    }

    /// A reader of `text` that records the path it was opened for.
    fn opener<'a>(
        text: &'a [u8],
        opened: &'a std::cell::RefCell<Option<PathBuf>>,
    ) -> impl FnOnce(PathBuf) -> std::io::Result<&'a [u8]> {
        move |p| {
            *opened.borrow_mut() = Some(p);
            Ok(text)
        }
    }

    #[test]
    fn a_built_in_name_wins_and_a_file_must_look_like_one() {
        let opened = std::cell::RefCell::new(None);
        let office = resolve("office", Some(Path::new("/etc")), opener(b"", &opened)).unwrap();
        assert_eq!(office, builtin("office").unwrap());
        assert_eq!(*opened.borrow(), None, "a built-in name opens no file");
        let e = resolve("atlantis", None, opener(b"", &opened)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "\"atlantis\" is neither a built-in map (office, basement) nor a .toml file path"
        );
        assert_eq!(*opened.borrow(), None);
        let text = b"walls = [[0, 0, 4, 0]]\n";
        for (spec, base, file) in [
            ("room.toml", Some("/etc/robot"), "/etc/robot/room.toml"),
            ("maps/room", Some("/etc/robot"), "/etc/robot/maps/room"),
            ("/srv/room.toml", Some("/etc/robot"), "/srv/room.toml"),
            ("./office", None, "./office"),
            ("room.toml", None, "room.toml"),
        ] {
            let m = resolve(spec, base.map(Path::new), opener(text, &opened)).unwrap();
            assert_eq!(m.walls, vec![Wall::new(0.0, 0.0, 4.0, 0.0)], "{spec}");
            assert_eq!(opened.borrow().as_deref(), Some(Path::new(file)), "{spec}");
        }
    }

    #[test]
    fn a_file_that_is_no_map_is_refused_naming_the_file() {
        let opened = std::cell::RefCell::new(None);
        let missing = |_: PathBuf| -> std::io::Result<&[u8]> {
            Err(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "no such file",
            ))
        };
        let e = resolve("/m/room.toml", None, missing).unwrap_err();
        assert!(
            matches!(&e, MapResolveError::Read { file, .. } if file == Path::new("/m/room.toml")),
            "{e}"
        );
        assert_eq!(e.to_string(), "cannot read /m/room.toml: no such file");
        let e = resolve("/m/room.toml", None, opener(b"\xff\xfe", &opened)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot read /m/room.toml: stream did not contain valid UTF-8"
        );
        let e = resolve("/m/room.toml", None, opener(b"walls = 3\n", &opened)).unwrap_err();
        assert!(
            matches!(&e, MapResolveError::Parse(p) if p.source == "/m/room.toml"),
            "{e}"
        );
        // A huge file is refused after reading one byte more than a map may have.
        let huge = std::io::repeat(b' ').take(u64::MAX);
        let e = resolve("/dev/zero.toml", None, |_| Ok(huge)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "/dev/zero.toml is more than the 64 MB a map may have"
        );
    }
}
