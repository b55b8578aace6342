//! Ground truth over iceoryx2: the emulator publishes `fuzzyloc_shm::Truth` on
//! `fuzzyloc/<root>/truth` (one sample per scan sent, plus `[truth] rate_hz`), a kidnap shows
//! up as a jump to the kidnap pose.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::channel;
use std::sync::Arc;
use std::time::{Duration, Instant};

use fuzzyloc_hw::emu::{EmuOptions, EmuRecord, Emulator, ShmTruth};
use fuzzyloc_hw::sim::scenario::Scenario;
use fuzzyloc_shm::services;

#[test]
fn truth_samples_follow_the_path_and_the_kidnap() {
    let root_name = format!("h6-truth-test-{}", std::process::id());
    let root = services::Root::new(&root_name).unwrap();
    let node = services::create_node("h6-truth-test").unwrap();
    let sub = services::truth(&node, &root)
        .unwrap()
        .subscriber(None)
        .unwrap();
    let text = r#"
seed = 2
[robot]
start = [1.0, 4.0, 0.0]
waypoints = [[7.95, 4.0]]
speed_m_s = 0.5
[lms]
path = ""
[encoder_bridge]
kind = "none"
[truth]
rate_hz = 20.0
[[events]]
at_s = 0.8
kind = "kidnap"
pose = [6.0, 2.5, 90.0]
"#;
    let s = Scenario::from_toml_str(text, "truth test").unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, records) = channel();
    let st = stop.clone();
    let rn = root_name.clone();
    let emu = std::thread::spawn(move || {
        let mut emu = Emulator::from_scenario(&s, &EmuOptions::default())
            .unwrap()
            .with_truth(Box::new(ShmTruth::new(&rn).unwrap()))
            .with_recorder(tx);
        emu.run(&st).unwrap()
    });
    let mut got = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1600) {
        while let Some(sample) = sub.subscriber.receive().unwrap() {
            got.push(*sample.payload());
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    stop.store(true, Ordering::Relaxed);
    let summary = emu.join().unwrap();
    while let Some(sample) = sub.subscriber.receive().unwrap() {
        got.push(*sample.payload());
    }
    assert!(
        got.len() >= 25,
        "{} truth samples in 1.6 s at 20 Hz",
        got.len()
    );
    assert_eq!(summary.truth_errors, 0);
    assert!(got
        .windows(2)
        .all(|w| w[1].seq > w[0].seq && w[1].stamp_ns >= w[0].stamp_ns));
    let kidnap_mono = records
        .try_iter()
        .find_map(|r| {
            if let EmuRecord::Kidnapped { mono_ns, .. } = r {
                Some(mono_ns)
            } else {
                None
            }
        })
        .expect("kidnap applied");
    for t in &got {
        if t.stamp_ns < kidnap_mono {
            // Driving east along y = 4 at 0.5 m/s from x = 1 (no turn needed).
            assert!(
                (t.y_m - 4.0).abs() < 1e-9 && t.heading_rad.abs() < 1e-9,
                "{t:?}"
            );
            assert!(t.x_m >= 1.0 && t.x_m < 1.0 + 0.5 * 0.9, "{t:?}");
        } else {
            // At (6, 2.5) facing north, then turning towards (7.95, 4.0) in place or driving.
            assert!(
                (t.x_m - 6.0).abs() < 0.5 && (t.y_m - 2.5).abs() < 0.5,
                "{t:?}"
            );
        }
    }
    assert!(got.iter().any(|t| t.stamp_ns >= kidnap_mono
        && (t.x_m - 6.0).abs() < 1e-9
        && (t.y_m - 2.5).abs() < 1e-9));
}
