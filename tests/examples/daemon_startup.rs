//! Measures fuzzylocd's start-up, cold (no grid cache) and warm (from the cache): the time from
//! the process start to its first answer, to serving (its first status answer that is not
//! "building") and to its first pose, with the synthetic robot standing still at a given pose and
//! publishing ray-cast scans; and the cache file's size.
//!
//! `cargo run --release -p fuzzyloc-e2e --example daemon_startup -- MAP X Y [RUNS] [SCAN_HZ]`
//! MAP is a built-in name or a map TOML; (X, Y) a free point of it (the robot's place, heading 0);
//! RUNS cold and warm starts (default 3), interleaved so that a slow spell of the machine falls
//! on both; SCAN_HZ of the synthetic laser (default 5, an LMS 2xx at 38 400 baud). Prints each run
//! and the medians.

use std::path::Path;
use std::time::{Duration, Instant};

use fuzzyloc_core::map::{builtin, Map};
use fuzzyloc_core::Pose2;
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{fuzzylocd, unique_root, Observer, Proc, Scratch};
use fuzzyloc_shm::{now_ns, ControlKind, ControlRequest, POSE_FLAG_NO_SCAN};

/// Times of one start, from the process's spawn, and the cache file's size after it.
struct Start {
    answer_s: f64,
    serving_s: f64,
    pose_s: f64,
    cache_bytes: u64,
}

fn load(spec: &str) -> Map {
    builtin(spec).unwrap_or_else(|| {
        let text = std::fs::read_to_string(spec).unwrap_or_else(|e| panic!("{spec}: {e}"));
        Map::from_toml_str(&text, spec).unwrap_or_else(|e| panic!("{e}"))
    })
}

fn start(config: &Path, root: &str, cache_file: &Path) -> Start {
    let mut obs = Observer::new(root);
    let t0 = Instant::now();
    let t0_ns = now_ns();
    let mut d = Proc::daemon(config);
    let mut answer_s = None;
    // The daemon's own stamps (monotonic, system-wide): a reply queued while the daemon moves
    // from building to serving is stamped when it is made, not when it is read.
    let since = |stamp_ns: u64| stamp_ns.saturating_sub(t0_ns) as f64 * 1e-9;
    let serving_s = loop {
        assert!(d.try_status().is_none(), "daemon died: {}", d.stderr_text());
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no start: {}",
            d.stderr_text()
        );
        let req = ControlRequest::new(ControlKind::GetStatus, 0);
        if let Some(r) = obs.request(req, Duration::from_millis(20)) {
            answer_s.get_or_insert(since(r.status.stamp_ns));
            if r.status.building_permille().is_none() {
                break since(r.status.stamp_ns);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let pose = obs.next_pose_where(Duration::from_secs(60), |p| {
        p.flags & POSE_FLAG_NO_SCAN == 0
    });
    let pose = pose.unwrap_or_else(|| panic!("no pose: {}", d.stderr_text()));
    // The cache is written beside the serving daemon: let it finish before the stop.
    while !cache_file.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "no cache: {}",
            d.stderr_text()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    d.signal(libc::SIGTERM);
    d.wait_timeout(Duration::from_secs(30));
    Start {
        answer_s: answer_s.unwrap_or(serving_s),
        serving_s,
        pose_s: since(pose.publish_stamp_ns),
        cache_bytes: std::fs::metadata(cache_file).map_or(0, |m| m.len()),
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let usage = "usage: daemon_startup MAP X Y [RUNS] [SCAN_HZ]";
    let spec = args.get(1).expect(usage);
    let x: f64 = args.get(2).and_then(|s| s.parse().ok()).expect(usage);
    let y: f64 = args.get(3).and_then(|s| s.parse().ok()).expect(usage);
    let runs: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(3);
    let scan_hz: f64 = args.get(5).and_then(|s| s.parse().ok()).unwrap_or(5.0);
    let map = load(spec);
    fuzzylocd(); // built before anything is timed
    let map_path = match builtin(spec) {
        Some(_) => spec.clone(),
        None => std::fs::canonicalize(spec).unwrap().display().to_string(),
    };
    let dir = Scratch::new();
    let cache = dir.path().join("cache");
    let root = unique_root("startup");
    let config = dir.write(
        "d.toml",
        &format!(
            "root = {root:?}\nmap = {map_path:?}\ncache_dir = {:?}\n[laser_mount]\n\
             x_m = 0.0\ny_m = 0.0\nheading_deg = 0.0\n",
            cache.display().to_string()
        ),
    );
    let cache_file = cache.join(format!("grid-{root}.bin"));
    let _robot = SynthPublisher::spawn(
        &root,
        map,
        Script::still(Pose2::new(x, y, 0.0)),
        Rates {
            scan_hz,
            odom_per_scan: 2,
        },
    );
    println!("{spec}: {runs} cold and warm starts, scans at {scan_hz} Hz");
    let (mut cold, mut warm) = (Vec::new(), Vec::new());
    for k in 0..runs {
        let _ = std::fs::remove_file(&cache_file);
        let c = start(&config, &root, &cache_file);
        let w = start(&config, &root, &cache_file);
        for (what, s) in [("cold", &c), ("warm", &w)] {
            println!(
                "run {k} {what}: answers {:.3} s, serving {:.3} s, first pose {:.3} s, cache {:.2} MB",
                s.answer_s,
                s.serving_s,
                s.pose_s,
                s.cache_bytes as f64 / 1e6
            );
        }
        cold.push(c);
        warm.push(w);
    }
    for (what, v) in [("cold", &cold), ("warm", &warm)] {
        println!(
            "median {what}: answers {:.3} s, serving {:.3} s, first pose {:.3} s, cache {:.2} MB",
            median(v.iter().map(|s| s.answer_s).collect()),
            median(v.iter().map(|s| s.serving_s).collect()),
            median(v.iter().map(|s| s.pose_s).collect()),
            median(v.iter().map(|s| s.cache_bytes as f64).collect()) / 1e6
        );
    }
}
