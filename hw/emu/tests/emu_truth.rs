//! Ground truth over iceoryx2: the emulator publishes `fuzzyloc_shm::Truth` on
//! `fuzzyloc/<root>/truth` (one sample per scan sent, plus `[truth] rate_hz`), a kidnap shows
//! up as a jump to the kidnap pose.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::channel;
use std::sync::Arc;
use std::time::{Duration, Instant};

use fuzzyloc_emu::{EmuOptions, EmuRecord, Emulator, ShmTruth};
use fuzzyloc_shm::services;
use fuzzyloc_sim::scenario::Scenario;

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
    let (origin_tx, origin) = channel();
    let st = stop.clone();
    let rn = root_name.clone();
    let emu = std::thread::spawn(move || {
        let mut emu = Emulator::from_scenario(&s, &EmuOptions::default())
            .unwrap()
            .with_truth(Box::new(ShmTruth::new(&rn).unwrap()))
            .with_recorder(tx);
        origin_tx.send(emu.origin_mono_ns()).unwrap();
        emu.run(&st).unwrap()
    });
    let origin = origin
        .recv_timeout(Duration::from_secs(10))
        .expect("emulator built");
    // Until the emulator's own clock has passed 1.6 s (0.8 s after the kidnap); the time limit
    // is a watchdog for a hang only.
    let end_ns = origin + 1_600_000_000;
    let mut got: Vec<fuzzyloc_shm::Truth> = Vec::new();
    let watchdog = Instant::now() + Duration::from_secs(30);
    while got.last().is_none_or(|t| t.stamp_ns < end_ns) {
        assert!(
            Instant::now() < watchdog,
            "{} truth samples in 30 s",
            got.len()
        );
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
    // `[truth] rate_hz = 20`, on the emulator's clock: a sample at the first iteration of its
    // loop at least 50 ms after the previous one, so each gap is 50 ms, late by at most the
    // longest gap between two iterations (which the emulator reports). The kidnap publishes a
    // sample of its own first (the lowest sequence number at its stamp), left out here; samples
    // the subscription missed (other sequence gaps) are not compared.
    let late_ns = (summary.max_loop_gap_ms * 1e6) as u64 + 1;
    let kidnap_seq = got
        .iter()
        .filter(|t| t.stamp_ns == kidnap_mono)
        .map(|t| t.seq)
        .min()
        .expect("the kidnap's own truth sample");
    let periodic: Vec<&fuzzyloc_shm::Truth> = got.iter().filter(|t| t.seq != kidnap_seq).collect();
    let mut compared = 0;
    for w in periodic.windows(2) {
        let next = w[0].seq + 1 + u64::from(w[0].seq + 1 == kidnap_seq);
        if w[1].seq != next {
            continue;
        }
        let gap = w[1].stamp_ns - w[0].stamp_ns;
        assert!(
            (50_000_000..=50_000_000 + late_ns).contains(&gap),
            "truth gap {gap} ns at 20 Hz (loop gaps up to {late_ns} ns)"
        );
        compared += 1;
    }
    // 1.6 s at 20 Hz.
    assert!(compared >= 25, "{compared} gaps compared of {}", got.len());
    for t in &got {
        if t.stamp_ns < kidnap_mono {
            // Driving east along y = 4 at 0.5 m/s from x = 1 (no turn needed).
            assert!(
                (t.y_m - 4.0).abs() < 1e-9 && t.heading_rad.abs() < 1e-9,
                "{t:?}"
            );
            // At 0.5 m/s from the start, on the emulator's clock (to its 1 ms step).
            let sim_s = (t.stamp_ns - origin) as f64 * 1e-9;
            assert!(
                (t.x_m - (1.0 + 0.5 * sim_s)).abs() <= 0.5 * 1e-3 + 1e-9,
                "{t:?} at {sim_s} s"
            );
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
