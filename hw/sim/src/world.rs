//! The simulated world: the localization map's walls and clutter plus objects the map does not
//! know (extra clutter, people walking along paths). Pure geometry, a function of time only.

use fuzzyloc_core::geometry::{Point2, Vector2};
use fuzzyloc_core::map::{ray_circle, Clutter, Map};
use serde::{Deserialize, Serialize};

/// A round object moving along a polyline at constant speed (a person, a trolley).
///
/// With `looped` the path is closed (last point back to the first); otherwise the object walks
/// the polyline forth and back ("ping-pong"). Its position is a pure function of time, so two
/// runs with the same scenario see the same people at the same places.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingCircle {
    /// Radius of the object, metres.
    pub radius_m: f64,
    /// Walking speed, m/s (0 = standing still at the first point).
    pub speed_m_s: f64,
    /// At least one point `[x_m, y_m]`, world frame.
    pub path: Vec<[f64; 2]>,
    /// Closed loop (true) or forth and back (false, the default).
    #[serde(default)]
    pub looped: bool,
    /// Seconds of walking already done at t = 0 (spreads several people along one path).
    #[serde(default)]
    pub phase_s: f64,
}

impl MovingCircle {
    fn legs(&self) -> Vec<(Point2<f64>, Point2<f64>)> {
        let pts: Vec<Point2<f64>> = self.path.iter().map(|p| Point2::new(p[0], p[1])).collect();
        let mut legs: Vec<_> = pts.windows(2).map(|w| (w[0], w[1])).collect();
        if self.looped && pts.len() > 2 {
            legs.push((pts[pts.len() - 1], pts[0]));
        }
        if !self.looped {
            let back: Vec<_> = legs.iter().rev().map(|&(a, b)| (b, a)).collect();
            legs.extend(back);
        }
        legs
    }

    /// Centre of the object at time `t_s` (seconds since the start of the run).
    pub fn position_at(&self, t_s: f64) -> Point2<f64> {
        let first = self
            .path
            .first()
            .map(|p| Point2::new(p[0], p[1]))
            .unwrap_or_else(Point2::origin);
        let legs = self.legs();
        let total: f64 = legs.iter().map(|(a, b)| (b - a).norm()).sum();
        if total < 1e-9 || self.speed_m_s <= 0.0 {
            return first;
        }
        let mut s = ((t_s + self.phase_s) * self.speed_m_s).rem_euclid(total);
        for (a, b) in legs {
            let len = (b - a).norm();
            if s <= len {
                return if len < 1e-12 {
                    a
                } else {
                    a + (b - a) * (s / len)
                };
            }
            s -= len;
        }
        first
    }
}

/// Everything the laser can see: walls, static clutter, moving objects.
#[derive(Debug, Clone, Default)]
pub struct World {
    /// Walls and static clutter (the map's own clutter plus the scenario's extra clutter).
    pub map: Map,
    pub movers: Vec<MovingCircle>,
}

impl World {
    pub fn new(map: Map) -> Self {
        Self {
            map,
            movers: Vec::new(),
        }
    }

    /// Adds a static object that only the world has.
    pub fn with_clutter(mut self, c: Clutter) -> Self {
        self.map.clutter.push(c);
        self
    }

    pub fn with_mover(mut self, m: MovingCircle) -> Self {
        self.movers.push(m);
        self
    }

    /// Range from `origin` along world angle `angle_rad` to the first wall, clutter or moving
    /// object (at time `t_s`) closer than `max_range_m`; `None` when nothing is hit.
    pub fn cast_ray(
        &self,
        origin: Point2<f64>,
        angle_rad: f64,
        max_range_m: f64,
        t_s: f64,
    ) -> Option<f64> {
        let mut best = self
            .map
            .cast_ray(origin, angle_rad, max_range_m, true)
            .unwrap_or(f64::INFINITY);
        if !self.movers.is_empty() {
            let dir = Vector2::new(angle_rad.cos(), angle_rad.sin());
            for m in &self.movers {
                if let Some(t) = ray_circle(origin, dir, m.position_at(t_s), m.radius_m) {
                    best = best.min(t);
                }
            }
        }
        (best < max_range_m).then_some(best)
    }

    /// Whether the point lies inside any static clutter or moving object (used to refuse
    /// kidnap targets and waypoints inside furniture).
    pub fn occupied(&self, p: Point2<f64>, t_s: f64) -> bool {
        let in_clutter = self.map.clutter.iter().any(|c| match *c {
            Clutter::Circle { centre, radius_m } => (p - centre).norm() < radius_m,
            Clutter::Box {
                centre,
                width_m,
                height_m,
                angle_rad,
            } => {
                let d = p - centre;
                let (s, c) = angle_rad.sin_cos();
                let (u, v) = (c * d.x + s * d.y, -s * d.x + c * d.y);
                u.abs() < width_m / 2.0 && v.abs() < height_m / 2.0
            }
        });
        in_clutter
            || self
                .movers
                .iter()
                .any(|m| (p - m.position_at(t_s)).norm() < m.radius_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::Wall;

    fn room() -> Map {
        Map::new(
            "room",
            vec![
                Wall::new(0.0, 0.0, 10.0, 0.0),
                Wall::new(10.0, 0.0, 10.0, 4.0),
                Wall::new(10.0, 4.0, 0.0, 4.0),
                Wall::new(0.0, 4.0, 0.0, 0.0),
            ],
        )
    }

    #[test]
    fn mover_ping_pongs_along_its_path() {
        let m = MovingCircle {
            radius_m: 0.3,
            speed_m_s: 1.0,
            path: vec![[1.0, 2.0], [5.0, 2.0]],
            looped: false,
            phase_s: 0.0,
        };
        assert!((m.position_at(0.0) - Point2::new(1.0, 2.0)).norm() < 1e-12);
        assert!((m.position_at(2.0) - Point2::new(3.0, 2.0)).norm() < 1e-12);
        assert!(
            (m.position_at(6.0) - Point2::new(3.0, 2.0)).norm() < 1e-12,
            "on the way back"
        );
        assert!((m.position_at(8.0) - Point2::new(1.0, 2.0)).norm() < 1e-12);
    }

    #[test]
    fn rays_hit_walls_and_movers_at_the_right_time() {
        let m = MovingCircle {
            radius_m: 0.5,
            speed_m_s: 1.0,
            path: vec![[5.0, 2.0], [5.0, 10.0]],
            looped: false,
            phase_s: 0.0,
        };
        let w = World::new(room()).with_mover(m);
        let o = Point2::new(1.0, 2.0);
        let r0 = w.cast_ray(o, 0.0, 20.0, 0.0).unwrap();
        assert!((r0 - 3.5).abs() < 1e-9, "person in front at t=0: {r0}");
        // At t = 4 s the person is 4 m up the path, out of the room: the wall is hit.
        let r1 = w.cast_ray(o, 0.0, 20.0, 4.0).unwrap();
        assert!((r1 - 9.0).abs() < 1e-9, "{r1}");
        assert_eq!(w.cast_ray(o, 0.0, 5.0, 4.0), None, "beyond max range");
        assert!(w.occupied(Point2::new(5.2, 2.0), 0.0));
        assert!(!w.occupied(Point2::new(5.2, 2.0), 4.0));
    }
}
