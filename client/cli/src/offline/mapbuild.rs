//! Building a line map of walls from scans taken at known poses, with the project's own
//! perception: each scan goes through `fuzzyloc_core`'s fuzzy-segment extractor (breakpoints,
//! IEPF, orthogonal fit), every segment is moved into the world frame with the scan's
//! ground-truth pose, and collinear overlapping segments are fused:
//!
//! * a segment joins a wall when their directions differ by less than `max_angle_rad`, both of
//!   its endpoints lie within `max_offset_m` of the wall's line and the gap between them along
//!   the line is below `max_gap_m`; it joins the closest such wall;
//! * a wall is the total-least-squares line of all its members' readings: each member adds the
//!   second moments of its readings, modelled as `n_points` readings spread uniformly along the
//!   segment (mean = midpoint, covariance = `d dᵀ / 12`), so long, dense observations weigh
//!   most; its extent is the union of its members' extents projected on that line;
//! * after all scans, walls that became mergeable as they grew are merged the same way;
//! * only walls at least `min_length_m` long and observed in at least `min_scans` different
//!   scans are kept (people, doors that moved and one-off clutter are dropped).
//!
//! Segments whose ρ support is wider than `max_support_m` (poor fits, far, grazing) are not
//! used. Last, a free-space check with the same scans drops walls that most beams meeting them
//! pass through (phantom lines bridging objects across free space, doors open in other scans).
//! Pure code: scans and poses in, walls out.

use fuzzyloc_core::geometry::{Point2, Pose2, Vector2};
use fuzzyloc_core::map::Wall;
use fuzzyloc_core::scan::{LaserMount, Scan};
use fuzzyloc_core::segment::{ExtractorConfig, FuzzySegment, SegmentExtractor};

/// Parameters of [`MapBuilder`] (each field names its default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapBuildConfig {
    /// Largest direction difference for fusing, radians. Default 3°.
    pub max_angle_rad: f64,
    /// Largest distance of a segment's endpoints from the wall line, metres. Default 0.05 m.
    pub max_offset_m: f64,
    /// Largest gap along the line between a segment and a wall, metres. Default 0.20 m.
    pub max_gap_m: f64,
    /// Shortest wall kept, metres. Default 1.0 m.
    pub min_length_m: f64,
    /// Fewest distinct scans a kept wall was observed in. Default 3.
    pub min_scans: u32,
    /// Segments with a wider ρ support are not used, metres. Default 0.15 m.
    pub max_support_m: f64,
    /// Free-space check: a wall is dropped when more than this fraction of the laser beams
    /// that meet it pass through it (a phantom line across free space, a door that was open
    /// in other scans). 1 disables. Default 0.3.
    pub max_pass_through: f64,
    /// Free-space check: use every n-th beam of each scan. Default 2.
    pub carve_beam_stride: usize,
    /// Duplicates: a wall is dropped when a better supported kept wall runs along it —
    /// directions within 10°, both its endpoints within this distance of that wall's line and
    /// 90 % of its length beside that wall (one that only partly overlaps is kept: dropping it
    /// at half its length beside the other cuts 2 m off a corridor wall of Freiburg 079). Such
    /// pairs are one surface fitted twice (scans at grazing incidence, a slightly bent wall,
    /// SLAM pose error between visits); the copy in front would hide the other from the
    /// localizer's cells. 0 disables. Default 0.2 m.
    pub max_duplicate_offset_m: f64,
    /// The map declares as its uncertainty (`Map::uncertainty_m`) this quantile, weighted by
    /// readings, of the distance of the used segments from the final wall each runs along
    /// (pose error between visits, fit error, bent walls and the duplicates dropped).
    /// Default 0.9.
    pub uncertainty_quantile: f64,
}

impl Default for MapBuildConfig {
    fn default() -> Self {
        Self {
            max_angle_rad: 3f64.to_radians(),
            max_offset_m: 0.05,
            max_gap_m: 0.20,
            min_length_m: 1.0,
            min_scans: 3,
            max_support_m: 0.15,
            max_pass_through: 0.3,
            carve_beam_stride: 2,
            max_duplicate_offset_m: 0.2,
            uncertainty_quantile: 0.9,
        }
    }
}

/// A wall being built: weighted moments of its readings and its extent.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cluster {
    w: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
    /// Extreme member endpoints along the line.
    ext_a: Point2<f64>,
    ext_b: Point2<f64>,
    n_scans: u32,
    last_scan: usize,
    /// Cached line: centroid and unit direction.
    centre: Point2<f64>,
    dir: Vector2<f64>,
}

impl Cluster {
    fn new(p: Point2<f64>, q: Point2<f64>, weight: f64, scan: usize) -> Cluster {
        let mut c = Cluster {
            w: 0.0,
            sx: 0.0,
            sy: 0.0,
            sxx: 0.0,
            sxy: 0.0,
            syy: 0.0,
            ext_a: p,
            ext_b: q,
            n_scans: 1,
            last_scan: scan,
            centre: p,
            dir: Vector2::new(1.0, 0.0),
        };
        c.add_moments(p, q, weight);
        c.refit();
        c
    }

    fn add_moments(&mut self, p: Point2<f64>, q: Point2<f64>, weight: f64) {
        let m = Point2::new(0.5 * (p.x + q.x), 0.5 * (p.y + q.y));
        let d = q - p;
        self.w += weight;
        self.sx += weight * m.x;
        self.sy += weight * m.y;
        self.sxx += weight * (d.x * d.x / 12.0 + m.x * m.x);
        self.sxy += weight * (d.x * d.y / 12.0 + m.x * m.y);
        self.syy += weight * (d.y * d.y / 12.0 + m.y * m.y);
    }

    /// Total least squares: the direction is the major eigenvector of the covariance.
    fn refit(&mut self) {
        let (mx, my) = (self.sx / self.w, self.sy / self.w);
        let cxx = self.sxx / self.w - mx * mx;
        let cxy = self.sxy / self.w - mx * my;
        let cyy = self.syy / self.w - my * my;
        let angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
        self.centre = Point2::new(mx, my);
        self.dir = Vector2::new(angle.cos(), angle.sin());
        let (ta, tb) = (self.t(self.ext_a), self.t(self.ext_b));
        if ta > tb {
            std::mem::swap(&mut self.ext_a, &mut self.ext_b);
        }
    }

    fn t(&self, p: Point2<f64>) -> f64 {
        (p - self.centre).dot(&self.dir)
    }

    fn offset(&self, p: Point2<f64>) -> f64 {
        let v = p - self.centre;
        (v.x * self.dir.y - v.y * self.dir.x).abs()
    }

    fn extent(&self) -> (f64, f64) {
        (self.t(self.ext_a), self.t(self.ext_b))
    }

    fn length_m(&self) -> f64 {
        let (a, b) = self.extent();
        b - a
    }

    /// How well the segment `p`–`q` fits this wall: its largest endpoint offset, when it fits.
    fn fit(&self, p: Point2<f64>, q: Point2<f64>, cfg: &MapBuildConfig) -> Option<f64> {
        let d = q - p;
        let len = d.norm();
        if len <= 0.0 {
            return None;
        }
        let cos = (d.dot(&self.dir) / len).abs().min(1.0);
        if cos.acos() > cfg.max_angle_rad {
            return None;
        }
        let off = self.offset(p).max(self.offset(q));
        if off > cfg.max_offset_m {
            return None;
        }
        let (a, b) = self.extent();
        let (tp, tq) = (self.t(p), self.t(q));
        let (lo, hi) = (tp.min(tq), tp.max(tq));
        let gap = (lo - b).max(a - hi).max(0.0);
        (gap <= cfg.max_gap_m).then_some(off)
    }

    fn absorb(&mut self, p: Point2<f64>, q: Point2<f64>, weight: f64, scan: usize) {
        self.add_moments(p, q, weight);
        if scan != self.last_scan {
            self.n_scans += 1;
            self.last_scan = scan;
        }
        self.refit();
        self.extend_to(p);
        self.extend_to(q);
    }

    fn extend_to(&mut self, p: Point2<f64>) {
        let (a, b) = self.extent();
        let t = self.t(p);
        if t < a {
            self.ext_a = p;
        } else if t > b {
            self.ext_b = p;
        }
    }

    fn merge(&mut self, o: &Cluster) {
        self.w += o.w;
        self.sx += o.sx;
        self.sy += o.sy;
        self.sxx += o.sxx;
        self.sxy += o.sxy;
        self.syy += o.syy;
        // Scans are counted per cluster; after a merge a scan seen by both counts twice at
        // most, which only matters for the `min_scans` filter of very short walls.
        self.n_scans += o.n_scans;
        self.last_scan = self.last_scan.max(o.last_scan);
        self.refit();
        self.extend_to(o.ext_a);
        self.extend_to(o.ext_b);
    }

    fn wall(&self) -> Wall {
        let (a, b) = self.extent();
        let pa = self.centre + self.dir * a;
        let pb = self.centre + self.dir * b;
        Wall::new(pa.x, pa.y, pb.x, pb.y)
    }
}

/// What a map build did (for the command's summary).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BuildStats {
    pub scans_used: usize,
    pub segments_extracted: usize,
    pub segments_used: usize,
    pub clusters: usize,
    /// Walls dropped by the free-space check.
    pub walls_carved: usize,
    /// Walls dropped as duplicates of a better supported wall.
    pub walls_duplicate: usize,
    /// The map's declared uncertainty ([`MapBuildConfig::uncertainty_quantile`]), metres.
    pub uncertainty_m: f64,
    pub walls_kept: usize,
}

/// Accumulates scans at known poses into walls (see the module docs).
#[derive(Debug, Clone)]
pub struct MapBuilder {
    config: MapBuildConfig,
    extractor: SegmentExtractor,
    mount: LaserMount,
    clusters: Vec<Cluster>,
    segs: Vec<FuzzySegment>,
    stats: BuildStats,
    /// Laser origins (world) and beam endpoints (world, index of their origin).
    origins: Vec<Point2<f64>>,
    beams: Vec<(u32, Point2<f64>)>,
    /// Every used segment (world endpoints, readings), for the map's residual.
    used: Vec<(Point2<f64>, Point2<f64>, f64)>,
    /// Scan endpoints on a [`POINT_RASTER_M`] raster: per cell, the last scan that hit it and
    /// how many scans did (the map's non-wall points).
    occupied: std::collections::HashMap<(i32, i32), (usize, u32)>,
}

/// The scans' endpoints on a raster, and how many scans hit each cell.
#[derive(Debug, Clone, Default)]
pub struct PointRaster {
    cells: std::collections::HashMap<(i32, i32), (usize, u32)>,
    min_scans: u32,
}

impl PointRaster {
    /// The non-wall points of the map ([`fuzzyloc_core::map::Map::points`]): cells hit by
    /// endpoints of at least `min_scans` scans (something static: furniture, a pillar; a person
    /// walking by is seen in fewer) and farther than [`POINT_WALL_M`] from every wall, in a
    /// fixed order.
    pub fn points(&self, walls: &[Wall]) -> Vec<Point2<f64>> {
        let mut cells: Vec<(i32, i32)> = self
            .cells
            .iter()
            .filter(|(_, &(_, n))| n >= self.min_scans)
            .map(|(&c, _)| c)
            .collect();
        cells.sort_unstable();
        cells
            .into_iter()
            .map(|(i, j)| Point2::new(i as f64 * POINT_RASTER_M, j as f64 * POINT_RASTER_M))
            .filter(|p| walls.iter().all(|w| w.distance_m(*p) > POINT_WALL_M))
            .collect()
    }
}

/// Raster of the map's non-wall points ([`PointRaster`]), metres.
pub const POINT_RASTER_M: f64 = 0.05;
/// Endpoints farther than this from the laser are not mapped as points (their position is
/// less sure), metres: the grid's default visibility range.
const POINT_MAX_RANGE_M: f64 = 8.0;
/// A point within this of a kept wall is that wall's, metres.
const POINT_WALL_M: f64 = 0.10;

impl MapBuilder {
    pub fn new(config: MapBuildConfig, extractor: ExtractorConfig, mount: LaserMount) -> Self {
        Self {
            config,
            extractor: SegmentExtractor::new(extractor),
            mount,
            clusters: Vec::new(),
            segs: Vec::with_capacity(64),
            stats: BuildStats::default(),
            origins: Vec::new(),
            beams: Vec::new(),
            used: Vec::new(),
            occupied: std::collections::HashMap::new(),
        }
    }

    /// Adds one scan taken with the robot at `pose` (world frame).
    pub fn add_scan(&mut self, scan: &Scan, pose: &Pose2) {
        let mut segs = std::mem::take(&mut self.segs);
        self.extractor.extract(scan, &self.mount, &mut segs);
        let scan_id = self.stats.scans_used;
        self.stats.scans_used += 1;
        self.stats.segments_extracted += segs.len();
        let laser = Point2::new(self.mount.x_m, self.mount.y_m);
        for p in self.extractor.last_points() {
            if (p - laser).norm() > POINT_MAX_RANGE_M {
                continue;
            }
            let w = pose.transform_point(*p);
            let cell = (
                (w.x / POINT_RASTER_M).round() as i32,
                (w.y / POINT_RASTER_M).round() as i32,
            );
            let e = self.occupied.entry(cell).or_insert((usize::MAX, 0));
            if e.0 != scan_id {
                *e = (scan_id, e.1 + 1);
            }
        }
        if self.config.max_pass_through < 1.0 {
            let o = pose.transform_point(Point2::new(self.mount.x_m, self.mount.y_m));
            let k = self.origins.len() as u32;
            self.origins.push(o);
            let stride = self.config.carve_beam_stride.max(1);
            let pts = self.extractor.last_points();
            self.beams.extend(
                pts.iter()
                    .step_by(stride)
                    .map(|p| (k, pose.transform_point(*p))),
            );
        }
        for s in &segs {
            if !s.is_finite() || s.rho_support_m > self.config.max_support_m {
                continue;
            }
            self.stats.segments_used += 1;
            let (p, q) = (pose.transform_point(s.start), pose.transform_point(s.end));
            self.add_segment(p, q, s.n_points as f64, scan_id);
        }
        self.segs = segs;
    }

    /// Adds one world-frame segment with `weight` readings, seen in scan number `scan`.
    pub fn add_segment(&mut self, p: Point2<f64>, q: Point2<f64>, weight: f64, scan: usize) {
        self.used.push((p, q, weight));
        let best = self
            .clusters
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.fit(p, q, &self.config).map(|off| (i, off)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((i, _)) => self.clusters[i].absorb(p, q, weight, scan),
            None => self.clusters.push(Cluster::new(p, q, weight, scan)),
        }
    }

    /// The `q` quantile (weighted by readings) of how far the used segments' midpoints lie
    /// from the final wall they run along (directions within 10°, 90 % beside it, both
    /// endpoints within 0.3 m); segments along no wall (furniture) do not count.
    fn residual_quantile(&self, walls: &[Wall], q: f64) -> f64 {
        const NEAR_M: f64 = 0.3;
        let mut res: Vec<(f64, f64)> = Vec::with_capacity(self.used.len());
        for &(p, qq, w) in &self.used {
            let seg = Wall::new(p.x, p.y, qq.x, qq.y);
            if seg.length_m() <= 0.0 {
                continue;
            }
            let mid = Point2::new(0.5 * (p.x + qq.x), 0.5 * (p.y + qq.y));
            let best = walls
                .iter()
                .filter(|wl| is_duplicate(&seg, wl, NEAR_M))
                .map(|wl| wl.line().signed_distance(mid).abs())
                .min_by(f64::total_cmp);
            if let Some(d) = best {
                res.push((d, w));
            }
        }
        weighted_quantile(&mut res, q)
    }

    /// The scans' endpoints so far, on the [`POINT_RASTER_M`] raster (taken out: call before
    /// [`MapBuilder::finish`], then [`PointRaster::points`] with its walls).
    pub fn take_points(&mut self) -> PointRaster {
        PointRaster {
            cells: std::mem::take(&mut self.occupied),
            min_scans: self.config.min_scans.max(1),
        }
    }

    /// Merges walls that became compatible, filters, and returns the walls, longest first.
    pub fn finish(mut self) -> (Vec<Wall>, BuildStats) {
        let cfg = self.config;
        // Largest first, so small fragments join the big walls.
        self.clusters.sort_by(|a, b| b.w.total_cmp(&a.w));
        loop {
            let mut merged = false;
            let mut i = 0;
            while i < self.clusters.len() {
                let mut j = i + 1;
                while j < self.clusters.len() {
                    let o = self.clusters[j];
                    if self.clusters[i].fit(o.ext_a, o.ext_b, &cfg).is_some() {
                        self.clusters[i].merge(&o);
                        self.clusters.swap_remove(j);
                        merged = true;
                    } else {
                        j += 1;
                    }
                }
                i += 1;
            }
            if !merged {
                break;
            }
        }
        self.stats.clusters = self.clusters.len();
        let mut kept: Vec<&Cluster> = self
            .clusters
            .iter()
            .filter(|c| c.length_m() >= cfg.min_length_m && c.n_scans >= cfg.min_scans)
            .collect();
        // Phantom lines first, so that a duplicate is only dropped beside a wall that stays.
        if cfg.max_pass_through < 1.0 && !self.beams.is_empty() {
            let before = kept.len();
            kept.retain(|c| {
                let (hits, crossings) = beam_interactions(&c.wall(), &self.origins, &self.beams);
                crossings as f64 <= cfg.max_pass_through * (hits + crossings) as f64
            });
            self.stats.walls_carved = before - kept.len();
        }
        if cfg.max_duplicate_offset_m > 0.0 {
            // The best supported first: of two copies of one surface, the one fitted to more
            // readings stays (not the longer one: a copy from a pass with pose error may be a
            // few centimetres longer and 8 cm off).
            kept.sort_by(|a, b| b.w.total_cmp(&a.w));
            let mut out: Vec<&Cluster> = Vec::with_capacity(kept.len());
            for c in kept {
                let w = c.wall();
                if out
                    .iter()
                    .any(|o| is_duplicate(&w, &o.wall(), cfg.max_duplicate_offset_m))
                {
                    self.stats.walls_duplicate += 1;
                } else {
                    out.push(c);
                }
            }
            kept = out;
        }
        kept.sort_by(|a, b| b.length_m().total_cmp(&a.length_m()));
        let walls: Vec<Wall> = kept.iter().map(|c| c.wall()).collect();
        self.stats.walls_kept = walls.len();
        self.stats.uncertainty_m = self.residual_quantile(&walls, cfg.uncertainty_quantile);
        (walls, self.stats)
    }
}

/// The `q` quantile of `(value, weight)` pairs, weighted (0 for none).
fn weighted_quantile(v: &mut [(f64, f64)], q: f64) -> f64 {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = v.iter().map(|p| p.1).sum();
    let mut acc = 0.0;
    for &(x, w) in v.iter() {
        acc += w;
        if acc >= q * total {
            return x;
        }
    }
    v.last().map_or(0.0, |p| p.0)
}

/// Fraction of a wall's length that must lie beside another for it to be that one's copy.
const DUPLICATE_BESIDE: f64 = 0.9;

/// Whether `short` runs along `long` (see [`MapBuildConfig::max_duplicate_offset_m`]);
/// `short` is the less supported one, not necessarily the shorter.
fn is_duplicate(short: &Wall, long: &Wall, max_offset_m: f64) -> bool {
    if !short.lies_along(long, max_offset_m) {
        return false;
    }
    let (ls, ll) = (short.length_m(), long.length_m());
    let u = (long.b - long.a) / ll;
    let (ta, tb) = ((short.a - long.a).dot(&u), (short.b - long.a).dot(&u));
    let beside = (ta.max(tb).min(ll) - ta.min(tb).max(0.0)).max(0.0);
    beside >= DUPLICATE_BESIDE * ls
}

/// Beams ending on wall `w` (within 0.1 m of its line, inside its extent) and beams passing
/// through it (crossing it at least 0.15 m before their end, away from its last 0.1 m).
fn beam_interactions(
    w: &Wall,
    origins: &[Point2<f64>],
    beams: &[(u32, Point2<f64>)],
) -> (usize, usize) {
    const HIT_M: f64 = 0.1;
    const SHORT_M: f64 = 0.15;
    const END_M: f64 = 0.1;
    let len = w.length_m();
    if len <= 2.0 * END_M {
        return (0, 0);
    }
    let u = (w.b - w.a) / len;
    let n = Vector2::new(-u.y, u.x);
    let (lo_x, hi_x) = (w.a.x.min(w.b.x) - HIT_M, w.a.x.max(w.b.x) + HIT_M);
    let (lo_y, hi_y) = (w.a.y.min(w.b.y) - HIT_M, w.a.y.max(w.b.y) + HIT_M);
    let (mut hits, mut crossings) = (0, 0);
    for &(k, e) in beams {
        let o = origins[k as usize];
        // Quick reject: the beam's box misses the wall's box.
        if o.x.max(e.x) < lo_x || o.x.min(e.x) > hi_x || o.y.max(e.y) < lo_y || o.y.min(e.y) > hi_y
        {
            continue;
        }
        let de = (e - w.a).dot(&n);
        let te = (e - w.a).dot(&u);
        if de.abs() < HIT_M && te >= 0.0 && te <= len {
            hits += 1;
            continue;
        }
        let d0 = (o - w.a).dot(&n);
        if d0.signum() == de.signum() {
            continue;
        }
        // Where the beam crosses the wall's line: along the wall and along the beam.
        let f = d0 / (d0 - de);
        let t = (o + (e - o) * f - w.a).dot(&u);
        let beam_len = (e - o).norm();
        if t > END_M && t < len - END_M && (1.0 - f) * beam_len > SHORT_M {
            crossings += 1;
        }
    }
    (hits, crossings)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::builtin;

    /// A 361-beam scan of `world` (walls and clutter) from a laser at `pose`.
    fn scan_of(world: &fuzzyloc_core::map::Map, pose: &Pose2) -> Scan {
        let inc = 0.5f64.to_radians();
        let start = -std::f64::consts::FRAC_PI_2;
        let ranges: Vec<f32> = (0..361)
            .map(|i| {
                let a = pose.heading_rad + start + i as f64 * inc;
                world
                    .cast_ray(Point2::new(pose.x_m, pose.y_m), a, 30.0, true)
                    .map_or(0.0, |r| r as f32)
            })
            .collect();
        let valid = ranges.iter().map(|&r| r > 0.0).collect();
        Scan {
            stamp_ns: 0,
            start_angle_rad: start,
            increment_rad: inc,
            max_range_m: 30.0,
            ranges_m: ranges,
            valid,
        }
    }

    /// The map's points are the furniture the scans saw: each lies on a piece of the world's
    /// clutter, none on a wall, and a person seen in one scan leaves none.
    #[test]
    fn the_maps_points_are_the_furniture_seen_by_several_scans() {
        let office = builtin("office").unwrap();
        assert!(!office.clutter.is_empty());
        let mut with_person = office.clone();
        // In front of scan 5 (at (4.5, 4.85), facing −x), in the corridor.
        let person = Point2::new(3.4, 4.85);
        with_person
            .clutter
            .push(fuzzyloc_core::map::Clutter::Circle {
                centre: person,
                radius_m: 0.2,
            });
        let mut b = MapBuilder::new(
            MapBuildConfig::default(),
            ExtractorConfig::default(),
            Pose2::IDENTITY,
        );
        for k in 0..16 {
            let pose = Pose2::new(
                2.0 + 0.5 * k as f64,
                4.85,
                if k % 2 == 0 { 0.0 } else { 3.1 },
            );
            let world = if k == 5 { &with_person } else { &office };
            b.add_scan(&scan_of(world, &pose), &pose);
        }
        let raster = b.take_points();
        // The person was seen, by that scan alone.
        let near_person: Vec<u32> = raster
            .cells
            .iter()
            .filter(|(&(i, j), _)| {
                (Point2::new(i as f64, j as f64) * POINT_RASTER_M - person).norm() < 0.3
            })
            .map(|(_, &(_, n))| n)
            .collect();
        assert!(!near_person.is_empty(), "the person was not in view");
        assert!(near_person.iter().all(|&n| n == 1), "{near_person:?}");
        let (walls, _) = b.finish();
        let points = raster.points(&walls);
        assert!(points.len() > 20, "{} points", points.len());
        let to_clutter = |p: &Point2<f64>| {
            office
                .clutter
                .iter()
                .map(|c| match *c {
                    fuzzyloc_core::map::Clutter::Circle { centre, radius_m } => {
                        ((p - centre).norm() - radius_m).abs()
                    }
                    _ => c
                        .edges()
                        .iter()
                        .map(|e| e.distance_m(*p))
                        .fold(f64::INFINITY, f64::min),
                })
                .fold(f64::INFINITY, f64::min)
        };
        let to_world_wall = |p: &Point2<f64>| {
            office
                .walls
                .iter()
                .map(|w| w.distance_m(*p))
                .fold(f64::INFINITY, f64::min)
        };
        let mut on_furniture = 0;
        for p in &points {
            // On the 5 cm raster: at most half a diagonal from the surface hit, which is
            // furniture or a wall the built map does not have.
            let d = to_clutter(p);
            assert!(d.min(to_world_wall(p)) <= 0.04, "{p:?} is on nothing");
            on_furniture += usize::from(d <= 0.04);
            assert!(walls.iter().all(|w| w.distance_m(*p) > POINT_WALL_M));
            assert!((p - person).norm() > 0.3, "{p:?}: the person was mapped");
        }
        assert!(
            on_furniture >= 10,
            "{on_furniture} of {} on furniture",
            points.len()
        );
        // Sorted, one per raster cell: the same logs build the same map.
        let mut sorted = points.clone();
        sorted.dedup();
        assert_eq!(sorted, points);
    }

    #[test]
    fn fragments_of_one_wall_fuse_into_one() {
        let mut b = MapBuilder::new(
            MapBuildConfig::default(),
            ExtractorConfig::default(),
            Pose2::IDENTITY,
        );
        // Three overlapping pieces of y = 2 (x from 0 to 5), slightly noisy, in three scans.
        b.add_segment(Point2::new(0.0, 2.01), Point2::new(2.0, 1.99), 40.0, 0);
        b.add_segment(Point2::new(1.8, 2.0), Point2::new(3.5, 2.01), 30.0, 1);
        b.add_segment(Point2::new(3.6, 1.995), Point2::new(5.0, 2.0), 20.0, 2);
        // A parallel wall 0.5 m away is another wall, seen once: dropped by min_scans.
        b.add_segment(Point2::new(0.0, 2.5), Point2::new(4.0, 2.5), 50.0, 2);
        let (walls, stats) = b.finish();
        assert_eq!(stats.clusters, 2);
        assert_eq!(walls.len(), 1, "{walls:?}");
        let w = walls[0];
        let (x0, x1) = (w.a.x.min(w.b.x), w.a.x.max(w.b.x));
        assert!(x0.abs() < 0.01 && (x1 - 5.0).abs() < 0.01, "{w:?}");
        assert!(
            (w.a.y - 2.0).abs() < 0.01 && (w.b.y - 2.0).abs() < 0.01,
            "{w:?}"
        );
    }

    #[test]
    fn of_a_surface_fitted_twice_the_better_supported_copy_stays_and_sets_the_uncertainty() {
        let build = |dup_m: f64| {
            let mut b = MapBuilder::new(
                MapBuildConfig {
                    max_duplicate_offset_m: dup_m,
                    max_pass_through: 1.0,
                    ..Default::default()
                },
                ExtractorConfig::default(),
                Pose2::IDENTITY,
            );
            for scan in 0..3 {
                // y = 2, well seen; a copy 9 cm off (a pass with pose error), longer but
                // fitted to fewer readings; a perpendicular wall that is no copy.
                b.add_segment(Point2::new(0.0, 2.0), Point2::new(5.0, 2.0), 100.0, scan);
                b.add_segment(Point2::new(0.5, 2.09), Point2::new(5.3, 2.09), 20.0, scan);
                b.add_segment(Point2::new(0.0, 0.0), Point2::new(0.0, 1.9), 30.0, scan);
            }
            b.finish()
        };
        let (walls, stats) = build(0.2);
        assert_eq!((walls.len(), stats.walls_duplicate), (2, 1), "{walls:?}");
        let kept = walls.iter().find(|w| w.a.y > 1.0 && w.b.y > 1.0).unwrap();
        assert!((kept.a.y - 2.0).abs() < 1e-6 && (kept.b.y - 2.0).abs() < 1e-6);
        // 90 % of the readings (by weight: 300 + 90 on their walls, 60 at 9 cm) → 0.09 m.
        assert!(
            (stats.uncertainty_m - 0.09).abs() < 1e-6,
            "{}",
            stats.uncertainty_m
        );
        let (walls, stats) = build(0.0);
        assert_eq!((walls.len(), stats.walls_duplicate), (3, 0));
        assert!(
            stats.uncertainty_m < 1e-6,
            "each copy explains its own readings"
        );
    }

    #[test]
    fn a_wall_only_partly_beside_a_better_one_is_kept() {
        // A well seen 2.4 m piece and a lighter 4.6 m wall along the same line, 10 cm off at
        // its far end: half of the long wall has no other wall beside it, so it stays.
        let long = Wall::new(-2.0, 0.0, 2.6, -0.1);
        let short = Wall::new(-2.0, 0.0, 0.4, -0.05);
        assert!(!is_duplicate(&long, &short, 0.2));
        // Contained copies are duplicates whichever is longer.
        assert!(is_duplicate(
            &Wall::new(-1.8, 0.05, 0.3, -0.02),
            &short,
            0.2
        ));
        assert!(
            !is_duplicate(&Wall::new(-1.8, 0.3, 0.3, 0.3), &short, 0.2),
            "0.3 m off"
        );
    }

    #[test]
    fn beams_through_a_wall_count_as_crossings() {
        let w = Wall::new(0.0, 2.0, 4.0, 2.0);
        let origins = [Point2::new(2.0, 0.0)];
        let mut beams = Vec::new();
        for i in 0..10 {
            let x = 0.5 + 0.3 * i as f64;
            beams.push((0, Point2::new(x, 2.03))); // ends on the wall
            beams.push((0, Point2::new(x, 5.0))); // passes through it
            beams.push((0, Point2::new(x, 2.1))); // ends 0.1 m behind: neither (too close)
            beams.push((0, Point2::new(x, 1.0))); // ends before it
        }
        beams.push((0, Point2::new(-3.0, 5.0))); // crosses the line outside the wall
        assert_eq!(beam_interactions(&w, &origins, &beams), (10, 10));
    }

    /// A builder fed six noise-free 361-beam scans of the simulated office, taken along the
    /// corridor at height `y_m` every `step_m` from x = 2 m, facing east.
    fn office_corridor_builder(y_m: f64, step_m: f64) -> MapBuilder {
        let office = builtin("office").expect("office");
        let inc = 0.5f64.to_radians();
        let mut b = MapBuilder::new(
            MapBuildConfig::default(),
            ExtractorConfig::default(),
            Pose2::IDENTITY,
        );
        for k in 0..6 {
            let pose = Pose2::new(2.0 + step_m * k as f64, y_m, 0.0);
            let ranges: Vec<f32> = (0..361)
                .map(|i| {
                    let a = pose.heading_rad - std::f64::consts::FRAC_PI_2 + i as f64 * inc;
                    office
                        .cast_ray(Point2::new(pose.x_m, pose.y_m), a, 30.0, false)
                        .map_or(81.0, |r| r as f32)
                })
                .collect();
            b.add_scan(
                &Scan::from_ranges(0, -std::f64::consts::FRAC_PI_2, inc, 80.0, ranges),
                &pose,
            );
        }
        b
    }

    #[test]
    fn a_phantom_wall_across_free_space_is_carved() {
        let mut b = office_corridor_builder(4.85, 1.5);
        // A line the robot drove through, "seen" in four scans: beams cross it everywhere.
        for k in 0..4 {
            b.add_segment(Point2::new(3.0, 4.0), Point2::new(3.0, 5.7), 30.0, 100 + k);
        }
        let (walls, stats) = b.finish();
        assert!(stats.walls_carved >= 1, "{stats:?}");
        let phantom = walls
            .iter()
            .any(|w| (w.a.x - 3.0).abs() < 0.05 && (w.b.x - 3.0).abs() < 0.05);
        assert!(!phantom, "the phantom survived: {walls:?}");
        assert!(walls.len() >= 2, "the corridor walls must stay: {walls:?}");
    }

    #[test]
    fn a_copy_of_a_phantom_wall_is_not_dropped_with_it() {
        // The corridor's south wall (y = 3.6) seen from the corridor, and a heavier phantom
        // 12 cm in front of it that every beam to the wall passes through: the phantom is
        // carved, and the real wall must not have been dropped as its duplicate first.
        let mut b = office_corridor_builder(4.4, 1.0);
        for k in 0..4 {
            b.add_segment(Point2::new(1.0, 3.72), Point2::new(8.0, 3.72), 1e5, 100 + k);
        }
        let (walls, stats) = b.finish();
        assert!(stats.walls_carved >= 1, "{stats:?}");
        let at = |y: f64| {
            walls
                .iter()
                .any(|w| (w.a.y - y).abs() < 0.03 && (w.b.y - y).abs() < 0.03 && w.length_m() > 3.0)
        };
        assert!(!at(3.72), "the phantom survived: {walls:?}");
        assert!(
            at(3.6),
            "the real wall was lost with the phantom: {walls:?} {stats:?}"
        );
    }

    #[test]
    fn perpendicular_and_distant_segments_stay_apart() {
        let cfg = MapBuildConfig {
            min_scans: 1,
            ..Default::default()
        };
        let mut b = MapBuilder::new(cfg, ExtractorConfig::default(), Pose2::IDENTITY);
        b.add_segment(Point2::new(0.0, 0.0), Point2::new(3.0, 0.0), 10.0, 0);
        b.add_segment(Point2::new(3.0, 0.0), Point2::new(3.0, 3.0), 10.0, 0); // corner
        b.add_segment(Point2::new(3.5, 0.0), Point2::new(6.0, 0.0), 10.0, 1); // 0.5 m door gap
        let (walls, _) = b.finish();
        assert_eq!(walls.len(), 3, "{walls:?}");
    }

    /// Scans ray-cast in the built-in office along a path: the built map must lie on the real
    /// walls, and the long real walls must be covered.
    #[test]
    fn office_scans_rebuild_the_office_walls() {
        let office = builtin("office").expect("built-in office map");
        let n = 361;
        let inc = 0.5f64.to_radians();
        let path = [
            (2.0, 2.0),
            (4.0, 2.2),
            (6.0, 4.5),
            (8.5, 4.5),
            (10.5, 2.5),
            (10.5, 6.5),
            (3.0, 6.5),
        ];
        let mut b = MapBuilder::new(
            MapBuildConfig::default(),
            ExtractorConfig::default(),
            Pose2::IDENTITY,
        );
        for (k, w) in path.windows(2).enumerate() {
            for s in 0..8 {
                let f = s as f64 / 8.0;
                let (x, y) = (
                    w[0].0 + f * (w[1].0 - w[0].0),
                    w[0].1 + f * (w[1].1 - w[0].1),
                );
                let pose = Pose2::new(x, y, 0.3 * k as f64 + 0.1 * s as f64);
                let origin = Point2::new(x, y);
                let ranges: Vec<f32> = (0..n)
                    .map(|i| {
                        let a = pose.heading_rad - std::f64::consts::FRAC_PI_2 + i as f64 * inc;
                        office
                            .cast_ray(origin, a, 30.0, false)
                            .map_or(81.0, |r| r as f32)
                    })
                    .collect();
                let scan = Scan::from_ranges(0, -std::f64::consts::FRAC_PI_2, inc, 80.0, ranges);
                b.add_scan(&scan, &pose);
            }
        }
        let (walls, stats) = b.finish();
        assert!(stats.segments_used > 100, "{stats:?}");
        assert!(walls.len() >= 8, "{} walls: {walls:?}", walls.len());
        for w in &walls {
            for p in [
                w.a,
                w.b,
                Point2::new(0.5 * (w.a.x + w.b.x), 0.5 * (w.a.y + w.b.y)),
            ] {
                let d = office
                    .walls
                    .iter()
                    .map(|ow| ow.distance_m(p))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    d < 0.05,
                    "built wall {w:?} is {d:.3} m off the office walls"
                );
            }
        }
        let built_len: f64 = walls.iter().map(|w| w.length_m()).sum();
        assert!(built_len > 30.0, "only {built_len:.1} m of walls rebuilt");
    }
}
