//! Grid benchmarks: one cycle = predict + 5 wall-segment observations + estimate.
//! Run: `cargo bench -p fuzzyloc-core --bench grid` (single core). Each case is measured twice:
//! * `full`: every operation over the whole grid (window disabled), i.e. the cost during
//!   global localization;
//! * `tracking`: after convergence, with the active window (the default configuration);
//! * `global`: the second cycle from total ignorance (every cell still a candidate, many
//!   modes), restored from a snapshot before each iteration (the copy is not timed).
//!
//! The segments come from a ray-cast scan (σ = 0, no clutter) through the real extractor.

use std::f64::consts::PI;
use std::time::Duration;

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::grid::{GridBuild, GridConfig, PossibilityGrid};
use fuzzyloc_core::localizer::Estimate;
use fuzzyloc_core::map::{self, Map};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::scan::Scan;
use fuzzyloc_core::segment::{ExtractorConfig, FuzzySegment, SegmentExtractor};

const N_BEAMS: usize = 361;
const MAX_RANGE_M: f64 = 8.0;

/// The five longest segments of a clean scan from `pose` (robot frame, laser at the centre).
fn segments(map: &Map, pose: &Pose2) -> Vec<FuzzySegment> {
    let inc = PI / (N_BEAMS - 1) as f64;
    let origin = Point2::new(pose.x_m, pose.y_m);
    let ranges = (0..N_BEAMS)
        .map(|i| {
            let a = pose.heading_rad - PI / 2.0 + i as f64 * inc;
            map.cast_ray(origin, a, MAX_RANGE_M, false)
                .map_or(f32::INFINITY, |r| r as f32)
        })
        .collect();
    let scan = Scan::from_ranges(0, -PI / 2.0, inc, MAX_RANGE_M, ranges);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut out = Vec::new();
    ex.extract(&scan, &Pose2::IDENTITY, &mut out);
    out.sort_by(|a, b| b.length_m().total_cmp(&a.length_m()));
    out.truncate(5);
    assert!(out.len() >= 3, "the bench pose must see walls");
    out
}

#[path = "../tests/floor/mod.rs"]
mod floor;
use floor::floor;

struct Case {
    grid: PossibilityGrid,
    segs: Vec<FuzzySegment>,
    est: Estimate,
    k: u64,
}

impl Case {
    fn new(map: &Map, pose: Pose2, cfg: GridConfig, converge: bool) -> Case {
        let segs = segments(map, &pose);
        let mut grid = PossibilityGrid::new(map, &cfg).unwrap();
        if converge {
            grid.set_pose(pose.x_m, pose.y_m, pose.heading_rad, 0.3, 0.1);
        }
        let mut c = Case {
            grid,
            segs,
            est: Estimate::default(),
            k: 0,
        };
        for _ in 0..if converge { 20 } else { 1 } {
            c.cycle();
        }
        c
    }
    /// One cycle: predict (±2 cm forward and ±0.5°, alternating, so the belief stays at
    /// the pose the segments were taken from), five observations, the estimate.
    fn cycle(&mut self) {
        let sign = if self.k.is_multiple_of(2) { 1.0 } else { -1.0 };
        self.k += 1;
        self.grid.begin_scan();
        self.grid.predict(&Displacement {
            dx_m: 0.02 * sign,
            dy_m: 0.0,
            dtheta_rad: 0.0087 * sign,
        });
        for s in &self.segs {
            black_box(self.grid.observe(s));
        }
        self.grid.estimate(&mut self.est);
    }
}

/// The physical limit of a pass: one streaming read and write of the belief's seven cell
/// arrays (what any predict or update must at least touch), for `n` cells.
fn stream(g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>, n: usize) {
    let src: Vec<Vec<f32>> = (0..7).map(|k| vec![k as f32; n]).collect();
    let mut dst: Vec<Vec<f32>> = (0..7).map(|_| vec![0.0; n]).collect();
    g.bench_function("stream", |b| {
        b.iter(|| {
            for (d, s) in dst.iter_mut().zip(&src) {
                d.copy_from_slice(s);
            }
            black_box(&dst);
        })
    });
}

/// Writes the case's size beside criterion's results (`<target>/criterion/<group>/case.json`),
/// for the cost-against-area figure (`cargo run -p fuzzyloc-cli --example grid_cost`).
fn write_case(group: &str, grid: &PossibilityGrid) {
    // Where criterion writes: `CRITERION_HOME`, else `<target>/criterion`.
    let root = match std::env::var_os("CRITERION_HOME") {
        Some(home) => std::path::PathBuf::from(home),
        None => std::env::var_os("CARGO_TARGET_DIR")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../target"))
            .join("criterion"),
    };
    let dir = root.join(group);
    let json = format!(
        "{{\"cells\": {}, \"width\": {}, \"height\": {}, \"wall_records\": {}, \"wall_table_bytes\": {}}}\n",
        grid.width() * grid.height(),
        grid.width(),
        grid.height(),
        grid.wall_table().len(),
        grid.wall_table().bytes()
    );
    if let Err(e) =
        std::fs::create_dir_all(&dir).and_then(|_| std::fs::write(dir.join("case.json"), json))
    {
        eprintln!("{group}: case size not written to {}: {e}", dir.display());
    }
}

fn bench(c: &mut Criterion, name: &str, map: &Map, pose: Pose2, cell_m: f64) {
    for threads in [1, 2] {
        bench_threads(c, name, map, pose, cell_m, threads);
    }
}

fn bench_threads(
    c: &mut Criterion,
    name: &str,
    map: &Map,
    pose: Pose2,
    cell_m: f64,
    threads: usize,
) {
    let mut g = c.benchmark_group(format!("{name}/t{threads}"));
    g.sample_size(if cell_m < 0.1 || map.bounds().width_m() > 50.0 {
        10
    } else {
        30
    });
    g.measurement_time(Duration::from_secs(4));
    let base = GridConfig {
        threads,
        build: GridBuild {
            cell_size_m: cell_m,
            max_cells: 8_000_000,
            ..GridConfig::default().build.clone()
        },
        ..GridConfig::default()
    };
    let full_cfg = GridConfig {
        window: fuzzyloc_core::grid::WindowConfig {
            enabled: false,
            ..base.window
        },
        ..base.clone()
    };
    let mut full = Case::new(map, pose, full_cfg, false);
    eprintln!(
        "{name}: {}×{} cells, {} cell–wall records ({:.1} MB)",
        full.grid.width(),
        full.grid.height(),
        full.grid.wall_table().len(),
        full.grid.wall_table().bytes() as f64 / 1e6
    );
    write_case(&format!("{name}_t{threads}"), &full.grid);
    g.bench_function("full", |b| b.iter(|| full.cycle()));
    if threads == 1 {
        stream(&mut g, full.grid.width() * full.grid.height());
    }
    drop(full);
    let mut snap = Case::new(map, pose, base.clone(), false);
    eprintln!(
        "{name}: after one cycle from ignorance: {} modes",
        snap.est.hypotheses.len()
    );
    snap.k = 1;
    g.bench_function("global", |b| {
        b.iter_batched(
            || Case {
                grid: snap.grid.clone(),
                segs: snap.segs.clone(),
                est: snap.est.clone(),
                k: 1,
            },
            |mut c| {
                c.cycle();
                c
            },
            BatchSize::LargeInput,
        )
    });
    drop(snap);
    let mut tracking = Case::new(map, pose, base, true);
    eprintln!(
        "{name}: tracking window {} cells, localized {}, error {:.3} m",
        tracking.grid.window().n_cells(),
        tracking.est.localized,
        (tracking.est.pose.x_m - pose.x_m).hypot(tracking.est.pose.y_m - pose.y_m)
    );
    g.bench_function("tracking", |b| b.iter(|| tracking.cycle()));
    g.finish();
}

fn grid_benches(c: &mut Criterion) {
    let office = map::builtin("office").unwrap();
    bench(c, "office_10cm", &office, Pose2::new(2.9, 6.2, 0.0), 0.10);
    let basement = map::builtin("basement").unwrap();
    bench(
        c,
        "basement_10cm",
        &basement,
        Pose2::new(5.0, 20.0, FRAC_PI_2_F),
        0.10,
    );
    bench(
        c,
        "basement_5cm",
        &basement,
        Pose2::new(5.0, 20.0, FRAC_PI_2_F),
        0.05,
    );
    bench(
        c,
        "floor100m_10cm",
        &floor(10),
        Pose2::new(15.0, 14.0, 0.3),
        0.10,
    );
    // 200 m × 200 m: 4.03 M cells, over the default `max_cells`.
    bench(
        c,
        "floor200m_10cm",
        &floor(20),
        Pose2::new(15.0, 14.0, 0.3),
        0.10,
    );
}

const FRAC_PI_2_F: f64 = std::f64::consts::FRAC_PI_2;

criterion_group!(benches, grid_benches);
criterion_main!(benches);
