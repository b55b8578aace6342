//! Cost of the simulated world: one LMS scan ray cast in the office (181 and 361 beams), and one
//! simulated second of robot + encoders (1000 steps of 1 ms).

use criterion::{criterion_group, criterion_main, Criterion};
use fuzzyloc_core::geometry::Pose2;
use fuzzyloc_core::map;
use fuzzyloc_sim::{
    EncoderConfig, LaserConfig, LaserModel, LmsVariant, PathConfig, RangeUnit, SimConfig, SimScan,
    Simulation, World,
};

fn bench(c: &mut Criterion) {
    let world = World::new(map::builtin("office").unwrap());
    let model = LaserModel::new(LaserConfig::default(), 1);
    let pose = Pose2::new(4.0, 4.4, 0.3);
    let mut out = SimScan::default();
    for v in [LmsVariant::A180_R100, LmsVariant::A180_R50] {
        c.bench_function(&format!("sim_scan_office_{}", v.n_values()), |b| {
            let mut seq = 0;
            b.iter(|| {
                seq += 1;
                model.scan_into(&world, pose, 0, seq, v, RangeUnit::Mm, 0, &mut out);
                out.values[0]
            })
        });
    }
    let path = PathConfig {
        start: [1.0, 4.0, 0.0],
        waypoints: vec![[7.95, 4.0], [7.95, 2.5], [1.0, 4.0]],
        speed_m_s: 0.4,
        turn_rate_deg_s: 30.0,
        looped: true,
    };
    c.bench_function("sim_advance_1s", |b| {
        let mut sim = Simulation::new(
            world.clone(),
            SimConfig {
                seed: 1,
                step_ns: 1_000_000,
                path: path.clone(),
                encoders: EncoderConfig::default(),
                laser: LaserConfig::default(),
            },
        );
        b.iter(|| {
            let t = sim.time_ns() + 1_000_000_000;
            sim.advance_to(t);
            sim.encoders().ticks()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
