//! Property tests of the simulated world: the laser model is core's ray caster quantised, the
//! wheel-mismatch drift has the predicted sign and size, turn slip never touches straight legs.

use fuzzyloc_core::geometry::{Point2, Pose2};
use fuzzyloc_core::map;
use fuzzyloc_core::odometry::{Displacement, WheelDisplacement};
use fuzzyloc_sim::{
    BodyMotion, EncoderConfig, Encoders, LaserConfig, LaserModel, LmsVariant, RangeUnit, SimScan,
    World,
};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn noise_free_scans_are_the_core_ray_caster_quantised(
        x in 0.5f64..8.5, y in 0.5f64..8.6, h in -3.1f64..3.1, cm in any::<bool>(), half in any::<bool>(),
    ) {
        let office = map::builtin("office").unwrap();
        let world = World::new(office.clone());
        let cfg = LaserConfig { range_sigma_m: 0.0, dropout_prob: 0.0, mount: [0.2, 0.05, 3.0], ..LaserConfig::default() };
        let model = LaserModel::new(cfg.clone(), 9);
        let variant = if half { LmsVariant::A180_R50 } else { LmsVariant::A180_R100 };
        let unit = if cm { RangeUnit::Cm } else { RangeUnit::Mm };
        let mut s = SimScan::default();
        let pose = Pose2::new(x, y, h);
        model.scan_into(&world, pose, 0, 1, variant, unit, 0, &mut s);
        let laser = pose.compose(&cfg.mount_pose());
        prop_assert_eq!(s.laser_pose, laser);
        let reach = 8182.0 * unit.metres();
        for (i, &v) in s.values.iter().enumerate() {
            let a = laser.heading_rad + variant.start_angle_rad() + i as f64 * variant.increment_rad();
            match office.cast_ray(Point2::new(laser.x_m, laser.y_m), a, reach, true) {
                Some(r) => prop_assert_eq!(v as f64, (r / unit.metres()).round().min(8183.0)),
                None => prop_assert_eq!(v, 0x1FF7),
            }
        }
    }

    #[test]
    fn wheel_mismatch_drifts_the_predicted_way(scale_r in 0.97f64..1.03, dist in 2.0f64..6.0) {
        prop_assume!((scale_r - 1.0).abs() > 0.002);
        let cfg = EncoderConfig { right_diameter_scale: scale_r, ticks_per_m: 10_000.0, ..EncoderConfig::ideal() };
        let mut enc = Encoders::new(cfg.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let steps = (dist / 0.001) as u64;
        let mut pose = Pose2::IDENTITY;
        let mut last = enc.ticks();
        for k in 1..=steps {
            enc.step(BodyMotion { ds_m: 0.001, dtheta_rad: 0.0 }, 0.002, k * 2_000_000, &mut rng);
            if k % 50 == 0 {
                let t = enc.ticks();
                let d = WheelDisplacement {
                    left_m: (t[0] - last[0]) as f64 / cfg.ticks_per_m,
                    right_m: (t[1] - last[1]) as f64 / cfg.ticks_per_m,
                };
                pose = pose.compose(&Displacement::from_wheels(d, cfg.track_width_m).as_pose());
                last = t;
            }
        }
        let d_true = (steps / 50 * 50) as f64 * 0.001;
        let predicted = (1.0 / scale_r - 1.0) / cfg.track_width_m * d_true;
        // A bigger right wheel counts less: the odometry turns right (clockwise), and vice versa.
        prop_assert_eq!(pose.heading_rad.signum(), predicted.signum());
        prop_assert!((pose.heading_rad - predicted).abs() < 0.01 * predicted.abs() + 1e-3, "{} vs {}", pose.heading_rad, predicted);
    }

    #[test]
    fn turn_slip_only_while_turning(slip in 0.0f64..0.4, sigma in 0.0f64..0.2, legs in 1usize..5) {
        let cfg = EncoderConfig { turn_slip: slip, turn_slip_sigma: sigma, ..EncoderConfig::ideal() };
        let mut enc = Encoders::new(cfg.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(legs as u64);
        let mut t = 0u64;
        let mut straight_rot = 0.0;
        for _ in 0..legs {
            for _ in 0..500 {
                t += 1_000_000;
                enc.step(BodyMotion { ds_m: 0.0, dtheta_rad: 0.002 }, 0.001, t, &mut rng);
            }
            let before = enc.measured_wheels_m();
            for _ in 0..1000 {
                t += 1_000_000;
                enc.step(BodyMotion { ds_m: 0.001, dtheta_rad: 0.0 }, 0.001, t, &mut rng);
            }
            let after = enc.measured_wheels_m();
            straight_rot += ((after[1] - before[1]) - (after[0] - before[0])).abs();
            prop_assert!(((after[0] - before[0]) - 1.0).abs() < 1e-9);
        }
        prop_assert!(straight_rot < 1e-9, "{}", straight_rot);
    }
}
