//! Measures fuzzylocd as deployed: idle CPU, scan-publish → pose-received latency, and the
//! daemon's overhead beyond the core cycle, with the synthetic robot on the office map.
//!
//! `cargo run --release -p fuzzyloc-e2e --example daemon_latency -- [SECONDS] [SCAN_HZ]`
//! (defaults 60 s at 20 Hz). It builds `fuzzylocd` in the same profile, runs it on a unique
//! root, and prints a table (and `--json`-free plain numbers for daemon/README.md).

use std::time::{Duration, Instant};

use fuzzyloc_core::map::builtin;
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{cpu_ticks, daemon_config, ticks_per_s, unique_root, Observer, Proc, Scratch};
use fuzzyloc_shm::{now_ns, ControlKind, ControlRequest};

/// Median, p99 and maximum of nanosecond samples in µs, by the one quantile rule of every
/// reported number (0 without samples).
fn row(name: &str, v: &[u64]) {
    let us: Vec<f64> = v.iter().map(|&ns| ns as f64 / 1e3).collect();
    let (p50, p99, max) = fuzzyloc_score::stats::median_p99_max(&us)
        .map_or((0.0, 0.0, 0.0), |m| (m.median, m.p99, m.max));
    println!(
        "{name:<38} n={:<6} median {p50:>9.1} µs  p99 {p99:>9.1} µs  max {max:>9.1} µs",
        v.len(),
    );
}

fn cpu_percent(pid: u32, over: Duration) -> f64 {
    let t0 = cpu_ticks(pid).expect("proc stat");
    let w0 = Instant::now();
    std::thread::sleep(over);
    let t1 = cpu_ticks(pid).expect("proc stat");
    100.0 * (t1 - t0) as f64 / ticks_per_s() / w0.elapsed().as_secs_f64()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seconds: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let scan_hz: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let dir = Scratch::new();
    let root = unique_root("latency");
    let mut daemon = Proc::daemon(&dir.write("d.toml", &daemon_config(&root, "")));
    let mut obs = Observer::new(&root);
    obs.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0))
        .unwrap_or_else(|| panic!("daemon did not come up: {}", daemon.stderr_text()));
    assert!(daemon.try_status().is_none());

    println!("fuzzylocd pid {} on root {root}", daemon.pid());
    let idle = cpu_percent(daemon.pid(), Duration::from_secs(10));
    println!("idle CPU over 10 s: {idle:.3} %");

    let feeder = SynthPublisher::spawn(
        &root,
        builtin("office").unwrap(),
        Script::office_corridor(),
        Rates {
            scan_hz,
            odom_per_scan: 2,
        },
    );
    let cpu0 = cpu_ticks(daemon.pid()).unwrap();
    let start = Instant::now();
    let (mut latency, mut cycle, mut overhead, mut transport) = (vec![], vec![], vec![], vec![]);
    let mut skipped = 0u64;
    let mut localized_at = None;
    while start.elapsed().as_secs_f64() < seconds {
        let Some(p) = obs.next_pose_where(Duration::from_secs(5), |_| true) else {
            panic!("no pose for 5 s: {}", daemon.stderr_text());
        };
        let now = now_ns();
        let l = now.saturating_sub(p.scan_stamp_ns);
        latency.push(l);
        cycle.push(p.cycle_ns);
        overhead.push(p.total_ns.saturating_sub(p.cycle_ns));
        transport.push(l.saturating_sub(p.total_ns));
        skipped += p.skipped_scans as u64;
        if localized_at.is_none() && p.is_localized() {
            localized_at = Some(start.elapsed().as_secs_f64());
        }
    }
    let busy = 100.0 * (cpu_ticks(daemon.pid()).unwrap() - cpu0) as f64
        / ticks_per_s()
        / start.elapsed().as_secs_f64();
    let scans = feeder.stop().expect("publisher");
    let status = obs
        .request(
            ControlRequest::new(ControlKind::GetStatus, 0),
            Duration::from_secs(5),
        )
        .expect("status")
        .status;
    println!(
        "scans published {scans} at {scan_hz} Hz, poses received {}",
        latency.len()
    );
    println!(
        "first localized after {:?} s; skipped scans {skipped}",
        localized_at
    );
    row("scan publish -> pose received", &latency);
    row("core cycle (handle_scan)", &cycle);
    row("daemon overhead before pose publish", &overhead);
    row("pose transport + wake-up (+ scan in)", &transport);
    println!(
        "daemon status: cycle p50 {:.1} µs p99 {:.1} µs max {:.1} µs; overhead p99 (incl. LPS \
         publish) {:.1} µs; overruns {}; skipped {}",
        status.cycle_p50_ns as f64 / 1e3,
        status.cycle_p99_ns as f64 / 1e3,
        status.cycle_max_ns as f64 / 1e3,
        status.overhead_p99_ns as f64 / 1e3,
        status.overruns,
        status.scans_skipped
    );
    println!("CPU while localizing at {scan_hz} Hz: {busy:.1} %");
    daemon.signal(libc::SIGTERM);
    let st = daemon.wait_timeout(Duration::from_secs(10));
    println!("daemon exit: {st:?}");
}
