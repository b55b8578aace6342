//! The synthetic floor of the grid benchmark and the parts test (benches/grid.rs includes
//! this file).

use fuzzyloc_core::map::{Map, Wall};

/// A square floor of `n × n` rooms of 10 m, each wall piece with a 1 m door at a varying place
/// (the grid benchmark's floor).
pub fn floor(n: usize) -> Map {
    let side = 10.0 * n as f64;
    let mut walls = vec![
        Wall::new(0.0, 0.0, side, 0.0),
        Wall::new(side, 0.0, side, side),
        Wall::new(side, side, 0.0, side),
        Wall::new(0.0, side, 0.0, 0.0),
    ];
    for k in 1..n {
        let c = k as f64 * 10.0;
        for s in 0..n {
            let a = s as f64 * 10.0;
            let d = 2.0 + ((k * 7 + s * 3) % 6) as f64;
            walls.push(Wall::new(c, a, c, a + d));
            walls.push(Wall::new(c, a + d + 1.0, c, a + 10.0));
            walls.push(Wall::new(a, c, a + d, c));
            walls.push(Wall::new(a + d + 1.0, c, a + 10.0, c));
        }
    }
    Map::new(format!("floor{side}"), walls)
}
