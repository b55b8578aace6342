//! The daemon's per-scan work outside the core cycle: converting the shared-memory scan,
//! interpolating odometry to the scan time, recording the cycle histograms.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use fuzzyloc_core::Scan;
use fuzzyloc_daemon::engine::scan_from_shm;
use fuzzyloc_daemon::histogram::Histogram;
use fuzzyloc_daemon::odometry::OdometryTracker;
use fuzzyloc_shm::{LaserScan, OdometrySample};

fn bench(c: &mut Criterion) {
    let mut shm = LaserScan {
        max_range_m: 8.0,
        increment_rad: 0.5f64.to_radians(),
        ..Default::default()
    };
    let ranges: Vec<f32> = (0..361)
        .map(|i| {
            if i % 17 == 0 {
                f32::NAN
            } else {
                1.0 + i as f32 * 0.01
            }
        })
        .collect();
    shm.set_ranges(&ranges).unwrap();
    let mut scan = Scan {
        ranges_m: Vec::with_capacity(1024),
        valid: Vec::with_capacity(1024),
        ..Default::default()
    };
    c.bench_function("scan_from_shm 361 beams", |b| {
        b.iter(|| scan_from_shm(black_box(&shm), &mut scan).unwrap())
    });

    c.bench_function("odometry: 2 samples + interpolate to scan time", |b| {
        let mut t = OdometryTracker::new();
        let mut seq = 0u64;
        b.iter(|| {
            for _ in 0..2 {
                seq += 1;
                let s = OdometrySample {
                    seq,
                    stamp_ns: seq * 12_500_000,
                    x_m: seq as f64 * 0.005,
                    y_m: (seq as f64 * 0.01).sin(),
                    heading_rad: seq as f64 * 0.002,
                    ..Default::default()
                };
                t.push(&s).unwrap();
            }
            black_box(t.displacement_to(seq * 12_500_000 - 3_000_000))
        })
    });

    c.bench_function("histogram record x3", |b| {
        let mut h = Histogram::new();
        let mut v = 1u64;
        b.iter(|| {
            v = v
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            h.record(black_box(v >> 40));
            h.record(black_box(v >> 44));
            h.record(black_box(v >> 48));
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
