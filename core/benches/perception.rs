//! Perception benchmarks: one 361-beam office scan → fuzzy segments, and one LPS update
//! (predict + integrate) with ~20 segments. Run: `cargo bench -p fuzzyloc-core --bench perception`.

use std::f64::consts::PI;

use criterion::{black_box, criterion_group, criterion_main, BatchSize, Criterion};
use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::lps::{LocalPerceptualState, LpsConfig};
use fuzzyloc_core::map::{self, Map};
use fuzzyloc_core::odometry::Displacement;
use fuzzyloc_core::registration::{OdometryPrior, Registrar, RegistrationConfig};
use fuzzyloc_core::scan::Scan;
use fuzzyloc_core::segment::{ExtractorConfig, FuzzySegment, SegmentExtractor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const N_BEAMS: usize = 361;
const MAX_RANGE_M: f64 = 8.0;
/// Poses of the path that builds the LPS for the update benchmark (≈ 20 carried segments).
const N_PATH: usize = 11;

fn mount() -> Pose2 {
    Pose2::new(0.15, 0.0, 0.0)
}

/// A 180°, 0.5° scan with σ = 1 cm range noise, clutter included.
fn office_scan(map: &Map, pose: &Pose2, rng: &mut ChaCha8Rng) -> Scan {
    let origin = pose.transform_point(Point2::new(mount().x_m, mount().y_m));
    let inc = PI / (N_BEAMS - 1) as f64;
    let ranges = (0..N_BEAMS)
        .map(|i| {
            let a = pose.heading_rad - PI / 2.0 + i as f64 * inc;
            match map.cast_ray(origin, a, MAX_RANGE_M, true) {
                Some(r) => {
                    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
                    let u2: f64 = rng.gen();
                    let g = (-2.0 * u1.ln()).sqrt() * (2.0 * PI * u2).cos();
                    (r + 0.01 * g) as f32
                }
                None => MAX_RANGE_M as f32,
            }
        })
        .collect();
    Scan::from_ranges(0, -PI / 2.0, inc, MAX_RANGE_M, ranges)
}

fn bench(c: &mut Criterion) {
    let map = map::builtin("office").expect("built-in office map");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    // Candidate poses, print their segment counts (the bench uses the first).
    let poses = [
        Pose2::new(3.0, 4.4, 0.35),
        Pose2::new(1.0, 1.0, 0.6),
        Pose2::new(7.0, 2.5, 2.5),
        Pose2::new(10.0, 4.4, 1.2),
        Pose2::new(4.5, 4.4, -1.57),
        Pose2::new(10.5, 7.5, -2.0),
        Pose2::new(7.5, 6.5, -0.8),
    ];
    {
        let mut ex = SegmentExtractor::new(ExtractorConfig::default());
        let mut out = Vec::new();
        for p in &poses {
            let r = ex.extract(&office_scan(&map, p, &mut rng), &mount(), &mut out);
            eprintln!(
                "{p:?}: {} pts {} groups {} segs",
                r.n_points, r.n_groups, r.n_segments
            );
        }
    }
    let pose = poses[0];
    let scan = office_scan(&map, &pose, &mut rng);
    let mut ex = SegmentExtractor::new(ExtractorConfig::default());
    let mut out = Vec::with_capacity(64);
    let report = ex.extract(&scan, &mount(), &mut out);
    eprintln!(
        "office scan: {} usable points, {} groups, {} segments",
        report.n_points, report.n_groups, report.n_segments
    );

    c.bench_function("extract_361_beam_office_scan", |b| {
        b.iter(|| ex.extract(black_box(&scan), &mount(), &mut out))
    });

    // An LPS carrying ~20 segments: the robot turns on the spot in the corridor (views in every
    // direction, each kept for up to `forget_after_scans` scans); then one update with the next
    // scan's segments.
    // Exact odometry here, so the motion growth is switched off and forgetting slowed to keep
    // every view (the cost of one update does not depend on these constants).
    let cfg = LpsConfig {
        growth_per_m: 0.0,
        growth_per_rad_per_m: 0.0,
        phi_growth_per_rad: 0.0,
        forget_after_scans: 20,
        ..LpsConfig::default()
    };
    let mut lps = LocalPerceptualState::new(cfg);
    // Down the corridor looking alternately into the rooms on both sides.
    let path: Vec<Pose2> = (0..N_PATH)
        .map(|k| {
            let heading = [0.0, 0.9, 0.0, -0.9][k % 4];
            Pose2::new(1.2 + 0.4 * k as f64, 4.4, heading)
        })
        .collect();
    for k in 0..N_PATH - 1 {
        ex.extract(&office_scan(&map, &path[k], &mut rng), &mount(), &mut out);
        lps.integrate(&out);
        if k + 2 < N_PATH {
            lps.predict(&Displacement::between(&path[k], &path[k + 1]))
                .unwrap();
        }
    }
    // The benchmarked update: predict to the last pose, integrate its scan's segments.
    let step = Displacement::between(&path[N_PATH - 2], &path[N_PATH - 1]);
    let mut new_segs: Vec<FuzzySegment> = Vec::new();
    ex.extract(
        &office_scan(&map, &path[N_PATH - 1], &mut rng),
        &mount(),
        &mut new_segs,
    );
    eprintln!(
        "LPS update: {} carried segments, {} new segments",
        lps.segments().len(),
        new_segs.len()
    );

    // The scan-to-LPS registration of the same update: the carried segments after predict
    // against the new scan's, with the prior of the step (the grid's default motion model).
    let mut predicted = lps.clone();
    predicted.predict(&step).unwrap();
    let prior = OdometryPrior::from_motion(&step, &fuzzyloc_core::grid::GridConfig::default());
    let mut registrar = Registrar::new(RegistrationConfig::default(), 256, 1024);
    let r = registrar.register(predicted.segments(), &new_segs, &prior);
    eprintln!(
        "registration: {} pairs, {:?}, {} segments explained",
        r.n_pairs, r.verdict, r.n_explained_refined
    );
    c.bench_function("registration_register", |b| {
        b.iter(|| {
            registrar.register(
                black_box(predicted.segments()),
                black_box(&new_segs),
                black_box(&prior),
            )
        })
    });

    c.bench_function("lps_update_predict_integrate", |b| {
        b.iter_batched_ref(
            || lps.clone(),
            |l| {
                l.predict(black_box(&step)).unwrap();
                l.integrate(black_box(&new_segs))
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
