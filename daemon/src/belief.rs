//! Belief snapshots: the possibility grid copied into the `[f32]` layer layout documented on
//! `fuzzyloc_shm::BeliefHeader` (separate layers: heights, centres, cores, supports, biases).

use fuzzyloc_core::Localizer;
use fuzzyloc_shm::{BeliefHeader, BELIEF_LAYERS};

/// The grid's geometry as the snapshot header needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridShape {
    pub width: u32,
    pub height: u32,
    pub cell_size_m: f64,
    pub origin_x_m: f64,
    pub origin_y_m: f64,
}

impl GridShape {
    pub fn n_cells(&self) -> usize {
        self.width as usize * self.height as usize
    }
    pub fn n_floats(&self) -> usize {
        self.n_cells() * BELIEF_LAYERS as usize
    }
    pub fn header(&self) -> BeliefHeader {
        BeliefHeader {
            width: self.width,
            height: self.height,
            n_layers: BELIEF_LAYERS,
            cell_size_m: self.cell_size_m,
            origin_x_m: self.origin_x_m,
            origin_y_m: self.origin_y_m,
            ..Default::default()
        }
    }
}

/// The grid shape of the localizer (fixed for its life: the grid is built from the map).
pub fn grid_shape(loc: &Localizer) -> Option<GridShape> {
    let g = loc.grid();
    Some(GridShape {
        width: u32::try_from(g.width()).ok()?,
        height: u32::try_from(g.height()).ok()?,
        cell_size_m: g.cell_size_m(),
        origin_x_m: g.origin_x_m(),
        origin_y_m: g.origin_y_m(),
    })
}

/// Copies the grid layers into `out` (`out.len() == shape.n_floats()`), in the
/// `BELIEF_LAYER_*` order.
pub fn fill(loc: &Localizer, shape: &GridShape, out: &mut [f32]) {
    let g = loc.grid();
    let n = shape.n_cells();
    let layers: [&[f32]; BELIEF_LAYERS as usize] = [
        g.heights(),
        g.centres_rad(),
        g.cores_rad(),
        g.supports_rad(),
        g.biases(),
    ];
    for (dst, src) in out.chunks_exact_mut(n).zip(layers) {
        dst.copy_from_slice(&src[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloc_core::map::builtin;
    use fuzzyloc_core::{LocalizerConfig, Pose2};
    use fuzzyloc_shm::{BELIEF_LAYER_BIAS, BELIEF_LAYER_HEIGHT};

    #[test]
    fn snapshot_layers_equal_the_grid() {
        let loc = Localizer::new(
            builtin("office").unwrap(),
            LocalizerConfig::new(Pose2::IDENTITY),
        )
        .unwrap();
        let shape = grid_shape(&loc).unwrap();
        assert!(shape.width > 100 && shape.height > 80, "{shape:?}");
        let mut out = vec![f32::NAN; shape.n_floats()];
        fill(&loc, &shape, &mut out);
        let h = shape.header();
        assert_eq!(
            h.layer(&out, BELIEF_LAYER_HEIGHT).unwrap(),
            loc.grid().heights()
        );
        assert_eq!(
            h.layer(&out, BELIEF_LAYER_BIAS).unwrap(),
            loc.grid().biases()
        );
        assert!(out.iter().all(|v| v.is_finite()));
    }
}
